"""The evaluation's episodes through the batched env: one :class:`BatchedSwarmEnv` per case.

:func:`run_case` runs a case's episodes (a list of seeds) as the envs of one
:class:`~swarm_env.vector.BatchedSwarmEnv` (``autoreset_mode="disabled"``: env b runs seed
``seeds[b]`` once), the case's policy acting on every live robot of every env at once
(:meth:`~baselines.policies._ScriptedPolicy.act_envs`, env b's stream seeded with its seed),
and returns the :class:`~swarm_env.policy.EpisodeResult` of each seed — exactly what
:func:`swarm_env.policy.rollout` gives, field for field (the fitness curve padded with its
last value once every robot is disabled, ``steps`` the steps run).

:func:`batched_backend` is :mod:`baselines.evaluate`'s default backend (``--backend batched``;
the same signature as :func:`~baselines.evaluate.local_backend`) and gives the same journal,
CSVs and summary as the local one, byte for byte. It groups the tasks by case, splits each
case's seeds into chunks (one per worker, at most :data:`MAX_CHUNK` episodes), and runs the
chunks in this process (``workers == 1``) or on a pool; a chunk's episodes reach the journal
when the chunk ends, so an interrupted evaluation keeps every finished chunk. What it cannot
batch runs through ``local_backend``'s episode function, one episode at a time
(:func:`unbatchable_reason`, said on stderr once per case): a learned model (``cfg.models``), a
policy without ``act_envs``, an env configuration off the batched env's fast path, and a
study's own episode runner (:class:`~baselines.evaluate.EpisodeRunner`).

``python -m baselines.batched_eval --compare results`` times the paper's reproduction
(7 cases × 100 repeats × 2 modes) through it and checks its ``episodes.csv`` and
``fitness_curves.csv.gz`` against the committed ones byte for byte. Bad options (``--repeats``
< 1, ``--workers`` < 0, a ``--modes`` value that is not a dynamics mode, a ``--compare`` folder
without a mode's two CSVs, a ``--json`` path whose folder does not exist) are one line
``error: …`` and exit 2, before any episode runs; exit 1 means a comparison found a difference.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import resource
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.cases import TABLE1_CASES, make_policy
from baselines.evaluate import (
    EvalConfig,
    Finished,
    Task,
    _init_worker,
    _run_one,
    run_episodes,
    summarize,
    write_outputs,
)
from baselines.pool import results_of, worker_pool
from swarm_env.config import ConfigError
from swarm_env.env import SwarmEnv
from swarm_env.policy import EpisodeResult
from swarm_env.vector import BatchedSwarmEnv, fallback_reason

__all__ = ["MAX_CHUNK", "batched_backend", "run_case", "unbatchable_reason"]


def run_case(case: str, seeds: Sequence[int], cfg: EvalConfig) -> list[EpisodeResult]:
    """The episodes of ``case`` for ``seeds`` (env and policy seeded with each), in order."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        return []
    venv = BatchedSwarmEnv(len(seeds), autoreset_mode="disabled", **cfg.env)
    policy = make_policy(case, venv.template, cfg.policy)
    if not hasattr(policy, "act_envs"):
        raise TypeError(f"case {case!r}: its policy has no act_envs (not batchable)")
    obs, info = venv.reset(seed=seeds)
    policy.reset_envs(seeds)
    horizon = venv.max_steps
    fitness = np.empty((horizon + 1, len(seeds)))
    collided = np.empty((horizon + 1, len(seeds)), dtype=np.int64)
    steps = np.zeros(len(seeds), dtype=np.int64)
    fitness[0], collided[0] = info["swarm"]["fitness"], info["swarm"]["n_collided"]
    live = info["live"]
    layers = info["swarm"]["layers_passed"]
    for k in range(1, horizon + 1):
        if not live.any():  # every episode over: the rest of each curve repeats
            fitness[k:] = fitness[k - 1]
            collided[k:] = collided[k - 1]
            break
        obs, _, _, _, info = venv.step(policy.act_envs(obs, live))
        steps += info["acted"].any(axis=1)
        metrics = info["swarm"]
        fitness[k], collided[k] = metrics["fitness"], metrics["n_collided"]
        layers = metrics["layers_passed"]
        live = info["live"]
    venv.close()
    out = []
    for b, seed in enumerate(seeds):
        curve = fitness[:, b].tolist()
        hits = collided[:, b].tolist()
        out.append(EpisodeResult(seed=seed, fitness=curve, collided=hits,
                                 final_fitness=curve[-1], final_collided=hits[-1],
                                 layers_passed=int(layers[b]), steps=int(steps[b])))
    return out


