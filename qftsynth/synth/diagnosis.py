"""Closest-point diagnosis: which spec binds, where, by how much, and what would fix it.

A diagnosis describes the best point a (local) search reached; it proves nothing about
feasibility — proofs come from :mod:`qftsynth.synth.proof`.

When the phase-1 problem (minimise the slack of every row, docs/synthesis.md (S6)) cannot
reach zero, its best point says *how close* the structure gets on the design
set.  At that point every spec's worst excess is known; relaxing each violated spec by its
own excess makes that very point feasible on the design set — a sufficient relaxation (a
smaller one may exist: phase 1 is a local method).  The binding spec is the one with the
largest excess.  Finally one extra zero and pole (the generic rational one order higher) is
tried on the same design set, which says whether more controller order would help.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..structures import Structure
from .formulation import evaluate_controller

__all__ = ["Diagnosis", "SpecExcess", "diagnose", "diagnosis_text", "not_found_text"]


@dataclass(frozen=True)
class SpecExcess:
    """Worst excess of one spec at the best point phase 1 reached."""

    name: str
    kind: str
    excess_db: float
    at_omega: float
    at_plant: str

    def to_json(self) -> dict:
        return {
            "name": self.name,
            "kind": self.kind,
            "excess_db": self.excess_db,
            "at_omega": self.at_omega,
            "at_plant": self.at_plant,
        }


@dataclass(frozen=True)
class Diagnosis:
    """Why no design was found (JSON via :meth:`to_json`)."""

    binding: SpecExcess
    specs: tuple[SpecExcess, ...]
    smallest_excess_db: float
    relax: tuple[tuple[str, float], ...]
    best_parameters: dict
    higher_order: str
    backend: str
    unstable_plants: int = 0

    def to_json(self) -> dict:
        return {
            "unstable_design_plants": self.unstable_plants,
            "binding_spec": self.binding.to_json(),
            "smallest_excess_db": self.smallest_excess_db,
            "specs": [s.to_json() for s in self.specs],
            "relax_db": {n: v for n, v in self.relax},
            "best_parameters": self.best_parameters,
            "higher_order": self.higher_order,
            "backend": self.backend,
        }


def _spec_label(problem, j: int) -> str:
    from .rows import spec_label

    return spec_label(problem, j)


def _spec_kind(problem, j: int) -> str:
    return problem.specs[j].kind if j < len(problem.specs) else "disk_robust_stability"


def diagnose(
    problem,
    ds,
    stage,
    *,
    margin_db: float,
    backend: str,
    try_order: bool = True,
    budget: float = 8.0,
) -> Diagnosis:
    """Diagnosis from the best (phase-1) point of the controller stage."""
    from .rows import make_row_builder

    st = problem.controller
    rows_fn = make_row_builder(problem, ds, margin_db=0.0)
    num, den = st.coefficients(stage.values)
    ev = evaluate_controller(rows_fn, num, den, ds.omega)
    rows, ex = ev.rows, ev.excess
    per = []
    for j in np.unique(rows.spec):
        m = np.flatnonzero(rows.spec == j)
        k = m[int(np.argmax(ex[m]))]
        plant = int(rows.plant[k])
        label = _plant_label(problem, ds, plant)
        per.append(
            SpecExcess(
                _spec_label(problem, int(j)),
                _spec_kind(problem, int(j)),
                float(ex[k]),
                float(ds.omega[rows.freq[k]]),
                label,
            )
        )
    per.sort(key=lambda e: -e.excess_db)
    binding = per[0]
    relax = tuple((e.name, round(e.excess_db + margin_db, 4)) for e in per if e.excess_db > 0)
    higher = _try_higher_order(problem, ds, budget) if try_order else "not tried"
    unstable = int(ds.oracle.unstable(num, den).size)
    return Diagnosis(
        binding,
        tuple(per),
        binding.excess_db,
        relax,
        {k: float(v) for k, v in sorted(stage.values.items())},
        higher,
        backend,
        unstable,
    )


def _plant_label(problem, ds, i: int) -> str:
    n0 = problem.plant.size
    if i < n0:
        return problem.plant.labels[i]
    return ds.sample.labels[ds.extra[i - n0]]


def _try_higher_order(problem, ds, budget: float) -> str:
    """Phase 1 with the generic rational one zero and one pole richer than the structure."""
    from .convex import ScpSettings, scp
    from .rows import make_row_builder
    from .starts import heuristic_starts

    st = problem.controller
    nd, dd = st.degrees()
    num0, den0 = st.coefficients(st.representative())
    integ = int(np.sum(np.cumprod(den0[::-1] == 0)))
    try:
        gen = Structure.generic(min(nd + 1, dd + 1), dd + 1, integrators=integ)
    except Exception as err:  # noqa: BLE001 - a hint only
        return f"not tried ({err})"
    rows_fn = make_row_builder(problem, ds, margin_db=0.0)
    t0 = time.monotonic()
    starts = heuristic_starts(
        gen,
        gen.free_parameters,
        gen.representative(),
        ds.omega,
        rows_fn,
        ds.oracle,
        seed=0,
        n_random=30,
        keep=2,
    )
    best = np.inf
    for x0 in starts:
        left = budget - (time.monotonic() - t0)
        if left <= 0:
            break
        res = scp(
            gen,
            gen.free_parameters,
            x0,
            ds.omega,
            rows_fn,
            lambda n, d: 0.0,
            ds.oracle,
            ScpSettings(time_limit=left, max_iter=40),
        )
        best = min(best, res.max_excess_db)
        if res.feasible:
            return (
                f"the generic rational with one more zero and pole "
                f"({gen.expression.text}) meets every spec on the design set "
                "(not certified): more controller order helps"
            )
    return (
        f"one more zero and pole ({gen.expression.text}) still leaves "
        f"{best:.3g} dB of excess on the design set from the starts tried (a local "
        "search: no proof that more order cannot help)"
    )


def diagnosis_text(d) -> str:
    """Human-readable lines of a :class:`Diagnosis` or an infeasibility proof."""
    from .proof import InfeasibilityProof

    if isinstance(d, InfeasibilityProof):
        return "\n".join(
            [
                f"  proof: {d.statement()}",
                f"    specs: {', '.join(d.specs)}",
                f"    plants ({len(d.plants)}): {'; '.join(d.plant_labels[:6])}"
                + ("; ..." if len(d.plants) > 6 else ""),
                f"    best controller value found, C(jω) = {d.best_value.real:.4g}"
                f"{d.best_value.imag:+.4g}j, misses by {d.least_excess_db:.3g} dB: relaxing the "
                f"specs at ω = {d.omega:.4g} rad/s by that much makes it meet them",
                "    re-check: qftsynth.synth.proof.verify_proof(problem, proof) evaluates a "
                "dense grid of C(jω) (proof: this InfeasibilityProof, or the JSON of the "
                "proof.json that --out writes)",
            ]
        )
    if not isinstance(d, Diagnosis):
        return str(d)
    b = d.binding
    lines = [
        f"  binding spec: {b.name} ({b.kind}) at ω = {b.at_omega:.4g} rad/s, plant "
        f"{b.at_plant}: smallest excess reached {b.excess_db:.3f} dB"
    ]
    for e in d.specs:
        lines.append(f"    {e.name}: {e.excess_db:+.3f} dB at ω = {e.at_omega:.4g} rad/s")
    if d.relax:
        lines.append(
            "  relaxing "
            + ", ".join(f"{n} by {v:.3g} dB" for n, v in d.relax)
            + " makes the best point found feasible on the design set"
        )
    if d.unstable_plants:
        lines.append(f"  the best point found leaves {d.unstable_plants} design plants unstable")
    lines.append(f"  controller order: {d.higher_order}")
    return "\n".join(lines)


def not_found_heading(err) -> str:
    """What a not-found verdict establishes, for its heading: a proof for the stated structure
    (the branch and bound excluded its whole box, or no value of its only gain stabilises) is
    said as such — it is not a proof that the specs are infeasible."""
    r = err.report
    lb = r.lower_bound or {}
    if lb.get("excludes_structure"):
        return (
            "proved for this structure: no controller of it meets the magnitude specs; the "
            "specs themselves are not proved infeasible"
        )
    if "stabilising set" in (r.stopped_by or ""):
        return (
            "proved for this structure: no value of its gain stabilises the family; the "
            "specs themselves are not proved infeasible"
        )
    return "infeasibility not proved"


def not_found_text(err) -> str:
    """Human-readable lines of a :class:`~qftsynth.errors.NotFoundError`."""
    r = err.report

    def count(n: int | None, what: str) -> str:
        n = n or 0
        return f"{n} {what}" + ("" if n == 1 else "s")

    stopped = r.stopped_by if r.stopped_by is not None else "?"
    lines = [
        f"  reason: {err.reason}",
        f"  stopped by {stopped} after {r.elapsed_s or 0:.1f} s "
        f"({count(r.attempts, 'attempt')}, {count(r.rounds, 'exchange round')}, "
        f"{count(r.checks, 'check')})",
    ]
    for t in err.tried:
        lines.append(f"  tried: {t}")
    if r.diagnosis:
        lines.append(f"  closest point: {err.diagnosis}")
    closest = r.closest
    if closest:
        b = closest["binding_spec"]
        if b["excess_db"] > 0:
            # a margin's rows keep L out of disks around the critical point: their excess is
            # how far inside a disk, in dB of |L − c|/r, not a margin in its own unit
            rows = (
                " in its rows (L inside the margin cross's disks)"
                if b.get("kind") in ("gain_margin", "phase_margin")
                else ""
            )
            lines.append(
                f"  closest point on the design set: {b['name']} exceeded by "
                f"{b['excess_db']:.3g} dB{rows} at ω = {b['at_omega']:.4g} rad/s "
                f"(plant {b['at_plant']})"
            )
        else:
            # magnitudes met: what failed is stability or the dense check, not a spec
            free_f = (
                " (tracking as the spread condition, the prefilter left free)" if r.two_dof else ""
            )
            lines.append(
                "  the closest point meets every spec on the design set"
                f"{free_f} ({closest.get('unstable_design_plants', 0)} design plants "
                "unstable); it failed as said above"
            )
    return "\n".join(lines)
