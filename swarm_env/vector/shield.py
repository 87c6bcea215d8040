"""``BatchedSafetyShield``: :class:`~swarm_env.wrappers.SafetyShield` over a
:class:`~swarm_env.vector.BatchedSwarmEnv`, on (B, N, 2) arrays.

The same rule computed by the same compiled call as the single shield's in-step path
(:data:`swarm_env.wrappers.shield_parsed_kernel`), once per env on that env's live robots, its
positions, velocities and the sector readings its robots saw: so robot i of env b is sent
exactly the command the single shield would send it, bit for bit, and the episodes are the
single shielded env's. The margin check, the robot-model check (a force model is refused,
naming it) and the kernel's constants come from a :class:`~swarm_env.wrappers.SafetyShield`
built on the batched env's template (one source of truth for the rule).

Each ``step`` adds ``infos["safety_shield"]`` with (B, N) arrays ``intervened`` (bool),
``scale`` (λ; 1 where untouched), ``change`` (|w − λ·w|, m/s) and ``infeasible`` (bool), set for
the robots that acted (``infos["acted"]``) and neutral elsewhere. Observations, rewards and
spaces pass through unchanged. Compose as the single wrappers:
``BatchedVelocityBounds(BatchedSafetyShield(env))`` (the shield sees the final velocity command).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_env.sensors import SectorRangeSensor
from swarm_env.vector.batched import BatchedSwarmEnv, acting_actions
from swarm_env.wrappers import (
    CHANGE,
    DEFAULT_MARGIN,
    FLAG,
    SCALE,
    SafetyShield,
    shield_parsed_kernel,
)

__all__ = ["BatchedSafetyShield"]

class BatchedSafetyShield:
    """:class:`~swarm_env.wrappers.SafetyShield` for all B envs of ``env`` (module docstring).

    Args:
        env: the :class:`~swarm_env.vector.BatchedSwarmEnv` (fast path or loop fallback).
        margin: m, the free distance always kept (m; default 1e-3, the single shield's).

    Attributes:
        single: the SafetyShield on ``env.template`` (the rule's model and constants).
        last_scale: (B, N) λ of the last step (1 where untouched or not acting).
        last_flag: (B, N) 0 unchanged, 1 scaled, 2 infeasible (braking).
        Other attributes are ``env``'s.

    Raises:
        ValueError: the single shield's construction errors; in ``step`` a wrong shape or a
            non-finite action of a robot that acts (naming env and robot).
    """

    def __init__(self, env: BatchedSwarmEnv, margin: float = DEFAULT_MARGIN) -> None:
        if not isinstance(env, BatchedSwarmEnv):
            raise ValueError(f"env must be a swarm_env.vector.BatchedSwarmEnv, got "
                             f"{type(env).__name__}")
        self.env = env
        self.single = SafetyShield(env.template, margin=margin)
        self.margin = self.single.margin
        b, n = env.num_envs, env.n_robots
        self.last_scale: NDArray[np.float64] = np.ones((b, n))
        self.last_flag: NDArray[np.int64] = np.zeros((b, n), dtype=np.int64)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_") or name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)

    def _state(self, e: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Env e's robot positions, velocities and the sector distances its robots saw."""
        backend = self.env._backend
        if self.env.fast:
            return backend.positions[e], backend.velocities[e], backend.distance[e]
        single = backend.envs[e]  # the loop fallback: env e is a SwarmEnv of its own
        sensor = next(s for s in single.sensors if isinstance(s, SectorRangeSensor))
        return single.world.positions, single.world.velocities, sensor.readings.distance

    def reset(self, seed: int | Sequence[int] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the env (its arguments); the shield keeps no state across steps."""
        return self.env.reset(seed=seed, options=options)

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        """Scale each live robot's command to its safe share, then step every env."""
        env = self.env
        acting = env.live
        sent = acting_actions(actions, acting)  # rows that are not sent: 0
        scale = np.ones(acting.shape)
        flag = np.zeros(acting.shape, dtype=np.int64)
        change = np.zeros(acting.shape)
        consts = self.single._consts
        for e in np.flatnonzero(acting.any(axis=1)).tolist():
            index = np.flatnonzero(acting[e]).astype(np.int64)
            out = np.empty((len(index), 5))
            pos, vel, dist = self._state(e)
            # the single shield's in-step call: env e's scaled rows overwritten in place
            shield_parsed_kernel(sent[e], index, pos, vel, dist, consts, out)
            scale[e, index] = out[:, SCALE]
            flag[e, index] = out[:, FLAG]
            change[e, index] = out[:, CHANGE]
        obs, rewards, terms, truncs, infos = env.step(sent)
        self.last_scale, self.last_flag = scale, flag
        infos["safety_shield"] = {"intervened": flag != 0, "scale": scale, "change": change,
                                  "infeasible": flag == 2}
        return obs, rewards, terms, truncs, infos

    def close(self) -> None:
        """Close the env."""
        self.env.close()
