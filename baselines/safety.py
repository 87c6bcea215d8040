"""The collision-free control study (SPEC section 12): robots lost and fitness, case by case.

``python -m baselines.safety`` runs every case of :data:`CASES` for ``--repeats`` seeds in each
*setting* of :data:`SETTINGS` (the default course in ``"ideal"`` and ``"physics"`` mode, 30
robots, Δt = 0.5 s) and writes ``results/safety/``:

* ``raw/<setting>/<case>.json`` — per-seed final fitness and robots lost, and the setting's
  env (the study resumes from these: a case whose file holds every requested seed is not run
  again; a file whose env, or PPO wrapper β, is not the setting's now is refused before
  anything runs, naming the file and the difference, exit 2);
* ``summary.json`` and ``results.md`` — per setting and case: robots lost (the total over all
  episodes, and the episodes with any loss), median fitness [q1, q3], shield interventions;
* ``timings.json`` — per setting and case, the episodes run and their wall time summed over
  every session (an interrupted one included), the report's wall-time table;
* ``fitness_vs_lost.png`` — median fitness against robots lost per episode, one point per case;
* ``failure_modes.md`` — the safe cases under the *failure settings* of :data:`FAILURES`
  (sensing noise, other robot models), each naming the assumption of the proof it breaks.

The report covers every raw file under ``OUT/raw``, each row with its episodes. A run reports
its own settings × cases over seeds 0 … R − 1 of its ``--repeats`` R: a raw file that holds more
(an earlier run at more repeats) keeps them, the report leaves them out and says so on stderr,
so a row never counts other episodes than the command asked for. The raw files of other
settings and cases, and ``--report-only`` (which takes no ``--repeats``, nor any other option
of a run: ``--settings``, ``--failures``, ``--cases``, ``--workers``, ``--backend``), report
every stored seed. ``--failures`` runs every failure setting and takes no ``--settings``.

The episodes run on :mod:`baselines.evaluate`'s backends (``--backend``, a key of
:data:`baselines.evaluate.BACKENDS`; ``local`` is a process pool of ``--workers``): a task is
``(case, seed, StudyRunner)``, and the runner (an :class:`~baselines.evaluate.EpisodeRunner`)
builds the case in the worker and returns a :class:`SafetyEpisode` (the episode's end values
and the shield's interventions). The raw files are the journal: they are rewritten every few
seconds while a case runs and on an interrupt (Ctrl-C or SIGTERM stops the workers, keeps what
finished and exits 130/143), and the same command later runs only the missing seeds.

Cases (each episode seeded by its repeat index, as :func:`swarm_env.policy.rollout` seeds it):

===================  ==========================================================================
``dvc``              Adapted RPSO + DVC (Section 4.1), unchanged
``dvc_safe``         :class:`baselines.safe.AdaptedRPSODVCSafe`: DVC with the safe bound from its
                     own observation, with the sensor's robot field (``robot_ranges=True``):
                     static bodies get their whole gap, robots half
``dvc_safe_half``    the same without the robot field: every body gets half the gap
``dvc_shield``       DVC behind :class:`swarm_env.wrappers.SafetyShield` (static bodies get the
                     whole gap: the shield knows which bodies are robots)
``random``           uniform random commands in ±max_speed per axis (seeded per episode)
``random_shield``    the same behind the shield
``dvc_shield_5cm``   DVC behind the shield with a 5 cm margin (instead of 1 mm): the margin
                     as the knob against range noise (run in the noise settings)
``ppo``              ``results/ppo`` (trained without the shield), as trained
``ppo_shield_eval``  the same model with the shield added at evaluation only
``ppo_shield``       ``results/ppo_shield`` (``agents.train --shield``), shield in the loop
===================  ==========================================================================

The models were trained at Δt = 1 s, where their action wrapper (``VelocityBounds``, β = 0.9)
asks for A+ = βU/Δt = 2.43 and |A−| = 4.86 m/s². At Δt = 0.5 s the same β asks for twice that,
above the physics robot's 5 m/s², and ``VelocityBounds`` refuses it (guideline step 3). There
the PPO cases take the largest β the guideline allows, ``max_accel``·Δt/(2U) (0.463), keeping U
(:func:`ppo_wrapper_beta`): the same rule with the robot's limit, recorded in the raw file as
``wrapper_beta``; the policy itself is unchanged. In ``ideal`` mode nothing bounds the
acceleration, and the recorded β stays.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from baselines.evaluate import (
    BACKENDS,
    Backend,
    cli_signals,
    config_differences,
    differences_text,
    local_backend,
    signum_of,
)
from baselines.study_common import write_json
from swarm_env.cli import check_out
from swarm_env.config import ConfigError
from swarm_env.policy import EpisodeResult

CASES: tuple[str, ...] = ("dvc", "dvc_safe", "dvc_safe_half", "dvc_shield", "dvc_shield_5cm",
                          "random", "random_shield", "ppo", "ppo_shield_eval", "ppo_shield")
LABELS: dict[str, str] = {
    "dvc": "DVC", "dvc_safe": "DVC-safe", "dvc_safe_half": "DVC-safe (half of every gap)",
    "dvc_shield": "DVC + shield", "random": "random",
    "dvc_shield_5cm": "DVC + shield (5 cm margin)", "random_shield": "random + shield",
    "ppo": "PPO", "ppo_shield_eval": "PPO + shield (eval)",
    "ppo_shield": "PPO trained + shield",
}
_BIG: dict[str, Any] = {"n_robots": 30}  # the obstacle course family grows around 30 robots
SETTINGS: dict[str, dict[str, Any]] = {
    "ideal": {"dynamics": "ideal"},
    "physics": {"dynamics": "physics"},
    "ideal_30": {"dynamics": "ideal", **_BIG},
    "physics_30": {"dynamics": "physics", **_BIG},
    "ideal_dt0.5": {"dynamics": "ideal", "dt": 0.5, "max_steps": 1500},
    "physics_dt0.5": {"dynamics": "physics", "dt": 0.5, "max_steps": 1500},
}
MAIN_SETTINGS: tuple[str, ...] = tuple(SETTINGS)
"""The settings of the main tables and the figure (the default course, 30 robots, Δt = 0.5)."""

_PHYSICS: dict[str, Any] = {"dynamics": "physics"}
FAILURES: dict[str, tuple[dict[str, Any], str]] = {
    "range_noise_0.01": ({**_PHYSICS, "range_noise": 0.01}, "sensor"),
    "range_noise_0.2": ({**_PHYSICS, "range_noise": 0.2}, "sensor"),
    "sector_dropout_0.01": ({**_PHYSICS, "sector_dropout": 0.01}, "sensor"),
    "sector_dropout_0.1": ({**_PHYSICS, "sector_dropout": 0.1}, "sensor"),
    "position_noise_0.5": ({**_PHYSICS, "position_noise": 0.5}, "none"),
    "cost_noise_1": ({**_PHYSICS, "cost_noise": 1.0}, "none"),
    "mecanum": ({**_PHYSICS, "robot_model": "mecanum"}, "motion"),
    "diff_drive": ({**_PHYSICS, "robot_model": "diff_drive"}, "motion"),
}
"""Failure settings (physics mode, default course): env keywords and the proof's assumption
they break — ``sensor``: the sensor reports the true closest body of every sector; ``motion``:
the robots move exactly by the holonomic bounded-acceleration controller the bound is computed
for; ``none``: no assumption (odometry and cost feed only the PSO attraction, never the bound)."""
ASSUMPTIONS: dict[str, str] = {
    "sensor": "the sensor reports the true closest body of every sector",
    "motion": "robots move exactly by the holonomic bounded-acceleration model",
    "none": "none (odometry and cost do not enter the bound)",
}
SETTINGS.update({name: env for name, (env, _) in FAILURES.items()})
FAILURE_CASES: tuple[str, ...] = ("dvc", "dvc_safe", "dvc_shield", "dvc_shield_5cm",
                                  "random_shield")
WIDE_MARGIN = 0.05  # m: the margin of ``dvc_shield_5cm`` (5 σ of the 1 cm range noise)
# the committed models, found from this checkout (not the working directory)
_RESULTS = Path(__file__).resolve().parents[1] / "results"
PPO_MODEL = _RESULTS / "ppo"
PPO_SHIELD_MODEL = _RESULTS / "ppo_shield"
SAVE_EVERY_S = 5.0  # how often a running case's raw file (the journal) is rewritten
DEFAULT_REPEATS = 1000
DEFAULT_SETTINGS: tuple[str, ...] = ("ideal", "physics")  # without --settings or --failures


class RandomPolicy:
    """Uniform random commands in [−v, v]² (the env saturates them to v by magnitude)."""

    def __init__(self, max_speed: float, name: str = "random") -> None:
        self.max_speed = float(max_speed)
        self.name = name
        self.rng = np.random.default_rng()

    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def __call__(self, observations: np.ndarray) -> np.ndarray:
        return self.rng.uniform(-self.max_speed, self.max_speed, (len(observations), 2))


def ppo_wrapper_beta(path: str | Path, env_kw: dict[str, Any]) -> float | None:
    """The β the PPO cases' action wrapper takes in ``env_kw``: None keeps the recorded one.

    In physics mode the guideline (Section 3.5, step 3) needs A+ = βU/Δt and |A−| = 2A+ within
    the robot's ``max_accel``. When the recorded β breaks that (Δt shorter than in training),
    this is the largest β that meets it, ``max_accel``·Δt/(2U), with the recorded U (default
    0.9 × the robot's max speed, as ``VelocityBounds``).
    """
    from agents.policy import load_config
    from swarm_env.config import SwarmConfig

    config = load_config(path) or {}
    base = SwarmConfig.from_dict(config["env"]) if "env" in config else SwarmConfig()
    cfg = base.with_overrides(**env_kw)
    if cfg.episode.dynamics != "physics":
        return None
    recorded = config.get("wrapper") or {}
    beta = float(recorded.get("beta", 0.9))
    speed = recorded.get("max_speed")
    u = 0.9 * cfg.robot.max_speed if speed is None else float(speed)
    largest = cfg.robot.max_accel * cfg.episode.dt / (2.0 * u)
    return None if beta <= largest else largest


def model_key(case: str) -> str:
    """The model a PPO case runs: ``"ppo_shield"`` (trained behind the shield) for case
    ``ppo_shield``, ``"ppo"`` for the others (``ppo``, ``ppo_shield_eval``)."""
    return "ppo_shield" if case == "ppo_shield" else "ppo"


def make_case(case: str, env_kw: dict[str, Any], models: dict[str, str] | None = None
              ) -> tuple[Any, Any]:
    """The env (wrapped or not) and the policy of ``case`` in a setting's env keywords.

    ``models`` maps ``"ppo"`` and ``"ppo_shield"`` to model folders (default
    :data:`PPO_MODEL`, :data:`PPO_SHIELD_MODEL`).
    """
    import swarm_env
    from baselines.cases import make_policy
    from swarm_env.wrappers import SafetyShield

    if case.startswith("ppo"):
        from agents.policy import load_model_case

        paths = {"ppo": str(PPO_MODEL), "ppo_shield": str(PPO_SHIELD_MODEL), **(models or {})}
        path = paths[model_key(case)]
        shield = {"ppo": False, "ppo_shield_eval": True, "ppo_shield": True}[case]
        return load_model_case(path, env_kw, shield=shield, name=case,
                               beta=ppo_wrapper_beta(path, env_kw))
    if case == "dvc_safe":
        env_kw = {"robot_ranges": True, **env_kw}  # the field that tells robots from the rest
    env = swarm_env.parallel_env(**env_kw)
    if case == "dvc_shield_5cm":
        outer = SafetyShield(env, margin=WIDE_MARGIN)
    else:
        outer = SafetyShield(env) if case.endswith("_shield") else env
    if case.startswith("random"):
        return outer, RandomPolicy(env.config.robot.max_speed, case)
    name = "adapted_rpso_dvc_safe" if case.startswith("dvc_safe") else "adapted_rpso_dvc"
    return outer, make_policy(name, env)


@dataclass
class SafetyEpisode(EpisodeResult):
    """An :class:`EpisodeResult` with the shield's counts (the study keeps only end values).

    ``fitness`` and ``collided`` hold the start and the end only; ``interventions`` counts the
    (robot, step) pairs whose command the shield changed, ``infeasible`` those where no safe
    scale existed (never seen so far).
    """

    interventions: int = 0
    infeasible: int = 0

    def record(self) -> dict[str, Any]:
        """The raw file's row (``seed, fitness, lost, steps, interventions, infeasible``)."""
        return {"seed": self.seed, "fitness": self.final_fitness, "lost": self.final_collided,
                "steps": self.steps, "interventions": self.interventions,
                "infeasible": self.infeasible}


_CACHE: dict[str, tuple[Any, Any]] = {}


@dataclass(frozen=True)
class StudyRunner:
    """The study's :class:`~baselines.evaluate.EpisodeRunner` for one setting.

    Pickled into every task; in the worker it builds the case once (cached per runner and
    case) and runs an episode seeded ``seed`` (env and policy, as
    :func:`swarm_env.policy.rollout` seeds them).
    """

    setting: str
    env: dict[str, Any]
    models: dict[str, str] = field(default_factory=dict)

    def run_episode(self, case: str, seed: int) -> SafetyEpisode:
        """One episode of ``case``: end fitness, robots lost, steps and shield counts."""
        from swarm_env.policy import act

        key = f"{case}\0{self!r}"  # a Ray worker outlives one study: key by everything
        if key not in _CACHE:
            _CACHE.clear()  # one case at a time per worker keeps memory small
            _CACHE[key] = make_case(case, self.env, self.models)
        env, policy = _CACHE[key]
        base = env.unwrapped
        observations, _ = env.reset(seed=seed)
        policy.reset(seed=seed)
        start = base.swarm_metrics()
        interventions = infeasible = 0
        while env.agents:
            observations, _, _, _, infos = env.step(act(policy, observations, list(env.agents)))
            for info in infos.values():
                shield = info.get("safety_shield")
                if shield is not None:
                    interventions += shield["intervened"]
                    infeasible += shield["infeasible"]
        end = base.swarm_metrics()
        return SafetyEpisode(seed=seed, fitness=[start.fitness, end.fitness],
                             collided=[start.n_collided, end.n_collided],
                             final_fitness=end.fitness, final_collided=end.n_collided,
                             layers_passed=end.layers_passed, steps=base.step_count,
                             interventions=interventions, infeasible=infeasible)


def runner(setting: str, models: dict[str, str] | None = None) -> StudyRunner:
    """The runner of ``setting`` (model folders made absolute: a worker may run elsewhere)."""
    paths = {"ppo": PPO_MODEL, "ppo_shield": PPO_SHIELD_MODEL, **(models or {})}
    return StudyRunner(setting, dict(SETTINGS[setting]),
                       {k: str(Path(v).resolve()) for k, v in paths.items()})


class StudyInterrupted(KeyboardInterrupt):
    """The study stopped by SIGINT/SIGTERM; the raw files keep every finished episode."""

    def __init__(self, signum: int, where: str, kept: int) -> None:
        super().__init__(signum, where, kept)
        self.signum, self.where, self.kept = signum, where, kept

    def __str__(self) -> str:
        return (f"interrupted in {self.where}: kept {self.kept} episodes of it in the raw file; "
                "run the same command again to finish")


class RawFileError(ValueError):
    """A file under ``OUT/raw`` that is not a raw file of this study (named)."""


def _read_raw(path: Path) -> dict[str, Any]:
    """One raw file (written whole by :func:`_save`); RawFileError naming it if it is not
    one."""
    try:
        data = json.loads(path.read_text())
        if not data.get("refused"):
            for r in data["episodes"]:
                int(r["seed"])
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        raise RawFileError(f"{path} is not a raw file of baselines.safety ({type(err).__name__}: "
                         f"{err}); move it away to run its episodes again") from None
    return data


def _check_kept(path: Path, data: dict[str, Any], setting: str, case: str,
                extra: dict[str, Any] | None = None, *, beta: bool = False) -> None:
    """A kept raw file is of ``setting`` as it is now: its setting, case and env (and with
    ``beta`` the PPO wrapper's β of ``extra``); RawFileError naming the difference if not."""
    want: dict[str, Any] = json.loads(json.dumps(
        {"setting": setting, "case": case, "env": SETTINGS[setting]}))
    have = {k: data.get(k, "<absent>") for k in want}
    if beta and (data.get("wrapper_beta") is not None
                 or (extra or {}).get("wrapper_beta") is not None):
        want["wrapper_beta"] = (extra or {}).get("wrapper_beta")
        have["wrapper_beta"] = data.get("wrapper_beta")
    diffs = config_differences(have, want)
    if diffs:
        raise RawFileError(f"{path} was run with other settings than {setting}/{case} has now "
                           f"({differences_text(diffs)}); move it away to run its episodes "
                           "again")


def _load(path: Path, repeats: int | None = None) -> dict[int, dict[str, Any]]:
    """The stored episodes by seed (with ``repeats``: seeds below it only)."""
    if not path.is_file():
        return {}
    data = _read_raw(path)
    if data.get("refused"):
        return {}
    return {int(r["seed"]): r for r in data["episodes"]
            if repeats is None or int(r["seed"]) < repeats}


def run(out: Path, settings: Sequence[str], cases: Sequence[str], repeats: int,
        workers: int, backend: Backend = local_backend,
        models: dict[str, str] | None = None) -> dict[str, Any]:
    """Run (resuming) every missing episode on ``backend``; the timings per (setting, case).

    Each (setting, case) is one backend call with tasks ``(case, seed, runner(setting))``.
    Raises :class:`StudyInterrupted` on Ctrl-C/SIGTERM (under
    :func:`baselines.evaluate.interrupt_signals`), after saving what finished.
    """
    timings: dict[str, Any] = {}
    where, kept = "the start", 0  # what an interrupt outside the episodes names
    try:
        plans = []
        for setting in settings:  # every kept raw file checked before any episode runs
            where = setting
            study = runner(setting, models)
            for case in cases:  # a PPO case needs its trained model before anything runs
                model = study.models[model_key(case)]
                if case.startswith("ppo") and not (Path(model) / "model.zip").is_file():
                    raise ConfigError(f"case {case!r} needs the trained model at {model} (no "
                                      "model.zip there): train it (README, PPO behind the "
                                      "shield) or leave the case out with --cases")
            extra = _setting_record(setting, cases, study)
            for case in cases:
                path = out / "raw" / setting / f"{case}.json"
                if path.is_file():
                    data = _read_raw(path)
                    if not data.get("refused"):  # a refusal is decided anew below
                        _check_kept(path, data, setting, case, extra.get(case), beta=True)
            plans.append((setting, study, extra))
        for setting, study, extra in plans:
            where, kept = setting, 0
            for case in cases:
                path = out / "raw" / setting / f"{case}.json"
                done = _load(path)
                where, kept = f"{setting}/{case}", len(done)
                todo = [(case, s, study) for s in range(repeats) if s not in done]
                if not todo:
                    continue
                reason = refusal(case, study.env, study.models)
                if reason is not None:  # recorded, and reported in the tables
                    path.parent.mkdir(parents=True, exist_ok=True)
                    tmp = path.with_suffix(".json.tmp")  # whole or not at all, as _save
                    tmp.write_text(json.dumps({"setting": setting, "case": case,
                                               "env": SETTINGS[setting], "refused": reason,
                                               "episodes": []}) + "\n")
                    tmp.replace(path)
                    print(f"{setting}/{case}: refused: {reason}", file=sys.stderr)
                    continue
                start = last = time.perf_counter()
                finished = backend(todo, workers)
                ran = 0
                try:
                    for _, episode in finished:
                        done[episode.seed] = episode.record()  # type: ignore[attr-defined]
                        ran += 1
                        if time.perf_counter() - last > SAVE_EVERY_S:
                            _save(path, setting, case, done, extra.get(case))
                            last = time.perf_counter()
                except KeyboardInterrupt as err:
                    raise StudyInterrupted(signum_of(err), f"{setting}/{case}",
                                           len(done)) from None
                finally:
                    close = getattr(finished, "close", None)
                    if close is not None:
                        close()
                    _save(path, setting, case, done, extra.get(case))
                    _CACHE.clear()
                    wall = time.perf_counter() - start  # an interrupted session counts too
                    if ran:
                        timings[f"{setting}/{case}"] = _record_timing(
                            out, f"{setting}/{case}", ran, wall, workers)
                print(f"{setting}/{case}: {ran} episodes in {wall:.1f} s", file=sys.stderr)
    except KeyboardInterrupt as err:  # building a case, a refusal check: nothing lost
        if isinstance(err, StudyInterrupted):
            raise
        raise StudyInterrupted(signum_of(err), where, kept) from None
    return timings


def refusal(case: str, env_kw: dict[str, Any], models: dict[str, str] | None = None
            ) -> str | None:
    """Why ``case`` cannot be built in ``env_kw`` (the ``ValueError`` it raises), else None.

    E.g. the shield refuses the force robot models: they expose no motion bound to plan with.
    """
    try:
        make_case(case, env_kw, models)
    except ValueError as err:
        return str(err)
    finally:
        _CACHE.clear()
    return None


def _setting_record(setting: str, cases: Sequence[str], study: StudyRunner
                    ) -> dict[str, dict[str, Any]]:
    """Per case, what the raw file records beyond the setting's env (the PPO wrapper's β)."""
    out: dict[str, dict[str, Any]] = {}
    for case in cases:
        if case.startswith("ppo"):
            path = study.models[model_key(case)]
            beta = ppo_wrapper_beta(path, study.env)
            if beta is not None:
                out[case] = {"wrapper_beta": beta}
    return out


def _save(path: Path, setting: str, case: str, done: dict[int, dict[str, Any]],
          extra: dict[str, Any] | None = None) -> None:
    if not done:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    episodes = [done[s] for s in sorted(done)]
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"setting": setting, "case": case, "env": SETTINGS[setting],
                               **(extra or {}), "episodes": episodes}) + "\n")
    tmp.replace(path)  # never a half-written journal


