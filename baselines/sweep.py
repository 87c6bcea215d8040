"""Sweeps over controller and env parameters: ``python -m baselines.sweep``.

A sweep is a list of *cells*, each one evaluation of one case at ``--repeats`` repeats (seeds
``--base-seed`` + i, as :mod:`baselines.evaluate`), on the chosen backend (``--backend
batched``, the default, ``local`` or ``ray``, ``--address`` a Ray cluster's; one Ray session
serves every cell):

=========================================  ================================================
option                                     cells
=========================================  ================================================
``--grid alpha=0.5,0.7,0.9 beta=0.7,0.9``  every combination, in the order given
``--sample K --seed S --range alpha=0.3:   K cells drawn at random (numpy, seed S): ``LO:HI``
0.95 n_robots=6:20 dynamics=ideal,physics``  uniform (floats rounded to 4 decimals; integers
                                           inclusive), ``A,B,…`` one of the values
``--set KEY=VALUE …``                      fixed values for every cell
=========================================  ================================================

A parameter is ``case`` (default ``adapted_rpso_dvc``), a :class:`~baselines.cases.PolicyParams`
field (``alpha`` eq. 40, ``beta`` eqs. 33–34, ``gamma`` eq. 11, ``desired_speed``, ``epsilon``,
``squash``) or an env keyword of :mod:`swarm_env.cli` (``dt``, ``n_robots``, ``course_seed``,
``dynamics``, ``robot_model``, ``scenario``, the noise, memory, source and course options …;
dashes or underscores). A tuple-valued keyword takes its numbers separated by ``/``, a keyword
whose default is None takes ``none``. An unknown name, a value of the wrong type or out of its
range is an error naming the parameter and the value (exit 2), before anything runs; so is an
option out of its range (``--repeats``, ``--base-seed``, ``--workers`` …, named), an
``--out`` that is a file, and a controller parameter the cell's case does not read
(``--grid alpha=0.5,0.7 --set case=pso``: PSO has no α, the cells would be identical; see
:data:`baselines.cases.CASE_PARAMS`; a grid over ``case`` and such a parameter is refused too:
sweep the cases that read it).

Outputs in ``--out``:

=====================  ==========================================================================
path                   contents
=====================  ==========================================================================
``sweep.csv``          one row per cell: ``cell``, the swept parameters, ``case``, ``n_robots``,
                       ``dt``, ``dynamics``, ``repeats``, median/q1/q3/mean/min/max final fitness
                       (eq. 42, m), ``robots_lost_mean`` / ``_median`` / ``_max`` (robots disabled
                       per episode), ``robots_lost_total``, ``episodes_with_loss`` (and its
                       ``_fraction``), ``layers_passed_median``
``heatmap_X_Y*.png``   per ``--heatmap X,Y`` (default: the first two swept parameters) the median
                       fitness, mean robots lost and the share of episodes with a loss over X × Y,
                       one figure per combination of the other swept parameters (a random
                       sample: scatter plots)
``sweep.json``         the spec, the cells, their summed wall times (``cells_wall_time_s``,
                       over every session) and the last session's
``cells/KEY/``         each cell's evaluation folder (``summary.json``, ``episodes.csv``,
                       ``fitness_curves.csv.gz``, ``results.md``)
=====================  ==========================================================================

**Resumable**: each cell is a :func:`baselines.evaluate.evaluate` with ``resume=True`` in its
own folder, so running the same command again skips finished cells (their ``summary.json``)
and finishes a cell cut mid-way from its journal (``cells/KEY/episodes.jsonl``); ``sweep.csv``
of an interrupted sweep finished that way equals an uninterrupted one's byte for byte. Ctrl-C
or SIGTERM stops the sweep with one line saying what was kept, exit 130 or 143. A cell folder
of another config (another ``--repeats`` or ``--set``) is an error naming the difference.
"""

from __future__ import annotations

