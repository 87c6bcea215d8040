"""The batched env (issue 15): env b with seed s + b is the single env's episode for seed s,
bit for bit, on the fast path (compiled and NumPy) and through the fallback; automatic reset;
bad input named by env and robot; the broad phase and the reductions it replaces."""

from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import swarm_env
from baselines.cases import make_policy
from swarm_env import contacts
from swarm_env.course import sample_start
from swarm_env.vector import BatchedFallbackWarning, BatchedSwarmEnv, kernels

ROOT = Path(__file__).resolve().parents[1]


def _single_episode(seed: int, kw: dict, actions_of, steps: int) -> list[dict]:
    """The single env's episode: per step the world and every live agent's outputs."""
    env = swarm_env.parallel_env(**kw)
    obs, _ = env.reset(seed=seed)
    out = [{"positions": env.world.positions.copy(), "obs": obs,
            "swarm": env.swarm_metrics().to_dict()}]
    for k in range(steps):
        if not env.agents:
            break
        o, r, te, tr, _ = env.step(actions_of(k, env, obs))
        obs = o
        out.append({"positions": env.world.positions.copy(), "active": env.world.active.copy(),
                    "velocities": env.world.velocities.copy(), "obs": o, "rewards": r,
                    "terms": te, "truncs": tr, "swarm": env.swarm_metrics().to_dict()})
    return out


