"""Simulated identification experiments in the style of §2.2 of Ranka (2016).

A periodic swept sine rate command drives a closed-velocity-loop model (the "telescope"),
outputs are sampled at 200 Hz with additive measurement noise, anti-aliased and decimated
(§2.2.1), detrended (§2.2.2), and fed to FRF estimation and OKID/ERA.

The command is generated as a staircase held for one analysis sample (12.5 Hz for az) and
the anti-alias filter is causal and acts on the outputs only.  Then the decimated records
obey an exact discrete LTI relation (plant · filter, ZOH), which OKID needs: with a
continuous command and the same zero-phase filter on input and outputs, the band-limited
records near Nyquist are related non-causally and the observer recursion of OKID diverged
(see docs/gbt-model.md).  The identified model therefore contains the anti-alias filter;
:func:`frf_correction` removes filter and hold from FRFs for comparison with a model.  The fit
error (2.30) is evaluated on a separate square-wave validation record, as the dissertation validates
on velocity-loop step responses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import control
import numpy as np
import scipy.signal as ss

from qftsynth.errors import InputError
from qftsynth.modeling.frf import FrfEstimate, estimate_frf
from qftsynth.modeling.okid import EraResult, fit_error, okid_era

__all__ = [
    "ExperimentSettings",
    "swept_sine",
    "square_wave",
    "simulate",
    "antialias_decimate",
    "frf_correction",
    "measure",
    "IdentificationResult",
    "identify",
]


@dataclass(frozen=True)
class ExperimentSettings:
    """Settings of the §2.2 experiment (defaults: the az axis).

    Attributes
    ----------
    f0, f1 : float
        Sweep band in Hz (31.125 mHz–6.25 Hz for az, –12.5 Hz for el).
    period : float
        Duration of one sweep in s (our choice; a multiple of 1/f0 keeps it periodic).
    n_sweeps : int
        Repetitions averaged (10 in §2.2.2).
    fs : float
        Acquisition rate (200 Hz).
    fs_out : float
        Rate after anti-aliasing at fs_out/2 and decimation (12.5 Hz az, 25 Hz el).
    amplitude, offset : float
        Peak-to-peak 0.3 with DC offset 0.5 (rate-command units), §2.2.1.
    noise : float
        Measurement-noise standard deviation as a fraction of each output's (detrended,
        noise-free) standard deviation.
    markov, order : int
        OKID observer Markov parameters (60) and ERA order (40), §2.3.1.
    n_markov : int
        System Markov parameters formed for the Hankel matrix (180 = 3·markov).
    frf_detrend : str or False
        Per-sweep detrending inside the FRF estimate.  The records are already detrended
        as a whole (§2.2.2); detrending each sweep again would take a sawtooth out of the
        integrating encoder channel, identical in every sweep, which biases its FRF while
        keeping the coherence high.
    """

    f0: float = 0.031125
    f1: float = 6.25
    period: float = 64.0
    n_sweeps: int = 10
    fs: float = 200.0
    fs_out: float = 12.5
    amplitude: float = 0.3
    offset: float = 0.5
    noise: float = 0.02
    markov: int = 60
    order: int = 40
    n_markov: int = 180
    frf_detrend: str | Literal[False] = False
    validation_period: float = 20.0
    seed: int = 0
    outputs: tuple[str, ...] = field(default=("encoder", "tach", "tip_accel"))


def swept_sine(
    f0: float,
    f1: float,
    period: float,
    fs: float,
    n_sweeps: int,
    amplitude: float = 1.0,
    offset: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A periodic logarithmic swept sine, ``n_sweeps`` periods back to back.

    The end frequency is nudged (by far less than the frequency resolution) so that one
    period holds a whole number of cycles: the repeated sweep then has no phase jump, and
    each period is leakage-free without a window, as §2.2.2 assumes.

    Returns
    -------
    t, u : ndarray
    """
    if not (0 < f0 < f1 <= fs / 2):
        raise InputError("need 0 < f0 < f1 <= fs/2", key="f1")
    from scipy.optimize import brentq

    def cycles(f_end: float) -> float:
        k = f_end / f0
        return f0 * period * (k - 1) / np.log(k)

    target = np.floor(cycles(f1))
    f_end = brentq(lambda f: cycles(f) - target, f0 * 1.0001, f1)
    n = int(round(period * fs))
    t1 = np.arange(n) / fs
    one = ss.chirp(t1, f0=f0, t1=period, f1=f_end, method="logarithmic", phi=-90.0)
    u = offset + 0.5 * amplitude * np.tile(one, n_sweeps)
    return np.arange(u.size) / fs, u


