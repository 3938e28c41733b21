"""Tests of qftsynth.gbt.thesis: the ESO uncertainty-reduction study of (3.8), Figs 3.1-3.2."""

from __future__ import annotations

import numpy as np

from qftsynth.gbt.thesis import eq38_plant_responses, uncertainty_reduction


def test_uncertainty_reduction_eq38():
    P = eq38_plant_responses(np.array([1.0]), n_circle=8)
    assert P.shape == (9, 1) and np.isclose(P[0, 0], 200 / (1j * (1j + 3)))
    res = uncertainty_reduction(omega=np.logspace(-2, 3, 50), n_circle=90)
    assert len(res.table) == 9 and len(res.band) == 3
    assert res.eso_mag_db.shape == (3, 91, 50)
    for row in res.band:
        # spread of |P_e| over the decade below ω0/10 is smaller than the plant's
        assert row["eso_spread_db"] < row["plant_spread_db"]
    by = {(r["omega0"], r["omega"]): r for r in res.table}
    assert by[(100.0, 10.0)]["eso_spread_db"] < by[(100.0, 10.0)]["plant_spread_db"] - 10
    # well above ω0 the ESO changes nothing
    for w0 in (1.0, 10.0, 100.0):
        row = by[(w0, 10 * w0)]
        assert abs(row["eso_spread_db"] - row["plant_spread_db"]) < 0.1


def test_example_script_runs(tmp_path):
    import runpy
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "examples" / "eso_uncertainty.py"
    mod = runpy.run_path(str(script), run_name="eso_uncertainty_example")
    assert mod["main"](["eso_uncertainty.py", str(tmp_path)]) == 0
    assert (tmp_path / "eso_uncertainty.png").stat().st_size > 10_000
    assert "omega0" in (tmp_path / "eso_uncertainty.txt").read_text()
