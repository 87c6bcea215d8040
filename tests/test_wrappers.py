"""Tests of swarm_env.wrappers.VelocityBounds: the adapted-PSO bounds (Theorems 1-2, eqs. 25-30).

The property tests drive real episodes with arbitrary action sequences and check what the wrapper
passes to the env (captured by a recording wrapper underneath it) and, with ideal dynamics, what
the robots actually do.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from hypothesis import Phase, given, settings
from hypothesis import strategies as st
from pettingzoo.test import parallel_api_test
from pettingzoo.utils.wrappers import BaseParallelWrapper

import swarm_env
from swarm_env.tuning import GuidelineError, Tuning, from_guideline
from swarm_env.wrappers import VelocityBounds

STEPS = 20
TOL = 1e-9  # on the float64 commands the wrapper sends
OBS_TOL = 1e-5  # on float32 observed velocities (|v| < 3)
POS_TOL = 1e-4  # on velocities from float32 position differences (|x| < 70 m)
SQRT2 = math.sqrt(2.0)
# Skip the explain phase: it replays a failing episode hundreds of times (~10 s per failure).
PHASES = tuple(p for p in Phase if p is not Phase.explain)
TWO_ROBOTS = [[0.0, 0.0], [0.0, 3.0]]


class Recorder(BaseParallelWrapper):
    """Sits under VelocityBounds: records every action dict it is handed and what it returns."""

    def __init__(self, env: Any) -> None:
        super().__init__(env)
        self.sent: list[dict[str, np.ndarray]] = []
        self.returned: list[tuple[Any, ...]] = []

    def step(self, actions: Any) -> Any:
        self.sent.append({a: np.array(v, dtype=np.float64) for a, v in actions.items()})
        out = self.env.step(actions)
        self.returned.append(out)
        return out


def make(mode: str = "pso", **env_kw: Any) -> tuple[VelocityBounds, Recorder]:
    kw = {"n_robots": 2, "max_steps": STEPS, "dynamics": "ideal"} | env_kw
    rec = Recorder(swarm_env.parallel_env(**kw))
    return VelocityBounds(rec, mode=mode), rec


def free_robot(mode: str = "pso", **kw: Any) -> tuple[VelocityBounds, Recorder]:
    """One robot on a course without obstacles (nothing to hit for ~60 m)."""
    return make(mode, course=[], n_robots=1, max_steps=60, **kw)


def check_commands(tuning: Tuning, sent: list[dict[str, np.ndarray]]) -> None:
    """Assert eqs. 25-30 (per component, eq. 27 corrected) on a sequence of commands from rest."""
    w, c, u_j, dt = tuning.omega, tuning.c_hat, tuning.U_j, tuning.dt
    prev: dict[str, np.ndarray] = {}
    for k, step in enumerate(sent):
        for agent, u in step.items():
            u0 = prev.get(agent, np.zeros(2))
            where = f"step {k}, {agent}: u[k]={u0.tolist()}, u[k+1]={u.tolist()}"
            assert u.shape == (2,), where
            assert np.all(np.abs(u) <= u_j + TOL), f"|u_j| > U_j (eq. 25) at {where}"
            assert np.hypot(*u) <= tuning.U + TOL, f"|u| > U (eq. 28) at {where}"
            du = u - u0
            assert np.all(np.abs(du) <= tuning.decel_max_j * dt + TOL), f"|du_j| > 2c at {where}"
            speed_up = np.abs(u) - np.abs(u0)
            assert np.all(speed_up <= tuning.accel_max_j * dt + TOL), f"speed-up > A+_j at {where}"
            assert np.all(u >= w * u0 - c - TOL), f"below the reachable box at {where}"
            assert np.all(u <= w * u0 + c + TOL), f"above the reachable box at {where}"
            prev[agent] = u


# ---------------------------------------------------------------------------------------------
# Action sequences: huge values, sign flips, zeros, in-box values
# ---------------------------------------------------------------------------------------------

component = st.one_of(
    st.just(0.0),
    st.sampled_from([1e6, -1e6, 1e300, -1e300, 1.0, -1.0, 1.909, -1.909]),
    st.floats(-1.0, 1.0),
    st.floats(-2.0, 2.0),
    st.floats(-1e6, 1e6),
)
vector = st.tuples(component, component)
random_sequence = st.lists(vector, min_size=STEPS, max_size=STEPS)
flip_sequence = st.builds(
    lambda v: [(v[0] * (-1) ** k, v[1] * (-1) ** k) for k in range(STEPS)], vector
)
zero_sequence = st.just([(0.0, 0.0)] * STEPS)
sequence = st.one_of(random_sequence, flip_sequence, zero_sequence)
start = st.one_of(st.none(), st.just(TWO_ROBOTS))


@dataclass
class Trace:
    wrapper: VelocityBounds
    recorder: Recorder
    actions: list[dict[str, np.ndarray]] = field(default_factory=list)
    obs: list[dict[str, np.ndarray]] = field(default_factory=list)  # obs[0] from reset
    infos: list[dict[str, dict[str, Any]]] = field(default_factory=list)
    terminated: list[dict[str, bool]] = field(default_factory=list)


def run(mode: str, seqs: list[list[tuple[float, float]]], seed: int, positions: Any) -> Trace:
    wrapper, rec = make(mode)
    options = None if positions is None else {"positions": positions}
    obs, infos = wrapper.reset(seed=seed, options=options)
    trace = Trace(wrapper, rec, obs=[obs], infos=[infos])
    for k in range(STEPS):
        if not wrapper.agents:
            break
        actions = {a: np.array(seqs[int(a[-1])][k]) for a in wrapper.agents}
        obs, _, terminated, _, infos = wrapper.step(actions)
        trace.actions.append(actions)
        trace.obs.append(obs)
        trace.infos.append(infos)
        trace.terminated.append(terminated)
    return trace


episode = st.tuples(
    st.sampled_from(["pso", "clip"]), st.tuples(sequence, sequence), st.integers(0, 2**16), start
)


@settings(max_examples=80, deadline=None, phases=PHASES)
@given(episode)
def test_commands_obey_the_bounds(ep: Any) -> None:
    mode, seqs, seed, positions = ep
    trace = run(mode, list(seqs), seed, positions)
    assert trace.recorder.sent, "the episode did not step"
    check_commands(trace.wrapper.tuning, trace.recorder.sent)


@settings(max_examples=60, deadline=None, phases=PHASES)
@given(episode)
def test_commands_follow_the_mode_and_are_reported(ep: Any) -> None:
    """Independent recomputation of each mode's rule; infos and obs agree with what was sent."""
    mode, seqs, seed, positions = ep
    trace = run(mode, list(seqs), seed, positions)
    t = trace.wrapper.tuning
    lay = trace.wrapper.unwrapped.obs_layout
    prev: dict[str, np.ndarray] = {a: np.zeros(2) for a in trace.obs[0]}
    for agent in trace.obs[0]:
        assert trace.infos[0][agent]["velocity_bounds"] == {"clipped": False, "command": [0, 0]}
    for k, (actions, sent) in enumerate(zip(trace.actions, trace.recorder.sent, strict=True)):
        assert set(sent) == set(actions)
        obs, infos = trace.obs[k + 1], trace.infos[k + 1]
        for agent, a in actions.items():
            u0, u = prev[agent], sent[agent]
            if mode == "pso":
                a_in = np.clip(a, -1.0, 1.0)
                expected = t.omega * u0 + t.c_hat * a_in  # eq. 17, bounded form
                clipped = bool(np.any(np.abs(a) > 1.0))
            else:
                low = np.maximum(t.omega * u0 - t.c_hat, -t.U_j)
                high = np.minimum(t.omega * u0 + t.c_hat, t.U_j)
                expected = np.clip(a, low, high)
                clipped = bool(np.any((a < low) | (a > high)))
            np.testing.assert_allclose(u, expected, rtol=0, atol=1e-12)
            report = infos[agent]["velocity_bounds"]
            assert report == {"clipped": clipped, "command": u.tolist()}
            assert isinstance(report["clipped"], bool)
            # The env did not saturate the command: its u[k] (obs last_command) is ours.
            np.testing.assert_allclose(obs[agent][lay["last_command"]], u, atol=OBS_TOL)
            prev[agent] = u
        # Observations pass through unchanged (the very objects the env returned).
        assert obs is trace.recorder.returned[k][0]


