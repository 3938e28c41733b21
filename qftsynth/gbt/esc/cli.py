"""``qftsynth esc simulate|stability|tune PROBLEM [--out DIR] [--json] [--seed N]``.

``simulate`` takes the scenario options (``--scenario NAME``, ``--start cold``,
``--offset-arcsec EL XEL``, ``--actuator-speed``, ...); ``tune`` runs the robust tuner over the
file's scenario family and reports every scenario, the basin of attraction and the certificates.

The lead's ``qftsynth/cli.py`` calls :func:`add_parser`; each action returns an exit code and
lets :class:`qftsynth.errors.InputError` propagate (the top-level CLI maps it to exit 2).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from qftsynth._io import atomic_write_json
from qftsynth.errors import InputError
from qftsynth.progress import set_quiet

__all__ = ["add_parser", "main"]


def _cpx(z) -> list[float]:
    z = complex(z)
    return [float(z.real), float(z.imag)]


def _load(args):
    from qftsynth.gbt.esc.scenario import load_scenario

    return load_scenario(args.problem)


def _out(args) -> Path:
    return Path(args.out)


def _emit(args, obj: dict, filename: str, summary: str) -> int:
    atomic_write_json(_out(args) / filename, obj)
    _write_report(_out(args), args.esc_action, obj, summary)
    if args.json:
        sys.stdout.write(json.dumps(obj, indent=2, sort_keys=True) + "\n")
    else:
        sys.stdout.write(summary + "\n")
    return 0


def _write_report(out: Path, action: str, obj: dict, summary: str) -> None:
    """report.md and a self-contained report.html: the summary, the numbers, the figures."""
    from qftsynth.viz.report import Report, render_report

    rows = []
    for key, val in obj.items():
        if isinstance(val, dict):
            for k2, v2 in val.items():
                if isinstance(v2, (int, float, str)) or (isinstance(v2, list) and len(v2) <= 4):
                    rows.append([f"{key}.{k2}", json.dumps(v2)])
                elif isinstance(v2, dict):
                    rows.append([f"{key}.{k2}", json.dumps(v2)[:160]])
        elif isinstance(val, (int, float, str)):
            rows.append([key, json.dumps(val)])
    figs = [("fig", p.name, p.stem.replace("_", " ")) for p in sorted(out.glob("esc_*.png"))]
    render_report(
        Report(
            f"qftsynth esc {action}",
            (
                ("Summary", [("p", line) for line in summary.splitlines()]),
                ("Results", [("table", ["quantity", "value"], rows)]),
                ("Figures", figs),
            ),
        ),
        out,
    )


def _thesis(sc, reading: str, demod: str | None = None):
    from qftsynth.gbt.esc.design import thesis_design
    from qftsynth.gbt.esc.reproduce import readings

    return thesis_design(sc, readings(sc)[reading], demod)


def _read_design(path: str):
    from qftsynth.gbt.esc.design import ESCDesign

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        params = data["tuned"]["params"] if "tuned" in data else data["params"]
        return ESCDesign.from_json(params)
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise InputError(f"not an ESC design file: {exc}", file=str(path)) from None


# --------------------------------------------------------------------------- actions


#: ``esc simulate`` options that set a scenario-family entry: option → (key, to file units).
_CASE_OPTIONS = {
    "start": ("start", None),
    "offset_arcsec": ("initial_offsets", lambda v: [[v[0] * _ARCSEC, v[1] * _ARCSEC]]),
    "actuator_speed": ("actuator_speed", None),
    "actuator_gain": ("actuator_gain", None),
    "actuator_delay": ("actuator_delay", None),
    "beam_scale": ("beam_width_scale", None),
    "wind_scale": ("wind_scale", None),
    "gust_arcsec": ("gust_step", lambda v: v * _ARCSEC),
    "gust_time": ("gust_time", None),
    "qd_gain_error": ("qd_gain_error", None),
}
_ARCSEC = 4.84813681109536e-06


def _case_from_args(sc, args):
    """The scenario-family member the ``simulate`` options describe (validated like the file)."""
    from dataclasses import asdict

    from qftsynth.gbt.esc.scenario import parse_case

    table: dict = {"name": "nominal"}
    if args.scenario is not None:
        named = [c for c in sc.cases if c.name == args.scenario]
        if not named:
            choices = ", ".join(repr(c.name) for c in sc.cases) or "none in the file"
            raise InputError(
                f"no scenario {args.scenario!r} in the file ({choices})", key="--scenario"
            )
        table = {k: v for k, v in asdict(named[0]).items() if v is not None}
        if "initial_offsets" in table:
            table["initial_offsets"] = [list(o) for o in table["initial_offsets"]]
        table["modes"] = list(table["modes"])
    for opt, (key, conv) in _CASE_OPTIONS.items():
        v = getattr(args, opt)
        if v is not None:
            table[key] = conv(v) if conv else v
            table["name"] = table["name"] if args.scenario else "command line"
    try:
        return parse_case(table, sc, file=args.problem, key="scenario")
    except InputError as exc:
        flag = next(
            (
                o
                for o, (k, _) in _CASE_OPTIONS.items()
                if exc.key and exc.key.split(".")[-1].split("[")[0] == k
            ),
            None,
        )
        if flag is None:
            raise
        raise InputError(exc.reason, key="--" + flag.replace("_", "-")) from None


def _simulate(args) -> int:
    from qftsynth.gbt.esc.cases import apply_case, simulate_case
    from qftsynth.gbt.esc.plots import plot_command, plot_run
    from qftsynth.gbt.esc.simulator import MODES

    sc = _load(args)
    case = _case_from_args(sc, args)
    seed = sc.evaluation.train_seeds[0] if args.seed is None else args.seed
    d = _read_design(args.design) if args.design else _thesis(sc, args.reading)
    label = "design " + Path(args.design).name if args.design else f"thesis ({args.reading} a)"
    out = _out(args)
    means, figs = {}, []
    for mode in MODES:
        r = simulate_case(sc, d, case, [seed], mode)
        means[mode] = float(r.mean_signal(sc.evaluation.window)[0])
        name = {"qd": "qd_only", "esc": "esc_only", "esc+qd": "esc_qd"}[mode]
        figs.append(
            str(
                plot_run(
                    apply_case(sc, case),
                    r,
                    f"{mode}: {label}, seed {seed}, {case.name}",
                    out / f"esc_{name}.png",
                )
            )
        )
        if mode == "esc+qd":
            figs.append(
                str(plot_command(sc, r, f"command, {label}, seed {seed}", out / "esc_command.png"))
            )
    from dataclasses import asdict

    obj = {
        "seed": seed,
        "design": d.to_json(),
        "mean_signal": means,
        "scenario": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(case).items()},
        "figures": [Path(f).name for f in figs],
    }
    summary = "\n".join(
        [f"seed {seed}, {label}, scenario {case.name!r}"]
        + [f"  {m:7s} mean signal {v:.4f}" for m, v in means.items()]
    )
    return _emit(args, obj, "esc_simulate.json", summary)


def _stability(args) -> int:
    from qftsynth.gbt.esc.reproduce import calibrated_amplitude
    from qftsynth.gbt.esc.stability import (
        averaged_poles,
        common_period,
        convergence_check,
        family_margins,
        floquet_multipliers,
        slow_pair,
        thesis_formula_poles,
    )

    sc = _load(args)
    # a design file (e.g. the tuner's) is certified instead of the thesis gains
    d = _read_design(args.design) if args.design else _thesis(sc, args.reading)
    lam = averaged_poles(sc, d)
    mu = floquet_multipliers(sc, d)
    period = common_period(d.omega, sc.tuner.omega_grid)
    a_cal = calibrated_amplitude(sc)
    lam_th = thesis_formula_poles(sc, a_cal)
    fast = fast_dither_design(sc)
    cc = convergence_check(sc, fast, (2.0 * 4.848137e-6, -2.0 * 4.848137e-6))
    obj = {
        "design": d.to_json(),
        "averaged_poles": [_cpx(z) for z in lam],
        "averaged_slow_pole": _cpx(slow_pair(lam)),
        "floquet_multipliers": [_cpx(z) for z in mu],
        "floquet_exponents": [_cpx(np.log(complex(z)) / period) for z in mu[:4]],
        "family_max_real_pole": family_margins(sc, d),
        "thesis_formula": {
            "calibrated_amplitude": a_cal,
            "poles": [_cpx(z) for z in lam_th],
            "slow_pole": _cpx(slow_pair(lam_th)),
            "target_slow_pole": list(sc.thesis.target_slow_pole),
        },
        "convergence_check": {
            "design": fast.to_json(),
            "measured_rate": cc.measured_rate,
            "predicted_rate": cc.predicted_rate,
            "relative_error": cc.relative_error,
        },
    }
    s = slow_pair(lam)
    fam = obj["family_max_real_pole"]
    summary = (
        f"{'design ' + args.design if args.design else 'thesis gains'}: averaged slow pole "
        f"{s.real:.4f} ± {abs(s.imag):.4f}j, max Re {lam.real.max():.4f}\n"
        f"averaged max Re over the family's actuator models: "
        + ", ".join(f"{k} {v:.4f}" for k, v in fam.items())
        + "\n"
        f"largest Floquet multiplier |mu| = {abs(mu[0]):.5g} (T = {period:.4g} s)\n"
        f"(4.2) as printed, a = {a_cal:.4g}: slow pole "
        f"{slow_pair(lam_th).real:.5f} ± {abs(slow_pair(lam_th).imag):.5f}j "
        f"(4.16: {sc.thesis.target_slow_pole[0]} ± {sc.thesis.target_slow_pole[1]}j)\n"
        f"convergence: measured {cc.measured_rate:.4f}/s vs averaged "
        f"{cc.predicted_rate:.4f}/s ({100 * cc.relative_error:.1f} %)"
    )
    return _emit(args, obj, "esc_stability.json", summary)


def fast_dither_design(sc):
    """Thesis gains (compensated phase) with a fast 40 rad/s dither: the cross-check design."""
    from dataclasses import replace

    from qftsynth.gbt.esc.design import compensating_phase

    d = _thesis(sc, "text", "compensated")
    w = 40.0
    phi = compensating_phase(sc.plant, w, d.washout)
    return replace(d, omega=(w, w), demod_phase=(phi, phi), a=(4.0 * 4.848137e-6,) * 2)


def _warm_starts(args) -> tuple[list, list[str]]:
    """Designs to seed the tuner with: ``--warm-start`` files, else the last run's in --out."""
    paths = list(args.warm_start or [])
    if not paths and not args.no_warm_start:
        paths = [
            str(p)
            for p in (_out(args) / "esc_design.json", _out(args) / "esc_design_esc_only.json")
            if p.exists()
        ]
    designs, kept = [], []
    for p in paths:
        d = _read_design(p)
        if d not in designs:  # the two files of one run hold the same design
            designs.append(d)
            kept.append(p)
    return designs, kept


