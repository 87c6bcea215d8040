"""The robot-model seam: what an action means and how a command becomes motion.

A :class:`RobotModel` owns, for the whole swarm:

- the **action space** and the meaning of an action: :meth:`RobotModel.command` turns the
  policies' actions into the commands the robots execute (saturated to the physical limits),
  recorded as the next step's ``last_command`` u[k] (the PSO inertia term);
- the **state it adds to the observation** (:attr:`RobotModel.fields`, read through the layout);
- the **motion** of one controller step: :meth:`RobotModel.motion` gives the robots' path as
  straight segments between sub-step boundaries and the velocity of every sub-step, which the
  world writes into the pymunk bodies and checks for contacts exactly.

Kinematic models (:class:`RobotModel`) compute the motion themselves and the world writes their
velocities into the pymunk bodies: ``"ideal"`` (:class:`~swarm_env.robots.kinematic.IdealModel`,
the paper's MATLAB runs) and ``"holonomic"``
(:class:`~swarm_env.robots.holonomic.HolonomicModel`, bounded acceleration: the paper's Gazebo
robots without their wheels).

Force models (:class:`ForceModel`) leave the integration to pymunk: before every pymunk
sub-step the world hands the model the bodies' state as pymunk holds it and the model returns
the force and torque its low-level controller applies during that sub-step; pymunk's step
integrates the bodies (Chipmunk's semi-implicit Euler: x ← x + h·v, then v ← v + h·F/m,
θ ← θ + h·ω, ω ← ω + h·τ/I), and the world reads the path back from the bodies after every
sub-step. ``"mecanum"`` (:class:`~swarm_env.robots.mecanum.MecanumModel`, the paper's Gazebo
robots) and ``"diff_drive"`` (:class:`~swarm_env.robots.diff_drive.DiffDriveModel`, its future
work) are force models.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import ClassVar, NamedTuple

import numpy as np
from gymnasium import spaces

from swarm_env import _jit
from swarm_env.config import SwarmConfig
from swarm_env.layout import Field

__all__ = ["ANGLE", "OMEGA", "STATE_FIELDS", "VX", "VY", "X", "Y", "ForceModel", "Motion",
           "MotionBound", "RobotModel", "saturate"]

# Columns of the body state a force model reads (pymunk.batch's packing order of
# ANGLE | POSITION | VELOCITY | ANGULAR_VELOCITY).
STATE_FIELDS: tuple[str, ...] = ("angle", "x", "y", "vx", "vy", "omega")
ANGLE, X, Y, VX, VY, OMEGA = range(6)


class Motion(NamedTuple):
    """One controller step of motion, as :class:`~swarm_env.world.World` executes it.

    Attributes:
        path: (segments + 1, N, 2) positions at the segment boundaries; motion is straight
            within a segment (one segment for the whole step, or one per sub-step).
        first: (N, 2) the velocity of the first sub-step.
        final: (N, 2) the velocity at the end of the step (what odometry measures).
        changed: per sub-step s ≥ 1, whether its velocities differ from sub-step s − 1's;
            the model has written sub-step s's velocities into the world's ``records[s]``.
    """

    path: np.ndarray
    first: np.ndarray
    final: np.ndarray
    changed: list[bool]


class MotionBound(NamedTuple):
    r"""How a command becomes motion, in the one form a safety bound can predict (SPEC 12).

    Every sub-step of length ``h`` the robot's velocity moves from its last value straight
    toward the (saturated) command w by at most ``max_dv`` (m/s) and stays at w once there;
    the robot moves straight with the new velocity
    (:func:`~swarm_env.robots.holonomic.walk_velocity`). Under the command 0 it therefore
    brakes along its direction of motion, its speed falling by ``max_dv`` per sub-step
    (:func:`~swarm_env.robots.holonomic.brake_distance`). ``max_dv = inf`` is the kinematic
    limit: the velocity is the command at once, one segment of Δt, no braking path.

    Attributes:
        dt: the controller period Δt (s).
        substeps: segments of the step's path (Δt = substeps·h).
        h: the sub-step (s).
        max_dv: the largest velocity change per sub-step (m/s): max_accel·h, or inf.
        max_speed: the saturation speed of commands (by magnitude, :func:`saturate`).
    """

    dt: float
    substeps: int
    h: float
    max_dv: float
    max_speed: float


class RobotModel(ABC):
    """The robots' actuation for one swarm (see the module docstring).

    Args:
        config: the env config (robot limits, Δt, sub-steps, N).
    """

    name: ClassVar[str] = "robot"
    integrates: ClassVar[bool] = False  # True: pymunk integrates the bodies (ForceModel)
    # the model-specific RobotConfig fields it reads (of swarm_env.config.MODEL_FIELDS; every
    # model reads radius, max_speed and max_accel): one set away from its default for a model
    # that does not read it is refused (it would be ignored)
    config_fields: ClassVar[frozenset[str]] = frozenset()
    fields: ClassVar[tuple[Field, ...]] = (
        Field("last_command", 2, "u[k]: the previous command as executed (the PSO inertia term)"),
    )

    def __init__(self, config: SwarmConfig) -> None:
        self.n = config.n_robots
        self.max_speed = config.robot.max_speed
        self.dt = config.episode.dt
        self.substeps = config.episode.substeps
        self.h = self.dt / self.substeps
        self.last_command = np.zeros((self.n, 2))
        speed = np.float32(self.max_speed)
        self._action_space = spaces.Box(-speed, speed, shape=(2,), dtype=np.float32)

    @property
    def action_space(self) -> spaces.Box:
        """One robot's action space: the world-frame velocity command in m/s."""
        return self._action_space

    def reset(self) -> None:
        """Start an episode at rest: u[0] = 0."""
        self.last_command[:] = 0.0

    def command(self, actions: np.ndarray, live: np.ndarray) -> np.ndarray:
        """(N, 2) actions → the (N, 2) commands executed, saturated by magnitude to the
        physical max speed; the live robots' become ``last_command``."""
        commands = saturate(actions, self.max_speed)
        np.copyto(self.last_command, commands, where=live[:, None])
        return commands

    def observe(self) -> tuple[np.ndarray, ...]:
        """The blocks of :attr:`fields`, (N, size) float64 each."""
        return (self.last_command,)

    @abstractmethod
    def motion(self, u: np.ndarray, velocity: np.ndarray, position: np.ndarray,
               records: np.ndarray) -> Motion:
        """The step's :class:`Motion` under commands ``u`` (N, 2; 0 for frozen robots) from
        ``velocity`` and ``position`` (N, 2). ``records`` is the world's (substeps, N + 1, 2)
        array of per-sub-step body velocities: the model writes sub-step s's robot velocities
        into ``records[s, :N]`` wherever it reports ``changed[s − 1]``."""

    def motion_bound(self) -> MotionBound:
        """The model's motion as a :class:`MotionBound` (what ``SafetyShield`` and the safe DVC
        predict a command's path and braking from). A model whose motion is not of that form
        refuses: ValueError naming it."""
        raise ValueError(
            f"robot model {self.name!r} ({type(self).__name__}) exposes no MotionBound: its "
            "motion is not a bounded-acceleration walk toward the command, so no safety bound "
            "can predict its path or braking (use dynamics='ideal' or robot_model='holonomic')")

    def _own_motion(self, owner: type[RobotModel]) -> None:
        """ValueError if this model's class changed ``owner``'s command or motion (then
        ``owner``'s MotionBound no longer describes it)."""
        cls = type(self)
        if cls.motion is not owner.motion or cls.command is not RobotModel.command:
            raise ValueError(
                f"robot model {self.name!r} ({cls.__name__}) overrides {owner.__name__}'s "
                f"command() or motion(): {owner.__name__}'s MotionBound does not describe it; "
                "override motion_bound() to state its own")

    def max_displacement(self) -> float:
        """The farthest a robot moves in one sub-step (m): the pad of its pymunk shape."""
        return self.max_speed * self.h


