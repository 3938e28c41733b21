"""Frequency-response estimation from input/output records, (2.24) of Ranka (2016).

Records are detrended, the cross and auto spectra are computed per repeated sweep with
scipy.signal.csd/welch and averaged over sweeps; FRF = S_yu/S_uu and the coherence
γ² = |S_yu|²/(S_uu S_yy).  Following §2.2.2 no window is used by default: a periodic swept
sine has no leakage when each segment is one period.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.signal as ss

from qftsynth.errors import InputError

__all__ = ["FrfEstimate", "estimate_frf", "split_sweeps"]


@dataclass(frozen=True)
class FrfEstimate:
    """An estimated frequency response.

    Attributes
    ----------
    freq_hz : ndarray, shape (n_f,)
    frf : ndarray, shape (n_out, n_f)
        Complex S_yu/S_uu per output.
    coherence : ndarray, shape (n_out, n_f)
        γ² of (2.24), in [0, 1].
    n_averages : int
        Number of segments averaged.
    """

    freq_hz: np.ndarray
    frf: np.ndarray
    coherence: np.ndarray
    n_averages: int

    @property
    def omega(self) -> np.ndarray:
        return 2 * np.pi * self.freq_hz

    def band(self, fmin: float, fmax: float) -> FrfEstimate:
        """The estimate restricted to fmin ≤ f ≤ fmax."""
        m = (self.freq_hz >= fmin) & (self.freq_hz <= fmax)
        return FrfEstimate(self.freq_hz[m], self.frf[:, m], self.coherence[:, m], self.n_averages)


def split_sweeps(x: np.ndarray, n_sweeps: int) -> list[np.ndarray]:
    """Split a record of ``n_sweeps`` back-to-back periods into equal segments."""
    x = np.asarray(x)
    n = x.shape[0] // n_sweeps
    if n < 2:
        raise InputError("record too short for that many sweeps", key="n_sweeps")
    return [x[i * n : (i + 1) * n] for i in range(n_sweeps)]


def estimate_frf(
    u: np.ndarray | Sequence[np.ndarray],
    y: np.ndarray | Sequence[np.ndarray],
    fs: float,
    *,
    n_sweeps: int | None = None,
    nperseg: int | None = None,
    window: str = "boxcar",
    detrend: str | Literal[False] = "linear",
) -> FrfEstimate:
    """Estimate FRF and coherence (2.24), averaging over sweeps (§2.2.2).

    Parameters
    ----------
    u : ndarray, shape (N,), or list of such (one per sweep)
        Input record(s).
    y : ndarray, shape (N,) or (N, n_out), or list of such
        Output record(s).
    fs : float
        Sampling rate in Hz.
    n_sweeps : int, optional
        If ``u``/``y`` are single records made of repeated sweeps, split them into this many.
    nperseg : int, optional
        Welch segment length inside each sweep (default: the whole sweep, one segment).
    window : str
        scipy window name; ``boxcar`` (none) as in the dissertation.
    detrend : {"linear", "constant", False}
        Detrending of each segment (linear in §2.2.2).

    Returns
    -------
    FrfEstimate
    """
    if fs <= 0:
        raise InputError("sampling rate must be positive", key="fs")
    us = list(u) if isinstance(u, (list, tuple)) else [np.asarray(u)]
    ys = list(y) if isinstance(y, (list, tuple)) else [np.asarray(y)]
    if n_sweeps is not None:
        if len(us) != 1:
            raise InputError("give either a list of sweeps or n_sweeps, not both", key="n_sweeps")
        us, ys = split_sweeps(us[0], n_sweeps), split_sweeps(ys[0], n_sweeps)
    if len(us) != len(ys):
        raise InputError("need as many output records as input records", key="y")
    suu = syu = syy = None
    for ui, yi in zip(us, ys, strict=True):
        ui = np.asarray(ui, dtype=float).ravel()
        yi = np.asarray(yi, dtype=float)
        yi = yi.reshape(yi.shape[0], -1)
        if yi.shape[0] != ui.size:
            raise InputError("input and output records differ in length", key="y")
        seg = ui.size if nperseg is None else int(nperseg)
        kw = dict(
            fs=fs,
            window=window,
            nperseg=seg,
            noverlap=0 if nperseg is None else None,
            detrend=detrend,
        )
        f, puu = ss.welch(ui, **kw)
        pyu = np.array([ss.csd(ui, yi[:, j], **kw)[1] for j in range(yi.shape[1])])
        pyy = np.array([ss.welch(yi[:, j], **kw)[1] for j in range(yi.shape[1])])
        suu = puu if suu is None else suu + puu
        syu = pyu if syu is None else syu + pyu
        syy = pyy if syy is None else syy + pyy
    # the spectra of at least one record (an empty list of records stops here)
    assert suu is not None and syu is not None and syy is not None
    # sums instead of means: the ratios below are unchanged
    with np.errstate(divide="ignore", invalid="ignore"):
        frf = syu / suu
        coh = np.clip(np.abs(syu) ** 2 / (suu * syy), 0.0, 1.0)
    coh = np.nan_to_num(coh)
    n_seg = len(us) * (1 if nperseg is None else max(1, us[0].size // int(nperseg)))
    return FrfEstimate(freq_hz=f, frf=frf, coherence=coh, n_averages=n_seg)