@settings(max_examples=60, deadline=None, phases=PHASES)
@given(episode)
def test_ideal_robots_move_within_the_bounds(ep: Any) -> None:
    """With ideal dynamics the measured velocity and displacement/dt obey eqs. 25-30 too."""
    mode, seqs, seed, positions = ep
    trace = run(mode, list(seqs), seed, positions)
    t = trace.wrapper.tuning
    lay = trace.wrapper.unwrapped.obs_layout
    pos, vel = lay["position"], lay["velocity"]
    measured: list[dict[str, np.ndarray]] = []
    moved: list[dict[str, np.ndarray]] = []
    for k in range(len(trace.actions)):
        before, after = trace.obs[k], trace.obs[k + 1]
        live = [a for a in trace.actions[k] if not trace.terminated[k][a]]
        measured.append({a: after[a][vel].astype(np.float64) for a in live})
        disp = {
            a: (after[a][pos].astype(np.float64) - before[a][pos]) / t.dt for a in trace.actions[k]
        }
        for agent, d in disp.items():  # a collided robot stops short: magnitudes still hold
            assert np.all(np.abs(d) <= t.U_j + POS_TOL), (k, agent, d)
            assert np.hypot(*d) <= t.U + POS_TOL, (k, agent, d)
        moved.append({a: disp[a] for a in live})
    for series, tol in ((measured, OBS_TOL), (moved, POS_TOL)):
        prev: dict[str, np.ndarray] = {}
        for k, step in enumerate(series):
            for agent, v in step.items():
                v0 = prev.get(agent, np.zeros(2))
                assert np.all(np.abs(v) <= t.U_j + tol), (k, agent, v)
                assert np.hypot(*v) <= t.U + tol, (k, agent, v)
                assert np.all(np.abs(v - v0) <= t.decel_max_j * t.dt + tol), (k, agent, v0, v)
                assert np.all(v >= t.omega * v0 - t.c_hat - tol), (k, agent, v0, v)
                assert np.all(v <= t.omega * v0 + t.c_hat + tol), (k, agent, v0, v)
                # the measured velocity is the command that was sent
                np.testing.assert_allclose(v, trace.recorder.sent[k][agent], atol=tol)
                prev[agent] = v


