"""The GBT simulations of ``qftsynth compare``: every design on the surrogate, in discrete time.

:func:`qftsynth.compare.run_compare` checks every design against the problem; when the problem
is a GBT position-loop problem this add-on (:class:`GbtSimulations`) also simulates every
design in discrete time (Ts = 0.02 s, :mod:`qftsynth.gbt.sim`) on the *full* two-input
surrogate ``qftsynth.gbt.position_loop(axis, elevation)`` at 5°, 30°, 60° and 90°
(dissertation §3.2.3):

* position step — overshoot (%) and 2 % settling time (s);
* track-joint torque disturbance (:func:`qftsynth.gbt.sim.track_joint_torque`, Fig. 1.2) — peak
  and RMS encoder error;
* wind torque, white noise through H(s) of (3.22), seeded (the same wind for every design) —
  RMS encoder error, RMS feed-arm tip acceleration, RMS and peak controller output.

Axis and reference
------------------
Axis
    The problem's axis is read from its name: ``gbt_az…`` → ``"az"``, ``gbt_el…`` → ``"el"``
    (:func:`problem_axis`); no problem-schema key is involved.  Other problems get no
    simulations.
Reference
    Percentage changes ``100·(value − ref)/|ref|`` are taken against the comparison's reference
    design (:func:`qftsynth.compare.reference_design`).

References
----------
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*. PhD
  dissertation, Case Western Reserve University, §3.2.3 (Figs. 3.13-3.15).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from .._io import save_figure
from ..design import Design
from ..errors import InputError
from ..problem import Problem
from ..progress import progress
from . import model, sim

__all__ = [
    "ELEVATIONS",
    "METRICS",
    "winner",
    "GbtSimulations",
    "SimulationComparison",
    "problem_axis",
]

ELEVATIONS = (5.0, 30.0, 60.0, 90.0)
"""Elevations (degrees) of the simulations, those of the surrogate family."""

METRICS = {
    "step": ("overshoot_pct", "settling_time_s", "peak_u"),
    "track_joint": ("peak_encoder_error", "rms_encoder_error"),
    "wind": ("rms_encoder_error", "peak_encoder_error", "rms_tip_accel", "rms_u", "peak_u"),
}
"""The metrics of the comparison table per scenario (issue 6 item 5, issue 13 item 6); every
one is better when smaller (``peak_u`` of the step is the peak rate command of a unit step)."""


def winner(values: dict[str, float], rel_tol: float = 1e-3) -> str:
    """The design(s) with the smallest value (ties within ``rel_tol`` joined by "="), or ""."""
    ok = {k: v for k, v in values.items() if math.isfinite(v)}
    if not ok:
        return ""
    best = min(ok.values())
    tol = rel_tol * max(abs(best), 1e-300)
    return " = ".join(k for k, v in ok.items() if v <= best + tol)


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
        raise InputError(
            f"problem {problem.name!r} is not a GBT position-loop problem: the "
            "GBT simulations read the axis from a name starting with gbt_az or "
            "gbt_el",
            key="name",
        )
    return m.group(1)


def _case(axis: str, el: float) -> str:
    return f"{axis} {el:g} deg"


def _case_key(case: str) -> float:
    try:
        return float(case.split()[1])
    except (IndexError, ValueError):
        return math.inf


def _num(x: float):
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True, eq=False)
class SimulationComparison:
    """The simulations of every design and their metrics table.

    Attributes
    ----------
    axis : str
    simulations : tuple of qftsynth.gbt.sim.SimResult
        Every scenario × elevation × design.
    table : tuple of qftsynth.gbt.sim.ComparisonRow
        Metrics of :data:`METRICS` with the % change against ``reference``.
    names : tuple of str
        Design names, in the order given.
    reference : str
    seed : int
        Seed of the wind noise.
    """

    axis: str
    simulations: tuple
    table: tuple
    names: tuple
    reference: str
    seed: int
    discrete_stable: tuple = ()  # (case, {design: bool}) per elevation

    title = "Simulations on the surrogate"

    @property
    def elevations(self) -> list[float]:
        """Elevations (degrees) simulated, ascending."""
        return sorted({_case_key(r.case) for r in self.table})

    def summary(self) -> str:
        """One line for the text output."""
        return f"GBT {self.axis} axis surrogate"

    def to_json(self) -> dict:
        """Keys added to the ``compare --json`` object."""
        table = [
            {
                "case": r.case,
                "scenario": r.scenario,
                "metric": r.metric,
                "values": {k: _num(v) for k, v in r.values.items()},
                "change_pct": {k: _num(v) for k, v in r.change_pct.items()},
            }
            for r in self.table
        ]
        for row in table:
            row["winner"] = winner(
                {k: (v if v is not None else math.nan) for k, v in row["values"].items()}
            )
        return {
            "axis": self.axis,
            "elevations": self.elevations,
            "simulations": table,
            "discrete_stable": [{"case": c, "stable": dict(v)} for c, v in self.discrete_stable],
        }

    def table_rows(self) -> tuple[list[str], list[list[str]]]:
        """The simulation table: ``value (±x %)`` per design."""
        header = ["case", "scenario", "metric"] + list(self.names) + ["winner"]
        rows = []
        for r in self.table:
            cells = []
            for n in self.names:
                v, p = r.values.get(n, math.nan), r.change_pct.get(n, math.nan)
                cells.append(
                    f"{v:.4g}"
                    + ("" if n == self.reference or not math.isfinite(p) else f" ({p:+.1f} %)")
                )
            rows.append([r.case, r.scenario, r.metric] + cells + [winner(dict(r.values))])
        for case, st in self.discrete_stable:
            ok = [n for n in self.names if st.get(n)]
            rows.append(
                [case, "Ts = 0.02 s", "discrete closed loop stable"]
                + ["yes" if st.get(n) else "NO" for n in self.names]
                + [" = ".join(ok) if len(ok) < len(self.names) else "all"]
            )
        return header, rows

    def report_sections(self, folder: Path) -> list[tuple[str, list]]:
        """Report sections; the figures (one per elevation) are written into ``folder``."""
        from .plots import comparison_figure

        figs = []
        for case in dict.fromkeys(r.case for r in self.simulations):
            runs = [r for r in self.simulations if r.case == case]
            fig = comparison_figure(runs, title=f"GBT {case} elevation (surrogate)")
            fname = f"sim_{case.replace(' ', '_')}.png"
            save_figure(fig, Path(folder) / fname)
            figs.append(
                (
                    "fig",
                    fname,
                    f"{case}: step, track-joint torque and wind torque "
                    "responses (style of Figs 3.13-3.15).",
                )
            )
        th, tr = self.table_rows()
        elevations = ", ".join(f"{e:g}" for e in self.elevations)
        return [
            (
                self.title,
                [
                    (
                        "p",
                        f"Discrete time, Ts = 0.02 s, full two-input surrogate of the "
                        f"{self.axis} axis at {elevations} deg elevation; wind seed {self.seed}.",
                    ),
                    ("table", th, tr),
                ],
            ),
            ("Figures", figs),
        ]


@dataclass(frozen=True)
class GbtSimulations:
    """The compare add-on: step, track-joint and wind simulations on the GBT surrogate.

    Parameters
    ----------
    elevations : sequence of float
        Degrees; default 5, 30, 60, 90.
    """

    elevations: tuple[float, ...] = ELEVATIONS

    def applies(self, problem: Problem) -> bool:
        """True for a GBT position-loop problem (name ``gbt_az…`` or ``gbt_el…``)."""
        return _AXIS.match(problem.name) is not None

    def run(
        self,
        problem: Problem,
        designs: Sequence[Design],
        names: Sequence[str],
        reference: str,
        *,
        seed: int = 0,
    ) -> SimulationComparison:
        """Simulate every design at every elevation (module docstring).

        Parameters
        ----------
        problem : Problem
            A GBT problem (``gbt_az…``/``gbt_el…``).
        designs : sequence of Design
        names : sequence of str
            Unique display names of ``designs``.
        reference : str
            The name the % changes are taken against.
        seed : int
            Seed of the wind noise (same wind for every design and elevation).
        """
        axis = problem_axis(problem)
        sims = tuple(sim.from_design(d, n) for d, n in zip(designs, names, strict=True))
        results: list[sim.SimResult] = []
        stable = []
        elevations = list(self.elevations)
        for el in progress(elevations, total=len(elevations), desc="simulate"):
            plant = model.position_loop(axis, float(el))
            results += sim.simulate_all(plant, sims, seed=seed, case=_case(axis, el))
            stable.append(
                (
                    _case(axis, el),
                    {n: sim.discrete_stable(plant, d) for d, n in zip(sims, names, strict=True)},
                )
            )
        rows = tuple(
            r
            for r in sim.comparison_table(results, reference)
            if r.metric in METRICS.get(r.scenario, ())
        )
        order = {
            (s, m): i for i, (s, m) in enumerate((s, m) for s, ms in METRICS.items() for m in ms)
        }
        rows = tuple(sorted(rows, key=lambda r: (_case_key(r.case), order[(r.scenario, r.metric)])))
        return SimulationComparison(
            axis, tuple(results), rows, tuple(names), reference, int(seed), tuple(stable)
        )
