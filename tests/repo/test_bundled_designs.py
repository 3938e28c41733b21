"""Every synthesised design bundled in ``problems/designs`` passes today's checker on its problem.

A design file carries the certificate of the checker that certified it; when the checker grows
stricter (a band's end checked exactly, a new stability test) a stored design can stop passing
while its file still says ``pass`` — this test makes that a failure instead of a stale file."""

from __future__ import annotations

from pathlib import Path

import pytest

from qftsynth import check_design, load_design, load_problem

ROOT = Path(__file__).resolve().parents[2]
SYNTHESISED = sorted((ROOT / "problems" / "designs").glob("*_synth.json"))


@pytest.mark.slow
@pytest.mark.parametrize("path", SYNTHESISED, ids=lambda p: p.stem)
def test_bundled_synthesised_design_passes_the_checker(path: Path) -> None:
    problem = load_problem(ROOT / "problems" / f"{path.stem[: -len('_synth')]}.toml")
    cert = check_design(problem, load_design(path))
    failed = [r.name for r in cert.specs if r.applicable and not r.met]
    assert cert.status == "pass", f"{path.name}: {failed or 'closed-loop stability'}"


def test_every_synthesised_design_has_its_problem() -> None:
    assert SYNTHESISED
    for path in SYNTHESISED:
        assert (ROOT / "problems" / f"{path.stem[: -len('_synth')]}.toml").is_file(), path.name
