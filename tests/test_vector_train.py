"""Training on the batched env: BatchedVelocityBounds equals VelocityBounds bit for bit, the
SB3 adapter equals the SuperSuit chain for every wrapper, and ``agents.train``'s default
(batched) path trains, records its choice, reproduces with one seed, resumes and evaluates."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.envs import make_env, make_vec_env  # noqa: E402
from agents.vec_env import BatchedVecEnv  # noqa: E402
from swarm_env.config import SwarmConfig  # noqa: E402
from swarm_env.vector import BatchedSwarmEnv, BatchedVelocityBounds  # noqa: E402
from swarm_env.wrappers import VelocityBounds  # noqa: E402
from tests.test_vector import _restart_single, _step_single  # noqa: E402

B, N = 3, 6


@pytest.mark.parametrize("autoreset", ["same_step", "next_step"])
@pytest.mark.parametrize("mode", ["pso", "clip"])
def test_batched_bounds_equal_the_single_wrapper(mode: str, autoreset: str) -> None:
    """B envs over two episodes each (automatic resets included): every command, clip flag,
    observation and reward equals the single VelocityBounds' on the same seeds, bit for bit."""
    steps = 12
    batched = BatchedVelocityBounds(BatchedSwarmEnv(B, autoreset_mode=autoreset,
                                                    max_steps=steps), mode=mode)
    singles = [VelocityBounds(make_env(SwarmConfig().with_overrides(max_steps=steps),
                                       wrapper="none"), mode=mode) for _ in range(B)]
    assert batched.single_action_space == singles[0].action_space("robot_0")
    obs, info = batched.reset(seed=10)
    for b, env in enumerate(singles):
        o, _ = env.reset(seed=10 + b)
        np.testing.assert_array_equal(obs[b], np.stack([o[a] for a in env.possible_agents]))
    episode = np.zeros(B, dtype=int)
    rng = np.random.default_rng(1)
    scale = 1.6 if mode == "pso" else 3.0  # actions beyond the box, so clipping happens
    saw_clip = saw_collision = False
    while episode.min() < 2:
        actions = rng.uniform(-scale, scale, (B, N, 2))
        obs, rewards, terms, truncs, info = batched.step(actions)
        for b, env in enumerate(singles):
            if not info["acted"][b].any():  # next_step: the env restarts in this call
                assert info["reset"][b]
                _restart_single(env, obs[b], 10 + b + episode[b] * B)
                continue
            pairs, (o, r, te, tr, inf) = _step_single(env, actions[b])
            for a, i in pairs:
                vb = inf[a]["velocity_bounds"]
                np.testing.assert_array_equal(info["velocity_bounds"]["command"][b, i],
                                              vb["command"])
                assert info["velocity_bounds"]["clipped"][b, i] == vb["clipped"]
                saw_clip |= vb["clipped"]
                assert rewards[b, i] == r[a] and terms[b, i] == te[a] and truncs[b, i] == tr[a]
                saw_collision |= te[a]
                seen = info["final_obs"][b, i] if autoreset == "same_step" and \
                    info["episode_over"][b] else obs[b, i]
                np.testing.assert_array_equal(seen, o[a])
            if info["episode_over"][b]:
                episode[b] += 1
                if autoreset == "same_step":
                    o, _ = env.reset(seed=10 + b + episode[b] * B)
                    np.testing.assert_array_equal(
                        obs[b], np.stack([o[a] for a in env.possible_agents]))
                    assert not batched.last_command[b].any()  # u[0] = 0 in the new episode
    assert saw_clip and saw_collision


def test_batched_bounds_reject_bad_actions() -> None:
    env = BatchedVelocityBounds(BatchedSwarmEnv(2), mode="pso")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 6, 2\)"):
        env.step(np.zeros((2, 5, 2)))
    bad = np.zeros((2, 6, 2))
    bad[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match=r"actions\[1, 3\]"):
        env.step(bad)
    with pytest.raises(ValueError, match="mode"):
        BatchedVelocityBounds(BatchedSwarmEnv(2), mode="fast")


