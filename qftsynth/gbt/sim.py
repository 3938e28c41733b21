"""Discrete-time comparison simulations of position-loop designs (dissertation §3.2.3).

Plant interface
---------------
A continuous :class:`control.StateSpace` with inputs ``["rate_cmd", "torque"]`` and outputs
``["encoder", "tip_accel"]`` — the interface of ``qftsynth.gbt.position_loop(axis, elevation)``.
(Unlabelled 2×2 systems are read in that order.)  It is sampled by ZOH at ``Ts`` (the servo's
D/A holds the rate command; the disturbance torques below are generated as sample-and-hold
sequences, so ZOH is exact for them too).

Controllers (``Ts = 0.02 s``, the GBT position-loop rate)
---------------------------------------------------------
* :class:`TwoDofDesign` — SISO ``u = C·(F·r − y)``.  C and F are either continuous, then
  sampled by **Tustin** (stability-preserving, frequency-response warp ``(ωTs)²/12`` ≈ 3e-4 at
  the ~1 rad/s crossover — a ZOH of a *controller* would add half a sample of lag that no real
  implementation has), or already discrete with ``dt = Ts`` such as the legacy PID (3.17),
  :func:`legacy_pid`, used as it is.
* :class:`EsoDesign` — ESO + F_o + C_o + F, realised by :func:`qftsynth.eso.discrete_eso_controller`
  (the discrete observer block; its exact structure is documented in :mod:`qftsynth.eso`).

Both become one discrete block with inputs ``[r, y]`` and output ``u`` (= ``rate_cmd``); the
closed loop with inputs ``[r, torque]`` and outputs ``[encoder, tip_accel, u]`` is built by
:func:`control.interconnect` and simulated by :func:`control.forced_response`.

Scenarios
---------
Position step
    ``r`` = step of ``amplitude`` at t = 0 (default 1, plant output units), 60 s.  Metrics:
    overshoot in % of the commanded step, 2 % settling time (first time after which
    ``|y − r|`` stays within 2 % of the step), peaks of ``|tip_accel|`` and ``|u|``.
Track-joint torque disturbance (Fig. 1.2, Fig. 3.13b)
    Fig. 1.2 shows isolated encoder-error events at t = 460 s and 690 s while the azimuth moves
    at 0.04 deg/s: the joints are 230 s ≈ 9.2° of azimuth apart, far longer than any
    closed-loop transient, so one event is simulated on its own.  At 0.04 deg/s a wheel on the
    GBT's azimuth track (≈ 64 m diameter — public GBT data, not from the dissertation) rolls at
    ≈ 22 mm/s, so crossing a joint of a few millimetres to centimetres takes of the order of a
    second.  Fig. 1.2 gives the event's timing, not its torque; the shape below is our
    assumption.  We model the event as a *smoothed torque step-and-release* at the plant's
    torque input: a raised-cosine rise over ``rise`` = 0.5 s, a hold of ``hold`` = 0.5 s, a
    raised-cosine release over ``fall`` = 0.5 s, starting at ``t_start`` = 1 s, amplitude
    ``amplitude`` (default 1 torque unit; every comparison is relative).  Its jerk is bounded
    and non-zero only during rise and release — the "track joint jerk" of §3.2.3.  The window
    is 40 s.  Metrics: peak and RMS encoder error (``r − encoder``, r = 0), peak and RMS tip
    acceleration and controller output.
    See :func:`track_joint_torque`.
Wind torque (3.22)
    Unit-variance white noise (``numpy.random.default_rng(seed).standard_normal``), one sample
    per ``Ts`` and held, through ``H(s)`` of (3.22) sampled by ZOH (exact for a held input),
    times ``scale``, at the torque input.  The first ``warmup`` = 100 s (7 time constants of
    H's slowest pole, 0.070 rad/s) are simulated but excluded from the metrics; the metric
    window is ``duration`` = 300 s.  Metrics: RMS encoder error, RMS tip acceleration, RMS and
    peak controller output.  Deterministic per seed; the same seed gives every design the same
    wind.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import control
import numpy as np

from qftsynth.errors import InputError, InputTypeError
from qftsynth.eso import ExtendedStateObserver, discrete_eso_controller

# one sampling rule for every block: the observer's own
from qftsynth.eso.observer import _discrete_siso as _sampled_siso

from .model import TS, load_data, pid_backward_euler, wind_filter

__all__ = [
    "TS",
    "TwoDofDesign",
    "EsoDesign",
    "from_design",
    "legacy_pid",
    "controller_block",
    "closed_loop",
    "track_joint_torque",
    "wind_torque",
    "step_metrics",
    "StepMetrics",
    "DisturbanceMetrics",
    "WindMetrics",
    "SimResult",
    "simulate_step",
    "simulate_track_joint",
    "simulate_wind",
    "discrete_stable",
    "simulate_all",
    "ComparisonRow",
    "comparison_table",
    "format_comparison_table",
]


# --------------------------------------------------------------------------- designs


@dataclass(frozen=True)
class TwoDofDesign:
    """SISO two-degree-of-freedom law ``u = C·(F·r − y)``.

    Parameters
    ----------
    name : str
        Label used in tables and plots.
    controller : control.TransferFunction or control.StateSpace
        C, continuous or discrete with ``dt = Ts``.
    prefilter : LTI or float
        F (default 1).
    """

    name: str
    controller: Any
    prefilter: Any = 1.0


@dataclass(frozen=True)
class EsoDesign:
    """ESO design: ``u = H1'·(F_o·C_o·(F·r − y) − H2·y)`` (docs/architecture.md#the-linear-eso).

    Parameters
    ----------
    name : str
        Label.
    eso : ExtendedStateObserver
        The observer (order, b0, ω0).
    controller : LTI
        Outer controller C_o.
    feedforward : LTI or float
        ESO feed-forward F_o (the notch), default 1.
    prefilter : LTI or float
        Prefilter F, default 1.
    """

    name: str
    eso: ExtendedStateObserver
    controller: Any
    feedforward: Any = 1.0
    prefilter: Any = 1.0


def legacy_pid(axis: str, Ts: float = TS) -> TwoDofDesign:
    """The GBT legacy position PID (3.17) for ``axis`` ``"az"`` or ``"el"`` (F = 1); gains from
    ``qftsynth/gbt/data/controllers.toml``."""
    if axis not in ("az", "el"):
        raise InputError(f"must be 'az' or 'el', got {axis!r}", key="axis")
    g = load_data()["controllers"]["legacy_pid"][axis]
    return TwoDofDesign(
        f"legacy PID ({axis})", pid_backward_euler(g["Kp"], g["Ki"], g["Kd"], g["N"], Ts=Ts)
    )


def from_design(design: Any, name: str | None = None) -> TwoDofDesign | EsoDesign:
    """A :class:`qftsynth.design.Design` (design file) as a simulation design.

    ``controller`` is C (or C_o when ``eso`` is present), ``prefilter`` F (1 if absent) and
    ``eso`` gives order, b0, ω0 and F_o; discrete rational functions (``dt`` set, e.g. the
    legacy PID) are kept discrete.
    """
    for attr in ("controller", "prefilter", "eso"):
        if not hasattr(design, attr):
            raise InputTypeError(f"must be a qftsynth.design.Design (no {attr!r})", key="design")
    label = name or getattr(design, "name", "") or getattr(design, "problem", "") or "design"
    C = design.controller.to_control()
    F = design.prefilter.to_control() if design.prefilter is not None else 1.0
    e = design.eso
    if e is None:
        return TwoDofDesign(label, C, F)
    Fo = e.feedforward.to_control() if e.feedforward is not None else 1.0
    return EsoDesign(label, ExtendedStateObserver(e.order, e.b0, e.omega0), C, Fo, F)


# --------------------------------------------------------------------------- blocks


def controller_block(
    design: TwoDofDesign | EsoDesign, Ts: float = TS, method: str = "tustin"
) -> control.StateSpace:
    """A design as one discrete block: inputs ``[r, y]``, output ``u``.

    ``method`` ("tustin" or "zoh") samples the continuous parts; discrete parts must have
    ``dt = Ts``.
    """
    if method not in ("tustin", "zoh"):
        raise InputError(f"must be 'tustin' or 'zoh', got {method!r}", key="method")
    if isinstance(design, EsoDesign):
        return discrete_eso_controller(
            design.eso,
            design.controller,
            design.feedforward,
            design.prefilter,
            Ts=Ts,
            method=method,
        )
    if not isinstance(design, TwoDofDesign):
        raise InputTypeError(
            f"must be a TwoDofDesign or EsoDesign, got {type(design).__name__}", key="design"
        )
    Fd = _sampled_siso(design.prefilter, Ts, method, "prefilter", "F")
    Cd = _sampled_siso(design.controller, Ts, method, "controller", "C")
    sumblk = control.summing_junction(inputs=["rf", "-y"], output="e", dt=Ts, name="sum")
    return control.interconnect(
        [Fd, sumblk, Cd],
        connections=[["sum.rf", "F.out"], ["C.in", "sum.e"]],
        inplist=[["F.in"], ["sum.y"]],
        inputs=["r", "y"],
        outlist=["C.out"],
        outputs=["u"],
        dt=Ts,
        name="controller",
    )


def _sampled_plant(plant: Any, Ts: float) -> control.StateSpace:
    if not isinstance(plant, control.StateSpace):
        raise InputTypeError(
            f"must be a control.StateSpace, got {type(plant).__name__}", key="plant"
        )
    if plant.dt not in (0, None):
        raise InputError("must be continuous-time (it is sampled by ZOH here)", key="plant")
    if plant.ninputs != 2 or plant.noutputs != 2:
        raise InputError(
            f"must have 2 inputs and 2 outputs, got {plant.ninputs}/{plant.noutputs}", key="plant"
        )
    want_in, want_out = ["rate_cmd", "torque"], ["encoder", "tip_accel"]
    ins, outs = list(plant.input_labels), list(plant.output_labels)
    # reorder labelled plants; unlabelled ones (u[0], y[0]) are taken in interface order
    iperm = [ins.index(n) for n in want_in] if set(want_in) <= set(ins) else [0, 1]
    operm = [outs.index(n) for n in want_out] if set(want_out) <= set(outs) else [0, 1]
    pd = control.sample_system(plant, Ts, method="zoh")
    B, C, D = np.asarray(pd.B), np.asarray(pd.C), np.asarray(pd.D)
    return control.ss(
        pd.A,
        B[:, iperm],
        C[operm, :],
        D[np.ix_(operm, iperm)],
        Ts,
        inputs=want_in,
        outputs=want_out,
        name="plant",
    )


def closed_loop(
    plant: control.StateSpace,
    design: TwoDofDesign | EsoDesign,
    Ts: float = TS,
    method: str = "tustin",
) -> control.StateSpace:
    """Discrete closed loop: inputs ``[r, torque]``, outputs ``[encoder, tip_accel, u]``."""
    pd = _sampled_plant(plant, Ts)
    K = controller_block(design, Ts, method)
    K = control.ss(K.A, K.B, K.C, K.D, Ts, inputs=["r", "y"], outputs=["u"], name="ctrl")
    return control.interconnect(
        [pd, K],
        connections=[["plant.rate_cmd", "ctrl.u"], ["ctrl.y", "plant.encoder"]],
        inplist=[["ctrl.r"], ["plant.torque"]],
        inputs=["r", "torque"],
        outlist=["plant.encoder", "plant.tip_accel", "ctrl.u"],
        outputs=["encoder", "tip_accel", "u"],
        dt=Ts,
        name="closed_loop",
    )


# --------------------------------------------------------------------------- disturbances


def track_joint_torque(
    t: Any,
    amplitude: float = 1.0,
    t_start: float = 1.0,
    rise: float = 0.5,
    hold: float = 0.5,
    fall: float = 0.5,
) -> np.ndarray:
    """Track-joint torque event: raised-cosine rise, hold, raised-cosine release.

    ``τ(t) = A·½(1 − cos(π(t − t0)/rise))`` while rising, ``A`` during the hold,
    ``A·½(1 + cos(π(t − t1)/fall))`` while releasing, 0 elsewhere (module docstring).
    """
    for key, v in dict(
        amplitude=amplitude, t_start=t_start, rise=rise, hold=hold, fall=fall
    ).items():
        if not math.isfinite(v):
            raise InputError("must be finite", key=key)
    if rise <= 0 or fall <= 0 or hold < 0:
        raise InputError("rise and fall must be > 0 and hold >= 0", key="rise")
    t = np.asarray(t, float)
    t1 = t_start + rise + hold
    tau = np.zeros_like(t)
    up = (t >= t_start) & (t < t_start + rise)
    tau[up] = 0.5 * (1 - np.cos(np.pi * (t[up] - t_start) / rise))
    tau[(t >= t_start + rise) & (t < t1)] = 1.0
    down = (t >= t1) & (t < t1 + fall)
    tau[down] = 0.5 * (1 + np.cos(np.pi * (t[down] - t1) / fall))
    return amplitude * tau


def wind_torque(n_samples: int, seed: int = 0, Ts: float = TS, scale: float = 1.0) -> np.ndarray:
    """Wind torque: seeded unit-variance white noise, held at Ts, through H(s) (3.22) by ZOH."""
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
        raise InputError("must be a positive integer", key="n_samples")
    w = np.random.default_rng(seed).standard_normal(int(n_samples))
    Hd = control.sample_system(wind_filter(), Ts, method="zoh")
    t = np.arange(int(n_samples)) * Ts
    return scale * np.asarray(control.forced_response(Hd, t, w).outputs).ravel()


# --------------------------------------------------------------------------- metrics


@dataclass(frozen=True)
class StepMetrics:
    """Position-step metrics: overshoot (% of the step), 2 % settling (s), peaks."""

    overshoot_pct: float
    settling_time_s: float
    peak_tip_accel: float = math.nan
    peak_u: float = math.nan


@dataclass(frozen=True)
class DisturbanceMetrics:
    """Track-joint metrics (encoder error = r − encoder)."""

    peak_encoder_error: float
    rms_encoder_error: float
    peak_tip_accel: float
    rms_tip_accel: float
    peak_u: float
    rms_u: float


@dataclass(frozen=True)
class WindMetrics:
    """Wind metrics over the window after the warm-up."""

    rms_encoder_error: float
    rms_tip_accel: float
    rms_u: float
    peak_u: float
    peak_encoder_error: float = math.nan


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def _peak(x: np.ndarray) -> float:
    return float(np.max(np.abs(x)))


def step_metrics(t: Any, y: Any, target: float = 1.0, band: float = 0.02) -> StepMetrics:
    """Overshoot and settling time of a step response towards ``target``.

    Overshoot = ``max(0, max(sign·(y − target)))/|target|·100`` with sign that of the step;
    settling time = the first sample time after the last sample outside ``±band·|target|``
    (0 if never outside; ``inf`` if still outside at the last sample).
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    if t.shape != y.shape or t.ndim != 1 or t.size < 2:
        raise InputError("t and y must be 1-D arrays of the same length >= 2", key="y")
    if target == 0 or not math.isfinite(target):
        raise InputError("step target must be finite and non-zero", key="target")
    sign = math.copysign(1.0, target)
    over = max(0.0, float(np.max(sign * (y - target)))) / abs(target) * 100.0
    outside = np.flatnonzero(np.abs(y - target) > band * abs(target))
    if outside.size == 0:
        settle = float(t[0])
    elif outside[-1] == y.size - 1:
        settle = math.inf
    else:
        settle = float(t[outside[-1] + 1])
    return StepMetrics(over, settle)


