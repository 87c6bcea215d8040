"""A trained SB3 model as a swarm :class:`~swarm_env.policy.Policy`, and its evaluation case.

:func:`load_model_case` is what ``baselines.evaluate --model runs/ppo/model.zip`` calls: it
rebuilds the env the model was trained in (the env config saved in ``config.json`` beside the
model, updated by the evaluation's env options, which win) behind the same action wrapper, and
returns it with a :class:`ModelPolicy`. The policy acts deterministically (the mean action), so
the evaluation's per-episode seed only drives the env.

**Observation normalization.** A model trained with ``--normalize`` (the default) saw its
observations through SB3's ``VecNormalize``; the statistics are saved beside it
(``vecnormalize.pkl``, or ``<prefix>_vecnormalize_<n>_steps.pkl`` beside a checkpoint
``<prefix>_<n>_steps.zip``). :func:`load_model_case` loads them into an
:class:`ObsNormalizer` — the saved ``obs_rms`` mean and variance, ``clip_obs`` and ``epsilon``,
frozen as with ``VecNormalize(training=False)`` — which :class:`ModelPolicy` applies before
``model.predict``, so no vector env is needed. A model without the file (older runs, or
``--no-normalize``) takes raw observations; one whose ``config.json`` says ``"normalize": true``
but whose statistics are missing is an error rather than a silently wrong policy.

**RLlib runs.** The ``--out`` folder of ``agents.train --backend rllib`` (or one of its
checkpoint folders) is recognised by :func:`is_rllib_run` and loaded by
:func:`load_rllib_case`: the shared RLModule of the checkpoint, behind an :class:`RLlibPolicy`
that acts as RLlib's default connectors do at inference (observations divided by the recorded
scale, the distribution's deterministic action, unsquashed from [-1, 1] to the action space and
clipped) — without starting Ray.

**Inference: fast, and the same on every CPU.** ``model.predict`` costs ~300 µs or more per
call for a 64×64 PPO MLP on 6 robots (it switches the modules to eval mode, builds a
distribution object, converts and checks the input), more than the physics env's whole step.
Its float32 products also go through torch's sgemm, whose summation order (MKL's code path)
depends on the CPU: the committed models give actions that differ in the last bits between an
Intel Xeon and an AMD EPYC, and the episodes, which are chaotic, then part (by metres after a
few hundred steps). :class:`DeterministicActor` computes the same deterministic action (the
Gaussian's mean, then the same clip) in one compiled pass with one fixed order of IEEE
operations (:func:`_mlp_forward`), so a seed gives the same episode on every x86-64 CPU and
instruction set (tested against generic, AVX2 and AVX-512 compilations and the NumPy path),
several times cheaper than ``predict`` (``benchmarks.policy_rate``,
``results/safety/policy_rate.md``), and within a float32 rounding or two of it (~1e-6).
:class:`ModelPolicy` uses it whenever the model's policy is of a structure it reproduces (an
``ActorCriticPolicy`` with a flatten extractor, Linear/Tanh/ReLU layers and a Gaussian head:
SB3's PPO/A2C ``MlpPolicy``), else ``predict``; ``ModelPolicy.fast`` says which. An RLlib
PPO module's actor goes through the same kernel (:func:`rllib_actor`, ``RLlibPolicy.fast``).
"""

from __future__ import annotations

import json
import math
import pickle
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv

from swarm_env import _jit
from swarm_env.config import SwarmConfig

ALGOS: tuple[str, ...] = ("ppo", "sac", "td3")
# What a wrapper's actions mean: VelocityBounds "pso" takes normalized terms in [-1, 1]^2,
# "clip" and the bare env take velocity commands (so a model may move between those two).
_ACTION_KIND = {"pso": "normalized", "clip": "velocity", "none": "velocity"}


def model_file(path: str | Path) -> Path:
    """The model zip of ``path``: the file itself, ``path.zip``, or ``model.zip`` in a folder."""
    p = Path(path)
    if p.is_dir():
        p = p / "model.zip"
    elif not p.exists() and p.with_name(p.name + ".zip").exists():
        p = p.with_name(p.name + ".zip")
    if not p.is_file():
        raise FileNotFoundError(f"no SB3 model at {path}")
    return p


def load_config(path: str | Path) -> dict[str, Any] | None:
    """The ``config.json`` that ``agents.train`` saved beside the model (None if there is none).

    ``path`` is the model zip or its folder.
    """
    p = Path(path)
    cfg = (p if p.is_dir() else p.parent) / "config.json"
    if not cfg.is_file():
        return None
    return json.loads(cfg.read_text())


