"""Stability certificates of the ESC loop: averaged multi-parameter test and Floquet multipliers.

Averaged test (§4.1.3, (4.2))
    Averaging the demodulated signal over the dither periods, the slow error obeys
    ``θ̂ = −(C_i(s) G_act(s)/s) · M · θ̂`` with the constant 2×2 matrix

    .. math:: M_{pq} = 2K\\sum_r D_{pr} P_{e,rq},\\qquad
              D_{pr} = \\tfrac{k_p}{2}\\,\\mathrm{Re}\\{e^{j(β_r-β_p+φ_p)} A_r T(jω_p)\\}
              \\;[ω_r = ω_p],

    ``T(s) = G_act(s) Y(s)`` with the output path ``Y = 1/(s+h)`` (times ``s/(s+h_w)`` when the
    design has a high-pass) and ``A_r`` the *effective* complex dither of channel r: the
    commanded ``a_r`` plus the ripple that the DC part of ``y_f`` (≈ K/h, since the output
    path 1/(s+h) of docs/architecture.md#extremum-seeking-signal-conventions does not wash the DC
    out) leaves on θ̂ after demodulation:
    ``A_r = a_r + (k_r K/h) C_i(jω_r)/(jω_r) e^{−jφ_r}`` (``A_r = a_r`` with a high-pass,
    which removes the DC).  This is (4.2) with
    ``X(s) = H_i(s) M`` (``H_i = C_i Γ_θ F_i``); the loop is stable iff 1/det(I + X(s)) is.
    The self-dither term is why the printed a = 1e-10 still works (§4.2.4's ±1″ command ripple).

Thesis formula
    :func:`thesis_formula_poles` evaluates (4.2) literally as printed — L_p = ¼H_ip Re{e^{jφ_p}
    F_i(jω_p)}, M_p = ¼Re{e^{j(φ_p+δπ/2)} F_i(jω_p)}, gain k, φ_p = ∠F_i(jω_p) — for the
    comparison with (4.16).

Floquet (4.11)
    The error dynamics linearised about the periodic orbit (Θ = Θ* + d(t), d the effective
    dither at the beam) are ``ẋ = A(t)x`` with A(t) periodic; the multipliers are the
    eigenvalues of the monodromy matrix Φ(T, 0), computed with :func:`scipy.integrate.solve_ivp`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from scipy.integrate import solve_ivp

from qftsynth.gbt.esc.design import ESCDesign, actuator_response, output_path
from qftsynth.gbt.esc.scenario import Scenario
from qftsynth.gbt.esc.simulator import realise, simulate

__all__ = [
    "effective_dither",
    "averaged_matrix",
    "averaged_poles",
    "thesis_formula_poles",
    "slow_pair",
    "common_period",
    "floquet_multipliers",
    "ConvergenceCheck",
    "convergence_check",
    "same_frequency",
    "rational_plant",
    "family_margins",
]

_SAME_TOL = 1e-9


def same_frequency(w1: float, w2: float) -> bool:
    """Whether two dithers share a frequency (then their quadrature phases decouple them)."""
    return abs(w1 - w2) <= _SAME_TOL * max(1.0, abs(w1))


def effective_dither(sc: Scenario, d: ESCDesign) -> np.ndarray:
    """Complex effective dither amplitudes A_p (rad) at the actuator input, relative to
    ``e^{j(ω_p t + β_p)}``: commanded dither plus the DC-leak ripple of θ̂ (module doc)."""
    out = []
    for p in range(2):
        w = d.omega[p]
        ci = d.lowpass / (1j * w + d.lowpass)
        # the DC level of the demodulated signal: K/h through 1/(s+h), none after a high-pass
        dc = 0.0 if d.highpass > 0.0 else sc.beam.peak / d.washout
        ripple = d.k[p] * dc * ci / (1j * w) * np.exp(-1j * d.demod_phase[p])
        out.append(d.a[p] + ripple)
    return np.array(out)


def averaged_matrix(sc: Scenario, d: ESCDesign) -> np.ndarray:
    """The constant 2×2 gain M of the averaged slow loop X(s) = (C_i G_act / s)·M."""
    A = effective_dither(sc, d)
    P = np.asarray(sc.beam.P)
    D = np.zeros((2, 2))
    for p in range(2):
        w = d.omega[p]
        T = actuator_response(sc.plant, w) * output_path(w, d.washout, d.highpass)
        for r in range(2):
            if same_frequency(d.omega[r], w):
                rot = np.exp(1j * (d.dither_phase[r] - d.dither_phase[p] + d.demod_phase[p]))
                D[p, r] = 0.5 * d.k[p] * float(np.real(rot * A[r] * T))
    return 2.0 * sc.beam.peak * D @ P


def _closed_loop_poles(num_h: np.ndarray, den_h: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Roots of det(den·I + num·M) = den² + den·num·tr M + num²·det M (2×2 case)."""
    pol = np.polyadd(
        np.polyadd(np.polymul(den_h, den_h), np.trace(M) * np.polymul(den_h, num_h)),
        np.linalg.det(M) * np.polymul(num_h, num_h),
    )
    r = np.roots(pol)
    return r[np.lexsort((r.imag, r.real))]


