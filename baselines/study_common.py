"""What the scenario studies share: cells of episodes, kept on disk, and the per-episode record.

A study is a list of :class:`Cell` s — one env configuration (flat keywords), the cases to run
on it, the controllers' :class:`~baselines.cases.PolicyParams` and a few label columns — each
run over the same seeds (repeat i: seed i for the env and the policy, as
``baselines.evaluate``). :func:`run_cells` runs every cell not yet on disk, in parallel over
processes, and writes each cell to ``OUT/raw/KEY.csv`` when its last episode finishes (a
temporary file renamed into place, so a cell on disk is complete): an interrupted study
re-runs only the unfinished cells, and the rows of a resumed study are the rows of a fresh one.

A kept cell is reused only if it is the cell that would run now: beside each CSV,
``OUT/raw/KEY.json`` records what decides its rows (:func:`cell_settings`: the repeats, the
cases, the env keywords with the resolved ``max_steps``, the labels, the controller parameters,
the curve interval), and a cell kept with other settings (another ``--repeats``, a ``--quick``
cell of 40 steps under a full run's key) is refused before anything runs, a
:class:`~baselines.evaluate.ResumeError` naming the cell and each differing setting. Cells
written before that record existed (the committed ``results/suite``) are checked by their rows:
the same cases and seeds 0 … repeats − 1, the same labels, every episode run to ``max_steps``
or ended earlier with every robot disabled (an episode runs to ``max_steps`` otherwise), and
curves of the length ``max_steps`` gives; env settings the rows do not show cannot be checked
there.

One row per (cell, case, seed), from :func:`episode_record`:

=====================  =====================================================================
column                 meaning
=====================  =====================================================================
labels                 the cell's label columns (N, σ, α, Δt …) and ``case``, ``seed``
final_fitness          eq. 42 at the end (m)
collided_fraction      robots disabled at the end / N (and ``collided``, the count)
passed_fraction        robots whose centre ended past the course's last layer line by more
                       than a robot radius (the gap course: through the wall)
lost_at_line_fraction  robots disabled with their centre within a robot radius + the largest
                       obstacle radius + 0.5 m of that line in x (the gap course: lost at the
                       wall, not in the crowd at the source)
lost_to_robot_fraction robots disabled whose nearest body at the end is another robot (a
                       robot–robot contact, or one that ran into a disabled robot), not an
                       obstacle or a wall: the likely kind of each loss
speed_max, speed_p99   the largest and the 99th-percentile speed |x[k+1] − x[k]|/Δt of an
                       operational robot over the episode (m/s), measured from the positions
accel_max, accel_p99   the same for |v[k+1] − v[k]|/Δt (m/s²), v from rest at the start
curve                  with ``curve_every_s``: the fitness every that many simulated seconds
cpu_s                  the CPU time of the episode in its process (a load-independent cost:
                       the machine is shared, wall times are not)
=====================  =====================================================================
"""

from __future__ import annotations

import csv
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from baselines.cases import PolicyParams, make_policy, unread_params
from baselines.evaluate import ResumeError, config_differences, differences_text
from baselines.pool import results_of, worker_pool
from swarm_env.config import SwarmConfig
from swarm_env.policy import act

__all__ = ["Cell", "cell_settings", "check_kept_cells", "episode_record", "median_iqr",
           "read_rows", "run_cells", "write_rows"]

LINE_MARGIN = 0.5  # m: a robot disabled this close to the last layer line was lost at it



@dataclass(frozen=True)
class Cell:
    """One env configuration of a study, its cases and its label columns."""

    key: str
    env: dict[str, Any]
    cases: tuple[str, ...]
    labels: dict[str, Any] = field(default_factory=dict)
    policy: PolicyParams = field(default_factory=PolicyParams)
    curve_every_s: float | None = None

    def __post_init__(self) -> None:
        """A parameter none of the cell's cases reads would make cells that differ only in
        their labels (as :meth:`baselines.evaluate.EvalConfig.check_params_read` refuses)."""
        unread = unread_params(self.policy, self.cases)
        if unread:
            raise ValueError(f"cell {self.key}: PolicyParams.{unread[0]}="
                             f"{getattr(self.policy, unread[0])!r} changes no command of its "
                             f"cases {list(self.cases)}")


