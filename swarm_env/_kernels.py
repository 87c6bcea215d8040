"""Optional compiled kernels of the hot path (numba, when installed).

Each kernel computes exactly what its NumPy or plain-Python counterpart computes — the same
operations in the same order — so episodes are bit for bit the same with and without numba
(``tests/test_golden.py`` runs whole episodes both ways; each kernel has its own test). They
exist because the step works on arrays of a few dozen elements, where NumPy is bound by
per-call overhead. Set ``SWARM_ENV_NO_NUMBA=1`` to use NumPy only.

====================  ===========================================================  =========
kernel                computes                                                     for
====================  ===========================================================  =========
sense_dense_kernel    the sector readings (a robot grid beyond 48 robots)          sensing
dvc_kernel            adapted RPSO + DVC commands (eq. 38)                         baselines
controller_kernel     the physics mode's sub-step velocities and positions         world
contact_times_kernel  first contact times along the sub-step path (swept circles)  world
resolve_kernel        the step's contacts in time order: who freezes, and where    world
saturate_kernel       commands scaled to max_speed by magnitude                    world
memory_kernel         personal and global bests (eqs. 4–5)                         memory
observation_kernel    the observation rows                                         env
====================  ===========================================================  =========

The contact functions are one source for both paths: plain Python (on nested lists) without
numba, compiled (on arrays) with it.
"""

from __future__ import annotations

import heapq
import math
import os
import types

import numpy as np

try:
    if os.environ.get("SWARM_ENV_NO_NUMBA"):
        raise ImportError("disabled by SWARM_ENV_NO_NUMBA")
    import numba
except ImportError:  # pragma: no cover - exercised when numba is absent
    numba = None

AVAILABLE = numba is not None


def _offer(i, dx, dy, free, key, sensor_range, scale, n_sectors, edge_eps, distance, body,
           best_dx, best_dy):  # noqa: ANN001, ANN202
    """Body ``key`` at offset (dx, dy), free distance ``free``, for robot i: it takes its
    sector if in range and closer than the sector's body so far (on a tie, the lower key:
    the first column of the NumPy pass, whatever order the candidates come in)."""
    if not free <= sensor_range:
        return
    angle = math.atan2(dy, dx) % (2.0 * np.pi)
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


def _sense_dense_kernel(positions, cand_table, obstacles, wall_a, wall_d, wall_len2, origin,
                        cell, cell_max_x, cell_max_y, ny, n_obstacles, radius, sensor_range,
                        n_sectors, edge_eps, robot_cell, distance, direction, present,
                        body):  # noqa: ANN001
    """The dense pass: every other robot, the obstacles the static grid lists for the robot's
    cell, every wall. With ``robot_cell`` > 0 (large swarms) the other robots come from a grid
    of that side (≥ the farthest sensed centre distance, range + 2·radius) instead of all."""
    n = positions.shape[0]
    k = cand_table.shape[1]
    w = wall_a.shape[0]
    scale = n_sectors / (2.0 * np.pi)
    grid_nx, grid_ny, start, order, gcx, gcy = _robot_grid(positions, robot_cell)
    best_dx = np.zeros(n_sectors)
    best_dy = np.zeros(n_sectors)
    for i in range(n):
        px = positions[i, 0]
        py = positions[i, 1]
        for s in range(n_sectors):
            distance[i, s] = np.inf
            body[i, s] = -1
            direction[i, s, 0] = 0.0
            direction[i, s, 1] = 0.0
            best_dx[s] = 0.0
            best_dy[s] = 0.0
        for gx in range(max(gcx[i] - 1, 0), min(gcx[i] + 2, grid_nx)):
            for gy in range(max(gcy[i] - 1, 0), min(gcy[i] + 2, grid_ny)):
                c = gx * grid_ny + gy
                for q in range(start[c], start[c + 1]):
                    j = order[q]
                    if j == i:
                        continue
                    dx = positions[j, 0] - px
                    dy = positions[j, 1] - py
                    _offer(i, dx, dy, math.hypot(dx, dy) - 2.0 * radius, j, sensor_range,
                           scale, n_sectors, edge_eps, distance, body, best_dx, best_dy)
        cx = int(math.floor((px - origin[0]) / cell))
        cy = int(math.floor((py - origin[1]) / cell))
        row = min(max(cx, 0), cell_max_x) * ny + min(max(cy, 0), cell_max_y)
        for col in range(k):
            o = cand_table[row, col]
            dx = obstacles[o, 0] - px
            dy = obstacles[o, 1] - py
            _offer(i, dx, dy, math.hypot(dx, dy) - radius - obstacles[o, 2], n + o,
                   sensor_range, scale, n_sectors, edge_eps, distance, body, best_dx, best_dy)
        for j in range(w):
            t = ((px - wall_a[j, 0]) * wall_d[j, 0]
                 + (py - wall_a[j, 1]) * wall_d[j, 1]) / wall_len2[j]
            t = min(max(t, 0.0), 1.0)
            dx = (wall_a[j, 0] + t * wall_d[j, 0]) - px
            dy = (wall_a[j, 1] + t * wall_d[j, 1]) - py
            _offer(i, dx, dy, math.hypot(dx, dy) - radius, n + n_obstacles + j, sensor_range,
                   scale, n_sectors, edge_eps, distance, body, best_dx, best_dy)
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
    _offer = numba.njit(cache=True, inline="always")(_offer)
    _robot_grid = numba.njit(cache=True)(_robot_grid)
    sense_dense_kernel = numba.njit(cache=True, nogil=True)(_sense_dense_kernel)
