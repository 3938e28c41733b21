"""Atomic file output: every file qftsynth writes appears whole or not at all."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Literal

__all__ = [
    "atomic_write_text",
    "atomic_write_bytes",
    "atomic_write_json",
    "save_figure",
    "OutputFolder",
    "remove_stale_verdicts",
    "VERDICT_FILES",
]


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp creates the file private (0600); a result file gets the mode any new file
        # would (0666 less the umask)
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write UTF-8 ``text`` atomically (see :func:`atomic_write_bytes`)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as indented, key-sorted JSON atomically, so equal objects give equal bytes."""
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def save_figure(fig, path: str | os.PathLike, *, dpi: int = 110) -> Path:
    """Save a matplotlib figure atomically as PNG; close it if pyplot manages it."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight", metadata={"Software": None})
    if getattr(fig.canvas, "manager", None) is not None:
        # made by pyplot (e.g. in a user's script): release it from pyplot's registry.  Figures
        # of qftsynth.viz.figure have no manager and need no pyplot import here.
        import matplotlib.pyplot as plt

        plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


class OutputFolder:
    """Build a folder of outputs in a temporary sibling; move the files in only on success.

    Use as ``with OutputFolder(out) as tmp: ...write into tmp...``.  On an exception (including
    Ctrl-C) the temporary folder is removed and ``out`` is left as it was: a report is either
    complete or absent, never half-written.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.tmp: Path | None = None

    def __enter__(self) -> Path:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(
            tempfile.mkdtemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        )
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> Literal[False]:
        import shutil

        assert self.tmp is not None
        try:
            if exc_type is None:
                self.path.mkdir(parents=True, exist_ok=True)
                for item in sorted(self.tmp.iterdir()):
                    target = self.path / item.name
                    if target.is_dir() and not item.is_dir():
                        shutil.rmtree(target)
                    if item.is_dir():
                        if target.exists():
                            shutil.rmtree(target)
                        shutil.move(str(item), str(target))
                    else:
                        os.replace(item, target)
        finally:
            shutil.rmtree(self.tmp, ignore_errors=True)
        return False


#: what a synthesis output folder states its verdict with: the design and its certificate and
#: report (feasible), the proof (infeasible), the not-found report and the failed candidate
VERDICT_FILES = (
    "design.json",
    "certificate.json",
    "report.md",
    "report.html",
    "proof.json",
    "not_found.json",
    "failed_candidate.json",
)


def remove_stale_verdicts(
    folder: str | os.PathLike | None, written: set[str], extra: tuple[str, ...] = ()
) -> None:
    """Remove the verdict files (and ``extra`` files or folders) of an earlier run that this
    run did not write, so that a reused output folder never shows two verdicts."""
    import shutil

    if not folder:
        return
    for name in VERDICT_FILES + tuple(extra):
        if name in written:
            continue
        target = Path(folder) / name
        if target.is_dir():
            shutil.rmtree(target, ignore_errors=True)
        elif target.exists():
            target.unlink()