def model_algo(path: str | Path, config: dict[str, Any] | None = None) -> str:
    """The model's algorithm: ``config["algo"]``, else read from the zip's policy class."""
    if config and config.get("algo"):
        algo = str(config["algo"]).lower()
    else:
        with zipfile.ZipFile(model_file(path)) as z:
            data = json.loads(z.read("data"))
        module = str(data.get("policy_class", {}).get("__module__", ""))
        algo = next((a for a in ALGOS if f".{a}." in f".{module}."), "")
    if algo not in ALGOS:
        raise ValueError(f"cannot tell the SB3 algorithm of {path} (one of {list(ALGOS)})")
    return algo


VECNORMALIZE_FILE = "vecnormalize.pkl"
_CHECKPOINT = re.compile(r"^(?P<prefix>.+)_(?P<steps>\d+)_steps$")


def vecnormalize_file(path: str | Path) -> Path | None:
    """The ``VecNormalize`` statistics saved with the model at ``path`` (None if there are none).

    A checkpoint ``<prefix>_<n>_steps.zip`` has its own ``<prefix>_vecnormalize_<n>_steps.pkl``
    (SB3's ``CheckpointCallback`` naming); any other model uses ``vecnormalize.pkl`` in its
    folder. A checkpoint never falls back to another file: the statistics change during training.
    """
    file = model_file(path)
    match = _CHECKPOINT.match(file.stem)
    if match:
        candidate = file.with_name(f"{match['prefix']}_vecnormalize_{match['steps']}_steps.pkl")
    else:
        candidate = file.with_name(VECNORMALIZE_FILE)
    return candidate if candidate.is_file() else None


@dataclass(frozen=True)
class ObsNormalizer:
    """Frozen ``VecNormalize`` observation normalization: ``clip((obs − μ) / √(σ² + ε), ±c)``.

    Computes what ``VecNormalize.normalize_obs`` does (float64 arithmetic, float32 result)
    from the saved ``obs_rms`` without a vector env, and never updates the statistics.
    """

    mean: np.ndarray
    var: np.ndarray
    clip_obs: float = 10.0
    epsilon: float = 1e-8

    @classmethod
    def from_vec_normalize(cls, vec_normalize: Any) -> ObsNormalizer | None:
        """The observation part of a ``VecNormalize`` (None if it does not normalize them)."""
        if not getattr(vec_normalize, "norm_obs", False):
            return None
        rms = vec_normalize.obs_rms
        if isinstance(rms, dict):
            raise ValueError("dict observation statistics are not supported (Box obs only)")
        return cls(mean=np.array(rms.mean, dtype=np.float64),
                   var=np.array(rms.var, dtype=np.float64),
                   clip_obs=float(vec_normalize.clip_obs), epsilon=float(vec_normalize.epsilon))

    @classmethod
    def load(cls, path: str | Path) -> ObsNormalizer | None:
        """Read a file written by ``VecNormalize.save`` (a pickle: load only files you trust)."""
        import stable_baselines3.common.vec_env  # noqa: F401  (the pickled class)

        with open(path, "rb") as fh:
            return cls.from_vec_normalize(pickle.load(fh))

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        obs = np.asarray(observations)
        normalized = (obs - self.mean) / np.sqrt(self.var + self.epsilon)
        return np.clip(normalized, -self.clip_obs, self.clip_obs).astype(np.float32)


_ACTIVATIONS = ("Tanh", "ReLU")


_LINEAR, _TANH, _RELU = 0, 1, 2  # a layer's activation in the actor's kernel table
_ACTIVATION_CODE = {None: _LINEAR, "Tanh": _TANH, "ReLU": _RELU}

# tanh's odd Taylor series, tanh a = Σ_n 2^2n (2^2n − 1) B_2n a^(2n−1) / (2n)! (B: Bernoulli
# numbers), n = 11 … 1 (highest first, for Horner in a²): for a < 1/4 the next term is below
# 1e-17 of the sum
_TANH_SERIES = (
    9.691537956929451e-05,
    -0.00023912911424355248,
    0.000590027440945586,
    -0.0014558343870513183,
    0.003592128036572481,
    -0.008863235529902197,
    0.021869488536155203,
    -0.05396825396825397,
    0.13333333333333333,
    -0.3333333333333333,
    1.0,
)
_EXP_SERIES = (  # 1/k!, k = 13 … 0: exp r for |r| ≤ ln2/2 to ~5e-18 (the next term)
    1.6059043836821613e-10,
    2.08767569878681e-09,
    2.505210838544172e-08,
    2.755731922398589e-07,
    2.7557319223985893e-06,
    2.48015873015873e-05,
    0.0001984126984126984,
    0.001388888888888889,
    0.008333333333333333,
    0.041666666666666664,
    0.16666666666666666,
    0.5,
    1.0,
    1.0,
)
_LN2_HI = 6.93147180369123816490e-01  # ln 2 to 32 bits (k·_LN2_HI is exact for |k| < 2^21)
_LN2_LO = 1.90821492927058770002e-10  # ln 2 − _LN2_HI
_INV_LN2 = 1.44269504088896338700e+00
_POW2 = ((32.0, 2.0 ** -32), (16.0, 2.0 ** -16), (8.0, 2.0 ** -8), (4.0, 2.0 ** -4),
         (2.0, 2.0 ** -2), (1.0, 2.0 ** -1))


