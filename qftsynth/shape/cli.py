"""``qftsynth shape PROBLEM [DESIGN]``: the Nichols workbench in the browser."""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_parser"]


def _cmd_shape(args: argparse.Namespace) -> int:
    from ..design import load_design
    from ..errors import InputError
    from ..problem import load_problem
    from .server import make_server
    from .session import Workbench

    if not 0 <= args.port <= 65535:
        raise InputError(
            f"{args.port} is not a TCP port (0 to 65535; 0 picks a free one)", key="--port"
        )
    _refuse_multi_loop(args.problem)
    # everything is validated before the server starts: a bad file costs nothing
    problem = load_problem(args.problem)
    design = load_design(args.design) if args.design else None
    save_to = args.save_to or args.design or "design.json"
    try:
        wb = Workbench(problem, design, save_to=save_to)
    except InputError as err:
        raise err.located(
            file=args.design if err.key == "problem" and args.design else args.problem
        ) from None
    wb.bounds_json()  # the bounds once, before the page asks for them
    try:
        server = make_server(wb, args.port, quiet=not args.verbose)
    except OSError as err:
        raise InputError(
            f"cannot listen on 127.0.0.1:{args.port}: {err.strerror}", key="--port"
        ) from None
    print(f"qftsynth shape: {problem.name} on {server.url}  (Ctrl-C stops)", flush=True)
    if not args.no_browser:
        import webbrowser

        webbrowser.open(server.url)
    # Ctrl-C is how the page is stopped (the docs and the banner say so): a process started
    # in the background of a non-interactive shell inherits SIGINT ignored, and Python then
    # installs no KeyboardInterrupt for it, so the handler is set here, whatever was inherited
    import signal

    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print("qftsynth shape: stopped", file=sys.stderr)
    finally:
        server.server_close()
    return 0


def _refuse_multi_loop(path: str) -> None:
    """The loops the workbench cannot shape, refused with the reason before anything starts.

    A cascade (two nested loops, C_inner designed first and frozen into the outer plant) and
    a MIMO problem (a matrix of loops closed in sequence) have no single controller whose
    L0 one Nichols chart shows against one set of bounds; their commands are ``check`` and
    ``synth``.

    Raises
    ------
    InputError
        For a ``qftsynth-cascade/…`` or ``qftsynth-mimo/…`` file.
    """
    from ..cascade.problem import is_cascade_file
    from ..errors import InputError
    from ..mimo.problem import is_mimo_file

    if is_cascade_file(path):
        raise InputError(
            "a cascade problem has two nested loops (the inner controller is "
            "designed first and becomes part of the outer plant): there is no "
            "single loop to shape on one Nichols chart; use `qftsynth synth` and "
            "`qftsynth check` on it",
            key="format",
        ).located(file=path)
    if is_mimo_file(path):
        raise InputError(
            "a MIMO problem closes a matrix of loops in sequence: there is no "
            "single loop to shape on one Nichols chart; use `qftsynth synth` and "
            "`qftsynth check` on it",
            key="format",
        ).located(file=path)


def add_parser(subparsers) -> None:
    """Register ``qftsynth shape PROBLEM [DESIGN] [--port N] [--no-browser] ...``."""
    p = subparsers.add_parser(
        "shape",
        help="shape a loop by hand on a Nichols chart in the browser",
        description="Serve the Nichols workbench for PROBLEM on 127.0.0.1: the bounds at every "
        "design frequency, the nominal loop of an editable controller, the "
        "prefilter view, the magnitude view of specs without a Nichols bound, and "
        "Check, Synthesise from here, Compare and Save. Sampled-data and ESO "
        "problems are shaped too; cascade and MIMO problems are refused. Opens "
        "the default browser unless --no-browser; Ctrl-C stops it.",
    )
    p.add_argument("problem", help="problem file (TOML, qftsynth-problem/1)")
    p.add_argument("design", nargs="?", help="design file to open (JSON, qftsynth-design/1)")
    p.add_argument("--port", type=int, default=0, help="TCP port (default 0: a free port)")
    p.add_argument(
        "--no-browser",
        action="store_true",
        dest="no_browser",
        help="do not open a browser; only print the address",
    )
    p.add_argument(
        "--save-to",
        dest="save_to",
        metavar="PATH",
        help="design file written by Save (default: DESIGN, else ./design.json); "
        "an existing file is replaced only when overwrite is ticked",
    )
    p.add_argument("--verbose", action="store_true", help="log every request on stderr")
    p.set_defaults(func=_cmd_shape)
