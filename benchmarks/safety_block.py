"""The safety block of ``benchmarks.step_rate``: what collision-free control costs per step.

``python -m benchmarks.step_rate --safety-only [--quick] [--out DIR]`` runs it alone (writes
``DIR/safety.json`` and ``DIR/safety.md``); the default run includes it. Two measurements, both
on the default course with 6 robots, in both dynamics, interleaved with the rest of the block:

=================  ===========================================================================
``shield``         :class:`~swarm_env.wrappers.SafetyShield`'s own cost per step: the shielded
                   env stepped with pre-sampled random actions (most robots scaled, the worst
                   case) and with DVC's commands (most robots untouched); per round the time of
                   ``shield.step`` minus the time of the inner ``env.step`` it calls (less the
                   shield's command filter that runs inside that step), on the very same steps
                   (so the episodes and the env's work are identical on both sides), against
                   the issue's budget of 10 µs per step (:data:`SHIELD_BUDGET_US`)
``replay``         the same cost without any timer inside the loop
                   (:class:`ShieldReplayLoop`): the shielded env replaying recorded actions
                   against the bare env replaying the commands the shield sent (random
                   actions, DVC's commands, and the commands of the committed PPO model
                   trained behind the shield, ``baselines.safety.PPO_SHIELD_MODEL``,
                   through its VelocityBounds), whole loops on the CPU clock, the difference
                   per step, split into the wrapper and the env's hook, the rule (the command
                   filter) and the per-robot reports by two more shielded envs (one reporting
                   nothing, one neither scaling nor reporting)
``dvc_safe``       the whole control loop (stacking the observations, the policy, ``env.step``)
                   of ``adapted_rpso_dvc_safe`` per round ÷ the same loop of ``adapted_rpso_dvc``
                   (:func:`~benchmarks.step_rate.ratio_section`), on the default env and on the
                   env with the sensor's robot field (``robot_ranges=True``, the rule that gives
                   static bodies the whole gap), against the budget of 1.2× (:data:`SAFE_BUDGET`)
                   (``--quick``: physics only)
=================  ===========================================================================

Both are timed on two clocks: wall time (``perf_counter``, the rest of ``step_rate``'s) and
this thread's CPU time (``time.thread_time``), which the load of other processes on a shared
machine does not stretch; the budgets are checked on CPU time. The inner ``env.step`` is timed
through a closure on the env instance; the closure and its timer calls (~0.5 µs each:
``thread_time`` is a system call) fall on the shield's side, so that column overstates the
overhead, never understates it; the replay column has no such term (and no subtracted
constant), but carries the noise of two whole loops' difference.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from benchmarks.step_rate import (
    DVCLoop,
    ParallelLoop,
    Settings,
    Variant,
    _fmt,
    _iqr,
    _med,
    _perf,
    _swarm_factory,
    per_round_ratio,
    ratio_markdown,
    ratio_section,
    summarize,
)

__all__ = ["SAFE_BUDGET", "SHIELD_BUDGET_US", "safety_markdown", "safety_section",
           "safety_variants"]

SHIELD_BUDGET_US = 10.0  # issue 13: the shield adds at most 10 µs per step for 6 robots
SAFE_BUDGET = 1.2  # issue 13: DVC-safe costs at most 1.2x DVC per step
REPLAY_EPISODES = 2  # recorded episodes the replay measurement cycles through
REPLAY_BLOCK = 50  # steps per timed block of the replay (the two sides alternate block by block)
MODES = ("ideal", "physics")
REPLAY_ACTIONS = ("random", "dvc", "ppo")  # the replay's action sources
IN_LOOP_ACTIONS = ("random", "dvc")  # the in-loop timed ones (ShieldRandomLoop, ShieldDVCLoop)


def _shielded(**kw: Any) -> Callable[[], Any]:
    def make() -> Any:
        import swarm_env
        from swarm_env.wrappers import SafetyShield

        return SafetyShield(swarm_env.parallel_env(**kw))

    return make


def _ppo(mode: str) -> Callable[[], tuple[Any, Any]]:
    """The committed shield-trained PPO model's env (its shield in the loop) and policy."""
    def load() -> tuple[Any, Any]:
        from agents.policy import load_model_case
        from baselines.safety import PPO_SHIELD_MODEL

        return load_model_case(PPO_SHIELD_MODEL, {"dynamics": mode}, shield=True)

    return load


