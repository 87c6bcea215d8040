"""The batched env's compiled step for every scenario option of the kinematic models (issue
15): sensing noise, limited and delayed communication, the moving source and the goal, the
robot-range field — each env b with seed s + b the single env's episode for seed s, bit for
bit, in both modes, through long episodes with collisions, automatic resets, and on the NumPy
path (``SWARM_ENV_NO_NUMBA=1``)."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

import swarm_env
from baselines.cases import make_policy
from swarm_env.sensors import SectorRangeSensor
from swarm_env.vector import BatchedFallbackWarning, BatchedSwarmEnv
from tests.test_seams import Beacon
from tests.test_vector import _check_identity, _fingerprint, _plain_fingerprints

ROOT = Path(__file__).resolve().parents[1]
NOISE = {"position_noise": 0.05, "cost_noise": 0.2, "range_noise": 0.1,
         "sector_dropout": 0.2}
# the decaying memory refuses cost noise (it would age readings below 0 the wrong way)
NOISE_BUT_COST = {k: v for k, v in NOISE.items() if k != "cost_noise"}

OPTIONS = [
    {"position_noise": 0.05},
    {"cost_noise": 0.2, "dynamics": "physics"},
    {"range_noise": 0.1},
    {"sector_dropout": 0.2, "dynamics": "physics"},
    {**NOISE, "robot_ranges": True, "dynamics": "physics"},
    {"robot_ranges": True},
    {"robot_ranges": True, "range_noise": 0.3, "n_sectors": 8, "sensor_range": 2.0},
    {"comm_range": 5.0},
    {"comm_range": 0.0, "dynamics": "physics"},
    {"comm_delay": 3, "dynamics": "physics"},
    {"comm_range": 4.0, "comm_delay": 2, "memory": "decay", "memory_decay": 0.02},
    {"scenario": "goal", "dynamics": "physics"},
    {"scenario": "goal", "source": (12.0, 1.0), "comm_range": 3.0},
    {"scenario": "moving_source", "source_motion": "linear", "source_speed": 0.1,
     "arrival_radius": 57.0},
    {"scenario": "moving_source", "source_motion": "circle", "source_speed": 0.08,
     "source_radius": 3.0, "dynamics": "physics"},
    {"scenario": "moving_source", "source_motion": "waypoints", "source_speed": 0.1,
     "source_radius": 8.0},
    {"scenario": "moving_source", "source_motion": "waypoints", "source_speed": 0.05,
     "memory": "decay", "memory_decay": 0.01, "comm_delay": 1, **NOISE_BUT_COST,
     "dynamics": "physics"},
    {"scenario": "forest", **NOISE, "comm_range": 6.0},
    {"n_robots": 11, **NOISE, "comm_range": 5.0, "comm_delay": 1, "robot_ranges": True},
]


def _id(kw: dict) -> str:
    return ",".join(f"{k}={v}" for k, v in kw.items())


@pytest.mark.parametrize("kw", OPTIONS, ids=_id)
def test_option_on_the_fast_path_equals_the_single_env(kw: dict) -> None:
    """A scripted controller through 120 steps (robots collide), three envs."""
    venv = BatchedSwarmEnv(3, **kw)
    assert venv.fast, venv.fallback_reason
    _check_identity({**kw, "max_steps": 120}, 3, 21, steps=120, policy_case="adapted_rpso_dvc")


def test_a_given_sector_sensor_is_on_the_fast_path() -> None:
    """``sensors=[SectorRangeSensor(...)]`` of its own range, sectors, noise and robot field
    (the config's ``n_sectors`` and ``sensor_range`` told too: the controllers read them)."""
    kw = {"sensors": [SectorRangeSensor(2.5, 5, range_noise=0.1, sector_dropout=0.1,
                                        robot_ranges=True)], "position_noise": 0.02,
          "n_sectors": 5, "sensor_range": 2.5}
    venv = BatchedSwarmEnv(2, **kw)
    assert venv.fast, venv.fallback_reason
    assert venv.obs_dim == swarm_env.parallel_env(**kw).obs_dim == 13 + 5 * 5
    _check_identity({**kw, "max_steps": 80}, 2, 8, steps=80, policy_case="adapted_rpso_dvc")


@pytest.mark.parametrize("kw", [
    {**NOISE, "robot_ranges": True, "comm_range": 5.0, "comm_delay": 2},
    {"scenario": "moving_source", "source_motion": "waypoints", "source_speed": 0.1},
    {"scenario": "goal", "source": (10.0, 0.0), **NOISE},
], ids=_id)
@pytest.mark.parametrize("dynamics", ["ideal", "physics"])
def test_random_actions_with_options_equal_the_single_env(kw: dict, dynamics: str) -> None:
    """Fast random commands (most robots collide within a few steps), B = 1 and 4."""
    for num_envs, seed in ((1, 0), (4, 9)):
        _check_identity({**kw, "dynamics": dynamics, "max_steps": 40}, num_envs, seed,
                        steps=40)


def test_source_metrics_arrive_as_the_single_env_says() -> None:
    """The goal near the start: the arrival time is reached and equals the single env's."""
    kw = {"scenario": "goal", "source": (9.0, 0.0), "max_steps": 60}
    _check_identity(kw, 2, 4, steps=60, policy_case="adapted_rpso_dvc")
    venv = BatchedSwarmEnv(2, autoreset_mode="disabled", **kw)
    policy = make_policy("adapted_rpso_dvc", venv.template)
    policy.reset_envs([4, 5])
    obs, info = venv.reset(seed=4)
    single = swarm_env.parallel_env(**kw)
    single.reset(seed=4)
    assert list(venv.swarm_metrics()) == list(single.swarm_metrics().to_dict())
    for _ in range(60):
        obs, *_, info = venv.step(policy.act_envs(obs, info["live"]))
    assert np.isfinite(info["swarm"]["arrival_time"]).all()  # both arrived


def test_a_long_episode_outruns_the_first_source_table() -> None:
    """The shared path is tabulated 1,024 steps at first: 1,100 steps of a linear drift (the
    DVC swarms of these seeds lose nobody, so both envs run to the end)."""
    kw = {"scenario": "moving_source", "source_motion": "linear", "source_speed": 0.1,
          "max_steps": 1100}
    _check_identity(kw, 2, 1, steps=1100, policy_case="adapted_rpso_dvc")
    venv = BatchedSwarmEnv(1, **kw)
    assert len(venv._backend._source_table) == 1024


def _episodes_of(kw: dict, seed: int, num_envs: int, steps: int,
                 mode: str) -> list[list[list[np.ndarray]]]:
    """Per env, the episodes the batched env runs with automatic resets: per episode the
    observation rows of the live robots after every step (the first: the reset's)."""
    venv = BatchedSwarmEnv(num_envs, autoreset_mode=mode, **kw)
    rng = np.random.default_rng(seed)
    obs, info = venv.reset(seed=seed)
    runs: list[list[list[np.ndarray]]] = [[[obs[b].copy()]] for b in range(num_envs)]
    for _ in range(steps):
        acted_before = info["live"].copy()
        a = rng.uniform(-1.0, 3.0, (num_envs, venv.n_robots, 2))
        obs, _, _, _, info = venv.step(a)
        for b in range(num_envs):
            if mode == "next_step" and info["reset"][b]:
                runs[b].append([obs[b].copy()])
            elif mode == "same_step" and info.get("_final", np.zeros(num_envs, bool))[b]:
                runs[b][-1].append(np.where(acted_before[b][:, None],
                                            info["final_obs"][b], 0.0))
                runs[b].append([obs[b].copy()])
            else:
                runs[b][-1].append(np.where(acted_before[b][:, None], obs[b], 0.0))
    return runs


def _single_run(kw: dict, seed: int, steps: int, actions: np.ndarray) -> list[np.ndarray]:
    env = swarm_env.parallel_env(**kw)
    obs, _ = env.reset(seed=seed)
    out = [env.observation_array()]
    for k in range(steps):
        if not env.agents:
            break
        live = np.zeros(env.n_robots, dtype=bool)
        live[[env.agent_name_mapping[a] for a in env.agents]] = True
        obs, *_ = env.step({a: actions[k, env.agent_name_mapping[a]] for a in env.agents})
        out.append(np.where(live[:, None], env.observation_array(), 0.0))
    return out


@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_automatic_resets_restart_every_option_from_its_seed(mode: str) -> None:
    """Episode k of env b is the single env's episode for seed s + b + k·B: the noise
    streams, the communication history and the waypoints start again with it."""
    kw = {"scenario": "moving_source", "source_motion": "waypoints", "source_speed": 0.2,
          "comm_range": 5.0, "comm_delay": 2, "robot_ranges": True, **NOISE,
          "max_steps": 7, "dynamics": "physics"}
    num_envs, seed, steps = 3, 30, 25
    runs = _episodes_of(kw, seed, num_envs, steps, mode)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 3.0, (steps, num_envs, 6, 2))
    for b in range(num_envs):
        k0 = 0  # the batched step index at which episode e of env b began
        assert len(runs[b]) >= 3
        for e, episode in enumerate(runs[b][:-1]):
            gap = 1 if (mode == "next_step" and e > 0) else 0  # the reset step acts not
            start = k0 + gap
            ref = _single_run(kw, seed + b + e * num_envs, len(episode) - 1,
                              actions[start:, b])
            assert len(ref) == len(episode), (b, e)
            for got, want in zip(episode, ref, strict=True):
                np.testing.assert_array_equal(got, want.astype(np.float32))
            k0 = start + len(episode) - 1


