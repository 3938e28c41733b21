"""A documented surrogate of the Green Bank Telescope (GBT) azimuth and elevation servo plants.

This is *not* the NRAO model: the dissertation's FEA model is not public.  The surrogate
uses the published modal data of Ranka (2016) Table 2.1 (frequencies, Hankel singular
values, damping 0.005 of §2.1.2), a rigid-body integrator and a PI velocity loop with a
first-order roll-off closed on the (collocated) motor tachometer, as in Fig. 2.14.  Unknown
gains are calibrated so that the dissertation's legacy PID (3.17) and hand-shaped ESO design
(§3.2) behave plausibly; see ``docs/gbt-model.md`` for every assumption and the figures.

Elevation dependence enters through the residues of the encoder and tip outputs only (the
zeros), not the poles, which is the dissertation's finding in §2.1.5.

All numbers live in ``qftsynth/gbt/data/*.toml`` (package data, so an installed wheel carries
them; read with :mod:`importlib.resources`).

References
----------
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*. PhD
  dissertation, Case Western Reserve University, chapter 2 (Table 2.1, Figs. 2.2 and 2.14) and
  chapter 3.
"""

from __future__ import annotations

import functools
import math
import tomllib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from importlib import resources
from importlib.resources.abc import Traversable
from typing import Any

import control
import numpy as np

from qftsynth.errors import InputError
from qftsynth.modeling.modal import modal_state_space

__all__ = [
    "DATA_DIR",
    "AXES",
    "TS",
    "GbtFamily",
    "load_data",
    "mode_table",
    "structure",
    "velocity_controller",
    "identification_model",
    "position_loop",
    "position_loop_family",
    "legacy_pid",
    "pid_backward_euler",
    "wind_filter",
    "hand_eso_controller",
    "calibration_report",
]

# package data, not a path relative to the source tree: a wheel install has no problems/ folder
DATA_DIR: Traversable = resources.files("qftsynth") / "gbt" / "data"
AXES = ("az", "el")
TS = 0.02
"""Sampling time of the GBT position loop (s)."""


@functools.cache
def _load_file(name: str) -> dict[str, Any]:
    path = DATA_DIR / name
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise InputError("GBT data file not found", file=str(path)) from exc


def load_data() -> dict[str, dict[str, Any]]:
    """Return the three data files ``{"modes": ..., "calibration": ..., "controllers": ...}``.

    Returns
    -------
    dict
        The parsed JSON of ``modes``, ``calibration`` and ``controllers`` under those keys.
    """
    return {k: _load_file(f"{k}.toml") for k in ("modes", "calibration", "controllers")}


def _check_axis(axis: str) -> str:
    if axis not in AXES:
        raise InputError(f"axis must be 'az' or 'el', got {axis!r}", key="axis")
    return axis


def _check_elevation(elevation: float) -> float:
    el = float(elevation)
    if not (-1.0 <= el <= 95.0) or not math.isfinite(el):
        raise InputError(
            f"elevation must be in [0, 95] degrees, got {elevation!r}", key="elevation"
        )
    return el


def mode_table(axis: str, model: str = "reduced") -> list[dict[str, float]]:
    """Flexible modes of the surrogate with their HSV and calibrated residue factors.

    Parameters
    ----------
    axis : {"az", "el"}
    model : {"reduced", "full"}
        ``reduced``: the dissertation's selected modes (Table 2.1 boldface);
        ``full``: every tabulated non-rigid mode.

    Returns
    -------
    list of dict
        Keys ``freq_hz, hsv, motor, tach, enc, enc_el, tip, tip_el, selected``.
    """
    _check_axis(axis)
    if model not in ("reduced", "full"):
        raise InputError(f"model must be 'reduced' or 'full', got {model!r}", key="model")
    modes = load_data()["modes"][axis]
    cal = load_data()["calibration"][axis]
    sel = list(modes["selected"])
    rows = []
    for f, g in zip(modes["freq_hz"], modes["hsv"], strict=True):
        if not math.isfinite(g):
            continue  # rigid-body rows; the surrogate has its own rigid-body mode
        chosen = f in sel
        if model == "reduced" and not chosen:
            continue
        if chosen:
            k = sel.index(f)
            fac = {n: float(cal[n][k]) for n in ("tach", "enc", "enc_el", "tip", "tip_el")}
        else:
            fac = {n: float(cal["other"][n]) for n in ("tach", "enc", "enc_el", "tip", "tip_el")}
        rows.append(
            dict(
                freq_hz=float(f),
                hsv=float(g),
                motor=f in modes["motor_gearbox"],
                selected=chosen,
                **fac,
            )
        )
    return sorted(rows, key=lambda r: r["freq_hz"])