_RUNNER = "a study's own episode runner"
MAX_CHUNK = 128
"""Most episodes in one batched env: a chunk's episodes reach the journal when it ends, so an
interrupted run keeps every finished chunk (and the batched speed is flat beyond ~100 envs)."""


def unbatchable_reason(case: str, cfg: EvalConfig | Any) -> str | None:
    """Why ``case`` under ``cfg`` runs episode by episode, or None if it runs batched: a
    study's own episode runner, a learned model, a policy without ``act_envs``, or an env
    configuration off the batched env's fast path (its
    :func:`~swarm_env.vector.fallback_reason`; the episodes would be the same, not faster,
    and one by one they are journaled one by one)."""
    if hasattr(cfg, "run_episode"):
        return _RUNNER
    if case in cfg.models:
        return "a learned model"
    env = SwarmEnv(**cfg.env)
    try:
        reason = fallback_reason(env)
        if reason is not None:
            return f"off the batched fast path: {reason}"
        if not hasattr(make_policy(case, env, cfg.policy), "act_envs"):
            return "its policy has no act_envs"
    finally:
        env.close()
    return None


def _run_chunk(job: tuple[str, list[int], EvalConfig]) -> list[Finished]:
    case, seeds, cfg = job
    return [(case, r) for r in run_case(case, seeds, cfg)]


def _warm_up(cfg: EvalConfig, case: str) -> None:
    """Compile (or load) the kernels once, before a pool forks, so no worker repeats it."""
    run_case(case, [0], EvalConfig(cases=(case,), repeats=1, env={**cfg.env, "max_steps": 2},
                                   policy=cfg.policy))