def test_the_checker_can_fail() -> None:
    """check_commands flags raw commands that break each bound (so the properties can fail)."""
    t = from_guideline(2.7, 0.9, 1.0)
    c, u_j = t.c_hat, t.U_j
    bad_sequences = [
        [{"r": np.array([2.0, 0.0])}],  # |u_j| > U_j
        [{"r": np.array([c, 0.0])}, {"r": np.array([u_j, u_j])}],  # y jumps from 0 to U_j > c
        [{"r": np.array([c + 1e-6, 0.0])}],  # just past A+_j dt from rest
        [{"r": np.array([u_j, 0.0])}, {"r": np.array([-u_j, 0.0])}],  # |du| = 2 U_j > 2 c
        [{"r": np.array([c, 0.0])}, {"r": np.array([0.1 * c - c - 1e-6, 0.0])}],  # below box
    ]
    for sent in bad_sequences:
        with pytest.raises(AssertionError):
            check_commands(t, sent)
    check_commands(t, [{"r": np.array([c, -c])}, {"r": np.array([0.1 * c - c, 0.1 * -c + c])}])


# ---------------------------------------------------------------------------------------------
# Theorems 1 and 2 through the wrapper ("pso" mode, a free robot)
# ---------------------------------------------------------------------------------------------


def drive(wrapper: VelocityBounds, action: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """One step of robot_0; returns (command sent, measured velocity from the obs)."""
    obs, _, terminated, _, infos = wrapper.step({"robot_0": np.array(action)})
    assert not terminated["robot_0"], "the free robot hit something"
    v = obs["robot_0"][wrapper.unwrapped.obs_layout["velocity"]].astype(np.float64)
    return np.array(infos["robot_0"]["velocity_bounds"]["command"]), v


def test_theorem_1_flat_out_approaches_U_j_from_below() -> None:
    wrapper, rec = free_robot()
    t = wrapper.tuning
    wrapper.reset(seed=0)
    speeds = []
    for k in range(1, 26):
        u, v = drive(wrapper, (1.0, 0.0))
        # closed form of the flat-out recurrence u <- omega u + c_hat (eq. A5)
        assert u[0] == pytest.approx(t.U_j * (1.0 - t.omega**k), rel=0, abs=1e-12)
        assert u[0] <= t.U_j  # never exceeds (Theorem 1), not even by rounding
        assert u[1] == 0.0
        np.testing.assert_allclose(v, u, atol=OBS_TOL)  # the robot really moves at u
        speeds.append(u[0])
    assert np.all(np.diff(speeds) >= 0.0)
    assert speeds[-1] == pytest.approx(t.U_j, abs=1e-12)
    assert t.U_j == pytest.approx(1.909, abs=5e-4)  # Table 1 numbers (SPEC section 4)
    check_commands(t, rec.sent)


def test_theorem_2_acceleration_from_rest_and_largest_deceleration() -> None:
    wrapper, _ = free_robot()
    t = wrapper.tuning
    wrapper.reset(seed=1)
    _, v1 = drive(wrapper, (1.0, 0.0))
    accel = v1[0] / t.dt  # from rest
    assert accel == pytest.approx(t.accel_max_j, abs=OBS_TOL)  # eq. 26: c_hat/dt
    assert accel == pytest.approx(1.7183, abs=1e-4)
    for _ in range(24):
        _, v = drive(wrapper, (1.0, 0.0))
    assert v[0] == pytest.approx(t.U_j, abs=OBS_TOL)
    _, v_brake = drive(wrapper, (-1.0, 0.0))
    decel = (v_brake[0] - v[0]) / t.dt
    # eq. A8 with eq. A6 (eq. 27 corrected): -2 c_hat/dt, not -2 c_hat sqrt(d)/dt
    assert decel == pytest.approx(-t.decel_max_j, abs=2 * OBS_TOL)
    assert decel == pytest.approx(-2.0 * t.c_hat / t.dt, abs=2 * OBS_TOL)
    assert abs(decel) != pytest.approx(2.0 * t.c_hat * SQRT2 / t.dt, abs=0.1)
    # it is the largest: braking less hard from U_j changes the speed less
    for a_x in (-0.5, 0.0, 0.5):
        w2, _ = free_robot()
        w2.reset(seed=1)
        for _ in range(25):
            _, vv = drive(w2, (1.0, 0.0))
        _, vb = drive(w2, (a_x, 0.0))
        assert abs(vb[0] - vv[0]) < abs(decel)


def test_magnitudes_eqs_28_to_30_diagonal() -> None:
    wrapper, _ = free_robot()
    t = wrapper.tuning
    wrapper.reset(options={"positions": [[0.0, -1.5]]})
    _, v = drive(wrapper, (1.0, 1.0))
    assert np.hypot(*v) / t.dt == pytest.approx(t.accel_max, abs=OBS_TOL)  # eq. 29: 2.43
    assert t.accel_max == pytest.approx(2.43, abs=1e-9)
    for _ in range(5):
        _, v = drive(wrapper, (1.0, 1.0))
    assert np.hypot(*v) == pytest.approx(t.U, abs=1e-4)  # eq. 28: 2.7
    assert np.hypot(*v) <= t.U + OBS_TOL
    _, vb = drive(wrapper, (-1.0, -1.0))
    assert np.hypot(*(vb - v)) / t.dt == pytest.approx(t.decel_max, abs=1e-4)  # eq. 30: 4.86
    assert t.decel_max == pytest.approx(4.86, abs=1e-9)


def test_reset_restores_rest() -> None:
    wrapper, _ = free_robot()
    wrapper.reset(seed=0)
    for _ in range(5):
        drive(wrapper, (1.0, -1.0))
    assert wrapper.last_command("robot_0")[0] > 1.9
    _, infos = wrapper.reset(seed=0)
    assert infos["robot_0"]["velocity_bounds"] == {"clipped": False, "command": [0.0, 0.0]}
    np.testing.assert_array_equal(wrapper.last_command("robot_0"), [0.0, 0.0])
    u, _ = drive(wrapper, (1.0, 0.0))
    assert u[0] == pytest.approx(wrapper.tuning.c_hat, abs=1e-12)  # not omega U_j + c_hat


def test_out_of_box_pso_action_is_clipped_and_reported() -> None:
    wrapper, _ = free_robot()
    c = wrapper.tuning.c_hat
    wrapper.reset(seed=0)
    _, _, _, _, infos = wrapper.step({"robot_0": np.array([5.0, -0.5])})
    assert infos["robot_0"]["velocity_bounds"] == {"clipped": True, "command": [c, -0.5 * c]}
    _, _, _, _, infos = wrapper.step({"robot_0": np.array([1.0, -1.0], dtype=np.float32)})
    assert infos["robot_0"]["velocity_bounds"]["clipped"] is False


# ---------------------------------------------------------------------------------------------
# "clip" mode: projection onto the reachable box
# ---------------------------------------------------------------------------------------------


def test_clip_mode_in_reach_passes_out_of_reach_is_projected() -> None:
    wrapper, rec = free_robot("clip")
    t = wrapper.tuning
    w, c = t.omega, t.c_hat
    wrapper.reset(seed=0)
    # from rest the box is [-c, c]^2: (1.0, -0.5) is inside
    u, v = drive(wrapper, (1.0, -0.5))
    assert u.tolist() == [1.0, -0.5]
    np.testing.assert_allclose(v, u, atol=OBS_TOL)
    assert rec.sent[-1]["robot_0"].tolist() == [1.0, -0.5]
    # from (1, -0.5): x in [w - c, w + c], y in [-0.5 w - c, -0.5 w + c]
    _, _, _, _, infos = wrapper.step({"robot_0": np.array([-1.9, 1.9])})
    report = infos["robot_0"]["velocity_bounds"]
    assert report["clipped"] is True
    np.testing.assert_allclose(report["command"], [w - c, -0.5 * w + c], atol=1e-12)
    np.testing.assert_allclose(rec.sent[-1]["robot_0"], report["command"], atol=0)
    # only one component out of reach: the other passes unchanged
    u0 = np.array(report["command"])
    _, _, _, _, infos = wrapper.step({"robot_0": np.array([0.3, 1e6])})
    report = infos["robot_0"]["velocity_bounds"]
    assert report["clipped"] is True
    np.testing.assert_allclose(report["command"], [0.3, w * u0[1] + c], atol=1e-12)
    _, _, _, _, infos = wrapper.step({"robot_0": np.array([0.3, 0.0])})
    assert infos["robot_0"]["velocity_bounds"] == {"clipped": False, "command": [0.3, 0.0]}


def test_clip_mode_action_space() -> None:
    wrapper, _ = make("clip")
    space = wrapper.action_space("robot_0")
    u_j = wrapper.tuning.U_j
    assert space.dtype == np.float32 and space.shape == (2,)
    assert np.all(space.high <= u_j) and np.all(space.low >= -u_j)
    assert space.high[0] == pytest.approx(u_j, rel=1e-6)
    assert space is wrapper.action_space("robot_1")


@settings(max_examples=100, deadline=None, phases=PHASES)
@given(
    st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
    st.tuples(st.floats(-10.0, 10.0), st.floats(-10.0, 10.0)),
    st.lists(st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0)), min_size=5, max_size=5),
)
def test_clip_mode_projection_is_the_nearest_reachable_point(
    first: tuple[float, float], target: tuple[float, float], probes: list[tuple[float, float]]
) -> None:
    wrapper, _ = free_robot("clip")
    t = wrapper.tuning
    wrapper.reset(seed=0)
    u0, _ = drive(wrapper, tuple(np.array(first) * t.c_hat))  # any point reachable from rest
    u1, _ = drive(wrapper, target)
    low, high = t.omega * u0 - t.c_hat, t.omega * u0 + t.c_hat
    assert np.all(u1 >= low - TOL) and np.all(u1 <= high + TOL)
    gap = np.hypot(*(u1 - np.array(target)))
    corners = [np.array([x, y]) for x in (low[0], high[0]) for y in (low[1], high[1])]
    for q in [low + np.array(p) * (high - low) for p in probes] + corners:
        assert gap <= np.hypot(*(q - np.array(target))) + 1e-9


