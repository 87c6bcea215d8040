"""``forest``: a seeded random obstacle forest instead of the paper's layers (SPEC section 10.5).

The paper's course (Figure 4) is layered and grows denser toward the target; a forest asks
whether the controllers' behaviour depends on that regularity. Everything but the obstacles is
the obstacle course's, and grows with N the same way (:func:`~.obstacle_course.course_for`):
walls, start square, source, and the layer lines used for "layers passed" (the default
course's x positions, so the metrics compare).

=====================  ===========================================================================
parameter              meaning (flat keyword; default)
=====================  ===========================================================================
density                obstacles per m² of the forest band (``forest_density``; 0.064, the
                       default course's 66 obstacles over its 44.5 m × 23.2 m band)
min_gap                the smallest free gap between two obstacles, or an obstacle and a wall, m
                       (``forest_min_gap``; 1.2, the paper's safe opening)
obstacle radius        ``obstacle_radius`` of the course (0.5 m)
band                   obstacle centres in x ∈ [smallest layer x, largest layer x] (7 … 51 m on
                       the default course), wall to wall in y
seed                   ``course_seed``: one seed, one forest
=====================  ===========================================================================

Generation: random sequential adsorption — candidate centres uniform in the band, each kept if
it is ``min_gap`` clear of every kept obstacle and of the walls, until ``density × area``
obstacles stand or 50 candidates per wanted obstacle have been tried, wanted up to what a
hexagonal packing of the gap could hold (a density beyond what the gap allows saturates;
:meth:`Forest.describe` reports the count reached). A forest that would place no obstacle at
all (a density that wants none over the band, a ``min_gap`` that leaves no room between the
walls) is a ConfigError naming the fields. Start, cost, reward, metrics and episode end are
the obstacle course's. The layered generator's ``layer_counts``, ``jitter_x``,
``jitter_y_fraction`` and ``min_gap`` (CourseConfig's) are not read: one set away from its
default is a ConfigError (a ``layer_counts`` of zeros is accepted, for another ``layer_x``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from swarm_env.config import ConfigError, CourseConfig
from swarm_env.course import Course
from swarm_env.scenario.obstacle_course import ObstacleCourse, course_for

__all__ = ["Forest", "forest_obstacles"]

FOREST_STREAM = 0x0F0E57  # mixed with the course seed: a forest's draws are its own


def _forest_room(x_range: tuple[float, float], half_height: float, radius: float,
                 density: float, min_gap: float, x_walls: tuple[float, float]
                 ) -> tuple[int, tuple[float, float], float]:
    """The obstacles a forest wants (``density`` × the band's area) and where their centres
    may lie: the x interval ``min_gap`` clear of the x walls, and the limit of |y|."""
    x0, x1 = x_range
    wanted = int(round(density * (x1 - x0) * 2.0 * half_height))
    y_lim = half_height - radius - min_gap  # centre limit: min_gap clear of the walls
    return wanted, (max(x0, x_walls[0] + radius + min_gap),
                    min(x1, x_walls[1] - radius - min_gap)), y_lim


def forest_obstacles(x_range: tuple[float, float], half_height: float, radius: float,
                     density: float, min_gap: float, seed: int,
                     x_walls: tuple[float, float] = (-math.inf, math.inf)) -> np.ndarray:
    """(M, 3) circles of a random forest (the module docstring), reproducible from ``seed``:
    ``density`` per m² of the band ``x_range`` × the walls' height, centres ``min_gap`` clear
    of every wall (the y walls at ±``half_height``, the x walls ``x_walls``)."""
    wanted, (x0, x1), y_lim = _forest_room(x_range, half_height, radius, density, min_gap,
                                           x_walls)
    if wanted <= 0 or y_lim <= 0 or x1 <= x0:
        return np.zeros((0, 3))
    rng = np.random.default_rng([FOREST_STREAM, int(seed)])
    clear = 2.0 * radius + min_gap  # centre distance of two obstacles min_gap apart
    cell = clear  # a grid of this side: a conflict can only be in the 3 × 3 neighbourhood
    grid: dict[tuple[int, int], list[int]] = {}
    kept: list[tuple[float, float]] = []
    # no more obstacles fit than a hexagonal packing of centres ``clear`` apart holds: past
    # that the draws only saturate (a density of 1000 drew 5·10⁸ candidates, ~160 s, 8 GB)
    fit = math.ceil((x1 - x0 + clear) * (2.0 * y_lim + clear) / (0.5 * math.sqrt(3.0) * clear
                                                                 * clear))
    tries = 50 * min(wanted, fit)
    candidates = np.column_stack([rng.uniform(x0, x1, tries), rng.uniform(-y_lim, y_lim, tries)])
    clear2 = clear * clear
    for x, y in candidates.tolist():
        gx, gy = math.floor(x / cell), math.floor(y / cell)
        ok = True
        for i in range(gx - 1, gx + 2):
            for j in range(gy - 1, gy + 2):
                for k in grid.get((i, j), ()):
                    kx, ky = kept[k]
                    if (kx - x) ** 2 + (ky - y) ** 2 < clear2:
                        ok = False
                        break
                if not ok:
                    break
            if not ok:
                break
        if ok:
            grid.setdefault((gx, gy), []).append(len(kept))
            kept.append((x, y))
            if len(kept) == wanted:
                break
    out = np.array(kept, dtype=np.float64).reshape(-1, 2)
    return np.column_stack([out, np.full(len(out), radius)])


class Forest(ObstacleCourse):
    """A random obstacle forest (see the module docstring)."""

    name = "forest"
    config_fields = frozenset({"forest.*"})
    # the obstacle course's walls, squares, source and start (course_for, Course.from_circles,
    # the start sampling), the band and the metrics' layers (layer_x), the obstacles' radius
    # and seed; not the layered generator's layer_counts, jitter_x, jitter_y_fraction and
    # min_gap (the forest's own gap is ForestConfig.min_gap)
    course_config_fields = frozenset({
        "course.source", "course.x_min", "course.x_max", "course.half_height", "course.layer_x",
        "course.obstacle_radius", "course.start_center", "course.start_size",
        "course.start_min_separation", "course.target_size", "course.seed"})
    course_fields = frozenset({"course.seed", "course.obstacle_radius", "forest.*"})

    def make_course(self) -> Course:
        c = course_for(self.config.course, self.config.n_robots)
        if not c.layer_x:
            raise ConfigError("the forest fills the band from the first to the last layer_x: "
                              "CourseConfig.layer_x must name at least one layer, got ()")
        f = self.config.forest
        band = (min(c.layer_x), max(c.layer_x))
        circles = forest_obstacles(band, c.half_height, c.obstacle_radius, f.density,
                                   f.min_gap, c.seed, x_walls=(c.x_min, c.x_max))
        if not len(circles):
            self._refuse_empty(band, c)
        return Course.from_circles(circles, base=c)

    def _refuse_empty(self, band: tuple[float, float], c: CourseConfig) -> None:
        """ConfigError naming the fields that leave the forest without a single obstacle (it
        would run as an empty course, silently): the density over the band, or a min_gap
        that leaves no room between the walls."""
        f = self.config.forest
        wanted, (x0, x1), y_lim = _forest_room(band, c.half_height, c.obstacle_radius,
                                               f.density, f.min_gap, (c.x_min, c.x_max))
        head = "the forest would place no obstacle: "
        if wanted <= 0:
            raise ConfigError(
                f"{head}ForestConfig.density={f.density!r} (forest_density) over the band x in "
                f"[{band[0]}, {band[1]}] (CourseConfig.layer_x) times {2 * c.half_height} m "
                f"(the walls) wants {wanted} obstacles; raise forest_density or widen the band")
        if y_lim <= 0:
            raise ConfigError(
                f"{head}ForestConfig.min_gap={f.min_gap!r} (forest_min_gap) leaves no room "
                f"for an obstacle of radius {c.obstacle_radius} (CourseConfig.obstacle_radius) "
                f"between the walls at y = ±{c.half_height}: a centre keeps min_gap + radius "
                "from each wall")
        if x1 <= x0:
            raise ConfigError(
                f"{head}ForestConfig.min_gap={f.min_gap!r} (forest_min_gap) leaves no room for "
                f"an obstacle of radius {c.obstacle_radius} in the band x in [{band[0]}, "
                f"{band[1]}] (CourseConfig.layer_x): a centre keeps min_gap + radius from the "
                f"walls at x = {c.x_min} and {c.x_max} (what is left, x in [{x0:.3g}, "
                f"{x1:.3g}], is empty)")
        raise ConfigError(  # room, but every candidate centre was refused
            f"{head}no candidate centre in x in [{x0:.3g}, {x1:.3g}], |y| <= {y_lim:.3g} was "
            f"ForestConfig.min_gap={f.min_gap!r} (forest_min_gap) clear of the walls and of "
            f"each other; lower forest_min_gap")

    def describe(self) -> dict[str, Any]:
        c = self.course  # a course given explicitly may have no layers
        area = (max(c.layer_x) - min(c.layer_x)) * 2.0 * c.half_height if c.layer_x else 0.0
        return {"name": self.name, "density": self.config.forest.density,
                "min_gap": self.config.forest.min_gap, "n_obstacles": len(c.obstacles),
                "density_reached": len(c.obstacles) / area if area > 0 else 0.0}
