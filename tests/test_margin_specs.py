"""Gain margin, phase margin and crossover specs: the checker's margins against python-control
and closed forms, the synthesis rows' defining properties, malformed forms (exit 2 naming the
key), the three published EPFL rctoolbox problems against the collection's own evaluation, and
their synthesis (slow tier).
"""

from __future__ import annotations

import copy
import json
import math
import textwrap
import tomllib
from pathlib import Path

import control
import numpy as np
import pytest
from scipy.optimize import brentq

from qftsynth.check import check_design, checker_sample, loop_crossings
from qftsynth.cli import main
from qftsynth.design import Design, RationalFunction, load_design
from qftsynth.errors import InputError
from qftsynth.problem import load_problem, problem_from_dict
from qftsynth.specs import Spec
from qftsynth.synth.formulation import excess_db, margin_disks, margin_rows

LITERATURE = Path(__file__).resolve().parents[1] / "problems" / "literature"


def _problem(plant: str | list[str], specs: list[dict], **extra) -> object:
    src = {"models": plant} if isinstance(plant, list) else {"expr": plant}
    return problem_from_dict(
        {
            "format": "qftsynth-problem/1",
            "name": "margins",
            "plant": src,
            "frequencies": {
                "design": [0.01, 0.1, 1, 10],
                "check": {"min": 1e-4, "max": 1e3, "points": 3000},
            },
            "spec": specs,
            **extra,
        }
    )


def _design(num, den) -> Design:
    return Design(
        problem="margins",
        controller=RationalFunction.from_arrays(np.asarray(num, float), np.asarray(den, float)),
    )


MARGINS = [
    {"kind": "gain_margin", "value": 1.01},
    {"kind": "phase_margin", "value": 1},
    {"kind": "crossover", "min": 1e-3},
]


def _measured(cert) -> tuple[float, float, float]:
    """(GM dB, PM degrees, lowest crossover rad/s) of the checked loop, from the results."""
    gm, pm, wc = cert.specs
    assert (gm.unit, pm.unit, wc.unit) == ("dB", "deg", "rad/s")
    return gm.value, pm.value, wc.value


# -- the checker's margins --------------------------------------------------------------------

RATIONAL_LOOPS = [
    # (plant, controller num, den): a type-1 loop; a lead on a third-order lag; a lightly damped
    # resonance lifting |L| above 1 again (three gain crossovers)
    ("1/(s*(s + 1)*(s + 2))", [2.0], [1.0]),
    ("1/((s + 1)*(s + 2)*(s + 3))", [10.0, 20.0], [1 / 20, 1.0]),
    ("25/(s*(s + 1)*(s^2 + 0.5*s + 25))", [3.0], [1.0]),
]


@pytest.mark.parametrize("plant, num, den", RATIONAL_LOOPS)
def test_margins_agree_with_python_control(plant, num, den):
    problem = _problem(plant, MARGINS)
    cert = check_design(problem, _design(num, den))
    assert cert.stable
    gm_db, pm, wc = _measured(cert)
    m = problem.plant.rational_models()[0]
    loop = control.tf(np.polymul(m.num, num), np.polymul(m.den, den))
    gm, pm_ref, _, _, _, _ = control.stability_margins(loop)
    assert gm_db == pytest.approx(abs(20 * math.log10(gm)), abs=1e-6)
    assert pm == pytest.approx(abs(pm_ref), abs=1e-6)
    # the lowest crossover: every crossing of |L| = 1 that python-control finds, the first one
    wcs = control.stability_margins(loop, returnall=True)[4]
    assert wc == pytest.approx(float(np.min(wcs)), rel=1e-7)


