"""Studies of a moving source (SPEC 10.2, the paper's Problem 3) and of goal reaching (10.6).

:func:`moving_source_study`: DVC and adapted RPSO ρ = 1 on ``moving_source``, every motion in
``motions`` at every speed in ``speeds``, with the paper's static memory and with the decaying
memory at every λ in ``decays``, ``repeats`` episodes each (repeat i: seed i, so settings are
compared on the same starts and policy draws). :func:`goal_study`: every case on ``goal``.
Both run in the idealized mode (the paper's MATLAB runs) with episodes of 1500 steps (twice
the default: DVC's median swarm needs ~1100 steps to reach the target, so no swarm could come
within 5 m of the source in 750) unless ``env`` says otherwise, and write into ``out``:

==========================  ===================================================================
file                        contents
==========================  ===================================================================
``episodes.csv``            one row per episode: the setting, the final distance to the
                            source, its mean over the episode, the arrival time (empty:
                            never within 5 m), robots collided
``summary.csv``             one row per setting: medians (quartiles) and the arrival fraction
``distance_curves.csv``     (moving source) the median mean distance to the source every 10
                            steps per setting
``moving_source.png`` /     the figure: final distance against source speed, static vs decay
``goal.png``                per λ (one panel per motion and case) / arrival and losses per case
``results.md``              the table and what it shows
==========================  ===================================================================

``python -m baselines.study_moving_source --out results/suite/moving_source --workers 2``
(``--goal`` for the goal study; ``--repeats`` default :data:`DEFAULT_REPEATS`).
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.pool import results_of, worker_pool
from baselines.study_common import NOTHING_WRITTEN, interruptible

__all__ = ["DEFAULT_REPEATS", "Episode", "goal_study", "moving_source_study", "run_episodes"]

DEFAULT_REPEATS = 20
CASES = ("adapted_rpso_dvc", "adapted_rpso_rho1")
MOTIONS = ("linear", "circle", "waypoints")
SPEEDS = (0.0, 0.01, 0.02, 0.05, 0.1)
DECAYS = (0.001, 0.003, 0.01, 0.03)
BASE_ENV: dict[str, Any] = {"dynamics": "ideal"}
# DVC needs ~1100 steps to reach the target at its mean progress (~0.05 m/s): twice the
# default episode, so that "the time to come within 5 m" can happen at all
LONG_ENV: dict[str, Any] = {**BASE_ENV, "max_steps": 1500}

Episode = dict[str, Any]
Task = tuple[str, tuple[tuple[str, Any], ...], int]  # (case, env keywords, seed)


def run_one(task: Task) -> Episode:
    """One episode of a case on an env: the distance to the source every step and the end."""
    import swarm_env
    from baselines.cases import make_policy
    from swarm_env.policy import act

    case, env_items, seed = task
    env = swarm_env.parallel_env(**dict(env_items))
    policy = make_policy(case, env)
    obs, _ = env.reset(seed=seed)
    policy.reset(seed=seed)
    distance = [env.swarm_metrics().source_distance]
    while env.agents:
        obs, *_ = env.step(act(policy, obs, list(env.agents)))
        distance.append(env.swarm_metrics().source_distance)
    m = env.swarm_metrics()
    steps = env.max_steps
    distance += [distance[-1]] * (steps + 1 - len(distance))  # all disabled: it stays
    return {"case": case, **dict(env_items), "seed": seed, "final_distance": m.source_distance,
            "mean_distance": float(np.mean(distance)), "arrival_time": m.arrival_time,
            "collided": m.n_collided, "fitness": m.fitness, "distance": distance}


def run_episodes(tasks: Sequence[Task], workers: int = 1) -> list[Episode]:
    """Every task, in order, on ``workers`` processes (1: this one)."""
    if workers <= 1:
        return [run_one(t) for t in tasks]
    with worker_pool(workers) as pool:
        return list(results_of(pool.imap(run_one, tasks, chunksize=1)))


def _quartiles(values: Iterable[float]) -> tuple[float, float, float]:
    v = np.asarray(list(values), dtype=np.float64)
    if v.size == 0:
        return (math.nan, math.nan, math.nan)
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return float(med), float(q1), float(q3)


def _summary_rows(episodes: Sequence[Episode], keys: Sequence[str]) -> list[dict[str, Any]]:
    groups: dict[tuple[Any, ...], list[Episode]] = {}
    for e in episodes:
        groups.setdefault(tuple(e[k] for k in keys), []).append(e)
    rows = []
    for key, group in groups.items():
        arrived = [e["arrival_time"] for e in group if e["arrival_time"] is not None]
        final = _quartiles(e["final_distance"] for e in group)
        mean = _quartiles(e["mean_distance"] for e in group)
        n = len(group)
        rows.append({**dict(zip(keys, key, strict=True)), "repeats": n,
                     "final_distance_median": final[0], "final_distance_q1": final[1],
                     "final_distance_q3": final[2], "mean_distance_median": mean[0],
                     "arrived_fraction": len(arrived) / n,
                     "arrival_time_median": _quartiles(arrived)[0],
                     "collided_mean": float(np.mean([e["collided"] for e in group]))})
    return rows


def _write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else f"{v:.6g}" if isinstance(v, float) else v)
                        for k, v in r.items()})


def _number(value: float) -> str:
    return "–" if math.isnan(value) else f"{value:.0f}"


def _memory_label(memory: str, decay: float) -> str:
    return "static" if memory == "static" else f"decay λ={decay:g}"


def moving_source_study(out: Path | str, repeats: int = DEFAULT_REPEATS, workers: int = 1, *,
                        cases: Sequence[str] = CASES, motions: Sequence[str] = MOTIONS,
                        speeds: Sequence[float] = SPEEDS, decays: Sequence[float] = DECAYS,
                        env: dict[str, Any] | None = None, plots: bool = True
                        ) -> list[dict[str, Any]]:
    """Run the moving-source study (module docstring) into ``out``; returns the summary rows."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = {**LONG_ENV, **(env or {})}
    memories = [("static", 0.0)] + [("decay", float(lam)) for lam in decays]
    tasks: list[Task] = []
    for case in cases:
        for motion in motions:
            for speed in speeds:
                for memory, lam in memories:
                    kw = {**base, "scenario": "moving_source", "source_motion": motion,
                          "source_speed": float(speed), "memory": memory,
                          "memory_decay": lam}
                    tasks += [(case, tuple(kw.items()), seed) for seed in range(repeats)]
    start = time.perf_counter()
    episodes = run_episodes(tasks, workers)
    wall = time.perf_counter() - start
    keys = ("case", "source_motion", "source_speed", "memory", "memory_decay")
    _write_csv(out / "episodes.csv", [{k: v for k, v in e.items() if k != "distance"}
                                      for e in episodes])
    rows = _summary_rows(episodes, keys)
    _write_csv(out / "summary.csv", rows)
    curves = []
    groups: dict[tuple[Any, ...], list[list[float]]] = {}
    for e in episodes:
        groups.setdefault(tuple(e[k] for k in keys), []).append(e["distance"])
    for key, ds in groups.items():
        med = np.median(np.array(ds), axis=0)[::10]
        curves.append({**dict(zip(keys, key, strict=True)),
                       **{f"k{10 * i}": float(v) for i, v in enumerate(med)}})
    _write_csv(out / "distance_curves.csv", curves)
    if plots:
        _plot_moving(rows, curves, out / "moving_source.png", cases, motions, memories)
    (out / "results.md").write_text(_moving_markdown(rows, cases, motions, speeds, memories,
                                                     repeats, wall, len(tasks)))
    return rows