def _random_actions(num_envs: int, n: int, steps: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    a = rng.uniform(-3.0, 3.0, (steps, num_envs, n, 2))
    a[..., 0] += 1.5
    return a


def _assert_same_step(ref: dict, venv: BatchedSwarmEnv, b: int, out: tuple | None) -> None:
    np.testing.assert_array_equal(venv.positions[b], ref["positions"])
    metrics = venv.swarm_metrics()
    for key, value in ref["swarm"].items():
        assert metrics[key][b] == value, key
    if out is None:
        for agent, o in ref["obs"].items():
            assert np.array_equal(out_obs := venv.observations[b, int(agent[6:])], o), out_obs
        return
    obs, rewards, terms, truncs, infos = out
    np.testing.assert_array_equal(venv.active[b], ref["active"])
    np.testing.assert_array_equal(venv._backend.velocities[b], ref["velocities"]) \
        if venv.fast else None
    for agent, o in ref["obs"].items():
        i = int(agent[6:])
        assert np.array_equal(obs[b, i], o), (agent, obs[b, i], o)
        assert rewards[b, i] == ref["rewards"][agent]
        assert terms[b, i] == ref["terms"][agent]
        assert truncs[b, i] == ref["truncs"][agent]
        assert infos["acted"][b, i]
    assert infos["acted"][b].sum() == len(ref["obs"])


def _restart_single(env, obs_b: np.ndarray, seed: int) -> None:  # noqa: ANN001
    """Reset the single env ``env`` with ``seed``; its first observation is the batched env's
    row ``obs_b`` (env b restarted in this step)."""
    o, _ = env.reset(seed=seed)
    np.testing.assert_array_equal(obs_b, np.stack([o[a] for a in env.possible_agents]))


def _step_single(env, actions_b: np.ndarray) -> tuple[list[tuple[str, int]], tuple]:  # noqa: ANN001
    """Step the single env ``env`` with its live robots' rows of the batched env's actions
    ``actions_b`` (N, 2): the (agent, row) pairs that acted and the step's five dicts."""
    pairs = [(a, env.possible_agents.index(a)) for a in env.agents]
    return pairs, env.step({a: actions_b[i] for a, i in pairs})


def _check_identity(kw: dict, num_envs: int, seed: int, steps: int,
                    policy_case: str | None = None) -> None:
    """Batched (disabled autoreset) against the single env, every step, every env."""
    venv = BatchedSwarmEnv(num_envs, autoreset_mode="disabled", **kw)
    n = venv.n_robots
    acts = _random_actions(num_envs, n, steps, seed)
    policy = None
    if policy_case is not None:
        policy = make_policy(policy_case, venv.template)
        policy.reset_envs([seed + b for b in range(num_envs)])
    obs, info = venv.reset(seed=seed)
    history = [None]
    for k in range(steps):
        a = acts[k] if policy is None else policy.act_envs(obs, info["live"])
        out = venv.step(a)
        obs, info = out[0], out[4]
        history.append((out, venv.positions.copy(), venv.swarm_metrics()))
    for b in range(num_envs):
        single_policy = None
        if policy_case is not None:
            single_policy = make_policy(policy_case, venv.template)
            single_policy.reset(seed + b)

        def actions_of(k: int, env, o: dict, b: int = b, sp=single_policy) -> dict:
            if sp is None:
                return {a: acts[k, b, env.agent_name_mapping[a]] for a in env.agents}
            from swarm_env.policy import act
            return act(sp, o, list(env.agents))

        ref = _single_episode(seed + b, kw, actions_of, steps)
        for k, step in enumerate(ref):
            if k == 0:
                continue
            out, positions, metrics = history[k]
            np.testing.assert_array_equal(positions[b], step["positions"])
            for key, value in step["swarm"].items():  # None (arrival_time): NaN
                assert metrics[key][b] == value or (value is None
                                                    and np.isnan(metrics[key][b])), (k, key)
            obs_k, rewards, terms, truncs, infos = out
            for agent, o in step["obs"].items():
                i = int(agent[6:])
                assert np.array_equal(obs_k[b, i], o), (b, k, agent)
                assert rewards[b, i] == step["rewards"][agent], (b, k, agent)
                assert terms[b, i] == step["terms"][agent]
                assert truncs[b, i] == step["truncs"][agent]
            assert infos["acted"][b].sum() == len(step["obs"])
        if len(ref) - 1 < steps:  # the single episode ended: nothing acts any more
            assert not history[len(ref)][0][4]["live"][b].any()


@pytest.mark.parametrize("dynamics", ["ideal", "physics"])
@pytest.mark.parametrize(("num_envs", "seed"), [(1, 0), (3, 7)])
def test_random_actions_equal_the_single_env(dynamics: str, num_envs: int, seed: int) -> None:
    _check_identity({"dynamics": dynamics}, num_envs, seed, steps=40)


@pytest.mark.parametrize("dynamics", ["ideal", "physics"])
@pytest.mark.parametrize("case", ["adapted_rpso_dvc", "adapted_rpso_rho0.5",
                                  "original_rpso_rho1"])
def test_policy_episodes_equal_the_single_env(dynamics: str, case: str) -> None:
    """Long episodes with collisions against obstacles, walls and robots."""
    _check_identity({"dynamics": dynamics, "max_steps": 160}, 3, 11, steps=160,
                    policy_case=case)


@pytest.mark.parametrize("kw", [
    {"scenario": "forest"},
    {"scenario": "gap_course", "dynamics": "physics"},
    {"memory": "decay", "memory_decay": 0.01},
    {"n_robots": 11},
    {"n_sectors": 8, "sensor_range": 2.0, "dynamics": "physics"},
    {"robot_model": "holonomic", "max_accel": 2.0},
], ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()))
def test_fast_path_options_equal_the_single_env(kw: dict) -> None:
    venv = BatchedSwarmEnv(2, **kw)
    assert venv.fast, venv.fallback_reason
    _check_identity({**kw, "max_steps": 80}, 2, 3, steps=80, policy_case="adapted_rpso_dvc")


@pytest.mark.parametrize("kw", [{"robot_model": "mecanum"}, {"robot_model": "diff_drive"}])
def test_the_fallback_warns_and_equals_the_single_env(kw: dict) -> None:
    with pytest.warns(BatchedFallbackWarning, match="loop"):
        venv = BatchedSwarmEnv(2, **kw)
    assert not venv.fast and venv.fallback_reason
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BatchedFallbackWarning)
        _check_identity({**kw, "max_steps": 30}, 2, 5, steps=30, policy_case="adapted_rpso_dvc")


