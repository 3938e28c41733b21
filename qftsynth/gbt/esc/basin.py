"""Basin of attraction of an ESC design, measured by simulation.

The averaged (4.2) and Floquet (4.11) tests are local: they certify that the loop converges
from *small* errors.  How far the subreflector may start from the optimum and still acquire
lock is a property of the non-linear loop (the Gaussian beam (4.12) flattens the gradient the
ESC climbs), so it is measured: for ``directions`` directions in the (el, x-el) plane and
offsets ``r = step, 2·step, …, max_offset`` the subreflector starts pointed at
Θ* + r·(cos ψ, sin ψ) (the initial pointing error, QD static error included) with the wind
frozen (the static extremum, so the result is deterministic); the run *locks* when the mean
signal over
``[lock_time, lock_time + lock_window]`` is at least ``lock_level``.  The basin radius in a
direction is the largest r such that every grid offset up to r locks; the basin radius of the
design is the smallest over the directions.

The offsets of a direction are simulated in ascending blocks of :data:`BLOCK`, and a direction
stops after the first block with a failure: offsets beyond the first failure cannot change the
radius, and a fine grid (0.5″) out to a generous ``max_offset`` then costs little more than
the offsets inside the basin.  Offsets not simulated have a NaN lock signal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qftsynth.gbt.esc.design import ESCDesign
from qftsynth.gbt.esc.scenario import BasinSettings, Scenario
from qftsynth.parallel import Executor, parallel_map

__all__ = ["BasinResult", "basin", "default_settings", "BLOCK"]

#: Offsets simulated together along a direction before the first-failure test.
BLOCK = 6


def default_settings() -> BasinSettings:
    """The defaults of the ``[basin]`` table (20 s, 5 s window, level 0.9, 20″ by 1″, 8 dirs)."""
    arcsec = math.pi / (180.0 * 3600.0)
    return BasinSettings(20.0, 5.0, 0.9, 20.0 * arcsec, 1.0 * arcsec, 8)


@dataclass(frozen=True)
class BasinResult:
    """Outcome of :func:`basin`.

    Attributes
    ----------
    angles : ndarray (n_dir,)
        Directions ψ, rad (el axis = 0).
    offsets : ndarray (n_r,)
        Offset magnitudes r, rad.
    lock_signal : ndarray (n_dir, n_r)
        Mean signal over the lock window for each run (NaN: not simulated, beyond the first
        failure of its direction).
    locked : ndarray of bool (n_dir, n_r)
        False also where not simulated.
    radius_per_direction : ndarray (n_dir,)
        Largest r with every grid offset up to r locked (0 if the first fails), rad.
    radius : float
        Smallest of ``radius_per_direction``, rad.
    mode : str
    settings : BasinSettings
    """

    angles: np.ndarray
    offsets: np.ndarray
    lock_signal: np.ndarray
    locked: np.ndarray
    radius_per_direction: np.ndarray
    radius: float
    mode: str
    settings: BasinSettings


def _direction_job(args) -> np.ndarray:
    from qftsynth.gbt.esc.simulator import simulate

    sc, d, mode, psi, offsets, st = args
    out = np.full(len(offsets), np.nan)
    for i in range(0, len(offsets), BLOCK):
        block = offsets[i : i + BLOCK]
        th0 = np.outer(block, [math.cos(psi), math.sin(psi)])
        r = simulate(
            sc,
            d,
            [0] * len(block),
            mode,
            horizon=st.lock_time + st.lock_window,
            initial_error=th0,
            wind=False,
            record=False,
        )
        out[i : i + len(block)] = r.mean_signal((st.lock_time, st.lock_time + st.lock_window))
        if np.any(out[i : i + len(block)] < st.lock_level):
            break
    return out


def basin(
    sc: Scenario,
    d: ESCDesign,
    mode: str = "esc+qd",
    *,
    settings: BasinSettings | None = None,
    n_jobs: int = 1,
) -> BasinResult:
    """Measure the basin of attraction of ``d`` in ``mode`` (module doc).

    Parameters
    ----------
    sc : Scenario
        Its ``basin`` table (or :func:`default_settings`) fixes the grid and the lock test.
        Apply a scenario-family member first (:func:`qftsynth.gbt.esc.cases.apply_case`) to
        measure the basin of a perturbed loop.
    d : ESCDesign
    mode : {"esc+qd", "esc"}
        With QD the offset adds to the QD's static error (4.14).
    n_jobs : int
        Worker processes (one direction per task).

    Returns
    -------
    BasinResult
        The largest initial offset (per direction and overall) from which the loop locks.
    """
    st = settings or sc.basin or default_settings()
    n_r = int(math.floor(st.max_offset / st.step + 1e-9))
    offsets = st.step * np.arange(1, n_r + 1)
    angles = 2.0 * math.pi * np.arange(st.directions) / st.directions
    sig = np.array(
        parallel_map(
            _direction_job,
            [(sc, d, mode, float(psi), offsets, st) for psi in angles],
            Executor(workers=max(1, min(n_jobs, len(angles)))),
        )
    )
    with np.errstate(invalid="ignore"):
        locked = sig >= st.lock_level
    # first failure along each ray ends the basin there (later locks are luck, not a basin)
    first_fail = np.where(locked.all(axis=1), n_r, np.argmin(locked, axis=1))
    rad = np.where(first_fail > 0, offsets[np.maximum(first_fail - 1, 0)], 0.0)
    return BasinResult(
        angles=angles,
        offsets=offsets,
        lock_signal=sig,
        locked=locked,
        radius_per_direction=rad,
        radius=float(rad.min()),
        mode=mode,
        settings=st,
    )
