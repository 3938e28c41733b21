"""Three verdicts that mean what they say: stabilisation first, proofs of infeasibility,
kept certified points, objective warnings and the controller order search."""

import dataclasses

import numpy as np
import pytest

from qftsynth.check import check_design
from qftsynth.errors import InfeasibleError, InputError, NotFoundError
from qftsynth.problem import problem_from_dict
from qftsynth.synth.driver import run_synthesis
from qftsynth.synth.oracle import StabilityOracle
from qftsynth.synth.proof import (
    closed_loop_excess_db,
    empty_bound_set,
    prove_infeasible,
    quadratics,
    verify_proof,
)
from qftsynth.synth.stabilize import stabilising_points


def _problem(
    plant: dict,
    specs: list,
    controller: dict,
    *,
    design=(0.01, 0.1, 1, 10, 100),
    check=None,
    solver=None,
    objective="min_hf_gain",
):
    data = {
        "format": "qftsynth-problem/1",
        "name": "t",
        "plant": plant,
        "frequencies": {"design": list(design), "check": {"points": 800}},
        "spec": specs,
        "controller": controller,
        "objective": {"kind": objective},
        "check": {"plants": 300, **(check or {})},
    }
    if solver:
        data["solver"] = solver
    return problem_from_dict(data)


UNSTABLE = {
    "expr": "k/(s - a)",
    "params": {"k": [1, 4], "a": [0.5, 2]},
    "nominal": {"k": 1, "a": 2},
}


@pytest.mark.slow
def test_static_gain_stabilisable_unstable_family_is_feasible():
    # k/(s-a) with a static gain g: stable iff g·k > a, and |T(0)| = gk/(gk - a) <= 1.5 iff
    # g >= 3a/k; the worst member (k = 1, a = 2) needs g >= 6: the least gain is 6
    p = _problem(
        UNSTABLE,
        [{"kind": "stability", "bound": 1.5}],
        {"structure": "g", "params": {"g": [1e-3, 1e4]}},
    )
    res = run_synthesis(p, seed=0)
    g = res.design.parameters["controller"]["g"]
    assert res.certificate.passed and res.certificate.stable
    assert g >= 6.0 and g == pytest.approx(6.0, rel=0.02)
    assert check_design(p, res.design, seed=99, plants=500).passed
    # the run's figures are fields of the result, and the design file carries the same
    assert res.hf_gain_db == pytest.approx(20 * np.log10(g))
    assert res.starts.certified_starts >= 1 and res.starts.spread >= 0
    assert res.at_bounds == () and not res.time_limited
    syn = res.design.parameters["synthesis"]
    assert syn["starts"] == res.starts.to_json()
    assert syn["objectives"] == res.objectives.to_json()


@pytest.mark.slow
def test_lead_lag_on_unstable_family_certified_not_infeasible():
    """The case a local search used to call infeasible: most of the box does not stabilise."""
    p = _problem(
        UNSTABLE,
        [{"kind": "stability", "bound": 1.5}],
        {
            "structure": "g*(s/z + 1)/(s/p + 1)",
            "params": {"g": [1e-3, 1e4], "z": [1e-2, 1e4], "p": [1e-2, 1e4]},
        },
    )
    res = run_synthesis(p, seed=0, time_limit=60)
    assert res.certificate.passed and res.certificate.stable


def test_stabilising_points_stabilise_every_design_plant():
    p = _problem(
        UNSTABLE,
        [{"kind": "stability", "bound": 1.5}],
        {
            "structure": "g*(s/z + 1)/(s/p + 1)",
            "params": {"g": [1e-3, 1e4], "z": [1e-2, 1e4], "p": [1e-2, 1e4]},
        },
    )
    st = p.controller
    oracle = StabilityOracle(p.plant.rational_models())
    res = stabilising_points(st, st.free_parameters, st.representative(), oracle, seed=3)
    assert res.points and res.best_abscissa < 0
    for v in res.points:
        num, den = st.coefficients(v)
        assert oracle(num, den)
        # and by the checker's own closed-loop poles (python-control free, independent)
        for m in p.plant.rational_models():
            char = np.polyadd(np.polymul(m.den, den), np.polymul(m.num, num))
            assert np.max(np.roots(char).real) < 0


