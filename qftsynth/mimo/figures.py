"""Figures of a MIMO design: the bounded closed-loop maps element by element, and the loops of
a sequential design on their Nichols charts.

- :func:`sensitivity_elements`: an n×n grid of Bode magnitude panels of one map (S, T, SP or
  CS), panel (i, j) the element ``m_ij`` for the plants of the MIMO checker's sample (a
  subset, light lines), the nominal (black) and the bound of every spec on that element over
  its band (dashed); with a certificate, the checker's worst point of each element is marked.
- :func:`element_figures`: one such figure per map the problem's specs bound (S always).
- :func:`sequential_nichols`: each loop of a sequential design on its equivalent plants with
  its QFT bounds, by the SISO engine's :func:`qftsynth.viz.nichols`.
- :func:`write_mimo_figures`: all of them as PNGs (``mimo_S.png``, ``mimo_T.png``, …,
  ``nichols_loop1.png``, …).

The magnitudes are the MIMO checker's own evaluation
(:func:`qftsynth.mimo.check.plant_response`, :func:`~qftsynth.mimo.check.closed_loop_maps`)
on its plant sample (:func:`~qftsynth.mimo.check.plant_sample`) and the range of its grid
(:func:`~qftsynth.mimo.check.check_grid`), at a lower point density: a figure shows what the
certificate judged, not a second computation of it.  Figures are built on
:class:`matplotlib.figure.Figure` directly, never through pyplot, as in :mod:`qftsynth.viz`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from .check import check_grid, closed_loop_maps, plant_response, plant_sample
from .design import MimoDesign
from .problem import MAPS, MimoProblem

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .check import MimoCertificate
    from .sequential import SequentialResult

__all__ = [
    "MapResponses",
    "map_responses",
    "bounded_maps",
    "sensitivity_elements",
    "element_figures",
    "sequential_nichols",
    "write_mimo_figures",
    "MAX_PLANTS",
    "FIGURE_POINTS",
    "FIGURE_GLOBS",
]

MAX_PLANTS = 50
"""Plants drawn per panel: the nominal, the checker's worst plants, and an even spread of the
rest of its sample up to this many (more lines add ink, not information)."""
FIGURE_POINTS = 3000
"""Frequencies per ``[check]`` range of a figure at most (the checker's own density when it is
lower; the range, widened as the checker widens it, is the checker's): lightly damped modes
need them, a resonant peak drawn between grid points is drawn too low."""
MAP_NAMES = {
    "S": "sensitivity S = (I + P·C)⁻¹",
    "T": "complementary sensitivity T = P·C·S",
    "SP": "input disturbance to output S·P",
    "CS": "control sensitivity C·S",
    "FT": "reference to output T·F (tracking)",
}
_BOUND_COLORS = (
    "tab:red",
    "tab:blue",
    "tab:green",
    "tab:purple",
    "tab:orange",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
)


@dataclass(frozen=True)
class MapResponses:
    """The closed-loop maps of a design on a subset of the checker's plant sample.

    Attributes
    ----------
    omega : ndarray, shape (n_freq,)
        rad/s.
    labels : tuple of str
        The plants drawn, the nominal first (the checker's labels).
    indices : tuple of int
        Their indices in the checker's sample.
    maps : dict of str -> ndarray, shape (n_plants, n_freq, n, n)
        ``S``, ``T``, ``SP``, ``CS`` as :func:`~qftsynth.mimo.check.closed_loop_maps`.
    sample_size : int
        Plants in the checker's sample (``labels`` is a subset of them).
    """

    omega: np.ndarray
    labels: tuple[str, ...]
    indices: tuple[int, ...]
    maps: dict
    sample_size: int = 0


def _subset(count: int, keep: Sequence[int], limit: int) -> list[int]:
    """The nominal (index 0), the indices in ``keep``, and an even spread of the others, at
    most ``limit`` in all, in sample order."""
    chosen = {0} | {k for k in keep if 0 <= k < count}
    room = max(0, limit - len(chosen))
    rest = [k for k in range(count) if k not in chosen]
    if rest and room:
        picks = np.unique(np.linspace(0, len(rest) - 1, min(room, len(rest))).round())
        chosen |= {rest[int(p)] for p in picks}
    return sorted(chosen)


def map_responses(
    problem: MimoProblem,
    design: MimoDesign,
    *,
    certificate: MimoCertificate | None = None,
    max_plants: int = MAX_PLANTS,
    points: int | None = None,
    random: int | None = None,
    seed: int | None = None,
) -> MapResponses:
    """The four closed-loop maps on the checker's plant sample (a subset) and grid range.

    Parameters
    ----------
    problem : MimoProblem
    design : MimoDesign
    certificate : MimoCertificate, optional
        Its worst plants are drawn whatever the subset (they are where the verdict was made).
    max_plants : int
        Plants at most, but the nominal and the certificate's worst plants always.
    points : int, optional
        Grid points per ``[check]`` range (default ``[check] points``, at most
        :data:`FIGURE_POINTS`); the certificate's worst frequencies are added.
    random, seed : int, optional
        Override ``[check]`` as for :func:`~qftsynth.mimo.check.check_mimo`: pass the
        check's own, so that the sample (and the certificate's worst plants) is the one
        checked.

    Returns
    -------
    MapResponses

    Raises
    ------
    InputError
        A design without one channel per plant input.
    """
    if design.size != problem.size:
        raise InputError(
            f"{design.size} channels for a {problem.size}×{problem.size} plant; a "
            "diagonal controller has one channel per plant input",
            key="controller.diagonal",
        )
    labels, envs = plant_sample(problem, random=random, seed=seed)
    keep: list[int] = []
    if certificate is not None:
        by_label = {lab: k for k, lab in enumerate(labels)}
        keep = [by_label[r.at_plant] for r in certificate.specs if r.at_plant in by_label]
    idx = _subset(len(envs), keep, max(1, int(max_plants)))
    npts = min(problem.check.points, FIGURE_POINTS) if points is None else int(points)
    omega = check_grid(problem, design, envs, points=npts)
    if certificate is not None:
        # the checker's refined worst points lie between grid points: drawn, the marker sits
        # on its curve
        worst = [
            r.at_omega for r in certificate.specs if math.isfinite(r.at_omega) and r.at_omega > 0
        ]
        omega = np.unique(np.concatenate([omega, worst]))
    c = np.array([ch.frequency_response(omega) for ch in design.channels])
    chosen = [envs[k] for k in idx]
    with np.errstate(all="ignore"):
        maps = closed_loop_maps(
            plant_response(problem, chosen, omega), c, design.prefilter_response(omega)
        )
    return MapResponses(
        omega=omega,
        labels=tuple(labels[k] for k in idx),
        indices=tuple(idx),
        maps=maps,
        sample_size=len(envs),
    )


def bounded_maps(problem: MimoProblem) -> tuple[str, ...]:
    """The maps the specs bound, in the order S, T, SP, CS; S always (the loop's own
    picture, even when only other maps are bounded)."""
    used = {s.map for s in problem.specs} | {"S"}
    return tuple(m for m in MAPS if m in used)


def _db(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return 20.0 * np.log10(np.abs(x))


def sensitivity_elements(
    problem: MimoProblem,
    design: MimoDesign,
    *,
    map_name: str = "S",
    certificate: MimoCertificate | None = None,
    responses: MapResponses | None = None,
    max_plants: int = MAX_PLANTS,
    title: str = "",
) -> Figure:
    """Bode magnitude of every element of one closed-loop map, with the specs' bounds.

    Panel (i, j) of the n×n grid is ``|m_ij(jω)|`` in dB (``m`` = ``map_name``; S by
    default) for the plants of :func:`map_responses` (light grey), the nominal (black,
    ``gid="nominal"``), and, dashed over its band, the bound ``|W(jω)|`` of every spec on
    that element (``gid="bound"``).  With ``certificate``, the checker's worst point of each
    bounded element is marked (a red cross where the spec is violated, a green circle where
    met; ``gid="worst"``).

    Parameters
    ----------
    problem : MimoProblem
    design : MimoDesign
    map_name : {"S", "T", "SP", "CS"}
    certificate : MimoCertificate, optional
        Of this design on this problem (:func:`~qftsynth.mimo.check.check_mimo`).
    responses : MapResponses, optional
        Computed once for several maps (:func:`element_figures`); default computed here.
    max_plants : int
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        n² axes, ``fig.axes[i*n + j]`` the element (i, j).
    """
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    if map_name not in MAPS:
        raise ValueError(f"unknown map {map_name!r}; expected one of {', '.join(MAPS)}")
    r = (
        responses
        if responses is not None
        else map_responses(problem, design, certificate=certificate, max_plants=max_plants)
    )
    n = problem.size
    w = r.omega
    m = r.maps[map_name]
    specs = [s for s in problem.specs if s.map == map_name]
    colour = {s.name: _BOUND_COLORS[k % len(_BOUND_COLORS)] for k, s in enumerate(specs)}
    side = 3.6 if n <= 3 else max(2.2, 10.8 / n)
    fig = Figure(figsize=(side * n + 0.6, 0.78 * side * n + 1.4), layout="constrained")
    axes = fig.subplots(n, n, sharex=True, squeeze=False)
    handles: dict[str, Line2D] = {}
    for i in range(n):
        for j in range(n):
            ax = axes[i][j]
            mag = _db(m[:, :, i, j])
            others = mag[1:]
            if others.size:
                ax.semilogx(w, others.T, color="0.62", lw=0.6, gid="member")
            ax.semilogx(w, mag[0], color="k", lw=1.4, gid="nominal")
            curves = [mag[np.isfinite(mag)]]
            for s in specs:
                if (i, j) not in s.elements:
                    continue
                lo, hi = s.band
                band = (w >= lo) & (w <= hi)
                if not band.any():
                    continue
                with np.errstate(all="ignore"):
                    b = _db(s.bound.magnitude(w[band]))
                (line,) = ax.semilogx(w[band], b, "--", color=colour[s.name], lw=1.5, gid="bound")
                handles.setdefault(f"bound: {s.name}", line)
                curves.append(b[np.isfinite(b)])
                if s.lower is not None:
                    with np.errstate(all="ignore"):
                        lb = _db(s.lower.magnitude(w[band]))
                    ax.semilogx(w[band], lb, "--", color=colour[s.name], lw=1.5, gid="bound")
                    curves.append(lb[np.isfinite(lb)])
            if certificate is not None:
                for res in certificate.specs:
                    if (
                        res.map != map_name
                        or res.element != (i, j)
                        or not math.isfinite(res.at_omega)
                    ):
                        continue
                    spec = next((s for s in specs if s.name == res.name), None)
                    if spec is None or not math.isfinite(res.worst_excess_db):
                        continue
                    if spec.lower is not None and res.at_plant in r.labels:
                        # two-sided: the marker sits on the worst plant's own curve (which
                        # of the bounds it is nearest is not in the excess)
                        y = float(
                            mag[
                                r.labels.index(res.at_plant),
                                int(np.argmin(np.abs(w - res.at_omega))),
                            ]
                        )
                    else:
                        y = res.worst_excess_db + float(
                            _db(spec.bound.magnitude(np.array([res.at_omega])))[0]
                        )
                    style = ("x", "crimson") if not res.met else ("o", "forestgreen")
                    (pt,) = ax.semilogx(
                        [res.at_omega],
                        [y],
                        style[0],
                        color=style[1],
                        ms=7,
                        mew=2 if not res.met else 1,
                        mfc="none",
                        gid="worst",
                    )
                    handles.setdefault(
                        "checker's worst point, violated"
                        if not res.met
                        else "checker's worst point, met",
                        pt,
                    )
            _ylim(ax, curves)
            label = f"{map_name.lower()}{i + 1}{j + 1}"
            bounded = any((i, j) in s.elements for s in specs)
            ax.set_title(f"|{label}|" + ("" if bounded else "  (not bounded)"), fontsize=9)
            ax.grid(True, which="major", alpha=0.35)
            ax.grid(True, which="minor", alpha=0.1)
            ax.tick_params(labelsize=7)
            if i == n - 1:
                ax.set_xlabel("frequency (rad/s)", fontsize=8)
            if j == 0:
                ax.set_ylabel("magnitude (dB)", fontsize=8)
    legend = [
        Line2D(
            [],
            [],
            color="0.62",
            lw=0.6,
            label=f"other plants: {len(r.labels) - 1} of the checker's "
            f"{max(r.sample_size - 1, len(r.labels) - 1)}",
        ),
        Line2D([], [], color="k", lw=1.4, label=f"nominal ({r.labels[0]})"),
    ]
    for label, h in handles.items():
        proxy = Line2D(
            [],
            [],
            color=h.get_color(),
            ls=h.get_linestyle(),
            marker=h.get_marker(),
            mfc="none",
            label=label,
        )
        legend.append(proxy)
    fig.legend(handles=legend, loc="outside lower center", ncol=min(3, len(legend)), fontsize=7)
    fig.suptitle(
        title
        or f"{problem.name} / {design.name or 'design'}: {MAP_NAMES[map_name]}, element by element",
        fontsize=10,
    )
    return fig


def _ylim(ax, curves: list[np.ndarray]) -> None:
    """Keep a panel to the 140 dB below its highest point: a loop with integral action makes
    ``|s_ij|`` fall without limit at low frequency, which would flatten everything else."""
    # an element that is zero (no coupling) has no finite dB value to scale by
    parts = [c.ravel()[np.isfinite(c.ravel())] for c in curves]
    data = np.concatenate(parts) if parts else np.array([])
    if not data.size:
        return
    top = float(np.max(data))
    low = max(float(np.min(data)), top - 140.0)
    pad = max(3.0, 0.05 * (top - low))
    ax.set_ylim(low - pad, top + pad)


def element_figures(
    problem: MimoProblem,
    design: MimoDesign,
    *,
    certificate: MimoCertificate | None = None,
    max_plants: int = MAX_PLANTS,
    random: int | None = None,
    seed: int | None = None,
) -> dict[str, Figure]:
    """:func:`sensitivity_elements` of every map the specs bound (:func:`bounded_maps`), on
    one :func:`map_responses` (``random``, ``seed`` as there).

    Returns
    -------
    dict of str -> Figure
        Keyed by map (``"S"``, ``"T"``, ``"SP"``, ``"CS"``), S first.
    """
    r = map_responses(
        problem, design, certificate=certificate, max_plants=max_plants, random=random, seed=seed
    )
    return {
        m: sensitivity_elements(problem, design, map_name=m, certificate=certificate, responses=r)
        for m in bounded_maps(problem)
    }


def sequential_nichols(problem: MimoProblem, result: SequentialResult) -> list[Figure]:
    """The Nichols chart of each loop of a sequential design on its equivalent plants.

    Loop k's SISO problem (``result.loop_problems[k]``: the equivalent plants of loop k with
    the earlier loops closed, and the coupling turned into bounds,
    :mod:`qftsynth.mimo.sequential`) and the SISO engine's design of it
    (``result.loops[k].design``), drawn by :func:`qftsynth.viz.nichols`: its QFT bounds at
    the design frequencies and its nominal loop (the first design member's equivalent plant
    times the channel).  A channel designed again after a failed MIMO check is drawn on the
    problem of that redesign (as the last loop, every other channel fixed), the one its
    channel comes from.

    Parameters
    ----------
    problem : MimoProblem
    result : SequentialResult

    Returns
    -------
    list of Figure
        In design order; empty unless ``result.method == "sequential"``: a joint design has
        no loops, and a polished one's channels are not the loops' designs any more (their
        equivalent plants were formed with the channels before the polish).
    """
    from ..viz import nichols

    if result.method != "sequential" or len(result.loop_problems) != len(result.loops):
        return []
    figs = []
    for k, (channel, loop, siso) in enumerate(
        zip(result.order, result.loops, result.loop_problems, strict=True)
    ):
        figs.append(
            nichols(
                siso,
                loop.design,
                title=f"{problem.name}: loop {k + 1} (channel {channel + 1}) on "
                "its equivalent plants, with its QFT bounds",
            )
        )
    return figs


#: the figure files :func:`write_mimo_figures` may write (a reused folder's stale ones go)
FIGURE_GLOBS = ("mimo_*.png", "nichols_loop*.png")


def write_mimo_figures(
    folder: str | Path,
    problem: MimoProblem,
    design: MimoDesign,
    *,
    certificate: MimoCertificate | None = None,
    result: SequentialResult | None = None,
    random: int | None = None,
    seed: int | None = None,
) -> list[Path]:
    """Write ``mimo_<MAP>.png`` for every bounded map and, for a sequential ``result``,
    ``nichols_loop<k>.png`` per loop into ``folder``.

    Parameters
    ----------
    folder : path
        Created if missing.
    problem, design : MimoProblem, MimoDesign
    certificate : MimoCertificate, optional
        Marks the checker's worst points.
    result : SequentialResult, optional
        A synthesis result: its loops' Nichols charts (:func:`sequential_nichols`).
    random, seed : int, optional
        The check's overrides of ``[check]`` (:func:`map_responses`).

    Returns
    -------
    list of Path
        The files written, element figures first.
    """
    from .._io import save_figure

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    figs = element_figures(problem, design, certificate=certificate, random=random, seed=seed)
    for m, fig in figs.items():
        written.append(save_figure(fig, out / f"mimo_{m}.png"))
    if result is not None:
        for k, fig in enumerate(sequential_nichols(problem, result)):
            written.append(save_figure(fig, out / f"nichols_loop{k + 1}.png"))
    return [Path(p) for p in written]
