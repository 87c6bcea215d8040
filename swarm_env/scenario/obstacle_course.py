"""``obstacle_course``: the paper's course (our reconstruction of Figure 4), any swarm size.

The default scenario and ``swarm_env/Swarm-v0``. Robots start at rest in a square on the left,
≥ ``start_min_separation`` apart, and cross layers of circular obstacles, denser toward the
target, to a source on the right; the cost of a position is its distance to the source.

**Any N fits** (the course family). The configured course serves up to two thirds of its
start square's grid capacity (6 robots for the default 4 m square and 2 m separation, whose
grid holds 9; denser, random starts rarely succeed and fall back to a rigid grid). Beyond
that, :func:`course_for` grows the course with N: the start square's side becomes
1.5 · ``start_min_separation`` · (⌈√N⌉ − 1), so N robots fit with room for random starts (a
packing of about a third); the height and every layer's obstacle count scale with the side
(the default obstacle density, each layer capped where its gaps would drop below
``min_gap``); walls, layers and the source move right by the square's growth of half a side,
so every layer keeps its clearance to the start. N ≤ 6 gives the configured course itself.
A course given explicitly (``parallel_env(course=...)``) never grows: an N that does not fit
its start square is an error naming ``n_robots``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from swarm_env.config import ConfigError, CourseConfig, SwarmConfig, square_grid_capacity
from swarm_env.course import Course, sample_start
from swarm_env.scenario.base import Scenario

__all__ = ["ObstacleCourse", "course_for"]

START_PITCH = 1.5  # start-grid pitch of a grown course, in units of start_min_separation


def course_for(base: CourseConfig, n_robots: int) -> CourseConfig:
    """The course of the family for ``n_robots`` (the module docstring): ``base`` itself when
    its start square holds them easily, else grown around a bigger start square."""
    sep = base.start_min_separation
    if n_robots <= (2 * square_grid_capacity(base.start_size, sep)) // 3:
        return base
    side = max(base.start_size, START_PITCH * sep * (math.ceil(math.sqrt(n_robots)) - 1))
    f = side / base.start_size
    shift = (side - base.start_size) / 2.0
    half_height = base.half_height * f
    per_layer = math.floor((2 * half_height - base.min_gap)
                           / (2 * base.obstacle_radius + base.min_gap))
    return replace(
        base,
        start_size=side,
        half_height=half_height,
        layer_x=tuple(x + shift for x in base.layer_x),
        layer_counts=tuple(min(round(c * f), per_layer) for c in base.layer_counts),
        x_min=base.x_min - shift,
        x_max=base.x_max + shift,
        source=(base.source[0] + shift, base.source[1]),
    )


class ObstacleCourse(Scenario):
    """The paper's obstacle course (see the module docstring and :mod:`swarm_env.env`)."""

    name = "obstacle_course"
    course_config_fields = frozenset({"course.*"})  # Course.generate reads every one
    # what only Course.generate and course_for read (the walls, squares, source and layer_x
    # a list of circles takes too; start_min_separation the start sampling reads)
    course_fields = frozenset({"course.seed", "course.layer_counts", "course.obstacle_radius",
                               "course.jitter_x", "course.jitter_y_fraction", "course.min_gap"})

    def __init__(self, config: SwarmConfig, course: Course | None = None) -> None:
        super().__init__(config, course)
        c, n = self.course, config.n_robots
        sep = config.course.start_min_separation
        capacity = square_grid_capacity(c.start_size, sep)
        if n > capacity:  # only an explicit course: a generated one grows
            raise ConfigError(
                f"SwarmConfig.n_robots={n} robots cannot fit the {c.start_size} m start square "
                f"of the given course {sep} m apart (at most {capacity}); give a course with "
                "a larger start_size"
            )
        self._check_start_square()

    def make_course(self) -> Course:
        return Course.generate(course_for(self.config.course, self.config.n_robots))

    def sample_start(self, rng: np.random.Generator) -> np.ndarray:
        c = self.course
        return sample_start(rng, self.n_robots, c.start_center, c.start_size,
                            self.config.course.start_min_separation)

    def _check_start_square(self) -> None:
        """Fail at construction if an obstacle or wall reaches into the start square."""
        c = self.course
        half = c.start_size / 2.0
        r = self.config.robot.radius
        cx, cy = c.start_center
        o = c.obstacles
        dx = np.maximum(np.abs(o[:, 0] - cx) - half, 0.0)
        dy = np.maximum(np.abs(o[:, 1] - cy) - half, 0.0)
        inside = np.hypot(dx, dy) < o[:, 2] + r
        if inside.any():
            raise ConfigError(
                f"obstacle {o[inside][0].tolist()} reaches into the start square "
                f"(centre {(cx, cy)}, size {2 * half}); robots could start in contact"
            )
        if (cx - half - r <= c.x_min or cx + half + r >= c.x_max
                or abs(cy) + half + r >= c.half_height):
            raise ConfigError("the start square (plus a robot radius) must lie inside the walls")
