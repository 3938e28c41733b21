"""Problem-file validation: every malformed file exits 2 naming its key, and writes nothing."""

import json
import textwrap

import pytest

from qftsynth.cli import main
from qftsynth.errors import InputError
from qftsynth.problem import load_problem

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


MALFORMED = [
    ("unknown top-level key", GOOD + "\ncolour = 3\n", "colour"),
    (
        "unknown plant key",
        _variant("samples", "samples")
        if False
        else _variant('expr = "k/(s*(s+a))"', 'expr = "k/(s*(s+a))"\nsampels = 3'),
        "plant.sampels",
    ),
    ("wrong format", _variant("qftsynth-problem/1", "qftsynth-problem/9"), "format"),
    ("bad name", _variant('name = "t1"', 'name = "T 1!"'), "name"),
    ("lo > hi", _variant("k = [1, 10]", "k = [10, 1]"), "plant.params.k"),
    ("non-finite", _variant("a = [1, 5]", "a = [1, inf]"), "plant.params.a"),
    (
        "plant undefined at an interval end",
        _variant('expr = "k/(s*(s+a))"', 'expr = "k/(s*(s/a+1))"').replace(
            "a = [1, 5]", "a = [0, 5]"
        ),
        "plant.params.a",
    ),
    ("nan bound", _variant("bound = 1.2", "bound = nan"), "spec[0].bound"),
    ("string param", _variant("k = [1, 10]", 'k = "ten"'), "plant.params.k"),
    ("unparsable expr", _variant('expr = "k/(s*(s+a))"', 'expr = "k/(s*(s+a)"'), "plant.expr"),
    ("improper plant", _variant('expr = "k/(s*(s+a))"', 'expr = "k*s^3/(s+a)"'), "plant.expr"),
    (
        "missing param",
        _variant("params = { k = [1, 10], a = [1, 5] }", "params = { k = [1, 10] }"),
        "plant.params.a",
    ),
    ("unknown spec kind", _variant('kind = "stability"', 'kind = "stabilty"'), "spec[0].kind"),
    ("negative bound", _variant("bound = 1.2", "bound = -1"), "spec[0].bound"),
    ("bad band", _variant("bound = 1.2", "bound = 1.2\nband = [10, 1]"), "spec[0].band"),
    (
        "no design frequencies",
        _variant("design = [0.1, 1, 10]", "design = []"),
        "frequencies.design",
    ),
    (
        "negative frequency",
        _variant("design = [0.1, 1, 10]", "design = [-1, 1]"),
        "frequencies.design",
    ),
    (
        "missing plant",
        GOOD.replace('[plant]\nexpr = "k/(s*(s+a))"\nparams = { k = [1, 10], a = [1, 5] }\n', ""),
        "plant",
    ),
    (
        "two plant sources",
        _variant('expr = "k/(s*(s+a))"', 'expr = "k/(s*(s+a))"\nmodels = ["1/s"]'),
        "plant",
    ),
    (
        "missing frd file",
        _variant(
            'expr = "k/(s*(s+a))"\nparams = { k = [1, 10], a = [1, 5] }', 'frd = "nowhere.csv"'
        ),
        "plant.frd",
    ),
    (
        "improper controller",
        _variant('structure = "k*(s/z+1)/(s/p+1)"', 'structure = "k*(s/z+1)^2/(s/p+1)"'),
        "controller.structure",
    ),
    ("controller param without range", _variant("z = [0.1, 100], ", ""), "controller.params.z"),
    ("unknown backend", GOOD + '\n[solver]\nbackend = "magic"\n', "solver.backend"),
    ("unknown objective", GOOD + '\n[objective]\nkind = "fastest"\n', "objective.kind"),
    ("tracking without bounds", GOOD + '\n[[spec]]\nkind = "tracking"\n', "spec[1].upper"),
    ("duplicate key", _variant('name = "t1"', 'name = "t1"\nname = "again"'), "invalid TOML"),
    (
        "eval injection",
        _variant('expr = "k/(s*(s+a))"', "expr = \"__import__('os').system('true')\""),
        "plant.expr",
    ),
    ("eso b0 zero", GOOD + "\n[eso]\norder = 2\nb0 = 0\nomega0 = 4\n", "eso.b0"),
    (
        "open band, bad end",
        _variant("bound = 1.2", 'bound = 1.2\nband = [10, "infinity"]'),
        "spec[0].band",
    ),
    (
        "open band, infinite start",
        _variant("bound = 1.2", 'bound = 1.2\nband = ["inf", inf]'),
        "spec[0].band",
    ),
    (
        "open band, nan end",
        _variant("bound = 1.2", "bound = 1.2\nband = [10, nan]"),
        "spec[0].band",
    ),
    (
        "open band, three ends",
        _variant("bound = 1.2", "bound = 1.2\nband = [1, 10, inf]"),
        "spec[0].band",
    ),
    (
        "missing weight table",
        _variant("bound = 1.2", 'bound = { table = "nowhere.csv" }'),
        "spec[0].bound.table",
    ),
    (
        "weight table unit",
        _variant("bound = 1.2", 'bound = { table = "w.csv", unit = "%" }'),
        "spec[0].bound.unit",
    ),
    (
        "weight table key",
        _variant("bound = 1.2", 'bound = { tabel = "w.csv" }'),
        "spec[0].bound.tabel",
    ),
    (
        "weight table path type",
        _variant("bound = 1.2", "bound = { table = [1, 2] }"),
        "spec[0].bound.table",
    ),
    (
        "per-member bounds without models",
        _variant("bound = 1.2", "bound = [1.2, 1.3]"),
        "spec[0].bound",
    ),
    (
        "per-member bound element",
        _variant("bound = 1.2", 'bound = [1.2, "s+"]'),
        "spec[0].bound[1]",
    ),
    (
        "member disk points",
        _variant(
            "a = [1, 5] }",
            'a = [1, 5] }\nuncertainty = { kind = "multiplicative", weight = "0.1", points = 12 }',
        ),
        "plant.uncertainty.points",
    ),
    (
        "member disk weight",
        _variant(
            "a = [1, 5] }", 'a = [1, 5] }\nuncertainty = { kind = "additive", weight = "a/(s+1)" }'
        ),
        "plant.uncertainty.weight",
    ),
    (
        "member disk kind",
        _variant(
            "a = [1, 5] }", 'a = [1, 5] }\nuncertainty = { kind = "relative", weight = "0.1" }'
        ),
        "plant.uncertainty.kind",
    ),
    ("sensor with parameters", GOOD + '\n[sensor]\nexpr = "k/(s+1)"\n', "sensor.expr"),
    ("sensor unknown key", GOOD + '\n[sensor]\nexpr = "1/(s+1)"\ngain = 2\n', "sensor.gain"),
    (
        "general without d",
        _variant(
            'kind = "stability"\nbound = 1.2',
            'kind = "general"\nbound = 1.2\na = "0"\nb = "P"\nc = "1"',
        ),
        "spec[0].d",
    ),
    (
        "general not affine",
        _variant(
            'kind = "stability"\nbound = 1.2',
            'kind = "general"\nbound = 1.2\na = "0"\nb = "P*P"\nc = "1"\nd = "P"',
        ),
        "spec[0].b",
    ),
    ("coefficient on a classic kind", _variant("bound = 1.2", 'bound = 1.2\nd = "P"'), "spec[0].d"),
    (
        "nominal outside interval",
        _variant("a = [1, 5] }", "a = [1, 5] }\nnominal = { k = 20 }"),
        "plant.nominal.k",
    ),
]


