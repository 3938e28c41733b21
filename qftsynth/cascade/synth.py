"""Sequential cascade synthesis: the inner loop first, then the outer loop on its equivalent plant.

Verdicts keep their meaning for the whole cascade:

* **feasible** — both loops certified and the two-loop system stable at every sampled plant
  (:func:`qftsynth.cascade.check.check_cascade`);
* **infeasible** — only when the *inner* loop is proved infeasible: its specs bind the inner
  loop alone, so no cascade meets them;
* **not found** — anything else.  An outer loop proved infeasible on the equivalent plant of one
  inner design is *not* a proof for the cascade (another inner controller gives another
  equivalent plant), so it is reported as not found, with the outer proof as the reason.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

from ..check import Certificate
from ..check.checker import checker_sample
from ..errors import InfeasibleError, NotFoundError, SolverError
from ..parallel import SERIAL, Executor
from ..problem import Problem
from ..synth.driver import SynthesisResult, run_synthesis
from .check import CascadeCertificate, CascadeDesign, cascade_certificate
from .problem import CascadeProblem

__all__ = ["CascadeResult", "synthesize_cascade"]


@dataclass(frozen=True)
class CascadeResult:
    """A certified cascade: both loops' synthesis results and the cascade certificate."""

    design: CascadeDesign
    certificate: CascadeCertificate
    inner: SynthesisResult
    outer: SynthesisResult
    outer_problem: Problem
    elapsed: float


def synthesize_cascade(problem: CascadeProblem, *, backend: str | None = None,
                       seed: int | None = None, time_limit: float | None = None,
                       executor: Executor = SERIAL) -> CascadeResult:
    """Design the inner loop, then the outer loop on its equivalent plant; certify the whole.

    Parameters
    ----------
    problem : CascadeProblem
    backend, seed, executor
        As :func:`qftsynth.synth.run_synthesis`, for both loops.
    time_limit : float, optional
        Wall-clock budget of *each* loop (default: each loop's ``[solver] time_limit``).

    Raises
    ------
    InfeasibleError
        The inner loop is proved infeasible (its proof).
    NotFoundError
        Either loop not found, or the outer loop infeasible for the inner design found.
    """
    t0 = time.perf_counter()
    def run(p: Problem) -> SynthesisResult:
        return run_synthesis(p, backend=backend, seed=seed, time_limit=time_limit,
                             executor=executor)

    try:
        inner = run(problem.inner)
    except InfeasibleError as err:
        raise InfeasibleError(f"inner loop: {err}", err.diagnosis) from None
    except SolverError as err:
        raise _located(err, "inner loop") from None
    c2 = inner.design.controller
    outer_problem = problem.outer_problem(c2.num, c2.den)
    try:
        outer = run(outer_problem)
    except InfeasibleError as err:
        raise NotFoundError(
            f"outer loop: infeasible on the equivalent plant of the inner design found "
            f"({err}); another inner design could allow it, so the cascade is not proved "
            "infeasible",
            reason="outer loop proved infeasible for the inner design found",
            tried=[f"inner loop certified in {inner.elapsed:.1f} s",
                   "outer loop on the equivalent plant: proved infeasible"],
            report={"loop": "outer", "stopped_by": "outer proof",
                    "elapsed_s": time.perf_counter() - t0}) from None
    except SolverError as err:
        raise _located(err, "outer loop") from None
    design = CascadeDesign(problem=problem.name, inner=inner.design, outer=outer.design)
    # the loops' certificates are the checker's own; the outer one is on the checker sample
    assert isinstance(inner.certificate, Certificate)
    assert isinstance(outer.certificate, Certificate)
    cert = cascade_certificate(problem, design, inner.certificate, outer.certificate,
                               outer_problem, checker_sample(outer_problem))
    if not cert.passed:
        raise NotFoundError(
            "both loops were certified on their own, but the two-loop check failed: "
            + (cert.system.note or f"{cert.system.unstable_plants} sampled plants unstable"),
            reason="two-loop system check failed", best=None,
            tried=["inner loop certified", "outer loop certified", "two-loop check failed"],
            report={"loop": "system", "system": cert.system.to_json(),
                    "elapsed_s": time.perf_counter() - t0})
    design = replace(design, status="feasible")
    return CascadeResult(design=design, certificate=cert, inner=inner, outer=outer,
                         outer_problem=outer_problem, elapsed=time.perf_counter() - t0)


def _located(err: SolverError, loop: str) -> SolverError:
    if isinstance(err, NotFoundError):
        return NotFoundError(f"{loop}: {err}", reason=f"{loop}: {err.reason}",
                             tried=[f"{loop}: {t}" for t in err.tried], best=err.best,
                             report={**err.report, "loop": loop.split()[0]},
                             diagnosis=err.diagnosis)
    return SolverError(f"{loop}: {err}", tried=err.tried, best=err.best)
