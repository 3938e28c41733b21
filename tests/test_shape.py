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

import numpy as np
import pytest

from qftsynth.check import check_design
from qftsynth.design import load_design
from qftsynth.problem import load_problem
from qftsynth.shape import Workbench, make_server
from qftsynth.shape.elements import check_elements, elements_from_rational, elements_rational

ROOT = Path(__file__).resolve().parents[1]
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

    def post(self, path: str, body: object, *, raw: bytes | None = None,
             token: bool = True) -> tuple[int, object]:
        data = raw if raw is not None else json.dumps(body).encode()
        headers = {"Content-Type": "application/json"}
        if token:
            headers["X-Qftsynth-Token"] = self.token
        req = urllib.request.Request(self.url + path.lstrip("/"), data=data, headers=headers,
                                     method="POST")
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
    assert pj["state"]["controller"] == {"mode": "structure",
                                         "values": {"k": 379.0, "z": 42.0, "p": 165.0}}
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
    ("/api/loop", {"controller": {"mode": "elements", "elements": [{"type": "pole"}]}},
     "unknown element type"),
    ("/api/loop", {"controller": {"mode": "elements",
                                  "elements": [{"type": "real_zero", "w": "ten"}]}},
     "elements[0].w: must be a finite number"),
    ("/api/loop", {"controller": {"mode": "elements",
                                  "elements": [{"type": "real_zero", "w": 1, "q": 2}]}},
     "unknown field"),
    ("/api/loop", {"controller": {"mode": "elements", "elements": [{"type": "real_zero"}]}},
     "elements[0].w"),
    ("/api/loop", {"controller": {"mode": "elements",
                                  "elements": [{"type": "real_zero", "w": 3}]}},
     "improper"),
    ("/api/loop", _state(z=1e6), "controller.values.z: 1e+06 outside the structure's range"),
    ("/api/loop", _state(k=-1.0), "controller.values.k"),
    ("/api/loop", {"controller": {"mode": "structure", "values": {"k": 1, "z": 1}}},
     "controller.values.p"),
    ("/api/loop", {"controller": {"mode": "sketch"}}, "mode must be"),
    ("/api/loop", [], "must be a JSON object"),
    ("/api/check", {"controller": {"mode": "structure",
                                   "values": {"k": 1, "z": 1, "p": 1, "w": 2}}},
     "'w' is not a parameter"),
    ("/api/design", {"format": "qftsynth-design/1", "problem": "toolbox_ex2",
                     "controller": {"num": [1], "den": [1, 1]}},
     "made for problem 'toolbox_ex2'"),
    ("/api/design", {"format": "qftsynth-design/1", "controller": {"num": [1]}},
     "needs num and den"),
    ("/api/save", {"state": _state(z=-3.0)}, "outside the structure's range"),
    ("/api/save", {"state": _state(), "name": "../escape.json"}, "plain file name"),
    ("/api/save", {"state": _state(), "name": "/tmp/x.json"}, "plain file name"),
    ("/api/save", {"state": _state(), "overwrite": "yes"}, "overwrite: must be true or false"),
    ("/api/synth", {"state": _state(), "time_limit": -5}, "time_limit"),
]


@pytest.mark.parametrize("path,body,needle", BAD_REQUESTS,
                         ids=[f"{p}-{n[:20]}" for p, _, n in BAD_REQUESTS])
def test_bad_input_is_a_400_the_server_stays_up_and_no_file_is_written(served, path, body,
                                                                        needle):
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
    assert all(a >= b for a, b in zip(tv["max"], tv["min"]) if a is not None and b is not None)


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