def _fingerprint(kw_json: str, num_envs: int, seed: int, steps: int) -> str:
    """A hash of ``steps`` DVC-driven steps of the batched env of ``kw_json`` (its keywords,
    JSON, as a subprocess receives them): everything it returns, the positions and the swarm
    metrics, automatic resets included."""
    kw = json.loads(kw_json)
    venv = BatchedSwarmEnv(num_envs, **kw)
    assert venv.fast, venv.fallback_reason
    policy = make_policy("adapted_rpso_dvc", venv.template)
    policy.reset_envs(range(seed, seed + num_envs))
    obs, info = venv.reset(seed=seed)
    h = hashlib.sha256()
    for _ in range(steps):
        obs, r, te, tr, info = venv.step(policy.act_envs(obs, info["live"]))
        if info["reset"].any():
            policy.reset_envs(info["seed"].tolist())
        for a in (obs, r, te, tr, venv.positions, info["live"], *info["swarm"].values()):
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _plain_fingerprints(args: list[tuple[str, int, int, int]], timeout: float) -> list[str]:
    """:func:`_fingerprint` of each of ``args`` in a subprocess with SWARM_ENV_NO_NUMBA=1: the
    NumPy path."""
    code = ("import json, sys; from tests.test_vector import _fingerprint; "
            "print(json.dumps([_fingerprint(*a) for a in json.loads(sys.argv[1])]))")
    env = {**os.environ, "SWARM_ENV_NO_NUMBA": "1"}
    out = subprocess.run([sys.executable, "-c", code, json.dumps(args)], cwd=ROOT, env=env,
                         check=True, capture_output=True, text=True, timeout=timeout)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_numpy_path_gives_the_compiled_numbers() -> None:
    """SWARM_ENV_NO_NUMBA=1 (a subprocess): the NumPy path, the same fingerprint."""
    args = [(json.dumps({"dynamics": d}), 3, 4, 60) for d in ("ideal", "physics")]
    assert _plain_fingerprints(args, timeout=600) == [_fingerprint(*a) for a in args]


# --- automatic reset ------------------------------------------------------------------------
def _reset_obs(seed: int, **kw) -> np.ndarray:
    env = swarm_env.parallel_env(**kw)
    env.reset(seed=seed)
    return env.observation_array()


def test_next_step_autoreset() -> None:
    venv = BatchedSwarmEnv(2, max_steps=3)
    venv.reset(seed=5)
    zero = np.zeros((2, 6, 2))
    for _ in range(3):
        obs, r, te, tr, info = venv.step(zero)
    assert info["episode_over"].all() and tr.all() and not info["live"].any()
    obs, r, te, tr, info = venv.step(np.full((2, 6, 2), np.nan))  # ignored: nothing acts
    assert info["reset"].all() and not info["acted"].any()
    assert not r.any() and not te.any() and not tr.any() and info["live"].all()
    assert list(info["seed"]) == [5 + 2, 6 + 2]  # episode k of env b: seed + b + k·B
    for b in range(2):
        np.testing.assert_array_equal(obs[b], _reset_obs(5 + b + 2, max_steps=3))
    assert (info["step"] == 0).all()


def test_same_step_autoreset_keeps_the_final_observation() -> None:
    venv = BatchedSwarmEnv(2, autoreset_mode="same_step", max_steps=3)
    venv.reset(seed=[10, 20])
    slow = np.zeros((2, 6, 2))
    slow[..., 0] = 0.3
    for _ in range(2):
        venv.step(slow)
    last = venv.observations.copy()
    obs, r, te, tr, info = venv.step(slow)
    assert info["_final"].all() and tr.all() and info["reset"].all() and info["live"].all()
    env = swarm_env.parallel_env(max_steps=3)
    env.reset(seed=10)
    for _ in range(3):
        final, *_ = env.step({a: np.array([0.3, 0.0]) for a in env.agents})
    for agent, o in final.items():
        np.testing.assert_array_equal(info["final_obs"][0, int(agent[6:])], o)
    assert not np.array_equal(info["final_obs"], last)
    np.testing.assert_array_equal(obs[0], _reset_obs(12, max_steps=3))
    np.testing.assert_array_equal(obs[1], _reset_obs(22, max_steps=3))
    assert info["final_swarm"]["fitness"][0] == env.swarm_metrics().fitness


def test_disabled_autoreset_and_partial_reset() -> None:
    venv = BatchedSwarmEnv(2, autoreset_mode="disabled", max_steps=2)
    venv.reset(seed=0)
    zero = np.zeros((2, 6, 2))
    venv.step(zero)
    venv.step(zero)
    before = venv.positions.copy()
    obs, r, te, tr, info = venv.step(zero)
    assert not info["live"].any() and not r.any() and not tr.any()
    np.testing.assert_array_equal(venv.positions, before)
    obs, info = venv.reset(seed=3, options={"reset_mask": np.array([False, True])})
    assert list(info["live"].any(axis=1)) == [False, True]
    np.testing.assert_array_equal(obs[1], _reset_obs(4, max_steps=2))


