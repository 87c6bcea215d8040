"""An SB3 ``VecEnv`` over the batched env: one slot per robot, parameter sharing without
SuperSuit.

:class:`BatchedVecEnv` steps ``n_envs`` swarms of N robots as one
:class:`~swarm_env.vector.BatchedSwarmEnv` and shows SB3 ``n_envs × N`` slots (slot
``b·N + i`` is robot i of swarm b), so SB3 timesteps count robot transitions, as
:func:`agents.envs.make_vec_env` does. Finished robots are handled as there (its
``BlackDeath``): a robot that collides gets its real observation and the collision penalty on
that step, then an all-zero observation and reward 0 until its swarm's episode ends (the
action SB3 samples for it is dropped); a slot is ``done`` only when the whole episode of its
swarm ends, then ``infos[slot]["terminal_observation"]`` holds the slot's last observation
(zeros for a robot disabled before the end) and the slots truncated at ``max_steps`` carry
``TimeLimit.truncated = True`` (so SB3 bootstraps their value). The swarm restarts in the same
step (SB3's convention: the batched env's ``autoreset_mode="same_step"``).

Seeds: ``seed(s)`` (what ``PPO(seed=s)`` calls) applies at the next ``reset``, which resets
swarm b with seed s + b; later episodes of swarm b use s + b + k·n_envs (the batched env's
rule), so a run is a pure function of the seed.

Actions: ``wrapper`` is :func:`agents.envs.make_env`'s (``"pso"``, ``"clip"``: the batched
:class:`~swarm_env.vector.BatchedVelocityBounds`, with its per-env per-robot u[k] reset with
each swarm's episode; ``"none"``: the env's own velocity commands in m/s, saturated by the env),
so the slots equal the SuperSuit chain of ``make_env(config, wrapper)`` and the action space is
that wrapper's. ``shield_margin`` puts the batched :class:`~swarm_env.wrappers.SafetyShield`
(:class:`~swarm_env.vector.BatchedSafetyShield`) under the bounds, in the single chain's order
``VelocityBounds(SafetyShield(env))`` (``make_env(..., shield=True)``), slot for slot the same.
The slot that ends a swarm's
episode carries ``final_swarm`` (every swarm metric at the end, the scenario's too, as
:class:`agents.envs.BlackDeath` does), so :class:`agents.envs.SwarmEpisodeMonitor` can wrap
this env as it wraps the SuperSuit one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from swarm_env.vector import (
    BatchedSafetyShield,
    BatchedSwarmEnv,
    BatchedVelocityBounds,
)

__all__ = ["BatchedVecEnv"]


def _metric(value: np.generic) -> Any:
    """One env's swarm metric as the single env's ``swarm_metrics().to_dict()`` has it: a
    Python number, None where the batched env writes NaN for "not yet" (``arrival_time``)."""
    out = value.item()
    return None if isinstance(out, float) and math.isnan(out) else out


class BatchedVecEnv(VecEnv):
    """``n_envs`` swarms of ``swarm_env.parallel_env(**env_kwargs)`` as ``n_envs × N`` SB3
    slots (see the module docstring).

    Args:
        n_envs: swarms stepped together (≥ 1).
        wrapper: ``"pso"``, ``"clip"`` or ``"none"`` (default; module docstring).
        wrapper_max_speed, beta: VelocityBounds' U and β (as :func:`agents.envs.make_env`'s
            ``max_speed`` and ``beta``); ignored for ``"none"``.
        shield_margin: the :class:`~swarm_env.vector.BatchedSafetyShield`'s margin (m); None
            (default): no shield.
        **env_kwargs: the single env's keywords.
    """

    def __init__(self, n_envs: int = 1, *, wrapper: str = "none",
                 wrapper_max_speed: float | None = None, beta: float = 0.9,
                 shield_margin: float | None = None, **env_kwargs: Any) -> None:
        from agents.envs import WRAPPERS

        if wrapper not in WRAPPERS:
            raise ValueError(f"wrapper must be one of {list(WRAPPERS)}, got {wrapper!r}")
        batched = BatchedSwarmEnv(n_envs, autoreset_mode="same_step", **env_kwargs)
        self.wrapper = wrapper
        self.venv: BatchedSwarmEnv | BatchedSafetyShield | BatchedVelocityBounds = batched
        if shield_margin is not None:
            self.venv = BatchedSafetyShield(batched, margin=shield_margin)
        if wrapper != "none":
            self.venv = BatchedVelocityBounds(self.venv, max_speed=wrapper_max_speed, beta=beta,
                                              mode=wrapper)
        self.n_swarms, self.n_robots = batched.num_envs, batched.n_robots
        self.render_mode = None
        super().__init__(self.n_swarms * self.n_robots, batched.single_observation_space,
                         self.venv.single_action_space)
        self._actions: np.ndarray | None = None

    def _flat(self, a: np.ndarray) -> np.ndarray:
        return a.reshape(self.num_envs, *a.shape[2:])

    def reset(self) -> np.ndarray:
        """Reset every swarm (with the pending seed: swarm b gets seed + b)."""
        seed = self._seeds[0]
        obs, info = self.venv.reset(seed=seed)
        self._reset_seeds()
        self._reset_options()
        seeds = np.repeat(info["seed"], self.n_robots).tolist()
        self.reset_infos = [{"seed": s} for s in seeds]
        return self._flat(obs)

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2) (one per robot "
                             f"slot), got {a.shape}")
        self._actions = a.reshape(self.n_swarms, self.n_robots, 2)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        obs, rewards, terms, truncs, info = self.venv.step(self._actions)
        self._actions = None
        acted = info["acted"]
        ended = info["episode_over"]
        final = info.get("_final", np.zeros(self.n_swarms, dtype=bool))
        step_obs = obs.copy()
        if final.any():
            step_obs[final] = info["final_obs"][final]
        step_obs[~acted] = 0.0  # dead slots see zeros (black death)
        out = np.where(ended[:, None, None], obs, step_obs)  # a finished swarm restarted
        dones = np.repeat(ended, self.n_robots)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        flat_final = self._flat(step_obs)
        flat_trunc = truncs.reshape(-1)
        for slot in np.flatnonzero(dones).tolist():
            infos[slot]["terminal_observation"] = flat_final[slot]
            if flat_trunc[slot]:
                infos[slot]["TimeLimit.truncated"] = True
        for swarm in np.flatnonzero(ended).tolist():  # the end metrics, once per episode
            infos[swarm * self.n_robots]["final_swarm"] = {
                k: _metric(v[swarm]) for k, v in info["final_swarm"].items()}
        return (self._flat(out), rewards.reshape(-1).astype(np.float32), dones, infos)

    def close(self) -> None:
        self.venv.close()

    # --- the VecEnv plumbing (one process: every slot shares the batched env) ---------------
    def _all_slots(self, indices: VecEnvIndices, what: str) -> list[int]:
        """The slots of ``indices``, which must be all of them: every slot is a robot of one
        shared batched env, so no call can reach some slots and not the others."""
        slots = list(self._get_indices(indices))
        if sorted(slots) != list(range(self.num_envs)):
            raise ValueError(f"{what} with indices={indices!r}: BatchedVecEnv's {self.num_envs} "
                             "slots are robots of one batched env, so it acts on all of them "
                             "or none (indices=None)")
        return slots

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Per slot: ``render_mode`` None, the spaces the slot's robot has (SB3's per-env
        spaces), else the batched env's attribute (the same object for every slot)."""
        slots = self._get_indices(indices)
        if attr_name == "render_mode":
            return [None for _ in slots]
        if attr_name in ("observation_space", "action_space"):
            value = getattr(self, attr_name)
        else:
            value = getattr(self.venv, attr_name)
        return [value for _ in slots]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set the batched env's attribute (all slots share it: ``indices`` must be all)."""
        self._all_slots(indices, f"set_attr({attr_name!r})")
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call the batched env's method once (all slots share it: ``indices`` must be all);
        its result stands for every slot."""
        slots = self._all_slots(indices, f"env_method({method_name!r})")
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in slots]

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Only no options: the batched env's resets take none per slot (a robot's slot
        cannot reset alone), and SB3 would drop them silently at the next reset."""
        given = [options] if isinstance(options, dict) else list(options or [])
        if any(given):
            raise ValueError(f"BatchedVecEnv takes no reset options (its slots are robots "
                             f"of one batched env), got {options!r}")
        super().set_options(None)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
