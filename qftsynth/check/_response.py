"""Frequency responses of a design's loop maps, for each plant form.

Sampled plants: every closed-loop map of one design for plant responses × frequencies
(:func:`loop_response`, eqs. 3.9, 3.13, 3.15 of Ranka 2016 for the ESO loop).  Disk families:
each map is a Möbius map of the plant response (:func:`mobius`), so the image of a disk of
plants is a disk and its extreme magnitudes are exact (:func:`disk_extremes`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..design import Design
from ..specs import LoopMap, Spec

if TYPE_CHECKING:
    from ..problem import Problem


@dataclass(frozen=True)
class LoopResponse:
    """Closed-loop functions of one design for plants × frequencies (eqs. 3.9, 3.13, 3.15).

    Parameters
    ----------
    P : ndarray, shape (n_plants, n_freq)
        Complex plant responses.
    C_total : ndarray, shape (n_plants, n_freq)
        The whole feedback controller's response (``C`` for a plain design).
    S, T : ndarray, shape (n_plants, n_freq)
        Sensitivity ``1/(1 + L)`` and complementary sensitivity ``L/(1 + L)``.
    tracking, tracking_no_f : ndarray, shape (n_plants, n_freq)
        Reference to output with and without the prefilter.
    eso_sensitivity, model_matching : ndarray, optional
        For ESO designs, the complex maps bounded by Ranka (2016), eqs. (3.13) and (3.15).
    reference_effort : ndarray, optional
        Reference to the actuator command through the prefilter.
    omega : ndarray, optional
        The frequencies, rad/s.
    C : ndarray, optional
        The controller alone (for ``general`` specs).
    H : ndarray, optional
        The sensor's response (None: H = 1).
    """

    P: np.ndarray
    C_total: np.ndarray
    S: np.ndarray
    T: np.ndarray
    tracking: np.ndarray  # r -> y with the prefilter
    tracking_no_f: np.ndarray  # r -> y without the prefilter (spread form)
    eso_sensitivity: np.ndarray | None = None
    model_matching: np.ndarray | None = None
    reference_effort: np.ndarray | None = None  # r -> u through the prefilter, F·C·S
    omega: np.ndarray | None = None
    C: np.ndarray | None = None  # the controller alone (general maps)
    H: np.ndarray | None = None  # the sensor, None for H = 1

    def quantity(self, spec: Spec) -> np.ndarray | None:
        """The closed-loop map that ``spec`` bounds (:attr:`KindInfo.map`), or None when it is
        not one map.

        Parameters
        ----------
        spec : Spec
            A magnitude spec.

        Returns
        -------
        ndarray or None
            Complex values, shape (n_plants, n_freq); None where the quantity is not one map:
            a time response (simulated, :mod:`.timedomain`), an integral over frequency, a
            property of the loop's crossings or a sum of two weighted magnitudes
            (:func:`rp_excess`).
        """
        loop_map = spec.info.map
        return None if loop_map is None else _QUANTITY[loop_map](self, spec)

    def _general(self, spec: Spec) -> np.ndarray:
        assert self.omega is not None  # loop_response sets it
        a, b, c, d = spec.general_coefficients(self.P, self.H, self.omega)
        with np.errstate(all="ignore"):
            return (a + b * self.C) / (c + d * self.C)


_QUANTITY: dict[LoopMap, Callable[[LoopResponse, Spec], np.ndarray | None]] = {
    LoopMap.T: lambda lr, spec: lr.T,
    LoopMap.S: lambda lr, spec: lr.S,
    LoopMap.PS: lambda lr, spec: lr.P * lr.S,
    LoopMap.CS: lambda lr, spec: lr.C_total * lr.S,
    LoopMap.FCS: lambda lr, spec: lr.reference_effort,
    # the spread form compares members without the prefilter, which scales them all alike
    LoopMap.FPCS: lambda lr, spec: lr.tracking_no_f if spec.form == "spread" else lr.tracking,
    LoopMap.GENERAL: LoopResponse._general,
    LoopMap.ESO_S: lambda lr, spec: lr.eso_sensitivity,
    LoopMap.ESO_MM: lambda lr, spec: lr.model_matching,
}
"""Each closed-loop map from the functions of one :class:`LoopResponse`."""


def _eso_closed_forms(order: int, b0: float, omega0: float, s: np.ndarray):
    """H1'(jω) and H2(jω) of the linear ESO, from :mod:`qftsynth.eso`.

    See docs/architecture.md#the-linear-eso.
    """
    from ..eso import ExtendedStateObserver

    eso = ExtendedStateObserver(order=order, b0=b0, omega0=omega0)
    w = np.imag(s)
    return eso.h1_prime_response(w), eso.h2_response(w)


def controller_response(design: Design, omega: np.ndarray, sampled: bool = False) -> np.ndarray:
    """C at ``omega``; ``sampled``: the plant responses are already those of the ZOH-sampled
    plant (a sampled-data problem), so the discrete C enters as C(e^{jωTs}) alone."""
    c = design.controller
    resp = c.frequency_response(omega)
    if c.is_discrete and not sampled:
        # sampled-data loop seen from continuous time: C(e^{jωT}) times ZOH/T (first harmonic)
        x = 1j * omega * c.dt
        resp = resp * np.where(np.abs(x) > 1e-12, (1 - np.exp(-x)) / np.where(x == 0, 1, x), 1)
    return resp


def loop_response(
    design: Design,
    P: np.ndarray,
    omega: np.ndarray,
    sensor: np.ndarray | None = None,
    *,
    sampled: bool = False,
) -> LoopResponse:
    """All closed-loop functions of ``design`` for plant responses ``P`` (n_plants, n_freq).

    ``sensor`` is the feedback-path response ``H(jω)`` (None: H = 1); the loop is then
    ``L = P·C·H``, ``S = 1/(1+L)``, ``T = L/(1+L)`` and the reference reaches the output as
    ``F·P·C·S`` and the actuator as ``F·C·S``.  ``sampled``: ``P`` holds the ZOH-sampled
    responses ``P_d(e^{jωTs})`` of a sampled-data problem and the loop is the discrete
    ``P_d·C`` (:mod:`qftsynth.sampling`).

    Parameters
    ----------
    design : Design
        The controller, prefilter and (for ESO designs) observer and feed-forward filter.
    P : ndarray, shape (n_plants, n_freq)
        Complex plant responses ``P(jω)`` (or ``P_d(e^{jωTs})`` when ``sampled``).
    omega : ndarray, shape (n_freq,)
        Frequencies in rad/s.
    sensor : ndarray, shape (n_freq,), optional
        The sensor's response ``H(jω)``; None for H = 1.
    sampled : bool
        Whether ``P`` holds ZOH-sampled responses and the controller is evaluated at
        ``e^{jωTs}``.

    Returns
    -------
    LoopResponse
        The complex closed-loop functions, each of shape (n_plants, n_freq); for an ESO design
        ``C_total = H1'·(F_o·C_o + H2)``, ``S = 1/(1 + P·C_total)`` and the ESO's sensitivity and
        model matching (Ranka (2016), eqs. (3.9), (3.13), (3.15)).
    """
    w = np.asarray(omega, dtype=float)
    s = 1j * w
    C = controller_response(design, w, sampled)[None, :]
    F = design.prefilter.frequency_response(w)[None, :] if design.prefilter else 1.0
    H = None if sensor is None else np.asarray(sensor)[None, :]
    with np.errstate(all="ignore"):
        if design.eso is None:
            L = P * C if H is None else P * C * H
            S = 1.0 / (1.0 + L)
            T = L * S
            r_to_y = T if H is None else P * C * S
            return LoopResponse(
                P=P,
                C_total=np.broadcast_to(C, P.shape),
                S=S,
                T=T,
                tracking=F * r_to_y,
                tracking_no_f=r_to_y,
                reference_effort=F * C * S,
                omega=w,
                C=C,
                H=None if H is None else H[0],
            )
        e = design.eso
        if design.controller.dt is not None:
            # a discrete ESO design is the linear ESO mapped by Tustin: its observer responds
            # at e^{jωTs} as the continuous one at the warped frequency jν
            from ..sampling import warp

            dt = float(design.controller.dt)
            # z = -1 (ω = π/Ts) is ν = ∞: the observer's limit there, taken just below
            s = 1j * warp(np.minimum(w, (1 - 1e-9) * math.pi / dt), dt)
        h1p, h2 = _eso_closed_forms(e.order, e.b0, e.omega0, s)
        fo = e.feedforward.frequency_response(w)
        c_tot = h1p * (fo * C + h2)
        L = P * c_tot
        S = 1.0 / (1.0 + L)
        T = L * S
        r_to_y = P * h1p * fo * C * S
        eso_loop = P * h1p * h2
        es = 1.0 / (1.0 + eso_loop)
        mm = P * h1p * fo * es
        return LoopResponse(
            P=P,
            C_total=np.broadcast_to(c_tot, P.shape),
            S=S,
            T=T,
            tracking=F * r_to_y,
            tracking_no_f=r_to_y,
            eso_sensitivity=es,
            model_matching=mm,
            # r -> u: the reference reaches the rate command through F·F_o·C_o
            reference_effort=F * h1p * fo * C * S,
            omega=w,
        )


# -- stability ------------------------------------------------------------------------------


def controller_polynomials(design: Design) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) of the whole feedback controller (C_total = H1'·(F_o·C_o + H2) for ESO).

    Parameters
    ----------
    design : Design
        A plain or an ESO design (continuous or discrete).

    Returns
    -------
    num, den : ndarray
        Coefficients of the whole feedback controller, highest power first (in z for a discrete
        design).
    """
    c = design.controller
    cn, cd = np.array(c.num), np.array(c.den)
    if design.eso is None:
        return cn, cd
    from ..eso import ExtendedStateObserver, total_controller

    e = design.eso
    if c.is_discrete:
        # a discrete ESO design: the whole law mapped by Tustin (qftsynth.sampling)
        tf = design.c_total()
    else:
        tf = total_controller(
            ExtendedStateObserver(order=e.order, b0=e.b0, omega0=e.omega0),
            c.to_control(),
            e.feedforward.to_control(),
        )
    return (
        np.atleast_1d(np.asarray(tf.num[0][0], dtype=float)),
        np.atleast_1d(np.asarray(tf.den[0][0], dtype=float)),
    )


