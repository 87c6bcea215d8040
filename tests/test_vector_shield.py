"""BatchedSafetyShield: the single SafetyShield's decisions and episodes, bit for bit, for B
envs at once (fast path and loop fallback, both modes, automatic resets), composed under
BatchedVelocityBounds as the single wrappers compose; bad input named."""

from __future__ import annotations

import copy

import numpy as np
import pytest

import swarm_env
from swarm_env.sensors import SectorRangeSensor
from swarm_env.vector import (
    BatchedFallbackWarning,
    BatchedSafetyShield,
    BatchedSwarmEnv,
    BatchedVelocityBounds,
)
from swarm_env.wrappers import SafetyShield, VelocityBounds
from tests.test_vector import _restart_single, _step_single

B, N = 3, 6


class OwnSectors(SectorRangeSensor):
    """The default sensor under another class: off the batched fast path (loop fallback)."""


def _pairs(kw: dict, bounds: bool, autoreset: str = "next_step"
           ) -> tuple[object, list[object]]:
    batched = BatchedSafetyShield(BatchedSwarmEnv(B, autoreset_mode=autoreset, **kw))
    singles = [SafetyShield(swarm_env.parallel_env(**copy.deepcopy(kw))) for _ in range(B)]
    if bounds:
        batched = BatchedVelocityBounds(batched, mode="pso")
        singles = [VelocityBounds(s, mode="pso") for s in singles]
    return batched, singles


@pytest.mark.filterwarnings("ignore::swarm_env.vector.BatchedFallbackWarning")  # the loop case
@pytest.mark.parametrize("bounds", [False, True], ids=["shield", "bounds+shield"])
@pytest.mark.parametrize(("kw", "fast"), [
    ({"dynamics": "ideal"}, True),
    ({"dynamics": "physics"}, True),
    ({"dynamics": "physics", "range_noise": 0.01, "position_noise": 0.01}, True),
    ({"dynamics": "physics", "sensors": "own"}, False),
], ids=["ideal", "physics", "physics-noise", "physics-loop-fallback"])
def test_batched_shield_equals_the_single_shield(kw: dict, fast: bool, bounds: bool) -> None:
    """Random actions (most robots scaled) through two episodes per env with the automatic
    reset: every observation, reward, end and shield report equals the single shield's."""
    kw = {**kw, "max_steps": 40}
    if kw.pop("sensors", None) is not None:  # a sensor the fast path does not take
        kw["sensors"] = [OwnSectors()]
    batched, singles = _pairs(kw, bounds)
    assert batched.fast is fast
    noisy = "range_noise" in kw
    obs, info = batched.reset(seed=20)
    for b, env in enumerate(singles):
        o, _ = env.reset(seed=20 + b)
        np.testing.assert_array_equal(obs[b], np.stack([o[a] for a in env.possible_agents]))
    rng = np.random.default_rng(3)
    episode = np.zeros(B, dtype=int)
    scaled = 0
    high = 1.6 if bounds else 3.0
    while episode.min() < 2:
        actions = rng.uniform(-high, high, (B, N, 2))
        obs, rewards, terms, truncs, info = batched.step(actions)
        report = info["safety_shield"]
        for b, env in enumerate(singles):
            if not info["acted"][b].any():  # next_step: env b restarts in this call
                _restart_single(env, obs[b], 20 + b + episode[b] * B)
                assert not report["intervened"][b].any()
                continue
            pairs, (o, r, te, tr, inf) = _step_single(env, actions[b])
            for a, i in pairs:
                single = inf[a]["safety_shield"]
                assert report["intervened"][b, i] == single["intervened"]
                assert report["scale"][b, i] == single["scale"]
                assert report["change"][b, i] == single["change"]
                assert report["infeasible"][b, i] == single["infeasible"]
                assert noisy or not single["infeasible"]
                scaled += single["intervened"]
                assert rewards[b, i] == r[a] and terms[b, i] == te[a] and truncs[b, i] == tr[a]
                assert noisy or not te[a]  # behind the shield nothing collides, unless
                # range noise breaks the proof's exact-sensing assumption
                np.testing.assert_array_equal(obs[b, i], o[a])
            if info["episode_over"][b]:
                episode[b] += 1
    assert scaled > 50


def test_batched_shield_checks_model_and_actions() -> None:
    with pytest.warns(BatchedFallbackWarning), pytest.raises(ValueError, match="mecanum"):
        BatchedSafetyShield(BatchedSwarmEnv(2, robot_model="mecanum"))
    with pytest.raises(ValueError, match="BatchedSwarmEnv"):
        BatchedSafetyShield(swarm_env.parallel_env())
    with pytest.raises(ValueError, match="margin"):
        BatchedSafetyShield(BatchedSwarmEnv(2), margin=0.0)
    env = BatchedSafetyShield(BatchedSwarmEnv(2))
    env.reset(seed=0)
    bad = np.zeros((2, N, 2))
    bad[1, 4, 0] = np.nan
    with pytest.raises(ValueError, match=r"env 1, robot_4"):
        env.step(bad)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((2, N)))
    _, _, _, _, info = env.step(np.zeros((2, N, 2)))  # standing still is safe: untouched
    assert not info["safety_shield"]["intervened"].any()
    assert (info["safety_shield"]["scale"] == 1.0).all()
