"""The batched block of ``benchmarks.step_rate``: robot-steps/s of the batched env beside the
single env and VMAS, measured in the same run.

``python -m benchmarks.step_rate --batched-only`` runs this block alone (writes
``results/bench/batched.json`` and ``batched.md``); the default run includes it. Every loop
steps B swarms of 6 robots with random actions drawn beforehand (uniform in the action space)
on one core, interleaved in rounds with :func:`benchmarks.step_rate.run_interleaved`:

===========================  =====================================================================
loop                         what is timed
===========================  =====================================================================
``batched_B{B}``             :class:`~swarm_env.vector.BatchedSwarmEnv` (B envs, the default
                             course, ``dynamics`` ideal: the kinematic model) ``step`` only;
                             finished envs restart between steps from the start-position pool,
                             untimed (as the single env's loop does)
``batched_physics_B256``     the same, holonomic model (``dynamics="physics"``), B = 256
``batched_small_B256``       the same (ideal), B = 256, every robot commanding step_rate's
                             ``SMALL_COMMAND`` (nothing collides: every robot is scanned every
                             step — random actions disable most robots within a few steps,
                             and a disabled robot is not scanned)
``single``                   the single env (``swarm_env.parallel_env(dynamics="ideal")``),
                             PettingZoo dict actions, ``step`` only (step_rate's loop)
``vmas_B{B}``                VMAS ``navigation`` with 6 agents, B envs on CPU, torch on one
                             thread, ``step`` only; finished envs restart untimed
===========================  =====================================================================

Robot-steps count every robot slot of every env each step (B × 6), for ours and VMAS's alike.
The ratio to VMAS is taken per round at the same B (median of rounds). Goals (issue 15):
≥ 10× VMAS at B = 256, ≥ 1,000,000 robot-steps/s at B = 256 (kinematic model).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmarks.step_rate import (
    SMALL_COMMAND,
    ParallelLoop,
    Settings,
    Variant,
    _fmt,
    _perf,
    _swarm_factory,
    per_round_ratio,
    summarize,
)

BATCH_SIZES = (1, 32, 256, 1024)
QUICK_BATCH_SIZES = (1, 32)  # --quick (the test suite's run): small batches only
N_AGENTS = 6
GOAL_B = 256
GOAL_VMAS_RATIO = 10.0
GOAL_ROBOT_STEPS = 1_000_000
_POOL = 16  # pre-drawn action sets per loop


class BatchedLoop(Variant):
    """B swarms in one :class:`~swarm_env.vector.BatchedSwarmEnv`, random actions."""

    def __init__(self, num_envs: int, starts: list[np.ndarray], dynamics: str = "ideal",
                 name: str | None = None, command: tuple[float, float] | None = None) -> None:
        super().__init__(name=name or f"batched_B{num_envs}", group="batched",
                         label=f"swarm_env batched, B = {num_envs}, {dynamics}")
        self.num_envs, self.starts, self.dynamics = num_envs, starts, dynamics
        self.meta = {"num_envs": num_envs, "robots": num_envs * N_AGENTS, "dynamics": dynamics}
        self.command = command
        if command is not None:
            self.label += f", fixed command {command}"
        self.episodes = 0

    def setup(self) -> None:
        from swarm_env.vector import BatchedSwarmEnv

        b = self.num_envs
        self.env = BatchedSwarmEnv(b, autoreset_mode="disabled", dynamics=self.dynamics)
        if not self.env.fast:
            raise RuntimeError(f"not on the fast path: {self.env.fallback_reason}")
        space = self.env.single_action_space
        rng = np.random.default_rng(12345)
        self.pool = [rng.uniform(space.low, space.high, (b, N_AGENTS, 2)).astype(np.float32)
                     for _ in range(_POOL)]
        if self.command is not None:
            self.pool = [np.broadcast_to(np.asarray(self.command, dtype=np.float32),
                                         (b, N_AGENTS, 2)).copy()]
        self._t = 0
        self._reset(np.ones(b, dtype=bool))

    def _reset(self, mask: np.ndarray) -> None:
        k = len(self.starts)
        positions = np.stack([self.starts[(self.episodes + j) % k]
                              for j in range(self.num_envs)])
        self.env.reset(seed=self.episodes, options={"positions": positions,
                                                    "reset_mask": mask})
        self.episodes += int(mask.sum())

    def run(self, steps: int) -> dict[str, float]:
        env, total = self.env, 0.0
        for _ in range(steps):
            actions = self.pool[self._t % len(self.pool)]
            self._t += 1
            t0 = _perf()
            _, _, _, _, info = env.step(actions)
            total += _perf() - t0
            over = ~info["live"].any(axis=1)
            if over.any():
                self._reset(over)
        return {"seconds": total, "steps": steps}


class VmasLoop(Variant):
    """VMAS ``navigation`` (6 agents), B envs on CPU, torch on one thread, random actions."""

    def __init__(self, num_envs: int) -> None:
        super().__init__(name=f"vmas_B{num_envs}", group="batched",
                         label=f"VMAS navigation (6 agents), B = {num_envs}, CPU")
        self.num_envs = num_envs
        self.meta = {"num_envs": num_envs, "robots": num_envs * N_AGENTS}

    def setup(self) -> None:
        import torch
        import vmas

        torch.set_num_threads(1)
        self.torch = torch
        self.env = vmas.make_env("navigation", num_envs=self.num_envs, device="cpu",
                                 continuous_actions=True, seed=0, n_agents=N_AGENTS)
        self.env.reset()
        self.pool = [[self.env.get_random_action(a) for a in self.env.agents]
                     for _ in range(_POOL)]
        self._t = 0
        self.meta["vmas_version"] = getattr(vmas, "__version__", None)

    def run(self, steps: int) -> dict[str, float]:
        env, total = self.env, 0.0
        for _ in range(steps):
            actions = self.pool[self._t % _POOL]
            self._t += 1
            t0 = _perf()
            _, _, dones, _ = env.step(actions)
            total += _perf() - t0
            if bool(dones.any()):
                for i in self.torch.nonzero(dones).flatten().tolist():
                    env.reset_at(i)
        return {"seconds": total, "steps": steps}


def vmas_available() -> str | None:
    """None if VMAS and torch import, else why the VMAS loops are skipped."""
    try:
        import torch  # noqa: F401
        import vmas  # noqa: F401
    except Exception as exc:
        return f"skipped: {type(exc).__name__}: {exc} (install the `bench` extra)"
    return None


def batched_variants(settings: Settings, starts: list[np.ndarray]) -> list[Variant]:
    """Ours at every B, the physics mode at B = 256, the single env, VMAS at every B."""
    sizes = QUICK_BATCH_SIZES if settings.quick else BATCH_SIZES
    out: list[Variant] = [BatchedLoop(b, starts) for b in sizes]
    if not settings.quick:
        out.append(BatchedLoop(GOAL_B, starts, dynamics="physics",
                               name=f"batched_physics_B{GOAL_B}"))
        out.append(BatchedLoop(GOAL_B, starts, name=f"batched_small_B{GOAL_B}",
                               command=SMALL_COMMAND))
    out.append(ParallelLoop("single", "batched", _swarm_factory(dynamics="ideal"),
                            start_positions=starts, label="swarm_env single env, ideal"))
    reason = vmas_available()
    for b in sizes:
        v = VmasLoop(b)
        if reason is not None:
            v.error = reason
        out.append(v)
    return out


def _robot_rate(result: dict[str, Any], robots: int) -> list[float]:
    return [robots * 1e6 / us for us in result.get("us_per_step_rounds", [])]


def batched_section(res: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Robot-steps/s per loop, the per-round ratios to VMAS and to the single env, the goals."""
    single = _robot_rate(res.get("single", {}), N_AGENTS)
    rows = []
    sizes = sorted(int(k[len("batched_B"):]) for k in res if k.startswith("batched_B"))
    for b in sizes:
        ours = res[f"batched_B{b}"]
        vm = res.get(f"vmas_B{b}", {})
        ours_rate = _robot_rate(ours, b * N_AGENTS)
        vmas_rate = _robot_rate(vm, b * N_AGENTS)
        rows.append({
            "num_envs": b,
            "robot_steps_per_s": summarize(ours_rate),
            "us_per_step": ours.get("us_per_step"),
            "error": ours.get("error"),
            "vmas_robot_steps_per_s": summarize(vmas_rate),
            "vmas_error": vm.get("error"),
            "ratio_to_vmas": per_round_ratio(ours_rate, vmas_rate),
            "ratio_to_single": per_round_ratio(ours_rate, single),
        })
    physics = res.get(f"batched_physics_B{GOAL_B}", {})
    small = res.get(f"batched_small_B{GOAL_B}", {})
    small_rate = _robot_rate(small, GOAL_B * N_AGENTS)
    goal_row = next((r for r in rows if r["num_envs"] == GOAL_B), None)
    goals: dict[str, Any] = {}
    if goal_row is not None:
        vr = goal_row["ratio_to_vmas"].get("median")
        rate = goal_row["robot_steps_per_s"].get("median")
        goals = {
            "vmas_ratio_at_256": vr, "vmas_ratio_goal": GOAL_VMAS_RATIO,
            "vmas_ratio_met": None if vr is None else vr >= GOAL_VMAS_RATIO,
            "robot_steps_at_256": rate, "robot_steps_goal": GOAL_ROBOT_STEPS,
            "robot_steps_met": None if rate is None else rate >= GOAL_ROBOT_STEPS,
        }
    return {"rows": rows, "single_robot_steps_per_s": summarize(single),
            "physics_B256_robot_steps_per_s": summarize(_robot_rate(physics,
                                                                    GOAL_B * N_AGENTS)),
            "physics_error": physics.get("error"),
            "small_B256_robot_steps_per_s": summarize(small_rate),
            "small_B256_ratio_to_vmas": per_round_ratio(
                small_rate, _robot_rate(res.get(f"vmas_B{GOAL_B}", {}), GOAL_B * N_AGENTS)),
            "goals": goals}


