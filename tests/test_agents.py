"""SB3 comparators: training CLI, evaluation through baselines.evaluate, spaces, bounds, seeding,
observation normalization.

Real (tiny) SB3 runs on 2 robots and short episodes, so the file stays fast.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("supersuit")

from gymnasium import spaces  # noqa: E402

from agents.envs import BlackDeath, make_env, make_vec_env  # noqa: E402
from agents.policy import (  # noqa: E402
    ModelPolicy,
    ObsNormalizer,
    load_config,
    load_model_case,
    vecnormalize_file,
)
from agents.train import resolve_hyperparameters, train  # noqa: E402
from swarm_env.config import SwarmConfig  # noqa: E402
from swarm_env.policy import act  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SMALL_ENV = {"n_robots": 2, "max_steps": 50}
TINY_PPO = {"n_steps": 16, "batch_size": 32, "n_epochs": 1, "net_arch": [16, 16]}


def _run(args: list[str], timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A PPO model trained for ~2,000 steps by the CLI (2 robots, 50-step episodes).

    Normalization is the CLI's default (observations, and rewards for PPO).
    """
    out = tmp_path_factory.mktemp("ppo")
    _run(["-m", "agents.train", "--algo", "ppo", "--timesteps", "2000", "--seed", "0",
          "--n-envs", "2", "--n-robots", "2", "--max-steps", "50", "--n-steps", "64",
          "--batch-size", "64", "--n-epochs", "2", "--checkpoint-every", "1000",
          "--no-progress-bar", "--verbose", "0", "--out", str(out)])
    return out


def test_cli_trains_saves_and_evaluates_next_to_a_baseline(trained: Path, tmp_path: Path):
    assert (trained / "model.zip").is_file()
    cfg = json.loads((trained / "config.json").read_text())
    assert cfg["algo"] == "ppo" and cfg["status"] == "done" and cfg["seed"] == 0
    assert cfg["n_envs"] == 2 and cfg["n_slots"] == 4 and cfg["timesteps_done"] >= 2000
    assert cfg["env"] == SwarmConfig().with_overrides(**SMALL_ENV).to_dict()
    assert cfg["wrapper"]["mode"] == "pso" and cfg["wrapper"]["tuning"]["U"] == pytest.approx(2.7)
    assert cfg["hyperparameters"]["n_steps"] == 64 and cfg["wall_time_s"] > 0
    assert cfg["versions"]["stable_baselines3"]
    assert cfg["normalize"] is True and cfg["normalize_reward"] is True
    assert cfg["vecnormalize"] == "vecnormalize.pkl" and (trained / "vecnormalize.pkl").is_file()
    checkpoints = sorted(p.name for p in (trained / "checkpoints").iterdir())
    assert checkpoints == ["config.json", "ppo_1000_steps.zip", "ppo_2000_steps.zip",
                           "ppo_vecnormalize_1000_steps.pkl", "ppo_vecnormalize_2000_steps.pkl"]

    out = tmp_path / "eval"
    _run(["-m", "baselines.evaluate", "--out", str(out), "--repeats", "2", "--max-steps", "30",
          "--n-robots", "2", "--workers", "1", "--cases", "adapted_rpso_dvc", "--model",
          str(trained / "model.zip"), "--quiet", "--no-plots"])
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["cases"]) == ["adapted_rpso_dvc", "ppo"]
    assert summary["seeds"] == [0, 1]
    rows = (out / "episodes.csv").read_text().splitlines()[1:]
    seeds = {case: [r.split(",")[1] for r in rows if r.startswith(case + ",")]
             for case in summary["cases"]}
    assert seeds["ppo"] == seeds["adapted_rpso_dvc"] == ["0", "1"]
    assert len(summary["cases"]["ppo"]["fitness_curve_median"]) == 31