class ForceModel(RobotModel):
    """A robot model whose bodies pymunk integrates under forces (see the module docstring).

    The world builds each robot as a ``pymunk.Body(mass, moment)`` (a disc's moment), starts it
    at rest with heading 0 (facing +x, toward the source), and per controller step runs, for
    every sub-step s: read the bodies' state → :meth:`forces` → write force and torque →
    ``space.step(h)``. The path is read from the bodies after each sub-step; it is straight
    within a sub-step because Chipmunk moves x by h·v with the velocity held during the step.

    A subclass guarantees |v| ≤ ``max_speed`` at every sub-step (the pad of the robots' shapes
    and the config's no-tunnelling bound rest on it) and zero force and torque on frozen robots
    (which the world holds at rest at their contact point).

    Args:
        config: the env config; ``config.robot.mass`` is the body mass.
    """

    integrates = True
    config_fields = frozenset({"mass"})

    def __init__(self, config: SwarmConfig) -> None:
        super().__init__(config)
        robot = config.robot
        self.mass = float(robot.mass)
        self.moment = 0.5 * self.mass * robot.radius ** 2  # a uniform disc
        self.heading = np.zeros(self.n)  # θ of every robot after the last step (rad)

    def reset(self) -> None:
        """Start an episode at rest, heading 0."""
        super().reset()
        self.heading[:] = 0.0

    @abstractmethod
    def forces(self, u: np.ndarray, state: np.ndarray, active: np.ndarray,
               out: np.ndarray) -> None:
        """The low-level controller of one sub-step: fill ``out[:N]`` (N, 3) with the world-frame
        force (x, y, N) and the torque (N·m) on each robot for the coming sub-step.

        Args:
            u: (N, 2) the commands of the step, world frame (0 for frozen robots).
            state: (N + k, 6), rows 0..N − 1 the robots as pymunk holds them now, columns
                :data:`STATE_FIELDS` (the rows after them are not robots).
            active: (N,) False for frozen robots, whose rows must be 0.
            out: (N + 1, 3) the force records the world writes into the bodies.
        """

    def motion(self, u: np.ndarray, velocity: np.ndarray, position: np.ndarray,
               records: np.ndarray) -> Motion:
        """Not used: pymunk integrates a force model (:meth:`forces`)."""
        raise TypeError(f"robot model {self.name!r} is integrated by pymunk: the world drives "
                        "it through forces(), not motion()")


