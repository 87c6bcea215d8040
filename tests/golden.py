"""Golden episodes: fingerprints of whole episodes, so speed work cannot change results.

``python -m tests.golden`` rewrites ``tests/data/golden.json``; do that only for a deliberate
change of behaviour, and say so in the commit.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

import swarm_env

GOLDEN = Path(__file__).parent / "data" / "golden.json"
RUNS = [(dyn, policy, seed) for dyn in ("ideal", "physics") for policy in ("random", "dvc",
        "original_rpso_rho1") for seed in (0, 1)]


def fingerprint(dynamics: str, policy_name: str, seed: int, steps: int = 300,
                **env_kwargs: object) -> str:
    """SHA-256 of every observation, reward and flag of one episode (``policy_name``:
    ``"random"``, ``"dvc"`` or a case of ``baselines.cases``; ``env_kwargs``: more env
    keywords, so other tests fingerprint scenarios and options the same way)."""
    from baselines.cases import make_policy
    from swarm_env.policy import act

    env = swarm_env.parallel_env(dynamics=dynamics, max_steps=steps, **env_kwargs)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    policy = None
    if policy_name != "random":
        case = "adapted_rpso_dvc" if policy_name == "dvc" else policy_name
        policy = make_policy(case, env)
        policy.reset(seed=seed)
    h = hashlib.sha256()
    h.update(np.stack([obs[a] for a in env.agents]).tobytes())
    while env.agents:
        if policy is None:
            actions = {a: rng.uniform(-1.0, 3.0, 2) for a in env.agents}
        else:
            actions = act(policy, obs, list(env.agents))
        obs, rew, term, trunc, _ = env.step(actions)
        for a in sorted(obs):
            h.update(obs[a].tobytes())
            h.update(np.float64(rew[a]).tobytes())
            h.update(bytes([term[a], trunc[a]]))
    h.update(env.world.positions.tobytes())
    return h.hexdigest()


def compute() -> dict[str, str]:
    return {f"{d}/{p}/{s}": fingerprint(d, p, s) for d, p, s in RUNS}


if __name__ == "__main__":
    GOLDEN.write_text(json.dumps(compute(), indent=1) + "\n")
    print(f"wrote {GOLDEN}")
