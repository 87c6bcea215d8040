"""Tests of baselines.policies and baselines.cases: hand-computed steps, DVC, Table 1, episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

import swarm_env
from baselines.cases import (
    ALL_CASES,
    CASE_LABELS,
    TABLE1_CASES,
    PolicyParams,
    make_policy,
    table1,
)
from baselines.policies import (
    PSO,
    AdaptedPSO,
    AdaptedRPSO,
    AdaptedRPSODVC,
    OriginalRPSO,
    dvc_coefficients,
    parse_observations,
    repulsion,
    squash,
)
from swarm_env import observation_layout
from swarm_env.policy import Policy, rollout

LAYOUT = observation_layout(6)
OBS_DIM = LAYOUT["sectors"].stop
SQRT2 = math.sqrt(2.0)
# Table 1's guideline: c_hat = beta U/sqrt(2) with U = 2.7, beta = 0.9.
C_HAT = 0.9 * 2.7 / SQRT2


class FixedRNG:
    """Stands in for the policy's generator: returns preset r's and records the requests."""

    def __init__(self, r: np.ndarray) -> None:
        self.r = np.asarray(r, dtype=np.float64)
        self.calls: list[tuple[int, ...]] = []

    def random(self, size: tuple[int, ...]) -> np.ndarray:
        self.calls.append(tuple(size))
        assert tuple(size) == self.r.shape, f"policy asked for {size}, stub holds {self.r.shape}"
        return self.r.copy()


def make_obs(x, u, y, y_g, s=None, dirs=None, present=None, n_sectors: int = 6) -> np.ndarray:
    """Observation rows (float32) built field by field through the env's layout."""
    lay = observation_layout(n_sectors)
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    n = len(x)
    obs = np.zeros((n, lay["sectors"].stop), dtype=np.float32)
    obs[:, lay["position"]] = x
    obs[:, lay["last_command"]] = u
    obs[:, lay["personal_best"]] = y
    obs[:, lay["global_best"]] = y_g
    obs[:, lay["sector_distance"]] = 3.0 if s is None else s
    if dirs is not None:
        obs[:, lay["sector_direction"]] = np.asarray(dirs, dtype=np.float64).reshape(n, -1)
    if present is not None:
        obs[:, lay["sector_present"]] = present
    return obs


# One robot, two present sectors: a body 1 m away along +x and one 2 m away along +y. The
# empty sectors carry junk directions that must be ignored.
S_READ = [1.0, 2.0, 3.0, 3.0, 3.0, 3.0]
DIRS = [[1.0, 0.0], [0.0, 1.0], [0.6, 0.8], [-1.0, 0.0], [0.0, -1.0], [0.8, -0.6]]
PRESENT = [1, 1, 0, 0, 0, 0]
X, U, Y, YG = [1.0, 2.0], [0.5, -0.25], [2.0, 2.0], [0.5, 6.0]  # y - x = (1, 0), y_g - x = (-.5, 4)
R = np.array([[[0.5, 0.25]], [[0.75, 0.5]], [[0.25, 1.0]]])  # r1, r2, r3 for one robot


def one_robot_obs() -> np.ndarray:
    return make_obs([X], [U], [Y], [YG], [S_READ], [DIRS], [PRESENT])


def run_step(policy, obs: np.ndarray, r: np.ndarray) -> np.ndarray:
    stub = FixedRNG(r)
    policy.rng = stub
    out = policy(obs)
    assert stub.calls == [r.shape]  # one draw per step, all three r's at once
    return out


# ----------------------------------------------------------------------------- updates by hand


def test_pso_step_by_hand() -> None:
    p = PSO(LAYOUT, omega=0.5, c1=1.5, c2=2.0)
    out = run_step(p, one_robot_obs(), R)
    # u = w u + c1 r1 (y - x) + c2 r2 (y_g - x), component by component
    ux = 0.5 * 0.5 + 1.5 * 0.5 * 1.0 + 2.0 * 0.75 * (-0.5)
    uy = 0.5 * (-0.25) + 1.5 * 0.25 * 0.0 + 2.0 * 0.5 * 4.0
    assert out.shape == (1, 2) and out.dtype == np.float64
    np.testing.assert_allclose(out, [[ux, uy]], rtol=1e-12)


