"""The force-driven robot models (``mecanum``, ``diff_drive``): pymunk integrates them.

Every test runs real pymunk bodies through the env or the world; sub-step motion is read from
the world's record of the bodies' positions and angles at the sub-step boundaries
(``world._path``, ``world._angles``), which it reads back from pymunk.
"""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import swarm_env
from baselines.cases import ALL_CASES, make_policy
from swarm_env import ConfigError, SwarmConfig
from swarm_env.config import EpisodeConfig, RobotConfig
from swarm_env.policy import act, rollout
from swarm_env.robots import DiffDriveModel, ForceModel, MecanumModel, diff_drive, mecanum
from swarm_env.tuning import mecanum_speed_bound
from swarm_env.wrappers import VelocityBounds

FORCE_MODELS = ("mecanum", "diff_drive")
SMALL = {"n_robots": 2, "max_steps": 40, "layer_x": (6.0, 9.0), "layer_counts": (3, 4)}


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        yield


def env_at(model: str, start, circles=(), max_steps: int = 60, **kw):
    env = swarm_env.parallel_env(robot_model=model, n_robots=len(start), course=list(circles),
                                 max_steps=max_steps, **kw)
    env.reset(seed=0, options={"positions": start})
    return env


def drive(env, command, steps: int) -> dict:
    last: dict = {}
    for _ in range(steps):
        if not env.agents:
            break
        _, _, term, _, infos = env.step({a: np.asarray(command, float) for a in env.agents})
        last.update(infos)
        if term.get("robot_0"):
            break
    return last


def substep_motion(world) -> tuple[np.ndarray, np.ndarray]:
    """(substeps, N, 2) velocities and (substeps, N) turn rates of the last step, from the
    pymunk positions and angles read at the sub-step boundaries."""
    h = world.h
    return np.diff(world._path, axis=0) / h, np.diff(world._angles, axis=0) / h


# --- API, seeds, selection -------------------------------------------------------------------
@pytest.mark.parametrize("model", FORCE_MODELS)
def test_parallel_api(model):
    parallel_api_test(swarm_env.parallel_env(robot_model=model, **SMALL), num_cycles=60)


@pytest.mark.parametrize("model", FORCE_MODELS)
def test_parallel_seed(model):
    parallel_seed_test(lambda: swarm_env.parallel_env(robot_model=model, **SMALL),
                       num_cycles=60)


@pytest.mark.parametrize(("model", "cls"), [("mecanum", MecanumModel),
                                            ("diff_drive", DiffDriveModel)])
def test_robot_model_keyword_selects_a_force_model(model, cls):
    env = swarm_env.parallel_env(robot_model=model)
    assert type(env.model) is cls and isinstance(env.model, ForceModel)
    assert env.config.robot_model == model
    env.reset(seed=0)
    body = env.world._bodies[0]
    assert body.mass == pytest.approx(RobotConfig.mass)
    assert body.moment == pytest.approx(0.5 * RobotConfig.mass * RobotConfig.radius ** 2)
    with pytest.raises(ConfigError, match="dynamics='physics'"):
        swarm_env.parallel_env(robot_model=model, dynamics="ideal")


def test_heading_is_in_the_diff_drive_observation_only():
    assert "heading" not in swarm_env.parallel_env(robot_model="mecanum").obs_layout
    env = swarm_env.parallel_env(robot_model="diff_drive")
    layout = env.obs_layout
    assert list(layout)[:4] == ["position", "velocity", "last_command", "heading"]
    obs, _ = env.reset(seed=3)
    assert all(obs[a][layout["heading"]][0] == 0.0 for a in env.agents)  # start facing +x
    for _ in range(5):
        obs, *_ = env.step({a: np.array([-1.0, 2.0]) for a in env.agents})
    for a in env.agents:
        i = env.agent_name_mapping[a]
        expected = diff_drive.wrap_angle(env.world._bodies[i].angle)
        assert obs[a][layout["heading"]][0] == pytest.approx(expected, abs=1e-6)  # float32
        assert -math.pi <= obs[a][layout["heading"]][0] < math.pi