def _horner(coefficients, x):  # noqa: ANN001, ANN202
    """Σ_i c_i x^(n−1−i) for the coefficients (c_0, …, c_(n−1)), highest power first (Horner)."""
    p = 0.0
    for c in coefficients:
        p = p * x + c
    return p


def _tanh(x):  # noqa: ANN001, ANN202
    """tanh in float64 from + − × ÷, floor and copysign only (each exactly rounded by IEEE
    754), so the same bits on every CPU, compiler and C library (a library's tanh may pick its
    code by CPU: glibc's takes an FMA expm1 where it can). |x| < 1/4: the odd Taylor series
    (:data:`_TANH_SERIES`); else (1 − t)/(1 + t) with t = e^(−2|x|) (|x| capped at 20, past
    which tanh is 1 in float64): t = 2^k·e^r with k = round(−2|x|/ln 2), r by a two-part ln 2
    (Cody and Waite), e^r by its Taylor series and 2^k as a product of exact powers of two.
    Within a few float64 ulps of the true tanh (tested against the C library's), far inside
    the float32 rounding that follows it. Branch-free (selects) so that a loop over it
    vectorizes."""
    a = min(abs(x), 20.0)
    small = a * _horner(_TANH_SERIES, a * a)
    y = -2.0 * a
    k = np.floor(y * _INV_LN2 + 0.5)  # an integer in [−58, 0], as a float
    r = (y - k * _LN2_HI) - k * _LN2_LO
    e = _horner(_EXP_SERIES, r)
    m = -k
    for bit, factor in _POW2:  # 2^k = Π of the powers 2^−bit whose bits make up −k
        take = m >= bit
        m = m - bit if take else m
        e = e * factor if take else e
    large = (1.0 - e) / (1.0 + e)
    return math.copysign(small if a < 0.25 else large, x)


def _mlp_forward(obs, weights, biases, table, out):  # noqa: ANN001, ANN202
    """The MLP's forward pass for the float32 rows ``obs`` into ``out`` (n, last width), one
    fixed sequence of IEEE operations: per layer l (``table[l]`` = width in, width out,
    activation code; ``weights[l, k, j]`` = W[j, k] and ``biases[l, j]``, float64 copies of the
    float32 values, zero-padded to the widest layer) and per output j,
    acc_j = Σ_k x_k·W[j, k] summed in float64 in the order k = 0, 1, … (each product of two
    float32 values is exact in float64), + b_j, rounded to float32; then :func:`_tanh` (in
    float64, rounded to float32) or max(·, 0). Rows are independent and the loops over j are
    elementwise, so a vectorized and a scalar compilation give the same bits: there is no
    reduction whose order a compiler or a BLAS could choose (torch's sgemm chooses it by CPU),
    and no library call."""
    width = weights.shape[1]
    x = np.empty(width)
    acc = np.empty(width)
    last = table.shape[0] - 1
    for i in range(obs.shape[0]):
        for k in range(table[0, 0]):
            x[k] = np.float64(obs[i, k])
        for layer in range(table.shape[0]):
            n_in = table[layer, 0]
            n_out = table[layer, 1]
            kind = table[layer, 2]
            for j in range(n_out):
                acc[j] = 0.0
            for k in range(n_in):
                xk = x[k]
                for j in range(n_out):
                    acc[j] += xk * weights[layer, k, j]
            for j in range(n_out):
                acc[j] = np.float64(np.float32(acc[j] + biases[layer, j]))
            if kind == _TANH:
                for j in range(n_out):
                    x[j] = np.float64(np.float32(_tanh(acc[j])))
            elif kind == _RELU:
                for j in range(n_out):
                    x[j] = acc[j] if acc[j] > 0.0 else 0.0
            else:
                for j in range(n_out):
                    x[j] = acc[j]
        for j in range(table[last, 1]):
            out[i, j] = np.float32(x[j])