def _heldout_job(args):
    """(mean signal per run, CPU seconds) of one design in one scenario."""
    import time

    from qftsynth.gbt.esc.tuner import case_scores

    sc, d, mode, fid, case = args
    c0 = time.process_time()
    v = case_scores(sc, d, mode, fid, (case,))[0]
    return v, time.process_time() - c0


def _basin_job(args):
    """(basin, CPU seconds) of one design."""
    import time

    from qftsynth.gbt.esc.basin import basin

    sc, d, mode = args
    c0 = time.process_time()
    b = basin(sc, d, mode)
    return b, time.process_time() - c0


def _at_grid_limit(b) -> bool:
    """Whether a basin's radius is the largest offset of its grid (a lower bound only)."""
    return bool(len(b.offsets) and b.radius >= float(np.max(b.offsets)) * (1 - 1e-12))


def _train_mean(r, mode: str, name: str) -> float:
    """Training mean signal of scenario ``name`` in ``mode`` of a tune or refine result (a
    result for several modes keys its scenarios ``"mode: name"``)."""
    per = r.train_per_case
    return float(np.mean(per[f"{mode}: {name}"] if f"{mode}: {name}" in per else per[name]))


def _tune(args) -> int:
    import time

    from qftsynth.gbt.esc.basin import basin  # noqa: F401  (imported here: fail early if broken)
    from qftsynth.gbt.esc.cases import cases_for, mode_independent, simulate_case
    from qftsynth.gbt.esc.plots import (
        plot_basin,
        plot_comparison,
        plot_run,
        plot_scenarios,
        plot_trajectories,
    )
    from qftsynth.gbt.esc.scenario import ARCSEC
    from qftsynth.gbt.esc.stability import averaged_poles, family_margins, floquet_multipliers
    from qftsynth.gbt.esc.tuner import case_seeds, full_fidelity, refine, tune
    from qftsynth.parallel import Executor, parallel_map

    t_start, c_start = time.perf_counter(), time.process_time()
    sc = _load(args)
    out = _out(args)
    ev = sc.evaluation
    n_jobs = sc.tuner.n_jobs if args.jobs is None else args.jobs
    kw = {"maxiter": args.maxiter, "popsize": args.popsize, "seed": args.seed, "n_jobs": n_jobs}
    warm, warm_paths = _warm_starts(args)
    # one design for both modes: the QD feed-forward is switched on or off around the same
    # ESC, so the design is scored on the scenarios of ESC + QD and of ESC alone together
    joint = tune(sc, ("esc+qd", "esc"), warm_starts=warm, **kw)
    res = {"esc+qd": joint, "esc": joint}
    # [tuner] refine_modes: a design of its own for each listed mode, refined around the
    # shared one on that mode's scenarios alone (the finalists stay candidates)
    for m in sc.tuner.refine_modes:
        res[m] = refine(
            sc, joint, m, n_jobs=n_jobs, seed=None if args.seed is None else args.seed + 1
        )
    t_tuned = time.perf_counter()
    for m, r in {id(r): (m, r) for m, r in res.items()}.values():
        worst = max(r.margins.values())
        bad = list(r.constraints.violations) + (
            [f"averaged max Re {worst:.4f} > -{sc.limits.stability_margin}"]
            if worst > -sc.limits.stability_margin
            else []
        )
        if bad:
            from qftsynth.errors import SolverError

            raise SolverError(
                f"the tuner's best design ({m}) breaks constraints: {bad}",
                tried=["differential evolution + full-fidelity finalists"],
            )
    thesis = _thesis(sc, args.reading)
    designs = {
        "tuned": (res["esc+qd"].design, "esc+qd"),
        "tuned_esc_only": (res["esc"].design, "esc"),
        "thesis": (thesis, "esc+qd"),
        "thesis_esc_only": (thesis, "esc"),
    }
    held_fid = full_fidelity(sc, ev.heldout_seeds)
    jobs: list[tuple] = []  # the arguments of _heldout_job
    index: list[tuple[str, str, int]] = []  # (design name, case name, job)
    slot: dict[tuple, int] = {}  # the job of each (design, mode or None, case name)
    for name, (d, mode) in designs.items():
        for c in cases_for(sc, mode):
            # each (design, mode, scenario) runs once (tuned and tuned_esc_only may be one
            # design), and once for both modes where the runs do not depend on the mode
            job = (d, None if mode_independent(c) else mode, c.name)
            if job not in slot:
                slot[job] = len(jobs)
                jobs.append((sc, d, mode, held_fid, c))
            index.append((name, c.name, slot[job]))
    ex = Executor(workers=max(1, n_jobs))
    vals = parallel_map(_heldout_job, jobs, ex)
    held: dict[str, dict[str, list[float]]] = {n: {} for n in designs}
    for name, cname, j in index:
        held[name][cname] = [float(x) for x in vals[j][0]]
    # Without wind the basin does not depend on the mode (the QD's static error is a constant
    # shift that the initial offset and the ESC estimate absorb): one run per distinct design.
    distinct = list(dict.fromkeys(d for d, _ in designs.values()))
    b_runs = parallel_map(_basin_job, [(sc, d, "esc+qd") for d in distinct], ex)
    basins = {n: b_runs[distinct.index(d)][0] for n, (d, _) in designs.items()}
    # CPU of the worker processes (their time is not in this process's process_time)
    distinct_res = list({id(r): r for r in (joint, *res.values())}.values())
    worker_cpu = sum(r.worker_cpu_seconds for r in distinct_res)
    if not ex.is_serial:
        worker_cpu += sum(c for _, c in vals) + sum(c for _, c in b_runs)
    t_eval = time.perf_counter()
    margins = {name: family_margins(sc, d, mode) for name, (d, mode) in designs.items()}
    margins_beam = {
        name: family_margins(sc, d, mode, include_beam=True) for name, (d, mode) in designs.items()
    }
    tuned = res["esc+qd"].design
    lam = averaged_poles(sc, tuned)
    mu = floquet_multipliers(sc, tuned)
    mu_esc = floquet_multipliers(sc, res["esc"].design)

    def stats(v):
        return {"mean": float(np.mean(v)), "worst": float(np.min(v))}

    scen: dict[str, dict] = {}
    for mode, (tn, thn) in (
        ("esc+qd", ("tuned", "thesis")),
        ("esc", ("tuned_esc_only", "thesis_esc_only")),
    ):
        for c in cases_for(sc, mode):
            t_v, h_v = np.array(held[tn][c.name]), np.array(held[thn][c.name])
            scen.setdefault(c.name, {})[mode] = {
                "tuned": stats(t_v),
                "thesis": stats(h_v),
                "beats_thesis_on_every_seed": bool(np.all(t_v > h_v)),
                "seeds": list(case_seeds(c, ev.heldout_seeds)),
            }
    nominal = cases_for(sc, "esc+qd")[0].name
    obj = {
        "thesis": {
            "params": thesis.to_json(),
            "mean_signal": {
                "train": None,
                "heldout": float(np.mean(held["thesis"][nominal])),
                "heldout_esc_only": float(np.mean(held["thesis_esc_only"][nominal])),
            },
        },
        "tuned": {
            "params": tuned.to_json(),
            "mean_signal": {
                "train": _train_mean(res["esc+qd"], "esc+qd", nominal),
                "heldout": float(np.mean(held["tuned"][nominal])),
                "heldout_esc_only": float(np.mean(held["tuned_esc_only"][nominal])),
            },
        },
        "scenarios": scen,
        "basin": {
            n: {
                "radius": b.radius,
                "radius_arcsec": b.radius / ARCSEC,
                "radius_per_direction": [float(x) for x in b.radius_per_direction],
                "angles": [float(x) for x in b.angles],
                "mode": b.mode,
                # locked at every offset of the grid: the radius is a lower bound
                "at_grid_limit": _at_grid_limit(b),
            }
            for n, b in basins.items()
        },
        "stability": {
            "averaged_poles": [_cpx(z) for z in lam],
            "floquet_multipliers": [_cpx(z) for z in mu],
            "floquet_multipliers_esc_only": [_cpx(z) for z in mu_esc],
            "family_max_real_pole": margins,
            "family_max_real_pole_with_beam": margins_beam,
            "margin": sc.limits.stability_margin,
        },
        "seconds": {
            "tuning": t_tuned - t_start,
            "heldout_and_basin": t_eval - t_tuned,
            "total": None,
        },
    }
    obj["thesis"]["mean_signal"]["train"] = float(
        np.mean(
            _heldout_job((sc, thesis, "esc+qd", full_fidelity(sc), cases_for(sc, "esc+qd")[0]))[0]
        )
    )
    atomic_write_json(
        out / "esc_design_esc_only.json",
        {
            "params": res["esc"].design.to_json(),
            "mean_signal": {
                "train": _train_mean(res["esc"], "esc", cases_for(sc, "esc")[0].name),
                "heldout": float(np.mean(held["tuned_esc_only"][nominal])),
            },
        },
    )
    report: dict[str, Any] = {
        "per_seed_heldout": held,
        "heldout_seeds": list(ev.heldout_seeds),
        "warm_starts": warm_paths,
        "constraints": {
            m: {
                "ok": r.constraints.ok,
                "violations": list(r.constraints.violations),
                "max_real_pole": r.constraints.max_real_pole,
                "family_max_real_pole": r.margins,
                "accel_ratio": list(r.constraints.accel),
            }
            for m, r in res.items()
        },
        "train": {
            m: {
                "robust_score": r.score,
                "mean": r.train_mean,
                "per_scenario": {k: list(v) for k, v in r.train_per_case.items()},
                # the candidates the mode's design is the best of, in order
                "finalists": [d.to_json() for d in r.finalists],
                "finalist_scores": list(r.finalist_scores),
            }
            for m, r in res.items()
        },
        # the global stage: its design (shared by the modes not in refine_modes), scored
        # on both modes together, and the designs it re-scored at full fidelity
        "shared": {
            "params": joint.design.to_json(),
            "robust_score": joint.score,
            "finalists": [d.to_json() for d in joint.finalists],
            "finalist_scores": list(joint.finalist_scores),
            "warm_start_scores": list(joint.warm_start_scores),
            "evaluations": joint.evaluations,
            "seconds": joint.seconds,
        },
        "evaluations": {m: r.evaluations for m, r in res.items()},
        "seconds": {m: r.seconds for m, r in res.items()},
        "basin": {
            n: {
                "offsets": [float(x) for x in b.offsets],
                # null: not simulated (beyond the first failure of its direction)
                "lock_signal": [
                    [float(v) if np.isfinite(v) else None for v in row] for row in b.lock_signal
                ],
            }
            for n, b in basins.items()
        },
    }
    plot_scenarios(
        {"thesis": held["thesis"], "tuned": held["tuned"]},
        out / "esc_scenarios_esc_qd.png",
        "ESC + QD, held-out seeds, per scenario",
    )
    plot_scenarios(
        {"thesis": held["thesis_esc_only"], "tuned": held["tuned_esc_only"]},
        out / "esc_scenarios_esc_only.png",
        "ESC alone, held-out seeds, per scenario",
    )
    plot_basin(
        {
            "thesis ESC + QD": basins["thesis"],
            "tuned ESC + QD": basins["tuned"],
            "thesis ESC alone": basins["thesis_esc_only"],
            "tuned ESC alone": basins["tuned_esc_only"],
        },
        out / "esc_basin.png",
    )
    plot_comparison(
        {"thesis": held["thesis"][nominal], "tuned": held["tuned"][nominal]},
        ev.heldout_seeds,
        f"ESC + QD, held-out seeds ({nominal})",
        out / "esc_heldout_esc_qd.png",
    )
    plot_comparison(
        {
            "thesis": held["thesis_esc_only"][nominal],
            "tuned (ESC alone)": held["tuned_esc_only"][nominal],
        },
        ev.heldout_seeds,
        f"ESC alone, held-out seeds ({nominal})",
        out / "esc_heldout_esc_only.png",
    )
    s0 = ev.heldout_seeds[0]
    cold = [c for c in sc.cases if c.start == "cold"]
    if cold:
        runs = {
            f"{lab}, {c_mode}": simulate_case(sc, d, cold[0], [s0], c_mode)
            for lab, (d, c_mode) in (
                ("thesis", (thesis, "esc+qd")),
                ("tuned", (tuned, "esc+qd")),
                ("thesis", (thesis, "esc")),
                ("tuned alone", (res["esc"].design, "esc")),
            )
        }
        plot_trajectories(
            sc,
            runs,
            out / "esc_cold_start.png",
            f"{cold[0].name}: Θ* − Θ on the beam contour, seed {s0}",
        )
    plot_run(
        sc,
        simulate_case(sc, tuned, cases_for(sc, "esc+qd")[0], [s0], "esc+qd"),
        f"tuned ESC + QD, seed {s0}",
        out / "esc_tuned_esc_qd.png",
    )
    obj["seconds"]["total"] = time.perf_counter() - t_start
    obj["seconds"]["cpu_total"] = time.process_time() - c_start + worker_cpu
    report["seconds"]["total"] = obj["seconds"]["total"]
    report["seconds"]["cpu_total"] = obj["seconds"]["cpu_total"]
    report["cpu_seconds"] = {m: r.cpu_seconds for m, r in res.items()}
    atomic_write_json(out / "esc_tune_report.json", report)
    lines = [
        f"{'scenario':26s} {'ESC+QD tuned':>13s} {'thesis':>13s} {'ESC tuned':>13s} "
        f"{'thesis':>13s}   (held-out mean / worst seed)"
    ]
    for name, row in scen.items():
        cells = []
        for mode in ("esc+qd", "esc"):
            if mode in row:
                cells += [
                    f"{row[mode]['tuned']['mean']:.4f}/{row[mode]['tuned']['worst']:.4f}",
                    f"{row[mode]['thesis']['mean']:.4f}/{row[mode]['thesis']['worst']:.4f}",
                ]
            else:
                cells += ["-", "-"]
        lines.append(f"{name[:26]:26s} " + " ".join(f"{c:>13s}" for c in cells))
    lines.append(
        "basin radius (arcsec): "
        + ", ".join(
            f"{n} {'≥ ' if _at_grid_limit(b) else ''}{b.radius / ARCSEC:.1f}"
            for n, b in basins.items()
        )
    )
    lines.append(
        "averaged max Re over the family: "
        + ", ".join(f"{n} {max(m.values()):.4f}" for n, m in margins.items())
    )
    lines.append(
        f"Floquet max |mu| tuned: {abs(mu[0]):.4g} (ESC+QD), {abs(mu_esc[0]):.4g} "
        f"(ESC alone); wall time {obj['seconds']['total']:.0f} s "
        f"(tuning {obj['seconds']['tuning']:.0f} s), CPU {obj['seconds']['cpu_total']:.0f} s "
        f"(incl. workers)"
    )
    return _emit(args, obj, "esc_design.json", "\n".join(lines))


