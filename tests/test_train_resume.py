"""agents.train: a real SIGINT/SIGTERM saves the run, and ``--resume`` continues it.

Real SB3 runs in real subprocesses (signals sent by PID once the first checkpoint exists) and a
few tiny in-process runs; no mocks.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("supersuit")

from agents.policy import load_model_case  # noqa: E402
from agents.train import ResumeError, TrainingInterrupted, resume_command, train  # noqa: E402
from swarm_env.policy import rollout  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
# The run of the issue: PPO, 1 copy of the default 6 robots (6 slots), rollouts of 32 × 6.
PPO_ARGS = ["--algo", "ppo", "--timesteps", "200000", "--n-envs", "1", "--n-steps", "32",
            "--batch-size", "64", "--max-steps", "50", "--no-progress-bar", "--verbose", "0",
            "--checkpoint-every", "500"]
PPO_ROLLOUT = 32 * 6
FIRST_CHECKPOINT = (500 // 6) * 6  # SB3 saves every 500 // slots vector steps: 498
SAC_ARGS = ["--algo", "sac", "--n-envs", "1", "--n-robots", "2", "--max-steps", "50",
            "--learning-starts", "50", "--batch-size", "32", "--buffer-size", "5000",
            "--net-arch", "16", "16", "--no-progress-bar", "--verbose", "0",
            "--checkpoint-every", "100"]
SMALL_ENV = {"n_robots": 2, "max_steps": 50}
TINY_PPO = {"n_steps": 16, "batch_size": 32, "n_epochs": 1, "net_arch": [16, 16]}
TINY_ROLLOUT = 16 * 2  # TINY_PPO's n_steps on SMALL_ENV's 2 robot slots


def _cli(args: list[str], timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "agents.train", *args], cwd=ROOT, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


def _first_checkpoint(folder: Path, proc: subprocess.Popen, timeout: float = 90) -> Path:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = sorted(folder.glob("checkpoints/*_steps.zip"))
        if found:
            return found[0]
        if proc.poll() is not None:
            pytest.fail(f"training ended before a checkpoint: {proc.communicate()[1][-2000:]}")
        time.sleep(0.1)
    proc.kill()
    pytest.fail("no checkpoint appeared")


def _interrupt(args: list[str], out: Path, signum: int) -> dict:
    """Start the CLI, send ``signum`` to its PID after the first checkpoint, wait for the exit."""
    proc = subprocess.Popen([sys.executable, "-m", "agents.train", *args, "--out", str(out)],
                            cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        checkpoint = _first_checkpoint(out, proc)
        sent = time.monotonic()
        proc.send_signal(signum)
        stdout, stderr = proc.communicate(timeout=30)
        return {"code": proc.returncode, "stderr": stderr, "stdout": stdout,
                "seconds": time.monotonic() - sent, "checkpoint": checkpoint}
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _config(folder: Path) -> dict:
    return json.loads((folder / "config.json").read_text())


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """The issue's PPO run, sent a real SIGINT once its first checkpoint exists."""
    out = tmp_path_factory.mktemp("interrupted") / "run"
    return out, _interrupt(PPO_ARGS, out, signal.SIGINT)


