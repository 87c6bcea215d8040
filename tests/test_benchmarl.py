"""The BenchMARL task (agents.integrations.benchmarl_task): tiny real MAPPO and IPPO runs on
the swarm with every output in tmp_path, the task's specs and seeding, bad keywords."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("benchmarl")

from benchmarl.algorithms import IppoConfig, MappoConfig  # noqa: E402
from benchmarl.experiment import Experiment, ExperimentConfig  # noqa: E402
from benchmarl.models.mlp import MlpConfig  # noqa: E402

from agents.integrations import benchmarl_task  # noqa: E402
from agents.integrations.swarm_task import SwarmTaskClass  # noqa: E402
from swarm_env.config import ConfigError  # noqa: E402

SMALL = {"n_robots": 3, "max_steps": 20, "dynamics": "ideal"}
FRAMES_PER_BATCH = 60


def _config(save_folder: Path) -> ExperimentConfig:
    """Two iterations of 60 frames (2 envs x 30 steps), one evaluation episode after each,
    CSV logs only, no checkpoints, everything under ``save_folder``."""
    config = ExperimentConfig.get_from_yaml()
    config.save_folder = str(save_folder)
    config.loggers = ["csv"]
    config.max_n_frames = 2 * FRAMES_PER_BATCH
    config.on_policy_collected_frames_per_batch = FRAMES_PER_BATCH
    config.on_policy_n_envs_per_worker = 2
    config.on_policy_n_minibatch_iters = 1
    config.on_policy_minibatch_size = 30
    config.evaluation_interval = FRAMES_PER_BATCH
    config.evaluation_episodes = 1
    config.render = False
    config.checkpoint_interval = 0
    config.checkpoint_at_end = False
    return config


@pytest.mark.parametrize("algorithm", [MappoConfig, IppoConfig], ids=["mappo", "ippo"])
def test_tiny_run(algorithm: type, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out, cwd = tmp_path / "out", tmp_path / "cwd"
    out.mkdir()
    cwd.mkdir()
    monkeypatch.chdir(cwd)  # anything written to the working directory would show here
    model = MlpConfig.get_from_yaml()
    model.num_cells = [16, 16]
    experiment = Experiment(task=benchmarl_task(**SMALL),
                            algorithm_config=algorithm.get_from_yaml(), model_config=model,
                            seed=0, config=_config(out))
    before = [p.detach().clone() for p in experiment.policy.parameters()]
    experiment.run()
    assert experiment.total_frames == 2 * FRAMES_PER_BATCH
    assert experiment.n_iters_performed == 2
    after = list(experiment.policy.parameters())
    assert any(not torch.equal(b, a.detach()) for b, a in zip(before, after, strict=True))
    assert list(cwd.iterdir()) == []
    (folder,) = out.iterdir()
    scalars = {p.stem for p in folder.rglob("*.csv")}
    assert {"eval_reward_episode_reward_mean", "collection_agents_info_collided",
            "swarm_final_fitness"} <= scalars
    rows = next(folder.rglob("swarm_final_fitness.csv")).read_text().split()
    # one row per iteration: the 20-step episodes end inside the 30-step batches
    assert [row.split(",")[0] for row in rows] == ["0", "1"]
    assert all(abs(float(row.split(",")[1])) < 20 for row in rows)


def test_task_specs_and_seeded_copies() -> None:
    task = benchmarl_task(**SMALL)
    assert isinstance(task, SwarmTaskClass) and task.config == SMALL
    assert pickle.loads(pickle.dumps(task)) == task  # BenchMARL pickles it into config.pkl
    make = task.get_env_fun(num_envs=2, continuous_actions=True, seed=5, device="cpu")
    first, second = make(), make()
    assert first.batch_size == torch.Size([2])  # vectorized: BenchMARL adds no SerialEnv
    assert task.group_map(first) == {"agents": ["robot_0", "robot_1", "robot_2"]}
    assert task.max_steps(first) == SMALL["max_steps"]
    obs_dim = first.venv.obs_dim
    assert task.observation_spec(first)["agents", "observation"].shape == (3, obs_dim)
    assert task.action_spec(first)["agents", "action"].shape == (3, 2)
    assert set(task.info_spec(first)["agents", "info"].keys()) == {"collided", "cost"}
    assert task.state_spec(first) is None and task.action_mask_spec(first) is None
    start_a = first.reset()["agents", "observation"]
    start_b = second.reset()["agents", "observation"]
    assert not torch.equal(start_a[0], start_a[1])  # the swarms are seeded 5, 6
    assert not torch.equal(start_a, start_b)  # the second env's 7, 8
    again = task.get_env_fun(num_envs=4, continuous_actions=True, seed=5, device="cpu")()
    start = again.reset()["agents", "observation"]
    assert torch.equal(start[:2], start_a) and torch.equal(start[2:], start_b)
    with pytest.raises(ValueError, match="continuous actions only"):
        task.get_env_fun(num_envs=1, continuous_actions=False, seed=0, device="cpu")


def test_bad_keywords() -> None:
    with pytest.raises(ConfigError, match="bogus"):
        benchmarl_task(bogus=1)
    with pytest.raises(ConfigError, match="max_steps"):
        benchmarl_task(max_steps=0)


def test_readme_benchmarl_example_names_resolve() -> None:
    """The README's BenchMARL block compiles and its imports resolve (running it is a 60,000
    frame experiment; test_tiny_run runs the same calls on a tiny budget)."""
    from tests.test_gym_views import readme_blocks

    block = readme_blocks()[2]
    compile(block, "README.md", "exec")
    imports = "\n".join(line for line in block.splitlines() if line.startswith("from "))
    exec(imports, {})  # noqa: S102
    assert "benchmarl_task(" in block and "Experiment(" in block


def test_package_function_survives_the_submodule_import() -> None:
    """No submodule of ``agents.integrations`` is named after one of its public functions (a
    submodule ``benchmarl_task`` once replaced the function of that name when imported), and
    importing every submodule leaves the functions in place."""
    import importlib
    import pkgutil

    import agents.integrations as integrations

    before = {name: getattr(integrations, name) for name in integrations.__all__}
    submodules = {m.name for m in pkgutil.iter_modules(integrations.__path__)}
    assert submodules and not submodules & set(integrations.__all__)
    for name in sorted(submodules):
        importlib.import_module(f"agents.integrations.{name}")
    assert {name: getattr(integrations, name) for name in integrations.__all__} == before
    assert all(callable(f) for f in before.values())
    assert isinstance(integrations.benchmarl_task(**SMALL), SwarmTaskClass)
