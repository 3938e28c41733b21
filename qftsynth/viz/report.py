"""Design reports: figures, the certificate table, and a Markdown + self-contained HTML report.

Every writer builds its whole output in a temporary folder and moves the files into place only
when everything has succeeded (see :class:`qftsynth._io.OutputFolder`), so a failure never
leaves a half-written report.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._io import OutputFolder, atomic_write_json, atomic_write_text, save_figure
from ..bounds import NICHOLS_MAPS, NicholsBound, spec_bounds
from ..check import Certificate, controller_polynomials, loop_response
from ..design import Design
from ..expr import Expression
from ..problem import Problem
from ..specs import LoopMap, Spec
from ..weights import Tabulated
from . import plot

__all__ = [
    "write_check_outputs",
    "nominal_loop",
    "design_bounds",
    "certificate_table",
    "design_summary",
    "loop_margins",
    "Report",
    "render_report",
    "step_responses",
]


# -- data behind the figures -----------------------------------------------------------------


def _sensor_lti(problem: Problem):
    """The sensor as an LTI system for step responses (a delay by a 5th-order Padé), or 1."""
    if problem.sensor is None:
        return 1
    import control

    num, den, delay = problem.sensor.rational()
    H = control.tf(num, den)
    if delay:
        H = H * control.tf(*control.pade(delay, 5))
    return H


def nominal_loop(problem: Problem, design: Design, omega: np.ndarray) -> np.ndarray:
    """L0(jω) = P0·C_total·H of the nominal plant (H the sensor, 1 without one)."""
    P0 = problem.plant.nominal_response(omega)[None, :]
    H = problem.sensor_response(omega)
    # a sampled-data problem's responses are already the ZOH-sampled plant's
    sampled = problem.plant.sampling is not None
    L0 = loop_response(design, P0, omega, sampled=sampled).C_total[0] * P0[0]
    return L0 if H is None else L0 * H


def design_bounds(
    problem: Problem, design: Design, specs: Sequence[Spec] | None = None, *, eso_loop: bool = False
) -> dict[str, list[NicholsBound]]:
    """Nichols bounds of the loop specs (or the ESO specs on ``P·H1'·H2``) at design ω.

    Tracking is drawn in its spread form (the classical tracking bound on L0); for ESO designs
    the outer tracking spec is omitted from the chart because r→y is not a function of L0 alone.
    """
    w = np.asarray(problem.design_frequencies, dtype=float)
    P = problem.plant.response(w)
    members = problem.plant.member_keys
    if problem.plant.member_disk is not None:
        # the template of a disk around every member: the members and their disks' boundaries
        ring = np.exp(2j * np.pi * np.arange(24) / 24)
        r = problem.plant.disk_radius(w, P)
        P = np.vstack(
            [P, (P[:, None, :] + r[:, None, :] * ring[None, :, None]).reshape(-1, w.size)]
        )
        members = np.concatenate([members, np.repeat(members, ring.size)])
    P0 = problem.plant.nominal_response(w)
    H = problem.sensor_response(w)
    if H is not None:
        # the chart is of L0 = P0·C·H: templates of the loop plant P·H
        P, P0 = P * H[None, :], P0 * H
    phases = np.arange(0.0, -360.0 - 1e-9, -problem.phase_step)
    out: dict[str, list[NicholsBound]] = {}
    chosen = (
        specs
        if specs is not None
        else (problem.eso.specs if eso_loop and problem.eso else problem.specs)
    )
    for i, spec in enumerate(chosen):
        label = spec.name or f"{spec.kind}[{i}]"
        gain = None
        loop_map = spec.info.map
        if loop_map not in NICHOLS_MAPS:
            # a time response, a user map, an integral, a property of the loop's crossings or
            # a sum of two weighted maps (robust_performance) has no classic Nichols-bound form
            continue
        if design.eso is not None and loop_map in (LoopMap.CS, LoopMap.FCS):
            continue  # C_total·S of the ESO loop is not a bound on the plotted L0
        if loop_map is LoopMap.FCS:
            gain = (
                design.prefilter.frequency_response(w)
                if design.prefilter is not None
                else np.ones(w.size, complex)
            )
        if loop_map is LoopMap.FPCS:
            if design.eso is not None or spec.lower is None or spec.upper is None:
                continue
            spec = Spec(
                kind="tracking",
                lower=spec.lower,
                upper=spec.upper,
                form="spread",
                band=spec.band,
                name=label,
            )
        if loop_map is LoopMap.ESO_MM:
            if design.eso is None:
                continue
            from ..eso import ExtendedStateObserver

            e = design.eso
            h2 = ExtendedStateObserver(e.order, e.b0, e.omega0).h2_response(w)
            gain = e.feedforward.frequency_response(w) / h2
        bl = spec_bounds(spec, P, P0, w, phases_deg=phases, gain=gain, members=members, sensor=H)
        if bl:
            out[label] = [NicholsBound(label, b.omega, b.phase_deg, b.forbidden) for b in bl]
    return out


def step_responses(
    problem: Problem, design: Design, t_final: float | None = None, max_plants: int = 40
):
    """Step responses r→y of up to ``max_plants`` rational members, and the tracking envelope.

    Returns
    -------
    (t, Y, envelope) or None
        ``Y`` has one row per plant; ``envelope`` is (lower, upper) step responses of the
        tracking bound models, or None.
    """
    import control

    if not problem.plant.has_rational_members:
        return None
    # tabulated bounds have no step response to draw
    track = next(
        (
            s
            for s in problem.specs
            if s.kind == "tracking"
            and s.lower is not None
            and s.upper is not None
            and s.table_range() is None
        ),
        None,
    )
    models = problem.plant.rational_models()
    idx = np.unique(np.linspace(0, len(models) - 1, min(max_plants, len(models))).astype(int))
    bound_tf = []
    if track is not None:
        for w_ in (track.lower, track.upper):
            # both bounds are there and neither is a table (the filter above)
            assert w_ is not None and not isinstance(w_.value, Tabulated)
            val = w_.value
            bound_tf.append(
                val.transfer_function()
                if isinstance(val, Expression)
                else control.tf([float(val)], [1.0])
            )
    if t_final is None:
        t_final = _horizon(bound_tf, problem, design)
    c = design.controller
    dt = c.dt  # None: continuous
    cnum, cden = controller_polynomials(design)
    rows = []
    t = np.arange(0.0, t_final + dt / 2, dt) if dt is not None else np.linspace(0.0, t_final, 1500)
    F = design.prefilter.to_control() if design.prefilter else None
    for i in idx:
        m = models[i]
        k = round(m.delay / dt) if (m.delay and dt is not None) else 0
        if m.delay and not (dt is not None and abs(k * dt - m.delay) <= 1e-9 * m.delay):
            continue
        P = control.ss(m.ss) if m.ss is not None else control.tf(m.num, m.den)
        if dt is not None:
            # delays of whole samples (a sampled-data problem's computational delay) are z^-k;
            # a plant given in z is already the sampled plant
            Pd = (
                m.transfer_function()
                if getattr(m, "dt", None)
                else control.sample_system(control.ss(P), dt, "zoh")
            )
            if k:
                Pd = Pd * control.tf([1.0], [1.0] + [0.0] * k, dt)
            if design.eso is not None:
                # the discrete ESO law [r, y] -> u as the GBT simulator realises it
                from ..eso import ExtendedStateObserver, discrete_eso_controller

                e = design.eso
                blk = discrete_eso_controller(
                    ExtendedStateObserver(e.order, e.b0, e.omega0),
                    c.to_control(),
                    e.feedforward.to_control(),
                    F if F is not None else 1.0,
                    Ts=dt,
                )
                cl = control.feedback(control.ss(Pd), -blk[0, 1]) * blk[0, 0]
            else:
                cl = control.feedback(Pd * control.tf(cnum, cden, dt), 1)
                if F is not None and F.isdtime():
                    cl = cl * F
            y = control.forced_response(cl, T=t, U=np.ones_like(t)).outputs
        else:
            if design.eso is None:
                cl = control.feedback(P * control.tf(cnum, cden), _sensor_lti(problem))
                if F is not None:
                    cl = cl * F
            else:
                from ..eso import ExtendedStateObserver, prefilter_path

                e = design.eso
                r_to_u = prefilter_path(
                    ExtendedStateObserver(e.order, e.b0, e.omega0),
                    c.to_control(),
                    e.feedforward.to_control(),
                    F if F is not None else 1.0,
                )
                cl = control.feedback(P, control.tf(cnum, cden)) * r_to_u
            y = control.forced_response(control.ss(cl), T=t, U=np.ones_like(t)).outputs
        rows.append(np.asarray(y).reshape(-1))
    if not rows:
        return None
    env = None
    if bound_tf:
        env = tuple(
            np.asarray(control.forced_response(b, T=t, U=np.ones_like(t)).outputs).reshape(-1)
            for b in bound_tf
        )
    return t, np.array(rows), env


def _horizon(bound_tf, problem: Problem, design: Design | None = None) -> float:
    """Three settling times: of the tracking bound models, else of the nominal closed loop
    (continuous, delay-free, without an ESO), else 20 / (lowest design frequency)."""
    import control

    for b in bound_tf + [_nominal_loop(problem, design)]:
        if b is None:
            continue
        try:
            info = control.step_info(b)
            if math.isfinite(info["SettlingTime"]) and info["SettlingTime"] > 0:
                return 3.0 * float(info["SettlingTime"])
        except Exception:  # noqa: BLE001 - a model without a step response
            continue
    return 20.0 / max(problem.design_frequencies[0], 1e-3)


def _nominal_loop(problem: Problem, design: Design | None):
    """r → y of the nominal member's loop (with F), or None where it is not a plain LTI loop."""
    import control

    if design is None or design.eso is not None or design.controller.is_discrete:
        return None
    m = problem.plant.rational_models()[problem.plant.nominal_index]
    if m.delay:
        return None
    P = control.ss(m.ss) if m.ss is not None else control.tf(m.num, m.den)
    cnum, cden = controller_polynomials(design)
    cl = control.feedback(P * control.tf(cnum, cden), _sensor_lti(problem))
    if design.prefilter is not None:
        cl = cl * design.prefilter.to_control()
    return cl


# -- tables ---------------------------------------------------------------------------------


def certificate_table(cert: Certificate) -> list[list[str]]:
    """Rows: spec, worst excess (dB), at ω (rad/s), at plant, verdict."""
    rows = []
    for r in cert.specs:
        if not r.applicable:
            rows.append([r.name, "n/a", "", "", r.note or "not applicable"])
            continue
        excess = f"{r.worst_excess_db:+.3f}"
        if r.unit in ("deg", "rad/s") and math.isfinite(r.excess):
            # a phase margin or a crossover: its excess in its own unit beside the dB figure
            excess += f" ({r.excess:+.4g}{'°' if r.unit == 'deg' else ' rad/s'})"
        # a time-domain spec has no frequency: the time of its peak instead
        where = (
            f"t = {r.at_time:.4g} s"
            if not math.isnan(getattr(r, "at_time", math.nan))
            else f"{r.at_omega:.4g}"
        )
        rows.append(
            [
                r.name,
                excess,
                where,
                r.at_plant,
                ("met" if r.met else "VIOLATED") + (f" ({r.note})" if r.note else ""),
            ]
        )
    n_bad = cert.unstable_plants
    plants = "1 plant" if n_bad == 1 else f"{n_bad} plants"
    verdict = "stable" if cert.stable else f"UNSTABLE for {plants}"
    if cert.stability_caveat:
        # measured plants: a count on finite data, not a proof (the caveat says what is missing)
        verdict = (
            "stable by the Nyquist count on the data (not proved)"
            if cert.stable
            else f"NOT CERTIFIED for {plants}"
        )
    # (a sample may hold a member twice: a random point snapped onto a vertex); "; " because a
    # member's own label is "k=1, tau=5"
    examples = list(dict.fromkeys(cert.unstable_examples))[:3]
    rows.append(["closed-loop stability", "", "", "; ".join(examples), verdict])
    return rows


REALISABILITY_TITLE = (
    "Prefilter realisability (the design has no prefilter; tracking above "
    "is with F = 1): does a prefilter F exist, max|T|/min|T| <= "
    "|T_U|/|T_L| over the family?"
)
REALISABILITY_HEADER = [
    "tracking spec",
    "spread excess dB",
    "at omega rad/s",
    "best margin dB (ideal |F|)",
    "verdict",
]


def realisability_table(cert: Certificate) -> list[list[str]]:
    """Rows of :attr:`Certificate.prefilter_realisability` (empty when there is none)."""
    rows = []
    for r in cert.prefilter_realisability:
        if math.isnan(r.spread_excess_db):
            rows.append([r.name, "n/a", "", "", r.note or "not verified"])
            continue
        if math.isinf(r.spread_excess_db):
            rows.append([r.name, "", "", "unbounded", r.note or "a prefilter exists"])
            continue
        rows.append(
            [
                r.name,
                f"{r.spread_excess_db:+.3f}",
                f"{r.at_omega:.4g}",
                f"{r.best_margin_db:+.3f}",
                "a prefilter exists" if r.realisable else "NO prefilter can meet it",
            ]
        )
    return rows


def loop_margins(L0: np.ndarray, omega: np.ndarray) -> dict[str, float]:
    """Crossover, phase margin and gain margin of a sampled nominal loop ``L0(jω)``."""
    mag = np.abs(L0)
    ph = np.degrees(np.unwrap(np.angle(L0)))
    out = {"crossover": float("nan"), "phase_margin": float("nan"), "gain_margin_db": float("inf")}
    down = np.flatnonzero((mag[:-1] >= 1) & (mag[1:] < 1))
    if down.size:
        k = down[-1]
        out["crossover"] = float(np.sqrt(omega[k] * omega[k + 1]))
        out["phase_margin"] = float(180.0 + ((ph[k] + 180) % 360 - 180))
    wrapped = ph % 360.0 - 180.0  # phase relative to −180° (mod 360)
    cross = np.flatnonzero(np.sign(wrapped[:-1]) != np.sign(wrapped[1:]))
    cross = cross[np.abs(wrapped[cross] - wrapped[cross + 1]) < 180]
    if cross.size:
        out["gain_margin_db"] = float(min(-20 * np.log10(max(mag[k], 1e-300)) for k in cross))
    return out


def design_summary(design: Design, margins: dict | None = None) -> list[tuple[str, str]]:
    """Key facts of a design: the controller, prefilter, ESO, high-frequency gain."""
    c = design.controller
    items = [
        (
            "controller",
            _poly_text(c.num, c.den, "z" if c.is_discrete else "s")
            + (f"  (discrete, Ts = {c.dt:g} s)" if c.is_discrete else ""),
        )
    ]
    if not c.is_discrete:
        items.append(("high-frequency gain", f"{20 * math.log10(c.hf_gain()):.2f} dB"))
    if design.prefilter is not None:
        f = design.prefilter
        items.append(("prefilter", _poly_text(f.num, f.den, "z" if f.is_discrete else "s")))
    if design.eso is not None:
        e = design.eso
        items.append(("ESO", f"order n = {e.order}, b0 = {e.b0:g}, ω0 = {e.omega0:g} rad/s"))
        items.append(("feed-forward F_o", _poly_text(e.feedforward.num, e.feedforward.den, "s")))
    if margins:
        items.append(("nominal crossover", f"{margins['crossover']:.4g} rad/s"))
        items.append(("nominal phase margin", f"{margins['phase_margin']:.1f}°"))
        gm = margins["gain_margin_db"]
        items.append(("nominal gain margin", "∞" if not np.isfinite(gm) else f"{gm:.2f} dB"))
    for k, v in design.parameters.items():
        if isinstance(v, (int, float)):
            items.append((f"parameter {k}", f"{v:.6g}"))
        elif isinstance(v, dict) and all(isinstance(x, (int, float)) for x in v.values()):
            items += [(f"{k}.{n}", f"{x:.6g}") for n, x in v.items()]
    return items


def _poly_text(num, den, var: str) -> str:
    def poly(p):
        p = list(p)
        n = len(p) - 1
        terms = []
        for i, c in enumerate(p):
            d = n - i
            if c == 0:
                continue
            mon = "" if d == 0 else (var if d == 1 else f"{var}^{d}")
            coef = f"{c:.6g}"
            terms.append(coef if not mon else (mon if coef == "1" else f"{coef}·{mon}"))
        return " + ".join(terms).replace("+ -", "− ") or "0"

    return f"({poly(num)}) / ({poly(den)})"


# -- report rendering -----------------------------------------------------------------------


@dataclass(frozen=True)
class Report:
    """A report as data: title, sections of paragraphs, tables and figure files."""

    title: str
    sections: tuple  # (heading, [("p", text) | ("table", header, rows) | ("fig", file, caption)])


def _md_cell(cell) -> str:
    """A Markdown table cell: a ``|`` inside it (|T| ≤ 1.3) would end the cell."""
    return str(cell).replace("|", "\\|")


def render_report(report: Report, folder: Path) -> None:
    """Write ``report.md`` and a self-contained ``report.html`` (figures embedded)."""
    md = [f"# {report.title}", ""]
    body = [f"<h1>{html.escape(report.title)}</h1>"]
    for heading, items in report.sections:
        md += [f"## {heading}", ""]
        body.append(f"<h2>{html.escape(heading)}</h2>")
        for item in items:
            if item[0] == "p":
                md += [item[1], ""]
                body.append(f"<p>{html.escape(item[1])}</p>")
            elif item[0] == "table":
                header, rows = item[1], item[2]
                md.append("| " + " | ".join(_md_cell(h) for h in header) + " |")
                md.append("|" + "---|" * len(header))
                md += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in rows]
                md.append("")
                cells = "".join(f"<th>{html.escape(h)}</th>" for h in header)
                trs = "".join(
                    "<tr>"
                    + "".join(
                        "<td class='"
                        + ("bad" if str(c).startswith(("VIOLATED", "UNSTABLE")) else "")
                        + f"'>{html.escape(str(c))}</td>"
                        for c in r
                    )
                    + "</tr>"
                    for r in rows
                )
                body.append(f"<table><tr>{cells}</tr>{trs}</table>")
            elif item[0] == "fig":
                fname, caption = item[1], item[2]
                md += [f"![{caption}]({fname})", ""]
                data = base64.b64encode((folder / fname).read_bytes()).decode("ascii")
                body.append(
                    f"<figure><img alt='{html.escape(caption)}' "
                    f"src='data:image/png;base64,{data}'/>"
                    f"<figcaption>{html.escape(caption)}</figcaption></figure>"
                )
    atomic_write_text(folder / "report.md", "\n".join(md) + "\n")
    style = (
        "body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}"
        "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;"
        "padding:4px 8px;font-size:14px}th{background:#eee}td.bad{color:#b00;"
        "font-weight:bold}img{max-width:100%}figcaption{font-size:13px;color:#555}"
    )
    atomic_write_text(
        folder / "report.html",
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>"
        f"{html.escape(report.title)}</title><style>{style}</style></head><body>"
        + "\n".join(body)
        + "</body></html>\n",
    )