@pytest.mark.parametrize(("wrapper", "shield"), [("pso", False), ("clip", False),
                                                 ("none", False), ("pso", True),
                                                 ("none", True)])
def test_slots_equal_the_supersuit_chain_for_each_wrapper(wrapper: str, shield: bool) -> None:
    """Same seeds and actions: BatchedVecEnv(wrapper=..., shield_margin=...) and
    make_vec_env(make_env(..., wrapper, shield=...)) give the same action space, observations,
    rewards, dones, terminal observations, TimeLimit flags and episode statistics, slot for
    slot, through the first episode."""
    config = SwarmConfig().with_overrides(max_steps=25)
    from agents.envs import SwarmEpisodeMonitor

    margin = 1e-3 if shield else None
    ours = SwarmEpisodeMonitor(BatchedVecEnv(2, wrapper=wrapper, max_steps=25,
                                             shield_margin=margin), 2)
    theirs = make_vec_env(lambda: make_env(config, wrapper=wrapper, shield=shield), n_envs=2)
    assert ours.action_space == theirs.action_space
    ours.seed(4)
    theirs.seed(4)
    np.testing.assert_array_equal(ours.reset(), theirs.reset())
    rng = np.random.default_rng(0)
    high = float(ours.action_space.high[0])
    first = np.ones(12, dtype=bool)
    saw_dead = saw_truncated = False
    for _ in range(25):
        actions = rng.uniform(-1.2 * high, 1.2 * high, (12, 2)).astype(np.float32)
        actions[:6] *= 0.05  # swarm 0 crawls to the time limit, swarm 1 rushes ahead
        actions[6:, 0] = 1.2 * high
        o1, r1, d1, i1 = ours.step(actions)
        o2, r2, d2, i2 = theirs.step(actions)
        np.testing.assert_array_equal(d1[first], d2[first])
        np.testing.assert_array_equal(r1[first], r2[first])
        for s in np.flatnonzero(d1 & first):
            np.testing.assert_array_equal(i1[s]["terminal_observation"],
                                          i2[s]["terminal_observation"])
            assert i1[s].get("TimeLimit.truncated", False) == \
                i2[s].get("TimeLimit.truncated", False)
            saw_truncated |= i1[s].get("TimeLimit.truncated", False)
            assert ("episode" in i1[s]) == ("episode" in i2[s])
            if "episode" in i1[s]:
                e1, e2 = dict(i1[s]["episode"]), dict(i2[s]["episode"])
                e1.pop("t"), e2.pop("t")
                assert e1 == e2
        first &= ~d1
        np.testing.assert_array_equal(o1[first], o2[first])
        saw_dead |= bool((o1[first] == 0).all(axis=1).any())
        if not first.any():
            break
    assert not first.any() and saw_truncated
    if wrapper != "clip" and not shield:  # clip builds up speed slowly: nobody crashes
        assert saw_dead
    if shield:  # behind the shield nobody crashes
        assert not saw_dead


def _run(out: Path, **kwargs: object) -> dict:
    from agents.train import train

    args = dict(algo="ppo", timesteps=192, seed=3, n_envs=2, out=out,
                env={"n_robots": 3, "max_steps": 20},
                hyperparameters={"n_steps": 32, "batch_size": 96, "n_epochs": 1,
                                 "net_arch": [16]},
                progress_bar=False, verbose=0, tensorboard=False)
    args.update(kwargs)
    return train(**args).config  # type: ignore[arg-type]


