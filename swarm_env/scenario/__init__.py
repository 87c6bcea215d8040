"""Scenarios: the tasks a swarm faces (see :mod:`.base`), by name.

===================  ============================================================  =========
name                 scenario                                                      since
===================  ============================================================  =========
``obstacle_course``  :class:`~.obstacle_course.ObstacleCourse`: the paper's course  v0
                     (Figure 4 reconstructed), growing with N
``moving_source``    :class:`~.moving_source.MovingSource`: the same course, the   v0.2
                     source moves (linear, circle, random waypoints)
``goal``             :class:`~.goal.GoalReaching`: the same course, y_g pinned to   v0.2
                     the goal
``forest``           :class:`~.forest.Forest`: a seeded random obstacle forest      v0.2
                     (density, minimum gap) on the same walls
``gap_course``       :class:`~.gap_course.GapCourse`: one wall of obstacles with    v0.2
                     openings of given widths (1.05 … 2 m)
===================  ============================================================  =========

``parallel_env(scenario=NAME)`` selects one; ``swarm_env.scenarios()`` lists the names;
:func:`register_scenario` adds a :class:`Scenario` subclass under its ``name``.
"""

from __future__ import annotations

from swarm_env import _registry
from swarm_env.config import ConfigError, SwarmConfig
from swarm_env.course import Course
from swarm_env.scenario.base import Scenario
from swarm_env.scenario.forest import Forest
from swarm_env.scenario.gap_course import GapCourse
from swarm_env.scenario.goal import GoalReaching
from swarm_env.scenario.moving_source import MovingSource
from swarm_env.scenario.obstacle_course import ObstacleCourse, course_for

__all__ = ["Forest", "GapCourse", "GoalReaching", "MovingSource", "ObstacleCourse", "Scenario",
           "course_for", "make_scenario", "register_scenario", "registered"]

_REGISTRY: dict[str, type[Scenario]] = {}


def register_scenario(cls: type[Scenario], *, replace: bool = False) -> type[Scenario]:
    """Register a :class:`Scenario` subclass under its ``name`` (usable as a decorator).

    A name already taken by another class is a ValueError naming both, unless ``replace``
    (then the new class takes the name; registering the same class again changes nothing).
    """
    if not (isinstance(cls, type) and issubclass(cls, Scenario)):
        raise TypeError(f"a scenario must be a Scenario subclass, got {cls!r}")
    return _registry.add(_REGISTRY, cls, register="register_scenario", replace=replace)


def registered() -> tuple[str, ...]:
    """The registered scenario names (``swarm_env.scenarios()``)."""
    return tuple(_REGISTRY)


def make_scenario(config: SwarmConfig, course: Course | None = None) -> Scenario:
    """The scenario ``config.scenario`` names, built for ``config`` (and ``course``)."""
    cls = _REGISTRY.get(config.scenario)
    if cls is None:
        raise ConfigError(f"SwarmConfig.scenario must be one of {registered()}, "
                          f"got {config.scenario!r}")
    return cls(config, course)


register_scenario(ObstacleCourse)
register_scenario(MovingSource)
register_scenario(GoalReaching)
register_scenario(Forest)
register_scenario(GapCourse)
