"""Bad input to the env gets a clear error naming the field and the bad value; nothing is
silently dropped (an audit's findings: options beside ``course=`` or ``sensors=[]``, reset
positions, course files, an empty forest, ``sensors`` that is not a list, a course field the
scenario does not read)."""

from __future__ import annotations

import json
import re
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

import swarm_env
from swarm_env import SwarmConfig
from swarm_env.config import ConfigError, CourseConfig
from swarm_env.course import Course
from swarm_env.scenario import _REGISTRY
from swarm_env.sensors import SectorRangeSensor
from swarm_env.vector import BatchedSwarmEnv

CIRCLES = [(10.0, 0.0, 0.5)]
GIVEN = ("is not read when course= is given: the given course replaces the one scenario "
         "{!r} would build from it; drop it, or drop course=")


# --- 1. a course given explicitly: the options that only build the scenario's course ----------
@pytest.mark.parametrize("keywords, field", [
    ({"course_seed": 5}, "CourseConfig.seed=5 (course_seed)"),
    ({"jitter_x": 0.1}, "CourseConfig.jitter_x=0.1"),
    ({"jitter_y_fraction": 0.1}, "CourseConfig.jitter_y_fraction=0.1"),
    ({"min_gap": 1.0}, "CourseConfig.min_gap=1.0"),
    ({"obstacle_radius": 0.4}, "CourseConfig.obstacle_radius=0.4"),
    ({"layer_x": (1.0, 3.0, 5.0), "layer_counts": (1, 0, 0)},
     "CourseConfig.layer_counts=(1, 0, 0)"),
    ({"scenario": "forest", "forest_density": 0.01},
     "ForestConfig.density=0.01 (forest_density)"),
    ({"scenario": "forest", "forest_min_gap": 2.0}, "ForestConfig.min_gap=2.0 (forest_min_gap)"),
    ({"scenario": "gap_course", "gap_widths": (3.0,)}, "GapConfig.widths=(3.0,) (gap_widths)"),
    ({"scenario": "gap_course", "gap_wall_x": 15.0}, "GapConfig.wall_x=15.0 (gap_wall_x)"),
    ({"scenario": "moving_source", "course_seed": 2}, "CourseConfig.seed=2 (course_seed)"),
])
def test_an_option_that_builds_the_course_is_refused_beside_a_given_course(keywords, field):
    """``course=[...]`` with ``course_seed=5`` (or a forest's density, a gap's widths) ran the
    given course and dropped the option without a word."""
    scenario = keywords.get("scenario", "obstacle_course")
    with pytest.raises(ConfigError, match=re.escape(f"{field} {GIVEN.format(scenario)}")):
        swarm_env.parallel_env(course=CIRCLES, **keywords)


def test_a_course_object_or_file_also_leaves_the_walls_and_squares_unread(tmp_path: Path):
    """A Course (or its file) brings its own walls, squares, source and layers: the config's
    are dropped; a list of circles takes them from the config, so there they are read."""
    path = tmp_path / "course.json"
    Course.generate().save(path)
    for course in (path, str(path), Course.generate()):
        with pytest.raises(ConfigError, match=re.escape(
                f"CourseConfig.source=(40.0, 0.0) {GIVEN.format('obstacle_course')}")):
            swarm_env.parallel_env(course=course, source=(40.0, 0.0))
    env = swarm_env.parallel_env(course=CIRCLES, source=(40.0, 0.0))  # circles read it
    assert env.course.source == (40.0, 0.0)
    env = swarm_env.parallel_env(n_robots=4, course=path, start_min_separation=2.5)  # read
    assert env.config.course.start_min_separation == 2.5


def test_a_given_course_refuses_the_option_in_a_config_object_too():
    """The check is the scenario fields' convention: a value away from its default, however
    it was set (a flat keyword or the config object)."""
    config = SwarmConfig().with_overrides(course_seed=5)
    with pytest.raises(ConfigError, match=re.escape("CourseConfig.seed=5 (course_seed) is not "
                                                    "read when course= is given")):
        swarm_env.parallel_env(config=config, course=CIRCLES)