def test_a_sensor_is_part_of_the_loop():
    problem = _problem("1/(s*(s + 1))", MARGINS, sensor={"expr": "1/(0.1*s + 1)"})
    cert = check_design(problem, _design([2.0], [1.0]))
    gm_db, pm, _ = _measured(cert)
    gm, pm_ref, *_ = control.stability_margins(control.tf([2.0], [0.1, 1.1, 1.0, 0.0]))
    assert gm_db == pytest.approx(20 * math.log10(gm), abs=1e-6)
    assert pm == pytest.approx(pm_ref, abs=1e-6)


def test_margins_of_integrator_with_delay_closed_form():
    # L = k e^{-Ts}/s: |L| = 1 at w = k, PM = 90° - kT; -180° first at w = pi/(2T), GM = pi/(2kT)
    k, T = 0.5, 1.0
    cert = check_design(_problem(f"exp(-{T}*s)/s", MARGINS), _design([k], [1.0]))
    assert cert.stable
    gm_db, pm, wc = _measured(cert)
    assert wc == pytest.approx(k, rel=1e-9)
    assert pm == pytest.approx(90 - math.degrees(k * T), abs=1e-6)
    assert gm_db == pytest.approx(20 * math.log10(math.pi / (2 * k * T)), abs=1e-6)
    assert cert.specs[0].at_omega == pytest.approx(math.pi / (2 * T), rel=1e-9)


def test_margins_of_first_order_lag_with_delay_closed_form():
    # L = K e^{-Ts}/(tau s + 1): w_c = sqrt(K^2 - 1)/tau exactly, the phase crossover where
    # atan(tau w) + T w = pi (solved here with brentq on the closed form)
    K, tau, T = 3.0, 2.0, 0.3
    cert = check_design(_problem(f"exp(-{T}*s)/({tau}*s + 1)", MARGINS), _design([K], [1.0]))
    assert cert.stable
    gm_db, pm, wc = _measured(cert)
    w_c = math.sqrt(K * K - 1) / tau
    w_p = brentq(lambda w: math.atan(tau * w) + T * w - math.pi, 0.1, 100, xtol=1e-14)
    assert wc == pytest.approx(w_c, rel=1e-9)
    assert pm == pytest.approx(180 - math.degrees(math.atan(tau * w_c) + T * w_c), abs=1e-6)
    assert gm_db == pytest.approx(20 * math.log10(math.hypot(1, tau * w_p) / K), abs=1e-6)


def test_crossings_are_refined_beyond_a_coarse_grid():
    k, T = 0.7, 0.4
    # about 13 % between points; the delay's phase step stays below 180° up to the end
    w = np.logspace(-2, math.log10(30), 60)

    def evaluate(x):
        x = np.asarray(x, float)
        return (k * np.exp(-1j * x * T) / (1j * x))[None, :]

    c = loop_crossings(evaluate, w, phase_floor=0.0)[0]
    assert c.gain_omega[0] == pytest.approx(k, rel=1e-9)
    assert c.phase_omega[0] == pytest.approx(math.pi / (2 * T), rel=1e-9)
    assert c.phase_gain[0] == pytest.approx(k * 2 * T / math.pi, rel=1e-9)
    # every further -180° crossing, (2n + 1/2)·pi/T, up to the grid end
    n = np.arange(c.phase_omega.size)
    assert np.allclose(c.phase_omega, (2 * n + 0.5) * math.pi / T, rtol=1e-9)


def test_a_touch_of_unit_gain_between_grid_points_is_found():
    # |L| peaks at 1.03 between the points 1.0 and 1.1 of the grid: the grid alone sees no
    # gain crossover at all
    w = np.array([0.5, 0.7, 0.9, 1.0, 1.1, 1.3, 1.6])

    def evaluate(x):
        lx = np.log(np.asarray(x, float))
        f = -0.03 + 0.06 * np.exp(-(((lx - math.log(1.02)) / 0.02) ** 2))
        return (np.exp(f) * np.exp(-2.0j))[None, :]

    assert np.all(np.abs(evaluate(w)) < 1)
    c = loop_crossings(evaluate, w, phase_floor=math.inf)[0]
    assert c.gain_omega.size == 2
    for x in c.gain_omega:
        assert abs(evaluate(np.array([x]))[0, 0]) == pytest.approx(1.0, abs=1e-9)
    assert c.gain_omega[0] < 1.02 < c.gain_omega[1]


