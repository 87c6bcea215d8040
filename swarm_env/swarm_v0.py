"""Versioned entry points, PettingZoo style: ``from swarm_env import swarm_v0``."""

from __future__ import annotations

from typing import Any

from pettingzoo.utils import conversions
from pettingzoo.utils.env import AECEnv

from swarm_env.env import SwarmEnv


def parallel_env(**kwargs: Any) -> SwarmEnv:
    """The native ParallelEnv; keywords as :class:`~swarm_env.env.SwarmEnv`."""
    return SwarmEnv(**kwargs)


def raw_env(**kwargs: Any) -> SwarmEnv:
    """The unwrapped ParallelEnv (the same object as :func:`parallel_env`)."""
    return SwarmEnv(**kwargs)


def env(**kwargs: Any) -> AECEnv:
    """The AEC form, through PettingZoo's ``parallel_to_aec`` converter."""
    return conversions.parallel_to_aec(SwarmEnv(**kwargs))
