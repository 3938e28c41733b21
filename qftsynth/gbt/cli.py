"""``qftsynth model gbt``: the GBT surrogate's family, reduction and identification figures.

Registered by the main CLI through :func:`add_parser`.  Writes (all atomically):

- ``family_bode.png`` — the plant family over elevation with the interval envelope (Fig. 2.10)
- ``full_vs_reduced.png`` — open velocity loop, all tabulated modes vs reduced (Fig. 2.8)
- ``ident_encoder.png``, ``ident_tach.png``, ``ident_tip.png`` — FRF and validation record,
  measured vs identified vs model (Figs. 2.16–2.18); ``coherence.png``
- ``fit_errors.md`` / ``fit_errors.json`` — the (2.30) table (Tables 2.2/2.3)
- ``summary.json`` — calibration figures, interval model, identified modes, HSVs
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

import control
import numpy as np

from qftsynth._io import atomic_write_json, atomic_write_text, save_figure
from qftsynth.errors import InputError
from qftsynth.modeling.experiment import ExperimentSettings, frf_correction, identify
from qftsynth.modeling.interval import interval_model
from qftsynth.modeling.modal import approximate_hsv, exact_hsv
from qftsynth.progress import progress

from ..viz.figure import subplots
from . import model as gbt

__all__ = ["add_parser", "run_gbt", "settings_for"]

OUTPUT_LABELS = {"encoder": "Encoder", "tach": "Tach", "tip_accel": "Tip accel."}


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``model`` (with sub-command ``gbt``) on the main CLI's subparsers."""
    p = subparsers.add_parser(
        "model", help="modelling toolkit: GBT surrogate figures and identification"
    )
    sub = p.add_subparsers(dest="model_cmd", metavar="MODEL")
    sub.required = True
    g = sub.add_parser("gbt", help="GBT surrogate: family Bode, reduction, OKID identification")
    g.add_argument("--axis", choices=["az", "el"], default="az")
    g.add_argument("--out", required=True, help="output folder")
    g.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    g.add_argument("--seed", type=int, default=0, help="noise seed of the simulated experiment")
    g.add_argument("--quick", action="store_true", help="fewer sweeps (for smoke tests)")
    g.set_defaults(func=_cmd_gbt)
    return p


def _cmd_gbt(args) -> int:
    quick = bool(getattr(args, "quick", False)) or os.environ.get("QFTSYNTH_QUICK") == "1"
    summary = run_gbt(args.axis, args.out, seed=args.seed, quick=quick)
    if args.json:
        print(json.dumps(summary, indent=2, sort_keys=True))
    else:
        print(f"wrote {len(summary['files'])} files to {args.out}")
        print(summary["fit_table_md"])
    return 0


def settings_for(axis: str, seed: int = 0, quick: bool = False) -> ExperimentSettings:
    """Experiment settings of §2.2.1 for an axis (el sweeps to 12.5 Hz and samples at 25 Hz)."""
    kw: dict[str, Any] = dict(seed=seed)
    if axis == "el":
        kw.update(f1=12.5, fs_out=25.0)
    if quick:
        kw.update(n_sweeps=4)
    return ExperimentSettings(**kw)


def _bode_axes(title: str):
    fig, (am, ap) = subplots(2, 1, figsize=(8, 6.5), sharex=True)
    am.set_title(title)
    am.set_ylabel("magnitude (dB)")
    ap.set_ylabel("phase (deg)")
    ap.set_xlabel("frequency (Hz)")
    for a in (am, ap):
        a.grid(True, which="both", alpha=0.3)
    return fig, am, ap


def _db(x):
    return 20 * np.log10(np.maximum(np.abs(x), 1e-300))


def _family_figure(axis: str, fam, iv, f_hz):
    w = 2 * np.pi * f_hz
    env = iv.envelope(w)
    fig, (am, ap, az) = subplots(3, 1, figsize=(8, 9.5))
    am.set_title(f"{axis} open position loop over elevation (surrogate) with the interval envelope")
    zoom = (f_hz >= 0.4) & (f_hz <= 2.6)
    for a, m in ((am, slice(None)), (az, zoom)):
        a.fill_between(
            f_hz[m],
            _db(env["mag_lo"][m]),
            _db(env["mag_hi"][m]),
            color="0.6",
            alpha=0.45,
            label="interval model (numerator only)",
        )
    lo, hi = np.degrees(env["phase_lo"]), np.degrees(env["phase_hi"])
    ok = np.isfinite(lo) & np.isfinite(hi)
    ap.fill_between(f_hz[ok], lo[ok], hi[ok], color="0.6", alpha=0.45)
    for el, p in zip(fam.elevations, fam.plants, strict=True):
        g = np.squeeze(p(1j * w))
        am.semilogx(f_hz, _db(g), lw=1, label=f"el = {el:g}°")
        ap.semilogx(f_hz, np.degrees(np.unwrap(np.angle(g))), lw=1)
        az.semilogx(f_hz[zoom], _db(g[zoom]), lw=1)
    am.set_ylabel("magnitude (dB)")
    ap.set_ylabel("phase (deg)")
    az.set_ylabel("magnitude (dB), zoom")
    az.set_xlabel("frequency (Hz)")
    for a in (am, ap, az):
        a.grid(True, which="both", alpha=0.3)
    am.legend(fontsize=8)
    fig.tight_layout()
    return fig, env


