"""The fast SB3 inference path: ``DeterministicActor`` equals ``predict(deterministic=True)``.

Real models: the committed ``results/ppo`` and ``results/ppo_shield`` (64×64 tanh MLPs) and
freshly built SB3 policies of other shapes; real observations from real episodes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
from stable_baselines3 import PPO, SAC  # noqa: E402

from agents.envs import make_env  # noqa: E402
from agents.policy import DeterministicActor, ModelPolicy, load_model_case  # noqa: E402
from swarm_env.config import SwarmConfig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODELS = [ROOT / "results" / "ppo", ROOT / "results" / "ppo_shield"]


def _batches(obs_dim: int, seed: int = 0) -> list[np.ndarray]:
    """Random float32 batches of 1–30 rows, small to huge values (past the action clip)."""
    rng = np.random.default_rng(seed)
    out = [np.zeros((1, obs_dim), np.float32), np.full((6, obs_dim), 1e4, np.float32),
           np.full((6, obs_dim), -1e4, np.float32)]
    for _ in range(60):
        n = int(rng.integers(1, 31))
        out.append((rng.normal(size=(n, obs_dim)) * rng.uniform(0.01, 20)).astype(np.float32))
    return out


@pytest.mark.parametrize("path", MODELS, ids=lambda p: p.name)
def test_committed_models_act_as_predict_bit_for_bit(path: Path):
    env, policy = load_model_case(path, {"max_steps": 40})
    assert policy.fast and isinstance(policy.actor, DeterministicActor)
    model = policy.model
    for batch in _batches(model.observation_space.shape[0]):
        expected, _ = model.predict(batch, deterministic=True)
        got = policy.actor(batch)
        assert got.dtype == expected.dtype == np.float32
        np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("dynamics", ["ideal", "physics"])
def test_fast_and_predict_episodes_are_the_same(dynamics: str):
    """On real observations (normalized as in training), step by step, the two paths agree."""
    env, fast = load_model_case(MODELS[1], {"dynamics": dynamics, "max_steps": 60})
    _, slow = load_model_case(MODELS[1], {"dynamics": dynamics, "max_steps": 60}, fast=False)
    assert fast.fast and not slow.fast
    obs, _ = env.reset(seed=5)
    steps = 0
    while env.agents:
        batch = np.stack([obs[a] for a in env.agents])
        a_fast, a_slow = fast(batch), slow(batch)
        np.testing.assert_array_equal(a_fast, a_slow)
        assert a_fast.dtype == np.float64 and a_fast.shape == (len(env.agents), 2)
        obs, *_ = env.step(dict(zip(env.agents, a_fast, strict=True)))
        steps += 1
    assert steps == 60


@pytest.mark.parametrize("activation", [torch.nn.Tanh, torch.nn.ReLU])
def test_other_mlp_shapes_act_as_predict(activation: type):
    env = make_env(SwarmConfig().with_overrides(n_robots=2, max_steps=5))
    from agents.envs import make_vec_env

    venv = make_vec_env(lambda: make_env(SwarmConfig().with_overrides(n_robots=2,
                                                                       max_steps=5)), n_envs=1)
    model = PPO("MlpPolicy", venv, seed=3, device="cpu",
                policy_kwargs={"activation_fn": activation, "net_arch": [32, 16, 8]})
    actor = DeterministicActor.from_policy(model.policy)
    assert actor is not None and [layer[2] for layer in actor.layers] == [
        activation.__name__] * 3 + [None]
    for batch in _batches(model.observation_space.shape[0], seed=1):
        expected, _ = model.predict(batch, deterministic=True)
        np.testing.assert_array_equal(actor(batch), expected)
    with torch.no_grad():  # outputs far outside [-1, 1]: the clip to the action space acts
        model.policy.action_net.weight.mul_(100.0)
    actor = DeterministicActor.from_policy(model.policy)
    clipped = 0
    for batch in _batches(model.observation_space.shape[0], seed=2):
        expected, _ = model.predict(batch, deterministic=True)
        np.testing.assert_array_equal(actor(batch), expected)
        clipped += int(np.sum(np.abs(expected) == 1.0))
    assert clipped > 100
    venv.close()
    env.close()


def test_unsupported_policies_fall_back_to_predict():
    from agents.envs import make_vec_env

    venv = make_vec_env(lambda: make_env(SwarmConfig().with_overrides(n_robots=2,
                                                                       max_steps=5)), n_envs=1)
    sac = SAC("MlpPolicy", venv, seed=0, device="cpu", learning_starts=0, buffer_size=100)
    assert DeterministicActor.from_policy(sac.policy) is None  # squashed actor: not reproduced
    policy = ModelPolicy(sac, "sac")
    assert not policy.fast
    batch = _batches(sac.observation_space.shape[0])[5]
    expected, _ = sac.predict(batch, deterministic=True)
    np.testing.assert_array_equal(policy(batch), expected.astype(np.float64))
    # a PPO with an extractor other than flatten is not reproduced either
    ppo = PPO("MlpPolicy", venv, device="cpu", policy_kwargs={"net_arch": [8]})
    ppo.policy.pi_features_extractor = torch.nn.Identity()
    assert DeterministicActor.from_policy(ppo.policy) is None
    venv.close()


def test_wrapper_beta_override_retunes_the_action_wrapper():
    env, _ = load_model_case(MODELS[0], {"dynamics": "physics", "dt": 0.5}, beta=0.4)
    assert env.tuning.omega == pytest.approx(0.6) and env.tuning.dt == 0.5
    with pytest.raises(ValueError, match="step 3"):  # the recorded β cannot drive Δt = 0.5
        load_model_case(MODELS[0], {"dynamics": "physics", "dt": 0.5})
