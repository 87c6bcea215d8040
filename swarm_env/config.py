"""Configuration of the swarm environment: frozen dataclasses validated on construction.

Every number of the world is a field here, with the default of our reconstruction of the
paper's Figure 4 (see ``SPEC.md`` section 2 and the README). A bad value raises
:class:`ConfigError` naming the field and the value, at construction, never at ``step``.

=====================  =======================================================================
class                  what it holds
=====================  =======================================================================
:class:`RobotConfig`   disc radius, physical speed/acceleration limits of one robot
:class:`SensorConfig`  range-sensor range, angular sectors, and sensing noise (off by default)
:class:`CourseConfig`  the generated obstacle course (layers, walls, start/target squares)
:class:`EpisodeConfig` controller period Δt, episode length, physics sub-step, dynamics mode
:class:`RewardConfig`  the RL reward's weights (progress toward the source, collision penalty)
:class:`MemoryConfig`  the swarm memory: static or decaying costs, communication range and delay
:class:`SourceConfig`  the source's motion (``moving_source``) and the arrival radius
:class:`ForestConfig`  the ``forest`` scenario: obstacle density and minimum gap
:class:`GapConfig`     the ``gap_course`` scenario: the opening widths and the wall's x
:class:`SwarmConfig`   all of the above plus the number of robots
=====================  =======================================================================
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any, Literal

import numpy as np

from swarm_env.contacts import CONTACT_EPS

Dynamics = Literal["physics", "ideal"]
DYNAMICS_MODES: tuple[str, ...] = ("physics", "ideal")


MAX_SUBSTEPS = 100_000  # physics sub-steps per controller step (dt / physics_dt)
_MAX_GROWTH_EXPONENT = 700.0  # e^700 is finite in float64 (the largest is e^709.78)
# strides a moving source may travel per step (SwarmConfig._check_source_stride)
_MAX_SOURCE_STRIDE = 1000


class ConfigError(ValueError):
    """An invalid configuration value; the message names the field and the value."""


def _finite(owner: str, name: str, value: Any) -> float:
    # a number as given (int, float, NumPy scalar), not a string float() would parse: the
    # field keeps the value it was given, and a "3" would fail later, far from here
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{owner}.{name} must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ConfigError(f"{owner}.{name} must be finite, got {value!r}")
    return number


def _positive(owner: str, name: str, value: Any) -> None:
    if _finite(owner, name, value) <= 0:
        raise ConfigError(f"{owner}.{name} must be > 0, got {value!r}")


def _non_negative(owner: str, name: str, value: Any) -> None:
    if _finite(owner, name, value) < 0:
        raise ConfigError(f"{owner}.{name} must be >= 0, got {value!r}")


def _integer(owner: str, name: str, value: Any, minimum: int) -> int:
    """``value`` as an int (a NumPy integer too; no bool), or a ConfigError naming it."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral) \
            or value < minimum:
        raise ConfigError(f"{owner}.{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _pair(owner: str, name: str, value: Any) -> None:
    if not (isinstance(value, tuple) and len(value) == 2):
        raise ConfigError(f"{owner}.{name} must be a tuple of 2 numbers, got {value!r}")
    for v in value:
        _finite(owner, name, v)


@dataclass(frozen=True)
class RobotConfig:
    """One holonomic disc robot (the paper's Robotnik Summit XL Steel, Section 5.1).

    Attributes:
        radius: disc radius in m (1 m diameter robots).
        max_speed: physical speed limit in m/s; every command is saturated to it by magnitude.
        max_accel: physical acceleration limit in m/s² of the ``"physics"`` dynamics' low-level
            velocity controller. The paper only says "very high"; 5 m/s² is the smallest round
            value that admits Table 1's tuning (A+ = 2.43 m/s², |A−| = 2A+ = 4.86 m/s², eq. 30),
            as Section 3.5's guideline (step 3) requires.
        model: the robot model of ``dynamics="physics"`` (:mod:`swarm_env.robots`):
            ``"holonomic"``, bounded acceleration toward the command; ``"mecanum"``, four
            mecanum wheels on a pymunk body under forces; ``"diff_drive"``, a differential
            drive robot (heading, bounded v and ω) under force and torque. ``dynamics="ideal"``
            is the kinematic model whatever this says, and may not be combined with another.
        mass: body mass in kg of the force-driven models (``mecanum``, ``diff_drive``);
            125 kg, our reading of the Summit XL Steel's data sheet (not stated in the paper).
            The moment of inertia is the disc's, mass·radius²/2.
        damping: viscous resistance rate in 1/s of the ``mecanum`` model: a resistance force
            −mass·damping·v (rolling and drive-train losses) that the motors must overcome;
            0.2 /s is our assumption (the motors spend 12 % of their force cruising at 3 m/s).
        wheel_radius: ``mecanum`` wheel radius r in m: 0.125 m (Robotnik's 0.25 m mecanum
            wheel). The wheel-speed limit is ω_max = max_speed/r, so the top speed along a
            body axis is max_speed.
        half_wheelbase: ``mecanum`` l_x in m, half the front-rear wheel distance (Summit XL
            Steel: 0.430 m wheelbase).
        half_track: ``mecanum`` l_y in m, half the left-right wheel distance (Summit XL Steel:
            0.477 m track).
        max_turn_rate: ``diff_drive`` ω_max in rad/s (2 rad/s: our assumption, a 1 m robot
            at 3 m/s then turns on a radius of at least 1.5 m; the paper gives none).
        max_turn_accel: ``diff_drive`` angular acceleration bound in rad/s² (4 rad/s²: our
            assumption, full turn rate in 0.5 s). Its linear bounds are max_speed and
            max_accel.
    """

    radius: float = 0.5
    max_speed: float = 3.0
    max_accel: float = 5.0
    model: str = "holonomic"
    mass: float = 125.0
    damping: float = 0.2
    wheel_radius: float = 0.125
    half_wheelbase: float = 0.215
    half_track: float = 0.2385
    max_turn_rate: float = 2.0
    max_turn_accel: float = 4.0

    def __post_init__(self) -> None:
        for name in ("radius", "max_speed", "max_accel", "mass", "wheel_radius",
                     "half_wheelbase", "half_track", "max_turn_rate", "max_turn_accel"):
            _positive("RobotConfig", name, getattr(self, name))
        _non_negative("RobotConfig", "damping", self.damping)
        if not isinstance(self.model, str) or not self.model:
            raise ConfigError(f"RobotConfig.model must be a robot model name, got {self.model!r}")


@dataclass(frozen=True)
class SensorConfig:
    """The obstacle range sensor (Section 5.1).

    Attributes:
        range: detection range in m, measured as free distance (surface to surface).
        n_sectors: equal angular sectors, world frame, sector k covers
            [k·360/n, (k+1)·360/n) degrees counter-clockwise from +x; only the closest body
            of each sector is reported.
        range_noise: σ (m) of Gaussian noise on each present sector's free distance
            (:class:`~swarm_env.sensors.SectorRangeSensor`); 0 is off.
        sector_dropout: probability that a sector's reading is lost in a step (it reads
            empty); 0 is off.
        position_noise: σ (m) of Gaussian odometry noise on each measured coordinate, which
            the memory records and the controllers steer by (:class:`~swarm_env.sensors.
            Odometry`); 0 is off.
        cost_noise: σ (cost units, m) of Gaussian noise on each cost reading, which feeds the
            memory (:class:`~swarm_env.sensors.CostSensor`, e.g. olfaction); 0 is off.
        robot_ranges: add the observation field ``sector_robot_distance`` (the closest
            active robot per sector, beside the closest body; what the safe DVC needs to give
            static bodies their whole gap); off by default (the layout and episodes unchanged).

    Every noise kind draws from its own stream of the episode seed (:mod:`swarm_env.streams`),
    so turning one on never changes another's draws or the start positions, and at 0 it draws
    nothing: the default episodes, bit for bit.
    """

    range: float = 3.0
    n_sectors: int = 6
    # --- imperfect sensing (SPEC section 10.3): each kind its own random stream; 0 is off ---
    range_noise: float = 0.0
    sector_dropout: float = 0.0
    position_noise: float = 0.0
    cost_noise: float = 0.0
    robot_ranges: bool = False

    def __post_init__(self) -> None:
        _positive("SensorConfig", "range", self.range)
        if not isinstance(self.robot_ranges, bool):
            raise ConfigError(f"SensorConfig.robot_ranges must be True or False, "
                              f"got {self.robot_ranges!r}")
        object.__setattr__(self, "n_sectors", _integer("SensorConfig", "n_sectors",
                                                       self.n_sectors, 1))
        for name in ("range_noise", "sector_dropout", "position_noise", "cost_noise"):
            _non_negative("SensorConfig", name, getattr(self, name))
        if self.sector_dropout > 1.0:
            raise ConfigError(
                f"SensorConfig.sector_dropout must be a probability in [0, 1], "
                f"got {self.sector_dropout!r}")


@dataclass(frozen=True)
class CourseConfig:
    """The generated obstacle course: our reconstruction of the paper's Figure 4.

    Obstacles of ``obstacle_radius`` sit in vertical layers at ``layer_x``; layer i holds
    ``layer_counts[i]`` obstacles spread over the height between the walls with equal free gaps
    g = (H − 2rn)/(n + 1) to each other and to both walls, then jittered by ±``jitter_x`` in x
    and ±``jitter_y_fraction``·(g − ``min_gap``) in y, which keeps every gap ≥ ``min_gap``.
    Coordinates put the origin at the start square's centre, so x reads as metres travelled.

    Attributes:
        source: the source (global minimum of the cost) at the target square's centre, m.
        x_min, x_max: left and right walls, m.
        half_height: walls at y = ±half_height, m.
        layer_x: x of each obstacle layer (the dotted lines of the paper's Figure 5), m.
        layer_counts: obstacles per layer (denser toward the target).
        obstacle_radius: obstacle radius, m.
        jitter_x: uniform x jitter amplitude, m.
        jitter_y_fraction: y jitter amplitude as a fraction of (g − min_gap).
        min_gap: the smallest free gap the generator guarantees, m (1.2 m: the paper's
            1 m robots pass 1.2 m openings).
        start_center, start_size: the start square (robot centres are sampled inside it), m.
        start_min_separation: smallest centre-to-centre distance of the starting robots, m
            (more than a robot diameter, so no robot starts in contact).
        target_size: side of the target square around the source, m (drawn only).
        seed: the course seed: the same seed gives the same obstacle jitter.
    """

    source: tuple[float, float] = (60.0, 0.0)
    x_min: float = -6.0
    x_max: float = 66.0
    half_height: float = 11.6
    layer_x: tuple[float, ...] = (7.0, 12.5, 18.0, 23.5, 29.0, 34.5, 40.0, 45.5, 51.0)
    layer_counts: tuple[int, ...] = (5, 5, 6, 6, 7, 8, 9, 10, 10)
    obstacle_radius: float = 0.5
    jitter_x: float = 0.25
    jitter_y_fraction: float = 0.2
    min_gap: float = 1.2
    start_center: tuple[float, float] = (0.0, 0.0)
    start_size: float = 4.0
    start_min_separation: float = 2.0
    target_size: float = 4.0
    seed: int = 0

    def __post_init__(self) -> None:
        own = "CourseConfig"
        object.__setattr__(self, "seed", _integer(own, "seed", self.seed, 0))
        _pair(own, "source", self.source)
        _pair(own, "start_center", self.start_center)
        for name in ("x_min", "x_max"):
            _finite(own, name, getattr(self, name))
        for name in ("half_height", "obstacle_radius", "start_size", "target_size"):
            _positive(own, name, getattr(self, name))
        for name in ("jitter_x", "jitter_y_fraction", "min_gap", "start_min_separation"):
            _non_negative(own, name, getattr(self, name))
        if self.jitter_y_fraction > 0.5:  # Course.generate keeps every gap >= min_gap up to 1/2
            raise ConfigError(f"{own}.jitter_y_fraction must be <= 0.5 (so every free gap stays "
                              f">= min_gap), got {self.jitter_y_fraction!r}")
        if self.x_max <= self.x_min:
            raise ConfigError(f"{own}.x_max must be > x_min={self.x_min}, got {self.x_max!r}")
        for name in ("layer_x", "layer_counts"):  # sequences; a string would split into chars
            value = getattr(self, name)
            if isinstance(value, str | bytes) or np.ndim(value) != 1:
                raise ConfigError(f"{own}.{name} must be a sequence of numbers, got {value!r}")
        object.__setattr__(self, "layer_x", tuple(_finite(own, "layer_x", x)
                                                  for x in self.layer_x))
        object.__setattr__(self, "layer_counts", tuple(_integer(own, "layer_counts", n, 0)
                                                       for n in self.layer_counts))
        if len(self.layer_x) != len(self.layer_counts):
            raise ConfigError(
                f"{own}.layer_counts must have one entry per layer_x ({len(self.layer_x)}), "
                f"got {self.layer_counts!r}"
            )
        for x, count in zip(self.layer_x, self.layer_counts, strict=True):
            if not (self.x_min < x < self.x_max):
                raise ConfigError(f"{own}.layer_x must lie inside the walls, got {x!r}")
            if count > 0 and not (
                    self.x_min < x - self.jitter_x and x + self.jitter_x < self.x_max):
                raise ConfigError(
                    f"{own}.layer_x={x!r} with jitter_x={self.jitter_x!r}: the layer's "
                    f"obstacles may be placed at x in [{x - self.jitter_x:g}, "
                    f"{x + self.jitter_x:g}], not inside the walls (x_min={self.x_min!r}, "
                    f"x_max={self.x_max!r})")
        height = 2.0 * self.half_height
        for n in self.layer_counts:
            gap = (height - 2.0 * self.obstacle_radius * n) / (n + 1)
            if gap < self.min_gap:
                raise ConfigError(
                    f"{own}.layer_counts: {n} obstacles of radius {self.obstacle_radius} leave "
                    f"gaps of {gap:.3f} m < min_gap={self.min_gap} in a {height} m high course"
                )
        for name, (x, y) in (("source", self.source), ("start_center", self.start_center)):
            if not (self.x_min < x < self.x_max and abs(y) < self.half_height):
                raise ConfigError(f"{own}.{name} must lie inside the walls, got {(x, y)!r}")
        half = self.start_size / 2.0
        cx, cy = self.start_center
        if cx - half <= self.x_min or cx + half >= self.x_max or abs(cy) + half >= self.half_height:
            raise ConfigError(f"{own}.start_size={self.start_size} does not fit inside the walls")


@dataclass(frozen=True)
class EpisodeConfig:
    """Timing and dynamics of an episode.

    Attributes:
        dt: controller period Δt in s (eq. 12): one ``env.step`` is Δt of simulated time.
        max_steps: episode length in controller steps (truncation).
        physics_dt: pymunk sub-step in s (the low-level controller rate; the paper's Gazebo
            robots ran their motor controllers at 0.1 s). Δt must be a whole multiple of it.
        dynamics: ``"physics"`` — robots have inertia and a low-level velocity controller
            applies bounded forces (≤ max_accel) at every sub-step to track the command;
            ``"ideal"`` — the command is followed exactly, x[k+1] = x[k] + Δt·u[k+1]
            (the paper's MATLAB runs).
    """

    dt: float = 1.0
    max_steps: int = 750
    physics_dt: float = 0.1
    dynamics: Dynamics = "physics"

    def __post_init__(self) -> None:
        _positive("EpisodeConfig", "dt", self.dt)
        _positive("EpisodeConfig", "physics_dt", self.physics_dt)
        object.__setattr__(self, "max_steps", _integer("EpisodeConfig", "max_steps",
                                                       self.max_steps, 1))
        if self.dynamics not in DYNAMICS_MODES:
            raise ConfigError(
                f"EpisodeConfig.dynamics must be one of {DYNAMICS_MODES}, got {self.dynamics!r}"
            )
        ratio = self.dt / self.physics_dt
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise ConfigError(
                f"EpisodeConfig.physics_dt={self.physics_dt} must divide dt={self.dt} "
                "into a whole number of sub-steps"
            )
        if ratio > MAX_SUBSTEPS:  # the step's sub-step buffers and loops are this long
            raise ConfigError(
                f"EpisodeConfig.dt={self.dt} with physics_dt={self.physics_dt} makes "
                f"{round(ratio)} physics sub-steps per step, more than {MAX_SUBSTEPS}")

    @property
    def substeps(self) -> int:
        """Physics sub-steps per controller step."""
        return max(1, round(self.dt / self.physics_dt))


@dataclass(frozen=True)
class RewardConfig:
    """The per-robot reward for RL (the baselines ignore it).

    reward = progress_weight · (cost[k] − cost[k+1]) − collision_penalty · [collided this step],
    where cost is the distance to the source: progress toward the source in m, minus a
    one-off penalty when the robot is disabled.
    """

    progress_weight: float = 1.0
    collision_penalty: float = 10.0

    def __post_init__(self) -> None:
        _finite("RewardConfig", "progress_weight", self.progress_weight)
        _non_negative("RewardConfig", "collision_penalty", self.collision_penalty)


# --- swarm memory and communication (SPEC section 10.2 and 10.4) -------------------------------
MEMORY_MODES: tuple[str, ...] = ("static", "decay")


@dataclass(frozen=True)
class MemoryConfig:
    """The swarm's PSO memory (eqs. 4–5) and how the robots share it (:mod:`swarm_env.memory`).

    The defaults are the paper's: costs never age and every robot knows every personal best at
    once (unlimited range and bandwidth).

    Attributes:
        mode: ``"static"`` — a stored cost never changes (the paper's PSO, which assumes an
            immutable environment, Problem 3); ``"decay"`` — every stored cost grows by the
            factor e^(λΔt) each controller step, so a stale best is eventually replaced by a
            fresh measurement (the paper's candidate fix). Costs must be ≥ 0 (distances):
            with ``cost_noise`` (readings below 0) it is a ConfigError.
        decay: λ in 1/s (flat keyword ``memory_decay``); only with ``mode="decay"``. λ = 0
            makes ``"decay"`` the static memory exactly.
        comm_range: r_c in m: a robot's global best y_g is the best personal best among the
            robots within r_c of it (itself included, disabled robots too); ``None`` is
            unlimited (the paper). Positions are the robots' true centres.
        comm_delay: k, whole controller steps: the personal bests a robot receives from the
            others are k steps old (its own is current); 0 is instantaneous.
    """

    mode: str = "static"
    decay: float = 0.0
    comm_range: float | None = None
    comm_delay: int = 0

    def __post_init__(self) -> None:
        own = "MemoryConfig"
        if self.mode not in MEMORY_MODES:
            raise ConfigError(f"{own}.mode must be one of {MEMORY_MODES}, got {self.mode!r}")
        _non_negative(own, "decay", self.decay)
        if self.mode == "static" and float(self.decay) != 0.0:
            raise ConfigError(f"{own}.decay={self.decay!r} needs mode='decay' (memory='decay'); "
                              "the static memory never ages")
        if self.comm_range is not None:
            _non_negative(own, "comm_range", self.comm_range)
        object.__setattr__(self, "comm_delay", _integer(own, "comm_delay", self.comm_delay, 0))


# --- the source's motion (SPEC section 10.2) and arrival (10.6) -------------------------------
SOURCE_MOTIONS: tuple[str, ...] = ("static", "linear", "circle", "waypoints")


@dataclass(frozen=True)
class SourceConfig:
    """How the source (the cost field's minimum) moves in ``moving_source``, and when a swarm
    has arrived (``moving_source`` and ``goal``). The source starts at ``CourseConfig.source``.

    Attributes:
        motion: ``"static"``; ``"linear"`` — a constant drift along ``heading``, reflected at
            the walls (1 m inside them); ``"circle"`` — counter-clockwise on a circle of
            ``radius`` through the start point, centred ``radius`` to its left;
            ``"waypoints"`` — straight legs between random waypoints drawn uniformly in the
            square of half-side ``radius`` around the start point (clipped 1 m inside the
            walls), from the scenario's own random stream ``"source_waypoints"``.
        speed: the source's speed in m/s (flat keyword ``source_speed``; DVC's mean progress
            is about 0.05 m/s); 0 leaves every motion at the start point.
        heading: the drift direction of ``"linear"`` in degrees counter-clockwise from +x
            (default 90: across the swarm's path).
        radius: the circle's radius, the waypoints' half-side, m.
        arrival_radius: the swarm has arrived when its mean distance to the source is at
            most this, m (the metric "time to come within 5 m").
    """

    motion: str = "static"
    speed: float = 0.0
    heading: float = 90.0
    radius: float = 5.0
    arrival_radius: float = 5.0

    def __post_init__(self) -> None:
        own = "SourceConfig"
        if self.motion not in SOURCE_MOTIONS:
            raise ConfigError(f"{own}.motion must be one of {SOURCE_MOTIONS}, "
                              f"got {self.motion!r}")
        _non_negative(own, "speed", self.speed)
        _finite(own, "heading", self.heading)
        _positive(own, "radius", self.radius)
        _non_negative(own, "arrival_radius", self.arrival_radius)
        if self.motion == "static" and float(self.speed) != 0.0:
            raise ConfigError(f"{own}.speed={self.speed!r} needs a moving source_motion "
                              f"(one of {SOURCE_MOTIONS[1:]})")


# the RobotConfig fields only some robot models read (RobotModel.config_fields names which)
MODEL_FIELDS: tuple[str, ...] = ("mass", "damping", "wheel_radius", "half_wheelbase",
                                 "half_track", "max_turn_rate", "max_turn_accel")
# the SwarmConfig parts only some scenarios read (Scenario.config_fields names which)
SCENARIO_PARTS: tuple[str, ...] = ("source", "forest", "gap")


# --- the configs of the forest and gap_course scenarios (SPEC section 10.5) ----------------
@dataclass(frozen=True)
class ForestConfig:
    """The ``forest`` scenario: a seeded random obstacle forest (:mod:`swarm_env.scenario.forest`).

    Attributes:
        density: obstacles per m² over the forest band (from the first to the last layer x of
            the course, wall to wall); 0.064 is the default course's (66 obstacles over
            44.5 m × 23.2 m).
        min_gap: the smallest free gap between two obstacles or an obstacle and a wall, m.
    """

    density: float = 0.064
    min_gap: float = 1.2

    def __post_init__(self) -> None:
        _non_negative("ForestConfig", "density", self.density)
        _non_negative("ForestConfig", "min_gap", self.min_gap)


@dataclass(frozen=True)
class GapConfig:
    """The ``gap_course`` scenario: one wall of obstacles with openings
    (:mod:`swarm_env.scenario.gap_course`).

    Attributes:
        widths: the free widths of the openings, m, bottom to top, spread evenly over the
            height (one number: a single opening, centred on the source's line).
        wall_x: x of the wall, m (relative to the start square's centre; moves with a grown
            course like the layers do).
    """

    widths: tuple[float, ...] = (1.05, 1.1, 1.2, 1.3, 1.5, 1.75, 2.0)
    wall_x: float = 20.0

    def __post_init__(self) -> None:
        widths = self.widths
        if isinstance(widths, int | float) and not isinstance(widths, bool):
            widths = (widths,)
        if not isinstance(widths, tuple | list) or not widths:
            raise ConfigError(f"GapConfig.widths must be one or more numbers, got {widths!r}")
        for w in widths:
            _positive("GapConfig", "widths", w)
        object.__setattr__(self, "widths", tuple(float(w) for w in widths))
        _finite("GapConfig", "wall_x", self.wall_x)


def _scenario_names() -> tuple[str, ...]:
    from swarm_env.scenario import registered  # the registry imports this module

    return registered()


def _physical_models() -> tuple[str, ...]:
    """The robot models ``robot.model`` may name (the kinematic one is ``dynamics="ideal"``)."""
    from swarm_env.robots import robot_models

    return tuple(m for m in robot_models() if m != "ideal")


def square_grid_side(size: float, separation: float) -> int:
    """Points per side of the densest square grid over a square of side ``size`` whose pitch
    size/(side − 1) is at least ``separation`` (> 0): the start sampling's fallback grid."""
    per_side = math.floor(size / separation + 1e-9) + 1  # 1e-9: a pitch exactly fits
    while per_side > 1 and size / (per_side - 1) < separation:  # ... unless it overshot
        per_side -= 1
    return per_side


def square_grid_capacity(size: float, separation: float) -> int:
    """Robots a square of side ``size`` holds on a square grid of pitch ≥ ``separation``."""
    if separation <= 0:
        return 10**9
    return square_grid_side(size, separation) ** 2


_OWN_PARTS = ("memory", "source", "forest", "gap")  # SwarmConfig parts after the five above
# what a refused layer field may take instead (SwarmConfig._check_scenario_fields)
_NO_LAYER_NOTES = {
    "layer_x": "an empty layer_x (with layer_counts=()) builds no layer and is accepted",
    "layer_counts": "a layer_counts of zeros (one per layer_x) builds no layer and is accepted",
}


@dataclass(frozen=True)
class SwarmConfig:
    """Everything that defines a swarm episode.

    Attributes:
        n_robots: swarm size N (the paper: 6); any N ≥ 1 (the course grows with it).
        scenario: the task, by name (:mod:`swarm_env.scenario`); default the paper's
            ``"obstacle_course"``.
        robot, sensor, course, episode, reward: the parts above.
        memory: the swarm memory and communication (:class:`MemoryConfig`).
        source: the source's motion (:class:`SourceConfig`; only ``moving_source`` moves it).
    """

    n_robots: int = 6
    scenario: str = "obstacle_course"
    robot: RobotConfig = field(default_factory=RobotConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    course: CourseConfig = field(default_factory=CourseConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    source: SourceConfig = field(default_factory=SourceConfig)
    # the forest and gap_course scenarios' parameters (a value away from the default is
    # refused for a scenario that does not read it: Scenario.config_fields)
    forest: ForestConfig = field(default_factory=ForestConfig)
    gap: GapConfig = field(default_factory=GapConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "n_robots", _integer("SwarmConfig", "n_robots", self.n_robots,
                                                      1))
        for name, kind in (
            ("robot", RobotConfig),
            ("sensor", SensorConfig),
            ("course", CourseConfig),
            ("episode", EpisodeConfig),
            ("reward", RewardConfig),
            ("memory", MemoryConfig),
            ("source", SourceConfig),
            ("forest", ForestConfig),
            ("gap", GapConfig),
        ):
            if not isinstance(getattr(self, name), kind):
                raise ConfigError(
                    f"SwarmConfig.{name} must be a {kind.__name__}, got {getattr(self, name)!r}"
                )
        r, c = self.robot.radius, self.course
        if not c.start_min_separation > 2 * r + CONTACT_EPS:
            raise ConfigError(
                f"CourseConfig.start_min_separation={c.start_min_separation} must exceed a "
                f"robot diameter ({2 * r}) by more than the contact test's slack "
                f"({CONTACT_EPS:g} m), so that no robot starts in contact"
            )
        # No tunnelling: in one sub-step two robots close at most 2·max_speed·physics_dt, which
        # must stay below the smallest sum of radii, so every contact is seen (see world.py).
        closing = 2.0 * self.robot.max_speed * self.episode.physics_dt
        smallest = r + min(r, c.obstacle_radius)
        if closing >= smallest:
            raise ConfigError(
                f"EpisodeConfig.physics_dt={self.episode.physics_dt} is too long for "
                f"max_speed={self.robot.max_speed}: robots may close {closing:.3f} m per sub-step, "
                f"not less than the smallest contact distance {smallest:.3f} m"
            )
        # the decaying memory multiplies every stored cost by e^(λΔt) per step, and a cost
        # received k steps late by e^(λkΔt) (memory.py)
        exponent = float(self.memory.decay) * float(self.episode.dt)
        if exponent > _MAX_GROWTH_EXPONENT:
            raise ConfigError(
                f"MemoryConfig.decay={self.memory.decay!r} with EpisodeConfig.dt="
                f"{self.episode.dt!r}: the per-step growth e^(decay·dt) = e^{exponent:.4g} "
                f"overflows a float (decay·dt must be <= {_MAX_GROWTH_EXPONENT})")
        delayed = exponent * self.memory.comm_delay
        if self.memory.mode == "decay" and delayed > _MAX_GROWTH_EXPONENT:
            raise ConfigError(
                f"MemoryConfig.decay={self.memory.decay!r} with EpisodeConfig.dt="
                f"{self.episode.dt!r} and MemoryConfig.comm_delay={self.memory.comm_delay}: a "
                f"delayed cost's growth e^(decay·dt·comm_delay) = e^{delayed:.4g} overflows a "
                f"float (decay·dt·comm_delay must be <= {_MAX_GROWTH_EXPONENT})")
        if self.memory.mode == "decay" and self.memory.decay > 0 and self.sensor.cost_noise > 0:
            raise ConfigError(
                f"MemoryConfig.mode='decay' (memory_decay={self.memory.decay!r}) with "
                f"SensorConfig.cost_noise={self.sensor.cost_noise!r}: the decay ages a cost by "
                "multiplying it by e^(decay·dt), which makes a cost worse only if it is >= 0, "
                "and noisy readings fall below 0 (an aged one would grow ever more attractive); "
                "use one of the two")

        self._check_source_stride()
        if not isinstance(self.scenario, str) or not self.scenario:
            raise ConfigError(
                f"SwarmConfig.scenario must be a scenario name, got {self.scenario!r}")
        if self.scenario not in _scenario_names():
            raise ConfigError(f"SwarmConfig.scenario must be one of {_scenario_names()}, "
                              f"got {self.scenario!r}")
        self._check_scenario_fields()
        if self.robot.model not in _physical_models():
            raise ConfigError(f"RobotConfig.model must be one of {_physical_models()}, "
                              f"got {self.robot.model!r}")
        if self.episode.dynamics == "ideal" and self.robot.model != RobotConfig.model:
            raise ConfigError(
                f"RobotConfig.model={self.robot.model!r} needs dynamics='physics': "
                "dynamics='ideal' is the kinematic model"
            )
        self._check_robot_model()

    def _check_source_stride(self) -> None:
        """A moving source may travel at most :data:`_MAX_SOURCE_STRIDE` strides per step: the
        walls' width for ``"linear"``, its radius for ``"circle"`` and ``"waypoints"`` (a leg
        is about a radius long). Beyond that the field is noise at the step rate, and a
        waypoint source whose legs are ~0 long never reaches the step's time (a hang), a
        circle's angle or a drift's travel overflow."""
        src = self.source
        if src.motion == "static" or float(src.speed) == 0.0:
            return
        travel = float(src.speed) * float(self.episode.dt)
        if src.motion == "linear":
            stride = float(self.course.x_max) - float(self.course.x_min)
            what, fix = f"the walls' width ({stride:g} m)", "lower the speed"
        else:
            stride = float(src.radius)
            what = f"SourceConfig.radius={src.radius!r} m"
            fix = "lower the speed or raise the radius"
            sx, sy = self.course.source
            floor = 1e-9 * (1.0 + abs(float(sx)) + abs(float(sy)))
            if not stride > floor:  # waypoints that round to the start point: legs of 0 m
                raise ConfigError(
                    f"SourceConfig.radius={src.radius!r} m must exceed {floor:.3g} m (1e-9 of "
                    f"the source's coordinates {self.course.source}) for a {src.motion!r} "
                    "source: below it the waypoints and the circle round to the start point")
        if not travel <= _MAX_SOURCE_STRIDE * stride:
            raise ConfigError(
                f"SourceConfig.speed={src.speed!r} with EpisodeConfig.dt={self.episode.dt!r}: "
                f"a {src.motion!r} source would travel {travel:.3g} m per step, more than "
                f"{_MAX_SOURCE_STRIDE} times {what}; {fix}")

    def _check_robot_model(self) -> None:
        """The robot model's fields: one of :data:`MODEL_FIELDS` set away from its default for
        a model that does not read it (``RobotModel.config_fields``) is refused, and the
        mecanum's resistance may not reverse a velocity within one sub-step
        (damping·physics_dt < 1)."""
        from swarm_env.robots import _REGISTRY, MecanumModel  # the registry imports this module

        self._refuse_unread("robot", MODEL_FIELDS, _REGISTRY, self.robot_model, "robot model",
                            "models", lambda cls, name: name in cls.config_fields)
        robot, h = self.robot, self.episode.physics_dt
        if issubclass(_REGISTRY[self.robot_model], MecanumModel) and robot.damping * h >= 1.0:
            raise ConfigError(f"RobotConfig.damping={robot.damping} times physics_dt={h} must "
                              "be < 1 (the resistance may not reverse v)")
        if self.robot_model == "diff_drive" and not robot.max_turn_accel * h * h >= 1e-12:
            # the turn law counts its braking decrements, ~√(π/(α_max·h²)) of them: an int
            raise ConfigError(
                f"RobotConfig.max_turn_accel={robot.max_turn_accel!r} rad/s² with physics_dt="
                f"{h!r} s: max_turn_accel·physics_dt² must be >= 1e-12 (the diff-drive turn "
                "law brakes in steps of it; millions of them at most)")

    def _check_scenario_fields(self) -> None:
        """ConfigError for a field of :data:`SCENARIO_PARTS` set away from its default that
        the scenario does not read (``Scenario.config_fields``), or a CourseConfig field set
        away from its default that it does not read (``Scenario.course_config_fields``, e.g.
        the jitter on the forest, the course seed on the gap course): it would be ignored.

        The values that build no layer pass a scenario that does not read them (the reason
        of :meth:`check_given_course`'s exception): a ``layer_counts`` of zeros, and an empty
        ``layer_x`` (with ``layer_counts=()``). CourseConfig checks the layers against the
        walls (one count per ``layer_x``, every layer inside the walls, its gaps at least
        ``min_gap`` in the height), so another ``layer_x``, walls or height for the forest or
        the gap course need them."""
        from swarm_env.scenario import _REGISTRY  # the registry imports this module

        for part in SCENARIO_PARTS:
            self._refuse_unread(
                part, [f.name for f in fields(getattr(self, part))], _REGISTRY, self.scenario,
                "scenario", "scenarios",
                lambda cls, name, part=part: bool({f"{part}.*", f"{part}.{name}"}
                                                  & cls.config_fields))

        def reads_course(cls: Any, name: str) -> bool:
            if self._zero_layer_counts(name):
                return True
            if name == "layer_x" and not self.course.layer_x:
                return True
            return bool({"course.*", f"course.{name}"} & cls.course_config_fields)

        self._refuse_unread(
            "course", [f.name for f in fields(CourseConfig)], _REGISTRY, self.scenario,
            "scenario", "scenarios", reads_course, notes=_NO_LAYER_NOTES)

    def _zero_layer_counts(self, name: str) -> bool:
        """Whether ``name`` is ``layer_counts`` and it is all zeros: no generated obstacle,
        what a course of its own (a scenario's or a given one) means, while CourseConfig needs
        one count per ``layer_x``; both unread-field checks accept it."""
        return name == "layer_counts" and not any(self.course.layer_counts)

    def check_given_course(self, geometry: bool) -> None:
        """ConfigError for a field set away from its default that only shapes the course the
        scenario would build (``Scenario.course_fields``), when a course is given instead
        (``parallel_env(course=...)``): it would be ignored. ``geometry``: the given course
        brings its own walls, squares, source and layers (a Course or a course file), so
        every CourseConfig field but ``start_min_separation`` (the start sampling's) is unread
        too; a list of circles takes those from CourseConfig. A ``layer_counts`` of zeros is
        no generated obstacle, what a given course means (CourseConfig needs one count per
        ``layer_x``)."""
        from swarm_env.scenario import _REGISTRY  # the registry imports this module

        def reads(cls: Any, part: str, name: str) -> bool:
            if part == "course" and self._zero_layer_counts(name):
                return True
            if geometry and part == "course" and name != "start_min_separation":
                return False
            return not {f"{part}.*", f"{part}.{name}"} & cls.course_fields

        for part in ("course", *SCENARIO_PARTS):
            self._refuse_unread(
                part, [f.name for f in fields(getattr(self, part))], _REGISTRY, self.scenario,
                "scenario", "scenarios", lambda cls, name, part=part: reads(cls, part, name),
                when=f"when course= is given: the given course replaces the one scenario "
                     f"{self.scenario!r} would build from it; drop it, or drop course=")

    def _refuse_unread(self, part: str, names: Sequence[str], registry: dict[str, Any],
                       selected: str, kind: str, kinds: str,
                       reads: Callable[[Any, str], bool], when: str | None = None,
                       notes: Mapping[str, str] | None = None) -> None:
        """ConfigError for the first field ``names`` of the part ``part`` set away from its
        default that the ``selected`` class of ``registry`` does not read (``reads``): it would
        be ignored. The message names the field, its flat keyword if it has one, and the
        registered ``kinds`` that read it, or says ``when`` it is unread if given; then the
        field's entry of ``notes`` if it has one (what value it would take)."""
        given = getattr(self, part)
        default = type(given)()
        for name in names:
            value = getattr(given, name)
            if value == getattr(default, name) or reads(registry[selected], name):
                continue
            keyword = next((k for k, v in self.FLAT_FIELDS.items()
                            if (v if isinstance(v, tuple) else (v, k)) == (part, name)), None)
            field_text = f"{type(given).__name__}.{name}={value!r}" + (
                f" ({keyword})" if keyword else "")
            note = f"; {notes[name]}" if notes and name in notes else ""
            if when is not None:
                raise ConfigError(f"{field_text} is not read {when}{note}")
            readers = [n for n, cls in registry.items() if reads(cls, name)]
            raise ConfigError(
                f"{field_text} is not read by {kind} {selected!r}, "
                f"which would ignore it; {kinds} that read it: {readers}{note}")

    @property
    def robot_model(self) -> str:
        """The robot model this config runs: ``"ideal"`` or ``robot.model``."""
        return "ideal" if self.episode.dynamics == "ideal" else self.robot.model

    # --- flat keywords -----------------------------------------------------------------
    FLAT_FIELDS = {
        "n_robots": None,
        "scenario": None,
        "dt": "episode",
        "max_steps": "episode",
        "physics_dt": "episode",
        "dynamics": "episode",
        "robot_model": ("robot", "model"),
        "radius": "robot",
        "max_speed": "robot",
        "max_accel": "robot",
        "sensor_range": ("sensor", "range"),
        "n_sectors": "sensor",
        "course_seed": ("course", "seed"),
        "progress_weight": "reward",
        "collision_penalty": "reward",
        # swarm memory and communication (MemoryConfig)
        "memory": ("memory", "mode"),
        "memory_decay": ("memory", "decay"),
        "comm_range": ("memory", "comm_range"),
        "comm_delay": ("memory", "comm_delay"),
        # the source's motion (SourceConfig)
        "source_motion": ("source", "motion"),
        "source_speed": ("source", "speed"),
        "source_heading": ("source", "heading"),
        "source_radius": ("source", "radius"),
        "arrival_radius": ("source", "arrival_radius"),
        # imperfect sensing
        "range_noise": "sensor",
        "sector_dropout": "sensor",
        "position_noise": "sensor",
        "cost_noise": "sensor",
        "robot_ranges": "sensor",
        # the forest and gap_course scenarios
        "forest_density": ("forest", "density"),
        "forest_min_gap": ("forest", "min_gap"),
        "gap_widths": ("gap", "widths"),
        "gap_wall_x": ("gap", "wall_x"),
    }
    # flat keywords that take one of a few names: name -> a function listing them
    FLAT_CHOICES = {
        "dynamics": lambda: DYNAMICS_MODES,
        "scenario": lambda: _scenario_names(),
        "robot_model": lambda: _physical_models(),
        "memory": lambda: MEMORY_MODES,
        "source_motion": lambda: SOURCE_MOTIONS,
    }

    def with_overrides(self, **overrides: Any) -> SwarmConfig:
        """A copy with flat keywords (``dt=0.5``, ``n_robots=10``, ...) applied.

        The keywords are those of :data:`SwarmConfig.FLAT_FIELDS` plus every
        :class:`CourseConfig` field; an unknown keyword raises :class:`ConfigError`.
        """
        parts: dict[str, dict[str, Any]] = {}
        top: dict[str, Any] = {}
        course_fields = {f.name for f in fields(CourseConfig)}
        given: dict[tuple[str, str], str] = {}  # (part, field) -> the keyword that set it
        for key, value in overrides.items():
            target = self.FLAT_FIELDS.get(key, "course" if key in course_fields else "?")
            if target is None:
                top[key] = value
                continue
            if target == "?":
                known = sorted(set(self.FLAT_FIELDS) | course_fields)
                raise ConfigError(f"unknown config keyword {key!r}; known: {', '.join(known)}")
            part, name = target if isinstance(target, tuple) else (target, key)
            if (part, name) in given:  # two spellings of one field (course_seed and seed)
                other = given[part, name]
                raise ConfigError(f"{other}={overrides[other]!r} and {key}={value!r} both set "
                                  f"{part}.{name}: give one")
            given[part, name] = key
            parts.setdefault(part, {})[name] = value
        for part, changes in parts.items():
            if part == "course":
                changes = {
                    k: tuple(v) if isinstance(v, list) else v for k, v in changes.items()
                }
            top[part] = replace(getattr(self, part), **changes)
        return replace(self, **top)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready nested dict of every field."""
        out: dict[str, Any] = {"n_robots": self.n_robots, "scenario": self.scenario}
        for name in ("robot", "sensor", "course", "episode", "reward", *_OWN_PARTS):
            part = getattr(self, name)
            out[name] = {
                f.name: list(v) if isinstance(v := getattr(part, f.name), tuple) else v
                for f in fields(part)
            }
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SwarmConfig:
        """Inverse of :meth:`to_dict`."""
        kinds = {
            "robot": RobotConfig,
            "sensor": SensorConfig,
            "course": CourseConfig,
            "episode": EpisodeConfig,
            "reward": RewardConfig,
            "memory": MemoryConfig,
            "source": SourceConfig,
            "forest": ForestConfig,
            "gap": GapConfig,
        }
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            if key in kinds:
                value = {k: tuple(v) if isinstance(v, list) else v for k, v in value.items()}
                kwargs[key] = kinds[key](**value)
            else:
                kwargs[key] = value
        return cls(**kwargs)

    @classmethod
    def current_dict(cls, data: dict[str, Any]) -> dict[str, Any]:
        """A stored :meth:`to_dict` record as today's :meth:`to_dict` gives it: a field added
        since it was saved reads as its default, so a resume check compares like with like."""
        return cls.from_dict(data).to_dict()