def sensor_at(sensor, omega: np.ndarray) -> np.ndarray | None:
    """H(jω) of the problem's sensor (an Expression), None without one."""
    return None if sensor is None else sensor.frequency_response(np.asarray(omega, float))


def mobius(design: Design, spec: Spec, omega: np.ndarray, sensor: np.ndarray | None = None):
    """Coefficients (a, b, c, d) with the spec's quantity = (a·P + b)/(c·P + d) per frequency.

    Every closed-loop function of one plant is a Möbius map of the plant response P, which
    maps a disk of plants onto a disk (used for disk families, see :func:`disk_worst`).
    ``sensor`` is H(jω) of a feedback-path sensor (None: H = 1).
    """
    w = np.asarray(omega, dtype=float)
    one, zero = np.ones(w.size, dtype=complex), np.zeros(w.size, dtype=complex)
    C = controller_response(design, w)
    F = design.prefilter.frequency_response(w) if design.prefilter else one
    H = one if sensor is None else np.asarray(sensor, dtype=complex)
    loop_map = spec.info.map
    if loop_map is None:
        raise ValueError(f"{spec.kind} bounds no one closed-loop map: no Möbius form")
    if loop_map is LoopMap.GENERAL:
        # the user's coefficients are affine in P: read them off at P = 0 and P = 1
        k0 = spec.general_coefficients(zero[None, :], H, w)
        k1 = spec.general_coefficients(one[None, :], H, w)
        (a0, b0, c0, d0), (a1, b1, c1, d1) = ([x[0] for x in k0], [x[0] for x in k1])
        return (a1 - a0) + (b1 - b0) * C, a0 + b0 * C, (c1 - c0) + (d1 - d0) * C, c0 + d0 * C
    if loop_map is LoopMap.FCS and design.eso is None:
        return zero, F * C, C * H, one
    if design.eso is None:
        c_tot, g, eso_l, eso_g = C, C, None, None
    else:
        e = design.eso
        h1p, h2 = _eso_closed_forms(e.order, e.b0, e.omega0, 1j * w)
        fo = e.feedforward.frequency_response(w)
        c_tot, g, eso_l, eso_g = h1p * (fo * C + h2), h1p * fo * C, h1p * h2, h1p * fo
    if loop_map is LoopMap.ESO_S:
        return zero, one, eso_l, one
    if loop_map is LoopMap.ESO_MM:
        return eso_g, zero, eso_l, one
    # (a, b) of the loop's maps over the common denominator c·P + d = C_total·H·P + 1
    num = {
        LoopMap.T: (c_tot * H, zero),
        LoopMap.S: (zero, one),
        LoopMap.PS: (one, zero),
        LoopMap.CS: (zero, c_tot),
        LoopMap.FCS: (zero, g * F),
        LoopMap.FPCS: ((g if spec.form == "spread" else g * F), zero),
    }[loop_map]
    return num[0], num[1], c_tot * H, one


