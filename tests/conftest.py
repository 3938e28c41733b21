"""Shared fixtures: paths of the repository's problems and designs, and the exit-2 check of a
malformed problem file through the CLI; the ``serial`` mark of the timed tests in files whose
owners mark them elsewhere."""

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# tests to run alone, in a file whose owner marks its tests elsewhere: marked ``serial`` here so
# that the README's command runs them alone, never beside the other worker of ``-n 2`` — those
# that time themselves (a latency measured while another synthesis shares the cores is not the
# latency asserted) and the browser tests (Chromium's processes beside the server's)
TIMED = {
    "tests/shape/test_shape.py::test_loop_changes_when_a_zero_changes",  # median < 20 ms
    # 100 ms
    "tests/shape/test_shape.py::test_browser_redraw_latency_and_prefilter_view_toolbox_ex2",
}
#: fixtures whose tests run alone: every test that drives the headless browser (by fixture,
#: not by name, so that a new browser test is serial without being listed)
SERIAL_FIXTURES = {"browser"}


# module-scoped fixtures that take seconds (setup times of a loaded 2-core run): the tests of a
# file that use one are put in one xdist group, so that under ``-n 2 --dist loadgroup`` the
# fixture is computed by one worker only instead of by both
SHARED = {
    "tests/synth/test_cvxpy_backend.py": "plain",  # two syntheses of ex1, 42 s
    "tests/mimo/test_mimo.py": "ex15_cert",  # the MIMO check of ex15, 14 s
    "tests/modeling/test_modeling_identification.py": "az_result",  # an identification run, 12 s
    "tests/test_compare.py": "result",  # a compare with simulations, 12 s
    "tests/synth/test_planted_tracking.py": "planted",  # planted problems, 10 s
    "tests/synth/test_eso_synth.py": "starter_design",  # an ESO synthesis, 6 s
    "tests/synth/test_synth.py": "ex1_design",  # a synthesis of ex1, 3 s
    "tests/test_interop.py": "ex1_design",  # a synthesis of ex1, 3 s
    "tests/repo/test_import_graph.py": "graph",  # the parsed package, 10 s
}


@pytest.hookimpl(tryfirst=True)  # before ``-m`` selects by mark
def pytest_collection_modifyitems(config, items):
    for item in items:
        path = item.nodeid.split("::")[0]
        fixtures = getattr(item, "fixturenames", ())
        if item.nodeid.split("[")[0] in TIMED or SERIAL_FIXTURES & set(fixtures):
            item.add_marker(pytest.mark.serial)
        shared = SHARED.get(path)
        if shared in fixtures:
            item.add_marker(pytest.mark.xdist_group(f"{path}::{shared}"))
    # the files with slow tests first, each file's tests together and in their order: one run
    # of both tiers on two workers (the README's command) then starts the long syntheses early
    # and ends on short tests that fill both workers, instead of one worker finishing a
    # synthesis alone; a file stays contiguous so that its module fixtures are built once
    slow_files = {it.nodeid.split("::")[0] for it in items if it.get_closest_marker("slow")}
    order = {id(it): k for k, it in enumerate(items)}
    items.sort(key=lambda it: (it.nodeid.split("::")[0] not in slow_files, order[id(it)]))


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def problems() -> Path:
    return ROOT / "problems"


@pytest.fixture
def check_exits_2(tmp_path, capsys):
    """``run(text, design)``: ``qftsynth check`` of the problem ``text`` with the design
    ``design`` (a JSON object) exits 2 with one line on stderr, no traceback and nothing
    written; returns the problem's path and that line for the caller's own assertions."""
    from qftsynth.cli import main

    def run(text: str, design: dict) -> tuple[Path, str]:
        prob = tmp_path / "p.toml"
        prob.write_text(text)
        des = tmp_path / "d.json"
        des.write_text(json.dumps(design))
        out = tmp_path / "out"
        code = main(["check", str(prob), str(des), "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 2, err
        assert "Traceback" not in err
        assert len(err.strip().splitlines()) == 1, err
        assert not out.exists()
        return prob, err

    return run
