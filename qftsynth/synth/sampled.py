"""Sampled-data synthesis: design in the w-plane, certify the discrete controller.

A problem with ``[controller] dt`` (:class:`~qftsynth.sampling.Sampling`) is turned into its
w-plane problem (:func:`w_plane_problem`): the plant members become the w-plane equivalents of
their ZOH discretisations, every frequency ω of the problem (design frequencies, bands, the
checker's grid) becomes ``ν = (2/Ts)·tan(ωTs/2)``, and every bound ``W`` becomes
``ν ↦ |W(ω(ν))|``.  At corresponding frequencies the w-plane loop ``P_w(jν)·C_w(jν)`` *is* the
sampled loop ``P_d(e^{jωTs})·C(e^{jωTs})`` of ``C(z) = C_w((2/Ts)(z − 1)/(z + 1))``, and its
poles are in the left half-plane exactly when the sampled loop's are inside the unit circle
(:mod:`qftsynth.sampling`).  The continuous-time engine (:func:`run_synthesis`, unchanged)
synthesises ``C_w`` (and ``F_w``) on that problem; the design is mapped back by Tustin and the
independent checker certifies the discrete design on the *sampled* problem: ZOH-sampled
responses of its own plant sample, discrete closed-loop poles of every member.  Only that
certificate makes the verdict.

References
----------
- Houpis, C. H. and Rasmussen, S. J. (1999). *Quantitative Feedback Theory: Fundamentals and
  Applications*. Marcel Dekker (the discrete quantitative feedback technique).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import cast

import numpy as np

from ..design import Design, RationalFunction
from ..errors import NotFoundError
from ..problem import CheckOptions, Problem
from ..sampling import tustin, unwarp, warp
from ..specs import Spec
from ..status import Status
from ..weights import MemberWeights, ParameterWeight, Weight

__all__ = ["WarpedWeight", "w_plane_problem", "to_discrete", "run_sampled"]

W_GRID_END = 0.999
"""The w-plane checker's grid ends at ν(0.999·π/Ts) (ν = ∞ is the Nyquist frequency)."""


@dataclass(frozen=True)
class WarpedWeight(Weight):
    """A bound of the physical frequency seen on the w-plane axis: ``ν ↦ |W(ω(ν))|``.

    ``value`` is the problem's own :class:`~qftsynth.weights.Weight` or
    :class:`~qftsynth.weights.MemberWeights`.
    """

    dt: float = 1.0

    @property
    def source(self) -> Weight | MemberWeights | ParameterWeight:
        """The problem's own weight, held in the ``value`` field inherited from Weight (whose
        annotation names the values of a plain weight)."""
        return cast("Weight | MemberWeights | ParameterWeight", self.value)

    @property
    def per_member(self) -> bool:  # type: ignore[override]
        return bool(getattr(self.source, "per_member", False))

    @property
    def table_range(self) -> tuple[float, float] | None:
        rng = self.source.table_range
        if rng is None:
            return None
        return float(warp(rng[0], self.dt)), _warp_end(rng[1], self.dt)

    def magnitude(self, omega: np.ndarray) -> np.ndarray:
        return self.source.magnitude(unwarp(omega, self.dt))

    def magnitude_for(self, omega: np.ndarray, members: np.ndarray | None = None) -> np.ndarray:
        return self.source.magnitude_for(unwarp(omega, self.dt), members)

    def describe(self) -> str:
        return f"{self.source.describe()} at ω = (2/Ts)·atan(νTs/2)"

    def to_json(self):
        return self.source.to_json()


def _warp_end(hi: float, dt: float) -> float:
    """ν of a band's upper end: the Nyquist frequency (or an open end) is ν = ∞."""
    if math.isinf(hi) or hi >= math.pi / dt * (1 - 1e-12):
        return math.inf
    return float(warp(hi, dt))


def _warp_weight(
    w: Weight | MemberWeights | ParameterWeight | None, dt: float
) -> WarpedWeight | None:
    # a WarpedWeight keeps the weight it warps in Weight's ``value`` field (read back through
    # WarpedWeight.source), which Weight annotates for its own constants and expressions
    return None if w is None else WarpedWeight(w, dt)  # type: ignore[arg-type]


def _warp_spec(spec: Spec, dt: float) -> Spec:
    band = None
    if spec.band is not None:
        band = (float(warp(spec.band[0], dt)), _warp_end(spec.band[1], dt))
    return replace(
        spec,
        bound=_warp_weight(spec.bound, dt),
        lower=_warp_weight(spec.lower, dt),
        upper=_warp_weight(spec.upper, dt),
        w1=_warp_weight(spec.w1, dt),
        w2=_warp_weight(spec.w2, dt),
        band=band,
    )


