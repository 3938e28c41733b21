"""The ``qftsynth compare`` counts of a GBT ESO design, fast, on the continuous loop.

:mod:`qftsynth.gbt.compare` simulates every design in discrete time (Ts = 0.02 s) on the
full two-input surrogate; a re-tune needs the same counts thousands of times.  Here they are
computed on the *continuous* SISO loop of each axis (``u = C_r·r − C_eq·y``,
:func:`qftsynth.gbt.coupled.equivalent_controller` / ``reference_controller``) by FFT
convolution on fixed grids, the plant's responses evaluated once:

* position step (unit, 60 s): overshoot (%), 2 % settling time (s), peak rate command
  ``peak_u`` — the count the hand design won;
* track-joint torque event (unit, 40 s): peak and RMS encoder error;
* wind torque (the compare's seeded realisation, 100 s warm-up, 300 s window): RMS and peak
  encoder error, RMS tip acceleration, RMS and peak rate command.

The inputs and windows are those of :mod:`qftsynth.gbt.sim`; the differences from the
compare's figures are those of the continuous against the sampled loop (under 1 % on the
bundled designs, tested).  Nothing here certifies: the counts of a stored design are those of
``qftsynth compare``.

The peak rate command of a reference step also has a bound from the frequency response
alone (:func:`step_peak_bound`): for a stable ``G`` (here ``u/r``),

    u(t) = G(0) + (2/π)·∫₀^∞ Im G(jω)·cos(ωt)/ω dω   (t > 0),

so ``sup_t |u(t)| <= |G(0)| + (2/π)·∫₀^∞ |Im G(jω)|/ω dω``.  (Differentiate the step
response ``∫₀ᵗ g``, with ``g(t) = −(2/π)∫ Im G(jω) sin(ωt) dω`` for a causal real ``g``, and
let ``t → ∞`` for the constant.)  It holds for proper ``G`` (a feed-through only adds to
``Re G``), is a spec on ``|Im G(jω)|`` that a frequency-domain checker can evaluate, and is
conservative: the bound's ratio to the simulated peak is reported next to it.

References
----------
- Ranka, T. (2016), §3.2.3 (the simulations of Figs. 3.13-3.15).
- Papoulis, A. (1962). *The Fourier Integral and its Applications*, §10-2 (the real and
  imaginary parts of a causal function's transform).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import control
import numpy as np

from . import coupled as cp
from .compare import ELEVATIONS
from .model import TS, position_loop
from .sim import _sampled_plant, step_metrics, track_joint_torque, wind_torque

__all__ = [
    "COUNTS",
    "CountEvaluator",
    "step_peak_bound",
    "reference_effort_response",
]


COUNTS = (
    ("step", "overshoot_pct"),
    ("step", "settling_time_s"),
    ("step", "peak_u"),
    ("track_joint", "peak_encoder_error"),
    ("track_joint", "rms_encoder_error"),
    ("wind", "rms_encoder_error"),
    ("wind", "peak_encoder_error"),
    ("wind", "rms_tip_accel"),
    ("wind", "rms_u"),
    ("wind", "peak_u"),
)
"""The simulated metrics of ``qftsynth compare`` (:data:`qftsynth.gbt.compare.METRICS`), in
its order; every one is better when smaller."""


def _discrete_response(plant: control.StateSpace, Ts: float, z: np.ndarray) -> np.ndarray:
    """The ZOH-sampled plant (:func:`qftsynth.gbt.sim._sampled_plant`, the compare's) on
    ``z``, through the eigen-decomposition of its A (distinct modes), shape (n_z, 2, 2)."""
    pd = _sampled_plant(plant, Ts)
    A, B, C, D = (np.asarray(m) for m in (pd.A, pd.B, pd.C, pd.D))
    lam, V = np.linalg.eig(A)
    Bt, Ct = np.linalg.solve(V, B), C @ V
    return np.einsum("ik,fk,kj->fij", Ct, 1.0 / (z[:, None] - lam[None, :]), Bt) + D


def _eval(tf: control.TransferFunction, s: np.ndarray) -> np.ndarray:
    n, d = cp._numden(tf)
    return np.polyval(n, s) / np.polyval(d, s)


class CountEvaluator:
    """The compare counts of ESO designs of one axis at the four elevations (module docstring).

    The loop is the compare's: the plant sampled by ZOH at Ts = 0.02 s, the ESO law by Tustin
    (a substitution of ``s``, so the law's response at ``z = e^{jωTs}`` is the continuous
    law's at ``s = (2/Ts)·(z − 1)/(z + 1)``).  The inputs are sampled on one DFT grid of
    32768 samples (655 s); each response is a circular convolution, equal to the compare's
    simulation up to the wrap-around of what has not decayed within the period.

    Parameters
    ----------
    axis : {"az", "el"}
    elevations : sequence of float
    seed : int
        Seed of the wind realisation (that of ``qftsynth compare``, default 0).
    """

    def __init__(self, axis: str, elevations: Sequence[float] = ELEVATIONS, seed: int = 0) -> None:
        self.axis = axis
        self.elevations = tuple(float(e) for e in elevations)
        self.n = n = 32768
        w = 2 * np.pi * np.fft.rfftfreq(n, TS)
        w[0] = 1e-9  # the plant and C_eq have integrators; every closed-loop map is finite
        z = np.exp(1j * w * TS)
        self.s_tustin = (2.0 / TS) * (z - 1.0) / (z + 1.0)
        self.P = np.array(
            [_discrete_response(position_loop(axis, e), TS, z) for e in self.elevations]
        )  # (n_el, n_w, [encoder, tip_accel], [rate_cmd, torque])
        t = np.arange(n) * TS
        self.t = t
        # a square wave whose first half (327 s) is the step: its response over the compare's
        # 60 s is the step response
        self.R = np.fft.rfft((t < t[-1] / 2).astype(float))
        self.TJ = np.fft.rfft(track_joint_torque(t))
        self.n_step = int(round(60.0 / TS)) + 1
        self.n_tj = int(round(40.0 / TS)) + 1
        n0, nw = int(round(100.0 / TS)), int(round(300.0 / TS)) + 1
        self.wind_window = slice(n0, n0 + nw)
        self.W = np.fft.rfft(wind_torque(n0 + nw, seed, TS), n=n)

    def maps(self, loop: cp.EsoLoop) -> dict[str, np.ndarray]:
        """The sampled loop's maps on the DFT grid, shape (n_el, n_w) each: ``yr``, ``ur``
        (reference → encoder, rate command), ``yd``, ``ud``, ``ad`` (torque → encoder, rate
        command, tip acceleration)."""
        s = self.s_tustin
        ceq = _eval(cp.equivalent_controller(loop), s)
        cr = _eval(cp.reference_controller(loop), s)
        P = self.P
        Pu, Pd, Au, Ad = P[..., 0, 0], P[..., 0, 1], P[..., 1, 0], P[..., 1, 1]
        S = 1.0 / (1.0 + ceq[None, :] * Pu)
        ud = -ceq[None, :] * Pd * S
        return {
            "yr": Pu * cr[None, :] * S,
            "ur": cr[None, :] * S,
            "yd": Pd * S,
            "ud": ud,
            "ad": Ad + Au * ud,
        }

    def counts(self, loop: cp.EsoLoop) -> dict[tuple[str, str], np.ndarray]:
        """Every count of :data:`COUNTS` at every elevation: ``{(scenario, metric): (n_el,)}``."""
        f = self.maps(loop)
        n = self.n

        def resp(key: str, X: np.ndarray, sl: slice) -> np.ndarray:
            return np.fft.irfft(f[key] * X[None, :], n=n)[:, sl]

        step = slice(0, self.n_step)
        y, u = resp("yr", self.R, step), resp("ur", self.R, step)
        e = -resp("yd", self.TJ, slice(0, self.n_tj))
        sm = [step_metrics(self.t[step], yi) for yi in y]
        sl = self.wind_window
        ew, uw, aw = -resp("yd", self.W, sl), resp("ud", self.W, sl), resp("ad", self.W, sl)
        rms = lambda x: np.sqrt(np.mean(x**2, axis=1))  # noqa: E731
        peak = lambda x: np.max(np.abs(x), axis=1)  # noqa: E731
        return {
            ("step", "overshoot_pct"): np.array([m.overshoot_pct for m in sm]),
            ("step", "settling_time_s"): np.array([m.settling_time_s for m in sm]),
            ("step", "peak_u"): peak(u),
            ("track_joint", "peak_encoder_error"): peak(e),
            ("track_joint", "rms_encoder_error"): rms(e),
            ("wind", "rms_encoder_error"): rms(ew),
            ("wind", "peak_encoder_error"): peak(ew),
            ("wind", "rms_tip_accel"): rms(aw),
            ("wind", "rms_u"): rms(uw),
            ("wind", "peak_u"): peak(uw),
        }


def reference_effort_response(
    loops: Sequence[cp.EsoLoop], elevation: float, omega: np.ndarray
) -> np.ndarray:
    """The reference → rate-command map of the 2×2 loop, ``(I + C_eq·P)⁻¹·C_r``, on ``omega``.

    ``P`` is the coupled rate command → encoder plant (:func:`qftsynth.gbt.coupled.position_plant`),
    ``C_eq`` and ``C_r`` the diagonal feedback and reference parts of the two ESO laws.

    Returns
    -------
    ndarray, shape (n_omega, 2, 2)
        Element (i, j): axis j's reference to axis i's rate command.
    """
    omega = np.asarray(omega, float)
    s = 1j * omega
    P = cp.response_on_grid(cp.position_plant(elevation), omega)
    ceq = np.stack([_eval(cp.equivalent_controller(L), s) for L in loops], axis=-1)
    cr = np.stack([_eval(cp.reference_controller(L), s) for L in loops], axis=-1)
    eye = np.eye(2)
    M = eye + ceq[:, :, None] * P  # (I + C·P), C diagonal: row i scaled by c_i
    return np.linalg.solve(M, eye[None] * cr[:, None, :])


def step_peak_bound(G: np.ndarray, omega: np.ndarray, g0: complex | float = 0.0) -> float:
    """``|G(0)| + (2/π)·∫ |Im G(jω)|/ω dω``, a bound on ``sup_t |step response|`` (module
    docstring), by the trapezoidal rule in ``ln ω`` on ``omega`` plus both tails.

    Parameters
    ----------
    G : ndarray
        ``G(jω)`` on ``omega`` (ascending, > 0; dense around lightly damped modes).
    omega : ndarray
    g0 : complex
        ``G(0)``.

    Notes
    -----
    Tails: below ``omega[0]`` ``|Im G|/ω`` is taken constant at its first value (``Im G``
    is odd and smooth at 0), above ``omega[-1]`` ``|Im G| ∝ 1/ω`` (a proper G).  Each is
    reported inside the total, not bounded separately; a grid is adequate when halving its
    spacing changes the value by less than the margin the spec leaves.
    """
    omega = np.asarray(omega, float)
    f = np.abs(np.imag(G)) / omega
    x = np.log(omega)
    body = float(np.sum(0.5 * (f[1:] * omega[1:] + f[:-1] * omega[:-1]) * np.diff(x)))
    low = float(f[0] * omega[0])
    high = float(f[-1] * omega[-1])  # ∫_W^∞ c/ω² dω = c/W with c = |Im G(W)|·W
    return abs(complex(g0)) + (2.0 / math.pi) * (body + low + high)
