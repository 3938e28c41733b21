"""QFT specifications (eqs. 3.13, 3.15, 3.16, 3.18, 3.19): the kinds and :class:`Spec`.

See docs/architecture.md#specifications for the table of kinds in context.  Each kind is
defined once, in :data:`KINDS` (its closed-loop map, its side, its keys, its text): the parser,
the checker, the synthesis and the reports look a spec's kind up there rather than test its
name.  The bounds, as functions of frequency, are in :mod:`qftsynth.weights`.

With ``L = P*C*H`` (``H`` the ``[sensor]`` in the feedback path, 1 without one),
``S = 1/(1+L)`` and ``T = L/(1+L)``, every kind is an inequality on a closed-loop magnitude that
must hold for every plant of the set, at every frequency of its band:

============================  ====================================================
kind                          inequality
============================  ====================================================
``stability``                 ``|T| <= mu``
``output_disturbance``        ``|S| <= W``
``input_disturbance``         ``|P*S| <= W``
``control_effort``            ``|C*S| <= W``
``reference_effort``          ``|F*C*S| <= W`` (control from the reference)
``tracking``                  ``T_L <= |F*P*C*S| <= T_U`` (form ``bounds``), or
                              ``max|P*C*S| / min|P*C*S| <= |T_U|/|T_L|`` (``spread``)
``general``                   ``|(a + b*C)/(c + d*C)| <= W`` with user coefficients in
                              ``s``, ``P`` (affine) and ``H``
``disturbance_rms``           ``rms(D*S) <= bound * rms(D*S_ref)`` per plant: the RMS of the
                              output under white noise through ``D`` (e.g. the wind torque
                              path G_d·H of (3.22)) against the reference controller's,
                              ``S_ref = 1/(1 + P*C_ref)``; ``rms(G)² = ∫|G(jω)|² dω``
``robust_performance``        ``|W1*S| + |W2*T| <= 1`` (weights ``w1``, ``w2``, no ``bound``):
                              the mixed-sensitivity sum of H-infinity robust performance; on a
                              disk set the worst case over every disk (exact), or with
                              ``evaluate = "nominal"`` the maps of the disks' centres (the
                              classical test, where ``w2`` is the uncertainty weight)
``gain_margin``               every phase crossover ``∠L = −180°`` (mod 360°) at least a
                              factor ``g`` from ``|L| = 1`` (either way: ``|L| ≤ 1/g`` or
                              ``|L| ≥ g``): the loop stays stable for any gain change in
                              ``[1/g, g]``
``phase_margin``              every gain crossover ``|L| = 1`` at least ``φ`` from
                              ``−180°`` (either way)
``crossover``                 ``|L| ≥ 1`` for ω ≤ ``ω_min`` (the lowest gain crossover is at
                              least ``ω_min``) and/or ``|L| ≤ 1`` for ω ≥ ``ω_max`` (the
                              highest at most ``ω_max``)
``disturbance_step``          ``|u(t)| <= limit`` (``signal = "input"``) or ``|y(t)| <= limit``
                              (``"output"``) for a unit step in ``d`` through ``G_d``
                              (``y = P*u + G_d*d``, ``u = -C*H*y``), every t (or t <=
                              ``horizon``): a time response, simulated per member by the
                              checker; synthesis is guided by ``|C*H*G_d*S| <= limit/κ``
                              (:mod:`qftsynth.timespecs`)
``eso_sensitivity``           ``|1/(1 + P*H1'*H2)| <= W_t``                  (3.13)
``model_matching``            ``lower <= |P*H1'*F_o/(1 + P*H1'*H2)| <= upper`` (3.15),
                              or the ratio form ``max/min <= upper/lower``     (3.16)
============================  ====================================================

Results are reported as *excess in dB*: ``20*log10(value/bound)`` for upper bounds and
``20*log10(bound/value)`` for lower bounds, so ``<= 0`` means met.  The margin kinds are lower
bounds on a margin, with the same convention: ``20*log10(g/GM)`` (the margin in dB below the
required one), ``20*log10(φ/PM)`` for the phase margin and ``20*log10(ω_min/ω_c)`` or
``20*log10(ω_c/ω_max)`` for the crossover; their results also carry the excess in the spec's own
unit (dB, degrees, rad/s), see :class:`qftsynth.check.SpecResult`.

References
----------
- Horowitz, I. M. and Sidi, M. (1972). Synthesis of feedback systems with large plant
  ignorance for prescribed time-domain tolerances. *Int. J. Control* 16(2), 287-309.
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*. PhD
  dissertation, Case Western Reserve University, eqs. (3.13)-(3.19).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np

from ._validate import any_spec_key, did_you_mean, finite_number, unknown_key
from .errors import InputError
from .expr import Expression, parse_expression
from .timespecs import DISTURBANCE_STEP_KEYS, DisturbanceStep

# the weights lived here; their importers may still name this module
from .weights import MemberWeights, ParameterWeight, Weight, parse_weight
from .weights import Tabulated as Tabulated

__all__ = [
    "Spec",
    "SpecKind",
    "LoopMap",
    "KindInfo",
    "KINDS",
    "kind_info",
    "SPEC_KINDS",
    "QFT_KINDS",
    "ESO_KINDS",
    "parse_band",
    "CrossoverBounds",
    "MARGIN_KINDS",
    "TIME_DOMAIN_KINDS",
    "excess_upper_db",
    "excess_lower_db",
]


class SpecKind(StrEnum):
    """The kinds of :class:`Spec` (a member equals its name: ``SpecKind.TRACKING ==
    "tracking"``); the file's ``step`` and ``steady_state_error`` are translated into
    ``tracking`` and ``output_disturbance`` (:data:`TIME_KINDS`)."""

    STABILITY = "stability"
    OUTPUT_DISTURBANCE = "output_disturbance"
    INPUT_DISTURBANCE = "input_disturbance"
    CONTROL_EFFORT = "control_effort"
    TRACKING = "tracking"
    REFERENCE_EFFORT = "reference_effort"
    GENERAL = "general"
    DISTURBANCE_RMS = "disturbance_rms"
    ROBUST_PERFORMANCE = "robust_performance"
    GAIN_MARGIN = "gain_margin"
    PHASE_MARGIN = "phase_margin"
    CROSSOVER = "crossover"
    DISTURBANCE_STEP = "disturbance_step"
    ESO_SENSITIVITY = "eso_sensitivity"
    MODEL_MATCHING = "model_matching"


class LoopMap(StrEnum):
    """The closed-loop map whose magnitude a kind bounds at every plant and frequency.

    With ``L = P·C·H`` and ``S = 1/(1 + L)`` (C the total controller ``H1'·(F_o·C_o + H2)``
    on the ESO loop).  The checker (:mod:`qftsynth.check`), the synthesis rows
    (:mod:`qftsynth.synth`) and the Nichols bounds (:mod:`qftsynth.bounds`) each evaluate a map
    their own way; the table :data:`KINDS` only says which map a kind is about.
    """

    T = "T"
    """``L/(1 + L)``, the complementary sensitivity."""
    S = "S"
    """``1/(1 + L)``, the sensitivity."""
    PS = "P·S"
    """Input disturbance to output."""
    CS = "C·S"
    """Sensor noise to the command (``C_total·S`` on the ESO loop)."""
    FCS = "F·C·S"
    """Reference to the command, through the prefilter F."""
    FPCS = "F·P·C·S"
    """Reference to output, through the prefilter F (``P·C·S`` in the spread form)."""
    GENERAL = "(a + b·C)/(c + d·C)"
    """The user's Möbius map of C, coefficients in s, P and H."""
    ESO_S = "1/(1 + P·H1'·H2)"
    """Sensitivity of the ESO's inner loop (3.13)."""
    ESO_MM = "P·H1'·F_o/(1 + P·H1'·H2)"
    """Model matching of the ESO loop (3.15)."""