@pytest.mark.parametrize(("field", "value"), [("mass", 0.0), ("wheel_radius", -1.0),
                                              ("half_track", math.nan), ("damping", -0.1),
                                              ("max_turn_rate", 0.0), ("max_turn_accel", -2.0)])
def test_config_rejects_bad_model_parameters(field, value):
    with pytest.raises(ConfigError, match=f"RobotConfig.{field}"):
        RobotConfig(**{field: value})


def test_mecanum_rejects_a_damping_that_reverses_velocity():
    # refused by the config itself (it was accepted there and refused only by the env, so a
    # stored config with it loaded without a word)
    with pytest.raises(ConfigError, match=r"RobotConfig\.damping=10\.0 times physics_dt=0\.1 "
                       r"must be < 1"):
        SwarmConfig(robot=RobotConfig(model="mecanum", damping=10.0))



@pytest.mark.parametrize(("model", "field", "value", "readers"), [
    ("holonomic", "damping", 10.0, "['mecanum']"),
    ("holonomic", "mass", 50.0, "['mecanum', 'diff_drive']"),
    ("mecanum", "max_turn_rate", 1.0, "['diff_drive']"),
    ("diff_drive", "wheel_radius", 0.2, "['mecanum']"),
])
def test_a_robot_field_the_model_does_not_read_is_refused(model, field, value, readers):
    """A model-specific field set for a model that never reads it was accepted and ignored
    (a holonomic robot with damping=10 ran as the default one)."""
    with pytest.raises(ConfigError, match=re.escape(
            f"RobotConfig.{field}={value!r} is not read by robot model {model!r}, which would "
            f"ignore it; models that read it: {readers}")):
        SwarmConfig(robot=RobotConfig(model=model, **{field: value}))
    with pytest.raises(ConfigError, match="robot model 'ideal'"):  # the kinematic model
        SwarmConfig(robot=RobotConfig(**{field: value}), episode=EpisodeConfig(dynamics="ideal"))
    SwarmConfig(robot=RobotConfig(model="mecanum", damping=0.5, mass=50.0, wheel_radius=0.2))
    SwarmConfig(robot=RobotConfig(model="diff_drive", mass=50.0, max_turn_rate=1.0))


# --- positions come from pymunk; determinism -------------------------------------------------
@pytest.mark.parametrize("model", FORCE_MODELS)
def test_env_positions_are_the_pymunk_bodies(model):
    env = swarm_env.parallel_env(robot_model=model, max_steps=80)
    obs, _ = env.reset(seed=1)
    policy = make_policy("original_rpso_rho0.5", env)  # collides: frozen robots too
    policy.reset(1)
    for _ in range(80):
        if not env.agents:
            break
        obs, *_ = env.step(act(policy, obs, list(env.agents)))
        world = env.world
        np.testing.assert_array_equal(world.positions, world.body_positions())
        velocities = np.array([tuple(b.velocity) for b in world._bodies])
        np.testing.assert_array_equal(world.velocities, velocities)
        np.testing.assert_array_equal(env.model.heading, [b.angle for b in world._bodies])
        live = world.active
        np.testing.assert_array_equal(world._path[-1][live], world.positions[live])
    assert not env.world.active.all(), "the test wants frozen robots too"


@pytest.mark.parametrize("model", FORCE_MODELS)
def test_same_seed_same_episode_bit_for_bit(model):
    def run() -> list[np.ndarray]:
        env = swarm_env.parallel_env(robot_model=model, max_steps=150)
        policy = make_policy("adapted_rpso_dvc", env)
        obs, _ = env.reset(seed=7)
        policy.reset(7)
        out = []
        while env.agents:
            obs, *_ = env.step(act(policy, obs, list(env.agents)))
            out.append(env.observation_array())
        return out

    a, b = run(), run()
    assert len(a) == len(b) == 150
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("model", FORCE_MODELS)
def test_reset_forgets_the_last_episode(model):
    env = swarm_env.parallel_env(robot_model=model, max_steps=30)

    def episode() -> np.ndarray:
        env.reset(seed=4)
        for k in range(30):
            env.step({a: np.array([2.0 * math.cos(k), 2.0 * math.sin(k)]) for a in env.agents})
        return env.observation_array()

    first = episode()
    np.testing.assert_array_equal(first, episode())
    fresh = swarm_env.parallel_env(robot_model=model, max_steps=30)
    env = fresh
    np.testing.assert_array_equal(first, episode())


