"""The worst excess of every spec over a plant set, per frequency: the checker's main scan.

Sampled members are evaluated in blocks (in this process or on workers, with identical
results), disk families exactly through the Möbius image of each disk; both give, per spec and
frequency, the worst excess and the member where it occurs (:func:`worst_excess`).
:func:`zoom_worst` then looks between the grid points around each spec's worst one.
"""

from __future__ import annotations

import numpy as np

from ..design import Design
from ..parallel import SERIAL, Executor, chunks, parallel_map
from ..plants import PlantSet
from ..robust_performance import mixed_disk_max
from ..specs import Spec
from ._excess import rp_excess, spec_excess, spread_excess
from ._response import controller_response, disk_extremes, loop_response, mobius, sensor_at

#: member-frequency evaluations below which a worst-case scan stays in this process
PARALLEL_WORK = 20_000_000
CHUNK = 512  # plants per evaluation block: bounds memory at ~CHUNK*n_freq complex per array


def _chunk_worst(args):
    """One block of plants: worst excess per (spec, frequency) and its plant, and for spread
    specs the largest and smallest magnitude (the spread is combined across blocks later)."""
    specs, design, plants, omega, start, stop, sensor = args
    idx = np.arange(start, stop)
    P = plants.response(omega, idx)
    lr = loop_response(
        design, P, omega, sensor_at(sensor, omega), sampled=plants.sampling is not None
    )
    shape = (len(specs), omega.size)
    worst, arg = np.full(shape, -np.inf), np.zeros(shape, dtype=int)
    hi, lo = np.full(shape, -np.inf), np.full(shape, np.inf)
    for j, spec in enumerate(specs):
        if spec.kind == "robust_performance":
            ex = rp_excess(spec, lr.S, lr.T, omega, plants.member_keys[idx])
            worst[j], arg[j] = ex.max(axis=0), ex.argmax(axis=0) + start
            continue
        q = lr.quantity(spec)
        if q is None:
            continue
        if spec.form == "spread":
            mag = np.abs(q)
            mag = np.where(np.isfinite(mag), mag, np.inf)
            hi[j], lo[j] = mag.max(axis=0), mag.min(axis=0)
            arg[j] = mag.argmax(axis=0) + start
            continue
        ex = spec_excess(spec, q, omega, plants.member_keys[idx])
        ex = np.where(np.isnan(ex), np.inf, ex)
        worst[j] = ex.max(axis=0)
        arg[j] = ex.argmax(axis=0) + start
    return worst, arg, hi, lo


def _rp_disk_max(
    spec: Spec,
    design: Design,
    omega: np.ndarray,
    centers: np.ndarray,
    radius: np.ndarray,
    members: np.ndarray | None,
    H: np.ndarray | None,
) -> np.ndarray:
    """``robust_performance`` over the disks ``|P − centers| <= radius`` (members × ``omega``):
    the exact maximum of ``|W1·S| + |W2·T|`` over each disk
    (:func:`qftsynth.robust_performance.mixed_disk_max`), or its value at the centres with
    ``evaluate = "nominal"``."""
    g = controller_response(design, omega)
    if H is not None:
        g = g * H
    assert spec.w1 is not None and spec.w2 is not None  # robust_performance has both
    a = spec.w1.magnitude_for(omega, members)
    b = spec.w2.magnitude_for(omega, members)
    r = np.zeros_like(radius) if spec.evaluate == "nominal" else radius
    return mixed_disk_max(a, b * g * centers, b * g * r, 1.0 + g * centers, g * r)


def disk_worst(specs, design: Design, plants: PlantSet, omega: np.ndarray, sensor=None):
    """Worst excess over disk families, exactly (not only on boundary samples).

    Either the single disk of a ``disk`` set, or a disk around every member of a family with
    :attr:`~qftsynth.plants.PlantSet.member_disk`; in the second case ``arg`` is the member
    whose disk is worst.
    """
    if plants.kind == "disk":
        p0, wgt, mode = plants.disk()
        P0 = p0.frequency_response(omega)[None, :]
        W = wgt.frequency_response(omega)
        radius = np.abs(P0 * W) if mode == "multiplicative" else np.abs(W)[None, :]
        return _disks_worst(specs, design, P0, radius, omega, None, sensor=sensor)
    shape = (len(specs), omega.size)
    worst, arg = np.full(shape, -np.inf), np.zeros(shape, dtype=int)
    hi_all, lo_all = np.full(shape, -np.inf), np.full(shape, np.inf)
    members = plants.member_keys
    for r in chunks(plants.size, CHUNK):
        idx = np.arange(r.start, r.stop)
        P = plants.response(omega, idx)
        w_c, a_c, hi_c, lo_c = _disks_worst(
            specs,
            design,
            P,
            plants.disk_radius(omega, P),
            omega,
            members[idx],
            spread_parts=True,
            sensor=sensor,
        )
        better = w_c > worst
        worst = np.where(better, w_c, worst)
        arg = np.where(better, a_c + r.start, arg)
        hi_all, lo_all = np.maximum(hi_all, hi_c), np.minimum(lo_all, lo_c)
    for j, spec in enumerate(specs):
        if spec.form == "spread":
            worst[j] = spread_excess(spec, hi_all[j], lo_all[j], omega)
    return worst, arg


