"""Scripted PSO-family swarm controllers (Rossides, Metcalfe & Hunter 2021, Sections 2-4).

Every policy here follows :class:`swarm_env.policy.Policy`: an ``(n, obs_dim)`` batch of
observations in (one row per live robot), an ``(n, 2)`` batch of world-frame velocity commands
out. A command depends on the observation rows and on the policy's own
``numpy.random.Generator`` only, so an episode is reproducible from its seed. The rows are read
through the env's observation layout (``env.obs_layout``):

=========  =================================  ===================================================
symbol     layout entry                       meaning
=========  =================================  ===================================================
x          ``position``                       the robot's position x[k]
u          ``last_command``                   u[k], the previous command as the env applied it
y          ``personal_best``                  the robot's best position so far (eq. 4)
y_g        ``global_best``                    the swarm's best position (eq. 5)
s          ``sector_distance``                free distance per sector (the range if empty)
dirs       ``sector_direction`` (S, 2)        unit vector from the robot toward the body
present    ``sector_present`` > 0.5           whether the sector holds a body in range
=========  =================================  ===================================================

The controllers
---------------
* :class:`PSO` — eq. 2, ``u <- w u + c1 r1∘(y - x) + c2 r2∘(y_g - x)``.
* :class:`AdaptedPSO` — eq. 13, each attraction term through sgn (eq. 14), so that each term is
  bounded by its coefficient.
* :class:`OriginalRPSO` — eq. 9, eq. 2 plus the repulsion ``c3 r3∘F_t`` (eqs. 10-11).
* :class:`AdaptedRPSO` — eq. 38, eq. 9 with every term through sgn (or a tanh, the smooth
  alternative the paper mentions after eq. 14).
* :class:`AdaptedRPSODVC` — eq. 38 with per-robot, per-step coefficients from Dynamic Velocity
  Control (Section 4.1, :func:`dvc_coefficients`).

The repulsion (eqs. 10-11, :func:`repulsion`) sums ``gamma/s_p`` times the unit vector from
body p toward the robot over the sectors that hold a body; ``s_p`` is floored at ``epsilon``.
Since sgn only keeps each component's sign, ``gamma`` has no effect on the sgn-squashed
controllers; it matters for :class:`OriginalRPSO` and for ``squash="tanh"``.

Random numbers: every call draws ``rng.random((3, n, 2))`` once — r1, r2 and r3 in that order,
fresh per component, robot and step (eq. 3), even for the controllers that use only two of
them. ``reset(seed)`` re-creates the generator as the policy stream of the episode seed
(:func:`swarm_env.streams.policy_generator`), so an env and a policy reset with the same seed
draw independent numbers; ``reset(None)`` gives an unseeded one.

The commands are not saturated here: the env limits every command to the robot's physical
speed by magnitude and feeds the saturated value back as next step's ``last_command`` (which
matters for :class:`OriginalRPSO`, whose raw command is unbounded).

Defaults: the constructors default to Table 1's parameters (U = 2.7 m/s = 0.9 x 3 m/s,
beta = 0.9, so omega = 0.1 and c_hat = 1.7183; rho = c3/(c1 + c2) = 1 for the RPSO variants).
``from_env`` derives them from the env instead: ``desired_speed`` (default 0.9 x the robot's
max speed), ``beta`` and, for the RPSO variants, ``rho`` go through
:func:`swarm_env.tuning.rpso_tuning` (the guideline of Section 3.5, eqs. 31-34 and 37).
That is the guideline's inversion without its robot checks (step 2: U within the robot's
speed; step 3: A+ = βU/Δt and |A−| = 2A+ within its acceleration): a tuning the robot cannot
follow (e.g. β = 0.9 at Δt = 0.5 s, |A−| = 9.72 > 5 m/s²) is built and runs as tuned, the
robot model saturating what it cannot do, as the Δt study's fixed-β rows do on purpose.
:class:`~swarm_env.wrappers.VelocityBounds` and ``python -m swarm_env.tuning
--physical-max-speed S --physical-max-accel A`` run the checks (a GuidelineError names the
failing step).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_env import _jit, streams
from swarm_env.tuning import from_guideline, rpso_tuning

__all__ = [
    "SQUASH_MODES",
    "AdaptedPSO",
    "AdaptedRPSO",
    "AdaptedRPSODVC",
    "OriginalRPSO",
    "PSO",
    "SwarmObservation",
    "dvc_coefficients",
    "parse_observations",
    "repulsion",
    "squash",
]

SQUASH_MODES: tuple[str, ...] = ("sign", "tanh")

# Table 1's settings (Section 5.1): U = 0.9 x 3 m/s, beta = 0.9, dt = 1, d = 2.
DEFAULT_DESIRED_SPEED = 2.7
DEFAULT_BETA = 0.9
DEFAULT_ALPHA = 0.9
DEFAULT_GAMMA = 1.0
DEFAULT_EPSILON = 1e-3
DEFAULT_SPEED_FRACTION = 0.9  # desired speed = this x the robot's physical max speed

_PSO_TUNING = from_guideline(DEFAULT_DESIRED_SPEED, DEFAULT_BETA, 1.0, 2)  # ratios (1, 1)
_RPSO_TUNING = rpso_tuning(DEFAULT_DESIRED_SPEED, DEFAULT_BETA, 1.0, 1.0, 2)  # rho = 1
DEFAULT_OMEGA = _PSO_TUNING.omega  # 0.1
PSO_C = _PSO_TUNING.coefficients[0]  # c1 = c2 = 0.8591
RPSO_C12 = _RPSO_TUNING.coefficients[0]  # c1 = c2 = 0.4296
RPSO_C3 = _RPSO_TUNING.coefficients[2]  # c3 = 0.8591

_REQUIRED = (
    "position",
    "last_command",
    "personal_best",
    "global_best",
    "sector_distance",
    "sector_direction",
    "sector_present",
)


# --------------------------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------------------------


def _real(name: str, value: Any) -> float:
    if isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {out!r}")
    return out


def _positive(name: str, value: Any) -> float:
    out = _real(name, value)
    if out <= 0.0:
        raise ValueError(f"{name} must be > 0, got {out!r}")
    return out


def _nonnegative(name: str, value: Any) -> float:
    out = _real(name, value)
    if out < 0.0:
        raise ValueError(f"{name} must be >= 0, got {out!r}")
    return out


def _check_alpha(value: Any) -> float:
    out = _real("alpha", value)
    if not 0.0 < out < 1.0:
        raise ValueError(f"alpha must be in (0, 1) (eq. 40), got {out!r}")
    return out


def _check_beta(value: Any) -> float:
    out = _real("beta", value)
    if not 0.0 < out <= 1.0:
        raise ValueError(f"beta must be in (0, 1] (eqs. 33-34), got {out!r}")
    return out


def _check_dims(value: Any) -> int:
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"dims must be an integer >= 1, got {value!r}")
    return int(value)


def _check_squash(mode: Any, scale: Any) -> tuple[str, float]:
    if mode not in SQUASH_MODES:
        raise ValueError(f"squash must be one of {SQUASH_MODES}, got {mode!r}")
    return str(mode), _positive("tanh_scale", scale)


# --------------------------------------------------------------------------------------------
# Pure building blocks
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SwarmObservation:
    """The fields a PSO-family controller reads from a batch of n observation rows (float64).

    Attributes:
        x, u, y, y_g: (n, 2) position, last command u[k], personal and global best.
        s: (n, S) free distance per sector. dirs: (n, S, 2) unit vectors robot → body.
        present: (n, S) bool, the sector holds a body within range.
    """

    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    y_g: np.ndarray
    s: np.ndarray
    dirs: np.ndarray
    present: np.ndarray


def _check_layout(layout: Any) -> tuple[dict[str, slice], int, int]:
    """Validate an observation layout; return it (as a dict), the sector count and obs_dim."""
    if not isinstance(layout, Mapping):
        raise ValueError(f"layout must be a mapping name -> slice, got {type(layout).__name__}")
    missing = [k for k in _REQUIRED if k not in layout]
    if missing:
        raise ValueError(f"layout lacks the entries {missing} (use env.obs_layout)")
    lay = dict(layout)
    sizes = {}
    for key in _REQUIRED:
        sl = lay[key]
        if (
            not isinstance(sl, slice)
            or sl.start is None
            or sl.stop is None
            or sl.step not in (None, 1)
        ):
            raise ValueError(f"layout[{key!r}] must be a slice with start and stop, got {sl!r}")
        sizes[key] = sl.stop - sl.start
    for key in ("position", "last_command", "personal_best", "global_best"):
        if sizes[key] != 2:
            raise ValueError(f"layout[{key!r}] must span 2 entries, spans {sizes[key]}")
    n_sectors = sizes["sector_distance"]
    if n_sectors < 1:
        raise ValueError("layout['sector_distance'] must span at least 1 entry")
    if sizes["sector_direction"] != 2 * n_sectors or sizes["sector_present"] != n_sectors:
        raise ValueError(
            f"layout sector blocks disagree: sector_distance spans {n_sectors}, "
            f"sector_direction {sizes['sector_direction']} (expected {2 * n_sectors}), "
            f"sector_present {sizes['sector_present']} (expected {n_sectors})"
        )
    obs_dim = max(sl.stop for sl in lay.values() if isinstance(sl, slice) and sl.stop is not None)
    return lay, n_sectors, obs_dim


def parse_observations(observations: Any, layout: Mapping[str, slice]) -> SwarmObservation:
    """Split an (n, obs_dim) batch into the fields of :class:`SwarmObservation`."""
    lay, n_sectors, obs_dim = _check_layout(layout)
    return _parse(observations, lay, n_sectors, obs_dim)


def _parse(observations: Any, lay: dict[str, slice], n_sectors: int,
           obs_dim: int) -> SwarmObservation:
    """:func:`parse_observations` for a layout already checked (the per-step path)."""
    obs = np.asarray(observations, dtype=np.float64)
    if obs.ndim != 2 or obs.shape[1] != obs_dim:
        raise ValueError(
            f"observations must have shape (n, {obs_dim}) for this layout, got {obs.shape}"
        )
    if not np.isfinite(obs).all():
        raise ValueError("observations must be finite")
    n = obs.shape[0]
    return SwarmObservation(
        x=obs[:, lay["position"]],
        u=obs[:, lay["last_command"]],
        y=obs[:, lay["personal_best"]],
        y_g=obs[:, lay["global_best"]],
        s=obs[:, lay["sector_distance"]],
        dirs=obs[:, lay["sector_direction"]].reshape(n, n_sectors, 2),
        present=obs[:, lay["sector_present"]] > 0.5,
    )


def repulsion(
    s: np.ndarray,
    dirs: np.ndarray,
    present: np.ndarray,
    gamma: float = DEFAULT_GAMMA,
    epsilon: float = DEFAULT_EPSILON,
) -> np.ndarray:
    """The total virtual force F_t (eqs. 10-11) per robot, shape (n, 2).

    ``F_t = sum_p gamma/max(s_p, epsilon) (-dirs_p)`` over the sectors with ``present``; the
    unit vector ``-dirs_p`` points from body p toward the robot, which is eq. 11's
    ``(x_r - x_p)/|x_r - x_p|`` for a circle (the sensor's direction goes to the body's nearest
    point, i.e. its centre for a circle and the perpendicular foot for a wall). Empty sectors
    add nothing. ``s``: (n, S); ``dirs``: (n, S, 2); ``present``: (n, S) bool.
    """
    g = _positive("gamma", gamma)
    eps = _positive("epsilon", epsilon)
    s = np.asarray(s, dtype=np.float64)
    dirs = np.asarray(dirs, dtype=np.float64)
    present = np.asarray(present, dtype=bool)
    if s.ndim != 2 or dirs.shape != s.shape + (2,) or present.shape != s.shape:
        raise ValueError(
            f"repulsion needs s (n, S), dirs (n, S, 2), present (n, S); got {s.shape}, "
            f"{dirs.shape}, {present.shape}"
        )
    return _repulsion(s, dirs, present, g, eps)


def _repulsion(s: np.ndarray, dirs: np.ndarray, present: np.ndarray, g: float,
               eps: float) -> np.ndarray:
    """:func:`repulsion` for checked arguments (the per-step path)."""
    weight = np.where(present, g / np.maximum(s, eps), 0.0)
    return -(weight[..., None] * dirs).sum(axis=1)


def squash(z: np.ndarray, mode: str = "sign", scale: float = 1.0) -> np.ndarray:
    """The bounding function of eqs. 13/38: ``sgn`` (eq. 14, sgn(0) = 0) or ``tanh(z/scale)``."""
    mode, scale = _check_squash(mode, scale)
    return _squash(z, mode, scale)


def _squash(z: np.ndarray, mode: str, scale: float) -> np.ndarray:
    """:func:`squash` for checked arguments (the per-step path)."""
    if mode == "sign":
        return np.sign(z)
    return np.tanh(np.asarray(z, dtype=np.float64) / scale)


def dvc_coefficients(
    s: np.ndarray,
    alpha: float = DEFAULT_ALPHA,
    beta: float = DEFAULT_BETA,
    dt: float = 1.0,
    desired_speed: float = DEFAULT_DESIRED_SPEED,
    dims: int = 2,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Dynamic Velocity Control (Section 4.1): per-robot ``(omega, c1, c2, c3)`` from ``s``.

    ``s`` has shape (n, S) (or (..., S)): each robot's sector distances, sorted or not (an empty
    sector must already read the sensor range). With s1 <= s2 the two smallest:

    * Step 1: ``U1 = min(alpha max(s1, 0)/dt, desired_speed)`` (eqs. 39-40),
      ``A+ = beta U1/dt`` (eq. 33), ``c_hat1 = A+ dt/sqrt(d)`` (eq. 31), ``c1 = c2 = c_hat1/2``
      (eq. 41);
    * Step 2: the same with s2 gives ``c_hat2``, and ``c3 = c_hat2 - c1 - c2`` (eq. 37);
    * Step 3: ``omega = 1 - beta`` (eq. 34).

    So ``c1 + c2 + c3 = c_hat2``: one step's attraction alone cannot carry the robot past
    ``alpha s1`` and the whole update not past ``alpha s2`` (from rest). ``s1 = s2`` gives
    ``c3 = 0`` (equidistant bodies: no repulsion), ``s1 <= 0`` gives ``c1 = c2 = 0``, and a
    robot with every sector at the range (an empty neighbourhood, with ``alpha x range >=
    desired_speed``) runs as the adapted PSO at ``desired_speed``. With a single sector,
    ``s2 = s1``. Returns four arrays of shape ``s.shape[:-1]``.
    """
    a = _check_alpha(alpha)
    b = _check_beta(beta)
    t = _positive("dt", dt)
    speed = _positive("desired_speed", desired_speed)
    d = _check_dims(dims)
    arr = np.asarray(s, dtype=np.float64)
    if arr.ndim < 1 or arr.shape[-1] < 1:
        raise ValueError(f"s must have shape (n, S) with S >= 1, got {arr.shape}")
    if np.isnan(arr).any():
        raise ValueError("s must not contain NaN")
    return _dvc_coefficients(arr, a, b, t, speed, d)


