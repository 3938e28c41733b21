"""The published battery: every problem written from the literature collection re-checks its
published design and lands on the collection's own evaluation.

Each row is a problem of ``problems/literature/`` with the worst excess (dB) of its specs, in
file order, as the collection's independent evaluation states it (its "Independent
evaluation" section; ``None`` where the collection gives no figure — a spec the format can only
approximate, or one the collection did not evaluate), and the verdict of the published design
on every spec the collection evaluated.  The checker must agree within 0.05 dB, so the files
cannot drift from their source, nor the checker from an independent evaluation.
"""

from pathlib import Path

import pytest

from qftsynth.cascade import check_cascade, load_cascade
from qftsynth.cascade.check import load_cascade_design
from qftsynth.check import check_design
from qftsynth.design import load_design
from qftsynth.problem import load_problem

LITERATURE = Path(__file__).resolve().parents[1] / "problems" / "literature"
AGREE_DB = 0.05

# id -> (worst excess per spec in file order, published design meets those specs)
COLLECTION = {
    "odeh-cartpole-pendulum-angle": ((-0.10, -0.64), True),
    "oqsyn-basic-siso-2dof": ((0.33, None), False),
    "oqsyn-digital-sampled-data": ((-0.41, None), True),
    "raoc-multiplicative-weight-p-control": ((-0.021,), True),
    "rct-hinf-unstable-multiplicative-ks": ((None, -1.43, -2.83, None), True),
    "rct-simultaneous-stabilization-unstable-list": ((4.30, 3.95), False),
    "sp-ex7-9-nmp-pi-multiplicative": ((-0.004,), True),
    "tbx-ex11-active-vibration-isolation": ((4.71, 1.29), False),
}
# the cascade: inner |T2|, outer |T|, outer |S| <= |W2| (the input-disturbance spec the
# format cannot state is left out of the file)
CASCADE = {"tbx-ex8-cascade-outer-inner": (((-0.36,), (-0.01, -0.13)), True)}


def test_every_literature_problem_has_a_row():
    written = {p.stem for p in LITERATURE.glob("*.toml")}
    assert written == set(COLLECTION) | set(CASCADE)


def _agree(results, expected) -> bool:
    """Whether the specs with a figure meet it within AGREE_DB; returns their verdict."""
    assert len(results) == len(expected)
    met = True
    for r, e in zip(results, expected):
        if e is None:
            continue
        assert r.worst_excess_db == pytest.approx(e, abs=AGREE_DB), r.name
        met &= r.met
    return met


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(COLLECTION))
def test_published_design_lands_on_the_collection_evaluation(name):
    problem = load_problem(LITERATURE / f"{name}.toml")
    design = load_design(LITERATURE / "designs" / f"{name}_published.json")
    cert = check_design(problem, design)
    figures, verdict = COLLECTION[name]
    assert cert.stable
    assert _agree(cert.specs, figures) is verdict


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CASCADE))
def test_published_cascade_lands_on_the_collection_evaluation(name):
    problem = load_cascade(LITERATURE / f"{name}.toml")
    design = load_cascade_design(LITERATURE / "designs" / f"{name}_published.json")
    cert = check_cascade(problem, design)
    (inner, outer), verdict = CASCADE[name]
    assert cert.system.stable
    assert (_agree(cert.inner.specs, inner) and _agree(cert.outer.specs, outer)) is verdict
    assert cert.passed is verdict
