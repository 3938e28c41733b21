"""python-control in and out (qftsynth.interop, Design.to_control, Design.c_total).

The defining properties: a problem built from python-control objects is the same problem as
the equivalent TOML file (same certificate for the same design); a controller passed as a
``control.tf`` is checked like the same controller in a Design; ``to_control()`` and
``c_total()`` have the frequency responses of the design they came from (``c_total`` compared
with the checker's own closed-form C_total); and every bad input is an InputError naming the
argument.
"""

from __future__ import annotations

import math
from pathlib import Path

import control
import numpy as np
import pytest

import qftsynth
from qftsynth import interop
from qftsynth.check import loop_response
from qftsynth.design import Design, RationalFunction
from qftsynth.errors import InputError
from qftsynth.problem import CheckOptions, Problem
from qftsynth.specs import Spec, Weight

ROOT = Path(__file__).resolve().parents[1]
s = control.tf("s")
W = np.logspace(-2, 3, 60)


def ex1_from_control(**check) -> Problem:
    """problems/toolbox_ex1.toml written with python-control objects."""
    return interop.make_problem(
        "toolbox_ex1",
        interop.plant_family(
            lambda k, a, b: k / ((s + a) * (s + b)),
            {"k": [1, 10], "a": [1, 5], "b": [20, 30]},
            {"k": 1, "a": 1, "b": 20},
            samples=5,
        ),
        [0.1, 5, 10, 100],
        [
            interop.spec("stability", bound=1.2, name="robust stability |T| <= 1.2"),
            interop.spec(
                "output_disturbance",
                bound=0.02 * (s**3 + 64 * s**2 + 748 * s + 2400) / (s**2 + 14.4 * s + 169),
                band=(0, 10),
                name="sensitivity",
            ),
            {
                "kind": "input_disturbance",
                "bound": 0.01,
                "band": [0, 50],
                "name": "input disturbance |P S| <= 0.01",
            },
        ],
        controller=("k*(s/z + 1)/(s/p + 1)", {"k": [1, 1e5], "z": [0.1, 1e3], "p": [1, 1e4]}),
        check=check or None,
    )


@pytest.fixture(scope="module")
def ex1_toml():
    return qftsynth.load_problem(ROOT / "problems" / "toolbox_ex1.toml")


@pytest.fixture(scope="module")
def ex1_design(ex1_toml):
    return qftsynth.synthesize(ex1_toml, seed=0)


# -- in: the same problem ------------------------------------------------------------------


def test_family_members_and_checker_sample_equal_the_expression_family(ex1_toml):
    prob = ex1_from_control()
    assert prob.plant.labels == ex1_toml.plant.labels
    np.testing.assert_allclose(prob.plant.response(W), ex1_toml.plant.response(W), rtol=1e-12)
    # the checker re-draws a callable family like an expression family: unseen points
    a = prob.plant.resample(random=40, seed=3)
    b = ex1_toml.plant.resample(random=40, seed=3)
    assert a.size == b.size > prob.plant.size
    assert a.labels == b.labels
    np.testing.assert_allclose(a.response(W), b.response(W), rtol=1e-12)


@pytest.mark.slow
def test_tf_built_problem_gives_the_toml_certificate(ex1_toml, ex1_design):
    prob = ex1_from_control()
    a = qftsynth.check_design(ex1_toml, ex1_design, plants=300).to_json()
    b = qftsynth.check_design(prob, ex1_design, plants=300).to_json()
    assert a["status"] == b["status"] == "pass"
    assert {k: v for k, v in a.items() if k != "specs"} == {
        k: v for k, v in b.items() if k != "specs"
    }
    for x, y in zip(a["specs"], b["specs"], strict=True):
        assert x["name"] == y["name"] and x["at_plant"] == y["at_plant"]
        assert x["worst_excess_db"] == pytest.approx(y["worst_excess_db"], abs=1e-9)
        assert x["at_omega"] == pytest.approx(y["at_omega"], rel=1e-12)


@pytest.mark.slow
def test_synthesis_on_a_tf_built_problem_is_certified_on_the_toml_problem(ex1_toml):
    prob = ex1_from_control(plants=200)
    design = qftsynth.synthesize(prob, seed=0)
    assert design.status == "feasible"
    assert qftsynth.check_design(ex1_toml, design).passed


