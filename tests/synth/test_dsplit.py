"""The exact stabilising gain set along a gain line (qftsynth.synth.dsplit).

Checked against closed forms (Routh–Hurwitz), against a dense brute-force scan with the
stability oracle on random plant families (open-loop unstable members, RHP zeros, integrators,
delays), and on the cases a coarse gain scan gets wrong (narrow windows, touching root loci).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qftsynth.plants import RationalModel
from qftsynth.synth.dsplit import (
    GainSet,
    _abscissa_at,
    _minimal_empty,
    gain_intervals,
    gain_stabilises,
    plant_gain_sets,
)
from qftsynth.synth.oracle import StabilityOracle

ONE = np.array([1.0])
RANGE = (1e-3, 1e3)


def model(num, den, delay: float = 0.0) -> RationalModel:
    return RationalModel(
        np.atleast_1d(np.asarray(num, dtype=float)),
        np.atleast_1d(np.asarray(den, dtype=float)),
        delay,
    )


def unity(*models) -> GainSet:
    """The gain set of ``k·P`` under unity feedback, for every plant of ``models`` together."""
    return gain_intervals(StabilityOracle(list(models)), ONE, ONE, RANGE)


def assert_intervals(gs: GainSet, expected, rtol: float = 1e-9) -> None:
    assert len(gs.intervals) == len(expected), gs.intervals
    for (a, b), (c, d) in zip(gs.intervals, expected, strict=True):
        assert a == pytest.approx(c, rel=rtol) and b == pytest.approx(d, rel=rtol), gs.intervals


# ------------------------------------------------------------------------------ closed forms


def test_type_one_third_order_is_stable_below_six():
    # s³ + 3s² + 2s + k: Routh gives 0 < k < 6
    assert_intervals(unity(model(1, [1, 3, 2, 0])), [(1e-3, 6.0)])


def test_unstable_pole_needs_gain_above_one():
    assert_intervals(unity(model(1, [1, -1])), [(1.0, 1e3)])


def test_rhp_zero_limits_the_gain():
    # s² + (3 + k)s + 2 − k
    assert_intervals(unity(model([1, -1], [1, 3, 2])), [(1e-3, 2.0)])


def test_unstable_pole_with_a_zero_needs_gain_above_four():
    # (s + 1)/((s − 1)(s + 4)): s² + (3 + k)s + k − 4
    assert_intervals(unity(model([1, 1], [1, 3, -4])), [(4.0, 1e3)])


def test_double_integrator_with_a_pole_has_no_stabilising_gain():
    gs = unity(model(1, [1 / 20, 1, 0, 0]))
    assert gs.empty and gs.conflict == (0,)
    assert gs.intervals == () and gs.points(3).size == 0
    assert gs.reason == "no gain in [0.001, 1000] stabilises design plant 0"


def test_the_unstabilisable_member_of_a_family_is_named():
    family = [
        model(1, [1, 3, 2, 0]),
        model(1, [1, 4, 3, 0]),
        model(1, [1, 2, 2, 0]),
        model(1, [1 / 20, 1, 0, 0]),
        model(1, [1, 5, 6, 0]),
    ]
    gs = unity(*family)
    assert gs.empty and gs.conflict == (3,)
    assert "design plant 3" in gs.reason


def test_disjoint_sets_of_two_plants_are_named_as_a_pair():
    # k < 2 for the first, k > 3 for the second
    gs = unity(model(1, [1, 3, 2, 0]), model([1, -1], [1, 3, 2]), model(1, [1, -3]))
    assert gs.empty and gs.conflict == (1, 2)
    assert "plant 1 and those stabilising plant 2 do not overlap" in gs.reason


def test_a_family_intersects_the_members_sets():
    # k < 6 (integrator plant), k > 1 (unstable pole), k < 2 (RHP zero)
    gs = unity(model(1, [1, 3, 2, 0]), model(1, [1, -1]), model([1, -1], [1, 3, 2]))
    assert_intervals(gs, [(1.0, 2.0)])
    assert gs.contains(1.5) and not gs.contains(1.0) and not gs.contains(2.5)
    assert gs.points(5) == pytest.approx([math.sqrt(2.0)])


def test_delay_gain_margin_matches_the_nyquist_crossing():
    # e^{-s}/(s + 1): phase −ω − atan ω = −π at ω ≈ 2.0288, gain margin √(1 + ω²); the Padé-6
    # model the oracle uses agrees to well below 1e-4 there
    w = 2.028757838110434
    gs = unity(model(1, [1, 1], 1.0))
    assert len(gs.intervals) == 1 and gs.intervals[0][0] == 1e-3
    assert gs.intervals[0][1] == pytest.approx(math.hypot(1.0, w), rel=1e-4)


def test_fixed_closed_loop_poles_decide_by_the_test():
    # a common stable factor does not matter, a common unstable one (or one at 0) excludes all
    assert_intervals(unity(model([1, 3], [1, 4, 3])), [RANGE])
    assert unity(model([1, -3], np.polymul([1, -3], [1, 1]))).empty
    assert unity(model([1, 0], [1, 1, 0])).empty
    # N ≡ 0: the open loop alone decides
    assert_intervals(unity(model(0, [1, 1])), [RANGE])
    assert unity(model(0, [1, -1])).empty
    # s² + 2 + k: D/N is real on the whole axis (the crossing polynomial vanishes), the poles
    # stay on it
    assert unity(model(1, [1, 0, 2])).empty
    # a controller zero on an unstable plant pole: fixed, whatever the gain
    oracle = StabilityOracle([model(1, [1, -2, 0])])
    assert gain_intervals(oracle, np.array([1.0, -2.0]), np.array([1.0, 10.0]), RANGE).empty
    # ... on a stable one: (s + 2)(s² + 10s + k)
    oracle = StabilityOracle([model(1, [1, 2, 0])])
    assert_intervals(
        gain_intervals(oracle, np.array([1.0, 2.0]), np.array([1.0, 10.0]), RANGE), [RANGE]
    )


def test_crossings_at_the_range_ends_are_not_break_points():
    gs = gain_intervals(StabilityOracle([model(1, [1, -1])]), ONE, ONE, (1.0, 10.0))
    assert gs.intervals == ((1.0, 10.0),)
    gs = gain_intervals(StabilityOracle([model(1, [1, 3, 2, 0])]), ONE, ONE, (6.0, 10.0))
    assert gs.empty


def test_degree_drop_of_the_characteristic_polynomial():
    # k(2 − s)/(s + 1): (1 − k)s + 1 + 2k, the pole runs through infinity at k = 1
    assert_intervals(unity(model([-1, 2], [1, 1])), [(1e-3, 1.0)])


def test_a_touching_root_locus_excludes_only_its_gain():
    # (s/p + 1)²/(s(s + 1)²) with p = (1 + √2)²: the phase has its minimum, exactly −180°, at
    # ω = √p; the loop is stable for every other gain
    p = (1 + math.sqrt(2)) ** 2
    num, den = np.polymul([1 / p, 1], [1 / p, 1]), np.polymul([1, 0], [1, 2, 1])
    s = 1j * math.sqrt(p)
    k_touch = abs(np.polyval(den, s) / np.polyval(num, s))
    gs = unity(model(num, den))
    assert_intervals(gs, [(1e-3, k_touch), (k_touch, 1e3)])
    assert not gs.contains(gs.intervals[0][1])


def test_a_narrow_window_the_log_scan_misses():
    # 1/((s − p)(s + 1)(s + 2)): s³ + (3 − p)s² + (2 − 3p)s + k − 2p, stable for
    # 2p < k < (3 − p)(2 − 3p) + 2p — under 1% wide for p = 0.665
    p = 0.665
    oracle = StabilityOracle([model(1, np.polymul([1, -p], [1, 3, 2]))])
    lo, hi = 2 * p, (3 - p) * (2 - 3 * p) + 2 * p
    assert (hi - lo) / lo < 0.01
    scan = np.logspace(-3, 3, 25)
    assert not any(oracle(k * ONE, ONE) for k in scan)
    gs = gain_intervals(oracle, ONE, ONE, RANGE)
    assert_intervals(gs, [(lo, hi)])
    assert all(gain_stabilises(oracle, ONE, ONE, k) for k in gs.points(1))


def test_plant_order_changes_the_work_not_the_set():
    family = [
        model(1, [1, 3, 2, 0]),
        model(1, [1, -1]),
        model([1, -1], [1, 3, 2]),
        model(1, [1, 1], 0.3),
    ]
    oracle = StabilityOracle(family)
    ref = gain_intervals(oracle, ONE, ONE, RANGE)
    for order in ([3, 2, 1, 0], [2], []):
        assert gain_intervals(oracle, ONE, ONE, RANGE, order=order) == ref
    with pytest.raises(ValueError):
        gain_intervals(oracle, ONE, ONE, RANGE, order=[7])


def test_an_unstabilisable_plant_first_stops_the_work(monkeypatch):
    from qftsynth.synth import dsplit

    family = [model(1, [1, 1 + 0.01 * i, 0]) for i in range(60)] + [model(1, [1 / 20, 1, 0, 0])]
    oracle = StabilityOracle(family)
    tested = []
    real = dsplit._abscissa_at

    def counting(D, N, plants, gains):
        tested.append(len(plants))
        return real(D, N, plants, gains)

    monkeypatch.setattr(dsplit, "_abscissa_at", counting)
    gs = gain_intervals(oracle, ONE, ONE, RANGE, order=[60])
    assert gs.empty and gs.conflict == (60,)
    assert sum(tested) <= 5  # one plant's sub-intervals, not 61
    # only sub-intervals that meet the set so far are tested: (1 − s/z)/(s + 1) is stable for
    # k < z, 1/(s − 20) for k > 20; once (20, 50) is known, no (z, 1000) is tested
    family = [model([-1 / (50 + i), 1], [1, 1]) for i in range(60)] + [model(1, [1, -20])]
    tested.clear()
    gs = gain_intervals(StabilityOracle(family), ONE, ONE, RANGE, order=[60, 0])
    assert_intervals(gs, [(20.0, 50.0)])
    # plants go in chunks of 1, 4, 16, …, each tested against the set at its start: the first
    # four members after plant 60 test both their sub-intervals, the other 56 one (of 122)
    assert sum(tested) == 2 + 4 * 2 + 56


def test_points_prefer_the_widest_intervals_in_log_scale():
    gs = GainSet(((0.01, 0.1), (1.0, 1000.0), (2000.0, 2100.0)), (1e-3, 1e4))
    assert gs.points(2) == pytest.approx([math.sqrt(1000.0), math.sqrt(1e-3)])
    assert gs.points(9).size == 3
    assert gs.mask(np.array([0.05, 0.1, 500.0, 1500.0])).tolist() == [True, False, True, False]


def test_a_minimal_group_when_every_pair_overlaps():
    a = [(1.0, 2.0), (3.0, 4.0)]
    b = [(1.5, 3.5)]
    c = [(0.5, 1.2), (2.5, 2.8)]
    assert _minimal_empty([a, b, c]) == [0, 1, 2]
    assert _minimal_empty([[(0.0, 9.0)], a, [(2.0, 3.0)]]) == [1, 2]
    gs = GainSet((), (1e-3, 1e3), (2, 5, 7))
    assert gs.reason.startswith("no gain in [0.001, 1000] stabilises design plants 2, 5 and 7")


def test_range_is_checked():
    oracle = StabilityOracle([model(1, [1, 1])])
    for bad in [(0.0, 1.0), (2.0, 1.0), (1.0, math.inf)]:
        with pytest.raises(ValueError):
            gain_intervals(oracle, ONE, ONE, bad)


def test_empty_oracle_is_the_whole_range():
    assert gain_intervals(StabilityOracle([]), ONE, ONE, RANGE).intervals == (RANGE,)


def test_closed_loop_poles_of_wide_range_polynomials():
    # poles from 1e-9 to 1e3: the coefficients span ~1e25, and the leading one is genuine
    poles = [
        -1e-9,
        -0.02,
        -0.1 + 0.05j,
        -0.1 - 0.05j,
        -3.0,
        -40.0 + 30.0j,
        -40.0 - 30.0j,
        -200.0,
        -1e3,
    ]
    char = np.real(np.poly(poles))
    D, N = char[None, :], np.zeros((1, char.size))
    alpha = _abscissa_at(D, N, np.array([0]), np.array([1.0]))
    assert alpha[0] == pytest.approx(-1e-9 / 1e3, rel=1e-6)
    # one pole in the right half-plane, one at the origin
    rhp = np.real(np.poly([p if p != -3.0 else 3.0 for p in poles]))
    assert _abscissa_at(rhp[None, :], N, np.array([0]), np.array([1.0]))[0] > 0
    origin = np.real(np.poly([p if p != -1e-9 else 0.0 for p in poles]))
    assert _abscissa_at(origin[None, :], N, np.array([0]), np.array([1.0]))[0] == 0.0
    # (s + 1) + k(2 − s) at k = 1: the degree drops, no pole is left
    D2, N2 = np.array([[1.0, 1.0]]), np.array([[-1.0, 2.0]])
    assert _abscissa_at(D2, N2, np.array([0]), np.array([1.0]))[0] == -1.0


# --------------------------------------------------------------------------------- brute force


def _random_plant(rng, base=None, spread: float = 0.0):
    """A random rational plant (or a perturbation of ``base``'s roots)."""
    if base is None:
        poles = []
        for _ in range(rng.integers(1, 4)):
            if rng.random() < 0.3:
                re, im = -(10 ** rng.uniform(-1, 1)), 10 ** rng.uniform(-1, 1)
                poles += [complex(re, im), complex(re, -im)]
            else:
                poles.append(-(10 ** rng.uniform(-1, 1)) * (1 if rng.random() < 0.75 else -1))
        if rng.random() < 0.3:
            poles.append(0.0)
        zeros = [
            -(10 ** rng.uniform(-1, 1)) * (1 if rng.random() < 0.7 else -1)
            for _ in range(rng.integers(0, 3))
        ]
        zeros = zeros[: len(poles)]
        gain = 10 ** rng.uniform(-1, 1) * (1 if rng.random() < 0.85 else -1)
        delay = 10 ** rng.uniform(-1.5, 0) if rng.random() < 0.35 else 0.0
        base = (poles, zeros, gain, delay)
    poles, zeros, gain, delay = base
    f = lambda r: r * (1 + spread * rng.uniform(-1, 1))  # noqa: E731
    poles = [complex(f(p.real), f(p.imag)) if isinstance(p, complex) else f(p) for p in poles]
    # keep conjugate pairs conjugate
    for i in range(len(poles) - 1):
        if isinstance(poles[i], complex) and poles[i].imag > 0:
            poles[i + 1] = poles[i].conjugate()
    num = gain * np.real(np.poly([f(z) for z in zeros])) if zeros else np.array([gain])
    return model(num, np.real(np.poly(poles)), f(delay)), base


def _random_controller(rng):
    zeros = [
        -(10 ** rng.uniform(-1.5, 1.5)) * (1 if rng.random() < 0.85 else -1)
        for _ in range(rng.integers(0, 4))
    ]
    poles = [-(10 ** rng.uniform(-1, 2)) for _ in range(rng.integers(0, 4))]
    if rng.random() < 0.25:
        poles.append(0.0)
    cnum = np.real(np.poly(zeros)) if zeros else ONE
    cden = np.real(np.poly(poles)) if poles else ONE
    return cnum, cden


def _near(ks: np.ndarray, ends: np.ndarray, rtol: float) -> np.ndarray:
    if not ends.size:
        return np.zeros(ks.shape, dtype=bool)
    return np.min(np.abs(np.log(ks[:, None] / ends[None, :])), axis=1) <= rtol


@pytest.mark.parametrize("seed", range(12))
def test_agrees_with_a_dense_oracle_scan(seed):
    rng = np.random.default_rng(seed)
    # a family: perturbations of one random plant (so that it is often stabilisable), plus
    # an unrelated member now and then
    first, base = _random_plant(rng)
    models = [first] + [_random_plant(rng, base, 0.15)[0] for _ in range(rng.integers(1, 4))]
    if rng.random() < 0.3:
        models.append(_random_plant(rng)[0])
    oracle = StabilityOracle(models)
    cnum, cden = _random_controller(rng)
    ks = np.logspace(-3, 3, 4000)
    alpha = oracle.abscissa_many([k * cnum for k in ks], [cden] * ks.size)
    brute = alpha < -1e-9
    # gains at which a pole is within the oracle's margin of the axis (1e-9·max|λ|): unstable
    # to the oracle, possibly strictly stable (and so in the set) — not compared
    marginal = np.abs(alpha) < 1e-9
    per_plant = plant_gain_sets(oracle, cnum, cden, RANGE)
    for i, gs in enumerate(per_plant):
        ends = np.array([e for iv in gs.intervals for e in iv])
        off = (gs.mask(ks) != brute[:, i]) & ~_near(ks, ends, 1e-4) & ~marginal[:, i]
        assert not off.any(), (i, ks[off][:5], gs.intervals)
    gs = gain_intervals(oracle, cnum, cden, RANGE)
    ends = np.array([e for iv in gs.intervals for e in iv])
    off = (gs.mask(ks) != brute.all(axis=1)) & ~_near(ks, ends, 1e-4) & ~marginal.any(axis=1)
    assert not off.any(), (ks[off][:5], gs.intervals)
    # the common set is the intersection of the members' sets
    common = np.ones(ks.size, dtype=bool)
    for p in per_plant:
        common &= p.mask(ks)
    assert not ((gs.mask(ks) != common) & ~_near(ks, ends, 1e-9)).any()
    if gs.empty:
        # the named plants really have no common gain, and the group is minimal
        named = [per_plant[i].intervals for i in gs.conflict]
        assert named and gs.reason
        assert _minimal_empty([list(iv) for iv in named]) == list(range(len(named)))
    # the oracle's own verdict at the representative gains
    for k in gs.points(3):
        assert gain_stabilises(oracle, cnum, cden, k)


# -- lines along any parameter the controller is affine in ------------------------------------


def test_line_intervals_along_the_integral_gain_of_a_pi_match_a_dense_scan():
    # e^{-s}/(s+1) (order-6 Padé in the oracle) under k_p + k_i/s with k_p fixed: the
    # stabilising k_i are an interval that a dense scan of the oracle reproduces
    from qftsynth.plants import RationalModel
    from qftsynth.synth.dsplit import line_intervals
    from qftsynth.synth.oracle import StabilityOracle

    oracle = StabilityOracle(
        [
            RationalModel(np.array([1.0]), np.array([1.0, 1.0]), 1.0),
            RationalModel(np.array([1.3]), np.array([1.0, 0.8]), 0.8),
        ]
    )
    kp = 0.4
    start = (np.array([kp, 0.0]), np.array([1.0, 0.0]))  # (k_p s)/s at k_i = 0
    direction = (np.array([0.0, 1.0]), np.array([0.0, 0.0]))  # d/dk_i: 1/s
    s = line_intervals(oracle, start, direction, (1e-3, 1e2))
    assert len(s.intervals) == 1 and s.intervals[0][0] == pytest.approx(1e-3)
    ks = np.logspace(-3, 2, 3000)[1:-1]
    brute = np.array(
        [oracle.unstable(np.array([kp, k]), np.array([1.0, 0.0])).size == 0 for k in ks]
    )
    ends = np.array(
        [min(abs(np.log(k / a)), abs(np.log(k / b))) for k in ks for a, b in [s.intervals[0]]]
    )
    agree = brute == s.mask(ks)
    assert np.all(agree | (ends < 1e-3))


def test_line_parameter_is_the_gain_else_an_affine_parameter():
    from qftsynth.structures import Structure
    from qftsynth.synth.stabilize import line_parameter

    lead = Structure.parse(
        "k*(s/z + 1)/(s/p + 1)", {"k": [1e-2, 1e3], "z": [0.1, 10], "p": [1, 100]}
    )
    assert line_parameter(lead, lead.free_parameters) == "k"
    pi = Structure.parse("kp + ki/s", {"kp": [1e-3, 10], "ki": [1e-3, 10]})
    assert line_parameter(pi, ["ki"]) == "ki"
    # a zero's location is not affine: (s/z + 1) = s·(1/z) + 1
    assert line_parameter(lead, ["z"]) is None


# -- measured plants: the same line on a sampled Nyquist plot ---------------------------------


def _measured_oracle(models, omega):
    from qftsynth.synth.oracle import MeasuredStability, StabilityOracle

    s = 1j * omega
    P = np.array([np.polyval(n, s) / np.polyval(d, s) * np.exp(-s * T) for n, d, T in models])
    return MeasuredStability(StabilityOracle([]), P, omega)


def test_measured_gain_set_is_the_rational_one_on_sampled_stable_plants():
    # stable rational plants with a delay, sampled densely: the measured gain set (Nyquist on
    # the samples) is the exact one of the same loops (roots of the Padé-free test: the
    # classic gain margins) within the grid's resolution
    from qftsynth.synth.dsplit import measured_gain_intervals

    w = np.logspace(-2, 3, 4000)
    models = [
        (np.array([1.0]), np.array([1.0, 3.0, 3.0, 1.0]), 0.0),  # 1/(s+1)^3: k < 8
        (np.array([2.0]), np.array([1.0, 1.0]), 0.5),
    ]  # 2e^{-0.5s}/(s+1)
    oracle = _measured_oracle(models, w)
    s = measured_gain_intervals(oracle, np.array([1.0]), np.array([1.0]), (1e-2, 1e2))
    assert len(s.intervals) == 1
    a, b = s.intervals[0]
    assert a == pytest.approx(1e-2)
    # 2e^{-0.5s}/(s+1): phase −π at ω with ω·0.5 + atan ω = π, gain margin √(1+ω²)/2
    from scipy.optimize import brentq

    wc = brentq(lambda x: 0.5 * x + np.arctan(x) - np.pi, 0.1, 10)
    assert b == pytest.approx(min(8.0, np.sqrt(1 + wc**2) / 2), rel=1e-3)
    # and the oracle's own verdict agrees inside and outside
    assert oracle(np.array([0.9 * b]), np.array([1.0]))
    assert not oracle(np.array([1.1 * b]), np.array([1.0]))


def test_no_gain_passes_a_measured_plant_that_no_gain_stabilises():
    from qftsynth.synth.dsplit import measured_gain_intervals

    w = np.logspace(-2, 3, 3000)
    # a measured plant that stays at 1 (a loop gain that never falls off): the Nyquist count
    # is undecidable at every gain of the range, so no gain is proved stable
    oracle = _measured_oracle([(np.array([1.0, 1.0]), np.array([1.0, 1.0]), 0.0)], w)
    s = measured_gain_intervals(oracle, np.array([10.0]), np.array([1.0]), (1.0, 1e3))
    assert s.empty and s.conflict == (0,)
