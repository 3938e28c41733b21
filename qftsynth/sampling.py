"""Sampled-data loops: the ZOH-sampled plant and the w-plane (bilinear) equivalent.

A digital controller with sample time ``Ts`` drives the plant through a zero-order hold (ZOH) and
reads its output through a sampler.  Seen from the controller, the plant is its ZOH
discretisation ``P_d(z)`` (times ``z^-k`` for a plant delay of ``k·Ts`` and for a computational
delay of ``k`` samples), and the loop is ``L(z) = P_d(z)·C(z)``: a discrete loop whose
frequency response at ``z = e^{jωTs}`` is periodic in ω and conjugate-symmetric about the
Nyquist frequency ``π/Ts``, so specifications on the sampled loop are checked on
``0 < ω ≤ π/Ts``.

Synthesis designs in the w-plane, ``w = (2/Ts)·(z − 1)/(z + 1)`` (the bilinear map; Houpis and
Rasmussen 1999, the discrete design in the w'-domain; Franklin, Powell and Workman 1998,
the discrete equivalents).  The unit
circle maps onto the imaginary axis: ``z = e^{jωTs}`` ↔ ``w = jν`` with
``ν = (2/Ts)·tan(ωTs/2)``, the inside of the unit disk onto the open left half-plane.  So the
w-plane plant ``P_w(w) = P_d(z(w))`` (rational in w) and a controller ``C_w(w)`` designed on it
by the continuous-time engine give exactly the discrete controller
``C(z) = C_w((2/Ts)(z − 1)/(z + 1))`` (Tustin without prewarping) with the same sampled loop:
the same magnitudes at corresponding frequencies, and closed-loop poles inside the unit circle
exactly when the w-plane loop's are in the left half-plane.

References
----------
- Houpis, C. H. and Rasmussen, S. J. (1999). *Quantitative Feedback Theory: Fundamentals and
  Applications*. Marcel Dekker (the discrete quantitative feedback technique, w'-domain).
- Franklin, G. F., Powell, J. D. and Workman, M. L. (1998). *Digital Control of Dynamic
  Systems*, 3rd ed. Addison-Wesley (the ZOH equivalent; discrete equivalents, Tustin).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import InputError

__all__ = [
    "Sampling",
    "warp",
    "unwarp",
    "zoh_sampled",
    "zoh_batch",
    "discrete_to_w",
    "w_from_discrete",
    "tustin",
    "delay_samples",
    "zoh_forms",
    "zoh_response",
    "w_plane_equivalents",
]


@dataclass(frozen=True)
class Sampling:
    """The ``[controller] dt`` and ``compute_delay`` of a sampled-data problem.

    Attributes
    ----------
    dt : float
        Sample time Ts (s) of the controller, the ZOH and the sampler.
    compute_delay : int
        Computational delay in samples: the control computed from sample ``n`` is applied at
        sample ``n + compute_delay`` (an extra ``z^-k`` in the loop).
    """

    dt: float
    compute_delay: int = 0

    def __post_init__(self) -> None:
        if (
            isinstance(self.dt, bool)
            or not isinstance(self.dt, (int, float))
            or not math.isfinite(self.dt)
            or self.dt <= 0
        ):
            raise InputError("must be a positive sample time in seconds", key="controller.dt")
        if (
            isinstance(self.compute_delay, bool)
            or not isinstance(self.compute_delay, int)
            or not 0 <= self.compute_delay <= 100
        ):
            raise InputError(
                "must be an integer number of samples from 0 to 100", key="controller.compute_delay"
            )

    @property
    def nyquist(self) -> float:
        """The Nyquist frequency π/Ts (rad/s)."""
        return math.pi / self.dt

    def describe(self) -> str:
        """The sampling in words, for reports.

        Returns
        -------
        str
            Sample time, Nyquist frequency and computational delay.
        """
        d = f", computational delay {self.compute_delay} sample(s)" if self.compute_delay else ""
        return f"sampled-data: Ts = {self.dt:g} s (ZOH), Nyquist {self.nyquist:.4g} rad/s{d}"


def warp(omega, dt: float) -> np.ndarray:
    """w-plane frequency ``ν = (2/Ts)·tan(ωTs/2)`` of the physical frequency ω (< π/Ts).

    Parameters
    ----------
    omega : array_like
        Physical frequencies in rad/s, below π/Ts.
    dt : float
        Sample time in seconds.

    Returns
    -------
    ndarray
        w-plane frequencies ν in rad/s.
    """
    return (2.0 / dt) * np.tan(np.asarray(omega, dtype=float) * dt / 2.0)


def unwarp(nu, dt: float) -> np.ndarray:
    """Physical frequency ``ω = (2/Ts)·atan(νTs/2)`` of the w-plane frequency ν.

    Parameters
    ----------
    nu : array_like
        w-plane frequencies, rad/s.
    dt : float
        Sample time in seconds.

    Returns
    -------
    ndarray
        Physical frequencies in rad/s, below π/Ts.
    """
    return (2.0 / dt) * np.arctan(np.asarray(nu, dtype=float) * dt / 2.0)


def delay_samples(delay: float, dt: float) -> int:
    """A plant delay as a whole number of samples (the only delays a ZOH loop keeps rational).

    Parameters
    ----------
    delay : float
        The delay in seconds.
    dt : float
        The sample time in seconds.

    Returns
    -------
    int
        ``delay/dt`` rounded.

    Raises
    ------
    InputError
        The delay is not a whole number of samples (within 1e-9·max(1, delay) s).
    """
    k = round(delay / dt)
    if abs(k * dt - delay) > 1e-9 * max(1.0, delay):
        raise InputError(
            f"a plant delay of {delay:g} s is not a multiple of the sample time "
            f"{dt:g} s (sampled-data problems need delays of whole samples)"
        )
    return int(k)


def zoh_sampled(model, dt: float, extra_samples: int = 0):
    """ZOH discretisation ``P_d(z)·z^-k`` of a continuous member (``RationalModel``).

    ``k`` is the member's delay in samples plus ``extra_samples`` (computational delay).
    Returns a discrete :class:`control.StateSpace` (python-control's ``sample_system``).

    Parameters
    ----------
    model : RationalModel
        A continuous member (coefficients or state space, and its delay).
    dt : float
        Sample time in seconds.
    extra_samples : int
        Samples of computational delay added to the member's own delay.

    Returns
    -------
    control.StateSpace
        The discrete system with ``dt``.
    """
    import control

    P = model.ss if model.ss is not None else control.tf(model.num, model.den)
    Pd = control.sample_system(control.ss(P), dt, method="zoh")
    k = delay_samples(model.delay, dt) + int(extra_samples) if model.delay else int(extra_samples)
    if k:
        Pd = control.ss(Pd * control.tf([1.0], [1.0] + [0.0] * k, dt))
    return Pd


def discrete_to_w(sys_d):
    """The w-plane system ``G_w(w) = G_d((1 + wTs/2)/(1 − wTs/2))`` of a discrete system.

    The inverse of the bilinear map on the state-space matrices: with ``M = I + A_d``,
    ``A_w = (2/Ts)·M⁻¹(A_d − I)``, ``B_w = M⁻¹B_d``, ``C_w = (4/Ts)·C_d·M⁻¹``,
    ``D_w = D_d − C_d·M⁻¹B_d``.  Needs no pole of ``G_d`` at ``z = −1`` (it would map to
    w = ∞).  Returns a continuous :class:`control.StateSpace`.

    Parameters
    ----------
    sys_d : control.StateSpace or control.TransferFunction
        A discrete system with a numeric sample time.

    Returns
    -------
    control.StateSpace
        The continuous w-plane system.
    """
    import control

    sd = control.ss(sys_d)
    dt = float(sd.dt)
    A, B, C, D = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (sd.A, sd.B, sd.C, sd.D))
    n = A.shape[0]
    if n == 0:
        return control.ss([], [], [], D)
    M = np.eye(n) + A
    if np.linalg.cond(M) > 1e12:
        raise InputError(
            "the sampled plant has a pole at z = -1 (at the Nyquist frequency): "
            "it has no w-plane equivalent",
            key="controller.dt",
        )
    Minv_B = np.linalg.solve(M, B)
    Aw = (2.0 / dt) * np.linalg.solve(M, A - np.eye(n))
    Cw = (4.0 / dt) * np.linalg.solve(M.T, C.T).T
    Dw = D - C @ Minv_B
    return control.ss(Aw, Minv_B, Cw, Dw)


def tustin(num, den, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``C(z) = C_w((2/Ts)(z − 1)/(z + 1))`` of a w-plane rational function (num, den).

    python-control's Tustin discretisation (no prewarping) is exactly this substitution.
    Returns (num, den) in descending powers of z.

    Parameters
    ----------
    num, den : array_like
        Coefficients in descending powers of w (or s).
    dt : float
        Sample time in seconds.

    Returns
    -------
    num, den : ndarray
        Coefficients of ``C(z)`` in descending powers of z.
    """
    import control

    cd = control.sample_system(control.tf(list(num), list(den)), dt, method="tustin")
    n = np.atleast_1d(np.asarray(cd.num[0][0], dtype=float))
    d = np.atleast_1d(np.asarray(cd.den[0][0], dtype=float))
    return n / d[0], d / d[0]


def _poly_batch(M: np.ndarray) -> np.ndarray:
    """Characteristic polynomials ``det(zI − M_i)`` of a stack of matrices, (m, n+1)."""
    lam = np.linalg.eigvals(M)
    c = np.ones((M.shape[0], 1), dtype=complex)
    for j in range(M.shape[1]):
        c = np.concatenate([c, np.zeros((c.shape[0], 1))], axis=1) - np.concatenate(
            [np.zeros((c.shape[0], 1)), c * lam[:, j : j + 1]], axis=1
        )
    return c.real


def zoh_batch(
    nums: list[np.ndarray], dens: list[np.ndarray], dt: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """ZOH discretisations ``(num_d, den_d)`` (descending powers of z) of proper rational
    members given by coefficients, all of one denominator degree n.

    Each member is put in controllable canonical form ``(A, B, C, D)``; one stacked matrix
    exponential ``expm([[A, B], [0, 0]]·Ts)`` gives ``A_d`` and ``B_d`` of every member
    (the ZOH equivalent, Franklin, Powell and Workman 1998), and
    ``num_d = det(zI − A_d + B_d·C) − det(zI − A_d) + D·det(zI − A_d)``.  Meant for the
    low-order members of a family (one call instead of one per member); high-order, lightly
    damped members go through state space (:func:`zoh_sampled`).

    Parameters
    ----------
    nums, dens : list of ndarray
        Coefficients of the members (descending powers of s), every denominator of degree n.
    dt : float
        Sample time in seconds.

    Returns
    -------
    list of (ndarray, ndarray)
        ``(num_d, den_d)`` of each member, in descending powers of z.
    """
    from scipy.linalg import expm

    n = dens[0].size - 1
    m = len(dens)
    if n == 0:
        return [
            (np.atleast_1d(num / den[0]), np.ones(1)) for num, den in zip(nums, dens, strict=True)
        ]
    den = np.array([d / d[0] for d in dens])  # (m, n+1), monic
    num = np.array(
        [
            np.concatenate([np.zeros(n + 1 - x.size), x]) / d[0]
            for x, d in zip(nums, dens, strict=True)
        ]
    )  # (m, n+1)
    D = num[:, 0]
    rem = num[:, 1:] - D[:, None] * den[:, 1:]  # strictly proper part
    big = np.zeros((m, n + 1, n + 1))
    big[:, 0, :n] = -den[:, 1:]
    big[:, 1:n, : n - 1] += np.eye(n - 1)[None] if n > 1 else 0.0
    big[:, 0, n] = 1.0  # B = e1
    phi = expm(big * dt)
    Ad, Bd = phi[:, :n, :n], phi[:, :n, n]
    pa = _poly_batch(Ad)
    pb = _poly_batch(Ad - Bd[:, :, None] * rem[:, None, :])
    numd = pb - pa + D[:, None] * pa
    return [(numd[i], pa[i]) for i in range(m)]


def w_from_discrete(
    numd: np.ndarray, dend: np.ndarray, k: int, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """``G_w(w) = G_d(z(w))`` of ``G_d = num_d/(den_d·z^k)``, z = (1 + wTs/2)/(1 − wTs/2).

    A polynomial ``p`` of degree ≤ N in z becomes ``(1 − aw)^N·p(z(w)) =
    Σ p_i (1 + aw)^{N−i}(1 − aw)^i`` (a = Ts/2, N the denominator degree); the common factor
    ``(1 − aw)^N`` cancels.  Returns (num, den) in descending powers of w, den monic.

    Parameters
    ----------
    numd, dend : ndarray
        Coefficients of ``G_d`` in descending powers of z.
    k : int
        Extra delay in samples (``z^-k``).
    dt : float
        Sample time in seconds.

    Returns
    -------
    num, den : ndarray
        Coefficients of ``G_w`` in descending powers of w.
    """
    a = dt / 2.0
    den_full = np.concatenate([np.atleast_1d(dend), np.zeros(int(k))])
    N = den_full.size - 1

    def sub(p: np.ndarray) -> np.ndarray:
        p = np.concatenate([np.zeros(N + 1 - p.size), p])
        out = np.zeros(N + 1)
        for i, c in enumerate(p):  # c multiplies z^(N-i)
            term = c * np.polymul(_binom_poly(a, N - i), _binom_poly(-a, i))
            out = np.polyadd(out, term)
        return np.atleast_1d(out)

    nw, dw = sub(np.atleast_1d(numd)), sub(den_full)
    dw = np.trim_zeros(dw, "f")
    nw = np.trim_zeros(nw, "f")
    if nw.size == 0:
        nw = np.zeros(1)
    return nw / dw[0], dw / dw[0]


def _binom_poly(a: float, n: int) -> np.ndarray:
    """Coefficients of ``(1 + a·w)^n`` in descending powers of w."""
    out: np.ndarray = np.ones(1)
    for _ in range(n):
        out = np.polymul(out, [a, 1.0])
    return out


def zoh_forms(models: Sequence, dt: float, *, given_in_z: bool = False) -> list[tuple]:
    """The sampled form ``(form, data, k)`` of every member of a sampled plant set.

    ``form`` is ``"tf"`` with ``data = (num_d, den_d)`` in powers of z (low-order members,
    discretised together per denominator degree by :func:`zoh_batch`) or ``"ss"`` with a
    discrete :class:`control.StateSpace` (members that carry a state space); ``k`` is the
    delay in samples.  Members ``given_in_z`` are the pulse transfer functions already: no
    ZOH, their coefficients as they are.

    Parameters
    ----------
    models : sequence of RationalModel
        The members (``num``, ``den``, ``delay``, ``ss``), each delay whole samples.
    dt : float
        Sample time Ts.
    given_in_z : bool
        Whether the members are discrete models with sample time ``dt``.

    Returns
    -------
    list of tuple
        ``(form, data, k)`` per member, in the members' order.
    """
    if given_in_z:
        return [
            ("tf", (m.num, m.den), delay_samples(m.delay, dt) if m.delay else 0) for m in models
        ]
    forms: list = [None] * len(models)
    groups: dict[int, list[int]] = {}
    for i, m in enumerate(models):
        k = delay_samples(m.delay, dt) if m.delay else 0
        if m.ss is not None:
            import control

            forms[i] = ("ss", control.sample_system(m.ss, dt, method="zoh"), k)
        else:
            groups.setdefault(int(np.trim_zeros(m.den, "f").size), []).append(i)
            forms[i] = ("tf", None, k)
    for idx in groups.values():
        dens = [np.trim_zeros(models[i].den, "f") for i in idx]
        nums = [
            np.trim_zeros(models[i].num, "f") if np.any(models[i].num) else np.zeros(1) for i in idx
        ]
        for i, nd in zip(idx, zoh_batch(nums, dens, dt), strict=True):
            forms[i] = ("tf", nd, forms[i][2])
    return forms


def zoh_response(forms: Sequence[tuple], idx: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """``P_d(e^{jωTs})·e^{-jωkTs}`` of the members ``idx`` of :func:`zoh_forms`.

    Parameters
    ----------
    forms : sequence of tuple
        :func:`zoh_forms`' ``(form, data, k)`` of the plant set.
    idx : ndarray of int
        The members wanted.
    w : ndarray
        Frequencies in rad/s (below the Nyquist frequency π/Ts).
    dt : float
        Sample time Ts.

    Returns
    -------
    ndarray
        Complex, shape ``(idx.size, w.size)``.
    """
    z = np.exp(1j * w * dt)
    out = np.empty((idx.size, w.size), dtype=complex)
    for row, i in enumerate(idx):
        form, sysd, k = forms[i]
        if form == "ss":
            import warnings

            import control

            with warnings.catch_warnings():
                # the grid's end is π/Ts up to round-off; above it the response is still
                # that of z = e^{jωTs}, which is what is wanted
                warnings.filterwarnings("ignore", "__call__: evaluation above Nyquist")
                r = np.asarray(control.frequency_response(sysd, w).complex).reshape(-1)
        else:
            r = np.polyval(sysd[0], z) / np.polyval(sysd[1], z)
        out[row] = r * z ** (-k) if k else r
    return out


def w_plane_equivalents(forms: Sequence[tuple], dt: float) -> list:
    """The w-plane equivalent ``P_w(w) = P_d((1 + wTs/2)/(1 − wTs/2))`` of every member of
    :func:`zoh_forms`.

    Parameters
    ----------
    forms : sequence of tuple
        :func:`zoh_forms`' ``(form, data, k)`` of the plant set.
    dt : float
        Sample time Ts.

    Returns
    -------
    list
        Per member, ``(num, den)`` in powers of w for a ``"tf"`` form
        (:func:`w_from_discrete`), a continuous :class:`control.StateSpace` for an ``"ss"``
        one (:func:`discrete_to_w`, its delay of ``k`` samples included).
    """
    out: list = []
    for form, sysd, k in forms:
        if form == "tf":
            out.append(w_from_discrete(sysd[0], sysd[1], k, dt))
            continue
        import control

        if k:
            sysd = control.ss(sysd * control.tf([1.0], [1.0] + [0.0] * k, dt))
        out.append(discrete_to_w(sysd))
    return out


def inverse_tustin(sys_d):
    """``G_w(w) = G_d((1 + wTs/2)/(1 − wTs/2))`` of a discrete SISO system, as a continuous
    :class:`control.TransferFunction` (the inverse of :func:`tustin`)."""
    import control

    if sys_d.isctime():
        return control.tf(sys_d)
    return control.tf(discrete_to_w(control.ss(sys_d)))


def discrete_eso_total(order: int, b0: float, omega0: float, controller, feedforward, dt: float):
    """``C_total(z)`` of a discrete ESO design: the linear ESO (order, b0, ω0) with C_o(z) and
    F_o(z), all mapped by Tustin at ``dt``: ``C_total(z) = C_total,w((2/Ts)(z − 1)/(z + 1))``
    with ``C_total,w = H1'·(F_o,w·C_o,w + H2)`` (Ranka 2016, Fig. 3.4) of the w-plane parts.

    This is the controller the GBT simulator's discrete ESO block realises
    (:func:`qftsynth.eso.discrete_eso_controller`, Tustin).
    """
    import control

    from .eso import ExtendedStateObserver, total_controller

    co_w = inverse_tustin(controller)
    fo_w = inverse_tustin(feedforward) if not isinstance(feedforward, (int, float)) else feedforward
    tot = total_controller(ExtendedStateObserver(order=order, b0=b0, omega0=omega0), co_w, fo_w)
    return control.sample_system(tot, dt, method="tustin")
