"""Progress bars for long work: shown on a terminal, silent otherwise or with ``--json``."""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

__all__ = ["progress", "set_quiet"]

_QUIET = False


def set_quiet(quiet: bool) -> None:
    """Silence every progress bar of this process (the CLI calls this for ``--json``)."""
    global _QUIET
    _QUIET = bool(quiet)


def progress(iterable: Iterable[T], *, total: int | None = None, desc: str = "") -> Iterator[T]:
    """Wrap ``iterable`` in a tqdm bar on stderr when stderr is a terminal and not quiet."""
    enabled = not _QUIET and sys.stderr.isatty()
    if not enabled:
        yield from iterable
        return
    from tqdm import tqdm

    yield from tqdm(iterable, total=total, desc=desc, leave=False, file=sys.stderr)
