"""The cvxpy backend (issue 30): the same convex stage posed with cvxpy, user convex terms.

The synthesis runs share one module fixture (toolbox example 1: the direct path and the cvxpy
backend with CLARABEL, ~5 s each); the input errors are raised before any work.
"""

from __future__ import annotations

import threading
from pathlib import Path

import cvxpy as cp  # a declared dependency: its absence is a failure, not a skip
import numpy as np
import pytest

import qftsynth
from qftsynth.cli.main import main
from qftsynth.errors import InputError, NotFoundError
from qftsynth.parallel import Executor
from qftsynth.problem import SolverOptions
from qftsynth.synth import cvxpy_backend as cv
from qftsynth.synth import run_synthesis

ROOT = Path(__file__).resolve().parents[2]
EX1 = ROOT / "problems" / "toolbox_ex1.toml"


def _dc_gain(design) -> float:
    return float(design.controller.num[-1] / design.controller.den[-1])


@pytest.fixture(scope="module")
def ex1():
    return qftsynth.load_problem(EX1)


@pytest.fixture(scope="module")
def plain(ex1):
    """The direct path and the cvxpy backend (CLARABEL) on toolbox example 1."""
    return (
        run_synthesis(ex1, backend="convex", time_limit=60),
        run_synthesis(ex1, backend="cvxpy", time_limit=60),
    )


def test_cvxpy_clarabel_matches_the_direct_path_on_toolbox_ex1(plain):
    direct, modelled = plain
    assert direct.design.status == modelled.design.status == "feasible"
    assert modelled.certificate.passed
    assert modelled.backend == "cvxpy/CLARABEL"
    assert abs(modelled.hf_gain_db - direct.hf_gain_db) < 0.05


def test_a_dc_gain_floor_takes_effect(ex1, plain):
    _, base = plain
    floor = 2.5 * _dc_gain(base.design)
    res = run_synthesis(ex1, extra=lambda c: cv.dc_gain_at_least(c, floor), time_limit=60)
    assert res.backend == "cvxpy/CLARABEL"  # switched from auto because of extra
    assert res.certificate.passed
    assert _dc_gain(res.design) >= floor * (1 - 1e-6) > _dc_gain(base.design)
    # the floor costs HF gain: the plain design was the cheapest
    assert res.hf_gain_db > base.hf_gain_db


def test_a_non_dcp_term_is_an_input_error_naming_extra(ex1):
    with pytest.raises(InputError) as err:
        run_synthesis(ex1, extra=lambda c: [cp.square(c.num[1]) >= 2.0], time_limit=5)
    assert err.value.key == "extra" and "DCP" in err.value.reason
    with pytest.raises(InputError, match="objective term is not a convex"):
        run_synthesis(ex1, extra=lambda c: cp.sqrt(c.num[0]), time_limit=5)


def test_extra_needs_the_cvxpy_backend(ex1):
    with pytest.raises(InputError) as err:
        run_synthesis(ex1, backend="convex", extra=lambda c: cv.dc_gain_equal(c, 100.0))
    assert err.value.key == "extra"


def test_extra_that_cannot_travel_to_workers_is_refused(ex1):
    lock = threading.Lock()

    def terms(c):
        with lock:
            return cv.dc_gain_at_least(c, 1.0)

    with pytest.raises(InputError, match="parallel workers") as err:
        run_synthesis(ex1, extra=terms, executor=Executor(workers=2), time_limit=5)
    assert err.value.key == "extra"


def _problem_file(tmp_path, conic: str) -> Path:
    text = EX1.read_text(encoding="utf-8")
    path = tmp_path / "p.toml"
    path.write_text(text + f'\n[solver]\nbackend = "cvxpy"\nconic = "{conic}"\n', encoding="utf-8")
    return path


def test_an_unknown_solver_exits_2_naming_the_key(tmp_path, capsys):
    path = _problem_file(tmp_path, "NO_SUCH_SOLVER")
    assert main(["synth", str(path), "--time-limit", "5"]) == 2
    assert f"{path}: solver.conic: unknown cvxpy solver" in capsys.readouterr().err


