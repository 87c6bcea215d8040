"""The paper's findings (SPEC section 6) checked against an evaluation summary.

Each claim is judged on medians over the repeats, as the paper's Figure 6 shows the median run;
means are reported beside them. A claim whose cases were not run reads "not run".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from baselines.cases import CASE_LABELS, TABLE1_CASES

RHOS = ("0.5", "1", "2")
# "Progresses fastest at first": judged on the median fitness after 10 steps, the open field
# before the first layer (at 2.7 m/s the swarm needs ~3 steps to reach x = 7; the median
# CoM of every case is still short of it at step 10).
EARLY_STEP = 10


@dataclass(frozen=True)
class Claim:
    """One finding: what the paper says, what we measured, and whether it holds."""

    number: str
    text: str
    measured: str
    holds: bool | None  # None: the cases it needs were not run


def _get(summary: dict[str, Any], case: str) -> dict[str, Any] | None:
    return summary["cases"].get(case)


def _med(summary: dict[str, Any], case: str, key: str) -> float:
    return summary["cases"][case][key]["median"]


def _mean(summary: dict[str, Any], case: str, key: str) -> float:
    return summary["cases"][case][key]["mean"]


def check_claims(summary: dict[str, Any]) -> list[Claim]:
    """Evaluate every finding that the summary's cases allow."""
    s = summary
    n = s["n_robots"]
    layers = s["layer_x"]
    # Table 1's seven cases only: the PSO baselines and our own additions (the safe DVC)
    # are not the paper's comparison, so they never decide "best", "lowest" or "the others"
    table1 = [c for c in TABLE1_CASES if c in s["cases"]]
    claims: list[Claim] = []
    have = lambda *cases: all(_get(s, c) is not None for c in cases)  # noqa: E731

    dvc = "adapted_rpso_dvc"
    if have(dvc) and len(table1) > 1:
        best = max(table1, key=lambda c: _med(s, c, "final_fitness"))
        fifth = layers[4] if len(layers) >= 5 else float("nan")
        med_f = _med(s, dvc, "final_fitness")
        claims.append(Claim(
            "1", "Adapted RPSO + DVC: no collisions (median), the highest fitness, and its "
            "median CoM passes the 5th layer",
            f"median collided {_med(s, dvc, 'collided'):g} (mean {_mean(s, dvc, 'collided'):.2f}"
            f"/{n}); median final fitness {med_f:.1f} m (best case: {best}); 5th layer at "
            f"x = {fifth:g}",
            _med(s, dvc, "collided") == 0 and best == dvc and med_f > fifth,
        ))
    else:
        claims.append(Claim("1", "Adapted RPSO + DVC best and collision-free", "", None))

    a2 = "adapted_rpso_rho2"
    if have(a2) and len(table1) > 1:
        worst = min(table1, key=lambda c: _med(s, c, "final_fitness"))
        claims.append(Claim(
            "2", "Adapted RPSO ρ = 2: no collisions (median) but the lowest fitness of all cases",
            f"median collided {_med(s, a2, 'collided'):g} (mean {_mean(s, a2, 'collided'):.2f}); "
            f"median final fitness {_med(s, a2, 'final_fitness'):.1f} m (lowest: {worst})",
            _med(s, a2, "collided") == 0 and worst == a2,
        ))
    else:
        claims.append(Claim("2", "Adapted RPSO ρ = 2 safest and slowest", "", None))

    a05 = "adapted_rpso_rho0.5"
    if have(a05):
        claims.append(Claim(
            "3", "Adapted RPSO ρ = 0.5: every robot collides (median)",
            f"median collided {_med(s, a05, 'collided'):g}/{n} "
            f"(mean {_mean(s, a05, 'collided'):.2f})",
            _med(s, a05, "collided") == n,
        ))
    else:
        claims.append(Claim("3", "Adapted RPSO ρ = 0.5 all collide", "", None))

    for family, label in (("original_rpso", "original"), ("adapted_rpso", "adapted")):
        cases = [f"{family}_rho{r}" for r in RHOS]
        if have(*cases):
            meds = [_med(s, c, "collided") for c in cases]
            means = [_mean(s, c, "collided") for c in cases]
            holds = all(a >= b for a, b in zip(meds, meds[1:], strict=False)) and all(
                a > b for a, b in zip(means, means[1:], strict=False))
            claims.append(Claim(
                "4" + ("a" if label == "original" else "b"),
                f"{label.capitalize()} RPSO: collisions fall as ρ grows (0.5 → 1 → 2)",
                "median collided " + " → ".join(f"{m:g}" for m in meds)
                + "; mean " + " → ".join(f"{m:.2f}" for m in means),
                holds,
            ))
        else:
            claims.append(Claim("4", f"{label} RPSO collisions fall with ρ", "", None))

    originals = [f"original_rpso_rho{r}" for r in RHOS]
    adapted = [f"adapted_rpso_rho{r}" for r in RHOS] + [dvc]
    if have(*originals, *adapted):
        low = all(_med(s, c, "collided") >= n / 2 for c in originals)
        k = min(EARLY_STEP, len(s["cases"][dvc]["fitness_curve_median"]) - 1)
        early_o = min(s["cases"][c]["fitness_curve_median"][k] for c in originals)
        early_a = max(s["cases"][c]["fitness_curve_median"][k] for c in adapted)
        third = layers[2] if len(layers) >= 3 else float("nan")
        others = [c for c in table1 if c != dvc]
        past3 = [c for c in others if _med(s, c, "final_fitness") > third]
        claims.append(Claim(
            "5", "Original RPSO: low survivability in every case (median ≥ half collided), "
            "fastest at first, and no case but DVC passes the 3rd layer",
            "median collided " + ", ".join(f"{_med(s, c, 'collided'):g}" for c in originals)
            + f"; fitness at step {k}: slowest original {early_o:.1f} vs fastest adapted "
            f"{early_a:.1f}; past the 3rd layer (x = {third:g}): {past3 or 'none'}",
            low and early_o > early_a and not past3,
        ))
    else:
        claims.append(Claim("5", "Original RPSO fast but fragile", "", None))
    return claims


