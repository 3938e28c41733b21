"""Scenario families: the operating conditions a tuned ESC must keep lock in.

A member of the family (:class:`qftsynth.gbt.esc.scenario.Case`, a ``[[scenarios]]`` entry of the
scenario file) changes the nominal loop of Fig. 4.7 in one or more ways:

- start-up: subreflector already pointed, or a cold start with the actuator at rest (the first
  command is then a step of the optimum Θ*, 1′ for the GBT), and initial pointing errors
  (offsets from the optimum Θ*(0));
- actuator model error: ``κ_g G_act(s/κ) e^{−sτ}`` instead of (2.19) — time scale κ, DC gain
  κ_g, extra delay τ;
- beam width: σ of (4.12)/(4.14) scaled (P_e ∝ 1/σ²);
- wind: the sway RMS of (4.13) scaled, plus a gust step;
- QD feed-forward (4.14) gain error.

:func:`apply_case` folds the model changes into a copy of the :class:`Scenario`, so the
simulator, the averaged test (4.2) and the Floquet test (4.11) see the perturbed loop; the
start-up settings are returned by :func:`run_options` as keyword arguments of
:func:`qftsynth.gbt.esc.simulator.simulate`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from qftsynth.gbt.esc.scenario import Case, Plant, Scenario

__all__ = [
    "NOMINAL",
    "apply_case",
    "scaled_plant",
    "run_options",
    "simulate_case",
    "cases_for",
    "actuator_models",
    "mode_independent",
]

#: The nominal member: pointed start, the file's models.
NOMINAL = Case(name="nominal")


def scaled_plant(
    plant: Plant, speed: float = 1.0, gain: float = 1.0, extra_delay: float = 0.0
) -> Plant:
    """``gain · G(s/speed) · e^{−s(delay + extra_delay)}`` as a :class:`Plant`.

    The time scale keeps the DC gain (G(0) is unchanged by s → s/κ); the coefficients are
    renormalised so the denominator stays monic-scaled like the input.
    """
    num = np.asarray(plant.num, float)
    den = np.asarray(plant.den, float)
    nd = len(den) - 1
    # c_i s^(n-i) → c_i κ^-(n-i) s^(n-i): both polynomials in powers of s/κ
    num_s = num * speed ** -np.arange(len(num) - 1, -1, -1, dtype=float)
    den_s = den * speed ** -np.arange(nd, -1, -1, dtype=float)
    lead = den_s[0] / den[0]
    return Plant(
        num=tuple(float(v) for v in gain * num_s / lead),
        den=tuple(float(v) for v in den_s / lead),
        delay=float(plant.delay + extra_delay),
    )


def apply_case(sc: Scenario, case: Case) -> Scenario:
    """The scenario with ``case``'s actuator, beam, wind and QD changes folded in.

    Parameters
    ----------
    sc : Scenario
        The nominal scenario.
    case : Case
        A member of the scenario family (its changes of actuator, beam, wind and QD).

    Returns
    -------
    Scenario
        A new scenario; ``sc`` is unchanged.
    """
    plant = scaled_plant(sc.plant, case.actuator_speed, case.actuator_gain, case.actuator_delay)
    beam = replace(sc.beam, sigma=sc.beam.sigma * case.beam_width_scale)
    wind = replace(sc.wind, sway_rms=sc.wind.sway_rms * case.wind_scale)
    qd = sc.qd if case.qd_gain_error is None else replace(sc.qd, gain_error=case.qd_gain_error)
    return replace(sc, plant=plant, beam=beam, wind=wind, qd=qd)


def run_options(case: Case, n_seeds: int) -> dict:
    """Keyword arguments of :func:`simulate` for ``case``: start, offsets per seed, gust."""
    gust = (case.gust_time, case.gust_step) if case.gust_step != 0.0 else None
    opts: dict[str, object] = {"cold_start": case.start == "cold", "gust": gust}
    if case.initial_offsets is not None:
        opts["initial_error"] = np.array(
            [case.initial_offsets[j % len(case.initial_offsets)] for j in range(n_seeds)], float
        ).reshape(n_seeds, 2)
    return opts


def simulate_case(sc: Scenario, design, case: Case, seeds, mode: str = "esc+qd", **kw):
    """:func:`simulate` of ``design`` in scenario ``case`` (``kw``: horizon, dt, record, wind).

    Parameters
    ----------
    sc : Scenario
        The nominal scenario.
    design : ESCDesign
        The design simulated.
    case : Case
        The family member applied to ``sc`` (:func:`apply_case`).
    seeds : iterable of int
        Wind seeds, one realisation each.
    mode : {"esc+qd", "esc", "qd"}
        Which loops are closed.
    **kw
        ``horizon``, ``dt``, ``record`` and ``wind`` of :func:`simulate`.

    Returns
    -------
    SimResult
        The simulated signals of every seed.
    """
    from qftsynth.gbt.esc.simulator import simulate

    seeds = tuple(int(s) for s in seeds)
    return simulate(
        apply_case(sc, case), design, seeds, mode, **run_options(case, len(seeds)), **kw
    )


def cases_for(sc: Scenario, mode: str) -> tuple[Case, ...]:
    """The family members that apply to ``mode`` (the nominal alone if the file has none)."""
    out = tuple(c for c in sc.cases if mode in c.modes)
    return out or (NOMINAL,)


def mode_independent(case: Case) -> bool:
    """Whether ``case``'s runs are the same with and without the QD feed-forward.

    Without wind (and without a gust, which the QD would follow) the feed-forward (4.14) only
    adds its static offset to the command; a run that starts from an explicit initial pointing
    error sets θ̂(0) from it (:func:`run_options`), so the offset is absorbed and the ESC sees
    the same loop in both modes (to rounding).
    """
    return case.wind_scale == 0.0 and case.gust_step == 0.0 and case.initial_offsets is not None


def actuator_models(
    sc: Scenario, mode: str | None = None, *, include_beam: bool = False
) -> list[tuple[str, Scenario]]:
    """Distinct actuator models of the family with one scenario each, nominal first.

    The averaged test (4.2) depends on the actuator (through G_act(jω) and H_i) and on the beam
    (through P_e), not on the start-up, wind or QD settings.  The tuner's certificate covers
    every actuator model (with the nominal beam); ``include_beam`` adds the beam-width members
    (with the nominal actuator) for information.
    """
    out, seen = [("nominal", sc)], {(sc.plant, sc.beam)}
    cases = sc.cases if mode is None else cases_for(sc, mode)
    for c in cases:
        v = apply_case(sc, c)
        if not include_beam:
            v = replace(v, beam=sc.beam)
        if (v.plant, v.beam) not in seen:
            seen.add((v.plant, v.beam))
            out.append((c.name, v))
    return out
