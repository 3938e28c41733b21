"""The figure and report of a certified trade-off front (``qftsynth synth --sweep``): the
front of :func:`qftsynth.synth.sweep.run_sweep` drawn against the peak noise-to-command gain,
with the marked designs, and the report folder around it."""

from __future__ import annotations

from pathlib import Path

from .._io import OutputFolder, atomic_write_json, save_figure
from ..design import save_design
from ..synth.sweep import SweepResult, constant_bound, sweep_rows
from .figure import subplots
from .report import Report, render_report

__all__ = ["front_figure", "write_sweep_report"]


def front_figure(res: SweepResult):
    """The certified front (swept value vs max |C_total·S|) with the marked designs."""
    fig, ax = subplots(figsize=(6.4, 4.4))
    ok = [p for p in res.points if p.status == "feasible"]
    own = constant_bound(res.problem, res.spec_index)
    if ok:
        ax.plot(
            [p.value for p in ok],
            [p.peak_db for p in ok],
            "o-",
            color="C0",
            label="synthesised, certified (front)",
        )
        chosen = [p for p in ok if p.bound == own]
        if chosen:
            ax.plot(
                [chosen[0].value],
                [chosen[0].peak_db],
                "*",
                ms=16,
                color="C3",
                label=f"chosen (bound {own:g})",
            )
    for k, (name, v, d) in enumerate(res.marks):
        ax.plot([v], [d], "s^Dv"[k % 4], ms=9, color=f"C{k + 1 if k + 1 != 3 else 5}", label=name)
    for p in res.points:
        if p.status != "feasible":
            ax.axvline(p.bound, color="0.6", ls=":", lw=1)
    ax.axvline(own, color="C3", ls="--", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel(f"{res.spec_name} (certified value)")
    ax.set_ylabel("max |C_total·S|  (dB, noise → command)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{res.problem.name}: certified trade-off front")
    return fig


def write_sweep_report(res: SweepResult, out: str | Path) -> Path:
    """sweep.json, front.png, report.md/report.html and one design file per certified point."""
    with OutputFolder(out) as tmp:
        atomic_write_json(tmp / "sweep.json", res.to_json())
        for i, p in enumerate(res.points):
            if p.design is not None:
                save_design(p.design, tmp / f"design_{i}.json")
        save_figure(front_figure(res), tmp / "front.png")
        h, r = sweep_rows(res)
        sections = [
            (
                "Trade-off front",
                [
                    (
                        "p",
                        f"One synthesis per bound of '{res.spec_name}', every other spec and "
                        f"the objective ({res.problem.objective}) as in the problem; each "
                        "point is certified by the checker. The x value is the certified "
                        "value of the swept quantity, the y value max |C_total·S| over the "
                        "plant set. A bound where no design was found is marked by a dotted "
                        "line: not found is not a proof of infeasibility.",
                    ),
                    (
                        "fig",
                        "front.png",
                        "Certified front, the chosen design (the problem's "
                        "own bound) and the marked designs.",
                    ),
                    ("table", h, r),
                ],
            ),
        ]
        render_report(Report(f"qftsynth synth --sweep: {res.problem.name}", tuple(sections)), tmp)
    return Path(out)