def test_a_gain_reduction_margin_counts():
    # a conditionally stable loop, three integrators and two zeros: its crossing of -180° with
    # |L| > 1 counts for the gain margin (the loop goes unstable when its gain drops by that
    # factor), as in python-control
    plant = "(s + 0.05)^2/(s^3*(s/20 + 1))"
    problem = _problem(plant, MARGINS)
    num, den = problem.plant.rational_models()[0].num, problem.plant.rational_models()[0].den
    k = 2.0
    cert = check_design(problem, _design([k], [1.0]))
    assert cert.stable
    gm, pm, _, _, _, _ = control.stability_margins(control.tf(k * num, den))
    assert cert.specs[0].value == pytest.approx(abs(20 * math.log10(gm)), abs=1e-6)
    assert gm < 1  # python-control's closest crossing is a gain reduction
    assert "gain-reduction" in cert.specs[0].note


def test_crossover_max_and_no_crossover_from_above():
    # k/(s + 1): |L| > 1 up to sqrt(k^2 - 1); with k < 1 there is no crossover at all
    specs = [{"kind": "crossover", "min": 0.5, "max": 2.0}]
    cert = check_design(_problem("1/(s + 1)", specs), _design([3.0], [1.0]))
    r = cert.specs[0]
    w_c = math.sqrt(8)
    assert r.value == pytest.approx(w_c, rel=1e-9)
    assert r.worst_excess_db == pytest.approx(20 * math.log10(w_c / 2.0), abs=1e-7)
    assert r.excess == pytest.approx(w_c - 2.0, rel=1e-7) and not r.met
    cert = check_design(_problem("1/(s + 1)", specs), _design([0.5], [1.0]))
    r = cert.specs[0]
    assert not r.met and "already at the lowest" in r.note


def test_a_crossover_bound_beyond_what_can_be_checked_is_not_verified():
    # a discrete controller (Ts = 0.1 s) is checked up to 0.8·pi/Ts = 25.1 rad/s: a bound of
    # 100 rad/s cannot be verified, and is not counted as met
    specs = [{"kind": "crossover", "max": 100.0}, {"kind": "crossover", "max": 5.0}]
    design = Design(
        problem="margins", controller=RationalFunction.from_arrays([0.1], [1.0, -1.0], dt=0.1)
    )  # 0.1/(z - 1), about 1/s
    cert = check_design(_problem("1/(s + 1)", specs), design)
    far, near = cert.specs
    assert not far.met and "not verified" in far.note and math.isnan(far.worst_excess_db)
    assert near.met and near.value == pytest.approx(0.786, abs=0.01)


def test_per_model_crossover_bounds_name_the_model():
    specs = [{"kind": "crossover", "min": [0.5, 3.0]}]
    problem = _problem(["1/s", "2/s"], specs)
    cert = check_design(problem, _design([1.0], [1.0]))
    r = cert.specs[0]
    # model 0 crosses at 1 (bound 0.5: met), model 1 at 2 (bound 3: 20 log10(3/2) short)
    assert r.at_plant_index == 1 and r.at_plant == checker_sample(problem).labels[1]
    assert r.value == pytest.approx(2.0, rel=1e-9) and not r.met
    assert r.worst_excess_db == pytest.approx(20 * math.log10(1.5), abs=1e-7)