def test_elements_round_trip():
    els = check_elements([{"type": "gain", "k": 2.0}, {"type": "integrator"},
                          {"type": "real_zero", "w": 3.0}, {"type": "real_pole", "w": 30.0},
                          {"type": "complex_pole", "zeta": 0.3, "wn": 50.0},
                          {"type": "lead_lag", "phase": 40.0, "w": 5.0},
                          {"type": "notch", "w": 20.0, "zeta_z": 0.05, "zeta_p": 0.5}])
    rf = elements_rational(els)
    w = np.geomspace(0.01, 1e3, 50)
    back = elements_rational(check_elements(elements_from_rational(rf)))
    assert np.allclose(back.frequency_response(w), rf.frequency_response(w), rtol=1e-7)
    # the lead network's phase peaks at its ω with the requested phase
    lead = elements_rational(check_elements([{"type": "lead_lag", "phase": 40.0, "w": 5.0}]))
    assert np.degrees(np.angle(lead.frequency_response([5.0])))[0] == pytest.approx(40.0)


def test_synthesis_is_refused_while_one_runs(served, monkeypatch):
    client, wb, _ = served
    import threading

    gate = threading.Event()
    monkeypatch.setattr("qftsynth.synth.driver.run_synthesis",
                        lambda *a, **k: gate.wait(30) and None)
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
    other.write_text(json.dumps({"format": "qftsynth-design/1", "problem": "toolbox_ex2",
                                 "controller": {"num": [1], "den": [1, 1]}}))
    assert main(["shape", str(EX1), str(other), "--no-browser"]) == 2
    err = capsys.readouterr().err
    assert "other.json" in err and "toolbox_ex2" in err
    assert main(["shape", str(EX1), "--no-browser", "--port", "70000"]) == 2


def test_cli_serves_and_stops_on_ctrl_c(tmp_path):
    # this checkout first on the path: the test runs from an empty folder
    env = dict(os.environ, PYTHONUNBUFFERED="1",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-m", "qftsynth.cli", "shape", str(EX1),
                             "--no-browser", "--port", "0"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=env)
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
    assert d._repr_png_().startswith(b"\x89PNG")
    assert "toolbox_ex1" in d._repr_html_()
    cert = check_design(ex1, d)
    assert "VIOLATED" in cert._repr_html_()
    assert cert._repr_png_().startswith(b"\x89PNG")


# -- a real browser --------------------------------------------------------------------------

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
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
    for a in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
              "--disable-component-update", "--disable-sync", "--no-first-run",
              "--disable-dev-shm-usage", "--window-size=1500,950",
              f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}"):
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
    WebDriverWait(browser, 60).until(
        lambda d: d.execute_script("return window.qft && window.qft.ready"))
    # qft.loadMs is performance.now() when the first drawing is done: from navigation start
    return float(browser.execute_script("return window.qft.loadMs"))


def _set_param(browser, element_id: str, value: float) -> int:
    """Type a value into a number input as a user would; returns the loop count before."""
    n = browser.execute_script("return window.qft.loopCount")
    browser.execute_script(
        "const e = document.getElementById(arguments[0]); e.value = arguments[1];"
        "e.dispatchEvent(new Event('change')); e.dispatchEvent(new Event('input'));",
        element_id, value)
    return n


def _wait_loop(browser, after: int) -> None:
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(browser, 30).until(
        lambda d: d.execute_script("return window.qft.loopCount > arguments[0]", after))


