"""RLlib: the episode-end adapter on real episodes, and a real (tiny) RLlib train → checkpoint →
resume → ``baselines.evaluate --model`` on a local Ray with 2 CPUs (files in tmp_path)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ray.rllib")

from agents.rllib_env import (  # noqa: E402
    FinishedEpisodeError,
    SwarmMultiAgentEnv,
    env_spec,
)
from swarm_env.config import SwarmConfig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EAST = np.array([3.0, 0.0], dtype=np.float32)  # full speed toward the source (wrapper "none")
STILL = np.zeros(2, dtype=np.float32)


def _adapter(max_steps: int, n_robots: int = 3) -> SwarmMultiAgentEnv:
    config = SwarmConfig().with_overrides(n_robots=n_robots, max_steps=max_steps,
                                          dynamics="ideal")
    return SwarmMultiAgentEnv(env_spec(config, wrapper="none"))


def _play(env: SwarmMultiAgentEnv, movers: set[str], seed: int = 0) -> list[tuple]:
    """Run an episode: ``movers`` drive east at 3 m/s, the others stand still."""
    obs, _ = env.reset(seed=seed)
    steps = []
    while True:
        actions = {a: EAST if a in movers else STILL for a in obs}
        obs, rewards, terms, truncs, infos = env.step(actions)
        steps.append((obs, rewards, terms, truncs, infos))
        if terms["__all__"] or truncs["__all__"]:
            return steps


def _collision_step(robot: str, seed: int = 0) -> int:
    """The step on which ``robot``, driving east alone, collides (on a long episode)."""
    for k, (_, _, terms, _, _) in enumerate(_play(_adapter(200), {robot}, seed), start=1):
        if terms.get(robot):
            return k
    raise AssertionError(f"{robot} never collided")


def test_a_robot_colliding_on_the_last_step_ends_the_episode():
    k = _collision_step("robot_0")
    env = _adapter(max_steps=k)
    steps = _play(env, {"robot_0"})
    assert len(steps) == k
    obs, _, terms, truncs, _ = steps[-1]
    assert set(obs) == {"robot_0", "robot_1", "robot_2"}
    assert terms == {"robot_0": True, "robot_1": False, "robot_2": False, "__all__": False}
    assert truncs == {"robot_0": False, "robot_1": True, "robot_2": True, "__all__": True}
    with pytest.raises(FinishedEpisodeError, match="finished episode"):
        env.step({})
    obs, _ = env.reset(seed=1)  # and the env plays on
    assert set(obs) == {"robot_0", "robot_1", "robot_2"}


def test_rllibs_stock_wrapper_misses_that_episode_end():
    """The trap the adapter exists for (SPEC section 13): same episode, RLlib's own wrapper."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from agents.envs import make_env

    k = _collision_step("robot_0")
    config = SwarmConfig().with_overrides(n_robots=3, max_steps=k, dynamics="ideal")
    stock = ParallelPettingZooEnv(make_env(config, "none"))
    obs, _ = stock.reset(seed=0)
    for _ in range(k):
        obs, _, terms, truncs, _ = stock.step(
            {a: EAST if a == "robot_0" else STILL for a in obs})
    assert terms["__all__"] is False and truncs["__all__"] is False  # the end is missed
    with pytest.raises(RuntimeError, match="finished episode"):
        stock.step({})


def test_robots_finishing_in_every_order():
    # every robot collides, at different steps: terminated, never truncated; each is
    # reported once with its flag and never again
    env = _adapter(200)
    steps = _play(env, {"robot_0", "robot_1", "robot_2"})
    finished_at = {}
    for k, (obs, _, terms, truncs, _) in enumerate(steps):
        for a in obs:
            assert a not in finished_at, f"{a} reported after it finished"
            if terms[a]:
                finished_at[a] = k
            assert not truncs[a]
    assert set(finished_at) == {"robot_0", "robot_1", "robot_2"}
    assert steps[-1][2]["__all__"] is True and steps[-1][3]["__all__"] is False
    assert len(steps) < 200
    # all truncate together
    steps = _play(_adapter(5), set())
    obs, _, terms, truncs, _ = steps[-1]
    assert len(steps) == 5 and all(truncs[a] for a in obs) and truncs["__all__"]
    assert not any(terms[a] for a in obs) and terms["__all__"] is False
    # one collides early, the others are truncated later
    k = _collision_step("robot_1")
    steps = _play(_adapter(k + 3), {"robot_1"})
    assert steps[k - 1][2]["robot_1"] is True and not steps[k - 1][2]["__all__"]
    assert "robot_1" not in steps[k][0]  # gone after its collision step
    last_obs, _, terms, truncs, _ = steps[-1]
    assert set(last_obs) == {"robot_0", "robot_2"} and truncs["__all__"] and not terms["__all__"]