PAIRED_CASES: tuple[str, ...] = ("dvc_safe", "dvc_safe_half", "dvc_shield")
"""The cases compared with DVC seed by seed (the same episodes' seeds, so the same starts)."""
BOOTSTRAP = 10_000  # resamples of the paired differences' bootstrap intervals


def paired_difference(case: list[dict[str, Any]], base: list[dict[str, Any]],
                      resamples: int = BOOTSTRAP, seed: int = 0) -> dict[str, Any] | None:
    """Per-seed fitness difference case − base over the seeds both hold: the mean and the
    median with 95 % percentile-bootstrap intervals (``resamples`` resamples of the seeds,
    a seeded generator), the share of seeds where the case is at least as fit, and
    ``median_gap``: the case's median fitness less the base's over those seeds (what "a
    median of at least DVC's" compares) with its interval, the seeds resampled in pairs.
    Evidence beside the medians (the same seeds start both cases from the same placement),
    not a substitute for them. None when no seed is shared."""
    from agents.stats import stratified_bootstrap_ci

    b = {e["seed"]: e["fitness"] for e in base}
    pairs = np.array([(e["fitness"], b[e["seed"]]) for e in case if e["seed"] in b])
    if pairs.size == 0:
        return None
    d = pairs[:, 0] - pairs[:, 1]

    def interval(runs: np.ndarray, statistic: Callable[[np.ndarray], Any]) -> list[float]:
        return list(stratified_bootstrap_ci(runs, lambda x: float(statistic(x)),
                                            reps=resamples, seed=seed))

    # one task, a run per seed (the bootstrap resamples the seeds); for the gap each run
    # holds the seed's two episodes, so a resampled seed keeps its pair
    return {"seeds": int(d.size), "mean": float(d.mean()),
            "mean_ci": interval(d[:, None], np.mean),
            "median": float(np.median(d)), "median_ci": interval(d[:, None], np.median),
            "median_gap": float(np.median(pairs[:, 0]) - np.median(pairs[:, 1])),
            "median_gap_ci": interval(pairs[:, None, :], lambda x: np.median(x[:, 0, 0])
                                      - np.median(x[:, 0, 1])),
            "at_least_base": float(np.mean(d >= 0.0)), "resamples": resamples}


