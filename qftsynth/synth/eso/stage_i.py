"""Stage (i) of the ESO synthesis: the ESO bandwidth ω0 (and b0) against (3.13).

The smallest ω0 of ``[eso] omega0`` for which the ESO sensitivity ``|1/(1 + P·H1'·H2)| ≤ W_t``
(3.13) holds for every plant on a dense, mode-refined grid of the spec's band: a 1-D scan on a
log grid, then bisection to the feasibility edge, with the design margin.  When ``b0`` is a
range, a few log-spaced b0 are scanned as well.  The candidates come out in increasing ω0;
the pipeline keeps the first that leads to a design (Ranka 2016, §3.1.3).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from ...errors import InputError, NotFoundError, NotFoundReport
from ...eso import ExtendedStateObserver
from ...problem import Problem
from ...specs import Spec
from ._common import ESO_MARGIN_DB, EsoDiagnosis, StageOutcome, spec_excess, worst_excess
from .grids import spec_band_grid

__all__ = ["omega0_candidates"]


def _eso_sensitivity_excess(
    P: np.ndarray, w: np.ndarray, eso: ExtendedStateObserver, specs: Sequence[Spec]
) -> tuple[float, float]:
    """Worst excess of the eso_sensitivity specs (3.13) over plants and the grid."""
    g1 = eso.one_plus_h1_response(w)
    es = g1 / (g1 + P * eso.h2_response(w))
    worst, at = -math.inf, math.nan
    for s in specs:
        m = s.in_band(w)
        e, a = worst_excess(spec_excess(s, es[:, m], w[m]), w[m])
        if e > worst:
            worst, at = e, a
    return worst, at


def omega0_candidates(
    problem: Problem, *, n_scan: int = 160, margin_db: float = ESO_MARGIN_DB
) -> tuple[list[tuple[float, float]], StageOutcome]:
    """Stage (i): ω0 (and b0) meeting the ESO sensitivity bound (3.13), in increasing ω0.

    Parameters
    ----------
    problem : Problem
        With an ``[eso]`` table.
    n_scan : int
        Log-spaced ω0 of the scan of ``[eso] omega0``.
    margin_db : float
        Design margin (dB) the candidates keep below the bound.

    Returns
    -------
    candidates : list of (omega0, b0)
        The smallest feasible ω0 (bisected to the feasibility edge, plus ``margin_db``) first,
        then the next feasible scan points (fallbacks when a later stage fails).
    outcome : StageOutcome
        For the first candidate; ``excess_db`` is the best (smallest) excess found when
        there is no feasible ω0.

    Raises
    ------
    InputError
        The problem has no ``[eso]`` table.
    NotFoundError
        No ω0 of the scanned range meets the eso_sensitivity specs (a scan, not a proof).
    """
    t0 = time.monotonic()
    e = problem.eso
    if e is None:
        raise InputError("stage (i) needs an [eso] table", key="eso")
    specs = [s for s in e.specs if s.kind == "eso_sensitivity"]
    b0s = [e.b0[0]] if e.b0[0] == e.b0[1] else list(np.geomspace(e.b0[0], e.b0[1], 5))
    w_lo, w_hi = e.omega0
    if w_lo == w_hi:
        return [(w_lo, b) for b in b0s], StageOutcome(
            {"omega0": w_lo}, math.nan, math.nan, time.monotonic() - t0
        )
    if not specs:
        return [(w_lo, b) for b in b0s], StageOutcome(
            {"omega0": w_lo}, math.nan, math.nan, time.monotonic() - t0
        )
    w = np.unique(np.concatenate([spec_band_grid(problem, s) for s in specs]))
    P = problem.plant.response(w)
    scan = np.geomspace(w_lo, w_hi, n_scan)

    def excess(w0: float, b0: float) -> tuple[float, float]:
        return _eso_sensitivity_excess(P, w, ExtendedStateObserver(e.order, b0, w0), specs)

    best = (math.inf, math.nan, math.nan)
    cands: list[tuple[float, float, float, float]] = []
    for b0 in b0s:
        prev_bad = None
        for w0 in scan:
            ex, at = excess(w0, b0)
            if ex < best[0]:
                best = (ex, at, w0)
            if ex <= -margin_db:
                edge = w0
                if prev_bad is not None:
                    lo, hi = prev_bad, w0
                    for _ in range(30):  # bisection to the feasibility edge
                        mid = math.sqrt(lo * hi)
                        if excess(mid, b0)[0] <= -margin_db:
                            hi = mid
                        else:
                            lo = mid
                    edge = hi
                cands.append((edge, b0, *excess(edge, b0)))
                prev_bad = None
            else:
                prev_bad = w0
    if not cands:
        # a scan of the range, not a proof: the verdict is "not found"
        diag = EsoDiagnosis(
            "i (omega0)",
            specs[0].name or "eso_sensitivity",
            best[1],
            best[0],
            f"best omega0 = {best[2]:.4g} rad/s",
            {"omega0": best[2]},
        )
        raise NotFoundError(
            "stage (i): no ESO bandwidth of the scanned omega0 range meets the ESO "
            f"sensitivity bound ({diag})",
            reason="no omega0 of the scan meets the ESO sensitivity bound",
            tried=[f"{n_scan}-point log scan of omega0 with bisection at every feasibility edge"],
            diagnosis=diag,
            report=NotFoundReport(
                stopped_by="the scan", attempts=1, rounds=0, checks=0, elapsed_s=0.0
            ),
        )
    cands.sort()
    # keep the bisected edges and a sparse set of later scan points as fallbacks
    out: list[tuple[float, float]] = []
    for c in cands:
        if not out or c[0] > out[-1][0] * 1.08 or c[1] != out[-1][1]:
            out.append((c[0], c[1]))
    first = cands[0]
    return out, StageOutcome(
        {"omega0": first[0], "b0": first[1]},
        first[2],
        first[3],
        time.monotonic() - t0,
        specs[0].name or "eso_sensitivity",
    )
