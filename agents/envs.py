"""The training and evaluation envs of the learned agents: one policy shared by every robot.

:func:`make_env` builds the PettingZoo env a model sees, both when it is trained and when it is
evaluated: the :class:`~swarm_env.env.SwarmEnv` wrapped in
:class:`~swarm_env.wrappers.VelocityBounds` (``"pso"``: normalized actions in [-1, 1]²,
``"clip"``: velocity commands projected into the reachable set) or bare (``"none"``).

:func:`make_vec_env` turns it into the SB3 vector env of parameter sharing through SuperSuit:
``black_death`` → ``pettingzoo_env_to_vec_env_v1`` → SuperSuit's ``ConcatVecEnv`` of ``n_envs``
copies → its SB3 adapter → :class:`SwarmEpisodeMonitor`. Every robot slot of every copy is one
SB3 env (``num_envs = n_envs × n_robots``), so SB3 timesteps count *robot* transitions.

**Episode statistics count episodes, not slots.** SB3's ``VecMonitor`` sees N slots per swarm
and reports each swarm episode N times, each with one robot's return. :class:`SwarmEpisodeMonitor`
reports one ``info["episode"]`` per swarm episode instead, on the copy's first slot: ``r`` is
the team return (the sum of its robots' rewards, what RLlib's ``episode_return_mean`` reports),
``l`` the episode length in env steps, plus ``robot_r`` (the mean robot return) and the swarm
metrics at the end (``fitness``, ``n_collided``). So ``rollout/ep_rew_mean`` and the episode
count in TensorBoard are per episode.

Two defects of SuperSuit 3.11 + gymnasium 1.x are fixed here, in subclasses:

* ``black_death_v3`` decides the end of an episode by ``(terminations & truncations).all()``.
  SwarmEnv reports a robot as terminated *or* truncated, never both, so the episode never ends
  and the next step fails on a finished env (fixed upstream in SuperSuit PR #265, not released
  in 3.11). :class:`BlackDeath` ends the episode when no robot is live any more, and marks the
  slots of robots truncated at ``max_steps`` with ``TimeLimit.truncated`` so SB3 bootstraps
  their value from ``terminal_observation`` instead of treating the time limit as terminal.
* SuperSuit's SB3 adapter forwards ``seed()`` to its gymnasium vector env, which has no
  ``seed`` method in gymnasium 1.x: ``PPO(seed=...)`` and ``reset(seed=...)`` raise
  ``AttributeError``. :class:`SeededSB3VecEnv` keeps SB3's semantics instead: ``seed(s)`` is
  applied at the next ``reset``, where ``ConcatVecEnv.reset(seed=s)`` resets copy i with
  seed s + i.

``concat_vec_envs_v1`` itself cannot be used: it deep-copies the env by cloudpickle, and the
pymunk world holds ``pymunk.batch.Buffer`` objects (cffi pointers) that do not pickle. The copies
are built by calling the env factory instead, which is what ``concat_vec_envs_v1(num_cpus=0)``
does after copying.

A disabled (collided) robot leaves ``env.agents``; under black death its slot stays in the
vector env until the episode ends: it receives an all-zero observation and a reward of 0 every
step, and the action SB3 samples for it is dropped (never sent to the env). The step on which it
collides still carries its real observation and the collision penalty. The slot is reported
``done`` only when the whole episode ends, so the learner sees zero-reward steps after a
collision (the value of the zero observation learns to be 0).
"""

from __future__ import annotations

import math
import numbers
import time
import warnings
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv
from stable_baselines3.common.vec_env import VecEnvWrapper
from supersuit import pettingzoo_env_to_vec_env_v1
from supersuit.multiagent_wrappers.black_death import black_death_par
from supersuit.vector import ConcatVecEnv
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

import swarm_env
from swarm_env.config import SwarmConfig
from swarm_env.wrappers import ACTION_WRAPPERS, DEFAULT_MARGIN

WRAPPERS: tuple[str, ...] = ACTION_WRAPPERS  # the make_env wrapper names


