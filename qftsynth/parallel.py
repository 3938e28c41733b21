"""Parallel maps with results identical to the serial run (issue: scale-out).

Work is split into independent, deterministic tasks whose results are gathered *in order*, so
the outcome never depends on the number of workers or on the scheduler: serial, joblib
processes on one machine (``workers=N``), or a dask.distributed cluster
(``scheduler="tcp://host:8786"``) through joblib's dask backend.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import TypeVar

from .errors import InputError

T = TypeVar("T")
R = TypeVar("R")

__all__ = ["Executor", "SERIAL", "parallel_map", "parallel_imap"]


@dataclass(frozen=True)
class Executor:
    """Where tasks run: ``workers`` processes (1 = in this process) or a dask scheduler."""

    workers: int = 1
    scheduler: str | None = None

    def __post_init__(self):
        if (
            not isinstance(self.workers, int)
            or isinstance(self.workers, bool)
            or not 1 <= self.workers <= 256
        ):
            raise InputError(
                f"workers must be an integer from 1 to 256, got {self.workers!r}", key="workers"
            )
        if self.scheduler is not None and not str(self.scheduler).startswith(
            ("tcp://", "tls://", "inproc://", "ucx://")
        ):
            raise InputError(
                f"scheduler must be an address like tcp://host:8786, got {self.scheduler!r}",
                key="scheduler",
            )

    @property
    def is_serial(self) -> bool:
        return self.workers == 1 and self.scheduler is None


SERIAL = Executor()


def parallel_map(fn: Callable[[T], R], items: Iterable[T], executor: Executor = SERIAL) -> list[R]:
    """``[fn(x) for x in items]``, possibly in parallel, in the order of ``items``.

    ``fn`` must be picklable (a module-level function or a ``functools.partial`` of one) when
    ``executor`` is not serial.
    """
    items = list(items)
    if executor.is_serial or len(items) <= 1:
        return [fn(x) for x in items]
    import joblib

    if executor.scheduler is not None:
        try:
            from dask.distributed import Client
        except ImportError:
            raise InputError(
                "a dask scheduler needs the 'cluster' extra: pip install 'qftsynth[cluster]'",
                key="scheduler",
            ) from None
        with (
            Client(executor.scheduler, timeout=30) as client,
            joblib.parallel_config(backend="dask", wait_for_workers_timeout=60),
        ):
            del client
            return list(joblib.Parallel()(joblib.delayed(fn)(x) for x in items))
    return list(parallel_imap(fn, items, executor))


def parallel_imap(
    fn: Callable[[T], R], items: Iterable[T], executor: Executor = SERIAL
) -> Iterator[R]:
    """:func:`parallel_map` as an iterator: the results in the order of ``items``, each as
    soon as it and those before it are done.

    The caller can act on the first results while the workers still compute the later
    ones; what it receives, and in which order, is the same as :func:`parallel_map` returns.
    """
    items = list(items)
    if executor.is_serial or len(items) <= 1:
        for x in items:
            yield fn(x)
        return
    if executor.scheduler is not None:
        # the cluster path gathers the results at once (its futures are not streamed)
        yield from parallel_map(fn, items, executor)
        return
    import joblib

    # the workers' numerical libraries get this process's thread count (loky would give
    # them cores/workers): a BLAS with another number of threads sums in another order, and
    # on a hard synthesis those last bits can lead to another design
    with joblib.parallel_config(
        backend="loky", n_jobs=executor.workers, inner_max_num_threads=_own_threads()
    ):
        yield from joblib.Parallel(return_as="generator")(joblib.delayed(fn)(x) for x in items)


#: the variables that fix the thread count of OpenMP, OpenBLAS and MKL, as loky sets them
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _own_threads() -> int:
    """The thread count of this process's numerical libraries: the one set in the
    environment, else one per usable core (their default)."""
    import os

    for name in _THREAD_VARIABLES:
        value = os.environ.get(name, "")
        if value.isdigit() and int(value) > 0:
            return int(value)
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def chunks(n: int, size: int) -> Sequence[range]:
    """Index ranges ``[0, size), [size, 2·size), ...`` covering ``range(n)``."""
    return [range(i, min(i + size, n)) for i in range(0, n, size)]
