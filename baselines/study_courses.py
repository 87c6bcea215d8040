"""Study 5, other courses: a random forest, and the gap-width test of Section 5.1's "1 m
robots pass 1.2 m openings without any risk".

1. **forest** (:mod:`swarm_env.scenario.forest`, the default course's density and 1.2 m
   minimum gap) beside the default layered course, on course seeds 0, 1, 2, every case.
2. **gap widths** (:mod:`swarm_env.scenario.gap_course`): for each width w ∈ {1.05, 1.1, 1.2,
   1.3, 1.5, 1.75, 2.0} m, a wall with seven openings all of width w (so the swarm has a
   choice, and a robot lost there was lost at an opening of that width); every case: the
   fraction of robots lost at the wall (disabled within 1.5 m of it), lost anywhere, and
   through the wall by the end.

Outputs in ``OUT``: ``gap_widths.png`` (lost-at-the-wall and through fractions against w,
one line per case), ``table.md``, ``episodes.csv``, ``raw/``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from baselines.cases import CASE_LABELS, TABLE1_CASES
from baselines.study_common import Cell, group, median_iqr, plt, run_cells, write_rows

WIDTHS = (1.05, 1.1, 1.2, 1.3, 1.5, 1.75, 2.0)
OPENINGS = 7
COURSE_SEEDS = (0, 1, 2)


def cells(quick: bool = False) -> list[Cell]:
    """Forest and layered course per course seed; the gap wall per width."""
    extra = {"max_steps": 40} if quick else {}
    seeds = COURSE_SEEDS[:1] if quick else COURSE_SEEDS
    widths = (1.05, 2.0) if quick else WIDTHS
    out = [Cell(f"{sc}_seed{s}", {"scenario": sc, "course_seed": s, **extra}, TABLE1_CASES,
                {"part": "forest", "scenario": sc, "course_seed": s, "width": ""})
           for sc in ("obstacle_course", "forest") for s in seeds]
    out += [Cell(f"gap{w}", {"scenario": "gap_course", "gap_widths": (w,) * OPENINGS, **extra},
                 TABLE1_CASES, {"part": "gap", "scenario": "gap_course", "course_seed": 0,
                                "width": w}) for w in widths]
    return out


def run(out_dir: Path, repeats: int, workers: int = 1, *, progress: bool = True,
        quick: bool = False) -> dict[str, Any]:
    """Run (or resume) the study; write the figure, the table and the rows."""
    out = Path(out_dir)
    rows = run_cells(out, cells(quick), repeats, workers, progress=progress, desc="courses")
    write_rows(out / "episodes.csv", rows)
    lines = [f"# Other courses, {repeats} repeats per cell and case (N = 6)", "",
             "## Random forest beside the layered course (course seeds pooled)", "",
             "| case | layered: fitness (m) / collided | forest: fitness (m) / collided |",
             "|---|---|---|"]
    forest = group([r for r in rows if r["part"] == "forest"], "scenario", "case")
    for case in TABLE1_CASES:
        cols = []
        for sc in ("obstacle_course", "forest"):
            rs = forest[sc, case]
            f = median_iqr([r["final_fitness"] for r in rs])
            c = sum(r["collided_fraction"] for r in rs) / len(rs)
            cols.append(f"{f[0]:.1f} [{f[1]:.1f}, {f[2]:.1f}] / {c:.3f}")
        lines.append(f"| {CASE_LABELS[case]} | " + " | ".join(cols) + " |")
    gap = group([r for r in rows if r["part"] == "gap"], "width", "case")
    widths = sorted({w for w, _ in gap})
    lines += ["", f"## Gap wall: {OPENINGS} openings of width w", "",
              "Per cell, means over the episodes: robots lost at the wall (disabled within "
              "1.5 m of it in x) / robots lost anywhere / robots through the wall (their "
              "centre past it at the end, disabled ones included) / robots lost next to "
              "another robot (their nearest body at the end is a robot).", "",
              "| w (m) | " + " | ".join(CASE_LABELS[c] for c in TABLE1_CASES) + " |",
              "|---|" + "---|" * len(TABLE1_CASES)]
    for w in widths:
        cols = []
        for case in TABLE1_CASES:
            rs = gap[w, case]
            wall, lost = _mean(rs, "lost_at_line_fraction"), _mean(rs, "collided_fraction")
            cols.append(f"{wall:.2f} / {lost:.2f} / {_mean(rs, 'passed_fraction'):.2f} / "
                        f"{_mean(rs, 'lost_to_robot_fraction'):.2f}")
        lines.append(f"| {w} | " + " | ".join(cols) + " |")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    figure(gap, widths, out / "gap_widths.png")
    dvc = {w: (_mean(gap[w, "adapted_rpso_dvc"], "lost_at_line_fraction"),
               _mean(gap[w, "adapted_rpso_dvc"], "passed_fraction")) for w in widths}
    fl = {sc: median_iqr([r["final_fitness"] for r in forest[sc, "adapted_rpso_dvc"]])[0]
          for sc in ("obstacle_course", "forest")}
    headline = ["DVC gap wall, lost at the wall / through it, by width: " + ", ".join(
        f"{w}: {lo:.2f} / {th:.2f}" for w, (lo, th) in dvc.items()),
        f"DVC median final fitness: layered {fl['obstacle_course']:.1f} m, forest "
        f"{fl['forest']:.1f} m"]
    return {"headline": headline, "files": ["gap_widths.png", "table.md", "episodes.csv"]}


def _mean(rows: list[dict], key: str) -> float:
    return sum(r[key] for r in rows) / len(rows)


def figure(gap: dict[tuple[Any, ...], list[dict]], widths: list[float], path: Path) -> Path:
    """Lost and passed fractions against the opening width, one line per case."""
    pyplot = plt()
    fig, axes = pyplot.subplots(1, 2, figsize=(12, 4.5))
    for case in TABLE1_CASES:
        style = "-" if case.startswith("adapted") else "--"
        for ax, key in zip(axes, ("lost_at_line_fraction", "passed_fraction"), strict=True):
            ax.plot(widths, [_mean(gap[w, case], key) for w in widths], style, marker="o",
                    label=CASE_LABELS[case])
    axes[0].set_ylabel("robots lost at the wall (mean fraction)")
    axes[1].set_ylabel("robots through the wall (mean fraction)")
    for ax in axes:
        ax.axvline(1.2, color="grey", lw=0.8, ls=":")
        ax.set_xlabel("opening width w, m (robot diameter 1 m; dotted: 1.2 m)")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.suptitle(f"Gap wall: {OPENINGS} openings of width w (N = 6)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot.close(fig)
    return path


if __name__ == "__main__":  # the study runs through the suite: its folder, repeats and resume
    from baselines.suite import study_main

    raise SystemExit(study_main("courses"))