else:  # pragma: no cover
    sense_dense_kernel = None


def _sign(z):  # noqa: ANN001, ANN202 - np.sign on a float: 1, -1, or +0.0
    if z > 0.0:
        return 1.0
    if z < 0.0:
        return -1.0
    return 0.0


def _dvc_kernel(obs, index, params, r, out):  # noqa: ANN001
    """Adapted RPSO + DVC (eq. 38, Section 4.1) for a batch, as the NumPy policy computes it:
    the same operations in the same order (the repulsion sum starts from 0.0 and runs over the
    sectors in order, as NumPy's reduction does).

    ``index``: the layout's starts (position, last_command, personal_best, global_best,
    sector_distance, sector_direction, sector_present) and the sector count; ``params``:
    alpha, beta, dt, desired speed, √d, gamma, epsilon, sensor range (< 0: none); ``out``
    (n, 6): the command (x, y), then omega, c1, c2, c3.
    """
    i_pos, i_u, i_y, i_yg, i_s, i_dir, i_present, n_sectors = (
        index[0], index[1], index[2], index[3], index[4], index[5], index[6], index[7])
    alpha, beta, dt, speed, root_d, gamma, eps, sensor_range = (
        params[0], params[1], params[2], params[3], params[4], params[5], params[6], params[7])
    n = obs.shape[0]
    for i in range(n):
        s1 = np.inf
        s2 = np.inf
        fx = 0.0
        fy = 0.0
        for j in range(n_sectors):
            s = obs[i, i_s + j]
            present = obs[i, i_present + j] > 0.5
            v = s if (present or sensor_range < 0.0) else sensor_range
            if v < s1:
                s2 = s1
                s1 = v
            elif v < s2:
                s2 = v
            weight = gamma / max(s, eps) if present else 0.0
            fx += weight * obs[i, i_dir + 2 * j]
            fy += weight * obs[i, i_dir + 2 * j + 1]
        if n_sectors == 1:
            s2 = s1
        u1 = min(alpha * max(s1, 0.0) / dt, speed)
        u2 = min(alpha * max(s2, 0.0) / dt, speed)
        c_hat1 = beta * u1 / dt * dt / root_d
        c_hat2 = beta * u2 / dt * dt / root_d
        c1 = c_hat1 / 2.0
        c2 = c1
        c3 = max(c_hat2 - c1 - c2, 0.0)
        omega = 1.0 - beta
        out[i, 2] = omega
        out[i, 3] = c1
        out[i, 4] = c2
        out[i, 5] = c3
        for k in range(2):
            x = obs[i, i_pos + k]
            f = -fx if k == 0 else -fy
            out[i, k] = (omega * obs[i, i_u + k]
                         + c1 * r[0, i, k] * _sign(obs[i, i_y + k] - x)
                         + c2 * r[1, i, k] * _sign(obs[i, i_yg + k] - x)
                         + c3 * r[2, i, k] * _sign(f))


if AVAILABLE:
    _sign = numba.njit(cache=True, inline="always")(_sign)
    dvc_kernel = numba.njit(cache=True, nogil=True)(_dvc_kernel)
else:  # pragma: no cover
    dvc_kernel = None