def test_a_given_course_takes_what_it_reads():
    """Defaults, zero layer counts (the one way to move layer_x beside circles), the source's
    motion and the walls of a circles course are read and accepted."""
    env = swarm_env.parallel_env(n_robots=2, course=[], layer_x=(1.0, 3.0, 5.0),
                                 layer_counts=(0, 0, 0))
    assert env.course.layer_x == (1.0, 3.0, 5.0)
    swarm_env.parallel_env(scenario="moving_source", course=CIRCLES, source_motion="linear",
                           source_speed=0.1)
    swarm_env.parallel_env(scenario="forest", course=CIRCLES)
    swarm_env.parallel_env(course=CIRCLES, course_seed=0)  # the default value: nothing lost


# --- 2. sensors without a SectorRangeSensor: the sector options ------------------------------
@pytest.mark.parametrize("keyword, value", [
    ("sensor_range", 5.0), ("n_sectors", 8), ("range_noise", 0.1), ("sector_dropout", 0.2),
    ("robot_ranges", True),
])
def test_a_sector_option_without_a_sector_sensor_is_refused(keyword, value):
    """``sensors=[]`` with ``sensor_range=5`` built no range sensor and dropped the option."""
    with pytest.raises(ConfigError, match=re.escape(
            f"{keyword}={value!r} is not read when sensors= holds no SectorRangeSensor (it "
            "holds []): set it on a SectorRangeSensor in sensors, or drop it")):
        swarm_env.parallel_env(sensors=[], **{keyword: value})


def test_sensors_without_a_sector_sensor_take_what_they_read():
    env = swarm_env.parallel_env(sensors=[], position_noise=0.1, cost_noise=0.1)
    assert env.odometry.describe()["position_noise"] == 0.1
    swarm_env.parallel_env(sensors=[], sensor_range=3.0)  # the default: nothing is lost
    swarm_env.parallel_env(sensors=[SectorRangeSensor(5.0)], sensor_range=5.0)  # agrees


# --- 3. reset positions ------------------------------------------------------------------------
def test_a_position_that_is_not_finite_names_the_robot_and_its_value():
    env = swarm_env.parallel_env(n_robots=3)
    with pytest.raises(ValueError, match=re.escape(
            "options['positions'][2] = [nan, 3.0] is not finite (robot 2's start)")):
        env.reset(seed=0, options={"positions": [[0, 0], [2, 0], [float("nan"), 3]]})
    with pytest.raises(ValueError, match=re.escape(
            "options['positions'] must be a (3, 2) array (one (x, y) per robot), got shape "
            "(2, 2)")):
        env.reset(seed=0, options={"positions": [[0, 0], [2, 0]]})


@pytest.mark.parametrize("positions", [
    [["0", "0"], ["2", "0"], ["0", "3"]],
    np.array([[0, 0], [2, 0], [0, 3]]) + 0j,
    np.array([[0, 0], [2, 0], [0, 3]], dtype=object),
])
def test_positions_that_are_not_real_numbers_are_refused(positions):
    """Strings were parsed by the float cast and complex numbers lost their imaginary part; the
    positions get the actions' check (real numbers only)."""
    env = swarm_env.parallel_env(n_robots=3)
    with pytest.raises(ValueError, match=re.escape(
            "options['positions'] must be a (3, 2) array of real numbers, got ")):
        env.reset(seed=0, options={"positions": positions})


