"""The sensor seam: what a robot measures, declared as observation fields.

A :class:`Sensor` declares the blocks it adds to every robot's observation (:attr:`fields`, a
name and a size each, read through the env's :class:`~swarm_env.layout.ObservationLayout`)
and measures them from the env's state each step with a random generator of its own: the
env derives it from the episode seed and the sensor's :attr:`name`
(:func:`swarm_env.streams.source_generator`), so a sensor's noise never shifts another's draws
nor the env's. :meth:`Sensor.attach` runs once when the env is built (static geometry, swarm
size); :meth:`Sensor.measure` returns one array per field, each reshapeable to (N, size).

A sensor with several kinds of noise draws each kind from its own child of that generator,
:meth:`Sensor.kind_rng` (``streams.kind_generator``), so that turning one kind on never shifts
another kind's draws (a noiseless kind draws nothing).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from swarm_env import streams
from swarm_env.layout import Field

if TYPE_CHECKING:
    from swarm_env.env import SwarmEnv

__all__ = ["Sensor"]


def _noise_level(name: str, value: Any, *, probability: bool = False) -> float:
    """A noise parameter: a finite number ≥ 0 (≤ 1 if a probability)."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ValueError(f"{name} must be a number >= 0, got {value!r}")
    out = float(value)
    if not (np.isfinite(out) and out >= 0.0) or (probability and out > 1.0):
        limit = "in [0, 1]" if probability else ">= 0"
        raise ValueError(f"{name} must be a finite number {limit}, got {value!r}")
    return out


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

    def kind_rng(self, rng: np.random.Generator, kind: str) -> np.random.Generator:
        """The generator of the draws of ``kind`` (e.g. ``"range_noise"``) under this episode's
        stream ``rng``: derived once per ``rng`` (a new one at every seeded reset), then it
        continues step after step."""
        cache: dict[str, Any] = self.__dict__.setdefault("_kind_rngs", {})
        if cache.get("") is not rng:
            cache.clear()
            cache[""] = rng
        child = cache.get(kind)
        if child is None:
            child = cache[kind] = streams.kind_generator(rng, kind)
        return child

    def describe(self) -> dict[str, Any]:
        """The sensor's parameters (for config records and reprs)."""
        return {}

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.describe().items())
        return f"{type(self).__name__}({params})"