def test_adapted_pso_step_by_hand() -> None:
    p = AdaptedPSO(LAYOUT, omega=0.5, c1=1.5, c2=2.0)
    out = run_step(p, one_robot_obs(), R)
    # sgn(y - x) = (1, 0): sgn(0) = 0 (eq. 14); sgn(y_g - x) = (-1, 1)
    ux = 0.5 * 0.5 + 1.5 * 0.5 * 1 + 2.0 * 0.75 * (-1)
    uy = 0.5 * (-0.25) + 1.5 * 0.25 * 0 + 2.0 * 0.5 * 1
    np.testing.assert_allclose(out, [[ux, uy]], rtol=1e-12)


# F_t = 1/1 (-1, 0) + 1/2 (0, -1) = (-1, -0.5) with gamma = 1; with gamma = 2 it doubles.
def test_original_rpso_step_by_hand() -> None:
    p = OriginalRPSO(LAYOUT, omega=0.5, c1=1.5, c2=2.0, c3=0.8, gamma=2.0)
    out = run_step(p, one_robot_obs(), R)
    fx, fy = 2.0 * -1.0, 2.0 * -0.5
    ux = 0.5 * 0.5 + 1.5 * 0.5 * 1.0 + 2.0 * 0.75 * (-0.5) + 0.8 * 0.25 * fx
    uy = 0.5 * (-0.25) + 1.5 * 0.25 * 0.0 + 2.0 * 0.5 * 4.0 + 0.8 * 1.0 * fy
    np.testing.assert_allclose(out, [[ux, uy]], rtol=1e-12)


def test_adapted_rpso_step_by_hand_sign_and_tanh() -> None:
    p = AdaptedRPSO(LAYOUT, omega=0.5, c1=1.5, c2=2.0, c3=0.8)
    out = run_step(p, one_robot_obs(), R)
    ux = 0.5 * 0.5 + 1.5 * 0.5 * 1 + 2.0 * 0.75 * (-1) + 0.8 * 0.25 * (-1)
    uy = 0.5 * (-0.25) + 1.5 * 0.25 * 0 + 2.0 * 0.5 * 1 + 0.8 * 1.0 * (-1)
    np.testing.assert_allclose(out, [[ux, uy]], rtol=1e-12)

    t = AdaptedRPSO(LAYOUT, omega=0.5, c1=1.5, c2=2.0, c3=0.8, squash="tanh", tanh_scale=2.0)
    out = run_step(t, one_robot_obs(), R)
    th = math.tanh
    ux = 0.25 + 1.5 * 0.5 * th(1 / 2) + 2.0 * 0.75 * th(-0.5 / 2) + 0.8 * 0.25 * th(-1 / 2)
    uy = -0.125 + 0.0 + 2.0 * 0.5 * th(4 / 2) + 0.8 * 1.0 * th(-0.5 / 2)
    np.testing.assert_allclose(out, [[ux, uy]], rtol=1e-12)


def test_dvc_step_by_hand() -> None:
    p = AdaptedRPSODVC(LAYOUT, dt=1.0, alpha=0.9, beta=0.9, desired_speed=2.7)
    out = run_step(p, one_robot_obs(), R)
    # s1 = 1, s2 = 2: c1 = c2 = 0.9*0.9*1/sqrt(2)/2, c1 + c2 + c3 = 0.9*0.9*2/sqrt(2), w = 0.1
    c1 = 0.81 / SQRT2 / 2
    c3 = 1.62 / SQRT2 - 2 * c1
    ux = 0.1 * 0.5 + c1 * 0.5 * 1 + c1 * 0.75 * (-1) + c3 * 0.25 * (-1)
    uy = 0.1 * (-0.25) + c1 * 0.25 * 0 + c1 * 0.5 * 1 + c3 * 1.0 * (-1)
    np.testing.assert_allclose(out, [[ux, uy]], rtol=1e-12)
    np.testing.assert_allclose(p.last_coefficients["c3"], [c3])