def test_certificate_json_carries_signed_excess_in_the_spec_unit(tmp_path, capsys):
    prob = tmp_path / "p.toml"
    prob.write_text(GOOD)
    des = tmp_path / "d.json"
    des.write_text(json.dumps(DESIGN))
    code = main(["check", str(prob), str(des), "--json"])
    out = json.loads(capsys.readouterr().out)
    gm, pm, wc = out["specs"]
    assert code == (0 if all(x["met"] for x in out["specs"]) else 1)
    assert (gm["unit"], pm["unit"], wc["unit"]) == ("dB", "deg", "rad/s")
    assert pm["excess"] == pytest.approx(45 - pm["value"])
    assert pm["worst_excess_db"] == pytest.approx(20 * math.log10(45 / pm["value"]))
    assert gm["excess"] == pytest.approx(gm["worst_excess_db"])
    for s in (gm, pm, wc):
        assert s["at_plant"] == "nominal" and s["at_omega"] > 0


# -- the synthesis rows -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "kind, value",
    [
        ("gain_margin", 2.0),
        ("gain_margin", 3.0),
        ("gain_margin", 1.03),
        ("phase_margin", 60.0),
        ("phase_margin", 2.0),
    ],
)
def test_margin_disks_cover_the_segment_or_arc_up_to_its_end_points(kind, value):
    spec = Spec(kind=kind, value=value)
    c, r = margin_disks(spec)
    if kind == "gain_margin":
        ends = np.array([-1 / value, -value])
        t = np.linspace(0, 1, 20001)[1:-1]
        pts = -np.exp(np.log(1 / value) + t * 2 * np.log(value))
    else:
        phi = math.radians(value)
        ends = np.exp(1j * np.array([math.pi - phi, math.pi + phi]))
        pts = np.exp(1j * (math.pi - phi + np.linspace(0, 2 * phi, 20001)[1:-1]))
    dist = np.abs(pts[:, None] - c[None, :]) - r[None, :]
    assert np.all(dist.min(axis=1) < 0)  # every inner point inside an open disk
    end = np.abs(ends[:, None] - c[None, :]) - r[None, :]
    assert np.all(end.min(axis=1) >= -1e-12)  # the end points are allowed
    assert np.all(np.abs(end.min(axis=1)) < 1e-12)  # ... and on a disk's boundary


def _rows_ok(spec, L, omega) -> bool:
    # the rows of one loop written with X = L, Y = 1 on the plant template P = 1
    rows = margin_rows(spec, 0, np.ones((1, omega.size), complex), omega)
    return bool(np.max(excess_db(rows, L, np.ones(omega.size, complex))) <= 0)


def test_margin_rows_are_sufficient_and_close_to_the_exact_margin():
    # L = k e^{-s}/s: GM >= 2 and PM >= 45° both hold exactly for k <= pi/4
    omega = np.logspace(-3, 2, 5000)
    specs = [Spec(kind="gain_margin", value=2.0), Spec(kind="phase_margin", value=45.0)]
    ks = np.linspace(0.5, 1.0, 101)
    ok_rows, ok_exact = [], []
    for k in ks:
        L = k * np.exp(-1j * omega) / (1j * omega)
        ok_rows.append(all(_rows_ok(s, L, omega) for s in specs))
        c = loop_crossings(
            lambda w, k=k: (k * np.exp(-1j * w) / (1j * w))[None, :],
            omega,
            L[None, :],
            phase_floor=1 / 8,
        )[0]
        ok_exact.append(
            c.gain_margin_db()[0] >= 20 * math.log10(2) - 1e-9
            and c.phase_margin_deg()[0] >= 45 - 1e-9
        )
    ok_rows, ok_exact = np.array(ok_rows), np.array(ok_exact)
    assert np.all(ok_exact[ok_rows])  # rows met => margins met
    assert ks[ok_exact].max() == pytest.approx(math.pi / 4, abs=0.006)
    # not needlessly conservative: within 3 % of the largest exact gain (0.9° of phase margin,
    # 0.2 dB of gain margin on this loop)
    assert ks[ok_rows].max() >= 0.97 * ks[ok_exact].max()


