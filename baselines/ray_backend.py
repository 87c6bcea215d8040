"""The evaluation's Ray backend: the episodes of ``baselines.evaluate`` as Ray tasks.

``python -m baselines.evaluate --backend ray`` runs each (case, seed) episode as one Ray task
through :class:`RayBackend`, a :data:`baselines.evaluate.Backend` like the local pool: the
journal, ``--resume``, the interrupt handling and the outputs stay the driver's, so the results
are those of the local backend for the same seeds (an episode depends on its seed only, never on
the process that runs it).

=====================  ======================================================================
where Ray runs         what this module does
=====================  ======================================================================
no address (default)   starts a local Ray with ``num_cpus = workers``, the dashboard UI off
                       (``include_dashboard=False``; Ray 2.60 still starts its dashboard
                       process, on port 8265, which ``ray.shutdown()`` stops), its
                       session, sockets and logs in a fresh short folder under the system temp
                       dir (never ``/tmp/ray``; Unix socket paths are limited to 107 bytes, so
                       not inside a deep run folder), and removes that folder after
                       ``ray.shutdown()``
``address=ADDR``       ``ray.init(address=ADDR)``, ADDR ``"auto"``, ``HOST:PORT`` or
                       ``ray://HOST:PORT`` (Ray Client), checked to answer first
                       (:func:`check_address`; ``"local"`` is refused: leave the address out):
                       the cluster's own CPUs run the tasks, ``workers`` is not used; this
                       project's packages are shipped to it as folders (``runtime_env``
                       ``py_modules``) so its workers run the driver's code; disconnects
                       afterwards
Ray already running    (``ray.is_initialized()``, e.g. inside :func:`ray_session`, as a sweep
                       holds one session over all its cells) used as it is, left running
=====================  ======================================================================

Before the first episode the backend checks that Ray's workers import the driver's code (a
hash of every source file of ``swarm_env``, ``baselines`` and ``agents``): a worker that would
import another checkout (the editable install's, say) is an error, not silently other results.
At most ``2 × CPUs`` tasks are in flight, so results stream back to the journal as they finish
and an interrupt leaves little running: a session the backend started stops those tasks as it
shuts down; in one it was given they finish and are dropped (cancelling them raced Ray's
replies and aborted the driver). The driver waits for results in short slices with SIGINT and
SIGTERM only noted, and shuts a session down with them noted too, so a signal takes effect as
itself (Ray turns one inside its wait into a bare KeyboardInterrupt) and after the teardown.
This module imports ``ray``; :mod:`baselines.evaluate` imports it only when the Ray backend is
asked for.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import signal
import sys
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import ray

from baselines.evaluate import Finished, Task, _run_one
from baselines.pool import INTERRUPTS, signals_postponed
from swarm_env.config import ConfigError

__all__ = ["PACKAGES", "RayBackend", "check_address", "cluster_runtime_env", "code_fingerprint",
           "ray_session"]

PACKAGES: tuple[str, ...] = ("swarm_env", "baselines", "agents")
"""The project's packages: what a Ray worker must import from the driver's checkout."""

# one thread per worker, locally and on a cluster (a worker runs one episode at a time)
_WORKER_THREADS = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
OBJECT_STORE_BYTES = 100 * 2**20  # episode results are small (inlined); leave the RAM to others
_TEMP_PREFIX = "rayev-"  # with the session folder Ray adds, well under the socket path limit
# Ray puts its sockets at TEMP/rayev-XXXXXXXX/session_<date>_<time>_<µs>_<pid>/sockets/
# plasma_store (~80 characters past TEMP) and Unix socket paths end at 107 bytes: a temp base
# longer than this falls back to /tmp.
_MAX_TEMP_BASE = 26


def project_root() -> Path:
    """The folder holding this checkout's packages (the parent of ``baselines``)."""
    return Path(__file__).resolve().parents[1]


def _package_folders() -> dict[str, Path]:
    """Each of :data:`PACKAGES` by name: the folder this process imports it from."""
    import importlib

    return {name: Path(importlib.import_module(name).__file__ or "").parent
            for name in PACKAGES}


def code_fingerprint() -> str:
    """A hash of every ``.py`` file of :data:`PACKAGES` in the importing process's checkout."""
    digest = hashlib.sha256()
    for name, package in _package_folders().items():
        for file in sorted(package.rglob("*.py")):
            digest.update(f"{name}/{file.relative_to(package).as_posix()}\0".encode())
            digest.update(file.read_bytes())
    return digest.hexdigest()