def test_actions_of_finished_robots_are_dropped_and_live_ones_required():
    k = _collision_step("robot_1")
    env = _adapter(k + 3)
    obs, _ = env.reset(seed=0)
    for _ in range(k):
        obs, *_ = env.step({a: EAST if a == "robot_1" else STILL for a in obs})
    assert "robot_1" in obs and env.env.agents == ["robot_0", "robot_2"]
    env.step({"robot_0": STILL, "robot_1": EAST, "robot_2": STILL})  # robot_1's is dropped
    with pytest.raises(ValueError, match=r"robot_2"):
        env.step({"robot_0": STILL})


def test_the_adapter_passes_rllibs_env_checks_and_scales_observations():
    from ray.rllib.utils.pre_checks.env import check_multiagent_environments

    from agents.envs import make_env
    from agents.rllib_env import observation_scale

    config = SwarmConfig().with_overrides(n_robots=3, max_steps=20)
    check_multiagent_environments(SwarmMultiAgentEnv(env_spec(config)))
    scale = observation_scale(make_env(config))
    raw, _ = SwarmMultiAgentEnv(env_spec(config)).reset(seed=4)
    scaled, _ = SwarmMultiAgentEnv(env_spec(config, obs_scale=scale.tolist())).reset(seed=4)
    for a in raw:
        np.testing.assert_allclose(scaled[a], raw[a] / scale, rtol=1e-6)
    assert scale[0] == 72.0 and scale[2] == 3.0 and scale[-1] == 1.0


# --- a real local Ray --------------------------------------------------------------------
SMALL_ENV = {"n_robots": 2, "max_steps": 30}
TINY = {"train_batch_size": 256, "batch_size": 64, "n_epochs": 1, "net_arch": [16, 16]}