import argparse
import csv
import io
import itertools
import json
import math
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from baselines.cases import ALL_CASES, PolicyParams
from baselines.evaluate import (
    Backend,
    EvalConfig,
    Interrupted,
    add_backend_options,
    backend_session,
    batched_backend,
    evaluate,
    get_backend,
    interrupt_head,
    interrupt_signals,
    signum_of,
)
from swarm_env.cli import ENV_OPTIONS, check_out, parse_flag
from swarm_env.config import ConfigError, CourseConfig, SwarmConfig

__all__ = ["DEFAULT_CASE", "PARAMETERS", "Sweep", "SweepCell", "SweepError", "main",
           "measure_overhead", "parse_value", "run_sweep", "write_heatmaps"]

DEFAULT_CASE = "adapted_rpso_dvc"
POLICY_PARAMETERS: tuple[str, ...] = tuple(f.name for f in fields(PolicyParams))
PARAMETERS: tuple[str, ...] = ("case",) + POLICY_PARAMETERS + ENV_OPTIONS
"""Every name a sweep takes: the case, the controllers' parameters, the env keywords."""
CONTEXT_COLUMNS = ("case", "n_robots", "dt", "dynamics")  # in every row, swept or not
METRICS = (("median_fitness", "median fitness (m)", "viridis"),
           ("robots_lost_mean", "robots lost per episode (mean)", "magma_r"),
           ("episodes_with_loss_fraction", "episodes with a loss", "magma_r"))
_SAMPLE_DECIMALS = 4


class SweepError(ConfigError):
    """A sweep spec that cannot run; the message names the parameter and the value."""


# --- parameters and their values -----------------------------------------------------------
def canonical(name: str) -> str:
    """A parameter's name (dashes read as underscores); SweepError if unknown."""
    key = name.strip().replace("-", "_")
    if key not in PARAMETERS:
        raise SweepError(f"unknown sweep parameter {name!r}; known: {', '.join(PARAMETERS)}")
    return key


def _default(name: str) -> Any:
    if name == "case":
        return DEFAULT_CASE
    if name in POLICY_PARAMETERS:
        return getattr(PolicyParams(), name)
    target = SwarmConfig.FLAT_FIELDS.get(name)
    defaults = SwarmConfig()
    if name not in SwarmConfig.FLAT_FIELDS:
        return getattr(CourseConfig(), name)
    if target is None:
        return getattr(defaults, name)
    if isinstance(target, tuple):
        return getattr(getattr(defaults, target[0]), target[1])
    return getattr(getattr(defaults, target), name)


def _choices(name: str) -> tuple[str, ...] | None:
    if name == "case":
        return ALL_CASES
    if name == "squash":
        from baselines.policies import SQUASH_MODES

        return tuple(SQUASH_MODES)
    choices = SwarmConfig.FLAT_CHOICES.get(name)
    return tuple(choices()) if choices is not None else None


def _number(name: str, text: str, kind: type) -> int | float:
    try:
        value = kind(text)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise SweepError(f"sweep parameter {name}: {text!r} is not {what}") from None
    if kind is float and not math.isfinite(value):
        raise SweepError(f"sweep parameter {name}: {text!r} is not finite")
    return value


def parse_value(name: str, text: str) -> Any:
    """The value ``text`` of parameter ``name``, typed like its default (SweepError if not)."""
    name = canonical(name)
    text = text.strip()
    choices = _choices(name)
    if choices is not None:
        if text not in choices:
            raise SweepError(f"sweep parameter {name}: {text!r} is not one of "
                             f"{', '.join(choices)}")
        return text
    default = _default(name)
    if default is None:  # comm_range, desired_speed: None is a value of its own
        return None if text.lower() == "none" else _number(name, text, float)
    if isinstance(default, tuple):
        kind = int if default and isinstance(default[0], int) else float
        return tuple(_number(name, part, kind) for part in text.split("/"))
    if isinstance(default, bool):  # a switch, spelled as on the command line: 1/0, true/false
        try:
            return parse_flag(text)
        except argparse.ArgumentTypeError as err:
            raise SweepError(f"sweep parameter {name}: {err}") from None
    if not isinstance(default, int | float | str):
        raise SweepError(f"sweep parameter {name} cannot be swept (a {type(default).__name__})")
    if isinstance(default, str):
        return text
    return _number(name, text, int if isinstance(default, int) else float)


