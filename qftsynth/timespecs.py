"""Time-domain specifications translated into QFT tracking bounds and loop-type bounds.

A step-response spec "overshoot ≤ Mp, 2 % settling time ≤ t_s" becomes the classic pair of
tracking models (Horowitz and Sidi 1972; Houpis, Rasmussen and Garcia-Sanz 2006,
"tracking models"), the envelope of acceptable closed-loop responses y/r:

* the upper model, the fastest acceptable response: a second-order pair with a real zero at
  its real part, ``T_U(s) = (ωn²/a)·(s + a)/(s² + 2ζωn·s + ωn²)``, ``a = ζωn``, whose step
  response overshoots by exactly Mp and settles (2 %) in exactly t_s;
* the lower model, the slowest acceptable response: a third-order, overdamped-looking model
  ``T_L(s) = σ·ω_L²/((s + σ)(s² + 2ζ_L·ω_L·s + ω_L²))`` with ζ_L = 0.95 and the real pole
  ``σ = 60·ζ_L·ω_L`` far out, which settles in exactly t_s with an overshoot below 0.01 %.

Both are found by scaling: the overshoot depends on ζ only (solved by bisection on the closed-form
step response), the settling time scales as 1/ωn (the lower model's from python-control's
``step_info`` on the normalised model).  On the GBT's
specs of Ranka (2016) — overshoot 20 %, settling 15 s — this gives bounds within 0.3 dB of the
dissertation's (3.19) over its band (tests/test_timespecs.py).

The models are *a translation*, the standard one of QFT, not an equivalence: a closed loop
whose |F·T| lies between |T_L| and |T_U| at every frequency usually, not provably, has a step
response inside the envelope.  The certificate checks the frequency bounds; the report prints
the translation.

A steady-state error spec "|e_ss| ≤ ε for a step / ramp / parabola" is a loop-type condition:
with ``e = S·r`` and ``r = 1/s^(k+1)``, ``e_ss = lim_{s→0} S(s)/s^k``.  The checker evaluates
the limit exactly from the loop's polynomials (:func:`steady_state_error`); synthesis sees it as
the sufficient low-frequency bound ``|S(jω)| ≤ ε·ω^k`` below the lowest design frequency.

A disturbance-step limit ``kind = "disturbance_step"`` bounds a time response: with
``y = P·u + G_d·d`` and ``u = −C·H·y``, a unit step in ``d`` must keep ``|u(t)| <= limit``
(``signal = "input"``, the map ``u/d = −C·H·G_d/(1 + P·C·H)``) or ``|y(t)| <= limit``
(``signal = "output"``, ``y/d = G_d/(1 + P·C·H)``) for every t (or every t up to ``horizon``).
It is not translated into a frequency bound the checker would accept instead: the checker
simulates every member's closed loop (:mod:`qftsynth.check.timedomain`).  Synthesis, which
works at frequencies, is guided by the surrogate ``|C·H·G_d·S(jω)| <= limit/κ`` (resp.
``|G_d·S|``), with the safety factor κ (``safety``, default 1) raised by the exchange each
time the checker measures a peak above the limit and lowered when the surrogate is what
makes the structure infeasible (:mod:`qftsynth.synth.timedomain`).  The surrogate is
neither necessary nor sufficient: the step peak of a map can exceed its H∞ norm (a resonance
excited by the step's edge) and fall far below it (a peak at a frequency the step hardly
excites), which is why the time response, not the surrogate, is what is certified.

References
----------
- Horowitz, I. M. and Sidi, M. (1972). Synthesis of feedback systems with large plant
  ignorance for prescribed time-domain tolerances. *Int. J. Control* 16(2), 287-309.
- Houpis, C. H., Rasmussen, S. J. and Garcia-Sanz, M. (2006). *Quantitative Feedback Theory:
  Fundamentals and Applications*, 2nd ed. CRC Press.
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*. PhD
  dissertation, Case Western Reserve University, §3.2.2 (the outer-loop specs (3.19)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ._validate import any_spec_key, unknown_key
from .errors import InputError
from .expr import Expression

__all__ = [
    "StepModels",
    "step_models",
    "steady_state_error",
    "INPUT_ORDERS",
    "DisturbanceStep",
    "disturbance_step",
    "DISTURBANCE_STEP_KEYS",
    "STEP_SIGNALS",
]

INPUT_ORDERS = {"step": 0, "ramp": 1, "parabola": 2}
"""Reference inputs of a steady-state error spec and their order k (r = 1/s^(k+1))."""

STEP_SIGNALS = {"input": "|u(t)|", "output": "|y(t)|"}
"""Signals a ``disturbance_step`` spec may limit, and how they are written in reports."""
DISTURBANCE_STEP_KEYS = ("kind", "disturbance", "signal", "limit", "horizon", "safety", "name")
"""Keys of a ``disturbance_step`` spec in a ``[[spec]]`` table."""

ZETA_L = 0.95
FAR = 60.0


@dataclass(frozen=True)
class StepModels:
    """The tracking models of a step-response spec and their own step metrics.

    Parameters
    ----------
    overshoot : float
        The spec's largest overshoot, a fraction (0.2 for 20 %).
    settling_time : float
        The spec's 2 % settling time, s.
    zeta, omega_n : float
        Damping ratio and natural frequency (rad/s) of the upper model's second-order part.
    upper, lower : str
        The upper and lower tracking models ``T_U``, ``T_L`` as expressions in s.
    upper_overshoot : float
        The upper model's own overshoot, a fraction.
    upper_settling, lower_settling : float
        The models' own 2 % settling times, s.
    """

    overshoot: float
    settling_time: float
    zeta: float
    omega_n: float
    upper: str  # expressions in s, for the problem's tracking spec
    lower: str
    upper_overshoot: float
    upper_settling: float
    lower_settling: float

    def describe(self) -> str:
        """The spec and its two models in words, for reports.

        Returns
        -------
        str
            One line.
        """
        return (
            f"step spec overshoot ≤ {100 * self.overshoot:g} %, 2 % settling ≤ "
            f"{self.settling_time:g} s → T_U = {self.upper} (ζ = {self.zeta:.4g}, "
            f"ωn = {self.omega_n:.4g} rad/s: overshoot {100 * self.upper_overshoot:.2f} %, "
            f"settling {self.upper_settling:.3g} s), T_L = {self.lower} (settling "
            f"{self.lower_settling:.3g} s, overshoot < 0.01 %)"
        )


def _lower_tf(wl: float):
    import control

    sigma = FAR * ZETA_L * wl
    return control.tf([sigma * wl**2], np.polymul([1.0, sigma], [1.0, 2 * ZETA_L * wl, wl**2]))


def _info(sys) -> dict:
    import control

    # the normalised models settle within 4-30 s: a 100 s horizon at 0.01 s resolves the 2 %
    # settling instant to about 0.2 %
    t = np.linspace(0.0, 100.0, 10_001)
    return control.step_info(sys, T=t, SettlingTimeThreshold=0.02)


_T = np.linspace(0.0, 80.0, 20_001)  # 0.004 s: the 2 % instant to better than 0.1 %


def _upper_step(z: float) -> np.ndarray:
    """Closed-form step response of the normalised upper model (ωn = 1, zero at a = ζ < 1):
    ``y = y0 + y0'/a`` with y0 the standard second-order response, on ``_T``."""
    wd = math.sqrt(1 - z * z)
    e = np.exp(-z * _T)
    return 1 - e * (np.cos(wd * _T) + (z / wd) * np.sin(wd * _T)) + e * np.sin(wd * _T) / (z * wd)


