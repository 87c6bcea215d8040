"""The contact pass: the project's one implementation of exact contacts between robots,
obstacles and walls.

:class:`~swarm_env.world.World` moves every robot along a path of straight segments per
controller step (the sub-step boundaries of its robot model) and asks pymunk which pairs came
near; this module decides, exactly, which of them touched and where: a swept-circle test gives
each pair's first time of contact (:func:`contact_times`), and :func:`resolve_contacts` freezes
robots in time order — a moving pair freezes both robots, a robot that hits a frozen one
freezes itself only — re-testing the robots still moving against every robot that stopped.

One source serves both paths: without numba these functions run as plain Python on nested
lists (what the world passes then), with numba they are compiled on arrays
(``contact_times_kernel``, ``resolve_kernel``); the arithmetic is the same either way, tested
in ``tests/test_physics.py``.
"""

from __future__ import annotations

import heapq
import math

from swarm_env import _jit

__all__ = ["CONTACT_EPS", "contact_times", "first_contact_circle", "first_contact_segment",
           "resolve_contacts"]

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


def _contact_after(path, i, qx, qy, reach, tau):  # noqa: ANN001, ANN202
    """The first path time ≥ ``tau`` at which robot i comes within ``reach`` of the fixed
    point q (inf if never): the rest of segment ⌊τ⌋ from i's position at τ, then the
    segments after it. A curved path can leave q's disc and come back to it."""
    segments = len(path) - 1
    s0 = min(int(tau), segments - 1)
    for s in range(s0, segments):
        if s == s0:
            x0, y0 = _position_at(path, i, tau)
        else:
            x0 = path[s][i][0]
            y0 = path[s][i][1]
        t = first_contact_circle(x0 - qx, y0 - qy, path[s + 1][i][0] - x0,
                                 path[s + 1][i][1] - y0, reach)
        if t <= 1.0:
            return tau + t * (s0 + 1 - tau) if s == s0 else s + t
    return math.inf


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
    crossed that place before it got there touches it at the freezing time, if close, else
    at its first return to it after that time, :func:`_contact_after`).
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
                    # not there at τ: a curved path may come back to it later in the step
                    tm = tau if close else _contact_after(path, m, jx, jy, 2.0 * radius, tau)
                if tm < math.inf:
                    heapq.heappush(events, (tm, float(m), float(j), 1.0))
    return count


_circle_compiled = _jit.compile_with(first_contact_circle)
_segment_compiled = _jit.compile_with(first_contact_segment,
                                      first_contact_circle=_circle_compiled)
if _jit.AVAILABLE:
    contact_times_kernel = _jit.compile_with(contact_times,
                                             first_contact_circle=_circle_compiled,
                                             first_contact_segment=_segment_compiled)
    _position_at_kernel = _jit.compile_with(_position_at)
    resolve_kernel = _jit.compile_with(
        resolve_contacts, contact_times=contact_times_kernel, _position_at=_position_at_kernel,
        _contact_after=_jit.compile_with(_contact_after, first_contact_circle=_circle_compiled,
                                         _position_at=_position_at_kernel))
else:  # pragma: no cover
    contact_times_kernel = resolve_kernel = None
