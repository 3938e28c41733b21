"""Cascade design (``qftsynth-cascade/1``): the equivalent plant is the two-loop system, one
certificate covers both loops and the complete system, verdicts keep their meaning, and bad
files exit 2 naming the key."""

import json

import control
import numpy as np
import pytest

from qftsynth.cascade import (
    CascadeDesign,
    check_cascade,
    load_cascade,
    load_cascade_design,
    synthesize_cascade,
    two_loop_poles,
)
from qftsynth.cascade import problem as cascade_problem
from qftsynth.cli import main
from qftsynth.design import Design, RationalFunction
from qftsynth.errors import InputError
from qftsynth.expr import parse_expression

SMALL = """
format = "qftsynth-cascade/1"
name = "small_cascade"

[inner.plant]
expr = "k/((s + a)*(s/50 + 1))"
params = { k = [1, 3], a = [0.5, 2] }
samples = 3
[inner.frequencies]
design = [1, 10, 100]
check = { points = 400 }
[[inner.spec]]
kind = "stability"
bound = 1.3
[inner.controller]
structure = "kc*(s/z + 1)/s"
params = { kc = [0.1, 1e3], z = [0.1, 100] }
{inner_extra}

[outer.plant]
expr = "{outer_expr}"
params = {outer_params}
samples = 3
[outer.frequencies]
design = [0.1, 1, 5]
check = { points = 400 }
[[outer.spec]]
kind = "stability"
bound = 1.3
[[outer.spec]]
kind = "output_disturbance"
bound = "2*s/(s + 0.05)"
band = [0, 2]
[outer.controller]
structure = "kc*(s/z + 1)/(s/p + 1)"
params = { kc = [0.01, 1e3], z = [0.1, 100], p = [1, 1e4] }
[outer.check]
plants = 150
{outer_extra}
"""


PLANTED_C2 = ([2.0, 3.0], [1.0, 0.0])
PLANTED_C1 = ([20.0, 10.0], [1.0, 10.0])


def _write(
    tmp_path,
    *,
    inner_extra="[inner.check]\nplants = 150",
    outer_expr="g*a/(s*(s + 10*a))",
    outer_params="{ g = [0.5, 1], a = [0.5, 2] }",
    outer_extra="",
    name="c.toml",
):
    p = tmp_path / name
    p.write_text(
        SMALL.replace("{inner_extra}", inner_extra)
        .replace("{outer_expr}", outer_expr)
        .replace("{outer_params}", outer_params)
        .replace("{outer_extra}", outer_extra)
    )
    return p


def _design(c2, c1) -> CascadeDesign:
    return CascadeDesign(
        problem="small_cascade",
        inner=Design(problem="", controller=RationalFunction.from_arrays(*c2)),
        outer=Design(problem="", controller=RationalFunction.from_arrays(*c1)),
    )


def test_equivalent_plant_closes_to_the_two_loop_system(tmp_path):
    """Roots of the outer loop's characteristic polynomial on the equivalent plant are the
    eigenvalues of the four-block state-space interconnection, inner sensor included."""
    path = _write(tmp_path, inner_extra='[inner.sensor]\nexpr = "1/(s/200 + 1)"')
    casc = load_cascade(path)
    c2 = ([2.0, 3.0], [1.0, 0.0])
    c1 = ([4.0, 2.0], [1.0, 8.0])
    outer = casc.outer_problem(*c2)
    names, rows = outer.plant.parameter_values()
    e1, e2 = parse_expression("g*a/(s*(s + 10*a))"), parse_expression("k/((s + a)*(s/50 + 1))")
    h2 = control.tf([1], [1 / 200, 1])
    for m, row in list(zip(outer.plant.rational_models(), rows, strict=True))[:12]:
        env = dict(zip(names, row, strict=True))
        char = np.polyadd(np.polymul(m.den, c1[1]), np.polymul(m.num, c1[0]))
        closed_form = np.sort_complex(np.roots(char))
        p1 = e1.transfer_function({"g": env["g"], "a": env["a"]})
        p2 = e2.transfer_function({"k": env["k"], "a": env["a"]})
        ss = np.sort_complex(two_loop_poles(p1, p2, control.tf(*c1), control.tf(*c2), h2=h2))
        assert closed_form.size == ss.size == 7
        np.testing.assert_allclose(closed_form, ss, rtol=1e-7, atol=1e-9)