def test_reset_positions_and_seeding() -> None:
    venv = BatchedSwarmEnv(2)
    pos = np.stack([swarm_env.parallel_env().scenario.sample_start(np.random.default_rng(s))
                    for s in (1, 2)])
    venv.reset(seed=0, options={"positions": pos})
    np.testing.assert_array_equal(venv.positions, pos)
    a, _ = BatchedSwarmEnv(3).reset(seed=9)
    np.testing.assert_array_equal(a[2], _reset_obs(11))


def test_an_unseeded_reset_continues_each_envs_seed_sequence() -> None:
    """After ``reset(seed=s)`` an unseeded ``reset()`` starts env b's next episode of its
    sequence s + b + k·B (as an autoreset would), not a fresh seed from the OS: a run stays a
    function of its first seed, as a Gymnasium env's unseeded reset continues its generator."""
    venv = BatchedSwarmEnv(2, autoreset_mode="disabled")
    venv.reset(seed=5)
    obs, info = venv.reset()
    assert info["seed"].tolist() == [7, 8]
    np.testing.assert_array_equal(obs[1], _reset_obs(8))
    _, info = venv.reset(options={"reset_mask": np.array([True, False])})
    assert info["seed"].tolist() == [9, 8]


# --- bad input ------------------------------------------------------------------------------
def test_bad_input_names_the_env_and_robot() -> None:
    venv = BatchedSwarmEnv(3)
    with pytest.raises(RuntimeError, match="before reset"):
        venv.step(np.zeros((3, 6, 2)))
    venv.reset(seed=0)
    for bad in (np.full((3, 6, 2), "1.0"), np.zeros((3, 6, 2), dtype=complex)):
        with pytest.raises(ValueError, match=rf"numeric \(3, 6, 2\) array, got ndarray of "
                                             rf"{bad.dtype}"):
            venv.step(bad)
    with pytest.raises(ValueError, match=r"shape \(3, 6, 2\)"):
        venv.step(np.zeros((3, 6)))
    bad = np.zeros((3, 6, 2))
    bad[2, 4, 1] = np.nan
    with pytest.raises(ValueError, match=r"actions\[2, 4\] \(env 2, robot_4\) must be finite"):
        venv.step(bad)
    bad[2, 4, 1] = np.inf
    with pytest.raises(ValueError, match="env 2, robot_4"):
        venv.step(bad)
    with pytest.raises(ValueError, match="numeric"):
        venv.step([["a"]])
    outside = np.zeros((3, 6, 2))
    outside[1] = swarm_env.parallel_env().scenario.sample_start(np.random.default_rng(0))
    outside[0] = outside[1]
    outside[2] = outside[1]
    outside[1, 3] = (500.0, 0.0)
    with pytest.raises(ValueError, match="env 1: .*robot 3"):
        venv.reset(seed=0, options={"positions": outside})
    with pytest.raises(ValueError, match="3 ints"):
        venv.reset(seed=[1, 2])
    for seed, message in ((1.5, "got 1.5"), ("abc", "got 'abc'"),
                          (2**63 - 1, "below 2..62 - num_envs .* got 9223372036854775807"),
                          (2**64, "got 18446744073709551616"),
                          ([0, 1, 2**62], r"seed\[2\] \(env 2\) must be an integer in \[0, "
                                          r"2..62\), got 4611686018427387904"),
                          ([0, -1, 2], r"seed\[1\] \(env 1\).* got -1")):
        with pytest.raises(ValueError, match=message):
            venv.reset(seed=seed)
    with pytest.raises(ValueError, match=r"seed\[1\] \(env 1\)"):
        venv.reset(seed=[1, -2, 3])
    with pytest.raises(ValueError, match="num_envs"):
        BatchedSwarmEnv(0)
    with pytest.raises(ValueError, match="autoreset_mode"):
        BatchedSwarmEnv(1, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="unknown"):
        venv.reset(options={"position": 1})


def test_dead_robots_actions_are_ignored() -> None:
    """A collided robot's row may hold anything (NaN included)."""
    venv = BatchedSwarmEnv(1, dynamics="ideal")
    venv.reset(seed=0)
    toward = np.zeros((1, 6, 2))
    toward[0, :, 1] = 3.0  # into the top wall
    for _ in range(10):
        _, _, te, _, info = venv.step(toward)
        if not info["live"].all():
            break
    dead = ~info["live"][0]
    assert dead.any()
    assert venv.observations[0, dead].any()  # the step they collided on: their real rows
    a = np.zeros((1, 6, 2))
    a[0, dead] = np.nan
    obs, *_ = venv.step(a)
    assert not obs[0, dead].any()  # then zeros (not scanned), as black death shows them
    assert obs[0, ~dead].any(axis=1).all()