_tanh_kernel = _jit.compile_with(_tanh, inline=True, _horner=_jit.jit(_horner, inline=True))
# NumPy's error model: _tanh's division (by 1 + t ≥ 1) needs no zero check, whose raise
# would keep the loops from being vectorized (4× slower)
_mlp_forward_kernel = _jit.compile_with(_mlp_forward, numpy_errors=True, _tanh=_tanh_kernel)


def _mlp_forward_numpy(obs: np.ndarray, weights: np.ndarray, biases: np.ndarray,
                       table: np.ndarray) -> np.ndarray:
    """:func:`_mlp_forward` without numba: the same operations in the same order, vectorized
    over rows and outputs only (NumPy's elementwise float64 products and sums round as the
    scalar ones), and :func:`_tanh` element by element (slow: the fallback)."""
    x = obs.astype(np.float64)
    tanh = np.frompyfunc(_tanh, 1, 1)
    for layer, (n_in, n_out, kind) in enumerate(table.tolist()):
        acc = np.zeros((x.shape[0], n_out))
        for k in range(n_in):
            acc += x[:, k:k + 1] * weights[layer, k, :n_out]
        y = (acc + biases[layer, :n_out]).astype(np.float32).astype(np.float64)
        if kind == _TANH:
            y = tanh(y).astype(np.float64).astype(np.float32).astype(np.float64)
        elif kind == _RELU:
            y = np.where(y > 0.0, y, 0.0)
        x = y
    return x.astype(np.float32)


def _torch_layers(modules: list[Any]) -> list[tuple[np.ndarray, np.ndarray, str | None]] | None:
    """``(weight, bias, activation after it or None)`` of a torch MLP given as its modules in
    order (Linear layers with a bias, each followed by at most one Tanh or ReLU, a Linear
    last), float32 copies; None for any other structure."""
    layers: list[tuple[np.ndarray, np.ndarray, str | None]] = []
    for module in modules:
        kind = type(module).__name__
        if kind == "Linear" and module.bias is not None:
            layers.append((module.weight.detach().cpu().numpy().copy(),
                           module.bias.detach().cpu().numpy().copy(), None))
        elif kind in _ACTIVATIONS and layers and layers[-1][2] is None:
            weight, bias, _ = layers[-1]
            layers[-1] = (weight, bias, kind)
        else:
            return None
    if not layers or layers[-1][2] is not None:  # the output layer is linear
        return None
    return layers