def _split(spec: str, option: str) -> tuple[str, str]:
    if "=" not in spec:
        raise SweepError(f"{option} {spec!r}: expected NAME=VALUES")
    name, values = spec.split("=", 1)
    if not values.strip():
        raise SweepError(f"{option} {spec!r}: no values for {name}")
    return canonical(name), values


def _format(value: Any) -> str:
    if isinstance(value, tuple):
        return "/".join(_format(v) for v in value)
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _key_text(value: Any) -> str:
    return _format(value).replace("/", "-")


# --- the spec ------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepCell:
    """One cell: its folder name, the swept values and the evaluation it runs."""

    key: str
    values: dict[str, Any]
    config: EvalConfig


@dataclass(frozen=True)
class Sweep:
    """A sweep: a grid (``grid``: name → values) or a sample (``ranges``: name → ``(lo, hi)``
    or a tuple of values, ``sample`` cells drawn with ``sample_seed``), the ``fixed`` values,
    the repeats per cell and the episodes' base seed."""

    grid: dict[str, tuple[Any, ...]] | None = None
    ranges: dict[str, Any] | None = None
    sample: int = 0
    sample_seed: int = 0
    fixed: dict[str, Any] | None = None
    repeats: int = 100
    base_seed: int = 0
    workers: int = 0

    def __post_init__(self) -> None:
        if (self.grid is None) == (self.ranges is None):
            raise SweepError("give either a grid (--grid) or a sample (--sample with --range)")
        if self.ranges is not None and self.sample < 1:
            raise SweepError(f"--sample must be >= 1, got {self.sample}")
        if self.repeats < 1:
            raise SweepError(f"--repeats must be >= 1, got {self.repeats}")
        if self.sample_seed < 0:
            raise SweepError(f"--seed (the sample's seed) must be >= 0, got {self.sample_seed}")
        if self.base_seed < 0:
            raise SweepError(f"--base-seed (the episodes' base seed) must be >= 0, got "
                             f"{self.base_seed}")
        swept = self.swept
        if not swept:
            raise SweepError("the sweep varies no parameter")
        for name, values in (self.grid or {}).items():
            if not values:
                raise SweepError(f"sweep parameter {name}: no values")
            if len(set(values)) != len(values):
                raise SweepError(f"sweep parameter {name}: repeated values {list(values)}")
        both = sorted(set(swept) & set(self.fixed or {}))
        if both:
            raise SweepError(f"parameters both swept and fixed (--set): {', '.join(both)}")

    @property
    def swept(self) -> tuple[str, ...]:
        """The varied parameters, in the given order."""
        return tuple(self.grid if self.grid is not None else self.ranges or {})

    def points(self) -> list[dict[str, Any]]:
        """The swept values of every cell (a sample's repeated draws said on stderr, run once)."""
        if self.grid is not None:
            names = list(self.grid)
            return [dict(zip(names, combo, strict=True))
                    for combo in itertools.product(*self.grid.values())]
        rng = np.random.default_rng(self.sample_seed)
        points: list[dict[str, Any]] = []
        for _ in range(self.sample):
            points.append({name: _draw(rng, name, space)
                           for name, space in (self.ranges or {}).items()})
        unique = []
        for point in points:
            if point not in unique:
                unique.append(point)
        if len(unique) < len(points):
            print(f"sweep: {len(points) - len(unique)} of {len(points)} sampled cells repeat "
                  "an earlier one; each runs once", file=sys.stderr)
        return unique

    def cells(self) -> list[SweepCell]:
        """Every cell, its config checked (SweepError naming the cell and the bad value)."""
        out = []
        for point in self.points():
            values = {**(self.fixed or {}), **point}
            key = "_".join(f"{name}={_key_text(point[name])}" for name in self.swept)
            try:
                config = _eval_config(values, self.repeats, self.base_seed, self.workers)
            except (ConfigError, ValueError) as err:
                raise SweepError(f"cell {key}: {err}") from None
            out.append(SweepCell(key, point, config))
        return out

    def to_dict(self) -> dict[str, Any]:
        """The spec as JSON values (tuples as lists)."""
        def plain(d: dict[str, Any] | None) -> dict[str, Any] | None:
            return None if d is None else {k: list(v) if isinstance(v, tuple) else v
                                           for k, v in d.items()}
        return {"grid": plain(self.grid), "ranges": plain(self.ranges), "sample": self.sample,
                "sample_seed": self.sample_seed, "fixed": plain(self.fixed),
                "repeats": self.repeats, "base_seed": self.base_seed}


