"""``qftsynth esc simulate|stability|tune PROBLEM [--out DIR] [--json] [--seed N]``.

The lead's ``qftsynth/cli.py`` calls :func:`add_parser`; each action returns an exit code and
lets :class:`qftsynth.errors.InputError` propagate (the top-level CLI maps it to exit 2).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from qftsynth._io import atomic_write_json
from qftsynth.errors import InputError
from qftsynth.progress import set_quiet

__all__ = ["add_parser", "main"]


def _cpx(z) -> list[float]:
    z = complex(z)
    return [float(z.real), float(z.imag)]


def _load(args):
    from qftsynth.esc.scenario import load_scenario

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
    render_report(Report(f"qftsynth esc {action}", (
        ("Summary", [("p", line) for line in summary.splitlines()]),
        ("Results", [("table", ["quantity", "value"], rows)]),
        ("Figures", figs))), out)


def _thesis(sc, reading: str, demod: str | None = None):
    from qftsynth.esc.design import thesis_design
    from qftsynth.esc.reproduce import readings

    return thesis_design(sc, readings(sc)[reading], demod)


def _read_design(path: str):
    from qftsynth.esc.design import ESCDesign

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        params = data["tuned"]["params"] if "tuned" in data else data["params"]
        return ESCDesign.from_json(params)
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise InputError(f"not an ESC design file: {exc}", file=str(path)) from None


# --------------------------------------------------------------------------- actions


def _simulate(args) -> int:
    from qftsynth.esc.plots import plot_command, plot_run
    from qftsynth.esc.simulator import MODES, simulate

    sc = _load(args)
    seed = sc.evaluation.train_seeds[0] if args.seed is None else args.seed
    d = _read_design(args.design) if args.design else _thesis(sc, args.reading)
    label = "design " + Path(args.design).name if args.design else f"thesis ({args.reading} a)"
    out = _out(args)
    means, figs = {}, []
    for mode in MODES:
        r = simulate(sc, d, [seed], mode)
        means[mode] = float(r.mean_signal(sc.evaluation.window)[0])
        name = {"qd": "qd_only", "esc": "esc_only", "esc+qd": "esc_qd"}[mode]
        figs.append(str(plot_run(sc, r, f"{mode}: {label}, seed {seed}", out / f"esc_{name}.png")))
        if mode == "esc+qd":
            figs.append(str(plot_command(sc, r, f"command, {label}, seed {seed}",
                                         out / "esc_command.png")))
    obj = {"seed": seed, "design": d.to_json(), "mean_signal": means,
           "figures": [Path(f).name for f in figs]}
    summary = "\n".join([f"seed {seed}, {label}"] +
                        [f"  {m:7s} mean signal {v:.4f}" for m, v in means.items()])
    return _emit(args, obj, "esc_simulate.json", summary)


def _stability(args) -> int:
    from qftsynth.esc.reproduce import calibrated_amplitude
    from qftsynth.esc.stability import (averaged_poles, convergence_check,
                                        floquet_multipliers, slow_pair, thesis_formula_poles)

    sc = _load(args)
    d = _thesis(sc, args.reading)
    lam = averaged_poles(sc, d)
    mu = floquet_multipliers(sc, d)
    a_cal = calibrated_amplitude(sc)
    lam_th = thesis_formula_poles(sc, a_cal)
    fast = fast_dither_design(sc)
    cc = convergence_check(sc, fast, (2.0 * 4.848137e-6, -2.0 * 4.848137e-6))
    obj = {"design": d.to_json(),
           "averaged_poles": [_cpx(z) for z in lam],
           "averaged_slow_pole": _cpx(slow_pair(lam)),
           "floquet_multipliers": [_cpx(z) for z in mu],
           "floquet_exponents": [_cpx(np.log(complex(z)) * d.omega[0] / (2 * np.pi)) for z in mu[:4]],
           "thesis_formula": {"calibrated_amplitude": a_cal,
                              "poles": [_cpx(z) for z in lam_th],
                              "slow_pole": _cpx(slow_pair(lam_th)),
                              "target_slow_pole": list(sc.thesis.target_slow_pole)},
           "convergence_check": {"design": fast.to_json(),
                                 "measured_rate": cc.measured_rate,
                                 "predicted_rate": cc.predicted_rate,
                                 "relative_error": cc.relative_error}}
    s = slow_pair(lam)
    summary = (f"averaged slow pole {s.real:.4f} ± {abs(s.imag):.4f}j, max Re {lam.real.max():.4f}\n"
               f"largest Floquet multiplier |mu| = {abs(mu[0]):.5f}\n"
               f"(4.2) as printed, a = {a_cal:.4g}: slow pole "
               f"{slow_pair(lam_th).real:.5f} ± {abs(slow_pair(lam_th).imag):.5f}j "
               f"(4.16: {sc.thesis.target_slow_pole[0]} ± {sc.thesis.target_slow_pole[1]}j)\n"
               f"convergence: measured {cc.measured_rate:.4f}/s vs averaged "
               f"{cc.predicted_rate:.4f}/s ({100 * cc.relative_error:.1f} %)")
    return _emit(args, obj, "esc_stability.json", summary)


def fast_dither_design(sc):
    """Thesis gains (compensated phase) with a fast 40 rad/s dither: the cross-check design."""
    from dataclasses import replace

    from qftsynth.esc.design import compensating_phase

    d = _thesis(sc, "text", "compensated")
    w = 40.0
    phi = compensating_phase(sc.plant, w, d.washout)
    return replace(d, omega=(w, w), demod_phase=(phi, phi), a=(4.0 * 4.848137e-6,) * 2)


def _tune(args) -> int:
    from qftsynth.esc.plots import plot_comparison, plot_run
    from qftsynth.esc.simulator import simulate
    from qftsynth.esc.stability import averaged_poles, floquet_multipliers
    from qftsynth.esc.tuner import objective, tune

    sc = _load(args)
    out = _out(args)
    ev = sc.evaluation
    kw = {"maxiter": args.maxiter, "popsize": args.popsize, "seed": args.seed}
    res = {m: tune(sc, m, **kw) for m in ("esc+qd", "esc")}
    broken = {m: list(r.constraints.violations) for m, r in res.items() if not r.constraints.ok}
    if broken:
        from qftsynth.errors import SolverError

        raise SolverError(f"the tuner's best design breaks constraints: {broken}",
                          tried=["differential evolution + Nelder-Mead"])
    thesis = _thesis(sc, args.reading)
    held = {}
    for name, d in (("tuned", res["esc+qd"].design), ("tuned_esc_only", res["esc"].design),
                    ("thesis", thesis)):
        held[name] = {m: objective(sc, d, ev.heldout_seeds, m) for m in ("esc+qd", "esc")}
    th_train = objective(sc, thesis, ev.train_seeds, "esc+qd")
    tuned = res["esc+qd"].design
    lam = averaged_poles(sc, tuned)
    mu = floquet_multipliers(sc, tuned)
    obj = {"thesis": {"params": thesis.to_json(),
                      "mean_signal": {"train": float(np.mean(th_train)),
                                      "heldout": float(np.mean(held["thesis"]["esc+qd"])),
                                      "heldout_esc_only": float(np.mean(held["thesis"]["esc"]))}},
           "tuned": {"params": tuned.to_json(),
                     "mean_signal": {"train": res["esc+qd"].train_mean,
                                     "heldout": float(np.mean(held["tuned"]["esc+qd"])),
                                     "heldout_esc_only":
                                         float(np.mean(held["tuned_esc_only"]["esc"]))}},
           "stability": {"averaged_poles": [_cpx(z) for z in lam],
                         "floquet_multipliers": [_cpx(z) for z in mu]}}
    atomic_write_json(out / "esc_design_esc_only.json",
                      {"params": res["esc"].design.to_json(),
                       "mean_signal": {"train": res["esc"].train_mean,
                                       "heldout": float(np.mean(held["tuned_esc_only"]["esc"]))}})
    beats = {m: bool(np.all(held[n][m] > held["thesis"][m]))
             for n, m in (("tuned", "esc+qd"), ("tuned_esc_only", "esc"))}
    report = {"per_seed_heldout": {n: {m: [float(v) for v in vals] for m, vals in h.items()}
                                   for n, h in held.items()},
              "heldout_seeds": list(ev.heldout_seeds),
              "beats_thesis_on_every_heldout_seed": beats,
              "constraints": {m: {"ok": r.constraints.ok, "violations": list(r.constraints.violations),
                                  "max_real_pole": r.constraints.max_real_pole,
                                  "accel_ratio": list(r.constraints.accel)}
                              for m, r in res.items()},
              "evaluations": {m: r.evaluations for m, r in res.items()},
              "seconds": {m: r.seconds for m, r in res.items()}}
    atomic_write_json(out / "esc_tune_report.json", report)
    plot_comparison({"thesis": list(held["thesis"]["esc+qd"]),
                     "tuned": list(held["tuned"]["esc+qd"])}, ev.heldout_seeds,
                    "ESC + QD, held-out seeds", out / "esc_heldout_esc_qd.png")
    plot_comparison({"thesis": list(held["thesis"]["esc"]),
                     "tuned (ESC alone)": list(held["tuned_esc_only"]["esc"])}, ev.heldout_seeds,
                    "ESC only, held-out seeds", out / "esc_heldout_esc_only.png")
    s0 = ev.heldout_seeds[0]
    plot_run(sc, simulate(sc, tuned, [s0], "esc+qd"), f"tuned ESC + QD, seed {s0}",
             out / "esc_tuned_esc_qd.png")
    plot_run(sc, simulate(sc, res["esc"].design, [s0], "esc"), f"tuned ESC only, seed {s0}",
             out / "esc_tuned_esc_only.png")
    ms = obj["tuned"]["mean_signal"]
    summary = (f"tuned ESC+QD: train {ms['train']:.4f}, held-out {ms['heldout']:.4f} "
               f"(thesis {obj['thesis']['mean_signal']['heldout']:.4f}); "
               f"tuned ESC alone held-out {ms['heldout_esc_only']:.4f}; "
               f"beats thesis on every held-out seed: {beats}")
    return _emit(args, obj, "esc_design.json", summary)


# --------------------------------------------------------------------------- wiring


def _run(args) -> int:
    if args.json:
        set_quiet(True)
    return {"simulate": _simulate, "stability": _stability, "tune": _tune}[args.esc_action](args)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``esc`` with actions ``simulate|stability|tune`` on an argparse subparsers object."""
    p = subparsers.add_parser("esc", help="extremum seeking control of the subreflector (ch. 4)",
                              description="Simulate, certify and tune the subreflector ESC.")
    sub = p.add_subparsers(dest="esc_action", required=True, metavar="ACTION")
    helps = {"simulate": "run QD only / ESC only / ESC + QD and plot (Figs 4.9-4.13)",
             "stability": "averaged test (4.2), Floquet multipliers (4.11), simulation cross-check",
             "tune": "tune the ESC by a nonlinear program over the training seeds"}
    for action, text in helps.items():
        a = sub.add_parser(action, help=text, description=text)
        a.add_argument("problem", help="scenario file (format qftsynth-esc/1)")
        a.add_argument("--out", default=".", help="folder for figures and JSON (default .)")
        a.add_argument("--json", action="store_true", help="print JSON on stdout, no progress")
        a.add_argument("--seed", type=int, default=None,
                       help="wind seed (simulate) or optimiser seed (tune)")
        a.add_argument("--reading", choices=("printed", "text", "calibrated"), default="text",
                       help="thesis dither amplitude reading (default: text, 1 arcsec)")
        if action == "simulate":
            a.add_argument("--design", default=None, help="esc_design.json to simulate instead")
        if action == "tune":
            a.add_argument("--maxiter", type=int, default=None, help="DE generations")
            a.add_argument("--popsize", type=int, default=None, help="DE population factor")
        a.set_defaults(func=_run)
    return p


def main(argv=None) -> int:
    """Stand-alone entry point (``python -m qftsynth.esc.cli``), same mapping as the main CLI."""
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
