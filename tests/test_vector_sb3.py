"""The SB3 adapter over the batched env (agents.vec_env): the SuperSuit chain's slots, seeds
and episode ends, and a short real PPO run."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402

from agents.envs import make_env, make_vec_env  # noqa: E402
from agents.vec_env import BatchedVecEnv  # noqa: E402
from swarm_env.config import SwarmConfig  # noqa: E402


def test_slots_equal_the_supersuit_chain_over_a_first_episode() -> None:
    """Same seeds, same actions: the SuperSuit/black-death chain of agents.envs and the
    adapter give the same observations, rewards, dones, terminal observations and
    TimeLimit flags, slot for slot, through the first episode (collisions included)."""
    config = SwarmConfig().with_overrides(max_steps=25)
    ours = BatchedVecEnv(2, max_steps=25)
    theirs = make_vec_env(lambda: make_env(config, wrapper="none"), n_envs=2)
    ours.seed(4)
    theirs.seed(4)
    a, b = ours.reset(), theirs.reset()
    np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(0)
    saw_dead = saw_truncated = False
    first = np.ones(12, dtype=bool)  # slots still in their first episode
    for _ in range(25):
        actions = rng.uniform(-3, 3, (12, 2)).astype(np.float32)
        actions[:6] *= 0.05  # swarm 0 crawls to the time limit, swarm 1 crashes
        actions[6:, 0] += 1.0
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
        first &= ~d1
        np.testing.assert_array_equal(o1[first], o2[first])
        saw_dead |= bool((o1[first] == 0).all(axis=1).any())
        if not first.any():
            break
    assert not first.any() and saw_dead and saw_truncated


def test_seed_applies_at_the_next_reset_per_swarm() -> None:
    vec = BatchedVecEnv(2)
    vec.seed(7)
    first = vec.reset()
    again = BatchedVecEnv(2)
    again.seed(7)
    np.testing.assert_array_equal(again.reset(), first)
    assert [info["seed"] for info in vec.reset_infos[::6]] == [7, 8]
    # a later reset without seed() (a second model.learn()) continues the swarms' seed
    # sequences, as DummyVecEnv's unseeded resets continue their envs' generators
    np.testing.assert_array_equal(vec.reset(), again.reset())
    assert [info["seed"] for info in vec.reset_infos[::6]] == [9, 10]
    with pytest.raises(ValueError, match=r"shape \(12, 2\)"):
        vec.step(np.zeros((6, 2)))


def test_ppo_trains_briefly_on_the_adapter() -> None:
    vec = BatchedVecEnv(2, max_steps=20)
    model = PPO("MlpPolicy", vec, n_steps=16, batch_size=48, n_epochs=1, seed=0,
                device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=2 * 12 * 16)
    assert model.num_timesteps >= 2 * 12 * 16
    after = list(model.policy.parameters())
    assert any(not np.array_equal(x.numpy(), y.detach().numpy())
               for x, y in zip(before, after, strict=True))


def test_final_swarm_metrics_equal_the_supersuit_chains_for_the_goal_scenario() -> None:
    """Every swarm metric at an episode's end (the goal scenario's source_x … arrival_time
    included, None for "not yet") as the SuperSuit chain's BlackDeath reports it."""
    config = SwarmConfig().with_overrides(scenario="goal", max_steps=20)
    ours = BatchedVecEnv(2, scenario="goal", max_steps=20)
    theirs = make_vec_env(lambda: make_env(config, wrapper="none"), n_envs=2)
    ours.seed(1)
    theirs.seed(1)
    ours.reset()
    theirs.reset()
    rng = np.random.default_rng(5)
    ended = 0
    for _ in range(20):
        actions = rng.uniform(-0.5, 0.5, (12, 2)).astype(np.float32)
        _, _, d1, i1 = ours.step(actions)
        _, _, d2, i2 = theirs.step(actions)
        assert (d1 == d2).all()
        for swarm in range(2):
            slot = swarm * 6
            if d1[slot]:
                got = i1[slot]["final_swarm"]
                want = next(i["final_swarm"] for i in i2[slot:slot + 6] if "final_swarm" in i)
                assert got == want and "arrival_time" in got
                ended += 1
        if ended == 2:
            break
    assert ended == 2


def test_the_vecenv_plumbing_acts_on_the_shared_batched_env_once() -> None:
    """Every slot is a robot of one batched env: a method runs once for all (not once per
    slot, nor on all for one slot's index), the per-slot spaces are the slots', and reset
    options (which no slot can take alone) are refused rather than dropped at the reset."""
    vec = BatchedVecEnv(2)
    vec.seed(0)
    vec.reset()
    calls = []
    vec.venv.probe = lambda: calls.append(1) or "ok"
    assert vec.env_method("probe") == ["ok"] * 12 and len(calls) == 1
    with pytest.raises(ValueError, match=r"env_method\('reset'\) with indices=\[5\]: "
                                         r"BatchedVecEnv's 12 slots"):
        vec.env_method("reset", indices=[5])
    with pytest.raises(ValueError, match="indices=0"):
        vec.set_attr("probe", None, indices=0)
    assert vec.get_attr("observation_space", indices=[3]) == [vec.observation_space]
    assert vec.get_attr("action_space")[0].shape == (2,)
    with pytest.raises(ValueError, match="takes no reset options"):
        vec.set_options({"positions": np.zeros((2, 6, 2))})
    vec.set_options(None)
    vec.set_options([{}] * 12)
    vec.reset()