@pytest.mark.parametrize("wrapper", ["pso", "clip", "none"])
def test_sb3_spaces_are_the_wrappers(wrapper: str):
    from stable_baselines3 import PPO

    config = SwarmConfig().with_overrides(**SMALL_ENV)
    env = make_env(config, wrapper)
    vec = make_vec_env(lambda: make_env(config, wrapper), n_envs=2)
    model = PPO("MlpPolicy", vec, n_steps=16, batch_size=32, device="cpu")
    agent = env.possible_agents[0]
    assert vec.num_envs == 4
    assert model.observation_space == env.observation_space(agent) == spaces.Box(
        -np.inf, np.inf, (37,), np.float32)
    assert model.action_space == env.action_space(agent)
    u_j = {"pso": 1.0, "clip": env.tuning.U_j if wrapper == "clip" else 0, "none": 3.0}[wrapper]
    assert model.action_space.shape == (2,)
    np.testing.assert_allclose(model.action_space.high, u_j, rtol=1e-6)
    np.testing.assert_allclose(model.action_space.low, -u_j, rtol=1e-6)
    assert np.all(model.action_space.high <= u_j)  # float32 bound never exceeds U_j
    vec.close()


def test_trained_policy_obeys_the_velocity_bounds(trained: Path):
    env, policy = load_model_case(trained / "model.zip", {"max_steps": 40}, "auto")
    assert isinstance(policy, ModelPolicy) and policy.name == "ppo"
    assert env.unwrapped.max_steps == 40 and env.unwrapped.n_robots == 2  # saved config kept
    t = env.tuning
    u_j, c_hat, omega = t.U_j, t.c_hat, t.omega
    tol = 1e-9
    for seed in (0, 1):
        obs, infos = env.reset(seed=seed)
        policy.reset(seed)
        previous = {a: np.zeros(2) for a in env.agents}
        steps = 0
        while env.agents:
            agents = list(env.agents)
            actions = act(policy, obs, agents)
            obs, _, _, _, infos = env.step(actions)
            for a in agents:
                u = np.asarray(infos[a]["velocity_bounds"]["command"])
                assert np.all(np.abs(actions[a]) <= 1.0)  # normalized actions
                assert np.all(np.abs(u) <= u_j + tol)  # Theorem 1, eq. 25
                du = np.abs(u - previous[a])
                assert np.all(du <= 2 * c_hat + tol)  # Theorem 2: |A-_j| dt = 2 c_hat
                if steps == 0:
                    assert np.all(du <= c_hat + tol)  # from rest: A+_j dt = c_hat
                np.testing.assert_allclose(u, np.clip(omega * previous[a] + c_hat * actions[a],
                                                      -u_j, u_j), atol=1e-12)
                previous[a] = u
            steps += 1
        assert steps >= 1


def _vec_normalize(path: Path, venv):
    from stable_baselines3.common.vec_env import VecNormalize

    vec_normalize = VecNormalize.load(str(path), venv)
    vec_normalize.training = False
    return vec_normalize


