"""Linear extended state observer (ESO) with bandwidth parameterisation (dissertation §3.1).

The plant is modelled as ``y⁽ⁿ⁾ = f + b0·u`` with the *total disturbance* ``f`` as the extended
state (3.1)–(3.5).  The observer (3.6)/(3.7), generalised to model order ``n``, has ``n + 1``
states, gains ``l_i = binom(n+1, i)·ω0^i`` (all observer poles at ``−ω0``) and characteristic
polynomial ``D(s) = (s + ω0)^(n+1)``.  Its estimate is

    f̂ = l_{n+1}·(sⁿ·y − b0·u) / D(s),

and the control law ``u = u0 − f̂/b0`` reads, in the thesis's notation ``u = u0 − H1·u − H2·y``
(docs/architecture.md#the-linear-eso, Fig. 3.3):

    H1  = −l_{n+1} / D                          (transfer function of (A_o, B_o1, C_o)/b0)
    H2  =  l_{n+1}·sⁿ / (b0·D)                  (transfer function of (A_o, B_o2, C_o)/b0)
    H1' = 1/(1 + H1) = D / (D − l_{n+1})        (a pole at s = 0)
    L'  = P·H1'·H2                              ESO loop
    P_e = P·H1' / (1 + P·H1'·H2) = P / (1 + H1 + P·H2)      equivalent plant (3.9)

With the feed-forward F_o, outer controller C_o and prefilter F (Fig. 3.4) the whole
two-degree-of-freedom law is ``u = H1'·(F_o·C_o·(F·r − y) − H2·y)``: feedback controller
``C_total = H1'·(F_o·C_o + H2)`` and reference path ``H1'·F_o·C_o·F``.

Everything exists twice: as python-control objects (for rational plants; used for pole checks
and simulation) and as vectorised numpy frequency-response functions on arrays of plant
responses of shape ``(n_plants, n_freq)`` (used by the synthesis engine and the checker).  The
numpy forms never expand ``(s + ω0)^(n+1) − ω0^(n+1)``: below ω0 that difference is a tiny
number obtained from two huge ones.  They use the exact factorisation

    D − l_{n+1} = (s + ω0)^(n+1) − ω0^(n+1) = s · ∏_{k=1..n} (s + ω0·(1 − ζ^k)),  ζ = e^{2πi/(n+1)},

and evaluate every transfer function as a product of bounded first-order ratios, so they keep full
relative precision for any ω0 and ω (and do not overflow for large ω0 or n).

The frequency-domain ESO specifications are (3.13) ``|1/(1 + P·H1'·H2)| ≤ W_t`` (uncertainty
reduction, :func:`eso_sensitivity`), (3.15) bounds on ``|P·H1'·F_o/(1 + P·H1'·H2)|``
(:func:`model_matching`) and its ratio form (3.16), the spread ``max_{P1,P2} |P_e1|/|P_e2|``
(:func:`model_matching_ratio`).

Discrete-time implementation (:meth:`ExtendedStateObserver.control_law_block`)
------------------------------------------------------------------------------
The continuous observer ``ẋ = A_o x + B_o1 u + B_o2 y, f̂ = C_o x`` is discretised at ``Ts``
with :func:`control.sample_system` (ZOH or Tustin), giving
``x[k+1] = Φ x[k] + Γ_u u[k] + Γ_y y[k]``, ``f̂[k] = C x[k] + D_u u[k] + D_y y[k]``
(``D_u = D_y = 0`` for ZOH, non-zero for Tustin).  The law ``u[k] = u0[k] − f̂[k]/b0`` is an
algebraic loop through ``D_u`` that is solved in closed form with ``g = 1/(1 + D_u/b0)``:

    u[k]    = g·(u0[k] − C x[k]/b0 − D_y y[k]/b0)
    x[k+1]  = (Φ − Γ_u g C/b0) x[k] + Γ_u g u0[k] + (Γ_y − Γ_u g D_y/b0) y[k]

which is a discrete :class:`control.StateSpace` with inputs ``[u0, y]`` and output ``u``.
:func:`discrete_eso_controller` wires it to the discretised prefilter F and outer controller
F_o·C_o — ``r → F → (+) → F_o·C_o → u0``, ``−y`` into the summing junction, ``y`` into the
observer — as one block with inputs ``[r, y]`` and output ``u``.  Default method: Tustin for
every block (it preserves stability and the frequency response up to a warp of
``(ωTs)²/12``; ZOH of the observer is exact only for its ``u`` input, which *is* held, but
treats the sampled ``y`` as held too, which costs about half a sample of phase).

References
----------
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*. PhD
  dissertation, Case Western Reserve University, §3.1 (eqs. 3.1-3.16, Figs. 3.3-3.4).
- Gao, Z. (2003). Scaling and bandwidth-parameterization based controller tuning.
  *Proc. American Control Conference*, 4989-4996.
- Han, J. (2009). From PID to active disturbance rejection control. *IEEE Transactions on
  Industrial Electronics* 56(3), 900-906.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import control
import numpy as np

from qftsynth.errors import InputError, InputTypeError

__all__ = [
    "ExtendedStateObserver",
    "equivalent_plant",
    "eso_loop",
    "total_controller",
    "prefilter_path",
    "eso_loop_response",
    "equivalent_plant_response",
    "total_controller_response",
    "prefilter_path_response",
    "eso_sensitivity",
    "model_matching",
    "model_matching_ratio",
    "model_matching_error",
    "discrete_eso_controller",
]

_METHODS = ("zoh", "tustin")


# --------------------------------------------------------------------------- validation


def _check_real(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputTypeError(f"must be a real number, got {type(value).__name__}", key=key)
    v = float(value)
    if not math.isfinite(v):
        raise InputError(f"must be finite, got {v}", key=key)
    return v


def _check_omega(omega: Any, key: str = "omega") -> np.ndarray:
    """Frequencies in rad/s: a 1-D (or scalar) array of finite, positive values."""
    w = np.asarray(omega, dtype=float)
    if w.ndim > 1:
        raise InputError(f"must be a scalar or a 1-D array, got shape {w.shape}", key=key)
    if w.size == 0:
        raise InputError("must not be empty", key=key)
    # ω = 0 is excluded: H1' has a pole there and so do the integrating plants it is used with.
    if not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise InputError("frequencies must be finite and > 0 rad/s", key=key)
    return w


def _check_ts(Ts: Any) -> float:
    ts = _check_real(Ts, "Ts")
    if ts <= 0:
        raise InputError(f"sampling time must be > 0, got {ts}", key="Ts")
    return ts


def _check_method(method: Any) -> str:
    if method not in _METHODS:
        raise InputError(f"must be one of {_METHODS}, got {method!r}", key="method")
    return str(method)


def _siso_tf(sys: Any, key: str) -> control.TransferFunction:
    """A SISO continuous-time LTI object (or a number) as a transfer function."""
    if isinstance(sys, (int, float, np.integer, np.floating)) and not isinstance(sys, bool):
        return control.tf([float(sys)], [1.0])
    if not isinstance(sys, (control.TransferFunction, control.StateSpace)):
        raise InputTypeError(
            f"must be a control.TransferFunction, control.StateSpace or a number, "
            f"got {type(sys).__name__}",
            key=key,
        )
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise InputError(f"must be SISO, got {sys.noutputs}x{sys.ninputs}", key=key)
    if sys.dt not in (0, None):
        raise InputError("must be a continuous-time system", key=key)
    return control.tf(sys)


def _numden(sys: control.TransferFunction) -> tuple[np.ndarray, np.ndarray]:
    num, den = control.tfdata(sys)
    return np.atleast_1d(np.asarray(num[0][0], float)), np.atleast_1d(np.asarray(den[0][0], float))


def _as_response(x: Any, key: str, omega: Any = None) -> np.ndarray:
    """A complex response array; with ``omega``, its last axis must broadcast against it."""
    arr = np.asarray(x, dtype=complex)
    if not np.all(np.isfinite(arr)):
        raise InputError("frequency responses must be finite", key=key)
    if omega is not None:
        w = np.asarray(omega)
        try:
            np.broadcast_shapes(arr.shape, w.shape)
        except ValueError:
            raise InputError(
                f"shape {arr.shape} does not broadcast against {w.size} "
                f"frequencies (last axis must be n_freq)",
                key=key,
            ) from None
    return arr


# --------------------------------------------------------------------------- the observer


@dataclass(frozen=True)
class ExtendedStateObserver:
    """Linear ESO of model order ``n`` with bandwidth parameterisation (3.3)–(3.7).

    Parameters
    ----------
    order : int
        Model order ``n`` of ``y⁽ⁿ⁾ = f + b0·u`` (``n ≥ 1``); the observer has ``n + 1`` states.
    b0 : float
        High-frequency input gain of the model (non-zero, finite).
    omega0 : float
        Observer bandwidth ω0 in rad/s: all ``n + 1`` observer poles sit at ``−ω0``.

    Examples
    --------
    >>> eso = ExtendedStateObserver(2, b0=0.02, omega0=4.0)
    >>> eso.gains
    (12.0, 48.0, 64.0)
    """

    order: int
    b0: float
    omega0: float

    def __post_init__(self) -> None:
        n = self.order
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
            raise InputTypeError(f"must be an integer, got {type(n).__name__}", key="order")
        if n < 1:
            raise InputError(f"must be >= 1, got {n}", key="order")
        b0 = _check_real(self.b0, "b0")
        if b0 == 0:
            raise InputError("must be non-zero", key="b0")
        w0 = _check_real(self.omega0, "omega0")
        if w0 <= 0:
            raise InputError(f"must be > 0, got {w0}", key="omega0")
        # normalise numpy scalars so that equal observers compare and hash equal
        object.__setattr__(self, "order", int(n))
        object.__setattr__(self, "b0", b0)
        object.__setattr__(self, "omega0", w0)

    # ---- parameters ---------------------------------------------------------------------

    @property
    def gains(self) -> tuple[float, ...]:
        """Observer gains ``(l_1, …, l_{n+1})``, ``l_i = binom(n+1, i)·ω0^i``."""
        m = self.order + 1
        return tuple(float(math.comb(m, i)) * self.omega0**i for i in range(1, m + 1))

    def characteristic_polynomial(self) -> np.ndarray:
        """Coefficients of ``D(s) = (s + ω0)^(n+1)`` in descending powers of s.

        Returns
        -------
        ndarray
            ``n + 2`` real coefficients.
        """
        return np.array([1.0, *self.gains])

    def _d_minus_l(self) -> np.ndarray:
        # D − l_{n+1}: the constant term cancels *exactly*, leaving s·Q(s).
        d = self.characteristic_polynomial()
        d[-1] = 0.0
        return d

    def _roots_q(self) -> np.ndarray:
        """The n roots −ω0·(1 − ζ^k), k = 1..n, of Q(s) = (D − l_{n+1})/s."""
        m = self.order + 1
        k = np.arange(1, m)
        return -self.omega0 * (1.0 - np.exp(2j * np.pi * k / m))

    # ---- closed forms as python-control objects ------------------------------------------

    def h1(self) -> control.TransferFunction:
        """``H1 = −l_{n+1}/D`` (Fig. 3.3), the observer's ``u → f̂/b0`` path.

        Returns
        -------
        control.TransferFunction
            ``H1`` (continuous).
        """
        return control.tf([-self.gains[-1]], self.characteristic_polynomial())

    def h2(self) -> control.TransferFunction:
        """``H2 = l_{n+1}·sⁿ/(b0·D)`` (Fig. 3.3), the observer's ``y → f̂/b0`` path.

        Returns
        -------
        control.TransferFunction
            ``H2`` (continuous).
        """
        num = np.zeros(self.order + 1)
        num[0] = self.gains[-1] / self.b0
        return control.tf(num, self.characteristic_polynomial())

    def h1_prime(self) -> control.TransferFunction:
        """``H1' = 1/(1 + H1) = D/(D − l_{n+1})`` (3.9); it has a pole at s = 0.

        Returns
        -------
        control.TransferFunction
            ``H1'`` (continuous; Ranka (2016), eq. (3.9)).
        """
        return control.tf(self.characteristic_polynomial(), self._d_minus_l())

    def h1_prime_h2(self) -> control.TransferFunction:
        """``H1'·H2 = l_{n+1}·s^(n−1)/(b0·Q(s))`` with the common factor s cancelled exactly.

        For n = 2: ``ω0³·s/(b0·(s² + 3ω0·s + 3ω0²))`` (docs/architecture.md#the-linear-eso).

        Returns
        -------
        control.TransferFunction
            ``H1'·H2`` (continuous).
        """
        num = np.zeros(self.order)
        num[0] = self.gains[-1] / self.b0
        return control.tf(num, self._d_minus_l()[:-1])

    # ---- state space (3.6)/(3.7) ------------------------------------------------------------

    def state_space(self) -> control.StateSpace:
        """Observer (3.6)/(3.7) of order n: inputs ``[u, y]``, output ``f̂``.

        ``A_o`` has ``−l`` in its first column and the shift (ones) on the super-diagonal,
        ``B_o1 = b0·e_n`` (the input enters the n-th derivative), ``B_o2 = l``,
        ``C_o = e_{n+1}`` (the extended state).  Then ``f̂ = −b0·H1·u + b0·H2·y``.

        Returns
        -------
        control.StateSpace
            Continuous, ``n + 1`` states (Ranka (2016), eqs. (3.6), (3.7)).
        """
        n, m = self.order, self.order + 1
        lvec = np.array(self.gains)
        A = np.diag(np.ones(n), 1)
        A[:, 0] = -lvec
        B = np.zeros((m, 2))
        B[n - 1, 0] = self.b0
        B[:, 1] = lvec
        C = np.zeros((1, m))
        C[0, -1] = 1.0
        return control.ss(
            A,
            B,
            C,
            np.zeros((1, 2)),
            inputs=["u", "y"],
            outputs=["f_hat"],
            states=[f"x{i}" for i in range(1, m + 1)],
            name="eso",
        )

    # ---- vectorised frequency responses ---------------------------------------------------

    def _s(self, omega: Any) -> np.ndarray:
        return 1j * _check_omega(omega)

    def one_plus_h1_response(self, omega: Any) -> np.ndarray:
        """``1 + H1 = (D − l_{n+1})/D`` at ``s = jω``, from the factored form (no cancellation).

        Parameters
        ----------
        omega : array_like
            Frequencies in rad/s.

        Returns
        -------
        ndarray
            Complex values, the shape of ``omega``.
        """
        s = self._s(omega)
        w0 = self.omega0
        ratios = (s[..., None] - self._roots_q()) / (s[..., None] + w0)
        return s / (s + w0) * np.prod(ratios, axis=-1)

    def h1_response(self, omega: Any) -> np.ndarray:
        """``H1(jω) = −(ω0/(jω + ω0))^(n+1)``.

        Parameters
        ----------
        omega : array_like
            Frequencies in rad/s.

        Returns
        -------
        ndarray
            Complex values, the shape of ``omega``.
        """
        s = self._s(omega)
        return -((self.omega0 / (s + self.omega0)) ** (self.order + 1))

    def h2_response(self, omega: Any) -> np.ndarray:
        """``H2(jω) = (1/b0)·(ω0/(s+ω0))·(ω0·s/(s+ω0))ⁿ`` — bounded factors, no overflow.

        Parameters
        ----------
        omega : array_like
            Frequencies in rad/s.

        Returns
        -------
        ndarray
            Complex values, the shape of ``omega``.
        """
        s = self._s(omega)
        w0 = self.omega0
        return (w0 / (s + w0)) * (w0 * s / (s + w0)) ** self.order / self.b0

    def h1_prime_response(self, omega: Any) -> np.ndarray:
        """``H1'(jω) = 1/(1 + H1(jω))``.

        Parameters
        ----------
        omega : array_like
            Frequencies in rad/s (ω = 0 is H1's pole: infinite).

        Returns
        -------
        ndarray
            Complex values, the shape of ``omega``.
        """
        return 1.0 / self.one_plus_h1_response(omega)

    def h1_prime_h2_response(self, omega: Any) -> np.ndarray:
        """``H1'H2(jω) = (ω0/b0)·(1/s)·∏_{k=1..n} ω0·s/(s + ω0(1 − ζ^k))``.

        Parameters
        ----------
        omega : array_like
            Frequencies in rad/s, nonzero.

        Returns
        -------
        ndarray
            Complex values, the shape of ``omega``.
        """
        s = self._s(omega)
        w0 = self.omega0
        factors = w0 * s[..., None] / (s[..., None] - self._roots_q())
        return (w0 / self.b0) / s * np.prod(factors, axis=-1)

    # ---- discretisation ---------------------------------------------------------------------

    def discretize(self, Ts: float, method: str = "tustin") -> control.StateSpace:
        """The observer (3.7) sampled at ``Ts`` (``"zoh"`` or ``"tustin"``), inputs ``[u, y]``.

        Parameters
        ----------
        Ts : float
            Sample time in seconds.
        method : {"tustin", "zoh"}
            The discretisation of :func:`control.sample_system`.

        Returns
        -------
        control.StateSpace
            Discrete, with ``dt = Ts``.
        """
        ts, meth = _check_ts(Ts), _check_method(method)
        return control.sample_system(self.state_space(), ts, method=meth, name="eso_d")

    def control_law_block(self, Ts: float, method: str = "tustin") -> control.StateSpace:
        """Discrete ESO control law ``u = u0 − f̂/b0``: inputs ``[u0, y]``, output ``u``.

        The algebraic loop through the observer's direct term (Tustin) is solved in closed form;
        see the module docstring for the exact matrices.  The continuous counterpart is
        ``u = H1'·u0 − H1'·H2·y``.

        Parameters
        ----------
        Ts : float
            Sample time in seconds.
        method : {"tustin", "zoh"}
            The discretisation of the observer.

        Returns
        -------
        control.StateSpace
            Discrete, with ``dt = Ts``.

        Raises
        ------
        InputError
            ``1 + D_u/b0 = 0``: the law's algebraic loop has no solution.
        """
        obs = self.discretize(Ts, method)
        Phi, Gam, C, D = (np.asarray(M, float) for M in (obs.A, obs.B, obs.C, obs.D))
        b0 = self.b0
        du, dy = D[0, 0], D[0, 1]
        denom = 1.0 + du / b0
        if abs(denom) < 1e-12:
            raise InputError(
                "discrete ESO law is singular (1 + D_u/b0 = 0); change Ts or method", key="Ts"
            )
        g = 1.0 / denom
        gu, gy = Gam[:, [0]], Gam[:, [1]]
        A = Phi - gu @ (g * C / b0)
        B = np.hstack([gu * g, gy - gu * (g * dy / b0)])
        Cu = -g * C / b0
        Du = np.array([[g, -g * dy / b0]])
        return control.ss(
            A,
            B,
            Cu,
            Du,
            obs.dt,
            inputs=["u0", "y"],
            outputs=["u"],
            states=[f"eso_x{i}" for i in range(1, self.order + 2)],
            name="eso_law",
        )


# --------------------------------------------------------------------------- python-control forms


def _check_eso(eso: Any) -> ExtendedStateObserver:
    if not isinstance(eso, ExtendedStateObserver):
        raise InputTypeError(
            f"must be an ExtendedStateObserver, got {type(eso).__name__}", key="eso"
        )
    return eso


def _tf(num: np.ndarray, den: np.ndarray) -> control.TransferFunction:
    return control.tf(np.trim_zeros(num, "f") if np.any(num) else [0.0], np.trim_zeros(den, "f"))


def eso_loop(plant: Any, eso: ExtendedStateObserver) -> control.TransferFunction:
    """ESO loop ``L' = P·H1'·H2`` (3.13 uses ``1/(1 + L')``).

    Parameters
    ----------
    plant : control.TransferFunction or control.StateSpace
        The SISO plant P (rate-command to position for the GBT).
    eso : ExtendedStateObserver
        The observer (order n, b0, ω0).

    Returns
    -------
    control.TransferFunction
        ``L' = P·H1'·H2`` (Ranka (2016), eq. (3.13)).
    """
    eso = _check_eso(eso)
    return _siso_tf(plant, "plant") * eso.h1_prime_h2()


def equivalent_plant(plant: Any, eso: ExtendedStateObserver) -> control.TransferFunction:
    """Equivalent plant ``P_e = P·H1'/(1 + P·H1'·H2)`` (3.9).

    With ``P = N/M`` it is formed directly as ``N·D / (M·(D − l_{n+1}) + (l_{n+1}/b0)·N·sⁿ)``
    (no cascade of non-minimal products).  For ``P = b0/sⁿ`` the common factor ``D`` is not
    cancelled; call :func:`control.minreal` if a minimal form is needed.

    Parameters
    ----------
    plant : control.TransferFunction or control.StateSpace
        The SISO plant P.
    eso : ExtendedStateObserver
        The observer.

    Returns
    -------
    control.TransferFunction
        ``P_e`` (Ranka (2016), eq. (3.9)), not minimal.
    """
    eso = _check_eso(eso)
    N, M = _numden(_siso_tf(plant, "plant"))
    D = eso.characteristic_polynomial()
    lnb = eso.gains[-1] / eso.b0
    num = np.polymul(N, D)
    den = np.polyadd(
        np.polymul(M, eso._d_minus_l()), lnb * np.polymul(N, np.r_[1.0, np.zeros(eso.order)])
    )
    return _tf(num, den)


def total_controller(
    eso: ExtendedStateObserver, controller: Any, feedforward: Any = 1.0
) -> control.TransferFunction:
    """Total feedback controller ``C_total = H1'·(F_o·C_o + H2)`` (Ranka 2016, Fig. 3.4).

    See docs/architecture.md#the-linear-eso.

    ``u = H1'·F_o·C_o·F·r − C_total·y``; the checker tests the closed loop ``P·C_total``.

    Parameters
    ----------
    eso : ExtendedStateObserver
        The observer.
    controller : control.TransferFunction or number
        The outer controller ``C_o``.
    feedforward : control.TransferFunction or number
        The ESO feed-forward filter ``F_o`` (default 1).

    Returns
    -------
    control.TransferFunction
        ``C_total``.
    """
    eso = _check_eso(eso)
    Nc, Mc = _numden(_siso_tf(feedforward, "feedforward") * _siso_tf(controller, "controller"))
    D = eso.characteristic_polynomial()
    lnb = eso.gains[-1] / eso.b0
    num = np.polyadd(np.polymul(Nc, D), lnb * np.polymul(np.r_[1.0, np.zeros(eso.order)], Mc))
    den = np.polymul(Mc, eso._d_minus_l())
    return _tf(num, den)


def prefilter_path(
    eso: ExtendedStateObserver, controller: Any, feedforward: Any = 1.0, prefilter: Any = 1.0
) -> control.TransferFunction:
    """Reference path ``r → u``: ``H1'·F_o·C_o·F`` of ``u = H1'·(F_o·C_o·(F·r − y) − H2·y)``.

    Parameters
    ----------
    eso : ExtendedStateObserver
        The observer.
    controller : control.TransferFunction or number
        The outer controller ``C_o``.
    feedforward : control.TransferFunction or number
        The feed-forward filter ``F_o`` (default 1).
    prefilter : control.TransferFunction or number
        The prefilter ``F`` (default 1).

    Returns
    -------
    control.TransferFunction
        ``H1'·F_o·C_o·F``.
    """
    eso = _check_eso(eso)
    K = (
        _siso_tf(prefilter, "prefilter")
        * _siso_tf(feedforward, "feedforward")
        * _siso_tf(controller, "controller")
    )
    Nk, Mk = _numden(K)
    return _tf(np.polymul(Nk, eso.characteristic_polynomial()), np.polymul(Mk, eso._d_minus_l()))


# --------------------------------------------------------------------------- numpy forms


def eso_loop_response(plant_resp: Any, omega: Any, eso: ExtendedStateObserver) -> np.ndarray:
    """``L'(jω) = P·H1'·H2`` for plant responses of shape ``(..., n_freq)``.

    Parameters
    ----------
    plant_resp : array_like, shape (..., n_freq)
        Complex plant responses ``P(jω)``.
    omega : array_like, shape (n_freq,)
        Frequencies in rad/s.
    eso : ExtendedStateObserver
        The observer.

    Returns
    -------
    ndarray
        Complex ``L'(jω)``, the shape of ``plant_resp``.
    """
    eso = _check_eso(eso)
    return _as_response(plant_resp, "plant_resp", omega) * eso.h1_prime_h2_response(omega)


def equivalent_plant_response(
    plant_resp: Any, omega: Any, eso: ExtendedStateObserver
) -> np.ndarray:
    """``P_e(jω) = P/(1 + H1 + P·H2)`` (3.9), the pole of H1' at 0 cancelled analytically.

    Parameters
    ----------
    plant_resp : array_like, shape (..., n_freq)
        Complex plant responses ``P(jω)``.
    omega : array_like, shape (n_freq,)
        Frequencies in rad/s.
    eso : ExtendedStateObserver
        The observer.

    Returns
    -------
    ndarray
        Complex ``P_e(jω)``, the shape of ``plant_resp``.
    """
    eso = _check_eso(eso)
    P = _as_response(plant_resp, "plant_resp", omega)
    return P / (eso.one_plus_h1_response(omega) + P * eso.h2_response(omega))


def eso_sensitivity(plant_resp: Any, omega: Any, eso: ExtendedStateObserver) -> np.ndarray:
    """``|1/(1 + P·H1'·H2)|`` (3.13) = ``|(1 + H1)/(1 + H1 + P·H2)|``; shape of ``plant_resp``.

    Parameters
    ----------
    plant_resp : array_like, shape (..., n_freq)
        Complex plant responses ``P(jω)``.
    omega : array_like, shape (n_freq,)
        Frequencies in rad/s.
    eso : ExtendedStateObserver
        The observer.

    Returns
    -------
    ndarray
        The magnitude (linear, not dB) of the ESO loop's sensitivity, Ranka (2016), eq. (3.13).
    """
    eso = _check_eso(eso)
    P = _as_response(plant_resp, "plant_resp", omega)
    g1 = eso.one_plus_h1_response(omega)
    return np.abs(g1 / (g1 + P * eso.h2_response(omega)))


def model_matching(
    plant_resp: Any, omega: Any, eso: ExtendedStateObserver, feedforward_resp: Any = 1.0
) -> np.ndarray:
    """``|P·H1'·F_o/(1 + P·H1'·H2)| = |P_e·F_o|`` (3.15), to be bounded below and above.

    Parameters
    ----------
    plant_resp : array_like, shape (..., n_freq)
        Complex plant responses ``P(jω)``.
    omega : array_like, shape (n_freq,)
        Frequencies in rad/s.
    eso : ExtendedStateObserver
        The observer.
    feedforward_resp : array_like or complex
        ``F_o(jω)``, shape (n_freq,) or a scalar (default 1).

    Returns
    -------
    ndarray
        ``|P_e·F_o|`` (linear), the shape of ``plant_resp``; Ranka (2016), eq. (3.15).
    """
    Fo = _as_response(feedforward_resp, "feedforward_resp", omega)
    return np.abs(equivalent_plant_response(plant_resp, omega, eso) * Fo)


def model_matching_error(
    plant_resp: Any, omega: Any, eso: ExtendedStateObserver, feedforward_resp: Any = 1.0
) -> np.ndarray:
    """``|P·H1'·F_o/(1 + P·H1'·H2) − b0/sⁿ|`` — the difference form (3.14) of model matching.

    Parameters
    ----------
    plant_resp : array_like, shape (..., n_freq)
        Complex plant responses ``P(jω)``.
    omega : array_like, shape (n_freq,)
        Frequencies in rad/s.
    eso : ExtendedStateObserver
        The observer (its ``b0`` and order give the model ``b0/sⁿ``).
    feedforward_resp : array_like or complex
        ``F_o(jω)`` (default 1).

    Returns
    -------
    ndarray
        ``|P_e·F_o − b0/sⁿ|`` (linear), the shape of ``plant_resp``; Ranka (2016), eq. (3.14).
    """
    eso = _check_eso(eso)
    Fo = _as_response(feedforward_resp, "feedforward_resp", omega)
    model = eso.b0 / (1j * _check_omega(omega)) ** eso.order
    return np.abs(equivalent_plant_response(plant_resp, omega, eso) * Fo - model)


def model_matching_ratio(plant_resp: Any, omega: Any, eso: ExtendedStateObserver) -> np.ndarray:
    """Ratio form (3.16): ``max_{P1,P2} |P_e(P1)|/|P_e(P2)|`` at each frequency (linear).

    F_o cancels from the ratio, so it is a property of the ESO loop alone — the QFT tracking
    spread of the equivalent plant.  ``plant_resp`` has shape ``(n_plants, n_freq)``.

    Parameters
    ----------
    plant_resp : array_like, shape (n_plants, n_freq)
        Complex plant responses ``P(jω)``.
    omega : array_like, shape (n_freq,)
        Frequencies in rad/s.
    eso : ExtendedStateObserver
        The observer.

    Returns
    -------
    ndarray, shape (n_freq,)
        ``max |P_e| / min |P_e|`` over the plants (linear, >= 1); Ranka (2016), eq. (3.16).
    """
    P = _as_response(plant_resp, "plant_resp", omega)
    if P.ndim != 2:
        raise InputError(f"must have shape (n_plants, n_freq), got {P.shape}", key="plant_resp")
    mag = np.abs(equivalent_plant_response(P, omega, eso))
    return mag.max(axis=0) / mag.min(axis=0)


def total_controller_response(
    controller_resp: Any, omega: Any, eso: ExtendedStateObserver, feedforward_resp: Any = 1.0
) -> np.ndarray:
    """``C_total(jω) = F_o·C_o·H1' + H1'·H2``.

    Parameters
    ----------
    controller_resp : array_like
        ``C_o(jω)``, shape (n_freq,) or broadcastable.
    omega : array_like, shape (n_freq,)
        Frequencies in rad/s.
    eso : ExtendedStateObserver
        The observer.
    feedforward_resp : array_like or complex
        ``F_o(jω)`` (default 1).

    Returns
    -------
    ndarray
        Complex ``C_total(jω)``.
    """
    eso = _check_eso(eso)
    K = _as_response(controller_resp, "controller_resp", omega) * _as_response(
        feedforward_resp, "feedforward_resp", omega
    )
    return K / eso.one_plus_h1_response(omega) + eso.h1_prime_h2_response(omega)


def prefilter_path_response(
    controller_resp: Any,
    omega: Any,
    eso: ExtendedStateObserver,
    feedforward_resp: Any = 1.0,
    prefilter_resp: Any = 1.0,
) -> np.ndarray:
    """Reference path ``r → u``: ``H1'·F_o·C_o·F`` at ``jω``.

    Parameters
    ----------
    controller_resp : array_like
        ``C_o(jω)``, shape (n_freq,) or broadcastable.
    omega : array_like, shape (n_freq,)
        Frequencies in rad/s.
    eso : ExtendedStateObserver
        The observer.
    feedforward_resp : array_like or complex
        ``F_o(jω)`` (default 1).
    prefilter_resp : array_like or complex
        ``F(jω)`` (default 1).

    Returns
    -------
    ndarray
        Complex ``H1'·F_o·C_o·F`` at ``jω``.
    """
    eso = _check_eso(eso)
    K = (
        _as_response(controller_resp, "controller_resp", omega)
        * _as_response(feedforward_resp, "feedforward_resp", omega)
        * _as_response(prefilter_resp, "prefilter_resp", omega)
    )
    return K / eso.one_plus_h1_response(omega)


# --------------------------------------------------------------------------- discrete controller


def _discrete_siso(sys: Any, Ts: float, method: str, key: str, name: str) -> control.StateSpace:
    """A SISO block at ``Ts``: continuous ones are sampled, discrete ones must have dt = Ts."""
    if isinstance(sys, (int, float, np.integer, np.floating)) and not isinstance(sys, bool):
        sys = control.tf([float(sys)], [1.0])
    if not isinstance(sys, (control.TransferFunction, control.StateSpace)):
        raise InputTypeError(
            f"must be an LTI system or a number, got {type(sys).__name__}", key=key
        )
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise InputError("must be SISO", key=key)
    if sys.dt in (0, None):
        sysd = control.sample_system(control.ss(sys), Ts, method=method)
    else:
        if sys.dt is True or not math.isclose(float(sys.dt), Ts, rel_tol=1e-9):
            raise InputError(f"discrete block must have dt = {Ts}, got {sys.dt}", key=key)
        sysd = control.ss(sys)
    return control.ss(sysd.A, sysd.B, sysd.C, sysd.D, Ts, inputs=["in"], outputs=["out"], name=name)


def discrete_eso_controller(
    eso: ExtendedStateObserver,
    controller: Any,
    feedforward: Any = 1.0,
    prefilter: Any = 1.0,
    Ts: float = 0.02,
    method: str = "tustin",
) -> control.StateSpace:
    """The whole ESO 2-DOF law as one discrete block: inputs ``[r, y]``, output ``u``.

    ``r → F → (+) → F_o·C_o → u0 → [ESO law] → u`` with ``−y`` into the summing junction and
    ``y`` into the observer (module docstring).  Continuous blocks are sampled at ``Ts`` by
    ``method``; already-discrete blocks (dt = Ts) are used as they are.

    Its continuous counterpart is ``[prefilter_path, −total_controller]``.

    Parameters
    ----------
    eso : ExtendedStateObserver
        The continuous observer, discretised here.
    controller : control.TransferFunction or number
        The outer controller ``C_o`` (continuous, or discrete at ``Ts``).
    feedforward : control.TransferFunction or number
        The feed-forward filter ``F_o`` (default 1).
    prefilter : control.TransferFunction or number
        The prefilter ``F`` (default 1).
    Ts : float
        Sample time in seconds (default 0.02 s, the GBT servo's 50 Hz).
    method : {"tustin", "zoh"}
        How continuous blocks are sampled (:func:`control.sample_system`).

    Returns
    -------
    control.StateSpace
        Discrete, inputs ``[r, y]``, output ``u``, sample time ``Ts``.
    """
    eso = _check_eso(eso)
    ts, meth = _check_ts(Ts), _check_method(method)
    Fd = _discrete_siso(prefilter, ts, meth, "prefilter", "F")
    # F_o and C_o are sampled separately so that either may already be discrete; for Tustin
    # this equals sampling the product (Tustin is a substitution of s).
    Kd = control.ss(
        _discrete_siso(feedforward, ts, meth, "feedforward", "Fo")
        * _discrete_siso(controller, ts, meth, "controller", "Co")
    )
    Kd = control.ss(Kd.A, Kd.B, Kd.C, Kd.D, ts, inputs=["in"], outputs=["out"], name="FoCo")
    law = eso.control_law_block(ts, meth)
    sumblk = control.summing_junction(inputs=["rf", "-y"], output="e", dt=ts, name="sum")
    return control.interconnect(
        [Fd, sumblk, Kd, law],
        connections=[["sum.rf", "F.out"], ["FoCo.in", "sum.e"], ["eso_law.u0", "FoCo.out"]],
        inplist=[["F.in"], ["sum.y", "eso_law.y"]],
        inputs=["r", "y"],
        outlist=["eso_law.u"],
        outputs=["u"],
        dt=ts,
        name="eso_controller",
        check_unused=False,
    )
