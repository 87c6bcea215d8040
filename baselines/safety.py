"""The collision-free control study (SPEC section 12): robots lost and fitness, case by case.

``python -m baselines.safety`` runs every case of :data:`CASES` for ``--repeats`` seeds in each
*setting* of :data:`SETTINGS` (the default course in ``"ideal"`` and ``"physics"`` mode, 30
robots, Δt = 0.5 s) and writes ``results/safety/``:

* ``raw/<setting>/<case>.json`` — per-seed final fitness and robots lost (the study resumes
  from these: a case whose file holds every requested seed is not run again);
* ``summary.json`` and ``results.md`` — per setting and case: robots lost (the total over all
  episodes, and the episodes with any loss), median fitness [q1, q3], shield interventions;
* ``fitness_vs_lost.png`` — median fitness against robots lost per episode, one point per case.

Cases (each episode is :func:`swarm_env.policy.rollout`, seeded by its repeat index):

===================  ==========================================================================
``dvc``              Adapted RPSO + DVC (Section 4.1), unchanged
``dvc_safe``         :class:`baselines.safe.AdaptedRPSODVCSafe`: DVC with the safe bound from its
                     own observation (every body gets half the gap)
``dvc_shield``       DVC behind :class:`swarm_env.wrappers.SafetyShield` (static bodies get the
                     whole gap: the shield knows which bodies are robots)
``random``           uniform random commands in ±max_speed per axis (seeded per episode)
``random_shield``    the same behind the shield
``ppo``              ``results/ppo`` (trained without the shield), as trained
``ppo_shield_eval``  the same model with the shield added at evaluation only
``ppo_shield``       ``results/ppo_shield`` (``agents.train --shield``), shield in the loop
===================  ==========================================================================
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

CASES: tuple[str, ...] = ("dvc", "dvc_safe", "dvc_shield", "random", "random_shield", "ppo",
                          "ppo_shield_eval", "ppo_shield")
LABELS: dict[str, str] = {
    "dvc": "DVC", "dvc_safe": "DVC-safe", "dvc_shield": "DVC + shield", "random": "random",
    "random_shield": "random + shield", "ppo": "PPO", "ppo_shield_eval": "PPO + shield (eval)",
    "ppo_shield": "PPO trained + shield",
}
_BIG: dict[str, Any] = {"n_robots": 30}  # the obstacle course family grows around 30 robots
SETTINGS: dict[str, dict[str, Any]] = {
    "ideal": {"dynamics": "ideal"},
    "physics": {"dynamics": "physics"},
    "ideal_30": {"dynamics": "ideal", **_BIG},
    "physics_30": {"dynamics": "physics", **_BIG},
    "ideal_dt0.5": {"dynamics": "ideal", "dt": 0.5, "max_steps": 1500},
    "physics_dt0.5": {"dynamics": "physics", "dt": 0.5, "max_steps": 1500},
}
PPO_MODEL = Path("results/ppo")
PPO_SHIELD_MODEL = Path("results/ppo_shield")


class RandomPolicy:
    """Uniform random commands in [−v, v]² (the env saturates them to v by magnitude)."""

    def __init__(self, max_speed: float, name: str = "random") -> None:
        self.max_speed = float(max_speed)
        self.name = name
        self.rng = np.random.default_rng()

    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        return self.rng.uniform(-self.max_speed, self.max_speed, (len(observations), 2))


def make_case(case: str, env_kw: dict[str, Any]) -> tuple[Any, Any]:
    """The env (wrapped or not) and the policy of ``case`` in a setting's env keywords."""
    import swarm_env
    from baselines.cases import make_policy
    from swarm_env.wrappers import SafetyShield

    if case.startswith("ppo"):
        from agents.policy import load_model_case

        path = PPO_SHIELD_MODEL if case == "ppo_shield" else PPO_MODEL
        shield = {"ppo": False, "ppo_shield_eval": True, "ppo_shield": True}[case]
        return load_model_case(path, env_kw, shield=shield, name=case)
    env = swarm_env.parallel_env(**env_kw)
    outer = SafetyShield(env) if case.endswith("_shield") else env
    if case.startswith("random"):
        return outer, RandomPolicy(env.config.robot.max_speed, case)
    name = "adapted_rpso_dvc_safe" if case == "dvc_safe" else "adapted_rpso_dvc"
    return outer, make_policy(name, env)


_CACHE: dict[tuple[str, str], tuple[Any, Any]] = {}


def _episode(task: tuple[str, str, int]) -> tuple[str, str, dict[str, Any]]:
    """One episode: its seed, final fitness, robots lost, steps and shield interventions."""
    from swarm_env.policy import act

    setting, case, seed = task
    key = (setting, case)
    if key not in _CACHE:
        _CACHE.clear()  # one case at a time per worker keeps memory small
        _CACHE[key] = make_case(case, SETTINGS[setting])
    env, policy = _CACHE[key]
    base = env.unwrapped
    observations, _ = env.reset(seed=seed)
    policy.reset(seed=seed)
    interventions = infeasible = 0
    while env.agents:
        observations, _, _, _, infos = env.step(act(policy, observations, list(env.agents)))
        for info in infos.values():
            shield = info.get("safety_shield")
            if shield is not None:
                interventions += shield["intervened"]
                infeasible += shield["infeasible"]
    metrics = base.swarm_metrics()
    return setting, case, {"seed": seed, "fitness": metrics.fitness, "lost": metrics.n_collided,
                           "steps": base.step_count, "interventions": interventions,
                           "infeasible": infeasible}


def _load(path: Path) -> dict[int, dict[str, Any]]:
    if not path.is_file():
        return {}
    return {int(r["seed"]): r for r in json.loads(path.read_text())["episodes"]}


