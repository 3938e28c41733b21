"""The Nichols workbench (``qftsynth shape``): its JSON API with the server in a thread, the
command line, the notebook pictures, and a real headless Chromium driving the page.

The browser tests need Debian's ``chromium`` and ``chromium-driver`` and the ``selenium``
package; they are skipped, saying which is missing, where those are absent.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import qftsynth
from qftsynth.check import Certificate, check_design
from qftsynth.design import load_design
from qftsynth.problem import load_problem
from qftsynth.shape import Workbench, make_server
from qftsynth.shape.elements import check_elements, elements_from_rational, elements_rational

ROOT = Path(__file__).resolve().parents[2]
EX1 = ROOT / "problems" / "toolbox_ex1.toml"
EX2 = ROOT / "problems" / "toolbox_ex2.toml"
MANUAL1 = ROOT / "problems" / "designs" / "toolbox_ex1_manual.json"


def _screenshots(tmp_path: Path) -> Path:
    """Where the browser tests put their screenshots: ``$QFTSYNTH_SCREENSHOTS`` (the docs'
    pictures are made with ``QFTSYNTH_SCREENSHOTS=docs/images``), else the test's own folder —
    a test run leaves the tracked images alone."""
    where = os.environ.get("QFTSYNTH_SCREENSHOTS")
    out = Path(where) if where else tmp_path
    out.mkdir(parents=True, exist_ok=True)
    return out


class Client:
    """A JSON client of one workbench server (with the page's session token)."""

    def __init__(self, server) -> None:
        self.url = server.url
        self.token = server.token

    def get(self, path: str) -> tuple[int, object]:
        try:
            with urllib.request.urlopen(self.url + path.lstrip("/"), timeout=60) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as err:
            return err.code, json.loads(err.read())

    def post(
        self, path: str, body: object, *, raw: bytes | None = None, token: bool = True
    ) -> tuple[int, object]:
        data = raw if raw is not None else json.dumps(body).encode()
        headers = {"Content-Type": "application/json"}
        if token:
            headers["X-Qftsynth-Token"] = self.token
        req = urllib.request.Request(
            self.url + path.lstrip("/"), data=data, headers=headers, method="POST"
        )
        try:
            with urllib.request.urlopen(req, timeout=120) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as err:
            return err.code, json.loads(err.read())


@pytest.fixture(scope="module")
def ex1():
    return load_problem(EX1)


@pytest.fixture(scope="module")
def ex1_server(ex1):
    """One workbench server on toolbox_ex1 opened with the manual's hand design (the bounds
    are computed once for the module's tests, as once per problem in use)."""
    wb = Workbench(ex1, load_design(MANUAL1))
    server = make_server(wb)
    server.start_thread()
    yield server
    server.stop()


@pytest.fixture
def served(ex1_server, tmp_path):
    """The server's client and workbench, saving into an empty folder of this test."""
    wb = ex1_server.workbench
    wb.save_to = tmp_path / "design.json"
    yield Client(ex1_server), wb, tmp_path
    if wb.job is not None and wb.job.running:
        wb.job._thread.join(60)


def _state(k=379.0, z=42.0, p=165.0) -> dict:
    return {"controller": {"mode": "structure", "values": {"k": k, "z": z, "p": p}}}


# -- the API ---------------------------------------------------------------------------------


def test_problem_and_bounds_are_returned(served, ex1):
    client, _, _ = served
    code, pj = client.get("/api/problem")
    assert code == 200
    assert pj["name"] == "toolbox_ex1"
    # the hand design opens as the structure's parameters (the file lists k, z, p)
    assert pj["state"]["controller"] == {
        "mode": "structure",
        "values": {"k": 379.0, "z": 42.0, "p": 165.0},
    }
    assert [p["name"] for p in pj["controller"]["params"]] == ["k", "z", "p"]
    assert pj["controller"]["gain"] == "k"
    assert all(s["nichols"] for s in pj["specs"])
    code, b = client.get("/api/bounds")
    assert code == 200
    assert [f["omega"] for f in b["frequencies"]] == list(ex1.design_frequencies)
    assert len(b["labels"]) == 3
    # every design frequency has a combined bound and the stability bound's outline
    for f in b["frequencies"]:
        assert f["combined"] and f["combined"][0]["phase"]
        assert "robust stability |T| <= 1.2" in [s["label"] for s in f["specs"]]
    assert b["grid"]


def test_loop_changes_when_a_zero_changes(served, ex1):
    client, wb, _ = served
    code, a = client.post("/api/loop", _state(z=42.0))
    assert code == 200
    code, b = client.post("/api/loop", _state(z=10.0))
    assert code == 200
    assert len(a["phase"]) == len(a["omega"]) == len(a["mag"])
    assert a["phase"] != b["phase"] and a["mag"] != b["mag"]
    # the zero lifts the phase: at 10 rad/s the loop is further from −180° with z = 10
    k = [m["omega"] for m in a["marks"]].index(10.0)
    assert b["marks"][k]["phase"] > a["marks"][k]["phase"] + 10
    # the points are the report's own nominal loop
    from qftsynth.viz.report import nominal_loop

    L0 = nominal_loop(ex1, wb.design_of(_state(z=10.0)), np.asarray(b["omega"]))
    assert np.allclose(b["mag"], 20 * np.log10(np.abs(L0)), atol=2e-3)
    # fast: a few milliseconds in the server
    times = []
    for z in np.geomspace(1, 500, 20):
        t = time.perf_counter()
        wb.loop(_state(z=float(z)))
        times.append(time.perf_counter() - t)
    assert statistics.median(times) < 0.02


def test_check_equals_the_projects_checker(served, ex1):
    client, wb, _ = served
    code, c = client.post("/api/check", _state())
    assert code == 200
    cert = check_design(ex1, load_design(MANUAL1))
    assert c["status"] == cert.status == "fail"
    assert [s["worst_excess_db"] for s in c["specs"]] == [r.worst_excess_db for r in cert.specs]
    assert [s["at_omega"] for s in c["specs"]] == [r.at_omega for r in cert.specs]
    assert c["plants_checked"] == cert.plants_checked
    # the manual's design violates |T| <= 1.2 by about 0.25 dB near 67 rad/s (README)
    worst = c["specs"][0]
    assert not worst["met"] and 0.2 < worst["worst_excess_db"] < 0.3
    assert 50 < worst["at_omega"] < 80


def test_save_writes_the_projects_format_and_refuses_to_overwrite(served, ex1):
    client, _, folder = served
    code, r = client.post("/api/save", {"state": _state(z=40.0)})
    assert code == 200, r
    path = Path(r["path"])
    assert path == folder / "design.json"
    d = load_design(path)
    assert d.problem == "toolbox_ex1"
    assert d.parameters["controller"] == {"k": 379.0, "z": 40.0, "p": 165.0}
    before = path.read_bytes()
    code, r = client.post("/api/save", {"state": _state(z=30.0)})
    assert code == 400 and "exists" in r["error"]
    assert path.read_bytes() == before
    code, r = client.post("/api/save", {"state": _state(z=30.0), "overwrite": True})
    assert code == 200
    assert load_design(path).parameters["controller"]["z"] == 30.0
    # the saved design checks like the page's state
    code, c = client.post("/api/check", _state(z=30.0))
    cert = check_design(ex1, load_design(path))
    assert [s["worst_excess_db"] for s in c["specs"]] == [r.worst_excess_db for r in cert.specs]


BAD_REQUESTS = [
    (
        "/api/loop",
        {"controller": {"mode": "elements", "elements": [{"type": "pole"}]}},
        "unknown element type",
    ),
    (
        "/api/loop",
        {"controller": {"mode": "elements", "elements": [{"type": "real_zero", "w": "ten"}]}},
        "elements[0].w: must be a finite number",
    ),
    (
        "/api/loop",
        {"controller": {"mode": "elements", "elements": [{"type": "real_zero", "w": 1, "q": 2}]}},
        "unknown field",
    ),
    (
        "/api/loop",
        {"controller": {"mode": "elements", "elements": [{"type": "real_zero"}]}},
        "elements[0].w",
    ),
    (
        "/api/loop",
        {"controller": {"mode": "elements", "elements": [{"type": "real_zero", "w": 3}]}},
        "improper",
    ),
    ("/api/loop", _state(z=1e6), "controller.values.z: 1e+06 outside the structure's range"),
    ("/api/loop", _state(k=-1.0), "controller.values.k"),
    (
        "/api/loop",
        {"controller": {"mode": "structure", "values": {"k": 1, "z": 1}}},
        "controller.values.p",
    ),
    ("/api/loop", {"controller": {"mode": "sketch"}}, "mode must be"),
    ("/api/loop", [], "must be a JSON object"),
    (
        "/api/check",
        {"controller": {"mode": "structure", "values": {"k": 1, "z": 1, "p": 1, "w": 2}}},
        "'w' is not a parameter",
    ),
    (
        "/api/design",
        {
            "format": "qftsynth-design/1",
            "problem": "toolbox_ex2",
            "controller": {"num": [1], "den": [1, 1]},
        },
        "made for problem 'toolbox_ex2'",
    ),
    (
        "/api/design",
        {"format": "qftsynth-design/1", "controller": {"num": [1]}},
        "needs num and den",
    ),
    ("/api/save", {"state": _state(z=-3.0)}, "outside the structure's range"),
    ("/api/save", {"state": _state(), "name": "../escape.json"}, "plain file name"),
    ("/api/save", {"state": _state(), "name": "/tmp/x.json"}, "plain file name"),
    ("/api/save", {"state": _state(), "overwrite": "yes"}, "overwrite: must be true or false"),
    ("/api/synth", {"state": _state(), "time_limit": -5}, "time_limit"),
    (
        "/api/compare",
        {"controller": {"mode": "structure", "values": {"k": 1}}},
        "controller.values",
    ),
    ("/api/loop", {**_state(), "eso": {"b0": 1, "omega0": 1}}, "eso: the problem has no [eso]"),
    ("/api/loop", {**_state(), "plant": {}}, "plant: unknown part"),
    (
        "/api/check",
        {"controller": {"mode": "elements", "elements": [{"type": "real_pole", "w": 0}]}},
        "a pole or zero at 0",
    ),
    # a negative frequency is refused, not read as a right-half-plane root (that is "rhp")
    (
        "/api/loop",
        {
            "controller": {
                "mode": "elements",
                "elements": [{"type": "gain", "k": 1}, {"type": "real_pole", "w": -3.2}],
            }
        },
        "controller.elements[1].w: -3.2: a frequency must be > 0",
    ),
    (
        "/api/check",
        {
            "controller": {
                "mode": "elements",
                "elements": [{"type": "real_zero", "w": -1}, {"type": "real_pole", "w": 9}],
            }
        },
        "controller.elements[0].w: -1: a frequency must be > 0",
    ),
    (
        "/api/loop",
        {
            "controller": {
                "mode": "elements",
                "elements": [{"type": "complex_pole", "zeta": 0.3, "wn": -5}],
            }
        },
        "controller.elements[0].wn: -5: a frequency must be > 0",
    ),
    (
        "/api/loop",
        {
            "controller": {
                "mode": "elements",
                "elements": [{"type": "complex_pole", "zeta": -0.3, "wn": 5}],
            }
        },
        "controller.elements[0].zeta: -0.3: a damping ratio must be",
    ),
    (
        "/api/loop",
        {
            "controller": {
                "mode": "elements",
                "elements": [{"type": "lead_lag", "phase": 30, "w": -2}],
            }
        },
        "controller.elements[0].w",
    ),
    (
        "/api/loop",
        {
            "controller": {
                "mode": "elements",
                "elements": [{"type": "real_pole", "w": 3, "rhp": "yes"}],
            }
        },
        "controller.elements[0].rhp: must be true or false",
    ),
    (
        "/api/save",
        {
            "state": {
                "controller": {"mode": "elements", "elements": [{"type": "real_pole", "w": -3.2}]}
            }
        },
        "a frequency must be > 0",
    ),
]


@pytest.mark.parametrize(
    "path,body,needle", BAD_REQUESTS, ids=[f"{p}-{n[:20]}" for p, _, n in BAD_REQUESTS]
)
def test_bad_input_is_a_400_the_server_stays_up_and_no_file_is_written(served, path, body, needle):
    client, _, folder = served
    code, r = client.post(path, body)
    assert code == 400, r
    assert needle in r["error"], r["error"]
    assert client.get("/api/problem")[0] == 200
    assert client.post("/api/loop", _state())[0] == 200
    assert list(folder.iterdir()) == []
    assert not (folder.parent / "escape.json").exists()


def test_malformed_json_and_missing_token(served):
    client, _, folder = served
    code, r = client.post("/api/loop", None, raw=b"{not json")
    assert code == 400 and "invalid JSON" in r["error"]
    code, r = client.post("/api/save", {"state": _state()}, token=False)
    assert code == 403 and "token" in r["error"]
    assert list(folder.iterdir()) == []
    assert client.get("/api/nothing")[0] == 404
    with urllib.request.urlopen(client.url + "favicon.ico", timeout=30) as r:
        assert r.status == 204
    assert client.get("/api/problem")[0] == 200


def test_a_design_of_this_problem_opens(served):
    client, _, _ = served
    manual = json.loads(MANUAL1.read_text())
    code, r = client.post("/api/design", manual)
    assert code == 200
    assert r["state"]["controller"]["values"] == {"k": 379.0, "z": 42.0, "p": 165.0}


def test_structure_to_elements_keeps_the_loop(served):
    client, _, _ = served
    code, r = client.post("/api/elements", _state())
    assert code == 200
    els = r["state"]["controller"]
    assert els["mode"] == "elements"
    assert [e["type"] for e in els["elements"]] == ["gain", "real_zero", "real_pole"]
    a = client.post("/api/loop", _state())[1]
    b = client.post("/api/loop", r["state"])[1]
    assert np.allclose(a["mag"], b["mag"], atol=2e-3)
    assert np.allclose(a["phase"], b["phase"], atol=2e-3)


def test_a_design_not_of_the_structure_opens_as_elements():
    p = load_problem(EX2)
    wb = Workbench(p, load_design(ROOT / "problems" / "designs" / "toolbox_ex2_manual.json"))
    st = wb.initial["controller"]
    assert st["mode"] == "elements"
    d = wb.design_of(wb.initial)
    manual = load_design(ROOT / "problems" / "designs" / "toolbox_ex2_manual.json")
    assert np.allclose(d.controller.num, manual.controller.num, rtol=1e-8)
    assert np.allclose(d.controller.den, manual.controller.den, rtol=1e-8)
    loop = wb.loop(wb.initial)
    tv = loop["tracking"]
    assert tv["specs"][0]["upper"] and tv["plants"] > 1
    assert all(
        a >= b for a, b in zip(tv["max"], tv["min"], strict=True) if a is not None and b is not None
    )


def test_specs_without_a_nichols_bound_are_named_and_margins_drawn():
    p = load_problem(ROOT / "problems" / "literature" / "rct-gphc-integrating-delay-pid.toml")
    wb = Workbench(p)
    pj = wb.problem_json()
    margins = [s for s in pj["specs"] if s["kind"] in ("gain_margin", "phase_margin")]
    assert margins and all(not s["nichols"] and "excluded cross" in s["note"] for s in margins)
    assert pj["margins"]["gain_db"] == pytest.approx(20 * np.log10(2))
    assert pj["margins"]["phase_deg"] == 60
    assert wb.loop(wb.initial)["marks"]


def test_tabulated_tracking_bounds_stay_on_their_table():
    wb = Workbench(load_problem(ROOT / "problems" / "toolbox_ex2_tabulated.toml"))
    tv = wb.loop(wb.initial)["tracking"]
    w = np.asarray(wb.omega)
    upper = np.array([np.nan if v is None else v for v in tv["specs"][0]["upper"]])
    assert np.all(np.isnan(upper[w < 0.1])) and np.isfinite(upper[(w > 0.2) & (w < 10)]).all()


def test_structure_markers_name_the_parameter_of_each_corner(served):
    client, wb, _ = served
    code, loop = client.post("/api/loop", _state(z=42.0, p=165.0))
    assert code == 200
    assert loop["structure_markers"] == [
        {"type": "real_zero", "w": pytest.approx(42.0), "param": "z", "exponent": 1.0},
        {"type": "real_pole", "w": pytest.approx(165.0), "param": "p", "exponent": 1.0},
    ]
    # a PID in polynomial form: the zeros' ω_n = √(b0/b2) moves with b0 as its square root;
    # the fixed pole at 83.33 rad/s has no parameter (dragging it needs the element list)
    p = load_problem(ROOT / "problems" / "literature" / "rct-gphc-integrating-delay-pid.toml")
    pid = Workbench(p)
    m = pid.structure_markers(pid.initial["controller"]["values"])
    assert [(x["type"], x["param"]) for x in m] == [("complex_zero", "b0"), ("real_pole", None)]
    assert m[0]["exponent"] == pytest.approx(0.5)


def test_elements_round_trip():
    els = check_elements(
        [
            {"type": "gain", "k": 2.0},
            {"type": "integrator"},
            {"type": "real_zero", "w": 3.0},
            {"type": "real_pole", "w": 30.0},
            {"type": "complex_pole", "zeta": 0.3, "wn": 50.0},
            {"type": "lead_lag", "phase": 40.0, "w": 5.0},
            {"type": "notch", "w": 20.0, "zeta_z": 0.05, "zeta_p": 0.5},
        ]
    )
    rf = elements_rational(els)
    w = np.geomspace(0.01, 1e3, 50)
    back = elements_rational(check_elements(elements_from_rational(rf)))
    assert np.allclose(back.frequency_response(w), rf.frequency_response(w), rtol=1e-7)
    # the lead network's phase peaks at its ω with the requested phase
    lead = elements_rational(check_elements([{"type": "lead_lag", "phase": 40.0, "w": 5.0}]))
    assert np.degrees(np.angle(lead.frequency_response([5.0])))[0] == pytest.approx(40.0)


def test_a_right_half_plane_element_is_an_explicit_choice(served):
    client, _, _ = served
    # "rhp": true puts the root at +ω (−s/ω + 1); the magnitude is that of the left-half-plane
    # root, the phase is not: the loop differs
    lhp = [
        {"type": "gain", "k": 300.0},
        {"type": "real_pole", "w": 3.2},
        {"type": "real_pole", "w": 200.0},
    ]
    rhp = [dict(e) for e in lhp]
    rhp[1]["rhp"] = True
    c1, a = client.post("/api/loop", {"controller": {"mode": "elements", "elements": lhp}})
    c2, b = client.post("/api/loop", {"controller": {"mode": "elements", "elements": rhp}})
    assert c1 == c2 == 200
    assert a["mag"] == b["mag"] and a["phase"] != b["phase"]
    rf = elements_rational(check_elements(rhp))
    assert sorted(np.roots(rf.den).real) == pytest.approx([-200.0, 3.2])
    # and back: a right-half-plane root of a design opens as a ticked element, ω > 0
    back = elements_from_rational(rf)
    pole = next(e for e in back if e["type"] == "real_pole" and e.get("rhp"))
    assert pole["w"] == pytest.approx(3.2)
    assert all(e.get("w", 1) > 0 and e.get("wn", 1) > 0 for e in back)
    pair = check_elements([{"type": "complex_zero", "zeta": 0.2, "wn": 5.0, "rhp": True}])
    z = np.roots(elements_rational(pair).num)
    assert np.all(z.real > 0) and np.abs(z) == pytest.approx([5.0, 5.0])
    assert elements_from_rational(elements_rational(pair))[1]["rhp"] is True
    # the page gets the ranges the server enforces, to refuse a value at the box
    pj = client.get("/api/problem")[1]
    assert pj["element_fields"]["real_pole"]["w"] == [0.0, 1e9]
    assert "real_zero" in pj["rhp_types"] and "gain" not in pj["rhp_types"]


def test_compare_objective_rows_are_the_synthesis_objectives(ex1):
    from qftsynth.synth.objectives import objective_values

    wb = Workbench(ex1)
    hand = wb.design_of(_state(k=379.0, z=42.0, p=165.0))
    other = wb.design_of(_state(k=100.0, z=100.0, p=300.0))
    rows = wb._objective_rows([hand, other], ["hand (this page)", "other"])
    assert [r[0] for r in rows] == ["high-frequency gain of C (dB) — the objective"]
    for d, cell in zip((hand, other), rows[0][1:3], strict=True):
        ov = objective_values(
            d.controller.num,
            d.controller.den,
            ex1.plant.nominal_response,
            min(ex1.design_frequencies),
            (ex1.check.omega_min, ex1.check.omega_max),
        )
        assert cell == f"{ov.hf_gain_db:.2f}"
        assert float(cell) == pytest.approx(20 * np.log10(d.controller.hf_gain()), abs=0.01)
    # k·p/z: 379·165/42 against 100·300/100, the smaller high-frequency gain wins
    assert rows[0][3] == "other"
    # another objective is added as its own row
    from dataclasses import replace

    wb2 = Workbench(replace(ex1, objective="max_lf_gain"))
    rows2 = wb2._objective_rows([hand, other], ["hand (this page)", "other"])
    assert [r[0] for r in rows2] == [
        "high-frequency gain of C (dB)",
        "low-frequency gain of C (dB) — the objective",
    ]
    assert rows2[1][3] == "hand (this page)"


def test_synthesis_is_refused_while_one_runs(served, monkeypatch):
    client, wb, _ = served
    import threading

    gate = threading.Event()
    monkeypatch.setattr(
        "qftsynth.synth.driver.run_synthesis", lambda *a, **k: gate.wait(30) and None
    )
    code, r = client.post("/api/synth", {"state": _state()})
    assert code == 200 and "warm start" in r["note"]
    code, r = client.post("/api/synth", {"state": _state()})
    assert code == 409
    assert client.get("/api/synth")[1]["state"] == "running"
    gate.set()
    for _ in range(100):
        if client.get("/api/synth")[1]["state"] != "running":
            break
        time.sleep(0.05)
    # the stand-in returned no result: reported on the page, the server keeps serving
    assert client.get("/api/synth")[1]["state"] == "error"
    assert client.get("/api/problem")[0] == 200


@pytest.mark.slow
def test_synthesise_from_here_returns_a_certified_design(served):
    client, _, _ = served
    code, r = client.post("/api/synth", {"state": _state(), "time_limit": 300})
    assert code == 200
    for _ in range(600):
        s = client.get("/api/synth")[1]
        if s["state"] != "running":
            break
        time.sleep(1)
    assert s["state"] == "done", s
    assert s["result"]["status"] == "feasible"
    assert s["result"]["certificate"]["status"] == "pass"
    state = s["result"]["state"]
    assert state["controller"]["mode"] == "structure"
    code, c = client.post("/api/check", state)
    assert c["passed"]


# -- check progress, compare -------------------------------------------------------------------


def test_check_progress_is_polled_and_a_second_check_waits(served, monkeypatch):
    client, wb, _ = served
    import threading

    gate, told = threading.Event(), threading.Event()

    def slow_check(problem, design, *, progress=None, **kw):
        progress(0.5, "halfway")
        told.set()
        gate.wait(30)
        progress(1.0, "done")
        return check_design(problem, design, **kw)

    monkeypatch.setattr("qftsynth.check.check_design", slow_check)
    out: dict = {}
    t = threading.Thread(target=lambda: out.update(r=client.post("/api/check", _state())))
    t.start()
    try:
        assert told.wait(30)
        code, s = client.get("/api/check")
        assert code == 200 and s["state"] == "running"
        assert s["fraction"] == 0.5 and s["stage"] == "halfway"
        # one check (or comparison) at a time: the second is refused, not queued
        code, r = client.post("/api/check", _state())
        assert code == 409 and "already running" in r["error"]
        code, r = client.post("/api/compare", _state())
        assert code in (400, 409)
    finally:
        gate.set()
        t.join(60)
    code, c = out["r"]
    assert code == 200 and c["status"] == "fail"
    s = client.get("/api/check")[1]
    assert s["state"] == "done" and s["fraction"] == 1.0


def test_checker_progress_only_observes(ex1):
    d = load_design(MANUAL1)
    told: list[tuple[float, str]] = []
    a = check_design(ex1, d, progress=lambda f, stage: told.append((f, stage)))
    b = check_design(ex1, d)
    assert [r.worst_excess_db for r in a.specs] == [r.worst_excess_db for r in b.specs]
    assert [r.at_omega for r in a.specs] == [r.at_omega for r in b.specs]
    fractions = [f for f, _ in told]
    assert fractions == sorted(fractions) and fractions[0] == 0.0 and fractions[-1] == 1.0
    # the main scan reports per plant block: more than the stage boundaries alone
    assert sum("plants ×" in s for _, s in told) >= 3


def test_compare_says_when_there_is_nothing_to_compare_with(ex1):
    wb = Workbench(ex1)
    server = make_server(wb)
    server.start_thread()
    try:
        client = Client(server)
        assert client.get("/api/compare")[1]["against"] is None
        code, r = client.post("/api/compare", _state())
        assert code == 400
        assert r["error"].startswith("compare: nothing to compare with")
        assert "Synthesise from here" in r["error"] and "open a design file" in r["error"]
        assert client.get("/api/problem")[0] == 200
    finally:
        server.stop()


@pytest.mark.slow
def test_compare_is_the_compare_commands_table(served, ex1, capsys):
    from qftsynth.compare import excess_rows, run_compare

    client, wb, folder = served
    manual = json.loads(MANUAL1.read_text())
    assert client.post("/api/design", manual)[0] == 200
    assert client.get("/api/compare")[1]["against"] == "toolbox_ex1_manual"
    code, r = client.post("/api/compare", _state(z=30.0))
    assert code == 200, r
    assert r["header"] == ["spec", "hand (this page)", "toolbox_ex1_manual", "winner"]
    assert r["against"] == "toolbox_ex1_manual"
    # the rows are compare's own for the same two designs
    from dataclasses import replace

    hand = replace(wb.design_of(_state(z=30.0)), name="hand (this page)")
    res = run_compare(ex1, [hand, replace(load_design(MANUAL1), name="toolbox_ex1_manual")])
    assert (r["header"], r["rows"]) == tuple(excess_rows(res))
    # the Compare view adds the objective: the high-frequency gain of C, per design
    hf = r["objective_rows"][0]
    assert hf[0].startswith("high-frequency gain of C (dB)")
    assert [float(x) for x in hf[1:3]] == pytest.approx(
        [
            20 * np.log10(hand.controller.hf_gain()),
            20 * np.log10(load_design(MANUAL1).controller.hf_gain()),
        ],
        abs=0.01,
    )
    verdicts = next(row for row in r["rows"] if row[0] == "checker verdict")
    # the manual's zero at 42 rad/s misses |T| <= 1.2 by 0.25 dB; moved to 30 it passes
    assert verdicts[1:3] == ["PASS", "FAIL"]
    # ... and what `qftsynth compare` prints on the saved hand design
    assert client.post("/api/save", {"state": _state(z=30.0)})[0] == 200
    from qftsynth.cli import main

    capsys.readouterr()
    assert main(["compare", str(EX1), str(folder / "design.json"), str(MANUAL1), "--json"]) == 0
    cli = json.loads(capsys.readouterr().out)
    assert [s["worst_excess_db"] for s in cli["designs"][0]["specs"]] == [
        s["worst_excess_db"] for s in r["json"]["designs"][0]["specs"]
    ]
    s = client.get("/api/compare")[1]
    assert s["state"] == "done" and s["fraction"] == 1.0


# -- loops without a Nichols bound: sampled-data, ESO, general maps ----------------------------


@pytest.mark.slow
def test_a_sampled_data_problem_opens_in_the_w_plane():
    from qftsynth.viz.report import nominal_loop

    p = load_problem(ROOT / "problems" / "toolbox_ex1_sampled.toml")
    synth = load_design(ROOT / "problems" / "designs" / "toolbox_ex1_sampled_synth.json")
    wb = Workbench(p, synth)
    pj = wb.problem_json()
    assert pj["sampling"]["dt"] == 0.002 and "Tustin" in pj["loop"]
    # the synthesis' w-plane structure values, and back to the same C(z)
    assert pj["state"]["controller"] == {
        "mode": "structure",
        "values": synth.parameters["controller"],
    }
    d = wb.design_of(wb.initial)
    assert d.controller.dt == 0.002 and d.parameters["w_plane_dt"] == 0.002
    assert np.allclose(d.controller.num, synth.controller.num, rtol=1e-9)
    assert np.allclose(d.controller.den, synth.controller.den, rtol=1e-9)
    # the chart is the sampled loop (up to Nyquist), and the certified design clears its bounds
    loop = wb.loop(wb.initial)
    assert max(loop["omega"]) < np.pi / 0.002
    L0 = nominal_loop(p, d, np.asarray(wb.omega))
    assert np.allclose(loop["mag"], 20 * np.log10(np.abs(L0)), atol=2e-3)
    assert all(s["nichols"] for s in pj["specs"])
    assert not any(m["violated"] for m in loop["marks"])
    c = wb.check(wb.initial)
    assert c["passed"]
    assert [s["worst_excess_db"] for s in c["specs"]] == pytest.approx(
        [s["worst_excess_db"] for s in synth.certificate["specs"]], abs=1e-6
    )
    # an element list is in the w-plane too: the same C(z) after "Edit as elements"
    els = wb.as_elements(wb.initial)
    d2 = wb.design_of(els)
    assert np.allclose(
        d2.controller.frequency_response(wb.omega),
        d.controller.frequency_response(wb.omega),
        rtol=1e-7,
    )
    # a design sampled at another rate is refused with both sample times
    from dataclasses import replace

    from qftsynth.design import RationalFunction

    other = replace(synth, controller=RationalFunction((1.0, -0.5), (1.0, -0.9), 0.01))
    with pytest.raises(Exception, match="0.01 s, the problem at Ts = 0.002 s"):
        wb.state_of(other)


def test_discrete_designs_open_exactly_or_as_elements():
    # a synthesis at its range end writes p = 100.00000000000004: opened on the range's end
    p = load_problem(ROOT / "problems" / "gbt_el_eso_sampled.toml")
    d = load_design(ROOT / "problems" / "designs" / "gbt_el_eso_sampled_synth.json")
    wb = Workbench(p, d)
    assert wb.initial["controller"]["mode"] == "structure"
    assert wb.initial["controller"]["values"]["p"] == 100.0
    w = wb.omega
    got = wb.design_of(wb.initial)
    assert np.allclose(
        got.controller.frequency_response(w), d.controller.frequency_response(w), rtol=1e-6
    )
    # a published C(z) by matched pole-zero: its listed w-plane values are another C(z), so it
    # opens as the exact element list of its inverse Tustin map (Check = `qftsynth check`)
    p = load_problem(ROOT / "problems" / "literature" / "oqsyn-digital-sampled-data.toml")
    d = load_design(
        ROOT / "problems" / "literature" / "designs" / "oqsyn-digital-sampled-data_published.json"
    )
    wb = Workbench(p, d)
    assert wb.initial["controller"]["mode"] == "elements"
    got = wb.design_of(wb.initial)
    assert np.allclose(
        got.controller.frequency_response(wb.omega),
        d.controller.frequency_response(wb.omega),
        rtol=1e-7,
    )


def test_an_eso_problem_shows_its_maps_in_magnitude_plots():
    from qftsynth.check import loop_response

    p = load_problem(ROOT / "problems" / "gbt_az.toml")
    synth = load_design(ROOT / "problems" / "designs" / "gbt_az_synth.json")
    wb = Workbench(p, synth)
    pj = wb.problem_json()
    kinds = {s["name"]: s for s in pj["specs"]}
    eso = [s for s in pj["specs"] if s["kind"] in ("eso_sensitivity", "model_matching")]
    assert eso and all(not s["nichols"] and s["magnitude"] and "ESO map" in s["note"] for s in eso)
    assert [s["nichols"] for s in kinds.values() if s["kind"] == "stability"] == [True]
    st = pj["state"]
    assert st["eso"]["omega0"] == synth.eso.omega0 and st["eso"]["b0"] == synth.eso.b0
    assert st["eso"]["feedforward"]["mode"] == "structure"
    assert st["controller"]["mode"] == "structure"
    d = wb.design_of(st)
    assert np.allclose(d.controller.num, synth.controller.num, rtol=1e-8)
    assert np.allclose(d.eso.feedforward.den, synth.eso.feedforward.den, rtol=1e-8)
    loop = wb.loop(st)
    mags = {m["label"]: m for m in loop["magnitudes"]}
    assert set(mags) == {s["name"] for s in eso}
    # the view is the checker's quantity over the design sample
    lr = loop_response(d, p.plant.response(wb.omega), wb.omega, sensor=None)
    spec = next(s for s in p.all_specs if s.kind == "eso_sensitivity")
    q = 20 * np.log10(np.abs(lr.quantity(spec)))
    m = mags[spec.name]
    assert np.allclose(np.asarray(m["max"], float), q.max(axis=0), atol=2e-3)
    assert m["upper"] is not None and any(v is not None for v in m["upper"])
    # Check is the full checker, ESO specs included: `qftsynth check` on the file
    c = wb.check(st)
    assert c["passed"]
    assert [s["worst_excess_db"] for s in c["specs"]] == pytest.approx(
        [r.worst_excess_db for r in check_design(p, synth).specs], abs=1e-6
    )
    # bad ESO input: a clear message, nothing changes
    bad = json.loads(json.dumps(st))
    bad["eso"]["omega0"] = 500.0
    with pytest.raises(Exception, match=r"eso.omega0: 500 outside the problem's range"):
        wb.loop(bad)


def test_a_general_map_without_a_nichols_bound_is_drawn_as_magnitudes():
    p = load_problem(ROOT / "problems" / "toolbox_ex2_sensor.toml")
    wb = Workbench(p)
    pj = wb.problem_json()
    general = [s for s in pj["specs"] if s["kind"] == "general"]
    assert general and all(not s["nichols"] and s["magnitude"] for s in general)
    loop = wb.loop(wb.initial)
    (m,) = [x for x in loop["magnitudes"] if x["kind"] == "general"]
    d = wb.design_of(wb.initial)
    from qftsynth.check import loop_response

    spec = next(s for s in p.specs if s.kind == "general")
    lr = loop_response(d, p.plant.response(wb.omega), wb.omega, p.sensor_response(wb.omega))
    q = 20 * np.log10(np.abs(lr.quantity(spec)))
    assert np.allclose(np.asarray(m["nominal"], float), q[p.plant.nominal_index], atol=2e-3)
    assert m["plants"] == q.shape[0]


def test_cascade_and_mimo_problems_are_refused_with_the_reason(capsys):
    from qftsynth.cli import main

    for path, word in (
        (ROOT / "problems" / "cascade_motor.toml", "cascade"),
        (ROOT / "problems" / "literature" / "mimo" / "tbx-ex15-mimo-2x2.toml", "MIMO"),
    ):
        assert main(["shape", str(path), "--no-browser"]) == 2
        err = capsys.readouterr().err
        assert word in err and "no single loop" in err and "Traceback" not in err


# -- command line, notebooks ---------------------------------------------------------------


def test_cli_bad_problem_or_design_exits_2(tmp_path, capsys):
    from qftsynth.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text('format = "qftsynth-problem/1"\nname = "x"\n')
    assert main(["shape", str(bad), "--no-browser"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("qftsynth: error:") and "Traceback" not in err
    assert main(["shape", str(tmp_path / "missing.toml"), "--no-browser"]) == 2
    other = tmp_path / "other.json"
    other.write_text(
        json.dumps(
            {
                "format": "qftsynth-design/1",
                "problem": "toolbox_ex2",
                "controller": {"num": [1], "den": [1, 1]},
            }
        )
    )
    assert main(["shape", str(EX1), str(other), "--no-browser"]) == 2
    err = capsys.readouterr().err
    assert "other.json" in err and "toolbox_ex2" in err
    assert main(["shape", str(EX1), "--no-browser", "--port", "70000"]) == 2


def test_cli_serves_and_stops_on_ctrl_c(tmp_path):
    # this checkout first on the path: the test runs from an empty folder
    env = dict(
        os.environ,
        PYTHONUNBUFFERED="1",
        PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    )
    proc = subprocess.Popen(
        [sys.executable, "-m", "qftsynth.cli", "shape", str(EX1), "--no-browser", "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        env=env,
    )
    try:
        line = proc.stdout.readline()
        assert "http://127.0.0.1:" in line, line + proc.stderr.read()
        url = line.split(" on ", 1)[1].split()[0]
        with urllib.request.urlopen(url + "api/problem", timeout=30) as r:
            assert json.loads(r.read())["name"] == "toolbox_ex1"
        with urllib.request.urlopen(url, timeout=30) as r:
            page = r.read().decode()
        assert "__QFTSYNTH_TOKEN__" not in page and "qftsynth-token" in page
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
        assert "stopped" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert list(tmp_path.iterdir()) == []


def test_viz_nichols_and_rich_displays(ex1):
    from matplotlib.figure import Figure

    from qftsynth.viz import nichols

    d = load_design(MANUAL1)
    fig = nichols(ex1, d)
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    assert any(line.get_label().startswith("ω = 100") for line in ax.get_lines())
    assert "toolbox_ex1" in d._repr_html_()
    cert = check_design(ex1, d)
    assert "VIOLATED" in cert._repr_html_()
    # in IPython the figures come from the formatters qftsynth installs (the objects' modules
    # never import viz): a stand-in shell records what is registered
    formatters: dict = {}
    shell = SimpleNamespace(
        display_formatter=SimpleNamespace(
            formatters={"image/png": SimpleNamespace(for_type=formatters.__setitem__)}
        )
    )
    qftsynth.load_ipython_extension(shell)
    assert formatters[type(d)](d).startswith(b"\x89PNG")
    assert formatters[type(cert)](cert).startswith(b"\x89PNG")
    assert formatters[type(cert)](Certificate.from_json(cert.to_json())) is None  # no curves


# -- a real browser --------------------------------------------------------------------------

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
#: seconds between the waits' looks at the page: selenium's default, 0.5 s, would cost up to
#: half a second per edit of the 50-edit latency run (the page answers in tens of ms)
POLL = 0.05
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"


def _browser_missing() -> str:
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install selenium)"
    for exe, pkg in ((CHROMIUM, "chromium"), (CHROMEDRIVER, "chromium-driver")):
        if not os.access(exe, os.X_OK):
            return f"{exe} not found (apt-get install -y {pkg})"
    return ""


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    reason = _browser_missing()
    if reason:
        pytest.skip(f"no headless browser: {reason}")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--disable-dev-shm-usage",
        "--window-size=1500,950",
        f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}",
    ):
        opts.add_argument(a)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    driver.set_page_load_timeout(60)
    yield driver
    driver.quit()


def _open(browser, server) -> float:
    """Load the page; the page's own load time (navigation start to first full drawing)."""
    from selenium.webdriver.support.ui import WebDriverWait

    # as `qftsynth shape` does before it serves: the bounds once, ahead of the page
    server.workbench.bounds_json()
    browser.get(server.url)
    WebDriverWait(browser, 60, POLL).until(
        lambda d: d.execute_script("return window.qft && window.qft.ready")
    )
    # qft.loadMs is performance.now() when the first drawing is done: from navigation start
    return float(browser.execute_script("return window.qft.loadMs"))


def _set_param(browser, element_id: str, value: float) -> int:
    """Type a value into a number input as a user would; returns the loop count before."""
    n = browser.execute_script("return window.qft.loopCount")
    browser.execute_script(
        "const e = document.getElementById(arguments[0]); e.value = arguments[1];"
        "e.dispatchEvent(new Event('change')); e.dispatchEvent(new Event('input'));",
        element_id,
        value,
    )
    return n


def _wait_loop(browser, after: int) -> None:
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(browser, 30, POLL).until(
        lambda d: d.execute_script("return window.qft.loopCount > arguments[0]", after)
    )


def _wait_idle(browser) -> None:
    """Until the page has no loop request in flight or queued: it shows the last edit."""
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(browser, 30, POLL).until(lambda d: d.execute_script("return window.qft.idle()"))


@pytest.mark.slow
def test_browser_shapes_checks_saves_and_synthesises_toolbox_ex1(browser, ex1, tmp_path, capsys):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    wb = Workbench(ex1, save_to=tmp_path / "design.json")
    server = make_server(wb)
    server.start_thread()
    try:
        load_s = _open(browser, server) / 1e3
        # the bounds and the loop, read from the page
        assert browser.execute_script("return window.qft.bounds.frequencies.length") == 4
        assert len(browser.find_elements(By.CSS_SELECTOR, "path.bound")) >= 10
        assert len(browser.find_elements(By.CSS_SELECTOR, "circle.mark")) == 4
        d0 = browser.find_element(By.ID, "l0").get_attribute("d")
        assert d0.count("L") > 100
        # one zero changes: L0 moves
        n = _set_param(browser, "param-controller-z", 42)
        _wait_loop(browser, n)
        d1 = browser.find_element(By.ID, "l0").get_attribute("d")
        assert d1 != d0
        for name, v in (("k", 379), ("p", 165)):
            _wait_loop(browser, _set_param(browser, f"param-controller-{name}", v))
        state = browser.execute_script("return window.qft.state")
        assert state["controller"]["values"] == {"k": 379, "z": 42, "p": 165}
        # on the structure, the zero's marker sits on L0 at 42 rad/s; dragging it sideways
        # changes the parameter z (within its range) and Undo puts it back
        from selenium.webdriver.common.action_chains import ActionChains

        zero = browser.find_element(By.CSS_SELECTOR, 'g.element-marker[data-param="z"]')
        assert float(zero.get_attribute("data-omega")) == pytest.approx(42)
        n = browser.execute_script("return window.qft.loopCount")
        ActionChains(browser).move_to_element(zero).click_and_hold().move_by_offset(
            -20, 0
        ).move_by_offset(-20, 0).release().perform()
        _wait_loop(browser, n)
        _wait_idle(browser)
        z1 = browser.execute_script("return window.qft.state.controller.values.z")
        assert z1 != 42 and 0.1 <= z1 <= 1000
        assert float(
            browser.find_element(By.ID, "param-controller-z").get_attribute("value")
        ) == pytest.approx(z1)
        n = browser.execute_script("return window.qft.loopCount")
        browser.find_element(By.ID, "btn-undo").click()
        _wait_loop(browser, n)
        assert browser.execute_script("return window.qft.state.controller.values") == {
            "k": 379,
            "z": 42,
            "p": 165,
        }
        # Check: the project's certificate, the violated spec marked on the chart
        browser.find_element(By.ID, "btn-check").click()
        WebDriverWait(browser, 120, POLL).until(
            lambda d: d.find_elements(By.CSS_SELECTOR, "#cert-table tr.violated")
        )
        row = browser.find_element(By.CSS_SELECTOR, "#cert-table tr.violated")
        excess = float(row.get_attribute("data-excess"))
        assert browser.find_elements(By.CSS_SELECTOR, "path.violation")
        # the progress bar ran to its end
        assert "check done" in browser.find_element(By.ID, "progress-text").text
        # an edit makes the result the previous design's: marked stale, its marks gone;
        # Undo back to the checked design makes it current again
        assert not browser.find_elements(By.ID, "check-stale")
        _wait_loop(browser, _set_param(browser, "param-controller-z", 30))
        stale = browser.find_element(By.ID, "check-stale")
        assert "previous design" in stale.text and "run Check again" in stale.text
        assert "stale" in browser.find_element(By.ID, "check-result").get_attribute("class")
        assert not browser.find_elements(By.CSS_SELECTOR, "path.violation")
        assert "check" not in browser.find_element(By.ID, "message").text
        n = browser.execute_script("return window.qft.loopCount")
        browser.find_element(By.ID, "btn-undo").click()
        _wait_loop(browser, n)
        assert not browser.find_elements(By.ID, "check-stale")
        assert browser.find_elements(By.CSS_SELECTOR, "path.violation")
        # the violation's label stays inside the plot, even with its mark at the right edge
        browser.execute_script(
            "const s = qft.check.specs.find(x => !x.met), w = qft.loop.omega;"
            "let k = 0; w.forEach((v, i) => { if (Math.abs(Math.log(v / s.at_omega)) <"
            " Math.abs(Math.log(w[k] / s.at_omega))) k = i; });"
            "chart.x1 = qft.loop.phase[k] + 4; chart.x0 = chart.x1 - 200; drawNichols();"
        )
        label = browser.find_element(By.CSS_SELECTOR, "text.violation-label")
        plot = browser.find_element(By.ID, "bg")
        assert label.rect["x"] + label.rect["width"] <= plot.rect["x"] + plot.rect["width"] + 1
        assert label.rect["x"] >= plot.rect["x"]
        browser.execute_script("defaultView(); drawNichols();")
        assert wb.check_status()["state"] == "done"
        # Compare before any synthesis: the page says there is nothing to compare with
        browser.find_element(By.ID, "btn-compare").click()
        WebDriverWait(browser, 30, POLL).until(lambda d: d.find_elements(By.ID, "compare-none"))
        assert "nothing to compare with" in browser.find_element(By.ID, "compare-none").text
        # Save, then `qftsynth check` on the saved file finds the same worst excess
        browser.find_element(By.ID, "btn-save").click()
        WebDriverWait(browser, 30, POLL).until(lambda d: (tmp_path / "design.json").exists())
        from qftsynth.cli import main

        capsys.readouterr()
        assert main(["check", str(EX1), str(tmp_path / "design.json"), "--json"]) == 1
        cli = json.loads(capsys.readouterr().out)
        assert excess == cli["specs"][0]["worst_excess_db"]
        assert 0.2 < excess < 0.3
        # hover read-out on the loop
        from selenium.webdriver.common.action_chains import ActionChains

        mark = browser.find_elements(By.CSS_SELECTOR, "circle.mark")[2]
        ActionChains(browser).move_to_element(mark).perform()
        tip = browser.find_element(By.ID, "tooltip")
        assert tip.is_displayed() and "rad/s" in tip.text and "dB" in tip.text
        browser.save_screenshot(str(_screenshots(tmp_path) / "workbench-nichols.png"))
        # an out-of-range value: a clear message on the page, nothing else changes
        n = _set_param(browser, "param-controller-z", -5)
        WebDriverWait(browser, 30, POLL).until(
            lambda d: "outside" in d.find_element(By.ID, "message").text
        )
        assert "controller.values.z" in browser.find_element(By.ID, "message").text
        assert load_design(tmp_path / "design.json").parameters["controller"]["z"] == 42
        # a design of another problem, opened from the page: refused with the reason
        other = tmp_path / "other.json"
        other.write_text(
            json.dumps(
                {
                    "format": "qftsynth-design/1",
                    "problem": "toolbox_ex2",
                    "controller": {"num": [1], "den": [1, 1]},
                }
            )
        )
        saved = (tmp_path / "design.json").read_bytes()
        browser.find_element(By.ID, "open-design").send_keys(str(other))
        WebDriverWait(browser, 30, POLL).until(
            lambda d: "toolbox_ex2" in d.find_element(By.ID, "message").text
        )
        assert "made for problem" in browser.find_element(By.ID, "message").text
        assert (tmp_path / "design.json").read_bytes() == saved
        assert browser.execute_script("return window.qft.state.controller.mode") == "structure"
        # Synthesise from here: a certified design comes back into the editor and the chart
        _wait_loop(browser, _set_param(browser, "param-controller-z", 42))
        d_hand = browser.find_element(By.ID, "l0").get_attribute("d")
        browser.find_element(By.ID, "synth-limit").clear()
        browser.find_element(By.ID, "synth-limit").send_keys("300")
        browser.find_element(By.ID, "btn-synth").click()
        WebDriverWait(browser, 400, POLL).until(
            lambda d: (
                d.find_element(By.ID, "synth-result").get_attribute("data-status")
                or "ended without" in d.find_element(By.ID, "message").text
            )
        )
        assert (
            browser.find_element(By.ID, "synth-result").get_attribute("data-status") == "feasible"
        ), browser.find_element(By.ID, "synth-result").text
        assert "certificate pass" in browser.find_element(By.ID, "synth-result").text
        WebDriverWait(browser, 30, POLL).until(
            lambda d: d.find_element(By.ID, "l0").get_attribute("d") != d_hand
        )
        synth_state = browser.execute_script("return window.qft.state")
        assert check_design(ex1, wb.design_of(synth_state)).passed
        # Compare: Undo back to the hand design, then hand vs synthesised side by side
        browser.find_element(By.ID, "btn-undo").click()
        WebDriverWait(browser, 30, POLL).until(
            lambda d: d.execute_script("return window.qft.state.controller.values.z") == 42
        )
        browser.find_element(By.ID, "btn-compare").click()
        WebDriverWait(browser, 120, POLL).until(lambda d: d.find_elements(By.ID, "compare-table"))
        heads = [e.text for e in browser.find_elements(By.CSS_SELECTOR, "#compare-table th")]
        assert heads == ["spec", "hand (this page)", "synthesised", "winner"]
        verdict = browser.find_element(
            By.CSS_SELECTOR, '#compare-table tr[data-spec="checker verdict"]'
        )
        cells = [e.text for e in verdict.find_elements(By.TAG_NAME, "td")]
        assert cells[1:4] == ["FAIL", "PASS", "synthesised"]
        first = browser.find_elements(By.CSS_SELECTOR, "#compare-table tr")[1]
        hand_cell = first.find_elements(By.TAG_NAME, "td")[1]
        assert hand_cell.text.startswith("VIOLATED") and "bad" in hand_cell.get_attribute("class")
        assert f"{excess:+.3f}" in hand_cell.text
        # the objective beside the specs: the high-frequency gain of C of each design
        hf = browser.find_element(By.CSS_SELECTOR, "#compare-table tr.objective")
        cells = [e.text for e in hf.find_elements(By.TAG_NAME, "td")]
        assert cells[0].startswith("high-frequency gain of C (dB)")
        assert float(cells[1]) == pytest.approx(20 * np.log10(379 * 165 / 42), abs=0.01)
        # and an edit makes the comparison the previous design's
        _wait_loop(browser, _set_param(browser, "param-controller-z", 30))
        assert "run Compare again" in browser.find_element(By.ID, "compare-stale").text
        assert load_s < 5.0
        print(f"\nworkbench ex1: page load {load_s * 1e3:.0f} ms")
    finally:
        server.stop()


@pytest.mark.slow
def test_browser_redraw_latency_and_prefilter_view_toolbox_ex2(browser, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    p = load_problem(EX2)
    # the bundled synthesised design: a certified loop to nudge, with a telling prefilter view
    synth = load_design(ROOT / "problems" / "designs" / "toolbox_ex2_synth.json")
    wb = Workbench(p, synth, save_to=tmp_path / "design.json")
    z0 = wb.initial["controller"]["values"]["z"]
    server = make_server(wb)
    server.start_thread()
    try:
        load_s = _open(browser, server) / 1e3
        browser.execute_script("window.qft.latencies = []")
        for z in np.geomspace(0.5, 50, 50):
            _wait_loop(browser, _set_param(browser, "param-controller-z", float(z)))
        lat = browser.execute_script("return window.qft.latencies")
        median = statistics.median(lat)
        print(
            f"\nworkbench ex2: page load {load_s * 1e3:.0f} ms, redraw after an edit: median "
            f"{median:.1f} ms, max {max(lat):.1f} ms over {len(lat)} edits"
        )
        assert len(lat) == 50
        assert median <= 100
        assert load_s <= 5.0
        # dragging the loop upwards raises the gain parameter k
        from selenium.webdriver.common.action_chains import ActionChains

        k0 = browser.execute_script("return window.qft.state.controller.values.k")
        n = browser.execute_script("return window.qft.loopCount")
        mark = browser.find_elements(By.CSS_SELECTOR, "circle.mark")[3]
        ActionChains(browser).move_to_element(mark).perform()
        tip = browser.find_element(By.ID, "tooltip")
        assert tip.is_displayed()
        before = tip.text
        ActionChains(browser).click_and_hold().move_by_offset(0, -40).release().perform()
        _wait_loop(browser, n)
        _wait_idle(browser)
        k1 = browser.execute_script("return window.qft.state.controller.values.k")
        assert k1 > 1.2 * k0
        # the read-out follows the dragged loop (it kept the values before the drag)
        mag = lambda t: float(t.split("|L0| = ")[1].split(" dB")[0])  # noqa: E731
        assert tip.is_displayed() and mag(tip.text) > mag(before) + 1, (before, tip.text)
        _wait_loop(browser, _set_param(browser, "param-controller-k", k0))
        # back to the synthesised zero
        _wait_loop(browser, _set_param(browser, "param-controller-z", z0))
        # as elements, every pole and zero has a marker on L0 at its frequency; dragging the
        # real zero's sideways moves its ω, redrawn as it goes, and Undo puts it back
        n = browser.execute_script("return window.qft.loopCount")
        browser.find_element(By.ID, "btn-elements").click()
        _wait_loop(browser, n)
        markers = browser.find_elements(By.CSS_SELECTOR, "g.element-marker")
        els = browser.execute_script("return window.qft.state.controller.elements")
        assert len(markers) == sum(
            e["type"] in ("real_zero", "real_pole", "complex_zero", "complex_pole") for e in els
        )
        zero = browser.find_element(By.CSS_SELECTOR, 'g.element-marker[data-type="real_zero"]')
        i = int(zero.get_attribute("data-index"))
        w0 = els[i]["w"]
        assert float(zero.get_attribute("data-omega")) == pytest.approx(w0, rel=1e-9)
        d_before = browser.find_element(By.ID, "l0").get_attribute("d")
        browser.execute_script("window.qft.latencies = []")
        n = browser.execute_script("return window.qft.loopCount")
        chain = ActionChains(browser).move_to_element(zero).click_and_hold()
        for _ in range(10):
            chain.move_by_offset(-8, 0)
        chain.release().perform()
        _wait_loop(browser, n)
        _wait_idle(browser)
        w1 = browser.execute_script(f"return window.qft.state.controller.elements[{i}].w")
        assert w1 != w0 and abs(np.log10(w1 / w0)) > 0.1
        # the element's number box follows the drag
        assert float(
            browser.find_element(By.ID, f"el-controller-{i}-w").get_attribute("value")
        ) == pytest.approx(w1)
        WebDriverWait(browser, 30, POLL).until(
            lambda d: d.find_element(By.ID, "l0").get_attribute("d") != d_before
        )
        drag_lat = browser.execute_script("return window.qft.latencies")
        print(
            f"workbench ex2: pole drag, {len(drag_lat)} redraws, median "
            f"{statistics.median(drag_lat):.1f} ms, max {max(drag_lat):.1f} ms"
        )
        assert statistics.median(drag_lat) <= 100
        n = browser.execute_script("return window.qft.loopCount")
        browser.find_element(By.ID, "btn-undo").click()
        _wait_loop(browser, n)
        assert browser.execute_script(f"return window.qft.state.controller.elements[{i}].w") == w0
        browser.save_screenshot(str(_screenshots(tmp_path) / "workbench-elements.png"))
        # the prefilter view
        browser.find_element(By.ID, "tab-prefilter").click()
        assert browser.find_elements(By.CSS_SELECTOR, "path.tracking-upper")
        assert browser.find_elements(By.CSS_SELECTOR, "path.tracking-lower")
        assert browser.find_element(By.ID, "ft-band").get_attribute("d").count("L") > 100
        browser.save_screenshot(str(_screenshots(tmp_path) / "workbench-prefilter.png"))
    finally:
        server.stop()


@pytest.mark.slow
def test_browser_eso_problem_magnitude_view_gbt_az(browser, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    p = load_problem(ROOT / "problems" / "gbt_az.toml")
    wb = Workbench(
        p,
        load_design(ROOT / "problems" / "designs" / "gbt_az_synth.json"),
        save_to=tmp_path / "design.json",
    )
    server = make_server(wb)
    server.start_thread()
    try:
        _open(browser, server)
        # the page opens (it was refused before) and names the specs without a Nichols bound
        no_bound = browser.find_elements(By.CSS_SELECTOR, "#spec-list li.no-nichols")
        assert any("ESO map" in li.text for li in no_bound)
        assert "C_total" in browser.find_element(By.ID, "loop-note").text
        # the ESO's ω0 is edited beside C_o, within its range
        assert browser.find_element(By.ID, "param-eso-omega0")
        browser.find_element(By.ID, "tab-magnitudes").click()
        charts = browser.find_elements(By.CSS_SELECTOR, "#magnitude-charts svg.mag-chart")
        assert {c.get_attribute("data-spec") for c in charts} == {
            "ESO sensitivity (3.18)",
            "model matching (3.18)",
        }
        assert len(browser.find_elements(By.CSS_SELECTOR, "path.mag-band")) == 2
        assert browser.find_elements(By.CSS_SELECTOR, "path.mag-upper")
        assert browser.find_elements(By.CSS_SELECTOR, "path.mag-lower")
        band0 = browser.find_element(By.CSS_SELECTOR, "path.mag-band").get_attribute("d")
        _wait_loop(browser, _set_param(browser, "param-eso-omega0", 2.0))
        WebDriverWait(browser, 30, POLL).until(
            lambda d: d.find_element(By.CSS_SELECTOR, "path.mag-band").get_attribute("d") != band0
        )
        # out of range: the server's message, with the range
        _set_param(browser, "param-eso-omega0", 500)
        WebDriverWait(browser, 30, POLL).until(
            lambda d: "eso.omega0" in d.find_element(By.ID, "message").text
        )
        assert "outside the problem's range [1, 20]" in browser.find_element(By.ID, "message").text
        browser.save_screenshot(str(_screenshots(tmp_path) / "workbench-magnitudes.png"))
    finally:
        server.stop()


def _type(browser, element_id: str, text: str) -> None:
    """Select a box's text and type ``text`` key by key, then Tab: as the user does."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    box = browser.find_element(By.ID, element_id)
    box.click()
    box.send_keys(Keys.CONTROL, "a")
    box.send_keys(text)
    box.send_keys(Keys.TAB)


@pytest.mark.slow
def test_browser_typed_edits_undo_and_refused_numbers_oqsyn(browser, tmp_path):
    """The new user's trial: typed edits are one Undo step each back to the opening state,
    malformed numbers and negative frequencies are refused at the box."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    p = load_problem(ROOT / "problems" / "literature" / "oqsyn-basic-siso-2dof.toml")
    wb = Workbench(p, save_to=tmp_path / "design.json")
    server = make_server(wb)
    server.start_thread()
    values = lambda: browser.execute_script(  # noqa: E731
        "return window.qft.state.controller.values"
    )
    undo = browser.find_element  # the button, found afresh each time below
    try:
        _open(browser, server)
        opening = values()
        assert not undo(By.ID, "btn-undo").is_enabled()
        # k = 2.75 Tab, p3 = 50 Tab, typed key by key
        _type(browser, "param-controller-k", "2.75")
        _type(browser, "param-controller-p3", "50")
        _wait_idle(browser)
        assert values() == {**opening, "k": 2.75, "p3": 50}
        assert undo(By.ID, "btn-undo").is_enabled()
        # the first Undo takes back p3, the second k: the opening state exactly, and then
        # there is nothing left to undo
        undo(By.ID, "btn-undo").click()
        assert values() == {**opening, "k": 2.75}
        assert browser.find_element(By.ID, "param-controller-p3").get_attribute("value") == "100"
        undo(By.ID, "btn-undo").click()
        assert values() == opening
        assert not undo(By.ID, "btn-undo").is_enabled()
        _wait_idle(browser)
        # malformed numbers: refused at the box, in red; the design keeps its value
        for text in ("1,5", "2..5", "1e", "0x10", "5 5"):
            _type(browser, "param-controller-z1", text)
            _wait_idle(browser)
            box = browser.find_element(By.ID, "param-controller-z1")
            err = browser.find_element(By.ID, "param-controller-z1-error")
            assert "invalid" in box.get_attribute("class"), text
            assert err.is_displayed() and "not a number" in err.text, text
            assert "keeps 10" in err.text
            assert box.get_attribute("value") == text
            assert values() == opening, text
        # ... and the last loop drawn is the design's (the first keystroke's 1 was taken back)
        assert (
            browser.execute_script("return window.qft.loop.controller.num")
            == wb.loop({"controller": {"mode": "structure", "values": opening}})["controller"][
                "num"
            ]
        )
        assert not undo(By.ID, "btn-undo").is_enabled()
        # a valid number clears the message
        _type(browser, "param-controller-z1", "12.5")
        _wait_idle(browser)
        assert values()["z1"] == 12.5
        assert not browser.find_element(By.ID, "param-controller-z1-error").is_displayed()
        # out of the structure's range: refused at the box too, with the value in use
        _type(browser, "param-controller-p3", "0.5")
        err = browser.find_element(By.ID, "param-controller-p3-error")
        assert err.is_displayed() and "outside the structure's range [1, 10000]" in err.text
        assert "keeps 100" in err.text and values()["p3"] == 100
        _type(browser, "param-controller-p3", "100")
        # as elements: a negative ω is refused; a right-half-plane pole is the tick box
        n = browser.execute_script("return window.qft.loopCount")
        browser.find_element(By.ID, "btn-elements").click()
        _wait_loop(browser, n)
        els = browser.execute_script("return window.qft.state.controller.elements")
        i = next(j for j, e in enumerate(els) if e["type"] == "real_pole")
        w0 = els[i]["w"]
        _type(browser, f"el-controller-{i}-w", "-3.2")
        _wait_idle(browser)
        err = browser.find_element(By.ID, f"el-controller-{i}-w-error")
        assert err.is_displayed() and "a frequency must be > 0" in err.text
        assert browser.execute_script(f"return window.qft.state.controller.elements[{i}]") == {
            "type": "real_pole",
            "w": w0,
        }
        d0 = browser.find_element(By.ID, "l0").get_attribute("d")
        n = browser.execute_script("return window.qft.loopCount")
        browser.find_element(By.ID, f"el-controller-{i}-rhp").click()
        _wait_loop(browser, n)
        assert (
            browser.execute_script(f"return window.qft.state.controller.elements[{i}].rhp") is True
        )
        assert browser.find_element(By.ID, "l0").get_attribute("d") != d0
        n = browser.execute_script("return window.qft.loopCount")
        undo(By.ID, "btn-undo").click()
        _wait_loop(browser, n)
        assert "rhp" not in browser.execute_script(
            f"return window.qft.state.controller.elements[{i}]"
        )
        WebDriverWait(browser, 10, POLL).until(
            lambda d: d.find_element(By.ID, "l0").get_attribute("d") == d0
        )
    finally:
        server.stop()
