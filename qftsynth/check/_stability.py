"""The stability verdict of the checker's sample: one closed-loop test per plant form.

* rational members: closed-loop poles (eigenvalues of the state-space loop where the model
  came as state space), the Nyquist winding count on a grid of its own for a delayed member,
  and with a disk around every member the small-gain condition around each;
* a sampled-data problem: the discrete closed-loop poles of the ZOH-sampled (or given) loop;
* a disk set: the nominal loop's poles and the small-gain condition of the disk;
* measured (FRD) members: the Nyquist winding count on the measured grid (what it cannot
  prove is the certificate's stability caveat, :func:`~._nyquist.measured_stability_caveat`).
"""

from __future__ import annotations

import math

import numpy as np

from ..design import Design
from ..parallel import SERIAL, Executor, chunks, parallel_map
from ..plants import PlantSet, RationalModel
from ..problem import Problem
from ._nyquist import ControllerRoots, measured_sample_verdicts, nyquist_unstable_members
from ._poles import (
    characteristic,
    characteristic_many,
    closed_loop_poles,
    poles_stable,
    scaled_roots,
    scaled_roots_many,
)
from ._response import loop_response, sensor_at


def with_sensor(m: RationalModel, sensor) -> RationalModel:
    """The loop plant ``P·H`` of a member and the sensor (delays add)."""
    hn, hd, hdelay = sensor.rational()
    ss = None
    if m.ss is not None:
        import control

        ss = m.ss * control.ss(control.tf(hn, hd))
    return RationalModel(np.polymul(m.num, hn), np.polymul(m.den, hd), m.delay + hdelay, ss)


def prefilter_stable(design: Design) -> tuple[bool, str]:
    """The prefilter sits outside the loop: its own poles must be stable."""
    f = design.prefilter
    if f is None:
        return True, ""
    poles = scaled_roots(np.array(f.den))
    ok = poles_stable(poles, dt=f.dt)
    return ok, "" if ok else "prefilter F has unstable poles"


def _member_poles(args) -> list[np.ndarray]:
    models, cnum, cden, dt = args
    # members without a state space: roots of den_P·den_C + num_P·num_C, formed and solved
    # together
    chars = characteristic_many(models, cnum, cden) if dt is None else [None] * len(models)
    plain = [i for i, c in enumerate(chars) if c is not None]
    batched = dict(zip(plain, scaled_roots_many([chars[i] for i in plain]), strict=True))
    return [
        batched[i] if i in batched else closed_loop_poles(m, cnum, cden, dt=dt)
        for i, m in enumerate(models)
    ]


def stability_verdict(
    problem: Problem,
    design: Design,
    sample: PlantSet,
    models,
    cnum,
    cden,
    omega: np.ndarray,
    executor: Executor = SERIAL,
):
    """Stability verdict: (stable, count, example labels, method, closed-loop pole arrays)."""
    dt = design.controller.dt
    unstable: list[int] = []
    poles: list[np.ndarray] = []
    if sample.kind == "disk":
        p0, wgt, mode = sample.disk()
        loop_p0 = p0 if problem.sensor is None else with_sensor(p0, problem.sensor)
        poles.append(closed_loop_poles(loop_p0, cnum, cden, dt=dt))
        nominal_ok = poles_stable(poles[0], dt=dt)
        w = np.logspace(math.log10(omega[0]) - 2, math.log10(omega[-1]) + 2, 4000)
        w = np.unique(np.concatenate([w, omega]))
        H = sensor_at(problem.sensor, w)
        lr = loop_response(design, p0.frequency_response(w)[None, :], w, H)
        W = np.abs(wgt.frequency_response(w))
        h = 1.0 if H is None else np.abs(H)
        rs = W * np.abs(lr.T[0] if mode == "multiplicative" else lr.C_total[0] * lr.S[0] * h)
        robust = bool(np.max(rs) < 1.0)
        n_bad = (0 if nominal_ok else 1) + (0 if robust else sample.size - 1)
        ex = (
            []
            if robust
            else [
                f"robust stability fails: max |W·"
                f"{'T0' if mode == 'multiplicative' else 'C·S0'}| = "
                f"{np.max(rs):.3g} at ω = {w[int(np.argmax(rs))]:.3g} rad/s"
            ]
        )
        if not nominal_ok:
            ex.insert(0, "nominal")
        return (
            nominal_ok and robust,
            n_bad,
            ex,
            (
                "nominal closed-loop poles + robust stability |W·T0| < 1 (multiplicative) / "
                "|W·C·S0| < 1 (additive)"
            ),
            poles,
        )
    if sample.sampling is not None:
        assert dt is not None, "a sampled-data problem's controller is discrete"
        return _sampled_stability(sample, models, cnum, cden, dt)
    if sample.has_rational_members:
        method = "closed-loop poles" + (" (discrete, ZOH plant)" if dt else "")
        rational = [i for i, m in enumerate(models) if not (m.delay and dt is None)]
        blocks = [rational[r.start : r.stop] for r in chunks(len(rational), 256)]
        results = parallel_map(
            _member_poles, [([models[i] for i in b], cnum, cden, dt) for b in blocks], executor
        )
        for b, pls in zip(blocks, results, strict=True):
            for i, pl in zip(b, pls, strict=True):
                poles.append(pl)
                if not poles_stable(pl, dt=dt):
                    unstable.append(i)
        delayed = [i for i, m in enumerate(models) if m.delay and dt is None]
        if delayed:
            method = "closed-loop poles; Nyquist winding for delayed members"
            ctl = ControllerRoots.of(cnum, cden)
            unstable.extend(
                nyquist_unstable_members(sample, models, delayed, cnum, cden, ctl, problem.sensor)
            )
        if sample.member_disk is not None:
            bad, peaks = _member_disks_robust(design, sample, omega, problem.sensor)
            method += (
                " + robust stability of the disk around every member, |W·T_i| < 1 "
                "(multiplicative) / |W·C·S_i| < 1 (additive)"
            )
            unstable = sorted(set(unstable) | set(bad))
            examples = [
                f"{sample.labels[i]}: robust stability of its disk fails ({peaks[i]})"
                if i in peaks
                else sample.labels[i]
                for i in unstable[:10]
            ]
            return not unstable, len(unstable), examples, method, poles
        unstable.sort()
    else:
        method = (
            "Nyquist winding count on the measured grid (measured plants assumed to have "
            "no right-half-plane poles; integrators estimated from the low-frequency "
            "phase)"
        )
        bad, undecided = measured_sample_verdicts(problem, design, sample, omega, cnum, cden)
        unstable = [int(i) for i in np.flatnonzero(bad)]
        notes_frd = [
            f"{sample.labels[i]}: Nyquist test undecided ({why})"
            for i, why in enumerate(undecided)
            if why
        ]
        if notes_frd:
            examples = notes_frd[:10]
            return False, len(unstable), examples, method, poles
    examples = [sample.labels[i] for i in unstable[:10]]
    return not unstable, len(unstable), examples, method, poles


