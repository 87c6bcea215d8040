"""The safe bound's assumptions as tests: adversarial placements never collide behind the
SafetyShield or the safe-DVC rule (and do collide without them), random policies behind the
shield never collide, safe commands pass unchanged, interventions are reported."""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import swarm_env
from baselines.cases import make_policy
from baselines.safe import AdaptedRPSODVCSafe, safe_sector_scale
from swarm_env.policy import act, rollout
from swarm_env.sensors import SectorRangeSensor
from swarm_env.wrappers import SafetyModel, SafetyShield, VelocityBounds

MODES = ("ideal", "physics")


class Scripted:
    """Fixed per-robot commands every step; ``safe=True`` scales them by the safe-DVC rule
    (half the gap of every sector, from the observation rows only)."""

    def __init__(self, env: Any, commands: np.ndarray, safe: bool = False) -> None:
        self.commands = np.asarray(commands, dtype=np.float64)
        self.layout = env.unwrapped.obs_layout
        self.model = SafetyModel.from_env(env) if safe else None
        self.name = "scripted"

    def reset(self, seed: int | None = None) -> None:
        pass

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        cmd = self.commands[: len(obs)]
        if self.model is None:
            return cmd
        lay = self.layout
        dist = np.where(obs[:, lay["sector_present"]] > 0.5, obs[:, lay["sector_distance"]],
                        self.model.sensor_range)
        scale, _ = safe_sector_scale(self.model, cmd, obs[:, lay["velocity"]].astype(float),
                                     dist)
        speed = np.hypot(cmd[:, 0], cmd[:, 1])
        sat = cmd * np.minimum(1.0, self.model.max_speed / np.maximum(speed, 1e-300))[:, None]
        return sat * scale[:, None]


def lost(env: Any, policy: Any, positions: np.ndarray, steps: int = 30) -> int:
    """Robots lost in ``steps`` steps from ``positions`` (policy fixed per robot)."""
    obs, _ = env.reset(seed=0, options={"positions": positions})
    for _ in range(steps):
        if not env.agents:
            break
        obs, *_ = env.step(act(policy, obs, list(env.agents)))
    return env.unwrapped.swarm_metrics().n_collided


def variants(env: Any, commands: np.ndarray) -> dict[str, tuple[Any, Any]]:
    """bare (must collide), shield, safe-DVC rule."""
    return {"bare": (env, Scripted(env, commands)),
            "shield": (SafetyShield(env), Scripted(env, commands)),
            "rule": (env, Scripted(env, commands, safe=True))}


# --- adversarial placements -------------------------------------------------------------------
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("gap", [3.5, 2.0, 1.0, 0.5, 0.2, 0.05, 0.01, 0.002])
def test_head_on_robots_never_meet(mode: str, gap: float) -> None:
    env = swarm_env.parallel_env(n_robots=2, course=[], dynamics=mode, max_steps=40)
    positions = np.array([[-(gap + 1.0) / 2, 0.0], [(gap + 1.0) / 2, 0.0]])
    commands = np.array([[3.0, 0.0], [-3.0, 0.0]])  # full speed at each other
    for name, (e, policy) in variants(env, commands).items():
        n = lost(e, policy, positions)
        assert (n > 0) if name == "bare" else (n == 0), (name, gap, n)


@pytest.mark.parametrize("mode", MODES)
def test_full_speed_at_a_wall(mode: str) -> None:
    env = swarm_env.parallel_env(n_robots=1, course=[], dynamics=mode, max_steps=40)
    x_max = env.unwrapped.course.x_max
    for start in (x_max - 10.0, x_max - 3.0, x_max - 1.0, x_max - 0.52):
        positions = np.array([[start, 0.3]])
        for name, (e, policy) in variants(env, np.array([[3.0, 0.4]])).items():
            n = lost(e, policy, positions)
            assert (n > 0) if name == "bare" else (n == 0), (name, start, n)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("gap", [0.9, 1.02, 1.2])
