"""Gymnasium's registry views (swarm_env.views): gymnasium.make, Gymnasium's and SB3's env
checkers, a short real SB3 PPO run on each, seeding, finished robots, episode ends, errors."""

from __future__ import annotations

import os
import warnings

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import swarm_env  # noqa: E402, F401 - registers the views
from baselines.cases import make_policy  # noqa: E402
from swarm_env.config import ConfigError  # noqa: E402
from swarm_env.policy import act  # noqa: E402
from swarm_env.views import CENTRAL_ID, ONE_LEARNER_ID  # noqa: E402

SMALL = {"n_robots": 3, "max_steps": 40}
VIEWS = (CENTRAL_ID, ONE_LEARNER_ID)
# Robot 0 on the left edge of the start square, nothing between it and the wall at x = -6.
POSITIONS = [[-1.0, -1.5], [1.0, 0.0], [1.0, 1.5]]
# What Gymnasium's checker says of any unnormalized, unbounded Box env (advice, not failures).
KNOWN_ADVICE = ("we recommend using a symmetric and normalized space",
                "space minimum value is -infinity", "space maximum value is infinity")


def test_both_views_are_registered() -> None:
    central = gymnasium.make(CENTRAL_ID, **SMALL)
    assert central.spec.id == "swarm_env/SwarmCentral-v0"
    d = central.unwrapped.obs_dim
    assert central.observation_space.shape == (3 * d,)
    assert central.action_space.shape == (6,)
    assert float(central.action_space.high.max()) == pytest.approx(3.0)
    one = gymnasium.make(ONE_LEARNER_ID, **SMALL)
    assert one.spec.id == "swarm_env/SwarmOneLearner-v0"
    assert one.observation_space.shape == (d,) and one.action_space.shape == (2,)
    assert one.unwrapped.learner == 0 and one.unwrapped.teammates.name == "adapted_rpso_dvc"


@pytest.mark.parametrize("env_id", VIEWS)
def test_gymnasium_check_env(env_id: str) -> None:
    """The full checker, render and close checks included (through the env's spec)."""
    env = gymnasium.make(env_id, **SMALL)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    unexpected = [str(w.message) for w in caught
                  if not any(text in str(w.message) for text in KNOWN_ADVICE)]
    assert unexpected == []


@pytest.mark.parametrize("env_id", VIEWS)
def test_sb3_check_env_and_ppo_trains(env_id: str) -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gymnasium.make(env_id, **SMALL)
    sb3_check_env(env.unwrapped, warn=False)
    model = PPO("MlpPolicy", env, n_steps=128, batch_size=64, n_epochs=2, seed=0, verbose=0,
                device="cpu", policy_kwargs={"net_arch": [32, 32]})
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=256)
    assert model.num_timesteps >= 256
    changed = [not np.array_equal(b.numpy(), p.detach().numpy())
               for b, p in zip(before, model.policy.parameters(), strict=True)]
    assert any(changed)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action)


def _episode(env: gymnasium.Env, seed: int) -> tuple[list[np.ndarray], list[float]]:
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    observations, rewards = [obs], []
    done = False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample() * 0.3)
        observations.append(obs)
        rewards.append(float(reward))
        done = terminated or truncated
    return observations, rewards


@pytest.mark.parametrize("env_id", VIEWS)
def test_same_seed_same_episode(env_id: str) -> None:
    first = _episode(gymnasium.make(env_id, **SMALL), seed=7)
    again = _episode(gymnasium.make(env_id, **SMALL), seed=7)
    assert len(first[0]) == len(again[0])
    for a, b in zip(first[0], again[0], strict=True):
        np.testing.assert_array_equal(a, b)
    assert first[1] == again[1]
    other = _episode(gymnasium.make(env_id, **SMALL), seed=8)
    assert not np.array_equal(first[0][0], other[0][0])


def test_central_finished_robot_zeroed_and_its_actions_ignored() -> None:
    env = gymnasium.make(CENTRAL_ID, dynamics="ideal", **SMALL).unwrapped
    d = env.obs_dim
    obs, info = env.reset(seed=0, options={"positions": POSITIONS})
    assert info["live"].all() and not info["collided"].any()
    action = np.zeros(6, dtype=np.float32)
    action[0] = -3.0  # robot 0 drives into the left wall; the others stand still
    steps = 0
    while not info["collided"][0]:
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        assert not (terminated or truncated) and steps < 10
    assert obs[:d].any()  # the collision step still shows robot 0's real observation
    assert reward < -5  # its collision penalty is in the swarm's reward
    assert not info["live"][0] and info["live"][1:].all() and info["n_collided"] == 1
    nan_for_finished = np.zeros(6, dtype=np.float32)
    nan_for_finished[:2] = np.nan  # the env refuses NaN: these never reach it
    obs, reward, terminated, truncated, info = env.step(nan_for_finished)
    assert not obs[:d].any() and obs[d:].any()
    assert reward == 0.0 and not terminated and not truncated
    while not truncated:
        obs, reward, terminated, truncated, info = env.step(np.zeros(6, dtype=np.float32))
    assert not terminated and env.swarm.step_count == SMALL["max_steps"]
    assert obs[d:].any()  # the truncated robots' last observations
    with pytest.raises(RuntimeError, match="finished episode"):
        env.step(np.zeros(6, dtype=np.float32))


