"""Study 7, Δt invariance (Problem 2): the same 750 s at Δt ∈ {0.25, 0.5, 1, 2} s.

The guideline (Section 3.5, eqs. 31–34) ties the coefficients to Δt: for a desired top speed U
and acceleration A+, β = A+·Δt/U (eq. 33), ω = 1 − β (eq. 34) and ĉ = A+·Δt/√d (eq. 31). Re-tuned
this way the adapted controllers should keep their physical bounds — speed ≤ U (eq. 28),
acceleration from rest ≤ A+ (eq. 29), deceleration ≤ |A−| = 2A+ (eq. 30) — and so the same
fitness against seconds; original RPSO, whose coefficients multiply unbounded distances,
cannot be re-tuned that way and is run with Table 1's fixed constants.

==============================  ==============================================================
group                           what runs at each Δt
==============================  ==============================================================
``guideline`` (re-tuned)        adapted RPSO ρ = 0.5, 1, 2 and DVC with β = min(1, 0.9·Δt):
                                A+ = 2.43 m/s² and U = 2.7 m/s as in Table 1 at Δt = 1. At
                                Δt = 2 the guideline cannot give 2.43 m/s² (β would be 1.8 >
                                1, eq. 16): β = 1 there, A+ = U/Δt = 1.35 m/s²
``fixed``                       original RPSO ρ = 0.5, 1, 2 and, as the control, adapted RPSO
                                ρ = 1, with Table 1's constants (β = 0.9) at every Δt
==============================  ==============================================================

The idealized robots (``dynamics="ideal"``, x[k+1] = x[k] + Δt·u[k+1], the paper's MATLAB runs)
so the measured bounds are the controllers' own, not the physics mode's 5 m/s² limit; sub-step
0.05 s at every Δt (the contact test's resolution; the default 0.1 s does not divide 0.25 s).
Speeds and accelerations are measured from the positions of the operational robots
(:mod:`baselines.study_common`). Outputs in ``OUT``: ``dt.png`` (fitness against seconds per
Δt for four representative cases; measured speed and acceleration bounds against Δt per
case), ``table.md``, ``episodes.csv``, ``raw/``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from baselines.cases import CASE_LABELS, PolicyParams
from baselines.study_common import Cell, group, median_iqr, plt, run_cells, write_rows

DTS = (0.25, 0.5, 1.0, 2.0)
HORIZON_S = 750.0
CURVE_EVERY_S = 5.0
BETA_1S = 0.9  # Table 1's β at Δt = 1 s
RETUNED = ("adapted_rpso_rho0.5", "adapted_rpso_rho1", "adapted_rpso_rho2", "adapted_rpso_dvc")
FIXED = ("original_rpso_rho0.5", "original_rpso_rho1", "original_rpso_rho2",
         "adapted_rpso_rho1")
PANELS = (("guideline", "adapted_rpso_dvc"), ("guideline", "adapted_rpso_rho1"),
          ("fixed", "adapted_rpso_rho1"), ("fixed", "original_rpso_rho1"))


def guideline_beta(dt: float) -> float:
    """β that keeps Table 1's A+ = 0.9·U/(1 s) at period ``dt`` (eq. 33), capped at 1."""
    return min(1.0, BETA_1S * dt)


def cells(quick: bool = False) -> list[Cell]:
    """One cell per (Δt, group)."""
    horizon = 20.0 if quick else HORIZON_S
    dts = (0.5, 1.0) if quick else DTS
    out = []
    for dt in dts:
        env = {"dynamics": "ideal", "dt": dt, "physics_dt": 0.05,
               "max_steps": int(round(horizon / dt))}
        beta = guideline_beta(dt)
        out.append(Cell(f"dt{dt}_guideline", env, RETUNED,
                        {"dt": dt, "tuning": "guideline", "beta": beta},
                        PolicyParams(beta=beta), CURVE_EVERY_S))
        out.append(Cell(f"dt{dt}_fixed", env, FIXED, {"dt": dt, "tuning": "fixed",
                                                      "beta": BETA_1S},
                        PolicyParams(beta=BETA_1S), CURVE_EVERY_S))
    return out


def bounds(beta: float, dt: float, speed: float = 2.7) -> tuple[float, float, float]:
    """The guideline's (U, A+, |A−|) for β, Δt (eqs. 28–30, 33)."""
    accel = beta * speed / dt
    return speed, accel, 2.0 * accel


