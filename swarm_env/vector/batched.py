"""``BatchedSwarmEnv``: B swarms of the same env stepped together on (B, N, ·) arrays.

Env b reset with seed s + b runs exactly the single env's episode for seed s
(``swarm_env.parallel_env(**env_kwargs)``): the same positions, collisions, observations,
rewards and metrics, bit for bit, in both modes. The speed comes from doing each step for all
B·N robots in a few compiled passes (:mod:`swarm_env.vector.kernels`) instead of B Python
objects and their dicts; pymunk is not used: for the kinematic models the single env's
positions are the robot model's path re-anchored every step and its contacts are decided by
the exact contact pass, so pymunk only ever chooses which pairs that pass looks at, and here
a broad phase of our own hands it a superset.

============================  ==================================================================
``reset(seed, options)``      ``seed``: an int s (env b gets s + b), a sequence of B ints, or
                              None: each env's next seed of its sequence (below; a fresh
                              base from the OS at the first reset). ``options``: ``positions``
                              (B, N, 2) start positions; ``reset_mask`` (B,) bool: reset only
                              those envs. Returns observations (B, N, obs_dim) float32, infos
``step(actions)``             ``actions`` (B, N, 2) world-frame velocity commands (m/s),
                              saturated as the single env does. Rows of robots that are not
                              live are ignored (any value); a live robot's row must be finite.
                              Returns observations (B, N, obs_dim), rewards (B, N),
                              terminations (B, N), truncations (B, N), infos. The rows of
                              robots disabled before the step are zeros (they are not
                              scanned: what SuperSuit's black death shows too); every row the
                              single env returns is its observation, bit for bit
infos                         ``live`` (B, N): robots that act in the next step (the single
                              env's ``agents``); ``acted`` (B, N): robots that acted in this
                              step (rewards, terminations, truncations are theirs; 0/False
                              elsewhere); ``collided`` (B, N); ``cost`` (B, N): the true
                              cost; ``swarm``: the swarm metrics (eq. 42; with
                              ``moving_source`` and ``goal`` the source metrics too,
                              ``arrival_time`` NaN for None), each a (B,) array; ``step`` (B,);
                              ``seed`` (B,): each env's episode seed; ``reset`` (B,): envs
                              that started a new episode in this call; ``episode_over`` (B,):
                              envs whose episode ended in this call
============================  ==================================================================

**Automatic reset** (``autoreset_mode``, Gymnasium's :class:`~gymnasium.vector.AutoresetMode`
names). After ``reset(seed=s)`` the k-th automatic reset of env b (k = 1, 2, …) uses seed
s + b + k·B, so the envs run the seeds s, s + 1, … without overlap, deterministically. An
unseeded ``reset()`` continues the same way (each reset env's next k), as an unseeded reset
continues a Gymnasium env's generator: the run stays a function of the first seed.

* ``"next_step"`` (default, Gymnasium's default): the step that ends an env's episode returns
  its last observation (``episode_over[b]``); the next ``step`` ignores env b's actions and
  returns the first observation of its next episode with rewards 0, terminations and
  truncations False, ``reset[b]`` True and ``acted[b]`` all False.
* ``"same_step"`` (SB3's convention): the step that ends an episode returns the next episode's
  first observation at once; the last one is kept in ``infos["final_obs"]`` (B, N, obs_dim),
  its metrics in ``infos["final_swarm"]``, with ``infos["_final"]`` (B,) marking the envs.
* ``"disabled"``: a finished env stays finished (its actions ignored, rewards 0, nothing live)
  until ``reset``; what an evaluation of a fixed list of seeds needs.

**Fast path and fallback.** The compiled step covers the kinematic models (``dynamics`` ideal
and physics: ``robot_model`` ``ideal`` and ``holonomic``) with every scenario option the
single env has for them:

* every scenario: ``obstacle_course``, ``forest``, ``gap_course`` (any course, any N up to
  512), ``moving_source`` (any ``source_motion``: a linear or circular path is tabulated once
  for all envs, random waypoints are drawn per env from its episode's stream) with its source
  metrics (``source_x``, ``source_y``, ``source_distance``, ``n_within``, ``arrival_time``:
  NaN for None), and ``goal`` (y_g pinned to the goal);
* the memory: static or decaying, unlimited or limited ``comm_range``, any ``comm_delay``;
* the sector sensor of any range and sector count (the config's or one given
  ``SectorRangeSensor``), with ``robot_ranges``;
* the sensing noise ``position_noise``, ``cost_noise``, ``range_noise``, ``sector_dropout``:
  env b draws from the single env's own streams for its episode seed (one generator per env
  and kind, :func:`swarm_env.streams.kind_generator`), the same shapes every step; only the
  draws are per env in Python, the arithmetic is batched.

The rest runs as B single envs in a loop — the same episodes, without the speed — and the env
says so: a :class:`BatchedFallbackWarning` at construction and ``env.fallback_reason``: the
force models (``mecanum``, ``diff_drive``), sensors other than one ``SectorRangeSensor``, a
scenario or memory class of one's own, rendering, more than 512 robots with numba.
``loop=True`` runs the loop on request (no warning: the reference a benchmark compares with).
Without numba (``SWARM_ENV_NO_NUMBA=1``) the fast path runs on NumPy with the same numbers.

Bad input raises naming the env and the robot: a wrong action shape, a non-finite action of a
live robot (``actions[b, i]``), start positions outside the walls or overlapping a body.
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from swarm_env import _jit, contacts, streams
from swarm_env.env import REAL_KINDS, SwarmEnv, real_array
from swarm_env.memory import SwarmMemory, age_costs, heard_best
from swarm_env.metrics import source_distance_stats
from swarm_env.robots import HolonomicModel, IdealModel, saturate
from swarm_env.scenario import (
    Forest,
    GapCourse,
    GoalReaching,
    MovingSource,
    ObstacleCourse,
    Scenario,
)
from swarm_env.sensors import CostSensor, Odometry, SectorRangeSensor
from swarm_env.sensors.cost import COST_NOISE
from swarm_env.sensors.odometry import POSITION_NOISE
from swarm_env.sensors.sectors import (
    _DENSE_ROBOTS,
    _EDGE_EPS,
    _KERNEL_ROBOTS,
    DROPOUT,
    RANGE_NOISE,
    corrupt_readings,
)
from swarm_env.vector import kernels

__all__ = ["AUTORESET_MODES", "BatchedFallbackWarning", "BatchedSwarmEnv", "acting_actions",
           "fallback_reason"]

AUTORESET_MODES: tuple[str, ...] = ("next_step", "same_step", "disabled")
_FAST_SCENARIOS = (ObstacleCourse, Forest, GapCourse, MovingSource, GoalReaching)
_SHARED_MOTIONS = ("linear", "circle")  # the source's path depends on the time only
_KNOWN_MOTIONS = ("static", *_SHARED_MOTIONS, "waypoints")  # waypoints: a path per env
_FAST_MODELS = (IdealModel, HolonomicModel)
_MAX_SEED = 2**62  # episode seeds are int64 and grow by num_envs per episode
SWARM_KEYS: tuple[str, ...] = ("fitness", "n_collided", "n_operational", "collided_fraction",
                               "layers_passed")


class BatchedFallbackWarning(UserWarning):
    """A :class:`BatchedSwarmEnv` runs its envs one by one (exact, not fast), and why."""


def fallback_reason(env: SwarmEnv) -> str | None:
    """Why the compiled batched step cannot run ``env``'s configuration, or None if it can."""
    if type(env.model) not in _FAST_MODELS:
        return f"robot_model={env.model.name!r} (the fast path has 'ideal' and 'holonomic')"
    if type(env.scenario) not in _FAST_SCENARIOS:
        return (f"scenario={env.scenario.name!r} (the fast path has "
                f"{[c.name for c in _FAST_SCENARIOS]})")
    if type(env.scenario).done is not Scenario.done:  # the fast path ends at max_steps
        return f"scenario={env.scenario.name!r} ends its episodes by a done() of its own"
    if isinstance(env.scenario, MovingSource) and env.scenario.motion not in _KNOWN_MOTIONS:
        return f"source_motion={env.scenario.motion!r} (the fast path has {_KNOWN_MOTIONS})"
    if (type(env.memory) is not SwarmMemory or type(env.odometry) is not Odometry
            or type(env.cost_sensor) is not CostSensor):
        return "a memory, odometry or cost sensor other than the env's own classes"
    if len(env.sensors) != 1 or type(env.sensors[0]) is not SectorRangeSensor:
        return "sensors other than one SectorRangeSensor"
    if env.render_mode is not None:
        return "render_mode"
    if _jit.AVAILABLE and env.n_robots > _KERNEL_ROBOTS:
        return f"n_robots > {_KERNEL_ROBOTS} (the compiled sector scan's limit)"
    return None


