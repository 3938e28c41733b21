"""Identify a structure from measured input/output records: FRF, coherence and OKID/ERA.

Headless example of the chapter-2 workflow of Ranka (2016) on qftsynth's GBT surrogate.
The "measurements" are simulated here, but everything after `records = ...` only uses the
arrays, exactly as it would with data from a telescope:

    python examples/identification.py [OUTDIR]      # figures go to OUTDIR (default ./out)
    QFTSYNTH_QUICK=1 python examples/identification.py   # fewer sweeps
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from qftsynth import gbt  # noqa: E402
from qftsynth._io import save_figure  # noqa: E402
from qftsynth.modeling.experiment import ExperimentSettings, frf_correction, measure, swept_sine  # noqa: E402
from qftsynth.modeling.frf import estimate_frf  # noqa: E402
from qftsynth.modeling.okid import okid_era  # noqa: E402


def main(out: Path) -> int:
    quick = os.environ.get("QFTSYNTH_QUICK") == "1"
    s = ExperimentSettings(n_sweeps=4 if quick else 10, seed=1)

    # --- the experiment (replace by your own records) ----------------------------------
    telescope = gbt.identification_model("az", 30.0, "full")
    _, u = swept_sine(s.f0, s.f1, s.period, s.fs_out, s.n_sweeps + 1, s.amplitude, s.offset)
    records = measure(telescope, u, s, np.random.default_rng(s.seed))
    u_d, y_d, _ = records  # detrended command and [encoder, tach, tip_accel] at 12.5 Hz

    # --- FRF and coherence (2.24), averaged over the steady-state sweeps ---------------
    n1 = u_d.size // (s.n_sweeps + 1)
    est = estimate_frf(u_d[n1:], y_d[n1:], s.fs_out, n_sweeps=s.n_sweeps, detrend=False)
    est = est.band(s.f0, s.f1)
    frf = est.frf / frf_correction(est.freq_hz, s.fs, s.fs_out)

    # --- OKID/ERA: 60 observer Markov parameters, order 40 ------------------------------
    era = okid_era(u_d, y_d, 1.0 / s.fs_out, p=s.markov, order=s.order)
    modes = era.modes()
    light = (modes["zeta"] > 0) & (modes["zeta"] < 0.05) & (modes["freq_hz"] < 2.2)
    print("lightly damped identified modes below 2.2 Hz:")
    for f, z in zip(modes["freq_hz"][light], modes["zeta"][light], strict=True):
        print(f"  {f:7.4f} Hz   zeta = {z:.4f}")

    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for j, name in enumerate(["encoder", "tach", "tip_accel"]):
        axs[0].semilogx(est.freq_hz, 20 * np.log10(np.abs(frf[j])), lw=1, label=name)
        axs[1].semilogx(est.freq_hz, est.coherence[j], lw=1)
    for f in modes["freq_hz"][light]:
        axs[0].axvline(f, color="0.7", lw=0.6)
    axs[0].set_ylabel("|FRF| (dB)")
    axs[1].set_ylabel("coherence")
    axs[1].set_xlabel("frequency (Hz)")
    axs[0].legend(fontsize=8)
    axs[0].set_title("az axis at 30° elevation: measured FRF, identified modes (grey)")
    path = save_figure(fig, out / "identification.png")
    print(f"wrote {path}")

    # the three lowest az modes of Table 2.1 must be found (2 % in frequency)
    for f_table in (0.5983, 0.8109, 1.6433):
        err = np.min(np.abs(modes["freq_hz"][light] - f_table)) / f_table
        assert err < 0.02, f"mode {f_table} Hz not identified (error {err:.1%})"
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("out")))
