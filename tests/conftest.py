"""Shared fixtures: paths of the repository's problems and designs, and the exit-2 check of a
malformed problem file through the CLI."""

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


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
