"""One command for every scenario study of the paper's open questions (SPEC section 10).

``python -m baselines.suite`` (``make suite``) runs every registered study at
:data:`DEFAULT_REPEATS` repeats per cell into ``results/suite/``:

==========================  ======================================================================
path                        contents
==========================  ======================================================================
``summary.md``              every study's headline numbers, wall time and files; the speed note
``STUDY/``                  one folder per study: its figure(s), ``table.md``, ``episodes.csv``
                            (the raw rows) and ``raw/`` (its cells); ``moving_source``,
                            ``comms`` and ``goal`` write ``results.md`` and ``summary.csv``
``STUDY/done.json``         the study's record (repeats, wall time, headline): present = finished
``speed.json``, ``speed.md`` env step rates per scenario and option (:func:`measure_speed`)
==========================  ======================================================================

**Resumable**: a finished study (its ``done.json`` of the same repeats and mode) is skipped;
inside a study every finished cell (``STUDY/raw/KEY.csv``) is kept, so an interrupted suite
re-runs only what had not finished, and its results are those of an uninterrupted run. A kept
cell of other settings (another ``--repeats``, or ``--quick`` against a full run) is refused
before it is used, one line naming the cell and the setting, exit 2
(:func:`baselines.study_common.check_kept_cells`): use another ``--out`` or delete it. A
progress bar counts the studies, and each study its episodes. Options: ``--repeats``,
``--workers`` (0: every core), ``--only NAME …``, ``--quick`` (a smoke run: short episodes and
fewer cells, for tests), ``--refresh`` (re-make finished studies' tables and figures from
their kept cells, nothing reruns), ``--out``. A bad option (``--repeats`` < 1, ``--workers`` <
0, an ``--out`` that is a file) is one line ``error: …`` and exit 2, before anything runs.
``summary.md`` states each study's own repeats (from its ``done.json``) when they differ.

**The registry** (:data:`STUDIES`): name → a function ``run(out_dir, repeats, workers, *,
progress=True, quick=False) -> {"headline": [markdown lines], "files": [names]}`` that writes
its outputs into ``out_dir`` (it may ignore ``quick``/``progress``; a function without those
keywords is called without them). Adding a study is one line here.

=================  =====================================  ==========================================
study              module                                 question (SPEC section 10)
=================  =====================================  ==========================================
``scale``          :mod:`baselines.study_scale`           1: N = 6 … 300, unretuned
``noise``          :mod:`baselines.study_noise`           3: imperfect sensing; σ against α
``courses``        :mod:`baselines.study_courses`         5: random forest; gap widths
``dt``             :mod:`baselines.study_dt`              7: Δt invariance over 750 s
``moving_source``  :mod:`baselines.study_moving_source`   2: moving source; static vs decaying costs
``comms``          :mod:`baselines.study_comms`           4: limited communication range r_c
``goal``           ``study_moving_source.run_goal``       6: goal reaching (y_g pinned)
=================  =====================================  ==========================================

The last three run as a whole (no per-cell resume inside them): an interrupted suite reruns
such a study from its start.
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from baselines import (
    study_comms,
    study_courses,
    study_dt,
    study_moving_source,
    study_noise,
    study_scale,
)
from baselines.evaluate import ResumeError
from baselines.study_common import interruptible, write_json
from swarm_env.cli import check_out
from swarm_env.config import ConfigError

DEFAULT_REPEATS = 20
DEFAULT_OUT = Path("results/suite")

Study = Callable[..., dict[str, Any]]
STUDIES: dict[str, Study] = {
    "scale": study_scale.run,
    "noise": study_noise.run,
    "courses": study_courses.run,
    "dt": study_dt.run,
    "moving_source": study_moving_source.run,
    "comms": study_comms.run,
    "goal": study_moving_source.run_goal,
}


def _call(study: Study, out: Path, repeats: int, workers: int, progress: bool,
          quick: bool) -> dict[str, Any]:
    params = inspect.signature(study).parameters
    kwargs: dict[str, Any] = {}
    if "progress" in params:
        kwargs["progress"] = progress
    if "quick" in params:
        kwargs["quick"] = quick
    return study(out, repeats, workers, **kwargs)


PARTIAL_FILE = "partial_wall.json"  # wall time of a study's interrupted sessions so far


def run_study(name: str, out: Path, repeats: int, workers: int, *, progress: bool = True,
              quick: bool = False, refresh: bool = False) -> dict[str, Any]:
    """Run one registered study into ``out/name`` unless finished; its ``done.json`` record.

    ``refresh`` re-makes a finished study's tables and figures from its kept cells (nothing
    reruns), keeping its recorded wall time (plus this session's, which is small). A session
    that is interrupted keeps its wall time in ``out/name/partial_wall.json``, added to the
    record when the study ends: ``wall_time_s`` covers every session.
    """
    folder = out / name
    done = folder / "done.json"
    earlier = 0.0
    if done.exists():
        record = json.loads(done.read_text())
        if record.get("repeats") == repeats and record.get("quick") == quick:
            if not refresh:
                record["skipped"] = True
                return record
            earlier = float(record.get("wall_time_s", 0.0))
            workers = int(record.get("workers", workers))
    folder.mkdir(parents=True, exist_ok=True)
    partial = folder / PARTIAL_FILE  # the sessions interrupted before the study was done
    if partial.exists():
        earlier += float(json.loads(partial.read_text())["wall_time_s"])
    start = time.perf_counter()
    try:
        result = _call(STUDIES[name], folder, repeats, workers, progress, quick)
    except BaseException:  # an interrupt (or a failure): its time counts when the study ends
        write_json(partial, {"wall_time_s": round(earlier + time.perf_counter() - start, 1)})
        raise
    cpu = _episode_cpu(folder)
    record = {"study": name, "repeats": repeats, "quick": quick, "workers": workers,
              "wall_time_s": round(earlier + time.perf_counter() - start, 1),
              "episode_cpu_s": cpu,
              "headline": list(result.get("headline", [])),
              "files": list(result.get("files", []))}
    done.write_text(json.dumps(record, indent=1))
    partial.unlink(missing_ok=True)
    return record


def _episode_cpu(folder: Path) -> float | None:
    """The summed per-episode CPU time of a study's rows (None if its rows lack it)."""
    import csv

    path = folder / "episodes.csv"
    if not path.exists():
        return None
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows or not all(r.get("cpu_s") for r in rows):
        return None
    return round(sum(float(r["cpu_s"]) for r in rows), 1)


def measure_speed(steps: int = 150, quick: bool = False) -> dict[str, float]:
    """Env steps per second (``env.step`` only, a constant slow +x command, the best of three
    interleaved rounds) per scenario and with every noise option on, at N = 6 and N = 300;
    the same seed and start for each."""
    import numpy as np

    import swarm_env

    configs: dict[str, dict[str, Any]] = {
        "obstacle_course": {}, "forest": {"scenario": "forest"},
        "gap_course": {"scenario": "gap_course"},
        "all noise on": {"range_noise": 0.1, "sector_dropout": 0.1, "position_noise": 0.1,
                         "cost_noise": 0.1},
    }
    sizes = (6,) if quick else (6, 300)
    steps = 10 if quick else steps
    command = np.array([0.01, 0.0])  # the swarm stays in the start square: one state for all
    envs = {f"N={n} {label}": swarm_env.parallel_env(n_robots=n, max_steps=steps + 5, **kw)
            for n in sizes for label, kw in configs.items()}
    out = {key: 0.0 for key in envs}
    for _ in range(1 if quick else 3):  # best of three rounds, interleaved (a shared machine)
        for key, env in envs.items():
            env.reset(seed=0)
            for _ in range(3):  # warm up (compiled kernels, caches)
                env.step({a: command for a in env.agents})
            env.reset(seed=0)
            t0 = time.perf_counter()
            k = 0
            while env.agents and k < steps:
                env.step({a: command for a in env.agents})
                k += 1
            out[key] = max(out[key], k / (time.perf_counter() - t0))
    return out


def speed_markdown(rates: dict[str, float]) -> str:
    """The speed note: steps/s and the ratio to the default scenario at the same N."""
    lines = ["| configuration | env steps/s | step cost / default's |", "|---|---|---|"]
    for key, rate in rates.items():
        base = rates[key.split(" ")[0] + " obstacle_course"]
        lines.append(f"| {key} | {rate:.0f} | {base / rate:.2f} |")
    return "\n".join(lines) + "\n"


def write_summary(out: Path, records: Sequence[dict[str, Any]], rates: dict[str, float],
                  total_s: float) -> Path:
    """``summary.md``: headlines, wall times, files, and the speed note. The repeats are each
    study's own (its record's): one count when they agree, else per study."""
    counts = {r["repeats"] for r in records}
    mixed = len(counts) > 1
    if mixed:
        repeats_text = ("repeats per cell by study: " + ", ".join(
            f"{r['study']} {r['repeats']}" for r in records) + " (seeds 0 … repeats − 1, env "
            "and policy)")
    else:
        repeats = counts.pop() if counts else DEFAULT_REPEATS
        repeats_text = (f"{repeats} repeats per cell (seeds 0 … {repeats - 1}, env and "
                        "policy)")
    lines = ["# Scenario suite: the paper's open questions", "",
             f"`python -m baselines.suite` — {repeats_text}. Suite wall time (sum of the "
             f"studies' own times, resumed sessions included): {total_s:.0f} s "
             f"({total_s / 60:.1f} min).", ""]
    cpu = [r.get("episode_cpu_s") for r in records]
    if records and all(c is not None for c in cpu):
        lines += [f"Episodes' CPU time: {sum(cpu):.0f} s, i.e. {sum(cpu) / 2 / 60:.1f} min of "
                  "wall time on 2 dedicated cores (the wall times below are of a shared "
                  "machine).", ""]
    for r in records:
        extra = (f", episodes' CPU {r['episode_cpu_s']:.0f} s"
                 if r.get("episode_cpu_s") is not None else "")
        own = f"{r['repeats']} repeats, " if mixed else ""
        lines += [f"## {r['study']} ({own}{r['wall_time_s']:.0f} s wall, workers "
                  f"{r['workers']}{extra})", ""]
        lines += [f"- {h}" for h in r["headline"]]
        lines += ["", "Files: " + ", ".join(f"[{f}]({r['study']}/{f})" for f in r["files"]),
                  ""]
    lines += ["## Speed (env.step only)", "", speed_markdown(rates)]
    path = out / "summary.md"
    path.write_text("\n".join(lines))
    return path


def run_suite(out: Path = DEFAULT_OUT, repeats: int = DEFAULT_REPEATS, workers: int = 0,
              only: Sequence[str] | None = None, *, progress: bool = True,
              quick: bool = False, refresh: bool = False) -> list[dict[str, Any]]:
    """Run (or resume) the selected studies and write the summary; their records."""
    names = list(only) if only else list(STUDIES)
    unknown = [n for n in names if n not in STUDIES]
    if unknown:
        raise ValueError(f"unknown studies {unknown}; registered: {', '.join(STUDIES)}")
    if workers < 0:
        raise ValueError(f"workers must be >= 0 (0: every core), got {workers}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    bar = None
    if progress:
        try:
            from tqdm import tqdm

            bar = tqdm(total=len(names), desc="studies", unit="study", file=sys.stderr)
        except ImportError:
            bar = None
    records = []
    for name in names:
        if bar is not None:
            bar.set_postfix_str(name)
        records.append(run_study(name, out, repeats, workers, progress=progress, quick=quick,
                                 refresh=refresh))
        if bar is not None:
            bar.update()
    if bar is not None:
        bar.close()
    speed = out / "speed.json"
    stored = json.loads(speed.read_text()) if speed.exists() else {}
    if stored.get("quick") == quick and "rates" in stored:
        rates = stored["rates"]
    else:
        rates = measure_speed(quick=quick)
        speed.write_text(json.dumps({"quick": quick, "rates": rates}, indent=1))
    (out / "speed.md").write_text(speed_markdown(rates))
    every = [json.loads((out / n / "done.json").read_text()) for n in STUDIES
             if (out / n / "done.json").exists()]
    write_summary(out, every, rates, sum(r["wall_time_s"] for r in every))
    return records


def study_main(name: str) -> int:
    """``python -m baselines.study_NAME [OPTIONS]`` for a study with no command of its own:
    the suite's command with ``--only NAME`` (its folder, repeats and resume)."""
    return main(["--only", name, *sys.argv[1:]])


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (module docstring)."""
    p = argparse.ArgumentParser(prog="python -m baselines.suite",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder")
    p.add_argument("--repeats", type=int, default=DEFAULT_REPEATS,
                   help="repeats per cell and case (seeds 0 … repeats − 1)")
    p.add_argument("--workers", type=int, default=0, help="processes (0: every core)")
    p.add_argument("--only", nargs="+", choices=list(STUDIES), default=None,
                   help="run only these studies")
    p.add_argument("--quick", action="store_true",
                   help="a smoke run: short episodes, fewer cells (tests)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--refresh", action="store_true",
                   help="re-make finished studies' tables and figures from their kept cells")
    args = p.parse_args(argv)
    try:
        if args.repeats < 1:
            raise ConfigError(f"--repeats must be >= 1, got {args.repeats}")
        if args.workers < 0:
            raise ConfigError(f"--workers must be >= 0 (0: every core), got {args.workers}")
        check_out(args.out)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    start = time.perf_counter()

    def suite() -> int:
        try:
            records = run_suite(args.out, args.repeats, args.workers, args.only,
                                progress=not args.quiet, quick=args.quick,
                                refresh=args.refresh)
        except ResumeError as err:  # a kept cell of other settings: nothing of it was used
            print(f"error: {err}", file=sys.stderr)
            return 2
        for r in records:
            state = "kept" if r.get("skipped") else f"{r['wall_time_s']:.0f} s"
            print(f"{r['study']}: {state}")
        print(f"suite: {time.perf_counter() - start:.0f} s this session; "
              f"{args.out / 'summary.md'}")
        return 0

    return interruptible(suite, f"the finished studies and cells are kept in {args.out}; run "
                                "the same command again to finish")


if __name__ == "__main__":
    raise SystemExit(main())
