"""``BatchedVelocityBounds``: :class:`~swarm_env.wrappers.VelocityBounds` over a
:class:`~swarm_env.vector.BatchedSwarmEnv`, on (B, N, 2) arrays.

The same bounds (Theorems 1 and 2 of Rossides et al. 2021, eq. 17), computed by the same
function (:func:`swarm_env.wrappers.bounded_command`), so robot i of env b gets the command the
single wrapper would send it, bit for bit. The tuning and every argument check come from a
:class:`~swarm_env.wrappers.VelocityBounds` built on the batched env's template (one source of
truth for U, ω, ĉ and the action space).

**State.** u[k] is kept per env and per robot, (B, N, 2): a robot's entry becomes the command it
was sent when it acted (``infos["acted"]``), and an env's rows return to 0 whenever that env
starts an episode (``infos["reset"]``: ``reset``, and the automatic resets of every
``autoreset_mode``, ``"same_step"`` included). Rows of robots that do not act are never sent (the
batched env ignores them), as the single wrapper drops finished agents.

Each ``step`` adds ``infos["velocity_bounds"] = {"clipped": (B, N) bool, "command": (B, N, 2)}``
(the commands computed for every row; only the acting robots' were used). Observations, rewards,
terminations and truncations pass through unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from swarm_env.tuning import Tuning
from swarm_env.vector.batched import BatchedSwarmEnv, acting_actions
from swarm_env.vector.shield import BatchedSafetyShield
from swarm_env.wrappers import VelocityBounds, bounded_command

__all__ = ["BatchedVelocityBounds"]


class BatchedVelocityBounds:
    """:class:`~swarm_env.wrappers.VelocityBounds` (``mode`` ``"pso"`` or ``"clip"``) for all B
    envs of ``env`` at once (module docstring).

    Args:
        env: the :class:`~swarm_env.vector.BatchedSwarmEnv`, or its
            :class:`~swarm_env.vector.BatchedSafetyShield` (``VelocityBounds(SafetyShield(env))``,
            the single wrappers' order).
        max_speed, beta, mode, tuning: as :class:`~swarm_env.wrappers.VelocityBounds`.

    Attributes:
        single: the VelocityBounds on ``env.template`` that holds the tuning and the spaces.
        tuning, mode: its tuning and mode.
        single_action_space: one robot's action space (the single wrapper's);
        action_space: the (B, N, 2) box of it. Other attributes are ``env``'s.

    Raises:
        ValueError: the single wrapper's construction errors; in ``step`` a wrong shape, or a
            non-finite action of a robot that acts (naming env and robot).
    """

    def __init__(self, env: BatchedSwarmEnv | BatchedSafetyShield,
                 max_speed: float | None = None, beta: float = 0.9, mode: str = "pso",
                 tuning: Tuning | None = None) -> None:
        if not isinstance(env, BatchedSwarmEnv | BatchedSafetyShield):
            raise ValueError(f"env must be a swarm_env.vector.BatchedSwarmEnv (or its "
                             f"BatchedSafetyShield), got {type(env).__name__}")
        self.env = env
        self.single = VelocityBounds(env.template, max_speed=max_speed, beta=beta, mode=mode,
                                     tuning=tuning)
        self.mode = self.single.mode
        self.tuning: Tuning = self.single.tuning
        self._omega, self._c_hat, self._u_j = self.tuning.omega, self.tuning.c_hat, self.tuning.U_j
        self.single_action_space = self.single.action_space(env.possible_agents[0])
        low, high = self.single_action_space.low[0], self.single_action_space.high[0]
        b, n = env.num_envs, env.n_robots
        self.action_space = spaces.Box(low, high, (b, n, 2), np.float32)
        self._u = np.zeros((b, n, 2))

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_") or name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)

    @property
    def last_command(self) -> NDArray[np.float64]:
        """(B, N, 2) u[k]: each robot's previous command (a copy; 0 after its env's reset)."""
        return self._u.copy()

    def reset(self, seed: int | Sequence[int] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the env (its arguments) and u[0] = 0 in the envs that were reset."""
        obs, infos = self.env.reset(seed=seed, options=options)
        self._u[infos["reset"]] = 0.0
        return obs, infos

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        """Bound every robot's action (:func:`~swarm_env.wrappers.bounded_command`), step the
        env with the commands, then keep the sent commands as u[k] and zero the reset envs'."""
        acting = self.env.live  # the robots that act now (nothing is live in a finished env)
        a = acting_actions(actions, acting)  # rows that are not sent: 0
        commands, clipped = bounded_command(self.mode, self._u, a, self._omega, self._c_hat,
                                            self._u_j)
        obs, rewards, terms, truncs, infos = self.env.step(commands)
        np.copyto(self._u, commands, where=infos["acted"][..., None])
        self._u[infos["reset"]] = 0.0
        infos["velocity_bounds"] = {"clipped": clipped & infos["acted"], "command": commands}
        return obs, rewards, terms, truncs, infos

    def close(self) -> None:
        """Close the env."""
        self.env.close()