class DeterministicActor:
    """``predict(observations, deterministic=True)`` of an SB3 PPO/A2C MLP policy, computed the
    same way on every CPU.

    ``ActorCriticPolicy.predict`` with ``deterministic=True`` returns the Gaussian's mean
    ``action_net(policy_net(flatten(obs)))``, clipped to the action space's bounds (the policy
    does not squash). This class computes that network on the same float32 weights and
    inputs, each layer's outputs rounded to float32 as torch's are, but in one fixed order of
    IEEE operations (:func:`_mlp_forward`: float64 sums in input order, its own :func:`_tanh`)
    instead of torch's sgemm, whose summation order MKL picks by CPU: the same observations
    give the same actions bit for bit on an Intel Xeon and an AMD EPYC (torch's differ there in
    the last float32 bits, and chaotic episodes then part within a few hundred steps). Against
    ``predict`` the actions differ by a float32 rounding or two (~1e-7 on actions of order 1;
    tested). It holds its own copy of the weights, taken at construction, so a model trained
    further afterwards needs a new actor.
    """

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray, str | None]],
                 low: np.ndarray, high: np.ndarray, action_shape: tuple[int, ...]) -> None:
        self.layers = [(np.asarray(w, np.float32), np.asarray(b, np.float32), a)
                       for w, b, a in layers]  # (weight, bias, activation after it or None)
        rows: list[list[int]] = []
        width = None
        for weight, bias, activation in self.layers:
            n_out, n_in = weight.shape
            if bias.shape != (n_out,) or (width is not None and n_in != width):
                raise ValueError(f"layer of weight {weight.shape} and bias {bias.shape} does not "
                                 f"follow a layer of width {width}")
            if activation not in _ACTIVATION_CODE:
                raise ValueError(f"activation must be one of {list(_ACTIVATION_CODE)}, got "
                                 f"{activation!r}")
            rows.append([n_in, n_out, _ACTIVATION_CODE[activation]])
            width = n_out
        if not rows:
            raise ValueError("an actor needs at least one layer")
        widest = max(max(r[0], r[1]) for r in rows)
        self._weights = np.zeros((len(rows), widest, widest))  # [l, k, j] = W_l[j, k]
        self._biases = np.zeros((len(rows), widest))
        for layer, (weight, bias, _) in enumerate(self.layers):
            n_out, n_in = weight.shape
            self._weights[layer, :n_in, :n_out] = weight.T
            self._biases[layer, :n_out] = bias
        self._table = np.array(rows, dtype=np.int64)
        self.low = low
        self.high = high
        self.action_shape = action_shape

    @classmethod
    def from_policy(cls, policy: Any) -> DeterministicActor | None:
        """The actor of an SB3 policy, or None if its structure is not the one reproduced here."""
        from gymnasium import spaces
        from stable_baselines3.common.distributions import DiagGaussianDistribution
        from stable_baselines3.common.policies import ActorCriticPolicy
        from stable_baselines3.common.torch_layers import FlattenExtractor

        if (type(policy) is not ActorCriticPolicy or policy.squash_output
                or not isinstance(policy.action_dist, DiagGaussianDistribution)
                or not isinstance(policy.action_space, spaces.Box)
                or not isinstance(policy.observation_space, spaces.Box)
                or not isinstance(policy.pi_features_extractor, FlattenExtractor)
                or len(policy.observation_space.shape) != 1):
            return None
        layers = _torch_layers([*policy.mlp_extractor.policy_net, policy.action_net])
        if layers is None:
            return None
        space = policy.action_space
        return cls(layers, space.low, space.high, tuple(space.shape))

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        """Actions (float32, clipped to the action space) for a float32 (n, obs_dim) batch."""
        obs = np.ascontiguousarray(observations, dtype=np.float32)
        n_in = int(self._table[0, 0])
        if obs.ndim != 2 or obs.shape[1] != n_in:
            raise ValueError(f"observations must have shape (n, {n_in}), got {obs.shape}")
        if _mlp_forward_kernel is None:
            actions = _mlp_forward_numpy(obs, self._weights, self._biases, self._table)
        else:
            actions = np.empty((obs.shape[0], int(self._table[-1, 1])), dtype=np.float32)
            _mlp_forward_kernel(obs, self._weights, self._biases, self._table, actions)
        return np.clip(actions.reshape((-1, *self.action_shape)), self.low, self.high)


class ModelPolicy:
    """An SB3 model behind the swarm policy interface (deterministic actions).

    ``__call__`` maps (n, obs_dim) observations of the live robots to (n, 2) actions in the
    model's action space, which is the action space of the env it was trained in (normalized
    terms for VelocityBounds "pso", velocities for "clip" and "none"). With a ``normalizer``
    (the training run's frozen :class:`ObsNormalizer`) the observations are normalized first.
    With ``fast`` (the default) the actions come from a :class:`DeterministicActor` when the
    model's policy has a structure it reproduces (``model.predict``'s actions up to float32
    rounding, the same on every CPU, several times cheaper); ``self.fast`` tells whether it
    does.
    """

    def __init__(self, model: Any, name: str = "model",
                 normalizer: ObsNormalizer | None = None, fast: bool = True) -> None:
        self.model = model
        self.name = name
        self.normalizer = normalizer
        self.seed: int | None = None
        shape = getattr(model.observation_space, "shape", None)
        self.obs_dim = int(shape[0]) if shape else None
        self.actor = DeterministicActor.from_policy(model.policy) if fast else None
        if self.actor is not None:
            model.policy.set_training_mode(False)  # as predict leaves it

    def reset(self, seed: int | None = None) -> None:
        """Accept the episode seed (the policy is deterministic: nothing to re-seed)."""
        self.seed = seed

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        obs = np.asarray(observations, dtype=np.float32)
        if obs.ndim != 2 or (self.obs_dim is not None and obs.shape[1] != self.obs_dim):
            raise ValueError(
                f"policy {self.name!r} expects (n, {self.obs_dim}) observations, got {obs.shape}"
            )
        if obs.shape[0] == 0:
            return np.zeros((0, 2))
        if self.actor is not None:
            actions = self.actor(self.model_input(obs))
        else:
            actions, _ = self.model.predict(self.model_input(obs), deterministic=True)
        return np.asarray(actions, dtype=np.float64).reshape(obs.shape[0], -1)

    @property
    def fast(self) -> bool:
        """Whether the actions come from the :class:`DeterministicActor` (else ``predict``)."""
        return self.actor is not None

    def model_input(self, observations: np.ndarray) -> np.ndarray:
        """What the network is fed for ``observations``: normalized if the run normalized."""
        obs = np.asarray(observations, dtype=np.float32)
        return obs if self.normalizer is None else self.normalizer(obs)