def test_rows_are_independent_and_vectorized() -> None:
    """Two robots in one batch give what each gives alone (same r's)."""
    rng = np.random.default_rng(1)
    obs = random_batch(rng, 5)
    r = rng.random((3, 5, 2))
    for cls in (PSO, AdaptedPSO, OriginalRPSO, AdaptedRPSO, AdaptedRPSODVC):
        batch = run_step(cls(LAYOUT), obs, r)
        for i in range(5):
            alone = run_step(cls(LAYOUT), obs[i : i + 1], r[:, i : i + 1])
            np.testing.assert_allclose(batch[i : i + 1], alone, rtol=1e-12, err_msg=cls.__name__)


# ----------------------------------------------------------------------------- repulsion


def test_repulsion_two_sectors_ignores_empty_ones() -> None:
    o = parse_observations(one_robot_obs(), LAYOUT)
    np.testing.assert_allclose(repulsion(o.s, o.dirs, o.present), [[-1.0, -0.5]])
    np.testing.assert_allclose(repulsion(o.s, o.dirs, o.present, gamma=3.0), [[-3.0, -1.5]])
    # a robot with no body in range feels nothing, whatever its direction entries hold
    none = np.zeros_like(o.present)
    np.testing.assert_array_equal(repulsion(o.s, o.dirs, none), [[0.0, 0.0]])


def test_repulsion_epsilon_floor() -> None:
    s = np.array([[0.0, 1e-6, 3.0]])
    dirs = np.array([[[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]]])
    present = np.array([[True, True, False]])
    f = repulsion(s, dirs, present, gamma=1.0, epsilon=1e-3)
    np.testing.assert_allclose(f, [[-1e3, -1e3]])
    f = repulsion(s, dirs, present, gamma=1.0, epsilon=0.5)
    np.testing.assert_allclose(f, [[-2.0, -2.0]])
    assert np.isfinite(f).all()


def test_squash() -> None:
    z = np.array([-2.0, 0.0, 3.0])
    np.testing.assert_array_equal(squash(z), [-1.0, 0.0, 1.0])
    np.testing.assert_allclose(squash(z, "tanh", 2.0), np.tanh(z / 2.0))
    with pytest.raises(ValueError, match="squash"):
        squash(z, "clip")


# ----------------------------------------------------------------------------- DVC coefficients


def test_dvc_steps_numbers() -> None:
    omega, c1, c2, c3 = dvc_coefficients(np.array([[1.0, 2.0, 3, 3, 3, 3]]), 0.9, 0.9, 1.0, 2.7)
    # Step 1: U1 = 0.9, A+ = 0.81, c_hat1 = 0.81/sqrt(2) = 0.572756
    np.testing.assert_allclose(c1, [0.286378], atol=1e-6)
    np.testing.assert_allclose(c2, [0.286378], atol=1e-6)
    np.testing.assert_allclose(c1 + c2, [0.572756], atol=1e-6)
    # Step 2: U2 = 1.8, c_hat2 = 1.145513, c3 = c_hat2 - c1 - c2 = 0.572756
    np.testing.assert_allclose(c1 + c2 + c3, [1.145513], atol=1e-6)
    np.testing.assert_allclose(c3, [0.572756], atol=1e-6)
    # Step 3: omega = 1 - beta
    np.testing.assert_allclose(omega, [0.1])


def test_dvc_sorts_unsorted_readings_per_robot() -> None:
    s = np.array([[3.0, 2.0, 3.0, 1.0, 3.0, 3.0], [3.0, 3.0, 3.0, 3.0, 0.5, 3.0]])
    _, c1, _, c3 = dvc_coefficients(s, 0.9, 0.9, 1.0, 2.7)
    np.testing.assert_allclose(c1, [0.81 / SQRT2 / 2, 0.9 * 0.9 * 0.5 / SQRT2 / 2])
    np.testing.assert_allclose(c3, [0.81 / SQRT2, 0.9 * 0.9 * 2.5 / SQRT2])