def saturate(commands: np.ndarray, max_speed: float) -> np.ndarray:
    """Scale each row of ``commands`` down to at most ``max_speed`` in magnitude (not per axis)."""
    if _saturate_kernel is not None and commands.dtype == np.float64:
        out = np.empty_like(commands)
        _saturate_kernel(commands, max_speed, out)  # the same numbers, compiled
        return out
    return _saturate_numpy(commands, max_speed)


# A command with a component beyond this (m/s) could overflow hypot (past ~1.8e308, where the
# saturation's scale max_speed/|u| would be 0 and the robot would stop): it is first brought
# down to this size along its own direction (tame_command), which saturates the same way.
TAME_COMMAND = 1e300


def tame_command(x, y):  # noqa: ANN001, ANN201
    """``(x, y)`` itself unless a component exceeds :data:`TAME_COMMAND` in magnitude (then
    |(x, y)| could overflow); else the same direction with its larger component at
    TAME_COMMAND. Every saturation of a command (the env's, the safety shield's) goes through
    it, so a finite command of any size drives at max speed along its direction, and every
    command up to 1e300 (and any non-finite one, which the envs refuse) is left as it is."""
    if not (abs(x) > TAME_COMMAND or abs(y) > TAME_COMMAND):  # (NaN passes as it is)
        return x, y
    if not (math.isfinite(x) and math.isfinite(y)):  # inf passes as it is too
        return x, y
    m = max(abs(x), abs(y))
    return x / m * TAME_COMMAND, y / m * TAME_COMMAND


def _saturate_numpy(commands: np.ndarray, max_speed: float) -> np.ndarray:
    big = (np.abs(commands) > TAME_COMMAND).any(axis=1)
    if big.any():  # tame_command, row by row
        commands = commands.astype(np.float64)
        for i in np.flatnonzero(big).tolist():
            commands[i] = tame_command(float(commands[i, 0]), float(commands[i, 1]))
    speed = np.hypot(commands[:, 0], commands[:, 1])
    scale = np.minimum(1.0, max_speed / np.maximum(speed, 1e-300))
    return commands * scale[:, None]


def saturated_command(x, y, max_speed):  # noqa: ANN001, ANN201
    """One command as :func:`saturate` makes it: ``(sx, sy, speed)``, the command
    (:func:`tame_command`) scaled to at most ``max_speed`` in magnitude, and its magnitude
    before. The safety shield and the safe DVC send λ times it: what the env would run."""
    x, y = tame_command(x, y)
    speed = np.hypot(x, y)  # the C library's hypot (compiled, and NumPy's in plain Python)
    scale = min(1.0, max_speed / max(speed, 1e-300))
    return x * scale, y * scale, speed


def _saturate(commands, max_speed, out):  # noqa: ANN001
    """:func:`saturate` row by row: each command scaled to at most
    ``max_speed`` in magnitude, the same operations as the NumPy version."""
    for i in range(commands.shape[0]):
        out[i, 0], out[i, 1], _ = saturated_command(commands[i, 0], commands[i, 1], max_speed)


tame_command_kernel = _jit.jit(tame_command, inline=True)
saturated_command_kernel = _jit.compile_with(saturated_command, inline=True,
                                             tame_command=tame_command_kernel)
_saturate_kernel = _jit.compile_with(_saturate, saturated_command=saturated_command_kernel)