def _settling(y: np.ndarray) -> float:
    out = np.flatnonzero(np.abs(y - 1.0) > 0.02)
    return float(_T[min(out[-1] + 1, _T.size - 1)]) if out.size else 0.0


@lru_cache(maxsize=64)
def _normalised_upper(overshoot: float) -> tuple[float, float, float]:
    """ζ whose upper model overshoots by ``overshoot``, its settling time at ωn = 1 and its
    overshoot (closed form; the tests confirm both with python-control's ``step_info``)."""
    from scipy.optimize import brentq

    def f(z: float) -> float:
        return float(np.max(_upper_step(z))) - 1.0 - overshoot

    lo, hi = 0.05, 0.999  # at ζ = 1 the zero cancels the overshoot exactly
    if not f(lo) > 0 > f(hi):
        raise InputError(
            f"overshoot {overshoot:g} cannot be met by the second-order model "
            "with its zero (its overshoot ranges over about 0.0001..0.85)",
            key="overshoot",
        )
    z = brentq(f, lo, hi, xtol=1e-7)
    y = _upper_step(z)
    return z, _settling(y), float(np.max(y)) - 1.0


@lru_cache(maxsize=1)
def _normalised_lower() -> float:
    return float(_info(_lower_tf(1.0))["SettlingTime"])


