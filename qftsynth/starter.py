"""``qftsynth init KIND [PATH]``: write a commented starter problem file.

The starters are package data (``qftsynth/data/starters/KIND.toml``), not strings in this
module, so that they are ordinary files a test can validate and solve, and that a user can read
in the installed package:

``qft``
    A classic two-parameter plant family with robust stability and sensitivity specs and a
    lead-lag controller (``qftsynth-problem/1``; ``qftsynth synth`` certifies it).
``eso``
    An extended-state-observer problem on a family around eq. (3.8) of the dissertation
    (``qftsynth-problem/1`` with an ``[eso]`` table).
``cascade``
    A two-loop servo (``qftsynth-cascade/1``): an inner speed loop and an outer position loop,
    designed in turn and certified as one system (``qftsynth synth``).
``esc``
    A subreflector extremum-seeking scenario (``qftsynth-esc/1``) with a short horizon, for
    ``qftsynth esc simulate|stability|tune``.

Exit codes: 0 written, 2 unknown kind or PATH exists (without ``--force``) or cannot be
written.
"""

from __future__ import annotations

import argparse
import sys
from importlib import resources
from pathlib import Path

from ._io import atomic_write_text
from .errors import InputError

__all__ = ["KINDS", "starter_text", "write_starter", "add_parser", "run"]

KINDS: dict[str, str] = {
    "qft": "QFT problem: plant family, robust stability and sensitivity, lead-lag controller",
    "eso": "ESO problem: observer bandwidth, ESO specs (3.13)/(3.15), outer lead controller",
    "esc": "ESC scenario: GBT subreflector extremum seeking with QD feed-forward (ch. 4)",
    "cascade": "cascade problem: inner speed loop, outer position loop on the equivalent plant",
}


def starter_text(kind: str) -> str:
    """Return the text of the starter file of ``kind``.

    Parameters
    ----------
    kind : {"qft", "eso", "esc", "cascade"}

    Raises
    ------
    InputError
        ``kind`` is not one of :data:`KINDS`.
    """
    if kind not in KINDS:
        raise InputError(f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}", key="KIND")
    return (resources.files("qftsynth") / "data" / "starters" / f"{kind}.toml").read_text(
        encoding="utf-8"
    )


def write_starter(kind: str, path: str | Path, *, force: bool = False) -> Path:
    """Write the starter of ``kind`` to ``path`` atomically.

    Parameters
    ----------
    kind : {"qft", "eso", "esc", "cascade"}
    path : str or Path
        Destination; missing parent folders are created.
    force : bool
        Replace an existing file.  Without it an existing ``path`` is an error, because a
        starter written over a problem someone edited would silently lose their work.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    InputError
        Unknown kind, ``path`` exists (and not ``force``), is a directory, or cannot be written.
    """
    text = starter_text(kind)
    path = Path(path)
    if path.is_dir():
        raise InputError("is a directory; give a file name such as problem.toml", file=str(path))
    if path.exists() and not force:
        raise InputError("exists; use --force to overwrite it", file=str(path))
    try:
        return atomic_write_text(path, text)
    except OSError as err:
        raise InputError(f"cannot write: {err.strerror or err}", file=str(path)) from None


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``init`` subcommand."""
    kinds = "; ".join(f"{k}: {v}" for k, v in KINDS.items())
    p = subparsers.add_parser(
        "init",
        help="write a commented starter problem file (qft, eso, esc or cascade)",
        description=f"Write a commented starter problem file of KIND to PATH, or to standard "
        f"output without PATH. Kinds — {kinds}. An existing PATH is kept unless "
        f"--force. Exit 0 written, 2 bad input.",
    )
    p.add_argument("kind", metavar="KIND", choices=tuple(KINDS), help="qft | eso | esc | cascade")
    p.add_argument(
        "path", metavar="PATH", nargs="?", help="file to write (default: standard output)"
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing PATH")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Entry point of ``qftsynth init``."""
    if args.path is None:
        sys.stdout.write(starter_text(args.kind))
        return 0
    out = write_starter(args.kind, args.path, force=args.force)
    follow = {
        "qft": f"qftsynth synth {out} --out report",
        "eso": f"qftsynth synth {out} --out report",
        "esc": f"qftsynth esc simulate {out} --out esc_report",
        "cascade": f"qftsynth synth {out} --out report",
    }[args.kind]
    # the hint goes to stderr so that stdout stays clean for scripts
    print(f"wrote {out}; next: {follow}", file=sys.stderr)
    return 0
