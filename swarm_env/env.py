"""The swarm obstacle course as a PettingZoo ``ParallelEnv`` on pymunk dynamics.

N holonomic disc robots start in a square on the left and cross layers of circular obstacles
toward a source on the right (our reconstruction of Rossides et al. 2021, Figure 4). Each
controller step of Δt every operational robot commands a world-frame velocity; a robot that
touches an obstacle, a wall or another robot is disabled and stays in place as an obstacle.

============================  ====================================================================
Agents                        ``robot_0`` … ``robot_{N-1}``
Action (per robot)            ``Box(-max_speed, max_speed, (2,), float32)``: the commanded
                              velocity u[k+1] in m/s, world frame. Any finite command is accepted
                              and saturated to ``max_speed`` by magnitude (the physical limit);
                              NaN/inf or a wrong shape is an error.
Observation (per robot)       one flat ``float32`` vector; ``env.obs_layout`` maps each name to
                              its slice (table below)
Reward (per robot)            ``progress_weight`` · (cost[k] − cost[k+1]) − ``collision_penalty``
                              on the step the robot collides; cost = distance to the source
Starting state                robots at rest, uniform in the start square, centres
                              ≥ ``start_min_separation`` apart (seeded by ``reset(seed=...)``)
Termination                   a robot is terminated on the step it collides and leaves ``agents``
Truncation                    every remaining robot at ``max_steps`` controller steps
Infos (per robot)             ``collided``, ``cost``, and ``swarm``: the swarm metrics (eq. 42)
============================  ====================================================================

Observation layout (S = ``n_sectors``, default 6; 37 floats by default):

====================  =====  ==================================================================
name                  size   meaning
====================  =====  ==================================================================
position              2      robot centre x[k], m (origin at the start square's centre)
velocity              2      measured velocity, m/s
last_command          2      u[k]: the previous command as saturated (the PSO inertia term)
cost                  1      distance from the robot to the source, m
personal_best         2      y: the robot's best position so far (eq. 4)
personal_best_cost    1      its cost
global_best           2      y_g: the swarm's best personal best (eq. 5)
global_best_cost      1      its cost
sector_distance       S      free distance to the closest body per sector; the range if empty
sector_direction      2S     unit vector toward that body per sector (x, y); 0 if empty
sector_present        S      1 if the sector holds a body within range, else 0
sectors               4S     the three sector blocks together
====================  =====  ==================================================================
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from swarm_env import _kernels
from swarm_env.config import ConfigError, SwarmConfig
from swarm_env.course import Course, sample_start
from swarm_env.memory import SwarmMemory
from swarm_env.metrics import SwarmMetrics, swarm_metrics
from swarm_env.sensing import SectorReadings, Sensor
from swarm_env.world import World, saturate

ENV_NAME = "swarm_v0"


def observation_layout(n_sectors: int = 6) -> dict[str, slice]:
    """Name → slice of the flat observation vector (see the module docstring)."""
    sizes = [
        ("position", 2),
        ("velocity", 2),
        ("last_command", 2),
        ("cost", 1),
        ("personal_best", 2),
        ("personal_best_cost", 1),
        ("global_best", 2),
        ("global_best_cost", 1),
        ("sector_distance", n_sectors),
        ("sector_direction", 2 * n_sectors),
        ("sector_present", n_sectors),
    ]
    layout: dict[str, slice] = {}
    start = 0
    for name, size in sizes:
        layout[name] = slice(start, start + size)
        start += size
    layout["sectors"] = slice(layout["sector_distance"].start, start)
    return layout


def _as_course(course: Course | str | Path | Sequence[Sequence[float]] | None,
               config: SwarmConfig) -> Course:
    if course is None:
        return Course.generate(config.course)
    if isinstance(course, Course):
        return course
    if isinstance(course, str | Path):
        return Course.load(course)
    return Course.from_circles(course, base=config.course)


class SwarmEnv(ParallelEnv):
    """The swarm obstacle course (see the module docstring for spaces, rewards and episodes).

    Args:
        config: the full :class:`~swarm_env.config.SwarmConfig` (defaults: the paper's 6
            robots on our default course).
        course: override the generated course: a :class:`~swarm_env.course.Course`, a JSON
            file written by ``Course.save``, or a list of ``(x, y, radius)`` circles.
        render_mode: ``None``, ``"human"`` or ``"rgb_array"``.
        show_sectors: draw each robot's sector readings when rendering.
        **overrides: flat config keywords applied on top of ``config``: ``n_robots``, ``dt``,
            ``dynamics``, ``max_steps``, ``physics_dt``, ``course_seed``, ``radius``,
            ``max_speed``, ``max_accel``, ``sensor_range``, ``n_sectors``, ``progress_weight``,
            ``collision_penalty`` and every :class:`~swarm_env.config.CourseConfig` field.
    """

    metadata = {
        "name": ENV_NAME,
        "render_modes": ["human", "rgb_array"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        config: SwarmConfig | None = None,
        *,
        course: Course | str | Path | Sequence[Sequence[float]] | None = None,
        render_mode: str | None = None,
        show_sectors: bool = False,
        **overrides: Any,
    ) -> None:
        config = config or SwarmConfig()
        if not isinstance(config, SwarmConfig):
            raise ConfigError(f"config must be a SwarmConfig, got {config!r}")
        self.config = config.with_overrides(**overrides) if overrides else config
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.show_sectors = bool(show_sectors)
        self.course = _as_course(course, self.config)
        self._check_start_square()

        cfg = self.config
        self.n_robots = cfg.n_robots
        self.dt = cfg.episode.dt
        self.max_steps = cfg.episode.max_steps
        self.possible_agents = [f"robot_{i}" for i in range(self.n_robots)]
        self.agent_name_mapping = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self._live_index: list[int] = []
        self.obs_layout = observation_layout(cfg.sensor.n_sectors)
        self.obs_dim = self.obs_layout["sectors"].stop
        speed = np.float32(cfg.robot.max_speed)
        self._action_space = spaces.Box(-speed, speed, shape=(2,), dtype=np.float32)
        self._observation_space = spaces.Box(-np.inf, np.inf, (self.obs_dim,), np.float32)

        self.world = World(cfg, self.course)
        self.sensor = Sensor(
            self.course.obstacles,
            self.course.walls,
            cfg.robot.radius,
            cfg.sensor.range,
            cfg.sensor.n_sectors,
        )
        self.memory = SwarmMemory(self.n_robots)
        self.last_command = np.zeros((self.n_robots, 2))
        self.cost = np.zeros(self.n_robots)
        self.readings: SectorReadings | None = None
        self.step_count = 0
        self._live = np.zeros(self.n_robots, dtype=bool)
        self._np_random: np.random.Generator | None = None
        self._renderer: Any = None
        self._metrics: SwarmMetrics | None = None

    # --- spaces -----------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        """The observation space (one shared object for every agent)."""
        self._check_agent_name(agent)
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Box:
        """The action space (one shared object for every agent)."""
        self._check_agent_name(agent)
        return self._action_space

    def _check_agent_name(self, agent: str) -> None:
        if agent not in self.agent_name_mapping:
            raise KeyError(f"unknown agent {agent!r}; agents are robot_0..robot_{self.n_robots-1}")

    # --- episode ----------------------------------------------------------------------------
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode. ``options={"positions": (N, 2) array}`` places the robots."""
        if seed is not None or self._np_random is None:
            self._np_random, _ = seeding.np_random(seed)
        options = options or {}
        unknown = set(options) - {"positions"}
        if unknown:  # PettingZoo's API test passes arbitrary options: warn, do not fail
            gymnasium.logger.warn(f"reset ignores unknown options {sorted(unknown)}")
        c = self.config.course
        if "positions" in options:
            positions = self._check_positions(options["positions"])
        else:
            positions = sample_start(
                self._np_random,
                self.n_robots,
                self.course.start_center,
                self.course.start_size,
                c.start_min_separation,
            )
        self.world.reset(positions)
        self._metrics = None
        self._set_agents(list(range(self.n_robots)))
        self.step_count = 0
        self.last_command[:] = 0.0
        self.cost = self.course.cost(self.world.positions)
        self.memory.reset(self.world.positions, self.cost)
        self.readings = self.sensor.sense(self.world.positions)
        observations = self._observations(self._live)
        metrics = self.swarm_metrics().to_dict()
        infos = {
            a: {"collided": False, "cost": float(self.cost[i]), "swarm": metrics}
            for i, a in enumerate(self.agents)
        }
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def step(self, actions: Mapping[str, Any]) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Advance one controller step of Δt; every live robot must have an action."""
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        commands = self._parse_actions(actions)
        names, index = self.agents, self._live_index  # the live agents, in index order
        commands = saturate(commands, self.config.robot.max_speed)
        np.copyto(self.last_command, commands, where=self._live[:, None])
        previous_cost = self.cost
        collided_now = self.world.advance(commands)
        self._metrics = None
        self.step_count += 1
        positions = self.world.positions
        self.cost = self.course.cost(positions)
        self.memory.update(positions, self.cost, self.world.active)
        self.readings = self.sensor.sense(positions)

        r = self.config.reward
        reward = r.progress_weight * (previous_cost - self.cost)
        if len(collided_now):
            reward[collided_now] -= r.collision_penalty
        truncated = self.step_count >= self.max_steps

        obs = self.observation_array()
        metrics = self.swarm_metrics().to_dict()
        active = self.world.active
        reward_list, cost_list = reward.tolist(), self.cost.tolist()
        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for a, i in zip(names, index):  # noqa: B905 - both are the live agents
            done = not active[i]
            observations[a] = obs[i]
            rewards[a] = reward_list[i]
            terminations[a] = done
            truncations[a] = truncated and not done
            infos[a] = {"collided": done, "cost": cost_list[i], "swarm": metrics}
        if truncated:
            self._set_agents([])
        elif len(collided_now):
            self._set_agents(np.flatnonzero(active).tolist())
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _set_agents(self, index: list[int]) -> None:
        """The live agents, kept together as ``agents``, their indices and the mask."""
        self._live_index = index
        self._live[:] = False
        self._live[index] = True
        self.agents = [self.possible_agents[i] for i in index]

    def _parse_actions(self, actions: Mapping[str, Any]) -> np.ndarray:
        """Validate the action dict into an (N, 2) float64 array (zeros for robots not live)."""
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        # Fast path: exactly the live agents, each a finite (2,) command.
        agents = self.agents
        if len(actions) == len(agents):
            try:
                values = np.array(list(actions.values()), dtype=np.float64)
            except (TypeError, ValueError):
                values = None
            if values is not None and values.shape == (len(agents), 2) and np.isfinite(
                    values).all():
                if list(actions) == agents:  # the usual case: env.agents' order
                    if len(agents) == self.n_robots:
                        return values
                    index = self._live_index
                elif set(actions) == set(agents):
                    index = [self.agent_name_mapping[a] for a in actions]
                else:
                    index = None
                if index is not None:
                    commands = np.zeros((self.n_robots, 2))
                    commands[index] = values
                    return commands
        self._explain_bad_actions(actions)
        raise AssertionError("unreachable: _explain_bad_actions raises")

    def _explain_bad_actions(self, actions: Mapping[str, Any]) -> None:
        """Raise the error that names the first bad agent or value."""
        for agent, action in actions.items():
            i = self.agent_name_mapping.get(agent)
            if i is None:
                raise KeyError(f"action for unknown agent {agent!r}")
            if not self._live[i]:
                raise ValueError(
                    f"action for {agent!r}, which is no longer live (collided or truncated); "
                    "send actions only for env.agents"
                )
            try:
                value = np.asarray(action, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"action for {agent!r} is not numeric: {action!r}") from None
            if value.shape != (2,):
                raise ValueError(f"action for {agent!r} must have shape (2,), got {value.shape}")
            if not np.isfinite(value).all():
                raise ValueError(f"action for {agent!r} must be finite, got {value.tolist()}")
        missing = [a for a in self.agents if a not in actions]
        raise KeyError(f"missing actions for live agents {missing}")

    def _check_positions(self, positions: Any) -> np.ndarray:
        p = np.asarray(positions, dtype=np.float64)
        if p.shape != (self.n_robots, 2) or not np.isfinite(p).all():
            raise ValueError(
                f"options['positions'] must be a finite ({self.n_robots}, 2) array, got {p.shape}"
            )
        c, r = self.course, self.config.robot.radius
        outside = ((p[:, 0] - r < c.x_min) | (p[:, 0] + r > c.x_max)
                   | (np.abs(p[:, 1]) + r > c.half_height))
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise ValueError(
                f"options['positions']: robot {i} at {p[i].tolist()} is not inside the walls "
                f"(x in [{c.x_min}, {c.x_max}], |y| <= {c.half_height}, radius {r})"
            )
        free = self.sensor.free_distances(p)
        if (free < 0).any():
            i = int(np.argwhere(free < 0)[0, 0])
            raise ValueError(f"options['positions']: robot {i} at {p[i].tolist()} overlaps a body")
        return p

    def _check_start_square(self) -> None:
        """Fail at construction if an obstacle or wall reaches into the start square."""
        half = self.course.start_size / 2.0
        r = self.config.robot.radius
        cx, cy = self.course.start_center
        o = self.course.obstacles
        dx = np.maximum(np.abs(o[:, 0] - cx) - half, 0.0)
        dy = np.maximum(np.abs(o[:, 1] - cy) - half, 0.0)
        inside = np.hypot(dx, dy) < o[:, 2] + r
        if inside.any():
            raise ConfigError(
                f"obstacle {o[inside][0].tolist()} reaches into the start square "
                f"(centre {(cx, cy)}, size {2 * half}); robots could start in contact"
            )
        c = self.course
        if (cx - half - r <= c.x_min or cx + half + r >= c.x_max
                or abs(cy) + half + r >= c.half_height):
            raise ConfigError("the start square (plus a robot radius) must lie inside the walls")

    # --- observations -----------------------------------------------------------------------
    def observation_array(self) -> np.ndarray:
        """(N, obs_dim) float32 observations of every robot, live or not (a fresh array)."""
        rd, m = self.readings, self.memory
        obs = np.empty((self.n_robots, self.obs_dim), dtype=np.float32)
        if _kernels.observation_kernel is not None:  # the same values, one compiled pass
            _kernels.observation_kernel(
                self.world.positions, self.world.velocities, self.last_command, self.cost,
                m.personal_best, m.personal_best_cost, m.global_best, m.global_best_cost,
                rd.distance, rd.direction, rd.present, obs)
            return obs
        return self._observation_array_numpy(obs)

    def _observation_array_numpy(self, obs: np.ndarray) -> np.ndarray:
        lay, rd, m = self.obs_layout, self.readings, self.memory
        obs[:, lay["position"]] = self.world.positions
        obs[:, lay["velocity"]] = self.world.velocities
        obs[:, lay["last_command"]] = self.last_command
        obs[:, lay["cost"]] = self.cost[:, None]
        obs[:, lay["personal_best"]] = m.personal_best
        obs[:, lay["personal_best_cost"]] = m.personal_best_cost[:, None]
        obs[:, lay["global_best"]] = m.global_best
        obs[:, lay["global_best_cost"]] = m.global_best_cost
        obs[:, lay["sector_distance"]] = rd.distance
        obs[:, lay["sector_direction"]] = rd.direction.reshape(self.n_robots, -1)
        obs[:, lay["sector_present"]] = rd.present
        return obs

    def _observations(self, mask: np.ndarray) -> dict[str, np.ndarray]:
        obs = self.observation_array()
        return {self.possible_agents[i]: obs[i] for i in np.flatnonzero(mask).tolist()}

    def swarm_metrics(self) -> SwarmMetrics:
        """Fitness (eq. 42), collided count and layers passed of the swarm now."""
        if self._metrics is None:
            self._metrics = swarm_metrics(self.world.positions, self.world.active, self.course)
        return self._metrics

    # --- rendering --------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """Draw the course and the swarm (``rgb_array`` returns an (H, W, 3) uint8 array)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; nothing is drawn")
            return None
        from swarm_env.render import Renderer, RenderState

        if self._renderer is None:
            self._renderer = Renderer(
                self.course,
                self.config.robot.radius,
                self.config.sensor.range,
                show_sectors=self.show_sectors,
                render_fps=self.metadata["render_fps"],
            )
        metrics = self.swarm_metrics()
        state = RenderState(
            positions=self.world.positions.copy(),
            active=self.world.active.copy(),
            global_best=self.memory.global_best.copy(),
            global_best_index=self.memory.global_best_index,
            step=self.step_count,
            fitness=metrics.fitness,
            n_collided=metrics.n_collided,
            sectors=self.readings if self.show_sectors else None,
        )
        if self.render_mode == "rgb_array":
            return self._renderer.rgb_array(state)
        self._renderer.human(state)
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def state(self) -> np.ndarray:
        """The global state: every robot's observation, stacked and flattened."""
        return self.observation_array().reshape(-1)

    @property
    def state_space(self) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, (self.n_robots * self.obs_dim,), np.float32)