class _PoolPolicy:
    """The policy interface over pre-sampled action dicts: each call returns the next dict's
    actions of the env's live agents, in order, the pool cycling across episodes."""

    def __init__(self, env: Any, pool: Sequence[dict[str, np.ndarray]]) -> None:
        self.env, self.pool, self.calls = env, pool, 0

    def reset(self, seed: int | None = None) -> None:
        """Nothing to re-seed: the pool was sampled beforehand."""

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        actions = self.pool[self.calls % len(self.pool)]
        self.calls += 1
        return np.stack([actions[a] for a in self.env.agents])


_cpu = time.thread_time  # this thread's CPU seconds: not stretched by other processes' load


def _time_inner(shield: Any) -> list[float]:
    """Wrap the inner env's ``step`` (an instance attribute) so its wall and CPU seconds
    accumulate in the returned list ``[wall, cpu]`` — less the time of the shield's own work
    that runs inside it (``SafetyShield._filter``, the env's command filter for the call),
    which stays on the shield's side with its timer calls."""
    inner = shield.env
    step = inner.step
    scale = shield._filter
    spent = [0.0, 0.0, 0]  # wall, CPU, filter calls (each step must make one)

    def timed(actions: Any) -> Any:
        c0 = _cpu()
        t0 = _perf()
        out = step(actions)
        spent[0] += _perf() - t0
        spent[1] += _cpu() - c0
        return out

    def timed_scale(commands: Any) -> Any:  # the shield's work inside env.step
        c0 = _cpu()
        t0 = _perf()
        out = scale(commands)
        spent[0] -= _perf() - t0
        spent[1] -= _cpu() - c0
        spent[2] += 1
        return out

    inner.step = timed
    shield._filter = timed_scale
    return spent


class _ShieldTimes:
    """Both clocks around ``shield.step``, the inner env.step's alongside (``_time_inner``)."""

    def _timed_step(self, env: Any, actions: Any, acc: list[float]) -> Any:
        c0 = _cpu()
        t0 = _perf()
        out = env.step(actions)
        acc[0] += _perf() - t0
        acc[1] += _cpu() - c0
        return out

    def _inner_since(self, before: list[float], steps: int) -> list[float]:
        """The inner env.step's seconds since ``before``; RuntimeError unless the shield's
        filter ran (and was timed) once per step."""
        if self.inner[2] - before[2] != steps:
            raise RuntimeError(f"{self.name}: the shield's command filter ran "
                               f"{self.inner[2] - before[2]} times in {steps} steps")
        return [self.inner[0] - before[0], self.inner[1] - before[1]]

    @staticmethod
    def _times(steps: int, outer: list[float], inner: list[float]) -> dict[str, float]:
        return {"seconds": outer[0], "steps": steps, "env_seconds": inner[0],
                "shield_seconds": outer[0] - inner[0], "cpu_seconds": outer[1],
                "env_cpu_seconds": inner[1], "shield_cpu_seconds": outer[1] - inner[1]}


class ShieldRandomLoop(ParallelLoop, _ShieldTimes):
    """The shielded env with pre-sampled random actions: shield.step and its inner env.step."""

    def setup(self) -> None:
        super().setup()
        self.inner = _time_inner(self.env)

    def run(self, steps: int) -> dict[str, float]:
        env, pool = self.env, self.pool
        before = list(self.inner)
        outer = [0.0, 0.0]
        for _ in range(steps):
            actions = pool[self._t % len(pool)]
            self._t += 1
            if len(env.agents) != self.n_agents:
                actions = {a: actions[a] for a in env.agents}
            self._timed_step(env, actions, outer)
            if self.stats.step(not env.agents):
                self._reset()
        self.meta.update(self.stats.meta())
        return self._times(steps, outer, self._inner_since(before, steps))


