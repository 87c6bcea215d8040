"""The Ray backend on a real local Ray (2 CPUs): the local backend's results, its code, resume.

One Ray session serves the in-process tests (a Ray start costs seconds); the interrupt tests
start their own through the command line, as a user does, and check it leaves nothing behind.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from baselines.evaluate import (  # noqa: E402
    BACKENDS,
    JOURNAL_NAME,
    EvalConfig,
    evaluate,
    get_backend,
    local_backend,
)
from baselines.ray_backend import (  # noqa: E402
    RayBackend,
    _worker_code_remote,
    check_worker_code,
    cluster_runtime_env,
    code_fingerprint,
    project_root,
    ray_session,
)
from baselines.sweep import Sweep, run_sweep  # noqa: E402
from swarm_env.config import ConfigError  # noqa: E402

ROOT = Path(__file__).parents[1]
CFG = EvalConfig(cases=("adapted_rpso_dvc", "adapted_rpso_rho2"), repeats=3, workers=2,
                 env={"dynamics": "ideal", "max_steps": 80})


@pytest.fixture(scope="module")
def local_ray():
    """A local Ray of 2 CPUs for this module's in-process tests; shut down after them."""
    root = Path(_short_temp())
    assert not ray.is_initialized()
    with ray_session(2, temp_root=root) as cpus:
        assert cpus == 2
        assert len(list(root.iterdir())) == 1  # its session folder, there
        yield
    assert not ray.is_initialized()
    assert list(root.iterdir()) == []  # removed, with everything Ray wrote into it
    root.rmdir()


def _short_temp() -> str:
    """A temp folder short enough for Ray's socket paths (pytest's tmp_path is not)."""
    return tempfile.mkdtemp(prefix="rayt-", dir="/tmp")