def _disks_worst(
    specs,
    design: Design,
    centers: np.ndarray,
    radius: np.ndarray,
    omega: np.ndarray,
    members: np.ndarray | None,
    *,
    spread_parts: bool = False,
    sensor=None,
):
    """Worst excess over the disks ``|P − centers[i]| ≤ radius[i]`` (members × frequencies).

    Every closed-loop map is a Möbius map of P (:func:`mobius`), so each disk's image is a
    disk and its extreme magnitudes are exact (:func:`disk_extremes`).  Returns the worst
    excess per (spec, frequency) and the member row where it occurs; with ``spread_parts``
    also the largest/smallest magnitude per (spec, frequency) over these disks (spread specs
    are then combined over all members by the caller).
    """
    shape = (len(specs), omega.size)
    worst, arg = np.full(shape, -np.inf), np.zeros(shape, dtype=int)
    hi_s, lo_s = np.full(shape, -np.inf), np.full(shape, np.inf)
    H = sensor_at(sensor, omega)
    for j, spec in enumerate(specs):
        if spec.is_time_domain:
            continue
        if (spec.is_eso and design.eso is None) or spec.kind == "disturbance_rms" or spec.is_margin:
            continue
        mask = spec.in_band(omega)
        if not mask.any():
            continue
        if spec.kind == "robust_performance":
            with np.errstate(divide="ignore"):
                ex = 20 * np.log10(
                    _rp_disk_max(
                        spec,
                        design,
                        omega[mask],
                        centers[:, mask],
                        radius[:, mask],
                        members,
                        None if H is None else H[mask],
                    )
                )
            ex = np.where(np.isnan(ex), np.inf, ex)
            worst[j, mask], arg[j, mask] = ex.max(axis=0), ex.argmax(axis=0)
            continue
        a, b, c, d = (np.broadcast_to(x, omega.shape)[mask] for x in mobius(design, spec, omega, H))
        hi, lo = disk_extremes(a, b, c, d, centers[:, mask], radius[:, mask])
        wm = omega[mask]
        with np.errstate(divide="ignore", invalid="ignore"):
            if spec.form == "spread":
                if spread_parts:
                    hi_s[j, mask] = np.where(np.isnan(hi), np.inf, hi).max(axis=0)
                    lo_s[j, mask] = np.where(np.isnan(lo), 0.0, lo).min(axis=0)
                    continue
                ex = 20 * (np.log10(hi) - np.log10(lo)) - 20 * (
                    np.log10(spec.upper.magnitude(wm)) - np.log10(spec.lower.magnitude(wm))
                )
            elif spec.info.two_sided:
                parts = []
                if spec.upper is not None:
                    parts.append(20 * (np.log10(hi) - np.log10(spec.upper.magnitude(wm))))
                if spec.lower is not None:
                    parts.append(20 * (np.log10(spec.lower.magnitude(wm)) - np.log10(lo)))
                ex = np.maximum.reduce(parts)
            else:
                bound = spec.bound.magnitude_for(wm, members)
                ex = 20 * (np.log10(hi) - np.log10(bound))
        ex = np.where(np.isnan(ex), np.inf, ex)
        worst[j, mask] = ex.max(axis=0)
        arg[j, mask] = ex.argmax(axis=0)
    if spread_parts:
        return worst, arg, hi_s, lo_s
    return worst, arg


