"""The design set's stability oracle: closed-loop stability of rational plant lists, batched.

:class:`StabilityOracle` forms the characteristic polynomials of every model's loop with a
controller and decides stability from their roots (delays as Padé approximants);
:class:`MeasuredStability` is the oracle of a measured (FRD) design set, which has no
polynomials and decides by the checker's Nyquist test.  :func:`stability_models` and
:func:`loop_models` are the models an oracle is built on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..problem import Problem
from .companion import monic_relative_abscissa

__all__ = ["StabilityOracle", "MeasuredStability", "stability_models", "loop_models"]


class StabilityOracle:
    """Closed-loop stability of a fixed list of rational plants for any controller (batched).

    The characteristic polynomials ``den_P·den_C + num_P·num_C`` of all plants are formed at
    once and their roots computed as eigenvalues of stacked companion matrices.
    """

    def __init__(self, models: Sequence):
        models = [_rational_for_poles(m) for m in models]
        self.n = len(models)
        # plants found worst by earlier gain scans (least_worst): its first lower bounds
        self._hot: list[int] = []
        if not self.n:
            return
        dn = max(len(m.num) for m in models)
        dd = max(len(m.den) for m in models)
        size = max(dn, dd)
        self.num = np.zeros((self.n, size))
        self.den = np.zeros((self.n, size))
        for i, m in enumerate(models):
            self.num[i, size - len(m.num) :] = m.num
            self.den[i, size - len(m.den) :] = m.den

    def add(self, models: Sequence) -> StabilityOracle:
        """A new oracle with ``models`` appended."""
        from ..plants import RationalModel

        old = (
            [
                RationalModel(
                    np.trim_zeros(self.num[i], "f") if self.num[i].any() else np.zeros(1),
                    np.trim_zeros(self.den[i], "f"),
                )
                for i in range(self.n)
            ]
            if self.n
            else []
        )
        return StabilityOracle(old + list(models))

    def unstable(self, cnum: np.ndarray, cden: np.ndarray) -> np.ndarray:
        """Indices of the plants whose closed loop is not strictly stable."""
        if not self.n:
            return np.zeros(0, dtype=int)
        return np.flatnonzero(self.abscissa(cnum, cden) >= -1e-9)

    def abscissa(self, cnum: np.ndarray, cden: np.ndarray) -> np.ndarray:
        """Relative spectral abscissa of every plant's closed loop: ``max Re λ / max |λ|``.

        Negative (down to −1) exactly when the closed loop is strictly stable; scale-free, so
        plants and controllers of very different bandwidths compare on one footing (the
        stabilisation stage minimises the largest one, :mod:`.stabilize`).  A characteristic
        polynomial of degree 0 (no closed-loop poles) scores −1; an identically zero one
        (ill-posed loop) +1.
        """
        if not self.n:
            return np.full(0, -1.0)
        return _relative_abscissa(self._characteristic(cnum, cden))

    def abscissa_many(self, cnums: Sequence[np.ndarray], cdens: Sequence[np.ndarray]) -> np.ndarray:
        """:meth:`abscissa` of several controllers of one structure (equal coefficient
        lengths) at once, shape ``(controllers, plants)``: one stacked eigenvalue problem for
        a whole gain scan, with the values :meth:`abscissa` gives for each."""
        if not self.n:
            return np.full((len(cnums), 0), -1.0)
        char = np.vstack([self._characteristic(n, d) for n, d in zip(cnums, cdens, strict=True)])
        return _relative_abscissa(char).reshape(len(cnums), self.n)

    def least_worst(
        self, cnums: Sequence[np.ndarray], cdens: Sequence[np.ndarray], n_probe: int = 16
    ) -> tuple[int, float]:
        """``(k, a)``: the first controller of least worst-plant abscissa and that value —
        ``argmin`` and ``min`` of ``abscissa_many(...).max(axis=1)``, exactly.

        The max over plants is first taken over a few plants only (the ones that were worst
        before, else evenly spaced): a lower bound for each controller.  Controllers are then
        completed over the remaining plants in order of that bound, until no bound is below the
        best complete value.  A gain scan thereby solves a few hundred closed loops where the
        full table has thousands, and every value it returns is a complete one.
        """
        m = len(cnums)
        if not m:
            raise ValueError("least_worst needs at least one controller")
        if not self.n:
            return 0, -1.0
        n_probe = max(1, int(n_probe))
        probe = self._hot or list(
            np.unique(np.linspace(0, self.n - 1, min(n_probe, self.n)).round().astype(int))
        )
        hot = np.array(probe[:n_probe], dtype=int)
        rest = np.setdiff1d(np.arange(self.n), hot)
        chars = [self._characteristic(n, d) for n, d in zip(cnums, cdens, strict=True)]
        low = (
            _relative_abscissa(np.vstack([c[hot] for c in chars])).reshape(m, hot.size).max(axis=1)
        )
        best_k, best_a = -1, math.inf
        worst_plants = []
        for k in sorted(range(m), key=lambda i: (low[i], i)):
            if low[k] > best_a or (low[k] == best_a and k > best_k):
                break
            full = low[k]
            if rest.size:
                r = _relative_abscissa(chars[k][rest])
                j = int(np.argmax(r))
                if r[j] > full:
                    full = float(r[j])
                    worst_plants.append(int(rest[j]))
            if full < best_a or (full == best_a and k < best_k):
                best_k, best_a = k, float(full)
        # the plants found worst lead the next scan's bounds
        self._hot = list(dict.fromkeys(worst_plants + hot.tolist()))
        return best_k, best_a

    def _characteristic(self, cnum: np.ndarray, cden: np.ndarray) -> np.ndarray:
        return _batch_polyadd(_batch_polymul(self.den, cden), _batch_polymul(self.num, cnum))

    def __call__(self, cnum: np.ndarray, cden: np.ndarray) -> bool:
        return self.unstable(cnum, cden).size == 0


class MeasuredStability:
    """The stability oracle of a design set of measured (FRD) plants.

    Measured plants have no polynomials, so whatever needs them — the relative abscissa, the
    NLP's Routh conditions — sees the (empty) rational oracle ``rational``.  The verdict
    ``oracle(num, den)`` is the checker's own test of a measured loop: the Nyquist winding of
    every measured design plant's loop on the checked grid
    (:func:`~qftsynth.check.measured_loop_verdicts`), so that starts are taken, and the
    cone steps (which keep a stable loop stable) stay, inside the set the checker certifies;
    :func:`~qftsynth.synth.dsplit.measured_gain_intervals` finds that set along a gain.
    """

    def __init__(
        self,
        rational: StabilityOracle,
        P: np.ndarray,
        omega: np.ndarray,
        sensor: np.ndarray | None = None,
        measured: np.ndarray | None = None,
    ):
        self.rational = rational
        self.P_plant = P
        self.L_plant = P if sensor is None else P * sensor[None, :]
        self.omega = omega
        self.measured = measured

    def measured_unstable(self, cnum: np.ndarray, cden: np.ndarray) -> np.ndarray:
        """Indices of the measured design plants whose loop is not proved stable."""
        from ..check import measured_loop_verdicts

        s = 1j * self.omega
        with np.errstate(all="ignore"):
            C = np.polyval(cnum, s) / np.polyval(cden, s)
        if not np.all(np.isfinite(C)):
            return np.arange(self.P_plant.shape[0])
        bad, _ = measured_loop_verdicts(
            self.L_plant * C[None, :], self.P_plant, self.omega, cnum, cden, self.measured
        )
        return np.flatnonzero(bad)

    def __call__(self, cnum: np.ndarray, cden: np.ndarray) -> bool:
        return bool(self.rational(cnum, cden)) and not self.measured_unstable(cnum, cden).size

    def __getattr__(self, name: str):
        # everything polynomial is the rational oracle's (guarded: unpickling asks for
        # attributes before ``rational`` exists)
        if name.startswith("__") or "rational" not in self.__dict__:
            raise AttributeError(name)
        return getattr(self.__dict__["rational"], name)


def _relative_abscissa(char: np.ndarray) -> np.ndarray:
    """``max Re λ / max |λ|`` of the roots of every row of ``char`` (see
    :meth:`StabilityOracle.abscissa`)."""
    out = np.full(char.shape[0], -1.0)
    big = np.abs(char).max(axis=1, keepdims=True)
    out[big[:, 0] == 0] = 1.0
    # leading coefficient: the first one that is not negligible against the largest
    lead = np.argmax(np.abs(char) > 1e-14 * big, axis=1)
    # ... once s is rescaled so that the coefficients are balanced: against the raw largest
    # one, a high-gain controller (constant term ~1e17) makes an exact leading 1 look
    # negligible and drops real poles (those far out in the right half-plane among them)
    lead = np.minimum(lead, _balanced_lead(char))
    for k in np.unique(lead):
        rows = np.flatnonzero((lead == k) & (big[:, 0] > 0))
        c = char[rows, k:]
        deg = c.shape[1] - 1
        if deg <= 0 or not rows.size:
            continue
        scale = np.abs(c[:, -1] / c[:, 0]) ** (1.0 / deg)
        scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
        cs = c * scale[:, None] ** np.arange(deg + 1)[None, :]
        out[rows] = monic_relative_abscissa(cs / cs[:, :1])
    return out


PADE_ORDER = 6


def _rational_for_poles(model):
    """The model with a delay ``exp(-T s)`` replaced by its Padé approximant.

    Closed-loop poles of a delayed loop are not the roots of a polynomial; the approximant's
    are the ones the optimiser can steer.  It is a design-set device only: the checker decides
    stability of delayed loops by the Nyquist criterion on the exact delay.
    """
    delay = float(getattr(model, "delay", 0.0) or 0.0)
    if delay <= 0:
        return model
    import control

    from ..plants import RationalModel

    pn, pd = control.pade(delay, PADE_ORDER)
    return RationalModel(np.polymul(model.num, pn), np.polymul(model.den, pd))


def _balanced_lead(char: np.ndarray) -> np.ndarray:
    """Index of the leading coefficient of each row after the scaling ``s -> σ·s`` that makes
    its first and last non-zero coefficients equal (negligible: below 1e-14 of the largest)."""
    n = char.shape[1] - 1
    nz = np.abs(char) > 0
    first = np.argmax(nz, axis=1)
    last = n - np.argmax(nz[:, ::-1], axis=1)
    rows = np.arange(char.shape[0])
    deg = np.maximum(last - first, 1)
    with np.errstate(all="ignore"):
        log_sigma = (
            np.log(np.abs(char[rows, last]) + 1e-300) - np.log(np.abs(char[rows, first]) + 1e-300)
        ) / deg
        # coefficient k multiplies s^(n-k): after scaling it is c_k·σ^(n-k)
        logc = np.log(np.abs(char) + 1e-300) + log_sigma[:, None] * (n - np.arange(n + 1))[None, :]
    logc = np.where(nz, logc, -np.inf)
    big = logc.max(axis=1, keepdims=True)
    return np.argmax(logc > big + np.log(1e-14), axis=1)


def _batch_polymul(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    b = np.asarray(b, dtype=float)
    out = np.zeros((A.shape[0], A.shape[1] + b.size - 1))
    for j, bj in enumerate(b):
        out[:, j : j + A.shape[1]] += A * bj
    return out


def _batch_polyadd(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    n = max(A.shape[1], B.shape[1])
    out = np.zeros((A.shape[0], n))
    out[:, n - A.shape[1] :] += A
    out[:, n - B.shape[1] :] += B
    return out


def stability_models(plants) -> list:
    """The rational models whose closed loops the design set keeps stable: every member of
    a parametric or model-list set; the nominal of a disk set (its robust stability is the
    magnitude condition of :func:`disk_robustness_rows`)."""
    if plants.has_rational_members:
        return plants.rational_models()
    disk = plants.disk()
    if disk is not None and hasattr(disk[0], "num"):
        return [disk[0]]
    return []


def loop_models(problem: Problem, models: Sequence) -> list:
    """The plants the controller sees in its loop: ``P·H`` with a ``[sensor]``, else ``P``
    (closed-loop poles of the loop P·C·H are those of P·H under unity feedback)."""
    sensor = getattr(problem, "sensor", None)
    if sensor is None:
        return list(models)
    from ..plants import RationalModel

    hn, hd, hdelay = sensor.rational()
    return [
        RationalModel(np.polymul(m.num, hn), np.polymul(m.den, hd), m.delay + hdelay)
        for m in models
    ]