# --- the pieces the batched step adds -------------------------------------------------------
def test_pairwise_sum_is_numpys() -> None:
    rng = np.random.default_rng(3)
    for n in [*range(0, 140), 255, 256, 257, 300, 1025]:
        x = rng.normal(size=n) * 10 ** rng.uniform(-3, 3)
        assert kernels.pairwise_sum(x, 0, n) == x.sum()
        if kernels.pairwise_sum_kernel is not None:
            assert kernels.pairwise_sum_kernel(x, 0, n) == x.sum()


def test_broad_phase_holds_every_touching_pair() -> None:
    """Every (robot, body) pair the exact test finds in contact along a random path is a
    candidate: random swarms on the course, random fast paths of ten segments."""
    env = swarm_env.parallel_env(n_robots=12)
    obstacles = np.ascontiguousarray(env.course.obstacles)
    walls = np.ascontiguousarray(env.course.walls)
    n, m, w, radius = 12, len(obstacles), len(walls), env.config.robot.radius
    rng = np.random.default_rng(0)
    found = 0
    for _ in range(300):
        start = np.column_stack([rng.uniform(env.course.x_min, env.course.x_max, n),
                                 rng.uniform(-env.course.half_height, env.course.half_height,
                                             n)])
        steps = rng.uniform(-0.3, 0.3, (10, n, 2))
        path = np.concatenate([start[None], start + np.cumsum(steps, axis=0)])
        active = rng.random(n) < 0.8
        path[:, ~active] = start[~active]
        pairs = np.empty((n * (n + m + w), 2), dtype=np.intp)
        count = kernels.candidate_pairs(path, active, obstacles, walls, radius,
                                        kernels.BROAD_PHASE_MARGIN, pairs)
        got = {tuple(p) for p in pairs[:count].tolist()}
        every = [(i, k) for i in range(n) if active[i] for k in range(n + m + w)
                 if k != i and not (k < n and active[k] and k < i)]
        taus = [math.inf] * len(every)
        contacts.contact_times(path.tolist(), every, math.nan, math.nan, obstacles.tolist(),
                               walls.tolist(), n, radius, taus)
        touching = {p for p, t in zip(every, taus, strict=True) if t < math.inf}
        found += len(touching)
        assert touching <= got
        if kernels.candidate_pairs_kernel is not None:
            count2 = kernels.candidate_pairs_kernel(path, active, obstacles, walls, radius,
                                                    kernels.BROAD_PHASE_MARGIN, pairs)
            assert {tuple(p) for p in pairs[:count2].tolist()} == got
    assert found > 50  # the test met contacts


def test_compiled_start_sampling_equals_the_numpy_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    from swarm_env import course

    if course._greedy_kernel is None:
        pytest.skip("numba is not installed")
    fast = [sample_start(np.random.default_rng(s), n, (0.0, 0.0), 4.0 + n / 10, 2.0)
            for s in range(40) for n in (1, 6, 9)]
    monkeypatch.setattr(course, "_greedy_kernel", None)
    plain = [sample_start(np.random.default_rng(s), n, (0.0, 0.0), 4.0 + n / 10, 2.0)
             for s in range(40) for n in (1, 6, 9)]
    for a, b in zip(fast, plain, strict=True):
        np.testing.assert_array_equal(a, b)


def test_sector_kernel_equals_the_numpy_pass_far_and_near() -> None:
    """The out-of-range shortcut of the compiled sector scan changes no reading."""
    env = swarm_env.parallel_env(n_robots=20)
    scanner = env.sensors[0].scanner
    rng = np.random.default_rng(2)
    c = env.course
    for _ in range(100):
        p = np.column_stack([rng.uniform(c.x_min, c.x_max, 20),
                             rng.uniform(-c.half_height, c.half_height, 20)])
        a = scanner.sense(p)
        b = scanner._sense_dense(p)
        for x, y in zip((a.distance, a.direction, a.present, a.body),
                        (b.distance, b.direction, b.present, b.body), strict=True):
            np.testing.assert_array_equal(x, y)


# --- batched controllers and the batched evaluation -----------------------------------------
from baselines.cases import ALL_CASES  # noqa: E402


