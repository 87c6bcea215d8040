"""The sensor seam: what a robot measures, declared as observation fields.

A :class:`Sensor` declares the blocks it adds to every robot's observation (:attr:`fields`, a
name and a size each, read through the env's :class:`~swarm_env.layout.ObservationLayout`)
and measures them from the env's state each step with a random generator of its own: the
env derives it from the episode seed and the sensor's :attr:`name`
(:func:`swarm_env.streams.source_generator`), so a sensor's noise never shifts another's draws
nor the env's. :meth:`Sensor.attach` runs once when the env is built (static geometry, swarm
size); :meth:`Sensor.measure` returns one array per field, each reshapeable to (N, size).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from swarm_env.layout import Field

if TYPE_CHECKING:
    from swarm_env.env import SwarmEnv

__all__ = ["Sensor"]


class Sensor(ABC):
    """One kind of measurement of every robot (see the module docstring).

    Subclasses set :attr:`name` (unique within an env: it names the random stream) and
    :attr:`fields`, and implement :meth:`measure`.
    """

    name: ClassVar[str] = "sensor"
    groups: Mapping[str, tuple[str, ...]] = {}

    @property
    @abstractmethod
    def fields(self) -> tuple[Field, ...]:
        """The observation blocks this sensor fills, in order."""

    def attach(self, env: SwarmEnv) -> None:  # noqa: B027 - optional hook
        """Called once when ``env`` is built (read its course, N, robot radius)."""

    @abstractmethod
    def measure(self, env: SwarmEnv, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        """One C-contiguous float64 array per field, each of N·size values ((N, size), or
        (N,) for a size-1 field), for the env's current state; draw any noise from ``rng``
        only. The env checks the arrays at every reset."""

    def describe(self) -> dict[str, Any]:
        """The sensor's parameters (for config records and reprs)."""
        return {}

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.describe().items())
        return f"{type(self).__name__}({params})"