def test_policy_normalizes_its_input_as_vec_normalize_does(trained: Path):
    config = SwarmConfig().with_overrides(**SMALL_ENV)
    venv = make_vec_env(lambda: make_env(config), n_envs=1)
    reference = _vec_normalize(trained / "vecnormalize.pkl", venv)
    env, policy = load_model_case(trained, {}, "auto")
    assert isinstance(policy.normalizer, ObsNormalizer)
    np.testing.assert_array_equal(policy.normalizer.mean, reference.obs_rms.mean)
    assert policy.normalizer.clip_obs == reference.clip_obs == 10.0
    assert policy.normalizer.epsilon == reference.epsilon
    assert np.any(reference.obs_rms.var != 1.0) and reference.obs_rms.count > 2000  # trained
    rows = []
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        for _ in range(5):
            rows.extend(obs[a] for a in env.agents)
            obs, *_ = env.step({a: np.full(2, 0.5) for a in env.agents})
    rows.append(np.zeros(37, np.float32))  # a dead slot's observation
    rows.append(np.full(37, 1e4, np.float32))  # clipped at +clip_obs
    batch = np.stack(rows).astype(np.float32)
    expected = reference.normalize_obs(batch)
    got = policy.model_input(batch)
    assert got.dtype == expected.dtype == np.float32
    np.testing.assert_array_equal(got, expected)
    assert np.all(got[-1] == 10.0)
    predicted, _ = policy.model.predict(expected, deterministic=True)
    # the fast actor: predict up to float32 rounding (tests/test_policy_fast.py)
    np.testing.assert_allclose(policy(batch), predicted.astype(np.float64), rtol=1e-5,
                               atol=2e-6)
    # a checkpoint gets its own (earlier) statistics, not the final ones
    checkpoint = trained / "checkpoints" / "ppo_1000_steps.zip"
    assert vecnormalize_file(checkpoint).name == "ppo_vecnormalize_1000_steps.pkl"
    _, early = load_model_case(checkpoint, {}, "auto")
    early_ref = _vec_normalize(vecnormalize_file(checkpoint), venv)
    np.testing.assert_array_equal(early.model_input(batch), early_ref.normalize_obs(batch))
    assert not np.array_equal(early.normalizer.mean, policy.normalizer.mean)
    venv.close()