def _sampled_stability(sample: PlantSet, models, cnum, cden, dt: float):
    """Discrete closed-loop poles of every member of a sampled-data problem.

    Low-order members: roots of ``den_d·z^k·den_C + num_d·num_C`` from the ZOH discretisation
    of the plant set (:meth:`~qftsynth.plants.PlantSet.zoh_models`); members with a state
    space: eigenvalues of the discrete state-space loop (:func:`closed_loop_poles`).
    """
    unstable: list[int] = []
    poles: list[np.ndarray] = []
    for i, (form, sysd, k) in enumerate(sample.zoh_models()):
        if form == "tf":
            den = np.concatenate([sysd[1], np.zeros(k)]) if k else sysd[1]
            pl = scaled_roots(characteristic(sysd[0], den, cnum, cden))
        else:
            pl = closed_loop_poles(models[i], cnum, cden, dt=dt)
        poles.append(pl)
        if not poles_stable(pl, dt=dt):
            unstable.append(i)
    method = (
        "discrete closed-loop poles of the loop P(z)·C(z) of the plant given in z (every member)"
        if sample.discrete_dt is not None
        else "discrete closed-loop poles of the ZOH-sampled loop (every member)"
    )
    return not unstable, len(unstable), [sample.labels[i] for i in unstable[:10]], method, poles


def _member_disks_robust(design: Design, sample: PlantSet, omega: np.ndarray, sensor=None):
    """Members whose whole disk is not stabilised: the small-gain condition around each.

    With member ``i``'s own loop stable, every plant of its disk gives a stable loop iff
    ``|W·T_i| < 1`` (multiplicative) or ``|W·C·S_i| < 1`` (additive) at every frequency; it is
    tested on a grid two decades wider than the checked one on each side.
    """
    assert sample.member_disk is not None
    wgt, mode = sample.member_disk
    w = np.logspace(math.log10(omega[0]) - 2, math.log10(omega[-1]) + 2, 4000)
    w = np.unique(np.concatenate([w, omega]))
    W = np.abs(wgt.frequency_response(w))
    H = sensor_at(sensor, w)
    bad: list[int] = []
    peaks: dict[int, str] = {}
    for r in chunks(sample.size, 256):
        idx = np.arange(r.start, r.stop)
        lr = loop_response(design, sample.response(w, idx), w, H)
        # an additive ΔP enters the loop through C and H: |W·C·H·S| < 1
        q = lr.T if mode == "multiplicative" else lr.C_total * lr.S * (1.0 if H is None else H)
        with np.errstate(invalid="ignore"):
            rs = W[None, :] * np.abs(q)
        rs = np.where(np.isnan(rs), np.inf, rs)
        for i, row in zip(idx, rs, strict=True):
            k = int(np.argmax(row))
            if not row[k] < 1.0:
                bad.append(int(i))
                peaks[int(i)] = (
                    f"max |W·{'T' if mode == 'multiplicative' else 'C·S'}| = "
                    f"{row[k]:.3g} at ω = {w[k]:.3g} rad/s"
                )
    return bad, peaks