def test_train_default_is_batched_reproducible_and_evaluates(tmp_path: Path) -> None:
    """The default path: a short PPO run on the batched env, recorded as such; one seed gives
    the same model twice; evaluate --model loads it; a supersuit run records its own choice;
    resuming infers the recorded choice (an old config.json without it reads as supersuit)."""
    import torch
    from stable_baselines3 import PPO

    from agents.train import ResumeError, check_resume_config
    from baselines.evaluate import main as evaluate_main

    a = _run(tmp_path / "a")
    assert a["vec_env"] == "batched" and a["status"] == "done" and a["n_slots"] == 6
    _run(tmp_path / "b")
    pa, pb = (PPO.load(tmp_path / d / "model.zip", device="cpu").policy.state_dict()
              for d in ("a", "b"))
    assert all(torch.equal(pa[k], pb[k]) for k in pa)
    code = evaluate_main(["--model", str(tmp_path / "a" / "model.zip"), "--repeats", "1",
                          "--n-robots", "3", "--max-steps", "20", "--workers", "1",
                          "--cases", "adapted_rpso_dvc", "--quiet", "--no-plots",
                          "--out", str(tmp_path / "eval")])
    assert code in (0, None)
    summary = json.loads((tmp_path / "eval" / "summary.json").read_text())
    assert list(summary["cases"]) == ["adapted_rpso_dvc", "ppo"]

    s = _run(tmp_path / "s", vec_env="supersuit")
    assert s["vec_env"] == "supersuit"
    assert evaluate_main(["--model", str(tmp_path / "s" / "model.zip"), "--repeats", "1",
                          "--n-robots", "3", "--max-steps", "20", "--workers", "1",
                          "--cases", "ppo", "--quiet", "--no-plots",
                          "--out", str(tmp_path / "eval_s")]) in (0, None)

    # resume a (batched) without naming the vector env: it continues on the batched env
    r = _run(tmp_path / "a", timesteps=384, resume=True)
    assert r["vec_env"] == "batched" and r["timesteps_done"] >= 384
    with pytest.raises(ResumeError, match="vec_env"):
        _run(tmp_path / "a", timesteps=576, resume=True, vec_env="supersuit")
    # an old run's config.json (no vec_env key) is a supersuit run
    old = json.loads((tmp_path / "s" / "config.json").read_text())
    del old["vec_env"]
    check_resume_config(old, {**old, "vec_env": "supersuit"}, "old")
    with pytest.raises(ResumeError, match="vec_env"):
        check_resume_config(old, {**old, "vec_env": "batched"}, "old")
    (tmp_path / "s" / "config.json").write_text(json.dumps(old))
    r = _run(tmp_path / "s", timesteps=384, resume=True)
    assert r["vec_env"] == "supersuit"


def test_train_vec_env_choices(tmp_path: Path) -> None:
    from agents.train import build_parser, train

    with pytest.raises(ValueError, match="vec_env must be one of"):
        train("ppo", 10, out=tmp_path / "x", vec_env="gpu")
    args = build_parser().parse_args(["--out", "x"])
    assert args.vec_env is None  # batched, or on resume as recorded
    assert build_parser().parse_args(["--out", "x", "--vec-env", "supersuit"]).vec_env == \
        "supersuit"


def test_train_behind_the_shield_on_the_batched_env_and_evaluate_with_it(tmp_path: Path) -> None:
    """``agents.train --shield``: the default (batched) vector env carries the shield, the run
    records it, and ``baselines.evaluate --model`` puts it back in the loop: no robot lost,
    interventions in the training episodes' infos."""
    from agents.policy import load_model_case
    from swarm_env.policy import rollout

    cfg = _run(tmp_path / "sh", shield_margin=1e-3)
    assert cfg["vec_env"] == "batched" and cfg["shield"] == {"margin": 1e-3}
    env, policy = load_model_case(tmp_path / "sh", {"n_robots": 3, "max_steps": 20})
    assert type(env).__name__ == "VelocityBounds"
    assert type(env.env).__name__ == "SafetyShield"
    for seed in range(3):
        assert rollout(env, policy, seed).final_collided == 0
    vec = BatchedVecEnv(2, wrapper="pso", shield_margin=1e-3, n_robots=3, max_steps=20)
    vec.reset()
    rng = np.random.default_rng(0)
    scaled = 0
    for _ in range(20):
        vec.step(rng.uniform(-1.5, 1.5, (6, 2)))
        scaled += int(vec.venv.env.last_flag.astype(bool).sum())
    assert scaled > 0