class ShieldDVCLoop(DVCLoop, _ShieldTimes):
    """The shielded env driven by DVC: shield.step and its inner env.step."""

    def setup(self) -> None:
        super().setup()
        self.inner = _time_inner(self.env)

    def run(self, steps: int) -> dict[str, float]:
        env, policy = self.env, self.policy
        before = list(self.inner)
        outer = [0.0, 0.0]
        for _ in range(steps):
            agents = env.agents
            commands = policy(np.stack([self.obs[a] for a in agents]))
            actions = {a: commands[i] for i, a in enumerate(agents)}
            self.obs = self._timed_step(env, actions, outer)[0]
            if self.stats.step(not env.agents):
                self._reset()
        self.meta.update(self.stats.meta())
        return self._times(steps, outer, self._inner_since(before, steps))


class ShieldReplayLoop(Variant):
    """The shield's cost without per-step timers: whole loops of the shielded env replaying
    recorded actions against the bare env replaying the commands the shield sent.

    ``setup`` runs :data:`REPLAY_EPISODES` shielded episodes (random actions from a pool, or
    DVC's commands) and records, per step, the actions given and the commands the shield
    passed to the env (copies of the very values and types); it then checks that the bare env
    replaying the sent commands ends every episode exactly where the shielded run did. ``run``
    times ``steps`` steps of each on this thread's CPU clock in lockstep blocks of
    :data:`REPLAY_BLOCK` steps (the sides' order rotating), so no timer call falls inside a
    step; ``shield_seconds`` is the difference: the shield's whole cost (its Python and kernel
    work, its method call) on identical episodes. Two more sides split it: a shield whose
    reports are switched off (its ``_report`` a no-op; the same commands) replays the given
    actions, and a shield that neither scales nor reports (its command filter the identity,
    so the env runs exactly the bare env's episode) replays the sent commands.
    ``reports_seconds`` is the full shield's time less the first's (the reports' share),
    ``rule_seconds`` the first's less the second's (the filter: its Python and the compiled
    rule), ``hook_seconds`` the second's less the bare env's (the wrapper's step and the env's
    filter hook).
    """

    def __init__(self, name: str, group: str, make_env: Callable[[], Any], *, actions: str,
                 start_positions: Sequence[np.ndarray], label: str = "",
                 model: Callable[[], tuple[Any, Any]] | None = None) -> None:
        super().__init__(name=name, group=group, label=label)
        if actions not in REPLAY_ACTIONS or (actions == "ppo") != (model is not None):
            raise ValueError(f"actions must be one of {REPLAY_ACTIONS} (a model for 'ppo' "
                             f"only), got {actions!r} with model={model!r}")
        self.make_env, self.actions, self.start_positions = make_env, actions, start_positions
        self.model = model
        self._episode = self._block = 0

    def _recorder(self) -> tuple[Any, Callable[[Any], Any], Callable[[Any], Any], list[dict]]:
        """``(shield, reset, step, given)``: the shield the recorded episodes run through,
        reset(kw) -> observations and step(observations) -> observations of the loop that
        drives it, and the list each shield step appends the actions it was given to (copies,
        as they arrive). For ``"ppo"`` the loop is the trained model's own (its VelocityBounds
        around the shield, ``agents.policy.load_model_case``); else the shield itself, driven
        by DVC or by the pool of random actions."""
        from swarm_env.wrappers import SafetyShield

        if self.model is not None:
            outer, policy = self.model()
        else:
            from baselines.cases import make_policy
            from benchmarks.step_rate import _pool_of_actions

            outer = self.make_env()
            policy = make_policy("adapted_rpso_dvc", outer.unwrapped) if self.actions == "dvc" \
                else _PoolPolicy(outer, _pool_of_actions(outer, list(outer.possible_agents),
                                                         512, seed=12345))
        shield = outer
        while not isinstance(shield, SafetyShield):
            shield = shield.env
        given: list[dict] = []
        inner_step = shield.step

        def capture(actions: Any) -> Any:  # what reaches the shield, as it arrives
            given.append({a: np.array(v, copy=True) for a, v in actions.items()})
            return inner_step(actions)

        shield.step = capture

        def reset(kw: dict[str, Any]) -> Any:
            obs = outer.reset(**kw)[0]
            policy.reset(kw["seed"])
            return obs

        def step(obs: Any) -> Any:
            live = outer.agents
            out = policy(np.stack([obs[a] for a in live]))
            return outer.step({a: out[i] for i, a in enumerate(live)})[0]

        return shield, reset, step, given

    def setup(self) -> None:
        from swarm_env.wrappers import FLAG, SAFE_X, SAFE_Y

        shielded, bare = self.make_env(), self.make_env().unwrapped
        unreported = self.make_env()
        unreported.reports = False  # the same commands, no reports
        hooked = self.make_env()  # the wrapper and the env's hook, no rule and no reports
        hooked.reports = False
        hooked._filter = lambda commands: commands
        record, reset, step, given_log = self._recorder()
        sent_log: list[dict[str, Any]] = []
        self.episodes: list[tuple[dict[str, Any], list[dict], list[dict]]] = []
        for k in range(REPLAY_EPISODES):
            kw = {"seed": k, "options": {"positions": self.start_positions[
                k % len(self.start_positions)]}}
            obs = reset(kw)
            given_log.clear()
            sent_log.clear()
            while record.agents:
                live = record.agents
                obs = step(obs)
                actions = given_log[-1]
                # what the robots were sent: the kernel's float64 command where it scaled
                # (rows in the live agents' order), the given action elsewhere; each an array
                # as the given ones are (the env parses a list ~0.2 µs slower than an array,
                # which would have stretched the bare side and hidden that much of the cost)
                rows = record._out
                sent_log.append({a: rows[j, SAFE_X:SAFE_Y + 1].copy() if rows[j, FLAG] != 0.0
                                 else actions[a].copy() for j, a in enumerate(live)})
            given = list(given_log)
            end = record.unwrapped.swarm_metrics()
            bare.reset(**kw)
            same = True
            for sent in sent_log:
                if set(sent) != set(bare.agents):  # a robot lost or kept that the run did not
                    same = False
                    break
                bare.step(sent)
            if not same or bare.agents or bare.swarm_metrics() != end:
                raise RuntimeError(f"{self.name}: the bare env replaying the sent commands "
                                   f"left episode {k} elsewhere ({bare.swarm_metrics()} vs {end})")
            # the shield without reports on the given actions, and the hook alone on the sent
            # commands: each the same episode, and no report
            for env, actions, what in ((unreported, given, "the shield without reports"),
                                       (hooked, sent_log, "the shield without rule and reports")):
                env.reset(**kw)
                for step_actions in actions:
                    infos = env.step(step_actions)[4]
                if env.agents or any("safety_shield" in i for i in infos.values()) \
                        or env.unwrapped.swarm_metrics() != end:
                    raise RuntimeError(f"{self.name}: {what} left episode {k} elsewhere, or "
                                       "reported")
            self.episodes.append((kw, given, list(sent_log)))
        self.shielded, self.bare, self.unreported, self.hooked = shielded, bare, unreported, hooked
        self.meta["replay_episodes"] = len(self.episodes)
        self.meta["replay_steps"] = sum(len(g) for _, g, _ in self.episodes)

    def run(self, steps: int) -> dict[str, float]:
        """``steps`` steps of the four replays in lockstep, in blocks of :data:`REPLAY_BLOCK`
        steps, the sides' order rotating block by block (so load that comes and goes falls
        on all alike); each block timed as a whole (resets untimed)."""
        # shielded, bare, shielded without reports, the wrapper and hook alone
        envs = (self.shielded, self.bare, self.unreported, self.hooked)
        spent = [0.0] * len(envs)
        done = 0
        while done < steps:
            kw, given, sent = self.episodes[self._episode % len(self.episodes)]
            self._episode += 1
            for env in envs:
                env.reset(**kw)
            n = min(len(given), steps - done)
            sides = tuple(zip(range(len(envs)), (env.step for env in envs),
                              (given, sent, given, sent), strict=True))
            for start in range(0, n, REPLAY_BLOCK):
                stop = min(start + REPLAY_BLOCK, n)
                self._block += 1
                first = self._block % len(sides)
                for side, step, actions in sides[first:] + sides[:first]:
                    c0 = _cpu()
                    for t in range(start, stop):
                        step(actions[t])
                    spent[side] += _cpu() - c0
            done += n
        return {"seconds": spent[0], "steps": steps, "bare_seconds": spent[1],
                "shield_seconds": spent[0] - spent[1], "reports_seconds": spent[0] - spent[2],
                "rule_seconds": spent[2] - spent[3], "hook_seconds": spent[3] - spent[1]}