def test_crossover_rows_are_the_crossover_bound():
    omega = np.logspace(-3, 2, 2001)
    spec = Spec(
        kind="crossover",
        crossover=Spec.from_mapping({"kind": "crossover", "min": 0.3, "max": 3.0}).crossover,
    )
    for k, expected in ((0.29, False), (0.31, True), (2.9, True), (3.1, False)):
        L = k / (1j * omega)  # crossover exactly at k
        assert _rows_ok(spec, L, omega) is expected, k


# -- malformed forms ----------------------------------------------------------------------------

GOOD = textwrap.dedent("""
    format = "qftsynth-problem/1"
    name = "m1"
    [plant]
    expr = "exp(-s)/(s + 1)^3"
    [frequencies]
    design = [0.01, 0.1, 1]
    [[spec]]
    kind = "gain_margin"
    value = 2
    [[spec]]
    kind = "phase_margin"
    value = 45
    [[spec]]
    kind = "crossover"
    min = 0.05
    [controller]
    structure = "kp + ki/s"
    params = { kp = [0.01, 10], ki = [0.001, 10] }
""")
MODELS = GOOD.replace(
    'expr = "exp(-s)/(s + 1)^3"', 'models = ["exp(-s)/(s + 1)^3", "exp(-2*s)/(s + 1)^3"]'
)
DESIGN = {
    "format": "qftsynth-design/1",
    "problem": "m1",
    "controller": {"num": [0.2, 0.1], "den": [1, 0]},
}


def _variant(old: str, new: str, base: str = GOOD) -> str:
    assert old in base, old
    return base.replace(old, new, 1)


MALFORMED = [
    ("negative gain margin", _variant("value = 2", "value = -2"), "spec[0].value"),
    ("gain margin of one", _variant("value = 2", "value = 1"), "spec[0].value"),
    (
        "negative gain margin in dB",
        _variant("value = 2", 'value = -6\nunit = "db"'),
        "spec[0].value",
    ),
    ("gain margin unit", _variant("value = 2", 'value = 2\nunit = "percent"'), "spec[0].unit"),
    ("gain margin not a number", _variant("value = 2", 'value = "two"'), "spec[0].value"),
    ("gain margin missing value", _variant("value = 2\n", ""), "spec[0].value"),
    ("negative phase margin", _variant("value = 45", "value = -45"), "spec[1].value"),
    ("phase margin above 180", _variant("value = 45", "value = 200"), "spec[1].value"),
    ("phase margin with a unit", _variant("value = 45", 'value = 45\nunit = "db"'), "spec[1].unit"),
    ("margin with a band", _variant("value = 45", "value = 45\nband = [0, 10]"), "spec[1].band"),
    ("margin with a bound", _variant("value = 2", "value = 2\nbound = 1.2"), "spec[0].bound"),
    ("crossover min above max", _variant("min = 0.05", "min = 0.5\nmax = 0.1"), "spec[2].min"),
    ("crossover negative", _variant("min = 0.05", "min = -0.05"), "spec[2].min"),
    ("crossover without bounds", _variant("min = 0.05\n", ""), "spec[2].min"),
    ("crossover with value", _variant("min = 0.05", "min = 0.05\nvalue = 3"), "spec[2].value"),
    (
        "crossover list on a single plant",
        _variant("min = 0.05", "min = [0.05, 0.1]"),
        "spec[2].min",
    ),
    (
        "crossover list of the wrong length",
        _variant("min = 0.05", "min = [0.05, 0.1, 0.2]", MODELS),
        "spec[2].min",
    ),
    (
        "crossover max list of the wrong length",
        _variant("min = 0.05", "max = [5, 6, 7]", MODELS),
        "spec[2].max",
    ),
    (
        "crossover list element",
        _variant("min = 0.05", 'min = [0.05, "x"]', MODELS),
        "spec[2].min[1]",
    ),
    (
        "crossover per-model min above max",
        _variant("min = 0.05", "min = [0.05, 0.5]\nmax = [1, 0.4]", MODELS),
        "spec[2].min",
    ),
    ("unknown margin key", _variant("value = 45", "value = 45\nvalu = 3"), "spec[1].valu"),
    (
        "margin with disk uncertainty",
        _variant(
            'expr = "exp(-s)/(s + 1)^3"',
            'expr = "exp(-s)/(s + 1)^3"\nuncertainty = { kind = "multiplicative", weight = "0.1" }',
        ),
        "spec[0].kind",
    ),
    (
        "margin with a sampled-data controller",
        _variant("params = { kp", "dt = 0.1\nparams = { kp"),
        "spec[0].kind",
    ),
    ("margin with an ESO", GOOD + "\n[eso]\norder = 1\nb0 = 1\nomega0 = 4\n", "spec[0].kind"),
]


