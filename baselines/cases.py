"""The evaluated controller cases: Table 1 of Rossides et al. 2021 plus the two PSO baselines.

Table 1 compares seven cases on one course: original RPSO (eq. 9) and adapted RPSO (eq. 38)
with constant coefficients, each at three ratios ``rho = c3/(c1 + c2)`` (c1 = c2, eq. 41), and
adapted RPSO with Dynamic Velocity Control (Section 4.1). The constants come from the guideline
of Section 3.5 with U = 0.9 x 3 m/s = 2.7 m/s, beta = 0.9, Δt = 1, d = 2: A+ = 2.43 m/s²,
c_hat = c1 + c2 + c3 = 1.7183, omega = 0.1, and

========  ===========  ========
rho       c1 = c2      c3
========  ===========  ========
2         0.2864       1.1455
1         0.4296       0.8591
0.5       0.5728       0.5728
========  ===========  ========

The cases are named by rho (``adapted_rpso_rho2`` …), never by Table 1's printed row labels,
because those labels are swapped: the row printed as "c3 ≪ c1 + c2" holds rho = 2 (c3 is the
larger share) and the row printed as "c3 ≫ c1 + c2" holds rho = 0.5. Original RPSO uses the same
constants without sgn. ``pso`` (eq. 2) and ``adapted_pso`` (eq. 13) drop the obstacle term and
split the same c_hat as c1 = c2 = c_hat/2.

:class:`PolicyParams` holds the evaluation's tunables; :func:`make_policy` builds a case's
policy for an env and :func:`table1` lists the constants of every case.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from dataclasses import dataclass, fields
from typing import Any

from baselines.policies import (
    PSO,
    SQUASH_MODES,
    AdaptedPSO,
    AdaptedRPSO,
    AdaptedRPSODVC,
    OriginalRPSO,
)
from swarm_env.policy import Policy
from swarm_env.tuning import from_guideline, rpso_tuning

__all__ = [
    "ALL_CASES",
    "CASE_LABELS",
    "CASE_PARAMS",
    "RHO",
    "TABLE1_CASES",
    "PolicyParams",
    "make_policy",
    "param_readers",
    "params_read",
    "table1",
    "unread_params",
]

TABLE1_CASES: tuple[str, ...] = (
    "original_rpso_rho0.5",
    "original_rpso_rho1",
    "original_rpso_rho2",
    "adapted_rpso_rho0.5",
    "adapted_rpso_rho1",
    "adapted_rpso_rho2",
    "adapted_rpso_dvc",
)
ALL_CASES: tuple[str, ...] = TABLE1_CASES + ("pso", "adapted_pso", "adapted_rpso_dvc_safe")

# rho = c3/(c1 + c2) of the constant RPSO cases.
RHO: dict[str, float] = {
    f"{algo}_rpso_rho{tag}": value
    for algo in ("original", "adapted")
    for tag, value in (("0.5", 0.5), ("1", 1.0), ("2", 2.0))
}

CASE_LABELS: dict[str, str] = {
    "original_rpso_rho0.5": "Original RPSO ρ=0.5",
    "original_rpso_rho1": "Original RPSO ρ=1",
    "original_rpso_rho2": "Original RPSO ρ=2",
    "adapted_rpso_rho0.5": "Adapted RPSO ρ=0.5",
    "adapted_rpso_rho1": "Adapted RPSO ρ=1",
    "adapted_rpso_rho2": "Adapted RPSO ρ=2",
    "adapted_rpso_dvc": "Adapted RPSO + DVC",
    "pso": "PSO",
    "adapted_pso": "Adapted PSO",
    "adapted_rpso_dvc_safe": "Adapted RPSO + safe DVC",
}


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"PolicyParams.{name} must be a real number, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"PolicyParams.{name} must be finite, got {out!r}")
    return out


@dataclass(frozen=True)
class PolicyParams:
    """The tunables shared by the evaluated cases (Table 1's defaults).

    Attributes:
        alpha: DVC's speed margin U = alpha s/Δt (eq. 40), in (0, 1); only DVC uses it.
        beta: in (0, 1]; A+ = beta U/Δt (eq. 33) and omega = 1 - beta (eq. 34).
        gamma: repulsion sensitivity of eq. 11, > 0 (no effect under sgn, which keeps only the
            sign of each component of F_t).
        desired_speed: U in m/s; ``None`` means 0.9 x the robot's max speed (2.7 m/s).
        epsilon: the floor of s in gamma/s, > 0.
        squash: ``"sign"`` (eq. 14) or ``"tanh"`` for the adapted cases.
    """

    alpha: float = 0.9
    beta: float = 0.9
    gamma: float = 1.0
    desired_speed: float | None = None
    epsilon: float = 1e-3
    squash: str = "sign"

    def __post_init__(self) -> None:
        alpha = _number("alpha", self.alpha)
        if not 0.0 < alpha < 1.0:
            raise ValueError(f"PolicyParams.alpha must be in (0, 1) (eq. 40), got {alpha!r}")
        beta = _number("beta", self.beta)
        if not 0.0 < beta <= 1.0:
            raise ValueError(f"PolicyParams.beta must be in (0, 1] (eqs. 33-34), got {beta!r}")
        for name in ("gamma", "epsilon"):
            value = _number(name, getattr(self, name))
            if value <= 0.0:
                raise ValueError(f"PolicyParams.{name} must be > 0, got {value!r}")
            object.__setattr__(self, name, value)
        if self.desired_speed is not None:
            speed = _number("desired_speed", self.desired_speed)
            if speed <= 0.0:
                raise ValueError(f"PolicyParams.desired_speed must be > 0, got {speed!r}")
            object.__setattr__(self, "desired_speed", speed)
        if self.squash not in SQUASH_MODES:
            raise ValueError(
                f"PolicyParams.squash must be one of {SQUASH_MODES}, got {self.squash!r}"
            )
        object.__setattr__(self, "alpha", alpha)
        object.__setattr__(self, "beta", beta)


def _check_case(case: Any) -> str:
    if case not in ALL_CASES:
        raise ValueError(f"unknown case {case!r}; known cases: {', '.join(ALL_CASES)}")
    return str(case)


# Which PolicyParams fields each case reads: the one source of truth. make_policy passes a case
# exactly these fields (so a field left out here never reaches the policy), and
# baselines.evaluate.EvalConfig refuses a non-default field that none of a run's cases reads.
# Model cases (agents.train models, ``--model``) are not here: they read no PolicyParams.
_SPEED = ("desired_speed", "beta")
_REPULSION = ("gamma", "epsilon")
_DVC = ("alpha", "squash", *_REPULSION, *_SPEED)
CASE_PARAMS: dict[str, frozenset[str]] = {
    "pso": frozenset(_SPEED),
    "adapted_pso": frozenset(("squash", *_SPEED)),
    **{case: frozenset((*_REPULSION, *_SPEED)) for case in RHO if case.startswith("original_")},
    **{case: frozenset(("squash", *_REPULSION, *_SPEED)) for case in RHO
       if case.startswith("adapted_")},
    "adapted_rpso_dvc": frozenset(_DVC),
    "adapted_rpso_dvc_safe": frozenset(_DVC),
}
"""The :class:`PolicyParams` fields each case of :data:`ALL_CASES` reads."""


def param_readers(name: str) -> list[str]:
    """The cases of :data:`ALL_CASES` that read the PolicyParams field ``name``, in order."""
    return [case for case in ALL_CASES if name in CASE_PARAMS[case]]


def params_read(case: str, params: PolicyParams) -> frozenset[str]:
    """The fields of ``params`` that can change the commands of ``case``: its
    :data:`CASE_PARAMS` (none for a name outside :data:`ALL_CASES`, such as a model case),
    less ``gamma`` when ``squash="sign"`` squashes the case's repulsion: gamma scales every
    component of F_t (eq. 11) alike and sgn (eq. 14) keeps only their signs."""
    read = CASE_PARAMS.get(case, frozenset())
    if "squash" in read and params.squash == "sign":
        read = read - {"gamma"}
    return read


def unread_params(params: PolicyParams, cases: Iterable[str]) -> list[str]:
    """The fields of ``params`` that differ from their default and that none of ``cases``
    reads (:func:`params_read`; a name outside :data:`ALL_CASES`, a model case, reads none):
    a run would drop them, or run them to no effect.
    """
    default = PolicyParams()
    read: set[str] = set()
    for case in cases:
        read |= params_read(case, params)
    return [f.name for f in fields(PolicyParams)
            if f.name not in read and getattr(params, f.name) != getattr(default, f.name)]


def make_policy(case: str, env: Any, params: PolicyParams | None = None) -> Policy:
    """The policy of ``case`` (one of :data:`ALL_CASES`) for ``env``; its ``name`` is ``case``.

    Layout, Δt, sensor range and max speed are read from the env (or ``env.unwrapped``); the
    policy is unseeded until ``reset(seed)`` (which :func:`swarm_env.policy.rollout` calls).
    The case gets the fields :data:`CASE_PARAMS` lists for it; the others of ``params`` do not
    apply to it (:func:`unread_params` finds those a whole run would drop).
    """
    case = _check_case(case)
    p = PolicyParams() if params is None else params
    if not isinstance(p, PolicyParams):
        raise ValueError(f"params must be a PolicyParams, got {type(p).__name__}")
    kw: dict[str, Any] = {name: getattr(p, name) for name in sorted(CASE_PARAMS[case])}
    kw["name"] = case
    if case == "pso":
        return PSO.from_env(env, **kw)
    if case == "adapted_pso":
        return AdaptedPSO.from_env(env, **kw)
    if case == "adapted_rpso_dvc":
        return AdaptedRPSODVC.from_env(env, **kw)
    if case == "adapted_rpso_dvc_safe":  # DVC scaled to a provably safe share (baselines.safe)
        from baselines.safe import AdaptedRPSODVCSafe

        return AdaptedRPSODVCSafe.from_env(env, **kw)
    if case.startswith("original_"):
        return OriginalRPSO.from_env(env, rho=RHO[case], **kw)
    return AdaptedRPSO.from_env(env, rho=RHO[case], **kw)


def table1(
    params: PolicyParams | None = None, max_speed: float = 3.0, dt: float = 1.0
) -> dict[str, dict[str, float]]:
    """The parameters of every case in :data:`ALL_CASES`, as Table 1 lists them.

    Each entry has ``alpha, beta, gamma, dt, omega, c1, c2, c3, c_hat, rho``. DVC's c1, c2, c3,
    c_hat and rho are recomputed every step, so they read NaN; ``alpha`` is NaN for the other
    cases (they do not use it). ``max_speed`` is the robot's physical max speed (the desired
    speed defaults to 0.9 x it).
    """
    p = PolicyParams() if params is None else params
    speed = 0.9 * max_speed if p.desired_speed is None else p.desired_speed
    nan = math.nan
    out: dict[str, dict[str, float]] = {}
    for case in ALL_CASES:
        row = {"alpha": nan, "beta": p.beta, "gamma": p.gamma, "dt": float(dt)}
        if case in ("adapted_rpso_dvc", "adapted_rpso_dvc_safe"):
            row.update(
                alpha=p.alpha, omega=1.0 - p.beta, c1=nan, c2=nan, c3=nan, c_hat=nan, rho=nan
            )
        else:
            if case in RHO:
                tuning = rpso_tuning(
                    speed, p.beta, dt, RHO[case], dims=2, physical_max_speed=max_speed
                )
                c1, c2, c3 = tuning.coefficients
            else:
                tuning = from_guideline(
                    speed, p.beta, dt, 2, (1.0, 1.0), physical_max_speed=max_speed
                )
                (c1, c2), c3 = tuning.coefficients, 0.0
            row.update(
                omega=tuning.omega, c1=c1, c2=c2, c3=c3, c_hat=tuning.c_hat, rho=c3 / (c1 + c2)
            )
            if case in ("pso", "adapted_pso"):
                row["gamma"] = nan
        out[case] = row
    return out
