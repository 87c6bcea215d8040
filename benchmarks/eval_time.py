"""Wall time of the paper reproduction: 7 cases × R repeats per dynamics mode, 1 and 2 workers.

``python -m benchmarks.eval_time [--repeats 100] [--out results/bench]`` runs
``baselines.evaluate`` in-process for each (mode, workers) pair, checks that the results do
not depend on the worker count (nor, if ``--compare DIR`` is given, differ from a stored
reproduction's ``DIR/<mode>/summary.json``), and writes ``eval_time.json`` and ``eval_time.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections.abc import Sequence
from pathlib import Path

from baselines.cases import TABLE1_CASES
from baselines.evaluate import EvalConfig, evaluate


def _comparable(summary: dict) -> dict:
    return {c: {k: v for k, v in d.items()} for c, d in summary["cases"].items()}


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.eval_time", description=__doc__)
    p.add_argument("--repeats", type=int, default=100)
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--modes", nargs="+", default=["ideal", "physics"])
    p.add_argument("--out", type=Path, default=Path("results/bench"))
    p.add_argument("--compare", type=Path, default=None,
                   help="a reproduction folder whose <mode>/summary.json must match")
    args = p.parse_args(argv)
    rows = []
    for mode in args.modes:
        reference = None
        if args.compare is not None and (args.compare / mode / "summary.json").exists():
            reference = _comparable(json.loads((args.compare / mode / "summary.json")
                                               .read_text()))
        for workers in args.workers:
            cfg = EvalConfig(cases=TABLE1_CASES, repeats=args.repeats, workers=workers,
                             env={"dynamics": mode})
            start = time.perf_counter()
            summary = evaluate(cfg, progress=False)
            wall = time.perf_counter() - start
            got = json.loads(json.dumps(_comparable(summary)))
            same_as_first = reference is None or got == reference
            if reference is None:
                reference = got
            steps = len(TABLE1_CASES) * args.repeats * cfg.swarm_config().episode.max_steps
            rows.append({"mode": mode, "workers": workers, "wall_s": round(wall, 2),
                         "env_steps": steps, "steps_per_s": round(steps / wall),
                         "identical_results": same_as_first})
            print(f"{mode:8s} workers={workers}: {wall:7.1f} s  identical={same_as_first}",
                  flush=True)
    machine = {"cpus": os.cpu_count(), "python": platform.python_version(),
               "load_average": os.getloadavg(), "date": time.strftime("%Y-%m-%dT%H:%M:%S")}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "eval_time.json").write_text(json.dumps({"machine": machine, "runs": rows},
                                                        indent=1))
    lines = [f"`python -m benchmarks.eval_time --repeats {args.repeats}` — "
             f"{machine['cpus']} CPUs, {machine['date']}", "",
             "| mode | workers | wall time (s) | env-steps/s | results identical |",
             "|---|---:|---:|---:|---|"]
    lines += [f"| {r['mode']} | {r['workers']} | {r['wall_s']:.1f} | {r['steps_per_s']:,} | "
              f"{'yes' if r['identical_results'] else '**no**'} |" for r in rows]
    (args.out / "eval_time.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0 if all(r["identical_results"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