def test_dvc_speed_cap() -> None:
    # s1 = 3: U = 0.9 * 3 = 2.7 = desired; s1 = 10 would ask 9 m/s, the cap keeps 2.7.
    s = np.array([[3.0] * 6, [10.0] * 6, [10.0, 20.0, 20.0, 20.0, 20.0, 20.0]])
    omega, c1, c2, c3 = dvc_coefficients(s, 0.9, 0.9, 1.0, 2.7)
    c_hat_cap = 0.9 * 2.7 / SQRT2
    np.testing.assert_allclose(c1 + c2, [c_hat_cap] * 3)
    np.testing.assert_allclose(c3, [0.0] * 3)  # both U's capped: no repulsion share
    # the speed bound of eq. 28 then equals the desired speed exactly
    np.testing.assert_allclose(SQRT2 * (c1 + c2 + c3) / (1 - omega), [2.7] * 3)
    # a lower cap binds earlier
    _, c1, _, _ = dvc_coefficients(np.array([[1.0, 2.0]]), 0.9, 0.9, 1.0, desired_speed=0.5)
    np.testing.assert_allclose(2 * c1, [0.9 * 0.5 / SQRT2])


def test_dvc_dt_enters_through_the_speed() -> None:
    # U1 = alpha s1/dt; A+ = beta U1/dt; c_hat = A+ dt/sqrt(2) = beta alpha s1/(dt sqrt(2))
    _, c1, _, _ = dvc_coefficients(np.array([[1.0, 2.0]]), 0.9, 0.9, 0.5, 2.7)
    np.testing.assert_allclose(2 * c1, [0.9 * min(0.9 * 1.0 / 0.5, 2.7) / SQRT2])


def test_dvc_equal_distances_and_contact() -> None:
    _, c1, c2, c3 = dvc_coefficients(np.array([[1.5, 1.5, 3, 3, 3, 3]]))
    assert c3[0] == 0.0 and c1[0] > 0.0
    omega, c1, c2, c3 = dvc_coefficients(np.array([[0.0, -0.2, 3, 3, 3, 3], [-0.1] * 6]))
    np.testing.assert_array_equal(c1, [0.0, 0.0])
    np.testing.assert_array_equal(c2, [0.0, 0.0])
    np.testing.assert_array_equal(c3, [0.0, 0.0])
    np.testing.assert_allclose(omega, [0.1, 0.1])
    # one sector: s2 = s1
    _, _, _, c3 = dvc_coefficients(np.array([[1.0]]))
    np.testing.assert_array_equal(c3, [0.0])


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"alpha": 1.0}, "alpha"),
        ({"alpha": 0.0}, "alpha"),
        ({"beta": 1.5}, "beta"),
        ({"beta": 0.0}, "beta"),
        ({"dt": 0.0}, "dt"),
        ({"desired_speed": -1.0}, "desired_speed"),
        ({"dims": 0}, "dims"),
    ],
)
def test_dvc_coefficients_validation(kwargs: dict, word: str) -> None:
    with pytest.raises(ValueError, match=word):
        dvc_coefficients(np.ones((2, 6)), **kwargs)


def test_dvc_policy_reads_range_for_empty_sectors() -> None:
    obs = one_robot_obs()
    obs[0, LAYOUT["sector_distance"].start + 1] = 0.5  # a junk distance in...
    obs[0, LAYOUT["sector_present"].start + 1] = 0.0  # ...a sector without a body
    p = AdaptedRPSODVC(LAYOUT, sensor_range=3.0)
    _, c1, _, c3 = p.coefficients(parse_observations(obs, LAYOUT))
    np.testing.assert_allclose(2 * c1, [0.81 / SQRT2])  # s1 = 1
    np.testing.assert_allclose(c3, [0.9 * 2.7 / SQRT2 - 0.81 / SQRT2])  # s2 = the range


# ----------------------------------------------------------------------------- Table 1


