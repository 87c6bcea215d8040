"""The fast SB3 inference path: ``DeterministicActor`` is ``predict(deterministic=True)`` up to
float32 rounding, and the same bits on every CPU.

Real models: the committed ``results/ppo`` and ``results/ppo_shield`` (64×64 tanh MLPs) and
freshly built SB3 policies of other shapes; real observations from real episodes; the ISA check
compiles the kernel for other CPU targets in real subprocesses.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
from stable_baselines3 import PPO, SAC  # noqa: E402

from agents.envs import make_env  # noqa: E402
from agents.policy import (  # noqa: E402
    DeterministicActor,
    ModelPolicy,
    _mlp_forward_kernel,
    _mlp_forward_numpy,
    load_model_case,
)
from swarm_env.config import SwarmConfig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODELS = [ROOT / "results" / "ppo", ROOT / "results" / "ppo_shield"]
# predict's float32 layers (torch's sgemm and tanh) and the actor's round differently: a float32
# rounding or two per layer, ~7e-7 on the committed models' actions of order 1 (measured)
CLOSE = {"rtol": 1e-5, "atol": 2e-6}


def _batches(obs_dim: int, seed: int = 0) -> list[np.ndarray]:
    """Random float32 batches of 1–30 rows, small to huge values (past the action clip)."""
    rng = np.random.default_rng(seed)
    out = [np.zeros((1, obs_dim), np.float32), np.full((6, obs_dim), 1e4, np.float32),
           np.full((6, obs_dim), -1e4, np.float32)]
    for _ in range(60):
        n = int(rng.integers(1, 31))
        out.append((rng.normal(size=(n, obs_dim)) * rng.uniform(0.01, 20)).astype(np.float32))
    return out


def _digest(actor: DeterministicActor, obs_dim: int) -> str:
    h = hashlib.sha256()
    for batch in _batches(obs_dim, seed=7):
        h.update(actor(batch).tobytes())
    return h.hexdigest()


_DIGEST_SCRIPT = """
import sys
sys.path.insert(0, {root!r}); sys.path.insert(0, {tests!r})
from agents.policy import load_model_case
from test_policy_fast import _digest
env, policy = load_model_case({model!r}, {{"max_steps": 5}})
print(_digest(policy.actor, policy.obs_dim))
"""


@pytest.mark.parametrize("path", MODELS, ids=lambda p: p.name)
def test_committed_models_act_as_predict(path: Path):
    env, policy = load_model_case(path, {"max_steps": 40})
    assert policy.fast and isinstance(policy.actor, DeterministicActor)
    model = policy.model
    for batch in _batches(model.observation_space.shape[0]):
        expected, _ = model.predict(batch, deterministic=True)
        got = policy.actor(batch)
        assert got.dtype == expected.dtype == np.float32 and got.shape == expected.shape
        np.testing.assert_allclose(got, expected, **CLOSE)


def test_the_actor_gives_the_same_bits_for_every_cpu_target(tmp_path: Path):
    """The kernel compiled for the generic x86-64, Haswell (AVX2, FMA) and Skylake-AVX512
    targets, and the NumPy path without numba, all give the host compilation's bits: no
    reduction order, fused multiply-add or vector width enters the result."""
    _, policy = load_model_case(MODELS[1], {"max_steps": 5})
    expected = _digest(policy.actor, policy.obs_dim)
    script = _DIGEST_SCRIPT.format(root=str(ROOT), tests=str(ROOT / "tests"),
                                   model=str(MODELS[1]))
    runs = {"generic": {"NUMBA_CPU_NAME": "generic"}, "haswell": {"NUMBA_CPU_NAME": "haswell"},
            "skylake-avx512": {"NUMBA_CPU_NAME": "skylake-avx512"},
            "no numba": {"SWARM_ENV_NO_NUMBA": "1"}}
    for name, extra in runs.items():
        env = {**os.environ, **extra, "NUMBA_CACHE_DIR": str(tmp_path / name.replace(" ", "_"))}
        out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                             text=True, timeout=300)
        assert out.returncode == 0, out.stderr[-2000:]
        assert out.stdout.split()[-1] == expected, name


@pytest.mark.skipif(_mlp_forward_kernel is None, reason="numba is not installed")
@pytest.mark.parametrize("activation", [torch.nn.Tanh, torch.nn.ReLU])
def test_the_kernel_and_the_numpy_path_agree_bit_for_bit(activation: type):
    from agents.envs import make_vec_env

    venv = make_vec_env(lambda: make_env(SwarmConfig().with_overrides(n_robots=2,
                                                                       max_steps=5)), n_envs=1)
    model = PPO("MlpPolicy", venv, seed=4, device="cpu",
                policy_kwargs={"activation_fn": activation, "net_arch": [32, 16, 8]})
    actor = DeterministicActor.from_policy(model.policy)
    for batch in _batches(model.observation_space.shape[0], seed=3):
        out = np.empty((batch.shape[0], 2), np.float32)
        _mlp_forward_kernel(batch, actor._weights, actor._biases, actor._table, out)
        np.testing.assert_array_equal(out, _mlp_forward_numpy(batch, actor._weights,
                                                              actor._biases, actor._table))
    venv.close()


@pytest.mark.parametrize("dynamics", ["ideal", "physics"])
def test_fast_and_predict_agree_on_an_episode(dynamics: str):
    """On real observations (normalized as in training), step by step, the two paths agree to
    float32 rounding (the episode follows the fast path's actions)."""
    env, fast = load_model_case(MODELS[1], {"dynamics": dynamics, "max_steps": 60})
    _, slow = load_model_case(MODELS[1], {"dynamics": dynamics, "max_steps": 60}, fast=False)
    assert fast.fast and not slow.fast
    obs, _ = env.reset(seed=5)
    steps = 0
    while env.agents:
        batch = np.stack([obs[a] for a in env.agents])
        a_fast, a_slow = fast(batch), slow(batch)
        np.testing.assert_allclose(a_fast, a_slow, **CLOSE)
        assert a_fast.dtype == np.float64 and a_fast.shape == (len(env.agents), 2)
        obs, *_ = env.step(dict(zip(env.agents, a_fast, strict=True)))
        steps += 1
    assert steps == 60


@pytest.mark.parametrize("activation", [torch.nn.Tanh, torch.nn.ReLU])
def test_other_mlp_shapes_act_as_predict(activation: type):
    env = make_env(SwarmConfig().with_overrides(n_robots=2, max_steps=5))
    from agents.envs import make_vec_env

    venv = make_vec_env(lambda: make_env(SwarmConfig().with_overrides(n_robots=2,
                                                                       max_steps=5)), n_envs=1)
    model = PPO("MlpPolicy", venv, seed=3, device="cpu",
                policy_kwargs={"activation_fn": activation, "net_arch": [32, 16, 8]})
    actor = DeterministicActor.from_policy(model.policy)
    assert actor is not None and [layer[2] for layer in actor.layers] == [
        activation.__name__] * 3 + [None]
    for batch in _batches(model.observation_space.shape[0], seed=1):
        expected, _ = model.predict(batch, deterministic=True)
        np.testing.assert_allclose(actor(batch), expected, **CLOSE)
    with torch.no_grad():  # outputs far outside [-1, 1]: the clip to the action space acts
        model.policy.action_net.weight.mul_(100.0)
    actor = DeterministicActor.from_policy(model.policy)
    clipped = 0
    for batch in _batches(model.observation_space.shape[0], seed=2):
        expected, _ = model.predict(batch, deterministic=True)
        # 100× the head's weights: 100× the rounding of its sums (where they cancel to ~0)
        np.testing.assert_allclose(actor(batch), expected, rtol=CLOSE["rtol"],
                                   atol=100 * CLOSE["atol"])
        clipped += int(np.sum(np.abs(expected) == 1.0))
    assert clipped > 100
    venv.close()
    env.close()


def test_a_bad_layer_stack_or_batch_is_refused():
    w = np.zeros((4, 3), np.float32)
    with pytest.raises(ValueError, match="width 4"):
        DeterministicActor([(w, np.zeros(4, np.float32), "Tanh"),
                            (np.zeros((2, 5), np.float32), np.zeros(2, np.float32), None)],
                           -np.ones(2), np.ones(2), (2,))
    with pytest.raises(ValueError, match="activation"):
        DeterministicActor([(w, np.zeros(4, np.float32), "GELU")], -np.ones(4), np.ones(4), (4,))
    actor = DeterministicActor([(w, np.zeros(4, np.float32), None)], -np.ones(4), np.ones(4),
                               (4,))
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        actor(np.zeros((2, 5), np.float32))


def test_unsupported_policies_fall_back_to_predict():
    from agents.envs import make_vec_env

    venv = make_vec_env(lambda: make_env(SwarmConfig().with_overrides(n_robots=2,
                                                                       max_steps=5)), n_envs=1)
    sac = SAC("MlpPolicy", venv, seed=0, device="cpu", learning_starts=0, buffer_size=100)
    assert DeterministicActor.from_policy(sac.policy) is None  # squashed actor: not reproduced
    policy = ModelPolicy(sac, "sac")
    assert not policy.fast
    batch = _batches(sac.observation_space.shape[0])[5]
    expected, _ = sac.predict(batch, deterministic=True)
    np.testing.assert_array_equal(policy(batch), expected.astype(np.float64))
    # a PPO with an extractor other than flatten is not reproduced either
    ppo = PPO("MlpPolicy", venv, device="cpu", policy_kwargs={"net_arch": [8]})
    ppo.policy.pi_features_extractor = torch.nn.Identity()
    assert DeterministicActor.from_policy(ppo.policy) is None
    venv.close()


def test_wrapper_beta_override_retunes_the_action_wrapper():
    env, _ = load_model_case(MODELS[0], {"dynamics": "physics", "dt": 0.5}, beta=0.4)
    assert env.tuning.omega == pytest.approx(0.6) and env.tuning.dt == 0.5
    with pytest.raises(ValueError, match="step 3"):  # the recorded β cannot drive Δt = 0.5
        load_model_case(MODELS[0], {"dynamics": "physics", "dt": 0.5})


def test_the_committed_rllib_models_act_as_forward_inference():
    """RLlib's PPO module through :func:`agents.policy.rllib_actor` (the same kernel, so the
    same bits on every CPU) against its own torch ``forward_inference``."""
    pytest.importorskip("ray.rllib")
    from agents.policy import load_rllib_case

    run = ROOT / "results" / "compare" / "runs" / "rllib_ppo" / "seed_0"
    _, fast = load_rllib_case(run, {"max_steps": 5})
    _, slow = load_rllib_case(run, {"max_steps": 5}, fast=False)
    assert fast.fast and not slow.fast
    for batch in _batches(fast.obs_dim, seed=5):
        got = fast(batch)
        assert got.dtype == np.float64 and got.shape == (batch.shape[0], 2)
        np.testing.assert_allclose(got, slow(batch), **CLOSE)


def test_the_actor_tanh_is_within_a_few_ulps_and_the_same_compiled():
    """``_tanh`` (no C library) against ``math.tanh``: within 4 float64 ulps, the same float32
    after rounding, odd, saturating; its compiled copy gives the same bits."""
    import math

    from agents.policy import _tanh

    rng = np.random.default_rng(11)
    xs = np.concatenate([rng.uniform(-1, 1, 20000), rng.uniform(-25, 25, 20000),
                         rng.normal(0, 0.05, 5000), [0.25, -0.25, np.nextafter(0.25, 0), 19.9,
                                                     20.0, 21.0, 1e4, 1e-300, 5e-324]])
    from agents.policy import _tanh_kernel

    compiled = _tanh_kernel is not None
    for x in xs:
        got, ref = _tanh(float(x)), math.tanh(float(x))
        assert abs(got - ref) <= 4 * math.ulp(ref), x
        assert np.float32(got) == np.float32(ref), x
        assert _tanh(-float(x)) == -got
        if compiled:
            assert _tanh_kernel(float(x)) == got
    assert _tanh(np.inf) == 1.0 and _tanh(-np.inf) == -1.0
    assert math.copysign(1.0, _tanh(-0.0)) == -1.0