def _plot_moving(rows: Sequence[dict[str, Any]], curves: Sequence[dict[str, Any]], path: Path,
                 cases: Sequence[str], motions: Sequence[str],
                 memories: Sequence[tuple[str, float]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from baselines.cases import CASE_LABELS

    fig, axes = plt.subplots(len(cases), len(motions) + 1,
                             figsize=(4.2 * (len(motions) + 1), 3.4 * len(cases)),
                             squeeze=False)
    colours = plt.cm.viridis(np.linspace(0, 0.9, len(memories)))
    for r, case in enumerate(cases):
        for c, motion in enumerate(motions):
            ax = axes[r][c]
            for (memory, lam), colour in zip(memories, colours, strict=True):
                sel = sorted((x for x in rows if x["case"] == case
                              and x["source_motion"] == motion and x["memory"] == memory
                              and x["memory_decay"] == lam), key=lambda x: x["source_speed"])
                ax.errorbar([x["source_speed"] for x in sel],
                            [x["final_distance_median"] for x in sel],
                            yerr=[[x["final_distance_median"] - x["final_distance_q1"]
                                   for x in sel],
                                  [x["final_distance_q3"] - x["final_distance_median"]
                                   for x in sel]],
                            marker="o", ms=3, capsize=2, color=colour,
                            lw=2.2 if memory == "static" else 1.0,
                            label=_memory_label(memory, lam))
            ax.axhline(5.0, color="grey", ls=":", lw=0.8)
            ax.set_title(f"{CASE_LABELS.get(case, case)}: {motion}", fontsize=9)
            ax.set_xlabel("source speed (m/s)")
            ax.set_ylabel("final mean distance to source (m)")
        # the curves at the fastest speed of the first motion
        ax = axes[r][-1]
        fastest = max(x["source_speed"] for x in curves)
        for (memory, lam), colour in zip(memories, colours, strict=True):
            for x in curves:
                if (x["case"], x["source_motion"], x["source_speed"], x["memory"],
                        x["memory_decay"]) == (case, motions[0], fastest, memory, lam):
                    ks = [int(k[1:]) for k in x if k.startswith("k")]
                    ax.plot(ks, [x[f"k{k}"] for k in ks], color=colour,
                            lw=2.2 if memory == "static" else 1.0)
        ax.set_title(f"{motions[0]}, {fastest} m/s: median distance over time", fontsize=9)
        ax.set_xlabel("step")
        ax.set_ylabel("mean distance to source (m)")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _moving_markdown(rows: Sequence[dict[str, Any]], cases: Sequence[str],
                     motions: Sequence[str], speeds: Sequence[float],
                     memories: Sequence[tuple[str, float]], repeats: int, wall: float,
                     n_episodes: int) -> str:
    from baselines.cases import CASE_LABELS

    lines = ["# Moving source: static memory vs decay (SPEC 10.2, Problem 3)", "",
             f"{repeats} repeats per setting (seeds 0…{repeats - 1}), {n_episodes} episodes, "
             f"{wall:.0f} s. Cells: median final mean distance of the operational robots "
             "to the source (m) / fraction of episodes that came within 5 m / mean robots "
             "collided.", ""]
    index = {(x["case"], x["source_motion"], x["source_speed"], x["memory"],
              x["memory_decay"]): x for x in rows}
    for case in cases:
        for motion in motions:
            lines += [f"## {CASE_LABELS.get(case, case)}, {motion}", "",
                      "| memory | " + " | ".join(f"{s:g} m/s" for s in speeds) + " |",
                      "|---" * (len(speeds) + 1) + "|"]
            for memory, lam in memories:
                cells = []
                for s in speeds:
                    x = index.get((case, motion, float(s), memory, lam))
                    cells.append("–" if x is None else
                                 f"{x['final_distance_median']:.1f} / "
                                 f"{x['arrived_fraction']:.2f} / {x['collided_mean']:.2f}")
                lines.append(f"| {_memory_label(memory, lam)} | " + " | ".join(cells) + " |")
            lines.append("")
    return "\n".join(lines) + "\n"


def goal_study(out: Path | str, repeats: int = DEFAULT_REPEATS, workers: int = 1, *,
               cases: Sequence[str] | None = None, env: dict[str, Any] | None = None,
               plots: bool = True) -> list[dict[str, Any]]:
    """Every case on ``goal`` (y_g pinned to the goal) and, for comparison, on the default
    course seen through the same metrics (``moving_source`` at speed 0, which is the default
    episode): time to arrive within 5 m, final distance, robots lost."""
    from baselines.cases import ALL_CASES

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cases = tuple(cases or ALL_CASES)
    base = {**LONG_ENV, **(env or {})}
    tasks: list[Task] = []
    for scenario in ("goal", "moving_source"):
        for case in cases:
            kw = {**base, "scenario": scenario}
            tasks += [(case, tuple(kw.items()), seed) for seed in range(repeats)]
    start = time.perf_counter()
    episodes = run_episodes(tasks, workers)
    wall = time.perf_counter() - start
    for e in episodes:
        e["scenario"] = "goal" if e["scenario"] == "goal" else "default (searching)"
    _write_csv(out / "episodes.csv", [{k: v for k, v in e.items() if k != "distance"}
                                      for e in episodes])
    rows = _summary_rows(episodes, ("scenario", "case"))
    _write_csv(out / "summary.csv", rows)
    if plots:
        _plot_goal(rows, out / "goal.png", cases)
    from baselines.cases import CASE_LABELS

    lines = ["# Goal reaching: y_g pinned to the goal (SPEC 10.6)", "",
             f"{repeats} repeats per case, {len(tasks)} episodes, {wall:.0f} s. The goal is "
             "the default source (60, 0); 'default (searching)' is the default episode, y_g "
             "the swarm's best, measured the same way.", "",
             "| case | scenario | arrived (≤ 5 m) | median arrival time of the arrived (s) "
             "| median final distance (m) | mean robots lost |", "|---|---|---|---|---|---|"]
    for x in sorted(rows, key=lambda x: (cases.index(x["case"]), x["scenario"])):
        lines.append(f"| {CASE_LABELS.get(x['case'], x['case'])} | {x['scenario']} | "
                     f"{x['arrived_fraction']:.2f} | {_number(x['arrival_time_median'])} | "
                     f"{x['final_distance_median']:.1f} | {x['collided_mean']:.2f} |")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    return rows


def _plot_goal(rows: Sequence[dict[str, Any]], path: Path, cases: Sequence[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    x = np.arange(len(cases))
    for k, (scenario, colour) in enumerate((("goal", "C0"), ("default (searching)", "C1"))):
        sel = {r["case"]: r for r in rows if r["scenario"] == scenario}
        for ax, key in zip(axes, ("arrived_fraction", "arrival_time_median", "collided_mean"),
                           strict=True):
            ax.bar(x + 0.4 * k - 0.2, [sel[c][key] for c in cases], 0.4, color=colour,
                   label=scenario)
    titles = ("fraction arrived within 5 m", "median arrival time of the arrived (s)",
              "mean robots lost")
    for ax, title in zip(axes, titles, strict=True):
        ax.set_xticks(x, [c.replace("_rpso", "").replace("adapted", "ad.")
                          .replace("original", "or.") for c in cases], rotation=45,
                      fontsize=7, ha="right")
        ax.set_title(title, fontsize=9)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m baselines.study_moving_source",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--repeats", type=int, default=DEFAULT_REPEATS)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--goal", action="store_true", help="run the goal study instead")
    p.add_argument("--dynamics", default="ideal", choices=["ideal", "physics"])
    args = p.parse_args(argv)
    start = time.perf_counter()
    env = {"dynamics": args.dynamics}

    def study() -> int:
        if args.goal:
            goal_study(args.out, args.repeats, args.workers, env=env)
        else:
            moving_source_study(args.out, args.repeats, args.workers, env=env)
        print((args.out / "results.md").read_text())
        print(f"wall time {time.perf_counter() - start:.0f} s; outputs in {args.out}")
        return 0

    return interruptible(study, NOTHING_WRITTEN)


if __name__ == "__main__":
    raise SystemExit(main())


# --- the suite's entry points (baselines.suite) ----------------------------------------------
def _suite_env(quick: bool) -> dict[str, Any] | None:
    return {"max_steps": 40} if quick else None


def run(out: Path, repeats: int, workers: int, *, quick: bool = False) -> dict[str, Any]:
    """The moving-source study as a suite study: its outputs in ``out`` and a headline."""
    grid = ({"cases": CASES[:1], "motions": MOTIONS[-1:], "speeds": SPEEDS[-1:],
             "decays": DECAYS[:1]} if quick else {})
    rows = moving_source_study(out, repeats, workers, env=_suite_env(quick), **grid)
    headline = []
    for motion in grid.get("motions", MOTIONS):
        cell = [r for r in rows if r["case"] == "adapted_rpso_dvc"
                and r["source_motion"] == motion and r["source_speed"] == max(
                    grid.get("speeds", SPEEDS))]
        static = [r for r in cell if r["memory"] == "static"]
        decay = [r for r in cell if r["memory"] == "decay"]
        if static and decay:
            best = min(decay, key=lambda r: r["final_distance_median"])
            headline.append(
                f"DVC, {motion} source at {max(grid.get('speeds', SPEEDS))} m/s: final distance "
                f"{static[0]['final_distance_median']:.1f} m (static memory) vs "
                f"{best['final_distance_median']:.1f} m (decay λ = {best['memory_decay']})")
    return {"headline": headline, "files": ["moving_source.png", "results.md", "summary.csv",
                                            "episodes.csv", "distance_curves.csv"]}


def run_goal(out: Path, repeats: int, workers: int, *, quick: bool = False) -> dict[str, Any]:
    """The goal-reaching study as a suite study."""
    cases = ("adapted_rpso_dvc",) if quick else None
    rows = goal_study(out, repeats, workers, cases=cases, env=_suite_env(quick))
    headline = [f"{r['case']} ({r['scenario']}): arrived {100 * r['arrived_fraction']:.0f} % "
                f"of episodes, {r['collided_mean']:.2f} robots lost"
                for r in rows if r["case"] == "adapted_rpso_dvc"]
    return {"headline": headline, "files": ["goal.png", "results.md", "summary.csv",
                                            "episodes.csv"]}
