"""Study 1, scale (Section 5.1: "applicable to large swarms (>100 robots) ... without
additional tuning"): every Table 1 case on the course family of N = 6, 12, 30, 100, 300.

The course grows with N (:func:`swarm_env.scenario.course_for`: start square, height and
obstacles per layer at the default density; the layers keep their x relative to the start);
the controllers are exactly Table 1's, unretuned. Outputs in ``OUT``:

==================  ==========================================================================
file                contents
==================  ==========================================================================
``scale.png``       median final fitness and median collided fraction against N (log axis),
                    one line per case, quartiles shaded
``table.md``        the medians (and quartiles) per N and case, and the wall time per N
``episodes.csv``    every episode's row (:mod:`baselines.study_common`)
``raw/``            the cells, one per N (kept: a rerun skips them)
==================  ==========================================================================
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from baselines.cases import CASE_LABELS, TABLE1_CASES
from baselines.study_common import Cell, group, median_iqr, plt, run_cells, write_rows
from swarm_env.config import CourseConfig
from swarm_env.scenario import course_for

SIZES = (6, 12, 30, 100, 300)


def cells(quick: bool = False) -> list[Cell]:
    """One cell per swarm size (quick: 6 and 12 robots, 40 steps)."""
    sizes = (6, 12) if quick else SIZES
    extra = {"max_steps": 40} if quick else {}
    return [Cell(f"n{n}", {"n_robots": n, **extra}, TABLE1_CASES, {"n_robots": n})
            for n in sizes]


def run(out_dir: Path, repeats: int, workers: int = 1, *, progress: bool = True,
        quick: bool = False) -> dict[str, Any]:
    """Run (or resume) the study; write the figure, the table and the rows."""
    out = Path(out_dir)
    times: dict[int, float] = {}
    rows: list[dict[str, Any]] = []
    for cell in cells(quick):
        start = time.perf_counter()
        rows.extend(run_cells(out, [cell], repeats, workers, progress=progress,
                              desc=f"scale N={cell.labels['n_robots']}"))
        times[cell.labels["n_robots"]] = time.perf_counter() - start
    write_rows(out / "episodes.csv", rows)
    stats = group(rows, "n_robots", "case")
    sizes = sorted({r["n_robots"] for r in rows})
    figure(stats, sizes, out / "scale.png")
    lines = ["The course grows with N: its start square's side and the shift of every layer "
             "(and of the source) to the right are, by N: " + ", ".join(
                 f"{n}: {_side(n):.1f} m / +{_shift(n):.1f} m" for n in sizes)
             + ". Fitness (eq. 42) is the centre of mass's x from the start square's centre "
             "(metres travelled by the mean robot); the layers passed count the grown course's "
             "layers (9 in all) behind the centre of mass. \"Next to a robot\": disabled "
             "robots whose nearest body at the end is another robot (robot–robot contacts).",
             "",
             "| N | case | final fitness (m), median [q1, q3] | collided fraction, median "
             "[q1, q3] | collided fraction, mean | of which next to a robot, mean | layers "
             "passed, median |",
             "|---|---|---|---|---|---|---|"]
    for (n, case), rs in stats.items():
        f, c = median_iqr([r["final_fitness"] for r in rs]), median_iqr(
            [r["collided_fraction"] for r in rs])
        mean_c = sum(r["collided_fraction"] for r in rs) / len(rs)
        layers = median_iqr([r["layers_passed"] for r in rs])[0]
        robot = sum(r["lost_to_robot_fraction"] for r in rs) / len(rs)
        lines.append(f"| {n} | {CASE_LABELS[case]} | {f[0]:.1f} [{f[1]:.1f}, {f[2]:.1f}] | "
                     f"{c[0]:.3f} [{c[1]:.3f}, {c[2]:.3f}] | {mean_c:.3f} | {robot:.3f} | "
                     f"{layers:g} |")
    lines += ["", "Wall time per N (this run's cells; 0 for cells kept from an earlier run): "
              + ", ".join(f"N={n}: {t:.0f} s" for n, t in times.items())]
    (out / "table.md").write_text(
        f"# Scale: every case, unretuned, {repeats} repeats per cell\n\n" + "\n".join(lines)
        + "\n")
    dvc = {n: median_iqr([r["final_fitness"] for r in stats[n, "adapted_rpso_dvc"]])[0]
           for n in sizes}
    lost = {n: median_iqr([r["collided_fraction"] for r in stats[n, "adapted_rpso_dvc"]])[0]
            for n in sizes}
    layers = {n: median_iqr([r["layers_passed"] for r in stats[n, "adapted_rpso_dvc"]])[0]
              for n in sizes}
    headline = ["DVC median final fitness by N: " + ", ".join(f"{n}: {dvc[n]:.1f} m"
                                                              for n in sizes),
                "DVC median collided fraction by N: " + ", ".join(f"{n}: {lost[n]:.3f}"
                                                                  for n in sizes),
                "DVC median layers passed (of 9) by N: " + ", ".join(f"{n}: {layers[n]:g}"
                                                                     for n in sizes)]
    return {"headline": headline, "files": ["scale.png", "table.md", "episodes.csv"]}


def _side(n: int) -> float:
    return course_for(CourseConfig(), n).start_size


def _shift(n: int) -> float:
    return (_side(n) - CourseConfig().start_size) / 2.0


def figure(stats: dict[tuple[Any, ...], list[dict]], sizes: list[int], path: Path) -> Path:
    """Final fitness and collided fraction against N, one line per case."""
    pyplot = plt()
    fig, axes = pyplot.subplots(1, 3, figsize=(17, 4.8))
    for case in TABLE1_CASES:
        for ax, metric in zip(axes, ("final_fitness", "collided_fraction", "layers_passed"),
                              strict=True):
            med, q1, q3 = zip(*(median_iqr([r[metric] for r in stats[n, case]])
                                for n in sizes), strict=True)
            style = "-" if case.startswith("adapted") else "--"
            line, = ax.plot(sizes, med, style, marker="o", label=CASE_LABELS[case])
            ax.fill_between(sizes, q1, q3, color=line.get_color(), alpha=0.12)
    for ax, label in zip(axes, ("final fitness, m (median)", "collided fraction (median)",
                                "layers passed by the centre of mass (median)"), strict=True):
        ax.set_xscale("log")
        ax.set_xticks(sizes, [str(n) for n in sizes])
        ax.set_xlabel("swarm size N")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.suptitle("Scale: Table 1's cases, unretuned, on the course grown with N")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot.close(fig)
    return path


if __name__ == "__main__":  # the study runs through the suite: its folder, repeats and resume
    from baselines.suite import study_main

    raise SystemExit(study_main("scale"))
