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
                              ≥ ``start_min_separation`` apart (seeded by ``reset(seed=...)``);
                              the square (and the course) grow with N beyond 6 robots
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
last_command          2      u[k]: the previous command as saturated by magnitude (the PSO
                             inertia term; a force model may execute less of it)
heading               1      θ, rad in [−π, π) (``robot_model="diff_drive"`` only, after
                             last_command: the robot model's state fields)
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

The layout is built once, from the parts that observe (see :mod:`swarm_env.sensors`): the
odometry sensor, the robot model's state, the cost sensor, the swarm memory, then the
exteroceptive sensors; ``env.obs_layout`` is the one place every fill and policy reads.

What the env composes, and where each part lives (the extension points):

=================  =========================================  ==============================
part               default                                    seam
=================  =========================================  ==============================
scenario           ``obstacle_course``: course, start, cost,  :mod:`swarm_env.scenario`,
                   reward, metrics, episode end (also         ``scenario=NAME``
                   ``forest``, ``gap_course``,
                   ``moving_source``, ``goal``)
robot model        ``holonomic`` (``dynamics="physics"``) or  :mod:`swarm_env.robots`,
                   ``ideal``                                  ``robot_model=NAME``
sensors            odometry, cost, six-sector range sensor;   :mod:`swarm_env.sensors`,
                   noise options ``range_noise``,             ``sensors=[...]``
                   ``sector_dropout``, ``position_noise``,
                   ``cost_noise`` (0: off)
memory             personal/global bests, unlimited range     :mod:`swarm_env.memory`,
                   (static or decaying costs, range, delay)   ``memory=``, ``comm_range=`` …
random streams     env, each policy, each noise source        :mod:`swarm_env.streams`
=================  =========================================  ==============================

Version history: v0 — the paper's course, six robots; the seams above (any ``n_robots``, a
scenario and robot-model registry, sensors declaring their fields, independent random streams)
came without changing a ``Swarm-v0`` episode except the policies' random draws, which no
longer replay the env's stream. Stricter input checks since (actions of strings or complex
numbers, a sensor keyword against a given sensor or without a sector sensor, a course file's
fields, decay with cost noise, a course-building option beside ``course=``, reset positions
of strings or complex numbers, a forest without an obstacle) refuse what was accepted before;
every episode of valid input is unchanged.
"""

from __future__ import annotations

import copy
import weakref
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from swarm_env import streams
from swarm_env.config import ConfigError, SwarmConfig
from swarm_env.contacts import CONTACT_EPS
from swarm_env.course import Course
from swarm_env.layout import ObservationLayout
from swarm_env.memory import SwarmMemory
from swarm_env.metrics import SwarmMetrics
from swarm_env.robots import RobotModel, make_robot_model
from swarm_env.scenario import Scenario, make_scenario
from swarm_env.sensors import CostSensor, Odometry, SectorRangeSensor, SectorScanner, Sensor
from swarm_env.sensors.sectors import SectorReadings
from swarm_env.world import World

ENV_NAME = "swarm_v0"


def compose_layout(odometry: Sensor, model_fields: Sequence[Any], cost: Sensor,
                   memory_fields: Sequence[Any], sensors: Sequence[Sensor]) -> ObservationLayout:
    """The observation layout of these parts, in the env's order (module docstring)."""
    fields = [*odometry.fields, *model_fields, *cost.fields, *memory_fields]
    groups: dict[str, tuple[str, ...]] = {}
    for sensor in sensors:
        fields.extend(sensor.fields)
        groups.update(sensor.groups)
    return ObservationLayout(fields, groups)


def observation_layout(n_sectors: int = 6) -> ObservationLayout:
    """The default env's observation layout for ``n_sectors`` sectors (module docstring)."""
    return compose_layout(Odometry(), RobotModel.fields, CostSensor(), SwarmMemory.fields,
                          [SectorRangeSensor(n_sectors=n_sectors)])


