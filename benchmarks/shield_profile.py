"""Where the SafetyShield's time goes: its rule kernel and its reports, inside real steps and
replayed alone on the very same inputs.

``python -m benchmarks.shield_profile [--rounds R] [--out DIR]`` (``make bench`` does not run
it; ``--out`` writes ``DIR/shield_profile.json`` and ``DIR/shield_profile.md``). Per dynamics
mode and action source (random actions, DVC's commands) it records the replay episodes of
:class:`benchmarks.safety_block.ShieldReplayLoop` and then, per round, runs one of them through
the shield with a timer around the rule's compiled call and one around the per-robot reports,
keeping a copy of each call's inputs, and right after replays those inputs alone: the kernel
on the copied arrays, the reports on copies of the step's ``infos``. The two sides of a round
work on identical inputs a few milliseconds apart, so the difference is what the env's work
between the calls costs them (cold caches, branch history), not the host's moment.

==========================  ====================================================================
column                      meaning (µs per step, median of rounds, ``perf_counter_ns``)
==========================  ====================================================================
kernel in steps             the rule's compiled call inside ``env.step`` (less one timer call)
kernel alone                the same calls, inputs copied, replayed back to back
reports in steps            ``SafetyShield._report`` after each step (less one timer call)
reports alone               the same calls on copies of the steps' ``infos``
robots scaled               mean robots scaled per step (of 6)
==========================  ====================================================================

It measures the shield's parts, not its overhead per step (``benchmarks.step_rate
--safety-only`` does, against the bare env): the rule's Python around the call, the wrapper
and the env's hook are not in it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["profile", "profile_markdown"]

MODES = ("ideal", "physics")
ACTIONS = ("random", "dvc")
DEFAULT_ROUNDS = 30
_ns = time.perf_counter_ns


def _timer_ns() -> float:
    """One ``perf_counter_ns`` call's own cost (ns), subtracted from each timed call."""
    t0 = _ns()
    for _ in range(10_000):
        _ns()
    return (_ns() - t0) / 10_000


def _profile_one(mode: str, actions: str, rounds: int, starts: list[np.ndarray]
                 ) -> dict[str, Any]:
    from benchmarks.safety_block import ShieldReplayLoop, _shielded

    loop = ShieldReplayLoop(f"profile_{mode}_{actions}", "safety", _shielded(dynamics=mode),
                            actions=actions, start_positions=starts)
    loop.setup()
    shield = loop.shielded
    kw, given, _ = loop.episodes[0]
    shield.reset(**kw)
    shield.step(given[0])  # resolves the kernel's compiled entry
    kernel = shield._kernel
    if kernel is None:
        raise RuntimeError("the shield resolved no kernel entry in its first step")
    report = shield._report
    timer = _timer_ns()
    kernel_calls: list[tuple[np.ndarray, ...]] = []
    report_calls: list[tuple[dict[str, dict[str, Any]], list[str], np.ndarray, int]] = []
    spent = [0.0, 0.0]

    def timed_kernel(*args: np.ndarray) -> int:
        kernel_calls.append(tuple(a.copy() for a in args))
        t0 = _ns()
        out = kernel(*args)
        spent[0] += _ns() - t0 - timer
        return out

    def timed_report(infos: dict[str, dict[str, Any]], agents: list[str]) -> None:
        report_calls.append(({a: dict(infos[a]) for a in agents}, agents, shield._out.copy(),
                             shield._flagged))
        t0 = _ns()
        report(infos, agents)
        spent[1] += _ns() - t0 - timer

    columns: dict[str, list[float]] = {k: [] for k in (
        "kernel_in_steps", "kernel_alone", "reports_in_steps", "reports_alone")}
    scaled = steps_total = 0
    shield._report = timed_report
    try:
        for r in range(rounds):
            kw, given, _ = loop.episodes[r % len(loop.episodes)]
            kernel_calls.clear()
            report_calls.clear()
            spent[:] = [0.0, 0.0]
            shield.reset(**kw)
            shield._kernel = timed_kernel
            for step_actions in given:
                shield.step(step_actions)
                scaled += int(np.count_nonzero(shield._out[:, 1]))
            shield._kernel = kernel
            n = len(given)
            steps_total += n
            if len(kernel_calls) != n or len(report_calls) != n:
                raise RuntimeError(f"{mode}/{actions}: {len(kernel_calls)} kernel and "
                                   f"{len(report_calls)} report calls in {n} steps")
            columns["kernel_in_steps"].append(spent[0] / n / 1e3)
            columns["reports_in_steps"].append(spent[1] / n / 1e3)
            t0 = _ns()
            for args in kernel_calls:
                kernel(*args)
            columns["kernel_alone"].append((_ns() - t0) / n / 1e3)
            kept = shield._out, shield._flagged
            t0 = _ns()
            for infos, agents, out, flagged in report_calls:
                shield._out, shield._flagged = out, flagged
                report(infos, agents)
            columns["reports_alone"].append((_ns() - t0) / n / 1e3)
            shield._out, shield._flagged = kept
    finally:
        shield._report = report
        shield._kernel = kernel
    return {"mode": mode, "actions": actions, "rounds": rounds,
            "steps_per_round": steps_total / rounds,
            "robots_scaled_per_step": scaled / steps_total,
            **{k: {"median": statistics.median(v), "q1": float(np.quantile(v, 0.25)),
                   "q3": float(np.quantile(v, 0.75))} for k, v in columns.items()}}


