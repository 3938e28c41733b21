"""Figures of MIMO designs (:mod:`qftsynth.mimo.figures`) and their files from ``qftsynth mimo
check/synth --out``.

- one n×n grid of Bode magnitude panels per bounded map, S always; each panel's nominal (and
  member) curve is |m_ij| of the MIMO interconnection built independently in python-control
  (element realisations appended, ``control.feedback``), to 1e-6 relative;
- the specs' bounds are drawn on exactly the elements they bound, the checker's worst points
  on their curves;
- the loops of a sequential design on their Nichols charts (the SISO problems are kept);
- ``--out`` writes the PNGs (and lists them in ``--json``), bad input writes nothing.
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import control
import numpy as np
import pytest

from qftsynth.cli import main
from qftsynth.mimo import check_mimo, load_mimo, load_mimo_design
from qftsynth.mimo.check import _matrix_of, plant_sample
from qftsynth.mimo.design import mimo_design_from_dict
from qftsynth.mimo.figures import (
    bounded_maps,
    element_figures,
    map_responses,
    sensitivity_elements,
    sequential_nichols,
)
from qftsynth.mimo.sequential import SequentialResult

GBT = "problems/mimo/gbt-azel.toml"
GBT_DESIGN = "problems/mimo/designs/gbt-azel_synth.json"
THREE = "problems/mimo/three-loop-pi.toml"
# a design of three-loop-pi by `qftsynth mimo synth --method sequential` (order 3-2-1), which
# the MIMO checker passes; no design of it is bundled
THREE_DESIGN = {
    "format": "qftsynth-mimo-design/1",
    "problem": "three-loop-pi",
    "name": "three-loop-pi_sequential",
    "controller": {
        "diagonal": [
            {"num": [0.27602010258743154, 4.0146266406276885], "den": [1.0, 0.0]},
            {"num": [0.028498761672458146, 2.8498761672447324], "den": [1.0, 0.0]},
            {"num": [0.8987536912114109, 14.229042002731179], "den": [1.0, 0.0]},
        ]
    },
}
FREQS = (0.01, 0.3, 2.0, 11.0, 60.0)


def _three_design():
    return mimo_design_from_dict(THREE_DESIGN)


def _reference(problem, design, env, omega) -> dict[str, np.ndarray]:
    """S and T of one plant at ``omega`` by python-control alone: the n² element realisations
    appended and summed into the MIMO plant, the channels appended, ``feedback`` closed."""
    n = problem.size
    parts = []
    for row in _matrix_of(problem, env):
        for e in row:
            values = {k: env[k] for k in e.parameters}
            parts.append(
                e.state_space(values)
                if e.depends_on_s
                else control.ss([], [], [], [[float(e.evaluate(0.0, values).real)]])
            )
    into = np.zeros((n * n, n))
    out = np.zeros((n, n * n))
    for i in range(n):
        for j in range(n):
            into[i * n + j, j] = 1.0  # element (i, j) driven by input j ...
            out[i, i * n + j] = 1.0  # ... and summed into output i
    P = control.ss([], [], [], out) * control.append(*parts) * control.ss([], [], [], into)
    C = control.append(
        *[control.ss(control.tf(list(ch.num), list(ch.den))) for ch in design.channels]
    )
    eye = control.ss([], [], [], np.eye(n))
    systems = {"S": control.feedback(eye, P * C), "T": control.feedback(P * C, eye)}
    return {
        m: np.array([np.asarray(sys(1j * w)).reshape(n, n) for w in omega])
        for m, sys in systems.items()
    }


def _lines(ax, gid: str) -> list:
    return [line for line in ax.get_lines() if line.get_gid() == gid]


def _nominal_matches(fig, ref: np.ndarray, n: int) -> None:
    """Every panel's nominal curve at the grid points nearest FREQS against ``ref``."""
    for i in range(n):
        for j in range(n):
            (line,) = _lines(fig.axes[i * n + j], "nominal")
            x = np.asarray(line.get_xdata())
            idx = [int(np.argmin(np.abs(x - w))) for w in FREQS]
            assert np.allclose(x[idx], ref["omega"], rtol=0, atol=0)
            got = 10 ** (np.asarray(line.get_ydata())[idx] / 20)
            want = np.abs(ref["m"][:, i, j])
            assert np.all(np.abs(got - want) <= 1e-6 * want), (i, j, got, want)


def _grid_points(fig) -> np.ndarray:
    (line,) = _lines(fig.axes[0], "nominal")
    x = np.asarray(line.get_xdata())
    return x[[int(np.argmin(np.abs(x - w))) for w in FREQS]]