@pytest.mark.parametrize("case", ALL_CASES)
def test_every_policy_batched_equals_unbatched(case: str) -> None:
    """act_envs on (B, N, obs_dim) rows with a partial live mask equals the policy called on
    each env's live rows with that env's stream; then whole episodes: run_case == rollout."""
    from baselines.batched_eval import run_case
    from baselines.evaluate import EvalConfig, make_case
    from swarm_env.policy import rollout

    venv = BatchedSwarmEnv(3, dynamics="physics")
    obs, _ = venv.reset(seed=2)
    live = np.ones((3, 6), dtype=bool)
    live[0, [1, 4]] = False
    live[2] = False
    live[1, 5] = False
    batched = make_policy(case, venv.template)
    batched.reset_envs([2, 3, 4])
    got = batched.act_envs(obs, live)
    for b in range(3):
        single = make_policy(case, venv.template)
        single.reset(2 + b)
        if live[b].any():
            np.testing.assert_array_equal(got[b, live[b]], single(obs[b, live[b]]))
        assert not got[b, ~live[b]].any()
    cfg = EvalConfig(cases=(case,), repeats=2, env={"dynamics": "ideal", "max_steps": 60})
    env, policy = make_case(case, cfg)
    assert run_case(case, [5, 6], cfg) == [rollout(env, policy, s) for s in (5, 6)]


def test_act_envs_names_bad_rows() -> None:
    venv = BatchedSwarmEnv(2)
    obs, info = venv.reset(seed=0)
    policy = make_policy("adapted_rpso_dvc", venv.template)
    with pytest.raises(ValueError, match="reset_envs"):
        policy.act_envs(obs, info["live"])
    policy.reset_envs([0, 1])
    obs[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match=r"env 1, robot_3"):
        policy.act_envs(obs, info["live"])


def test_batched_backend_is_a_drop_in_for_evaluate() -> None:
    from baselines.batched_eval import batched_backend
    from baselines.evaluate import EvalConfig, local_backend, run_episodes

    cfg = EvalConfig(cases=("adapted_rpso_dvc", "adapted_rpso_rho0.5"), repeats=3,
                     env={"max_steps": 40}, workers=1)
    assert run_episodes(cfg, progress=False, backend=batched_backend) == \
        run_episodes(cfg, progress=False, backend=local_backend)


def test_batched_is_evaluates_default_backend() -> None:
    import inspect

    from baselines import evaluate as ev
    from baselines.sweep import run_sweep

    assert ev.DEFAULT_BACKEND == "batched"
    assert ev.build_parser().parse_args(["--out", "x"]).backend == "batched"
    for fn in (ev.evaluate, ev.run_episodes, run_sweep):
        assert inspect.signature(fn).parameters["backend"].default is ev.batched_backend


def test_unbatchable_cases_run_episode_by_episode(capsys: pytest.CaptureFixture[str]) -> None:
    """A force robot model is off the fast path: its episodes run one by one, said once,
    equal to the local backend's; a study's own runner is never batched (and not announced)."""
    from baselines.batched_eval import batched_backend, unbatchable_reason
    from baselines.evaluate import EvalConfig, local_backend, run_episodes

    mecanum = EvalConfig(cases=("adapted_rpso_dvc",), repeats=2, workers=1,
                         env={"robot_model": "mecanum", "max_steps": 30})
    assert "off the batched fast path: robot_model='mecanum'" in \
        unbatchable_reason("adapted_rpso_dvc", mecanum)
    assert unbatchable_reason("adapted_rpso_dvc", EvalConfig(cases=("adapted_rpso_dvc",))) \
        is None

    class Runner:
        def run_episode(self, case: str, seed: int) -> None:  # pragma: no cover - not run
            raise AssertionError

    assert unbatchable_reason("adapted_rpso_dvc", Runner()) == "a study's own episode runner"
    got = run_episodes(mecanum, progress=False, backend=batched_backend)
    err = capsys.readouterr().err
    assert err.count("runs episode by episode (off the batched fast path") == 1
    assert got == run_episodes(mecanum, progress=False, backend=local_backend)


