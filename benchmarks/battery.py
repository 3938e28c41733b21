"""Published-problem battery: check each published design, synthesise each problem.

Two collections, one runner:

``python benchmarks/battery.py [--time-limit 240] [--out DIR] [--only NAME ...] [--json FILE]
[--table-only]`` runs over ``problems/battery/`` (issue 11: stand-in problems, each with a
META row below).  For every ``problems/battery/NAME.toml`` (each with its published controller
in ``problems/battery/designs/NAME_published.json``) this runs, one at a time, exactly the two
commands of the issue::

    qftsynth check problems/battery/NAME.toml problems/battery/designs/NAME_published.json --json
    qftsynth synth problems/battery/NAME.toml --time-limit 240 --json --out OUT/NAME

and prints the table: published design on our checker (pass/fail, worst excess over the specs),
our verdict, wall time, our high-frequency gain and the published one (20 log10 of the ratio of
leading coefficients of C, the quantity synthesis minimises), and the acceptance rule:
*every problem whose published design passes our checker must end ``feasible`` with HF gain
<= published + 0.5 dB*.  Exit 0 when the rule holds for every problem, 1 otherwise.

``python benchmarks/battery.py --literature [--time-limit 120] [--out DIR] [--only NAME ...]``
runs over the published collection ``problems/literature/*.toml`` (issue 25): ``qftsynth check``
of every published design ``designs/NAME_published*.json`` (worst excess per spec),
``qftsynth synth --time-limit 120`` with the published structure (verdict, wall time, HF gain
against the published designs'), and the rule of issue 25 (the one above, plus: no
``infeasible`` without a proof that re-checks, every ``not_found`` with the engine's reason).
A full run writes ``docs/battery.md`` (the generated page: table, the engine's reasons, worst
excess per spec, Nichols charts of published designs that fail their own specs),
``docs/battery.json`` (the machine-readable record ``tests/repo/test_literature.py`` re-checks) and
``docs/images/battery_*.png``; ``--docs DIR`` writes them elsewhere, ``--no-docs`` not at all.

``--table-only`` rebuilds the table (and, with ``--literature``, the page and the figures) from
the outputs already in ``--out`` (no runs).  The file headers of the problems cite their
sources and say what is reconstructed.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BATTERY = ROOT / "problems" / "battery"
DESIGNS = BATTERY / "designs"
HF_SLACK_DB = 0.5

# name -> (source, class); the full citation is in each problem file's header comment
META = {
    "amigo_fopdt_pid": ("Åström & Hägglund 2006, AMIGO", "FOPDT, exact delay, filtered PID"),
    "sp_nmp_loopshape": ("Skogestad & Postlethwaite 2005, §2.6", "NMP (RHP zero), loop shaping"),
    "sp_disturbance_effort": (
        "Skogestad & Postlethwaite 2005, §2.6.3",
        "weighted disturbance + control effort",
    ),
    "maglev_lead": ("FPE maglev form (stand-in numbers)", "1 unstable pole, lead"),
    "two_unstable_poles": ("Horowitz & Sidi 1978 class (stand-in)", "2 unstable poles, lead"),
    "unstable_fopdt_pid": (
        "Visioli 2001 / Lee et al. 2000 class (stand-in)",
        "1 unstable pole + exact delay, filtered PID",
    ),
    "wie_bernstein_resonance": (
        "Wie & Bernstein 1992 benchmark (stand-in C)",
        "lightly damped resonance, non-collocated",
    ),
    "disk_highorder": (
        "DFT 1992 / QFT toolbox class (stand-in)",
        "disk uncertainty, 4 zeros/5 poles + notch",
    ),
    "unstable_flight_models": (
        "Houpis et al. 2006 class (stand-in)",
        "unstable model list (3 flight conditions)",
    ),
    "simc_integrating_delay": ("Skogestad 2003, SIMC", "integrating + exact delay, PI"),
    "zn_third_order_pid": ("Ziegler & Nichols 1942 on 1/(s+1)^3", "third-order lag, filtered PID"),
    "sp_unstable_nmp": (
        "Skogestad & Postlethwaite 2005, ch. 5 (stand-in C)",
        "RHP pole + RHP zero, PI",
    ),
    "pendulum2_resonance_delay": (
        "inverted-pendulum class (stand-in)",
        "2 unstable poles + light mode + delay, lead+notch",
    ),
    "servo_tracking_2dof": (
        "Horowitz & Sidi 1972 class (stand-in)",
        "2-DOF tracking bounds, lead + prefilter",
    ),
}


def problems() -> list[str]:
    """Names of the battery problems, sorted."""
    return sorted(p.stem for p in BATTERY.glob("*.toml"))


def hf_gain_db(controller: dict) -> float:
    """20 log10 |b_m / a_n| of a design file's controller (leading coefficients)."""
    num = [c for c in controller["num"]]
    den = [c for c in controller["den"]]
    while num and num[0] == 0:
        num.pop(0)
    while den and den[0] == 0:
        den.pop(0)
    return 20 * math.log10(abs(num[0] / den[0]))


def _run(cmd: list[str]) -> tuple[int, str, str, float]:
    t0 = time.perf_counter()
    proc = subprocess.run(["nice", "-n", "5", *cmd], capture_output=True, text=True, cwd=ROOT)
    return proc.returncode, proc.stdout, proc.stderr, time.perf_counter() - t0


def _json(text: str) -> dict | None:
    try:
        return json.loads(text)
    except (json.JSONDecodeError, TypeError):
        return None


