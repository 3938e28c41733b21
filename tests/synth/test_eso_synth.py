"""Three-stage ESO synthesis (qftsynth.synth.eso) on the GBT problems.

The GBT syntheses take minutes (the joint final stage with the wind constraint); the suite
checks their stored designs and stages (i)–(ii), and runs the whole pipeline — with the joint
final stage — on the small starter ESO problem (~10 s), to keep the suite light.
"""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest

from qftsynth.check import check_design
from qftsynth.design import load_design
from qftsynth.errors import NotFoundError
from qftsynth.eso import ExtendedStateObserver, eso_sensitivity
from qftsynth.problem import load_problem, problem_from_dict
from qftsynth.starter import starter_text
from qftsynth.synth.eso import (
    EsoDiagnosis,
    EsoSynthesis,
    OuterDesign,
    fit_feedforward,
    omega0_candidates,
    run_eso_synthesis,
    synthesize_eso,
)


@pytest.fixture(scope="module")
def az(problems):
    return load_problem(problems / "gbt_az.toml")


@pytest.fixture(scope="module")
def el(problems):
    return load_problem(problems / "gbt_el.toml")


@pytest.fixture(scope="module")
def az_design(problems):
    return load_design(problems / "designs" / "gbt_az_synth.json")


@pytest.fixture(scope="module")
def starter():
    return problem_from_dict(tomllib.loads(starter_text("eso")))


@pytest.fixture(scope="module")
def starter_run(starter):
    return run_eso_synthesis(starter, seed=0)


@pytest.fixture(scope="module")
def starter_design(starter_run):
    return starter_run.design


def _sens_excess(problem, omega0: float) -> float:
    w = np.logspace(-2.5, 1, 4000)
    P = problem.plant.response(w)
    spec = problem.eso.specs[0]
    q = eso_sensitivity(P, w, ExtendedStateObserver(2, 0.02, omega0))
    return float(np.max(20 * np.log10(q / spec.bound.magnitude(w))))


def test_stage_i_returns_the_feasibility_edge(az):
    cands, out = omega0_candidates(az)
    w0 = cands[0][0]
    assert cands == sorted(cands)
    assert out.excess_db <= -0.049
    assert _sens_excess(az, w0 * 1.01) < 0  # feasible just above ...
    assert _sens_excess(az, w0 * 0.97) > 0  # ... and infeasible just below
    assert 4.0 < w0 < 8.0


def test_stage_i_range_without_omega0_is_not_found_with_diagnosis(az):
    raw = dict(az.raw)
    raw["eso"] = dict(raw["eso"], omega0=[1.0, 1.5])
    p = problem_from_dict(raw)
    with pytest.raises(NotFoundError) as exc:  # a scan is not a proof of infeasibility
        omega0_candidates(p)
    assert exc.value.report.diagnosis["stage"].startswith("i")
    d = exc.value.diagnosis
    assert isinstance(d, EsoDiagnosis) and d.stage.startswith("i")
    assert d.excess_db > 0 and math.isfinite(d.omega)
    assert d.to_json()["binding_spec"] == "ESO sensitivity (3.18)"


@pytest.mark.slow
def test_stage_ii_meets_model_matching(el):
    cands, _ = omega0_candidates(el)
    # the smallest ω0 for el (≈1.9) cannot meet the DC level of model matching: F_o(0) = 1
    low = fit_feedforward(el, *cands[0])
    assert low.excess_db > 0 and low.at_omega < 0.01
    ok = [c for c in cands if c[0] > 5.0][0]
    st = fit_feedforward(el, *ok)
    assert st.excess_db < -0.05
    assert set(st.values) == {"wn", "a", "b"}


