"""Tests of swarm_env.tuning: Table 1, Figure 3, stability regions, Appendix A, guideline, CLI."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_env.tuning import (
    GuidelineError,
    Tuning,
    adapted_stable,
    from_guideline,
    main,
    max_accel,
    max_accel_component,
    max_decel,
    max_decel_component,
    max_speed,
    max_speed_component,
    order1_boundary,
    order1_stable,
    order2_boundary,
    order2_stable,
    rpso_coefficients,
    rpso_tuning,
    split_coefficients,
    weighted_best,
)

REPO = Path(__file__).resolve().parents[1]
SQRT2 = math.sqrt(2.0)

# Table 1 (rows named by rho = c3/(c1 + c2); the paper's printed labels are swapped).
TABLE1 = [(2.0, 0.2864, 1.1455), (1.0, 0.4296, 0.8591), (0.5, 0.5728, 0.5728)]


# ----------------------------------------------------------------------------- Table 1


@pytest.mark.parametrize(("rho", "c12", "c3"), TABLE1)
def test_table1_reproduced(rho: float, c12: float, c3: float) -> None:
    t = rpso_tuning(2.7, 0.9, 1.0, rho)
    c1, c2, c3_ = t.coefficients
    assert c1 == c2
    assert round(c1, 4) == c12
    assert round(c3_, 4) == c3
    assert round(t.c_hat, 4) == 1.7183
    assert round(t.omega, 4) == 0.1
    assert round(t.U, 4) == 2.7
    assert round(t.U_j, 3) == 1.909
    assert round(t.accel_max, 4) == 2.43
    assert round(t.decel_max, 4) == 4.86
    assert c3_ / (c1 + c2) == pytest.approx(rho, rel=1e-12)
    assert rpso_coefficients(t.c_hat, rho) == pytest.approx(t.coefficients, rel=1e-12)


def test_table1_labels_are_swapped() -> None:
    """rho = 2 (printed as "c3 << c1 + c2") actually has c3 > c1 + c2, and vice versa."""
    c1, c2, c3 = rpso_tuning(2.7, 0.9, 1.0, 2.0).coefficients
    assert c3 > 1.9 * (c1 + c2)
    c1, c2, c3 = rpso_tuning(2.7, 0.9, 1.0, 0.5).coefficients
    assert c3 < 0.6 * (c1 + c2)


def test_table1_chat_from_guideline_formula() -> None:
    t = from_guideline(2.7, 0.9, 1.0)
    assert t.c_hat == pytest.approx(2.43 / SQRT2, rel=1e-12)
    assert t.coefficients == pytest.approx((t.c_hat / 2, t.c_hat / 2), rel=1e-12)
    assert t.accel_max_j == pytest.approx(t.c_hat, rel=1e-12)  # dt = 1
    assert t.decel_max_j == pytest.approx(2 * t.c_hat, rel=1e-12)


# ----------------------------------------------------------------------------- Figure 3


def test_figure3_numbers() -> None:
    assert max_speed_component(0.6, 4.0) == pytest.approx(10.0, rel=1e-12)
    assert max_accel_component(4.0, 1.0) == pytest.approx(4.0, rel=1e-12)
    assert max_decel_component(0.6, 4.0, 1.0) == pytest.approx(8.0, rel=1e-12)
    # Magnitude forms (eqs. 28-30) carry sqrt(d).
    assert max_speed(0.6, 4.0, 2) == pytest.approx(10.0 * SQRT2, rel=1e-12)
    assert max_accel(4.0, 1.0, 2) == pytest.approx(4.0 * SQRT2, rel=1e-12)
    assert max_decel(0.6, 4.0, 1.0, 2) == pytest.approx(8.0 * SQRT2, rel=1e-12)
    assert max_decel(0.6, 4.0, 1.0, 3) == pytest.approx(8.0 * math.sqrt(3), rel=1e-12)


def test_decel_component_has_no_sqrt_d() -> None:
    """Erratum of eq. 27: per component |A-_j| = 2 c_hat/dt, independent of d and omega."""
    for omega in (0.0, 0.3, 0.9):
        assert max_decel_component(omega, 1.5, 0.5) == pytest.approx(6.0, rel=1e-12)
    assert max_decel_component(0.6, 4.0, 1.0) != pytest.approx(8.0 * SQRT2)


def test_extreme_cases_broadcast_over_arrays() -> None:
    omega = np.array([0.0, 0.5, 0.6])
    c_hat = np.array([[1.0], [4.0]])
    u = max_speed_component(omega, c_hat)
    assert isinstance(u, np.ndarray) and u.shape == (2, 3)
    np.testing.assert_allclose(u[1], [4.0, 8.0, 10.0])
    np.testing.assert_allclose(max_decel(omega, c_hat, 2.0, dims=1), np.broadcast_to(c_hat, (2, 3)))
    assert isinstance(max_accel(1.0, 1.0), float)


# ----------------------------------------------------------------------------- stability regions


def test_order1_boundaries() -> None:
    assert order1_boundary(0.5) == 6.0
    assert order1_stable(0.5, 5.999) is True
    assert order1_stable(0.5, np.nextafter(6.0, 0.0)) is True
    assert order1_stable(0.5, 6.0) is False
    assert order1_stable(0.5, 6.001) is False
    assert order1_stable(0.5, 0.0) is False
    assert order1_stable(0.5, 1e-12) is True
    assert order1_stable(-1.0, 0.1) is False
    assert order1_stable(-0.999, 0.003) is True
    assert order1_stable(1.0, 1.0) is False
    assert order1_stable(0.999, 7.99) is True
    assert order1_stable(0.0, -1.0) is False


def test_order2_boundaries() -> None:
    assert order2_boundary(0.5) == 4.0  # 24 * 0.75 / 4.5
    assert order2_boundary(0.0) == pytest.approx(24.0 / 7.0)
    assert order2_stable(0.5, 3.999) is True
    assert order2_stable(0.5, 4.0) is False
    assert order2_stable(0.5, 4.001) is False
    assert order2_stable(0.5, 0.0) is False
    assert order2_stable(0.0, 3.42) is True
    assert order2_stable(0.0, 3.43) is False
    assert order2_stable(-1.0, 1e-9) is False
    assert order2_stable(1.0, 1e-9) is False
    assert order2_stable(0.99, 0.1) is True
    # In the order-1 region but outside the order-2 region.
    assert order1_stable(0.5, 5.0) and not order2_stable(0.5, 5.0)


def test_adapted_region() -> None:
    assert adapted_stable(0.0, 1.0) is True
    assert adapted_stable(-1e-12, 1.0) is False
    assert adapted_stable(np.nextafter(1.0, 0.0), 1.0) is True
    assert adapted_stable(1.0, 1.0) is False
    assert adapted_stable(-1.0, 1.0) is False
    assert adapted_stable(0.5, 0.0) is False
    assert adapted_stable(0.5, 5e-324) is True
    assert adapted_stable(0.5, -1.0) is False
    assert adapted_stable(0.5, 1e6) is True  # no upper bound on c_hat (eq. 16)
    assert order1_stable(0.5, 1e6) is False


def test_stability_broadcasting() -> None:
    omega = np.array([-1.0, 0.0, 0.5, 1.0])[:, None]
    c_hat = np.array([0.0, 3.0, 4.0, 5.0, 7.0])
    o1, o2, ad = (
        order1_stable(omega, c_hat),
        order2_stable(omega, c_hat),
        adapted_stable(omega, c_hat),
    )
    for res in (o1, o2, ad):
        assert isinstance(res, np.ndarray) and res.dtype == np.bool_ and res.shape == (4, 5)
    np.testing.assert_array_equal(o1[2], [False, True, True, True, False])
    np.testing.assert_array_equal(o2[2], [False, True, False, False, False])
    np.testing.assert_array_equal(ad[1], [False, True, True, True, True])
    assert not o1[[0, 3]].any() and not o2[[0, 3]].any() and not ad[[0, 3]].any()
    np.testing.assert_allclose(order1_boundary(np.array([-1.0, 0.0, 1.0])), [0.0, 4.0, 8.0])
    np.testing.assert_allclose(order2_boundary(np.array([-1.0, 1.0])), [0.0, 0.0], atol=1e-15)


@given(st.floats(-1.5, 1.5), st.floats(-1.0, 10.0))
def test_order2_region_inside_order1(omega: float, c_hat: float) -> None:
    if order2_stable(omega, c_hat):
        assert order1_stable(omega, c_hat)


def test_order2_region_inside_order1_on_a_grid() -> None:
    """The same on a fixed grid, where the order-2 region is known to be non-empty (so the
    implication above is not only ever tested vacuously)."""
    omega, c_hat = np.meshgrid(np.linspace(-1.5, 1.5, 301), np.linspace(-1.0, 10.0, 221))
    o2 = order2_stable(omega, c_hat)
    assert o2.sum() > 1000 and (~o2).sum() > 1000
    assert order1_stable(omega, c_hat)[o2].all()


@pytest.mark.parametrize("fn", [order1_stable, order2_stable, adapted_stable])
def test_stability_rejects_non_numbers(fn) -> None:
    with pytest.raises(ValueError, match="omega"):
        fn("0.5", 1.0)
    with pytest.raises(ValueError, match="c_hat"):
        fn(0.5, None)


# ----------------------------------------------------------------------------- Appendix A


@pytest.mark.parametrize(("omega", "c_hat"), [(0.6, 4.0), (0.1, 1.7182694782833106), (0.0, 2.0)])
def test_theorem1_flat_out_recurrence(omega: float, c_hat: float) -> None:
    u_j = max_speed_component(omega, c_hat)
    u, history = 0.0, []
    for _ in range(400):
        u = omega * u + c_hat  # eq. A5 with r = 1, sgn = +1
        history.append(u)
    h = np.array(history)
    assert np.all(h <= u_j * (1 + 1e-14))  # never exceeds U_j from rest
    assert np.all(np.diff(h) >= 0.0)
    assert abs(h[-1] - u_j) < 1e-9
    # Mirror image: flat out in the negative direction tends to -U_j.
    u = 0.0
    for _ in range(400):
        u = omega * u - c_hat
    assert abs(u + u_j) < 1e-9


@pytest.mark.parametrize(
    ("omega", "c_hat", "dt"), [(0.6, 4.0, 1.0), (0.1, 1.7183, 1.0), (0.3, 2.0, 0.1)]
)
def test_theorem2_accel_and_decel(omega: float, c_hat: float, dt: float) -> None:
    # From rest with the term at +c_hat (eq. A7).
    u1 = omega * 0.0 + c_hat
    assert (u1 - 0.0) / dt == pytest.approx(max_accel_component(c_hat, dt), rel=1e-12)
    # From U_j with the term at -c_hat (eq. A8): -2 c_hat/dt, not -2 c_hat sqrt(d)/dt.
    u_j = max_speed_component(omega, c_hat)
    a = ((omega * u_j - c_hat) - u_j) / dt
    assert a == pytest.approx(-max_decel_component(omega, c_hat, dt), rel=1e-12)
    assert a == pytest.approx(-2.0 * c_hat / dt, rel=1e-12)
    assert a != pytest.approx(-2.0 * c_hat * SQRT2 / dt, rel=1e-3)


def test_bounds_hold_under_random_updates() -> None:
    """Generalized adapted RPSO (eq. 35) with random r ~ U(0,1) and random signs in {-1, 0, 1}."""
    rng = np.random.default_rng(20210401)
    t = rpso_tuning(2.7, 0.9, 1.0, 1.0)
    c = np.array(t.coefficients)
    n_robots, d, steps = 200, t.dims, 300
    u = rng.uniform(-t.U_j, t.U_j, size=(n_robots, d))
    tol = 1 + 1e-12
    max_du = 0.0
    for _ in range(steps):
        r = rng.uniform(0.0, 1.0, size=(len(c), n_robots, d))
        s = rng.integers(-1, 2, size=(len(c), n_robots, d))
        new = t.omega * u + np.einsum("i,ird->rd", c, r * s)
        du = (new - u) / t.dt
        assert np.all(np.abs(new) <= t.U_j * tol)
        assert np.all(np.abs(du) <= t.decel_max_j * tol)
        assert np.all((np.abs(new) - np.abs(u)) / t.dt <= t.accel_max_j * tol)
        assert np.all(np.linalg.norm(new, axis=1) <= t.U * tol)
        assert np.all(np.linalg.norm(du, axis=1) <= t.decel_max * tol)
        max_du = max(max_du, float(np.abs(du).max()))
        u = new
    assert max_du > 0.8 * t.decel_max_j  # the bound is not vacuous


def test_bounds_with_extreme_terms_are_tight() -> None:
    """Randomly flat-out signs (r = 1) reach close to U_j and to the decel bound."""
    rng = np.random.default_rng(7)
    omega, c_hat, dt = 0.6, 4.0, 1.0
    u_j, dec = max_speed_component(omega, c_hat), max_decel_component(omega, c_hat, dt)
    u = np.zeros(1000)
    peak_u = peak_a = 0.0
    for _ in range(200):
        s = np.where(rng.random(u.shape) < 0.95, np.sign(u + 1e-300), -np.sign(u + 1e-300))
        new = omega * u + c_hat * s
        assert np.all(np.abs(new) <= u_j * (1 + 1e-12))
        assert np.all(np.abs(new - u) / dt <= dec * (1 + 1e-12))
        peak_u = max(peak_u, float(np.abs(new).max()))
        peak_a = max(peak_a, float(np.abs(new - u).max() / dt))
        u = new
    assert peak_u > 0.999 * u_j
    assert peak_a > 0.99 * dec


# ----------------------------------------------------------------------------- extreme-case errors


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: max_speed_component(1.0, 1.0), "omega"),
        (lambda: max_speed_component(-0.1, 1.0), "omega"),
        (lambda: max_speed_component(float("nan"), 1.0), "omega"),
        (lambda: max_speed_component(0.5, 0.0), "c_hat"),
        (lambda: max_speed_component(0.5, -2.0), "c_hat"),
        (lambda: max_speed_component(0.5, float("inf")), "c_hat"),
        (lambda: max_speed_component(np.array([0.2, 1.3]), 1.0), "omega"),
        (lambda: max_speed_component("a", 1.0), "omega"),
        (lambda: max_speed(0.5, 1.0, 0), "dims"),
        (lambda: max_speed(0.5, 1.0, 2.0), "dims"),
        (lambda: max_speed(0.5, 1.0, True), "dims"),
        (lambda: max_speed(1.5, 1.0), "omega"),
        (lambda: max_speed(0.5, -1.0), "c_hat"),
        (lambda: max_accel_component(0.0, 1.0), "c_hat"),
        (lambda: max_accel_component(1.0, 0.0), "dt"),
        (lambda: max_accel_component(1.0, -1.0), "dt"),
        (lambda: max_accel(1.0, 1.0, -3), "dims"),
        (lambda: max_accel(1.0, float("nan")), "dt"),
        (lambda: max_accel(-1.0, 1.0), "c_hat"),
        (lambda: max_decel_component(1.0, 1.0, 1.0), "omega"),
        (lambda: max_decel_component(0.5, 0.0, 1.0), "c_hat"),
        (lambda: max_decel_component(0.5, 1.0, 0.0), "dt"),
        (lambda: max_decel(0.5, 1.0, 1.0, 0), "dims"),
        (lambda: max_decel(-0.5, 1.0, 1.0), "omega"),
        (lambda: max_decel(0.5, 1.0, -1.0), "dt"),
        (lambda: max_decel(0.5, -1.0, 1.0), "c_hat"),
    ],
)
def test_extreme_case_errors_name_argument(call, name: str) -> None:
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        call()


def test_error_reports_bad_value() -> None:
    with pytest.raises(ValueError, match=r"omega must be in \[0, 1\).*got 1\.3"):
        max_speed_component(np.array([0.2, 1.3]), 1.0)
    with pytest.raises(ValueError, match=r"dt .*got -2\.0"):
        max_accel_component(1.0, -2.0)


# ----------------------------------------------------------------------------- coefficients


def test_split_coefficients() -> None:
    assert split_coefficients(6.0, (1, 2, 3)) == pytest.approx((1.0, 2.0, 3.0))
    assert split_coefficients(1.0, [1.0, 0.0]) == (1.0, 0.0)
    assert split_coefficients(2.0, np.array([5.0])) == (2.0,)
    out = split_coefficients(1.7, (0.3, 0.3, 0.4, 7.0))
    assert len(out) == 4 and all(isinstance(x, float) for x in out)
    assert math.fsum(out) == pytest.approx(1.7, rel=1e-15)


@pytest.mark.parametrize(
    ("c_hat", "ratios", "name"),
    [
        (0.0, (1, 1), "c_hat"),
        (-1.0, (1, 1), "c_hat"),
        (float("nan"), (1, 1), "c_hat"),
        (1.0, (), "ratios"),
        (1.0, (0.0, 0.0), "ratios"),
        (1.0, (1.0, -0.5), "ratios"),
        (1.0, (1.0, float("inf")), "ratios"),
        (1.0, ((1.0, 2.0), (3.0, 4.0)), "ratios"),
        (1.0, ("a", "b"), "ratios"),
    ],
)
def test_split_coefficients_errors(c_hat, ratios, name: str) -> None:
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        split_coefficients(c_hat, ratios)


@given(
    st.floats(1e-6, 1e3),
    st.lists(st.floats(0.0, 1e3), min_size=1, max_size=6).filter(lambda r: sum(r) > 1e-9),
)
def test_split_coefficients_property(c_hat: float, ratios: list[float]) -> None:
    out = split_coefficients(c_hat, ratios)
    assert math.fsum(out) == pytest.approx(c_hat, rel=1e-12)
    i = int(np.argmax(ratios))
    for ci, ri in zip(out, ratios, strict=True):
        assert ci * ratios[i] == pytest.approx(out[i] * ri, rel=1e-9, abs=1e-300)


def test_rpso_coefficients() -> None:
    c1, c2, c3 = rpso_coefficients(3.0, 1.0)
    assert (c1, c2, c3) == pytest.approx((0.75, 0.75, 1.5))
    assert rpso_coefficients(3.0, 0.0) == (1.5, 1.5, 0.0)
    c1, c2, c3 = rpso_coefficients(1.0, 4.0)
    assert c1 == c2 and c3 / (c1 + c2) == pytest.approx(4.0) and c1 + c2 + c3 == pytest.approx(1.0)
    with pytest.raises(ValueError, match="^rho"):
        rpso_coefficients(1.0, -0.1)
    with pytest.raises(ValueError, match="^rho"):
        rpso_coefficients(1.0, float("nan"))
    with pytest.raises(ValueError, match="^c_hat"):
        rpso_coefficients(0.0, 1.0)


def test_weighted_best() -> None:
    pts = np.array([[0.0, 0.0], [4.0, 8.0]])
    np.testing.assert_allclose(weighted_best(pts, [1.0, 3.0]), [3.0, 6.0])
    np.testing.assert_allclose(weighted_best(pts, [0.0, 2.0]), [4.0, 8.0])
    # Table 1 rho = 1: c = (1/4, 1/4, 1/2) of c_hat.
    three = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
    np.testing.assert_allclose(weighted_best(three, rpso_coefficients(1.0, 1.0)), [0.5, 1.0])
    # (n, ..., d) with shared coefficients.
    batch = np.arange(2 * 5 * 3, dtype=float).reshape(2, 5, 3)
    out = weighted_best(batch, [1.0, 1.0])
    assert out.shape == (5, 3)
    np.testing.assert_allclose(out, batch.mean(axis=0))
    # Per-robot coefficients, shape (n, robots).
    per = np.array([[1.0, 0.0, 1.0, 2.0, 1.0], [0.0, 1.0, 1.0, 2.0, 3.0]])
    out = weighted_best(batch, per)
    np.testing.assert_allclose(out[0], batch[0, 0])
    np.testing.assert_allclose(out[1], batch[1, 1])
    np.testing.assert_allclose(out[4], 0.25 * batch[0, 4] + 0.75 * batch[1, 4])


@pytest.mark.parametrize(
    ("points", "coefficients", "name"),
    [
        (np.zeros((2, 2)), [1.0], "coefficients"),
        (np.zeros((2, 2)), [[1.0, 1.0]], "coefficients"),
        (np.zeros((2, 2)), [1.0, -1.0], "coefficients"),
        (np.zeros((2, 2)), [0.0, 0.0], "coefficients"),
        (np.zeros((2, 2)), [1.0, float("nan")], "coefficients"),
        (np.zeros((2, 2)), 1.0, "coefficients"),
        (np.zeros(2), [1.0, 1.0], "points"),
        (np.array([[0.0, np.inf], [0.0, 0.0]]), [1.0, 1.0], "points"),
        ([["a", "b"], ["c", "d"]], [1.0, 1.0], "points"),
    ],
)
def test_weighted_best_errors(points, coefficients, name: str) -> None:
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        weighted_best(points, coefficients)


# ----------------------------------------------------------------------------- Tuning


def test_tuning_properties_and_to_dict() -> None:
    t = Tuning(omega=0.6, c_hat=4.0, coefficients=(1.0, 1.0, 2.0), dt=1.0, dims=2)
    assert t.U_j == pytest.approx(10.0)
    assert t.U == pytest.approx(10.0 * SQRT2)
    assert t.accel_max_j == pytest.approx(4.0) and t.accel_max == pytest.approx(4.0 * SQRT2)
    assert t.decel_max_j == pytest.approx(8.0) and t.decel_max == pytest.approx(8.0 * SQRT2)
    assert t.beta == pytest.approx(0.4)
    d = t.to_dict()
    assert set(d) == {
        "omega", "c_hat", "c1", "c2", "c3", "U", "U_j", "accel_max", "accel_max_j",
        "decel_max", "decel_max_j", "dt", "dims", "beta",
    }  # fmt: skip
    assert (d["c1"], d["c2"], d["c3"]) == (1.0, 1.0, 2.0)
    assert d["decel_max_j"] == pytest.approx(8.0) and d["dims"] == 2
    assert json.loads(json.dumps(d)) == d
    assert all(type(v) in (float, int) for v in d.values())
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.omega = 0.5  # type: ignore[misc]


def test_tuning_to_dict_n_terms_and_normalization() -> None:
    t = Tuning(np.float64(0.2), 5, [1, 1, 1, 1, 1], 0.5, np.int64(3))
    d = t.to_dict()
    assert [k for k in d if k.startswith("c") and k[1:].isdigit()] == ["c1", "c2", "c3", "c4", "c5"]
    assert type(t.omega) is float and type(t.dims) is int and t.coefficients == (1.0,) * 5
    json.dumps(d)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"omega": 1.0}, "omega"),
        ({"omega": -0.01}, "omega"),
        ({"omega": float("nan")}, "omega"),
        ({"omega": "0.5"}, "omega"),
        ({"c_hat": 0.0, "coefficients": (0.0, 0.0)}, "c_hat"),
        ({"c_hat": -1.0, "coefficients": (-0.5, -0.5)}, "c_hat"),
        ({"coefficients": (1.0, 1.5)}, "coefficients"),
        ({"coefficients": (3.0, -1.0)}, "coefficients"),
        ({"coefficients": ()}, "coefficients"),
        ({"coefficients": (1.0, float("nan"))}, "coefficients"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -1.0}, "dt"),
        ({"dt": float("inf")}, "dt"),
        ({"dims": 0}, "dims"),
        ({"dims": 1.5}, "dims"),
        ({"dims": True}, "dims"),
    ],
)
def test_tuning_validation(kwargs: dict, name: str) -> None:
    base = {"omega": 0.5, "c_hat": 2.0, "coefficients": (1.0, 1.0), "dt": 1.0, "dims": 2}
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        Tuning(**{**base, **kwargs})


def test_tuning_sum_tolerance() -> None:
    Tuning(0.5, 2.0, (1.0, 1.0 + 1e-10), 1.0, 2)  # within 1e-9 relative
    with pytest.raises(ValueError, match="sum"):
        Tuning(0.5, 2.0, (1.0, 1.0 + 1e-8), 1.0, 2)


# ----------------------------------------------------------------------------- guideline


@settings(max_examples=200)
@given(
    u=st.floats(1e-3, 1e3),
    beta=st.floats(1e-6, 1.0),
    dt=st.floats(1e-3, 1e2),
    dims=st.integers(1, 6),
    ratios=st.lists(st.floats(0.01, 10.0), min_size=1, max_size=5),
)
def test_guideline_round_trip(u: float, beta: float, dt: float, dims: int, ratios) -> None:
    t = from_guideline(u, beta, dt, dims, ratios)
    assert adapted_stable(t.omega, t.c_hat)
    assert max_speed(t.omega, t.c_hat, dims) == pytest.approx(u, rel=1e-9)
    assert max_accel(t.c_hat, dt, dims) == pytest.approx(beta * u / dt, rel=1e-9)
    assert max_decel(t.omega, t.c_hat, dt, dims) == pytest.approx(2 * beta * u / dt, rel=1e-9)
    assert t.U == pytest.approx(u, rel=1e-9)
    assert t.beta == pytest.approx(beta, rel=1e-9)
    assert len(t.coefficients) == len(ratios)
    assert math.fsum(t.coefficients) == pytest.approx(t.c_hat, rel=1e-12)
    # eq. 32: omega = 1 - A+ dt / U
    assert t.omega == pytest.approx(1 - t.accel_max * dt / t.U, abs=1e-9)


def test_guideline_beta_one_gives_omega_zero() -> None:
    t = from_guideline(3.0, 1.0, 1.0, dims=1)
    assert t.omega == 0.0 and t.c_hat == pytest.approx(3.0) and t.U == pytest.approx(3.0)


def test_guideline_physical_limits_at_the_limit_pass() -> None:
    t = from_guideline(2.7, 0.9, 1.0, physical_max_speed=2.7, physical_max_accel=4.86)
    assert t.U == pytest.approx(2.7)
    rpso_tuning(2.7, 0.9, 1.0, 2.0, physical_max_speed=3.0, physical_max_accel=100.0)


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        ((2.7, 1.5, 1.0), {}, r"beta=1\.5.*eq\. 16.*smaller dt"),
        ((2.7, 1.0 + 1e-12, 1.0), {}, r"beta"),
        ((2.7, 0.0, 1.0), {}, r"beta=0\.0.*eq\. 16"),
        ((2.7, -0.3, 1.0), {}, r"beta"),
        ((2.7, float("nan"), 1.0), {}, r"^beta"),
        ((2.7, 1e-300, 1.0), {}, r"eq\. 16.*step 5"),  # omega rounds to 1
        ((0.0, 0.9, 1.0), {}, r"^max_speed"),
        ((-2.7, 0.9, 1.0), {}, r"^max_speed"),
        ((float("inf"), 0.9, 1.0), {}, r"^max_speed"),
        ((2.7, 0.9, 0.0), {}, r"^dt"),
        ((2.7, 0.9, -1.0), {}, r"^dt"),
        ((2.7, 0.9, 1.0, 0), {}, r"^dims"),
        ((2.7, 0.9, 1.0, 2.5), {}, r"^dims"),
        ((2.7, 0.9, 1.0, 2, (0.0, 0.0)), {}, r"^ratios"),
        ((2.7, 0.9, 1.0, 2, (1.0, -1.0)), {}, r"^ratios"),
        ((2.7, 0.9, 1.0), {"physical_max_speed": 2.0}, r"U = 2\.7 exceeds physical_max_speed = 2"),
        ((2.7, 0.9, 1.0), {"physical_max_speed": 0.0}, r"^physical_max_speed"),
        ((2.7, 0.9, 1.0), {"physical_max_accel": 2.0}, r"A\+ = .*2\.43.*physical_max_accel = 2"),
        ((2.7, 0.9, 1.0), {"physical_max_accel": 3.0}, r"\|A-\| = 2\*A\+ = 4\.86"),
        ((2.7, 0.9, 1.0), {"physical_max_accel": 4.85}, r"physical_max_accel"),
        ((2.7, 0.9, 1.0), {"physical_max_accel": -1.0}, r"^physical_max_accel"),
        ((2.7, 0.9, 1.0), {"physical_max_accel": float("nan")}, r"^physical_max_accel"),
    ],
)
def test_guideline_errors(args, kwargs, match: str) -> None:
    with pytest.raises(GuidelineError, match=match) as info:
        from_guideline(*args, **kwargs)
    assert "\n" not in str(info.value)
    assert isinstance(info.value, ValueError)


def test_rpso_tuning_errors() -> None:
    with pytest.raises(GuidelineError, match="^rho"):
        rpso_tuning(2.7, 0.9, 1.0, -1.0)
    with pytest.raises(GuidelineError, match="^rho"):
        rpso_tuning(2.7, 0.9, 1.0, float("inf"))
    with pytest.raises(GuidelineError, match="beta"):
        rpso_tuning(2.7, 2.0, 1.0, 1.0)
    with pytest.raises(GuidelineError, match="physical_max_speed"):
        rpso_tuning(2.7, 0.9, 1.0, 1.0, physical_max_speed=1.0)


def test_rpso_tuning_rho_zero_and_dims() -> None:
    t = rpso_tuning(2.7, 0.9, 1.0, 0.0, dims=3)
    assert t.coefficients[2] == 0.0 and t.coefficients[0] == t.coefficients[1]
    assert t.c_hat == pytest.approx(2.43 / math.sqrt(3))
    assert t.U == pytest.approx(2.7)


# ----------------------------------------------------------------------------- CLI


def _run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarm_env.tuning", *args],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=60,
        check=False,
    )


@pytest.mark.parametrize(("rho", "c12", "c3"), TABLE1)
def test_cli_table1(rho: float, c12: float, c3: float) -> None:
    proc = _run_cli("--max-speed", "2.7", "--beta", "0.9", "--dt", "1", "--ratio", str(rho))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    out = json.loads(proc.stdout)
    assert proc.stdout.startswith("{\n  ")  # indent 2
    assert round(out["c1"], 4) == c12 and round(out["c2"], 4) == c12
    assert round(out["c3"], 4) == c3
    assert round(out["c_hat"], 4) == 1.7183
    assert round(out["omega"], 4) == 0.1
    assert round(out["U"], 4) == 2.7 and round(out["U_j"], 3) == 1.909
    assert round(out["accel_max"], 4) == 2.43 and round(out["decel_max"], 4) == 4.86
    assert out["dims"] == 2 and out["dt"] == 1.0
    expected = rpso_tuning(2.7, 0.9, 1.0, rho).to_dict()
    assert set(expected) <= set(out)
    for key, value in expected.items():
        assert out[key] == pytest.approx(value, rel=1e-15)


def test_cli_in_process_defaults_and_rho_zero(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--max-speed", "2.7", "--beta", "0.9", "--dt", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert round(out["c1"], 4) == 0.4296 and round(out["c3"], 4) == 0.8591  # default rho = 1
    assert main(["--max-speed", "2.7", "--beta", "0.9", "--dt", "1", "--ratio", "0"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["c3"] == 0.0
    assert main(["--max-speed", "2.7", "--beta", "0.9", "--dt", "1", "--dims", "3"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["dims"] == 3 and out["c_hat"] == pytest.approx(2.43 / math.sqrt(3))


BASE = ["--max-speed", "2.7", "--beta", "0.9", "--dt", "1"]


def _with(flag: str, value: str) -> list[str]:
    args = list(BASE)
    if flag in args:
        args[args.index(flag) + 1] = value
    else:
        args += [flag, value]
    return args


CLI_ERRORS = [
    (_with("--beta", "1.5"), "beta"),
    (_with("--beta", "0"), "beta"),
    (_with("--beta", "-1"), "beta"),
    (_with("--beta", "nan"), "beta"),
    (_with("--beta", "abc"), "--beta"),
    (_with("--max-speed", "-2.7"), "max_speed"),
    (_with("--max-speed", "0"), "max_speed"),
    (_with("--dt", "0"), "dt"),
    (_with("--dims", "0"), "dims"),
    (_with("--dims", "2.5"), "--dims"),
    (_with("--ratio", "-1"), "rho"),
    (_with("--physical-max-speed", "2"), "physical_max_speed"),
    (_with("--physical-max-accel", "3"), "physical_max_accel"),
    (["--beta", "0.9", "--dt", "1"], "--max-speed"),
    (_with("--bogus", "1"), "--bogus"),
]


@pytest.mark.parametrize(("argv", "name"), CLI_ERRORS)
def test_cli_errors_in_process(argv: list[str], name: str, capsys) -> None:
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert name in lines[0]


@pytest.mark.parametrize(
    ("argv", "name"), [CLI_ERRORS[0], CLI_ERRORS[4], CLI_ERRORS[12], CLI_ERRORS[13]]
)
def test_cli_errors_subprocess(argv: list[str], name: str) -> None:
    proc = _run_cli(*argv)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and name in lines[0]
