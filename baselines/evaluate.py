"""Evaluate controllers on the swarm course over many repeats (the paper's Figures 5 and 6).

``python -m baselines.evaluate --out results/ideal --dynamics ideal`` runs every selected case
on the same seeds (repeat i uses seed ``--seed`` + i for both the env and the policy), in
parallel over processes, and writes to ``--out``:

=======================  ===========================================================================
file                     contents
=======================  ===========================================================================
``summary.json``         ``{"config": {every option}, "seeds": [...], "cases": {CASE: {...}}}``;
                         per case ``final_fitness``, ``collided``, ``collided_fraction``,
                         ``layers_passed`` as ``{median, q1, q3, mean, min, max}``, the median
                         (and quartile) fitness curve, and the wall time
``episodes.csv``         one row per (case, seed): the final metrics of the episode
``fitness_curves.csv.gz`` one row per (case, seed): the fitness after every step
``fitness.png``          Figure 5: median CoM fitness over time per case, layers dotted
``collisions.png``       Figure 6: median collided vs operational robots per case
``results.md``           the table of results beside the paper's claims (SPEC section 6)
=======================  ===========================================================================

Every env config field is an option spelled like the env keyword with dashes (``--n-robots``,
``--dt``, ``--dynamics``, ``--max-steps``, ``--course-seed``, ``--layer-x`` …), and so are the
controllers' α, β, γ (``--alpha``, ``--beta``, ``--gamma``). A trained model is one more case:
``--model runs/ppo/model.zip`` adds case ``ppo`` (see ``agents``).
"""

from __future__ import annotations

import argparse
import csv
import gzip
import io
import json
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from baselines.cases import ALL_CASES, TABLE1_CASES, PolicyParams, make_policy
from swarm_env.cli import add_env_options, env_overrides
from swarm_env.config import ConfigError, SwarmConfig
from swarm_env.course import Course
from swarm_env.policy import EpisodeResult, rollout


@dataclass(frozen=True)
class EvalConfig:
    """One evaluation: which cases, how many repeats, on which env, with which parameters."""

    cases: tuple[str, ...] = TABLE1_CASES
    repeats: int = 100
    seed: int = 0
    workers: int = 0  # 0: every core
    env: dict[str, Any] = field(default_factory=dict)  # flat env keywords
    policy: PolicyParams = field(default_factory=PolicyParams)
    models: dict[str, str] = field(default_factory=dict)  # case key -> model path
    wrapper: str = "pso"  # action wrapper of learned models ("pso", "clip" or "none")

    def __post_init__(self) -> None:
        if self.repeats < 1:
            raise ConfigError(f"repeats must be >= 1, got {self.repeats}")
        if self.workers < 0:
            raise ConfigError(f"workers must be >= 0, got {self.workers}")
        known = set(ALL_CASES) | set(self.models)
        unknown = [c for c in self.cases if c not in known]
        if unknown:
            raise ConfigError(f"unknown cases {unknown}; known: {sorted(known)}")
        SwarmConfig().with_overrides(**self.env)  # validate the env keywords now

    @property
    def seeds(self) -> list[int]:
        return [self.seed + i for i in range(self.repeats)]

    def swarm_config(self) -> SwarmConfig:
        return SwarmConfig().with_overrides(**self.env)

    def to_dict(self) -> dict[str, Any]:
        return {
            "cases": list(self.cases),
            "repeats": self.repeats,
            "seed": self.seed,
            "workers": self.workers,
            "env": self.swarm_config().to_dict(),
            "env_overrides": {k: list(v) if isinstance(v, tuple) else v
                              for k, v in self.env.items()},
            "policy": asdict(self.policy),
            "models": dict(self.models),
            "wrapper": self.wrapper,
        }


# --- one episode (runs in the worker processes) --------------------------------------------
_WORKER_CACHE: dict[str, tuple[Any, Any]] = {}


def make_case(case: str, cfg: EvalConfig) -> tuple[Any, Any]:
    """The env and the policy of one case (a learned model is wrapped as its training was)."""
    import swarm_env

    if case in cfg.models:
        from agents.policy import load_model_case

        return load_model_case(cfg.models[case], cfg.env, wrapper=cfg.wrapper)
    env = swarm_env.parallel_env(**cfg.env)
    return env, make_policy(case, env, cfg.policy)