@pytest.mark.parametrize("label, text, key", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_problem_exits_2_naming_the_key(check_exits_2, label, text, key):
    prob, err = check_exits_2(text, DESIGN)
    assert key in err, err
    assert str(prob) in err


def test_the_good_variant_is_valid(tmp_path):
    prob = tmp_path / "p.toml"
    prob.write_text(GOOD)
    p = load_problem(prob)
    assert p.name == "t1" and p.plant.size == 100 + 1


def test_malformed_design_file(tmp_path, capsys):
    prob = tmp_path / "p.toml"
    prob.write_text(GOOD)
    for bad, key in [
        ({**DESIGN, "controller": {"num": [1, 2, 3], "den": [1]}}, "controller"),
        ({**DESIGN, "controler": {}}, "controler"),
        ({**DESIGN, "controller": {"num": ["x"], "den": [1]}}, "controller.num"),
        ({**DESIGN, "format": "v2"}, "format"),
    ]:
        des = tmp_path / "d.json"
        des.write_text(json.dumps(bad))
        assert main(["check", str(prob), str(des)]) == 2
        assert key in capsys.readouterr().err


def test_missing_problem_file(capsys):
    assert main(["check", "/nonexistent/p.toml", "/nonexistent/d.json"]) == 2
    assert "file not found" in capsys.readouterr().err


def test_bundled_problems_validate(problems):
    from qftsynth.cascade import is_cascade_file, load_cascade

    for path in sorted(problems.glob("*.toml")):
        if "esc" in path.name:
            continue
        if is_cascade_file(path):
            load_cascade(path)
        else:
            load_problem(path)


def test_input_errors_are_value_errors():
    with pytest.raises(ValueError):
        raise InputError("x", key="y")


@pytest.mark.parametrize(
    "fmt, reader", [("qftsynth-mimo/1", "qftsynth mimo synth"), ("qftsynth-cascade/1", "synth")]
)
def test_a_file_of_another_problem_format_is_named_as_such(tmp_path, fmt, reader):
    # the file's other keys (a MIMO plant matrix) must not be the first complaint
    path = tmp_path / "p.toml"
    path.write_text(f'format = "{fmt}"\nname = "x"\n[plant]\nmatrix = [["1/(s+1)"]]\n')
    with pytest.raises(InputError) as err:
        load_problem(path)
    assert err.value.key == "format" and reader in str(err.value), str(err.value)