FINGERPRINTED = [
    {**NOISE, "robot_ranges": True, "comm_range": 5.0, "comm_delay": 2, "max_steps": 30,
     "dynamics": "ideal"},
    {"scenario": "moving_source", "source_motion": "waypoints", "source_speed": 0.1,
     "memory": "decay", "memory_decay": 0.01, "comm_range": 4.0, "comm_delay": 2,
     "dynamics": "physics"},
    {"scenario": "goal", "source": (8.0, 0.0), "range_noise": 0.1, "dynamics": "physics"},
]


def test_numpy_path_gives_the_compiled_numbers_with_options() -> None:
    """SWARM_ENV_NO_NUMBA=1 (a subprocess): the NumPy path, the same fingerprints, automatic
    resets included (the first configuration's episodes are 30 steps; in the goal's, every
    env arrives within 40 steps)."""
    args = [(json.dumps(kw), 3, 2, 50) for kw in FINGERPRINTED]
    assert _plain_fingerprints(args, timeout=900) == [_fingerprint(*a) for a in args]


def test_loop_runs_the_single_envs_on_request() -> None:
    """``loop=True``: the fallback without a warning, the compiled step's numbers."""
    kw = json.loads(json.dumps(FINGERPRINTED[0]))
    with warnings.catch_warnings():
        warnings.simplefilter("error", BatchedFallbackWarning)
        looped = BatchedSwarmEnv(2, loop=True, **kw)
    assert not looped.fast and looped.fallback_reason is None
    a = BatchedSwarmEnv(2, **kw)
    for venv in (a, looped):
        venv.reset(seed=3)
    rng = np.random.default_rng(1)
    for _ in range(30):  # commands up to 4.2 m/s: saturated (once, as the single env does)
        act = rng.uniform(-1.0, 3.0, (2, 6, 2))
        out_a, out_l = a.step(act), looped.step(act)
        np.testing.assert_array_equal(a.positions, looped.positions)
        for x, y in zip(out_a[:4], out_l[:4], strict=True):
            np.testing.assert_array_equal(x, y)
        for key, value in out_a[4]["swarm"].items():
            np.testing.assert_array_equal(value, out_l[4]["swarm"][key])
    with pytest.raises(ValueError, match="loop must be True or False"):
        BatchedSwarmEnv(1, loop="yes")


