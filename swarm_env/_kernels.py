"""Optional compiled kernel of the dense sensing pass (numba, when installed).

The kernel computes exactly what :meth:`swarm_env.sensing.Sensor._sense_dense` computes with
NumPy — the same operations in the same order on the same columns (robots, the grid's
candidate obstacles, walls), ties to the first column — so readings are bit for bit the same
(``tests/test_sensing.py`` checks it). It exists because the NumPy pass is bound by per-call
overhead on arrays of a few dozen elements. Set ``SWARM_ENV_NO_NUMBA=1`` to use NumPy only.
"""

from __future__ import annotations

import math
import os

import numpy as np

try:
    if os.environ.get("SWARM_ENV_NO_NUMBA"):
        raise ImportError("disabled by SWARM_ENV_NO_NUMBA")
    import numba
except ImportError:  # pragma: no cover - exercised when numba is absent
    numba = None

AVAILABLE = numba is not None


def _sense_dense_kernel(positions, cand_table, obstacles, wall_a, wall_d, wall_len2, origin,
                        cell, cell_max_x, cell_max_y, ny, n_obstacles, radius, sensor_range,
                        n_sectors, edge_eps, distance, direction, present, body):  # noqa: ANN001
    n = positions.shape[0]
    k = cand_table.shape[1]
    w = wall_a.shape[0]
    two_pi = 2.0 * np.pi
    scale = n_sectors / two_pi
    for i in range(n):
        px = positions[i, 0]
        py = positions[i, 1]
        for s in range(n_sectors):
            distance[i, s] = np.inf
            body[i, s] = -1
            direction[i, s, 0] = 0.0
            direction[i, s, 1] = 0.0
        cx = int(math.floor((px - origin[0]) / cell))
        cy = int(math.floor((py - origin[1]) / cell))
        cx = min(max(cx, 0), cell_max_x)
        cy = min(max(cy, 0), cell_max_y)
        row = cx * ny + cy
        best_dx = np.zeros(n_sectors)
        best_dy = np.zeros(n_sectors)
        for col in range(n + k + w):
            if col < n:
                if col == i:
                    continue
                dx = positions[col, 0] - px
                dy = positions[col, 1] - py
                free = math.hypot(dx, dy) - 2.0 * radius
                key = col
            elif col < n + k:
                o = cand_table[row, col - n]
                dx = obstacles[o, 0] - px
                dy = obstacles[o, 1] - py
                free = math.hypot(dx, dy) - radius - obstacles[o, 2]
                key = n + o
            else:
                j = col - n - k
                t = ((px - wall_a[j, 0]) * wall_d[j, 0]
                     + (py - wall_a[j, 1]) * wall_d[j, 1]) / wall_len2[j]
                t = min(max(t, 0.0), 1.0)
                dx = (wall_a[j, 0] + t * wall_d[j, 0]) - px
                dy = (wall_a[j, 1] + t * wall_d[j, 1]) - py
                free = math.hypot(dx, dy) - radius
                key = n + n_obstacles + j
            if not free <= sensor_range:
                continue
            angle = math.atan2(dy, dx) % two_pi
            sector = int(angle * scale + edge_eps) % n_sectors
            if free < distance[i, sector]:
                distance[i, sector] = free
                body[i, sector] = key
                best_dx[sector] = dx
                best_dy[sector] = dy
        for s in range(n_sectors):
            if distance[i, s] < np.inf:
                present[i, s] = True
                norm = max(math.hypot(best_dx[s], best_dy[s]), 1e-12)
                direction[i, s, 0] = best_dx[s] / norm
                direction[i, s, 1] = best_dy[s] / norm
            else:
                present[i, s] = False
                distance[i, s] = sensor_range


if AVAILABLE:
    sense_dense_kernel = numba.njit(cache=True, nogil=True)(_sense_dense_kernel)
else:  # pragma: no cover
    sense_dense_kernel = None