def _layout_hint(env: ParallelEnv) -> str:
    """The env's observation fields and sizes, for a shape mismatch's message (a robot model,
    a sensor field or n_sectors changes them)."""
    layout = getattr(env.unwrapped, "obs_layout", None)
    if layout is None:
        return ""
    fields = ", ".join(f"{name} {s.stop - s.start}" for name, s in layout.items()
                       if name != "sectors")
    return (f" (the env's fields: {fields}; a robot model, a sensor field or n_sectors "
            "changes them: evaluate it on the env it was trained on)")


def _check_spaces(model: Any, env: ParallelEnv, path: Path, wrapper: str,
                  trained: str | None) -> None:
    agent = env.possible_agents[0]
    obs_space, act_space = env.observation_space(agent), env.action_space(agent)
    if model.observation_space.shape != obs_space.shape:
        raise ValueError(
            f"model {path} takes observations of shape {model.observation_space.shape}, the env "
            f"gives {obs_space.shape}{_layout_hint(env)}"
        )
    if model.action_space.shape != act_space.shape:
        raise ValueError(f"model {path} outputs actions of shape {model.action_space.shape}, "
                         f"the env takes {act_space.shape}")
    if trained is not None:
        mismatch = _ACTION_KIND[trained] != _ACTION_KIND[wrapper]
    else:  # no record: a [-1, 1] model belongs to "pso", anything else to a velocity env
        unit = bool(np.all(model.action_space.low == -1) and np.all(model.action_space.high == 1))
        mismatch = unit != (wrapper == "pso")
    if mismatch:
        raise ValueError(
            f"model {path} was trained with wrapper {trained or 'unknown'!r} "
            f"(action space {model.action_space}); wrapper {wrapper!r} gives its actions another "
            "meaning (pso: normalized terms; clip/none: velocities)"
        )


def load_model_case(
    path: str | Path,
    env_overrides: dict[str, Any] | None = None,
    wrapper: str = "auto",
    *,
    name: str | None = None,
    shield: bool | None = None,
    fast: bool = True,
    beta: float | None = None,
) -> tuple[ParallelEnv, ModelPolicy]:
    """The env and the policy of a trained model, for :func:`~swarm_env.policy.rollout`.

    Args:
        path: the model zip (or its folder) written by ``agents.train``.
        env_overrides: flat env keywords of the evaluation; they update the env config saved
            at training time (the defaults if no ``config.json`` is beside the model).
        wrapper: ``"pso"``, ``"clip"``, ``"none"``, or ``"auto"``: the wrapper recorded in
            ``config.json`` (with its U and β), else ``"pso"``. A velocity model (``"clip"``
            or ``"none"``) may run under either velocity wrapper; ``"pso"`` and the velocity
            wrappers do not mix (ValueError).
        name: the policy's name; default the case key of ``baselines.evaluate`` (the
            algorithm, lowercased, or the file stem without a ``config.json``).

        shield: put the :class:`~swarm_env.wrappers.SafetyShield` in the loop (True), leave it
            out (False), or None: as ``config.json`` records it (``"shield": {"margin": m}``,
            what ``agents.train --shield`` writes), with the recorded margin.
        fast: act through :class:`DeterministicActor` where it applies (``predict``'s actions
            up to float32 rounding, the same bits on every CPU); False forces
            ``model.predict`` (the reference it is tested against; CPU-dependent).
        beta: the action wrapper's β (Section 3.5 guideline) instead of the recorded one, for an
            env the recorded tuning cannot drive (e.g. a shorter Δt in physics, where the
            recorded β asks for more than the robot's ``max_accel``); the model then acts
            through a differently scaled wrapper, which the caller must report.

    The observation statistics saved beside the model (:func:`vecnormalize_file`) are applied
    by the policy; FileNotFoundError if ``config.json`` records ``"normalize": true`` and they
    are missing.
    """
    from agents.envs import WRAPPERS, make_env

    if is_rllib_run(path):  # agents.train --backend rllib: its own loader
        return load_rllib_case(path, env_overrides, wrapper, name=name, shield=shield, fast=fast)
    file = model_file(path)
    config = load_config(file)
    algo = model_algo(file, config)
    recorded = (config or {}).get("wrapper") or {}
    trained = recorded.get("mode") if config else None
    if wrapper == "auto":
        wrapper = trained or "pso"
    if wrapper not in WRAPPERS:
        raise ValueError(f"wrapper must be one of {list(WRAPPERS)} or 'auto', got {wrapper!r}")
    base = SwarmConfig.from_dict(config["env"]) if config and "env" in config else SwarmConfig()
    env_config = base.with_overrides(**(env_overrides or {}))
    shield_record = (config or {}).get("shield") or {}
    use_shield = bool(shield_record) if shield is None else bool(shield)
    wrapper_beta = float(recorded.get("beta", 0.9)) if beta is None else float(beta)
    env = make_env(env_config, wrapper, recorded.get("max_speed"), wrapper_beta,
                   shield=use_shield, shield_margin=float(shield_record.get("margin", 1e-3)))

    from stable_baselines3 import PPO, SAC, TD3

    cls = {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]
    model = cls.load(file, device="cpu")
    _check_spaces(model, env, file, wrapper, trained)
    recorded_normalize = (config or {}).get("normalize")
    stats = None if recorded_normalize is False else vecnormalize_file(file)
    if stats is None and recorded_normalize:
        raise FileNotFoundError(
            f"model {file} was trained with observation normalization but its statistics are "
            f"missing (expected {VECNORMALIZE_FILE} or <prefix>_vecnormalize_<n>_steps.pkl "
            "beside it)"
        )
    normalizer = ObsNormalizer.load(stats) if stats is not None else None
    if normalizer is not None and normalizer.mean.shape != model.observation_space.shape:
        raise ValueError(f"normalization statistics {stats} have shape {normalizer.mean.shape}, "
                         f"the model takes {model.observation_space.shape}")
    key = name or (algo if config else file.stem)
    return env, ModelPolicy(model, key, normalizer, fast=fast)


