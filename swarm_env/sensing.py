"""Six-sector range sensing, vectorized over robots (Section 5.1, SPEC section 7).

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

from dataclasses import dataclass

import numpy as np

_EDGE_EPS = 1e-9  # sector-edge tolerance, in units of sectors


@dataclass(frozen=True)
class SectorReadings:
    """One sensing pass for the whole swarm (see the module docstring for the fields)."""

    distance: np.ndarray
    direction: np.ndarray
    present: np.ndarray
    body: np.ndarray


class Sensor:
    """Computes :class:`SectorReadings` for a fixed course; positions change every call.

    Args:
        obstacles: (M, 3) circles ``x, y, radius``.
        walls: (W, 4) segments ``x1, y1, x2, y2``.
        robot_radius: radius of every robot, m.
        sensor_range: detection range on the free distance, m.
        n_sectors: number of equal angular sectors.
    """

    def __init__(
        self,
        obstacles: np.ndarray,
        walls: np.ndarray,
        robot_radius: float,
        sensor_range: float,
        n_sectors: int,
    ) -> None:
        self.obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
        self.walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
        self.radius = float(robot_radius)
        self.range = float(sensor_range)
        self.n_sectors = int(n_sectors)
        self._wall_a = self.walls[:, :2]
        self._wall_d = self.walls[:, 2:] - self.walls[:, :2]
        self._wall_len2 = np.maximum((self._wall_d**2).sum(axis=1), 1e-300)

    def _offsets(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, B, 2) offsets robot → nearest point of every body and (N, B) free distances."""
        n = len(positions)
        p = positions[:, None, :]
        # obstacles
        d_obs = self.obstacles[None, :, :2] - p
        free_obs = np.hypot(d_obs[..., 0], d_obs[..., 1]) - self.radius - self.obstacles[:, 2]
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
        return offsets, free

    def free_distances(self, positions: np.ndarray) -> np.ndarray:
        """(N, B) free distance of every robot to every body, ignoring range and sectors."""
        return self._offsets(np.asarray(positions, dtype=np.float64))[1]

    def sense(self, positions: np.ndarray) -> SectorReadings:
        """Sector readings of every robot at ``positions`` (N, 2)."""
        positions = np.asarray(positions, dtype=np.float64)
        n, s = len(positions), self.n_sectors
        offsets, free = self._offsets(positions)
        angle = np.arctan2(offsets[..., 1], offsets[..., 0]) % (2.0 * np.pi)
        # A direction within 1e-9 of a sector's first edge belongs to that sector, whatever
        # the rounding of atan2 (so a body at exactly 60° is in sector 1, not 0).
        sector = (angle * (s / (2.0 * np.pi)) + _EDGE_EPS).astype(np.intp) % s
        key = np.where(free <= self.range, free, np.inf)
        # (N, B, S): each body's distance in its own sector, inf elsewhere; argmin per sector.
        per_sector = np.where(sector[..., None] == np.arange(s), key[..., None], np.inf)
        closest = per_sector.argmin(axis=1)
        distance = np.take_along_axis(per_sector, closest[:, None, :], axis=1)[:, 0, :]
        present = np.isfinite(distance)
        rows = np.arange(n)[:, None]
        vec = offsets[rows, closest]
        norm = np.hypot(vec[..., 0], vec[..., 1])
        direction = np.where(present[..., None], vec / np.maximum(norm, 1e-12)[..., None], 0.0)
        return SectorReadings(
            distance=np.where(present, distance, self.range),
            direction=direction,
            present=present,
            body=np.where(present, closest, -1),
        )
