"""Scenario files of format ``qftsynth-esc/1``: loading and strict validation.

A scenario fixes everything that is *not* a design choice of the extremum-seeking loop: the
beam (4.12), the actuator :math:`G_{act}` (2.19), the wind model (4.13), the QD feed-forward
errors (4.14), the hexapod's dither limits, the evaluation window and seeds, the thesis's
parameters (4.15) and the tuner's search box.  Every key is documented in ``docs/esc-format.md``.

All angles are in rad, frequencies in rad/s, times in s.  The file is parsed with
:mod:`tomllib`; nothing is evaluated.  Any unknown key, wrong type, non-finite number or value
out of range raises :class:`qftsynth.errors.InputError` naming the dotted key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qftsynth.errors import InputError, InputTypeError

__all__ = [
    "FORMAT",
    "ARCSEC",
    "Beam",
    "Plant",
    "Wind",
    "QD",
    "Limits",
    "Evaluation",
    "ThesisParams",
    "TunerSettings",
    "BasinSettings",
    "Case",
    "CASE_MODES",
    "Scenario",
    "load_scenario",
    "parse_scenario",
    "parse_case",
]

FORMAT = "qftsynth-esc/1"
#: One arcsecond in rad.
ARCSEC = math.pi / (180.0 * 3600.0)


@dataclass(frozen=True)
class Beam:
    """Gaussian beam :math:`f = K\\exp(-(Θ-Θ^*)^T P_e (Θ-Θ^*))` of (4.12), (4.14).

    ``P_e = 4 ln2 [[1, c], [c, 1]] / sigma**2`` with ``c = cross_coupling``.
    """

    sigma: float
    cross_coupling: float
    peak: float
    optimum: tuple[float, float]

    @property
    def P(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The matrix :math:`P_e` of (4.14), rad⁻²."""
        g = 4.0 * math.log(2.0) / self.sigma**2
        c = self.cross_coupling
        return ((g, g * c), (g * c, g))