def test_shared_parameter_is_one_parameter(tmp_path):
    """``a`` appears in both loops' plants: the equivalent family has one ``a``, not two."""
    casc = load_cascade(_write(tmp_path))
    names, _ = casc.outer_problem([1.0], [1.0]).plant.parameter_values()
    assert sorted(names) == ["a", "g", "k"]


def test_certificate_covers_both_loops_and_the_system(tmp_path):
    casc = load_cascade(_write(tmp_path))
    # a planted design: the specs were chosen so that it meets them with margin
    good = check_cascade(casc, _design(PLANTED_C2, PLANTED_C1))
    assert good.passed
    assert good.system.plants_checked == good.outer.plants_checked > 100
    assert good.system.equivalence_gap < 1e-9
    assert good.system.stable == good.outer.stable
    # an inner controller of the wrong sign destabilises the inner loop and the whole system
    bad = check_cascade(casc, _design(([-2.0, -3.0], [1.0, 0.0]), PLANTED_C1))
    assert not bad.passed
    assert not bad.inner.stable and not bad.system.stable and bad.system.worst_real_part > 0


def test_a_wrong_equivalent_plant_fails_the_certificate(tmp_path, monkeypatch):
    """The outer certificate checks the equivalent plant; the system check rebuilds the
    interconnection on its own, so an equivalent plant formed wrongly (here: the inner loop
    left open) fails the certificate even where stability happens to agree."""
    casc = load_cascade(_write(tmp_path))
    monkeypatch.setattr(
        cascade_problem, "_inner_closed_loop", lambda p2, c2, h2: f"(({p2})*({c2}))"
    )
    cert = check_cascade(casc, _design(PLANTED_C2, PLANTED_C1))
    assert not cert.passed
    assert cert.system.equivalence_gap > 1e-3 and "differs" in cert.system.note


