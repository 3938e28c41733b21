"""The built-in controller-stage backends, as objects of the :class:`~.stages.Backend` protocol.

A synthesis names its backend (``[solver] backend`` or ``synthesize(backend=...)``): ``convex``
(cone steps of a sequential convex program on clarabel), ``cvxpy`` (the same steps posed with
cvxpy), ``nlp`` (IPOPT multi-start through casadi) or ``auto`` (convex, polished by the NLP when
the structure is not affine in its coefficients), or passes an object of its own.
:func:`stage_backend` turns a name into one of the classes here, so the exchange calls every
backend — built-in or not — the same way.

References
----------
.. [1] S. Boyd and L. Vandenberghe, *Convex Optimization*, Cambridge University Press, 2004
   (second-order cone programs; the cone steps).
.. [2] A. Wächter and L. T. Biegler, "On the implementation of an interior-point filter
   line-search algorithm for large-scale nonlinear programming", *Mathematical Programming*
   106(1), 25–57, 2006 (IPOPT, the NLP backend).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING

from ..errors import SolverError
from ..parallel import SERIAL, Executor
from ..parsing import BACKENDS
from ._structures import controller_structure
from .stages import Backend, StageResult, better, convex_stage

if TYPE_CHECKING:
    from ..problem import Problem
    from .cvxpy_backend import CvxpyStep
    from .designset import DesignSet
    from .exchange import ExchangeState

__all__ = ["ConvexBackend", "NlpBackend", "polishes", "stage_backend"]


def polishes(backend: str | Backend, problem: Problem) -> bool:
    """Whether ``backend`` polishes the convex stage with the NLP.

    Parameters
    ----------
    backend : str or Backend
        The backend of the run; only ``"auto"`` polishes.
    problem : Problem
        Its controller structure decides: the cone steps move only the parameters the
        coefficients are affine in; the others (poles and zeros of a product form) sit on a
        grid, and IPOPT moves all of them.

    Returns
    -------
    bool
    """
    split = controller_structure(problem).affine_split()
    return backend == "auto" and (split is None or bool(split[1]))


@dataclass(frozen=True)
class NlpBackend:
    """The NLP controller stage: IPOPT multi-start (:func:`~.nlp.nlp_stage`).

    Parameters
    ----------
    convex_start : bool
        Whether the multi-start includes a convex stage's result among its starts.
    """

    convex_start: bool = True
    name: str = "nlp"

    def __call__(
        self,
        problem: Problem,
        ds: DesignSet,
        rows_fn,
        merit,
        *,
        seed: int,
        warm: dict | None,
        deadline: float,
        state: ExchangeState,
    ) -> StageResult:
        from . import nlp  # casadi is imported by the runs that use it

        return nlp.nlp_stage(
            problem,
            ds,
            rows_fn,
            merit,
            seed=seed,
            warm=warm,
            deadline=deadline,
            state=state,
            convex_start=self.convex_start,
        )


@dataclass(frozen=True)
class ConvexBackend:
    """The convex controller stage (:func:`~.stages.convex_stage`), optionally polished.

    Parameters
    ----------
    name : str
        ``"convex"``, ``"cvxpy"`` or ``"auto"``: recorded in the design.
    polish : bool
        Polish each stage's point with the NLP backend and keep the better of the two
        (:func:`polishes`); a warm start that lost feasibility is then repaired by the NLP from
        where it stands before the convex stage restarts from the outer grid.
    executor : Executor
        Workers for the convex stage's starts.
    cone : CvxpyStep or None
        How the cone steps are solved: None for the direct clarabel path, the cvxpy model
        for ``cvxpy``.
    """

    name: str = "convex"
    polish: bool = False
    executor: Executor = SERIAL
    cone: CvxpyStep | None = None

    def __call__(
        self,
        problem: Problem,
        ds: DesignSet,
        rows_fn,
        merit,
        *,
        seed: int,
        warm: dict | None,
        deadline: float,
        state: ExchangeState,
    ) -> StageResult:
        run = partial(
            convex_stage,
            problem,
            ds,
            rows_fn,
            merit,
            seed=seed,
            deadline=deadline,
            state=state,
            executor=self.executor,
        )
        stage = run(warm=warm, restart=not self.polish, cone=self.cone)
        if not self.polish:
            return stage
        if warm is not None and not stage.feasible:
            # the warm point lost feasibility on the enlarged set: the NLP repairs it from there
            # in a second or two, where a restart re-screens the whole outer grid
            repaired = self._polished(problem, ds, rows_fn, merit, stage, seed, deadline, state)
            if repaired.feasible:
                return repaired
            stage = run(warm=None)
        return self._polished(problem, ds, rows_fn, merit, stage, seed, deadline, state)

    @staticmethod
    def _polished(
        problem: Problem,
        ds: DesignSet,
        rows_fn,
        merit,
        stage: StageResult,
        seed: int,
        deadline: float,
        state: ExchangeState,
    ) -> StageResult:
        """The NLP from ``stage``'s point; the better of the two."""
        from . import nlp

        if stage.values is None:
            return stage
        if time.monotonic() >= deadline:
            # recorded: the stage it cut may have ended elsewhere without a time limit
            state.clock_stopped = True
            return stage
        try:
            polished = nlp.nlp_stage(
                problem,
                ds,
                rows_fn,
                merit,
                seed=seed,
                warm=stage.values,
                deadline=deadline,
                state=state,
                restart=controller_structure(problem).affine_split() is None,
            )
        except SolverError:
            return stage
        return polished if better(polished, stage) else stage


def stage_backend(
    backend: str | Backend,
    problem: Problem,
    *,
    executor: Executor = SERIAL,
    cone: CvxpyStep | None = None,
    nlp_convex_start: bool = True,
) -> Backend:
    """The controller-stage backend a run calls.

    Parameters
    ----------
    backend : str or Backend
        One of the built-in names (:data:`qftsynth.parsing.BACKENDS`), or an object of the
        protocol (returned as it is).
    problem : Problem
        The problem (``auto`` polishes or not by its controller structure).
    executor : Executor
        Workers of the convex stage.
    cone : CvxpyStep or None
        The cvxpy model of the cone steps (``cvxpy`` only).
    nlp_convex_start : bool
        Whether the NLP backend's multi-start includes the convex backend's result.

    Returns
    -------
    Backend
    """
    if not isinstance(backend, str):
        return backend
    if backend == "nlp":
        return NlpBackend(convex_start=nlp_convex_start)
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}")
    return ConvexBackend(
        name=backend, polish=polishes(backend, problem), executor=executor, cone=cone
    )
