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
    "Scenario",
    "load_scenario",
    "parse_scenario",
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
    """Input dynamics: the hexapod servo :math:`G_{act}` of (2.19) on each channel."""

    num: tuple[float, ...]
    den: tuple[float, ...]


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
    """Dither limits of §4.2.4: ``a_p ω_p² ≤ accel_max[p]``, ω_p ≥ omega_min, a_p ≥ amplitude_min."""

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
    """Search box and budget of the derivative-free tuner (see ``qftsynth.esc.tuner``)."""

    k_range: tuple[float, float]
    washout_range: tuple[float, float]
    lowpass_range: tuple[float, float]
    demod_offset_range: tuple[float, float]
    omega_grid: float
    maxiter: int
    popsize: int
    seed: int


@dataclass(frozen=True)
class Scenario:
    """A whole ``qftsynth-esc/1`` file."""

    name: str
    beam: Beam
    plant: Plant
    wind: Wind
    qd: QD
    limits: Limits
    evaluation: Evaluation
    thesis: ThesisParams
    tuner: TunerSettings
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

    def number(self, name: str, default: Any = None, *, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False) -> float:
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

    def numbers(self, name: str, default: Any = None, *, n: int | None = None,
                lo: float | None = None, hi: float | None = None,
                lo_open: bool = False) -> tuple[float, ...]:
        v = self._pop(name, _REQUIRED if default is None else default)
        if not isinstance(v, list):
            raise self.err(name, f"must be an array of numbers, got {type(v).__name__}", True)
        if n is not None and len(v) != n:
            raise self.err(name, f"must have {n} entries, got {len(v)}")
        if not v:
            raise self.err(name, "must not be empty")
        return tuple(self._check_number(f"{name}[{i}]", x, lo, hi, lo_open)
                     for i, x in enumerate(v))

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

    def sub(self, name: str, required: bool = True) -> "_Reader":
        v = self._pop(name, _REQUIRED if required else {})
        return _Reader(v, self._k(name), self.file)

    def done(self) -> None:
        for name in self.table:
            raise self.err(name, "unknown key")


_REQUIRED = object()


def _interval(r: _Reader, name: str, default: Any = None, *, lo: float | None = None,
              lo_open: bool = False) -> tuple[float, float]:
    v = r.numbers(name, default, n=2, lo=lo, lo_open=lo_open)
    if not v[0] <= v[1]:
        raise r.err(name, f"lower end {v[0]} exceeds upper end {v[1]}")
    return (v[0], v[1])


def _polynomial(r: _Reader, name: str) -> tuple[float, ...]:
    c = r.numbers(name)
    if c[0] == 0.0:
        raise r.err(name, "leading coefficient must be non-zero")
    return c


def _check_stable(r: _Reader, num: tuple[float, ...], den: tuple[float, ...], what: str,
                  strictly_proper: bool = True) -> None:
    import numpy as np

    if strictly_proper and len(num) >= len(den):
        raise r.err("num", f"{what} must be strictly proper")
    if np.any(np.roots(den).real >= 0.0):
        raise r.err("den", f"{what} must be asymptotically stable")


# --------------------------------------------------------------------------- sections


def _beam(r: _Reader) -> Beam:
    b = Beam(sigma=r.number("sigma", lo=0.0, lo_open=True),
             cross_coupling=r.number("cross_coupling", 0.0, lo=-0.99, hi=0.99),
             peak=r.number("peak", 1.0, lo=0.0, lo_open=True),
             optimum=r.numbers("optimum", n=2))  # type: ignore[arg-type]
    r.done()
    return b


def _plant(r: _Reader) -> Plant:
    p = Plant(num=_polynomial(r, "num"), den=_polynomial(r, "den"))
    _check_stable(r, p.num, p.den, "G_act")
    r.done()
    return p


def _wind(r: _Reader) -> Wind:
    w = Wind(num=_polynomial(r, "num"), den=_polynomial(r, "den"),
             sway_rms=r.number("sway_rms", lo=0.0),
             noise_sample_time=r.number("noise_sample_time", 0.01, lo=0.0, lo_open=True),
             distribution=r.string("distribution", "uniform", choices=("uniform", "normal")),
             direction=r.numbers("direction", [1.0, 1.0], n=2),  # type: ignore[arg-type]
             stationary_start=r.boolean("stationary_start", True))
    _check_stable(r, w.num, w.den, "H(s)")
    r.done()
    return w


