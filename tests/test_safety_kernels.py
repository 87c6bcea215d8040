"""The compiled safety kernels against their plain paths, the sensor's robot field, the
robot-model seam of the safe bound (one walk for motion and plan, refusal of models without a
MotionBound) and the safe DVC's per-sector rule with the robot field."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

import swarm_env
from baselines import safe
from baselines.cases import make_policy
from swarm_env import ConfigError, wrappers
from swarm_env.config import SwarmConfig
from swarm_env.policy import act, rollout
from swarm_env.robots import HolonomicModel, IdealModel, MotionBound, holonomic
from swarm_env.robots.base import saturate
from swarm_env.sensors import SectorRangeSensor, sectors
from swarm_env.wrappers import (
    STATIC_FACTOR,
    SafetyModel,
    SafetyShield,
    _shield_step,
    plan_scale,
    plan_scale_kernel,
    plan_scratch,
    sector_arcs,
    shield_kernel,
)

MODES = ("ideal", "physics")
needs_numba = pytest.mark.skipif(not swarm_env._jit.AVAILABLE, reason="numba not installed")


def _states(mode: str, seed: int, steps: int = 40, **kw: object):  # noqa: ANN202
    """(env, live index, positions, velocities, distances) along a random shielded episode."""
    env = SafetyShield(swarm_env.parallel_env(dynamics=mode, max_steps=steps, **kw))
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    while env.agents:
        base = env.unwrapped
        index = np.array([base.agent_name_mapping[a] for a in env.agents], dtype=np.int64)
        yield (env, index, base.world.positions.copy(), base.world.velocities.copy(),
               base.readings.distance.copy())
        env.step({a: rng.uniform(-3.0, 3.0, 2) for a in env.agents})


# --- compiled == plain ---------------------------------------------------------------------
@needs_numba
@pytest.mark.parametrize("mode", MODES)
def test_compiled_shield_step_matches_plain_python_bit_for_bit(mode: str) -> None:
    rng = np.random.default_rng(7)
    checked = scaled = 0
    for env, index, pos, vel, dist in _states(mode, seed=3):
        n = len(index)
        commands = rng.uniform(-4.0, 4.0, (n, 2))
        outs = []
        for kernel in (shield_kernel, _shield_step):
            out = np.empty((n, 5))
            flagged = kernel(commands, index, pos, vel, dist, env._consts, out)
            outs.append((flagged, out))
        assert outs[0][0] == outs[1][0]
        assert np.array_equal(outs[0][1], outs[1][1])
        checked += 1
        scaled += outs[0][0]
    assert checked >= 10 and scaled > 0  # the scaled path (the λ search in physics) ran


@needs_numba
@pytest.mark.parametrize("mode", MODES)
def test_the_parsed_commands_kernel_is_the_shield_step_gathered_and_scattered(mode: str) -> None:
    """shield_parsed_kernel (and its plain copy) on an env's (N, 2) commands: the rule's rows of
    _shield_step for the live robots, each scaled robot's row overwritten with its sent
    command, every other row left as it was."""
    rng = np.random.default_rng(11)
    checked = scaled = 0
    for env, index, pos, vel, dist in _states(mode, seed=5):
        full = rng.uniform(-4.0, 4.0, (env.unwrapped.n_robots, 2))
        ref = np.empty((len(index), 5))
        flagged = _shield_step(np.ascontiguousarray(full[index]), index, pos, vel, dist,
                               env._consts, ref)
        expected = full.copy()
        expected[index[ref[:, 1] != 0.0]] = ref[ref[:, 1] != 0.0, 2:4]
        for kernel in (wrappers.shield_parsed_kernel, wrappers._shield_parsed):
            got, out = full.copy(), np.empty((len(index), 5))
            assert kernel(got, index, pos, vel, dist, env._consts, out) == flagged
            assert np.array_equal(out, ref) and np.array_equal(got, expected)
        checked += 1
        scaled += flagged
    assert checked >= 10 and scaled > 0


@pytest.mark.parametrize("mode", MODES)
def test_the_shield_on_the_env_and_behind_a_wrapper_send_the_same_commands(mode: str) -> None:
    """Directly on the env the shield scales the env's parsed commands (its command filter,
    set for the call only); behind a pass-through wrapper it scales the action dict: the
    same episode, reports and positions bit for bit, and the env is not left shielded."""
    from pettingzoo.utils.wrappers import BaseParallelWrapper

    direct = SafetyShield(swarm_env.parallel_env(dynamics=mode, max_steps=60))
    behind = SafetyShield(BaseParallelWrapper(swarm_env.parallel_env(dynamics=mode,
                                                                      max_steps=60)))
    rng = np.random.default_rng(2)
    direct.reset(seed=4)
    behind.reset(seed=4)
    scaled = 0
    while direct.agents:
        assert behind.agents == direct.agents
        actions = {a: rng.uniform(-3.0, 3.0, 2) for a in direct.agents}
        one, two = direct.step(actions), behind.step(dict(actions))
        assert direct.unwrapped._command_filter is None
        for a in one[4]:
            assert one[4][a]["safety_shield"] == two[4][a]["safety_shield"]
            scaled += one[4][a]["safety_shield"]["intervened"]
        assert np.array_equal(direct.unwrapped.world.positions, behind.unwrapped.world.positions)
    assert scaled > 20
    bare = direct.unwrapped  # the shield's env stepped on its own is not shielded
    bare.reset(seed=4)
    fast = {a: np.array([3.0, 0.0]) for a in bare.agents}
    collided = False
    while bare.agents and not collided:
        collided = any(bare.step({a: fast[a] for a in bare.agents})[2].values())
    assert collided


@needs_numba
def test_compiled_plan_scale_matches_plain_python() -> None:
    env = swarm_env.parallel_env(dynamics="physics")
    model = SafetyModel.from_env(env)
    arcs = sector_arcs(6)
    rng = np.random.default_rng(0)
    for _ in range(300):
        cons = np.empty((6, 7))
        cons[:, :5] = arcs
        cons[:, 5] = rng.uniform(-1e-9, 3.0, 6)
        cons[:, 6] = rng.choice([STATIC_FACTOR, model.brake_factor], 6)
        w, v = rng.uniform(-3.5, 3.5, 2), rng.uniform(-2.0, 2.0, 2)
        a = plan_scale_kernel(w[0], w[1], v[0], v[1], cons, 6, model.params(),
                              *plan_scratch(6, model.substeps))
        b = plan_scale(w[0], w[1], v[0], v[1], cons, 6, model.params(),
                       *plan_scratch(6, model.substeps))
        assert a == b


@pytest.mark.parametrize("mode", MODES)
def test_a_command_too_large_for_hypot_is_shielded_as_its_direction_at_max_speed(
        mode: str) -> None:
    """hypot(1.5e308, 1.5e308) overflows: the shield saturates such a command as the env does
    (along its direction, :func:`~swarm_env.robots.base.tame_command`), so it checks and sends
    the command the robot drives, in both of its paths, compiled and plain."""
    from pettingzoo.utils.wrappers import BaseParallelWrapper

    huge = np.array([[1.5e308, 1.5e308], [-1.7e308, 2.0], [0.0, 3.0]])
    tamed = np.array([[1e300, 1e300], [-1e300, 2.0 / 1.7e308 * 1e300], [0.0, 3.0]])
    model = SafetyModel.from_env(swarm_env.parallel_env(dynamics=mode))
    cons = np.empty((6, 7))
    cons[:, :5] = sector_arcs(6)
    cons[:, 5] = [0.3, 0.9, 2.0, 0.4, 3.0, 1.1]
    cons[:, 6] = STATIC_FACTOR
    for w, t in zip(huge, tamed, strict=True):
        rule = [f(w[0], w[1], 0.5, -0.2, cons, 6, model.params(),
                  *plan_scratch(6, model.substeps)) for f in (plan_scale, plan_scale_kernel)]
        assert rule[0] == rule[1] == plan_scale(t[0], t[1], 0.5, -0.2, cons, 6, model.params(),
                                                *plan_scratch(6, model.substeps))
    direct = SafetyShield(swarm_env.parallel_env(dynamics=mode, max_steps=20))
    behind = SafetyShield(BaseParallelWrapper(swarm_env.parallel_env(dynamics=mode,
                                                                      max_steps=20)))
    reference = SafetyShield(swarm_env.parallel_env(dynamics=mode, max_steps=20))
    for env in (direct, behind, reference):
        env.reset(seed=1)
    rng = np.random.default_rng(3)
    moved = 0.0
    while direct.agents:
        sign = rng.choice([-1.0, 1.0], (len(direct.agents), 2))
        big = {a: 1.5e308 * sign[i] for i, a in enumerate(direct.agents)}
        small = {a: 1e300 * sign[i] for i, a in enumerate(direct.agents)}  # its tamed value
        before = direct.unwrapped.world.positions.copy()
        one, two, ref = direct.step(big), behind.step(dict(big)), reference.step(small)
        for a in one[4]:
            assert one[4][a]["safety_shield"] == two[4][a]["safety_shield"] == \
                ref[4][a]["safety_shield"]
            assert not one[2][a]  # no collision
        for env in (behind, reference):
            assert np.array_equal(direct.unwrapped.world.positions, env.unwrapped.world.positions)
        moved += float(np.abs(direct.unwrapped.world.positions - before).sum())
    assert moved > 1.0  # the robots drove (a command saturated to 0 would leave them standing)


def _random_rule(rng: np.random.Generator, model: SafetyModel, k: int) -> np.ndarray:
    """k random constraints: sector arcs and single directions, bounds from just below 0 to
    3 m, static or robot braking factors."""
    cons = np.empty((k, 7))
    arcs = sector_arcs(6)
    for c in range(k):
        if c < 6:
            cons[c, :5] = arcs[c]
        else:
            a = rng.uniform(0.0, 2.0 * np.pi)
            cons[c, :5] = [np.cos(a), np.sin(a), np.cos(a), np.sin(a), 0.0]
    cons[:, 5] = rng.uniform(-1e-9, 3.0, k)
    cons[:, 6] = rng.choice([STATIC_FACTOR, model.brake_factor], k)
    return cons


def _brute_violation(w: np.ndarray, v: np.ndarray, cons: np.ndarray, model: SafetyModel
                     ) -> float:
    """The rule's violation checked the slow way: every sub-step vertex of the model's walk
    (walk_velocity's law: toward w by at most max_dv per sub-step), every constraint, the
    start vertex, no skipping."""
    h, dv = model.h, model.max_dv
    g = w - v
    d = float(np.hypot(*g))
    path = []
    p = np.zeros(2)
    u = v.copy()
    for s in range(model.substeps):
        reach = (s + 1) * dv
        u = w.copy() if reach >= d else v + reach * g / d
        p = p + h * u
        path.append(p)
    brake = holonomic.brake_distance(float(np.hypot(*u)), dv, h)
    rooms = [wrappers._slack_bound(c[5]) - c[6] * brake for c in cons]
    worst = max(-e for e in rooms)
    for q in path:
        for c, e in zip(cons, rooms, strict=True):
            worst = max(worst, wrappers._sup_arc(q[0], q[1], c) - e)
    return worst


def test_the_physics_search_returns_a_verified_feasible_scale() -> None:
    """plan_scale's λ search (ITP on the violation): λ·w is feasible by the rule's own
    predicate, the predicate and the violation's sign agree, both agree with a brute-force
    check of every vertex up to rounding, and a tighter λ is within 2⁻²⁴ of λ wherever the
    feasible set is an interval (checked by a fine scan)."""
    env = swarm_env.parallel_env(dynamics="physics")
    model = SafetyModel.from_env(env)
    params = model.params()
    rng = np.random.default_rng(3)
    scaled = 0
    for _ in range(400):
        k = int(rng.integers(1, 12))
        cons = _random_rule(rng, model, k)
        w, v = rng.uniform(-3.0, 3.0, 2), rng.uniform(-2.0, 2.0, 2)
        w = w * min(1.0, model.max_speed / float(np.hypot(*w)))  # as the env saturates
        sb, order, work = plan_scratch(k, model.substeps)
        lam, flag = plan_scale(w[0], w[1], v[0], v[1], cons, k, params, sb, order, work)
        if flag == 2:
            continue
        x = lam * w
        assert wrappers._plan_feasible(x[0], x[1], v[0], v[1], cons, sb, order, k, params, work)
        assert wrappers._plan_violation(x[0], x[1], v[0], v[1], cons, sb, order, k, params,
                                        work) <= 0.0
        assert _brute_violation(x, v, cons, model) <= 1e-12
        for probe in rng.uniform(0.0, 1.0, 5):
            y = probe * w
            ok = wrappers._plan_feasible(y[0], y[1], v[0], v[1], cons, sb, order, k, params,
                                         work)
            g = wrappers._plan_violation(y[0], y[1], v[0], v[1], cons, sb, order, k, params,
                                         work)
            assert ok == (g <= 0.0)
            assert (g <= 0.0) == (_brute_violation(y, v, cons, model) <= 0.0) or abs(g) < 1e-12
        if flag == 1:
            scaled += 1
            grid = np.linspace(0.0, 1.0, 401)
            feas = [wrappers._plan_violation(t * w[0], t * w[1], v[0], v[1], cons, sb, order, k,
                                             params, work) <= 0.0 for t in grid]
            first_bad = next(i for i, f in enumerate(feas) if not f)
            if all(feas[:first_bad]) and not any(feas[first_bad:]):  # an interval [0, λ*]
                assert grid[first_bad - 1] - 2.0 ** -24 <= lam < grid[first_bad]
    assert scaled > 50


def test_the_term_search_steps_on_the_rule_s_own_terms() -> None:
    """The λ search's closed form (``_pair_term``) is the whole rule's term (vertex s against
    constraint c) at λ·w up to rounding, at every vertex that matters and the start; its slope
    is the term's derivative wherever the term is smooth (central differences); and the root
    search (``_pair_root``) returns λ meeting the term with an end violating it at most 2⁻²⁴
    above, aimed 1e-12 m inside."""
    env = swarm_env.parallel_env(dynamics="physics")
    model = SafetyModel.from_env(env)
    params, n = model.params(), model.substeps
    rng = np.random.default_rng(21)
    checked = slopes = roots = 0
    for _ in range(300):
        k = int(rng.integers(1, 12))
        cons = _random_rule(rng, model, k)
        w, v = rng.uniform(-3.0, 3.0, 2), rng.uniform(-3.0, 3.0, 2)
        w = w * min(1.0, model.max_speed / float(np.hypot(*w)))
        sb, order, work = plan_scratch(k, n)
        wrappers._sort_bounds(cons, k, sb, order)
        lam = float(rng.uniform(0.0, 1.0))
        px, py = work[:n], work[n:]
        brake, reached = wrappers._walk_plan(lam * w[0], lam * w[1], v[0], v[1], params, px, py)
        for c in range(k):
            e = sb[c] - cons[c, 6] * brake
            for s in [-1, *range(min(reached, n)), n - 1]:  # the start and every vertex read
                want = -e if s < 0 else wrappers._sup_arc_plan(px[s], py[s], cons[c]) - e
                f, df = wrappers._pair_term(lam, w[0], w[1], v[0], v[1], cons, sb, params, s, c)
                assert f == pytest.approx(want, abs=1e-12)
                checked += 1
                step = 1e-7
                up = wrappers._pair_term(lam + step, w[0], w[1], v[0], v[1], cons, sb, params,
                                         s, c)[0]
                down = wrappers._pair_term(lam - step, w[0], w[1], v[0], v[1], cons, sb,
                                           params, s, c)[0]
                left, right = (f - down) / step, (up - f) / step
                if abs(left - right) <= 1e-5 * max(1.0, abs(left)):  # smooth here
                    assert df == pytest.approx((up - down) / (2 * step), rel=1e-5, abs=1e-6)
                    slopes += 1
                term_at_1 = wrappers._pair_term(1.0, w[0], w[1], v[0], v[1], cons, sb, params,
                                                s, c)[0]
                if term_at_1 + wrappers._AIM > 0.0:
                    lo, hi, found = wrappers._pair_root(w[0], w[1], v[0], v[1], cons, sb,
                                                        params, s, c, 1.0)
                    if found:
                        roots += 1
                        assert 0.0 <= lo < hi <= lo + 2.0 ** -24
                        f_lo = wrappers._pair_term(lo, w[0], w[1], v[0], v[1], cons, sb,
                                                   params, s, c)[0]
                        f_hi = wrappers._pair_term(hi, w[0], w[1], v[0], v[1], cons, sb,
                                                   params, s, c)[0]
                        assert f_lo <= -wrappers._AIM < f_hi
    assert checked > 2000 and slopes > checked // 2 and roots > 300


@needs_numba
@pytest.mark.parametrize("robots", [False, True])
def test_compiled_safe_dvc_matches_plain_python(robots: bool) -> None:
    env = swarm_env.parallel_env(dynamics="physics", robot_ranges=robots, max_steps=60)
    policy = make_policy("adapted_rpso_dvc_safe", env)
    assert policy.robot_ranges is robots
    obs, _ = env.reset(seed=5)
    policy.reset(5)
    rng = np.random.default_rng(1)
    while env.agents:
        batch = np.ascontiguousarray(np.stack([obs[a] for a in env.agents]), dtype=np.float64)
        commands = rng.uniform(-3.5, 3.5, (len(batch), 2))
        outs = []
        for kernel in (safe._safe_dvc_kernel, safe._safe_dvc):
            n = len(batch)
            res = (np.empty((n, 2)), np.empty((n, 2)))
            kernel(batch, commands, policy._index, policy._consts, *res)
            outs.append(res)
        for a, b in zip(*outs, strict=True):
            assert np.array_equal(a, b)
        # a command too large for hypot is sent as the env saturates it: λ·saturate(w)
        huge = np.where(commands >= 0.0, 1.5e308, -1.5e308)
        for kernel in (safe._safe_dvc_kernel, safe._safe_dvc):
            out, info = np.empty((len(batch), 2)), np.empty((len(batch), 2))
            kernel(batch, huge, policy._index, policy._consts, out, info)
            np.testing.assert_array_equal(out, saturate(huge, 3.0) * info[:, :1])
            assert (info[:, 0] > 0.0).any()
        obs, *_ = env.step(act(policy, obs, list(env.agents)))


@needs_numba
def test_compiled_robot_sectors_match_plain_python() -> None:
    rng = np.random.default_rng(4)
    for _ in range(50):
        pos = rng.uniform(-5.0, 5.0, (9, 2))
        active = rng.random(9) < 0.7
        out_a, out_b = np.empty((9, 6)), np.empty((9, 6))
        sectors._robot_sectors_kernel(pos, active, 0.5, 3.0, 6, sectors._EDGE_EPS, np.inf,
                                      out_a)
        sectors._robot_sectors(pos, active, 0.5, 3.0, 6, sectors._EDGE_EPS, np.inf, out_b)
        assert np.array_equal(out_a, out_b)


# --- the sensor's robot field ----------------------------------------------------------------
def test_robot_field_is_off_by_default_and_leaves_episodes_unchanged() -> None:
    default = swarm_env.parallel_env()
    assert "sector_robot_distance" not in default.unwrapped.obs_layout
    assert default.unwrapped.obs_dim == 37
    with_field = swarm_env.parallel_env(robot_ranges=True)
    lay = with_field.unwrapped.obs_layout
    assert lay["sector_robot_distance"] == slice(37, 43)
    for name, part in default.unwrapped.obs_layout.items():
        assert lay[name] == part  # the new field only appends
    # DVC reads by name: with the field requested its episode is the same, step by step (the
    # default observation is the first 37 values, rewards and flags identical)
    env_a = swarm_env.parallel_env(max_steps=120)
    env_b = swarm_env.parallel_env(max_steps=120, robot_ranges=True)
    dvc_a = make_policy("adapted_rpso_dvc", env_a)
    dvc_b = make_policy("adapted_rpso_dvc", env_b)
    obs_a, _ = env_a.reset(seed=1)
    obs_b, _ = env_b.reset(seed=1)
    dvc_a.reset(seed=1)
    dvc_b.reset(seed=1)
    steps = 0
    while env_a.agents:
        assert env_b.agents == env_a.agents
        for a in env_a.agents:
            assert np.array_equal(obs_b[a][:37], obs_a[a])
        obs_a, rew_a, term_a, trunc_a, _ = env_a.step(act(dvc_a, obs_a, list(env_a.agents)))
        obs_b, rew_b, term_b, trunc_b, _ = env_b.step(act(dvc_b, obs_b, list(env_b.agents)))
        assert (rew_a, term_a, trunc_a) == (rew_b, term_b, trunc_b)
        steps += 1
    assert steps == 120 and not env_b.agents
    assert np.array_equal(env_a.unwrapped.world.positions, env_b.unwrapped.world.positions)


@pytest.mark.parametrize("noise", [{}, {"range_noise": 0.05, "sector_dropout": 0.2}])
def test_robot_field_reads_the_closest_active_robot_per_sector(noise: dict) -> None:
    env = swarm_env.parallel_env(robot_ranges=True, max_steps=80, **noise)
    base = env.unwrapped
    lay = base.obs_layout
    obs, _ = env.reset(seed=2)
    rng = np.random.default_rng(2)
    seen_robot = seen_static = 0
    while env.agents:
        n = base.n_robots
        rd = base.readings
        field = np.stack([obs[a] for a in env.agents])[:, lay["sector_robot_distance"]]
        live = [base.agent_name_mapping[a] for a in env.agents]
        body = rd.body[live]
        is_robot = (body >= 0) & (body < n)
        robot_active = np.zeros_like(is_robot)
        robot_active[is_robot] = base.world.active[body[is_robot]]
        dist = np.stack([obs[a] for a in env.agents])[:, lay["sector_distance"]]
        # a sector whose closest body is an active robot reads the same in both fields
        assert np.array_equal(field[robot_active], dist[robot_active])
        # otherwise the robot field is at least the sector's distance (never nearer)
        assert (field >= dist - 1e-6).all()
        assert (field <= base.config.sensor.range + 1e-6).all()
        seen_robot += robot_active.sum()
        seen_static += ((field > dist) & rd.present[live]).sum()
        obs, *_ = env.step({a: rng.uniform(-1.0, 3.0, 2) for a in env.agents})
    assert seen_robot > 0 and seen_static > 0


def test_robot_field_exact_values() -> None:
    sensor = SectorRangeSensor(robot_ranges=True)
    env = swarm_env.parallel_env(n_robots=3, course=[], sensors=[sensor])
    env.reset(seed=0, options={"positions": np.array([[0.0, 0.0], [2.0, 0.0], [0.0, -1.6]])})
    base = env.unwrapped
    out = sensor.robot_distances(base.world.positions, base.world.active)
    assert out[0, 0] == pytest.approx(1.0)  # robot 1 at +x, 2 m between centres
    assert out[0, 4] == pytest.approx(0.6)  # robot 2 at −y: sector 4 (240°–300°)
    assert np.isinf(out[0, [1, 2, 3, 5]]).all()
    inactive = sensor.robot_distances(base.world.positions, np.array([True, False, True]))
    assert np.isinf(inactive[0, 0])  # a disabled robot is a static body, not in the field


def test_robot_field_bad_value_is_an_error() -> None:
    with pytest.raises(ValueError, match="robot_ranges"):
        SectorRangeSensor(robot_ranges=1)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="robot_ranges"):
        swarm_env.parallel_env(robot_ranges="yes")


# --- the robot-model seam ------------------------------------------------------------------
@pytest.mark.parametrize("model", ["mecanum", "diff_drive"])
def test_shield_refuses_a_model_it_cannot_bound(model: str) -> None:
    env = swarm_env.parallel_env(robot_model=model)
    with pytest.raises(ValueError, match=f"robot model '{model}'.*MotionBound"):
        SafetyShield(env)
    with pytest.raises(ValueError, match=model):
        SafetyModel.from_env(env)
    # the safe DVC still runs there, on the holonomic bound *assumed* (not proven)
    assumed = SafetyModel.from_env(env, assume_holonomic=True)
    assert "assumed" in assumed.robot_model
    assert make_policy("adapted_rpso_dvc_safe", env).model.robot_model == assumed.robot_model


def test_a_model_that_changes_the_motion_loses_its_bound() -> None:
    class Drifting(HolonomicModel):
        name = "drifting"

        def motion(self, u, velocity, position, records):  # noqa: ANN001, ANN201
            return super().motion(u * 1.1, velocity, position, records)

    with pytest.raises(ValueError, match="'drifting'.*overrides HolonomicModel"):
        Drifting(SwarmConfig()).motion_bound()


def test_motion_bounds_of_the_models() -> None:
    cfg = SwarmConfig()
    hol = HolonomicModel(cfg).motion_bound()
    assert hol == MotionBound(dt=1.0, substeps=10, h=0.1, max_dv=cfg.robot.max_accel * 0.1,
                              max_speed=3.0)
    ideal = IdealModel(cfg.with_overrides(dynamics="ideal")).motion_bound()
    assert math.isinf(ideal.max_dv) and ideal.substeps == 1 and ideal.h == ideal.dt
    model = SafetyModel.from_env(swarm_env.parallel_env(dynamics="ideal"))
    assert model.ideal and model.brake_factor == 0.0 and model.brake_distance(3.0) == 0.0


def test_the_plan_walks_exactly_as_the_holonomic_model_moves() -> None:
    """One source of truth: the vertices the bound checks are the path the model drives. The
    walk law sub-step by sub-step is the model's path bit for bit; ``_walk_plan`` runs the
    same law with |w − v| as sqrt(x² + y²) instead of the model's hypot (an ulp apart now and
    then) and stops once the walk reaches the command, writing the last vertex in one step:
    its vertices are the path to 1e-12 m (a walk error would show at the size of a sub-step,
    ~1e-2 m), and the sub-step it reports is where its walk reaches w."""
    env = swarm_env.parallel_env(dynamics="physics")
    model = env.unwrapped.model
    world = env.unwrapped.world
    params = SafetyModel.from_env(env).params()
    n = model.substeps
    env.reset(seed=0)
    rng = np.random.default_rng(9)
    for _ in range(30):
        u = rng.uniform(-3.0, 3.0, (6, 2))
        v = rng.uniform(-3.0, 3.0, (6, 2))
        path = model.motion(u, v, np.zeros((6, 2)), world._sub_velocity.copy()).path
        for i in range(6):
            gx, gy = u[i] - v[i]
            dist = float(np.hypot(gx, gy))  # the C hypot the compiled walk uses
            dx, dy = gx / max(dist, 1e-300), gy / max(dist, 1e-300)
            sx = sy = 0.0
            for s in range(n):
                ux, uy = holonomic.walk_velocity(u[i, 0], u[i, 1], v[i, 0], v[i, 1], dx, dy,
                                                 dist, (s + 1) * model.max_dv)
                sx, sy = sx + ux, sy + uy
                assert (model.h * sx, model.h * sy) == (path[s + 1, i, 0], path[s + 1, i, 1])
            px, py = np.empty(n), np.empty(n)
            _, reached = wrappers._walk_plan(u[i, 0], u[i, 1], v[i, 0], v[i, 1], params, px,
                                             py)
            own = math.sqrt(gx * gx + gy * gy)  # the plan's |w − v|
            assert reached == next((s for s in range(n) if (s + 1) * model.max_dv >= own), n)
            for s in range(min(reached, n)):
                assert px[s] == pytest.approx(path[s + 1, i, 0], abs=1e-12)
                assert py[s] == pytest.approx(path[s + 1, i, 1], abs=1e-12)
            assert px[n - 1] == pytest.approx(path[n, i, 0], abs=1e-12)
            assert py[n - 1] == pytest.approx(path[n, i, 1], abs=1e-12)


# --- the safe DVC with the robot field ---------------------------------------------------------
@pytest.mark.parametrize("mode", MODES)
def test_dvc_safe_with_the_robot_field_loses_no_robot_where_dvc_does(mode: str) -> None:
    env = swarm_env.parallel_env(dynamics=mode, max_steps=750, robot_ranges=True)
    dvc = make_policy("adapted_rpso_dvc", env)
    safe_dvc = make_policy("adapted_rpso_dvc_safe", env)
    assert safe_dvc.robot_ranges
    seeds = {"ideal": (1, 4, 81), "physics": (23, 32, 41)}[mode]
    assert sum(rollout(env, dvc, s).final_collided for s in seeds) > 0
    assert sum(rollout(env, safe_dvc, s).final_collided for s in seeds) == 0


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("gap", [2.0, 0.5, 0.05, 0.002])
def test_robot_field_rule_head_on_and_at_a_wall(mode: str, gap: float) -> None:
    """Two robots driven at each other, and one at a wall, under the robot-field rule: the
    same commands unscaled collide (the placements test something), scaled they never do."""
    for (n, positions, commands), ruled in itertools.product((
            (2, [[-(gap + 1.0) / 2, 0.0], [(gap + 1.0) / 2, 0.0]], [[3.0, 0.0], [-3.0, 0.0]]),
            (1, [[None, 0.3]], [[3.0, 0.4]])), (False, True)):
        env = swarm_env.parallel_env(n_robots=n, course=[], dynamics=mode, max_steps=40,
                                     robot_ranges=True)
        base = env.unwrapped
        if n == 1:
            positions = [[base.course.x_max - 0.5 - gap, 0.3]]
        model = SafetyModel.from_env(env)
        lay = base.obs_layout
        obs, _ = env.reset(seed=0, options={"positions": np.array(positions)})
        for _ in range(30):
            if not env.agents:
                break
            batch = np.stack([obs[a] for a in env.agents]).astype(np.float64)
            dist = np.where(batch[:, lay["sector_present"]] > 0.5,
                            batch[:, lay["sector_distance"]], model.sensor_range)
            cmd = np.array(commands[:len(batch)], dtype=np.float64)
            scale, _ = safe.safe_sector_scale(model, cmd, batch[:, lay["velocity"]], dist,
                                              robot_distances=batch[:, lay[
                                                  "sector_robot_distance"]])
            if not ruled:
                scale = np.ones(len(batch))
            sat = swarm_env.robots.saturate(cmd, model.max_speed)
            obs, *_ = env.step({a: sat[i] * scale[i] for i, a in enumerate(env.agents)})
        lost = base.swarm_metrics().n_collided
        assert (lost == 0) if ruled else (lost > 0), (n, gap, ruled, lost)


def test_static_bodies_get_the_whole_gap() -> None:
    """Toward a wall 1 m away the robot-field rule allows twice the approach (ideal mode)."""
    env = swarm_env.parallel_env(n_robots=1, course=[], dynamics="ideal")
    model = SafetyModel.from_env(env)
    dist = np.full((1, 6), 3.0)
    dist[0, 0] = 1.0  # a static body 1 m away along +x
    cmd, vel = np.array([[3.0, 0.0]]), np.zeros((1, 2))
    half, _ = safe.safe_sector_scale(model, cmd, vel, dist)
    whole, _ = safe.safe_sector_scale(model, cmd, vel, dist, robot_distances=np.full((1, 6),
                                                                                    3.0))
    assert 3.0 * half[0] == pytest.approx((1.0 - model.margin) / 2)
    assert 3.0 * whole[0] == pytest.approx(1.0 - model.margin)


# --- the benchmark block -------------------------------------------------------------------
def test_the_shield_profile_times_the_kernel_and_reports_in_steps_and_alone(tmp_path) -> None:
    from benchmarks import shield_profile

    rows = shield_profile.profile(rounds=2, modes=("physics",), actions=("random", "dvc"),
                                  start_pool=1)
    assert [(r["mode"], r["actions"]) for r in rows] == [("physics", "random"),
                                                         ("physics", "dvc")]
    columns = ("kernel_in_steps", "kernel_alone", "reports_in_steps", "reports_alone")
    for r in rows:
        assert r["rounds"] == 2 and r["steps_per_round"] > 0
        assert all(r[c]["q1"] <= r[c]["median"] <= r[c]["q3"] for c in columns)
        assert all(r[c]["median"] > 0 for c in ("kernel_alone", "reports_alone"))
    assert rows[0]["robots_scaled_per_step"] > 2 > rows[1]["robots_scaled_per_step"]
    text = shield_profile.profile_markdown(rows)
    assert text.count("| physics |") == 2 and "kernel alone µs" in text
    with pytest.raises(ValueError, match="rounds must be a positive int, got 0"):
        shield_profile.profile(rounds=0)
    assert shield_profile.main(["--rounds", "1", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "shield_profile.md").read_text().count("| ideal |") == 2
    assert len(json.loads((tmp_path / "shield_profile.json").read_text())["rows"]) == 4


def test_safety_block_reports_the_shield_overhead_and_the_dvc_safe_ratio() -> None:
    from dataclasses import replace

    from benchmarks.safety_block import safety_markdown, safety_section, safety_variants
    from benchmarks.step_rate import Settings, default_start_positions, run_interleaved

    settings = replace(Settings.make(quick=True, repeats=1), chunk_seconds=0.01, min_chunk=3,
                       max_chunk=20)
    variants = safety_variants(settings, default_start_positions(1))
    run_interleaved(variants, settings, log=lambda _: None)
    section = safety_section({v.name: v.result() for v in variants})
    assert set(section["shield"]) == {"physics_random", "physics_dvc", "physics_ppo"}
    for key in ("physics_random", "physics_dvc", "physics_ppo"):
        row = section["shield"][key]
        if key != "physics_ppo":  # PPO's commands are replayed only
            assert row["error"] is None
            step, inner = row["step_us"]["median"], row["env_us"]["median"]
            assert 0 < inner < step and row["overhead_us"]["n"] == 1
        # the replay: its setup checked the bare env ends every episode as the shielded run
        assert row["replay_error"] is None
        shielded, bare = row["replay_step_cpu_us"]["median"], row["replay_bare_cpu_us"]["median"]
        assert 0 < bare and 0 < shielded and row["replay_overhead_us"]["n"] == 1
        # the overhead as a share of the bare step, from the same round
        assert row["replay_overhead_fraction"]["median"] == pytest.approx(
            row["replay_overhead_us"]["median"] / bare)
        if key != "physics_ppo":
            assert row["overhead_fraction"]["median"] == pytest.approx(
                row["overhead_us"]["median"] / row["env_cpu_us"]["median"])
        # split three ways: the wrapper and hook, the rule, the reports (each one round)
        parts = [row[f"replay_{k}_us"] for k in ("hook", "rule", "reports")]
        assert all(p["n"] == 1 for p in parts)
        assert sum(p["median"] for p in parts) == pytest.approx(
            row["replay_overhead_us"]["median"])
    ratios = section["dvc_safe"]["rows"]
    assert ratios["dvcsafe_physics"]["ratio"]["n"] == 1
    assert ratios["dvcsaferobots_physics"]["ratio"]["n"] == 1
    text = safety_markdown(section)
    assert "shield overhead" in text and "DVC-safe ÷ DVC" in text
    assert "replaying recorded actions" in text and "of which reports" in text
    assert "of which wrapper and hook" in text and "of which rule" in text
    assert "| physics | ppo |" in text
    assert "overhead ÷ bare step" in text and "overhead ÷ inner step" in text
    share = f"{100 * section['shield']['physics_ppo']['replay_overhead_fraction']['median']:.1f} %"
    assert share in text.split("| physics | ppo |")[1].splitlines()[0]


def test_the_shield_replay_refuses_a_bare_env_that_does_not_replay_the_episode() -> None:
    """The replay measurement is only a measurement if the bare env, fed the commands the
    shield sent, runs the very same episode: its setup checks that and raises otherwise."""
    from benchmarks.safety_block import ShieldReplayLoop
    from benchmarks.step_rate import default_start_positions

    calls: list[int] = []

    def make_env() -> SafetyShield:  # the second env (the bare one) has another Δt
        calls.append(1)
        dt = 0.5 if len(calls) == 2 else 1.0
        return SafetyShield(swarm_env.parallel_env(dynamics="physics", dt=dt, max_steps=40))

    loop = ShieldReplayLoop("replay", "safety", make_env, actions="random",
                            start_positions=default_start_positions(1))
    with pytest.raises(RuntimeError, match="left episode 0 elsewhere"):
        loop.setup()


def test_the_shield_replay_names_a_bad_action_source() -> None:
    """An action source the replay does not know, or PPO without its model, is refused."""
    from benchmarks.safety_block import ShieldReplayLoop
    from benchmarks.step_rate import default_start_positions

    starts = default_start_positions(1)
    with pytest.raises(ValueError, match="'greedy'"):
        ShieldReplayLoop("replay", "safety", SafetyShield, actions="greedy",
                         start_positions=starts)
    with pytest.raises(ValueError, match="'ppo'"):
        ShieldReplayLoop("replay", "safety", SafetyShield, actions="ppo", start_positions=starts)
