"""The published battery: every problem written from the literature collection re-checks its
published design and lands on the collection's own evaluation, and the generated battery page
(docs/battery.md, from docs/battery.json) records what the checker says today.

Each row of COLLECTION is a problem of ``problems/literature/`` with the worst excess (dB) of
its specs, in file order, as the collection's independent evaluation states it (its
"Independent evaluation" section; ``None`` where the collection gives no figure — a spec the
format can only approximate, or one the collection did not evaluate), and the verdict of the
published design on every spec the collection evaluated.  The checker must agree within
0.05 dB, so the files cannot drift from their source, nor the checker from an independent
evaluation.

The battery record (``python benchmarks/battery.py --literature`` writes it) holds, for every
problem and every published design, the verdict and the worst excess per spec the checker gave
when the table was generated.  The fast tests tie the page to the record and the record to the
problem folder; the slow test re-checks every published design and asserts the recorded
verdict (pass, or which specs fail) and figures, so the table cannot drift from the code.
"""

import functools
import importlib.util
import json
import math
from pathlib import Path

import pytest

from qftsynth.cascade import check_cascade, load_cascade
from qftsynth.cascade.check import load_cascade_design
from qftsynth.check import check_design
from qftsynth.design import load_design
from qftsynth.problem import load_problem

ROOT = Path(__file__).resolve().parents[2]
LITERATURE = ROOT / "problems" / "literature"
RECORD = ROOT / "docs" / "battery.json"
PAGE = ROOT / "docs" / "battery.md"
AGREE_DB = 0.05

# id -> (worst excess per spec in file order, published design meets those specs)
COLLECTION = {
    "odeh-cartpole-pendulum-angle": ((-0.10, -0.64), True),
    "oqsyn-basic-siso-2dof": ((0.33, None), False),
    "oqsyn-digital-sampled-data": ((-0.41, None), True),
    "raoc-multiplicative-weight-p-control": ((-0.021,), True),
    # gain margin, phase margin, crossover; the collection gives the phase margin in degrees,
    # the checker's excess is 20 log10(required/achieved): 60 deg against 60.22, 60.81 and
    # (the smallest over the three models) 65.69 deg
    "rct-gphc-third-order-delay-pid": ((-0.57, 20 * math.log10(60 / 60.22), -0.05), True),
    "rct-gphc-integrating-delay-pid": ((-0.20, 20 * math.log10(60 / 60.81), -0.84), True),
    "rct-gphc-three-delay-models-pid": ((-0.06, 20 * math.log10(60 / 65.69), -0.12), True),
    # robust performance gamma = max |W1 S| + |W2 T| = 0.7241 (K_a, all frequencies): 20 log10
    # gamma = -2.80 dB; |KS| 16.96 against 20; |W2 T| 0.722; |W1 S| <= 0.006 (no exact figure)
    "rct-hinf-unstable-multiplicative-ks": ((20 * math.log10(0.7241), -1.43, -2.83, None), True),
    "rct-simultaneous-stabilization-unstable-list": ((4.30, 3.95), False),
    "sp-ex7-9-nmp-pi-multiplicative": ((-0.004,), True),
    # |u(t)| <= 1 after a unit step in d, simulated: peak 1.312 at t = 1.86 s (the collection's
    # 1', |K S G_d| <= 1 at +8.25 dB, is its own addition, checked in test_disturbance_step.py)
    "sp-ex5-13-unstable-input-constraint": ((2.36,), False),
    "tbx-ex11-active-vibration-isolation": ((4.71, 1.29), False),
    # |T| <= 3, |S| <= W2 (the tabulated column of the same CSV): +3.02 dB at 23.1 Hz
    "tbx-ex14-cd-mechanism": ((-0.55, 3.02), False),
    # |T| <= 1.2 to pi/Ts, |S| <= |W2| on [0, 10], |P S| <= 0.01 on [0, 50] (the manual's band)
    "tbx-ex12-discrete-main-ts1ms": ((-0.18, -0.19, -11.87), True),
    # |T|; tracking on [0, 10]: T_L +0.003 at DC
    "tbx-ex13-discrete-2dof-tracking": ((-0.04, 0.003), False),
    "tbx-ex12-discrete-main-ts3ms": ((-0.18, -3.04, -15.58), True),
    "tbx-ex12-discrete-main-ts10ms": ((-0.21, 0.12, -11.42), False),
}
# measured model lists whose data cannot make the Nyquist count (the collection did not
# evaluate stability either): the checker must say that stability is not certified
STABILITY_NOT_CERTIFIED = {"tbx-ex14-cd-mechanism"}
# the cascade: inner |T2|, outer |T|, outer |S| <= |W2| (the input-disturbance spec the
# format cannot state is left out of the file)
CASCADE = {"tbx-ex8-cascade-outer-inner": (((-0.36,), (-0.01, -0.13)), True)}


def test_every_literature_problem_has_a_row():
    written = {p.stem for p in LITERATURE.glob("*.toml")}
    assert written == set(COLLECTION) | set(CASCADE)


def _agree(results, expected) -> bool:
    """Whether the specs with a figure meet it within AGREE_DB; returns their verdict."""
    assert len(results) == len(expected)
    met = True
    for r, e in zip(results, expected, strict=True):
        if e is None:
            continue
        assert r.worst_excess_db == pytest.approx(e, abs=AGREE_DB), r.name
        met &= r.met
    return met


