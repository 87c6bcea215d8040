"""The robot-model and sensor seams, each used by two implementations, and the layout."""

from __future__ import annotations

import numpy as np
import pytest

import swarm_env
from baselines.cases import make_policy
from swarm_env import streams
from swarm_env.layout import Field, ObservationLayout
from swarm_env.policy import rollout
from swarm_env.robots import (
    HolonomicModel,
    IdealModel,
    Motion,
    RobotModel,
    register_robot_model,
    robot_models,
)
from swarm_env.sensors import SectorRangeSensor, Sensor


# --- robot models ---------------------------------------------------------------------------
@pytest.mark.parametrize(("dynamics", "cls"), [("ideal", IdealModel), ("physics", HolonomicModel)])
def test_dynamics_selects_a_robot_model(dynamics, cls):
    env = swarm_env.parallel_env(dynamics=dynamics)
    assert type(env.model) is cls and env.world.model is env.model
    assert env.config.robot_model == cls.name
    assert set(robot_models()) >= {"ideal", "holonomic"}


def test_both_models_give_a_motion_through_one_interface():
    cfg = swarm_env.SwarmConfig(n_robots=2)
    u = np.array([[3.0, 0.0], [0.0, -1.5]])
    start = np.array([[0.0, 0.0], [5.0, 5.0]])
    for model in (IdealModel(cfg), HolonomicModel(cfg)):
        records = np.zeros((model.substeps, 3, 2))
        motion = model.motion(u, np.zeros((2, 2)), start, records)
        assert isinstance(motion, Motion)
        np.testing.assert_array_equal(motion.path[0], start)
        assert len(motion.path) in (2, model.substeps + 1)
        np.testing.assert_array_equal(motion.final, u)  # both arrive at the command
        if isinstance(model, IdealModel):
            np.testing.assert_array_equal(motion.path[-1], start + model.dt * u)  # eq. 12
        else:  # inertia: less than Δt·u from rest, acceleration within the bound
            assert 0 < motion.path[-1, 0, 0] < 3.0
            dv = np.diff(np.concatenate([np.zeros((1, 2, 2)), records[:, :2]]), axis=0)
            assert np.hypot(dv[..., 0], dv[..., 1]).max() <= cfg.robot.max_accel * model.h + 1e-12


class HalfSpeed(IdealModel):
    """A test double: a kinematic robot whose motors deliver half the commanded velocity."""

    name = "test_half_speed"

    def motion(self, u, velocity, position, records):  # noqa: ANN001, ANN201
        return super().motion(0.5 * u, velocity, position, records)


def test_a_registered_robot_model_is_selected_by_name():
    register_robot_model(HalfSpeed)
    try:
        env = swarm_env.parallel_env(robot_model="test_half_speed", max_steps=3)
        env.reset(seed=0)
        start = env.world.positions.copy()
        env.step({a: np.array([2.0, 0.0]) for a in env.agents})
        np.testing.assert_allclose(env.world.positions - start, np.tile([1.0, 0.0], (6, 1)))
        np.testing.assert_array_equal(env.last_command, np.tile([2.0, 0.0], (6, 1)))
    finally:
        from swarm_env.robots import _REGISTRY

        _REGISTRY.pop("test_half_speed")


def test_a_robot_model_under_a_taken_name_is_refused_unless_replaced():
    """A subclass that forgot its own ``name`` inherited ``"mecanum"`` and replaced the
    built-in model without a word; an empty name registered too."""
    from swarm_env.robots import _REGISTRY, MecanumModel

    class SoftMecanum(MecanumModel):
        pass

    with pytest.raises(ValueError, match=r"the name 'mecanum' is taken by swarm_env\.robots\."
                       r"mecanum\.MecanumModel; give .*SoftMecanum a name of its own, or "
                       r"register_robot_model\(cls, replace=True\) to replace it"):
        register_robot_model(SoftMecanum)
    assert _REGISTRY["mecanum"] is MecanumModel
    assert register_robot_model(MecanumModel) is MecanumModel  # the same class: no change
    with pytest.raises(ValueError, match=r"Blank\.name must be a non-empty string, got ''"):
        register_robot_model(type("Blank", (IdealModel,), {"name": ""}))
    try:
        register_robot_model(SoftMecanum, replace=True)
        assert _REGISTRY["mecanum"] is SoftMecanum
    finally:
        register_robot_model(MecanumModel, replace=True)
    assert _REGISTRY["mecanum"] is MecanumModel and "" not in _REGISTRY


