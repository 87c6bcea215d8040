"""Compare RL algorithms over several training seeds with the scripted baselines.

``python -m agents.compare --out results/compare --seeds 5 --timesteps 100000`` trains every
algorithm of ``--algos`` (``sb3_ppo``, ``rllib_ppo``, ``sb3_sac``) once per training seed
0 … N−1, evaluates every trained model and the scripted ``--cases`` with
``baselines.evaluate`` on the same evaluation seeds (``--eval-seed`` + 0 … ``--repeats`` − 1,
env and policy seeded alike), and reports per case the **IQM** and its **95 % stratified
bootstrap interval** (:mod:`agents.stats`, a fixed bootstrap seed) of the final fitness
(eq. 42) and of the robots lost:

=====================================  ========================================================
in ``--out``                           contents
=====================================  ========================================================
``runs/ALGO/seed_<s>/``                the ``agents.train --out`` folder of one training run
                                       (either backend; TensorBoard in its ``tb/``)
``eval/baselines/``                    ``baselines.evaluate`` of the scripted cases
``eval/ALGO/seed_<s>/``                ``baselines.evaluate --model`` of one trained model
``compare.json``                       the configuration, per case the estimates
                                       (:class:`agents.stats.Estimate`), per run its training
                                       record and per-seed medians
``compare.md``                         the Markdown table of the same
``ray/``, ``rllib/``                   the local Ray's files, for the rllib runs
=====================================  ========================================================

**Resumable.** A training run whose ``config.json`` says ``done`` with this comparison's
settings is kept and skipped; an interrupted one is resumed (``--resume`` of
:mod:`agents.train`); one recorded with other settings is an error naming the field (use
another ``--out``). The settings are every one the comparison passes to the trainer and the
trainer's resume compares: backend, algorithm, timesteps, seed, the env, the wrapper, SB3's
``n_envs``, the hyperparameters, the normalization and the shield (:func:`_expected_record`).
Not SB3's ``vec_env``: the comparison passes none, so a resumed run keeps its own (runs
recorded before the choice existed ran on SuperSuit, new ones run batched; the same env), nor
the resources (RLlib's env runners). Evaluations resume through ``baselines.evaluate``'s journal and
are skipped once their ``summary.json`` exists. Ctrl-C stops with what is saved so far; the same
command finishes it.

**What the numbers are.** Scores are ``[run, task, episode]``: one task (this course), a run
per training seed (RL) with its 100 evaluation episodes. The IQM is over all run × episode
scores; the bootstrap resamples whole runs (rliable's stratified bootstrap with one stratum),
so the interval shows how much the result depends on the training seed. A scripted case is
one run, so its interval resamples its episodes instead
(:func:`agents.stats.interval_estimate`).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from collections.abc import Sequence
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.stats import BOOTSTRAP_REPS, BOOTSTRAP_SEED, interval_estimate, iqm
from swarm_env.config import ConfigError, SwarmConfig

__all__ = ["ALGORITHMS", "CompareConfig", "compare", "main"]

# key -> (backend, algorithm) of agents.train
ALGORITHMS: dict[str, tuple[str, str]] = {
    "sb3_ppo": ("sb3", "ppo"),
    "rllib_ppo": ("rllib", "ppo"),
    "sb3_sac": ("sb3", "sac"),
}
ALGORITHM_LABELS: dict[str, str] = {
    "sb3_ppo": "PPO (SB3)",
    "rllib_ppo": "PPO (RLlib)",
    "sb3_sac": "SAC (SB3)",
}
DEFAULT_CASES: tuple[str, ...] = ("adapted_rpso_dvc", "adapted_rpso_dvc_safe",
                                  "adapted_rpso_rho2", "original_rpso_rho2")
# The SB3 runs' options that are not agents.train's defaults (the rest are its defaults).
SB3_N_ENVS = 4
SB3_WRAPPER = "pso"


@dataclass(frozen=True)
class CompareConfig:
    """One comparison: which algorithms and seeds, the training budget, the evaluation."""

    algos: tuple[str, ...] = ("sb3_ppo", "rllib_ppo")
    seeds: int = 5
    timesteps: int = 100_000
    cases: tuple[str, ...] = DEFAULT_CASES
    repeats: int = 100
    eval_seed: int = 0
    workers: int = 0
    env_runners: int = 0
    env: dict[str, Any] = field(default_factory=dict)
    algo_seeds: dict[str, int] = field(default_factory=dict)  # fewer (or more) seeds for some

    def __post_init__(self) -> None:
        for algo, n in self.algo_seeds.items():
            if algo not in self.algos:
                raise ConfigError(f"algo_seeds: {algo!r} is not one of algos {list(self.algos)}")
            if not isinstance(n, int) or n < 1:
                raise ConfigError(f"algo_seeds: {algo}={n!r} must be an integer >= 1")
        unknown = [a for a in self.algos if a not in ALGORITHMS]
        if unknown:
            raise ConfigError(f"algos: unknown {unknown}; known: {list(ALGORITHMS)}")
        if not self.algos:
            raise ConfigError("algos: give at least one algorithm")
        for name in ("seeds", "timesteps", "repeats"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
        if isinstance(self.eval_seed, bool) or not isinstance(self.eval_seed, int) \
                or self.eval_seed < 0:
            raise ConfigError(f"eval_seed must be an integer >= 0, got {self.eval_seed!r}")
        if self.workers < 0 or self.env_runners < 0:
            raise ConfigError(f"workers and env_runners must be >= 0, got {self.workers}, "
                              f"{self.env_runners}")
        from baselines.cases import ALL_CASES

        bad = [c for c in self.cases if c not in ALL_CASES]
        if bad:
            raise ConfigError(f"cases: unknown {bad}; known: {list(ALL_CASES)}")
        SwarmConfig().with_overrides(**self.env)

    def n_seeds(self, algo: str) -> int:
        """Training seeds of ``algo``: ``algo_seeds[algo]``, else ``seeds``."""
        return self.algo_seeds.get(algo, self.seeds)

    def to_dict(self) -> dict[str, Any]:
        return {"algos": list(self.algos), "seeds": self.seeds,
                "algo_seeds": {a: self.n_seeds(a) for a in self.algos},
                "timesteps": self.timesteps,
                "cases": list(self.cases), "repeats": self.repeats, "eval_seed": self.eval_seed,
                "eval_seeds": [self.eval_seed + i for i in range(self.repeats)],
                "env_runners": self.env_runners, "env": SwarmConfig().with_overrides(
                    **self.env).to_dict(),
                "env_overrides": {k: list(v) if isinstance(v, tuple) else v
                                  for k, v in self.env.items()},
                "bootstrap": {"reps": BOOTSTRAP_REPS, "seed": BOOTSTRAP_SEED,
                              "confidence": 0.95}}


def _note(text: str) -> None:
    print(f"agents.compare: {text}", file=sys.stderr, flush=True)


def run_dir(out: Path, algo: str, seed: int) -> Path:
    return out / "runs" / algo / f"seed_{seed}"


def _expected_record(cfg: CompareConfig, algo: str, seed: int) -> dict[str, Any]:
    """What a run of this comparison records in ``config.json``, in what a kept run must match:
    ``backend``, ``algo``, ``timesteps``, ``seed`` and the backend's resume keys (the env, the
    wrapper, ``n_envs``, the hyperparameters, the normalization, the shield; not SB3's
    ``vec_env``, which the comparison leaves to the run: a resumed run keeps its own)."""
    backend, name = ALGORITHMS[algo]
    if backend == "rllib":
        from agents.rllib import RESUME_KEYS, run_settings

        settings, keys = run_settings(dict(cfg.env)), RESUME_KEYS
    else:
        from agents.train import RESUME_KEYS, run_settings

        settings = run_settings(name, SB3_N_ENVS, SB3_WRAPPER, dict(cfg.env))
        keys = tuple(k for k in RESUME_KEYS if k != "vec_env")
    record = {"backend": backend, "algo": name, "timesteps": cfg.timesteps, "seed": seed,
              **{k: settings[k] for k in keys}}
    return json.loads(json.dumps(record))


def _run_state(folder: Path, expected: dict[str, Any]) -> str:
    """``"new"``, ``"done"`` or ``"resume"``; ConfigError naming the first field where the run
    there differs from ``expected`` (every key of it)."""
    from agents.train import config_differences

    file = folder / "config.json"
    if not file.is_file():
        return "new"
    record = json.loads(file.read_text())
    differing = config_differences(record, expected, list(expected))
    if differing:
        key, old, new = differing[0]
        raise ConfigError(
            f"{folder} holds a run with {key}={old!r}, this comparison asks {new!r}: use "
            "another --out or delete that folder")
    return "done" if record.get("status") == "done" else "resume"


def train_one(cfg: CompareConfig, out: Path, algo: str, seed: int) -> dict[str, Any]:
    """Train (or keep, or resume) one run; its ``config.json`` record."""
    folder = run_dir(out, algo, seed)
    state = _run_state(folder, _expected_record(cfg, algo, seed))
    if state == "done":
        _note(f"{algo} seed {seed}: trained, kept ({folder})")
        return json.loads((folder / "config.json").read_text())
    backend, name = ALGORITHMS[algo]
    resume: bool | None = None
    if state == "resume":
        resume = _resumable(backend, folder)
        _note(f"{algo} seed {seed}: " + ("resuming" if resume else "restarting") + f" {folder}")
    else:
        _note(f"{algo} seed {seed}: training {cfg.timesteps} timesteps")
    if backend == "rllib":
        from agents.rllib import train_rllib

        result = train_rllib(cfg.timesteps, seed, cfg.env_runners, folder, dict(cfg.env),
                             resume=resume, verbose=0)
    else:
        from agents.train import train

        result = train(name, cfg.timesteps, seed, SB3_N_ENVS, SB3_WRAPPER, folder,
                       dict(cfg.env), progress_bar=False, verbose=0, resume=resume)
    return result.config


def _resumable(backend: str, folder: Path) -> bool:
    if backend == "rllib":
        from agents.rllib import find_checkpoint
    else:
        from agents.train import find_resume_point as find_checkpoint
    try:
        find_checkpoint(folder)
    except ValueError:
        return False
    return True


def _evaluate(cfg: CompareConfig, out: Path, cases: tuple[str, ...],
              models: dict[str, str]) -> dict[str, Any]:
    from baselines.evaluate import EvalConfig, evaluate

    eval_cfg = EvalConfig(cases=cases, repeats=cfg.repeats, seed=cfg.eval_seed,
                          workers=cfg.workers, env=dict(cfg.env), models=models, wrapper="auto")
    return evaluate(eval_cfg, out, progress=False, plots=False, resume=True)


def _episodes(folder: Path) -> dict[str, dict[int, tuple[float, int]]]:
    """``episodes.csv`` of an evaluation: case -> seed -> (final fitness, collided)."""
    table: dict[str, dict[int, tuple[float, int]]] = {}
    with open(folder / "episodes.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            table.setdefault(row["case"], {})[int(row["seed"])] = (
                float(row["final_fitness"]), int(row["collided"]))
    return table


def _matrix(rows: list[dict[int, tuple[float, int]]], seeds: list[int],
            index: int) -> np.ndarray:
    """``scores[run, task, episode]``: one task, one row of evaluation episodes per run."""
    return np.array([[[row[s][index] for s in seeds]] for row in rows], dtype=np.float64)


def compare(cfg: CompareConfig, out: str | Path) -> dict[str, Any]:
    """Train, evaluate and summarize (module docstring); returns what ``compare.json`` holds."""
    from agents.train import check_out

    out = check_out(out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    records: dict[str, list[dict[str, Any]]] = {a: [] for a in cfg.algos}
    needs_ray = any(ALGORITHMS[a][0] == "rllib" and _run_state(
        run_dir(out, a, s), _expected_record(cfg, a, s)) != "done"
        for a in cfg.algos for s in range(cfg.n_seeds(a)))  # a Ray only to train
    from agents.rllib import ray_session

    with ray_session(out, verbose=0) if needs_ray else nullcontext():
        for seed in range(max(cfg.n_seeds(a) for a in cfg.algos)):  # seed-major
            for algo in cfg.algos:
                if seed < cfg.n_seeds(algo):
                    records[algo].append(train_one(cfg, out, algo, seed))
    seeds = [cfg.eval_seed + i for i in range(cfg.repeats)]
    _note(f"evaluating {list(cfg.cases)} on seeds {seeds[0]}..{seeds[-1]}")
    base_summary = _evaluate(cfg, out / "eval" / "baselines", tuple(cfg.cases), {})
    base = _episodes(out / "eval" / "baselines")
    cases: dict[str, dict[str, Any]] = {}
    model_rows: dict[str, list[dict[int, tuple[float, int]]]] = {a: [] for a in cfg.algos}
    eval_wall: dict[str, float] = {}
    for algo in cfg.algos:
        wall = 0.0
        for seed in range(cfg.n_seeds(algo)):
            key = f"{algo}_s{seed}"
            folder = out / "eval" / algo / f"seed_{seed}"
            _note(f"evaluating {key}")
            summary = _evaluate(cfg, folder, (key,), {key: str(run_dir(out, algo, seed))})
            wall += float(summary.get("wall_time_s", 0.0))
            model_rows[algo].append(_episodes(folder)[key])
        eval_wall[algo] = round(wall, 1)
    n_robots = SwarmConfig().with_overrides(**cfg.env).n_robots
    for algo in cfg.algos:
        rows = model_rows[algo]
        train_wall = [float(r.get("wall_time_s") or 0.0) for r in records[algo]]
        cases[algo] = {
            "label": ALGORITHM_LABELS[algo], "kind": "rl",
            "final_fitness": interval_estimate(_matrix(rows, seeds, 0)).to_dict(),
            "robots_lost": interval_estimate(_matrix(rows, seeds, 1)).to_dict(),
            "per_seed": [{"seed": s, "final_fitness_median": float(np.median(
                _matrix([row], seeds, 0))), "final_fitness_iqm": iqm(_matrix([row], seeds, 0)),
                "robots_lost_mean": float(np.mean(
                    _matrix([row], seeds, 1))), "train_wall_time_s": w,
                "timesteps_done": r.get("timesteps_done")}
                for s, (row, w, r) in enumerate(zip(rows, train_wall, records[algo],
                                                    strict=True))],
            "train_wall_time_s_mean": round(float(np.mean(train_wall)), 1),
            "eval_wall_time_s": eval_wall[algo],
        }
    from baselines.cases import CASE_LABELS

    for case in cfg.cases:
        row = base[case]
        cases[case] = {
            "label": CASE_LABELS.get(case, case), "kind": "scripted",
            "final_fitness": interval_estimate(_matrix([row], seeds, 0)).to_dict(),
            "robots_lost": interval_estimate(_matrix([row], seeds, 1)).to_dict(),
        }
    result = {"config": cfg.to_dict(), "n_robots": n_robots, "cases": cases,
              "baselines_eval_wall_time_s": base_summary.get("wall_time_s"),
              "wall_time_s_this_session": round(time.perf_counter() - start, 1)}
    (out / "compare.json").write_text(json.dumps(result, indent=1) + "\n")
    (out / "compare.md").write_text(markdown(result))
    return result


def _done(result: dict[str, Any]) -> str:
    """`` (trained: PPO (SB3) 104,448, …)``: what each algorithm's runs trained, which the last
    whole rollout takes past the budget; empty when no run recorded it."""
    parts = []
    for case in result["cases"].values():
        done = sorted({r["timesteps_done"] for r in case.get("per_seed", ())
                       if r.get("timesteps_done") is not None})
        if done:
            span = f"{done[0]:,}" if len(done) == 1 else f"{done[0]:,}–{done[-1]:,}"
            parts.append(f"{case['label']} {span}")
    return f" (trained, in whole rollouts: {', '.join(parts)})" if parts else ""


def markdown(result: dict[str, Any]) -> str:
    """The comparison as a Markdown table (best IQM fitness first), with its budget."""
    cfg = result["config"]
    n = result["n_robots"]
    rows = sorted(result["cases"].items(), key=lambda kv: -kv[1]["final_fitness"]["iqm"])
    seeds = ", ".join(f"{ALGORITHM_LABELS[a]} 0–{n - 1}" for a, n in cfg["algo_seeds"].items())
    lines = [
        f"Training budget: {cfg['timesteps']:,} robot transitions per seed asked{_done(result)}; "
        f"training seeds {seeds}; evaluation seeds {cfg['eval_seeds'][0]}–"
        f"{cfg['eval_seeds'][-1]} for every case. IQM and 95 % stratified-bootstrap interval "
        f"({cfg['bootstrap']['reps']:,} replicates, bootstrap seed {cfg['bootstrap']['seed']}); "
        "With several training seeds the interval resamples the seeds (each with its "
        "episodes); a single run (a scripted case, or one seed) can only resample its "
        "episodes, which says nothing of the seed-to-seed spread.",
        "",
        f"| case | runs × episodes | final fitness IQM [95 % CI] (m) | robots lost IQM "
        f"[95 % CI] (mean) of {n} | interval resamples | training per seed (s) |",
        "|---|---|---|---|---|---|",
    ]
    for key, case in rows:
        f, lost = case["final_fitness"], case["robots_lost"]
        train = (f"{case['train_wall_time_s_mean']:.0f}" if case["kind"] == "rl" else "—")
        lines.append(
            f"| {case['label']} (`{key}`) | {f['n_runs']} × {f['n_episodes']} | "
            f"{f['iqm']:.1f} [{f['ci_low']:.1f}, {f['ci_high']:.1f}] | "
            f"{lost['iqm']:.2f} [{lost['ci_low']:.2f}, {lost['ci_high']:.2f}] "
            f"({lost['mean']:.2f}) | {'seeds' if f['resampled'] == 'runs' else 'episodes'} | "
            f"{train} |")
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    from swarm_env.cli import add_env_options

    p = argparse.ArgumentParser(prog="python -m agents.compare", description=__doc__.split(
        "\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    d = CompareConfig()
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--algos", nargs="+", default=list(d.algos), metavar="ALGO[,ALGO]",
                   help=f"algorithms, of {list(ALGORITHMS)}")
    p.add_argument("--seeds", type=int, default=d.seeds,
                   help="training seeds per algorithm (0 … N-1)")
    p.add_argument("--algo-seeds", nargs="*", default=[], metavar="ALGO=N",
                   help="a different number of training seeds for some algorithms")
    p.add_argument("--timesteps", type=int, default=d.timesteps,
                   help="robot transitions per training run")
    p.add_argument("--cases", nargs="+", default=list(d.cases), metavar="CASE[,CASE]",
                   help="scripted cases of baselines.evaluate")
    p.add_argument("--repeats", type=int, default=d.repeats, help="evaluation episodes per case")
    p.add_argument("--eval-seed", type=int, default=d.eval_seed,
                   help="first evaluation seed (repeat i: seed + i)")
    p.add_argument("--workers", type=int, default=d.workers,
                   help="evaluation processes (0: every core)")
    p.add_argument("--env-runners", type=int, default=d.env_runners,
                   help="RLlib env runners (0: sample in the driver, fastest on 2 cores)")
    add_env_options(p)
    return p


def _parse_algo_seeds(specs: Sequence[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for spec in specs:
        algo, sep, n = spec.partition("=")
        if not sep or not n.strip().isdigit():
            raise ConfigError(f"--algo-seeds {spec!r}: expected ALGO=N (e.g. rllib_ppo=3)")
        out[algo.strip()] = int(n)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """The command line: 0 done, 2 bad options, 130/143 interrupted (what is saved is kept)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from agents.train import TrainingInterrupted, interrupt_signals
    from baselines.evaluate import Interrupted, split_cases
    from swarm_env.cli import env_overrides

    args = build_parser().parse_args(argv)
    with interrupt_signals() as caught:
        try:
            cfg = CompareConfig(algos=tuple(split_cases(args.algos)), seeds=args.seeds,
                                timesteps=args.timesteps, cases=tuple(split_cases(args.cases)),
                                repeats=args.repeats, eval_seed=args.eval_seed,
                                workers=args.workers, env_runners=args.env_runners,
                                env=env_overrides(args),
                                algo_seeds=_parse_algo_seeds(args.algo_seeds))
            result = compare(cfg, args.out)
        except (ConfigError, ValueError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        except (TrainingInterrupted, Interrupted, KeyboardInterrupt):
            print(f"agents.compare: {caught.name}: stopped; finished runs and evaluations are "
                  f"kept in {args.out}; run the same command to go on", file=sys.stderr)
            return caught.exit_code
    print(markdown(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