def run_one(name: str, out: Path, time_limit: float) -> dict:
    """Run check (published design) and synth for ``name``; save the raw outputs in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    prob = f"problems/battery/{name}.toml"
    design = f"problems/battery/designs/{name}_published.json"
    rc, so, se, _ = _run(["qftsynth", "check", prob, design, "--json"])
    (out / f"{name}.check.json").write_text(so)
    (out / f"{name}.check.rc").write_text(f"{rc}\n")
    rc, so, se, dt = _run(
        [
            "qftsynth",
            "synth",
            prob,
            "--time-limit",
            str(time_limit),
            "--json",
            "--out",
            str(out / name),
        ]
    )
    (out / f"{name}.synth.json").write_text(so)
    (out / f"{name}.synth.err").write_text(se)
    (out / f"{name}.synth.rc").write_text(f"{rc}\n")
    (out / f"{name}.synth.time").write_text(f"{dt:.3f}\n")
    return row(name, out)


def row(name: str, out: Path) -> dict:
    """One table row from the saved outputs of ``name``."""
    published = json.loads((DESIGNS / f"{name}_published.json").read_text())
    source, cls = META.get(name, ("?", "?"))
    r: dict = {
        "problem": name,
        "source": source,
        "class": cls,
        "published_hf_gain_db": hf_gain_db(published["controller"]),
    }
    check = (
        _json((out / f"{name}.check.json").read_text())
        if (out / f"{name}.check.json").exists()
        else None
    )
    if check is None and not (out / f"{name}.check.json").exists():
        r.update(published_check="not run")
    elif check:
        worst = max(check["specs"], key=lambda s: s["worst_excess_db"])
        r.update(
            published_check=check["status"],
            published_stable=check["stable"],
            published_worst_excess_db=worst["worst_excess_db"],
            published_worst_spec=worst.get("name"),
            published_worst_at=worst.get("at_omega"),
        )
    else:
        r.update(published_check="error")
    synth = (
        _json((out / f"{name}.synth.json").read_text())
        if (out / f"{name}.synth.json").exists()
        else None
    )
    rc_file = out / f"{name}.synth.rc"
    r["synth_exit"] = int(rc_file.read_text()) if rc_file.exists() else None
    t_file = out / f"{name}.synth.time"
    r["time_s"] = float(t_file.read_text()) if t_file.exists() else None
    if synth:
        r["verdict"] = synth.get("status")
        r["engine_time_s"] = synth.get("time_s")
        r["hf_gain_db"] = (synth.get("objectives") or {}).get("hf_gain_db")
        r["at_bounds"] = synth.get("at_bounds") or []
        r["warnings"] = synth.get("warnings") or []
        for key in ("reason", "message", "diagnosis"):
            if key in synth:
                r[key] = synth[key]
    elif r["synth_exit"] is None:
        r["verdict"] = "not run"
    else:
        r["verdict"] = "error"
    r["rule"] = acceptance(r)
    return r


def acceptance(r: dict) -> str:
    """'ok', 'n/a' (published design fails our checker) or 'FAIL: why'."""
    if r.get("published_check") != "pass":
        return "n/a"
    if r.get("verdict") == "not run":
        return "not run"
    if r.get("verdict") != "feasible":
        return f"FAIL: verdict {r.get('verdict')}"
    if r["hf_gain_db"] is None or r["hf_gain_db"] > r["published_hf_gain_db"] + HF_SLACK_DB:
        return "FAIL: HF gain above published + 0.5 dB"
    return "ok"


def _f(x, fmt="{:.2f}") -> str:
    return "—" if x is None else fmt.format(x)


def table(rows: list[dict]) -> str:
    head = (
        "| problem | source | class | published on our checker (worst excess dB) | "
        "our verdict | time s | our HF dB | published HF dB | rule |"
    )
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        pub = (
            f"{r.get('published_check')} ({_f(r.get('published_worst_excess_db'), '{:+.2f}')}"
            f" {r.get('published_worst_spec') or ''})"
        )
        lines.append(
            f"| {r['problem']} | {r['source']} | {r['class']} | {pub} | "
            f"{r.get('verdict')} | {_f(r.get('time_s'), '{:.1f}')} | "
            f"{_f(r.get('hf_gain_db'))} | {_f(r['published_hf_gain_db'])} | "
            f"{r['rule']} |"
        )
    return "\n".join(lines)


# -- the published collection (problems/literature/, issue 25) -------------------------------

LITERATURE = ROOT / "problems" / "literature"
LIT_DESIGNS = LITERATURE / "designs"
DOCS = ROOT / "docs"
RECORD = DOCS / "battery.json"
PAGE = DOCS / "battery.md"
IMAGES = DOCS / "images"
RECORD_FORMAT = "qftsynth-battery/1"
LIT_TIME_LIMIT = 120.0
REGENERATE = "python benchmarks/battery.py --literature --time-limit 120"

# Nichols charts of published designs that fail their own specs: problem -> the spec drawn
# (index in file order), the frequency window of the plotted loop (None: the check's range;
# a narrower window keeps a loop whose phase runs through several turns on the chart), the
# axes' zoom (None: the chart's own) and what the picture shows.  The numbers in the text are
# filled in from the record; the sentence itself was written looking at the picture.
FIGURES: dict[str, dict] = {
    "tbx-ex11-active-vibration-isolation": {
        "spec": 0,
        "window": (1000.0, 8000.0),
        "zoom": None,
        "text": (
            "The measured loop P·G (black, {lo:g}–{hi:g} rad/s of the 30–6000 Hz data) runs "
            "straight through the |T| ≤ 1.2 contour — the same circle at every frequency, "
            "the plant being one measured response — to just inside the 6 dB M-circle, "
            "which is the script's own bound |T| ≤ 2 (the collection: +0.28 dB).  Not only "
            "the worst point, {excess:+.2f} dB at {omega:.4g} rad/s, lies inside: so do the "
            "loop's points at the design frequencies on either side of it ({marks} rad/s "
            "marked)."
        ),
    },
    "oqsyn-basic-siso-2dof": {
        "spec": 0,
        "window": None,
        "zoom": ((-180.0, -90.0), (-20.0, 15.0)),
        "text": (
            "Zoomed on the loop's passage near −135°: the |S| ≤ 6 dB bounds (forbidden "
            "inside) at {marks} rad/s and the nominal loop's points there.  The published "
            "design was shaped at the design frequencies 5 and 7 rad/s, where the spec holds "
            "over the whole template; at {omega:.4g} rad/s, between them, the nominal point "
            "lies on the edge of its bound, just inside: the template's worst member "
            "({plant}) exceeds 6 dB by {excess:+.2f} dB there."
        ),
    },
    "tbx-ex12-discrete-main-ts10ms": {
        "spec": 1,
        "window": None,
        "zoom": ((-12.0, 0.0), (4.0, 12.0)),
        "text": (
            "Zoomed on the low-frequency end of the sampled loop, phase near 0°: the "
            "|S| ≤ |W2| bounds at {marks} rad/s are nearly the same horizontal line "
            "(forbidden below it), and the nominal loop runs just under it (the nominal "
            "member is also the worst one: {plant}).  The controller has no integrator, "
            "so |S| levels off at low frequency above |W2(0)| = 0.284: {excess:+.2f} dB at "
            "{omega:.4g} rad/s, the bottom of the checked band, and the same at the lowest "
            "design frequency, 0.1 rad/s."
        ),
    },
}


def literature_problems() -> list[str]:
    """Names of the problems of ``problems/literature/``, sorted."""
    return sorted(p.stem for p in LITERATURE.glob("*.toml"))


def published_designs(name: str) -> list[Path]:
    """The published design files of ``name``: ``NAME_published.json`` first, then its
    published variants ``NAME_published_*.json`` in name order."""
    main = LIT_DESIGNS / f"{name}_published.json"
    rest = sorted(LIT_DESIGNS.glob(f"{name}_published_*.json"))
    return ([main] if main.exists() else []) + rest


def is_cascade(name: str) -> bool:
    """Whether the literature problem ``name`` is a cascade (two-loop) file."""
    from qftsynth.cascade.problem import is_cascade_file

    return is_cascade_file(LITERATURE / f"{name}.toml")


def controller_hf_gain_db(controller: dict) -> float:
    """The high-frequency gain synthesis minimises, of a design file's controller (dB).

    Continuous: 20 log10 |b_m / a_n|.  Discrete (``"dt"``): the same of its w-plane form
    C_w(w) = C(z(w)), w = (2/Ts)(z − 1)/(z + 1), which is what a sampled-data synthesis
    reports (docs/howto/sampled-data.md); for a biproper C_w it is 20 log10 |C(−1)|.
    """
    if controller.get("dt"):
        import numpy as np

        from qftsynth.sampling import w_from_discrete

        num, den = w_from_discrete(
            np.asarray(controller["num"], dtype=float),
            np.asarray(controller["den"], dtype=float),
            0,
            float(controller["dt"]),
        )
        return hf_gain_db({"num": list(num), "den": list(den)})
    return hf_gain_db(controller)


def published_hf(path: Path, cascade: bool) -> float | dict[str, float]:
    """HF gain of a published design file; per loop (``inner``, ``outer``) for a cascade."""
    data = json.loads(path.read_text())
    if cascade:
        return {
            loop: controller_hf_gain_db(data[loop]["controller"]) for loop in ("inner", "outer")
        }
    return controller_hf_gain_db(data["controller"])


def controller_lf_gain_db(controller: dict, omega: float) -> float:
    """20 log10 |C(jω)| of a design file's controller at ``omega`` (at z = e^{jωTs} for a
    discrete one): the ``max_lf_gain`` objective, at the lowest design frequency."""
    import cmath

    x = cmath.exp(1j * omega * float(controller["dt"])) if controller.get("dt") else 1j * omega

    def poly(c: list) -> complex:
        out = 0j
        for a in c:
            out = out * x + a
        return out

    return 20 * math.log10(abs(poly(controller["num"]) / poly(controller["den"])))


def objective_of(name: str) -> tuple[str, float | None]:
    """The problem's objective kind and its low frequency (the lowest design frequency); a
    cascade's loops minimise their HF gains."""
    if is_cascade(name):
        return "min_hf_gain", None
    from qftsynth.problem import load_problem

    problem = load_problem(LITERATURE / f"{name}.toml")
    return problem.objective, min(problem.design_frequencies)