def _controller_kernel(u, v, start, max_dv, h, velocity, path, changed):  # noqa: ANN001
    """The physics mode's sub-step velocities and positions, as ``World`` computes them with
    NumPy: each sub-step the velocity walks toward the command u by at most ``max_dv``, and the
    body moves with its new velocity (same operations, same order)."""
    n_sub = velocity.shape[0]
    n = u.shape[0]
    for i in range(n):
        gx = u[i, 0] - v[i, 0]
        gy = u[i, 1] - v[i, 1]
        distance = math.hypot(gx, gy)
        scale = max(distance, 1e-300)
        dx = gx / scale
        dy = gy / scale
        px = 0.0
        py = 0.0
        path[0, i, 0] = start[i, 0]
        path[0, i, 1] = start[i, 1]
        for s in range(n_sub):
            reach = (s + 1) * max_dv
            if reach >= distance:
                vx = u[i, 0]
                vy = u[i, 1]
            else:
                step = min(reach, distance)
                vx = v[i, 0] + step * dx
                vy = v[i, 1] + step * dy
            velocity[s, i, 0] = vx
            velocity[s, i, 1] = vy
            if s == 0:
                px = vx
                py = vy
            else:
                px = px + vx
                py = py + vy
            path[s + 1, i, 0] = start[i, 0] + h * px
            path[s + 1, i, 1] = start[i, 1] + h * py
    for s in range(n_sub - 1):
        differs = False
        for i in range(n):
            if (velocity[s + 1, i, 0] != velocity[s, i, 0]
                    or velocity[s + 1, i, 1] != velocity[s, i, 1]):
                differs = True
                break
        changed[s] = differs


if AVAILABLE:
    controller_kernel = numba.njit(cache=True, nogil=True)(_controller_kernel)
else:  # pragma: no cover
    controller_kernel = None


# --- exact swept-circle contacts (swarm_env.world) -------------------------------------------
# One source for both paths: without numba these run as plain Python on nested lists (what
# World passes then), with numba compiled on arrays; the arithmetic is the same either way.
CONTACT_EPS = 1e-9  # numerical slack of the exact contact test (m)


def first_contact_circle(ax, ay, wx, wy, reach):  # noqa: ANN001, ANN201
    """First t in [0, 1] with |a + t·w| <= reach (a: start offset, w: relative motion), else
    inf: the smaller root of a quadratic, 0 if the circles already touch."""
    c = ax * ax + ay * ay - reach * reach
    if c <= CONTACT_EPS:
        return 0.0
    ww = wx * wx + wy * wy
    if ww == 0.0:
        return math.inf
    b = ax * wx + ay * wy
    if b >= 0.0:
        return math.inf  # moving apart
    disc = b * b - ww * c
    if disc < 0.0:
        return math.inf
    t = (-b - math.sqrt(disc)) / ww
    return t if t <= 1.0 else math.inf


def first_contact_segment(px, py, wx, wy, x0, y0, x1, y1, reach):  # noqa: ANN001, ANN201
    """First t in [0, 1] at which a circle of radius ``reach`` moving p → p + w touches the
    segment (x0, y0)–(x1, y1): its interior (a line test) or either end (a circle test)."""
    dx = x1 - x0
    dy = y1 - y0
    length2 = dx * dx + dy * dy
    best = math.inf
    if length2 > 0.0:
        length = math.sqrt(length2)
        nx = -dy / length
        ny = dx / length
        h0 = (px - x0) * nx + (py - y0) * ny
        hw = wx * nx + wy * ny
        if h0 < 0.0:
            h0 = -h0
            hw = -hw
        if h0 <= reach + CONTACT_EPS:
            t = 0.0
        elif hw < 0.0:
            t = (reach - h0) / hw
        else:
            t = math.inf
        if t <= 1.0:
            u = ((px + t * wx - x0) * dx + (py + t * wy - y0) * dy) / length2
            if 0.0 <= u <= 1.0:
                best = t
    best = min(best, first_contact_circle(px - x0, py - y0, wx, wy, reach))
    return min(best, first_contact_circle(px - x1, py - y1, wx, wy, reach))