def step_models(overshoot: float, settling_time: float) -> StepModels:
    """The upper and lower tracking models of a step spec (module docstring).

    Parameters
    ----------
    overshoot : float
        The largest overshoot allowed, a fraction in (0, 1) (0.2 for 20 %).
    settling_time : float
        The 2 % settling time allowed, seconds.

    Returns
    -------
    StepModels
        The upper model (second order with a zero, meeting the overshoot and settling time)
        and the lower model (third order, ζ = 0.95 and a far pole) as expression texts, with
        their own metrics.

    Raises
    ------
    InputError
        A value that is not a number or out of range.
    """
    for key, v in (("overshoot", overshoot), ("settling_time", settling_time)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"must be a number, got {v!r}", key=key)
    if not 0.0 < overshoot < 1.0:
        raise InputError(
            f"must be a fraction in (0, 1) (0.2 for 20 %), got {overshoot:g}", key="overshoot"
        )
    if not 1e-6 <= settling_time <= 1e6:
        raise InputError(
            f"must be a time in seconds between 1e-6 and 1e6, got {settling_time:g}",
            key="settling_time",
        )
    zeta, ts1, over1 = _normalised_upper(float(overshoot))
    wn = ts1 / settling_time
    wl = _normalised_lower() / settling_time
    a = zeta * wn
    sigma = FAR * ZETA_L * wl
    upper = f"({wn**2 / a:.10g}*s + {wn**2:.10g})/(s^2 + {2 * zeta * wn:.10g}*s + {wn**2:.10g})"
    lower = (
        f"{sigma * wl**2:.10g}/((s + {sigma:.10g})*(s^2 + {2 * ZETA_L * wl:.10g}*s + {wl**2:.10g}))"
    )
    # the models' own metrics, from their normalised versions scaled in time
    return StepModels(
        float(overshoot),
        float(settling_time),
        float(zeta),
        float(wn),
        upper,
        lower,
        over1,
        ts1 / wn,
        _normalised_lower() / wl,
    )


def _low_order(p: np.ndarray, tol: float = 1e-12) -> tuple[int, float]:
    """(order, coefficient) of the lowest-order non-zero term of a polynomial (descending)."""
    c = np.asarray(p, dtype=float)[::-1]
    scale = float(np.max(np.abs(c))) if c.size else 0.0
    for i, x in enumerate(c):
        if abs(x) > tol * scale:
            return i, float(x)
    return c.size, 0.0


def _shift_to_q(p: np.ndarray) -> np.ndarray:
    """Coefficients of p(q + 1) (descending): a z-polynomial in q = z − 1."""
    return np.atleast_1d(np.poly1d(np.asarray(p, dtype=float))(np.poly1d([1.0, 1.0])).coeffs)


def steady_state_error(
    num_l: np.ndarray, den_l: np.ndarray, order: int, dt: float | None = None
) -> float:
    """Exact ``e_ss = lim S/s^k`` of the unity-feedback loop ``L = num_l/den_l``.

    ``order`` k: 0 step, 1 ramp, 2 parabola.  For a discrete loop (``dt``) the limit is
    ``Ts^k·lim_{z→1} S(z)/(z − 1)^k`` (sampled step, ramp ``kTs``, parabola ``(kTs)²/2``).
    Returns ``inf`` when the loop type is below k.

    Parameters
    ----------
    num_l, den_l : ndarray
        Coefficients of the loop, descending powers of s (or z).
    order : {0, 1, 2}
        The reference: step, ramp or parabola.
    dt : float, optional
        Sample time in seconds of a discrete loop.

    Returns
    -------
    float
        The final value of the error for the unit step, ramp or parabola; ``inf`` when the
        loop type is below ``order``.
    """
    a, b = np.asarray(den_l, dtype=float), np.asarray(num_l, dtype=float)
    total = np.polyadd(a, b)
    if dt is not None:
        a, total = _shift_to_q(a), _shift_to_q(total)
    na, ca = _low_order(a)
    nt, ct = _low_order(total)
    e = na - order - nt
    if ct == 0.0:
        return math.inf
    if e > 0:
        return 0.0
    if e < 0:
        return math.inf
    return abs(ca / ct) * (dt**order if dt is not None else 1.0)


