"""The ``moving_source`` scenario: neutral settings reproduce the default episodes, the source
paths, the waypoints' own stream, the metrics, the API tests and the evaluation CLI."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import swarm_env
from swarm_env import streams
from swarm_env.config import ConfigError
from swarm_env.scenario import MovingSource
from swarm_env.scenario.moving_source import WAYPOINT_STREAM
from tests import golden
from tests.golden import GOLDEN

MOTIONS = ("static", "linear", "circle", "waypoints")


def fingerprint(steps: int = 60, seed: int = 0, case: str = "adapted_rpso_dvc",
                **kwargs: object) -> str:
    """The golden fingerprint (every observation, reward, flag) of one episode."""
    dynamics = str(kwargs.pop("dynamics", "physics"))
    return golden.fingerprint(dynamics, case, seed, steps, **kwargs)


def test_registered_and_selected_by_name():
    assert "moving_source" in swarm_env.scenarios()
    env = swarm_env.parallel_env(scenario="moving_source", source_motion="linear",
                                 source_speed=0.05)
    assert isinstance(env.scenario, MovingSource)


@pytest.mark.parametrize("motion", MOTIONS)
def test_a_source_at_speed_zero_is_the_static_source_and_the_default(motion):
    default = fingerprint(dynamics="ideal")
    assert fingerprint(dynamics="ideal", scenario="moving_source", source_motion=motion) \
        == default
    # and the test can fail: a moving source changes the episode
    if motion != "static":
        assert fingerprint(dynamics="ideal", scenario="moving_source", source_motion=motion,
                           source_speed=0.1) != default


def test_the_neutral_setting_reproduces_the_golden_episode():
    """The full 300-step golden fingerprints (tests/golden.py) of DVC, both dynamics."""
    gold = json.loads(GOLDEN.read_text())
    for key in ("ideal/dvc/0", "physics/dvc/1"):
        dyn, _, seed = key.split("/")
        assert golden.fingerprint(dyn, "dvc", int(seed), scenario="moving_source",
                                  source_motion="waypoints", source_speed=0.0) == gold[key], key


def _scenario(**kwargs: object) -> MovingSource:
    env = swarm_env.parallel_env(scenario="moving_source", **kwargs)
    env.reset(seed=3)
    return env.scenario


def test_linear_drift_moves_at_its_speed_and_reflects_inside_the_walls():
    s = _scenario(source_motion="linear", source_speed=0.1, source_heading=90.0)
    x0, y0 = s.source(0.0)
    assert s.source(50.0) == pytest.approx((x0, y0 + 5.0))
    c = s.course
    for t in np.linspace(0, 2000, 401):
        x, y = s.source(float(t))
        assert c.x_min + 1 - 1e-9 <= x <= c.x_max - 1 + 1e-9
        assert abs(y) <= c.half_height - 1 + 1e-9
    top = c.half_height - 1.0  # reached after (top - y0)/v s, then it comes back
    t_top = (top - y0) / 0.1
    assert s.source(t_top + 20.0)[1] == pytest.approx(top - 2.0)


def test_the_circle_passes_the_start_at_its_speed():
    s = _scenario(source_motion="circle", source_speed=0.1, source_radius=5.0)
    x0, y0 = s.source(0.0)
    centre = (x0 - 5.0, y0)
    for t in (10.0, 100.0, 250.0):
        x, y = s.source(t)
        assert math.hypot(x - centre[0], y - centre[1]) == pytest.approx(5.0)
    period = 2 * math.pi * 5.0 / 0.1
    assert s.source(period) == pytest.approx((x0, y0))
    assert s.source(period / 2) == pytest.approx((x0 - 10.0, y0))


def test_waypoints_move_at_the_speed_inside_their_square():
    s = _scenario(source_motion="waypoints", source_speed=0.1, source_radius=5.0)
    x0, y0 = s.source(0.0)
    path = np.array([s.source(float(t)) for t in range(0, 751)])
    step = np.hypot(*np.diff(path, axis=0).T)
    assert step.max() <= 0.1 + 1e-9
    assert step.sum() > 0.5 * 0.1 * 750  # it keeps moving (corners cut only a little)
    assert (np.abs(path - (x0, y0)) <= 5.0 + 1e-9).all()


def test_waypoints_draw_only_from_their_own_stream():
    kw = dict(scenario="moving_source", source_motion="waypoints", source_speed=0.1)
    env = swarm_env.parallel_env(**kw)
    default = swarm_env.parallel_env()
    env.reset(seed=5)
    default.reset(seed=5)
    # the env's stream (the start positions) is untouched by the waypoints
    np.testing.assert_array_equal(env.world.positions, default.world.positions)
    s = env.scenario
    s.source(1000.0)  # draws a few legs
    rng = streams.source_generator(5, WAYPOINT_STREAM)
    x0, y0 = s._start
    for point in s._points[1:]:
        u = rng.uniform(-5.0, 5.0, 2)
        assert point == pytest.approx((x0 + u[0], y0 + u[1]))
    first = list(s._points)
    env.reset(seed=5)
    s.source(1000.0)
    assert s._points[:len(first)] == first  # the same seed, the same waypoints
    env.reset()  # no new seed: the stream continues
    s.source(1000.0)
    assert s._points[1] != first[1]
    env.reset(seed=6)
    s.source(1000.0)
    assert s._points[1] != first[1]
    # the start stream of a later episode is unchanged too (no draws from the env's rng)
    default.reset()
    env2 = swarm_env.parallel_env(**kw)
    env2.reset(seed=5)
    env2.scenario.source(5000.0)
    env2.reset()
    np.testing.assert_array_equal(env2.world.positions, default.world.positions)


def test_the_cost_and_the_metrics_follow_the_moving_source():
    env = swarm_env.parallel_env(scenario="moving_source", source_motion="linear",
                                 source_speed=0.1, max_steps=20, dynamics="ideal")
    env.reset(seed=0)
    for _ in range(10):
        _, _, _, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    sx, sy = env.scenario.source(10.0)
    assert sy == pytest.approx(1.0)
    p = env.world.positions
    d = np.hypot(p[:, 0] - sx, p[:, 1] - sy)
    np.testing.assert_allclose(env.cost, d)
    m = infos["robot_0"]["swarm"]
    assert (m["source_x"], m["source_y"]) == pytest.approx((sx, sy))
    assert m["source_distance"] == pytest.approx(d.mean())
    assert m["arrival_time"] is None and m["n_within"] == 0
    json.dumps(m)
    # a swarm placed around the source has arrived at once, and it stays the first time
    angle = np.arange(6) * np.pi / 3
    ring = np.c_[60.0 + 3.0 * np.cos(angle), 3.0 * np.sin(angle)]
    env.reset(seed=0, options={"positions": ring})
    m = env.swarm_metrics()
    assert m.arrival_time == 0.0 and m.n_within == 6
    env.step({a: np.zeros(2) for a in env.agents})
    assert env.swarm_metrics().arrival_time == 0.0


def test_the_default_scenario_infos_are_unchanged():
    _, infos = swarm_env.parallel_env().reset(seed=0)
    assert set(infos["robot_0"]["swarm"]) == {"fitness", "n_collided", "n_operational",
                                              "collided_fraction", "layers_passed"}


def test_options_are_validated():
    with pytest.raises(ConfigError, match="source_motion"):
        swarm_env.parallel_env(source_motion="linear")  # needs scenario='moving_source'
    with pytest.raises(ConfigError, match="speed"):
        swarm_env.parallel_env(scenario="moving_source", source_speed=0.1)  # static
    with pytest.raises(ConfigError, match="motion"):
        swarm_env.parallel_env(scenario="moving_source", source_motion="zigzag")
    with pytest.raises(ConfigError, match="speed"):
        swarm_env.parallel_env(scenario="moving_source", source_motion="linear",
                               source_speed=-1.0)


@pytest.mark.parametrize("motion", ["linear", "circle", "waypoints"])
def test_a_moving_source_must_start_inside_its_box(motion):
    """The motions keep the source 1 m inside the walls: a start outside that box jumped into
    it on the first step (1.05 m at 0.05 m/s), and waypoints clipped to one corner never moved
    the source, so the first step never returned."""
    kw = dict(scenario="moving_source", source_motion=motion, source_speed=0.1,
              source_radius=0.2)
    with pytest.raises(ConfigError, match=r"CourseConfig\.source=\(65\.5, 11\.0\) must lie "
                       r"1\.0 m inside the walls \(x in \[-5\.0, 65\.0\], y in "
                       rf"\[-10\.6, 10\.6\]\) for source_motion='{motion}'"):
        swarm_env.parallel_env(source=(65.5, 11.0), **kw)
    swarm_env.parallel_env(source=(65.5, 11.0), scenario="moving_source")  # static: any start
    env = swarm_env.parallel_env(source=(65.0, 10.6), max_steps=3, **kw)  # the box's corner
    env.reset(seed=0)
    while env.agents:
        env.step({a: np.zeros(2) for a in env.agents})
    assert math.hypot(*(np.subtract(env.scenario.source(3.0), (65.0, 10.6)))) <= 0.3 + 1e-12


def test_parallel_api_and_seed_tests():
    kw = dict(scenario="moving_source", source_motion="waypoints", source_speed=0.1,
              memory="decay", memory_decay=0.01, max_steps=40)
    parallel_api_test(swarm_env.parallel_env(**kw), num_cycles=50)
    parallel_seed_test(lambda: swarm_env.parallel_env(**kw))


def test_evaluate_runs_every_case_on_it(tmp_path):
    from baselines.cases import ALL_CASES
    from baselines.evaluate import main

    code = main(["--out", str(tmp_path), "--scenario", "moving_source", "--source-motion",
                 "circle", "--source-speed", "0.05", "--memory", "decay", "--memory-decay",
                 "0.01", "--repeats", "1", "--max-steps", "15", "--workers", "1",
                 "--no-plots", "--quiet", "--cases", ",".join(ALL_CASES)])
    assert code == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["cases"]) == set(ALL_CASES)
    env = summary["config"]["env"]
    assert env["scenario"] == "moving_source"
    assert env["source"]["motion"] == "circle" and env["memory"]["mode"] == "decay"


def test_the_study_writes_its_table_figure_and_csv(tmp_path):
    from baselines.study_moving_source import moving_source_study

    rows = moving_source_study(tmp_path, repeats=1, cases=("adapted_rpso_dvc",),
                               motions=("linear",), speeds=(0.0, 0.1), decays=(0.01,),
                               env={"max_steps": 25})
    assert len(rows) == 4  # 2 speeds x (static, decay)
    for name in ("episodes.csv", "summary.csv", "distance_curves.csv", "moving_source.png",
                 "results.md"):
        assert (tmp_path / name).stat().st_size > 0
    static0 = next(r for r in rows if r["memory"] == "static" and r["source_speed"] == 0.0)
    assert static0["final_distance_median"] > 5.0  # 25 steps: far from the source


@pytest.mark.parametrize(("motion", "extra", "shown"), [
    ("waypoints", {"source_speed": 1.0, "source_radius": 1e-12}, "SourceConfig.radius=1e-12 m"),
    ("waypoints", {"source_speed": 1e308}, "SourceConfig.radius=5.0 m"),
    ("circle", {"source_speed": 1.0, "source_radius": 1e-320}, "SourceConfig.radius=1e-320 m"),
    ("linear", {"source_speed": 1e308}, "the walls' width (72 m); lower the speed"),
    ("waypoints", {"source_speed": 1e-13, "source_radius": 1e-16, "source": (60.0, 3.0)},
     "SourceConfig.radius=1e-16 m must exceed 6.4e-08 m (1e-9 of the source's coordinates"),
])
def test_a_source_too_fast_for_its_stride_is_refused(motion, extra, shown):
    """Legs of ~0 m made the waypoint draw loop never reach the step's time (a step that
    never returned); a circle's angle and a drift's travel overflowed (a math error, NaN)."""
    with pytest.raises(ConfigError, match=re.escape(shown)):
        swarm_env.parallel_env(scenario="moving_source", source_motion=motion, **extra)


def test_a_source_at_its_largest_stride_steps():
    env = swarm_env.parallel_env(scenario="moving_source", source_motion="waypoints",
                                 source_speed=1.0, source_radius=1e-3, max_steps=3)
    env.reset(seed=0)
    while env.agents:
        obs = env.step({a: np.zeros(2) for a in env.agents})[0]
    assert all(np.isfinite(o).all() for o in obs.values())