def _same(a: Path, b: Path) -> None:
    for name in ("episodes.csv", "fitness_curves.csv.gz"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    for s in (sa, sb):
        s.pop("wall_time_s")
    assert sa == sb


def test_ray_backend_equals_the_local_backend(tmp_path, local_ray):
    evaluate(CFG, tmp_path / "local", progress=False, plots=False, backend=local_backend)
    evaluate(CFG, tmp_path / "ray", progress=False, plots=False, backend=RayBackend())
    _same(tmp_path / "local", tmp_path / "ray")
    assert ray.is_initialized()  # a running session is used, not shut down


WAITING = """
import os, signal, threading, time
import ray
import baselines.ray_backend as rb
from baselines.evaluate import interrupt_signals, signum_of

def nap(task):
    time.sleep(task[1])
    return task

rb._episode_remote = ray.remote(num_cpus=1, max_retries=0)(nap)  # tasks the driver waits on
try:
    with interrupt_signals():
        results = rb.RayBackend()([("nap", 0, None), ("nap", 30, None), ("nap", 30, None)], 2)
        next(results)
        threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGTERM)).start()
        for _ in results:
            pass
    print("not interrupted")
except KeyboardInterrupt as err:
    print(type(err).__name__, signum_of(err))
"""


def test_a_sigterm_while_the_driver_waits_on_ray_stays_a_sigterm(tmp_path):
    """Inside ``ray.wait`` Ray turned the driver's SIGTERM into a bare KeyboardInterrupt, so a
    SIGTERM'd Ray run could exit 130 as if Ctrl-C had been pressed; the backend now waits in
    slices with the signal only noted, and it takes effect as itself. The local Ray's folder
    is gone afterwards."""
    temp = Path(_short_temp())
    done = subprocess.run([sys.executable, "-c", WAITING], cwd=ROOT,
                          env={**os.environ, "TMPDIR": str(temp)},
                          capture_output=True, text=True, timeout=120)
    assert done.stdout.strip().splitlines()[-1:] == ["_Signal 15"], (done.stdout, done.stderr)
    assert list(temp.iterdir()) == []
    temp.rmdir()


def test_the_teardown_finds_the_processes_ray_renamed(local_ray):
    """Ray renames its agents and workers (``ray::DashboardAgent``, ``ray::IDLE``), so their
    command lines no longer name the session folder and the teardown's search missed them (an
    interrupted start left two agents running under PID 1); the session's processes are now
    also found by descent from the driver, before the shutdown."""
    from baselines.ray_backend import _processes_using, _ray_descendants

    ray.get(_worker_code_remote.remote())  # a worker is up
    found = _ray_descendants(os.getpid())
    names = {p: (Path("/proc") / str(p) / "cmdline").read_bytes() for p in found}
    renamed = [p for p, name in names.items() if name.startswith(b"ray::")]
    assert renamed and any(b"raylet" in name for name in names.values()), names
    folder = str(Path(ray._private.worker._global_node.get_session_dir_path()).parent)
    assert set(renamed) - set(_processes_using(folder)), (renamed, folder)


TWO_SESSIONS = """
import os, tempfile
from baselines import ray_backend as rb
root = tempfile.mkdtemp(prefix="rays-", dir="/tmp")
for _ in range(2):
    with rb.ray_session(1, temp_root=root):
        before = set(rb._CHECKED)
        rb.check_worker_code()
        print(len(before), len(rb._CHECKED))
os.rmdir(root)
"""


def test_each_session_checks_its_workers_code():
    """Job ids restart in every session (the first is 01000000), so a second session in the
    same process skipped the worker-code check; the check is now per cluster and job, and a
    session this module started forgets its checks when it ends."""
    done = subprocess.run([sys.executable, "-c", TWO_SESSIONS], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.splitlines() == ["0 1", "0 1"], done.stdout


def test_ray_workers_import_the_drivers_checkout(local_ray):
    fingerprint, where = ray.get(_worker_code_remote.remote())
    assert Path(where) == project_root() / "baselines" == ROOT / "baselines"
    assert fingerprint == code_fingerprint()
    check_worker_code()  # and the backend's own check passes


def test_a_sweep_on_ray_equals_one_on_the_local_backend(tmp_path, local_ray):
    sweep = Sweep(grid={"alpha": (0.6, 0.9), "course_seed": (0, 3)},
                  fixed={"dynamics": "ideal", "max_steps": 60}, repeats=2, workers=2)
    a = run_sweep(sweep, tmp_path / "local", backend=local_backend, progress=False)
    b = run_sweep(sweep, tmp_path / "ray", backend=RayBackend(), progress=False)
    assert a == b
    assert (tmp_path / "local" / "sweep.csv").read_bytes() == (
        tmp_path / "ray" / "sweep.csv").read_bytes()
    assert len({r["median_fitness"] for r in a}) == 4  # the cells differ: no stale worker cache


def test_a_local_pool_beside_a_ray_session_does_not_fork(local_ray):
    """A forked worker of a process running Ray can block for good in gRPC's at-fork handler
    (a local sweep hung so beside the Ray one above): while a session runs, the local pool's
    workers come from a fork server, and they still run the tasks."""
    from baselines.pool import results_of, start_method, worker_pool

    assert ray.is_initialized() and start_method() == "forkserver"
    with worker_pool(2) as pool:
        assert pool._ctx.get_start_method() == "forkserver"
        assert sorted(results_of(pool.imap_unordered(abs, [-1, -2, -3], chunksize=1))) == [
            1, 2, 3]


def test_backend_names_and_addresses():
    assert set(BACKENDS) == {"local", "ray", "batched"}
    assert get_backend("local") is local_backend
    with socket.create_server(("127.0.0.1", 0)) as server:  # a port that answers
        port = server.getsockname()[1]
        for address in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}", "auto"):
            assert get_backend("ray", address).address == address
    # Ray reads "local" and "" as "start a local Ray", outside this module's temp folder
    for address in ("local", ""):
        with pytest.raises(ConfigError, match=rf"--address '{address}': leave --address out "
                           "for a local Ray"):
            get_backend("ray", address)
    for address in ("bogus::x", "host", "ray://host", "h:0", "h:70000", "h:1/x"):
        with pytest.raises(ConfigError, match=re.escape(
                f"--address {address!r} must be 'auto', HOST:PORT or ray://HOST:PORT")):
            get_backend("ray", address)
    # a port nothing listens on: refused at once (Ray waited there for good, printing nothing)
    with pytest.raises(ConfigError, match=rf"--address '127.0.0.1:{port}': nothing answers "
                       r"there \(.*\); is the cluster's head running\?"):
        get_backend("ray", f"127.0.0.1:{port}")


def test_a_joined_cluster_gets_the_packages_as_folders():
    """Ray Client pickles ray.init's options, and module objects do not pickle: the documented
    ``--address ray://HEAD:10001`` failed ("cannot pickle 'module' object")."""
    import pickle

    env = cluster_runtime_env()
    pickle.dumps(env)
    assert env["py_modules"] == [str(ROOT / name) for name in ("swarm_env", "baselines",
                                                              "agents")]
    assert env["env_vars"] == {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    with pytest.raises(ConfigError, match="unknown backend 'dask'"):
        get_backend("dask")
    with pytest.raises(ConfigError, match="--address 'x:1' needs --backend ray"):
        get_backend("local", "x:1")


def _free_port() -> int:
    with socket.create_server(("127.0.0.1", 0)) as server:
        return server.getsockname()[1]


def _client_server_logs(head: Path) -> str:
    """The ends of the head's Ray Client logs (its proxy's and each server's), for a failure."""
    return "\n".join(f"== {log.name}\n{log.read_text(errors='replace')[-1500:]}"
                     for log in sorted(head.glob("session_*/logs/ray_client_server*.err")))


def test_a_client_join_is_tried_again_while_the_heads_server_dies_at_start(monkeypatch, capsys):
    """The first ``ray://`` join to a fresh head failed on fresh machines (CI, and 2 of 3
    fresh venvs here): Ray's proxy saw the server it forked for the connection exit at once.
    That refusal is tried CLIENT_JOIN_ATTEMPTS times in all; any other refusal only once."""
    import baselines.ray_backend as backend

    died = ("Initialization failure from server:\nRuntimeError: Starting Ray client server "
            "failed. See ray_client_server_23000.err for detailed logs.")
    calls: list[dict] = []

    def refuse(message: str) -> Callable[..., None]:
        def init(**options: object) -> None:
            calls.append(options)
            raise ConnectionError(message)
        return init

    with socket.create_server(("127.0.0.1", 0)) as head:  # check_address needs an answer
        address = f"ray://127.0.0.1:{head.getsockname()[1]}"
        monkeypatch.setattr(backend.ray, "is_initialized", lambda: False)
        for message, tries in ((died, backend.CLIENT_JOIN_ATTEMPTS), ("auth refused", 1)):
            calls.clear()
            monkeypatch.setattr(backend.ray, "init", refuse(message))
            with pytest.raises(ConfigError, match=re.escape(
                    f"--address {address!r}: Ray could not join it ({message})")):
                with ray_session(2, address):
                    pass
            assert len(calls) == tries
            assert all(c["address"] == address for c in calls)
            said = capsys.readouterr().err.splitlines()
            assert said == [f"ray_backend: --address {address!r}: the head's server for this "
                            f"connection died as it started; joining again ({k} of 3)"
                            for k in range(2, tries + 1)]
    assert backend.CLIENT_JOIN_ATTEMPTS == 3


def test_ray_client_joins_a_cluster_and_equals_the_local_backend(tmp_path):
    """``--address ray://HEAD:PORT`` through Ray Client (a head started by ``ray start`` with
    a client server): it failed at ray.init ("cannot pickle 'module' object") while the
    packages went as module objects; the results are the local backend's."""
    reference = tmp_path / "local"
    options = ["--cases", "adapted_rpso_dvc", "--repeats", "3", "--max-steps", "60",
               "--dynamics", "ideal", "--no-plots", "--quiet", "--workers", "1"]
    done = subprocess.run([sys.executable, "-m", "baselines.evaluate", "--out", str(reference),
                           *options], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    temp, home = Path(_short_temp()), tmp_path / "home"
    home.mkdir()
    # the head's own token is not the point here: authentication off on both sides
    env = {**os.environ, "HOME": str(home), "TMPDIR": str(temp), "RAY_AUTH_MODE": "disabled",
           "RAY_USAGE_STATS_ENABLED": "0"}
    port, client = _free_port(), _free_port()
    ray_cli = str(Path(sys.executable).with_name("ray"))
    head = subprocess.Popen([ray_cli, "start", "--head", "--num-cpus", "2", "--port", str(port),
                             "--ray-client-server-port", str(client), "--temp-dir",
                             str(temp / "head"), "--include-dashboard", "false", "--block"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:  # until the client server listens
            try:
                socket.create_connection(("127.0.0.1", client), timeout=1).close()
                break
            except OSError:
                time.sleep(0.5)
        out = tmp_path / "client"
        done = subprocess.run([sys.executable, "-m", "baselines.evaluate", "--out", str(out),
                               *options, "--backend", "ray", "--address",
                               f"ray://127.0.0.1:{client}"], cwd=ROOT, env=env,
                              capture_output=True, text=True, timeout=180)
        assert done.returncode == 0, (done.stderr[-3000:], _client_server_logs(temp / "head"))
        _same(out, reference)
    finally:
        head.send_signal(signal.SIGTERM)  # ray start --block stops the head's processes
        try:
            head.wait(timeout=60)
        except subprocess.TimeoutExpired:
            head.kill()
            head.wait()
        shutil.rmtree(temp, ignore_errors=True)


def test_the_local_path_never_imports_ray():
    code = ("import sys; from baselines.evaluate import main; "
            "main(['--out', sys.argv[1], '--cases', 'pso', '--repeats', '1', '--max-steps', "
            "'5', '--workers', '1', '--no-plots', '--quiet']); "
            "print('ray' in sys.modules)")
    with tempfile.TemporaryDirectory() as out:
        done = subprocess.run([sys.executable, "-c", code, out], cwd=ROOT, capture_output=True,
                              text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "False"


OPTIONS = ["--cases", "adapted_rpso_dvc,adapted_rpso_rho2", "--repeats", "40", "--max-steps",
           "300", "--dynamics", "ideal", "--no-plots", "--quiet", "--workers", "2"]
MESSAGE = re.compile(r"^interrupted( \(SIGTERM\))?: kept (\d+) of 80 episodes in (\S+); "
                     r"finish with --resume$")


def _command(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "baselines.evaluate", "--out", str(out), *OPTIONS, *extra]


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_an_interrupted_ray_run_resumes_to_the_local_backends_outputs(tmp_path, signum):
    """SIGINT/SIGTERM on a Ray run: one line, 130/143, the journal kept; --resume on Ray gives
    the local backend's outputs; the local Ray leaves nothing in the temp dir or the home."""
    reference = tmp_path / "local"
    done = subprocess.run(_command(reference), cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    temp, home = Path(_short_temp()), tmp_path / "home"
    home.mkdir()
    env = {**os.environ, "TMPDIR": str(temp), "HOME": str(home)}
    for name in ("RAY_AUTH_MODE", "RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH"):
        env.pop(name, None)  # a fresh user: Ray would write ~/.ray/auth_token
    out = tmp_path / "ray"
    journal = out / JOURNAL_NAME
    proc = subprocess.Popen(_command(out, "--backend", "ray"), cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while (not journal.exists() or journal.read_bytes().count(b'"kind":"episode"') < 2) \
                and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert proc.poll() is None, "the run ended before the signal"
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + signum, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    match = MESSAGE.match(lines[0])
    assert match, lines[0]
    kept = int(match.group(2))
    assert 2 <= kept < 80 and Path(match.group(3)) == journal
    assert journal.read_bytes().count(b'"kind":"episode"') == kept
    assert not (out / "summary.json").exists()
    assert list(temp.iterdir()) == []  # the local Ray's folder removed, interrupted or not

    done = subprocess.run(_command(out, "--backend", "ray", "--resume"), cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"resume: {kept} of 80 episodes done" in done.stderr
    assert not journal.exists()
    _same(out, reference)
    assert list(temp.iterdir()) == []
    assert list(home.iterdir()) == []  # no ~/.ray, no token written
    temp.rmdir()


HEAD = """
import logging, shutil, sys, tempfile
import ray
temp = tempfile.mkdtemp(prefix="rayh-", dir="/tmp")
ray.init(num_cpus=2, include_dashboard=False, _temp_dir=temp, logging_level=logging.ERROR,
         object_store_memory=100 * 2**20)
print(ray.get_runtime_context().gcs_address, flush=True)
sys.stdin.read()  # until the test closes it
ray.shutdown()
shutil.rmtree(temp, ignore_errors=True)
"""


@pytest.mark.slow
def test_address_joins_a_running_ray_and_equals_the_local_backend(tmp_path):
    """``--address``: a second Ray (a stand-in cluster head in another process, token auth
    off for both ends) runs the episodes; the code is shipped to it; the outputs equal the
    local backend's."""
    options = ["--cases", "adapted_rpso_dvc,pso", "--repeats", "3", "--max-steps", "60",
               "--dynamics", "ideal", "--no-plots", "--quiet", "--workers", "2"]
    env = {**os.environ, "RAY_AUTH_MODE": "disabled"}
    head = subprocess.Popen([sys.executable, "-c", HEAD], cwd=tmp_path, env=env,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        address = head.stdout.readline().strip()
        assert address, "the head did not start"
        for name, extra in (("local", []), ("ray", ["--backend", "ray", "--address", address])):
            done = subprocess.run([sys.executable, "-m", "baselines.evaluate", "--out",
                                   str(tmp_path / name), *options, *extra], cwd=ROOT, env=env,
                                  capture_output=True, text=True, timeout=300)
            assert done.returncode == 0, done.stderr
    finally:
        head.stdin.close()
        head.wait(timeout=60)
    _same(tmp_path / "local", tmp_path / "ray")


SIGNALS_KEPT = """
import os, signal, sys, tempfile, time
from baselines.ray_backend import ray_session
caught = []
signal.signal(signal.SIGTERM, lambda signum, frame: caught.append(signum))
root = tempfile.mkdtemp(prefix="rays-", dir="/tmp")
with ray_session(1, temp_root=root):
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(0.2)
os.rmdir(root)
os.kill(os.getpid(), signal.SIGTERM)  # after ray.shutdown
time.sleep(0.2)
print(len(caught))
"""


def test_the_drivers_sigterm_handler_holds_during_and_after_a_ray_session():
    """ray.init replaces the driver's SIGTERM handler and ray.shutdown resets SIGTERM to the
    kernel's default below Python: the session puts the driver's handler back both times (a
    SIGTERM after the session used to kill the process silently)."""
    done = subprocess.run([sys.executable, "-c", SIGNALS_KEPT], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, (done.returncode, done.stderr[-2000:])
    assert done.stdout.split() == ["2"]


SIGTERM_IN_INIT = """
import os, signal, sys, tempfile, threading, time
from baselines.ray_backend import _processes_using, ray_session
class Stop(Exception):
    pass
def ours(signum, frame):
    raise Stop(signum)
signal.signal(signal.SIGTERM, ours)
def send_once_ray_took_sigterm():  # inside ray.init: its handler is in force
    while signal.getsignal(signal.SIGTERM) is ours:
        time.sleep(0.001)
    os.kill(os.getpid(), signal.SIGTERM)
threading.Thread(target=send_once_ray_took_sigterm, daemon=True).start()
root = tempfile.mkdtemp(prefix="rays-", dir="/tmp")
try:
    with ray_session(1, temp_root=root):
        print("entered")
except Stop as stop:
    print("stopped", stop.args[0], signal.getsignal(signal.SIGTERM) is ours)
print(sorted(os.listdir(root)), _processes_using(root))
os.rmdir(root)
"""


def _marked() -> tuple[dict[str, str], Callable[[], list[str]]]:
    """``(env, survivors)``: an environment with a fresh marker, and the command lines of the
    processes still carrying it (Ray's processes inherit the driver's environment, also the
    agents and workers Ray renames, whose command lines no longer name the session)."""
    import uuid

    mark = f"SWARM_RAY_TEST_MARK={uuid.uuid4().hex}".encode()

    def survivors() -> list[str]:
        time.sleep(1.0)  # what the session left has had time to exit
        found = []
        for environ in Path("/proc").glob("[0-9]*/environ"):
            try:
                if mark in environ.read_bytes():
                    found.append((environ.parent / "cmdline").read_bytes().decode(
                        errors="replace").replace("\0", " ")[:60])
            except OSError:
                continue
        return found

    name, value = mark.decode().split("=")
    return {**os.environ, name: value}, survivors


SIGNAL_IN_TEARDOWN = """
import os, signal, sys, tempfile, threading, time
import ray
from baselines import ray_backend as rb
from baselines.evaluate import interrupt_signals
shutdown = ray.shutdown
def slow_shutdown(*args, **kwargs):  # the signal lands inside the teardown
    threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGINT)).start()
    time.sleep(0.2)
    shutdown(*args, **kwargs)
ray.shutdown = slow_shutdown
root = tempfile.mkdtemp(prefix="rays-", dir="/tmp")
try:
    with interrupt_signals():
        with rb.ray_session(2, temp_root=root):
            ray.get(ray.remote(lambda: 1).remote())
    print("not interrupted")
except KeyboardInterrupt as err:
    print("interrupted", type(err).__name__)
print(sorted(os.listdir(root)), rb._processes_using(root))
os.rmdir(root)
"""


def test_a_signal_during_the_teardown_waits_for_it():
    """A Ctrl-C while the session shut down left Ray's processes running and its folder
    behind; now the teardown runs whole and the interrupt takes effect after it."""
    env, survivors = _marked()
    done = subprocess.run([sys.executable, "-c", SIGNAL_IN_TEARDOWN], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, (done.returncode, done.stderr[-2000:])
    assert done.stdout.splitlines() == ["interrupted _Signal", "[] []"], done.stdout
    assert survivors() == []


def test_a_sigterm_inside_ray_init_reaches_the_drivers_handler():
    """ray.init's own SIGTERM handler turns a SIGTERM during the init into SystemExit(15): the
    session hands it to the driver's handler instead (the commands' interrupt line and exit
    143), and leaves no Ray process or session folder behind."""
    env, survivors = _marked()
    done = subprocess.run([sys.executable, "-c", SIGTERM_IN_INIT], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, (done.returncode, done.stderr[-2000:])
    assert survivors() == []
    assert done.stdout.splitlines() == ["stopped 15 True", "[] []"], done.stdout
