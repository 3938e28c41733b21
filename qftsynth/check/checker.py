"""The independent checker and its certificate.

The checker is the arbiter of feasibility.  It evaluates every specification of a problem for a
design on a dense log-spaced grid (refined around lightly damped poles and zeros, and around the
worst point of each spec) and on a dense plant sample drawn with its own seed, and it tests
closed-loop stability of every sampled plant: closed-loop poles for rational members
(eigenvalues of the state-space loop where the model came as state space), the Nyquist winding
count for measured or delayed members, and the robust-stability condition for disk families.
It shares no code with the optimiser's constraint assembly beyond evaluating transfer functions.

A design without a prefilter checked against tracking bounds also gets the spread condition
of 2-DOF QFT (:class:`RealisabilityResult`): whether any prefilter can meet them.

References
----------
- Horowitz, I. M. and Sidi, M. (1972). Synthesis of feedback systems with large plant
  ignorance for prescribed time-domain tolerances. *Int. J. Control* 16(2), 287-309.
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*. PhD
  dissertation, Case Western Reserve University, chapter 3 (the complete ESO loop, Fig. 3.4).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..design import Design
from ..errors import InputError, InputTypeError
from ..expr import polymul
from ..parallel import SERIAL, Executor, chunks, parallel_map
from ..plants import PlantSet, RationalModel
from ..problem import Problem
from ..robust_performance import mixed_disk_max
from ..specs import Spec, excess_lower_db, excess_upper_db
from ..status import CheckStatus

__all__ = ["SpecResult", "RealisabilityResult", "Certificate", "check_design", "LoopResponse",
           "loop_response", "LoopCrossings", "loop_crossings",
           "controller_polynomials", "closed_loop_poles", "closed_loop_stable", "poles_stable",
           "nyquist_unstable_count", "measured_loop_verdicts", "measured_stability_caveat",
           "refinement_frequencies",
           "scaled_roots", "checker_sample"]

#: member-frequency evaluations below which a worst-case scan stays in this process
PARALLEL_WORK = 20_000_000
CHUNK = 512  # plants per evaluation block: bounds memory at ~CHUNK*n_freq complex per array
MET_TOL_DB = 1e-6  # excess below this counts as met (float round-off)


@dataclass(frozen=True)
class SpecResult:
    """Worst case of one specification over the checked plants and frequencies."""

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
        margin = ({"value": _finite(self.value), "excess": _finite(self.excess),
                   "unit": self.unit} if self.unit else {})
        return {"kind": self.kind, "name": self.name,
                "worst_excess_db": _finite(self.worst_excess_db),
                "at_omega": _finite(self.at_omega), "at_plant": self.at_plant,
                "met": self.met, "applicable": self.applicable,
                **({"note": self.note} if self.note else {}), **margin,
                **({"at_time": _finite(self.at_time)} if not math.isnan(self.at_time)
                   else {})}

    @classmethod
    def from_json(cls, data: dict) -> "SpecResult":
        """The inverse of :meth:`to_json`: ``SpecResult.from_json(r.to_json()).to_json() ==
        r.to_json()``.  The plant's index into the checked sample is not in the JSON (its
        name is): it comes back as −1."""
        r = cls(kind=str(data["kind"]), name=str(data["name"]),
                worst_excess_db=_number(data["worst_excess_db"]),
                at_omega=_number(data["at_omega"]), at_plant=str(data["at_plant"]),
                at_plant_index=-1, applicable=bool(data["applicable"]),
                note=str(data.get("note", "")), value=_number(data.get("value")),
                excess=_number(data.get("excess")), unit=str(data.get("unit", "")),
                at_time=_number(data.get("at_time")))
        if "met" in data and bool(data["met"]) != r.met:
            # the verdict is derived from the excess: a file where they disagree was edited
            raise ValueError(f"spec {r.name!r}: 'met' is {data['met']} but the worst excess "
                             f"{r.worst_excess_db:g} dB says {r.met}")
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
        return {"name": self.name, "spread_excess_db": _finite(self.spread_excess_db),
                "at_omega": _finite(self.at_omega), "best_margin_db": _finite(self.best_margin_db),
                "realisable": self.realisable, **({"note": self.note} if self.note else {})}

    @classmethod
    def from_json(cls, data: dict) -> "RealisabilityResult":
        """The inverse of :meth:`to_json`."""
        return cls(name=str(data["name"]), spread_excess_db=_number(data["spread_excess_db"]),
                   at_omega=_number(data["at_omega"]),
                   best_margin_db=_number(data["best_margin_db"]),
                   note=str(data.get("note", "")))


@dataclass(frozen=True)
class Certificate:
    """What the checker found: per-spec worst excess and the stability verdict.

    ``status`` is :data:`~qftsynth.PASS` or :data:`~qftsynth.FAIL` (strings ``"pass"``,
    ``"fail"``)."""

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
            f"<td>{'met' if r.met else '<b>VIOLATED</b>'}</td></tr>" if r.applicable else
            f"<tr><td>{html.escape(r.name)}</td><td colspan=4>n/a</td></tr>"
            for r in self.specs)
        return (f"<p><b>{html.escape(self.verdict)}</b>: {self.plants_checked} plants × "
                f"{self.frequencies_checked} frequencies, "
                f"{'stable' if self.stable else f'{self.unstable_plants} unstable'}</p>"
                "<table><tr><th>spec</th><th>worst excess dB</th><th>at ω rad/s</th>"
                f"<th>at plant</th><th>verdict</th></tr>{rows}</table>")

    def _repr_png_(self) -> bytes | None:
        """Jupyter: the worst excess per spec against frequency (None without curves)."""
        if not self.curves:
            return None
        import io

        from ..viz.plot import spec_curves

        buf = io.BytesIO()
        spec_curves(self.curves).savefig(buf, format="png", dpi=80)
        return buf.getvalue()

    def to_json(self) -> dict:
        """The JSON object of ``qftsynth check --json`` (and the design file's certificate)."""
        # the key appears only when there is something in it: certificates of designs with a
        # prefilter (every bundled design file) keep their exact bytes
        extra: dict[str, object] = (
            {"prefilter_realisability": [r.to_json() for r in self.prefilter_realisability]}
            if self.prefilter_realisability else {})
        # likewise: only certificates of measured plants carry the stability caveat
        extra |= ({"stability_proved": False, "stability_caveat": self.stability_caveat}
                  if self.stability_caveat else {})
        return extra | {
            "status": self.status, "stable": self.stable,
            "unstable_plants": self.unstable_plants, "plants_checked": self.plants_checked,
            "frequencies_checked": self.frequencies_checked,
            "specs": [r.to_json() for r in self.specs],
            "unstable_examples": list(self.unstable_examples),
            "stability_method": self.stability_method,
            "omega_range": list(self.omega_range), "seed": self.seed,
            "notes": list(self.notes),
        }

    @classmethod
    def from_json(cls, data: dict) -> "Certificate":
        """The certificate of a ``qftsynth check --json`` object or a design file's
        ``certificate``: the inverse of :meth:`to_json` (its JSON comes back byte for byte;
        the per-frequency curves, which the JSON does not hold, are empty).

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
        cert = cls(status=CheckStatus(data["status"]), stable=data["stable"],
                   unstable_plants=int(data["unstable_plants"]),
                   plants_checked=int(data["plants_checked"]),
                   frequencies_checked=int(data["frequencies_checked"]),
                   specs=tuple(SpecResult.from_json(r) for r in data["specs"]),
                   unstable_examples=tuple(str(x) for x in data["unstable_examples"]),
                   stability_method=str(data["stability_method"]),
                   omega_range=(float(lo), float(hi)), seed=int(data["seed"]),
                   notes=tuple(str(x) for x in data["notes"]),
                   prefilter_realisability=tuple(
                       RealisabilityResult.from_json(r)
                       for r in data.get("prefilter_realisability", ())),
                   stability_caveat=caveat)
        # the verdict is derived, as the checker derives it: a file where it disagrees with
        # its own parts was edited
        derived = cert.stable and all(r.met for r in cert.specs)
        if cert.passed != derived:
            raise ValueError(f"'status' is {cert.status!s} but stability and the specs say "
                             f"{'pass' if derived else 'fail'}")
        if cert.stable != (cert.unstable_plants == 0):
            raise ValueError(f"'stable' is {cert.stable} with {cert.unstable_plants} unstable "
                             "plants")
        return cert


def _finite(x: float):
    return float(x) if math.isfinite(x) else (None if math.isnan(x) else
                                              ("inf" if x > 0 else "-inf"))


def _number(x: object) -> float:
    """The inverse of :func:`_finite`: None is NaN, ``"inf"``/``"-inf"`` are ±∞."""
    if x is None:
        return math.nan
    if isinstance(x, bool) or not isinstance(x, (int, float, str)):
        raise TypeError(f"expected a number, not {x!r}")
    if isinstance(x, str) and x not in ("inf", "-inf"):
        raise ValueError(f"expected a number, 'inf' or '-inf', not {x!r}")
    return float(x)


# -- loop algebra on frequency responses -----------------------------------------------------


@dataclass(frozen=True)
class LoopResponse:
    """Closed-loop functions of one design for plants × frequencies (eqs. 3.9, 3.13, 3.15)."""

    P: np.ndarray
    C_total: np.ndarray
    S: np.ndarray
    T: np.ndarray
    tracking: np.ndarray        # r -> y with the prefilter
    tracking_no_f: np.ndarray   # r -> y without the prefilter (spread form)
    eso_sensitivity: np.ndarray | None = None
    model_matching: np.ndarray | None = None
    reference_effort: np.ndarray | None = None   # r -> u through the prefilter, F·C·S
    omega: np.ndarray | None = None
    C: np.ndarray | None = None                  # the controller alone (general maps)
    H: np.ndarray | None = None                  # the sensor, None for H = 1

    def quantity(self, spec: Spec) -> np.ndarray | None:
        kind = spec.kind
        if spec.is_time_domain:
            # a time response, simulated (:mod:`.timedomain`): no magnitude per frequency
            return None
        if kind in ("disturbance_rms", "robust_performance") or spec.is_margin:
            # an integral over frequency, a property of the loop's crossings, or a sum of two
            # weighted magnitudes (:func:`_rp_excess`): not one closed-loop map
            return None
        if kind == "reference_effort":
            return self.reference_effort
        if kind == "general":
            a, b, c, d = spec.general_coefficients(self.P, self.H, self.omega)
            with np.errstate(all="ignore"):
                return (a + b * self.C) / (c + d * self.C)
        if kind == "stability":
            return self.T
        if kind == "output_disturbance":
            return self.S
        if kind == "input_disturbance":
            return self.P * self.S
        if kind == "control_effort":
            return self.C_total * self.S
        if kind == "tracking":
            return self.tracking_no_f if spec.form == "spread" else self.tracking
        if kind == "eso_sensitivity":
            return self.eso_sensitivity
        return self.model_matching


def _eso_closed_forms(order: int, b0: float, omega0: float, s: np.ndarray):
    """H1'(jω) and H2(jω) of the linear ESO, from :mod:`qftsynth.eso`.

    See docs/architecture.md#the-linear-eso.
    """
    from ..eso import ExtendedStateObserver

    eso = ExtendedStateObserver(order=order, b0=b0, omega0=omega0)
    w = np.imag(s)
    return eso.h1_prime_response(w), eso.h2_response(w)


def _controller_response(design: Design, omega: np.ndarray, sampled: bool = False
                         ) -> np.ndarray:
    """C at ``omega``; ``sampled``: the plant responses are already those of the ZOH-sampled
    plant (a sampled-data problem), so the discrete C enters as C(e^{jωTs}) alone."""
    c = design.controller
    resp = c.frequency_response(omega)
    if c.is_discrete and not sampled:
        # sampled-data loop seen from continuous time: C(e^{jωT}) times ZOH/T (first harmonic)
        x = 1j * omega * c.dt
        resp = resp * np.where(np.abs(x) > 1e-12, (1 - np.exp(-x)) / np.where(x == 0, 1, x), 1)
    return resp


def loop_response(design: Design, P: np.ndarray, omega: np.ndarray,
                  sensor: np.ndarray | None = None, *, sampled: bool = False) -> LoopResponse:
    """All closed-loop functions of ``design`` for plant responses ``P`` (n_plants, n_freq).

    ``sensor`` is the feedback-path response ``H(jω)`` (None: H = 1); the loop is then
    ``L = P·C·H``, ``S = 1/(1+L)``, ``T = L/(1+L)`` and the reference reaches the output as
    ``F·P·C·S`` and the actuator as ``F·C·S``.  ``sampled``: ``P`` holds the ZOH-sampled
    responses ``P_d(e^{jωTs})`` of a sampled-data problem and the loop is the discrete
    ``P_d·C`` (:mod:`qftsynth.sampling`).
    """
    w = np.asarray(omega, dtype=float)
    s = 1j * w
    C = _controller_response(design, w, sampled)[None, :]
    F = design.prefilter.frequency_response(w)[None, :] if design.prefilter else 1.0
    H = None if sensor is None else np.asarray(sensor)[None, :]
    with np.errstate(all="ignore"):
        if design.eso is None:
            L = P * C if H is None else P * C * H
            S = 1.0 / (1.0 + L)
            T = L * S
            r_to_y = T if H is None else P * C * S
            return LoopResponse(P=P, C_total=np.broadcast_to(C, P.shape), S=S, T=T,
                                tracking=F * r_to_y, tracking_no_f=r_to_y,
                                reference_effort=F * C * S, omega=w, C=C,
                                H=None if H is None else H[0])
        e = design.eso
        if design.controller.is_discrete:
            # a discrete ESO design is the linear ESO mapped by Tustin: its observer responds
            # at e^{jωTs} as the continuous one at the warped frequency jν
            from ..sampling import warp

            dt = float(design.controller.dt)
            # z = -1 (ω = π/Ts) is ν = ∞: the observer's limit there, taken just below
            s = 1j * warp(np.minimum(w, (1 - 1e-9) * math.pi / dt), dt)
        h1p, h2 = _eso_closed_forms(e.order, e.b0, e.omega0, s)
        fo = e.feedforward.frequency_response(w)
        c_tot = h1p * (fo * C + h2)
        L = P * c_tot
        S = 1.0 / (1.0 + L)
        T = L * S
        r_to_y = P * h1p * fo * C * S
        eso_loop = P * h1p * h2
        es = 1.0 / (1.0 + eso_loop)
        mm = P * h1p * fo * es
        return LoopResponse(P=P, C_total=np.broadcast_to(c_tot, P.shape), S=S, T=T,
                            tracking=F * r_to_y, tracking_no_f=r_to_y,
                            eso_sensitivity=es, model_matching=mm,
                            # r -> u: the reference reaches the rate command through F·F_o·C_o
                            reference_effort=F * h1p * fo * C * S, omega=w)


# -- stability ------------------------------------------------------------------------------


def controller_polynomials(design: Design) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) of the whole feedback controller (C_total = H1'·(F_o·C_o + H2) for ESO)."""
    c = design.controller
    cn, cd = np.array(c.num), np.array(c.den)
    if design.eso is None:
        return cn, cd
    from ..eso import ExtendedStateObserver, total_controller

    e = design.eso
    if c.is_discrete:
        # a discrete ESO design: the whole law mapped by Tustin (qftsynth.sampling)
        tf = design.c_total()
    else:
        tf = total_controller(ExtendedStateObserver(order=e.order, b0=e.b0, omega0=e.omega0),
                              c.to_control(), e.feedforward.to_control())
    return (np.atleast_1d(np.asarray(tf.num[0][0], dtype=float)),
            np.atleast_1d(np.asarray(tf.den[0][0], dtype=float)))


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
    """Roots of a polynomial, computed in a frequency-scaled variable for conditioning."""
    return scaled_roots_many([p])[0]


def scaled_roots_many(polys) -> list[np.ndarray]:
    """:func:`scaled_roots` of each polynomial of ``polys``.

    The companion matrices of equal degree are solved in one stacked eigenvalue call — the
    LAPACK routine ``np.roots`` uses, on the same matrices, so the roots are the same, without
    a Python loop of thousands of ``np.roots`` calls over a dense plant sample."""
    prepared = [_scaled_monic(p) for p in polys]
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
        for i, ev in zip(idx, eig):
            _, scale, k0 = prepared[i]
            out[i] = np.concatenate([ev * scale, np.zeros(k0, dtype=complex)])
    return out


def closed_loop_poles(model: RationalModel, cnum: np.ndarray, cden: np.ndarray, *,
                      dt: float | None = None) -> np.ndarray:
    """Poles of the unity-feedback loop of ``model`` and the controller ``cnum/cden``.

    Continuous controllers give s-plane poles; discrete controllers (``dt``) give z-plane poles
    of the loop with the plant discretised by ZOH, or taken as it is when the model is itself
    discrete (``model.dt``, a plant given in z).  Models with a state-space realisation use
    the eigenvalues of the state-space loop (expanded coefficients of high-order, lightly damped
    models lose precision); others the roots of ``den_P·den_C + num_P·num_C``.
    """
    import control

    if dt is None and _ill_posed(model, cnum, cden):
        # 1 + L(∞) = 0: the closed loop is improper, an infinite pole
        return np.array([complex(np.inf, 0.0)])
    if dt is not None and model.dt is not None:
        # a plant given in z: the discrete loop as it is, z^-k for its delay in samples
        if abs(model.dt - dt) > 1e-9 * dt:
            raise InputError(f"the plant is given in z with dt = {model.dt:g} s, the "
                             f"controller has dt = {dt:g} s", key="controller.dt")
        Pd = control.tf(model.num, model.den, dt)
        k = round(model.delay / dt)
        if k:
            Pd = Pd * control.tf([1], [1] + [0] * k, dt)
        cl = control.feedback(control.ss(Pd) * control.ss(control.tf(cnum, cden, dt)), 1)
        return np.linalg.eigvals(cl.A) if cl.nstates else np.zeros(0, dtype=complex)
    if dt is None and model.dt is not None:
        raise InputError("a plant given in z needs a discrete controller of its sample time",
                         key="controller.dt")
    if dt is not None:
        P = model.ss if model.ss is not None else control.tf(model.num, model.den)
        Pd = control.sample_system(control.ss(P), dt, method="zoh")
        if model.delay:
            k = round(model.delay / dt)
            if abs(k * dt - model.delay) > 1e-9 * max(1.0, model.delay):
                raise InputError("a delay that is not a multiple of the controller's sample "
                                 "time is not supported with a discrete controller",
                                 key="plant")
            Pd = Pd * control.tf([1], [1] + [0] * k, dt)
        cl = control.feedback(control.ss(Pd) * control.ss(control.tf(cnum, cden, dt)), 1)
        return np.linalg.eigvals(cl.A) if cl.nstates else np.zeros(0, dtype=complex)
    if model.ss is not None:
        cl = control.feedback(model.ss * control.ss(control.tf(cnum, cden)), 1)
        return np.linalg.eigvals(cl.A) if cl.nstates else np.zeros(0, dtype=complex)
    return scaled_roots(_characteristic(model.num, model.den, cnum, cden))


def _characteristic(num, den, cnum, cden) -> np.ndarray:
    """``den·cden + num·cnum``: the unity-feedback characteristic polynomial."""
    return np.polyadd(polymul(den, cden), polymul(num, cnum))


def _lead_trimmed(p) -> np.ndarray:
    """``np.trim_zeros(p, "f")`` (which costs more than the rest of a member's check)."""
    p = np.asarray(p, dtype=float)
    nz = np.flatnonzero(p)
    return p[nz[0]:] if nz.size else p[:0]


def _hf_gain(num: np.ndarray, den: np.ndarray) -> float:
    """lim_{s→∞} num(s)/den(s) of a proper rational function (0 if strictly proper)."""
    num, den = _lead_trimmed(num), _lead_trimmed(den)
    return float(num[0] / den[0]) if num.size == den.size and num.size else 0.0


def _ill_posed(model: RationalModel, cnum: np.ndarray, cden: np.ndarray) -> bool:
    l_inf = _hf_gain(model.num, model.den) * _hf_gain(cnum, cden)
    return abs(1.0 + l_inf) < 1e-10 * max(1.0, abs(l_inf))


def poles_stable(poles: np.ndarray, *, dt: float | None = None, tol: float = 1e-9) -> bool:
    """All poles in the open left half-plane (or inside the unit circle when ``dt``)."""
    if poles.size == 0:
        return True
    if not np.all(np.isfinite(poles)):
        return False
    if dt is not None:
        return bool(np.all(np.abs(poles) < 1 - tol))
    scale = max(1.0, float(np.max(np.abs(poles))))
    return bool(np.all(poles.real < -tol * scale))


def closed_loop_stable(model: RationalModel, cnum: np.ndarray, cden: np.ndarray, *,
                       dt: float | None = None, tol: float = 1e-9) -> bool:
    """Whether the unity-feedback loop of ``model`` and ``cnum/cden`` is stable."""
    return poles_stable(closed_loop_poles(model, cnum, cden, dt=dt), dt=dt, tol=tol)


def nyquist_unstable_count(L: np.ndarray, omega: np.ndarray, *, open_rhp: int,
                           integrators: int) -> float:
    """Closed-loop RHP poles from the Nyquist winding of ``1 + L`` (Z = P − N).

    ``L`` is sampled on ``omega`` (0 < ω_min … ω_max), where it must already be in its
    low-frequency asymptote ``K/s^k`` (``k = integrators``) at ω_min and small at ω_max.  The
    contour is closed by conjugate symmetry and an indentation to the right of ``s = 0``,
    whose contribution to the winding is ``-k/2`` turns.

    Returns
    -------
    float
        The count ``Z``; a non-integer result means the grid was too coarse to decide.
    """
    g = 1.0 + np.asarray(L)
    ph = np.unwrap(np.angle(g))
    delta = ph[-1] - ph[0]
    winding = (2 * delta - integrators * np.pi) / (2 * np.pi)
    jump = float(np.max(np.abs(np.diff(ph)))) if ph.size > 1 else 0.0
    if jump > np.pi / 2:
        return float("nan")
    return open_rhp - winding


def _rhp_and_origin(num: np.ndarray, den: np.ndarray) -> tuple[int, int]:
    poles = scaled_roots(den)
    scale = max(1.0, float(np.max(np.abs(poles)))) if poles.size else 1.0
    origin = int(np.sum(np.abs(poles) <= 1e-9 * scale))
    rhp = int(np.sum((poles.real > 1e-9 * scale) & (np.abs(poles) > 1e-9 * scale)))
    return rhp, origin


# -- the checker ----------------------------------------------------------------------------


#: how far past the fastest (slowest) pole or zero of the loop a spec without a band is checked
TAIL_FACTOR = 30.0


def asymptotic_tails(roots: Sequence[np.ndarray], lo: float, hi: float,
                     limit: tuple[float, float] = (0.0, math.inf),
                     per_decade: int = 40) -> np.ndarray:
    """Frequencies below ``lo`` and above ``hi`` out to :data:`TAIL_FACTOR` times past the
    slowest and fastest nonzero root (controller, plant members, closed loops), within
    ``limit``.

    A spec without a band holds for every ω: a loop whose crossover or closed-loop peak lies
    outside the configured check range (a pole pushed past its top, a mode below its bottom)
    would otherwise be certified on a grid that never sees the violation.  Past every root of
    a rational loop each map is a monotone power law, so the tails end there.
    """
    r = np.concatenate([np.asarray(x, dtype=complex).ravel() for x in roots]) if roots \
        else np.zeros(0)
    wn = np.abs(r[np.isfinite(r)])
    wn = wn[wn > 1e-9]              # integrators computed as tiny roots are not corners
    if wn.size == 0:
        return np.zeros(0)
    parts = []
    # at most four decades each way: what lies further out is a modelling question
    top = min(float(wn.max()) * TAIL_FACTOR, limit[1], hi * 1e4)
    if top > hi * (1 + 1e-9):
        n = max(2, int(math.ceil(per_decade * math.log10(top / hi))) + 1)
        parts.append(np.logspace(math.log10(hi), math.log10(top), n)[1:])
    bottom = max(float(wn.min()) / TAIL_FACTOR, limit[0], lo * 1e-4)
    if 0 < bottom < lo * (1 - 1e-9):
        n = max(2, int(math.ceil(per_decade * math.log10(lo / bottom))) + 1)
        parts.append(np.logspace(math.log10(bottom), math.log10(lo), n)[:-1])
    return np.sort(np.concatenate(parts)) if parts else np.zeros(0)


def refinement_frequencies(roots: Sequence[np.ndarray], lo: float = 0.0,
                           hi: float = math.inf, limit: int = 20000) -> np.ndarray:
    """Extra frequencies around lightly damped roots (ζ < 0.3): open- and closed-loop poles
    and zeros, where magnitudes spike between the points of a log grid
    (docs/architecture.md#known-pitfalls)."""
    r = np.concatenate([np.asarray(x, dtype=complex).ravel() for x in roots]) if roots \
        else np.zeros(0)
    wn = np.abs(r)
    keep = (wn > lo) & (wn < hi) & (r.imag > 0)
    r, wn = r[keep], wn[keep]
    zeta = -r.real / wn
    keep = np.abs(zeta) < 0.3
    wn, zeta = wn[keep], np.maximum(np.abs(zeta[keep]), 1e-6)
    if wn.size == 0:
        return np.zeros(0)
    # cluster near-identical modes so a family of 2000 members does not add 2000 copies
    key = np.round(np.log(wn) / np.maximum(zeta, 1e-4) / 0.5)
    _, idx = np.unique(np.stack([key, np.round(np.log10(zeta) * 4)]), axis=1, return_index=True)
    wn, zeta = wn[idx], zeta[idx]
    peak = wn * np.sqrt(np.maximum(1 - zeta ** 2, 0))
    # every mode gets ±4ζ around its damped frequency at a relative spacing of ζ/8 (the
    # half-power width 2ζ holds 16 points) and its peak and ±ζ points exactly.  Modes of a
    # family overlap: their windows are merged and sampled once, at the finest spacing of the
    # modes in the window, instead of once per mode
    parts = [peak, peak * (1 - zeta), peak * (1 + zeta), wn]
    a, b = np.log(peak * np.maximum(1 - 4 * zeta, 0.1)), np.log(peak * (1 + 4 * zeta))
    order = np.argsort(a, kind="stable")
    a, b, step = a[order], b[order], np.log1p(zeta[order] / 8)
    start = 0
    while start < a.size:
        end, right, fine = start + 1, b[start], step[start]
        while end < a.size and a[end] <= right:
            right, fine = max(right, b[end]), min(fine, step[end])
            end += 1
        left = a[start]
        n = int(math.ceil((right - left) / fine)) + 1
        parts.append(np.exp(np.linspace(left, right, n)))
        start = end
    pts = np.concatenate(parts)
    pts = pts[(pts > lo) & (pts < hi)]
    if pts.size > limit:
        pts = np.sort(pts)[:: int(math.ceil(pts.size / limit))]
    return pts


def _spec_excess(spec: Spec, q: np.ndarray, omega: np.ndarray,
                 members: np.ndarray | None = None) -> np.ndarray:
    """Excess in dB per (plant, frequency); −inf outside the band.

    ``members`` maps each row of ``q`` to its model, for per-member bounds.
    """
    mask = spec.in_band(omega)
    out = np.full(q.shape, -np.inf)
    if not mask.any():
        return out
    w = omega[mask]
    qm = q[:, mask]
    if spec.kind in ("tracking", "model_matching"):
        parts = []
        if spec.upper is not None:
            parts.append(excess_upper_db(qm, spec.upper.magnitude(w)[None, :]))
        if spec.lower is not None:
            parts.append(excess_lower_db(qm, spec.lower.magnitude(w)[None, :]))
        out[:, mask] = np.maximum.reduce(parts) if len(parts) > 1 else parts[0]
        return out
    out[:, mask] = excess_upper_db(qm, spec.bound.magnitude_for(w, members))
    return out


def _sensor_at(sensor, omega: np.ndarray) -> np.ndarray | None:
    """H(jω) of the problem's sensor (an Expression), None without one."""
    return None if sensor is None else sensor.frequency_response(np.asarray(omega, float))


def _chunk_worst(args):
    """One block of plants: worst excess per (spec, frequency) and its plant, and for spread
    specs the largest and smallest magnitude (the spread is combined across blocks later)."""
    specs, design, plants, omega, start, stop, sensor = args
    idx = np.arange(start, stop)
    P = plants.response(omega, idx)
    lr = loop_response(design, P, omega, _sensor_at(sensor, omega),
                       sampled=plants.sampling is not None)
    shape = (len(specs), omega.size)
    worst, arg = np.full(shape, -np.inf), np.zeros(shape, dtype=int)
    hi, lo = np.full(shape, -np.inf), np.full(shape, np.inf)
    for j, spec in enumerate(specs):
        if spec.kind == "robust_performance":
            ex = _rp_excess(spec, lr.S, lr.T, omega, plants.member_keys[idx])
            worst[j], arg[j] = ex.max(axis=0), ex.argmax(axis=0) + start
            continue
        q = lr.quantity(spec)
        if q is None:
            continue
        if spec.form == "spread":
            mag = np.abs(q)
            mag = np.where(np.isfinite(mag), mag, np.inf)
            hi[j], lo[j] = mag.max(axis=0), mag.min(axis=0)
            arg[j] = mag.argmax(axis=0) + start
            continue
        ex = _spec_excess(spec, q, omega, plants.member_keys[idx])
        ex = np.where(np.isnan(ex), np.inf, ex)
        worst[j] = ex.max(axis=0)
        arg[j] = ex.argmax(axis=0) + start
    return worst, arg, hi, lo


def _rp_excess(spec: Spec, S: np.ndarray, T: np.ndarray, omega: np.ndarray,
               members: np.ndarray | None) -> np.ndarray:
    """``robust_performance``: ``20·log10(|W1·S| + |W2·T|)`` per (plant, frequency) in its band,
    −inf outside (the sum's bound is 1)."""
    mask = spec.in_band(omega)
    out = np.full(S.shape, -np.inf)
    if mask.any():
        v = spec.robust_performance_value(S[:, mask], T[:, mask], omega[mask], members)
        out[:, mask] = excess_upper_db(v, 1.0)
    return out


def _rp_disk_max(spec: Spec, design: Design, omega: np.ndarray, centers: np.ndarray,
                 radius: np.ndarray, members: np.ndarray | None, H: np.ndarray | None
                 ) -> np.ndarray:
    """``robust_performance`` over the disks ``|P − centers| <= radius`` (members × ``omega``):
    the exact maximum of ``|W1·S| + |W2·T|`` over each disk
    (:func:`qftsynth.robust_performance.mixed_disk_max`), or its value at the centres with
    ``evaluate = "nominal"``."""
    g = _controller_response(design, omega)
    if H is not None:
        g = g * H
    a = spec.w1.magnitude_for(omega, members)
    b = spec.w2.magnitude_for(omega, members)
    r = np.zeros_like(radius) if spec.evaluate == "nominal" else radius
    return mixed_disk_max(a, b * g * centers, b * g * r, 1.0 + g * centers, g * r)


def _mobius(design: Design, spec: Spec, omega: np.ndarray, sensor: np.ndarray | None = None):
    """Coefficients (a, b, c, d) with the spec's quantity = (a·P + b)/(c·P + d) per frequency.

    Every closed-loop function of one plant is a Möbius map of the plant response P, which
    maps a disk of plants onto a disk (used for disk families, see :func:`_disk_worst`).
    ``sensor`` is H(jω) of a feedback-path sensor (None: H = 1).
    """
    w = np.asarray(omega, dtype=float)
    one, zero = np.ones(w.size, dtype=complex), np.zeros(w.size, dtype=complex)
    C = _controller_response(design, w)
    F = design.prefilter.frequency_response(w) if design.prefilter else one
    H = one if sensor is None else np.asarray(sensor, dtype=complex)
    if spec.kind == "general":
        # the user's coefficients are affine in P: read them off at P = 0 and P = 1
        k0 = spec.general_coefficients(zero[None, :], H, w)
        k1 = spec.general_coefficients(one[None, :], H, w)
        (a0, b0, c0, d0), (a1, b1, c1, d1) = ([x[0] for x in k0], [x[0] for x in k1])
        return (a1 - a0) + (b1 - b0) * C, a0 + b0 * C, (c1 - c0) + (d1 - d0) * C, c0 + d0 * C
    if spec.kind == "reference_effort" and design.eso is None:
        return zero, F * C, C * H, one
    if design.eso is None:
        c_tot, g, eso_l, eso_g = C, C, None, None
    else:
        e = design.eso
        h1p, h2 = _eso_closed_forms(e.order, e.b0, e.omega0, 1j * w)
        fo = e.feedforward.frequency_response(w)
        c_tot, g, eso_l, eso_g = h1p * (fo * C + h2), h1p * fo * C, h1p * h2, h1p * fo
    kind = spec.kind
    if kind == "eso_sensitivity":
        return zero, one, eso_l, one
    if kind == "model_matching":
        return eso_g, zero, eso_l, one
    num = {"stability": (c_tot * H, zero), "output_disturbance": (zero, one),
           "input_disturbance": (one, zero), "control_effort": (zero, c_tot),
           "reference_effort": (zero, g * F),
           "tracking": ((g if spec.form == "spread" else g * F), zero)}[kind]
    return num[0], num[1], c_tot * H, one


def _disk_extremes(a, b, c, d, center, radius):
    """Exact max and min of |(a·P + b)/(c·P + d)| over the disk |P − center| ≤ radius.

    ``a, b, c, d`` have the frequency axis last; ``center`` and ``radius`` may carry a leading
    member axis (one disk per member and frequency), the results have their shape.
    """
    center, radius = np.asarray(center), np.asarray(radius)
    with np.errstate(all="ignore"):
        pole = np.where(c != 0, -d / np.where(c != 0, c, 1), np.inf)
        zero = np.where(a != 0, -b / np.where(a != 0, a, 1), np.inf)
        turns = np.exp(2j * np.pi * np.arange(3) / 3).reshape((3,) + (1,) * center.ndim)
        pts = center[None] + radius[None] * turns
        q = (a * pts + b) / (c * pts + d)
        z1, z2, z3 = q
        wq = (z3 - z1) / (z2 - z1)
        cen = (z2 - z1) * (wq - np.abs(wq) ** 2) / (2j * wq.imag) + z1
        rad = np.abs(z1 - cen)
        degenerate = ~np.isfinite(cen) | ~np.isfinite(rad)
        cen = np.where(degenerate, z1, cen)          # the disk maps to (almost) a point
        rad = np.where(degenerate, np.max(np.abs(q - z1), axis=0), rad)
        hi = np.abs(cen) + rad
        lo = np.maximum(np.abs(cen) - rad, 0.0)
    lo = np.where(np.abs(zero - center) <= radius, 0.0, lo)
    # with the pole inside, the disk maps onto the outside of the image circle
    inside = np.abs(pole - center) <= radius
    lo = np.where(inside, np.maximum(rad - np.abs(cen), 0.0), lo)
    hi = np.where(inside, np.inf, hi)
    return hi, lo


def _disk_worst(specs, design: Design, plants: PlantSet, omega: np.ndarray, sensor=None):
    """Worst excess over disk families, exactly (not only on boundary samples).

    Either the single disk of a ``disk`` set, or a disk around every member of a family with
    :attr:`~qftsynth.plants.PlantSet.member_disk`; in the second case ``arg`` is the member
    whose disk is worst.
    """
    if plants.kind == "disk":
        p0, wgt, mode = plants.disk()
        P0 = p0.frequency_response(omega)[None, :]
        W = wgt.frequency_response(omega)
        radius = np.abs(P0 * W) if mode == "multiplicative" else np.abs(W)[None, :]
        return _disks_worst(specs, design, P0, radius, omega, None, sensor=sensor)
    shape = (len(specs), omega.size)
    worst, arg = np.full(shape, -np.inf), np.zeros(shape, dtype=int)
    hi_all, lo_all = np.full(shape, -np.inf), np.full(shape, np.inf)
    members = plants.member_keys
    for r in chunks(plants.size, CHUNK):
        idx = np.arange(r.start, r.stop)
        P = plants.response(omega, idx)
        w_c, a_c, hi_c, lo_c = _disks_worst(specs, design, P, plants.disk_radius(omega, P),
                                            omega, members[idx], spread_parts=True,
                                            sensor=sensor)
        better = w_c > worst
        worst = np.where(better, w_c, worst)
        arg = np.where(better, a_c + r.start, arg)
        hi_all, lo_all = np.maximum(hi_all, hi_c), np.minimum(lo_all, lo_c)
    for j, spec in enumerate(specs):
        if spec.form == "spread":
            worst[j] = _spread_excess(spec, hi_all[j], lo_all[j], omega)
    return worst, arg


def _spread_excess(spec: Spec, hi: np.ndarray, lo: np.ndarray, omega: np.ndarray
                   ) -> np.ndarray:
    """Spread excess in dB from the largest and smallest magnitude over the set, per ω."""
    mask = spec.in_band(omega)
    ex = np.full(omega.size, -np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        ex[mask] = (20 * (np.log10(hi[mask]) - np.log10(lo[mask]))
                    - 20 * (np.log10(spec.upper.magnitude(omega[mask]))
                            - np.log10(spec.lower.magnitude(omega[mask]))))
    return np.where(np.isnan(ex), np.inf, ex)


def _disks_worst(specs, design: Design, centers: np.ndarray, radius: np.ndarray,
                 omega: np.ndarray, members: np.ndarray | None, *, spread_parts: bool = False,
                 sensor=None):
    """Worst excess over the disks ``|P − centers[i]| ≤ radius[i]`` (members × frequencies).

    Every closed-loop map is a Möbius map of P (:func:`_mobius`), so each disk's image is a
    disk and its extreme magnitudes are exact (:func:`_disk_extremes`).  Returns the worst
    excess per (spec, frequency) and the member row where it occurs; with ``spread_parts``
    also the largest/smallest magnitude per (spec, frequency) over these disks (spread specs
    are then combined over all members by the caller).
    """
    shape = (len(specs), omega.size)
    worst, arg = np.full(shape, -np.inf), np.zeros(shape, dtype=int)
    hi_s, lo_s = np.full(shape, -np.inf), np.full(shape, np.inf)
    H = _sensor_at(sensor, omega)
    for j, spec in enumerate(specs):
        if spec.is_time_domain:
            continue
        if (spec.is_eso and design.eso is None) or spec.kind == "disturbance_rms" \
                or spec.is_margin:
            continue
        mask = spec.in_band(omega)
        if not mask.any():
            continue
        if spec.kind == "robust_performance":
            with np.errstate(divide="ignore"):
                ex = 20 * np.log10(_rp_disk_max(spec, design, omega[mask], centers[:, mask],
                                                radius[:, mask], members,
                                                None if H is None else H[mask]))
            ex = np.where(np.isnan(ex), np.inf, ex)
            worst[j, mask], arg[j, mask] = ex.max(axis=0), ex.argmax(axis=0)
            continue
        a, b, c, d = (np.broadcast_to(x, omega.shape)[mask] for x in _mobius(design, spec,
                                                                             omega, H))
        hi, lo = _disk_extremes(a, b, c, d, centers[:, mask], radius[:, mask])
        wm = omega[mask]
        with np.errstate(divide="ignore", invalid="ignore"):
            if spec.form == "spread":
                if spread_parts:
                    hi_s[j, mask] = np.where(np.isnan(hi), np.inf, hi).max(axis=0)
                    lo_s[j, mask] = np.where(np.isnan(lo), 0.0, lo).min(axis=0)
                    continue
                ex = 20 * (np.log10(hi) - np.log10(lo)) - 20 * (
                    np.log10(spec.upper.magnitude(wm)) - np.log10(spec.lower.magnitude(wm)))
            elif spec.kind in ("tracking", "model_matching"):
                parts = []
                if spec.upper is not None:
                    parts.append(20 * (np.log10(hi) - np.log10(spec.upper.magnitude(wm))))
                if spec.lower is not None:
                    parts.append(20 * (np.log10(spec.lower.magnitude(wm)) - np.log10(lo)))
                ex = np.maximum.reduce(parts)
            else:
                bound = spec.bound.magnitude_for(wm, members)
                ex = 20 * (np.log10(hi) - np.log10(bound))
        ex = np.where(np.isnan(ex), np.inf, ex)
        worst[j, mask] = ex.max(axis=0)
        arg[j, mask] = ex.argmax(axis=0)
    if spread_parts:
        return worst, arg, hi_s, lo_s
    return worst, arg


def _worst_over(problem_specs, design, plants: PlantSet, omega: np.ndarray,
                executor: Executor = SERIAL, sensor=None, progress=None):
    """Per spec: worst excess per frequency (max over plants) and the argmax plant.

    ``sensor`` is the problem's feedback-path Expression H (None: H = 1); ``progress(f)``,
    if given, is told the fraction of plant blocks done (serial evaluation only: workers
    return all blocks at once).
    """
    if plants.kind == "disk" or plants.member_disk is not None:
        return _disk_worst(problem_specs, design, plants, omega, sensor)
    shape = (len(problem_specs), omega.size)
    worst, arg = np.full(shape, -np.inf), np.zeros(shape, dtype=int)
    hi, lo = np.full(shape, -np.inf), np.full(shape, np.inf)
    tasks = [(problem_specs, design, plants, omega, r.start, r.stop, sensor)
             for r in chunks(plants.size, CHUNK)]
    if plants.size * omega.size < PARALLEL_WORK:
        # a worker costs a few tenths of a second per call (the sample goes with every task);
        # a zoom on a few frequencies is done here in less
        executor = SERIAL
    if progress is not None and executor.is_serial:
        # the same blocks in the same order as parallel_map's serial run, told one by one
        blocks = _told(map(_chunk_worst, tasks), len(tasks), progress)
    else:
        blocks = iter(parallel_map(_chunk_worst, tasks, executor))
    for w_c, a_c, hi_c, lo_c in blocks:
        better = w_c > worst   # first block wins ties, as in a serial scan
        worst = np.where(better, w_c, worst)
        higher = hi_c > hi
        arg = np.where(better | higher, a_c, arg)
        hi, lo = np.maximum(hi, hi_c), np.minimum(lo, lo_c)
    for j, spec in enumerate(problem_specs):
        if spec.form == "spread":
            mask = spec.in_band(omega)
            ex = np.full(omega.size, -np.inf)
            with np.errstate(divide="ignore", invalid="ignore"):
                ex[mask] = (20 * (np.log10(hi[j, mask]) - np.log10(lo[j, mask]))
                            - 20 * (np.log10(spec.upper.magnitude(omega[mask]))
                                    - np.log10(spec.lower.magnitude(omega[mask]))))
            worst[j] = np.where(np.isnan(ex), np.inf, ex)
    return worst, arg


def _no_progress(fraction: float, stage: str) -> None:
    """The default of ``check_design(progress=...)``: nobody listens."""


def _told(results, n: int, progress):
    """Yield ``results`` and call ``progress(i/n)`` after each of the ``n``."""
    for i, r in enumerate(results, 1):
        yield r
        progress(i / n)


def _zoom(j: int, spec: Spec, design: Design, sample: PlantSet, omega: np.ndarray,
          worst: np.ndarray, arg: np.ndarray, executor: Executor = SERIAL, rounds: int = 4,
          sensor=None):
    """Zoom into the worst grid point of spec ``j`` (a few rounds of a finer local grid) and
    insert the worst frequency found, so a peak between grid points is not missed."""
    if np.all(np.isneginf(worst[j])):
        return omega, worst, arg
    k = int(np.argmax(worst[j]))
    a, b = omega[max(k - 1, 0)], omega[min(k + 1, omega.size - 1)]
    best_w, best_v, best_p = omega[k], worst[j, k], arg[j, k]
    for _ in range(rounds):
        if not b > a:
            break
        fine = np.linspace(a, b, 25)
        wf, af = _worst_over([spec], design, sample, fine, executor, sensor)
        kk = int(np.argmax(wf[0]))
        if wf[0, kk] > best_v:
            best_w, best_v, best_p = fine[kk], wf[0, kk], af[0, kk]
        a, b = fine[max(kk - 1, 0)], fine[min(kk + 1, fine.size - 1)]
    if best_w != omega[k]:
        pos = int(np.searchsorted(omega, best_w))
        if pos < omega.size and omega[pos] == best_w:
            worst[j, pos], arg[j, pos] = best_v, best_p
        else:
            omega = np.insert(omega, pos, best_w)
            worst = np.insert(worst, pos, -np.inf, axis=1)
            arg = np.insert(arg, pos, 0, axis=1)
            worst[j, pos], arg[j, pos] = best_v, best_p
    return omega, worst, arg


def checker_sample(problem: Problem, *, plants: int | None = None,
                   seed: int | None = None) -> PlantSet:
    """The checker's plant sample of ``problem``: every vertex, a grid and ``plants`` seeded
    random members (default: the problem's ``[check]`` settings), see
    :meth:`~qftsynth.plants.PlantSet.resample`.  A certificate's plant indices refer to it."""
    opts = problem.check
    return problem.plant.resample(random=opts.plants if plants is None else plants,
                                  seed=opts.seed if seed is None else seed)


def check_design(problem: Problem, design: Design | object, *, prefilter: object = None,
                 points: int | None = None, plants: int | None = None,
                 seed: int | None = None, omega_range: tuple[float, float] | None = None,
                 refine: bool | None = None, executor: Executor = SERIAL,
                 sample: PlantSet | None = None,
                 progress: Callable[[float, str], None] | None = None) -> Certificate:
    """Check ``design`` against every spec of ``problem`` on a dense, independent sample.

    Parameters
    ----------
    problem : Problem
    design : Design, control.TransferFunction or control.StateSpace
        A design, or a controller C given as a python-control SISO model (converted by
        :func:`qftsynth.interop.as_design`).
    prefilter : control.TransferFunction or control.StateSpace, optional
        A prefilter F for a controller given as a model (replaces a Design's prefilter).
    points, plants, seed, omega_range, refine
        Override the problem's ``[check]`` settings (denser re-checks use a fresh seed).
    executor : Executor
        Where the plant blocks are evaluated (serial, joblib workers, dask); the certificate
        is identical whichever is used.
    sample : PlantSet, optional
        The checker sample (:func:`checker_sample`) when the caller holds it already — a
        synthesis maps the certificate's plant indices into it.  It must be the sample of
        ``plants`` and ``seed``: passing any other set is refused, so the check stays the
        checker's own.
    progress : callable, optional
        Called as ``progress(fraction, stage)`` (fraction from 0 to 1, a short text) between
        the stages of the check and after every plant block of the main frequency scan;
        it only observes (the workbench's progress bar) and does not change the certificate.

    Returns
    -------
    Certificate
        ``status`` is ``"pass"`` only if every applicable spec is met everywhere checked *and*
        every sampled closed loop is stable.
    """
    if not isinstance(problem, Problem):
        raise InputTypeError(f"must be a Problem, got {type(problem).__name__}", key="problem")
    if not isinstance(design, Design) or prefilter is not None:
        # imported here, not at the top: python-control takes seconds to import and a
        # Design needs none of it
        from ..interop import as_design

        design = as_design(design, prefilter, problem=problem.name)
    opts = problem.check
    lo, hi = omega_range or (opts.omega_min, opts.omega_max)
    npts = opts.points if points is None else points
    n_random = opts.plants if plants is None else plants
    seed = opts.seed if seed is None else seed
    _validate_overrides(npts, n_random, seed, lo, hi)
    refine = opts.refine if refine is None else refine
    notes: list[str] = []
    specs = list(problem.all_specs)
    # every spec's band is checked where it lies, not only inside the default grid
    for spec in specs:
        if spec.band is not None:
            if spec.band[0] > 0:
                lo = min(lo, spec.band[0])
            # an open band is checked over at least its first decade
            hi = max(hi, 10 * spec.band[0] if spec.open_band else spec.band[1])
        if spec.crossover is not None:
            # a crossover bound is checked a decade either side of it
            if spec.crossover.lower is not None:
                lo = min(lo, min(spec.crossover.lower) / 10)
            if spec.crossover.upper is not None:
                hi = max(hi, 10 * max(spec.crossover.upper))
    c = design.controller
    limit = (0.0, math.inf)
    if problem.sampling is not None:
        _require_sampled_design(problem, design)
        limit = (0.0, problem.sampling.nyquist)
        smp_text = problem.sampling.describe()
        if problem.plant.discrete_dt is not None:
            # the plant was given in z: P_d is the given pulse transfer function, no ZOH
            smp_text = smp_text.replace(" (ZOH)", " (plant given in z)")
        notes.append(f"{smp_text}: specs checked on the sampled loop "
                     f"P_d(e^(jωTs))·C(e^(jωTs)) up to the Nyquist frequency "
                     f"{limit[1]:.6g} rad/s (the sampled loop's response repeats beyond it); "
                     "stability from the discrete closed-loop poles")
    elif c.is_discrete and design.eso is not None:
        raise InputError("a discrete ESO design is checked on a sampled-data problem "
                         "([controller] dt): its observer has no first-harmonic form",
                         key="controller.dt")
    elif c.is_discrete:
        limit = (0.0, 0.8 * math.pi / c.dt)
        notes.append(f"discrete controller: frequency specs checked up to 0.8·π/Ts = "
                     f"{limit[1]:.4g} rad/s (sampled-data first-harmonic approximation)")
    rng = problem.plant.frequency_range
    if rng is not None:
        limit = (max(limit[0], rng[0]), min(limit[1], rng[1]))
        notes.append(f"measured data limits the check to {rng[0]:g}..{rng[1]:g} rad/s")
    report = progress if progress is not None else _no_progress
    report(0.0, "plant sample")
    own = checker_sample(problem, plants=n_random, seed=seed)
    if sample is not None and sample is not own:
        raise InputError("check_design: `sample` must be the checker's own sample of these "
                         "settings (checker_sample(problem, plants=..., seed=...))", key="sample")
    sample = own
    cnum, cden = controller_polynomials(design)
    models = sample.rational_models() if sample.has_rational_members else []
    if problem.sensor is not None:
        # the loop is P·C·H: closed-loop poles are those of the plant P·H in unity feedback
        models = [_with_sensor(m, problem.sensor) for m in models]
    dt = c.dt
    roots = [_to_s_plane(scaled_roots(cnum), dt), _to_s_plane(scaled_roots(cden), dt)]
    dm = problem.plant.disk()
    loop_models = models or ([dm[0]] if dm else [])
    plant_roots = scaled_roots_many([p for m in loop_models for p in (m.den, m.num)])
    if problem.plant.discrete_dt is not None:
        # a plant given in z: its roots are z-plane roots, refined at s = ln(z)/Ts
        plant_roots = [_to_s_plane(r, problem.plant.discrete_dt) for r in plant_roots]
    roots += plant_roots
    if refine:
        # lightly damped modes outside the grid are brought inside it
        wn = _damped_frequencies(roots)
        if wn.size:
            lo, hi = min(lo, wn.min() / 2), max(hi, wn.max() * 2)
    lo, hi = max(lo, limit[0]), min(hi, limit[1])
    if not lo < hi:
        raise InputError(f"nothing to check: the grid {lo:g}..{hi:g} rad/s is empty after "
                         "the limits of the data or the controller's sample time", key="check")
    omega = _with_band_ends(np.logspace(math.log10(lo), math.log10(hi), npts), specs,
                            problem.design_frequencies)
    if rng is not None:
        # the measured frequencies are the only points where a measured member is known
        # rather than interpolated: every one inside the grid is checked
        measured = problem.plant.measured_frequencies
        assert measured is not None, "a measured range comes from measured frequencies"
        omega = np.unique(np.concatenate([omega, measured[(measured >= omega[0])
                                                          & (measured <= omega[-1])]]))
    report(0.05, f"closed-loop stability of {sample.size} plants")
    stable, n_unstable, examples, method, cl_poles = _stability(
        problem, design, sample, models, cnum, cden, omega, executor)
    caveat = (measured_stability_caveat(problem, design, sample, omega, cnum, cden)
              if rng is not None else "")
    f_ok, f_note = _prefilter_stable(design)
    if not f_ok:
        stable, n_unstable = False, sample.size
        examples = [f_note] + list(examples)
    for z in cl_poles:
        roots.append(_to_s_plane(z, dt))
    if any(spec.band is None or spec.open_band for spec in specs):
        tails = asymptotic_tails(roots, omega[0], omega[-1], limit)
        if tails.size:
            notes.append(f"specs without a band (or with an open one) checked from "
                         f"{min(omega[0], tails[0]):.4g} to {max(omega[-1], tails[-1]):.4g} "
                         f"rad/s: {TAIL_FACTOR:g}× beyond every pole and zero of the loop, "
                         "where the responses are monotone")
            omega = np.unique(np.concatenate([omega, tails]))
    if refine:
        extra = refinement_frequencies(roots, omega[0], omega[-1])
        if extra.size:
            omega = np.unique(np.concatenate([omega, extra]))
    report(0.2, f"{sample.size} plants × {omega.size} frequencies")
    worst, arg = _worst_over(specs, design, sample, omega, executor, problem.sensor,
                             progress=lambda f: report(min(0.85, 0.2 + 0.65 * f),
                                                       f"{sample.size} plants × {omega.size} "
                                                       "frequencies"))
    for j in range(len(specs)):
        report(0.85 + 0.05 * j / max(len(specs), 1), f"zoom on the worst point of spec {j + 1}")
        omega, worst, arg = _zoom(j, specs[j], design, sample, omega, worst, arg, executor,
                                  sensor=problem.sensor)
    report(0.9, "margins and crossings")
    margins = _margin_results(problem, design, sample, omega, specs)
    results = []
    curves = {}
    for j, spec in enumerate(specs):
        label = spec.name or f"{spec.kind}[{j}]"
        if j in margins:
            unverified = _unverified_crossover(spec, limit)
            if unverified:
                results.append(SpecResult(spec.kind, label, float("nan"), float("nan"), "", -1,
                                          note=unverified))
                continue
            results.append(margins[j][0])
            curves[label] = margins[j][1]
            continue
        if spec.is_time_domain:
            # simulated on every member, not evaluated on the grid (:mod:`.timedomain`)
            from .timedomain import disturbance_step_evaluation

            report(0.93, f"time responses: {label}")
            ev = disturbance_step_evaluation(spec, design, sample, problem, cnum, cden)
            results.append(SpecResult(spec.kind, label, ev.excess_db, math.nan,
                                      ev.plant_label, ev.plant, note=ev.note,
                                      at_time=ev.at_time))
            continue
        if spec.is_eso and design.eso is None:
            results.append(SpecResult(spec.kind, label, float("nan"), float("nan"), "", -1,
                                      applicable=False, note="not applicable: the design has "
                                      "no ESO"))
            continue
        unverified = _unverified_band(spec, omega, limit)
        if spec.kind == "disturbance_rms":
            results.append(unverified and SpecResult(
                spec.kind, label, float("nan"), float("nan"), "", -1, note=unverified)
                or _rms_result(spec, label, design, sample, omega, problem.sensor))
            continue
        if unverified or np.all(np.isneginf(worst[j])):
            results.append(SpecResult(spec.kind, label, float("nan"), float("nan"), "", -1,
                                      note=unverified or "no checked frequency in its band "
                                      "(not verified)"))
            continue
        if spec.open_band and spec.band is not None:
            # an open band has no end to reach: say where the verification stopped
            open_note = (f"open band ω ≥ {spec.band[0]:g} rad/s: checked up to the grid end "
                         f"{omega[-1]:.4g} rad/s")
            notes.append(f"{label}: {open_note}")
        k = int(np.argmax(worst[j]))
        pi = int(arg[j, k])
        plant_label = ("nominal (centre of the disk)" if sample.kind == "disk"
                       and spec.evaluate == "nominal" else
                       "whole disk (exact)" if sample.kind == "disk" else
                       "spread over all plants" if spec.form == "spread" else
                       f"{sample.labels[pi]} (centre of its disk)" if spec.evaluate ==
                       "nominal" and sample.member_disk is not None else
                       f"disk around {sample.labels[pi]} (exact)"
                       if sample.member_disk is not None else sample.labels[pi])
        f_one = (spec.kind == "tracking" and spec.form == "bounds"
                  and design.prefilter is None)
        note = "; ".join(n for n in ("with F = 1" if f_one else "",
                                     open_note if spec.open_band else "") if n)
        ex, at_w = float(worst[j, k]), float(omega[k])
        if spec.steady_state is not None:
            # the limit ω → 0 that no grid reaches: evaluated exactly on every member
            e_ex, e_pi, e_note = _steady_state_excess(spec, sample, models, cnum, cden, dt,
                                                      problem.sensor)
            note = "; ".join(n for n in (note, e_note) if n)
            if e_ex > ex:
                ex, at_w, pi = e_ex, 0.0, e_pi
                plant_label = sample.labels[pi] if pi >= 0 else plant_label
        results.append(SpecResult(spec.kind, label, ex, at_w, plant_label, pi, note=note))
        curves[label] = (omega.copy(), worst[j].copy())
    report(0.97, "prefilter realisability")
    realisability = _prefilter_realisability(specs, design, sample, omega, limit, executor)
    report(1.0, "done")
    ok = stable and all(r.met for r in results)
    return Certificate(status=CheckStatus.PASS if ok else CheckStatus.FAIL, stable=stable,
                       unstable_plants=n_unstable, plants_checked=sample.size,
                       frequencies_checked=int(omega.size), specs=tuple(results),
                       unstable_examples=tuple(examples), stability_method=method,
                       omega_range=(float(omega[0]), float(omega[-1])), seed=int(seed),
                       notes=tuple(notes), prefilter_realisability=realisability,
                       stability_caveat=caveat,
                       curves=curves)


def _steady_state_excess(spec: Spec, sample: PlantSet, models, cnum, cden, dt,
                         sensor) -> tuple[float, int, str]:
    """Worst exact steady-state error of a ``steady_state_error`` spec over the members:
    (excess dB, member, note); see :func:`qftsynth.timespecs.steady_state_error`."""
    from ..timespecs import steady_state_error

    assert spec.steady_state is not None
    order, eps = spec.steady_state
    if not sample.has_rational_members:
        return -math.inf, -1, "exact e_ss not computed (no rational members)"
    errs = []
    zoh = sample
    if dt is not None and sample.sampling is None:
        # a discrete controller on a continuous problem: the limit of the sampled loop
        from ..sampling import Sampling

        try:
            zoh = sample.sampled(Sampling(float(dt)))
        except InputError as err:
            return -math.inf, -1, f"exact e_ss not computed ({err.reason})"
    if zoh.sampling is not None:
        import control

        for form, sysd, k in zoh.zoh_models():
            if form == "ss":
                tf = control.tf(sysd)
                nd, dd = np.asarray(tf.num[0][0], float), np.asarray(tf.den[0][0], float)
            else:
                nd, dd = sysd
            dd = np.concatenate([dd, np.zeros(k)]) if k else dd
            errs.append(steady_state_error(np.polymul(nd, cnum), np.polymul(dd, cden), order,
                                           dt))
    else:
        for m in models:
            errs.append(steady_state_error(np.polymul(m.num, cnum), np.polymul(m.den, cden),
                                           order, dt))
    e = np.array(errs)
    i = int(np.argmax(e))
    worst = float(e[i])
    with np.errstate(divide="ignore"):
        ex = float(20 * np.log10(worst / eps)) if worst > 0 else -math.inf
    return ex, i, f"exact e_ss ≤ {worst:.4g} over the members (bound {eps:g})"


def _require_sampled_design(problem: Problem, design: Design) -> None:
    """A sampled-data problem is checked on the sampled loop: C (and F) discrete, same Ts."""
    dt = problem.sampling.dt
    for key, f in (("controller", design.controller), ("prefilter", design.prefilter)):
        if f is None:
            continue
        if not f.is_discrete or abs(f.dt - dt) > 1e-9 * dt:
            have = "continuous" if not f.is_discrete else f"discrete with dt = {f.dt:g} s"
            raise InputError(f"the problem is sampled-data (dt = {dt:g} s): the design's "
                             f"{key} must be discrete with that sample time, it is {have} "
                             "(qftsynth compare discretises a continuous design by Tustin)",
                             key=f"{key}.dt")


def _rms_result(spec: Spec, label: str, design: Design, sample: PlantSet, omega: np.ndarray,
                sensor) -> SpecResult:
    """``disturbance_rms`` on the checker's own dense, refined grid (trapezoid quadrature of
    ``∫|D·S|² dω`` for the design and for the reference controller, :meth:`Spec.rms_ratio`);
    the excess is ``20·log10(ratio/bound)``."""
    if sample.kind == "disk" or sample.member_disk is not None:
        return SpecResult(spec.kind, label, float("nan"), float("nan"), "", -1,
                          note="not verified: disturbance_rms is evaluated on sampled plants, "
                               "not on disks")
    P = sample.response(omega)
    lr = loop_response(design, P, omega, _sensor_at(sensor, omega))
    ratio, at = spec.rms_ratio(P, lr.S, omega, sample.member_keys)
    bound = float(spec.bound.magnitude(np.array([1.0]))[0])
    with np.errstate(divide="ignore"):
        ex = 20 * np.log10(ratio / bound)
    ex = np.where(np.isnan(ex), np.inf, ex)
    k = int(np.argmax(ex))
    return SpecResult(spec.kind, label, float(ex[k]), float(at[k]), sample.labels[k], k,
                      note=f"RMS ratio {ratio[k]:.4g} (bound {bound:g}); at_omega is where "
                           "|D·S|² peaks")


# -- margins: the crossings of every loop ---------------------------------------------------

REFINE_ROUNDS = 6
"""Rounds of the crossing refinement; each shrinks a bracket by ``REFINE_POINTS + 1``."""
REFINE_POINTS = 7
TOUCH = 0.05
"""A grid extremum of ``ln|L|`` (or of the phase's distance from −180°, in rad) closer to 0
than this is refined, to find a touch of ``|L| = 1`` (of −180°) between grid points."""
MARGIN_BLOCK = 16
"""Loops refined together: a round evaluates the block on the union of its brackets' points."""
DELAY_PHASE_STEP = math.pi / 18
"""Largest phase step (10°) of a delay between the points of the phase-crossover grid."""


@dataclass(frozen=True)
class LoopCrossings:
    """The crossings of one loop ``L(jω)`` over a frequency range, refined on its response.

    Attributes
    ----------
    gain_omega, gain_phase_deg : ndarray
        Gain crossovers (``|L| = 1``), increasing, and ``∠L`` there (degrees, in (−180, 180]).
    phase_omega, phase_gain : ndarray
        Phase crossovers (``∠L = −180°`` mod 360°), increasing, and ``|L|`` there.
    omega_range : (float, float)
        The frequencies examined.
    above_at_start, above_at_end : bool
        ``|L| > 1`` at the lowest and at the highest of them.
    phase_floor : float
        Phase crossovers where ``|L|`` is below this were not resolved (0: all of them).
    """

    gain_omega: np.ndarray
    gain_phase_deg: np.ndarray
    phase_omega: np.ndarray
    phase_gain: np.ndarray
    omega_range: tuple[float, float]
    above_at_start: bool
    above_at_end: bool
    phase_floor: float = 0.0

    def gain_margin_db(self) -> tuple[float, float]:
        """``(GM, ω)``: the smallest ``|20·log10|L||`` over the phase crossovers (dB, the
        distance from ``|L| = 1`` either way, as python-control's ``stability_margins``) and
        where; ``(inf, nan)`` without a phase crossover."""
        if not self.phase_gain.size:
            return math.inf, math.nan
        with np.errstate(divide="ignore"):
            db = np.abs(20 * np.log10(self.phase_gain))
        i = int(np.argmin(db))
        return float(db[i]), float(self.phase_omega[i])

    def phase_margin_deg(self) -> tuple[float, float]:
        """``(PM, ω)``: the smallest distance of ``∠L`` from −180° (degrees, either way) over
        the gain crossovers and where; ``(inf, nan)`` without a gain crossover."""
        if not self.gain_phase_deg.size:
            return math.inf, math.nan
        pm = np.abs(np.remainder(self.gain_phase_deg, 360.0) - 180.0)
        i = int(np.argmin(pm))
        return float(pm[i]), float(self.gain_omega[i])

    def lowest_crossover(self) -> float:
        """The lowest frequency where ``|L|`` comes down to 1: the start of the range when
        ``|L| <= 1`` there already, ``inf`` when ``|L| > 1`` over the whole range."""
        if not self.above_at_start:
            return self.omega_range[0]
        return float(self.gain_omega[0]) if self.gain_omega.size else math.inf

    def highest_crossover(self) -> float:
        """The highest frequency where ``|L|`` comes down to 1 for the last time: the end of
        the range when ``|L| > 1`` there still, 0 when ``|L| <= 1`` over the whole range."""
        if self.above_at_end:
            return self.omega_range[1]
        return float(self.gain_omega[-1]) if self.gain_omega.size else 0.0


def loop_crossings(evaluate, omega: np.ndarray, L: np.ndarray | None = None, *,
                   phase_floor: float = 0.0) -> list[LoopCrossings]:
    """Gain and phase crossovers of a block of loops, refined on their responses.

    Sign changes of ``ln|L|`` (gain) and of the phase's signed distance from −180° (phase)
    between consecutive points of ``omega`` bracket the crossings; each bracket is narrowed by
    :data:`REFINE_ROUNDS` rounds of :data:`REFINE_POINTS` evaluations of the response (the
    root then by linear interpolation in ``ln ω``), so a crossing is located to about
    ``(REFINE_POINTS + 1)^-REFINE_ROUNDS`` of a grid step, not to the grid.  A grid extremum
    within :data:`TOUCH` of a crossing is refined as well, so that a loop touching ``|L| = 1``
    (or −180°) between two points is not missed.  The phase step between consecutive points
    must be below 180° where phase crossovers matter: the caller's grid resolves them (the
    checker adds points for delays, :func:`_margin_grid`).

    Parameters
    ----------
    evaluate : callable
        ``evaluate(w) -> ndarray (n_loops, w.size)``: the loops' responses at ``w`` (rad/s).
    omega : ndarray
        Increasing frequencies (rad/s).
    L : ndarray, optional
        ``evaluate(omega)``, when the caller holds it.
    phase_floor : float
        Phase crossovers where ``|L|`` is below it are dropped (``inf``: none are sought).

    Returns
    -------
    list of LoopCrossings
        One per loop (row of ``L``).
    """
    w = np.asarray(omega, dtype=float)
    L = np.atleast_2d(evaluate(w) if L is None else L)
    n = L.shape[0]
    with np.errstate(all="ignore"):
        # a zero of L on the grid (a notch on the axis) is ln|L| = -inf: below 1, no phase
        ok = np.isfinite(L)
        f = np.where(ok, np.log(np.abs(np.where(ok, L, 1.0))), np.nan)
        u = np.angle(-L)                               # ∠L − π wrapped: 0 at −180°
        d = np.angle(L[:, 1:] / L[:, :-1])             # principal phase step
    pair = ok[:, :-1] & ok[:, 1:]
    phase_pair = pair & (L[:, :-1] != 0) & (L[:, 1:] != 0)
    # brackets: (row, ω_lo, ω_hi, f_lo, f_hi, phase?, reference response, its u)
    rows: list[int] = []
    lo: list[float] = []
    hi: list[float] = []
    flo: list[float] = []
    fhi: list[float] = []
    isph: list[bool] = []
    ref: list[complex] = []
    uref: list[float] = []

    def add(r, a, b, fa, fb, ph, lr=1.0 + 0j, ur=0.0):
        for seq, x in zip((rows, lo, hi, flo, fhi, isph, ref, uref),
                          (r, a, b, fa, fb, ph, lr, ur)):
            seq.append(x)

    above = f > 0
    for r, k in zip(*np.nonzero(pair & (above[:, :-1] != above[:, 1:]))):
        add(r, w[k], w[k + 1], f[r, k], f[r, k + 1], False)
    find_phase = math.isfinite(phase_floor)
    if find_phase:
        v = u[:, :-1] + d
        big = np.maximum(np.abs(L[:, :-1]), np.abs(L[:, 1:])) >= phase_floor
        cross = phase_pair & big & (((u[:, :-1] <= 0) & (v > 0))
                                    | ((u[:, :-1] > 0) & (v <= 0)))
        for r, k in zip(*np.nonzero(cross)):
            add(r, w[k], w[k + 1], u[r, k], v[r, k], True, L[r, k], u[r, k])
    # touches between grid points: refine the grid extrema near a crossing
    windows = []
    if w.size >= 3:
        inner = ok[:, :-2] & ok[:, 1:-1] & ok[:, 2:]
        nonzero = phase_pair[:, :-1] & phase_pair[:, 1:]
        fm, f0, fp = f[:, :-2], f[:, 1:-1], f[:, 2:]
        peak = (f0 > fm) & (f0 > fp)
        dip = (f0 < fm) & (f0 < fp)
        near = inner & (np.abs(f0) < TOUCH) & (above[:, :-2] == above[:, 1:-1]) \
            & (above[:, 1:-1] == above[:, 2:]) & ((peak & ~above[:, 1:-1])
                                                 | (dip & above[:, 1:-1]))
        for r, k in zip(*np.nonzero(near)):
            windows.append((r, w[k], w[k + 2], bool(peak[r, k]), False, 1.0 + 0j, 0.0))
        if find_phase:
            um, u0 = u[:, 1:-1] - d[:, :-1], u[:, 1:-1]
            up = u0 + d[:, 1:]
            side = u0 > 0
            ppeak = (u0 > um) & (u0 > up)
            pdip = (u0 < um) & (u0 < up)
            near = nonzero & (np.abs(u0) < TOUCH) & ((um > 0) == side) & ((up > 0) == side) \
                & ((ppeak & ~side) | (pdip & side)) & (np.abs(L[:, 1:-1]) >= phase_floor)
            for r, k in zip(*np.nonzero(near)):
                windows.append((r, w[k], w[k + 2], bool(ppeak[r, k]), True, L[r, k + 1],
                                u[r, k + 1]))
    for r, a, b, fa, fb, ph, lr, ur in _touches(evaluate, windows, f, u, w):
        add(r, a, b, fa, fb, ph, lr, ur)
    rows_a = np.asarray(rows, dtype=np.int64)
    isph_a = np.asarray(isph, dtype=np.bool_)
    roots, at = _refine_brackets(evaluate, rows_a, np.asarray(lo, dtype=float),
                                 np.asarray(hi, dtype=float), np.asarray(flo, dtype=float),
                                 np.asarray(fhi, dtype=float), isph_a,
                                 np.asarray(ref, dtype=complex), np.asarray(uref, dtype=float))
    out = []
    first = np.array([f[r, np.flatnonzero(ok[r])[0]] if ok[r].any() else np.nan
                      for r in range(n)])
    last = np.array([f[r, np.flatnonzero(ok[r])[-1]] if ok[r].any() else np.nan
                     for r in range(n)])
    for r in range(n):
        g = (rows_a == r) & np.logical_not(isph_a)
        p = (rows_a == r) & isph_a
        og, ag = roots[g], at[g]
        op, ap = roots[p], at[p]
        if op.size and phase_floor > 0:
            keep = np.abs(ap) >= phase_floor
            op, ap = op[keep], ap[keep]
        gi, pi = np.argsort(og), np.argsort(op)
        out.append(LoopCrossings(
            gain_omega=og[gi], gain_phase_deg=np.degrees(np.angle(ag[gi])),
            phase_omega=op[pi], phase_gain=np.abs(ap[pi]),
            omega_range=(float(w[0]), float(w[-1])),
            above_at_start=bool(first[r] > 0), above_at_end=bool(last[r] > 0),
            phase_floor=float(phase_floor) if find_phase else math.inf))
    return out


def _crossing_values(Lw: np.ndarray, phase: np.ndarray, ref: np.ndarray, uref: np.ndarray
                     ) -> np.ndarray:
    """The function whose sign change is a crossing: ``ln|L|`` (gain) or the continuous
    distance of the phase from −180° (phase: ``uref + ∠(L/ref)``, valid inside the bracket
    of the reference point)."""
    with np.errstate(all="ignore"):
        g = np.log(np.abs(Lw))
        ph = uref + np.angle(Lw / ref)
    return np.where(phase, ph, g)


def _block_values(evaluate, rows: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``L`` of loop ``rows[i]`` at the points ``pts[i, :]``: one evaluation of the block on
    the union of the points."""
    flat = pts.ravel()
    grid, inv = np.unique(flat, return_inverse=True)
    Lg = np.atleast_2d(evaluate(grid))
    return Lg[np.repeat(rows, pts.shape[1]), inv].reshape(pts.shape)


def _refine_brackets(evaluate, rows, lo, hi, flo, fhi, phase, ref, uref):
    """Roots of the bracketed crossings and ``L`` there (see :func:`loop_crossings`)."""
    if not rows.size:
        return np.zeros(0), np.zeros(0, dtype=complex)
    lo, hi, flo, fhi = lo.copy(), hi.copy(), flo.copy(), fhi.copy()
    t = np.arange(1, REFINE_POINTS + 1) / (REFINE_POINTS + 1)
    for _ in range(REFINE_ROUNDS):
        pts = lo[:, None] * (hi / lo)[:, None] ** t[None, :]
        vals = _crossing_values(_block_values(evaluate, rows, pts), phase[:, None],
                                ref[:, None], uref[:, None])
        F = np.column_stack([flo, vals, fhi])
        X = np.column_stack([lo, pts, hi])
        up = np.where(np.isfinite(F), F > 0, F[:, :1] > 0)
        change = up[:, :-1] != up[:, 1:]
        j = np.argmax(change, axis=1)
        found = change[np.arange(j.size), j]
        j = np.where(found, j, 0)
        sel = np.arange(j.size)
        nlo, nhi = X[sel, j], X[sel, j + 1]
        nflo, nfhi = F[sel, j], F[sel, j + 1]
        good = found & np.isfinite(nflo) & np.isfinite(nfhi)
        lo, hi = np.where(good, nlo, lo), np.where(good, nhi, hi)
        flo, fhi = np.where(good, nflo, flo), np.where(good, nfhi, fhi)
    with np.errstate(all="ignore"):
        frac = np.clip(flo / (flo - fhi), 0.0, 1.0)
    frac = np.where(np.isfinite(frac), frac, 0.5)
    roots = lo * (hi / lo) ** frac
    at = _block_values(evaluate, rows, roots[:, None])[:, 0]
    return roots, at


def _touches(evaluate, windows, f, u, w):
    """Brackets of crossings hidden between grid points: each window ``[ω_{k−1}, ω_{k+1}]``
    around a grid extremum near a crossing is narrowed onto the extremum; when it passes the
    crossing, its two sides are brackets."""
    if not windows:
        return []
    rows = np.array([x[0] for x in windows], dtype=int)
    a = np.array([x[1] for x in windows])
    b = np.array([x[2] for x in windows])
    peak = np.array([x[3] for x in windows])
    phase = np.array([x[4] for x in windows])
    ref = np.array([x[5] for x in windows], dtype=complex)
    uref = np.array([x[6] for x in windows])
    a0, b0 = a.copy(), b.copy()
    sign = np.where(peak, 1.0, -1.0)
    best_w, best_f = np.sqrt(a * b), np.full(a.size, -np.inf)
    t = np.arange(1, REFINE_POINTS + 1) / (REFINE_POINTS + 1)
    for _ in range(REFINE_ROUNDS):
        pts = a[:, None] * (b / a)[:, None] ** t[None, :]
        vals = sign[:, None] * _crossing_values(_block_values(evaluate, rows, pts),
                                                phase[:, None], ref[:, None], uref[:, None])
        vals = np.where(np.isfinite(vals), vals, -np.inf)
        j = np.argmax(vals, axis=1)
        sel = np.arange(j.size)
        better = vals[sel, j] > best_f
        best_f = np.where(better, vals[sel, j], best_f)
        best_w = np.where(better, pts[sel, j], best_w)
        X = np.column_stack([a, pts, b])
        a, b = X[sel, j], X[sel, j + 2]
    out = []
    for i in range(rows.size):
        fk = sign[i] * best_f[i]
        if (peak[i] and fk > 0) or (not peak[i] and fk <= 0):
            r = int(rows[i])
            ka, kb = int(np.searchsorted(w, a0[i])), int(np.searchsorted(w, b0[i]))
            base = u[r] if phase[i] else f[r]
            fa = base[ka] if not phase[i] else uref[i] + float(np.angle(
                np.exp(1j * (u[r, ka] - uref[i]))))
            fb = base[kb] if not phase[i] else uref[i] + float(np.angle(
                np.exp(1j * (u[r, kb] - uref[i]))))
            out.append((r, a0[i], best_w[i], fa, fk, bool(phase[i]), ref[i], uref[i]))
            out.append((r, best_w[i], b0[i], fk, fb, bool(phase[i]), ref[i], uref[i]))
    return out


def _with_band_ends(omega: np.ndarray, specs, design_frequencies) -> np.ndarray:
    """``omega`` plus the design frequencies and the finite ends of every spec's band that lie
    inside it.

    A spec often peaks at an end of its band (a tracking bound that stops where the loop is
    still rising), where the refinement around interior peaks does not look: a log grid alone
    steps over such an end (by 0.011 dB on a new user's two-degree-of-freedom problem, whose
    worst tracking excess sat at the band's end, 5 rad/s, between grid points)."""
    ends = [w for spec in specs if getattr(spec, "band", None) is not None for w in spec.band]
    extra = np.array([float(w) for w in [*design_frequencies, *ends]
                      if math.isfinite(w) and omega[0] < w < omega[-1]])
    return np.unique(np.concatenate([omega, extra])) if extra.size else omega


def _loop_block(design: Design, sample: PlantSet, idx: np.ndarray, sensor):
    """``evaluate(w)``: the loops ``P_i·C·H`` of the members ``idx`` at ``w``."""
    def evaluate(w: np.ndarray) -> np.ndarray:
        w = np.asarray(w, dtype=float)
        P = sample.response(w, idx)
        lr = loop_response(design, P, w, _sensor_at(sensor, w),
                           sampled=sample.sampling is not None)
        H = _sensor_at(sensor, w)
        with np.errstate(all="ignore"):
            return lr.C_total * P * (1.0 if H is None else H[None, :])

    return evaluate


def _margin_grid(omega: np.ndarray, L: np.ndarray, delay: float, floor: float) -> np.ndarray:
    """The checker's grid plus, for a delayed loop, points at most :data:`DELAY_PHASE_STEP` of
    delay phase apart wherever some loop of the block has ``|L| >= floor``, so that every
    phase crossover that matters lies in a bracket of its own."""
    if delay <= 0 or not math.isfinite(floor):
        return omega
    with np.errstate(invalid="ignore"):
        big = np.flatnonzero(np.any(np.abs(L) >= floor, axis=0))
    if not big.size:
        return omega
    top = omega[min(int(big[-1]) + 1, omega.size - 1)]
    step = DELAY_PHASE_STEP / delay
    n = int(min(math.ceil((top - omega[0]) / step) + 1, 400_000))
    return np.unique(np.concatenate([omega, np.linspace(omega[0], top, max(n, 2))]))


def _member_delays(sample: PlantSet, sensor) -> float:
    """The largest loop delay of the sample's members (s): plant delay plus the sensor's."""
    extra = float(sensor.rational()[2]) if sensor is not None else 0.0
    if not sample.has_rational_members:
        return extra
    return max((m.delay for m in sample.rational_models()), default=0.0) + extra


def _sample_crossings(problem: Problem, design: Design, sample: PlantSet, omega: np.ndarray,
                      phase_floor: float) -> list[LoopCrossings]:
    """:func:`loop_crossings` of every member of the checker's sample."""
    delay = _member_delays(sample, problem.sensor)
    out: list[LoopCrossings] = []
    for r in chunks(sample.size, MARGIN_BLOCK):
        idx = np.arange(r.start, r.stop)
        evaluate = _loop_block(design, sample, idx, problem.sensor)
        L = evaluate(omega)
        grid = _margin_grid(omega, L, delay, phase_floor)
        if grid.size != omega.size:
            L = evaluate(grid)
        out.extend(loop_crossings(evaluate, grid, L, phase_floor=phase_floor))
    return out


def _margin_results(problem: Problem, design: Design, sample: PlantSet, omega: np.ndarray,
                    specs: Sequence[Spec]) -> dict[int, tuple[SpecResult, tuple]]:
    """The result and excess curve of every margin and crossover spec (by spec index).

    The crossings of every sampled loop are found once (:func:`loop_crossings`).  Phase
    crossovers are sought only with a gain margin spec; for a loop with a delay, whose phase
    turns without end, they are resolved wherever ``|L| >= 1/(10·g)`` for the largest
    required margin ``g`` (a crossover below that has ten times the margin asked for).
    """
    margin = [(j, s) for j, s in enumerate(specs) if s.is_margin]
    if not margin:
        return {}
    gms = [float(s.value) for _, s in margin if s.kind == "gain_margin" and s.value]
    delayed = _member_delays(sample, problem.sensor) > 0
    floor = (1.0 / (10.0 * max(gms)) if delayed else 0.0) if gms else math.inf
    cross = _sample_crossings(problem, design, sample, omega, floor)
    members = sample.member_keys
    out = {}
    for j, spec in margin:
        label = spec.name or f"{spec.kind}[{j}]"
        out[j] = _margin_result(spec, label, cross, sample, members, floor)
    return out


def _margin_result(spec: Spec, label: str, cross: list[LoopCrossings], sample: PlantSet,
                   members: np.ndarray, floor: float) -> tuple[SpecResult, tuple]:
    """One margin or crossover spec over the sample: per member the excess in dB (and in the
    spec's unit), the worst member and the curve of excess at each member's crossing."""
    n = len(cross)
    ex_db = np.full(n, -math.inf)
    ex_nat = np.full(n, -math.inf)
    value = np.full(n, math.nan)
    at = np.full(n, math.nan)
    detail = [""] * n
    g_db = 20 * math.log10(spec.value) if spec.kind == "gain_margin" else math.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        if spec.kind == "gain_margin":
            for i, c in enumerate(cross):
                gm, w = c.gain_margin_db()
                value[i], at[i] = gm, w
                ex_db[i] = ex_nat[i] = g_db - gm
            unit = "dB"
        elif spec.kind == "phase_margin":
            for i, c in enumerate(cross):
                pm, w = c.phase_margin_deg()
                value[i], at[i] = pm, w
                ex_nat[i] = spec.value - pm
                ex_db[i] = 20 * math.log10(spec.value / pm) if pm > 0 else math.inf
            unit = "deg"
        else:
            unit = "rad/s"
            lower, upper = spec.crossover.for_members(members, n)
            for i, c in enumerate(cross):
                wl, wh = c.lowest_crossover(), c.highest_crossover()
                e_lo = 20 * math.log10(lower[i] / wl) if lower[i] > 0 else -math.inf
                has_hi = math.isfinite(upper[i])
                e_hi = 20 * math.log10(wh / upper[i]) if has_hi and wh > 0 else -math.inf
                if lower[i] > 0 and (not has_hi or e_lo >= e_hi):
                    ex_db[i], value[i], at[i] = e_lo, wl, wl
                    ex_nat[i] = lower[i] - wl if lower[i] > 0 else -math.inf
                    detail[i] = (f"lowest gain crossover ω_c = {wl:.5g} rad/s (bound ≥ "
                                 f"{lower[i]:g})" + ("; |L| <= 1 already at the lowest "
                                                     "checked frequency" if not
                                                     c.above_at_start else ""))
                else:
                    ex_db[i], value[i], at[i] = e_hi, wh, wh
                    ex_nat[i] = wh - upper[i]
                    detail[i] = (f"highest gain crossover ω_c = {wh:.5g} rad/s (bound ≤ "
                                 f"{upper[i]:g})" + ("; |L| > 1 still at the highest "
                                                     "checked frequency" if c.above_at_end
                                                     else ""))
    ex_db = np.where(np.isnan(ex_db), math.inf, ex_db)
    i = int(np.argmax(ex_db))
    c = cross[i]
    if spec.kind == "gain_margin":
        if math.isfinite(value[i]):
            k = int(np.argmin(np.abs(c.phase_omega - at[i])))
            side = " (a gain-reduction margin: |L| > 1 there)" if c.phase_gain[k] > 1 else ""
            note = (f"gain margin {10 ** (value[i] / 20):.5g} ({value[i]:.3f} dB) at ω = "
                    f"{at[i]:.5g} rad/s{side}, bound {spec.value:g} ({g_db:.3f} dB): excess "
                    f"{ex_nat[i]:+.3f} dB")
        else:
            note = ("no phase crossover" + (f" with |L| ≥ {floor:.3g}" if floor > 0 else "")
                    + " on the checked grid: gain margin "
                    + (f"above {-20 * math.log10(floor):.2f} dB (phase crossovers of the "
                       "delayed loop are resolved down to that |L|)" if floor > 0
                       else "unbounded"))
    elif spec.kind == "phase_margin":
        note = (f"phase margin {value[i]:.3f}° at ω_c = {at[i]:.5g} rad/s, bound "
                f"{spec.value:g}°: excess {ex_nat[i]:+.3f}° (the dB column is "
                f"20·log10({spec.value:g}/{value[i]:.3f}))" if math.isfinite(value[i]) else
                "no gain crossover on the checked grid: phase margin unbounded")
    else:
        note = (f"{detail[i]}: excess {ex_nat[i]:+.4g} rad/s (the dB column is the "
                "frequency ratio, 20·log10(bound/ω_c) or 20·log10(ω_c/bound))"
                if detail[i] else "no gain crossover bound applies")
    result = SpecResult(spec.kind, label, float(ex_db[i]),
                        float(at[i]) if math.isfinite(at[i]) else math.nan,
                        sample.labels[i], i, note=note, value=float(value[i]),
                        excess=float(ex_nat[i]), unit=unit)
    keep = np.isfinite(at) & np.isfinite(ex_db)
    order = np.argsort(at[keep], kind="stable")
    curve = (at[keep][order], ex_db[keep][order])
    return result, curve


def _prefilter_realisability(specs: Sequence[Spec], design: Design, sample: PlantSet,
                             omega: np.ndarray, limit: tuple[float, float],
                             executor: Executor) -> tuple[RealisabilityResult, ...]:
    """The spread condition of every tracking-bounds spec, for a design without a prefilter.

    Evaluated on the checker's own plant sample and grid (with the same zoom into the worst
    frequency) as the spread form of the same spec; see :class:`RealisabilityResult`.
    """
    if design.prefilter is not None:
        return ()
    out = []
    for j, spec in enumerate(specs):
        if spec.kind != "tracking" or spec.form != "bounds":
            continue
        label = spec.name or f"{spec.kind}[{j}]"
        if spec.lower is None or spec.upper is None:
            out.append(RealisabilityResult(label, -math.inf, math.nan, math.inf,
                                           note="one-sided bound: a prefilter gain meets it"))
            continue
        unverified = _unverified_band(spec, omega, limit)
        if unverified:
            out.append(RealisabilityResult(label, math.nan, math.nan, math.nan,
                                           note=unverified))
            continue
        spread = Spec("tracking", lower=spec.lower, upper=spec.upper, form="spread",
                      band=spec.band, name=label)
        worst, arg = _worst_over([spread], design, sample, omega, executor)
        w, worst, arg = _zoom(0, spread, design, sample, omega, worst, arg, executor)
        if np.all(np.isneginf(worst[0])):
            out.append(RealisabilityResult(label, math.nan, math.nan, math.nan,
                                           note="no checked frequency in its band"))
            continue
        k = int(np.argmax(worst[0]))
        ex = float(worst[0, k])
        out.append(RealisabilityResult(label, ex, float(w[k]), -ex / 2))
    return tuple(out)


def _with_sensor(m: RationalModel, sensor) -> RationalModel:
    """The loop plant ``P·H`` of a member and the sensor (delays add)."""
    hn, hd, hdelay = sensor.rational()
    ss = None
    if m.ss is not None:
        import control

        ss = m.ss * control.ss(control.tf(hn, hd))
    return RationalModel(np.polymul(m.num, hn), np.polymul(m.den, hd), m.delay + hdelay, ss)


def _validate_overrides(points, plants, seed, lo, hi) -> None:
    """The same limits as the problem file's ``[check]``, for API and CLI overrides."""
    for name, v, ok in (("points", points, lambda v: 10 <= v <= 200_000),
                        ("plants", plants, lambda v: 0 <= v <= 1_000_000),
                        ("seed", seed, lambda v: v >= 0)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not ok(v):
            raise InputError(f"invalid value {v!r}", key=f"check.{name}")
    if not (0 < lo < hi and math.isfinite(hi)):
        raise InputError(f"invalid frequency range {lo!r}..{hi!r}", key="check")


def _to_s_plane(roots: np.ndarray, dt: float | None) -> np.ndarray:
    """z-plane roots of a sampled system as s-plane roots, s = ln(z)/Ts."""
    if dt is None:
        return roots
    z = roots[np.abs(roots) > 0]
    return np.log(z.astype(complex)) / dt


def _damped_frequencies(roots) -> np.ndarray:
    r = np.concatenate([np.asarray(x, dtype=complex).ravel() for x in roots]) if roots \
        else np.zeros(0, dtype=complex)
    r = r[np.isfinite(r) & (r.imag > 0)]
    wn = np.abs(r)
    return wn[(wn > 0) & (np.abs(r.real) / np.maximum(wn, 1e-300) < 0.3)]


def _unverified_band(spec: Spec, omega: np.ndarray, limit: tuple[float, float]) -> str:
    """Why part of a spec's band could not be checked (sample time, measured range), or ''."""
    if spec.band is None:
        return ""
    lo, hi = spec.band
    if spec.open_band and lo < omega[-1]:
        # checked from lo to the grid end, which the certificate states (see check_design)
        hi = omega[-1]
    if hi > omega[-1] * (1 + 1e-9) or (lo > 0 and lo < omega[0] * (1 - 1e-9)):
        return (f"band {lo:g}..{hi:g} rad/s reaches beyond what can be checked "
                f"({omega[0]:.4g}..{omega[-1]:.4g} rad/s): not verified")
    return ""


def _unverified_crossover(spec: Spec, limit: tuple[float, float]) -> str:
    """Why a crossover bound cannot be checked (it lies outside the measured data, or above
    0.8·π/Ts of a discrete controller), or ''."""
    cb = spec.crossover
    if cb is None:
        return ""
    bad = [x for x in (cb.lower or ()) if x < limit[0] * (1 - 1e-9)] + \
        [x for x in (cb.upper or ()) if x > limit[1] * (1 + 1e-9)]
    if not bad:
        return ""
    return (f"crossover bound {bad[0]:g} rad/s lies outside what can be checked "
            f"({limit[0]:.4g}..{limit[1]:.4g} rad/s): not verified")


def _prefilter_stable(design: Design) -> tuple[bool, str]:
    """The prefilter sits outside the loop: its own poles must be stable."""
    f = design.prefilter
    if f is None:
        return True, ""
    poles = scaled_roots(np.array(f.den))
    ok = poles_stable(poles, dt=f.dt)
    return ok, "" if ok else "prefilter F has unstable poles"


def _member_poles(args) -> list[np.ndarray]:
    models, cnum, cden, dt = args
    # members without a state space: roots of den_P·den_C + num_P·num_C, solved together
    plain = [i for i, m in enumerate(models)
             if dt is None and m.ss is None and not _ill_posed(m, cnum, cden)]
    chars = [_characteristic(models[i].num, models[i].den, cnum, cden) for i in plain]
    batched = dict(zip(plain, scaled_roots_many(chars)))
    return [batched[i] if i in batched else closed_loop_poles(m, cnum, cden, dt=dt)
            for i, m in enumerate(models)]


def _stability(problem: Problem, design: Design, sample: PlantSet, models, cnum, cden,
               omega: np.ndarray, executor: Executor = SERIAL):
    """Stability verdict: (stable, count, example labels, method, closed-loop pole arrays)."""
    dt = design.controller.dt
    unstable: list[int] = []
    poles: list[np.ndarray] = []
    if sample.kind == "disk":
        p0, wgt, mode = sample.disk()
        loop_p0 = p0 if problem.sensor is None else _with_sensor(p0, problem.sensor)
        poles.append(closed_loop_poles(loop_p0, cnum, cden, dt=dt))
        nominal_ok = poles_stable(poles[0], dt=dt)
        w = np.logspace(math.log10(omega[0]) - 2, math.log10(omega[-1]) + 2, 4000)
        w = np.unique(np.concatenate([w, omega]))
        H = _sensor_at(problem.sensor, w)
        lr = loop_response(design, p0.frequency_response(w)[None, :], w, H)
        W = np.abs(wgt.frequency_response(w))
        h = 1.0 if H is None else np.abs(H)
        rs = W * np.abs(lr.T[0] if mode == "multiplicative" else lr.C_total[0] * lr.S[0] * h)
        robust = bool(np.max(rs) < 1.0)
        n_bad = (0 if nominal_ok else 1) + (0 if robust else sample.size - 1)
        ex = [] if robust else [f"robust stability fails: max |W·{'T0' if mode == 'multiplicative' else 'C·S0'}| = "
                                f"{np.max(rs):.3g} at ω = {w[int(np.argmax(rs))]:.3g} rad/s"]
        if not nominal_ok:
            ex.insert(0, "nominal")
        return nominal_ok and robust, n_bad, ex, (
            "nominal closed-loop poles + robust stability |W·T0| < 1 (multiplicative) / "
            "|W·C·S0| < 1 (additive)"), poles
    if sample.sampling is not None:
        return _sampled_stability(sample, models, cnum, cden, dt)
    if sample.has_rational_members:
        method = "closed-loop poles" + (" (discrete, ZOH plant)" if dt else "")
        rational = [i for i, m in enumerate(models) if not (m.delay and dt is None)]
        blocks = [rational[r.start:r.stop] for r in chunks(len(rational), 256)]
        results = parallel_map(_member_poles, [([models[i] for i in b], cnum, cden, dt)
                                               for b in blocks], executor)
        for b, pls in zip(blocks, results):
            for i, pl in zip(b, pls):
                poles.append(pl)
                if not poles_stable(pl, dt=dt):
                    unstable.append(i)
        delayed = [i for i, m in enumerate(models) if m.delay and dt is None]
        if delayed:
            method = "closed-loop poles; Nyquist winding for delayed members"
            ctl = _ControllerRoots.of(cnum, cden)
            unstable.extend(_nyquist_unstable_members(sample, models, delayed, cnum, cden,
                                                      ctl, problem.sensor))
        if sample.member_disk is not None:
            bad, peaks = _member_disks_robust(design, sample, omega, problem.sensor)
            method += (" + robust stability of the disk around every member, |W·T_i| < 1 "
                       "(multiplicative) / |W·C·S_i| < 1 (additive)")
            unstable = sorted(set(unstable) | set(bad))
            examples = [f"{sample.labels[i]}: robust stability of its disk fails ({peaks[i]})"
                        if i in peaks else sample.labels[i] for i in unstable[:10]]
            return not unstable, len(unstable), examples, method, poles
        unstable.sort()
    else:
        method = ("Nyquist winding count on the measured grid (measured plants assumed to have "
                  "no right-half-plane poles; integrators estimated from the low-frequency "
                  "phase)")
        P = sample.response(omega)
        H = _sensor_at(problem.sensor, omega)
        lr = loop_response(design, P, omega, H)
        L = lr.C_total * P * (1.0 if H is None else H[None, :])
        bad, undecided = measured_loop_verdicts(L, P, omega, cnum, cden,
                                                problem.plant.measured_frequencies)
        unstable = [int(i) for i in np.flatnonzero(bad)]
        notes_frd = [f"{sample.labels[i]}: Nyquist test undecided ({why})"
                     for i, why in enumerate(undecided) if why]
        if notes_frd:
            examples = notes_frd[:10]
            return False, len(unstable), examples, method, poles
    examples = [sample.labels[i] for i in unstable[:10]]
    return not unstable, len(unstable), examples, method, poles


def _sampled_stability(sample: PlantSet, models, cnum, cden, dt: float):
    """Discrete closed-loop poles of every member of a sampled-data problem.

    Low-order members: roots of ``den_d·z^k·den_C + num_d·num_C`` from the ZOH discretisation
    of the plant set (:meth:`~qftsynth.plants.PlantSet.zoh_models`); members with a state
    space: eigenvalues of the discrete state-space loop (:func:`closed_loop_poles`).
    """
    unstable: list[int] = []
    poles: list[np.ndarray] = []
    for i, (form, sysd, k) in enumerate(sample.zoh_models()):
        if form == "tf":
            den = np.concatenate([sysd[1], np.zeros(k)]) if k else sysd[1]
            pl = scaled_roots(_characteristic(sysd[0], den, cnum, cden))
        else:
            pl = closed_loop_poles(models[i], cnum, cden, dt=dt)
        poles.append(pl)
        if not poles_stable(pl, dt=dt):
            unstable.append(i)
    method = ("discrete closed-loop poles of the loop P(z)·C(z) of the plant given in z "
              "(every member)" if sample.discrete_dt is not None else
              "discrete closed-loop poles of the ZOH-sampled loop (every member)")
    return not unstable, len(unstable), [sample.labels[i] for i in unstable[:10]], method, poles


def _member_disks_robust(design: Design, sample: PlantSet, omega: np.ndarray, sensor=None):
    """Members whose whole disk is not stabilised: the small-gain condition around each.

    With member ``i``'s own loop stable, every plant of its disk gives a stable loop iff
    ``|W·T_i| < 1`` (multiplicative) or ``|W·C·S_i| < 1`` (additive) at every frequency; it is
    tested on a grid two decades wider than the checked one on each side.
    """
    assert sample.member_disk is not None
    wgt, mode = sample.member_disk
    w = np.logspace(math.log10(omega[0]) - 2, math.log10(omega[-1]) + 2, 4000)
    w = np.unique(np.concatenate([w, omega]))
    W = np.abs(wgt.frequency_response(w))
    H = _sensor_at(sensor, w)
    bad: list[int] = []
    peaks: dict[int, str] = {}
    for r in chunks(sample.size, 256):
        idx = np.arange(r.start, r.stop)
        lr = loop_response(design, sample.response(w, idx), w, H)
        # an additive ΔP enters the loop through C and H: |W·C·H·S| < 1
        q = lr.T if mode == "multiplicative" else lr.C_total * lr.S * (1.0 if H is None else H)
        with np.errstate(invalid="ignore"):
            rs = W[None, :] * np.abs(q)
        rs = np.where(np.isnan(rs), np.inf, rs)
        for i, row in zip(idx, rs):
            k = int(np.argmax(row))
            if not row[k] < 1.0:
                bad.append(int(i))
                peaks[int(i)] = (f"max |W·{'T' if mode == 'multiplicative' else 'C·S'}| = "
                                 f"{row[k]:.3g} at ω = {w[k]:.3g} rad/s")
    return bad, peaks


def measured_loop_verdicts(L: np.ndarray, P: np.ndarray, omega: np.ndarray,
                           cnum: np.ndarray, cden: np.ndarray,
                           measured: np.ndarray | None = None) -> tuple[np.ndarray, list[str]]:
    """Closed-loop stability of measured plants by the Nyquist winding on their grid.

    Parameters
    ----------
    L : ndarray of complex, shape (members, n_freq)
        The loops ``P_i·C·H`` on ``omega``.
    P : ndarray of complex, shape (members, n_freq)
        The plants' responses (their integrators are read from the low-frequency slope).
    omega : ndarray
    cnum, cden : ndarray
        The controller (its right-half-plane poles and integrators enter the count).
    measured : ndarray, optional
        The measured frequencies (those of ``omega`` where the data are known).  Between two
        of them a member is interpolated along the shorter arc of its phase, so its winding
        there is fixed by the data only when its phase moves by less than π/2 from one
        measured point to the next or the loop is small there (the rule
        :func:`nyquist_unstable_count` applies to its own grid); otherwise the count is
        undecided (:func:`_measured_phase_step`).

    Returns
    -------
    unstable : ndarray of bool
        Members not proved stable: an unstable count, or a count the data cannot decide
        (measured plants are assumed to have no right-half-plane poles).
    undecided : list of str
        Why the count could not be made, per member ('' where it was).
    """
    c_rhp, c_origin = _rhp_and_origin(cnum, cden)
    bad = np.zeros(L.shape[0], dtype=bool)
    undecided = []
    at = (np.flatnonzero(np.isin(omega, measured)) if measured is not None
          else np.zeros(0, dtype=int))
    for i in range(L.shape[0]):
        k_p = _low_frequency_integrators(P[i], omega)
        why = _nyquist_undecidable(L[i], k_p + c_origin)
        if not why and at.size > 1:
            why = _measured_phase_step(L[i], P[i], omega, at)
        undecided.append(why)
        if why:
            bad[i] = True
            continue
        z = nyquist_unstable_count(L[i], omega, open_rhp=c_rhp, integrators=c_origin + k_p)
        bad[i] = not (np.isfinite(z) and abs(z) < 0.25)
    return bad, undecided


def measured_stability_caveat(problem: Problem, design: Design, sample: PlantSet,
                              omega: np.ndarray, cnum: np.ndarray, cden: np.ndarray) -> str:
    """What the checker can and cannot certify about closed-loop stability of measured plants.

    The data of a measured (FRD) set stop at finite frequencies, so there is no pole check and
    no complete Nyquist count: the count on the measured band (:func:`measured_loop_verdicts`)
    assumes no right-half-plane plant poles and a loop that encircles nothing outside the
    band.  The text says so, counts the members whose count the data cannot even make (the
    loop is not small at the top of the band, or not large at its bottom with integrators),
    and names controller poles or zeros outside the band, whose phase the count does not see.

    Parameters
    ----------
    problem : Problem
    design : Design
    sample : PlantSet
        The checker's sample (measured members).
    omega : ndarray
        The checker's grid (inside the measured band).
    cnum, cden : ndarray
        The controller.

    Returns
    -------
    str
        The caveat, starting "magnitude specs checked on the measured grid only".
    """
    P = sample.response(omega)
    H = _sensor_at(problem.sensor, omega)
    lr = loop_response(design, P, omega, H)
    L = lr.C_total * P * (1.0 if H is None else H[None, :])
    bad, undecided = measured_loop_verdicts(L, P, omega, cnum, cden,
                                            problem.plant.measured_frequencies)
    n = sample.size
    n_open = sum(1 for why in undecided if why)
    n_unstable = int(np.sum(bad)) - n_open
    lo, hi = float(omega[0]), float(omega[-1])
    head = f"magnitude specs checked on the measured grid only ({lo:.4g}..{hi:.4g} rad/s)"
    premise = ("no right-half-plane plant poles and no encirclement of -1 outside the measured "
               "band (the data do not reach ω→0/∞)")
    if n_open:
        why = next(w for w in undecided if w)
        parts = [f"{head}; closed-loop stability not certified: {n_open} of the {n} members' "
                 f"Nyquist counts are undecided (e.g. {why})"]
        if n_unstable:
            parts.append(f"{n_unstable} counted unstable")
        if n_open < n:
            parts.append(f"the other {n - n_open} counts assume {premise}")
    elif n_unstable:
        parts = [f"{head}; closed-loop stability not certified: {n_unstable} of the {n} "
                 f"members counted unstable; the counts assume {premise}"]
    else:
        counts = (f"the Nyquist counts of all {n} members find no unstable closed-loop pole, "
                  "but they assume" if n > 1 else "the Nyquist count of the one member finds "
                  "no unstable closed-loop pole, but it assumes")
        parts = [f"{head}; closed-loop stability not proved: {counts} {premise}"]
    # the controller's own corner frequencies (s-plane, integrators left out): outside the
    # band its phase still moves where the count sees no data
    roots = _to_s_plane(np.concatenate([scaled_roots(cnum), scaled_roots(cden)]),
                        design.controller.dt)
    mag = np.abs(roots)
    mag = mag[mag > 1e-12 * max(1.0, float(np.max(mag, initial=0.0)))]
    below, above = mag[mag < lo], mag[mag > hi]
    if below.size:
        parts.append(f"the controller has poles or zeros below the data (slowest "
                     f"{below.min():.4g} rad/s), so the loop at {lo:.4g} rad/s is not the ω→0 "
                     "asymptote the count takes it for")
    if above.size:
        parts.append(f"the controller has poles or zeros above the data (fastest "
                     f"{above.max():.4g} rad/s), whose effect there the count does not see")
    return "; ".join(parts)


def _low_frequency_integrators(P: np.ndarray, omega: np.ndarray) -> int:
    """Integrators of a measured response from its low-frequency slope (−20 dB/dec each)."""
    n = max(2, omega.size // 20)
    slope = np.polyfit(np.log10(omega[:n]), 20 * np.log10(np.abs(P[:n])), 1)[0]
    return int(max(0, round(-slope / 20.0)))


def _measured_phase_step(L: np.ndarray, P: np.ndarray, omega: np.ndarray,
                         at: np.ndarray) -> str:
    """Why the data do not fix the winding of ``1 + L`` between two measured points, or ''.

    Between two measured points the checker's grid interpolates a member along the shorter
    arc of its phase, and the count inherits that choice.  Where the member's phase steps by
    more than π/2 from one measured point to the next (low-coherence data, a mode between two
    points) the other way round is as consistent with the data; where the loop is not small
    there (|L| ≥ 0.5 at either point, the level the count needs at the top of the data), it
    moves ``1 + L`` round −1 the other way and changes the count by a turn.  The controller
    cannot settle it: its own phase is known exactly on the dense grid, the plant's is not.
    """
    step = np.abs(np.angle(P[at][1:] / P[at][:-1]))
    big = np.maximum(np.abs(L[at][1:]), np.abs(L[at][:-1])) >= 0.5
    risky = np.flatnonzero((step > np.pi / 2) & big)
    if not risky.size:
        return ""
    j = int(risky[np.argmax(step[risky])])
    return (f"the measured phase steps by {math.degrees(step[j]):.0f}° between "
            f"{omega[at[j]]:.4g} and {omega[at[j + 1]]:.4g} rad/s where |L| ≥ 0.5 "
            f"({risky.size} such steps): the data do not fix the winding there")


def _nyquist_undecidable(L: np.ndarray, integrators: int) -> str:
    """Why the sampled Nyquist plot cannot decide stability, or '' when it can.

    The winding count needs the loop small where the data end (the rest of the plot cannot
    encircle −1) and, with integrators, large where they begin (the indentation is then a
    large arc).
    """
    if abs(L[-1]) > 0.5:
        return f"|L| = {abs(L[-1]):.3g} at the highest measured frequency, not ≪ 1"
    if integrators and abs(L[0]) < 2:
        return f"|L| = {abs(L[0]):.3g} at the lowest measured frequency, not ≫ 1"
    return ""


@dataclass(frozen=True)
class _ControllerRoots:
    """The controller's poles, zeros and their RHP/origin counts (one design, many plants)."""

    poles: np.ndarray
    zeros: np.ndarray
    rhp: int
    origin: int

    @classmethod
    def of(cls, cnum: np.ndarray, cden: np.ndarray) -> "_ControllerRoots":
        rhp, origin = _rhp_and_origin(cnum, cden)
        return cls(scaled_roots(cden), scaled_roots(cnum), rhp, origin)


NYQUIST_POINTS = 20000
"""Points of a member's own Nyquist grid (log-spaced over its span, :func:`_nyquist_span`)."""


def _nyquist_span(m: RationalModel, ctl: _ControllerRoots) -> tuple[float, float, int, int]:
    """(ω_lo, ω_hi, open-loop RHP poles, integrators) of the loop of member ``m``: four
    decades below the slowest pole and above the fastest root or 1/delay."""
    p_rhp, p_origin = _rhp_and_origin(m.num, m.den)
    poles = np.concatenate([scaled_roots(m.den), ctl.poles])
    nz = np.abs(poles[np.abs(poles) > 1e-9])
    lo = (nz.min() if nz.size else 1.0) * 1e-4
    zeros = np.concatenate([scaled_roots(m.num), ctl.zeros])
    allr = np.abs(np.concatenate([poles, zeros]))
    allr = allr[allr > 0]
    hi = max(allr.max() if allr.size else 1.0, 1.0 / max(m.delay, 1e-12) if m.delay else 1.0)
    return lo, hi * 1e4, p_rhp + ctl.rhp, p_origin + ctl.origin


def _nyquist_stable(resp_fn, m: RationalModel, design: Design, cnum, cden,
                    ctl: _ControllerRoots | None = None) -> bool:
    ctl = ctl or _ControllerRoots.of(cnum, cden)
    lo, hi, rhp, integ = _nyquist_span(m, ctl)
    w = np.logspace(math.log10(lo), math.log10(hi), NYQUIST_POINTS)
    L = resp_fn(w) * np.polyval(cnum, 1j * w) / np.polyval(cden, 1j * w)
    # high frequency with delay: |L| must be small where the phase spins
    z = nyquist_unstable_count(L, w, open_rhp=rhp, integrators=integ)
    return bool(np.isfinite(z) and abs(z) < 0.25)


def _nyquist_unstable_members(sample: PlantSet, models, members: list[int], cnum, cden,
                              ctl: _ControllerRoots, sensor=None,
                              block: int = 128) -> list[int]:
    """Members (of ``members``) whose delayed loop is unstable by the Nyquist winding.

    Members are evaluated in blocks on one grid covering all their spans, at least as dense
    per decade as each member's own grid, so the whole block is one vectorised evaluation of
    the sample instead of a loop over members (same test as :func:`_nyquist_stable`).
    """
    spans = [_nyquist_span(models[i], ctl) for i in members]
    lo = min(s[0] for s in spans)
    hi = max(s[1] for s in spans)
    per_decade = max(NYQUIST_POINTS / math.log10(s[1] / s[0]) for s in spans)
    w = np.logspace(math.log10(lo), math.log10(hi),
                    int(math.ceil(per_decade * math.log10(hi / lo))) + 1)
    with np.errstate(all="ignore"):
        C = np.polyval(cnum, 1j * w) / np.polyval(cden, 1j * w)
    H = _sensor_at(sensor, w)
    if H is not None:
        C = C * H              # the loop is P·C·H; the models' spans include H's roots
    bad = []
    for start in range(0, len(members), block):
        idx = members[start:start + block]
        P = sample.response(w, np.array(idx))
        g = 1.0 + P * C[None, :]
        for row, i in enumerate(idx):
            s_lo, s_hi, rhp, integ = spans[start + row]
            # each member's test on its own span of the common grid
            k0 = max(int(np.searchsorted(w, s_lo, side="right")) - 1, 0)
            k1 = min(int(np.searchsorted(w, s_hi, side="left")) + 1, w.size)
            z = nyquist_unstable_count(g[row, k0:k1] - 1.0, w[k0:k1], open_rhp=rhp,
                                       integrators=integ)
            if not (np.isfinite(z) and abs(z) < 0.25):
                bad.append(i)
    return bad
