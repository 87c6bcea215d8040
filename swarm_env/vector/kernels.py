"""The batched step: B swarms' motion, broad phase, contacts, cost, memory, sensing, rewards
and metrics in a few passes over (B, N, ·) arrays.

Each pass loops over the envs and, inside, calls the single env's own kernels on that env's
rows — the holonomic controller (:mod:`swarm_env.robots.holonomic`), the contact pass
(:mod:`swarm_env.contacts`), the memory update (:mod:`swarm_env.memory`), the sector scan and
the robot-range field (:mod:`swarm_env.sensors.sectors`); the saturation
(:func:`swarm_env.robots.saturate`) and the observation fill
(:meth:`swarm_env.layout.ObservationLayout.fill`) run on the flattened (B·N, ·) rows — so an
env's numbers are the single env's by construction, not by a second copy of the arithmetic.
What is new here is only what the single env leaves to pymunk, to NumPy's reductions or to
its NumPy-only code:

* the **broad phase** (:func:`candidate_pairs`): the single env asks pymunk which pairs came
  near during the step and hands them to the exact contact pass; here every pair that *could*
  touch is a candidate — robot i within D_i (+ D_j) + 1e-6 m of contact at the step's start,
  D = the farthest the robot gets from its start along the step's path. A contact along the
  path implies that bound (triangle inequality), so the exact pass sees every pair that
  touches and gives the single env's answer; extra candidates cost a test and change nothing
  (their exact contact time is inf, and events are ordered by value, not by insertion);
* **NumPy's pairwise summation** (:func:`pairwise_sum`) for the fitness (eq. 42), the mean
  x as ``positions[:, 0].sum() / N`` sums it, bit for bit (and the source metrics' mean
  distance over the operational robots);
* scalar versions of what the single env does with NumPy only: the limited and delayed
  communication (:func:`share_local`, of :meth:`~swarm_env.memory.SwarmMemory._share_local`),
  the sensing noise (:func:`corrupt`, of
  :func:`~swarm_env.sensors.sectors.corrupt_readings`, with :func:`clip`: ``np.clip``'s
  comparisons, signed zeros included). These are second copies of the arithmetic, the same
  operations in the same order; ``tests/test_vector_options.py`` holds them to the single
  env's episodes. The noise draws themselves are made outside, per env, from the single
  env's generators.

Two implementations of every pass, the same numbers: compiled (numba, via
:mod:`swarm_env._jit`) and NumPy (``SWARM_ENV_NO_NUMBA=1``: the single env's NumPy functions on
the flattened (B·N, ·) rows, with a loop over envs where the single env works per swarm).
"""

from __future__ import annotations

import math

import numpy as np

from swarm_env import _jit, contacts
from swarm_env.memory import _update as _memory_update
from swarm_env.memory import _update_kernel as _memory_update_kernel
from swarm_env.memory import age as _age
from swarm_env.memory import age_kernel as _age_kernel
from swarm_env.robots.holonomic import _controller, _controller_kernel
from swarm_env.sensors.sectors import (
    _robot_sectors,
    _robot_sectors_kernel,
    _sense_dense,
    _sense_kernel,
)

__all__ = ["BROAD_PHASE_MARGIN", "candidate_pairs", "clip", "corrupt", "pairwise_sum",
           "share_local"]

BROAD_PHASE_MARGIN = 1e-6  # m: slack of the broad phase, far above the contact test's 1e-9