def _elevation_shift(elevation: float) -> float:
    nominal = load_data()["calibration"]["nominal_elevation"]
    return math.sin(math.radians(elevation)) - math.sin(math.radians(nominal))


def structure(
    axis: str = "az", elevation: float = 60.0, model: str = "reduced"
) -> control.StateSpace:
    """Open-velocity-loop structure: motor torque to tach, encoder and feed-arm tip acceleration.

    Modal form (2.8) with a rigid-body mode (1/(J s²)) and the flexible modes of
    :func:`mode_table`.  The base residue of mode i is ``r_i = κ·γ_i·4ζω_i`` — the inverse
    of (2.9) for a SISO block — with κ = ``hsv_scale`` (``motor_hsv_scale`` for
    motor-gearbox modes).  Output residues are r_i times per-mode factors; the encoder and
    tip factors depend on elevation, the tach factors do not (collocated with the torque),
    so the poles are elevation-independent.

    Parameters
    ----------
    axis : {"az", "el"}
        The telescope axis.
    elevation : float
        Elevation angle in degrees (it moves the encoder and tip residues, not the poles).
    model : {"reduced", "full"}
        The modes kept (:func:`mode_table`).

    Returns
    -------
    control.StateSpace
        Inputs ``["torque"]``, outputs ``["tach", "encoder", "tip_accel"]``.
    """
    _check_axis(axis)
    el = _check_elevation(elevation)
    cal = load_data()["calibration"][axis]
    zeta = load_data()["modes"]["damping"]
    ds = _elevation_shift(el)
    rows = mode_table(axis, model)
    J = float(cal["inertia"])
    freqs = [0.0] + [r["freq_hz"] for r in rows]
    b = [1.0 / math.sqrt(J)]
    c_tach, c_enc, c_tip = (
        [1.0 / math.sqrt(J)],
        [1.0 / math.sqrt(J)],
        [cal["tip_rigid"] / math.sqrt(J)],
    )
    for r in rows:
        kappa = cal["motor_hsv_scale"] if r["motor"] else cal["hsv_scale"]
        w = 2 * math.pi * r["freq_hz"]
        res = kappa * r["hsv"] * 4 * zeta * w
        # split the residue symmetrically between participation and mode shape
        sq = math.sqrt(res)
        b.append(sq)
        c_tach.append(sq * r["tach"])
        c_enc.append(sq * (r["enc"] + r["enc_el"] * ds))
        c_tip.append(sq * (r["tip"] + r["tip_el"] * ds))
    n = len(freqs)
    zero = np.zeros(n)
    return modal_state_space(
        freqs,
        zeta,
        np.asarray(b),
        c_pos=np.vstack([zero, c_enc, zero]),
        c_vel=np.vstack([c_tach, zero, zero]),
        c_acc=np.vstack([zero, zero, c_tip]),
        inputs=["torque"],
        outputs=["tach", "encoder", "tip_accel"],
    )


def velocity_controller(axis: str = "az") -> control.TransferFunction:
    """PI velocity controller with roll-off, Kc·(s + ωI)/s · ω_f/(s + ω_f) (calibrated).

    Parameters
    ----------
    axis : {"az", "el"}
        The telescope axis (its calibrated gains).

    Returns
    -------
    control.TransferFunction
        The continuous velocity controller.
    """
    cal = load_data()["calibration"][_check_axis(axis)]
    kc, wi, wf = cal["vel_gain"], cal["vel_integral"], cal["vel_rolloff"]
    return control.tf([kc * wf, kc * wf * wi], [1.0, wf, 0.0])


