"""Odometry: each robot's own position and velocity (what PSO's memory records)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from swarm_env.layout import Field
from swarm_env.sensors.base import Sensor, _noise_level

if TYPE_CHECKING:
    from swarm_env.env import SwarmEnv

__all__ = ["POSITION_NOISE", "Odometry"]

POSITION_NOISE = "position_noise"  # the kind (random stream name) of the position noise


class Odometry(Sensor):
    """``position`` (x[k], m; origin at the start region's centre) and ``velocity`` (m/s).

    The measured position is what a robot believes it is at: the swarm memory records it as a
    personal best (eq. 4), and the controllers steer by it (y − x, y_g − x of eqs. 9 and 38).

    ==================  =========  ==============================================================
    option              default    effect
    ==================  =========  ==============================================================
    ``position_noise``  0 (off)    σ in m: each measured coordinate is the true one plus
                                   N(0, σ²), drawn fresh every step from the ``position_noise``
                                   kind of this sensor's stream (odometry error); the velocity
                                   stays exact. At 0 nothing is drawn: the default episodes
    ==================  =========  ==============================================================
    """

    name = "odometry"
    _FIELDS = (Field("position", 2, "robot centre x[k], m"),
               Field("velocity", 2, "measured velocity, m/s"))

    def __init__(self, position_noise: float = 0.0) -> None:
        self.position_noise = _noise_level("Odometry.position_noise", position_noise)

    @property
    def fields(self) -> tuple[Field, ...]:
        return self._FIELDS

    def describe(self) -> dict[str, Any]:
        return {"position_noise": self.position_noise}

    def measure(self, env: SwarmEnv, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        position = env.world.positions
        if self.position_noise > 0.0:
            noise = self.kind_rng(rng, POSITION_NOISE).normal(0.0, self.position_noise,
                                                                 position.shape)
            position = position + noise
        return position, env.world.velocities