def _git(*args: str) -> str:
    """Standard output of a read-only git command in the repository ('' if it fails)."""
    proc = subprocess.run(["git", *args], capture_output=True, text=True, cwd=ROOT)
    return proc.stdout if proc.returncode == 0 else ""


def machine() -> dict:
    """Where and on what the battery is measured: host, CPU, cores, date, commit, and the
    paths the working tree changes (the results belong to the tree, not to the commit)."""
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    from qftsynth import __version__

    # porcelain lines are "XY path": the status columns may be blank, so no stripping first
    dirty = [ln[3:] for ln in _git("status", "--porcelain").splitlines() if ln.strip()]
    return {
        "host": platform.node(),
        "cpu": cpu or platform.processor(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "qftsynth": __version__,
        "commit": _git("rev-parse", "HEAD").strip(),
        "commit_date": _git("show", "-s", "--format=%cI", "HEAD").strip(),
        "dirty": dirty,
        "started": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def _save(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def run_literature_one(name: str, out: Path, time_limit: float) -> dict:
    """Check every published design of ``name`` and synthesise ``name``, one command at a
    time; the raw outputs go to ``out`` and the row is built from them."""
    prob = f"problems/literature/{name}.toml"
    for design in published_designs(name):
        rc, so, se, _ = _run(["qftsynth", "check", prob, str(design.relative_to(ROOT)), "--json"])
        base = out / "checks" / design.stem
        _save(base.with_suffix(".json"), so)
        _save(base.with_suffix(".err"), se)
        _save(base.with_suffix(".rc"), f"{rc}\n")
    rc, so, se, dt = _run(
        [
            "qftsynth",
            "synth",
            prob,
            "--time-limit",
            f"{time_limit:g}",
            "--json",
            "--out",
            str(out / name),
        ]
    )
    _save(out / f"{name}.synth.json", so)
    _save(out / f"{name}.synth.err", se)
    _save(out / f"{name}.synth.rc", f"{rc}\n")
    _save(out / f"{name}.synth.time", f"{dt:.3f}\n")
    synth = _json(so)
    if synth and synth.get("status") == "infeasible" and not is_cascade(name):
        # an infeasible verdict counts only with its proof re-checked on a dense grid of
        # controller values, independently of the search that produced it
        from qftsynth.problem import load_problem
        from qftsynth.synth.proof import verify_proof

        frac = verify_proof(load_problem(LITERATURE / f"{name}.toml"), synth["proof"])
        _save(out / f"{name}.proof_check.json", json.dumps({"fraction_violating": frac}) + "\n")
    return literature_row(name, out)


def _check_record(path: Path, out: Path, cascade: bool, omega_lf: float | None) -> dict:
    """The saved check of one published design: verdict, stability, worst excess per spec,
    its HF gain (and LF gain at ``omega_lf``)."""
    base = out / "checks" / path.stem
    rec: dict = {
        "design": str(path.relative_to(LITERATURE)),
        "label": path.stem.split("_", 1)[1] if "_" in path.stem else path.stem,
        "hf_gain_db": published_hf(path, cascade),
    }
    if omega_lf is not None:
        rec["lf_gain_db"] = controller_lf_gain_db(
            json.loads(path.read_text())["controller"], omega_lf
        )
    data = (
        _json(base.with_suffix(".json").read_text()) if base.with_suffix(".json").exists() else None
    )
    if data is None:
        err = base.with_suffix(".err")
        rec.update(
            status="not run" if not err.exists() else "error",
            error=err.read_text().strip()[-500:] if err.exists() else "",
        )
        return rec
    if cascade:
        specs = [
            {**s, "name": f"{loop}: {s['name']}"}
            for loop in ("inner", "outer")
            for s in data[loop]["specs"]
        ]
        rec.update(
            status=data["certificate"],
            stable=bool(
                data["system"]["stable"] and data["inner"]["stable"] and data["outer"]["stable"]
            ),
        )
    else:
        specs = data["specs"]
        rec.update(status=data["status"], stable=bool(data["stable"]))
    rec["specs"] = [
        {
            "name": s["name"],
            "worst_excess_db": s["worst_excess_db"],
            "at_omega": s.get("at_omega"),
            "at_plant": s.get("at_plant"),
            "met": bool(s["met"]),
        }
        for s in specs
    ]
    return rec


def _synth_record(name: str, out: Path, cascade: bool) -> dict:
    """The saved synthesis of ``name``: verdict, times, HF gain, and the engine's reasons."""
    rc_file, t_file = out / f"{name}.synth.rc", out / f"{name}.synth.time"
    rec: dict = {
        "exit": int(rc_file.read_text()) if rc_file.exists() else None,
        "time_s": float(t_file.read_text()) if t_file.exists() else None,
    }
    js = out / f"{name}.synth.json"
    data = _json(js.read_text()) if js.exists() else None
    if data is None:
        err = out / f"{name}.synth.err"
        rec["verdict"] = "not run" if rec["exit"] is None else "error"
        if err.exists():
            rec["error"] = err.read_text().strip()[-500:]
        return rec
    status = data.get("status")
    rec["verdict"] = status
    rec["engine_time_s"] = data.get("time_s")
    if status == "feasible":
        if cascade:
            rec["hf_gain_db"] = {
                loop: data["loops"][loop]["hf_gain_db"] for loop in ("inner", "outer")
            }
            specs = [
                {**s, "name": f"{loop}: {s['name']}"}
                for loop in ("inner", "outer")
                for s in data[loop]["specs"]
            ]
        else:
            rec["hf_gain_db"] = (data.get("objectives") or {}).get("hf_gain_db")
            rec["lf_gain_db"] = (data.get("objectives") or {}).get("lf_gain_db")
            specs = data.get("specs") or []
            rec["at_bounds"] = data.get("at_bounds") or []
            rec["lower_bound"] = data.get("lower_bound")
            rec["time_limited"] = data.get("time_limited")
        rec["specs"] = [
            {
                "name": s["name"],
                "worst_excess_db": s["worst_excess_db"],
                "at_omega": s.get("at_omega"),
                "met": bool(s["met"]),
            }
            for s in specs
        ]
    elif status in ("not_found", "failed"):
        rec["reason"] = data.get("reason") or data.get("message")
        rec["stopped_by"] = data.get("stopped_by")
        rec["tried"] = data.get("tried") or []
        lb = data.get("lower_bound") or {}
        rec["excludes_structure"] = bool(lb.get("excludes_structure"))
    elif status == "infeasible":
        rec["proof"] = (data.get("proof") or {}).get("statement") or data.get("proof")
        pc = out / f"{name}.proof_check.json"
        if pc.exists():
            rec["proof_fraction_violating"] = json.loads(pc.read_text())["fraction_violating"]
    return rec


def literature_row(name: str, out: Path) -> dict:
    """One problem's row of the published battery, from the outputs saved in ``out``."""
    cascade = is_cascade(name)
    # the header's first paragraph is "NAME — what the problem is (source)"
    para = []
    for line in (LITERATURE / f"{name}.toml").read_text(encoding="utf-8").splitlines():
        if not line.startswith("#") or not line.strip("# "):
            break
        para.append(line.lstrip("# ").strip())
    first = " ".join(para).split(" — ", 1)
    objective, omega_lf = objective_of(name)
    r: dict = {
        "problem": name,
        "cascade": cascade,
        "title": first[1].strip() if len(first) > 1 else "",
        "objective": objective,
        "omega_lf": omega_lf,
        "published": [_check_record(p, out, cascade, omega_lf) for p in published_designs(name)],
        "synth": _synth_record(name, out, cascade),
    }
    r["rule"] = literature_acceptance(r)
    return r


def _hf_values(hf: float | dict | None) -> list[float | None]:
    if isinstance(hf, dict):
        return [hf.get("inner"), hf.get("outer")]
    return [hf]


def literature_acceptance(r: dict) -> str:
    """The acceptance rule of issue 25 on one row: 'ok', 'n/a' or 'FAIL: why'.

    Every problem whose published design passes our checker must end ``feasible`` with HF
    gain <= published + 0.5 dB (against the lowest HF gain among its passing published
    designs; for a cascade, loop by loop); an ``infeasible`` verdict needs a proof that
    re-checks; a ``not_found`` must say why.  A problem whose objective is ``max_lf_gain``
    (synthesis maximises the low-frequency gain, not minimises the HF gain) is held to its
    own objective instead: LF gain >= the highest of the passing published designs - 0.5 dB.
    """
    s = r["synth"]
    v = s.get("verdict")
    if v == "infeasible" and s.get("proof_fraction_violating") != 1.0:
        return "FAIL: infeasible without a verified proof"
    if v == "not_found" and not s.get("reason"):
        return "FAIL: not found without a reason"
    passing = [d for d in r["published"] if d.get("status") == "pass"]
    if not passing:
        return "n/a"
    if v == "not run":
        return "not run"
    if v != "feasible":
        return f"FAIL: verdict {v}"
    if r.get("objective") == "max_lf_gain":
        best = max(d["lf_gain_db"] for d in passing)
        lf = s.get("lf_gain_db")
        text = f"max_lf_gain: ours {_db(lf, '{:.2f}')}, published {_db(best, '{:.2f}')} dB"
        if lf is None or lf < best - HF_SLACK_DB:
            return f"FAIL: LF gain below published - 0.5 dB ({text})"
        return f"ok ({text})"
    ours = _hf_values(s.get("hf_gain_db"))
    refs = [_hf_values(d["hf_gain_db"]) for d in passing]
    for k, value in enumerate(ours):
        ref = min(x[k] for x in refs if x[k] is not None)
        if value is None or value > ref + HF_SLACK_DB:
            return "FAIL: HF gain above published + 0.5 dB"
    return "ok"


def figure_entries(rows: list[dict]) -> list[dict]:
    """The Nichols charts of :data:`FIGURES` whose problem is in ``rows`` and whose drawn
    spec the published design fails: file, spec, excess, frequencies marked, caption."""
    out = []
    for r in rows:
        fig = FIGURES.get(r["problem"])
        if fig is None or not r["published"] or "specs" not in r["published"][0]:
            continue
        d = r["published"][0]
        s = d["specs"][fig["spec"]]
        if s["met"]:
            continue
        from qftsynth.problem import load_problem

        problem = load_problem(LITERATURE / f"{r['problem']}.toml")
        spec = problem.specs[fig["spec"]]
        w = float(s["at_omega"])
        inband = [
            f
            for f in problem.design_frequencies
            if spec.band is None or spec.band[0] <= f <= spec.band[1]
        ]
        marks = {w}
        below, above = [f for f in inband if f < w], [f for f in inband if f > w]
        if below:
            marks.add(max(below))
        if above:
            marks.add(min(above))
        lo, hi = fig["window"] or (None, None)
        out.append(
            {
                "problem": r["problem"],
                "design": d["design"],
                "spec": s["name"],
                "spec_index": fig["spec"],
                "excess_db": s["worst_excess_db"],
                "at_omega": w,
                "at_plant": s.get("at_plant"),
                "marks": sorted(marks),
                "file": f"images/battery_{r['problem']}.png",
                "caption": fig["text"].format(
                    excess=s["worst_excess_db"],
                    omega=w,
                    plant=s.get("at_plant"),
                    marks=", ".join(f"{m:.4g}" for m in sorted(marks)),
                    lo=lo,
                    hi=hi,
                ),
            }
        )
    return out


def write_figures(entries: list[dict], docs: Path) -> None:
    """Draw each entry's Nichols chart with qftsynth's own plotting (the chart ``qftsynth
    check --out`` writes: nominal loop and bounds), at the worst frequency of the drawn spec
    and the design frequencies on either side of it."""
    import math
    from dataclasses import replace

    import numpy as np

    from qftsynth._io import save_figure
    from qftsynth.design import load_design
    from qftsynth.problem import load_problem
    from qftsynth.viz import plot
    from qftsynth.viz.report import design_bounds, nominal_loop

    for e in entries:
        fig_spec = FIGURES[e["problem"]]
        problem = load_problem(LITERATURE / f"{e['problem']}.toml")
        design = load_design(LITERATURE / e["design"])
        marks = tuple(e["marks"])
        shown = replace(problem, design_frequencies=marks)
        if fig_spec["window"] is not None:
            lo, hi = fig_spec["window"]
        else:
            lo, hi = problem.check.omega_min, problem.check.omega_max
        w = np.union1d(np.logspace(math.log10(lo), math.log10(hi), 1500), marks)
        if problem.plant.frequency_range is not None:
            w = np.clip(w, *problem.plant.frequency_range)
        loop = nominal_loop(shown, design, w)
        bounds = design_bounds(shown, design, [problem.specs[e["spec_index"]]])
        fig = plot.nichols_chart(
            loop, w, bounds, marks, title=f"{e['problem']}: published design, {e['spec']}"
        )
        if fig_spec["zoom"] is not None:
            from matplotlib.ticker import AutoLocator

            ax = fig.axes[0]
            ax.set_xlim(*fig_spec["zoom"][0])
            ax.set_ylim(*fig_spec["zoom"][1])
            # the chart's ticks are every 45°: too sparse once zoomed in
            ax.xaxis.set_major_locator(AutoLocator())
        save_figure(fig, docs / e["file"])


def build_record(names: list[str], out: Path, time_limit: float) -> dict:
    """The machine-readable battery: measurement, rows and figures (``docs/battery.json``)."""
    meta_file = out / "meta.json"
    meta = json.loads(meta_file.read_text()) if meta_file.exists() else machine()
    rows = [literature_row(n, out) for n in names]
    return {
        "format": RECORD_FORMAT,
        "command": REGENERATE.replace("120", f"{time_limit:g}"),
        "time_limit_s": time_limit,
        "machine": meta,
        "rows": rows,
        "figures": figure_entries(rows),
    }


def _db(x: float | str | None, fmt: str = "{:+.2f}") -> str:
    """A number for the page (typographic minus); the checker writes an unbounded excess as
    the string "inf"."""
    if x is None:
        return "—"
    x = float(x)
    if math.isinf(x):
        return "+∞" if x > 0 else "−∞"
    if fmt == "{:+.2f}" and abs(x) < 0.1:
        fmt = "{:+.3f}"  # a spec met or missed by a few thousandths (sp-ex7-9: -0.004 dB)
    return fmt.format(x).replace("-", "−")


def _md(text: str) -> str:
    """Text safe in a Markdown table cell."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def _hf_text(hf: float | dict | None) -> str:
    if isinstance(hf, dict):
        return f"inner {_db(hf.get('inner'), '{:.2f}')}, outer {_db(hf.get('outer'), '{:.2f}')}"
    return _db(hf, "{:.2f}")


def _published_cell(r: dict) -> str:
    parts = []
    for d in r["published"]:
        label = "" if d["label"] == "published" else f"`{d['label'].removeprefix('published_')}`: "
        if "specs" not in d:
            parts.append(f"{label}{d['status']}")
            continue
        vals = ", ".join(
            _db(s["worst_excess_db"]) if s["met"] else f"**{_db(s['worst_excess_db'])}**"
            for s in d["specs"]
        )
        unstable = "" if d.get("stable", True) else ", **unstable**"
        parts.append(f"{label}{d['status']} ({vals}{unstable})")
    return "; ".join(parts) or "—"


def _published_hf_cell(r: dict) -> str:
    return "; ".join(_hf_text(d["hf_gain_db"]) for d in r["published"]) or "—"


def render_markdown(record: dict) -> str:
    """``docs/battery.md`` from the record: a pure function of it, so a test can tell that the
    page on disk is the record's."""
    m = record["machine"]
    rows = record["rows"]
    tl = record["time_limit_s"]
    # the changes that can move a result: the package and the problems; the rest is counted
    dirty = m.get("dirty") or []
    shown = [p for p in dirty if p.startswith(("qftsynth/", "problems/"))]
    rest = len(dirty) - len(shown)
    tree = (
        f" plus uncommitted changes to {', '.join(f'`{p}`' for p in shown) or 'no file'} "
        f"of `qftsynth/` and `problems/`" + (f" (and {rest} other files)" if rest else "")
        if dirty
        else ""
    )
    lines = [
        "# The published battery",
        "",
        "<!-- generated by benchmarks/battery.py --literature: do not edit by hand -->",
        "",
        "*This page is generated.*  Regenerate it (and `docs/battery.json`, and the figures "
        "below) with",
        "",
        "```bash",
        record["command"],
        "```",
        "",
        f"Measured on `{m['host']}` ({m['cpu']}, {m['cores']} cores, shared with other jobs), "
        f"{m['started']} to {m.get('finished', '?')} (UTC), qftsynth {m['qftsynth']} at "
        f"commit `{m['commit'][:12]}` "
        f"({m['commit_date']}){tree}.",
        "",
        "Every problem of `problems/literature/` is a published QFT or robust-control example, "
        "written from a collection of transcriptions (`problems/literature/README.md`: each "
        "file's header cites the publication and where each number was read).  For each, the "
        "battery runs exactly two commands, one at a time: `qftsynth check` of every published "
        "design (the published controller and its published variants) and `qftsynth synth "
        f"--time-limit {tl:g}` with the published controller structure.",
        "",
        "- **published on our checker**: the verdict and the worst excess (dB) of each spec, "
        "in the problem file's order; bold: not met.  A variant is named by its file "
        "(`designs/NAME_published_X.json`).",
        "- **our verdict**: `feasible` (certified by the checker), `infeasible` (only with a "
        "proof, re-checked), `not_found` (the engine's reason is listed below the table); "
        "**time**: wall time of the `synth` command, certification and report included.",
        "- **HF gain**: 20 log10 |b_m/a_n| of the controller, the quantity `min_hf_gain` "
        "minimises; for a discrete controller that of its w-plane form (|C(−1)|); for a cascade "
        "per loop.",
        "- **rule** (issue 25): a problem whose published design passes our checker must end "
        f"`feasible` with HF gain ≤ published + {HF_SLACK_DB} dB (the lowest among its passing "
        "published designs); no `infeasible` without a verified proof; every `not_found` says "
        "why.  `n/a`: no published design passes.  A problem whose objective is `max_lf_gain` "
        "is held to that objective instead (LF gain |C(jω)| at the lowest design frequency ≥ "
        f"published − {HF_SLACK_DB} dB), as the rule cell says.",
        "",
        "| problem | published design on our checker (worst excess per spec, dB) | our verdict "
        "| time (s) | our HF gain (dB) | published HF gain (dB) | rule |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s = r["synth"]
        lines.append(
            f"| `{r['problem']}` | {_published_cell(r)} | {s.get('verdict')} | "
            f"{_db(s.get('time_s'), '{:.0f}')} | {_hf_text(s.get('hf_gain_db'))} | "
            f"{_published_hf_cell(r)} | {_md(r['rule'])} |"
        )
    fails = [r["problem"] for r in rows if r["rule"].startswith("FAIL")]
    npass = sum(any(d.get("status") == "pass" for d in r["published"]) for r in rows)
    verdicts: dict[str, int] = {}
    for r in rows:
        verdicts[r["synth"].get("verdict")] = verdicts.get(r["synth"].get("verdict"), 0) + 1
    lines += [
        "",
        f"{len(rows)} problems; {npass} with a published design that passes our "
        "checker; our verdicts: "
        + ", ".join(f"{n} {v}" for v, n in sorted(verdicts.items(), key=lambda x: str(x[0])))
        + "; the rule fails on "
        + (", ".join(f"`{p}`" for p in fails) if fails else "none")
        + ".",
    ]
    reasons = [r for r in rows if r["synth"].get("verdict") not in ("feasible",)]
    if reasons:
        lines += ["", "## Why not feasible: the engine's own words", ""]
        for r in reasons:
            s = r["synth"]
            v = s.get("verdict")
            if v == "not_found":
                proved = (
                    " The branch and bound excluded the structure's whole box: *proved "
                    "for this structure*, the specs themselves not proved infeasible."
                    if s.get("excludes_structure")
                    else ""
                )
                lines.append(
                    f"- `{r['problem']}` (not found, stopped by "
                    f"{s.get('stopped_by') or '?'}): {_md(s.get('reason'))}.{proved}"
                )
                for t in s.get("tried") or []:
                    lines.append(f"  - tried: {_md(t)}")
            elif v == "infeasible":
                frac = s.get("proof_fraction_violating")
                lines.append(
                    f"- `{r['problem']}` (infeasible): {_md(s.get('proof'))} "
                    f"(re-checked: {_db(frac, '{:.3f}')} of a dense grid of "
                    "controller values violate)"
                )
            else:
                lines.append(f"- `{r['problem']}` ({v}): {_md(s.get('error', ''))}")
    lines += [
        "",
        "## Worst excess per spec",
        "",
        "Per problem, every spec in file order: the worst excess over the checked plants "
        "and frequencies, in dB (where: rad/s), for each published design and for ours "
        "(`synth`'s certified design).",
    ]
    for r in rows:
        cols = [d for d in r["published"] if "specs" in d]
        ours = r["synth"].get("specs")
        head = [
            f"published `{d['label'].removeprefix('published').lstrip('_') or 'main'}`"
            for d in cols
        ] + (["ours"] if ours else [])
        lines += ["", f"### `{r['problem']}`", ""]
        if r["title"]:
            lines += [_md(r["title"]).rstrip(".") + ".", ""]
        if not cols:
            lines.append("No published design could be checked.")
            continue
        lines.append("| spec | " + " | ".join(head) + " |")
        lines.append("|---|" + "---|" * len(head))
        for k, spec in enumerate(cols[0]["specs"]):
            cells = []
            for d in cols + ([{"specs": ours}] if ours else []):
                x = d["specs"][k] if k < len(d["specs"]) else None
                if x is None:
                    cells.append("—")
                    continue
                v = _db(x["worst_excess_db"])
                v = v if x["met"] else f"**{v}**"
                cells.append(f"{v} ({_db(x.get('at_omega'), '{:.4g}')})")
            lines.append(f"| {_md(spec['name'])} | " + " | ".join(cells) + " |")
        bad = [d["label"] for d in cols if not d.get("stable", True)]
        if bad:
            lines += ["", "Closed loop unstable: " + ", ".join(bad) + "."]
        at_bounds = r["synth"].get("at_bounds")
        if at_bounds:
            lines += [
                "",
                "Our design is at the edge of its parameter range in: "
                + ", ".join(f"`{_md(a)}`" for a in at_bounds)
                + ".",
            ]
    if record["figures"]:
        lines += [
            "",
            "## Published designs that fail their own specs",
            "",
            "Nichols charts drawn by qftsynth's own plotting (`qftsynth.viz.plot."
            "nichols_chart`, the chart `qftsynth check --out` writes): the published "
            "design's nominal loop L0(jω) in black, with the bounds of the spec it fails "
            "at the frequency of its worst excess and at the design frequencies on either "
            "side of it, the loop's point at each of those frequencies marked in the "
            "bound's colour; grey: M-circles (constant |T|, dB).",
        ]
        for f in record["figures"]:
            lines += [
                "",
                f"![{f['problem']}: {_md(f['spec'])}]({f['file']})",
                "",
                f"*`{f['problem']}`, {_md(f['spec'])} — {_db(f['excess_db'])} dB at "
                f"{f['at_omega']:.4g} rad/s.* {f['caption']}",
            ]
    return "\n".join(lines) + "\n"


def literature_main(args: argparse.Namespace) -> int:
    """``--literature``: run (or, with ``--table-only``, rebuild) the published battery."""
    names = args.only or literature_problems()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    meta_file = out / "meta.json"
    if not args.table_only:
        # a run over a subset (--only) adds to the outputs of a full one: keep its measurement
        if not (args.only and meta_file.exists()):
            meta_file.write_text(json.dumps(machine(), indent=2) + "\n")
        for name in names:
            print(f"[battery] {name} ...", file=sys.stderr, flush=True)
            run_literature_one(name, out, args.time_limit)
        meta = json.loads(meta_file.read_text())
        meta["finished"] = datetime.now(UTC).isoformat(timespec="seconds")
        meta_file.write_text(json.dumps(meta, indent=2) + "\n")
    record = build_record(names, out, args.time_limit)
    page = render_markdown(record)
    print(page)
    if args.json:
        args.json.write_text(json.dumps(record, indent=2) + "\n")
    complete = set(names) == set(literature_problems())
    if args.docs is not None and complete:
        write_figures(record["figures"], args.docs)
        (args.docs / "battery.json").write_text(json.dumps(record, indent=2) + "\n")
        (args.docs / "battery.md").write_text(page)
        print(
            f"[battery] wrote {args.docs / 'battery.md'}, battery.json and "
            f"{len(record['figures'])} figures",
            file=sys.stderr,
        )
    elif args.docs is not None:
        print("[battery] a subset (--only): docs/ left as it is", file=sys.stderr)
    return 1 if any(r["rule"].startswith("FAIL") for r in record["rows"]) else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--literature",
        action="store_true",
        help="run over problems/literature/ (the published collection) and write "
        "docs/battery.md, docs/battery.json and the figures",
    )
    ap.add_argument(
        "--time-limit",
        type=float,
        default=None,
        help="synthesis budget in seconds (default 240; 120 with --literature)",
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help="raw outputs (default $TMPDIR/battery, $TMPDIR/battery-literature)",
    )
    ap.add_argument("--only", nargs="*", help="problem names (default: all)")
    ap.add_argument("--json", type=Path, help="also write the rows as JSON")
    ap.add_argument(
        "--table-only",
        action="store_true",
        help="rebuild the table from the outputs in --out, run nothing",
    )
    ap.add_argument(
        "--docs",
        type=Path,
        default=DOCS,
        help="with --literature: where battery.md, battery.json and images/ go",
    )
    ap.add_argument("--no-docs", action="store_true", help="with --literature: write no docs")
    args = ap.parse_args(argv)
    tmp = Path(os.environ.get("TMPDIR", "/tmp"))
    if args.literature:
        args.time_limit = LIT_TIME_LIMIT if args.time_limit is None else args.time_limit
        args.out = args.out or tmp / "battery-literature"
        args.docs = None if args.no_docs else args.docs
        return literature_main(args)
    args.time_limit = 240.0 if args.time_limit is None else args.time_limit
    args.out = args.out or tmp / "battery"
    names = args.only or problems()
    rows = []
    for name in names:
        if args.table_only:
            rows.append(row(name, args.out))
        else:
            print(f"[battery] {name} ...", file=sys.stderr, flush=True)
            rows.append(run_one(name, args.out, args.time_limit))
    print(table(rows))
    fails = [r for r in rows if r["rule"].startswith("FAIL")]
    passed = sum(r["published_check"] == "pass" for r in rows)
    print(
        f"\n{len(rows)} problems; {passed} published designs pass our checker; "
        f"acceptance rule failed on {len(fails)}: "
        f"{', '.join(r['problem'] for r in fails) or '—'}"
    )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