def problem_section(problem: Problem) -> tuple:
    ps = problem.plant
    items = [
        ("p", problem.description or problem.name),
        ("p", f"Plant set: {ps.kind}, {ps.size} members as sampled for design."),
        (
            "table",
            ["spec", "inequality"],
            [[s.name or s.kind, s.formula()] for s in problem.all_specs],
        ),
        (
            "p",
            "Design frequencies (rad/s): "
            + ", ".join(f"{w:g}" for w in problem.design_frequencies),
        ),
    ]
    if problem.controller is not None:
        items.append(("p", f"Controller structure: {problem.controller.describe()}"))
    if problem.prefilter is not None:
        items.append(("p", f"Prefilter structure: {problem.prefilter.describe()}"))
    return ("Problem", items)


def _margin_value(spec: Spec) -> float:
    """The bound of a gain or phase margin spec (the loader gives every one its value)."""
    assert spec.value is not None, spec.label
    return float(spec.value)


def check_figures(
    folder: Path, problem: Problem, design: Design, cert: Certificate, prefix: str = ""
) -> list[tuple]:
    """Write the checker's figures into ``folder``; return report items for them."""
    items = []
    lo, hi = cert.omega_range
    w = np.logspace(math.log10(lo), math.log10(hi), 1500)
    if problem.plant.frequency_range is not None:
        w = np.clip(w, *problem.plant.frequency_range)
    L0 = nominal_loop(problem, design, w)
    bounds = design_bounds(problem, design)
    gms = [20 * math.log10(_margin_value(s)) for s in problem.specs if s.kind == "gain_margin"]
    pms = [_margin_value(s) for s in problem.specs if s.kind == "phase_margin"]
    margins = (max(gms) if gms else None, max(pms) if pms else None)
    fig = plot.nichols_chart(
        L0,
        w,
        bounds,
        problem.design_frequencies,
        title=f"{problem.name}: nominal loop L0 = P0·C and bounds",
        margins=margins,
    )
    save_figure(fig, folder / f"{prefix}nichols.png")
    items.append(
        (
            "fig",
            f"{prefix}nichols.png",
            "Nichols chart of the nominal loop with the "
            "QFT bounds at the design frequencies (solid/dashed per spec, colour per "
            "frequency; the loop's point at each design frequency must lie outside the "
            "forbidden side)"
            + (
                "; the thick cross around the critical point is what the "
                "margin specs exclude, for every member's loop"
                if gms or pms
                else ""
            )
            + ".",
        )
    )
    if design.eso is not None and problem.eso is not None and problem.eso.specs:
        from ..eso import ExtendedStateObserver

        e = design.eso
        w_e = w
        if design.controller.dt is not None:
            # a discrete ESO design: its observer at e^{jωTs} is the continuous one at jν
            from ..sampling import warp

            w_e = warp(
                np.minimum(w, (1 - 1e-9) * np.pi / design.controller.dt), design.controller.dt
            )
        Le = problem.plant.nominal_response(w) * ExtendedStateObserver(
            e.order, e.b0, e.omega0
        ).h1_prime_h2_response(w_e)
        eb = design_bounds(problem, design, eso_loop=True)
        fig = plot.nichols_chart(
            Le,
            w,
            eb,
            problem.design_frequencies,
            title=f"{problem.name}: ESO loop P0·H1'·H2 and ESO bounds",
        )
        save_figure(fig, folder / f"{prefix}nichols_eso.png")
        items.append(
            (
                "fig",
                f"{prefix}nichols_eso.png",
                "ESO loop on the Nichols chart with "
                "the eso_sensitivity and model_matching bounds (3.13), (3.15).",
            )
        )
    P = problem.plant.response(w)
    lr = loop_response(design, P, w, sampled=problem.plant.sampling is not None)
    fig = plot.bode_family(
        w, P * lr.C_total, nominal=L0, title=f"{problem.name}: open loops L = P·C of the plant set"
    )
    save_figure(fig, folder / f"{prefix}bode.png")
    items.append(
        (
            "fig",
            f"{prefix}bode.png",
            "Bode plot of the open loops of the design's "
            "plant sample (grey) and the nominal loop (black).",
        )
    )
    if cert.curves:
        fig = plot.spec_curves(cert.curves, title=f"{problem.name}: worst excess per spec")
        save_figure(fig, folder / f"{prefix}specs.png")
        items.append(
            (
                "fig",
                f"{prefix}specs.png",
                "Worst excess over the checked plants at every checked frequency (≤ 0 dB: met).",
            )
        )
    steps = step_responses(problem, design)
    if steps is not None:
        t, Y, env = steps
        fig = plot.step_family(t, Y, envelope=env, title=f"{problem.name}: step responses")
        save_figure(fig, folder / f"{prefix}step.png")
        tabulated = any(
            sp.kind == "tracking" and sp.table_range() is not None for sp in problem.specs
        )
        items.append(
            (
                "fig",
                f"{prefix}step.png",
                "Step responses of sampled closed loops"
                + (
                    " with the step responses of the tracking bound models."
                    if env is not None
                    else " (the tracking bounds are tabulated magnitudes: a magnitude table "
                    "has no step response, so no envelope is drawn)."
                    if tabulated
                    else "."
                ),
            )
        )
    return items