def identification_model(
    axis: str = "az", elevation: float = 60.0, model: str = "reduced"
) -> control.StateSpace:
    """Closed-velocity-loop, open-position-loop model of the identification set-up (Fig. 2.14).

    The velocity loop compares ``rate_gain·rate_cmd`` with the motor tach; ``torque`` is a
    disturbance torque added to the motor torque (used for wind, (3.22)).

    Parameters
    ----------
    axis : {"az", "el"}
        The telescope axis.
    elevation : float
        Elevation angle in degrees.
    model : {"reduced", "full"}
        The modes kept (:func:`mode_table`).

    Returns
    -------
    control.StateSpace
        Inputs ``["rate_cmd", "torque"]``, outputs ``["encoder", "tach", "tip_accel"]``.
    """
    cal = load_data()["calibration"][_check_axis(axis)]
    g = structure(axis, elevation, model)
    g = control.ss(
        g.A,
        g.B,
        g.C,
        g.D,
        inputs=["tau"],
        outputs=["tach", "encoder", "tip_accel"],
        name="structure",
    )
    cv = control.ss(velocity_controller(axis))
    cv = control.ss(cv.A, cv.B, cv.C, cv.D, inputs=["verr"], outputs=["tau_c"], name="velocity_pi")
    verr = control.summing_junction(inputs=["vref", "-tach"], output="verr", name="sum_v")
    tau = control.summing_junction(inputs=["tau_c", "torque"], output="tau", name="sum_t")
    kref = control.ss(
        [], [], [], [[cal["rate_gain"]]], inputs=["rate_cmd"], outputs=["vref"], name="kref"
    )
    sys = control.interconnect(
        [g, cv, verr, tau, kref],
        inplist=["rate_cmd", "torque"],
        outlist=["encoder", "tach", "tip_accel"],
        inputs=["rate_cmd", "torque"],
        outputs=["encoder", "tach", "tip_accel"],
    )
    return control.ss(
        sys.A,
        sys.B,
        sys.C,
        sys.D,
        inputs=["rate_cmd", "torque"],
        outputs=["encoder", "tach", "tip_accel"],
    )


def position_loop(axis: str = "az", elevation: float = 60.0) -> control.StateSpace:
    """Open position loop of the surrogate (velocity loop closed), reduced model.

    Parameters
    ----------
    axis : {"az", "el"}
    elevation : float
        Elevation angle in degrees.

    Returns
    -------
    control.StateSpace
        Inputs ``["rate_cmd", "torque"]``, outputs ``["encoder", "tip_accel"]``.  The
        ``tip_accel`` output is the feed-arm tip acceleration (x-el for az, el for el).
    """
    sys = identification_model(axis, elevation, "reduced")
    keep = [0, 2]
    return control.ss(
        sys.A,
        sys.B,
        sys.C[keep],
        sys.D[keep],
        inputs=["rate_cmd", "torque"],
        outputs=["encoder", "tip_accel"],
    )


def siso_position_loop(axis: str = "az", elevation: float = 60.0) -> control.StateSpace:
    """The rate_cmd → encoder channel of :func:`position_loop`.

    Parameters
    ----------
    axis : {"az", "el"}
        The telescope axis.
    elevation : float
        Elevation angle in degrees.

    Returns
    -------
    control.StateSpace
        The SISO rate-command → encoder model (rad/s → rad).
    """
    sys = position_loop(axis, elevation)
    return control.ss(
        sys.A, sys.B[:, :1], sys.C[:1], sys.D[:1, :1], inputs=["rate_cmd"], outputs=["encoder"]
    )


@dataclass(frozen=True)
class GbtFamily(Sequence):
    """The surrogate's plant family over elevation; behaves as a list of SISO plants.

    Attributes
    ----------
    axis : str
    elevations : tuple of float
        Degrees, in the order of ``plants``.
    plants : tuple of control.StateSpace
        rate_cmd → encoder models (state space: order-16 lightly damped transfer-function
        polynomials lose digits, so prefer these for closed-loop work).
    transfer_functions : tuple of control.TransferFunction
        The same plants as transfer functions sharing one denominator (the poles do not
        depend on elevation).
    interval : IntervalModel or None
        Numerator-only interval model (2.10)–(2.18) about the nominal elevation (az only).
    """

    axis: str
    elevations: tuple[float, ...]
    plants: tuple[control.StateSpace, ...]
    transfer_functions: tuple[control.TransferFunction, ...]
    interval: Any = field(default=None)

    def __len__(self) -> int:
        return len(self.plants)

    def __getitem__(self, i):
        return self.plants[i]

    def __iter__(self) -> Iterator[control.StateSpace]:
        return iter(self.plants)

    @property
    def nominal(self) -> control.StateSpace:
        """The plant at the nominal elevation (60°)."""
        nom = load_data()["calibration"]["nominal_elevation"]
        return self.plants[self.elevations.index(nom)]


@functools.lru_cache(maxsize=8)
def _family(axis: str, elevations: tuple[float, ...]):
    plants = tuple(siso_position_loop(axis, e) for e in elevations)
    return plants, tuple(_ss_to_tf(p) for p in plants)


