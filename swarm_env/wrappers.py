"""PettingZoo wrappers for :class:`~swarm_env.env.SwarmEnv`.

:class:`VelocityBounds` makes every command sent to the env obey the speed, acceleration and
deceleration bounds that Rossides et al. (2021) derive for the adapted PSO (Section 3.3.3,
Appendix A), whatever the policy outputs. The formulas come from :mod:`swarm_env.tuning`.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper

from swarm_env import _jit
from swarm_env.env import REAL_KINDS, real_array
from swarm_env.robots import HolonomicModel, RobotModel
from swarm_env.robots.base import (
    saturated_command,
    saturated_command_kernel,
    tame_command,
    tame_command_kernel,
)
from swarm_env.robots.holonomic import (
    brake_distance,
    brake_distance_kernel,
    walk_velocity,
    walk_velocity_kernel,
)
from swarm_env.sensors import SectorRangeSensor
from swarm_env.tuning import Tuning, from_guideline

__all__ = ["ACTION_WRAPPERS", "MIN_ROOM", "STATIC_FACTOR", "SafetyModel", "SafetyShield",
           "VelocityBounds", "bounded_command", "brake_factor", "plan_scale", "plan_scale_kernel",
           "plan_scratch", "reachable_box", "safe_scale", "sector_arcs"]

# Relative slack when comparing a given tuning with the env (dt, physical limits).
_RTOL = 1e-9
# Fraction of the robot's physical max speed used as the default desired max speed U (Table 1).
_DEFAULT_SPEED_FRACTION = 0.9
_DIMS = 2


def _largest_float32_at_most(value: float) -> np.float32:
    """The largest float32 that is <= ``value`` (so a float32 Box never exceeds the bound)."""
    f = np.float32(value)
    if float(f) > value:
        f = np.nextafter(f, np.float32(-np.inf))
    return f


def reachable_box(u: NDArray[np.float64], omega: float, c_hat: float, u_j: float
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(low, high)``: the box eq. 17 reaches from the previous commands ``u`` (any shape
    ending in the 2 components), ``[omega u - c_hat, omega u + c_hat]`` within ``[-U_j, U_j]``.

    The one definition :class:`VelocityBounds` and its batched twin
    (:class:`swarm_env.vector.bounds.BatchedVelocityBounds`) share.
    """
    centre = omega * u
    return np.maximum(centre - c_hat, -u_j), np.minimum(centre + c_hat, u_j)


