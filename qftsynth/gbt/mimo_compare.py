"""The MIMO compare add-on of the telescope: the az/el designs on the coupled 2×2 loop.

``qftsynth compare problems/mimo/gbt-azel*.toml DESIGN...`` checks every design on the MIMO
checker and gives the relative gain array of the problem's plant set.  On a GBT az/el problem
this add-on adds what chapter 2 and chapter 3 of the dissertation measure on the same model
(:mod:`qftsynth.gbt.coupled`): the RGA (2.6) of the torque → encoder structure at s = 1 (2.5),
the wind RMS error of each axis on the coupled loop (the wind filter of (3.22), a Lyapunov
solve) and the peak error of each axis after a track-joint torque event on either axis — per
elevation and per design, where a design's channels are its feedback controllers (a SISO pair
``az.json,el.json`` becomes one, :func:`qftsynth.mimo.compare.diagonal_from_siso`).

References
----------
- Ranka, T. (2016). *Disturbance Rejection Control for the Green Bank Telescope*. PhD
  dissertation, Case Western Reserve University, §2.1.3 (the RGA) and §3.4 (wind and
  track-joint disturbances).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from .compare import ELEVATIONS
from .coupled import structure_rga, track_joint_peak, wind_rms

__all__ = ["GbtMimoCompare", "CoupledComparison"]


@dataclass(frozen=True)
class CoupledComparison:
    """The coupled-loop counts of every design, per elevation.

    Attributes
    ----------
    names : tuple of str
        The designs, in the order given.
    elevations : tuple of float
        Degrees.
    rga : tuple of tuple of float
        ``(R11, R12)`` of the structure RGA at s = 1 per elevation (R22 = R11, R21 = R12).
    rows : tuple of dict
        Per design and elevation: ``wind_rms`` (az, el) and ``track_joint_peak`` (az after an
        az event, el after an el event).
    """

    names: tuple[str, ...]
    elevations: tuple[float, ...]
    rga: tuple[tuple[float, float], ...]
    rows: tuple[dict, ...]

    title = "Coupled 2×2 loop of the surrogate"

    def summary(self) -> str:
        """One line for the table's heading."""
        return (
            "RGA of the torque → encoder structure at s = 1 (2.6); wind RMS error (3.22) and "
            "track-joint peak error per axis on the coupled continuous loop"
        )

    def table_rows(self) -> tuple[list[str], list[list[str]]]:
        """Header and rows: the RGA per elevation, then each design's counts per elevation.

        Returns
        -------
        header : list of str
        rows : list of list of str
        """
        header = ["elevation", "R11 (s = 1)", "R12 (s = 1)"]
        for n in self.names:
            header += [f"{n}: wind RMS az, el", f"{n}: track-joint peak az, el"]
        rows = []
        for k, (el, (r11, r12)) in enumerate(zip(self.elevations, self.rga, strict=True)):
            row = [f"{el:g}°", f"{r11:.6f}", f"{r12:.4g}"]
            for d in range(len(self.names)):
                r = self.rows[d * len(self.elevations) + k]
                row += [
                    f"{r['wind_rms'][0]:.4g}, {r['wind_rms'][1]:.4g}",
                    f"{r['track_joint_peak'][0]:.4g}, {r['track_joint_peak'][1]:.4g}",
                ]
            rows.append(row)
        return header, rows

    def to_json(self) -> dict:
        """The add-on's key of ``qftsynth compare --json``.

        Returns
        -------
        dict
            ``{"gbt_coupled": {...}}``.
        """
        return {
            "gbt_coupled": {
                "elevations": list(self.elevations),
                "rga_s1": [{"R11": a, "R12": b} for a, b in self.rga],
                "designs": [
                    {
                        "name": self.names[d],
                        "rows": list(
                            self.rows[d * len(self.elevations) : (d + 1) * len(self.elevations)]
                        ),
                    }
                    for d in range(len(self.names))
                ],
            }
        }

    def report_sections(self, folder: Path) -> list[tuple[str, list]]:
        """The report's section (a table; nothing is written into ``folder``).

        Parameters
        ----------
        folder : Path
            The report's folder.

        Returns
        -------
        list
            One ``(heading, blocks)`` section.
        """
        h, r = self.table_rows()
        return [(self.title, [("p", self.summary() + "."), ("table", h, r)])]


@dataclass(frozen=True)
class GbtMimoCompare:
    """The add-on (entry point group ``qftsynth.mimo_compare_addons``).

    Parameters
    ----------
    elevations : sequence of float
        Degrees; default 5, 30, 60, 90.
    """

    elevations: tuple[float, ...] = ELEVATIONS

    def applies(self, problem) -> bool:
        """True for the GBT az/el problems (name ``gbt-azel…``).

        Parameters
        ----------
        problem : MimoProblem

        Returns
        -------
        bool
        """
        return problem.name.startswith("gbt-azel") and problem.size == 2

    def run(
        self, problem, designs: Sequence, names: Sequence[str], *, seed: int = 0
    ) -> CoupledComparison:
        """The counts of every design at every elevation.

        Parameters
        ----------
        problem : MimoProblem
            A GBT az/el problem (its elevations are :attr:`elevations`).
        designs : sequence of MimoDesign
            Two channels each (az, el).
        names : sequence of str
            Their names.
        seed : int
            Unused: the counts are deterministic (Lyapunov solve, one simulated event).

        Returns
        -------
        CoupledComparison
        """
        rga = []
        for el in self.elevations:
            m = structure_rga(el).matrix
            rga.append((float(m[0, 0].real), float(m[0, 1].real)))
        rows = []
        for d in designs:
            ctrls = [ch.to_control() for ch in d.channels]
            for el in self.elevations:
                w = wind_rms(el, ctrls)
                tj = [track_joint_peak(el, ctrls, a) for a in range(2)]
                rows.append(
                    {
                        "elevation": el,
                        "wind_rms": [float(w[0]), float(w[1])],
                        "track_joint_peak": [float(tj[0][0]), float(tj[1][1])],
                    }
                )
        return CoupledComparison(tuple(names), tuple(self.elevations), tuple(rga), tuple(rows))