def test_full_speed_into_a_narrow_gap(mode: str, gap: float) -> None:
    """Two obstacles 2 m wide with a gap narrower than, about, or a bit above a robot."""
    course = [[12.0, (gap + 2.0) / 2, 1.0], [12.0, -(gap + 2.0) / 2, 1.0]]
    env = swarm_env.parallel_env(n_robots=1, course=course, dynamics=mode, max_steps=40)
    for y in (0.0, 0.04, 0.3):
        for name, (e, policy) in variants(env, np.array([[3.0, 0.0]])).items():
            n = lost(e, policy, np.array([[0.0, y]]))
            if name != "bare":
                assert n == 0, (name, gap, y)
            elif gap < 1.0 or y > 0.1:
                assert n > 0, (gap, y)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("gap", [3.05, 4.0, 5.9])
def test_robot_out_of_range_approaching_at_full_speed(mode: str, gap: float) -> None:
    """Beyond the 3 m range neither robot sees the other; together they close 6 m a step."""
    env = swarm_env.parallel_env(n_robots=2, course=[], dynamics=mode, max_steps=40)
    positions = np.array([[-(gap + 1.0) / 2, 0.0], [(gap + 1.0) / 2, 0.1]])
    commands = np.array([[3.0, 0.0], [-3.0, 0.0]])
    for name, (e, policy) in variants(env, commands).items():
        n = lost(e, policy, positions)
        assert (n > 0) if name == "bare" else (n == 0), (name, gap, n)


# --- random policies behind the shield --------------------------------------------------------
@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), mode=st.sampled_from(MODES),
       scale=st.sampled_from([1.0, 3.0, 10.0]))
def test_random_policies_behind_the_shield_never_collide(seed: int, mode: str,
                                                         scale: float) -> None:
    env = SafetyShield(swarm_env.parallel_env(dynamics=mode, max_steps=150))
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    while env.agents:
        actions = {a: rng.uniform(-scale, scale, 2) for a in env.agents}
        obs, _, term, _, infos = env.step(actions)
        assert not any(term.values()), f"collision at step {env.unwrapped.step_count}"
        assert not any(i["safety_shield"]["infeasible"] for i in infos.values())


def test_a_pair_left_at_the_margin_by_rounding_may_stand_still() -> None:
    """Found by hypothesis: two robots the rule brought to exactly the margin apart (a gap of
    m − 1e-16 after rounding) must still have a feasible command (standing still)."""
    seed = 46723
    env = SafetyShield(swarm_env.parallel_env(dynamics="ideal", max_steps=150))
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    while env.agents:
        _, _, term, _, infos = env.step({a: rng.uniform(-3.0, 3.0, 2) for a in env.agents})
        assert not any(term.values())
        assert not any(i["safety_shield"]["infeasible"] for i in infos.values()), \
            env.unwrapped.step_count


def test_random_policy_without_the_shield_collides() -> None:
    env = swarm_env.parallel_env(dynamics="ideal", max_steps=150)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    while env.agents:
        env.step({a: rng.uniform(-3, 3, 2) for a in env.agents})
    assert env.swarm_metrics().n_collided > 0


# --- the shield's contract ---------------------------------------------------------------------
@pytest.mark.parametrize("mode", MODES)
def test_safe_commands_pass_unchanged(mode: str) -> None:
    """A slow command in open space is not touched: the env applies it bit for bit."""
    env = swarm_env.parallel_env(n_robots=2, course=[], dynamics=mode)
    shield = SafetyShield(env)
    shield.reset(seed=0, options={"positions": np.array([[-2.0, 0.0], [2.0, 0.0]])})
    command = np.array([0.1234567, -0.0987654])
    _, _, _, _, infos = shield.step({"robot_0": command, "robot_1": np.zeros(2)})
    assert infos["robot_0"]["safety_shield"] == {"intervened": False, "scale": 1.0,
                                                 "change": 0.0, "infeasible": False}
    assert np.array_equal(env.last_command[0], command)