class CaseLoop(DVCLoop):
    """A scripted case (``adapted_rpso_dvc`` or ``adapted_rpso_dvc_safe``) in full episodes;
    ``seconds`` is the whole loop's CPU time (observations stacked, policy, env.step),
    ``wall_seconds`` its wall time, ``policy_seconds`` the policy's CPU time."""

    def __init__(self, name: str, group: str, make_env: Callable[[], Any], *, case: str,
                 start_positions: Sequence[np.ndarray], label: str = "") -> None:
        super().__init__(name, group, make_env, start_positions=start_positions, label=label)
        self.case = case

    def setup(self) -> None:
        from baselines.cases import make_policy

        self.env = self.make_env()
        self.policy = make_policy(self.case, self.env)
        self._reset()

    def run(self, steps: int) -> dict[str, float]:
        env, policy = self.env, self.policy
        cpu = wall = pol = 0.0
        for _ in range(steps):
            c0 = _cpu()
            t0 = _perf()
            agents = env.agents
            batch = np.stack([self.obs[a] for a in agents])
            c1 = _cpu()
            commands = policy(batch)
            c2 = _cpu()
            self.obs = env.step({a: commands[i] for i, a in enumerate(agents)})[0]
            wall += _perf() - t0
            c3 = _cpu()
            cpu += c3 - c0
            pol += c2 - c1
            if self.stats.step(not env.agents):
                self._reset()
        self.meta.update(self.stats.meta())
        return {"seconds": cpu, "steps": steps, "wall_seconds": wall, "policy_seconds": pol}


