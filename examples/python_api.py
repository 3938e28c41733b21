"""python-control in and out: a QFT problem from ``control`` objects, synthesis, a check of a
``control.tf`` controller and the total controller of an ESO design.

Usage: ``python examples/python_api.py [OUT_DIR]`` (default ``./out``).  Headless: writes a
Bode figure of the controllers into OUT_DIR and asserts the results it prints.
``QFTSYNTH_QUICK=1`` uses a lighter checker.  The same session is shown, step by step, in
``docs/howto/python-api.md``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import control
import matplotlib
import numpy as np

import qftsynth
from qftsynth import interop

matplotlib.use("Agg")  # a script that only writes files: no display needed
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
QUICK = os.environ.get("QFTSYNTH_QUICK") == "1"


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    s = control.tf("s")

    # 1. the plant family as a Python function of its parameters (QFT toolbox example 1)
    plant = interop.plant_family(
        lambda k, a, b: k / ((s + a) * (s + b)),
        {"k": [1, 10], "a": [1, 5], "b": [20, 30]},
        nominal={"k": 1, "a": 1, "b": 20},
        samples=5,
    )
    problem = interop.make_problem(
        "toolbox_ex1_py",
        plant,
        [0.1, 5, 10, 100],
        [
            interop.spec("stability", bound=1.2),
            interop.spec(
                "output_disturbance",
                band=(0, 10),
                bound=0.02 * (s**3 + 64 * s**2 + 748 * s + 2400) / (s**2 + 14.4 * s + 169),
            ),
            interop.spec("input_disturbance", bound=0.01, band=(0, 50)),
        ],
        controller=("k*(s/z + 1)/(s/p + 1)", {"k": [1, 1e5], "z": [0.1, 1e3], "p": [1, 1e4]}),
        check={"plants": 200} if QUICK else None,
    )

    # 2. synthesis, certified by the independent checker
    design = qftsynth.synthesize(problem, seed=0)
    C, _ = design.to_control()
    print(f"synthesised: status {design.status}, C(s) = {C.num[0][0]} / {C.den[0][0]}")
    assert design.status == "feasible"

    # 3. check a controller given as a control.tf: the synthesised one, and a weaker lead
    #    (the same lead with a tenth of the gain cannot reject the input disturbance)
    cert = qftsynth.check_design(problem, C)
    weak = qftsynth.check_design(problem, 0.1 * C)
    for label, c in (("synthesised C", cert), ("0.1·C", weak)):
        worst = max(r.worst_excess_db for r in c.specs)
        print(f"{label:14s}: {c.status}, worst excess {worst:+.2f} dB, stable {c.stable}")
    assert cert.passed and not weak.passed

    # 4. the total controller of an ESO design: C_total = H1'·(F_o·C_o + H2)
    eso_design = qftsynth.load_design(ROOT / "problems" / "designs" / "gbt_az_thesis.json")
    c_total = eso_design.c_total()
    poles = control.poles(c_total)
    print(
        f"GBT az thesis design: C_total of order {len(poles)}, "
        f"an integrator at s = 0: {bool(np.any(np.abs(poles) < 1e-9))}"
    )
    assert np.any(np.abs(poles) < 1e-9)  # H1' has its pole at s = 0 (the ESO's integral action)

    w = np.logspace(-2, 3, 400)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.semilogx(w, 20 * np.log10(np.abs(C(1j * w))), label="synthesised C (toolbox ex. 1)")
    ax.semilogx(w, 20 * np.log10(np.abs(c_total(1j * w))), label="GBT az C_total (ESO)")
    ax.set_xlabel("ω (rad/s)")
    ax.set_ylabel("magnitude (dB)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "controllers_bode.png", dpi=110)
    plt.close(fig)
    print(f"figure written to {out / 'controllers_bode.png'}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out"))
