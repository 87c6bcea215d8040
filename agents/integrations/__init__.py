"""The swarm in other RL frameworks: TorchRL and BenchMARL (SPEC section 13).

* :func:`make_torchrl_env` (:mod:`agents.integrations.torchrl_env`): a TorchRL multi-agent env
  with flat infos and finished robots masked.
* :func:`benchmarl_task` (:mod:`agents.integrations.swarm_task`): a BenchMARL task on that
  env, so BenchMARL's algorithms (MAPPO, IPPO, …) train on the swarm. (The module is not named
  after the function: importing a submodule ``benchmarl_task`` would replace this package's
  ``benchmarl_task`` attribute by the module.)

Both import their framework on first use (``torchrl``, ``benchmarl``: the ``integrations``
extra), so ``import agents.integrations`` costs nothing until then. The Gymnasium views are in
:mod:`swarm_env.views` (``gymnasium.make("swarm_env/SwarmCentral-v0")``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from agents.integrations.swarm_task import SwarmTaskClass
    from agents.integrations.torchrl_env import BatchedSwarmTorchRLEnv, SwarmTorchRLEnv

__all__ = ["benchmarl_task", "make_torchrl_env"]


def make_torchrl_env(num_envs: int | None = None, **env_kwargs: Any
                     ) -> SwarmTorchRLEnv | BatchedSwarmTorchRLEnv:
    """The swarm as a TorchRL env, ``num_envs=B`` vectorized on the batched env (see
    :func:`agents.integrations.torchrl_env.make_torchrl_env`)."""
    from agents.integrations.torchrl_env import make_torchrl_env as make

    return make(num_envs, **env_kwargs)


def benchmarl_task(**env_kwargs: Any) -> SwarmTaskClass:
    """The swarm as a BenchMARL task (see
    :func:`agents.integrations.swarm_task.benchmarl_task`)."""
    from agents.integrations.swarm_task import benchmarl_task as make

    return make(**env_kwargs)
