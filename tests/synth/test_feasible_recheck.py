"""Property: whenever synthesis says feasible, an independent denser re-check passes."""

import pytest

from qftsynth.check import check_design
from qftsynth.errors import InfeasibleError, SolverError
from qftsynth.randomproblems import random_problem
from qftsynth.synth import synthesize


@pytest.mark.slow
def test_feasible_claims_survive_a_fresh_denser_check():
    feasible = 0
    # random problems of these seeds have certified designs (seeds 0, 1, 5 end not_found
    # after the whole budget, which exercises nothing here); 25 s is twice what they need
    for seed in (2, 4, 6):
        problem = random_problem(seed)
        try:
            design = synthesize(problem, time_limit=25)
        except (InfeasibleError, SolverError):
            continue
        assert design.status == "feasible"
        feasible += 1
        cert = check_design(
            problem, design, seed=10_000 + seed, plants=4000, points=2 * problem.check.points
        )
        assert cert.passed, cert.to_json()
    assert feasible >= 2  # the property was exercised, not skipped