def test_robot_model_is_abstract():
    with pytest.raises(TypeError):
        RobotModel(swarm_env.SwarmConfig())  # type: ignore[abstract]


# --- sensors --------------------------------------------------------------------------------
class Beacon(Sensor):
    """A test double: a noisy reading of the robot's distance to the origin, and a draw."""

    name = "beacon"

    @property
    def fields(self) -> tuple[Field, ...]:
        return (Field("beacon_range", 1), Field("beacon_draw", 2))

    def measure(self, env, rng):  # noqa: ANN001, ANN201
        p = env.world.positions
        return np.hypot(p[:, 0], p[:, 1]), rng.random((env.n_robots, 2))


def _episode(env, seed, steps=10):  # noqa: ANN001, ANN202
    obs, _ = env.reset(seed=seed)
    out = [np.stack(list(obs.values()))]
    for _ in range(steps):
        obs, *_ = env.step({a: np.array([0.3, 0.05]) for a in env.agents})
        out.append(np.stack([obs[a] for a in env.possible_agents if a in obs]))
    return out


def test_a_sensor_declares_its_fields_and_measures_with_its_own_stream():
    default = swarm_env.parallel_env(max_steps=50)
    extra = swarm_env.parallel_env(sensors=[SectorRangeSensor(), Beacon()], max_steps=50)
    lay = extra.obs_layout
    names = [f.name for f in lay.fields]
    assert names[:11] == [f.name for f in default.obs_layout.fields]
    assert names[11:] == ["beacon_range", "beacon_draw"]
    assert lay["beacon_range"] == slice(37, 38) and lay["beacon_draw"] == slice(38, 40)
    a, b = _episode(default, 3), _episode(extra, 3)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y[:, :37])  # the rest of the episode is unchanged
    for obs in b:  # the beacon's reading of each robot's own position
        np.testing.assert_allclose(obs[:, 37], np.hypot(obs[:, 0], obs[:, 1]), rtol=1e-6)
    # the draws are the beacon's stream for the episode seed, nothing else's
    expected = streams.source_generator(3, "beacon")
    for obs in b:
        np.testing.assert_allclose(obs[:, 38:40], expected.random((6, 2)).astype(np.float32))


def test_policies_read_the_layout_whatever_it_holds():
    """DVC reads its fields by name: an extra sensor block changes none of its commands."""
    default = swarm_env.parallel_env(max_steps=60)
    extra = swarm_env.parallel_env(sensors=[Beacon(), SectorRangeSensor()], max_steps=60)
    assert extra.obs_layout["sector_distance"].start == 16  # the sectors moved
    one = rollout(default, make_policy("adapted_rpso_dvc", default), seed=1)
    two = rollout(extra, make_policy("adapted_rpso_dvc", extra), seed=1)
    assert one.fitness == two.fitness and one.collided == two.collided


def test_a_sensor_that_is_not_a_sensor_is_named():
    with pytest.raises(swarm_env.ConfigError, match="sensors must be Sensor objects, got 'x'"):
        swarm_env.parallel_env(sensors=[SectorRangeSensor(), "x"])


def test_a_given_sector_sensor_sets_the_config_it_runs_on():
    sensor = SectorRangeSensor(2.5, 4, range_noise=0.01, robot_ranges=True)
    env = swarm_env.parallel_env(sensors=[sensor])
    sc = env.config.sensor
    assert (sc.range, sc.n_sectors, sc.range_noise, sc.robot_ranges) == (2.5, 4, 0.01, True)
    default = swarm_env.parallel_env(sensors=[SectorRangeSensor()])
    assert default.config == swarm_env.parallel_env().config