def run(out: Path, settings: Sequence[str], cases: Sequence[str], repeats: int,
        workers: int) -> dict[str, Any]:
    """Run (resuming) every missing episode; returns the timings per (setting, case)."""
    timings: dict[str, Any] = {}
    for setting in settings:
        for case in cases:
            path = out / "raw" / setting / f"{case}.json"
            done = _load(path)
            todo = [(setting, case, s) for s in range(repeats) if s not in done]
            if not todo:
                continue
            start = time.perf_counter()
            if workers == 1:
                results = map(_episode, todo)
                pool = None
            else:
                pool = mp.get_context("fork").Pool(workers)
                results = pool.imap_unordered(_episode, todo, chunksize=max(1, len(todo) // 64))
            try:
                for i, (_, _, record) in enumerate(results):
                    done[record["seed"]] = record
                    if (i + 1) % 100 == 0 or i + 1 == len(todo):
                        _save(path, setting, case, done)
            finally:
                if pool is not None:
                    pool.close()
                    pool.join()
            wall = time.perf_counter() - start
            timings[f"{setting}/{case}"] = {"episodes": len(todo), "wall_s": round(wall, 1),
                                            "workers": workers}
            print(f"{setting}/{case}: {len(todo)} episodes in {wall:.1f} s", file=sys.stderr)
            _CACHE.clear()
    return timings


def _save(path: Path, setting: str, case: str, done: dict[int, dict[str, Any]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    episodes = [done[s] for s in sorted(done)]
    path.write_text(json.dumps({"setting": setting, "case": case, "env": SETTINGS[setting],
                                "episodes": episodes}) + "\n")


def summarize(out: Path) -> dict[str, Any]:
    """Per setting and case: robots lost and fitness quartiles over the stored episodes."""
    summary: dict[str, Any] = {}
    for setting in SETTINGS:
        for case in CASES:
            eps = list(_load(out / "raw" / setting / f"{case}.json").values())
            if not eps:
                continue
            fit = np.array([e["fitness"] for e in eps])
            lost = np.array([e["lost"] for e in eps])
            q1, med, q3 = np.percentile(fit, [25, 50, 75]).tolist()
            summary.setdefault(setting, {})[case] = {
                "episodes": len(eps), "lost_total": int(lost.sum()),
                "episodes_with_loss": int((lost > 0).sum()), "lost_mean": float(lost.mean()),
                "fitness_median": med, "fitness_q1": q1, "fitness_q3": q3,
                "interventions_per_episode": float(np.mean([e["interventions"] for e in eps])),
                "infeasible_total": int(sum(e["infeasible"] for e in eps)),
            }
    return summary


def write_report(out: Path, summary: dict[str, Any], timings: dict[str, Any]) -> None:
    """``summary.json``, ``results.md`` and ``fitness_vs_lost.png``."""
    old = json.loads((out / "summary.json").read_text()) if (out / "summary.json").is_file() \
        else {}
    all_timings = {**old.get("timings", {}), **timings}
    (out / "summary.json").write_text(json.dumps({"cases": summary, "timings": all_timings},
                                                 indent=1) + "\n")
    lines = ["# Collision-free control: robots lost and fitness", "",
             "Written by `python -m baselines.safety`; one row per case, episodes seeded 0…R−1.",
             ""]
    for setting, cases in summary.items():
        lines += [f"## {setting} ({SETTINGS[setting]})", "",
                  "| case | episodes | robots lost (total) | episodes with a loss | "
                  "median fitness [q1, q3] | shield interventions / episode |",
                  "|---|---|---|---|---|---|"]
        for case, r in cases.items():
            lines.append(
                f"| {LABELS[case]} | {r['episodes']} | {r['lost_total']} | "
                f"{r['episodes_with_loss']} | {r['fitness_median']:.1f} "
                f"[{r['fitness_q1']:.1f}, {r['fitness_q3']:.1f}] | "
                f"{r['interventions_per_episode']:.0f} |")
        lines.append("")
    lines += ["## Wall times", "", "| run | episodes | wall (s) | workers |", "|---|---|---|---|"]
    for key, t in all_timings.items():
        lines.append(f"| {key} | {t['episodes']} | {t['wall_s']} | {t['workers']} |")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    _figure(out, summary)


def _figure(out: Path, summary: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    settings = list(summary)
    fig, axes = plt.subplots(1, len(settings), figsize=(4.2 * len(settings), 3.8), squeeze=False)
    for ax, setting in zip(axes[0], settings, strict=True):
        for case, r in summary[setting].items():
            lost = r["lost_mean"]
            ax.errorbar(lost, r["fitness_median"],
                        yerr=[[r["fitness_median"] - r["fitness_q1"]],
                              [r["fitness_q3"] - r["fitness_median"]]], fmt="o", capsize=3)
            ax.annotate(LABELS[case], (lost, r["fitness_median"]), fontsize=7,
                        xytext=(4, 2), textcoords="offset points")
        ax.set_title(setting)
        ax.set_xlabel("robots lost per episode (mean)")
        ax.set_xscale("symlog", linthresh=0.01)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("final fitness, m (median, q1–q3)")
    fig.tight_layout()
    fig.savefig(out / "fitness_vs_lost.png", dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("results/safety"))
    p.add_argument("--settings", nargs="+", default=["ideal", "physics"], choices=list(SETTINGS))
    p.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    p.add_argument("--repeats", type=int, default=1000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--report-only", action="store_true", help="only rewrite the report")
    args = p.parse_args(argv)
    timings = {} if args.report_only else run(args.out, args.settings, args.cases,
                                              args.repeats, args.workers)
    write_report(args.out, summarize(args.out), timings)
    return 0


if __name__ == "__main__":
    sys.exit(main())