def _draw(rng: np.random.Generator, name: str, space: Any) -> Any:
    if isinstance(space, tuple) and len(space) == 3 and space[0] == "range":
        _, lo, hi = space
        if isinstance(lo, int) and isinstance(hi, int):
            return int(rng.integers(lo, hi + 1))
        return round(float(rng.uniform(lo, hi)), _SAMPLE_DECIMALS)
    return space[int(rng.integers(len(space)))]


def _eval_config(values: dict[str, Any], repeats: int, seed: int, workers: int) -> EvalConfig:
    """One cell's evaluation; ConfigError for a bad value, or a controller parameter the
    cell's case does not read (a grid over it would run identical cells)."""
    case = values.get("case", DEFAULT_CASE)
    policy = PolicyParams(**{k: v for k, v in values.items() if k in POLICY_PARAMETERS})
    env = {k: v for k, v in values.items() if k in ENV_OPTIONS}
    config = EvalConfig(cases=(case,), repeats=repeats, seed=seed, workers=workers, env=env,
                        policy=policy)
    config.check_params_read()  # a parameter the cell's case does not read: cells that repeat
    return config


def parse_grid(specs: Sequence[str]) -> dict[str, tuple[Any, ...]]:
    """``["alpha=0.5,0.9", "dt=1,0.5"]`` → ``{"alpha": (0.5, 0.9), "dt": (1.0, 0.5)}``."""
    grid: dict[str, tuple[Any, ...]] = {}
    for spec in specs:
        name, values = _split(spec, "--grid")
        if name in grid:
            raise SweepError(f"--grid: parameter {name} given twice")
        grid[name] = tuple(parse_value(name, v) for v in values.split(","))
    return grid


def parse_ranges(specs: Sequence[str]) -> dict[str, Any]:
    """``["alpha=0.3:0.95", "dynamics=ideal,physics"]`` → a range and a choice per name."""
    ranges: dict[str, Any] = {}
    for spec in specs:
        name, values = _split(spec, "--range")
        if name in ranges:
            raise SweepError(f"--range: parameter {name} given twice")
        if ":" in values:
            lo_text, hi_text = values.split(":", 1)
            lo, hi = parse_value(name, lo_text), parse_value(name, hi_text)
            if not all(isinstance(v, int | float) and not isinstance(v, bool)
                       for v in (lo, hi)):
                raise SweepError(f"--range {spec!r}: {name} is not a number; give its values "
                                 "as A,B,…")
            if not lo < hi:
                raise SweepError(f"--range {spec!r}: {name}'s low end {lo!r} is not below its "
                                 f"high end {hi!r}")
            ranges[name] = ("range", lo, hi)
        else:
            ranges[name] = tuple(parse_value(name, v) for v in values.split(","))
    return ranges


def parse_fixed(specs: Sequence[str]) -> dict[str, Any]:
    """``["dynamics=ideal", "max_steps=300"]`` → ``{"dynamics": "ideal", "max_steps": 300}``."""
    fixed: dict[str, Any] = {}
    for spec in specs:
        name, value = _split(spec, "--set")
        if name in fixed:
            raise SweepError(f"--set: parameter {name} given twice")
        fixed[name] = parse_value(name, value)
    return fixed


