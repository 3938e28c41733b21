"""Every declared runtime dependency is imported by the package (none is dead weight).

cvxpy was once declared although no module imported it, and was removed; it is back as the
modelling layer of the ``cvxpy`` backend (:mod:`qftsynth.synth.cvxpy_backend`, issue 30) while
the default convex backend still assembles its cone program directly for clarabel.  This test
fails when a dependency is declared but unused, so a wheel install does not pull in heavy
packages for nothing.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# distribution name -> import name, for distributions whose names differ (none today)
IMPORT_NAME: dict[str, str] = {}


def _declared() -> list[str]:
    data = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    return [re.split(r"[<>=!~\[ ;]", d, maxsplit=1)[0] for d in data["project"]["dependencies"]]


def test_every_runtime_dependency_is_imported_by_the_package():
    source = "\n".join(p.read_text(encoding="utf-8") for p in (ROOT / "qftsynth").rglob("*.py"))
    unused = []
    for dist in _declared():
        mod = IMPORT_NAME.get(dist, dist).replace("-", "_")
        if not re.search(rf"^\s*(import|from)\s+{re.escape(mod)}\b", source, flags=re.MULTILINE):
            unused.append(dist)
    assert not unused, f"declared but never imported: {unused}"


def test_cvxpy_is_declared_and_imported_by_its_backend():
    assert "cvxpy" in _declared()
    source = (ROOT / "qftsynth" / "synth" / "cvxpy_backend.py").read_text(encoding="utf-8")
    assert re.search(r"^\s*import cvxpy as cp\b", source, flags=re.MULTILINE)


def test_the_default_convex_path_does_not_import_cvxpy():
    # the direct clarabel path stays the default: cvxpy is imported only by the cvxpy backend
    # and the conic-solver check, never by the default convex step
    source = (ROOT / "qftsynth" / "synth" / "convex.py").read_text(encoding="utf-8")
    assert "cvxpy" not in re.sub(r'"""[\s\S]*?"""|#.*', "", source)