def summarize(out: Path, repeats: dict[tuple[str, str], int] | None = None
              ) -> dict[str, Any]:
    """Per setting and case: robots lost and fitness quartiles over the stored episodes.

    ``repeats`` maps (setting, case) to R: those rows use seeds 0 … R − 1 only (what a run
    asked for; the seeds beyond are left out, said on stderr); the others every stored seed.
    A raw file of another env than its setting's is a RawFileError.
    """
    limits = repeats or {}
    summary: dict[str, Any] = {}
    for setting in SETTINGS:
        for case in CASES:
            path = out / "raw" / setting / f"{case}.json"
            if not path.is_file():
                continue
            data = _read_raw(path)
            _check_kept(path, data, setting, case)
            if data.get("refused"):
                summary.setdefault(setting, {})[case] = {"refused": data["refused"]}
                continue
            limit = limits.get((setting, case))
            eps = list(_load(path, limit).values())
            stored = len(data["episodes"])
            if limit is not None and stored > len(eps):
                print(f"{setting}/{case}: reporting seeds 0…{limit - 1} (--repeats {limit}); "
                      f"{stored - len(eps)} more episodes kept in {path} are left out",
                      file=sys.stderr)
            if not eps:
                continue
            beta = data.get("wrapper_beta")
            fit = np.array([e["fitness"] for e in eps])
            lost = np.array([e["lost"] for e in eps])
            q1, med, q3 = np.percentile(fit, [25, 50, 75]).tolist()
            summary.setdefault(setting, {})[case] = {
                "episodes": len(eps), "lost_total": int(lost.sum()),
                "episodes_with_loss": int((lost > 0).sum()), "lost_mean": float(lost.mean()),
                "fitness_median": med, "fitness_q1": q1, "fitness_q3": q3,
                "interventions_per_episode": float(np.mean([e["interventions"] for e in eps])),
                "infeasible_total": int(sum(e["infeasible"] for e in eps)),
            }
            if beta is not None:
                summary[setting][case]["wrapper_beta"] = beta
        base = out / "raw" / setting / "dvc.json"
        for case in PAIRED_CASES:
            path = out / "raw" / setting / f"{case}.json"
            row = summary.get(setting, {}).get(case)
            if row is None or "refused" in row or not base.is_file():
                continue
            pair = paired_difference(list(_load(path, limits.get((setting, case))).values()),
                                     list(_load(base, limits.get((setting, "dvc"))).values()))
            if pair is not None:
                row["paired_vs_dvc"] = pair
    return summary


