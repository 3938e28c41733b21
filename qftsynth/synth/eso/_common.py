"""What the three ESO stages share: the design margin, the stage outcome and diagnosis types,
the excess of a magnitude against a spec, and the SLSQP multi-start.

The outer specs of stage (iii) are evaluated by the engine's rows
(:func:`qftsynth.synth.formulation.excess_db`); the functions here evaluate the ESO specs
(3.13)/(3.15) and their spread form (3.16), which are no loop rows: a magnitude per plant
and frequency against the spec's bound (:func:`spec_excess`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ...specs import Spec
from ...structures import Structure
from .._deadline import Deadline, OutOfTime

__all__ = [
    "ESO_MARGIN_DB",
    "MAX_STAGE_II_FAILURES",
    "EsoDiagnosis",
    "StageOutcome",
    "magnitude_db",
    "spec_excess",
    "worst_excess",
    "multistart",
    "scaled_starts",
]

ESO_MARGIN_DB = 0.05
"""Design margin of every ESO stage (dB): the checker's grid is denser than the design grid.

Not the plain QFT stages' :data:`qftsynth.synth.stages.MARGIN_DB` (0.03 dB): the ESO
pipeline has designed with 0.05 dB from the start, every bundled ESO design was synthesised
with it (each design file records it as ``parameters["synthesis"]["margin_db"]``), and
stage (i)'s feasibility edge, stage (ii)'s acceptance and stage (iii)'s constraints all move
with it — a change is a change of the designs, to be made with new design files.
"""


@dataclass(frozen=True)
class EsoDiagnosis:
    """Why the three-stage synthesis failed: the stage, binding spec, frequency and excess."""

    stage: str
    spec: str
    omega: float
    excess_db: float
    detail: str = ""
    values: Mapping[str, float] = field(default_factory=dict)

    def to_json(self) -> dict:
        """The diagnosis as a ``NotFoundError`` report's ``diagnosis`` entry."""
        return {
            "stage": self.stage,
            "binding_spec": self.spec,
            "at_omega": self.omega,
            "excess_db": self.excess_db,
            "detail": self.detail,
            "best_parameters": dict(self.values),
        }

    def __str__(self) -> str:
        return (
            f"stage {self.stage}: {self.spec} exceeds by {self.excess_db:.3g} dB at "
            f"ω = {self.omega:.4g} rad/s" + (f" ({self.detail})" if self.detail else "")
        )


#: stage-(ii) failures (small F_o fits) tried before the search gives up: with a b0 range the
#: candidates of whole b0 values can fail model matching before one that works
MAX_STAGE_II_FAILURES = 40


@dataclass(frozen=True)
class StageOutcome:
    """Result of one stage: parameter values, worst excess (dB) and where, seconds."""

    values: Mapping[str, float]
    excess_db: float
    at_omega: float
    seconds: float
    spec: str = ""


# --------------------------------------------------------------------------- excess


def magnitude_db(x: np.ndarray) -> np.ndarray:
    """``20·log10|x|`` (a tiny floor, no -inf)."""
    # an excess here is 20·log10|q| − 20·log10|bound|; qftsynth.specs.excess_upper_db
    # computes 20·(log10|q| − log10 bound), which differs in the last bit for four values in
    # ten, and SLSQP's finite-difference gradients turn last bits into other designs
    with np.errstate(divide="ignore"):
        return 20 * np.log10(np.abs(x) + 1e-300)


