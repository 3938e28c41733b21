"""``qftsynth compare``: designs side by side on one problem — checker and GBT simulations.

For every design the *same* checker run (:func:`qftsynth.check.check_design`, same problem,
same grid and plant sample) gives the worst excess per specification, so a hand-shaped design
and a synthesised one are judged on the same bound set (docs/architecture.md#known-pitfalls).
Then every design is
simulated in discrete time (Ts = 0.02 s, :mod:`qftsynth.sim`) on the *full* two-input surrogate
``qftsynth.gbt.position_loop(axis, elevation)`` at 5°, 30°, 60° and 90° (dissertation §3.2.3):

* position step — overshoot (%) and 2 % settling time (s);
* track-joint torque disturbance (:func:`qftsynth.sim.track_joint_torque`, Fig. 1.2) — peak
  and RMS encoder error;
* wind torque, white noise through H(s) of (3.22), seeded (the same wind for every design) —
  RMS encoder error, RMS feed-arm tip acceleration, RMS and peak controller output.

Conventions
-----------
Axis
    The problem's axis is read from its name: ``gbt_az…`` → ``"az"``, ``gbt_el…`` → ``"el"``
    (:func:`problem_axis`); no problem-schema key is involved.  Other problems are refused.
Reference
    Percentage changes ``100·(value − ref)/|ref|`` are taken against the first design whose
    name contains ``"legacy"``, else the last design given (:func:`reference_design`).

The report (``--out DIR``) holds ``report.md``, a self-contained ``report.html``, one figure
per elevation in the style of Figs 3.13–3.15 and ``compare.json`` (the ``--json`` object); it
is written atomically (:class:`qftsynth._io.OutputFolder`).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from .check import Certificate, check_design
from .design import Design, load_design
from .errors import InputError
from .problem import Problem, load_problem
from .progress import progress

__all__ = ["ELEVATIONS", "METRICS", "CompareResult", "problem_axis", "reference_design",
           "run_compare", "compare_json", "write_compare_report", "add_parser"]

ELEVATIONS = (5.0, 30.0, 60.0, 90.0)
"""Elevations (degrees) of the simulations, those of the surrogate family."""

METRICS = {
    "step": ("overshoot_pct", "settling_time_s"),
    "track_joint": ("peak_encoder_error", "rms_encoder_error"),
    "wind": ("rms_encoder_error", "rms_tip_accel", "rms_u", "peak_u"),
}
"""The metrics of the comparison table per scenario (issue 6, item 5)."""

_AXIS = re.compile(r"^gbt[_-](az|el)(?![a-z])")


def problem_axis(problem: Problem) -> str:
    """The GBT axis of a problem from its name (``gbt_az…`` / ``gbt_el…``).

    Raises
    ------
    InputError
        If the name does not start with ``gbt_az`` or ``gbt_el``.
    """
    m = _AXIS.match(problem.name)
    if m is None:
        raise InputError(f"problem {problem.name!r} is not a GBT position-loop problem: compare "
                         "simulates the GBT surrogate and reads the axis from a name starting "
                         "with gbt_az or gbt_el", key="name")
    return m.group(1)


def reference_design(names: Sequence[str]) -> str:
    """The reference of the percentage changes: first name containing "legacy", else the last."""
    if not names:
        raise InputError("no designs to compare", key="design")
    for n in names:
        if "legacy" in n.lower():
            return n
    return names[-1]


@dataclass(frozen=True, eq=False)
class CompareResult:
    """Everything ``compare`` computed.

    Attributes
    ----------
    problem : Problem
    axis : str
    designs : tuple of Design
    names : tuple of str
        Unique display names, in the order given.
    certificates : tuple of Certificate
        The checker's verdict per design (same problem, same check).
    simulations : tuple of SimResult
        Every scenario × elevation × design.
    table : tuple of ComparisonRow
        Metrics of :data:`METRICS` with the % change against ``reference``.
    reference : str
    seed : int
        Seed of the wind noise.
    """

    problem: Problem
    axis: str
    designs: tuple
    names: tuple
    certificates: tuple
    simulations: tuple
    table: tuple
    reference: str
    seed: int


def _unique_names(designs: Sequence[Design]) -> tuple[str, ...]:
    out: list[str] = []
    for i, d in enumerate(designs):
        base = d.name or f"design{i + 1}"
        name, k = base, 2
        while name in out:
            name, k = f"{base}#{k}", k + 1
        out.append(name)
    return tuple(out)


def run_compare(problem: Problem, designs: Sequence[Design], *, seed: int = 0,
                elevations: Sequence[float] = ELEVATIONS) -> CompareResult:
    """Check and simulate every design (module docstring).

    Parameters
    ----------
    problem : Problem
        A GBT problem (``gbt_az…``/``gbt_el…``); its specs are checked for every design.
    designs : sequence of Design
    seed : int
        Seed of the wind noise (same wind for every design and elevation).
    elevations : sequence of float
        Degrees; default 5, 30, 60, 90.
    """
    from . import gbt, sim

    axis = problem_axis(problem)
    designs = tuple(designs)
    names = _unique_names(designs)
    certs = tuple(check_design(problem, d)
                  for d in progress(designs, total=len(designs), desc="check"))
    sims = tuple(sim.from_design(d, n) for d, n in zip(designs, names))
    results = []
    for el in progress(list(elevations), total=len(elevations), desc="simulate"):
        plant = gbt.position_loop(axis, float(el))
        results += sim.simulate_all(plant, sims, seed=seed, case=_case(axis, el))
    ref = reference_design(names)
    rows = tuple(r for r in sim.comparison_table(results, ref)
                 if r.metric in METRICS.get(r.scenario, ()))
    order = {(s, m): i for i, (s, m) in enumerate((s, m) for s, ms in METRICS.items()
                                                  for m in ms)}
    rows = tuple(sorted(rows, key=lambda r: (_case_key(r.case), order[(r.scenario, r.metric)])))
    return CompareResult(problem, axis, designs, names, certs, tuple(results), rows, ref,
                         int(seed))


def _case(axis: str, el: float) -> str:
    return f"{axis} {el:g} deg"


def _case_key(case: str) -> float:
    try:
        return float(case.split()[1])
    except (IndexError, ValueError):
        return math.inf


def _num(x: float):
    return float(x) if math.isfinite(x) else None


def compare_json(res: CompareResult) -> dict:
    """The ``--json`` object: checker verdicts per design and the simulation table."""
    designs = []
    for name, d, c in zip(res.names, res.designs, res.certificates):
        designs.append({
            "name": name, "kind": "eso" if d.eso is not None else (
                "discrete" if d.controller.is_discrete else "continuous"),
            "check_status": c.status, "stable": c.stable, "unstable_plants": c.unstable_plants,
            "specs": [{"name": r.name, "kind": r.kind, "applicable": r.applicable,
                       "worst_excess_db": _num(r.worst_excess_db) if r.applicable else None,
                       "at_omega": _num(r.at_omega) if r.applicable else None,
                       "at_plant": r.at_plant, "met": r.met,
                       **({"note": r.note} if r.note else {})} for r in c.specs],
            **({"prefilter_realisability": [r.to_json() for r in c.prefilter_realisability]}
               if c.prefilter_realisability else {})})
    table = [{"case": r.case, "scenario": r.scenario, "metric": r.metric,
              "values": {k: _num(v) for k, v in r.values.items()},
              "change_pct": {k: _num(v) for k, v in r.change_pct.items()}} for r in res.table]
    return {"problem": res.problem.name, "axis": res.axis, "reference": res.reference,
            "seed": res.seed, "elevations": sorted({_case_key(r.case) for r in res.table}),
            "designs": designs, "simulations": table}


def excess_rows(res: CompareResult) -> tuple[list[str], list[list[str]]]:
    """Worst excess (dB) per spec (rows) and design (columns); ``n/a`` where not applicable."""
    specs = [r.name for r in res.certificates[0].specs]
    header = ["spec"] + list(res.names)
    rows = []
    for j, s in enumerate(specs):
        row = [s]
        for c in res.certificates:
            r = c.specs[j]
            if not r.applicable:
                row.append("n/a")
            else:
                row.append(("VIOLATED " if not r.met else "") +
                           f"{r.worst_excess_db:+.3f} @ {r.at_omega:.3g} rad/s"
                           + (f" ({r.note})" if r.note else ""))
        rows.append(row)
    # designs without a prefilter: tracking above is with F = 1; can a prefilter fix it?
    tracked = [r.name for c in res.certificates for r in c.prefilter_realisability]
    for name in dict.fromkeys(tracked):
        row = [f"{name}: a prefilter exists? (spread, best margin)"]
        for c in res.certificates:
            r = next((x for x in c.prefilter_realisability if x.name == name), None)
            if r is None:
                row.append("has a prefilter")
            elif not math.isfinite(r.spread_excess_db):
                row.append(r.note or "n/a")
            else:
                row.append(("yes" if r.realisable else "NO") + f", {r.best_margin_db:+.3f} dB")
        rows.append(row)
    rows.append(["closed loops stable"] + [
        ("yes" if c.stable else f"UNSTABLE ({c.unstable_plants})") for c in res.certificates])
    rows.append(["checker verdict"] + [c.status.upper() for c in res.certificates])
    return header, rows


def table_rows(res: CompareResult) -> tuple[list[str], list[list[str]]]:
    """The simulation table: ``value (±x %)`` per design."""
    header = ["case", "scenario", "metric"] + list(res.names)
    rows = []
    for r in res.table:
        cells = []
        for n in res.names:
            v, p = r.values.get(n, math.nan), r.change_pct.get(n, math.nan)
            cells.append(f"{v:.4g}" + ("" if n == res.reference or not math.isfinite(p)
                                       else f" ({p:+.1f} %)"))
        rows.append([r.case, r.scenario, r.metric] + cells)
    return header, rows


def write_compare_report(res: CompareResult, out: str | Path) -> Path:
    """Write report.md/report.html, figures and compare.json into ``out`` atomically."""
    from ._io import OutputFolder, atomic_write_json, save_figure
    from .report import Report, render_report
    from .sim_plots import comparison_figure

    with OutputFolder(out) as tmp:
        atomic_write_json(tmp / "compare.json", compare_json(res))
        figs = []
        for case in dict.fromkeys(r.case for r in res.simulations):
            runs = [r for r in res.simulations if r.case == case]
            fig = comparison_figure(runs, title=f"GBT {case} elevation (surrogate)")
            fname = f"sim_{case.replace(' ', '_')}.png"
            save_figure(fig, tmp / fname)
            figs.append(("fig", fname, f"{case}: step, track-joint torque and wind torque "
                         "responses (style of Figs 3.13-3.15)."))
        eh, er = excess_rows(res)
        th, tr = table_rows(res)
        sections = (
            ("Designs", [("p", f"Problem {res.problem.name} (axis {res.axis}); designs: "
                          + ", ".join(res.names) + f". Reference of the % changes: "
                          f"{res.reference}.")]),
            ("Checker: worst excess per spec", [
                ("p", "Same problem, same dense check for every design; excess <= 0 dB means "
                      "met. Discrete designs are checked with the sampled-data first-harmonic "
                      "approximation (see the certificate notes)."),
                ("table", eh, er)]),
            ("Simulations on the surrogate", [
                ("p", f"Discrete time, Ts = 0.02 s, full two-input surrogate at "
                      f"{', '.join(f'{e:g}' for e in sorted({_case_key(r.case) for r in res.table}))}"
                      f" deg elevation; wind seed {res.seed}."),
                ("table", th, tr)]),
            ("Figures", figs),
        )
        render_report(Report(f"qftsynth compare: {res.problem.name}", sections), tmp)
    return Path(out)


# --------------------------------------------------------------------------- command line


def _cmd_compare(args: argparse.Namespace) -> int:
    from .cli import print_table

    problem = load_problem(args.problem)
    designs = [load_design(p) for p in args.designs]
    res = run_compare(problem, designs, seed=args.seed)
    if args.out:
        write_compare_report(res, args.out)
    if args.json:
        print(json.dumps(compare_json(res)))
        return 0
    print(f"problem {problem.name} (axis {res.axis}); reference {res.reference}")
    h, r = excess_rows(res)
    print_table(h, r)
    print()
    h, r = table_rows(res)
    print_table(h, r)
    if args.out:
        print(f"report in {args.out}")
    return 0


def add_parser(subparsers) -> None:
    """Register ``qftsynth compare PROBLEM DESIGN... [--out DIR] [--json] [--seed N]``."""
    p = subparsers.add_parser(
        "compare", help="compare designs: checker excess per spec and GBT simulations",
        description="Check every DESIGN against PROBLEM (same dense check) and simulate it on "
                    "the GBT surrogate at 5/30/60/90 deg elevation: step, track-joint torque "
                    "and wind torque (3.22). Percentage changes are against the design whose "
                    "name contains 'legacy' (else the last one). The axis comes from the "
                    "problem name (gbt_az / gbt_el).")
    p.add_argument("problem", help="problem file (TOML)")
    p.add_argument("designs", nargs="+", metavar="DESIGN", help="design files (JSON)")
    p.add_argument("--out", help="write report.md, report.html, figures and compare.json")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--seed", type=int, default=0, help="seed of the wind noise (default 0)")
    p.set_defaults(func=_cmd_compare)


if __name__ == "__main__":  # pragma: no cover
    from .cli import main

    sys.exit(main(["compare", *sys.argv[1:]]))
