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


def _write(tmp_path, *, inner_extra="[inner.check]\nplants = 150", outer_expr="g*a/(s*(s + 10*a))",
           outer_params="{ g = [0.5, 1], a = [0.5, 2] }", outer_extra="", name="c.toml"):
    p = tmp_path / name
    p.write_text(SMALL.replace("{inner_extra}", inner_extra).replace("{outer_expr}", outer_expr)
                 .replace("{outer_params}", outer_params).replace("{outer_extra}", outer_extra))
    return p


def _design(c2, c1) -> CascadeDesign:
    return CascadeDesign(problem="small_cascade",
                         inner=Design(problem="", controller=RationalFunction.from_arrays(*c2)),
                         outer=Design(problem="", controller=RationalFunction.from_arrays(*c1)))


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
    for m, row in list(zip(outer.plant.rational_models(), rows))[:12]:
        env = dict(zip(names, row))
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
    monkeypatch.setattr(cascade_problem, "_inner_closed_loop",
                        lambda p2, c2, h2: f"(({p2})*({c2}))")
    cert = check_cascade(casc, _design(PLANTED_C2, PLANTED_C1))
    assert not cert.passed
    assert cert.system.equivalence_gap > 1e-3 and "differs" in cert.system.note


@pytest.mark.parametrize("edit,key", [
    (lambda s: s.replace('format = "qftsynth-cascade/1"',
                         'format = "qftsynth-cascade/1"\ncolour = 3'), "colour"),
    (lambda s: s.replace("[inner.plant]", "[inner.prefilter]\nstructure = \"1\"\n"
                         "params = {}\n[inner.plant]"), "inner.prefilter"),
    (lambda s: s.replace("{ g = [0.5, 1], a = [0.5, 2] }", "{ g = [0.5, 1], a = [0.5, 3] }"),
     "outer.plant.params.a"),
    (lambda s: s.replace("expr = \"k/((s + a)*(s/50 + 1))\"",
                         "expr = \"k*exp(-0.1*s)/((s + a)*(s/50 + 1))\""), "inner.plant"),
    (lambda s: s.replace("[outer.controller]", "[outer.controller]\ndt = 0.01"),
     "outer.controller.dt"),
    (lambda s: s.replace("kind = \"stability\"\nbound = 1.3\n[inner.controller]",
                         "kind = \"stabilty\"\nbound = 1.3\n[inner.controller]"),
     "inner.spec[0].kind"),
    (lambda s: s.replace("[inner.plant]", "[inner.eso]\norder = 1\n[inner.plant]"),
     "inner.eso"),
    (lambda s: s.replace("[inner.plant]", "[inner.sensor]\nexpr = \"exp(-0.01*s)\"\n"
                         "[inner.plant]"), "inner.sensor.expr"),
])
def test_malformed_cascade_exits_2_naming_the_key(tmp_path, capsys, edit, key):
    path = _write(tmp_path)
    path.write_text(edit(path.read_text()))
    out = tmp_path / "out"
    assert main(["synth", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and key in err, err
    assert not out.exists()


def test_model_lists_pair_member_by_member(tmp_path):
    text = SMALL.replace('expr = "k/((s + a)*(s/50 + 1))"\nparams = { k = [1, 3], a = [0.5, 2] }'
                         '\nsamples = 3',
                         'models = ["1/(s + 1)", "2/(s + 2)", "3/(s + 3)"]')
    text = (text.replace("{inner_extra}", "").replace('expr = "{outer_expr}"\nparams = '
                                                      '{outer_params}\nsamples = 3',
                                                      'models = ["1/s", "2/s"]')
            .replace("{outer_extra}", ""))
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
    path = _write(tmp_path, outer_extra=(
        '[[outer.spec]]\nkind = "output_disturbance"\nbound = 0.5\nband = [0.5, 2]\n'
        '[[outer.spec]]\nkind = "stability"\nbound = 0.8\nband = [0.5, 2]\n'),
        outer_params="{ g = [1, 10], a = [0.5, 2] }")
    rc = main(["synth", str(path), "--json", "--time-limit", "60"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 3 and out["status"] == "not_found"
    assert "outer loop" in out["message"] and "not proved infeasible" in out["message"]


@pytest.mark.slow
def test_motor_cascade_synthesised_and_certified(problems, tmp_path, capsys):
    src = (problems / "cascade_motor.toml").read_text()
    path = tmp_path / "motor.toml"
    path.write_text(src.replace("[inner.objective]", "[inner.check]\nplants = 300\n\n"
                                "[inner.objective]")
                    .replace("[outer.objective]", "[outer.check]\nplants = 300\n\n"
                             "[outer.objective]"))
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
    bad = _write(tmp_path, name="bad.toml", outer_extra=(
        '[[outer.spec]]\nkind = "output_disturbance"\nbound = 0.5\nband = [0.5, 2]\n'
        '[[outer.spec]]\nkind = "stability"\nbound = 0.8\nband = [0.5, 2]\n'),
        outer_params="{ g = [1, 10], a = [0.5, 2] }")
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
    casc = load_cascade(_write(tmp_path, outer_extra=(
        '[[outer.spec]]\nkind = "input_disturbance"\nbound = "0.5*k"\nband = [0, 2]\n')))
    outer = casc.outer_problem(*PLANTED_C2)
    assert outer.specs[-1].bound.value.parameters == ("k",)
    with pytest.raises(InputError, match="'q' is not a parameter") as err:
        load_cascade(_write(tmp_path, name="q.toml", outer_extra=(
            '[[outer.spec]]\nkind = "input_disturbance"\nbound = "0.5*q"\n')))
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
    plain.write_text('format = "qftsynth-problem/1"\nname = "p"\n[plant]\nexpr = "1/(s+1)"\n'
                     '[frequencies]\ndesign = [1]\n[[spec]]\nkind = "stability"\nbound = 1.3\n')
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
    path = _write(tmp_path, inner_extra=(
        "[inner.check]\nplants = 150\n"
        '[[inner.spec]]\nkind = "output_disturbance"\nbound = 0.5\nband = [0.5, 2]\n'
        '[[inner.spec]]\nkind = "stability"\nbound = 0.8\nband = [0.5, 2]\n'))
    text = path.read_text().replace('params = { k = [1, 3], a = [0.5, 2] }',
                                    'params = { k = [1, 10], a = [0.5, 2] }')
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
    casc = load_cascade(_write(tmp_path, inner_extra='[inner.sensor]\nexpr = "1/(s/200 + 1)"',
                               outer_extra='[outer.sensor]\nexpr = "1/(s/300 + 1)"'))
    cert = check_cascade(casc, _design(PLANTED_C2, PLANTED_C1))
    assert cert.system.method == "state space" and cert.system.equivalence_gap < 1e-9
    assert cert.system.stable == cert.outer.stable