@dataclass(frozen=True, eq=False)
class SimResult:
    """One simulation: the time series and its metrics.

    Attributes
    ----------
    scenario : str
        ``"step"``, ``"track_joint"`` or ``"wind"``.
    design : str
        Design name.
    case : str
        Free label of the plant (e.g. ``"az 30 deg"``).
    t, r, torque, encoder, tip_accel, u : numpy.ndarray
        Time series at the sample instants (``u`` is the controller output, the rate command).
    metrics : StepMetrics | DisturbanceMetrics | WindMetrics
    """

    scenario: str
    design: str
    case: str
    t: np.ndarray = field(repr=False)
    r: np.ndarray = field(repr=False)
    torque: np.ndarray = field(repr=False)
    encoder: np.ndarray = field(repr=False)
    tip_accel: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    metrics: Any = None


def _run(plant, design, r, torque, Ts, method):
    cl = closed_loop(plant, design, Ts, method)
    t = np.arange(r.size) * Ts
    out = np.asarray(control.forced_response(cl, t, np.vstack([r, torque])).outputs)
    return t, out[0], out[1], out[2]


def _nsamples(duration: float, Ts: float) -> int:
    if not (math.isfinite(duration) and duration > 0):
        raise InputError("must be a positive finite number of seconds", key="duration")
    return int(round(duration / Ts)) + 1


