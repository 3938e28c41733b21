"""Generate ``problems/gbt_az.toml`` and ``problems/gbt_el.toml`` (and their variants
``gbt_az_co2.toml``, ``gbt_az_b0.toml``, ``gbt_el_b0.toml``) from the GBT surrogate.

Run ``python problems/gbt/make_problems.py`` after any change to ``qftsynth/gbt/data/*.toml``
(the surrogate's data, package data since a wheel must carry it);
``tests/gbt/test_gbt_problems.py`` fails when the problem files drift from the surrogate (models
compared to 1e-9 relative on a grid).

Each plant of the family (rate_cmd → encoder of :func:`qftsynth.gbt.siso_position_loop` at 5°,
30°, 60°, 90° elevation) is written as a *factored* expression
``K*(zero factors)/(s*(pole factors))``: the poles are the eigenvalues of the state matrix
(elevation-independent), the zeros the invariant zeros of the SISO state space, and complex
pairs real quadratics ``(s^2 + c*s + d)``.  Numbers are printed with ``repr(float)``, so the
file reproduces the state-space model to round-off; the factored form also gives the
checker a well-conditioned sectioned realisation (lightly damped modes, ζ = 0.005).

The specifications are the dissertation's (3.18) (ESO loop, ω ≤ 10 rad/s) and (3.19) (outer
loop: |T| ≤ 1.3 at all frequencies on the complete loop, tracking over ω ≤ 5 rad/s).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from qftsynth import gbt  # noqa: E402

ELEVATIONS = (5.0, 30.0, 60.0, 90.0)
NOMINAL = 60.0
ZERO_TOL = 1e-9  # |root| below this (relative to the largest) is an exact integrator


def _factor_strings(roots: np.ndarray) -> list[str]:
    """``(s - r)`` / ``(s^2 + c*s + d)`` factors of a self-conjugate set of roots."""
    scale = max(1.0, float(np.max(np.abs(roots)))) if roots.size else 1.0
    out: list[str] = []
    for r in sorted(roots, key=lambda x: (abs(x), x.imag)):
        if abs(r) <= ZERO_TOL * scale:
            out.append("s")
        elif abs(r.imag) <= 1e-12 * abs(r):
            a = -float(r.real)
            out.append(f"(s + {a!r})" if a >= 0 else f"(s - {-a!r})")
        elif r.imag > 0:
            c, d = -2.0 * float(r.real), float(abs(r) ** 2)
            out.append(f"(s^2 + {c!r}*s + {d!r})" if c >= 0 else f"(s^2 - {-c!r}*s + {d!r})")
    return out


def _snap_conjugates(roots: np.ndarray) -> np.ndarray:
    """Make conjugate pairs exact (eigen-solvers return them to round-off)."""
    out = []
    for r in roots:
        if abs(r.imag) <= 1e-12 * max(abs(r), 1e-300):
            out.append(complex(r.real, 0.0))
        elif r.imag > 0:
            out += [r, r.conjugate()]
    return np.array(out, dtype=complex)


def factored_model(axis: str, elevation: float) -> str:
    """The surrogate's rate_cmd → encoder plant as a factored expression string."""
    return factored_ss(gbt.siso_position_loop(axis, elevation))


def wind_path(axis: str, elevation: float) -> str:
    """The wind torque path to the encoder, G_d·H of (3.22) (white noise → encoder with the
    position loop open), as a factored expression string (the disturbance of the
    ``disturbance_rms`` spec)."""
    import control

    loop = gbt.position_loop(axis, elevation)
    g_d = control.ss(loop.A, loop.B[:, 1:2], loop.C[0:1], loop.D[0:1, 1:2])
    return factored_ss(g_d * control.ss(gbt.wind_filter()))


def legacy_pid_expression(axis: str) -> str:
    """The continuous PID (3.17) the legacy controller discretises, Kp + Ki/s + Kd·N·s/(s+N)."""
    g = gbt.load_data()["controllers"]["legacy_pid"][axis]
    return f"{g['Kp']!r} + {g['Ki']!r}/s + {g['Kd'] * g['N']!r}*s/(s + {g['N']!r})"