def safety_variants(settings: Settings, starts: list[np.ndarray]) -> list[Variant]:
    """The shield (random actions, DVC) and DVC / DVC-safe loops, both dynamics (``--quick``:
    physics only, keeping the default run's test fast)."""
    out: list[Variant] = []
    for mode in (("physics",) if settings.quick else MODES):
        out.append(ShieldRandomLoop(f"shield_{mode}_random", "safety", _shielded(dynamics=mode),
                                    start_positions=starts,
                                    label=f"{mode}, shield, random actions"))
        out.append(ShieldDVCLoop(f"shield_{mode}_dvc", "safety", _shielded(dynamics=mode),
                                 start_positions=starts, label=f"{mode}, shield, DVC"))
        for actions in REPLAY_ACTIONS:
            out.append(ShieldReplayLoop(f"replay_{mode}_{actions}", "safety",
                                        _shielded(dynamics=mode), actions=actions,
                                        start_positions=starts,
                                        label=f"{mode}, shield replay, {actions}",
                                        model=_ppo(mode) if actions == "ppo" else None))
        for prefix, case, kw in (("dvc", "adapted_rpso_dvc", {}),
                                 ("dvcsafe", "adapted_rpso_dvc_safe", {}),
                                 ("dvcsaferobots", "adapted_rpso_dvc_safe",
                                  {"robot_ranges": True})):
            out.append(CaseLoop(f"{prefix}_{mode}", "safety",
                                _swarm_factory(dynamics=mode, **kw), case=case,
                                start_positions=starts, label=f"{mode}, {case}"
                                + (" (robot field)" if kw else "")))
    return out