# ---------------------------------------------------------------------------------------------
# API, spaces, errors, arguments
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["pso", "clip"])
def test_parallel_api(mode: str) -> None:
    wrapper = VelocityBounds(
        swarm_env.parallel_env(n_robots=2, max_steps=STEPS, dynamics="ideal"), mode=mode
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the env warns about the API test's unknown options
        parallel_api_test(wrapper, num_cycles=STEPS + 5)


@pytest.mark.parametrize("mode", ["pso", "clip"])
def test_parallel_api_physics(mode: str) -> None:
    wrapper = VelocityBounds(swarm_env.parallel_env(n_robots=3, max_steps=10), mode=mode)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        parallel_api_test(wrapper, num_cycles=12)


def test_spaces() -> None:
    wrapper, rec = make("pso")
    space = wrapper.action_space("robot_0")
    assert space.low.tolist() == [-1.0, -1.0] and space.high.tolist() == [1.0, 1.0]
    assert space.dtype == np.float32
    assert space is wrapper.action_space("robot_0")
    assert wrapper.observation_space("robot_1") is rec.observation_space("robot_1")
    with pytest.raises(KeyError, match="robot_9"):
        wrapper.action_space("robot_9")
    assert wrapper.unwrapped is rec.unwrapped


@pytest.mark.parametrize("mode", ["pso", "clip"])
@pytest.mark.parametrize(
    ("bad", "shown"),
    [
        ([np.nan, 0.0], "nan"),
        ([0.0, np.inf], "inf"),
        ([-np.inf, 1.0], "-inf"),
        ([1.0, 0.0, 0.0], "(3,)"),
        (1.0, "()"),
        ([[1.0, 0.0]], "(1, 2)"),
        ("fast", "fast"),
        (None, "None"),
    ],
)
def test_bad_actions_raise_and_never_reach_the_env(mode: str, bad: Any, shown: str) -> None:
    wrapper, rec = make(mode)
    wrapper.reset(seed=0, options={"positions": TWO_ROBOTS})
    wrapper.step({"robot_0": [0.5, 0.5], "robot_1": [0.0, 0.0]})
    before = wrapper.last_command("robot_1")
    with pytest.raises(ValueError, match="robot_1") as info:
        wrapper.step({"robot_0": [0.5, 0.5], "robot_1": bad})
    assert shown in str(info.value)
    assert len(rec.sent) == 1
    np.testing.assert_array_equal(wrapper.last_command("robot_1"), before)
    wrapper.step({"robot_0": [0.5, 0.5], "robot_1": [0.0, 0.0]})  # still usable
    assert len(rec.sent) == 2


def test_actions_for_dead_or_unknown_agents() -> None:
    wrapper, rec = make("pso")
    wrapper.reset(seed=0, options={"positions": TWO_ROBOTS})
    with pytest.raises(KeyError, match="robot_7"):
        wrapper.step({"robot_0": [0, 0], "robot_1": [0, 0], "robot_7": [0, 0]})
    with pytest.raises(TypeError):
        wrapper.step([[0.0, 0.0]])
    with pytest.raises(KeyError, match="missing"):  # the env's own check still applies
        wrapper.step({"robot_0": [0.0, 0.0]})
    # drive robot_1 into robot_0 (3 m apart): it collides and leaves the agents
    for _ in range(3):
        if "robot_1" not in wrapper.agents:
            break
        wrapper.step({a: [0.0, -1.0] if a == "robot_1" else [0.0, 0.0] for a in wrapper.agents})
    assert "robot_1" not in wrapper.agents
    with pytest.raises(ValueError, match="robot_1"):
        wrapper.step({a: [0.0, 0.0] for a in [*wrapper.agents, "robot_1"]})
    with pytest.raises(KeyError):
        wrapper.last_command("robot_1")


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"mode": "PSO"}, "mode"),
        ({"mode": ""}, "mode"),
        ({"mode": None}, "mode"),
        ({"mode": 1}, "mode"),
        ({"max_speed": 0.0}, "max_speed"),
        ({"max_speed": -1.0}, "max_speed"),
        ({"max_speed": float("nan")}, "max_speed"),
        ({"max_speed": 3.5}, "max_speed"),  # above the robot's 3 m/s (guideline step 2)
        ({"max_speed": "fast"}, "max_speed"),
        ({"beta": 0.0}, "beta"),
        ({"beta": 1.5}, "beta"),
        ({"beta": float("inf")}, "beta"),
        ({"beta": True}, "beta"),
        ({"tuning": "table1"}, "tuning"),
        ({"tuning": from_guideline(2.7, 0.9, 0.5)}, "dt"),
        ({"tuning": from_guideline(2.7, 0.9, 1.0, dims=3)}, "dims"),
        ({"tuning": from_guideline(3.5, 0.9, 1.0)}, "max speed"),
        ({"tuning": from_guideline(2.7, 0.9, 1.0), "max_speed": 2.7}, "max_speed"),
        ({"tuning": from_guideline(2.7, 0.9, 1.0), "beta": 0.5}, "beta"),
    ],
)
def test_bad_constructor_arguments(kwargs: dict[str, Any], name: str) -> None:
    env = swarm_env.parallel_env(n_robots=2, dynamics="ideal")
    with pytest.raises(ValueError, match=name):
        VelocityBounds(env, **kwargs)