def test_each_step_reports_its_own_interventions() -> None:
    """A step that scales no robot reports every robot untouched (one shared dict), also
    right after a step that scaled both, and the next scaled step reports both again."""
    env = swarm_env.parallel_env(n_robots=2, course=[], dynamics="ideal")
    shield = SafetyShield(env)
    shield.reset(seed=0, options={"positions": np.array([[-1.0, 0.0], [1.0, 0.0]])})
    slow = {"robot_0": np.array([0.0, 0.01]), "robot_1": np.array([0.0, -0.01])}
    fast = {"robot_0": np.array([3.0, 0.0]), "robot_1": np.array([-3.0, 0.0])}
    untouched = {"intervened": False, "scale": 1.0, "change": 0.0, "infeasible": False}
    for actions, scaled in ((slow, False), (fast, True), (slow, False), (fast, True)):
        reports = [i["safety_shield"] for i in shield.step(actions)[4].values()]
        assert len(reports) == 2
        if scaled:
            assert all(r["intervened"] and 0.0 < r["scale"] < 1.0 for r in reports)
        else:
            assert reports == [untouched, untouched] and reports[0] is reports[1]


def test_interventions_are_reported() -> None:
    env = swarm_env.parallel_env(n_robots=2, course=[], dynamics="ideal")
    shield = SafetyShield(env)
    shield.reset(seed=0, options={"positions": np.array([[-1.0, 0.0], [1.0, 0.0]])})
    _, _, _, _, infos = shield.step({"robot_0": np.array([3.0, 0.0]),
                                     "robot_1": np.array([-3.0, 0.0])})
    for agent in ("robot_0", "robot_1"):
        report = infos[agent]["safety_shield"]
        assert report["intervened"] and not report["infeasible"]
        assert 0.0 < report["scale"] < 1.0
        assert report["change"] == pytest.approx(3.0 * (1.0 - report["scale"]))
    # free gap 1 m, half each less the margin: each may approach 0.4995 m
    assert env.last_command[0, 0] == pytest.approx((1.0 - shield.margin) / 2)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("bounded", [False, True], ids=["direct", "in_velocity_bounds"])
def test_reports_off_leave_infos_alone_and_the_episode_bit_for_bit(mode: str,
                                                                   bounded: bool) -> None:
    """``reports=False``: the same episode (observations, rewards, the commands sent, λ and
    flags) without the per-robot reports, directly on the env and behind VelocityBounds."""
    def run(reports: bool) -> tuple[list[Any], list[dict[str, Any]]]:
        shield = SafetyShield(swarm_env.parallel_env(dynamics=mode, max_steps=40),
                              reports=reports)
        env = VelocityBounds(shield) if bounded else shield
        rng = np.random.default_rng(3)
        obs, _ = env.reset(seed=2)
        trace, infos_seen = [], []
        while env.agents:
            actions = {a: rng.uniform(-1.0 if bounded else -3.0, 1.0 if bounded else 3.0, 2)
                       for a in env.agents}
            obs, rewards, _, _, infos = env.step(actions)
            trace.append((obs, rewards, shield.last_scale, shield.last_flag,
                          shield.unwrapped.last_command.copy()))
            infos_seen.append(infos)
        return trace, infos_seen

    (on, infos_on), (off, infos_off) = run(True), run(False)
    assert len(on) == len(off) == 40
    for a, b in zip(on, off, strict=True):
        assert a[0].keys() == b[0].keys() and a[1] == b[1]
        assert all(np.array_equal(a[0][k], b[0][k]) for k in a[0])
        assert all(np.array_equal(x, y) for x, y in zip(a[2:], b[2:], strict=True))
    assert any(step[3].any() for step in off)  # the shield acted
    assert all("safety_shield" in i for step in infos_on for i in step.values())
    for (_, _, scale, flag, _), infos in zip(on, infos_on, strict=True):  # each robot's own row
        reports = [i["safety_shield"] for i in infos.values()]
        assert [r["intervened"] for r in reports] == (flag != 0).tolist()
        assert [r["infeasible"] for r in reports] == (flag == 2).tolist()
        assert [r["scale"] for r in reports] == scale.tolist()
    assert not any("safety_shield" in i for step in infos_off for i in step.values())
    for bad in (0, 1, "yes", None):
        with pytest.raises(ValueError, match=re.escape(f"reports must be True or False, got "
                                                       f"{bad!r}")):
            SafetyShield(swarm_env.parallel_env(), reports=bad)