def square_wave(period: float, duration: float, fs: float, amplitude: float, offset: float):
    """Square-wave rate command (the validation signal of §2.2.1: 0.4 Vpp, 0.4 V offset)."""
    t = np.arange(int(round(duration * fs))) / fs
    return t, offset + 0.5 * amplitude * ss.square(2 * np.pi * t / period)


def simulate(sys: control.StateSpace, u: np.ndarray, fs: float) -> np.ndarray:
    """Response of a continuous model to a sampled input held by ZOH at ``fs``.

    With fewer input channels than the model has inputs, the first inputs are driven.

    Returns
    -------
    ndarray, shape (N, n_outputs)
    """
    sys = control.ss(sys)
    u = np.atleast_2d(np.asarray(u, dtype=float))
    if u.shape[0] > u.shape[1]:
        u = u.T
    if u.shape[0] < sys.ninputs:
        # drive the first inputs only (the rate command of the GBT models)
        sys = control.ss(sys.A, sys.B[:, : u.shape[0]], sys.C, sys.D[:, : u.shape[0]])
    sysd = control.c2d(sys, 1.0 / fs, "zoh")
    resp = control.forced_response(sysd, U=u)
    return np.atleast_2d(resp.outputs).T


def antialias_decimate(x: np.ndarray, fs: float, fs_out: float, order: int = 8) -> np.ndarray:
    """Causal Butterworth low-pass at fs_out/2, then keep every (fs/fs_out)-th sample (§2.2.1)."""
    q = fs / fs_out
    if abs(q - round(q)) > 1e-9 or q < 1:
        raise InputError("fs must be an integer multiple of fs_out", key="fs_out")
    q = int(round(q))
    if q == 1:
        return np.asarray(x)
    sos = ss.butter(order, fs_out / 2, fs=fs, output="sos")
    return ss.sosfilt(sos, np.asarray(x, dtype=float), axis=0)[::q]


def frf_correction(freq_hz: np.ndarray, fs: float, fs_out: float, order: int = 8) -> np.ndarray:
    """Response of hold (at fs_out) and anti-alias filter (at fs), to divide measured FRFs by.

    The decimated output/input ratio of a plant G is G(jω)·H_zoh(jω)·F(e^{jω/fs}) below
    fs_out/2, with H_zoh(jω) = (1 − e^{−jωT})/(jωT), T = 1/fs_out.
    """
    w = 2 * np.pi * np.asarray(freq_hz, dtype=float)
    T = 1.0 / fs_out
    wt = np.where(w == 0, 1.0, w * T)
    hold = np.where(w == 0, 1.0, (1 - np.exp(-1j * wt)) / (1j * wt))
    sos = ss.butter(order, fs_out / 2, fs=fs, output="sos")
    _, f = ss.sosfreqz(sos, worN=np.asarray(freq_hz, dtype=float), fs=fs)
    return hold * f