def make_env(
    config: SwarmConfig,
    wrapper: str = "pso",
    max_speed: float | None = None,
    beta: float = 0.9,
    shield: bool = False,
    shield_margin: float = DEFAULT_MARGIN,
) -> ParallelEnv:
    """The (possibly wrapped) SwarmEnv a model acts in.

    Args:
        config: the env config.
        wrapper: ``"pso"``, ``"clip"`` (a :class:`~swarm_env.wrappers.VelocityBounds` mode) or
            ``"none"`` (the bare env: actions are velocities in ±``config.robot.max_speed``).
        max_speed, beta: VelocityBounds' desired max speed U (default 0.9 × the robot's max
            speed) and β of the Section 3.5 guideline. Unused by ``"none"``, but checked all the
            same (None or a finite U > 0, β in (0, 1]): :func:`agents.policy.load_model_case`
            passes a model's recorded values whatever wrapper it runs under, and
            ``agents.train`` refuses non-default values with ``--wrapper none``.
        shield, shield_margin: put a :class:`~swarm_env.wrappers.SafetyShield` with that
            margin (m) between the env and the action wrapper, i.e.
            ``VelocityBounds(SafetyShield(env))``: the shield scales the final velocity
            command, so the model is trained (and evaluated) with the shield in the loop.
    """
    if wrapper not in WRAPPERS:
        raise ValueError(f"wrapper must be one of {list(WRAPPERS)}, got {wrapper!r}")
    if wrapper == "none":  # VelocityBounds checks them (against the guideline) otherwise
        _check_wrapper_values(max_speed, beta)
    env = swarm_env.parallel_env(config=config)
    if shield:
        from swarm_env.wrappers import SafetyShield

        env = SafetyShield(env, margin=shield_margin)
    if wrapper == "none":
        return env
    from swarm_env.wrappers import VelocityBounds

    return VelocityBounds(env, max_speed=max_speed, beta=beta, mode=wrapper)


def _check_wrapper_values(max_speed: Any, beta: Any) -> None:
    """ValueError naming ``max_speed`` (None or a finite number > 0) or ``beta`` (a number in
    (0, 1]) when out of the range VelocityBounds would accept."""
    def real(value: Any) -> bool:
        return isinstance(value, numbers.Real) and not isinstance(value, bool)

    if max_speed is not None and not (real(max_speed) and math.isfinite(max_speed)
                                      and max_speed > 0):
        raise ValueError(f"max_speed must be None or a finite number > 0 (VelocityBounds' U, "
                         f"m/s), got {max_speed!r}")
    if not (real(beta) and 0 < beta <= 1):
        raise ValueError(f"beta must be a number in (0, 1] (VelocityBounds' β), got {beta!r}")


def wrapper_record(env: ParallelEnv, wrapper: str, max_speed: float | None,
                   beta: float) -> dict[str, Any]:
    """The ``wrapper`` entry of ``config.json``: the mode, its arguments and the derived tuning."""
    record: dict[str, Any] = {"mode": wrapper, "max_speed": max_speed, "beta": beta}
    tuning = getattr(env, "tuning", None)
    if wrapper != "none" and tuning is not None:
        record["tuning"] = tuning.to_dict()
    return record


class BlackDeath(black_death_par):
    """SuperSuit's ``black_death_v3`` (parallel) with the end of an episode fixed.

    Dead slots get zero observations, zero rewards and empty infos, and their actions are
    dropped, as in SuperSuit. The episode ends when the wrapped env has no live agent left
    (every robot collided or was truncated); then every slot is done, and the slots truncated
    by the time limit carry ``infos[agent]["TimeLimit.truncated"] = True``; every slot's info
    then holds ``final_swarm``, the env's :meth:`~swarm_env.env.SwarmEnv.swarm_metrics` at the
    end (SuperSuit's vector env merges the next reset's infos, ``swarm`` included, over the
    last step's, so the end-of-episode metrics need a key of their own).
    """

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        live_actions = {agent: actions[agent] for agent in self.env.agents}
        obs, rewards, terms, truncs, infos = self.env.step(live_actions)
        done = not self.env.agents
        out_obs, out_rewards, out_infos = {}, {}, {}
        out_terms, out_truncs = {}, {}
        for agent in self.agents:
            if agent in obs:
                out_obs[agent] = obs[agent]
                out_rewards[agent] = rewards[agent]
                out_infos[agent] = dict(infos.get(agent, {}))
            else:
                out_obs[agent] = np.zeros_like(self.observation_space(agent).low)
                out_rewards[agent] = 0.0
                out_infos[agent] = {}
            truncated = bool(truncs.get(agent, False))
            out_terms[agent] = done and not truncated
            out_truncs[agent] = done and truncated
            if done and truncated:
                out_infos[agent]["TimeLimit.truncated"] = True
        if done:
            metrics = self.env.unwrapped.swarm_metrics().to_dict()
            for agent in self.agents:  # survives SuperSuit's merge of the reset infos
                out_infos[agent]["final_swarm"] = metrics
            self.agents = []
        return out_obs, out_rewards, out_terms, out_truncs, out_infos