def safety_section(res: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The shield's overhead per step (µs, per round) and DVC-safe ÷ DVC per round."""
    shield: dict[str, Any] = {}
    modes = tuple(m for m in MODES if f"dvc_{m}" in res)
    for mode in modes:
        for actions in REPLAY_ACTIONS:
            if f"shield_{mode}_{actions}" not in res and f"replay_{mode}_{actions}" not in res:
                continue
            r = res.get(f"shield_{mode}_{actions}", {})
            over = r.get("shield_cpu_us_per_step")
            shield[f"{mode}_{actions}"] = {
                "mode": mode, "actions": actions, "error": r.get("error"),
                "step_us": r.get("us_per_step"), "env_us": r.get("env_us_per_step"),
                "overhead_wall_us": r.get("shield_us_per_step"),
                "step_cpu_us": r.get("cpu_us_per_step"), "env_cpu_us": r.get("env_cpu_us_per_step"),
                "overhead_us": over,
                # ÷ the inner env.step of the same rounds: the share of a step, which moves
                # far less with the host's speed than the µs do
                "overhead_fraction": per_round_ratio(
                    r.get("shield_cpu_us_per_step_rounds", []),
                    r.get("env_cpu_us_per_step_rounds", [])),
                "within_budget": (over["median"] <= SHIELD_BUDGET_US
                                  if over and "median" in over else None),
                "mean_episode_steps": r.get("mean_episode_steps"),
            }
            rep = res.get(f"replay_{mode}_{actions}", {})
            rover = rep.get("shield_us_per_step")
            shield[f"{mode}_{actions}"].update({
                "replay_error": rep.get("error"), "replay_step_cpu_us": rep.get("us_per_step"),
                "replay_bare_cpu_us": rep.get("bare_us_per_step"), "replay_overhead_us": rover,
                "replay_overhead_fraction": per_round_ratio(
                    rep.get("shield_us_per_step_rounds", []),
                    rep.get("bare_us_per_step_rounds", [])),
                "replay_reports_us": rep.get("reports_us_per_step"),
                "replay_rule_us": rep.get("rule_us_per_step"),
                "replay_hook_us": rep.get("hook_us_per_step"),
                "replay_within_budget": (rover["median"] <= SHIELD_BUDGET_US
                                         if rover and "median" in rover else None),
            })
    # ratio_section pairs f"{prefix}_{loop}" with f"{base}_{loop}": the loop is the mode
    names = {"dvc": "DVC", "dvcsafe": "DVC-safe (every body half)",
             "dvcsaferobots": "DVC-safe with the robot field (static bodies whole)"}
    ratios = ratio_section(res, names, modes, "dvc", SAFE_BUDGET)
    policy = {k: summarize(v.get("policy_us_per_step_rounds", []))
              for k, v in res.items() if k.startswith("dvc")}
    return {"shield_budget_us": SHIELD_BUDGET_US, "shield": shield, "dvc_safe": ratios,
            "policy_us": policy}


def _share(s: dict[str, Any] | None) -> str:
    """A per-round ratio's median as a percentage (– when there is none)."""
    return f"{100.0 * s['median']:.1f} %" if s and "median" in s else "–"


def safety_markdown(section: dict[str, Any]) -> str:
    """The two tables of :func:`safety_section`."""
    lines = ["## Collision-free control: the shield's overhead (6 robots)", "",
             "CPU µs are this thread's CPU time (`time.thread_time`), which other processes' "
             "load does not stretch; wall µs the usual `perf_counter`. Each timer call (~0.5 µs) "
             "adds to the overhead, never to the inner step.", "",
             "The overhead ÷ the inner step is per round, then the median: the share of a "
             "step the shield adds, which a faster or slower host moves far less than the µs.",
             "",
             "| dynamics | actions | shielded step CPU µs | inner env.step CPU µs | shield "
             "overhead CPU µs (median of rounds) | IQR | overhead ÷ inner step | overhead wall "
             f"µs | within {_fmt(section['shield_budget_us'])} µs (CPU) |",
             "|---|---|---:|---:|---:|---:|---:|---:|---|"]
    for row in section["shield"].values():
        if row["actions"] not in IN_LOOP_ACTIONS:  # replayed only
            continue
        if row["overhead_us"] is None:
            lines.append(f"| {row['mode']} | {row['actions']} | error: {row['error']} "
                         "| | | | | | |")
            continue
        ok = {True: "yes", False: "**no**", None: "–"}[row["within_budget"]]
        lines.append(f"| {row['mode']} | {row['actions']} | {_med(row['step_cpu_us'])} | "
                     f"{_med(row['env_cpu_us'])} | {_med(row['overhead_us'])} | "
                     f"{_iqr(row['overhead_us'])} | {_share(row.get('overhead_fraction'))} | "
                     f"{_med(row['overhead_wall_us'])} | {ok} |")
    lines += ["", "The same cost without timers inside the loop: the shielded env replaying "
              "recorded actions against the bare env replaying the commands the shield sent "
              f"({REPLAY_EPISODES} recorded episodes, the same seeds; the bare replay is checked "
              "to end every episode where the shielded run did), timed on the CPU clock in "
              f"lockstep blocks of {REPLAY_BLOCK} steps whose order alternates; the overhead is "
              "the difference per step. It is split by two more sides in the same blocks: a "
              "shield with its per-robot reports switched off (the same actions: of which "
              "reports = the full shield less it) and a shield that neither scales nor reports "
              "(its command filter the identity, on the sent commands: of which wrapper and "
              "hook = it less the bare env; of which rule = the shield without reports less "
              "it: the filter's Python and the compiled rule).",
              "",
              "| dynamics | actions | shielded replay CPU µs | bare replay CPU µs | shield "
              "overhead CPU µs (median of rounds) | IQR | overhead ÷ bare step | of which "
              "wrapper and hook µs | of which rule µs | of which reports µs | within "
              f"{_fmt(section['shield_budget_us'])} µs |",
              "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for row in section["shield"].values():
        if row.get("replay_overhead_us") is None:
            lines.append(f"| {row['mode']} | {row['actions']} | error: "
                         f"{row.get('replay_error')} | | | | | | | | |")
            continue
        ok = {True: "yes", False: "**no**", None: "–"}[row["replay_within_budget"]]
        split = " | ".join(_med(row[k]) if row.get(k) else "–" for k in (
            "replay_hook_us", "replay_rule_us", "replay_reports_us"))
        lines.append(f"| {row['mode']} | {row['actions']} | {_med(row['replay_step_cpu_us'])} "
                     f"| {_med(row['replay_bare_cpu_us'])} | {_med(row['replay_overhead_us'])} "
                     f"| {_iqr(row['replay_overhead_us'])} "
                     f"| {_share(row.get('replay_overhead_fraction'))} | {split} | {ok} |")
    lines += ["", ratio_markdown(section["dvc_safe"], "DVC-safe ÷ DVC, whole control loop "
                                 "(observations, policy, env.step), CPU µs per step",
                                 "case").rstrip("\n")]
    pol = section.get("policy_us", {})
    if pol:
        parts = [f"{k} {_med(v)} µs" for k, v in pol.items() if v.get("n")]
        lines += ["", "Policy call alone, CPU (median of rounds): " + "; ".join(parts) + "."]
    return "\n".join(lines) + "\n"