def factored_ss(ss) -> str:
    """A SISO state-space model as a factored expression string (poles = eigenvalues of A,
    zeros = invariant zeros, gain = least-squares match)."""
    import control

    A = np.asarray(ss.A)
    poles = _snap_conjugates(np.linalg.eigvals(A))
    zeros = _snap_conjugates(np.asarray(control.zeros(ss), dtype=complex))
    # the gain from a least-squares match on a wide grid: any rounding of the factors is
    # absorbed there instead of accumulating into the leading coefficient
    w = np.logspace(-3, 3, 400)
    s = 1j * w
    H = np.asarray(control.frequency_response(ss, w).complex).ravel()
    f = np.prod(s[:, None] - zeros[None, :], axis=1) / np.prod(s[:, None] - poles[None, :], axis=1)
    ratio = H / f
    K = float(
        np.real(np.sum(ratio * np.abs(f) ** 2 / np.abs(H) ** 2))
        / np.sum(np.abs(f) ** 2 / np.abs(H) ** 2)
    )
    num = "*".join(_factor_strings(zeros))
    den = "*".join(_factor_strings(poles))
    return f"{K!r}*{num}/({den})"


SPECS = """
# ---- outer loop (3.19), on the complete two-degree-of-freedom loop P·C_total
[[spec]]
kind = "stability"
bound = 1.3
name = "stability |T| <= 1.3 (3.19)"

[[spec]]
kind = "tracking"
lower = "2.481/(s^3 + 20.67*s^2 + 13.46*s + 2.481)"
upper = "(0.1162*s + 0.02906)/(0.25*s^2 + 0.1176*s + 0.02906)"
band = [0, 5]
name = "tracking (3.19)"
"""

ESO = """
# ---- ESO (chapter 3): model y'' = f + b0*u; b0 = 0.02 from the model-matching band of (3.18)
# (its low-frequency band is [0.0124, 0.033]/s^2; docs/gbt-model.md); stage (i) starts from
# the smallest omega0 of the range meeting eso_sensitivity, the joint final stage tunes it
[eso]
order = 2
b0 = 0.02
omega0 = [1.0, 20.0]

[eso.feedforward]
structure = "(s^2 + 2*a*wn*s + wn^2)/(s^2 + 2*b*wn*s + wn^2)"
params = {{ wn = [1.0, 12.0], a = [0.005, 1.0], b = [0.2, 3.0] }}
initial = {{ wn = {wn}, a = {a}, b = {b} }}

[[eso.spec]]
kind = "eso_sensitivity"
bound = "(1.6593*s^3 + 14.933*s^2 + 44.8*s + 44.8)/(s^3 + 12*s^2 + 48*s + 64)"
band = [0, 10]
name = "ESO sensitivity (3.18)"

[[eso.spec]]
kind = "model_matching"
lower = "0.1982/(s^2*(s^2 + 8*s + 16))"
upper = "(0.00367*s^2 + 0.02202*s + 0.03303)/s^2"
band = [0, 10]
name = "model matching (3.18)"
"""

STRUCTURES = """
# ---- outer controller C_o and prefilter F: the dissertation's structures (3.20)/(3.21),
# with wide ranges (F's zero at its upper end is the first-order F = 1/(s/pf + 1) of (3.20))
[controller]
structure = "k*(s/z + 1)/(s/p + 1)"
params = {{ k = [0.1, 1000.0], z = [0.01, 10.0], p = [0.3, 100.0] }}
initial = {{ k = {k}, z = {z}, p = {p} }}

[prefilter]
structure = "(s/zf + 1)/(s/pf + 1)"
params = {{ zf = [0.05, 1000.0], pf = [0.05, 20.0] }}
initial = {{ zf = {zf}, pf = {pf} }}

# the least noise amplification that meets every spec and the wind constraint: the peak
# gain from encoder noise to the rate command, max |C_total*S| over plants and frequencies
# (max_lf_gain, the first choice, left it unbounded: C_o's high-frequency gain ran to 80 dB)
[objective]
kind = "min_peak_effort"

[solver]
backend = "auto"   # ESO problems: the three-stage pipeline (SLSQP + differential evolution)
seed = 0
time_limit = 900   # wall-clock s; the joint final stage is the slow part on a shared machine
"""

