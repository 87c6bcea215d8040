"""The obstacle course: our reconstruction of the paper's Figure 4.

A :class:`Course` is plain geometry — circular obstacles, four walls, the start and target
squares, the source and the obstacle layers' x positions (the dotted lines of Figure 5). It is
made by :meth:`Course.generate` from a :class:`~swarm_env.config.CourseConfig` (seeded: one seed,
one course), given explicitly by :meth:`Course.from_circles`, or read from JSON by
:meth:`Course.load`. It knows nothing of pymunk; :mod:`swarm_env.world` builds the space from it.
"""

from __future__ import annotations

import bisect
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env import _jit
from swarm_env.config import ConfigError, CourseConfig, _finite, square_grid_side


def _point(name: str, value: Any) -> tuple[float, float]:
    """A course point (x, y) of two finite numbers, or a ConfigError naming ``name``."""
    if isinstance(value, str | bytes) or np.ndim(value) != 1 or len(value) != 2:
        raise ConfigError(f"Course.{name} must be 2 numbers (x, y), got {value!r}")
    return _finite("Course", name, value[0]), _finite("Course", name, value[1])


def _readonly(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Course:
    """Obstacle-course geometry (metres, origin at the start square's centre).

    Attributes:
        obstacles: (M, 3) float array of circles ``x, y, radius``.
        x_min, x_max, half_height: the walls at x = x_min, x = x_max and y = ±half_height.
        source: the source position; the cost of a position is its distance to it.
        layer_x: x of each obstacle layer, ascending (for plots and "layers passed").
        start_center, start_size: the start square.
        target_size: side of the target square drawn around the source.
    """

    obstacles: np.ndarray
    x_min: float
    x_max: float
    half_height: float
    source: tuple[float, float]
    layer_x: tuple[float, ...]
    start_center: tuple[float, float] = (0.0, 0.0)
    start_size: float = 4.0
    target_size: float = 4.0

    def __post_init__(self) -> None:
        try:
            obstacles = np.array(self.obstacles, dtype=np.float64)
        except (TypeError, ValueError):
            raise ConfigError(f"Course.obstacles must be (x, y, radius) triples, got "
                              f"{self.obstacles!r}") from None
        if obstacles.size % 3 or (obstacles.size and obstacles.shape[-1] != 3):
            raise ConfigError(f"Course.obstacles must be (x, y, radius) triples, got an array "
                              f"of shape {obstacles.shape}")
        obstacles = obstacles.reshape(-1, 3)
        if not np.isfinite(obstacles).all():
            raise ConfigError("Course.obstacles must be finite (x, y, radius) triples")
        if (obstacles[:, 2] <= 0).any():
            bad = obstacles[obstacles[:, 2] <= 0][0]
            raise ConfigError(f"Course.obstacles radius must be > 0, got {tuple(bad)}")
        object.__setattr__(self, "obstacles", _readonly(obstacles))
        # the scalars and points as CourseConfig checks them (a course given explicitly or
        # read from JSON bypasses CourseConfig): finite numbers, not strings float() parses
        for name in ("x_min", "x_max", "half_height", "start_size", "target_size"):
            object.__setattr__(self, name, _finite("Course", name, getattr(self, name)))
        if isinstance(self.layer_x, str | bytes) or np.ndim(self.layer_x) != 1:
            raise ConfigError(f"Course.layer_x must be a sequence of numbers, got "
                              f"{self.layer_x!r}")
        object.__setattr__(self, "layer_x", tuple(sorted(
            _finite("Course", "layer_x", x) for x in self.layer_x)))
        object.__setattr__(self, "_layer_array", np.array(self.layer_x, dtype=np.float64))
        object.__setattr__(self, "source", _point("source", self.source))
        object.__setattr__(self, "_source_array", np.array(self.source, dtype=np.float64))
        object.__setattr__(self, "start_center", _point("start_center", self.start_center))
        if not (self.x_max > self.x_min and self.half_height > 0):
            raise ConfigError(
                f"Course walls must enclose an area, got x_min={self.x_min}, "
                f"x_max={self.x_max}, half_height={self.half_height}"
            )
        for name in ("start_size", "target_size"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"Course.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("source", "start_center"):
            x, y = getattr(self, name)
            if not (self.x_min < x < self.x_max and abs(y) < self.half_height):
                raise ConfigError(f"Course.{name} must lie inside the walls (x in "
                                  f"({self.x_min}, {self.x_max}), |y| < {self.half_height}), "
                                  f"got {(x, y)!r}")
        outside = ((obstacles[:, 0] < self.x_min) | (obstacles[:, 0] > self.x_max)
                   | (np.abs(obstacles[:, 1]) > self.half_height))
        if outside.any():
            raise ConfigError(
                f"Course.obstacles centre {tuple(obstacles[outside][0].tolist())} lies outside "
                f"the walls (x in [{self.x_min}, {self.x_max}], |y| <= {self.half_height})")

    # --- construction ----------------------------------------------------------------------
    @classmethod
    def generate(cls, config: CourseConfig | None = None) -> Course:
        """Generate the layered course of ``config`` with its seed (see :class:`CourseConfig`).

        Layer i's n obstacles sit at y_j = −H/2 + g + r + j(2r + g), g = (H − 2rn)/(n + 1),
        then move by x ~ U(±jitter_x) and y ~ U(±jitter_y_fraction·(g − min_gap)). Two
        neighbours move apart or together by at most 2·jitter_y_fraction·(g − min_gap) in y,
        so with jitter_y_fraction ≤ 0.5 every free gap stays ≥ min_gap (x jitter only widens).
        """
        c = config or CourseConfig()
        rng = np.random.default_rng(c.seed)
        r = c.obstacle_radius
        height = 2.0 * c.half_height
        rows = []
        for x, n in zip(c.layer_x, c.layer_counts, strict=True):
            if n == 0:
                continue
            gap = (height - 2.0 * r * n) / (n + 1)
            j = np.arange(n)
            ys = -c.half_height + gap + r + j * (2.0 * r + gap)
            dy = c.jitter_y_fraction * max(gap - c.min_gap, 0.0)
            xs = x + rng.uniform(-c.jitter_x, c.jitter_x, n)
            ys = ys + rng.uniform(-dy, dy, n)
            rows.append(np.column_stack([xs, ys, np.full(n, r)]))
        obstacles = np.concatenate(rows) if rows else np.zeros((0, 3))
        return cls(
            obstacles=obstacles,
            x_min=c.x_min,
            x_max=c.x_max,
            half_height=c.half_height,
            source=c.source,
            layer_x=c.layer_x,
            start_center=c.start_center,
            start_size=c.start_size,
            target_size=c.target_size,
        )

    @classmethod
    def from_circles(
        cls,
        circles: Sequence[Sequence[float]],
        *,
        base: CourseConfig | None = None,
        layer_x: Sequence[float] | None = None,
    ) -> Course:
        """A course with the given circles ``(x, y, radius)`` and ``base``'s walls and squares.

        ``layer_x`` (for plots and "layers passed") defaults to ``base.layer_x``.
        """
        c = base or CourseConfig()
        return cls(
            obstacles=circles,  # checked and shaped by __post_init__
            x_min=c.x_min,
            x_max=c.x_max,
            half_height=c.half_height,
            source=c.source,
            layer_x=tuple(c.layer_x if layer_x is None else layer_x),
            start_center=c.start_center,
            start_size=c.start_size,
            target_size=c.target_size,
        )

    # --- files -----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict; :meth:`from_dict` reads it back."""
        return {
            "obstacles": self.obstacles.tolist(),
            "x_min": self.x_min,
            "x_max": self.x_max,
            "half_height": self.half_height,
            "source": list(self.source),
            "layer_x": list(self.layer_x),
            "start_center": list(self.start_center),
            "start_size": self.start_size,
            "target_size": self.target_size,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Course:
        """Build a course from :meth:`to_dict`'s format; unknown keys are an error."""
        known = set(cls.__dataclass_fields__)
        unknown = set(data) - known
        if unknown:
            raise ConfigError(f"unknown course keys {sorted(unknown)}; known: {sorted(known)}")
        missing = {"obstacles", "x_min", "x_max", "half_height", "source"} - set(data)
        if missing:
            raise ConfigError(f"course file lacks {sorted(missing)}")
        return cls(**{**{"layer_x": ()}, **data})

    def save(self, path: str | Path) -> None:
        """Write the course as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=1))

    @classmethod
    def load(cls, path: str | Path, *, label: str | None = None) -> Course:
        """Read a course written by :meth:`save` (JSON).

        A file that cannot be read, is not JSON or does not hold a course is a ConfigError
        that names it (``label``, default ``course file '<path>'``; the env passes
        ``course='<path>'``) and gives the reader's or parser's message.
        """
        label = f"course file {str(path)!r}" if label is None else label
        try:
            data = json.loads(Path(path).read_text())
        except OSError as err:
            raise ConfigError(f"{label} cannot be read: {err.strerror or err}") from err
        except ValueError as err:  # json.JSONDecodeError, UnicodeDecodeError
            raise ConfigError(f"{label} is not valid JSON: {err}") from err
        if not isinstance(data, dict):
            raise ConfigError(f"{label} must hold a JSON object of course fields (what "
                              f"Course.save writes), got a JSON {type(data).__name__}")
        try:
            return cls.from_dict(data)
        except ConfigError as err:
            raise ConfigError(f"{label}: {err}") from err

    # --- derived geometry ------------------------------------------------------------------
    @property
    def walls(self) -> np.ndarray:
        """(4, 4) wall segments ``x1, y1, x2, y2``: bottom, right, top, left."""
        x0, x1, h = self.x_min, self.x_max, self.half_height
        return np.array([[x0, -h, x1, -h], [x1, -h, x1, h], [x1, h, x0, h], [x0, h, x0, -h]])

    def cost(self, positions: np.ndarray) -> np.ndarray:
        """The cost of each position: its distance to the source (Section 5.1)."""
        d = np.asarray(positions, dtype=np.float64) - self._source_array
        return np.hypot(d[..., 0], d[..., 1])

    def layers_passed(self, x: float | np.ndarray) -> int | np.ndarray:
        """How many layers lie strictly behind x (SPEC section 5)."""
        if isinstance(x, float):
            return bisect.bisect_left(self.layer_x, x)  # the per-step path: a plain float
        passed = np.searchsorted(self._layer_array, x, side="left")
        return int(passed) if np.ndim(passed) == 0 else passed

    def min_gap(self) -> float:
        """Smallest free gap between two obstacles or an obstacle and a wall (m)."""
        o = self.obstacles
        if len(o) == 0:
            return math.inf
        d = np.hypot(o[:, None, 0] - o[None, :, 0], o[:, None, 1] - o[None, :, 1])
        d = d - o[:, None, 2] - o[None, :, 2]
        np.fill_diagonal(d, np.inf)
        wall = np.minimum.reduce(
            [
                o[:, 0] - self.x_min - o[:, 2],
                self.x_max - o[:, 0] - o[:, 2],
                self.half_height - np.abs(o[:, 1]) - o[:, 2],
            ]
        )
        return float(min(d.min(), wall.min()))


def sample_start(
    rng: np.random.Generator,
    n: int,
    center: tuple[float, float],
    size: float,
    min_separation: float,
    *,
    attempts: int = 200,
) -> np.ndarray:
    """N robot centres uniform in the start square, pairwise ≥ ``min_separation`` apart.

    Sequential rejection sampling, restarted up to ``attempts`` times; if that fails (a swarm
    packed near the square's capacity), N distinct random cells of the densest square grid of
    pitch ≥ ``min_separation`` are used instead (jittered within the grid's slack), which
    always fits when the swarm is no larger than the grid.
    """
    half = size / 2.0
    lo = np.asarray(center, dtype=np.float64) - half
    tries = 50 * n
    for _ in range(attempts):
        # One attempt draws its candidates in one call (the same numbers as one draw per
        # try); each accepted point then strikes out, at once, every later candidate too
        # close to it, and the next acceptance is the first candidate left.
        candidates = lo + rng.uniform(0.0, size, (tries, 2))
        if _greedy_kernel is not None:  # the same choice, compiled
            chosen_array = np.empty(n, dtype=np.intp)
            if _greedy_kernel(candidates, n, float(min_separation), chosen_array) == n:
                return candidates[chosen_array]
            continue
        allowed = np.ones(tries, dtype=bool)
        chosen: list[int] = []
        start = 0
        while True:
            left = np.flatnonzero(allowed[start:])
            if len(left) == 0:
                break
            i = start + int(left[0])
            chosen.append(i)
            if len(chosen) == n:
                return candidates[chosen]
            rest = candidates[i + 1:]
            allowed[i + 1:] &= np.hypot(rest[:, 0] - candidates[i, 0],
                                        rest[:, 1] - candidates[i, 1]) >= min_separation
            start = i + 1
    per_side = square_grid_side(size, min_separation) if min_separation > 0 else n
    pitch = size / (per_side - 1) if per_side > 1 else 0.0
    cells = rng.choice(per_side * per_side, size=n, replace=False)
    points = lo + np.column_stack([cells % per_side, cells // per_side]) * pitch
    # A grid looser than the separation leaves room to jitter each point by up to half the
    # slack (neighbours stay ≥ min_separation apart), clipped to the square.
    jitter = (pitch - min_separation) / 2.0 if per_side > 1 else 0.0
    if jitter > 0.0:
        points = np.clip(points + rng.uniform(-jitter, jitter, (n, 2)), lo, lo + size)
    return points


def _greedy(candidates, n, min_separation, chosen):  # noqa: ANN001, ANN202
    """:func:`sample_start`'s choice among one attempt's candidates: in order, each candidate
    at least ``min_separation`` (hypot of candidate − chosen) from every one chosen before is
    chosen, until n are; returns how many (the NumPy loop's strike-outs, one at a time)."""
    count = 0
    for j in range(candidates.shape[0]):
        x = candidates[j, 0]
        y = candidates[j, 1]
        ok = True
        for q in range(count):
            c = chosen[q]
            if not math.hypot(x - candidates[c, 0], y - candidates[c, 1]) >= min_separation:
                ok = False
                break
        if ok:
            chosen[count] = j
            count += 1
            if count == n:
                return count
    return count


_greedy_kernel = _jit.jit(_greedy)