def worst_excess(
    problem_specs,
    design,
    plants: PlantSet,
    omega: np.ndarray,
    executor: Executor = SERIAL,
    sensor=None,
    progress=None,
):
    """Per spec: worst excess per frequency (max over plants) and the argmax plant.

    ``sensor`` is the problem's feedback-path Expression H (None: H = 1); ``progress(f)``,
    if given, is told the fraction of plant blocks done (serial evaluation only: workers
    return all blocks at once).

    Parameters
    ----------
    problem_specs : sequence of Spec
        The specs to scan.
    design : Design
        The design checked.
    plants : PlantSet
        The plant sample (a disk family is scanned exactly, :func:`disk_worst`).
    omega : ndarray
        Frequencies in rad/s.
    executor : Executor
        Where the plant blocks run; the result does not depend on it.
    sensor : Expression, optional
        The feedback-path sensor H (None: H = 1).
    progress : callable, optional
        ``progress(fraction)`` after each plant block (serial runs only).

    Returns
    -------
    worst : ndarray, shape (n_specs, n_freq)
        The largest excess in dB over the plants at each frequency (-inf outside a spec's band;
        +inf where a response is not finite).
    arg : ndarray of int, shape (n_specs, n_freq)
        The index of the plant reaching it.
    """
    if plants.kind == "disk" or plants.member_disk is not None:
        return disk_worst(problem_specs, design, plants, omega, sensor)
    shape = (len(problem_specs), omega.size)
    worst, arg = np.full(shape, -np.inf), np.zeros(shape, dtype=int)
    hi, lo = np.full(shape, -np.inf), np.full(shape, np.inf)
    tasks = [
        (problem_specs, design, plants, omega, r.start, r.stop, sensor)
        for r in chunks(plants.size, CHUNK)
    ]
    if plants.size * omega.size < PARALLEL_WORK:
        # a worker costs a few tenths of a second per call (the sample goes with every task);
        # a zoom on a few frequencies is done here in less
        executor = SERIAL
    if progress is not None and executor.is_serial:
        # the same blocks in the same order as parallel_map's serial run, told one by one
        blocks = _told(map(_chunk_worst, tasks), len(tasks), progress)
    else:
        blocks = iter(parallel_map(_chunk_worst, tasks, executor))
    for w_c, a_c, hi_c, lo_c in blocks:
        better = w_c > worst  # first block wins ties, as in a serial scan
        worst = np.where(better, w_c, worst)
        higher = hi_c > hi
        arg = np.where(better | higher, a_c, arg)
        hi, lo = np.maximum(hi, hi_c), np.minimum(lo, lo_c)
    for j, spec in enumerate(problem_specs):
        if spec.form == "spread":
            mask = spec.in_band(omega)
            ex = np.full(omega.size, -np.inf)
            with np.errstate(divide="ignore", invalid="ignore"):
                ex[mask] = 20 * (np.log10(hi[j, mask]) - np.log10(lo[j, mask])) - 20 * (
                    np.log10(spec.upper.magnitude(omega[mask]))
                    - np.log10(spec.lower.magnitude(omega[mask]))
                )
            worst[j] = np.where(np.isnan(ex), np.inf, ex)
    return worst, arg


def _told(results, n: int, progress):
    """Yield ``results`` and call ``progress(i/n)`` after each of the ``n``."""
    for i, r in enumerate(results, 1):
        yield r
        progress(i / n)


def zoom_worst(
    j: int,
    spec: Spec,
    design: Design,
    sample: PlantSet,
    omega: np.ndarray,
    worst: np.ndarray,
    arg: np.ndarray,
    executor: Executor = SERIAL,
    rounds: int = 4,
    sensor=None,
):
    """Zoom into the worst grid point of spec ``j`` (a few rounds of a finer local grid) and
    insert the worst frequency found, so a peak between grid points is not missed."""
    if np.all(np.isneginf(worst[j])):
        return omega, worst, arg
    k = int(np.argmax(worst[j]))
    a, b = omega[max(k - 1, 0)], omega[min(k + 1, omega.size - 1)]
    best_w, best_v, best_p = omega[k], worst[j, k], arg[j, k]
    for _ in range(rounds):
        if not b > a:
            break
        fine = np.linspace(a, b, 25)
        wf, af = worst_excess([spec], design, sample, fine, executor, sensor)
        kk = int(np.argmax(wf[0]))
        if wf[0, kk] > best_v:
            best_w, best_v, best_p = fine[kk], wf[0, kk], af[0, kk]
        a, b = fine[max(kk - 1, 0)], fine[min(kk + 1, fine.size - 1)]
    if best_w != omega[k]:
        pos = int(np.searchsorted(omega, best_w))
        if pos < omega.size and omega[pos] == best_w:
            worst[j, pos], arg[j, pos] = best_v, best_p
        else:
            omega = np.insert(omega, pos, best_w)
            worst = np.insert(worst, pos, -np.inf, axis=1)
            arg = np.insert(arg, pos, 0, axis=1)
            worst[j, pos], arg[j, pos] = best_v, best_p
    return omega, worst, arg
