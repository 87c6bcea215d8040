"""The scenario seam and the obstacle course family: any swarm size constructs and runs."""

from __future__ import annotations

import re

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import swarm_env
from swarm_env.config import ConfigError, CourseConfig
from swarm_env.course import Course
from swarm_env.scenario import ObstacleCourse, Scenario, course_for, register_scenario


def test_the_paper_course_is_the_default_scenario():
    assert "obstacle_course" in swarm_env.scenarios()
    env = swarm_env.parallel_env()
    assert isinstance(env.scenario, ObstacleCourse) and env.config.scenario == "obstacle_course"
    np.testing.assert_array_equal(env.course.obstacles, Course.generate().obstacles)


@pytest.mark.parametrize("n", [1, 7, 11, 30, 100, 300])
def test_every_swarm_size_constructs_and_steps_with_defaults(n):
    env = swarm_env.parallel_env(n_robots=n, max_steps=3)
    obs, _ = env.reset(seed=0)
    assert len(obs) == n
    p = env.world.positions
    gap = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))
    np.fill_diagonal(gap, np.inf)
    assert gap.min() >= env.config.course.start_min_separation - 1e-12
    half = env.course.start_size / 2
    assert (np.abs(p - env.course.start_center) <= half + 1e-12).all()
    env._check_positions(p)  # raises if a robot is outside the walls or overlaps a body
    while env.agents:
        env.step({a: np.array([0.5, 0.0]) for a in env.agents})
    assert env.step_count == 3


def test_a_start_separation_of_one_diameter_is_refused():
    """At exactly a diameter (or within the contact test's slack of it) the fallback grid
    placed robots touching: every one collided on the first step, even standing still."""
    for sep in (1.0, 1.0 + 1e-10):
        with pytest.raises(ConfigError, match=re.escape(
                f"CourseConfig.start_min_separation={sep} must exceed a robot diameter (1.0)")):
            swarm_env.parallel_env(n_robots=25, start_min_separation=sep)


@pytest.mark.parametrize("sep", [1.0 + 1e-8, 1.0 + 1e-6, 4.0 / 3.0, 4.0 / 3.0 + 1e-10, 2.0])
def test_a_packed_start_keeps_its_separation_and_touches_nothing(sep):
    """A swarm at the start square's capacity comes from the fallback grid, whose pitch is at
    least the separation (its 1e-9 rounding once gave a pitch of 1.0 for 1.0 + 1e-10)."""
    from swarm_env.config import square_grid_capacity, square_grid_side

    size = 4.0
    side = square_grid_side(size, sep)
    assert size / (side - 1) >= sep and size / side < sep
    assert square_grid_side(4.0, 4.0 + 1e-10) == 1  # (a side of 2 had a pitch of 4.0)
    assert square_grid_side(4.0, 4.0) == 2
    n = square_grid_capacity(size, sep)
    env = swarm_env.parallel_env(n_robots=n, course=[(30.0, 0.0, 0.5)],
                                 start_min_separation=sep, dynamics="ideal", max_steps=2)
    for seed in range(3):
        env.reset(seed=seed)
        p = env.world.positions
        gap = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))
        np.fill_diagonal(gap, np.inf)
        assert gap.min() >= sep
        _, _, terminations, _, _ = env.step({a: np.zeros(2) for a in env.agents})
        assert not any(terminations.values())


def test_parallel_api_on_a_large_swarm():
    parallel_api_test(swarm_env.parallel_env(n_robots=100, max_steps=30), num_cycles=40)


@pytest.mark.parametrize("n", [1, 6])
def test_small_swarms_get_the_configured_course(n):
    assert course_for(CourseConfig(), n) == CourseConfig()


@pytest.mark.parametrize("n", [7, 30, 300])
def test_the_course_grows_at_the_default_density(n):
    base, grown = CourseConfig(), course_for(CourseConfig(), n)
    assert grown.start_size > base.start_size
    shift = (grown.start_size - base.start_size) / 2
    # every layer keeps its clearance to the start square, walls and source move with it
    np.testing.assert_allclose(np.array(grown.layer_x) - shift, base.layer_x)
    assert grown.source[0] - shift == pytest.approx(base.source[0])
    course = Course.generate(grown)
    density = len(course.obstacles) / (2 * grown.half_height)
    assert density == pytest.approx(66 / 23.2, rel=0.1)  # obstacles per metre of height
    assert course.min_gap() >= base.min_gap - 1e-9


def test_a_given_course_never_grows():
    with pytest.raises(ConfigError, match=r"n_robots=12 .* start square"):
        swarm_env.parallel_env(n_robots=12, course=[[30.0, 0.0, 0.5]])


