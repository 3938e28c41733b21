"""Every ``examples/*.py`` runs headless, quickly, and writes its figures where it is told.

Each script is run as a user would run it — a subprocess, ``python examples/NAME.py OUTDIR`` —
from an empty working folder, with ``QFTSYNTH_QUICK=1`` (the examples' small-settings switch)
and the non-interactive ``Agg`` backend.  The scripts assert their own meaningful results; this
test asserts they exit 0 and wrote at least one figure into OUTDIR.  Examples are collected by
glob, so a new script is tested as soon as it lands.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
FIGURES = ("*.png", "*.svg", "*.pdf")


@pytest.mark.slow
@pytest.mark.parametrize("script", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs_headless(script, tmp_path):
    out = tmp_path / "out"
    work = tmp_path / "cwd"
    work.mkdir()
    env = dict(os.environ, QFTSYNTH_QUICK="1", MPLBACKEND="Agg")
    env.pop("DISPLAY", None)  # headless means no display, even on a desktop
    proc = subprocess.run(
        [sys.executable, str(script), str(out)],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, (
        f"{script.name} exited {proc.returncode}\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
    )
    figures = [f for pattern in FIGURES for f in out.rglob(pattern)]
    assert figures, f"{script.name} wrote no figure into {out}"
    assert all(f.stat().st_size > 1000 for f in figures), "an empty figure"
    # output goes where it was asked, not into the working folder
    assert not any(work.iterdir()), sorted(p.name for p in work.iterdir())