@pytest.mark.parametrize("positions, body", [
    ([[0.0, 0.0], [0.5, 0.0]], "robot 0 at [0.0, 0.0] overlaps a body (free distance -0.5 m"),
    ([[0.0, 0.0], [3.2, 0.0]], "robot 1 at [3.2, 0.0] overlaps a body (free distance -0.8 m"),
    ([[0.0, 0.0], [-5.5, 0.0]], "robot 1 at [-5.5, 0.0] touches a body (free distance 0 m"),
])
def test_a_start_in_contact_names_the_body(positions, body):
    env = swarm_env.parallel_env(n_robots=2, course=[[3.0, 0.0, 0.5]])
    which = {0.5: "robot 1 at [0.5, 0.0]", 3.2: "obstacle 0 at [3.0, 0.0] (radius 0.5)",
             -5.5: "the left wall"}[positions[1][0]]
    with pytest.raises(ValueError, match=re.escape(body) + r".*" + re.escape(
            f"collided on its first step); the body is {which}")):
        env.reset(seed=0, options={"positions": positions})


def test_positions_of_integers_give_the_episode_of_floats():
    """The real-number check changes nothing for valid positions: bit for bit."""
    runs = []
    for positions in ([[0, 0], [0, 3]], np.array([[0.0, 0.0], [0.0, 3.0]]),
                      np.array([[0, 0], [0, 3]], dtype=np.float32)):
        env = swarm_env.parallel_env(n_robots=2, max_steps=5)
        obs, _ = env.reset(seed=0, options={"positions": positions})
        for _ in range(5):
            obs, *_ = env.step({a: np.array([1.0, 0.5]) for a in env.agents})
        runs.append(env.observation_array())
    for run in runs[1:]:
        np.testing.assert_array_equal(run, runs[0])


def test_batched_reset_positions_get_the_single_envs_checks():
    venv = BatchedSwarmEnv(2, n_robots=3)
    good = np.array([[[0.0, 0.0], [2.0, 0.0], [0.0, -3.0]]] * 2)
    for bad in (good.astype(str), good + 1j):
        with pytest.raises(ValueError, match=re.escape(
                "options['positions'] must be a (2, 3, 2) array of real numbers, got ")):
            venv.reset(seed=0, options={"positions": bad})
    nan = good.copy()
    nan[1, 2] = [np.nan, 3.0]
    with pytest.raises(ValueError, match=re.escape(
            "env 1: options['positions'][2] = [nan, 3.0] is not finite (robot 2's start)")):
        venv.reset(seed=0, options={"positions": nan})
    venv.reset(seed=0, options={"positions": good.tolist()})
    np.testing.assert_array_equal(venv.positions, good)


# --- 4. course files -----------------------------------------------------------------------------
def test_a_course_file_that_cannot_be_read_or_parsed_is_a_config_error(tmp_path: Path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match=re.escape(
            f"course={str(bad)!r} is not valid JSON: Expecting property name enclosed in double "
            "quotes: line 1 column 2 (char 1)")):
        swarm_env.parallel_env(course=str(bad))
    missing = tmp_path / "missing.json"
    with pytest.raises(ConfigError, match=re.escape(
            f"course={str(missing)!r} cannot be read: No such file or directory")):
        swarm_env.parallel_env(course=missing)
    listed = tmp_path / "list.json"
    listed.write_text(json.dumps([1, 2]))
    with pytest.raises(ConfigError, match=re.escape(
            f"course={str(listed)!r} must hold a JSON object of course fields (what Course.save "
            "writes), got a JSON list")):
        swarm_env.parallel_env(course=listed)
    extra = tmp_path / "extra.json"
    extra.write_text(json.dumps({**Course.generate().to_dict(), "extra": 1}))
    with pytest.raises(ConfigError, match=re.escape(
            f"course={str(extra)!r}: unknown course keys ['extra']")):
        swarm_env.parallel_env(course=extra)
    with pytest.raises(ConfigError, match=re.escape(
            f"course file {str(bad)!r} is not valid JSON: Expecting")):
        Course.load(bad)


