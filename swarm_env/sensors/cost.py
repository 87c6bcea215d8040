"""The cost sensor: each robot measures the cost field at its own position (e.g. olfaction)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from swarm_env.layout import Field
from swarm_env.sensors.base import Sensor, _noise_level

if TYPE_CHECKING:
    from swarm_env.env import SwarmEnv

__all__ = ["COST_NOISE", "CostSensor"]

COST_NOISE = "cost_noise"  # the kind (random stream name) of the cost noise


class CostSensor(Sensor):
    """``cost``: the scenario's cost at the robot's position (the distance to the source on
    the obstacle course). PSO measures costs only where a robot is, so a changing field makes
    stored bests stale. The reading feeds the memory (eq. 4); the reward and the infos use
    the true cost.

    ==============  =========  ==================================================================
    option          default    effect
    ==============  =========  ==================================================================
    ``cost_noise``  0 (off)    σ in cost units (m on the obstacle course): each reading is the
                               true cost plus N(0, σ²), drawn fresh every step from the
                               ``cost_noise`` kind of this sensor's stream (e.g. olfaction). At
                               0 nothing is drawn: the default episodes
    ==============  =========  ==================================================================
    """

    name = "cost"
    _FIELDS = (Field("cost", 1, "the cost at the robot's position (distance to the source, m)"),)

    def __init__(self, noise: float = 0.0) -> None:
        self.noise = _noise_level("CostSensor.noise", noise)

    @property
    def fields(self) -> tuple[Field, ...]:
        return self._FIELDS

    def describe(self) -> dict[str, Any]:
        return {"noise": self.noise}

    def measure(self, env: SwarmEnv, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        if self.noise > 0.0:
            return (env.cost + self.kind_rng(rng, COST_NOISE).normal(0.0, self.noise,
                                                                        env.cost.shape),)
        return (env.cost,)
