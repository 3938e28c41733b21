"""Synthesis: certified designs (re-verified by the checker), determinism, infeasibility."""

import json
import tomllib
from dataclasses import replace

import numpy as np
import pytest

from qftsynth.check import check_design
from qftsynth.design import load_design
from qftsynth.errors import InfeasibleError
from qftsynth.problem import problem_from_dict
from qftsynth.starter import starter_text
from qftsynth.synth import synthesize

GA_DB, CRONE_DB = 136.76, 129.75


def _light(path, *, plants=400, points=800, **extra):
    """The bundled problem with a lighter checker (the full check runs in the benchmarks)."""
    data = tomllib.loads(path.read_text())
    data.setdefault("check", {})["plants"] = plants
    data["frequencies"].setdefault("check", {})["points"] = points
    for k, v in extra.items():
        data[k] = v
    return problem_from_dict(data, base=path.parent, path=path)


def _reverify(problem, design):
    """The property under test: 'feasible' ⇒ the checker passes, also on a fresh sample."""
    assert design.status == "feasible"
    assert design.certificate["status"] == "pass"
    assert check_design(problem, design).passed
    assert check_design(problem, design, seed=12345, plants=300).passed


@pytest.fixture(scope="module")
def ex1(problems):
    return _light(problems / "toolbox_ex1.toml")


@pytest.fixture(scope="module")
def ex1_design(ex1):
    return synthesize(ex1, backend="convex", seed=0)


@pytest.mark.slow
def test_ex1_convex_certified_and_reverified(ex1, ex1_design, problems):
    _reverify(ex1, ex1_design)
    hf = 20 * np.log10(ex1_design.controller.hf_gain())
    manual = load_design(problems / "designs" / "toolbox_ex1_manual.json")
    assert not check_design(ex1, manual).passed  # the hand design violates |T| <= 1.2
    # at least the manual's HF gain (which fails the check), within 2 dB of it
    hf_manual = 20 * np.log10(manual.controller.hf_gain())
    assert hf_manual < hf < hf_manual + 2
    params = ex1_design.parameters["controller"]
    assert set(params) == {"k", "z", "p"}


@pytest.mark.slow
def test_same_seed_same_design(ex1, ex1_design):
    again = synthesize(ex1, backend="convex", seed=0)
    assert json.dumps(again.to_json(), sort_keys=True) == json.dumps(
        ex1_design.to_json(), sort_keys=True
    )


@pytest.mark.slow
def test_ex2_certified_below_published_automatic_designs(problems):
    # the bundled problem's plant sample (2000, not the light 400): tracking binds at the
    # band's end, 15 rad/s, with ~0.01 dB to spare on each side of the prefilter's window, and
    # its worst plant there lies inside the k = 10 edge (a ≈ 1.3–1.5) — a 400-plant sample
    # certifies a 128.84 dB design that a fresh 300-plant sample rejects by +0.007 dB, which
    # is the property `_reverify` tests
    ex2 = _light(problems / "toolbox_ex2.toml", plants=2000)
    d = synthesize(ex2, backend="convex", seed=0)
    _reverify(ex2, d)
    hf = d.parameters["synthesis"]["objectives"]["hf_gain_db"]
    assert hf < GA_DB
    assert d.prefilter is not None and d.prefilter.relative_degree == 2
    # 128.96 dB with the full check of `qftsynth synth problems/toolbox_ex2.toml`, since the
    # prefilter's window includes the tracking band's end exactly (before, 15 rad/s rounded
    # past the band and the window was fitted without it: 129.39 dB after two margin
    # doublings)
    assert hf == pytest.approx(128.96, abs=0.02)


@pytest.mark.slow
def test_nlp_backend_certified(ex1):
    d = synthesize(ex1, backend="nlp", seed=0)
    _reverify(ex1, d)
    assert d.parameters["synthesis"]["backend"] == "nlp"


@pytest.mark.slow
def test_infeasible_problem_gets_a_verified_proof(problems):
    from qftsynth.synth.proof import InfeasibilityProof, verify_proof

    p = _light(problems / "infeasible_bounds.toml")
    with pytest.raises(InfeasibleError) as err:
        synthesize(p, seed=0, time_limit=30)
    proof = err.value.diagnosis
    assert isinstance(proof, InfeasibilityProof)
    assert all(s.in_band(np.array([proof.omega]))[0] for s in p.specs)
    # independent re-check: every value of C(jω) on a dense grid violates a spec
    assert verify_proof(p, proof) == 1.0
    assert proof.least_excess_db > 0
    assert proof.to_json()["statement"].startswith("at ω")
    assert verify_proof(p, json.loads(json.dumps(proof.to_json()))) == 1.0  # from proof.json


@pytest.mark.slow
def test_unproved_failure_is_not_found_with_what_was_tried(problems):
    from qftsynth.errors import NotFoundError

    p = _light(problems / "infeasible_example.toml")
    with pytest.raises(NotFoundError) as err:
        synthesize(p, seed=0, time_limit=12)
    e = err.value
    assert e.report.stopped_by == "the time limit" and e.report.time_limited
    assert e.report.attempts >= 1
    names = {s.name for s in p.specs}
    assert e.report.closest["binding_spec"]["name"] in names
    assert any("proof" in t for t in e.tried)
    assert e.best is not None


def _starter_with_controller(structure: str, params: str):
    """The qft starter problem with another controller structure."""
    txt = starter_text("qft")
    old = (
        'structure = "k*(s/z + 1)/(s/p + 1)"\n'
        "params = { k = [0.01, 1e4], z = [0.01, 1e3], p = [0.1, 1e4] }"
    )
    assert old in txt
    return problem_from_dict(
        tomllib.loads(txt.replace(old, f'structure = "{structure}"\nparams = {params}'))
    )


@pytest.mark.parametrize(
    "structure,params,outer",
    [
        (
            "k*(s/z + 1)/((s/p1 + 1)*(s/p2 + 1))",
            "{ k = [0.01, 1e4], z = [0.01, 1e3], p1 = [0.1, 1e4], p2 = [0.1, 1e4] }",
            ("p1",),
        ),
        (
            "k*(s/z + 1)/((s/p1 + 1)*(s/p2 + 1)*(s/p3 + 1))",
            "{ k = [0.01, 1e4], z = [0.01, 1e3], p1 = [0.1, 1e4], p2 = [0.1, 1e4], "
            "p3 = [0.1, 1e4] }",
            ("p1", "p2"),
        ),
    ],
    ids=["1-D", "2-D"],
)
@pytest.mark.slow
def test_outer_search_over_non_affine_parameters_is_certified(structure, params, outer):
    """Poles beyond the first enter the coefficients bilinearly: the convex backend searches
    them on the outer log grid (7 points in 1-D, 5x5 in 2-D) and the rest by SCP."""
    p = _starter_with_controller(structure, params)
    # one attempt: the property is the outer grid's, the second start only repeats it
    p = replace(p, solver=replace(p.solver, starts=1))
    split = p.controller.affine_split()
    assert split is not None and split[1] == outer
    d = synthesize(p, backend="convex", seed=0)
    assert d.status == "feasible"
    assert check_design(p, d, seed=4242).passed
    # the outer parameters sit on the grid (the SCP moves only the inner ones)
    grid = np.linspace(np.log(0.1), np.log(1e4), 7 if len(outer) == 1 else 5)
    for n in outer:
        assert np.min(np.abs(grid - np.log(d.parameters["controller"][n]))) < 1e-9