def disk_extremes(a, b, c, d, center, radius):
    """Exact max and min of |(a·P + b)/(c·P + d)| over the disk |P − center| ≤ radius.

    ``a, b, c, d`` have the frequency axis last; ``center`` and ``radius`` may carry a leading
    member axis (one disk per member and frequency), the results have their shape.
    """
    center, radius = np.asarray(center), np.asarray(radius)
    with np.errstate(all="ignore"):
        pole = np.where(c != 0, -d / np.where(c != 0, c, 1), np.inf)
        zero = np.where(a != 0, -b / np.where(a != 0, a, 1), np.inf)
        turns = np.exp(2j * np.pi * np.arange(3) / 3).reshape((3,) + (1,) * center.ndim)
        pts = center[None] + radius[None] * turns
        q = (a * pts + b) / (c * pts + d)
        z1, z2, z3 = q
        wq = (z3 - z1) / (z2 - z1)
        cen = (z2 - z1) * (wq - np.abs(wq) ** 2) / (2j * wq.imag) + z1
        rad = np.abs(z1 - cen)
        degenerate = ~np.isfinite(cen) | ~np.isfinite(rad)
        cen = np.where(degenerate, z1, cen)  # the disk maps to (almost) a point
        rad = np.where(degenerate, np.max(np.abs(q - z1), axis=0), rad)
        hi = np.abs(cen) + rad
        lo = np.maximum(np.abs(cen) - rad, 0.0)
    lo = np.where(np.abs(zero - center) <= radius, 0.0, lo)
    # with the pole inside, the disk maps onto the outside of the image circle
    inside = np.abs(pole - center) <= radius
    lo = np.where(inside, np.maximum(rad - np.abs(cen), 0.0), lo)
    hi = np.where(inside, np.inf, hi)
    return hi, lo


