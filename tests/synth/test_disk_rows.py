"""A single disk's synthesis rows (``disk_worst``, which the exchange turns on once the checker
has rejected a design) hold exactly when the spec holds on the whole disk: beside the disk's
boundary points, the rows carry the worst plant of the disk for the current controller (closed
form, as for disks around members), so the design set cannot be met while a point of the disk
between its sampled boundary points violates (issue 24: a planted unstable disk family ran its
exchange rounds out on |T| 0.05 dB over)."""

from __future__ import annotations

import numpy as np
import pytest

from qftsynth.problem import problem_from_dict
from qftsynth.synth.designset import DesignSet, initial_frequencies
from qftsynth.synth.formulation import excess_db
from qftsynth.synth.rows import make_row_builder

WEIGHT = {
    "multiplicative": (0.4, "0.4*(s/2 + 1)/(s/20 + 1)"),
    "additive": (0.05, "0.05*(s/2 + 1)/(s/20 + 1)"),
}


def _problem(mode: str) -> object:
    return problem_from_dict(
        {
            "format": "qftsynth-problem/1",
            "name": "disk_rows",
            "plant": {
                "expr": "10/(s*(s + 1))",
                "uncertainty": {"kind": mode, "weight": WEIGHT[mode][1], "points": 6},
            },
            "frequencies": {"design": [0.5, 2.0, 8.0]},
            "spec": [
                {"kind": "stability", "bound": 1.3},
                {"kind": "output_disturbance", "bound": "s/(s + 2)", "band": [0, 2]},
                {"kind": "control_effort", "bound": 30.0},
            ],
            "controller": {
                "structure": "k*(s/z + 1)/(s/p + 1)",
                "params": {"k": [1e-2, 1e3], "z": [1e-2, 1e3], "p": [1e-1, 1e4]},
            },
        }
    )


@pytest.mark.parametrize("mode", ["multiplicative", "additive"])
def test_rows_reach_the_disks_worst_point(mode):
    problem = _problem(mode)
    ds = DesignSet(problem, initial_frequencies(problem))
    rows_fn = make_row_builder(problem, ds, margin_db=0.0, disk_worst=True)
    s = 1j * ds.omega
    X = 0.05 * (s / 1.5 + 1)  # C = X/Y: a lead
    Y = s / 30 + 1
    rows = rows_fn(X, Y)
    ex = excess_db(rows, X, Y)
    # the disk's boundary densely, straight from the expressions
    theta = np.exp(1j * np.linspace(0, 2 * np.pi, 3600, endpoint=False))[:, None]
    P0 = 10 / (s * (s + 1))
    W = WEIGHT[mode][0] * (s / 2 + 1) / (s / 20 + 1)
    P = P0 * (1 + W * theta) if mode == "multiplicative" else P0 + W * theta
    C = X / Y
    # the closed form is the worst case where the disk is robustly stable (no plant of the
    # disk puts a closed-loop pole on the axis): |W·T0| < 1, resp. |W·C·S0| < 1
    S0 = 1 / (1 + P0 * C)
    assert np.all(np.abs(W * (P0 * C if mode == "multiplicative" else C) * S0) < 1)
    maps = {
        0: (np.abs(P * C / (1 + P * C)), np.full(s.size, 1.3)),
        1: (np.abs(1 / (1 + P * C)), np.abs(s / (s + 2))),
        2: (np.abs(C / (1 + P * C)), np.full(s.size, 30.0)),
    }
    for j, (value, bound) in maps.items():
        band = problem.specs[j].in_band(ds.omega)
        dense = 20 * np.log10(value.max(axis=0)[band] / bound[band])
        sel = rows.spec == j
        worst = np.full(ds.omega.size, -np.inf)
        np.maximum.at(worst, rows.freq[sel], ex[sel])
        # rows are never more optimistic than the disk, and reach its worst point
        assert np.all(worst[band] >= dense - 1e-6)
        assert np.allclose(worst[band], dense, atol=1e-3)


def test_boundary_points_alone_until_asked():
    problem = _problem("multiplicative")
    ds = DesignSet(problem, initial_frequencies(problem))
    s = 1j * ds.omega
    X, Y = 0.05 * (s / 1.5 + 1), s / 30 + 1
    plain = make_row_builder(problem, ds, margin_db=0.0)(X, Y)
    exact = make_row_builder(problem, ds, margin_db=0.0, disk_worst=True)(X, Y)
    assert exact.size > plain.size
    assert excess_db(exact, X, Y).max() > excess_db(plain, X, Y).max()
