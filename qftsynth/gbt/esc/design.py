"""ESC design parameters in the documented signal conventions.

The conventions are in docs/architecture.md#extremum-seeking-signal-conventions.

Per channel p:

- command ``c_p = θ_D,p + a_p sin(ω_p t + β_p) + θ̂_p``, output ``θ_p = G_act[c_p]``
- ``y_f = 1/(s+h) · s/(s+h_w) [f]`` (``h_w = 0``: no high-pass, the thesis's ``1/(s+h)``)
- ``ξ_p = k_p sin(ω_p t + β_p − φ_p) y_f``
- ``θ̂_p = (1/s)(p_c/(s+p_c)) [ξ_p]``

so a design is ``(k, a, ω, β, φ, h, p_c, h_w)``; angles rad, amplitudes rad, frequencies rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from qftsynth.gbt.esc.scenario import Plant, Scenario

__all__ = ["ESCDesign", "actuator_response", "compensating_phase", "output_path", "thesis_design"]

Pair = tuple[float, float]


@dataclass(frozen=True)
class ESCDesign:
    """One extremum-seeking controller (the free parameters of Figs 4.4/4.5, (4.15)).

    Attributes
    ----------
    k : (float, float)
        Demodulation gains k_p.
    a : (float, float)
        Commanded dither amplitudes a_p, rad.
    omega : (float, float)
        Dither frequencies ω_p, rad/s.
    dither_phase : (float, float)
        β_p, rad.
    demod_phase : (float, float)
        φ_p, rad (the lag the demodulator compensates).
    washout : float
        h of ``y_f = 1/(s+h)[f]``, 1/s.
    lowpass : float
        p_c of ``C_i = p_c/(s+p_c)``, 1/s.
    highpass : float
        h_w of the washout ``s/(s+h_w)`` after ``1/(s+h)``, 1/s; 0 (default) is the thesis's
        output path ``1/(s+h)``, whose DC gain 1/h lets the mean signal through to the
        demodulator (the self-dither of docs/theory/esc-stability.md).
    """

    k: Pair
    a: Pair
    omega: Pair
    dither_phase: Pair
    demod_phase: Pair
    washout: float
    lowpass: float
    highpass: float = 0.0

    def to_json(self) -> dict:
        """The ``params`` object of ``esc_design.json`` (issue 5 §6).

        Returns
        -------
        dict
            JSON-ready pairs and filter corners.
        """
        return {
            "k": list(self.k),
            "a": list(self.a),
            "omega": list(self.omega),
            "dither_phase": list(self.dither_phase),
            "demod_phase": list(self.demod_phase),
            "washout": self.washout,
            "lowpass": self.lowpass,
            "highpass": self.highpass,
        }

    @classmethod
    def from_json(cls, d: dict) -> ESCDesign:
        """Inverse of :meth:`to_json` (a file without ``highpass`` has none: h_w = 0).

        Parameters
        ----------
        d : dict
            The ``params`` object.

        Returns
        -------
        ESCDesign
            The design.
        """
        pair = lambda key: (float(d[key][0]), float(d[key][1]))  # noqa: E731
        return cls(
            k=pair("k"),
            a=pair("a"),
            omega=pair("omega"),
            dither_phase=pair("dither_phase"),
            demod_phase=pair("demod_phase"),
            washout=float(d["washout"]),
            lowpass=float(d["lowpass"]),
            highpass=float(d.get("highpass", 0.0)),
        )

    def with_amplitude(self, a: float | Pair) -> ESCDesign:
        """Copy with a new dither amplitude (a scalar sets both channels).

        Parameters
        ----------
        a : float or pair of float
            Dither amplitude(s), rad.

        Returns
        -------
        ESCDesign
            The copy.
        """
        if isinstance(a, (int, float, np.integer, np.floating)):
            pair = (float(a), float(a))
        else:
            pair = (float(a[0]), float(a[1]))
        return replace(self, a=pair)


def actuator_response(plant: Plant, omega: float) -> complex:
    """:math:`G_{act}(jω)e^{-jωτ}` of (2.19), τ = ``plant.delay`` (exact, no Padé)."""
    s = 1j * omega
    return complex(np.polyval(plant.num, s) / np.polyval(plant.den, s) * np.exp(-s * plant.delay))


def output_path(omega: float, washout: float, highpass: float = 0.0) -> complex:
    """Response of the output path ``1/(s+h) · s/(s+h_w)`` at s = jω (h_w = 0: ``1/(s+h)``)."""
    s = 1j * omega
    return complex(1.0 / (s + washout) * (s / (s + highpass) if highpass > 0.0 else 1.0))


def compensating_phase(plant: Plant, omega: float, washout: float, highpass: float = 0.0) -> float:
    """φ = −∠(G_act(jω)·Y(jω)), Y the output path (:func:`output_path`): the demodulation
    phase that aligns ξ with the gradient.

    With this φ the averaged demodulated gain Re{e^{jφ} G_act(jω) Y(jω)} equals its modulus
    (docs/architecture.md#extremum-seeking-signal-conventions), i.e. the slow loop (4.2) has no
    rotation.

    Parameters
    ----------
    plant : Plant
        The actuator model ``G_act`` of one channel.
    omega : float
        The dither frequency, rad/s.
    washout : float
        The output path's pole ``h``, rad/s.
    highpass : float
        The output high-pass corner ``h_w``, rad/s (0: none).

    Returns
    -------
    float
        φ in rad.
    """
    return float(-np.angle(actuator_response(plant, omega) * output_path(omega, washout, highpass)))


def thesis_design(sc: Scenario, amplitude: float, demod: str | None = None) -> ESCDesign:
    """The dissertation's ESC (4.15) with dither amplitude ``amplitude`` (rad).

    Parameters
    ----------
    sc : Scenario
    amplitude : float
        a_1 = a_2 in rad (the printed 1e-10, the text's 1", or a calibrated value).
    demod : {"literal", "compensated"}, optional
        ``"literal"``: φ_p = ∠F_i(jω_p), exactly as (4.2) prints it — the reading that
        reproduces the complex slow pair of (4.16).  ``"compensated"``: φ_p of
        :func:`compensating_phase`.  Defaults to ``sc.thesis.demod_phase``.

    Returns
    -------
    ESCDesign
        The gains, dither frequencies and phases of (4.15) with the given amplitude.
    """
    th = sc.thesis
    demod = demod or th.demod_phase
    if demod == "literal":
        phi = (
            float(np.angle(actuator_response(sc.plant, th.omega[0]))),
            float(np.angle(actuator_response(sc.plant, th.omega[1]))),
        )
    elif demod == "compensated":
        phi = (
            compensating_phase(sc.plant, th.omega[0], th.washout),
            compensating_phase(sc.plant, th.omega[1], th.washout),
        )
    else:
        raise ValueError(f"unknown demodulation reading {demod!r}")
    return ESCDesign(
        k=th.k,
        a=(amplitude, amplitude),
        omega=th.omega,
        dither_phase=th.dither_phase,
        demod_phase=phi,
        washout=th.washout,
        lowpass=th.lowpass,
    )


def wrap_angle(x: float) -> float:
    """Wrap an angle to (−π, π]."""
    return float(math.remainder(x, 2.0 * math.pi))