def _as_course(course: Course | str | Path | Sequence[Sequence[float]] | None,
               config: SwarmConfig) -> Course | None:
    """The course ``course=`` gives, or None; ``config`` may set no field that only shapes the
    scenario's own course (:meth:`SwarmConfig.check_given_course`): it would be ignored."""
    if course is None:
        return None
    config.check_given_course(geometry=isinstance(course, Course | str | Path))
    if isinstance(course, Course):
        return course
    if isinstance(course, str | Path):
        return Course.load(course, label=f"course={str(course)!r}")
    return Course.from_circles(course, base=config.course)


def _config_of_sensors(config: SwarmConfig, sensors: Sequence[Sensor],
                       overrides: Mapping[str, Any]) -> SwarmConfig:
    """``config`` with its sensor section taken from the given SectorRangeSensor, if any:
    what reads ``config.sensor`` (the safety rule's range and sectors, DVC's empty-sector
    distance, the renderer) must see the sensor the robots carry, not the default one. A
    sensor keyword among ``overrides`` that says otherwise than that sensor is a ConfigError
    naming both (one of the two would be dropped)."""
    sector = next((s for s in sensors if isinstance(s, SectorRangeSensor)), None)
    if sector is None:  # nothing reads the sector options: one given would be dropped
        default = SwarmConfig().sensor
        for key in _SECTOR_KEYWORDS:
            field = _SENSOR_FIELD.get(key, key)
            if key in overrides and getattr(config.sensor, field) != getattr(default, field):
                raise ConfigError(
                    f"{key}={overrides[key]!r} is not read when sensors= holds no "
                    f"SectorRangeSensor (it holds {[type(s).__name__ for s in sensors]}): set "
                    "it on a SectorRangeSensor in sensors, or drop it")
        return config
    carried = {key: getattr(sector, _SENSOR_FIELD.get(key, key)) for key in _SECTOR_KEYWORDS}
    for key, value in carried.items():
        if key in overrides and getattr(config.with_overrides(**{key: overrides[key]}).sensor,
                                        _SENSOR_FIELD.get(key, key)) != value:
            raise ConfigError(f"{key}={overrides[key]!r} disagrees with the SectorRangeSensor "
                              f"given in sensors ({key} {value!r}): set it on the sensor, or "
                              "drop one of the two")
    out = config.with_overrides(**carried)
    return config if out == config else out  # the same config object when it agrees


# the SensorConfig field behind a flat keyword whose name differs from it
_SENSOR_FIELD = {"sensor_range": "range"}
# the flat sensor keywords only a SectorRangeSensor reads (its attributes of those names)
_SECTOR_KEYWORDS = ("sensor_range", "n_sectors", "range_noise", "sector_dropout",
                    "robot_ranges")


def _own_sensor(sensor: Sensor, env: SwarmEnv) -> Sensor:
    """``sensor``, or a deep copy of it if another live env carries it already: a sensor holds
    its env's course and readings (``attach``, ``measure``) and its noise streams, so one
    object in two envs (``gymnasium.make_vec(..., sensors=[...])`` passes the same list to
    every copy) would sense the wrong course and replay its noise."""
    owner = sensor.__dict__.get("_carried_by")
    carrier = owner() if owner is not None else None
    if carrier is not None and carrier is not env:
        sensor = copy.deepcopy(sensor)
    sensor.__dict__["_carried_by"] = weakref.ref(env)
    return sensor


# NumPy dtype kinds an action may have: float, signed and unsigned integer, bool (an integer
# in NumPy and Python alike, and what a stack with float rows makes of it anyway)
REAL_KINDS = "fiub"


def real_array(value: Any) -> np.ndarray | None:
    """``value`` as a float64 array if it is real numbers (:data:`REAL_KINDS`), else None: no
    strings ``float()`` would parse, no complex numbers (whose imaginary part a cast drops),
    no objects. The check of an action, and of the positions ``reset`` is given."""
    try:
        given = np.asarray(value)
        return given.astype(np.float64) if given.dtype.kind in REAL_KINDS else None
    except (TypeError, ValueError):  # a ragged list, or an object NumPy cannot take
        return None