def bounded_command(mode: str, u: NDArray[np.float64], action: NDArray[np.float64],
                    omega: float, c_hat: float, u_j: float
                    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The command :class:`VelocityBounds` sends for finite float64 ``action`` (shape ``(..., 2)``)
    given the previous commands ``u`` (same shape), and whether the action was clipped (``...``).

    ``"pso"``: ``omega u + c_hat clip(a, -1, 1)`` (eq. 17, bounded form); ``"clip"``: the action
    projected onto :func:`reachable_box`. Both are clamped to ``[-U_j, U_j]`` at the end (a no-op
    in exact arithmetic by Theorem 1; it absorbs rounding). Element-wise, so a (B, N, 2) batch
    gives each robot the bits a single (2,) call gives it.
    """
    if mode == "pso":
        a = np.clip(action, -1.0, 1.0)
        clipped = np.any(a != action, axis=-1)
        command = omega * u + c_hat * a
    else:
        low, high = reachable_box(u, omega, c_hat, u_j)
        command = np.clip(action, low, high)
        clipped = np.any(command != action, axis=-1)
    return np.clip(command, -u_j, u_j), clipped


class VelocityBounds(BaseParallelWrapper):
    r"""Keep every robot's commanded velocity inside the adapted-PSO bounds (Theorems 1 and 2).

    Notation (one robot, component ``j`` of ``d = 2``, controller period ``dt``): the adapted PSO
    update collapses to eq. 17, ``u[k+1] = omega u[k] + c_hat r o sgn(y_hat - x[k])`` with
    ``r_j`` in [0, 1], so its stochastic term ``b_j = c_hat r_j sgn(.)`` spans exactly
    ``[-c_hat, c_hat]`` (eq. A4; for n terms eqs. 35-37 give the same bound with
    ``c_hat = c1 + ... + cn``). The wrapper keeps each agent's previous command ``u[k]`` itself
    (0 after ``reset``) and applies, per component:

    **Reachable set.** From ``u_j[k]`` eq. 17 can reach exactly the interval
    ``R_j(u[k]) = [omega u_j[k] - c_hat, omega u_j[k] + c_hat]`` in one step, so the set reachable
    by the vector is the box ``R(u[k]) = R_1 x R_2``.

    **Invariance (Theorem 1, eq. 25).** With ``U_j = c_hat/(1 - omega)``: if
    ``|u_j[k]| <= U_j`` then every point of ``R_j`` obeys
    ``|omega u_j[k] +- c_hat| <= omega U_j + c_hat = U_j``, i.e. ``R_j`` lies inside
    ``[-U_j, U_j]``. Starting from rest, every command stays in the box ``[-U_j, U_j]^2``, so
    ``|u| <= U_j sqrt(d) = U`` (eq. 28). The flat-out recurrence ``u <- omega u + c_hat``
    (eq. A5) approaches ``U_j`` from below, ``u_j[k] = U_j (1 - omega^k)``, never reaching past it.

    **Acceleration (Theorem 2).** The per-step change is ``du_j = (omega - 1) u_j[k] + b_j``
    (eq. 21). From rest ``|du_j| <= c_hat``: ``A+_j = c_hat/dt`` (eq. 26, eq. A7). In general
    ``|du_j| <= (1 - omega) U_j + c_hat = 2 c_hat``, attained by braking from ``U_j`` with
    ``b_j = -c_hat``: ``|A-_j| = 2 c_hat/dt`` (eq. A8 with eq. A6). This is the corrected
    eq. 27 (the printed ``sqrt(d)`` belongs only to the magnitude, eq. 30:
    ``|A-| = 2 c_hat sqrt(d)/dt = 2 A+``, eq. 29: ``A+ = c_hat sqrt(d)/dt``).

    Modes
    -----
    ``"pso"``: the action is the normalized stochastic term ``a`` in ``[-1, 1]^2``
    (``Box(-1, 1, (2,), float32)``), playing ``r o sgn(y_hat - x)`` of eq. 17, and the command is
    ``u[k+1] = omega u[k] + c_hat a``. Finite actions outside the box are clipped to it first
    (reported as ``clipped``). Every admissible ``a`` lands in ``R(u[k])``, so the bounds above
    hold by construction; ``a = (1, 0)`` held flat out reproduces Theorem 1 and eq. 26, then
    ``a = (-1, 0)`` at ``u_x ~ U_j`` the largest deceleration ``2 c_hat/dt``.

    ``"clip"``: the action is a velocity command ``v`` (``Box(-U_j, U_j, (2,), float32)``); the
    wrapper sends its Euclidean projection onto ``R(u[k]) n [-U_j, U_j]^2``, i.e. per component
    ``u_j = clip(v_j, max(omega u_j[k] - c_hat, -U_j), min(omega u_j[k] + c_hat, U_j))`` (the
    nearest point of a box is the per-component clip). By invariance the intersection with
    ``[-U_j, U_j]`` changes nothing in exact arithmetic; it only guards rounding. A command
    already in reach passes unchanged (``clipped`` False).

    In both modes the command is finally clamped to ``[-U_j, U_j]`` (a no-op in exact
    arithmetic, it absorbs the last-ulp rounding of ``omega u + c_hat``).

    Args:
        env: the :class:`~swarm_env.env.SwarmEnv` (or a wrapper of it). ``dt`` is read from
            ``env.unwrapped.dt``, the physical limits from ``env.unwrapped.config.robot``.
        max_speed: desired max speed ``U`` in m/s for the Section 3.5 guideline
            (:func:`~swarm_env.tuning.from_guideline` with ``d = 2``); default 0.9 times the
            robot's physical max speed (2.7 m/s: omega = 0.1, c_hat = 1.7183, U_j = 1.909).
            Must not exceed the physical max speed (guideline step 2), and with
            ``"physics"`` dynamics ``A+`` and ``|A-|`` must not exceed ``max_accel`` (step 3).
        beta: the guideline's beta in (0, 1] (eqs. 33-34, ``omega = 1 - beta``).
        mode: ``"pso"`` or ``"clip"`` (above).
        tuning: a ready :class:`~swarm_env.tuning.Tuning` instead of ``max_speed``/``beta``; its
            ``dt`` must equal the env's, ``dims`` must be 2 and ``U`` must not exceed the
            physical max speed (otherwise the env would saturate the command).

    Each step adds ``infos[agent]["velocity_bounds"] = {"clipped": bool, "command": [ux, uy]}``
    for every agent that acted (``reset`` adds the initial ``u[0] = 0``, ``clipped`` False).
    Observations, rewards, terminations and observation spaces pass through unchanged.

    Raises:
        ValueError: bad constructor arguments (naming the argument; guideline failures are
            :class:`~swarm_env.tuning.GuidelineError`, a ``ValueError``), and, in ``step``,
            a NaN/inf, non-numeric or wrong-shape action (naming the agent and the value) or an
            action for an agent that is no longer live. No such action reaches the env.
        KeyError: ``step`` with an action for an unknown agent, ``action_space`` of one.
    """

    MODES: tuple[str, ...] = ("pso", "clip")

    def __init__(
        self,
        env: ParallelEnv,
        max_speed: float | None = None,
        beta: float = 0.9,
        mode: str = "pso",
        tuning: Tuning | None = None,
    ) -> None:
        if not isinstance(env, ParallelEnv):
            raise ValueError(f"env must be a PettingZoo ParallelEnv, got {type(env).__name__}")
        if not isinstance(mode, str) or mode not in self.MODES:
            raise ValueError(f"mode must be one of {list(self.MODES)}, got {mode!r}")
        base = env.unwrapped
        config = getattr(base, "config", None)
        if not hasattr(base, "dt") or not hasattr(config, "robot"):
            raise ValueError(
                "env must wrap a swarm_env SwarmEnv (env.unwrapped needs dt and config.robot), "
                f"got {type(base).__name__}"
            )
        super().__init__(env)
        self.mode = mode
        self.dt = float(base.dt)
        robot = config.robot
        physical_speed = float(robot.max_speed)
        physical_accel = float(robot.max_accel)
        physics = config.episode.dynamics == "physics"

        if tuning is None:
            if max_speed is None:
                max_speed = _DEFAULT_SPEED_FRACTION * physical_speed
            tuning = from_guideline(
                max_speed,
                beta,
                self.dt,
                dims=_DIMS,
                physical_max_speed=physical_speed,
                physical_max_accel=physical_accel if physics else None,
            )
        else:
            self._check_tuning(tuning, max_speed, beta, physical_speed, physical_accel, physics)
        self.tuning: Tuning = tuning

        self._omega = tuning.omega
        self._c_hat = tuning.c_hat
        self._u_j = tuning.U_j
        if mode == "pso":
            self._action_space = spaces.Box(-1.0, 1.0, shape=(_DIMS,), dtype=np.float32)
        else:
            high = _largest_float32_at_most(self._u_j)
            self._action_space = spaces.Box(-high, high, shape=(_DIMS,), dtype=np.float32)
        # u[k] per live agent: the previous command this wrapper sent (eq. 17's inertia term).
        self._u: dict[str, NDArray[np.float64]] = {}

    def _check_tuning(
        self,
        tuning: Any,
        max_speed: float | None,
        beta: float,
        physical_speed: float,
        physical_accel: float,
        physics: bool,
    ) -> None:
        if not isinstance(tuning, Tuning):
            raise ValueError(
                f"tuning must be a swarm_env.tuning.Tuning or None, got {type(tuning).__name__}"
            )
        if max_speed is not None:
            raise ValueError("give either tuning or max_speed, not both (tuning sets U)")
        if not isinstance(beta, int | float) or isinstance(beta, bool):
            raise ValueError(f"beta must be a real number, got {beta!r}")
        if beta != 0.9 and not math.isclose(beta, tuning.beta, rel_tol=_RTOL):
            raise ValueError(
                f"beta={beta!r} conflicts with tuning (beta = 1 - omega = {tuning.beta!r}); "
                "give either tuning or beta"
            )
        if tuning.dims != _DIMS:
            raise ValueError(f"tuning.dims must be {_DIMS} (planar robots), got {tuning.dims}")
        if not math.isclose(tuning.dt, self.dt, rel_tol=_RTOL):
            raise ValueError(f"tuning.dt={tuning.dt!r} must equal the env's dt={self.dt!r}")
        if tuning.U > physical_speed * (1.0 + _RTOL):
            raise ValueError(
                f"tuning gives U = {tuning.U:.6g} m/s (eq. 28) above the robot's max speed "
                f"{physical_speed:.6g} m/s (guideline step 2); the env would saturate commands"
            )
        worst = max(tuning.accel_max, tuning.decel_max)
        if physics and worst > physical_accel * (1.0 + _RTOL):
            raise ValueError(
                f"tuning gives A+ = {tuning.accel_max:.6g} and |A-| = {tuning.decel_max:.6g} "
                f"m/s^2 (eqs. 29-30) above the robot's max_accel {physical_accel:.6g} m/s^2 "
                "(guideline step 3)"
            )

    # --- spaces -----------------------------------------------------------------------------
    def action_space(self, agent: str) -> spaces.Box:
        """The wrapper's action space (one shared object): see the class docstring."""
        if agent not in self.possible_agents:
            raise KeyError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return self._action_space

    # --- the bounds -------------------------------------------------------------------------
    def last_command(self, agent: str) -> NDArray[np.float64]:
        """u[k]: the previous command sent for a live ``agent`` (a copy; 0 after reset)."""
        if agent not in self._u:
            raise KeyError(f"{agent!r} is not live; live agents are {list(self._u)}")
        return self._u[agent].copy()

    def reachable_box(self, agent: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(low, high)`` of the set eq. 17 can reach from u[k] in one step, within ``U_j``.

        Per component ``[omega u_j[k] - c_hat, omega u_j[k] + c_hat] n [-U_j, U_j]``.
        """
        u = self.last_command(agent)
        return self._box(u)

    def _box(self, u: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return reachable_box(u, self._omega, self._c_hat, self._u_j)

    def _parse(self, agent: str, action: Any) -> NDArray[np.float64]:
        value = real_array(action)  # real numbers only, the env's check (not str, complex)
        if value is None:
            raise ValueError(f"action for {agent!r} is not real numbers: {action!r}")
        if value.shape != (_DIMS,):
            raise ValueError(
                f"action for {agent!r} must have shape ({_DIMS},), got shape {value.shape}: "
                f"{action!r}"
            )
        if not np.isfinite(value).all():
            raise ValueError(f"action for {agent!r} must be finite, got {value.tolist()}")
        return value

    def _command(self, agent: str, action: Any) -> tuple[NDArray[np.float64], bool]:
        value = self._parse(agent, action)
        command, clipped = bounded_command(self.mode, self._u[agent], value, self._omega,
                                           self._c_hat, self._u_j)
        return command, bool(clipped)

    # --- episode ----------------------------------------------------------------------------
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
        """Reset the env and every agent's u[0] to 0."""
        observations, infos = self.env.reset(seed=seed, options=options)
        self._u = {a: np.zeros(_DIMS) for a in self.env.agents}
        infos = dict(infos)
        for agent in self._u:
            if agent in infos:
                infos[agent] = {
                    **infos[agent],
                    "velocity_bounds": {"clipped": False, "command": [0.0, 0.0]},
                }
        return observations, infos

    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[
        dict[str, Any],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Bound each agent's action (see the class docstring), then step the env."""
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        commands: dict[str, NDArray[np.float64]] = {}
        clipped: dict[str, bool] = {}
        for agent, action in actions.items():
            if agent not in self._u:
                if agent in self.possible_agents:
                    raise ValueError(
                        f"action for {agent!r}, which is not live (collided, truncated, or no "
                        "reset yet); send actions only for env.agents"
                    )
                raise KeyError(f"action for unknown agent {agent!r}")
            commands[agent], clipped[agent] = self._command(agent, action)
        observations, rewards, terminations, truncations, infos = self.env.step(
            {a: c.copy() for a, c in commands.items()}
        )
        self._u.update(commands)
        live = set(self.env.agents)
        self._u = {a: u for a, u in self._u.items() if a in live}
        infos = dict(infos)
        for agent, command in commands.items():
            infos[agent] = {
                **infos.get(agent, {}),
                "velocity_bounds": {
                    "clipped": clipped[agent],
                    "command": [float(command[0]), float(command[1])],
                },
            }
        return observations, rewards, terminations, truncations, infos


# The action interfaces a policy (a learned model) is trained and run under: the two
# VelocityBounds modes, and "none", the bare env's velocity commands.
ACTION_WRAPPERS: tuple[str, ...] = (*VelocityBounds.MODES, "none")


# =============================================================================================
# Collision-free control: the safe approach bound and the SafetyShield (SPEC section 12)
# =============================================================================================
_TWO_PI = 2.0 * math.pi
_ARC_SLACK = 1e-6  # radians each arc is widened by: the sensor's sector-edge tolerance is 1e-9
DEFAULT_MARGIN = 1e-3  # m: the free distance the safe bound keeps unless told otherwise
ROUNDING = 1e-9  # m: how far below its margin float rounding may leave a gap the rule kept
# A vertex p with |p| ≤ (b − c·E)·_QUICK meets the bound b: the arc's approach p·n as computed
# exceeds |p| by a few ulps at most (rounded unit vectors and dot product), far less than 1e-9,
# so this shortcut changes no decision of the rule.
_QUICK = 1.0 - 1e-9
# |p|·_LOOSE bounds the arc's approach p·n as computed (the same few ulps): the violation's skip.
_LOOSE = 1.0 + 1e-9
_TOL = 2.0 ** -24  # the physics λ search stops once its bracket is this narrow
# the ITP search (Oliveira & Takahashi 2020) on [0, 1]: ceil(log2(1/_TOL)) bisection steps plus
# one of slack (n0 = 1) at most, truncation κ1 = 0.2, κ2 = 2 (the authors' defaults)
_ITP_STEPS = 25
_ITP_K1 = 0.2
_ROUNDS = 4  # terms the physics search follows before it searches the whole violation
_ROOT_STEPS = 60  # steps of one term's root search at most (Newton, else bisection)
_AIM = 1e-12  # m: how far inside a bound the λ search aims (_pair_root)
# m: the least room a search can use: a bound below it leaves no λ > 0 the search accepts
# once it aims _AIM inside (baselines.safe raises bounds read at the margin to it)
MIN_ROOM = 2.0 * _AIM
# c of a constraint against a static body (obstacle, wall, disabled robot; the shield's sector
# constraints): the body's gap is not shared, so c ≥ 1 keeps braking feasible (the proof, step 3)
STATIC_FACTOR = 1.0


@dataclass(frozen=True)
class SafetyModel:
    r"""What the safe bound needs to know about the env's motion model (one robot, one step).

    The bound is the one of :class:`SafetyShield` (the proof is there). Its motion part comes
    from the robot model (:meth:`swarm_env.robots.RobotModel.motion_bound`, a
    :class:`~swarm_env.robots.MotionBound`): a command ``w`` (after the env's saturation to
    ``max_speed``) from the measured velocity ``v`` moves the robot along the *plan*: the step's
    path (the ``substeps`` vertices of the model's walk toward w by at most ``max_dv`` per
    sub-step of h, :func:`~swarm_env.robots.holonomic.walk_velocity`; the ideal model is its
    kinematic limit, one segment to Δt·w) followed by the braking path from the step's final
    velocity V (the walk toward the command 0, length
    :func:`~swarm_env.robots.holonomic.brake_distance` (V) = h Σ_j max(V − j·max_dv, 0)). A
    *constraint* is an arc of directions, a bound b and a braking factor c: the plan's
    approach toward every direction n of the arc, ``max(0, max_s p_s·n) + c · E``, must be at
    most b (E the braking length; c = :data:`STATIC_FACTOR` against a static body,
    ``brake_factor`` for a gap shared with a robot).

    Attributes:
        dt, ideal, substeps, h, max_dv, max_speed: the model's step (Δt; ``ideal``: the
            kinematic limit, max_dv = inf, one segment of h = Δt; else the sub-steps of h,
            max_accel·h, the saturation speed).
        sensor_range: R; an empty sector bounds the approach by R's share.
        margin: m > 0, the free distance always kept (m absorbs the float32 rounding of the
            observations and the contact test's 1e-9 slack; it must be far above both).
        brake_factor: c of the rule for a gap shared with a robot (2 when a full brake
            always ends within one step; see :func:`brake_factor`; 0 for the kinematic limit);
            a static body's constraint takes :data:`STATIC_FACTOR` instead.
        robot_model: the robot model's name (for messages).
    """

    dt: float
    ideal: bool
    substeps: int
    h: float
    max_dv: float
    max_speed: float
    sensor_range: float
    margin: float
    brake_factor: float
    robot_model: str = "holonomic"

    @classmethod
    def from_env(cls, env: Any, margin: float = DEFAULT_MARGIN,
                 assume_holonomic: bool = False) -> SafetyModel:
        """The model of a SwarmEnv (or a wrapper of it), its motion from the env's robot model.

        Raises ValueError if the robot model exposes no :class:`~swarm_env.robots.MotionBound`
        (naming it: the force models ``mecanum`` and ``diff_drive``), or if the bound cannot
        hold (bad margin, range too short for the braking reserve). With
        ``assume_holonomic`` such a model gets the holonomic controller's bound of the same
        limits instead, as an *assumption* the proof does not cover (``robot_model`` then says
        so): what the safe DVC runs on the force models, to measure the mismatch.
        """
        base = getattr(env, "unwrapped", env)
        robot = getattr(base, "model", None)
        if not isinstance(robot, RobotModel) or not hasattr(base, "config"):
            raise ValueError(f"env must wrap a swarm_env SwarmEnv with a robot model, got "
                             f"{type(base).__name__}")
        if isinstance(margin, bool) or not isinstance(margin, numbers.Real):
            raise ValueError(f"margin must be a finite distance > 0 (m), got {margin!r}")
        margin = float(margin)
        if not math.isfinite(margin) or margin <= 0.0:
            raise ValueError(f"margin must be a finite distance > 0 (m), got {margin!r}")
        name = robot.name
        try:
            bound = robot.motion_bound()  # ValueError naming a model it cannot bound
        except ValueError:
            if not assume_holonomic:
                raise
            cfg = base.config
            bound = HolonomicModel.bound_for(cfg.episode.dt, cfg.episode.substeps,
                                             cfg.robot.max_accel, cfg.robot.max_speed)
            name = f"{robot.name} (holonomic bound assumed)"
        ideal = math.isinf(bound.max_dv)
        sensor_range = float(base.config.sensor.range)
        factor = 0.0 if ideal else brake_factor(bound.max_speed, bound.max_dv, bound.h,
                                                bound.substeps)
        model = cls(float(bound.dt), ideal, int(bound.substeps), float(bound.h),
                    float(bound.max_dv), float(bound.max_speed), sensor_range, margin, factor,
                    name)
        # the brake's rule value from max speed at the next step (proof, step 3)
        rho = 0.0 if ideal else (factor - 2.0) / (2.0 * factor - 2.0)
        worst = model.brake_distance(model.max_speed) * (1.0 + (factor - 1.0) * rho)
        if margin >= sensor_range:
            raise ValueError(f"margin={margin!r} must be below the sensor range "
                             f"({sensor_range!r} m): the safe bound keeps the margin free")
        if worst > (sensor_range - margin) / 2.0:
            raise ValueError(
                f"the safe bound needs the braking reserve from max speed {model.max_speed!r} "
                f"m/s ({worst:.3g} m) within half the sensor range {sensor_range!r} m less the "
                f"margin {margin!r} m ({(sensor_range - margin) / 2:.3g} m): range too short "
                f"for this speed and acceleration"
            )
        return model

    def brake_distance(self, speed: float) -> float:
        """Length of the braking path from ``speed`` under the command 0 (0 in ``"ideal"``)."""
        return 0.0 if self.ideal else _brake(speed, self.max_dv, self.h)

    def params(self) -> NDArray[np.float64]:
        """The kernel's parameter vector."""
        return np.array([self.dt, 1.0 if self.ideal else 0.0, self.substeps, self.h,
                         self.max_dv, self.brake_factor, self.max_speed], dtype=np.float64)


_brake = brake_distance_kernel or brake_distance  # the braking law, for scalar calls


def brake_factor(max_speed: float, max_dv: float, h: float, substeps: int) -> float:
    """c of the rule ``approach + c·E ≤ b`` for a gap shared with another robot (see
    :class:`SafetyShield`, step 3 of the proof; a static body's gap needs only c ≥ 1,
    :data:`STATIC_FACTOR`).

    ρ is the largest fraction of a braking length E(V) still left after one controller step of
    full braking, over V in (0, max_speed] (E is convex, so ρ grows with V; the grid guards
    it); then c = 2(1 − ρ)/(1 − 2ρ), which is 2 when a full brake always ends within a step
    (Δt ≥ max_speed/max_accel: the default 1 s ≥ 0.6 s). ValueError if ρ ≥ 1/2.
    """
    rho = 0.0
    for speed in np.linspace(max_speed / 1000.0, max_speed, 1000).tolist():
        full = _brake(speed, max_dv, h)
        if full > 0.0:
            rest = _brake(max(speed - substeps * max_dv, 0.0), max_dv, h)
            rho = max(rho, rest / full)
    if rho >= 0.5:
        raise ValueError(
            f"braking from RobotConfig.max_speed={max_speed!r} m/s at RobotConfig.max_accel="
            f"{max_dv / h:.6g} m/s² leaves {rho:.2f} of its length after one step of "
            f"EpisodeConfig.dt={substeps * h:.6g} s (≥ 1/2): the safe bound needs a stronger "
            "brake (max_accel), a longer dt or a lower max_speed")
    return 2.0 * (1.0 - rho) / (1.0 - 2.0 * rho)


# --- the rule's kernels: plain Python, compiled below when numba is installed ------------------
# (np.hypot, not math.hypot: numba compiles both to the C library's hypot, which np.hypot is in
# plain Python too, while CPython's math.hypot rounds differently in ~0.6 % of cases)
def _slack_bound(bound):  # noqa: ANN001, ANN202
    """A bound the last step left within :data:`ROUNDING` below 0 (its gap rounded to just
    under the margin) is 0: the robot may stand still. The margin stays 10⁶ times larger."""
    return 0.0 if -ROUNDING <= bound < 0.0 else bound


def _sup_arc(px, py, c):  # noqa: ANN001, ANN202
    """max over directions n of the arc c of p·n; c = (e0x, e0y, e1x, e1y, width, bound)."""
    width = c[4]
    if width >= math.pi:  # an arc of half a turn or more: every direction is near enough
        return np.hypot(px, py)
    if width > 0.0 and c[0] * py - c[1] * px >= 0.0 and px * c[3] - py * c[2] >= 0.0:
        return np.hypot(px, py)  # p points into the arc
    return max(px * c[0] + py * c[1], px * c[2] + py * c[3])


def _sup_arc_plan(px, py, c):  # noqa: ANN001, ANN202
    """:func:`_sup_arc` with |p| as sqrt(x² + y²) (a few ns) instead of the C library's hypot
    (~20 ns, overflow-safe, which a plan's metres do not need): the physics search evaluates
    it ~10 times per plan, and its feasibility test and violation both use this one, so they
    agree in sign. The kinematic closed form keeps :func:`_sup_arc`."""
    width = c[4]
    if width >= math.pi:
        return math.sqrt(px * px + py * py)
    if width > 0.0 and c[0] * py - c[1] * px >= 0.0 and px * c[3] - py * c[2] >= 0.0:
        return math.sqrt(px * px + py * py)
    return max(px * c[0] + py * c[1], px * c[2] + py * c[3])


def _sort_bounds(cons, k, sb, order):  # noqa: ANN001, ANN202
    """``sb[c]``: constraint c's bound after :func:`_slack_bound`; ``order[:k]``: the first k
    constraints grouped by braking factor (ascending) and by ascending ``sb`` within a group
    (insertion sort: k is a dozen), so within a group the room sb − factor·E ascends for
    every E; ``order[k + q]``: one past the end of q's group."""
    for c in range(k):
        b = _slack_bound(cons[c, 5])
        f = cons[c, 6]
        sb[c] = b
        q = c
        while q > 0 and (cons[order[q - 1], 6] > f
                         or (cons[order[q - 1], 6] == f and sb[order[q - 1]] > b)):
            order[q] = order[q - 1]
            q -= 1
        order[q] = c
    end = k
    for t in range(k):
        q = k - 1 - t
        if q < k - 1 and cons[order[q], 6] != cons[order[q + 1], 6]:
            end = q + 1
        order[k + q] = end


def _walk_plan(wx, wy, vx, vy, params, px, py):  # noqa: ANN001, ANN202
    """The plan of command w from velocity v: its step vertices into ``px``/``py``
    (substeps,) — the robot model's walk (:func:`walk_velocity`) — and ``(E, a)``: the braking
    length from the step's final velocity (:func:`brake_distance`) and the sub-step a at which
    the walk reaches w (substeps if never). From there the velocity is w, so the vertices
    a − 1 … substeps − 1 lie on one straight segment, and the approach along a segment is at
    most that of its ends (the proof, step 1): only vertices 0 … a − 1 and the last matter, so
    the walk stops at a and writes the last vertex in one step (the vertices a … substeps − 2
    are not written; the last one equals the sub-step sum up to rounding). |w − v| and the
    speeds are sqrt(x² + y²) (a few ns) where the model's walk takes the C library's hypot
    (~20 ns, ~15 % of the rule's time): the two differ by an ulp now and then, which moves
    the plan by ~1e-16 m, 10¹³ times less than the margin."""
    n_sub, h, max_dv = int(params[2]), params[3], params[4]
    gx = wx - vx
    gy = wy - vy
    distance = math.sqrt(gx * gx + gy * gy)
    scale = max(distance, 1e-300)
    dx = gx / scale
    dy = gy / scale
    sx = 0.0
    sy = 0.0
    ux = vx
    uy = vy
    for s in range(n_sub):  # the model's walk, sub-step by sub-step, until it reaches w
        reach = (s + 1) * max_dv
        if reach >= distance:  # from here the velocity is w: the last vertex in one step
            sx += (n_sub - s) * wx
            sy += (n_sub - s) * wy
            px[n_sub - 1] = h * sx
            py[n_sub - 1] = h * sy
            return brake_distance(math.sqrt(wx * wx + wy * wy), max_dv, h), s
        ux, uy = walk_velocity(wx, wy, vx, vy, dx, dy, distance, reach)
        sx += ux
        sy += uy
        px[s] = h * sx
        py[s] = h * sy
    return brake_distance(math.sqrt(ux * ux + uy * uy), max_dv, h), n_sub


def _start_room(cons, sb, order, k, brake):  # noqa: ANN001, ANN202
    """``(room, c)``: the smallest room sb[c] − factor_c·E over the first k constraints (the
    first of each group, :func:`_sort_bounds`) and its constraint: the start vertex (approach
    0) needs room ≥ 0."""
    least = np.inf
    arg = -1
    q = 0
    while q < k:
        c = order[q]
        room = sb[c] - cons[c, 6] * brake
        if room < least:
            least = room
            arg = c
        q = order[k + q]
    return least, arg


def _plan_feasible(wx, wy, vx, vy, cons, sb, order, k, params, work):  # noqa: ANN001, ANN202
    """Whether the plan of command w from velocity v meets the first k constraints: at every
    vertex p that matters (:func:`_walk_plan`; the start, 0, included) and every constraint c,
    sup_arc(p) ≤ e_c = sb[c] − factor_c·E. ``work``: scratch of at least 2·substeps floats.

    The rule's predicate in its plainest form (the tests hold the search's violation to it;
    the kernels use :func:`_plan_worst`, which also says where it fails). Exactly the sign of
    :func:`_plan_violation` (both compare sup_arc with e_c on the same vertices), found
    sooner: the vertices from the step's end back (an unsafe plan fails there first), the
    constraints from the tightest of each factor group, and a vertex with |p| ≤ e_c(1 − 1e-9)
    clears c and every looser one of its group (the arc's approach never exceeds |p| by more
    than a few ulps)."""
    n_sub = int(params[2])
    px = work[:n_sub]
    py = work[n_sub:2 * n_sub]
    brake, reached = _walk_plan(wx, wy, vx, vy, params, px, py)
    if k > 0 and _start_room(cons, sb, order, k, brake)[0] < 0.0:  # the start vertex
        return False
    s = n_sub - 1
    while s >= 0:
        x = px[s]
        y = py[s]
        r2 = x * x + y * y
        q = 0
        while q < k:
            c = order[q]
            e = sb[c] - cons[c, 6] * brake
            room = e * _QUICK
            if room > 0.0 and r2 <= room * room:
                q = order[k + q]  # this and the rest of its group are met
                continue
            if _sup_arc_plan(x, y, cons[c]) > e:
                return False
            q += 1
        s = min(s, reached) - 1  # past the last vertex: from the walk's reaching vertex down
    return True


def _plan_worst(wx, wy, vx, vy, cons, sb, order, k, params, work):  # noqa: ANN001, ANN202
    """``(g, s, c)``: the plan's largest violation of the first k constraints, max over the
    vertices p that matter (:func:`_walk_plan`; the start, s = −1, included) and constraints c
    of sup_arc(p) − e_c, with the vertex s and constraint c where it is reached (−1, −1 if
    k = 0). g is continuous in w, and > 0 exactly when :func:`_plan_feasible` says no (IEEE
    subtraction keeps the sign of a − b), so a root search on it keeps a verified feasible
    end. The max is exact: a constraint is skipped only when even |p|(1 + 1e-9), which bounds
    sup_arc, could not raise it (and then the rest of its group neither)."""
    n_sub = int(params[2])
    px = work[:n_sub]
    py = work[n_sub:2 * n_sub]
    brake, reached = _walk_plan(wx, wy, vx, vy, params, px, py)
    if k == 0:
        return -np.inf, -1, -1
    room, arg_c = _start_room(cons, sb, order, k, brake)
    worst = -room  # the start vertex (approach 0)
    arg_s = -1
    s = n_sub - 1
    while s >= 0:
        x = px[s]
        y = py[s]
        reach = math.sqrt(x * x + y * y) * _LOOSE  # sqrt, not the slower hypot: _LOOSE covers both
        q = 0
        while q < k:
            c = order[q]
            e = sb[c] - cons[c, 6] * brake
            if reach - e <= worst:  # this constraint and the rest of its group: no larger value
                q = order[k + q]
                continue
            v = _sup_arc_plan(x, y, cons[c]) - e
            if v > worst:
                worst = v
                arg_s = s
                arg_c = c
            q += 1
        s = min(s, reached) - 1
    return worst, arg_s, arg_c


def _plan_violation(wx, wy, vx, vy, cons, sb, order, k, params, work):  # noqa: ANN001, ANN202
    """The plan's largest violation g (:func:`_plan_worst` without where it is reached)."""
    return _plan_worst(wx, wy, vx, vy, cons, sb, order, k, params, work)[0]


def _pair_term(lam, wx, wy, vx, vy, cons, sb, params, s, c):  # noqa: ANN001, ANN202
    """``(f, df/dλ)``: one term of :func:`_plan_worst` for the command λ·w, vertex s (−1: the
    start) against constraint c, f = sup_arc(p_s) − (sb[c] − factor_c·E), with the walk in
    closed form instead of sub-step by sub-step. The walk accelerates along the unit d of
    λw − v for the r sub-steps t with (t + 1)·max_dv < |λw − v| and holds λw after them, so
    p_s = h·(m·v + max_dv·m(m + 1)/2·d + (s + 1 − m)·λw) with m = min(s + 1, r), and the
    step's final velocity U is λw, or v + substeps·max_dv·d if never reached; E(|U|) has
    slope h·J in |U| (J: the brake's sub-steps with speed left, :func:`brake_distance`).
    Within one regime (r, J, the arc's branch fixed) f is smooth and d' = (w − d(d·w))/|λw −
    v|, which gives df. It equals the walk's term up to rounding, at a few ns instead of the
    whole rule's ~250 ns: the λ search steps on it (:func:`_pair_root`)."""
    n_sub, h, max_dv = int(params[2]), params[3], params[4]
    tx = lam * wx
    ty = lam * wy
    gx = tx - vx
    gy = ty - vy
    distance = math.sqrt(gx * gx + gy * gy)
    dx = 0.0
    dy = 0.0
    ddx = 0.0
    ddy = 0.0
    if distance > 0.0:
        dx = gx / distance
        dy = gy / distance
        along = dx * wx + dy * wy
        ddx = (wx - dx * along) / distance
        ddy = (wy - dy * along) / distance
    r = min(n_sub, int(distance / max_dv))  # the sub-steps before λw is reached, exactly
    while r > 0 and r * max_dv >= distance:
        r -= 1
    while r < n_sub and (r + 1) * max_dv < distance:
        r += 1
    if r == n_sub:  # never reached: U = v + substeps·max_dv·d
        reach = n_sub * max_dv
        ux = vx + reach * dx
        uy = vy + reach * dy
        upx = reach * ddx
        upy = reach * ddy
    else:
        ux = tx
        uy = ty
        upx = wx
        upy = wy
    speed = math.sqrt(ux * ux + uy * uy)
    speed_slope = (ux * upx + uy * upy) / speed if speed > 0.0 else math.sqrt(
        upx * upx + upy * upy)
    n_brake = 0
    while speed - (n_brake + 1) * max_dv > 0.0:
        n_brake += 1
    factor = cons[c, 6]
    e = sb[c] - factor * brake_distance(speed, max_dv, h)
    de = -factor * h * n_brake * speed_slope
    if s < 0:
        return -e, -de
    m = min(s + 1, r)
    ramp = max_dv * (m * (m + 1) // 2)
    held = s + 1 - m
    x = h * (m * vx + ramp * dx + held * tx)
    y = h * (m * vy + ramp * dy + held * ty)
    xp = h * (ramp * ddx + held * wx)
    yp = h * (ramp * ddy + held * wy)
    row = cons[c]
    width = row[4]
    if width >= math.pi or (width > 0.0 and row[0] * y - row[1] * x >= 0.0
                            and x * row[3] - y * row[2] >= 0.0):
        norm = math.sqrt(x * x + y * y)  # p points into the arc: its approach is |p|
        slope = (x * xp + y * yp) / norm if norm > 0.0 else math.sqrt(xp * xp + yp * yp)
        return norm - e, slope - de
    a0 = x * row[0] + y * row[1]
    a1 = x * row[2] + y * row[3]
    if a0 >= a1:
        return a0 - e, xp * row[0] + yp * row[1] - de
    return a1 - e, xp * row[2] + yp * row[3] - de


def _pair_root(wx, wy, vx, vy, cons, sb, params, s, c, hi):  # noqa: ANN001, ANN202
    """``(λ, λ', found)``: the term (s, c) of :func:`_pair_term` (violated at ``hi``) meets its
    bound at λ and is violated at λ' in (λ, λ + 2⁻²⁴] — or ``found`` is False when it is
    violated at λ = 0 already (by the brake: no root below hi). A safeguarded Newton
    search from hi (as *rtsafe*: a step that leaves the bracket, or one that would not halve
    the step before last, bisects instead); a step closer than half the tolerance to an end
    probes just past it, so a search converging from one side closes its bracket. λ = 0 is
    evaluated only when a bisection needs it (most searches converge from above). The search
    aims :data:`_AIM` inside the bound, so the λ it returns stays feasible when its command is
    rounded on the way to the env (an ulp of 3 m/s moves a plan ~1e-15 m; the rule's own test
    stays exact)."""
    lo = 0.0
    lo_known = False
    f, df = _pair_term(hi, wx, wy, vx, vy, cons, sb, params, s, c)
    f += _AIM
    x = hi
    step = np.inf  # the first Newton step is taken whenever it stays inside the bracket
    last = np.inf
    for _ in range(_ROOT_STEPS):
        if hi - lo <= _TOL:
            break
        newton = x - f / df if df > 0.0 else -1.0
        if not (lo < newton < hi) or abs(2.0 * f) > abs(last * df):
            if not lo_known:  # a bisection needs the lower end: the brake's own value
                if _pair_term(0.0, wx, wy, vx, vy, cons, sb, params, s, c)[0] + _AIM > 0.0:
                    return 0.0, 0.0, False
                lo_known = True
            last = step
            step = 0.5 * (hi - lo)
            t = lo + step
        else:
            last = step
            step = abs(x - newton)
            t = newton
            if hi - t < 0.5 * _TOL:  # converging from above: probe just below
                t = hi - 0.5 * _TOL
            elif t - lo < 0.5 * _TOL:
                t = lo + 0.5 * _TOL
        f, df = _pair_term(t, wx, wy, vx, vy, cons, sb, params, s, c)
        f += _AIM
        x = t
        if f > 0.0:
            hi = t
        else:
            lo = t
            lo_known = True
    if not lo_known and _pair_term(0.0, wx, wy, vx, vy, cons, sb, params, s, c)[0] + _AIM > 0.0:
        return 0.0, 0.0, False
    return lo, hi, True


def _itp_point(lo, hi, g_lo, g_hi, j):  # noqa: ANN001, ANN202
    """The ITP search's j-th point in [lo, hi] (Oliveira & Takahashi 2020; g_lo ≤ 0 < g_hi):
    regula falsi, truncated toward the middle by κ1·width², projected into the radius that
    keeps the search within :data:`_ITP_STEPS` steps of a bisection."""
    width = hi - lo
    mid = 0.5 * (lo + hi)
    x = (g_hi * lo - g_lo * hi) / (g_hi - g_lo)  # regula falsi
    toward = 1.0 if mid >= x else -1.0
    delta = _ITP_K1 * width * width  # truncation toward the middle
    x = x + toward * delta if delta <= abs(mid - x) else mid
    room = _TOL * 0.5 * 2.0 ** (_ITP_STEPS - j) - 0.5 * width  # projection radius
    if abs(x - mid) > room:
        x = mid - toward * room
    return x


def plan_scale(wx, wy, vx, vy, cons, k, params, sb, order, work):  # noqa: ANN001, ANN201
    """The rule for one robot (``plan_scale_kernel`` is its compiled copy): ``(λ, flag)``, the
    largest λ in [0, 1] whose command λ·w (w saturated as the env does) meets the first k rows
    of ``cons`` (flag 0: λ = 1, unchanged; 1: scaled; 2: not even λ = 0 is feasible, the robot
    brakes with λ = 0). ``sb`` (k), ``order`` (2k), ``work`` (2·substeps): scratch
    (:func:`plan_scratch`).

    ``"ideal"``: the approach is λ·sup_arc(Δt·w), λ in closed form. ``"physics"``: the plan
    of w itself is checked by the whole rule (:func:`_plan_worst`, which also says which term
    — vertex s, constraint c — is violated most); if it fails, λ is searched on that one term
    in closed form (:func:`_pair_root`: a safeguarded Newton search on :func:`_pair_term`,
    ~6 evaluations of a few ns, against ~10 of the whole rule before), and the whole rule
    checks the root it returns: feasible, it is λ (the term is violated within 2⁻²⁴ above
    it); infeasible, another term binds below it, and the search follows that one (at most
    :data:`_ROUNDS` terms, ~1.1 on random commands), then falls back to ITP on the whole
    violation (Oliveira & Takahashi 2020). Every returned λ > 0 was checked by the whole rule;
    the searches aim :data:`_AIM` (1e-12 m) inside the bound so the command stays feasible
    through the rounding on its way to the env. Flag 2 means the searches found no feasible
    λ: then not even braking is (the fallback looks at λ = 0 first); a brake that misses its
    bounds by at most :data:`ROUNDING` (the rounding of a plan the last step brought exactly to
    the bound with static factor 1) counts as feasible: λ = 0, flag 1."""
    max_speed = params[6]
    wx, wy = tame_command(wx, wy)  # as the env's saturation: a huge command keeps its direction
    speed = np.hypot(wx, wy)
    if speed > max_speed:  # the env's saturation, by magnitude
        wx = wx * (max_speed / speed)
        wy = wy * (max_speed / speed)
    if params[1] > 0.5:  # kinematic: the approach is λ·sup, the largest λ in closed form
        dt = params[0]
        lam = 1.0
        infeasible = False
        for c in range(k):
            a = _sup_arc(dt * wx, dt * wy, cons[c])
            b = _slack_bound(cons[c, 5])
            if b < 0.0:
                infeasible = True
            elif a > b:
                lam = min(lam, b / a)
        if infeasible:
            return 0.0, 2
        return lam, (0 if lam >= 1.0 else 1)
    _sort_bounds(cons, k, sb, order)
    g_hi, s, c = _plan_worst(wx, wy, vx, vy, cons, sb, order, k, params, work)
    if g_hi <= 0.0:  # safe as it is
        return 1.0, 0
    hi = 1.0
    for _ in range(_ROUNDS):
        # the term (s, c) that is violated at hi: its root in [0, hi], found on its closed form
        lo, _, found = _pair_root(wx, wy, vx, vy, cons, sb, params, s, c, hi)
        if not found:  # the term is violated by the brake itself: no root below hi
            break
        g, s, c = _plan_worst(lo * wx, lo * wy, vx, vy, cons, sb, order, k, params, work)
        if g <= 0.0:  # verified by the whole rule: λ = lo is feasible, lo + 2⁻²⁴ is not
            return lo, 1
        hi = lo  # another term binds below this one's root: search it next
        g_hi = g
    # the search on the whole violation over [0, hi] (the brake's own violation first),
    # aimed as the term search
    g_lo = _plan_violation(0.0, 0.0, vx, vy, cons, sb, order, k, params, work)
    if g_lo > 0.0:
        return 0.0, (1 if g_lo <= ROUNDING else 2)
    lo = 0.0
    g_lo += _AIM
    g_hi += _AIM
    if g_lo > 0.0:  # the brake is feasible by less than the aim: it is the answer
        return 0.0, 1
    j = 0
    while hi - lo > _TOL:
        x = _itp_point(lo, hi, g_lo, g_hi, j)
        g = _plan_violation(x * wx, x * wy, vx, vy, cons, sb, order, k, params, work) + _AIM
        if g > 0.0:
            hi = x
            g_hi = g
        else:
            lo = x
            g_lo = g
        j += 1
    return lo, 1


def plan_scratch(n_constraints: int, substeps: int
                 ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """``(sb, order, work)``: the scratch :func:`plan_scale` needs for up to ``n_constraints``
    constraints and a plan of ``substeps`` vertices."""
    return (np.empty(n_constraints), np.empty(2 * n_constraints, dtype=np.int64),
            np.empty(2 * substeps))


def _safe_scale(commands, velocities, cons, n_cons, params, scale, flag):  # noqa: ANN001
    """:func:`plan_scale` for every robot i over its constraints ``cons[i, :n_cons[i]]``."""
    n_max = cons.shape[1]
    sb = np.empty(n_max)
    order = np.empty(2 * n_max, dtype=np.int64)
    work = np.empty(2 * int(params[2]))
    for i in range(commands.shape[0]):
        lam, f = plan_scale(commands[i, 0], commands[i, 1], velocities[i, 0],
                            velocities[i, 1], cons[i], n_cons[i], params, sb, order, work)
        scale[i] = lam
        flag[i] = f


# layout of the shield kernel's constant vector: the rule's params, then these, then the arcs
_PARAMS = 7  # SafetyModel.params()
_RADIUS, _MARGIN, _REACH, _ARCS = _PARAMS, _PARAMS + 1, _PARAMS + 2, _PARAMS + 3
# columns of the shield kernel's output rows
SCALE, FLAG, SAFE_X, SAFE_Y, CHANGE = range(5)


def _shield_step(commands, index, pos, vel, dist, consts, out):  # noqa: ANN001, ANN202
    """The shield's whole step for the live robots ``index`` (env rows) and their
    ``commands``: per robot its constraints (per sector k the whole gap dist − m over the arc,
    braking factor :data:`STATIC_FACTOR`; per other live robot j half the free gap along the
    exact direction with the model's brake_factor, unless no plan can approach that far), its
    λ and flag (:func:`plan_scale`), the command it sends (the saturated command times λ, as
    :func:`~swarm_env.robots.base.saturated_command` saturates it for the env; the command as
    given when λ = 1) and
    the change |w − λ·w| (m/s; 0 when unchanged), written to the row ``out[i]`` = (λ, flag,
    sent x, sent y, change). ``consts``: the rule's params, radius, margin, reach, the S arcs
    (5 values each), packed so one call takes few arguments. Returns how many robots were
    scaled, or −1 if a command is not finite (nothing computed)."""
    n = commands.shape[0]
    for i in range(n):
        if not (math.isfinite(commands[i, 0]) and math.isfinite(commands[i, 1])):
            return -1
    params = consts[:_PARAMS]
    radius = consts[_RADIUS]
    margin = consts[_MARGIN]
    reach = consts[_REACH]
    factor = params[5]
    n_sectors = (consts.shape[0] - _ARCS) // 5
    max_speed = params[6]
    n_cons = n_sectors + n
    cons = np.empty((n_cons, 7))
    sb = np.empty(n_cons)
    order = np.empty(2 * n_cons, dtype=np.int64)
    work = np.empty(2 * int(params[2]))
    for k in range(n_sectors):
        for q in range(5):
            cons[k, q] = consts[_ARCS + 5 * k + q]
        cons[k, 6] = STATIC_FACTOR
    centres = np.empty((n, n))  # each pair's centre distance once (hypot(−d) = hypot(d))
    for i in range(n):
        for j in range(i + 1, n):
            d = np.hypot(pos[index[j], 0] - pos[index[i], 0],
                         pos[index[j], 1] - pos[index[i], 1])
            centres[i, j] = d
            centres[j, i] = d
    flagged = 0
    for i in range(n):
        r = index[i]
        for k in range(n_sectors):
            cons[k, 5] = dist[r, k] - margin
        k = n_sectors
        for j in range(n):
            if j == i:
                continue
            dx = pos[index[j], 0] - pos[r, 0]
            dy = pos[index[j], 1] - pos[r, 1]
            centre = centres[i, j]
            bound = 0.5 * (centre - 2.0 * radius - margin)
            if bound >= reach:  # no plan can approach that far: the constraint never binds
                continue
            ex = dx / centre
            ey = dy / centre
            cons[k, 0] = ex
            cons[k, 1] = ey
            cons[k, 2] = ex
            cons[k, 3] = ey
            cons[k, 4] = 0.0
            cons[k, 5] = bound
            cons[k, 6] = factor
            k += 1
        x = commands[i, 0]
        y = commands[i, 1]
        lam, f = plan_scale(x, y, vel[r, 0], vel[r, 1], cons, k, params, sb, order, work)
        out[i, 0] = lam
        out[i, 1] = f
        if f == 0:
            out[i, 2] = x
            out[i, 3] = y
            out[i, 4] = 0.0
        else:
            flagged += 1
            sx, sy, speed = saturated_command(x, y, max_speed)
            out[i, 2] = sx * lam
            out[i, 3] = sy * lam
            out[i, 4] = (1.0 - lam) * min(speed, max_speed)
    return flagged


def _shield_parsed(commands, index, pos, vel, dist, consts, out):  # noqa: ANN001, ANN202
    """:func:`_shield_step` on the env's parsed (N, 2) ``commands`` (the rows ``index`` are the
    live robots'): the rows gathered, the rule run, and each scaled robot's row overwritten in
    place with the command it is sent (the others stay as parsed); returns the same count.
    One call instead of NumPy's gather and scatter around the kernel."""
    n = index.shape[0]
    rows = np.empty((n, 2))
    for i in range(n):
        rows[i, 0] = commands[index[i], 0]
        rows[i, 1] = commands[index[i], 1]
    flagged = _shield_step(rows, index, pos, vel, dist, consts, out)
    if flagged > 0:
        for i in range(n):
            if out[i, 1] != 0.0:
                commands[index[i], 0] = out[i, 2]
                commands[index[i], 1] = out[i, 3]
    return flagged


if _jit.AVAILABLE:  # compiled copies; the plain functions above stay plain (tested equal)
    _sup_arc_kernel = _jit.jit(_sup_arc, inline=True)
    _slack_bound_kernel = _jit.jit(_slack_bound, inline=True)
    _walk_plan_kernel = _jit.compile_with(_walk_plan, inline=True,
                                          walk_velocity=walk_velocity_kernel,
                                          brake_distance=brake_distance_kernel)
    _start_room_kernel = _jit.jit(_start_room, inline=True)
    _sup_arc_plan_kernel = _jit.jit(_sup_arc_plan, inline=True)
    _plan_worst_kernel = _jit.compile_with(
        _plan_worst, inline=True, _sup_arc_plan=_sup_arc_plan_kernel, _walk_plan=_walk_plan_kernel,
        _start_room=_start_room_kernel)
    # the rule allocates nothing: compiled without reference counts (_jit.compile_with)
    _plan_violation_kernel = _jit.compile_with(_plan_violation, refcounts=False,
                                               _plan_worst=_plan_worst_kernel)
    _pair_root_kernel = _jit.compile_with(
        _pair_root, refcounts=False, _pair_term=_jit.compile_with(
            _pair_term, inline=True, brake_distance=brake_distance_kernel))
    plan_scale_kernel = _jit.compile_with(
        plan_scale, refcounts=False, tame_command=tame_command_kernel,
        _sup_arc=_sup_arc_kernel, _slack_bound=_slack_bound_kernel,
        _sort_bounds=_jit.compile_with(_sort_bounds, refcounts=False,
                                       _slack_bound=_slack_bound_kernel),
        _plan_worst=_plan_worst_kernel, _plan_violation=_plan_violation_kernel,
        _pair_root=_pair_root_kernel, _itp_point=_jit.jit(_itp_point, inline=True))
    safe_scale_kernel = _jit.compile_with(_safe_scale, plan_scale=plan_scale_kernel)
    shield_kernel = _jit.compile_with(_shield_step, plan_scale=plan_scale_kernel,
                                      saturated_command=saturated_command_kernel)
    shield_parsed_kernel = _jit.compile_with(_shield_parsed, _shield_step=shield_kernel)
else:  # pragma: no cover - without numba
    plan_scale_kernel = plan_scale
    safe_scale_kernel = _safe_scale
    shield_kernel = _shield_step
    shield_parsed_kernel = _shield_parsed


def sector_arcs(n_sectors: int) -> NDArray[np.float64]:
    """(S, 5) arcs ``e0x, e0y, e1x, e1y, width`` of the sensor's world-frame sectors, widened
    by a hair beyond the sensor's edge tolerance (a body on an edge belongs to either side)."""
    width = _TWO_PI / n_sectors
    start = np.arange(n_sectors) * width - _ARC_SLACK
    end = start + width + 2.0 * _ARC_SLACK
    return np.stack([np.cos(start), np.sin(start), np.cos(end), np.sin(end),
                     np.full(n_sectors, width + 2.0 * _ARC_SLACK)], axis=1)


def safe_scale(
    model: SafetyModel,
    commands: NDArray[np.float64],
    velocities: NDArray[np.float64],
    constraints: NDArray[np.float64],
    n_constraints: NDArray[np.int64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The largest scale λ_i in [0, 1] that makes each robot's command safe, and a flag.

    Args:
        model: the env's :class:`SafetyModel`.
        commands: (n, 2) commands as the policy gave them (saturated here as the env would).
        velocities: (n, 2) the robots' measured velocities (used by ``"physics"`` only).
        constraints: (n, K, 7) rows ``e0x, e0y, e1x, e1y, width, bound, factor`` (an arc
            from e0 counter-clockwise over ``width`` to e1, width 0 for one direction; the
            bound b and the braking factor c of the rule approach + c·E ≤ b:
            :data:`STATIC_FACTOR` against a static body, ``model.brake_factor`` for a gap
            shared with a robot). (n, K, 6) rows without the factor take
            ``model.brake_factor`` for every constraint (every body may be a robot).
        n_constraints: (n,) how many rows of each robot are used (default all K).

    Returns ``(scale, flag)``: the safe command is ``scale`` times the *saturated* command
    (:func:`swarm_env.world.saturate`; scaling the raw command instead would let the env's
    saturation undo part of the scaling); flag 0 the command is safe as it is (λ = 1), 1
    scaled, 2 no scale is feasible (not expected under the proof's assumptions; λ = 0, full
    braking).
    """
    commands = np.ascontiguousarray(commands, dtype=np.float64)
    n = commands.shape[0]
    cons = np.asarray(constraints, dtype=np.float64)
    if cons.ndim != 3 or cons.shape[0] != n or cons.shape[2] not in (6, 7):
        raise ValueError(f"constraints must have shape ({n}, K, 6 or 7), got {cons.shape}")
    if cons.shape[2] == 6:
        cons = np.concatenate([cons, np.full(cons.shape[:2] + (1,), model.brake_factor)], axis=2)
    cons = np.ascontiguousarray(cons)
    counts = (np.full(n, cons.shape[1], dtype=np.int64) if n_constraints is None
              else np.ascontiguousarray(n_constraints, dtype=np.int64))
    scale = np.empty(n)
    flag = np.empty(n, dtype=np.int64)
    safe_scale_kernel(commands, np.ascontiguousarray(velocities, dtype=np.float64), cons,
                      counts, model.params(), scale, flag)
    return scale, flag


class SafetyShield(BaseParallelWrapper):
    r"""Make every robot's velocity command collision-free under the env's own motion model.

    Whatever the policy (scripted, learned, random), each live robot's command w is replaced by
    λ·w with the largest λ in [0, 1] that keeps the robot's *plan* inside its share of the free
    space (:func:`safe_scale`): the smallest change along the command's own direction (λ = 1
    leaves the command untouched, bit for bit). This is the safe variant of DVC (SPEC section
    12) as a wrapper; ``baselines.safe.AdaptedRPSODVCSafe`` is the same bound computed from a
    robot's own observation row.

    **The rule.** The plan of a command is the path the robot model will drive during the
    next step followed by the path of braking to rest afterwards, both predicted from the
    model's own :class:`~swarm_env.robots.MotionBound` and its walk
    (:func:`~swarm_env.robots.holonomic.walk_velocity`, the function the model's motion kernel
    runs; :class:`SafetyModel`). In ``"ideal"`` mode just the step's segment,
    x[k+1] = x[k] + Δt·u (eq. 12). A robot model without a MotionBound (the force models
    ``mecanum`` and ``diff_drive``) is refused at construction with a ValueError naming it.
    Let a(n) be the plan's largest approach toward a direction n (max over its vertices of
    p·n, at least 0) and E its braking length. For every constraint (an arc of directions A,
    a bound b and a braking factor c) the shield requires  sup_{n∈A} a(n) + c·E ≤ b,  with
    the constraints

    * per sensor sector k (6 world-frame 60° arcs, SPEC section 7): b = s_k − m, the whole
      free gap to the closest body of the sector (the range R if empty), for static bodies
      (obstacles, walls, disabled robots), with c = :data:`STATIC_FACTOR` (1);
    * per other live robot j: the exact direction n_ij and b = (f_ij − m)/2, half the free gap,
      with c = :func:`brake_factor` (2 at the default Δt = 1 s).

    m is ``margin``. In ``"ideal"`` mode E = 0 and the factors do not matter.

    **Why no contact (the proof, from the env's rules in ``swarm_env.world``).**

    1. *Convexity.* For a convex body K, a point p with nearest point q on K and unit
       n = (q − p)/|q − p|, and any displacement d: dist(p + d, K) ≥ |q − p| − d·n (K lies
       beyond the supporting line at q). A disc of radius r against an obstacle disc, a wall
       segment or another disc is such a pair (Minkowski sums), so a free distance shrinks at
       most by the approach toward the body's nearest-point direction; for two moving robots
       by the sum of the two approaches along ±n_ij. The env's paths are piecewise straight
       between sub-step vertices (its contact test sweeps exactly these segments), and the
       approach along a segment is at most that of its ends, so vertices suffice.
    2. *Sectors hide nothing that matters.* The sensor files a body under the sector holding
       the direction to its nearest point, and every body of sector k is at least s_k away
       (the closest one is reported; a body beyond range is more than R away). So every static
       body B has its direction in some arc k with f_B ≥ s_k: its gap shrinks by at most
       a(n_B) ≤ s_k − m − c·E < f_B. A pair of live robots shrinks by at most
       a_i(n_ij) + a_j(n_ji) ≤ f_ij − m. Contact needs a free distance ≤ ~1e-9 m (the exact
       test's slack), and m is far above it: **no contact during the step**.
    3. *The rule stays feasible (inertia).* Braking (the command 0) must always satisfy the
       rule, or the robot could find no safe command. The brake's plan is the rest of the old
       braking path (length E): its step covers at most E − E' and leaves E' ≤ ρE (ρ: the
       largest fraction of a braking length left after one step, :func:`brake_factor`), so its
       rule value with factor c is at most (E − E') + c·E' ≤ E + (c − 1)ρE. *Robots* share a
       gap: after a step that met both robots' rules, f'_ij ≥ m + c_r(E_i + E_j) (step 2 with
       the c·E terms kept), and E_i + (c_r − 1)ρE_i ≤ c_r·E_i/2 ≤ (f'_ij − m)/2 holds for
       c_r = 2(1 − ρ)/(1 − 2ρ) (the worst case E_j = 0). A *static body* keeps its whole gap:
       f' ≥ m + c_s·E, and E + (c_s − 1)ρE ≤ c_s·E holds for every c_s ≥ 1 (ρ < 1), so
       c_s = 1 suffices; a sector's reading after the step is the closest body of any kind,
       and robots there are at least m + c_r·E_i ≥ m + c_s·E_i away. An empty sector holds
       because (1 + (c_r − 1)ρ)·E(max speed) ≤ (R − m)/2 (checked at construction). Every
       episode starts at rest with gaps ≥ m, so by induction every step has a feasible λ and
       no step has a contact. In ``"ideal"`` mode E = 0 and λ = 0 (standing still) is always
       feasible. Rounding can leave a gap the rule brought to exactly its bound a hair below
       it (with c_s = 1 a robot driving straight at a wall at its bound leaves the brake no
       slack in exact arithmetic): a bound within :data:`ROUNDING` (1e-9 m) below 0 counts as
       0, and a brake that misses its bounds by at most ROUNDING counts as feasible (λ = 0,
       flag 1), so stopping stays possible (m is 10⁶ times larger than that slack).

    **Assumptions** (each is needed; tests cover the first four): every live robot is behind
    the rule (the shield applies it to all of them); the sensor reports the true closest body
    of each sector within range (exact, as ``swarm_env.sensors.sectors`` computes it; no noise); the
    robots move as their model's MotionBound states (saturation at max speed, velocity change
    at most max_dv per sub-step toward the command, no slip or disturbance) — the shield
    predicts the path with the model's own walk function (up to rounding); static bodies do
    not move; the margin exceeds the numerical slack (float32 observations, 1e-9 contact
    slack, the plan's rounding). Sensor
    noise larger than m, a robot whose real motion differs from its model's MotionBound (a
    weaker brake than stated), or a robot that ignores the rule breaks the proof
    (``python -m baselines.safety`` measures how much).

    **With VelocityBounds** the order is ``VelocityBounds(SafetyShield(env))``: the shield must
    see the final velocity command (VelocityBounds turns a policy's normalized action into it),
    and it can only shrink it, so VelocityBounds' speed bound still holds; VelocityBounds'
    own u[k] stays the command it asked for (before the shield's scaling). So Theorem 2's
    bound on the change per step holds for the asked commands, not for the applied ones λ·u:
    a shield that brakes a robot at full speed changes its command by up to U_j in one step
    (in ``"physics"`` the robot model still bounds the motion's acceleration, and the shield's
    proof rests on that bound, not on Theorem 2).

    Args:
        env: a :class:`~swarm_env.env.SwarmEnv` or a wrapper of one that passes velocity
            commands through.
        margin: m, the free distance always kept, m (default 1e-3).
        reports: add the per-robot reports below to ``infos`` (default True). False leaves
            ``infos`` as the env made them, the same commands, bit for bit: for loops that
            never read the reports (they cost ~3.5 µs a step for 6 robots, the rest of the
            shield ~9 µs; see below); :attr:`last_scale` and :attr:`last_flag` still hold the
            last step's λ and flags.

    Each step adds ``infos[agent]["safety_shield"] = {"intervened": bool, "scale": λ,
    "change": |w − λ·w| (m/s), "infeasible": bool}`` for every robot that acted (``reset``
    adds none); the robots whose command passed unchanged share one such dict per step (as
    they share the env's ``"swarm"`` dict). Observations, rewards and spaces pass through
    unchanged. Directly around the env the per-step work is one compiled call inside the env's
    step (:func:`_shield_parsed`; plain Python without numba, the same numbers) and the
    reports. The call goes through the kernel's compiled entry (``_jit.entry``: no per-call
    type dispatch), and the rule's kernels are compiled without reference counts. Measured in
    the loop (``python -m benchmarks.step_rate --safety-only``, replay without timers, 6
    robots, ``"physics"`` with random actions, which scale ~4–5 of 6 robots a step; an AMD
    EPYC at a 75 µs env step, 2026-12-21; the README's Speed table has later runs on a slower
    moment of that host): ~1 µs for the wrapper and the filter hook, ~8 µs for
    the rule (the filter's Python and :func:`plan_scale`: per robot a sort of its ~11
    constraints, the whole rule ~1.8 times and its term search ~4.5 times), ~3.5–5 µs for the
    reports. A step that scales no robot (97 % of DVC's steps) sets the one shared dict without
    reading the kernel's rows: ~1–2 µs. ``python -m benchmarks.shield_profile`` times the kernel
    and the reports inside the steps and replayed alone on the same inputs: the two agree
    within the rounds' spread, so these costs are the work itself, not caches the env's work
    has cycled (``results/bench/shield_profile.md``).

    Raises:
        ValueError: at construction, a margin that is not > 0 or not below the sensor range,
            a range too short for the braking reserve (both name the values), or a robot
            model that exposes no MotionBound (named).
    """

    def __init__(self, env: ParallelEnv, margin: float = DEFAULT_MARGIN,
                 reports: bool = True) -> None:
        if not isinstance(env, ParallelEnv):
            raise ValueError(f"env must be a PettingZoo ParallelEnv, got {type(env).__name__}")
        base = env.unwrapped
        if not hasattr(base, "readings") or not hasattr(base, "config"):
            raise ValueError(f"env must wrap a swarm_env SwarmEnv, got {type(base).__name__}")
        if not isinstance(reports, bool):
            raise ValueError(f"reports must be True or False, got {reports!r}")
        layer = env
        while layer is not base:  # the shield must see velocity commands, not normalized ones
            if isinstance(layer, VelocityBounds):
                raise ValueError("SafetyShield must sit inside VelocityBounds, "
                                 "VelocityBounds(SafetyShield(env)): got "
                                 "SafetyShield(VelocityBounds(...)), whose actions are "
                                 "normalized, not velocities")
            layer = layer.env
        sensor = next((s for s in getattr(base, "sensors", ()) if isinstance(
            s, SectorRangeSensor)), None)
        if sensor is None:
            raise ValueError("SafetyShield needs the env's SectorRangeSensor (env.sensors has "
                             "none): the sector gaps are its static-body constraints")
        super().__init__(env)
        self.model = SafetyModel.from_env(base, margin)
        self.margin = self.model.margin
        self.reports = reports
        self.radius = float(base.config.robot.radius)
        self._base = base
        self._sensor = sensor  # base.readings: the readings the robots saw this step
        self._arcs = sector_arcs(int(base.config.sensor.n_sectors))
        # the farthest any plan can approach: a constraint with a larger bound never binds
        self._reach = (self.model.max_speed * self.model.dt
                       + self.model.brake_factor * self.model.brake_distance(
                           self.model.max_speed) + 1.0)
        self._params = self.model.params()
        # the kernel's constants in one vector (a compiled call pays per argument)
        self._consts = np.concatenate([self._params, [self.radius, self.margin, self._reach],
                                       self._arcs.ravel()])
        self._agents_seen: list[str] | None = None  # env.agents of the cached index
        self._index = np.zeros(0, dtype=np.int64)
        self._out = np.zeros((0, 5))  # the last step's kernel rows (last_scale, last_flag)
        self._flagged = 0  # how many robots the last step scaled (the kernel's count)
        self._live_seen: list[int] | None = None  # the env's live index of _live_array
        self._live_array = np.zeros(0, dtype=np.int64)
        self._filter = self._scale_parsed  # the bound method, made once
        # shield_parsed_kernel's compiled entry for the env's argument types (_jit.entry),
        # resolved by the first step (None raises the TypeError that resolves it)
        self._kernel: Callable[..., int] | None = None

    @property
    def last_scale(self) -> NDArray[np.float64]:
        """λ per robot of the last shielded step (a copy; 1 where the command passed as given)."""
        return self._out[:, SCALE].copy()

    @property
    def last_flag(self) -> NDArray[np.int64]:
        """The last shielded step's flag per robot: 0 unchanged, 1 scaled, 2 infeasible."""
        return self._out[:, FLAG].astype(np.int64)

    def _run(self, index: NDArray[np.int64], commands: NDArray[np.float64]
             ) -> tuple[int, NDArray[np.float64]]:
        """One kernel call: (flagged or −1, rows λ, flag, sent x, sent y, change)."""
        base = self._base
        out = np.empty((len(index), 5))
        flagged = shield_kernel(commands, index, base.world.positions, base.world.velocities,
                                self._sensor.readings.distance, self._consts, out)
        return flagged, out

    def shield(self, agents: list[str], commands: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """``(scale, flag)`` (see :func:`safe_scale`) for ``commands`` (n, 2) of the live
        ``agents`` in the env's current state."""
        live = self._base.agents
        unknown = [a for a in agents if a not in live]
        if unknown:
            raise KeyError(f"agents {unknown} are not live agents of the env ({live})")
        mapping = self._base.agent_name_mapping
        index = np.array([mapping[a] for a in agents], dtype=np.int64)
        given = np.asarray(commands)
        if given.dtype.kind not in REAL_KINDS or given.shape != (len(index), 2):
            raise ValueError(f"commands must be real numbers of shape ({len(index)}, 2), got "
                             f"{given.dtype} of shape {given.shape}")
        commands = np.ascontiguousarray(given, dtype=np.float64)
        bad = np.flatnonzero(~np.isfinite(commands).all(axis=1))
        if len(bad):
            raise ValueError(f"commands must be finite: the command of {agents[bad[0]]!r} is "
                             f"{commands[bad[0]].tolist()}")
        _, out = self._run(index, commands)
        return out[:, SCALE].copy(), out[:, FLAG].astype(np.int64)

    def _scale_parsed(self, commands: NDArray[np.float64]) -> NDArray[np.float64]:
        """The env's command filter for one step: its parsed (N, 2) commands (zeros for
        robots not live) with each live robot's scaled in place, the kernel's rows kept in
        ``_out`` (one buffer while the live set stays the same: read it before the next step)."""
        base = self._base
        live = base._live_index
        if live is not self._live_seen:  # the env makes a new list when the live set changes
            self._live_array = np.array(live, dtype=np.int64)
            self._live_seen = live
            self._out = np.zeros((len(live), 5))
        world = base.world
        # λ times the command as the env saturates it, written into the scaled robots' rows;
        # the rest stay as parsed
        try:
            self._flagged = self._kernel(commands, self._live_array, world.positions,
                                         world.velocities, self._sensor.readings.distance,
                                         self._consts, self._out)
        except TypeError:  # the first call, or arguments of other types than the entry's
            args = (commands, self._live_array, world.positions, world.velocities,
                    self._sensor.readings.distance, self._consts, self._out)
            self._kernel = _jit.entry(shield_parsed_kernel, *args)
            self._flagged = self._kernel(*args)
        return commands

    def _report(self, infos: dict[str, dict[str, Any]], agents: list[str]) -> None:
        """``infos[a]["safety_shield"]`` for the robots ``agents`` (the rows of ``_out``, in
        order): one dict per scaled robot, one shared by this step's untouched robots."""
        untouched = {"intervened": False, "scale": 1.0, "change": 0.0, "infeasible": False}
        if not self._flagged:  # no robot scaled (most steps of a careful policy): no rows read
            for a in agents:
                infos[a]["safety_shield"] = untouched
            return
        # one row per agent by construction (zip's strict check costs ~0.3 µs a step here)
        for a, (scale, flag, _, _, change) in zip(agents, self._out.tolist()):  # noqa: B905
            infos[a]["safety_shield"] = untouched if flag == 0.0 else {
                "intervened": True, "scale": scale, "change": change, "infeasible": flag > 1.0}

    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[
        dict[str, Any],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Scale each live robot's command to its safe share (class docstring), then step.
        Anything but one finite (2,) command per live agent goes to the env unchanged, which
        names what is wrong."""
        env = self.env
        agents = env.agents
        if env is self._base and agents:
            # directly on the env: the env parses and checks the actions (naming bad input)
            # and the shield scales the parsed commands inside its step (its _command_filter,
            # set for this call only), so the commands cross no second dict: the same
            # commands, bit for bit, as scaling the action dict
            env._command_filter = self._filter
            try:
                result = env.step(actions)
            finally:
                env._command_filter = None
            if self.reports:
                self._report(result[4], agents)
            return result
        if (type(actions) is not dict and not isinstance(actions, Mapping)) or not agents \
                or len(actions) != len(agents):
            return env.step(actions)
        keys = list(actions)
        if keys == agents:
            if agents is not self._agents_seen:  # env.agents is a new list when it changes
                mapping = self._base.agent_name_mapping
                self._index = np.array([mapping[a] for a in agents], dtype=np.int64)
                self._agents_seen = agents
            index = self._index
        elif set(keys) == set(agents):
            mapping = self._base.agent_name_mapping
            index = np.array([mapping[a] for a in keys], dtype=np.int64)
        else:
            return env.step(actions)
        commands = real_array(list(actions.values()))  # the env's check of real numbers
        if commands is None or commands.shape != (len(keys), 2):
            return env.step(actions)  # (strings, complex numbers: the env refuses them)
        flagged, out = self._run(index, commands)
        if flagged < 0:  # a non-finite command
            return env.step(actions)
        self._out = out
        self._flagged = flagged
        # behind another wrapper (directly on the env, the branch above runs instead): λ scales
        # the command as the env saturates it, the rest pass as the float64 values the kernel
        # read (what the env reads), each a row array
        sent = actions if not flagged else dict(zip(keys, out[:, SAFE_X:SAFE_Y + 1],
                                                    strict=True))
        observations, rewards, terminations, truncations, infos = env.step(sent)
        if self.reports:
            infos = {**infos, **{a: dict(infos.get(a, {})) for a in keys}}  # the wrapper's own
            self._report(infos, keys)
        return observations, rewards, terminations, truncations, infos
