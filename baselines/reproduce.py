"""The paper reproduction: ``make reproduce`` runs this.

The seven cases of Table 1 over 100 repeats per mode, with Figures 5 and 6 and the claims
table per mode under ``--out`` (default ``results/``), a combined ``results/summary.md``, a
picture of the course and a GIF of one DVC episode. The modes (:data:`MODES`):

=================  ==========================================================================
mode               env and controllers
=================  ==========================================================================
``ideal``          ``dynamics="ideal"``: the paper's MATLAB runs
``physics``        ``robot_model="holonomic"``: inertia, bounded acceleration, no wheels
``mecanum``        ``robot_model="mecanum"``: the paper's Gazebo robots, Table 1's tuning
                   (U = 2.7 m/s, as the paper ran them)
``mecanum_tuned``  the mecanum robots with the adapted controllers tuned to their wheel
                   diamond: U = 0.9·3/√2 = 1.909 m/s
                   (:func:`swarm_env.tuning.mecanum_desired_speed`)
``diff_drive``     ``robot_model="diff_drive"``: the paper's future work, Table 1's tuning
``ideal_tuned``    the control of ``mecanum_tuned``: ideal dynamics with its U = 1.909 m/s, which
                   separates what the retuning does from what the wheels do
=================  ==========================================================================

``make reproduce`` runs every mode and ``--bounds 20`` (about three minutes on two cores), so
the committed ``results/summary.md`` is what it writes; ``--modes`` picks a subset. The page's
first line says what its modes ran (:func:`page_header`: the modes, the repeats and seeds, the
episode length when not the env's, from each mode's ``summary.json``), so a subset or a short
run is never labelled as the full reproduction. An ``--out`` that is a file is an error (exit 2),
as every bad option, before anything runs.
With the mecanum mode the paper's Gazebo claims are checked on it (:func:`gazebo_claims`),
and with more than one model a comparison table of every case is written.
``--bounds`` measures the speed and acceleration the robots execute under the adapted
controllers against eqs. 25–30 (:func:`measure_bounds`).

Each mode's evaluation journals its episodes as they finish (``<out>/<mode>/episodes.jsonl``,
see :mod:`baselines.evaluate`): Ctrl-C or SIGTERM stops it with one line saying what was kept
(exit 130/143), and ``--resume`` (``make reproduce REPRODUCE_ARGS=--resume``) finishes an
interrupted run — a mode already complete is kept as it is — with the same results as an
uninterrupted one. ``--backend ray`` runs the episodes as Ray tasks (one local Ray for every
mode, or ``--address`` a cluster's), with the same results (:mod:`baselines.ray_backend`).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.cases import CASE_LABELS, TABLE1_CASES, PolicyParams, make_policy
from baselines.claims import Claim, claims_markdown, physics_claim_markdown
from baselines.evaluate import (
    Backend,
    EvalConfig,
    Interrupted,
    add_backend_options,
    backend_session,
    evaluate,
    get_backend,
    interrupt_head,
    interrupt_signals,
    signum_of,
)
from swarm_env.cli import check_out
from swarm_env.config import ConfigError, RobotConfig, SwarmConfig
from swarm_env.tuning import from_guideline, mecanum_desired_speed

MODES: dict[str, tuple[dict[str, Any], PolicyParams]] = {
    "ideal": ({"dynamics": "ideal"}, PolicyParams()),
    "physics": ({"dynamics": "physics"}, PolicyParams()),
    "mecanum": ({"robot_model": "mecanum"}, PolicyParams()),
    "mecanum_tuned": ({"robot_model": "mecanum"},
                      PolicyParams(desired_speed=mecanum_desired_speed(RobotConfig.max_speed))),
    "diff_drive": ({"robot_model": "diff_drive"}, PolicyParams()),
    "ideal_tuned": ({"dynamics": "ideal"},
                    PolicyParams(desired_speed=mecanum_desired_speed(RobotConfig.max_speed))),
}
DEFAULT_MODES: tuple[str, ...] = tuple(MODES)  # every mode: summary.md is the whole page
DEFAULT_REPEATS = 100
MAKE_BOUNDS = 20  # make reproduce's --bounds
TITLES: dict[str, str] = {
    "ideal": "Results — ideal dynamics",
    "physics": "Results — physics dynamics (holonomic robots)",
    "mecanum": "Results — mecanum robots (Table 1's tuning)",
    "mecanum_tuned": "Results — mecanum robots, controllers tuned to the wheel diamond "
                     "(U = 1.909 m/s)",
    "diff_drive": "Results — differential-drive robots (Table 1's tuning)",
    "ideal_tuned": "Results — ideal dynamics with the mecanum tuning (U = 1.909 m/s)",
}
ADAPTED = ("adapted_rpso_rho0.5", "adapted_rpso_rho1", "adapted_rpso_rho2", "adapted_rpso_dvc")


def _stat(summary: dict[str, Any], case: str, key: str, stat: str = "median") -> float:
    return float(summary["cases"][case][key][stat])


def gazebo_claims(ideal: dict[str, Any], gazebo: dict[str, Any]) -> list[Claim]:
    """The paper's Gazebo claims (Section 5.3) on a robot model's summary against the ideal one.

    G1: the adapted cases are a little worse than ideal (median final fitness lower, by at most
    25 % or 2 m); G2: original RPSO with ρ = 2 is less survivable than in the ideal mode (mean
    collided robots higher); G3: DVC is still the best case (median final fitness); G4: the
    collision medians (Figure 6) are "almost identical" (within one robot) for every case.
    """
    shared = [c for c in TABLE1_CASES if c in ideal["cases"] and c in gazebo["cases"]]
    worse, far = [], []
    for c in (c for c in ADAPTED if c in shared):
        fi, fg = _stat(ideal, c, "final_fitness"), _stat(gazebo, c, "final_fitness")
        worse.append(f"{c} {fi:.2f}→{fg:.2f} m")
        if not (fg < fi and fi - fg <= max(2.0, 0.25 * abs(fi))):
            far.append(c)
    o2 = "original_rpso_rho2"
    ki, kg = _stat(ideal, o2, "collided", "mean"), _stat(gazebo, o2, "collided", "mean")
    best = max(shared, key=lambda c: _stat(gazebo, c, "final_fitness"))
    differ = [f"{c} ({_stat(ideal, c, 'collided'):g}→{_stat(gazebo, c, 'collided'):g})"
              for c in shared
              if abs(_stat(ideal, c, "collided") - _stat(gazebo, c, "collided")) > 1]
    return [
        Claim("G1", "adapted cases a little worse than ideal (median fitness lower, by ≤ 25 % "
              "or 2 m)", "; ".join(worse) + (f"; not a little worse: {far}" if far else ""),
              not far),
        Claim("G2", "original ρ = 2 less survivable than in the ideal mode",
              f"mean collided {ki:.2f} (ideal) → {kg:.2f}; median "
              f"{_stat(ideal, o2, 'collided'):g} → {_stat(gazebo, o2, 'collided'):g}", kg > ki),
        Claim("G3", "DVC still best", f"best median final fitness: {best} "
              f"({_stat(gazebo, best, 'final_fitness'):.1f} m)", best == "adapted_rpso_dvc"),
        Claim("G4", "collision medians almost identical to ideal (within one robot)",
              f"differ: {differ or 'none'}", not differ),
    ]


def gazebo_claim_markdown(ideal: dict[str, Any], gazebo: dict[str, Any]) -> str:
    """:func:`gazebo_claims` as Markdown table rows."""
    rows = ["| # | the paper reports (Gazebo) | we measured | reproduced |", "|---|---|---|---|"]
    for claim in gazebo_claims(ideal, gazebo):
        mark = {True: "yes", False: "**no**", None: "not run"}[claim.holds]
        rows.append(f"| {claim.number} | {claim.text} | {claim.measured} | {mark} |")
    return "\n".join(rows) + "\n"


def models_table(summaries: dict[str, dict[str, Any]]) -> str:
    """Every case under every mode: median final fitness (mean) and median collided (mean)."""
    modes = list(summaries)
    head = "| case | " + " | ".join(modes) + " |"
    rows = [
        "Median final fitness in m (mean), then median collided robots of 6 (mean), "
        f"{next(iter(summaries.values()))['seeds'].__len__()} episodes per case.\n",
        head, "|---|" + "---:|" * len(modes)]
    for case in TABLE1_CASES:
        cells = []
        for m in modes:
            if case not in summaries[m]["cases"]:
                cells.append("–")
                continue
            cells.append(f"{_stat(summaries[m], case, 'final_fitness'):.1f} "
                         f"({_stat(summaries[m], case, 'final_fitness', 'mean'):.1f}) / "
                         f"{_stat(summaries[m], case, 'collided'):g} "
                         f"({_stat(summaries[m], case, 'collided', 'mean'):.2f})")
        rows.append(f"| {CASE_LABELS[case]} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def _episodes(path: Path) -> dict[tuple[str, int], tuple[float, float]]:
    """(case, seed) → (final fitness, collided) from an evaluation's ``episodes.csv``."""
    import csv

    with path.open() as f:
        return {(r["case"], int(r["seed"])): (float(r["final_fitness"]), float(r["collided"]))
                for r in csv.DictReader(f)}


