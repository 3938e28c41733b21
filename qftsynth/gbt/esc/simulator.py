"""Fast, deterministic simulation of the two-channel sinusoidal ESC with QD feed-forward.

Every linear block of Figs 4.4/4.5 is discretised *exactly* for a zero-order-held input at the
fixed step ``dt`` (the matrix exponential of :func:`scipy.linalg.expm`, as in
:func:`scipy.signal.cont2discrete`); the only non-linearity, the beam
(4.12), is evaluated once per step.  Per step ``n`` (conventions of
docs/architecture.md#extremum-seeking-signal-conventions)::

    Θ_n − Θ*      = C_act x_n                    (G_act strictly proper: no algebraic loop)
    f_n           = K exp(−e_nᵀ P_e e_n),  e_n = Θ_n − Θ*(t_n)
    ξ_p,n         = k_p sin(ω_p t_n + β_p − φ_p) y_f,n
    c_p,n − Θ*_p  = θ_D,p(t_n) − Θ*_p + a_p sin(ω_p t_n + β_p) + θ̂_p,n
    x_{n+1}       = A_d x_n + B_d (c_n − Θ*)     (G_act, 2.19)
    y_f,{n+1}     = e^{−h dt} y_f,n + (1 − e^{−h dt})/h f_n   (with a high-pass s/(s+h_w):
                    the ZOH of the cascade, one more state w, and ξ demodulates y_f − h_w w)
    [z, θ̂]_{n+1}  = ZOH of (1/s)·p_c/(s+p_c) driven by ξ_n

The recurrence is a CasADi SX step function accumulated over ``CHUNK`` steps (``mapaccum``),
just-in-time compiled with the system C compiler when there is one (CasADi's virtual machine
otherwise), and called in chunks for each wind seed.  The wind sway (4.13)
is open loop, so it is generated beforehand, exactly, from the 100 Hz zero-order-held noise.
It is the recurrence's only per-step input: Θ*(t_n), θ_D(t_n) and t_n = n·dt are rebuilt inside
the compiled step from the sway, the direction, the QD gain and offset and a step counter (the
same floating-point operations as the NumPy expressions, so the same numbers); converting the
inputs into CasADi matrices had cost more than the step itself (0.6 of 0.85 µs per step with
five input rows, 0.07 µs with one row passed as a list), and the compiled chunk now reads the
sway from, and writes its outputs into, NumPy arrays in place (:func:`_chunk_runner`; reading
the outputs back as a DM had cost another 0.1 µs per step).

Why a 1 ms step: the fastest signal is the dither (ω ≤ 62.6 rad/s), and a ZOH step adds a lag
of ω·dt/2 to the sampled beam signal; at 1 ms that is ≤ 0.031 rad at the highest admissible
dither and 0.005 rad at the thesis's 10 rad/s (cos ≥ 0.9995 on the demodulated gain).  The
mean signal changes by < 1e-4 from 1 ms to 0.25 ms (``tests/gbt/esc/test_esc_sim.py``).
"""

from __future__ import annotations

import functools
import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal

import casadi as ca
import numpy as np
import scipy.linalg as sla
from scipy.signal import tf2ss

from qftsynth.gbt.esc.design import ESCDesign
from qftsynth.gbt.esc.scenario import Scenario, Wind

__all__ = ["Mode", "MODES", "SimResult", "simulate", "wind_sway", "mean_signal", "realise", "CHUNK"]

Mode = Literal["qd", "esc", "esc+qd"]
#: The three scenarios of Figs 4.9-4.11.
MODES: tuple[str, ...] = ("qd", "esc", "esc+qd")
#: Steps per CasADi call: amortises the Python call and keeps the input block small (0.4 MB).
CHUNK = 10000


