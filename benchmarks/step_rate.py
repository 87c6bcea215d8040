"""Step-rate benchmark of swarm_env against its pymunk floor and PettingZoo peers.

``python -m benchmarks.step_rate [--out DIR] [--quick] [--repeats R] [--profile] [--models-only]
[--scenarios-only] [--safety-only] [--batched-only]``

Every timed variant is set up (and warmed up) first, then the variants run **interleaved**:
R rounds, each round one chunk of every variant in turn (the starting variant rotates), so
machine load drifts over all of them alike. A chunk is a number of controller steps sized in
the warm-up to last about ``chunk_seconds``; only ``step`` time is counted (episode resets,
action sampling and dict filtering happen outside the timed window). Per variant the JSON holds
the median, quartiles and min–max of the per-round µs/step and env-steps/s; ratios are taken
per round (same round, same load) and then summarised the same way.

Sections:

=============  ==================================================================================
``step_rate``  swarm_env default config, both dynamics: pre-sampled random actions (episodes end
               in a few steps when robots collide) and a fixed small command toward +x
               (``SMALL_COMMAND``: nothing collides, full ``max_steps`` episodes, so the cost is
               the steady sensing-and-physics cost); the floor and floor + sensing
               (:mod:`benchmarks.floor`)
``dvc``        full DVC episodes (``adapted_rpso_dvc``), env step / policy / whole loop µs/step
``ratios``     env ÷ floor and env ÷ floor + sensing, per round
``peers``      mpe2 ``simple_spread_v3`` (N=6) and PettingZoo ``pistonball_v6``, pre-sampled
               random actions, and the swarm_env ÷ peer env-steps/s ratio (skipped with a note
               when the ``bench`` extra is missing)
``scaling``    N = 6, 30, 100, 300 robots on a course widened to keep the default obstacle density
               (the obstacle course family), swarm_env ideal + small command vs floor + sensing
``memory``     a fresh process: peak RSS after one default episode, RSS before/after 10,000 resets
``reset``      the cost of ``env.reset`` with the env's own start sampler and with given positions
``models``     the robot models ``holonomic``, ``mecanum``, ``diff_drive`` on the default course
               (random actions, small command, DVC), each ÷ the holonomic step per round, against
               the 2× budget of a force-model step (``--models-only`` runs this block alone and
               writes ``DIR/models.json`` and ``DIR/models.md``)
``scenarios``  every scenario at a non-neutral setting (moving source, goal, forest, gap course,
               memory decay, limited communication, all sensing noise), N = 6, random actions and
               the small command, each ÷ the default scenario's step per round, against the
               1.5× budget (``--scenarios-only`` alone: ``DIR/scenarios.json``/``.md``)
``safety``     the SafetyShield's overhead per step and DVC-safe ÷ DVC per step, both dynamics
               (:mod:`benchmarks.safety_block`; ``--safety-only`` alone: ``DIR/safety.json``/
               ``.md``; the default run writes them too)
``batched``    the batched env (:mod:`swarm_env.vector`) at B = 1, 32, 256, 1024 beside the
               single env and VMAS ``navigation`` (6 agents, CPU, one thread), robot-steps/s and
               the ratio to VMAS (:mod:`benchmarks.batched_block`; ``--batched-only`` alone;
               both write ``DIR/batched.json``/``.md``; the default ``--quick`` run leaves it
               out, ``--batched-only --quick`` measures B = 1 and 32)
=============  ==================================================================================

Resets in the timed loops pass start positions drawn once from the env's own sampler
(``options={"positions": ...}``): the sampler's rejection loop costs ~0.1 s per reset on the
default course (see the ``reset`` section), which would dominate the harness' wall time.
``--quick`` shrinks everything (3 rounds, short chunks, 1,000 resets, N up to 100) to run in
well under a minute. Writes ``DIR/step_rate.json`` and ``DIR/step_rate.md`` (default
``results/bench``) and prints the Markdown.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import resource
import subprocess
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

SMALL_COMMAND = (0.004, 0.0)  # m/s toward +x: 3 m in 750 steps, nobody reaches the first layer
SCALING_N = (6, 30, 100, 300)
QUICK_SCALING_N = (6, 30, 100)
_perf = time.perf_counter


# --- settings -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Settings:
    """Sizes of one run (``--quick`` picks the small ones)."""

    quick: bool = False
    repeats: int = 7
    chunk_seconds: float = 0.5
    min_chunk: int = 5
    max_chunk: int = 20_000
    scaling_n: tuple[int, ...] = SCALING_N
    memory_resets: int = 10_000
    start_pool: int = 16
    sampled_resets: int = 10
    profile: bool = False

    @classmethod
    def make(cls, quick: bool, repeats: int | None = None, profile: bool = False) -> Settings:
        """Full or quick settings, with an optional number of rounds."""
        s = (
            cls(quick=True, repeats=3, chunk_seconds=0.08, min_chunk=3, scaling_n=QUICK_SCALING_N,
                memory_resets=1_000, start_pool=4, sampled_resets=2)
            if quick
            else cls()
        )
        if repeats is not None:
            if repeats < 1:
                raise ValueError(f"--repeats must be >= 1, got {repeats}")
            s = replace(s, repeats=repeats)
        return replace(s, profile=profile)


# --- statistics -----------------------------------------------------------------------------
def summarize(values: Sequence[float]) -> dict[str, float]:
    """Median, quartiles, min and max of per-round values (empty → no keys but ``n``)."""
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=np.float64)
    if len(v) == 0:
        return {"n": 0}
    q25, med, q75 = np.percentile(v, [25, 50, 75])
    return {"median": float(med), "q25": float(q25), "q75": float(q75),
            "min": float(v.min()), "max": float(v.max()), "n": len(v)}


def per_round_ratio(a: Sequence[float], b: Sequence[float]) -> dict[str, float]:
    """Summary of a[i] / b[i] over the rounds both have."""
    return summarize([x / y for x, y in zip(a, b, strict=False) if y > 0])


# --- variants -------------------------------------------------------------------------------
@dataclass
class Variant:
    """One timed loop: ``setup`` builds it (untimed), ``run(steps)`` times ``steps`` steps.

    ``run`` returns ``{"seconds": timed step seconds, "steps": n, ...extra seconds}``; extra keys
    ending in ``_seconds`` are reported per step as well.
    """

    name: str
    group: str
    label: str = ""
    meta: dict[str, Any] = field(default_factory=dict)
    chunk: int = 0
    rounds: list[dict[str, float]] = field(default_factory=list)
    error: str | None = None

    def setup(self) -> None:
        """Build the env/world (untimed)."""

    def run(self, steps: int) -> dict[str, float]:
        """Time ``steps`` steps."""
        raise NotImplementedError

    def result(self) -> dict[str, Any]:
        """The JSON record: per-round values and their summaries, or the error."""
        out: dict[str, Any] = {"label": self.label or self.name, "group": self.group, **self.meta}
        if self.error is not None:
            out["error"] = self.error
        if not self.rounds:
            return out
        out["chunk_steps"] = self.chunk
        us = [r["seconds"] / r["steps"] * 1e6 for r in self.rounds]
        out["us_per_step_rounds"] = us
        out["us_per_step"] = summarize(us)
        out["steps_per_s"] = summarize([1e6 / u for u in us])
        for key in self.rounds[0]:
            if key.endswith("_seconds"):
                vals = [r[key] / r["steps"] * 1e6 for r in self.rounds]
                out[f"{key[: -len('_seconds')]}_us_per_step_rounds"] = vals
                out[f"{key[: -len('_seconds')]}_us_per_step"] = summarize(vals)
        return out


@dataclass
class _EpisodeStats:
    """Episode lengths seen by a loop (warm-up included)."""

    done: int = 0
    done_steps: int = 0
    current: int = 0

    def step(self, finished: bool) -> bool:
        self.current += 1
        if finished:
            self.done += 1
            self.done_steps += self.current
            self.current = 0
        return finished

    def meta(self) -> dict[str, Any]:
        mean = self.done_steps / self.done if self.done else None
        return {"episodes_completed": self.done, "mean_episode_steps": mean}


def _pool_of_actions(env: Any, agents: Sequence[str], size: int, seed: int) -> list[dict]:
    """``size`` action dicts sampled beforehand from each agent's (seeded) action space."""
    spaces = {a: env.action_space(a) for a in agents}
    seen: set[int] = set()
    for k, space in enumerate(spaces.values()):
        if id(space) not in seen:  # swarm_env shares one space object among its agents
            space.seed(seed + k)
            seen.add(id(space))
    return [{a: spaces[a].sample() for a in agents} for _ in range(size)]