def test_batched_chunks_hold_at_most_max_chunk_episodes(monkeypatch: pytest.MonkeyPatch) -> None:
    """Finished chunks reach the journal while later ones run: a case's seeds split into
    chunks of at most MAX_CHUNK, in seed order, the results those of the whole batch."""
    from baselines import batched_eval
    from baselines.evaluate import EvalConfig, local_backend, run_episodes

    sizes = []
    run_case = batched_eval.run_case

    def recorded(case, seeds, cfg):  # noqa: ANN001, ANN202
        sizes.append(list(seeds))
        return run_case(case, seeds, cfg)

    monkeypatch.setattr(batched_eval, "MAX_CHUNK", 3)
    monkeypatch.setattr(batched_eval, "run_case", recorded)
    cfg = EvalConfig(cases=("adapted_rpso_dvc",), repeats=7, workers=1, env={"max_steps": 25})
    got = run_episodes(cfg, progress=False, backend=batched_eval.batched_backend)
    assert sizes == [[0, 1, 2], [3, 4, 5], [6]]
    assert got == run_episodes(cfg, progress=False, backend=local_backend)


def test_evaluate_backend_batched_gives_the_local_files_and_resumes(tmp_path: Path) -> None:
    """``baselines.evaluate --backend batched``: the local backend's CSVs byte for byte, and a
    journal cut after three episodes resumes through the batched env to the same files."""
    from baselines.evaluate import (
        JOURNAL_NAME,
        EvalConfig,
        Journal,
        evaluate,
        get_backend,
        local_backend,
        run_episodes,
    )

    cfg = EvalConfig(cases=("adapted_rpso_dvc", "original_rpso_rho2"), repeats=4, workers=2,
                     env={"max_steps": 60})
    batched = get_backend("batched")
    evaluate(cfg, tmp_path / "local", progress=False, plots=False, backend=local_backend)
    evaluate(cfg, tmp_path / "batched", progress=False, plots=False, backend=batched)
    cut = tmp_path / "cut"
    cut.mkdir()
    journal = Journal.new(cut / JOURNAL_NAME, cfg)
    run_episodes(cfg, progress=False, journal=journal, backend=batched)
    journal.close()
    lines = (cut / JOURNAL_NAME).read_bytes().splitlines(keepends=True)  # header, session, …
    (cut / JOURNAL_NAME).write_bytes(b"".join(lines[:2 + 3]))
    evaluate(cfg, cut, progress=False, plots=False, resume=True, backend=batched)
    summaries = []
    for out in (tmp_path / "local", tmp_path / "batched", cut):
        for name in ("episodes.csv", "fitness_curves.csv.gz"):
            assert (out / name).read_bytes() == (tmp_path / "local" / name).read_bytes(), \
                (out.name, name)
        summary = json.loads((out / "summary.json").read_text())
        summary.pop("wall_time_s")
        summaries.append(summary)
    assert summaries[0] == summaries[1] == summaries[2]


def test_a_scenario_of_ones_own_ends_its_episodes_by_its_own_done(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A registered scenario runs on the loop fallback; its ``done`` ends the batched episode
    where it ends the single env's (before ``max_steps`` here), and the autoreset follows."""
    from swarm_env.scenario import _REGISTRY, ObstacleCourse, register_scenario

    class Short(ObstacleCourse):
        name = "test_short_episodes"

        def done(self, step: int) -> bool:
            return step >= 3

    register_scenario(Short)
    try:
        with pytest.warns(BatchedFallbackWarning, match="test_short_episodes"):
            venv = BatchedSwarmEnv(2, scenario="test_short_episodes", max_steps=50)
        assert not venv.fast
        obs, info = venv.reset(seed=0)
        zeros = np.zeros((2, venv.n_robots, 2))
        for k in range(1, 4):
            obs, _, terms, truncs, info = venv.step(zeros)
            assert truncs.all() == (k == 3) and not terms.any(), k
        assert info["episode_over"].all()
        obs, _, _, truncs, info = venv.step(zeros)  # next_step: the envs start again
        assert info["reset"].all() and not truncs.any()
        assert (info["seed"] == [2, 3]).all() and (info["step"] == 0).all()
        # the fast path keeps max_steps, and refuses a scenario whose done() differs
        from swarm_env.vector.batched import fallback_reason

        assert fallback_reason(swarm_env.parallel_env(max_steps=7)) is None
        monkeypatch.setattr(ObstacleCourse, "done", Short.done)
        assert "ends its episodes by a done() of its own" in fallback_reason(
            swarm_env.parallel_env())
    finally:
        _REGISTRY.pop("test_short_episodes")