TIMINGS_FILE = "timings.json"  # per (setting, case): episodes and wall time over all sessions


def _read_timings(out: Path) -> dict[str, Any]:
    """``OUT/timings.json`` (every session's episodes and wall time per setting/case), or {}."""
    path = out / TIMINGS_FILE
    return json.loads(path.read_text()) if path.is_file() else {}


def _record_timing(out: Path, key: str, episodes: int, wall: float, workers: int
                   ) -> dict[str, Any]:
    """Add one session's ``episodes`` and ``wall`` seconds of ``key`` (setting/case) to
    ``OUT/timings.json`` (written whole or not at all) and return its totals: a run
    interrupted and resumed reports every session's episodes and time, not the last one's."""
    path = out / TIMINGS_FILE
    journal = _read_timings(out)
    entry = journal.get(key, {"episodes": 0, "wall_s": 0.0, "sessions": 0})
    entry = {"episodes": entry["episodes"] + episodes,
             "wall_s": round(entry["wall_s"] + wall, 1), "sessions": entry["sessions"] + 1,
             "workers": workers}
    journal[key] = entry
    write_json(path, journal)
    return entry


def write_report(out: Path, summary: dict[str, Any], timings: dict[str, Any]) -> None:
    """``summary.json``, ``results.md`` and ``fitness_vs_lost.png``; the wall times are those of
    ``OUT/timings.json`` (every session's), over the ones an earlier report recorded."""
    old = json.loads((out / "summary.json").read_text()) if (out / "summary.json").is_file() \
        else {}
    all_timings = {**old.get("timings", {}), **_read_timings(out), **timings}
    (out / "summary.json").write_text(json.dumps({"cases": summary, "timings": all_timings},
                                                 indent=1) + "\n")
    lines = ["# Collision-free control: robots lost and fitness", "",
             "Written by `python -m baselines.safety`; one row per case, episodes seeded 0…R−1.",
             "", "## Both modes side by side (default course, 6 robots)", "",
             main_table(summary), ""]
    for setting, cases in summary.items():
        if setting not in MAIN_SETTINGS:
            continue
        lines += [f"## {setting} ({SETTINGS[setting]})", "",
                  "| case | episodes | robots lost (total) | episodes with a loss | "
                  "median fitness [q1, q3] | shield interventions / episode |",
                  "|---|---|---|---|---|---|"]
        for case, r in cases.items():
            if "refused" in r:
                lines.append(f"| {LABELS[case]} | refused: {r['refused']} | | | | |")
                continue
            beta = f" (wrapper β = {r['wrapper_beta']:.3f})" if "wrapper_beta" in r else ""
            lines.append(
                f"| {LABELS[case]}{beta} | {r['episodes']} | {r['lost_total']} | "
                f"{r['episodes_with_loss']} | {r['fitness_median']:.1f} "
                f"[{r['fitness_q1']:.1f}, {r['fitness_q3']:.1f}] | "
                f"{r['interventions_per_episode']:.0f} |")
        lines.append("")
    lines += paired_lines(summary)
    lines += ["## Wall times", "", "| run | episodes | wall (s) | workers |", "|---|---|---|---|"]
    for key, t in all_timings.items():
        lines.append(f"| {key} | {t['episodes']} | {t['wall_s']} | {t['workers']} |")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    failures = failure_table(summary)
    if failures:
        (out / "failure_modes.md").write_text(failures)
    main = {k: v for k, v in summary.items() if k in MAIN_SETTINGS}
    if main:  # a run of failure settings only has no main panel to draw
        _figure(out, main)


