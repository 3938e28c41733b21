"""GBT azimuth position loop, end to end: three-stage ESO synthesis, checker, comparison.

Synthesises ω0, the feed-forward notch F_o, C_o and F for ``problems/gbt_az.toml``
(dissertation specs (3.18)/(3.19) on the qftsynth surrogate), certifies the design on the
complete loop, compares it with the hand-shaped design of §3.2 and the legacy PID (3.17) by
the checker and by discrete-time simulations (step, track-joint torque, wind (3.22)), and
writes the design, report and figures (Figs 3.13–3.15 style) to ``argv[1]`` (default ``./out``).

Headless.  ``QFTSYNTH_QUICK=1`` simulates at 5° and 90° only and caps the synthesis effort.

Run::

    python examples/gbt_azimuth.py out/gbt_az
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(out: Path) -> int:
    from qftsynth.compare import run_compare, write_compare_report
    from qftsynth.design import load_design, save_design
    from qftsynth.gbt.compare import ELEVATIONS, GbtSimulations
    from qftsynth.problem import load_problem
    from qftsynth.synth.eso import synthesize_eso

    quick = os.environ.get("QFTSYNTH_QUICK") == "1"
    problem = load_problem(ROOT / "problems" / "gbt_az.toml")
    t0 = time.monotonic()
    design = synthesize_eso(
        problem, seed=0, time_limit=30 if quick else None, de_maxiter=40 if quick else 150
    )
    seconds = time.monotonic() - t0
    design = replace(design, name="gbt_az_synth")
    assert design.status == "feasible" and design.certificate["status"] == "pass"
    out.mkdir(parents=True, exist_ok=True)
    save_design(design, out / "gbt_az_synth.json")
    p = design.parameters
    print(
        f"certified: omega0 = {p['omega0']:.4g} rad/s, notch wn = {p['Fo.wn']:.4g}, "
        f"a = {p['Fo.a']:.4g}, b = {p['Fo.b']:.4g}; C_o k = {p['Co.k']:.4g}, "
        f"z = {p['Co.z']:.4g}, p = {p['Co.p']:.4g}; F zf = {p['F.zf']:.4g}, "
        f"pf = {p['F.pf']:.4g}  ({seconds:.1f} s)"
    )
    designs = [design] + [
        load_design(ROOT / "problems" / "designs" / f"gbt_az_{n}.json")
        for n in ("thesis", "legacy_pid")
    ]
    sims = GbtSimulations(elevations=(5.0, 90.0) if quick else ELEVATIONS)
    res = run_compare(problem, designs, seed=0, addons=[sims])
    write_compare_report(res, out / "compare")
    for r in res.extras[0].table:
        if r.scenario == "wind" and r.metric == "rms_encoder_error":
            ours, legacy = r.values["gbt_az_synth"], r.values[res.reference]
            print(
                f"{r.case}: wind RMS encoder error {ours:.4g} vs legacy {legacy:.4g} "
                f"({100 * (ours - legacy) / legacy:+.1f} %)"
            )
            assert ours <= 0.5 * legacy, r.case
    print(f"report: {out / 'compare' / 'report.html'}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out")))