@pytest.mark.parametrize(("kw", "reason"), [
    ({"robot_model": "mecanum"}, "robot_model='mecanum'"),
    ({"robot_model": "diff_drive"}, "robot_model='diff_drive'"),
    ({"sensors": [SectorRangeSensor(), Beacon()]}, "one SectorRangeSensor"),
], ids=["mecanum", "diff_drive", "extra_sensor"])
def test_what_stays_on_the_loop_says_why(kw: dict, reason: str) -> None:
    with pytest.warns(BatchedFallbackWarning, match="loop"):
        venv = BatchedSwarmEnv(2, **kw)
    assert not venv.fast and reason in venv.fallback_reason
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BatchedFallbackWarning)
        _check_identity({**kw, "max_steps": 25}, 2, 5, steps=25)


@pytest.mark.parametrize("case", ["adapted_rpso_dvc", "original_rpso_rho2"])
def test_batched_evaluation_with_options_equals_rollout(case: str) -> None:
    """``baselines.batched_eval.run_case`` on an option set, on the compiled step:
    ``rollout``'s results."""
    from baselines.batched_eval import run_case
    from baselines.evaluate import EvalConfig, make_case
    from swarm_env.policy import rollout

    cfg = EvalConfig(cases=(case,), repeats=2, env={
        "scenario": "moving_source", "source_motion": "waypoints", "source_speed": 0.1,
        **NOISE, "comm_range": 5.0, "max_steps": 60})
    env, policy = make_case(case, cfg)
    with warnings.catch_warnings():
        warnings.simplefilter("error", BatchedFallbackWarning)  # on the compiled step
        batched = run_case(case, [5, 6], cfg)
    assert batched == [rollout(env, policy, s) for s in (5, 6)]