def test_a_registered_scenario_is_selected_by_name():
    class Downhill(ObstacleCourse):
        """The obstacle course with the cost field of a slope: cost = −x."""

        name = "test_downhill"

        def cost(self, positions: np.ndarray, time: float) -> np.ndarray:
            return -positions[:, 0].copy()

    register_scenario(Downhill)
    try:
        assert "test_downhill" in swarm_env.scenarios()
        env = swarm_env.parallel_env(scenario="test_downhill", max_steps=5)
        obs, _ = env.reset(seed=0)
        np.testing.assert_allclose([o[env.obs_layout["cost"]][0] for o in obs.values()],
                                   -env.world.positions[:, 0], rtol=1e-6)
        _, rewards, *_ = env.step({a: np.array([1.0, 0.0]) for a in env.agents})
        assert all(r > 0.5 for r in rewards.values())  # moving +x lowers −x
    finally:
        from swarm_env.scenario import _REGISTRY

        _REGISTRY.pop("test_downhill")


def test_a_taken_scenario_name_is_refused_unless_replaced():
    """A second class under a taken name replaced the first without a word; now it is a
    ValueError naming both (``replace=True`` replaces; the same class again is a no-op)."""
    from swarm_env.scenario import _REGISTRY

    class First(ObstacleCourse):
        name = "test_taken"

    class Second(ObstacleCourse):
        name = "test_taken"

    register_scenario(First)
    try:
        assert register_scenario(First) is First  # the same class again: nothing changes
        with pytest.raises(ValueError, match=r"the name 'test_taken' is taken by "
                           r"tests\.test_scenario\..*First; give .*Second a name of its own, or "
                           r"register_scenario\(cls, replace=True\)"):
            register_scenario(Second)
        assert _REGISTRY["test_taken"] is First
        with pytest.raises(ValueError, match="'obstacle_course' is taken"):
            register_scenario(type("Mine", (ObstacleCourse,), {}))  # inherits the name
        register_scenario(Second, replace=True)
        assert _REGISTRY["test_taken"] is Second
        with pytest.raises(ValueError, match=r"Blank\.name must be a non-empty string, got ''"):
            register_scenario(type("Blank", (ObstacleCourse,), {"name": ""}))
    finally:
        _REGISTRY.pop("test_taken")
    assert _REGISTRY["obstacle_course"] is ObstacleCourse


@pytest.mark.parametrize("scenario, keywords, field, readers", [
    ("obstacle_course", {"source_heading": 45.0}, r"SourceConfig\.heading=45\.0 \(source_heading\)",
     "['moving_source']"),
    ("obstacle_course", {"arrival_radius": 1.0}, r"SourceConfig\.arrival_radius=1\.0 "
     r"\(arrival_radius\)", "['moving_source', 'goal']"),
    ("obstacle_course", {"gap_widths": (3.0,)}, r"GapConfig\.widths=\(3\.0,\) \(gap_widths\)",
     "['gap_course']"),
    ("obstacle_course", {"forest_density": 0.5}, r"ForestConfig\.density=0\.5 \(forest_density\)",
     "['forest']"),
    ("goal", {"source_radius": 2.0}, r"SourceConfig\.radius=2\.0 \(source_radius\)",
     "['moving_source']"),
    ("forest", {"gap_wall_x": 5.0}, r"GapConfig\.wall_x=5\.0 \(gap_wall_x\)", "['gap_course']"),
])
def test_a_scenario_field_the_scenario_does_not_read_is_refused(scenario, keywords, field,
                                                                 readers):
    """A source, forest or gap field set for a scenario that never reads it was accepted and
    ignored (``source_heading=45`` on the paper's course ran the paper's course)."""
    with pytest.raises(ConfigError, match=rf"{field} is not read by scenario '{scenario}', "
                       rf"which would ignore it; scenarios that read it: {re.escape(readers)}"):
        swarm_env.parallel_env(scenario=scenario, **keywords)


def test_each_scenario_takes_the_fields_it_reads():
    swarm_env.parallel_env(scenario="goal", arrival_radius=2.0)
    swarm_env.parallel_env(scenario="moving_source", source_motion="linear", source_speed=0.1,
                           source_heading=10.0, source_radius=3.0, arrival_radius=2.0)
    swarm_env.parallel_env(scenario="forest", forest_density=0.03, forest_min_gap=1.5)
    swarm_env.parallel_env(scenario="gap_course", gap_widths=(1.5,), gap_wall_x=15.0)

    class Mine(ObstacleCourse):  # a scenario of one's own reads what it declares
        name = "test_reads_forest"
        config_fields = frozenset({"forest.density"})

    register_scenario(Mine)
    try:
        swarm_env.parallel_env(scenario="test_reads_forest", forest_density=0.03)
        with pytest.raises(ConfigError, match=r"ForestConfig\.min_gap=1\.5 .*'forest'\]"):
            swarm_env.parallel_env(scenario="test_reads_forest", forest_min_gap=1.5)
    finally:
        from swarm_env.scenario import _REGISTRY

        _REGISTRY.pop("test_reads_forest")


def test_scenario_is_abstract():
    with pytest.raises(TypeError):
        Scenario(swarm_env.SwarmConfig())  # type: ignore[abstract]