@pytest.mark.serial  # times itself: not beside another worker
def test_the_stabilisation_search_keeps_its_deadline_inside_a_direct_search(monkeypatch):
    import time

    import scipy.optimize

    p = _problem(
        UNSTABLE,
        [{"kind": "stability", "bound": 1.5}],
        {
            "structure": "g*(s/z + 1)/(s/p + 1)",
            "params": {"g": [1e-3, 1e4], "z": [1e-2, 1e4], "p": [1e-2, 1e4]},
        },
    )
    st = p.controller
    oracle = StabilityOracle(p.plant.rational_models())
    calls = []

    def endless_search(fun, x0, **kw):
        # a direct search that would never stop by itself
        while True:
            calls.append(fun(x0))

    monkeypatch.setattr(scipy.optimize, "minimize", endless_search)
    # the gain held far too low: no sampled shape stabilises, the direct search must run
    deadline = time.monotonic() + 0.5
    res = stabilising_points(
        st,
        ["z", "p"],
        {"g": 1e-3, "z": 1.0, "p": 1.0},
        oracle,
        seed=0,
        n_random=4,
        deadline=deadline,
    )
    assert calls and time.monotonic() < deadline + 0.5
    assert res.best_abscissa > 0 and not res.points


def test_delayed_plant_oracle_uses_pade():
    """A delay destabilises high gain; the delay-free rational part would not say so."""
    p = _problem(
        {"expr": "k*exp(-T*s)/(s + 1)", "params": {"k": [1, 2], "T": [0.5, 1]}},
        [{"kind": "stability", "bound": 1.3}],
        {"structure": "g", "params": {"g": [1e-2, 1e2]}},
    )
    oracle = StabilityOracle(p.plant.rational_models())
    assert oracle(np.array([0.5]), np.array([1.0]))  # small gain: stable
    # g = 20: k·g = 20..40 with T up to 1 s is far past the delay margin (Nyquist)
    assert not oracle(np.array([20.0]), np.array([1.0]))


@pytest.mark.slow
def test_fopdt_with_pi_is_certified():
    p = _problem(
        {
            "expr": "k*exp(-T*s)/(tau*s + 1)",
            "params": {"k": [1, 2], "T": [0.2, 0.4], "tau": [1, 2]},
        },
        [
            {"kind": "stability", "bound": 1.4},
            {"kind": "output_disturbance", "bound": "s/(s + 0.1)", "band": [0.001, 0.1]},
        ],
        {"structure": "kp*(s/z + 1)/s", "params": {"kp": [1e-3, 1e2], "z": [1e-2, 1e2]}},
        design=(0.01, 0.1, 1, 10),
    )
    res = run_synthesis(p, seed=0, time_limit=60)
    assert res.certificate.passed and res.certificate.stable


def test_certified_initial_is_kept_when_the_search_has_no_time():
    p = _problem(
        UNSTABLE,
        [{"kind": "stability", "bound": 1.5}],
        {"structure": "g", "params": {"g": [1e-3, 1e4]}, "initial": {"g": 20}},
    )
    res = run_synthesis(p, seed=0, time_limit=1e-3)
    assert res.certificate.passed
    assert res.design.parameters["controller"]["g"] == 20
    assert res.design.parameters["synthesis"]["starts"]["from_initial"] is True


def test_search_result_never_worse_than_certified_initial():
    p = _problem(
        UNSTABLE,
        [{"kind": "stability", "bound": 1.5}],
        {"structure": "g", "params": {"g": [1e-3, 1e4]}, "initial": {"g": 20}},
    )
    res = run_synthesis(p, seed=0, time_limit=60)
    assert res.design.parameters["controller"]["g"] <= 20


