"""Odometry: each robot's own position and velocity (what PSO's memory records)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from swarm_env.layout import Field
from swarm_env.sensors.base import Sensor

if TYPE_CHECKING:
    from swarm_env.env import SwarmEnv

__all__ = ["Odometry"]


class Odometry(Sensor):
    """``position`` (x[k], m; origin at the start region's centre) and ``velocity`` (m/s).

    The measured position is what a robot believes it is at: the swarm memory records it as a
    personal best (eq. 4).
    """

    name = "odometry"
    _FIELDS = (Field("position", 2, "robot centre x[k], m"),
               Field("velocity", 2, "measured velocity, m/s"))

    @property
    def fields(self) -> tuple[Field, ...]:
        return self._FIELDS

    def measure(self, env: SwarmEnv, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        return env.world.positions, env.world.velocities
