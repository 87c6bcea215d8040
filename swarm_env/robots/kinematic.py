"""The kinematic robot: the command is the velocity, exactly (the paper's MATLAB runs)."""

from __future__ import annotations

import math

import numpy as np

from swarm_env.robots.base import Motion, MotionBound, RobotModel

__all__ = ["IdealModel"]


class IdealModel(RobotModel):
    """``dynamics="ideal"``: x[k+1] = x[k] + Δt·u[k+1] (eq. 12), one straight segment a step.

    The body's velocity is the command for the whole step (no inertia, no acceleration bound);
    the measured velocity is the command.
    """

    name = "ideal"

    def motion(self, u: np.ndarray, velocity: np.ndarray, position: np.ndarray,
               records: np.ndarray) -> Motion:
        path = np.empty((2, self.n, 2))
        path[0] = position
        np.add(position, self.dt * u, out=path[1])
        return Motion(path=path, first=u, final=u, changed=[])

    def motion_bound(self) -> MotionBound:
        """The kinematic limit of the bounded walk: one segment of Δt, max_dv = inf."""
        self._own_motion(IdealModel)
        return MotionBound(dt=self.dt, substeps=1, h=self.dt, max_dv=math.inf,
                           max_speed=float(self.max_speed))
