r"""Adapted RPSO + DVC with a provably collision-free speed bound (SPEC section 12).

:class:`AdaptedRPSODVCSafe` computes DVC's command (eq. 38 with the coefficients of Section
4.1, exactly :class:`~baselines.policies.AdaptedRPSODVC`) and then scales it, per robot, by the
largest λ in [0, 1] that keeps the robot's *plan* — the env's path over the next step plus the
braking path to rest after it — within half the free distance of every sensor sector:

    for every sector k and every direction n of its 60° arc:
        max(0, max over the plan's step vertices of p·n) + c·E  ≤  (s_k − m)/2

with s_k the sector's free distance (the sensor range R when empty), E the braking length
after the step (0 in ``"ideal"`` mode), c = 2 at Δt = 1 s (``swarm_env.wrappers.brake_factor``)
and m the margin. The rule and its arithmetic are :func:`swarm_env.wrappers.safe_scale`, the
same as :class:`~swarm_env.wrappers.SafetyShield`'s.

Why DVC loses robots and this does not (the mechanisms of SPEC section 12): DVC bounds the
*speed* by α·s1/Δt only approximately (c3 is set from s2, sgn per axis can aim part of the
repulsion at the nearest body, ω carries 10 % of the last command), each robot takes up to α
of the gap for itself (two robots close 2α·s), bodies beyond the range can close more than the
range, and under inertia the robot cannot stop at once. Here the bound is on the *approach*,
applied after everything DVC adds, shared half and half, and includes the braking path.

Proof (the env's rules; the full argument is :class:`~swarm_env.wrappers.SafetyShield`'s):

1. A free distance to a convex body shrinks by at most the approach toward the direction of
   its nearest point (supporting line), and the env's paths are straight between sub-step
   vertices, so the vertices bound the whole step.
2. Every body lies in the sector holding the direction to its nearest point, at a free distance
   ≥ that sector's s_k (the sensor reports the closest; an unreported body is farther; one
   beyond range is more than R away). A static body's gap f shrinks by at most (f − m)/2; two
   robots that both run the rule close at most (f − m)/2 each, since each sees the other (or
   something nearer) in the sector of the direction between them. So every gap stays ≥ m > 0
   — far above the contact test's 1e-9 m slack — and nothing touches.
3. Inertia: after a step that met the rule, every gap is ≥ m + c·E, so braking (the command 0)
   satisfies the rule at the next step; episodes start at rest. So a safe λ always exists.

Assumptions: every robot runs the rule (or stands still); the sensor sees every body within
range and reports the closest per sector without noise; the robots move by the env's velocity
controller (saturation at max speed, max_accel per sub-step) that the rule reproduces; the
margin exceeds float32 rounding of the observations (positions and distances are float32).

What this policy does *not* know: whether a sector's body is a robot or a static obstacle —
the observation does not say — so it gives every body half the gap. Given the body kind *and*
the nearest robot per sector (a sensor field that does not exist yet), static bodies could get
the whole gap, as the shield does with the env's state. ``DVC + SafetyShield`` (evaluated in
``baselines.safety``) is that variant.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from baselines.policies import AdaptedRPSODVC, _env_info
from swarm_env.robots import saturate
from swarm_env.wrappers import SafetyModel, safe_scale, sector_arcs

__all__ = ["AdaptedRPSODVCSafe", "safe_sector_scale"]


def safe_sector_scale(
    model: SafetyModel,
    commands: np.ndarray,
    velocities: np.ndarray,
    distances: np.ndarray,
    share: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """``(scale, flag)`` of :func:`~swarm_env.wrappers.safe_scale` for sector constraints only:
    per sector k the bound ``share · (s_k − m)`` over its arc (``distances``: (n, S), the range
    where the sector is empty). ``share`` 1/2 is the proof's (every body may be a robot)."""
    n, n_sectors = distances.shape
    arcs = sector_arcs(n_sectors)
    cons = np.empty((n, n_sectors, 6))
    cons[:, :, :5] = arcs[None]
    cons[:, :, 5] = share * (distances - model.margin)
    return safe_scale(model, commands, velocities, cons)


class AdaptedRPSODVCSafe(AdaptedRPSODVC):
    """DVC (Section 4.1, eq. 38) whose command is scaled to the safe bound (module docstring).

    Args:
        layout: the env's observation layout.
        model: the env's :class:`~swarm_env.wrappers.SafetyModel` (Δt, dynamics, limits,
            range, margin).
        **dvc: the parameters of :class:`~baselines.policies.AdaptedRPSODVC`.

    ``last_scale`` and ``last_flag`` keep the last call's λ per robot and whether it was
    scaled (1) or had no safe scale (2, not expected; the robot then brakes).
    """

    name: str = "adapted_rpso_dvc_safe"

    def __init__(self, layout: Mapping[str, slice], *, model: SafetyModel, **dvc: Any) -> None:
        super().__init__(layout, **dvc)
        if not isinstance(model, SafetyModel):
            raise ValueError(f"model must be a SafetyModel, got {type(model).__name__}")
        self.model = model
        lay = self.layout
        self._velocity = lay["velocity"]
        self._distance = lay["sector_distance"]
        self._present = lay["sector_present"]
        self.last_scale = np.ones(0)
        self.last_flag = np.zeros(0, dtype=np.int64)

    @classmethod
    def from_env(  # type: ignore[override]
        cls, env: Any, *, desired_speed: float | None = None, margin: float = 1e-3,
        **params: Any,
    ) -> AdaptedRPSODVCSafe:
        """Build from the env (layout, Δt, range, max speed, dynamics, max_accel)."""
        info = _env_info(env)
        base = AdaptedRPSODVC.from_env(env, desired_speed=desired_speed, **params)
        kw: dict[str, Any] = {
            "dt": base.dt, "alpha": base.alpha, "beta": base.beta,
            "desired_speed": base.desired_speed, "gamma": base.gamma,
            "epsilon": base.epsilon, "squash": base.squash, "tanh_scale": base.tanh_scale,
            "sensor_range": info.sensor_range, "name": params.get("name"),
        }
        return cls(info.layout, model=SafetyModel.from_env(env, margin), **kw)

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        """(n, obs_dim) observations → (n, 2) safe commands (DVC's, scaled)."""
        commands = super().__call__(observations)
        obs = np.asarray(observations, dtype=np.float64)
        distance = np.where(obs[:, self._present] > 0.5, obs[:, self._distance],
                            self.model.sensor_range)
        scale, flag = safe_sector_scale(self.model, commands, obs[:, self._velocity], distance)
        self.last_scale, self.last_flag = scale, flag
        return saturate(commands, self.model.max_speed) * scale[:, None]
