"""The synthesis section of the report (objectives, run statistics, structure values)."""

from __future__ import annotations

from .driver import STOP_TEXT

__all__ = ["synthesis_section", "synthesis_markdown"]


def _rows(problem, result) -> list[list[str]]:
    d = result.design
    syn = d.parameters.get("synthesis", {})
    o = syn.get("objectives", {})
    rows = [
        ["objective optimised", problem.objective],
        ["high-frequency gain of C", f"{o.get('hf_gain_db', float('nan')):.3f} dB"],
        [
            "low-frequency gain |C(jω_lf)|",
            f"{o.get('lf_gain_db', float('nan')):.3f} dB at "
            f"{o.get('lf_omega_rad_s', float('nan')):.4g} rad/s",
        ],
        ["crossover of nominal L", f"{o.get('crossover_rad_s') or float('nan'):.4g} rad/s"],
        ["backend", result.backend],
        ["time", f"{result.elapsed:.2f} s"],
        [
            "exchange rounds / solver iterations / checks",
            f"{result.rounds} / {result.iterations} / {result.checks}",
        ],
    ]
    if "constraint_plants" in syn:
        rows.append(
            [
                "constraint set",
                f"{syn.get('constraint_frequencies')} frequencies × "
                f"{syn.get('constraint_plants')} plants, margin "
                f"{syn.get('margin_db')} dB",
            ]
        )
    for stage in ("stage_i", "stage_ii", "stage_iii"):
        if stage in syn:
            vals = {k: v for k, v in syn[stage].items() if isinstance(v, (int, float))}
            rows.append(
                [
                    f"ESO {stage.replace('_', ' ')}",
                    ", ".join(f"{k} = {v:.4g}" for k, v in vals.items()),
                ]
            )
    if syn.get("at_bounds"):
        rows.append(["parameters at a range edge", ", ".join(syn["at_bounds"])])
    starts = syn.get("starts", {})
    if "best" in starts:
        rows.append(
            [
                "certified starts (optimality evidence)",
                f"{starts['certified_starts']} of {starts['attempts']} attempts; best "
                f"{starts['best']:.6g}, spread {starts['spread']:.3g} (natural-log units "
                "of the objective)"
                + (
                    f"; {starts['rejoined']} of them ended on a design already certified"
                    if starts.get("rejoined")
                    else ""
                )
                + (
                    "; the problem's initial point was certified"
                    if starts.get("from_initial")
                    else ""
                )
                + (f"; {STOP_TEXT[starts['stop']]}" if starts.get("stop") in STOP_TEXT else ""),
            ]
        )
    lb = syn.get("lower_bound")
    if lb and lb.get("value_db") is not None:
        rows.append(
            [
                "lower bound on the HF gain (branch and bound)",
                f"no design of this structure below {lb['value_db']:.4g} dB "
                f"({lb['boxes']} boxes, gap {lb['gap_db']:.3g} dB to this design)",
            ]
        )
    for w in syn.get("warnings", []):
        rows.append(["warning", w])
    for r in syn.get("order_search", []):
        rows.append(
            [
                f"order {r['order']}: {r['structure']}",
                f"{r['status']}, {r['time_s']:.1f} s"
                + (
                    f", HF gain {r['hf_gain_db']:.2f} dB"
                    if "hf_gain_db" in r
                    else f" ({r.get('reason', '')})"
                ),
            ]
        )
    for name in ("controller", "prefilter"):
        if name in d.parameters:
            rows.append(
                [
                    f"{name} parameters",
                    ", ".join(f"{k} = {v:.6g}" for k, v in d.parameters[name].items()),
                ]
            )
    return rows


def synthesis_section(problem, result) -> tuple:
    """A report section (heading, items) for :func:`qftsynth.viz.report.write_check_outputs`."""
    return (
        "Synthesis",
        [
            (
                "p",
                "Synthesised by qftsynth; feasible only because the "
                "independent checker passed (certificate below).",
            ),
            ("table", ["item", "value"], _rows(problem, result)),
        ],
    )


def synthesis_markdown(problem, result) -> str:
    """A stand-alone Markdown summary (used when the report writer is unavailable)."""
    lines = [f"# qftsynth synth: {problem.name}", "", "| item | value |", "|---|---|"]
    lines += [f"| {a} | {b} |" for a, b in _rows(problem, result)]
    return "\n".join(lines) + "\n"