#: Order of the Padé approximant of an actuator delay in the certificates.  The simulator
#: delays exactly; at τ = 10 ms and ω ≤ 62.6 rad/s a [3/3] approximant's phase error is
#: below 1e-6 rad, far below any margin here.
PADE_ORDER = 3


def rational_plant(plant) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) of ``G_act(s) e^{−sτ}``, the delay by its [3/3] Padé approximant."""
    num = np.asarray(plant.num, float)
    den = np.asarray(plant.den, float)
    if plant.delay > 0.0:
        import control as ct

        pn, pd = ct.pade(plant.delay, PADE_ORDER)
        num, den = np.polymul(num, pn), np.polymul(den, pd)
    return num, den


@functools.lru_cache(maxsize=64)
def _rational_cached(plant):
    return rational_plant(plant)


def averaged_poles(sc: Scenario, d: ESCDesign) -> np.ndarray:
    """Poles of 1/det(I + X(s)) of the averaged multi-parameter test (4.2), sorted.

    ``H_i(s) = C_i(s) Γ_θ(s) F_i(s) = p_c/(s+p_c) · 1/s · G_act(s)`` on each channel (an
    actuator delay by its Padé approximant, :func:`rational_plant`).  The C_o condition
    (stable washout) is ``h > 0``, which the scenario enforces.

    Parameters
    ----------
    sc : Scenario
        The plant, the filters and the beam.
    d : ESCDesign
        Gains, dither frequencies, amplitudes and demodulation phases.

    Returns
    -------
    ndarray
        Complex poles (rad/s), sorted; all in the open left half-plane ⇔ the averaged test
        passes (Ranka (2016), eq. (4.2)).
    """
    pnum, pden = _rational_cached(sc.plant)
    num = d.lowpass * pnum
    den = np.polymul([1.0, d.lowpass, 0.0], pden)
    return _closed_loop_poles(num, den, averaged_matrix(sc, d))


def thesis_formula_poles(sc: Scenario, a: float, k: float | None = None) -> np.ndarray:
    """(4.2) evaluated literally with the thesis's parameters (4.15), for comparison with (4.16).

    Uses φ_p = ∠F_i(jω) as printed, L_p = ¼ H_ip(s) Re{e^{jφ_p}F_i(jω_p)}, M_p = ¼
    Re{e^{j(φ_p+δ_pπ/2)} F_i(jω_p)}, X_pq = k(P_pq a L_p + P_{p+δ,q} a M_p).  The thesis's
    26 poles are these 14 plus numerically split copies of the actuator/low-pass poles.

    Parameters
    ----------
    sc : Scenario
        The scenario holding the thesis's parameters.
    a : float
        Dither amplitude in rad.
    k : float, optional
        The integrator gain (default: the thesis's ``k[0]``).

    Returns
    -------
    ndarray
        The 14 complex poles (rad/s), sorted.
    """
    th = sc.thesis
    k = th.k[0] if k is None else k
    w = th.omega[0]
    F = actuator_response(sc.plant, w)
    phi = float(np.angle(F))
    P = np.asarray(sc.beam.P)
    L = 0.25 * np.real(np.exp(1j * phi) * F)
    C = np.zeros((2, 2))
    for p in range(2):
        dlt = 1 if p == 0 else -1
        Mp = 0.25 * np.real(np.exp(1j * (phi + dlt * math.pi / 2)) * F)
        for q in range(2):
            C[p, q] = k * a * (P[p, q] * L + P[p + dlt, q] * Mp)
    num = th.lowpass * np.asarray(sc.plant.num, float)
    den = np.polymul([1.0, th.lowpass, 0.0], np.asarray(sc.plant.den, float))
    return _closed_loop_poles(num, den, C)


def slow_pair(poles: np.ndarray) -> complex:
    """The pole of smallest modulus with non-negative imaginary part (the ESC adaptation pole)."""
    poles = np.asarray(poles)
    cand = poles[poles.imag >= -1e-12]
    return complex(cand[np.argmin(np.abs(cand))])


def common_period(omegas, grid: float = 0.5) -> float:
    """Common period 2π/gcd(ω) of dithers on a rational grid (the period of A(t) in (4.11))."""
    # a grid coarser than 1 rad/s still has integer frequencies: denominators stay >= 1
    fr = [Fraction(w).limit_denominator(max(1, int(round(1.0 / grid))) * 8) for w in omegas]
    if any(abs(float(f) - w) > 1e-9 * max(1.0, w) for f, w in zip(fr, omegas, strict=True)):
        raise ValueError("dither frequencies are not commensurate on the grid; no common period")
    g = fr[0]
    for f in fr[1:]:
        g = Fraction(
            math.gcd(g.numerator * f.denominator, f.numerator * g.denominator),
            g.denominator * f.denominator,
        )
    return 2.0 * math.pi / float(g)


def _periodic_system(sc: Scenario, d: ESCDesign):
    """A(t) of (4.11): the loop linearised about Θ = Θ* + d(t) (effective dither at the beam)."""
    Aa, Ba, Ca = realise(*rational_plant(sc.plant))
    na = len(Aa)
    n = 2 * na + 5
    A_eff = effective_dither(sc, d)
    Gw = [actuator_response(sc.plant, w) for w in d.omega]
    P = np.asarray(sc.beam.P)
    K = sc.beam.peak
    h, pc, hw = d.washout, d.lowpass, d.highpass
    iy = 2 * na
    if hw > 0.0:
        # the high-pass state w' = y_f − h_w w, the last one; the demodulator reads y_f − h_w w
        n += 1
    iw = n - 1 if hw > 0.0 else -1
    A0 = np.zeros((n, n))
    for p in range(2):
        sa = slice(p * na, (p + 1) * na)
        iz, it = 2 * na + 1 + 2 * p, 2 * na + 2 + 2 * p
        A0[sa, sa] = Aa
        A0[sa, it] = Ba[:, 0]
        A0[iz, iz] = -pc
        A0[it, iz] = 1.0
    A0[iy, iy] = -h
    if hw > 0.0:
        A0[iw, iy] = 1.0
        A0[iw, iw] = -hw

    def A_of_t(t: float) -> np.ndarray:
        A = A0.copy()
        ph = np.array([d.omega[p] * t + d.dither_phase[p] for p in range(2)])
        dvec = np.array([np.imag(A_eff[p] * Gw[p] * np.exp(1j * ph[p])) for p in range(2)])
        g = -2.0 * K * (P @ dvec)  # ∂f/∂Θ on the orbit, linearised
        for p in range(2):
            A[iy, p * na : (p + 1) * na] = g[p] * Ca[0]
            iz = 2 * na + 1 + 2 * p
            A[iz, iy] = pc * d.k[p] * math.sin(ph[p] - d.demod_phase[p])
            if hw > 0.0:
                A[iz, iw] = -hw * A[iz, iy]
        return A

    row = [slice(p * na, (p + 1) * na) for p in range(2)]
    izs = [2 * na + 1 + 2 * p for p in range(2)]
    cA = Ca[0]
    Ag = np.asarray(A_eff) * np.asarray(Gw)
    om, be = np.asarray(d.omega), np.asarray(d.dither_phase)
    kpc = pc * np.asarray(d.k)
    phi = np.asarray(d.demod_phase)

    def apply(t: float, Y: np.ndarray) -> np.ndarray:
        """A(t) @ Y without forming A(t): A(t) = A0 + (one row) + (two entries), see A_of_t."""
        ph = om * t + be
        g = -2.0 * K * (P @ np.imag(Ag * np.exp(1j * ph)))
        out = A0 @ Y
        out[iy] += (g[0] * cA) @ Y[row[0]] + (g[1] * cA) @ Y[row[1]]
        c = kpc * np.sin(ph - phi)
        y_dem = Y[iy] - hw * Y[iw] if hw > 0.0 else Y[iy]
        out[izs[0]] += c[0] * y_dem
        out[izs[1]] += c[1] * y_dem
        return out

    return A_of_t, n, apply


def floquet_multipliers(
    sc: Scenario,
    d: ESCDesign,
    *,
    grid: float | None = None,
    rtol: float = 1e-8,
    atol: float = 1e-10,
) -> np.ndarray:
    """Eigenvalues of the monodromy matrix Φ(T, 0) of (4.11), sorted by decreasing modulus.

    All inside the unit circle ⇔ the linearised periodic error dynamics are stable.  The
    slow multipliers relate to the averaged poles by μ ≈ exp(λ T).

    Parameters
    ----------
    sc : Scenario
        The scenario (its dither periods must have a common period T).
    d : ESCDesign
        The design.
    grid : float, optional
        Frequency grid in rad/s on which the dither frequencies are taken commensurate for
        the common period T (default: ``tuner.omega_grid``).
    rtol, atol : float
        Tolerances of the ODE integration of Φ.

    Returns
    -------
    ndarray
        Complex multipliers, by decreasing modulus (Ranka (2016), eq. (4.11)).
    """
    grid = sc.tuner.omega_grid if grid is None else grid
    T = common_period(d.omega, grid)
    _, n, apply = _periodic_system(sc, d)

    def rhs(t, y):
        return apply(t, y.reshape(n, n)).ravel()

    # LSODA: the washout pole (−h) makes the matrix ODE mildly stiff next to the dither
    sol = solve_ivp(rhs, (0.0, T), np.eye(n).ravel(), method="LSODA", rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"monodromy integration failed: {sol.message}")
    mu = np.linalg.eigvals(sol.y[:, -1].reshape(n, n))
    return mu[np.argsort(-np.abs(mu))]


@dataclass(frozen=True)
class ConvergenceCheck:
    """Simulated convergence from an initial offset vs the dominant averaged pole."""

    measured_rate: float
    predicted_rate: float
    relative_error: float
    design: ESCDesign
    offset: tuple[float, float]


def convergence_check(
    sc: Scenario,
    d: ESCDesign,
    offset: tuple[float, float],
    *,
    horizon: float | None = None,
    fit: tuple[float, float] = (0.5, 0.05),
) -> ConvergenceCheck:
    """Decay rate of the period-averaged pointing error from θ̂(0) = ``offset`` (no wind).

    The error |Θ − Θ*| is averaged over windows of the common dither period and a straight
    line is fitted to its logarithm between ``fit[0]`` and ``fit[1]`` of its initial value;
    the slope is compared with the real part of the dominant (slowest) averaged pole.

    Parameters
    ----------
    sc : Scenario
        The scenario simulated (its wind is switched off).
    d : ESCDesign
        The design.
    offset : tuple of float
        The initial estimate's offset from the optimum on each axis, rad.
    horizon : float, optional
        Simulated time in seconds (default: from the slowest averaged pole).
    fit : tuple of float
        The fraction of the initial error where the fit starts and where it ends.

    Returns
    -------
    ConvergenceCheck
        Measured and predicted decay rates (1/s) and their relative difference.
    """
    lam = averaged_poles(sc, d)
    dom = lam[np.argmax(lam.real)]
    predicted = -float(dom.real)
    if horizon is None:
        horizon = min(sc.evaluation.horizon, 8.0 / max(predicted, 1e-3))
    r = simulate(sc, d, [0], "esc", horizon=horizon, theta_hat0=offset, wind=False)
    T = common_period(d.omega, sc.tuner.omega_grid)
    m = max(1, int(round(T / sc.evaluation.dt)))
    err = r.trace("error")[0] - r.trace("error")[0][:, -1:]  # distance to the converged offset
    nper = err.shape[1] // m
    e = np.linalg.norm(err[:, : nper * m].reshape(2, nper, m).mean(axis=2), axis=0)
    tm = (np.arange(nper) + 0.5) * T
    e0 = e[0]
    sel = (e <= fit[0] * e0) & (e >= fit[1] * e0)
    # only the first passage through the band: later samples sit in the steady ripple
    idx = np.flatnonzero(sel)
    if len(idx) < 3:
        raise RuntimeError("too few samples in the fit band; lengthen the horizon")
    idx = idx[: np.argmax(np.diff(np.r_[idx, idx[-1] + 2]) > 1) + 1] if len(idx) > 1 else idx
    slope = np.polyfit(tm[idx], np.log(e[idx]), 1)[0]
    measured = -float(slope)
    return ConvergenceCheck(
        measured_rate=measured,
        predicted_rate=predicted,
        relative_error=abs(measured - predicted) / predicted,
        design=d,
        offset=offset,
    )


def family_margins(
    sc: Scenario, d: ESCDesign, mode: str | None = None, *, include_beam: bool = False
) -> dict[str, float]:
    """Largest real part of the averaged poles (4.2) for every actuator model of the family
    (:func:`qftsynth.gbt.esc.cases.actuator_models`; ``include_beam`` adds the beam-width
    members), keyed by the name of the first scenario with that model.

    The design (its demodulation phases in particular) is fixed; only the loop changes.

    Parameters
    ----------
    sc : Scenario
        The scenario and its family of cases.
    d : ESCDesign
        The fixed design.
    mode : {"esc+qd", "esc"}, optional
        Only the cases of that mode (default: every case).
    include_beam : bool
        Whether the beam-width members count.

    Returns
    -------
    dict of str to float
        Largest real part (1/s) of the averaged poles per actuator model; negative is stable.
    """
    return {
        name: float(np.max(averaged_poles(v, d).real))
        for name, v in _models(sc, mode, include_beam)
    }


@functools.lru_cache(maxsize=16)
def _models(sc: Scenario, mode: str | None, include_beam: bool):
    # the tuner asks for the same family thousands of times: build its models once
    from qftsynth.gbt.esc.cases import actuator_models

    return tuple(actuator_models(sc, mode, include_beam=include_beam))
