"""One certificate for a cascade: both loops' certificates and the complete two-loop system.

The inner certificate covers the inner specs on the inner plant sample; the outer certificate
covers the outer specs on the equivalent plant (:mod:`qftsynth.cascade.problem`) over the outer
checker's sample of the joint parameters.  On top, every plant of that sample is rebuilt as
the complete two-loop interconnection in state space (python-control ``feedback`` of the four
blocks, no realisation reduced), and its poles must all lie in the open left half-plane.  That
check does not go through the equivalent plant, so it confirms the outer certificate's
stability verdict independently; a disagreement fails the certificate.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .._io import atomic_write_json
from .._validate import reject_huge_integers
from ..check import Certificate, check_design, checker_sample, poles_stable
from ..design import FORMAT as DESIGN_FORMAT
from ..design import Design, design_from_dict, read_design_json
from ..errors import InputError
from ..expr import parse_expression
from ..parallel import SERIAL, Executor
from ..problem import Problem
from .problem import CascadeProblem, paired_members

__all__ = [
    "CascadeDesign",
    "CascadeCertificate",
    "SystemCheck",
    "check_cascade",
    "cascade_certificate",
    "two_loop_poles",
    "save_cascade_design",
    "load_cascade_design",
    "CASCADE_DESIGN_FORMAT",
]

CASCADE_DESIGN_FORMAT = "qftsynth-cascade-design/1"
EQUIVALENCE_FREQUENCIES = 7
EQUIVALENCE_TOLERANCE = 1e-6
NYQUIST = "outer certificate (Nyquist)"


@dataclass(frozen=True)
class CascadeDesign:
    """The inner design (``C2``) and the outer design (``C1``, prefilter ``F``).

    Parameters
    ----------
    problem : str
        The cascade problem's name.
    inner : Design
        The inner loop's design (``C2``).
    outer : Design
        The outer loop's design (``C1`` and ``F``).
    status : str
        ``unchecked``, ``feasible`` (certified) or ``failed``.
    """

    problem: str
    inner: Design
    outer: Design
    status: str = "unchecked"

    def to_json(self) -> dict:
        """The cascade design file's object (``qftsynth-cascade-design/1``).

        Returns
        -------
        dict
            JSON-ready.
        """
        return {
            "format": CASCADE_DESIGN_FORMAT,
            "problem": self.problem,
            "status": self.status,
            "inner": self.inner.to_json(),
            "outer": self.outer.to_json(),
        }


@dataclass(frozen=True)
class SystemCheck:
    """The complete two-loop system at every plant of the outer checker's sample.

    Attributes
    ----------
    plants_checked, unstable_plants : int
    worst_real_part : float
        Largest real part of a two-loop pole over the sample (NaN with ``method`` NYQUIST).
    unstable_examples : tuple of str
    note : str
        Why the check failed, or how it was made.
    equivalence_gap : float
        Largest relative difference between the equivalent plant the outer certificate
        checked and the state-space interconnection ``P1·feedback(P2·C2, H2)``, over the
        sample at EQUIVALENCE_FREQUENCIES frequencies; above EQUIVALENCE_TOLERANCE the
        certificate fails.
    method : str
        ``"state space"`` (eigenvalues of the interconnection) or NYQUIST (a delayed outer
        plant: the outer certificate's count on the exact equivalent plant).
    """

    plants_checked: int
    unstable_plants: int
    worst_real_part: float
    unstable_examples: tuple[str, ...] = ()
    note: str = ""
    equivalence_gap: float = 0.0
    method: str = "state space"

    @property
    def stable(self) -> bool:
        return self.unstable_plants == 0 and self.plants_checked > 0

    def to_json(self) -> dict:
        # JSON has no NaN: no state-space poles (a delayed outer loop) is null
        """The ``system`` entry of a cascade certificate.

        Returns
        -------
        dict
            JSON-ready (a NaN worst real part becomes None).
        """
        worst = self.worst_real_part if math.isfinite(self.worst_real_part) else None
        return {
            "plants_checked": self.plants_checked,
            "unstable_plants": self.unstable_plants,
            "worst_real_part": worst,
            "unstable_examples": list(self.unstable_examples),
            "note": self.note,
            "equivalence_gap": self.equivalence_gap,
            "method": self.method,
            "stable": self.stable,
        }


@dataclass(frozen=True)
class CascadeCertificate:
    """Passes only when both loop certificates pass and the two-loop system is stable at
    every sampled plant (and agrees with the outer certificate's stability verdict).

    Parameters
    ----------
    inner : Certificate
        The inner loop on the inner problem.
    outer : Certificate
        The outer loop on the equivalent plant of the inner design.
    system : SystemCheck
        The complete two-loop system.
    """

    inner: Certificate
    outer: Certificate
    system: SystemCheck

    @property
    def passed(self) -> bool:
        return self.inner.passed and self.outer.passed and self.system.stable

    @property
    def status(self) -> str:
        return "pass" if self.passed else "fail"

    def to_json(self) -> dict:
        """The cascade certificate: its status and the inner, outer and system parts.

        Returns
        -------
        dict
            JSON-ready.
        """
        return {
            "status": self.status,
            "inner": self.inner.to_json(),
            "outer": self.outer.to_json(),
            "system": self.system.to_json(),
        }


def two_loop_poles(p1, p2, c1, c2, h1=None, h2=None) -> np.ndarray:
    """Poles of the complete cascade: ``feedback(C1·P1·feedback(P2·C2, H2), H1)``.

    Each argument is a python-control SISO model (``h1``, ``h2`` default to 1).  The blocks
    are realised and connected in state space; nothing is cancelled, so the poles are the
    eigenvalues of the whole system's state matrix.

    Parameters
    ----------
    p1, p2 : control.TransferFunction or control.StateSpace
        The outer and the inner plant.
    c1, c2 : control.TransferFunction or control.StateSpace
        The outer and the inner controller.
    h1, h2 : control.TransferFunction or control.StateSpace, optional
        The outer and the inner sensor (None: 1).

    Returns
    -------
    ndarray
        Complex poles of the closed two-loop system (rad/s; z-plane for discrete blocks).
    """
    return _closed_poles(_forward(p1, p2, c2, h2), c1, h1)


def _forward(p1, p2, c2, h2):
    """``P1·feedback(P2·C2, H2)`` in state space: the path from ``C1``'s output to ``y``."""
    import control

    ss = control.ss
    return ss(p1) * control.feedback(ss(p2) * ss(c2), ss(h2) if h2 is not None else 1)


def _closed_poles(forward, c1, h1) -> np.ndarray:
    import control

    loop = control.feedback(control.ss(c1) * forward, control.ss(h1) if h1 is not None else 1)
    return np.linalg.eigvals(loop.A) if loop.A.size else np.zeros(0, dtype=complex)


def check_cascade(
    problem: CascadeProblem,
    design: CascadeDesign,
    *,
    points: int | None = None,
    plants: int | None = None,
    seed: int | None = None,
    executor: Executor = SERIAL,
    outer_problem: Problem | None = None,
) -> CascadeCertificate:
    """Certify a cascade design: both loops on the checker, the two-loop system in state space.

    Parameters
    ----------
    problem : CascadeProblem
    design : CascadeDesign
    points, plants, seed
        Override both loops' ``[check]`` settings.
    outer_problem : Problem, optional
        The outer problem on the equivalent plant of ``design.inner`` when the caller holds it.

    Returns
    -------
    CascadeCertificate
        Each loop's certificate and the verdict of the two-loop system; ``status`` is ``pass``
        only when both loops and the system pass.
    """
    c2 = design.inner.controller
    if c2.dt is not None or design.outer.controller.dt is not None:
        raise InputError("a cascade design has continuous controllers", key="controller.dt")
    outer = outer_problem or problem.outer_problem(c2.num, c2.den)
    inner_cert = check_design(
        problem.inner, design.inner, points=points, plants=plants, seed=seed, executor=executor
    )
    outer_sample = checker_sample(outer, plants=plants, seed=seed)
    outer_cert = check_design(
        outer,
        design.outer,
        sample=outer_sample,
        points=points,
        plants=plants,
        seed=seed,
        executor=executor,
    )
    return cascade_certificate(problem, design, inner_cert, outer_cert, outer, outer_sample)


def cascade_certificate(
    problem: CascadeProblem,
    design: CascadeDesign,
    inner_cert: Certificate,
    outer_cert: Certificate,
    outer: Problem,
    outer_sample,
) -> CascadeCertificate:
    """The cascade certificate of two loop certificates (the checker's, on ``outer_sample``
    for the outer loop) and the two-loop system check on the same sample."""
    system = _system_check(problem, design, outer, outer_sample)
    if system.method == NYQUIST:
        system = replace(
            system,
            unstable_plants=outer_cert.unstable_plants,
            unstable_examples=outer_cert.unstable_examples,
        )
    elif system.stable != outer_cert.stable and not system.note:
        system = replace(
            system,
            unstable_plants=max(system.unstable_plants, 1),
            note="the state-space two-loop system and the outer certificate "
            "disagree on stability; the design is not certified",
        )
    if outer_cert.plants_checked != system.plants_checked:
        system = replace(
            system,
            unstable_plants=max(system.unstable_plants, 1),
            note="the outer certificate was not made on the checker's sample "
            "of the outer problem; the design is not certified",
        )
    return CascadeCertificate(inner=inner_cert, outer=outer_cert, system=system)


def _system_check(
    problem: CascadeProblem, design: CascadeDesign, outer: Problem, sample
) -> SystemCheck:
    raw = problem.raw
    ip, op = raw["inner"]["plant"], raw["outer"]["plant"]
    pairs = _member_pairs(ip, op, sample)
    delayed = any(parse_expression(text).has_delay for text in {p1 for p1, _, _ in pairs})
    if delayed or (outer.sensor is not None and outer.sensor.has_delay):
        return SystemCheck(
            len(pairs),
            0,
            float("nan"),
            (),
            "the outer loop has a delay: the two-loop system's stability is "
            "the outer certificate's Nyquist count on the exact equivalent plant",
            method=NYQUIST,
        )
    import control

    c1 = control.ss(design.outer.controller.to_control())
    c2 = control.ss(design.inner.controller.to_control())
    h1, h2 = (
        None if h is None else control.ss(h.transfer_function())
        for h in (outer.sensor, problem.inner.sensor)
    )
    worst, unstable = -np.inf, 0
    examples: list[str] = []
    cache: dict[str, object] = {}
    omega = np.logspace(
        np.log10(outer.check.omega_min), np.log10(outer.check.omega_max), EQUIVALENCE_FREQUENCIES
    )
    checked = sample.response(omega)
    mismatch = 0.0
    for i, (p1_text, p2_text, env) in enumerate(pairs):
        p1 = _rational_tf(p1_text, env, cache)
        p2 = _rational_tf(p2_text, env, cache)
        forward = _forward(p1, p2, c2, h2)
        poles = _closed_poles(forward, c1, h1)
        mismatch = max(mismatch, _relative_gap(_response(forward, omega), checked[i]))
        if poles.size:
            worst = max(worst, float(np.max(poles.real)))
        if not poles_stable(poles):
            unstable += 1
            if len(examples) < 5:
                examples.append(", ".join(f"{k}={v:.6g}" for k, v in env.items()) or p1_text)
    note = ""
    if mismatch > EQUIVALENCE_TOLERANCE:
        # the outer certificate was computed on another plant than the two-loop system's
        unstable = max(unstable, 1)
        note = (
            f"the equivalent plant checked differs from the state-space interconnection "
            f"by {mismatch:.3g} (relative); the design is not certified"
        )
    return SystemCheck(
        len(pairs), unstable, float(worst), tuple(examples), note, equivalence_gap=mismatch
    )


def _response(sys, omega: np.ndarray) -> np.ndarray:
    """The state-space model's response at ``jω``: ``C (jωI − A)⁻¹ B + D``."""
    import control

    return np.asarray(control.frequency_response(sys, omega).complex).ravel()


def _relative_gap(a: np.ndarray, b: np.ndarray) -> float:
    scale = np.maximum(np.abs(a), np.abs(b))
    with np.errstate(all="ignore"):
        gap = np.where(scale > 0, np.abs(a - b) / scale, 0.0)
    return float(np.max(gap)) if gap.size else 0.0


def _rational_tf(text: str, env: Mapping[str, float], cache: dict):
    e = cache.get(text)
    if e is None:
        e = cache[text] = parse_expression(text)
    return e.transfer_function({k: env[k] for k in e.parameters})


def _member_pairs(ip: Mapping, op: Mapping, sample) -> list[tuple[str, str, dict]]:
    """(P1 text, P2 text, parameter values) of every plant of the outer checker's sample."""
    if "expr" in ip and "expr" in op:
        params = {**ip.get("params", {}), **op.get("params", {})}
        fixed = {k: float(v) for k, v in params.items() if not isinstance(v, list)}
        pv = sample.parameter_values()
        if pv is None:
            return [(op["expr"], ip["expr"], fixed)]
        names, rows = pv
        return [
            (op["expr"], ip["expr"], {**fixed, **dict(zip(names, map(float, row), strict=True))})
            for row in rows
        ]
    p1, p2 = paired_members(ip, op)
    return [(a, b, {}) for a, b in zip(p1, p2, strict=True)]


def save_cascade_design(design: CascadeDesign, path: str | Path) -> Path:
    """Write the cascade design atomically as key-sorted JSON.

    Parameters
    ----------
    design : CascadeDesign
        The design to write.
    path : str or Path
        The file written (its folder must exist).

    Returns
    -------
    Path
        ``path``.
    """
    return atomic_write_json(path, design.to_json())


def load_cascade_design(path: str | Path) -> CascadeDesign:
    """Read a cascade design file (``qftsynth-cascade-design/1``); errors name the key.

    Parameters
    ----------
    path : str or Path
        A cascade design file.

    Returns
    -------
    CascadeDesign
        The inner and outer designs and the system's certificate, as stored.

    Raises
    ------
    InputError
        ``FILE: key: reason`` for a bad file.
    """
    path = Path(path)
    data = read_design_json(path)
    try:
        return cascade_design_from_dict(data)
    except InputError as err:
        raise err.located(file=str(path)) from None


def cascade_design_from_dict(data: object) -> CascadeDesign:
    """Validate a cascade design given as a mapping."""
    if not isinstance(data, dict):
        raise InputError("a cascade design must be a JSON object")
    reject_huge_integers(data)
    if data.get("format") == DESIGN_FORMAT:
        raise InputError(
            f"is a single-loop design ({DESIGN_FORMAT}); a cascade is checked "
            f"with a {CASCADE_DESIGN_FORMAT} file (qftsynth synth CASCADE --out "
            "DIR writes DIR/design.json)",
            key="format",
        )
    if data.get("format") != CASCADE_DESIGN_FORMAT:
        raise InputError(f"format must be {CASCADE_DESIGN_FORMAT!r}", key="format")
    allowed = {"format", "problem", "status", "inner", "outer"}
    for k in data:
        if k not in allowed:
            raise InputError(f"unknown key (expected one of {', '.join(sorted(allowed))})", key=k)
    loops = {}
    for loop in ("inner", "outer"):
        if loop not in data:
            raise InputError("missing required key", key=loop)
        try:
            loops[loop] = design_from_dict(data[loop])
        except InputError as err:
            raise err.located(key_prefix=loop) from None
    status = data.get("status", "unchecked")
    if status not in ("feasible", "failed", "unchecked"):
        raise InputError(f"unknown status {status!r}", key="status")
    problem = data.get("problem", "")
    if not isinstance(problem, str):
        raise InputError("must be a string", key="problem")
    return CascadeDesign(problem=problem, inner=loops["inner"], outer=loops["outer"], status=status)
