"""Property-based hardening: hostile expressions and problem files never crash or hang.

Every generated input must either load or raise :class:`qftsynth.errors.InputError` (exit 2 in
the CLI) within the hypothesis deadline; no other exception type is allowed.
"""

import string
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qftsynth.errors import InputError
from qftsynth.expr import parse_expression
from qftsynth.problem import problem_from_dict
from qftsynth.randomproblems import BASE_PROBLEM, key_paths

# derandomized: the same examples every run, so CI is reproducible; the hardening benchmark
# (benchmarks/hardening.py) explores further with random seeds
FAST = settings(
    max_examples=300, deadline=2000, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)

TOKENS = [
    "s",
    "k",
    "a",
    "1",
    "2.5",
    "1e-3",
    "1e308",
    "+",
    "-",
    "*",
    "/",
    "^",
    "**",
    "(",
    ")",
    "exp(",
    "lead(",
    "notch(",
    ",",
    " ",
    ".",
    "e",
    "é",
    "\u00a0",
    "nan",
    "inf",
    "0",
]


@FAST
@given(st.lists(st.sampled_from(TOKENS), max_size=40) | st.text(max_size=60))
def test_random_token_strings_parse_or_fail_cleanly(parts):
    text = parts if isinstance(parts, str) else "".join(parts)
    try:
        e = parse_expression(text)
        params = {p: 1.5 for p in e.parameters}
        e.frequency_response(np.array([0.1, 1.0, 10.0]), params)
        e.rational(params)
    except InputError:
        pass


# a tree strategy with its own reference evaluator: checks precedence and associativity


def _leaf():
    return st.one_of(
        st.just(("s", None)),
        st.just(("k", None)),
        st.floats(0.1, 9.0).map(lambda v: (repr(round(v, 3)), None)),
    )


def _tree():
    return st.recursive(
        _leaf(),
        lambda kids: st.tuples(st.sampled_from(["+", "-", "*", "/", "neg", "pow"]), kids, kids),
        max_leaves=12,
    )


def _text(node):
    if len(node) == 2:
        return node[0]
    op, a, b = node
    if op == "neg":
        return f"(-{_text(a)})"
    if op == "pow":
        return f"({_text(a)})^2"
    return f"({_text(a)} {op} {_text(b)})"


def _value(node, s, k):
    if len(node) == 2:
        return s if node[0] == "s" else k if node[0] == "k" else float(node[0])
    op, a, b = node
    if op == "neg":
        return -_value(a, s, k)
    if op == "pow":
        return _value(a, s, k) ** 2
    x, y = _value(a, s, k), _value(b, s, k)
    return {"+": x + y, "-": x - y, "*": x * y, "/": x / y if y != 0 else complex("nan")}[op]


@FAST
@given(_tree())
def test_parser_matches_reference_evaluator(tree):
    text = _text(tree)
    s, k = 0.3 + 1.7j, 2.3
    try:
        ref = _value(tree, s, k)
    except (ZeroDivisionError, OverflowError):
        return
    e = parse_expression(text)
    got = e.evaluate(np.array([s]), {"k": k} if "k" in e.parameters else {})[0]
    if np.isfinite(ref) and abs(ref) < 1e12:
        assert abs(got - ref) <= 1e-9 * max(1.0, abs(ref))


BASE = BASE_PROBLEM

JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.integers(-10, 10),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=3),
    st.dictionaries(st.text(string.ascii_lowercase, max_size=5), st.integers(), max_size=2),
)


ALL_PATHS = list(key_paths(BASE))


def _mutate(base, path, value, delete):
    import copy

    d = copy.deepcopy(base)
    cur = d
    for p in path[:-1]:
        cur = cur[p]
    if delete and isinstance(cur, dict):
        cur.pop(path[-1], None)
    else:
        cur[path[-1]] = value
    return d


def _mutations(paths, junk=None):
    """One to three (key path, junk value, delete?) edits of a corpus problem."""
    return st.lists(
        st.tuples(st.sampled_from(paths), JUNK if junk is None else junk, st.booleans()),
        min_size=1,
        max_size=3,
    )