# --- 5. a forest without an obstacle -----------------------------------------------------------
def test_a_forest_that_places_no_obstacle_is_refused():
    with pytest.raises(ConfigError, match=re.escape(
            "the forest would place no obstacle: ForestConfig.min_gap=50.0 (forest_min_gap) "
            "leaves no room for an obstacle of radius 0.5 (CourseConfig.obstacle_radius) "
            "between the walls at y = ±11.6")):
        swarm_env.parallel_env(scenario="forest", forest_min_gap=50.0)
    with pytest.raises(ConfigError, match=re.escape(
            "the forest would place no obstacle: ForestConfig.density=0.0 (forest_density) "
            "over the band x in [7.0, 51.0] (CourseConfig.layer_x) times 23.2 m (the walls) "
            "wants 0 obstacles")):
        swarm_env.parallel_env(scenario="forest", forest_density=0.0)
    with pytest.raises(ConfigError, match=re.escape(
            "ForestConfig.density=0.064 (forest_density) over the band x in [20.0, 20.0] "
            "(CourseConfig.layer_x)")):
        swarm_env.parallel_env(scenario="forest", layer_x=(20.0,), layer_counts=(0,))
    with pytest.raises(ConfigError, match=re.escape(
            "ForestConfig.min_gap=36.0 (forest_min_gap) leaves no room for an obstacle of radius "
            "0.5 in the band x in [7.0, 51.0] (CourseConfig.layer_x)")):
        swarm_env.parallel_env(scenario="forest", forest_min_gap=36.0, half_height=40.0)
    assert len(swarm_env.parallel_env(scenario="forest", forest_min_gap=10.0).course.obstacles)


# --- 6. sensors that is not a list ---------------------------------------------------------------
@pytest.mark.parametrize("sensors, shown", [(5, "5"), ("abc", "'abc'"),
                                            (SectorRangeSensor(), "SectorRangeSensor(range=3.0")])
def test_sensors_that_is_not_a_list_of_sensors_is_refused(sensors, shown):
    """``sensors=5`` raised ``TypeError: 'int' object is not iterable``."""
    with pytest.raises(ConfigError, match=re.escape(
            "sensors must be a list of Sensor objects (e.g. [SectorRangeSensor()]), got "
            f"{shown}")):
        swarm_env.parallel_env(sensors=sensors)


# --- 7. a course field the scenario does not read ------------------------------------------------
LAYERED = ['obstacle_course', 'moving_source', 'goal']  # the scenarios of Course.generate
SEEDED = [*LAYERED, 'forest']
ZEROS = "; a layer_counts of zeros (one per layer_x) builds no layer and is accepted"
EMPTY = "; an empty layer_x (with layer_counts=()) builds no layer and is accepted"


@pytest.mark.parametrize("scenario, keywords, field, readers", [
    ("forest", {"layer_counts": (5, 5, 6, 6, 7, 8, 9, 10, 9)},
     "CourseConfig.layer_counts=(5, 5, 6, 6, 7, 8, 9, 10, 9)", f"{LAYERED}{ZEROS}"),
    ("forest", {"layer_x": (7.0, 51.0), "layer_counts": (5, 5)},
     "CourseConfig.layer_counts=(5, 5)", f"{LAYERED}{ZEROS}"),
    ("forest", {"jitter_x": 0.3}, "CourseConfig.jitter_x=0.3", f"{LAYERED}"),
    ("forest", {"jitter_y_fraction": 0.3}, "CourseConfig.jitter_y_fraction=0.3", f"{LAYERED}"),
    ("forest", {"min_gap": 1.0}, "CourseConfig.min_gap=1.0", f"{LAYERED}"),
    ("gap_course", {"course_seed": 3}, "CourseConfig.seed=3 (course_seed)", f"{SEEDED}"),
    ("gap_course", {"layer_x": (7.0, 51.0), "layer_counts": (0, 0)},
     "CourseConfig.layer_x=(7.0, 51.0)", f"{SEEDED}{EMPTY}"),
    ("gap_course", {"layer_counts": (5, 5, 6, 6, 7, 8, 9, 10, 9)},
     "CourseConfig.layer_counts=(5, 5, 6, 6, 7, 8, 9, 10, 9)", f"{LAYERED}{ZEROS}"),
    ("gap_course", {"jitter_x": 0.3}, "CourseConfig.jitter_x=0.3", f"{LAYERED}"),
    ("gap_course", {"jitter_y_fraction": 0.3}, "CourseConfig.jitter_y_fraction=0.3",
     f"{LAYERED}"),
    ("gap_course", {"min_gap": 1.0}, "CourseConfig.min_gap=1.0", f"{LAYERED}"),
    # beside a list of circles too: the config is refused before the course is looked at
    ("gap_course", {"course": CIRCLES, "course_seed": 5}, "CourseConfig.seed=5 (course_seed)",
     f"{SEEDED}"),
])
def test_a_course_field_the_scenario_does_not_read_is_refused(scenario, keywords, field,
                                                               readers):
    """``scenario="forest", jitter_x=0.3`` ran the forest without a word (the forest draws no
    layers to jitter), and ``scenario="gap_course", course_seed=3`` the one gap course."""
    with pytest.raises(ConfigError, match=re.escape(
            f"{field} is not read by scenario {scenario!r}, which would ignore it; scenarios "
            f"that read it: {readers}")):
        swarm_env.parallel_env(scenario=scenario, **keywords)