def paired_table(out: Path, modes: Sequence[str], base: str = "ideal",
                 resamples: int = 2000) -> str:
    """Per case, each mode minus ``base`` on the same seeds (same starts, same policy draws):
    the mean paired difference of the final fitness and of the collided count with a 95 %
    bootstrap interval (``resamples`` resamples of the seeds). An interval that excludes 0 is
    a difference the 100 episodes resolve; one that holds 0 is not. Each cell resamples from
    its own stream (seeded by the mode's and the case's place in :data:`MODES` and
    ``TABLE1_CASES``), so a cell's interval does not depend on which other modes were run."""
    ref = _episodes(out / base / "episodes.csv")
    others = [m for m in modes if m != base and (out / m / "episodes.csv").exists()]
    rows = [f"Mode − {base}, same seeds: mean Δ final fitness in m [95 % bootstrap interval]; "
            "mean Δ collided robots [interval].\n",
            "| case | " + " | ".join(others) + " |", "|---|" + "---|" * len(others)]
    data = {m: _episodes(out / m / "episodes.csv") for m in others}
    for case in TABLE1_CASES:
        cells = []
        for m in others:
            seeds = sorted(s for c, s in ref if c == case and (c, s) in data[m])
            if not seeds:
                cells.append("–")
                continue
            d = np.array([np.subtract(data[m][case, s], ref[case, s]) for s in seeds])
            rng = np.random.default_rng(np.random.SeedSequence(
                0, spawn_key=(list(MODES).index(m), TABLE1_CASES.index(case))))
            picks = rng.integers(0, len(d), size=(resamples, len(d)))
            boot = d[picks].mean(axis=1)
            lo, hi = np.percentile(boot, [2.5, 97.5], axis=0)
            mean = d.mean(axis=0)
            cells.append(f"{mean[0]:+.2f} [{lo[0]:+.2f}, {hi[0]:+.2f}]; "
                         f"{mean[1]:+.2f} [{lo[1]:+.2f}, {hi[1]:+.2f}]")
        rows.append(f"| {CASE_LABELS[case]} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def measure_bounds(robot_model: str, case: str, seeds: Sequence[int],
                   params: PolicyParams | None = None,
                   dynamics: str = "physics") -> dict[str, Any]:
    """The speed and acceleration the robots execute under ``case`` on ``robot_model``, per
    controller step Δt, against the theory of the case's tuning (eqs. 28–30).

    Per live robot and step, from odometry: the speed |v[k]| (against U, eq. 28), the first
    step from rest |v[1]|/Δt (against A+, eq. 29) and every step's |v[k+1] − v[k]|/Δt
    (against |A−| = 2A+, eq. 30, the largest change any step can command). Returns the maxima
    and 99th percentiles, and the share of commands outside the mecanum wheel diamond
    |u_x| + |u_y| > max_speed (where the mecanum robot cannot follow its command). DVC
    retunes every step (U = α·s1/Δt ≤ the desired speed), so for it the theory columns are
    its ceiling.
    """
    import swarm_env
    from swarm_env.policy import act

    params = params or PolicyParams()
    kw = {"dynamics": "ideal"} if dynamics == "ideal" else {"robot_model": robot_model}
    env = swarm_env.parallel_env(**kw)
    speeds: list[float] = []
    first: list[float] = []
    changes: list[float] = []
    outside = total = 0
    for seed in seeds:
        policy = make_policy(case, env, params)
        obs, _ = env.reset(seed=seed)
        policy.reset(seed)
        before = env.world.velocities.copy()
        while env.agents:
            live = env.world.active.copy()
            obs, *_ = env.step(act(policy, obs, list(env.agents)))
            u = env.last_command[live]
            outside += int((np.abs(u).sum(axis=1) > env.config.robot.max_speed + 1e-9).sum())
            total += len(u)
            after = env.world.velocities.copy()
            keep = live & env.world.active
            dv = np.hypot(*(after - before)[keep].T) / env.dt
            speeds.extend(np.hypot(*after[keep].T).tolist())
            changes.extend(dv.tolist())
            if env.step_count == 1:
                first.extend(dv.tolist())
            before = after
    desired = params.desired_speed or 0.9 * env.config.robot.max_speed
    theory = from_guideline(desired, params.beta, env.dt)

    def q(values: list[float]) -> float:
        return float(np.percentile(values, 99)) if values else float("nan")

    return {"model": robot_model if dynamics != "ideal" else "ideal", "case": case,
            "episodes": len(seeds), "U_eq28": theory.U, "A_plus_eq29": theory.accel_max,
            "A_minus_eq30": theory.decel_max, "speed_max": max(speeds), "speed_p99": q(speeds),
            "first_step_max": max(first), "change_max": max(changes),
            "change_p99": q(changes), "outside_diamond": outside / max(total, 1)}


