r"""Adapted RPSO + DVC with a provably collision-free speed bound (SPEC section 12).

:class:`AdaptedRPSODVCSafe` computes DVC's command (eq. 38 with the coefficients of Section
4.1, exactly :class:`~baselines.policies.AdaptedRPSODVC`) and then scales it, per robot, by the
largest λ in [0, 1] that keeps the robot's *plan* — the robot model's path over the next step
plus the braking path to rest after it — within its share of the free distance of every
sensor sector:

    for every sector k, every direction n of its 60° arc and each of its constraints (b, c):
        max(0, max over the plan's step vertices of p·n) + c·E  ≤  b

    with the sensor's robot field (``robot_ranges=True``), two constraints per sector:
        (s_k − m, 1)          the whole gap to any body, braking factor 1 (a static body's)
        ((r_k − m)/2, c_r)    half the gap to the closest active robot, the robots' factor
    without it, one:
        ((s_k − m)/2, c_r)    every body may be a robot

with s_k the sector's free distance to its closest body (the sensor range R when empty), r_k
the free distance to its closest *active* robot (``sector_robot_distance``; R when none), E the
braking length after the step (0 in ``"ideal"`` mode), c_r = 2 at Δt = 1 s
(``swarm_env.wrappers.brake_factor``), 1 = ``swarm_env.wrappers.STATIC_FACTOR`` and m the
margin. So a static body (obstacle, wall, disabled robot) gets its whole gap and needs only
its own braking length in reserve, a robot half of the gap, an empty sector half the range. (In
``"ideal"`` mode the two constraints of a sector give exactly the old single bound
min(s_k − m, (r_k − m)/2): the same λ bit for bit.) The
rule's arithmetic is :func:`swarm_env.wrappers.plan_scale_kernel`, the same as
:class:`~swarm_env.wrappers.SafetyShield`'s, and the plan comes from the robot model's
:class:`~swarm_env.robots.MotionBound` the same way.

Why DVC loses robots and this does not (the mechanisms of SPEC section 12): DVC bounds the
*speed* by α·s1/Δt only approximately (c3 is set from s2, sgn per axis can aim part of the
repulsion at the nearest body, ω carries 10 % of the last command), each robot takes up to α
of the gap for itself (two robots close 2α·s), bodies beyond the range can close more than the
range, and under inertia the robot cannot stop at once. Here the bound is on the *approach*,
applied after everything DVC adds, shared half and half between robots, and includes the
braking path.

Proof (the env's rules; the full argument is :class:`~swarm_env.wrappers.SafetyShield`'s):

1. A free distance to a convex body shrinks by at most the approach toward the direction of
   its nearest point (supporting line), and the env's paths are straight between sub-step
   vertices, so the vertices bound the whole step.
2. Every body lies in the sector k holding the direction to its nearest point. A static body
   there is at a free distance f ≥ s_k (the sensor reports the closest body of any kind), so
   its gap shrinks by at most s_k − m − E ≤ f − m − E. An active robot j there is at
   f_ij ≥ r_k (the robot field reports the closest active robot), so robot i approaches it by
   at most (r_k − m)/2 − c_r·E ≤ (f_ij − m)/2 − c_r·E, and j, which runs the rule and sees i (or a
   nearer robot) in the opposite sector, as much: together at most f_ij − m. A robot beyond
   the range reads as none (r_k = R < f_ij): the same holds with R. Without the robot field
   every body may be a robot, so every body gets half. Every gap stays ≥ m > 0 — far above
   the contact test's 1e-9 m slack — and nothing touches.
3. Inertia: after a step that met the rule every static gap is ≥ m + E and every robot pair's
   ≥ m + c_r·(E_i + E_j). Braking (the command 0) follows the rest of the old braking path, so
   its rule value with factor c is at most E + (c − 1)ρE (ρ: the fraction of a braking length
   left after a step): ≤ E for c = 1, which the static constraint allows, and ≤ c_r·E/2 for
   c_r = 2(1 − ρ)/(1 − 2ρ), which the robot constraint allows (the robots share the pair's
   reserve). Without the robot field every gap is ≥ m + c_r·E and the half share holds the
   same way. Episodes start at rest, so a safe λ exists at every step (up to the rounding
   slack of :class:`~swarm_env.wrappers.SafetyShield`'s step 3, and the float32 rounding of the
   observations, which the margin absorbs: a brake the rounded readings call infeasible is
   still taken, λ = 0, flag 2).

Assumptions (each needed): every active robot runs the rule (or stands still); the sensor sees
every body within range and reports, per sector, the closest body and (with the robot field)
the closest active robot, exactly — no noise, no dropout; static bodies do not move (disabled
robots are frozen where they stopped); the robots move as their robot model's MotionBound
states (saturation at max speed, velocity change ≤ max_accel·h per sub-step toward the
command); the margin exceeds float32 rounding of the observations (positions, velocities and
distances are float32). Sensor noise, a robot whose motion differs from its MotionBound (the
force models ``mecanum`` and ``diff_drive`` expose none: the policy then *assumes* the holonomic
bound of the same limits, which the proof does not cover) or a robot that ignores the rule
breaks it (``python -m baselines.safety`` measures how much).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from baselines.policies import AdaptedRPSODVC, _desired_speed, _env_info
from swarm_env import _jit
from swarm_env.robots.base import saturated_command, saturated_command_kernel
from swarm_env.wrappers import (
    DEFAULT_MARGIN,
    MIN_ROOM,
    STATIC_FACTOR,
    SafetyModel,
    plan_scale,
    plan_scale_kernel,
    safe_scale,
    sector_arcs,
)

__all__ = ["ROBOT_FIELD", "AdaptedRPSODVCSafe", "safe_sector_scale"]

ROBOT_FIELD = "sector_robot_distance"  # the sensor field that tells robots from static bodies
# m: how far below its margin a gap the rule kept may read, the observations being float32
# (a distance of up to the range rounds by ~1e-7 m, and the plan's float32 velocities move
# it by as much): 1,000 times less than the default margin
OBSERVATION_ROUNDING = 1e-6


def _reading_bound(bound):  # noqa: ANN001, ANN202
    """A constraint's bound from float32 readings. One within :data:`OBSERVATION_ROUNDING`
    below 0, or above 0 by less than :data:`~swarm_env.wrappers.MIN_ROOM` (a gap the rule
    kept at its margin, read rounded), is ``MIN_ROOM``: the robot may hold or move away (it
    was refused every command, for good, in ``"ideal"`` mode, and braked to rest for as
    long as the gap stayed in ``"physics"``), and approaches by at most 2e-12 m, which the
    margin absorbs as it absorbs the rounding. A bound further below 0 stays: the rule
    refuses it (flag 2)."""
    return MIN_ROOM if -OBSERVATION_ROUNDING <= bound < MIN_ROOM else bound


def safe_sector_scale(
    model: SafetyModel,
    commands: np.ndarray,
    velocities: np.ndarray,
    distances: np.ndarray,
    share: float = 0.5,
    robot_distances: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(scale, flag)`` of :func:`~swarm_env.wrappers.safe_scale` for sector constraints only
    (``distances``: (n, S), the range where the sector is empty): per sector k the bound
    ``share · (s_k − m)`` over its arc with the model's brake factor (``share`` 1/2 is the
    proof's when every body may be a robot), or, given ``robot_distances`` (n, S) (the closest
    active robot per sector, the range where none), two constraints per sector: ``s_k − m``
    with :data:`~swarm_env.wrappers.STATIC_FACTOR` and ``(r_k − m)/2`` with the brake
    factor."""
    n, n_sectors = distances.shape
    arcs = sector_arcs(n_sectors)
    if robot_distances is None:
        cons = np.empty((n, n_sectors, 7))
        cons[:, :, :5] = arcs[None]
        cons[:, :, 5] = share * (distances - model.margin)
        cons[:, :, 6] = model.brake_factor
    else:
        cons = np.empty((n, 2 * n_sectors, 7))
        cons[:, :, :5] = np.concatenate([arcs, arcs])[None]
        cons[:, :n_sectors, 5] = distances - model.margin
        cons[:, :n_sectors, 6] = STATIC_FACTOR
        cons[:, n_sectors:, 5] = 0.5 * (robot_distances - model.margin)
        cons[:, n_sectors:, 6] = model.brake_factor
    cons[:, :, 5] = np.vectorize(_reading_bound, otypes=[float])(cons[:, :, 5])
    return safe_scale(model, commands, velocities, cons)


