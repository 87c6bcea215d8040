"""The swarm as a TorchRL multi-agent env (torchrl 0.11): :func:`make_torchrl_env`.

TorchRL's own ``PettingZooWrapper`` cannot run the swarm: it turns every info value into a
tensor and fails on the nested ``infos["swarm"]`` dict, and it sends an action for every
possible agent, so the first step after a collision is refused by the env ("action for
'robot_3', which is no longer live"). :class:`SwarmTorchRLEnv` is our own ``EnvBase`` on the
same :class:`~swarm_env.env.SwarmEnv`. N robots form one group, ``"agents"`` (``robot_0`` …
``robot_{N-1}``, the env's order); D is the per-robot observation size (37 by default):

==================================  ===========================================================
key                                 content
==================================  ===========================================================
``("agents", "action")``            (N, 2) float32 velocity commands (m/s), bounded by
                                    ±``max_speed``. Only the rows of live robots reach the
                                    env; a finished robot's row is dropped, whatever it holds.
``("agents", "observation")``       (N, D) float32: each robot's observation; zeros for a
                                    robot that finished on an earlier step (the step it
                                    collides on, and the time limit's last step, still carry
                                    its real observation)
``("agents", "mask")``              (N,) bool: the robot is live and acts on this observation
``("agents", "reward")``            (N, 1) float32: the env's per-robot reward; 0 after a
                                    robot finished
``("agents", "done" | "terminated"  (N, 1) bool, per robot and sticky: terminated from the
| "truncated")``                    step it collides, truncated when the time limit ends the
                                    episode with it live; done = either
``("agents", "info", "collided" |   (N, 1) bool and float32: the per-robot infos, flat
"cost")``
``"done" | "terminated" |           (1,) bool, the episode: it ends when no robot is live;
"truncated"``                       terminated if every robot collided, truncated if the time
                                    limit ended it
``("swarm", name)``                 (1,) the swarm metrics (eq. 42: ``fitness``,
                                    ``n_collided``, ``n_operational``, ``collided_fraction``,
                                    ``layers_passed`` and the scenario's extra fields), the
                                    nested ``infos["swarm"]`` flattened; integers as int64,
                                    the rest float64 (NaN for a value not yet defined, e.g. a
                                    moving source's ``arrival_time`` before the arrival)
==================================  ===========================================================

The root done keys end the episode, so ``env.rollout`` (``break_when_any_done=True``) and
TorchRL's collectors run a swarm episode to its end however the robots finish; the per-robot
done keys are what a multi-agent loss (BenchMARL's MAPPO/IPPO, TorchRL's GAE) reads, so a
collided robot's later steps are terminal, zero-reward steps of its slot, as under SB3's black
death (:mod:`agents.envs`). The swarm only resets as a whole: a partial ``("agents",
"_reset")`` is refused.

Seeding: ``env.set_seed(s)`` seeds the next reset with s (the env's streams of
:mod:`swarm_env.streams`); later resets continue those streams, so the same seed and the same
actions give the same rollouts. Unseeded, the env starts from fresh entropy.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from swarm_env.env import SwarmEnv

__all__ = ["GROUP", "BatchedSwarmTorchRLEnv", "SwarmTorchRLEnv", "make_torchrl_env"]

GROUP = "agents"  # the one agent group: every robot


def _flag(shape: tuple[int, ...], device: torch.device | None) -> Categorical:
    return Categorical(n=2, shape=shape, dtype=torch.bool, device=device)


def _metric_kinds(swarm: SwarmEnv) -> dict[str, torch.dtype]:
    """The swarm metrics' fields and dtypes (they depend on the scenario), read from an
    unseeded reset of ``swarm`` (every seeded episode starts with its own reset)."""
    swarm.reset()
    return {name: torch.int64 if isinstance(value, numbers.Integral) and not isinstance(
                value, bool) else torch.float64
            for name, value in swarm.swarm_metrics().to_dict().items()}


def _tensordict(obs: np.ndarray, live: np.ndarray, cost: np.ndarray, terminated: np.ndarray,
                truncated: np.ndarray, reward: np.ndarray | None,
                swarm: dict[str, torch.Tensor], batch: tuple[int, ...],
                device: torch.device | None) -> TensorDictBase:
    """The adapter's output (module docstring) from (*batch, N, ·) arrays: the per-robot keys,
    the swarm metrics and the episode's done keys (over when no robot is live; terminated if
    every robot collided, truncated if the time limit ended it). One builder for the single
    adapter (``batch`` ``()``) and the batched one (``(B,)``)."""
    group = (*batch, live.shape[-1])
    term, trunc = terminated.copy(), truncated.copy()
    over = ~live.any(axis=-1)
    agents = {
        "observation": torch.from_numpy(obs),
        "mask": torch.from_numpy(live.copy()),
        "info": TensorDict({
            "collided": torch.from_numpy(term.copy()).unsqueeze(-1),
            "cost": torch.from_numpy(cost.astype(np.float32)).unsqueeze(-1),
        }, batch_size=group),
        "done": torch.from_numpy(term | trunc).unsqueeze(-1),
        "terminated": torch.from_numpy(term).unsqueeze(-1),
        "truncated": torch.from_numpy(trunc).unsqueeze(-1),
    }
    if reward is not None:
        agents["reward"] = torch.from_numpy(reward)
    out = TensorDict({
        GROUP: TensorDict(agents, batch_size=group),
        "swarm": TensorDict(swarm, batch_size=batch),
        "done": torch.from_numpy(np.asarray(over)[..., None]),
        "terminated": torch.from_numpy(np.asarray(over & term.all(axis=-1))[..., None]),
        "truncated": torch.from_numpy(np.asarray(over & trunc.any(axis=-1))[..., None]),
    }, batch_size=batch)
    return out if device is None or device.type == "cpu" else out.to(device)


def _set_specs(env: EnvBase, swarm: SwarmEnv, kinds: dict[str, torch.dtype],
               batch: tuple[int, ...]) -> None:
    """The adapter's specs (module docstring) on ``env``, with ``batch`` leading dims (``()``
    for one swarm, ``(B,)`` for B): one layout for the single and the batched adapter."""
    n, d, dev = swarm.n_robots, swarm.obs_dim, env.device
    low = torch.as_tensor(np.tile(swarm.model.action_space.low, (*batch, n, 1)))
    high = torch.as_tensor(np.tile(swarm.model.action_space.high, (*batch, n, 1)))
    group = (*batch, n)
    env.full_action_spec = Composite({GROUP: Composite({
        "action": Bounded(low=low, high=high, shape=(*group, 2), dtype=torch.float32,
                          device=dev)}, shape=group)}, shape=batch)
    env.full_observation_spec = Composite({
        GROUP: Composite({
            "observation": Unbounded(shape=(*group, d), dtype=torch.float32, device=dev),
            "mask": _flag(group, dev),
            "info": Composite({
                "collided": _flag((*group, 1), dev),
                "cost": Unbounded(shape=(*group, 1), dtype=torch.float32, device=dev),
            }, shape=group),
        }, shape=group),
        "swarm": Composite({
            name: Unbounded(shape=(*batch, 1), dtype=kind, device=dev)
            for name, kind in kinds.items()
        }, shape=batch),
    }, shape=batch)
    env.full_reward_spec = Composite({GROUP: Composite({
        "reward": Unbounded(shape=(*group, 1), dtype=torch.float32, device=dev)},
        shape=group)}, shape=batch)
    env.full_done_spec = Composite({
        "done": _flag((*batch, 1), dev), "terminated": _flag((*batch, 1), dev),
        "truncated": _flag((*batch, 1), dev),
        GROUP: Composite({"done": _flag((*group, 1), dev),
                          "terminated": _flag((*group, 1), dev),
                          "truncated": _flag((*group, 1), dev)}, shape=group),
    }, shape=batch)


class SwarmTorchRLEnv(EnvBase):
    """A :class:`~swarm_env.env.SwarmEnv` as a TorchRL ``EnvBase`` (module docstring).

    Args:
        device: the torch device of the tensors (the physics runs on the CPU regardless).
        **env_kwargs: :class:`~swarm_env.env.SwarmEnv`'s keywords, unchanged (``n_robots``,
            ``dynamics``, ``max_steps``, ``config=``, every course field …); a bad one raises
            the swarm env's error. ``render_mode`` is not accepted (TorchRL renders nothing
            here).
    """

    def __init__(self, *, device: str | torch.device = "cpu", **env_kwargs: Any) -> None:
        if "render_mode" in env_kwargs:
            raise ValueError("render_mode is not supported by the TorchRL adapter; render "
                             "through swarm_env.parallel_env instead")
        super().__init__(device=device, batch_size=torch.Size([]))
        self.swarm = SwarmEnv(**env_kwargs)
        self.n_robots = self.swarm.n_robots
        self.max_steps = self.swarm.max_steps
        self.group_map = {GROUP: list(self.swarm.possible_agents)}
        self._pending_seed: int | None = None
        self._terminated = np.zeros(self.n_robots, dtype=bool)
        self._truncated = np.zeros(self.n_robots, dtype=bool)
        self._metric_kinds = _metric_kinds(self.swarm)  # set_seed re-seeds the next reset
        self._make_specs()

    def _make_specs(self) -> None:
        _set_specs(self, self.swarm, self._metric_kinds, ())

    # --- TorchRL's hooks --------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        """Seed the next reset (``None``: continue the streams)."""
        self._pending_seed = None if seed is None else int(seed)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        if tensordict is not None:
            root = tensordict.get("_reset", None)
            if root is not None and not bool(root.all()):
                raise RuntimeError("the swarm resets as a whole: '_reset' must be True")
            group = tensordict.get((GROUP, "_reset"), None)
            if root is None and group is not None and not bool(group.all()):
                raise RuntimeError(
                    "the swarm resets as a whole: a partial ('agents', '_reset') of "
                    f"{group.reshape(-1).tolist()} cannot reset single robots")
        seed, self._pending_seed = self._pending_seed, None
        observations, _ = self.swarm.reset(seed=seed)
        self._terminated[:] = False
        self._truncated[:] = False
        return self._output(observations, None)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        commands = tensordict.get((GROUP, "action")).detach().cpu().numpy().astype(np.float64)
        if commands.shape != (self.n_robots, 2):
            raise ValueError(f"('agents', 'action') must have shape ({self.n_robots}, 2), "
                             f"got {commands.shape}")
        index = self.swarm.agent_name_mapping
        actions = {agent: commands[index[agent]] for agent in self.swarm.agents}
        observations, rewards, terms, truncs, _ = self.swarm.step(actions)
        reward = np.zeros((self.n_robots, 1), dtype=np.float32)
        for agent, value in rewards.items():
            i = index[agent]
            reward[i, 0] = value
            self._terminated[i] |= bool(terms[agent])
            self._truncated[i] |= bool(truncs[agent])
        return self._output(observations, reward)

    # --- the output tensordict --------------------------------------------------------------
    def _output(self, observations: dict[str, np.ndarray],
                reward: np.ndarray | None) -> TensorDictBase:
        """Everything a reset (``reward`` None) or a step returns, built in one TensorDict."""
        n, index = self.n_robots, self.swarm.agent_name_mapping
        obs = np.zeros((n, self.swarm.obs_dim), dtype=np.float32)
        for agent, row in observations.items():
            obs[index[agent]] = row
        mask = np.zeros(n, dtype=bool)
        mask[[index[a] for a in self.swarm.agents]] = True
        metrics = self.swarm.swarm_metrics().to_dict()
        swarm = {name: torch.tensor([math.nan if metrics[name] is None else metrics[name]],
                                    dtype=kind)
                 for name, kind in self._metric_kinds.items()}
        return _tensordict(obs, mask, self.swarm.cost, self._terminated, self._truncated,
                           reward, swarm, (), self.device)

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Close the swarm env (its renderer, if any)."""
        self.swarm.close()
        super().close(raise_if_closed=raise_if_closed)


