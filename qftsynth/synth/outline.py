"""The outline of a template: which design plants bound the template at each frequency.

A QFT template is the set of plant responses ``P(jω)`` of a parametric family at one
frequency: a region of the complex plane (of the Nichols chart) swept by the parameter box.
Every spec of the design set is a bound on a Möbius map of ``P`` with the controller fixed
(``|T|``, ``|S|``, ``|P·S|``, ``|C·S|``, the general map ``(a + b·C)/(c + d·C)`` with
coefficients affine in ``P``, the margin regions, the tracking spread ``max|T| / min|T|``); a
Möbius map sends the template's boundary onto the boundary of its image, so the largest (and,
away from zeros, the smallest) modulus over the template is reached on its boundary — the
reason classical QFT computes bounds from the template's outline only (Horowitz and Sidi
1972; Borghesani, Chait and Yaniv 2003, ch. 2).

The design set's rows therefore need only the members on the template's outline at each
frequency; the interior members add rows the convex stage solves for nothing.  The outline of
a sampled template is found in the log-magnitude/phase plane (the Nichols chart, where the
templates of rational families have comparable extents in both directions) as a χ-shape
(Duckham et al. 2008): the Delaunay triangulation is eroded from its convex hull inwards by
removing the longest boundary edges while the shape stays regular, so that concave bends of
the template (the common "banana" of a gain-and-pole family) keep their members.

This is a selection of constraints, not a check: a member left out can only enlarge the
feasible set of one convex solve, the exchange adds every member the dense checker finds
violating (and those are always kept), and the certificate is unchanged.

References
----------
- Horowitz, I. M. and Sidi, M. (1972). Synthesis of feedback systems with large plant
  ignorance for prescribed time-domain tolerances. *Int. J. Control* 16(2), 287-309.
- Borghesani, C., Chait, Y. and Yaniv, O. (2003). *QFT Frequency Domain Control Design
  Toolbox, User's Guide*. Terasoft, ch. 2 (templates and bounds).
- Duckham, M., Kulik, L., Worboys, M. and Galton, A. (2008). Efficient generation of simple
  polygons for characterizing the shape of a set of points in the plane. *Pattern
  Recognition* 41(10), 3224-3236.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from scipy.spatial import Delaunay, QhullError

__all__ = ["template_outline", "outline_mask", "MIN_MEMBERS", "EROSION", "LAYERS"]

#: Templates with fewer members than this keep every member (the saving is nil and a handful
#: of points says little about a boundary).
MIN_MEMBERS = 24

#: Layers of Delaunay neighbours kept inside the outline: the largest value over the sampled
#: template lies on its true boundary, which runs between two outline members, and the member
#: nearest to it may be one layer in (on a 15 x 15 gain-and-pole template, |T|, |S| and
#: |P·S| over the outline alone fell short of the template's by up to 0.8 dB near the
#: critical point, by 0 with one layer).
LAYERS = 1

#: A boundary edge longer than this many times the median Delaunay edge is eroded: on a
#: parameter grid the interior edges are a grid step, while an edge across a concave bend
#: spans several.
EROSION = 2.5


def _nichols_points(P: np.ndarray) -> np.ndarray | None:
    """``(log|P|, arg P)`` of one template, each axis scaled to unit extent; None where the
    template is degenerate for an outline (a curve, a point, or a phase spread near 2π)."""
    if not np.all(np.isfinite(P)) or np.any(P == 0):
        return None
    ref = P[np.argmin(np.abs(np.log(np.abs(P)) - np.median(np.log(np.abs(P)))))]
    mag = np.log(np.abs(P))
    ph = np.angle(P / ref)
    span_m, span_p = np.ptp(mag), np.ptp(ph)
    if span_p > 1.5 * math.pi:
        return None
    scale = max(span_m, span_p)
    if scale <= 0 or min(span_m, span_p) <= 1e-6 * scale:
        return None
    return np.column_stack([mag / span_m, ph / span_p])


def template_outline(
    P: np.ndarray, *, erosion: float | None = None, layers: int | None = None
) -> np.ndarray:
    """Members on the outline of one template.

    Parameters
    ----------
    P : ndarray of complex, shape (n,)
        The responses of the family's design plants at one frequency.
    erosion : float, optional
        Boundary edges longer than ``erosion`` times the median Delaunay edge are eroded
        (default :data:`EROSION`).
    layers : int, optional
        Rings of Delaunay neighbours of the outline kept with it (default :data:`LAYERS`).

    Returns
    -------
    ndarray of bool, shape (n,)
        True for a member on the outline (every member of a template too small or degenerate
        for an outline).
    """
    erosion = EROSION if erosion is None else float(erosion)
    layers = LAYERS if layers is None else int(layers)
    P = np.asarray(P, dtype=complex)
    n = P.size
    keep_all = np.ones(n, dtype=bool)
    if n < MIN_MEMBERS:
        return keep_all
    pts = _nichols_points(P)
    if pts is None:
        return keep_all
    # members with the same response (a parameter that cancels, a product of gains) are one
    # point of the triangulation and share its fate
    key = np.round(pts, 9)
    uniq, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = np.asarray(inverse).reshape(-1)
    if uniq.shape[0] < MIN_MEMBERS:
        return keep_all
    try:
        tri = Delaunay(uniq)
    except (QhullError, ValueError):
        return keep_all
    on = _chi_shape(uniq, tri.simplices, erosion)
    ind, nb = tri.vertex_neighbor_vertices
    for _ in range(layers):
        ring = on.copy()
        for v in np.flatnonzero(on):
            ring[nb[ind[v] : ind[v + 1]]] = True
        on = ring
    for p, _, v in getattr(tri, "coplanar", np.zeros((0, 3), int)):
        on[p] = on[p] or on[v]
    return on[inverse]


def _chi_shape(pts: np.ndarray, simplices: np.ndarray, erosion: float) -> np.ndarray:
    """Boundary vertices of the χ-shape of a triangulation (Duckham et al. 2008, alg. 1)."""
    edge_tris: dict[tuple[int, int], list[int]] = {}
    for t, (a, b, c) in enumerate(simplices):
        for u, v in ((a, b), (b, c), (c, a)):
            edge_tris.setdefault((min(u, v), max(u, v)), []).append(t)
    lengths = {e: float(np.hypot(*(pts[e[0]] - pts[e[1]]))) for e in edge_tris}
    limit = erosion * float(np.median(list(lengths.values())))
    alive = np.ones(len(simplices), dtype=bool)
    boundary = np.zeros(pts.shape[0], dtype=bool)
    heap: list[tuple[float, tuple[int, int]]] = []
    for e, ts in edge_tris.items():
        if len(ts) == 1:
            boundary[list(e)] = True
            heapq.heappush(heap, (-lengths[e], e))
    while heap:
        neg, e = heapq.heappop(heap)
        if -neg <= limit:
            break
        ts = [t for t in edge_tris[e] if alive[t]]
        if len(ts) != 1:
            continue
        t = ts[0]
        third = int(next(v for v in simplices[t] if v not in e))
        if boundary[third]:
            # eroding here would pinch the shape into two (the χ-shape stays a simple polygon)
            continue
        alive[t] = False
        boundary[third] = True
        for u in e:
            f = (min(u, third), max(u, third))
            heapq.heappush(heap, (-lengths[f], f))
    return boundary


def outline_mask(
    P: np.ndarray, *, erosion: float | None = None, layers: int | None = None
) -> np.ndarray:
    """:func:`template_outline` of every frequency of ``P`` (n_plants, n_freq)."""
    P = np.asarray(P, dtype=complex)
    if P.ndim != 2 or P.shape[0] < MIN_MEMBERS:
        return np.ones(P.shape, dtype=bool)
    return np.column_stack(
        [template_outline(P[:, k], erosion=erosion, layers=layers) for k in range(P.shape[1])]
    )
