"""TensorBoard and episode statistics: event files in OUT/tb, nothing in the system temp dir,
and one episode counted per swarm episode (not once per robot slot)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("tensorboard")

from agents.envs import SwarmEpisodeMonitor, make_env, make_vec_env  # noqa: E402
from agents.train import train  # noqa: E402
from swarm_env.config import SwarmConfig  # noqa: E402

SMALL_ENV = {"n_robots": 2, "max_steps": 20}
TINY_PPO = {"n_steps": 32, "batch_size": 32, "n_epochs": 1, "net_arch": [16, 16]}


def _scalars(folder: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(folder))
    acc.Reload()
    return {t: [(e.step, e.value) for e in acc.Scalars(t)] for t in acc.Tags()["scalars"]}


@pytest.fixture
def system_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The system temp dir of this test: where SB3's ``configure()`` would put SB3-<date>."""
    folder = tmp_path / "system-tmp"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    return folder


def test_sb3_tensorboard_in_out_and_nothing_in_tmp(tmp_path: Path, system_tmp: Path):
    assert tempfile.gettempdir() == str(system_tmp)
    out = tmp_path / "run"
    result = train("ppo", 256, 0, 2, "pso", out, dict(SMALL_ENV), hyperparameters=TINY_PPO,
                   progress_bar=False, verbose=0)
    assert result.config["tensorboard"] == "tb/ppo_1"
    assert list((out / "tb" / "ppo_1").glob("events.out.tfevents.*"))
    scalars = _scalars(out / "tb" / "ppo_1")
    for tag in ("rollout/ep_rew_mean", "rollout/episodes", "rollout/ep_robot_rew_mean",
                "rollout/ep_fitness_mean", "train/value_loss"):
        assert tag in scalars, tag
    assert list(system_tmp.glob("SB3-*")) == []  # no SB3-<date> folder
    # a resumed run continues the same TensorBoard folder
    train("ppo", 512, 0, 2, "pso", out, dict(SMALL_ENV), hyperparameters=TINY_PPO,
          progress_bar=False, verbose=0, resume=True)
    assert [p.name for p in (out / "tb").iterdir()] == ["ppo_1"]
    steps = [s for s, _ in _scalars(out / "tb" / "ppo_1")["rollout/episodes"]]
    assert steps == sorted(steps) and steps[-1] >= 512
    # --no-tensorboard: no tb folder, and still nothing in the temp dir
    quiet = tmp_path / "quiet"
    train("ppo", 128, 0, 2, "pso", quiet, dict(SMALL_ENV), hyperparameters=TINY_PPO,
          progress_bar=False, verbose=1, tensorboard=False)
    assert not (quiet / "tb").exists() and list(system_tmp.glob("SB3-*")) == []


def test_episodes_are_counted_per_episode_not_per_robot_slot():
    config = SwarmConfig().with_overrides(n_robots=3, max_steps=3, dynamics="ideal")
    vec = make_vec_env(lambda: make_env(config), n_envs=2)  # 2 copies x 3 robot slots
    assert isinstance(vec, SwarmEpisodeMonitor) and vec.num_envs == 6
    vec.seed(5)
    vec.reset()
    east = np.tile(np.array([[1.0, 0.0]], dtype=np.float32), (6, 1))  # pso: full term east
    episodes = []
    for _ in range(9):  # 3 episodes of 3 steps per copy
        _, _, _, infos = vec.step(east)
        episodes += [(slot, info["episode"]) for slot, info in enumerate(infos)
                     if "episode" in info]
    vec.close()
    assert len(episodes) == 6 and vec.episodes == 6  # SB3's VecMonitor would report 18
    assert [slot for slot, _ in episodes] == [0, 3] * 3
    # the first episode of each copy, replayed on a plain env: team return = sum over robots
    for copy, (_, info) in enumerate(episodes[:2]):
        env = make_env(config)
        obs, _ = env.reset(seed=5 + copy)
        total, steps = 0.0, 0
        while env.agents:
            obs, rewards, _, _, infos = env.step({a: east[0] for a in env.agents})
            total += sum(rewards.values())
            steps += 1
        assert info["l"] == steps == 3
        assert info["r"] == pytest.approx(total, rel=1e-6)
        assert info["robot_r"] == pytest.approx(total / 3, rel=1e-6)
        metrics = env.unwrapped.swarm_metrics()
        assert info["fitness"] == pytest.approx(metrics.fitness)
        assert info["n_collided"] == metrics.n_collided