class BatchedSwarmTorchRLEnv(EnvBase):
    """B swarms as one TorchRL env of ``batch_size=(B,)`` on the batched env
    (:class:`~swarm_env.vector.BatchedSwarmEnv`, ``autoreset_mode="disabled"``): every key of
    :class:`SwarmTorchRLEnv` with a leading B (module docstring's table), so BenchMARL and
    TorchRL's collectors use it as a vectorized env (as VMAS's) instead of B copies in a
    ``SerialEnv``.

    Env b is the single adapter's env, bit for bit, in its first episode: ``set_seed(s)`` seeds
    env b's first episode with s + b. A finished env keeps its last state (its actions
    ignored, nothing live) until TorchRL resets it (``"_reset"``, a (B, 1) mask; a swarm still
    resets as a whole); its k-th reset (k = 1, 2, …) uses seed s + b + k·B (the batched env's
    rule: the envs run the seeds s, s + 1, … without overlap), so a run is a function of the
    seed. Unseeded, s is fresh entropy.

    Args:
        num_envs: B ≥ 1.
        device: the tensors' torch device (the physics runs on the CPU).
        **env_kwargs: :class:`~swarm_env.env.SwarmEnv`'s keywords (``render_mode`` refused).
    """

    def __init__(self, num_envs: int, *, device: str | torch.device = "cpu",
                 **env_kwargs: Any) -> None:
        from swarm_env.vector import BatchedSwarmEnv

        if "render_mode" in env_kwargs:
            raise ValueError("render_mode is not supported by the TorchRL adapter; render "
                             "through swarm_env.parallel_env instead")
        self.venv = BatchedSwarmEnv(num_envs, autoreset_mode="disabled", **env_kwargs)
        b = self.venv.num_envs
        super().__init__(device=device, batch_size=torch.Size([b]))
        self.num_envs, self.n_robots = b, self.venv.n_robots
        self.max_steps = self.venv.max_steps
        self.group_map = {GROUP: list(self.venv.possible_agents)}
        self._pending_seed: int | None = None
        self._base_seed: int | None = None  # s: env b's k-th episode runs s + b + k·B
        self._episodes = np.zeros(b, dtype=np.int64)
        self._terminated = np.zeros((b, self.n_robots), dtype=bool)
        self._truncated = np.zeros((b, self.n_robots), dtype=bool)
        self._metric_kinds = _metric_kinds(self.venv.template)
        _set_specs(self, self.venv.template, self._metric_kinds, (b,))

    def _set_seed(self, seed: int | None) -> None:
        """Seed the next reset of every env (``None``: continue the seeds)."""
        self._pending_seed = None if seed is None else int(seed)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        b, n = self.num_envs, self.n_robots
        mask = np.ones(b, dtype=bool)
        if tensordict is not None:
            root = tensordict.get("_reset", None)
            group = tensordict.get((GROUP, "_reset"), None)
            if root is not None:
                mask = root.reshape(b, -1).cpu().numpy().any(axis=1)
            elif group is not None:
                rows = group.reshape(b, n).cpu().numpy()
                if (rows.any(axis=1) != rows.all(axis=1)).any():
                    raise RuntimeError("the swarm resets as a whole: a partial ('agents', "
                                       "'_reset') cannot reset single robots")
                mask = rows.all(axis=1)
        first = self._base_seed is None
        if first or (self._pending_seed is not None and mask.all()):
            # a new seed applies at a full reset (partial ones continue the seeds), and the
            # very first reset starts every env
            mask[:] = True
            seed, self._pending_seed = self._pending_seed, None
            if seed is None:
                seed = int(np.random.SeedSequence().generate_state(1, np.uint64)[0] >> 2)
            self._base_seed = seed
            self._episodes[:] = 0
        else:
            self._episodes[mask] += 1
        seeds = self._base_seed + np.arange(b) + self._episodes * b
        _, info = self.venv.reset(seed=seeds.tolist(), options={"reset_mask": mask})
        self._terminated[mask] = False
        self._truncated[mask] = False
        return self._output(None, info)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        commands = tensordict.get((GROUP, "action")).detach().cpu().numpy().astype(np.float64)
        if commands.shape != (self.num_envs, self.n_robots, 2):
            raise ValueError(f"('agents', 'action') must have shape "
                             f"({self.num_envs}, {self.n_robots}, 2), got {commands.shape}")
        _, rewards, terms, truncs, info = self.venv.step(commands)
        self._terminated |= terms
        self._truncated |= truncs
        return self._output(rewards.astype(np.float32)[..., None], info)

    def _output(self, reward: np.ndarray | None, info: dict[str, Any]) -> TensorDictBase:
        """Everything a reset (``reward`` None) or a step returns, as :class:`SwarmTorchRLEnv`
        builds it, with the leading B."""
        b = self.num_envs
        metrics = self.venv.swarm_metrics()
        swarm = {name: torch.as_tensor(np.asarray(metrics[name]).reshape(b, 1), dtype=kind)
                 for name, kind in self._metric_kinds.items()}
        return _tensordict(self.venv.observations.copy(), info["live"], info["cost"],
                           self._terminated, self._truncated, reward, swarm, (b,), self.device)

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Close the batched env."""
        self.venv.close()
        super().close(raise_if_closed=raise_if_closed)


def make_torchrl_env(num_envs: int | None = None,
                     **env_kwargs: Any) -> SwarmTorchRLEnv | BatchedSwarmTorchRLEnv:
    """The swarm as a TorchRL env: :class:`SwarmTorchRLEnv` (``device=`` and the
    :class:`~swarm_env.env.SwarmEnv` keywords), or with ``num_envs=B`` the vectorized
    :class:`BatchedSwarmTorchRLEnv` on the batched env. Seed it with ``env.set_seed(s)``.

    >>> env = make_torchrl_env(n_robots=6, dynamics="ideal")
    >>> env.set_seed(0)
    >>> rollout = env.rollout(750)          # random actions until every robot has finished
    """
    if num_envs is not None:
        return BatchedSwarmTorchRLEnv(num_envs, **env_kwargs)
    return SwarmTorchRLEnv(**env_kwargs)
