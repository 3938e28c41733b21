"""Branch-and-bound lower bounds on the HF gain: sound (below every certified design and
never excluding a controller that meets the specs) and tight where the answer is known."""

import math

import numpy as np
import pytest

from qftsynth.problem import problem_from_dict
from qftsynth.synth.driver import run_synthesis
from qftsynth.synth.lowerbound import LowerBound, _Cx, hf_gain_lower_bound


def _gain_problem(**solver) -> dict:
    """C = g on k/(s+1), k in [1, 4]: |S| <= 0.2 on [0.01, 0.1] and |T| <= 1.3.

    |T| <= 1 for every positive g, and |S| is largest at k = 1, ω = 0.1, so the least
    feasible gain solves (1 + g)² + 0.01 = 25·1.01: g* = 4.0240 (12.093 dB)."""
    return {
        "format": "qftsynth-problem/1",
        "name": "one_gain",
        "plant": {"expr": "k/(s + 1)", "params": {"k": [1, 4]}},
        "frequencies": {"design": [0.01, 0.1, 1, 10]},
        "spec": [
            {"kind": "output_disturbance", "bound": 0.2, "band": [0.01, 0.1]},
            {"kind": "stability", "bound": 1.3},
        ],
        "controller": {"structure": "g", "params": {"g": [1e-3, 1e3]}},
        "objective": {"kind": "min_hf_gain"},
        "solver": {"seed": 0, **solver},
    }


G_STAR_DB = 20 * math.log10(math.sqrt(25 * 1.01 - 0.01) - 1)


def test_one_parameter_bound_between_infeasible_level_and_certified_design():
    problem = problem_from_dict(_gain_problem())
    res = run_synthesis(problem)
    certified = res.hf_gain_db
    bound = hf_gain_lower_bound(problem, max_boxes=4000)
    infeasible_db = 20 * math.log10(4.0)  # g = 4 misses |S| <= 0.2 at k = 1, ω = 0.1
    assert infeasible_db < G_STAR_DB <= certified + 1e-9
    assert infeasible_db < bound.value_db <= certified
    assert bound.value_db <= G_STAR_DB + 1e-6  # sound: never above the true optimum
    assert not bound.excludes_structure


def test_synthesis_reports_the_bound_and_stops_on_it():
    res = run_synthesis(problem_from_dict(_gain_problem()))
    lb = res.design.parameters["synthesis"]["lower_bound"]
    assert lb["value_db"] <= res.hf_gain_db
    assert lb["gap_db"] == pytest.approx(res.hf_gain_db - lb["value_db"])
    assert res.starts.stop == "bound" and lb["closed"]


def _lead_problem() -> dict:
    return {
        "format": "qftsynth-problem/1",
        "name": "lead_bound",
        "plant": {"expr": "k/(s*(s/a + 1))", "params": {"k": [2, 6], "a": [3, 8]}},
        "frequencies": {"design": [0.1, 1, 3, 10, 100]},
        "spec": [
            {"kind": "stability", "bound": 1.3},
            {"kind": "output_disturbance", "bound": "s/(s + 1)", "band": [0, 1]},
        ],
        "controller": {
            "structure": "g*(s/z + 1)/(s/p + 1)",
            "params": {"g": [1e-2, 1e4], "z": [1e-2, 1e3], "p": [1e-2, 1e3]},
        },
        "objective": {"kind": "min_hf_gain"},
    }


def test_no_controller_below_the_bound_meets_the_specs():
    """Soundness checked independently: random lead controllers whose HF gain is below the
    bound each violate some spec for some plant on a dense grid (closed loops evaluated
    directly, not through the bound's rows)."""
    problem = problem_from_dict(_lead_problem())
    bound = hf_gain_lower_bound(problem, max_boxes=3000)
    assert bound is not None and math.isfinite(bound.value_db)
    st = problem.controller
    rng = np.random.default_rng(3)
    lo, hi = st.scaled_bounds()
    w = np.logspace(-2, 3, 600)
    P = problem.plant.resample(random=100, seed=9).response(w)
    checked = 0
    for _ in range(4000):
        vals = st.from_scaled(lo + (hi - lo) * rng.random(lo.size))
        num, den = st.coefficients(vals)
        if 20 * math.log10(abs(num[0] / den[0])) >= bound.value_db:
            continue
        C = st.frequency_response(w, vals)
        L = P * C[None, :]
        S = 1 / (1 + L)
        T = L * S
        band = w <= 1
        w_s = np.abs(1j * w / (1j * w + 1))
        worst = max(np.max(np.abs(T)) / 1.3, np.max(np.abs(S[:, band]) / w_s[band]))
        assert worst > 1.0, vals
        checked += 1
    assert checked > 100


def test_enclosure_contains_the_values():
    """The sector/rectangle enclosure of an expression over a box contains its values at
    random points of the box."""
    from qftsynth.expr import parse_expression

    e = parse_expression("g*(s/z + 1)/((s/w)^2 + 2*d*s/w + 1) - 3/(s + p)")
    box = {"g": (0.5, 2.0), "z": (1.0, 3.0), "w": (2.0, 5.0), "d": (0.2, 0.9), "p": (0.1, 4)}
    omega = np.logspace(-1, 2, 40)
    env = {n: _Cx.real(np.array([[a]]), np.array([[b]])) for n, (a, b) in box.items()}
    enc = e.evaluate_generic(1j * omega, env)
    rng = np.random.default_rng(0)
    for _ in range(300):
        v = {n: a + (b - a) * rng.random() for n, (a, b) in box.items()}
        c = e.frequency_response(omega, v)
        assert np.all(c.real >= enc.rl[0] - 1e-12) and np.all(c.real <= enc.rh[0] + 1e-12)
        assert np.all(c.imag >= enc.il[0] - 1e-12) and np.all(c.imag <= enc.ih[0] + 1e-12)
        m = np.abs(c)
        assert np.all(m >= enc.ml[0] - 1e-12) and np.all(m <= enc.mh[0] + 1e-12)
        ang = np.angle(c)
        # the phase lies in [pl, ph] modulo 2π
        k = np.ceil((enc.pl[0] - ang) / (2 * np.pi))
        assert np.all(ang + 2 * np.pi * k <= enc.ph[0] + 1e-12)


def test_a_structure_the_bound_excludes_ends_the_search_after_the_first_wave():
    # the one-gain problem with the gain confined below the least feasible one (g* = 4.02):
    # the branch and bound excludes the whole box, so no seed after the first wave's is
    # tried, and the verdict says that this structure — not the specs — is what is proved
    # impossible
    from qftsynth.errors import NotFoundError
    from qftsynth.synth.diagnosis import not_found_heading
    from qftsynth.synth.driver import WAVE

    data = _gain_problem()
    data["controller"]["params"]["g"] = [1e-3, 3.5]
    with pytest.raises(NotFoundError) as err:
        run_synthesis(problem_from_dict(data))
    rep = err.value.report
    assert rep.attempts == WAVE and "branch and bound" in rep.stopped_by
    assert rep.lower_bound["excludes_structure"]
    assert not_found_heading(err.value).startswith("proved for this structure")


def test_an_unbounded_hf_gain_is_said_in_words_and_written_as_null():
    # the open boxes reach a zero HF gain: no bound, and nothing like "below -inf dB"
    bound = LowerBound(
        value_db=-math.inf, boxes=12, excluded=3, open_boxes=9, closed=False, frequencies=4, rows=8
    )
    assert "inf" not in bound.statement() and "not excluded" in bound.statement()
    assert bound.to_json()["value_db"] is None
