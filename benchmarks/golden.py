"""Golden designs: re-synthesise every bundled problem that has a stored design, compare bytes.

Each ``problems/designs/<stem>_synth.json`` is what ``qftsynth.synthesize`` returns for
``problems/<stem>.toml`` (the problem's own seed and backend, no time limit: the problem's
``[solver] time_limit`` is lifted, since a binding limit makes the design depend on the
machine's load), written by :func:`qftsynth.save_design` (key-sorted JSON: same design, same
bytes), with the one-line description of :data:`DESCRIPTIONS` where the file has one.  A change
of the synthesis or the checker that moves any number of a stored design by one bit shows here.

Usage::

    python benchmarks/golden.py --check            # re-synthesise, compare bytes (exit 1 on a diff)
    python benchmarks/golden.py --write            # regenerate the stored designs (not KEPT)
    python benchmarks/golden.py --check toolbox_ex2 gbt_el_sampled   # some of them

Prints a Markdown table: problem, wall-clock seconds, CPU seconds (of this process, all its
threads: the machine may be shared), and whether the fresh bytes equal the stored file.
``--json FILE`` also writes the table.  ``tests/repo/test_golden.py`` runs the cheapest problems in
the slow tier; this command runs all of them.

Byte equality is a property of one machine and one set of library versions: BLAS threading,
the CPU's SIMD paths and the versions of numpy/scipy/clarabel/IPOPT can move the last bits of a
solver's answer, and the exchange loop can then take another path.  On another machine a
difference is first a question (re-run, compare with ``tests/test_bundled_designs.py``, which
only asks that the stored design passes today's checker), not necessarily a regression.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = ROOT / "problems" / "designs"

#: the stored designs' descriptions (written by hand once, kept here so that a regenerated file
#: keeps its text and the check compares whole files)
DESCRIPTIONS = {
    "gbt_az_eso_sampled": "qftsynth synth problems/gbt_az_eso_sampled.toml (seed 0): ESO + notch "
    "+ 2-DOF QFT designed in the w-plane, C_o, F_o, F in z at Ts = 0.02 s, the ESO mapped by "
    "Tustin.",
    "gbt_el_eso_sampled": "qftsynth synth problems/gbt_el_eso_sampled.toml (seed 0): ESO + notch "
    "+ 2-DOF QFT designed in the w-plane, C_o, F_o, F in z at Ts = 0.02 s, the ESO mapped by "
    "Tustin.",
    "gbt_az_sampled": "qftsynth synth problems/gbt_az_sampled.toml (seed 0): discrete 2-DOF "
    "PID-form controller and prefilter at Ts = 0.02 s, designed in the w-plane.",
    "gbt_el_sampled": "qftsynth synth problems/gbt_el_sampled.toml (seed 0): discrete 2-DOF "
    "PID-form controller and prefilter at Ts = 0.02 s, designed in the w-plane.",
    "gbt_az_step": "qftsynth synth problems/gbt_az_step.toml (seed 0): ESO + notch + 2-DOF QFT "
    "against the time-domain tracking spec (20 % overshoot, 15 s settling) and the parabola "
    "steady-state error spec.",
    "toolbox_ex1_sampled": "qftsynth synth problems/toolbox_ex1_sampled.toml (seed 0): C(z) at "
    "Ts = 0.002 s from the w-plane lead-lag k*(w/z+1)/(w/p+1).",
}


#: stored designs kept although today's code synthesises another one: other bundled results are
#: built on them (the MIMO pairs of problems/mimo/designs, the coupled re-tunes started from the
#: b0-free pair, the docs' figures and tables of docs/eso-designs.md and docs/howto/gbt-coupled.md,
#: the checker values tests/test_gbt_coupled.py holds).  ``--check`` reports them and does not
#: fail on them; ``--write`` leaves them unless named.  Regenerate them together with what is
#: built on them, then remove them from here.
KEPT = {
    "gbt_az": "the MIMO pair gbt-azel_synth is built on it",
    "gbt_el": "the MIMO pair gbt-azel_synth is built on it",
    "gbt_az_b0": "the MIMO pair gbt-azel_b0_synth and the coupled re-tunes are built on it",
    "gbt_el_b0": "the MIMO pair gbt-azel_b0_synth and the coupled re-tunes are built on it",
}


def stems() -> list[str]:
    """The problems with a stored synthesised design, by name (``<stem>_synth.json``)."""
    return sorted(p.name[: -len("_synth.json")] for p in DESIGNS.glob("*_synth.json"))


def stored_path(stem: str) -> Path:
    """The stored golden design of problem ``stem``."""
    return DESIGNS / f"{stem}_synth.json"


def golden_bytes(stem: str) -> tuple[bytes, float, float]:
    """Synthesise problem ``stem`` afresh and return the design file's bytes.

    Parameters
    ----------
    stem : str
        The problem's file name without ``.toml`` (``problems/<stem>.toml``).

    Returns
    -------
    data : bytes
        What :func:`qftsynth.save_design` writes for the design (with its description).
    wall : float
        Wall-clock seconds of the synthesis.
    cpu : float
        CPU seconds of this process (all threads) during the synthesis.
    """
    from qftsynth import load_problem, save_design, synthesize
    from qftsynth._io import atomic_write_json

    problem = load_problem(ROOT / "problems" / f"{stem}.toml")
    t0, c0 = time.perf_counter(), time.process_time()
    # no time limit: a binding one (gbt_az_step's 300 s on a loaded machine) ends the search
    # where the clock stops it, and the same seed then gives another design
    design = synthesize(problem, time_limit=math.inf)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "design.json"
        if stem in DESCRIPTIONS:
            # a design file may carry a description (the reader accepts and ignores it); the
            # Design has no such field, so it is added to the writer's JSON object
            atomic_write_json(path, design.to_json() | {"description": DESCRIPTIONS[stem]})
        else:
            # through save_design itself, so that the comparison covers the writer too
            save_design(design, path)
        data = path.read_bytes()
    return data, wall, cpu


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--check", action="store_true", help="compare with the stored files")
    mode.add_argument("--write", action="store_true", help="regenerate the stored files")
    ap.add_argument("stems", nargs="*", help="problems to run (default: every stored design)")
    ap.add_argument("--json", metavar="FILE", help="also write the table as JSON")
    ap.add_argument(
        "--against",
        metavar="DIR",
        help="with --check: compare with the <stem>_synth.json files of DIR instead (e.g. a "
        "copy of an earlier run, to test determinism, or another machine's output)",
    )
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    known = stems()
    todo = args.stems or known
    unknown = [s for s in todo if s not in known]
    if unknown:
        ap.error(f"no stored design for {', '.join(unknown)} (known: {', '.join(known)})")
    if args.against and not args.check:
        ap.error("--against goes with --check")
    rows = []
    print("| problem | wall s | CPU s | identical |")
    print("|---|---:|---:|---|")
    for stem in todo:
        if args.write and stem in KEPT and not args.stems:
            print(f"| {stem} | — | — | kept ({KEPT[stem]}) |", flush=True)
            continue
        path = stored_path(stem)
        before = (Path(args.against) / path.name if args.against else path).read_bytes()
        data, wall, cpu = golden_bytes(stem)
        same = data == before
        if args.write and not same:
            path.write_bytes(data)
        kept = stem in KEPT and not same and not args.write
        rows.append(
            {"problem": stem, "wall_s": wall, "cpu_s": cpu, "identical": same, "kept": kept}
        )
        verdict = "yes" if same else f"no, kept ({KEPT[stem]})" if kept else "no"
        print(f"| {stem} | {wall:.1f} | {cpu:.1f} | {verdict} |", flush=True)
    total_w = sum(r["wall_s"] for r in rows)
    total_c = sum(r["cpu_s"] for r in rows)
    print(
        f"| total | {total_w:.1f} | {total_c:.1f} | {sum(r['identical'] for r in rows)}"
        f"/{len(rows)} |"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    if args.write:
        print(f"wrote {sum(not r['identical'] for r in rows)} changed file(s)")
        return 0
    return 0 if all(r["identical"] or r["kept"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