@pytest.mark.parametrize(
    ("rho_tag", "c12", "c3"),
    [("2", 0.2864, 1.1455), ("1", 0.4296, 0.8591), ("0.5", 0.5728, 0.5728)],
)
def test_table1_constants(rho_tag: str, c12: float, c3: float) -> None:
    t = table1()
    for algo in ("original", "adapted"):
        row = t[f"{algo}_rpso_rho{rho_tag}"]
        assert row["c1"] == row["c2"]
        assert round(row["c1"], 4) == c12
        assert round(row["c3"], 4) == c3
        assert round(row["omega"], 4) == 0.1
        assert round(row["c_hat"], 4) == 1.7183
        assert row["rho"] == pytest.approx(float(rho_tag))


def test_table1_covers_every_case() -> None:
    t = table1()
    assert set(t) == set(ALL_CASES)
    assert set(CASE_LABELS) == set(ALL_CASES)
    dvc = t["adapted_rpso_dvc"]
    assert dvc["alpha"] == 0.9 and dvc["omega"] == pytest.approx(0.1)
    assert math.isnan(dvc["c1"]) and math.isnan(dvc["c3"])
    for case in ("pso", "adapted_pso"):
        assert t[case]["c3"] == 0.0
        assert t[case]["c1"] == pytest.approx(C_HAT / 2)
    slower = table1(PolicyParams(desired_speed=1.35))
    assert slower["adapted_rpso_rho1"]["c1"] == pytest.approx(t["adapted_rpso_rho1"]["c1"] / 2)


def test_from_env_matches_table1() -> None:
    env = swarm_env.parallel_env(max_steps=5)
    t = table1()
    for case in TABLE1_CASES[:6]:
        p = make_policy(case, env)
        for key in ("omega", "c1", "c2", "c3"):
            assert getattr(p, key) == pytest.approx(t[case][key], rel=1e-12), (case, key)


# ----------------------------------------------------------------------------- bounds


def random_batch(rng: np.random.Generator, n: int) -> np.ndarray:
    angles = rng.uniform(0.0, 2 * np.pi, (n, 6))
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    present = rng.random((n, 6)) < 0.5
    s = np.where(present, rng.uniform(0.0, 3.0, (n, 6)), 3.0)
    return make_obs(
        rng.uniform(-10, 60, (n, 2)),
        rng.uniform(-3, 3, (n, 2)),
        rng.uniform(-10, 60, (n, 2)),
        rng.uniform(-10, 60, (n, 2)),
        s,
        np.where(present[..., None], dirs, 0.0),
        present,
    )


@pytest.mark.parametrize(
    "make",
    [
        lambda: AdaptedPSO(LAYOUT),
        lambda: AdaptedRPSO(LAYOUT, c1=0.2864, c2=0.2864, c3=1.1455),
        lambda: AdaptedRPSO(LAYOUT, squash="tanh", tanh_scale=0.3),
        lambda: AdaptedRPSODVC(LAYOUT),
        lambda: AdaptedRPSODVC(LAYOUT, squash="tanh"),
    ],
)
def test_adapted_commands_respect_the_per_component_bound(make) -> None:
    rng = np.random.default_rng(7)
    policy = make()
    policy.reset(11)
    for _ in range(20):
        obs = random_batch(rng, 50)
        u_prev = parse_observations(obs, LAYOUT).u
        out = policy(obs)
        if isinstance(policy, AdaptedRPSODVC):
            k = policy.last_coefficients
            omega, c_hat = k["omega"][:, None], (k["c1"] + k["c2"] + k["c3"])[:, None]
            s2 = np.sort(parse_observations(obs, LAYOUT).s, axis=1)[:, 1:2]
            assert (c_hat <= 0.81 * s2 / SQRT2 + 1e-12).all()  # Step 2's speed budget
        else:
            omega, c_hat = policy.omega, policy.c1 + policy.c2 + getattr(policy, "c3", 0.0)
        assert (np.abs(out) <= omega * np.abs(u_prev) + c_hat + 1e-12).all()


