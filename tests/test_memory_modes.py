"""Memory modes and communication (:mod:`swarm_env.memory`): decay (λ), limited range r_c and
delay k; their neutral settings reproduce the default episodes bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import swarm_env
from swarm_env.config import ConfigError, MemoryConfig, SwarmConfig
from swarm_env.memory import SwarmMemory
from tests.test_moving_source import fingerprint

MOVING = dict(scenario="moving_source", source_motion="linear", source_speed=0.1,
              dynamics="ideal")


def test_decay_with_zero_lambda_equals_static():
    static = fingerprint(**MOVING)
    assert fingerprint(**MOVING, memory="decay", memory_decay=0.0) == static
    assert fingerprint(**MOVING, memory="decay", memory_decay=0.05) != static  # it can fail


def test_decay_grows_every_stored_cost_by_exp_lambda_dt():
    mem = SwarmMemory(3, config=MemoryConfig(mode="decay", decay=0.1), dt=0.5)
    x = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    mem.reset(x, np.array([4.0, 2.0, 3.0]))
    g = math.exp(0.1 * 0.5)
    # no robot measures anything better: every stored cost grows by e^(λΔt)
    mem.update(x + 5, np.array([100.0, 100.0, 100.0]), np.ones(3, bool))
    np.testing.assert_allclose(mem.personal_best_cost, np.array([4.0, 2.0, 3.0]) * g)
    np.testing.assert_array_equal(mem.personal_best, x)
    assert mem.global_best_cost == pytest.approx(2.0 * g)
    # a stale best loses to a fresh, worse-than-stored-originally measurement once aged enough
    for _ in range(20):
        mem.update(x + 5, np.array([5.0, 100.0, 100.0]), np.ones(3, bool))
    assert mem.personal_best_cost[0] == 5.0  # aged past 5, so re-measured every step since
    np.testing.assert_array_equal(mem.personal_best[0], x[0] + 5)
    # a disabled robot's best only ages: it never records
    mem.update(x - 5, np.zeros(3), np.array([False, True, True]))
    np.testing.assert_array_equal(mem.personal_best[0], x[0] + 5)
    assert mem.observe()[3][0, 0] == 0.0  # everyone received the fresh zero


def test_static_memory_never_ages():
    mem = SwarmMemory(2)
    x = np.zeros((2, 2))
    mem.reset(x, np.array([1.0, 2.0]))
    for _ in range(5):
        mem.update(x + 1, np.array([3.0, 3.0]), np.ones(2, bool))
    np.testing.assert_array_equal(mem.personal_best_cost, [1.0, 2.0])


def test_comm_range_larger_than_the_course_equals_unlimited():
    default = fingerprint(dynamics="ideal")
    assert fingerprint(dynamics="ideal", comm_range=1000.0) == default
    assert fingerprint(**MOVING, memory="decay", memory_decay=0.01, comm_range=1000.0) == \
        fingerprint(**MOVING, memory="decay", memory_decay=0.01)
    assert fingerprint(dynamics="ideal", comm_range=3.0) != default  # the test can fail


def _brute_force(best, cost, where, r_c):
    n = len(cost)
    out = np.zeros((n, 2))
    out_cost = np.zeros(n)
    for i in range(n):
        heard = [j for j in range(n) if np.hypot(*(where[i] - where[j])) <= r_c]
        j = min(heard, key=lambda j: (cost[j], j))
        out[i], out_cost[i] = best[j], cost[j]
    return out, out_cost


def test_limited_range_takes_the_best_personal_best_within_range():
    rng = np.random.default_rng(0)
    n = 12
    mem = SwarmMemory(n, config=MemoryConfig(comm_range=4.0))
    where = rng.uniform(0, 12, (n, 2))
    costs = rng.uniform(0, 10, n)
    costs[3] = costs[5]  # a tie: the lower index wins, as eq. 5's argmin
    mem.reset(where, costs, where)
    for _ in range(5):
        step = where + rng.normal(0, 1, (n, 2))
        mem.update(step, rng.uniform(0, 10, n), rng.uniform(size=n) < 0.8, step)
        want, want_cost = _brute_force(mem.personal_best, mem.personal_best_cost, step, 4.0)
        _, _, got, got_cost = mem.observe()
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(got_cost[:, 0], want_cost)
    # the swarm's own best stays the whole swarm's (the renderer's)
    assert mem.global_best_cost == mem.personal_best_cost.min()


def test_range_zero_leaves_each_robot_its_own_best():
    mem = SwarmMemory(4, config=MemoryConfig(comm_range=0.0))
    x = np.arange(8.0).reshape(4, 2)
    mem.reset(x, np.array([4.0, 3.0, 2.0, 1.0]), x)
    _, _, got, got_cost = mem.observe()
    np.testing.assert_array_equal(got, x)
    np.testing.assert_array_equal(got_cost[:, 0], [4.0, 3.0, 2.0, 1.0])


def test_a_delay_of_k_steps_delivers_the_others_bests_k_steps_late():
    k = 3
    mem = SwarmMemory(2, config=MemoryConfig(comm_delay=k))
    x = np.array([[0.0, 0.0], [10.0, 0.0]])
    mem.reset(x, np.array([5.0, 5.0]), x)
    news = np.array([[1.0, 1.0], [11.0, 0.0]])
    received = []
    for step in range(1, 7):
        # robot 1 finds cost 1 at step 1; robot 0 never improves
        mem.update(news, np.array([9.0, 1.0 if step == 1 else 9.0]), np.ones(2, bool), news)
        received.append(mem.observe()[2][0].copy())
    # robot 0 knows only its own best until step k, then robot 1's step-0 best (cost 5 ties
    # its own: the lower index, its own), and robot 1's step-1 find at step k + 1
    for step in range(1, k + 1):
        np.testing.assert_array_equal(received[step - 1], x[0])
    np.testing.assert_array_equal(received[k], news[1])  # sent at step 1, arrived at 1 + k
    np.testing.assert_array_equal(mem.observe()[2][1], news[1])  # its own: at once


def test_delay_ages_received_costs_like_the_own():
    mem = SwarmMemory(2, config=MemoryConfig(mode="decay", decay=0.1, comm_delay=2), dt=1.0)
    x = np.array([[0.0, 0.0], [1.0, 0.0]])
    mem.reset(x, np.array([3.0, 1.0]), x)
    for _ in range(2):
        mem.update(x, np.array([50.0, 50.0]), np.ones(2, bool), x)
    # robot 0 now receives robot 1's step-0 best, aged twice: 1·e^(0.2), its own 3·e^(0.2)
    cost = mem.observe()[3][0, 0]
    assert cost == pytest.approx(math.exp(0.2))
    assert cost == pytest.approx(mem.personal_best_cost[1])


def test_memory_options_are_validated_and_flat():
    cfg = SwarmConfig().with_overrides(memory="decay", memory_decay=0.02, comm_range=8.0,
                                       comm_delay=2)
    assert cfg.memory == MemoryConfig("decay", 0.02, 8.0, 2)
    assert SwarmConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ConfigError, match="memory='decay'"):
        SwarmConfig().with_overrides(memory_decay=0.1)
    with pytest.raises(ConfigError, match="mode"):
        SwarmConfig().with_overrides(memory="forget")
    with pytest.raises(ConfigError, match="comm_delay"):
        SwarmConfig().with_overrides(comm_delay=-1)
    with pytest.raises(ConfigError, match="comm_range"):
        SwarmConfig().with_overrides(comm_range=-2.0)


def test_decay_refuses_what_its_ageing_cannot_handle():
    """Ageing multiplies a cost by e^(λΔt): a noisy reading below 0 would grow more attractive
    (measured: one robot at the source, λ = 0.05, σ = 0.5, a best of −13.9 after 60 steps),
    and a delay k raises the factor to e^(λkΔt), which must not overflow."""
    with pytest.raises(ConfigError, match=r"mode='decay' \(memory_decay=0.05\) with "
                                          r"SensorConfig.cost_noise=0.5"):
        SwarmConfig().with_overrides(memory="decay", memory_decay=0.05, cost_noise=0.5)
    # λ = 0 is the static memory exactly: noise is fine there, as with the static memory
    SwarmConfig().with_overrides(memory="decay", memory_decay=0.0, cost_noise=0.5)
    SwarmConfig().with_overrides(cost_noise=0.5)
    with pytest.raises(ConfigError, match=r"comm_delay=800: a delayed cost's growth "
                                          r"e\^\(decay·dt·comm_delay\) = e\^800 overflows"):
        SwarmConfig().with_overrides(memory="decay", memory_decay=1.0, comm_delay=800)
    cfg = SwarmConfig().with_overrides(memory="decay", memory_decay=1.0, comm_delay=700)
    SwarmMemory(6, config=cfg.memory, dt=cfg.episode.dt)  # e^700 is a float


def test_the_command_line_spells_them_with_dashes():
    from baselines.evaluate import build_parser, config_from_args

    args = build_parser().parse_args([
        "--out", "x", "--scenario", "moving_source", "--source-motion", "waypoints",
        "--source-speed", "0.05", "--memory", "decay", "--memory-decay", "0.01",
        "--comm-range", "6", "--comm-delay", "2"])
    env = config_from_args(args).env
    assert env == {"scenario": "moving_source", "source_motion": "waypoints",
                   "source_speed": 0.05, "memory": "decay", "memory_decay": 0.01,
                   "comm_range": 6.0, "comm_delay": 2}


def test_memory_draws_no_random_numbers():
    """Range and delay are deterministic: the start and policy streams are unchanged."""
    a = swarm_env.parallel_env(comm_range=3.0, comm_delay=2)
    b = swarm_env.parallel_env()
    a.reset(seed=4)
    b.reset(seed=4)
    np.testing.assert_array_equal(a.world.positions, b.world.positions)


def test_parallel_api_and_seed_tests_with_limited_communication():
    kw = dict(comm_range=5.0, comm_delay=2, memory="decay", memory_decay=0.02, max_steps=40)
    parallel_api_test(swarm_env.parallel_env(**kw), num_cycles=50)
    parallel_seed_test(lambda: swarm_env.parallel_env(**kw))


def test_evaluate_runs_every_case_with_limited_communication(tmp_path):
    from baselines.cases import ALL_CASES
    from baselines.evaluate import main

    assert main(["--out", str(tmp_path), "--comm-range", "5", "--comm-delay", "1",
                 "--repeats", "1", "--max-steps", "15", "--workers", "1", "--no-plots",
                 "--quiet", "--cases", ",".join(ALL_CASES)]) == 0


def test_the_comms_study_writes_its_outputs(tmp_path):
    from baselines.study_comms import comms_study

    rows = comms_study(tmp_path, repeats=1, cases=("adapted_rpso_dvc",), ranges=(None, 3.0),
                       delays=(0,), env={"max_steps": 20})
    assert [r["comm_range"] for r in rows] == ["∞", "3"]
    for name in ("episodes.csv", "summary.csv", "comms.png", "results.md"):
        assert (tmp_path / name).stat().st_size > 0