# --- RLlib (agents.train --backend rllib) -------------------------------------------------------
def is_rllib_run(path: str | Path) -> bool:
    """True if ``path`` is an ``agents.train --backend rllib`` run folder or checkpoint folder."""
    from agents.rllib import CHECKPOINT, CHECKPOINT_META

    p = Path(path)
    if not p.is_dir():
        return False
    return ((p / CHECKPOINT_META).is_file() or (p / CHECKPOINT / CHECKPOINT_META).is_file()
            or any((c / CHECKPOINT_META).is_file() for c in p.glob("checkpoints/ppo_*_steps")))


def rllib_actor(module: Any) -> DeterministicActor | None:
    """The deterministic actor of an RLlib PPO module (``DefaultPPOTorchRLModule``: its actor
    encoder's Linear/Tanh/ReLU layers, then the ``pi`` head, whose outputs are a diagonal
    Gaussian's means and log-stds), as a :class:`DeterministicActor` that outputs the means,
    unclipped (RLlib's unsquash and clip follow in :class:`RLlibPolicy`); None if the module
    is of another structure."""
    try:
        encoder = list(module.encoder.actor_encoder.net.mlp)
        head = list(module.pi.net.mlp)
        dist = module.get_inference_action_dist_cls()
    except (AttributeError, TypeError):
        return None
    if dist.__name__ != "TorchDiagGaussian":
        return None
    layers = _torch_layers([*encoder, *head])
    if layers is None:
        return None
    act_dim = int(np.prod(module.action_space.shape))
    weight, bias, _ = layers[-1]
    if weight.shape[0] == 2 * act_dim:  # means, then log-stds: the action is the means
        layers[-1] = (weight[:act_dim], bias[:act_dim], None)
    elif weight.shape[0] != act_dim:  # a free log-std would leave the means alone
        return None
    unbounded = np.full(act_dim, np.inf, dtype=np.float32)
    return DeterministicActor(layers, -unbounded, unbounded, (act_dim,))