@dataclass(frozen=True)
class KindInfo:
    """What one spec kind is: the row of :data:`KINDS` that the parser, the checker, the
    synthesis and the reports read instead of testing the kind's name.

    Attributes
    ----------
    kind : SpecKind
    family : {"loop", "margin", "time_domain", "eso"}
        ``loop``: a closed-loop magnitude (or a quantity of several: an RMS, a weighted sum)
        per frequency; ``margin``: a property of the loop's crossings (:data:`MARGIN_KINDS`);
        ``time_domain``: a simulated time response (:data:`TIME_DOMAIN_KINDS`); ``eso``: a
        magnitude of the ESO loop (:data:`ESO_KINDS`).
    side : {"upper", "two_sided", "margin"}
        ``upper``: one upper bound (``bound``; ``robust_performance`` bounds its sum by 1,
        ``disturbance_step`` its peak by ``limit``); ``two_sided``: ``lower`` and/or
        ``upper`` and the ``spread`` form; ``margin``: a lower bound on a margin or the
        crossover's interval.
    map : LoopMap or None
        The one closed-loop map bounded per frequency; None where the quantity is not one map
        (an RMS integral, the robust-performance sum, crossings, a time response).
    quantity : str
        The bounded quantity as reports write it.
    keys : tuple of str
        The keys a ``[[spec]]`` table of the kind takes (what an unknown-key message lists).
    prefilter : bool
        Whether the map passes through the prefilter F (F·C·S, F·P·C·S): its rows need F(jω),
        and a free F leaves the condition to the prefilter stage.
    not_with_eso : str
        Why the kind is not available with ``[eso]``; '' where it is.
    """

    kind: SpecKind
    family: Literal["loop", "margin", "time_domain", "eso"]
    side: Literal["upper", "two_sided", "margin"]
    map: LoopMap | None
    quantity: str
    keys: tuple[str, ...]
    prefilter: bool = False
    not_with_eso: str = ""

    @property
    def two_sided(self) -> bool:
        """Bounded by ``lower`` and/or ``upper`` (tracking, model matching)."""
        return self.side == "two_sided"


RP_KEYS = ("w1", "w2", "evaluate")
"""Keys of the ``robust_performance`` kind: its two weights and where a disk set is evaluated."""
RP_EVALUATE = ("worst_case", "nominal")
"""``evaluate`` of ``robust_performance``: the worst case over every disk of a disk set, or the
maps of the disks' centres only (the two agree on a set without disks)."""
GENERAL_KEYS = ("a", "b", "c", "d")
"""Coefficients of the ``general`` kind: the map ``(a + b*C)/(c + d*C)``."""
RMS_KEYS = ("disturbance", "reference")
"""Keys of the ``disturbance_rms`` kind: the disturbance path and the reference controller."""
MAGNITUDE_KEYS = ("kind", "bound", "lower", "upper", "form", "band", "name")
"""Keys every magnitude kind of a ``[[spec]]`` table is read with (its own come after)."""

Form = Literal["bounds", "spread"]
"""``form`` of a two-sided spec: both bounds on every plant, or the spread over the plants."""

_K = SpecKind
_GM_KEYS = ("kind", "value", "unit", "name")
KINDS: Mapping[SpecKind, KindInfo] = {
    info.kind: info
    for info in (
        KindInfo(_K.STABILITY, "loop", "upper", LoopMap.T, "|T|", MAGNITUDE_KEYS),
        KindInfo(_K.OUTPUT_DISTURBANCE, "loop", "upper", LoopMap.S, "|S|", MAGNITUDE_KEYS),
        KindInfo(_K.INPUT_DISTURBANCE, "loop", "upper", LoopMap.PS, "|P·S|", MAGNITUDE_KEYS),
        KindInfo(_K.CONTROL_EFFORT, "loop", "upper", LoopMap.CS, "|C·S|", MAGNITUDE_KEYS),
        KindInfo(
            _K.TRACKING,
            "loop",
            "two_sided",
            LoopMap.FPCS,
            "|F·P·C·S|",
            MAGNITUDE_KEYS,
            prefilter=True,
        ),
        KindInfo(
            _K.REFERENCE_EFFORT,
            "loop",
            "upper",
            LoopMap.FCS,
            "|F·C·S|",
            MAGNITUDE_KEYS,
            prefilter=True,
        ),
        KindInfo(
            _K.GENERAL,
            "loop",
            "upper",
            LoopMap.GENERAL,
            "|(a + b·C)/(c + d·C)|",
            MAGNITUDE_KEYS + GENERAL_KEYS,
            not_with_eso="the ESO loop has its own reference and effort paths",
        ),
        KindInfo(_K.DISTURBANCE_RMS, "loop", "upper", None, "rms(D·S)", MAGNITUDE_KEYS + RMS_KEYS),
        KindInfo(
            _K.ROBUST_PERFORMANCE,
            "loop",
            "upper",
            None,
            "|W1·S| + |W2·T|",
            MAGNITUDE_KEYS + RP_KEYS,
            not_with_eso="bound |S| and |T| of the ESO loop instead",
        ),
        KindInfo(_K.GAIN_MARGIN, "margin", "margin", None, "gain margin", _GM_KEYS),
        KindInfo(_K.PHASE_MARGIN, "margin", "margin", None, "phase margin", _GM_KEYS),
        KindInfo(
            _K.CROSSOVER, "margin", "margin", None, "gain crossover", ("kind", "min", "max", "name")
        ),
        KindInfo(
            _K.DISTURBANCE_STEP,
            "time_domain",
            "upper",
            None,
            "peak of the step response",
            DISTURBANCE_STEP_KEYS,
        ),
        KindInfo(
            _K.ESO_SENSITIVITY, "eso", "upper", LoopMap.ESO_S, "|1/(1+P·H1'·H2)|", MAGNITUDE_KEYS
        ),
        KindInfo(
            _K.MODEL_MATCHING,
            "eso",
            "two_sided",
            LoopMap.ESO_MM,
            "|P·H1'·Fo/(1+P·H1'·H2)|",
            MAGNITUDE_KEYS,
        ),
    )
}
"""Every spec kind's definition (:class:`KindInfo`), keyed by :class:`SpecKind` (a plain
string looks a kind up too), in the order the kinds are listed to the user."""


def kind_info(kind: str) -> KindInfo:
    """The definition of the spec kind named ``kind``.

    Parameters
    ----------
    kind : str
        A spec kind (``"stability"``, ``"tracking"``, …; :data:`SPEC_KINDS`).

    Returns
    -------
    KindInfo
        Its entry of :data:`KINDS`.

    Raises
    ------
    ValueError
        For an unknown kind.
    """
    return KINDS[SpecKind(kind)]


def _kinds(*families: str) -> tuple[str, ...]:
    return tuple(k.value for k, info in KINDS.items() if info.family in families)