def test_original_rpso_is_not_bounded() -> None:
    """Without sgn a near body's repulsion is unbounded (the env saturates it)."""
    obs = make_obs(
        [[0.0, 0.0]],
        [[0.0, 0.0]],
        [[0.0, 0.0]],
        [[0.0, 0.0]],
        [[1e-4, 3, 3, 3, 3, 3]],
        [[[1.0, 0.0]] + [[0.0, 0.0]] * 5],
        [[1, 0, 0, 0, 0, 0]],
    )
    out = run_step(OriginalRPSO(LAYOUT), obs, np.ones((3, 1, 2)))
    assert out[0, 0] < -100.0 and out[0, 1] == 0.0
    out = run_step(AdaptedRPSO(LAYOUT), obs, np.ones((3, 1, 2)))
    np.testing.assert_allclose(out, [[-0.8591347391416553, 0.0]])


# ----------------------------------------------------------------------------- seeding


@pytest.mark.parametrize("cls", [PSO, AdaptedPSO, OriginalRPSO, AdaptedRPSO, AdaptedRPSODVC])
def test_seeded_sequences(cls) -> None:
    obs = random_batch(np.random.default_rng(3), 6)

    def sequence(seed):
        p = cls(LAYOUT)
        p.reset(seed)
        return np.stack([p(obs) for _ in range(4)])

    np.testing.assert_array_equal(sequence(5), sequence(5))
    assert not np.array_equal(sequence(5), sequence(6))
    assert not np.array_equal(sequence(None), sequence(None))
    p = cls(LAYOUT, seed=5)  # the constructor seed equals reset(5)
    np.testing.assert_array_equal(np.stack([p(obs) for _ in range(4)]), sequence(5))


def test_same_seed_same_episode() -> None:
    env = swarm_env.parallel_env(max_steps=20, dynamics="ideal")
    policy = make_policy("adapted_rpso_dvc", env)
    a = rollout(env, policy, seed=4).fitness
    b = rollout(env, policy, seed=4).fitness
    assert a == b


# ----------------------------------------------------------------------------- cases and episodes


@pytest.mark.parametrize("case", ALL_CASES)
def test_every_case_runs_an_episode(case: str) -> None:
    env = swarm_env.parallel_env(max_steps=30)
    policy = make_policy(case, env)
    assert isinstance(policy, Policy)
    assert policy.name == case
    result = rollout(env, policy, seed=0)
    assert len(result.fitness) == 31
    assert all(math.isfinite(f) for f in result.fitness)


@pytest.mark.parametrize("dynamics", ["ideal", "physics"])
def test_dvc_episode_both_dynamics(dynamics: str) -> None:
    env = swarm_env.parallel_env(max_steps=30, dynamics=dynamics)
    result = rollout(env, make_policy("adapted_rpso_dvc", env), seed=0)
    assert len(result.fitness) == 31
    assert result.fitness[-1] > result.fitness[0]  # the swarm advances toward the source


def test_unknown_case() -> None:
    env = swarm_env.parallel_env(max_steps=5)
    with pytest.raises(ValueError, match="adapted_rpso_dvc"):
        make_policy("rpso_fast", env)