def test_a_sensor_keyword_that_disagrees_with_the_given_sensor_is_refused():
    """Either the keyword or the sensor would be dropped: the env names both instead."""
    with pytest.raises(swarm_env.ConfigError, match=r"range_noise=0.05 disagrees with the "
                       r"SectorRangeSensor given in sensors \(range_noise 0.0\)"):
        swarm_env.parallel_env(sensors=[SectorRangeSensor()], range_noise=0.05)
    with pytest.raises(swarm_env.ConfigError, match=r"sensor_range=5.0 .*\(sensor_range 3.0\)"):
        swarm_env.parallel_env(sensors=[SectorRangeSensor()], sensor_range=5.0)
    with pytest.raises(swarm_env.ConfigError, match="n_sectors=8"):
        swarm_env.parallel_env(sensors=[SectorRangeSensor()], n_sectors=8)
    # keywords that agree (an int for a float included) are fine
    env = swarm_env.parallel_env(sensors=[SectorRangeSensor(2.0, 8)], sensor_range=2,
                                 n_sectors=8, sector_dropout=0)
    assert (env.config.sensor.range, env.config.sensor.n_sectors) == (2.0, 8)


def test_a_sensor_two_envs_are_given_is_copied_for_the_second():
    """A sensor holds its env's course, readings and noise streams: the second env carries a
    copy (``gymnasium.make_vec`` passes the same ``sensors`` list to every copy), and both
    envs sense their own course with their own noise, as separate sensors would."""
    import gymnasium

    def readings(env, seed, steps=4):
        env.reset(seed=seed)
        out = []
        for _ in range(steps):
            env.step({a: np.array([0.5, 0.0]) for a in env.agents})
            out.append(env.sensors[0].readings.distance.copy())
        return out

    sensor = SectorRangeSensor(range_noise=0.1)
    first = swarm_env.parallel_env(sensors=[sensor])
    second = swarm_env.parallel_env(scenario="gap_course", sensors=[sensor])
    assert first.sensors[0] is sensor and second.sensors[0] is not sensor
    alone = [swarm_env.parallel_env(sensors=[SectorRangeSensor(range_noise=0.1)]),
             swarm_env.parallel_env(scenario="gap_course",
                                    sensors=[SectorRangeSensor(range_noise=0.1)])]
    first.reset(seed=3)
    second.reset(seed=4)
    for _ in range(4):  # stepped in turn, as a sync vector env steps its copies
        for env in (first, second):
            env.step({a: np.array([0.5, 0.0]) for a in env.agents})
    got = [env.sensors[0].readings.distance for env in (first, second)]
    want = [readings(env, seed)[-1] for env, seed in zip(alone, (3, 4), strict=True)]
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
    # once the first env is gone, its sensor is free for another one
    del first
    import gc

    gc.collect()
    third = swarm_env.parallel_env(sensors=[sensor])
    assert third.sensors[0] is sensor
    # through Gymnasium: one sensors list for both copies, a sensor of its own in each
    vec = gymnasium.make_vec("swarm_env/SwarmCentral-v0", num_envs=2, vectorization_mode="sync",
                             sensors=[SectorRangeSensor(range_noise=0.1)])
    one, two = (e.unwrapped.swarm for e in vec.envs)
    assert one.sensors[0] is not two.sensors[0]
    vec.close()


