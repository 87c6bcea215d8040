"""World physics: contacts in both dynamics modes, no tunnelling, eq. 12, the speed limit."""

from __future__ import annotations

import numpy as np
import pytest

import swarm_env
from swarm_env.config import SwarmConfig
from swarm_env.course import Course
from swarm_env.robots import HolonomicModel, make_robot_model, saturate
from swarm_env.world import World

MODES = ("ideal", "physics")


def one_robot_env(dynamics: str, circles, start, max_steps: int = 40, **kw):
    env = swarm_env.parallel_env(
        n_robots=len(start), course=circles, dynamics=dynamics, max_steps=max_steps, **kw
    )
    env.reset(seed=0, options={"positions": start})
    return env


def drive(env, command, steps: int):
    """Step with a constant command for every live robot; return the info of robot_0's end."""
    last = {}
    for _ in range(steps):
        if not env.agents:
            break
        _, _, term, _, infos = env.step({a: np.asarray(command, float) for a in env.agents})
        last.update(infos)
        if term.get("robot_0"):
            break
    return last


@pytest.mark.parametrize("dynamics", MODES)
@pytest.mark.parametrize("speed", [0.05, 0.7, 2.9, 3.0, 50.0, 1e9])
def test_robot_driven_at_an_obstacle_collides_and_freezes(dynamics, speed):
    env = one_robot_env(dynamics, [[10.0, 0.0, 0.5]], [[0.0, 0.0]], max_steps=400)
    infos = drive(env, [speed, 0.0], 400)
    assert infos["robot_0"]["collided"], "a robot driven straight at an obstacle must collide"
    assert env.agents == []
    x = env.world.positions[0, 0]
    # stopped exactly at contact: centre distance = radius sum, no penetration (no tunnelling)
    assert x == pytest.approx(10.0 - 1.0, abs=1e-9)
    frozen = env.world.positions.copy()
    assert not env.world.active[0]
    assert np.array_equal(env.world.velocities[0], [0.0, 0.0])
    np.testing.assert_allclose(env.world.body_positions(), frozen, atol=1e-12)


@pytest.mark.parametrize("dynamics", MODES)
@pytest.mark.parametrize("direction", [(1, 0), (-1, 0), (0, 1), (0, -1), (0.6, 0.8)])
def test_robot_driven_at_a_wall_collides(dynamics, direction):
    env = one_robot_env(dynamics, [], [[0.0, 0.0]], max_steps=200)
    infos = drive(env, 3.0 * np.asarray(direction), 200)
    assert infos["robot_0"]["collided"]
    x, y = env.world.positions[0]
    c = env.course
    gaps = [x - c.x_min, c.x_max - x, c.half_height - y, y + c.half_height]
    assert min(gaps) == pytest.approx(0.5, abs=1e-9)  # touching the wall, not through it


@pytest.mark.parametrize("dynamics", MODES)
def test_clear_corridor_never_collides(dynamics):
    # two rows of obstacles 1.2 m apart (free gap) along y = 0; the robot drives between them
    xs = np.arange(5.0, 50.0, 1.5)
    circles = [[x, 1.1, 0.5] for x in xs] + [[x, -1.1, 0.5] for x in xs]
    env = one_robot_env(dynamics, circles, [[0.0, 0.0]], max_steps=18)
    infos = drive(env, [3.0, 0.0], 18)  # 54 m at most: short of the right wall at x = 66
    assert not infos["robot_0"]["collided"]
    assert env.world.active[0]
    assert env.world.positions[0, 0] > 50.0


@pytest.mark.parametrize("dynamics", MODES)
def test_grazing_contact_between_substeps_is_detected(dynamics):
    # The robot passes an obstacle so that the centre distance dips to 0.995 m (< 1 m contact
    # distance) only between two sub-step ends: a discrete overlap test would miss it.
    circles = [[3.15, 0.995, 0.5]]
    env = one_robot_env(dynamics, circles, [[0.0, 0.0]], max_steps=5)
    env.world.velocities[0] = (3.0, 0.0)  # already at speed: straight motion from the start
    infos = drive(env, [3.0, 0.0], 5)
    assert infos["robot_0"]["collided"]
    d = np.hypot(*(env.world.positions[0] - [3.15, 0.995]))
    assert d == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("dynamics", MODES)
def test_head_on_pair_both_disabled_at_contact(dynamics):
    env = one_robot_env(dynamics, [], [[0.0, 5.0], [9.0, 5.0]], max_steps=10)
    term = {}
    while env.agents:
        _, _, term, _, _ = env.step(
            {"robot_0": np.array([3.0, 0.0]), "robot_1": np.array([-3.0, 0.0])}
        )
    assert term == {"robot_0": True, "robot_1": True}  # disabled on the same step
    p = env.world.positions
    assert np.hypot(*(p[0] - p[1])) == pytest.approx(1.0, abs=1e-9)
    assert (p[0, 0] + p[1, 0]) / 2 == pytest.approx(4.5, abs=1e-9)