@pytest.mark.parametrize("model", FORCE_MODELS)
def test_compiled_controller_matches_plain_python_bit_for_bit(model):
    module = mecanum if model == "mecanum" else diff_drive
    if module._forces_kernel is None:
        pytest.skip("numba not installed")
    env = swarm_env.parallel_env(robot_model=model, n_robots=5)
    m = env.model
    rng = np.random.default_rng(0)
    state = np.zeros((6, 6))
    state[:5] = rng.normal(scale=2.0, size=(5, 6))
    u = rng.normal(scale=3.0, size=(5, 2))
    active = np.array([True, True, False, True, True])
    args = (u, state, active, m.params)
    plain, compiled = np.zeros((6, 3)), np.zeros((6, 3))
    module._forces(*args, plain)
    module._forces_kernel(*args, compiled)
    np.testing.assert_array_equal(plain, compiled)
    assert not plain[2].any()  # a frozen robot gets no force
    # many commands below the speed clamp, each from a velocity near it (the rows above all
    # saturate, which hid a plain-Python hypot rounding unlike the compiled one)
    n = 4000
    u = rng.uniform(-2.0, 2.0, (n, 2))
    state = np.zeros((n + 1, 6))
    state[:n, 0] = np.arctan2(u[:, 1], u[:, 0]) + rng.normal(scale=0.3, size=n)
    state[:n, 3:5] = 0.99 * u
    state[:n, 5] = rng.normal(scale=0.5, size=n)
    args = (u, state, np.ones(n, dtype=bool), m.params)
    plain, compiled = np.zeros((n + 1, 3)), np.zeros((n + 1, 3))
    module._forces(*args, plain)
    module._forces_kernel(*args, compiled)
    np.testing.assert_array_equal(plain, compiled)


_EPISODES_CODE = """
import hashlib, sys
import numpy as np
import swarm_env
digest = hashlib.sha256()
for model in ("mecanum", "diff_drive"):
    env = swarm_env.parallel_env(robot_model=model, n_robots=6, max_steps=150)
    for seed in range(8):
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        while env.agents:
            obs, rewards, *_ = env.step({a: rng.uniform(-3.0, 3.0, 2) for a in env.agents})
            for a in sorted(obs):
                digest.update(obs[a].tobytes() + np.float64(rewards[a]).tobytes())
print(digest.hexdigest())
"""


def test_force_model_episodes_are_the_same_without_numba():
    """Whole episodes of both force models, compiled and in plain Python (a subprocess with
    SWARM_ENV_NO_NUMBA=1), bit for bit: the plain path once took CPython's math.hypot, which
    rounds unlike the C library's hypot numba compiles, and 3 of 40 diff_drive episodes
    drifted apart."""
    import os
    import subprocess
    import sys

    if diff_drive._forces_kernel is None:
        pytest.skip("numba not installed")
    root = Path(__file__).parents[1]
    runs = [subprocess.run([sys.executable, "-c", _EPISODES_CODE], capture_output=True,
                           text=True, timeout=600, cwd=root,
                           env={**os.environ, **extra})
            for extra in ({}, {"SWARM_ENV_NO_NUMBA": "1"})]
    for run in runs:
        assert run.returncode == 0, run.stderr
    assert runs[0].stdout == runs[1].stdout


# --- mecanum ---------------------------------------------------------------------------------
def top_speed(direction_deg: float, steps: int = 8) -> tuple[float, float]:
    """(speed from odometry, speed from the displacement over the last 5 steps) of one mecanum
    robot commanded at 3 m/s toward ``direction_deg`` from rest (through an empty course)."""
    phi = math.radians(direction_deg)
    unit = np.array([math.cos(phi), math.sin(phi)])
    env = env_at("mecanum", [[30.0, 0.0] - 10.0 * unit], max_steps=steps)
    command = 3.0 * unit
    positions = []
    for _ in range(steps):
        env.step({"robot_0": command})
        positions.append(env.world.positions[0].copy())
    assert env.world.active[0]
    travelled = np.hypot(*(positions[-1] - positions[-6])) / (5 * env.dt)
    return float(np.hypot(*env.world.velocities[0])), float(travelled)


