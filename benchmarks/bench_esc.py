"""Benchmark of the ESC simulator and tuner (issue 5).

Run ``python benchmarks/bench_esc.py [--quick]``.  Reports

- wall time of one 200 s, 2-channel ESC + QD run (compiled recurrence), and per seed in a batch;
- the same loop written straightforwardly with python-control: every step advances each linear
  block with ``control.forced_response`` over one step from its current state (run for a short
  horizon in the same process and scaled per simulated second) — the speed-up is the ratio;
- tuning time: seconds per objective evaluation (the training seeds x 200 s) and for a small
  differential-evolution budget;
- ``--tune``: wall and CPU time (this process and its worker processes) of the whole
  ``qftsynth esc tune problems/subreflector_esc.toml`` (robust tuning over the scenario family,
  held-out evaluation per scenario, basin, certificates, figures), from a cold start (thesis warm
  start only) and again warm-started from the first run's designs; ``--old PATH`` times the same
  command of another checkout (e.g. the tuner before the scenario families) for comparison.

Timings are machine-dependent; ratios against the baseline of the same process are not.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import control as ct
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from qftsynth.gbt.esc.design import thesis_design  # noqa: E402
from qftsynth.gbt.esc.scenario import load_scenario  # noqa: E402
from qftsynth.gbt.esc.simulator import realise, simulate, wind_sway  # noqa: E402
from qftsynth.gbt.esc.tuner import case_scores, full_fidelity, objective, screen_fidelity, tune  # noqa: E402

PROBLEM = Path(__file__).resolve().parents[1] / "problems" / "subreflector_esc.toml"


def forced_response_loop(sc, d, seed: int, horizon: float) -> np.ndarray:
    """The straightforward baseline: one ``forced_response`` call per block per step."""
    dt = sc.evaluation.dt
    n = int(round(horizon / dt)) + 1
    sway = wind_sway(sc.wind, [seed], dt, n)[0]
    A, B, C = realise(sc.plant.num, sc.plant.den)
    act = ct.ss(A, B, C, 0)
    yfs = ct.ss([[-d.washout]], [[1.0]], [[1.0]], 0)
    upd = ct.ss([[-d.lowpass, 0.0], [1.0, 0.0]], [[d.lowpass], [0.0]], [[0.0, 1.0]], 0)
    P = np.asarray(sc.beam.P)
    qd = (1 - sc.qd.gain_error) * sway[None, :] + np.asarray(sc.qd.offset)[:, None]
    xeq = -np.linalg.solve(A, B)[:, 0]
    xa = [xeq * (qd[p, 0] + d.a[p] * np.sin(d.dither_phase[p])) for p in range(2)]
    xy = np.array([0.0])
    xu = [np.zeros(2), np.zeros(2)]
    f = np.empty(n)
    tt = np.array([0.0, dt])
    for i in range(n):
        t = i * dt
        e = np.array([float((C @ xa[p])[0]) - sway[i] for p in range(2)])
        f[i] = np.exp(-e @ P @ e)
        if i == 0:
            xy = np.array([f[0] / d.washout])
        yf = xy[0]
        for p in range(2):
            ph = d.omega[p] * t + d.dither_phase[p]
            xi = d.k[p] * np.sin(ph - d.demod_phase[p]) * yf
            u = qd[p, i] + d.a[p] * np.sin(ph) + xu[p][1]
            # hold the input over the step (ZOH), like the compiled recurrence
            xa[p] = ct.forced_response(act, T=tt, U=[u, u], X0=xa[p], return_x=True).states[:, -1]
            xu[p] = ct.forced_response(upd, T=tt, U=[xi, xi], X0=xu[p], return_x=True).states[:, -1]
        xy = ct.forced_response(yfs, T=tt, U=[f[i], f[i]], X0=xy, return_x=True).states[:, -1]
    return f


def timed(fn, *args, **kw):
    """(result, wall seconds, CPU seconds of this process): CPU time is robust to a busy machine."""
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn(*args, **kw)
    return out, time.perf_counter() - w0, time.process_time() - c0


def time_tune_command(root: Path, out: Path, extra=()) -> tuple[float, float]:
    """(wall s, CPU s incl. worker processes) of ``qftsynth esc tune`` from checkout ``root``."""
    import os
    import resource
    import subprocess

    env = {**os.environ, "PYTHONPATH": str(root)}
    # `python -c` puts the working directory first on sys.path, before PYTHONPATH: run in
    # `root` and check where qftsynth came from, or another checkout's code would be timed
    here = str(root.resolve())
    code = (
        "import sys, pathlib, qftsynth; "
        f"assert pathlib.Path(qftsynth.__file__).resolve().is_relative_to({here!r}), "
        "qftsynth.__file__; from qftsynth.cli import main; sys.exit(main())"
    )
    cmd = [
        sys.executable,
        "-c",
        code,
        "esc",
        "tune",
        str(root / "problems" / "subreflector_esc.toml"),
        "--out",
        str(out),
        *extra,
    ]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    w0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, cwd=root, stdout=subprocess.DEVNULL)
    w = time.perf_counter() - w0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    # getrusage counts the worker processes once they are reaped; the command's own accounting
    # (this process + the CPU its workers measured) is printed alongside when it has one
    import json

    own = json.loads((out / "esc_design.json").read_text()).get("seconds", {}).get("cpu_total")
    if own is not None:
        print(f"  (the command's own CPU accounting: {own:.0f} s)", flush=True)
    return w, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def bench_tune(old: str | None, out: str | None) -> None:
    import os
    import tempfile

    root = Path(__file__).resolve().parents[1]
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        first = Path(out) / "cold" if out else Path(tmp) / "cold"
        w, c = time_tune_command(root, first, ["--no-warm-start"])
        w_cold = w
        print(
            f"qftsynth esc tune (robust, cold: thesis warm start) : {w:.0f} s wall, {c:.0f} s CPU",
            flush=True,
        )
        second = Path(out) / "warm" if out else Path(tmp) / "warm"
        second.mkdir(parents=True, exist_ok=True)
        for name in ("esc_design.json", "esc_design_esc_only.json"):
            (second / name).write_bytes((first / name).read_bytes())
        w, c = time_tune_command(root, second)
        print(
            f"qftsynth esc tune (warm start from the last design)  : {w:.0f} s wall, {c:.0f} s CPU",
            flush=True,
        )
    if old:
        with tempfile.TemporaryDirectory() as tmp:
            # an empty folder: no warm start (older checkouts have no --no-warm-start)
            w, c = time_tune_command(Path(old), Path(tmp))
            print(
                f"qftsynth esc tune of {old} (cold): {w:.0f} s wall, {c:.0f} s CPU; "
                f"ratio to this checkout's cold run {w / w_cold:.2f}"
            )
    print(f"load average after: {os.getloadavg()[0]:.1f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller baseline and tuning budget")
    ap.add_argument(
        "--tune", action="store_true", help="time the whole `qftsynth esc tune` command (minutes)"
    )
    ap.add_argument(
        "--old",
        default=None,
        metavar="PATH",
        help="with --tune: also time the command of the checkout at PATH",
    )
    ap.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="with --tune: keep the reports in DIR/cold and DIR/warm",
    )
    args = ap.parse_args(argv)
    if args.tune:
        bench_tune(args.old, args.out)
        return 0
    sc = load_scenario(PROBLEM)
    d = thesis_design(sc, sc.thesis.amplitude_text)
    # compile both variants (recorded / lean) and generate the wind once, outside the timings
    simulate(sc, d, sc.evaluation.train_seeds, "esc+qd", record=False)
    simulate(sc, d, [0], "esc+qd")

    r, w_one, c_one = timed(simulate, sc, d, [0], "esc+qd")
    _, w_b, c_b = timed(simulate, sc, d, sc.evaluation.train_seeds, "esc+qd", record=False)
    ns = len(sc.evaluation.train_seeds)
    print(f"one 200 s run (recorded)          : {w_one:.3f} s wall, {c_one:.3f} s CPU")
    print(f"per seed, 10-seed batch (lean)    : {w_b / ns:.3f} s wall, {c_b / ns:.3f} s CPU")

    h_base = 0.5 if args.quick else 2.0
    fb, w_base, c_base = timed(forced_response_loop, sc, d, 0, h_base)
    scale = sc.evaluation.horizon / h_base
    n = len(fb)
    dev = float(np.max(np.abs(fb - r.f[0, :n])))
    print(
        f"forced_response loop, per 200 s   : {w_base * scale:.0f} s wall, "
        f"{c_base * scale:.0f} s CPU "
        f"(measured on {h_base:g} s, scaled)"
    )
    print(f"  max |f_baseline - f_fast|       : {dev:.2e}")
    print(
        f"speed-up vs forced_response loop  : {c_base * scale / c_one:.0f}x CPU "
        f"({w_base * scale / w_one:.0f}x wall) one run; {c_base * scale / (c_b / ns):.0f}x CPU per "
        f"seed batched"
    )

    _, w_ev, c_ev = timed(objective, sc, d, sc.evaluation.train_seeds, "esc+qd")
    print(
        f"nominal objective ({ns} seeds x 200 s) : {w_ev:.2f} s wall, "
        f"{c_ev:.2f} s CPU per evaluation"
    )
    fs = screen_fidelity(sc)
    case_scores(sc, d, "esc+qd", fs)
    _, w_s, c_s = timed(case_scores, sc, d, "esc+qd", fs)
    _, w_f, c_f = timed(case_scores, sc, d, "esc+qd", full_fidelity(sc))
    print(
        f"robust score, {len(sc.cases)} scenarios: screening {w_s:.2f} s wall, {c_s:.2f} s CPU; "
        f"full {w_f:.2f} s wall, {c_f:.2f} s CPU per design"
    )
    it, pop = (0, 1) if args.quick else (1, 1)
    res, w_t, c_t = timed(tune, sc, "esc+qd", maxiter=it, popsize=pop, n_jobs=1)
    print(
        f"tuning, DE maxiter={it} popsize={pop}, 1 job: {w_t:.1f} s wall, {c_t:.1f} s CPU, "
        f"{res.evaluations} designs, robust score {res.score:.4f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
