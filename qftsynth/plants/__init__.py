"""Uncertain plant sets and their templates (dissertation chapter 2, eq. 3.8).

A :class:`PlantSet` is a finite, sampled family of plants.  Every kind answers the same
questions: the frequency response of every member on a grid (the *templates*, an array of shape
``(n_plants, n_freq)``), the nominal member, a rational model per member where one exists, and a
denser re-sampling for the independent checker.

Kinds
-----
``parametric``
    An expression with interval parameters, sampled on a grid of ``samples`` points per interval
    parameter plus every vertex of the box and a seeded random fill.
``models``
    A finite list of models (expressions or python-control LTI objects), e.g. one per telescope
    elevation.
``frd``
    Measured frequency-response data (no rational model).
``disk``
    A nominal with multiplicative (``P0*(1 + W*Δ)``) or additive (``P0 + W*Δ``) disk uncertainty
    ``|Δ| <= 1`` (eq. 3.8), represented at each frequency by points on the boundary of the disk.

A parametric family or a model list may also carry a disk around *every* member
(:meth:`PlantSet.with_member_disks`): its responses are the members' (the disks' centres) and
consumers take the worst case over each disk from its centre and radius.

A parametric family or a model list may also be given directly in discrete time, in ``z`` with a
sample time (``dt``; :meth:`PlantSet.from_expression`, :meth:`PlantSet.from_models`): a plant
seen by a digital controller, whose members are the pulse transfer functions themselves.  Such
a set is born sampled (:attr:`PlantSet.sampling`), so it enters the sampled-data path exactly
where a ZOH-sampled continuous set does, with the ZOH step skipped
(:meth:`PlantSet.zoh_models`).

The names below are the interface; the modules behind them are private (``_set``:
:class:`PlantSet`; ``_model``: :class:`RationalModel` and the conversions from expressions and
python-control objects; ``_family``: the sample of a parameter box and the members of a
parametric family; ``_measured``: measured data and its CSV layouts; ``_disk``: disk
uncertainty).  The ZOH and w-plane forms of a sampled set are :mod:`qftsynth.sampling`'s.
"""

from __future__ import annotations

from . import _family
from ._family import Interval, default_axis_samples
from ._measured import read_frd_csv as read_frd_csv  # the CSV layouts, for MIMO files too
from ._model import RationalModel
from ._set import PlantSet

# the limits are bound again here, with their docstrings, because the API reference reads a
# constant's docstring from the module that assigns it (the values are _family's)
MAX_MEMBERS = _family.MAX_MEMBERS
"""Largest parameter grid accepted (members)."""

DEFAULT_SAMPLES = _family.DEFAULT_SAMPLES
"""Per-axis count an expression family without ``samples`` is checked as if it had stated: the
checker's dense sample (:meth:`PlantSet.resample`) derives from it, so choosing a smaller
design grid never thins the check."""

DESIGN_BUDGET = _family.DESIGN_BUDGET
"""Most grid members the default design sample (no ``samples``) has while more than the box's
vertices fit: a few hundred members keep one exchange round at seconds, and the exchange adds
the checker's violating members anyway (docs/synthesis.md, §4)."""

__all__ = [
    "PlantSet",
    "RationalModel",
    "Interval",
    "MAX_MEMBERS",
    "DESIGN_BUDGET",
    "DEFAULT_SAMPLES",
    "default_axis_samples",
]