@pytest.mark.slow
def test_stored_az_synthesis_is_certified(az, az_design):
    d = az_design
    assert d.status == "feasible" and d.certificate["status"] == "pass"
    assert d.eso is not None and d.eso.order == 2 and d.eso.b0 == 0.02
    lo, hi = az.eso.omega0
    assert lo <= d.eso.omega0 <= hi
    # recorded stages
    par = d.parameters
    for k in ("omega0", "Fo.wn", "Fo.a", "Fo.b", "Co.k", "Co.z", "Co.p", "F.zf", "F.pf"):
        assert k in par
    syn = par["synthesis"]
    assert {"stage_i", "stage_ii", "stage_iii", "time_limited"} <= set(syn)
    assert not syn["time_limited"]
    # an independent re-check with another seed and a denser grid
    cert = check_design(az, d, points=5000, seed=7)
    assert cert.passed and cert.stable, [(r.name, r.worst_excess_db) for r in cert.specs]


@pytest.mark.slow
def test_synthesis_is_deterministic(starter, starter_design):
    again = synthesize_eso(starter, seed=0)
    # the whole design file, not a few numbers: no wall-clock times may leak into it
    assert json.dumps(again.to_json(), sort_keys=True) == json.dumps(
        starter_design.to_json(), sort_keys=True
    )


@pytest.mark.slow
def test_joint_final_stage_moves_omega0_for_the_objective(starter, starter_design):
    """Stage (i)'s ω0 is only the initial guess: with ω0 free, min_hf_gain buys a smaller C_o
    with a larger ω0 (the starter problem's ω0 ends at its range's upper edge)."""
    from qftsynth.synth.eso import design_grid, design_outer

    d = starter_design
    syn = d.parameters["synthesis"]
    assert d.status == "feasible" and check_design(starter, d, seed=5).passed
    w0_i = syn["stage_i"]["omega0"]
    assert d.eso.omega0 == syn["stage_iii"]["joint_omega0"] > 1.05 * w0_i
    # the staged design at stage (i)'s ω0 has the larger C_o high-frequency gain
    w = design_grid(starter, starter.check.omega_min, starter.check.omega_max, 300)
    fo = {k[3:]: v for k, v in d.parameters.items() if k.startswith("Fo.")}
    staged = design_outer(
        starter, ExtendedStateObserver(d.eso.order, d.eso.b0, w0_i), fo, w, joint=False
    )
    assert isinstance(staged, OuterDesign) and staged.met_on_grid
    assert staged.omega0 == w0_i  # without the joint stage ω0 stays put
    assert starter.controller.hf_gain(staged.controller) > 1.5 * d.controller.hf_gain()


def test_stored_el_synthesis_passes_a_reduced_check(el, problems):
    d = load_design(problems / "designs" / "gbt_el_synth.json")
    cert = check_design(el, d, points=1500, seed=3)
    assert cert.passed and cert.stable
    assert d.eso.omega0 >= omega0_candidates(el)[0][0][0]


@pytest.mark.slow
def test_b0_range_is_scanned_and_certified():
    """``[eso] b0 = [lo, hi]``: stage (i) scans log-spaced b0 too; the design keeps b0 inside."""
    txt = starter_text("eso")
    assert "\nb0 = 200 " in txt
    p = problem_from_dict(tomllib.loads(txt.replace("\nb0 = 200 ", "\nb0 = [100, 300] ")))
    assert p.eso.b0 == (100.0, 300.0)
    d = synthesize_eso(p, seed=0)
    assert d.status == "feasible"
    assert 100 <= d.eso.b0 <= 300 and d.parameters["b0"] == d.eso.b0
    syn = d.parameters["synthesis"]
    # stage (i) starts from one of the scanned values; the joint final stage then moves b0
    assert np.min(np.abs(np.geomspace(100, 300, 5) - syn["stage_i"]["b0"])) < 1e-9
    assert syn["stage_iii"]["joint_b0"] == d.eso.b0
    assert check_design(p, d, seed=777).passed