def paired_lines(summary: dict[str, Any]) -> list[str]:
    """The section of per-seed differences from DVC (:func:`paired_difference`)."""
    rows = [(setting, case, r["paired_vs_dvc"]) for setting, cases in summary.items()
            if setting in MAIN_SETTINGS for case, r in cases.items() if "paired_vs_dvc" in r]
    if not rows:
        return []
    lines = ["## Paired with DVC, seed by seed", "",
             "Fitness of the case minus DVC's on the same seed (same start), over the seeds "
             f"both hold; 95 % percentile-bootstrap intervals ({BOOTSTRAP} resamples).", "",
             "| setting | case | seeds | mean difference (m) [95 % CI] | median difference (m) "
             "[95 % CI] | median less DVC's median (m) [95 % CI] | seeds at least as fit as "
             "DVC |", "|---|---|---|---|---|---|---|"]
    for setting, case, p in rows:
        lines.append(f"| {setting} | {LABELS[case]} | {p['seeds']} | {p['mean']:+.2f} "
                     f"[{p['mean_ci'][0]:+.2f}, {p['mean_ci'][1]:+.2f}] | {p['median']:+.2f} "
                     f"[{p['median_ci'][0]:+.2f}, {p['median_ci'][1]:+.2f}] | "
                     f"{p['median_gap']:+.2f} [{p['median_gap_ci'][0]:+.2f}, "
                     f"{p['median_gap_ci'][1]:+.2f}] | {100 * p['at_least_base']:.0f} % |")
    return lines + [""]


