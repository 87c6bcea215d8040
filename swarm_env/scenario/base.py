"""The scenario seam: the task a swarm faces, apart from its robots and sensors.

A :class:`Scenario` (after VMAS's ``BaseScenario``) owns

=================  =====================================================================
part               what it decides
=================  =====================================================================
course             the geometry: obstacles, walls, start region, source (:meth:`make_course`)
start              the robots' start positions (:meth:`sample_start`, the env's stream)
cost field         the cost of a position at a time (:meth:`cost`); PSO minimises it
reward             the per-robot RL reward (:meth:`reward`)
metrics            what an episode scores (:meth:`metrics`, eq. 42 on the obstacle course)
episode end        when every robot is truncated (:meth:`done`)
=================  =====================================================================

The env calls :meth:`reset` at every episode start and :meth:`cost` after every step with the
simulated time t = k·Δt, so a cost field may move. Everything about collisions (a robot that
touches anything is disabled) is the world's rule, not the scenario's.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np

from swarm_env.config import SwarmConfig
from swarm_env.course import Course
from swarm_env.metrics import SwarmMetrics, swarm_metrics

__all__ = ["Scenario"]


class Scenario(ABC):
    """A task for the swarm (see the module docstring).

    Args:
        config: the env config (N, robot, course fields, episode, reward).
        course: a ready course instead of :meth:`make_course`'s.
    """

    name: ClassVar[str] = "scenario"
    # the scenario-specific config fields it reads, "part.field" or "part.*" of the parts in
    # swarm_env.config.SCENARIO_PARTS (source, forest, gap): a config that sets any other of
    # them away from its default is refused for this scenario (it would be ignored)
    config_fields: ClassVar[frozenset[str]] = frozenset()
    # the CourseConfig fields it reads anywhere ("course.field", or "course.*" for all):
    # make_course, the start sampling, and through the course it builds the metrics (layer_x
    # for layers passed) and the rendering; a config that sets another away from its default
    # is refused for this scenario (it would be ignored), but for the values that build no
    # layer (SwarmConfig._check_scenario_fields). A scenario of one's own reads every one
    # unless it names fewer; tests/test_input_errors_env.py checks the declarations against
    # the courses and starts each field changes
    course_config_fields: ClassVar[frozenset[str]] = frozenset({"course.*"})
    # the config fields only make_course reads ("part.field" or "part.*", of "course" and the
    # SCENARIO_PARTS): a course given instead (parallel_env(course=...)) leaves them unread,
    # so one set away from its default beside a course is refused (SwarmConfig.
    # check_given_course); a make_course of one's own that reads others names them here.
    # Its course fields are some of course_config_fields (the others are refused anyway)
    course_fields: ClassVar[frozenset[str]] = frozenset()
    # the named random streams it draws (swarm_env.streams.source_generator): a sensor may not
    # take one of these names, or both would draw the same numbers
    stream_names: ClassVar[tuple[str, ...]] = ()

    def __init__(self, config: SwarmConfig, course: Course | None = None) -> None:
        self.config = config
        self.n_robots = config.n_robots
        self.course: Course = self.make_course() if course is None else course

    @abstractmethod
    def make_course(self) -> Course:
        """The course geometry for this config (called once, at construction)."""

    def reset(self, rng: np.random.Generator) -> None:  # noqa: B027 - optional hook
        """Start an episode (a time-varying scenario resets its clock here)."""

    @abstractmethod
    def sample_start(self, rng: np.random.Generator) -> np.ndarray:
        """(N, 2) start positions drawn from the env's stream ``rng``."""

    def cost(self, positions: np.ndarray, time: float) -> np.ndarray:
        """The cost of each position at time ``time`` (s): its distance to the source."""
        return self.course.cost(positions)

    def source(self, time: float) -> tuple[float, float]:
        """Where the cost field has its minimum at ``time``."""
        return self.course.source

    def reward(self, previous_cost: np.ndarray, cost: np.ndarray,
               collided_now: np.ndarray) -> np.ndarray:
        """progress_weight · (cost[k] − cost[k+1]) − collision_penalty on the collision step."""
        r = self.config.reward
        reward = r.progress_weight * (previous_cost - cost)
        if len(collided_now):
            reward[collided_now] -= r.collision_penalty
        return reward

    def metrics(self, positions: np.ndarray, active: np.ndarray) -> SwarmMetrics:
        """Fitness (eq. 42), collided robots and layers passed of the swarm now."""
        return swarm_metrics(positions, active, self.course)

    def done(self, step: int) -> bool:
        """Whether the episode ends (every remaining robot truncated) after ``step`` steps."""
        return step >= self.config.episode.max_steps

    @property
    def pinned_global_best(self) -> tuple[float, float] | None:
        """A point every robot receives as its global best y_g, or None (the memory's own y_g,
        eq. 5). The ``goal`` scenario pins y_g to its goal ("move to a location by setting
        y_g as that location")."""
        return None

    def describe(self) -> dict[str, Any]:
        """What distinguishes this scenario's instance (for records)."""
        return {"name": self.name}
