""":func:`check_design`, the checker's entry point: from a problem and a design to the
:class:`~qftsynth.check.Certificate`.

It draws the plant sample, builds the dense grid (with the helpers of ``_grid``), tests
closed-loop stability (``_stability``), scans the worst excess of every frequency spec and
zooms into each one's worst point (``_scan``), evaluates the margins (``_margins``), the time
responses (:mod:`qftsynth.check.timedomain`) and the kinds evaluated apart (``_specs``), and
gives the verdict.  A design given as another tool's object is converted by
:func:`qftsynth.design.as_design`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..design import Design, as_design
from ..errors import InputError, InputTypeError
from ..parallel import SERIAL, Executor
from ..plants import PlantSet
from ..problem import Problem
from ..status import CheckStatus
from ._grid import (
    TAIL_FACTOR,
    asymptotic_tails,
    checker_sample,
    damped_frequencies,
    refinement_frequencies,
    require_sampled_design,
    unverified_band,
    unverified_crossover,
    validate_overrides,
    with_band_ends,
)
from ._margins import margin_results
from ._nyquist import measured_stability_caveat
from ._poles import scaled_roots, scaled_roots_many, to_s_plane
from ._response import controller_polynomials
from ._result import Certificate, SpecResult
from ._scan import worst_excess, zoom_worst
from ._specs import prefilter_realisability, rms_result, steady_state_excess
from ._stability import prefilter_stable, stability_verdict, with_sensor


def _no_progress(fraction: float, stage: str) -> None:
    """The default of ``check_design(progress=...)``: nobody listens."""


def check_design(
    problem: Problem,
    design: Design | object,
    *,
    prefilter: object = None,
    points: int | None = None,
    plants: int | None = None,
    seed: int | None = None,
    omega_range: tuple[float, float] | None = None,
    refine: bool | None = None,
    executor: Executor = SERIAL,
    sample: PlantSet | None = None,
    progress: Callable[[float, str], None] | None = None,
) -> Certificate:
    """Check ``design`` against every spec of ``problem`` on a dense, independent sample.

    Parameters
    ----------
    problem : Problem
    design : Design, control.TransferFunction or control.StateSpace
        A design, or a controller C given as a python-control SISO model (converted by
        :func:`qftsynth.design.as_design`).
    prefilter : control.TransferFunction or control.StateSpace, optional
        A prefilter F for a controller given as a model (replaces a Design's prefilter).
    points, plants, seed, omega_range, refine
        Override the problem's ``[check]`` settings (denser re-checks use a fresh seed).
    executor : Executor
        Where the plant blocks are evaluated (serial, joblib workers, dask); the certificate
        is identical whichever is used.
    sample : PlantSet, optional
        The checker sample (:func:`checker_sample`) when the caller holds it already — a
        synthesis maps the certificate's plant indices into it.  It must be the sample of
        ``plants`` and ``seed``: passing any other set is refused, so the check stays the
        checker's own.
    progress : callable, optional
        Called as ``progress(fraction, stage)`` (fraction from 0 to 1, a short text) between
        the stages of the check and after every plant block of the main frequency scan;
        it only observes (the workbench's progress bar) and does not change the certificate.

    Returns
    -------
    Certificate
        ``status`` is ``"pass"`` only if every applicable spec is met everywhere checked *and*
        every sampled closed loop is stable.
    """
    if not isinstance(problem, Problem):
        raise InputTypeError(f"must be a Problem, got {type(problem).__name__}", key="problem")
    if not isinstance(design, Design) or prefilter is not None:
        design = as_design(design, prefilter, problem=problem.name)
    opts = problem.check
    lo, hi = omega_range or (opts.omega_min, opts.omega_max)
    npts = opts.points if points is None else points
    n_random = opts.plants if plants is None else plants
    seed = opts.seed if seed is None else seed
    validate_overrides(npts, n_random, seed, lo, hi)
    refine = opts.refine if refine is None else refine
    notes: list[str] = []
    specs = list(problem.all_specs)
    # every spec's band is checked where it lies, not only inside the default grid
    for spec in specs:
        if spec.band is not None:
            if spec.band[0] > 0:
                lo = min(lo, spec.band[0])
            # an open band is checked over at least its first decade
            hi = max(hi, 10 * spec.band[0] if spec.open_band else spec.band[1])
        if spec.crossover is not None:
            # a crossover bound is checked a decade either side of it
            if spec.crossover.lower is not None:
                lo = min(lo, min(spec.crossover.lower) / 10)
            if spec.crossover.upper is not None:
                hi = max(hi, 10 * max(spec.crossover.upper))
    c = design.controller
    limit = (0.0, math.inf)
    if problem.sampling is not None:
        require_sampled_design(problem, design)
        limit = (0.0, problem.sampling.nyquist)
        smp_text = problem.sampling.describe()
        if problem.plant.discrete_dt is not None:
            # the plant was given in z: P_d is the given pulse transfer function, no ZOH
            smp_text = smp_text.replace(" (ZOH)", " (plant given in z)")
        notes.append(
            f"{smp_text}: specs checked on the sampled loop "
            f"P_d(e^(jωTs))·C(e^(jωTs)) up to the Nyquist frequency "
            f"{limit[1]:.6g} rad/s (the sampled loop's response repeats beyond it); "
            "stability from the discrete closed-loop poles"
        )
    elif c.is_discrete and design.eso is not None:
        raise InputError(
            "a discrete ESO design is checked on a sampled-data problem "
            "([controller] dt): its observer has no first-harmonic form",
            key="controller.dt",
        )
    elif c.dt is not None:  # discrete
        limit = (0.0, 0.8 * math.pi / c.dt)
        notes.append(
            f"discrete controller: frequency specs checked up to 0.8·π/Ts = "
            f"{limit[1]:.4g} rad/s (sampled-data first-harmonic approximation)"
        )
    rng = problem.plant.frequency_range
    if rng is not None:
        limit = (max(limit[0], rng[0]), min(limit[1], rng[1]))
        notes.append(f"measured data limits the check to {rng[0]:g}..{rng[1]:g} rad/s")
    report = progress if progress is not None else _no_progress
    report(0.0, "plant sample")
    own = checker_sample(problem, plants=n_random, seed=seed)
    if sample is not None and sample is not own:
        raise InputError(
            "check_design: `sample` must be the checker's own sample of these "
            "settings (checker_sample(problem, plants=..., seed=...))",
            key="sample",
        )
    sample = own
    cnum, cden = controller_polynomials(design)
    models = sample.rational_models() if sample.has_rational_members else []
    if problem.sensor is not None:
        # the loop is P·C·H: closed-loop poles are those of the plant P·H in unity feedback
        models = [with_sensor(m, problem.sensor) for m in models]
    dt = c.dt
    roots = [to_s_plane(scaled_roots(cnum), dt), to_s_plane(scaled_roots(cden), dt)]
    dm = problem.plant.disk()
    loop_models = models or ([dm[0]] if dm else [])
    plant_roots = scaled_roots_many([p for m in loop_models for p in (m.den, m.num)])
    if problem.plant.discrete_dt is not None:
        # a plant given in z: its roots are z-plane roots, refined at s = ln(z)/Ts
        plant_roots = [to_s_plane(r, problem.plant.discrete_dt) for r in plant_roots]
    roots += plant_roots
    if refine:
        # lightly damped modes outside the grid are brought inside it
        wn = damped_frequencies(roots)
        if wn.size:
            lo, hi = min(lo, wn.min() / 2), max(hi, wn.max() * 2)
    lo, hi = max(lo, limit[0]), min(hi, limit[1])
    if not lo < hi:
        raise InputError(
            f"nothing to check: the grid {lo:g}..{hi:g} rad/s is empty after "
            "the limits of the data or the controller's sample time",
            key="check",
        )
    omega = with_band_ends(
        np.logspace(math.log10(lo), math.log10(hi), npts), specs, problem.design_frequencies
    )
    if rng is not None:
        # the measured frequencies are the only points where a measured member is known
        # rather than interpolated: every one inside the grid is checked
        measured = problem.plant.measured_frequencies
        assert measured is not None, "a measured range comes from measured frequencies"
        omega = np.unique(
            np.concatenate([omega, measured[(measured >= omega[0]) & (measured <= omega[-1])]])
        )
    report(0.05, f"closed-loop stability of {sample.size} plants")
    stable, n_unstable, examples, method, cl_poles = stability_verdict(
        problem, design, sample, models, cnum, cden, omega, executor
    )
    caveat = (
        measured_stability_caveat(problem, design, sample, omega, cnum, cden)
        if rng is not None
        else ""
    )
    f_ok, f_note = prefilter_stable(design)
    if not f_ok:
        stable, n_unstable = False, sample.size
        examples = [f_note] + list(examples)
    for z in cl_poles:
        roots.append(to_s_plane(z, dt))
    if any(spec.band is None or spec.open_band for spec in specs):
        tails = asymptotic_tails(roots, omega[0], omega[-1], limit)
        if tails.size:
            notes.append(
                f"specs without a band (or with an open one) checked from "
                f"{min(omega[0], tails[0]):.4g} to {max(omega[-1], tails[-1]):.4g} "
                f"rad/s: {TAIL_FACTOR:g}× beyond every pole and zero of the loop, "
                "where the responses are monotone"
            )
            omega = np.unique(np.concatenate([omega, tails]))
    if refine:
        extra = refinement_frequencies(roots, omega[0], omega[-1])
        if extra.size:
            omega = np.unique(np.concatenate([omega, extra]))
    report(0.2, f"{sample.size} plants × {omega.size} frequencies")
    worst, arg = worst_excess(
        specs,
        design,
        sample,
        omega,
        executor,
        problem.sensor,
        progress=lambda f: report(
            min(0.85, 0.2 + 0.65 * f), f"{sample.size} plants × {omega.size} frequencies"
        ),
    )
    for j in range(len(specs)):
        report(0.85 + 0.05 * j / max(len(specs), 1), f"zoom on the worst point of spec {j + 1}")
        omega, worst, arg = zoom_worst(
            j, specs[j], design, sample, omega, worst, arg, executor, sensor=problem.sensor
        )
    report(0.9, "margins and crossings")
    margins = margin_results(problem, design, sample, omega, specs)
    results = []
    curves = {}
    for j, spec in enumerate(specs):
        label = spec.name or f"{spec.kind}[{j}]"
        if j in margins:
            unverified = unverified_crossover(spec, limit)
            if unverified:
                results.append(
                    SpecResult(
                        spec.kind, label, float("nan"), float("nan"), "", -1, note=unverified
                    )
                )
                continue
            results.append(margins[j][0])
            curves[label] = margins[j][1]
            continue
        if spec.is_time_domain:
            # simulated on every member, not evaluated on the grid (:mod:`.timedomain`)
            from .timedomain import disturbance_step_evaluation

            report(0.93, f"time responses: {label}")
            ev = disturbance_step_evaluation(spec, design, sample, problem, cnum, cden)
            results.append(
                SpecResult(
                    spec.kind,
                    label,
                    ev.excess_db,
                    math.nan,
                    ev.plant_label,
                    ev.plant,
                    note=ev.note,
                    at_time=ev.at_time,
                )
            )
            continue
        if spec.is_eso and design.eso is None:
            results.append(
                SpecResult(
                    spec.kind,
                    label,
                    float("nan"),
                    float("nan"),
                    "",
                    -1,
                    applicable=False,
                    note="not applicable: the design has no ESO",
                )
            )
            continue
        unverified = unverified_band(spec, omega, limit)
        if spec.kind == "disturbance_rms":
            results.append(
                unverified
                and SpecResult(
                    spec.kind, label, float("nan"), float("nan"), "", -1, note=unverified
                )
                or rms_result(spec, label, design, sample, omega, problem.sensor)
            )
            continue
        if unverified or np.all(np.isneginf(worst[j])):
            results.append(
                SpecResult(
                    spec.kind,
                    label,
                    float("nan"),
                    float("nan"),
                    "",
                    -1,
                    note=unverified or "no checked frequency in its band (not verified)",
                )
            )
            continue
        if spec.open_band and spec.band is not None:
            # an open band has no end to reach: say where the verification stopped
            open_note = (
                f"open band ω ≥ {spec.band[0]:g} rad/s: checked up to the grid end "
                f"{omega[-1]:.4g} rad/s"
            )
            notes.append(f"{label}: {open_note}")
        k = int(np.argmax(worst[j]))
        pi = int(arg[j, k])
        plant_label = (
            "nominal (centre of the disk)"
            if sample.kind == "disk" and spec.evaluate == "nominal"
            else "whole disk (exact)"
            if sample.kind == "disk"
            else "spread over all plants"
            if spec.form == "spread"
            else f"{sample.labels[pi]} (centre of its disk)"
            if spec.evaluate == "nominal" and sample.member_disk is not None
            else f"disk around {sample.labels[pi]} (exact)"
            if sample.member_disk is not None
            else sample.labels[pi]
        )
        f_one = spec.kind == "tracking" and spec.form == "bounds" and design.prefilter is None
        note = "; ".join(
            n for n in ("with F = 1" if f_one else "", open_note if spec.open_band else "") if n
        )
        ex, at_w = float(worst[j, k]), float(omega[k])
        if spec.steady_state is not None:
            # the limit ω → 0 that no grid reaches: evaluated exactly on every member
            e_ex, e_pi, e_note = steady_state_excess(
                spec, sample, models, cnum, cden, dt, problem.sensor
            )
            note = "; ".join(n for n in (note, e_note) if n)
            if e_ex > ex:
                ex, at_w, pi = e_ex, 0.0, e_pi
                plant_label = sample.labels[pi] if pi >= 0 else plant_label
        results.append(SpecResult(spec.kind, label, ex, at_w, plant_label, pi, note=note))
        curves[label] = (omega.copy(), worst[j].copy())
    report(0.97, "prefilter realisability")
    realisability = prefilter_realisability(specs, design, sample, omega, limit, executor)
    report(1.0, "done")
    ok = stable and all(r.met for r in results)
    return Certificate(
        status=CheckStatus.PASS if ok else CheckStatus.FAIL,
        stable=stable,
        unstable_plants=n_unstable,
        plants_checked=sample.size,
        frequencies_checked=int(omega.size),
        specs=tuple(results),
        unstable_examples=tuple(examples),
        stability_method=method,
        omega_range=(float(omega[0]), float(omega[-1])),
        seed=int(seed),
        notes=tuple(notes),
        prefilter_realisability=realisability,
        stability_caveat=caveat,
        curves=curves,
    )