def _full_vs_reduced_figure(axis: str, f_hz):
    w = 2 * np.pi * f_hz
    fig, am, ap = _bode_axes(
        f"{axis} open velocity loop (torque → tach): all tabulated modes vs reduced"
    )
    for model, style in (("full", "-"), ("reduced", "--")):
        s = gbt.structure(axis, 60.0, model)
        g = np.asarray(s(1j * w))[0, 0]
        am.semilogx(f_hz, _db(g), style, lw=1, label=model)
        ap.semilogx(f_hz, np.degrees(np.unwrap(np.angle(g))), style, lw=1)
    am.legend()
    return fig


def _ident_figure(name, label, j, res, truth_siso, model_siso, s: ExperimentSettings):
    frf = res.frf.band(s.f0, s.f1)
    f = frf.freq_hz
    corr = frf_correction(f, s.fs, s.fs_out)
    meas = frf.frf[j] / corr
    z = np.exp(1j * 2 * np.pi * f / s.fs_out)
    ident = np.array([np.asarray(res.era.sys(zi))[j, 0] for zi in z]) / corr
    model = np.asarray(model_siso(1j * 2 * np.pi * f))[j, 0]
    fig, axs = subplots(3, 1, figsize=(8, 9))
    axs[0].set_title(f"{label}: measured (simulated), identified (OKID/ERA), model")
    for g, lab, st in (
        (meas, "measured", "-"),
        (ident, "identified", "--"),
        (model, "model (reduced)", ":"),
    ):
        axs[0].semilogx(f, _db(g), st, lw=1, label=lab)
        axs[1].semilogx(f, np.degrees(np.unwrap(np.angle(g))), st, lw=1)
    axs[0].set_ylabel("magnitude (dB)")
    axs[1].set_ylabel("phase (deg)")
    axs[1].set_xlabel("frequency (Hz)")
    axs[0].legend(fontsize=8)
    v = res.validation
    axs[2].plot(v["t"], v["measured"][:, j], lw=1, label="measured")
    axs[2].plot(v["t"], v["ident"][:, j], "--", lw=1, label="identified")
    if "model" in v:
        axs[2].plot(v["t"], v["model"][:, j], ":", lw=1, label="model")
    axs[2].set_xlabel("time (s)")
    axs[2].set_ylabel(f"{label} (detrended)")
    axs[2].set_title("square-wave rate command validation")
    for a in axs:
        a.grid(True, which="both", alpha=0.3)
    axs[2].legend(fontsize=8)
    fig.tight_layout()
    return fig


def _coherence_figure(res, s: ExperimentSettings):
    frf = res.frf.band(s.f0, s.f1)
    fig, ax = subplots(figsize=(8, 3.5))
    for j, name in enumerate(s.outputs):
        ax.semilogx(frf.freq_hz, frf.coherence[j], lw=1, label=OUTPUT_LABELS[name])
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("coherence γ²")
    ax.set_title(f"coherence (2.24), {res.frf.n_averages} sweeps averaged")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def fit_table_markdown(axis: str, fit: dict, outputs) -> str:
    """The (2.30) fit-error table in the style of Tables 2.2/2.3."""
    head = "| " + axis + " | " + " | ".join(OUTPUT_LABELS[o] for o in outputs) + " |"
    rule = "|---|" + "---|" * len(outputs)
    rows = [
        f"| {lab} | " + " | ".join(f"{fit[key][o]:.3f}" for o in outputs) + " |"
        for key, lab in (("ident", "Ident. model"), ("model", "Reduced model"))
        if key in fit
    ]
    return (
        "\n".join(
            [f"Modelling error e% (2.30), {axis} axis, surrogate data", "", head, rule, *rows]
        )
        + "\n"
    )


def _mode_match(table_hz, modes, tol=0.02):
    out = []
    for ft in table_hz:
        ok = (modes["zeta"] < 0.2) & (modes["zeta"] > 0)
        fr = modes["freq_hz"][ok]
        k = int(np.argmin(np.abs(fr - ft))) if fr.size else None
        fi = float(fr[k]) if k is not None else float("nan")
        out.append(
            dict(
                table_hz=ft,
                identified_hz=fi,
                rel_error=abs(fi - ft) / ft,
                zeta=float(modes["zeta"][ok][k]) if k is not None else float("nan"),
            )
        )
    return out


