"""Sequential (Horowitz method 2) synthesis of a diagonal controller for a 2×2 plant.

Loop 1 is designed first, by the SISO engine (:func:`qftsynth.synth.driver.run_synthesis`), on
a model list of its equivalent plants; then loop 2 on the equivalent plant with loop 1 closed;
the pair is certified by the MIMO checker (:func:`qftsynth.mimo.check.check_mimo`), which
shares nothing with either synthesis.  Only a design that the MIMO checker passes is returned.

With ``C = diag(g1, g2)`` the elements of ``S = (I + P·C)⁻¹`` are exactly::

    det(I + P·C) = (1 + p11·g1)·(1 + p22e·g2),   p22e = p22 − p21·g1·p12/(1 + p11·g1)
    s22 = S2 = 1/(1 + p22e·g2)
    s21 = −p21·g1/(1 + p11·g1) · S2
    s12 = −p12/(1 + p11·g1) · g2·S2
    s11 = (1 + p22·g2)/(1 + p11·g1) · S2

**Loop 1** does not know g2.  Its plants are, for every design member, ``p11`` (loop 2 open,
g2 → 0: then ``s11 → 1/(1 + p11·g1)``, and the stability of loop 1 alone, which the
sequential stability argument needs) and ``q11 = 1/[P⁻¹]_11 = p11 − p12·p21/p22`` (loop 2
ideally closed, g2 → ∞: ``s11 → 1/(1 + q11·g1)`` and ``s12 → −(p12/p22)/(1 + q11·g1)``).  A bound
W on s11 is the bound on S1 for both; a bound W on s12 becomes ``|S1| ≤ W·|p22/p12|``.

**Loop 2** knows g1: the bounds on s22, s21 and s12 are exact SISO specs of the loop on
``p22e`` — ``|S2| ≤ W``, ``|S2| ≤ W·|1 + p11·g1|/|g1·p21|`` and ``|g2·S2| ≤ W·|1 + p11·g1|/|p12|``
(per member).  s11 is a sum of two terms in g2 that no SISO spec kind states; it is left to
the MIMO checker, which certifies every element (or the design is not returned).

The equivalent plants are formed per member with python-control transfer-function arithmetic
and ``minreal`` (the forms above repeat the plant's poles; an uncancelled lightly damped pair
would be a near pole-zero cancellation for the SISO engine).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import InputError, NotFoundError
from .check import MimoCertificate, check_mimo
from .design import MimoDesign, mimo_design_from_dict
from .problem import MimoProblem

__all__ = ["SequentialResult", "synthesize_sequential", "design_members"]

DESIGN_AXIS_SAMPLES = 3
"""Design members per interval parameter (the ends and the middle; the MIMO checker's sample
stays dense)."""
SISO_CHECK_POINTS = 2000


@dataclass(frozen=True)
class SequentialResult:
    """A sequential design certified on the full MIMO loop.

    Attributes
    ----------
    design : MimoDesign
    certificate : MimoCertificate
        The MIMO checker's, passed.
    loops : tuple of SynthesisResult
        The SISO engine's result of each loop (in design order).
    order : tuple of int
        The loops in the order designed (0-based channels).
    elapsed : float
        Seconds.
    """

    design: MimoDesign
    certificate: MimoCertificate
    loops: tuple
    order: tuple[int, ...]
    elapsed: float

    @property
    def hf_gains_db(self) -> tuple[float, ...]:
        """High-frequency gain of each channel (dB), as the SISO engine reports it."""
        return tuple(r.objectives.hf_gain_db for r in self.loops)


def design_members(problem: MimoProblem) -> list[dict]:
    """Parameter values of the design members: the nominal and DESIGN_AXIS_SAMPLES points per
    interval parameter (all vertices); every member of a model list."""
    plant = problem.plant
    if not plant.is_family:
        return [{"_model": k} for k in range(len(plant.models))]
    names = sorted(plant.intervals)
    rows = [[plant.nominal[k] for k in names]]
    if names:
        axes = [np.linspace(*plant.intervals[k], DESIGN_AXIS_SAMPLES) for k in names]
        rows += np.array(np.meshgrid(*axes, indexing="ij")).reshape(len(names), -1).T.tolist()
    out: list[dict] = []
    for r in rows:
        env = dict(plant.fixed) | dict(zip(names, map(float, r)))
        if env not in out:
            out.append(env)
    return out


def _tf_matrix(problem: MimoProblem, env: dict) -> list:
    """The plant of one design member as python-control SISO transfer functions."""
    from .check import _matrix_of

    matrix = _matrix_of(problem, env)
    return [[e.transfer_function({k: env[k] for k in e.parameters}) for e in row]
            for row in matrix]


def _label(problem: MimoProblem, env: dict) -> str:
    if "_model" in env:
        return problem.plant.names[env["_model"]]
    return ", ".join(f"{k}={env[k]:.6g}" for k in sorted(problem.plant.intervals)) or "nominal"


def _is_zero(sys) -> bool:
    return not np.any(np.asarray(sys.num[0][0], dtype=float))


def _poly(c) -> str:
    c = [float(x) for x in np.atleast_1d(np.asarray(c, dtype=float))]
    n = len(c) - 1
    return " + ".join(f"({x!r})*s^{n - i}" if n - i else f"({x!r})" for i, x in enumerate(c))


def _text(sys) -> str:
    """A SISO transfer function as an expression with exact coefficients."""
    return f"({_poly(sys.num[0][0])})/({_poly(sys.den[0][0])})"


def _bound_text(spec) -> str:
    """The spec's bound as a SISO bound: its expression text, or the constant exactly
    (``describe`` rounds to 6 digits)."""
    v = spec.bound.to_json()
    return v if isinstance(v, str) else repr(float(v))


def _weight(bound_text: str, factor) -> str:
    return f"({bound_text})*({_text(factor)})"


def _siso_problem(problem: MimoProblem, name: str, models: list[str], names: list[str],
                  specs: list[dict], channel: int, nominal: int) -> object:
    from ..problem import problem_from_dict

    ctrl = problem.controller
    assert ctrl is not None
    structure = ctrl.structures[channel]
    params = {k: list(v) for k, v in ctrl.params.items() if k in structure.parameters}
    opts = problem.check
    data = {"format": "qftsynth-problem/1", "name": name,
            "plant": {"models": models, "names": names, "nominal": nominal},
            "frequencies": {"design": list(problem.design_frequencies),
                            "check": {"min": opts.omega_min, "max": opts.omega_max,
                                      "points": SISO_CHECK_POINTS}},
            "spec": specs,
            "controller": {"structure": structure.text, "params": params}}
    try:
        return problem_from_dict(data)
    except InputError as err:
        raise err.located(key_prefix=f"loop {channel + 1}") from None


def _band(spec) -> dict:
    lo, hi = spec.band
    if (lo, hi) == (0.0, math.inf):
        return {}
    return {"band": [lo, hi if math.isfinite(hi) else "inf"]}


def _check_supported(problem: MimoProblem) -> None:
    if problem.size != 2:
        raise InputError(f"sequential synthesis is built for 2×2 plants only (this one is "
                         f"{problem.size}×{problem.size})", key="plant")
    if problem.controller is None:
        raise InputError("sequential synthesis needs [controller] structure (one per channel)",
                         key="controller")
    if not problem.design_frequencies:
        raise InputError("sequential synthesis needs [frequencies] design", key="frequencies")
    for i, s in enumerate(problem.specs):
        if s.map != "S":
            raise InputError(f"sequential synthesis states bounds on S only so far (got "
                             f"{s.map})", key=f"spec[{i}].map")
        if s.bound.table_range is not None:
            raise InputError("sequential synthesis takes constant or expression bounds (not "
                             "tables) so far", key=f"spec[{i}].bound")


def _run_loop(run_synthesis, siso, loop: int, seed: int, budget: float):
    """One loop by the SISO engine; its infeasibility proof is not one for the MIMO problem
    (loop 1's specs are sufficient conditions, loop 2's hold for the g1 chosen), so it is
    reported as not found, with the loop's reason."""
    from ..errors import InfeasibleError, SolverError

    try:
        return run_synthesis(siso, seed=seed, time_limit=budget)
    except InfeasibleError as err:
        raise NotFoundError(f"loop {loop} is infeasible as translated ({err}); that proves "
                            "nothing for the MIMO problem",
                            reason=f"loop {loop}: {err}",
                            tried=[f"loop {loop} by the SISO engine"]) from None
    except SolverError as err:
        raise NotFoundError(f"loop {loop} not found: {err}",
                            reason=f"loop {loop}: {getattr(err, 'reason', err)}",
                            tried=[f"loop {loop} by the SISO engine", *err.tried]) from None