def test_mecanum_top_speed_at_45_degrees_is_1_over_sqrt2_of_an_axis():
    axis, axis_travel = top_speed(0.0)
    diagonal, diagonal_travel = top_speed(45.0)
    assert axis == pytest.approx(3.0, rel=1e-12)
    # Tolerance 1e-9: once the force limit no longer binds, the controller reaches its
    # wheel-limited set-point in one sub-step (deadbeat), so the steady speed is exact up to
    # the rounding of v + h·F/m (~1e-15 relative); no estimation error is involved.
    assert diagonal / axis == pytest.approx(1.0 / math.sqrt(2.0), rel=1e-9)
    assert diagonal_travel / axis_travel == pytest.approx(1.0 / math.sqrt(2.0), rel=1e-9)
    for deg in (10.0, 30.0, 60.0, 135.0, 200.0):  # the whole diamond |v_x| + |v_y| <= 3 m/s
        speed, _ = top_speed(deg)
        assert speed == pytest.approx(mecanum_speed_bound(math.radians(deg), 3.0), rel=1e-9)


@pytest.mark.parametrize("direction_deg", [0.0, 45.0, 90.0, 180.0])
def test_mecanum_from_rest_approaches_the_command_at_the_force_limit(direction_deg):
    phi = math.radians(direction_deg)
    env = env_at("mecanum", [[30.0, 0.0]])
    model, world = env.model, env.world
    heading = np.array([math.cos(phi), math.sin(phi)])
    target = mecanum_speed_bound(phi, 3.0)
    env.step({"robot_0": 3.0 * heading})
    v, _ = substep_motion(world)
    speeds = v[:, 0] @ heading
    lateral = v[:, 0] @ np.array([-heading[1], heading[0]])
    np.testing.assert_allclose(lateral, 0.0, atol=1e-12)  # straight toward the command
    # the wheel-force bound along this direction: |F_x| + |F_y| <= 4 f_max (a diamond, like the
    # speed limit), so the motor acceleration is max_accel · bound(φ)/max_speed
    a_limit = model.wheel_force_max * 4.0 / model.mass * target / 3.0
    expected, vk = [], 0.0
    for _ in range(world.substeps):
        expected.append(vk)  # the velocity held during the sub-step
        vk = vk + world.h * (a_limit - model.damping * vk)  # force-limited until arrival
        vk = min(vk, target)
    np.testing.assert_allclose(speeds, expected, rtol=1e-9, atol=1e-12)
    assert world.velocities[0] @ heading == pytest.approx(vk, rel=1e-9)
    for _ in range(3):
        env.step({"robot_0": 3.0 * heading})
    assert np.hypot(*world.velocities[0]) == pytest.approx(target, rel=1e-12)  # arrived


def test_mecanum_wheel_speeds_stay_within_the_limit():
    env = swarm_env.parallel_env(robot_model="mecanum", max_steps=100)
    rng = np.random.default_rng(5)
    env.reset(seed=5)
    model = env.model
    peak = 0.0
    for _ in range(100):
        if not env.agents:
            break
        env.step({a: rng.uniform(-3.0, 3.0, 2) for a in env.agents})
        v, w = substep_motion(env.world)
        assert np.abs(w).max() == 0.0  # the heading hold keeps θ = 0: body frame = world
        peak = max(peak, np.abs(model.wheel_speeds(v)).max())
    assert peak <= model.wheel_speed_max * (1 + 1e-12)
    assert peak > 0.9 * model.wheel_speed_max  # random commands do reach the limit