def test_a_course_field_the_scenario_does_not_read_is_refused_in_a_config_object_too():
    with pytest.raises(ConfigError, match=re.escape(
            "CourseConfig.jitter_x=0.3 is not read by scenario 'forest', which would ignore it; "
            f"scenarios that read it: {LAYERED}")):
        SwarmConfig(scenario="forest", course=CourseConfig(jitter_x=0.3))
    with pytest.raises(ConfigError, match=re.escape("CourseConfig.seed=1 (course_seed) is not "
                                                    "read by scenario 'gap_course'")):
        SwarmConfig().with_overrides(scenario="gap_course", course_seed=1)


# one value away from the default per CourseConfig field, valid together and on every scenario
CHANGED = {
    "source": (55.0, 1.0), "x_min": -7.0, "x_max": 65.0, "half_height": 12.0,
    "layer_x": (7.0, 12.5, 18.0, 23.5, 29.0, 34.5, 40.0, 45.5, 52.0),
    "layer_counts": (5, 5, 6, 6, 7, 8, 9, 10, 9), "obstacle_radius": 0.45, "jitter_x": 0.3,
    "jitter_y_fraction": 0.3, "min_gap": 1.0, "start_center": (0.0, 0.5), "start_size": 4.5,
    "start_min_separation": 2.1, "target_size": 5.0, "seed": 3,
}


def _declared(cls: type) -> set[str]:
    names = {f.name for f in fields(CourseConfig)}
    declared = cls.course_config_fields
    return names if "course.*" in declared else {n for n in names if f"course.{n}" in declared}


def _what_it_builds(cls: type, n_robots: int, **course: object) -> list[np.ndarray]:
    """The course and a start the scenario class builds from a config of ``course`` fields
    (built for obstacle_course, which reads them all: the check under test is bypassed)."""
    scenario = cls(SwarmConfig(n_robots=n_robots, course=CourseConfig(**course)))
    c = scenario.course
    return [c.obstacles, np.array([c.x_min, c.x_max, c.half_height, c.start_size,
                                   c.target_size, *c.source, *c.start_center]),
            np.array(c.layer_x), scenario.sample_start(np.random.default_rng(0))]