def synthesize_sequential(problem: MimoProblem, *, time_limit: float = 300.0,
                          seed: int = 0) -> SequentialResult:
    """Design loop 1, then loop 2, and certify the pair on the MIMO checker.

    Parameters
    ----------
    problem : MimoProblem
        A 2×2 problem with ``[controller] structure`` and ``[frequencies] design``; specs on S.
    time_limit : float
        Seconds for the whole design, shared by the two loops (each gets half of what is
        left).
    seed : int
        Seed of the SISO engine's multi-starts.

    Raises
    ------
    InputError
        For a problem outside what is built (module docstring).
    NotFoundError
        When a loop is not found, or the pair fails the MIMO check (with its worst excess).
    """
    import control

    from ..synth.driver import run_synthesis

    try:
        _check_supported(problem)
    except InputError as err:
        # the same FILE: key: reason as a loading error
        raise err.located(file=str(problem.path) if problem.path else None) from None
    t0 = time.monotonic()
    members = design_members(problem)
    tfs = [_tf_matrix(problem, env) for env in members]
    labels = [_label(problem, env) for env in members]
    specs = [(s, ij) for s in problem.specs for ij in s.elements]

    # -- loop 1: p11 (loop 2 open) and q11 (loop 2 ideally closed) for every member
    models: list[str] = []
    names: list[str] = []
    bound_lists: dict[int, list[str]] = {}
    for lab, P in zip(labels, tfs):
        p11, p12, p21, p22 = P[0][0], P[0][1], P[1][0], P[1][1]
        if _is_zero(p11) or _is_zero(p22):
            raise InputError(f"a diagonal element is identically zero at {lab}: a diagonal "
                             "controller designed loop by loop needs p11 and p22",
                             file=str(problem.path) if problem.path else None, key="plant")
        q11 = p11 if _is_zero(p12) or _is_zero(p21) else (p11 - p12 * p21 / p22).minreal()
        for tag, plant in (("loop 2 open", p11.minreal()), ("loop 2 closed", q11)):
            models.append(_text(plant))
            names.append(f"{lab}; {tag}")
            for k, (s, ij) in enumerate(specs):
                if ij == (0, 1) and not _is_zero(p12):
                    bound_lists.setdefault(k, []).append(
                        _weight(_bound_text(s), (p22 / p12).minreal()))
    siso_specs = []
    for k, (s, ij) in enumerate(specs):
        if ij == (0, 0):
            siso_specs.append({"kind": "output_disturbance", "bound": _bound_text(s),
                               "name": f"{s.name} (s11)", **_band(s)})
        elif ij == (0, 1) and k in bound_lists:
            siso_specs.append({"kind": "output_disturbance", "bound": bound_lists[k],
                               "name": f"{s.name} (s12, loop 2 closed)", **_band(s)})
    loop1 = _siso_problem(problem, f"{problem.name}-loop1", models, names, siso_specs, 0,
                          nominal=1)
    budget = max(10.0, (time_limit - (time.monotonic() - t0)) / 2)
    r1 = _run_loop(run_synthesis, loop1, 1, seed, budget)
    g1 = control.tf(list(r1.design.controller.num), list(r1.design.controller.den))

    # -- loop 2: the equivalent plant p22e with loop 1 closed, exact specs but s11
    models, names, bound_lists = [], [], {}
    for lab, P in zip(labels, tfs):
        p11, p12, p21, p22 = P[0][0], P[0][1], P[1][0], P[1][1]
        ret = 1 + p11 * g1
        e22 = p22 if _is_zero(p12) or _is_zero(p21) else \
            (p22 - p21 * g1 * p12 / ret).minreal()
        models.append(_text(e22))
        names.append(lab)
        for k, (s, ij) in enumerate(specs):
            if ij == (1, 0) and not _is_zero(p21):
                bound_lists.setdefault(k, []).append(
                    _weight(_bound_text(s), (ret / (g1 * p21)).minreal()))
            elif ij == (0, 1) and not _is_zero(p12):
                bound_lists.setdefault(k, []).append(
                    _weight(_bound_text(s), (ret / p12).minreal()))
    siso_specs = []
    for k, (s, ij) in enumerate(specs):
        if ij == (1, 1):
            siso_specs.append({"kind": "output_disturbance", "bound": _bound_text(s),
                               "name": f"{s.name} (s22)", **_band(s)})
        elif ij == (1, 0) and k in bound_lists:
            siso_specs.append({"kind": "output_disturbance", "bound": bound_lists[k],
                               "name": f"{s.name} (s21)", **_band(s)})
        elif ij == (0, 1) and k in bound_lists:
            siso_specs.append({"kind": "control_effort", "bound": bound_lists[k],
                               "name": f"{s.name} (s12)", **_band(s)})
    loop2 = _siso_problem(problem, f"{problem.name}-loop2", models, names, siso_specs, 1,
                          nominal=0)
    budget = max(10.0, time_limit - (time.monotonic() - t0))
    r2 = _run_loop(run_synthesis, loop2, 2, seed, budget)

    design = mimo_design_from_dict({
        "format": "qftsynth-mimo-design/1", "problem": problem.name,
        "name": f"{problem.name}_sequential",
        "description": "sequential design (loop 1, then loop 2 with loop 1 closed), "
                       "qftsynth.mimo.sequential",
        "controller": {"diagonal": [
            {"num": list(map(float, r.design.controller.num)),
             "den": list(map(float, r.design.controller.den))} for r in (r1, r2)]},
        "parameters": {"loop1": dict(r1.design.parameters.get("controller", {})),
                       "loop2": dict(r2.design.parameters.get("controller", {}))}})
    cert = check_mimo(problem, design)
    elapsed = time.monotonic() - t0
    if not cert.passed:
        worst = cert.worst
        why = (f"{worst.name} ({worst.label}) exceeded by {worst.worst_excess_db:.3f} dB at "
               f"{worst.at_omega:.4g} rad/s, {worst.at_plant}" if worst and not worst.met
               else f"{cert.stability.unstable_plants} sampled plants unstable")
        raise NotFoundError("the sequential design failed the MIMO check: " + why,
                            reason=why, tried=["loop 1 on p11 and q11, loop 2 on p22e"],
                            best=design)
    return SequentialResult(design=design, certificate=cert, loops=(r1, r2), order=(0, 1),
                            elapsed=elapsed)