def test_model_list_of_state_space_objects_equals_the_toml_model_list():
    toml = qftsynth.problem.problem_from_dict(
        {
            "format": "qftsynth-problem/1",
            "name": "two",
            "plant": {"models": ["2/(s*(s + 1))", "5/(s*(s + 3))"]},
            "frequencies": {"design": [0.1, 1, 10]},
            "spec": [{"kind": "stability", "bound": 1.3}],
        }
    )
    prob = interop.make_problem(
        "two",
        [control.ss(2 / (s * (s + 1))), 5 / (s * (s + 3))],
        [10, 0.1, 1],
        [interop.spec("stability", bound=1.3)],
    )
    assert prob.design_frequencies == toml.design_frequencies == (0.1, 1.0, 10.0)
    assert prob.check == toml.check
    np.testing.assert_allclose(prob.plant.response(W), toml.plant.response(W), rtol=1e-10)
    c = control.tf([0.5, 0.5], [0.05, 1])
    a, b = qftsynth.check_design(toml, c), qftsynth.check_design(prob, c)
    assert a.status == b.status and a.stable == b.stable
    assert [r.worst_excess_db for r in a.specs] == pytest.approx(
        [r.worst_excess_db for r in b.specs], abs=1e-9
    )


def test_frequency_response_data_become_a_measured_set():
    w = np.logspace(-1, 2, 40)
    models = [2 / (s * (s + 1)), 5 / (s * (s + 3))]
    frds = [control.frd(m, w) for m in models]
    ps = interop.plant_set(frds, names=["a", "b"])
    assert ps.kind == "frd" and ps.labels == ("a", "b")
    np.testing.assert_allclose(ps.response(w), np.array([m(1j * w) for m in models]), rtol=1e-12)
    prob = interop.make_problem("meas", frds, [0.5, 5], [interop.spec("stability", bound=1.3)])
    # as in a file: a decade beyond the design frequencies, clipped to the measured range
    assert (prob.check.omega_min, prob.check.omega_max) == pytest.approx((w[0], 50.0))


def test_weights_from_models_read_as_the_expression_bounds():
    tf = 0.6584 * (s + 30) / (s**2 + 4 * s + 19.752)
    w_tf = interop.weight(tf, "upper")
    w_txt = Weight.parse("0.6584*(s + 30)/(s^2 + 4*s + 19.752)")
    np.testing.assert_allclose(w_tf.magnitude(W), w_txt.magnitude(W), rtol=1e-13)
    # the text form is exact: parsing it gives the model's coefficients bit for bit
    num, den, _ = w_tf.value.rational()
    tfn = control.tf(tf)
    assert np.array_equal(num, np.asarray(tfn.num[0][0], float))
    assert np.array_equal(den, np.asarray(tfn.den[0][0], float))


# -- in: validation names the field --------------------------------------------------------


def _problem_kwargs(**over):
    kw = dict(
        name="raw",
        plant=qftsynth.PlantSet.from_models(["1/(s + 1)"]),
        design_frequencies=(0.1, 1.0),
        specs=(Spec("stability", bound=Weight(1.2)),),
        check=CheckOptions(0.01, 100.0),
    )
    kw.update(over)
    return kw


@pytest.mark.parametrize(
    "over, key",
    [
        ({"design_frequencies": (-1.0, 1.0)}, "design_frequencies[0]"),
        ({"design_frequencies": ()}, "design_frequencies"),
        ({"design_frequencies": (1.0, 0.1)}, "design_frequencies"),
        ({"design_frequencies": (1.0, math.nan)}, "design_frequencies[1]"),
        ({"specs": ()}, "specs"),
        ({"specs": ("stability",)}, "specs[0]"),
        ({"specs": (Spec("eso_sensitivity", bound=Weight(0.7)),)}, "specs[0].kind"),
        ({"name": "Bad Name"}, "name"),
        ({"plant": "1/(s+1)"}, "plant"),
        ({"objective": "fastest"}, "objective"),
        ({"phase_step": 0}, "phase_step"),
    ],
)
def test_raw_problem_dataclass_is_validated(over, key):
    with pytest.raises(InputError) as err:
        Problem(**_problem_kwargs(**over))
    assert err.value.key == key


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"omega_min": -1.0, "omega_max": 10.0}, "check.omega_min"),
        ({"omega_min": 10.0, "omega_max": 1.0}, "check"),
        ({"omega_min": 0.1, "omega_max": 10.0, "points": 3}, "check.points"),
        ({"omega_min": 0.1, "omega_max": 10.0, "seed": -1}, "check.seed"),
    ],
)
def test_raw_check_options_are_validated(kwargs, key):
    with pytest.raises(InputError) as err:
        CheckOptions(**kwargs)
    assert err.value.key == key


