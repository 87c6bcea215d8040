"""Robot models: what an action means and how it moves a robot (see :mod:`.base`).

=============  ==============================================  =========================
name           model                                           selected by
=============  ==============================================  =========================
``ideal``      :class:`~.kinematic.IdealModel`: x += Δt·u       ``dynamics="ideal"``
``holonomic``  :class:`~.holonomic.HolonomicModel`: bounded     ``dynamics="physics"``
               acceleration toward the command                  (``robot_model`` default)
``mecanum``    :class:`~.mecanum.MecanumModel`: four mecanum     ``robot_model="mecanum"``
               wheels, pymunk integrates under forces
``diff_drive`` :class:`~.diff_drive.DiffDriveModel`: heading,    ``robot_model=
               bounded (v, ω), pymunk force and torque          "diff_drive"``
=============  ==============================================  =========================

:func:`register_robot_model` adds a model under a new name; ``robot_model=NAME`` selects it.
A model whose motion a safety bound can predict states it as a :class:`MotionBound`
(:meth:`RobotModel.motion_bound`: ``ideal`` and ``holonomic``); the force models expose none,
so :class:`~swarm_env.wrappers.SafetyShield` refuses them by name.
"""

from __future__ import annotations

from swarm_env import _registry
from swarm_env.config import ConfigError, SwarmConfig
from swarm_env.robots.base import ForceModel, Motion, MotionBound, RobotModel, saturate
from swarm_env.robots.diff_drive import DiffDriveModel
from swarm_env.robots.holonomic import HolonomicModel
from swarm_env.robots.kinematic import IdealModel
from swarm_env.robots.mecanum import MecanumModel

__all__ = ["DiffDriveModel", "ForceModel", "HolonomicModel", "IdealModel", "MecanumModel",
           "Motion", "MotionBound", "RobotModel", "make_robot_model", "register_robot_model",
           "robot_models", "saturate"]

_REGISTRY: dict[str, type[RobotModel]] = {}


def register_robot_model(cls: type[RobotModel], *, replace: bool = False) -> type[RobotModel]:
    """Register a :class:`RobotModel` subclass under its ``name`` (usable as a decorator).

    A name already taken by another class is a ValueError naming both, unless ``replace``
    (then the new class takes the name; registering the same class again changes nothing).
    """
    if not (isinstance(cls, type) and issubclass(cls, RobotModel)):
        raise TypeError(f"a robot model must be a RobotModel subclass, got {cls!r}")
    return _registry.add(_REGISTRY, cls, register="register_robot_model", replace=replace)


def robot_models() -> tuple[str, ...]:
    """The registered robot model names. ``"ideal"`` is the kinematic model of
    ``dynamics="ideal"`` (selected by it, not by ``robot_model``); ``robot_model`` takes the
    others, under ``dynamics="physics"``."""
    return tuple(_REGISTRY)


def make_robot_model(config: SwarmConfig) -> RobotModel:
    """The robot model ``config`` selects (``config.robot_model``)."""
    name = config.robot_model
    if name not in _REGISTRY:
        raise ConfigError(f"RobotConfig.model must be one of {robot_models()}, got {name!r}")
    return _REGISTRY[name](config)


register_robot_model(IdealModel)
register_robot_model(HolonomicModel)
register_robot_model(MecanumModel)
register_robot_model(DiffDriveModel)
