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


def _swarm_fields(positions: np.ndarray, active: np.ndarray,
                  course: Course) -> dict[str, float | int]:
    n = len(active)
    n_collided = n - int(np.count_nonzero(active))
    com_x = fitness(positions)
    return {"fitness": com_x, "n_collided": n_collided, "n_operational": n - n_collided,
            "collided_fraction": n_collided / n, "layers_passed": course.layers_passed(com_x)}


def swarm_metrics(positions: np.ndarray, active: np.ndarray, course: Course) -> SwarmMetrics:
    """Compute :class:`SwarmMetrics` from the robots' positions and operational mask."""
    return SwarmMetrics(**_swarm_fields(positions, active, course))


@dataclass(frozen=True)
class SourceMetrics(SwarmMetrics):
    """:class:`SwarmMetrics` plus where the source is and how close the swarm came
    (``moving_source``: the source moves; ``goal``: the goal is the source).

    Attributes:
        source_x, source_y: the source (the cost field's minimum) now, m.
        source_distance: the mean distance of the operational robots to the source, m (of
            every robot once none is operational: the disabled stay where they stopped).
        n_within: robots (operational) within ``arrival_radius`` of the source now.
        arrival_time: the first time (s) the swarm's ``source_distance`` was at most
            ``arrival_radius`` (5 m by default: "the time to come within 5 m"), None before.
    """

    source_x: float = 0.0
    source_y: float = 0.0
    source_distance: float = 0.0
    n_within: int = 0
    arrival_time: float | None = None

    def to_dict(self) -> dict[str, float | int | None]:  # type: ignore[override]
        """A plain dict (for infos and JSON): the swarm metrics, then the source's."""
        out: dict[str, float | int | None] = dict(super().to_dict())
        out.update(source_x=self.source_x, source_y=self.source_y,
                   source_distance=self.source_distance, n_within=self.n_within,
                   arrival_time=self.arrival_time)
        return out


def source_distance_stats(d: np.ndarray, active: np.ndarray, n_live: int,
                          arrival_radius: float) -> tuple[float, int]:
    """``(mean, within)`` of the robots' distances ``d`` to the source: the mean over the
    ``n_live`` operational robots (over all of them once none is) and how many operational
    robots are within ``arrival_radius`` (the single env's and the batched env's one rule)."""
    close = d <= arrival_radius
    if n_live == len(d):  # the usual case, without masking (this runs every step)
        return float(d.sum()) / n_live, int(np.count_nonzero(close))
    alive = d[active] if n_live else d
    return float(alive.sum()) / len(alive), int(np.count_nonzero(close & active))


def source_metrics(positions: np.ndarray, active: np.ndarray, course: Course,
                   source: tuple[float, float], arrival_radius: float,
                   arrival_time: float | None, now: float) -> SourceMetrics:
    """:class:`SourceMetrics` of the swarm with the source at ``source`` at time ``now``;
    ``arrival_time`` is the earlier arrival (None: not yet, and ``now`` if the swarm is within
    ``arrival_radius`` now). One construction per step (this runs every step)."""
    fields = _swarm_fields(positions, active, course)
    d = np.hypot(positions[:, 0] - source[0], positions[:, 1] - source[1])
    mean, within = source_distance_stats(d, active, int(fields["n_operational"]),
                                         arrival_radius)
    if arrival_time is None and mean <= arrival_radius:
        arrival_time = now
    return SourceMetrics(**fields, source_x=float(source[0]), source_y=float(source[1]),
                         source_distance=mean, n_within=within, arrival_time=arrival_time)