# --- running -------------------------------------------------------------------------------
def cell_row(cell: SweepCell, swept: Sequence[str], summary: dict[str, Any]) -> dict[str, Any]:
    """The ``sweep.csv`` row of a finished cell, from its ``summary.json``."""
    case = cell.config.cases[0]
    stats = summary["cases"][case]
    env = cell.config.swarm_config()
    repeats = cell.config.repeats
    fit, lost = stats["final_fitness"], stats["collided"]
    with_loss = int(round((1.0 - stats["all_survived_fraction"]) * repeats))
    row: dict[str, Any] = {"cell": cell.key}
    row.update({name: cell.values[name] for name in swept})
    row.update({"case": case, "n_robots": env.n_robots, "dt": env.episode.dt,
                "dynamics": env.episode.dynamics, "repeats": repeats})
    row.update({f"{stat}_fitness": fit[stat] for stat in ("median", "q1", "q3", "mean", "min",
                                                           "max")})
    row.update({"robots_lost_mean": lost["mean"], "robots_lost_median": lost["median"],
                "robots_lost_max": lost["max"],
                "robots_lost_total": int(round(lost["mean"] * repeats)),
                "episodes_with_loss": with_loss,
                "episodes_with_loss_fraction": with_loss / repeats,
                "layers_passed_median": stats["layers_passed"]["median"]})
    return row


def write_table(path: Path, rows: Sequence[dict[str, Any]]) -> Path:
    """``sweep.csv`` (floats as ``repr``: exact, the same bytes for the same results)."""
    columns: list[str] = []
    for row in rows:
        columns.extend(k for k in row if k not in columns)
    buffer = io.StringIO(newline="")
    writer = csv.DictWriter(buffer, fieldnames=columns)
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _format(v) if v is not None else "none" for k, v in row.items()})
    tmp = path.with_suffix(".csv.tmp")
    tmp.write_text(buffer.getvalue(), newline="")
    tmp.replace(path)
    return path


class SweepInterrupted(Interrupted):
    """A sweep stopped by SIGINT or SIGTERM: the finished cells and the cut one's journal."""

    def __init__(self, cell: Interrupted, done: int, cells: int, key: str) -> None:
        super().__init__(cell.signum, cell.kept, cell.total, cell.journal)
        self.done, self.cells, self.key = done, cells, key

    def __str__(self) -> str:
        head = interrupt_head(self.signum)
        kept = (f"kept {self.kept} of {self.total} episodes in {self.journal}"
                if self.journal is not None else "kept none of its episodes")
        return (f"{head}: {self.done} of {self.cells} cells finished; cell {self.key} {kept}; "
                "run the same command again to finish")


def run_sweep(sweep: Sweep, out: Path, *, backend: Backend = batched_backend,
              progress: bool = True, heatmaps: Sequence[tuple[str, str]] | None = None,
              mark: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """Run every unfinished cell of ``sweep`` into ``out`` and write the table and heat maps.

    Returns the rows of ``sweep.csv``. Raises :class:`SweepInterrupted` on SIGINT/SIGTERM
    (inside a cell; the finished cells and that cell's journal are kept), ResumeError for a cell
    folder of another config.
    """
    start = time.perf_counter()
    cells = sweep.cells()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    bar = _bar(len(cells)) if progress else None
    rows = []
    cell_times: list[float] = []
    try:
        for done, cell in enumerate(cells):
            try:
                summary = evaluate(cell.config, out / "cells" / cell.key, progress=False,
                                   plots=False, resume=True, backend=backend, quiet=True)
            except Interrupted as err:
                raise SweepInterrupted(err, done, len(cells), cell.key) from None
            rows.append(cell_row(cell, sweep.swept, summary))
            cell_times.append(float(summary.get("wall_time_s", 0.0)))
            if bar is not None:
                bar.update()
    finally:
        if bar is not None:
            bar.close()
    write_table(out / "sweep.csv", rows)
    pairs = list(heatmaps) if heatmaps is not None else (
        [tuple(sweep.swept[:2])] if len(sweep.swept) >= 2 else [])
    write_heatmaps(out, rows, sweep, pairs, mark=mark)  # type: ignore[arg-type]
    record = {"spec": sweep.to_dict(), "cells": [c.key for c in cells],
              # the cells' own wall times, summed over every session that ran them
              "cells_wall_time_s": round(sum(cell_times), 3),
              "wall_time_s_last_session": round(time.perf_counter() - start, 3)}
    (out / "sweep.json").write_text(json.dumps(record, indent=1))
    return rows


def _bar(total: int) -> Any:
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, desc="cells", unit="cell", file=sys.stderr)