def simulate_step(
    plant: control.StateSpace,
    design: TwoDofDesign | EsoDesign,
    *,
    amplitude: float = 1.0,
    duration: float = 60.0,
    Ts: float = TS,
    method: str = "tustin",
    case: str = "",
) -> SimResult:
    """Position step of ``amplitude`` (module docstring)."""
    n = _nsamples(duration, Ts)
    r = np.full(n, float(amplitude))
    t, y, a, u = _run(plant, design, r, np.zeros(n), Ts, method)
    m = step_metrics(t, y, amplitude)
    m = StepMetrics(m.overshoot_pct, m.settling_time_s, _peak(a), _peak(u))
    return SimResult("step", _name(design), case, t, r, np.zeros(n), y, a, u, m)


def simulate_track_joint(
    plant: control.StateSpace,
    design: TwoDofDesign | EsoDesign,
    *,
    amplitude: float = 1.0,
    duration: float = 40.0,
    Ts: float = TS,
    method: str = "tustin",
    case: str = "",
    **shape: float,
) -> SimResult:
    """Track-joint torque event (:func:`track_joint_torque`; ``shape`` passes its timings)."""
    n = _nsamples(duration, Ts)
    t = np.arange(n) * Ts
    tau = track_joint_torque(t, amplitude, **shape)
    t, y, a, u = _run(plant, design, np.zeros(n), tau, Ts, method)
    e = -y
    m = DisturbanceMetrics(_peak(e), _rms(e), _peak(a), _rms(a), _peak(u), _rms(u))
    return SimResult("track_joint", _name(design), case, t, np.zeros(n), tau, y, a, u, m)


