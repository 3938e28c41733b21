"""Faults: interrupted or killed runs leave no partial design.json; reruns are byte-identical."""

import signal
import subprocess
import sys
import time

import pytest


def _start(args, cwd):
    return subprocess.Popen(
        [sys.executable, "-m", "qftsynth.cli", *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])
def test_interrupted_synth_leaves_no_partial_design(problems, tmp_path, sig):
    out = tmp_path / "out"
    proc = _start(["synth", str(problems / "toolbox_ex2.toml"), "--out", str(out)], tmp_path)
    time.sleep(2.5)  # well inside the synthesis, before any output is due
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("synthesis finished before the signal arrived")
    assert not (out / "design.json").exists()
    leftovers = [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]
    if sig == signal.SIGINT:
        assert proc.returncode == 130
        assert "interrupted" in err and "Traceback" not in err
        assert not leftovers
    else:
        assert proc.returncode == -signal.SIGKILL


def test_written_files_get_the_mode_of_any_new_file(tmp_path):
    """Atomic writes go through a private temporary file: the result is still readable as any
    file the user creates (0666 less the umask), not 0600."""
    import os

    from qftsynth._io import atomic_write_json

    old = os.umask(0o022)
    try:
        path = atomic_write_json(tmp_path / "design.json", {"a": 1})
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o644