def test_gbt_azel_figures_one_per_bounded_map_nominal_from_python_control(root):
    problem = load_mimo(root / GBT)
    design = load_mimo_design(root / GBT_DESIGN)
    assert bounded_maps(problem) == ("S", "T")
    figs = element_figures(problem, design)
    assert list(figs) == ["S", "T"]
    env = plant_sample(problem)[1][0]
    w = _grid_points(figs["S"])
    ref = _reference(problem, design, env, w)
    for m, fig in figs.items():
        assert len(fig.axes) == problem.size**2
        _nominal_matches(fig, {"omega": w, "m": ref[m]}, problem.size)
    # |s_ij| <= 0.01 off the diagonal, |t_ii| <= 1.3 on it: the bound where it applies only
    for m, where in (("S", lambda i, j: i != j), ("T", lambda i, j: i == j)):
        for i in range(2):
            for j in range(2):
                bounds = _lines(figs[m].axes[2 * i + j], "bound")
                assert len(bounds) == (1 if where(i, j) else 0), (m, i, j)
                for b in bounds:
                    level = 20 * np.log10(0.01 if m == "S" else 1.3)
                    assert np.allclose(b.get_ydata(), level)
    # a model list: every member drawn (4), the nominal (azel_el60) black
    assert len(_lines(figs["S"].axes[0], "member")) == 3


