"""Closed-loop poles: the roots of a polynomial in a scaled variable, the poles of one
unity-feedback loop (continuous, ZOH-sampled or given in z) and the stability of a set of poles.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..expr import polyadd_rows, polymul, polymul_rows
from ..plants import RationalModel


def _scaled_monic(p: np.ndarray) -> tuple[np.ndarray, float, int]:
    """``(q, scale, k0)``: ``p`` without its ``k0`` roots at zero, in the variable
    ``x = s/scale`` and monic (``q[0] == 1``); ``q`` has one element for a constant."""
    p = _lead_trimmed(p)
    if p.size <= 1:
        return np.ones(1), 1.0, 0
    nz = np.flatnonzero(p[::-1])
    k0 = int(nz[0]) if nz.size else 0  # roots at exactly zero
    q = p[: p.size - k0] if k0 else p
    deg = q.size - 1
    if deg == 0:
        return np.ones(1), 1.0, k0
    scale = abs(q[-1] / q[0]) ** (1.0 / deg) if q[-1] != 0 else 1.0
    scale = scale if np.isfinite(scale) and scale > 0 else 1.0
    # q(scale·x) / scale^deg: its roots are the roots of q divided by scale, of unit
    # geometric-mean magnitude
    qs = q * scale ** -np.arange(deg + 1.0)
    return qs / qs[0], scale, k0


def scaled_roots(p: np.ndarray) -> np.ndarray:
    """Roots of a polynomial, computed in a frequency-scaled variable for conditioning.

    Parameters
    ----------
    p : ndarray
        Real polynomial coefficients, highest power first.

    Returns
    -------
    ndarray
        Complex roots, the roots at zero (trailing zero coefficients) exactly zero.
    """
    return scaled_roots_many([p])[0]


def _scaled_monic_rows(P: np.ndarray) -> list[tuple[np.ndarray, float, int]]:
    """:func:`_scaled_monic` of every row of ``P`` (polynomials of one length), the arithmetic
    done on all rows at once; a row that leads with a zero is prepared alone."""
    out: list = [None] * P.shape[0]
    lead0 = P[:, 0] == 0.0 if P.shape[1] > 1 else np.zeros(P.shape[0], bool)
    for i in np.flatnonzero(lead0):
        out[i] = _scaled_monic(P[i])
    rows = np.flatnonzero(~lead0)
    width = P.shape[1]
    if width <= 1:
        for i in rows:
            out[i] = (np.ones(1), 1.0, 0)
        return out
    # roots at exactly zero: the trailing zeros of each row
    k0s = np.argmax(P[rows, ::-1] != 0.0, axis=1)
    for k0 in np.unique(k0s):
        sel = rows[k0s == k0]
        deg = width - int(k0) - 1
        if deg == 0:
            for i in sel:
                out[i] = (np.ones(1), 1.0, int(k0))
            continue
        q = P[sel, : deg + 1]
        # Python's float power, as the single-row path's scalar power (an array power with
        # exponent 1/2 is a square root, which rounds differently)
        scale = np.array([x ** (1.0 / deg) for x in np.abs(q[:, -1] / q[:, 0]).tolist()])
        scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
        qs = q * scale[:, None] ** -np.arange(deg + 1.0)
        qs = qs / qs[:, :1]
        for r, i in enumerate(sel):
            out[i] = (qs[r], float(scale[r]), int(k0))
    return out


#: polynomials of one length from which :func:`scaled_roots_many` prepares them as rows
_ROWS_AT_ONCE = 8


def scaled_roots_many(polys) -> list[np.ndarray]:
    """:func:`scaled_roots` of each polynomial of ``polys``.

    Polynomials of one length are scaled together, and the companion matrices of equal degree
    are solved in one stacked eigenvalue call — the LAPACK routine ``np.roots`` uses, on the
    same matrices, so the roots are the same, without a Python loop of thousands of
    ``np.roots`` calls over a dense plant sample.

    Parameters
    ----------
    polys : iterable of array_like
        Real polynomial coefficients, each highest power first; lengths may differ.

    Returns
    -------
    list of ndarray
        The complex roots of each polynomial, in the order of ``polys``.
    """
    polys = [np.asarray(p, dtype=float) for p in polys]
    prepared: list = [None] * len(polys)
    by_width: dict[int, list[int]] = {}
    for i, p in enumerate(polys):
        by_width.setdefault(p.size, []).append(i)
    for width, idx in by_width.items():
        if width == 0 or len(idx) < _ROWS_AT_ONCE:
            # a few polynomials: one by one costs less than forming the rows
            for i in idx:
                prepared[i] = _scaled_monic(polys[i])
            continue
        for i, prep in zip(idx, _scaled_monic_rows(np.array([polys[i] for i in idx])), strict=True):
            prepared[i] = prep
    out: list[np.ndarray] = [np.zeros(0, dtype=complex)] * len(prepared)
    by_degree: dict[int, list[int]] = {}
    for i, (q, _, k0) in enumerate(prepared):
        if q.size == 1 or q[-1] == 0:
            # a constant, or a scaled constant term that underflowed (np.roots trims it)
            roots = np.roots(q) if q.size > 1 else np.zeros(0)
            out[i] = np.concatenate([roots * prepared[i][1], np.zeros(k0, dtype=complex)])
        else:
            by_degree.setdefault(q.size - 1, []).append(i)
    for deg, idx in by_degree.items():
        A = np.zeros((len(idx), deg, deg))
        A[:, 1:, :-1] = np.eye(deg - 1)
        A[:, 0, :] = -np.array([prepared[i][0][1:] for i in idx])
        eig = np.linalg.eigvals(A)
        for i, ev in zip(idx, eig, strict=True):
            _, scale, k0 = prepared[i]
            out[i] = np.concatenate([ev * scale, np.zeros(k0, dtype=complex)])
    return out


def characteristic_many(models, cnum: np.ndarray, cden: np.ndarray) -> list[np.ndarray | None]:
    """:func:`characteristic` of every coefficient-only member of ``models`` (no ``ss``) whose
    loop with a continuous controller is well posed (None for the others: the caller takes
    them one by one), members with coefficient arrays of the same lengths computed together."""
    out: list[np.ndarray | None] = [None] * len(models)
    groups: dict[tuple[int, int], list[int]] = {}
    for i, m in enumerate(models):
        if m.ss is None:
            groups.setdefault((np.size(m.num), np.size(m.den)), []).append(i)
    cn, cd = _lead_trimmed(cnum), _lead_trimmed(cden)
    c_hf = _hf_gain(cnum, cden)
    for (a, b), idx in groups.items():
        if a == 0 or b == 0 or cn.size == 0 or cd.size == 0:
            continue
        num = np.array([models[i].num for i in idx], dtype=float).reshape(len(idx), a)
        den = np.array([models[i].den for i in idx], dtype=float).reshape(len(idx), b)
        bad = ((num[:, 0] == 0.0) & (a > 1)) | ((den[:, 0] == 0.0) & (b > 1))
        hf = num[:, 0] / den[:, 0] if a == b else np.zeros(len(idx))
        with np.errstate(all="ignore"):
            bad |= _ill_posed_gain(hf * c_hf)
            chars = polyadd_rows(
                polymul_rows(den, np.tile(cd, (len(idx), 1)), bad),
                polymul_rows(num, np.tile(cn, (len(idx), 1)), bad),
            )
        for r, i in enumerate(idx):
            if not bad[r]:
                out[i] = chars[r]
    return out


def closed_loop_poles(
    model: RationalModel, cnum: np.ndarray, cden: np.ndarray, *, dt: float | None = None
) -> np.ndarray:
    """Poles of the unity-feedback loop of ``model`` and the controller ``cnum/cden``.

    Continuous controllers give s-plane poles; discrete controllers (``dt``) give z-plane poles
    of the loop with the plant discretised by ZOH, or taken as it is when the model is itself
    discrete (``model.dt``, a plant given in z).  Models with a state-space realisation use
    the eigenvalues of the state-space loop (expanded coefficients of high-order, lightly damped
    models lose precision); others the roots of ``den_P·den_C + num_P·num_C``.

    Parameters
    ----------
    model : RationalModel
        One plant member (coefficients, state-space realisation, delay, sample time).
    cnum, cden : ndarray
        The controller's numerator and denominator coefficients, highest power first (in s,
        or in z when ``dt``).
    dt : float, optional
        The controller's sample time in seconds; None for a continuous controller.

    Returns
    -------
    ndarray
        Complex closed-loop poles (rad/s in s; dimensionless in z); a single infinite pole when
        the loop is ill posed (``1 + L(∞) = 0``).

    Raises
    ------
    InputError
        A plant in z with another sample time, a plant in z with a continuous controller, or a
        delay that is not a whole number of samples.
    """
    import control

    if dt is None and ill_posed(model, cnum, cden):
        # 1 + L(∞) = 0: the closed loop is improper, an infinite pole
        return np.array([complex(np.inf, 0.0)])
    if dt is not None and model.dt is not None:
        # a plant given in z: the discrete loop as it is, z^-k for its delay in samples
        if abs(model.dt - dt) > 1e-9 * dt:
            raise InputError(
                f"the plant is given in z with dt = {model.dt:g} s, the "
                f"controller has dt = {dt:g} s",
                key="controller.dt",
            )
        Pd = control.tf(model.num, model.den, dt)
        k = round(model.delay / dt)
        if k:
            Pd = Pd * control.tf([1], [1] + [0] * k, dt)
        cl = control.feedback(control.ss(Pd) * control.ss(control.tf(cnum, cden, dt)), 1)
        return np.linalg.eigvals(cl.A) if cl.nstates else np.zeros(0, dtype=complex)
    if dt is None and model.dt is not None:
        raise InputError(
            "a plant given in z needs a discrete controller of its sample time", key="controller.dt"
        )
    if dt is not None:
        P = model.ss if model.ss is not None else control.tf(model.num, model.den)
        Pd = control.sample_system(control.ss(P), dt, method="zoh")
        if model.delay:
            k = round(model.delay / dt)
            if abs(k * dt - model.delay) > 1e-9 * max(1.0, model.delay):
                raise InputError(
                    "a delay that is not a multiple of the controller's sample "
                    "time is not supported with a discrete controller",
                    key="plant",
                )
            Pd = Pd * control.tf([1], [1] + [0] * k, dt)
        cl = control.feedback(control.ss(Pd) * control.ss(control.tf(cnum, cden, dt)), 1)
        return np.linalg.eigvals(cl.A) if cl.nstates else np.zeros(0, dtype=complex)
    if model.ss is not None:
        cl = control.feedback(model.ss * control.ss(control.tf(cnum, cden)), 1)
        return np.linalg.eigvals(cl.A) if cl.nstates else np.zeros(0, dtype=complex)
    return scaled_roots(characteristic(model.num, model.den, cnum, cden))


def characteristic(num, den, cnum, cden) -> np.ndarray:
    """``den·cden + num·cnum``: the unity-feedback characteristic polynomial."""
    return np.polyadd(polymul(den, cden), polymul(num, cnum))


def _lead_trimmed(p) -> np.ndarray:
    """``np.trim_zeros(p, "f")`` (which costs more than the rest of a member's check)."""
    p = np.asarray(p, dtype=float)
    nz = np.flatnonzero(p)
    return p[nz[0] :] if nz.size else p[:0]


def _hf_gain(num: np.ndarray, den: np.ndarray) -> float:
    """lim_{s→∞} num(s)/den(s) of a proper rational function (0 if strictly proper)."""
    num, den = _lead_trimmed(num), _lead_trimmed(den)
    return float(num[0] / den[0]) if num.size == den.size and num.size else 0.0


def ill_posed(model: RationalModel, cnum: np.ndarray, cden: np.ndarray) -> bool:
    return bool(_ill_posed_gain(_hf_gain(model.num, model.den) * _hf_gain(cnum, cden)))


def _ill_posed_gain(l_inf):
    """Whether a loop of high-frequency gain ``l_inf`` (a number or an array) has
    ``1 + L(∞) = 0``: no proper closed loop."""
    return np.abs(1.0 + l_inf) < 1e-10 * np.maximum(1.0, np.abs(l_inf))


def poles_stable(poles: np.ndarray, *, dt: float | None = None, tol: float = 1e-9) -> bool:
    """All poles in the open left half-plane (or inside the unit circle when ``dt``).

    Parameters
    ----------
    poles : ndarray
        Complex poles (s-plane, or z-plane when ``dt``).
    dt : float, optional
        Sample time in seconds: test ``|z| < 1 - tol`` instead of ``Re s < 0``.
    tol : float
        Margin, relative to the largest pole's modulus in s (at least 1), absolute in z.

    Returns
    -------
    bool
        True for no poles; False for a non-finite pole.
    """
    if poles.size == 0:
        return True
    if not np.all(np.isfinite(poles)):
        return False
    if dt is not None:
        return bool(np.all(np.abs(poles) < 1 - tol))
    scale = max(1.0, float(np.max(np.abs(poles))))
    return bool(np.all(poles.real < -tol * scale))


def closed_loop_stable(
    model: RationalModel,
    cnum: np.ndarray,
    cden: np.ndarray,
    *,
    dt: float | None = None,
    tol: float = 1e-9,
) -> bool:
    """Whether the unity-feedback loop of ``model`` and ``cnum/cden`` is stable.

    Parameters
    ----------
    model : RationalModel
        One plant member.
    cnum, cden : ndarray
        The controller's coefficients, highest power first.
    dt : float, optional
        The controller's sample time in seconds (None: continuous).
    tol : float
        Stability margin of :func:`poles_stable`.

    Returns
    -------
    bool
        Whether every pole of :func:`closed_loop_poles` is stable.
    """
    return poles_stable(closed_loop_poles(model, cnum, cden, dt=dt), dt=dt, tol=tol)


def to_s_plane(roots: np.ndarray, dt: float | None) -> np.ndarray:
    """z-plane roots of a sampled system as s-plane roots, s = ln(z)/Ts."""
    if dt is None:
        return roots
    z = roots[np.abs(roots) > 0]
    return np.log(z.astype(complex)) / dt