def _run_one(task: tuple[str, int, EvalConfig]) -> tuple[str, EpisodeResult]:
    case, seed, cfg = task
    if case not in _WORKER_CACHE:
        _WORKER_CACHE[case] = make_case(case, cfg)
    env, policy = _WORKER_CACHE[case]
    return case, rollout(env, policy, seed)


def _init_worker() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


def run_episodes(cfg: EvalConfig, progress: bool = True) -> dict[str, list[EpisodeResult]]:
    """Run every (case, seed) pair, in parallel; results in seed order per case."""
    tasks = [(case, seed, cfg) for case in cfg.cases for seed in cfg.seeds]
    workers = cfg.workers or os.cpu_count() or 1
    results: dict[str, dict[int, EpisodeResult]] = {c: {} for c in cfg.cases}
    bar = None
    if progress:
        try:
            from tqdm import tqdm

            bar = tqdm(total=len(tasks), desc="episodes", unit="ep", file=sys.stderr)
        except ImportError:
            bar = None
    if workers == 1:
        _init_worker()
        iterator = map(_run_one, tasks)
        pool = None
    else:
        ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
        pool = ctx.Pool(workers, initializer=_init_worker)
        chunk = max(1, len(tasks) // (8 * workers))
        iterator = pool.imap_unordered(_run_one, tasks, chunksize=chunk)
    try:
        for case, result in iterator:
            results[case][result.seed] = result
            if bar is not None:
                bar.update()
    finally:
        if pool is not None:
            pool.close()
            pool.join()
        if bar is not None:
            bar.close()
        _WORKER_CACHE.clear()
    return {c: [results[c][s] for s in cfg.seeds] for c in cfg.cases}


# --- summaries -----------------------------------------------------------------------------
def describe(values: Sequence[float]) -> dict[str, float]:
    """Median, quartiles, mean, min and max of a sample."""
    v = np.asarray(values, dtype=np.float64)
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3), "mean": float(v.mean()),
            "min": float(v.min()), "max": float(v.max())}


def summarize(cfg: EvalConfig, results: dict[str, list[EpisodeResult]],
              wall_time: float) -> dict[str, Any]:
    """The ``summary.json`` document."""
    n = cfg.swarm_config().n_robots
    cases: dict[str, Any] = {}
    for case, episodes in results.items():
        curves = np.array([e.fitness for e in episodes])
        collided = [e.final_collided for e in episodes]
        q1, med, q3 = np.percentile(curves, [25, 50, 75], axis=0)
        cases[case] = {
            "final_fitness": describe([e.final_fitness for e in episodes]),
            "collided": describe(collided),
            "collided_fraction": describe([c / n for c in collided]),
            "operational": describe([n - c for c in collided]),
            "layers_passed": describe([e.layers_passed for e in episodes]),
            "fitness_curve_median": med.round(6).tolist(),
            "fitness_curve_q1": q1.round(6).tolist(),
            "fitness_curve_q3": q3.round(6).tolist(),
            "all_survived_fraction": float(np.mean([c == 0 for c in collided])),
        }
    return {
        "config": cfg.to_dict(),
        "seeds": cfg.seeds,
        "n_robots": n,
        "layer_x": list(Course.generate(cfg.swarm_config().course).layer_x),
        "wall_time_s": round(wall_time, 3),
        "cases": cases,
    }