def realise(num, den) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous state-space (A, B, C) of a strictly proper num/den.

    Modal (diagonal) when the poles are real and distinct — it makes the per-step cost of
    the recurrence linear in the order — otherwise the controllable canonical form.
    """
    num = np.atleast_1d(np.asarray(num, float))
    den = np.atleast_1d(np.asarray(den, float))
    poles = np.roots(den)
    if np.all(np.abs(poles.imag) < 1e-12):
        p = np.sort(poles.real)
        if np.min(np.diff(p), initial=np.inf) > 1e-6 * max(1.0, float(np.max(np.abs(p)))):
            # residues r_i = num(p_i)/den'(p_i) of the partial-fraction expansion
            r = np.polyval(num, p) / np.polyval(np.polyder(den), p)
            return np.diag(p), np.ones((len(p), 1)), r[None, :]
    A, B, C, D = tf2ss(num, den)
    if np.any(np.abs(D) > 0):
        raise ValueError("transfer function must be strictly proper")
    return A, B, C


def _zoh(A, B, C, dt):
    """Exact zero-order-hold discretisation (A_d, B_d, C) of (A, B, C) at step ``dt``.

    A diagonal A (the modal realisation of :func:`realise`) has the closed form
    A_d = diag(e^{p dt}), B_d = (e^{p dt} − 1)/p · B (``expm1`` keeps it exact for small p dt);
    otherwise one :func:`scipy.linalg.expm` of [[A, B], [0, 0]]·dt, the map of
    ``scipy.signal.cont2discrete(..., method="zoh")``.  Why not cont2discrete/expm always: in
    SciPy 1.17 both take 10–20 ms on these small, small-norm blocks, and a run builds several.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    if A.shape[0] and np.count_nonzero(A - np.diag(np.diag(A))) == 0 and np.all(np.diag(A) != 0.0):
        p = np.diag(A)
        return np.diag(np.exp(p * dt)), (np.expm1(p * dt) / p)[:, None] * B, np.asarray(C, float)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = sla.expm(M * dt)
    return E[:n, :n], E[:n, n:], np.asarray(C, float)