def test_three_loop_pi_nine_panels_members_and_bands(root):
    problem = load_mimo(root / THREE)
    design = _three_design()
    r = map_responses(problem, design, max_plants=12)
    assert len(r.labels) == 12 and r.indices[0] == 0 and r.sample_size == 50
    fig = sensitivity_elements(problem, design, responses=r)
    assert len(fig.axes) == 9
    labels, envs = plant_sample(problem)
    w = _grid_points(fig)
    _nominal_matches(fig, {"omega": w, "m": _reference(problem, design, envs[0], w)["S"]}, 3)
    # a member curve too: the last one drawn is the last plant of the subset
    last = r.indices[-1]
    ref = _reference(problem, design, envs[last], w)["S"]
    for k in range(9):
        line = _lines(fig.axes[k], "member")[-1]
        x = np.asarray(line.get_xdata())
        idx = [int(np.argmin(np.abs(x - v))) for v in w]
        got = 10 ** (np.asarray(line.get_ydata())[idx] / 20)
        want = np.abs(ref[:, k // 3, k % 3])
        assert np.all(np.abs(got - want) <= 1e-6 * want)
    # diagonal: |s_ii| <= 2 everywhere and |s_ii| <= w_i·ω on [0.01, 1]; off-diagonal the
    # coupling bound on [0.01, 1] only
    for k in range(9):
        bounds = _lines(fig.axes[k], "bound")
        assert len(bounds) == (2 if k in (0, 4, 8) else 1)
        for b in bounds:
            x = np.asarray(b.get_xdata())
            if not np.allclose(b.get_ydata(), 20 * np.log10(2)):
                assert x.min() >= 0.01 and x.max() <= 1.0
    assert "(not bounded)" not in "".join(ax.get_title() for ax in fig.axes)


def test_worst_points_marked_on_their_curves(root):
    problem = load_mimo(root / THREE)
    design = _three_design()
    cert = check_mimo(problem, design, points=300, random=8, seed=3)
    r = map_responses(problem, design, certificate=cert, random=8, seed=3, max_plants=4)
    labels = plant_sample(problem, random=8, seed=3)[0]
    # the worst plants are drawn whatever the subset size
    assert {res.at_plant for res in cert.specs} <= set(r.labels)
    assert len(r.labels) >= 4 and set(r.labels) <= set(labels)
    fig = sensitivity_elements(problem, design, certificate=cert, responses=r)
    for res in cert.specs:
        i, j = res.element
        marks = _lines(fig.axes[3 * i + j], "worst")
        y = [
            float(m.get_ydata()[0])
            for m in marks
            if np.isclose(m.get_xdata()[0], res.at_omega, rtol=1e-12)
        ]
        assert y, res.label
        p = r.labels.index(res.at_plant)
        f = int(np.argmin(np.abs(r.omega - res.at_omega)))
        assert r.omega[f] == res.at_omega  # added to the grid
        curve = 20 * np.log10(abs(r.maps["S"][p, f, i, j]))
        assert min(abs(v - curve) for v in y) < 1e-6


def test_sequential_nichols_one_chart_per_loop_only_for_sequential_designs(root):
    """The loops' SISO problems kept by a sequential result are drawn by the SISO engine's
    Nichols chart; a joint or polished result has no loop charts.  (A stand-in result: the
    real synthesis is in the slow test below.)"""
    from qftsynth.design import load_design
    from qftsynth.problem import load_problem

    siso = load_problem(root / "problems/toolbox_ex1.toml")
    loop = SimpleNamespace(design=load_design(root / "problems/designs/toolbox_ex1_manual.json"))
    problem = load_mimo(root / THREE)
    design = _three_design()
    res = SequentialResult(
        design=design,
        certificate=None,
        loops=(loop, loop),
        order=(1, 0),
        elapsed=0.0,
        loop_problems=(siso, siso),
    )
    figs = sequential_nichols(problem, res)
    assert len(figs) == 2
    assert "loop 1 (channel 2)" in figs[0].axes[0].get_title()
    assert "loop 2 (channel 1)" in figs[1].axes[0].get_title()
    for method in ("joint", "sequential + joint polish"):
        other = SequentialResult(
            design=design,
            certificate=None,
            loops=(loop, loop),
            order=(1, 0),
            elapsed=0.0,
            loop_problems=(siso, siso),
            method=method,
        )
        assert sequential_nichols(problem, other) == []


def test_mimo_check_out_writes_the_figures(tmp_path, capsys, root):
    design = tmp_path / "d.json"
    design.write_text(json.dumps(THREE_DESIGN))
    out = tmp_path / "out"
    out.mkdir()
    (out / "mimo_SP.png").write_bytes(b"stale")  # a map no longer bounded: removed
    (out / "nichols_loop1.png").write_bytes(b"synth")  # a synthesis's chart: kept
    code = main(
        [
            "mimo",
            "check",
            str(root / THREE),
            str(design),
            "--out",
            str(out),
            "--points",
            "200",
            "--plants",
            "4",
        ]
    )
    text = capsys.readouterr().out
    assert code == 0, text
    assert f"wrote {out / 'mimo_S.png'}" in text
    assert (out / "mimo_S.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "certificate.json").exists()
    assert not (out / "mimo_SP.png").exists() and (out / "nichols_loop1.png").exists()
    # --json: one object, the figures listed, still written
    out2 = tmp_path / "out2"
    code = main(
        [
            "mimo",
            "check",
            str(root / THREE),
            str(design),
            "--out",
            str(out2),
            "--points",
            "200",
            "--plants",
            "4",
            "--json",
        ]
    )
    res = json.loads(capsys.readouterr().out)
    assert code == 0 and res["figures"] == [str(out2 / "mimo_S.png")]
    assert (out2 / "mimo_S.png").exists()


def test_mimo_check_out_gbt_writes_s_and_t(tmp_path, capsys, root):
    out = tmp_path / "out"
    code = main(
        [
            "mimo",
            "check",
            str(root / GBT),
            str(root / GBT_DESIGN),
            "--out",
            str(out),
            "--points",
            "300",
        ]
    )
    text = capsys.readouterr().out
    assert code == 1, text  # this design violates the coupling bound (docs/howto/gbt-coupled)
    for name in ("mimo_S.png", "mimo_T.png"):
        assert (out / name).stat().st_size > 10_000 and f"wrote {out / name}" in text


def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, root):
    bad = dict(THREE_DESIGN, controller={"diagonal": THREE_DESIGN["controller"]["diagonal"][:2]})
    design = tmp_path / "d.json"
    design.write_text(json.dumps(bad))
    out = tmp_path / "out"
    assert main(["mimo", "check", str(root / THREE), str(design), "--out", str(out)]) == 2
    assert main(["mimo", "synth", str(root / THREE), "--order", "1,1,2", "--out", str(out)]) == 2
    capsys.readouterr()
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["d.json"]  # no temporary folder left


@pytest.mark.slow
def test_mimo_synth_sequential_writes_element_and_loop_figures(tmp_path, capsys, root):
    """A real sequential synthesis (about 35 s of CPU): its result keeps each loop's SISO
    problem, and ``--out`` gets one Nichols chart per loop beside the element figure."""
    out = tmp_path / "out"
    code = main(
        [
            "mimo",
            "synth",
            str(root / THREE),
            "--method",
            "sequential",
            "--time-limit",
            "120",
            "--out",
            str(out),
            "--json",
        ]
    )
    summary = json.loads(capsys.readouterr().out)
    assert code == 0, summary
    names = ["mimo_S.png", "nichols_loop1.png", "nichols_loop2.png", "nichols_loop3.png"]
    assert summary["figures"] == [str(out / n) for n in names]
    for n in names:
        assert (out / n).read_bytes()[:4] == b"\x89PNG"
    assert (out / "design.json").exists() and (out / "certificate.json").exists()
