"""Study of limited communication (SPEC 10.4): a robot's y_g is the best personal best among
the robots within r_c metres (optionally k steps old), on the default course.

:func:`comms_study` runs each case in ``cases`` at every range in ``ranges`` (``None``:
unlimited, the paper) and every delay in ``delays``, ``repeats`` episodes each (repeat i: seed
i, the same starts and policy draws for every setting), in the idealized mode unless ``env``
says otherwise, and writes into ``out``: ``episodes.csv`` (one row per episode: final fitness
(eq. 42), robots collided, the final distance to the source), ``summary.csv`` (medians,
quartiles, means per setting), ``comms.png`` (median final fitness and mean collided against
r_c, one line per case and delay) and ``results.md`` (the table).

``python -m baselines.study_comms --out results/suite/comms --workers 2`` (``--repeats``
default :data:`DEFAULT_REPEATS`).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.study_common import NOTHING_WRITTEN, interruptible
from baselines.study_moving_source import BASE_ENV, Task, _write_csv, run_episodes

__all__ = ["DEFAULT_REPEATS", "comms_study"]

DEFAULT_REPEATS = 20
CASES = ("adapted_rpso_dvc", "adapted_rpso_rho1", "adapted_rpso_rho2", "original_rpso_rho1")
RANGES: tuple[float | None, ...] = (None, 20.0, 10.0, 5.0, 3.0, 2.0, 0.0)
DELAYS = (0, 5)


def _range_label(r: float | None) -> str:
    return "∞" if r is None else f"{r:g}"


def comms_study(out: Path | str, repeats: int = DEFAULT_REPEATS, workers: int = 1, *,
                cases: Sequence[str] = CASES, ranges: Sequence[float | None] = RANGES,
                delays: Sequence[int] = DELAYS, env: dict[str, Any] | None = None,
                plots: bool = True) -> list[dict[str, Any]]:
    """Run the communication-range study (module docstring) into ``out``; returns the rows."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = {**BASE_ENV, **(env or {}), "scenario": "moving_source"}  # speed 0: the default
    tasks: list[Task] = []
    for case in cases:
        for delay in delays:
            for r in ranges:
                kw = {**base, "comm_range": r, "comm_delay": int(delay)}
                tasks += [(case, tuple(kw.items()), seed) for seed in range(repeats)]
    start = time.perf_counter()
    episodes = run_episodes(tasks, workers)
    wall = time.perf_counter() - start
    _write_csv(out / "episodes.csv", [
        {"case": e["case"], "comm_range": _range_label(e["comm_range"]),
         "comm_delay": e["comm_delay"], "seed": e["seed"], "final_fitness": e["fitness"],
         "collided": e["collided"], "final_distance": e["final_distance"]} for e in episodes])
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for e in episodes:
        groups.setdefault((e["case"], e["comm_delay"], e["comm_range"]), []).append(e)
    rows = []
    for (case, delay, r), group in groups.items():
        f = np.array([e["fitness"] for e in group])
        c = np.array([e["collided"] for e in group])
        q1, med, q3 = np.percentile(f, [25, 50, 75])
        rows.append({"case": case, "comm_delay": delay, "comm_range": _range_label(r),
                     "repeats": len(group), "final_fitness_median": float(med),
                     "final_fitness_q1": float(q1), "final_fitness_q3": float(q3),
                     "collided_median": float(np.median(c)), "collided_mean": float(c.mean())})
    _write_csv(out / "summary.csv", rows)
    if plots:
        _plot(rows, out / "comms.png", cases, ranges, delays)
    from baselines.cases import CASE_LABELS

    lines = ["# Limited communication: y_g from the robots within r_c (SPEC 10.4)", "",
             f"Default course, {repeats} repeats per setting, {len(tasks)} episodes, "
             f"{wall:.0f} s. Cells: median final fitness (m, eq. 42) / mean robots collided "
             "(of 6).", "",
             "| case | delay k | " + " | ".join(f"r_c = {_range_label(r)}" for r in ranges)
             + " |", "|---|---" + "|---" * len(ranges) + "|"]
    index = {(x["case"], x["comm_delay"], x["comm_range"]): x for x in rows}
    for case in cases:
        for delay in delays:
            cells = [index[case, delay, _range_label(r)] for r in ranges]
            lines.append(f"| {CASE_LABELS.get(case, case)} | {delay} | " + " | ".join(
                f"{x['final_fitness_median']:.1f} / {x['collided_mean']:.2f}" for x in cells)
                + " |")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    return rows


def _plot(rows: Sequence[dict[str, Any]], path: Path, cases: Sequence[str],
          ranges: Sequence[float | None], delays: Sequence[int]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from baselines.cases import CASE_LABELS

    finite = [r for r in ranges if r is not None]
    unlimited = 1.6 * max(finite) if finite else 1.0  # where "∞" is drawn
    xs = [unlimited if r is None else r for r in ranges]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    index = {(x["case"], x["comm_delay"], x["comm_range"]): x for x in rows}
    for n, case in enumerate(cases):
        for delay in delays:
            sel = [index[case, delay, _range_label(r)] for r in ranges]
            style = dict(color=f"C{n}", ls="-" if delay == delays[0] else "--", marker="o",
                         ms=3, label=f"{CASE_LABELS.get(case, case)}, k={delay}")
            axes[0].plot(xs, [x["final_fitness_median"] for x in sel], **style)
            axes[1].plot(xs, [x["collided_mean"] for x in sel], **style)
    for ax, label in zip(axes, ("median final fitness (m)", "mean robots collided"),
                         strict=True):
        ax.set_xscale("symlog", linthresh=1.0)
        ax.set_xticks(xs, [_range_label(r) for r in ranges])
        ax.set_xlabel("communication range r_c (m)")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m baselines.study_comms",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--repeats", type=int, default=DEFAULT_REPEATS)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--dynamics", default="ideal", choices=["ideal", "physics"])
    args = p.parse_args(argv)
    start = time.perf_counter()

    def study() -> int:
        comms_study(args.out, args.repeats, args.workers, env={"dynamics": args.dynamics})
        print((args.out / "results.md").read_text())
        print(f"wall time {time.perf_counter() - start:.0f} s; outputs in {args.out}")
        return 0

    return interruptible(study, NOTHING_WRITTEN)


if __name__ == "__main__":
    raise SystemExit(main())



def run(out: Path, repeats: int, workers: int, *, quick: bool = False) -> dict[str, Any]:
    """The communication-range study as a suite study (:mod:`baselines.suite`)."""
    grid = ({"cases": CASES[:1], "ranges": (None, 3.0), "delays": (0,),
             "env": {"max_steps": 40}} if quick else {})
    rows = comms_study(out, repeats, workers, **grid)
    dvc = [r for r in rows if r["case"] == "adapted_rpso_dvc" and r["comm_delay"] == 0]
    line = ", ".join(f"{r['comm_range']}: {r['final_fitness_median']:.1f} m" for r in dvc)
    return {"headline": [f"DVC median final fitness by r_c: {line}"],
            "files": ["comms.png", "results.md", "summary.csv", "episodes.csv"]}