def test_raw_problem_that_is_valid_is_normalised():
    p = Problem(**_problem_kwargs(design_frequencies=[0.1, 1]))
    assert p.design_frequencies == (0.1, 1.0)
    q = Problem(**_problem_kwargs(design_frequencies=np.array([1, 10])))
    assert q.design_frequencies == (1.0, 10.0)


def test_frd_names_must_match_the_members():
    w = np.logspace(-1, 1, 5)
    with pytest.raises(InputError) as err:
        interop.plant_set([control.frd(1 / (s + 1), w)], names=["a", "b"])
    assert err.value.key == "names"


@pytest.mark.slow
def test_the_howto_session_runs_as_written():
    # the code block of docs/howto/python-api.md "From python-control objects", verbatim
    text = (ROOT / "docs" / "howto" / "python-api.md").read_text(encoding="utf-8")
    section = text.split("## From python-control objects", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    scope: dict = {}
    exec(compile(code, "python-api.md", "exec"), scope)  # noqa: S102 - our own docs
    assert scope["design"].status == "feasible"
    assert scope["cert"].status == "fail"
    assert isinstance(scope["C"], control.TransferFunction) and scope["F"] is None


MIMO = control.ss(-np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2)))


@pytest.mark.parametrize(
    "plants, key",
    [
        ([1 / (s + 1), MIMO], "plants[1]"),
        ([control.tf([1], [1, 0.5], 0.1)], "plants[0]"),
        ([(s + 1) ** 2 / (s + 2)], "plants[0]"),
        ([1 / (s + 1), 3.0], "plants[1]"),
        ([], "plants"),
        ([control.frd(1 / (s + 1), [1, 2]), 1 / (s + 1)], "plants"),
        ([control.frd(1 / (s + 1), [1, 2]), control.frd(1 / (s + 1), [1, 3])], "plants[1]"),
    ],
)
def test_bad_plants_name_the_member(plants, key):
    with pytest.raises(InputError) as err:
        interop.make_problem("p", plants, [1.0], [interop.spec("stability", bound=1.2)])
    assert err.value.key == key


def test_bad_family_and_options_name_the_argument():
    def bad(k):
        raise ZeroDivisionError("no")

    with pytest.raises(InputError) as err:
        interop.plant_family(bad, {"k": [1, 2]})
    assert err.value.key == "family" and "ZeroDivisionError" in err.value.reason
    with pytest.raises(InputError) as err:
        interop.plant_family(lambda k: MIMO, {"k": [1, 2]})
    assert err.value.key.startswith("family(k=1)")
    good = [1 / (s + 1)]
    stab = [interop.spec("stability", bound=1.2)]
    for kwargs, key in (
        ({"check": {"points": 3}}, "check.points"),
        ({"check": {"dots": 3}}, "check"),
        ({"solver": {"backend": "magic"}}, "solver.backend"),
        ({"controller": ("k*s", {"k": [1, 2]})}, "controller.structure"),
        ({"controller": 5}, "controller"),
    ):
        with pytest.raises(InputError) as err:
            interop.make_problem("p", good, [1.0], stab, **kwargs)
        assert err.value.key == key, kwargs
    with pytest.raises(InputError) as err:
        interop.make_problem("p", good, [1.0, -2.0], stab)
    assert err.value.key == "design_frequencies[1]"
    with pytest.raises(InputError) as err:
        interop.make_problem("p", good, [1.0], [{"kind": "stability", "bound": -1}])
    assert err.value.key == "specs[0].bound"
    with pytest.raises(InputError) as err:
        interop.make_problem("p", good, [1.0], [])
    assert err.value.key == "specs"


# -- check_design with python-control controllers ------------------------------------------


