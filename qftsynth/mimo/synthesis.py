"""MIMO synthesis entry point: the joint design, the sequential design, or both in turn.

:func:`synthesize_mimo` is what ``qftsynth mimo synth`` runs.  Its methods:

- ``"joint"``: each channel designed by the SISO engine on its own diagonal element
  (decentralised, the coupling ignored), then all channels polished together on the full
  MIMO maps (:func:`qftsynth.mimo.polish.polish_design`);
- ``"sequential"``: Horowitz's method 2 (:func:`qftsynth.mimo.sequential.synthesize_sequential`),
  its best design polished jointly when no order is certified as it is;
- ``"auto"`` (default): the joint method, then the sequential one with the time it leaves
  (:data:`JOINT_SHARE`).  On the planted benchmark the joint method certifies
  faster and more often (docs/mimo.md); the sequential one is the fallback, and the method
  of choice when a loop order is given.

Whatever the method, only a design :func:`qftsynth.mimo.check.check_mimo` passes is
returned; anything else is *not found* with every method's reason — never *infeasible*.

A problem with tracking specs (``map = "FT"``) is designed in two steps, as a SISO
two-degree-of-freedom problem: the loops by the method chosen, on the problem with each
tracking spec replaced by a sufficient sensitivity bound, then the diagonal prefilter channel
by channel (:mod:`qftsynth.mimo.tracking`); the MIMO checker certifies the whole design on
the original problem.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import InputError, NotFoundError, NotFoundReport
from .members import _bound_on, _grid, _tf_matrix, design_members, unsupported_plant
from .polish import channel_structures, polish_design
from .problem import MimoProblem
from .sequential import (
    FREE,
    MIN_LOOP_BUDGET,
    SHRINK_DB,
    TABLE_POINTS,
    SequentialResult,
    _check_supported,
    _Loop,
    _run_loop,
    _siso_problem,
    _text,
    synthesize_sequential,
)

__all__ = ["synthesize_mimo", "synthesize_joint", "decentralised_start", "METHODS", "JOINT_SHARE"]

METHODS = ("auto", "joint", "sequential")
JOINT_SHARE = 1.0
"""Fraction of the time limit the joint method may use in ``"auto"``; the sequential method
gets what it leaves (the joint method ends early when its program cannot meet the design
set; when it runs out of time, the sequential method would not have had enough either)."""
START_SHARE = 0.4
"""Fraction of the joint method's time its decentralised start may use at most."""


def synthesize_joint(
    problem: MimoProblem, *, time_limit: float = 300.0, seed: int = 0
) -> SequentialResult:
    """Decentralised channels, then the joint MIMO polish; certified by the MIMO checker.

    Parameters
    ----------
    problem : MimoProblem
        With ``[controller] structure`` and ``[frequencies] design``.
    time_limit : float
        Seconds for the start and the polish together.
    seed : int
        Seed of the SISO engine's multi-starts (the decentralised channels).

    Returns
    -------
    SequentialResult
        ``method = "joint"``, ``loops`` empty; only when :func:`check_mimo` passes.

    Raises
    ------
    NotFoundError
        The polish ended without a design the checker passes; ``tried`` lists the
        decentralised channels' notes and every polish round.
    """
    try:
        _check_supported(problem)
    except InputError as err:
        raise err.located(file=str(problem.path) if problem.path else None) from None
    why = unsupported_plant(problem, "joint")
    if why:
        raise NotFoundError(why, reason=why, tried=[why])
    t0 = time.monotonic()
    deadline = t0 + float(time_limit)
    members = design_members(problem)
    start, notes = decentralised_start(
        problem, members, seed=seed, deadline=t0 + START_SHARE * float(time_limit)
    )
    pr = polish_design(problem, start, deadline=deadline, members=members)
    if pr.passed:
        assert pr.design is not None and pr.certificate is not None
        return SequentialResult(
            design=pr.design,
            certificate=pr.certificate,
            loops=(),
            order=tuple(range(problem.size)),
            elapsed=time.monotonic() - t0,
            order_source="joint",
            notes=tuple(notes),
            method="joint",
            polish=pr.rounds,
        )
    reason = f"joint polish of the decentralised channels: {pr.reason}"
    raise NotFoundError(
        "joint synthesis found no certified design; " + reason,
        reason=reason,
        tried=[*notes, *pr.tried()],
        best=pr.design,
        report=NotFoundReport(extra={"polish": list(pr.rounds)}),
    )