def _dvc_coefficients(arr: np.ndarray, a: float, b: float, t: float, speed: float,
                      d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`dvc_coefficients` for checked arguments (the per-step path)."""
    if arr.shape[-1] > 1:
        two = np.partition(arr, 1, axis=-1)[..., :2]  # s1, s2: the two smallest, ascending
    else:
        two = np.concatenate([arr, arr], axis=-1)
    # Steps 1 and 2 at once on (s1, s2): eqs. 39-40 (capped), 33, then 31.
    u = np.minimum(a * np.maximum(two, 0.0) / t, speed)
    c_hat = b * u / t * t / math.sqrt(d)
    c1 = c_hat[..., 0] / 2.0
    c2 = c1.copy()
    c3 = np.maximum(c_hat[..., 1] - c1 - c2, 0.0)  # >= 0 up to rounding, since s2 >= s1
    omega = np.full(c1.shape, 1.0 - b)
    return omega, c1, c2, c3


# --------------------------------------------------------------------------------------------
# Policies
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _EnvInfo:
    layout: dict[str, slice]
    dt: float
    max_speed: float
    sensor_range: float
    n_sectors: int


def _env_info(env: Any) -> _EnvInfo:
    base = getattr(env, "unwrapped", env)
    try:
        info = _EnvInfo(
            layout=dict(base.obs_layout),
            dt=float(base.dt),
            max_speed=float(base.config.robot.max_speed),
            sensor_range=float(base.config.sensor.range),
            n_sectors=int(base.config.sensor.n_sectors),
        )
    except AttributeError as err:
        raise ValueError(f"env must be a swarm_env SwarmEnv or a wrapper of one: {err}") from None
    _, n_sectors, _ = _check_layout(info.layout)
    if n_sectors != info.n_sectors:
        raise ValueError(
            f"env.obs_layout has {n_sectors} sectors but config.sensor.n_sectors is "
            f"{info.n_sectors}"
        )
    return info


def _desired_speed(desired_speed: float | None, max_speed: float) -> float:
    """``desired_speed`` or, if None, 0.9 x the physical max speed; never above the latter."""
    if desired_speed is None:
        return DEFAULT_SPEED_FRACTION * max_speed
    speed = _positive("desired_speed", desired_speed)
    if speed > max_speed * (1.0 + 1e-12):
        raise ValueError(
            f"desired_speed = {speed!r} exceeds the robot's max speed {max_speed!r} "
            "(guideline step 2)"
        )
    return speed


def _draw(rng: np.random.Generator, n: int) -> np.ndarray:
    """One step's r1, r2, r3 (eq. 3) for n robots: ``rng.random((3, n, 2))``."""
    r = np.asarray(rng.random((3, n, 2)), dtype=np.float64)
    if r.shape != (3, n, 2):
        raise ValueError(f"rng.random((3, {n}, 2)) returned shape {r.shape}")
    return r


class _ScriptedPolicy:
    """Shared machinery: layout, seeded generator, input parsing and the per-step draw."""

    name: str = "scripted"

    def __init__(
        self, layout: Mapping[str, slice], *, seed: int | None = None, name: str | None = None
    ) -> None:
        self.layout, self.n_sectors, self.obs_dim = _check_layout(layout)
        if name is not None:
            if not isinstance(name, str) or not name:
                raise ValueError(f"name must be a non-empty string, got {name!r}")
            self.name = name  # an instance label replaces the class name
        self.rng: np.random.Generator = streams.policy_generator(seed)

    def reset(self, seed: int | None = None) -> None:
        """Re-create the random generator for the episode ``seed`` (``None``: unseeded): the
        policy stream of :mod:`swarm_env.streams`, independent of the env's for that seed."""
        self.rng = streams.policy_generator(seed)

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        """(n, obs_dim) observations → (n, 2) float64 commands."""
        obs = _parse(observations, self.layout, self.n_sectors, self.obs_dim)
        return self._update(obs, _draw(self.rng, obs.x.shape[0]))

    # --- batched: B envs at once, each with its own stream -----------------------------------
    def reset_envs(self, seeds: Sequence[int | None]) -> None:
        """One generator per env: env b's is the policy stream of its episode seed
        ``seeds[b]`` (what :meth:`reset` gives a single env's policy)."""
        self.env_rngs = [streams.policy_generator(s) for s in seeds]

    def act_envs(self, observations: np.ndarray, live: np.ndarray) -> np.ndarray:
        """(B, N, obs_dim) observations and the (B, N) live mask → (B, N, 2) commands, 0 where
        not live: env b's live rows, in robot order, get exactly what this policy called on
        them alone with env b's generator gives (:meth:`reset_envs`; an env without a live
        robot draws nothing, as a single env's rollout does not call its policy then).

        The rows of all envs go through the arithmetic at once (:meth:`_rows`, the code of
        :meth:`__call__`); a subclass that overrides ``__call__`` without ``_rows`` is run
        env by env instead, with the same numbers."""
        obs = np.asarray(observations)
        live = np.asarray(live)
        rngs = getattr(self, "env_rngs", None)
        if obs.ndim != 3 or obs.shape[2] != self.obs_dim:
            raise ValueError(f"observations must have shape (B, N, {self.obs_dim}), got "
                             f"{obs.shape}")
        if live.shape != obs.shape[:2] or live.dtype != bool:
            raise ValueError(f"live must be a {obs.shape[:2]} bool array, got {live.dtype} "
                             f"{live.shape}")
        if rngs is None or len(rngs) != obs.shape[0]:
            raise ValueError(f"call reset_envs with {obs.shape[0]} seeds first (have "
                             f"{None if rngs is None else len(rngs)})")
        bad = live & ~np.isfinite(obs).all(axis=2)
        if bad.any():
            b, i = (int(v) for v in np.argwhere(bad)[0])
            raise ValueError(f"observations[{b}, {i}] (env {b}, robot_{i}) must be finite")
        out = np.zeros((*obs.shape[:2], 2))
        counts = live.sum(axis=1).tolist()
        if type(self).__call__ not in _BATCHED_CALLS:  # a subclass's own __call__
            saved = self.rng
            try:
                for b, count in enumerate(counts):
                    if count:
                        self.rng = rngs[b]
                        out[b, live[b]] = self(obs[b, live[b]])
            finally:
                self.rng = saved
            return out
        draws = [_draw(rngs[b], c) for b, c in enumerate(counts) if c]
        if draws:
            r = np.concatenate(draws, axis=1) if len(draws) > 1 else draws[0]
            out[live] = self._rows(obs[live], r)
        return out

    def _rows(self, observations: np.ndarray, r: np.ndarray) -> np.ndarray:
        """The commands of checked (n, obs_dim) rows under the draws ``r`` (3, n, 2)."""
        return self._update(_parse(observations, self.layout, self.n_sectors, self.obs_dim), r)

    def _update(self, obs: SwarmObservation, r: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


class PSO(_ScriptedPolicy):
    """Classic PSO (eq. 2): ``u <- omega u + c1 r1∘(y - x) + c2 r2∘(y_g - x)``.

    No obstacle term: a degenerate baseline. Args (defaults from the guideline of Section 3.5
    with U = 2.7 m/s, beta = 0.9, ratios (1, 1)): ``omega`` = 0.1, in (-1, 1) (eq. 6);
    ``c1 = c2`` = 0.8591, >= 0; ``seed``; ``name`` (a label replacing the class's ``name``).
    """

    name: str = "pso"

    def __init__(
        self,
        layout: Mapping[str, slice],
        *,
        omega: float = DEFAULT_OMEGA,
        c1: float = PSO_C,
        c2: float = PSO_C,
        seed: int | None = None,
        name: str | None = None,
    ) -> None:
        super().__init__(layout, seed=seed, name=name)
        self.omega = self._check_omega(omega)
        self.c1 = _nonnegative("c1", c1)
        self.c2 = _nonnegative("c2", c2)

    _adapted = False  # the sgn-bounded variants need omega in [0, 1) (eq. 16)

    @classmethod
    def _check_omega(cls, omega: Any) -> float:
        w = _real("omega", omega)
        if cls._adapted and not 0.0 <= w < 1.0:
            raise ValueError(f"omega must be in [0, 1) (eq. 16), got {w!r}")
        if not -1.0 < w < 1.0:
            raise ValueError(f"omega must be in (-1, 1) (eq. 6), got {w!r}")
        return w

    @classmethod
    def from_env(
        cls,
        env: Any,
        *,
        desired_speed: float | None = None,
        beta: float = DEFAULT_BETA,
        **params: Any,
    ) -> PSO:
        """Build from the env: ``omega``, c1 = c2 from the guideline (eqs. 31-34, 37).

        ``desired_speed`` defaults to 0.9 x the robot's max speed. ``params`` go to the
        constructor and override the derived values.
        """
        info = _env_info(env)
        speed = _desired_speed(desired_speed, info.max_speed)
        tuning = from_guideline(speed, _check_beta(beta), info.dt, 2, (1.0, 1.0))
        kw: dict[str, Any] = {
            "omega": tuning.omega,
            "c1": tuning.coefficients[0],
            "c2": tuning.coefficients[1],
        }
        kw.update(params)
        return cls(info.layout, **kw)

    def _update(self, obs: SwarmObservation, r: np.ndarray) -> np.ndarray:
        return (
            self.omega * obs.u
            + self.c1 * r[0] * (obs.y - obs.x)
            + self.c2 * r[1] * (obs.y_g - obs.x)
        )


class AdaptedPSO(PSO):
    """Adapted PSO (eq. 13): ``u <- omega u + c1 r1∘sgn(y - x) + c2 r2∘sgn(y_g - x)``.

    Each component then obeys ``|u_j| <= omega |u_j[k]| + c1 + c2`` (Section 3.3). Args as
    :class:`PSO` (``omega`` in [0, 1), eq. 16), plus ``squash``: ``"sign"`` (eq. 14,
    sgn(0) = 0) or ``"tanh"`` (``tanh(z/tanh_scale)``, the smooth alternative).
    """

    name: str = "adapted_pso"

    def __init__(
        self,
        layout: Mapping[str, slice],
        *,
        omega: float = DEFAULT_OMEGA,
        c1: float = PSO_C,
        c2: float = PSO_C,
        squash: str = "sign",
        tanh_scale: float = 1.0,
        seed: int | None = None,
        name: str | None = None,
    ) -> None:
        super().__init__(layout, omega=omega, c1=c1, c2=c2, seed=seed, name=name)
        self.squash, self.tanh_scale = _check_squash(squash, tanh_scale)

    _adapted = True

    def _f(self, z: np.ndarray) -> np.ndarray:
        return _squash(z, self.squash, self.tanh_scale)

    def _update(self, obs: SwarmObservation, r: np.ndarray) -> np.ndarray:
        return (
            self.omega * obs.u
            + self.c1 * r[0] * self._f(obs.y - obs.x)
            + self.c2 * r[1] * self._f(obs.y_g - obs.x)
        )


class OriginalRPSO(PSO):
    """Original RPSO (eq. 9): ``u <- omega u + c1 r1∘(y - x) + c2 r2∘(y_g - x) + c3 r3∘F_t``.

    ``F_t`` is the repulsion of eqs. 10-11 (:func:`repulsion`). No term is bounded; the env
    saturates the command at the physical speed and returns the saturated value as next step's
    ``last_command``. Args: ``omega`` (in (-1, 1)), ``c1``, ``c2``, ``c3`` (>= 0; defaults
    Table 1's rho = 1 row: 0.1, 0.4296, 0.4296, 0.8591), ``gamma`` > 0 (default 1),
    ``epsilon`` > 0 (the floor of s in gamma/s, default 1e-3), ``seed``, ``name``.
    """

    name: str = "original_rpso"

    def __init__(
        self,
        layout: Mapping[str, slice],
        *,
        omega: float = DEFAULT_OMEGA,
        c1: float = RPSO_C12,
        c2: float = RPSO_C12,
        c3: float = RPSO_C3,
        gamma: float = DEFAULT_GAMMA,
        epsilon: float = DEFAULT_EPSILON,
        seed: int | None = None,
        name: str | None = None,
    ) -> None:
        super().__init__(layout, omega=omega, c1=c1, c2=c2, seed=seed, name=name)
        self.c3 = _nonnegative("c3", c3)
        self.gamma = _positive("gamma", gamma)
        self.epsilon = _positive("epsilon", epsilon)

    @classmethod
    def from_env(  # type: ignore[override]
        cls,
        env: Any,
        *,
        desired_speed: float | None = None,
        beta: float = DEFAULT_BETA,
        rho: float = 1.0,
        **params: Any,
    ) -> OriginalRPSO:
        """Build from the env with Table 1's constants: ``rpso_tuning(U, beta, dt, rho)``.

        ``rho = c3/(c1 + c2)`` with c1 = c2; ``desired_speed`` U defaults to 0.9 x the robot's
        max speed. ``params`` (e.g. ``gamma``, ``epsilon``, ``seed``, ``name``, or explicit
        coefficients) go to the constructor.
        """
        info = _env_info(env)
        speed = _desired_speed(desired_speed, info.max_speed)
        tuning = rpso_tuning(speed, _check_beta(beta), info.dt, rho, dims=2)
        c1, c2, c3 = tuning.coefficients
        kw: dict[str, Any] = {"omega": tuning.omega, "c1": c1, "c2": c2, "c3": c3}
        kw.update(params)
        return cls(info.layout, **kw)

    def _force(self, obs: SwarmObservation) -> np.ndarray:
        return _repulsion(obs.s, obs.dirs, obs.present, self.gamma, self.epsilon)

    def _update(self, obs: SwarmObservation, r: np.ndarray) -> np.ndarray:
        return super()._update(obs, r) + self.c3 * r[2] * self._force(obs)


class AdaptedRPSO(OriginalRPSO):
    """Adapted RPSO with constant coefficients (eq. 38): eq. 9 with every term through sgn.

    ``u <- omega u + c1 r1∘sgn(y - x) + c2 r2∘sgn(y_g - x) + c3 r3∘sgn(F_t)``, so each
    component obeys ``|u_j| <= omega |u_j[k]| + c_hat`` with ``c_hat = c1 + c2 + c3`` (eq. 37)
    and the speed stays below ``U = c_hat sqrt(2)/(1 - omega)`` (eq. 28). Args as
    :class:`OriginalRPSO` (``omega`` in [0, 1), eq. 16), plus ``squash`` (``"sign"`` or
    ``"tanh"``) and ``tanh_scale``.
    """

    name: str = "adapted_rpso"

    def __init__(
        self,
        layout: Mapping[str, slice],
        *,
        omega: float = DEFAULT_OMEGA,
        c1: float = RPSO_C12,
        c2: float = RPSO_C12,
        c3: float = RPSO_C3,
        gamma: float = DEFAULT_GAMMA,
        epsilon: float = DEFAULT_EPSILON,
        squash: str = "sign",
        tanh_scale: float = 1.0,
        seed: int | None = None,
        name: str | None = None,
    ) -> None:
        super().__init__(
            layout,
            omega=omega,
            c1=c1,
            c2=c2,
            c3=c3,
            gamma=gamma,
            epsilon=epsilon,
            seed=seed,
            name=name,
        )
        self.squash, self.tanh_scale = _check_squash(squash, tanh_scale)

    _adapted = True
    _f = AdaptedPSO._f

    def _update(self, obs: SwarmObservation, r: np.ndarray) -> np.ndarray:
        return (
            self.omega * obs.u
            + self.c1 * r[0] * self._f(obs.y - obs.x)
            + self.c2 * r[1] * self._f(obs.y_g - obs.x)
            + self.c3 * r[2] * self._f(self._force(obs))
        )


class AdaptedRPSODVC(_ScriptedPolicy):
    """Adapted RPSO (eq. 38) with Dynamic Velocity Control (Section 4.1).

    Every step each robot's ``omega, c1, c2, c3`` come from its own sector distances through
    :func:`dvc_coefficients`; the update is eq. 38 with these per-robot coefficients. The
    coefficients of the last call are kept in ``last_coefficients`` (a dict of (n,) arrays).

    Args:
        layout: the env's observation layout.
        dt: controller period Δt (s), default 1.
        alpha: the speed margin of eq. 40, in (0, 1), default 0.9.
        beta: in (0, 1], default 0.9 (eqs. 33-34; omega = 1 - beta).
        desired_speed: the cap on U (m/s), default 2.7 (0.9 x 3 m/s).
        gamma, epsilon: of the repulsion (eqs. 10-11), defaults 1 and 1e-3.
        squash, tanh_scale: the bounding function, as :class:`AdaptedRPSO`.
        sensor_range: if given, sectors without a body read this distance in the sort whatever
            their ``sector_distance`` holds (the env already reports the range there).
        seed, name: as every policy.
    """

    name: str = "adapted_rpso_dvc"

    def __init__(
        self,
        layout: Mapping[str, slice],
        *,
        dt: float = 1.0,
        alpha: float = DEFAULT_ALPHA,
        beta: float = DEFAULT_BETA,
        desired_speed: float = DEFAULT_DESIRED_SPEED,
        gamma: float = DEFAULT_GAMMA,
        epsilon: float = DEFAULT_EPSILON,
        squash: str = "sign",
        tanh_scale: float = 1.0,
        sensor_range: float | None = None,
        seed: int | None = None,
        name: str | None = None,
    ) -> None:
        super().__init__(layout, seed=seed, name=name)
        self.dt = _positive("dt", dt)
        self.alpha = _check_alpha(alpha)
        self.beta = _check_beta(beta)
        self.desired_speed = _positive("desired_speed", desired_speed)
        self.gamma = _positive("gamma", gamma)
        self.epsilon = _positive("epsilon", epsilon)
        self.squash, self.tanh_scale = _check_squash(squash, tanh_scale)
        self.sensor_range = (
            None if sensor_range is None else _positive("sensor_range", sensor_range)
        )
        self.last_coefficients: dict[str, np.ndarray] = {}
        lay = self.layout
        # the compiled step reads the layout's starts in _REQUIRED's order, then S
        self._kernel_index = np.array([lay[k].start for k in _REQUIRED] + [self.n_sectors],
                                      dtype=np.int64)
        self._kernel_params = np.array([
            self.alpha, self.beta, self.dt, self.desired_speed, math.sqrt(2), self.gamma,
            self.epsilon, -1.0 if self.sensor_range is None else self.sensor_range])

    @classmethod
    def from_env(
        cls, env: Any, *, desired_speed: float | None = None, **params: Any
    ) -> AdaptedRPSODVC:
        """Build from the env: its layout, Δt and sensor range; ``desired_speed`` defaults to
        0.9 x the robot's max speed and may not exceed it. ``params`` go to the constructor."""
        info = _env_info(env)
        kw: dict[str, Any] = {
            "dt": info.dt,
            "desired_speed": _desired_speed(desired_speed, info.max_speed),
            "sensor_range": info.sensor_range,
        }
        kw.update(params)
        return cls(info.layout, **kw)

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        """(n, obs_dim) observations → (n, 2) commands; compiled when numba is installed
        (:func:`_dvc`, the same numbers as :meth:`_update`)."""
        if _dvc_kernel is None or self.squash != "sign":
            return super().__call__(observations)
        obs = np.ascontiguousarray(observations, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(
                f"observations must have shape (n, {self.obs_dim}) for this layout, "
                f"got {obs.shape}"
            )
        if not np.isfinite(obs).all():
            raise ValueError("observations must be finite")
        return self._rows(obs, _draw(self.rng, obs.shape[0]))

    def _rows(self, observations: np.ndarray, r: np.ndarray) -> np.ndarray:
        """The commands of checked rows under the draws ``r``: the compiled step
        (:func:`_dvc`) where it applies, else :meth:`_update`."""
        if _dvc_kernel is None or self.squash != "sign":
            return super()._rows(observations, r)
        obs = np.ascontiguousarray(observations, dtype=np.float64)
        n = obs.shape[0]
        r = np.ascontiguousarray(r, dtype=np.float64)  # r1, r2, r3
        out = np.empty((n, 6))
        _dvc_kernel(obs, self._kernel_index, self._kernel_params, r, out)
        omega, c1, c2, c3 = out[:, 2].copy(), out[:, 3].copy(), out[:, 4].copy(), out[:, 5].copy()
        self.last_coefficients = {"omega": omega, "c1": c1, "c2": c2, "c3": c3}
        return out[:, :2].copy()

    def coefficients(self, obs: SwarmObservation) -> tuple[np.ndarray, ...]:
        """Per-robot ``(omega, c1, c2, c3)`` for a parsed batch (Section 4.1, Steps 1-3)."""
        s = obs.s
        if self.sensor_range is not None:
            s = np.where(obs.present, s, self.sensor_range)
        return _dvc_coefficients(s, self.alpha, self.beta, self.dt, self.desired_speed, 2)

    def _update(self, obs: SwarmObservation, r: np.ndarray) -> np.ndarray:
        omega, c1, c2, c3 = self.coefficients(obs)
        self.last_coefficients = {"omega": omega, "c1": c1, "c2": c2, "c3": c3}
        force = _repulsion(obs.s, obs.dirs, obs.present, self.gamma, self.epsilon)

        def f(z: np.ndarray) -> np.ndarray:
            return _squash(z, self.squash, self.tanh_scale)

        return (
            omega[:, None] * obs.u
            + c1[:, None] * r[0] * f(obs.y - obs.x)
            + c2[:, None] * r[1] * f(obs.y_g - obs.x)
            + c3[:, None] * r[2] * f(force)
        )


# --- the compiled DVC step (numba, when installed) ------------------------------------------
def _sign(z):  # noqa: ANN001, ANN202 - np.sign on a float: 1, -1, or +0.0
    if z > 0.0:
        return 1.0
    if z < 0.0:
        return -1.0
    return 0.0


def _dvc(obs, index, params, r, out):  # noqa: ANN001
    """Adapted RPSO + DVC (eq. 38, Section 4.1) for a batch, as the NumPy policy computes it:
    the same operations in the same order (the repulsion sum starts from 0.0 and runs over the
    sectors in order, as NumPy's reduction does).

    ``index``: the layout's starts (position, last_command, personal_best, global_best,
    sector_distance, sector_direction, sector_present) and the sector count; ``params``:
    alpha, beta, dt, desired speed, √d, gamma, epsilon, sensor range (< 0: none); ``out``
    (n, 6): the command (x, y), then omega, c1, c2, c3.
    """
    i_pos, i_u, i_y, i_yg, i_s, i_dir, i_present, n_sectors = (
        index[0], index[1], index[2], index[3], index[4], index[5], index[6], index[7])
    alpha, beta, dt, speed, root_d, gamma, eps, sensor_range = (
        params[0], params[1], params[2], params[3], params[4], params[5], params[6], params[7])
    n = obs.shape[0]
    for i in range(n):
        s1 = np.inf
        s2 = np.inf
        fx = 0.0
        fy = 0.0
        for j in range(n_sectors):
            s = obs[i, i_s + j]
            present = obs[i, i_present + j] > 0.5
            v = s if (present or sensor_range < 0.0) else sensor_range
            if v < s1:
                s2 = s1
                s1 = v
            elif v < s2:
                s2 = v
            weight = gamma / max(s, eps) if present else 0.0
            fx += weight * obs[i, i_dir + 2 * j]
            fy += weight * obs[i, i_dir + 2 * j + 1]
        if n_sectors == 1:
            s2 = s1
        u1 = min(alpha * max(s1, 0.0) / dt, speed)
        u2 = min(alpha * max(s2, 0.0) / dt, speed)
        c_hat1 = beta * u1 / dt * dt / root_d
        c_hat2 = beta * u2 / dt * dt / root_d
        c1 = c_hat1 / 2.0
        c2 = c1
        c3 = max(c_hat2 - c1 - c2, 0.0)
        omega = 1.0 - beta
        out[i, 2] = omega
        out[i, 3] = c1
        out[i, 4] = c2
        out[i, 5] = c3
        for k in range(2):
            x = obs[i, i_pos + k]
            f = -fx if k == 0 else -fy
            out[i, k] = (omega * obs[i, i_u + k]
                         + c1 * r[0, i, k] * _sign(obs[i, i_y + k] - x)
                         + c2 * r[1, i, k] * _sign(obs[i, i_yg + k] - x)
                         + c3 * r[2, i, k] * _sign(f))


_sign = _jit.jit(_sign, inline=True) or _sign
_dvc_kernel = _jit.jit(_dvc)


_BATCHED_CALLS = (_ScriptedPolicy.__call__, AdaptedRPSODVC.__call__)  # calls that are _rows