def contact_times(path, pairs, fx, fy, obstacles, walls, n, radius, out):  # noqa: ANN001
    """First contact time τ ∈ [0, segments] of robot i with body k, per pair (i, k) of
    ``pairs``.

    ``path``: the (segments + 1, N, 2) positions at the sub-step boundaries; motion within a
    segment is straight. Bodies: robots 0..n−1, then ``obstacles`` (x, y, r), then ``walls``
    (x1, y1, x2, y2). (fx, fy): where the robot bodies k stand still, or NaN: they follow
    ``path``. τ = s + t means segment s at fraction t; ``out[p]`` is inf without contact.
    """
    segments = len(path) - 1
    m = len(obstacles)
    follows = fx != fx  # NaN: a robot body k moves along the path too
    for p in range(len(pairs)):
        i = pairs[p][0]
        k = pairs[p][1]
        tau = math.inf
        if k >= n + m:
            w = walls[k - n - m]
            for s in range(segments):
                x0 = path[s][i][0]
                y0 = path[s][i][1]
                t = first_contact_segment(x0, y0, path[s + 1][i][0] - x0,
                                          path[s + 1][i][1] - y0, w[0], w[1], w[2], w[3],
                                          radius)
                if t <= 1.0:
                    tau = s + t
                    break
        else:
            if k < n:
                reach = 2.0 * radius
                moves = follows
                qx = fx
                qy = fy
            else:
                reach = radius + obstacles[k - n][2]
                moves = False
                qx = obstacles[k - n][0]
                qy = obstacles[k - n][1]
            for s in range(segments):
                x0 = path[s][i][0]
                y0 = path[s][i][1]
                if moves:
                    q0x = path[s][k][0]
                    q0y = path[s][k][1]
                    q1x = path[s + 1][k][0]
                    q1y = path[s + 1][k][1]
                else:
                    q0x = qx
                    q0y = qy
                    q1x = qx
                    q1y = qy
                ax = x0 - q0x
                ay = y0 - q0y
                t = first_contact_circle(ax, ay, (path[s + 1][i][0] - q1x) - ax,
                                         (path[s + 1][i][1] - q1y) - ay, reach)
                if t <= 1.0:
                    tau = s + t
                    break
        out[p] = tau


def _position_at(path, j, tau):  # noqa: ANN001, ANN202
    """Robot j's position at path time τ (segment s = ⌊τ⌋ at fraction τ − s)."""
    s = min(int(tau), len(path) - 2)
    t = tau - s
    x0 = path[s][j][0]
    y0 = path[s][j][1]
    return x0 + t * (path[s + 1][j][0] - x0), y0 + t * (path[s + 1][j][1] - y0)


def resolve_contacts(path, pairs, active, frozen, end, obstacles, walls, n, radius,
                     order):  # noqa: ANN001, ANN201
    """Freeze every robot that touches a body along ``path``, in time order.

    ``pairs``: the (robot i, body k) pairs that came near in the step, i moving; ``active``
    (robots still moving, updated), ``frozen`` (robots frozen here, all False on entry) and
    ``end`` (end positions: a frozen robot's becomes its contact point) are updated in place;
    ``order`` receives the robots frozen, in order; returns how many.

    An event is (τ, robot, body, against_frozen), as floats so that events order as the
    tuples of their values: the first contact freezes its robot, and the body too if it is a
    moving robot. Events of a robot computed while it still moved go stale once it freezes;
    every robot still moving is then tested against where the frozen one stopped (a path that
    crossed that place before it got there touches it at the freezing time, if close).
    """
    taus = [math.inf] * len(pairs)
    contact_times(path, pairs, math.nan, math.nan, obstacles, walls, n, radius, taus)
    events = [(taus[p], float(pairs[p][0]), float(pairs[p][1]),
               1.0 if pairs[p][1] < n and not active[pairs[p][1]] else 0.0)
              for p in range(len(pairs)) if taus[p] < math.inf]
    if len(events) == 0:
        return 0
    heapq.heapify(events)
    reach2 = (2.0 * radius) * (2.0 * radius)
    count = 0
    while len(events) > 0:
        tau, fi, fk, against = heapq.heappop(events)
        i = int(fi)
        key = int(fk)
        if frozen[i] or (key < n and frozen[key] and against == 0.0):
            continue
        n_hit = 2 if key < n and active[key] else 1
        for h in range(n_hit):
            j = i if h == 0 else key
            x, y = _position_at(path, j, tau)
            end[j][0] = x
            end[j][1] = y
            frozen[j] = True
            active[j] = False
            order[count] = j
            count += 1
        for h in range(n_hit):
            j = i if h == 0 else key
            others = [m for m in range(n) if active[m]]
            if len(others) == 0:
                continue
            jx = end[j][0]
            jy = end[j][1]
            times = [math.inf] * len(others)
            contact_times(path, [(m, j) for m in others], jx, jy, obstacles, walls, n, radius,
                          times)
            for q in range(len(others)):
                m = others[q]
                tm = times[q]
                if tm < tau:  # the path crossed j's final place before j got there
                    mx, my = _position_at(path, m, tau)
                    close = (mx - jx) * (mx - jx) + (my - jy) * (my - jy) <= reach2
                    tm = tau if close else math.inf
                if tm < math.inf:
                    heapq.heappush(events, (tm, float(m), float(j), 1.0))
    return count


