"""PettingZoo wrappers for :class:`~swarm_env.env.SwarmEnv`.

:class:`VelocityBounds` makes every command sent to the env obey the speed, acceleration and
deceleration bounds that Rossides et al. (2021) derive for the adapted PSO (Section 3.3.3,
Appendix A), whatever the policy outputs. The formulas come from :mod:`swarm_env.tuning`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper

from swarm_env.tuning import Tuning, from_guideline

__all__ = ["VelocityBounds"]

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
        centre = self._omega * u
        low = np.maximum(centre - self._c_hat, -self._u_j)
        high = np.minimum(centre + self._c_hat, self._u_j)
        return low, high

    def _parse(self, agent: str, action: Any) -> NDArray[np.float64]:
        try:
            value = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action for {agent!r} is not numeric: {action!r}") from None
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
        u_prev = self._u[agent]
        if self.mode == "pso":
            a = np.clip(value, -1.0, 1.0)
            clipped = bool(np.any(a != value))
            command = self._omega * u_prev + self._c_hat * a  # eq. 17, bounded form
        else:
            low, high = self._box(u_prev)
            command = np.clip(value, low, high)
            clipped = bool(np.any(command != value))
        # Theorem 1 makes this a no-op in exact arithmetic; it absorbs rounding.
        command = np.clip(command, -self._u_j, self._u_j)
        return command, clipped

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
