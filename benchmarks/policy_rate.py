"""Inference cost of a learned policy: SB3 ``predict`` against ``DeterministicActor``.

``python -m benchmarks.policy_rate [--model results/ppo_shield] [--rounds R] [--out DIR]``

Interleaved rounds (each round times every variant once, in rotating order, so machine load
drifts over all of them alike), on the real observations of one physics episode of the model
(6 robots, normalized as in training):

==============  ==================================================================================
``predict``     ``model.predict(obs, deterministic=True)``: what ``ModelPolicy`` called before
``actor``       ``DeterministicActor``: the compiled forward pass in one fixed order of IEEE
                operations, the same bits on every CPU (what ``ModelPolicy`` calls)
``numpy``       the same MLP in NumPy float32 (BLAS: its rounding depends on the CPU; for the
                record, not used)
``policy_*``    the whole ``ModelPolicy.__call__`` (normalization, float64 actions), fast or not
==============  ==================================================================================

Per variant: median [min, max] µs per call (one call = one env step's actions for all robots),
and ``predict`` ÷ each variant per round. Writes ``DIR/policy_rate.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def _numpy_forward(actor: Any) -> Callable[[np.ndarray], np.ndarray]:
    layers = [(np.asarray(w).T.copy(), np.asarray(b).copy(), a) for w, b, a in actor.layers]

    def forward(obs: np.ndarray) -> np.ndarray:
        x = obs
        for weight, bias, activation in layers:
            x = x @ weight + bias
            if activation == "Tanh":
                x = np.tanh(x)
            elif activation == "ReLU":
                x = np.maximum(x, 0.0)
        return np.clip(x, actor.low, actor.high)

    return forward


def measure(model_path: Path, rounds: int, calls: int) -> dict[str, Any]:
    """Per-variant µs per call over ``rounds`` interleaved rounds of ``calls`` calls."""
    import torch

    from agents.policy import load_model_case

    torch.set_num_threads(1)
    env, fast = load_model_case(model_path, {"dynamics": "physics"})
    _, slow = load_model_case(model_path, {"dynamics": "physics"}, fast=False)
    observations: list[np.ndarray] = []
    obs, _ = env.reset(seed=0)
    while env.agents:
        batch = np.stack([obs[a] for a in env.agents])
        observations.append(batch)
        obs, *_ = env.step(dict(zip(env.agents, fast(batch), strict=True)))
    inputs = [fast.model_input(b) for b in observations]
    model, actor = fast.model, fast.actor
    numpy_forward = _numpy_forward(actor)
    variants: dict[str, Callable[[int], Any]] = {
        "predict": lambda i: model.predict(inputs[i], deterministic=True),
        "actor": lambda i: actor(inputs[i]),
        "numpy": lambda i: numpy_forward(inputs[i]),
        "policy_predict": lambda i: slow(observations[i]),
        "policy_fast": lambda i: fast(observations[i]),
    }
    predicted = [model.predict(x, deterministic=True)[0] for x in inputs]
    agreement = {}
    for name, forward in (("actor", actor), ("numpy", numpy_forward)):
        got = [forward(x) for x in inputs]
        agreement[name] = {
            "bit_equal_calls": sum(bool(np.array_equal(g, p)) for g, p in zip(got, predicted,
                                                                              strict=True)),
            "max_abs_error": max(float(np.abs(g - p).max()) for g, p in zip(got, predicted,
                                                                           strict=True))}
    names = list(variants)
    per_round: dict[str, list[float]] = {n: [] for n in names}
    n = len(inputs)
    for r in range(rounds):
        for name in names[r % len(names):] + names[:r % len(names)]:
            call = variants[name]
            start = time.perf_counter()
            for i in range(calls):
                call(i % n)
            per_round[name].append((time.perf_counter() - start) / calls * 1e6)
    out: dict[str, Any] = {"model": str(model_path), "rounds": rounds, "calls": calls,
                           "robots": int(inputs[0].shape[0]), "calls_compared": n,
                           "agreement_with_predict": agreement, "variants": {}}
    for name in names:
        v = np.array(per_round[name])
        ratio = np.array(per_round["predict"]) / v
        out["variants"][name] = {"us_median": float(np.median(v)), "us_min": float(v.min()),
                                 "us_max": float(v.max()),
                                 "predict_over_this_median": float(np.median(ratio))}
    return out


def markdown(result: dict[str, Any]) -> str:
    lines = ["# Learned-policy inference: µs per step (all robots' actions)", "",
             f"`python -m benchmarks.policy_rate` on `{result['model']}`, "
             f"{result['robots']} robots, {result['rounds']} interleaved rounds of "
             f"{result['calls']} calls (the observations of one physics episode).", "",
             "| variant | µs per call, median [min, max] | predict ÷ variant (per round, median) |",
             "|---|---|---|"]
    for name, v in result["variants"].items():
        lines.append(f"| {name} | {v['us_median']:.1f} [{v['us_min']:.1f}, {v['us_max']:.1f}] | "
                     f"{v['predict_over_this_median']:.2f} |")
    agree = result["agreement_with_predict"]
    lines += ["", "Against `predict` on every observation of the episode "
              f"({result['calls_compared']} calls): " + "; ".join(
                  f"`{name}` bit-equal on {a['bit_equal_calls']} calls, max |Δ| "
                  f"{a['max_abs_error']:.2g}" for name, a in agree.items())
              + ". `actor` rounds each layer to float32 as `predict` does, but sums in one fixed "
              "order in float64, so it gives the same bits on every CPU "
              "(`tests/test_policy_fast.py`); `predict` and `numpy` go through a BLAS whose "
              "summation order depends on the CPU."]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    p = argparse.ArgumentParser(prog="python -m benchmarks.policy_rate",
                                description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, default=Path("results/ppo_shield"))
    p.add_argument("--rounds", type=int, default=15)
    p.add_argument("--calls", type=int, default=300)
    p.add_argument("--out", type=Path, default=None, help="write policy_rate.json/.md here")
    args = p.parse_args(argv)
    result = measure(args.model, args.rounds, args.calls)
    text = markdown(result)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "policy_rate.json").write_text(json.dumps(result, indent=1) + "\n")
        (args.out / "policy_rate.md").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