def write_check_outputs(
    folder: str | Path,
    problem: Problem,
    design: Design,
    cert: Certificate,
    *,
    title: str | None = None,
    extra_sections: Sequence[tuple] = (),
) -> Path:
    """Write certificate.json, figures and report.md/report.html into ``folder`` atomically."""
    with OutputFolder(folder) as tmp:
        atomic_write_json(tmp / "certificate.json", cert.to_json())
        figs = check_figures(tmp, problem, design, cert)
        lo, hi = cert.omega_range
        w = np.logspace(math.log10(lo), math.log10(hi), 4000)
        if problem.plant.frequency_range is not None:
            w = np.clip(w, *problem.plant.frequency_range)
        margins = loop_margins(nominal_loop(problem, design, w), w)
        sections = [
            problem_section(problem),
            (
                "Design",
                [("table", ["item", "value"], [list(x) for x in design_summary(design, margins)])],
            ),
            (
                "Certificate",
                [
                    (
                        "p",
                        f"Checker verdict: {cert.verdict}. {cert.plants_checked} plants × "
                        f"{cert.frequencies_checked} frequencies "
                        f"({cert.omega_range[0]:.3g}–{cert.omega_range[1]:.3g} rad/s), "
                        f"seed {cert.seed}; stability by {cert.stability_method}.",
                    ),
                    (
                        "table",
                        ["spec", "worst excess (dB)", "at ω (rad/s)", "at plant", "verdict"],
                        certificate_table(cert),
                    ),
                    *(
                        [
                            ("p", REALISABILITY_TITLE),
                            ("table", REALISABILITY_HEADER, realisability_table(cert)),
                        ]
                        if cert.prefilter_realisability
                        else []
                    ),
                    *[("p", n) for n in cert.notes],
                ],
            ),
            *extra_sections,
            ("Figures", figs),
        ]
        render_report(
            Report(
                title or f"qftsynth check: {problem.name} / {design.name or 'design'}",
                tuple(sections),
            ),
            tmp,
        )
    return Path(folder)