def main_table(summary: dict[str, Any], settings: tuple[str, str] = ("ideal", "physics")
               ) -> str:
    """One row per case: per setting, episodes, robots lost (episodes with a loss), median
    fitness [q1, q3]."""
    head = "| case | " + " | ".join(f"{s}: episodes | {s}: robots lost (episodes with a loss) "
                                     f"| {s}: median fitness [q1, q3] (m)" for s in settings)
    lines = [head + " |", "|---|" + "---|---|---|" * len(settings)]
    for case in CASES:
        cells = []
        for setting in settings:
            r = summary.get(setting, {}).get(case)
            if r is None or "refused" in r:
                cells += ["—", "—", "—"]
                continue
            lost = f"{r['lost_total']} ({r['episodes_with_loss']})" if r["lost_total"] \
                else "**0**"
            cells += [str(r["episodes"]), lost, f"{r['fitness_median']:.1f} "
                      f"[{r['fitness_q1']:.1f}, {r['fitness_q3']:.1f}]"]
        if any(c != "—" for c in cells):
            lines.append(f"| {LABELS[case]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def failure_table(summary: dict[str, Any]) -> str:
    """``failure_modes.md``: per failure setting and case, robots lost and median fitness."""
    rows = [name for name in FAILURES if name in summary]
    if not rows:
        return ""
    cases = [c for c in FAILURE_CASES if any(c in summary[r] for r in rows)]
    reference = summary.get("physics", {})
    lines = ["# The safe cases under sensing noise and other robot models", "",
             "Written by `python -m baselines.safety --failures --repeats 100` (the settings "
             "of `baselines.safety.FAILURES`); physics mode, default course, seeds 0…R−1. "
             "Each cell: robots lost in total (episodes with a loss) · median final fitness "
             "(m). The first row is the noiseless holonomic reference (`physics`, the same "
             "seeds' first episodes are those of the 1,000-repeat rows).", "",
             "| setting | breaks the assumption | "
             + " | ".join(LABELS[c] for c in cases) + " |",
             "|---|---|" + "---|" * len(cases)]

    def cell(r: dict[str, Any] | None) -> str:
        if r is None:
            return "—"
        if "refused" in r:
            return "refused*"
        return (f"{r['lost_total']} ({r['episodes_with_loss']}) · {r['fitness_median']:.1f}"
                f" [{r['episodes']}]")

    lines.append("| physics (no noise) | — | "
                 + " | ".join(cell(reference.get(c)) for c in cases) + " |")
    for name in rows:
        lines.append(f"| {name} | {ASSUMPTIONS[FAILURES[name][1]]} | "
                     + " | ".join(cell(summary[name].get(c)) for c in cases) + " |")
    refused = sorted({r["refused"] for name in rows for r in summary[name].values()
                      if "refused" in r})
    lines += ["", "[n]: episodes in the cell; —: not run."]
    lines += [f"\n\\* refused: {reason}" for reason in refused]
    return "\n".join(lines) + "\n"


def _figure(out: Path, summary: dict[str, Any]) -> None:
    """One panel per setting, one point per case (a colour and marker per case, one legend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    settings = list(summary)
    cols = min(3, max(1, len(settings)))
    rows = -(-len(settings) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.6 * rows), squeeze=False)
    colours = plt.get_cmap("tab10")
    markers = "osD^vP*Xhp"
    handles: dict[str, Any] = {}
    for ax, setting in zip(axes.flat, settings, strict=False):
        for case, r in summary[setting].items():
            if "refused" in r:
                continue
            k = CASES.index(case)
            handle = ax.errorbar(r["lost_mean"], r["fitness_median"],
                                 yerr=[[r["fitness_median"] - r["fitness_q1"]],
                                       [r["fitness_q3"] - r["fitness_median"]]],
                                 fmt=markers[k % len(markers)], color=colours(k % 10),
                                 capsize=3, alpha=0.85)
            handles[case] = handle
        ax.set_title(setting)
        ax.set_xlabel("robots lost per episode (mean)")
        ax.set_xscale("symlog", linthresh=0.01)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(settings):]:
        ax.axis("off")
    for ax in axes[:, 0]:
        ax.set_ylabel("final fitness, m (median, q1–q3)")
    order = [c for c in CASES if c in handles]
    fig.legend([handles[c] for c in order], [LABELS[c] for c in order], loc="lower center",
               ncol=min(5, len(order)), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.08 if rows > 1 else 0.14, 1, 1))
    fig.savefig(out / "fitness_vs_lost.png", dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """The command line: 0 done, 2 bad options, 130/143 interrupted (the raw files kept)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    p = argparse.ArgumentParser(prog="python -m baselines.safety",
                                description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("results/safety"),
                   help="the study's folder: raw/ (the journal), results.md, summary.json, "
                        "failure_modes.md, fitness_vs_lost.png (default results/safety)")
    p.add_argument("--settings", nargs="+", default=None, choices=list(SETTINGS),
                   help="settings to run (default: " + " ".join(DEFAULT_SETTINGS) + "; the "
                        "failure settings: " + " ".join(FAILURES) + ")")
    p.add_argument("--failures", action="store_true",
                   help="run every failure setting (instead of --settings)")
    p.add_argument("--cases", nargs="+", default=None, choices=list(CASES),
                   help="default: every case (with --failures: " + " ".join(FAILURE_CASES) + ")")
    p.add_argument("--repeats", type=int, default=None,
                   help="seeds 0 … R − 1 per setting and case (default 1000; the report "
                        "counts these, module docstring)")
    p.add_argument("--workers", type=int, default=None, help="processes (default 1)")
    p.add_argument("--backend", choices=list(BACKENDS), default=None,
                   help="where the episodes run (baselines.evaluate.BACKENDS; default local)")
    p.add_argument("--report-only", action="store_true", help="only rewrite the report")
    args = p.parse_args(argv)
    unused = _unused_options(args)
    if unused:
        print(f"error: {unused}", file=sys.stderr)
        return 2
    if args.report_only and args.repeats is not None:
        print(f"error: --report-only reports every stored episode; --repeats {args.repeats} "
              "applies to a run (leave out --report-only to report seeds 0 … R − 1)",
              file=sys.stderr)
        return 2
    args.repeats = DEFAULT_REPEATS if args.repeats is None else args.repeats
    args.workers = 1 if args.workers is None else args.workers
    args.backend = "local" if args.backend is None else args.backend
    bad = [f"--{name} must be >= 1, got {getattr(args, name)}" for name in ("repeats", "workers")
           if getattr(args, name) < 1]
    if bad:
        print(f"error: {'; '.join(bad)}", file=sys.stderr)
        return 2
    try:
        check_out(args.out)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    settings = list(FAILURES) if args.failures else args.settings or list(DEFAULT_SETTINGS)
    cases = args.cases or list(FAILURE_CASES if args.failures else CASES)
    if args.report_only and not (args.out / "raw").is_dir():
        print(f"error: --report-only needs the raw files of a run in --out {args.out} "
              f"(no {args.out / 'raw'})", file=sys.stderr)
        return 2
    try:
        return _main(args, settings, cases)
    except (RawFileError, ConfigError) as err:  # a kept file that does not fit, a model missing
        print(f"error: {err}", file=sys.stderr)
        return 2


def _unused_options(args: argparse.Namespace) -> str | None:
    """The options given that this command would drop, said with what they apply to, or None:
    ``--settings`` with ``--failures`` (which runs every failure setting instead), and with
    ``--report-only`` (which reports every stored raw file) the run's options. (``--repeats``
    with ``--report-only`` has its own message.)"""
    if args.failures and args.settings is not None:
        return (f"--settings {' '.join(args.settings)} and --failures are exclusive: "
                "--failures runs every failure setting (" + " ".join(FAILURES) + ")")
    if not args.report_only:
        return None
    given = []
    if args.failures:
        given.append("--failures")
    for name in ("settings", "cases", "workers", "backend"):
        value = getattr(args, name)
        if value is not None:
            text = " ".join(value) if isinstance(value, list) else str(value)
            given.append(f"--{name} {text}")
    if not given:
        return None
    verb = "apply" if len(given) > 1 else "applies"
    return (f"--report-only reports every stored raw file and runs nothing; "
            f"{', '.join(given)} {verb} to a run (leave out --report-only)")


def _main(args: argparse.Namespace, settings: list[str], cases: list[str]) -> int:
    """Run what is missing (unless ``--report-only``) and write the report."""
    timings: dict[str, Any] = {}
    try:
        with cli_signals():
            limits = None
            if not args.report_only:
                timings = run(args.out, settings, cases, args.repeats, args.workers,
                              BACKENDS[args.backend])
                limits = {(s, c): args.repeats for s in settings for c in cases}
            try:
                write_report(args.out, summarize(args.out, limits), timings)
            except KeyboardInterrupt as err:  # --report-only rewrites every file of it
                print("interrupted while writing the report: every episode is kept in the raw "
                      "files; run again with --report-only to write it", file=sys.stderr)
                return 128 + signum_of(err)
    except StudyInterrupted as err:
        print(err, file=sys.stderr)
        return 128 + err.signum
    return 0


if __name__ == "__main__":
    sys.exit(main())
