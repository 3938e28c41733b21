"""The test tree mirrors the package: every folder of ``tests/`` (but ``repo/``, the repository's
own tests) is a subpackage of ``qftsynth``, and test file names are unique across folders (pytest
imports each file by its name, so two ``test_check.py`` would collide)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TESTS = ROOT / "tests"


def _test_dirs() -> list[Path]:
    return sorted(
        p
        for p in TESTS.rglob("*")
        if p.is_dir() and p.name != "__pycache__" and any(p.glob("*.py"))
    )


def test_every_test_folder_is_a_subpackage() -> None:
    strays = [
        str(d.relative_to(TESTS))
        for d in _test_dirs()
        if d.relative_to(TESTS).parts[0] != "repo"
        and not (ROOT / "qftsynth" / d.relative_to(TESTS) / "__init__.py").is_file()
    ]
    assert not strays, f"test folders with no package of that name under qftsynth/: {strays}"


def test_test_file_names_are_unique() -> None:
    names = Counter(p.name for p in TESTS.rglob("test_*.py"))
    assert not [n for n, k in names.items() if k > 1]