def _loads_or_fails_cleanly(base, mutations, load=problem_from_dict) -> None:
    """Apply the mutations to ``base``; the result must load or fail with a located
    InputError (a key or a file), never anything else."""
    d = base
    for path, value, delete in mutations:
        try:
            d = _mutate(d, path, value, delete)
        except (KeyError, IndexError, TypeError):
            continue
    try:
        load(d)
    except InputError as err:
        assert err.key is not None or err.file is not None, str(err)


@settings(
    max_examples=400, deadline=5000, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(_mutations(ALL_PATHS))
def test_mutated_problems_load_or_fail_cleanly(mutations):
    _loads_or_fails_cleanly(BASE, mutations)


@pytest.mark.serial  # times itself: not beside another worker
def test_huge_file_is_refused_quickly(tmp_path):
    import time

    from qftsynth.problem import load_problem

    f = tmp_path / "big.toml"
    f.write_text("# " + "x" * 10_000_000 + "\n")
    t = time.perf_counter()
    try:
        load_problem(f)
        raise AssertionError("a 10 MB file was accepted")
    except InputError as err:
        assert "larger" in str(err)
    assert time.perf_counter() - t < 1.0


# the format's later keys, each present once, so mutations reach them too; the weight table
# is written once at import, outside the repository
_TABLE = Path(tempfile.mkdtemp(prefix="qftsynth-fuzz-")) / "w.csv"
_TABLE.write_text("omega,db\n0.001,-40\n1,0\n10000,6\n")
EXTENDED = {
    "format": "qftsynth-problem/1",
    "name": "fz-ext",
    "plant": {"expr": "k/(s*(s+a))", "params": {"k": [1, 10], "a": [1, 5]}, "samples": 3},
    "frequencies": {"design": [0.1, 1, 10]},
    "sensor": {"expr": "1/(s/100+1)"},
    "spec": [
        {"kind": "stability", "bound": 1.2},
        {"kind": "stability", "bound": 0.5, "band": [20, "inf"]},
        {"kind": "reference_effort", "bound": 10, "band": [0, 100]},
        {"kind": "general", "bound": 2, "a": "0", "b": "P", "c": "1", "d": "P*H"},
        {"kind": "output_disturbance", "bound": {"table": str(_TABLE), "unit": "db"}},
    ],
    "controller": {
        "structure": "k*(s/z+1)/(s/p+1)",
        "params": {"k": [1, 1e4], "z": [0.1, 100], "p": [1, 1e3]},
    },
}
EXTENDED_PATHS = list(key_paths(EXTENDED))


@settings(
    max_examples=300, deadline=5000, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(_mutations(EXTENDED_PATHS))
def test_mutated_extended_problems_load_or_fail_cleanly(mutations):
    _loads_or_fails_cleanly(EXTENDED, mutations)


MODEL_LIST = {
    "format": "qftsynth-problem/1",
    "name": "fz-models",
    "plant": {
        "models": ["1/(s*(s+1))", "2/(s*(s+2))"],
        "names": ["a", "b"],
        "uncertainty": {"kind": "multiplicative", "weight": "0.1*(s+1)/(s/100+1)"},
    },
    "frequencies": {"design": [0.1, 1, 10]},
    "spec": [
        {"kind": "stability", "bound": [1.2, 1.4]},
        {"kind": "output_disturbance", "bound": ["s/(s+1)", 0.5], "band": [0, 1]},
    ],
    "controller": {
        "structure": "k*(s/z+1)/(s/p+1)",
        "params": {"k": [1, 1e4], "z": [0.1, 100], "p": [1, 1e3]},
    },
}
MODEL_LIST_PATHS = list(key_paths(MODEL_LIST))


@settings(
    max_examples=300, deadline=5000, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(_mutations(MODEL_LIST_PATHS))
def test_mutated_model_list_problems_load_or_fail_cleanly(mutations):
    _loads_or_fails_cleanly(MODEL_LIST, mutations)


SAMPLED = {
    "format": "qftsynth-problem/1",
    "name": "fz-sampled",
    "plant": {"expr": "k/(s*(s+a))", "params": {"k": [1, 10], "a": [1, 5]}, "samples": 3},
    "frequencies": {"design": [0.1, 1, 10], "check": {"max": 100}},
    "spec": [
        {"kind": "stability", "bound": 1.2},
        {"kind": "output_disturbance", "bound": 0.5, "band": [20, "inf"]},
    ],
    "controller": {
        "structure": "k*(s/z+1)/(s/p+1)",
        "params": {"k": [1, 1e4], "z": [0.1, 100], "p": [1, 1e3]},
        "dt": 0.01,
        "compute_delay": 1,
    },
}
SAMPLED_PATHS = list(key_paths(SAMPLED))


@settings(
    max_examples=200, deadline=5000, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(_mutations(SAMPLED_PATHS))
def test_mutated_sampled_problems_load_or_fail_cleanly(mutations):
    _loads_or_fails_cleanly(SAMPLED, mutations)


TIME_DOMAIN = {
    "format": "qftsynth-problem/1",
    "name": "fz-time",
    "plant": {"expr": "k/(s*(s+a))", "params": {"k": [1, 10], "a": [1, 5]}, "samples": 3},
    "frequencies": {"design": [0.1, 1, 10]},
    "spec": [
        {"kind": "stability", "bound": 1.2},
        {"kind": "step", "overshoot": 0.2, "settling_time": 3, "band": [0, 10]},
        {"kind": "steady_state_error", "input": "ramp", "bound": 0.1},
        {"kind": "stability", "bound": 0.5, "band": {"min": 20, "max": 100}},
    ],
    "controller": {
        "structure": "k*(s/z+1)/(s/p+1)",
        "params": {"k": [1, 1e4], "z": [0.1, 100], "p": [1, 1e3]},
    },
}
TIME_DOMAIN_PATHS = list(key_paths(TIME_DOMAIN))


@settings(
    max_examples=80, deadline=20000, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(_mutations(TIME_DOMAIN_PATHS))
def test_mutated_time_domain_problems_load_or_fail_cleanly(mutations):
    _loads_or_fails_cleanly(TIME_DOMAIN, mutations)


CASCADE = {
    "format": "qftsynth-cascade/1",
    "name": "fz-cascade",
    "inner": {
        "plant": {"expr": "k/(s+a)", "params": {"k": [1, 3], "a": [0.5, 2]}, "samples": 2},
        "frequencies": {"design": [1, 10]},
        "spec": [{"kind": "stability", "bound": 1.3}],
        "controller": {"structure": "kc*(s/z+1)/s", "params": {"kc": [0.1, 100], "z": [0.1, 10]}},
        "sensor": {"expr": "1/(s/100+1)"},
    },
    "outer": {
        "plant": {
            "expr": "g*a/(s*(s+10*a))",
            "params": {"g": [0.5, 1], "a": [0.5, 2]},
            "samples": 2,
        },
        "frequencies": {"design": [0.1, 1]},
        "spec": [{"kind": "stability", "bound": 1.3}],
        "controller": {
            "structure": "kc*(s/z+1)/(s/p+1)",
            "params": {"kc": [0.1, 100], "z": [0.1, 10], "p": [1, 100]},
        },
    },
}
CASCADE_PATHS = list(key_paths(CASCADE))


@settings(
    max_examples=150, deadline=5000, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(_mutations(CASCADE_PATHS))
def test_mutated_cascades_load_or_fail_cleanly(mutations):
    """Cascade files: both loops and their joint equivalent plant are validated up front."""
    from qftsynth.cascade.problem import cascade_from_dict

    _loads_or_fails_cleanly(CASCADE, mutations, load=cascade_from_dict)


PARAMETER_BOUNDS = {
    "format": "qftsynth-problem/1",
    "name": "fz-param-bounds",
    "plant": {"expr": "k/(s*(s+a))", "params": {"k": [1, 10], "a": [1, 5]}, "samples": 3},
    "frequencies": {"design": [0.1, 1, 10]},
    "spec": [
        {"kind": "stability", "bound": "1.1 + 0.02*k"},
        {"kind": "input_disturbance", "bound": "0.05*k/(s/a + 1)", "band": [0, 10]},
    ],
    "controller": {
        "structure": "k*(s/z+1)/(s/p+1)",
        "params": {"k": [1, 1e4], "z": [0.1, 100], "p": [1, 1e3]},
    },
}
PARAMETER_BOUND_PATHS = list(key_paths(PARAMETER_BOUNDS))


@settings(
    max_examples=150, deadline=5000, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(_mutations(PARAMETER_BOUND_PATHS))
def test_mutated_parameter_bound_problems_load_or_fail_cleanly(mutations):
    _loads_or_fails_cleanly(PARAMETER_BOUNDS, mutations)


MARGIN_SPECS = {
    "format": "qftsynth-problem/1",
    "name": "fz-margins",
    "plant": {
        "models": ["exp(-s)/(s + 1)^3", "2*exp(-0.5*s)/((s + 1)*(s + 3))"],
        "names": ["a", "b"],
    },
    "frequencies": {"design": [0.01, 0.1, 1]},
    "spec": [
        {"kind": "gain_margin", "value": 6, "unit": "db"},
        {"kind": "phase_margin", "value": 45},
        {"kind": "crossover", "min": [0.05, 0.08], "max": 5},
        {"kind": "stability", "bound": 1.3},
    ],
    "controller": {
        "structure": "(b2*s^2 + b1*s + b0)/(s*(s + 50))",
        "params": {"b2": [0.01, 100], "b1": [-100, 100], "b0": [0.001, 100]},
    },
}
MARGIN_SPEC_PATHS = list(key_paths(MARGIN_SPECS))


@settings(
    max_examples=150, deadline=5000, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(_mutations(MARGIN_SPEC_PATHS))
def test_mutated_margin_problems_load_or_fail_cleanly(mutations):
    """Gain margin, phase margin and crossover specs (per-model lists included)."""
    _loads_or_fails_cleanly(MARGIN_SPECS, mutations)


ROBUST_PERFORMANCE = {
    "format": "qftsynth-problem/1",
    "name": "fz-robust-performance",
    "plant": {
        "models": ["2/((s + 1)*(s + 3))", "1.5/((s + 1)*(s + 2))"],
        "names": ["a", "b"],
        "uncertainty": {"kind": "multiplicative", "weight": "0.2*(s + 2)/(s + 10)"},
    },
    "frequencies": {"design": [0.01, 0.1, 1]},
    "spec": [
        {"kind": "robust_performance", "w1": ["0.5/(s + 0.05)", 0.2], "w2": "0.4*(s + 1)/(s + 20)"},
        {
            "kind": "robust_performance",
            "w1": 0.1,
            "w2": [0.3, 0.4],
            "evaluate": "nominal",
            "band": [0.1, 10],
            "name": "rp nominal",
        },
    ],
    "controller": {
        "structure": "k*(s + z)/(s*(s/p + 1))",
        "params": {"k": [0.1, 100], "z": [0.05, 20], "p": [0.5, 200]},
    },
}
ROBUST_PERFORMANCE_PATHS = list(key_paths(ROBUST_PERFORMANCE))


@settings(
    max_examples=150, deadline=5000, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(_mutations(ROBUST_PERFORMANCE_PATHS))
def test_mutated_robust_performance_problems_load_or_fail_cleanly(mutations):
    """Robust-performance specs: per-model weight lists, evaluate, a band, member disks."""
    _loads_or_fails_cleanly(ROBUST_PERFORMANCE, mutations)


DISTURBANCE_STEP_SPECS = {
    "format": "qftsynth-problem/1",
    "name": "fz-disturbance-step",
    "plant": {"expr": "5/((10*s + 1)*(s - 1))"},
    "frequencies": {"design": [0.01, 0.1, 1]},
    "spec": [
        {
            "kind": "disturbance_step",
            "disturbance": "0.5/((s + 1)*(0.2*s + 1))",
            "signal": "input",
            "limit": 1,
            "horizon": 20,
            "safety": 1.5,
        },
        {"kind": "disturbance_step", "disturbance": "1/(s + 1)", "signal": "output", "limit": 0.5},
    ],
    "controller": {
        "structure": "k*(tz*s + 1)^2/(s*(tp*s + 1)^2)",
        "params": {"k": [0.001, 10], "tz": [0.1, 100], "tp": [0.001, 1]},
    },
}
DISTURBANCE_STEP_PATHS = list(key_paths(DISTURBANCE_STEP_SPECS))


@settings(
    max_examples=150, deadline=5000, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(_mutations(DISTURBANCE_STEP_PATHS))
def test_mutated_disturbance_step_problems_load_or_fail_cleanly(mutations):
    """Time-domain disturbance-step limits (input and output, horizon, safety)."""
    _loads_or_fails_cleanly(DISTURBANCE_STEP_SPECS, mutations)


DISCRETE_PLANT = {
    "format": "qftsynth-problem/1",
    "name": "fz-discrete",
    "plant": {
        "expr": "k*(z + 0.9967)/((z - 1)*(z - a))",
        "params": {"k": [1e-5, 1e-4], "a": [0.98, 0.995]},
        "samples": 3,
        "dt": 0.001,
    },
    "frequencies": {"design": [0.1, 1, 10], "check": {"max": 100}},
    "spec": [
        {"kind": "stability", "bound": 1.2},
        {"kind": "output_disturbance", "bound": 0.5, "band": [20, "inf"]},
    ],
    "controller": {
        "structure": "k*(s/z+1)/(s/p+1)",
        "params": {"k": [1, 1e4], "z": [0.1, 100], "p": [1, 1e3]},
        "dt": 0.001,
        "compute_delay": 1,
    },
}
DISCRETE_MODELS = {
    "format": "qftsynth-problem/1",
    "name": "fz-discrete-models",
    "plant": {
        "models": [
            "5e-6*(z + 0.9967)/((z - 1)*(z - 0.99))",
            "z^-1*5e-5*(z + 0.9967)/((z - 1)*(z - 0.99))",
        ],
        "names": ["a", "b"],
        "nominal": 1,
        "dt": 0.001,
    },
    "frequencies": {"design": [0.1, 1, 10]},
    "spec": [
        {"kind": "stability", "bound": [1.2, 1.3]},
        {"kind": "tracking", "upper": "1.1/(s/5 + 1)", "lower": "0.9/(s/2 + 1)^2", "band": [0, 5]},
    ],
    "controller": {
        "structure": "k*(s/z+1)/(s/p+1)",
        "params": {"k": [1, 1e4], "z": [0.1, 100], "p": [1, 1e3]},
    },
    "prefilter": {"structure": "cpole(wf, zf)", "params": {"wf": [0.1, 100], "zf": [0.2, 2]}},
}
DISCRETE_PLANT_PATHS = list(key_paths(DISCRETE_PLANT))
DISCRETE_MODEL_PATHS = list(key_paths(DISCRETE_MODELS))
# text mutations of the z-expressions: s, exp(...), blocks, improper, z as a parameter name
Z_TEXTS = [
    "1/(s + 1)",
    "exp(-0.001*z)/(z - 1)",
    "lead(1, 2)*z/(z - 1)",
    "z^2/(z - 1)",
    "z",
    "z^-65",
    "k*z^-3/(z - 0.5)",
    "(z - 1)/(z - 1)",
    "0",
    "1/(z - 1e308)",
    "z/",
]
Z_JUNK = JUNK | st.sampled_from(Z_TEXTS)


@settings(
    max_examples=150, deadline=5000, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(_mutations(DISCRETE_PLANT_PATHS, Z_JUNK))
def test_mutated_discrete_plant_problems_load_or_fail_cleanly(mutations):
    """A plant family given in z ([plant] dt, compute_delay, [controller] dt repeated)."""
    _loads_or_fails_cleanly(DISCRETE_PLANT, mutations)


@settings(
    max_examples=150, deadline=5000, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(_mutations(DISCRETE_MODEL_PATHS, Z_JUNK))
def test_mutated_discrete_model_lists_load_or_fail_cleanly(mutations):
    """A model list given in z (one dt for every model, [controller] dt implied)."""
    _loads_or_fails_cleanly(DISCRETE_MODELS, mutations)


# a measured model list read from a named-column CSV that also carries the tabulated bound
# ([plant] frd = { file, omega, ignore }, bound = { table, omega, column }); written once at
# import, outside the repository
_FRD = Path(tempfile.mkdtemp(prefix="qftsynth-fuzz-")) / "frd.csv"
_FRD_W = np.logspace(-1, 2, 30)
_FRD.write_text(
    "w,f_Hz,W2,a_re,a_im,b_re,b_im\n"
    + "".join(
        ",".join(
            repr(float(x))
            for x in (w, w / (2 * np.pi), 0.5 + w / 100, a.real, a.imag, b.real, b.imag)
        )
        + "\n"
        for w, a, b in zip(_FRD_W, 1 / (1j * _FRD_W + 1), 2 / (1j * _FRD_W + 2), strict=True)
    )
)
FRD_LIST = {
    "format": "qftsynth-problem/1",
    "name": "fz-frd",
    "plant": {"frd": {"file": str(_FRD), "omega": "w", "ignore": ["f_Hz", "W2"]}, "nominal": 1},
    "frequencies": {"design": [0.5, 5], "check": {"min": 0.1, "max": 100, "points": 50}},
    "spec": [
        {"kind": "stability", "bound": 1.5},
        {"kind": "output_disturbance", "bound": {"table": str(_FRD), "omega": "w", "column": "W2"}},
    ],
    "controller": {
        "structure": "k*(s/z+1)/(s/p+1)",
        "params": {"k": [1, 1e4], "z": [0.1, 100], "p": [1, 1e3]},
    },
}
FRD_LIST_PATHS = list(key_paths(FRD_LIST))
# column names (real, misspelt, the bound's) as mutation values, besides the generic junk
FRD_JUNK = (
    JUNK
    | st.sampled_from(["w", "f_Hz", "W2", "a_re", "a_im", "b_im", "nope", ""])
    | st.lists(st.sampled_from(["w", "f_Hz", "W2", "a_re", "b_im", "x"]), max_size=3)
)


@settings(
    max_examples=200, deadline=5000, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(_mutations(FRD_LIST_PATHS, FRD_JUNK))
def test_mutated_frd_model_lists_load_or_fail_cleanly(mutations):
    """A measured model list with a named-column CSV and a bound read from one of its columns."""
    _loads_or_fails_cleanly(FRD_LIST, mutations)


_CSV_ROWS = _FRD.read_text().splitlines()
_CSV_TOKENS = ["", ",", "nan", "inf", "-1", "0", "1e400", "x", "#", '"', "1,2", ",,"]


@settings(
    max_examples=200, deadline=5000, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    st.lists(
        st.tuples(
            st.integers(0, len(_CSV_ROWS) - 1),
            st.sampled_from(["replace", "append", "drop", "swap"]),
            st.sampled_from(_CSV_TOKENS) | st.text(max_size=8),
        ),
        min_size=1,
        max_size=4,
    )
)
def test_mutated_frd_csv_files_load_or_fail_cleanly(edits):
    """Hostile edits of the CSV itself (ragged rows, junk cells, reordered or repeated rows):
    the problem loads or fails with an InputError naming the data file, nothing else."""
    rows = list(_CSV_ROWS)
    for i, op, tok in edits:
        i = min(i, len(rows) - 1)
        if op == "replace":
            cells = rows[i].split(",")
            cells[i % len(cells)] = tok
            rows[i] = ",".join(cells)
        elif op == "append":
            rows[i] += "," + tok
        elif op == "drop" and len(rows) > 1:
            rows.pop(i)
        elif op == "swap":
            j = (i + 1) % len(rows)
            rows[i], rows[j] = rows[j], rows[i]
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "frd.csv"
        f.write_text("\n".join(rows) + "\n")
        problem = dict(
            FRD_LIST, plant=dict(FRD_LIST["plant"], frd=dict(FRD_LIST["plant"]["frd"], file=str(f)))
        )
        try:
            problem_from_dict(problem)
        except InputError as err:
            assert err.key is not None or err.file is not None, str(err)
            assert "frd.csv" in str(err), str(err)