def _qd(r: _Reader) -> QD:
    q = QD(gain_error=r.number("gain_error", 0.0, lo=-1.0, hi=1.0),
           offset=r.numbers("offset", [0.0, 0.0], n=2))  # type: ignore[arg-type]
    r.done()
    return q


def _limits(r: _Reader) -> Limits:
    lim = Limits(accel_max=r.numbers("accel_max", n=2, lo=0.0, lo_open=True),  # type: ignore[arg-type]
                 omega_min=r.number("omega_min", lo=0.0, lo_open=True),
                 omega_max=r.number("omega_max", lo=0.0, lo_open=True),
                 amplitude_min=r.number("amplitude_min", lo=0.0, lo_open=True),
                 resonance_margin=r.number("resonance_margin", 0.5, lo=0.0),
                 separation_min=r.number("separation_min", 1.0, lo=0.0),
                 stability_margin=r.number("stability_margin", 0.01, lo=0.0))
    if lim.omega_max <= lim.omega_min:
        raise r.err("omega_max", "must exceed omega_min")
    for p, acc in enumerate(lim.accel_max):
        if lim.amplitude_min * lim.omega_min**2 > acc:
            raise r.err(f"accel_max[{p}]", "no dither meets amplitude_min at omega_min")
    r.done()
    return lim


def _evaluation(r: _Reader) -> Evaluation:
    ev = Evaluation(horizon=r.number("horizon", lo=0.0, lo_open=True),
                    dt=r.number("dt", 0.002, lo=0.0, lo_open=True),
                    window=_interval(r, "window", lo=0.0),
                    train_seeds=r.ints("train_seeds"),
                    heldout_seeds=r.ints("heldout_seeds"))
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
    t = ThesisParams(k=r.numbers("k", n=2),  # type: ignore[arg-type]
                     omega=r.numbers("omega", n=2, lo=0.0, lo_open=True),  # type: ignore[arg-type]
                     dither_phase=r.numbers("dither_phase", n=2),  # type: ignore[arg-type]
                     washout=r.number("washout", lo=0.0, lo_open=True),
                     lowpass=r.number("lowpass", lo=0.0, lo_open=True),
                     demod_phase=r.string("demod_phase", "compensated",
                                          choices=("literal", "compensated")),
                     amplitude_printed=r.number("amplitude_printed", lo=0.0, lo_open=True),
                     amplitude_text=r.number("amplitude_text", lo=0.0, lo_open=True),
                     target_slow_pole=r.numbers("target_slow_pole", n=2),  # type: ignore[arg-type]
                     reported=r.numbers("reported", n=3, lo=0.0, hi=1.0))  # type: ignore[arg-type]
    if t.target_slow_pole[0] >= 0.0:
        raise r.err("target_slow_pole", "real part must be negative")
    r.done()
    return t


def _tuner(r: _Reader) -> TunerSettings:
    t = TunerSettings(k_range=_interval(r, "k_range", lo=0.0, lo_open=True),
                      washout_range=_interval(r, "washout_range", lo=0.0, lo_open=True),
                      lowpass_range=_interval(r, "lowpass_range", lo=0.0, lo_open=True),
                      demod_offset_range=_interval(r, "demod_offset_range", [-0.5, 0.5]),
                      omega_grid=r.number("omega_grid", 0.5, lo=0.0, lo_open=True),
                      maxiter=r.integer("maxiter", 20, lo=0),
                      popsize=r.integer("popsize", 8, lo=1),
                      seed=r.integer("seed", 0))
    r.done()
    return t


def parse_scenario(data: dict[str, Any], *, file: str | None = None) -> Scenario:
    """Validate a parsed TOML document and build a :class:`Scenario`.

    Raises
    ------
    InputError
        With ``key`` set to the dotted path of the offending entry.
    """
    r = _Reader(data, "", file)
    fmt = r.string("format")
    if fmt != FORMAT:
        raise r.err("format", f"must be {FORMAT!r}, got {fmt!r}")
    sc = Scenario(name=r.string("name", "esc scenario"),
                  beam=_beam(r.sub("beam")), plant=_plant(r.sub("plant")),
                  wind=_wind(r.sub("wind")), qd=_qd(r.sub("qd")),
                  limits=_limits(r.sub("limits")), evaluation=_evaluation(r.sub("evaluation")),
                  thesis=_thesis(r.sub("thesis")), tuner=_tuner(r.sub("tuner")),
                  source=file)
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