def run_gbt(
    axis: str, out: str | os.PathLike, *, seed: int = 0, quick: bool = False
) -> dict[str, Any]:
    """Produce every figure and table of ``qftsynth model gbt`` in folder ``out``.

    Returns
    -------
    dict
        The summary also written to ``summary.json`` (plus ``files`` and ``fit_table_md``).
    """
    if axis not in gbt.AXES:
        raise InputError(f"axis must be 'az' or 'el', got {axis!r}", key="axis")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError("output path exists and is not a folder", file=str(out))
    files: list[str] = []
    fmax = 6.25 if axis == "az" else 12.5
    f_hz = np.logspace(np.log10(0.02), np.log10(max(fmax, 15.0)), 1500)
    s = settings_for(axis, seed, quick)
    steps = ["family", "reduction", "identify", "figures", "calibration"]
    summary: dict[str, Any] = {"axis": axis, "seed": seed, "quick": quick}
    for step in progress(steps, total=len(steps), desc=f"model gbt {axis}"):
        if step == "family":
            fam = gbt.position_loop_family(axis)
            iv = fam.interval or interval_model(
                list(fam.transfer_functions), nominal=2, variant="numerator"
            )
            fig, env = _family_figure(axis, fam, iv, f_hz)
            files.append(str(save_figure(fig, out / "family_bode.png")))
            w = 2 * np.pi * f_hz
            covered = all(
                bool(
                    np.all(np.abs(np.squeeze(p(1j * w))) <= env["mag_hi"] * (1 + 1e-6))
                    and np.all(np.abs(np.squeeze(p(1j * w))) >= env["mag_lo"] * (1 - 1e-6))
                )
                for p in fam.plants
            )
            summary["interval"] = dict(
                variant=iv.variant,
                intervals={k: list(v) for k, v in iv.intervals().items()},
                contains_all_sources=all(iv.contains(g) for g in fam.transfer_functions),
                envelope_covers_sources=covered,
                expression_length=len(iv.expression()),
            )
        elif step == "reduction":
            files.append(
                str(save_figure(_full_vs_reduced_figure(axis, f_hz), out / "full_vs_reduced.png"))
            )
            st = gbt.structure(axis, 60.0, "full")
            flex = control.ss(st.A[2:, 2:], st.B[2:], st.C[:, 2:], st.D)  # drop the rigid body
            approx = approximate_hsv(flex)
            summary["hsv"] = dict(
                freq_hz=[r["freq_hz"] for r in gbt.mode_table(axis, "full")],
                table=[r["hsv"] for r in gbt.mode_table(axis, "full")],
                approximate_surrogate=[float(x) for x in approx],
                exact_surrogate_top=[float(x) for x in exact_hsv(flex)[: 2 * len(approx)]],
            )
        elif step == "identify":
            truth = gbt.identification_model(axis, 60.0, "full")
            model = gbt.identification_model(axis, 60.0, "reduced")
            res = identify(truth, model, s)
            modes = res.era.modes()
            selected = gbt.load_data()["modes"][axis]["selected"]
            summary["identified_modes"] = _mode_match([f for f in selected if f < s.f1], modes)
            summary["fit_errors"] = res.fit
            summary["noise_std"] = [float(x) for x in res.noise_std]
            summary["experiment"] = {
                k: getattr(s, k)
                for k in (
                    "f0",
                    "f1",
                    "period",
                    "n_sweeps",
                    "fs",
                    "fs_out",
                    "amplitude",
                    "offset",
                    "noise",
                    "markov",
                    "order",
                    "n_markov",
                )
            }
            table = fit_table_markdown(axis, res.fit, s.outputs)
            files.append(str(atomic_write_text(out / "fit_errors.md", table)))
            files.append(str(atomic_write_json(out / "fit_errors.json", {"axis": axis, **res.fit})))
            summary["fit_table_md"] = table
        elif step == "figures":
            for j, name in enumerate(s.outputs):
                fig = _ident_figure(name, OUTPUT_LABELS[name], j, res, truth, model, s)
                files.append(str(save_figure(fig, out / f"ident_{name.split('_')[0]}.png")))
            files.append(str(save_figure(_coherence_figure(res, s), out / "coherence.png")))
        else:
            summary["calibration"] = gbt.calibration_report(axis)
    files.append(str(out / "summary.json"))
    summary["files"] = sorted(files)
    atomic_write_json(out / "summary.json", summary)
    return summary
