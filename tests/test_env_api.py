"""The PettingZoo API, determinism, observations, rewards, infos and bad input."""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import json  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test  # noqa: E402

import swarm_env  # noqa: E402
from swarm_env import ConfigError, SwarmConfig  # noqa: E402
from swarm_env.course import Course  # noqa: E402

SMALL = {"n_robots": 2, "max_steps": 40, "layer_x": (6.0, 9.0), "layer_counts": (3, 4)}
CONFIGS = {"default": {}, "small": SMALL}


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        yield


@pytest.mark.parametrize("name", CONFIGS)
def test_parallel_api(name):
    parallel_api_test(swarm_env.parallel_env(**CONFIGS[name]), num_cycles=300)


@pytest.mark.parametrize("name", CONFIGS)
@pytest.mark.parametrize("dynamics", ["ideal", "physics"])
def test_parallel_seed(name, dynamics):
    parallel_seed_test(
        lambda: swarm_env.parallel_env(dynamics=dynamics, **CONFIGS[name]), num_cycles=100
    )


@pytest.mark.parametrize("name", CONFIGS)
def test_aec_api(name):
    api_test(swarm_env.env(**CONFIGS[name]), num_cycles=300)


@pytest.mark.parametrize("name", CONFIGS)
def test_render(name):
    render_test(lambda render_mode: swarm_env.env(render_mode=render_mode, **CONFIGS[name]))


def test_entry_points_and_metadata():
    env = swarm_env.parallel_env()
    assert env.metadata["name"] == "swarm_v0"
    assert set(env.metadata["render_modes"]) == {"human", "rgb_array"}
    assert env.metadata["render_fps"] > 0
    assert env.possible_agents == [f"robot_{i}" for i in range(6)]
    from swarm_env import swarm_v0

    assert isinstance(swarm_v0.raw_env(), swarm_env.SwarmEnv)
    aec = swarm_v0.env(n_robots=3)
    aec.reset(seed=0)
    assert aec.agents == ["robot_0", "robot_1", "robot_2"]


def test_pettingzoo_registry():
    import pettingzoo

    if not hasattr(pettingzoo, "make"):
        pytest.skip("this PettingZoo has no registry")
    par = pettingzoo.make("parallel", swarm_env.REGISTRY_ID, n_robots=3)
    assert isinstance(par, swarm_env.SwarmEnv) and par.n_robots == 3
    aec = pettingzoo.make("aec", swarm_env.REGISTRY_ID, n_robots=2)
    aec.reset(seed=1)
    assert aec.agents == ["robot_0", "robot_1"]


def test_observation_layout_names_and_contents():
    env = swarm_env.parallel_env(dynamics="ideal")
    obs, infos = env.reset(seed=5)
    lay = env.obs_layout
    for name in ("position", "velocity", "last_command", "cost", "personal_best",
                 "global_best", "sectors"):
        assert name in lay
    assert env.obs_dim == 37 == lay["sectors"].stop
    assert lay["sectors"] == slice(lay["sector_distance"].start, lay["sector_present"].stop)
    o = obs["robot_2"]
    assert o.dtype == np.float32 and o.shape == (37,)
    np.testing.assert_allclose(o[lay["position"]], env.world.positions[2], rtol=1e-6)
    assert o[lay["cost"]][0] == pytest.approx(np.hypot(*(env.world.positions[2] - (60, 0))),
                                              rel=1e-6)
    np.testing.assert_array_equal(o[lay["velocity"]], [0, 0])
    obs, *_ = env.step({a: np.array([0.5, 0.0]) for a in env.agents})
    o = obs["robot_2"]
    np.testing.assert_allclose(o[lay["last_command"]], [0.5, 0.0])
    np.testing.assert_allclose(o[lay["velocity"]], [0.5, 0.0])
    readings = env.readings
    np.testing.assert_allclose(o[lay["sector_distance"]], readings.distance[2], rtol=1e-6)
    np.testing.assert_allclose(o[lay["sector_direction"]], readings.direction[2].ravel(),
                               atol=1e-6)
    np.testing.assert_array_equal(o[lay["sector_present"]], readings.present[2])
    # observations handed out are not overwritten by later steps
    kept = obs["robot_2"].copy()
    env.step({a: np.array([0.5, 0.1]) for a in env.agents})
    np.testing.assert_array_equal(obs["robot_2"], kept)