# --------------------------------------------------------------------------- wiring


def _run(args) -> int:
    if args.json:
        set_quiet(True)
    return {"simulate": _simulate, "stability": _stability, "tune": _tune}[args.esc_action](args)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``esc`` (actions ``simulate|stability|tune``) on an argparse subparsers object."""
    p = subparsers.add_parser(
        "esc",
        help="extremum seeking control of the subreflector (ch. 4)",
        description="Simulate, certify and tune the subreflector ESC.",
    )
    sub = p.add_subparsers(dest="esc_action", required=True, metavar="ACTION")
    helps = {
        "simulate": "run QD only / ESC only / ESC + QD and plot (Figs 4.9-4.13)",
        "stability": "averaged test (4.2), Floquet multipliers (4.11), simulation cross-check",
        "tune": "tune the ESC by a nonlinear program over the training seeds",
    }
    for action, text in helps.items():
        a = sub.add_parser(action, help=text, description=text)
        a.add_argument("problem", help="scenario file (format qftsynth-esc/1)")
        a.add_argument("--out", default=".", help="folder for figures and JSON (default .)")
        a.add_argument("--json", action="store_true", help="print JSON on stdout, no progress")
        a.add_argument(
            "--seed", type=int, default=None, help="wind seed (simulate) or optimiser seed (tune)"
        )
        a.add_argument(
            "--reading",
            choices=("printed", "text", "calibrated"),
            default="text",
            help="thesis dither amplitude reading (default: text, 1 arcsec)",
        )
        if action in ("simulate", "stability"):
            a.add_argument(
                "--design",
                default=None,
                help=f"esc_design.json to {'simulate' if action == 'simulate' else 'certify'}"
                " instead of the thesis gains",
            )
        if action == "simulate":
            g = a.add_argument_group(
                "scenario (a member of the scenario family, "
                "docs/esc-format.md; options override --scenario)"
            )
            g.add_argument(
                "--scenario",
                default=None,
                metavar="NAME",
                help="start from the [[scenarios]] entry of this name",
            )
            g.add_argument(
                "--start",
                choices=("pointed", "cold"),
                default=None,
                help="pointed, or cold: actuator at rest, first command a 1' step",
            )
            g.add_argument(
                "--offset-arcsec",
                type=float,
                nargs=2,
                default=None,
                metavar=("EL", "XEL"),
                help="initial pointing error, arcsec",
            )
            g.add_argument(
                "--actuator-speed",
                type=float,
                default=None,
                metavar="K",
                help="actuator G_act(s/K) (0.8 = 20%% slower)",
            )
            g.add_argument(
                "--actuator-gain",
                type=float,
                default=None,
                metavar="G",
                help="actuator DC gain (0.95 = -5%%)",
            )
            g.add_argument(
                "--actuator-delay",
                type=float,
                default=None,
                metavar="S",
                help="extra actuator delay, s (a multiple of the step)",
            )
            g.add_argument(
                "--beam-scale", type=float, default=None, metavar="X", help="beam width x X"
            )
            g.add_argument(
                "--wind-scale", type=float, default=None, metavar="X", help="sway RMS x X"
            )
            g.add_argument(
                "--gust-arcsec",
                type=float,
                default=None,
                metavar="STEP",
                help="gust step added to the sway, arcsec",
            )
            g.add_argument(
                "--gust-time",
                type=float,
                default=None,
                metavar="T",
                help="time of the gust step, s",
            )
            g.add_argument(
                "--qd-gain-error",
                type=float,
                default=None,
                metavar="E",
                help="QD gain error (0.3 = 30%%)",
            )
        if action == "tune":
            a.add_argument("--maxiter", type=int, default=None, help="DE generations")
            a.add_argument("--popsize", type=int, default=None, help="DE population factor")
            a.add_argument(
                "--jobs", type=int, default=None, help="worker processes (default tuner.n_jobs)"
            )
            a.add_argument(
                "--warm-start",
                action="append",
                default=None,
                metavar="FILE",
                help="esc_design.json to seed the tuner with (repeatable; default: "
                "the designs of the last run in --out)",
            )
            a.add_argument(
                "--no-warm-start",
                action="store_true",
                help="ignore the last run's designs in --out",
            )
        a.set_defaults(func=_run)
    return p


def main(argv=None) -> int:
    """Stand-alone entry point (``python -m qftsynth.gbt.esc.cli``), as in the main CLI."""
    parser = argparse.ArgumentParser(prog="qftsynth")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