def _worker_code() -> tuple[str, str]:
    """(fingerprint, where ``baselines`` was imported from) as a Ray worker sees them."""
    import baselines

    return code_fingerprint(), str(Path(baselines.__file__).parent)


_WORKER_READY = False


def _episode(task: Task) -> Finished:
    """One episode in a Ray worker (the local pool's task function, after a one-time set-up)."""
    global _WORKER_READY
    if not _WORKER_READY:
        # a Ctrl-C is the driver's to handle: it cancels the tasks (as the pool workers do)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        _WORKER_READY = True
    return _run_one(task)


_AUTH_VARIABLES = ("RAY_AUTH_MODE", "RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH")


def _ephemeral_token() -> None:
    """Give a local Ray a token of this process's own when the user has none configured.

    Ray 2.60 turns token authentication on for a new local cluster and, without a token, writes
    one to ``~/.ray/auth_token``. Instead the token goes to this process's environment (which
    Ray's processes inherit), generated once per process: nothing is written to the home
    folder and authentication stays on. A user's own setting is left as it is.
    """
    if any(name in os.environ for name in _AUTH_VARIABLES):
        return
    if (Path.home() / ".ray" / "auth_token").exists():
        return  # the user's token: Ray uses it
    import secrets

    os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)


def _temp_base() -> str:
    base = tempfile.gettempdir()
    return base if len(base) <= _MAX_TEMP_BASE else "/tmp"


def _processes_using(folder: str) -> list[int]:
    """The pids whose command line names ``folder`` (the Ray processes of our session)."""
    pids = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            if folder.encode() in cmdline.read_bytes():
                pids.append(int(cmdline.parent.name))
        except OSError:
            continue
    return pids


def _stat_fields(stat: Path) -> list[str]:
    """The fields of a ``/proc/PID/stat`` after the command name (state, ppid, …): the name
    is in parentheses and may hold spaces, so the split starts after its last ")"."""
    return stat.read_text().rsplit(")", 1)[1].split()


def _ray_descendants(pid: int) -> list[int]:
    """The processes below ``pid`` whose command line is Ray's (``raylet``, ``gcs_server``,
    ``ray::…``: Ray renames its agents and workers, so their command lines no longer name the
    session folder): a local session's own, found while their parents live."""
    children: dict[int, list[int]] = {}
    names: dict[int, bytes] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            child = int(stat.parent.name)
            children.setdefault(int(_stat_fields(stat)[1]), []).append(child)
            names[child] = (stat.parent / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), ()):
            todo.append(child)
            if any(mark in names.get(child, b"") for mark in (b"ray::", b"raylet", b"gcs_server",
                                                              b"/ray/")):
                found.append(child)
    return found


def _alive(pid: int) -> bool:
    try:
        state = _stat_fields(Path(f"/proc/{pid}/stat"))[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def _remove_session_folder(folder: str, timeout: float = 10.0,
                           others: Sequence[int] = ()) -> None:
    """Remove a local Ray's temp folder once its processes are gone (Ray's workers outlive
    ``ray.shutdown()`` by a moment and would write their logs into a removed folder); those
    still running after ``timeout`` are killed, by pid (they are this session's own), and so
    are ``others`` (the session's processes found before the shutdown,
    :func:`_ray_descendants`), which an interrupted start can leave orphaned."""
    import time

    deadline = time.monotonic() + timeout
    while Path("/proc").is_dir() and (pids := _processes_using(folder)
                                      + [p for p in others if _alive(p)]):
        if time.monotonic() > deadline:
            for pid in pids:
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass
            time.sleep(0.2)
            break
        time.sleep(0.05)
    shutil.rmtree(folder, ignore_errors=True)


def check_address(address: str) -> str:
    """``address`` if it names a Ray cluster to join: ``"auto"``, ``host:port`` or
    ``ray://host:port`` (Ray Client) whose port answers (a TCP connection within 5 s); else
    ConfigError naming ``--address`` and the value. ``"local"`` and ``""`` are refused: Ray
    reads them as "start a local Ray", which would not be this module's (its temp folder,
    CPUs and token; leave the address out for that)."""
    import socket

    if not isinstance(address, str) or address in ("", "local"):
        raise ConfigError(f"--address {address!r}: leave --address out for a local Ray (Ray "
                          "would start one of its own, outside this command's temp folder)")
    if address == "auto":
        return address
    where = address.removeprefix("ray://")
    host, _, port = where.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536 or "/" in where:
        raise ConfigError(f"--address {address!r} must be 'auto', HOST:PORT or "
                          "ray://HOST:PORT (Ray Client)")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=5.0):
            pass
    except OSError as err:
        raise ConfigError(f"--address {address!r}: nothing answers there ({err}); is the "
                          "cluster's head running?") from None
    return address


