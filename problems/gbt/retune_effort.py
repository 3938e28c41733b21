"""The coupled GBT design that beats the hand design on every count of ``qftsynth compare``.

Stage 4 of the joint re-tune (:mod:`qftsynth.gbt.coupled_design`): from ``gbt-azel_retune_tj``
the two outer loops (C_o, F of each axis; ESO and F_o kept) are re-tuned against every spec of
the earlier stages *and* every simulated count of ``qftsynth compare`` at every elevation —
step overshoot, settling and peak rate command, track-joint peak and RMS error, wind RMS and
peak error, RMS tip acceleration, RMS and peak rate command — bounded by the hand design's
own count (``gbt_az_thesis`` / ``gbt_el_thesis``) less ``--margin``, and the noise → command
peak ``max |C_eq·S|`` by the hand design's less 0.2 dB (:mod:`qftsynth.gbt.counts`).

Usage::

    python problems/gbt/retune_effort.py tune  [--margin 0.005] [--maxiter 2000] [--x0 FILE]
    python problems/gbt/retune_effort.py write PARAMS.json   # the design files
    python problems/gbt/retune_effort.py report              # counts, step bound, figure

``tune`` prints the tuned parameters (JSON); ``write`` stores
``problems/mimo/designs/gbt-azel_retune_effort{,_az,_el}.json``; ``report`` writes
``docs/images/gbt_effort_counts.png`` and prints the tables of docs/howto/gbt-coupled.md.
The designs are certified by ``qftsynth mimo check`` (2×2 specs), ``qftsynth check`` (each
SISO b0 problem) and ``qftsynth compare`` (the counts); nothing here certifies.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from qftsynth.design import load_design  # noqa: E402
from qftsynth.gbt import coupled as cp  # noqa: E402
from qftsynth.gbt import coupled_design as cd  # noqa: E402
from qftsynth.gbt.counts import (  # noqa: E402
    COUNTS,
    CountEvaluator,
    reference_effort_response,
    step_peak_bound,
)

DESIGNS = ROOT / "problems" / "designs"
MIMO = ROOT / "problems" / "mimo" / "designs"
NAME = "gbt-azel_retune_effort"
AXES = ("az", "el")


def hand_loops() -> list[cp.EsoLoop]:
    return [cp.eso_loop_from_design(load_design(DESIGNS / f"gbt_{a}_thesis.json")) for a in AXES]


def loops_of(name: str) -> list[cp.EsoLoop]:
    return [cp.eso_loop_from_design(load_design(MIMO / f"{name}_{a}.json")) for a in AXES]


def hand_counts() -> dict[str, dict]:
    return {ax: CountEvaluator(ax).counts(L) for ax, L in zip(AXES, hand_loops(), strict=True)}


def noise_peaks(ev: cd.Evaluator, loops: list[cp.EsoLoop]) -> list[float]:
    """``max |C_eq,i·S_ii|`` over the evaluator's grid and elevations (linear)."""
    s = 1j * ev.w
    ceq = np.stack([cp.equivalent_controller(L)(s) for L in loops], axis=-1)
    Lm = ev.P * ceq[None, :, None, :]
    eye = np.eye(2)
    S = np.linalg.solve(eye + Lm, np.broadcast_to(eye, Lm.shape))
    return [float(np.max(np.abs(ceq[None, :, i] * S[..., i, i]))) for i in range(2)]


def targets(margin: float, noise_db: float = -0.2) -> cd.TuneTargets:
    """The stage-4 targets: the earlier stages' specs, every count <= hand·(1 − margin)."""
    hc = hand_counts()
    ev = cd.Evaluator(hand_loops())
    hn = noise_peaks(ev, hand_loops())
    counts = tuple(
        (ax, sc, me, tuple((hc[ax][(sc, me)] * (1 - margin)).tolist()))
        for ax in AXES
        for sc, me in COUNTS
    )
    return cd.TuneTargets(counts=counts, noise=tuple(h * 10 ** (noise_db / 20) for h in hn))