def measure(
    sys: control.StateSpace,
    u: np.ndarray,
    s: ExperimentSettings,
    rng: np.random.Generator,
    *,
    noise_std: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Simulate a held command, add measurement noise at fs, anti-alias, decimate, detrend.

    Parameters
    ----------
    u : ndarray
        Command samples at ``s.fs_out`` (held between samples).
    noise_std : ndarray, optional
        Noise standard deviation per output; default ``s.noise`` times the output's
        detrended standard deviation.

    Returns
    -------
    u_d, y_d, noise_std : ndarray
        Detrended input (N,) and outputs (N, n_out) at ``fs_out``, and the noise levels.
    """
    q = int(round(s.fs / s.fs_out))
    y = simulate(sys, np.repeat(np.asarray(u, dtype=float), q), s.fs)
    std = (
        s.noise * ss.detrend(y, axis=0).std(axis=0) if noise_std is None else np.asarray(noise_std)
    )
    y = y + rng.standard_normal(y.shape) * std
    return ss.detrend(u), ss.detrend(antialias_decimate(y, s.fs, s.fs_out), axis=0), std


@dataclass(frozen=True)
class IdentificationResult:
    """Everything the §2.2–2.3 reproduction produces.

    Attributes
    ----------
    frf : FrfEstimate
        Measured FRF and coherence (rate_cmd → each output) at ``fs_out``.
    era : EraResult
        Identified discrete model (OKID/ERA).
    fit : dict
        ``{"ident": {output: e%}, "model": {output: e%}}`` on the validation record (2.30);
        "model" is the first-principles (reduced surrogate) model, "ident" the OKID model.
    validation : dict
        Time, measured and simulated validation records (arrays).
    settings : ExperimentSettings
    noise_std : ndarray
    """

    frf: FrfEstimate
    era: EraResult
    fit: dict
    validation: dict
    settings: ExperimentSettings
    noise_std: np.ndarray


def identify(
    truth: control.StateSpace,
    model: control.StateSpace | None,
    s: ExperimentSettings,
    progress=None,
) -> IdentificationResult:
    """Run the swept-sine experiment on ``truth``, identify, and validate.

    Parameters
    ----------
    truth : control.StateSpace
        The "telescope": SISO-input (rate_cmd) model whose outputs are measured.
    model : control.StateSpace or None
        First-principles model to compare in the fit-error table (same I/O).
    s : ExperimentSettings
    progress : callable, optional
        ``progress(iterable, total=, desc=)`` wrapper for the steps.
    """
    truth = control.ss(truth.A, truth.B[:, :1], truth.C, truth.D[:, :1])
    rng = np.random.default_rng(s.seed)
    steps = ["sweep", "frf", "okid", "validate"]
    it = progress(steps, total=len(steps), desc="identification") if progress else steps
    out: dict = {}
    for step in it:
        if step == "sweep":
            _, u = swept_sine(s.f0, s.f1, s.period, s.fs_out, s.n_sweeps + 1, s.amplitude, s.offset)
            out["u"], out["y"], out["std"] = measure(truth, u, s, rng)
        elif step == "frf":
            # the first period carries the start-up transient; average the steady-state ones
            n1 = out["u"].size // (s.n_sweeps + 1)
            out["frf"] = estimate_frf(
                out["u"][n1:], out["y"][n1:], s.fs_out, n_sweeps=s.n_sweeps, detrend=s.frf_detrend
            )
        elif step == "okid":
            out["era"] = okid_era(
                out["u"], out["y"], 1.0 / s.fs_out, p=s.markov, order=s.order, n_markov=s.n_markov
            )
        else:
            _, uv = square_wave(s.validation_period, 2 * s.validation_period, s.fs_out, 0.4, 0.4)
            uvd, yvd, _ = measure(truth, uv, s, rng, noise_std=out["std"])
            # the identified model gets the raw command (offset included: the start-up step
            # is part of the record) and its output is detrended like the measurement
            ident = np.atleast_2d(control.forced_response(out["era"].sys, U=uv).outputs).T
            ident = ss.detrend(ident, axis=0)
            fits = {"ident": dict(zip(s.outputs, map(float, fit_error(yvd, ident)), strict=True))}
            sims = {"ident": ident}
            if model is not None:
                m = control.ss(model.A, model.B[:, :1], model.C, model.D[:, :1])
                q = int(round(s.fs / s.fs_out))
                ym = ss.detrend(
                    antialias_decimate(simulate(m, np.repeat(uv, q), s.fs), s.fs, s.fs_out), axis=0
                )
                fits["model"] = dict(zip(s.outputs, map(float, fit_error(yvd, ym)), strict=True))
                sims["model"] = ym
            out["fit"] = fits
            out["validation"] = dict(t=np.arange(uvd.size) / s.fs_out, u=uvd, measured=yvd, **sims)
    return IdentificationResult(
        frf=out["frf"],
        era=out["era"],
        fit=out["fit"],
        validation=out["validation"],
        settings=s,
        noise_std=out["std"],
    )
