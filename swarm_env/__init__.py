"""swarm_env: robot-swarm obstacle course for PSO control (Rossides et al. 2021).

``swarm_env.parallel_env(**cfg)`` gives the PettingZoo ParallelEnv, ``swarm_env.env(**cfg)``
its AEC form. PettingZoo has no environment registry and Gymnasium's registry holds
single-agent ``gymnasium.Env`` classes only, so the env is not registered; import it instead.
"""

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
from swarm_env.metrics import SwarmMetrics
from swarm_env.swarm_v0 import env, parallel_env, raw_env

__version__ = "0.1.0"

__all__ = [
    "ENV_NAME",
    "ConfigError",
    "Course",
    "CourseConfig",
    "EpisodeConfig",
    "RewardConfig",
    "RobotConfig",
    "SensorConfig",
    "SwarmConfig",
    "SwarmEnv",
    "SwarmMetrics",
    "env",
    "observation_layout",
    "parallel_env",
    "raw_env",
]