def simulate_wind(
    plant: control.StateSpace,
    design: TwoDofDesign | EsoDesign,
    *,
    seed: int = 0,
    scale: float = 1.0,
    duration: float = 300.0,
    warmup: float = 100.0,
    Ts: float = TS,
    method: str = "tustin",
    case: str = "",
) -> SimResult:
    """Wind torque through (3.22); metrics over ``[warmup, warmup + duration]``.

    The returned series cover the metric window only, with t starting at 0.
    """
    if not (math.isfinite(warmup) and warmup >= 0):
        raise InputError("must be >= 0", key="warmup")
    n0 = int(round(warmup / Ts))
    n = n0 + _nsamples(duration, Ts)
    tau = wind_torque(n, seed, Ts, scale)
    _, y, a, u = _run(plant, design, np.zeros(n), tau, Ts, method)
    sl = slice(n0, None)
    e = -y[sl]
    m = WindMetrics(_rms(e), _rms(a[sl]), _rms(u[sl]), _peak(u[sl]), _peak(e))
    t = np.arange(n - n0) * Ts
    return SimResult(
        "wind", _name(design), case, t, np.zeros(n - n0), tau[sl], y[sl], a[sl], u[sl], m
    )


def discrete_stable(
    plant: control.StateSpace,
    design: TwoDofDesign | EsoDesign,
    Ts: float = TS,
    method: str = "tustin",
) -> bool:
    """Whether the discrete (``Ts``) implementation's closed loop has every eigenvalue strictly
    inside the unit circle."""
    cl = closed_loop(plant, design, Ts, method)
    return bool(cl.nstates == 0 or np.max(np.abs(np.linalg.eigvals(cl.A))) < 1.0 - 1e-12)


