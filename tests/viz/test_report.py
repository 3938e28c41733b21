"""Reports: margins equal python-control's; HTML is self-contained; writes are atomic."""

import control
import numpy as np
import pytest

from qftsynth._io import OutputFolder
from qftsynth.viz.report import Report, loop_margins, render_report


def test_margins_match_python_control():
    s = control.tf("s")
    for L in (4 / (s * (s + 1) * (s + 2)), 20 * (s + 1) / (s * (s + 10) * (s / 50 + 1))):
        w = np.logspace(-3, 3, 40000)
        m = loop_margins(L(1j * w), w)
        gm, pm, _, wc = control.margin(L)
        assert m["phase_margin"] == pytest.approx(pm, abs=0.05)
        assert m["crossover"] == pytest.approx(wc, rel=1e-3)
        if np.isfinite(gm):
            assert m["gain_margin_db"] == pytest.approx(20 * np.log10(gm), abs=0.01)


def test_html_is_self_contained(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from qftsynth._io import save_figure

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    save_figure(fig, tmp_path / "f.png")
    render_report(
        Report(
            "t",
            (
                (
                    "S",
                    [
                        ("p", "text <b>"),
                        ("table", ["a", "b"], [["1", "|T| <= 1.3"]]),
                        ("fig", "f.png", "cap"),
                    ],
                ),
            ),
        ),
        tmp_path,
    )
    html = (tmp_path / "report.html").read_text()
    assert "data:image/png;base64," in html and "src='f.png'" not in html
    assert "http://" not in html and "https://" not in html
    assert "text &lt;b&gt;" in html
    md = (tmp_path / "report.md").read_text()
    assert "![cap](f.png)" in md
    # a spec label with bars stays one cell: two columns, two cells in the row
    assert "| 1 | \\|T\\| <= 1.3 |" in md


def test_output_folder_is_atomic(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(RuntimeError), OutputFolder(out) as tmp:
        (tmp / "a.txt").write_text("partial")
        raise RuntimeError("interrupted")
    assert not out.exists()
    assert not any(p.name.startswith(".out.") for p in tmp_path.iterdir())
    with OutputFolder(out) as tmp:
        (tmp / "a.txt").write_text("whole")
    assert (out / "a.txt").read_text() == "whole"


def test_esc_commands_write_a_report(tmp_path, problems):
    from qftsynth.cli import main
    from qftsynth.starter import starter_text

    scen = tmp_path / "esc.toml"
    scen.write_text(starter_text("esc"))
    out = tmp_path / "esc"
    assert main(["esc", "simulate", str(scen), "--out", str(out), "--json"]) == 0
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and (out / "report.md").exists()


def test_step_horizon_without_tracking_bounds_follows_the_nominal_loop(problems):
    """Without tracking bounds the step figure spans three settling times of the nominal
    closed loop (toolbox_ex1: well under a second), not 20 / (lowest design frequency)."""
    import control

    from qftsynth.design import load_design
    from qftsynth.problem import load_problem
    from qftsynth.viz.report import step_responses

    p = load_problem(problems / "toolbox_ex1.toml")
    d = load_design(problems / "designs" / "toolbox_ex1_manual.json")
    t, Y, env = step_responses(p, d)
    m = p.plant.rational_models()[p.plant.nominal_index]
    cl = control.feedback(control.tf(m.num, m.den) * d.controller.to_control(), 1)
    assert env is None
    assert t[-1] == pytest.approx(3 * control.step_info(cl)["SettlingTime"], rel=1e-6)
    assert t[-1] < 20 / min(p.design_frequencies)