def test_models_without_statistics_take_raw_observations(trained: Path, tmp_path: Path):
    old = tmp_path / "old"  # a model from before normalization: no file, no config entry
    old.mkdir()
    shutil.copy(trained / "model.zip", old / "model.zip")
    cfg = json.loads((trained / "config.json").read_text())
    for key in ("normalize", "normalize_reward", "clip_obs", "vecnormalize"):
        cfg.pop(key)
    (old / "config.json").write_text(json.dumps(cfg))
    env, policy = load_model_case(old / "model.zip", {}, "auto")
    assert policy.normalizer is None
    obs, _ = env.reset(seed=0)
    batch = np.stack([obs[a] for a in env.agents])
    np.testing.assert_array_equal(policy.model_input(batch), batch)
    assert policy(batch).shape == (2, 2)
    cfg["normalize"] = True  # recorded as normalized, statistics lost: an error, not raw obs
    (old / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(FileNotFoundError, match="normalization"):
        load_model_case(old / "model.zip", {}, "auto")

    raw = train("ppo", 64, 0, 1, "pso", tmp_path / "raw", dict(SMALL_ENV), normalize=False,
                hyperparameters=TINY_PPO, progress_bar=False, verbose=0)
    assert raw.config["normalize"] is False and raw.config["normalize_reward"] is False
    assert raw.config["vecnormalize"] is None and vecnormalize_file(raw.model_path) is None
    assert load_model_case(raw.model_path, {}, "auto")[1].normalizer is None


def _first_update(tmp_path: Path, seed: int, name: str) -> tuple[dict, list]:
    result = train("ppo", 64, seed, 2, "pso", tmp_path / name, dict(SMALL_ENV),
                   hyperparameters=TINY_PPO, progress_bar=False, verbose=0)
    buf = result.model.rollout_buffer
    data = {"obs": buf.observations.copy(), "actions": buf.actions.copy(),
            "rewards": buf.rewards.copy()}
    params = [p.detach().clone().numpy() for p in result.model.policy.parameters()]
    return data, params


def test_one_seed_gives_the_same_run_and_another_seed_differs(tmp_path: Path):
    a, pa = _first_update(tmp_path, 3, "a")
    b, pb = _first_update(tmp_path, 3, "b")
    c, pc = _first_update(tmp_path, 4, "c")
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    for x, y in zip(pa, pb, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a["obs"][0], c["obs"][0])  # other start positions
    assert not np.array_equal(a["actions"], c["actions"])
    assert any(not np.array_equal(x, y) for x, y in zip(pa, pc, strict=True))
    # copy i of the vec env starts from env seed + i: the two copies start differently
    assert not np.array_equal(a["obs"][0, 0], a["obs"][0, 2])
    assert np.all(np.abs(a["obs"]) <= 10.0)  # the learner sees normalized, clipped observations


def test_vec_env_seed_applies_at_reset_per_copy():
    config = SwarmConfig().with_overrides(**SMALL_ENV)
    vec = make_vec_env(lambda: make_env(config), n_envs=2)
    vec.seed(5)
    first = vec.reset()
    env = make_env(config)
    for copy in (0, 1):
        obs, _ = env.reset(seed=5 + copy)
        expected = np.stack([obs[a] for a in env.possible_agents])
        np.testing.assert_array_equal(first[2 * copy: 2 * copy + 2], expected)
    assert not np.array_equal(vec.reset(), first)  # unseeded: the generators continue
    vec.close()


def test_vec_env_time_limit_is_a_truncation_sb3_bootstraps():
    config = SwarmConfig().with_overrides(n_robots=2, max_steps=3, dynamics="ideal")
    vec = make_vec_env(lambda: make_env(config), n_envs=2)
    vec.seed(0)
    vec.reset()
    for step in range(3):
        obs, _, dones, infos = vec.step(np.zeros((4, 2), dtype=np.float32))
        assert dones.tolist() == [step == 2] * 4
    for slot, info in enumerate(infos):  # what SB3 needs to bootstrap the value at the time limit
        assert info["TimeLimit.truncated"] is True and info["terminal_observation"].shape == (37,)
        assert ("episode" in info) == (slot % 2 == 0)  # one per swarm episode, on its 1st slot
    assert [infos[s]["episode"]["l"] for s in (0, 2)] == [3, 3]
    assert not np.array_equal(obs, np.stack([i["terminal_observation"] for i in infos]))
    vec.close()


def test_black_death_zero_slot_ignored_action_and_episode_end():
    config = SwarmConfig().with_overrides(n_robots=3, max_steps=4, dynamics="ideal")
    env = BlackDeath(make_env(config, "none"))
    start = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.8]])
    env.reset(seed=0, options={"positions": start})
    # robots 0 and 1 drive into each other and are disabled on the first step
    obs, rew, terms, truncs, infos = env.step(
        {"robot_0": np.array([3.0, 0.0]), "robot_1": np.array([-3.0, 0.0]),
         "robot_2": np.zeros(2)})
    assert infos["robot_0"]["collided"] and infos["robot_1"]["collided"]
    assert rew["robot_0"] < 0 and np.any(obs["robot_0"] != 0)  # real obs, penalty
    assert env.unwrapped.agents == ["robot_2"] and env.agents == env.possible_agents
    assert not any(terms.values()) and not any(truncs.values())
    for step in range(3):  # NaN actions of dead slots never reach the env
        nan = np.full(2, np.nan)
        obs, rew, terms, truncs, infos = env.step(
            {"robot_0": nan, "robot_1": nan, "robot_2": np.zeros(2)})
        last = step == 2
        for dead in ("robot_0", "robot_1"):  # at the end only the swarm's final metrics
            assert np.all(obs[dead] == 0) and rew[dead] == 0.0
            assert set(infos[dead]) == ({"final_swarm"} if last else set())
        assert terms == {"robot_0": last, "robot_1": last, "robot_2": False}
        assert truncs == {"robot_0": False, "robot_1": False, "robot_2": last}
    assert infos["robot_2"]["TimeLimit.truncated"] is True
    assert env.agents == []
    assert all(infos[a]["final_swarm"]["n_collided"] == 2 for a in env.possible_agents)