def episode_record(env: Any, policy: Any, seed: int,
                   curve_every_s: float | None = None) -> dict[str, Any]:
    """Run one episode (env and policy reset with ``seed``, as :func:`swarm_env.policy.rollout`)
    and measure it (the module docstring's columns)."""
    obs, _ = env.reset(seed=seed)
    policy.reset(seed=seed)
    dt = env.dt
    radius = env.config.robot.radius
    every = None if curve_every_s is None else max(1, round(curve_every_s / dt))
    curve = [env.swarm_metrics().fitness]
    prev = env.world.positions.copy()
    v_prev = np.zeros_like(prev)
    speeds: list[np.ndarray] = []
    accels: list[np.ndarray] = []
    steps = 0
    while env.agents:
        obs, *_ = env.step(act(policy, obs, list(env.agents)))
        steps += 1
        pos = env.world.positions
        v = (pos - prev) / dt
        moving = env.world.active  # a robot disabled this step stopped at contact: left out
        a = (v - v_prev)[moving] / dt
        speeds.append(np.hypot(v[moving, 0], v[moving, 1]))
        accels.append(np.hypot(a[:, 0], a[:, 1]))
        prev, v_prev = pos.copy(), v
        if every is not None and steps % every == 0:
            curve.append(env.swarm_metrics().fitness)
    m = env.swarm_metrics()
    if every is not None:  # every robot disabled early: the swarm stands still (as rollout)
        curve.extend([curve[-1]] * (env.max_steps // every + 1 - len(curve)))
    speed = np.concatenate(speeds) if speeds else np.zeros(0)
    accel = np.concatenate(accels) if accels else np.zeros(0)
    speed = speed if speed.size else np.zeros(1)  # every robot disabled at once
    accel = accel if accel.size else np.zeros(1)
    x = env.world.positions[:, 0]
    last = env.course.layer_x[-1]
    passed = x > last + radius
    reach = radius + float(env.course.obstacles[:, 2].max(initial=0.0)) + LINE_MARGIN
    lost_at_line = ~env.world.active & (np.abs(x - last) <= reach)
    lost_to_robot = _lost_to_robot(env)
    row: dict[str, Any] = {
        "final_fitness": m.fitness, "collided": m.n_collided,
        "collided_fraction": m.collided_fraction, "passed_fraction": float(passed.mean()),
        "lost_at_line_fraction": float(lost_at_line.mean()),
        "lost_to_robot_fraction": float(lost_to_robot.mean()),
        "layers_passed": m.layers_passed, "steps": steps,
        "speed_max": float(speed.max()), "speed_p99": float(np.percentile(speed, 99)),
        "accel_max": float(accel.max()), "accel_p99": float(np.percentile(accel, 99)),
    }
    if every is not None:
        row["curve"] = " ".join(f"{f:.4f}" for f in curve)
    return row


def _lost_to_robot(env: Any) -> np.ndarray:
    """(N,) disabled robots whose nearest body at the end is another robot (a robot–robot
    contact, or a robot that ran into a disabled one) rather than an obstacle or a wall."""
    from swarm_env.sensors import SectorScanner

    disabled = ~env.world.active
    out = np.zeros(env.n_robots, dtype=bool)
    if not disabled.any():
        return out
    c = env.course
    free = SectorScanner(c.obstacles, c.walls, env.config.robot.radius, 1.0, 1).free_distances(
        env.world.positions)
    out[disabled] = np.argmin(free[disabled], axis=1) < env.n_robots
    return out


_CACHE: dict[tuple[str, str], tuple[Any, Any]] = {}


def _run_task(task: tuple[Cell, str, int]) -> tuple[str, str, int, dict[str, Any]]:
    import swarm_env

    cell, case, seed = task
    key = (cell.key, case)
    if key not in _CACHE:
        if len(_CACHE) > 16:
            _CACHE.clear()
        env = swarm_env.parallel_env(**cell.env)
        _CACHE[key] = (env, make_policy(case, env, cell.policy))
    env, policy = _CACHE[key]
    start = time.process_time()
    record = episode_record(env, policy, seed, cell.curve_every_s)
    record["cpu_s"] = round(time.process_time() - start, 4)  # this process's CPU time only
    return cell.key, case, seed, record


# what interruptible says of a study that writes its files only at its end
NOTHING_WRITTEN = "this study writes its files at the end, so none were written; run the same " \
    "command again"


def interruptible(run: Callable[[], int], kept: str) -> int:
    """``run()`` (a study's command line) under :func:`baselines.evaluate.interrupt_signals`:
    SIGINT or SIGTERM stops the workers and prints one line, ``interrupted: {kept}``, and the
    exit code is 130 or 143 instead of a traceback (and orphaned workers' broken pipes)."""
    from baselines.evaluate import interrupt_head, interrupt_signals, signum_of

    try:
        with interrupt_signals():
            return run()
    except KeyboardInterrupt as err:
        print(f"{interrupt_head(signum_of(err))}: {kept}", file=sys.stderr)
        return 128 + signum_of(err)


def _pool_init() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def write_rows(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """Write rows as CSV through a temporary file renamed into place (all or nothing)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    columns: list[str] = []
    for row in rows:
        columns.extend(k for k in row if k not in columns)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns)
        w.writeheader()
        for row in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    tmp.replace(path)


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` as JSON through a temporary file renamed into place (all or nothing):
    an interrupt never leaves a half-written record."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)


def _value(text: str) -> Any:
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def read_rows(path: Path) -> list[dict[str, Any]]:
    """Rows written by :func:`write_rows` (numbers parsed back exactly)."""
    with path.open(newline="") as fh:
        return [{k: (v if k == "curve" else _value(v)) for k, v in row.items()}
                for row in csv.DictReader(fh)]


def cell_settings(cell: Cell, repeats: int) -> dict[str, Any]:
    """What decides a cell's rows, as JSON gives it back (``raw/KEY.json``): a kept cell must
    match it. The env keywords carry the resolved ``max_steps`` (a quick cell's 40 steps and a
    full cell's 750 differ even where the keywords leave it out)."""
    max_steps = SwarmConfig().with_overrides(**cell.env).episode.max_steps
    return json.loads(json.dumps({
        "repeats": repeats, "cases": list(cell.cases),
        "env": {"max_steps": max_steps, **cell.env}, "labels": cell.labels,
        "policy": asdict(cell.policy), "curve_every_s": cell.curve_every_s}))


def _as_written(value: Any) -> Any:
    """A label as :func:`read_rows` gives it back after :func:`write_rows`."""
    return _value(repr(value) if isinstance(value, float) else str(value))


def _row_differences(rows: Sequence[dict[str, Any]], cell: Cell, repeats: int,
                     max_steps: int) -> list[tuple[str, Any, Any]]:
    """(setting, there, now) of a kept cell without its settings record, from its rows
    (module docstring: cases and seeds, labels, step counts, curve lengths)."""
    diffs: list[tuple[str, Any, Any]] = []
    seeds: dict[str, list[int]] = {}
    for row in rows:
        seeds.setdefault(str(row.get("case")), []).append(row.get("seed"))
    if list(seeds) != list(cell.cases):
        diffs.append(("cases", list(seeds), list(cell.cases)))
    counts = {len(s) for s in seeds.values()}
    if any(s != list(range(len(s))) for s in seeds.values()) or len(counts) > 1:
        diffs.append(("seeds", "not 0 … k − 1 alike for every case",
                      f"0 … {repeats - 1} for every case"))
    elif counts and counts != {repeats}:
        diffs.append(("repeats", counts.pop(), repeats))
    for name, value in cell.labels.items():
        there = sorted({str(row.get(name, "<absent>")) for row in rows})
        if there != [str(_as_written(value))]:
            diffs.append((f"labels.{name}", ", ".join(there), value))
    steps = [row.get("steps") for row in rows]
    if any(not isinstance(k, int) for k in steps):
        diffs.append(("steps", "missing or not integers", "every row's step count"))
    elif any(k > max_steps for k in steps):
        diffs.append(("env.max_steps", f"episodes of up to {max(steps)} steps", max_steps))
    else:  # an episode ends before max_steps only when every robot is disabled
        early = [row["steps"] for row in rows
                 if row["steps"] < max_steps and row.get("collided_fraction") != 1.0]
        if early:
            diffs.append(("env.max_steps", f"episodes ending at {max(early)} steps with robots "
                          "still operational", max_steps))
    if cell.curve_every_s is not None:
        dt = SwarmConfig().with_overrides(**cell.env).episode.dt
        points = max_steps // max(1, round(cell.curve_every_s / dt)) + 1
        lengths = sorted({len(str(row.get("curve", "")).split()) for row in rows})
        if lengths != [points]:
            diffs.append(("curve points", ", ".join(map(str, lengths)), points))
    return diffs


def check_kept_cells(out: Path, cells: Sequence[Cell], repeats: int) -> None:
    """Every cell kept in ``out/raw`` is the one that would run now (its settings record, else
    its rows: module docstring); ResumeError naming the cell and each differing setting."""
    raw = Path(out) / "raw"
    for cell in cells:
        path = raw / f"{cell.key}.csv"
        if not path.exists():
            continue
        want = cell_settings(cell, repeats)
        record = path.with_suffix(".json")
        if record.is_file():
            diffs = config_differences(json.loads(record.read_text()), want)
        else:
            diffs = _row_differences(read_rows(path), cell, repeats, want["env"]["max_steps"])
        if diffs:
            raise ResumeError(f"cannot resume: cell {cell.key} ({path}) was run with other "
                              f"settings ({differences_text(diffs)}); run with the same "
                              "options, or delete it to run the cell again")


def run_cells(out: Path, cells: Sequence[Cell], repeats: int, workers: int = 1, *,
              progress: bool = True, desc: str = "episodes") -> list[dict[str, Any]]:
    """Every row of ``cells`` over seeds 0 … repeats − 1: cells on disk are read, the others
    run (module docstring). ``workers`` 0 means every core. A kept cell of other settings is a
    ResumeError (:func:`check_kept_cells`), raised before any episode runs."""
    raw = Path(out) / "raw"
    keys = [c.key for c in cells]
    if len(set(keys)) != len(keys):
        raise ValueError(f"cell keys must be unique, got {keys}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise ValueError(f"workers must be an integer >= 0 (0: every core), got {workers!r}")
    check_kept_cells(out, cells, repeats)
    todo = [c for c in cells if not (raw / f"{c.key}.csv").exists()]
    tasks = [(c, case, seed) for c in todo for case in c.cases for seed in range(repeats)]
    by_key = {c.key: c for c in todo}
    pending: dict[str, dict[tuple[str, int], dict[str, Any]]] = {c.key: {} for c in todo}
    bar = None
    if progress and tasks:
        try:
            from tqdm import tqdm

            bar = tqdm(total=len(tasks), desc=desc, unit="ep", file=sys.stderr, leave=False)
        except ImportError:
            bar = None
    workers = workers or os.cpu_count() or 1

    def finish(key: str, case: str, seed: int, record: dict[str, Any]) -> None:
        pending[key][case, seed] = record
        cell = by_key[key]
        if bar is not None:
            bar.update()
        if len(pending[key]) == len(cell.cases) * repeats:
            rows = [{**cell.labels, "case": c, "seed": s, **pending[key][c, s]}
                    for c in cell.cases for s in range(repeats)]
            write_json(raw / f"{key}.json", cell_settings(cell, repeats))  # before the
            write_rows(raw / f"{key}.csv", rows)  # CSV: a cell on disk has its record

    try:
        if workers == 1 or len(tasks) <= 1:
            for task in tasks:
                finish(*_run_task(task))
        elif tasks:
            with worker_pool(min(workers, len(tasks)), initializer=_pool_init) as pool:
                for result in results_of(pool.imap_unordered(_run_task, tasks, chunksize=1)):
                    finish(*result)
    finally:
        _CACHE.clear()
        if bar is not None:
            bar.close()
    rows: list[dict[str, Any]] = []
    for c in cells:
        rows.extend(read_rows(raw / f"{c.key}.csv"))
    return rows


def median_iqr(values: Sequence[float]) -> tuple[float, float, float]:
    """(median, q1, q3) of a sample."""
    q1, med, q3 = np.percentile(np.asarray(values, dtype=np.float64), [25, 50, 75])
    return float(med), float(q1), float(q3)


def group(rows: Sequence[dict[str, Any]], *keys: str) -> dict[tuple[Any, ...], list[dict]]:
    """Rows grouped by the values of ``keys`` (insertion order kept)."""
    out: dict[tuple[Any, ...], list[dict]] = {}
    for row in rows:
        out.setdefault(tuple(row[k] for k in keys), []).append(row)
    return out


def plt() -> Any:
    """matplotlib's pyplot on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as pyplot

    return pyplot