def _integrator_lowpass_zoh(pc: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form ZOH of (1/s)·p_c/(s+p_c) with states [z, θ̂]: z' = −p_c z + p_c ξ, θ̂' = z.

    A_d = [[e, 0], [(1 − e)/p_c, 1]], B_d = [1 − e, dt − (1 − e)/p_c], e = e^{−p_c dt}; the
    last entry by its series when p_c dt is small (it is a difference of nearly equal terms).
    """
    x = pc * dt
    one_m_e = -math.expm1(-x)
    if x < 1e-2:
        # x − (1 − e^{−x}) = x²/2 − x³/6 + x⁴/24 − x⁵/120 + x⁶/720 − …
        rest = x * x * (0.5 - x / 6.0 + x * x / 24.0 - x**3 / 120.0 + x**4 / 720.0)
    else:
        rest = x - one_m_e
    Ad = np.array([[1.0 - one_m_e, 0.0], [one_m_e / pc, 1.0]])
    Bd = np.array([[one_m_e], [rest / pc]])
    return Ad, Bd


# --------------------------------------------------------------------------- wind (4.13)


def _wind_sub_matrices(wind: Wind, dt: float):
    """ZOH maps of H(s) from the start of a noise interval to each of its m sub-steps."""
    A, B, C = realise(wind.num, wind.den)
    m = int(round(wind.noise_sample_time / dt))
    if m < 1 or abs(m * dt - wind.noise_sample_time) > 1e-9 * wind.noise_sample_time:
        raise ValueError("wind.noise_sample_time must be a multiple of the simulation step")
    subs = [
        _zoh(A, B, C, j * dt)[:2] if j else (np.eye(len(A)), np.zeros_like(B)) for j in range(m)
    ]
    Ad, Bd, _ = _zoh(A, B, C, wind.noise_sample_time)
    return Ad, Bd, C, np.stack([s[0] for s in subs]), np.stack([s[1] for s in subs]), m


def wind_sway(wind: Wind, seeds, dt: float, n_steps: int) -> np.ndarray:
    """Sway(t_n) of (4.13) for each seed, shape (len(seeds), n_steps), rad.

    Generated for a unit RMS and scaled, so scenarios that only change ``sway_rms`` (wind × 1.5)
    share the cached realisations; each seed is cached on its own.

    Parameters
    ----------
    wind : Wind
        The wind model (RMS sway, spectrum).
    seeds : iterable of int
        One realisation per seed.
    dt : float
        Sample time in seconds.
    n_steps : int
        Samples per realisation.

    Returns
    -------
    ndarray, shape (len(seeds), n_steps)
        The sway in rad.
    """
    unit = replace(wind, sway_rms=1.0)
    rows = [_wind_cached(unit, (int(s),), float(dt), int(n_steps))[0] for s in seeds]
    out = np.array(rows).reshape(len(rows), int(n_steps))
    return wind.sway_rms * out


@functools.lru_cache(maxsize=96)
def _wind_cached(wind: Wind, seeds: tuple[int, ...], dt: float, n_steps: int) -> np.ndarray:
    """Generate the sway; see :func:`wind_sway`.

    White noise, zero-order held every ``noise_sample_time``, through H(s); the noise is
    scaled so the *stationary* sway RMS equals ``wind.sway_rms`` (the dissertation does not
    print its noise sample time, so the RMS is the scale).  The initial filter state is drawn
    from its stationary law when ``stationary_start`` so the window sees stationary wind.
    Deterministic: seed s always uses ``numpy.random.default_rng(s)``.
    """
    Ad, Bd, C, Asub, Bsub, m = _wind_sub_matrices(wind, dt)
    sigma = sla.solve_discrete_lyapunov(Ad, Bd @ Bd.T)  # state covariance, unit-variance noise
    sigma = 0.5 * (sigma + sigma.T)
    scale = wind.sway_rms / math.sqrt(float((C @ sigma @ C.T)[0, 0]))
    n_int = -(-n_steps // m)
    chol = np.linalg.cholesky(sigma + 1e-30 * np.eye(len(Ad)))
    x0s, ws = [], []
    for s in seeds:
        rng = np.random.default_rng(int(s))
        x0 = chol @ rng.standard_normal(len(Ad)) if wind.stationary_start else np.zeros(len(Ad))
        if wind.distribution == "uniform":
            w = rng.uniform(-math.sqrt(3.0), math.sqrt(3.0), n_int)  # unit variance
        else:
            w = rng.standard_normal(n_int)
        x0s.append(x0)
        ws.append(w)
    W = np.array(ws)  # (S, K)
    X = np.empty((n_int, len(seeds), len(Ad)))
    x = np.array(x0s)
    for i in range(n_int):  # 20k tiny matvecs for 200 s: ~50 ms, vectorised on seeds
        X[i] = x
        x = x @ Ad.T + W[:, i : i + 1] * Bd[:, 0]
    # y[i*m + j] = C (A_j x_i + B_j w_i)
    CA = np.einsum("ok,jkl->jl", C, Asub)  # (m, n)
    CB = np.einsum("ok,jkl->j", C, Bsub)  # (m,)
    Y = np.einsum("jl,isl->sij", CA, X) + CB[None, None, :] * W[:, :, None]
    return scale * Y.reshape(len(seeds), n_int * m)[:, :n_steps]


# --------------------------------------------------------------------------- compiled recurrence


def _plant_vector(plant, dt: float) -> tuple[np.ndarray, np.ndarray, int, bool]:
    """ZOH plant data passed to the compiled step at run time, with DC-equilibrium state.

    Returns (vector, state per unit DC input, delay steps, modal?).  Passing the matrices as
    run-time parameters (rather than constants of the compiled code) lets every actuator model of a
    scenario family (time scale, gain error) share one compiled function.
    """
    A, B, C = realise(plant.num, plant.den)
    Ad, Bd, Cd = _zoh(A, B, C, dt)
    modal = np.count_nonzero(A - np.diag(np.diag(A))) == 0
    head = np.diag(Ad) if modal else Ad.ravel()
    xeq = -np.linalg.solve(A, B)[:, 0]
    m = delay_steps(plant, dt)
    return np.r_[head, Bd[:, 0], Cd[0]], xeq, m, bool(modal)


def dc_gain(plant) -> float:
    """G_act(0) (1 for the nominal (2.19); 1 + gain error for a perturbed model)."""
    return float(plant.num[-1] / plant.den[-1])


def delay_steps(plant, dt: float) -> int:
    """The plant's input delay as an integer number of simulation steps (exact, no Padé)."""
    tau = float(getattr(plant, "delay", 0.0))
    m = int(round(tau / dt))
    if abs(m * dt - tau) > 1e-9 * max(1.0, tau):
        raise ValueError(f"actuator delay {tau} s is not a multiple of the step {dt} s")
    return m


#: Number of entries of the run-time parameter vector before the plant block.
_N_DESIGN = 16
#: Entries of the input map after the beam: dt, direction (2), QD gain, QD offset (2).
_N_INPUT = 6
#: Entries of the high-pass block at the very end (only with h_w > 0): see :func:`_highpass`.
_N_HIGHPASS = 4


@functools.lru_cache(maxsize=16)
def _chunk_function(
    na: int, modal: bool, n_delay: int, lean: bool, highpass: bool = False
) -> ca.Function:
    """CasADi function advancing ``CHUNK`` steps of the loop (see module doc).

    Structure only (plant order, modal or dense, delay length, recorded outputs, whether the
    output path has a high-pass) is compiled in; the design, the ZOH plant matrices and the
    beam matrix are run-time parameters.
    """
    n_plant = (na if modal else na * na) + 2 * na
    nx = 2 * na + 5 + 2 * n_delay + int(highpass) + 1
    x = ca.SX.sym("x", nx)  # ..., [high-pass state w,] step counter n (t_n = n·dt)
    w = ca.SX.sym("w", 1)  # sway(t_n) (gust included)
    npar = _N_DESIGN + n_plant + 4 + _N_INPUT + (_N_HIGHPASS if highpass else 0)
    # design (see _params), plant (see _plant_vector), P_e, K, input map (see _input_map)
    p = ca.SX.sym("p", npar)
    k, a, om, be, ph = p[0:2], p[2:4], p[4:6], p[6:8], p[8:10]
    ay, by = p[10], p[11]
    a11, a21, b1, b2 = p[12], p[13], p[14], p[15]
    q = _N_DESIGN
    if modal:
        Ad = ca.diag(p[q : q + na])
        q += na
    else:
        Ad = ca.reshape(p[q : q + na * na], na, na).T  # row-major ravel on the numpy side
        q += na * na
    Bd, Cd = p[q : q + na], p[q + na : q + 2 * na].T
    q += 2 * na
    P11, P12, P22, peak = p[q], p[q + 1], p[q + 2], p[q + 3]
    q += 4
    dt, dvec, g_qd, off_qd = p[q], p[q + 1 : q + 3], p[q + 3], p[q + 4 : q + 6]
    q += _N_INPUT
    # the open-loop inputs from the one sway sample, as simulate() defines them:
    # Θ*(t) − Θ* = sway·d, θ_D − Θ* = (1 − QD gain error)·(Θ*(t) − Θ*) + offset (0 for ESC alone)
    t = x[nx - 1] * dt
    star = ca.vertcat(dvec[0] * w[0], dvec[1] * w[0])
    qd = ca.vertcat(g_qd * star[0] + off_qd[0], g_qd * star[1] + off_qd[1])
    xa = [x[0:na], x[na : 2 * na]]
    yf = x[2 * na]
    z = [x[2 * na + 1], x[2 * na + 3]]
    th = [x[2 * na + 2], x[2 * na + 4]]
    base = 2 * na + 5
    buf = [x[base : base + n_delay], x[base + n_delay : base + 2 * n_delay]]
    theta = ca.vertcat(ca.mtimes(Cd, xa[0]), ca.mtimes(Cd, xa[1]))
    e = theta - star
    f = peak * ca.exp(-(P11 * e[0] ** 2 + 2 * P12 * e[0] * e[1] + P22 * e[1] ** 2))
    if highpass:
        # y = 1/(s+h)·s/(s+h_w)[f] = y_f − h_w·w with w = 1/(s+h_w)[y_f]
        wo = x[nx - 2]
        hw, c21, c22, d2 = p[q], p[q + 1], p[q + 2], p[q + 3]
        y_dem = yf - hw * wo
        wo_next = c21 * yf + c22 * wo + d2 * f
    else:
        y_dem = yf
    nxt, u_out, nbuf = [], [], []
    for i in range(2):
        phase = om[i] * t + be[i]
        xi = k[i] * ca.sin(phase - ph[i]) * y_dem
        u = qd[i] + a[i] * ca.sin(phase) + th[i]
        u_out.append(u)
        # an input delay of n_delay steps is a shift register of past commands: exact for a
        # delay that is a multiple of dt, and it keeps the actuator model rational
        u_act = buf[i][n_delay - 1] if n_delay else u
        if n_delay:
            nbuf.append(ca.vertcat(u, buf[i][0 : n_delay - 1]))
        nxt.append(
            (ca.mtimes(Ad, xa[i]) + Bd * u_act, a11 * z[i] + b1 * xi, th[i] + a21 * z[i] + b2 * xi)
        )
    xn = ca.vertcat(
        nxt[0][0],
        nxt[1][0],
        ay * yf + by * f,
        nxt[0][1],
        nxt[0][2],
        nxt[1][1],
        nxt[1][2],
        *nbuf,
        *([wo_next] if highpass else []),
        x[nx - 1] + 1.0,
    )
    out = f if lean else ca.vertcat(f, e, u_out[0], u_out[1], th[0], th[1])
    step = ca.Function("esc_step", [x, w, p], [xn, out])
    acc = step.mapaccum("esc_acc", CHUNK)
    # the sway comes in as a column (CHUNK × 1), read in place by _chunk_runner
    X0, Wc, Pc = ca.MX.sym("x0", nx), ca.MX.sym("w", CHUNK, 1), ca.MX.sym("p", npar)
    xs, ys = acc(X0, Wc.T, Pc)
    args, res = [X0, Wc, Pc], [xs[:, -1], ys]
    try:
        # a C compiler turns the 1000s of VM calls into a tight loop (~3x faster); the VM is
        # the fallback so a machine without a compiler still runs, only slower.
        with tempfile.TemporaryDirectory(prefix="qftsynth_esc_") as tmp:
            fun = ca.Function(
                "esc_chunk",
                args,
                res,
                {
                    "jit": True,
                    "compiler": "shell",
                    "jit_cleanup": False,
                    "jit_options": {
                        "flags": ["-O2"],
                        "verbose": False,
                        "cleanup": False,
                        "directory": tmp + "/",
                    },
                },
            )
            fun(np.zeros(nx), np.zeros((CHUNK, 1)), np.zeros(npar))  # load before tmp goes
        return fun
    except Exception:  # noqa: BLE001 - any compiler failure means: use the VM
        return ca.Function("esc_chunk", args, res)


def _chunk_runner(fun: ca.Function, nx: int, n_out: int, params: np.ndarray):
    """``(run, x, w, ys)``: ``run()`` evaluates ``fun`` on the arrays ``x`` (the state, replaced
    by the state after the chunk), ``w`` (the chunk's sway) and ``params``, writing the outputs
    into ``ys`` (CHUNK × n_out).

    CasADi reads and writes these numpy arrays in place: building a DM from the sway and
    reading the outputs back element by element cost about a third of a chunk's time, and
    the numbers are the same.
    """
    buf, run = fun.buffer()
    x = np.zeros(nx)
    w = np.zeros(CHUNK)
    p = np.ascontiguousarray(params, dtype=float)
    ys = np.zeros((CHUNK, n_out))  # column-major n_out × CHUNK, as CasADi stores it
    # casadi.pyi gives set_arg/set_res the byte-size parameter of the C++ method, which the
    # Python binding takes from the buffer itself (it refuses a third argument at run time)
    set_arg: Callable[[int, memoryview], None] = buf.set_arg  # type: ignore[assignment]
    set_res: Callable[[int, memoryview], None] = buf.set_res  # type: ignore[assignment]
    # ``a.data``: the array's buffer as a memoryview (numpy types ndarray as a Buffer only
    # for Python >= 3.12)
    set_arg(0, x.data)
    set_arg(1, w.data)
    set_arg(2, p.data)
    x_next = np.zeros(nx)  # not x itself: CasADi may write before it has read
    set_res(0, x_next.data)
    set_res(1, ys.reshape(-1).data)

    def call(_alive=(buf, p)):  # the buffer and the arrays it reads live with call
        run()
        x[:] = x_next  # the state after the chunk starts the next one

    return call, x, w, ys


def _highpass(d: ESCDesign, dt: float) -> np.ndarray:
    """[h_w, c21, c22, d2]: the w row of the exact ZOH of the cascade 1/(s+h)·1/(s+h_w) with
    states [y_f, w] (y_f' = −h y_f + f, w' = y_f − h_w w) driven by the held f."""
    h, hw = d.washout, d.highpass
    Ad, Bd, _ = _zoh(
        np.array([[-h, 0.0], [1.0, -hw]]), np.array([[1.0], [0.0]]), np.zeros((1, 2)), dt
    )
    return np.array([hw, Ad[1, 0], Ad[1, 1], Bd[1, 0]])


def _params(d: ESCDesign, dt: float) -> np.ndarray:
    """Design → parameter vector, with the tunable linear blocks discretised by ZOH."""
    h, pc = d.washout, d.lowpass
    ay, by, _ = _zoh(np.array([[-h]]), np.array([[1.0]]), np.array([[1.0]]), dt)
    # (1/s)·pc/(s+pc) with states [z, θ̂]: z' = −pc z + pc ξ, θ̂' = z
    Ac, Bc = _integrator_lowpass_zoh(pc, dt)
    return np.r_[
        d.k,
        d.a,
        d.omega,
        d.dither_phase,
        d.demod_phase,
        ay[0, 0],
        by[0, 0],
        Ac[0, 0],
        Ac[1, 0],
        Bc[0, 0],
        Bc[1, 0],
    ].astype(float)


# --------------------------------------------------------------------------- public API


@dataclass(frozen=True)
class SimResult:
    """Trajectories of one simulation batch (one row per seed).

    Attributes
    ----------
    t : ndarray (N,)
        Sample times t_n = n·dt, s.
    f : ndarray (S, N)
        Normalised signal f(Θ(t_n)) of (4.12).
    error : ndarray (S, 2, N) or None
        Θ − Θ*(t) (the negative of the thesis's plotted Θ* − Θ), rad.
    command : ndarray (S, 2, N) or None
        c − Θ*: the command to the subreflector servo minus the static pointing, rad.
    theta_hat : ndarray (S, 2, N) or None
        The ESC estimate θ̂, rad.
    sway : ndarray (S, N)
        Sway(t_n) (before the direction vector), rad.
    seeds : tuple[int, ...]
    """

    t: np.ndarray
    f: np.ndarray
    error: np.ndarray | None
    command: np.ndarray | None
    theta_hat: np.ndarray | None
    sway: np.ndarray
    seeds: tuple[int, ...]

    def trace(self, name: Literal["error", "command", "theta_hat"]) -> np.ndarray:
        """The recorded trajectory ``name`` (``error``, ``command`` or ``theta_hat``).

        Raises
        ------
        ValueError
            When the batch ran with ``record=False``, which keeps only ``f`` and ``sway``.
        """
        v = getattr(self, name)
        if v is None:
            raise ValueError(f"{name} is not recorded: simulate with record=True")
        return v

    def mean_signal(self, window: tuple[float, float]) -> np.ndarray:
        """Mean of f over ``window`` (inclusive start, exclusive end) for each seed.

        Parameters
        ----------
        window : tuple of float
            Start and end time, s.

        Returns
        -------
        ndarray, shape (n_seeds,)
            The mean received signal per seed.
        """
        return mean_signal(self.t, self.f, window)


def mean_signal(t: np.ndarray, f: np.ndarray, window: tuple[float, float]) -> np.ndarray:
    """Mean of the samples of ``f`` with ``window[0] ≤ t < window[1]`` along the last axis."""
    sel = (t >= window[0] - 1e-9) & (t < window[1] - 1e-9)
    return np.asarray(f)[..., sel].mean(axis=-1)


def _null_design(like: ESCDesign | None) -> ESCDesign:
    return ESCDesign(
        k=(0.0, 0.0),
        a=(0.0, 0.0),
        omega=(10.0, 10.0),
        dither_phase=(0.0, 0.0),
        demod_phase=(0.0, 0.0),
        washout=like.washout if like else 100.0,
        lowpass=like.lowpass if like else 0.5,
    )


def simulate(
    sc: Scenario,
    design: ESCDesign | None,
    seeds,
    mode: str = "esc+qd",
    *,
    horizon: float | None = None,
    dt: float | None = None,
    theta_hat0=(0.0, 0.0),
    wind: bool = True,
    record: bool = True,
    initial_error=None,
    cold_start: bool = False,
    gust: tuple[float, float] | None = None,
) -> SimResult:
    """Simulate the subreflector ESC loop of Fig. 4.7 for each wind seed.

    Parameters
    ----------
    sc : Scenario
        Beam, actuator (``sc.plant``, including its input delay), wind and QD errors; a member
        of a scenario family is applied first with :func:`qftsynth.gbt.esc.cases.apply_case`.
    design : ESCDesign or None
        The ESC; ignored (ESC switched off) for ``mode="qd"``.
    seeds : iterable of int
        Wind seeds; each gives ``numpy.random.default_rng(seed)`` noise.
    mode : {"qd", "esc", "esc+qd"}
        Fig. 4.9 (QD feed-forward only), Fig. 4.10 (ESC only: static pointing Θ_D = Θ*),
        Fig. 4.11 (ESC + QD feed-forward (4.14)).
    horizon, dt : float, optional
        Default to ``sc.evaluation``.
    theta_hat0 : (float, float) or array (S, 2)
        Initial ESC estimate θ̂(0), rad, for all seeds or one row per seed: the command
        starts this far from the pointing (an initial offset after a slew).
    initial_error : (float, float) or array (S, 2), optional
        Initial pointing error, rad: θ̂(0) is set so that the command without its dither
        starts this far from the instantaneous optimum Θ*(0), whatever the QD's static error
        and the sway at t = 0 (overrides ``theta_hat0``).  Used for initial offsets after a
        slew and for the basin of attraction.
    wind : bool
        False freezes Θ*(t) = Θ* (static extremum).
    record : bool
        False returns only ``f`` (faster, used by the tuner).
    cold_start : bool
        False: every filter starts at the DC equilibrium of the first command (the
        subreflector already pointed).  True: the actuator output is at rest at 0 (absolute),
        so the first command is a step of Θ* (``beam.optimum``, 1′ per axis for the GBT); the
        output filter starts at the equilibrium of the signal received at rest.
    gust : (float, float), optional
        ``(time, step)``: a step of ``step`` rad added to the sway at ``time`` s.

    Returns
    -------
    SimResult
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    seeds = tuple(int(s) for s in seeds)
    horizon = sc.evaluation.horizon if horizon is None else float(horizon)
    dt = sc.evaluation.dt if dt is None else float(dt)
    n = int(round(horizon / dt)) + 1
    n_chunks = -(-n // CHUNK)
    n_pad = n_chunks * CHUNK
    S = len(seeds)
    t = np.arange(n_pad) * dt
    sway = wind_sway(sc.wind, seeds, dt, n_pad) if wind else np.zeros((S, n_pad))
    if gust is not None:
        sway = sway + np.where(t >= gust[0] - 1e-12, gust[1], 0.0)[None, :]
    d_vec = np.asarray(sc.wind.direction, float)
    star = sway[:, None, :] * d_vec[None, :, None]  # Θ*(t) − Θ*, (S, 2, N)
    if mode == "esc":
        qd = np.zeros_like(star)
    else:
        qd = (1.0 - sc.qd.gain_error) * star + np.asarray(sc.qd.offset)[None, :, None]
    des = design if (mode != "qd" and design is not None) else _null_design(design)
    if mode != "qd" and design is None:
        raise ValueError("an ESC design is required for modes 'esc' and 'esc+qd'")
    th0 = np.broadcast_to(np.asarray(theta_hat0, float), (S, 2)).copy()
    if initial_error is not None:
        # command − Θ*(0) = qd(0) + θ̂(0) = star(0) + offset
        th0 = (
            np.broadcast_to(np.asarray(initial_error, float), (S, 2)) + star[:, :, 0] - qd[:, :, 0]
        )
    if mode == "qd":
        th0[:] = 0.0  # no ESC, no estimate
    plant_vec, xeq, m, modal = _plant_vector(sc.plant, dt)
    # the compiled step rebuilds star and qd from the sway with these (the same products and
    # sums as above, so the same numbers): one input row per step instead of five — moving
    # the inputs into CasADi costs more than the step itself
    g_qd, off_qd = (0.0, (0.0, 0.0)) if mode == "esc" else (1.0 - sc.qd.gain_error, sc.qd.offset)
    hp = des.highpass > 0.0
    P = np.r_[
        _params(des, dt),
        plant_vec,
        sc.beam.P[0][0],
        sc.beam.P[0][1],
        sc.beam.P[1][1],
        sc.beam.peak,
        dt,
        d_vec,
        g_qd,
        off_qd,
        _highpass(des, dt) if hp else [],
    ]
    na = len(xeq)
    Pm = np.asarray(sc.beam.P)
    u0 = qd[:, :, 0] + np.asarray(des.a) * np.sin(des.dither_phase) + th0  # first command
    # actuator input history: rest at absolute 0 (cold) or the first command (pointed)
    u_hist = np.tile(-np.asarray(sc.beam.optimum) / dc_gain(sc.plant), (S, 1)) if cold_start else u0
    e0 = u_hist * dc_gain(sc.plant) - star[:, :, 0]
    f0 = sc.beam.peak * np.exp(-np.einsum("si,ij,sj->s", e0, Pm, e0))
    X = np.zeros((2 * na + 5 + 2 * m + int(hp) + 1, S))  # last row: step counter, from 0
    X[:na] = xeq[:, None] * u_hist[:, 0]
    X[na : 2 * na] = xeq[:, None] * u_hist[:, 1]
    X[2 * na] = f0 / des.washout
    if hp:
        X[-2] = f0 / (des.washout * des.highpass)  # equilibrium: the high-pass output is 0
    X[2 * na + 2] = th0[:, 0]
    X[2 * na + 4] = th0[:, 1]
    base = 2 * na + 5
    X[base : base + m] = u_hist[:, 0]
    X[base + m : base + 2 * m] = u_hist[:, 1]

    fun = _chunk_function(na, modal, m, not record, hp)
    n_out = 1 if not record else 7
    out = np.empty((S, n_out, n_pad))
    run_chunk, x_in, w_in, ys = _chunk_runner(fun, X.shape[0], n_out, P)
    for i in range(S):
        x_in[:] = X[:, i]
        for c in range(n_chunks):
            sl = slice(c * CHUNK, (c + 1) * CHUNK)
            w_in[:] = sway[i, sl]
            run_chunk()  # x_in ← state after the chunk, ys ← outputs
            out[i, :, sl] = ys.T
    out = out[:, :, :n]
    return SimResult(
        t=t[:n],
        f=out[:, 0],
        seeds=seeds,
        sway=sway[:, :n],
        error=out[:, 1:3] if record else None,
        command=out[:, 3:5] if record else None,
        theta_hat=out[:, 5:7] if record else None,
    )
