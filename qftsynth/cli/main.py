"""The ``qftsynth`` command: the parser of every subcommand and the error-to-exit-code rule.

Exit codes: 0 success (design feasible / check passed), 1 infeasible (with a proof) or check
failed (with a diagnosis), 2 bad input (one line naming the file, key and reason; ``--debug``
for a traceback), 3 not found or solver failure, 130 interrupted (partial results discarded).

Diagnostics of the library go through :mod:`logging` (loggers ``qftsynth.*``): warnings are
shown on stderr; ``--debug`` (or ``QFTSYNTH_DEBUG=1``) shows debug messages and tracebacks.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import traceback
from collections.abc import Sequence

from .. import __version__
from ..errors import InfeasibleError, InputError, NotFoundError, QftsynthError, SolverError
from ..progress import set_quiet

__all__ = ["main", "build_parser", "configure_logging"]


def _command_modules() -> tuple:
    """The modules contributing a subcommand, each exposing ``add_parser(subparsers)``: the
    core's, then those an application registers (:mod:`qftsynth._plugins`, group
    ``qftsynth.commands``: the telescope's ``gbt`` and ``esc``).

    Imported when the parser is built, not with this module, and never the other way round:
    a command module takes its helpers from :mod:`qftsynth.cli.common`.
    """
    from .. import batch, starter
    from .._plugins import COMMANDS, registered
    from ..mimo import cli as mimo_cli
    from ..shape import cli as shape_cli
    from . import check, compare
    from . import synth as synth_cli

    core = (check, synth_cli, compare, starter, batch, shape_cli, mimo_cli)
    return core + tuple(m for m in registered(COMMANDS) if m not in core)


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``qftsynth`` with every subcommand registered.

    Returns
    -------
    argparse.ArgumentParser
        The parser; each subcommand sets ``func`` to its entry point.
    """
    parser = argparse.ArgumentParser(
        prog="qftsynth", description="Automatic synthesis and certification of QFT controllers."
    )
    parser.add_argument("--version", action="version", version=f"qftsynth {__version__}")
    parser.add_argument(
        "--debug", action="store_true", help="show debug messages and tracebacks of errors"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for mod in _command_modules():
        mod.add_parser(sub)
    return parser


_LABELS = (
    (InputError, "error"),
    (InfeasibleError, "infeasible"),
    (NotFoundError, "not found"),
    (SolverError, "solver failure"),
    (QftsynthError, "error"),
)


class _StderrHandler(logging.StreamHandler):
    """A handler on whatever ``sys.stderr`` is at the time of the message.

    ``main`` may run many times in one process (tests, notebooks) with ``sys.stderr`` replaced
    in between; a handler holding the first stream would write into a closed one.
    """

    _qftsynth_cli = True

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


def configure_logging(debug: bool = False) -> None:
    """Send the ``qftsynth`` loggers to stderr: debug messages with ``debug``, else warnings."""
    logger = logging.getLogger("qftsynth")
    if not any(isinstance(h, _StderrHandler) for h in logger.handlers):
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("qftsynth: %(levelname)s: %(name)s: %(message)s"))
        logger.addHandler(handler)
    logger.setLevel(logging.DEBUG if debug else logging.WARNING)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; errors become one line on stderr and an exit code.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments without the program name (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code: 0 success (feasible, pass), 1 infeasible or fail, 2 bad input, 3 not
        found or solver failure.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or bool(os.environ.get("QFTSYNTH_DEBUG"))
    configure_logging(debug)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        set_quiet(bool(getattr(args, "json", False)))
        return int(args.func(args))
    except QftsynthError as err:
        if debug:
            traceback.print_exc()
        label = next(lab for cls, lab in _LABELS if isinstance(err, cls))
        print(f"qftsynth: {label}: {err}", file=sys.stderr)
        for t in getattr(err, "tried", ()):
            print(f"  tried: {t}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("qftsynth: interrupted; partial results were discarded", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except Exception as err:  # noqa: BLE001 - last resort: a one-line report, not a traceback
        if debug:
            traceback.print_exc()
        print(
            f"qftsynth: internal error: {type(err).__name__}: {err} "
            "(run with --debug for the traceback)",
            file=sys.stderr,
        )
        return 4


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