WIND_RATIO = {"az": 0.36, "el": 0.5}
"""Wind RMS bound relative to the legacy PID: min(0.5, the hand design's ratio) (issue 13)."""

HAND = {
    "az": dict(wn=3.84, a=0.01, b=1.0, k=10.0, z=0.3, p=4.3, zf=1000.0, pf=0.52),
    "el": dict(wn=4.5, a=0.05, b=2.0, k=14.0, z=0.2, p=4.3, zf=8.0, pf=0.54),
}

# Design frequencies: decade coverage, the ESO band edge (3-10 rad/s), the structural modes
# (az 3.76-12.97 rad/s, el 5.78-13.0 rad/s) and the az motor mode (64.5 rad/s).  The checker
# refines around every lightly damped root on its own grid.
DESIGN_FREQS = [
    0.01,
    0.03,
    0.1,
    0.2,
    0.3,
    0.5,
    0.7,
    1.0,
    1.5,
    2.0,
    3.0,
    4.0,
    5.0,
    6.0,
    8.0,
    10.0,
    15.0,
    30.0,
    64.5,
    100.0,
]


def problem_text(axis: str) -> str:
    """The TOML text of ``problems/gbt_{axis}.toml``."""
    models = [factored_model(axis, e) for e in ELEVATIONS]
    names = [f"{axis}_el{int(e)}" for e in ELEVATIONS]
    h = HAND[axis]
    lines = [
        "# GENERATED by problems/gbt/make_problems.py from the qftsynth GBT surrogate",
        "# (qftsynth.gbt, docs/gbt-model.md) -- do not edit by hand;",
        "# tests/gbt/test_gbt_problems.py checks that the models equal the surrogate to 1e-9.",
        "# The axis of the problem (for `qftsynth compare`) is the name's suffix: gbt_az / gbt_el.",
        'format = "qftsynth-problem/1"',
        f'name = "gbt_{axis}"',
        f'description = "GBT {axis} position loop (surrogate, rate_cmd -> encoder at 5/30/60/90 '
        f'deg elevation): ESO + notch + 2-DOF QFT, specs (3.18)/(3.19) of Ranka (2016)"',
        "",
        "[plant]",
        "models = [",
        *[f'  "{m}",' for m in models],
        "]",
        f"names = {names!r}".replace("'", '"'),
        f"nominal = {ELEVATIONS.index(NOMINAL)}",
        "",
        "[frequencies]",
        f"design = {DESIGN_FREQS!r}",
        "phase_step = 2.0",
        "",
        "[frequencies.check]",
        "min = 0.003",
        "max = 300.0",
        "points = 3000",
        "",
        "[check]",
        "refine = true",
        SPECS,
        "# ---- wind rejection: RMS encoder error under the wind torque (white noise through",
        "# H(s) of (3.22) and the torque -> encoder path G_d), per elevation, relative to the",
        "# continuous legacy PID (3.17); the target min(0.5, the hand design's) of issue 13",
        "[[spec]]",
        'kind = "disturbance_rms"',
        f"bound = {WIND_RATIO[axis]!r}",
        f'reference = "{legacy_pid_expression(axis)}"',
        "disturbance = [",
        *[f'  "{wind_path(axis, e)}",' for e in ELEVATIONS],
        "]",
        f'name = "wind RMS <= {WIND_RATIO[axis]:g} x legacy PID (3.22)"',
        "",
        ESO.format(**h),
        STRUCTURES.format(**h),
    ]
    return "\n".join(lines)