def test_make_policy_passes_params() -> None:
    env = swarm_env.parallel_env(max_steps=5, dt=0.5, max_speed=2.0)
    params = PolicyParams(alpha=0.5, beta=0.8, gamma=2.0, epsilon=0.01, squash="tanh")
    dvc = make_policy("adapted_rpso_dvc", env, params)
    assert (dvc.alpha, dvc.beta, dvc.gamma, dvc.epsilon, dvc.squash) == (
        0.5,
        0.8,
        2.0,
        0.01,
        "tanh",
    )
    assert dvc.dt == 0.5 and dvc.desired_speed == pytest.approx(1.8)
    assert dvc.sensor_range == env.config.sensor.range
    rpso = make_policy("adapted_rpso_rho2", env, params)
    assert rpso.omega == pytest.approx(0.2) and rpso.squash == "tanh"
    assert rpso.c3 == pytest.approx(2 * (rpso.c1 + rpso.c2))
    assert rpso.c1 + rpso.c2 + rpso.c3 == pytest.approx(0.8 * 1.8 / SQRT2)
    with pytest.raises(ValueError, match="desired_speed"):
        make_policy("adapted_rpso_dvc", env, PolicyParams(desired_speed=2.5))


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("cls", "kwargs", "word"),
    [
        (PSO, {"omega": 1.0}, "omega"),
        (PSO, {"c1": -0.1}, "c1"),
        (PSO, {"c2": float("nan")}, "c2"),
        (AdaptedPSO, {"omega": -0.1}, "omega"),
        (AdaptedPSO, {"squash": "clip"}, "squash"),
        (AdaptedRPSO, {"tanh_scale": 0.0}, "tanh_scale"),
        (OriginalRPSO, {"c3": -1.0}, "c3"),
        (OriginalRPSO, {"gamma": 0.0}, "gamma"),
        (AdaptedRPSO, {"epsilon": -1e-3}, "epsilon"),
        (AdaptedRPSODVC, {"alpha": 1.2}, "alpha"),
        (AdaptedRPSODVC, {"beta": 0.0}, "beta"),
        (AdaptedRPSODVC, {"dt": -1.0}, "dt"),
        (AdaptedRPSODVC, {"desired_speed": 0.0}, "desired_speed"),
        (AdaptedRPSODVC, {"sensor_range": 0.0}, "sensor_range"),
        (PSO, {"name": ""}, "name"),
    ],
)
def test_constructor_validation(cls, kwargs: dict, word: str) -> None:
    with pytest.raises(ValueError, match=word):
        cls(LAYOUT, **kwargs)


def test_layout_and_observation_validation() -> None:
    with pytest.raises(ValueError, match="layout"):
        PSO({"position": slice(0, 2)})
    p = PSO(LAYOUT)
    with pytest.raises(ValueError, match="shape"):
        p(np.zeros((2, OBS_DIM - 1), dtype=np.float32))
    with pytest.raises(ValueError, match="finite"):
        p(np.full((1, OBS_DIM), np.nan, dtype=np.float32))
    assert p(np.zeros((0, OBS_DIM), dtype=np.float32)).shape == (0, 2)
    four = observation_layout(4)  # another sector count works through its own layout
    out = AdaptedRPSODVC(four)(make_obs([X], [U], [Y], [YG], n_sectors=4))
    assert out.shape == (1, 2)


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"alpha": 1.0}, "alpha"),
        ({"beta": 1.1}, "beta"),
        ({"gamma": 0.0}, "gamma"),
        ({"epsilon": 0.0}, "epsilon"),
        ({"desired_speed": -2.0}, "desired_speed"),
        ({"squash": "relu"}, "squash"),
        ({"alpha": "0.9"}, "alpha"),
    ],
)
def test_policy_params_validation(kwargs: dict, word: str) -> None:
    with pytest.raises(ValueError, match=word):
        PolicyParams(**kwargs)


@pytest.mark.skipif(__import__("baselines.policies").policies._dvc_kernel is None,
                    reason="numba not installed")
def test_compiled_dvc_matches_the_numpy_update_bit_for_bit():
    from baselines.policies import AdaptedRPSODVC, _parse
    from swarm_env import observation_layout

    lay = observation_layout(6)
    rng = np.random.default_rng(5)
    for sensor_range in (None, 3.0):
        policy = AdaptedRPSODVC(lay, sensor_range=sensor_range, seed=1)
        for n in (1, 6, 25):
            obs = rng.uniform(-20, 20, (n, 37)).astype(np.float32)
            obs[:, lay["sector_distance"]] = rng.choice([0.0, 0.3, 1.7, 3.0], (n, 6))
            obs[:, lay["sector_present"]] = rng.integers(0, 2, (n, 6))
            obs[:, lay["sector_direction"]] = rng.choice([-1.0, -0.0, 0.0, 0.6, 1.0], (n, 12))
            obs[: n // 2, lay["personal_best"]] = obs[: n // 2, lay["position"]]  # sgn(0)
            policy.reset(seed=n)
            compiled = policy(obs)
            policy.reset(seed=n)
            r = policy.rng.random((3, n, 2))
            reference = policy._update(_parse(obs, policy.layout, 6, 37), r)
            assert np.array_equal(compiled, reference)
            assert np.array_equal(np.signbit(compiled), np.signbit(reference))
