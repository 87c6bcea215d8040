"""The range sensor: six world-frame sectors, closest body each (Section 5.1, SPEC section 7).

Each robot splits its surroundings into ``n_sectors`` equal world-frame sectors, sector k
covering directions [k·2π/S, (k+1)·2π/S) counter-clockwise from +x. Every body — obstacle,
other robot (active or disabled) or wall — lies in the sector that holds the direction from the
robot's centre to the body's nearest point (a circle's centre; a wall's perpendicular foot),
and counts when its free distance (surface to surface, 0 at contact) is at most the range. A
direction on a sector edge (to within 1e-9 of a sector's width) belongs to the sector that
starts there.
Each sector reports its closest body only:

==========  ============  =====================================================================
field       shape         meaning
==========  ============  =====================================================================
distance    (N, S)        free distance s to the sector's closest body; the range if empty
direction   (N, S, 2)     unit vector from the robot toward that body; (0, 0) if empty
present     (N, S)        whether the sector holds a body within range
body        (N, S)        which body: robots 0..N−1, obstacles N.., walls after; −1 if empty
==========  ============  =====================================================================
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from swarm_env import _jit
from swarm_env.layout import Field
from swarm_env.sensors.base import Sensor, _noise_level

if TYPE_CHECKING:
    from swarm_env.env import SwarmEnv

# the kinds (random stream names) of the range noise and the sector dropout
RANGE_NOISE, DROPOUT = "range_noise", "dropout"
_EDGE_EPS = 1e-9  # sector-edge tolerance, in units of sectors
_DENSE_ROBOTS = 48  # up to this many robots every robot pair is a candidate; beyond, a grid
_DENSE_PAIRS = 2000  # robots × (robots + obstacles) up to which the dense pass is used
_KERNEL_ROBOTS = 512  # with numba, the compiled dense pass up to this many robots


@dataclass(frozen=True)
class SectorReadings:
    """One sensing pass for the whole swarm (see the module docstring for the fields)."""

    distance: np.ndarray
    direction: np.ndarray
    present: np.ndarray
    body: np.ndarray


class SectorScanner:
    """Computes :class:`SectorReadings` for a fixed course; positions change every call.

    Args:
        obstacles: (M, 3) circles ``x, y, radius``.
        walls: (W, 4) segments ``x1, y1, x2, y2``.
        robot_radius: radius of every robot, m.
        sensor_range: detection range on the free distance, m.
        n_sectors: number of equal angular sectors.
        bounds: ``(x_min, x_max, y_min, y_max)`` the robots stay in (default: the walls' and
            obstacles' bounding box), the extent of the static obstacle grid.
    """

    def __init__(
        self,
        obstacles: np.ndarray,
        walls: np.ndarray,
        robot_radius: float,
        sensor_range: float,
        n_sectors: int,
        bounds: tuple[float, float, float, float] | None = None,
    ) -> None:
        self.obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
        self.walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
        self.radius = float(robot_radius)
        self.range = float(sensor_range)
        self.n_sectors = int(n_sectors)
        self._wall_a = np.ascontiguousarray(self.walls[:, :2])
        self._wall_d = np.ascontiguousarray(self.walls[:, 2:] - self.walls[:, :2])
        self._wall_len2 = np.maximum((self._wall_d**2).sum(axis=1), 1e-300)
        self._wall_keys = np.arange(len(self.walls))[None, :]
        self._build_obstacle_grid(bounds)
        # Robot grid of the compiled pass for large swarms: a side of at least the farthest
        # centre distance sensed (range + 2·radius), with slack for the cells' rounding.
        self._robot_cell = (self.range + 2.0 * self.radius) * (1.0 + 1e-9) + 1e-9

    def _offsets(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Offsets robot → nearest point of each body (N, B, 2), free distances (N, B) and the
        bodies' keys (N, B), over every body: the other robots, the obstacles, the walls."""
        n = len(positions)
        p = positions[:, None, :]
        keys = np.broadcast_to(np.arange(len(self.obstacles)), (n, len(self.obstacles)))
        obs = np.broadcast_to(self.obstacles, (n, *self.obstacles.shape))
        d_obs = obs[..., :2] - p
        free_obs = np.hypot(d_obs[..., 0], d_obs[..., 1]) - self.radius - obs[..., 2]
        # other robots (a robot never senses itself)
        d_rob = positions[None, :, :] - p
        free_rob = np.hypot(d_rob[..., 0], d_rob[..., 1]) - 2.0 * self.radius
        free_rob[np.arange(n), np.arange(n)] = np.inf
        # walls: the nearest point of each segment
        rel = p - self._wall_a[None]
        t = np.clip((rel * self._wall_d[None]).sum(axis=2) / self._wall_len2, 0.0, 1.0)
        d_wall = self._wall_a[None] + t[..., None] * self._wall_d[None] - p
        free_wall = np.hypot(d_wall[..., 0], d_wall[..., 1]) - self.radius
        offsets = np.concatenate([d_rob, d_obs, d_wall], axis=1)
        free = np.concatenate([free_rob, free_obs, free_wall], axis=1)
        walls = np.broadcast_to(self._wall_keys + n + len(self.obstacles), (n, len(self.walls)))
        body = np.concatenate([np.broadcast_to(np.arange(n), (n, n)), keys + n, walls], axis=1)
        return offsets, free, body

    def free_distances(self, positions: np.ndarray) -> np.ndarray:
        """(N, B) free distance of every robot to every body, ignoring range and sectors."""
        return self._offsets(np.asarray(positions, dtype=np.float64))[1]

    # --- candidate pairs -------------------------------------------------------------------
    def _build_obstacle_grid(self, bounds: tuple[float, float, float, float] | None) -> None:
        """Static index: for each grid cell, the obstacles a robot in it can sense.

        Cells are squares of side ``reach`` = range + robot radius + largest obstacle radius;
        an obstacle is listed for a cell when its centre lies within ``reach`` of the cell's
        rectangle, so no obstacle within range of a robot in the cell is ever left out.
        """
        o = self.obstacles
        r_max = float(o[:, 2].max()) if len(o) else 0.0
        reach = self.range + self.radius + r_max
        if bounds is None:
            pts = np.concatenate([o[:, :2], self.walls[:, :2], self.walls[:, 2:]])
            bounds = (pts[:, 0].min(), pts[:, 0].max(), pts[:, 1].min(), pts[:, 1].max())
        x0, x1, y0, y1 = bounds
        self._cell = reach
        self._origin = np.array([x0, y0], dtype=np.float64)
        self._nx = max(1, int(np.ceil((x1 - x0) / reach)))
        self._ny = max(1, int(np.ceil((y1 - y0) / reach)))
        ix, iy = np.meshgrid(np.arange(self._nx), np.arange(self._ny), indexing="ij")
        lo = self._origin + np.stack([ix.ravel(), iy.ravel()], axis=1) * reach  # (C, 2)
        hi = lo + reach
        gap = np.maximum(np.maximum(lo[:, None] - o[None, :, :2], o[None, :, :2] - hi[:, None]), 0)
        near = np.hypot(gap[..., 0], gap[..., 1]) <= reach  # (C, M)
        counts = near.sum(axis=1)
        self._cand_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.intp)
        self._cand_index = np.nonzero(near)[1].astype(np.intp)  # row-major: grouped by cell
        # The same lists padded to one width for the dense pass; the pad is a dummy obstacle
        # (index M) far outside any range, so it never wins a sector.
        width = max(1, int(counts.max()) if len(counts) else 1)
        table = np.full((len(counts), width), len(o), dtype=np.intp)
        for c in range(len(counts)):
            a, b = self._cand_start[c], self._cand_start[c + 1]
            table[c, : b - a] = self._cand_index[a:b]
        self._cand_table = table
        self._cell_max = np.array([self._nx - 1, self._ny - 1])
        self._buffers: dict[int, dict[str, np.ndarray]] = {}
        self._obstacles_padded = np.vstack([o, [[1e12, 1e12, 0.0]]])

    def _cells(self, positions: np.ndarray) -> np.ndarray:
        cell = np.floor((positions - self._origin) / self._cell).astype(np.intp)
        return np.minimum(np.maximum(cell, 0), self._cell_max)

    def _dense_buffers(self, n: int) -> dict[str, np.ndarray]:
        """Reused arrays of the dense pass for n robots: columns robots | obstacles | walls."""
        buffers = self._buffers.get(n)
        if buffers is None:
            k, w, m = self._cand_table.shape[1], len(self.walls), len(self.obstacles)
            b = n + k + w
            body = np.empty((n, b), dtype=np.intp)
            body[:, :n] = np.arange(n)
            body[:, n + k:] = np.arange(w) + n + m
            buffers = {
                "offsets": np.empty((n, b, 2)),
                "free": np.empty((n, b)),
                "body": body,
                "diag": (np.arange(n), np.arange(n)),
                "t": np.empty((n, w)),
            }
            self._buffers = {n: buffers}  # one swarm size at a time
        return buffers

    def _offsets_grid(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`_offsets`, with the obstacles the static grid lists for each robot's cell
        (padded with a far-away dummy), written into reused buffers."""
        n = len(positions)
        buf = self._dense_buffers(n)
        k = self._cand_table.shape[1]
        offsets, free, body = buf["offsets"], buf["free"], buf["body"]
        p = positions[:, None, :]
        # other robots (a robot never senses itself)
        d_rob = offsets[:, :n]
        np.subtract(positions[None, :, :], p, out=d_rob)
        f_rob = free[:, :n]
        np.hypot(d_rob[..., 0], d_rob[..., 1], out=f_rob)
        f_rob -= 2.0 * self.radius
        f_rob[buf["diag"]] = np.inf
        # obstacles listed for the robot's cell
        cell = self._cells(positions)
        keys = self._cand_table[cell[:, 0] * self._ny + cell[:, 1]]  # (N, K)
        obs = self._obstacles_padded[keys]
        d_obs = offsets[:, n:n + k]
        np.subtract(obs[..., :2], p, out=d_obs)
        f_obs = free[:, n:n + k]
        np.hypot(d_obs[..., 0], d_obs[..., 1], out=f_obs)
        f_obs -= self.radius
        f_obs -= obs[..., 2]
        body[:, n:n + k] = keys
        body[:, n:n + k] += n
        # walls: the nearest point of each segment
        rel = p - self._wall_a[None]
        t = buf["t"]
        np.divide((rel * self._wall_d[None]).sum(axis=2), self._wall_len2, out=t)
        np.minimum(np.maximum(t, 0.0, out=t), 1.0, out=t)
        d_wall = offsets[:, n + k:]
        np.subtract(self._wall_a[None] + t[..., None] * self._wall_d[None], p, out=d_wall)
        f_wall = free[:, n + k:]
        np.hypot(d_wall[..., 0], d_wall[..., 1], out=f_wall)
        f_wall -= self.radius
        return offsets, free, body

    @staticmethod
    def _expand(owner: np.ndarray, start: np.ndarray, count: np.ndarray) -> tuple[np.ndarray,
                                                                                  np.ndarray]:
        """Flatten ranges [start, start + count) per owner into (owner, position) pairs."""
        total = int(count.sum())
        rows = np.repeat(owner, count)
        first = np.cumsum(count) - count
        pos = np.arange(total) - np.repeat(first, count) + np.repeat(start, count)
        return rows, pos

    def _robot_pairs(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ordered robot pairs (i, j), i ≠ j, that may be within range of each other."""
        n = len(positions)
        if n <= _DENSE_ROBOTS:
            i, j = np.divmod(np.arange(n * n), n)
            keep = i != j
            return i[keep], j[keep]
        # the compiled scan's cell (a hair wider than range + 2r), so a pair exactly at range
        # lands in neighbouring cells as it does there
        cell = np.floor((positions - positions.min(axis=0)) / self._robot_cell).astype(np.intp)
        ny = int(cell[:, 1].max()) + 3
        ids = (cell[:, 0] + 1) * ny + (cell[:, 1] + 1)
        order = np.argsort(ids, kind="stable")
        sorted_ids = ids[order]
        rows, cols = [], []
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                target = ids + dx * ny + dy
                start = np.searchsorted(sorted_ids, target, side="left")
                stop = np.searchsorted(sorted_ids, target, side="right")
                r, pos = self._expand(np.arange(n), start, stop - start)
                rows.append(r)
                cols.append(order[pos])
        i, j = np.concatenate(rows), np.concatenate(cols)
        keep = i != j
        return i[keep], j[keep]

    def sense(self, positions: np.ndarray) -> SectorReadings:
        """Sector readings of every robot at ``positions`` (N, 2).

        Small swarms take a dense pass over every (robot, body) pair; larger ones a sparse
        pass over candidate pairs from spatial grids. Both keep, per (robot, sector), the
        closest body within range, ties to the lowest body index, and give identical readings.
        """
        positions = np.asarray(positions, dtype=np.float64)
        n = len(positions)
        if _sense_kernel is not None and n <= _KERNEL_ROBOTS:
            return self._sense_kernel(positions)
        if n * (n + len(self.obstacles)) <= _DENSE_PAIRS:
            return self._sense_dense(positions)
        return self._sense_sparse(positions)

    def _every_robot(self, n: int) -> np.ndarray:
        """(n,) all True: the compiled pass scans every robot (cached per swarm size)."""
        rows = self.__dict__.get("_all_rows")
        if rows is None or len(rows) != n:
            rows = self._all_rows = np.ones(n, dtype=np.bool_)
        return rows

    def _sense_kernel(self, positions: np.ndarray) -> SectorReadings:
        """The dense pass compiled (:func:`_sense_dense`); the same readings."""
        n, s = len(positions), self.n_sectors
        distance = np.empty((n, s))
        direction = np.empty((n, s, 2))
        present = np.empty((n, s), dtype=bool)
        body = np.empty((n, s), dtype=np.intp)
        _sense_kernel(
            np.ascontiguousarray(positions), self._cand_table, self._obstacles_padded,
            self._wall_a, self._wall_d, self._wall_len2, self._origin, self._cell,
            int(self._cell_max[0]), int(self._cell_max[1]), self._ny, len(self.obstacles),
            self.radius, self.range, s, _EDGE_EPS,
            self._robot_cell if n > _DENSE_ROBOTS else 0.0, self._every_robot(n), distance,
            direction, present, body,
        )
        return SectorReadings(distance=distance, direction=direction, present=present,
                              body=body)

    def _sense_dense(self, positions: np.ndarray) -> SectorReadings:
        n, s = len(positions), self.n_sectors
        offsets, free, bodies = self._offsets_grid(positions)
        sector = _sector_index(offsets[..., 1], offsets[..., 0], s)
        key = np.where(free <= self.range, free, np.inf)
        # (N, B, S): each body's distance in its own sector, inf elsewhere; argmin per sector.
        per_sector = np.where(sector[..., None] == np.arange(s), key[..., None], np.inf)
        closest = per_sector.argmin(axis=1)
        distance = per_sector.min(axis=1)
        present = distance < np.inf
        rows = np.arange(n)[:, None]
        vec = offsets[rows, closest]
        norm = np.hypot(vec[..., 0], vec[..., 1])
        direction = np.where(present[..., None], vec / np.maximum(norm, 1e-12)[..., None], 0.0)
        return SectorReadings(
            distance=np.where(present, distance, self.range),
            direction=direction,
            present=present,
            body=np.where(present, bodies[rows, closest], -1),
        )

    def _sense_sparse(self, positions: np.ndarray) -> SectorReadings:
        """Candidate pairs only: every robot pair (a grid beyond 48 robots), the obstacles the
        static grid lists for each robot's cell, and every wall."""
        n, s = len(positions), self.n_sectors
        m = len(self.obstacles)
        # robots
        ri, rj = self._robot_pairs(positions)
        d_rob = positions[rj] - positions[ri]
        free_rob = np.hypot(d_rob[:, 0], d_rob[:, 1]) - 2.0 * self.radius
        # obstacles listed for each robot's cell
        cell = self._cells(positions)
        flat = cell[:, 0] * self._ny + cell[:, 1]
        start = self._cand_start[flat]
        oi, pos = self._expand(np.arange(n), start, self._cand_start[flat + 1] - start)
        ok = self._cand_index[pos]
        d_obs = self.obstacles[ok, :2] - positions[oi]
        free_obs = np.hypot(d_obs[:, 0], d_obs[:, 1]) - self.radius - self.obstacles[ok, 2]
        # walls: the nearest point of each segment
        p = positions[:, None, :]
        rel = p - self._wall_a[None]
        t = np.clip((rel * self._wall_d[None]).sum(axis=2) / self._wall_len2, 0.0, 1.0)
        d_wall = (self._wall_a[None] + t[..., None] * self._wall_d[None] - p).reshape(-1, 2)
        free_wall = np.hypot(d_wall[:, 0], d_wall[:, 1]) - self.radius
        w = len(self.walls)
        wi = np.repeat(np.arange(n), w)
        wk = np.tile(np.arange(w), n) + n + m

        owner = np.concatenate([ri, oi, wi])
        body = np.concatenate([rj, ok + n, wk])
        offset = np.concatenate([d_rob, d_obs, d_wall])
        free = np.concatenate([free_rob, free_obs, free_wall])
        inside = free <= self.range
        owner, body, offset, free = owner[inside], body[inside], offset[inside], free[inside]
        # A direction within 1e-9 of a sector's first edge belongs to that sector, whatever
        # the rounding of atan2 (so a body at exactly 60° is in sector 1, not 0).
        sector = _sector_index(offset[:, 1], offset[:, 0], s)
        slot = owner * s + sector
        order = np.lexsort((body, free, slot))
        slot_sorted = slot[order]
        first = np.ones(len(order), dtype=bool)
        first[1:] = slot_sorted[1:] != slot_sorted[:-1]
        win = order[first]
        where = slot[win]

        distance = np.full(n * s, self.range)
        distance[where] = free[win]
        present = np.zeros(n * s, dtype=bool)
        present[where] = True
        closest = np.full(n * s, -1, dtype=np.intp)
        closest[where] = body[win]
        direction = np.zeros((n * s, 2))
        vec = offset[win]
        norm = np.hypot(vec[:, 0], vec[:, 1])
        direction[where] = vec / np.maximum(norm, 1e-12)[:, None]
        return SectorReadings(
            distance=distance.reshape(n, s),
            direction=direction.reshape(n, s, 2),
            present=present.reshape(n, s),
            body=closest.reshape(n, s),
        )


def _sector_index(dy: np.ndarray, dx: np.ndarray, n_sectors: int) -> np.ndarray:
    """The sector of each direction (dx, dy), as the compiled scan (:func:`_offer`) files it:
    ``int(atan2 % 2π · S/2π + 1e-9) % S``. NumPy's SIMD arctan2 differs from the C library's
    atan2 (``math.atan2``, what numba compiles) by an ulp in ~7 % of inputs, which moves a
    direction within an ulp of the (shifted) edge into the next sector: those within 1e-12 of
    an edge are filed again with ``math.atan2``, so both paths give the same readings."""
    per_radian = n_sectors / (2.0 * np.pi)
    scaled = (np.arctan2(dy, dx) % (2.0 * np.pi)) * per_radian + _EDGE_EPS
    near = np.flatnonzero(np.abs(scaled - np.rint(scaled)) < 1e-12)
    if len(near):
        flat, ys, xs = scaled.reshape(-1), dy.reshape(-1), dx.reshape(-1)
        for q in near.tolist():
            flat[q] = math.atan2(float(ys[q]), float(xs[q])) % (2.0 * np.pi) * per_radian \
                + _EDGE_EPS
    return scaled.astype(np.intp) % n_sectors


def _offer(i, dx, dy, sub1, sub2, key, sensor_range, scale, n_sectors, edge_eps, distance,
           body, best_dx, best_dy):  # noqa: ANN001, ANN202
    """Body ``key`` at offset (dx, dy), free distance (hypot(dx, dy) − ``sub1``) − ``sub2``,
    for robot i: it takes its sector if in range and closer than the sector's body so far (on
    a tie, the lower key: the first column of the NumPy pass, whatever order the candidates
    come in). A body certainly out of range by the rough distance √(dx² + dy²) (within 1e-12
    relative of hypot's) is dropped before the exact hypot and atan2: the same readings."""
    rough = (math.sqrt(dx * dx + dy * dy) - sub1) - sub2
    if rough > sensor_range + 1e-12 * (abs(rough) + sub1 + sub2 + 1.0):
        return
    free = (math.hypot(dx, dy) - sub1) - sub2
    if not free <= sensor_range:
        return
    angle = math.atan2(dy, dx)
    if angle < 0.0:  # Python's % (2π) on atan2's (−π, π]: one rounded addition, −0.0 kept
        angle += 2.0 * np.pi  # (its sector is the same as +0.0's)
    sector = int(angle * scale + edge_eps) % n_sectors
    if free < distance[i, sector] or (free == distance[i, sector] and key < body[i, sector]):
        distance[i, sector] = free
        body[i, sector] = key
        best_dx[sector] = dx
        best_dy[sector] = dy


def _robot_grid(positions, cell):  # noqa: ANN001, ANN202
    """Robots bucketed in square cells of side ``cell`` over their bounding box (a counting
    sort): (nx, ny, start, order, cx, cy) — the robots of cell c = x·ny + y are
    ``order[start[c]:start[c + 1]]``, in index order. One cell holds them all when ``cell``
    is not positive (all pairs) or the box would need too many cells."""
    n = positions.shape[0]
    cx = np.zeros(n, dtype=np.int64)
    cy = np.zeros(n, dtype=np.int64)
    nx = ny = 1
    if cell > 0.0 and n > 1:
        x0 = positions[:, 0].min()
        y0 = positions[:, 1].min()
        nx = int((positions[:, 0].max() - x0) / cell) + 1
        ny = int((positions[:, 1].max() - y0) / cell) + 1
        if nx * ny > 16 * n + 64:  # robots spread far apart: all pairs instead
            nx = ny = 1
        else:
            for j in range(n):
                cx[j] = int((positions[j, 0] - x0) / cell)
                cy[j] = int((positions[j, 1] - y0) / cell)
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    for j in range(n):
        start[cx[j] * ny + cy[j] + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for j in range(n):
        c = cx[j] * ny + cy[j]
        order[fill[c]] = j
        fill[c] += 1
    return nx, ny, start, order, cx, cy


def _sense_dense(positions, cand_table, obstacles, wall_a, wall_d, wall_len2, origin,
                        cell, cell_max_x, cell_max_y, ny, n_obstacles, radius, sensor_range,
                        n_sectors, edge_eps, robot_cell, sensing, distance, direction,
                        present, body):  # noqa: ANN001
    """The dense pass: every other robot, the obstacles the static grid lists for the robot's
    cell, every wall. With ``robot_cell`` > 0 (large swarms) the other robots come from a grid
    of that side (≥ the farthest sensed centre distance, range + 2·radius) instead of all.
    Only the robots i with ``sensing[i]`` are scanned (every robot stays a body); the other
    rows of the outputs are left as they were (the single env scans them all)."""
    n = positions.shape[0]
    k = cand_table.shape[1]
    w = wall_a.shape[0]
    scale = n_sectors / (2.0 * np.pi)
    gridded = robot_cell > 0.0 and n > 1  # else every other robot, in index order
    if gridded:
        grid_nx, grid_ny, start, order, gcx, gcy = _robot_grid(positions, robot_cell)
    best_dx = np.zeros(n_sectors)
    best_dy = np.zeros(n_sectors)
    for i in range(n):
        if not sensing[i]:
            continue
        px = positions[i, 0]
        py = positions[i, 1]
        for s in range(n_sectors):
            distance[i, s] = np.inf
            body[i, s] = -1
            direction[i, s, 0] = 0.0
            direction[i, s, 1] = 0.0
            best_dx[s] = 0.0
            best_dy[s] = 0.0
        if not gridded:
            for j in range(n):
                if j == i:
                    continue
                dx = positions[j, 0] - px
                dy = positions[j, 1] - py
                _offer(i, dx, dy, 2.0 * radius, 0.0, j, sensor_range, scale, n_sectors,
                       edge_eps, distance, body, best_dx, best_dy)
        else:
            for gx in range(max(gcx[i] - 1, 0), min(gcx[i] + 2, grid_nx)):
                for gy in range(max(gcy[i] - 1, 0), min(gcy[i] + 2, grid_ny)):
                    c = gx * grid_ny + gy
                    for q in range(start[c], start[c + 1]):
                        j = order[q]
                        if j == i:
                            continue
                        dx = positions[j, 0] - px
                        dy = positions[j, 1] - py
                        _offer(i, dx, dy, 2.0 * radius, 0.0, j, sensor_range, scale,
                               n_sectors, edge_eps, distance, body, best_dx, best_dy)
        cx = int(math.floor((px - origin[0]) / cell))
        cy = int(math.floor((py - origin[1]) / cell))
        row = min(max(cx, 0), cell_max_x) * ny + min(max(cy, 0), cell_max_y)
        for col in range(k):
            o = cand_table[row, col]
            dx = obstacles[o, 0] - px
            dy = obstacles[o, 1] - py
            _offer(i, dx, dy, radius, obstacles[o, 2], n + o, sensor_range, scale,
                   n_sectors, edge_eps, distance, body, best_dx, best_dy)
        for j in range(w):
            t = ((px - wall_a[j, 0]) * wall_d[j, 0]
                 + (py - wall_a[j, 1]) * wall_d[j, 1]) / wall_len2[j]
            t = min(max(t, 0.0), 1.0)
            dx = (wall_a[j, 0] + t * wall_d[j, 0]) - px
            dy = (wall_a[j, 1] + t * wall_d[j, 1]) - py
            _offer(i, dx, dy, radius, 0.0, n + n_obstacles + j, sensor_range, scale,
                   n_sectors, edge_eps, distance, body, best_dx, best_dy)
        for s in range(n_sectors):
            if distance[i, s] < np.inf:
                present[i, s] = True
                norm = max(math.hypot(best_dx[s], best_dy[s]), 1e-12)
                direction[i, s, 0] = best_dx[s] / norm
                direction[i, s, 1] = best_dy[s] / norm
            else:
                present[i, s] = False
                distance[i, s] = sensor_range


_offer = _jit.jit(_offer, inline=True) or _offer
_robot_grid = _jit.jit(_robot_grid) or _robot_grid
_sense_kernel = _jit.jit(_sense_dense)


def _robot_sectors(positions, active, radius, sensor_range, n_sectors, edge_eps, none,
                   out):  # noqa: ANN001, ANN202
    """``out[i, k]``: the free distance from robot i to the closest *active* robot whose
    centre direction lies in sector k, within range; ``none`` (inf, or the range) if none.
    Each pair's offset, free distance, angle and sector are computed as the scanner's
    :func:`_offer` does, so a robot that is a sector's closest body reads the same distance
    in both."""
    n = positions.shape[0]
    scale = n_sectors / (2.0 * np.pi)
    for i in range(n):
        for k in range(n_sectors):
            out[i, k] = np.inf
        px = positions[i, 0]
        py = positions[i, 1]
        for j in range(n):
            if j == i or not active[j]:
                continue
            dx = positions[j, 0] - px
            dy = positions[j, 1] - py
            free = np.hypot(dx, dy) - 2.0 * radius  # C hypot, as compiled
            if not free <= sensor_range:
                continue
            angle = math.atan2(dy, dx) % (2.0 * np.pi)
            sector = int(angle * scale + edge_eps) % n_sectors
            if free < out[i, sector]:
                out[i, sector] = free
        for k in range(n_sectors):
            if out[i, k] == np.inf:
                out[i, k] = none


_robot_sectors_kernel = _jit.jit(_robot_sectors)


def corrupt_readings(rd: SectorReadings, robot: np.ndarray | None, sensor_range: float,
                     noise: np.ndarray | None, lost: np.ndarray | None
                     ) -> tuple[SectorReadings, np.ndarray | None]:
    """The exact readings ``rd`` with the sensing faults of :class:`SectorRangeSensor`: the
    range noise ``noise`` (None: off) added to the present sectors and clipped to
    [0, range], then the sectors where ``lost`` (None: off) is True and a body is present read
    as empty (the range, direction 0, body −1). The robot field ``robot`` (inf where no robot)
    takes the same noise and loses the same sectors, then reads the range where none. One
    arithmetic for the sensor (its draws) and the batched env's NumPy path (each env's)."""
    distance, direction, present, body = rd.distance, rd.direction, rd.present, rd.body
    if noise is not None:
        distance = np.where(present, np.clip(distance + noise, 0.0, sensor_range), distance)
        if robot is not None:
            robot = np.where(np.isfinite(robot), np.clip(robot + noise, 0.0, sensor_range),
                             robot)
    if lost is not None:
        lost = lost & present
        distance = np.where(lost, sensor_range, distance)
        direction = np.where(lost[..., None], 0.0, direction)
        present = present & ~lost
        body = np.where(lost, -1, body)
        if robot is not None:
            robot = np.where(lost, np.inf, robot)
    if robot is not None:
        robot = np.where(np.isfinite(robot), robot, sensor_range)
    return (SectorReadings(distance=distance, direction=direction, present=present,
                           body=body), robot)


class SectorRangeSensor(Sensor):
    """The paper's range sensor as observation fields (S = ``n_sectors``):

    ====================  =====  ==============================================================
    field                 size   meaning
    ====================  =====  ==============================================================
    sector_distance       S      free distance to the closest body per sector; the range if empty
    sector_direction      2S     unit vector toward that body per sector (x, y); 0 if empty
    sector_present        S      1 if the sector holds a body within range, else 0
    ====================  =====  ==============================================================

    and the group ``sectors`` (the three blocks). With ``robot_ranges=True`` one more field
    follows them (off by default: the layout and every episode are then exactly as without it):

    =====================  =====  =============================================================
    sector_robot_distance  S      free distance to the closest *active* (moving) robot per
                                  sector, m; the range if none. Beside sector_distance (the
                                  closest body of any kind) it tells a robot from a static body
                                  (obstacle, wall, disabled robot): the sector's closest body is
                                  static when sector_distance < sector_robot_distance
    =====================  =====  =============================================================

    The last readings the robots saw are kept as :attr:`readings` (with the body each sector
    saw), the exact scan they came from as :attr:`exact_readings`, and the robot field as
    :attr:`robot_readings` (None when off).

    Imperfect sensing (the paper's α exists to absorb measurement error, Section 4.1), applied
    after the exact scan, in this order, each kind drawn from its own child of this sensor's
    stream (:meth:`~swarm_env.sensors.Sensor.kind_rng`), one draw per robot and sector every
    step whatever the world holds:

    ==================  =========  ==============================================================
    option              default    effect
    ==================  =========  ==============================================================
    ``range_noise``     0 (off)    σ in m: a sector holding a body reads s + N(0, σ²), clipped
                                   to [0, range]; an empty sector still reads the range (no
                                   phantom bodies); the direction stays exact. Kind
                                   ``range_noise``
    ``sector_dropout``  0 (off)    probability that a sector's reading is lost this step: it
                                   reads empty (the range, direction 0, not present, body −1),
                                   as if nothing were there. Kind ``dropout``
    ==================  =========  ==============================================================

    At 0 a kind draws nothing, so the default episodes are reproduced bit for bit, at the
    noiseless cost. The robot field takes the same corruption as its sector's reading (the
    same noise draw; a lost sector reads the range in both), so a robot that is the sector's
    closest body still reads the same in both fields.

    Args:
        range: detection range on the free distance, m (default 3).
        n_sectors: equal world-frame sectors (default 6).
        range_noise: σ of the range noise, m (default 0).
        sector_dropout: per-sector dropout probability (default 0).
        robot_ranges: add the ``sector_robot_distance`` field (default False).
    """

    name = "sectors"
    groups = {"sectors": ("sector_distance", "sector_direction", "sector_present")}

    def __init__(self, range: float = 3.0, n_sectors: int = 6,  # noqa: A002
                 range_noise: float = 0.0, sector_dropout: float = 0.0,
                 robot_ranges: bool = False) -> None:
        if isinstance(range, bool) or not (isinstance(range, numbers.Real)
                                           and math.isfinite(range) and range > 0):
            raise ValueError(f"SectorRangeSensor.range must be a number > 0, got {range!r}")
        if isinstance(n_sectors, bool) or not isinstance(n_sectors, numbers.Integral) \
                or n_sectors < 1:
            raise ValueError(f"SectorRangeSensor.n_sectors must be an integer >= 1, "
                             f"got {n_sectors!r}")
        self.range = float(range)
        self.n_sectors = int(n_sectors)
        self.range_noise = _noise_level("SectorRangeSensor.range_noise", range_noise)
        self.sector_dropout = _noise_level("SectorRangeSensor.sector_dropout", sector_dropout,
                                           probability=True)
        if not isinstance(robot_ranges, bool):
            raise ValueError(f"SectorRangeSensor.robot_ranges must be True or False, "
                             f"got {robot_ranges!r}")
        self.robot_ranges = robot_ranges
        s = self.n_sectors
        self._fields = (
            Field("sector_distance", s, "free distance to the closest body per sector, m"),
            Field("sector_direction", 2 * s, "unit vector toward that body per sector"),
            Field("sector_present", s, "1 if the sector holds a body within range"),
        )
        if robot_ranges:
            self._fields += (Field("sector_robot_distance", s, "free distance to the closest "
                                   "active robot per sector, m; the range if none"),)
        self.scanner: SectorScanner | None = None
        self.readings: SectorReadings | None = None
        self.exact_readings: SectorReadings | None = None
        self.robot_readings: np.ndarray | None = None

    @property
    def fields(self) -> tuple[Field, ...]:
        return self._fields

    def describe(self) -> dict[str, Any]:
        out: dict[str, Any] = {"range": self.range, "n_sectors": self.n_sectors}
        if self.range_noise or self.sector_dropout:
            out.update(range_noise=self.range_noise, sector_dropout=self.sector_dropout)
        if self.robot_ranges:
            out["robot_ranges"] = True
        return out

    def attach(self, env: SwarmEnv) -> None:
        self.scanner = SectorScanner(env.course.obstacles, env.course.walls,
                                     env.config.robot.radius, self.range, self.n_sectors)

    def measure(self, env: SwarmEnv, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        rd = self.scanner.sense(env.world.positions)
        self.exact_readings = rd
        noisy = self.range_noise > 0.0 or self.sector_dropout > 0.0
        robot = None
        if self.robot_ranges:  # inf marks "no robot" for the corruption, else the range
            robot = self.robot_distances(env.world.positions, env.world.active,
                                         none=np.inf if noisy else self.range)
        if noisy:
            shape = rd.distance.shape
            noise = (self.kind_rng(rng, RANGE_NOISE).normal(0.0, self.range_noise, shape)
                     if self.range_noise > 0.0 else None)
            lost = (self.kind_rng(rng, DROPOUT).random(shape) < self.sector_dropout
                    if self.sector_dropout > 0.0 else None)
            rd, robot = corrupt_readings(rd, robot, self.range, noise, lost)
        self.readings = rd
        n = len(rd.distance)
        blocks = (rd.distance, rd.direction.reshape(n, -1), rd.present.astype(np.float64))
        if robot is None:
            return blocks
        self.robot_readings = robot
        return (*blocks, robot)

    def robot_distances(self, positions: np.ndarray, active: np.ndarray,
                        none: float = np.inf) -> np.ndarray:
        """(N, S) exact free distance to the closest active robot per sector within range,
        ``none`` where there is none: the ``sector_robot_distance`` field before noise."""
        positions = np.ascontiguousarray(positions, dtype=np.float64)
        out = np.empty((len(positions), self.n_sectors))
        (_robot_sectors_kernel or _robot_sectors)(
            positions, np.ascontiguousarray(active, dtype=np.bool_), self.scanner.radius,
            self.range, self.n_sectors, _EDGE_EPS, float(none), out)
        return out