class SeededSB3VecEnv(SB3VecEnvWrapper):
    """SuperSuit's SB3 adapter whose seeds work: ``seed(s)`` applies at the next ``reset``.

    The wrapped ``ConcatVecEnv`` resets its copy i with seed ``s + i``; an unseeded reset
    continues each copy's own generator, so a run is a pure function of the seed.
    """

    def __init__(self, venv: Any) -> None:
        super().__init__(venv)
        self._pending_seed: int | None = None
        self._copies = len(getattr(venv, "vec_envs", [venv]))

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._pending_seed = seed
        return [None if seed is None else seed + i for i in range(self._copies)]

    def reset(self, seed: int | None = None, options: dict | None = None) -> np.ndarray:
        if seed is None:
            seed, self._pending_seed = self._pending_seed, None
        observations, self.reset_infos = self.venv.reset(seed=seed, options=options)
        return observations


def make_vec_env(env_fn: Callable[[], ParallelEnv], n_envs: int = 1) -> Any:
    """The SB3 vector env of ``n_envs`` copies of ``env_fn()`` with one slot per robot.

    The chain is BlackDeath → ``pettingzoo_env_to_vec_env_v1`` → ``ConcatVecEnv`` (in this
    process) → :class:`SeededSB3VecEnv` → :class:`SwarmEpisodeMonitor`; see the module
    docstring.
    """
    if not isinstance(n_envs, int) or n_envs < 1:
        raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")

    def markov() -> Any:
        return pettingzoo_env_to_vec_env_v1(BlackDeath(env_fn()))

    with warnings.catch_warnings():  # SB3 probes render_mode, which SuperSuit's env lacks
        warnings.filterwarnings("ignore", message="The `render_mode` attribute is not defined")
        return SwarmEpisodeMonitor(SeededSB3VecEnv(ConcatVecEnv([markov] * n_envs)), n_envs)


class SwarmEpisodeMonitor(VecEnvWrapper):
    """One ``info["episode"]`` per swarm episode (not per robot slot); see the module docstring.

    The slots of copy c are ``c·N … c·N + N − 1`` (``ConcatVecEnv`` order, N robots), and all
    of them end together (:class:`BlackDeath`). When copy c's episode ends, its first slot's
    info gets ``episode = {"r": team return, "l": env steps, "t": seconds since start,
    "robot_r": mean robot return, "fitness", "n_collided"}``; the other slots get none, so SB3's
    ``ep_info_buffer`` holds one entry per episode.
    """

    def __init__(self, venv: Any, n_copies: int) -> None:
        super().__init__(venv)
        if venv.num_envs % n_copies:
            raise ValueError(f"{venv.num_envs} slots do not split into {n_copies} copies")
        self.n_copies = n_copies
        self.n_robots = venv.num_envs // n_copies
        self._returns = np.zeros(venv.num_envs)
        self._lengths = np.zeros(n_copies, dtype=np.int64)
        self._start = time.time()
        self.episodes = 0  # swarm episodes finished so far

    def reset(self) -> np.ndarray:
        observations = self.venv.reset()
        self._returns[:] = 0.0
        self._lengths[:] = 0
        return observations

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        observations, rewards, dones, infos = self.venv.step_wait()
        self._returns += rewards
        self._lengths += 1
        infos = list(infos)
        for copy in range(self.n_copies):
            first = copy * self.n_robots
            slots = slice(first, first + self.n_robots)
            if not dones[slots].any():
                continue
            if not dones[slots].all():
                raise RuntimeError(f"copy {copy}: only some of its robot slots ended "
                                   f"({dones[slots].tolist()})")
            swarm = next((i["final_swarm"] for i in infos[slots] if "final_swarm" in i), {})
            info = dict(infos[first])
            info["episode"] = {
                "r": float(self._returns[slots].sum()),
                "l": int(self._lengths[copy]),
                "t": round(time.time() - self._start, 6),
                "robot_r": float(self._returns[slots].mean()),
                "fitness": swarm.get("fitness"),
                "n_collided": swarm.get("n_collided"),
            }
            infos[first] = info
            self._returns[slots] = 0.0
            self._lengths[copy] = 0
            self.episodes += 1
        return observations, rewards, dones, infos
