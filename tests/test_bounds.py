"""Nichols bounds agree with the per-plant evaluation of every spec (Chait–Yaniv inequalities)."""

import numpy as np
import pytest

from qftsynth.bounds import merge_forbidden, quadratic_forbidden, spec_bounds
from qftsynth.expr import parse_expression
from qftsynth.plants import PlantSet
from qftsynth.specs import Spec, Weight

TOL_DB = 0.05  # points this close to the bound (in worst excess) are not compared
# Pairwise (tracking spread) bounds are exact for templates of up to 100 points; larger templates
# use their boundary points only (see qftsynth.bounds), so the tracking case uses 65 plants.


def _per_plant_excess(spec: Spec, P: np.ndarray, P0: complex, L0: np.ndarray, w: float):
    """Worst excess (dB) over plants of ``spec`` for nominal loops ``L0`` (any shape)."""
    L = (P / P0)[:, None] * L0.ravel()[None, :]
    S = 1 / (1 + L)
    T = L * S
    wv = np.array([w])
    if spec.kind == "tracking":
        mag = np.abs(T)
        spread = 20 * np.log10(mag.max(0) / mag.min(0))
        return spread - 20 * np.log10(spec.upper.magnitude(wv)[0] / spec.lower.magnitude(wv)[0])
    q = {
        "stability": T,
        "output_disturbance": S,
        "input_disturbance": P[:, None] * S,
        "control_effort": (L0.ravel()[None, :] / P0) * S,
    }[spec.kind]
    return (20 * np.log10(np.abs(q) / spec.bound.magnitude(wv)[0])).max(0)


SPECS = [
    Spec("stability", bound=Weight(1.2)),
    Spec(
        "output_disturbance",
        bound=Weight(parse_expression("0.02*(s^3+64*s^2+748*s+2400)/(s^2+14.4*s+169)")),
    ),
    Spec("input_disturbance", bound=Weight(0.01)),
    Spec("control_effort", bound=Weight(5.0)),
    Spec(
        "tracking",
        lower=Weight(parse_expression("120/(s^3+17*s^2+82*s+120)")),
        upper=Weight(parse_expression("0.6584*(s+30)/(s^2+4*s+19.752)")),
        form="spread",
    ),
]


@pytest.mark.slow
@pytest.mark.parametrize("spec", SPECS, ids=[s.kind for s in SPECS])
def test_bound_side_agrees_with_per_plant_check(spec):
    ps = PlantSet.from_expression(
        "k/((s+a)*(s+b))",
        {"k": [1, 10], "a": [1, 5], "b": [20, 30]},
        {"k": 1, "a": 1, "b": 20},
        samples=4 if spec.kind == "tracking" else 7,
    )
    omega = np.array([0.1, 1.0, 5.0, 10.0, 100.0])
    P = ps.response(omega)
    P0 = ps.nominal_response(omega)
    phases = np.arange(0.0, -361.0, -5.0)
    bounds = spec_bounds(spec, P, P0, omega, phases_deg=phases)
    mags = np.linspace(-60, 80, 141)
    compared = disagreements = 0
    for k, b in enumerate(bounds):
        PH, MG = np.meshgrid(phases, mags, indexing="ij")
        L0 = 10 ** (MG / 20) * np.exp(1j * np.radians(PH))
        ex = _per_plant_excess(spec, P[:, k], P0[k], L0, omega[k]).reshape(PH.shape)
        allowed = b.allows(PH, MG)
        far = np.abs(ex) > TOL_DB
        compared += int(far.sum())
        disagreements += int(np.sum(far & (allowed != (ex <= 0))))
    assert compared > 10000
    assert disagreements == 0


def test_quadratic_cases():
    # m^2 - 3m + 2 <= 0 allows [1, 2]: forbidden below 1 and above 2
    f = quadratic_forbidden(np.array(1.0), np.array(-3.0), np.array(2.0))
    np.testing.assert_allclose(f[1], [20 * np.log10(2), 400])
    np.testing.assert_allclose(f[0], [-400, 0.0], atol=1e-12)
    # -(m^2) + 3m - 2 <= 0 forbids (1, 2)
    f = quadratic_forbidden(np.array(-1.0), np.array(3.0), np.array(-2.0))
    np.testing.assert_allclose(f[0], [0.0, 20 * np.log10(2)], atol=1e-12)
    assert np.all(np.isnan(f[1]))


def test_merge_gives_multivalued_bounds():
    iv = np.array([[[0, 1], [5, 6], [0.5, 2], [np.nan, np.nan]]], dtype=float)
    out = merge_forbidden(iv)
    np.testing.assert_allclose(out[0, :2], [[0, 2], [5, 6]])
    assert np.all(np.isnan(out[0, 2:]))
