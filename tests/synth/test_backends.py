"""The built-in backends are objects of the ``Backend`` protocol, built from their names."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from qftsynth.parsing import BACKENDS
from qftsynth.problem import load_problem
from qftsynth.structures import Structure
from qftsynth.synth.backends import ConvexBackend, NlpBackend, polishes, stage_backend
from qftsynth.synth.exchange import Exchange

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def ex2():
    return load_problem(ROOT / "problems" / "toolbox_ex2.toml")


def test_every_builtin_name_gives_a_backend_with_that_name(ex2):
    for name in BACKENDS:
        backend = stage_backend(name, ex2)
        assert backend.name == name
        assert isinstance(backend, NlpBackend if name == "nlp" else ConvexBackend)


def test_only_auto_polishes_and_only_a_structure_not_affine_in_its_coefficients(ex2):
    # toolbox_ex2's stated structure is affine in its coefficients: the cone steps move every
    # parameter. A product of two leads is bilinear: two parameters sit on the outer grid and
    # only the NLP polish moves them
    assert not polishes("auto", ex2)
    leads = Structure.parse(
        "k*(s/z1+1)*(s/z2+1)/((s/p1+1)*(s/p2+1))",
        {"k": [0.1, 1e4], "z1": [0.1, 100], "z2": [0.1, 100], "p1": [1, 1e3], "p2": [1, 1e3]},
    )
    two_leads = replace(ex2, controller=leads)
    assert polishes("auto", two_leads)
    assert stage_backend("auto", two_leads).polish
    assert not stage_backend("convex", two_leads).polish
    assert not stage_backend("cvxpy", two_leads).polish


def test_a_backend_object_is_used_as_it_is_and_a_bad_name_is_refused(ex2):
    mine = NlpBackend(convex_start=False)
    assert stage_backend(mine, ex2) is mine
    with pytest.raises(ValueError, match="unknown backend"):
        stage_backend("simplex", ex2)


def test_the_exchange_calls_the_backend_its_name_gives(ex2):
    run = Exchange.begin(ex2, backend="nlp", budget=10, nlp_convex_start=False)
    assert run.stage_backend == NlpBackend(convex_start=False)