def bounds_markdown(rows: list[dict[str, Any]]) -> str:
    """:func:`measure_bounds` rows as a Markdown table."""
    out = ["| model | case | U (eq. 28) | speed max / p99 | A+ (eq. 29) | first step from rest "
           "max | A− (eq. 30) | any step max / p99 | commands outside the diamond |",
           "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['model']} | {r['case']} | {r['U_eq28']:.2f} | {r['speed_max']:.2f} / "
                   f"{r['speed_p99']:.2f} | {r['A_plus_eq29']:.2f} | {r['first_step_max']:.2f} "
                   f"| {r['A_minus_eq30']:.2f} | {r['change_max']:.2f} / "
                   f"{r['change_p99']:.2f} | {100 * r['outside_diamond']:.2f} % |")
    return "\n".join(out) + "\n"


def _max_steps(summary: dict[str, Any]) -> int:
    """The episode length a mode's ``summary.json`` ran (its env keywords over the defaults)."""
    config = summary.get("config", {})
    episode = (config.get("env") or {}).get("episode") or {}
    if "max_steps" in episode:
        return int(episode["max_steps"])
    overrides = config.get("env_overrides") or {}
    return SwarmConfig().with_overrides(**overrides).episode.max_steps


def page_header(summaries: dict[str, dict[str, Any]], bounds: int) -> str:
    """``summary.md``'s first paragraph: what its modes ran (from their summaries) and the
    command that runs it; ``make reproduce``'s own words for ``make reproduce``'s run."""
    modes = list(summaries)
    seeds = {m: list(s.get("seeds", [])) for m, s in summaries.items()}
    repeats = {len(v) for v in seeds.values()}
    firsts = {v[0] if v else 0 for v in seeds.values()}
    steps = {_max_steps(s) for s in summaries.values()}
    default_steps = SwarmConfig().episode.max_steps
    every = modes == list(DEFAULT_MODES)
    if every and repeats == {DEFAULT_REPEATS} and firsts == {0} and steps == {default_steps} \
            and bounds == MAKE_BOUNDS:
        return (f"Made by `make reproduce` (`python -m baselines.reproduce --bounds {bounds}`: "
                f"every mode, {DEFAULT_REPEATS} repeats).")
    uniform = len(repeats) == 1 and len(firsts) == 1
    command = "python -m baselines.reproduce"
    if not every:
        command += " --modes " + " ".join(modes)
    what = ["every mode" if every else "modes " + ", ".join(modes)]
    if uniform:
        (r,), (first,) = repeats, firsts
        if r != DEFAULT_REPEATS:
            command += f" --repeats {r}"
        what.append(f"{r} repeats (seeds {first} … {first + r - 1})")
    else:
        what.append("repeats " + ", ".join(
            f"{m} {len(v)} (seeds {v[0]} … {v[-1]})" if v else f"{m} 0"
            for m, v in seeds.items()))
    if len(steps) == 1:
        (n,) = steps
        if n != default_steps:
            command += f" --max-steps {n}"
            what.append(f"{n}-step episodes")
    else:
        what.append("episode lengths " + ", ".join(
            f"{m} {_max_steps(s)}" for m, s in summaries.items()))
    if bounds:
        command += f" --bounds {bounds}"
    made = f"`{command}`" if uniform and len(steps) == 1 else "`python -m baselines.reproduce`"
    return f"Made by {made}: {', '.join(what)}."