@pytest.mark.serial  # times itself: not beside another worker
def test_an_slsqp_run_stops_at_the_deadline():
    """SLSQP has no time limit of its own: the stage's budget is checked at every objective
    evaluation, and a run cut short returns its last iterate (in the box)."""
    import time

    from qftsynth.synth.eso._common import multistart

    calls = []

    def rosenbrock(x):
        calls.append(1)
        time.sleep(0.002)
        return float(np.sum(100 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2))

    lo, hi = np.full(8, -3.0), np.full(8, 3.0)
    x0 = np.full(8, -1.5)
    full = multistart(
        rosenbrock, lambda x: np.ones(1), [x0], lo, hi, deadline=math.inf, maxiter=1000
    )
    unlimited = len(calls)
    calls.clear()
    cut = multistart(
        rosenbrock,
        lambda x: np.ones(1),
        [x0],
        lo,
        hi,
        deadline=time.monotonic() + 0.05,
        maxiter=1000,
    )
    assert len(full) == len(cut) == 1
    assert len(calls) < unlimited / 3
    assert np.all((cut[0] >= lo) & (cut[0] <= hi))


def test_stage_ii_failures_do_not_use_up_the_candidates(starter, monkeypatch):
    """Candidates that fail stage (ii) (with a b0 range, whole b0 values fail model matching)
    do not count against max_candidates: the first candidate passing stage (ii) still
    reaches stage (iii)."""
    import qftsynth.synth.eso.pipeline as es

    cands = [(30.0 + i, 200.0) for i in range(6)]
    monkeypatch.setattr(
        es, "omega0_candidates", lambda p: (cands, es.StageOutcome({}, -1.0, 1.0, 0.0))
    )
    seen = []

    def fit(problem, w0, b0, **kw):
        seen.append(w0)
        return es.StageOutcome({"wn": 1.0}, 5.0 if len(seen) <= 4 else -1.0, 1.0, 0.0)

    class Reached(Exception):
        pass

    def outer(*args, **kw):
        raise Reached

    monkeypatch.setattr(es, "fit_feedforward", fit)
    monkeypatch.setattr(es, "design_outer", outer)
    with pytest.raises(Reached):
        es.run_eso_synthesis(starter, max_candidates=3)
    assert seen == [30.0, 31.0, 32.0, 33.0, 34.0]


@pytest.mark.slow
def test_the_result_object_agrees_with_the_design_file(starter_run):
    """run_eso_synthesis returns a frozen EsoSynthesis whose fields are what the design file
    records (the file's copy is for its reader; code reads the fields)."""
    import dataclasses

    r = starter_run
    assert isinstance(r, EsoSynthesis) and isinstance(r.stage_iii, OuterDesign)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.rounds = 0  # type: ignore[misc]
    syn = r.design.parameters["synthesis"]
    assert r.certificate.passed and r.design.status == "feasible"
    assert r.design.certificate == r.certificate.to_json()
    assert r.rounds == syn["stage_iii"]["exchange_rounds"] and r.checks >= r.rounds
    assert r.time_limited is syn["time_limited"] is False
    assert (r.stage_iii.omega0, r.stage_iii.b0) == (r.design.eso.omega0, r.design.eso.b0)
    assert r.stage_iii.worst_excess_db == syn["stage_iii"]["worst_excess_with_margin_db"]
    assert r.stage_iii.met_on_grid
    assert dict(r.stage_ii.values) == syn["stage_ii"]["values"]
    assert r.stage_i.values["omega0"] == syn["stage_i"]["smallest_feasible_omega0"]
    assert syn["margin_db"] == 0.05


def test_one_deadline_type_cuts_solver_runs_short():
    """The deadline of the ESO stages and of the stabilisation search is one type:
    ``Deadline.of`` reads the stages' plain monotonic values (None: no deadline), and a
    guarded function raises ``OutOfTime`` once it has passed."""
    import time

    from qftsynth.synth import stabilize
    from qftsynth.synth._deadline import Deadline, OutOfTime

    assert Deadline.of(None).at == math.inf and not Deadline.of(None).passed()
    assert Deadline.of(5.0) == Deadline(5.0) and Deadline.of(Deadline(5.0)) == Deadline(5.0)
    gone = Deadline(time.monotonic() - 1.0)
    assert gone.passed() and gone.remaining() < 0
    with pytest.raises(OutOfTime):
        gone.guard(lambda: 1.0)()
    assert Deadline.after(60).guard(lambda x: 2 * x)(3) == 6
    assert not hasattr(stabilize, "_OutOfTime") and stabilize.OutOfTime is OutOfTime
