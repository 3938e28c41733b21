"""Tune the subreflector ESC (dissertation ch. 4) robustly and compare it with the thesis's gains.

Usage: ``python examples/esc_tuning.py [OUT_DIR]`` (default ``./out``).  Headless: writes PNG
figures and ``esc_example.json`` to OUT_DIR.  The tuner scores every design on the scenario
family of ``problems/subreflector_esc.toml`` (cold start, initial offsets, actuator model
errors, ...) and certifies it for every actuator model.  ``QFTSYNTH_QUICK=1`` keeps three
members of the family, short horizons, 2 seeds and a tiny optimiser budget (seconds instead of
a few minutes).
"""

from __future__ import annotations

import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from qftsynth._io import atomic_write_json
from qftsynth.gbt.esc import averaged_poles, load_scenario, thesis_design, tune
from qftsynth.gbt.esc.basin import basin
from qftsynth.gbt.esc.cases import actuator_models, cases_for, simulate_case
from qftsynth.gbt.esc.plots import plot_basin, plot_trajectories
from qftsynth.gbt.esc.tuner import Fidelity, case_scores, full_fidelity

ROOT = Path(__file__).resolve().parents[1]


def main(out: Path) -> int:
    sc = load_scenario(ROOT / "problems" / "subreflector_esc.toml")
    quick = os.environ.get("QFTSYNTH_QUICK") == "1"
    kw = {}
    if quick:
        keep = {"pointed", "cold start", "actuator x1.2"}
        ev = replace(
            sc.evaluation,
            horizon=30.0,
            window=(10.0, 30.0),
            train_seeds=(0, 1),
            heldout_seeds=(100, 101),
        )
        sc = replace(
            sc,
            evaluation=ev,
            cases=tuple(c for c in sc.cases if c.name in keep),
            basin=replace(
                sc.basin,
                lock_time=8.0,
                lock_window=2.0,
                directions=2,
                max_offset=2 * sc.basin.step,
                step=sc.basin.step,
            ),
        )
        kw = {
            "maxiter": 1,
            "popsize": 1,
            "n_jobs": 1,
            "screen": Fidelity(12.0, (6.0, 12.0), 0.002, (0,)),
        }
    ev = sc.evaluation

    thesis = thesis_design(sc, sc.thesis.amplitude_text)  # (4.15) with a 1" dither
    assert np.all(averaged_poles(sc, thesis).real < 0), "thesis ESC must pass the averaged test"
    res = tune(sc, "esc+qd", **kw)
    # the certificate holds for every actuator model of the family
    for name, v in actuator_models(sc, "esc+qd"):
        assert averaged_poles(v, res.design).real.max() <= -sc.limits.stability_margin, name
    assert res.constraints.ok, res.constraints.violations

    held = full_fidelity(sc, ev.heldout_seeds)
    cases = cases_for(sc, "esc+qd")
    tuned_h = case_scores(sc, res.design, "esc+qd", held)
    thesis_h = case_scores(sc, thesis, "esc+qd", held)
    table = {
        c.name: {
            "tuned": {"mean": float(np.mean(a)), "worst": float(np.min(a))},
            "thesis": {"mean": float(np.mean(b)), "worst": float(np.min(b))},
        }
        for c, a, b in zip(cases, tuned_h, thesis_h, strict=True)
    }
    cold = next(c for c in cases if c.start == "cold")
    runs = {
        "thesis": simulate_case(sc, thesis, cold, [ev.heldout_seeds[0]], "esc+qd"),
        "tuned": simulate_case(sc, res.design, cold, [ev.heldout_seeds[0]], "esc+qd"),
    }
    plot_trajectories(sc, runs, out / "cold_start.png", "cold start, ESC + QD")
    b_t, b_h = basin(sc, res.design, "esc+qd"), basin(sc, thesis, "esc+qd")
    plot_basin({"thesis": b_h, "tuned": b_t}, out / "basin.png")
    summary = {
        "tuned": {
            "params": res.design.to_json(),
            "robust_score": res.score,
            "train_mean": res.train_mean,
            "margins": res.margins,
        },
        "heldout_per_scenario": table,
        "basin_radius": {"tuned": b_t.radius, "thesis": b_h.radius},
        "quick": quick,
    }
    atomic_write_json(out / "esc_example.json", summary)
    for name, row in table.items():
        print(
            f"{name:24s} tuned {row['tuned']['mean']:.4f} (worst {row['tuned']['worst']:.4f})"
            f"  thesis {row['thesis']['mean']:.4f} (worst {row['thesis']['worst']:.4f})"
        )
    return 0


if __name__ == "__main__":
    out_dir = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out")
    raise SystemExit(main(out_dir))