def noise_to_command_peak(
    problem: Problem, design: Design, points: int = 4000
) -> tuple[float, float]:
    """``max |C_total·S|`` in dB over the problem's plant set and a log grid of its check
    range, and where (rad/s): the peak gain from sensor noise to the command (C_total is C
    for a plain loop, ``H1'·(F_o·C_o + H2)`` for an ESO design).

    Parameters
    ----------
    problem : Problem
        Its plant set and its ``[check]`` frequency range are used.
    design : Design
        The design whose noise-to-command gain is measured.
    points : int
        Points of the log grid (those above 0.8·π/Ts are dropped for a discrete design).

    Returns
    -------
    peak_db : float
        ``max |C_total·S|`` in dB.
    omega : float
        Where it is reached, rad/s.
    """
    lo, hi = problem.check.omega_min, problem.check.omega_max
    w = np.logspace(math.log10(lo), math.log10(hi), points)
    if design.controller.dt is not None:  # discrete
        w = w[w <= 0.8 * math.pi / design.controller.dt]
    lr = loop_response(design, problem.plant.response(w), w)
    with np.errstate(all="ignore"):
        g = np.abs(lr.C_total * lr.S)
    k = np.unravel_index(int(np.nanargmax(g)), g.shape)
    return float(20 * math.log10(g[k])), float(w[k[1]])
