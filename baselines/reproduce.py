"""The paper reproduction: ``make reproduce`` runs this.

The seven cases of Table 1 over 100 repeats in both dynamics modes (the paper's MATLAB runs are
``ideal``, its Gazebo runs ``physics``), with Figures 5 and 6 and the claims table per mode
under ``--out`` (default ``results/``), a combined ``results/summary.md``, a picture of the
course and a GIF of one DVC episode.

Each mode's evaluation journals its episodes as they finish (``<out>/<mode>/episodes.jsonl``,
see :mod:`baselines.evaluate`): Ctrl-C or SIGTERM stops it with one line saying what was kept
(exit 130/143), and ``--resume`` (``make reproduce REPRODUCE_ARGS=--resume``) finishes an
interrupted run — a mode already complete is kept as it is — with the same results as an
uninterrupted one.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from baselines.cases import TABLE1_CASES, PolicyParams, make_policy
from baselines.claims import claims_markdown, physics_claim_markdown
from baselines.evaluate import (
    EvalConfig,
    Interrupted,
    ResumeError,
    evaluate,
    interrupt_signals,
)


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
    p = argparse.ArgumentParser(prog="python -m baselines.reproduce", description=__doc__)
    p.add_argument("--out", type=Path, default=Path("results"))
    p.add_argument("--repeats", type=int, default=100)
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--modes", nargs="+", default=["ideal", "physics"],
                   choices=["ideal", "physics"])
    p.add_argument("--max-steps", type=int, default=None, help="default: the env's (750)")
    p.add_argument("--report-only", action="store_true",
                   help="rebuild summary.md from the existing <out>/<mode>/summary.json")
    p.add_argument("--resume", action="store_true",
                   help="finish an interrupted reproduction (keep what each mode finished)")
    args = p.parse_args(argv)
    try:
        with interrupt_signals():
            return _reproduce(args)
    except Interrupted as err:
        print(err, file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:  # between evaluations: nothing of a mode was lost
        print("interrupted; finish with --resume", file=sys.stderr)
        return 130
    except ResumeError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


def _reproduce(args: argparse.Namespace) -> int:
    args.out.mkdir(parents=True, exist_ok=True)
    pages = ["# Paper reproduction: Table 1's seven cases\n",
             "Made by `make reproduce` (`python -m baselines.reproduce`). Cases are named by "
             "ρ = c3/(c1 + c2): Table 1's printed labels are swapped (SPEC section 4).\n"]
    summaries = {}
    for mode in args.modes:
        env = {"dynamics": mode}
        if args.max_steps is not None:
            env["max_steps"] = args.max_steps
        cfg = EvalConfig(cases=TABLE1_CASES, repeats=args.repeats, workers=args.workers,
                         env=env)
        if args.report_only:
            summary = json.loads((args.out / mode / "summary.json").read_text())
        else:
            print(f"== {mode}: {len(cfg.cases)} cases × {cfg.repeats} repeats", file=sys.stderr)
            summary = evaluate(cfg, args.out / mode, resume=args.resume)
        summaries[mode] = summary
        pages.append(claims_markdown(summary))
        pages.append(f"![Figure 5, {mode}]({mode}/fitness.png)\n\n"
                     f"![Figure 6, {mode}]({mode}/collisions.png)\n")
        print(f"{mode}: wall time {summary['wall_time_s']:.1f} s", file=sys.stderr)
    if {"ideal", "physics"} <= set(summaries):
        pages.append("## Ideal vs physics dynamics\n")
        pages.append(physics_claim_markdown(summaries["ideal"], summaries["physics"]))
    gif = args.out / "dvc_episode.gif"
    if not (args.report_only and gif.exists() and (args.out / "course.png").exists()):
        gif = record_dvc_episode(args.out)
    pages.append(f"One DVC episode (ideal dynamics, seed 0): ![DVC episode]({gif.name})\n")
    (args.out / "summary.md").write_text("\n".join(pages))
    print((args.out / "summary.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