@dataclass(frozen=True)
class DisturbanceStep:
    """A time-domain limit on the response to a unit step in a disturbance ``d``.

    ``y = P·u + G_d·d``, ``u = −C·H·y`` (regulation, r = 0): the limit is on ``|u(t)|``
    (``signal = "input"``) or ``|y(t)|`` (``"output"``) for every ``t`` in ``[0, horizon]``
    (``horizon`` None: every ``t >= 0``).  See the module docstring for how it is checked and
    synthesised.

    Attributes
    ----------
    disturbance : Expression
        ``G_d(s)``: rational, in s, without free parameters or delay.
    signal : {"input", "output"}
    limit : float
        The largest admissible ``|u(t)|`` (or ``|y(t)|``), in the signal's units.
    horizon : float or None
        End of the time window (s) where the limit applies.
    safety : float
        The initial κ > 0 of the frequency-domain surrogate ``|map(jω)| <= limit/κ`` that
        guides synthesis (the exchange tunes it, :mod:`qftsynth.synth.timedomain`; the checker
        does not use it).
    """

    disturbance: Expression
    signal: str
    limit: float
    horizon: float | None = None
    safety: float = 1.0

    def __post_init__(self) -> None:
        if self.signal not in STEP_SIGNALS:
            raise InputError(
                f"must be one of {', '.join(STEP_SIGNALS)}, got {self.signal!r}", key="signal"
            )
        for key, v in (("limit", self.limit), ("safety", self.safety)):
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not math.isfinite(v)
                or not v > 0
            ):
                raise InputError(f"must be a finite number > 0, got {v!r}", key=key)
        h = self.horizon
        if h is not None and (
            isinstance(h, bool) or not isinstance(h, (int, float)) or not math.isfinite(h) or h <= 0
        ):
            raise InputError(f"must be a positive time in seconds, got {h!r}", key="horizon")
        e = self.disturbance
        if not isinstance(e, Expression):
            raise InputError("must be an expression in s (a string), G_d(s)", key="disturbance")
        if e.variable != "s" or e.parameters:
            raise InputError(
                "G_d must be an expression in s without free parameters"
                + (f" (has {', '.join(e.parameters)})" if e.parameters else ""),
                key="disturbance",
            )
        if e.has_delay:
            raise InputError(
                "G_d cannot contain a delay: the time response is simulated with "
                "python-control, which has no pure delay (write a Padé "
                "approximation into the expression if that is acceptable)",
                key="disturbance",
            )
        num, _, _ = e.rational()
        if np.all(num == 0):
            raise InputError("G_d is identically zero", key="disturbance")
        object.__setattr__(self, "limit", float(self.limit))
        object.__setattr__(self, "safety", float(self.safety))
        if h is not None:
            object.__setattr__(self, "horizon", float(h))

    @property
    def surrogate(self) -> float:
        """The bound ``limit/κ`` of the frequency-domain surrogate that guides synthesis."""
        return self.limit / self.safety

    def describe(self) -> str:
        """The spec in words, for reports.

        Returns
        -------
        str
            One line.
        """
        window = f"0 ≤ t ≤ {self.horizon:g} s" if self.horizon else "all t ≥ 0"
        return (
            f"{STEP_SIGNALS[self.signal]} ≤ {self.limit:g} for a unit step in d through "
            f"G_d = {self.disturbance.text}, {window} (time domain, simulated)"
        )

    def to_json(self) -> dict:
        """The spec's keys as in a ``[[spec]]`` table (defaults left out).

        Returns
        -------
        dict
            JSON-ready.
        """
        out = {"disturbance": self.disturbance.text, "signal": self.signal, "limit": self.limit}
        if self.horizon is not None:
            out["horizon"] = self.horizon
        if self.safety != 1.0:
            out["safety"] = self.safety
        return out


def disturbance_step(raw) -> tuple[DisturbanceStep, str]:
    """``(DisturbanceStep, name)`` from a ``[[spec]]`` table of ``kind = "disturbance_step"``.

    Parameters
    ----------
    raw : mapping
        The ``[[spec]]`` table as parsed TOML.

    Returns
    -------
    DisturbanceStep
        The validated spec.
    name : str
        The table's ``name`` (empty when it has none).

    Raises
    ------
    InputError
        Naming the key: an unknown key, a missing ``disturbance``, ``signal`` or ``limit``, a
        signal other than input/output, a non-positive limit or horizon, a safety below 1, a
        G_d that does not parse, has free parameters or a delay.
    """
    from .expr import parse_expression

    for key in raw:
        if key not in DISTURBANCE_STEP_KEYS:
            raise InputError(
                unknown_key(
                    str(key),
                    sorted(DISTURBANCE_STEP_KEYS),
                    lead="unknown key for kind disturbance_step",
                    valid_elsewhere=any_spec_key(),
                ),
                key=str(key),
            )
    for key, what in (
        ("disturbance", "G_d(s), the path from d to the output y"),
        ("signal", '"input" (|u(t)|) or "output" (|y(t)|)'),
        ("limit", "the largest admissible |u(t)| or |y(t)|"),
    ):
        if key not in raw:
            raise InputError(f"missing: kind disturbance_step needs {key}, {what}", key=key)
    text = raw["disturbance"]
    if isinstance(text, (int, float)) and not isinstance(text, bool) and math.isfinite(text):
        text = repr(float(text))
    if not isinstance(text, str):
        raise InputError("must be an expression in s (a string), G_d(s)", key="disturbance")
    try:
        gd = parse_expression(text)
    except InputError as err:
        raise err.located(key_prefix="disturbance") from None
    name = raw.get("name", "")
    if not isinstance(name, str):
        raise InputError("name must be a string", key="name")
    signal = raw["signal"]
    if not isinstance(signal, str):
        raise InputError(f"must be one of {', '.join(STEP_SIGNALS)}, got {signal!r}", key="signal")
    return DisturbanceStep(
        gd, signal, raw["limit"], raw.get("horizon"), raw.get("safety", 1.0)
    ), name
