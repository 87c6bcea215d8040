"""The differential-drive robot on pymunk force and torque: the paper's future work.

Section 6 of the paper names the obstacles to PSO control of non-holonomic robots: "minimum
turning radius, maximum rotational speed and maximum rotational acceleration". This robot has
a heading θ (in the state and in the observation, field ``heading``), moves only along it, and
obeys |v| ≤ v_max, |ω| ≤ ω_max, |dv/dt| ≤ a_max and |dω/dt| ≤ α_max (so its turning radius
at speed v is at least |v|/ω_max).

Tracking law, every pymunk sub-step h, per robot, from the world-frame command u (saturated
to ``max_speed`` by magnitude) and the body state pymunk holds (θ, ω, v):

1. θ' = θ + h·ω is the heading of the coming sub-step (pymunk turns the body before it pushes
   it). The heading error e = wrap(atan2(u_y, u_x) − θ'); the robot drives **forward or
   backward**, whichever needs the smaller turn: if |e| > π/2 it aims its back, e ← e ∓ π and
   the drive sign σ = −1, else σ = +1.
2. Speed set-point v* = σ·|u|·cos e: the part of the command along the heading (0 for a
   command across the heading: the robot turns first).
3. Turn-rate set-point ω* = sgn(e)·min(ω_max, ω_stop(|e|)): the fastest turn that can
   still stop on the commanded direction under the angular acceleration bound (a
   time-optimal bang-bang law in sub-steps): braked by α_max·h per sub-step, the body turns
   h·Σ_j max(ω − j·α_max·h, 0) more, and ω_stop(|e|) is the ω at which that equals |e|
   (|e|/h within one sub-step; → √(2·α_max·|e|), the continuous law, for large turns, which
   in sub-steps overshot a 90° turn by ~5°).
4. Acceleration bounds: v' = v + clip(v* − v, ±a_max·h), ω' = ω + clip(ω* − ω, ±α_max·h).
5. pymunk integrates under the force F = m·(v'·(cos θ', sin θ') − v_body)/h (its component
   along the heading is the wheels' traction, bounded by m·a_max; across it, the wheels'
   no-slip reaction) and the torque τ = I·(ω' − ω)/h: the body's velocity after the sub-step
   lies along θ', so a differential-drive robot never slides sideways.

==================  ===========  ============================================================
parameter           default      meaning (``RobotConfig`` field; source)
==================  ===========  ============================================================
``max_speed``       3 m/s        v_max (the Summit XL Steel's, kept for comparison)
``max_accel``       5 m/s²       a_max, linear acceleration bound (as ``holonomic``)
``max_turn_rate``   2 rad/s      ω_max (our assumption; the paper gives none)
``max_turn_accel``  4 rad/s²     α_max (our assumption)
``mass``            125 kg       m; moment of inertia m·radius²/2 (a disc)
``physics_dt``      0.1 s        h: the controller and pymunk sub-step
==================  ===========  ============================================================

Episodes start with every heading 0 (facing +x, toward the source).
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from swarm_env import _jit
from swarm_env.config import SwarmConfig
from swarm_env.layout import Field
from swarm_env.robots.base import ForceModel, RobotModel

__all__ = ["DiffDriveModel", "wrap_angle"]


def wrap_angle(theta: np.ndarray | float) -> np.ndarray | float:
    """Angles wrapped into [−π, π)."""
    return (np.asarray(theta) + math.pi) % (2.0 * math.pi) - math.pi


class DiffDriveModel(ForceModel):
    """``robot_model="diff_drive"``: heading, (v, ω) bounds, pymunk integrates (module
    docstring)."""

    name = "diff_drive"
    config_fields = frozenset({"mass", "max_turn_rate", "max_turn_accel"})
    fields: ClassVar[tuple[Field, ...]] = (
        *RobotModel.fields,
        Field("heading", 1, "θ: the robot's heading, rad in [−π, π), counter-clockwise from +x"),
    )

    def __init__(self, config: SwarmConfig) -> None:
        super().__init__(config)
        robot = config.robot
        self.max_accel = float(robot.max_accel)
        self.max_turn_rate = float(robot.max_turn_rate)
        self.max_turn_accel = float(robot.max_turn_accel)
        # the kernel's scalars in one array (a compiled call checks each argument's type)
        self.params = np.array([self.max_speed, self.max_accel, self.max_turn_rate,
                                self.max_turn_accel, self.mass, self.moment, self.h])

    def observe(self) -> tuple[np.ndarray, ...]:
        """``last_command`` and ``heading`` (wrapped)."""
        return (self.last_command, wrap_angle(self.heading)[:, None])

    def forces(self, u: np.ndarray, state: np.ndarray, active: np.ndarray,
               out: np.ndarray) -> None:
        (_forces_kernel or _forces)(u, state, active, self.params, out)


def _stopping_turn_rate(e, alpha_max, h):  # noqa: ANN001, ANN202
    """The largest turn rate ω that still stops within the angle ``e`` ≥ 0 (step 3): set now
    and braked by α_max·h per sub-step, the body turns h·Σ_j max(ω − j·α_max·h, 0) from the
    coming sub-step's heading on (pymunk moves the body before it applies the torque); with
    n whole braking decrements, n = the largest integer with α_max·h²·n(n + 1)/2 ≤ e, that is
    h·(n + 1)·(ω − n·α_max·h/2) = e. n = 0 gives e/h (the sub-step's own turn); for large n
    it tends to the continuous √(2·α_max·e), which overshot by ~5° a 90° turn."""
    step = alpha_max * h * h
    n = int((math.sqrt(1.0 + 8.0 * e / step) - 1.0) * 0.5)
    while step * (n + 1) * (n + 2) * 0.5 <= e:  # the float root, made exact
        n += 1
    while n > 0 and step * n * (n + 1) * 0.5 > e:
        n -= 1
    return e / (h * (n + 1)) + 0.5 * n * alpha_max * h


def _forces(u, state, active, params, out):  # noqa: ANN001
    """The tracking law of :class:`DiffDriveModel` (module docstring, steps 1–5) for every
    robot; ``params`` = (v_max, a_max, ω_max, α_max, m, I, h). Plain Python, compiled by numba
    when available (the same operations either way)."""
    v_max, a_max, w_max, alpha_max = params[0], params[1], params[2], params[3]
    m, moment, h = params[4], params[5], params[6]
    pi = math.pi
    for i in range(u.shape[0]):
        if not active[i]:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
            out[i, 2] = 0.0
            continue
        theta = state[i, 0]
        vx = state[i, 3]
        vy = state[i, 4]
        w = state[i, 5]
        v = math.cos(theta) * vx + math.sin(theta) * vy  # speed along the heading
        ahead = theta + h * w  # θ': the heading of the coming sub-step
        ux = u[i, 0]
        uy = u[i, 1]
        # np.hypot: the C library's hypot, as numba compiles it (CPython's math.hypot
        # rounds differently in ~0.6 % of cases, so the plain path would drift)
        speed = np.hypot(ux, uy)
        v_set = 0.0
        w_set = 0.0
        if speed > 0.0:
            e = (math.atan2(uy, ux) - ahead + pi) % (2.0 * pi) - pi
            sign = 1.0
            if e > 0.5 * pi:
                e -= pi
                sign = -1.0
            elif e < -0.5 * pi:
                e += pi
                sign = -1.0
            v_set = min(sign * speed * math.cos(e), v_max)
            v_set = max(v_set, -v_max)
            turn = min(w_max, _stopping_turn_rate(abs(e), alpha_max, h))
            w_set = turn if e >= 0.0 else -turn
        dv = min(max(v_set - v, -a_max * h), a_max * h)
        dw = min(max(w_set - w, -alpha_max * h), alpha_max * h)
        v_next = v + dv
        w_next = w + dw
        out[i, 0] = m * (v_next * math.cos(ahead) - vx) / h
        out[i, 1] = m * (v_next * math.sin(ahead) - vy) / h
        out[i, 2] = moment * (w_next - w) / h


_forces_kernel = _jit.compile_with(
    _forces, _stopping_turn_rate=_jit.jit(_stopping_turn_rate, inline=True))
