"""Robot-steps/s of the batched env's compiled step against its loop of single envs, per
scenario option, in one run (issue 15: each option's speed-up over the loop fallback).

``python -m benchmarks.batched_options [--num-envs 64] [--rounds 3] [--steps 20] [--only K]``

For every configuration below, two :class:`~swarm_env.vector.BatchedSwarmEnv` of B envs (the
compiled step, and ``loop=True``: B single envs stepped one by one, the fallback) run the
``adapted_rpso_dvc`` controller (``act_envs``, untimed) on the default course, ``dynamics``
ideal; only ``step`` is timed, in CPU seconds of this process (``time.process_time``), in
alternating rounds of ``--steps`` steps each, from a warm start (one untimed round: numba
compiles). Robot-steps count every robot slot of every env (B × 6). The speed-up is the median
over rounds of the per-round ratio.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from typing import Any

import numpy as np

from baselines.cases import make_policy
from swarm_env.vector import BatchedFallbackWarning, BatchedSwarmEnv

CONFIGS: dict[str, dict[str, Any]] = {
    "default": {},
    "position_noise": {"position_noise": 0.05},
    "cost_noise": {"cost_noise": 0.1},
    "range_noise": {"range_noise": 0.05},
    "sector_dropout": {"sector_dropout": 0.1},
    "all_noise": {"position_noise": 0.05, "cost_noise": 0.1, "range_noise": 0.05,
                  "sector_dropout": 0.1},
    "comm_range": {"comm_range": 5.0},
    "comm_delay": {"comm_delay": 3},
    "comm_range_delay_decay": {"comm_range": 5.0, "comm_delay": 2, "memory": "decay",
                               "memory_decay": 0.01},
    "goal": {"scenario": "goal"},
    "moving_linear": {"scenario": "moving_source", "source_motion": "linear",
                      "source_speed": 0.05},
    "moving_waypoints": {"scenario": "moving_source", "source_motion": "waypoints",
                         "source_speed": 0.05},
    "robot_ranges": {"robot_ranges": True},
    "robot_ranges_noise": {"robot_ranges": True, "range_noise": 0.05, "sector_dropout": 0.1},
}


class _Run:
    def __init__(self, num_envs: int, loop: bool, kw: dict[str, Any]) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", BatchedFallbackWarning)
            self.env = BatchedSwarmEnv(num_envs, loop=loop, dynamics="ideal", **kw)
        self.policy = make_policy("adapted_rpso_dvc", self.env.template)
        self.policy.reset_envs(range(num_envs))
        self.obs, info = self.env.reset(seed=0)
        self.live = info["live"]

    def run(self, steps: int) -> float:
        total = 0.0
        for _ in range(steps):
            actions = self.policy.act_envs(self.obs, self.live)
            t0 = time.process_time()
            self.obs, _, _, _, info = self.env.step(actions)
            total += time.process_time() - t0
            self.live = info["live"]
            if info["reset"].any():
                self.policy.reset_envs(info["seed"].tolist())
        return total


def measure(name: str, kw: dict[str, Any], num_envs: int, rounds: int,
            steps: int) -> dict[str, Any]:
    fast, loop = _Run(num_envs, False, kw), _Run(num_envs, True, kw)
    fast.run(2)
    loop.run(2)
    robots = num_envs * fast.env.n_robots * steps
    rf, rl = [], []
    for _ in range(rounds):
        rf.append(robots / fast.run(steps))
        rl.append(robots / loop.run(steps))
    return {"name": name, "fast": fast.env.fast, "reason": fast.env.fallback_reason,
            "fast_rate": statistics.median(rf), "loop_rate": statistics.median(rl),
            "speedup": statistics.median(np.divide(rf, rl))}


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.batched_options",
                                     description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--only", nargs="*", choices=list(CONFIGS), default=None)
    args = parser.parse_args()
    print(f"B = {args.num_envs}, {args.rounds} rounds of {args.steps} steps, CPU time, "
          "adapted_rpso_dvc, ideal")
    print(f"{'configuration':<24} {'compiled':>14} {'loop':>12} {'speed-up':>9}")
    for name in args.only or CONFIGS:
        r = measure(name, CONFIGS[name], args.num_envs, args.rounds, args.steps)
        tag = "" if r["fast"] else f"  (not compiled: {r['reason']})"
        print(f"{name:<24} {r['fast_rate']:>14,.0f} {r['loop_rate']:>12,.0f} "
              f"{r['speedup']:>8.1f}x{tag}", flush=True)


if __name__ == "__main__":
    main()