def cluster_runtime_env() -> dict[str, Any]:
    """The ``runtime_env`` a joined cluster gets: this checkout's packages as folders (Ray
    uploads them; module objects cannot go through Ray Client, which pickles the options)
    and one thread per worker."""
    return {"env_vars": dict(_WORKER_THREADS),
            "py_modules": [str(folder) for folder in _package_folders().values()]}


CLIENT_JOIN_ATTEMPTS = 3
"""How often a ``ray://`` join is tried when the head's server for it died as it started."""

_CLIENT_SERVER_DIED = "Starting Ray client server failed"
"""What Ray Client's init says when the head's proxy saw the server it had just forked for this
connection exit at once (an empty log; seen on fresh machines, see ``ray_session``)."""


@contextmanager
def ray_session(workers: int, address: str | None = None, *,
                temp_root: str | Path | None = None) -> Iterator[int]:
    """A Ray session for the ``with`` block; yields the CPUs it offers.

    Started here (a local Ray of ``workers`` CPUs, or a connection to ``address``), it is shut
    down on leaving, and a local Ray's temp folder (made in ``temp_root``, default the system
    temp dir) removed; an already running session is only used.

    A ``ray://`` join is tried up to :data:`CLIENT_JOIN_ATTEMPTS` times while the head reports
    that the server its proxy forked for the connection died at start: on fresh machines that
    happened to the first connection to a new head, with nothing in the server's log, and the
    next connection (a new server) joined. Ray reports such a failure after ~40 s (its own
    waits for the dead server). Any other refusal is a ConfigError at once.
    """
    if ray.is_initialized():
        yield _cpus()
        return
    temp: str | None = None
    options: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.ERROR,
                               "log_to_driver": False}
    if address is None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1 for a local Ray, got {workers}")
        _ephemeral_token()
        root = _temp_base() if temp_root is None else str(temp_root)
        if len(root) > _MAX_TEMP_BASE:
            raise ValueError(f"temp_root {root!r} is longer than {_MAX_TEMP_BASE} characters: "
                             "Ray's socket paths in it would pass the 107-byte limit")
        temp = tempfile.mkdtemp(prefix=_TEMP_PREFIX, dir=root)
        # the workers import this checkout first (the driver's cwd alone is not enough when
        # the driver runs from elsewhere)
        path = os.pathsep.join(p for p in (str(project_root()), os.environ.get("PYTHONPATH"))
                               if p)
        # worker_niceness 0: Ray renices its workers by +15 by default, which starves the
        # episodes on a shared machine (the local pool's workers keep the driver's niceness)
        options.update(num_cpus=workers, object_store_memory=OBJECT_STORE_BYTES,
                       _temp_dir=temp, _system_config={"worker_niceness": 0},
                       runtime_env={"env_vars": {**_WORKER_THREADS, "PYTHONPATH": path}})
    else:
        options.update(address=check_address(address), runtime_env=cluster_runtime_env())
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        _init(options, address)
        yield _cpus()
    finally:
        # the teardown runs whole: a signal during it waits until it is done (else Ray's
        # processes and the folder were left behind), then takes effect
        with signals_postponed():
            ours = _ray_descendants(os.getpid()) if temp is not None else []
            if ray.is_initialized():
                with signal_handlers_kept():
                    ray.shutdown()
            _CHECKED.clear()  # a later session may reuse the job ids
            if temp is not None:
                _remove_session_folder(temp, others=ours)


def _init(options: dict[str, Any], address: str | None) -> None:
    """``ray.init(**options)`` for :func:`ray_session`: joining ``address``, a refusal is a
    ConfigError naming it, after up to :data:`CLIENT_JOIN_ATTEMPTS` tries while the head's
    new server died as it started (one stderr line per new try)."""
    for attempt in range(1, CLIENT_JOIN_ATTEMPTS + 1):
        try:
            with signal_handlers_kept():
                ray.init(**options)
            return
        except (ConnectionError, ValueError) as err:
            if address is None:
                raise
            if attempt == CLIENT_JOIN_ATTEMPTS or _CLIENT_SERVER_DIED not in str(err):
                raise ConfigError(f"--address {address!r}: Ray could not join it ({err})"
                                  ) from None
        # the head's proxy starts a new server for the next connection
        print(f"ray_backend: --address {address!r}: the head's server for this connection "
              f"died as it started; joining again ({attempt + 1} of {CLIENT_JOIN_ATTEMPTS})",
              file=sys.stderr)