def test_check_design_accepts_a_control_tf_controller_and_prefilter():
    problem = qftsynth.load_problem(ROOT / "problems" / "toolbox_ex2.toml")
    design = qftsynth.load_design(ROOT / "problems" / "designs" / "toolbox_ex2_manual.json")
    C, F = design.to_control()
    a = qftsynth.check_design(problem, design, plants=200).to_json()
    b = qftsynth.check_design(problem, C, prefilter=F, plants=200).to_json()
    c = qftsynth.check_design(problem, control.ss(C), prefilter=control.ss(F), plants=200).to_json()
    assert a == b
    assert [r["worst_excess_db"] for r in c["specs"]] == pytest.approx(
        [r["worst_excess_db"] for r in a["specs"]], abs=1e-6
    )


@pytest.mark.parametrize(
    "controller, prefilter, key",
    [
        ("k*s", None, "controller"),
        (MIMO, None, "controller"),
        ((s + 1) ** 2 / (s + 2), None, "controller"),
        (control.tf([1], [1, 1], True), None, "controller"),
        (control.tf([0], [1, 1]), None, "controller"),
        (1 / (s + 1), control.tf([1], [1, 0.5], 0.1), "prefilter"),
        (1 / (s + 1), "F", "prefilter"),
    ],
)
def test_check_design_bad_controller_names_it(controller, prefilter, key):
    problem = qftsynth.load_problem(ROOT / "problems" / "toolbox_ex1.toml")
    with pytest.raises(InputError) as err:
        qftsynth.check_design(problem, controller, prefilter=prefilter)
    assert err.value.key == key


# -- out: to_control and c_total -----------------------------------------------------------


@pytest.mark.parametrize(
    "name", ["toolbox_ex2_synth", "toolbox_ex2_manual", "gbt_az_thesis", "gbt_el_synth"]
)
def test_to_control_has_the_design_frequency_response(name):
    design = qftsynth.load_design(ROOT / "problems" / "designs" / f"{name}.json")
    C, F = design.to_control()
    np.testing.assert_allclose(C(1j * W), design.controller.frequency_response(W), rtol=1e-10)
    if design.prefilter is None:
        assert F is None
    else:
        np.testing.assert_allclose(F(1j * W), design.prefilter.frequency_response(W), rtol=1e-10)


@pytest.mark.parametrize("name", ["gbt_az_thesis", "gbt_az_synth", "gbt_el_synth"])
def test_c_total_equals_the_checker_closed_form(name):
    design = qftsynth.load_design(ROOT / "problems" / "designs" / f"{name}.json")
    assert design.eso is not None
    ct = design.c_total()
    assert isinstance(ct, control.TransferFunction)
    # the checker's C_total is the factored numpy closed form H1'·(F_o·C_o + H2); c_total()
    # is the expanded transfer function: two independent computations of the same thing
    w = np.logspace(-2, 2, 80)
    ref = loop_response(design, np.ones((1, w.size), complex), w).C_total[0]
    np.testing.assert_allclose(ct(1j * w), ref, rtol=1e-7)
    assert interop.c_total(design) == ct or np.allclose(interop.c_total(design)(1j * w), ct(1j * w))


def test_c_total_without_eso_is_the_controller():
    d = Design(problem="p", controller=RationalFunction.from_arrays([2, 1], [1, 3]))
    np.testing.assert_allclose(d.c_total()(1j * W), d.controller.frequency_response(W))
    assert d.to_control()[1] is None


def test_eso_problem_from_python():
    prob = interop.make_problem(
        "eso_py",
        [200 / (s * (s + 3)), 150 / (s * (s + 2))],
        [0.5, 1, 3, 10],
        [interop.spec("stability", bound=1.3)],
        controller=("k*(s/z+1)/(s/p+1)", {"k": [1e-3, 1e3], "z": [0.01, 100], "p": [0.1, 1e4]}),
        eso={
            "order": 2,
            "b0": 200,
            "omega0": [1, 300],
            "spec": [{"kind": "eso_sensitivity", "bound": 0.7, "band": [1, 3]}],
        },
    )
    assert prob.eso.order == 2 and prob.eso.specs[0].kind == "eso_sensitivity"
    with pytest.raises(InputError) as err:
        interop.make_problem(
            "e",
            [1 / s],
            [1.0],
            [interop.spec("stability", bound=1.3)],
            eso={"order": 9, "b0": 1, "omega0": 1},
        )
    assert err.value.key == "eso.order"
    with pytest.raises(InputError) as err:
        interop.make_problem(
            "e", [1 / s], [1.0], [interop.spec("stability", bound=1.3)], eso={"b0": 1, "omega0": 1}
        )
    assert err.value.key == "eso.order"