@pytest.mark.slow
def test_unbounded_objective_warning():
    stable = {"expr": "k/(s + a)", "params": {"k": [1, 4], "a": [0.5, 2]}}
    p = _problem(
        stable,
        [{"kind": "stability", "bound": 1.3}],
        {
            "structure": "g*(s/z + 1)/(s/p + 1)",
            "params": {"g": [1e-3, 1e4], "z": [1e-2, 1e4], "p": [1e-2, 1e4]},
        },
    )
    res = run_synthesis(p, seed=0, time_limit=60)
    warnings = res.design.parameters["synthesis"]["warnings"]
    assert any("not bounded" in w for w in warnings)
    assert res.design.parameters["synthesis"]["at_bounds"]  # the gain sits on its floor
    # an unstable family needs gain: no warning there
    q = _problem(
        UNSTABLE,
        [{"kind": "stability", "bound": 1.5}],
        {"structure": "g", "params": {"g": [1e-3, 1e4]}},
    )
    assert not run_synthesis(q, seed=0).design.parameters["synthesis"]["warnings"]


# -- proofs ------------------------------------------------------------------------------------


def _circle_rows(disks):
    """(α, β, γ) of rows |c − c0| <= r (inside) or >= r (outside)."""
    al, be, ga = [], [], []
    for c0, r, inside in disks:
        sgn = 1.0 if inside else -1.0
        # |c|² − 2 Re(conj(c0) c) + |c0|² − r² <= 0
        al.append(sgn)
        be.append(-sgn * np.conj(c0))
        ga.append(sgn * (abs(c0) ** 2 - r * r))
    return np.array(al), np.array(be, complex), np.array(ga)


def _grid_feasible(disks, n=801, span=6.0):
    x = np.linspace(-span, span, n)
    c = x[:, None] + 1j * x[None, :]
    ok = np.ones(c.shape, bool)
    for c0, r, inside in disks:
        d = np.abs(c - c0)
        ok &= (d <= r) if inside else (d >= r)
    return bool(ok.any())


@pytest.mark.parametrize(
    "disks,empty",
    [
        ([(0, 1, True), (3, 1, True)], True),  # disjoint disks
        ([(0, 1, True), (1.5, 1, True)], False),  # overlapping disks
        ([(0, 1, True), (0.2, 2, False)], True),  # disk inside a hole
        ([(0, 2, True), (0, 1, False)], False),  # an annulus
        ([(0, 2, True), (1, 1, False), (-1, 1, False), (1j, 1, False), (-1j, 1, False)], False),
        (
            [
                (0, 1, True),
                (0.6, 0.75, False),
                (-0.6, 0.75, False),
                (0.6j, 0.75, False),
                (-0.6j, 0.75, False),
            ],
            True,
        ),  # a disk covered by holes
    ],
)
def test_empty_bound_set_exact_cases(disks, empty):
    assert empty_bound_set(*_circle_rows(disks)) is empty
    assert _grid_feasible(disks) is (not empty)


@pytest.mark.slow
def test_empty_bound_set_never_claims_a_feasible_set_empty():
    rng = np.random.default_rng(7)
    claims = 0
    for _ in range(300):
        disks = [
            (
                complex(*rng.uniform(-2, 2, 2)),
                float(rng.uniform(0.3, 2.5)),
                bool(rng.random() < 0.5),
            )
            for _ in range(rng.integers(2, 7))
        ]
        if empty_bound_set(*_circle_rows(disks)):
            claims += 1
            assert not _grid_feasible(disks, n=1201, span=8.0)
    assert claims > 10  # the property was exercised


@pytest.mark.slow
def test_proof_on_infeasible_problem_verified_independently(problems):
    from qftsynth.problem import load_problem

    p = load_problem(problems / "infeasible_bounds.toml")
    proof = prove_infeasible(p)
    assert proof is not None
    assert verify_proof(p, proof) == 1.0
    # a proof of a problem that a design meets would be a false one: the bundled feasible
    # problems get none
    for name in ("toolbox_ex1.toml", "toolbox_ex2.toml"):
        assert prove_infeasible(load_problem(problems / name)) is None
    with pytest.raises(InfeasibleError):
        run_synthesis(p, seed=0, time_limit=30)


