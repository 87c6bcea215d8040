"""Sector readings against hand-computed geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_env.course import Course
from swarm_env.sensors import SectorScanner as Sensor

WALLS = Course.from_circles([]).walls  # x in [-6, 66], y in [-11.6, 11.6]


def sensor(obstacles, walls=WALLS, n_sectors=6, sensor_range=3.0):
    return Sensor(np.asarray(obstacles, float).reshape(-1, 3), walls, 0.5, sensor_range, n_sectors)


def test_obstacle_in_the_right_sector_at_the_right_free_distance():
    # obstacle of radius 0.5 at distance 2.5 in direction 100° → sector 1 ([60°, 120°))
    angle = math.radians(100)
    centre = 2.5 * np.array([math.cos(angle), math.sin(angle)])
    r = sensor([[*centre, 0.5]]).sense(np.zeros((1, 2)))
    assert r.present[0].tolist() == [False, True, False, False, False, False]
    assert r.distance[0, 1] == pytest.approx(2.5 - 0.5 - 0.5)
    np.testing.assert_allclose(r.direction[0, 1], [math.cos(angle), math.sin(angle)])
    assert r.body[0, 1] == 1  # robots 0..N-1 come first, then obstacles
    # empty sectors read the range and no direction
    assert np.all(r.distance[0, [0, 2, 3, 4, 5]] == 3.0)
    assert np.all(r.direction[0, [0, 2, 3, 4, 5]] == 0.0)


def test_closest_body_of_a_sector_wins():
    obstacles = [[2.5, 0.3, 0.5], [1.8, 0.2, 0.5], [2.9, 0.5, 0.5]]  # all in sector 0
    r = sensor(obstacles).sense(np.zeros((1, 2)))
    assert r.present[0, 0]
    assert r.distance[0, 0] == pytest.approx(math.hypot(1.8, 0.2) - 1.0)
    assert r.body[0, 0] == 1 + 1


def test_out_of_range_bodies_do_not_count_and_range_is_inclusive():
    r = sensor([[4.0, 0.0, 0.5], [0.0, -5.0, 0.5]]).sense(np.zeros((1, 2)))
    assert r.present[0, 0]  # free distance exactly 3.0 counts (≤ range)
    assert r.distance[0, 0] == pytest.approx(3.0)
    assert not r.present[0, 4]  # free distance 4.0 > range


def test_walls_and_other_robots_are_bodies():
    positions = np.array([[0.0, 10.0], [1.5, 10.0]])  # near the top wall y = 11.6
    r = sensor([]).sense(positions)
    # robot 0: top wall straight up (90° → sector 1), robot 1 at 0° (sector 0)
    assert r.present[0, 1] and r.distance[0, 1] == pytest.approx(11.6 - 10.0 - 0.5)
    np.testing.assert_allclose(r.direction[0, 1], [0.0, 1.0])
    assert r.body[0, 0] == 1 and r.distance[0, 0] == pytest.approx(0.5)
    # robot 1 sees robot 0 at 180° → sector 3
    assert r.body[1, 3] == 0 and r.distance[1, 3] == pytest.approx(0.5)
    np.testing.assert_allclose(r.direction[1, 3], [-1.0, 0.0])


def test_sector_edges_belong_to_the_sector_that_starts_there():
    # directions of exactly 0°, 60°, 120°, ... fall in sectors 0, 1, 2, ...
    for k in range(6):
        a = math.radians(60 * k)
        centre = 2.0 * np.array([math.cos(a), math.sin(a)])
        r = sensor([[*centre, 0.5]]).sense(np.zeros((1, 2)))
        assert np.flatnonzero(r.present[0]).tolist() == [k], k


@pytest.mark.parametrize("n_robots", [12, 90])  # 90 > 48 exercises the robot grid
def test_vectorized_matches_brute_force(n_robots):
    rng = np.random.default_rng(4)
    obstacles = np.column_stack(
        [rng.uniform(-5, 60, 120), rng.uniform(-10, 10, 120), rng.uniform(0.2, 0.9, 120)]
    )
    positions = np.column_stack([rng.uniform(-4, 60, n_robots), rng.uniform(-9, 9, n_robots)])
    s = sensor(obstacles)
    r = s.sense(positions)
    for i, p in enumerate(positions):
        best = [(math.inf, -1)] * 6
        bodies = [(q, 0.5, j) for j, q in enumerate(positions) if j != i]
        bodies += [(o[:2], o[2], len(positions) + j) for j, o in enumerate(obstacles)]
        for q, rad, key in bodies:
            d = q - p
            free = math.hypot(*d) - 0.5 - rad
            k = int((math.atan2(d[1], d[0]) % (2 * math.pi)) * 3 / math.pi + 1e-9) % 6
            if free <= 3.0 and free < best[k][0]:
                best[k] = (free, key)
        for w, (x1, y1, x2, y2) in enumerate(WALLS):
            a, b = np.array([x1, y1]), np.array([x2, y2])
            t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
            d = a + t * (b - a) - p
            free = math.hypot(*d) - 0.5
            k = int((math.atan2(d[1], d[0]) % (2 * math.pi)) * 3 / math.pi + 1e-9) % 6
            if free <= 3.0 and free < best[k][0]:
                best[k] = (free, len(positions) + len(obstacles) + w)
        for k in range(6):
            if best[k][1] < 0:
                assert not r.present[i, k]
            else:
                assert r.body[i, k] == best[k][1]
                assert r.distance[i, k] == pytest.approx(best[k][0])


def test_other_sector_counts():
    r = sensor([[0.0, 2.0, 0.5]], n_sectors=4).sense(np.zeros((1, 2)))
    assert np.flatnonzero(r.present[0]).tolist() == [1]


def test_dense_and_sparse_passes_agree_exactly():
    rng = np.random.default_rng(9)
    obstacles = np.column_stack(
        [rng.uniform(-5, 60, 80), rng.uniform(-10, 10, 80), rng.uniform(0.2, 0.9, 80)]
    )
    s = sensor(obstacles)
    for n in (1, 6, 30, 70):
        positions = np.column_stack([rng.uniform(-4, 60, n), rng.uniform(-9, 9, n)])
        a, b = s._sense_dense(positions), s._sense_sparse(positions)
        for field in ("distance", "direction", "present", "body"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), (n, field)


@pytest.mark.skipif(not __import__("swarm_env._jit")._jit.AVAILABLE,
                    reason="numba not installed")
def test_compiled_kernel_matches_the_numpy_pass_bit_for_bit():
    rng = np.random.default_rng(11)
    obstacles = np.column_stack(
        [rng.uniform(-5, 60, 90), rng.uniform(-10, 10, 90), rng.uniform(0.2, 0.9, 90)]
    )
    s = sensor(obstacles)
    # beyond 48 robots the kernel takes the other robots from a grid; ties between robots at
    # one distance (a lattice) still go to the lowest index, as in the NumPy pass
    lattice = np.stack(np.meshgrid(np.arange(10.0) * 1.5, np.arange(6.0) * 1.5 - 4), -1)
    spread = np.column_stack([np.linspace(-5000, 5000, 60), np.zeros(60)])  # all pairs again
    cases = [np.column_stack([rng.uniform(-5.5, 65, n), rng.uniform(-11, 11, n)])
             for n in (1, 2, 6, 40, 49, 120, 300) for _ in range(5)]
    # robots 1 and 2 at one distance in robot 0's sector 0, robot 2 in an earlier grid cell
    tie = np.vstack([[[0.0, 0.0], [3.0, 2.5], [2.5, 3.0], [-1.2, -8.0]],
                     np.column_stack([np.linspace(30, 58, 50), np.full(50, 8.0)])])
    for positions in [*cases, lattice.reshape(-1, 2), spread, tie]:
        a, b = s._sense_kernel(positions), s._sense_dense(positions)
        for field in ("distance", "direction", "present", "body"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), (len(positions), field)
    assert s._sense_kernel(tie).body[0, 0] == 1
    # exact sector edges and contact
    edge = sensor([[2.0, 0.0, 0.5], [0.0, 2.0, 0.5], [-1.0, 0.0, 0.5]])
    p = np.array([[0.0, 0.0]])
    a, b = edge._sense_kernel(p), edge._sense_dense(p)
    assert np.array_equal(a.body, b.body) and np.array_equal(a.distance, b.distance)


@pytest.mark.skipif(not __import__("swarm_env._jit")._jit.AVAILABLE,
                    reason="numba not installed")
def test_directions_an_ulp_from_a_sector_edge_are_filed_as_the_compiled_scan_files_them():
    """NumPy's SIMD arctan2 differs from the C library's atan2 (the compiled scan's) by an ulp
    in ~7 % of inputs: a direction that close to a (1e-9-shifted) sector edge was filed in the
    next sector by the NumPy passes. Directions placed at the edge, ulp by ulp."""
    from swarm_env.sensors.sectors import _sector_index

    for n_sectors in (4, 6, 7):
        for k in range(n_sectors):
            edge = (k - 1e-9) * 2.0 * math.pi / n_sectors
            angles = edge + np.arange(-40, 41) * 2e-16 * max(1.0, abs(edge))
            dx, dy = np.cos(angles) * 2.5, np.sin(angles) * 2.5
            expected = [int(math.atan2(y, x) % (2.0 * math.pi) * (n_sectors / (2.0 * math.pi))
                            + 1e-9) % n_sectors for x, y in zip(dx.tolist(), dy.tolist(),
                                                                strict=True)]
            assert _sector_index(dy, dx, n_sectors).tolist() == expected
    # a robot the audit found filed apart (numba: sector 4, NumPy: sector 3)
    positions = np.array([[0.0, 0.0], [1.0000000018137998, 1.7320508065216795],
                          [-2.5, -2.5], [-2.5, 2.5], [2.5, -2.5], [0.0, -2.5]])
    s = sensor([])
    a, b, c = s._sense_kernel(positions), s._sense_dense(positions), s._sense_sparse(positions)
    for field in ("distance", "direction", "present", "body"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
        assert np.array_equal(getattr(a, field), getattr(c, field)), field


@pytest.mark.skipif(not __import__("swarm_env._jit")._jit.AVAILABLE,
                    reason="numba not installed")
def test_a_pair_exactly_at_range_is_seen_by_the_sparse_pass_of_a_large_swarm():
    """Beyond 48 robots the sparse NumPy pass takes robot pairs from a grid: its cells were
    exactly range + 2r wide, so a pair at exactly range could fall two cells apart and be
    dropped; the compiled scan's cells are a hair wider."""
    m, a, b = -7.302132862361297, -3.8021328623612978, -0.30213286236129777  # b − a = 3 + 2r
    positions = np.column_stack([np.full(49, m + 1.0), 20.0 + 10.0 * np.arange(49)])
    positions[0], positions[1], positions[2] = [m, 0.0], [a, 0.0], [b, 0.0]
    s = Sensor(np.zeros((0, 3)), np.array([[-1e3, -1e3, 1e3, -1e3]]), 0.25, 3.0, 6,
               bounds=(-1e3, 1e3, -1e3, 1e3))
    kernel, sparse = s._sense_kernel(positions), s._sense_sparse(positions)
    for field in ("distance", "direction", "present", "body"):
        assert np.array_equal(getattr(kernel, field), getattr(sparse, field)), field
    assert sparse.body[1, 0] == 2 and sparse.distance[1, 0] == 3.0
