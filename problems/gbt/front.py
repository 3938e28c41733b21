"""The front of the az wind peak rate command against the allowed az tracking excess.

Stage 4 (``problems/gbt/retune_effort.py``) left one count of ``qftsynth compare`` to the hand
design: the az wind peak rate command.  Winning it needs a low outer-loop DC gain, which puts
the tracking response ``T_r`` above the upper bound of (3.19).  This script computes, for a few
allowed excesses ``e`` (dB) of that upper bound, the lowest az wind peak rate command it finds
for a design that meets every other spec of ``gbt-azel-torque.toml``, ``gbt-azel.toml``,
``gbt_az_b0`` / ``gbt_el_b0`` and every other count bounded by the hand design's (stage 4's
targets), and certifies each point with the checkers:

* ``qftsynth check`` of the az design on the *relaxed* az problem
  ``problems/gbt/front/gbt_az_b0_track_e<tag>.toml`` (:func:`relaxed_problem`: the tracking
  spec's ``upper`` multiplied by ``10^(e/20)``; everything else byte-for-byte the same),
* ``qftsynth check`` of the el design on ``gbt_el_b0.toml`` (unrelaxed),
* ``qftsynth mimo check`` of the pair on ``gbt-azel-torque.toml`` and ``gbt-azel.toml``.

Only the az outer loop (C_o, F: five parameters in the SISO problem's ranges) is tuned; el is
that of ``gbt-azel_retune_effort`` (certified, and at least as good as the hand design on every
el count).  Each point is warm-started from the previous one, each tune time-limited.  The
minimiser is Nelder–Mead on a penalty (objective: the worst az wind peak rate command over the
four elevations, from :class:`qftsynth.gbt.counts.CountEvaluator`; every other target's excess
weighs 30 per dB): so a point is an *achieved, certified* design — an upper bound of the true
front, not a proof that no lower command is possible.

Usage::

    python problems/gbt/front.py run [--limit 150]   # tune, write, certify, figure, table
    python problems/gbt/front.py report              # figure and table from the stored points
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import retune_effort as re4  # noqa: E402

from qftsynth.gbt import coupled_design as cd  # noqa: E402
from qftsynth.gbt.counts import COUNTS, CountEvaluator  # noqa: E402

FRONT = ROOT / "problems" / "gbt" / "front"
FIGURE = ROOT / "docs" / "images" / "gbt_front_wind_command.png"
EXCESSES = (0.0, 0.02, 0.1, 0.3, 0.6, 1.089)
"""Allowed excesses (dB) of (3.19)'s upper tracking bound on az; 1.089 dB is the hand design's
excess of ``|t11| <= 1.3`` on ``gbt-azel-torque.toml`` (its upper-bound excess is 0)."""
OBJECTIVE = ("wind", "peak_u")
START = "gbt-azel_retune_effort"
TRACK_MARGIN = 0.002
"""dB kept inside az's (relaxed) tracking bounds above :data:`MARGIN_FROM` on the tune's grid
(the checker's is denser; at DC both bounds are 1 = T_r(0), no margin is possible)."""
MARGIN_FROM = 0.02
SPEC_MARGIN = 0.05
"""dB kept below the checked frequency-domain specs' bounds (``|T|``, coupling, torque paths,
reference effort); the counts and the noise peak are bounded as in stage 4, no margin."""


def tag(e_db: float) -> str:
    """The file-name form of an excess: ``0.02`` -> ``0p02`` (names are ``[a-z0-9_-]+``)."""
    return f"{e_db:g}".replace(".", "p")


def relaxed_problem(e_db: float, src: Path | None = None) -> str:
    """The text of ``gbt_az_b0.toml`` with the tracking upper bound scaled by ``10^(e/20)``.

    Only the ``upper = "..."`` line of the ``kind = "tracking"`` spec changes, to
    ``upper = "<10^(e/20)>*(<the original>)"``, plus the name (``gbt_az_b0_track_e<tag>``) and a
    comment saying so; ``e = 0`` returns the problem with the factor 1.
    """
    text = (src or ROOT / "problems" / "gbt_az_b0.toml").read_text(encoding="utf-8")
    factor = 10 ** (e_db / 20)
    pat = re.compile(r'(kind = "tracking"\nlower = "[^"]*"\n)upper = "([^"]*)"')
    m = pat.search(text)
    if m is None:
        raise ValueError("no tracking spec with lower/upper lines found")
    new = (
        f"# RELAXED by problems/gbt/front.py: upper bound x 10^({e_db:g}/20) = {factor:.12g}\n"
        + m.group(1)
        + f'upper = "{factor:.12g}*({m.group(2)})"'
    )
    text = text[: m.start()] + new + text[m.end() :]
    text = text.replace('name = "gbt_az_b0"', f'name = "gbt_az_b0_track_e{tag(e_db)}"', 1)
    head = (
        f"# The az problem with (3.19)'s tracking upper bound relaxed by {e_db:g} dB, written by\n"
        "# problems/gbt/front.py (relaxed_problem) from problems/gbt_az_b0.toml.\n"
    )
    return head + text


def _targets() -> cd.TuneTargets:
    """Stage 4's targets (margin 0), the objective's count replaced by a unit bound (so its
    'excess' is 20·log10 of the count itself)."""
    t = re4.targets(0.0)
    counts = tuple(
        (ax, sc, me, (1.0,) * 4 if (ax, sc, me) == ("az", *OBJECTIVE) else b)
        for ax, sc, me, b in t.counts
    )
    return cd.TuneTargets(counts=counts, noise=t.noise)


class _Stop(Exception):
    pass


def tune_point(
    e_db: float, x_az: np.ndarray, x_el: np.ndarray, limit_s: float, maxiter: int = 4000
) -> tuple[np.ndarray, dict]:
    """Minimise the az wind peak rate command over az's (k, z, p, zf, pf) (log), the others'
    excesses penalised, the az tracking upper bound relaxed by ``e_db``.  Time-limited."""
    import scipy.optimize

    ev = cd.Evaluator(re4.loops_of(START), _targets())
    ev_mid = cd.Evaluator(re4.loops_of(START), cd.TuneTargets(), omega=ev.w[ev.w >= MARGIN_FROM])
    lo, hi = np.log(np.array(cd.BOX[:5])).T
    key = f"{OBJECTIVE[0]}.{OBJECTIVE[1]}_az"
    # el is fixed: its counts once, not at every evaluation
    ev.count_excesses(ev.loops_for(np.concatenate([x_az, x_el])))
    el_counts = ev._counters["el"].counts(ev.loops_for(np.concatenate([x_az, x_el]))[1])
    ev._counters["el"].counts = lambda loop: el_counts
    best = {"rank": (True, math.inf), "x": x_az, "feasible": False}
    t0 = time.monotonic()

    def f(xa: np.ndarray) -> float:
        if time.monotonic() - t0 > limit_s:
            raise _Stop
        best["n"] = best.get("n", 0) + 1
        xc = np.clip(xa, lo, hi)
        pen = 100.0 * float(np.sum(np.abs(xa - xc)))
        loops = ev.loops_for(np.concatenate([xc, x_el]))
        ex = ev.excesses(loops, wind=False)
        obj = ex.pop(key)
        v = []
        for k, val in ex.items():
            if k.startswith("track_"):
                # T_r(0) = 1 lies on both tracking bounds for every design with integral
                # action: no margin is possible at DC (stage 4 kept none); it is kept above
                # MARGIN_FROM rad/s through ev_mid below
                v.append(val - (e_db if k == "track_hi_az" else 0.0))
            elif k.startswith(("step.", "track_joint.", "wind.", "noise_")):
                v.append(val)  # counts and noise: the hand design's (stage 4)
            else:
                v.append(val + SPEC_MARGIN)
        for k, val in ev_mid.excesses(loops, wind=False).items():
            if k in ("track_hi_az", "track_lo_az"):
                v.append(val - (e_db if k == "track_hi_az" else 0.0) + TRACK_MARGIN)
        pos = np.maximum(np.array(v), 0.0)
        val = obj + 30.0 * float(pos.max() + pos.sum()) + pen
        feasible = bool(pos.max() == 0 and pen == 0)
        # the best feasible point wins over any infeasible one (the penalty's best may be not)
        rank = (not feasible, obj if feasible else val)
        if rank < best["rank"]:
            best.update(rank=rank, x=xc.copy(), feasible=feasible, obj=obj)
        return val

    # Nelder-Mead restarted from its best point (a fresh simplex) until it stops improving
    # or the time is up: its simplex collapses on the penalty's kinks long before that
    prev = math.inf
    try:
        while True:
            scipy.optimize.minimize(
                f,
                best["x"],
                method="Nelder-Mead",
                options={"maxiter": maxiter, "xatol": 1e-5, "fatol": 1e-6, "adaptive": True},
            )
            if not prev - best["rank"][1] > 1e-4:
                break
            prev = best["rank"][1]
    except _Stop:
        pass
    x = best["x"]
    ex = ev.excesses(ev.loops_for(np.concatenate([x, x_el])), wind=True)
    return x, {
        "grid_feasible": best["feasible"],
        "seconds": round(time.monotonic() - t0, 1),
        "evaluations": best.get("n", 0),
        "grid_objective": best.get("obj"),
        "grid_excess_db": ex,
    }


def _run(cmd: list[str]) -> tuple[bool, str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run(
        [shutil.which("qftsynth") or "qftsynth", *cmd],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=env,
    )
    return "status: PASS" in p.stdout, p.stdout


def certify(e_db: float, name: str) -> dict:
    """The four checks of a stored point (module docstring); returns verdicts and the az
    tracking and ``|T|`` excesses the SISO checker reports."""
    prob = FRONT / f"gbt_az_b0_track_e{tag(e_db)}.toml"
    out = {}
    ok, txt = _run(["check", str(prob), str(re4.MIMO / f"{name}_az.json")])
    out["az_relaxed"] = ok
    for line in txt.splitlines():
        if line.startswith(("tracking", "stability |T|")):
            out[line.split()[0]] = float(line[51:].split()[0])
    out["el"], _ = _run(["check", "problems/gbt_el_b0.toml", str(re4.MIMO / f"{name}_el.json")])
    for p in ("gbt-azel-torque", "gbt-azel"):
        out[p], _ = _run(
            ["mimo", "check", f"problems/mimo/{p}.toml", str(re4.MIMO / f"{name}.json")]
        )
    out["certified"] = all(out[k] for k in ("az_relaxed", "el", "gbt-azel-torque", "gbt-azel"))
    return out


def write_point(e_db: float, x: np.ndarray, x_el: np.ndarray, info: dict) -> str:
    """Store the point's designs in problems/mimo/designs/ (stage 4's writer) and its record
    (parameters, grid excesses) in problems/gbt/front/."""
    name = f"gbt-azel_front_e{tag(e_db)}"
    tuned = dict(zip(cd._names(), np.exp(np.concatenate([x, x_el])).tolist(), strict=True))
    rec = FRONT / f"{name}_params.json"
    rec.write_text(json.dumps({"tuned": tuned, "e_db": e_db, **info}, indent=1, default=float))
    re4.write(str(rec), name)  # problems/mimo/designs/<name>{,_az,_el}.json
    describe(name, e_db)
    return name


def describe(name: str, e_db: float) -> None:
    """Replace the stage-4 writer's description of a front point's three design files."""
    desc = (
        f"front point of problems/gbt/front.py: az C_o and F tuned for the least az wind peak "
        f"rate command, az tracking upper bound relaxed by {e_db:g} dB "
        f"(problems/gbt/front/gbt_az_b0_track_e{tag(e_db)}.toml), every other spec and count "
        "as in stage 4 (retune_effort.py); el, ESO and F_o of gbt-azel_retune_effort"
    )
    for f in (f"{name}.json", f"{name}_az.json", f"{name}_el.json"):
        d = json.loads((re4.MIMO / f).read_text())
        d["description"] = desc + (
            "; channel i is C_eq = H1'*(F_o*C_o + H2)" if f == f"{name}.json" else ""
        )
        (re4.MIMO / f).write_text(json.dumps(d, indent=1) + "\n", encoding="utf-8")


def point_counts(name: str) -> dict[str, dict]:
    """Worst-elevation counts of a stored point (``qftsynth.gbt.counts``), per axis."""
    loops = [
        cd_loop
        for cd_loop in (
            re4.cp.eso_loop_from_design(re4.load_design(re4.MIMO / f"{name}_{a}.json"))
            for a in re4.AXES
        )
    ]
    return {
        ax: {f"{sc}.{me}": float(np.max(v)) for (sc, me), v in CountEvaluator(ax).counts(L).items()}
        for ax, L in zip(re4.AXES, loops, strict=True)
    }


def run(limit: float) -> None:
    FRONT.mkdir(parents=True, exist_ok=True)
    x = cd.Evaluator.x_of(re4.loops_of(START))
    x_az, x_el = x[:5], x[5:]
    for e in EXCESSES:
        (FRONT / f"gbt_az_b0_track_e{tag(e)}.toml").write_text(relaxed_problem(e), encoding="utf-8")
        x_az, info = tune_point(e, x_az, x_el, limit)
        name = write_point(e, x_az, x_el, info)
        cert = certify(e, name)
        rec = json.loads((FRONT / f"{name}_params.json").read_text())
        rec["certificate"] = cert
        rec["counts"] = point_counts(name)
        (FRONT / f"{name}_params.json").write_text(json.dumps(rec, indent=1, default=float))
        print(
            f"e={e:g}: grid feasible {info['grid_feasible']}, {info['seconds']} s, "
            f"cert {cert}, az wind peak u {rec['counts']['az']['wind.peak_u']:.6g}",
            flush=True,
        )
    report()


def report() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hand = {
        ax: {f"{s}.{m}": float(np.max(v)) for (s, m), v in c.items()}
        for ax, c in re4.hand_counts().items()
    }
    pts = []
    for e in EXCESSES:
        p = FRONT / f"gbt-azel_front_e{tag(e)}_params.json"
        if p.exists():
            pts.append((e, json.loads(p.read_text())))
    keys = [f"{s}.{m}" for s, m in COUNTS]
    print(
        "| e dB | certified | track excess dB (checker) | az wind peak u | vs hand | worse counts |"
    )
    print("|---|---|---|---|---|---|")
    for e, r in pts:
        worse = [
            f"{ax} {k} {r['counts'][ax][k] / hand[ax][k] - 1:+.2%}"
            for ax in re4.AXES
            for k in keys
            if r["counts"][ax][k] > hand[ax][k] and not (ax == "az" and k == "wind.peak_u")
        ]
        w = r["counts"]["az"]["wind.peak_u"]
        print(
            f"| {e:g} | {'yes' if r['certificate']['certified'] else 'NO'} "
            f"| {r['certificate'].get('tracking', float('nan')):+.3f} | {w:.6g} "
            f"| {w / hand['az']['wind.peak_u'] - 1:+.2%} | {', '.join(worse) or 'none'} |"
        )
    print(f"hand: az wind peak u {hand['az']['wind.peak_u']:.6g}")
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ok = [(e, r["counts"]["az"]["wind.peak_u"]) for e, r in pts if r["certificate"]["certified"]]
    bad = [
        (e, r["counts"]["az"]["wind.peak_u"]) for e, r in pts if not r["certificate"]["certified"]
    ]
    if ok:
        ax.plot(*zip(*ok, strict=True), "o-", label="front: certified on the relaxed problems")
    if bad:
        ax.plot(*zip(*bad, strict=True), "x", ms=9, color="r", label="not certified")
    hw = hand["az"]["wind.peak_u"]
    ax.axhline(hw, color="k", ls="--", lw=1)
    ax.axhspan(
        hw * 0.998, hw * 1.002, color="k", alpha=0.1, label="hand ± 0.2 % (counts vs simulation)"
    )
    ax.plot(
        [0.0],
        [hw],
        "s",
        color="k",
        ms=8,
        label="hand design (upper-bound excess 0 dB;\nviolates |t11|≤1.3 by 1.09 dB and the "
        "lower bound by 27.8 dB)",
    )
    ax.set_xscale("symlog", linthresh=0.02)
    ax.set_xlabel("allowed excess of (3.19)'s az tracking upper bound e (dB)")
    ax.set_ylabel("az wind peak rate command (worst of 4 elevations)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(FIGURE, dpi=110)
    print("wrote", FIGURE)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--limit", type=float, default=150.0, help="seconds per tune")
    sub.add_parser("report")
    a = ap.parse_args()
    if a.cmd == "run":
        run(a.limit)
    else:
        report()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