@functools.cache
def _certificate(name: str, design: str, cascade: bool):
    """The checker's certificate of the design file ``design`` (relative to the literature
    folder) on the problem ``name``, with the problem's own check settings (a seeded sample:
    the same certificate at every call).  Computed once per test process: the collection test
    and the recorded-verdict test below check the same published designs."""
    if cascade:
        return check_cascade(
            load_cascade(LITERATURE / f"{name}.toml"), load_cascade_design(LITERATURE / design)
        )
    return check_design(load_problem(LITERATURE / f"{name}.toml"), load_design(LITERATURE / design))


def _published(name: str) -> str:
    return f"designs/{name}_published.json"


def _same_worker(name: str, *args: str):
    """A parameter whose tests share ``_certificate`` of ``name``: under ``-n 2 --dist
    loadgroup`` they run in the same worker process, so the certificate is computed once."""
    return pytest.param(name, *args, marks=pytest.mark.xdist_group(f"literature-{name}"))


@pytest.mark.slow
@pytest.mark.parametrize("name", [_same_worker(n) for n in sorted(COLLECTION)])
def test_published_design_lands_on_the_collection_evaluation(name):
    problem = load_problem(LITERATURE / f"{name}.toml")
    cert = _certificate(name, _published(name), False)
    figures, verdict = COLLECTION[name]
    if name in STABILITY_NOT_CERTIFIED:
        assert not cert.stable and not cert.passed
        assert "closed-loop stability not certified" in cert.verdict
    else:
        assert cert.stable
    if problem.plant.kind == "frd":
        # a measured plant's verdict always carries what the data cannot prove
        assert "stability_caveat" in cert.to_json() and cert.verdict != cert.status.upper()
    assert _agree(cert.specs, figures) is verdict


@pytest.mark.slow
@pytest.mark.parametrize("name", [_same_worker(n) for n in sorted(CASCADE)])
def test_published_cascade_lands_on_the_collection_evaluation(name):
    cert = _certificate(name, _published(name), True)
    (inner, outer), verdict = CASCADE[name]
    assert cert.system.stable
    assert (_agree(cert.inner.specs, inner) and _agree(cert.outer.specs, outer)) is verdict
    assert cert.passed is verdict


# -- the generated battery page and its record ----------------------------------------------


def _bench():
    spec = importlib.util.spec_from_file_location(
        "battery_bench", ROOT / "benchmarks" / "battery.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _record() -> dict:
    assert RECORD.exists(), "no docs/battery.json: run python benchmarks/battery.py --literature"
    return json.loads(RECORD.read_text())


def _recorded_designs() -> list[tuple[str, str]]:
    if not RECORD.exists():
        return []
    return [(r["problem"], d["design"]) for r in _record()["rows"] for d in r["published"]]


def test_battery_record_covers_every_problem_and_published_design():
    record = _record()
    bench = _bench()
    assert record["format"] == bench.RECORD_FORMAT
    rows = {r["problem"]: r for r in record["rows"]}
    assert set(rows) == {p.stem for p in LITERATURE.glob("*.toml")}, (
        "the battery table is not over today's problems/literature: re-run the battery"
    )
    for name, r in rows.items():
        files = [str(p.relative_to(LITERATURE)) for p in bench.published_designs(name)]
        assert [d["design"] for d in r["published"]] == files, name
        assert files, f"{name} has no published design"
        for d in r["published"]:
            assert d["status"] in ("pass", "fail"), (name, d["design"], d["status"])
        assert r["rule"] == bench.literature_acceptance(r), name


def test_battery_page_is_the_rendering_of_its_record():
    record = _record()
    bench = _bench()
    assert PAGE.read_text(encoding="utf-8") == bench.render_markdown(record)
    for fig in record["figures"]:
        assert (ROOT / "docs" / fig["file"]).is_file(), fig["file"]
    # at least two published designs failing their own specs are shown on a Nichols chart
    assert len(record["figures"]) >= 2


@pytest.mark.slow
@pytest.mark.parametrize("name,design", [_same_worker(n, d) for n, d in _recorded_designs()])
def test_published_design_verdict_is_the_recorded_one(name, design):
    row = next(r for r in _record()["rows"] if r["problem"] == name)
    rec = next(d for d in row["published"] if d["design"] == design)
    cert = _certificate(name, design, row["cascade"])
    if row["cascade"]:
        results = [
            (f"{loop}: {s.name}", s)
            for loop, c in (("inner", cert.inner), ("outer", cert.outer))
            for s in c.specs
        ]
        status, stable = cert.status, cert.system.stable and cert.inner.stable and cert.outer.stable
    else:
        results = [(s.name, s) for s in cert.specs]
        status, stable = cert.status, cert.stable
    assert status == rec["status"]
    assert stable == rec["stable"]
    assert [n for n, _ in results] == [s["name"] for s in rec["specs"]]
    # the verdict recorded in the table: which specs fail, and by how much
    assert [n for n, s in results if not s.met] == [s["name"] for s in rec["specs"] if not s["met"]]
    for (n, s), r in zip(results, rec["specs"], strict=True):
        # an unbounded excess is recorded as the checker's JSON writes it, "inf"
        assert s.worst_excess_db == pytest.approx(float(r["worst_excess_db"]), abs=AGREE_DB), n
