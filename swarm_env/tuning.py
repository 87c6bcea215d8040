"""Parameter tuning theory of the adapted PSO (Rossides, Metcalfe & Hunter 2021, Sections 2.1-3.5).

Theory in brief
---------------
Classic PSO (eq. 2) is tuned for convergence: with the behaviour coefficient ``c_hat = c1 + c2``
(eq. 7), order-1 stability needs ``-1 < omega < 1`` and ``0 < c_hat < 4(omega + 1)`` (eq. 6), and
order-2 stability the tighter ``0 < c_hat < 24(1 - omega^2)/(7 - 5 omega)`` (eq. 8); Figure 1 plots
both regions.

The adapted PSO (eq. 13) passes every attraction term through ``sgn``, so each term is bounded.
Its stability region widens to ``0 <= omega < 1`` and ``c_hat > 0`` (eq. 16). Collapsing the terms
into one (eq. 17 for two terms, eqs. 35-37 for n terms, ``c_hat = c1 + ... + cn``), every velocity
component obeys ``u <- omega u + c_hat r s`` with ``r`` in [0, 1] and ``s`` in {-1, 0, 1}. Pushing
that recurrence flat out (Appendix A) gives the extreme cases of Section 3.3.3 per component:

* maximum speed ``U_j = c_hat/(1 - omega)`` (eq. 25, Theorem 1): approached, never exceeded;
* maximum acceleration from rest ``A+_j = c_hat/dt`` (eq. 26, eq. A7);
* maximum deceleration ``A-_j = ((omega - 1) U_j - c_hat)/dt = -2 c_hat/dt`` (eq. A8), braking
  from ``U_j`` with the whole stochastic term reversed.

A vector with every component at its extreme has magnitude ``sqrt(d)`` times larger
(eqs. 28-30). Inverting these relations (eqs. 31-34) gives the guideline of Section 3.5: pick the
desired top speed ``U`` and a fraction ``beta`` in (0, 1], then ``A+ = beta U/dt`` (eq. 33),
``c_hat = A+ dt/sqrt(d)`` (eq. 31) and ``omega = 1 - beta`` (eq. 34), and split ``c_hat`` over the
terms (eq. 37).

Sign convention: the paper writes the deceleration as a non-positive number (``A- <= 0``). Every
function and property here returns a *positive magnitude*; the deceleration is ``-decel``.

Two errata of the paper are honoured here
-----------------------------------------
1. Eq. 27 (and eq. A9) print the per-component deceleration as ``-2 c_hat sqrt(d)/dt``. Substituting
   eq. A6 into eq. A8 gives ``-2 c_hat/dt``; the ``sqrt(d)`` belongs only to the magnitude form
   eq. 30 (``|A-| = 2 c_hat sqrt(d)/dt = 2 A+``). Figure 3's caption agrees with the corrected
   value (omega = 0.6, c_hat = 4, dt = 1 gives |A-_j| = 8, not 8 sqrt(2)).
2. Table 1's row labels are swapped: the row printed as "c3 << c1 + c2" holds
   ``rho = c3/(c1 + c2) = 2`` and the one printed as "c3 >> c1 + c2" holds ``rho = 0.5``.
   This module names cases by ``rho`` only (:func:`rpso_coefficients`, :func:`rpso_tuning`).

Robot models
------------
The bounds above are the *commands'*. A robot model decides what of them the robot executes
(:mod:`swarm_env.robots`):

* ``holonomic``: any command of magnitude <= max_speed, at acceleration <= max_accel: the
  guideline holds as written when A+ and |A-| fit max_accel (Table 1: 2.43 and 4.86 <= 5).
* ``mecanum``: the wheel-speed limit makes the top speed direction-dependent, a diamond
  ``|v_x| + |v_y| <= V`` in the body frame (V = r omega_max = 3 m/s along an axis,
  ``V/sqrt(2)`` at 45 degrees; :func:`mecanum_speed_bound`), and the wheel-force limit makes the
  acceleration the same diamond (:func:`mecanum_accel_bound`). The adapted PSO's commands fill
  the box ``[-U_j, U_j]^2`` (eq. 25) and its sgn terms push them to the corners, i.e. the
  diagonals, exactly where the mecanum robot is slowest: the box fits the diamond only for
  ``2 U_j <= V``, i.e. ``U <= V/sqrt(2)`` (eq. 28). :func:`mecanum_desired_speed` is that
  bound with Table 1's 0.9 margin (1.909 m/s instead of 2.7 m/s) and :func:`mecanum_tuning`
  the guideline run on it, its acceleration checked against the diagonal force limit.
* ``diff_drive``: the robot executes the part of the command along its heading (``v = |u| cos
  e``), so eq. 28 still bounds its speed but a command that changes direction by an angle e
  costs a turn of up to ``min(|e|, pi - |e|)`` at <= omega_max; a reversal (sgn flips) is a
  linear deceleration at <= max_accel. What the bounds of eqs. 25-30 become is measured, not
  derived (``results/robot_models.md``).

Command line::

    python -m swarm_env.tuning --max-speed 2.7 --beta 0.9 --dt 1 --ratio 2

prints the tuning as JSON; inputs outside the guideline print ``error: <reason>`` and exit with 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "GuidelineError",
    "Tuning",
    "adapted_stable",
    "from_guideline",
    "main",
    "max_accel",
    "max_accel_component",
    "max_decel",
    "max_decel_component",
    "max_speed",
    "max_speed_component",
    "mecanum_accel_bound",
    "mecanum_desired_speed",
    "mecanum_speed_bound",
    "mecanum_tuning",
    "order1_boundary",
    "order1_stable",
    "order2_boundary",
    "order2_stable",
    "rpso_coefficients",
    "rpso_tuning",
    "split_coefficients",
    "weighted_best",
]

# Relative slack when comparing derived values with user-given limits, so that a limit equal to
# the requested value (e.g. physical max accel 4.86 for |A-| = 2 * 0.9 * 2.7) is not rejected for
# a last-bit rounding difference.
_LIMIT_RTOL = 1e-12
# Tolerance of Tuning's "coefficients sum to c_hat" check (eq. 37).
_SUM_RTOL = 1e-9

FloatOrArray = float | NDArray[np.float64]
BoolOrArray = bool | NDArray[np.bool_]


class GuidelineError(ValueError):
    """The guideline of Section 3.5 cannot be met for the requested inputs (one-line reason)."""


# --------------------------------------------------------------------------------------------
# Input validation helpers
# --------------------------------------------------------------------------------------------


def _as_real(name: str, value: Any, exc: type[ValueError] = ValueError) -> NDArray[np.float64]:
    """``value`` as a float array; reject strings, booleans, complex and non-numeric objects."""
    try:
        raw = np.asarray(value)
    except Exception as err:  # ragged sequences and the like
        raise exc(f"{name} must be a real number or array of real numbers, got {value!r}") from err
    if raw.dtype.kind not in "iuf":
        raise exc(f"{name} must be a real number or array of real numbers, got {value!r}")
    return raw.astype(np.float64, copy=False)


def _require(
    name: str,
    arr: NDArray[np.float64],
    ok: NDArray[np.bool_],
    requirement: str,
    exc: type[ValueError] = ValueError,
) -> None:
    """Raise ``exc`` naming ``name`` and the first offending value where ``ok`` is False."""
    ok = np.broadcast_to(ok, arr.shape)
    if not np.all(ok):
        bad = float(arr[~ok].ravel()[0]) if arr.ndim else float(arr)
        where = "" if arr.ndim == 0 else " (first bad element)"
        raise exc(f"{name} must be {requirement}, got {bad!r}{where}")


def _omega(value: Any, exc: type[ValueError] = ValueError) -> NDArray[np.float64]:
    arr = _as_real("omega", value, exc)
    _require("omega", arr, (arr >= 0.0) & (arr < 1.0), "in [0, 1) (eq. 16)", exc)
    return arr


def _positive(name: str, value: Any, exc: type[ValueError] = ValueError) -> NDArray[np.float64]:
    arr = _as_real(name, value, exc)
    _require(name, arr, np.isfinite(arr) & (arr > 0.0), "finite and > 0", exc)
    return arr


def _scalar(name: str, value: Any, exc: type[ValueError] = ValueError) -> float:
    arr = _as_real(name, value, exc)
    if arr.ndim != 0:
        raise exc(f"{name} must be a scalar, got an array of shape {arr.shape}")
    if not np.isfinite(arr):
        raise exc(f"{name} must be a finite number, got {float(arr)!r}")
    return float(arr)


def _dims(value: Any, exc: type[ValueError] = ValueError) -> int:
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer) or value < 1:
        raise exc(f"dims must be an integer >= 1, got {value!r}")
    return int(value)


def _out(arr: NDArray[Any]) -> Any:
    """Python scalar for 0-d results (float or bool), the array otherwise."""
    return arr.item() if arr.ndim == 0 else arr


# --------------------------------------------------------------------------------------------
# Stability regions (Figure 1; eqs. 6, 8, 16)
# --------------------------------------------------------------------------------------------


def order1_boundary(omega: ArrayLike) -> FloatOrArray:
    """Upper c_hat limit of order-1 stability of classic PSO, ``4(omega + 1)`` (eq. 6).

    Meaningful for -1 < omega < 1; provided for plotting Figure 1 (array in, array out).
    """
    w = _as_real("omega", omega)
    return _out(4.0 * (w + 1.0))


def order2_boundary(omega: ArrayLike) -> FloatOrArray:
    """Upper c_hat limit of order-2 stability of classic PSO, ``24(1 - w^2)/(7 - 5w)`` (eq. 8).

    Meaningful for -1 < omega < 1 (the denominator vanishes only at omega = 1.4).
    """
    w = _as_real("omega", omega)
    with np.errstate(divide="ignore", invalid="ignore"):
        return _out(24.0 * (1.0 - w * w) / (7.0 - 5.0 * w))


def order1_stable(omega: ArrayLike, c_hat: ArrayLike) -> BoolOrArray:
    """Order-1 stability of classic PSO (eq. 2): ``-1 < w < 1``, ``0 < c_hat < 4(w + 1)`` (eq. 6).

    ``c_hat = c1 + c2`` (eq. 7). Broadcasts; strict inequalities, so the boundary is unstable.
    """
    w = _as_real("omega", omega)
    c = _as_real("c_hat", c_hat)
    return _out((w > -1.0) & (w < 1.0) & (c > 0.0) & (c < order1_boundary(w)))


def order2_stable(omega: ArrayLike, c_hat: ArrayLike) -> BoolOrArray:
    """Order-2 stability of classic PSO: ``-1 < w < 1``, ``0 < c_hat < 24(1-w^2)/(7-5w)`` (eq. 8).

    The order-2 region lies inside the order-1 region (Figure 1). Broadcasts.
    """
    w = _as_real("omega", omega)
    c = _as_real("c_hat", c_hat)
    inside = (w > -1.0) & (w < 1.0)
    return _out(inside & (c > 0.0) & (c < order2_boundary(w)))


def adapted_stable(omega: ArrayLike, c_hat: ArrayLike) -> BoolOrArray:
    """Stability of the adapted (sgn-bounded) PSO, eqs. 13/17: ``0 <= w < 1`` and ``c_hat > 0``.

    Eq. 15 allows any -1 < w < 1 and any c_hat; eq. 16 drops negative w (the velocity would flip
    sign every step) and non-positive c_hat (robots pushed away from the bests). Broadcasts.
    """
    w = _as_real("omega", omega)
    c = _as_real("c_hat", c_hat)
    return _out((w >= 0.0) & (w < 1.0) & (c > 0.0) & np.isfinite(c))


# --------------------------------------------------------------------------------------------
# Extreme cases (Section 3.3.3, Appendix A). Positive magnitudes throughout.
# --------------------------------------------------------------------------------------------


def max_speed_component(omega: ArrayLike, c_hat: ArrayLike) -> FloatOrArray:
    """Per-component speed bound ``U_j = c_hat/(1 - omega)`` (eq. 25; Theorem 1, eq. A6).

    The fixed point of the flat-out recurrence ``u <- omega u + c_hat`` (eq. A5): the speed
    approaches it and, starting inside ``[-U_j, U_j]``, never leaves that interval.
    """
    w = _omega(omega)
    c = _positive("c_hat", c_hat)
    return _out(c / (1.0 - w))


def max_speed(omega: ArrayLike, c_hat: ArrayLike, dims: int = 2) -> FloatOrArray:
    """Speed bound of the velocity vector, ``U = U_j sqrt(d) = c_hat sqrt(d)/(1 - w)`` (eq. 28)."""
    d = _dims(dims)
    return _out(np.asarray(max_speed_component(omega, c_hat)) * math.sqrt(d))


def max_accel_component(c_hat: ArrayLike, dt: ArrayLike) -> FloatOrArray:
    """Per-component acceleration from rest ``A+_j = c_hat/dt`` (eq. 26; Theorem 2, eq. A7).

    It also bounds how fast a component's speed |u_j| can grow per step, since
    ``|u'| <= omega |u| + c_hat``.
    """
    c = _positive("c_hat", c_hat)
    t = _positive("dt", dt)
    return _out(c / t)


def max_accel(c_hat: ArrayLike, dt: ArrayLike, dims: int = 2) -> FloatOrArray:
    """Acceleration magnitude ``A+ = A+_j sqrt(d) = c_hat sqrt(d)/dt`` (eq. 29)."""
    d = _dims(dims)
    return _out(np.asarray(max_accel_component(c_hat, dt)) * math.sqrt(d))


def max_decel_component(omega: ArrayLike, c_hat: ArrayLike, dt: ArrayLike) -> FloatOrArray:
    """Per-component deceleration magnitude ``|A-_j| = |((w - 1) U_j - c_hat)/dt| = 2 c_hat/dt``.

    Eq. A8 with eq. A6: braking from ``U_j`` with the stochastic term at ``-c_hat``. It bounds
    every per-step velocity change, ``|du_j/dt| <= 2 c_hat/dt``. Erratum: eq. 27 (and A9) print
    ``-2 c_hat sqrt(d)/dt``; the sqrt(d) is spurious per component and belongs only to eq. 30.
    The value does not depend on omega, which is validated (eq. 16) because U_j needs it.
    """
    w = _omega(omega)
    c = _positive("c_hat", c_hat)
    t = _positive("dt", dt)
    u_j = c / (1.0 - w)
    return _out(np.abs(((w - 1.0) * u_j - c) / t))


def max_decel(omega: ArrayLike, c_hat: ArrayLike, dt: ArrayLike, dims: int = 2) -> FloatOrArray:
    """Deceleration magnitude ``|A-| = |A-_j| sqrt(d) = 2 c_hat sqrt(d)/dt = 2 A+`` (eq. 30)."""
    d = _dims(dims)
    return _out(np.asarray(max_decel_component(omega, c_hat, dt)) * math.sqrt(d))


# --------------------------------------------------------------------------------------------
# Generalized adapted PSO (Section 3.4): splitting c_hat and the weighted best
# --------------------------------------------------------------------------------------------


def _ratios(ratios: Any, exc: type[ValueError] = ValueError) -> NDArray[np.float64]:
    arr = _as_real("ratios", ratios, exc)
    if arr.ndim != 1 or arr.size == 0:
        raise exc(f"ratios must be a non-empty 1-D sequence, got shape {arr.shape}")
    _require("ratios", arr, np.isfinite(arr) & (arr >= 0.0), "finite and >= 0", exc)
    if not np.any(arr > 0.0):
        raise exc(f"ratios must not all be zero, got {arr.tolist()!r}")
    return arr


def split_coefficients(c_hat: float, ratios: Sequence[float]) -> tuple[float, ...]:
    """Split ``c_hat`` as ``c_i = c_hat ratios[i]/sum(ratios)``, so ``sum c_i = c_hat`` (eq. 37).

    Step 6 of the guideline: the ratios encode the practitioner's preference between terms
    (e.g. cognitive vs social vs repulsive); zeros switch a term off, but not all of them.
    """
    c = _scalar("c_hat", c_hat)
    if c <= 0.0:
        raise ValueError(f"c_hat must be > 0 (eq. 16), got {c!r}")
    r = _ratios(ratios)
    total = math.fsum(r.tolist())
    return tuple(c * float(ri) / total for ri in r)


def rpso_coefficients(c_hat: float, rho: float) -> tuple[float, float, float]:
    """RPSO coefficients with ``c1 = c2`` (eq. 41) and ``rho = c3/(c1 + c2)`` (Table 1).

    ``c1 + c2 + c3 = c_hat`` (eq. 37), i.e. ratios (1, 1, 2 rho). Table 1's printed labels are
    swapped: rho = 2 is its row "c3 << c1 + c2" and rho = 0.5 its row "c3 >> c1 + c2".
    """
    r = _scalar("rho", rho)
    if r < 0.0:
        raise ValueError(f"rho must be >= 0, got {r!r}")
    c1, c2, c3 = split_coefficients(c_hat, (1.0, 1.0, 2.0 * r))
    return c1, c2, c3


def weighted_best(points: ArrayLike, coefficients: ArrayLike) -> NDArray[np.float64]:
    """The weighted attractor ``y_hat = sum c_i y_i / sum c_i`` (Section 3.3, eq. 17; Section 3.4).

    ``points`` has shape (n, d) or (n, ..., d) (``points[i]`` is y_i); ``coefficients`` has shape
    (n,) or (n, ...) matching the leading axes of ``points`` (per-robot weights, e.g. DVC).
    Returns shape ``points.shape[1:]``. Note: with sgn the n-term update (eq. 35) is not
    literally ``c_hat r sgn(y_hat - x)``; what carries over exactly is the per-component bound
    ``|sum c_i r_i s_i| <= c_hat``, which is all Theorems 1 and 2 use.
    """
    p = _as_real("points", points)
    c = _as_real("coefficients", coefficients)
    if p.ndim < 2:
        raise ValueError(f"points must have shape (n, d) or (n, ..., d), got shape {p.shape}")
    if c.ndim < 1 or c.ndim >= p.ndim or c.shape != p.shape[: c.ndim]:
        raise ValueError(
            f"coefficients must have shape (n,) or a leading part of points' shape {p.shape} "
            f"without the last axis, got shape {c.shape}"
        )
    _require("coefficients", c, np.isfinite(c) & (c >= 0.0), "finite and >= 0")
    _require("points", p, np.isfinite(p), "finite")
    total = c.sum(axis=0)
    if np.any(total <= 0.0):
        raise ValueError("coefficients must not all be zero (their sum is the divisor)")
    w = c.reshape(c.shape + (1,) * (p.ndim - c.ndim))
    t = total.reshape(total.shape + (1,) * (p.ndim - c.ndim))
    return (w * p).sum(axis=0) / t


# --------------------------------------------------------------------------------------------
# The tuning record
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Tuning:
    """A validated adapted-PSO tuning: ``omega``, ``c_hat = sum(coefficients)`` (eq. 37), ``dt``, d.

    Derived bounds (positive magnitudes, Section 3.3.3) are computed properties, never stored.
    """

    omega: float
    c_hat: float
    coefficients: tuple[float, ...]
    dt: float
    dims: int

    def __post_init__(self) -> None:
        omega = _scalar("omega", self.omega)
        c_hat = _scalar("c_hat", self.c_hat)
        if not 0.0 <= omega < 1.0:
            raise ValueError(f"omega must be in [0, 1) (eq. 16), got {omega!r}")
        if not c_hat > 0.0:
            raise ValueError(f"c_hat must be > 0 (eq. 16), got {c_hat!r}")
        coeffs = _as_real("coefficients", self.coefficients)
        if coeffs.ndim != 1 or coeffs.size == 0:
            raise ValueError(
                f"coefficients must be a non-empty 1-D sequence, got shape {coeffs.shape}"
            )
        _require("coefficients", coeffs, np.isfinite(coeffs) & (coeffs >= 0.0), "finite and >= 0")
        total = math.fsum(coeffs.tolist())
        if not math.isclose(total, c_hat, rel_tol=_SUM_RTOL, abs_tol=0.0):
            raise ValueError(
                f"coefficients must sum to c_hat={c_hat!r} (eq. 37), got sum {total!r}"
            )
        dt = _scalar("dt", self.dt)
        if dt <= 0.0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        dims = _dims(self.dims)
        object.__setattr__(self, "omega", omega)
        object.__setattr__(self, "c_hat", c_hat)
        object.__setattr__(self, "coefficients", tuple(float(x) for x in coeffs))
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "dims", dims)

    @property
    def beta(self) -> float:
        """``beta = 1 - omega`` (eq. 34)."""
        return 1.0 - self.omega

    @property
    def U_j(self) -> float:
        """Per-component speed bound (eq. 25)."""
        return float(max_speed_component(self.omega, self.c_hat))

    @property
    def U(self) -> float:
        """Speed bound of the velocity vector (eq. 28)."""
        return float(max_speed(self.omega, self.c_hat, self.dims))

    @property
    def accel_max_j(self) -> float:
        """Per-component acceleration from rest, A+_j (eq. 26)."""
        return float(max_accel_component(self.c_hat, self.dt))

    @property
    def accel_max(self) -> float:
        """Acceleration magnitude A+ (eq. 29)."""
        return float(max_accel(self.c_hat, self.dt, self.dims))

    @property
    def decel_max_j(self) -> float:
        """Per-component deceleration magnitude |A-_j| = 2 c_hat/dt (eq. A8; eq. 27 corrected)."""
        return float(max_decel_component(self.omega, self.c_hat, self.dt))

    @property
    def decel_max(self) -> float:
        """Deceleration magnitude |A-| = 2 A+ (eq. 30)."""
        return float(max_decel(self.omega, self.c_hat, self.dt, self.dims))

    def to_dict(self) -> dict[str, float | int]:
        """JSON-ready record: parameters, c1..cn, and the derived bounds."""
        out: dict[str, float | int] = {"omega": self.omega, "c_hat": self.c_hat}
        for i, c in enumerate(self.coefficients, start=1):
            out[f"c{i}"] = c
        out.update(
            U=self.U,
            U_j=self.U_j,
            accel_max=self.accel_max,
            accel_max_j=self.accel_max_j,
            decel_max=self.decel_max,
            decel_max_j=self.decel_max_j,
            dt=self.dt,
            dims=self.dims,
            beta=self.beta,
        )
        return out


# --------------------------------------------------------------------------------------------
# The guideline (Section 3.5)
# --------------------------------------------------------------------------------------------


def _exceeds(value: float, limit: float) -> bool:
    return value > limit * (1.0 + _LIMIT_RTOL)


def from_guideline(
    max_speed: float,
    beta: float,
    dt: float,
    dims: int = 2,
    ratios: Sequence[float] = (1.0, 1.0),
    *,
    physical_max_speed: float | None = None,
    physical_max_accel: float | None = None,
) -> Tuning:
    """Tune the generalized adapted PSO by the guideline of Section 3.5.

    Steps: (2) desired top speed ``U = max_speed`` (checked against ``physical_max_speed``);
    (3) ``A+ = beta U/dt`` (eq. 33), with ``|A-| = 2 A+`` (eq. 30), both checked against
    ``physical_max_accel``; (4) ``c_hat = A+ dt/sqrt(d)`` (eq. 31) and ``omega = 1 - beta``
    (eq. 34, the same as eq. 32); (5) check eq. 16; (6) split c_hat by ``ratios`` (eq. 37).
    beta must be in (0, 1]: beta > 1 asks for more acceleration than one step can give
    (A+ dt > U, omega < 0), which needs a faster controller (smaller dt); beta = 1 gives omega = 0.
    Every failure raises :class:`GuidelineError` with a one-line reason naming the field.
    """
    err = GuidelineError
    u = _scalar("max_speed", max_speed, err)
    if u <= 0.0:
        raise err(f"max_speed must be > 0, got {u!r}")
    b = _scalar("beta", beta, err)
    t = _scalar("dt", dt, err)
    if t <= 0.0:
        raise err(f"dt must be > 0, got {t!r}")
    d = _dims(dims, err)
    r = _ratios(ratios, err)
    if b > 1.0:
        raise err(
            f"beta={b!r} > 1 asks for A+ = beta*U/dt = {b * u / t:.6g} > U/dt = {u / t:.6g}, "
            f"so omega = 1 - beta = {1.0 - b:.6g} < 0 violates eq. 16 (step 5): "
            "use a faster controller (smaller dt) or a beta in (0, 1]"
        )
    if b <= 0.0:
        raise err(
            f"beta={b!r} gives omega = 1 - beta = {1.0 - b:.6g} >= 1 and c_hat <= 0, "
            "violating eq. 16 (step 5): beta must be in (0, 1]"
        )
    # Step 2: the desired speed must be reachable.
    if physical_max_speed is not None:
        vmax = _scalar("physical_max_speed", physical_max_speed, err)
        if vmax <= 0.0:
            raise err(f"physical_max_speed must be > 0, got {vmax!r}")
        if _exceeds(u, vmax):
            raise err(f"max_speed U = {u:.6g} exceeds physical_max_speed = {vmax:.6g} (step 2)")
    # Step 3: desired acceleration (eq. 33) and deceleration (eq. 30 / eq. 33).
    accel = b * u / t
    decel = 2.0 * accel
    if physical_max_accel is not None:
        amax = _scalar("physical_max_accel", physical_max_accel, err)
        if amax <= 0.0:
            raise err(f"physical_max_accel must be > 0, got {amax!r}")
        if _exceeds(accel, amax) or _exceeds(decel, amax):
            raise err(
                f"A+ = beta*U/dt = {accel:.6g} and |A-| = 2*A+ = {decel:.6g} must not exceed "
                f"physical_max_accel = {amax:.6g} (step 3): lower beta or max_speed, or raise dt"
            )
    # Step 4: eqs. 31 and 34.
    c_hat = accel * t / math.sqrt(d)
    omega = 1.0 - b
    # Step 5: eq. 16 (can still fail numerically, e.g. beta so small that omega rounds to 1).
    if not adapted_stable(omega, c_hat):
        raise err(
            f"omega = {omega!r}, c_hat = {c_hat!r} violate eq. 16 (0 <= omega < 1, c_hat > 0) "
            f"for beta={b!r} (step 5): use a faster controller (smaller dt) or another beta"
        )
    # Step 6: eq. 37.
    total = math.fsum(r.tolist())
    coefficients = tuple(c_hat * float(ri) / total for ri in r)
    return Tuning(omega=omega, c_hat=c_hat, coefficients=coefficients, dt=t, dims=d)


def rpso_tuning(
    max_speed: float, beta: float, dt: float, rho: float, dims: int = 2, **kw: Any
) -> Tuning:
    """Adapted RPSO tuning (eq. 38): the guideline with ratios (1, 1, 2 rho).

    Gives ``c1 = c2`` and ``c3 = rho (c1 + c2)``, Table 1's ``rho = c3/(c1 + c2)``. ``kw`` goes to
    :func:`from_guideline` (the physical limits).
    """
    r = _scalar("rho", rho, GuidelineError)
    if r < 0.0:
        raise GuidelineError(f"rho must be >= 0, got {r!r}")
    return from_guideline(max_speed, beta, dt, dims, (1.0, 1.0, 2.0 * r), **kw)


# --------------------------------------------------------------------------------------------
# Robot models (module docstring, "Robot models")
# --------------------------------------------------------------------------------------------


def mecanum_speed_bound(direction: ArrayLike, axis_speed: float = 3.0) -> FloatOrArray:
    """The mecanum robot's top speed toward ``direction`` (rad, body frame): the edge of the
    wheel-speed diamond ``|v_x| + |v_y| <= axis_speed``, ``axis_speed/(|cos| + |sin|)``.

    ``axis_speed`` = r omega_max; at 45 degrees the bound is ``axis_speed/sqrt(2)``.
    """
    phi = _as_real("direction", direction)
    v = _scalar("axis_speed", axis_speed)
    if v <= 0.0:
        raise ValueError(f"axis_speed must be > 0, got {v!r}")
    return _out(v / (np.abs(np.cos(phi)) + np.abs(np.sin(phi))))


def mecanum_accel_bound(direction: ArrayLike, axis_accel: float = 5.0) -> FloatOrArray:
    """The mecanum robot's force-limited acceleration toward ``direction`` (rad, body frame):
    the wheel forces |f_i| <= f_max bound the body force by the same diamond as the speed,
    ``|F_x| + |F_y| <= 4 f_max``, so ``axis_accel/(|cos| + |sin|)`` with axis_accel = 4 f_max/m
    (the resistance m c v is on top of it)."""
    return mecanum_speed_bound(direction, axis_accel)


def mecanum_desired_speed(axis_speed: float = 3.0, margin: float = 0.9, dims: int = 2) -> float:
    """The desired top speed U (eq. 28) of the adapted PSO on the mecanum robot.

    The commands fill the box ``|u_j| <= U_j = U/sqrt(d)`` (eqs. 25, 28); every box corner lies
    inside the speed diamond ``sum_j |u_j| <= axis_speed`` iff ``d U_j <= axis_speed``, i.e.
    ``U <= axis_speed/sqrt(d)``. Times ``margin`` (Table 1 uses 0.9 of the physical limit):
    ``0.9 x 3/sqrt(2) = 1.909 m/s``, against 2.7 m/s for the holonomic robot.
    """
    v = _scalar("axis_speed", axis_speed)
    m = _scalar("margin", margin)
    if v <= 0.0:
        raise ValueError(f"axis_speed must be > 0, got {v!r}")
    if not 0.0 < m <= 1.0:
        raise ValueError(f"margin must be in (0, 1], got {m!r}")
    return m * v / math.sqrt(_dims(dims))


def mecanum_tuning(
    beta: float,
    dt: float,
    ratios: Sequence[float] = (1.0, 1.0),
    *,
    axis_speed: float = 3.0,
    axis_accel: float = 5.0,
    margin: float = 0.9,
) -> Tuning:
    """The guideline of Section 3.5 for the mecanum robot: U = :func:`mecanum_desired_speed`,
    checked against the diagonal speed ``axis_speed/sqrt(2)`` (step 2) and A+, |A-| = 2 A+
    against the diagonal acceleration ``axis_accel/sqrt(2)`` (step 3), where the sgn-driven
    commands aim. Table 1's beta = 0.9, dt = 1 gives U = 1.909, A+ = 1.718, |A-| = 3.437
    <= 3.536 m/s^2, so the tuned commands are all executable (up to the resistance)."""
    u = mecanum_desired_speed(axis_speed, margin)
    return from_guideline(u, beta, dt, 2, ratios,
                          physical_max_speed=axis_speed / math.sqrt(2.0),
                          physical_max_accel=axis_accel / math.sqrt(2.0))


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------


class _CLIError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> Any:  # one line, no usage dump
        raise _CLIError(f"{message} (see --help)")


def _build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="python -m swarm_env.tuning",
        description=(
            "Adapted RPSO parameters from the guideline of Section 3.5 (eqs. 30-37). "
            "Prints JSON; magnitudes are positive (the deceleration is -decel_max)."
        ),
    )
    p.add_argument("--max-speed", type=float, required=True, help="desired max speed U (m/s)")
    p.add_argument("--beta", type=float, required=True, help="beta in (0, 1]; omega = 1 - beta")
    p.add_argument("--dt", type=float, required=True, help="controller period (s)")
    p.add_argument("--dims", type=int, default=2, help="number of dimensions d (default 2)")
    p.add_argument(
        "--ratio", type=float, default=1.0, help="rho = c3/(c1 + c2), with c1 = c2 (default 1)"
    )
    p.add_argument("--physical-max-speed", type=float, default=None, help="robot's max speed")
    p.add_argument(
        "--physical-max-accel", type=float, default=None, help="robot's max |acceleration|"
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit code (0 ok, 2 bad input)."""
    try:
        args = _build_parser().parse_args(argv)
        tuning = rpso_tuning(
            args.max_speed,
            args.beta,
            args.dt,
            args.ratio,
            args.dims,
            physical_max_speed=args.physical_max_speed,
            physical_max_accel=args.physical_max_accel,
        )
    except (_CLIError, ValueError) as exc:
        reason = " ".join(str(exc).split())
        print(f"error: {reason}", file=sys.stderr)
        return 2
    record: dict[str, Any] = tuning.to_dict()
    record["rho"] = float(args.ratio)
    print(json.dumps(record, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