def _autoreset_name(mode: Any) -> str:
    name = getattr(mode, "value", mode)
    if name not in AUTORESET_MODES:
        raise ValueError(f"autoreset_mode must be one of {AUTORESET_MODES} (or a gymnasium "
                         f"AutoresetMode), got {mode!r}")
    return str(name)


def acting_actions(actions: Any, acting: np.ndarray) -> np.ndarray:
    """``actions`` as a (B, N, 2) float64 array with the rows of robots that do not act
    (``acting`` False) set to 0; ValueError naming the shape, or the env and robot of the
    first acting row that is not finite. One check for the batched env and its wrappers."""
    b, n = acting.shape
    try:
        given = np.asarray(actions)
    except (TypeError, ValueError):
        given = None
    if given is None or given.dtype.kind not in REAL_KINDS:  # the env's: not str, complex
        raise ValueError(f"actions must be a numeric ({b}, {n}, 2) array, got "
                         f"{type(actions).__name__}"
                         + (f" of {given.dtype}" if given is not None else ""))
    a = given.astype(np.float64, copy=False)
    if a.shape != (b, n, 2):
        raise ValueError(f"actions must have shape ({b}, {n}, 2) (num_envs, n_robots, 2), "
                         f"got {a.shape}")
    bad = acting & ~np.isfinite(a).all(axis=2)
    if bad.any():
        e, i = (int(v) for v in np.argwhere(bad)[0])
        raise ValueError(f"actions[{e}, {i}] (env {e}, robot_{i}) must be finite, got "
                         f"{a[e, i].tolist()}")
    return np.where(acting[..., None], a, 0.0)