def test_sac_trains_briefly_and_loads_as_a_case(tmp_path: Path):
    result = train(
        "sac", 200, 0, 1, "pso", tmp_path / "sac", dict(SMALL_ENV),
        hyperparameters={"learning_starts": 50, "batch_size": 32, "buffer_size": 1000,
                         "net_arch": [16, 16]},
        progress_bar=False, verbose=0,
    )
    assert result.model_path.is_file() and result.config["timesteps_done"] >= 200
    assert load_config(tmp_path / "sac")["algo"] == "sac"
    assert result.config["normalize"] is True and result.config["normalize_reward"] is False
    env, policy = load_model_case(result.model_path, {"max_steps": 5}, "auto")
    assert policy.name == "sac" and policy.normalizer is not None
    obs, _ = env.reset(seed=0)
    commands = policy(np.stack([obs[a] for a in env.agents]))
    assert commands.shape == (2, 2) and np.all(np.abs(commands) <= 1.0)


@pytest.mark.parametrize("algo, overrides, message", [
    ("ppo", {"n_steps": 0}, "n_steps must be an integer in [1, inf), got 0"),
    ("ppo", {"batch_size": 2.5}, "batch_size must be an integer in [1, inf), got 2.5"),
    ("ppo", {"n_epochs": 0}, "n_epochs must be an integer"),
    ("ppo", {"gamma": float("nan")}, "gamma must be a number in (0, 1], got nan"),
    ("ppo", {"gamma": 2.0}, "gamma must be a number in (0, 1], got 2.0"),
    ("ppo", {"gae_lambda": 1.5}, "gae_lambda must be a number in [0, 1]"),
    ("ppo", {"ent_coef": -0.1}, "ent_coef must be a number in [0, inf)"),
    ("ppo", {"learning_rate": 0.0}, "learning_rate must be a number in (0, inf)"),
    ("ppo", {"net_arch": [0]}, "net_arch must be one or more layer widths >= 1, got [0]"),
    ("ppo", {"net_arch": []}, "net_arch must be one or more layer widths"),
    ("sac", {"learning_starts": -1}, "learning_starts must be an integer in [0, inf)"),
    ("td3", {"buffer_size": 0}, "buffer_size must be an integer"),
])
def test_a_hyperparameter_out_of_range_is_named(algo, overrides, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        resolve_hyperparameters(algo, overrides)


def test_rllib_hyperparameters_are_checked_the_same_way():
    from agents.rllib import resolve_hyperparameters as rllib_hyperparameters

    rllib_hyperparameters()  # the defaults pass
    for overrides, message in (({"gamma": float("nan")}, "gamma must be a number in (0, 1]"),
                               ({"train_batch_size": 0}, "train_batch_size must be an integer"),
                               ({"clip_range": -1.0}, "clip_range must be a number in (0, inf)")):
        with pytest.raises(ValueError, match=re.escape(message)):
            rllib_hyperparameters(overrides)


@pytest.mark.parametrize("option, message", [
    (["--threads", "0"], "error: threads must be an integer >= 1, got 0"),
    (["--seed", "-1"], "error: seed must be an integer >= 0, got -1"),
    (["--gamma", "nan"], "error: hyperparameter gamma must be a number in (0, 1], got nan"),
    (["--shield-margin", "0.01"], "error: --shield-margin 0.01 needs --shield"),
    (["--env-runners", "8", "--num-cpus", "99"], "error: options ['--env-runners', "
                                                 "'--num-cpus'] apply to --backend rllib only"),
])
def test_the_command_line_names_a_bad_training_option(tmp_path, option, message):
    proc = subprocess.run([sys.executable, "-m", "agents.train", "--timesteps", "100", "--out",
                           str(tmp_path / "run"), *option], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "run").exists()


def test_wrapper_mismatch_and_bad_hyperparameters_fail_clearly(trained: Path):
    with pytest.raises(ValueError, match="wrapper"):
        load_model_case(trained / "model.zip", {}, "clip")
    with pytest.raises(ValueError, match="observations"):
        load_model_case(trained, {"n_sectors": 4}, "auto")
    with pytest.raises(ValueError, match="does not apply"):
        resolve_hyperparameters("ppo", {"buffer_size": 10})
    proc = subprocess.run(
        [sys.executable, "-m", "agents.train", "--algo", "ppo", "--buffer-size", "10", "--out",
         "unused"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "do not apply" in proc.stderr
