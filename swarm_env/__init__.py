"""swarm_env: robot-swarm obstacle course for PSO control (Rossides et al. 2021).

``swarm_env.parallel_env(**cfg)`` gives the PettingZoo ParallelEnv, ``swarm_env.env(**cfg)``
its AEC form. Where PettingZoo has a registry (1.27 and later) importing this package also
registers both forms as ``swarm_env/Swarm-v0``:
``pettingzoo.make("parallel", "swarm_env/Swarm-v0", n_robots=6)``. ``swarm_env.scenarios()``
lists the scenarios (``parallel_env(scenario=NAME)``), ``swarm_env.robot_models()`` the robot
models (``parallel_env(robot_model=NAME)``). Gymnasium's registry holds single-agent
``gymnasium.Env`` classes, so two single-agent views are registered there instead
(:mod:`swarm_env.views`): ``gymnasium.make("swarm_env/SwarmCentral-v0")`` and
``gymnasium.make("swarm_env/SwarmOneLearner-v0")``.
"""

import pettingzoo as _pettingzoo

from swarm_env import views as _views
from swarm_env.config import (
    ConfigError,
    CourseConfig,
    EpisodeConfig,
    RewardConfig,
    RobotConfig,
    SensorConfig,
    SwarmConfig,
)
from swarm_env.course import Course
from swarm_env.env import ENV_NAME, SwarmEnv, observation_layout
from swarm_env.layout import Field, ObservationLayout
from swarm_env.metrics import SwarmMetrics
from swarm_env.robots import RobotModel, register_robot_model, robot_models
from swarm_env.scenario import Scenario, register_scenario
from swarm_env.sensors import Sensor
from swarm_env.swarm_v0 import env, parallel_env, raw_env

__version__ = "0.2.0"


def scenarios() -> tuple[str, ...]:
    """The registered scenario names (``parallel_env(scenario=NAME)``)."""
    from swarm_env.scenario import registered

    return registered()


REGISTRY_ID = "swarm_env/Swarm-v0"

if hasattr(_pettingzoo, "register"):
    for _kind, _entry in (("parallel", "parallel_env"), ("aec", "env")):
        if REGISTRY_ID not in getattr(_pettingzoo, f"{_kind}_registry", {}):
            _pettingzoo.register(_kind, REGISTRY_ID, entry_point=f"swarm_env.swarm_v0:{_entry}")

_views.register()  # Gymnasium's registry: the single-agent views (swarm_env.views)

__all__ = [
    "ENV_NAME",
    "REGISTRY_ID",
    "ConfigError",
    "Course",
    "CourseConfig",
    "EpisodeConfig",
    "Field",
    "ObservationLayout",
    "RewardConfig",
    "RobotConfig",
    "RobotModel",
    "Scenario",
    "Sensor",
    "SensorConfig",
    "SwarmConfig",
    "SwarmEnv",
    "SwarmMetrics",
    "env",
    "observation_layout",
    "parallel_env",
    "raw_env",
    "register_robot_model",
    "register_scenario",
    "robot_models",
    "scenarios",
]
