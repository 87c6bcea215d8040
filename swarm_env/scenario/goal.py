"""``goal``: reach a location by setting y_g to it (Section 5: "move to a location by setting
y_g as that location").

The course, the start and the cost field (the distance to the goal) are those of
``obstacle_course``, with the goal at ``CourseConfig.source`` (``--source X Y`` moves it). The
swarm memory does not search for the goal: every robot receives the goal itself as its global
best y_g (cost 0) from the first step, whatever it has measured; the personal bests still
follow eq. 4. The question is whether the controllers bring a swarm to a known location
through the obstacles, how fast, and with how many robots lost.

============================  ==================================================================
Agents, action                as ``obstacle_course`` (:mod:`swarm_env.env`)
Observation (per robot)       as ``obstacle_course``; ``global_best`` is the goal and
                              ``global_best_cost`` 0 for every robot at every step
Reward (per robot)            ``progress_weight`` · (cost[k] − cost[k+1]) − ``collision_penalty``
                              on the collision step; cost = the distance to the goal
Starting state                as ``obstacle_course``
Termination, truncation       as ``obstacle_course``: a robot ends when it collides, the episode
                              at ``max_steps`` (arriving does not end it)
Infos ``swarm``               the swarm metrics plus ``source_x``, ``source_y`` (the goal),
                              ``source_distance`` (mean over the operational robots),
                              ``n_within`` (robots within ``arrival_radius``), ``arrival_time``
                              (first time ``source_distance`` ≤ ``arrival_radius``, 5 m; None
                              before): the time to arrive; robots lost = ``n_collided``
Neutral setting               none: pinning y_g is the scenario. The course, the start
                              positions and the cost field equal the default's bit for bit
============================  ==================================================================

Version history: v0 — first version (the issue "Scenarios: the paper's open questions",
item 6).
"""

from __future__ import annotations

from swarm_env.config import SwarmConfig
from swarm_env.course import Course
from swarm_env.scenario.moving_source import MovingSource

__all__ = ["GoalReaching"]


class GoalReaching(MovingSource):
    """The obstacle course with y_g pinned to the goal (see the module docstring).

    The source never moves here (``source_motion`` needs ``moving_source``); the arrival
    metrics are :class:`~swarm_env.scenario.moving_source.MovingSource`'s.
    """

    name = "goal"
    config_fields = frozenset({"source.arrival_radius"})

    def __init__(self, config: SwarmConfig, course: Course | None = None) -> None:
        super().__init__(config, course)
        self.goal: tuple[float, float] = self._start

    @property
    def pinned_global_best(self) -> tuple[float, float]:
        """What every robot receives as y_g (read by the env to build its memory)."""
        return self.goal

    def describe(self) -> dict[str, object]:
        return {"name": self.name, "goal": list(self.goal)}
