"""``gap_course``: one wall of obstacles with openings of given widths (SPEC section 10.5).

Tests the paper's "1 m robots pass 1.2 m openings without any risk" (Section 5.1): between the
start and the source stands one wall of circular obstacles, closed but for openings of exact
free widths. Walls, start square and source are the obstacle course's, growing with N the same
way (:func:`~.obstacle_course.course_for`); the wall spans the full height.

=====================  ===========================================================================
parameter              meaning (flat keyword; default)
=====================  ===========================================================================
widths                 free widths of the openings, m, bottom to top (``gap_widths``; 1.05, 1.1,
                       1.2, 1.3, 1.5, 1.75, 2.0), spread so that the k + 1 stretches of wall
                       between and beside them are of one length; a single width gives one
                       opening centred on the source's line (y of the source)
wall_x                 x of the wall, m (``gap_wall_x``; 20, moved with a grown course like the
                       layers)
obstacle radius        ``obstacle_radius`` of the course (0.5 m)
=====================  ===========================================================================

Each stretch of wall between two openings (or an opening and a course wall) is a row of
circles along x = wall_x from one end to the other, centres at most 0.8 diameters apart (they
overlap: no gap anywhere but the openings); the circles at an opening's edges stand exactly
``width`` apart, surface to surface. Layers for the metrics: the wall's x alone (a layer is
passed when the centre of mass is past it). A stretch shorter than one obstacle diameter is an
error (too many or too wide openings for the height). CourseConfig's ``layer_x``,
``layer_counts``, ``jitter_x``, ``jitter_y_fraction``, ``min_gap`` and ``seed``
(``course_seed``) are not read: one set away from its default is a ConfigError (an empty
``layer_x`` and a ``layer_counts`` of zeros are accepted, for walls the default layers do not
fit).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from swarm_env.config import ConfigError
from swarm_env.course import Course
from swarm_env.scenario.obstacle_course import ObstacleCourse, course_for

__all__ = ["GapCourse", "gap_wall"]

PITCH = 0.8  # the largest centre spacing of a wall stretch, in obstacle diameters


def gap_wall(wall_x: float, half_height: float, radius: float, widths: tuple[float, ...],
             centre_y: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The wall's circles (M, 3) and the openings' centres in y (one per width)."""
    h, k = half_height, len(widths)
    if k == 1:
        centres = np.array([centre_y])
    else:  # k + 1 stretches of one length between and beside the openings
        stretch = (2.0 * h - sum(widths)) / (k + 1)
        lower = -h + stretch * np.arange(1, k + 1) + np.concatenate([[0.0], np.cumsum(widths)[:-1]])
        centres = lower + np.asarray(widths) / 2.0
    edges = [-h]
    for y, w in zip(centres.tolist(), widths, strict=True):
        edges.extend([y - w / 2.0, y + w / 2.0])
    edges.append(h)
    rows = []
    for a, b in zip(edges[0::2], edges[1::2], strict=True):
        length = b - a
        if length < 2.0 * radius - 1e-12:
            raise ConfigError(
                f"GapConfig.widths {widths}: a stretch of wall from y={a:.3f} to y={b:.3f} is "
                f"shorter than an obstacle diameter ({2 * radius}); use fewer or narrower "
                "openings for this height")
        m = max(2, math.ceil((length - 2.0 * radius) / (PITCH * 2.0 * radius)) + 1)
        ys = np.linspace(a + radius, b - radius, m)
        rows.append(np.column_stack([np.full(m, wall_x), ys, np.full(m, radius)]))
    return np.concatenate(rows), centres


class GapCourse(ObstacleCourse):
    """One wall with openings (see the module docstring)."""

    name = "gap_course"
    config_fields = frozenset({"gap.*"})
    # the obstacle course's walls, squares, source and start (course_for, Course.from_circles,
    # the start sampling) and the obstacles' radius; not the layers (layer_x, layer_counts:
    # the wall's x is the one layer), the jitter, min_gap or the seed (nothing is random)
    course_config_fields = frozenset({
        "course.source", "course.x_min", "course.x_max", "course.half_height",
        "course.obstacle_radius", "course.start_center", "course.start_size",
        "course.start_min_separation", "course.target_size"})
    course_fields = frozenset({"course.obstacle_radius", "gap.*"})

    def make_course(self) -> Course:
        base = self.config.course
        c = course_for(base, self.config.n_robots)
        shift = (c.start_size - base.start_size) / 2.0  # as the grown course's layers move
        g = self.config.gap
        wall_x = g.wall_x + shift
        # the wall's circles clear of the start square by a robot radius (the start check)
        low = c.start_center[0] + c.start_size / 2.0 + c.obstacle_radius + \
            self.config.robot.radius
        if not (low <= wall_x < c.source[0]):
            raise ConfigError(
                f"GapConfig.wall_x={g.wall_x} must lie between the start square and the source: "
                f"x in [{low - shift:g}, {c.source[0] - shift:g}), the lower end leaving the "
                "wall's circles a robot radius clear of the start square")
        circles, self.openings = gap_wall(wall_x, c.half_height, c.obstacle_radius, g.widths,
                                          c.source[1])
        return Course.from_circles(circles, base=c, layer_x=(wall_x,))

    def describe(self) -> dict[str, Any]:
        # a course given explicitly (``course=...``) was not built here: no wall of ours
        openings = getattr(self, "openings", None)
        return {"name": self.name, "widths": list(self.config.gap.widths),
                "wall_x": self.course.layer_x[0] if openings is not None else None,
                "openings_y": openings.tolist() if openings is not None else None}