def tune(margin: float, maxiter: int, x0: str | None, noise_db: float = -0.2) -> dict:
    start = loops_of("gbt-azel_retune_tj")
    x = cd.Evaluator.x_of(start)
    if x0:
        x = np.log(np.array(list(json.loads(Path(x0).read_text())["tuned"].values())))
    lo, hi = np.log(np.array(cd.BOX)).T
    x = np.clip(x, lo + 1e-6, hi - 1e-6)
    _, ex, info = cd.retune(
        start, targets(margin, noise_db), maxiter=maxiter, x0=x, box=cd.BOX, track_weight=30.0
    )
    return {"tuned": info["tuned"], "grid_excess_db": ex, "evaluations": info["evaluations"]}


def write(params: str, name: str = NAME) -> None:
    rec = json.loads(Path(params).read_text())
    start = loops_of("gbt-azel_retune_tj")
    ev = cd.Evaluator(start)
    loops = ev.loops_for(np.log(np.array(list(rec["tuned"].values()))))
    desc = (
        "joint re-tune of C_o and F of both axes on the 2x2 loop, stage 4 (problems/gbt/"
        "retune_effort.py): from gbt-azel_retune_tj, every count of qftsynth compare bounded "
        "by the hand design's; ESO (b0, omega0) and F_o of gbt_az_b0_synth / gbt_el_b0_synth"
    )
    sisos = [f"{name}_{a}" for a in AXES]
    for L, n, ax in zip(loops, sisos, AXES, strict=True):
        vals = {k.split(".", 1)[1]: v for k, v in rec["tuned"].items() if k.startswith(ax)}
        d = cd.siso_design_dict(L, f"gbt_{ax}_b0", n, desc, {"start": "gbt-azel_retune_tj", **vals})
        (MIMO / f"{n}.json").write_text(json.dumps(d, indent=1) + "\n", encoding="utf-8")
    m = cd.mimo_design_dict(
        loops,
        name,
        sisos,
        desc + "; channel i is C_eq = H1'*(F_o*C_o + H2)",
        {"retune": {"stage": 4, **rec}},
    )
    (MIMO / f"{name}.json").write_text(json.dumps(m, indent=1) + "\n", encoding="utf-8")


def coupled_step(loops: list[cp.EsoLoop], el: float) -> tuple[np.ndarray, np.ndarray]:
    """Peak rate command of both axes for a unit reference step on each axis, on the
    continuous 2×2 loop (FFT, 10 ms, 60 s), and the frequency-domain bound of
    :func:`step_peak_bound` of each element.  Both shape (2, 2): [rate cmd i, step on j]."""
    n, dt = 16384, 0.01
    w = 2 * np.pi * np.fft.rfftfreq(n, dt)
    w[0] = 1e-9
    G = reference_effort_response(loops, el, w)
    t = np.arange(n) * dt
    R = np.fft.rfft((t < t[-1] / 2).astype(float))
    u = np.fft.irfft(G * R[:, None, None], n=n, axis=0)[: int(60 / dt) + 1]
    peak = np.max(np.abs(u), axis=0)
    # the bound's grid: 0.001..1000 rad/s, log-dense plus every lightly damped mode
    om = np.logspace(-3, 3, 20000)
    poles = np.linalg.eigvals(np.asarray(cp.position_plant(el).A))
    extra = [abs(p) * np.linspace(0.95, 1.05, 401) for p in poles if p.imag > 0]
    om = np.unique(np.concatenate([om, *extra]))
    Gb = reference_effort_response(loops, el, om)
    g0 = reference_effort_response(loops, el, np.array([1e-9]))[0]
    bound = np.array(
        [[step_peak_bound(Gb[:, i, j], om, g0[i, j].real) for j in range(2)] for i in range(2)]
    )
    return peak, bound