@pytest.mark.parametrize("label, text, key", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_margin_spec_exits_2_naming_the_key(check_exits_2, label, text, key):
    prob, err = check_exits_2(text, DESIGN)
    assert f"{prob}: {key}:" in err, err


def test_the_good_variants_load_and_round_trip():
    for text in (GOOD, MODELS.replace("min = 0.05", "min = [0.05, 0.1]\nmax = 10")):
        data = tomllib.loads(text)
        p = problem_from_dict(data)
        again = problem_from_dict({**data, "spec": [s.to_json() for s in p.specs]})
        assert again.specs == p.specs


def test_python_built_spec_is_validated():
    with pytest.raises(InputError):
        Spec(kind="phase_margin", value=0.0)
    with pytest.raises(InputError):
        Spec(kind="gain_margin", value=2.0, band=(0.0, 1.0))
    with pytest.raises(InputError):
        Spec(kind="stability", bound=None, value=2.0)


# -- the published problems against the collection's evaluation --------------------------------

AGREE_DB, AGREE_DEG = 0.05, 0.05


def _check_published(name: str, design: str):
    problem = load_problem(LITERATURE / f"{name}.toml")
    cert = check_design(problem, load_design(LITERATURE / "designs" / f"{design}.json"))
    assert cert.stable
    return cert


# name, design, (GM excess dB, PM excess degrees, crossover excess dB) as the collection's
# "independent evaluation" states them (worst over the models), and its verdict
PUBLISHED = [
    (
        "rct-gphc-third-order-delay-pid",
        "rct-gphc-third-order-delay-pid_published",
        (-0.57, -0.22, -0.05),
        True,
    ),
    (
        "rct-gphc-integrating-delay-pid",
        "rct-gphc-integrating-delay-pid_published",
        (-0.20, -0.81, -0.84),
        True,
    ),
    (
        "rct-gphc-integrating-delay-pid",
        "rct-gphc-integrating-delay-pid_published_kb",
        (-0.15, 5.79, 0.49),
        False,
    ),
    # K_e against the script's bounds 0.19 / 0.007 / 0.071: G1's GM, G1's PM, G3's crossover
    (
        "rct-gphc-three-delay-models-pid",
        "rct-gphc-three-delay-models-pid_published",
        (-0.06, -5.69, -0.12),
        True,
    ),
]


@pytest.mark.parametrize("name, design, figures, verdict", PUBLISHED, ids=[p[1] for p in PUBLISHED])
def test_published_design_lands_on_the_collection_evaluation(name, design, figures, verdict):
    cert = _check_published(name, design)
    gm, pm, wc = cert.specs
    assert gm.worst_excess_db == pytest.approx(figures[0], abs=AGREE_DB)
    assert pm.excess == pytest.approx(figures[1], abs=AGREE_DEG)
    assert wc.worst_excess_db == pytest.approx(figures[2], abs=AGREE_DB)
    assert cert.passed is verdict


# the collection's per-model table: (GM, PM, crossover) of each model for K_m and K_e, the
# crossover against both sets of bounds (compiled manual 0.2 / 0.01 / 0.07, script 0.19 / 0.007
# / 0.071); GM in dB, PM in degrees, crossover in dB
PER_MODEL = {
    "km": [(0.006, -2.85, 0.76), (-16.1, -30.4, 1.65), (-13.5, -0.88, -0.65)],
    "ke": [(-0.06, -5.69, -0.15), (-15.9, -31.1, -0.23), (-15.0, -6.67, -0.12)],
    "ke_manual": [0.30, 2.87, -0.24],
}
MANUAL_BOUNDS, SCRIPT_BOUNDS = (0.2, 0.01, 0.07), (0.19, 0.007, 0.071)


@pytest.mark.parametrize("model", [0, 1, 2])
def test_three_models_per_model_figures(model):
    data = tomllib.loads((LITERATURE / "rct-gphc-three-delay-models-pid.toml").read_text())
    data = copy.deepcopy(data)
    data["plant"] = {"models": [data["plant"]["models"][model]]}
    name = "rct-gphc-three-delay-models-pid_published"
    for design, bounds, key in (
        (f"{name}_km", MANUAL_BOUNDS, "km"),
        (name, SCRIPT_BOUNDS, "ke"),
        (name, MANUAL_BOUNDS, "ke_manual"),
    ):
        data["spec"][2] = {"kind": "crossover", "min": bounds[model]}
        cert = check_design(
            problem_from_dict(data), load_design(LITERATURE / "designs" / f"{design}.json")
        )
        assert cert.stable
        gm, pm, wc = cert.specs
        if key == "ke_manual":
            assert wc.worst_excess_db == pytest.approx(PER_MODEL[key][model], abs=AGREE_DB)
            continue
        g, p, c = PER_MODEL[key][model]
        assert gm.worst_excess_db == pytest.approx(g, abs=AGREE_DB)
        assert pm.excess == pytest.approx(p, abs=AGREE_DEG)
        assert wc.worst_excess_db == pytest.approx(c, abs=AGREE_DB)


# -- synthesis of the three published problems -------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(
    "name",
    [
        "rct-gphc-third-order-delay-pid",
        "rct-gphc-integrating-delay-pid",
        "rct-gphc-three-delay-models-pid",
    ],
)
def test_published_problem_is_synthesised_and_certified(name):
    from qftsynth.synth.driver import run_synthesis

    problem = load_problem(LITERATURE / f"{name}.toml")
    result = run_synthesis(problem, time_limit=120)  # raises NotFoundError otherwise
    assert result.design.status == "feasible"
    cert = result.certificate
    assert cert.passed and cert.stable
    assert all(r.met for r in cert.specs)
    # an independent re-check with another seed and a denser grid agrees
    again = check_design(problem, result.design, seed=7, points=8000)
    assert again.passed
    # the source's objective: at least the published design's low-frequency (integral) gain
    published = load_design(LITERATURE / "designs" / f"{name}_published.json")
    w = np.array([problem.design_frequencies[0]])
    ours = abs(result.design.controller.frequency_response(w)[0])
    theirs = abs(published.controller.frequency_response(w)[0])
    assert ours >= theirs * 10 ** (-0.05 / 20)


@pytest.mark.parametrize(
    "raw", [{"kind": "gain_margn", "value": 2}, {"kind": "steady_state_eror", "input": "ramp"}]
)
def test_a_misspelt_kind_is_reported_against_kind_with_every_kind_listed(raw):
    # its own keys (value, input) are unknown to the frequency-domain kinds: the kind must be
    # what the error names, with the time-domain kinds among those offered
    from qftsynth.errors import InputError
    from qftsynth.specs import Spec

    with pytest.raises(InputError) as err:
        Spec.from_mapping(raw)
    assert err.value.key == "kind" and "unknown spec kind" in str(err.value)
    assert "step" in str(err.value) and "steady_state_error" in str(err.value)
    assert "gain_margin" in str(err.value)
