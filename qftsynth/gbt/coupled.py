"""The GBT azimuth and elevation axes together: a 2×2 surrogate and the coupled-loop check.

The per-axis surrogate of :mod:`qftsynth.gbt.model` has **no** coupling between the axes:
each axis is its own modal model (inputs ``rate_cmd`` and a disturbance ``torque`` of that
axis, outputs that axis's encoder and tip accelerometer).  The dissertation's §2.1.3 derives a
2×2 torque → angle model ``Y = P(s)·U`` (2.4), ``Y = [θ_az, θ_el]ᵀ``, ``U = [T_az, T_el]ᵀ``,
from the (non-public) FEA model and reports only its relative gain array (2.7) at s = 1
(2.5)–(2.6).  So the cross-axis part of the model below is **ours**, and its one constant is
calibrated to (2.7):

- the rigid-body modes of the two axes are coupled by a cross inertia: ``J·θ̈ = T`` with
  ``J = [[J_az, J_c], [J_c, J_el]]``, ``J_c = ε·sqrt(J_az·J_el)`` (a product of inertia of the
  moving structure between the two axis directions; the off-axis feed arm makes the GBT
  asymmetric).  At s = 1, where (2.7) is evaluated, ``P(1)`` is the rigid-body ``J⁻¹`` to
  within 2e−4 (the flexible modes' static residues are that small in the surrogate), so a
  coupling of the flexible modes alone would need cross participations about 20 times the
  modes' own to reach (2.7): the printed RGA is a rigid-body (inertia) coupling.  The flexible
  modes stay those of their own axis; ε does not depend on elevation;
- ``ε`` is the root of ``R_12(ε) = −115.8516e−6`` at 60° elevation, the off-diagonal RGA
  element printed in (2.7), with ``R`` computed from the torque → encoder structure at
  s = 1 as §2.1.3 does (``λ = P(1)``, ``R = λ ⊗ (λ⁻¹)ᵀ``).

With ``ε = 0`` every function here returns the SISO surrogate's axes exactly
(``tests/gbt/test_gbt_coupled.py``).

The ESO loop of each axis, ``u = H1'·(F_o·C_o·(F·r − y) − H2·y)`` (Fig. 3.4 of the
dissertation, observer (3.6)/(3.7)), is an LTI two-degree-of-freedom law; its feedback part is
the equivalent controller :func:`equivalent_controller`, which is what the 2×2 loop closes.

References
----------
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*. PhD
  dissertation, Case Western Reserve University: §2.1.3 (2.4)–(2.7), §3.1 (3.6)–(3.9),
  Fig. 3.4, (3.22).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import control
import numpy as np
import scipy.linalg
import scipy.optimize

from qftsynth.errors import InputError
from qftsynth.eso import ExtendedStateObserver
from qftsynth.modeling.rga import RgaResult, rga

from .model import load_data, structure, velocity_controller, wind_filter

__all__ = [
    "THESIS_RGA_OFFDIAGONAL",
    "THESIS_RGA_S",
    "coupled_structure",
    "coupling_factor",
    "response_on_grid",
    "coupled_position_loop",
    "position_plant",
    "disturbance_plant",
    "structure_rga",
    "EsoLoop",
    "eso_loop_from_design",
    "equivalent_controller",
    "reference_controller",
    "eso_law_state_space",
    "coupled_closed_loop",
    "closed_loop_poles",
    "wind_rms",
    "torque_path_peak",
    "track_joint_peak",
    "single_model_problems",
    "coupled_report",
    "format_report",
]

THESIS_RGA_OFFDIAGONAL = -115.8516e-6
"""The off-diagonal element of the RGA (2.7), §2.1.3 of the dissertation (R_12 = R_21)."""
THESIS_RGA_S = 1.0
"""Where §2.1.3 evaluates the gain λ = P(s) (2.5): s = 1 ("instead of gain at s = 0 ... at
s = 1"), because torque → angle has two poles at s = 0."""
AXES2 = ("az", "el")


# --------------------------------------------------------------------------- the 2×2 structure


def coupled_structure(elevation: float = 60.0, epsilon: float | None = None) -> control.StateSpace:
    """Open-velocity-loop structure of both axes: torques to tachs and encoders.

    The union of the two axes' :func:`qftsynth.gbt.structure` models (modal form (2.8)) with
    their rigid-body modes coupled through a cross inertia: the rigid-body angles obey
    ``J·[θ̈_az, θ̈_el]ᵀ = [T_az, T_el]ᵀ`` with ``J = [[J_az, J_c], [J_c, J_el]]``,
    ``J_c = ε·sqrt(J_az·J_el)`` (a product of inertia of the tipping structure between the
    two axis directions; the GBT's off-axis feed arm makes it asymmetric).  The flexible modes
    stay those of their own axis.  ``ε = 0`` gives the two SISO structures.

    Parameters
    ----------
    elevation : float
        Degrees.
    epsilon : float, optional
        The normalised cross inertia ε, ``|ε| < 1``; default :func:`coupling_factor`
        (calibrated to (2.7)).

    Returns
    -------
    control.StateSpace
        Inputs ``["torque_az", "torque_el"]``; outputs ``["tach_az", "tach_el",
        "encoder_az", "encoder_el"]``.  The torque → encoder block is the 2×2 ``P(s)`` of
        (2.4) with two poles at s = 0 on each element.
    """
    eps = coupling_factor() if epsilon is None else float(epsilon)
    if not (math.isfinite(eps) and abs(eps) < 1.0):
        raise InputError(f"must be finite with |epsilon| < 1, got {epsilon!r}", key="epsilon")
    parts = [structure(ax, elevation) for ax in AXES2]
    cal = load_data()["calibration"]
    J = np.array([float(cal[ax]["inertia"]) for ax in AXES2])
    jc = eps * math.sqrt(J[0] * J[1])
    Jinv = np.linalg.inv(np.array([[J[0], jc], [jc, J[1]]]))
    A = scipy.linalg.block_diag(*(np.asarray(p.A) for p in parts))
    N = A.shape[0]
    B = np.zeros((N, 2))
    C = np.zeros((4, N))  # tach_az, tach_el, enc_az, enc_el
    rigid_vel = []
    off = 0
    for a, p in enumerate(parts):
        rows = slice(off, off + p.nstates)
        B[rows, a] = np.asarray(p.B)[:, 0]
        C[a, rows] = np.asarray(p.C)[0]
        C[2 + a, rows] = np.asarray(p.C)[1]
        rigid_vel.append(off + 1)  # the rigid mode's (q, q̇) come first (modal_state_space)
        off += p.nstates
    # rigid-body mode of axis a: state q = sqrt(J_a)·θ_a (b = c = 1/sqrt(J_a) in structure()),
    # so its input row is sqrt(J_a)·(J⁻¹)_a,:
    for a, k in enumerate(rigid_vel):
        B[k, :] = math.sqrt(J[a]) * Jinv[a, :]
    return control.ss(
        A,
        B,
        C,
        np.zeros((4, 2)),
        inputs=["torque_az", "torque_el"],
        outputs=["tach_az", "tach_el", "encoder_az", "encoder_el"],
    )


def structure_rga(
    elevation: float = 60.0, s: complex = THESIS_RGA_S, epsilon: float | None = None
) -> RgaResult:
    """RGA (2.6) of the torque → encoder structure at ``s`` (2.5); §2.1.3 uses s = 1."""
    g = coupled_structure(elevation, epsilon)
    lam = _freq(g, s)[2:4, :]
    return rga(lam, s)


def _freq(sys: control.StateSpace, s: complex) -> np.ndarray:
    """``C (sI − A)⁻¹ B + D`` by a direct solve (no transfer-function polynomials)."""
    A, B, C, D = (np.asarray(m, dtype=complex) for m in (sys.A, sys.B, sys.C, sys.D))
    x = np.linalg.solve(s * np.eye(A.shape[0]) - A, B)
    return C @ x + D


def response_on_grid(sys: control.StateSpace, omega: np.ndarray) -> np.ndarray:
    """``C (jωI − A)⁻¹ B + D`` on a grid, through the eigen-decomposition of A (A of the GBT
    surrogate is diagonalisable: distinct lightly damped modes), checked against a direct
    solve at a few points."""
    A, B, C, D = (np.asarray(m) for m in (sys.A, sys.B, sys.C, sys.D))
    lam, V = np.linalg.eig(A)
    Bt, Ct = np.linalg.solve(V, B), C @ V
    s = 1j * np.asarray(omega, float)
    H = np.einsum("ik,fk,kj->fij", Ct, 1.0 / (s[:, None] - lam[None, :]), Bt) + D
    for k in np.linspace(0, s.size - 1, 7).astype(int):
        ref = _freq(sys, s[k])
        if np.max(np.abs(H[k] - ref)) > 1e-8 * max(np.max(np.abs(ref)), 1e-300):
            return np.array([_freq(sys, x) for x in s])
    return H


@functools.lru_cache(maxsize=4)
def coupling_factor(target: float = THESIS_RGA_OFFDIAGONAL, elevation: float = 60.0) -> float:
    """The coupling factor ε whose structure RGA at s = 1 has ``R_12 = target`` (2.7).

    Solved by Brent's method on ε ∈ (0, 0.5]; ``R_12 ≈ −ε²`` to leading order (the flexible
    modes add about 2e−4 to the diagonal of ``P(1)``), so the root is unique there.  The RGA
    fixes ``|ε|`` only: ``R`` is the same for ``−ε``; we take ε > 0.
    """
    if not (-0.5 < target < 0.0):
        raise InputError("must be in (-0.5, 0): a weak coupling with the RGA's sign", key="target")

    def f(eps: float) -> float:
        return float(np.real(structure_rga(elevation, THESIS_RGA_S, eps).matrix[0, 1])) - target

    return float(scipy.optimize.brentq(f, 1e-9, 0.5, xtol=1e-15, rtol=1e-13))


def coupled_position_loop(
    elevation: float = 60.0, epsilon: float | None = None
) -> control.StateSpace:
    """Both axes with their velocity loops closed (Fig. 2.2/2.14): the 2×2 position plant.

    Each axis's PI velocity loop :func:`qftsynth.gbt.velocity_controller` compares
    ``rate_gain·rate_cmd`` with that axis's tach, as in
    :func:`qftsynth.gbt.identification_model`; the disturbance torques add to the motor
    torques.

    Returns
    -------
    control.StateSpace
        Inputs ``["rate_cmd_az", "rate_cmd_el", "torque_az", "torque_el"]``, outputs
        ``["encoder_az", "encoder_el"]``.  With ``epsilon = 0`` the (axis, axis) blocks are
        :func:`qftsynth.gbt.position_loop` of each axis (encoder row).
    """
    g = coupled_structure(elevation, epsilon)
    g = control.ss(
        g.A,
        g.B,
        g.C,
        g.D,
        inputs=["tau_az", "tau_el"],
        outputs=["tach_az", "tach_el", "encoder_az", "encoder_el"],
        name="structure",
    )
    blocks: list[Any] = [g]
    cal = load_data()["calibration"]
    for ax in AXES2:
        cv = control.ss(velocity_controller(ax))
        blocks.append(
            control.ss(
                cv.A,
                cv.B,
                cv.C,
                cv.D,
                inputs=[f"verr_{ax}"],
                outputs=[f"tauc_{ax}"],
                name=f"velocity_pi_{ax}",
            )
        )
        blocks.append(
            control.summing_junction(
                inputs=[f"vref_{ax}", f"-tach_{ax}"], output=f"verr_{ax}", name=f"sum_v_{ax}"
            )
        )
        blocks.append(
            control.summing_junction(
                inputs=[f"tauc_{ax}", f"torque_{ax}"], output=f"tau_{ax}", name=f"sum_t_{ax}"
            )
        )
        blocks.append(
            control.ss(
                [],
                [],
                [],
                [[cal[ax]["rate_gain"]]],
                inputs=[f"rate_cmd_{ax}"],
                outputs=[f"vref_{ax}"],
                name=f"kref_{ax}",
            )
        )
    ins = ["rate_cmd_az", "rate_cmd_el", "torque_az", "torque_el"]
    outs = ["encoder_az", "encoder_el"]
    sys = control.interconnect(blocks, inplist=ins, outlist=outs, inputs=ins, outputs=outs)
    return control.ss(sys.A, sys.B, sys.C, sys.D, inputs=ins, outputs=outs)


def _sub(sys: control.StateSpace, cols: slice, names: Sequence[str]) -> control.StateSpace:
    return control.ss(
        sys.A,
        np.asarray(sys.B)[:, cols],
        sys.C,
        np.asarray(sys.D)[:, cols],
        inputs=list(names),
        outputs=list(sys.output_labels),
    )


def position_plant(elevation: float = 60.0, epsilon: float | None = None) -> control.StateSpace:
    """The 2×2 rate command → encoder plant the position loops close (MIMO problem plant)."""
    return _sub(
        coupled_position_loop(elevation, epsilon), slice(0, 2), ["rate_cmd_az", "rate_cmd_el"]
    )


def disturbance_plant(elevation: float = 60.0, epsilon: float | None = None) -> control.StateSpace:
    """The 2×2 disturbance torque → encoder path ``G_d`` (position loops open)."""
    return _sub(coupled_position_loop(elevation, epsilon), slice(2, 4), ["torque_az", "torque_el"])


# --------------------------------------------------------------------------- the ESO loop


@dataclass(frozen=True)
class EsoLoop:
    """One axis's ESO two-degree-of-freedom law ``u = H1'·(F_o·C_o·(F·r − y) − H2·y)``.

    Attributes
    ----------
    eso : ExtendedStateObserver
        Order n, b0, ω0 (3.6)/(3.7), gains by bandwidth parameterisation.
    controller : control.TransferFunction
        Outer controller C_o.
    feedforward : control.TransferFunction
        ESO feed-forward F_o (the notch of §3.2).
    prefilter : control.TransferFunction
        Prefilter F.
    name : str
    """

    eso: ExtendedStateObserver
    controller: control.TransferFunction
    feedforward: control.TransferFunction
    prefilter: control.TransferFunction
    name: str = ""


def _tf1(x: Any) -> control.TransferFunction:
    if x is None:
        return control.tf([1.0], [1.0])
    return x.to_control() if hasattr(x, "to_control") else control.tf(x)


def eso_loop_from_design(design: Any, name: str = "") -> EsoLoop:
    """A :class:`qftsynth.design.Design` with an ``eso`` block as an :class:`EsoLoop`."""
    e = getattr(design, "eso", None)
    if e is None:
        raise InputError("the design has no 'eso' block (not an ESO design)", key="eso")
    return EsoLoop(
        ExtendedStateObserver(int(e.order), float(e.b0), float(e.omega0)),
        _tf1(design.controller),
        _tf1(e.feedforward),
        _tf1(design.prefilter),
        name or getattr(design, "name", ""),
    )


def _numden(sys: control.TransferFunction) -> tuple[np.ndarray, np.ndarray]:
    return (
        np.atleast_1d(np.squeeze(np.asarray(sys.num[0][0], float))),
        np.atleast_1d(np.squeeze(np.asarray(sys.den[0][0], float))),
    )


def _observer_polynomials(eso: ExtendedStateObserver) -> tuple[np.ndarray, np.ndarray, float]:
    """``D(s) = (s + ω0)^(n+1)``, ``D(s) − l_{n+1}`` and ``l_{n+1}`` (bandwidth gains, §3.1.2).

    ``D − l_{n+1}`` is formed from its roots ``0`` and ``−ω0·(1 − ζ^k)``, ``ζ = e^{2πi/(n+1)}``
    (exact factorisation; the subtraction would cancel digits when ω0 is large).
    """
    n, w0 = eso.order, eso.omega0
    D = np.poly(np.full(n + 1, -w0))
    zeta = np.exp(2j * np.pi * np.arange(1, n + 1) / (n + 1))
    Dm = np.real(np.poly(np.r_[0.0, -w0 * (1.0 - zeta)]))
    return D, Dm, float(math.comb(n + 1, n + 1) * w0 ** (n + 1))


def equivalent_controller(loop: EsoLoop) -> control.TransferFunction:
    """Feedback part of the ESO law: ``C_eq = H1'·(F_o·C_o + H2)``, in closed form.

    From the observer (3.6)/(3.7), ``f̂ = l_{n+1}·(sⁿ·y − b0·u)/D`` with
    ``D(s) = (s + ω0)^(n+1)``; the law ``u = u0 − f̂/b0`` gives ``u = H1'·(u0 − H2·y)``,
    ``H1' = D/(D − l_{n+1})``, ``H2 = l_{n+1}·sⁿ/(b0·D)`` (Fig. 3.3, the form of (3.9)), and
    with ``u0 = F_o·C_o·(F·r − y)`` (Fig. 3.4) the feedback part is, for
    ``F_o·C_o = N/M``,

        C_eq = (N·D + (l_{n+1}/b0)·sⁿ·M) / (M·(D − l_{n+1})),

    with the pole of ``H1'`` at s = 0 (integral action).  The loop
    ``u = C_r·r − C_eq·y`` (:func:`reference_controller`) closes the plant through ``C_eq``
    only, so the 2×2 loop ``diag(C_eq,az, C_eq,el)`` is the one the MIMO checker tests.
    """
    N, M = _numden(loop.feedforward * loop.controller)
    D, Dm, l_last = _observer_polynomials(loop.eso)
    sn = np.r_[1.0, np.zeros(loop.eso.order)]
    num = np.polyadd(np.polymul(N, D), (l_last / loop.eso.b0) * np.polymul(sn, M))
    den = np.polymul(M, Dm)
    lead = den[0]
    return control.tf(num / lead, den / lead)


def reference_controller(loop: EsoLoop) -> control.TransferFunction:
    """Reference part of the ESO law, ``C_r = H1'·F_o·C_o·F`` (``u = C_r·r − C_eq·y``)."""
    N, M = _numden(loop.prefilter * loop.feedforward * loop.controller)
    D, Dm, _ = _observer_polynomials(loop.eso)
    den = np.polymul(M, Dm)
    return control.tf(np.polymul(N, D) / den[0], den / den[0])


def eso_law_state_space(loop: EsoLoop) -> control.StateSpace:
    """The ESO law as an interconnection of its blocks: inputs ``[r, y]``, output ``u``.

    ``r → F → (+) → F_o → C_o → u0``, ``−y`` into the junction, the observer
    :meth:`ExtendedStateObserver.state_space` (3.7) fed with ``u`` and ``y``, and
    ``u = u0 − f̂/b0``, wired by :func:`control.interconnect` — independent of the closed
    form, which it must equal: ``u = C_r·r − C_eq·y``.
    """
    eso = loop.eso
    obs = eso.state_space()
    obs = control.ss(obs.A, obs.B, obs.C, obs.D, inputs=["u", "y"], outputs=["f_hat"], name="eso")

    def blk(tf: control.TransferFunction, i: str, o: str, name: str) -> control.StateSpace:
        s = control.ss(tf)
        return control.ss(s.A, s.B, s.C, s.D, inputs=[i], outputs=[o], name=name)

    F = blk(loop.prefilter, "r", "rf", "F")
    Fo = blk(loop.feedforward, "e", "ef", "Fo")
    Co = blk(loop.controller, "ef", "u0", "Co")
    e = control.summing_junction(inputs=["rf", "-y"], output="e", name="sum_e")
    gain = control.ss(
        [], [], [], [[-1.0 / eso.b0]], inputs=["f_hat"], outputs=["fb"], name="inv_b0"
    )
    law = control.summing_junction(inputs=["u0", "fb"], output="u", name="sum_u")
    sys = control.interconnect(
        [F, Fo, Co, e, obs, gain, law],
        inplist=["r", "y"],
        outlist=["u"],
        inputs=["r", "y"],
        outputs=["u"],
    )
    return control.ss(sys.A, sys.B, sys.C, sys.D, inputs=["r", "y"], outputs=["u"])


# --------------------------------------------------------------------------- the 2×2 loop


def _diag_ss(ctrls: Sequence[control.TransferFunction]) -> control.StateSpace:
    blocks = [control.ss(c) for c in ctrls]
    return control.append(*blocks)


def coupled_closed_loop(
    elevation: float, controllers: Sequence[control.TransferFunction], epsilon: float | None = None
) -> control.StateSpace:
    """The 2×2 loop ``u = −diag(C_az, C_el)·y`` on :func:`coupled_position_loop`.

    Built in state space from the surrogate (not from the problem file's expressions), so it is
    an independent check of the MIMO checker's stability verdict.

    Returns
    -------
    control.StateSpace
        Inputs ``["torque_az", "torque_el"]`` (disturbance torques), outputs
        ``["encoder_az", "encoder_el", "rate_cmd_az", "rate_cmd_el"]``.
    """
    if len(controllers) != 2:
        raise InputError("two controllers (az, el)", key="controllers")
    P = coupled_position_loop(elevation, epsilon)
    P = control.ss(
        P.A,
        P.B,
        P.C,
        P.D,
        inputs=["rate_cmd_az", "rate_cmd_el", "torque_az", "torque_el"],
        outputs=["encoder_az", "encoder_el"],
        name="P",
    )
    K = _diag_ss([-c for c in controllers])
    K = control.ss(
        K.A,
        K.B,
        K.C,
        K.D,
        inputs=["encoder_az", "encoder_el"],
        outputs=["rate_cmd_az", "rate_cmd_el"],
        name="K",
    )
    ins = ["torque_az", "torque_el"]
    outs = ["encoder_az", "encoder_el", "rate_cmd_az", "rate_cmd_el"]
    sys = control.interconnect([P, K], inplist=ins, outlist=outs, inputs=ins, outputs=outs)
    return control.ss(sys.A, sys.B, sys.C, sys.D, inputs=ins, outputs=outs)


def closed_loop_poles(
    elevation: float, controllers: Sequence[control.TransferFunction], epsilon: float | None = None
) -> np.ndarray:
    """Eigenvalues of :func:`coupled_closed_loop`."""
    return np.linalg.eigvals(np.asarray(coupled_closed_loop(elevation, controllers, epsilon).A))


def wind_rms(
    elevation: float, controllers: Sequence[control.TransferFunction], epsilon: float | None = None
) -> np.ndarray:
    """RMS encoder error of each axis under wind torque on both axes, by a Lyapunov solve.

    Each axis's torque is independent unit-intensity white noise through the wind filter
    ``H(s)`` of (3.22) (as in the SISO ``disturbance_rms`` spec, whose ratio to the legacy PID
    does not depend on the scale).  The RMS is the H2 norm of each row of
    ``(I + P·C)⁻¹·G_d·diag(H, H)``: ``sqrt(diag(C_c X C_cᵀ))`` with ``A X + X Aᵀ + B Bᵀ = 0``.

    Returns
    -------
    ndarray, shape (2,)
        ``[rms_az, rms_el]``.
    """
    cl = coupled_closed_loop(elevation, controllers, epsilon)
    cl = control.ss(
        cl.A,
        cl.B,
        np.asarray(cl.C)[:2],
        np.asarray(cl.D)[:2],
        inputs=["torque_az", "torque_el"],
        outputs=["encoder_az", "encoder_el"],
    )
    H = control.ss(wind_filter())
    sys = control.series(control.append(H, H), cl)
    A, B, C, D = (np.asarray(m) for m in (sys.A, sys.B, sys.C, sys.D))
    if np.max(np.abs(D)) > 0:
        raise InputError("the wind path has a feed-through: infinite RMS", key="controllers")
    if np.max(np.linalg.eigvals(A).real) >= 0:
        return np.array([math.inf, math.inf])
    X = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    return np.sqrt(np.maximum(np.diag(C @ X @ C.T), 0.0))


def torque_path_peak(
    elevation: float,
    controllers: Sequence[control.TransferFunction],
    omega: np.ndarray,
    epsilon: float | None = None,
) -> np.ndarray:
    """Peak over ``omega`` of each element of the torque → encoder map ``(I + P·C)⁻¹·G_d``.

    The map of the track-joint torque disturbance (§3.2.3); element (i, j) is axis j's torque
    to axis i's encoder.  Evaluated by direct solves on the closed-loop state space.

    Returns
    -------
    ndarray, shape (2, 2)
    """
    cl = coupled_closed_loop(elevation, controllers, epsilon)
    A, B, C = np.asarray(cl.A), np.asarray(cl.B), np.asarray(cl.C)[:2]
    eye = np.eye(A.shape[0])
    peak = np.zeros((2, 2))
    for w in np.asarray(omega, float):
        g = C @ np.linalg.solve(1j * w * eye - A, B)
        peak = np.maximum(peak, np.abs(g))
    return peak


def axis_map(values: Mapping[str, Any]) -> dict[str, Any]:
    """``{"az": ..., "el": ...}`` in axis order (helper for reports)."""
    return {ax: values[ax] for ax in AXES2}


# --------------------------------------------------------------------------- the report


def track_joint_peak(
    elevation: float,
    controllers: Sequence[control.TransferFunction],
    axis: int,
    epsilon: float | None = None,
    duration: float = 40.0,
    dt: float = 0.005,
) -> np.ndarray:
    """Peak encoder error of both axes for a track-joint torque event on ``axis`` (0 = az).

    The event of :func:`qftsynth.gbt.sim.track_joint_torque` (raised-cosine rise, hold,
    release; unit amplitude) on the continuous 2×2 loop :func:`coupled_closed_loop`
    (``qftsynth compare`` simulates the sampled loop at Ts = 0.02 s, so its figures differ
    slightly).

    Returns
    -------
    ndarray, shape (2,)
        ``[peak |e_az|, peak |e_el|]``.
    """
    from .sim import track_joint_torque

    cl = coupled_closed_loop(elevation, controllers, epsilon)
    t = np.arange(0.0, duration, dt)
    u = np.zeros((2, t.size))
    u[axis] = track_joint_torque(t)
    y = np.asarray(control.forced_response(cl, t, u).outputs)[:2]
    return np.max(np.abs(y), axis=1)


def single_model_problems(path: str) -> list[tuple[str, Any]]:
    """The problem of a ``qftsynth-mimo/1`` model-list file split into one problem per model.

    The MIMO checker reports each element's worst case over the sample; to report it per
    elevation, each model is checked on its own (same specs, grid and checker).
    """
    import tomllib
    from pathlib import Path

    from qftsynth.mimo.problem import mimo_from_dict

    p = Path(path)
    data = tomllib.loads(p.read_text(encoding="utf-8"))
    plant = data["plant"]
    out = []
    for name, m in zip(plant["names"], plant["models"], strict=True):
        d = dict(data)
        d["plant"] = {"models": [m], "names": [name], "nominal": 0}
        out.append((name, mimo_from_dict(d, base=p.parent, path=p)))
    return out


def coupled_report(problem: str, designs: Sequence[str]) -> dict[str, Any]:
    """The coupled-loop check of SISO design pairs: per design, elevation and element.

    Parameters
    ----------
    problem : str
        A ``qftsynth-mimo/1`` file of the GBT az/el plant (``problems/mimo/gbt-azel*.toml``).
    designs : sequence of str
        ``qftsynth-mimo-design/1`` files whose ``parameters`` name the SISO designs
        (``{"az": {"design": ...}, "el": {...}}``, as the generator writes them), looked up
        next to the MIMO design first, then in ``problems/designs/``.

    Returns
    -------
    dict
        ``rga``: the structure RGA at s = 1 per elevation (and at s = j);
        ``designs``: per design the MIMO checker's verdict on the whole problem, the per
        elevation excess of every element (the checker on each model alone), the largest
        closed-loop real part from :func:`closed_loop_poles` (coupled and SISO), the wind RMS
        of the coupled loop and of the two SISO loops (:func:`wind_rms`) and the
        track-joint peaks.
    """
    from pathlib import Path

    from qftsynth.design import load_design
    from qftsynth.mimo import check_mimo, load_mimo, load_mimo_design

    root = Path(problem).resolve().parents[2]
    prob = load_mimo(problem)
    per_model = single_model_problems(problem)
    els = [float(n.rsplit("el", 1)[1]) for n, _ in per_model]
    rep: dict[str, Any] = {
        "problem": prob.name,
        "epsilon": coupling_factor(),
        "rga": [],
        "designs": [],
    }
    for el in els:
        rep["rga"].append(
            {
                "elevation": el,
                "R_s1": structure_rga(el).matrix.tolist(),
                "R12_sj": complex(structure_rga(el, 1j).matrix[0, 1]),
            }
        )
    for dpath in designs:
        md = load_mimo_design(dpath)
        cert = check_mimo(prob, md)
        ctrls = []
        for ax in AXES2:
            fname = f"{md.parameters[ax]['design']}.json"
            here = Path(dpath).resolve().parent / fname
            d = load_design(here if here.exists() else root / "problems" / "designs" / fname)
            ctrls.append(equivalent_controller(eso_loop_from_design(d)))
        rows = []
        for (_name, sub), el in zip(per_model, els, strict=True):
            c = check_mimo(sub, md)
            pc = closed_loop_poles(el, ctrls)
            p0 = closed_loop_poles(el, ctrls, 0.0)
            rc, r0 = wind_rms(el, ctrls), wind_rms(el, ctrls, 0.0)
            tj = [track_joint_peak(el, ctrls, a) for a in range(2)]
            rows.append(
                {
                    "elevation": el,
                    "checker_status": c.status,
                    "excess_db": {r.label: r.worst_excess_db for r in c.specs},
                    "max_real_coupled": float(pc.real.max()),
                    "max_real_siso": float(p0.real.max()),
                    "wind_rms_coupled": rc.tolist(),
                    "wind_rms_siso": r0.tolist(),
                    "track_joint_peak_coupled": [float(tj[0][0]), float(tj[1][1])],
                    "track_joint_cross_peak": [float(tj[0][1]), float(tj[1][0])],
                }
            )
        rep["designs"].append(
            {
                "design": md.name,
                "status": cert.status,
                "stable": cert.stability.stable,
                "worst": {r.label: (r.worst_excess_db, r.at_omega, r.at_plant) for r in cert.specs},
                "rows": rows,
            }
        )
    return rep


def format_report(rep: Mapping[str, Any]) -> str:
    """Markdown tables of :func:`coupled_report`."""
    lines = [
        f"problem {rep['problem']}, cross inertia ε = {rep['epsilon']:.6g}",
        "",
        "| elevation | R_11 (s = 1) | R_12 (s = 1) | R_12 (s = j) |",
        "|---|---|---|---|",
    ]
    for r in rep["rga"]:
        R = r["R_s1"]
        lines.append(
            f"| {r['elevation']:g} | {R[0][0]:.7f} | {R[0][1]:.5e} | "
            f"{r['R12_sj'].real:.5e}{r['R12_sj'].imag:+.1e}j |"
        )
    for d in rep["designs"]:
        labels = list(d["worst"])
        lines += [
            "",
            f"### {d['design']}: MIMO checker {d['status'].upper()}, stable {d['stable']}",
            "",
            "| elevation | "
            + " | ".join(f"{x} (dB)" for x in labels)
            + " | max Re λ coupled / SISO | wind RMS az, el: coupled / SISO − 1 |"
            " track-joint peak az, el (coupled) |",
            "|---" * (len(labels) + 4) + "|",
        ]
        for r in d["rows"]:
            ex = " | ".join(f"{r['excess_db'][x]:+.3f}" for x in labels)
            dw = [
                c / s - 1.0 for c, s in zip(r["wind_rms_coupled"], r["wind_rms_siso"], strict=True)
            ]
            lines.append(
                f"| {r['elevation']:g} | {ex} | {r['max_real_coupled']:.5f} / "
                f"{r['max_real_siso']:.5f} | {dw[0]:.1e}, {dw[1]:.1e} | "
                f"{r['track_joint_peak_coupled'][0]:.4f}, "
                f"{r['track_joint_peak_coupled'][1]:.4f} |"
            )
        w = " | ".join(
            f"{k} {v[0]:+.3f} dB at {v[1]:.4g} rad/s ({v[2]})" for k, v in d["worst"].items()
        )
        lines += ["", f"worst over the sample: {w}"]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m qftsynth.gbt.coupled PROBLEM DESIGN...``: print :func:`format_report`."""
    import argparse
    import json

    ap = argparse.ArgumentParser(
        prog="python -m qftsynth.gbt.coupled",
        description="coupled-loop check of GBT az/el design pairs",
    )
    ap.add_argument("problem")
    ap.add_argument("designs", nargs="+")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    rep = coupled_report(a.problem, a.designs)
    if a.json:
        print(json.dumps(rep, indent=1, default=str))
    else:
        print(format_report(rep))
    return 0 if all(d["status"] == "pass" for d in rep["designs"]) else 1


if __name__ == "__main__":
    raise SystemExit(main())
