"""Stage (ii) of the ESO synthesis: the feed-forward F_o against model matching (3.15).

A minimax NLP ``min t s.t. excess(plant, ω) ≤ t`` over the log-scaled F_o parameters (SLSQP,
multi-start from the problem's ``initial``, the range centre and seeded random points).  The
design centres ``|P_e·F_o|`` in the band; the spread form (3.16) is unaffected by F_o
(Ranka 2016, §3.1.3).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ...errors import InputError
from ...eso import ExtendedStateObserver
from ...problem import Problem
from .._deadline import Deadline
from ._common import ESO_MARGIN_DB, StageOutcome, multistart, scaled_starts, spec_excess
from .grids import spec_band_grid

__all__ = ["fit_feedforward"]


def fit_feedforward(
    problem: Problem,
    omega0: float,
    b0: float,
    *,
    seed: int = 0,
    margin_db: float = ESO_MARGIN_DB,
    deadline: Deadline | float | None = None,
    w: np.ndarray | None = None,
) -> StageOutcome:
    """Stage (ii): F_o parameters minimising the worst model-matching excess (3.15).

    Parameters
    ----------
    problem : Problem
        With an ``[eso]`` table and its ``feedforward`` structure.
    omega0, b0 : float
        The ESO of stage (i).
    seed : int
        Seed of the random starts.
    margin_db : float
        Accepted for symmetry with the other stages; the caller compares the returned
        excess with its margin.
    deadline : Deadline or float, optional
        When the SLSQP runs stop (a :func:`time.monotonic` value; None for none).
    w : ndarray, optional
        The grid (default: the model-matching bands' grids).

    Returns
    -------
    StageOutcome
        ``values`` are F_o's parameters, ``excess_db`` the worst model-matching excess; it is
        ≤ −margin when the stage succeeded.
    """
    t0 = time.monotonic()
    e = problem.eso
    if e is None:
        raise InputError("stage (ii) needs an [eso] table", key="eso")
    st = e.feedforward
    specs = [s for s in e.specs if s.kind == "model_matching"]
    eso = ExtendedStateObserver(e.order, b0, omega0)
    if w is None:
        w = (
            np.unique(np.concatenate([spec_band_grid(problem, s) for s in specs]))
            if specs
            else np.array(problem.design_frequencies)
        )
    P = problem.plant.response(w)
    Pe = P / (eso.one_plus_h1_response(w) + P * eso.h2_response(w))  # (3.9)
    masks = [s.in_band(w) for s in specs]

    def excesses(z: np.ndarray) -> np.ndarray:
        fo = st.frequency_response(w, st.from_scaled(z))
        q = Pe * fo[None, :]
        return np.concatenate(
            [spec_excess(s, q[:, m], w[m]).ravel() for s, m in zip(specs, masks, strict=True)]
        )

    def worst(ex: np.ndarray) -> tuple[float, float]:
        """The worst excess and its frequency (for the diagnosis)."""
        if ex.size == 0:
            return -math.inf, math.nan
        wk = np.concatenate(
            [
                np.broadcast_to(w[m], spec_excess(s, Pe[:, m], w[m]).shape).ravel()
                for s, m in zip(specs, masks, strict=True)
            ]
        )
        k = int(np.argmax(ex))
        return float(ex[k]), float(wk[k])

    if not specs:
        vals = st.from_scaled(st.to_scaled(st.representative()))
        return StageOutcome(vals, -math.inf, math.nan, time.monotonic() - t0)
    if not st.free_parameters:
        vals = st.from_scaled(st.to_scaled(st.representative()))
        return StageOutcome(
            vals,
            *worst(excesses(st.to_scaled(vals))),
            time.monotonic() - t0,
            specs[0].name or "model_matching",
        )
    lo, hi = st.scaled_bounds()
    # minimax in (z, t): min t s.t. t − excess ≥ 0
    fun = lambda x: x[-1]  # noqa: E731
    cons = lambda x: x[-1] - excesses(x[:-1])  # noqa: E731
    x0s = [np.r_[x, np.max(excesses(x))] for x in scaled_starts(st, seed, 4, [st.initial])]
    lo_t, hi_t = np.r_[lo, -60.0], np.r_[hi, 60.0]
    xs = multistart(fun, cons, x0s, lo_t, hi_t, deadline=deadline)
    xs += [x for x in x0s]
    best = min(xs, key=lambda x: float(np.max(excesses(x[:-1]))))
    vals = st.from_scaled(best[:-1])
    return StageOutcome(
        vals, *worst(excesses(best[:-1])), time.monotonic() - t0, specs[0].name or "model_matching"
    )