def test_closed_loop_excess_matches_definition():
    p = _problem(
        UNSTABLE,
        [{"kind": "stability", "bound": 1.5}],
        {"structure": "g", "params": {"g": [1e-3, 1e4]}},
    )
    P = np.array([1 / (1j - 2), 4 / (1j - 0.5)])
    c = np.array([3.0 + 0j, 10.0 + 0j])
    T = P[:, None] * c[None, :] / (1 + P[:, None] * c[None, :])
    want = np.max(20 * np.log10(np.abs(T) / 1.5), axis=0)
    assert np.allclose(closed_loop_excess_db(p, P, 1.0, c), want)


def test_quadratic_form_of_rows_matches_rows():
    from qftsynth.synth.formulation import excess_db, loop_rows

    p = _problem(
        UNSTABLE,
        [{"kind": "stability", "bound": 1.5}, {"kind": "output_disturbance", "bound": 0.7}],
        {"structure": "g", "params": {"g": [1e-3, 1e4]}},
    )
    w = np.array([1.0])
    P = p.plant.response(w)
    from qftsynth.synth.formulation import concat_rows

    rows = concat_rows([loop_rows(s, j, P, w) for j, s in enumerate(p.specs)])
    al, be, ga = quadratics(rows)
    rng = np.random.default_rng(0)
    c = rng.normal(size=50) * 5 + 1j * rng.normal(size=50) * 5
    for ci in c:
        q = al * abs(ci) ** 2 + 2 * np.real(be * ci) + ga
        ex = excess_db(rows, np.full(1, ci), np.ones(1, complex))
        assert np.all((q <= 0) == (ex <= 0))


@pytest.mark.slow
def test_not_found_is_honest_when_no_stabilising_controller_exists():
    # k/s² with a static gain: s² + gk is never asymptotically stable
    p = _problem(
        {"expr": "k/s^2", "params": {"k": [1, 4]}},
        [{"kind": "stability", "bound": 1.3}],
        {"structure": "g", "params": {"g": [1e-3, 1e4]}},
    )
    with pytest.raises(NotFoundError) as err:
        run_synthesis(p, seed=0, time_limit=4)
    assert "stabilises" in err.value.reason


# -- order search -------------------------------------------------------------------------------


@pytest.mark.slow
def test_order_search_returns_lowest_certified_order():
    # a double integrator: no static gain stabilises it (order 0 impossible), a lead does
    data = {
        "format": "qftsynth-problem/1",
        "name": "di",
        "plant": {"expr": "k/s^2", "params": {"k": [1, 4]}},
        "frequencies": {"design": [0.1, 1, 10, 100], "check": {"points": 800}},
        "spec": [{"kind": "stability", "bound": 1.3}],
        "controller": {
            "structure": "auto",
            "params": {"gain": [1e-3, 1e4], "frequency": [1e-2, 1e4]},
            "max_order": 1,
        },
        "check": {"plants": 300},
        "solver": {"time_limit": 24},
    }
    p = problem_from_dict(data)
    res = run_synthesis(p, seed=0)
    table = res.design.parameters["synthesis"]["order_search"]
    assert table[0]["order"] == 0 and table[0]["status"] != "feasible"
    best = [r for r in table if r["status"] == "feasible"]
    assert best and min(r["order"] for r in best) == 1
    assert res.certificate.passed and res.certificate.stable
    assert table[-1]["order"] == 1  # stopped at the lowest certified order


@pytest.mark.parametrize(
    "controller,key",
    [
        ({"structure": "auto", "params": {"gain": [1, 10]}}, "controller.params.frequency"),
        (
            {"structure": "auto", "params": {"gain": [1, 10], "frequency": [0, 10]}},
            "controller.params.frequency",
        ),
        (
            {"structure": "auto", "params": {"gain": [1, 10], "frequency": [1, 10], "z": [1, 2]}},
            "controller.params.z",
        ),
        (
            {
                "structure": "auto",
                "params": {"gain": [1, 10], "frequency": [1, 10]},
                "max_order": 7,
            },
            "controller.max_order",
        ),
        ({"structure": "k", "params": {"k": [1, 10]}, "max_order": 1}, "controller.max_order"),
    ],
)
def test_order_search_bad_input_names_the_key(controller, key):
    data = {
        "format": "qftsynth-problem/1",
        "name": "di",
        "plant": {"expr": "k/s^2", "params": {"k": [1, 4]}},
        "frequencies": {"design": [0.1, 1]},
        "spec": [{"kind": "stability", "bound": 1.3}],
        "controller": controller,
    }
    with pytest.raises(InputError) as err:
        problem_from_dict(data)
    assert err.value.key == key


