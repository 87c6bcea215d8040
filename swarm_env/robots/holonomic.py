"""The holonomic robot with inertia: a bounded-acceleration velocity controller.

The paper's Gazebo robots move by forces and have inertia; this model keeps that and drops
their wheels: a low-level velocity controller at the pymunk sub-step h changes each robot's
velocity by at most ``max_accel``·h toward the command (the impulse of a bounded force), then
the body moves with its new velocity. Within a sub-step motion is straight, so the path is one
segment per sub-step and contacts stay exact.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_env import _jit
from swarm_env.config import SwarmConfig
from swarm_env.robots.base import Motion, MotionBound, RobotModel

__all__ = ["HolonomicModel", "brake_distance", "walk_velocity"]


class HolonomicModel(RobotModel):
    """``robot_model="holonomic"`` (the default of ``dynamics="physics"``).

    Each sub-step the velocity walks the straight segment from v[k] toward the command u at
    ``max_accel``·h per sub-step and stays at u once there (never overshooting, hence
    |v| ≤ max(|v[k]|, |u|) ≤ max_speed); x moves by h·v each sub-step.
    """

    name = "holonomic"

    def __init__(self, config: SwarmConfig) -> None:
        super().__init__(config)
        self.max_accel = config.robot.max_accel
        self.max_dv = self.max_accel * self.h
        self._flags = np.empty(max(self.substeps - 1, 0), dtype=np.bool_)

    def motion(self, u: np.ndarray, velocity: np.ndarray, position: np.ndarray,
               records: np.ndarray) -> Motion:
        n = self.n
        if _controller_kernel is not None:
            path = np.empty((self.substeps + 1, n, 2))
            _controller_kernel(np.ascontiguousarray(u), velocity, position, self.max_dv,
                               self.h, records, path, self._flags)
            changed = self._flags.tolist()
        else:
            profile = self.profile(u, velocity)
            records[:, :n] = profile
            path = np.concatenate([position[None], position + self.h * np.cumsum(profile, axis=0)])
            changed = (profile[1:] != profile[:-1]).any(axis=(1, 2)).tolist()
        return Motion(path=path, first=records[0, :n], final=records[-1, :n], changed=changed)

    def motion_bound(self) -> MotionBound:
        """This controller as a :class:`~swarm_env.robots.base.MotionBound`."""
        self._own_motion(HolonomicModel)
        return self.bound_for(self.dt, self.substeps, self.max_accel, self.max_speed)

    @staticmethod
    def bound_for(dt: float, substeps: int, max_accel: float, max_speed: float) -> MotionBound:
        """The :class:`~swarm_env.robots.base.MotionBound` of this controller for these limits
        (also what a caller may *assume* for a model that exposes none, knowing the proof
        then does not cover it)."""
        h = dt / substeps
        return MotionBound(dt=float(dt), substeps=int(substeps), h=h,
                           max_dv=float(max_accel * h), max_speed=float(max_speed))

    def profile(self, u: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """(substeps, N, 2) sub-step velocities of the controller from ``velocity`` toward
        ``u``: v moves toward u by at most max_accel·h per sub-step along u − v[k]."""
        gap = u - velocity
        distance = np.hypot(gap[:, 0], gap[:, 1])
        direction = gap / np.maximum(distance, 1e-300)[:, None]
        reach = np.arange(1, self.substeps + 1)[:, None] * self.max_dv  # (n, 1)
        arrived = reach >= distance[None, :]
        partial = velocity[None] + np.minimum(reach, distance[None])[..., None] * direction
        return np.where(arrived[..., None], u[None], partial)


def walk_velocity(ux, uy, vx, vy, dx, dy, distance, reach):  # noqa: ANN001, ANN201
    """The controller's velocity once it has walked ``reach`` (m/s) from v = (vx, vy) toward
    the command u = (ux, uy) along the unit (dx, dy) of u − v, ``distance`` = |u − v|: u itself
    once reached, else v + reach·(dx, dy). The one source of the bounded-acceleration law:
    the motion kernel and the safety bound (``swarm_env.wrappers``) both call it."""
    if reach >= distance:
        return ux, uy
    step = min(reach, distance)
    return vx + step * dx, vy + step * dy


def brake_distance(speed, max_dv, h):  # noqa: ANN001, ANN201
    """The length of the braking path from ``speed`` under the command 0:
    h Σ_{j≥1} max(speed − j·max_dv, 0) (the walk toward 0, straight on; 0 if max_dv = inf)."""
    total = 0.0
    j = 1
    while True:
        v = speed - j * max_dv
        if v <= 0.0:
            return total
        total += h * v
        j += 1


def _controller(u, v, start, max_dv, h, velocity, path, changed):  # noqa: ANN001
    """The sub-step velocities and positions as :meth:`HolonomicModel.profile` and the NumPy
    path compute them: each sub-step the velocity walks toward the command u by at most
    ``max_dv``, and the body moves with its new velocity (same operations, same order)."""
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
            vx, vy = walk_velocity(u[i, 0], u[i, 1], v[i, 0], v[i, 1], dx, dy, distance,
                                   (s + 1) * max_dv)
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


# compiled copies (None without numba); the plain functions above stay plain
walk_velocity_kernel = _jit.jit(walk_velocity, inline=True)
brake_distance_kernel = _jit.jit(brake_distance)
_controller_kernel = _jit.compile_with(_controller, walk_velocity=walk_velocity_kernel)