def test_rewards_terminations_truncation_infos():
    env = swarm_env.parallel_env(n_robots=2, course=[[6.0, 0.0, 0.5]], max_steps=5,
                                 dynamics="ideal", collision_penalty=10.0)
    env.reset(seed=0, options={"positions": [[0.0, 0.0], [0.0, 4.0]]})
    cost0 = env.cost.copy()
    _, rew, term, trunc, infos = env.step({"robot_0": np.array([2.0, 0.0]),
                                           "robot_1": np.array([1.0, 0.0])})
    assert rew["robot_0"] == pytest.approx(cost0[0] - env.cost[0])
    assert rew["robot_1"] == pytest.approx(cost0[1] - env.cost[1])
    assert not any(term.values()) and not any(trunc.values())
    assert infos["robot_0"]["swarm"]["fitness"] == pytest.approx(env.world.positions[:, 0].mean())
    before = env.cost.copy()
    _, rew, term, trunc, infos = env.step({"robot_0": np.array([3.0, 0.0]),
                                           "robot_1": np.array([1.0, 0.0])})
    assert term == {"robot_0": True, "robot_1": False}
    assert infos["robot_0"]["collided"] and not infos["robot_1"]["collided"]
    assert rew["robot_0"] == pytest.approx(before[0] - env.cost[0] - 10.0)
    assert env.agents == ["robot_1"]
    assert env.swarm_metrics().n_collided == 1
    for _ in range(3):
        _, _, term, trunc, _ = env.step({"robot_1": np.array([0.0, 0.0])})
    assert trunc == {"robot_1": True} and term == {"robot_1": False}
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_observations_before_the_first_reset_say_so():
    env = swarm_env.parallel_env()
    for read in (env.state, env.observation_array):
        with pytest.raises(RuntimeError, match=r"once the env is reset: call reset\(\) first"):
            read()
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    env.reset(seed=0)
    assert env.state().shape == (env.n_robots * env.obs_dim,)


def test_swarm_metrics():
    env = swarm_env.parallel_env(n_robots=2, course=[], max_steps=5, dynamics="ideal",
                                 layer_x=(1.0, 3.0, 5.0), layer_counts=(0, 0, 0))
    env.reset(seed=0, options={"positions": [[0.0, 0.0], [4.0, 4.0]]})
    m = env.swarm_metrics()
    assert m.fitness == pytest.approx(2.0)
    assert m.layers_passed == 1  # the layer at x = 1 lies behind x = 2
    assert m.n_collided == 0 and m.n_operational == 2 and m.collided_fraction == 0.0


# --- determinism --------------------------------------------------------------------------
def run_episode(seed, dynamics, steps=60, **kw):
    env = swarm_env.parallel_env(dynamics=dynamics, max_steps=steps, **kw)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    trace = [np.stack([obs[a] for a in env.agents])]
    while env.agents:
        obs, rew, *_ = env.step({a: rng.uniform(-1.0, 3.0, 2) for a in env.agents})
        trace.append(np.concatenate([np.stack(list(obs.values())).ravel(),
                                     np.array(list(rew.values()))]))
    return trace, env.world.positions.copy()


@pytest.mark.parametrize("dynamics", ["ideal", "physics"])
def test_same_seed_same_episode_bit_for_bit(dynamics):
    a, pa = run_episode(7, dynamics)
    b, pb = run_episode(7, dynamics)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)
    assert np.array_equal(pa, pb)
    c, pc = run_episode(8, dynamics)
    assert not np.array_equal(pa, pc)


@pytest.mark.parametrize("dynamics", ["ideal", "physics"])
def test_an_episode_does_not_depend_on_the_episodes_before_it(dynamics):
    # a reused env (robots collided and froze in earlier episodes) plays seed 7 exactly as a
    # fresh env does
    used = swarm_env.parallel_env(dynamics=dynamics, max_steps=60)
    rng = np.random.default_rng(0)
    for seed in (3, 4):
        used.reset(seed=seed)
        while used.agents:
            used.step({a: rng.uniform(-1.0, 3.0, 2) for a in used.agents})
    assert used.swarm_metrics().n_collided > 0
    traces = []
    for env in (used, swarm_env.parallel_env(dynamics=dynamics, max_steps=60)):
        obs, _ = env.reset(seed=7)
        actions_rng = np.random.default_rng(7)
        trace = [np.stack(list(obs.values()))]
        while env.agents:
            obs, rew, *_ = env.step({a: actions_rng.uniform(-1.0, 3.0, 2) for a in env.agents})
            trace.append(np.concatenate([np.stack(list(obs.values())).ravel(),
                                         np.array(list(rew.values()))]))
        traces.append((trace, env.world.positions.copy()))
    (a, pa), (b, pb) = traces
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert np.array_equal(pa, pb)


