"""Batched swarms: B envs of one configuration stepped together on (B, N, ·) arrays.

:class:`BatchedSwarmEnv` (see :mod:`swarm_env.vector.batched`) is episode-identical to
``swarm_env.parallel_env``: env b reset with seed s + b runs the single env's episode for
seed s, bit for bit. :class:`BatchedVelocityBounds` (:mod:`swarm_env.vector.bounds`) is
:class:`~swarm_env.wrappers.VelocityBounds` over it, :class:`BatchedSafetyShield`
(:mod:`swarm_env.vector.shield`) :class:`~swarm_env.wrappers.SafetyShield`.
"""

from swarm_env.vector.batched import (
    AUTORESET_MODES,
    SWARM_KEYS,
    BatchedFallbackWarning,
    BatchedSwarmEnv,
    fallback_reason,
)
from swarm_env.vector.bounds import BatchedVelocityBounds
from swarm_env.vector.shield import BatchedSafetyShield

__all__ = ["AUTORESET_MODES", "SWARM_KEYS", "BatchedFallbackWarning", "BatchedSafetyShield",
           "BatchedSwarmEnv", "BatchedVelocityBounds", "fallback_reason"]