def test_an_aged_cost_stops_at_its_cap_in_every_path() -> None:
    """memory_decay=30 ages a disabled robot's best by e^30 per step: within 3 steps it
    reaches AGED_COST_CAP and stays there (it reached inf in the float32 observation within 3
    steps and in float64 within 24), the same in the single env, the batched env and its
    NumPy path."""
    from swarm_env.memory import AGED_COST_CAP

    kw = {"memory": "decay", "memory_decay": 30.0, "comm_range": 4.0, "comm_delay": 2,
          "dynamics": "ideal", "max_steps": 60}
    _check_identity(kw, 2, 5, steps=60)
    env = swarm_env.parallel_env(**kw)
    env.reset(seed=5)
    rng = np.random.default_rng(5)
    capped = 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow on the way
        while env.agents:
            env.step({a: rng.uniform(-3.0, 3.0, 2) for a in env.agents})
            state = env.state()
            assert np.isfinite(state).all()
            capped += int(np.count_nonzero(env.memory.personal_best_cost == AGED_COST_CAP))
    assert capped > 0
    args = [(json.dumps(kw), 2, 5, 60)]
    assert _plain_fingerprints(args, timeout=600) == [_fingerprint(*a) for a in args]


def test_a_capped_cost_aged_again_warns_of_no_overflow() -> None:
    """At decay·dt near its limit (700) a capped cost times e^(λΔt) is inf before the cap
    takes it back: the NumPy paths say nothing of it (as the kernels)."""
    from swarm_env.config import MemoryConfig
    from swarm_env.memory import AGED_COST_CAP, SwarmMemory

    memory = SwarmMemory(3, config=MemoryConfig(mode="decay", decay=690.0), dt=1.0)
    p, c = np.zeros((3, 2)), np.ones(3)
    memory.reset(p, c)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for _ in range(3):
            memory.update(p, c, np.array([True, False, True]))
    assert memory.personal_best_cost.tolist() == [1.0, AGED_COST_CAP, 1.0]
    kw = {"memory": "decay", "memory_decay": 690.0, "comm_delay": 0, "dynamics": "ideal",
          "max_steps": 12}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _check_identity(kw, 2, 5, steps=12)
