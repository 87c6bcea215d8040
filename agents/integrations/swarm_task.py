"""The swarm as a BenchMARL task (benchmarl 1.5): :func:`benchmarl_task`.

BenchMARL builds every experiment from a :class:`benchmarl.environments.TaskClass` (how to make
the TorchRL env and where its specs are) named by a :class:`benchmarl.environments.Task` enum
member. :class:`SwarmTask` has one member, ``SWARM``; its class, :class:`SwarmTaskClass`, makes
:class:`~agents.integrations.torchrl_env.BatchedSwarmTorchRLEnv` envs from the task's config,
which is the env keywords of :class:`~swarm_env.env.SwarmEnv` (``n_robots``, ``dynamics``,
``max_steps`` …, validated when the task is made):

>>> from benchmarl.algorithms import MappoConfig
>>> from benchmarl.experiment import Experiment, ExperimentConfig
>>> from benchmarl.models.mlp import MlpConfig
>>> task = benchmarl_task(n_robots=6, dynamics="ideal", max_steps=200)
>>> config = ExperimentConfig.get_from_yaml()
>>> config.save_folder, config.loggers = "runs/mappo", ["csv"]
>>> Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
...            model_config=MlpConfig.get_from_yaml(), seed=0, config=config).run()

What BenchMARL sees: one group ``"agents"`` of N robots, continuous actions (the velocity
command, bounded by ±``max_speed``), the per-robot observation, the per-robot infos
``collided`` and ``cost`` (``("agents", "info")``), no global state (MAPPO's centralized critic
reads every robot's observation) and no action mask. The env is vectorized (a batch of
``num_envs`` swarms on :class:`~swarm_env.vector.BatchedSwarmEnv`, as VMAS's envs are), so
BenchMARL steps its ``n_envs_per_worker`` swarms in one call; the k-th env one env function
makes is seeded with ``seed + k·num_envs``, so its swarms start different episodes and a run
is a function of the experiment's seed. A collided robot's
later steps reach the loss as terminal zero-reward steps of its slot (the adapter's per-robot
done keys); its actions never reach the env. Evaluation rollouts last at most ``max_steps``,
the swarm env's time limit. Rendering is off (``has_render`` is False).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from benchmarl.environments import Task, TaskClass
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs import EnvBase

from agents.integrations.torchrl_env import GROUP, BatchedSwarmTorchRLEnv
from swarm_env.env import SwarmEnv

__all__ = ["ENV_NAME", "SwarmEnvFactory", "SwarmTask", "SwarmTaskClass", "benchmarl_task"]

ENV_NAME = "swarm_env"  # BenchMARL's environment name (its folders and logs use it)


class SwarmEnvFactory:
    """Makes the task's TorchRL envs, each ``num_envs`` swarms on the batched env
    (:class:`~agents.integrations.torchrl_env.BatchedSwarmTorchRLEnv`): the k-th call is
    seeded with ``seed + k·num_envs`` (its envs run the seeds from there)."""

    def __init__(self, config: dict[str, Any], num_envs: int, seed: int | None,
                 device: Any) -> None:
        self.config, self.num_envs, self.seed, self.device = dict(config), num_envs, seed, device
        self.calls = 0

    def __call__(self) -> BatchedSwarmTorchRLEnv:
        env = BatchedSwarmTorchRLEnv(self.num_envs, device=self.device, **self.config)
        if self.seed is not None:
            env.set_seed(self.seed + self.calls * self.num_envs)
        self.calls += 1
        return env


def _base(env: EnvBase) -> BatchedSwarmTorchRLEnv:
    """The swarm adapter under BenchMARL's transforms."""
    base = getattr(env, "base_env", env)
    if not isinstance(base, BatchedSwarmTorchRLEnv):
        raise TypeError(f"expected an env made by SwarmTaskClass, got {type(base).__name__}")
    return base


def _group_entry(env: EnvBase, key: str) -> Composite:
    """One key of the group's observation spec, per swarm (without the env's batch dim, as
    BenchMARL's models read it)."""
    spec = env.full_observation_spec_unbatched[GROUP]
    return Composite({GROUP: Composite({key: spec[key].clone()}, shape=spec.shape)})


class SwarmTaskClass(TaskClass):
    """BenchMARL's description of the swarm task (module docstring); ``config`` holds the
    :class:`~swarm_env.env.SwarmEnv` keywords."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], EnvBase]:
        """A function making one vectorized env of ``num_envs`` swarms (BenchMARL then
        runs it as it runs VMAS's, without a ``SerialEnv``)."""
        if not continuous_actions:
            raise ValueError("the swarm task has continuous actions only "
                             "(continuous_actions=False was requested)")
        return SwarmEnvFactory(self.config, num_envs, seed, device)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return int(_base(env).max_steps)

    def has_render(self, env: EnvBase) -> bool:
        return False

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return {group: list(agents) for group, agents in _base(env).group_map.items()}

    def observation_spec(self, env: EnvBase) -> Composite:
        return _group_entry(env, "observation")

    def info_spec(self, env: EnvBase) -> Composite | None:
        return _group_entry(env, "info")

    def state_spec(self, env: EnvBase) -> Composite | None:
        return None

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched.clone()

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    @staticmethod
    def env_name() -> str:
        return ENV_NAME

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        """The swarm's final fitness (eq. 42) and robots lost, averaged over the episodes that
        ended in the batch (nothing when none ended)."""
        done = batch.get(("next", "done")).squeeze(-1)
        if not bool(done.any()):
            return {}
        fitness = batch.get(("next", "swarm", "fitness")).squeeze(-1)[done]
        collided = batch.get(("next", "swarm", "n_collided")).squeeze(-1)[done]
        return {"swarm/final_fitness": float(fitness.mean()),
                "swarm/final_collided": float(collided.to(torch.float64).mean())}


class SwarmTask(Task):
    """BenchMARL's task enum of the swarm: one task, ``SWARM``."""

    SWARM = None

    @staticmethod
    def associated_class() -> type[SwarmTaskClass]:
        return SwarmTaskClass


def benchmarl_task(**env_kwargs: Any) -> SwarmTaskClass:
    """The swarm as a BenchMARL task, configured by :class:`~swarm_env.env.SwarmEnv`'s keywords.

    The keywords are checked here by building the swarm env once, so a bad one raises the swarm
    env's error (:class:`~swarm_env.config.ConfigError` naming it) before any experiment starts.
    """
    if "render_mode" in env_kwargs:
        raise ValueError("render_mode is not supported by the BenchMARL task")
    SwarmEnv(**env_kwargs).close()
    return SwarmTask.SWARM.get_task(config=dict(env_kwargs))