def _ss_to_tf(sys: control.StateSpace) -> control.TransferFunction:
    """SISO state space to transfer function with the (shared) poles as denominator.

    The numerator is det(sI − A + BC) − (1 − D)·det(sI − A), so every elevation gets the
    *identical* denominator det(sI − A) (A does not depend on elevation); this is what the
    numerator-only interval model of §2.1.5 presumes.
    """
    A, B, C, D = (np.asarray(m) for m in (sys.A, sys.B, sys.C, sys.D))
    den = np.real(np.poly(A))
    num = np.real(np.poly(A - B @ C)) - den * (1.0 - D[0, 0])
    # drop leading coefficients that are pure round-off of the cancelling s^n terms
    k = 0
    while k < num.size - 1 and abs(num[k]) <= 1e-9 * max(1.0, abs(den[k])):
        k += 1
    num = num[k:]
    return control.tf(num, den)


def position_loop_family(axis: str = "az", elevations: Sequence[float] | None = None) -> GbtFamily:
    """Plant family of the open position loop over elevations 5°, 30°, 60°, 90°.

    Parameters
    ----------
    axis : {"az", "el"}
        The telescope axis.
    elevations : sequence of float, optional
        Elevations in degrees (default: the calibration data's, 5°, 30°, 60°, 90°).

    Returns
    -------
    GbtFamily
        A sequence of rate_cmd → encoder ``control.StateSpace`` models (``.transfer_functions``
        for the same as transfer functions) plus, for az, the numerator-only interval model
        about 60° (``.interval``).
    """
    _check_axis(axis)
    if elevations is None:
        elevations = load_data()["calibration"]["elevations"]
    els = tuple(_check_elevation(e) for e in elevations)
    plants, tfs = _family(axis, els)
    interval = None
    nom = load_data()["calibration"]["nominal_elevation"]
    if axis == "az" and nom in els:
        from qftsynth.modeling.interval import interval_model

        interval = interval_model(list(tfs), nominal=els.index(nom), variant="numerator")
    return GbtFamily(
        axis=axis, elevations=els, plants=plants, transfer_functions=tfs, interval=interval
    )


def pid_backward_euler(
    Kp: float, Ki: float, Kd: float, N: float, Ts: float = TS
) -> control.TransferFunction:
    """Parallel PID with filtered derivative, backward Euler (3.17).

    ``C(z) = Kp + Ki·Ts·z/(z − 1) + Kd·N/(1 + N·Ts·z/(z − 1))``, i.e. ``1/s → Ts·z/(z − 1)``
    in ``Kp + Ki/s + Kd·N/(1 + N/s)``.

    Parameters
    ----------
    Kp, Ki, Kd : float
        Proportional, integral (1/s) and derivative (s) gains.
    N : float
        Derivative filter bandwidth, rad/s.
    Ts : float
        Sample time in seconds (default :data:`TS`, 0.02 s).

    Returns
    -------
    control.TransferFunction
        ``C(z)`` with ``dt = Ts`` (Ranka (2016), eq. (3.17)).
    """
    for key, v in dict(Kp=Kp, Ki=Ki, Kd=Kd, N=N, Ts=Ts).items():
        if (
            isinstance(v, bool)
            or not isinstance(v, (int, float, np.integer, np.floating))
            or not math.isfinite(v)
        ):
            raise InputError("must be a finite number", key=key)
    if Ts <= 0:
        raise InputError("must be > 0", key="Ts")
    z = control.tf([1.0, 0.0], [1.0], Ts)
    integ = Ts * z / (z - 1)
    return control.minreal(Kp + Ki * integ + Kd * N / (1 + N * integ), verbose=False)


def legacy_pid(axis: str = "az") -> control.TransferFunction:
    """Legacy GBT position PID (3.17), discrete with Ts = 0.02 s, backward Euler.

    C(z) = Kp + Ki·Ts·z/(z−1) + Kd·N/(1 + N·Ts·z/(z−1)).

    Parameters
    ----------
    axis : {"az", "el"}
        The telescope axis (its gains are in the bundled controller data).

    Returns
    -------
    control.TransferFunction
        ``C(z)`` with the data's sample time, 0.02 s (Ranka (2016), eq. (3.17)).
    """
    c = load_data()["controllers"]["legacy_pid"]
    g = c[_check_axis(axis)]
    return pid_backward_euler(g["Kp"], g["Ki"], g["Kd"], g["N"], Ts=float(c["Ts"]))