class SwarmEnv(ParallelEnv):
    """The swarm obstacle course (see the module docstring for spaces, rewards and episodes).

    Args:
        config: the full :class:`~swarm_env.config.SwarmConfig` (defaults: the paper's 6
            robots on our default course).
        course: override the scenario's course: a :class:`~swarm_env.course.Course`, a JSON
            file written by ``Course.save``, or a list of ``(x, y, radius)`` circles (which take
            the walls, squares, source and layers from the config). A field that only builds
            the scenario's own course (``course_seed``, ``layer_counts`` other than zeros, the
            forest's and gap's fields, ...; with a Course or file also the walls and squares)
            set away from its default beside it is a ConfigError: it would be ignored.
        sensors: the exteroceptive sensors, in layout order (default: one
            :class:`~swarm_env.sensors.SectorRangeSensor` with the config's range and sectors).
            A SectorRangeSensor given here sets the config's sensor section (``env.config``
            describes the sensor the robots carry; a sensor keyword that disagrees with it
            is a ConfigError, and so is a sector keyword set away from its default when no
            SectorRangeSensor is given). A sensor another env carries already is deep-copied
            (a sensor holds its env's course, readings and noise streams): ``env.sensors``
            are the ones this env measures with.
        render_mode: ``None``, ``"human"`` or ``"rgb_array"``.
        show_sectors: draw each robot's sector readings when rendering.
        **overrides: flat config keywords applied on top of ``config``: ``n_robots``,
            ``scenario``, ``dt``, ``dynamics``, ``robot_model``, ``max_steps``, ``physics_dt``,
            ``course_seed``, ``radius``, ``max_speed``, ``max_accel``, ``sensor_range``,
            ``n_sectors``, ``progress_weight``, ``collision_penalty``, the memory's
            ``memory``, ``memory_decay``, ``comm_range``, ``comm_delay``, the source's
            ``source_motion``, ``source_speed``, ``source_heading``, ``source_radius``,
            ``arrival_radius``, the sensing noise ``range_noise``, ``sector_dropout``,
            ``position_noise``, ``cost_noise`` (0: off), ``robot_ranges`` (the
            ``sector_robot_distance`` field), the scenarios' ``forest_density``,
            ``forest_min_gap``, ``gap_widths``, ``gap_wall_x``, and every
            :class:`~swarm_env.config.CourseConfig` field.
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
        sensors: Sequence[Sensor] | None = None,
        render_mode: str | None = None,
        show_sectors: bool = False,
        **overrides: Any,
    ) -> None:
        config = SwarmConfig() if config is None else config
        if not isinstance(config, SwarmConfig):
            raise ConfigError(f"config must be a SwarmConfig, got {config!r}")
        self.config = config.with_overrides(**overrides) if overrides else config
        if sensors is not None:
            if isinstance(sensors, str | bytes | Mapping | Sensor) or not isinstance(
                    sensors, Iterable):
                raise ConfigError(f"sensors must be a list of Sensor objects (e.g. "
                                  f"[SectorRangeSensor()]), got {sensors!r}")
            sensors = tuple(sensors)
            for sensor in sensors:
                if not isinstance(sensor, Sensor):
                    raise ConfigError(f"sensors must be Sensor objects, got {sensor!r}")
            self.config = _config_of_sensors(self.config, sensors, overrides)
            sensors = tuple(_own_sensor(sensor, self) for sensor in sensors)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.render_mode = render_mode
        if not isinstance(show_sectors, bool):
            raise ConfigError(f"show_sectors must be True or False, got {show_sectors!r}")
        self.show_sectors = show_sectors
        cfg = self.config
        self.scenario: Scenario = make_scenario(cfg, _as_course(course, cfg))
        self.course = self.scenario.course
        self.n_robots = cfg.n_robots
        self.dt = cfg.episode.dt
        self.max_steps = cfg.episode.max_steps
        self.possible_agents = [f"robot_{i}" for i in range(self.n_robots)]
        self.agent_name_mapping = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self._live_index: list[int] = []
        # a wrapper's last word on the parsed commands, set only for the duration of its own
        # step call (SafetyShield: scale them without a second dict round trip); see step()
        self._command_filter: Callable[[np.ndarray], np.ndarray] | None = None

        self.model: RobotModel = make_robot_model(cfg)
        self.world = World(cfg, self.course, self.model)
        # y_g may be pinned by the scenario (``goal``); limited range needs true centres
        self.memory = SwarmMemory(self.n_robots, config=cfg.memory, dt=self.dt,
                                  pinned_global_best=self.scenario.pinned_global_best)
        sc = cfg.sensor  # the noise options are 0 (off) by default
        self.odometry: Sensor = Odometry(position_noise=sc.position_noise)
        self.cost_sensor: Sensor = CostSensor(noise=sc.cost_noise)
        if sensors is None:
            sensors = [SectorRangeSensor(sc.range, sc.n_sectors, range_noise=sc.range_noise,
                                         sector_dropout=sc.sector_dropout,
                                         robot_ranges=sc.robot_ranges)]
        self.sensors: tuple[Sensor, ...] = tuple(sensors)
        self._all_sensors = (self.odometry, self.cost_sensor, *self.sensors)
        names = [s.name for s in self._all_sensors]
        taken = set(self.scenario.stream_names)  # the scenario's own named streams
        for sensor in self._all_sensors:
            if names.count(sensor.name) > 1:
                raise ConfigError(f"two sensors are named {sensor.name!r}: a sensor's name is "
                                  "its random stream and must be unique")
            if sensor.name in taken:
                raise ConfigError(f"a sensor is named {sensor.name!r}, the name of a random "
                                  f"stream of scenario {self.scenario.name!r}: the two would "
                                  "draw the same numbers; give the sensor another name")
            sensor.attach(self)
        self.obs_layout = compose_layout(self.odometry, self.model.fields, self.cost_sensor,
                                         self.memory.fields, self.sensors)
        self.obs_dim = self.obs_layout.dim
        self._observation_space = spaces.Box(-np.inf, np.inf, (self.obs_dim,), np.float32)

        self.cost = np.zeros(self.n_robots)
        self.step_count = 0
        self._live = np.zeros(self.n_robots, dtype=bool)
        self._seed_sequence: np.random.SeedSequence | None = None
        self._np_random: np.random.Generator | None = None
        self._sensor_rngs: list[np.random.Generator] = []
        self._blocks: list[np.ndarray] = []
        self._block_shapes: list[tuple[int, tuple[int, int]]] = []
        self._geometry: SectorScanner | None = None
        self._renderer: Any = None
        self._metrics: SwarmMetrics | None = None

    @property
    def last_command(self) -> np.ndarray:
        """(N, 2) u[k]: every robot's last command as executed (the robot model's record)."""
        return self.model.last_command

    @property
    def readings(self) -> SectorReadings | None:
        """The last sector readings of the first sector range sensor (None before a reset
        or without one)."""
        for sensor in self.sensors:
            if isinstance(sensor, SectorRangeSensor):
                return sensor.readings
        return None

    # --- spaces -----------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        """The observation space (one shared object for every agent)."""
        self._check_agent_name(agent)
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Box:
        """The action space (one shared object for every agent)."""
        self._check_agent_name(agent)
        return self.model.action_space

    def _check_agent_name(self, agent: str) -> None:
        if agent not in self.agent_name_mapping:
            raise KeyError(f"unknown agent {agent!r}; agents are robot_0..robot_{self.n_robots-1}")

    # --- episode ----------------------------------------------------------------------------
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode. ``options={"positions": (N, 2) array}`` places the robots.

        ``seed`` seeds every stream of the env (:mod:`swarm_env.streams`): the start sampling
        and each sensor's noise; without a seed they continue where they were.
        """
        if seed is not None or self._seed_sequence is None:
            self._seed_sequence = streams.root(seed)
            self._np_random = streams.generator(self._seed_sequence)
            self._sensor_rngs = [streams.source_generator(self._seed_sequence, s.name)
                                 for s in self._all_sensors]
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"reset options must be a dict (e.g. {{'positions': array}}) or "
                             f"None, got {options!r}")
        options = options or {}
        unknown = set(options) - {"positions"}
        if unknown:  # PettingZoo's API test passes arbitrary options: warn, do not fail
            gymnasium.logger.warn(f"reset ignores unknown options {sorted(unknown)}")
        self.scenario.reset(self._np_random)
        if "positions" in options:
            positions = self._check_positions(options["positions"])
        else:
            positions = self.scenario.sample_start(self._np_random)
        self.world.reset(positions)
        self.model.reset()
        self._metrics = None
        self._set_agents(list(range(self.n_robots)))
        self.step_count = 0
        self._measure(first=True)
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
            raise RuntimeError("step() called before reset(); call reset() first"
                               if not self._blocks else
                               "step() called on a finished episode; call reset() first")
        commands = self._parse_actions(actions)
        if self._command_filter is not None:  # (N, 2) float64, zeros for robots not live
            commands = self._command_filter(commands)
        names, index = self.agents, self._live_index  # the live agents, in index order
        commands = self.model.command(commands, self._live)
        previous_cost = self.cost
        collided_now = self.world.advance(commands)
        self._metrics = None
        self.step_count += 1
        self._measure()
        reward = self.scenario.reward(previous_cost, self.cost, collided_now)
        truncated = self.scenario.done(self.step_count)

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

    def _measure(self, first: bool = False) -> None:
        """The cost field at the robots (true: reward and infos), every sensor's blocks, and
        the memory fed by the odometry and cost readings (eqs. 4–5)."""
        self.cost = self.scenario.cost(self.world.positions, self.step_count * self.dt)
        rngs = self._sensor_rngs
        position, velocity = self.odometry.measure(self, rngs[0])
        (cost,) = self.cost_sensor.measure(self, rngs[1])
        where = self.world.positions if self.memory.needs_locations else None
        if first:
            self.memory.reset(position, cost, where)
        else:
            self.memory.update(position, cost, self.world.active, where)
        blocks = [position, velocity]
        blocks.extend(self.model.observe())
        blocks.append(cost)
        blocks.extend(self.memory.observe())
        for sensor, rng in zip(self.sensors, rngs[2:], strict=True):
            blocks.extend(sensor.measure(self, rng))
        if first:
            self._block_shapes = self._check_blocks(blocks)
        for i, shape in self._block_shapes:
            blocks[i] = blocks[i].reshape(shape)
        self._blocks = blocks

    def _check_blocks(self, blocks: list[np.ndarray]) -> list[tuple[int, tuple[int, int]]]:
        """Check once per episode that every part returned one C-contiguous float64 array per
        field, reshapeable to (N, size); return the blocks that need a reshape, and to what."""
        fields = self.obs_layout.fields
        if len(blocks) != len(fields):
            raise RuntimeError(f"the observation parts returned {len(blocks)} blocks for "
                               f"{len(fields)} fields ({[f.name for f in fields]})")
        shapes: list[tuple[int, tuple[int, int]]] = []
        for i, (block, field) in enumerate(zip(blocks, fields, strict=True)):
            shape = (self.n_robots, field.size)
            if not (isinstance(block, np.ndarray) and block.dtype == np.float64
                    and block.flags.c_contiguous and block.size == shape[0] * shape[1]):
                raise RuntimeError(
                    f"observation field {field.name!r}: its part must return a C-contiguous "
                    f"float64 array of {shape[0]} x {shape[1]} values, got "
                    f"{getattr(block, 'dtype', type(block).__name__)} "
                    f"{getattr(block, 'shape', '')}")
            if block.shape != shape:
                shapes.append((i, shape))
        return shapes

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
            try:  # real numbers only: no strings float() would parse, no complex
                values = np.array(list(actions.values()))
                values = values.astype(np.float64, copy=False) \
                    if values.dtype.kind in REAL_KINDS else None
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
            value = real_array(action)
            if value is None:
                raise ValueError(f"action for {agent!r} must be real numbers, got {action!r}")
            if value.shape != (2,):
                raise ValueError(f"action for {agent!r} must have shape (2,), got {value.shape}")
            if not np.isfinite(value).all():
                raise ValueError(f"action for {agent!r} must be finite, got {value.tolist()}")
        missing = [a for a in self.agents if a not in actions]
        raise KeyError(f"missing actions for live agents {missing}")

    def _check_positions(self, positions: Any) -> np.ndarray:
        """``reset``'s ``options['positions']`` as an (N, 2) float64 array, or a ValueError
        naming the robot and its value: real numbers (the actions' check), finite, inside the
        walls and clear of every body (a robot starting in contact is collided at once)."""
        p = real_array(positions)
        if p is None:
            raise ValueError(f"options['positions'] must be a ({self.n_robots}, 2) array of real "
                             f"numbers, got {positions!r}")
        if p.shape != (self.n_robots, 2):
            raise ValueError(f"options['positions'] must be a ({self.n_robots}, 2) array (one "
                             f"(x, y) per robot), got shape {p.shape}")
        finite = np.isfinite(p).all(axis=1)
        if not finite.all():
            i = int(np.flatnonzero(~finite)[0])
            raise ValueError(f"options['positions'][{i}] = {p[i].tolist()} is not finite (robot "
                             f"{i}'s start)")
        c, r = self.course, self.config.robot.radius
        outside = ((p[:, 0] - r < c.x_min) | (p[:, 0] + r > c.x_max)
                   | (np.abs(p[:, 1]) + r > c.half_height))
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise ValueError(
                f"options['positions']: robot {i} at {p[i].tolist()} is not inside the walls "
                f"(x in [{c.x_min}, {c.x_max}], |y| <= {c.half_height}, radius {r})"
            )
        if self._geometry is None:
            self._geometry = SectorScanner(c.obstacles, c.walls, r, 1.0, 1)
        free = self._geometry.free_distances(p)
        touching = free <= CONTACT_EPS  # a contact: the robot would count as collided at once
        if touching.any():
            i, k = (int(v) for v in np.argwhere(touching)[0])
            raise ValueError(f"options['positions']: robot {i} at {p[i].tolist()} "
                             f"{'overlaps' if free[i, k] < 0 else 'touches'} a body (free "
                             f"distance {free[i, k]:.3g} m; a contact is a free distance of at "
                             f"most {CONTACT_EPS:g} m, and a robot starting in one is collided "
                             f"on its first step); the body is {self._body_name(k, p)}")
        return p

    def _body_name(self, k: int, positions: np.ndarray) -> str:
        """The body of column ``k`` of :meth:`SectorScanner.free_distances`: the robots, then
        the obstacles, then the walls (bottom, right, top, left), named for a message."""
        n, obstacles = len(positions), self.course.obstacles
        if k < n:
            return f"robot {k} at {positions[k].tolist()}"
        if k < n + len(obstacles):
            x, y, radius = obstacles[k - n].tolist()
            return f"obstacle {k - n} at {[x, y]} (radius {radius:g})"
        return f"the {('bottom', 'right', 'top', 'left')[k - n - len(obstacles)]} wall"

    # --- observations -----------------------------------------------------------------------
    def observation_array(self) -> np.ndarray:
        """(N, obs_dim) float32 observations of every robot, live or not (a fresh array)."""
        if not self._blocks:  # nothing measured yet
            raise RuntimeError("observations (and state()) exist once the env is reset: call "
                               "reset() first")
        obs = np.empty((self.n_robots, self.obs_dim), dtype=np.float32)
        return self.obs_layout.fill(obs, self._blocks)

    def _observations(self, mask: np.ndarray) -> dict[str, np.ndarray]:
        obs = self.observation_array()
        return {self.possible_agents[i]: obs[i] for i in np.flatnonzero(mask).tolist()}

    def swarm_metrics(self) -> SwarmMetrics:
        """Fitness (eq. 42), collided count and layers passed of the swarm now."""
        if self._metrics is None:
            self._metrics = self.scenario.metrics(self.world.positions, self.world.active)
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
            source=self.scenario.source(self.step_count * self.dt),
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