def test_central_terminates_when_every_robot_collided() -> None:
    env = gymnasium.make(CENTRAL_ID, dynamics="ideal", **SMALL).unwrapped
    env.reset(seed=0, options={"positions": POSITIONS})
    left = np.tile(np.array([-3.0, 0.0], dtype=np.float32), 3)
    for _ in range(10):
        _, _, terminated, truncated, info = env.step(left)
        if terminated or truncated:
            break
    assert terminated and not truncated and info["n_collided"] == 3


def test_central_rejects_a_wrong_action_shape() -> None:
    env = gymnasium.make(CENTRAL_ID, **SMALL).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        env.step(np.zeros(4, dtype=np.float32))


def test_one_learner_teammates_run_the_case_on_their_own_stream() -> None:
    """The view's episode equals a hand-made loop: the learner's commands plus the case's
    policy reset with the episode seed, on the swarm env reset with that seed."""
    seed, commands = 5, np.random.default_rng(0).uniform(-1, 1, (40, 2)).astype(np.float32)
    view = gymnasium.make(ONE_LEARNER_ID, teammates="adapted_rpso_rho1", learner=1,
                          **SMALL).unwrapped
    obs, _ = view.reset(seed=seed)
    got = [obs]
    for command in commands:
        obs, _, terminated, truncated, _ = view.step(command)
        got.append(obs)
        if terminated or truncated:
            break

    env = swarm_env.parallel_env(**SMALL)
    policy = make_policy("adapted_rpso_rho1", env)
    observations, _ = env.reset(seed=seed)
    policy.reset(seed=seed)
    want = [observations["robot_1"]]
    for command in commands[: len(got) - 1]:
        actions = act(policy, observations, [a for a in env.agents if a != "robot_1"])
        actions["robot_1"] = command
        observations, _, _, _, _ = env.step(actions)
        want.append(observations["robot_1"])
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)


def test_one_learner_episode_ends_with_the_learner() -> None:
    view = gymnasium.make(ONE_LEARNER_ID, dynamics="ideal", **SMALL).unwrapped
    view.reset(seed=0, options={"positions": POSITIONS})
    for _ in range(10):
        _, reward, terminated, truncated, info = view.step(np.array([-3.0, 0.0], np.float32))
        if terminated or truncated:
            break
    assert terminated and not truncated and info["collided"] and reward < -5
    assert info["teammates_live"] == 2  # DVC's teammates are still moving
    with pytest.raises(RuntimeError, match="learner's episode ended"):
        view.step(np.zeros(2, dtype=np.float32))
    view.reset(seed=0, options={"positions": POSITIONS})
    steps, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, info = view.step(np.zeros(2, dtype=np.float32))
        steps += 1
        assert not terminated
    assert steps == SMALL["max_steps"] and not info["collided"]


def test_bad_keywords_give_clear_errors() -> None:
    for env_id in VIEWS:
        with pytest.raises(ConfigError, match="bogus"):
            gymnasium.make(env_id, bogus=1)
        with pytest.raises(ConfigError, match="n_robots"):
            gymnasium.make(env_id, n_robots=0)
    with pytest.raises(ValueError, match="unknown case 'nope'"):
        gymnasium.make(ONE_LEARNER_ID, teammates="nope")
    with pytest.raises(ValueError, match=r"learner must be a robot index in \[0, 3\), got 3"):
        gymnasium.make(ONE_LEARNER_ID, learner=3, n_robots=3)
    with pytest.raises(ValueError, match="teammates must be"):
        gymnasium.make(ONE_LEARNER_ID, teammates=42)


def readme_blocks() -> list[str]:
    """The Python blocks of the README's "Other frameworks" section, in order."""
    import re
    from pathlib import Path

    text = (Path(__file__).parents[1] / "README.md").read_text()
    section = text.split("## Other frameworks", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def test_readme_gymnasium_example_runs() -> None:
    namespace: dict = {}
    exec(compile(readme_blocks()[0], "README.md", "exec"), namespace)  # noqa: S102
    assert namespace["model"].num_timesteps >= 512
    assert namespace["obs"].shape == (6 * namespace["central"].unwrapped.obs_dim,)