def wind_filter() -> control.TransferFunction:
    """Wind torque shaping filter H(s) of (3.22).

    Returns
    -------
    control.TransferFunction
        The continuous filter that shapes white noise into the wind torque (Ranka (2016),
        eq. (3.22)).
    """
    w = load_data()["controllers"]["wind_filter"]
    return control.tf(w["num"], w["den"])


def hand_eso_controller(axis: str = "az") -> control.TransferFunction:
    """Feedback part C_total = H1'·(F_o·C_o + H2) of the hand-shaped ESO design of §3.2.

    Only used to calibrate and check the surrogate (docs/architecture.md#the-linear-eso);
    ``qftsynth.eso`` is
    the library implementation.

    Parameters
    ----------
    axis : {"az", "el"}
        The telescope axis.

    Returns
    -------
    control.TransferFunction
        The continuous feedback controller ``C_total`` (Ranka (2016), Fig. 3.4).
    """
    e = load_data()["controllers"]["eso"][_check_axis(axis)]
    w0, b0 = float(e["omega0"]), float(e["b0"])
    if e["order"] != 2:
        raise InputError("only order-2 hand designs are stored", key=f"eso.{axis}.order")
    from qftsynth.eso import ExtendedStateObserver, total_controller

    nt = e["notch"]
    wn, a, b = nt["omega_n"], nt["a"], nt["b"]
    fo = control.tf([1.0, 2 * a * wn, wn**2], [1.0, 2 * b * wn, wn**2])
    co = e["Co"]
    c_o = co["gain"] * control.tf([1 / co["zero"], 1.0], [1 / co["pole"], 1.0])
    return control.minreal(
        total_controller(ExtendedStateObserver(2, b0, w0), c_o, fo), verbose=False
    )


def _peak(sys, omega: np.ndarray) -> float:
    return float(np.max(np.abs(sys(1j * omega))))


def calibration_report(
    axis: str = "az", elevations: Sequence[float] | None = None
) -> dict[str, Any]:
    """The calibration figures of merit of the surrogate at each elevation.

    For the legacy PID: the discrete loop with the plant discretised by ZOH at Ts, its
    stability, step overshoot (%) and 2 % settling time (s).  For the hand ESO design: the
    continuous closed loop P·C_total, its stability and peak |T|.

    Parameters
    ----------
    axis : {"az", "el"}
        The telescope axis.
    elevations : sequence of float, optional
        Elevations in degrees (default: the calibration data's, 5°, 30°, 60°, 90°).

    Returns
    -------
    dict
        ``{"axis", "rows": [{"elevation", "pid_stable", "pid_overshoot_pct",
        "pid_settling_s", "eso_stable", "eso_peak_T", "pid_peak_T"}, ...]}``.
    """
    if elevations is None:
        elevations = load_data()["calibration"]["elevations"]
    pid = legacy_pid(axis)
    Ts = pid.dt
    ceso = hand_eso_controller(axis)
    omega = np.logspace(-2, np.log10(np.pi / Ts) - 0.01, 4000)
    rows = []
    for el in elevations:
        # state space, not the transfer function: order-16 polynomials with ζ = 0.005 lose
        # digits in a tf→ss round trip, enough to misjudge stability
        pss = siso_position_loop(axis, el)
        pd = control.c2d(pss, Ts, "zoh")
        lp = control.series(control.ss(pid), pd)
        tpid = control.feedback(lp, 1)
        pid_stable = bool(np.all(np.abs(tpid.poles()) < 1.0))
        t = np.arange(0.0, 80.0, Ts)
        resp = control.step_response(tpid, t)
        y = np.squeeze(resp.outputs)
        info = control.step_info(y, t, SettlingTimeThreshold=0.02)
        ls = control.series(control.ss(ceso), pss)
        teso = control.feedback(ls, 1)
        eso_stable = bool(np.all(teso.poles().real < 0))
        z = np.exp(1j * omega * Ts)
        rows.append(
            dict(
                elevation=float(el),
                pid_stable=pid_stable,
                pid_overshoot_pct=float(info["Overshoot"]),
                pid_settling_s=float(info["SettlingTime"]),
                pid_peak_T=float(np.max(np.abs(tpid(z)))),
                eso_stable=eso_stable,
                eso_peak_T=_peak(teso, omega),
            )
        )
    return {"axis": axis, "rows": rows}
