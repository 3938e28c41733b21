"""MIMO designs side by side on one MIMO problem: the same MIMO checker for every design.

``qftsynth compare PROBLEM DESIGN...`` with a ``qftsynth-mimo/1`` problem lands here
(:mod:`qftsynth.cli.compare`).  For every design the *same* check
(:func:`qftsynth.mimo.check.check_mimo`: same grid, same plant sample) gives the worst excess
per spec and element and the stability of the full MIMO loop, so a coupled design and a pair of
SISO designs closed together are judged on one bound set.  Beside it:

- each channel's high-frequency gain (:func:`channel_hf_gains_db`);
- the relative gain array of the plant set, from the checker's own plant evaluation
  (:func:`~qftsynth.mimo.check.plant_response`) and :func:`qftsynth.modeling.rga.rga`, per
  member at the problem's design frequencies (:func:`plant_rga`): how strongly the channels
  interact, the argument for (or against) designing them as SISO loops — the verdict on the
  coupled loop is the checker's;
- with ``--out``: ``compare.json``, ``report.md``/``report.html`` and one figure per bounded
  map (``compare_S.png``, …): per element, each design's envelope over the plants against the
  bounds (:func:`compare_figure`).

A design argument is a MIMO design file, or ``n`` SISO design files joined by commas
(``az.json,el.json``): one per channel in plant-input order, closed together as the diagonal
controller ``diag(C_1, …, C_n)`` (:func:`diagonal_from_siso`).  Add-ons registered under
:data:`qftsynth._plugins.MIMO_COMPARE_ADDONS` add evidence for the MIMO problems they
recognise (none is registered by the core).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from .check import MimoCertificate, check_mimo, plant_response, plant_sample
from .design import Channel, MimoDesign, load_mimo_design
from .problem import MimoProblem

__all__ = [
    "MimoCompareResult",
    "RgaPoint",
    "run_mimo_compare",
    "load_compare_design",
    "diagonal_from_siso",
    "channel_hf_gains_db",
    "plant_rga",
    "mimo_compare_json",
    "mimo_excess_rows",
    "rga_rows",
    "compare_figure",
    "write_mimo_compare_report",
]

RGA_FREQUENCIES = 7
"""Frequencies of the RGA table when the problem has no ``[frequencies] design``."""
FIGURE_PLANTS = 60
FIGURE_POINTS = 1500
_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


@dataclass(frozen=True)
class RgaPoint:
    """The RGA ``R = P ⊗ (P⁻¹)ᵀ`` of one plant member at one frequency ``s = jω``."""

    member: str
    omega: float
    matrix: np.ndarray
    diagonal_dominant: bool
    max_offdiagonal: float

    def to_json(self) -> dict:
        return {
            "member": self.member,
            "omega": self.omega,
            "abs": np.abs(self.matrix).tolist(),
            "re": np.real(self.matrix).tolist(),
            "im": np.imag(self.matrix).tolist(),
            "diagonal_dominant": self.diagonal_dominant,
            "max_offdiagonal": self.max_offdiagonal,
        }


@dataclass(frozen=True, eq=False)
class MimoCompareResult:
    """Everything a MIMO comparison computed.

    Attributes
    ----------
    problem : MimoProblem
    designs : tuple of MimoDesign
    names : tuple of str
        Unique display names, in the order given.
    certificates : tuple of MimoCertificate
        The MIMO checker's verdict per design (same problem, same check).
    hf_gains_db : tuple of tuple of float
        Per design, each channel's high-frequency gain (:func:`channel_hf_gains_db`).
    rga : tuple of RgaPoint
        The plant set's RGA (:func:`plant_rga`), the same for every design.
    extras : tuple
        What the applicable MIMO add-ons found.
    """

    problem: MimoProblem
    designs: tuple[MimoDesign, ...]
    names: tuple[str, ...]
    certificates: tuple[MimoCertificate, ...]
    hf_gains_db: tuple[tuple[float, ...], ...]
    rga: tuple[RgaPoint, ...]
    extras: tuple = field(default=())


# -- designs --------------------------------------------------------------------------------


def diagonal_from_siso(designs: Sequence, name: str = "") -> MimoDesign:
    """SISO designs (:class:`qftsynth.design.Design`), one per channel, as one diagonal design.

    Channel ``i`` is design ``i``'s whole feedback controller
    (:meth:`qftsynth.design.Design.c_total`: the controller itself, or an ESO design's
    ``C_total = H1'·(F_o·C_o + H2)``), in coefficient form.  A design with a prefilter or an
    ESO gives the channel prefilter ``f_i = C_r/C_total`` (``C_r`` the reference path, ``F``
    without an ESO), exact for a diagonal loop: ``S·P·diag(C_r) = T·diag(f)``; without either
    the channel's prefilter is 1.  The poles of ``C_r/C_total`` include the zeros of
    ``C_total``: where ``C_total`` has a zero in the right half-plane the channel prefilter is
    unstable and the MIMO checker fails the design, although the 2-DOF law
    ``u = C_r·r − C_total·y`` itself is stable (the bundled GBT designs have none).

    Raises
    ------
    InputError
        A discrete design (the MIMO checker is continuous), with the design's key.
    """
    from ..design import RationalFunction

    channels, prefilters = [], []
    any_prefilter = False
    for i, d in enumerate(designs):
        where = d.name or f"design {i + 1}"
        if d.controller.is_discrete:
            raise InputError(
                f"{where} is discrete (dt = {d.controller.dt:g}); the MIMO checker is "
                "continuous: give the continuous design",
                key="controller.dt",
            )
        ct = RationalFunction.from_control(d.c_total())
        channels.append(Channel(num=ct.num, den=ct.den))
        f = _siso_prefilter(d, ct)
        any_prefilter = any_prefilter or f is not None
        prefilters.append(f if f is not None else Channel(num=(1.0,), den=(1.0,)))
    names = [d.name or f"design{i + 1}" for i, d in enumerate(designs)]
    return MimoDesign(
        channels=tuple(channels),
        prefilter=tuple(prefilters) if any_prefilter else None,
        problem=designs[0].problem if designs else "",
        name=name or "+".join(names),
        description="SISO designs closed together as a diagonal controller: " + ", ".join(names),
    )


def _siso_prefilter(d, ct) -> Channel | None:
    """``C_r/C_total`` of a SISO design (``F`` without an ESO); None for ``F = 1``."""
    import control

    if d.eso is None:
        if d.prefilter is None:
            return None
        return Channel(num=tuple(d.prefilter.num), den=tuple(d.prefilter.den))
    from ..eso import ExtendedStateObserver, prefilter_path

    e = d.eso
    f = d.prefilter.to_control() if d.prefilter is not None else 1.0
    cr = prefilter_path(
        ExtendedStateObserver(order=e.order, b0=e.b0, omega0=e.omega0),
        d.controller.to_control(),
        e.feedforward.to_control(),
        f,
    )
    ratio = control.minreal(cr / ct.to_control(), verbose=False)
    num = np.atleast_1d(np.squeeze(np.asarray(ratio.num[0][0], float)))
    den = np.atleast_1d(np.squeeze(np.asarray(ratio.den[0][0], float)))
    return Channel(num=tuple(num / den[0]), den=tuple(den / den[0]))


def load_compare_design(arg: str, problem: MimoProblem) -> MimoDesign:
    """A design argument of ``qftsynth compare`` on a MIMO problem.

    ``arg`` is a MIMO design file (``qftsynth-mimo-design/1``) or ``n`` SISO design files
    (``qftsynth-design/1``) joined by commas, one per channel (:func:`diagonal_from_siso`).

    Raises
    ------
    InputError
        ``FILE: key: reason``: an unreadable or malformed file, a SISO design given alone
        for an n×n problem (n > 1), or the wrong number of channels.
    """
    from ..design import load_design, read_design_json

    parts = [p.strip() for p in arg.split(",")]
    if any(not p for p in parts):
        raise InputError(
            f"{arg!r}: an empty file name; SISO designs are joined by commas, "
            "one per channel (az.json,el.json)",
            key="design",
        )
    n = problem.size
    if len(parts) == 1:
        data = read_design_json(parts[0])
        fmt = data.get("format") if isinstance(data, dict) else None
        if isinstance(fmt, str) and fmt.startswith("qftsynth-mimo-design/"):
            design = load_mimo_design(parts[0])
            if design.size != n:
                raise InputError(
                    f"{design.size} channels for a {n}×{n} plant ({problem.name}); a "
                    "diagonal controller has one channel per plant input",
                    file=parts[0],
                    key="controller.diagonal",
                )
            return design
        if n > 1:
            raise InputError(
                f"a SISO design for the {n}×{n} problem {problem.name}: give a MIMO design, "
                f"or {n} SISO designs joined by commas, one per channel "
                f"({','.join(f'ch{i + 1}.json' for i in range(n))})",
                file=parts[0],
                key="format",
            )
    if len(parts) != n:
        raise InputError(
            f"{len(parts)} SISO designs for the {n}×{n} problem {problem.name}: one per "
            "channel, in plant-input order",
            key="design",
        )
    siso = [load_design(p) for p in parts]
    for p, d in zip(parts, siso, strict=True):
        if d.controller.is_discrete:
            raise InputError(
                f"discrete controller (dt = {d.controller.dt:g}); the MIMO checker is "
                "continuous: give the continuous design",
                file=p,
                key="controller.dt",
            )
    return diagonal_from_siso(siso)


def _unique(names: Sequence[str]) -> tuple[str, ...]:
    out: list[str] = []
    for i, base in enumerate(names):
        base = base or f"design{i + 1}"
        name, k = base, 2
        while name in out:
            name, k = f"{base}#{k}", k + 1
        out.append(name)
    return tuple(out)


def channel_hf_gains_db(design: MimoDesign) -> tuple[float, ...]:
    """Each channel's high-frequency gain in dB: ``20·log10|b_m/a_n|``, the ratio of the
    leading coefficients (the gain times ω^(relative degree) as ω → ∞), as the SISO engine
    reports it; ``-inf`` for a zero channel."""
    out = []
    for ch in design.channels:
        num = np.trim_zeros(np.asarray(ch.num, float), "f")
        den = np.trim_zeros(np.asarray(ch.den, float), "f")
        g = abs(num[0] / den[0]) if num.size else 0.0
        out.append(20.0 * math.log10(g) if g > 0 else -math.inf)
    return tuple(out)


# -- the RGA of the plant set ---------------------------------------------------------------


def rga_frequencies(problem: MimoProblem) -> np.ndarray:
    """The RGA's frequencies: ``[frequencies] design``, else :data:`RGA_FREQUENCIES`
    log-spaced points over the ``[check]`` range."""
    if problem.design_frequencies:
        return np.asarray(problem.design_frequencies, float)
    c = problem.check
    return np.logspace(math.log10(c.omega_min), math.log10(c.omega_max), RGA_FREQUENCIES)


def plant_rga(problem: MimoProblem, omega: Sequence[float] | None = None) -> tuple[RgaPoint, ...]:
    """RGA of every member of the plant set at ``s = jω`` (:func:`qftsynth.modeling.rga.rga`).

    The members are a model list's models, or a family's nominal and the vertices of its
    parameter box (the RGA's extremes over a box sit mostly at its corners; the checker's
    random members are not repeated here).  ``P(jω)`` is the checker's own element-wise
    evaluation.  A member whose ``P(jω)`` is singular is left out at that frequency.
    """
    from ..modeling.rga import rga

    w = rga_frequencies(problem) if omega is None else np.asarray(omega, float)
    labels, envs = plant_sample(problem, samples=2, random=0)
    P = plant_response(problem, envs, w)
    out = []
    for p, label in enumerate(labels):
        for f, wf in enumerate(w):
            try:
                r = rga(P[p, f], s=1j * wf)
            except InputError:
                continue
            out.append(
                RgaPoint(
                    label,
                    float(wf),
                    np.asarray(r.matrix),
                    r.diagonal_dominant,
                    r.max_offdiagonal,
                )
            )
    return tuple(out)


# -- the comparison -------------------------------------------------------------------------


def run_mimo_compare(
    problem: MimoProblem,
    designs: Sequence[MimoDesign],
    *,
    seed: int = 0,
    addons: Sequence | None = None,
    points: int | None = None,
    random: int | None = None,
) -> MimoCompareResult:
    """Check every design on ``problem`` with the same MIMO check; the plant set's RGA.

    Parameters
    ----------
    problem : MimoProblem
    designs : sequence of MimoDesign
        One channel per plant input each.
    seed : int
        Passed to the add-ons (the checker's plant sample is ``[check] seed``).
    addons : sequence, optional
        MIMO compare add-ons (``applies(problem)``, ``run(problem, designs, names, seed=)``);
        default those registered under :data:`qftsynth._plugins.MIMO_COMPARE_ADDONS`.
    points, random : int, optional
        Override ``[check] points`` / ``random`` for every design alike.
    """
    if not designs:
        raise InputError("no designs to compare", key="design")
    for d in designs:
        if d.size != problem.size:
            raise InputError(
                f"{d.name or 'a design'} has {d.size} channels for a "
                f"{problem.size}×{problem.size} plant",
                key="controller.diagonal",
            )
    names = _unique([d.name for d in designs])
    certs = tuple(check_mimo(problem, d, points=points, random=random) for d in designs)
    if addons is None:
        from .._plugins import MIMO_COMPARE_ADDONS, registered

        addons = tuple(cls() for cls in registered(MIMO_COMPARE_ADDONS))
    extras = tuple(
        a.run(problem, tuple(designs), names, seed=seed) for a in addons if a.applies(problem)
    )
    return MimoCompareResult(
        problem=problem,
        designs=tuple(designs),
        names=names,
        certificates=certs,
        hf_gains_db=tuple(channel_hf_gains_db(d) for d in designs),
        rga=plant_rga(problem),
        extras=extras,
    )


def _num(x: float):
    return float(x) if math.isfinite(x) else None


def mimo_compare_json(res: MimoCompareResult) -> dict:
    """The ``--json`` object: per design the MIMO certificate, the channels' HF gains and
    whether a prefilter is present; the plant set's RGA; the add-ons' keys."""
    designs = []
    for name, d, c, hf in zip(
        res.names, res.designs, res.certificates, res.hf_gains_db, strict=True
    ):
        designs.append(
            {
                "name": name,
                "kind": "mimo",
                "channels": d.size,
                "prefilter": d.prefilter is not None,
                "check_status": c.status,
                "stable": c.stability.stable,
                "unstable_plants": c.stability.unstable_plants,
                "worst_real_part": _num(c.stability.worst_real_part),
                "hf_gain_db": [_num(g) for g in hf],
                "specs": [r.to_json() for r in c.specs],
                "certificate": c.to_json(),
            }
        )
    out = {
        "problem": res.problem.name,
        "kind": "mimo",
        "size": res.problem.size,
        "designs": designs,
        "rga": [p.to_json() for p in res.rga],
        "rga_summary": [
            {
                "omega": w,
                "max_offdiagonal": max(p.max_offdiagonal for p in pts),
                "diagonal_min": min(float(np.abs(np.diag(p.matrix)).min()) for p in pts),
                "diagonal_max": max(float(np.abs(np.diag(p.matrix)).max()) for p in pts),
                "diagonal_dominant": all(p.diagonal_dominant for p in pts),
                "members": len(pts),
            }
            for w, pts in _rga_by_omega(res.rga)
        ],
    }
    for extra in res.extras:
        out |= extra.to_json()
    return out


def _rga_by_omega(points: Sequence[RgaPoint]) -> list[tuple[float, list[RgaPoint]]]:
    by: dict[float, list[RgaPoint]] = {}
    for p in points:
        by.setdefault(p.omega, []).append(p)
    return sorted(by.items())


def _winner(values: dict[str, float], abs_tol: float) -> str:
    ok = {k: v for k, v in values.items() if math.isfinite(v)}
    if not ok:
        return ""
    best = min(ok.values())
    return " = ".join(k for k, v in ok.items() if v <= best + abs_tol)


def mimo_excess_rows(res: MimoCompareResult) -> tuple[list[str], list[list[str]]]:
    """Worst excess (dB) per spec element (rows) and design (columns), the MIMO loop's
    stability, each channel's HF gain and the verdict."""
    header = ["spec", "element"] + list(res.names) + ["winner"]
    rows = []
    first = res.certificates[0].specs
    for k, r0 in enumerate(first):
        row = [r0.name, r0.label]
        vals = {}
        for name, c in zip(res.names, res.certificates, strict=True):
            r = c.specs[k]
            vals[name] = r.worst_excess_db
            at = f" @ {r.at_omega:.4g} rad/s" if math.isfinite(r.at_omega) else ""
            row.append(("VIOLATED " if not r.met else "") + f"{r.worst_excess_db:+.3f}{at}")
        rows.append(row + [_winner(vals, 1e-3)])
    rows.append(
        ["closed-loop stability (MIMO)", "-"]
        + [
            (
                f"stable, max Re {c.stability.worst_real_part:.4g}"
                if c.stability.stable
                else f"UNSTABLE ({c.stability.unstable_plants})"
            )
            for c in res.certificates
        ]
        + [""]
    )
    for i in range(res.problem.size):
        vals = {n: hf[i] for n, hf in zip(res.names, res.hf_gains_db, strict=True)}
        rows.append(
            [f"HF gain, channel {i + 1} (dB)", "-"]
            + [f"{v:.2f}" for v in vals.values()]
            + [_winner(vals, 0.01)]
        )
    rows.append(
        ["checker verdict", "-"]
        + [c.status.upper() for c in res.certificates]
        + [" = ".join(n for n, c in zip(res.names, res.certificates, strict=True) if c.passed)]
    )
    return header, rows


def rga_rows(res: MimoCompareResult) -> tuple[list[str], list[list[str]]]:
    """The RGA per frequency over the members: the diagonal's range, the largest
    off-diagonal magnitude and whether every member is diagonally dominant."""
    header = ["omega (rad/s)", "members", "|R_ii| min..max", "max |R_ij| (i≠j)", "dominant"]
    rows = []
    for w, pts in _rga_by_omega(res.rga):
        d = np.array([np.abs(np.diag(p.matrix)) for p in pts])
        rows.append(
            [
                f"{w:.4g}",
                str(len(pts)),
                f"{d.min():.6g}..{d.max():.6g}",
                f"{max(p.max_offdiagonal for p in pts):.4g}",
                "yes" if all(p.diagonal_dominant for p in pts) else "NO",
            ]
        )
    return header, rows


# -- figure ---------------------------------------------------------------------------------


def compare_figure(res: MimoCompareResult, map_name: str = "S"):
    """Per element of ``map_name``, every design's largest and smallest magnitude over the
    plants drawn (the nominal, the checker's worst plants and a spread of its sample, at most
    :data:`FIGURE_PLANTS`), with the specs' bounds dashed.

    The curves are the checker's own evaluation (:func:`qftsynth.mimo.figures.map_responses`);
    the figure shows what the certificates judged, it is not a second check.
    """
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from .figures import map_responses

    problem = res.problem
    n = problem.size
    fig = Figure(figsize=(3.4 * n + 1, 2.7 * n + 1), layout="constrained")
    axes = np.atleast_2d(fig.subplots(n, n, squeeze=False, sharex=True))
    specs = [s for s in problem.specs if s.map == map_name]
    handles = []
    span = (math.inf, 0.0)
    for k, (d, name, cert) in enumerate(zip(res.designs, res.names, res.certificates, strict=True)):
        color = _COLORS[k % len(_COLORS)]
        mr = map_responses(
            problem, d, certificate=cert, max_plants=FIGURE_PLANTS, points=FIGURE_POINTS
        )
        with np.errstate(divide="ignore", invalid="ignore"):
            mag = 20 * np.log10(np.abs(mr.maps[map_name]))
        for i in range(n):
            for j in range(n):
                ax = axes[i, j]
                ax.semilogx(mr.omega, mag[:, :, i, j].max(axis=0), color=color, lw=1.2)
                ax.semilogx(mr.omega, mag[:, :, i, j].min(axis=0), color=color, lw=0.5, ls=":")
        handles.append(
            Line2D([], [], color=color, lw=1.2, label=f"{name} ({cert.status}): max over plants")
        )
        span = (min(span[0], float(mr.omega[0])), max(span[1], float(mr.omega[-1])))
    # the bounds over every design's range (each design's grid reaches past its own dynamics)
    omega = np.geomspace(span[0], span[1], 1200)
    handles.append(Line2D([], [], color="0.3", lw=0.5, ls=":", label="min over plants"))
    for i in range(n):
        for j in range(n):
            ax = axes[i, j]
            bounded = False
            for s in specs:
                if (i, j) not in s.elements:
                    continue
                bounded = True
                m = (omega >= s.band[0]) & (omega <= s.band[1])
                with np.errstate(divide="ignore"):
                    b = 20 * np.log10(s.bound.magnitude(omega[m]))
                ax.semilogx(omega[m], b, color="k", ls="--", lw=1.0)
                if s.lower is not None:
                    with np.errstate(divide="ignore"):
                        lb = 20 * np.log10(s.lower.magnitude(omega[m]))
                    ax.semilogx(omega[m], lb, color="k", ls="--", lw=1.0)
            label = f"{map_name.lower()}{i + 1}{j + 1}"
            ax.set_title(f"|{label}|" + ("" if bounded else "  (not bounded)"), fontsize=9)
            ax.grid(True, which="major", alpha=0.35)
            ax.tick_params(labelsize=7)
            if i == n - 1:
                ax.set_xlabel("frequency (rad/s)", fontsize=8)
            if j == 0:
                ax.set_ylabel("magnitude (dB)", fontsize=8)
    handles.append(Line2D([], [], color="k", ls="--", lw=1.0, label="bound"))
    fig.legend(handles=handles, loc="outside lower center", ncol=min(3, len(handles)), fontsize=7)
    fig.suptitle(f"qftsynth compare {problem.name}: |{map_name}| element by element", fontsize=10)
    return fig


def write_mimo_compare_report(res: MimoCompareResult, out: str | Path) -> list[Path]:
    """Write ``compare.json``, ``report.md``/``report.html`` and ``compare_<map>.png`` (one per
    bounded map) into ``out``, atomically; return the figure paths."""
    from .._io import OutputFolder, atomic_write_json, save_figure
    from ..viz.report import Report, render_report
    from .figures import bounded_maps

    written = []
    with OutputFolder(out) as tmp:
        atomic_write_json(tmp / "compare.json", mimo_compare_json(res))
        figs = []
        for m in bounded_maps(res.problem):
            p = save_figure(compare_figure(res, m), tmp / f"compare_{m}.png")
            figs.append(("fig", p.name, f"|{m}| per element: each design against the bounds"))
            written.append(Path(out) / p.name)
        eh, er = mimo_excess_rows(res)
        rh, rr = rga_rows(res)
        sections = [
            (
                "Designs",
                [
                    (
                        "p",
                        f"MIMO problem {res.problem.name} ({res.problem.size}×"
                        f"{res.problem.size}); designs: " + ", ".join(res.names) + ".",
                    )
                ],
            ),
            (
                "MIMO checker: worst excess per spec element",
                [
                    (
                        "p",
                        "Same problem, same dense check and plant sample for every design "
                        "(qftsynth mimo check); excess <= 0 dB means met.",
                    ),
                    ("table", eh, er),
                    *figs,
                ],
            ),
            (
                "Relative gain array of the plant set",
                [
                    (
                        "p",
                        "R = P ⊗ (P⁻¹)ᵀ at s = jω for every member (a family: the nominal and "
                        "the vertices of its box), from the checker's plant evaluation.",
                    ),
                    ("table", rh, rr),
                ],
            ),
        ]
        for extra in res.extras:
            sections += extra.report_sections(tmp)
        render_report(Report(f"qftsynth compare: {res.problem.name}", tuple(sections)), tmp)
    return written