def synthesize_mimo(
    problem: MimoProblem,
    *,
    time_limit: float = 300.0,
    seed: int = 0,
    order: tuple[int, ...] | None = None,
    method: str = "auto",
) -> SequentialResult:
    """Design a diagonal MIMO controller by ``method`` (module docstring).

    Parameters
    ----------
    problem : MimoProblem
    time_limit : float
        Seconds for everything (the methods share it).
    seed : int
    order : tuple of int, optional
        0-based loop order for the sequential method (given: ``"auto"`` runs the
        sequential method only).
    method : {"auto", "joint", "sequential"}

    Returns
    -------
    SequentialResult
        Only when :func:`check_mimo` passes the design; ``method`` says which produced it.

    Raises
    ------
    InputError
        Unknown method, or a problem the synthesis cannot take.
    NotFoundError
        No method gave a certified design; the reason joins each method's.
    """
    if method not in METHODS:
        raise InputError(
            f"unknown method {method!r}; expected one of {', '.join(METHODS)}", key="method"
        )
    if problem.tracking_specs:
        return _synthesize_tracking(
            problem, time_limit=time_limit, seed=seed, order=order, method=method
        )
    if method == "joint":
        if order is not None:
            raise InputError(
                "a loop order belongs to the sequential method; the joint "
                "method closes every loop at once",
                key="order",
            )
        return synthesize_joint(problem, time_limit=time_limit, seed=seed)
    if method == "sequential" or order is not None:
        return synthesize_sequential(problem, time_limit=time_limit, seed=seed, order=order)
    t0 = time.monotonic()
    try:
        return synthesize_joint(problem, time_limit=JOINT_SHARE * float(time_limit), seed=seed)
    except NotFoundError as joint:
        left = t0 + float(time_limit) - time.monotonic()
        if left < MIN_LOOP_BUDGET * problem.size:
            raise NotFoundError(
                f"{joint}; no time left for the sequential method",
                reason=f"{joint.reason}; no time left for the sequential method",
                tried=joint.tried,
                best=joint.best,
                report=joint.report,
            ) from None
        try:
            res = synthesize_sequential(problem, time_limit=left, seed=seed)
        except NotFoundError as seq:
            raise NotFoundError(
                f"no certified design: {joint.reason}; then {seq.reason}",
                reason=f"{joint.reason}; then sequential: {seq.reason}",
                tried=[*(joint.tried or []), *(seq.tried or [])],
                best=seq.best or joint.best,
                report=NotFoundReport(
                    extra={
                        "joint": joint.report.to_json(),
                        "sequential": seq.report.to_json(),
                        "attempts": seq.report.extra.get("attempts", []),
                    }
                ),
            ) from None
        return dataclasses.replace(
            res,
            notes=(f"the joint method first: {joint.reason}", *res.notes),
            elapsed=time.monotonic() - t0,
        )


TRACKING_LOOP_SHARE = 0.85
"""Fraction of the time limit the loops of a tracking problem may use; the prefilter fit and
the final MIMO check get the rest (at least)."""