def run(out_dir: Path, repeats: int, workers: int = 1, *, progress: bool = True,
        quick: bool = False) -> dict[str, Any]:
    """Run (or resume) the study; write the figure, the table and the rows."""
    out = Path(out_dir)
    rows = run_cells(out, cells(quick), repeats, workers, progress=progress, desc="dt")
    write_rows(out / "episodes.csv", rows)
    stats = group(rows, "tuning", "case", "dt")
    dts = sorted({r["dt"] for r in rows})
    figure(stats, dts, out / "dt.png")
    lines = [f"# Δt invariance, {HORIZON_S:.0f} s per episode, {repeats} repeats per cell "
             "(ideal robots, N = 6)", "",
             "Measured over every operational robot and step of every episode: the maximum "
             "speed and acceleration (and the 99th percentile); the guideline's bounds "
             "U / A+ / |A−| for the β used (eqs. 28–30, 33).", "",
             "| tuning | case | Δt (s) | β | final fitness (m), median [q1, q3] | collided "
             "(mean) | speed max / p99 (m/s) | accel max / p99 (m/s²) | guideline U / A+ / "
             "|A−| |", "|---|---|---|---|---|---|---|---|---|"]
    for (tuning, case, dt), rs in stats.items():
        beta = rs[0]["beta"]
        f = median_iqr([r["final_fitness"] for r in rs])
        c = sum(r["collided_fraction"] for r in rs) / len(rs)
        u, ap, am = bounds(beta, dt)
        guide = f"{u:.2f} / {ap:.2f} / {am:.2f}" if case.startswith("adapted") else "—"
        lines.append(
            f"| {tuning} | {CASE_LABELS[case]} | {dt} | {beta:.3f} | {f[0]:.1f} [{f[1]:.1f}, "
            f"{f[2]:.1f}] | {c:.3f} | {max(r['speed_max'] for r in rs):.2f} / "
            f"{np.median([r['speed_p99'] for r in rs]):.2f} | "
            f"{max(r['accel_max'] for r in rs):.2f} / "
            f"{np.median([r['accel_p99'] for r in rs]):.2f} | {guide} |")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    headline = []
    for tuning, case in PANELS:
        parts = []
        for dt in dts:
            rs = stats[tuning, case, dt]
            parts.append(f"Δt={dt}: {median_iqr([r['final_fitness'] for r in rs])[0]:.1f} m, "
                         f"v≤{max(r['speed_max'] for r in rs):.2f}, "
                         f"a≤{max(r['accel_max'] for r in rs):.2f}")
        headline.append(f"{CASE_LABELS[case]} ({tuning}): " + "; ".join(parts))
    return {"headline": headline, "files": ["dt.png", "table.md", "episodes.csv"]}


def _curves(rows: list[dict]) -> np.ndarray:
    """The rows' fitness curves as one array; an episode that ended early (every robot
    disabled) keeps its last value, as :func:`swarm_env.policy.rollout` does."""
    curves = [[float(v) for v in r["curve"].split()] for r in rows]
    length = max(len(c) for c in curves)
    return np.array([c + [c[-1]] * (length - len(c)) for c in curves])


def figure(stats: dict[tuple[Any, ...], list[dict]], dts: list[float], path: Path) -> Path:
    """Top: median fitness against seconds per Δt for four cases. Bottom: the measured
    maximum speed and acceleration against Δt, per case and tuning."""
    pyplot = plt()
    fig = pyplot.figure(figsize=(16, 8.5))
    grid = fig.add_gridspec(2, 4)
    for col, (tuning, case) in enumerate(PANELS):
        ax = fig.add_subplot(grid[0, col])
        for dt in dts:
            curves = _curves(stats[tuning, case, dt])
            t = np.arange(curves.shape[1]) * max(1, round(CURVE_EVERY_S / dt)) * dt
            ax.plot(t, np.median(curves, axis=0), label=f"Δt = {dt} s")
        ax.set_title(f"{CASE_LABELS[case]}\n({tuning})", fontsize=10)
        ax.set_xlabel("simulated time, s")
        ax.grid(alpha=0.3)
        if col == 0:
            ax.set_ylabel("fitness, m (median)")
            ax.legend(fontsize=8)
    for col, (metric, label) in enumerate((("speed_max", "max speed, m/s"),
                                           ("accel_max", "max acceleration, m/s²"))):
        ax = fig.add_subplot(grid[1, 2 * col:2 * col + 2])
        for tuning, case in sorted({(t, c) for t, c, _ in stats}):
            ys = [max(r[metric] for r in stats[tuning, case, dt]) for dt in dts]
            style = "-" if tuning == "guideline" else "--"
            ax.plot(dts, ys, style, marker="o", label=f"{CASE_LABELS[case]} ({tuning})")
        if metric == "speed_max":
            ax.axhline(2.7, color="grey", ls=":", lw=0.8)
        else:
            ax.plot(dts, [bounds(min(1.0, BETA_1S * dt), dt)[2] for dt in dts], ":",
                    color="grey", label="guideline |A−| = 2A+ (re-tuned)")
            ax.set_yscale("log")
        ax.set_xscale("log", base=2)
        ax.set_xticks(dts, [str(d) for d in dts])
        ax.set_xlabel("controller period Δt, s")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if col == 1:
            ax.legend(fontsize=7, ncol=2)
    fig.suptitle("Δt invariance over 750 s (ideal robots): re-tuned by the guideline vs fixed "
                 "coefficients")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    pyplot.close(fig)
    return path


if __name__ == "__main__":  # the study runs through the suite: its folder, repeats and resume
    from baselines.suite import study_main

    raise SystemExit(study_main("dt"))