def test_shield_composes_with_velocity_bounds() -> None:
    env = VelocityBounds(SafetyShield(swarm_env.parallel_env(dynamics="physics",
                                                             max_steps=60)))
    obs, _ = env.reset(seed=1)
    while env.agents:
        obs, _, term, _, infos = env.step({a: np.ones(2) for a in env.agents})
        assert not any(term.values())
        assert all("safety_shield" in i and "velocity_bounds" in i for i in infos.values())


def test_the_shield_refuses_to_sit_outside_velocity_bounds() -> None:
    with pytest.raises(ValueError, match=r"VelocityBounds\(SafetyShield\(env\)\)"):
        SafetyShield(VelocityBounds(swarm_env.parallel_env()))


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("n_sectors, sensor_range", [(4, 3.0), (8, 2.5)])
def test_the_shield_bounds_by_the_sensor_the_robots_carry(mode: str, n_sectors: int,
                                                          sensor_range: float) -> None:
    """A sensor given to the env (not the config's default) sets the sectors and range the
    rule reads: random commands behind the shield still never collide."""
    sensor = SectorRangeSensor(range=sensor_range, n_sectors=n_sectors)
    base = swarm_env.parallel_env(dynamics=mode, max_steps=120, sensors=[sensor])
    assert (base.config.sensor.n_sectors, base.config.sensor.range) == (n_sectors, sensor_range)
    env = SafetyShield(base)
    assert env.model.sensor_range == sensor_range and env._arcs.shape == (n_sectors, 5)
    rng = np.random.default_rng(n_sectors)
    for seed in range(3):
        env.reset(seed=seed)
        while env.agents:
            _, _, term, _, _ = env.step({a: rng.uniform(-3.0, 3.0, 2) for a in env.agents})
            assert not any(term.values()), (seed, base.step_count)


def test_bad_margin_and_short_range_are_errors() -> None:
    for margin in (0.0, -1.0, float("nan"), "0.01", "abc", None, True):
        with pytest.raises(ValueError, match=f"margin must be a finite distance > 0 .m., "
                                             f"got {re.escape(repr(margin))}"):
            SafetyShield(swarm_env.parallel_env(), margin=margin)
    with pytest.raises(ValueError, match=re.escape(  # braking from 3 m/s: more than 1 m / 2
            "braking reserve from max speed 3.0 m/s (0.75 m) within half the sensor range "
            "1.0 m less the margin 0.001 m (0.499 m)")):
        SafetyShield(swarm_env.parallel_env(dynamics="physics", sensor_range=1.0))
    with pytest.raises(ValueError, match=re.escape("margin=10.0 must be below the sensor range "
                                                   "(3.0 m)")):
        SafetyShield(swarm_env.parallel_env(), margin=10.0)


def test_the_shield_names_bad_agents_and_commands() -> None:
    shield = SafetyShield(swarm_env.parallel_env(n_robots=3))
    shield.reset(seed=0)
    agents = list(shield.agents)
    with pytest.raises(KeyError, match=re.escape("agents ['robot_9'] are not live agents")):
        shield.shield(["robot_9"], np.zeros((1, 2)))
    bad = np.zeros((3, 2))
    bad[2] = [np.nan, 3.0]
    with pytest.raises(ValueError, match=re.escape("the command of 'robot_2' is [nan, 3.0]")):
        shield.shield(agents, bad)
    with pytest.raises(ValueError, match=re.escape("real numbers of shape (3, 2), got <U1 of "
                                                   "shape (3, 2)")):
        shield.shield(agents, [["0", "0"]] * 3)
    with pytest.raises(ValueError, match=re.escape("got complex128 of shape (3, 2)")):
        shield.shield(agents, np.zeros((3, 2)) + 1j)
    scale, flag = shield.shield(agents, np.zeros((3, 2)))
    assert scale.tolist() == [1.0] * 3 and flag.tolist() == [0] * 3


