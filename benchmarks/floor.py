"""The floor: the swarm's pymunk world stepped without the env, plus a minimal sensing pass.

:class:`FloorWorld` builds the same pymunk space as ``swarm_env.world`` from a
:class:`~swarm_env.course.Course` — obstacles as static circles and walls as segments on the
space's static body, N dynamic robot circles padded by ``max_speed·h`` (all sensor shapes, one
solver iteration) — and each controller step sets the N velocities through ``pymunk.batch`` and
calls ``space.step(h)`` ``substeps`` times. With ``sensing=True`` it also reads the positions
back and runs :class:`FloorSensor`: a minimal all-pairs six-sector pass in plain NumPy
(robots × (robots + obstacles + walls), nearest body per sector), written independently of
``swarm_env.sensors.sectors`` with the same conventions (free distance surface to surface, sector k
covers [k·2π/S, (k+1)·2π/S), a body on an edge belongs to the sector starting there).

What the env does on top of this — action parsing, saturation, contact resolution, memory,
observations, info dicts — is its overhead over the floor.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pymunk.batch as pbatch

from swarm_env.course import Course

_EDGE_EPS = 1e-9  # sector-edge tolerance, in units of sectors (as swarm_env.sensors.sectors)


class FloorSensor:
    """Minimal vectorized sector sensing: nearest body per sector for every robot.

    Args:
        obstacles: (M, 3) circles ``x, y, radius``.
        walls: (W, 4) segments ``x1, y1, x2, y2``.
        robot_radius: radius of every robot, m.
        sensor_range: detection range on the free distance, m.
        n_sectors: number of equal world-frame sectors.
    """

    def __init__(
        self,
        obstacles: np.ndarray,
        walls: np.ndarray,
        robot_radius: float,
        sensor_range: float,
        n_sectors: int = 6,
    ) -> None:
        obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
        walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
        self.n_sectors = int(n_sectors)
        self.range = float(sensor_range)
        self.radius = float(robot_radius)
        self._obs_x, self._obs_y = obstacles[:, 0].copy(), obstacles[:, 1].copy()
        self._static_reach = np.concatenate([obstacles[:, 2] + self.radius,
                                             np.full(len(walls), self.radius)])
        self._wall_ax, self._wall_ay = walls[:, 0].copy(), walls[:, 1].copy()
        self._wall_dx, self._wall_dy = walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1]
        self._wall_len2 = np.maximum(self._wall_dx**2 + self._wall_dy**2, 1e-300)
        self._ws_n = -1
        self._ws: dict[str, np.ndarray] = {}

    def _workspace(self, n: int) -> dict[str, np.ndarray]:
        """Preallocated (N, B) buffers: fresh large temporaries every call would page-fault."""
        if self._ws_n != n:
            b = n + len(self._static_reach)
            reach = np.concatenate([np.full(n, 2.0 * self.radius), self._static_reach])
            self._ws = {
                "dx": np.empty((n, b)),
                "dy": np.empty((n, b)),
                "d2": np.empty((n, b)),
                "tmp": np.empty((n, b)),
                "near": np.empty((n, b), dtype=bool),
                "reach": reach,
                "limit2": (self.range + reach + 1e-9) ** 2,
            }
            self._ws_n = n
        return self._ws

    def sense(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``distance`` (N, S) (the range if empty), ``direction`` (N, S, 2), ``present`` (N, S).

        All pairs' squared distances first; only the pairs within range get a square root, an
        angle and a sector, and a stable sort by (robot, sector, free distance) keeps the first
        of each group (ties go to the lowest body index, as an argmin would).
        """
        p = np.asarray(positions, dtype=np.float64)
        n, s, m = len(p), self.n_sectors, len(self._obs_x)
        w = self._workspace(n)
        dx, dy, d2, tmp = w["dx"], w["dy"], w["d2"], w["tmp"]
        px, py = p[:, :1], p[:, 1:]
        # (N, B) offsets robot -> nearest point of every body: robots, obstacles, walls
        np.subtract(p[:, 0], px, out=dx[:, :n])
        np.subtract(p[:, 1], py, out=dy[:, :n])
        np.subtract(self._obs_x, px, out=dx[:, n : n + m])
        np.subtract(self._obs_y, py, out=dy[:, n : n + m])
        rx, ry = px - self._wall_ax, py - self._wall_ay
        t = np.clip((rx * self._wall_dx + ry * self._wall_dy) / self._wall_len2, 0.0, 1.0)
        dx[:, n + m :] = t * self._wall_dx - rx
        dy[:, n + m :] = t * self._wall_dy - ry
        np.multiply(dx, dx, out=d2)
        np.multiply(dy, dy, out=tmp)
        d2 += tmp
        d2[np.arange(n), np.arange(n)] = np.inf  # a robot does not sense itself
        flat = np.flatnonzero(np.less_equal(d2, w["limit2"], out=w["near"]))
        row, col = np.divmod(flat, d2.shape[1])
        vx, vy = dx.reshape(-1)[flat], dy.reshape(-1)[flat]
        dist = np.sqrt(d2.reshape(-1)[flat])
        free = dist - w["reach"][col]
        keep = free <= self.range
        row, vx, vy, dist, free = (a[keep] for a in (row, vx, vy, dist, free))
        angle = np.arctan2(vy, vx)
        np.add(angle, 2.0 * np.pi, out=angle, where=angle < 0.0)
        sector = (angle * (s / (2.0 * np.pi)) + _EDGE_EPS).astype(np.intp)
        sector[sector >= s] -= s
        group = row * s + sector
        order = np.lexsort((free, group))
        g = group[order]
        first = order[np.concatenate([[True], g[1:] != g[:-1]])] if len(g) else order
        distance = np.full(n * s, self.range)
        direction = np.zeros((n * s, 2))
        present = np.zeros(n * s, dtype=bool)
        cell = group[first]
        distance[cell] = free[first]
        norm = np.maximum(dist[first], 1e-12)
        direction[cell, 0] = vx[first] / norm
        direction[cell, 1] = vy[first] / norm
        present[cell] = True
        return distance.reshape(n, s), direction.reshape(n, s, 2), present.reshape(n, s)