def _safe_dvc(obs, commands, index, consts, out, info):  # noqa: ANN001, ANN202
    """The safe scaling of DVC's ``commands`` from the observation rows: per robot its sector
    constraints (module docstring: with the robot field two per sector, the static one with
    braking factor STATIC_FACTOR and the robot one with the model's brake factor; without it
    one, half the gap, with the brake factor), its λ and flag (``plan_scale``: ``info[i]`` =
    (λ, flag)) and the command it sends, ``out[i]`` = saturate(w)·λ (the env's saturation,
    :func:`~swarm_env.robots.base.saturated_command`). ``index``: the layout starts of
    velocity, sector_distance, sector_present, the robot field (−1: none) and S; ``consts``:
    the rule's 7 params, range R, margin m, then the S arcs (5 values each)."""
    i_v, i_s, i_p, i_r, n_sectors = index[0], index[1], index[2], index[3], index[4]
    params = consts[:7]
    sensor_range = consts[7]
    margin = consts[8]
    factor = params[5]
    max_speed = params[6]
    # two constraints per sector with the robot field, except in the kinematic limit (E = 0,
    # the factors do not matter): there one, min(s − m, (r − m)/2), the same λ bit for bit
    split = i_r >= 0 and params[1] <= 0.5
    n_cons = 2 * n_sectors if split else n_sectors
    cons = np.empty((n_cons, 7))
    sb = np.empty(n_cons)
    order = np.empty(2 * n_cons, dtype=np.int64)
    work = np.empty(2 * int(params[2]))
    for c in range(n_cons):
        k = c % n_sectors
        for q in range(5):
            cons[c, q] = consts[9 + 5 * k + q]
        cons[c, 6] = STATIC_FACTOR if c < n_sectors and split else factor
    for i in range(obs.shape[0]):
        for k in range(n_sectors):
            s = obs[i, i_s + k] if obs[i, i_p + k] > 0.5 else sensor_range
            if split:
                cons[k, 5] = _reading_bound(s - margin)
                cons[n_sectors + k, 5] = _reading_bound(0.5 * (obs[i, i_r + k] - margin))
            elif i_r >= 0:
                cons[k, 5] = _reading_bound(min(s - margin, 0.5 * (obs[i, i_r + k] - margin)))
            else:
                cons[k, 5] = _reading_bound(0.5 * (s - margin))
        x = commands[i, 0]
        y = commands[i, 1]
        lam, f = plan_scale(x, y, obs[i, i_v], obs[i, i_v + 1], cons, n_cons, params, sb,
                            order, work)
        info[i, 0] = lam
        info[i, 1] = f
        sx, sy, _ = saturated_command(x, y, max_speed)  # the env's saturation
        out[i, 0] = sx * lam
        out[i, 1] = sy * lam