# -- planted-solution problems (feasible by construction) ------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("seed", [2, 11])  # a disk-uncertain light mode; unstable models
def test_planted_problem_is_certified_and_rechecked(seed):
    from qftsynth.randomproblems import planted_problem

    data, planted = planted_problem(seed)
    p = problem_from_dict(data)
    res = run_synthesis(p, seed=0)
    assert res.certificate.passed
    assert check_design(p, res.design, seed=4242).passed  # a fresh plant sample
    # the planted controller is certified too: the generator's promise
    from qftsynth.design import Design, RationalFunction

    num, den = p.controller.rational(planted["values"])
    assert check_design(
        p, Design(problem=p.name, controller=RationalFunction.from_arrays(num, den))
    ).passed


def test_escape_start_moves_only_the_range_limited_parameters():
    from qftsynth.synth.driver import moved_off_limits

    p = _problem(
        UNSTABLE,
        [{"kind": "stability", "bound": 2}],
        {
            "structure": "k*(s/z + 1)/(s/q + 1)",
            "params": {"k": [0.1, 1000], "z": [0.01, 100], "q": [1, 1e4]},
        },
    )
    st = p.controller
    inside = {"k": 3.0, "z": 0.5, "q": 50.0}
    assert moved_off_limits(st, inside, 1 / 3) is None
    moved = moved_off_limits(st, {"k": 3.0, "z": 0.5, "q": 1e4}, 1 / 3)
    assert moved["k"] == pytest.approx(3.0) and moved["z"] == pytest.approx(0.5)
    # a third of the four decades of q inward, on the log scale
    assert moved["q"] == pytest.approx(1e4 / 10 ** (4 / 3), rel=1e-9)
    low = moved_off_limits(st, {"k": 0.1, "z": 0.5, "q": 50.0}, 2 / 3)
    assert low["k"] == pytest.approx(0.1 * 10 ** (4 * 2 / 3), rel=1e-9)
    assert low["q"] == pytest.approx(50.0)


def test_no_round_is_started_that_the_time_left_cannot_finish():
    from qftsynth.synth.exchange import Exchange

    p = _problem(
        UNSTABLE,
        [{"kind": "stability", "bound": 1.5}],
        {"structure": "g", "params": {"g": [1e-3, 1e4]}},
    )
    run = Exchange.begin(p, backend="auto", budget=60.0)
    # a stage ends the longest check before the limit, so that its design is checked in time
    run.state.longest_check = 5.0
    assert run.stage_deadline == pytest.approx(run.deadline - 5.0)
    # with a certified design in hand, a round longer than the time left is not started
    run.state.longest_round = 100.0
    att = run.attempt(seed=0, warm=None, have_design=True)
    assert not att.certified and att.reason == "time limit reached" and run.state.rounds == 0
    assert run.state.clock_stopped
    # without one the search runs to the limit: the first attempt ignores the longest round
    assert not Exchange.begin(p, backend="auto", budget=60.0).out_of_time(have_design=False)


def test_a_search_that_ends_on_its_own_is_not_time_limited(monkeypatch):
    # rounds "longer" than any time left: a run whose certified quota is met, with nothing on
    # a range limit to escape from, ends by itself and must not say the clock stopped it
    from qftsynth.synth.exchange import ExchangeState

    def long_rounds(self):
        self.round_started = None
        self.longest_round = 1e9

    monkeypatch.setattr(ExchangeState, "end_round", long_rounds)
    p = _problem(
        UNSTABLE,
        [{"kind": "stability", "bound": 1.5}],
        {"structure": "g", "params": {"g": [1e-3, 1e4]}},
        solver={"starts": 1},
    )
    res = run_synthesis(p, seed=0)
    assert res.certificate.passed and not res.at_bounds and not res.time_limited