def batched_backend(tasks: Sequence[Task], workers: int) -> Iterator[Finished]:
    """The tasks through the batched env (module docstring); the results of a chunk come
    back when the chunk finishes."""
    if not tasks:
        return
    groups: dict[tuple[str, int], tuple[EvalConfig, list[int]]] = {}
    single: list[Task] = []
    reasons: dict[tuple[str, int], str | None] = {}
    for case, seed, cfg in tasks:
        key = (case, id(cfg))
        if key not in reasons:
            reasons[key] = unbatchable_reason(case, cfg)
        if reasons[key] is None:
            groups.setdefault(key, (cfg, []))[1].append(seed)
        else:
            single.append((case, seed, cfg))
    for (case, _), reason in sorted(reasons.items(), key=lambda kv: kv[0][0]):
        if reason is not None and reason != _RUNNER:  # a study's runner: by design
            print(f"batched_backend: case {case!r} runs episode by episode ({reason})",
                  file=sys.stderr)
    jobs = []
    parts = max(1, workers)
    for (case, _), (cfg, seeds) in groups.items():
        size = min(-(-len(seeds) // parts), MAX_CHUNK)
        jobs += [(case, seeds[i:i + size], cfg) for i in range(0, len(seeds), size)]
    if workers <= 1 or len(jobs) + len(single) <= 1:
        _init_worker()
        for job in jobs:
            yield from _run_chunk(job)
        for task in single:
            yield _run_one(task)
        return
    if jobs:
        _warm_up(jobs[0][2], jobs[0][0])
    with worker_pool(min(workers, len(jobs) + len(single)), initializer=_init_worker) as pool:
        for chunk in results_of(pool.imap_unordered(_run_chunk, jobs, chunksize=1)):
            yield from chunk
        yield from results_of(pool.imap_unordered(_run_one, single, chunksize=1))


# --- the reproduction through the batched env --------------------------------------------
def _csv_texts(out: Path) -> tuple[str, str]:
    with gzip.open(out / "fitness_curves.csv.gz", "rt", newline="") as fh:
        curves = fh.read()
    return (out / "episodes.csv").read_text(), curves


def _cpu_seconds() -> float:
    """User + system CPU seconds of this process and its finished children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _configs(args: argparse.Namespace) -> list[tuple[str, EvalConfig]]:
    """Each mode's evaluation, every option checked before anything runs (ConfigError naming
    the option and the value)."""
    for name in ("repeats", "workers"):
        try:
            EvalConfig(cases=TABLE1_CASES, **{name: getattr(args, name)})
        except ConfigError as err:
            raise ConfigError(f"--{name}: {err}") from None
    configs = []
    for mode in args.modes:
        try:
            configs.append((mode, EvalConfig(cases=TABLE1_CASES, repeats=args.repeats,
                                             workers=args.workers, env={"dynamics": mode})))
        except ConfigError as err:
            raise ConfigError(f"--modes {mode}: {err}") from None
        if args.compare is not None:
            missing = [str(args.compare / mode / name)
                       for name in ("episodes.csv", "fitness_curves.csv.gz")
                       if not (args.compare / mode / name).is_file()]
            if missing:
                raise ConfigError(f"--compare {args.compare}: no {', '.join(missing)}")
    if args.json is not None and (args.json.is_dir() or not args.json.parent.is_dir()):
        raise ConfigError(f"--json {args.json}: not a file in an existing folder")
    return configs


def main(argv: Sequence[str] | None = None) -> int:
    """Time the reproduction through :func:`batched_backend`; compare with stored CSVs: 0 the
    same (or nothing compared), 1 a difference, 2 a bad option."""
    p = argparse.ArgumentParser(prog="python -m baselines.batched_eval",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=100)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--modes", nargs="+", default=["ideal", "physics"])
    p.add_argument("--compare", type=Path, default=None,
                   help="a reproduction folder: <mode>/episodes.csv and fitness_curves.csv.gz "
                        "must be identical")
    p.add_argument("--json", type=Path, default=None, help="write the timings here")
    args = p.parse_args(argv)
    try:
        configs = _configs(args)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    rows, ok = [], True
    total = 0.0
    cpu_start = _cpu_seconds()
    for mode, cfg in configs:
        start = time.perf_counter()
        results = run_episodes(cfg, progress=False, backend=batched_backend)
        wall = time.perf_counter() - start
        total += wall
        same: bool | None = None
        if args.compare is not None:
            with tempfile.TemporaryDirectory() as tmp:
                write_outputs(Path(tmp), cfg, results, summarize(cfg, results, wall),
                              plots=False)
                same = _csv_texts(Path(tmp)) == _csv_texts(args.compare / mode)
            ok &= same
        episodes = sum(len(v) for v in results.values())
        n_robots = cfg.swarm_config().n_robots
        robot_steps = sum(e.steps for v in results.values() for e in v) * n_robots
        rows.append({"mode": mode, "workers": args.workers, "episodes": episodes,
                     "wall_s": round(wall, 2), "identical_csvs": same,
                     "robot_steps": robot_steps})
        print(f"{mode:8s} {episodes} episodes, workers={args.workers}: {wall:6.2f} s"
              + ("" if same is None else f"  CSVs identical to {args.compare / mode}: {same}"),
              flush=True)
    cpu = _cpu_seconds() - cpu_start
    print(f"total {total:.2f} s wall, {cpu:.2f} s CPU (this process and its workers; load "
          f"average {os.getloadavg()[0]:.2f})")
    if args.json is not None:
        args.json.write_text(json.dumps({"runs": rows, "total_s": round(total, 2),
                                         "cpu_s": round(cpu, 2),
                                         "load_average": os.getloadavg()}, indent=1))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
