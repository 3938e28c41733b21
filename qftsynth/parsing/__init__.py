"""Problem-file parsing: each table of a ``qftsynth-problem/1`` file checked and built.

The loader :func:`qftsynth.problem.problem_from_dict` runs these in order; they are public
because a problem built in Python (:func:`qftsynth.interop.make_problem`) goes through the same
checks, so that it meets the rules of a file and fails with the same messages.

Where this package sits among the input modules:

- :mod:`qftsynth.schema` is the schema as data (keys, TOML types, defaults, docs);
- :mod:`qftsynth._validate` holds small helpers shared by every file format (problem, design,
  MIMO, cascade, CSV): "did you mean", integer limits, reading a size-limited text file;
- this package turns the tables of a problem file into typed objects: the generic pass
  (:func:`check_schema`, every key against the schema) and the semantic pass (one parser per
  table, ``parse_*``, and the checks that a spec fits the plant and the loop, ``*_fits``).  The
  option records those parsers build (:class:`SolverOptions`, :class:`CheckOptions`,
  :class:`EsoSetup`) live here too, as their own checks use the same validators;
- :mod:`qftsynth.problem` keeps :class:`~qftsynth.problem.Problem` and its loader, and
  re-exports the option records.

Every failure raises :class:`~qftsynth.errors.InputError` with the reason and the key relative
to the table being read; :func:`keyed` prefixes the table's own key on the way out.

The names below are the interface; the modules behind them are private (``_values``: the value
checks and key prefixing every parser uses; ``_schema_pass``: :func:`check_schema`; ``_plant``:
the ``[plant]`` table; ``_loop``: design frequencies, controller and prefilter structures, the
controller's sampling, the sensor; ``_options``: ``[solver]``, ``[check]``, ``[eso]`` and their
records; ``_fits``: the checks of the specs against the plant and the loop).
"""

from __future__ import annotations

from . import _options
from ._fits import (
    margin_fits,
    parameter_weight_fits,
    per_member_fits,
    sampled_setup,
    table_band,
    time_domain_fits,
)
from ._loop import design_frequencies, parse_sampling, parse_sensor, parse_structure
from ._options import (
    CheckOptions,
    EsoSetup,
    SolverOptions,
    conic_solver,
    parse_check,
    parse_eso,
    parse_range,
    parse_solver,
)
from ._plant import (
    discrete_plant,
    family_sampling,
    frd_source,
    member_disks,
    model_list,
    parse_plant,
    plant_sample_time,
    proper_set,
)
from ._schema_pass import check_schema
from ._values import checked_number, is_integer, keyed, parsed, type_name

# the constants are bound again here, with their docstrings, because the API reference reads a
# constant's docstring from the module that assigns it (the values are _options')
BACKENDS = _options.BACKENDS
"""The synthesis backends of ``[solver] backend``."""

DEFAULT_NOTCH = _options.DEFAULT_NOTCH
"""The ESO feed-forward ``F_o`` (structure, parameter ranges) when ``[eso]`` names none."""

__all__ = [
    "BACKENDS",
    "DEFAULT_NOTCH",
    "SolverOptions",
    "CheckOptions",
    "EsoSetup",
    "conic_solver",
    "check_schema",
    "type_name",
    "keyed",
    "parsed",
    "checked_number",
    "is_integer",
    "parse_range",
    "design_frequencies",
    "parse_plant",
    "frd_source",
    "plant_sample_time",
    "family_sampling",
    "discrete_plant",
    "model_list",
    "member_disks",
    "proper_set",
    "parse_structure",
    "parse_solver",
    "parse_check",
    "parse_sampling",
    "sampled_setup",
    "parse_sensor",
    "parse_eso",
    "table_band",
    "per_member_fits",
    "time_domain_fits",
    "margin_fits",
    "parameter_weight_fits",
]