def test_an_attempt_that_ends_on_a_certified_design_is_not_checked_again():
    from qftsynth.structures import Structure
    from qftsynth.synth.exchange import SAME_POINT, _Attempt, _rejoined

    p = _problem(
        UNSTABLE,
        [{"kind": "stability", "bound": 1.5}],
        {"structure": "g", "params": {"g": [1e-3, 1e4]}},
        solver={"starts": 3},
    )
    res = run_synthesis(p, seed=0)
    # every start reaches the least gain: the two of the first wave, side by side, are each
    # checked; the third, after the wave, rejoins without a check of its own
    assert res.starts.certified_starts == 3 and res.starts.rejoined == 2 and res.checks == 2
    assert res.starts.spread == 0.0 and not res.time_limited
    # "the same design" means equal to SAME_POINT of the scaled range, nothing looser
    st = Structure.parse("k*(s/z+1)/(s/p+1)", {"k": [1, 1e4], "z": [0.1, 100], "p": [1, 1e4]})
    v = {"k": 200.0, "z": 3.0, "p": 300.0}
    certified = _Attempt(0, True, v, None, None, None, 0.0, "certified", None, 0.3, 1)
    lo, hi = st.scaled_bounds()
    near = st.from_scaled(st.to_scaled(v) + 0.5 * SAME_POINT * (hi - lo))
    apart = st.from_scaled(st.to_scaled(v) + 10 * SAME_POINT * (hi - lo))
    assert _rejoined(st, near, [certified]) is certified
    assert _rejoined(st, apart, [certified]) is None
    assert _rejoined(st, v, [dataclasses.replace(certified, certified=False)]) is None


def test_the_lazy_gain_scan_finds_the_least_worst_abscissa_exactly():
    # scan_minimum completes only the closed loops whose lower bound (a few plants) can still
    # win; it must return the argmin (first of equal minima) and value of the full table
    from qftsynth.plants import RationalModel
    from qftsynth.structures import Structure
    from qftsynth.synth.stabilize import scan_abscissa, scan_minimum

    rng = np.random.default_rng(0)
    st = Structure.parse(
        "k*(s/z+1)/(s*(s/p+1))", {"k": [1e-3, 1e4], "z": [0.01, 100], "p": [0.1, 1e4]}
    )
    lo, hi = st.scaled_bounds()
    for _ in range(25):
        models = []
        for _ in range(int(rng.integers(5, 80))):
            k, a, w = rng.uniform(0.5, 5), rng.uniform(-2, 2), rng.uniform(1, 20)
            models.append(
                RationalModel(np.array([k * a * w * w]), np.polymul([1, a], [1, 0.05 * w, w * w]))
            )
        oracle = StabilityOracle(models)
        for _ in range(3):
            z0 = lo + (hi - lo) * rng.random(3)
            zs = [np.concatenate([[g], z0[1:]]) for g in np.linspace(lo[0], hi[0], 25)]
            full = scan_abscissa(st, oracle, zs)
            assert scan_minimum(st, oracle, zs) == (int(np.argmin(full)), float(full.min()))


def test_a_gain_that_no_value_stabilises_is_settled_in_the_first_wave():
    # k/(s²(s/20+1)) under a static gain: s³/20 + s² + gk has a zero s¹ coefficient, so by
    # Routh no gain stabilises it; the exact stabilising set of the gain line says so, and
    # the search stops after the first wave instead of trying 64 seeds of a one-parameter
    # structure
    from qftsynth.synth.driver import WAVE

    p = _problem(
        {"expr": "k/(s^2*(s/20 + 1))", "params": {"k": [1, 4]}},
        [{"kind": "stability", "bound": 1.3}],
        {"structure": "g", "params": {"g": [1e-3, 1e4]}},
    )
    with pytest.raises(NotFoundError) as err:
        run_synthesis(p, seed=0, time_limit=60)
    assert "no gain in" in err.value.reason and "exact" in err.value.reason
    assert err.value.report.attempts == WAVE
    assert "stabilising set" in err.value.report.stopped_by
