"""Property: whenever synthesis says feasible, an independent denser re-check passes."""

import pytest

from qftsynth.check import check_design
from qftsynth.errors import InfeasibleError, SolverError
from qftsynth.randomproblems import random_problem

synth = pytest.importorskip("qftsynth.synth")


@pytest.mark.parametrize("seed", range(4))
def test_feasible_claims_survive_a_fresh_denser_check(seed):
    problem = random_problem(seed)
    try:
        design = synth.synthesize(problem)
    except (InfeasibleError, SolverError):
        return
    if design.status != "feasible":
        return
    cert = check_design(problem, design, seed=10_000 + seed, plants=4000,
                        points=2 * problem.check.points)
    assert cert.passed, cert.to_json()
