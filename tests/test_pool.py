"""baselines.pool: an interrupt during a pool's start is neither lost nor leaves a worker behind.

The interrupt is a real SIGINT, sent by the parent to itself right after each of the pool's
forks (an at-fork hook), which is exactly the window where it used to orphan a worker or vanish
inside ``logging``'s own at-fork hook (``baselines.pool``'s docstring).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from baselines.pool import INTERRUPTS, results_of, worker_pool

ROOT = Path(__file__).resolve().parents[1]

# the parent: SIGINT to itself after every fork; each worker writes its pid down
INTERRUPTED_START = r"""
import logging, os, signal, sys
from baselines.evaluate import interrupt_signals
from baselines.pool import worker_pool

pids = sys.argv[1]
logging.getLogger("pool-test")  # logging's own at-fork hook is registered, as in any program


def note_pid():
    with open(pids, "a") as fh:
        fh.write(f"{os.getpid()}\n")


os.register_at_fork(after_in_child=note_pid,
                    after_in_parent=lambda: os.kill(os.getpid(), signal.SIGINT))
try:
    with interrupt_signals(), worker_pool(2) as pool:
        pool.map(abs, range(10))
except KeyboardInterrupt as err:
    print("interrupted", getattr(err, "signum", None))
else:
    print("not interrupted")
"""


@pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="POSIX signal masks")
def test_a_sigint_during_the_pools_start_stops_it_and_leaves_no_worker(tmp_path):
    pids = tmp_path / "pids"
    for attempt in range(5):  # five starts, each hit in its fork window
        pids.unlink(missing_ok=True)
        proc = subprocess.Popen([sys.executable, "-c", INTERRUPTED_START, str(pids)], cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            # an orphaned worker would hold these pipes open: communicate would time out
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        workers = [int(p) for p in pids.read_text().split()]
        alive = []
        for pid in workers:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                continue
            alive.append(pid)
            os.kill(pid, signal.SIGKILL)
        assert proc.returncode == 0, err
        assert out.split() == ["interrupted", str(int(signal.SIGINT))], (attempt, out, err)
        assert "ignored" not in err and "Traceback" not in err, err
        assert len(workers) == 2 and alive == [], (attempt, workers, alive)


def _worker_signals(_: int) -> tuple[bool, bool, list[int]]:
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, []) if hasattr(
        signal, "pthread_sigmask") else set()
    return (signal.getsignal(signal.SIGINT) == signal.SIG_IGN,
            signal.getsignal(signal.SIGTERM) == signal.SIG_DFL,
            sorted(int(s) for s in blocked if s in INTERRUPTS))


def _initialized(_: int) -> str | None:
    return os.environ.get("POOL_TEST_INIT")


def _set_init() -> None:
    os.environ["POOL_TEST_INIT"] = "yes"


def test_workers_ignore_ctrl_c_die_on_sigterm_and_block_neither():
    before = signal.pthread_sigmask(signal.SIG_BLOCK, []) if hasattr(
        signal, "pthread_sigmask") else None
    with worker_pool(2, initializer=_set_init) as pool:
        states = pool.map(_worker_signals, range(8))
        inits = pool.map(_initialized, range(8))
    assert states == [(True, True, [])] * 8
    assert inits == ["yes"] * 8
    if before is not None:  # the parent's mask is its own again
        assert signal.pthread_sigmask(signal.SIG_BLOCK, []) == before
    assert "POOL_TEST_INIT" not in os.environ


def test_a_failing_task_terminates_the_pool_and_raises():
    with pytest.raises(ZeroDivisionError), worker_pool(2) as pool:
        pool.starmap(divmod, [(1, 1), (2, 0)])
    assert pool._state == "TERMINATE"  # noqa: SLF001 - terminated, not merely closed


@pytest.mark.parametrize("processes", [0, -1])
def test_a_pool_of_no_workers_is_refused(processes):
    with pytest.raises(ValueError, match=f"processes must be >= 1, got {processes}"), \
            worker_pool(processes):
        pass


class _Stop(Exception):
    pass


def _slow(x: int) -> int:
    time.sleep(0.5)
    return x


def _raise_stop(signum, frame):  # noqa: ANN001, ANN202
    raise _Stop(signum)


@pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="POSIX signal masks")
def test_an_interrupt_while_waiting_for_results_is_raised_outside_the_pools_locks():
    """The main thread waits for a pool's results in a Condition on a plain lock that the
    pool's threads take too; a handler raising inside that wait can release a lock another
    thread holds (baselines.pool's docstring). results_of waits with the signals blocked, so
    a real SIGINT sent mid-wait is raised from results_of itself, never from inside
    threading's wait, promptly, and the pool still terminates."""
    previous = signal.signal(signal.SIGINT, _raise_stop)
    timer = threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGINT))
    try:
        with pytest.raises(_Stop) as caught, worker_pool(2) as pool:
            timer.start()
            start = time.monotonic()
            for _ in results_of(pool.imap_unordered(_slow, range(8), chunksize=1)):
                pass
        elapsed = time.monotonic() - start
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    frames = []
    tb = caught.tb
    while tb is not None:
        frames.append(tb.tb_frame.f_code.co_name)
        tb = tb.tb_next
    assert frames[-3:] == ["results_of", "_deliver", "_raise_stop"], frames  # not in wait
    assert elapsed < 0.45  # before the first result: within a poll of the signal
    assert pool._state == "TERMINATE"  # noqa: SLF001


def test_results_of_gives_every_result_in_the_pools_order():
    with worker_pool(2) as pool:
        assert list(results_of(pool.imap(abs, range(-20, 0)))) == list(range(20, 0, -1))
        assert sorted(results_of(pool.imap_unordered(abs, range(-9, 0)))) == list(range(1, 10))
        with pytest.raises(TypeError, match="chunksize 1, got generator"):
            next(results_of(pool.imap(abs, range(4), chunksize=2)))