def _event_scalars(folder: Path) -> dict[str, list[float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(folder))
    acc.Reload()
    return {tag: [e.value for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_tiny_rllib_train_checkpoint_resume_evaluate(tmp_path: Path):
    import ray

    from agents.rllib import find_checkpoint, ray_session, train_rllib
    from agents.train import resume_seed
    from baselines.evaluate import main as evaluate_main

    out = tmp_path / "run"
    with ray_session(out, num_cpus=2, verbose=0):
        @ray.remote
        def where() -> str:
            import agents.rllib_env

            return agents.rllib_env.__file__

        # the env runner actors import this checkout, not another install
        assert Path(ray.get(where.remote())).resolve() == ROOT / "agents" / "rllib_env.py"
        first = train_rllib(500, 0, 1, out, dict(SMALL_ENV), hyperparameters=TINY,
                            checkpoint_every=256, verbose=0)
        assert first.config["status"] == "done" and first.config["timesteps_done"] >= 500
        assert find_checkpoint(out) == out / "checkpoint"
        steps = [int(p.name.split("_")[1]) for p in (out / "checkpoints").iterdir()]
        assert len(steps) >= 2 and all(s >= 256 for s in steps)
        resumed = train_rllib(900, 0, 1, out, dict(SMALL_ENV), hyperparameters=TINY,
                              resume=True, verbose=0)
        # a fresh run in a used folder replaces the run there (a copy of it here): the old
        # run's checkpoints are removed once the new run is built, before its config.json
        again = tmp_path / "again"
        shutil.copytree(out, again, ignore=shutil.ignore_patterns("ray"))  # Ray's live files
        fresh = train_rllib(256, 1, 0, again, dict(SMALL_ENV), hyperparameters=TINY,
                            verbose=0)
    assert not ray.is_initialized()
    c = resumed.config
    assert c["resumed_from"]["timesteps"] == first.config["timesteps_done"]
    assert c["timesteps_done"] >= 900 and c["iterations"] > first.config["iterations"]
    meta = json.loads((out / "checkpoint" / "swarm_checkpoint.json").read_text())
    assert meta["timesteps"] == c["timesteps_done"]
    # the resumed session was built with the resume seed of (seed, timesteps), as SB3's is, not
    # the first session's seed (which replayed that session's env resets and random stream)
    seed = resume_seed(0, first.config["timesteps_done"])
    assert c["resumed_from"]["seed"] == seed != 0
    assert _algorithm_seed(out / "checkpoint") == seed
    assert _algorithm_seed(out / "checkpoints" / f"ppo_{min(steps)}_steps") == 0
    # one run: the resume keeps the run's id, in config.json and every checkpoint
    assert meta["run_id"] == c["run_id"] == first.config["run_id"]
    removed = fresh.config["previous_run"]["removed"]
    assert removed == ["checkpoint", *sorted(f"checkpoints/ppo_{n}_steps" for n in steps)]
    assert [p.name for p in (again / "checkpoints").iterdir()] == []
    assert fresh.config["run_id"] != c["run_id"] and "resumed_from" not in fresh.config
    assert json.loads((again / "checkpoint" / "swarm_checkpoint.json").read_text())[
        "run_id"] == fresh.config["run_id"]
    # Ray's and RLlib's files are in the run folder
    assert any((out / "ray").glob("session_*")) and any((out / "rllib").iterdir())
    # TensorBoard: one folder, continued by the resume, episode counts per episode
    scalars = _event_scalars(out / "tb" / "rllib_ppo_1")
    assert [p.name for p in (out / "tb").iterdir()] == ["rllib_ppo_1"]
    assert len(scalars["rollout/ep_rew_mean"]) == c["iterations"]
    episodes = scalars["rollout/episodes"]
    assert episodes == sorted(episodes) and episodes[-1] >= 900 / 2 / 30  # ≥ 1 per 30 steps
    # a changed run is refused, naming the key
    from agents.train import ResumeError

    with pytest.raises(ResumeError, match="env"):
        train_rllib(2000, 0, 0, out, {"n_robots": 3, "max_steps": 30}, hyperparameters=TINY,
                    resume=True, verbose=0)
    # the --out folder evaluates like an SB3 model, on the same seeds as a scripted case
    ev = tmp_path / "eval"
    assert evaluate_main(["--out", str(ev), "--repeats", "2", "--max-steps", "30", "--n-robots",
                          "2", "--workers", "1", "--cases", "adapted_rpso_dvc", "--model",
                          f"rllib_ppo={out}", "--quiet", "--no-plots"]) == 0
    summary = json.loads((ev / "summary.json").read_text())
    assert list(summary["cases"]) == ["adapted_rpso_dvc", "rllib_ppo"]
    rows = (ev / "episodes.csv").read_text().splitlines()[1:]
    assert sorted(r.split(",")[1] for r in rows if r.startswith("rllib_ppo,")) == ["0", "1"]
    _check_policy_is_rllib_inference(out, tmp_path)


def _algorithm_seed(checkpoint: Path) -> int:
    """The seed of the ``AlgorithmConfig`` an RLlib checkpoint was saved from."""
    import pickle

    with open(checkpoint / "class_and_ctor_args.pkl", "rb") as fh:
        config = pickle.load(fh)["ctor_args_and_kwargs"][0][0]
    return config["seed"]


def _check_policy_is_rllib_inference(out: Path, elsewhere: Path) -> None:
    """The evaluation's policy = RLlib's deterministic action, unsquashed, for the same obs."""
    import torch

    from agents.policy import RLlibPolicy, is_rllib_run, load_rllib_case

    assert is_rllib_run(out) and not is_rllib_run(elsewhere)
    env, policy = load_rllib_case(out)
    assert isinstance(policy, RLlibPolicy) and env.unwrapped.n_robots == 2
    obs, _ = env.reset(seed=3)
    batch = np.stack([obs[a] for a in env.agents])
    actions = policy(batch)
    scaled = torch.from_numpy((batch / policy.obs_scale).astype(np.float32))
    with torch.no_grad():
        inputs = policy.module.forward_inference({"obs": scaled})["action_dist_inputs"]
    mean = inputs[:, :2].numpy()  # a diagonal Gaussian: the first half is the mean
    np.testing.assert_allclose(actions, np.clip(mean, -1, 1), rtol=1e-5, atol=1e-6)
    assert np.all(np.abs(actions) <= 1.0)
    assert policy.fast  # the means from agents.policy.rllib_actor, not torch
    _, through_torch = load_rllib_case(out, fast=False)
    assert not through_torch.fast
    np.testing.assert_allclose(actions, through_torch(batch), rtol=1e-5, atol=1e-6)
    # the unsquash itself is RLlib's, bit for bit (in the space's float32, as in training)
    from ray.rllib.utils.spaces.space_utils import unsquash_action

    space = env.action_space(env.agents[0])
    np.testing.assert_array_equal(through_torch(batch), unsquash_action(mean, space))
    with pytest.raises(ValueError, match="another meaning"):
        load_rllib_case(out, wrapper="clip")