# --- heat maps -----------------------------------------------------------------------------
def _slices(rows: Sequence[dict[str, Any]], others: Sequence[str]) -> Iterator[
        tuple[dict[str, Any], list[dict[str, Any]]]]:
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row[o] for o in others), []).append(row)
    for values, members in groups.items():
        yield dict(zip(others, values, strict=True)), members


def write_heatmaps(out: Path, rows: Sequence[dict[str, Any]], sweep: Sweep,
                   pairs: Sequence[tuple[str, str]], *,
                   mark: dict[str, Any] | None = None) -> list[Path]:
    """``heatmap_X_Y[__others].png`` per pair (module docstring); ``mark``: a point to box."""
    from baselines.study_common import plt as pyplot

    plt = pyplot()
    written = []
    for x, y in pairs:
        for name in (x, y):
            if name not in sweep.swept:
                raise SweepError(f"--heatmap {x},{y}: {name} is not a swept parameter "
                                 f"(swept: {', '.join(sweep.swept)})")
        if x == y:
            raise SweepError(f"--heatmap {x},{y}: two different parameters are needed")
        others = [n for n in sweep.swept if n not in (x, y)]
        for fixed, members in _slices(rows, others):
            suffix = "".join(f"__{k}={_key_text(v)}" for k, v in fixed.items())
            path = out / f"heatmap_{x}_{y}{suffix}.png"
            fig, axes = plt.subplots(1, len(METRICS), figsize=(5.2 * len(METRICS), 4.4))
            for ax, (metric, label, cmap) in zip(axes, METRICS, strict=True):
                if sweep.grid is not None:
                    _grid_panel(ax, fig, members, x, y, metric, label, cmap, mark)
                else:
                    points = ax.scatter([r[x] for r in members], [r[y] for r in members],
                                        c=[r[metric] for r in members], cmap=cmap, s=60)
                    fig.colorbar(points, ax=ax, label=label)
                    ax.set_xlabel(x)
                    ax.set_ylabel(y)
                ax.set_title(label)
            case = members[0]["case"]
            shown = {**{k: v for k, v in (sweep.fixed or {}).items() if k != "case"}, **fixed}
            where = ", ".join(f"{k} = {_format(v)}" for k, v in shown.items())
            fig.suptitle(f"{case}, {members[0]['repeats']} repeats per cell"
                         + (f"; {where}" if where else ""))
            fig.tight_layout()
            fig.savefig(path, dpi=110)
            plt.close(fig)
            written.append(path)
    return written


def _grid_panel(ax: Any, fig: Any, rows: Sequence[dict[str, Any]], x: str, y: str,
                metric: str, label: str, cmap: str, mark: dict[str, Any] | None) -> None:
    xs = sorted({r[x] for r in rows}, key=_order)
    ys = sorted({r[y] for r in rows}, key=_order)
    grid = np.full((len(ys), len(xs)), np.nan)
    for r in rows:
        grid[ys.index(r[y]), xs.index(r[x])] = r[metric]
    finite = grid[np.isfinite(grid)]
    low, high = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if metric != "median_fitness":  # counts and shares: zero is the bottom of the scale
        low, high = 0.0, (high if high > 0 else 1.0)
    image = ax.imshow(grid, origin="lower", cmap=cmap, aspect="auto", vmin=low, vmax=high)
    fig.colorbar(image, ax=ax, label=label)
    ax.set_xticks(range(len(xs)), [_format(v) for v in xs])
    ax.set_yticks(range(len(ys)), [_format(v) for v in ys])
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    middle = (low + high) / 2
    for (i, j), value in np.ndenumerate(grid):
        if np.isfinite(value):
            text = f"{value:.0%}" if metric.endswith("fraction") else f"{value:.2f}"
            light = (value < middle) == cmap.startswith("viridis")
            ax.text(j, i, text, ha="center", va="center", fontsize=8,
                    color="white" if light else "black")
    if mark and x in mark and y in mark and mark[x] in xs and mark[y] in ys:
        from matplotlib.patches import Rectangle

        ax.add_patch(Rectangle((xs.index(mark[x]) - 0.5, ys.index(mark[y]) - 0.5), 1, 1,
                               fill=False, ec="red", lw=2.5))