@pytest.mark.slow
def test_browser_shapes_checks_saves_and_synthesises_toolbox_ex1(browser, ex1, tmp_path,
                                                                 capsys):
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
        # Check: the project's certificate, the violated spec marked on the chart
        browser.find_element(By.ID, "btn-check").click()
        WebDriverWait(browser, 120).until(
            lambda d: d.find_elements(By.CSS_SELECTOR, "#cert-table tr.violated"))
        row = browser.find_element(By.CSS_SELECTOR, "#cert-table tr.violated")
        excess = float(row.get_attribute("data-excess"))
        assert browser.find_elements(By.CSS_SELECTOR, "path.violation")
        # Save, then `qftsynth check` on the saved file finds the same worst excess
        browser.find_element(By.ID, "btn-save").click()
        WebDriverWait(browser, 30).until(lambda d: (tmp_path / "design.json").exists())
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
        WebDriverWait(browser, 30).until(
            lambda d: "outside" in d.find_element(By.ID, "message").text)
        assert "controller.values.z" in browser.find_element(By.ID, "message").text
        assert load_design(tmp_path / "design.json").parameters["controller"]["z"] == 42
        # a design of another problem, opened from the page: refused with the reason
        other = tmp_path / "other.json"
        other.write_text(json.dumps({"format": "qftsynth-design/1", "problem": "toolbox_ex2",
                                     "controller": {"num": [1], "den": [1, 1]}}))
        saved = (tmp_path / "design.json").read_bytes()
        browser.find_element(By.ID, "open-design").send_keys(str(other))
        WebDriverWait(browser, 30).until(
            lambda d: "toolbox_ex2" in d.find_element(By.ID, "message").text)
        assert "made for problem" in browser.find_element(By.ID, "message").text
        assert (tmp_path / "design.json").read_bytes() == saved
        assert browser.execute_script("return window.qft.state.controller.mode") == "structure"
        # Synthesise from here: a certified design comes back into the editor and the chart
        _wait_loop(browser, _set_param(browser, "param-controller-z", 42))
        d_hand = browser.find_element(By.ID, "l0").get_attribute("d")
        browser.find_element(By.ID, "synth-limit").clear()
        browser.find_element(By.ID, "synth-limit").send_keys("300")
        browser.find_element(By.ID, "btn-synth").click()
        WebDriverWait(browser, 400).until(
            lambda d: d.find_element(By.ID, "synth-result").get_attribute("data-status")
            or "ended without" in d.find_element(By.ID, "message").text)
        assert browser.find_element(By.ID, "synth-result").get_attribute(
            "data-status") == "feasible", browser.find_element(By.ID, "synth-result").text
        assert "certificate pass" in browser.find_element(By.ID, "synth-result").text
        WebDriverWait(browser, 30).until(
            lambda d: d.find_element(By.ID, "l0").get_attribute("d") != d_hand)
        synth_state = browser.execute_script("return window.qft.state")
        assert check_design(ex1, wb.design_of(synth_state)).passed
        assert load_s < 5.0
        print(f"\nworkbench ex1: page load {load_s * 1e3:.0f} ms")
    finally:
        server.stop()


@pytest.mark.slow
def test_browser_redraw_latency_and_prefilter_view_toolbox_ex2(browser, tmp_path):
    from selenium.webdriver.common.by import By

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
        print(f"\nworkbench ex2: page load {load_s * 1e3:.0f} ms, redraw after an edit: median "
              f"{median:.1f} ms, max {max(lat):.1f} ms over {len(lat)} edits")
        assert len(lat) == 50
        assert median <= 100
        assert load_s <= 5.0
        # dragging the loop upwards raises the gain parameter k
        from selenium.webdriver.common.action_chains import ActionChains

        k0 = browser.execute_script("return window.qft.state.controller.values.k")
        n = browser.execute_script("return window.qft.loopCount")
        mark = browser.find_elements(By.CSS_SELECTOR, "circle.mark")[3]
        ActionChains(browser).move_to_element(mark).click_and_hold().move_by_offset(
            0, -40).release().perform()
        _wait_loop(browser, n)
        k1 = browser.execute_script("return window.qft.state.controller.values.k")
        assert k1 > 1.2 * k0
        _wait_loop(browser, _set_param(browser, "param-controller-k", k0))
        # back to the synthesised zero, then the prefilter view
        _wait_loop(browser, _set_param(browser, "param-controller-z", z0))
        browser.find_element(By.ID, "tab-prefilter").click()
        assert browser.find_elements(By.CSS_SELECTOR, "path.tracking-upper")
        assert browser.find_elements(By.CSS_SELECTOR, "path.tracking-lower")
        assert browser.find_element(By.ID, "ft-band").get_attribute("d").count("L") > 100
        browser.save_screenshot(str(_screenshots(tmp_path) / "workbench-prefilter.png"))
    finally:
        server.stop()