def _rate(s: dict[str, Any] | None) -> str:
    if not s or "median" not in s:
        return "–"
    return f"{s['median']:,.0f}"


def _iqr_rate(s: dict[str, Any] | None) -> str:
    if not s or "median" not in s:
        return ""
    return f"{s['q25']:,.0f}–{s['q75']:,.0f}"


def _x(s: dict[str, Any] | None) -> str:
    if not s or "median" not in s:
        return "–"
    return f"{_fmt(s['median'], 3)}× ({_fmt(s['min'], 3)}–{_fmt(s['max'], 3)})"


def batched_markdown(section: dict[str, Any]) -> str:
    """The table of :func:`batched_section` and the goals."""
    lines = ["## Batched env beside VMAS (random actions, 6 robots per env, one core)", "",
             "| B | ours robot-steps/s | IQR | VMAS robot-steps/s | ours ÷ VMAS (min–max "
             "of rounds) | ours ÷ single env |", "|---:|---:|---:|---:|---:|---:|"]
    for r in section["rows"]:
        if r["error"]:
            lines.append(f"| {r['num_envs']} | error: {r['error']} | | | | |")
            continue
        vm = _rate(r["vmas_robot_steps_per_s"]) if not r["vmas_error"] else r["vmas_error"]
        lines.append(f"| {r['num_envs']} | {_rate(r['robot_steps_per_s'])} | "
                     f"{_iqr_rate(r['robot_steps_per_s'])} | {vm} | {_x(r['ratio_to_vmas'])} | "
                     f"{_x(r['ratio_to_single'])} |")
    lines += ["", f"Single env (PettingZoo dicts, ideal): "
                  f"{_rate(section['single_robot_steps_per_s'])} robot-steps/s. Batched, "
                  f"physics mode (holonomic model), B = {GOAL_B}: "
                  f"{_rate(section['physics_B256_robot_steps_per_s'])} robot-steps/s. "
                  f"Batched, B = {GOAL_B}, the small command (nothing collides, every robot "
                  f"scanned every step): {_rate(section.get('small_B256_robot_steps_per_s'))} "
                  f"robot-steps/s, {_x(section.get('small_B256_ratio_to_vmas'))} VMAS. With "
                  "random actions most robots collide within a few steps, and a disabled "
                  "robot is not scanned (its observation row is zeros)."]
    g = section.get("goals") or {}
    if g:
        verdict = {True: "met", False: "**not met**", None: "not measured"}
        rate = g["robot_steps_at_256"]
        lines += ["", f"Goals at B = {GOAL_B}: ≥ {GOAL_VMAS_RATIO:g}× VMAS — "
                      f"{_fmt(g['vmas_ratio_at_256'], 3)}×, {verdict[g['vmas_ratio_met']]}; "
                      f"≥ {GOAL_ROBOT_STEPS:,} robot-steps/s (kinematic) — "
                      f"{_rate({'median': rate}) if rate else '–'}, "
                      f"{verdict[g['robot_steps_met']]}."]
    return "\n".join(lines) + "\n"