def _order(value: Any) -> tuple[int, Any]:
    return (0, value) if isinstance(value, int | float) else (1, str(value))


# --- the per-cell overhead ------------------------------------------------------------------
def measure_overhead(cells: int = 20, backend: str = "local", workers: int = 1,
                     case: str = DEFAULT_CASE) -> dict[str, float]:
    """Seconds a sweep spends per cell beyond its episode: ``cells`` cells of one ideal-mode
    episode each (α spread over [0.5, 0.95]) run as a sweep, against the same episodes run
    alone in this process (the mean of a run before and one after the sweep), in wall time and,
    for the local backend with one worker (all in this process), in CPU time, which a shared
    machine's load does not inflate. A Ray session is started first and its start reported
    apart (``ray_start_s``)."""
    import tempfile

    import swarm_env
    from baselines.cases import make_policy
    from swarm_env.policy import rollout

    alphas = tuple(round(float(a), 4) for a in np.linspace(0.5, 0.95, cells))
    sweep = Sweep(grid={"alpha": alphas}, fixed={"dynamics": "ideal", "case": case},
                  repeats=1, workers=workers)

    def alone() -> tuple[float, float]:
        wall = cpu = 0.0
        for cell in sweep.cells():
            env = swarm_env.parallel_env(**cell.config.env)
            policy = make_policy(case, env, cell.config.policy)
            start, start_cpu = time.perf_counter(), time.process_time()
            rollout(env, policy, cell.config.seed)
            wall += time.perf_counter() - start
            cpu += time.process_time() - start_cpu
        return wall, cpu

    warm = Sweep(grid={"alpha": (0.55,)}, fixed={"dynamics": "ideal", "case": case},
                 repeats=1, workers=workers)
    start = time.perf_counter()
    with backend_session(backend, workers):
        ray_start = time.perf_counter() - start
        runner = get_backend(backend)
        with tempfile.TemporaryDirectory() as out:
            run_sweep(warm, Path(out) / "warm", backend=runner, progress=False)  # imports
            before = alone()
            start, start_cpu = time.perf_counter(), time.process_time()
            run_sweep(sweep, Path(out) / "sweep", backend=runner, progress=False)
            wall, cpu = time.perf_counter() - start, time.process_time() - start_cpu
            after = alone()
    episodes, episodes_cpu = (before[0] + after[0]) / 2, (before[1] + after[1]) / 2
    out = {"cells": cells, "sweep_s": wall, "episodes_alone_s": episodes,
           "overhead_per_cell_s": (wall - episodes) / cells,
           "ray_start_s": ray_start if backend == "ray" else 0.0}
    if backend == "local" and workers == 1:  # all in this process: CPU time, load-independent
        out.update(sweep_cpu_s=cpu, episodes_alone_cpu_s=episodes_cpu,
                   overhead_per_cell_cpu_s=(cpu - episodes_cpu) / cells)
    return out


