"""The process pool every parallel run of the project uses (the evaluation backends, the studies).

An interrupt must never land inside a fork. When SIGINT or SIGTERM reaches the parent while
``multiprocessing`` is starting a pool, the signal's handler (``baselines.evaluate``'s
:func:`~baselines.evaluate.interrupt_signals` raises there) runs wherever the interpreter
happens to be, and two places are fatal:

* between a worker's fork and its registration (``Process.start``): the worker is not
  among the parent's children, so neither ``Pool.terminate`` nor the exit hook stops it. It
  waits forever on the task queue's lock, which a terminated sibling held, and it keeps the
  parent's stdout and stderr open, so a caller waiting for them waits forever too;
* inside an at-fork hook (``logging`` registers one): the exception is printed as "ignored" and
  the interrupt is lost, and the run goes on as if nobody had pressed Ctrl-C.

:func:`worker_pool` therefore starts the pool with both signals blocked (``pthread_sigmask``;
where it does not exist, as on Windows, nothing is blocked). A signal that arrives meanwhile
waits in the kernel and is handled once the pool is whole, inside the block that terminates
it. The workers unblock both signals first thing. A worker ignores SIGINT, which a terminal
sends to the whole process group, so the parent alone decides, and it dies on SIGTERM, which is
how ``Pool.terminate`` stops it.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from multiprocessing.pool import Pool

__all__ = ["INTERRUPTS", "worker_pool"]

INTERRUPTS = frozenset({signal.SIGINT, signal.SIGTERM})
_MASKABLE = hasattr(signal, "pthread_sigmask")


def _start_worker(initializer: Callable[[], None] | None) -> None:
    """A worker's first act: ignore Ctrl-C, die on SIGTERM, unblock both (the parent forked it
    with them blocked; a SIGTERM that came meanwhile kills it now), then ``initializer``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a forked copy of the parent's handler must go
    if _MASKABLE:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, INTERRUPTS)
    if initializer is not None:
        initializer()


@contextmanager
def worker_pool(processes: int, initializer: Callable[[], None] | None = None
                ) -> Iterator[Pool]:
    """A pool of ``processes`` workers (fork on Linux, spawn elsewhere), started with SIGINT
    and SIGTERM blocked (module docstring); ``initializer`` runs in each worker after its
    signals are set.

    On leaving the block normally the pool is closed and joined; on any exception (the
    interrupt included, and a generator closed mid-way) it is terminated and joined first.
    """
    if processes < 1:
        raise ValueError(f"processes must be >= 1, got {processes!r}")
    ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
    old = signal.pthread_sigmask(signal.SIG_BLOCK, INTERRUPTS) if _MASKABLE else None
    try:
        pool = ctx.Pool(processes, initializer=_start_worker, initargs=(initializer,))
    except BaseException:
        if old is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        raise
    try:
        if old is not None:  # a signal held back during the start is handled here
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        yield pool
    except BaseException:
        pool.terminate()  # an interrupt or a failed task: stop the rest now
        pool.join()
        raise
    pool.close()
    pool.join()