@pytest.mark.parametrize(
    "edit,key",
    [
        (
            lambda s: s.replace(
                'format = "qftsynth-cascade/1"', 'format = "qftsynth-cascade/1"\ncolour = 3'
            ),
            "colour",
        ),
        (
            lambda s: s.replace(
                "[inner.plant]", '[inner.prefilter]\nstructure = "1"\nparams = {}\n[inner.plant]'
            ),
            "inner.prefilter",
        ),
        (
            lambda s: s.replace("{ g = [0.5, 1], a = [0.5, 2] }", "{ g = [0.5, 1], a = [0.5, 3] }"),
            "outer.plant.params.a",
        ),
        (
            lambda s: s.replace(
                'expr = "k/((s + a)*(s/50 + 1))"', 'expr = "k*exp(-0.1*s)/((s + a)*(s/50 + 1))"'
            ),
            "inner.plant",
        ),
        (
            lambda s: s.replace("[outer.controller]", "[outer.controller]\ndt = 0.01"),
            "outer.controller.dt",
        ),
        (
            lambda s: s.replace(
                'kind = "stability"\nbound = 1.3\n[inner.controller]',
                'kind = "stabilty"\nbound = 1.3\n[inner.controller]',
            ),
            "inner.spec[0].kind",
        ),
        (
            lambda s: s.replace("[inner.plant]", "[inner.eso]\norder = 1\n[inner.plant]"),
            "inner.eso",
        ),
        (
            lambda s: s.replace(
                "[inner.plant]", '[inner.sensor]\nexpr = "exp(-0.01*s)"\n[inner.plant]'
            ),
            "inner.sensor.expr",
        ),
    ],
)
def test_malformed_cascade_exits_2_naming_the_key(tmp_path, capsys, edit, key):
    path = _write(tmp_path)
    path.write_text(edit(path.read_text()))
    out = tmp_path / "out"
    assert main(["synth", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and key in err, err
    assert not out.exists()


def test_model_lists_pair_member_by_member(tmp_path):
    text = SMALL.replace(
        'expr = "k/((s + a)*(s/50 + 1))"\nparams = { k = [1, 3], a = [0.5, 2] }\nsamples = 3',
        'models = ["1/(s + 1)", "2/(s + 2)", "3/(s + 3)"]',
    )
    text = (
        text.replace("{inner_extra}", "")
        .replace(
            'expr = "{outer_expr}"\nparams = {outer_params}\nsamples = 3', 'models = ["1/s", "2/s"]'
        )
        .replace("{outer_extra}", "")
    )
    path = tmp_path / "m.toml"
    path.write_text(text)
    with pytest.raises(InputError, match="2 outer models against 3 inner models"):
        load_cascade(path)
    path.write_text(text.replace('models = ["1/s", "2/s"]', 'expr = "1/s"'))
    casc = load_cascade(path)
    assert casc.outer_problem([1.0], [1.0]).plant.size == 3


def test_outer_infeasible_is_not_a_proof_for_the_cascade(tmp_path, capsys):
    """An outer loop proved infeasible on one inner design's equivalent plant says nothing of
    other inner designs: exit 3 (not found), never 1."""
    path = _write(
        tmp_path,
        outer_extra=(
            '[[outer.spec]]\nkind = "output_disturbance"\nbound = 0.5\nband = [0.5, 2]\n'
            '[[outer.spec]]\nkind = "stability"\nbound = 0.8\nband = [0.5, 2]\n'
        ),
        outer_params="{ g = [1, 10], a = [0.5, 2] }",
    )
    rc = main(["synth", str(path), "--json", "--time-limit", "60"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 3 and out["status"] == "not_found"
    assert "outer loop" in out["message"] and "not proved infeasible" in out["message"]


@pytest.mark.slow
def test_motor_cascade_synthesised_and_certified(problems, tmp_path, capsys):
    src = (problems / "cascade_motor.toml").read_text()
    path = tmp_path / "motor.toml"
    path.write_text(
        src.replace(
            "[inner.objective]", "[inner.check]\nplants = 300\n\n[inner.objective]"
        ).replace("[outer.objective]", "[outer.check]\nplants = 300\n\n[outer.objective]")
    )
    out = tmp_path / "out"
    assert main(["synth", str(path), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "feasible" and summary["system"]["stable"]
    for loop in ("inner", "outer"):
        assert all(s["met"] and s["worst_excess_db"] <= 0 for s in summary[loop]["specs"])
        assert (out / loop / "report.html").is_file()
    assert (out / "step.png").is_file()
    design = load_cascade_design(out / "design.json")
    assert design.status == "feasible"
    # an independent re-check on a fresh sample, through the CLI
    assert main(["check", str(path), str(out / "design.json"), "--seed", "7", "--json"]) == 0
    recheck = json.loads(capsys.readouterr().out)
    assert recheck["certificate"] == "pass"
    assert recheck["system"]["worst_real_part"] < 0
    # a not-found run into the same folder leaves its verdict only, not this design
    bad = _write(
        tmp_path,
        name="bad.toml",
        outer_extra=(
            '[[outer.spec]]\nkind = "output_disturbance"\nbound = 0.5\nband = [0.5, 2]\n'
            '[[outer.spec]]\nkind = "stability"\nbound = 0.8\nband = [0.5, 2]\n'
        ),
        outer_params="{ g = [1, 10], a = [0.5, 2] }",
    )
    assert main(["synth", str(bad), "--out", str(out), "--json", "--time-limit", "60"]) == 3
    assert sorted(p.name for p in out.iterdir()) == ["not_found.json"]
    capsys.readouterr()


@pytest.mark.slow
def test_synthesize_cascade_api(tmp_path):
    casc = load_cascade(_write(tmp_path))
    res = synthesize_cascade(casc, time_limit=60)
    assert res.certificate.passed and res.design.status == "feasible"
    assert res.certificate.system.plants_checked == res.certificate.outer.plants_checked


def test_a_delayed_outer_plant_is_certified_by_the_nyquist_count(tmp_path):
    """A delay in the outer plant leaves the state space: the system's verdict is the outer
    certificate's Nyquist count on the exact equivalent plant, and says so."""
    casc = load_cascade(_write(tmp_path, outer_expr="g*a*exp(-0.05*s)/(s*(s + 10*a))"))
    cert = check_cascade(casc, _design(PLANTED_C2, PLANTED_C1))
    assert cert.passed and cert.system.method.startswith("outer certificate")
    assert "Nyquist" in cert.outer.stability_method
    # a destabilising outer gain is caught the same way
    bad = check_cascade(casc, _design(PLANTED_C2, ([2000.0, 1000.0], [1.0, 10.0])))
    assert not bad.passed and not bad.system.stable


def test_an_outer_bound_may_use_a_parameter_of_the_inner_loop(tmp_path):
    """The outer family is sampled over both loops' parameters, so an outer bound may use an
    inner-only parameter (k here); it is checked on the equivalent plant."""
    casc = load_cascade(
        _write(
            tmp_path,
            outer_extra=(
                '[[outer.spec]]\nkind = "input_disturbance"\nbound = "0.5*k"\nband = [0, 2]\n'
            ),
        )
    )
    outer = casc.outer_problem(*PLANTED_C2)
    assert outer.specs[-1].bound.value.parameters == ("k",)
    with pytest.raises(InputError, match="'q' is not a parameter") as err:
        load_cascade(
            _write(
                tmp_path,
                name="q.toml",
                outer_extra=('[[outer.spec]]\nkind = "input_disturbance"\nbound = "0.5*q"\n'),
            )
        )
    assert err.value.key == "outer.spec[2].bound"


def test_wrong_format_and_wrong_design_kind_are_named(tmp_path, capsys):
    path = _write(tmp_path)
    path.write_text(path.read_text().replace("qftsynth-cascade/1", "qftsynth-cascade/2"))
    assert main(["synth", str(path)]) == 2
    assert "format: unsupported format 'qftsynth-cascade/2'" in capsys.readouterr().err
    good = _write(tmp_path, name="good.toml")
    single = tmp_path / "single.json"
    single.write_text(json.dumps(_design(PLANTED_C2, PLANTED_C1).inner.to_json()))
    assert main(["check", str(good), str(single)]) == 2
    assert "is a single-loop design" in capsys.readouterr().err
    both = tmp_path / "both.json"
    both.write_text(json.dumps(_design(PLANTED_C2, PLANTED_C1).to_json()))
    plain = tmp_path / "plain.toml"
    plain.write_text(
        'format = "qftsynth-problem/1"\nname = "p"\n[plant]\nexpr = "1/(s+1)"\n'
        '[frequencies]\ndesign = [1]\n[[spec]]\nkind = "stability"\nbound = 1.3\n'
    )
    assert main(["check", str(plain), str(both)]) == 2
    assert "is a cascade design" in capsys.readouterr().err


def test_delayed_outer_loop_json_has_no_nan(tmp_path, capsys):
    path = _write(tmp_path, outer_expr="g*a*exp(-0.05*s)/(s*(s + 10*a))")
    design = tmp_path / "d.json"
    design.write_text(json.dumps(_design(PLANTED_C2, PLANTED_C1).to_json()))
    assert main(["check", str(path), str(design), "--json"]) == 0
    text = capsys.readouterr().out
    assert "NaN" not in text and json.loads(text)["system"]["worst_real_part"] is None


def test_an_infeasible_inner_loop_is_a_proof_for_the_cascade(tmp_path, capsys):
    """The inner specs depend on the inner loop alone: their proof of infeasibility is the
    cascade's (exit 1, proof.json names the loop)."""
    path = _write(
        tmp_path,
        inner_extra=(
            "[inner.check]\nplants = 150\n"
            '[[inner.spec]]\nkind = "output_disturbance"\nbound = 0.5\nband = [0.5, 2]\n'
            '[[inner.spec]]\nkind = "stability"\nbound = 0.8\nband = [0.5, 2]\n'
        ),
    )
    text = path.read_text().replace(
        "params = { k = [1, 3], a = [0.5, 2] }", "params = { k = [1, 10], a = [0.5, 2] }"
    )
    path.write_text(text)
    out = tmp_path / "out"
    rc = main(["synth", str(path), "--json", "--out", str(out), "--time-limit", "60"])
    res = json.loads(capsys.readouterr().out)
    assert rc == 1 and res["status"] == "infeasible" and res["loop"] == "inner"
    assert json.loads((out / "proof.json").read_text())["loop"] == "inner"
    assert sorted(p.name for p in out.iterdir()) == ["proof.json"]


def test_sensors_in_both_loops_enter_the_system_check(tmp_path):
    """With an inner and an outer sensor the state-space system still reproduces the
    equivalent plant the outer certificate checked."""
    casc = load_cascade(
        _write(
            tmp_path,
            inner_extra='[inner.sensor]\nexpr = "1/(s/200 + 1)"',
            outer_extra='[outer.sensor]\nexpr = "1/(s/300 + 1)"',
        )
    )
    cert = check_cascade(casc, _design(PLANTED_C2, PLANTED_C1))
    assert cert.system.method == "state space" and cert.system.equivalence_gap < 1e-9
    assert cert.system.stable == cert.outer.stable


# -- the outer loop's needs: inner designs with more room, and conditional proofs -------------


def _outer_excluded(real):
    """A stand-in for run_synthesis whose outer syntheses (problem ``*-outer``) all end with
    the branch and bound excluding the structure; inner syntheses are real."""
    from qftsynth.errors import ExchangeReport, NotFoundError, NotFoundReport

    def fake(problem, **kw):
        if problem.name.endswith("-outer"):
            raise NotFoundError(
                "no controller of this structure",
                reason="excluded",
                report=NotFoundReport(
                    stopped_by="the branch and bound",
                    exchange=ExchangeReport(lower_bound={"excludes_structure": True}),
                ),
            )
        return real(problem, **kw)

    return fake


def test_an_outer_structure_excluded_given_the_inner_design_is_said_to_be_conditional(
    tmp_path, capsys, monkeypatch
):
    """The branch and bound's exclusion of the outer structure holds for the equivalent plant
    of the inner design it was made on: the verdict is not found, every such statement says
    'given this inner design', the inner loop was re-designed with more room before giving
    up, and the report carries no unconditional 'excludes the structure' for the battery."""
    from qftsynth.cascade import synth as cascade_synth

    monkeypatch.setattr(
        cascade_synth, "run_synthesis", _outer_excluded(cascade_synth.run_synthesis)
    )
    path = _write(tmp_path)
    rc = main(["synth", str(path), "--json", "--time-limit", "60"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 3 and out["status"] == "not_found"
    assert "not proved infeasible" in out["message"]
    excluded = [t for t in out["tried"] if "structure excluded given this inner design" in t]
    assert excluded and out["tried"][1] == excluded[0], out["tried"]
    assert all("*given this inner design* only, not for the cascade" in t for t in excluded)
    assert "lower_bound" not in out and out["loop"] == "outer"
    # after the inner loop's own design, the inner loop was asked for room (here the first
    # level already ends the sequence: the inner structure does not reach it)
    rooms = [s for s in out["procedure"] if s["step"].startswith("inner loop with |S2| <=")]
    assert rooms, out["procedure"]
    assert len(excluded) == 1 + sum(1 for s in rooms if s["outcome"] == "certified")
    # the text heading does not claim a proof either
    assert main(["synth", str(path), "--time-limit", "60"]) == 3
    text = capsys.readouterr().out
    assert "NOT FOUND (infeasibility not proved)" in text
    assert "proved for this structure: no controller" not in text


def test_an_outer_proof_on_the_ideal_inner_loop_stops_the_sequence_but_proves_nothing(
    tmp_path, capsys
):
    """The outer loop proved infeasible on its inner design's equivalent plant and on the
    ideal inner loop's (P1/H2): not found, each proof stated for its plant only."""
    path = _write(
        tmp_path,
        outer_extra=(
            '[[outer.spec]]\nkind = "output_disturbance"\nbound = 0.5\nband = [0.5, 2]\n'
            '[[outer.spec]]\nkind = "stability"\nbound = 0.8\nband = [0.5, 2]\n'
        ),
        outer_params="{ g = [1, 10], a = [0.5, 2] }",
    )
    rc = main(["synth", str(path), "--json", "--time-limit", "60"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 3 and out["status"] == "not_found"
    assert "holds given its inner design only" in out["reason"]
    steps = {s["step"]: s for s in out["procedure"]}
    given = steps["outer loop given inner design 1"]
    assert given["outcome"] == "proved infeasible given this inner design"
    assert "a proof for this equivalent plant only" in given["detail"]
    ideal = steps["outer loop on the ideal inner loop (P_eq = P1/H2)"]
    assert ideal["outcome"] == "proved infeasible" and "not for the cascade" in ideal["detail"]


def test_the_ideal_inner_loop_keeps_the_joint_family(tmp_path):
    """P_eq of C2 → ∞ is P1 (no inner sensor), sampled over both loops' parameters so that
    outer bounds of inner parameters keep their meaning; an inner sensor divides it."""
    casc = load_cascade(_write(tmp_path))
    ideal = casc.ideal_outer_problem()
    names, rows = ideal.plant.parameter_values()
    assert sorted(names) == ["a", "g", "k"]
    w = np.array([0.3, 3.0])
    p1 = parse_expression("g*a/(s*(s + 10*a))")
    for m, row in list(zip(ideal.plant.response(w), rows, strict=True))[:5]:
        env = dict(zip(names, row, strict=True))
        np.testing.assert_allclose(
            m, p1.frequency_response(w, {"g": env["g"], "a": env["a"]}), rtol=1e-12
        )
    sensed = load_cascade(
        _write(tmp_path, name="h.toml", inner_extra='[inner.sensor]\nexpr = "2/(s/200 + 1)"')
    )
    ideal_h = sensed.ideal_outer_problem()
    names_h, rows_h = ideal_h.plant.parameter_values()
    env = dict(zip(names_h, rows_h[0], strict=True))
    np.testing.assert_allclose(
        ideal_h.plant.response(w)[0],
        p1.frequency_response(w, {"g": env["g"], "a": env["a"]}) * (1j * w / 200 + 1) / 2,
        rtol=1e-12,
    )


@pytest.mark.slow
def test_tbx_ex8_cascade_synthesised_and_certified(problems, capsys):
    """QFT toolbox ex. 8: the inner loop's own objective (minimum HF gain, its only spec
    |T2| <= 1.2) leaves an equivalent plant on which the outer structure is excluded; the
    inner loop re-designed with room for the outer loop gives a certified cascade, each loop's
    HF gain within the battery's rule (published + 0.5 dB)."""
    from qftsynth.design import RationalFunction

    lit = problems / "literature"
    path = lit / "tbx-ex8-cascade-outer-inner.toml"
    published = json.loads(
        (lit / "designs" / "tbx-ex8-cascade-outer-inner_published.json").read_text()
    )
    pub = {
        loop: 20
        * np.log10(
            RationalFunction.from_arrays(
                published[loop]["controller"]["num"], published[loop]["controller"]["den"]
            ).hf_gain()
        )
        for loop in ("inner", "outer")
    }
    casc = load_cascade(path)
    res = synthesize_cascade(casc, time_limit=120)
    ours = {"inner": res.inner.hf_gain_db, "outer": res.outer.hf_gain_db}
    msg = (
        f"HF gains (dB): inner ours {ours['inner']:.2f} vs published {pub['inner']:.2f}, "
        f"outer ours {ours['outer']:.2f} vs published {pub['outer']:.2f}; "
        f"{res.elapsed:.0f} s"
    )
    assert res.certificate.passed and res.design.status == "feasible", msg
    assert all(ours[k] <= pub[k] + 0.5 for k in ours), msg
    # the first outer attempt was excluded given the inner loop's own design, and said so
    first = next(s for s in res.procedure if s["step"] == "outer loop given inner design 1")
    assert first["outcome"] in (
        "structure excluded given this inner design",
        "proved infeasible given this inner design",
        "not found",
    ), res.procedure
    assert res.inner_room is not None and res.inner_room["kind"] == "output_disturbance"
    # the inner certificate is on the file's inner specs, not the added one
    assert [r.name for r in res.certificate.inner.specs] == [s.name for s in casc.inner.specs]
    # an independent re-check on a fresh sample
    again = check_cascade(casc, res.design, seed=7)
    assert again.passed and again.system.worst_real_part < 0, msg


@pytest.mark.slow
def test_inner_redesign_same_seed_same_design(tmp_path, monkeypatch):
    """The room sequence is deterministic: with the first outer attempt failing (a stand-in),
    the inner loop is re-designed and the outer loop designed again, the first pair within
    tolerance of the ideal inner loop's outer HF gain is kept, certified, and a second run
    with the same seed gives the same pair."""
    from qftsynth.cascade import synth as cascade_synth
    from qftsynth.errors import NotFoundError, NotFoundReport

    real = cascade_synth.run_synthesis

    def first_outer_fails(problem, **kw):
        calls.append(problem.name)
        if problem.name.endswith("-outer") and calls.count(problem.name) == 1:
            raise NotFoundError(
                "stand-in", reason="stand-in", report=NotFoundReport(stopped_by="test")
            )
        return real(problem, **kw)

    monkeypatch.setattr(cascade_synth, "run_synthesis", first_outer_fails)
    casc = load_cascade(_write(tmp_path))
    designs = []
    for _ in range(2):
        calls: list[str] = []
        res = synthesize_cascade(casc, time_limit=60, seed=3)
        assert res.certificate.passed and res.inner_room is not None
        ideal = next(s for s in res.procedure if s["step"].startswith("outer loop on the ideal"))
        assert res.outer.hf_gain_db <= ideal["outer_hf_gain_db"] + cascade_synth.ROOM_TOLERANCE_DB
        designs.append(res.design.to_json())
    assert designs[0] == designs[1]