class ParallelLoop(Variant):
    """A PettingZoo ParallelEnv stepped with pre-sampled random or fixed actions.

    Args:
        make_env: builds the env.
        actions: ``"random"`` (a pool of action dicts) or a fixed per-agent action.
        start_positions: swarm_env only: reset with these start positions in turn.
    """

    def __init__(self, name: str, group: str, make_env: Callable[[], Any], *,
                 actions: str | np.ndarray = "random", label: str = "",
                 start_positions: Sequence[np.ndarray] | None = None, pool: int = 512) -> None:
        super().__init__(name=name, group=group, label=label)
        self.make_env, self.actions, self.start_positions = make_env, actions, start_positions
        self.pool_size = pool
        self.episodes, self._t = 0, 0
        self.stats = _EpisodeStats()

    def setup(self) -> None:
        self.env = self.make_env()
        agents = list(self.env.possible_agents)
        if isinstance(self.actions, str):
            self.pool = _pool_of_actions(self.env, agents, self.pool_size, seed=12345)
        else:
            self.pool = [{a: np.array(self.actions, dtype=np.float32) for a in agents}]
        self.n_agents = len(agents)
        self._reset()

    def _reset(self) -> None:
        kw: dict[str, Any] = {"seed": self.episodes}
        if self.start_positions is not None:
            kw["options"] = {"positions": self.start_positions[self.episodes % len(
                self.start_positions)]}
        self.env.reset(**kw)
        self.episodes += 1

    def run(self, steps: int) -> dict[str, float]:
        env, pool, total = self.env, self.pool, 0.0
        for _ in range(steps):
            actions = pool[self._t % len(pool)]
            self._t += 1
            if len(env.agents) != self.n_agents:
                actions = {a: actions[a] for a in env.agents}
            t0 = _perf()
            env.step(actions)
            total += _perf() - t0
            if self.stats.step(not env.agents):
                self._reset()
        self.meta.update(self.stats.meta())
        return {"seconds": total, "steps": steps}


class DVCLoop(Variant):
    """swarm_env driven by the DVC policy (full episodes): env, policy and whole-loop time."""

    def __init__(self, name: str, group: str, make_env: Callable[[], Any], *,
                 start_positions: Sequence[np.ndarray], label: str = "") -> None:
        super().__init__(name=name, group=group, label=label)
        self.make_env, self.start_positions = make_env, start_positions
        self.episodes = 0
        self.stats = _EpisodeStats()

    def setup(self) -> None:
        from baselines.cases import make_policy

        self.env = self.make_env()
        self.policy = make_policy("adapted_rpso_dvc", self.env)
        self._reset()

    def _reset(self) -> None:
        k = self.episodes
        pos = self.start_positions[k % len(self.start_positions)]
        self.obs, _ = self.env.reset(seed=k, options={"positions": pos})
        self.policy.reset(k)
        self.episodes += 1

    def run(self, steps: int) -> dict[str, float]:
        env, policy = self.env, self.policy
        t_env = t_policy = t_loop = 0.0
        for _ in range(steps):
            t0 = _perf()
            agents = env.agents
            batch = np.stack([self.obs[a] for a in agents])
            t1 = _perf()
            commands = policy(batch)
            t2 = _perf()
            actions = {a: commands[i] for i, a in enumerate(agents)}
            t3 = _perf()
            self.obs = env.step(actions)[0]
            t4 = _perf()
            t_env += t4 - t3
            t_policy += t2 - t1
            t_loop += t4 - t0
            if self.stats.step(not env.agents):
                self._reset()
        self.meta.update(self.stats.meta())
        return {"seconds": t_env, "steps": steps, "policy_seconds": t_policy,
                "loop_seconds": t_loop}


