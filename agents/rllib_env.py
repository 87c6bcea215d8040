"""The episode-end adapter: an RLlib ``MultiAgentEnv`` over the swarm's PettingZoo parallel env.

RLlib's stock ``ParallelPettingZooEnv`` sets ``__all__`` to ``all(terminations.values())`` and
``all(truncations.values())`` over the agents *reported in that step*. SwarmEnv reports a robot
as terminated (collided) *or* truncated (time limit), never both, so when one robot collides on
the last step while the others are truncated neither flag is all-true: RLlib misses the end of
the episode and its next step fails with "step() called on a finished episode" (26 of 300
random episodes, SPEC section 13).

:class:`SwarmMultiAgentEnv` decides the end from the env itself: the episode is over when the
wrapped env has no live agent left (``not env.agents``), however the robots got there (all
collided, all truncated, a mix, in any order). Then ``terminateds["__all__"]`` is True if every
robot finished by collision and ``truncateds["__all__"]`` otherwise, so RLlib bootstraps the
value of time-limited robots. Each robot's own flag is the env's: a robot that collides is
reported once, terminated, and never again; only live robots' actions reach the env (an action
for a finished robot is dropped, an action missing for a live one is an error naming it). A
``step`` after the end raises instead of stepping a finished episode. ``agents`` lists the
robots reported by the last ``reset`` or ``step`` (RLlib checks the returned ids against it),
so it still holds a robot on the step it collides.

Everything else is the env of :func:`agents.envs.make_env` (the same wrappers as SB3 training),
so a model trained here is evaluated by ``baselines.evaluate --model`` on the same env. With an
``obs_scale`` in the spec, observations are divided by it (:func:`observation_scale`; the
evaluation's policy divides by the same recorded numbers).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv
from ray.rllib.env.multi_agent_env import MultiAgentEnv

from swarm_env.config import SwarmConfig
from swarm_env.wrappers import DEFAULT_MARGIN

__all__ = ["FinishedEpisodeError", "SwarmMultiAgentEnv", "env_spec", "observation_scale"]

# Observation fields divided by a length (the course extent), a speed (the robot's max speed) or
# the sensor range; every other field (unit directions, 0/1 flags, unknown sensors) is kept.
_LENGTH_FIELDS = ("position", "cost", "personal_best", "personal_best_cost", "global_best",
                  "global_best_cost")
_SPEED_FIELDS = ("velocity", "last_command")
_RANGE_FIELDS = ("sector_distance",)


class FinishedEpisodeError(RuntimeError):
    """``step`` was called after the episode ended (reset first)."""


def env_spec(config: SwarmConfig, wrapper: str = "pso", max_speed: float | None = None,
             beta: float = 0.9, shield_margin: float | None = None,
             obs_scale: list[float] | None = None) -> dict[str, Any]:
    """The ``env_config`` dict RLlib passes to :class:`SwarmMultiAgentEnv` (JSON-able)."""
    return {"env": config.to_dict(), "wrapper": wrapper, "max_speed": max_speed, "beta": beta,
            "shield_margin": shield_margin, "obs_scale": obs_scale}


def observation_scale(env: ParallelEnv) -> np.ndarray:
    """Per-entry divisors that bring every observation field to order 1 (float64, obs_dim).

    Lengths (positions, costs, bests) by the course extent ``max(x_max − x_min, 2·half_height)``
    (72 m by default, and growing with the course), velocities and commands by the robot's
    max speed, sector distances by the sensor range; the rest by 1.
    """
    base = env.unwrapped
    course, cfg = base.course, base.config
    length = max(course.x_max - course.x_min, 2.0 * course.half_height)
    scale = np.ones(base.obs_layout.dim, dtype=np.float64)
    for names, value in ((_LENGTH_FIELDS, length), (_SPEED_FIELDS, cfg.robot.max_speed),
                         (_RANGE_FIELDS, cfg.sensor.range)):
        for name in names:
            if name in base.obs_layout:
                scale[base.obs_layout[name]] = value
    return scale


class SwarmMultiAgentEnv(MultiAgentEnv):
    """One SwarmEnv (behind the training wrappers) as an RLlib multi-agent env.

    Args:
        config: an :func:`env_spec` dict (what RLlib hands the env creator; RLlib's
            ``EnvContext`` is such a dict). Missing keys take :func:`env_spec`'s defaults.
    """

    def __init__(self, config: Mapping[str, Any] | None = None) -> None:
        super().__init__()
        from agents.envs import make_env

        spec = dict(config or {})
        env_config = (SwarmConfig.from_dict(spec["env"]) if spec.get("env") is not None
                      else SwarmConfig())
        margin = spec.get("shield_margin")
        self.env = make_env(env_config, spec.get("wrapper", "pso"), spec.get("max_speed"),
                            spec.get("beta", 0.9), shield=margin is not None,
                            shield_margin=DEFAULT_MARGIN if margin is None else float(margin))
        scale = spec.get("obs_scale")
        self.obs_scale = None if scale is None else np.asarray(scale, dtype=np.float64)
        self.possible_agents = list(self.env.possible_agents)
        self.agents: list[str] = []
        self.observation_spaces = {a: self.env.observation_space(a) for a in self.possible_agents}
        self.action_spaces = {a: self.env.action_space(a) for a in self.possible_agents}
        self._done = True

    def reset(self, *, seed: int | None = None,
              options: dict | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
        """Reset the env; every robot is live."""
        observations, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.env.agents)
        self._done = False
        return self._scaled(observations), {a: dict(infos.get(a, {})) for a in observations}

    def _scaled(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        if self.obs_scale is None:
            return dict(observations)
        return {a: (np.asarray(o, dtype=np.float64) / self.obs_scale).astype(np.float32)
                for a, o in observations.items()}

    def step(self, action_dict: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Step the live robots; ``__all__`` is True once no robot is live (module docstring)."""
        if self._done:
            raise FinishedEpisodeError("step() called on a finished episode: reset() first")
        live = list(self.env.agents)
        missing = [a for a in live if a not in action_dict]
        if missing:
            raise ValueError(f"no action for live robots {missing}")
        actions = {a: action_dict[a] for a in live}
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        self.agents = list(observations)  # reported this step (RLlib's check); live ones next
        done = not self.env.agents
        terminateds = {a: bool(terminations.get(a, False)) for a in observations}
        truncateds = {a: bool(truncations.get(a, False)) for a in observations}
        all_collided = done and all(
            bool(terminations.get(a, False)) or a not in live for a in self.possible_agents)
        terminateds["__all__"] = bool(done and all_collided)
        truncateds["__all__"] = bool(done and not all_collided)
        self._done = done
        return (self._scaled(observations), {a: float(rewards[a]) for a in observations},
                terminateds,
                truncateds, {a: dict(infos.get(a, {})) for a in observations})

    def swarm_metrics(self) -> dict[str, Any]:
        """The env's swarm metrics (fitness eq. 42, collided robots, layers passed)."""
        return self.env.unwrapped.swarm_metrics()

    def close(self) -> None:
        self.env.close()