@contextmanager
def signal_handlers_kept() -> Iterator[None]:
    """Run the block (``ray.init`` or ``ray.shutdown``), then put the SIGINT/SIGTERM handlers
    from before it back in force (in the main thread; elsewhere none can be set).

    ``ray.init`` replaces the driver's SIGTERM handler (with one that exits 15, below it a
    C-level one that dumps a stack and aborts), and ``ray.shutdown`` resets SIGTERM to the
    kernel's default below Python, which still reports its own handler: a SIGTERM after the
    session would kill the process silently. Registering the saved handlers again keeps the
    commands' interrupt behaviour (one line, exit 143, what was finished kept). A SIGTERM that
    Ray's handler turned into ``SystemExit(15)`` inside the block goes to the saved handler
    instead (the commands' handlers raise their interrupt; one that returns leaves the
    SystemExit as it was). Also used by ``agents.rllib``.
    """
    import threading

    main = threading.current_thread() is threading.main_thread()
    saved = {signum: signal.getsignal(signum) for signum in INTERRUPTS} if main else {}
    try:
        yield
    except SystemExit as stop:
        handler = saved.get(signal.SIGTERM)
        if stop.code == signal.SIGTERM and callable(handler):
            handler(signal.SIGTERM, None)
        raise
    finally:
        for signum, handler in saved.items():
            if handler is not None:
                signal.signal(signum, handler)


def _cpus() -> int:
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


_worker_code_remote = ray.remote(num_cpus=1, max_retries=0)(_worker_code)
_episode_remote = ray.remote(num_cpus=1, max_retries=0)(_episode)
_CHECKED: set[tuple[str, str]] = set()  # (cluster, job) whose workers were checked


def check_worker_code() -> None:
    """Raise RuntimeError unless Ray's workers import the driver's code (module docstring);
    once per Ray session."""
    context = ray.get_runtime_context()
    job = (str(context.gcs_address), context.get_job_id())  # job ids repeat across sessions
    if job in _CHECKED:
        return
    theirs, where = ray.get(_worker_code_remote.remote())
    ours = code_fingerprint()
    if theirs != ours:
        raise RuntimeError(
            f"Ray's workers import other code than this driver: baselines from {where} "
            f"(fingerprint {theirs[:12]}), the driver from {project_root() / 'baselines'} "
            f"({ours[:12]}); ship the code to the cluster (ray job submit --working-dir) or "
            "install the same checkout on every node")
    _CHECKED.add(job)


class RayBackend:
    """A :data:`baselines.evaluate.Backend` on Ray (module docstring); ``address`` None: local."""

    def __init__(self, address: str | None = None) -> None:
        self.address = None if address is None else check_address(address)

    def __repr__(self) -> str:
        return f"RayBackend(address={self.address!r})"

    def __call__(self, tasks: Sequence[Task], workers: int) -> Iterator[Finished]:
        if not tasks:
            return
        with ray_session(workers, self.address) as cpus:
            check_worker_code()
            todo = list(tasks)
            todo.reverse()  # pop() from the end takes them in the given order
            window = 2 * cpus
            pending: list[Any] = []
            while todo or pending:
                while todo and len(pending) < window:
                    pending.append(_episode_remote.remote(todo.pop()))
                # waited for in slices with the signals only noted: inside ray.wait Ray turns
                # a SIGTERM into a bare KeyboardInterrupt (reported as SIGINT); a noted one
                # takes effect between two slices
                with signals_postponed():
                    ready, pending = ray.wait(pending, num_returns=1, timeout=0.05)
                if ready:
                    yield ray.get(ready[0])
            # An interrupt or a failed episode leaves the tasks in flight (at most 2 × CPUs):
            # in a session this call started, the shutdown stops them; in one it was given,
            # they finish and their results are dropped. Cancelling them raced the replies in
            # flight, and Ray 2.60 then aborted the driver ("Tried to complete task that was
            # not pending"), on Ctrl-C in a sweep as in a session of one's own.