@pytest.mark.parametrize("dynamics", MODES)
def test_mover_hitting_a_disabled_robot_disables_only_itself(dynamics):
    env = one_robot_env(dynamics, [[4.0, 0.0, 0.5]], [[0.0, 0.0], [-4.0, 0.0], [0.0, 6.0]])
    while "robot_0" in env.agents:
        env.step({a: np.array([3.0, 0.0]) if a == "robot_0" else np.zeros(2) for a in env.agents})
    frozen = env.world.positions[0].copy()
    assert frozen[0] == pytest.approx(3.0, abs=1e-9)
    while "robot_1" in env.agents:
        env.step({a: np.array([3.0, 0.0]) if a == "robot_1" else np.zeros(2) for a in env.agents})
    assert not env.world.active[1] and env.world.active[2]
    assert np.array_equal(env.world.positions[0], frozen)  # the frozen robot did not move
    assert np.hypot(*(env.world.positions[1] - frozen)) == pytest.approx(1.0, abs=1e-9)


def test_a_path_that_curves_back_onto_a_robot_frozen_after_it_passed_touches_it():
    """Robot 0 drives right, brakes and comes back (bounded acceleration: its path curves
    back over itself); robot 1 freezes on an obstacle at a place robot 0 swept earlier in the
    step. The re-test against robot 1's frozen place looked only at robot 0's first contact
    with it (before robot 1 got there) and missed the return: robot 0 passed through it and
    ended the step 0.96 m from its centre, overlapping. It now stops on touching it."""
    env = swarm_env.parallel_env(n_robots=2, course=[[6.1, -0.96, 0.3]], dynamics="physics",
                                 max_steps=5)
    env.reset(seed=0, options={"positions": [[5.0, 0.0], [3.8, -0.96]]})
    env.world.velocities[:] = [[3.0, 0.0], [3.0, 0.0]]
    _, _, terminations, _, infos = env.step({"robot_0": np.array([-3.0, 0.0]),
                                             "robot_1": np.array([3.0, 0.0])})
    assert terminations == {"robot_0": True, "robot_1": True}
    p = env.world.positions
    np.testing.assert_allclose(p[1], [5.3, -0.96], atol=1e-9)  # on the obstacle
    # robot 0 on its way back, at contact with robot 1 (the exact event-driven answer)
    np.testing.assert_allclose(p[0], [5.58, 0.0], atol=1e-9)
    assert np.hypot(*(p[0] - p[1])) == pytest.approx(1.0, abs=1e-9)


def test_ideal_mode_follows_eq_12_exactly():
    env = one_robot_env("ideal", [], [[0.0, 0.0], [0.0, 4.0]], max_steps=50)
    rng = np.random.default_rng(1)
    for _ in range(20):
        before = env.world.positions.copy()
        u = rng.uniform(-0.5, 0.5, (2, 2))
        env.step({"robot_0": u[0], "robot_1": u[1]})
        expected = before + env.dt * saturate(u, 3.0)
        assert np.array_equal(env.world.positions, expected)  # bit for bit: x + Δt·u
        np.testing.assert_array_equal(env.world.velocities, saturate(u, 3.0))


def test_ideal_mode_with_other_dt():
    env = one_robot_env("ideal", [], [[0.0, 0.0]], dt=0.5, physics_dt=0.05, max_steps=5)
    env.step({"robot_0": np.array([1.0, -2.0])})
    assert np.array_equal(env.world.positions[0], [0.5, -1.0])


@pytest.mark.parametrize("dynamics", MODES)
def test_speed_limit_saturates_magnitude(dynamics):
    env = one_robot_env(dynamics, [], [[0.0, 0.0]], max_steps=20)
    obs = None
    for _ in range(6):
        obs, *_ = env.step({"robot_0": np.array([100.0, 100.0])})
    lay = env.obs_layout
    command = obs["robot_0"][lay["last_command"]]
    assert np.hypot(*command) == pytest.approx(3.0, rel=1e-6)
    # saturated by magnitude: direction kept (not per component, which would give (3, 3))
    assert command[0] == pytest.approx(command[1], rel=1e-6)
    speed = np.hypot(*env.world.velocities[0])
    assert speed <= 3.0 + 1e-12