# --- differential drive ----------------------------------------------------------------------
def test_diff_drive_turns_first_without_lateral_motion():
    env = env_at("diff_drive", [[0.0, 0.0]])
    world = env.world
    env.step({"robot_0": np.array([0.0, 3.0])})  # perpendicular to the heading 0, from rest
    v, w = substep_motion(world)
    np.testing.assert_array_equal(v[0, 0], [0.0, 0.0])  # nothing moves in the first sub-step
    assert w[1, 0] > 0.0  # ... but the robot starts turning toward +y
    assert abs(v[1, 0] @ [math.cos(world._angles[1, 0]), math.sin(world._angles[1, 0])]) < 1e-12
    theta = world._angles[:-1, 0]
    lateral = -v[:, 0, 0] * np.sin(theta) + v[:, 0, 1] * np.cos(theta)  # body-frame y
    np.testing.assert_allclose(lateral, 0.0, atol=1e-12)  # never sideways, in any sub-step
    assert np.all(np.diff(world._angles[:, 0]) >= 0.0)


@pytest.mark.parametrize("seed", [0, 1])
def test_diff_drive_respects_its_bounds(seed):
    env = swarm_env.parallel_env(robot_model="diff_drive", max_steps=120)
    env.reset(seed=seed)
    model, world = env.model, env.world
    rng = np.random.default_rng(seed)
    last_forward = np.zeros(env.n_robots)  # the speed held in the previous sub-step
    last_turn = np.zeros(env.n_robots)
    peaks = np.zeros(4)  # |v|, |ω|, |dv/dt|, |dω/dt|
    for _ in range(120):
        if not env.agents:
            break
        env.step({a: rng.uniform(-3.0, 3.0, 2) for a in env.agents})
        v, w = substep_motion(world)
        theta = world._angles[:-1]
        forward = v[..., 0] * np.cos(theta) + v[..., 1] * np.sin(theta)
        lateral = -v[..., 0] * np.sin(theta) + v[..., 1] * np.cos(theta)
        live = world.active  # robots that collided in this step were put back: skip them
        if live.any():
            np.testing.assert_allclose(lateral[:, live], 0.0, atol=1e-9)  # no sliding
            fwd = np.concatenate([last_forward[None], forward])[:, live]
            turn = np.concatenate([last_turn[None], w])[:, live]
            peaks = np.maximum(peaks, [np.abs(fwd).max(), np.abs(turn).max(),
                                       np.abs(np.diff(fwd, axis=0)).max() / world.h,
                                       np.abs(np.diff(turn, axis=0)).max() / world.h])
        last_forward, last_turn = forward[-1], w[-1]
    eps = 1e-9
    assert peaks[0] <= model.max_speed + eps
    assert peaks[1] <= model.max_turn_rate + eps
    assert peaks[2] <= model.max_accel + eps
    assert peaks[3] <= model.max_turn_accel + eps
    # the bounds bind: random commands drive the robot to its limits
    assert peaks[1] > 0.9 * model.max_turn_rate and peaks[3] > 0.9 * model.max_turn_accel
    assert peaks[2] > 0.9 * model.max_accel


@pytest.mark.parametrize("target", [(0.0, 2.0), (1.0, 1.0), (-1.0, 2.0), (0.3, -2.0),
                                    (2.0, 0.05)])
def test_diff_drive_turns_onto_the_command_without_passing_it(target):
    """The turn law stops on the commanded direction: the continuous √(2·α_max·|e|) set-point
    overshot a 90° turn from rest by 5.2° in sub-steps and swung back (settled at sub-step 18;
    now 12)."""
    env = env_at("diff_drive", [[30.0, 0.0]])
    goal = math.atan2(target[1], target[0])
    if abs(goal) > math.pi / 2:  # the robot aims its back at a command behind it
        goal -= math.copysign(math.pi, goal)
    angles = []
    for _ in range(4):
        env.step({"robot_0": np.array(target)})
        angles += env.world._angles[1:, 0].tolist()
    error = goal - np.array(angles)
    assert np.all(np.sign(error[0]) * error >= -1e-12), np.degrees(error).min()  # never past
    assert error[-1] == pytest.approx(0.0, abs=1e-12)