def w_plane_problem(problem: Problem) -> Problem:
    """The continuous-time problem in w whose designs map to the sampled problem's by Tustin.

    See the module docstring.  The structures (controller, prefilter, order search), the
    objective and the solver options are the problem's own: they are read as functions of w.
    """
    smp = problem.sampling
    if smp is None:
        raise ValueError("w_plane_problem needs a sampled-data problem ([controller] dt)")
    dt = smp.dt
    c = problem.check
    hi = min(c.omega_max, W_GRID_END * smp.nyquist)
    lo_w, hi_w = float(warp(c.omega_min, dt)), float(warp(hi, dt))
    # the warp stretches the top of the band (ν → ∞ at π/Ts): as many points per decade as
    # the sampled problem's own grid, so that below ~π/(10 Ts), where ν ≈ ω, the engine's
    # check sees what the final check on the sampled loop sees (a coarser w-plane grid misses
    # narrow violations the final check then finds, e.g. at a band's end)
    points = c.points
    if hi_w > lo_w and c.omega_max > c.omega_min:
        points = min(
            200_000,
            max(
                c.points,
                math.ceil(c.points * math.log(hi_w / lo_w) / math.log(c.omega_max / c.omega_min)),
            ),
        )
    check = CheckOptions(
        omega_min=lo_w, omega_max=hi_w, points=points, plants=c.plants, seed=c.seed, refine=c.refine
    )
    eso = problem.eso
    if eso is not None:
        # the ESO stages run unchanged on the w-plane problem: ω0, F_o and the ESO specs are
        # read in w like the rest
        eso = replace(eso, specs=tuple(_warp_spec(s, dt) for s in eso.specs))
    return replace(
        problem,
        plant=problem.plant.w_plane(),
        eso=eso,
        design_frequencies=tuple(float(x) for x in warp(problem.design_frequencies, dt)),
        specs=tuple(_warp_spec(s, dt) for s in problem.specs),
        check=check,
        sampling=None,
        name=problem.name,
        description=f"w-plane problem of {problem.name} ({smp.describe()})",
    )


def _discrete(f: RationalFunction, dt: float) -> RationalFunction:
    num, den = tustin(f.num, f.den, dt)
    return RationalFunction.from_arrays(num, den, dt)


def to_discrete(design: Design, dt: float) -> Design:
    """The discrete design ``C(z) = C_w((2/Ts)(z − 1)/(z + 1))`` (and F) of a w-plane design.

    Parameter values stay those of the w-plane structure; ``parameters["w_plane_dt"]`` records
    the map.  Status and certificate are cleared: the checker decides on the sampled problem.
    """
    params = dict(design.parameters)
    params["w_plane_dt"] = dt
    syn = params.get("synthesis")
    if isinstance(syn, dict) and isinstance(syn.get("objectives"), dict):
        # the engine reports frequencies on its own (w-plane) axis: give them in rad/s
        obj = dict(syn["objectives"])
        for k in ("crossover_rad_s", "lf_omega_rad_s"):
            if isinstance(obj.get(k), float) and math.isfinite(obj[k]):
                obj[k] = float(unwarp(obj[k], dt))
        params["synthesis"] = {**syn, "objectives": obj}
    eso = design.eso
    if eso is not None:
        # H1' and H2 follow by Tustin from order, b0 and ω0 (Design.c_total, the checker)
        eso = replace(eso, feedforward=_discrete(eso.feedforward, dt))
    return Design(
        problem=design.problem,
        controller=_discrete(design.controller, dt),
        prefilter=None if design.prefilter is None else _discrete(design.prefilter, dt),
        eso=eso,
        parameters=params,
        name=design.name,
    )


def run_sampled(problem: Problem, run_synthesis, **kwargs):
    """Synthesise on the w-plane problem, map to z, certify on the sampled problem.

    ``run_synthesis`` is :func:`qftsynth.synth.driver.run_synthesis` (passed in, so this module
    does not import the driver).  Returns its ``SynthesisResult`` with the discrete design and
    the sampled problem's certificate.

    Raises
    ------
    NotFoundError
        When the w-plane synthesis finds nothing, or — which the equivalence rules out up to
        the two checkers' grids — the discrete design fails the sampled check.
    """
    from ..check import check_design

    smp = problem.sampling
    assert smp is not None
    t0 = time.monotonic()
    wp = w_plane_problem(problem)
    try:
        result = run_synthesis(wp, **kwargs)
    except NotFoundError as err:
        if isinstance(err.best, Design):
            err.best = to_discrete(err.best, smp.dt)
        raise
    design = to_discrete(result.design, smp.dt)
    executor = kwargs.get("executor")
    cert = (
        check_design(problem, design)
        if executor is None
        else check_design(problem, design, executor=executor)
    )
    if not cert.passed:
        bad = [
            f"{r.name} by {r.worst_excess_db:.3g} dB at {r.at_omega:.4g} rad/s"
            for r in cert.specs
            if not r.met
        ]
        why = "; ".join(bad) or f"{cert.unstable_plants} unstable sampled loops"
        raise NotFoundError(
            f"the w-plane design passed its check but the discrete design "
            f"failed the check on the sampled loop: {why}",
            best=design,
            tried=["w-plane synthesis", "Tustin map", "sampled-loop check"],
        )
    design = design.with_certificate(cert.to_json(), Status.FEASIBLE)
    return replace(
        result,
        design=design,
        certificate=cert,
        elapsed=time.monotonic() - t0,
        log=tuple(result.log) + (f"w-plane synthesis mapped to z by Tustin, {smp.describe()}",),
    )
