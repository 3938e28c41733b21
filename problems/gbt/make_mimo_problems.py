"""Generate the GBT az/el MIMO problem ``problems/mimo/gbt-azel.toml`` and its designs.

Run ``python problems/gbt/make_mimo_problems.py`` after any change to the surrogate's data or
to :mod:`qftsynth.gbt.coupled`; ``tests/gbt/test_gbt_coupled.py`` fails when the files drift from
the surrogate (elements compared to 1e-7 relative on a grid).

The plant is the 2×2 rate command → encoder model of
:func:`qftsynth.gbt.coupled.position_plant` (both velocity loops closed, the axes coupled by
the cross inertia calibrated to the RGA (2.7) of Ranka (2016), §2.1.3) at 5°, 30°, 60° and
90° elevation, a model list of four 2×2 matrices; each element is written as a factored
expression (poles = eigenvalues of the 2×2 model's state matrix, zeros = the element's
invariant zeros, gain by a least-squares match), as ``problems/gbt/make_problems.py`` writes
the SISO plants.

Specs (docs/howto/gbt-coupled.md says how they were chosen):

- ``|t_ii| <= 1.3`` at every frequency: the SISO problems' stability spec (3.19) of each
  axis, on the diagonal of the coupled loop's complementary sensitivity;
- ``|s_ij| <= 0.01`` (i ≠ j) at every frequency: the coupling bound;
- ``gbt-azel-torque.toml`` adds the torque path (track joints, §3.2.3):
  ``|(S·G_d)_ii| <= 0.05`` and ``|(S·G_d)_ij| <= 5e-4``, written as bounds on S·P
  (:func:`torque_specs`).

Designs (``problems/mimo/designs/``): each pair of bundled SISO ESO designs as the diagonal
controller ``diag(C_eq,az, C_eq,el)``, ``C_eq = H1'·(F_o·C_o + H2)``
(:func:`qftsynth.gbt.coupled.equivalent_controller`).
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import control
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from qftsynth.design import load_design  # noqa: E402
from qftsynth.gbt import coupled  # noqa: E402
from qftsynth.gbt import load_data as gbt_data  # noqa: E402

_spec = importlib.util.spec_from_file_location(
    "make_problems", Path(__file__).with_name("make_problems.py")
)
_mp = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_mp)  # type: ignore[union-attr]
CANCEL_TOL = 1e-10
"""A zero within this relative distance of a pole cancels it (the element's uncontrollable or
unobservable modes: the 2×2 model's 30 poles are not all poles of every element)."""


def factored_element(ss: control.StateSpace) -> str:
    """A SISO element as a factored expression, pole-zero pairs within CANCEL_TOL cancelled.

    Poles are the eigenvalues of A, zeros the invariant zeros; the gain is the least-squares
    match of the written factors to the state-space response on 1e-3..1e3 rad/s, as in
    ``make_problems.factored_ss``.
    """
    poles = list(_mp._snap_conjugates(np.linalg.eigvals(np.asarray(ss.A))))
    zeros = list(_mp._snap_conjugates(np.asarray(control.zeros(ss), dtype=complex)))
    keep_z = []
    for z in zeros:
        d = [abs(z - p) for p in poles]
        k = int(np.argmin(d)) if d else -1
        if k >= 0 and d[k] <= CANCEL_TOL * max(1.0, abs(z)):
            poles.pop(k)
        else:
            keep_z.append(z)
    zeros_a, poles_a = np.array(keep_z, complex), np.array(poles, complex)
    w = np.logspace(-3, 3, 400)
    s = 1j * w
    H = np.asarray(control.frequency_response(ss, w).complex).ravel()
    f = np.prod(s[:, None] - zeros_a[None, :], axis=1) / np.prod(
        s[:, None] - poles_a[None, :], axis=1
    )
    wt = np.abs(f) ** 2 / np.abs(H) ** 2
    K = float(np.real(np.sum((H / f) * wt)) / np.sum(wt))
    num = "*".join(_mp._factor_strings(zeros_a)) or "1"
    den = "*".join(_mp._factor_strings(poles_a))
    return f"{K!r}*{num}/({den})"


ELEVATIONS = (5.0, 30.0, 60.0, 90.0)
NOMINAL = 60.0
T_BOUND = 1.3
COUPLING_BOUND = 0.01
OUT = ROOT / "problems" / "mimo"
PAIRS = {
    "gbt-azel_synth": (
        "gbt_az_synth",
        "gbt_el_synth",
        "the bundled ESO + notch + QFT designs of gbt_az.toml / gbt_el.toml",
    ),
    "gbt-azel_b0_synth": (
        "gbt_az_b0_synth",
        "gbt_el_b0_synth",
        "the bundled b0-free ESO designs of gbt_az_b0.toml / gbt_el_b0.toml",
    ),
    "gbt-azel_thesis": (
        "gbt_az_thesis",
        "gbt_el_thesis",
        "the dissertation's hand-shaped ESO designs (§3.2)",
    ),
}


def element(elevation: float, i: int, j: int) -> control.StateSpace:
    """Element (i, j) (0-based) of the 2×2 position plant as a SISO state space."""
    P = coupled.position_plant(elevation)
    return control.ss(
        P.A,
        np.asarray(P.B)[:, j : j + 1],
        np.asarray(P.C)[i : i + 1],
        np.asarray(P.D)[i : i + 1, j : j + 1],
    )


def matrix_text(elevation: float) -> str:
    rows = []
    for i in range(2):
        cells = ", ".join(f'"{factored_element(element(elevation, i, j))}"' for j in range(2))
        rows.append(f"  [{cells}]")
    return "[\n" + ",\n".join(rows) + "\n]"


def problem_text() -> str:
    eps = coupled.coupling_factor()
    models = ",\n".join(matrix_text(e) for e in ELEVATIONS)
    names = ", ".join(f'"azel_el{int(e)}"' for e in ELEVATIONS)
    description = (
        "GBT az/el position loops together (surrogate, 2x2 rate_cmd -> encoder at "
        "5/30/60/90 deg elevation, cross inertia from the RGA (2.7)): per-axis "
        f"|T| <= {T_BOUND} of (3.19) and coupling bounds |s_ij| <= {COUPLING_BOUND}"
    )
    return f'''# GENERATED by problems/gbt/make_mimo_problems.py from the qftsynth GBT surrogate
# (qftsynth.gbt.coupled, docs/howto/gbt-coupled.md) -- do not edit by hand;
# tests/gbt/test_gbt_coupled.py checks that the elements equal the surrogate.
# Rows: encoder az, encoder el; columns: rate command az, rate command el.  The axes are
# coupled by a cross inertia epsilon = {eps!r} calibrated to the RGA (2.7) of Ranka (2016).
format = "qftsynth-mimo/1"
name = "gbt-azel"
description = "{description}"

[plant]
names = [{names}]
nominal = {ELEVATIONS.index(NOMINAL)}
models = [
{models}
]

[check]
min = 0.003
max = 300.0
points = 3000

[[spec]]
map = "T"
elements = "diagonal"
bound = {T_BOUND}
name = "per-axis stability |t_ii| <= 1.3 (3.19)"

[[spec]]
map = "S"
elements = "off-diagonal"
bound = {COUPLING_BOUND}
name = "coupling |s_ij| <= {COUPLING_BOUND}"
'''


TORQUE_BOUND = 0.05
"""|(S·G_d)_ii| <= 0.05: the dissertation's hand design's worst torque-path peak over the four
elevations (az 0.0492, el 0.0451) rounded up: "no worse than the hand design"."""
TORQUE_COUPLING = 0.01
"""The cross torque paths |(S·G_d)_ij| <= 0.01·TORQUE_BOUND: the coupling bound's 1 %."""


def torque_specs() -> str:
    """The torque-path specs in the MIMO format's S·P map.

    The disturbance torque enters where the velocity PI's output does, so
    ``P = G_d·diag(K_j·C_v,j)`` (``K`` the rate gain, ``C_v`` the velocity PI): the torque
    path ``S·G_d`` is ``S·P`` with column j divided by ``K_j·C_v,j``.  A bound ``β`` on
    ``|(S·G_d)_ij|`` is the bound ``β·|K_j·C_v,j(jω)|`` on ``|(S·P)_ij|``: an expression in s,
    one spec per element (the format has one bound per spec).
    """
    cal = gbt_data()["calibration"]
    out = []
    for j, ax in enumerate(("az", "el"), start=1):
        c = cal[ax]
        kcv = (
            f"{c['rate_gain'] * c['vel_gain'] * c['vel_rolloff']!r}*(s + {c['vel_integral']!r})"
            f"/(s*(s + {c['vel_rolloff']!r}))"
        )
        for i in (1, 2):
            beta = TORQUE_BOUND if i == j else TORQUE_BOUND * TORQUE_COUPLING
            what = "torque path" if i == j else "cross torque path"
            out.append(
                "\n[[spec]]\n"
                'map = "SP"\n'
                f"elements = [[{i}, {j}]]\n"
                f'bound = "{beta!r}*{kcv}"\n'
                f'name = "{what} {ax} torque -> {("az", "el")[i - 1]} encoder '
                f'|(S*G_d)_{i}{j}| <= {beta:g}"\n'
            )
    return "".join(out)


def torque_problem_text() -> str:
    """``gbt-azel-torque.toml``: the base problem plus :func:`torque_specs`."""
    text = problem_text().replace('name = "gbt-azel"', 'name = "gbt-azel-torque"')
    text = text.replace(
        'description = "GBT az/el position loops together',
        'description = "GBT az/el position loops together, with torque-path bounds '
        f"|(S*G_d)_ii| <= {TORQUE_BOUND} and |(S*G_d)_ij| <= {TORQUE_BOUND * TORQUE_COUPLING:g} "
        "(track joints);",
        1,
    )
    return text + torque_specs()


def design_dict(name: str) -> dict:
    az, el, what = PAIRS[name]
    chans = []
    params = {}
    for ax, n in (("az", az), ("el", el)):
        d = load_design(ROOT / "problems" / "designs" / f"{n}.json")
        loop = coupled.eso_loop_from_design(d, n)
        c = coupled.equivalent_controller(loop)
        num, den = (np.asarray(x[0][0], float) for x in (c.num, c.den))
        chans.append({"num": [float(v) for v in num], "den": [float(v) for v in den]})
        params[ax] = {
            "design": n,
            "order": loop.eso.order,
            "b0": loop.eso.b0,
            "omega0": loop.eso.omega0,
        }
    return {
        "format": "qftsynth-mimo-design/1",
        "problem": "gbt-azel",
        "name": name,
        "description": f"{what}, closed together: channel i is the ESO law's feedback "
        "part C_eq = H1'*(F_o*C_o + H2) (qftsynth.gbt.coupled."
        "equivalent_controller); generated by "
        "problems/gbt/make_mimo_problems.py",
        "controller": {"diagonal": chans},
        "parameters": params,
    }


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "designs").mkdir(exist_ok=True)
    (OUT / "gbt-azel.toml").write_text(problem_text(), encoding="utf-8")
    (OUT / "gbt-azel-torque.toml").write_text(torque_problem_text(), encoding="utf-8")
    for name in PAIRS:
        path = OUT / "designs" / f"{name}.json"
        path.write_text(json.dumps(design_dict(name), indent=1) + "\n", encoding="utf-8")
    print("wrote", OUT / "gbt-azel.toml", "and", ", ".join(PAIRS))


if __name__ == "__main__":
    main()
