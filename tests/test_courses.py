"""The ``forest`` and ``gap_course`` scenarios (SPEC section 10.5), and N = 300 on every course."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import swarm_env
from swarm_env import ConfigError
from swarm_env.scenario import Forest, GapCourse
from swarm_env.scenario.gap_course import gap_wall

NEW = ("forest", "gap_course")


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        yield


def test_registered_by_name():
    assert set(NEW) <= set(swarm_env.scenarios())
    assert isinstance(swarm_env.parallel_env(scenario="forest").scenario, Forest)
    assert isinstance(swarm_env.parallel_env(scenario="gap_course").scenario, GapCourse)


@pytest.mark.parametrize("name", NEW)
def test_pettingzoo_api_and_seed(name):
    parallel_api_test(swarm_env.parallel_env(scenario=name, max_steps=80), num_cycles=100)
    parallel_seed_test(lambda: swarm_env.parallel_env(scenario=name, max_steps=60),
                       num_cycles=60)


def test_forest_is_seeded_and_keeps_its_gap():
    a = swarm_env.parallel_env(scenario="forest").course
    b = swarm_env.parallel_env(scenario="forest").course
    c = swarm_env.parallel_env(scenario="forest", course_seed=1).course
    np.testing.assert_array_equal(a.obstacles, b.obstacles)
    assert not np.array_equal(a.obstacles, c.obstacles)
    for course, gap in ((a, 1.2), (swarm_env.parallel_env(scenario="forest",
                                                          forest_min_gap=2.0).course, 2.0)):
        assert course.min_gap() >= gap - 1e-9
    # the band of the layers, wall to wall, at the asked density (66 on the default course)
    o = a.obstacles
    assert o[:, 0].min() >= a.layer_x[0] and o[:, 0].max() <= a.layer_x[-1]
    area = (a.layer_x[-1] - a.layer_x[0]) * 2 * a.half_height
    assert len(o) == round(0.064 * area)
    denser = swarm_env.parallel_env(scenario="forest", forest_density=0.1).course
    assert len(denser.obstacles) > len(o)
    # the layout is not the layered course's
    assert not np.array_equal(o, swarm_env.parallel_env().course.obstacles)


def test_the_forest_band_ignores_the_layer_order_and_keeps_its_gap_from_every_wall():
    """A descending ``layer_x`` gave an empty forest (the band was first to last), and a band
    reaching the right wall put obstacles 0.1 m from it (only the y walls were kept clear).
    The forest reads no layer counts (one per layer_x, zeros: no layer)."""
    up = swarm_env.parallel_env(scenario="forest", layer_x=(7.0, 51.0), layer_counts=(0, 0))
    down = swarm_env.parallel_env(scenario="forest", layer_x=(51.0, 7.0), layer_counts=(0, 0))
    assert len(up.course.obstacles) > 50
    np.testing.assert_array_equal(down.course.obstacles, up.course.obstacles)
    assert down.scenario.describe()["density_reached"] == up.scenario.describe()[
        "density_reached"] > 0
    c = swarm_env.parallel_env(scenario="forest", layer_x=(7.0, 65.5), layer_counts=(0, 0),
                               forest_density=0.15).course
    o = c.obstacles
    clear = np.minimum.reduce([o[:, 0] - c.x_min, c.x_max - o[:, 0],
                               c.half_height - np.abs(o[:, 1])]) - o[:, 2]
    assert len(o) > 100 and clear.min() >= 1.2 - 1e-9, clear.min()


def test_an_impossible_forest_density_saturates():
    course = swarm_env.parallel_env(scenario="forest", forest_density=5.0).course
    assert course.min_gap() >= 1.2 - 1e-9
    area = (course.layer_x[-1] - course.layer_x[0]) * 2 * course.half_height
    assert len(course.obstacles) < 5.0 * area
    # the draws stop at what the gap can hold: 50 candidates per wanted obstacle asked for
    # 5·10⁹ of them here (80 GB), where ~130 obstacles fit
    huge = swarm_env.parallel_env(scenario="forest", forest_density=1e5).course
    assert huge.min_gap() >= 1.2 - 1e-9 and 100 < len(huge.obstacles) < 200


def _wall_gaps(course) -> np.ndarray:
    o = course.obstacles[np.argsort(course.obstacles[:, 1])]
    return np.diff(o[:, 1]) - o[:-1, 2] - o[1:, 2]


@pytest.mark.parametrize("widths", [(1.05, 1.1, 1.2, 1.3, 1.5, 1.75, 2.0), (1.2,), (1.6,) * 7])
def test_gap_wall_openings_have_exact_widths_and_nothing_else_is_open(widths):
    env = swarm_env.parallel_env(scenario="gap_course", gap_widths=widths)
    c = env.course
    assert (c.obstacles[:, 0] == 20.0).all() and c.layer_x == (20.0,)
    gaps = _wall_gaps(c)
    open_ = gaps[gaps > 1e-9]
    np.testing.assert_allclose(open_, widths, atol=1e-9)  # bottom to top
    o = c.obstacles
    assert o[:, 1].min() - o[0, 2] == pytest.approx(-c.half_height)  # closed at the walls
    assert o[:, 1].max() + o[0, 2] == pytest.approx(c.half_height)
    if len(widths) == 1:
        assert env.scenario.openings.tolist() == [c.source[1]]


def test_gap_widths_one_number_on_the_command_line():
    from baselines.evaluate import build_parser, config_from_args

    cfg = config_from_args(build_parser().parse_args(
        ["--out", "x", "--scenario", "gap_course", "--gap-widths", "1.3"])).swarm_config()
    assert cfg.scenario == "gap_course" and cfg.gap.widths == (1.3,)


def test_gap_wall_rejects_openings_that_do_not_fit():
    with pytest.raises(ConfigError, match="stretch of wall"):
        swarm_env.parallel_env(scenario="gap_course", gap_widths=(2.0,) * 12)
    with pytest.raises(ConfigError, match="wall_x"):
        swarm_env.parallel_env(scenario="gap_course", gap_wall_x=70.0)
    # too close to the start square by less than a robot radius: named as wall_x (it was the
    # start check's "obstacle [2.6, ...] reaches into the start square")
    with pytest.raises(ConfigError, match=re.escape(
            "GapConfig.wall_x=2.6 must lie between the start square and the source: x in [3, "
            "60)")):
        swarm_env.parallel_env(scenario="gap_course", gap_wall_x=2.6)
    swarm_env.parallel_env(scenario="gap_course", gap_wall_x=3.0)  # its lower end
    with pytest.raises(ConfigError, match="widths"):
        swarm_env.parallel_env(scenario="gap_course", gap_widths=(1.0, -1.0))
    circles, centres = gap_wall(10.0, 5.0, 0.5, (1.2, 1.5))
    assert len(centres) == 2


def test_a_robot_fits_an_opening_and_not_the_wall():
    env = swarm_env.parallel_env(scenario="gap_course", gap_widths=1.05, dynamics="ideal",
                                 max_steps=20)
    # one robot on the opening's line drives straight through; one beside it hits the wall
    positions = env.scenario.sample_start(np.random.default_rng(0))
    positions[:] = [[0.0, -8.0 + 2.0 * i] for i in range(env.n_robots)]
    positions[0] = [14.0, 0.0]
    positions[1] = [14.0, 3.0]
    env.reset(seed=0, options={"positions": positions})
    for _ in range(5):
        commands = {a: np.zeros(2) for a in env.agents}
        for a in ("robot_0", "robot_1"):
            if a in commands:
                commands[a] = np.array([2.0, 0.0])
        env.step(commands)
    assert env.world.active[0] and env.world.positions[0, 0] > 20.5
    assert not env.world.active[1]


@pytest.mark.parametrize("name", ["obstacle_course", *NEW])
def test_three_hundred_robots_step_and_reset(name):
    env = swarm_env.parallel_env(scenario=name, n_robots=300, max_steps=4)
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        assert len(obs) == 300
        while env.agents:
            env.step({a: np.array([1.0, 0.0]) for a in env.agents})
        assert env.step_count == 4
    assert len(env.course.obstacles) > 100


@pytest.mark.parametrize("name", NEW)
def test_evaluate_runs_every_case_on_the_scenario(name, tmp_path):
    from baselines.cases import TABLE1_CASES
    from baselines.evaluate import main

    out = tmp_path / name
    assert main(["--out", str(out), "--scenario", name, "--repeats", "1", "--max-steps", "15",
                 "--workers", "1", "--no-plots", "--quiet"]) == 0
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["cases"]) == set(TABLE1_CASES)
    assert summary["config"]["env"]["scenario"] == name


def test_a_layer_whose_jitter_reaches_past_a_wall_names_layer_x_and_jitter_x():
    """It was Course's "obstacles centre (66.06, ...) lies outside the walls", naming neither."""
    with pytest.raises(ConfigError, match=re.escape(
            "CourseConfig.layer_x=65.9 with jitter_x=0.25: the layer's obstacles may be placed "
            "at x in [65.65, 66.15], not inside the walls")):
        swarm_env.parallel_env(layer_x=(65.9,), layer_counts=(5,))
    swarm_env.parallel_env(layer_x=(65.9,), layer_counts=(5,), jitter_x=0.0)
    swarm_env.parallel_env(layer_x=(65.9,), layer_counts=(0,))  # no obstacle to place