class RLlibPolicy:
    """An RLlib RLModule behind the swarm policy interface (deterministic actions).

    ``__call__`` maps (n, obs_dim) observations of the live robots to (n, act_dim) actions:
    divided by ``obs_scale`` (if the run scaled them), the actor's forward pass, the action
    distribution's deterministic sample (the Gaussian's mean), then RLlib's unsquash from
    [-1, 1] to ``action_space`` with clipping — what RLlib's ``normalize_actions=True``
    (its default) does before the env sees the action. With ``fast`` (the default) the means
    come from :func:`rllib_actor` where the module's structure allows (RLlib's PPO MLP): the
    same bits on every CPU, ``forward_inference``'s up to float32 rounding; else, or with
    ``fast=False``, from ``forward_inference`` through torch (CPU-dependent rounding).
    """

    def __init__(self, module: Any, action_space: Any, name: str = "rllib_ppo",
                 obs_scale: np.ndarray | None = None, fast: bool = True) -> None:
        self.module = module
        self.name = name
        self.obs_scale = obs_scale
        # in the space's dtype (float32): RLlib's unsquash computes in it, and so do we
        self.low = np.asarray(action_space.low)
        self.high = np.asarray(action_space.high)
        self.obs_dim = int(module.observation_space.shape[0])
        self.seed: int | None = None
        self._dist = module.get_inference_action_dist_cls()
        self.actor = rllib_actor(module) if fast else None

    @property
    def fast(self) -> bool:
        """Whether the actions come from the :class:`DeterministicActor` (else torch)."""
        return self.actor is not None

    def reset(self, seed: int | None = None) -> None:
        """Accept the episode seed (the policy is deterministic: nothing to re-seed)."""
        self.seed = seed

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        obs = np.asarray(observations, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(
                f"policy {self.name!r} expects (n, {self.obs_dim}) observations, got {obs.shape}")
        if obs.shape[0] == 0:
            return np.zeros((0, self.low.shape[0]))
        if self.obs_scale is not None:
            obs = obs / self.obs_scale
        if self.actor is not None:
            action = self.actor(obs.astype(np.float32))
        else:
            import torch

            with torch.no_grad():
                out = self.module.forward_inference(
                    {"obs": torch.from_numpy(obs.astype(np.float32))})
                action = self._dist.from_logits(
                    out["action_dist_inputs"]).to_deterministic().sample().numpy()
        # RLlib's unsquash (space_utils.unsquash_action) in the space's dtype, as its
        # connector sends the env the action in training; the env reads it as float64
        a = np.asarray(action).astype(self.low.dtype).reshape(obs.shape[0], -1)
        unsquashed = np.clip(self.low + (a + 1.0) * (self.high - self.low) / 2.0, self.low,
                             self.high)
        return unsquashed.astype(np.float64)


def load_rllib_case(
    path: str | Path,
    env_overrides: dict[str, Any] | None = None,
    wrapper: str = "auto",
    *,
    name: str | None = None,
    shield: bool | None = None,
    fast: bool = True,
) -> tuple[ParallelEnv, RLlibPolicy]:
    """The env and the policy of an RLlib run, for :func:`~swarm_env.policy.rollout`.

    ``path`` is the run's ``--out`` folder (its newest checkpoint: :func:`agents.rllib.
    find_checkpoint`) or a checkpoint folder; the other arguments are those of
    :func:`load_model_case`, read against the ``config.json`` saved in the checkpoint (``fast``:
    :class:`RLlibPolicy`'s).
    """
    from ray.rllib.core.rl_module.rl_module import RLModule

    from agents.envs import WRAPPERS, make_env
    from agents.rllib import POLICY_ID, find_checkpoint

    checkpoint = find_checkpoint(path)
    config = json.loads((checkpoint / "config.json").read_text())
    recorded = config.get("wrapper") or {}
    trained = recorded.get("mode", "pso")
    if wrapper == "auto":
        wrapper = trained
    if wrapper not in WRAPPERS:
        raise ValueError(f"wrapper must be one of {list(WRAPPERS)} or 'auto', got {wrapper!r}")
    if _ACTION_KIND[trained] != _ACTION_KIND[wrapper]:
        raise ValueError(f"RLlib run {path} was trained with wrapper {trained!r}; wrapper "
                         f"{wrapper!r} gives its actions another meaning")
    env_config = SwarmConfig.from_dict(config["env"]).with_overrides(**(env_overrides or {}))
    shield_record = config.get("shield") or {}
    use_shield = bool(shield_record) if shield is None else bool(shield)
    env = make_env(env_config, wrapper, recorded.get("max_speed"), recorded.get("beta", 0.9),
                   shield=use_shield, shield_margin=float(shield_record.get("margin", 1e-3)))
    module_dir = checkpoint / "learner_group" / "learner" / "rl_module" / POLICY_ID
    module = RLModule.from_checkpoint(str(module_dir.resolve()))
    module.eval()
    agent = env.possible_agents[0]
    if module.observation_space.shape != env.observation_space(agent).shape:
        raise ValueError(f"RLlib run {path} takes observations of shape "
                         f"{module.observation_space.shape}, the env gives "
                         f"{env.observation_space(agent).shape}{_layout_hint(env)}")
    scale = config.get("obs_scale")
    obs_scale = None if scale is None else np.asarray(scale, dtype=np.float64)
    if obs_scale is not None and obs_scale.shape != module.observation_space.shape:
        raise ValueError(f"RLlib run {path}: obs_scale has shape {obs_scale.shape}, the module "
                         f"takes {module.observation_space.shape}")
    return env, RLlibPolicy(module, module.action_space, name or "rllib_ppo", obs_scale,
                            fast=fast)
