"""Personal and global bests: monotone and equal to a brute-force recomputation."""

from __future__ import annotations

import numpy as np
import pytest

import swarm_env
from swarm_env.memory import SwarmMemory


def test_memory_update_rules():
    m = SwarmMemory(3)
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    m.reset(pos, np.array([5.0, 4.0, 3.0]))
    assert m.global_best_index == 2 and m.global_best_cost == 3.0
    new = np.array([[0.5, 0.0], [1.5, 0.0], [9.0, 9.0]])
    m.update(new, np.array([4.5, 4.5, 1.0]), operational=np.array([True, True, False]))
    # robot 0 improved; robot 1 got worse (kept); robot 2 is disabled (its contact point ignored)
    np.testing.assert_array_equal(m.personal_best, [[0.5, 0.0], [1.0, 0.0], [2.0, 0.0]])
    np.testing.assert_array_equal(m.personal_best_cost, [4.5, 4.0, 3.0])
    assert m.global_best_cost == 3.0
    # stored by copy: changing the caller's array does not change the memory
    new[0] = 99.0
    assert m.personal_best[0, 0] == 0.5


def test_env_memory_is_monotone_and_matches_brute_force():
    env = swarm_env.parallel_env(max_steps=60, dynamics="ideal")
    obs, _ = env.reset(seed=3)
    lay = env.obs_layout
    rng = np.random.default_rng(0)
    n = env.n_robots
    best_cost = env.cost.copy()
    best_pos = env.world.positions.copy()
    previous = env.memory.personal_best_cost.copy()
    while env.agents:
        actions = {a: rng.uniform(-1.0, 3.0, 2) for a in env.agents}
        obs, *_ = env.step(actions)
        cost, active = env.cost, env.world.active
        better = active & (cost < best_cost)
        best_cost[better] = cost[better]
        best_pos[better] = env.world.positions[better]
        m = env.memory
        assert np.all(m.personal_best_cost <= previous)
        previous = m.personal_best_cost.copy()
        np.testing.assert_array_equal(m.personal_best_cost, best_cost)
        np.testing.assert_array_equal(m.personal_best, best_pos)
        g = int(np.argmin(best_cost))
        np.testing.assert_array_equal(m.global_best, best_pos[g])
        np.testing.assert_allclose(
            np.hypot(*(best_pos - env.course.source).T), best_cost, rtol=1e-12
        )
        for a, o in obs.items():
            i = env.agent_name_mapping[a]
            np.testing.assert_allclose(o[lay["personal_best"]], best_pos[i], rtol=1e-6)
            np.testing.assert_allclose(o[lay["global_best"]], best_pos[g], rtol=1e-6)
    assert n == 6


@pytest.mark.skipif(__import__("swarm_env.memory").memory._update_kernel is None,
                    reason="numba not installed")
def test_compiled_memory_update_matches_numpy():
    """Bests, costs and the global index (ties to the lowest robot) as the NumPy update."""
    rng = np.random.default_rng(4)
    compiled, plain = SwarmMemory(7), SwarmMemory(7)
    start = rng.uniform(0, 5, (7, 2))
    for m in (compiled, plain):
        m.reset(start, np.full(7, 9.0))
    for _ in range(200):
        positions = rng.uniform(0, 5, (7, 2))
        costs = rng.choice([1.0, 2.0, 3.0, 8.5, 9.0], 7)  # ties, repeats, no improvement
        operational = rng.uniform(size=7) < 0.7
        compiled.update(positions, costs, operational)
        plain._update_numpy(positions, costs, operational)
        assert np.array_equal(compiled.personal_best, plain.personal_best)
        assert np.array_equal(compiled.personal_best_cost, plain.personal_best_cost)
        assert compiled.global_best_index == plain.global_best_index
        assert np.array_equal(compiled.global_best, plain.global_best)
        assert compiled.global_best_cost == plain.global_best_cost