def test_bad_env() -> None:
    with pytest.raises(ValueError, match="env"):
        VelocityBounds(object())  # type: ignore[arg-type]


def test_physics_dynamics_checks_the_acceleration_limit() -> None:
    # dt = 0.5: A+ = 0.9 * 2.7 / 0.5 = 4.86 and |A-| = 9.72 > max_accel = 5 (guideline step 3)
    with pytest.raises(GuidelineError, match="physical_max_accel"):
        VelocityBounds(swarm_env.parallel_env(dt=0.5))
    with pytest.raises(ValueError, match="max_accel"):
        VelocityBounds(swarm_env.parallel_env(dt=0.5), tuning=from_guideline(2.7, 0.9, 0.5))
    # ideal dynamics have no acceleration limit; physics with a gentler beta is fine
    assert VelocityBounds(swarm_env.parallel_env(dt=0.5, dynamics="ideal")).tuning.dt == 0.5
    assert VelocityBounds(swarm_env.parallel_env(dt=0.5), beta=0.4).tuning.decel_max <= 5.0


def test_default_tuning_is_table_1() -> None:
    wrapper, _ = make()
    t = wrapper.tuning
    assert t == from_guideline(2.7, 0.9, 1.0, dims=2)
    assert t.omega == pytest.approx(0.1)
    assert t.c_hat == pytest.approx(1.7183, abs=1e-4)
    assert t.U_j == pytest.approx(1.909, abs=5e-4)
    assert t.U == pytest.approx(2.7)
    assert t.accel_max_j == pytest.approx(t.c_hat / t.dt)
    assert t.decel_max_j == pytest.approx(2.0 * t.c_hat / t.dt)