def test_sigint_saves_model_statistics_and_config_and_exits_130(interrupted):
    out, run = interrupted
    assert run["code"] == 130, run["stderr"]
    assert run["seconds"] < 10
    lines = run["stderr"].strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in run["stderr"], run["stderr"]
    assert "SIGINT" in lines[0] and str(out / "model.zip") in lines[0]
    assert str(out / "vecnormalize.pkl") in lines[0] and "--resume" in lines[0]
    assert (out / "model.zip").is_file() and (out / "vecnormalize.pkl").is_file()
    assert not list(out.rglob(".*.tmp"))  # no half-written file left
    cfg = _config(out)
    assert cfg["status"] == "interrupted" and cfg["wall_time_s"] > 0
    # saved as of the start of the rollout in progress at the signal, which came after the
    # first checkpoint (498, inside the rollout of 384…576)
    assert cfg["timesteps_done"] % PPO_ROLLOUT == 0
    assert cfg["timesteps_done"] >= FIRST_CHECKPOINT // PPO_ROLLOUT * PPO_ROLLOUT
    assert cfg["saved"] == ["model.zip", "vecnormalize.pkl"] and cfg["replay_buffer"] is None
    assert _config(out / "checkpoints")["status"] == "interrupted"
    from stable_baselines3 import PPO

    assert PPO.load(out / "model.zip", device="cpu").num_timesteps == cfg["timesteps_done"]
    # the saved model evaluates as a case: its statistics are applied, an episode runs
    env, policy = load_model_case(out / "model.zip", {"max_steps": 10})
    assert policy.normalizer is not None and policy.name == "ppo"
    episode = rollout(env, policy, seed=0)
    assert episode.steps >= 1 and len(episode.fitness) == 11
    assert np.isfinite(episode.final_fitness)


def test_resume_from_a_checkpoint_continues_its_count(interrupted, tmp_path: Path):
    source, run = interrupted
    out = tmp_path / "run"
    shutil.copytree(source, out)
    checkpoint = out / "checkpoints" / run["checkpoint"].name
    steps = int(checkpoint.stem.split("_")[1])
    assert steps == FIRST_CHECKPOINT
    args = [a if a != "200000" else "1000" for a in PPO_ARGS]
    proc = _cli([*args, "--out", str(out), "--resume", str(checkpoint)])
    assert proc.returncode == 0, proc.stderr[-3000:]
    cfg = _config(out)
    # whole rollouts from the checkpoint's count, not from 0 (that would give 1152)
    expected = steps + math.ceil((1000 - steps) / PPO_ROLLOUT) * PPO_ROLLOUT
    assert cfg["status"] == "done" and cfg["timesteps_done"] == expected == 1074
    assert cfg["timesteps_this_run"] == expected - steps
    assert cfg["resumed_from"]["path"] == str(checkpoint)
    assert cfg["resumed_from"]["timesteps"] == steps
    assert cfg["resumed_from"]["status"] == "interrupted"
    assert cfg["resumed_from"]["vecnormalize"].endswith(f"ppo_vecnormalize_{steps}_steps.pkl")
    from stable_baselines3 import PPO

    assert PPO.load(out / "model.zip", device="cpu").num_timesteps == expected
    # the checkpoints keep the uninterrupted run's schedule (every 498 timesteps), each with
    # its statistics
    written = sorted(int(p.stem.split("_")[1]) for p in out.glob("checkpoints/ppo_*_steps.zip"))
    assert 996 in written and all(n % FIRST_CHECKPOINT == 0 for n in written)
    assert all((out / "checkpoints" / f"ppo_vecnormalize_{n}_steps.pkl").is_file()
               for n in written)
    assert _config(out / "checkpoints")["resumed_from"]["timesteps"] == steps


def test_resume_without_a_path_takes_the_interrupted_model(interrupted, tmp_path: Path):
    source, _ = interrupted
    out = tmp_path / "run"
    shutil.copytree(source, out)
    done = _config(out)["timesteps_done"]
    result = train("ppo", done + 1, 0, 1, "pso", out, {"max_steps": 50},
                   hyperparameters={"n_steps": 32, "batch_size": 64}, checkpoint_every=500,
                   progress_bar=False, verbose=0, resume=True)
    assert result.config["resumed_from"]["path"] == str(out / "model.zip")
    assert result.config["resumed_from"]["timesteps"] == done
    assert result.model.num_timesteps == done + PPO_ROLLOUT  # one more rollout
    assert result.config["status"] == "done"


