"""The cost sensor: each robot measures the cost field at its own position (e.g. olfaction)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from swarm_env.layout import Field
from swarm_env.sensors.base import Sensor

if TYPE_CHECKING:
    from swarm_env.env import SwarmEnv

__all__ = ["CostSensor"]


class CostSensor(Sensor):
    """``cost``: the scenario's cost at the robot's position (the distance to the source on
    the obstacle course). PSO measures costs only where a robot is, so a changing field makes
    stored bests stale."""

    name = "cost"
    _FIELDS = (Field("cost", 1, "the cost at the robot's position (distance to the source, m)"),)

    @property
    def fields(self) -> tuple[Field, ...]:
        return self._FIELDS

    def measure(self, env: SwarmEnv, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        return (env.cost,)
