"""ESO uncertainty reduction for the disk family (3.8) — dissertation Figs 3.1–3.2.

Usage: ``python examples/eso_uncertainty.py [OUTDIR]`` (default ``./out``).  Headless: writes
``eso_uncertainty.png`` and ``eso_uncertainty.txt`` and prints the table.

P = P0·(1 + W·Δ), |Δ| ≤ 1, P0 = 200/(s(s+3)), W = (1.59s+1)/(0.32s+1); order-2 ESO with
b0 = 200, the high-frequency gain of P0 (s²·P0 → 200): above its pole at 3 rad/s the nominal
plant *is* the ESO model y'' = f + b0·u, which is what an order-2 ESO assumes.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

from qftsynth._io import atomic_write_text, save_figure  # noqa: E402
from qftsynth.gbt.plots import uncertainty_reduction_figure  # noqa: E402
from qftsynth.gbt.thesis import uncertainty_reduction  # noqa: E402


def main(argv: list[str]) -> int:
    out = Path(argv[1]) if len(argv) > 1 else Path("out")
    res = uncertainty_reduction(omega0=(1.0, 10.0, 100.0), b0=200.0)
    table = res.format_table()
    print(table)
    atomic_write_text(out / "eso_uncertainty.txt", table + "\n")
    save_figure(uncertainty_reduction_figure(res), out / "eso_uncertainty.png")
    # the claim of §3.1.2: below ω0 the ESO shrinks the spread of the plant family
    for row in res.band:
        assert row["eso_spread_db"] < row["plant_spread_db"], row
    print(f"wrote {out / 'eso_uncertainty.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
