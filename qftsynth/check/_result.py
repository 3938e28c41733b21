"""What the checker reports: the result of each spec, the prefilter realisability of tracking
bounds and the :class:`Certificate`, with their JSON forms (``to_json``/``from_json``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..status import CheckStatus

MET_TOL_DB = 1e-6  # excess below this counts as met (float round-off)


@dataclass(frozen=True)
class SpecResult:
    """Worst case of one specification over the checked plants and frequencies.

    Parameters
    ----------
    kind : str
        The spec's kind (``stability``, ``tracking``, ...).
    name : str
        The spec's label.
    worst_excess_db : float
        The largest excess over the bound in dB (``<= 0`` met, up to a round-off tolerance).
    at_omega : float
        Where it is reached, rad/s (NaN for time-domain specs).
    at_plant : str
        The plant member reaching it (its parameter values or its name).
    at_plant_index : int
        Its index into the checked sample (−1 when read from a file).
    applicable : bool
        False when the spec does not apply to the design (e.g. an ESO spec of a plain design).
    note : str
        Why not applicable, or a remark on the result.
    value, excess, unit, at_time
        See the attributes below.
    """

    kind: str
    name: str
    worst_excess_db: float
    at_omega: float
    at_plant: str
    at_plant_index: int
    applicable: bool = True
    note: str = ""
    value: float = math.nan
    """Margin and crossover specs: the achieved margin of the worst plant in ``unit`` (the gain
    margin in dB, the phase margin in degrees, the crossover in rad/s); NaN otherwise."""
    excess: float = math.nan
    """Margin and crossover specs: the signed excess in ``unit`` (required − achieved for the
    margins and for ``ω_c ≥ min``, achieved − required for ``ω_c ≤ max``; ``<= 0`` met).  The
    dB figure ``worst_excess_db`` is ``20·log10(required/achieved)`` (the ratio of the two
    crossover frequencies for ``max``), equal to ``excess`` for the gain margin."""
    unit: str = ""
    """``"dB"``, ``"deg"`` or ``"rad/s"`` for margin and crossover specs, else ``""``."""
    at_time: float = math.nan
    """Time-domain specs (``disturbance_step``): the time (s) of the worst member's peak
    (``inf``: its final value); NaN otherwise (``at_omega`` is NaN for them)."""

    @property
    def met(self) -> bool:
        return (not self.applicable) or self.worst_excess_db <= MET_TOL_DB

    def to_json(self) -> dict:
        # the margin keys appear only for margin specs: other certificates keep their bytes
        """The spec's entry of a certificate's JSON (margin and time keys only where they apply).

        Returns
        -------
        dict
            JSON-ready; non-finite numbers become None.
        """
        margin = (
            {"value": _finite(self.value), "excess": _finite(self.excess), "unit": self.unit}
            if self.unit
            else {}
        )
        return {
            "kind": self.kind,
            "name": self.name,
            "worst_excess_db": _finite(self.worst_excess_db),
            "at_omega": _finite(self.at_omega),
            "at_plant": self.at_plant,
            "met": self.met,
            "applicable": self.applicable,
            **({"note": self.note} if self.note else {}),
            **margin,
            **({"at_time": _finite(self.at_time)} if not math.isnan(self.at_time) else {}),
        }

    @classmethod
    def from_json(cls, data: dict) -> SpecResult:
        """The inverse of :meth:`to_json`: ``SpecResult.from_json(r.to_json()).to_json() ==
        r.to_json()``.  The plant's index into the checked sample is not in the JSON (its
        name is): it comes back as −1.

        Parameters
        ----------
        data : dict
            One entry of a certificate's ``specs``.

        Returns
        -------
        SpecResult
            The result, ``at_plant_index`` −1.

        Raises
        ------
        ValueError
            ``met`` disagrees with the worst excess.
        """
        r = cls(
            kind=str(data["kind"]),
            name=str(data["name"]),
            worst_excess_db=_number(data["worst_excess_db"]),
            at_omega=_number(data["at_omega"]),
            at_plant=str(data["at_plant"]),
            at_plant_index=-1,
            applicable=bool(data["applicable"]),
            note=str(data.get("note", "")),
            value=_number(data.get("value")),
            excess=_number(data.get("excess")),
            unit=str(data.get("unit", "")),
            at_time=_number(data.get("at_time")),
        )
        if "met" in data and bool(data["met"]) != r.met:
            # the verdict is derived from the excess: a file where they disagree was edited
            raise ValueError(
                f"spec {r.name!r}: 'met' is {data['met']} but the worst excess "
                f"{r.worst_excess_db:g} dB says {r.met}"
            )
        return r


@dataclass(frozen=True)
class RealisabilityResult:
    """Can *some* prefilter F bring a controller-only design's tracking inside its bounds?

    A two-degree-of-freedom tracking spec ``T_L <= |F·T| <= T_U`` constrains the controller
    only through the spread of ``|T|`` over the plant family: a prefilter of magnitude
    ``|F(jω)|`` multiplies every member alike, so it exists at ω exactly when

        max_P |T(jω)| / min_P |T(jω)|  <=  |T_U(jω)| / |T_L(jω)|,

    the QFT tracking condition from which the controller's tracking bounds are computed
    (Horowitz 1963; the ratio form (3.16) of Ranka 2016 for the ESO's model matching).  The
    ideal magnitude ``|F| = sqrt(|T_U|·|T_L| / (max|T|·min|T|))`` centres the band and leaves
    the same margin on both bounds: half the spread slack.  A rational F of limited order
    approaches that margin, it need not reach it.

    Attributes
    ----------
    name : str
        The tracking spec's label.
    spread_excess_db : float
        Worst over the band of ``20·log10(max|T|/min|T|) − 20·log10(|T_U|/|T_L|)``; ``<= 0``
        means a prefilter exists.  ``-inf`` for a one-sided bound (a gain meets it).
    at_omega : float
        Where the spread excess is worst (rad/s).
    best_margin_db : float
        Margin on both tracking bounds with the ideal ``|F(jω)|``: ``-spread_excess_db/2``
        (negative: the bounds are exceeded by that much even with the best prefilter).
    note : str
    """

    name: str
    spread_excess_db: float
    at_omega: float
    best_margin_db: float
    note: str = ""

    @property
    def realisable(self) -> bool:
        return self.spread_excess_db <= MET_TOL_DB

    def to_json(self) -> dict:
        """The entry of a certificate's ``prefilter_realisability`` list.

        Returns
        -------
        dict
            JSON-ready, with the derived ``realisable`` flag.
        """
        return {
            "name": self.name,
            "spread_excess_db": _finite(self.spread_excess_db),
            "at_omega": _finite(self.at_omega),
            "best_margin_db": _finite(self.best_margin_db),
            "realisable": self.realisable,
            **({"note": self.note} if self.note else {}),
        }

    @classmethod
    def from_json(cls, data: dict) -> RealisabilityResult:
        """The inverse of :meth:`to_json`.

        Parameters
        ----------
        data : dict
            One entry of a certificate's ``prefilter_realisability``.

        Returns
        -------
        RealisabilityResult
            The result.
        """
        return cls(
            name=str(data["name"]),
            spread_excess_db=_number(data["spread_excess_db"]),
            at_omega=_number(data["at_omega"]),
            best_margin_db=_number(data["best_margin_db"]),
            note=str(data.get("note", "")),
        )


@dataclass(frozen=True)
class Certificate:
    """What the checker found: per-spec worst excess and the stability verdict.

    ``status`` is :data:`~qftsynth.PASS` or :data:`~qftsynth.FAIL` (strings ``"pass"``,
    ``"fail"``).

    Parameters
    ----------
    status : CheckStatus
        ``pass`` when every applicable spec is met and every checked member is stable.
    stable : bool
        Whether every checked closed loop is stable.
    unstable_plants : int
        How many checked members are not.
    plants_checked : int
        Members of the checker's sample.
    frequencies_checked : int
        Points of the frequency grid (log grid, band ends, tails and refinements).
    specs : tuple of SpecResult
        One result per spec of the problem, in its order.
    unstable_examples : tuple of str
        Some unstable members, by name.
    stability_method : str
        How stability was decided (``closed-loop poles``, a Nyquist count, ...).
    omega_range : tuple of float
        The lowest and highest frequency checked, rad/s.
    seed : int
        Seed of the checker's random members.
    notes : tuple of str
        What the check adds to the verdict (e.g. the range checked for specs without a band).
    prefilter_realisability, stability_caveat
        See the attributes below.
    curves : dict
        Per spec label, the worst excess over the grid (for figures); not compared, not in the
        JSON.
    """

    status: CheckStatus
    stable: bool
    unstable_plants: int
    plants_checked: int
    frequencies_checked: int
    specs: tuple[SpecResult, ...]
    unstable_examples: tuple[str, ...] = ()
    stability_method: str = ""
    omega_range: tuple[float, float] = (0.0, 0.0)
    seed: int = 0
    notes: tuple[str, ...] = ()
    prefilter_realisability: tuple[RealisabilityResult, ...] = ()
    """For a design without a prefilter checked against tracking bounds: whether a prefilter
    exists (:class:`RealisabilityResult`).  Informational; ``status`` is that of the design as
    given, tracking evaluated with F = 1."""
    stability_caveat: str = ""
    """What the stability verdict does *not* prove, '' when it is a proof (poles, a complete
    Nyquist count).  Measured (FRD) plants always carry one
    (:func:`measured_stability_caveat`): their data stop at finite frequencies.  It is part of
    the verdict (:attr:`verdict`), in the JSON (``stability_proved: false``) and the CLI."""
    curves: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def passed(self) -> bool:
        return self.status == CheckStatus.PASS

    @property
    def verdict(self) -> str:
        """``PASS`` / ``FAIL``, followed by the stability caveat where there is one: a
        measured-plant design is never reported passing without it."""
        v = self.status.upper()
        return f"{v} ({self.stability_caveat})" if self.stability_caveat else v

    def _repr_html_(self) -> str:
        """Jupyter: the verdict and the per-spec table (worst excess, where, met)."""
        import html

        rows = "".join(
            f"<tr><td>{html.escape(r.name)}</td><td>{r.worst_excess_db:+.3f}</td>"
            f"<td>{r.at_omega:.4g}</td><td>{html.escape(r.at_plant)}</td>"
            f"<td>{'met' if r.met else '<b>VIOLATED</b>'}</td></tr>"
            if r.applicable
            else f"<tr><td>{html.escape(r.name)}</td><td colspan=4>n/a</td></tr>"
            for r in self.specs
        )
        return (
            f"<p><b>{html.escape(self.verdict)}</b>: {self.plants_checked} plants × "
            f"{self.frequencies_checked} frequencies, "
            f"{'stable' if self.stable else f'{self.unstable_plants} unstable'}</p>"
            "<table><tr><th>spec</th><th>worst excess dB</th><th>at ω rad/s</th>"
            f"<th>at plant</th><th>verdict</th></tr>{rows}</table>"
        )

    def to_json(self) -> dict:
        """The JSON object of ``qftsynth check --json`` (and the design file's certificate).

        Returns
        -------
        dict
            JSON-ready, key-sortable; the optional keys only where they apply.
        """
        # the key appears only when there is something in it: certificates of designs with a
        # prefilter (every bundled design file) keep their exact bytes
        extra: dict[str, object] = (
            {"prefilter_realisability": [r.to_json() for r in self.prefilter_realisability]}
            if self.prefilter_realisability
            else {}
        )
        # likewise: only certificates of measured plants carry the stability caveat
        extra |= (
            {"stability_proved": False, "stability_caveat": self.stability_caveat}
            if self.stability_caveat
            else {}
        )
        return extra | {
            "status": self.status,
            "stable": self.stable,
            "unstable_plants": self.unstable_plants,
            "plants_checked": self.plants_checked,
            "frequencies_checked": self.frequencies_checked,
            "specs": [r.to_json() for r in self.specs],
            "unstable_examples": list(self.unstable_examples),
            "stability_method": self.stability_method,
            "omega_range": list(self.omega_range),
            "seed": self.seed,
            "notes": list(self.notes),
        }

    @classmethod
    def from_json(cls, data: dict) -> Certificate:
        """The certificate of a ``qftsynth check --json`` object or a design file's
        ``certificate``: the inverse of :meth:`to_json` (its JSON comes back byte for byte;
        the per-frequency curves, which the JSON does not hold, are empty).

        Parameters
        ----------
        data : dict
            The JSON object.

        Returns
        -------
        Certificate
            The certificate (``curves`` empty).

        Raises
        ------
        KeyError, ValueError, TypeError
            A key missing, or a value of the wrong type or inconsistent with the others.
        """
        caveat = str(data.get("stability_caveat", ""))
        if data.get("stability_proved") is False and not caveat:
            raise ValueError("'stability_proved' is false but there is no 'stability_caveat'")
        if not isinstance(data["stable"], bool):
            raise TypeError(f"'stable' must be true or false, not {data['stable']!r}")
        lo, hi = data["omega_range"]
        cert = cls(
            status=CheckStatus(data["status"]),
            stable=data["stable"],
            unstable_plants=int(data["unstable_plants"]),
            plants_checked=int(data["plants_checked"]),
            frequencies_checked=int(data["frequencies_checked"]),
            specs=tuple(SpecResult.from_json(r) for r in data["specs"]),
            unstable_examples=tuple(str(x) for x in data["unstable_examples"]),
            stability_method=str(data["stability_method"]),
            omega_range=(float(lo), float(hi)),
            seed=int(data["seed"]),
            notes=tuple(str(x) for x in data["notes"]),
            prefilter_realisability=tuple(
                RealisabilityResult.from_json(r) for r in data.get("prefilter_realisability", ())
            ),
            stability_caveat=caveat,
        )
        # the verdict is derived, as the checker derives it: a file where it disagrees with
        # its own parts was edited
        derived = cert.stable and all(r.met for r in cert.specs)
        if cert.passed != derived:
            raise ValueError(
                f"'status' is {cert.status!s} but stability and the specs say "
                f"{'pass' if derived else 'fail'}"
            )
        if cert.stable != (cert.unstable_plants == 0):
            raise ValueError(
                f"'stable' is {cert.stable} with {cert.unstable_plants} unstable plants"
            )
        return cert


def _finite(x: float):
    return (
        float(x) if math.isfinite(x) else (None if math.isnan(x) else ("inf" if x > 0 else "-inf"))
    )


def _number(x: object) -> float:
    """The inverse of :func:`_finite`: None is NaN, ``"inf"``/``"-inf"`` are ±∞."""
    if x is None:
        return math.nan
    if isinstance(x, bool) or not isinstance(x, (int, float, str)):
        raise TypeError(f"expected a number, not {x!r}")
    if isinstance(x, str) and x not in ("inf", "-inf"):
        raise ValueError(f"expected a number, 'inf' or '-inf', not {x!r}")
    return float(x)