def _block_sum(a, lo, n):  # noqa: ANN001, ANN202
    """NumPy's pairwise sum of a[lo:lo + n] for n <= 128: sequential below 8 values, else
    eight running sums combined as a tree, then the rest in order."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0 = a[lo]
    r1 = a[lo + 1]
    r2 = a[lo + 2]
    r3 = a[lo + 3]
    r4 = a[lo + 4]
    r5 = a[lo + 5]
    r6 = a[lo + 6]
    r7 = a[lo + 7]
    i = 8
    stop = n - (n % 8)
    while i < stop:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


def pairwise_sum(a, lo, n):  # noqa: ANN001, ANN201
    """a[lo:lo + n].sum() as NumPy computes it (its pairwise summation: :func:`_block_sum`
    up to 128 values, beyond that the sum of two halves, the first a multiple of 8 long), so
    a compiled fitness equals ``positions[:, 0].sum()`` bit for bit. The halving runs on an
    explicit stack (post-order), not by recursion."""
    if n <= 128:
        return _block_sum(a, lo, n)
    t_lo = np.empty(64, dtype=np.int64)
    t_n = np.empty(64, dtype=np.int64)
    t_state = np.empty(64, dtype=np.int64)
    values = np.empty(64)
    top = 0
    n_values = 0
    t_lo[0] = lo
    t_n[0] = n
    t_state[0] = 0
    while top >= 0:
        m = t_n[top]
        if m <= 128:
            values[n_values] = _block_sum(a, t_lo[top], m)
            n_values += 1
            top -= 1
            continue
        half = m // 2
        half -= half % 8
        if t_state[top] == 0:
            t_state[top] = 1
            t_lo[top + 1] = t_lo[top]
            t_n[top + 1] = half
        elif t_state[top] == 1:
            t_state[top] = 2
            t_lo[top + 1] = t_lo[top] + half
            t_n[top + 1] = m - half
        else:
            n_values -= 1
            values[n_values - 1] = values[n_values - 1] + values[n_values]
            top -= 1
            continue
        top += 1
        t_state[top] = 0
    return values[0]


def candidate_pairs(path, active, obstacles, walls, radius, margin, pairs):  # noqa: ANN001, ANN201
    """Write into ``pairs`` every (robot i, body k) pair, i moving, that may touch along
    ``path`` (the (segments + 1, N, 2) sub-step boundaries of one env); return how many.

    Bodies as in the contact pass: robots 0..N−1 (a pair of moving robots once, as (i, j),
    i < j), obstacles N.., walls after. The test (module docstring): the start distance to
    contact is at most D_i (+ D_j for a robot) + ``margin``.
    """
    n = active.shape[0]
    m = obstacles.shape[0]
    w = walls.shape[0]
    segments = path.shape[0] - 1
    reach = np.zeros(n)
    for i in range(n):
        if not active[i]:
            continue
        x0 = path[0, i, 0]
        y0 = path[0, i, 1]
        far2 = 0.0
        for s in range(1, segments + 1):
            dx = path[s, i, 0] - x0
            dy = path[s, i, 1] - y0
            far2 = max(far2, dx * dx + dy * dy)
        reach[i] = math.sqrt(far2)
    # squared distances against squared bounds: the bounds carry ``margin`` (1e-6 m), far
    # above the rounding of either side, so the test stays a superset of the exact one
    count = 0
    for i in range(n):
        if not active[i]:
            continue
        x0 = path[0, i, 0]
        y0 = path[0, i, 1]
        for j in range(n):
            if j == i or (active[j] and j < i):
                continue
            dx = path[0, j, 0] - x0
            dy = path[0, j, 1] - y0
            bound = reach[i] + reach[j] + margin + 2.0 * radius
            if dx * dx + dy * dy <= bound * bound:
                pairs[count, 0] = i
                pairs[count, 1] = j
                count += 1
        limit = reach[i] + margin + radius
        for k in range(m):
            dx = obstacles[k, 0] - x0
            dy = obstacles[k, 1] - y0
            bound = limit + obstacles[k, 2]
            if dx * dx + dy * dy <= bound * bound:
                pairs[count, 0] = i
                pairs[count, 1] = n + k
                count += 1
        for k in range(w):
            ex = walls[k, 2] - walls[k, 0]
            ey = walls[k, 3] - walls[k, 1]
            length2 = ex * ex + ey * ey
            t = 0.0
            if length2 > 0.0:
                t = ((x0 - walls[k, 0]) * ex + (y0 - walls[k, 1]) * ey) / length2
                t = min(max(t, 0.0), 1.0)
            dx = walls[k, 0] + t * ex - x0
            dy = walls[k, 1] + t * ey - y0
            if dx * dx + dy * dy <= limit * limit:
                pairs[count, 0] = i
                pairs[count, 1] = n + m + k
                count += 1
    return count


def advance(commands, stepping, ideal, n_sub, dt, max_dv, h, positions, velocities,  # noqa: ANN001
            active, obstacles, walls, radius, margin, collided):
    """Move every stepping env b by one controller step under its saturated ``commands[b]``
    (0 for frozen robots): the robot model's path (``ideal``: one segment x + Δt·u;
    holonomic: :func:`~swarm_env.robots.holonomic._controller`), then the broad phase and the
    exact contact pass of :mod:`swarm_env.contacts`; ``positions``, ``velocities``,
    ``active`` are updated in place, ``collided[b, i]`` set for the robots frozen now."""
    n_envs = positions.shape[0]
    n = positions.shape[1]
    rows = 2 if ideal else n_sub + 1
    path = np.empty((rows, n, 2))
    sub_velocity = np.empty((n_sub, n, 2))
    changed = np.empty(max(n_sub - 1, 0), dtype=np.bool_)
    m = obstacles.shape[0]
    pairs = np.empty((n * (n + m + walls.shape[0]), 2), dtype=np.intp)
    frozen = np.zeros(n, dtype=np.bool_)
    order = np.empty(n, dtype=np.intp)
    end = np.empty((n, 2))
    u = np.empty((n, 2))
    for b in range(n_envs):
        if not stepping[b]:
            continue
        for i in range(n):
            if active[b, i]:
                u[i, 0] = commands[b, i, 0]
                u[i, 1] = commands[b, i, 1]
            else:
                u[i, 0] = 0.0
                u[i, 1] = 0.0
        start = positions[b]
        if ideal:
            for i in range(n):
                path[0, i, 0] = start[i, 0]
                path[0, i, 1] = start[i, 1]
                path[1, i, 0] = start[i, 0] + dt * u[i, 0]
                path[1, i, 1] = start[i, 1] + dt * u[i, 1]
            final = u
        else:
            _controller(u, velocities[b], start, max_dv, h, sub_velocity, path, changed)
            final = sub_velocity[n_sub - 1]
        for i in range(n):
            end[i, 0] = path[rows - 1, i, 0]
            end[i, 1] = path[rows - 1, i, 1]
        count = candidate_pairs(path, active[b], obstacles, walls, radius, margin, pairs)
        hit = 0
        if count > 0:
            for i in range(n):
                frozen[i] = False
            hit = _resolve(path, pairs[:count], active[b], frozen, end,
                                            obstacles, walls, n, radius, order)
        for i in range(n):
            positions[b, i, 0] = end[i, 0]
            positions[b, i, 1] = end[i, 1]
            if hit > 0 and not active[b, i]:
                velocities[b, i, 0] = 0.0
                velocities[b, i, 1] = 0.0
            else:
                velocities[b, i, 0] = final[i, 0]
                velocities[b, i, 1] = final[i, 1]
        for q in range(hit):
            collided[b, order[q]] = True


def clip(x, lo, hi):  # noqa: ANN001, ANN201
    """``np.clip(x, lo, hi)`` of one float as NumPy computes it (a signed zero kept: NumPy
    returns x unless it lies strictly outside [lo, hi])."""
    v = lo if x < lo else x
    return hi if v > hi else v


def share_local(t, delay, has_range, comm_range, delayed_growth, where, best, best_cost,  # noqa: ANN001, ANN201
                history_best, history_cost, history_where, received, received_cost):
    """:meth:`swarm_env.memory.SwarmMemory._share_local` for one env at its t-th
    measurement since the reset (t = its step count): record (y, cost, true centre) in the
    ring of the last ``delay`` + 1 steps, then every robot i receives the best of its own
    current best and the bests sent ``delay`` steps ago by the robots within ``comm_range``
    of it then (their costs times ``delayed_growth``; the first on ties, NumPy's argmin of
    that table row); only its own before the first messages arrive (t < ``delay``)."""
    n = best.shape[0]
    slot = t % (delay + 1)
    for i in range(n):
        history_best[slot, i, 0] = best[i, 0]
        history_best[slot, i, 1] = best[i, 1]
        history_cost[slot, i] = best_cost[i]
        history_where[slot, i, 0] = where[i, 0]
        history_where[slot, i, 1] = where[i, 1]
    if t < delay:  # nothing has arrived yet
        for i in range(n):
            received[i, 0] = best[i, 0]
            received[i, 1] = best[i, 1]
            received_cost[i] = best_cost[i]
        return
    old = (t - delay) % (delay + 1)  # sent ``delay`` steps ago (0: now)
    for i in range(n):
        g = 0
        value = np.inf
        for j in range(n):
            if j == i:
                v = best_cost[i]  # a robot knows its own best now
            else:
                v = np.inf
                if not has_range or math.hypot(
                        history_where[old, i, 0] - history_where[old, j, 0],
                        history_where[old, i, 1] - history_where[old, j, 1]) <= comm_range:
                    v = _age(history_cost[old, j], delayed_growth)
            if j == 0 or v < value:
                g = j
                value = v
        if g == i:
            received[i, 0] = best[i, 0]
            received[i, 1] = best[i, 1]
        else:
            received[i, 0] = history_best[old, g, 0]
            received[i, 1] = history_best[old, g, 1]
        received_cost[i] = value


def corrupt(sensing, sensor_range, range_noisy, range_noise, dropout_on, dropout_draw,  # noqa: ANN001, ANN201
            dropout_p, robot_ranges, distance, direction, present, body, robot):
    """:func:`swarm_env.sensors.sectors.corrupt_readings` (and the robot field's last
    step) for the rows of one env with ``sensing``: range noise s + z clipped to
    [0, range] on present sectors (the robot field, inf where no robot, takes the same z),
    then dropout (draw < p on a present sector: empty, direction 0, body −1, robot field
    inf), then the robot field's inf becomes the range. ``range_noise`` holds the draws
    0 + σ·N(0, 1) (NumPy's ``normal(0, σ)``), ``dropout_draw`` the uniform draws."""
    n = distance.shape[0]
    n_sectors = distance.shape[1]
    for i in range(n):
        if not sensing[i]:
            continue
        for k in range(n_sectors):
            if range_noisy:
                z = range_noise[i, k]
                if present[i, k]:
                    distance[i, k] = clip(distance[i, k] + z, 0.0, sensor_range)
                if robot_ranges and math.isfinite(robot[i, k]):
                    robot[i, k] = clip(robot[i, k] + z, 0.0, sensor_range)
            if dropout_on and dropout_draw[i, k] < dropout_p and present[i, k]:
                distance[i, k] = sensor_range
                direction[i, k, 0] = 0.0
                direction[i, k, 1] = 0.0
                present[i, k] = False
                body[i, k] = -1
                if robot_ranges:
                    robot[i, k] = np.inf
            if robot_ranges and not math.isfinite(robot[i, k]):
                robot[i, k] = sensor_range


def measure(stepping, first, step_count, dt, positions, active, collided, sources,  # noqa: ANN001, C901
            position_noisy, position_noise, odometry, cost_noisy, cost_noise, measured_cost,
            decay, growth, personal_best, personal_best_cost, received, received_cost,
            local, has_range, comm_range, comm_delay, delayed_growth, history_best,
            history_cost, history_where, pinned, pinned_point, pinned_cost, previous_cost,
            cost, progress_weight, collision_penalty, reward, fitness, n_active, source_stats,
            arrival_radius, source_distance, n_within, arrival, cand_table, obstacles_padded,
            wall_a, wall_d, wall_len2, origin, cell, cell_max_x, cell_max_y, ny, n_obstacles,
            radius, sensor_range, n_sectors, edge_eps, robot_cell, sensing, distance,
            direction, present, body, robot_ranges, robot_distance, range_noisy, range_noise,
            dropout_on, dropout_draw, dropout_p):
    """After the motion, for every stepping env b (the single env's ``_measure`` and
    metrics, in its order):

    1. the true cost at the robots: the distance to env b's source ``sources[b]`` (it moves
       in ``moving_source``); the reward and the infos use it;
    2. the odometry and cost readings: ``odometry`` = positions + ``position_noise`` and
       ``measured_cost`` = cost + ``cost_noise`` (the draws of the single env's sensors;
       the flags off: those arrays are the true ones and nothing is added);
    3. the memory fed by the readings (eqs. 4–5: :func:`swarm_env.memory._update`; ``first``:
       the episode's first measurement; ``decay``: the costs aged by ``growth``), then each
       robot's received y_g: the swarm's best, or within range and delay
       (:func:`share_local`), or the ``pinned`` point (the ``goal`` scenario);
    4. the sector scan of the robots with ``sensing[b]``
       (:func:`swarm_env.sensors.sectors._sense_dense`), the ``robot_ranges`` field
       (:func:`swarm_env.sensors.sectors._robot_sectors`) and the sensing noise
       (:func:`corrupt`);
    5. the reward (progress_weight · (cost[k] − cost[k+1]) − collision_penalty on the
       collision step), the fitness (eq. 42), the operational count and, with
       ``source_stats``, the source metrics (:func:`swarm_env.metrics.source_metrics`: the
       mean true cost of the operational robots, those within ``arrival_radius``, the first
       time the mean came within it; ``arrival`` NaN before)."""
    n_envs = positions.shape[0]
    n = positions.shape[1]
    xs = np.empty(n)
    near = np.empty(n)
    noisy_sectors = range_noisy or dropout_on
    for b in range(n_envs):
        if not stepping[b]:
            continue
        sx = sources[b, 0]
        sy = sources[b, 1]
        for i in range(n):
            cost[b, i] = math.hypot(positions[b, i, 0] - sx, positions[b, i, 1] - sy)
            if position_noisy:
                odometry[b, i, 0] = positions[b, i, 0] + position_noise[b, i, 0]
                odometry[b, i, 1] = positions[b, i, 1] + position_noise[b, i, 1]
            if cost_noisy:
                measured_cost[b, i] = cost[b, i] + cost_noise[b, i]
        if first[b]:
            for i in range(n):
                personal_best_cost[b, i] = np.inf
        elif decay:
            for i in range(n):
                personal_best_cost[b, i] = _age(personal_best_cost[b, i], growth)
        g = _memory_update(odometry[b], measured_cost[b], active[b], personal_best[b],
                           personal_best_cost[b])
        if pinned:
            for i in range(n):
                received[b, i, 0] = pinned_point[0]
                received[b, i, 1] = pinned_point[1]
                received_cost[b, i] = pinned_cost
        elif local:
            share_local(step_count[b], comm_delay, has_range, comm_range, delayed_growth,
                        positions[b], personal_best[b], personal_best_cost[b],
                        history_best[b], history_cost[b], history_where[b], received[b],
                        received_cost[b])
        else:
            for i in range(n):
                received[b, i, 0] = personal_best[b, g, 0]
                received[b, i, 1] = personal_best[b, g, 1]
                received_cost[b, i] = personal_best_cost[b, g]
        _sense_dense(positions[b], cand_table, obstacles_padded, wall_a, wall_d, wall_len2,
                     origin, cell, cell_max_x, cell_max_y, ny, n_obstacles, radius,
                     sensor_range, n_sectors, edge_eps, robot_cell, sensing[b], distance[b],
                     direction[b], present[b], body[b])
        if robot_ranges:
            _robot_sectors(positions[b], active[b], radius, sensor_range, n_sectors, edge_eps,
                           np.inf if noisy_sectors else sensor_range, robot_distance[b])
        if noisy_sectors:
            corrupt(sensing[b], sensor_range, range_noisy, range_noise[b], dropout_on,
                    dropout_draw[b], dropout_p, robot_ranges, distance[b], direction[b],
                    present[b], body[b], robot_distance[b])
        live = 0
        for i in range(n):
            if first[b]:
                reward[b, i] = 0.0
            else:
                r = progress_weight * (previous_cost[b, i] - cost[b, i])
                if collided[b, i]:
                    r -= collision_penalty
                reward[b, i] = r
            xs[i] = positions[b, i, 0]
            if active[b, i]:
                live += 1
        fitness[b] = pairwise_sum(xs, 0, n) / n
        n_active[b] = live
        if source_stats:
            m = 0
            within = 0
            for i in range(n):
                if active[b, i]:
                    near[m] = cost[b, i]
                    m += 1
                    if cost[b, i] <= arrival_radius:
                        within += 1
            if m == 0:  # nobody operational: the mean over every robot
                for i in range(n):
                    near[i] = cost[b, i]
                m = n
            mean = pairwise_sum(near, 0, m) / m
            source_distance[b] = mean
            n_within[b] = within
            if math.isnan(arrival[b]) and mean <= arrival_radius:
                arrival[b] = step_count[b] * dt


# --- compiled ------------------------------------------------------------------------------
_resolve = contacts.resolve_contacts  # plain: the list version, which also reads arrays
if _jit.AVAILABLE:
    pairwise_sum_kernel = _jit.compile_with(pairwise_sum, _block_sum=_jit.jit(_block_sum))
    candidate_pairs_kernel = _jit.compile_with(candidate_pairs)
    # (compile_with caches each under a digest of its callees' files: a change to the contact
    # pass, the robot model, the memory or the sensor compiles the batched passes anew)
    advance_kernel = _jit.compile_with(advance, _controller=_controller_kernel,
                                       candidate_pairs=candidate_pairs_kernel,
                                       _resolve=contacts.resolve_kernel)
    clip_kernel = _jit.jit(clip, inline=True)
    share_local_kernel = _jit.compile_with(share_local, _age=_age_kernel)
    corrupt_kernel = _jit.compile_with(corrupt, clip=clip_kernel)
    measure_kernel = _jit.compile_with(measure, _memory_update=_memory_update_kernel,
                                       _age=_age_kernel,
                                       _sense_dense=_sense_kernel,
                                       _robot_sectors=_robot_sectors_kernel,
                                       pairwise_sum=pairwise_sum_kernel,
                                       share_local=share_local_kernel, corrupt=corrupt_kernel)
else:  # pragma: no cover - exercised with SWARM_ENV_NO_NUMBA=1
    pairwise_sum_kernel = candidate_pairs_kernel = advance_kernel = measure_kernel = None
    clip_kernel = share_local_kernel = corrupt_kernel = None