ORDER2_CONTROLLER = """[controller]
structure = "k*(s/z1 + 1)*(s/z2 + 1)/((s/p1 + 1)*(s/p2 + 1))"
params = { k = [0.1, 1000.0], z1 = [0.01, 10.0], p1 = [0.3, 100.0], z2 = [0.1, 100.0], \
p2 = [0.3, 100.0] }
initial = { k = 10.0, z1 = 0.3, p1 = 4.3, z2 = 10.0, p2 = 10.0 }
"""


def order2_text(axis: str) -> str:
    """``gbt_{axis}_co2.toml``: the same problem with one more order in C_o (two lead-lag
    sections), what issue 13 asks to show when the dissertation's structure misses a target."""
    import re

    text = problem_text(axis).replace(f'name = "gbt_{axis}"', f'name = "gbt_{axis}_co2"')
    text = text.replace("ESO + notch + 2-DOF QFT", "ESO + notch + 2-DOF QFT, second-order C_o")
    new, n = re.subn(
        r"\[controller\]\nstructure = .*\nparams = .*\ninitial = .*\n",
        ORDER2_CONTROLLER.replace("\\\n", ""),
        text,
    )
    assert n == 1
    return new


# the free-b0 variants: b0 searched over [0.005, 0.08] (the dissertation fixes 0.02); az also
# bounds the reference -> rate-command path, the frequency-domain form of the step's peak rate
B0_RANGE = "[0.005, 0.08]"
B0_REFERENCE_EFFORT = {"az": 12.0}
# the wind bound of the free-b0 variants keeps ~10 % below the target min(0.5, hand): the
# certified ratio is the exact integral, but `compare` also simulates one 300 s wind
# realisation, whose RMS scatters by several per cent around it
B0_WIND_RATIO = {"az": 0.32, "el": 0.45}


def free_b0_text(axis: str) -> str:
    """``gbt_{axis}_b0.toml``: the same problem with b0 free in synthesis, what issue 13 asks
    to show when the dissertation's structure (b0 = 0.02) misses a target."""
    text = problem_text(axis).replace(f'name = "gbt_{axis}"', f'name = "gbt_{axis}_b0"')
    text = text.replace("ESO + notch + 2-DOF QFT", "ESO + notch + 2-DOF QFT, b0 free")
    old = "b0 = 0.02\n"
    assert text.count(old) == 1
    text = text.replace(
        old,
        f"b0 = {B0_RANGE}   # free: scanned in stage (i), a variable of the joint final stage\n",
    )
    wind_old = (f"bound = {WIND_RATIO[axis]!r}\n", f"wind RMS <= {WIND_RATIO[axis]:g} x")
    wind_new = (f"bound = {B0_WIND_RATIO[axis]!r}\n", f"wind RMS <= {B0_WIND_RATIO[axis]:g} x")
    for a, b in zip(wind_old, wind_new, strict=True):
        assert text.count(a) == 1
        text = text.replace(a, b)
    bound = B0_REFERENCE_EFFORT.get(axis)
    if bound is not None:
        marker = "\n# ---- ESO (chapter 3)"
        assert text.count(marker) == 1
        text = text.replace(
            marker,
            "\n".join(
                [
                    "",
                    "# ---- the reference -> rate-command path |F·H1'·F_o·C_o·S|: its peak "
                    "bounds the",
                    "# rate command of a reference step (the hand design's max is 15.9)",
                    "[[spec]]",
                    'kind = "reference_effort"',
                    f"bound = {bound!r}",
                    f'name = "reference -> rate command |F·H1\'·F_o·C_o·S| <= {bound:g}"',
                    "",
                ]
            )
            + marker,
        )
    return text


def main() -> None:
    for axis in gbt.AXES:
        path = ROOT / "problems" / f"gbt_{axis}.toml"
        path.write_text(problem_text(axis), encoding="utf-8")
        print(f"wrote {path}")
    path = ROOT / "problems" / "gbt_az_co2.toml"
    path.write_text(order2_text("az"), encoding="utf-8")
    print(f"wrote {path}")
    for axis in gbt.AXES:
        path = ROOT / "problems" / f"gbt_{axis}_b0.toml"
        path.write_text(free_b0_text(axis), encoding="utf-8")
        print(f"wrote {path}")
    write_designs()


