"""Property: whenever synthesis says feasible, an independent denser re-check passes."""

import pytest

from qftsynth.check import check_design
from qftsynth.errors import InfeasibleError, SolverError
from qftsynth.randomproblems import random_problem
from qftsynth.synth import synthesize


@pytest.mark.slow
def test_feasible_claims_survive_a_fresh_denser_check():
    feasible = 0
    for seed in range(4):
        problem = random_problem(seed)
        try:
            # a random problem may have no certified design: 25 s is several times what the
            # feasible ones need, and a not-found answer exercises nothing here
            design = synthesize(problem, time_limit=25)
        except (InfeasibleError, SolverError):
            continue
        assert design.status == "feasible"
        feasible += 1
        cert = check_design(problem, design, seed=10_000 + seed, plants=4000,
                            points=2 * problem.check.points)
        assert cert.passed, cert.to_json()
    assert feasible >= 2   # the property was exercised, not skipped