@dataclass(frozen=True)
class Plant:
    """Input dynamics: the hexapod servo :math:`G_{act}` of (2.19) on each channel.

    ``delay`` is an input (transport) delay in s, ``G_act(s) e^{-s·delay}``; 0 in (2.19).
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    delay: float = 0.0


@dataclass(frozen=True)
class Wind:
    """Feed-arm sway :math:`Θ^*(t) = Θ^* + sway(t)·d`, sway = H(s) of (4.13) on white noise."""

    num: tuple[float, ...]
    den: tuple[float, ...]
    sway_rms: float
    noise_sample_time: float
    distribution: str
    direction: tuple[float, float]
    stationary_start: bool


@dataclass(frozen=True)
class QD:
    """Quadrant-detector feed-forward (4.14): ``Θ_D = Θ* + (1-gain_error)(Θ*(t)-Θ*) + offset``."""

    gain_error: float
    offset: tuple[float, float]


@dataclass(frozen=True)
class Limits:
    """Dither limits (§4.2.4): ``a_p ω_p² ≤ accel_max[p]``, ω_p ≥ omega_min, a_p ≥ amplitude_min."""

    accel_max: tuple[float, float]
    omega_min: float
    omega_max: float
    amplitude_min: float
    resonance_margin: float
    separation_min: float
    stability_margin: float


@dataclass(frozen=True)
class Evaluation:
    """Simulation horizon, step, averaging window and the seed sets."""

    horizon: float
    dt: float
    window: tuple[float, float]
    train_seeds: tuple[int, ...]
    heldout_seeds: tuple[int, ...]


@dataclass(frozen=True)
class ThesisParams:
    """The hand-tuned ESC of (4.15) and the three readings of its dither amplitude."""

    k: tuple[float, float]
    omega: tuple[float, float]
    dither_phase: tuple[float, float]
    washout: float
    lowpass: float
    demod_phase: str
    amplitude_printed: float
    amplitude_text: float
    target_slow_pole: tuple[float, float]
    reported: tuple[float, float, float]


@dataclass(frozen=True)
class TunerSettings:
    """Search box and budget of the derivative-free tuner (see ``qftsynth.gbt.esc.tuner``).

    Robust objective: ``(1 − cvar_weight)·mean + cvar_weight·CVaR_{cvar_alpha}`` of the mean
    signals over scenarios × seeds.  Multi-fidelity: candidates are screened on
    ``screen_seeds`` training seeds over ``screen_horizon`` s at step ``screen_dt``; the best
    ``finalists`` are re-scored on every training seed at the evaluation settings.
    ``n_jobs`` parallel worker processes (joblib).
    """

    k_range: tuple[float, float]
    washout_range: tuple[float, float]
    lowpass_range: tuple[float, float]
    demod_offset_range: tuple[float, float]
    omega_grid: float
    maxiter: int
    popsize: int
    seed: int
    cvar_alpha: float = 0.2
    cvar_weight: float = 0.5
    screen_horizon: float = 60.0
    screen_window: tuple[float, float] = (20.0, 60.0)
    screen_dt: float = 0.002
    screen_seeds: int = 2
    finalists: int = 4
    n_jobs: int = 2
    #: h_w of a high-pass s/(s+h_w) in the output path, searched in log10; None keeps the
    #: thesis's output path 1/(s+h) (no high-pass)
    highpass_range: tuple[float, float] | None = None
    #: generations of the local DE stage around the best finalist (0: none) ...
    refine_maxiter: int = 0
    #: ... in a box of ± this fraction of each range
    refine_width: float = 0.15
    #: modes whose design the local stage refines on that mode's scenarios alone (a design of
    #: their own); empty: the local stage refines the shared design on every tuned mode's score
    refine_modes: tuple[str, ...] = ()


#: Modes a member of the scenario family can apply to (QD-only runs need no family).
CASE_MODES: tuple[str, ...] = ("esc+qd", "esc")


@dataclass(frozen=True)
class Case:
    """One member of the scenario family (a ``[[scenarios]]`` entry): operating conditions
    the tuned ESC must keep lock in, applied on top of the nominal file by
    :func:`qftsynth.gbt.esc.cases.apply_case`.

    Attributes
    ----------
    name : str
    start : {"pointed", "cold"}
        ``pointed``: the subreflector already at the first command when ESC switches on.
        ``cold``: the actuator output at rest (absolute 0), so the first command is a step of
        Θ* (``beam.optimum``: 1′ per axis in the GBT file).
    initial_offsets : tuple of (float, float)
        Initial pointing error, rad: the command (without dither) starts this far from the
        optimum Θ*(0) (θ̂(0) absorbs the QD's static error and the sway at t = 0).  Run j of
        a seed list uses entry ``j mod n``; the tuner runs at least n runs so every offset is
        scored.  None (default): θ̂(0) = 0, the subreflector starts at the command, with the
        QD's own static error.
    actuator_speed : float
        κ of the perturbed actuator ``G_act(s/κ)`` (0.8: 20 % slower; unit DC gain kept).
    actuator_gain : float
        DC gain of the perturbed actuator (1.05: a 5 % gain error).
    actuator_delay : float
        Extra input delay, s (a multiple of the simulation steps).
    beam_width_scale : float
        ``beam.sigma`` × this (0.85 … 1.15 for ±15 %), i.e. P_e of (4.14) / scale².
    wind_scale : float
        ``wind.sway_rms`` × this.
    gust_step, gust_time : float
        A step of ``gust_step`` rad added to the sway (4.13) at ``gust_time`` s.
    qd_gain_error : float or None
        Replaces ``qd.gain_error`` of (4.14) (None: the file's).
    modes : tuple of str
        The ESC modes this scenario is part of (``"esc+qd"``, ``"esc"``).
    window : (float, float) or None
        Averaging window of this scenario's mean signal, s (None: the evaluation's, or the
        screening window when screening); e.g. [20, 25] scores "locked within 20 s".
    """

    name: str
    start: str = "pointed"
    initial_offsets: tuple[tuple[float, float], ...] | None = None
    actuator_speed: float = 1.0
    actuator_gain: float = 1.0
    actuator_delay: float = 0.0
    beam_width_scale: float = 1.0
    wind_scale: float = 1.0
    gust_step: float = 0.0
    gust_time: float = 0.0
    qd_gain_error: float | None = None
    modes: tuple[str, ...] = CASE_MODES
    window: tuple[float, float] | None = None


@dataclass(frozen=True)
class BasinSettings:
    """Basin-of-attraction measurement (see :mod:`qftsynth.gbt.esc.basin`)."""

    lock_time: float
    lock_window: float
    lock_level: float
    max_offset: float
    step: float
    directions: int


@dataclass(frozen=True)
class Scenario:
    """A whole ``qftsynth-esc/1`` file.

    Parameters
    ----------
    name : str
        The scenario's name.
    beam : Beam
        The Gaussian beam of the received signal (Ranka (2016), eqs. (4.12), (4.14)).
    plant : Plant
        The hexapod actuator model of each channel (Ranka (2016), eq. (2.19)).
    wind : Wind
        The feed-arm sway disturbance (Ranka (2016), eq. (4.13)).
    qd : QD
        The quadrant-detector feed-forward.
    limits : Limits
        Dither limits: acceleration, lowest frequency, smallest amplitude (§4.2.4).
    evaluation : Evaluation
        Horizon, step, averaging window and seeds of the simulations.
    thesis : ThesisParams
        The dissertation's design (Ranka (2016), eq. (4.15)).
    tuner : TunerSettings
        Settings of :func:`~qftsynth.gbt.esc.tune`.
    cases : tuple of Case
        The scenario family (start-up, actuator error, beam, wind, QD).
    basin : BasinSettings, optional
        The basin-of-attraction grid (None: defaults).
    source : str, optional
        The file it was read from.
    """

    name: str
    beam: Beam
    plant: Plant
    wind: Wind
    qd: QD
    limits: Limits
    evaluation: Evaluation
    thesis: ThesisParams
    tuner: TunerSettings
    cases: tuple[Case, ...] = ()
    basin: BasinSettings | None = None
    source: str | None = None


# --------------------------------------------------------------------------- validation helpers


class _Reader:
    """Pops keys from one TOML table, checking types; :meth:`done` rejects leftovers."""

    def __init__(self, table: Any, key: str, file: str | None):
        self.file = file
        self.key = key
        if not isinstance(table, dict):
            raise InputTypeError("must be a table", file=file, key=key or None)
        self.table = dict(table)

    def _k(self, name: str) -> str:
        return f"{self.key}.{name}" if self.key else name

    def err(self, name: str, reason: str, type_error: bool = False) -> InputError:
        cls = InputTypeError if type_error else InputError
        return cls(reason, file=self.file, key=self._k(name))

    def _pop(self, name: str, default: Any) -> Any:
        if name in self.table:
            return self.table.pop(name)
        if default is _REQUIRED:
            raise self.err(name, "missing required key")
        return default

    def number(
        self,
        name: str,
        default: Any = None,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
    ) -> float:
        v = self._pop(name, _REQUIRED if default is None else default)
        return self._check_number(name, v, lo, hi, lo_open)

    def _check_number(self, name: str, v: Any, lo, hi, lo_open) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(name, f"must be a number, got {type(v).__name__}", True)
        v = float(v)
        if not math.isfinite(v):
            raise self.err(name, "must be finite")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise self.err(name, f"must be {'>' if lo_open else '>='} {lo}, got {v}")
        if hi is not None and v > hi:
            raise self.err(name, f"must be <= {hi}, got {v}")
        return v

    def numbers(
        self,
        name: str,
        default: Any = None,
        *,
        n: int | None = None,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
    ) -> tuple[float, ...]:
        v = self._pop(name, _REQUIRED if default is None else default)
        if not isinstance(v, list):
            raise self.err(name, f"must be an array of numbers, got {type(v).__name__}", True)
        if n is not None and len(v) != n:
            raise self.err(name, f"must have {n} entries, got {len(v)}")
        if not v:
            raise self.err(name, "must not be empty")
        return tuple(
            self._check_number(f"{name}[{i}]", x, lo, hi, lo_open) for i, x in enumerate(v)
        )

    def pair(
        self,
        name: str,
        default: Any = None,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
    ) -> tuple[float, float]:
        """:meth:`numbers` of exactly two entries, as the pair the fields hold."""
        a, b = self.numbers(name, default, n=2, lo=lo, hi=hi, lo_open=lo_open)
        return a, b

    def triple(
        self,
        name: str,
        default: Any = None,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
    ) -> tuple[float, float, float]:
        """:meth:`numbers` of exactly three entries."""
        a, b, c = self.numbers(name, default, n=3, lo=lo, hi=hi, lo_open=lo_open)
        return a, b, c

    def ints(self, name: str, default: Any = None) -> tuple[int, ...]:
        v = self._pop(name, _REQUIRED if default is None else default)
        if not isinstance(v, list) or not v:
            raise self.err(name, "must be a non-empty array of integers", True)
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, int):
                raise self.err(f"{name}[{i}]", "must be an integer", True)
            if x < 0:
                raise self.err(f"{name}[{i}]", "must be >= 0")
        if len(set(v)) != len(v):
            raise self.err(name, "seeds must be distinct")
        return tuple(v)

    def integer(self, name: str, default: Any = None, *, lo: int = 0) -> int:
        v = self._pop(name, _REQUIRED if default is None else default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(name, f"must be an integer, got {type(v).__name__}", True)
        if v < lo:
            raise self.err(name, f"must be >= {lo}, got {v}")
        return v

    def string(self, name: str, default: Any = None, *, choices: tuple[str, ...] = ()) -> str:
        v = self._pop(name, _REQUIRED if default is None else default)
        if not isinstance(v, str):
            raise self.err(name, f"must be a string, got {type(v).__name__}", True)
        if choices and v not in choices:
            raise self.err(name, f"must be one of {', '.join(choices)}; got {v!r}")
        return v

    def boolean(self, name: str, default: Any = None) -> bool:
        v = self._pop(name, _REQUIRED if default is None else default)
        if not isinstance(v, bool):
            raise self.err(name, f"must be true or false, got {type(v).__name__}", True)
        return v

    def sub(self, name: str, required: bool = True) -> _Reader:
        v = self._pop(name, _REQUIRED if required else {})
        return _Reader(v, self._k(name), self.file)

    def done(self) -> None:
        for name in self.table:
            raise self.err(name, "unknown key")


_REQUIRED = object()


def _interval(
    r: _Reader, name: str, default: Any = None, *, lo: float | None = None, lo_open: bool = False
) -> tuple[float, float]:
    v = r.numbers(name, default, n=2, lo=lo, lo_open=lo_open)
    if not v[0] <= v[1]:
        raise r.err(name, f"lower end {v[0]} exceeds upper end {v[1]}")
    return (v[0], v[1])


def _polynomial(r: _Reader, name: str) -> tuple[float, ...]:
    c = r.numbers(name)
    if c[0] == 0.0:
        raise r.err(name, "leading coefficient must be non-zero")
    return c


def _check_stable(
    r: _Reader,
    num: tuple[float, ...],
    den: tuple[float, ...],
    what: str,
    strictly_proper: bool = True,
) -> None:
    import numpy as np

    if strictly_proper and len(num) >= len(den):
        raise r.err("num", f"{what} must be strictly proper")
    if np.any(np.roots(den).real >= 0.0):
        raise r.err("den", f"{what} must be asymptotically stable")


# --------------------------------------------------------------------------- sections


def _beam(r: _Reader) -> Beam:
    b = Beam(
        sigma=r.number("sigma", lo=0.0, lo_open=True),
        cross_coupling=r.number("cross_coupling", 0.0, lo=-0.99, hi=0.99),
        peak=r.number("peak", 1.0, lo=0.0, lo_open=True),
        optimum=r.pair("optimum"),
    )
    r.done()
    return b


def _plant(r: _Reader) -> Plant:
    p = Plant(
        num=_polynomial(r, "num"),
        den=_polynomial(r, "den"),
        delay=r.number("delay", 0.0, lo=0.0, hi=0.1),
    )
    _check_stable(r, p.num, p.den, "G_act")
    r.done()
    return p


def _wind(r: _Reader) -> Wind:
    w = Wind(
        num=_polynomial(r, "num"),
        den=_polynomial(r, "den"),
        sway_rms=r.number("sway_rms", lo=0.0),
        noise_sample_time=r.number("noise_sample_time", 0.01, lo=0.0, lo_open=True),
        distribution=r.string("distribution", "uniform", choices=("uniform", "normal")),
        direction=r.pair("direction", [1.0, 1.0]),
        stationary_start=r.boolean("stationary_start", True),
    )
    _check_stable(r, w.num, w.den, "H(s)")
    r.done()
    return w


def _qd(r: _Reader) -> QD:
    q = QD(
        gain_error=r.number("gain_error", 0.0, lo=-1.0, hi=1.0),
        offset=r.pair("offset", [0.0, 0.0]),
    )
    r.done()
    return q


def _limits(r: _Reader) -> Limits:
    lim = Limits(
        accel_max=r.pair("accel_max", lo=0.0, lo_open=True),
        omega_min=r.number("omega_min", lo=0.0, lo_open=True),
        omega_max=r.number("omega_max", lo=0.0, lo_open=True),
        amplitude_min=r.number("amplitude_min", lo=0.0, lo_open=True),
        resonance_margin=r.number("resonance_margin", 0.5, lo=0.0),
        separation_min=r.number("separation_min", 1.0, lo=0.0),
        stability_margin=r.number("stability_margin", 0.01, lo=0.0),
    )
    if lim.omega_max <= lim.omega_min:
        raise r.err("omega_max", "must exceed omega_min")
    for p, acc in enumerate(lim.accel_max):
        if lim.amplitude_min * lim.omega_min**2 > acc:
            raise r.err(f"accel_max[{p}]", "no dither meets amplitude_min at omega_min")
    r.done()
    return lim


def _evaluation(r: _Reader) -> Evaluation:
    ev = Evaluation(
        horizon=r.number("horizon", lo=0.0, lo_open=True),
        dt=r.number("dt", 0.002, lo=0.0, lo_open=True),
        window=_interval(r, "window", lo=0.0),
        train_seeds=r.ints("train_seeds"),
        heldout_seeds=r.ints("heldout_seeds"),
    )
    if ev.window[1] > ev.horizon + 1e-12:
        raise r.err("window", "must end within the horizon")
    if ev.window[1] - ev.window[0] < ev.dt:
        raise r.err("window", "must span at least one step")
    if ev.dt > 0.01:
        raise r.err("dt", "must be <= 0.01 s to resolve dithers up to omega_max")
    if set(ev.train_seeds) & set(ev.heldout_seeds):
        raise r.err("heldout_seeds", "must not overlap train_seeds")
    r.done()
    return ev


def _thesis(r: _Reader) -> ThesisParams:
    t = ThesisParams(
        k=r.pair("k"),
        omega=r.pair("omega", lo=0.0, lo_open=True),
        dither_phase=r.pair("dither_phase"),
        washout=r.number("washout", lo=0.0, lo_open=True),
        lowpass=r.number("lowpass", lo=0.0, lo_open=True),
        demod_phase=r.string("demod_phase", "compensated", choices=("literal", "compensated")),
        amplitude_printed=r.number("amplitude_printed", lo=0.0, lo_open=True),
        amplitude_text=r.number("amplitude_text", lo=0.0, lo_open=True),
        target_slow_pole=r.pair("target_slow_pole"),
        reported=r.triple("reported", lo=0.0, hi=1.0),
    )
    if t.target_slow_pole[0] >= 0.0:
        raise r.err("target_slow_pole", "real part must be negative")
    r.done()
    return t


def _modes(r: _Reader, key: str, default: list) -> tuple[str, ...]:
    """An array of distinct ESC modes (of :data:`CASE_MODES`)."""
    modes = r._pop(key, default)
    if not isinstance(modes, list):
        raise r.err(key, "must be an array of strings", True)
    for j, m in enumerate(modes):
        if m not in CASE_MODES:
            raise r.err(f"{key}[{j}]", f"must be one of {', '.join(CASE_MODES)}; got {m!r}")
    if len(set(modes)) < len(modes):
        raise r.err(key, "lists a mode twice")
    return tuple(modes)


def _tuner(r: _Reader) -> TunerSettings:
    t = TunerSettings(
        k_range=_interval(r, "k_range", lo=0.0, lo_open=True),
        washout_range=_interval(r, "washout_range", lo=0.0, lo_open=True),
        lowpass_range=_interval(r, "lowpass_range", lo=0.0, lo_open=True),
        demod_offset_range=_interval(r, "demod_offset_range", [-0.5, 0.5]),
        omega_grid=r.number("omega_grid", 0.5, lo=0.0, lo_open=True),
        maxiter=r.integer("maxiter", 20, lo=0),
        popsize=r.integer("popsize", 8, lo=1),
        seed=r.integer("seed", 0),
        cvar_alpha=r.number("cvar_alpha", 0.2, lo=0.0, hi=1.0, lo_open=True),
        cvar_weight=r.number("cvar_weight", 0.5, lo=0.0, hi=1.0),
        screen_horizon=r.number("screen_horizon", 60.0, lo=0.0, lo_open=True),
        screen_window=_interval(r, "screen_window", [20.0, 60.0], lo=0.0),
        screen_dt=r.number("screen_dt", 0.002, lo=0.0, lo_open=True, hi=0.01),
        screen_seeds=r.integer("screen_seeds", 2, lo=1),
        finalists=r.integer("finalists", 4, lo=1),
        n_jobs=r.integer("n_jobs", 2, lo=1),
        highpass_range=(
            _interval(r, "highpass_range", lo=0.0, lo_open=True)
            if "highpass_range" in r.table
            else None
        ),
        refine_maxiter=r.integer("refine_maxiter", 0, lo=0),
        refine_width=r.number("refine_width", 0.15, lo=0.0, hi=0.5, lo_open=True),
        refine_modes=_modes(r, "refine_modes", []),
    )
    if t.screen_window[1] > t.screen_horizon + 1e-12:
        raise r.err("screen_window", "must end within screen_horizon")
    if t.screen_window[1] - t.screen_window[0] < t.screen_dt:
        raise r.err("screen_window", "must span at least one step")
    r.done()
    return t


def _basin(r: _Reader, ev: Evaluation) -> BasinSettings:
    b = BasinSettings(
        lock_time=r.number("lock_time", 20.0, lo=0.0, lo_open=True),
        lock_window=r.number("lock_window", 5.0, lo=0.0, lo_open=True),
        lock_level=r.number("lock_level", 0.9, lo=0.0, hi=1.0, lo_open=True),
        max_offset=r.number("max_offset", 20.0 * ARCSEC, lo=0.0, lo_open=True),
        step=r.number("step", 1.0 * ARCSEC, lo=0.0, lo_open=True),
        directions=r.integer("directions", 8, lo=1),
    )
    if b.step > b.max_offset:
        raise r.err("step", "must not exceed max_offset")
    if b.max_offset / b.step > 200:
        raise r.err("step", "at most 200 offsets per direction (max_offset / step)")
    r.done()
    return b


def _multiple_of(tau: float, dt: float) -> bool:
    return abs(tau / dt - round(tau / dt)) <= 1e-6


def _case(r: _Reader, ev: Evaluation, tu: TunerSettings, plant: Plant) -> Case:
    name = r.string("name")
    if not name.strip():
        raise r.err("name", "must not be empty")
    start = r.string("start", "pointed", choices=("pointed", "cold"))
    offs = r._pop("initial_offsets", None)
    if offs is not None and (not isinstance(offs, list) or not offs):
        raise r.err("initial_offsets", "must be a non-empty array of [el, x-el] pairs", True)
    pairs: list[tuple[float, float]] = []
    for j, o in enumerate(offs or []):
        if not isinstance(o, list) or len(o) != 2:
            raise r.err(f"initial_offsets[{j}]", "must be a pair [el, x-el] in rad", True)
        pair = (
            r._check_number(f"initial_offsets[{j}][0]", o[0], None, None, False),
            r._check_number(f"initial_offsets[{j}][1]", o[1], None, None, False),
        )
        if max(abs(v) for v in pair) > 1e-3:
            raise r.err(f"initial_offsets[{j}]", "must be within 1e-3 rad (3.4′) per axis")
        pairs.append(pair)
    speed = r.number("actuator_speed", 1.0, lo=0.2, hi=5.0)
    gain = r.number("actuator_gain", 1.0, lo=0.2, hi=5.0)
    delay = r.number("actuator_delay", 0.0, lo=0.0, hi=0.1)
    for name_dt, dt in (("evaluation.dt", ev.dt), ("tuner.screen_dt", tu.screen_dt)):
        if not _multiple_of(plant.delay + delay, dt):
            raise r.err(
                "actuator_delay",
                f"plant.delay + actuator_delay must be a multiple of {name_dt} = {dt}",
            )
    beam = r.number("beam_width_scale", 1.0, lo=0.2, hi=5.0)
    wind = r.number("wind_scale", 1.0, lo=0.0, hi=10.0)
    gstep = r.number("gust_step", 0.0)
    if abs(gstep) > 1e-3:
        raise r.err("gust_step", "must be within 1e-3 rad (3.4′)")
    gtime = r.number("gust_time", 0.0, lo=0.0)
    if gtime > ev.horizon:
        raise r.err("gust_time", "must lie within evaluation.horizon")
    qd = r._pop("qd_gain_error", None)
    if qd is not None:
        qd = r._check_number("qd_gain_error", qd, -1.0, 1.0, False)
    modes = _modes(r, "modes", list(CASE_MODES))
    if not modes:
        raise r.err("modes", "must be a non-empty array of strings", True)
    window = None
    if "window" in r.table:
        window = _interval(r, "window", lo=0.0)
        if window[1] > min(ev.horizon, tu.screen_horizon) + 1e-12:
            raise r.err("window", "must end within evaluation.horizon and tuner.screen_horizon")
        if window[1] - window[0] < max(ev.dt, tu.screen_dt):
            raise r.err("window", "must span at least one step")
    r.done()
    return Case(
        name=name,
        start=start,
        window=window,
        initial_offsets=tuple(pairs) if offs is not None else None,
        actuator_speed=speed,
        actuator_gain=gain,
        actuator_delay=delay,
        beam_width_scale=beam,
        wind_scale=wind,
        gust_step=gstep,
        gust_time=gtime,
        qd_gain_error=qd,
        modes=tuple(modes),
    )


def _cases(
    items: Any, file: str | None, ev: Evaluation, tu: TunerSettings, plant: Plant
) -> tuple[Case, ...]:
    if not isinstance(items, list):
        raise InputTypeError(
            "must be an array of tables ([[scenarios]])", file=file, key="scenarios"
        )
    out, names = [], set()
    for i, item in enumerate(items):
        c = _case(_Reader(item, f"scenarios[{i}]", file), ev, tu, plant)
        if c.name in names:
            raise InputError(
                f"duplicate scenario name {c.name!r}", file=file, key=f"scenarios[{i}].name"
            )
        names.add(c.name)
        out.append(c)
    return tuple(out)


def parse_case(
    table: dict[str, Any], sc: Scenario, *, file: str | None = None, key: str = "scenario"
) -> Case:
    """Validate one scenario-family table (the keys of a ``[[scenarios]]`` entry) against
    ``sc`` (its steps and horizon), e.g. built from command-line options.

    Raises
    ------
    InputError
        With ``key`` = ``"{key}.{entry}"``.
    """
    return _case(_Reader(table, key, file), sc.evaluation, sc.tuner, sc.plant)


def parse_scenario(data: dict[str, Any], *, file: str | None = None) -> Scenario:
    """Validate a parsed TOML document and build a :class:`Scenario`.

    Parameters
    ----------
    data : dict
        The parsed TOML document.
    file : str, optional
        The file name for error messages.

    Returns
    -------
    Scenario
        The validated scenario.

    Raises
    ------
    InputError
        With ``key`` set to the dotted path of the offending entry.
    """
    r = _Reader(data, "", file)
    fmt = r.string("format")
    if fmt != FORMAT:
        raise r.err("format", f"must be {FORMAT!r}, got {fmt!r}")
    name = r.string("name", "esc scenario")
    beam, plant = _beam(r.sub("beam")), _plant(r.sub("plant"))
    wind, qd = _wind(r.sub("wind")), _qd(r.sub("qd"))
    limits, ev = _limits(r.sub("limits")), _evaluation(r.sub("evaluation"))
    thesis, tuner = _thesis(r.sub("thesis")), _tuner(r.sub("tuner"))
    for name_dt, dt in (("evaluation.dt", ev.dt), ("tuner.screen_dt", tuner.screen_dt)):
        if not _multiple_of(plant.delay, dt):
            raise InputError(
                f"must be a multiple of {name_dt} = {dt}", file=file, key="plant.delay"
            )
        if not _multiple_of(wind.noise_sample_time, dt):
            raise InputError(
                f"must be a multiple of {name_dt} = {dt}", file=file, key="wind.noise_sample_time"
            )
    cases = _cases(r._pop("scenarios", []), file, ev, tuner, plant)
    basin = _basin(r.sub("basin", required=False), ev)
    sc = Scenario(
        name=name,
        beam=beam,
        plant=plant,
        wind=wind,
        qd=qd,
        limits=limits,
        evaluation=ev,
        thesis=thesis,
        tuner=tuner,
        cases=cases,
        basin=basin,
        source=file,
    )
    r.done()
    if sc.tuner.k_range[0] <= 0.0:
        raise InputError("must be positive", file=file, key="tuner.k_range")
    return sc


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a ``qftsynth-esc/1`` TOML file.

    Parameters
    ----------
    path : str or Path
        The scenario file, e.g. ``problems/subreflector_esc.toml``.

    Returns
    -------
    Scenario
        The validated scenario.

    Raises
    ------
    InputError
        Unreadable file, TOML syntax error, or any invalid key (named in ``err.key``).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read file: {exc.strerror or exc}", file=str(path)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"TOML syntax error: {exc}", file=str(path)) from None
    return parse_scenario(data, file=str(path))
