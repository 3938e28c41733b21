"""Cascade synthesis: the inner loop, then the outer loop on its equivalent plant; and when
the outer loop fails on that inner design, inner designs with more room for the outer loop.

The procedure (docs/howto/cascade.md):

1. **inner first** — the inner loop on its own specs and objective, then the outer loop on the
   equivalent plant of that inner design (the textbook order).
2. **room for the outer loop** — if the outer loop is not found (or proved impossible) on that
   equivalent plant, the outer loop is designed on the equivalent plant of an *ideal* inner
   loop (``C2 → ∞``, ``P_eq = P1/H2``): its crossover ``ω_c`` (the highest gain crossover over
   the design plants) and its HF gain are what the outer loop needs.  The inner loop is then
   re-designed with one more spec, ``|S2| ≤ ε`` on ``[0, ROOM_BAND·ω_c]`` — the inner loop
   follows its reference to within ``ε`` over the outer loop's band, so the equivalent plant's
   template there is that of ``P1/H2`` to within ``ε`` — for a decreasing sequence of ``ε``
   (ROOM_LEVELS_DB: the gain error ``ε`` costs the outer loop at most that many dB), each
   followed by the outer loop on its equivalent plant.  The first inner design whose outer
   loop's HF gain is within ROOM_TOLERANCE_DB of the ideal one ends the sequence; otherwise
   the certified pair with the lowest outer HF gain is kept.

Every pair is certified by :func:`qftsynth.cascade.check.check_cascade`'s checks on the
*file's* inner specs (the added spec is a means of synthesis, not a requirement).  Verdicts
keep their meaning for the whole cascade:

* **feasible** — both loops certified and the two-loop system stable at every sampled plant
  (:func:`qftsynth.cascade.check.check_cascade`);
* **infeasible** — only when the *inner* loop is proved infeasible: its specs bind the inner
  loop alone, so no cascade meets them;
* **not found** — anything else.  An outer loop proved infeasible (or its structure excluded by
  the branch and bound) on the equivalent plant of one inner design is *not* a proof for the
  cascade (another inner controller gives another equivalent plant): it is reported as not
  found, every such proof stated as holding *given that inner design*.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..check import check_design, checker_sample
from ..design import Design
from ..errors import InfeasibleError, InputError, NotFoundError, NotFoundReport, SolverError
from ..parallel import SERIAL, Executor
from ..problem import Problem
from ..status import Status
from ..synth.driver import SynthesisResult, run_synthesis
from .check import CascadeCertificate, CascadeDesign, cascade_certificate
from .problem import CascadeProblem

__all__ = [
    "CascadeResult",
    "synthesize_cascade",
    "ROOM_LEVELS_DB",
    "ROOM_TOLERANCE_DB",
    "ROOM_BAND",
]

#: the inner re-designs' gain errors, as what they may cost the outer loop: ε = 1 − 10^(−δ/20)
ROOM_LEVELS_DB = (1.0, 0.3, 0.1, 0.03)
#: the sequence ends at the first outer HF gain within this of the ideal inner loop's; among
#: the pairs found, those within it of the lowest outer HF gain compete on the inner HF gain
ROOM_TOLERANCE_DB = 0.1
#: the added inner spec holds on [0, ROOM_BAND·ω_c], ω_c the ideal outer loop's crossover
ROOM_BAND = 2.0


@dataclass(frozen=True)
class CascadeResult:
    """A certified cascade: both loops' synthesis results and the cascade certificate.

    ``inner_problem`` is the inner problem the inner design was synthesised on: the file's,
    or the file's with the spec that gave the outer loop room (``procedure`` says which); the
    certificate's inner part is on the file's inner specs either way.  ``procedure`` lists
    every step tried, in order, as JSON-ready dicts.

    Parameters
    ----------
    design : CascadeDesign
        The certified cascade design.
    certificate : CascadeCertificate
        Its certificate.
    inner, outer : SynthesisResult
        The two loops' synthesis results.
    outer_problem : Problem
        The outer problem on the inner design's equivalent plant.
    elapsed : float
        Wall-clock seconds of the whole procedure.
    inner_problem : Problem, optional
        See above.
    procedure : tuple of dict
        See above.
    inner_room : dict, optional
        The spec added to the inner problem for the chosen inner design (None: the file's).
    """

    design: CascadeDesign
    certificate: CascadeCertificate
    inner: SynthesisResult
    outer: SynthesisResult
    outer_problem: Problem
    elapsed: float
    inner_problem: Problem | None = None
    procedure: tuple[dict, ...] = field(default=())
    #: the spec added to the inner problem for the chosen inner design (None: the file's)
    inner_room: dict | None = None


class _OutOfTime(Exception):
    pass


def synthesize_cascade(
    problem: CascadeProblem,
    *,
    backend: str | None = None,
    seed: int | None = None,
    time_limit: float | None = None,
    executor: Executor = SERIAL,
) -> CascadeResult:
    """Design the inner loop, then the outer loop on its equivalent plant; certify the whole.

    When the outer loop fails on the equivalent plant of the inner design of the inner loop's
    own objective, the inner loop is re-designed with more room for the outer loop (module
    docstring) and the outer loop designed again on each.

    Parameters
    ----------
    problem : CascadeProblem
    backend, seed, executor
        As :func:`qftsynth.synth.run_synthesis`, for every loop synthesis.
    time_limit : float, optional
        Wall-clock budget of *each* loop (default: each loop's ``[solver] time_limit``); the
        whole procedure stops within the sum of the two loops' budgets.

    Returns
    -------
    CascadeResult
        The certified cascade design, its certificate and each loop's synthesis result.

    Raises
    ------
    InfeasibleError
        The inner loop is proved infeasible on its own specs (its proof).
    NotFoundError
        The inner loop not found, or no inner design tried let the outer loop be found; every
        outer proof in the message is stated as holding given its inner design.
    """
    t0 = time.perf_counter()
    limit_in = time_limit if time_limit is not None else problem.inner.solver.time_limit
    limit_out = time_limit if time_limit is not None else problem.outer_preview.solver.time_limit
    deadline = t0 + limit_in + limit_out

    def run(p: Problem, limit: float) -> SynthesisResult:
        left = deadline - time.perf_counter()
        if left < 1.0:
            raise _OutOfTime
        return run_synthesis(
            p, backend=backend, seed=seed, time_limit=min(limit, left), executor=executor
        )

    steps: list[dict] = []
    # 1. the inner loop on its own objective (its proof of infeasibility is the cascade's)
    try:
        inner = run(problem.inner, limit_in)
    except InfeasibleError as err:
        raise InfeasibleError(f"inner loop: {err}", err.diagnosis) from None
    except SolverError as err:
        raise _located(err, "inner loop") from None
    steps.append(_inner_step("inner loop on its own specs", None, inner))
    try:
        found = _outer_on(problem, inner, problem.inner, run, limit_out, steps)
    except _OutOfTime:
        raise _not_found(
            problem,
            steps,
            t0,
            "the time limit was reached before the outer loop could be designed",
            "the time limit",
        ) from None
    if found is not None:
        found = _certify(problem, found, steps)
        if found is not None:
            return _result(found, steps, t0)

    # 2. the outer loop on an ideal inner loop: what it needs from the inner one
    ideal_problem = problem.ideal_outer_problem()
    hf_ideal = None
    try:
        ideal = run(ideal_problem, limit_out)
    except _OutOfTime:
        raise _not_found(
            problem,
            steps,
            t0,
            "not found on the inner design of the inner "
            "loop's own objective, and the time limit left no room for another",
            "the time limit",
        ) from None
    except InfeasibleError as err:
        steps.append(
            {
                "step": "outer loop on the ideal inner loop (P_eq = P1/H2)",
                "outcome": "proved infeasible",
                "detail": f"{err} (a proof for P1/H2 only, not for the cascade)",
            }
        )
        raise _not_found(
            problem,
            steps,
            t0,
            "not found on the inner design of the inner "
            "loop's own objective, and proved infeasible even on the ideal inner "
            "loop's equivalent plant P1/H2 (a proof for that plant only), so no "
            "inner design closer to the ideal was tried",
            "the outer proof on the ideal inner loop",
        ) from None
    except SolverError as err:
        omega_c = _fallback_band(ideal_problem)
        steps.append(
            {
                "step": "outer loop on the ideal inner loop (P_eq = P1/H2)",
                "outcome": "not found",
                "detail": getattr(err, "reason", str(err)),
                "crossover_rad_s": omega_c,
                "crossover_from": "highest finite spec band edge / design frequency",
            }
        )
    else:
        hf_ideal = ideal.hf_gain_db
        omega_c = _outer_crossover(ideal_problem, ideal.design)
        steps.append(
            {
                "step": "outer loop on the ideal inner loop (P_eq = P1/H2)",
                "outcome": "certified",
                "outer_hf_gain_db": hf_ideal,
                "crossover_rad_s": omega_c,
                "elapsed_s": ideal.elapsed,
            }
        )

    # 3. inner designs of decreasing gain error over the outer loop's band
    # within the inner loop's frequency range, so that its design and check grids see it
    band_hi = min(
        max(ROOM_BAND * omega_c, min(problem.inner.design_frequencies)),
        problem.inner.check.omega_max,
    )
    found_pairs: list[_Pair] = []
    for level in ROOM_LEVELS_DB:
        eps = 1.0 - 10.0 ** (-level / 20.0)
        spec = {
            "kind": "output_disturbance",
            "bound": eps,
            "band": [0.0, band_hi],
            "name": f"cascade room: |S2| <= {eps:.4g} on [0, {band_hi:.4g}] rad/s",
        }
        label = (
            f"inner loop with |S2| <= {eps:.4g} on [0, {band_hi:.4g}] rad/s (outer gain "
            f"cost <= {level:g} dB)"
        )
        try:
            inner_problem = problem.inner_problem_with([spec])
            inner_k = run(inner_problem, limit_in)
        except _OutOfTime:
            steps.append({"step": label, "outcome": "time limit reached"})
            break
        except (SolverError, InputError) as err:
            # a smaller ε on the same band is harder still: the sequence ends here
            outcome = (
                "infeasible (with the added spec)"
                if isinstance(err, InfeasibleError)
                else "not stated"
                if isinstance(err, InputError)
                else "not found"
            )
            steps.append(
                {"step": label, "outcome": outcome, "detail": getattr(err, "reason", str(err))}
            )
            break
        steps.append(_inner_step(label, spec, inner_k))
        try:
            pair = _outer_on(problem, inner_k, inner_problem, run, limit_out, steps)
        except _OutOfTime:
            break
        if pair is not None:
            pair = replace(pair, room=spec)
            found_pairs.append(pair)
            if hf_ideal is not None and pair.outer.hf_gain_db <= hf_ideal + ROOM_TOLERANCE_DB:
                break
    if not found_pairs:
        raise _not_found(
            problem,
            steps,
            t0,
            "not found on the equivalent plant of any inner "
            "design tried (the inner loop's own, then inner designs of decreasing "
            "gain error over the outer loop's band)",
            "the sequence of inner designs"
            + (" (time limit)" if time.perf_counter() > deadline - 1.0 else ""),
        )
    best_outer = min(p.outer.hf_gain_db for p in found_pairs)

    def preference(p: _Pair) -> tuple:
        near = p.outer.hf_gain_db <= best_outer + ROOM_TOLERANCE_DB
        return (0, p.inner.hf_gain_db) if near else (1, p.outer.hf_gain_db)

    for pair in sorted(found_pairs, key=preference):
        pick = _certify(problem, pair, steps)
        if pick is not None:
            steps.append(
                {
                    "step": "choice",
                    "outcome": (
                        f"the pair of inner HF gain {pick.inner.hf_gain_db:.2f} dB and outer HF "
                        f"gain {pick.outer.hf_gain_db:.2f} dB (preferred: the lowest inner HF gain "
                        f"among the pairs within {ROOM_TOLERANCE_DB:g} dB of the lowest outer HF "
                        "gain found, "
                        "then the lowest outer HF gain)"
                    ),
                }
            )
            return _result(pick, steps, t0)
    raise _not_found(
        problem,
        steps,
        t0,
        "found on the equivalent plants of some inner designs, "
        "but no such pair passed the two-loop check",
        "the two-loop check",
    )


@dataclass(frozen=True)
class _Pair:
    inner: SynthesisResult
    outer: SynthesisResult
    inner_problem: Problem
    outer_problem: Problem
    certificate: CascadeCertificate | None
    design: CascadeDesign
    room: dict | None = None
    label: str = ""


def _result(pair: _Pair, steps: list[dict], t0: float) -> CascadeResult:
    assert pair.certificate is not None
    return CascadeResult(
        design=replace(pair.design, status=Status.FEASIBLE),
        certificate=pair.certificate,
        inner=pair.inner,
        outer=pair.outer,
        outer_problem=pair.outer_problem,
        elapsed=time.perf_counter() - t0,
        inner_problem=pair.inner_problem,
        procedure=tuple(steps),
        inner_room=pair.room,
    )


def _inner_step(label: str, spec: dict | None, res: SynthesisResult) -> dict:
    return {
        "step": label,
        "outcome": "certified",
        "inner_hf_gain_db": res.hf_gain_db,
        "inner_controller": res.design.controller.to_json(),
        "elapsed_s": res.elapsed,
        **({"added_spec": spec} if spec else {}),
    }


def _outer_on(
    problem: CascadeProblem,
    inner: SynthesisResult,
    inner_problem: Problem,
    run,
    limit_out: float,
    steps: list[dict],
) -> _Pair | None:
    """The outer loop on the equivalent plant of ``inner``'s design (a pair not yet
    certified as a cascade, :func:`_certify`); None, with the reason in ``steps``, when the
    outer loop is not found."""
    c2 = inner.design.controller
    label = f"outer loop given inner design {len([s for s in steps if 'inner_controller' in s])}"
    outer_problem = problem.outer_problem(c2.num, c2.den)
    try:
        outer = run(outer_problem, limit_out)
    except _OutOfTime:
        steps.append({"step": label, "outcome": "time limit reached"})
        raise
    except InfeasibleError as err:
        steps.append(
            {
                "step": label,
                "outcome": "proved infeasible given this inner design",
                "detail": f"{err} (a proof for this equivalent plant only: another "
                "inner design gives another one)",
            }
        )
        return None
    except NotFoundError as err:
        lb = err.report.lower_bound or {}
        outcome = (
            "structure excluded given this inner design"
            if lb.get("excludes_structure")
            else "not found"
        )
        detail = err.reason
        if lb.get("excludes_structure"):
            detail += (
                "; the branch and bound excluded the outer structure's whole box on "
                "this inner design's equivalent plant: proved for this structure "
                "*given this inner design* only, not for the cascade"
            )
        steps.append(
            {
                "step": label,
                "outcome": outcome,
                "detail": detail,
                "elapsed_s": err.report.elapsed_s,
            }
        )
        return None
    except SolverError as err:
        steps.append({"step": label, "outcome": "not found", "detail": str(err)})
        return None
    steps.append(
        {
            "step": label,
            "outcome": "certified (this loop)",
            "outer_hf_gain_db": outer.hf_gain_db,
            "outer_controller": outer.design.controller.to_json(),
            "elapsed_s": outer.elapsed,
        }
    )
    design = CascadeDesign(problem=problem.name, inner=inner.design, outer=outer.design)
    return _Pair(inner, outer, inner_problem, outer_problem, None, design, label=label)


def _certify(problem: CascadeProblem, pair: _Pair, steps: list[dict]) -> _Pair | None:
    """The cascade certificate of a pair whose loops were each certified: the inner design
    re-checked on the file's inner specs (an added spec is a means, not a requirement), the
    outer certificate on the checker sample, and the two-loop system; None (the reason in
    ``steps``) when it fails."""
    inner_cert = pair.inner.certificate
    if pair.inner_problem is not problem.inner:
        inner_cert = check_design(problem.inner, pair.inner.design)
    # the loops' certificates are the checker's own; the outer one is on the checker sample
    cert = cascade_certificate(
        problem,
        pair.design,
        inner_cert,
        pair.outer.certificate,
        pair.outer_problem,
        checker_sample(pair.outer_problem),
    )
    if not cert.passed:
        steps.append(
            {
                "step": f"cascade certificate of the pair ({pair.label})",
                "outcome": "failed",
                "detail": cert.system.note
                or (
                    "inner certificate failed on the file's inner specs"
                    if not cert.inner.passed
                    else f"{cert.system.unstable_plants} sampled two-loop systems unstable"
                ),
            }
        )
        return None
    steps.append(
        {
            "step": f"cascade certificate of the pair ({pair.label})",
            "outcome": "pass (both loops and the two-loop system)",
        }
    )
    return replace(pair, certificate=cert)


def _not_found(
    problem: CascadeProblem, steps: list[dict], t0: float, why: str, stopped_by: str
) -> NotFoundError:
    tried = [
        f"{s['step']}: {s['outcome']}" + (f" ({s['detail']})" if s.get("detail") else "")
        for s in steps
    ]
    inner_designs = sum(1 for s in steps if "inner_controller" in s)
    return NotFoundError(
        f"outer loop: {why}; {inner_designs} inner design(s) tried, and an outer proof holds "
        "only given its inner design, so the cascade is not proved infeasible",
        reason=f"outer loop: {why} ({inner_designs} inner design(s) tried; any outer proof "
        "holds given its inner design only)",
        tried=tried,
        report=NotFoundReport(
            stopped_by=stopped_by,
            attempts=sum(1 for s in steps if s["step"].startswith("outer loop")),
            elapsed_s=time.perf_counter() - t0,
            extra={"loop": "outer", "procedure": steps},
        ),
    )


def _outer_crossover(outer: Problem, design: Design) -> float:
    """The highest gain crossover (|L| = 1, L = P·C·H) over the design plants of ``outer``,
    on a dense grid of its check range; the lowest design frequency if |L| < 1 throughout."""
    w = np.logspace(math.log10(outer.check.omega_min), math.log10(outer.check.omega_max), 800)
    c = design.controller
    s = 1j * w
    loop = outer.plant.response(w) * (np.polyval(c.num, s) / np.polyval(c.den, s))
    if outer.sensor is not None:
        loop = loop * outer.sensor.frequency_response(w)
    above = np.abs(loop) >= 1.0
    crossings = [w[np.flatnonzero(row)[-1]] for row in above if row.any()]
    return float(max(crossings)) if crossings else float(min(outer.design_frequencies))


def _fallback_band(outer: Problem) -> float:
    """The outer loop's band when no ideal outer design is known: the highest finite band
    edge of its specs, else its highest design frequency."""
    edges = [
        band[1]
        for band in (getattr(sp, "band", None) for sp in outer.specs)
        if band is not None and math.isfinite(band[1])
    ]
    return float(max(edges)) if edges else float(max(outer.design_frequencies))


def _located(err: SolverError, loop: str) -> SolverError:
    if isinstance(err, NotFoundError):
        return NotFoundError(
            f"{loop}: {err}",
            reason=f"{loop}: {err.reason}",
            tried=[f"{loop}: {t}" for t in err.tried],
            best=err.best,
            report=err.report.with_extra(loop=loop.split()[0]),
            diagnosis=err.diagnosis,
        )
    return SolverError(f"{loop}: {err}", tried=err.tried, best=err.best)
