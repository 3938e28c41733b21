"""The classic QFT benchmark (toolbox example 2) synthesised from scratch with the Python API.

Usage: ``python examples/classic_qft.py [OUT_DIR]`` (default ``./out``).  Headless: writes the
checker's figures, ``design.json`` and a comparison of high-frequency gains into OUT_DIR and
asserts that the design is certified.  ``QFTSYNTH_QUICK=1`` uses a lighter checker.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

from qftsynth._io import save_figure  # noqa: E402
from qftsynth.check import check_design  # noqa: E402
from qftsynth.design import Design, RationalFunction, save_design  # noqa: E402
from qftsynth.problem import problem_from_dict  # noqa: E402
from qftsynth.synth.driver import run_synthesis  # noqa: E402

QUICK = os.environ.get("QFTSYNTH_QUICK") == "1"

PROBLEM = {
    "format": "qftsynth-problem/1",
    "name": "classic_qft",
    "description": "QFT toolbox example 2: k*a/(s(s+a)), k, a in [1, 10]",
    "plant": {
        "expr": "k*a/(s*(s+a))",
        "params": {"k": [1, 10], "a": [1, 10]},
        "nominal": {"k": 1, "a": 1},
        "samples": 10,
    },
    "frequencies": {
        "design": [0.1, 0.5, 1, 2, 15, 100],
        **({"check": {"points": 800}} if QUICK else {}),
    },
    "spec": [
        {"kind": "stability", "bound": 1.2, "name": "robust stability"},
        {
            "kind": "tracking",
            "lower": "120/(s^3 + 17*s^2 + 82*s + 120)",
            "upper": "0.6584*(s + 30)/(s^2 + 4*s + 19.752)",
            "band": [0, 15],
            "name": "tracking",
        },
    ],
    "controller": {
        "structure": "k*(s/z + 1)/((s/wp)^2 + 2*zp*s/wp + 1)",
        "params": {"k": [1e-2, 1e6], "z": [1e-2, 1e4], "wp": [1, 1e6], "zp": [0.2, 5]},
    },
    "prefilter": {
        "structure": "1/((s/wf)^2 + 2*zf*s/wf + 1)",
        "params": {"wf": [0.1, 100], "zf": [0.3, 3]},
    },
    "objective": {"kind": "min_hf_gain"},
    **({"check": {"plants": 300}} if QUICK else {}),
}

MANUAL = Design(
    problem="classic_qft",
    controller=RationalFunction.from_arrays(
        [3.0787e6, 3.5365e8, 3.8529e8], [1.0, 1528.8, 1.0636e6, 4.281e7]
    ),
    prefilter=RationalFunction.from_arrays([1.0], [0.0625, 0.35, 1.0]),
    name="manual",
)


def main(out: Path) -> None:
    problem = problem_from_dict(PROBLEM)
    result = run_synthesis(problem, seed=0)
    design = result.design
    assert design.status == "feasible" and result.certificate.passed
    assert check_design(problem, design).passed  # re-verified independently
    out.mkdir(parents=True, exist_ok=True)
    try:
        from qftsynth.viz.report import write_check_outputs

        write_check_outputs(
            out, problem, design, result.certificate, title="classic QFT benchmark, synthesised"
        )
    except ImportError:
        pass
    save_design(design, out / "design.json")
    ours = result.hf_gain_db
    manual_cert = check_design(problem, MANUAL)
    import math

    manual = 20 * math.log10(MANUAL.controller.hf_gain())
    fig, ax = plt.subplots(figsize=(6, 3.2))
    names = [
        "qftsynth\n(1 zero/2 poles)",
        "CRONE\n(published)",
        "GA\n(published)",
        "manual\n(2 zeros/3 poles)",
    ]
    vals = [ours, 129.75, 136.76, manual]
    ax.bar(
        names,
        vals,
        color=[
            "tab:green",
            "tab:gray",
            "tab:gray",
            "tab:blue" if manual_cert.passed else "tab:red",
        ],
    )
    ax.set_ylim(120, 140)
    ax.set_ylabel("high-frequency gain of C (dB)")
    ax.set_title("lower is better (sensor-noise amplification)")
    for i, v in enumerate(vals):
        ax.text(i, v + 0.3, f"{v:.2f}", ha="center")
    save_figure(fig, out / "hf_gain_comparison.png")
    print(
        f"certified: HF gain {ours:.2f} dB in {result.elapsed:.1f} s "
        f"(manual {manual:.2f} dB, check {'pass' if manual_cert.passed else 'fail'}); "
        f"figures in {out}"
    )


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out"))