def test_the_course_fields_each_scenario_declares_are_the_ones_that_change_its_course():
    """``Scenario.course_config_fields`` against the code: a field is read when changing it
    changes the course or the start the scenario builds (at N = 6, and at N = 30 where the
    course grows), and it is declared exactly then. A CourseConfig field added later needs an
    entry in CHANGED (and a declaration where a scenario does not read it)."""
    assert set(CHANGED) == {f.name for f in fields(CourseConfig)}
    for name, cls in _REGISTRY.items():
        read = set()
        for n in (6, 30):
            default = _what_it_builds(cls, n)
            for field_name, value in CHANGED.items():
                changed = _what_it_builds(cls, n, **{field_name: value})
                if any(a.shape != b.shape or not np.array_equal(a, b)
                       for a, b in zip(default, changed, strict=True)):
                    read.add(field_name)
        assert _declared(cls) == read, (name, sorted(_declared(cls) ^ read))
        # what only make_course reads (course= leaves unread) is some of what it reads
        only_course = {f.removeprefix("course.") for f in cls.course_fields
                       if f.startswith("course.")}
        assert only_course <= _declared(cls), (name, only_course - _declared(cls))


@pytest.mark.parametrize("scenario", sorted(_REGISTRY))
def test_every_scenario_takes_its_defaults_and_the_course_fields_it_reads(scenario):
    """Defaults, every course field the scenario reads set away from its default (one at a
    time and all together), and the values that build no layer."""
    default = swarm_env.parallel_env(scenario=scenario)
    read = _declared(_REGISTRY[scenario])
    for name in read:
        keyword = "course_seed" if name == "seed" else name
        env = swarm_env.parallel_env(scenario=scenario, **{keyword: CHANGED[name]})
        assert getattr(env.config.course, name) == CHANGED[name]
    env = swarm_env.parallel_env(scenario=scenario, config=SwarmConfig(
        scenario=scenario, course=CourseConfig(**{n: CHANGED[n] for n in read})))
    assert env.course.x_max == 65.0 and env.course.target_size == 5.0
    zeros = swarm_env.parallel_env(scenario=scenario, layer_counts=(0,) * 9)
    if "layer_counts" not in read:  # zeros build no layer: the scenario's own course
        np.testing.assert_array_equal(zeros.course.obstacles, default.course.obstacles)


def test_the_values_that_build_no_layer_fit_other_walls():
    """CourseConfig checks the layers against the walls, so a forest of other layers and a gap
    course of other walls or height need zero counts or no layers, and take them."""
    forest = swarm_env.parallel_env(scenario="forest", layer_x=(7.0, 51.0), layer_counts=(0, 0))
    assert forest.course.layer_x == (7.0, 51.0) and len(forest.course.obstacles) > 50
    short = swarm_env.parallel_env(scenario="gap_course", x_max=40.0, source=(35.0, 0.0),
                                   layer_x=(), layer_counts=())
    assert short.course.x_max == 40.0 and short.course.layer_x == (20.0,)
    low = swarm_env.parallel_env(scenario="gap_course", half_height=6.0, layer_counts=(0,) * 9,
                                 gap_widths=(1.2,))
    assert low.course.half_height == 6.0


def test_numpy_integers_are_integers_and_floats_and_bools_are_not():
    """A count given as a NumPy integer (an array's element, a sweep's value) is taken as the
    int it is, and the config stays JSON-serializable; bools and floats are refused."""
    env = swarm_env.parallel_env(n_robots=np.int64(6), max_steps=np.int32(5),
                                 n_sectors=np.int64(6), course_seed=np.uint8(3),
                                 layer_counts=np.array(SwarmConfig().course.layer_counts),
                                 comm_delay=np.int16(1))
    config = env.config
    values = (config.n_robots, config.episode.max_steps, config.sensor.n_sectors,
              config.course.seed, config.memory.comm_delay, *config.course.layer_counts)
    assert all(type(v) is int for v in values)
    assert config == SwarmConfig().with_overrides(max_steps=5, course_seed=3, comm_delay=1)
    json.dumps(config.to_dict())
    for bad in (True, np.bool_(True), 6.0, np.float64(6.0)):
        with pytest.raises(ConfigError, match=re.escape(
                f"SwarmConfig.n_robots must be an integer >= 1, got {bad!r}")):
            swarm_env.parallel_env(n_robots=bad)