def test_reset_again_reproduces_the_episode_and_course_seed_changes_course():
    env = swarm_env.parallel_env(dynamics="physics", max_steps=30)
    first = env.reset(seed=11)[0]
    env.step({a: np.array([1.0, 0.2]) for a in env.agents})
    again = env.reset(seed=11)[0]
    for a in first:
        assert np.array_equal(first[a], again[a])
    c0 = swarm_env.parallel_env(course_seed=0).course.obstacles
    c0b = swarm_env.parallel_env(course_seed=0).course.obstacles
    c1 = swarm_env.parallel_env(course_seed=1).course.obstacles
    assert np.array_equal(c0, c0b) and not np.array_equal(c0, c1)


def test_start_positions_are_separated_and_inside_the_square():
    env = swarm_env.parallel_env()
    for seed in range(20):
        env.reset(seed=seed)
        p = env.world.positions
        assert np.all(np.abs(p) <= 2.0)
        d = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))
        assert d[~np.eye(6, dtype=bool)].min() >= 2.0


# --- bad input ------------------------------------------------------------------------------
@pytest.fixture
def env():
    e = swarm_env.parallel_env(n_robots=3, max_steps=10)
    e.reset(seed=0)
    return e


def ok(env, **extra):
    actions = {a: np.zeros(2) for a in env.agents}
    actions.update(extra)
    return actions


@pytest.mark.parametrize("bad", [np.array([np.nan, 0.0]), np.array([0.0, np.inf]),
                                 [-np.inf, 1.0]])
def test_non_finite_action_names_agent_and_value(env, bad):
    with pytest.raises(ValueError, match=r"robot_1.*finite"):
        env.step(ok(env, robot_1=bad))


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((2, 1)), 1.0, np.zeros((1, 2))])
def test_wrong_shape_action(env, bad):
    with pytest.raises(ValueError, match=r"robot_2.*shape"):
        env.step(ok(env, robot_2=bad))


@pytest.mark.parametrize("bad", ["fast", ["1.0", "0.5"], np.array([1 + 2j, 0.0]),
                                 [None, 1.0]])
def test_an_action_that_is_not_real_numbers_is_named(env, bad):
    """Strings that float() would parse and complex numbers (whose imaginary part a cast
    drops) are not commands; integers (bools among them, as in NumPy) are."""
    with pytest.raises(ValueError, match="action for 'robot_0' must be real numbers"):
        env.step(ok(env, robot_0=bad))
    env.step(ok(env, robot_0=np.array([1, 0])))
    env.step(ok(env, robot_0=np.array([True, False])))
    env.step(ok(env, robot_0=np.array([1.0, 0.0], dtype=np.float32)))


def test_unknown_agent(env):
    with pytest.raises(KeyError, match="robot_9"):
        env.step(ok(env, robot_9=np.zeros(2)))


def test_missing_action(env):
    actions = ok(env)
    del actions["robot_1"]
    with pytest.raises(KeyError, match="robot_1"):
        env.step(actions)


def test_action_for_terminated_agent():
    e = swarm_env.parallel_env(n_robots=2, course=[[3.0, 0.0, 0.5]], dynamics="ideal")
    e.reset(seed=0, options={"positions": [[0.0, 0.0], [0.0, 4.0]]})
    e.step({"robot_0": np.array([3.0, 0.0]), "robot_1": np.zeros(2)})
    assert "robot_0" not in e.agents
    with pytest.raises(ValueError, match="robot_0.*no longer live"):
        e.step({"robot_0": np.zeros(2), "robot_1": np.zeros(2)})


def test_actions_not_a_dict(env):
    with pytest.raises(TypeError, match="dict"):
        env.step([np.zeros(2)] * 3)


def test_out_of_box_finite_actions_are_saturated_not_rejected(env):
    env.step(ok(env, robot_0=np.array([1e6, 0.0])))
    assert np.hypot(*env.last_command[0]) == pytest.approx(3.0)


def test_step_before_reset_says_so():
    env = swarm_env.parallel_env(n_robots=2, max_steps=2)
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\)"):
        env.step({})
    env.reset(seed=0)
    while env.agents:
        env.step({a: np.zeros(2) for a in env.agents})
    with pytest.raises(RuntimeError, match="step\\(\\) called on a finished episode"):
        env.step({})