def _compile_with(fn, **callees):  # noqa: ANN001, ANN202
    """``fn`` compiled with ``callees`` (compiled functions) in place of the plain globals of
    those names, so that the plain-Python functions stay plain (and testable against it)."""
    namespace = {**fn.__globals__, **callees}
    copy = types.FunctionType(fn.__code__, namespace, fn.__name__, fn.__defaults__)
    copy.__qualname__ = fn.__qualname__
    return numba.njit(cache=True, nogil=True)(copy)


if AVAILABLE:
    _circle_compiled = _compile_with(first_contact_circle)
    _segment_compiled = _compile_with(first_contact_segment,
                                      first_contact_circle=_circle_compiled)
    contact_times_kernel = _compile_with(contact_times, first_contact_circle=_circle_compiled,
                                         first_contact_segment=_segment_compiled)
    resolve_kernel = _compile_with(resolve_contacts, contact_times=contact_times_kernel,
                                   _position_at=_compile_with(_position_at))
else:  # pragma: no cover
    contact_times_kernel = resolve_kernel = None


# --- the env's per-step bookkeeping (swarm_env.env, swarm_env.memory) ------------------------
def _saturate_kernel(commands, max_speed, out):  # noqa: ANN001
    """:func:`swarm_env.world.saturate` row by row: each command scaled to at most
    ``max_speed`` in magnitude, the same operations as the NumPy version."""
    for i in range(commands.shape[0]):
        x = commands[i, 0]
        y = commands[i, 1]
        scale = min(1.0, max_speed / max(math.hypot(x, y), 1e-300))
        out[i, 0] = x * scale
        out[i, 1] = y * scale


def _memory_kernel(positions, costs, operational, best, best_cost):  # noqa: ANN001, ANN202
    """:meth:`swarm_env.memory.SwarmMemory.update`: a strictly lower cost of an operational
    robot replaces its personal best (eq. 4); returns the index of the lowest personal best,
    the first on ties (eq. 5, NumPy's argmin)."""
    n = positions.shape[0]
    for i in range(n):
        if operational[i] and costs[i] < best_cost[i]:
            best[i, 0] = positions[i, 0]
            best[i, 1] = positions[i, 1]
            best_cost[i] = costs[i]
    g = 0
    for i in range(1, n):
        if best_cost[i] < best_cost[g]:
            g = i
    return g


def _observation_kernel(position, velocity, last_command, cost, best, best_cost, global_best,
                        global_best_cost, distance, direction, present, out):  # noqa: ANN001
    """:meth:`swarm_env.env.SwarmEnv.observation_array`: the (N, obs_dim) float32 rows in the
    layout's order (position, velocity, last_command, cost, personal_best, personal_best_cost,
    global_best, global_best_cost, sector distance, direction, present)."""
    n_sectors = distance.shape[1]
    for i in range(out.shape[0]):
        out[i, 0] = position[i, 0]
        out[i, 1] = position[i, 1]
        out[i, 2] = velocity[i, 0]
        out[i, 3] = velocity[i, 1]
        out[i, 4] = last_command[i, 0]
        out[i, 5] = last_command[i, 1]
        out[i, 6] = cost[i]
        out[i, 7] = best[i, 0]
        out[i, 8] = best[i, 1]
        out[i, 9] = best_cost[i]
        out[i, 10] = global_best[0]
        out[i, 11] = global_best[1]
        out[i, 12] = global_best_cost
        c = 13
        for s in range(n_sectors):
            out[i, c + s] = distance[i, s]
        c += n_sectors
        for s in range(n_sectors):
            out[i, c + 2 * s] = direction[i, s, 0]
            out[i, c + 2 * s + 1] = direction[i, s, 1]
        c += 2 * n_sectors
        for s in range(n_sectors):
            out[i, c + s] = 1.0 if present[i, s] else 0.0


if AVAILABLE:
    saturate_kernel = numba.njit(cache=True, nogil=True)(_saturate_kernel)
    memory_kernel = numba.njit(cache=True, nogil=True)(_memory_kernel)
    observation_kernel = numba.njit(cache=True, nogil=True)(_observation_kernel)
else:  # pragma: no cover
    saturate_kernel = memory_kernel = observation_kernel = None
