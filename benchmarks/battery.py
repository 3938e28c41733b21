"""Published-problem battery (issue 11): check each published design, synthesise each problem.

``python benchmarks/battery.py [--time-limit 240] [--out /tmp/battery] [--only NAME ...]
[--json FILE] [--table-only]``

For every ``problems/battery/NAME.toml`` (each with its published controller in
``problems/battery/designs/NAME_published.json``) this runs, one at a time, exactly the two
commands of the issue::

    qftsynth check problems/battery/NAME.toml problems/battery/designs/NAME_published.json --json
    qftsynth synth problems/battery/NAME.toml --time-limit 240 --json --out OUT/NAME

and prints the table: published design on our checker (pass/fail, worst excess over the specs),
our verdict, wall time, our high-frequency gain and the published one (20 log10 of the ratio of
leading coefficients of C, the quantity synthesis minimises), and the acceptance rule:
*every problem whose published design passes our checker must end ``feasible`` with HF gain
<= published + 0.5 dB*.  Exit 0 when the rule holds for every problem, 1 otherwise.

``--table-only`` rebuilds the table from the JSON outputs already in ``--out`` (no runs).
The file headers of the problems cite their sources and say what is reconstructed.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BATTERY = ROOT / "problems" / "battery"
DESIGNS = BATTERY / "designs"
HF_SLACK_DB = 0.5

# name -> (source, class); the full citation is in each problem file's header comment
META = {
    "amigo_fopdt_pid": ("Åström & Hägglund 2006, AMIGO", "FOPDT, exact delay, filtered PID"),
    "sp_nmp_loopshape": ("Skogestad & Postlethwaite 2005, §2.6", "NMP (RHP zero), loop shaping"),
    "sp_disturbance_effort": ("Skogestad & Postlethwaite 2005, §2.6.3",
                              "weighted disturbance + control effort"),
    "maglev_lead": ("FPE maglev form (stand-in numbers)", "1 unstable pole, lead"),
    "two_unstable_poles": ("Horowitz & Sidi 1978 class (stand-in)", "2 unstable poles, lead"),
    "unstable_fopdt_pid": ("Visioli 2001 / Lee et al. 2000 class (stand-in)",
                           "1 unstable pole + exact delay, filtered PID"),
    "wie_bernstein_resonance": ("Wie & Bernstein 1992 benchmark (stand-in C)",
                                "lightly damped resonance, non-collocated"),
    "disk_highorder": ("DFT 1992 / QFT toolbox class (stand-in)",
                       "disk uncertainty, 4 zeros/5 poles + notch"),
    "unstable_flight_models": ("Houpis et al. 2006 class (stand-in)",
                               "unstable model list (3 flight conditions)"),
    "simc_integrating_delay": ("Skogestad 2003, SIMC", "integrating + exact delay, PI"),
    "zn_third_order_pid": ("Ziegler & Nichols 1942 on 1/(s+1)^3", "third-order lag, filtered PID"),
    "sp_unstable_nmp": ("Skogestad & Postlethwaite 2005, ch. 5 (stand-in C)",
                        "RHP pole + RHP zero, PI"),
    "pendulum2_resonance_delay": ("inverted-pendulum class (stand-in)",
                                  "2 unstable poles + light mode + delay, lead+notch"),
    "servo_tracking_2dof": ("Horowitz & Sidi 1972 class (stand-in)",
                            "2-DOF tracking bounds, lead + prefilter"),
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
    rc, so, se, dt = _run(["qftsynth", "synth", prob, "--time-limit", str(time_limit), "--json",
                           "--out", str(out / name)])
    (out / f"{name}.synth.json").write_text(so)
    (out / f"{name}.synth.err").write_text(se)
    (out / f"{name}.synth.rc").write_text(f"{rc}\n")
    (out / f"{name}.synth.time").write_text(f"{dt:.3f}\n")
    return row(name, out)


def row(name: str, out: Path) -> dict:
    """One table row from the saved outputs of ``name``."""
    published = json.loads((DESIGNS / f"{name}_published.json").read_text())
    source, cls = META.get(name, ("?", "?"))
    r: dict = {"problem": name, "source": source, "class": cls,
               "published_hf_gain_db": hf_gain_db(published["controller"])}
    check = _json((out / f"{name}.check.json").read_text()) if (
        out / f"{name}.check.json").exists() else None
    if check is None and not (out / f"{name}.check.json").exists():
        r.update(published_check="not run")
    elif check:
        worst = max(check["specs"], key=lambda s: s["worst_excess_db"])
        r.update(published_check=check["status"], published_stable=check["stable"],
                 published_worst_excess_db=worst["worst_excess_db"],
                 published_worst_spec=worst.get("name"), published_worst_at=worst.get("at_omega"))
    else:
        r.update(published_check="error")
    synth = _json((out / f"{name}.synth.json").read_text()) if (
        out / f"{name}.synth.json").exists() else None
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
    head = ("| problem | source | class | published on our checker (worst excess dB) | "
            "our verdict | time s | our HF dB | published HF dB | rule |")
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        pub = (f"{r.get('published_check')} ({_f(r.get('published_worst_excess_db'), '{:+.2f}')}"
               f" {r.get('published_worst_spec') or ''})")
        lines.append(f"| {r['problem']} | {r['source']} | {r['class']} | {pub} | "
                     f"{r.get('verdict')} | {_f(r.get('time_s'), '{:.1f}')} | "
                     f"{_f(r.get('hf_gain_db'))} | {_f(r['published_hf_gain_db'])} | "
                     f"{r['rule']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--time-limit", type=float, default=240.0)
    ap.add_argument("--out", type=Path, default=Path(os.environ.get("TMPDIR", "/tmp")) / "battery")
    ap.add_argument("--only", nargs="*", help="problem names (default: all)")
    ap.add_argument("--json", type=Path, help="also write the rows as JSON")
    ap.add_argument("--table-only", action="store_true",
                    help="rebuild the table from the outputs in --out, run nothing")
    args = ap.parse_args(argv)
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
    print(f"\n{len(rows)} problems; {passed} published designs pass our checker; "
          f"acceptance rule failed on {len(fails)}: "
          f"{', '.join(r['problem'] for r in fails) or '—'}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