class BatchedSwarmEnv:
    """``num_envs`` copies of ``swarm_env.parallel_env(**env_kwargs)`` on (B, N, ·) arrays
    (see the module docstring for the API, the automatic reset and the fallback).

    Args:
        num_envs: B ≥ 1.
        autoreset_mode: ``"next_step"`` (default), ``"same_step"`` or ``"disabled"``.
        loop: run the loop of single envs even where the compiled step could run (the
            reference a benchmark or a test compares the compiled step with).
        **env_kwargs: the single env's keywords (``config``, ``course``, ``sensors`` and every
            flat config keyword).

    Attributes:
        num_envs, n_robots, obs_dim, obs_layout, config, course, dt, max_steps: as named.
        single_observation_space, single_action_space: one robot's spaces.
        observation_space, action_space: (B, N, ·) boxes.
        fast: whether the compiled batched step runs (else B single envs in a loop).
        fallback_reason: why not, or None.
    """

    metadata = {"name": "swarm_v0_batched", "autoreset_modes": AUTORESET_MODES}

    def __init__(self, num_envs: int, *, autoreset_mode: Any = "next_step",
                 loop: bool = False, **env_kwargs: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) \
                or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.num_envs = int(num_envs)
        self.autoreset_mode = _autoreset_name(autoreset_mode)
        self._env_kwargs = dict(env_kwargs)
        template = SwarmEnv(**env_kwargs)
        self.template = template
        self.config = template.config
        self.course = template.course
        self.n_robots = template.n_robots
        self.obs_layout = template.obs_layout
        self.obs_dim = template.obs_dim
        self.dt = template.dt
        self.max_steps = template.max_steps
        self.possible_agents = list(template.possible_agents)
        self.single_observation_space = template.observation_space(self.possible_agents[0])
        self.single_action_space = template.action_space(self.possible_agents[0])
        b, n = self.num_envs, self.n_robots
        speed = self.single_action_space.high[0]
        self.observation_space = spaces.Box(-np.inf, np.inf, (b, n, self.obs_dim), np.float32)
        self.action_space = spaces.Box(-speed, speed, (b, n, 2), np.float32)
        if not isinstance(loop, bool):
            raise ValueError(f"loop must be True or False, got {loop!r}")
        self.fallback_reason = fallback_reason(template)
        self.fast = self.fallback_reason is None and not loop
        if self.fast:
            self._backend: _FastBackend | _LoopBackend = _FastBackend(template, b)
        else:
            if self.fallback_reason is not None:
                warnings.warn(f"BatchedSwarmEnv: {self.fallback_reason} is not on the "
                              f"compiled batched step; stepping {b} single envs in a loop "
                              "(the same episodes, not faster)", BatchedFallbackWarning,
                              stacklevel=2)
            self._backend = _LoopBackend(template, b, env_kwargs)
        self.live = np.zeros((b, n), dtype=bool)
        self.episode_seeds = np.zeros(b, dtype=np.int64)
        self._base_seeds = np.zeros(b, dtype=np.int64)
        self._episodes = np.zeros(b, dtype=np.int64)  # automatic resets since reset()
        self._needs_reset = np.zeros(b, dtype=bool)
        self._over = np.ones(b, dtype=bool)  # finished (disabled mode) or never reset
        self._started = False

    # --- state ------------------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        """(B, N, 2) robot centres (a view; do not write)."""
        return self._backend.positions

    @property
    def active(self) -> np.ndarray:
        """(B, N) False once a robot has collided (a view)."""
        return self._backend.active

    @property
    def observations(self) -> np.ndarray:
        """(B, N, obs_dim) the current observations (a view): the robots that acted in the
        last step (or all, after a reset); zeros for robots disabled before it."""
        return self._backend.obs

    def swarm_metrics(self) -> dict[str, np.ndarray]:
        """The swarm metrics now, each a fresh (B,) array (the single env's
        ``swarm_metrics().to_dict()`` per env)."""
        return self._backend.metrics()

    # --- episode ----------------------------------------------------------------------------
    def reset(self, seed: int | Sequence[int] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode in every env (or in ``options["reset_mask"]``'s); see the module
        docstring for ``seed`` and ``options``."""
        b = self.num_envs
        options = dict(options or {})
        unknown = set(options) - {"positions", "reset_mask"}
        if unknown:
            raise ValueError(f"reset options must be 'positions' and/or 'reset_mask', got "
                             f"unknown {sorted(unknown)}")
        mask = np.ones(b, dtype=bool)
        if "reset_mask" in options:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (b,) or mask.dtype != bool:
                raise ValueError(f"options['reset_mask'] must be a ({b},) bool array, got "
                                 f"{mask.dtype} {mask.shape}")
        if not self._started and not mask.all():
            raise ValueError("the first reset must reset every env (no reset_mask)")
        if seed is None and self._started:  # continue each env's sequence (module docstring)
            self._episodes[mask] += 1
        else:
            self._base_seeds[mask] = self._seeds(seed)[mask]
            self._episodes[mask] = 0
        positions = None
        if "positions" in options:
            positions = real_array(options["positions"])  # the single env's check
            if positions is None:
                raise ValueError(f"options['positions'] must be a ({b}, {self.n_robots}, 2) "
                                 f"array of real numbers, got {options['positions']!r}")
            if positions.shape != (b, self.n_robots, 2):
                raise ValueError(f"options['positions'] must have shape "
                                 f"({b}, {self.n_robots}, 2), got {positions.shape}")
        self._reset_envs(mask, positions)
        self._started = True
        return self._backend.obs.copy(), self._infos(mask, np.zeros((b, self.n_robots), bool),
                                                     np.zeros(b, dtype=bool))

    def _seeds(self, seed: int | Sequence[int] | None) -> np.ndarray:
        b = self.num_envs
        if seed is None:
            base = int(np.random.SeedSequence().generate_state(1, np.uint64)[0] >> np.uint64(2))
            return base + np.arange(b, dtype=np.int64)
        if isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            streams.root(int(seed))  # the single env's check: a non-negative integer
            if int(seed) + b > _MAX_SEED:
                raise ValueError(f"seed must be below 2**62 - num_envs in the batched env (its "
                                 f"episode seeds are int64), got {seed!r}")
            return int(seed) + np.arange(b, dtype=np.int64)
        if isinstance(seed, str | bytes) or not isinstance(seed, Sequence | np.ndarray):
            raise ValueError(f"seed must be an int, None or {b} ints (one per env), got "
                             f"{seed!r}")
        seeds = list(seed)
        if len(seeds) != b:
            raise ValueError(f"seed must be an int, None or {b} ints (one per env), got "
                             f"{len(seeds)} values")
        for i, s in enumerate(seeds):
            try:
                streams.root(s)
                if int(s) >= _MAX_SEED:
                    raise ValueError
            except (TypeError, ValueError):
                raise ValueError(f"seed[{i}] (env {i}) must be an integer in [0, 2**62), "
                                 f"got {s!r}") from None
        return np.array(seeds, dtype=np.int64)

    def _reset_envs(self, mask: np.ndarray, positions: np.ndarray | None) -> None:
        self.episode_seeds[mask] = (self._base_seeds[mask]
                                    + self._episodes[mask] * self.num_envs)
        self._backend.reset(mask, self.episode_seeds, positions)
        self.live[mask] = True
        self._needs_reset[mask] = False
        self._over[mask] = False

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        """Advance every running env by one controller step (module docstring)."""
        if not self._started:
            raise RuntimeError("step() called before reset()")
        b = self.num_envs
        resetting = self._needs_reset.copy()
        stepping = ~self._over & ~resetting
        acted = self.live & stepping[:, None]
        backend = self._backend
        reward, collided = backend.step(acting_actions(actions, acted), stepping, acted)
        truncated = stepping & backend.done()  # each env's scenario.done, as the single env
        terminations = acted & ~backend.active
        truncations = acted & backend.active & truncated[:, None]
        rewards = np.where(acted, reward, 0.0)
        self.live &= backend.active
        self.live[truncated] = False
        ended = stepping & ~self.live.any(axis=1)
        infos_extra: dict[str, Any] = {}
        if resetting.any():  # next_step: the envs that ended last step start again now
            self._episodes[resetting] += 1
            self._reset_envs(resetting, None)
        if ended.any():
            if self.autoreset_mode == "next_step":
                self._needs_reset |= ended
            elif self.autoreset_mode == "disabled":
                self._over |= ended
            else:  # same_step
                infos_extra["final_obs"] = backend.obs.copy()
                infos_extra["final_swarm"] = backend.metrics()
                infos_extra["_final"] = ended.copy()
                self._episodes[ended] += 1
                self._reset_envs(ended, None)
        infos = self._infos(resetting | (ended if self.autoreset_mode == "same_step"
                                         else np.zeros(b, bool)), acted, ended)
        infos["collided"] = terminations
        infos.update(infos_extra)
        return backend.obs.copy(), rewards, terminations, truncations, infos

    def _infos(self, reset: np.ndarray, acted: np.ndarray, ended: np.ndarray) -> dict[str, Any]:
        backend = self._backend
        return {
            "live": self.live.copy(),
            "acted": acted,
            "collided": np.zeros_like(acted),
            "cost": backend.cost.copy(),
            "swarm": backend.metrics(),
            "step": backend.step_count.copy(),
            "seed": self.episode_seeds.copy(),
            "reset": reset.copy(),
            "episode_over": ended.copy(),
        }

    def close(self) -> None:
        """Release the envs (the fallback's single envs)."""
        self._backend.close()

    def __repr__(self) -> str:
        path = "fast" if self.fast else f"fallback: {self.fallback_reason}"
        return (f"BatchedSwarmEnv(num_envs={self.num_envs}, n_robots={self.n_robots}, "
                f"autoreset_mode={self.autoreset_mode!r}, {path})")


class _FastBackend:
    """The compiled (or NumPy) batched step on the envs' state arrays."""

    def __init__(self, env: SwarmEnv, num_envs: int) -> None:
        b, n = num_envs, env.n_robots
        cfg, model = env.config, env.model
        self.env, self.num_envs, self.n = env, b, n
        self.ideal = isinstance(model, IdealModel)
        self.substeps = 1 if self.ideal else model.substeps
        self.max_dv = 0.0 if self.ideal else float(model.max_dv)
        self.h = float(model.h)
        self.max_speed = float(model.max_speed)
        self.dt = float(env.dt)
        self.radius = float(cfg.robot.radius)
        self.obstacles = np.ascontiguousarray(self.env.course.obstacles, dtype=np.float64)
        self.walls = np.ascontiguousarray(self.env.course.walls, dtype=np.float64)
        self.layer_x = np.asarray(self.env.course.layer_x, dtype=np.float64)
        self.progress_weight = float(cfg.reward.progress_weight)
        self.collision_penalty = float(cfg.reward.collision_penalty)
        self._init_source(env, b)
        self._init_memory(env, b, n)
        sensor = env.sensors[0]
        self.scanner = sensor.scanner
        self.s = s = sensor.n_sectors
        self.sensor_range = float(sensor.range)
        self.positions = np.zeros((b, n, 2))
        self.velocities = np.zeros((b, n, 2))
        self.active = np.zeros((b, n), dtype=bool)
        self.sensing = np.zeros((b, n), dtype=bool)  # rows scanned (and observed) last
        self._unsensed = np.zeros((b, n), dtype=bool)
        self.last_command = np.zeros((b, n, 2))
        self.cost = np.zeros((b, n))
        self.previous_cost = np.zeros((b, n))
        self.reward = np.zeros((b, n))
        self.collided = np.zeros((b, n), dtype=bool)
        self.distance = np.zeros((b, n, s))
        self.direction = np.zeros((b, n, s, 2))
        self.present = np.zeros((b, n, s), dtype=bool)
        self.body = np.zeros((b, n, s), dtype=np.intp)
        self.robot_ranges = bool(sensor.robot_ranges)
        self.robot_distance = np.zeros((b, n, s))
        self.step_count = np.zeros(b, dtype=np.int64)
        self.fitness = np.zeros(b)
        self.n_active = np.zeros(b, dtype=np.int64)
        self.obs = np.zeros((b, n, env.obs_dim), dtype=np.float32)
        self._no = np.zeros(b, dtype=bool)
        self._init_noise(env, b, n, s)
        flat = b * n
        blocks = {
            "position": self.odometry.reshape(flat, 2),
            "velocity": self.velocities.reshape(flat, 2),
            "last_command": self.last_command.reshape(flat, 2),
            "cost": self.measured_cost.reshape(flat, 1),
            "personal_best": self.personal_best.reshape(flat, 2),
            "personal_best_cost": self.personal_best_cost.reshape(flat, 1),
            "global_best": self.received.reshape(flat, 2),
            "global_best_cost": self.received_cost.reshape(flat, 1),
            "sector_distance": self.distance.reshape(flat, s),
            "sector_direction": self.direction.reshape(flat, 2 * s),
        }
        self._present_f64 = np.zeros((flat, s))
        blocks["sector_present"] = self._present_f64
        if self.robot_ranges:
            blocks["sector_robot_distance"] = self.robot_distance.reshape(flat, s)
        names = [f.name for f in env.obs_layout.fields]
        if sorted(names) != sorted(blocks):  # pragma: no cover - fallback_reason excludes it
            raise RuntimeError(f"unexpected observation fields {names}")
        self._blocks = [blocks[name] for name in names]
        sc = self.scanner
        self._scan_args = (sc._cand_table, sc._obstacles_padded, sc._wall_a, sc._wall_d,
                           sc._wall_len2, sc._origin, float(sc._cell), int(sc._cell_max[0]),
                           int(sc._cell_max[1]), int(sc._ny), len(sc.obstacles), sc.radius,
                           sc.range, s, _EDGE_EPS, sc._robot_cell if n > _DENSE_ROBOTS else 0.0)
        # the measure pass's arguments after (stepping, first): fixed arrays and flags
        self._measure_args = (
            self.step_count, self.dt, self.positions, self.active, self.collided,
            self.sources, self.position_sigma > 0.0, self.position_noise, self.odometry,
            self.cost_sigma > 0.0, self.cost_noise, self.measured_cost, self.decay,
            self.growth, self.personal_best, self.personal_best_cost, self.received,
            self.received_cost, self.local, self.has_range, self.comm_range, self.comm_delay,
            self.delayed_growth, self.history_best, self.history_cost, self.history_where,
            self.pinned, self.pinned_point, self.pinned_cost, self.previous_cost, self.cost,
            self.progress_weight, self.collision_penalty, self.reward, self.fitness,
            self.n_active, self.source_stats, self.arrival_radius, self.source_distance,
            self.n_within, self.arrival, *self._scan_args, self.sensing, self.distance,
            self.direction, self.present, self.body, self.robot_ranges, self.robot_distance,
            self.range_sigma > 0.0, self.range_noise, self.dropout_p > 0.0,
            self.dropout_draw, self.dropout_p)
        self._moving = self._scenarios is not None or self._source_table is not None

    # --- the parts the options add -----------------------------------------------------------
    def _init_source(self, env: SwarmEnv, b: int) -> None:
        """Where each env's source is (``sources`` (B, 2)) and how it moves: fixed (the static
        scenarios, or no motion), one path for every env (``linear``, ``circle``: tabulated
        per step) or one path per env (``waypoints``: each env its own scenario copy, which
        draws its waypoints from its episode's stream)."""
        scenario = env.scenario
        self.sources = np.tile(np.array(env.course.source, dtype=np.float64), (b, 1))
        self.source_stats = isinstance(scenario, MovingSource)  # SourceMetrics
        self.arrival_radius = float(scenario.arrival_radius) if self.source_stats else 0.0
        self.arrival = np.full(b, np.nan)  # arrival_time, NaN: not yet (None)
        self.source_distance = np.zeros(b)
        self.n_within = np.zeros(b, dtype=np.int64)
        moving = self.source_stats and scenario.speed != 0.0 and scenario.motion != "static"
        self._source_table: np.ndarray | None = None
        self._scenarios: list[Any] | None = None
        if moving and scenario.motion in _SHARED_MOTIONS:
            self._source_table = self._tabulate(min(env.max_steps + 1, 1024))
        elif moving:  # waypoints
            self._scenarios = [copy.copy(scenario) for _ in range(b)]

    def _init_memory(self, env: SwarmEnv, b: int, n: int) -> None:
        """The swarm memory's state per env and its communication (:mod:`swarm_env.memory`):
        the ring of the last comm_delay + 1 steps' bests for a limited range or a delay."""
        mem = env.memory
        self.decay = mem._decay
        self.growth = float(mem._growth)
        self.local = bool(mem._local)
        self.has_range = mem._range is not None
        self.comm_range = float(mem._range) if self.has_range else 0.0
        self.comm_delay = int(mem._delay)
        self.delayed_growth = float(mem._delayed_growth)
        self.pinned = mem._pinned is not None
        self.pinned_point = (np.array(mem._pinned, dtype=np.float64) if self.pinned
                             else np.zeros(2))
        self.pinned_cost = float(mem._pinned_cost)
        self.personal_best = np.zeros((b, n, 2))
        self.personal_best_cost = np.zeros((b, n))
        self.received = np.zeros((b, n, 2))
        self.received_cost = np.zeros((b, n))
        k = self.comm_delay + 1 if self.local else 1
        self.history_best = np.zeros((b, k, n, 2))
        self.history_cost = np.zeros((b, k, n))
        self.history_where = np.zeros((b, k, n, 2))

    def _init_noise(self, env: SwarmEnv, b: int, n: int, s: int) -> None:
        """The sensing noise: per env and kind the single env's generator (its sensor's stream,
        :func:`swarm_env.streams.kind_generator`), the buffers its draws go into (each env's
        row drawn in one call, as the single env draws it), and the measured position and
        cost (the true arrays themselves when noiseless)."""
        sensor = env.sensors[0]
        self.position_sigma = float(env.odometry.position_noise)
        self.cost_sigma = float(env.cost_sensor.noise)
        self.range_sigma = float(sensor.range_noise)
        self.dropout_p = float(sensor.sector_dropout)
        self.position_noise = np.zeros((b, n, 2))
        self.cost_noise = np.zeros((b, n))
        self.range_noise = np.zeros((b, n, s))
        self.dropout_draw = np.zeros((b, n, s))
        self.odometry = np.zeros((b, n, 2)) if self.position_sigma else self.positions
        self.measured_cost = np.zeros((b, n)) if self.cost_sigma else self.cost
        # per kind on: (sensor name, kind, σ of a normal draw or None for the uniform draws,
        # the (B, ·) buffer, its per-env rows)
        kinds = [(env.odometry.name, POSITION_NOISE, self.position_sigma, self.position_noise),
                 (env.cost_sensor.name, COST_NOISE, self.cost_sigma, self.cost_noise),
                 (sensor.name, RANGE_NOISE, self.range_sigma, self.range_noise),
                 (sensor.name, DROPOUT, self.dropout_p, self.dropout_draw)]
        self._noise = [(name, kind, None if kind == DROPOUT else level, buffer, list(buffer))
                       for name, kind, level, buffer in kinds if level > 0.0]
        self._noise_rngs: list[list[np.random.Generator | None]] = [
            [None] * b for _ in self._noise]

    def _seed_noise(self, e: int, root: np.random.SeedSequence) -> None:
        """Env e's noise generators for the episode of seed sequence ``root``."""
        for rngs, (name, kind, *_) in zip(self._noise_rngs, self._noise, strict=True):
            rngs[e] = streams.kind_generator(streams.source_generator(root, name), kind)

    def _draw_noise(self, rows: list[int]) -> None:
        """This step's noise draws of the envs ``rows``: per env and kind one call of its
        generator, the shape the single env draws (every robot and sector)."""
        everyone = len(rows) == self.num_envs
        for rngs, (_, _, sigma, buffer, views) in zip(self._noise_rngs, self._noise,
                                                       strict=True):
            if sigma is None:  # dropout: uniform draws, compared with p in the kernel
                for e in rows:
                    rngs[e].random(out=views[e])
                continue
            for e in rows:
                rngs[e].standard_normal(out=views[e])
            # normal(0, σ) is 0 + σ·z (NumPy's random_normal), elementwise
            if everyone:
                np.multiply(buffer, sigma, out=buffer)
                np.add(buffer, 0.0, out=buffer)
            else:
                buffer[rows] = 0.0 + sigma * buffer[rows]

    def _tabulate(self, steps: int) -> np.ndarray:
        """(steps, 2): the shared source path s(kΔt) for k < steps (the scenario's own
        ``source``, at the single env's time k·Δt)."""
        scenario, dt = self.env.scenario, self.env.dt
        return np.array([scenario.source(k * dt) for k in range(steps)], dtype=np.float64)

    def _move_sources(self, rows: list[int]) -> None:
        """Each stepping env's source at its step: from the shared table (grown on demand),
        or from env b's own scenario copy (waypoints)."""
        if self._source_table is not None:
            top = int(self.step_count.max())
            if top >= len(self._source_table):
                self._source_table = self._tabulate(max(top + 1, 2 * len(self._source_table)))
            np.take(self._source_table, self.step_count, axis=0, out=self.sources)
        elif self._scenarios is not None:
            for e in rows:
                self.sources[e] = self._scenarios[e].source(int(self.step_count[e]) * self.dt)

    # --- episode -------------------------------------------------------------------------------
    def reset(self, mask: np.ndarray, seeds: np.ndarray, positions: np.ndarray | None) -> None:
        env = self.env
        for b in np.flatnonzero(mask).tolist():
            root = streams.root(int(seeds[b]))
            rng = streams.generator(root)
            scenario = env.scenario if self._scenarios is None else self._scenarios[b]
            scenario.reset(rng)
            if positions is not None:
                try:
                    start = env._check_positions(positions[b])
                except ValueError as err:
                    raise ValueError(f"env {b}: {err}") from None
            else:
                start = scenario.sample_start(rng)
            self.positions[b] = start
            if self._noise:
                self._seed_noise(b, root)
        self.velocities[mask] = 0.0
        self.active[mask] = True
        self.last_command[mask] = 0.0
        self.step_count[mask] = 0
        self.collided[mask] = False
        self.sensing[mask] = True
        self.arrival[mask] = np.nan
        self._measure(mask, mask)
        self._fill()

    def done(self) -> np.ndarray:
        """(B,) whether each env's episode ends at its step count: the fast path's scenarios
        keep :meth:`~swarm_env.scenario.Scenario.done`'s rule, ``max_steps`` steps."""
        return self.step_count >= self.env.max_steps

    def step(self, actions: np.ndarray, stepping: np.ndarray,
             acted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One step of the stepping envs under ``actions`` (B, N, 2), 0 for the robots that
        do not act, saturated here as the single env's robot model saturates them."""
        b, n = self.num_envs, self.n
        commands = saturate(actions.reshape(b * n, 2), self.max_speed).reshape(b, n, 2)
        np.copyto(self.last_command, commands, where=acted[..., None])
        self.collided[:] = False
        args = (commands, stepping, self.ideal, self.substeps, self.dt, self.max_dv,
                self.h, self.positions, self.velocities, self.active, self.obstacles,
                self.walls, self.radius, kernels.BROAD_PHASE_MARGIN, self.collided)
        if kernels.advance_kernel is not None:
            kernels.advance_kernel(*args)
        else:
            _advance_numpy(self, *args)
        self.step_count[stepping] += 1
        self.sensing[stepping] = acted[stepping]  # robots disabled before the step: not scanned
        np.copyto(self.previous_cost, self.cost)
        self._measure(stepping, self._no)
        self._fill()
        return self.reward, self.collided

    def _measure(self, stepping: np.ndarray, first: np.ndarray) -> None:
        if self._noise or self._moving:
            rows = np.flatnonzero(stepping).tolist()
            self._draw_noise(rows)
            self._move_sources(rows)
        if kernels.measure_kernel is not None:
            kernels.measure_kernel(stepping, first, *self._measure_args)
        else:
            _measure_numpy(self, stepping, first)
        self._present_f64[:] = self.present.reshape(self._present_f64.shape)

    def _fill(self) -> None:
        self.env.obs_layout.fill(self.obs.reshape(-1, self.obs.shape[2]), self._blocks)
        np.logical_not(self.sensing, out=self._unsensed)
        np.copyto(self.obs, 0.0, where=self._unsensed[..., None])  # not scanned: zeros
        # (black death), never a stale row

    def metrics(self) -> dict[str, np.ndarray]:
        n = self.n
        n_collided = n - self.n_active
        out = {
            "fitness": self.fitness.copy(),
            "n_collided": n_collided,
            "n_operational": self.n_active.copy(),
            "collided_fraction": n_collided / n,
            "layers_passed": np.searchsorted(self.layer_x, self.fitness, side="left"),
        }
        if self.source_stats:  # SourceMetrics' fields, in its order
            out.update(source_x=self.sources[:, 0].copy(), source_y=self.sources[:, 1].copy(),
                       source_distance=self.source_distance.copy(),
                       n_within=self.n_within.copy(), arrival_time=self.arrival.copy())
        return out

    def close(self) -> None:
        self.env.close()


def _advance_numpy(backend: _FastBackend, commands: np.ndarray, stepping: np.ndarray,
                   ideal: bool, substeps: int, dt: float, max_dv: float, h: float,
                   positions: np.ndarray, velocities: np.ndarray, active: np.ndarray,
                   obstacles: np.ndarray, walls: np.ndarray, radius: float, margin: float,
                   collided: np.ndarray) -> None:
    """:func:`swarm_env.vector.kernels.advance` on NumPy: the single env's NumPy motion on the
    flattened rows, the broad phase vectorised, the list contact pass per env."""
    b, n = active.shape
    u = np.where(active[..., None], commands, 0.0).reshape(b * n, 2)
    start = positions.reshape(b * n, 2)
    if ideal:
        path = np.stack([start, start + dt * u])
        final = u
    else:
        profile = backend.env.model.profile(u, velocities.reshape(b * n, 2))
        path = np.concatenate([start[None], start + h * np.cumsum(profile, axis=0)])
        final = profile[-1]
    path = path.reshape(len(path), b, n, 2)
    final = final.reshape(b, n, 2)
    reach = np.where(active, np.hypot(*np.moveaxis(path - path[:1], -1, 0)).max(axis=0), 0.0)
    p0 = path[0]
    d = p0[:, None, :, :] - p0[:, :, None, :]
    near_r = np.hypot(d[..., 0], d[..., 1]) - 2.0 * radius <= (reach[:, :, None]
                                                              + reach[:, None, :] + margin)
    d = obstacles[None, None, :, :2] - p0[:, :, None, :]
    near_o = (np.hypot(d[..., 0], d[..., 1]) - radius - obstacles[None, None, :, 2]
              <= reach[..., None] + margin)
    a, w = walls[:, :2], walls[:, 2:] - walls[:, :2]
    len2 = (w * w).sum(axis=1)
    rel = p0[:, :, None, :] - a
    t = np.clip((rel * w).sum(axis=-1) / np.where(len2 > 0, len2, 1.0), 0.0, 1.0)
    d = a + t[..., None] * w - p0[:, :, None, :]
    near_w = np.hypot(d[..., 0], d[..., 1]) - radius <= reach[..., None] + margin
    m = len(obstacles)
    obstacle_list = [tuple(o) for o in obstacles.tolist()]
    wall_list = [tuple(x) for x in walls.tolist()]
    end = path[-1].copy()
    for e in np.flatnonzero(stepping).tolist():
        moving = active[e].tolist()
        pairs = []
        for i in range(n):
            if not moving[i]:
                continue
            pairs += [(i, j) for j in range(n) if j != i and not (moving[j] and j < i)
                      and near_r[e, i, j]]
            pairs += [(i, n + k) for k in np.flatnonzero(near_o[e, i]).tolist()]
            pairs += [(i, n + m + k) for k in np.flatnonzero(near_w[e, i]).tolist()]
        hit = 0
        if pairs:
            order, points = [0] * n, end[e].tolist()
            hit = contacts.resolve_contacts(path[:, e].tolist(), pairs, moving, [False] * n,
                                            points, obstacle_list, wall_list, n, radius, order)
            if hit:
                active[e] = moving
                end[e] = points
                collided[e, order[:hit]] = True
        positions[e] = end[e]
        velocities[e] = np.where(active[e][:, None], final[e], 0.0) if hit else final[e]


def _measure_numpy(backend: _FastBackend, stepping: np.ndarray, first: np.ndarray) -> None:
    """:func:`swarm_env.vector.kernels.measure` on NumPy: the single env's NumPy path (its
    memory, sensor and metrics arithmetic) on the stepping envs' rows."""
    bk = backend
    rows = np.flatnonzero(stepping)
    p = bk.positions[rows]
    d = p - bk.sources[rows][:, None, :]
    cost = np.hypot(d[..., 0], d[..., 1])
    bk.cost[rows] = cost
    where = p
    if bk.position_sigma:
        p = p + bk.position_noise[rows]
        bk.odometry[rows] = p
    measured = cost
    if bk.cost_sigma:
        measured = cost + bk.cost_noise[rows]
        bk.measured_cost[rows] = measured
    pb, pbc = bk.personal_best[rows], bk.personal_best_cost[rows]
    new = first[rows]
    if bk.decay:
        pbc[~new] = age_costs(pbc[~new], bk.growth)
    pbc[new] = np.inf
    better = (bk.active[rows] | new[:, None]) & (measured < pbc)
    pb[better] = p[better]
    pbc[better] = measured[better]
    g = np.argmin(pbc, axis=1)
    idx = np.arange(len(rows))
    bk.personal_best[rows], bk.personal_best_cost[rows] = pb, pbc
    if bk.pinned:
        bk.received[rows] = bk.pinned_point
        bk.received_cost[rows] = bk.pinned_cost
    elif bk.local:
        _share_local_numpy(bk, rows, pb, pbc, where)
    else:
        bk.received[rows] = pb[idx, g][:, None, :]
        bk.received_cost[rows] = pbc[idx, g][:, None]
    reward = bk.progress_weight * (bk.previous_cost[rows] - cost)
    reward = np.where(bk.collided[rows], reward - bk.collision_penalty, reward)
    bk.reward[rows] = np.where(new[:, None], 0.0, reward)
    noisy = bk.range_sigma > 0.0 or bk.dropout_p > 0.0
    sensor = bk.env.sensors[0]
    for k, e in enumerate(rows.tolist()):
        rd = bk.scanner.sense(where[k])
        robot = None
        if bk.robot_ranges:
            robot = sensor.robot_distances(where[k], bk.active[e],
                                           none=np.inf if noisy else bk.sensor_range)
        if noisy:  # env e's draws (range noise 0 + σ·z, dropout draws below p)
            rd, robot = corrupt_readings(
                rd, robot, bk.sensor_range, bk.range_noise[e] if bk.range_sigma > 0.0 else None,
                bk.dropout_draw[e] < bk.dropout_p if bk.dropout_p > 0.0 else None)
        keep = bk.sensing[e]  # rows not scanned keep their last readings
        bk.distance[e, keep], bk.direction[e, keep] = rd.distance[keep], rd.direction[keep]
        bk.present[e, keep], bk.body[e, keep] = rd.present[keep], rd.body[keep]
        if robot is not None:
            bk.robot_distance[e, keep] = robot[keep]
        bk.fitness[e] = where[k, :, 0].sum() / bk.n
    bk.n_active[rows] = bk.active[rows].sum(axis=1)
    if bk.source_stats:
        for k, e in enumerate(rows.tolist()):
            _source_stats_numpy(bk, e, cost[k])


def _share_local_numpy(bk: _FastBackend, rows: np.ndarray, pb: np.ndarray, pbc: np.ndarray,
                       where: np.ndarray) -> None:
    """:meth:`swarm_env.memory.SwarmMemory._share_local` per stepping env (its ring of the
    last comm_delay + 1 steps, :func:`swarm_env.memory.heard_best`'s table)."""
    delay = bk.comm_delay
    for k, e in enumerate(rows.tolist()):
        t = int(bk.step_count[e])
        slot = t % (delay + 1)
        bk.history_best[e, slot], bk.history_cost[e, slot] = pb[k], pbc[k]
        bk.history_where[e, slot] = where[k]
        own = pbc[k]
        if t < delay:
            bk.received[e], bk.received_cost[e] = pb[k], own
            continue
        old = (t - delay) % (delay + 1)
        bk.received[e], bk.received_cost[e] = heard_best(
            pb[k], own, bk.history_best[e, old], bk.history_cost[e, old],
            bk.history_where[e, old], bk.comm_range if bk.has_range else None,
            bk.delayed_growth)


def _source_stats_numpy(bk: _FastBackend, e: int, d: np.ndarray) -> None:
    """:func:`swarm_env.metrics.source_metrics`' distance, count and arrival for env e (``d``:
    its robots' true costs, the distances to the source now)."""
    mean, within = source_distance_stats(d, bk.active[e], int(bk.n_active[e]),
                                         bk.arrival_radius)
    bk.source_distance[e] = mean
    bk.n_within[e] = within
    if np.isnan(bk.arrival[e]) and mean <= bk.arrival_radius:
        bk.arrival[e] = int(bk.step_count[e]) * bk.dt


class _LoopBackend:
    """The exact fallback: B single envs, stepped one after another."""

    def __init__(self, template: SwarmEnv, num_envs: int, env_kwargs: dict[str, Any]) -> None:
        self.envs = [template]
        for _ in range(num_envs - 1):  # sensors hold per-env state: each env its own copies
            kwargs = dict(env_kwargs)
            if kwargs.get("sensors") is not None:
                kwargs["sensors"] = copy.deepcopy(list(kwargs["sensors"]))
            self.envs.append(SwarmEnv(**kwargs))
        b, n = num_envs, template.n_robots
        self.n = n
        self.positions = np.zeros((b, n, 2))
        self.active = np.zeros((b, n), dtype=bool)
        self.cost = np.zeros((b, n))
        self.obs = np.zeros((b, n, template.obs_dim), dtype=np.float32)
        self.step_count = np.zeros(b, dtype=np.int64)
        self._metrics: list[dict[str, Any]] = [{} for _ in range(b)]

    def _read(self, e: int) -> None:
        env = self.envs[e]
        self.positions[e] = env.world.positions
        self.active[e] = env.world.active
        self.cost[e] = env.cost
        self.obs[e] = env.observation_array()
        self.step_count[e] = env.step_count
        self._metrics[e] = env.swarm_metrics().to_dict()

    def reset(self, mask: np.ndarray, seeds: np.ndarray, positions: np.ndarray | None) -> None:
        for e in np.flatnonzero(mask).tolist():
            options = None if positions is None else {"positions": positions[e]}
            try:
                self.envs[e].reset(seed=int(seeds[e]), options=options)
            except ValueError as err:
                raise ValueError(f"env {e}: {err}") from None
            self._read(e)

    def step(self, actions: np.ndarray, stepping: np.ndarray,
             acted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each stepping env's single-env step on its acting robots' rows of ``actions`` (as
        given: the single env saturates them itself; saturating twice is not the same)."""
        b = len(self.envs)
        reward = np.zeros((b, self.n))
        collided = np.zeros((b, self.n), dtype=bool)
        for e in np.flatnonzero(stepping).tolist():
            env = self.envs[e]
            names = env.possible_agents
            _, rewards, terms, _, _ = env.step(
                {names[i]: actions[e, i] for i in np.flatnonzero(acted[e]).tolist()})
            for agent, r in rewards.items():
                i = env.agent_name_mapping[agent]
                reward[e, i] = r
                collided[e, i] = terms[agent]
            self._read(e)
            self.obs[e, ~acted[e]] = 0.0  # as the fast path: disabled before the step
        return reward, collided

    def done(self) -> np.ndarray:
        """(B,) whether each env's own scenario ends its episode at its step count (a
        scenario of one's own may end it before or after ``max_steps``)."""
        return np.array([env.scenario.done(env.step_count) for env in self.envs])

    def metrics(self) -> dict[str, np.ndarray]:
        keys = list(self._metrics[0])
        return {k: np.array([np.nan if m[k] is None else m[k] for m in self._metrics])
                for k in keys}

    def close(self) -> None:
        for env in self.envs:
            env.close()