def report(names: tuple[str, ...] = (NAME, f"{NAME}_a")) -> None:
    """Counts of the hand design and of ``names`` (worst elevation), the noise peaks, the 2×2
    step peaks and their bound, and the figure ``docs/images/gbt_effort_counts.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hand = hand_loops()
    ce = {ax: CountEvaluator(ax) for ax in AXES}
    designs = {"hand": hand, **{n: loops_of(n) for n in names}}
    c = {
        n: {ax: ce[ax].counts(L) for ax, L in zip(AXES, loops, strict=True)}
        for n, loops in designs.items()
    }
    ev = cd.Evaluator(hand)
    noise = {n: noise_peaks(ev, loops) for n, loops in designs.items()}
    print(
        "| count (worst of 5/30/60/90 deg) | "
        + " | ".join(f"{ax} {n}" for ax in AXES for n in designs)
        + " |"
    )
    for key in COUNTS:
        cells = [f"{np.max(c[n][ax][key]):.4g}" for ax in AXES for n in designs]
        print(f"| {key[0]} {key[1]} | " + " | ".join(cells) + " |")
    cells = [f"{20 * np.log10(noise[n][k]):.2f}" for k in range(2) for n in designs]
    print("| noise max abs(C_eq S) dB | " + " | ".join(cells) + " |")
    print("2x2 continuous step: peak u [[az<-r_az, az<-r_el], [el<-r_az, el<-r_el]], bound")
    for el in cd.ELEVATIONS:
        for n, loops in designs.items():
            p, b = coupled_step(loops, el)
            print(f"  {el:g} {n} peak {np.round(p, 4).tolist()} bound {np.round(b, 4).tolist()}")
    fig, axs = plt.subplots(1, 2, figsize=(12, 4.6), sharey=True)
    labels = [f"{sc} {me}" for sc, me in COUNTS] + ["noise max|C·S|"]
    marks = ("o", "x")
    for k, ax in enumerate(AXES):
        a = axs[k]
        for n, mk in zip(names, marks, strict=False):
            for j, e in enumerate(cd.ELEVATIONS):
                r = [c[n][ax][key][j] / c["hand"][ax][key][j] for key in COUNTS]
                r.append(noise[n][k] / noise["hand"][k])
                r = np.maximum(r, 0.62)  # off scale (overshoot, wind error): drawn at the edge
                a.plot(
                    r,
                    np.arange(len(labels)) + 0.12 * (j - 1.5),
                    mk,
                    ms=4,
                    label=f"{n.replace('gbt-azel_retune_', '')} {e:g}°",
                )
        a.axvline(1.0, color="k", lw=1)
        a.set_xlim(0.6, 1.08)
        a.set_title(f"{ax}: count of ours / the hand design's (< 1: ours smaller)", fontsize=9)
        a.set_yticks(range(len(labels)), labels)
        a.grid(True, which="both", alpha=0.3)
        a.set_xlabel("ratio (qftsynth compare's sampled loop; < 0.62 drawn at 0.62)")
    axs[1].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    out = ROOT / "docs" / "images" / "gbt_effort_counts.png"
    fig.savefig(out, dpi=110)
    print("wrote", out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("tune")
    t.add_argument("--margin", type=float, default=0.005)
    t.add_argument("--maxiter", type=int, default=2000)
    t.add_argument("--x0", default=None, help="a tune output to start from")
    t.add_argument(
        "--noise-db", type=float, default=-0.2, help="noise bound: the hand design's + this (dB)"
    )
    w = sub.add_parser("write")
    w.add_argument("params")
    w.add_argument("--name", default=NAME)
    sub.add_parser("report")
    a = ap.parse_args()
    if a.cmd == "tune":
        print(json.dumps(tune(a.margin, a.maxiter, a.x0, a.noise_db), indent=1, default=float))
    elif a.cmd == "write":
        write(a.params, a.name)
    else:
        report()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