class FloorLoop(Variant):
    """The floor world (optionally with sensing), rebuilt every ``episode_steps`` (untimed)."""

    def __init__(self, name: str, group: str, course: Any, positions: np.ndarray, *,
                 sensing: bool, episode_steps: int = 750, label: str = "") -> None:
        super().__init__(name=name, group=group, label=label)
        self.course, self.positions, self.sensing = course, np.asarray(positions), sensing
        self.episode_steps, self._k = episode_steps, 0

    def setup(self) -> None:
        self._build()
        self.velocity = np.tile(np.asarray(SMALL_COMMAND, dtype=np.float64), (len(self.positions),
                                                                                1))

    def _build(self) -> None:
        from benchmarks.floor import FloorWorld

        self.world = FloorWorld(self.course, self.positions, sensing=self.sensing)
        self._k = 0

    def run(self, steps: int) -> dict[str, float]:
        total = 0.0
        for _ in range(steps):
            t0 = _perf()
            self.world.step(self.velocity)
            total += _perf() - t0
            self._k += 1
            if self._k >= self.episode_steps:
                self._build()
        return {"seconds": total, "steps": steps}


def _calibrate(v: Variant, settings: Settings) -> float:
    """Seconds per step of a warmed-up variant.

    A first short run takes the first-call costs (compiled kernels loading from numba's cache,
    the first episode's space); then runs of growing length until one lasts a tenth of a chunk,
    so a slow first step cannot shrink the chunk to a handful of steps.
    """
    steps = max(2, settings.min_chunk)
    v.run(steps)
    while True:
        warm = v.run(steps)
        if warm["seconds"] >= settings.chunk_seconds / 10 or steps >= settings.max_chunk:
            return warm["seconds"] / warm["steps"]
        steps = min(steps * 4, settings.max_chunk)


def run_interleaved(variants: Sequence[Variant], settings: Settings,
                    log: Callable[[str], None] = print) -> None:
    """Set up and calibrate every variant, then run ``settings.repeats`` round-robin rounds.

    A variant that raises keeps its error (``variant.error``) and drops out; the rest go on.
    """
    live: list[Variant] = []
    for v in variants:
        try:
            v.setup()
            per_step = _calibrate(v, settings)
            v.chunk = int(min(max(settings.chunk_seconds / max(per_step, 1e-9),
                                  settings.min_chunk), settings.max_chunk))
            live.append(v)
        except Exception as exc:  # a broken variant reports, the run goes on
            v.error = _describe(exc)
            log(f"  {v.name}: setup failed: {v.error}")
    for r in range(settings.repeats):
        order = live[r % len(live):] + live[: r % len(live)] if live else []
        for v in order:
            if v.error is not None:
                continue
            gc.collect()
            try:
                v.rounds.append(v.run(v.chunk))
            except Exception as exc:
                v.error = _describe(exc)
                log(f"  {v.name}: round {r} failed: {v.error}")
        log(f"  round {r + 1}/{settings.repeats} done")


def _describe(exc: BaseException) -> str:
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" at {Path(frames[-1].filename).name}:{frames[-1].lineno}" if frames else ""
    return f"{type(exc).__name__}: {exc}{where}"


# --- environments ---------------------------------------------------------------------------
def default_start_positions(k: int) -> list[np.ndarray]:
    """Start positions of the default env for seeds 0..k-1, from the env's own sampler."""
    import swarm_env

    env = swarm_env.parallel_env()
    out = []
    for seed in range(k):
        env.reset(seed=seed)
        out.append(env.world.positions.copy())
    return out


