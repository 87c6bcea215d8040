"""``moving_source``: the paper's course with a source that moves (Problem 3: "PSO assumes an
immutable environment").

The course, the start and the robots are those of ``obstacle_course``; only the cost field
changes with time: the cost of a position at time t is its distance to the source s(t). Costs
are measured only at a robot's own position, so with the static memory (``memory="static"``)
the stored bests go stale as the source leaves them; ``memory="decay"`` (λ =
``memory_decay``) ages them so they are replaced (:mod:`swarm_env.memory`).

============================  ==================================================================
Agents, action, observation   as ``obstacle_course`` (:mod:`swarm_env.env`); ``cost``,
                              ``personal_best_cost`` and ``global_best_cost`` are distances to
                              the source where and when each was measured
Reward (per robot)            ``progress_weight`` · (cost[k] − cost[k+1]) − ``collision_penalty``
                              on the collision step; cost[k] is the distance to s(kΔt), so a
                              source that moves away costs reward
Starting state                as ``obstacle_course``; the source at ``CourseConfig.source``,
                              which a moving source needs 1 m inside the walls (ConfigError)
Source motion                 ``source_motion`` at ``source_speed`` m/s (SourceConfig):
                              ``"static"``; ``"linear"``: drift along ``source_heading`` degrees,
                              reflected 1 m inside the walls; ``"circle"``: counter-clockwise on
                              a circle of ``source_radius`` through the start point, its centre
                              ``source_radius`` to the left (clipped 1 m inside the walls where
                              it reaches them); ``"waypoints"``: straight legs
                              between random waypoints, uniform in the square of half-side
                              ``source_radius`` around the start point (clipped 1 m inside the
                              walls), drawn from the stream ``"source_waypoints"``
                              (:func:`swarm_env.streams.source_generator` of the reset seed;
                              without a new seed it continues). At most 1000 strides a step:
                              ``source_speed``·Δt ≤ 1000 ``source_radius`` (the walls' width
                              for ``"linear"``), else a ConfigError
Termination, truncation       as ``obstacle_course`` (a collision; ``max_steps``)
Infos ``swarm``               the swarm metrics plus ``source_x``, ``source_y``,
                              ``source_distance`` (mean over the operational robots),
                              ``n_within``, ``arrival_time`` (first time ``source_distance`` ≤
                              ``arrival_radius``, 5 m; None before) — :class:`SourceMetrics`
Neutral setting               ``source_speed=0`` (any motion): every episode is the default
                              scenario's bit for bit (observations, rewards, flags, positions)
============================  ==================================================================

Version history: v0 — first version (the issue "Scenarios: the paper's open questions",
item 2).
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from swarm_env import streams
from swarm_env.config import ConfigError, SwarmConfig
from swarm_env.course import Course
from swarm_env.metrics import SourceMetrics, source_metrics
from swarm_env.scenario.obstacle_course import ObstacleCourse

__all__ = ["WAYPOINT_STREAM", "MovingSource"]

WAYPOINT_STREAM = "source_waypoints"  # the named random stream of the waypoints
WALL_MARGIN = 1.0  # the source keeps this far inside the walls, m


def _reflect(z: float, lo: float, hi: float) -> float:
    """z folded into [lo, hi] by reflection at both ends (a drift bouncing off the walls)."""
    span = hi - lo
    w = (z - lo) % (2.0 * span)
    return lo + (w if w <= span else 2.0 * span - w)


class MovingSource(ObstacleCourse):
    """The obstacle course with a moving source (see the module docstring)."""

    name = "moving_source"
    config_fields = frozenset({"source.*"})
    stream_names = (WAYPOINT_STREAM,)

    def __init__(self, config: SwarmConfig, course: Course | None = None) -> None:
        super().__init__(config, course)
        src = config.source
        self.motion = src.motion
        self.speed = float(src.speed)
        self.arrival_radius = float(src.arrival_radius)
        c = self.course
        self._start = (float(c.source[0]), float(c.source[1]))
        self._box = (c.x_min + WALL_MARGIN, c.x_max - WALL_MARGIN,
                     -c.half_height + WALL_MARGIN, c.half_height - WALL_MARGIN)
        x_lo, x_hi, y_lo, y_hi = self._box
        if self.motion != "static" and self.speed > 0.0 and not (
                x_lo <= self._start[0] <= x_hi and y_lo <= self._start[1] <= y_hi):
            # the motions keep the source in this box: a start outside it jumps into it on
            # the first step, and waypoints all clipped to one corner never move it (a hang)
            raise ConfigError(
                f"CourseConfig.source={self._start} must lie {WALL_MARGIN} m inside the walls "
                f"(x in [{x_lo}, {x_hi}], y in [{y_lo}, {y_hi}]) for source_motion="
                f"{self.motion!r}: the moving source keeps that far from them")
        heading = math.radians(float(src.heading))
        self._direction = (math.cos(heading), math.sin(heading))
        self._radius = float(src.radius)
        self._time = 0.0
        self._now = self._start  # s(_time)
        self._now_array = np.array(self._start)
        self._arrival: float | None = None
        self._stream_root: np.random.SeedSequence | None = None
        self._rng: np.random.Generator | None = None
        self._points: list[tuple[float, float]] = [self._start]
        self._times: list[float] = [0.0]  # the time the source reaches each point

    # --- the episode ----------------------------------------------------------------------
    def reset(self, rng: np.random.Generator) -> None:
        """Restart the clock and the source; a new reset seed gives new waypoints.

        The waypoints' stream is the child ``"source_waypoints"`` of the env's seed sequence
        (the one ``rng`` was built on), so it never draws from ``rng`` itself: the start
        positions are the default scenario's.
        """
        self._time = 0.0
        self._now = self._start
        self._now_array = np.array(self._start)
        self._arrival = None
        self._points = [self._start]
        self._times = [0.0]
        root = getattr(rng.bit_generator, "seed_seq", None)
        if self.motion == "waypoints" and (self._rng is None or root is not self._stream_root):
            self._stream_root = root
            self._rng = streams.source_generator(root, WAYPOINT_STREAM)

    def source(self, time: float) -> tuple[float, float]:
        """s(t): where the cost field has its minimum at ``time`` (s)."""
        if self.speed == 0.0 or time <= 0.0 or self.motion == "static":
            return self._start
        x_lo, x_hi, y_lo, y_hi = self._box
        travel = self.speed * time
        if self.motion == "linear":
            return (_reflect(self._start[0] + travel * self._direction[0], x_lo, x_hi),
                    _reflect(self._start[1] + travel * self._direction[1], y_lo, y_hi))
        if self.motion == "circle":
            r, theta = self._radius, travel / self._radius
            x = self._start[0] - r + r * math.cos(theta)
            y = self._start[1] + r * math.sin(theta)
            return (min(max(x, x_lo), x_hi), min(max(y, y_lo), y_hi))
        return self._waypoint_position(time)

    def _waypoint_position(self, time: float) -> tuple[float, float]:
        while self._times[-1] < time:  # draw legs until the source's path reaches ``time``
            self._add_waypoint()
        k = bisect.bisect_left(self._times, time)  # _times[k-1] < time <= _times[k]
        (x0, y0), (x1, y1) = self._points[k - 1], self._points[k]
        t0, t1 = self._times[k - 1], self._times[k]
        f = (time - t0) / (t1 - t0) if t1 > t0 else 1.0
        return (x0 + f * (x1 - x0), y0 + f * (y1 - y0))

    def _add_waypoint(self) -> None:
        if self._rng is None:  # a source() query before any reset: the unseeded stream
            self._rng = streams.source_generator(None, WAYPOINT_STREAM)
        x_lo, x_hi, y_lo, y_hi = self._box
        r, (sx, sy) = self._radius, self._start
        u = self._rng.uniform(-r, r, 2)
        point = (min(max(sx + float(u[0]), x_lo), x_hi), min(max(sy + float(u[1]), y_lo), y_hi))
        last = self._points[-1]
        leg = math.hypot(point[0] - last[0], point[1] - last[1])
        self._points.append(point)
        self._times.append(self._times[-1] + leg / self.speed)

    # --- the cost field and the metrics -----------------------------------------------------
    def cost(self, positions: np.ndarray, time: float) -> np.ndarray:
        """The distance of each position to the source at ``time`` (the course's formula)."""
        self._time = float(time)
        now = self.source(time)
        if now != self._now:
            self._now, self._now_array = now, np.array(now)
        d = np.asarray(positions, dtype=np.float64) - self._now_array
        return np.hypot(d[..., 0], d[..., 1])

    def metrics(self, positions: np.ndarray, active: np.ndarray) -> SourceMetrics:
        """The swarm metrics (eq. 42) plus the distance to the source now and the arrival time
        (at the time of the last :meth:`cost` call, the env's current step)."""
        m = source_metrics(positions, active, self.course, self._now, self.arrival_radius,
                           self._arrival, self._time)
        self._arrival = m.arrival_time
        return m

    def describe(self) -> dict[str, object]:
        src = self.config.source
        return {"name": self.name, "source_motion": src.motion, "source_speed": src.speed,
                "source_heading": src.heading, "source_radius": src.radius}