# --------------------------------------------------------------------------- design files


def _lead(k: float, z: float, p: float) -> dict:
    """``k(s/z + 1)/(s/p + 1)`` as num/den in descending powers of s."""
    return {"num": [k / z, k], "den": [1.0 / p, 1.0]}


def _notch(wn: float, a: float, b: float) -> dict:
    """``(s² + 2aω_n s + ω_n²)/(s² + 2bω_n s + ω_n²)``."""
    return {"num": [1.0, 2 * a * wn, wn * wn], "den": [1.0, 2 * b * wn, wn * wn]}


THESIS = {
    # (3.20), ω0 = 4, notch 3.84/0.01/1 (§3.2.1)
    "az": dict(
        omega0=4.0,
        notch=(3.84, 0.01, 1.0),
        co=(10.0, 0.3, 4.3),
        prefilter={"num": [1.0], "den": [1 / 0.52, 1.0]},
    ),
    # (3.21), ω0 = 3.5, notch 4.5/0.05/2
    "el": dict(
        omega0=3.5,
        notch=(4.5, 0.05, 2.0),
        co=(14.0, 0.2, 4.3),
        prefilter={"num": [1 / 8, 1.0], "den": [1 / 0.54, 1.0]},
    ),
}


def design_files(axis: str) -> dict[str, dict]:
    """The hand-shaped ESO design (§3.2) and the legacy PID (3.17) as design-file objects."""
    t = THESIS[axis]
    wn, a, b = t["notch"]
    k, z, p = t["co"]
    thesis = {
        "format": "qftsynth-design/1",
        "problem": f"gbt_{axis}",
        "name": f"gbt_{axis}_thesis",
        "description": f"Hand-shaped ESO design of Ranka (2016) §3.2 for the {axis} axis: "
        f"omega0 = {t['omega0']}, b0 = 0.02 (our reading, docs/gbt-model.md), "
        f"notch F_o wn = {wn}, a = {a}, b = {b}, C_o = {k}(s/{z}+1)/(s/{p}+1), "
        "prefilter F of (3.20)/(3.21).",
        "controller": _lead(k, z, p),
        "prefilter": t["prefilter"],
        "eso": {"order": 2, "b0": 0.02, "omega0": t["omega0"], "feedforward": _notch(wn, a, b)},
        "parameters": {"omega0": t["omega0"], "wn": wn, "a": a, "b": b, "k": k, "z": z, "p": p},
    }
    pid = gbt.legacy_pid(axis)
    c = gbt.load_data()["controllers"]["legacy_pid"]
    legacy = {
        "format": "qftsynth-design/1",
        "problem": f"gbt_{axis}",
        "name": f"gbt_{axis}_legacy_pid",
        "description": "Legacy GBT position PID (3.17), backward Euler, Ts = 0.02 s: C(z) = Kp + "
        "Ki*Ts*z/(z-1) + Kd*N/(1 + N*Ts*z/(z-1)).",
        "controller": {
            "num": [float(x) for x in np.asarray(pid.num[0][0], float)],
            "den": [float(x) for x in np.asarray(pid.den[0][0], float)],
            "dt": float(pid.dt),
        },
        "parameters": {k2: float(v) for k2, v in c[axis].items()} | {"Ts": float(c["Ts"])},
    }
    return {f"gbt_{axis}_thesis": thesis, f"gbt_{axis}_legacy_pid": legacy}


def write_designs() -> None:
    import json

    for axis in gbt.AXES:
        for name, obj in design_files(axis).items():
            path = ROOT / "problems" / "designs" / f"{name}.json"
            path.write_text(json.dumps(obj, indent=2) + "\n", encoding="utf-8")
            print(f"wrote {path}")


if __name__ == "__main__":
    main()