class FloorWorld:
    """The env's pymunk space without the env: set velocities, step, optionally sense.

    Args:
        course: the course whose obstacles and walls become static shapes.
        positions: (N, 2) starting robot centres.
        radius: robot radius, m.
        max_speed: pads the robot shapes by ``max_speed·h`` as the env does.
        dt, substeps: one :meth:`step` is ``substeps`` pymunk steps of ``dt/substeps``.
        sensing: also read the positions back and run :class:`FloorSensor` every step.
        sensor_range, n_sectors: of the sensing pass.
    """

    def __init__(
        self,
        course: Course,
        positions: np.ndarray,
        *,
        radius: float = 0.5,
        max_speed: float = 3.0,
        dt: float = 1.0,
        substeps: int = 10,
        sensing: bool = False,
        sensor_range: float = 3.0,
        n_sectors: int = 6,
    ) -> None:
        self.positions = np.array(positions, dtype=np.float64).reshape(-1, 2)
        self.n = len(self.positions)
        self.substeps = int(substeps)
        self.h = dt / self.substeps
        self.sensor = (
            FloorSensor(course.obstacles, course.walls, radius, sensor_range, n_sectors)
            if sensing
            else None
        )
        self.readings: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        space = pymunk.Space()
        space.iterations = 1
        ground = space.static_body
        for x, y, r in course.obstacles.tolist():
            circle = pymunk.Circle(ground, r, (x, y))
            circle.sensor = True
            space.add(circle)
        for x1, y1, x2, y2 in course.walls.tolist():
            segment = pymunk.Segment(ground, (x1, y1), (x2, y2), 0.0)
            segment.sensor = True
            space.add(segment)
        pad = max_speed * self.h + 1e-6
        for x, y in self.positions.tolist():
            body = pymunk.Body(1.0, math.inf)
            body.position = (x, y)
            shape = pymunk.Circle(body, radius + pad)
            shape.sensor = True
            space.add(body, shape)
        self.space = space
        # Batch records: the robots in insertion order, then the static body (kept at rest).
        self._vel = np.zeros((self.n + 1, 2))
        self._writer = pbatch.Buffer()
        self._writer.set_float_buf(self._vel.reshape(-1))
        self._reader = pbatch.Buffer()

    def step(self, velocities: np.ndarray) -> None:
        """One controller step: set the (N, 2) velocities, then ``substeps`` pymunk steps."""
        self._vel[: self.n] = velocities
        pbatch.set_space_bodies(self.space, pbatch.BodyFields.VELOCITY, self._writer)
        for _ in range(self.substeps):
            self.space.step(self.h)
        if self.sensor is not None:
            self._reader.clear()
            pbatch.get_space_bodies(self.space, pbatch.BodyFields.POSITION, self._reader)
            records = np.frombuffer(self._reader.float_buf(), dtype=np.float64)
            self.positions = records.reshape(-1, 2)[: self.n].copy()
            self.readings = self.sensor.sense(self.positions)
