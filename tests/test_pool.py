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
from pathlib import Path

import pytest

from baselines.pool import INTERRUPTS, worker_pool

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
