"""Swarm metrics of Section 5 (eq. 42): fitness, survivability, layers passed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm_env.course import Course


@dataclass(frozen=True)
class SwarmMetrics:
    """The swarm's state as the paper scores it.

    Attributes:
        fitness: mean x of all N robots, disabled ones included (eq. 42): the horizontal
            distance from the origin (the start square's centre) to the centre of mass.
        n_collided: robots disabled so far.
        n_operational: robots still moving.
        collided_fraction: n_collided / N.
        layers_passed: obstacle layers whose x is below the centre of mass's x.
    """

    fitness: float
    n_collided: int
    n_operational: int
    collided_fraction: float
    layers_passed: int

    def to_dict(self) -> dict[str, float | int]:
        """A plain dict (for infos and JSON)."""
        return {
            "fitness": self.fitness,
            "n_collided": self.n_collided,
            "n_operational": self.n_operational,
            "collided_fraction": self.collided_fraction,
            "layers_passed": self.layers_passed,
        }


def fitness(positions: np.ndarray) -> float:
    """Eq. 42: the mean x-coordinate of all robots."""
    return float(positions[:, 0].sum() / len(positions))


def swarm_metrics(positions: np.ndarray, active: np.ndarray, course: Course) -> SwarmMetrics:
    """Compute :class:`SwarmMetrics` from the robots' positions and operational mask."""
    n = len(active)
    n_collided = n - int(np.count_nonzero(active))
    com_x = fitness(positions)
    return SwarmMetrics(
        fitness=com_x,
        n_collided=n_collided,
        n_operational=n - n_collided,
        collided_fraction=n_collided / n,
        layers_passed=course.layers_passed(com_x),
    )