def test_max_speed_and_beta_build_the_guideline_tuning() -> None:
    env = swarm_env.parallel_env(n_robots=1, dt=2.0, physics_dt=0.1, dynamics="ideal")
    wrapper = VelocityBounds(env, max_speed=2.0, beta=0.5)
    assert wrapper.tuning == from_guideline(2.0, 0.5, 2.0, dims=2)
    assert wrapper.tuning.omega == pytest.approx(0.5)


@pytest.mark.parametrize("mode", ["pso", "clip"])
def test_tuning_argument_is_honoured(mode: str) -> None:
    tuning = Tuning(omega=0.5, c_hat=1.0, coefficients=(1.0,), dt=1.0, dims=2)  # U_j = 2
    wrapper = VelocityBounds(
        swarm_env.parallel_env(course=[], n_robots=1, dynamics="ideal", max_steps=60),
        mode=mode,
        tuning=tuning,
    )
    assert wrapper.tuning is tuning
    wrapper.reset(seed=0)
    push = (1.0, -1.0) if mode == "pso" else (1e3, -1e3)
    got = [drive(wrapper, push)[0] for _ in range(4)]
    expected = [[1.0, -1.0], [1.5, -1.5], [1.75, -1.75], [1.875, -1.875]]  # 2 (1 - 0.5^k)
    np.testing.assert_allclose(got, expected, atol=1e-12)
    if mode == "clip":
        assert float(wrapper.action_space("robot_0").high[0]) == 2.0
