"""One policy interface for every controller, scripted or learned.

A policy maps a batch of observations — one row per live robot, in ``env.agents`` order — to a
batch of velocity commands, with its own seeded random generator (the episode seed's policy
stream, :func:`swarm_env.streams.policy_generator`, independent of the env's):

>>> policy.reset(seed=3)
>>> commands = policy(observations)        # (n, obs_dim) float32 -> (n, 2) float64

:func:`rollout` runs one episode of a policy through the ordinary ``env.step`` and records the
swarm metrics every step; the evaluation of ``baselines.evaluate`` knows nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    """A swarm controller: observations of the live robots in, their commands out."""

    name: str

    def reset(self, seed: int | None = None) -> None:
        """Re-seed the policy's random generator (called at every episode start)."""

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        """(n, obs_dim) observations → (n, 2) world-frame velocity commands (m/s)."""


def act(policy: Policy, observations: dict[str, np.ndarray], agents: list[str]) -> dict[str, Any]:
    """Apply a batch policy to a PettingZoo observation dict (rows in ``agents`` order)."""
    if not agents:
        return {}
    batch = np.stack([observations[a] for a in agents])
    commands = np.asarray(policy(batch), dtype=np.float64)
    if commands.shape != (len(agents), 2):
        raise ValueError(
            f"policy {getattr(policy, 'name', policy)!r} returned shape {commands.shape}, "
            f"expected ({len(agents)}, 2)"
        )
    return {a: commands[i] for i, a in enumerate(agents)}


@dataclass
class EpisodeResult:
    """What one episode of a policy scored (SPEC section 5).

    Attributes:
        seed: the env's reset seed (the policy was reset with the same seed).
        fitness: the fitness (eq. 42) after every step, ``fitness[0]`` at the start.
        collided: robots disabled after every step.
        final_fitness, final_collided, layers_passed: the values at the end.
        steps: controller steps run.
    """

    seed: int
    fitness: list[float] = field(default_factory=list)
    collided: list[int] = field(default_factory=list)
    final_fitness: float = 0.0
    final_collided: int = 0
    layers_passed: int = 0
    steps: int = 0


def rollout(env: Any, policy: Policy, seed: int, *, max_steps: int | None = None) -> EpisodeResult:
    """Run one episode of ``policy`` on a :class:`~swarm_env.env.SwarmEnv` (or a wrapper of it).

    The env is reset with ``seed`` and the policy with ``seed`` too, so an episode is a pure
    function of (env config, policy, seed); the two draw from independent streams of that
    seed (:mod:`swarm_env.streams`). The fitness curve always has ``max_steps + 1``
    points: once every robot is disabled the swarm no longer moves and the last value repeats.
    """
    observations, _ = env.reset(seed=seed)
    policy.reset(seed=seed)
    base = env.unwrapped if hasattr(env, "unwrapped") else env
    horizon = base.max_steps if max_steps is None else max_steps
    result = EpisodeResult(seed=seed)
    metrics = base.swarm_metrics()
    result.fitness.append(metrics.fitness)
    result.collided.append(metrics.n_collided)
    steps = 0
    while env.agents and steps < horizon:
        observations, _, _, _, _ = env.step(act(policy, observations, list(env.agents)))
        steps += 1
        metrics = base.swarm_metrics()
        result.fitness.append(metrics.fitness)
        result.collided.append(metrics.n_collided)
    while len(result.fitness) < horizon + 1:  # all disabled: the swarm stands still
        result.fitness.append(metrics.fitness)
        result.collided.append(metrics.n_collided)
    result.final_fitness = metrics.fitness
    result.final_collided = metrics.n_collided
    result.layers_passed = metrics.layers_passed
    result.steps = steps
    return result
