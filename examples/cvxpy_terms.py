"""User convex terms with the cvxpy backend: a DC-gain floor and an L1 penalty on the controller.

QFT toolbox example 1 is synthesised three times with ``backend = "cvxpy"`` (the convex
stage posed with cvxpy, solved by CLARABEL): as stated, with a floor on the controller's DC
gain (2.5 times the plain design's), and with the same floor plus a weighted L1 penalty on
the denominator coefficients.  Every design is certified by the same independent checker;
the script prints HF gain, DC gain and coefficients side by side and asserts that the floor
holds and costs HF gain.

Usage: ``python examples/cvxpy_terms.py [OUT_DIR]`` (default ``./out``).  Headless: writes a
Bode figure of the three controllers into OUT_DIR.  ``QFTSYNTH_QUICK=1`` uses a lighter
checker.  The same session is shown in ``docs/howto/python-api.md``.
"""

from __future__ import annotations

import os
import sys
from dataclasses import replace
from pathlib import Path

import matplotlib
import numpy as np

import qftsynth
from qftsynth.synth import cvxpy_backend as cv
from qftsynth.synth import run_synthesis

matplotlib.use("Agg")  # a script that only writes files: no display needed
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
QUICK = os.environ.get("QFTSYNTH_QUICK") == "1"


def dc_gain(design) -> float:
    """C(0) of a design's controller."""
    return float(design.controller.num[-1] / design.controller.den[-1])


class Floor:
    """A DC-gain floor as a picklable callable (a lambda would do serially; a module-level
    class or function also travels to parallel workers)."""

    def __init__(self, gain: float, l1: float = 0.0):
        self.gain, self.l1 = gain, l1

    def __call__(self, c: cv.Coefficients) -> cv.Terms:
        terms = cv.dc_gain_at_least(c, self.gain)
        if self.l1:
            # Σ w|den_i|: the merit is ln|C(j∞)|, so w·p trades p against HF gain
            terms = terms + cv.weighted_l1(c, self.l1, which="den")
        return terms


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    problem = qftsynth.load_problem(ROOT / "problems" / "toolbox_ex1.toml")
    if QUICK:
        problem = replace(problem, check=replace(problem.check, plants=200))
    limit = 60.0

    plain = run_synthesis(problem, backend="cvxpy", seed=0, time_limit=limit)
    floor = 2.5 * dc_gain(plain.design)
    floored = run_synthesis(problem, extra=Floor(floor), seed=0, time_limit=limit)
    sparse = run_synthesis(problem, extra=Floor(floor, l1=2e-3), seed=0, time_limit=limit)

    print(f"{'design':22s} {'backend':15s} {'HF gain':>9s} {'DC gain':>9s}  coefficients")
    rows = (("plain", plain), (f"DC gain >= {floor:.0f}", floored), ("floor + L1 on den", sparse))
    for label, r in rows:
        c = r.design.controller
        print(
            f"{label:22s} {r.backend:15s} {r.hf_gain_db:7.2f} dB {dc_gain(r.design):9.1f}  "
            f"num {np.array2string(np.asarray(c.num), precision=4)} den "
            f"{np.array2string(np.asarray(c.den), precision=4)}"
        )
        assert r.design.status == "feasible" and r.certificate.passed
    # the floor holds on the certified designs and was binding: it costs HF gain
    for r in (floored, sparse):
        assert dc_gain(r.design) >= floor * (1 - 1e-6)
    assert floored.hf_gain_db > plain.hf_gain_db
    # the L1 term is minimised with the merit: it cannot leave a larger pole p than without it
    assert sparse.design.controller.den[-1] <= floored.design.controller.den[-1] * (1 + 1e-6)

    w = np.logspace(-2, 4, 400)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for label, r in rows:
        c = r.design.controller
        mag = np.abs(np.polyval(c.num, 1j * w) / np.polyval(c.den, 1j * w))
        ax.semilogx(w, 20 * np.log10(mag), label=f"{label} ({r.hf_gain_db:.1f} dB HF)")
    ax.set_xlabel("ω (rad/s)")
    ax.set_ylabel("|C(jω)| (dB)")
    ax.set_title("toolbox ex. 1: cvxpy backend with user terms")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "cvxpy_terms_bode.png", dpi=110)
    plt.close(fig)
    print(f"figure written to {out / 'cvxpy_terms_bode.png'}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out"))