@pytest.mark.parametrize("kwargs, message", [
    ({"range": True}, "range must be a number > 0, got True"),
    ({"range": "3"}, "range must be a number > 0, got '3'"),
    ({"n_sectors": 6.0}, "n_sectors must be an integer >= 1, got 6.0"),
])
def test_a_sector_sensor_refuses_what_is_not_its_number(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SectorRangeSensor(**kwargs)
    # NumPy numbers are numbers
    sensor = SectorRangeSensor(np.float64(2.0), np.int64(4))
    assert (sensor.range, sensor.n_sectors) == (2.0, 4) and type(sensor.n_sectors) is int


def test_sensor_names_must_be_unique():
    with pytest.raises(swarm_env.ConfigError, match="beacon"):
        swarm_env.parallel_env(sensors=[Beacon(), Beacon()])


def test_a_sensor_may_not_take_the_name_of_a_scenario_stream():
    """A sensor named ``source_waypoints`` drew the moving source's waypoint stream: its noise
    and the waypoints were the same numbers."""

    class Waypoints(Beacon):
        name = "source_waypoints"

    kw = dict(scenario="moving_source", source_motion="waypoints", source_speed=0.1)
    with pytest.raises(swarm_env.ConfigError, match="a sensor is named 'source_waypoints', the "
                       "name of a random stream of scenario 'moving_source'"):
        swarm_env.parallel_env(sensors=[SectorRangeSensor(), Waypoints()], **kw)
    swarm_env.parallel_env(sensors=[SectorRangeSensor(), Waypoints()])  # no such stream here
    swarm_env.parallel_env(sensors=[SectorRangeSensor(), Beacon()], **kw)


# --- the layout -----------------------------------------------------------------------------
def test_the_layout_is_built_once_from_the_parts():
    env = swarm_env.parallel_env()
    layout = env.obs_layout
    env.reset(seed=0)
    env.reset(seed=1)
    assert env.obs_layout is layout and dict(layout) == dict(swarm_env.observation_layout(6))
    names = [f.name for f in layout.fields]
    expected = ([f.name for f in env.odometry.fields] + [f.name for f in env.model.fields]
                + [f.name for f in env.cost_sensor.fields] + [f.name for f in env.memory.fields]
                + [f.name for s in env.sensors for f in s.fields])
    assert names == expected and layout.dim == env.obs_dim == 37
    assert layout["sectors"] == slice(13, 37)


def test_layout_errors_name_the_field():
    with pytest.raises(ValueError, match="'a' is declared twice"):
        ObservationLayout([Field("a", 1), Field("a", 2)])
    with pytest.raises(ValueError, match="not consecutive"):
        ObservationLayout([Field("a", 1), Field("b", 1), Field("c", 1)], {"g": ("a", "c")})
    with pytest.raises(KeyError, match="no field 'nope'"):
        ObservationLayout([Field("a", 1)])["nope"]
    with pytest.raises(ValueError, match="size"):
        Field("a", 0)


# --- random streams -------------------------------------------------------------------------
def test_the_env_and_the_policy_draw_independent_streams():
    """A policy reset with the env's seed no longer replays the env's start-sampling stream
    (before the fix, the start coordinates reappeared as the policy's r in 19 of 20 seeds)."""
    env = swarm_env.parallel_env()
    policy = make_policy("adapted_rpso_dvc", env)
    for seed in range(20):
        env.reset(seed=seed)
        policy.reset(seed=seed)
        env_draws = streams.generator(streams.root(seed)).random(600)  # the start sampler's
        r = policy.rng.random((3, 6, 2)).ravel()
        assert not np.isin(r, env_draws).any()
        assert not np.isin(env.world.positions.ravel() - env.course.start_center[0],
                           r * env.course.start_size - env.course.start_size / 2).any()


def test_named_streams_are_distinct_and_reproducible():
    draws = {name: streams.source_generator(7, name).random(4).tolist()
             for name in ("odometry", "cost", "sectors", "beacon")}
    draws["policy"] = streams.policy_generator(7).random(4).tolist()
    draws["policy 1"] = streams.policy_generator(7, 1).random(4).tolist()
    draws["env"] = streams.generator(streams.root(7)).random(4).tolist()
    assert len({tuple(v) for v in draws.values()}) == len(draws)
    assert streams.source_generator(7, "beacon").random(4).tolist() == draws["beacon"]
    with pytest.raises(ValueError, match="seed"):
        streams.root(-1)


def test_a_sensor_returning_the_wrong_block_is_named():
    class Broken(Beacon):
        name = "broken"

        def measure(self, env, rng):  # noqa: ANN001, ANN201
            return np.zeros(env.n_robots), np.zeros((env.n_robots, 3))  # beacon_draw is 2 wide

    env = swarm_env.parallel_env(sensors=[SectorRangeSensor(), Broken()])
    with pytest.raises(RuntimeError, match="'beacon_draw'.* 6 x 2 values"):
        env.reset(seed=0)
