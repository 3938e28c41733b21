"""Helpers shared by the command modules: tables, parallel options.

Every command module (``qftsynth.cli.check``, ``qftsynth.cli.synth``, ``qftsynth.gbt.cli`` …)
imports from here, never from :mod:`qftsynth.cli.main`, which imports the command modules: the
dependency runs one way.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

__all__ = ["print_table", "add_parallel_arguments", "executor_from_args", "report_infeasible"]


def positive_seconds(text: str) -> float:
    """The argparse type of ``--time-limit``: a finite number of seconds above 0 (argparse then
    says ``argument --time-limit: ...`` and exits 2)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(
            f"{text!r}: the time limit must be a positive, finite number of seconds"
        )
    return value


def print_table(header: Sequence[str], rows: Sequence[Sequence[object]], file=None) -> None:
    """Print an aligned plain-text table."""
    file = file or sys.stdout
    cells = [[str(c) for c in header]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    for k, r in enumerate(cells):
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip(), file=file)
        if k == 0:
            print("  ".join("-" * w for w in widths), file=file)


def add_parallel_arguments(p: argparse.ArgumentParser) -> None:
    """``--workers N`` and ``--scheduler ADDR``: results are identical to the serial run."""
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        help="parallel worker processes on this machine (default 1)",
    )
    p.add_argument("--scheduler", help="dask.distributed scheduler address, tcp://host:port")


def executor_from_args(args: argparse.Namespace):
    from ..parallel import Executor

    return Executor(
        workers=getattr(args, "workers", 1) or 1, scheduler=getattr(args, "scheduler", None)
    )


def report_infeasible(
    args: argparse.Namespace,
    name: str,
    err,
    *,
    heading: str,
    extra: dict | None = None,
    stale: tuple[str, ...] = (),
) -> int:
    """An infeasibility proof: ``proof.json`` into ``--out`` (an earlier run's verdict files
    leave), one JSON object with ``--json``, else the heading and the diagnosis; exit code 1."""
    import json

    from .._io import OutputFolder, atomic_write_json, remove_stale_verdicts
    from ..synth.diagnosis import diagnosis_text

    proof = err.diagnosis
    data = proof.to_json() if hasattr(proof, "to_json") else {"diagnosis": str(proof)}
    extra = extra or {}
    if args.out:
        with OutputFolder(args.out) as tmp:
            atomic_write_json(tmp / "proof.json", {**extra, **data} if extra else data)
        remove_stale_verdicts(args.out, {"proof.json"}, stale)
    if args.json:
        print(
            json.dumps(
                {"status": "infeasible", "problem": name, **extra, "proof": data}, sort_keys=True
            )
        )
    else:
        print(heading)
        print(diagnosis_text(proof))
    return 1