def test_a_solver_that_is_not_installed_exits_2(tmp_path, capsys):
    from cvxpy.reductions.solvers.defines import SOLVER_MAP_CONIC

    missing = sorted(set(SOLVER_MAP_CONIC) - set(cp.installed_solvers()))
    if not missing:
        pytest.skip("every conic solver cvxpy knows is installed")
    path = _problem_file(tmp_path, missing[0])
    assert main(["synth", str(path), "--time-limit", "5"]) == 2
    assert "solver.conic: cvxpy solver" in capsys.readouterr().err


def test_a_solver_without_cones_and_a_bad_cli_solver_exit_2(tmp_path, capsys):
    assert main(["synth", str(EX1), "--backend", "cvxpy", "--conic", "BOGUS"]) == 2
    # named as typed: the problem file has no such key (new user's trial)
    err = capsys.readouterr().err
    assert "--conic: unknown cvxpy solver 'BOGUS'" in err and "solver.conic" not in err
    assert main(["synth", str(EX1), "--backend", "convex", "--conic", "SCS"]) == 2
    assert "--conic applies to the cvxpy backend" in capsys.readouterr().err
    with pytest.raises(InputError) as err:
        SolverOptions(backend="cvxpy", conic="OSQP")  # a QP solver: no cones
    assert err.value.key == "solver.conic"
    assert SolverOptions(backend="cvxpy", conic="scs").conic == "SCS"


def test_contradictory_terms_are_not_found_with_the_solver_status(ex1):
    with pytest.raises(NotFoundError) as err:
        run_synthesis(ex1, extra=lambda c: [c.num[-1] >= 1.0, c.num[-1] <= -1.0], time_limit=8)
    text = str(err.value)
    assert "extra convex terms" in text and "CLARABEL: infeasible" in text


def _upper_rows(R: int):
    """Upper rows ``|X/Y| <= 2`` on three frequencies."""
    from qftsynth.synth.formulation import Rows

    return Rows(
        freq=np.arange(R) % 3,
        nx=np.ones(R, complex),
        ny=np.zeros(R, complex),
        dx=np.zeros(R, complex),
        dy=np.ones(R, complex),
        bound=np.full(R, 2.0),
        lower=np.zeros(R, bool),
        spec=np.zeros(R, np.int32),
        plant=np.arange(R, dtype=np.int32),
    )


def test_solver_statuses_map_onto_steps(monkeypatch):
    rng = np.random.default_rng(0)
    rows = _upper_rows(6)
    X = rng.normal(size=3) + 1j * rng.normal(size=3)
    Y = rng.normal(size=3) + 1j * rng.normal(size=3)
    dX = rng.normal(size=(2, 3)) + 1j * rng.normal(size=(2, 3))
    dY = rng.normal(size=(2, 3)) + 1j * rng.normal(size=(2, 3))
    args = dict(phase=1, gradient=None, num=None, den=None, dnum=None, dden=None, terms=None)
    box = (-np.ones(2), np.ones(2))
    # a solver stopped short gives no step: CLARABEL at its iteration limit, SCS capped
    monkeypatch.setitem(cv.SOLVER_OPTIONS, "CLARABEL", {"max_iter": 1})
    monkeypatch.setitem(cv.SOLVER_OPTIONS, "SCS", {"max_iters": 2})
    assert (
        cv.CvxpyStep("CLARABEL").solve(rows, X, Y, dX, dY, *box, **args) == "CLARABEL: user_limit"
    )
    assert cv.CvxpyStep("SCS").solve(rows, X, Y, dX, dY, *box, **args) == "SCS: optimal_inaccurate"
    monkeypatch.delitem(cv.SOLVER_OPTIONS, "CLARABEL")
    good = cv.CvxpyStep("CLARABEL").solve(rows, X, Y, dX, dY, *box, **args)
    assert not isinstance(good, str)
    # an interior-point solver's optimal_inaccurate is a candidate (scp re-evaluates it
    # exactly, as the direct path does clarabel's AlmostSolved); SCS's is not
    solve = cp.Problem.solve

    def inaccurate(self, *a, **k):
        out = solve(self, *a, **k)
        self._status = cp.OPTIMAL_INACCURATE
        return out

    monkeypatch.setattr(cp.Problem, "solve", inaccurate)
    assert isinstance(cv.CvxpyStep("CLARABEL").solve(rows, X, Y, dX, dY, *box, **args), tuple)
    monkeypatch.delitem(cv.SOLVER_OPTIONS, "SCS")
    assert cv.CvxpyStep("SCS").solve(rows, X, Y, dX, dY, *box, **args) == "SCS: optimal_inaccurate"
    monkeypatch.setattr(cp.Problem, "solve", solve)
    # the user's terms enter the step through the coefficient variables: contradictory ones
    # make it infeasible, a failed step
    num, den = np.array([1.0, 2.0]), np.array([1.0, 3.0])
    step = cv.CvxpyStep("CLARABEL", extra=lambda c: [c.num[-1] >= 1.0, c.num[-1] <= -1.0])
    terms = step.terms_at(num, den)
    linked = dict(args, num=num, den=den, dnum=np.eye(2), dden=np.zeros((2, 2)), terms=terms)
    assert (
        step.solve(rows, X, Y, dX, dY, -np.ones(2), np.ones(2), **linked) == "CLARABEL: infeasible"
    )
    # a floor on num[-1] = 2 + δ_1 moves the step: δ_1 >= 0.5
    floor = cv.CvxpyStep("CLARABEL", extra=lambda c: c.num[-1] >= 2.5)
    linked["terms"] = floor.terms_at(num, den)
    d, _ = floor.solve(rows, X, Y, dX, dY, -np.ones(2), np.ones(2), **linked)
    assert d[1] >= 0.5 - 1e-7
    # and the direct path poses the same program: the same step
    from qftsynth.synth.convex import solve_cone_step

    direct = solve_cone_step(rows, X, Y, dX, dY, -np.ones(2), np.ones(2), phase=1)
    assert np.allclose(good[0], direct[0], atol=1e-5) and abs(good[1] - direct[1]) < 1e-5