def profile(rounds: int = DEFAULT_ROUNDS, modes: Sequence[str] = MODES,
            actions: Sequence[str] = ACTIONS, start_pool: int = 8) -> list[dict[str, Any]]:
    """One row per (mode, action source): the columns of the module docstring."""
    from benchmarks.step_rate import default_start_positions

    if not isinstance(rounds, int) or rounds < 1:
        raise ValueError(f"rounds must be a positive int, got {rounds!r}")
    starts = default_start_positions(start_pool)
    return [_profile_one(m, a, rounds, starts) for m in modes for a in actions]


def profile_markdown(rows: list[dict[str, Any]]) -> str:
    """The rows as a Markdown table (µs per step, median [q1, q3] of rounds)."""
    def cell(c: dict[str, float]) -> str:
        return f"{c['median']:.2f} [{c['q1']:.2f}, {c['q3']:.2f}]"

    lines = ["| dynamics | actions | robots scaled per step | kernel in steps µs | kernel alone µs "
             "| reports in steps µs | reports alone µs |", "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['mode']} | {r['actions']} | {r['robots_scaled_per_step']:.2f} | "
                     f"{cell(r['kernel_in_steps'])} | {cell(r['kernel_alone'])} | "
                     f"{cell(r['reports_in_steps'])} | {cell(r['reports_alone'])} |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (module docstring)."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.shield_profile",
                                description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=DEFAULT_ROUNDS,
                   help="rounds per row (each one recorded episode and its replay)")
    p.add_argument("--out", type=Path, default=None,
                   help="write shield_profile.json and shield_profile.md here")
    args = p.parse_args(argv)
    if args.rounds < 1:
        p.error(f"--rounds must be at least 1, got {args.rounds}")
    rows = profile(args.rounds)
    command = "python -m benchmarks.shield_profile " + " ".join(sys.argv[1:] if argv is None
                                                                 else argv)
    head = (f"`{command.strip()}` — {time.strftime('%Y-%m-%dT%H:%M:%S%z')}, "
            f"{args.rounds} rounds per row; µs per step, median [q1, q3] of rounds.\n\n")
    text = head + profile_markdown(rows)
    print(text, end="")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "shield_profile.json").write_text(json.dumps(
            {"command": command.strip(), "rows": rows}, indent=1))
        (args.out / "shield_profile.md").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
