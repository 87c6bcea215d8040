"""Imperfect sensing (SPEC section 10.3): range noise, sector dropout, position and cost noise.

Each kind: off at 0 (the default episodes bit for bit), on changes episodes, and draws only
from its own stream (turning one on never changes another's draws or the start positions).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import swarm_env
from swarm_env import ConfigError, streams
from tests import golden

KINDS = {"range_noise": 0.2, "sector_dropout": 0.3, "position_noise": 0.2, "cost_noise": 0.5}


def fingerprint(steps: int = 120, seed: int = 0, **kw: float) -> str:
    """The golden fingerprint (every observation, reward, flag) of a DVC episode."""
    return golden.fingerprint("physics", "dvc", seed, steps, **kw)


@pytest.fixture(scope="module")
def default_print() -> str:
    return fingerprint()


def test_every_option_at_zero_is_the_default_episode(default_print):
    assert fingerprint(**{k: 0.0 for k in KINDS}) == default_print
    for kind in KINDS:
        assert fingerprint(**{kind: 0}) == default_print


@pytest.mark.parametrize("kind", KINDS)
def test_each_kind_changes_episodes_when_on(kind, default_print):
    assert fingerprint(**{kind: KINDS[kind]}) != default_print
    # and the noisy episode is itself deterministic
    assert fingerprint(steps=30, seed=3, **{kind: KINDS[kind]}) == fingerprint(
        steps=30, seed=3, **{kind: KINDS[kind]})


def _draws(env: swarm_env.SwarmEnv, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """What each kind drew at this measurement, read back from the env."""
    lay = env.obs_layout
    rows = np.stack([obs[a] for a in env.possible_agents]).astype(np.float64)
    sensor = env.sensors[0]
    exact, seen = sensor.exact_readings, sensor.readings
    both = exact.present & seen.present
    return {
        "range_noise": np.where(both, seen.distance - exact.distance, np.nan),
        "sector_dropout": exact.present & ~seen.present,
        # float32 observations: compare the measured values to float32 precision
        "position_noise": rows[:, lay["position"]] - env.world.positions,
        "cost_noise": rows[:, lay["cost"]][:, 0] - env.cost,
    }


@pytest.mark.parametrize("kind", KINDS)
def test_a_kind_draws_from_its_own_stream_only(kind):
    """Kind's draws at the first measurement are the same whatever else is on, and no kind
    moves the start positions."""
    base_env = swarm_env.parallel_env()
    base_env.reset(seed=5)
    start = base_env.world.positions.copy()
    alone = swarm_env.parallel_env(**{kind: KINDS[kind]})
    obs, _ = alone.reset(seed=5)
    own = _draws(alone, obs)[kind]
    np.testing.assert_array_equal(alone.world.positions, start)
    everything = swarm_env.parallel_env(**KINDS)
    obs, _ = everything.reset(seed=5)
    np.testing.assert_array_equal(everything.world.positions, start)
    theirs = _draws(everything, obs)[kind]
    if kind == "range_noise":  # compare the sectors the dropout kept
        keep = ~np.isnan(theirs)
        np.testing.assert_array_equal(theirs[keep], own[keep])
        assert keep.sum() > 0
    elif kind == "sector_dropout":
        np.testing.assert_array_equal(theirs, own)
        assert own.any()
    else:
        np.testing.assert_allclose(theirs, own, atol=1e-4)
        assert np.abs(own).max() > 1e-3
    # the other kinds draw nothing when off
    for other in KINDS:
        if other != kind:
            values = _draws(alone, alone._observations(alone._live))[other]
            if other == "sector_dropout":
                assert not values.any()
            elif other == "range_noise":
                np.testing.assert_array_equal(np.nan_to_num(values), 0.0)
            else:
                np.testing.assert_allclose(values, 0.0, atol=1e-4)


def test_kind_streams_are_children_of_the_sensor_stream():
    parent = streams.source_generator(7, "sectors")
    a = streams.kind_generator(parent, "range_noise").random(4)
    parent.random(10)  # the parent's own draws never move a child
    np.testing.assert_array_equal(streams.kind_generator(parent, "range_noise").random(4), a)
    assert not np.array_equal(streams.kind_generator(parent, "dropout").random(4), a)
    with pytest.raises(ValueError, match="non-empty"):
        streams.kind_generator(parent, "")


def test_the_memory_records_the_measured_position():
    env = swarm_env.parallel_env(position_noise=0.3)
    obs, _ = env.reset(seed=2)
    measured = np.stack([obs[a][env.obs_layout["position"]] for a in env.agents])
    np.testing.assert_allclose(env.memory.personal_best, measured, atol=1e-5)
    assert np.abs(env.memory.personal_best - env.world.positions).max() > 0.01


def test_range_noise_keeps_readings_in_range_and_empty_sectors_empty():
    env = swarm_env.parallel_env(range_noise=5.0, n_robots=12)
    env.reset(seed=0)
    sensor = env.sensors[0]
    for _ in range(5):
        env.step({a: np.array([1.0, 0.0]) for a in env.agents})
        rd, ex = sensor.readings, sensor.exact_readings
        assert (rd.distance >= 0).all() and (rd.distance <= sensor.range).all()
        np.testing.assert_array_equal(rd.present, ex.present)
        np.testing.assert_array_equal(rd.distance[~ex.present], sensor.range)


def test_full_dropout_blinds_every_sector():
    env = swarm_env.parallel_env(sector_dropout=1.0, n_robots=12)
    obs, _ = env.reset(seed=0)
    assert env.sensors[0].exact_readings.present.any()
    rd = env.sensors[0].readings
    assert not rd.present.any() and (rd.body == -1).all()
    np.testing.assert_array_equal(rd.distance, env.sensors[0].range)


@pytest.mark.parametrize(("kw", "match"), [({"range_noise": -0.1}, "range_noise"),
                                           ({"sector_dropout": 1.5}, "sector_dropout"),
                                           ({"position_noise": float("nan")}, "position_noise"),
                                           ({"cost_noise": -1}, "cost_noise")])
def test_bad_noise_values_fail_at_construction(kw, match):
    with pytest.raises(ConfigError, match=match):
        swarm_env.parallel_env(**kw)


def test_parallel_api_and_seed_with_every_noise_on():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        parallel_api_test(swarm_env.parallel_env(max_steps=60, **KINDS), num_cycles=80)
        parallel_seed_test(lambda: swarm_env.parallel_env(max_steps=60, **KINDS), num_cycles=60)


def test_noise_options_on_the_command_line():
    from baselines.evaluate import build_parser, config_from_args

    args = build_parser().parse_args(["--out", "x", "--range-noise", "0.1", "--sector-dropout",
                                      "0.2", "--position-noise", "0.3", "--cost-noise", "0.4"])
    env = config_from_args(args).swarm_config().sensor
    assert (env.range_noise, env.sector_dropout, env.position_noise, env.cost_noise) == (
        0.1, 0.2, 0.3, 0.4)