def claims_markdown(summary: dict[str, Any], title: str | None = None) -> str:
    """A Markdown page: the results table and the claims marked reproduced or not."""
    env = summary["config"]["env"]
    dyn = env["episode"]["dynamics"]
    model = env.get("robot", {}).get("model", "holonomic")
    if title is None:  # the robot model named unless it is the default one
        title = f"Results — {dyn} dynamics" + (
            f", {model} robots" if dyn == "physics" and model != "holonomic" else "")
    n = summary["n_robots"]
    reps = summary["config"]["repeats"]
    lines = [f"## {title}", "",
             f"{reps} repeats per case, seeds {summary['seeds'][0]}…{summary['seeds'][-1]}, "
             f"{n} robots, {summary['config']['env']['episode']['max_steps']} steps; "
             f"wall time {summary['wall_time_s']:.1f} s.", "",
             "| case | final fitness median [q1, q3] (m) | mean | collided median [q1, q3] "
             "| collided mean | layers passed (median) |",
             "|---|---|---|---|---|---|"]
    for case, c in summary["cases"].items():
        f, k = c["final_fitness"], c["collided"]
        lines.append(
            f"| {CASE_LABELS.get(case, case)} (`{case}`) | {f['median']:.1f} "
            f"[{f['q1']:.1f}, {f['q3']:.1f}] | {f['mean']:.1f} | {k['median']:g} "
            f"[{k['q1']:g}, {k['q3']:g}] of {n} | {k['mean']:.2f} | "
            f"{c['layers_passed']['median']:g} |")
    lines += ["", "| # | the paper reports | we measured | reproduced |", "|---|---|---|---|"]
    for claim in check_claims(summary):
        mark = {True: "yes", False: "**no**", None: "not run"}[claim.holds]
        lines.append(f"| {claim.number} | {claim.text} | {claim.measured} | {mark} |")
    return "\n".join(lines) + "\n"


PAPER_GAZEBO_DVC_MEAN = 47.0  # Section 5.3: DVC reaches "an average fitness of 47"


def physics_claims(ideal: dict[str, Any], physics: dict[str, Any]) -> list[Claim]:
    """Finding 6: with inertia the results stay close to the ideal ones, DVC stays best (6a),
    and DVC's mean fitness is about the paper's 47 m (6b, within 15%).

    "Close" is judged case by case: the physics median final fitness within 25% (or 2 m) of
    the ideal one, and the median collided count within one robot.
    """
    shared = [c for c in ideal["cases"] if c in physics["cases"]]
    dvc = "adapted_rpso_dvc"
    if dvc not in shared or len(shared) < 2:
        return [Claim("6", "Physics mode close to ideal; DVC best (mean fitness ~47)", "", None)]
    best = max(shared, key=lambda c: _med(physics, c, "final_fitness"))
    far = []
    for c in shared:
        fi, fp = _med(ideal, c, "final_fitness"), _med(physics, c, "final_fitness")
        ki, kp = _med(ideal, c, "collided"), _med(physics, c, "collided")
        if abs(fp - fi) > max(2.0, 0.25 * abs(fi)) or abs(kp - ki) > 1:
            far.append(f"{c} ({fi:.1f}→{fp:.1f} m, {ki:g}→{kp:g} collided)")
    mean = _mean(physics, dvc, "final_fitness")
    return [
        Claim("6a", "Physics mode (inertia, the paper's Gazebo): results close to the ideal "
              "ones, DVC still best",
              f"best case {best}; cases far from ideal: {far or 'none'}",
              best == dvc and not far),
        Claim("6b", f"… DVC reaching a mean fitness of about {PAPER_GAZEBO_DVC_MEAN:g} m",
              f"DVC mean final fitness {mean:.1f} m (ideal "
              f"{_mean(ideal, dvc, 'final_fitness'):.1f} m)",
              abs(mean - PAPER_GAZEBO_DVC_MEAN) <= 0.15 * PAPER_GAZEBO_DVC_MEAN),
    ]


def physics_claim_markdown(ideal: dict[str, Any], physics: dict[str, Any]) -> str:
    """Finding 6 as Markdown table rows."""
    rows = ["| # | the paper reports | we measured | reproduced |", "|---|---|---|---|"]
    for claim in physics_claims(ideal, physics):
        mark = {True: "yes", False: "**no**", None: "not run"}[claim.holds]
        rows.append(f"| {claim.number} | {claim.text} | {claim.measured} | {mark} |")
    return "\n".join(rows) + "\n"