# compiled with the rule's compiled copy; the plain function above calls the plain rule
_safe_dvc_kernel = _jit.compile_with(_safe_dvc, plan_scale=plan_scale_kernel,
                                     saturated_command=saturated_command_kernel,
                                     _reading_bound=_jit.jit(_reading_bound, inline=True))


class AdaptedRPSODVCSafe(AdaptedRPSODVC):
    """DVC (Section 4.1, eq. 38) whose command is scaled to the safe bound (module docstring).

    Args:
        layout: the env's observation layout; with the field ``sector_robot_distance``
            (``robot_ranges=True``) static bodies get their whole gap, else every body half.
        model: the env's :class:`~swarm_env.wrappers.SafetyModel` (Δt, motion bound, range,
            margin).
        **dvc: the parameters of :class:`~baselines.policies.AdaptedRPSODVC`.

    ``last_scale`` and ``last_flag`` keep the last call's λ per robot and whether it was
    scaled (1) or had no safe scale (2, not expected; the robot then brakes). The safe
    scaling is one compiled call (plain Python without numba, the same numbers).
    """

    name: str = "adapted_rpso_dvc_safe"

    def __init__(self, layout: Mapping[str, slice], *, model: SafetyModel, **dvc: Any) -> None:
        super().__init__(layout, **dvc)
        if not isinstance(model, SafetyModel):
            raise ValueError(f"model must be a SafetyModel, got {type(model).__name__}")
        self.model = model
        lay = self.layout
        robot = lay.get(ROBOT_FIELD)
        if robot is not None and robot.stop - robot.start != self.n_sectors:
            raise ValueError(f"layout field {ROBOT_FIELD!r} must have {self.n_sectors} values "
                             f"(one per sector), got {robot.stop - robot.start}")
        self.robot_ranges = robot is not None
        self._index = np.array([lay["velocity"].start, lay["sector_distance"].start,
                                lay["sector_present"].start,
                                -1 if robot is None else robot.start, self.n_sectors],
                               dtype=np.int64)
        # the kernel's constants in one vector (a compiled call pays per argument)
        self._consts = np.concatenate([model.params(), [model.sensor_range, model.margin],
                                       sector_arcs(self.n_sectors).ravel()])
        self.last_scale = np.ones(0)
        self.last_flag = np.zeros(0, dtype=np.int64)

    @classmethod
    def from_env(  # type: ignore[override]
        cls, env: Any, *, desired_speed: float | None = None, margin: float = DEFAULT_MARGIN,
        **params: Any,
    ) -> AdaptedRPSODVCSafe:
        """Build from the env (layout, Δt, range, max speed, the robot model's motion bound;
        a model without one gets the holonomic bound of its limits, assumed)."""
        info = _env_info(env)
        # DVC's own keywords as AdaptedRPSODVC.from_env resolves them (``seed``, an explicit
        # ``sensor_range`` and ``name`` included): the safe rule's range is the model's, the
        # env's sensor (SafetyModel), whatever DVC's empty-sector distance is told
        kw: dict[str, Any] = {"dt": info.dt,
                              "desired_speed": _desired_speed(desired_speed, info.max_speed),
                              "sensor_range": info.sensor_range, **params}
        model = SafetyModel.from_env(env, margin, assume_holonomic=True)
        return cls(info.layout, model=model, **kw)

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        """(n, obs_dim) observations → (n, 2) safe commands (DVC's, scaled)."""
        commands = super().__call__(observations)
        obs = np.ascontiguousarray(observations, dtype=np.float64)
        n = obs.shape[0]
        out = np.empty((n, 2))
        info = np.empty((n, 2))
        (_safe_dvc_kernel or _safe_dvc)(obs, np.ascontiguousarray(commands, dtype=np.float64),
                                        self._index, self._consts, out, info)
        self.last_scale, self.last_flag = info[:, 0], info[:, 1].astype(np.int64)
        return out