def _name(design: Any) -> str:
    return getattr(design, "name", type(design).__name__)


def simulate_all(
    plant: control.StateSpace,
    designs: Iterable[TwoDofDesign | EsoDesign],
    *,
    seed: int = 0,
    case: str = "",
    Ts: float = TS,
    method: str = "tustin",
    wind_scale: float = 1.0,
    joint_amplitude: float = 1.0,
    step_amplitude: float = 1.0,
) -> tuple[SimResult, ...]:
    """All three scenarios for every design on one plant (same wind for every design)."""
    out = []
    for d in designs:
        out.append(
            simulate_step(plant, d, amplitude=step_amplitude, Ts=Ts, method=method, case=case)
        )
        out.append(
            simulate_track_joint(
                plant, d, amplitude=joint_amplitude, Ts=Ts, method=method, case=case
            )
        )
        out.append(
            simulate_wind(plant, d, seed=seed, scale=wind_scale, Ts=Ts, method=method, case=case)
        )
    return tuple(out)


# --------------------------------------------------------------------------- comparison


@dataclass(frozen=True)
class ComparisonRow:
    """One metric of one scenario/case: value per design and % change against the reference."""

    case: str
    scenario: str
    metric: str
    values: Mapping[str, float]
    change_pct: Mapping[str, float]