def test_the_stopping_turn_rate_stops_exactly_on_the_angle():
    from swarm_env.robots import diff_drive

    alpha, h = 4.0, 0.1
    for e in [0.0, 1e-6, 0.04, 0.0399999, 0.04000001, 0.12, 0.5, math.pi / 2, math.pi, 40.0]:
        w = diff_drive._stopping_turn_rate(e, alpha, h)
        # braked by α·h per sub-step from w, the body turns exactly e more
        turned, rate = 0.0, w
        while rate > 0.0:
            turned += h * rate
            rate -= alpha * h
        assert turned == pytest.approx(e, rel=1e-9, abs=1e-15), e
        if e > 1.0:
            assert w == pytest.approx(math.sqrt(2 * alpha * e), rel=0.15)  # the continuous law


def test_diff_drive_drives_backward_to_a_command_behind_it():
    env = env_at("diff_drive", [[30.0, 0.0]])
    for _ in range(3):
        env.step({"robot_0": np.array([-2.0, 0.0])})
    assert env.world.velocities[0, 0] == pytest.approx(-2.0, rel=1e-12)
    assert env.model.heading[0] == 0.0  # no turn needed


# --- contacts and tunnelling, as for the existing models -------------------------------------
@pytest.mark.parametrize("model", FORCE_MODELS)
@pytest.mark.parametrize("speed", [0.05, 0.7, 3.0, 1e9])
def test_robot_driven_at_an_obstacle_collides_and_freezes(model, speed):
    env = env_at(model, [[0.0, 0.0]], [[10.0, 0.0, 0.5]], max_steps=400)
    infos = drive(env, [speed, 0.0], 400)
    assert infos["robot_0"]["collided"]
    assert env.world.positions[0, 0] == pytest.approx(9.0, abs=1e-9)  # at contact, no overlap
    assert np.array_equal(env.world.velocities[0], [0.0, 0.0])
    np.testing.assert_array_equal(env.world.body_positions(), env.world.positions)


@pytest.mark.parametrize("model", FORCE_MODELS)
@pytest.mark.parametrize("direction", [(1, 0), (0, 1), (0, -1), (-0.6, 0.8)])
def test_robot_driven_at_a_wall_collides(model, direction):
    env = env_at(model, [[0.0, 0.0]], max_steps=200)
    infos = drive(env, 3.0 * np.asarray(direction), 200)
    assert infos["robot_0"]["collided"]
    x, y = env.world.positions[0]
    c = env.course
    assert min(x - c.x_min, c.x_max - x, c.half_height - y, y + c.half_height) == pytest.approx(
        0.5, abs=1e-9)


@pytest.mark.parametrize("model", FORCE_MODELS)
def test_grazing_contact_between_substeps_is_detected(model):
    env = env_at(model, [[0.0, 0.0]], [[3.15, 0.995, 0.5]], max_steps=5)
    env.world._bodies[0].velocity = (3.0, 0.0)  # already at speed along the heading
    infos = drive(env, [3.0, 0.0], 5)
    assert infos["robot_0"]["collided"]
    assert np.hypot(*(env.world.positions[0] - [3.15, 0.995])) == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("model", FORCE_MODELS)
def test_head_on_pair_both_disabled_at_contact(model):
    env = env_at(model, [[0.0, 5.0], [9.0, 5.0]], max_steps=10)
    term: dict = {}
    while env.agents:
        _, _, term, _, _ = env.step({"robot_0": np.array([3.0, 0.0]),
                                     "robot_1": np.array([-3.0, 0.0])})
    assert term == {"robot_0": True, "robot_1": True}
    p = env.world.positions
    assert np.hypot(*(p[0] - p[1])) == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("model", FORCE_MODELS)
def test_frozen_robot_is_held_still_and_a_mover_hitting_it_freezes_alone(model):
    env = env_at(model, [[0.0, 0.0], [-4.0, 0.0], [0.0, 6.0]], [[4.0, 0.0, 0.5]])
    while "robot_0" in env.agents:
        env.step({a: np.array([3.0, 0.0]) if a == "robot_0" else np.zeros(2) for a in env.agents})
    frozen = env.world.positions[0].copy()
    heading = env.model.heading[0]
    assert frozen[0] == pytest.approx(3.0, abs=1e-9)
    while "robot_1" in env.agents:
        env.step({a: np.array([3.0, 0.0]) if a == "robot_1" else np.zeros(2) for a in env.agents})
    assert not env.world.active[1] and env.world.active[2]
    assert np.array_equal(env.world.positions[0], frozen)
    assert env.model.heading[0] == heading and env.world._bodies[0].angular_velocity == 0.0
    assert np.hypot(*(env.world.positions[1] - frozen)) == pytest.approx(1.0, abs=1e-9)


