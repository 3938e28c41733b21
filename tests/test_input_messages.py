"""Input messages a new user's trial found wanting: an unknown key names its close match, an
empty or bad CSV cell names file, line and column, a repeated FRD ``ignore`` entry is refused,
and ``qftsynth check`` counts every plant once (a fixed plant is one plant).

Every malformed file goes through ``qftsynth check``: exit 2, one line ``FILE: key: reason``,
no traceback, nothing written (the ``check_exits_2`` fixture of conftest.py).
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from qftsynth.check import check_design, checker_sample
from qftsynth.cli import main
from qftsynth.design import Design, RationalFunction
from qftsynth.errors import InputError
from qftsynth.plants import PlantSet
from qftsynth.problem import problem_from_dict
from qftsynth.specs import Spec

GOOD = textwrap.dedent("""
    format = "qftsynth-problem/1"
    name = "t1"
    [plant]
    expr = "k/(s*(s+a))"
    params = { k = [1, 10], a = [1, 5] }
    [frequencies]
    design = [0.1, 1, 10]
    [[spec]]
    kind = "stability"
    bound = 1.2
    [controller]
    structure = "k*(s/z+1)/(s/p+1)"
    params = { k = [1, 1e4], z = [0.1, 100], p = [1, 1e3] }
""")

DESIGN = {
    "format": "qftsynth-design/1",
    "problem": "t1",
    "controller": {"num": [10, 10], "den": [0.01, 1]},
}


def _variant(old: str, new: str) -> str:
    assert old in GOOD, old
    return GOOD.replace(old, new, 1)


def _spec(extra: str) -> str:
    return GOOD + "\n[[spec]]\n" + textwrap.dedent(extra)


# -- 1. unknown keys: the allowed keys and a close match -------------------------------------

TYPOS = [
    # (label, problem text, key named, the suggestion, an allowed key the list must keep)
    (
        "top level",
        _variant("[frequencies]", "[frequncies]"),
        "frequncies",
        "frequencies",
        "controller",
    ),
    (
        "plant",
        _variant(
            "params = { k = [1, 10], a = [1, 5] }",
            "params = { k = [1, 10], a = [1, 5] }\nsampels = 3",
        ),
        "plant.sampels",
        "samples",
        "random",
    ),
    (
        "frequencies",
        _variant("design = [0.1, 1, 10]", "design = [0.1, 1, 10]\ndesing = [1]"),
        "frequencies.desing",
        "design",
        "check",
    ),
    ("spec", _variant("bound = 1.2", "bund = 1.2"), "spec[0].bund", "bound", "upper"),
    (
        "solver",
        GOOD + '\n[solver]\nbackand = "convex"\n',
        "solver.backand",
        "backend",
        "time_limit",
    ),
    (
        "weight table",
        _variant("bound = 1.2", 'bound = { tabel = "w.csv" }'),
        "spec[0].bound.tabel",
        "table",
        "unit",
    ),
    ("margin kind", _spec('kind = "gain_margin"\nvalu = 6\n'), "spec[1].valu", "value", "unit"),
    (
        "step kind",
        _spec('kind = "step"\novershot = 0.2\nsettling_time = 3\n'),
        "spec[1].overshot",
        "overshoot",
        "settling_time",
    ),
    (
        "disturbance_step kind",
        _spec(
            'kind = "disturbance_step"\ndisturbance = "1/(s+1)"\n'
            'signal = "output"\nlimit = 1\nhorizn = 5\n'
        ),
        "spec[1].horizn",
        "horizon",
        "safety",
    ),
    (
        "controller parameter",
        _variant("p = [1, 1e3] }", "p = [1, 1e3], pp = [1, 2] }"),
        "controller.params.pp",
        "p",
        "z",
    ),
    (
        "controller initial",
        _variant("p = [1, 1e3] }", "p = [1, 1e3] }\ninitial = { zz = 1 }"),
        "controller.initial.zz",
        "z",
        "k",
    ),
    (
        "plant parameter",
        _variant("a = [1, 5] }", "a = [1, 5], aa = 2 }"),
        "plant.params.aa",
        "a",
        "k",
    ),
    (
        "auto controller",
        _variant(
            'structure = "k*(s/z+1)/(s/p+1)"\n'
            "params = { k = [1, 1e4], z = [0.1, 100], p = [1, 1e3] }",
            'structure = "auto"\nparams = { gian = [1, 10], frequency = [0.1, 10] }',
        ),
        "controller.params.gian",
        "gain",
        "frequency",
    ),
]


@pytest.mark.parametrize("label, text, key, match, kept", TYPOS, ids=[t[0] for t in TYPOS])
def test_unknown_key_names_its_close_match_and_keeps_the_list(
    check_exits_2, label, text, key, match, kept
):
    prob, err = check_exits_2(text, DESIGN)
    assert f"{prob}: {key}: " in err, err
    assert f"did you mean {match!r}?" in err, err
    assert kept in err, err  # what is allowed is still listed, not only the guess


def test_unknown_key_far_from_every_allowed_key_gets_no_guess(check_exits_2):
    _, err = check_exits_2(_variant('name = "t1"', 'name = "t1"\nzzz = 3'), DESIGN)
    assert "zzz: unknown key (expected one of format, name" in err, err
    assert "did you mean" not in err


def test_a_key_of_another_spec_kind_is_misplaced_not_misspelt(check_exits_2):
    # bound is a key of the frequency-domain kinds, not a typo of band: no guess
    _, err = check_exits_2(
        _spec('kind = "step"\novershoot = 0.2\nsettling_time = 3\nbound = 2\n'), DESIGN
    )
    assert "spec[1].bound: unknown key for kind step (expected one of band" in err, err
    assert "did you mean" not in err


def test_unknown_key_through_the_python_api_names_its_match():
    with pytest.raises(InputError, match=r"did you mean 'upper'\?") as e:
        Spec.from_mapping({"kind": "tracking", "uper": 1})
    assert e.value.key == "uper" and "expected one of" in e.value.reason


@pytest.mark.parametrize(
    "text, key, match",
    [
        (GOOD + '\n[solver]\nbackend = "convx"\n', "solver.backend", "convex"),
        (GOOD + '\n[objective]\nkind = "min_hf_gian"\n', "objective.kind", "min_hf_gain"),
        (_variant('kind = "stability"', 'kind = "stabilty"'), "spec[0].kind", "stability"),
    ],
    ids=["backend", "objective", "spec kind"],
)
def test_unknown_name_values_name_their_close_match(check_exits_2, text, key, match):
    _, err = check_exits_2(text, DESIGN)
    assert f"{key}: " in err and f"did you mean {match!r}?" in err, err
    assert "expected one of" in err, err


# -- 2. and 3. measured-data CSVs: the cell's line and column; a repeated ignore entry -------

HEADER = "w_rad_s,f_Hz,W2,a_re,a_im,b_re,b_im"
ROWS = ["1,0.16,2,1,0,2,0", "2,0.32,2,0.5,-0.5,1,-1", "4,0.64,2,0.2,-0.4,0.4,-0.8"]
FRD = '{ file = "m.csv", omega = "w_rad_s", ignore = ["f_Hz", "W2"] }'


def _frd_problem(tmp_path: Path, rows: list[str], frd: str = FRD, bound: str = "1.2") -> str:
    (tmp_path / "m.csv").write_text("\n".join([HEADER, *rows]) + "\n")
    return textwrap.dedent(f"""
        format = "qftsynth-problem/1"
        name = "t1"
        [plant]
        frd = {frd}
        [frequencies]
        design = [2]
        [[spec]]
        kind = "stability"
        bound = {bound}
        [controller]
        structure = "k"
        params = {{ k = [0.1, 10] }}
    """)


ONE = {"format": "qftsynth-design/1", "problem": "t1", "controller": {"num": [1.0], "den": [1.0]}}


@pytest.mark.parametrize(
    "row, reason",
    [
        ("2,0.32,2,0.5,,1,-1", "empty cell in column 5 ('a_im')"),
        ("2,0.32,2,0.5,-0.5,1, ", "empty cell in column 7 ('b_im')"),
        ("2,0.32,2,0.5,x,1,-1", "non-numeric value 'x' in column 5 ('a_im')"),
        ("2,0.32,2,nan,-0.5,1,-1", "non-finite value 'nan' in column 4 ('a_re')"),
        (",0.32,2,0.5,-0.5,1,-1", "empty cell in column 1 ('w_rad_s')"),
    ],
    ids=["empty", "blank", "non-numeric", "non-finite", "empty frequency"],
)
def test_bad_frd_cell_names_file_line_and_column(check_exits_2, tmp_path, row, reason):
    text = _frd_problem(tmp_path, [ROWS[0], row, ROWS[2]])
    prob, err = check_exits_2(text, ONE)
    # PROBLEM FILE: plant.frd: DATA FILE: line: column and reason
    assert f"{prob}: plant.frd: {tmp_path / 'm.csv'}: line 3: {reason}" in err, err


def test_bad_cell_of_the_plain_frd_layout_names_its_column(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("omega,a_re,a_im\n1,1,0\n2,,1\n4,0.5,0.5\n")
    with pytest.raises(InputError) as e:
        PlantSet.from_csv(f)
    assert e.value.file == str(f) and e.value.key == "line 3"
    assert e.value.reason == "empty cell in column 2 ('a_re')"


def test_ignored_columns_are_not_read(tmp_path):
    # an ignored column is not plant data: a gap or a note in it does not refuse the plant
    f = tmp_path / "m.csv"
    f.write_text("\n".join([HEADER, "1,,2,1,0,2,0", "2,n/a,2,0.5,-0.5,1,-1", ROWS[2]]) + "\n")
    ps = PlantSet.from_csv(f, omega="w_rad_s", ignore=["f_Hz", "W2"])
    assert ps.labels == ("a", "b")
    np.testing.assert_allclose(
        ps.response(np.array([1.0, 4.0])), [[1, 0.2 - 0.4j], [2, 0.4 - 0.8j]]
    )


def test_duplicate_ignore_entry_is_refused(check_exits_2, tmp_path):
    frd = '{ file = "m.csv", omega = "w_rad_s", ignore = ["f_Hz", "W2", "f_Hz"] }'
    prob, err = check_exits_2(_frd_problem(tmp_path, ROWS, frd), ONE)
    assert f"{prob}: plant.frd.ignore[2]: duplicate entry 'f_Hz' (already at index 0)" in err, err
    assert "m.csv" not in err  # a slip in the problem file: the data file is not read


def test_duplicate_ignore_entry_is_refused_by_the_reader(tmp_path):
    f = tmp_path / "m.csv"
    f.write_text("\n".join([HEADER, *ROWS]) + "\n")
    with pytest.raises(InputError, match="duplicate entry 'W2'") as e:
        PlantSet.from_csv(f, omega="w_rad_s", ignore=["W2", "f_Hz", "W2"])
    assert e.value.key == "ignore[2]" and e.value.file == str(f)


def test_misspelt_frd_column_names_its_match(check_exits_2, tmp_path):
    frd = '{ file = "m.csv", omega = "w_rad_s", ignore = ["f_hz", "W2"] }'
    _, err = check_exits_2(_frd_problem(tmp_path, ROWS, frd), ONE)
    # the key in the problem file, then the data file whose header it is checked against
    assert (
        f"plant.frd.ignore[0]: {tmp_path / 'm.csv'}: no column 'f_hz' in the header; "
        "did you mean 'f_Hz'?"
    ) in err, err


@pytest.mark.parametrize(
    "table, bound, reason",
    [
        (
            "w,m\n0.001,1\n# a comment\n1,\n1000,2\n",
            '{ table = "w.csv" }',
            "line 4: empty cell in column 2 ('m')",
        ),
        (
            "w,m\n0.001,1\n1,inf\n1000,2\n",
            '{ table = "w.csv" }',
            "line 3: non-finite value 'inf' in column 2 ('m')",
        ),
        (
            "w,m\n0.001,1\n,1\n1000,2\n",
            '{ table = "w.csv" }',
            "line 3: empty cell in column 1 ('w')",
        ),
        (
            "f,w,bound\n1,0.001,1\n2,1,\n3,1000,2\n",
            '{ table = "w.csv", omega = "w", column = "bound" }',
            "line 3: empty cell in column 3 ('bound')",
        ),
    ],
    ids=["two columns", "non-finite", "empty frequency", "named column"],
)
def test_bad_weight_table_cell_names_file_line_and_column(
    check_exits_2, tmp_path, table, bound, reason
):
    (tmp_path / "w.csv").write_text(table)
    prob, err = check_exits_2(_variant("bound = 1.2", f"bound = {bound}"), DESIGN)
    assert f"{prob}: spec[0].bound.table: weight table 'w.csv', {reason}" in err, err


def test_weight_table_cell_outside_the_named_columns_is_not_read(tmp_path):
    # a wide CSV's other columns (here an empty f) are not the bound's
    (tmp_path / "w.csv").write_text("f,w,bound\n,0.001,1\n2,1000,2\n")
    data = _dict()
    data["spec"][0]["bound"] = {"table": "w.csv", "omega": "w", "column": "bound"}
    p = problem_from_dict(data, base=tmp_path)
    assert p.specs[0].bound.value.magnitude == (1.0, 2.0)


# -- 4. a plant is counted once ---------------------------------------------------------------

FIXED = _variant(
    'expr = "k/(s*(s+a))"\nparams = { k = [1, 10], a = [1, 5] }', 'expr = "10/(s*(s+1))"'
)


def _dict(plant: dict | None = None) -> dict:
    return {
        "format": "qftsynth-problem/1",
        "name": "t1",
        "plant": plant or {"expr": "10/(s*(s+1))"},
        "frequencies": {"design": [0.1, 1, 10]},
        "spec": [{"kind": "stability", "bound": 1.2}],
        "controller": {"structure": "k", "params": {"k": [0.1, 10]}},
    }


def test_fixed_plant_check_reports_one_plant(tmp_path, capsys):
    prob = tmp_path / "p.toml"
    prob.write_text(FIXED)
    des = tmp_path / "d.json"
    des.write_text(json.dumps(DESIGN))
    assert main(["check", str(prob), str(des), "--json"]) == 0
    cert = json.loads(capsys.readouterr().out)
    assert cert["plants_checked"] == 1, cert


def test_fixed_unstable_plant_is_one_unstable_plant():
    # 1/(s-1) with unit feedback gain 0.5: one unstable loop, not the nominal twice
    p = problem_from_dict(_dict({"expr": "1/(s-1)"}))
    d = Design(problem="t1", controller=RationalFunction.from_arrays([0.5], [1.0]))
    cert = check_design(p, d)
    assert not cert.stable
    assert cert.plants_checked == cert.unstable_plants == 1
    assert cert.unstable_examples == ("nominal",)


def _distinct(ps: PlantSet) -> int:
    return len({tuple(r) for r in ps.parameter_values()[1]})


@pytest.mark.parametrize(
    "plant",
    [
        {"expr": "k/(s*(s+a))", "params": {"k": [1, 10], "a": [1, 5]}},  # nominal a vertex
        {"expr": "k/(s*(s+a))", "params": {"k": [1, 10], "a": 2}},  # one interval
        {
            "expr": "k/(s*(s+a))",
            "params": {"k": [1, 10], "a": [1, 5]},
            "nominal": {"k": 3.3, "a": 2.2},
        },  # off the grid
        {
            "expr": "k/(s*(s+a))",
            "params": {"k": [1, 10], "a": [1, 5]},
            "uncertainty": {"kind": "multiplicative", "weight": "0.1"},
        },  # member disks
    ],
)
def test_checker_counts_every_family_member_once(plant):
    p = problem_from_dict(_dict(plant))
    sample = checker_sample(p)
    assert sample.size == _distinct(sample)
    assert sample.labels[sample.nominal_index] == p.plant.labels[p.plant.nominal_index]
    # nothing was lost: every member of the design sample is in the checker's
    assert {tuple(r) for r in p.plant.parameter_values()[1]} <= {
        tuple(r) for r in sample.parameter_values()[1]
    }
    d = Design(problem="t1", controller=RationalFunction.from_arrays([0.5], [1.0]))
    assert check_design(p, d).plants_checked == sample.size


def test_discrete_plant_given_in_z_counts_its_members_once():
    p = problem_from_dict(
        _dict({"expr": "k*0.1/(z - 0.9)", "params": {"k": [1, 2]}, "dt": 0.1})
        | {"frequencies": {"design": [0.1, 1]}}
    )
    sample = checker_sample(p)
    assert sample.size == _distinct(sample) and sample.sampling == p.plant.sampling


def test_family_given_as_a_function_counts_its_members_once():
    import control

    s = control.tf("s")
    fam = PlantSet.from_family(lambda k, a: k / (s * (s + a)), {"k": [1, 2], "a": [1, 3]})
    sample = fam.resample(random=200, seed=1)
    labels = sample.labels
    # 5 x 5 grid, 200 random points, the nominal (a vertex here): the snapped random points
    # and the nominal repeat vertices and are checked once
    assert len(labels) == len(set(labels)) < 5**2 + 200 + 1
    assert labels[sample.nominal_index] == fam.labels[fam.nominal_index]
    assert len(sample.rational_models()) == sample.size


def test_a_range_for_a_name_the_expression_spells_otherwise_names_both() -> None:
    # 'tau' has a range, the expression says 'tua': either may be the slip, so the message
    # must not tell the user to rename the right one to the typo
    with pytest.raises(InputError) as err:
        PlantSet.from_expression("k/(tua*s + 1)", {"k": [1, 2], "tau": [1, 2]})
    assert "'tua' has no range" in str(err.value) and "rename 'tau' here" in str(err.value)


def test_a_slip_of_case_gets_its_match() -> None:
    from qftsynth.structures import Structure

    with pytest.raises(InputError, match="'ki' has no range"):
        Structure.parse("(kp*s + ki)/s", {"kp": [0, 1], "kI": [0, 1]})
    from qftsynth._validate import did_you_mean

    assert did_you_mean("KP", ["ki", "kp"]) == "; did you mean 'kp'?"


def test_an_unknown_spec_key_lists_its_kinds_keys_only(check_exits_2) -> None:
    from qftsynth.specs import spec_kind_keys

    assert spec_kind_keys("gain_margin") == ("kind", "value", "unit", "name")
    assert "w1" in spec_kind_keys("robust_performance") and spec_kind_keys("nope") is None
    _, err = check_exits_2(
        textwrap.dedent("""\
        format = "qftsynth-problem/1"
        name = "x"
        [plant]
        expr = "1/(s+1)"
        [frequencies]
        design = [1]
        [[spec]]
        kind = "stability"
        bound = 1.2
        bnad = [0, 1]
        [controller]
        structure = "k"
        params = { k = [0.1, 10] }
        """),
        {"format": "qftsynth-design/1", "controller": {"num": [1.0], "den": [1.0]}},
    )
    assert "spec[0].bnad" in err
    assert (
        "unknown key for kind stability (expected one of kind, bound, lower, upper, form, "
        "band, name); did you mean 'band'?" in err
    )