def test_sigterm_saves_the_replay_buffer_exits_143_and_resumes_with_it(tmp_path: Path):
    out = tmp_path / "sac"
    run = _interrupt([*SAC_ARGS, "--timesteps", "100000"], out, signal.SIGTERM)
    assert run["code"] == 143, run["stderr"]
    lines = run["stderr"].strip().splitlines()
    assert len(lines) == 1 and "SIGTERM" in lines[0] and "Traceback" not in run["stderr"]
    cfg = _config(out)
    done = cfg["timesteps_done"]
    assert cfg["status"] == "interrupted"
    assert cfg["saved"] == ["model.zip", "vecnormalize.pkl", "replay_buffer.pkl"]
    assert cfg["replay_buffer"] == {"file": "replay_buffer.pkl", "timesteps": done}

    result = train("sac", done + 40, 0, 1, "pso", out, dict(SMALL_ENV),
                   hyperparameters={"learning_starts": 50, "batch_size": 32,
                                    "buffer_size": 5000, "net_arch": [16, 16]},
                   checkpoint_every=100, progress_bar=False, verbose=0, resume=out)
    assert result.config["resumed_from"]["replay_buffer"] == str(out / "replay_buffer.pkl")
    assert result.model.num_timesteps == done + 40
    buffer = result.model.replay_buffer  # the old transitions plus the new ones, 2 slots a step
    assert not buffer.full and buffer.pos * 2 == done + 40
    assert not (out / "replay_buffer.pkl").exists()  # a finished run drops it
    assert result.config["replay_buffer"] is None


