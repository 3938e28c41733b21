"""A joint re-tune of the two axes' outer loops on the GBT 2×2 model.

The ESO of each axis (order, b0, ω0) and its feed-forward F_o are kept from a pair of bundled
SISO designs, so the ESO specs of (3.18) (ESO sensitivity, model matching) are unchanged;
the outer controllers ``C_o = k·(s/z + 1)/(s/p + 1)`` (the structure of (3.20)/(3.21) in the
SISO problems) and prefilters ``F = (s/zf + 1)/(s/pf + 1)`` of both axes are tuned together,
on the 2×2 loop of :mod:`qftsynth.gbt.coupled`, against

- the specs of ``problems/mimo/gbt-azel-torque.toml`` (per-axis ``|t_ii| <= 1.3`` of (3.19),
  coupling ``|s_ij| <= 0.01``, torque paths ``|(S·G_d)_ii| <= 0.05``,
  ``|(S·G_d)_ij| <= 5e-4``), evaluated here on the surrogate's state space;
- the SISO problems' remaining specs on the coupled loop's diagonal: the tracking bounds of
  (3.19) on ``[(I + P·C)⁻¹·P·C_r]_ii`` over ω ≤ 5 rad/s, the wind RMS bound relative to the
  legacy PID (3.22), and the reference-effort bound where the SISO problem has one.

The tuning is a minimax of the excesses (dB) with a margin, by Nelder–Mead on the logarithms of
the parameters; its evaluation grid is coarser than the checkers'.  Nothing here certifies: the
result is certified only by ``qftsynth mimo check`` (the 2×2 specs) and ``qftsynth check`` on
each SISO problem (the specs the MIMO format does not carry).

References
----------
- Ranka, T. (2016), §3.2: (3.18)–(3.22).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import control
import numpy as np
import scipy.optimize

from qftsynth.expr import parse_expression

from . import coupled as cp
from .coupled import response_on_grid as _response
from .model import load_data

__all__ = [
    "TuneTargets",
    "Evaluator",
    "retune",
    "STAGES",
    "BOX",
    "write_retuned",
    "siso_design_dict",
    "mimo_design_dict",
    "excess_summary",
]

ELEVATIONS = (5.0, 30.0, 60.0, 90.0)
TRACK_LOWER = "2.481/(s^3 + 20.67*s^2 + 13.46*s + 2.481)"
TRACK_UPPER = "(0.1162*s + 0.02906)/(0.25*s^2 + 0.1176*s + 0.02906)"
"""The tracking bounds of (3.19) as the SISO problems write them."""


@dataclass(frozen=True)
class TuneTargets:
    """Bounds of the re-tune (the MIMO problem's and the SISO problems' values)."""

    t_bound: float = 1.3
    coupling: float = 0.01
    torque: float = 0.05
    torque_cross: float = 5e-4
    track_band: float = 5.0
    wind: tuple[float, float] = (0.32, 0.45)
    ref_effort: tuple[float | None, float | None] = (12.0, None)
    track_joint: tuple[float | None, float | None] = (None, None)
    """Optional bounds on the track-joint peak encoder error of each axis
    (:meth:`Evaluator.track_joint`)."""
    counts: tuple[tuple[str, str, str, tuple[float, ...]], ...] = ()
    """Optional bounds on ``qftsynth compare``'s simulated counts, each
    ``(axis, scenario, metric, per-elevation bounds)`` (:mod:`qftsynth.gbt.counts`, on the
    compare's sampled loop at :data:`ELEVATIONS`)."""
    noise: tuple[float | None, float | None] = (None, None)
    """Optional bounds on the noise → rate-command peak ``max |C_eq·S_ii|`` of each axis (the
    compare's ``max |C_total·S|``, linear)."""


def _lead(k: float, z: float, p: float) -> control.TransferFunction:
    return control.tf([k / z, k], [1.0 / p, 1.0])


class Evaluator:
    """Excesses (dB) of a candidate pair on the 2×2 surrogate, on a fixed grid.

    Parameters
    ----------
    loops : sequence of EsoLoop
        The two axes' starting designs (their ESO and F_o are kept).
    targets : TuneTargets
    omega : ndarray, optional
        Evaluation grid (rad/s); default 1500 log-spaced points over 0.003..300 rad/s plus
        dense points around every lightly damped mode of the plant.
    """

    def __init__(
        self,
        loops: Sequence[cp.EsoLoop],
        targets: TuneTargets = TuneTargets(),
        omega: np.ndarray | None = None,
    ) -> None:
        self.loops = list(loops)
        self.t = targets
        if omega is None:
            omega = np.logspace(math.log10(0.003), math.log10(300.0), 1500)
            poles = np.linalg.eigvals(np.asarray(cp.position_plant(60.0).A))
            extra = [
                np.abs(p) * np.linspace(0.97, 1.03, 61)
                for p in poles
                if p.imag > 0 and -p.real < 0.05 * abs(p)
            ]
            omega = np.unique(np.concatenate([omega, *extra]))
        self.w = omega
        s = 1j * omega
        self.P = np.array(
            [_response(cp.position_plant(e), omega) for e in ELEVATIONS]
        )  # (4, nw, 2, 2)
        cal = load_data()["calibration"]
        from .model import velocity_controller

        self.kcv = np.stack(
            [cal[ax]["rate_gain"] * velocity_controller(ax)(s) for ax in ("az", "el")], axis=-1
        )  # (nw, 2)
        self.lower = np.abs(parse_expression(TRACK_LOWER).frequency_response(omega))
        self.upper = np.abs(parse_expression(TRACK_UPPER).frequency_response(omega))
        self.band = omega <= targets.track_band
        g = load_data()["controllers"]["legacy_pid"]
        self.pid = [
            control.tf(
                [
                    g[a]["Kd"] * g[a]["N"] + g[a]["Kp"],
                    g[a]["Kp"] * g[a]["N"] + g[a]["Ki"],
                    g[a]["Ki"] * g[a]["N"],
                ],
                [1.0, g[a]["N"], 0.0],
            )
            for a in ("az", "el")
        ]
        self.pid_rms = np.max([cp.wind_rms(e, self.pid, 0.0) for e in ELEVATIONS], axis=0)

    def _track_joint_setup(self, n: int = 16384, dt: float = 0.01) -> None:
        """The FFT grid of :meth:`track_joint`: the track-joint torque event's spectrum and the
        plant on ω_k = 2πk/(n·dt)."""
        from .sim import track_joint_torque

        t = np.arange(n) * dt
        self._tj_t = t
        self._tj_tau = np.fft.rfft(track_joint_torque(t))
        w = 2 * np.pi * np.fft.rfftfreq(n, dt)
        w[0] = 1e-9  # P has an integrator; S·G_d(0) is finite (integral action)
        self._tj_w = w
        self._tj_P = np.array([_response(cp.position_plant(e), w) for e in ELEVATIONS])
        cal = load_data()["calibration"]
        from .model import velocity_controller

        self._tj_kcv = np.stack(
            [cal[ax]["rate_gain"] * velocity_controller(ax)(1j * w) for ax in ("az", "el")], axis=-1
        )

    def track_joint(self, loops: Sequence[cp.EsoLoop]) -> np.ndarray:
        """Peak encoder error of each axis for the track-joint event on that axis (§3.2.3,
        :func:`qftsynth.gbt.sim.track_joint_torque`, unit amplitude), worst over the four
        elevations, on the continuous 2×2 loop: ``e = (S·G_d)_ii * τ`` by FFT over 164 s
        (the loop has settled long before the period ends).  Shape (2,)."""
        if not hasattr(self, "_tj_w"):
            self._track_joint_setup()
        s = 1j * self._tj_w
        ceq = np.stack([cp.equivalent_controller(L)(s) for L in loops], axis=-1)
        L = self._tj_P * ceq[None, :, None, :]
        eye = np.eye(2)
        S = np.linalg.solve(eye + L, np.broadcast_to(eye, L.shape))
        SGd = (S @ self._tj_P) / self._tj_kcv[None, :, None, :]
        out = np.zeros(2)
        for i in range(2):
            e = np.fft.irfft(SGd[:, :, i, i] * self._tj_tau[None, :], n=self._tj_t.size)
            out[i] = np.max(np.abs(e))
        return out

    def count_excesses(self, loops: Sequence[cp.EsoLoop]) -> dict[str, float]:
        """Worst excess (dB) over the elevations of every count bound of the targets, on the
        compare's sampled SISO loop of each axis (:class:`qftsynth.gbt.counts.CountEvaluator`)."""
        from .counts import CountEvaluator

        if not hasattr(self, "_counters"):
            self._counters = {ax: CountEvaluator(ax, ELEVATIONS) for ax in ("az", "el")}
        out: dict[str, float] = {}
        got: dict[str, dict] = {}
        for ax, scenario, metric, bound in self.t.counts:
            i = ("az", "el").index(ax)
            if ax not in got:
                got[ax] = self._counters[ax].counts(loops[i])
            v = got[ax][(scenario, metric)]
            with np.errstate(divide="ignore"):
                r = 20 * np.log10(np.maximum(v, 0.0) / np.asarray(bound, float))
            out[f"{scenario}.{metric}_{ax}"] = float(np.max(r))
        return out

    def loops_for(self, x: np.ndarray) -> list[cp.EsoLoop]:
        """Candidate loops from ``x = log([k, z, p, zf, pf] per axis)``."""
        v = np.exp(np.asarray(x, float)).reshape(2, 5)
        out = []
        for L, (k, z, p, zf, pf) in zip(self.loops, v, strict=True):
            out.append(
                cp.EsoLoop(
                    L.eso,
                    _lead(k, z, p),
                    L.feedforward,
                    control.tf([1.0 / zf, 1.0], [1.0 / pf, 1.0]),
                    L.name,
                )
            )
        return out

    @staticmethod
    def x_of(loops: Sequence[cp.EsoLoop]) -> np.ndarray:
        """The parameter vector of loops whose C_o and F have the tuned structures."""
        x = []
        for L in loops:
            n, d = (np.asarray(a[0][0], float) for a in (L.controller.num, L.controller.den))
            n, d = np.atleast_1d(n), np.atleast_1d(d)
            k = n[-1] / d[-1]
            z, p = n[-1] / n[0], d[-1] / d[0]
            fn, fd = (
                np.atleast_1d(np.asarray(a[0][0], float))
                for a in (L.prefilter.num, L.prefilter.den)
            )
            zf = fn[-1] / fn[0] if fn.size == 2 else 1e3
            pf = fd[-1] / fd[0]
            x += [k, z, p, zf, pf]
        return np.log(np.array(x))

    def excesses(self, loops: Sequence[cp.EsoLoop], wind: bool = True) -> dict[str, float]:
        """Worst excess (dB) of every target over the grid and the four elevations."""
        s = 1j * self.w
        ceq = np.stack([cp.equivalent_controller(L)(s) for L in loops], axis=-1)
        cr = np.stack([cp.reference_controller(L)(s) for L in loops], axis=-1)
        L = self.P * ceq[None, :, None, :]
        eye = np.eye(2)
        S = np.linalg.solve(eye + L, np.broadcast_to(eye, L.shape))
        T = L @ S
        SP = S @ self.P
        SGd = SP / self.kcv[None, :, None, :]
        Tr = SP * cr[None, :, None, :]
        # u = (I + C·P)⁻¹·C_r·r, diagonal
        CS = ceq[None, :, :, None] * S
        Ur = (np.broadcast_to(eye, L.shape) - CS @ self.P) * cr[None, :, None, :]
        db = lambda m, b: float(20 * np.log10(np.max(np.abs(m)) / b))  # noqa: E731
        out: dict[str, float] = {}
        for i, ax in enumerate(("az", "el")):
            out[f"t{i + 1}{i + 1}"] = db(T[..., i, i], self.t.t_bound)
            out[f"sGd{i + 1}{i + 1}"] = db(SGd[..., i, i], self.t.torque)
            tr = np.abs(Tr[:, self.band, i, i])
            out[f"track_hi_{ax}"] = float(np.max(20 * np.log10(tr / self.upper[self.band])))
            out[f"track_lo_{ax}"] = float(np.max(20 * np.log10(self.lower[self.band] / tr)))
            if self.t.ref_effort[i] is not None:
                out[f"ref_effort_{ax}"] = db(Ur[..., i, i], self.t.ref_effort[i])
        out["s12"] = db(S[..., 0, 1], self.t.coupling)
        out["s21"] = db(S[..., 1, 0], self.t.coupling)
        out["sGd12"] = db(SGd[..., 0, 1], self.t.torque_cross)
        out["sGd21"] = db(SGd[..., 1, 0], self.t.torque_cross)
        if any(b is not None for b in self.t.track_joint):
            tj = self.track_joint(loops)
            for i, ax in enumerate(("az", "el")):
                if self.t.track_joint[i] is not None:
                    out[f"track_joint_{ax}"] = float(20 * np.log10(tj[i] / self.t.track_joint[i]))
        for i, ax in enumerate(("az", "el")):
            if self.t.noise[i] is not None:
                out[f"noise_{ax}"] = db(ceq[None, :, i] * S[..., i, i], self.t.noise[i])
        if self.t.counts:
            out.update(self.count_excesses(loops))
        if wind:
            ctr = [cp.equivalent_controller(L) for L in loops]
            stable = all(cp.closed_loop_poles(e, ctr).real.max() < 0 for e in ELEVATIONS)
            if not stable:
                out["stability"] = math.inf
                return out
            r = np.max([cp.wind_rms(e, ctr) for e in ELEVATIONS], axis=0) / self.pid_rms
            for i, ax in enumerate(("az", "el")):
                out[f"wind_{ax}"] = float(20 * np.log10(r[i] / self.t.wind[i]))
        return out


def retune(
    loops: Sequence[cp.EsoLoop],
    targets: TuneTargets = TuneTargets(),
    margin_db: float = 0.1,
    maxiter: int = 3000,
    x0: np.ndarray | None = None,
    box: Sequence[tuple[float, float]] | None = None,
    track_weight: float = 1.0,
) -> tuple[list[cp.EsoLoop], dict[str, float], dict[str, Any]]:
    """Minimax re-tune of both axes' C_o and F (module docstring).

    ``loops`` give the ESO and F_o (kept) and, unless ``x0`` is given, the starting C_o and F
    (``x0 = log([k, z, p, zf, pf]`` of az, then el``)).  ``box`` gives (low, high) of each of
    the ten parameters (the SISO problems' ranges, :data:`BOX`): the candidate is clipped
    into it and pays its distance outside (log units), so the result lies in the box.
    ``track_weight`` multiplies the tracking excesses in the objective (their margin is 0,
    so a small violation is otherwise cheaper than any other target's).

    Returns
    -------
    loops, excesses, info
        The tuned loops, their excesses on the evaluation grid (dB; ≤ −margin_db is the
        aim) and the optimiser's record.
    """
    ev = Evaluator(loops, targets)
    x0 = ev.x_of(loops) if x0 is None else np.asarray(x0, float)

    lo, hi = (None, None) if box is None else np.log(np.array(box, float)).T

    def f(x: np.ndarray) -> float:
        out = 0.0
        if box is not None:
            xc = np.clip(x, lo, hi)
            out, x = 100.0 * float(np.sum(np.abs(x - xc))), xc
        ex = ev.excesses(ev.loops_for(x), wind=False)
        # aim: every excess <= -margin, except tracking, which tends to 0 dB at ω → 0 for
        # every design with integral action (T_r(0) = 1 = the lower bound): <= 0 there
        v = np.array([e + (0.0 if k.startswith("track") else margin_db) for k, e in ex.items()])
        pos = np.maximum(v, 0.0)
        if track_weight != 1.0:
            pos = pos * np.array(
                [track_weight if k.startswith(("track_hi", "track_lo")) else 1.0 for k in ex]
            )
        return out + float(pos.max() + pos.sum())

    best = scipy.optimize.minimize(
        f,
        x0,
        method="Nelder-Mead",
        options={"maxiter": maxiter, "xatol": 1e-4, "fatol": 1e-4, "adaptive": True},
    )
    xbest = best.x if box is None else np.clip(best.x, lo, hi)
    tuned = ev.loops_for(xbest)
    ex = ev.excesses(tuned, wind=True)
    info = {
        "start": dict(zip(_names(), np.exp(x0).tolist(), strict=True)),
        "tuned": dict(zip(_names(), np.exp(xbest).tolist(), strict=True)),
        "iterations": int(best.nit),
        "evaluations": int(best.nfev),
        "start_excess_db": ev.excesses(ev.loops_for(x0), wind=True),
        "margin_db": margin_db,
        "track_joint_peaks": ev.track_joint(tuned).tolist(),
    }
    return tuned, ex, info


BOX = 2 * ((0.1, 1000.0), (0.01, 10.0), (0.3, 100.0), (0.05, 1000.0), (0.05, 20.0))
"""The ranges of ``k, z, p, zf, pf`` in ``gbt_az_b0.toml`` / ``gbt_el_b0.toml``, az then el."""


def _names() -> list[str]:
    return [f"{ax}.{n}" for ax in ("az", "el") for n in ("Co.k", "Co.z", "Co.p", "F.zf", "F.pf")]


def excess_summary(ex: Mapping[str, float]) -> str:
    """One line: every excess, worst first."""
    return ", ".join(f"{k} {v:+.2f}" for k, v in sorted(ex.items(), key=lambda kv: -kv[1]))


def _coeffs(tf: control.TransferFunction) -> dict[str, list[float]]:
    n, d = (np.atleast_1d(np.asarray(a[0][0], float)) for a in (tf.num, tf.den))
    return {"num": [float(v) for v in n / d[0]], "den": [float(v) for v in d / d[0]]}


def siso_design_dict(
    loop: cp.EsoLoop, problem: str, name: str, description: str, parameters: Mapping[str, Any]
) -> dict:
    """A ``qftsynth-design/1`` document of one axis (C_o, F and the ESO block), unchecked."""
    return {
        "format": "qftsynth-design/1",
        "problem": problem,
        "name": name,
        "description": description,
        "status": "unchecked",
        "controller": _coeffs(loop.controller),
        "prefilter": _coeffs(loop.prefilter),
        "eso": {
            "order": loop.eso.order,
            "b0": loop.eso.b0,
            "omega0": loop.eso.omega0,
            "feedforward": _coeffs(loop.feedforward),
        },
        "parameters": dict(parameters),
    }


def mimo_design_dict(
    loops: Sequence[cp.EsoLoop],
    name: str,
    siso_names: Sequence[str],
    description: str,
    parameters: Mapping[str, Any],
) -> dict:
    """The ``qftsynth-mimo-design/1`` document ``diag(C_eq,az, C_eq,el)`` of two loops."""
    params = {
        ax: {"design": n, "order": L.eso.order, "b0": L.eso.b0, "omega0": L.eso.omega0}
        for ax, n, L in zip(("az", "el"), siso_names, loops, strict=True)
    }
    params.update(parameters)
    return {
        "format": "qftsynth-mimo-design/1",
        "problem": "gbt-azel-torque",
        "name": name,
        "description": description,
        "controller": {"diagonal": [_coeffs(cp.equivalent_controller(L)) for L in loops]},
        "parameters": params,
    }


STAGES: tuple[tuple[str, TuneTargets], ...] = (
    ("frequency-domain specs", TuneTargets()),
    (
        "+ track-joint peaks <= the hand design's (az 0.020581, el 0.023189)",
        TuneTargets(track_joint=(0.020581, 0.023189)),
    ),
    ("+ track-joint peaks <= az 0.0198, el 0.0224", TuneTargets(track_joint=(0.0198, 0.0224))),
)
"""The re-tune's stages, each started from the previous one's result: the specs of
``gbt-azel-torque.toml`` with the SISO b0 problems' tracking, wind and reference-effort bounds,
then in addition the continuous track-joint peak encoder errors at the hand design's
(:meth:`Evaluator.track_joint` of ``gbt_az_thesis`` / ``gbt_el_thesis``: 0.020581, 0.023189),
then about 4 % below them (the sampled-loop simulation of ``qftsynth compare`` differs from
the continuous one by up to 1 %)."""
START = ("gbt_az_b0_synth", "gbt_el_b0_synth")


def write_retuned(root: str | None = None) -> dict[str, Any]:
    """Run :data:`STAGES` from the b0-free designs and write the designs of stages 1 and 3.

    Files (``problems/mimo/designs/``): ``gbt-azel_retune.json`` (stage 1) and
    ``gbt-azel_retune_tj.json`` (stage 3), each with its two SISO designs
    ``..._az.json`` / ``..._el.json`` (problem ``gbt_az_b0`` / ``gbt_el_b0``, unchecked: certify
    with ``qftsynth check``).  Returns the stages' records.
    """
    import json
    from pathlib import Path

    from qftsynth.design import load_design

    base = Path(root) if root else Path(__file__).resolve().parents[2]
    out = base / "problems" / "mimo" / "designs"
    loops = [
        cp.eso_loop_from_design(load_design(base / "problems" / "designs" / f"{n}.json"), n)
        for n in START
    ]
    x = None
    records: dict[str, Any] = {}
    for k, (label, tg) in enumerate(STAGES, start=1):
        tuned, ex, info = retune(loops, tg, x0=x)
        x = Evaluator.x_of(tuned)
        records[f"stage {k}"] = {"label": label, "grid_excess_db": ex, **info}
        if k not in (1, len(STAGES)):
            continue
        name = "gbt-azel_retune" if k == 1 else "gbt-azel_retune_tj"
        desc = (
            f"joint re-tune of C_o and F of both axes on the 2x2 loop, stage {k} of "
            "qftsynth.gbt.coupled_design.STAGES ("
            + "; ".join(s[0] for s in STAGES[:k])
            + "), from gbt_az_b0_synth / gbt_el_b0_synth: ESO (b0, omega0) and F_o kept"
        )
        sisos = [f"{name}_az", f"{name}_el"]
        for L, n, ax in zip(tuned, sisos, ("az", "el"), strict=True):
            vals = {kk.split(".", 1)[1]: v for kk, v in info["tuned"].items() if kk.startswith(ax)}
            d = siso_design_dict(
                L, f"gbt_{ax}_b0", n, desc, {"start": START[0 if ax == "az" else 1], **vals}
            )
            (out / f"{n}.json").write_text(json.dumps(d, indent=1) + "\n", encoding="utf-8")
        m = mimo_design_dict(
            tuned,
            name,
            sisos,
            desc + "; channel i is C_eq = H1'*(F_o*C_o + H2)",
            {
                "retune": {
                    "stage": k,
                    "evaluations": info["evaluations"],
                    "grid_excess_db": ex,
                    "track_joint_peaks": info["track_joint_peaks"],
                }
            },
        )
        (out / f"{name}.json").write_text(json.dumps(m, indent=1) + "\n", encoding="utf-8")
    return records


if __name__ == "__main__":
    import json as _json

    print(_json.dumps(write_retuned(), indent=1, default=float))
