"""Chapter-2 experiments on the GBT surrogate: swept sine, FRF/coherence, OKID/ERA, CLI."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from qftsynth import gbt
from qftsynth.modeling.experiment import ExperimentSettings, frf_correction, identify, swept_sine


@pytest.fixture(scope="module")
def az_result():
    truth = gbt.identification_model("az", 60.0, "full")
    model = gbt.identification_model("az", 60.0, "reduced")
    return identify(truth, model, ExperimentSettings(seed=3))


@pytest.mark.slow
def test_okid_recovers_lowest_az_modes(az_result):
    m = az_result.era.modes()
    lightly = (m["zeta"] > 0) & (m["zeta"] < 0.05)
    for f in (0.5983, 0.8109, 1.6433):
        err = np.min(np.abs(m["freq_hz"][lightly] - f)) / f
        assert err < 0.02, (f, err)


def test_frf_matches_truth_where_coherent(az_result):
    s = az_result.settings
    est = az_result.frf.band(0.1, 2.5)
    truth = gbt.identification_model("az", 60.0, "full")
    w = 2 * np.pi * est.freq_hz
    corr = frf_correction(est.freq_hz, s.fs, s.fs_out)
    for j in range(3):
        g = np.array([np.asarray(truth(1j * wi))[j, 0] for wi in w])
        good = est.coherence[j] > 0.99
        assert good.sum() > 0.5 * good.size
        rel = np.abs(est.frf[j][good] / corr[good] - g[good]) / np.abs(g[good])
        assert np.median(rel) < 0.05, (j, np.median(rel))


def test_fit_errors_small_on_linear_surrogate(az_result):
    for key in ("ident", "model"):
        for out in ("encoder", "tach", "tip_accel"):
            assert az_result.fit[key][out] < 10.0, (key, out, az_result.fit)


def test_swept_sine_is_periodic():
    _, u = swept_sine(0.031125, 6.25, 64.0, 12.5, 2, 0.3, 0.5)
    n = u.size // 2
    np.testing.assert_array_equal(u[:n], u[n:])
    assert u.max() == pytest.approx(0.65, abs=1e-3) and u.min() == pytest.approx(0.35, abs=1e-3)


@pytest.mark.slow
def test_cli_model_gbt(tmp_path, capsys):
    from qftsynth.gbt.cli import add_parser

    ap = argparse.ArgumentParser(prog="qftsynth")
    add_parser(ap.add_subparsers(dest="cmd"))
    args = ap.parse_args(
        ["model", "gbt", "--axis", "el", "--out", str(tmp_path), "--json", "--quick"]
    )
    assert args.func(args) == 0
    summary = json.loads(capsys.readouterr().out)
    for name in (
        "family_bode.png",
        "full_vs_reduced.png",
        "ident_encoder.png",
        "ident_tach.png",
        "ident_tip.png",
        "coherence.png",
        "fit_errors.md",
        "fit_errors.json",
        "summary.json",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    interval = summary["interval"]
    assert interval["contains_all_sources"] and interval["envelope_covers_sources"]
    assert "Ident. model" in (tmp_path / "fit_errors.md").read_text()