def test_magnitude_bound_is_an_inner_cone_and_l1_is_its_value():
    num, den = np.array([2.0, 3.0]), np.array([1.0, 4.0])
    c = cv.Coefficients(cp.Variable(2), cp.Variable(2), num, den)
    w = np.array([0.5, 3.0, 20.0])
    mag = np.abs(np.polyval(num, 1j * w) / np.polyval(den, 1j * w))
    posed = cv._Posed(c, cv.magnitude_at_most(c, w, mag * 1.01), 1e-9)
    assert posed.violation(num, den) <= 1e-12  # at the reference: the cone is exact
    tight = cv._Posed(c, cv.magnitude_at_most(c, w, mag * 0.99), 1e-9)
    assert tight.violation(num, den) > 0
    # away from the reference a point that meets the cone meets the bound (inner)
    num2, den2 = 0.5 * num, den + np.array([0.0, 0.5])
    assert posed.violation(num2, den2) <= 0
    m2 = np.abs(np.polyval(num2, 1j * w) / np.polyval(den2, 1j * w))
    assert np.all(m2 <= mag * 1.01)
    l1 = cv._Posed(c, cv.weighted_l1(c, [1.0, 0.5], which="num"), 1e-9)
    assert l1.objective(num, den) == pytest.approx(2.0 + 1.5)
    both = cv.coefficient_bounds(c, num=(0.0, 5.0)) + cv.dc_gain_equal(c, 0.75)
    assert cv._Posed(c, both, 1e-9).violation(num, den) <= 1e-12


def _floor(c, gain: float):
    """A module-level term (it travels to worker processes)."""
    return cv.dc_gain_at_least(c, gain)


@pytest.mark.slow
@pytest.mark.serial  # two worker processes of its own: not beside another xdist worker
def test_the_terms_reach_the_parallel_workers():
    # a double pole makes p an outer parameter: its grid points run on the two workers, each
    # with the terms, and the certified design keeps the floor (the plain design of this
    # structure has C(0) ≈ 380: without the terms on the workers the floor would not hold)
    import functools
    import tomllib

    from qftsynth.problem import problem_from_dict

    raw = tomllib.loads(EX1.read_text(encoding="utf-8"))
    raw["controller"]["structure"] = "k*(s/z + 1)/((s/p + 1)^2)"
    raw["controller"]["params"]["p"] = [10, 1e4]
    problem = problem_from_dict(raw)
    assert problem.controller.affine_split()[1] == ("p",)
    res = run_synthesis(
        problem,
        extra=functools.partial(_floor, gain=1500.0),
        executor=Executor(workers=2),
        time_limit=90,
    )
    assert res.certificate.passed
    assert _dc_gain(res.design) >= 1500.0 * (1 - 1e-6)