def comparison_table(results: Sequence[SimResult], reference: str) -> tuple[ComparisonRow, ...]:
    """Percentage change ``100·(value − ref)/|ref|`` of every design's metrics vs ``reference``.

    Rows are grouped by (case, scenario); a missing reference or a zero reference value gives
    NaN.
    """
    designs = list(dict.fromkeys(r.design for r in results))
    if reference not in designs:
        raise InputError(f"reference design {reference!r} not among {designs}", key="reference")
    groups: dict[tuple[str, str], dict[str, SimResult]] = {}
    for r in results:
        groups.setdefault((r.case, r.scenario), {})[r.design] = r
    rows = []
    for (case, scen), by in groups.items():
        names = [f.name for f in fields(next(iter(by.values())).metrics)]
        for metric in names:
            vals = {d: float(getattr(by[d].metrics, metric)) for d in designs if d in by}
            ref = vals.get(reference, math.nan)
            pct = {
                d: (
                    100.0 * (v - ref) / abs(ref)
                    if ref not in (0.0,) and math.isfinite(ref)
                    else math.nan
                )
                for d, v in vals.items()
            }
            rows.append(ComparisonRow(case, scen, metric, vals, pct))
    return tuple(rows)


def format_comparison_table(rows: Sequence[ComparisonRow]) -> str:
    """A Markdown table: one column per design, ``value (±x %)``."""
    if not rows:
        return ""
    designs = list(dict.fromkeys(d for r in rows for d in r.values))
    head = "| case | scenario | metric | " + " | ".join(designs) + " |"
    lines = [head, "|" + "---|" * (3 + len(designs))]
    for r in rows:
        cells = []
        for d in designs:
            v, p = r.values.get(d, math.nan), r.change_pct.get(d, math.nan)
            cells.append(f"{v:.4g}" + ("" if not math.isfinite(p) else f" ({p:+.1f} %)"))
        lines.append(f"| {r.case} | {r.scenario} | {r.metric} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