def test_physics_mode_has_bounded_acceleration():
    cfg_accel = 5.0
    env = one_robot_env("physics", [], [[0.0, 0.0]], max_steps=20)
    sub = env.model
    profile = sub.profile(np.array([[3.0, 0.0]]), env.world.velocities)
    steps = np.diff(np.concatenate([np.zeros((1, 1, 2)), profile]), axis=0)
    assert np.all(np.hypot(steps[..., 0], steps[..., 1]) <= cfg_accel * sub.h + 1e-12)
    np.testing.assert_array_equal(profile[-1, 0], [3.0, 0.0])  # arrives, never overshoots
    env.step({"robot_0": np.array([3.0, 0.0])})
    # inertia: from rest the robot covers less than Δt·u in the first step
    assert 0.0 < env.world.positions[0, 0] < 3.0
    np.testing.assert_allclose(env.world.velocities[0], [3.0, 0.0])


def test_saturate_keeps_slow_commands():
    u = np.array([[1.0, 2.0], [0.0, 0.0], [30.0, -40.0]])
    out = saturate(u, 3.0)
    np.testing.assert_array_equal(out[:2], u[:2])
    np.testing.assert_allclose(out[2], [1.8, -2.4])


def test_reset_reuses_the_space_and_forgets_old_contacts():
    cfg = SwarmConfig(n_robots=2).with_overrides(dynamics="ideal")
    world = World(cfg, Course.from_circles([[3.0, 0.0, 0.5]], base=cfg.course),
                  make_robot_model(cfg))
    world.reset(np.array([[0.0, 0.0], [0.0, 3.0]]))
    space = world.space
    world.advance(np.array([[3.0, 0.0], [0.0, 0.0]]))  # robot 0 hits the obstacle
    assert not world.active[0] and world._near  # pymunk still has robot 0's contact
    world.reset(np.array([[1.0, 0.0], [0.0, -3.0]]))
    assert world.space is space  # the static course is built once
    assert world.active.all() and not world._near and not world._touched
    assert len(space.shapes) == 2 + 1 + 4  # two robots, one obstacle, four walls
    np.testing.assert_array_equal(world.body_positions(), [[1.0, 0.0], [0.0, -3.0]])


@pytest.mark.skipif(__import__("swarm_env.robots.holonomic").robots.holonomic.
                    _controller_kernel is None, reason="numba not installed")
def test_compiled_controller_profile_matches_numpy_bit_for_bit():
    from swarm_env.robots import holonomic

    cfg = SwarmConfig(n_robots=5)
    model = HolonomicModel(cfg)
    world = World(cfg, Course.from_circles([], base=cfg.course), model)
    world.reset(np.array([[0.0, 0.0], [0.0, 3.0], [0.0, -3.0], [3.0, 0.0], [-3.0, 0.0]]))
    rng = np.random.default_rng(2)
    for _ in range(50):
        world.velocities[:] = rng.choice([0.0, -0.0, 1.3, -2.9, 3.0], (5, 2))
        u = rng.choice([0.0, 0.5, -3.0, 2.99, 1e-9], (5, 2))
        reference = model.profile(u, world.velocities)
        ref_path = np.concatenate([world.positions[None],
                                   world.positions + world.h * np.cumsum(reference, axis=0)])
        velocity, path = np.empty_like(reference), np.empty_like(ref_path)
        flags = np.empty(world.substeps - 1, dtype=bool)
        holonomic._controller_kernel(u, world.velocities, world.positions, model.max_dv,
                                     world.h, velocity, path, flags)
        assert np.array_equal(velocity, reference) and np.array_equal(path, ref_path)
        assert flags.tolist() == (reference[1:] != reference[:-1]).any(axis=(1, 2)).tolist()


@pytest.mark.skipif(__import__("swarm_env.contacts").contacts.contact_times_kernel is None,
                    reason="numba not installed")
@pytest.mark.parametrize("fixed", [None, (1.25, -0.5)])
def test_compiled_contact_times_match_plain_python_bit_for_bit(fixed):
    """The compiled swept-circle pass gives the plain-Python times, hits and misses alike."""
    import math

    from swarm_env import contacts as _kernels

    rng = np.random.default_rng(7)
    n, segments = 5, 10
    obstacles = np.column_stack([rng.uniform(-4, 4, (12, 2)), rng.uniform(0.2, 1.0, 12)])
    walls = np.array([[-5.0, -5.0, 5.0, -5.0], [-5.0, 5.0, 5.0, 5.0], [0.0, 0.0, 0.0, 0.0]])
    pairs = [(i, k) for i in range(n) for k in range(n + len(obstacles) + len(walls)) if k != i]
    fx, fy = fixed or (math.nan, math.nan)
    for _ in range(20):
        start = rng.uniform(-4, 4, (n, 2))
        path = start + np.cumsum(rng.uniform(-0.3, 0.3, (segments + 1, n, 2)), axis=0)
        path[0] = start
        compiled = np.empty(len(pairs))
        _kernels.contact_times_kernel(path, np.array(pairs), fx, fy, obstacles, walls, n,
                                      0.5, compiled)
        plain = [math.inf] * len(pairs)
        _kernels.contact_times(path.tolist(), pairs, fx, fy, obstacles.tolist(),
                               walls.tolist(), n, 0.5, plain)
        assert compiled.tolist() == plain
        assert 0 < np.isfinite(compiled).sum() < len(pairs)  # hits and misses both tested