def test_diff_drive_frozen_heading_is_the_heading_at_contact():
    env = env_at("diff_drive", [[20.0, 0.0]], [[22.2, 2.2, 0.5]], max_steps=40)
    drive(env, [2.0, 2.0], 40)  # turns while it accelerates toward the obstacle
    assert not env.world.active[0]
    path, angles = env.world._path[:, 0], env.world._angles[:, 0]
    p = env.world.positions[0]
    s = next(k for k in range(len(path) - 1)
             if np.hypot(*(p - path[k])) + np.hypot(*(path[k + 1] - p))
             <= np.hypot(*(path[k + 1] - path[k])) + 1e-9)
    lo, hi = sorted((angles[s], angles[s + 1]))
    assert lo <= env.model.heading[0] <= hi


# --- the baselines and the wrapper run unchanged --------------------------------------------
@pytest.mark.parametrize("model", FORCE_MODELS)
def test_every_baseline_runs(model):
    env = swarm_env.parallel_env(robot_model=model, max_steps=15)
    for case in ALL_CASES:
        result = rollout(env, make_policy(case, env), seed=2)
        assert 1 <= result.steps <= 15 and np.isfinite(result.final_fitness)


@pytest.mark.parametrize("model", FORCE_MODELS)
@pytest.mark.parametrize("mode", ["pso", "clip"])
def test_velocity_bounds_wrapper_runs(model, mode):
    wrapper = VelocityBounds(swarm_env.parallel_env(robot_model=model, n_robots=3,
                                                    max_steps=10), mode=mode)
    parallel_api_test(wrapper, num_cycles=12)


# --- the tuning theory on the mecanum model --------------------------------------------------
def test_mecanum_tuning_fits_the_box_of_commands_inside_the_wheel_diamond():
    from swarm_env.tuning import mecanum_desired_speed, mecanum_tuning

    assert mecanum_speed_bound(0.0, 3.0) == pytest.approx(3.0)
    assert mecanum_speed_bound(math.pi / 4, 3.0) == pytest.approx(3.0 / math.sqrt(2.0))
    assert mecanum_desired_speed(3.0) == pytest.approx(0.9 * 3.0 / math.sqrt(2.0))
    t = mecanum_tuning(beta=0.9, dt=1.0, ratios=(1.0, 1.0, 2.0))
    assert t.U == pytest.approx(mecanum_desired_speed(3.0))
    assert 2.0 * t.U_j <= 3.0  # the box corner (U_j, U_j) is inside |v_x| + |v_y| <= 3
    assert t.decel_max <= 5.0 / math.sqrt(2.0)  # braking fits the diagonal force limit
    # Table 1's holonomic tuning (U = 2.7) does not fit: its corners need 3.82 m/s
    from swarm_env.tuning import from_guideline

    holonomic = from_guideline(2.7, 0.9, 1.0)
    assert 2.0 * holonomic.U_j > 3.0
    assert mecanum_speed_bound(math.pi / 4, 3.0) < holonomic.U


def test_a_turn_acceleration_too_small_for_the_turn_law_is_refused():
    """α_max·h² below ~4e-38 made the compiled turn law's braking count overflow an int64
    (a step that never returned); the bound 1e-12 keeps it to millions at most."""
    with pytest.raises(ConfigError, match=re.escape(
            "RobotConfig.max_turn_accel=1e-37 rad/s² with physics_dt=0.1 s: "
            "max_turn_accel·physics_dt² must be >= 1e-12")):
        swarm_env.parallel_env(config=SwarmConfig(robot=RobotConfig(model="diff_drive",
                                                                    max_turn_accel=1e-37)))
    env = swarm_env.parallel_env(config=SwarmConfig(
        robot=RobotConfig(model="diff_drive", max_turn_accel=1e-10)), max_steps=2)
    env.reset(seed=0)
    while env.agents:
        env.step({a: np.array([0.0, 3.0]) for a in env.agents})