def test_bad_reset_positions():
    e = swarm_env.parallel_env(n_robots=2, course=[[3.0, 0.0, 0.5]])
    with pytest.raises(ValueError, match="shape|array"):
        e.reset(options={"positions": [[0.0, 0.0]]})
    with pytest.raises(ValueError, match="robot 1.*overlaps"):
        e.reset(options={"positions": [[0.0, 0.0], [3.2, 0.0]]})
    c = e.course
    for outside in ([c.x_min - 5.0, 0.0], [c.x_max + 5.0, 0.0], [10.0, c.half_height + 2.0],
                    [10.0, -c.half_height - 0.2], [c.x_min + 0.2, 0.0]):
        with pytest.raises(ValueError, match=r"robot 1 at .* not inside the walls"):
            e.reset(options={"positions": [[0.0, 0.0], outside]})
    # touching is a contact (a free distance of at most 1e-9 m): the robot counted as collided
    # on its first step even when it drove away, so it is refused; a hair off is a start
    for touching in ([c.x_min + 0.5, 0.0], [1.0, 0.0], [2.0, 0.0]):
        with pytest.raises(ValueError, match=r"robot \d at .* touches a body \(free distance "
                           r"0 m; a contact is a free distance of at most 1e-09 m"):
            e.reset(options={"positions": [[0.0, 0.0], touching]})
    e.reset(options={"positions": [[0.0, 0.0], [c.x_min + 0.5 + 1e-6, 0.0]]})
    _, _, terminations, _, _ = e.step({"robot_0": np.zeros(2), "robot_1": np.array([3.0, 0.0])})
    assert not any(terminations.values())  # it drives away from the wall
    with pytest.raises(ValueError, match=r"options\['positions'\] must be .* got 'abc'"):
        e.reset(options={"positions": "abc"})
    with pytest.raises(ValueError, match="reset options must be a dict .* got 'positions'"):
        e.reset(options="positions")


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"radius": -0.5}, "radius"),
        ({"radius": 0.0}, "radius"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -1.0}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"max_steps": 0}, "max_steps"),
        ({"max_steps": 2.5}, "max_steps"),
        ({"n_robots": 0}, "n_robots"),
        ({"n_robots": 10, "course": [[30.0, 0.0, 0.5]]}, "n_robots"),  # a given course: no growth
        ({"scenario": "no_such_scenario"}, "scenario"),
        ({"robot_model": "ideal"}, "model"),  # the kinematic model is dynamics="ideal"
        ({"robot_model": "warp"}, "model"),
        ({"dynamics": "magic"}, "dynamics"),
        ({"physics_dt": 0.3}, "physics_dt"),  # does not divide Δt = 1
        ({"physics_dt": 0.25, "max_speed": 3.0}, "physics_dt"),  # 2·3·0.25 ≥ 1: could tunnel
        ({"max_speed": 0.0}, "max_speed"),
        ({"max_accel": -1.0}, "max_accel"),
        ({"sensor_range": 0.0}, "range"),
        ({"n_sectors": 0}, "n_sectors"),
        ({"layer_counts": (5, 5)}, "layer_counts"),  # length differs from layer_x
        ({"layer_counts": (5, 5, 6, 6, 7, 8, 9, 10, 30)}, "layer_counts"),  # gaps < 1.2 m
        ({"x_max": -10.0}, "x_max"),
        ({"start_min_separation": 0.5}, "start_min_separation"),
        ({"course_seed": -1}, "seed"),
        ({"no_such_field": 1}, "no_such_field"),
        # a number as a string or a bool is not a number (float() would take both)
        ({"max_speed": "3"}, "max_speed must be a number, got '3'"),
        ({"collision_penalty": "10"}, "collision_penalty must be a number"),
        ({"dt": True}, "dt must be a number, got True"),
        ({"comm_range": True}, "comm_range must be a number"),
        ({"x_min": "-6"}, "x_min must be a number"),
        ({"jitter_y_fraction": 0.6}, "jitter_y_fraction must be <= 0.5"),
        ({"course": [[1000.0, 0.0, 1.0]]}, r"centre \(1000.0, 0.0, 1.0\) lies outside the walls"),
        ({"course": [[1.0, 2.0]]}, r"obstacles must be \(x, y, radius\) triples.*\(1, 2\)"),
        ({"course": 5}, r"obstacles must be \(x, y, radius\) triples"),
        ({"seed": 3, "course_seed": 4}, "seed=3 and course_seed=4 both set course.seed"),
        ({"config": {}}, "config must be a SwarmConfig, got {}"),
        ({"show_sectors": "no"}, "show_sectors must be True or False, got 'no'"),
        ({"dt": 1e9}, "makes 10000000000 physics sub-steps per step, more than 100000"),
        ({"memory": "decay", "memory_decay": 1e3}, "decay=1000.0 with EpisodeConfig.dt=1"),
        # a string is not a sequence of layers (it split into its characters)
        ({"layer_x": "79", "layer_counts": (5, 5)}, "layer_x must be a sequence of numbers"),
        ({"layer_x": ("7", "12.5"), "layer_counts": (5, 5)}, "layer_x must be a number, "
                                                             "got '7'"),
        ({"scenario": "forest", "layer_x": (), "layer_counts": ()},
         r"CourseConfig.layer_x must name at least one layer, got \(\)"),
    ],
)
def test_invalid_config_fails_at_construction(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        swarm_env.parallel_env(**kwargs)


def test_invalid_render_mode_and_config_object():
    with pytest.raises(ConfigError, match="render_mode"):
        swarm_env.parallel_env(render_mode="ascii")
    with pytest.raises(ConfigError, match="SwarmConfig"):
        swarm_env.SwarmEnv(config={"n_robots": 3})


def test_obstacle_in_start_square_fails():
    with pytest.raises(ConfigError, match="start square"):
        swarm_env.parallel_env(course=[[1.0, 1.0, 0.5]])


def test_config_object_and_flat_keywords_compose():
    cfg = SwarmConfig().with_overrides(n_robots=4, dt=0.5, physics_dt=0.05)
    env = swarm_env.parallel_env(config=cfg, max_steps=12)
    assert env.n_robots == 4 and env.dt == 0.5 and env.max_steps == 12
    assert SwarmConfig.from_dict(cfg.to_dict()) == cfg


def test_course_file_roundtrip(tmp_path):
    course = Course.generate()
    path = tmp_path / "course.json"
    course.save(path)
    env = swarm_env.parallel_env(course=path)
    np.testing.assert_array_equal(env.course.obstacles, course.obstacles)
    assert env.course.layer_x == course.layer_x


@pytest.mark.parametrize("key, value, message", [
    ("source", [float("nan"), 0.0], "Course.source must be finite, got nan"),
    ("source", [500.0, 0.0], r"Course.source must lie inside the walls .* got \(500.0, 0.0\)"),
    ("source", [1.0], r"Course.source must be 2 numbers \(x, y\), got \[1.0\]"),
    ("start_center", [float("nan"), 0.0], "Course.start_center must be finite"),
    ("half_height", float("inf"), "Course.half_height must be finite, got inf"),
    ("layer_x", [float("nan")], "Course.layer_x must be finite, got nan"),
    ("layer_x", "79", "Course.layer_x must be a sequence of numbers, got '79'"),
    ("target_size", -3.0, r"Course.target_size must be > 0, got -3.0"),
    ("x_min", "-6", "Course.x_min must be a number, got '-6'"),
])
def test_a_course_file_is_checked_as_a_course_config_is(tmp_path, key, value, message):
    """A course read from JSON (or built directly) bypasses CourseConfig: its fields get the
    same checks, each error naming the field and the bad value."""
    data = Course.generate().to_dict()
    data[key] = value
    path = tmp_path / "course.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match=message):
        swarm_env.parallel_env(course=path)


def test_a_course_given_explicitly_still_describes_its_scenario():
    """``describe()`` of a scenario whose course came from outside (no wall or band of its
    own built) says so instead of failing."""
    gap = swarm_env.parallel_env(scenario="gap_course", course=[(20.0, 5.0, 0.5)])
    assert gap.scenario.describe()["openings_y"] is None
    forest = swarm_env.parallel_env(scenario="forest", course=Course.from_circles(
        [(20.0, 5.0, 0.5)], layer_x=()))
    assert forest.scenario.describe()["density_reached"] == 0.0
    built = swarm_env.parallel_env(scenario="gap_course").scenario.describe()
    assert built["wall_x"] is not None and len(built["openings_y"]) > 0


@pytest.mark.skipif(__import__("swarm_env.layout").layout._fill_kernel is None,
                    reason="numba not installed")
@pytest.mark.parametrize("n_sectors", [1, 6, 8])
def test_compiled_observation_rows_match_the_numpy_fill(n_sectors):
    env = swarm_env.parallel_env(n_sectors=n_sectors, max_steps=30)
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    while env.agents:
        compiled = env.observation_array()
        plain = env.obs_layout._fill_numpy(np.empty_like(compiled), env._blocks)
        assert np.array_equal(compiled, plain)
        env.step({a: rng.uniform(-1, 3, 2) for a in env.agents})