@pytest.mark.skipif(__import__("swarm_env.contacts").contacts.resolve_kernel is None,
                    reason="numba not installed")
def test_compiled_contact_resolution_matches_plain_python():
    """Crowded random steps: the compiled pass freezes the same robots, in the same order, at
    the same points as the plain-Python pass (robot–robot chains included)."""
    from swarm_env import contacts as _kernels

    rng = np.random.default_rng(11)
    n, segments, radius = 8, 10, 0.5
    obstacles = np.column_stack([rng.uniform(-3, 3, (6, 2)), rng.uniform(0.2, 0.6, 6)])
    walls = np.array([[-4.0, -4.0, 4.0, -4.0], [-4.0, 4.0, 4.0, 4.0]])
    chains = 0
    for _ in range(40):
        start = rng.uniform(-3, 3, (n, 2))
        path = start + np.cumsum(rng.uniform(-0.25, 0.25, (segments + 1, n, 2)), axis=0)
        path[0] = start
        active = rng.uniform(size=n) < 0.8
        path[:, ~active] = start[~active]
        pairs = [(i, k) for i in range(n) if active[i]
                 for k in range(n + len(obstacles) + len(walls)) if k != i]
        end = path[-1].copy()
        got_active, order = active.copy(), np.empty(n, dtype=np.intp)
        count = _kernels.resolve_kernel(path, np.array(pairs), got_active, np.zeros(n, bool),
                                        end, obstacles, walls, n, radius, order)
        ref_end, ref_active, ref_order = path[-1].tolist(), active.tolist(), [0] * n
        ref_count = _kernels.resolve_contacts(path.tolist(), pairs, ref_active, [False] * n,
                                              ref_end, obstacles.tolist(), walls.tolist(), n,
                                              radius, ref_order)
        assert count == ref_count and order[:count].tolist() == ref_order[:count]
        assert end.tolist() == ref_end and got_active.tolist() == ref_active
        chains += count >= 3
    assert chains > 5  # many steps freeze several robots


@pytest.mark.skipif(__import__("swarm_env.robots.base").robots.base._saturate_kernel is None,
                    reason="numba not installed")
def test_compiled_saturate_matches_numpy():
    from swarm_env.robots.base import _saturate_numpy

    rng = np.random.default_rng(5)
    commands = np.vstack([rng.normal(0, 4, (200, 2)), [[0.0, 0.0], [-0.0, 3.0], [3.0, 0.0],
                          [1e300, -1e300], [1e-320, 0.0], [2.9999999, 0.0]]])
    for speed in (3.0, 0.5, 1e-6):
        assert np.array_equal(saturate(commands, speed), _saturate_numpy(commands, speed))
    huge = np.array([[1.5e308, 1.5e308], [-1.7e308, 1e308], [1e301, 0.0], [0.0, -1e305]])
    assert np.array_equal(saturate(huge, 3.0), _saturate_numpy(huge, 3.0))
    infinite = np.array([[np.inf, 1.0], [1e301, -np.inf]])  # (the envs refuse these)
    with np.errstate(invalid="ignore"):
        assert np.array_equal(saturate(infinite, 3.0), _saturate_numpy(infinite, 3.0),
                              equal_nan=True)


@pytest.mark.parametrize("dynamics", MODES)
def test_a_finite_command_of_any_size_drives_at_max_speed_along_it(dynamics):
    """|u| can overflow float64 (hypot(1.5e308, 1.5e308) is inf) while u is finite: such a
    command saturates along its direction like any other, instead of to 0 (max_speed/inf)."""
    from swarm_env.robots.base import _saturate_numpy

    for u, unit in (([1.5e308, 1.5e308], [0.5**0.5, 0.5**0.5]), ([-1.7e308, 0.0], [-1.0, 0.0]),
                    ([1e308, -1e308], [0.5**0.5, -(0.5**0.5)])):
        env = one_robot_env(dynamics, [], [[0.0, 0.0]], max_steps=5)
        env.step({"robot_0": np.array(u)})
        np.testing.assert_allclose(env.last_command[0], 3.0 * np.array(unit), rtol=1e-12)
        np.testing.assert_allclose(_saturate_numpy(np.array([u]), 3.0)[0],
                                   3.0 * np.array(unit), rtol=1e-12)
        assert np.linalg.norm(env.world.positions[0]) > 0.5  # it moved