@pytest.mark.parametrize("action", [["0.5", "0"], np.array([0.5 + 1j, 0.0])],
                         ids=["strings", "complex"])
def test_velocity_bounds_refuses_what_the_env_refuses(action: Any) -> None:
    """Strings and complex numbers are not velocity commands (the env refuses them too;
    NumPy would silently parse the strings and drop the imaginary part)."""
    env = VelocityBounds(swarm_env.parallel_env(n_robots=1))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=re.escape("action for 'robot_0' is not real numbers")):
        env.step({"robot_0": action})
    with pytest.raises(ValueError, match=re.escape("action for 'robot_0' must be real numbers")):
        env.unwrapped.step({"robot_0": action})


@pytest.mark.parametrize("action", [["3", "0"], ["0.1", "0"], [0.5 + 1j, 0.0]],
                         ids=["strings-it-would-scale", "strings-it-would-not", "complex"])
def test_the_shield_behind_a_wrapper_refuses_what_the_env_refuses(action: Any) -> None:
    """Behind another wrapper the shield parses the action dict itself: strings and complex
    numbers reach the env, which refuses them, whether or not the command would be scaled
    (NumPy's float cast would have parsed "3" and sent the shield's own row)."""
    from pettingzoo.utils.wrappers import BaseParallelWrapper

    env = SafetyShield(BaseParallelWrapper(swarm_env.parallel_env(n_robots=1,
                                                                  dynamics="ideal")))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=re.escape("action for 'robot_0' must be real numbers")):
        env.step({"robot_0": action})


def test_a_brake_too_weak_for_the_step_is_refused_naming_the_fields() -> None:
    """ρ ≥ 1/2 (a full brake leaves half its length after a step) has no braking factor; the
    refusal names the config fields behind it, the shield's and DVC-safe's alike."""
    message = ("braking from RobotConfig.max_speed=3.0 m/s at RobotConfig.max_accel=2 m/s² "
               "leaves 0.75 of its length after one step of EpisodeConfig.dt=0.2 s (≥ 1/2)")
    env = swarm_env.parallel_env(dt=0.2, physics_dt=0.05, max_accel=2.0)
    with pytest.raises(ValueError, match=re.escape(message)):
        SafetyShield(env)
    with pytest.raises(ValueError, match=re.escape(message)):
        make_policy("adapted_rpso_dvc_safe", env)


# --- safe DVC -------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", MODES)
def test_dvc_safe_loses_no_robot_where_dvc_does(mode: str) -> None:
    env = swarm_env.parallel_env(dynamics=mode, max_steps=750)
    safe = make_policy("adapted_rpso_dvc_safe", env)
    assert isinstance(safe, AdaptedRPSODVCSafe)
    dvc = make_policy("adapted_rpso_dvc", env)
    # seeds where DVC loses robots in the committed reproduction (results/<mode>/episodes.csv)
    seeds = {"ideal": (1, 4, 81), "physics": (23, 32, 41)}[mode]
    assert sum(rollout(env, dvc, s).final_collided for s in seeds) > 0
    assert sum(rollout(env, safe, s).final_collided for s in seeds) == 0


def test_dvc_safe_is_deterministic_and_only_shrinks_dvc() -> None:
    env = swarm_env.parallel_env(dynamics="physics", max_steps=60)
    safe = make_policy("adapted_rpso_dvc_safe", env)
    a, b = rollout(env, safe, 3), rollout(env, safe, 3)
    assert a.fitness == b.fitness
    obs, _ = env.reset(seed=3)
    safe.reset(3)
    batch = np.stack([obs[x] for x in env.agents])
    dvc = make_policy("adapted_rpso_dvc", env)
    dvc.reset(3)
    raw = dvc(batch)
    out = safe(batch)
    assert np.allclose(out, raw * safe.last_scale[:, None])
    assert ((safe.last_scale >= 0) & (safe.last_scale <= 1)).all()


