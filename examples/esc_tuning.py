"""Tune the subreflector ESC (dissertation ch. 4) and compare it with the thesis's gains.

Usage: ``python examples/esc_tuning.py [OUT_DIR]`` (default ``./out``).  Headless: writes PNG
figures and ``esc_example.json`` to OUT_DIR.  ``QFTSYNTH_QUICK=1`` uses 2 seeds, a 60 s horizon
and a tiny optimiser budget (seconds instead of ~15 minutes).
"""

from __future__ import annotations

import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from qftsynth._io import atomic_write_json
from qftsynth.esc import (averaged_poles, check_constraints, load_scenario, simulate,
                          thesis_design, tune)
from qftsynth.esc.plots import plot_command, plot_run

ROOT = Path(__file__).resolve().parents[1]


def main(out: Path) -> int:
    sc = load_scenario(ROOT / "problems" / "subreflector_esc.toml")
    quick = os.environ.get("QFTSYNTH_QUICK") == "1"
    if quick:
        ev = replace(sc.evaluation, horizon=60.0, window=(15.0, 60.0), train_seeds=(0, 1),
                     heldout_seeds=(100, 101))
        sc = replace(sc, evaluation=ev)
    budget = dict(maxiter=1, popsize=1, polish_maxfev=5) if quick else {}
    ev = sc.evaluation

    thesis = thesis_design(sc, sc.thesis.amplitude_text)       # (4.15) with a 1" dither
    assert np.all(averaged_poles(sc, thesis).real < 0), "thesis ESC must pass the averaged test"
    r = simulate(sc, thesis, [ev.train_seeds[0]], "esc+qd")
    plot_run(sc, r, "thesis ESC + QD (a = 1\")", out / "thesis_esc_qd.png")
    plot_command(sc, r, "thesis command (Figs 4.12-4.13)", out / "thesis_command.png")

    res = tune(sc, "esc+qd", **budget)
    assert res.constraints.ok, res.constraints.violations
    th_train = simulate(sc, thesis, ev.train_seeds, "esc+qd", record=False).mean_signal(ev.window)
    # the thesis design is in the initial population: the tuner can only improve on it
    assert res.train_mean >= float(np.mean(th_train)) - 1e-12
    held_t = simulate(sc, res.design, ev.heldout_seeds, "esc+qd", record=False).mean_signal(ev.window)
    held_h = simulate(sc, thesis, ev.heldout_seeds, "esc+qd", record=False).mean_signal(ev.window)
    r2 = simulate(sc, res.design, [ev.heldout_seeds[0]], "esc+qd")
    plot_run(sc, r2, "tuned ESC + QD", out / "tuned_esc_qd.png")
    summary = {"thesis": {"train": float(np.mean(th_train)), "heldout": float(np.mean(held_h))},
               "tuned": {"params": res.design.to_json(), "train": res.train_mean,
                         "heldout": float(np.mean(held_t)),
                         "beats_thesis_on_every_heldout_seed": bool(np.all(held_t > held_h))},
               "constraints_ok": check_constraints(sc, res.design).ok, "quick": quick}
    atomic_write_json(out / "esc_example.json", summary)
    print(f"thesis train {summary['thesis']['train']:.4f} held-out {summary['thesis']['heldout']:.4f}")
    print(f"tuned  train {res.train_mean:.4f} held-out {summary['tuned']['heldout']:.4f}")
    return 0


if __name__ == "__main__":
    out_dir = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out")
    raise SystemExit(main(out_dir))