def write_outputs(out: Path, cfg: EvalConfig, results: dict[str, list[EpisodeResult]],
                  summary: dict[str, Any], plots: bool = True) -> list[Path]:
    """Write every output file; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "summary.json", out / "episodes.csv", out / "fitness_curves.csv.gz"]
    written[0].write_text(json.dumps(summary, indent=1))
    n = summary["n_robots"]
    with written[1].open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "seed", "final_fitness", "collided", "collided_fraction",
                    "layers_passed", "steps"])
        for case, episodes in results.items():
            for e in episodes:
                w.writerow([case, e.seed, f"{e.final_fitness:.6f}", e.final_collided,
                            f"{e.final_collided / n:.6f}", e.layers_passed, e.steps])
    # mtime=0: the same results give the same bytes
    with gzip.GzipFile(written[2], "wb", mtime=0) as raw, io.TextIOWrapper(raw, newline="") as fh:
        w = csv.writer(fh)
        steps = len(next(iter(results.values()))[0].fitness)
        w.writerow(["case", "seed"] + [f"k{k}" for k in range(steps)])
        for case, episodes in results.items():
            for e in episodes:
                w.writerow([case, e.seed] + [f"{f:.5f}" for f in e.fitness])
    from baselines.claims import claims_markdown

    (out / "results.md").write_text(claims_markdown(summary))
    written.append(out / "results.md")
    if plots:
        from baselines.plots import plot_collisions, plot_fitness

        written.append(plot_fitness(summary, out / "fitness.png"))
        written.append(plot_collisions(summary, out / "collisions.png"))
    return written


def evaluate(cfg: EvalConfig, out: Path | None = None, *, progress: bool = True,
             plots: bool = True) -> dict[str, Any]:
    """Run the evaluation; write the outputs under ``out`` if given; return the summary."""
    start = time.perf_counter()
    results = run_episodes(cfg, progress=progress)
    summary = summarize(cfg, results, time.perf_counter() - start)
    if out is not None:
        write_outputs(Path(out), cfg, results, summary, plots=plots)
    return summary


# --- command line --------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m baselines.evaluate", description=__doc__.split(
        "\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--cases", nargs="+", default=list(TABLE1_CASES),
                   help=f"cases to run, of {', '.join(ALL_CASES)} (and model cases)")
    p.add_argument("--repeats", type=int, default=100, help="episodes per case")
    p.add_argument("--seed", type=int, default=0, help="base seed: repeat i uses seed + i")
    p.add_argument("--workers", type=int, default=0, help="processes (0: every core)")
    p.add_argument("--model", action="append", default=[], metavar="[CASE=]PATH",
                   help="a trained SB3 model as one more case (default key: its algorithm)")
    p.add_argument("--model-wrapper", choices=["pso", "clip", "none"], default=None,
                   help="action wrapper of the model (default: as saved beside it, else pso)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    pol = p.add_argument_group("controllers")
    d = PolicyParams()
    pol.add_argument("--alpha", type=float, default=d.alpha, help="DVC α (eq. 40)")
    pol.add_argument("--beta", type=float, default=d.beta, help="β (eqs. 33–34)")
    pol.add_argument("--gamma", type=float, default=d.gamma, help="repulsion γ (eq. 11)")
    pol.add_argument("--desired-speed", type=float, default=None,
                     help="desired max speed U (default 0.9 × the robot's max speed)")
    pol.add_argument("--epsilon", type=float, default=d.epsilon, help="floor of s in γ/s")
    pol.add_argument("--squash", choices=["sign", "tanh"], default=d.squash,
                     help="adapted terms' bounding function (eq. 14 or its smooth form)")
    add_env_options(p)
    return p


def _parse_models(specs: Sequence[str]) -> dict[str, str]:
    models: dict[str, str] = {}
    for spec in specs:
        if "=" in spec:
            key, path = spec.split("=", 1)
        else:
            path = spec
            key = _model_key(path)
        if not Path(path).exists():
            raise ConfigError(f"--model {spec}: no such file {path}")
        models[key] = path
    return models


def _model_key(path: str) -> str:
    cfg = Path(path).with_name("config.json")
    if cfg.exists():
        return str(json.loads(cfg.read_text()).get("algo", "model")).lower()
    return Path(path).stem


def config_from_args(args: argparse.Namespace) -> EvalConfig:
    models = _parse_models(args.model)
    cases = list(args.cases)
    for key in models:
        if key not in cases:
            cases.append(key)
    wrapper = args.model_wrapper or "auto"
    return EvalConfig(
        cases=tuple(cases),
        repeats=args.repeats,
        seed=args.seed,
        workers=args.workers,
        env=env_overrides(args),
        policy=PolicyParams(alpha=args.alpha, beta=args.beta, gamma=args.gamma,
                            desired_speed=args.desired_speed, epsilon=args.epsilon,
                            squash=args.squash),
        models=models,
        wrapper=wrapper,
    )


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = config_from_args(args)
    except (ConfigError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    summary = evaluate(cfg, args.out, progress=not args.quiet, plots=not args.no_plots)
    print((Path(args.out) / "results.md").read_text())
    print(f"wall time {summary['wall_time_s']:.1f} s; outputs in {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
