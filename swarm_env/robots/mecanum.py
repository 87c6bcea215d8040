"""The mecanum-wheeled robot on pymunk forces: the paper's Gazebo Summit XL Steel.

Section 5.3 of the paper explains its Gazebo-vs-MATLAB differences by the mecanum wheels:
"the maximum speed of the robot is limited when it is moving towards certain directions", and
its robots "move by forces being applied on them and they have inertia". This model has both.

Low-level controller, every pymunk sub-step h (0.1 s, the paper's motor-controller period),
per robot, in the body frame (heading θ; the controller holds θ = 0, so in practice body frame
= world frame):

1. **Set-point.** The world-frame command u (already saturated to ``max_speed`` by magnitude)
   rotated into the body frame, (v_x, v_y), and ω_z = −θ/Δt (heading hold).
2. **Inverse kinematics** of the four wheels (Taheri et al. 2015, the paper's ref. [30]),
   wheels 1–4 = front-left, front-right, rear-left, rear-right::

       ω_1 = (v_x − v_y − (l_x + l_y)·ω_z)/r      ω_2 = (v_x + v_y + (l_x + l_y)·ω_z)/r
       ω_3 = (v_x + v_y − (l_x + l_y)·ω_z)/r      ω_4 = (v_x − v_y + (l_x + l_y)·ω_z)/r

3. **Wheel-speed limit.** If a wheel set-point exceeds ω_max = max_speed/r, all four are scaled
   by the same factor (the direction of motion is kept). With ω_z = 0 the reachable body
   velocities are the diamond |v_x| + |v_y| ≤ r·ω_max: the top speed along an axis is
   max_speed = 3 m/s, at 45° it is 3/√2 = 2.12 m/s (:func:`swarm_env.tuning.mecanum_speed_bound`).
4. **Bounded motor force.** The body force that reaches the set-point in one sub-step,
   m·(v* − v)/h, plus the resistance the motors overcome, m·c·v, is shared over the wheels by
   the minimum-norm allocation f_i = (F_x ± F_y ± τ/(l_x + l_y))/4 (the transpose of step 2);
   if a wheel force exceeds f_max = m·max_accel/4, all are scaled by the same factor. So from
   rest the robot accelerates at max_accel = 5 m/s² along an axis and at max_accel/√2 at 45°
   (the force limit is the same diamond as the speed limit).
5. **pymunk integrates** the body under the net force (motor force − m·c·v) and the torque:
   v ← v + h·F/m. The new velocity is a convex combination of v, v* and 0, all inside the
   diamond, so |v| ≤ max_speed at every sub-step (the no-tunnelling bound of the world).

==================  ===========  ============================================================
parameter           default      meaning (``RobotConfig`` field; source)
==================  ===========  ============================================================
``max_speed``       3 m/s        top speed along a body axis = r·ω_max (Summit XL Steel)
``wheel_radius``    0.125 m      r (Robotnik's 0.25 m mecanum wheel)
``half_wheelbase``  0.215 m      l_x (Summit XL Steel wheelbase 0.430 m)
``half_track``      0.2385 m     l_y (Summit XL Steel track 0.477 m)
``mass``            125 kg       m; moment of inertia m·radius²/2 (a disc)
``max_accel``       5 m/s²       4·f_max/m: the force-limited acceleration along an axis
``damping``         0.2 /s       c: resistance force −m·c·v (our assumption)
``physics_dt``      0.1 s        h: the controller and pymunk sub-step (the paper's 0.1 s)
==================  ===========  ============================================================

What the motion depends on: ``max_speed``, ``max_accel``, ``damping`` and ``physics_dt``.
The other four are the robot's geometry, kept for the kinematics they name, but inert here
(measured: positions equal to 1e-15 m over 40 random-action steps): ``wheel_radius`` cancels
(ω_max = max_speed/r), ``half_wheelbase`` and ``half_track`` enter only the heading hold,
which never acts (no torque reaches the body, so θ stays 0), and ``mass`` cancels in F/m. A
``damping`` above max_accel/max_speed (1.67 /s by default) caps the top speed below
``max_speed``, at max_accel/damping along an axis, where the force limit meets the resistance.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_env import _jit
from swarm_env.config import SwarmConfig
from swarm_env.robots.base import ForceModel

__all__ = ["MecanumModel"]


class MecanumModel(ForceModel):
    """``robot_model="mecanum"``: four mecanum wheels, pymunk integrates (module docstring)."""

    name = "mecanum"
    config_fields = frozenset({"mass", "damping", "wheel_radius", "half_wheelbase",
                               "half_track"})

    def __init__(self, config: SwarmConfig) -> None:
        super().__init__(config)
        robot = config.robot
        self.wheel_radius = float(robot.wheel_radius)
        self.lever = float(robot.half_wheelbase + robot.half_track)  # l_x + l_y
        self.wheel_speed_max = self.max_speed / self.wheel_radius  # ω_max, rad/s
        self.wheel_force_max = self.mass * robot.max_accel / 4.0  # f_max, N
        self.damping = float(robot.damping)  # damping·physics_dt < 1: SwarmConfig checks it
        # the kernel's scalars in one array (a compiled call checks each argument's type)
        self.params = np.array([self.wheel_radius, self.lever, self.wheel_speed_max,
                                self.wheel_force_max, self.mass, self.moment, self.damping,
                                self.h, self.dt])

    def wheel_speeds(self, body_velocity: np.ndarray, omega_z: float = 0.0) -> np.ndarray:
        """(…, 4) wheel angular speeds ω_1..ω_4 (rad/s) of body-frame velocities (…, 2)."""
        vx, vy = body_velocity[..., 0], body_velocity[..., 1]
        turn = self.lever * omega_z
        return np.stack([vx - vy - turn, vx + vy + turn, vx + vy - turn, vx - vy + turn],
                        axis=-1) / self.wheel_radius

    def forces(self, u: np.ndarray, state: np.ndarray, active: np.ndarray,
               out: np.ndarray) -> None:
        (_forces_kernel or _forces)(u, state, active, self.params, out)


def _forces(u, state, active, params, out):  # noqa: ANN001
    """The controller of :class:`MecanumModel` (module docstring, steps 1–5) for every robot;
    ``params`` = (r, l_x + l_y, ω_max, f_max, m, I, c, h, Δt). Plain Python, compiled by numba
    when available (the same operations either way)."""
    r, lever, w_max, f_max = params[0], params[1], params[2], params[3]
    m, moment, damp, h, dt = params[4], params[5], params[6], params[7], params[8]
    for i in range(u.shape[0]):
        if not active[i]:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
            out[i, 2] = 0.0
            continue
        theta = state[i, 0]
        c = math.cos(theta)
        s = math.sin(theta)
        # 1. the set-point in the body frame; heading hold
        bx = c * u[i, 0] + s * u[i, 1]
        by = -s * u[i, 0] + c * u[i, 1]
        bw = -theta / dt
        # 2.–3. inverse kinematics and the wheel-speed limit
        turn = lever * bw
        peak = max(abs(bx - by - turn), abs(bx + by + turn), abs(bx + by - turn),
                   abs(bx - by + turn)) / r
        if peak > w_max:
            k = w_max / peak
            bx *= k
            by *= k
            bw *= k
        # 4. the motor force toward the set-point, shared over the wheels, bounded
        vx = c * state[i, 3] + s * state[i, 4]
        vy = -s * state[i, 3] + c * state[i, 4]
        fx = m * ((bx - vx) / h + damp * vx)
        fy = m * ((by - vy) / h + damp * vy)
        torque = moment * (bw - state[i, 5]) / h
        spin = torque / lever
        peak_f = max(abs(fx - fy - spin), abs(fx + fy + spin), abs(fx + fy - spin),
                     abs(fx - fy + spin)) / 4.0
        if peak_f > f_max:
            k = f_max / peak_f
            fx *= k
            fy *= k
            torque *= k
        # 5. the net force (motors − resistance), world frame
        nx = fx - m * damp * vx
        ny = fy - m * damp * vy
        out[i, 0] = c * nx - s * ny
        out[i, 1] = s * nx + c * ny
        out[i, 2] = torque


_forces_kernel = _jit.jit(_forces)