def test_train_saves_then_raises_training_interrupted(tmp_path: Path):
    out = tmp_path / "api"
    stop = threading.Event()

    def interrupt_after_first_checkpoint() -> None:  # a real SIGINT to this process
        while not stop.is_set():
            if list(out.glob("checkpoints/*_steps.zip")):
                os.kill(os.getpid(), signal.SIGINT)
                return
            time.sleep(0.05)

    thread = threading.Thread(target=interrupt_after_first_checkpoint, daemon=True)
    thread.start()
    try:
        with pytest.raises(TrainingInterrupted) as caught:
            train("ppo", 1_000_000, 0, 1, "pso", out, dict(SMALL_ENV), hyperparameters=TINY_PPO,
                  checkpoint_every=64, progress_bar=False, verbose=0)
    finally:
        stop.set()
        thread.join()
    result = caught.value.result
    assert isinstance(caught.value, KeyboardInterrupt)
    assert result.config["status"] == "interrupted" == _config(out)["status"]
    assert result.saved == [out / "model.zip", out / "vecnormalize.pkl"]
    # the signal came after the checkpoint at 64, written in the second rollout (32…64): saved
    # as of that rollout's start or a later one's
    assert result.model.num_timesteps == result.config["timesteps_done"] >= TINY_ROLLOUT
    assert result.config["timesteps_done"] % TINY_ROLLOUT == 0
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_one_resume_point_gives_one_run_but_not_the_uninterrupted_one(tmp_path: Path):
    kwargs = {"hyperparameters": TINY_PPO, "progress_bar": False, "verbose": 0,
              "checkpoint_every": 64}
    full = train("ppo", 192, 0, 1, "pso", tmp_path / "full", dict(SMALL_ENV), **kwargs)
    runs = []
    for name in ("a", "b"):
        shutil.copytree(tmp_path / "full", tmp_path / name)
        point = tmp_path / name / "checkpoints" / "ppo_64_steps.zip"
        runs.append(train("ppo", 192, 0, 1, "pso", tmp_path / name, dict(SMALL_ENV),
                          resume=point, **kwargs))
    params = [[p.detach().numpy() for p in r.model.policy.parameters()] for r in (full, *runs)]
    assert all(np.array_equal(x, y) for x, y in zip(params[1], params[2], strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(params[0], params[1], strict=True))
    # the checkpoint was written while its rollout was collected: that rollout is lost
    assert runs[0].model.num_timesteps == full.model.num_timesteps == 192
    assert (full.model._n_updates, runs[0].model._n_updates) == (6, 5)


def test_resume_errors_name_what_is_wrong(interrupted, tmp_path: Path):
    empty = tmp_path / "empty"
    empty.mkdir()
    proc = _cli([*PPO_ARGS, "--out", str(empty), "--resume"])
    assert proc.returncode == 2 and "nothing to resume" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
    source, _ = interrupted
    out = tmp_path / "run"
    shutil.copytree(source, out)
    args = [a if a != "50" else "60" for a in PPO_ARGS]  # --max-steps 60 instead of 50
    proc = _cli([*args, "--out", str(out), "--resume"])
    assert proc.returncode == 2, proc.stderr
    assert "env.episode.max_steps" in proc.stderr and "60" in proc.stderr
    assert _config(out)["status"] == "interrupted"  # nothing was touched
    with pytest.raises(ResumeError, match="hyperparameters.n_steps"):
        train("ppo", 10_000, 0, 1, "pso", out, {"max_steps": 50},
              hyperparameters={"n_steps": 64, "batch_size": 64}, resume=True)
    with pytest.raises(ResumeError, match="already at .*a run interrupted after collecting "
                                          "them: its last update may be cut short; run again "
                                          "without --resume"):
        train("ppo", 10, 0, 1, "pso", out, {"max_steps": 50},
              hyperparameters={"n_steps": 32, "batch_size": 64}, resume=True)


def test_the_resume_command_is_the_original_one_with_resume():
    assert resume_command(["--out", "a b", "--resume", "x.zip", "--seed", "1"]) == \
        "python -m agents.train --out 'a b' --seed 1 --resume"
    assert resume_command(["--resume", "--out", "o"]) == "python -m agents.train --out o --resume"
    assert resume_command(["--resume=x", "--out", "o"]).endswith("--out o --resume")


def test_an_interrupt_between_sb3s_step_count_and_its_store_saves_a_consistent_run(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """SB3's off-policy loop counts a step before storing it: an interrupt landing exactly
    there (injected at the 60th store, after training began) must not save a model one step
    ahead of its replay buffer."""
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    store = OffPolicyAlgorithm._store_transition
    calls = [0]

    def interrupted_store(self, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202
        calls[0] += 1
        if calls[0] == 60:
            raise KeyboardInterrupt  # counted in num_timesteps, not stored
        return store(self, *args, **kwargs)

    out = tmp_path / "sac"
    hp = {"learning_starts": 50, "batch_size": 32, "buffer_size": 5000, "net_arch": [16, 16]}
    with monkeypatch.context() as m:
        m.setattr(OffPolicyAlgorithm, "_store_transition", interrupted_store)
        with pytest.raises(TrainingInterrupted) as caught:
            train("sac", 1000, 0, 1, "pso", out, dict(SMALL_ENV), hyperparameters=hp,
                  progress_bar=False, verbose=0)
    done = caught.value.result.config["timesteps_done"]
    assert done == 59 * 2  # 59 stored steps of 2 robot slots
    assert _config(out)["replay_buffer"] == {"file": "replay_buffer.pkl", "timesteps": done}
    result = train("sac", done + 40, 0, 1, "pso", out, dict(SMALL_ENV), hyperparameters=hp,
                   progress_bar=False, verbose=0, resume=out)
    assert result.model.num_timesteps == done + 40
    assert result.model.replay_buffer.pos * 2 == done + 40


def _interrupted_ppo(out: Path, monkeypatch: pytest.MonkeyPatch, target: str, at: int) -> dict:
    """A tiny PPO run of 3 rollouts, a KeyboardInterrupt raised at the ``at``-th call of
    ``OnPolicyAlgorithm.<target>`` (the run's saved config)."""
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
    from stable_baselines3.ppo import PPO

    owner = PPO if target == "train" else OnPolicyAlgorithm
    original = getattr(owner, target)
    calls = [0]

    def interrupted(self, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202
        calls[0] += 1
        if calls[0] == at:
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    with monkeypatch.context() as m:
        m.setattr(owner, target, interrupted)
        with pytest.raises(TrainingInterrupted) as caught:
            train("ppo", 3 * TINY_ROLLOUT, 0, 1, "pso", out, dict(SMALL_ENV),
                  hyperparameters=TINY_PPO, progress_bar=False, verbose=0)
    return caught.value.result.config


@pytest.mark.parametrize(("target", "at", "saved_at"), [
    ("train", 3, 2 * TINY_ROLLOUT),  # in the last rollout's update: the run was at the total
    ("_update_info_buffer", 2 * 16 + 8, 2 * TINY_ROLLOUT),  # 8 steps into the third rollout
])
def test_an_interrupted_ppo_run_is_saved_at_its_rollouts_start_and_resumes_every_update(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, target: str, at: int, saved_at: int):
    """PPO's rollout buffer is not saved: an interrupt during a rollout or its update saves the
    run as of that rollout's start, and --resume collects it again, so the resumed run makes
    the uninterrupted run's updates, to the same total."""
    full = train("ppo", 3 * TINY_ROLLOUT, 0, 1, "pso", tmp_path / "full", dict(SMALL_ENV),
                 hyperparameters=TINY_PPO, progress_bar=False, verbose=0)
    out = tmp_path / "cut"
    cfg = _interrupted_ppo(out, monkeypatch, target, at)
    assert cfg["status"] == "interrupted" and cfg["timesteps_done"] == saved_at
    from stable_baselines3 import PPO

    assert PPO.load(out / "model.zip", device="cpu").num_timesteps == saved_at
    resumed = train("ppo", 3 * TINY_ROLLOUT, 0, 1, "pso", out, dict(SMALL_ENV),
                    hyperparameters=TINY_PPO, progress_bar=False, verbose=0, resume=True)
    assert resumed.config["resumed_from"]["timesteps"] == saved_at
    assert resumed.model.num_timesteps == full.model.num_timesteps == 3 * TINY_ROLLOUT
    assert resumed.model._n_updates == full.model._n_updates == 3


def test_a_run_interrupted_in_its_first_rollout_resumes_as_the_uninterrupted_run(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """Saved at 0 timesteps (8 steps into the first rollout) nothing was trained: --resume
    starts it afresh, so the run ends with the uninterrupted run's weights bit for bit (a
    resumed run would reseed from SeedSequence([seed, 0]) and differ)."""
    import torch

    full = train("ppo", 2 * TINY_ROLLOUT, 0, 1, "pso", tmp_path / "full", dict(SMALL_ENV),
                 hyperparameters=TINY_PPO, progress_bar=False, verbose=0)
    out = tmp_path / "cut"
    cfg = _interrupted_ppo(out, monkeypatch, "_update_info_buffer", 8)
    assert cfg["status"] == "interrupted" and cfg["timesteps_done"] == 0
    resumed = train("ppo", 2 * TINY_ROLLOUT, 0, 1, "pso", out, dict(SMALL_ENV),
                    hyperparameters=TINY_PPO, progress_bar=False, verbose=0, resume=True)
    assert "resumed_from" not in resumed.config
    assert resumed.model.num_timesteps == full.model.num_timesteps == 2 * TINY_ROLLOUT
    a, b = full.model.policy.state_dict(), resumed.model.policy.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_an_interrupt_between_a_ppo_updates_epochs_collects_its_rollout_again(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """SB3's PPO counts _n_updates per epoch: an interrupt after the first of the last
    update's two epochs is a cut update (saved as of its rollout's start); the resumed run
    adds that epoch to the uninterrupted run's updates (it did run)."""
    from stable_baselines3.common.buffers import RolloutBuffer

    hp = {**TINY_PPO, "n_epochs": 2}
    full = train("ppo", 3 * TINY_ROLLOUT, 0, 1, "pso", tmp_path / "full", dict(SMALL_ENV),
                 hyperparameters=hp, progress_bar=False, verbose=0)
    get = RolloutBuffer.get
    calls = [0]

    def interrupted_get(self, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202
        calls[0] += 1  # once per epoch: the third update's second epoch is the sixth
        if calls[0] == 6:
            raise KeyboardInterrupt
        return get(self, *args, **kwargs)

    out = tmp_path / "cut"
    with monkeypatch.context() as m:
        m.setattr(RolloutBuffer, "get", interrupted_get)
        with pytest.raises(TrainingInterrupted) as caught:
            train("ppo", 3 * TINY_ROLLOUT, 0, 1, "pso", out, dict(SMALL_ENV), hyperparameters=hp,
                  progress_bar=False, verbose=0)
    assert caught.value.result.config["timesteps_done"] == 2 * TINY_ROLLOUT
    assert caught.value.result.model._n_updates == 5
    resumed = train("ppo", 3 * TINY_ROLLOUT, 0, 1, "pso", out, dict(SMALL_ENV),
                    hyperparameters=hp, progress_bar=False, verbose=0, resume=True)
    assert resumed.model.num_timesteps == full.model.num_timesteps == 3 * TINY_ROLLOUT
    assert (full.model._n_updates, resumed.model._n_updates) == (6, 7)


def test_an_interrupt_after_a_ppo_update_ran_to_the_end_keeps_its_rollout(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """An interrupt after an update ran to its end, before the next rollout's start (SB3
    resets the rollout buffer there), keeps the count: that update used the whole rollout."""
    from stable_baselines3.common.buffers import RolloutBuffer

    reset = RolloutBuffer.reset
    starts = [0]

    def interrupted_reset(self):  # noqa: ANN001, ANN202
        if self.full:  # a collected rollout, trained on: the next one is about to start
            starts[0] += 1
            if starts[0] == 2:  # after the second update
                raise KeyboardInterrupt
        return reset(self)

    with monkeypatch.context() as m:
        m.setattr(RolloutBuffer, "reset", interrupted_reset)
        with pytest.raises(TrainingInterrupted) as caught:
            train("ppo", 3 * TINY_ROLLOUT, 0, 1, "pso", tmp_path / "cut", dict(SMALL_ENV),
                  hyperparameters=TINY_PPO, progress_bar=False, verbose=0)
    cfg = caught.value.result.config
    assert cfg["timesteps_done"] == 2 * TINY_ROLLOUT
    assert caught.value.result.model._n_updates == 2


def test_a_fresh_run_replaces_the_run_in_its_folder(tmp_path: Path):
    """A fresh run in a used folder removes the run recorded there (its model, statistics and
    checkpoints), so none of them is later resumed or evaluated under the new config.json."""
    out = tmp_path / "ck"
    kwargs = {"hyperparameters": TINY_PPO, "progress_bar": False, "verbose": 0}
    first = train("ppo", 256, 0, 1, "pso", out, {"n_robots": 2, "max_steps": 30},
                  checkpoint_every=64, **kwargs)
    old = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert "ppo_256_steps.zip" in old
    second = train("ppo", 128, 0, 1, "pso", out, {"n_robots": 2, "max_steps": 20}, **kwargs)
    assert _config(out)["env"]["episode"]["max_steps"] == 20
    # the first run's checkpoint is gone: it cannot be resumed as the second run any more
    with pytest.raises(ResumeError, match="neither a model zip nor a run folder"):
        train("ppo", 512, 0, 1, "pso", out, {"n_robots": 2, "max_steps": 20},
              resume=out / "checkpoints" / "ppo_256_steps.zip", **kwargs)
    assert list((out / "checkpoints").iterdir()) == []
    assert second.config["previous_run"] == {
        "status": "done", "run_id": first.config["run_id"],
        "removed": ["model.zip", "vecnormalize.pkl",
                    *(f"checkpoints/{name}" for name in old)]}
    assert second.config["run_id"] != first.config["run_id"]


def test_a_fresh_run_killed_before_it_saved_leaves_nothing_to_resume(tmp_path: Path):
    """kill -9 of a fresh run in a used folder once its config.json says running: the previous
    run's model.zip is already gone, so --resume finds nothing instead of that model."""
    out = tmp_path / "run"
    args = ["--n-robots", "2", "--n-envs", "1", "--n-steps", "16", "--batch-size", "32",
            "--no-normalize", "--no-progress-bar", "--verbose", "0", "--out", str(out)]
    assert _cli([*args, "--timesteps", "64", "--max-steps", "30"]).returncode == 0
    proc = subprocess.Popen([sys.executable, "-m", "agents.train", *args, "--timesteps",
                             "10000000", "--max-steps", "20"], cwd=ROOT, env=ENV,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        while _config(out)["status"] != "running" and time.monotonic() < deadline:
            assert proc.poll() is None
            time.sleep(0.05)
    finally:
        proc.kill()
        proc.wait()
    cfg = _config(out)
    assert cfg["status"] == "running" and cfg["env"]["episode"]["max_steps"] == 20
    assert not (out / "model.zip").exists()
    with pytest.raises(ResumeError, match="nothing to resume"):
        train("ppo", 10_000, 0, 1, "pso", out, {"n_robots": 2, "max_steps": 20},
              hyperparameters={"n_steps": 16, "batch_size": 32}, normalize=False, resume=True)


def test_resume_takes_only_a_model_of_the_run_its_config_records(tmp_path: Path):
    """A model another run saved, put in a run's folder (as a fresh run used to leave one), is
    not resumed under that folder's config.json, though the settings would match."""
    kwargs = {"hyperparameters": TINY_PPO, "progress_bar": False, "verbose": 0,
              "normalize": False}
    train("ppo", 64, 0, 1, "pso", tmp_path / "a", dict(SMALL_ENV), **kwargs)
    b = train("ppo", 64, 1, 1, "pso", tmp_path / "b", dict(SMALL_ENV), **kwargs)
    shutil.copy(tmp_path / "a" / "model.zip", tmp_path / "b" / "model.zip")
    with pytest.raises(ResumeError, match=r"nothing to resume in .*b: model.zip was saved by "
                                          "another run than the one its config.json records"):
        train("ppo", 128, 1, 1, "pso", tmp_path / "b", dict(SMALL_ENV), resume=True, **kwargs)
    with pytest.raises(ResumeError, match=f"saved by another run than the one .*b/config.json "
                                          f"records \\(run_id {b.config['run_id']}\\)"):
        train("ppo", 128, 1, 1, "pso", tmp_path / "b", dict(SMALL_ENV),
              resume=tmp_path / "b" / "model.zip", **kwargs)
    # its own model resumes, and the resumed run keeps the id
    resumed = train("ppo", 128, 0, 1, "pso", tmp_path / "a", dict(SMALL_ENV), resume=True,
                    **kwargs)
    assert resumed.config["run_id"] == _config(tmp_path / "a")["run_id"] != b.config["run_id"]


def test_a_signal_during_a_checkpoint_save_stops_the_run_after_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A real SIGINT while a checkpoint is being written takes effect once it is written: the
    checkpoint is whole and the run interrupted (a signal inside torch's zip writer made a
    RuntimeError of it, a failed run)."""
    import agents.train as train_module

    save = train_module._save_vecnormalize
    sent = []

    def signalled_save(vec_normalize, path):  # noqa: ANN001, ANN202
        if not sent and "checkpoints" in str(path):
            sent.append(path)
            os.kill(os.getpid(), signal.SIGINT)
        return save(vec_normalize, path)

    out = tmp_path / "run"
    monkeypatch.setattr(train_module, "_save_vecnormalize", signalled_save)
    with pytest.raises(TrainingInterrupted) as caught:
        train("ppo", 1_000_000, 0, 1, "pso", out, dict(SMALL_ENV), hyperparameters=TINY_PPO,
              checkpoint_every=64, progress_bar=False, verbose=0)
    assert sent == [out / "checkpoints" / "ppo_vecnormalize_64_steps.pkl"]
    assert (out / "checkpoints" / "ppo_64_steps.zip").is_file() and sent[0].is_file()
    assert caught.value.result.config["status"] == "interrupted"
    assert not list(out.rglob(".*.tmp"))