def spec_excess(spec: Spec, q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Excess (dB, ≤ 0 met) of the magnitudes ``q`` (plants × freqs) against ``spec``.

    Parameters
    ----------
    spec : Spec
        An upper bound (``bound``), or lower and upper bounds (``tracking``,
        ``model_matching``); with ``form = "spread"`` the spread over the plants,
        ``max|q|/min|q| ≤ |upper|/|lower|`` (3.16).
    q : ndarray
        Complex responses, plants × frequencies.
    w : ndarray
        The frequencies (rad/s).

    Returns
    -------
    ndarray
        One row per plant and bound (upper rows first), or one row for the spread form.
    """
    if spec.info.two_sided:
        lo = spec.lower.magnitude(w) if spec.lower is not None else None
        up = spec.upper.magnitude(w) if spec.upper is not None else None
        if spec.form == "spread":
            assert lo is not None and up is not None  # the loader's check
            mag = np.abs(q)
            return (magnitude_db(mag.max(axis=0) / mag.min(axis=0)) - magnitude_db(up / lo))[
                None, :
            ]
        parts = []
        if up is not None:
            parts.append(magnitude_db(q) - magnitude_db(up)[None, :])
        if lo is not None:
            parts.append(magnitude_db(lo)[None, :] - magnitude_db(q))
        return np.concatenate(parts, axis=0)
    assert spec.bound is not None
    return magnitude_db(q) - magnitude_db(spec.bound.magnitude(w))[None, :]


def worst_excess(ex: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    """The largest excess of ``ex`` (…, freqs) and its frequency."""
    k = np.unravel_index(int(np.argmax(ex)), ex.shape)
    return float(ex[k]), float(w[k[-1]])


# --------------------------------------------------------------------------- multi-start


def multistart(
    fun: Callable[[np.ndarray], float],
    cons: Callable[[np.ndarray], np.ndarray],
    x0s: Sequence[np.ndarray],
    lo: np.ndarray,
    hi: np.ndarray,
    *,
    deadline: Deadline | float | None,
    maxiter: int = 200,
) -> list[np.ndarray]:
    """SLSQP from several starts: minimise ``fun(x)`` s.t. ``cons(x) >= 0`` in the box.

    A run that reaches ``deadline`` stops at its last iterate: one SLSQP run with
    finite-difference gradients of a few thousand constraints takes tens of seconds, so the
    budget is checked at every objective evaluation, not only between runs.

    Parameters
    ----------
    fun, cons : callable
        Objective and inequality constraints (``>= 0`` met) of the decision vector.
    x0s : sequence of ndarray
        The starts (clipped into the box).
    lo, hi : ndarray
        The box.
    deadline : Deadline or float or None
        When the runs stop (a :func:`time.monotonic` value, or None for none).
    maxiter : int
        SLSQP iterations per run.

    Returns
    -------
    list of ndarray
        One point per start that ran (in the box); starts that fail numerically are dropped.
    """
    from scipy.optimize import minimize

    dl = Deadline.of(deadline)
    timed = dl.guard(fun)
    results = []
    for x0 in x0s:
        if dl.passed():
            break
        x0 = np.clip(np.asarray(x0, float), lo, hi)
        last = [x0]
        try:
            r = minimize(
                timed,
                x0,
                method="SLSQP",
                bounds=list(zip(lo, hi, strict=True)),
                constraints=[{"type": "ineq", "fun": cons}],
                options={"maxiter": maxiter, "ftol": 1e-9},
                callback=lambda xk, last=last: last.__setitem__(0, np.array(xk)),
            )
            x = np.clip(r.x, lo, hi)
        except OutOfTime:
            x = np.clip(last[0], lo, hi)
        except (ValueError, np.linalg.LinAlgError):
            continue
        results.append(x)
    return results


def scaled_starts(
    st: Structure, seed: int, n_random: int, extra: Sequence[Mapping] = ()
) -> list[np.ndarray]:
    """Starts of a structure in its scaled box: ``extra`` points, the representative, then
    ``n_random`` seeded uniform points."""
    lo, hi = st.scaled_bounds()
    rng = np.random.default_rng(seed)
    xs = [st.to_scaled({**st.representative(), **x}) for x in extra]
    xs.append(st.to_scaled(st.representative()))
    xs += [lo + (hi - lo) * rng.random(lo.size) for _ in range(n_random)]
    return xs