@pytest.mark.parametrize("mode", ["ideal", "physics"])
@pytest.mark.parametrize("below", [2.3e-8, 7e-11, 0.0, -5e-13])
def test_a_gap_read_at_the_margin_lets_the_robot_move_away(mode: str, below: float) -> None:
    """Found by review: the float32 readings leave a gap the rule kept at its margin up to
    ~1e-7 below it (2.3e-8 in an ideal episode), or within the search's aim above it; the
    rule then refused every command for good (ideal: flag 2) or braked the robot to rest for as
    long as the gap stayed (physics: λ = 0). Moving away is safe and now allowed; toward the
    body the approach stays within MIN_ROOM, and a gap further below is still refused."""
    from baselines.safe import OBSERVATION_ROUNDING
    from swarm_env.wrappers import MIN_ROOM

    model = SafetyModel.from_env(swarm_env.parallel_env(dynamics=mode))
    dist = np.full((1, 6), model.sensor_range)
    dist[0, 0] = model.margin - below  # a body in sector 0, straight along +x
    rest = np.zeros((1, 2))
    lam, flag = safe_sector_scale(model, np.array([[-3.0, 0.0]]), rest, dist)
    assert lam[0] > 0.1 and flag[0] == 1
    lam, flag = safe_sector_scale(model, np.array([[3.0, 0.0]]), rest, dist)
    assert lam[0] * 3.0 * model.dt <= MIN_ROOM and flag[0] == 1
    dist[0, 0] = model.margin - 2 * OBSERVATION_ROUNDING
    lam, flag = safe_sector_scale(model, np.array([[-3.0, 0.0]]), rest, dist)
    assert lam[0] == 0.0 and flag[0] == 2


def test_the_compiled_safe_dvc_reads_a_margin_gap_as_the_plain_rule_does() -> None:
    """The policy's compiled pass gives the plain pass's λ on rows read at the margin."""
    from baselines.safe import _safe_dvc, _safe_dvc_kernel

    if _safe_dvc_kernel is None:
        pytest.skip("numba not installed")
    env = swarm_env.parallel_env(dynamics="ideal")
    policy = make_policy("adapted_rpso_dvc_safe", env)
    obs, _ = env.reset(seed=0)
    rows = np.stack([obs[a] for a in env.agents]).astype(np.float64)
    lay = env.obs_layout
    rows[:, lay["sector_distance"]] = policy.model.sensor_range
    rows[:, lay["sector_present"]] = 1.0
    rows[:, lay["sector_distance"].start] = policy.model.margin - 2.3e-8
    commands = np.tile([[-3.0, 0.0], [3.0, 0.0]], (3, 1))
    got = []
    for fn in (_safe_dvc, _safe_dvc_kernel):
        out, info = np.empty((6, 2)), np.empty((6, 2))
        fn(rows, commands, policy._index, policy._consts, out, info)
        got.append(info.copy())
    np.testing.assert_array_equal(got[0], got[1])
    assert (got[0][0::2, 0] > 0.1).all() and (got[0][:, 1] == 1).all()


def test_dvc_safe_from_env_keeps_the_seed_and_dvcs_own_range() -> None:
    """from_env passed DVC's keywords on rebuilt by hand and dropped ``seed`` (an unseeded
    generator) and an explicit ``sensor_range``."""
    env = swarm_env.parallel_env()
    a, b = (AdaptedRPSODVCSafe.from_env(env, seed=7) for _ in range(2))
    assert np.array_equal(a.rng.random(3), b.rng.random(3))
    assert AdaptedRPSODVCSafe.from_env(env, sensor_range=1.0).sensor_range == 1.0
    assert AdaptedRPSODVCSafe.from_env(env).model.sensor_range == env.config.sensor.range
