"""Study 3, imperfect sensing (α exists to absorb measurement error, Section 4.1 and eq. 40).

Two parts, on the default course (N = 6, the physics robots):

1. **σ × α**: DVC with α ∈ {0.5, 0.7, 0.9} (U = α·s1/Δt: the fraction of the nearest free
   distance a robot may cover in one step) against range noise σ ∈ {0, 0.05, 0.1, 0.2, 0.3,
   0.5} m. A smaller α leaves a larger margin for an over-read distance, at the price of
   speed: the question is where the trade-off turns.
2. **every noise kind, every case**: each kind alone at two levels (range noise 0.1 / 0.3 m,
   sector dropout 0.1 / 0.3, position noise 0.1 / 0.5 m, cost noise 0.1 / 1 m), every Table 1
   case at Table 1's parameters, beside the noiseless episodes (which are the default ones,
   bit for bit).

Outputs in ``OUT``: ``noise_alpha.png`` (final fitness and collided fraction against σ, one
line per α), ``table.md``, ``episodes.csv``, ``raw/`` (the kept cells).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from baselines.cases import CASE_LABELS, TABLE1_CASES, PolicyParams
from baselines.study_common import Cell, group, median_iqr, plt, run_cells, write_rows

SIGMAS = (0.0, 0.05, 0.1, 0.2, 0.3, 0.5)
ALPHAS = (0.5, 0.7, 0.9)
KINDS = {  # keyword: (levels, unit)
    "range_noise": ((0.1, 0.3), "m"),
    "sector_dropout": ((0.1, 0.3), ""),
    "position_noise": ((0.1, 0.5), "m"),
    "cost_noise": ((0.1, 1.0), "m"),
}


def cells(quick: bool = False) -> list[Cell]:
    """The σ × α grid (DVC only) and the kinds × levels × cases table."""
    extra = {"max_steps": 40} if quick else {}
    sigmas = (0.0, 0.3) if quick else SIGMAS
    out = [Cell(f"alpha{a}_sigma{s}", {"range_noise": s, **extra}, ("adapted_rpso_dvc",),
                {"part": "alpha", "kind": "range_noise", "level": s, "alpha": a},
                PolicyParams(alpha=a)) for a in ALPHAS for s in sigmas]
    out.append(Cell("none", dict(extra), TABLE1_CASES,
                    {"part": "kinds", "kind": "none", "level": 0.0, "alpha": 0.9}))
    for kind, (levels, _) in KINDS.items():
        for level in levels[-1:] if quick else levels:
            out.append(Cell(f"{kind}{level}", {kind: level, **extra}, TABLE1_CASES,
                            {"part": "kinds", "kind": kind, "level": level, "alpha": 0.9}))
    return out


def run(out_dir: Path, repeats: int, workers: int = 1, *, progress: bool = True,
        quick: bool = False) -> dict[str, Any]:
    """Run (or resume) the study; write the figure, the table and the rows."""
    out = Path(out_dir)
    rows = run_cells(out, cells(quick), repeats, workers, progress=progress, desc="noise")
    write_rows(out / "episodes.csv", rows)
    alpha_rows = [r for r in rows if r["part"] == "alpha"]
    stats = group(alpha_rows, "alpha", "level")
    figure(stats, out / "noise_alpha.png")
    lines = [f"# Imperfect sensing, {repeats} repeats per cell (default course, N = 6)", "",
             "## DVC: range noise σ against α", "",
             "| α | σ (m) | final fitness (m), median [q1, q3] | collided fraction, median "
             "[q1, q3] |", "|---|---|---|---|"]
    for (a, s), rs in stats.items():
        f = median_iqr([r["final_fitness"] for r in rs])
        c = median_iqr([r["collided_fraction"] for r in rs])
        lines.append(f"| {a} | {s} | {f[0]:.1f} [{f[1]:.1f}, {f[2]:.1f}] | {c[0]:.3f} "
                     f"[{c[1]:.3f}, {c[2]:.3f}] |")
    kinds = group([r for r in rows if r["part"] == "kinds"], "kind", "level")
    lines += ["", "## Every noise kind alone, every case (median final fitness m / mean "
              "collided fraction)", "",
              "| noise | " + " | ".join(CASE_LABELS[c] for c in TABLE1_CASES) + " |",
              "|---|" + "---|" * len(TABLE1_CASES)]
    for (kind, level), rs in kinds.items():
        by_case = group(rs, "case")
        cols = []
        for case in TABLE1_CASES:
            cr = by_case[(case,)]
            f = median_iqr([r["final_fitness"] for r in cr])[0]
            c = sum(r["collided_fraction"] for r in cr) / len(cr)
            cols.append(f"{f:.1f} / {c:.2f}")
        name = "none" if kind == "none" else f"{kind} = {level}"
        lines.append(f"| {name} | " + " | ".join(cols) + " |")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    headline = []
    for a in ALPHAS:
        pts = [(s, median_iqr([r["final_fitness"] for r in rs])[0],
                sum(r["collided_fraction"] for r in rs) / len(rs))
               for (aa, s), rs in stats.items() if aa == a]
        headline.append(f"DVC α={a}: " + ", ".join(
            f"σ={s}: {f:.1f} m / {c:.2f} lost" for s, f, c in pts))
    return {"headline": headline, "files": ["noise_alpha.png", "table.md", "episodes.csv"]}


def figure(stats: dict[tuple[Any, ...], list[dict]], path: Path) -> Path:
    """Median final fitness and mean collided fraction of DVC against σ, one line per α."""
    pyplot = plt()
    fig, axes = pyplot.subplots(1, 2, figsize=(11, 4.2))
    for a in ALPHAS:
        keys = sorted(s for aa, s in stats if aa == a)
        f = [median_iqr([r["final_fitness"] for r in stats[a, s]]) for s in keys]
        c = [sum(r["collided_fraction"] for r in stats[a, s]) / len(stats[a, s]) for s in keys]
        line, = axes[0].plot(keys, [m for m, _, _ in f], marker="o", label=f"α = {a}")
        axes[0].fill_between(keys, [q for _, q, _ in f], [q for _, _, q in f],
                             color=line.get_color(), alpha=0.15)
        axes[1].plot(keys, c, marker="o", color=line.get_color(), label=f"α = {a}")
    axes[0].set_ylabel("final fitness, m (median, quartiles shaded)")
    axes[1].set_ylabel("collided fraction (mean over episodes)")
    for ax in axes:
        ax.set_xlabel("range noise σ, m")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle("DVC under range noise: α against σ (default course, N = 6)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot.close(fig)
    return path


if __name__ == "__main__":  # the study runs through the suite: its folder, repeats and resume
    from baselines.suite import study_main

    raise SystemExit(study_main("noise"))
