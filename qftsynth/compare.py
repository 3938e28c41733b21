"""Designs side by side on one problem: the same checker run for every design, plus add-ons.

For every design the *same* checker run (:func:`qftsynth.check.check_design`, same problem,
same grid and plant sample) gives the worst excess per specification, so a hand-shaped design
and a synthesised one are judged on the same bound set (docs/architecture.md#known-pitfalls).
This works for any problem.

Add-ons contribute more evidence for the problems they recognise (:class:`CompareAddon`): the
default one, :class:`qftsynth.gbt.compare.GbtSimulations`, simulates every design of a GBT
problem (``gbt_az…``/``gbt_el…``) on the telescope surrogate (step, track-joint torque, wind).

Conventions
-----------
Reference
    Percentage changes ``100·(value − ref)/|ref|`` (of the add-ons) are taken against the first
    design whose name contains ``"legacy"``, else the last design given
    (:func:`reference_design`).

The report (:func:`write_compare_report`) holds ``report.md``, a self-contained ``report.html``,
the add-ons' figures and ``compare.json`` (the ``--json`` object); it is written atomically
(:class:`qftsynth._io.OutputFolder`).  The command is :mod:`qftsynth.cli.compare`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from .check import Certificate, check_design, noise_to_command_peak
from .design import Design
from .errors import InputError
from .problem import Problem
from .progress import progress as terminal_progress
from .status import Status

__all__ = [
    "noise_to_command_peak",
    "CompareAddon",
    "CompareExtra",
    "CompareResult",
    "default_addons",
    "reference_design",
    "run_compare",
    "compare_json",
    "discretised",
    "excess_rows",
    "write_compare_report",
]


class CompareExtra(Protocol):
    """What an add-on adds to a comparison: JSON keys, a text table and report sections."""

    title: str

    def summary(self) -> str:
        """One line for the text output.

        Returns
        -------
        str
            The line.
        """

    def to_json(self) -> dict:
        """Keys merged into the ``compare --json`` object.

        Returns
        -------
        dict
            JSON-ready keys (they must not collide with the checker's).
        """

    def table_rows(self) -> tuple[list[str], list[list[str]]]:
        """Header and rows of the add-on's text table.

        Returns
        -------
        header : list of str
            Column titles.
        rows : list of list of str
            The table's cells.
        """

    def report_sections(self, folder: Path) -> list:
        """Report sections (:class:`qftsynth.viz.report.Report` blocks); figures go to folder.

        Parameters
        ----------
        folder : Path
            The report's folder, where figures are written.

        Returns
        -------
        list
            Report sections, ``(title, blocks)`` pairs.
        """


class CompareAddon(Protocol):
    """An extra comparison run for the problems it recognises."""

    def applies(self, problem: Problem) -> bool:
        """Whether the add-on has something to say about ``problem``.

        Parameters
        ----------
        problem : Problem
            The problem compared on.

        Returns
        -------
        bool
            Whether :meth:`run` should be called.
        """

    def run(
        self,
        problem: Problem,
        designs: Sequence[Design],
        names: Sequence[str],
        reference: str,
        *,
        seed: int = 0,
    ) -> CompareExtra:
        """Compare ``designs`` (display ``names``) against the ``reference`` name.

        Parameters
        ----------
        problem : Problem
            The problem compared on.
        designs : sequence of Design
            The designs, in the order of ``names``.
        names : sequence of str
            Their unique display names.
        reference : str
            The name of the reference design of the percentage changes.
        seed : int
            Seed of any random input (the same for every design).

        Returns
        -------
        CompareExtra
            What the add-on found.
        """


def default_addons() -> tuple[CompareAddon, ...]:
    """The add-ons :func:`run_compare` uses by default: those applications register
    (:mod:`qftsynth._plugins`, group ``qftsynth.compare_addons``; the telescope's surrogate
    simulations for GBT problems), each built with no argument.

    Returns
    -------
    tuple of CompareAddon
        One instance of each registered add-on class, in registration order.
    """
    from ._plugins import COMPARE_ADDONS, registered

    return tuple(cls() for cls in registered(COMPARE_ADDONS))


def reference_design(names: Sequence[str]) -> str:
    """The reference of the percentage changes: first name containing "legacy", else the last.

    Parameters
    ----------
    names : sequence of str
        The display names of the compared designs.

    Returns
    -------
    str
        The reference's name.

    Raises
    ------
    InputError
        No names.
    """
    if not names:
        raise InputError("no designs to compare", key="design")
    for n in names:
        if "legacy" in n.lower():
            return n
    return names[-1]


@dataclass(frozen=True, eq=False)
class CompareResult:
    """Everything ``compare`` computed.

    Attributes
    ----------
    problem : Problem
    designs : tuple of Design
    names : tuple of str
        Unique display names, in the order given.
    certificates : tuple of Certificate
        The checker's verdict per design (same problem, same check).
    reference : str
    seed : int
        Seed passed to the add-ons.
    extras : tuple of CompareExtra
        What the applicable add-ons found (e.g. the GBT simulations).
    effort_peaks : tuple of (float, float)
        :func:`noise_to_command_peak` per design (dB, rad/s).
    """

    problem: Problem
    designs: tuple[Design, ...]
    names: tuple[str, ...]
    certificates: tuple[Certificate, ...]
    reference: str
    seed: int
    extras: tuple = ()
    effort_peaks: tuple = ()


def _unique_names(designs: Sequence[Design]) -> tuple[str, ...]:
    out: list[str] = []
    for i, d in enumerate(designs):
        base = d.name or f"design{i + 1}"
        name, k = base, 2
        while name in out:
            name, k = f"{base}#{k}", k + 1
        out.append(name)
    return tuple(out)


def run_compare(
    problem: Problem,
    designs: Sequence[Design],
    *,
    seed: int = 0,
    addons: Sequence[CompareAddon] | None = None,
    progress: Callable[[float, str], None] | None = None,
) -> CompareResult:
    """Check every design against ``problem``; run the add-ons that apply to it.

    Parameters
    ----------
    problem : Problem
        Its specs are checked for every design.
    designs : sequence of Design
    seed : int
        Seed of the add-ons (the GBT wind noise: same wind for every design and elevation).
    addons : sequence of CompareAddon, optional
        Default :func:`default_addons`; ``()`` for the checker comparison only.
    progress : callable, optional
        Told ``progress(fraction, stage)`` through the checks (the workbench's progress bar);
        it only observes.

    Returns
    -------
    CompareResult
        Each design's certificate on ``problem``, its noise-to-command peak and the add-ons'
        findings.
    """
    designs = tuple(discretised(problem, d) for d in designs)
    names = _unique_names(designs)
    n = len(designs)
    if progress is None:
        certs = tuple(
            check_design(problem, d) for d in terminal_progress(designs, total=n, desc="check")
        )
    else:
        tell = progress

        def _part(i: int, name: str) -> Callable[[float, str], None]:
            # the checks share the bar's first 90 %, the add-ons and peaks the rest
            return lambda f, stage: tell(0.9 * (i + f) / n, f"check {name}: {stage}")

        certs = tuple(
            check_design(problem, d, progress=_part(i, name))
            for i, (d, name) in enumerate(zip(designs, names, strict=True))
        )
    ref = reference_design(names)
    addons = default_addons() if addons is None else tuple(addons)
    if progress is not None:
        progress(0.9, "add-ons and noise-to-command peaks")
    extras = tuple(
        a.run(problem, designs, names, ref, seed=seed) for a in addons if a.applies(problem)
    )
    peaks = tuple(noise_to_command_peak(problem, d) for d in designs)
    return CompareResult(problem, designs, names, certs, ref, int(seed), extras, peaks)


def discretised(problem: Problem, design: Design) -> Design:
    """A continuous design on a sampled-data problem, discretised by Tustin at its Ts.

    The classic route: design in continuous time, then discretise; the checker then judges
    it on the sampled loop like a design synthesised in discrete time.  The name gets
    ``" (Tustin)"``; designs already discrete, and every design of a continuous problem, are
    returned unchanged.

    Parameters
    ----------
    problem : Problem
        The problem the design is compared on (its ``[sampling] dt`` is the sample time).
    design : Design
        A continuous or discrete design.

    Returns
    -------
    Design
        The Tustin-discretised design (controller, prefilter and ESO law), or ``design`` itself.
    """
    smp = problem.sampling
    if smp is None or design.controller.is_discrete:
        return design
    from dataclasses import replace

    from .design import RationalFunction
    from .sampling import tustin

    def z(f):
        if f is None or f.is_discrete:
            return f
        return RationalFunction.from_arrays(*tustin(f.num, f.den, smp.dt), smp.dt)

    eso = design.eso
    if eso is not None:
        # the whole ESO law by Tustin, as the GBT servo does (Ranka 2016, §3.2.3)
        eso = replace(eso, feedforward=z(eso.feedforward))
    return replace(
        design,
        controller=z(design.controller),
        prefilter=z(design.prefilter),
        eso=eso,
        certificate=None,
        status=Status.UNCHECKED,
        name=f"{design.name or 'continuous'} (Tustin)",
    )


def _num(x: float):
    return float(x) if math.isfinite(x) else None


def compare_json(res: CompareResult) -> dict:
    """The ``--json`` object: checker verdicts per design and the add-ons' keys.

    Parameters
    ----------
    res : CompareResult
        What :func:`run_compare` computed.

    Returns
    -------
    dict
        JSON-ready: the problem, the reference, the seed, per design its kind, check status,
        stability and per-spec worst excess, and the add-ons' keys.
    """
    designs = []
    for i, (name, d, c) in enumerate(zip(res.names, res.designs, res.certificates, strict=True)):
        designs.append(
            {
                "name": name,
                "kind": "eso"
                if d.eso is not None
                else ("discrete" if d.controller.is_discrete else "continuous"),
                "check_status": c.status,
                "stable": c.stable,
                "unstable_plants": c.unstable_plants,
                "specs": [
                    {
                        "name": r.name,
                        "kind": r.kind,
                        "applicable": r.applicable,
                        "worst_excess_db": _num(r.worst_excess_db) if r.applicable else None,
                        "at_omega": _num(r.at_omega) if r.applicable else None,
                        "at_plant": r.at_plant,
                        "met": r.met,
                        **({"note": r.note} if r.note else {}),
                    }
                    for r in c.specs
                ],
                **(
                    {"prefilter_realisability": [r.to_json() for r in c.prefilter_realisability]}
                    if c.prefilter_realisability
                    else {}
                ),
                **(
                    {
                        "max_noise_to_command_db": _num(res.effort_peaks[i][0]),
                        "max_noise_to_command_at_omega": _num(res.effort_peaks[i][1]),
                    }
                    if i < len(res.effort_peaks)
                    else {}
                ),
            }
        )
    out = {
        "problem": res.problem.name,
        "reference": res.reference,
        "seed": res.seed,
        "designs": designs,
    }
    for extra in res.extras:
        out |= extra.to_json()
    return out


def excess_rows(res: CompareResult) -> tuple[list[str], list[list[str]]]:
    """Worst excess (dB) per spec (rows) and design (columns); ``n/a`` where not applicable.

    Parameters
    ----------
    res : CompareResult
        What :func:`run_compare` computed.

    Returns
    -------
    header : list of str
        ``spec``, the design names and ``winner``.
    rows : list of list of str
        One row per spec of the first certificate.
    """
    specs = [r.name for r in res.certificates[0].specs]
    header = ["spec"] + list(res.names) + ["winner"]
    rows = []
    for j, s in enumerate(specs):
        row = [s]
        for c in res.certificates:
            r = c.specs[j]
            if not r.applicable:
                row.append("n/a")
            else:
                row.append(
                    ("VIOLATED " if not r.met else "")
                    + f"{r.worst_excess_db:+.3f} @ {r.at_omega:.3g} rad/s"
                    + (f" ({r.note})" if r.note else "")
                )
        rows.append(
            row
            + [
                _winner(
                    {
                        n: c.specs[j].worst_excess_db
                        for n, c in zip(res.names, res.certificates, strict=True)
                        if c.specs[j].applicable
                    },
                    abs_tol=1e-3,
                )
            ]
        )
    if res.effort_peaks:
        rows.append(
            ["max |C_total·S| (noise → command, dB)"]
            + [f"{v:.2f} @ {w:.3g} rad/s" for v, w in res.effort_peaks]
            + [
                _winner(
                    {n: v for n, (v, _) in zip(res.names, res.effort_peaks, strict=True)},
                    abs_tol=0.01,
                )
            ]
        )
    # designs without a prefilter: tracking above is with F = 1; can a prefilter fix it?
    tracked = [r.name for c in res.certificates for r in c.prefilter_realisability]
    for name in dict.fromkeys(tracked):
        # an excess, as every other row: <= 0 dB is met (here: a prefilter exists)
        row = [f"{name}: a prefilter exists? (spread excess, <= 0 dB: yes)"]
        for c in res.certificates:
            real = next((x for x in c.prefilter_realisability if x.name == name), None)
            if real is None:
                row.append("has a prefilter")
            elif not math.isfinite(real.spread_excess_db):
                row.append(real.note or "n/a")
            else:
                row.append(
                    ("yes" if real.realisable else "NO") + f", {real.spread_excess_db:+.3f} dB"
                )
        rows.append(row)
    for row in rows[len(specs) + (1 if res.effort_peaks else 0) :]:
        row.append("")
    rows.append(
        ["closed loops stable"]
        + [("yes" if c.stable else f"UNSTABLE ({c.unstable_plants})") for c in res.certificates]
        + [""]
    )
    rows.append(
        ["checker verdict"]
        + [c.status.upper() for c in res.certificates]
        + [" = ".join(n for n, c in zip(res.names, res.certificates, strict=True) if c.passed)]
    )
    return header, rows


def _winner(values: dict[str, float], abs_tol: float) -> str:
    """The name(s) of the smallest finite value (ties within ``abs_tol`` joined by "=")."""
    ok = {k: v for k, v in values.items() if math.isfinite(v)}
    if not ok:
        return ""
    best = min(ok.values())
    return " = ".join(k for k, v in ok.items() if v <= best + abs_tol)


def write_compare_report(res: CompareResult, out: str | Path) -> Path:
    """Write report.md/report.html, the add-ons' figures and compare.json into ``out``.

    Parameters
    ----------
    res : CompareResult
        What :func:`run_compare` computed.
    out : str or Path
        The output folder, replaced atomically (complete or left as it was).

    Returns
    -------
    Path
        The output folder.
    """
    from ._io import OutputFolder, atomic_write_json
    from .viz.report import Report, render_report

    with OutputFolder(out) as tmp:
        atomic_write_json(tmp / "compare.json", compare_json(res))
        eh, er = excess_rows(res)
        sections = [
            (
                "Designs",
                [
                    (
                        "p",
                        f"Problem {res.problem.name}; designs: "
                        + ", ".join(res.names)
                        + f". Reference of the % changes: "
                        f"{res.reference}.",
                    )
                ],
            ),
            (
                "Checker: worst excess per spec",
                [
                    (
                        "p",
                        "Same problem, same dense check for every design; excess <= 0 dB means "
                        "met. "
                        + (
                            f"Sampled-data problem ({res.problem.sampling.describe()}): every "
                            "design is checked on the sampled loop; continuous designs were "
                            "discretised by Tustin first."
                            if res.problem.sampling is not None
                            else "Discrete designs are checked with the sampled-data "
                            "first-harmonic approximation (see the certificate notes)."
                        ),
                    ),
                    ("table", eh, er),
                ],
            ),
        ]
        for extra in res.extras:
            sections += extra.report_sections(tmp)
        render_report(Report(f"qftsynth compare: {res.problem.name}", tuple(sections)), tmp)
    return Path(out)
