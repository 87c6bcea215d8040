"""Figures 5 and 6 from an evaluation summary (matplotlib, imported lazily)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from baselines.cases import CASE_LABELS

_STYLE = {
    "original_rpso": {"ls": "--"},
    "adapted_rpso": {"ls": "-"},
    "pso": {"ls": ":"},
    "adapted_pso": {"ls": ":"},
}


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _style(case: str) -> dict[str, Any]:
    for prefix, style in _STYLE.items():
        if case.startswith(prefix):
            return style
    return {"ls": "-", "lw": 2.5}  # learned models stand out


def plot_fitness(summary: dict[str, Any], path: str | Path, title: str | None = None) -> Path:
    """Figure 5: the median CoM fitness over time per case (quartiles shaded), layers dotted."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 5.2))
    for x in summary["layer_x"]:
        ax.axhline(x, color="0.6", ls=":", lw=1)
    for case, c in summary["cases"].items():
        med = c["fitness_curve_median"]
        steps = range(len(med))
        (line,) = ax.plot(steps, med, label=CASE_LABELS.get(case, case), **_style(case))
        ax.fill_between(steps, c["fitness_curve_q1"], c["fitness_curve_q3"],
                        color=line.get_color(), alpha=0.12, lw=0)
        if case == "adapted_rpso_dvc":
            line.set_linewidth(2.5)
    dyn = summary["config"]["env"]["episode"]["dynamics"]
    ax.set(xlabel="controller step k (Δt = {} s)".format(
        summary["config"]["env"]["episode"]["dt"]), ylabel="fitness: CoM x (m)",
        title=title or f"Median CoM fitness over time ({dyn} dynamics, "
        f"{summary['config']['repeats']} repeats); dotted: obstacle layers")
    ax.legend(fontsize=8, loc="upper left", ncol=2)
    ax.grid(alpha=0.2)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_collisions(summary: dict[str, Any], path: str | Path, title: str | None = None) -> Path:
    """Figure 6: median collided vs operational robots at the end, per case."""
    plt = _plt()
    cases = list(summary["cases"])
    n = summary["n_robots"]
    collided = [summary["cases"][c]["collided"]["median"] for c in cases]
    means = [summary["cases"][c]["collided"]["mean"] for c in cases]
    operational = [n - k for k in collided]
    fig, ax = plt.subplots(figsize=(9, 4.8))
    x = range(len(cases))
    ax.bar(x, collided, color="#c0392b", label="collided (median)")
    ax.bar(x, operational, bottom=collided, color="#2e86c1", label="operational (median)")
    ax.scatter(x, means, color="black", marker="D", s=18, zorder=3, label="collided (mean)")
    ax.set_xticks(list(x), [CASE_LABELS.get(c, c) for c in cases], rotation=30, ha="right",
                  fontsize=8)
    ax.set_ylim(0, n)
    ax.set_ylabel("robots")
    dyn = summary["config"]["env"]["episode"]["dynamics"]
    ax.set_title(title or f"Collided vs operational robots at the end ({dyn} dynamics)")
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