def record_dvc_episode(out: Path, seed: int = 0, every: int = 5) -> Path:
    """A GIF of one DVC episode on the default course (ideal dynamics), every ``every`` steps."""
    import swarm_env
    from swarm_env.policy import act
    from swarm_env.render import save_gif

    env = swarm_env.parallel_env(dynamics="ideal", render_mode="rgb_array", show_sectors=True)
    policy = make_policy("adapted_rpso_dvc", env, PolicyParams())
    obs, _ = env.reset(seed=seed)
    policy.reset(seed=seed)
    frames = [env.render()]
    while env.agents:
        obs, *_ = env.step(act(policy, obs, list(env.agents)))
        if env.step_count % every == 0 or not env.agents:
            frames.append(env.render())
    env.close()
    from PIL import Image

    Image.fromarray(frames[0]).save(out / "course.png")
    return save_gif(frames, out / "dvc_episode.gif", fps=12)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m baselines.reproduce",
                                # the prose before the modes' table (argparse would run
                                # the table together)
                                description=" ".join(__doc__.split("=====")[0].split()),
                                epilog="modes: " + ", ".join(MODES))
    p.add_argument("--out", type=Path, default=Path("results"))
    p.add_argument("--repeats", type=int, default=100)
    p.add_argument("--workers", type=int, default=0)
    add_backend_options(p)
    p.add_argument("--modes", nargs="+", default=list(DEFAULT_MODES), choices=list(MODES))
    p.add_argument("--bounds", type=int, default=0, metavar="EPISODES",
                   help="also measure the executed speed/acceleration against eqs. 25–30 over "
                        "this many episodes per model (writes <out>/bounds.md)")
    p.add_argument("--max-steps", type=int, default=None, help="default: the env's (750)")
    p.add_argument("--report-only", action="store_true",
                   help="rebuild summary.md from the existing <out>/<mode>/summary.json")
    p.add_argument("--resume", action="store_true",
                   help="finish an interrupted reproduction (keep what each mode finished)")
    args = p.parse_args(argv)
    try:
        backend = get_backend(args.backend, args.address)
        if args.bounds < 0:
            raise ConfigError(f"--bounds must be >= 0 episodes, got {args.bounds}")
        check_out(args.out)
        configs = {mode: _mode_config(args, mode) for mode in args.modes}  # checked up front
        missing = [str(args.out / mode / "summary.json") for mode in args.modes
                   if args.report_only and not (args.out / mode / "summary.json").exists()]
        if missing:
            raise ConfigError(f"--report-only needs a finished run in --out {args.out}: "
                              f"missing {', '.join(missing)}")
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    try:
        with interrupt_signals():
            if args.report_only:
                return _reproduce(args, backend, configs)
            with backend_session(args.backend, args.workers, args.address):
                return _reproduce(args, backend, configs)
    except Interrupted as err:
        print(err, file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt as err:  # between evaluations: nothing of a mode was lost
        print(f"{interrupt_head(signum_of(err))}; finish with --resume", file=sys.stderr)
        return 128 + signum_of(err)
    except ConfigError as err:  # an unfit journal (ResumeError), a cluster Ray could not join
        print(f"error: {err}", file=sys.stderr)
        return 2


def _mode_config(args: argparse.Namespace, mode: str) -> EvalConfig:
    """The evaluation of one mode (its env and controller parameters, the command's options)."""
    env, params = MODES[mode]
    env = dict(env)
    if args.max_steps is not None:
        env["max_steps"] = args.max_steps
    return EvalConfig(cases=TABLE1_CASES, repeats=args.repeats, workers=args.workers, env=env,
                      policy=params)


def _reproduce(args: argparse.Namespace, backend: Backend,
               configs: dict[str, EvalConfig]) -> int:
    """Run (or, with ``--report-only``, re-read) every mode of ``configs`` and write the
    pages."""
    args.out.mkdir(parents=True, exist_ok=True)
    pages = ["# Paper reproduction: Table 1's seven cases\n", ""]  # the header once run
    summaries = {}
    for mode, cfg in configs.items():
        if args.report_only:
            summary = json.loads((args.out / mode / "summary.json").read_text())
        else:
            print(f"== {mode}: {len(cfg.cases)} cases × {cfg.repeats} repeats", file=sys.stderr)
            summary = evaluate(cfg, args.out / mode, resume=args.resume, backend=backend)
        summaries[mode] = summary
        pages.append(claims_markdown(summary, TITLES.get(mode)))
        pages.append(f"![Figure 5, {mode}]({mode}/fitness.png)\n\n"
                     f"![Figure 6, {mode}]({mode}/collisions.png)\n")
        print(f"{mode}: wall time {summary['wall_time_s']:.1f} s", file=sys.stderr)
    pages[1] = (page_header(summaries, args.bounds) + " Cases are named by ρ = c3/(c1 + c2): "
                "Table 1's printed labels are swapped (SPEC section 4).\n")
    if {"ideal", "physics"} <= set(summaries):
        pages.append("## Ideal vs physics dynamics\n")
        pages.append(physics_claim_markdown(summaries["ideal"], summaries["physics"]))
    for mode in ("physics", "mecanum", "mecanum_tuned", "diff_drive"):
        if "ideal" in summaries and mode in summaries:
            pages.append(f"## The paper's Gazebo claims on the {mode} mode\n")
            pages.append(gazebo_claim_markdown(summaries["ideal"], summaries[mode]))
    if len(summaries) > 1:
        pages.append("## Every case under every mode\n")
        pages.append(models_table(summaries))
        if "ideal" in summaries and (args.out / "ideal" / "episodes.csv").exists():
            pages.append(paired_table(args.out, list(summaries)))
    if args.bounds:
        seeds = list(range(args.bounds))
        rows = []
        for case in ("original_rpso_rho2", "adapted_rpso_rho1", "adapted_rpso_dvc"):
            rows.append(measure_bounds("ideal", case, seeds, dynamics="ideal"))
            for model in ("holonomic", "mecanum", "diff_drive"):
                rows.append(measure_bounds(model, case, seeds))
            rows.append(measure_bounds("mecanum", case, seeds, MODES["mecanum_tuned"][1]))
            rows[-1]["model"] = "mecanum (tuned, U = 1.909)"
        text = bounds_markdown(rows)
        (args.out / "bounds.md").write_text(text)
        (args.out / "bounds.json").write_text(json.dumps(rows, indent=1))
        pages.append("## Executed speed and acceleration against eqs. 25–30\n")
        pages.append(text)
    gif = args.out / "dvc_episode.gif"
    if not (args.report_only and gif.exists() and gif.stat().st_size > 0
            and (args.out / "course.png").exists()):  # (an empty GIF: an older interrupted run)
        gif = record_dvc_episode(args.out)
    pages.append(f"One DVC episode (ideal dynamics, seed 0): ![DVC episode]({gif.name})\n")
    (args.out / "summary.md").write_text("\n".join(pages))
    print((args.out / "summary.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