# --- command line --------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m baselines.sweep", description=__doc__.split(
        "\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--grid", nargs="+", action="extend", default=[], metavar="NAME=A,B,…",
                   help="a grid: every combination of these values")
    p.add_argument("--sample", type=int, default=0, metavar="K",
                   help="a random sample of K cells over the --range spaces")
    p.add_argument("--seed", type=int, default=0, help="the random sample's seed")
    p.add_argument("--range", nargs="+", action="extend", default=[], dest="ranges",
                   metavar="NAME=LO:HI|A,B,…", help="a sampled parameter's space")
    p.add_argument("--set", nargs="+", action="extend", default=[], dest="fixed",
                   metavar="NAME=VALUE", help="a fixed value for every cell")
    p.add_argument("--repeats", type=int, default=100, help="episodes per cell")
    p.add_argument("--base-seed", type=int, default=0,
                   help="the episodes' base seed: repeat i uses base seed + i")
    p.add_argument("--workers", type=int, default=0,
                   help="processes, or a local Ray's CPUs (0: every core)")
    add_backend_options(p)
    p.add_argument("--heatmap", nargs="+", action="extend", default=[], metavar="X,Y",
                   help="heat maps over these two swept parameters (default: the first two)")
    p.add_argument("--mark", nargs="+", action="extend", default=[], metavar="NAME=VALUE",
                   help="a cell to outline in the heat maps (e.g. the paper's alpha=0.9 "
                        "beta=0.9)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def sweep_from_args(args: argparse.Namespace) -> Sweep:
    """The :class:`Sweep` of parsed options (SweepError naming a bad name or value)."""
    if args.grid and (args.sample or args.ranges):
        raise SweepError("--grid and --sample/--range are exclusive: give one of them")
    if args.ranges and not args.sample:
        raise SweepError("--range needs --sample K (how many cells to draw)")
    if args.sample and not args.ranges:
        raise SweepError("--sample needs --range NAME=LO:HI … (the space to draw from)")
    if args.workers < 0:
        raise SweepError(f"--workers must be >= 0, got {args.workers}")
    return Sweep(grid=parse_grid(args.grid) if args.grid else None,
                 ranges=parse_ranges(args.ranges) if args.ranges else None,
                 sample=args.sample, sample_seed=args.seed, fixed=parse_fixed(args.fixed),
                 repeats=args.repeats, base_seed=args.base_seed, workers=args.workers)


def _pairs(specs: Sequence[str]) -> list[tuple[str, str]] | None:
    if not specs:
        return None
    pairs = []
    for spec in specs:
        names = spec.split(",")
        if len(names) != 2:
            raise SweepError(f"--heatmap {spec!r}: expected two parameters X,Y")
        pairs.append((canonical(names[0]), canonical(names[1])))
    return pairs


def main(argv: Sequence[str] | None = None) -> int:
    """The command line: 0 done, 2 a bad spec or an unfit cell folder, 130/143 interrupted."""
    args = build_parser().parse_args(argv)
    try:
        check_out(args.out)
        sweep = sweep_from_args(args)
        sweep.cells()  # every cell's config checked before anything runs
        pairs = _pairs(args.heatmap)
        for x, y in pairs or []:
            if x not in sweep.swept or y not in sweep.swept or x == y:
                raise SweepError(f"--heatmap {x},{y}: needs two different swept parameters "
                                 f"(swept: {', '.join(sweep.swept)})")
        mark = parse_fixed(args.mark) if args.mark else None
        for name, value in (mark or {}).items():  # a mark that boxes no cell is a typo
            if name not in sweep.swept:
                raise SweepError(f"--mark {name}={value}: {name} is not swept (swept: "
                                 f"{', '.join(sweep.swept)})")
            if sweep.grid is not None and value not in sweep.grid[name]:
                raise SweepError(f"--mark {name}={value}: not one of the grid's values "
                                 f"{list(sweep.grid[name])}")
        backend = get_backend(args.backend, args.address)
    except (ConfigError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    start = time.perf_counter()
    try:
        with interrupt_signals(), backend_session(args.backend, args.workers, args.address):
            rows = run_sweep(sweep, args.out, backend=backend, progress=not args.quiet,
                             heatmaps=pairs, mark=mark)
    except Interrupted as err:
        print(err, file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt as err:  # between cells or in the Ray start: nothing was lost
        print("interrupted: the finished cells are kept; run the same command again to "
              "finish", file=sys.stderr)
        return 128 + signum_of(err)
    except ConfigError as err:  # an unfit journal (ResumeError), a cluster Ray could not join
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"{len(rows)} cells in {args.out / 'sweep.csv'}; wall time "
          f"{time.perf_counter() - start:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