def _synthesize_tracking(
    problem: MimoProblem,
    *,
    time_limit: float,
    seed: int,
    order: tuple[int, ...] | None,
    method: str,
) -> SequentialResult:
    """The loops on :func:`~qftsynth.mimo.tracking.loop_problem`, then the prefilter per
    channel, then the MIMO checker on the whole problem (module docstring)."""
    from .check import check_mimo
    from .tracking import fit_prefilters, loop_problem

    if problem.prefilter is None:
        raise InputError(
            "tracking specs (map FT) need [prefilter] structure for synthesis: one per "
            "channel, designed after the loops",
            file=str(problem.path) if problem.path else None,
            key="prefilter",
        )
    t0 = time.monotonic()
    loops = loop_problem(problem)
    res = synthesize_mimo(
        loops,
        time_limit=TRACKING_LOOP_SHARE * float(time_limit),
        seed=seed,
        order=order,
        method=method,
    )
    design, fit_notes = fit_prefilters(problem, res.design, seed=seed)
    cert = check_mimo(problem, design, deadline=t0 + max(float(time_limit), res.elapsed + 30.0))
    derived = [s.name for s in loops.specs if s.name.startswith("tracking spread of")]
    notes = (
        *res.notes,
        *(f"loops designed with {d}" for d in derived),
        *fit_notes,
    )
    if not cert.passed:
        worst = cert.worst
        where = (
            f"{worst.label} of '{worst.name}' by {worst.worst_excess_db:.3f} dB at "
            f"{worst.at_omega:.4g} rad/s ({worst.at_plant})"
            if worst is not None and not worst.met
            else "stability of the loop or of the prefilter"
        )
        raise NotFoundError(
            f"the loops and the fitted prefilter fail the MIMO check: {where}",
            reason=f"loops + prefilter fail the MIMO check: {where}",
            tried=[f"loops by the {res.method} method", *fit_notes],
            best=design,
        )
    return dataclasses.replace(
        res, design=design, certificate=cert, notes=notes, elapsed=time.monotonic() - t0
    )


# -- a start without the sequential loops --------------------------------------------------


def decentralised_start(
    problem: MimoProblem, members: Sequence[dict], *, deadline: float, seed: int = 0
) -> tuple[list[dict], list[str]]:
    """Each channel designed by the SISO engine on its own diagonal element ``p_ii`` and
    its diagonal specs (S and T), the coupling ignored: a start for the polish when the
    sequential loops gave none.

    Returns
    -------
    values, notes
        Each channel's parameter values (the structure's representative point where the
        SISO engine found nothing), and one note per channel not designed.
    """
    n = problem.size
    omega = _grid(problem, TABLE_POINTS)
    tfs = [_tf_matrix(problem, env, delays=True) for env in members]
    structures = channel_structures(problem)
    out: list[dict] = []
    notes: list[str] = []
    with tempfile.TemporaryDirectory(prefix="qftsynth-mimo-") as tmp:
        for i in range(n):
            loop = _Loop()
            for m in range(len(members)):
                tf, tau = tfs[m][i][i]
                text = _text(tf, 10 * problem.check.omega_max)
                # the SISO engine takes the delay as the same exp(-T*s) factor
                loop.models.append(f"exp(-{tau!r}*s)*{text}" if tau > 0 else text)
                loop.names.append(f"member {m + 1}")
            for si, s in enumerate(problem.specs):
                if s.map not in ("S", "T") or (i, i) not in s.elements:
                    continue
                b = _bound_on(s, omega) * 10 ** (-SHRINK_DB / 20)
                table = np.tile(
                    np.where(np.isfinite(b), np.minimum(b, FREE), FREE), (len(members), 1)
                )
                loop.specs.append(
                    (
                        "output_disturbance" if s.map == "S" else "stability",
                        f"{s.name} (s{i + 1}{i + 1})",
                        table,
                        False,
                        (si, i),
                        False,
                    )
                )
            perm = tuple([i] + [c for c in range(n) if c != i])
            siso = _siso_problem(problem, perm, 0, loop, omega, Path(tmp))
            budget = max(3.0, (deadline - time.monotonic()) / (n - i))
            try:
                r = _run_loop(siso, 0, i, seed, budget)
                out.append(dict(r.design.parameters.get("controller", {})))
            except NotFoundError as err:
                notes.append(f"channel {i + 1} on its own diagonal element: {err.reason}")
                out.append(structures[i].representative())
    return out, notes
