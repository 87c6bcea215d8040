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

Nor must an interrupt land inside the pool's locks. The main thread waits for results in a
``threading.Condition`` on a plain lock, which the pool's result and task threads take too. A
signal handler that raises while the main thread re-acquires that lock leaves the ``with``
block releasing a lock another thread holds; that thread's ``notify`` then fails ("cannot
notify on un-acquired lock"), the thread dies, its sentinels are never sent, and the idle
workers keep the task queue's lock, so ``Pool.terminate`` waits forever (a rare hang of the
interrupted-sweep test, with an exception in the task-handler thread at ``set_length``).
:func:`results_of` therefore waits for each result in short slices during which a signal is
only noted, and hands a noted signal to its handler between two slices, outside every lock.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from multiprocessing.pool import IMapIterator, Pool
from typing import Any

__all__ = ["INTERRUPTS", "results_of", "signals_postponed", "start_method", "worker_pool"]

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


def start_method() -> str:
    """How :func:`worker_pool` starts its workers: ``fork`` on Linux, ``spawn`` elsewhere, and
    ``forkserver`` on Linux while a Ray session runs in this process. Ray's gRPC threads make a
    fork unsafe: a forked worker can block for good in gRPC's at-fork handler, on a mutex a gRPC
    thread held at the fork (seen: a local sweep after a Ray sweep in one test process, both
    workers waiting in ``PosixEventEngine::Cancel``). The fork server is a fresh interpreter, so
    its workers inherit no gRPC state; what the tasks need reaches them pickled, as Ray's do."""
    if not sys.platform.startswith("linux"):
        return "spawn"
    ray = sys.modules.get("ray")
    if ray is not None and getattr(ray, "is_initialized", lambda: False)():
        return "forkserver"
    return "fork"


@contextmanager
def worker_pool(processes: int, initializer: Callable[[], None] | None = None
                ) -> Iterator[Pool]:
    """A pool of ``processes`` workers (:func:`start_method`), started with SIGINT and SIGTERM
    blocked (module docstring); ``initializer`` runs in each worker after its signals are set.

    On leaving the block normally the pool is closed and joined; on any exception (the
    interrupt included, and a generator closed mid-way) it is terminated and joined first.
    """
    if processes < 1:
        raise ValueError(f"processes must be >= 1, got {processes!r}")
    ctx = mp.get_context(start_method())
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


def results_of(results: IMapIterator, poll: float = 0.05) -> Iterator[Any]:
    """The items of a pool's ``imap`` or ``imap_unordered`` iterator, each waited for in slices
    of ``poll`` seconds with SIGINT's and SIGTERM's handlers swapped for one that only notes
    the signal (module docstring); after each slice the handlers are put back and a noted
    signal goes to its own handler, here, outside the pool's locks (at most ``poll`` s late).
    Blocking the signals instead would not do: the kernel hands a process's signal to any
    thread that does not block it (a progress bar's monitor thread), and the main thread then
    runs the Python handler wherever it is. Outside the main thread (where handlers cannot be
    set, and none run) the iterator as it is. ``chunksize`` 1 only: with larger chunks
    ``imap`` returns a plain generator, which cannot wait in slices (TypeError)."""
    if not isinstance(results, IMapIterator):
        raise TypeError(f"results_of takes the iterator of imap or imap_unordered with "
                        f"chunksize 1, got {type(results).__name__}")
    if threading.current_thread() is not threading.main_thread():
        yield from results
        return
    noted: list[int] = []

    def note(signum: int, frame: Any) -> None:
        noted.append(signum)

    while True:
        held = {s: signal.signal(s, note) for s in INTERRUPTS if signal.getsignal(s) is not None}
        try:
            item = results.next(timeout=poll)
        except mp.TimeoutError:
            continue
        except StopIteration:
            return
        finally:  # runs before the continue and the return: a noted signal is handled first
            for signum, handler in held.items():
                signal.signal(signum, handler)
            if noted:
                _deliver(noted.pop(0), held)
        yield item


@contextmanager
def signals_postponed() -> Iterator[None]:
    """SIGINT and SIGTERM during the block are only noted, and go to their own handlers once
    it ends (the first one noted), so the block runs whole: a checkpoint written, a Ray wait
    that Ray would otherwise turn into a bare KeyboardInterrupt (reporting a SIGTERM as
    SIGINT), a session's teardown. Handlers are swapped rather than signals blocked for the
    reason :func:`results_of` gives. Outside the main thread the block as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    noted: list[int] = []

    def note(signum: int, frame: Any) -> None:
        noted.append(signum)

    held = {s: signal.signal(s, note) for s in INTERRUPTS if signal.getsignal(s) is not None}
    try:
        yield
    finally:
        for signum, handler in held.items():
            signal.signal(signum, handler)
    if noted:
        _deliver(noted[0], held)


def _deliver(signum: int, handlers: dict[int, Any]) -> None:
    """Hand a signal noted by :func:`results_of` to the handler it was noted for."""
    handler = handlers.get(signum)
    if callable(handler):
        handler(signum, None)
    elif handler == signal.SIG_DFL:
        signal.raise_signal(signum)  # the default action (its handler is back in force)