MARGIN_KINDS = _kinds("margin")
"""Kinds on the crossings of the loop ``L = P·C·H`` rather than on a closed-loop magnitude:
the checker evaluates them from the crossings of every sampled loop, synthesis by rows that
exclude disks around the margins' segment and arc of the Nichols chart (gain and phase
margin) or bound ``|L|`` on either side of the crossover bounds."""
TIME_DOMAIN_KINDS = _kinds("time_domain")
"""Kinds on a time response (:class:`qftsynth.timespecs.DisturbanceStep`): the checker
simulates every member's closed loop; synthesis sees a frequency-domain surrogate only."""
QFT_KINDS = _kinds("loop", "margin", "time_domain")
"""The kinds of a problem's ``[[spec]]`` tables (the ESO kinds are in ``[[eso.spec]]``)."""
ESO_KINDS = _kinds("eso")
SPEC_KINDS = QFT_KINDS + ESO_KINDS

_TINY = 1e-300


@dataclass(frozen=True)
class CrossoverBounds:
    """Bounds on the gain crossovers of the loop ``L = P·C·H`` (``kind = "crossover"``).

    ``lower``: ``|L(jω)| ≥ 1`` for every ω ≤ ``lower`` (the lowest gain crossover is at least
    ``lower``); ``upper``: ``|L(jω)| ≤ 1`` for every ω ≥ ``upper`` (the highest at most
    ``upper``).  Each is one value for every member, or one per model of a model list, in the
    order of ``[plant] models``.

    Attributes
    ----------
    lower, upper : tuple of float or None
        rad/s: one value, or one per model for the keys in ``lists``.
    lists : tuple of str
        The keys (``"min"``, ``"max"``) the file gave as a list, one value per model.
    """

    lower: tuple[float, ...] | None = None
    upper: tuple[float, ...] | None = None
    lists: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.lower is None and self.upper is None:
            raise InputError("a crossover spec needs min and/or max (rad/s)", key="min")
        for key, v in (("min", self.lower), ("max", self.upper)):
            if v is None:
                continue
            if not v or any(not (math.isfinite(x) and x > 0) for x in v):
                raise InputError(
                    "must be a positive frequency in rad/s (or one per model)", key=key
                )
            if key not in self.lists and len(v) != 1:
                raise InputError("one value, or a list with one per model", key=key)
        if self.lower is not None and self.upper is not None:
            lo, hi = self.lower, self.upper
            if len(lo) != len(hi) and 1 not in (len(lo), len(hi)):
                raise InputError(
                    f"min has {len(lo)} values and max {len(hi)}: give one per "
                    "model in both (or one number)",
                    key="max",
                )
            n = max(len(lo), len(hi))
            lo, hi = (lo * n if len(lo) == 1 else lo), (hi * n if len(hi) == 1 else hi)
            for i, (a, b) in enumerate(zip(lo, hi, strict=True)):
                if not a < b:
                    where = f" (model {i})" if n > 1 else ""
                    raise InputError(
                        f"min {a:g} rad/s must be below max {b:g} rad/s{where}", key="min"
                    )

    @property
    def per_member(self) -> bool:
        """Whether a bound is given per model."""
        return bool(self.lists)

    def for_members(self, members: np.ndarray | None, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` per row, shape ``(n,)``: 0 where there is no lower bound and
        ``inf`` where there is no upper one.  ``members`` maps the rows to their models (needed
        for a per-model list)."""

        def one(key: str, v: tuple[float, ...] | None, empty: float) -> np.ndarray:
            if v is None:
                return np.full(n, empty)
            if key not in self.lists:
                return np.full(n, v[0])
            if members is None:
                raise ValueError("a per-model crossover bound needs the model of every row")
            return np.asarray(v, dtype=float)[np.asarray(members, dtype=int)]

        return one("min", self.lower, 0.0), one("max", self.upper, math.inf)

    def describe(self) -> str:
        def fmt(key: str, v: tuple[float, ...]) -> str:
            return (
                "[" + ", ".join(f"{x:g}" for x in v) + "] (per model)"
                if key in self.lists
                else f"{v[0]:g}"
            )

        parts = []
        if self.lower is not None:
            parts.append(f"ω_c ≥ {fmt('min', self.lower)} rad/s")
        if self.upper is not None:
            parts.append(f"ω_c ≤ {fmt('max', self.upper)} rad/s")
        return " and ".join(parts)

    def to_json(self) -> dict:
        out: dict = {}
        for key, v in (("min", self.lower), ("max", self.upper)):
            if v is not None:
                out[key] = list(v) if key in self.lists else v[0]
        return out


@dataclass(frozen=True)
class Spec:
    """One specification of a problem.

    Attributes
    ----------
    kind : str
        One of :data:`SPEC_KINDS`.
    bound : Weight, MemberWeights or None
        Upper bound (all kinds but ``tracking``/``model_matching``); a
        :class:`MemberWeights` holds one per member of a model list.
    lower, upper : Weight or None
        Bounds of ``tracking`` and ``model_matching``.
    form : {"bounds", "spread"}
        ``tracking``/``model_matching``: check the two bounds on every plant (``bounds``) or the
        spread over plants against ``|upper|/|lower|`` (``spread``, eq. 3.16's ratio form).
    band : (float, float) or None
        Frequency band (rad/s) where the spec applies; None for all frequencies.
    name : str
        Label used in tables (defaults to the kind and its index).
    coefficients : tuple of Expression or None
        ``general`` only: ``(a, b, c, d)`` of the map ``(a + b*C)/(c + d*C)``, expressions in
        ``s``, the plant member's response ``P`` (affine in it) and the sensor ``H``.
    disturbance : Weight, MemberWeights or None
        ``disturbance_rms`` only: ``|D(jω)|``, the open-loop path from a unit white-noise
        source to the output (one per model of a model list, or one for all).
    reference : Expression or None
        ``disturbance_rms`` only: the reference controller ``C_ref(s)`` whose RMS the bound
        (a constant ratio) is relative to.
    value : float or None
        ``gain_margin``: the required margin as a factor ``g > 1`` (the file may give it in
        dB); ``phase_margin``: the required margin in degrees, in (0, 180).
    crossover : CrossoverBounds or None
        ``crossover`` only: the bounds on the gain crossovers.
    w1, w2 : Weight, MemberWeights, ParameterWeight or None
        ``robust_performance`` only: the weights of ``|W1·S| + |W2·T| <= 1``.
    evaluate : {"worst_case", "nominal"}
        ``robust_performance`` only: on a disk set, the worst case over every disk (default)
        or the maps of the disks' centres.
    """

    kind: str
    bound: Weight | MemberWeights | ParameterWeight | None = None
    lower: Weight | None = None
    upper: Weight | None = None
    form: Form = "bounds"
    band: tuple[float, float] | None = None
    name: str = ""
    coefficients: tuple[Expression, Expression, Expression, Expression] | None = None
    origin: str = ""
    """How a time-domain spec was translated into this one (``kind = "step"`` or
    ``"steady_state_error"`` in the file; :mod:`qftsynth.timespecs`), for reports."""
    steady_state: tuple[int, float] | None = None
    """``(k, ε)`` of a steady-state error spec: the checker also evaluates ``e_ss`` for the
    input of order k (0 step, 1 ramp, 2 parabola) exactly and compares it with ε."""
    disturbance: Weight | MemberWeights | ParameterWeight | None = None
    reference: Expression | None = None
    value: float | None = None
    crossover: CrossoverBounds | None = None
    w1: Weight | MemberWeights | ParameterWeight | None = None
    w2: Weight | MemberWeights | ParameterWeight | None = None
    evaluate: str = "worst_case"
    disturbance_step: DisturbanceStep | None = None
    """``disturbance_step`` only: the time-domain limit (:class:`~qftsynth.timespecs.
    DisturbanceStep`: G_d, signal, limit, horizon, surrogate safety factor)."""

    def __post_init__(self):
        if self.kind not in SPEC_KINDS:
            raise InputError(
                f"unknown spec kind {self.kind!r}; expected one of "
                f"{', '.join(SPEC_KINDS)}{did_you_mean(self.kind, SPEC_KINDS)}",
                key="kind",
            )
        info = self.info
        if self.kind == SpecKind.ROBUST_PERFORMANCE:
            self._check_robust_performance()
            return
        for k in ("w1", "w2"):
            if getattr(self, k) is not None:
                raise InputError(f"{k} applies only to kind robust_performance", key=k)
        if self.evaluate != "worst_case":
            raise InputError("evaluate applies only to kind robust_performance", key="evaluate")
        if (info.family == "time_domain") != (self.disturbance_step is not None):
            raise InputError(
                "the time-domain limit (disturbance, signal, limit) belongs to "
                "(and is needed by) kind disturbance_step",
                key="kind",
            )
        if info.family == "time_domain":
            self._check_time_domain()
            return
        if info.family == "margin":
            self._check_margin()
            return
        if self.value is not None or self.crossover is not None:
            raise InputError(
                "value and min/max belong to the margin and crossover kinds", key="value"
            )
        if info.two_sided:
            if self.bound is not None:
                raise InputError(f"{self.kind} takes lower/upper, not bound", key="bound")
            if self.lower is None and self.upper is None:
                raise InputError(f"{self.kind} needs lower and/or upper", key="upper")
            if self.form == "spread" and (self.lower is None or self.upper is None):
                raise InputError("the spread form needs both lower and upper", key="form")
        else:
            if self.bound is None:
                raise InputError(f"{self.kind} needs a bound", key="bound")
            if self.lower is not None or self.upper is not None:
                raise InputError(f"{self.kind} takes bound, not lower/upper", key="lower")
            if self.form != "bounds":
                raise InputError("form applies only to tracking and model_matching", key="form")
        if (info.map is LoopMap.GENERAL) != (self.coefficients is not None):
            raise InputError(
                "the coefficients a, b, c, d belong to (and are needed by) kind general", key="a"
            )
        rms = self.kind == SpecKind.DISTURBANCE_RMS
        if rms != (self.disturbance is not None) or rms != (self.reference is not None):
            raise InputError(
                "disturbance and reference belong to (and are needed by) kind disturbance_rms",
                key="disturbance",
            )
        if rms and not (isinstance(self.bound, Weight) and isinstance(self.bound.value, float)):
            raise InputError(
                "the bound of disturbance_rms is a constant ratio (e.g. 0.5: half "
                "the reference controller's RMS)",
                key="bound",
            )
        for k in ("lower", "upper"):
            if getattr(getattr(self, k), "per_member", False):
                # the prefilter stage and the spread form compare members with one another
                raise InputError(
                    "per-member bounds (a list, or a function of the family "
                    "parameters) are supported for bound, not for lower/upper",
                    key=k,
                )
        if getattr(self.bound, "per_member", False) and info.family == "eso":
            raise InputError(
                "per-member bounds (a list, or a function of the family "
                "parameters) are not supported for ESO specs",
                key="bound",
            )
        if self.form not in ("bounds", "spread"):
            raise InputError(f"form must be 'bounds' or 'spread', got {self.form!r}", key="form")
        if self.band is not None:
            lo, hi = self.band
            # hi = inf is an open band "ω >= lo": the checker verifies it up to its grid end
            if not np.isfinite(lo) or np.isnan(hi) or hi == -np.inf or lo < 0 or lo >= hi:
                raise InputError(
                    f"band [{lo}, {hi}] must satisfy 0 <= lo < hi (hi may be inf)", key="band"
                )

    def _check_robust_performance(self) -> None:
        """``|W1·S| + |W2·T| <= 1``: both weights, no bound of its own (the sum is bounded by
        1), and a band as the other magnitude kinds."""
        for key in (
            "bound",
            "lower",
            "upper",
            "coefficients",
            "disturbance",
            "reference",
            "value",
            "crossover",
            "steady_state",
        ):
            if getattr(self, key) is not None:
                raise InputError(
                    f"{key} does not apply to kind robust_performance (it bounds "
                    "|W1·S| + |W2·T| by 1: scale w1 and w2 instead)",
                    key=key,
                )
        for key in ("w1", "w2"):
            if getattr(self, key) is None:
                raise InputError(
                    "missing: kind robust_performance needs w1 and w2 (|W1·S| + |W2·T| <= 1)",
                    key=key,
                )
        if self.form != "bounds":
            raise InputError("form applies only to tracking and model_matching", key="form")
        if self.evaluate not in RP_EVALUATE:
            raise InputError(
                f"must be one of {', '.join(RP_EVALUATE)}, got {self.evaluate!r}", key="evaluate"
            )
        if self.band is not None:
            lo, hi = self.band
            if not np.isfinite(lo) or np.isnan(hi) or hi == -np.inf or lo < 0 or lo >= hi:
                raise InputError(
                    f"band [{lo}, {hi}] must satisfy 0 <= lo < hi (hi may be inf)", key="band"
                )

    def robust_performance_value(
        self, S: np.ndarray, T: np.ndarray, omega: np.ndarray, members: np.ndarray | None = None
    ) -> np.ndarray:
        """``|W1·S| + |W2·T|`` per (plant, frequency) for responses ``S``, ``T``
        (n_plants, n_freq) on ``omega``; ``members`` maps the rows to their members (for
        per-member weights).  Non-finite values (a pole on the axis) are ``inf``."""
        if self.w1 is None or self.w2 is None:
            raise ValueError(f"{self.kind} has no weights w1, w2 (robust_performance only)")
        w = np.asarray(omega, dtype=float).ravel()
        w1 = self.w1.magnitude_for(w, members)
        w2 = self.w2.magnitude_for(w, members)
        with np.errstate(all="ignore"):
            v = w1 * np.abs(S) + w2 * np.abs(T)
        return np.where(np.isnan(v), np.inf, v)

    def _check_margin(self) -> None:
        """A margin or crossover spec: only its own fields, no band (a property of the whole
        loop), and a meaningful value."""
        for key in (
            "bound",
            "lower",
            "upper",
            "coefficients",
            "disturbance",
            "reference",
            "steady_state",
        ):
            if getattr(self, key) is not None:
                raise InputError(f"{key} does not apply to kind {self.kind}", key=key)
        if self.band is not None:
            raise InputError(
                f"{self.kind} is a property of the whole loop (its crossings), "
                "not of a band: remove band",
                key="band",
            )
        if self.form != "bounds":
            raise InputError("form applies only to tracking and model_matching", key="form")
        if self.kind == "crossover":
            if self.value is not None:
                raise InputError("crossover takes min and/or max (rad/s), not value", key="value")
            if not isinstance(self.crossover, CrossoverBounds):
                raise InputError("a crossover spec needs min and/or max (rad/s)", key="min")
            return
        if self.crossover is not None:
            raise InputError(f"min/max apply to kind crossover, not {self.kind}", key="min")
        v = self.value
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"{self.kind} needs a finite number value", key="value")
        if self.kind == "gain_margin" and not 1.0 < v <= GM_MAX:
            raise InputError(
                f"a gain margin is a factor in (1, {GM_MAX:g}] (0 to "
                f"{20 * math.log10(GM_MAX):g} dB), got {v:g}",
                key="value",
            )
        if self.kind == "phase_margin" and not 0.0 < v < 180.0:
            raise InputError(f"a phase margin is in (0, 180) degrees, got {v:g}", key="value")
        object.__setattr__(self, "value", float(v))

    def _check_time_domain(self) -> None:
        """A ``disturbance_step`` spec: only its own fields and no band (a time response;
        ``horizon`` limits the time window instead)."""
        for key in (
            "bound",
            "lower",
            "upper",
            "coefficients",
            "disturbance",
            "reference",
            "value",
            "crossover",
            "steady_state",
            "w1",
            "w2",
        ):
            if getattr(self, key) is not None:
                raise InputError(f"{key} does not apply to kind {self.kind}", key=key)
        if self.band is not None:
            raise InputError(
                f"{self.kind} limits a time response, not a band of "
                "frequencies: remove band (horizon limits the time window)",
                key="band",
            )
        if self.form != "bounds":
            raise InputError("form applies only to tracking and model_matching", key="form")

    @property
    def info(self) -> KindInfo:
        """The definition of the spec's kind (:data:`KINDS`)."""
        return KINDS[SpecKind(self.kind)]

    @property
    def is_time_domain(self) -> bool:
        """A spec on a time response (:data:`TIME_DOMAIN_KINDS`): simulated by the checker,
        not a closed-loop magnitude per frequency."""
        return self.info.family == "time_domain"

    @property
    def is_margin(self) -> bool:
        """A margin or crossover spec (:data:`MARGIN_KINDS`): evaluated from the loop's
        crossings, not as a closed-loop magnitude per frequency."""
        return self.info.family == "margin"

    @property
    def is_eso(self) -> bool:
        """A spec of the ESO loop (:data:`ESO_KINDS`)."""
        return self.info.family == "eso"

    @property
    def open_band(self) -> bool:
        """Whether the band has no upper end (``band = [lo, inf]``)."""
        return self.band is not None and math.isinf(self.band[1])

    @property
    def label(self) -> str:
        return self.name or self.kind

    def in_band(self, omega: np.ndarray) -> np.ndarray:
        """Boolean mask of the frequencies where the spec applies."""
        w = np.asarray(omega, dtype=float)
        if self.band is None:
            return np.ones(w.shape, dtype=bool)
        return (w >= self.band[0]) & (w <= self.band[1])

    @property
    def weights(self) -> dict[str, Weight]:
        """The spec's bounds by key (bound, lower, upper), those present."""
        return {
            k: w
            for k in ("bound", "lower", "upper", "w1", "w2")
            if (w := getattr(self, k)) is not None
        }

    def table_range(self) -> tuple[float, float] | None:
        """Frequencies where every tabulated weight of the spec is defined, or None."""
        ranges = [w.table_range for w in self.weights.values() if w.table_range is not None]
        if not ranges:
            return None
        return max(r[0] for r in ranges), min(r[1] for r in ranges)

    def formula(self) -> str:
        """The inequality in words, for reports."""
        info = self.info
        if info.family in ("margin", "time_domain"):
            # a property of the whole loop or of a time response: no band, nothing translated
            return _OWN_TEXT[info.kind](self, info.quantity)
        quantity = (
            info.quantity
            if self.coefficients is None
            else "|({} + ({})·C)/({} + ({})·C)|".format(*(e.text for e in self.coefficients))
        )
        if info.two_sided:
            lo = _magnitude_text(self.lower) if self.lower else "0"
            hi = _magnitude_text(self.upper) if self.upper else "∞"
            text = f"{lo} ≤ {quantity} ≤ {hi}"
            if self.form == "spread":
                text = f"max/min {quantity.strip('|')} ≤ {hi}/{lo}"
        elif info.kind in _OWN_TEXT:
            text = _OWN_TEXT[info.kind](self, quantity)
        else:
            text = f"{quantity} ≤ {_magnitude_text(self.bound)}"
        if self.open_band and self.band is not None:
            text += f"  for ω ≥ {self.band[0]:g} rad/s"
        elif self.band is not None:
            text += f"  for {self.band[0]:g} ≤ ω ≤ {self.band[1]:g} rad/s"
        if self.origin:
            text += f"  [translated: {self.origin}]"
        return text

    def to_json(self) -> dict:
        out: dict = {"kind": self.kind}
        for key in ("bound", "lower", "upper"):
            w = getattr(self, key)
            if w is not None:
                out[key] = w.to_json()
        if self.form != "bounds":
            out["form"] = self.form
        if self.band is not None:
            # JSON has no infinity: an open end is written as in the problem file
            out["band"] = [self.band[0], "inf" if self.open_band else self.band[1]]
        if self.name:
            out["name"] = self.name
        if self.coefficients is not None:
            out.update(zip(GENERAL_KEYS, (e.text for e in self.coefficients), strict=True))
        if self.disturbance is not None:
            out["disturbance"] = self.disturbance.to_json()
        if self.reference is not None:
            out["reference"] = self.reference.text
        if self.value is not None:
            out["value"] = self.value
        if self.crossover is not None:
            out.update(self.crossover.to_json())
        if self.disturbance_step is not None:
            out.update(self.disturbance_step.to_json())
        for key in ("w1", "w2"):
            w = getattr(self, key)
            if w is not None:
                out[key] = w.to_json()
        if self.evaluate != "worst_case":
            out["evaluate"] = self.evaluate
        return out

    def general_coefficients(
        self, P: np.ndarray, H: np.ndarray | None, omega: np.ndarray
    ) -> tuple[np.ndarray, ...]:
        """``(a, b, c, d)`` of a ``general`` spec for plant responses ``P`` (n_plants, n_freq),
        sensor response ``H`` (n_freq,) or None (H = 1), on ``omega``; each (n_plants, n_freq).
        """
        if self.coefficients is None:
            raise ValueError(f"{self.kind} has no coefficients (general only)")
        P = np.asarray(P, dtype=complex)
        env = {"P": P, "H": np.ones(P.shape[-1]) if H is None else np.asarray(H)}
        return tuple(
            np.broadcast_to(e.frequency_response(omega, {n: env[n] for n in e.parameters}), P.shape)
            for e in self.coefficients
        )

    def rms_ratio(
        self, P: np.ndarray, S: np.ndarray, omega: np.ndarray, members: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``disturbance_rms``: per plant, ``rms(D·S)/rms(D·S_ref)`` and the frequency where
        ``|D·S|²`` peaks.

        ``P`` and ``S`` are (n_plants, n_freq) on ``omega`` (ascending); the integrals
        ``∫|D·S|² dω`` are trapezoid sums over the frequencies of ``omega`` in the spec's band
        (the white-noise intensity cancels in the ratio).  ``members`` maps the rows of ``P``
        to the models of a per-member ``disturbance``.
        """
        w = np.asarray(omega, dtype=float)
        m = self.in_band(w)
        w = w[m]
        P = np.asarray(P)[:, m]
        S = np.asarray(S)[:, m]
        if self.disturbance is None or self.reference is None or w.size < 2:
            return np.full(P.shape[0], np.nan), np.full(P.shape[0], np.nan)
        if getattr(self.disturbance, "per_member", False):
            D = self.disturbance.magnitude_for(w, members)
        else:
            D = np.broadcast_to(self.disturbance.magnitude(w)[None, :], P.shape)
        with np.errstate(all="ignore"):
            s_ref = 1.0 / (1.0 + P * self.reference.frequency_response(w)[None, :])
            e = (D * np.abs(S)) ** 2
            e_ref = (D * np.abs(s_ref)) ** 2
            ratio = np.sqrt(np.trapezoid(e, w, axis=1) / np.trapezoid(e_ref, w, axis=1))
        return np.where(np.isfinite(ratio), ratio, np.inf), w[np.argmax(e, axis=1)]

    @classmethod
    def from_mapping(
        cls, raw: Mapping, *, allowed_kinds=SPEC_KINDS, base: Path | None = None
    ) -> Spec:
        """Build from a ``[[spec]]`` table (keys: kind, bound, lower, upper, form, band, name).

        ``base`` is the directory that table paths (tabulated weights) are relative to.
        """
        kind = raw.get("kind")
        if isinstance(kind, str) and kind in TIME_KINDS and TIME_KINDS[kind] in allowed_kinds:
            return _time_domain_spec(raw)
        family = KINDS[SpecKind(kind)].family if kind in SPEC_KINDS else None
        if family == "margin" and kind in allowed_kinds:
            return _margin_spec(raw)
        if family == "time_domain" and kind in allowed_kinds:
            from .timespecs import disturbance_step

            step, name = disturbance_step(raw)
            return cls(kind=SpecKind.DISTURBANCE_STEP.value, name=name, disturbance_step=step)
        if not isinstance(kind, str):
            raise InputError("missing or non-string kind", key="kind")
        if kind not in allowed_kinds:
            # the kind first: a misspelt kind would otherwise be reported against the first of
            # its own keys, as unknown to the frequency-domain kinds
            names = [
                *allowed_kinds,
                *(k for k, target in TIME_KINDS.items() if target in allowed_kinds),
            ]
            raise InputError(
                f"unknown spec kind {kind!r}; expected one of "
                f"{', '.join(names)}{did_you_mean(kind, names)}",
                key="kind",
            )
        known = _MAGNITUDE_KIND_KEYS
        # the list offered is this kind's keys (a key of another kind is caught below, with
        # its own reason); 28 keys of every kind would bury the few that apply
        own = spec_kind_keys(kind) or sorted(known)
        for key in raw:
            if key not in known:
                raise InputError(
                    unknown_key(str(key), own, valid_elsewhere=any_spec_key()), key=str(key)
                )
        band = raw.get("band")
        if band is not None:
            band = parse_band(band)
        form = raw.get("form", "bounds")
        if not isinstance(form, str):
            raise InputError("form must be a string", key="form")
        name = raw.get("name", "")
        if not isinstance(name, str):
            raise InputError("name must be a string", key="name")
        # lower/upper may come as per-member bounds here: the Spec refuses those with a reason
        weights: dict[str, Any] = {
            k: parse_weight(raw[k], key=k, base=base)
            for k in ("bound", "lower", "upper")
            if k in raw
        }
        extra: dict = {}
        for owner, (fields, misplaced) in _OWN_FIELDS.items():
            # a kind's own keys are read by its parser; another kind's are misplaced here
            if kind == owner:
                extra |= fields(raw, base)
                continue
            for k in KINDS[owner].keys[len(MAGNITUDE_KEYS) :]:
                if k in raw:
                    raise InputError(misplaced, key=k)
        return cls(
            kind=kind,
            form=cast(Form, form),  # checked by the Spec, after the kind's own fields
            band=band,
            name=name,
            **weights,
            **extra,
        )


def _general_fields(raw: Mapping, base: Path | None) -> dict:
    """``coefficients`` of a ``general`` spec from its ``a``, ``b``, ``c``, ``d``."""
    for k in ("lower", "upper"):
        if k in raw:
            raise InputError("general takes an upper bound (bound), not lower/upper", key=k)
    coefficients = tuple(_coefficient(raw, k) for k in GENERAL_KEYS)
    if _identically_zero(coefficients[2]) and _identically_zero(coefficients[3]):
        raise InputError("the denominator c + d·C is identically zero", key="c")
    return {"coefficients": coefficients}


def _rms_fields(raw: Mapping, base: Path | None) -> dict:
    """``disturbance`` and ``reference`` of a ``disturbance_rms`` spec."""
    for k in RMS_KEYS:
        if k not in raw:
            raise InputError(
                "missing: kind disturbance_rms needs disturbance (|D|, the "
                "noise-to-output path) and reference (C_ref)",
                key=k,
            )
    disturbance = parse_weight(raw["disturbance"], key="disturbance", base=base)
    ref = raw["reference"]
    if isinstance(ref, (int, float)) and not isinstance(ref, bool):
        ref = repr(float(ref))
    if not isinstance(ref, str):
        raise InputError("must be an expression in s (a string)", key="reference")
    try:
        reference = parse_expression(ref)
    except InputError as err:
        raise err.located(key_prefix="reference") from None
    if reference.parameters:
        raise InputError(
            "the reference controller has no free parameters: "
            f"{', '.join(sorted(reference.parameters))}",
            key="reference",
        )
    return {"disturbance": disturbance, "reference": reference}


def _robust_performance_fields(raw: Mapping, base: Path | None) -> dict:
    """``w1``, ``w2`` and ``evaluate`` of a ``robust_performance`` spec."""
    out: dict = {}
    for k in ("w1", "w2"):
        if k not in raw:
            raise InputError(
                "missing: kind robust_performance needs w1 and w2 (|W1·S| + |W2·T| <= 1)",
                key=k,
            )
        out[k] = parse_weight(raw[k], key=k, base=base)
    ev = raw.get("evaluate", "worst_case")
    if ev not in RP_EVALUATE:
        raise InputError(f"must be one of {', '.join(RP_EVALUATE)}, got {ev!r}", key="evaluate")
    out["evaluate"] = ev
    return out


_OWN_FIELDS = {
    SpecKind.GENERAL: (_general_fields, "coefficients a, b, c, d apply only to kind general"),
    SpecKind.DISTURBANCE_RMS: (
        _rms_fields,
        "disturbance and reference apply only to kind disturbance_rms",
    ),
    SpecKind.ROBUST_PERFORMANCE: (
        _robust_performance_fields,
        "w1, w2 and evaluate apply only to kind robust_performance",
    ),
}
"""The magnitude kinds with fields of their own (:attr:`KindInfo.keys` past the common ones):
the parser of those fields, and the message for one of their keys in a spec of another
kind."""
_MAGNITUDE_KIND_KEYS = frozenset(
    k for info in KINDS.values() if info.family in ("loop", "eso") for k in info.keys
)
"""Every key of a magnitude kind's ``[[spec]]`` table."""


def _gain_margin_text(spec: Spec, quantity: str) -> str:
    assert spec.value is not None
    return f"{quantity} ≥ {spec.value:g} ({20 * math.log10(spec.value):.4g} dB)"


def _phase_margin_text(spec: Spec, quantity: str) -> str:
    return f"{quantity} ≥ {spec.value:g}°"


def _crossover_text(spec: Spec, quantity: str) -> str:
    assert spec.crossover is not None
    return f"{quantity} {spec.crossover.describe()}"


def _disturbance_step_text(spec: Spec, quantity: str) -> str:
    assert spec.disturbance_step is not None
    return spec.disturbance_step.describe()


def _rms_text(spec: Spec, quantity: str) -> str:
    assert spec.bound is not None and spec.reference is not None
    return f"{quantity} ≤ {spec.bound.describe()} × rms(D·S_ref), C_ref = {spec.reference.text}"


def _robust_performance_text(spec: Spec, quantity: str) -> str:
    assert spec.w1 is not None and spec.w2 is not None
    return f"{quantity} ≤ 1, W1 = {spec.w1.describe()}, W2 = {spec.w2.describe()}" + (
        " (maps of the disks' centres)" if spec.evaluate == "nominal" else ""
    )


_OWN_TEXT = {
    SpecKind.GAIN_MARGIN: _gain_margin_text,
    SpecKind.PHASE_MARGIN: _phase_margin_text,
    SpecKind.CROSSOVER: _crossover_text,
    SpecKind.DISTURBANCE_STEP: _disturbance_step_text,
    SpecKind.DISTURBANCE_RMS: _rms_text,
    SpecKind.ROBUST_PERFORMANCE: _robust_performance_text,
}
""":meth:`Spec.formula` of the kinds whose inequality is not ``quantity ≤ bound`` (nor two
bounds around it), before its band and origin."""


GM_MAX = 1000.0
"""Largest gain margin a spec may ask for (60 dB): the checker resolves the phase crossovers
of a delayed loop down to ``|L| = 1/(10·g)``, and a larger requirement is not a margin but a
gain limit."""
MARGIN_KEYS = {kind: KINDS[SpecKind(kind)].keys for kind in MARGIN_KINDS}
"""Keys of each margin kind in a ``[[spec]]`` table."""
TIME_KIND_KEYS = {
    "step": ("kind", "overshoot", "settling_time", "band", "form", "name"),
    "steady_state_error": ("kind", "input", "bound", "band", "name"),
}
"""Keys of the file's time-domain kinds (:data:`TIME_KINDS`), translated before a Spec is
made."""


def spec_kind_keys(kind: str) -> tuple[str, ...] | None:
    """The keys a ``[[spec]]`` table of ``kind`` takes (None for an unknown kind): what an
    unknown-key message lists, rather than every key of every kind."""
    if kind in TIME_KIND_KEYS:
        return TIME_KIND_KEYS[kind]
    return KINDS[SpecKind(kind)].keys if kind in SPEC_KINDS else None


def _margin_spec(raw: Mapping) -> Spec:
    """A ``gain_margin``, ``phase_margin`` or ``crossover`` spec from its ``[[spec]]`` table."""
    kind = raw["kind"]
    known = MARGIN_KEYS[kind]
    for key in raw:
        if key == "band":
            raise InputError(
                f"{kind} is a property of the whole loop (its crossings), not "
                "of a band: remove band",
                key="band",
            )
        if key not in known:
            raise InputError(
                unknown_key(
                    str(key),
                    sorted(known),
                    lead=f"unknown key for kind {kind}",
                    valid_elsewhere=any_spec_key(),
                ),
                key=str(key),
            )
    name = raw.get("name", "")
    if not isinstance(name, str):
        raise InputError("name must be a string", key="name")
    if kind == "crossover":
        if "min" not in raw and "max" not in raw:
            raise InputError("missing: kind crossover needs min and/or max (rad/s)", key="min")
        given = {k: _frequencies(raw[k], k) for k in ("min", "max") if k in raw}
        bounds = CrossoverBounds(
            lower=given.get("min"),
            upper=given.get("max"),
            lists=tuple(k for k in given if isinstance(raw[k], list)),
        )
        return Spec(kind=kind, name=name, crossover=bounds)
    if "value" not in raw:
        raise InputError(
            f"missing: kind {kind} needs value ("
            + (
                'the gain margin, a factor > 1 or in dB with unit = "db")'
                if kind == "gain_margin"
                else "the phase margin in degrees)"
            ),
            key="value",
        )
    v = finite_number(raw["value"])
    if v is None:
        raise InputError(f"must be a finite number, got {raw['value']!r}", key="value")
    if kind == "phase_margin" and str(raw.get("unit", "deg")).lower() not in ("deg", "degrees"):
        # degrees only: a unit key is accepted because writing one is natural
        raise InputError(
            f'a phase margin is in degrees (unit = "deg"), got {raw["unit"]!r}', key="unit"
        )
    if kind == "gain_margin":
        unit = raw.get("unit", "abs")
        unit = unit.lower() if isinstance(unit, str) else unit  # "dB" is how it is written
        if unit not in ("abs", "db"):
            raise InputError(f'must be "abs" (a factor) or "db", got {unit!r}', key="unit")
        if unit == "db":
            if not 0 < v <= 20 * math.log10(GM_MAX):
                raise InputError(
                    f"a gain margin in dB is in (0, {20 * math.log10(GM_MAX):g}], got {v:g}",
                    key="value",
                )
            v = 10 ** (v / 20)
    return Spec(kind=kind, name=name, value=v)


def _frequencies(raw: object, key: str) -> tuple[float, ...]:
    """A crossover bound: a positive number (rad/s) or a non-empty list, one per model."""
    items = raw if isinstance(raw, list) else [raw]
    if not items:
        raise InputError("a per-model list needs one frequency per model", key=key)
    out = []
    for i, x in enumerate(items):
        v = finite_number(x)
        if v is None or v <= 0:
            where = f"{key}[{i}]" if isinstance(raw, list) else key
            raise InputError(f"must be a positive frequency in rad/s, got {x!r}", key=where)
        out.append(v)
    return tuple(out)


TIME_KINDS = {"step": "tracking", "steady_state_error": "output_disturbance"}
"""Time-domain kinds of the file and the kind each is translated into (:mod:`.timespecs`)."""


def _time_domain_spec(raw: Mapping) -> Spec:
    """A ``step`` spec as tracking bounds, a ``steady_state_error`` spec as a low-frequency
    sensitivity bound with the exact limit checked (:mod:`qftsynth.timespecs`)."""
    from .timespecs import INPUT_ORDERS, step_models

    kind = raw["kind"]
    known = TIME_KIND_KEYS[kind]
    for key in raw:
        if key not in known:
            raise InputError(
                unknown_key(
                    str(key),
                    sorted(known),
                    lead=f"unknown key for kind {kind}",
                    valid_elsewhere=any_spec_key(),
                ),
                key=str(key),
            )
    band = parse_band(raw["band"]) if "band" in raw else None
    name = raw.get("name", "")
    if not isinstance(name, str):
        raise InputError("name must be a string", key="name")
    if kind == "step":
        for key in ("overshoot", "settling_time"):
            if key not in raw:
                raise InputError("missing: kind step needs overshoot and settling_time", key=key)
        form = raw.get("form", "bounds")
        if not isinstance(form, str):
            raise InputError("form must be a string", key="form")
        m = step_models(raw["overshoot"], raw["settling_time"])
        return Spec(
            kind="tracking",
            lower=Weight(parse_expression(m.lower)),
            upper=Weight(parse_expression(m.upper)),
            form=cast(Form, form),
            band=band,
            name=name
            or f"step: overshoot ≤ {100 * m.overshoot:g} %, settling ≤ {m.settling_time:g} s",
            origin=m.describe(),
        )
    inp = raw.get("input", "step")
    if inp not in INPUT_ORDERS:
        raise InputError(f"must be one of {', '.join(INPUT_ORDERS)}, got {inp!r}", key="input")
    if "bound" not in raw:
        raise InputError("missing: the largest steady-state error ε", key="bound")
    eps = raw["bound"]
    if (
        isinstance(eps, bool)
        or not isinstance(eps, (int, float))
        or not (math.isfinite(eps) and eps > 0)
    ):
        raise InputError(
            f"must be a positive number (the largest |e_ss|), got {eps!r}", key="bound"
        )
    k = INPUT_ORDERS[inp]
    weight = (
        Weight(float(eps))
        if k == 0
        else Weight(parse_expression(f"{float(eps)!r}*s" + ("^2" if k == 2 else "")))
    )
    return Spec(
        kind="output_disturbance",
        bound=weight,
        band=band,
        name=name or f"steady-state error, {inp}: |e_ss| ≤ {eps:g}",
        origin=(
            f"steady-state error for a {inp} reference |e_ss| ≤ {eps:g}: exact "
            f"limit lim S/s^{k} checked, synthesised as |S(jω)| ≤ {eps:g}·ω^{k} "
            "below the lowest design frequency"
        ),
        steady_state=(k, float(eps)),
    )


_PROBE_S = np.array([0.37j, 2.9j, 41.0j])
_PROBE_P = np.array([0.0, 1.0, 2.0 - 1.5j, -0.4 + 3.0j])


def _coefficient(raw: Mapping, key: str) -> Expression:
    """One coefficient of a general map: an expression in s, P and H, affine in P.

    Every closed-loop map of a SISO loop is a Möbius map of P, i.e. its coefficients are affine
    in P; the exact worst case over a disk of plants (checker and synthesis) relies on it.
    """
    if key not in raw:
        raise InputError(
            "missing: kind general needs a, b, c and d of (a + b·C)/(c + d·C)", key=key
        )
    text = raw[key]
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        v = finite_number(text)
        if v is None:
            raise InputError(f"must be finite, got {text}", key=key)
        text = repr(float(v))
    if not isinstance(text, str):
        raise InputError("must be an expression in s, P and H (or a number)", key=key)
    try:
        e = parse_expression(text)
    except InputError as err:
        raise err.located(key_prefix=key) from None
    extra = [p for p in e.parameters if p not in ("P", "H")]
    if extra:
        raise InputError(
            f"unknown symbol {extra[0]!r}: a coefficient may use s, P (the plant) "
            "and H (the sensor) only",
            key=key,
        )
    env = {"P": _PROBE_P[:, None], "H": np.array(1.3 - 0.2j)}
    with np.errstate(all="ignore"):
        vals = np.broadcast_to(
            e.evaluate(_PROBE_S[None, :], {n: env[n] for n in e.parameters}),
            (_PROBE_P.size, _PROBE_S.size),
        )
    if not np.all(np.isfinite(vals)):
        raise InputError(
            "is not finite at test points (a pole on the imaginary axis or a division by P?)",
            key=key,
        )
    affine = vals[0] + _PROBE_P[:, None] * (vals[1] - vals[0])
    if np.max(np.abs(vals - affine)) > 1e-9 * max(1.0, float(np.max(np.abs(vals)))):
        raise InputError(
            "must be affine in P (of the form x + y·P): every closed-loop map is a "
            "Möbius map of the plant",
            key=key,
        )
    return e


def _identically_zero(e: Expression) -> bool:
    env = {"P": _PROBE_P[:, None], "H": np.array(1.3 - 0.2j)}
    with np.errstate(all="ignore"):
        v = e.evaluate(_PROBE_S[None, :], {n: env[n] for n in e.parameters})
    return bool(np.all(v == 0))


def parse_band(raw: object, key: str = "band") -> tuple[float, float]:
    """A spec's frequency band from its TOML value.

    Parameters
    ----------
    raw : object
        ``[lo, hi]`` in rad/s; ``hi`` may be ``inf`` (TOML float) or ``"inf"`` (open band);
        or a table ``{ min = lo, max = hi }`` with either key optional (no ``max``: an open
        band).
    key : str
        The key errors name.

    Returns
    -------
    tuple of float
        ``(lo, hi)``.

    Raises
    ------
    InputError
        For anything else (other strings, booleans, a wrong length); the ordering and sign
        checks are made by :class:`Spec`.
    """

    def number(x: object) -> float:
        if isinstance(x, str) and x.strip().lower() in ("inf", "+inf"):
            return math.inf
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise InputError(
                f'band must be [lo, hi] in rad/s (hi may be "inf"), got {x!r}', key=key
            )
        return float(x)

    if isinstance(raw, dict):
        # { min = 10 } is ω >= 10, { max = 5 } is ω <= 5, both a closed band
        extra = [k for k in raw if k not in ("min", "max")]
        if extra or not raw:
            raise InputError("a band table takes min and/or max (rad/s)", key=key)
        lo = number(raw.get("min", 0.0))
        hi = number(raw["max"]) if "max" in raw else math.inf
        if math.isinf(lo):
            raise InputError("min must be finite", key=key)
        return lo, hi
    if not isinstance(raw, list) or len(raw) != 2:
        raise InputError(
            'band must be [lo, hi] in rad/s (hi may be "inf") or { min = lo, max = hi }', key=key
        )
    lo, hi = number(raw[0]), number(raw[1])
    if math.isinf(lo):
        raise InputError("the lower end of a band must be finite (use 0 for no lower end)", key=key)
    return lo, hi


def _magnitude_text(weight) -> str:
    """A bound as a report writes it: ``|W|`` for a weight in s, the number or the table as
    written otherwise (``|T| ≤ 1.3``, not ``|T| ≤ |1.3|``)."""
    value = getattr(weight, "value", None)
    if isinstance(value, Expression) and value.depends_on_s:
        return f"|{weight.describe()}|"
    return weight.describe()


def excess_upper_db(value: np.ndarray, bound: np.ndarray | float) -> np.ndarray:
    """``20*log10(|value|/bound)``: positive where an upper bound is exceeded.

    Parameters
    ----------
    value : ndarray
        Complex (or real) values of a closed-loop map.
    bound : ndarray or float
        The upper bound's magnitude, broadcast against ``value``.

    Returns
    -------
    ndarray
        The excess in dB (≤ 0: met).
    """
    with np.errstate(divide="ignore"):
        return 20.0 * (np.log10(np.maximum(np.abs(value), _TINY)) - np.log10(bound))


def excess_lower_db(value: np.ndarray, bound: np.ndarray | float) -> np.ndarray:
    """``20*log10(bound/|value|)``: positive where a lower bound is not reached.

    Parameters
    ----------
    value : ndarray
        Complex (or real) values of a closed-loop map.
    bound : ndarray or float
        The lower bound's magnitude, broadcast against ``value``.

    Returns
    -------
    ndarray
        The excess in dB (≤ 0: met).
    """
    with np.errstate(divide="ignore"):
        return 20.0 * (np.log10(bound) - np.log10(np.maximum(np.abs(value), _TINY)))
