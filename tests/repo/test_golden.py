"""Golden designs: the cheapest bundled problems re-synthesised, byte for byte the stored file.

``problems/designs/<stem>_synth.json`` is the golden output of ``qftsynth.synthesize`` on
``problems/<stem>.toml`` (``python benchmarks/golden.py --write`` writes them).  A change of
the synthesis, the checker or the design writer that moves any number of a design shows here
as a failure; when the change is intended, regenerate the files and commit them with it
(docs/getting-started/installation.md, "Golden designs").

Only the problems whose synthesis takes a few seconds run here (:data:`CHEAP`); the whole set
is ``python benchmarks/golden.py --check``.  The tests share nothing with
``tests/test_bundled_designs.py``, which asks that every stored design pass today's checker.

Byte equality holds on one machine with one set of library versions.  Another CPU (its SIMD
paths in OpenBLAS), a different number of BLAS threads or other numpy, scipy, clarabel or IPOPT
versions can move the last bits of a solver's answer, and the exchange loop can then take
another path to another certified design.  A failure on another machine is therefore first a
question — run ``python benchmarks/golden.py --check`` and ``tests/test_bundled_designs.py``
there — before it is a regression; the bytes are compared anyway, since that is what a golden
test is for.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: the problems whose synthesis is short (``benchmarks/golden.py`` measures all of them)
CHEAP = ("toolbox_ex2", "toolbox_ex1_sampled", "gbt_az_sampled")
#: the one re-synthesised through the command line, as a user runs it
CLI_STEM = "toolbox_ex2"


def _golden():
    spec = importlib.util.spec_from_file_location("golden_bench", ROOT / "benchmarks" / "golden.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_cheap_problems_have_stored_designs() -> None:
    golden = _golden()
    assert set(CHEAP) <= set(golden.stems())
    # a kept design is not today's synthesis: it cannot be a golden file
    assert not set(CHEAP) & set(golden.KEPT)


@pytest.mark.slow
@pytest.mark.parametrize("stem", [s for s in CHEAP if s != CLI_STEM])
def test_resynthesis_is_byte_identical(stem: str) -> None:
    golden = _golden()
    data, _, _ = golden.golden_bytes(stem)
    stored = golden.stored_path(stem).read_bytes()
    assert data == stored, (
        f"{stem}: a fresh synthesis differs from {golden.stored_path(stem).name}; if the change "
        "is intended, run python benchmarks/golden.py --write and commit the designs"
    )


@pytest.mark.slow
def test_command_line_rerun_writes_the_stored_bytes(tmp_path) -> None:
    """``qftsynth synth problems/toolbox_ex2.toml --out DIR`` — the problem's own time limit,
    which does not bind, and the seed of the file — writes ``design.json`` byte for byte the
    golden file: a rerun of the command, today or on another day, gives the same file."""
    from qftsynth.cli import main

    golden = _golden()
    out = tmp_path / "out"
    assert main(["synth", str(ROOT / "problems" / f"{CLI_STEM}.toml"), "--out", str(out)]) == 0
    assert (out / "design.json").read_bytes() == golden.stored_path(CLI_STEM).read_bytes()