def grid_start(n_robots: int, spacing: float = 2.0) -> np.ndarray:
    """``n_robots`` centres on a square grid of ``spacing``, centred on the origin."""
    k = math.ceil(math.sqrt(n_robots))
    j = np.arange(n_robots)
    xy = np.column_stack([j % k, j // k]).astype(np.float64) * spacing
    return xy - (k - 1) * spacing / 2.0


def _swarm_factory(**kw: Any) -> Callable[[], Any]:
    def make() -> Any:
        import swarm_env

        return swarm_env.parallel_env(**kw)

    return make


def _mpe2_factory() -> Any:
    from mpe2 import simple_spread_v3

    return simple_spread_v3.parallel_env(N=6)


def _pistonball_factory() -> Any:
    from pettingzoo.butterfly import pistonball_v6

    return pistonball_v6.parallel_env()


PEERS: dict[str, tuple[str, Callable[[], Any]]] = {
    "mpe2_simple_spread": ("mpe2 simple_spread_v3 (N=6)", _mpe2_factory),
    "pistonball": ("PettingZoo pistonball_v6 (20 pistons)", _pistonball_factory),
}


def peer_available(name: str) -> str | None:
    """None if the peer's package imports, else the reason it is skipped."""
    try:
        if name == "mpe2_simple_spread":
            from mpe2 import simple_spread_v3  # noqa: F401
        else:
            from pettingzoo.butterfly import pistonball_v6  # noqa: F401
    except Exception as exc:  # ImportError, or pygame failing to initialise
        return f"skipped: {type(exc).__name__}: {exc} (install the `bench` extra)"
    return None


# --- sections -------------------------------------------------------------------------------
def main_variants(settings: Settings, starts: list[np.ndarray]) -> list[Variant]:
    """Swarm env variants, DVC, floors and peers: the main interleaved block."""
    from swarm_env.course import Course

    out: list[Variant] = []
    for dyn in ("physics", "ideal"):
        make = _swarm_factory(dynamics=dyn)
        out.append(ParallelLoop(f"swarm_{dyn}_random", "step_rate", make, start_positions=starts,
                                label=f"swarm_env {dyn}, random actions"))
        out.append(ParallelLoop(f"swarm_{dyn}_small", "step_rate", make, start_positions=starts,
                                actions=np.asarray(SMALL_COMMAND),
                                label=f"swarm_env {dyn}, small command"))
        out.append(DVCLoop(f"swarm_{dyn}_dvc", "dvc", make, start_positions=starts,
                           label=f"swarm_env {dyn}, DVC policy"))
    course = Course.generate()
    out.append(FloorLoop("floor", "floor", course, starts[0], sensing=False,
                         label="floor: pymunk only"))
    out.append(FloorLoop("floor_sensing", "floor", course, starts[0], sensing=True,
                         label="floor + sensing"))
    for name, (label, factory) in PEERS.items():
        v = ParallelLoop(name, "peers", factory, label=label)
        reason = peer_available(name)
        if reason is not None:
            v.error = reason
        out.append(v)
    return out


ROBOT_MODELS = ("holonomic", "mecanum", "diff_drive")
MODEL_BUDGET = 2.0  # a force-model step may cost at most 2x a holonomic step (the bar)


def models_variants(settings: Settings, starts: list[np.ndarray]) -> list[Variant]:
    """The robot models on the default course: random actions, the small command and DVC."""
    out: list[Variant] = []
    for model in ROBOT_MODELS:
        make = _swarm_factory(robot_model=model)
        out.append(ParallelLoop(f"model_{model}_random", "models", make, start_positions=starts,
                                label=f"{model}, random actions"))
        out.append(ParallelLoop(f"model_{model}_small", "models", make, start_positions=starts,
                                actions=np.asarray(SMALL_COMMAND),
                                label=f"{model}, small command"))
        out.append(DVCLoop(f"model_{model}_dvc", "models", make, start_positions=starts,
                           label=f"{model}, DVC policy (env.step only)"))
    return out


def ratio_section(res: dict[str, dict[str, Any]], names: dict[str, str],
                  loops: Sequence[str], base: str, budget: float) -> dict[str, Any]:
    """A block of loops ÷ a base per round: for every ``names`` key (variant prefix → label)
    and loop, µs/step and the per-round ratio to ``base``'s same loop, against ``budget``."""
    rows: dict[str, Any] = {}
    for loop in loops:
        base_rounds = res.get(f"{base}_{loop}", {}).get("us_per_step_rounds", [])
        for prefix, label in names.items():
            r = res.get(f"{prefix}_{loop}", {})
            ratio = per_round_ratio(r.get("us_per_step_rounds", []), base_rounds)
            rows[f"{prefix}_{loop}"] = {
                "name": label, "loop": loop, "label": r.get("label"),
                "us_per_step": r.get("us_per_step"), "error": r.get("error"), "ratio": ratio,
                "within_budget": (ratio.get("median", math.inf) <= budget
                                  if ratio.get("n") else None),
            }
    return {"budget": budget, "base": names[base], "rows": rows}


def ratio_markdown(section: dict[str, Any], title: str, what: str) -> str:
    """The table of a :func:`ratio_section` block."""
    lines = [f"## {title}", "",
             f"| {what} | loop | µs/step | IQR | ÷ {section['base']} (median of rounds) | "
             f"within {section['budget']:g}× |", "|---|---|---:|---:|---:|---|"]
    for row in section["rows"].values():
        if row["us_per_step"] is None:
            lines.append(f"| {row['name']} | {row['loop']} | error: {row['error']} | | | |")
            continue
        ok = {True: "yes", False: "**no**", None: "–"}[row["within_budget"]]
        lines.append(f"| {row['name']} | {row['loop']} | {_med(row['us_per_step'])} "
                     f"| {_iqr(row['us_per_step'])} | {_ratio(row['ratio'])} | {ok} |")
    return "\n".join(lines) + "\n"


def models_section(res: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Per loop and model: µs/step and the per-round ratio to the holonomic model's, checked
    against :data:`MODEL_BUDGET`."""
    return ratio_section(res, {f"model_{m}": m for m in ROBOT_MODELS}, ("random", "small", "dvc"),
                         "model_holonomic", MODEL_BUDGET)


def models_markdown(section: dict[str, Any]) -> str:
    """The robot-model table of :func:`models_section`."""
    return ratio_markdown(section, "Robot models (default course, 6 robots)", "model")


# The scenarios (SPEC section 10) against the default at N = 6, each at a non-neutral setting.
SCENARIOS: dict[str, dict[str, Any]] = {
    "obstacle_course": {},
    "moving_source": {"scenario": "moving_source", "source_motion": "waypoints",
                      "source_speed": 0.05},
    "goal": {"scenario": "goal"},
    "forest": {"scenario": "forest"},
    "gap_course": {"scenario": "gap_course"},
    "memory decay": {"memory": "decay", "memory_decay": 0.003},
    "comm_range 5 m, delay 5": {"comm_range": 5.0, "comm_delay": 5},
    "all noise on": {"range_noise": 0.05, "sector_dropout": 0.05, "position_noise": 0.1,
                     "cost_noise": 0.1},
}
SCENARIO_BUDGET = 1.5  # issue 11: each scenario's step within 1.5× the default's at the same N


def scenario_variants(settings: Settings, starts: list[np.ndarray]) -> list[Variant]:
    """Every scenario (:data:`SCENARIOS`) on the default start, random actions and the small
    command, physics dynamics (the default)."""
    out: list[Variant] = []
    for i, (label, kw) in enumerate(SCENARIOS.items()):
        make = _swarm_factory(**kw)
        out.append(ParallelLoop(f"scenario_{i}_random", "scenarios", make,
                                start_positions=starts, label=f"{label}, random actions"))
        out.append(ParallelLoop(f"scenario_{i}_small", "scenarios", make,
                                start_positions=starts, actions=np.asarray(SMALL_COMMAND),
                                label=f"{label}, small command"))
    return out


def scenarios_section(res: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Per scenario and loop: µs/step and the per-round ratio to the default scenario's."""
    return ratio_section(res, {f"scenario_{i}": label for i, label in enumerate(SCENARIOS)},
                         ("random", "small"), "scenario_0", SCENARIO_BUDGET)


def scenarios_markdown(section: dict[str, Any]) -> str:
    """The scenario table of :func:`scenarios_section`."""
    return ratio_markdown(section, "Scenarios (6 robots, physics; each at a non-neutral "
                          "setting)", "scenario")


def run_block(settings: Settings, out_dir: Path, name: str,
              variants_of: Callable[[Settings, list[np.ndarray]], list[Variant]],
              section_of: Callable[[dict[str, dict[str, Any]]], dict[str, Any]],
              markdown_of: Callable[[dict[str, Any]], str], command: str = "",
              log: Callable[[str], None] = print) -> dict[str, Any]:
    """One block alone (``--models-only``, ``--scenarios-only``): writes ``DIR/NAME.json`` and
    ``DIR/NAME.md``; returns the report."""
    out_dir.mkdir(parents=True, exist_ok=True)
    warnings.filterwarnings("ignore", category=UserWarning)
    machine = machine_info()
    starts = default_start_positions(settings.start_pool)
    variants = variants_of(settings, starts)
    run_interleaved(variants, settings, log)
    machine["loadavg_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    report = {"command": command or f"python -m benchmarks.step_rate --{name}-only",
              "machine": machine, "settings": settings.__dict__,
              name: section_of({v.name: v.result() for v in variants})}
    (out_dir / f"{name}.json").write_text(json.dumps(report, indent=1))
    m = machine
    text = (f"`{report['command']}` — {m['date']}, {m['cpu_count']} CPUs ({m['cpu_model']}), "
            f"load average {_fmt((m.get('loadavg_start') or [math.nan])[0])} at start, "
            f"{_fmt((m.get('loadavg_end') or [math.nan])[0])} at end; "
            f"{settings.repeats} interleaved rounds.\n\n" + markdown_of(report[name]))
    (out_dir / f"{name}.md").write_text(text)
    return report


def scaling_variants(settings: Settings) -> list[Variant]:
    """swarm_env (ideal, small command) and floor + sensing at every N of the scaling block."""
    import swarm_env

    out: list[Variant] = []
    for n in settings.scaling_n:
        start = grid_start(n)
        course = swarm_env.parallel_env(n_robots=n).course  # the course family grows with N
        meta = {"n_robots": n, "obstacles": len(course.obstacles),
                "start_size": course.start_size, "half_height": course.half_height,
                "x_range": [course.x_min, course.x_max]}
        env = ParallelLoop(f"swarm_n{n}", "scaling", _swarm_factory(
            n_robots=n, dynamics="ideal"), actions=np.asarray(SMALL_COMMAND),
            start_positions=[start], label=f"swarm_env N={n}")
        floor = FloorLoop(f"floor_sensing_n{n}", "scaling", course, start, sensing=True,
                          label=f"floor + sensing N={n}")
        env.meta.update(meta)
        floor.meta.update(meta)
        out += [env, floor]
    return out


def ratios_section(res: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Per-round env ÷ floor ratios of every swarm variant."""
    def rounds(name: str, key: str = "us_per_step_rounds") -> list[float]:
        return res.get(name, {}).get(key, [])

    out: dict[str, Any] = {}
    for base in ("floor", "floor_sensing"):
        out[f"env_over_{base}"] = {
            name: per_round_ratio(rounds(name), rounds(base))
            for name, r in res.items() if name.startswith("swarm_") and rounds(name)
        }
    out["floor_sensing_over_floor"] = per_round_ratio(rounds("floor_sensing"), rounds("floor"))
    out["dvc_policy_over_env"] = {
        name: per_round_ratio(rounds(name, "policy_us_per_step_rounds"), rounds(name))
        for name in res if name.endswith("_dvc") and rounds(name)
    }
    return out


def peers_section(res: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Peer step rates and the swarm_env ÷ peer env-steps/s ratios (per round)."""
    out: dict[str, Any] = {}
    for name in PEERS:
        r = dict(res[name])
        if "us_per_step_rounds" in r:
            r["swarm_over_peer_steps_per_s"] = {
                s: per_round_ratio(res[name]["us_per_step_rounds"], res[s]["us_per_step_rounds"])
                for s in ("swarm_physics_random", "swarm_physics_small", "swarm_ideal_small")
                if "us_per_step_rounds" in res.get(s, {})
            }
        out[name] = r
    return out


def scaling_section(res: dict[str, dict[str, Any]], ns: Sequence[int]) -> dict[str, Any]:
    """Per-N costs, µs per robot, env ÷ floor and the per-robot growth from 30 to the largest N."""
    rows: dict[str, Any] = {}
    for n in ns:
        env, floor = res[f"swarm_n{n}"], res[f"floor_sensing_n{n}"]
        row: dict[str, Any] = {"n_robots": n, "obstacles": env.get("obstacles"),
                               "env": env, "floor_sensing": floor}
        for key, r in (("env", env), ("floor_sensing", floor)):
            if "us_per_step" in r:
                row[f"{key}_us_per_robot"] = r["us_per_step"]["median"] / n
        if "us_per_step_rounds" in env and "us_per_step_rounds" in floor:
            row["env_over_floor_sensing"] = per_round_ratio(env["us_per_step_rounds"],
                                                            floor["us_per_step_rounds"])
        rows[str(n)] = row
    growth: dict[str, Any] = {}
    big = max(ns)
    if 30 in ns and big > 30:
        for key in ("env", "floor_sensing"):
            a, b = rows["30"].get(f"{key}_us_per_robot"), rows[str(big)].get(f"{key}_us_per_robot")
            if a and b:
                growth[key] = b / a
        growth["from_n"], growth["to_n"] = 30, big
    return {"rows": rows, "per_robot_growth": growth}


def reset_section(settings: Settings, starts: list[np.ndarray]) -> dict[str, Any]:
    """µs per ``env.reset``: the env's start sampler vs given positions (not interleaved)."""
    import swarm_env

    out: dict[str, Any] = {}
    try:
        env = swarm_env.parallel_env()
        times = []
        for seed in range(100, 100 + settings.sampled_resets):
            t0 = _perf()
            env.reset(seed=seed)
            times.append((_perf() - t0) * 1e6)
        out["sampled_us"] = summarize(times)
        times = []
        for k in range(10 * len(starts)):
            t0 = _perf()
            env.reset(seed=k, options={"positions": starts[k % len(starts)]})
            times.append((_perf() - t0) * 1e6)
        out["given_positions_us"] = summarize(times)
    except Exception as exc:
        out["error"] = _describe(exc)
    return out


def _rss_bytes() -> int:
    try:
        import psutil

        return int(psutil.Process().memory_info().rss)
    except ImportError:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _peak_rss_bytes() -> int:
    """Peak RSS of this process: VmHWM on Linux (``ru_maxrss`` survives fork + exec, so a child
    would report its parent's peak), else ``getrusage``."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak) * (1 if sys.platform == "darwin" else 1024)


def memory_child(resets: int) -> dict[str, Any]:
    """Runs in a fresh process: RSS of one default env after an episode and over ``resets``."""
    import swarm_env

    mib = 1024.0 * 1024.0
    rss_start = _rss_bytes()
    env = swarm_env.parallel_env()
    env.reset(seed=0)
    pool = [env.world.positions.copy()]
    for seed in range(1, 4):
        env.reset(seed=seed)
        pool.append(env.world.positions.copy())
    action = {a: np.asarray(SMALL_COMMAND, dtype=np.float32) for a in env.possible_agents}
    steps = 0
    while env.agents:
        env.step({a: action[a] for a in env.agents})
        steps += 1
    gc.collect()
    out: dict[str, Any] = {
        "rss_process_start_mib": rss_start / mib,
        "episode_steps": steps,
        "rss_after_episode_mib": _rss_bytes() / mib,
        "peak_rss_after_episode_mib": _peak_rss_bytes() / mib,
    }
    warm = max(100, resets // 20)
    for k in range(warm):
        env.reset(seed=k, options={"positions": pool[k % len(pool)]})
    gc.collect()
    before, objects_before = _rss_bytes(), len(gc.get_objects())
    marks = np.linspace(0, resets, 11).astype(int)[1:]
    checkpoints: list[tuple[int, float]] = [(0, before / mib)]
    t0, k = _perf(), 0
    for mark in marks:
        while k < mark:
            env.reset(seed=k, options={"positions": pool[k % len(pool)]})
            k += 1
        gc.collect()
        checkpoints.append((int(mark), _rss_bytes() / mib))
    elapsed = _perf() - t0
    after, objects_after = _rss_bytes(), len(gc.get_objects())
    x, y = np.array(checkpoints).T
    slope = float(np.polyfit(x, y * mib, 1)[0]) if len(x) > 2 else math.nan
    out.update({
        "resets": resets,
        "warmup_resets": warm,
        "rss_before_resets_mib": before / mib,
        "rss_after_resets_mib": after / mib,
        "growth_bytes_per_reset": (after - before) / resets,
        "slope_bytes_per_reset": slope,
        "rss_checkpoints_mib": checkpoints,
        "gc_objects_before": objects_before,
        "gc_objects_after": objects_after,
        "peak_rss_mib": _peak_rss_bytes() / mib,
        "us_per_reset": elapsed / resets * 1e6,
    })
    return out


def memory_section(settings: Settings) -> dict[str, Any]:
    """Run :func:`memory_child` in a fresh interpreter (peak RSS must not see the other envs)."""
    cmd = [sys.executable, "-m", "benchmarks.step_rate", "--memory-child",
           str(settings.memory_resets)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
        if proc.returncode != 0:
            return {"error": f"memory child exited {proc.returncode}: {proc.stderr[-2000:]}"}
        return json.loads(proc.stdout.strip().splitlines()[-1])
    except Exception as exc:
        return {"error": _describe(exc)}


def profile_default_loop(out_dir: Path, steps: int) -> str | None:
    """pyinstrument text profile of the default env (physics, random actions); None if absent."""
    try:
        from pyinstrument import Profiler
    except ImportError:
        return None
    v = ParallelLoop("profile", "profile", _swarm_factory(),
                     start_positions=default_start_positions(2))
    v.setup()
    profiler = Profiler(interval=0.0005)
    profiler.start()
    v.run(steps)
    profiler.stop()
    text = profiler.output_text(unicode=False, color=False, show_all=False)
    (out_dir / "step_profile.txt").write_text(text)
    return text


# --- machine and report ---------------------------------------------------------------------
def machine_info() -> dict[str, Any]:
    """CPU count, Python and library versions, date, load average, git commit."""
    import pymunk

    def version(mod: str) -> str | None:
        try:
            from importlib.metadata import version as v

            return v(mod)
        except Exception:
            return None

    info: dict[str, Any] = {
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "cpu_count": os.cpu_count(),
        "cpu_affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "cpu_model": _cpu_model(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "pymunk": pymunk.version,
        "pettingzoo": version("pettingzoo"),
        "mpe2": version("mpe2"),
        "loadavg_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }
    try:
        root = Path(__file__).resolve().parent.parent
        info["git_commit"] = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root,
                                            capture_output=True, text=True).stdout.strip()
    except OSError:
        info["git_commit"] = None
    return info


def _cpu_model() -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def _fmt(x: float | None, digits: int = 3) -> str:
    if x is None or not isinstance(x, int | float) or not math.isfinite(x):
        return "–"
    if abs(x) >= 100:
        return f"{x:,.0f}"
    return f"{x:.{digits}g}"


def _med(s: dict[str, Any] | None) -> str:
    return _fmt(s.get("median")) if s and "median" in s else "–"


def _iqr(s: dict[str, Any] | None) -> str:
    if not s or "median" not in s:
        return "–"
    return f"{_fmt(s['q25'])}–{_fmt(s['q75'])}"


def _ratio(s: dict[str, Any] | None) -> str:
    return f"{_fmt(s['median'])}×" if s and "median" in s else "–"


def render_markdown(report: dict[str, Any]) -> str:
    """The Markdown tables of a report (what ``step_rate.md`` holds)."""
    m, res, rat = report["machine"], report["variants"], report["ratios"]
    lines = [
        "# swarm_env step rate",
        "",
        f"`{report['command']}` — {m['date']}, {m['cpu_count']} CPUs ({m['cpu_model']}), "
        f"Python {m['python']}, numpy {m['numpy']}, pymunk {m['pymunk']}, "
        f"load average {_fmt((m.get('loadavg_start') or [math.nan])[0])} at start, "
        f"{_fmt((m.get('loadavg_end') or [math.nan])[0])} at end. "
        f"{report['settings']['repeats']} interleaved rounds; median (IQR) over rounds; "
        "ratios are per round, then the median.",
        "",
        "## Step rate (default config, 6 robots)",
        "",
        "| variant | µs/step | IQR | env-steps/s | × floor | × floor+sensing | mean episode |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, r in res.items():
        if r["group"] not in ("step_rate", "dvc", "floor"):
            continue
        if "error" in r and "us_per_step" not in r:
            lines.append(f"| {r['label']} | error: {r['error']} | | | | | |")
            continue
        ep = r.get("mean_episode_steps")
        lines.append(
            f"| {r['label']}{' (env.step only)' if r['group'] == 'dvc' else ''} "
            f"| {_med(r['us_per_step'])} | {_iqr(r['us_per_step'])} | {_med(r['steps_per_s'])} "
            f"| {_ratio(rat['env_over_floor'].get(name))} "
            f"| {_ratio(rat['env_over_floor_sensing'].get(name))} "
            f"| {_fmt(ep) + ' steps' if ep else '–'} |"
        )
    lines += [
        "",
        f"Random actions: uniform in the action box, pre-sampled; small command: "
        f"{SMALL_COMMAND} m/s for every robot (no collisions, full episodes). The floor is the "
        "same pymunk space stepped without the env (`benchmarks/floor.py`), floor + sensing adds "
        f"a minimal NumPy six-sector pass ({_ratio(rat.get('floor_sensing_over_floor'))} the "
        "floor).",
        "",
        "## DVC policy (full episodes)",
        "",
        "| variant | env.step µs | policy µs | whole loop µs | loop steps/s | policy ÷ env |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, r in res.items():
        if r["group"] != "dvc":
            continue
        if "us_per_step" not in r:
            lines.append(f"| {r['label']} | error: {r.get('error')} | | | | |")
            continue
        loop = r["loop_us_per_step"]
        lines.append(
            f"| {r['label']} | {_med(r['us_per_step'])} | {_med(r['policy_us_per_step'])} "
            f"| {_med(loop)} | {_fmt(1e6 / loop['median'])} "
            f"| {_ratio(rat['dvc_policy_over_env'].get(name))} |"
        )
    lines += [
        "",
        "Whole loop = stacking the observations + policy + building the action dict + env.step.",
        "",
        "## Peers (pre-sampled random actions)",
        "",
        "| env | µs/step | IQR | env-steps/s | swarm physics random ÷ peer "
        "| swarm physics small ÷ peer |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for _name, r in report["peers"].items():
        if "us_per_step" not in r:
            lines.append(f"| {r['label']} | {r.get('error', 'no data')} | | | | |")
            continue
        ratios = r.get("swarm_over_peer_steps_per_s", {})
        lines.append(
            f"| {r['label']} | {_med(r['us_per_step'])} | {_iqr(r['us_per_step'])} "
            f"| {_med(r['steps_per_s'])} | {_ratio(ratios.get('swarm_physics_random'))} "
            f"| {_ratio(ratios.get('swarm_physics_small'))} |"
        )
    sc = report["scaling"]
    lines += [
        "",
        "## Scaling (ideal dynamics, small command; course widened at the default density)",
        "",
        "| N | obstacles | env µs/step | env µs/robot | floor+sensing µs/step "
        "| floor+sensing µs/robot | env ÷ floor+sensing |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for n, row in sc["rows"].items():
        env, floor = row["env"], row["floor_sensing"]
        lines.append(
            f"| {n} | {row.get('obstacles', '–')} "
            f"| {_med(env.get('us_per_step')) if 'us_per_step' in env else env.get('error')} "
            f"| {_fmt(row.get('env_us_per_robot'))} "
            f"| {_med(floor.get('us_per_step')) if 'us_per_step' in floor else floor.get('error')}"
            f" | {_fmt(row.get('floor_sensing_us_per_robot'))} "
            f"| {_ratio(row.get('env_over_floor_sensing'))} |"
        )
    g = sc["per_robot_growth"]
    if g:
        lines += ["", f"Per-robot cost growth N={g['from_n']}→{g['to_n']}: env "
                      f"{_fmt(g.get('env'))}×, floor + sensing {_fmt(g.get('floor_sensing'))}× "
                      "(1× = linear total cost; all-pairs sensing alone grows ~N)."]
    mem = report["memory"]
    lines += ["", "## Memory (fresh process, one default env)", ""]
    if "error" in mem:
        lines.append(f"error: {mem['error']}")
    else:
        lines += [
            "| RSS after an episode | peak RSS | RSS before resets | RSS after resets | resets "
            "| growth per reset (endpoints) | (fit) | µs per reset |",
            "|---:|---:|---:|---:|---:|---:|---:|---:|",
            f"| {_fmt(mem['rss_after_episode_mib'])} MiB "
            f"| {_fmt(mem['peak_rss_after_episode_mib'])} MiB "
            f"| {_fmt(mem['rss_before_resets_mib'])} MiB | {_fmt(mem['rss_after_resets_mib'])} MiB "
            f"| {mem['resets']:,} | {_fmt(mem['growth_bytes_per_reset'])} B "
            f"| {_fmt(mem['slope_bytes_per_reset'])} B | {_fmt(mem['us_per_reset'])} |",
            "",
            f"Resets with given start positions after {mem['warmup_resets']} warm-up resets; "
            "(fit) is the least-squares slope over 11 RSS checkpoints (allocator noise is a few "
            f"MiB); gc-tracked objects {mem['gc_objects_before']:,} → "
            f"{mem['gc_objects_after']:,}.",
        ]
    if "models" in report:
        lines += ["", models_markdown(report["models"]).rstrip("\n")]
    if report.get("scenarios"):
        lines += ["", scenarios_markdown(report["scenarios"]).rstrip("\n")]
    if report.get("safety"):
        from benchmarks.safety_block import safety_markdown

        lines += ["", safety_markdown(report["safety"]).rstrip("\n")]
    if report.get("batched"):
        from benchmarks.batched_block import batched_markdown

        lines += ["", batched_markdown(report["batched"]).rstrip("\n")]
    rs = report["reset"]
    if "sampled_us" in rs:
        lines += ["", f"`env.reset(seed)` with the env's start sampler: {_med(rs['sampled_us'])} "
                      f"µs; with given positions: {_med(rs['given_positions_us'])} µs."]
    return "\n".join(lines) + "\n"


# --- entry point ----------------------------------------------------------------------------
def run_benchmark(settings: Settings, out_dir: Path, command: str = "",
                  log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run every section, write ``step_rate.json`` and ``step_rate.md``; returns the report."""
    out_dir.mkdir(parents=True, exist_ok=True)
    warnings.filterwarnings("ignore", category=UserWarning)
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    t_start = _perf()
    machine = machine_info()
    log(f"sampling {settings.start_pool} start positions")
    starts = default_start_positions(settings.start_pool)
    log("main block (swarm_env, DVC, floor, peers), interleaved")
    variants = main_variants(settings, starts)
    run_interleaved(variants, settings, log)
    log("scaling block, interleaved")
    scaling = scaling_variants(settings)
    run_interleaved(scaling, settings, log)
    log("robot models block, interleaved")
    model_loops = models_variants(settings, starts)
    run_interleaved(model_loops, settings, log)
    models = models_section({v.name: v.result() for v in model_loops})
    log("scenarios block, interleaved")
    scenario_loops = scenario_variants(settings, starts)
    run_interleaved(scenario_loops, settings, log)
    scenarios = scenarios_section({v.name: v.result() for v in scenario_loops})
    log("safety block, interleaved")
    from benchmarks.safety_block import safety_markdown, safety_section, safety_variants

    safety_loops = safety_variants(settings, starts)
    run_interleaved(safety_loops, settings, log)
    safety = safety_section({v.name: v.result() for v in safety_loops})
    from benchmarks.batched_block import batched_markdown, batched_section, batched_variants

    batched: dict[str, Any] = {}
    if not settings.quick:  # --quick keeps the suite's smoke run short; --batched-only --quick
        log("batched block (batched env, single env, VMAS), interleaved")
        batched_loops = batched_variants(settings, starts)
        run_interleaved(batched_loops, settings, log)
        batched = batched_section({v.name: v.result() for v in batched_loops})
    res = {v.name: v.result() for v in variants + scaling}
    log("reset cost")
    reset = reset_section(settings, starts)
    log(f"memory: {settings.memory_resets:,} resets in a fresh process")
    memory = memory_section(settings)
    machine["loadavg_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    main_res = {k: v for k, v in res.items() if v["group"] != "scaling"}
    report: dict[str, Any] = {
        "command": command or "python -m benchmarks.step_rate",
        "machine": machine,
        "settings": {**settings.__dict__, "small_command_m_per_s": list(SMALL_COMMAND)},
        "variants": main_res,
        "step_rate": {k: v for k, v in main_res.items() if v["group"] == "step_rate"},
        "dvc": {k: v for k, v in main_res.items() if v["group"] == "dvc"},
        "floor": {k: v for k, v in main_res.items() if v["group"] == "floor"},
        "ratios": ratios_section(main_res),
        "peers": peers_section(main_res),
        "scaling": scaling_section({k: v for k, v in res.items() if v["group"] == "scaling"},
                                   settings.scaling_n),
        "memory": memory,
        "reset": reset,
        "models": models,
        "scenarios": scenarios,
        "safety": safety,
        "batched": batched,
    }
    if batched:
        (out_dir / "batched.json").write_text(json.dumps({"command": report["command"],
                                                          "machine": machine,
                                                          "batched": batched}, indent=1))
        (out_dir / "batched.md").write_text(f"`{report['command']}`\n\n"
                                            + batched_markdown(batched))
    if settings.profile:
        log("profiling the default env loop")
        text = profile_default_loop(out_dir, 400 if settings.quick else 3000)
        report["profile"] = "step_profile.txt" if text else "skipped: pyinstrument missing"
    report["wall_seconds"] = _perf() - t_start
    (out_dir / "step_rate.json").write_text(json.dumps(report, indent=1))
    (out_dir / "safety.json").write_text(json.dumps(
        {"command": report["command"], "machine": machine, "settings": settings.__dict__,
         "safety": safety}, indent=1))
    (out_dir / "safety.md").write_text(f"`{report['command']}` (the safety block) — "
                                       f"{machine['date']}, {settings.repeats} interleaved "
                                       "rounds.\n\n" + safety_markdown(safety))
    markdown = render_markdown(report)
    (out_dir / "step_rate.md").write_text(markdown)
    return report


def build_parser() -> argparse.ArgumentParser:
    """The command-line options."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.step_rate",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("results/bench"),
                   help="output directory (default results/bench)")
    p.add_argument("--quick", action="store_true", help="small run for tests (< 60 s)")
    p.add_argument("--repeats", type=int, default=None,
                   help="interleaved rounds (default 7, --quick 3)")
    p.add_argument("--profile", action="store_true",
                   help="also write a pyinstrument profile of the default env loop")
    alone = p.add_mutually_exclusive_group()  # one block alone, or every block
    alone.add_argument("--models-only", action="store_true",
                       help="only the robot-model block (writes models.json and models.md)")
    alone.add_argument("--scenarios-only", action="store_true",
                       help="only the scenario block (writes scenarios.json and scenarios.md)")
    alone.add_argument("--safety-only", action="store_true",
                       help="only the safety block (writes safety.json and safety.md)")
    alone.add_argument("--batched-only", action="store_true",
                       help="only the batched block (writes batched.json and batched.md)")
    p.add_argument("--memory-child", type=int, default=None, help=argparse.SUPPRESS)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.repeats is not None and args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    if args.memory_child is not None:
        print(json.dumps(memory_child(args.memory_child)))
        return 0
    settings = Settings.make(args.quick, args.repeats, args.profile)
    command = "python -m benchmarks.step_rate " + " ".join(
        sys.argv[1:] if argv is None else list(argv))
    from benchmarks.batched_block import batched_markdown, batched_section, batched_variants

    blocks = {"batched": (args.batched_only, batched_variants, batched_section,
                          batched_markdown),
              "scenarios": (args.scenarios_only, scenario_variants, scenarios_section,
                            scenarios_markdown),
              "models": (args.models_only, models_variants, models_section, models_markdown)}
    if args.safety_only:
        from benchmarks.safety_block import safety_markdown, safety_section, safety_variants

        blocks["safety"] = (True, safety_variants, safety_section, safety_markdown)
    for name, (only, variants_of, section_of, markdown_of) in blocks.items():
        if only:
            report = run_block(settings, args.out, name, variants_of, section_of, markdown_of,
                               command.strip(),
                               log=lambda s: print(s, file=sys.stderr, flush=True))
            print(markdown_of(report[name]), end="")
            return 0
    report = run_benchmark(settings, args.out, command.strip(),
                           log=lambda s: print(s, file=sys.stderr, flush=True))
    print(render_markdown(report), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
