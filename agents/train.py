"""Train an RL comparator with stable-baselines3 or RLlib: one policy shared by every robot.

``python -m agents.train --algo ppo --timesteps 1000000 --seed 0 --n-envs 4 --out runs/ppo``
trains PPO (or SAC, TD3) on the swarm course and writes to ``--out``:

==========================  ==================================================================
file                        contents
==========================  ==================================================================
``model.zip``               the SB3 model (evaluate: ``baselines.evaluate --model PATH``)
``vecnormalize.pkl``        the ``VecNormalize`` statistics (``VecNormalize.save``), with
                            ``--normalize`` (the default); the evaluation applies them
``config.json``             algo, timesteps, seed, n_envs, wrapper (mode, U, β, derived tuning),
                            the full env config (``SwarmConfig.to_dict()``), hyperparameters,
                            wall time, steps/s, versions, the ``run_id``; written when the
                            run starts (``status`` ``"running"``) and completed at the end
                            (``"done"``, or ``"interrupted"``, or ``"failed"`` with the error)
``checkpoints/``            ``ALGO_<timesteps>_steps.zip`` every ``--checkpoint-every`` steps
                            (and ``ALGO_vecnormalize_<timesteps>_steps.pkl`` when normalizing,
                            with a copy of ``config.json`` so a checkpoint evaluates as is)
``tb/ALGO_<k>/``            TensorBoard event files (``--tensorboard``, the default; a resumed
                            run continues the latest ``ALGO_<k>``), see *Logging* below
``replay_buffer.pkl``       SAC/TD3 only, only when interrupted: the replay buffer
                            (``save_replay_buffer``), loaded again by ``--resume``
==========================  ==================================================================

Every file is written to a temporary name and renamed, so an interrupt never leaves a truncated
model, statistics file or checkpoint; a checkpoint's statistics are written before its model,
so a checkpoint zip always has its ``.pkl``.

**One run per folder.** Every option is checked, and the vector env and the model are built,
before ``--out`` is touched: a rejected command (exit 2) leaves the folder as it was. A fresh
run (no ``--resume``) then *replaces* the run recorded in ``--out``: it removes that run's
``model.zip``, statistics, replay buffer and checkpoints (either backend's;
:func:`previous_run_files`; TensorBoard's ``tb/`` stays) before writing its ``config.json``,
which lists them in ``previous_run``, so no file of another run is ever paired with this
run's ``config.json`` — neither by ``--resume`` nor by an evaluation, even if the run is killed
before it saves. Each fresh run draws a ``run_id``, kept by its resumes and saved in its models
(and RLlib checkpoints); ``--resume`` takes only a model of the run its ``config.json`` records
(a folder's others are skipped, an explicit PATH of another run is an error). Move a run you
want to keep elsewhere before starting another one in its folder.

**Interrupts.** Ctrl-C (SIGINT) or SIGTERM during training stops ``learn`` and saves the run as
it is, then ``python -m agents.train`` exits with 130 (SIGINT) or 143 (SIGTERM), no traceback:

==========================  ==================================================================
saved in ``--out``          on interrupt
==========================  ==================================================================
``model.zip``               the model at the interrupt (``num_timesteps`` = transitions
                            stored so far; PPO's: at the start of the rollout in progress,
                            see below)
``vecnormalize.pkl``        the statistics at the interrupt, when normalizing
``replay_buffer.pkl``       SAC/TD3: the replay buffer
``config.json``             completed with ``status`` ``"interrupted"``, ``timesteps_done``,
                            ``wall_time_s``, the files saved (``saved``); the copy in
                            ``checkpoints/`` too
==========================  ==================================================================

One line on stderr names the files and the command that resumes. A second signal during the
save (a second or less) is ignored. The progress bar and the vector env are closed. In Python,
:func:`train` saves the same way, then raises :class:`TrainingInterrupted` — a
``KeyboardInterrupt`` whose ``result`` is the :class:`TrainResult` of what was saved — so a
caller looping over runs stops too. SIGTERM reaches that path only under
:func:`interrupt_signals` (``main`` installs it; Python's default SIGTERM kills the process).

*PPO's rollout in progress* is not saved (SB3 does not save its rollout buffer), so an
interrupted PPO run is saved as of that rollout's start: ``num_timesteps`` is set back to the
count at the rollout's start unless the rollout's update had finished (all its epochs), and
``--resume`` collects that rollout again. An interrupt during a rollout or its update
therefore never leaves transitions counted but not trained on, and one during the last
rollout's update still leaves a run to resume (before, such a run was saved at
``--timesteps`` with a partial last update, and ``--resume`` had nothing left to do). What is
kept of the cut rollout: the epochs of its update that ran (the weights, the optimizer state
and ``_n_updates`` at the interrupt), and the observations ``VecNormalize`` counted while
collecting it.

**Resuming.** ``--resume [PATH]`` (``train(..., resume=PATH)``) continues a run until
``--timesteps`` in total:

==========================  ==================================================================
``PATH``                    resumes from
==========================  ==================================================================
(none)                      the newest (last written) of ``--out``'s ``model.zip`` and
                            ``checkpoints/ALGO_<n>_steps.zip`` of the run its ``config.json``
                            records (``run_id``)
a folder                    the newest of those in that folder (or in it, if it is
                            a ``checkpoints/`` folder)
``ALGO_<n>_steps.zip``      that checkpoint, with its ``ALGO_vecnormalize_<n>_steps.pkl``
``model.zip``               an interrupted (or finished) run's model, with ``vecnormalize.pkl``
                            and, for SAC/TD3, ``replay_buffer.pkl`` if it belongs to it
==========================  ==================================================================

The model is loaded onto the new vector env (``ALGO.load(path, env=vec_env)``: weights,
optimizer state, ``num_timesteps``), the statistics into a ``VecNormalize`` in training mode
(``VecNormalize.load``), and ``learn(timesteps − n, reset_num_timesteps=False)`` continues the
count (checkpoints continue on the uninterrupted run's schedule, replacing the resumed run's
later ones). The run must be the recorded one: ``algo``, ``n_envs``, the wrapper, the full env
config, the hyperparameters and the normalization options are compared with the
``config.json`` beside PATH (``checkpoints/`` has its copy), and a difference is an error
naming the key (exit 2) — give the original command again with ``--resume``; ``--seed``,
``--checkpoint-every``, ``--threads``, ``--verbose`` and the progress bar may change.
``config.json`` records ``resumed_from`` (path, timesteps, the files loaded, the seed of the
resumed part, and the previous ``resumed_from``). Nothing to resume, missing statistics, or a
point already at ``--timesteps`` are errors (exit 2).

*Replay buffer.* SAC/TD3's buffer (up to ``buffer_size`` × 2 × 37 floats, ~90 MB by default)
is saved on interrupt only, never in checkpoints, and is deleted when a run finishes (it would
no longer match ``model.zip``). Resuming from a checkpoint or a finished model starts with an
empty buffer: since ``num_timesteps`` is already past ``learning_starts``, gradient steps
resume at once, sampling (with replacement) a buffer of only the few fresh transitions; the
weights and optimizers are kept. ``resumed_from["replay_buffer"]`` says which case it was.

A run interrupted before its first update (saved at 0 timesteps) has nothing to resume:
``--resume`` starts it afresh, the uninterrupted run bit for bit. Otherwise,
*a resumed run is not bit-identical to an uninterrupted one*, but it is reproducible: two
resumes of one point with one seed are identical (CPU). The differences: the env copies restart
at a reset (SB3's ``load`` discards the last observation; the episodes in progress are lost,
and the resumed part seeds the vector env, torch, numpy and the action space from
``SeedSequence([seed, n])``, not from the generators' states at the interrupt, which are not
saved); a run resumed from a PPO *checkpoint* loses the rollout in progress at the checkpoint
(its transitions are counted in the checkpoint's ``num_timesteps`` but never trained on, as the
rollout buffer is not saved — even a checkpoint on a rollout boundary is written during
collection, before that rollout's update, so a run resumed from ``ppo_64_steps.zip`` of
32-transition rollouts makes one update fewer than the uninterrupted run by the same total;
an interrupted run's ``model.zip`` has no such loss, see *Interrupts*); ``VecNormalize``'s
running discounted return (reward scaling) restarts at 0 while its statistics are kept; and
SAC/TD3 resumed without their buffer learn from a new one.

**Parameter sharing.** Every robot is one slot of one SB3 vector env: ``n_envs`` copies of
the env × ``n_robots`` slots, all acting through the same network. ``--timesteps`` counts
robot transitions, as SB3 does (one env step of 6 robots in 4 copies is 24 timesteps); PPO
rounds it up to whole rollouts of ``n_steps`` × slots.

**Vector env.** ``--vec-env batched`` (the default) steps the ``n_envs`` swarms as one
:class:`~swarm_env.vector.BatchedSwarmEnv` through :class:`agents.vec_env.BatchedVecEnv`, with
the action wrapper and the shield batched (:class:`~swarm_env.vector.BatchedVelocityBounds`,
:class:`~swarm_env.vector.BatchedSafetyShield`);
``--vec-env supersuit`` is the SuperSuit chain of :mod:`agents.envs`. Both give the same slots,
observations, rewards and episode ends for the same seeds and actions (tested slot for slot
for every ``--wrapper``), so a model trained on either evaluates the same way
(``baselines.evaluate --model``). Their episodes differ after a swarm's first one: the batched
env reseeds swarm b's k-th automatic reset with seed + b + k·n_envs, SuperSuit continues each
copy's generator. ``config.json`` records ``vec_env``, a
resume key; resuming without ``--vec-env`` continues on the recorded one (a run saved before
the key existed was SuperSuit).

**Disabled robots.** Black death (SuperSuit's, fixed, see :mod:`agents.envs`; the batched
adapter does the same): a collided robot's slot keeps receiving an all-zero observation and a zero
reward until the episode ends, and the actions the policy outputs for it are ignored (never sent
to the env). The collision step itself carries the robot's real observation and the penalty.

**Actions.** By default the env is wrapped in :class:`~swarm_env.wrappers.VelocityBounds`
(``--wrapper pso``: the policy outputs the normalized term a ∈ [-1, 1]², and the wrapper sends
u[k+1] = ω u[k] + ĉ a, which obeys the paper's speed and acceleration bounds by construction);
``--wrapper clip`` has it output velocities projected into the reachable set, ``--wrapper
none`` trains on raw velocity commands. The wrapper is applied before black death.

**Normalization.** ``--normalize`` (default, every algorithm) wraps the vector env, after
``VecMonitor`` (so the logged episode returns stay raw), in SB3's ``VecNormalize``: running
mean/variance of the observations, clipped at ±``clip_obs`` = 10. The raw observations mix
scales (positions and costs up to ~60 m, sector distances ≤ 3 m, unit directions, 0/1 flags).
The statistics include the all-zero observations of dead slots, consistently in training and
evaluation. ``--normalize-reward`` additionally scales rewards by the running standard
deviation of the discounted return (no shift: the sign of the collision penalty and its ratio
to progress are kept). It defaults to on for PPO and off for SAC/TD3: with Δt = 1 s a robot
gains up to ~2.7 m of progress a step, so discounted returns reach tens, and PPO's value loss
at that scale dominates the gradient norm SB3 clips jointly with the policy loss
(``max_grad_norm`` = 0.5), shrinking policy steps; SAC/TD3 keep SB3's raw-reward default.
``config.json`` records ``normalize``, ``normalize_reward`` and the statistics file, and
``baselines.evaluate --model`` applies the frozen observation statistics (see
:mod:`agents.policy`); the evaluation's fitness never uses rewards.

**Seeding.** SuperSuit's SB3 vector env cannot be seeded through SB3 (``PPO(seed=...)`` raises
``AttributeError``), so the run seeds itself, on either vector env: ``set_random_seed(seed)``
(random, numpy, torch) before the model is built with ``seed=None``, then the model's action
space (SAC/TD3's random warm-up actions) and the vector env (copy i starts from env seed
``seed + i`` at the first reset of ``learn``). Two runs with one seed are identical on CPU.

**Logging.** SB3's logger is pointed into ``--out`` (never SB3's default
``/tmp/SB3-<date>`` folder): TensorBoard event files in ``OUT/tb/ALGO_<k>`` and, with
``--verbose 1``, the usual table on stdout; ``--no-tensorboard`` keeps only stdout. Episode
statistics are per swarm episode (:class:`agents.envs.SwarmEpisodeMonitor`): ``rollout/ep_rew_mean``
is the mean team return (sum over robots) of the last 100 episodes, ``rollout/ep_len_mean`` their
length in env steps, and :class:`EpisodeStats` adds ``rollout/episodes`` (episodes finished so
far), ``rollout/ep_robot_rew_mean`` (mean robot return), ``rollout/ep_fitness_mean`` and
``rollout/ep_collided_mean``.

**Backends.** ``--backend sb3`` (the default) is everything above; ``--backend rllib`` trains
RLlib PPO (:mod:`agents.rllib`: one shared policy, ``--env-runners``, checkpoints, ``--resume``,
``--address``); ``baselines.evaluate --model OUT`` takes the ``--out`` folder of either.

Every env keyword is an option spelled with dashes (``--n-robots``, ``--dt``, ``--dynamics``,
``--max-steps``, ``--course-seed``, ...), as in ``baselines.evaluate``.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import math
import os
import platform
import re
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid
import warnings
import zipfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm_env.cli import check_out, leaf_differences
from swarm_env.config import ConfigError, SwarmConfig
from swarm_env.wrappers import ACTION_WRAPPERS, DEFAULT_MARGIN

ALGOS: tuple[str, ...] = ("ppo", "sac", "td3")
BACKENDS: tuple[str, ...] = ("sb3", "rllib")
# The SB3 backend's vector envs: agents.vec_env.BatchedVecEnv (the default) or the SuperSuit
# chain of agents.envs.make_vec_env (what runs before the choice existed used, so a
# config.json without ``vec_env`` reads as "supersuit"). Both take --shield.
VEC_ENVS: tuple[str, ...] = ("batched", "supersuit")
VEC_ENV_BEFORE_THE_KEY = "supersuit"
DEFAULT_BETA = 0.9  # VelocityBounds' β (--beta)
DEFAULT_CLIP_OBS = 10.0  # VecNormalize's clip of normalized observations (--clip-obs)

# Hyperparameters exposed as options, per algorithm: name -> default. SB3's defaults except
# PPO's rollout (n_steps is per slot: 256 × 24 slots = 6144 transitions per update with the
# default 6 robots × 4 copies, vs SB3's 2048 per slot) and a smaller replay buffer for SAC/TD3
# (300k transitions of 37 floats ≈ 90 MB instead of 1M).
HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    "ppo": {
        "learning_rate": 3e-4,
        "gamma": 0.99,
        "n_steps": 256,
        "batch_size": 512,
        "n_epochs": 10,
        "gae_lambda": 0.95,
        "ent_coef": 0.0,
        "net_arch": [64, 64],
    },
    "sac": {
        "learning_rate": 3e-4,
        "gamma": 0.99,
        "batch_size": 256,
        "buffer_size": 300_000,
        "learning_starts": 100,
        "gradient_steps": 1,
        "net_arch": [256, 256],
    },
    "td3": {
        "learning_rate": 1e-3,
        "gamma": 0.99,
        "batch_size": 256,
        "buffer_size": 300_000,
        "learning_starts": 100,
        "gradient_steps": 1,
        "net_arch": [400, 300],
    },
}


@dataclass
class TrainResult:
    """What :func:`train` produced: the model, where it is saved, and its ``config.json``.

    ``saved`` lists every file written at the end (or at the interrupt) of the run.
    """

    model: Any
    model_path: Path
    config: dict[str, Any]
    saved: list[Path] = field(default_factory=list)


class TrainingInterrupted(KeyboardInterrupt):
    """A ``KeyboardInterrupt`` raised by :func:`train` after it saved the interrupted run."""

    def __init__(self, result: TrainResult) -> None:
        super().__init__(f"training interrupted at {result.config['timesteps_done']} timesteps")
        self.result = result


class ResumeError(ValueError):
    """``--resume`` cannot continue: nothing to resume, missing files, or another run's config."""


REPLAY_BUFFER_FILE = "replay_buffer.pkl"
# What must match between a run and the run it resumes (config.json keys).
RESUME_KEYS: tuple[str, ...] = ("algo", "n_envs", "wrapper", "env", "hyperparameters",
                                "normalize", "normalize_reward", "clip_obs", "shield",
                                "vec_env")
_CHECKPOINT_ZIP = re.compile(r"^(?P<algo>ppo|sac|td3)_(?P<steps>\d+)_steps\.zip$")
# A run's identity: config.json's ``run_id``, drawn by a fresh run and kept by its resumes; the
# SB3 model carries it as an attribute (saved in every zip's ``data``), an RLlib checkpoint in
# its swarm_checkpoint.json. A resume takes only a model of the run its config.json records.
RUN_ID = "run_id"
RUN_ID_ATTRIBUTE = "swarm_run_id"


@dataclass(frozen=True)
class ResumePoint:
    """A model to resume from, the files that go with it, and the config of its run."""

    model: Path
    timesteps: int
    config: dict[str, Any]
    config_path: Path
    vecnormalize: Path | None = None
    replay_buffer: Path | None = None


def _model_data(path: Path) -> dict[str, Any]:
    """The ``data`` entry of an SB3 zip (its JSON attributes; no torch needed)."""
    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
        int(data["num_timesteps"])
    except (zipfile.BadZipFile, KeyError, ValueError, TypeError) as err:
        raise ResumeError(f"--resume: {path} is not an SB3 model zip ({err})") from None
    return data


def _model_timesteps(path: Path) -> int:
    """``num_timesteps`` of an SB3 zip: its checkpoint name's, else its ``data`` entry's."""
    match = _CHECKPOINT_ZIP.match(path.name)
    if match:
        return int(match["steps"])
    return int(_model_data(path)["num_timesteps"])


def _model_run_id(path: Path) -> str | None:
    """The :data:`RUN_ID` of the run that saved an SB3 zip (None: saved before the id existed)."""
    value = _model_data(path).get(RUN_ID_ATTRIBUTE)
    return value if isinstance(value, str) else None


def new_run_id() -> str:
    """A fresh run's id (``config.json``'s ``run_id``), kept by every resume of it."""
    return uuid.uuid4().hex  # os.urandom: no generator of the run is drawn from


def _resume_candidates(folder: Path) -> list[Path]:
    found = [folder / "model.zip"] if (folder / "model.zip").is_file() else []
    for where in (folder, folder / "checkpoints"):
        if where.is_dir():
            found.extend(p for p in where.iterdir() if _CHECKPOINT_ZIP.match(p.name))
    return found


def _config_beside(model: Path) -> Path | None:
    """The ``config.json`` of the run that saved ``model``: beside it, or beside a checkpoint's
    ``checkpoints/`` folder."""
    dirs = [model.parent] + ([model.parent.parent] if _CHECKPOINT_ZIP.match(model.name) else [])
    return next((d / "config.json" for d in dirs if (d / "config.json").is_file()), None)


def _of_its_run(model: Path) -> bool:
    """Whether ``model`` was saved by the run its ``config.json`` records (the same
    ``run_id``; a ``config.json`` recorded before the id existed takes any model: there is
    nothing to tell them apart by)."""
    from agents.policy import load_config

    config_path = _config_beside(model)
    recorded = (load_config(config_path.parent) or {}).get(RUN_ID) if config_path else None
    return recorded is None or _model_run_id(model) == recorded


def find_resume_point(path: str | Path) -> ResumePoint:
    """The point ``--resume`` continues from: ``path`` itself, or the newest model in a folder.

    In a folder, the candidates are its ``model.zip`` and ``ALGO_<n>_steps.zip`` checkpoints (in
    it or in its ``checkpoints/``) saved by the run its ``config.json`` records (the same
    ``run_id``); the newest is the last written (then the most timesteps). The statistics and,
    for a ``model.zip``, the replay buffer are the files saved with it. Raises
    :class:`ResumeError` when there is nothing to resume, a required file is missing, or the
    model is another run's (a ``run_id`` other than its ``config.json``'s).
    """
    from agents.policy import load_config, vecnormalize_file

    target = Path(path)
    if target.is_dir():
        candidates = _resume_candidates(target)
        if not candidates:
            raise ResumeError(f"--resume: nothing to resume in {target} (no model.zip and no "
                              "checkpoints/ALGO_<n>_steps.zip)")
        ours = [p for p in candidates if _of_its_run(p)]
        if not ours:
            names = ", ".join(sorted(str(p.relative_to(target)) for p in candidates))
            were = "was" if len(candidates) == 1 else "were"
            raise ResumeError(f"--resume: nothing to resume in {target}: {names} {were} saved "
                              "by another run than the one its config.json records (which "
                              "saved no model yet); run again without --resume")
        target = max(ours, key=lambda p: (p.stat().st_mtime_ns, _model_timesteps(p)))
    elif not target.is_file():
        raise ResumeError(f"--resume: {target} is neither a model zip nor a run folder")
    timesteps = _model_timesteps(target)
    is_checkpoint = _CHECKPOINT_ZIP.match(target.name) is not None
    config_path = _config_beside(target)
    if config_path is None:
        raise ResumeError(f"--resume: no config.json beside {target}: cannot check that the "
                          "run is the same")
    config = load_config(config_path.parent) or {}
    if not _of_its_run(target):
        raise ResumeError(f"--resume: {target} was saved by another run than the one "
                          f"{config_path} records (run_id {config[RUN_ID]}), so that config "
                          "does not describe it; resume a model of that run, or run again "
                          "without --resume")
    normalized = bool(config.get("normalize") or config.get("normalize_reward"))
    stats = vecnormalize_file(target) if normalized else None
    if normalized and stats is None:
        raise ResumeError(f"--resume: {target} was trained with VecNormalize but its statistics "
                          "are missing (ALGO_vecnormalize_<n>_steps.pkl or vecnormalize.pkl)")
    buffer = None
    if not is_checkpoint:
        recorded = config.get("replay_buffer") or {}
        candidate = target.parent / REPLAY_BUFFER_FILE
        if candidate.is_file() and recorded.get("timesteps") == timesteps:
            buffer = candidate
    return ResumePoint(model=target, timesteps=timesteps, config=config, config_path=config_path,
                       vecnormalize=stats, replay_buffer=buffer)


class _Unset:
    """A ``config.json`` entry one record has and the other lacks."""

    def __repr__(self) -> str:
        return "unset"


UNSET = _Unset()


def config_differences(recorded: dict[str, Any], current: dict[str, Any],
                       keys: Sequence[str] = RESUME_KEYS) -> list[tuple[str, Any, Any]]:
    """``(key, recorded value, current value)`` wherever two ``config.json`` records differ in
    ``keys``, in order; nested entries are named by their dotted path
    (``env.episode.max_steps``) down to where the values stop being two dicts, so a value set
    on one side only is named with both values (``shield``: ``{'margin': 0.05}`` vs ``None``),
    and an entry only one side has is :data:`UNSET` on the other. A record saved before an env
    field or ``vec_env`` existed reads with their defaults.
    """
    def normal(record: dict[str, Any]) -> dict[str, Any]:
        record = dict(record)
        if isinstance(record.get("env"), dict):  # saved before a field was added: its default
            record["env"] = SwarmConfig.current_dict(record["env"])
        record.setdefault("vec_env", VEC_ENV_BEFORE_THE_KEY)  # saved before the choice existed
        return json.loads(json.dumps({k: record.get(k) for k in keys}))

    return leaf_differences(normal(recorded), normal(current), absent=UNSET)


def check_resume_config(recorded: dict[str, Any], current: dict[str, Any],
                        where: str | Path, keys: Sequence[str] = RESUME_KEYS) -> None:
    """ResumeError naming the first ``keys`` entry (default :data:`RESUME_KEYS`) where
    ``current`` differs from ``recorded`` (:func:`config_differences`).

    Both are ``config.json`` records.
    """
    differing = config_differences(recorded, current, keys)
    if differing:
        key, old, new = differing[0]
        rest = [k for k, _, _ in differing[1:]]
        more = f" (and {len(rest)} more: {rest})" if rest else ""
        raise ResumeError(
            f"--resume: {key} is {new!r} here but {old!r} in the run being resumed "
            f"({where}){more}; give the same options as that run"
        )


def resume_seed(seed: int, timesteps: int) -> int:
    """The seed of a run resumed at ``timesteps``: a function of both, unlike ``seed`` alone."""
    import numpy as np

    return int(np.random.SeedSequence([seed, timesteps]).generate_state(1)[0] >> 1)


class _SignalState:
    """Which signal :func:`interrupt_signals` caught first (None: none yet)."""

    def __init__(self) -> None:
        self.signum: int | None = None

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum else "SIGINT"

    @property
    def exit_code(self) -> int:
        """128 + the signal number: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + (self.signum or signal.SIGINT)


@contextlib.contextmanager
def interrupt_signals() -> Iterator[_SignalState]:
    """SIGINT and SIGTERM raise ``KeyboardInterrupt`` (the first one; later ones are ignored).

    So SIGTERM takes the same save-and-stop path in :func:`train` as Ctrl-C. The previous
    handlers are restored on exit. Only in the main thread (elsewhere a no-op).
    """
    state = _SignalState()
    if threading.current_thread() is not threading.main_thread():
        yield state
        return

    def handler(signum: int, frame: Any) -> None:
        if state.signum is None:
            state.signum = signum
            raise KeyboardInterrupt
    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield state
    finally:
        for s, old in previous.items():
            signal.signal(s, old)


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Ignore SIGINT/SIGTERM while saving, so a second Ctrl-C cannot cut a save in half."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, lambda *_: None) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old)


def _signals_postponed() -> contextlib.AbstractContextManager[None]:
    """SIGINT/SIGTERM during the block take effect once it ends, so a checkpoint written during
    training is written whole (a signal inside torch's zip writer raised a ``RuntimeError``
    instead of the interrupt, and the run was recorded as failed):
    :func:`baselines.pool.signals_postponed`."""
    from baselines.pool import signals_postponed

    return signals_postponed()


def _atomic(path: Path, write: Callable[[Any], None]) -> Path:
    """Write ``path`` through ``write(binary file handle)`` to a temporary name, then rename it."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as fh:
            write(fh)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _save_vecnormalize(vec_normalize: Any, path: Path) -> Path:
    import pickle

    return _atomic(path, lambda fh: pickle.dump(vec_normalize, fh))  # = VecNormalize.save


def _checkpoint_callback(save_freq: int, folder: Path, prefix: str, offset_calls: int,
                         stats: bool) -> Any:
    """SB3's ``CheckpointCallback`` naming, with atomic files and a schedule that survives resume.

    A checkpoint is saved when ``offset_calls + n_calls`` is a multiple of ``save_freq``, so a
    resumed run (``offset_calls`` = its start timesteps / slots) saves where the uninterrupted
    run would. The statistics are written before the model.
    """
    from stable_baselines3.common.callbacks import CheckpointCallback

    class Checkpoints(CheckpointCallback):
        def _on_step(self) -> bool:
            if (offset_calls + self.n_calls) % self.save_freq:
                return True
            vec_normalize = self.model.get_vec_normalize_env()
            with _signals_postponed():
                if self.save_vecnormalize and vec_normalize is not None:
                    _save_vecnormalize(vec_normalize, Path(self._checkpoint_path(
                        "vecnormalize_", extension="pkl")))
                _atomic(Path(self._checkpoint_path(extension="zip")), self.model.save)
            return True

    folder.mkdir(parents=True, exist_ok=True)
    return Checkpoints(save_freq, str(folder), name_prefix=prefix, save_vecnormalize=stats)


def _algo_class(algo: str) -> Any:
    import stable_baselines3 as sb3

    return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[algo]


def resolve_hyperparameters(algo: str, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The algorithm's defaults (:data:`HYPERPARAMETERS`) updated by the non-None ``overrides``."""
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {list(ALGOS)}, got {algo!r}")
    params = dict(HYPERPARAMETERS[algo])
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        if key not in params:
            raise ValueError(
                f"hyperparameter {key!r} does not apply to {algo}; known: {sorted(params)}"
            )
        params[key] = list(value) if key == "net_arch" else value
    for key, value in params.items():
        check_hyperparameter(key, value)
    return params


# each hyperparameter's admissible values: (kind, low, high, low inclusive); net_arch apart
_RANGES: dict[str, tuple[type, float, float, bool]] = {
    "learning_rate": (float, 0.0, math.inf, False),
    "gamma": (float, 0.0, 1.0, False),  # (0, 1]
    "gae_lambda": (float, 0.0, 1.0, True),  # [0, 1]
    "ent_coef": (float, 0.0, math.inf, True),
    "n_steps": (int, 1, math.inf, True),
    "batch_size": (int, 1, math.inf, True),
    "n_epochs": (int, 1, math.inf, True),
    "buffer_size": (int, 1, math.inf, True),
    "learning_starts": (int, 0, math.inf, True),
    "gradient_steps": (int, 1, math.inf, True),
    # RLlib's own (agents.rllib)
    "train_batch_size": (int, 1, math.inf, True),
    "clip_range": (float, 0.0, math.inf, False),
    "vf_clip": (float, 0.0, math.inf, False),
    "kl_coeff": (float, 0.0, math.inf, True),
}


def check_hyperparameter(key: str, value: Any) -> None:
    """ValueError naming ``key`` and ``value`` unless the trainer (SB3's or RLlib's) can
    train with it: a nan or a 0 there fails mid-training, and an out-of-range γ trains
    silently on a meaningless return."""
    if key == "net_arch":
        if not value or any(isinstance(w, bool) or not isinstance(w, int) or w < 1
                            for w in value):
            raise ValueError(f"hyperparameter net_arch must be one or more layer widths >= 1, "
                             f"got {value!r}")
        return
    kind, low, high, closed = _RANGES[key]
    number = isinstance(value, int | float) and not isinstance(value, bool)
    if kind is int and not isinstance(value, int):
        number = False
    inside = number and math.isfinite(value) and (low <= value if closed else low < value) \
        and value <= high
    if not inside:
        what = "an integer" if kind is int else "a number"
        span = f"{'[' if closed else '('}{low:g}, {high:g}{']' if high < math.inf else ')'}"
        raise ValueError(f"hyperparameter {key} must be {what} in {span}, got {value!r}")


def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in ("swarm_env", "stable_baselines3", "supersuit", "pettingzoo", "gymnasium",
                 "torch", "numpy", "pymunk"):
        try:
            out[name] = str(__import__(name).__version__)
        except (ImportError, AttributeError):
            out[name] = None
    try:
        out["git_commit"] = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
            cwd=Path(__file__).resolve().parent, timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        out["git_commit"] = None
    return out


def tensorboard_run(folder: Path, name: str, resume: bool = False) -> Path:
    """The TensorBoard folder of a run: ``folder/NAME_<k>``, k one past the latest.

    A resumed run continues the latest ``NAME_<k>`` (its event files go on from the resumed
    step), as SB3 does with ``reset_num_timesteps=False``.
    """
    pattern = re.compile(rf"^{re.escape(name)}_(\d+)$")
    runs = [int(m[1]) for p in (folder.iterdir() if folder.is_dir() else [])
            if (m := pattern.match(p.name)) and p.is_dir()]
    latest = max(runs, default=0)
    return folder / f"{name}_{latest if resume and latest else latest + 1}"


def sb3_logger(out: Path, tb_run: Path | None, verbose: int) -> Any:
    """SB3's logger for a run in ``out``: TensorBoard in ``tb_run`` (if given), stdout if verbose.

    Set with ``model.set_logger``, so ``learn`` never calls SB3's ``configure()`` with no
    folder, which creates ``/tmp/SB3-<date>`` on every run.
    """
    from stable_baselines3.common.logger import configure

    formats = (["stdout"] if verbose >= 1 else []) + (["tensorboard"] if tb_run else [])
    return configure(str(tb_run or out), formats)


def EpisodeStats() -> Any:  # noqa: N802 - a class factory, used like a class
    """An SB3 callback logging per-episode swarm statistics at each rollout's end.

    ``rollout/episodes``: swarm episodes finished so far (one per episode, not per robot slot);
    ``rollout/ep_robot_rew_mean``, ``rollout/ep_fitness_mean``, ``rollout/ep_collided_mean``:
    means over SB3's episode buffer (the last 100 episodes) of the mean robot return, the final
    fitness (eq. 42) and the collided robots, from :class:`agents.envs.SwarmEpisodeMonitor`.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    class _EpisodeStats(BaseCallback):
        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            from agents.envs import SwarmEpisodeMonitor

            env = self.model.get_env()
            while env is not None and not isinstance(env, SwarmEpisodeMonitor):
                env = getattr(env, "venv", None)
            if env is not None:
                self.logger.record("rollout/episodes", env.episodes)
            buffer = list(self.model.ep_info_buffer or [])
            for key, name in (("robot_r", "ep_robot_rew_mean"), ("fitness", "ep_fitness_mean"),
                              ("n_collided", "ep_collided_mean")):
                values = [float(e[key]) for e in buffer if e.get(key) is not None]
                if values:
                    self.logger.record(f"rollout/{name}", math.fsum(values) / len(values))

    return _EpisodeStats()


def RolloutStart() -> Any:  # noqa: N802 - a class factory, used like a class
    """An SB3 callback that notes ``num_timesteps`` and the update count at each rollout's start,
    so that an interrupted on-policy run is saved as of the rollout in progress's start
    (:meth:`reconcile`; the module docstring's *Interrupts*).

    SB3's on-policy loop counts each step of a rollout in ``num_timesteps`` as it is collected
    and trains on the rollout only once it is whole; the rollout buffer is not saved. A model
    saved at an interrupt during a rollout or its update would count transitions no update
    used, and one cut in the last rollout's update would already be at the total.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    class _RolloutStart(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.start: int | None = None  # num_timesteps at the last rollout's start
            self.updates = 0  # the model's _n_updates then

        def _on_rollout_start(self) -> None:
            self.start = int(self.model.num_timesteps)
            self.updates = int(self.model._n_updates)

        def _on_step(self) -> bool:
            return True

        def reconcile(self, model: Any) -> None:
            """Set ``num_timesteps`` back to the last rollout's start unless its update ran to
            the end: the rollout is then collected again. SB3's PPO counts ``_n_updates`` per
            epoch, so the update is whole when it has moved on by ``n_epochs`` (A2C: by one).
            A PPO update stopped early by ``target_kl`` (not one of our hyperparameters) would
            count as cut, and its rollout would be collected again."""
            epochs = int(getattr(model, "n_epochs", 1))
            if self.start is not None and int(model._n_updates) - self.updates < epochs:
                model.num_timesteps = self.start

    return _RolloutStart()


def _write_json(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=1))
    tmp.replace(path)


def check_ppo_rollout(params: dict[str, Any], n_envs: int, n_robots: int) -> None:
    """ValueError naming the option unless SB3's PPO takes this rollout: it normalizes the
    advantages over the rollout and each mini-batch, so both need 2 transitions or more (SB3
    asserts it, with a traceback)."""
    rollout = params["n_steps"] * n_envs * n_robots
    if rollout < 2:
        raise ValueError(
            f"hyperparameter n_steps (--n-steps) {params['n_steps']} gives a PPO rollout of "
            f"{rollout} transition (n_steps × --n-envs {n_envs} × --n-robots {n_robots}); PPO "
            "normalizes the advantages over the rollout and needs at least 2")
    if params["batch_size"] < 2:
        raise ValueError(f"hyperparameter batch_size (--batch-size) must be >= 2 for ppo (it "
                         f"normalizes the advantages per mini-batch), got "
                         f"{params['batch_size']}")


def check_unread_options(wrapper: str, wrapper_max_speed: float | None, beta: float, *,
                         normalize: bool | None = None, clip_obs: float = DEFAULT_CLIP_OBS,
                         cli: bool = False) -> None:
    """ValueError naming each option given away from its default that the run would drop:
    ``wrapper_max_speed`` or ``beta`` with ``wrapper="none"`` (the bare env has no
    VelocityBounds), ``clip_obs`` without ``normalize`` (only observation normalization clips;
    ``normalize=None`` skips that check). ``cli`` spells them as ``agents.train``'s options."""
    bounded = [w for w in ACTION_WRAPPERS if w != "none"]
    unread = []
    if wrapper == "none":
        for option, name, value, default in (
                ("--wrapper-max-speed", "wrapper_max_speed", wrapper_max_speed, None),
                ("--beta", "beta", beta, DEFAULT_BETA)):
            if value == default:
                continue
            if cli:
                unread.append(f"{option} {value} applies to --wrapper {'|'.join(bounded)}, "
                              "not none")
            else:
                unread.append(f"{name}={value!r} applies to wrapper "
                              f"{' or '.join(map(repr, bounded))}, not 'none'")
    if normalize is not None and not normalize and clip_obs != DEFAULT_CLIP_OBS:
        if cli:
            unread.append(f"--clip-obs {clip_obs} applies to --normalize, not --no-normalize")
        else:
            unread.append(f"clip_obs={clip_obs!r} applies to normalize=True, not "
                          "normalize=False")
    if unread:
        raise ValueError("; ".join(unread))


def _settings_record(algo: str, n_envs: int, wrapper: dict[str, Any], config: SwarmConfig,
                     params: dict[str, Any], normalize: bool, normalize_reward: bool,
                     clip_obs: float, shield_margin: float | None,
                     vec_env: str | None) -> dict[str, Any]:
    """The :data:`RESUME_KEYS` entries (and ``backend``) of a run's ``config.json``."""
    return {"backend": "sb3", "algo": algo, "n_envs": n_envs, "wrapper": wrapper,
            "env": config.to_dict(), "hyperparameters": params, "normalize": normalize,
            "normalize_reward": normalize_reward,
            "clip_obs": clip_obs if normalize else None,
            "shield": {"margin": shield_margin} if shield_margin is not None else None,
            "vec_env": vec_env}


def run_settings(algo: str = "ppo", n_envs: int = 4, wrapper: str = "pso",
                 env: dict[str, Any] | None = None, *, wrapper_max_speed: float | None = None,
                 beta: float = DEFAULT_BETA, hyperparameters: dict[str, Any] | None = None,
                 normalize: bool = True, normalize_reward: bool | None = None,
                 clip_obs: float = DEFAULT_CLIP_OBS, shield_margin: float | None = None,
                 vec_env: str | None = "batched") -> dict[str, Any]:
    """What :func:`train` with these arguments records under :data:`RESUME_KEYS` (and
    ``backend``): the settings a resumed run must match, and what :mod:`agents.compare`
    checks a kept run against. Nothing is built but a probe env."""
    from agents.envs import make_env, wrapper_record

    algo = algo.lower()
    params = resolve_hyperparameters(algo, hyperparameters)
    check_unread_options(wrapper, wrapper_max_speed, beta, normalize=bool(normalize),
                         clip_obs=clip_obs)
    if normalize_reward is None:
        normalize_reward = bool(normalize) and algo == "ppo"
    config = SwarmConfig().with_overrides(**dict(env or {}))
    probe = make_env(config, wrapper, wrapper_max_speed, beta, shield=shield_margin is not None,
                     shield_margin=shield_margin or DEFAULT_MARGIN)
    return _settings_record(algo, n_envs, wrapper_record(probe, wrapper, wrapper_max_speed, beta),
                            config, params, bool(normalize), bool(normalize_reward), clip_obs,
                            shield_margin, vec_env)


_SAVED_CHECKPOINT_FILE = re.compile(r"^(ppo|sac|td3)_(vecnormalize_)?\d+_steps\.(zip|pkl)$")
_SAVED_CHECKPOINT_DIR = re.compile(r"^ppo_\d+_steps$")  # agents.rllib's


def previous_run_files(out: Path) -> list[Path]:
    """The files a run of either backend saved in ``out`` that pair with its ``config.json``:
    ``model.zip``, its statistics and replay buffer, SB3's ``checkpoints/ALGO_<n>_steps.zip``
    (and ``.pkl``), RLlib's ``checkpoint/`` and ``checkpoints/ppo_<n>_steps/``, and the copy
    ``checkpoints/config.json``. TensorBoard's ``tb/`` and Ray's ``ray/``, ``rllib/`` are logs,
    not among them."""
    from agents.policy import VECNORMALIZE_FILE
    from agents.rllib import CHECKPOINT, CHECKPOINT_META

    found = [out / name for name in ("model.zip", VECNORMALIZE_FILE, REPLAY_BUFFER_FILE)
             if (out / name).is_file()]
    if (out / CHECKPOINT / CHECKPOINT_META).is_file():
        found.append(out / CHECKPOINT)
    folder = out / "checkpoints"
    for p in sorted(folder.iterdir()) if folder.is_dir() else []:
        if (p.is_file() and (_SAVED_CHECKPOINT_FILE.match(p.name) or p.name == "config.json")
                or _SAVED_CHECKPOINT_DIR.match(p.name) and (p / CHECKPOINT_META).is_file()):
            found.append(p)
    return found


def remove_previous_run(out: Path) -> list[str]:
    """Delete :func:`previous_run_files` (a fresh run in ``out`` does, once it is built); the
    paths removed, relative to ``out``."""
    removed = []
    for p in previous_run_files(out):
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink()
        removed.append(str(p.relative_to(out)))
    return removed


def train(
    algo: str = "ppo",
    timesteps: int = 100_000,
    seed: int = 0,
    n_envs: int = 4,
    wrapper: str = "pso",
    out: str | Path = "runs/ppo",
    env: dict[str, Any] | None = None,
    *,
    wrapper_max_speed: float | None = None,
    beta: float = DEFAULT_BETA,
    hyperparameters: dict[str, Any] | None = None,
    checkpoint_every: int = 0,
    progress_bar: bool = True,
    verbose: int = 1,
    threads: int = 1,
    normalize: bool = True,
    normalize_reward: bool | None = None,
    clip_obs: float = DEFAULT_CLIP_OBS,
    resume: str | Path | bool | None = None,
    shield_margin: float | None = None,
    tensorboard: bool = True,
    vec_env: str | None = None,
) -> TrainResult:
    """Train ``algo`` with parameter sharing and save ``model.zip`` + ``config.json`` in ``out``.

    Args:
        algo: ``"ppo"``, ``"sac"`` or ``"td3"``.
        timesteps: SB3 timesteps, i.e. robot transitions summed over every slot (in total,
            counting those before the resume point).
        seed: seeds python/numpy/torch, the model's action space and the envs (copy i: seed + i).
        n_envs: env copies stepped in this process (each gives ``n_robots`` slots).
        wrapper: ``"pso"`` (default), ``"clip"`` or ``"none"`` (see :func:`agents.envs.make_env`).
        out: output folder; a fresh run replaces the run recorded there (module docstring,
            *One run per folder*).
        env: flat env keywords (``n_robots``, ``dt``, ``max_steps``, ...); default the env's own.
        wrapper_max_speed, beta: VelocityBounds' desired max speed U (default 0.9 × the robot's
            max speed) and β; with ``wrapper="none"`` (no VelocityBounds) any other value than
            the default is a ValueError (:func:`check_unread_options`).
        hyperparameters: overrides of :data:`HYPERPARAMETERS` (None values are ignored).
        checkpoint_every: save a checkpoint every this many timesteps (0: never).
        progress_bar: SB3's tqdm/rich progress bar.
        verbose: SB3 verbosity (0: silent, 1: training stats).
        threads: torch CPU threads.
        normalize: wrap the vec env in ``VecNormalize`` (observations) and save its statistics
            as ``vecnormalize.pkl``.
        normalize_reward: also scale rewards by the discounted return's running std; default
            (None) on for PPO with ``normalize``, off otherwise.
        clip_obs: ``VecNormalize``'s clip of normalized observations (without ``normalize``
            another value than the default is a ValueError: nothing would clip).
        resume: continue from a checkpoint or an interrupted run (:func:`find_resume_point`):
            a model zip or a folder, or True for the newest in ``out``; the other arguments
            must describe the same run (:func:`check_resume_config`).
        shield_margin: train behind a :class:`~swarm_env.wrappers.SafetyShield` of this margin
            (m); None: no shield. Recorded as ``config.json``'s ``shield``.
        tensorboard: write TensorBoard event files in ``out/tb/ALGO_<k>`` (module docstring,
            *Logging*); False: stdout only. Either way nothing is written outside ``out``.
        vec_env: ``"batched"`` (:class:`agents.vec_env.BatchedVecEnv`) or ``"supersuit"``
            (:func:`agents.envs.make_vec_env`); None: the resumed run's (``"supersuit"`` if
            its config.json predates the key), else ``"batched"`` (module docstring,
            *Vector env*). Recorded as ``vec_env``.

    Raises:
        TrainingInterrupted: on KeyboardInterrupt during training, after saving the run
            (``status`` ``"interrupted"``); its ``result`` is what was saved.
        ResumeError: ``resume`` finds nothing, or a run that differs from these arguments.
    """
    from agents.envs import SwarmEpisodeMonitor, make_env, make_vec_env, wrapper_record

    algo = algo.lower()
    params = resolve_hyperparameters(algo, hyperparameters)
    if not isinstance(timesteps, int) or timesteps < 1:
        raise ValueError(f"timesteps must be an integer >= 1, got {timesteps!r}")
    for name, value, least in (("seed", seed, 0), ("n_envs", n_envs, 1), ("threads", threads, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
    if checkpoint_every < 0:
        raise ValueError(f"checkpoint_every must be >= 0, got {checkpoint_every!r}")
    if normalize_reward is None:
        normalize_reward = bool(normalize) and algo == "ppo"
    normalize, normalize_reward = bool(normalize), bool(normalize_reward)
    if not clip_obs > 0:
        raise ValueError(f"clip_obs must be > 0, got {clip_obs!r}")
    check_unread_options(wrapper, wrapper_max_speed, beta, normalize=normalize,
                         clip_obs=clip_obs)
    if tensorboard and importlib.util.find_spec("tensorboard") is None:
        raise ValueError("tensorboard=True but the tensorboard package is not installed "
                         "(install the rl extra, or pass --no-tensorboard)")
    env_overrides = dict(env or {})
    config = SwarmConfig().with_overrides(**env_overrides)
    if algo == "ppo":
        check_ppo_rollout(params, n_envs, config.n_robots)
    shield = {"shield": shield_margin is not None, "shield_margin": shield_margin or DEFAULT_MARGIN}
    if vec_env is not None and vec_env not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {list(VEC_ENVS)}, got {vec_env!r}")
    probe = make_env(config, wrapper, wrapper_max_speed, beta, **shield)  # validates it now
    out = check_out(out)
    point = None
    if resume is not None and resume is not False:
        point = find_resume_point(out if resume is True else resume)
        if vec_env is None:  # continue on the recorded run's vector env
            vec_env = point.config.get("vec_env", VEC_ENV_BEFORE_THE_KEY)
    if vec_env is None:
        vec_env = "batched"
    settings = _settings_record(
        algo, n_envs, wrapper_record(probe, wrapper, wrapper_max_speed, beta), config, params,
        normalize, normalize_reward, clip_obs, shield_margin, vec_env)
    if point is not None:
        n_slots = n_envs * config.n_robots
        check_resume_config(point.config, settings, point.config_path)
        if point.timesteps >= timesteps:
            cut = " (a run interrupted after collecting them: its last update may be cut " \
                "short; run again without --resume to train it whole)" if point.config.get(
                    "status") == "interrupted" else ""
            raise ResumeError(f"--resume: {point.model} is already at {point.timesteps} "
                              f"timesteps >= --timesteps {timesteps}; ask for a larger "
                              f"total{cut}")
        if point.timesteps % n_slots:
            raise ResumeError(f"--resume: {point.model} has {point.timesteps} timesteps, not a "
                              f"multiple of the {n_slots} slots")
        if point.timesteps == 0:  # interrupted in its first rollout: nothing was trained, so
            point = None          # start it afresh, the uninterrupted run bit for bit

    # Build the vector env and the model before anything in ``out`` is touched: a command
    # rejected here (by SB3, the env or the statistics file) leaves the folder as it was.
    import torch
    from stable_baselines3.common.callbacks import ProgressBarCallback
    from stable_baselines3.common.utils import set_random_seed

    from agents.policy import VECNORMALIZE_FILE, load_config

    torch.set_num_threads(threads)
    vec_name = vec_env
    if vec_name == "batched":
        from agents.vec_env import BatchedVecEnv

        vec_env = SwarmEpisodeMonitor(BatchedVecEnv(
            n_envs, wrapper=wrapper, wrapper_max_speed=wrapper_max_speed, beta=beta,
            shield_margin=shield_margin, config=config), n_envs)
    else:
        vec_env = make_vec_env(
            lambda: make_env(config, wrapper, wrapper_max_speed, beta, **shield), n_envs)
    try:
        stats_file = None
        if normalize or normalize_reward:
            from stable_baselines3.common.vec_env import VecNormalize

            stats_file = VECNORMALIZE_FILE
            with warnings.catch_warnings():  # SB3 probes render_mode again, SuperSuit lacks it
                warnings.filterwarnings("ignore",
                                        message="The `render_mode` attribute is not defined")
                if point is not None:
                    vec_env = VecNormalize.load(str(point.vecnormalize), vec_env)
                    vec_env.training = True
                else:
                    vec_env = VecNormalize(vec_env, norm_obs=normalize,
                                           norm_reward=normalize_reward, clip_obs=clip_obs,
                                           gamma=params["gamma"])

        start_steps = point.timesteps if point else 0
        run_seed = resume_seed(seed, start_steps) if point else seed
        set_random_seed(run_seed)
        if point is None:
            kwargs = {k: v for k, v in params.items() if k != "net_arch"}
            kwargs["policy_kwargs"] = {"net_arch": list(params["net_arch"])}
            model = _algo_class(algo)(
                "MlpPolicy",
                vec_env,
                seed=None,  # SuperSuit's vec env cannot take SB3's seed; seeded below
                device="cpu",
                verbose=verbose,
                **kwargs,
            )
        else:  # weights, optimizer state and num_timesteps; load() forces an env reset
            model = _algo_class(algo).load(point.model, env=vec_env, device="cpu",
                                           verbose=verbose)
            if point.replay_buffer is not None:
                model.load_replay_buffer(point.replay_buffer)
        model.action_space.seed(run_seed)
        vec_env.seed(run_seed)  # applied at learn()'s first reset
        run_id = point.config.get(RUN_ID) if point is not None else new_run_id()
        if run_id is not None:  # None: a run recorded before the id existed, resumed
            setattr(model, RUN_ID_ATTRIBUTE, run_id)  # saved in every zip of the run

        # A fresh run replaces the run recorded in ``out``: its models, statistics and
        # checkpoints go, so none of them can be taken for this run's (module docstring).
        out.mkdir(parents=True, exist_ok=True)
        previous = None
        if point is None:
            before = load_config(out) or {}
            removed = remove_previous_run(out)
            if removed:
                previous = {"status": before.get("status"), RUN_ID: before.get(RUN_ID),
                            "removed": removed}
        tb_run = tensorboard_run(out / "tb", algo, resume=point is not None) if tensorboard \
            else None
        model.set_logger(sb3_logger(out, tb_run, verbose))
    except BaseException:
        vec_env.close()
        raise

    record: dict[str, Any] = {
        "algo": algo,
        "timesteps": timesteps,
        "seed": seed,
        "n_envs": n_envs,
        "n_slots": vec_env.num_envs,
        "wrapper": settings["wrapper"],
        "shield": settings["shield"],
        "vec_env": vec_name,
        "env": config.to_dict(),
        "env_overrides": {k: list(v) if isinstance(v, tuple) else v
                          for k, v in env_overrides.items()},
        "hyperparameters": params,
        "normalize": normalize,
        "normalize_reward": normalize_reward,
        "clip_obs": settings["clip_obs"],
        "vecnormalize": stats_file,
        "checkpoint_every": checkpoint_every,
        "backend": "sb3",
        "tensorboard": str(tb_run.relative_to(out)) if tb_run is not None else None,
        "model": "model.zip",
        RUN_ID: run_id,
        "status": "running",
        "versions": _versions(),
        "command": list(sys.argv),
    }
    if previous is not None:
        record["previous_run"] = previous
    if point is not None:
        record["resumed_from"] = {
            "path": str(point.model),
            "timesteps": point.timesteps,
            "status": point.config.get("status"),
            "vecnormalize": str(point.vecnormalize) if point.vecnormalize else None,
            "replay_buffer": str(point.replay_buffer) if point.replay_buffer else None,
            "seed": run_seed,
            "previous": point.config.get("resumed_from"),
        }
    _write_json(out / "config.json", record)
    callbacks = []
    if checkpoint_every:
        save_freq = max(1, checkpoint_every // vec_env.num_envs)
        callbacks.append(_checkpoint_callback(save_freq, out / "checkpoints", algo,
                                              start_steps // vec_env.num_envs,
                                              stats_file is not None))
        _write_json(out / "checkpoints" / "config.json", record)
    callbacks.append(EpisodeStats())
    bar = ProgressBarCallback() if progress_bar else None  # ours, to close it on interrupt
    if bar is not None:
        callbacks.append(bar)

    start = time.perf_counter()
    interrupted = False
    stores = _StoreCounter(getattr(model, "replay_buffer", None))
    rollouts = RolloutStart() if getattr(model, "rollout_buffer", None) is not None else None
    if rollouts is not None:  # on-policy (PPO): an interrupt goes back to its rollout's start
        callbacks.append(rollouts)
    try:
        try:
            model.learn(timesteps - start_steps, callback=callbacks or None, tb_log_name=algo,
                        reset_num_timesteps=point is None)
        except KeyboardInterrupt:
            interrupted = True
            stores.reconcile(model, start_steps, vec_env.num_envs)
            if rollouts is not None:
                rollouts.reconcile(model)
        finally:
            stores.detach()
            if bar is not None and hasattr(bar, "pbar"):
                bar.pbar.close()
        wall = time.perf_counter() - start
        with _signals_deferred():
            saved = _save_run(model, vec_env, out, stats_file, interrupted)
    except Exception as err:
        record.update(status="failed", error=f"{type(err).__name__}: {err}")
        _write_json(out / "config.json", record)
        raise
    finally:
        vec_env.close()
        with contextlib.suppress(Exception):  # flush the TensorBoard files
            model.logger.close()

    done = int(model.num_timesteps)
    session = max(done - start_steps, 0)
    record.update(
        status="interrupted" if interrupted else "done",
        timesteps_done=done,
        wall_time_s=round(wall, 3),
        robot_steps_per_s=round(session / wall, 1) if wall > 0 else None,
        env_steps_per_s=round(session / config.n_robots / wall, 1) if wall > 0 else None,
        saved=[str(p.relative_to(out)) for p in saved],
    )
    if point is not None:
        record["timesteps_this_run"] = session
    buffer = out / REPLAY_BUFFER_FILE
    record["replay_buffer"] = ({"file": REPLAY_BUFFER_FILE, "timesteps": done}
                               if buffer in saved else None)
    _write_json(out / "config.json", record)
    if checkpoint_every:
        _write_json(out / "checkpoints" / "config.json", record)
    result = TrainResult(model=model, model_path=out / "model.zip", config=record, saved=saved)
    if interrupted:
        raise TrainingInterrupted(result)
    return result


class _StoreCounter:
    """Counts a replay buffer's ``add`` calls during ``learn``, so an interrupt can be undone
    to the last stored step.

    SB3's off-policy loop counts a step (``num_timesteps += n_envs``) before it stores the
    step's transitions; a signal landing between the two would save a model one step ahead of
    its replay buffer, and the resumed run would be one step short of transitions.
    :meth:`reconcile` sets ``num_timesteps`` back to the steps whose transitions were stored
    (the unstored step was never trained on and the env is not saved: as if it had not been
    taken). PPO (no replay buffer) needs none of it.
    """

    def __init__(self, buffer: Any) -> None:
        self.buffer, self.adds = buffer, 0
        if buffer is None:
            return
        add = buffer.add

        def counted(*args: Any, **kwargs: Any) -> None:
            add(*args, **kwargs)
            self.adds += 1

        buffer.add = counted  # an instance attribute, removed by detach() before any save

    def reconcile(self, model: Any, start_steps: int, n_envs: int) -> None:
        if self.buffer is not None:
            model.num_timesteps = min(int(model.num_timesteps),
                                      start_steps + self.adds * n_envs)

    def detach(self) -> None:
        if self.buffer is not None:
            vars(self.buffer).pop("add", None)


def _save_run(model: Any, vec_env: Any, out: Path, stats_file: str | None,
              interrupted: bool) -> list[Path]:
    """Save the statistics, (if interrupted) the replay buffer, then ``model.zip``; atomically.

    A finished run deletes the replay buffer an interrupted one left (it no longer matches).
    """
    saved = []
    if stats_file is not None:
        saved.append(_save_vecnormalize(vec_env, out / stats_file))
    buffer = out / REPLAY_BUFFER_FILE
    if interrupted and getattr(model, "replay_buffer", None) is not None:
        saved.append(_atomic(buffer, model.save_replay_buffer))
    elif not interrupted:
        buffer.unlink(missing_ok=True)
    saved.insert(0, _atomic(out / "model.zip", model.save))
    return saved


# --- command line --------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    from swarm_env.cli import add_env_options

    p = argparse.ArgumentParser(prog="python -m agents.train", description=__doc__.split(
        "\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--backend", choices=BACKENDS, default="sb3",
                   help="sb3: stable-baselines3 (any --algo); rllib: RLlib PPO (agents.rllib)")
    p.add_argument("--algo", choices=ALGOS, default="ppo",
                   help="SB3 algorithm (the rllib backend trains ppo)")
    p.add_argument("--timesteps", type=int, default=100_000,
                   help="SB3 timesteps (robot transitions over every slot)")
    p.add_argument("--seed", type=int, default=0, help="seed of torch/numpy/random and the envs")
    p.add_argument("--n-envs", type=int, default=4, help="env copies (n_robots slots each)")
    p.add_argument("--wrapper", choices=ACTION_WRAPPERS, default="pso",
                   help="action wrapper: VelocityBounds mode, or none")
    p.add_argument("--wrapper-max-speed", type=float, default=None,
                   help="VelocityBounds' desired max speed U (default 0.9 × --max-speed; "
                        "not with --wrapper none)")
    p.add_argument("--beta", type=float, default=DEFAULT_BETA,
                   help="VelocityBounds' β (ω = 1 − β; not with --wrapper none)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--checkpoint-every", type=int, default=0, metavar="STEPS",
                   help="save a checkpoint every STEPS timesteps (0: never)")
    p.add_argument("--resume", nargs="?", const=True, default=None, metavar="PATH",
                   help="continue until --timesteps from a checkpoint zip, an interrupted "
                        "run's model.zip, or the newest of those in a folder (no PATH: --out); "
                        "give the original run's options")
    p.add_argument("--no-progress-bar", action="store_true", help="no tqdm/rich progress bar")
    p.add_argument("--verbose", type=int, default=1, help="SB3 verbosity")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--normalize", action=argparse.BooleanOptionalAction, default=True,
                   help="VecNormalize observations; statistics saved as vecnormalize.pkl")
    p.add_argument("--normalize-reward", action=argparse.BooleanOptionalAction, default=None,
                   help="also scale rewards by the discounted return's std "
                        "(None: on for ppo with --normalize, off for sac/td3)")
    p.add_argument("--clip-obs", type=float, default=DEFAULT_CLIP_OBS,
                   help="VecNormalize's clip of normalized observations (with --normalize)")
    p.add_argument("--tensorboard", action=argparse.BooleanOptionalAction, default=True,
                   help="TensorBoard event files in OUT/tb")
    p.add_argument("--shield", action="store_true",
                   help="train behind swarm_env.wrappers.SafetyShield (recorded in config.json)")
    p.add_argument("--shield-margin", type=float, default=None,
                   help=f"the shield's margin, m (with --shield; default {DEFAULT_MARGIN})")
    p.add_argument("--vec-env", choices=VEC_ENVS, default=None,
                   help="sb3: batched (agents.vec_env, default) or supersuit (agents.envs; the "
                        "default when resuming a run recorded with it)")
    hp = p.add_argument_group(
        "hyperparameters (default: per algorithm, see agents.train.HYPERPARAMETERS; "
        "--backend rllib: agents.rllib.HYPERPARAMETERS, SB3's PPO values under the same names)")
    for name, kind, text in (
        ("learning_rate", float, "ppo 3e-4, sac 3e-4, td3 1e-3"),
        ("gamma", float, "discount, 0.99"),
        ("batch_size", int, "ppo 512, sac/td3 256"),
        ("n_steps", int, "ppo: rollout steps per slot, 256"),
        ("n_epochs", int, "ppo: epochs per update, 10"),
        ("gae_lambda", float, "ppo: GAE λ, 0.95"),
        ("ent_coef", float, "ppo: entropy coefficient, 0.0"),
        ("buffer_size", int, "sac/td3: replay buffer, 300000"),
        ("learning_starts", int, "sac/td3: random-action warm-up steps, 100"),
        ("gradient_steps", int, "sac/td3: gradient steps per vector step, 1"),
    ):
        hp.add_argument("--" + name.replace("_", "-"), type=kind, default=None, help=text)
    hp.add_argument("--net-arch", type=int, nargs="+", default=None,
                    help="hidden layer sizes; ppo 64 64, sac 256 256, td3 400 300")
    for name, kind, text in (
        ("train_batch_size", int, "rllib: robot transitions per update, 6144"),
        ("clip_range", float, "rllib: PPO clip, 0.3"),
        ("vf_clip", float, "rllib: value-loss clip, 10"),
        ("kl_coeff", float, "rllib: KL penalty coefficient (0: no KL loss), 0.2"),
    ):
        hp.add_argument("--" + name.replace("_", "-"), type=kind, default=None, help=text)
    ray = p.add_argument_group("rllib backend (agents.rllib)")
    ray.add_argument("--env-runners", type=int, default=1,
                     help="RLlib env runner actors (0: sample in the driver, to debug)")
    ray.add_argument("--address", default=None,
                     help="Ray cluster to join (default: a local Ray with its files in OUT/ray)")
    ray.add_argument("--num-cpus", type=int, default=None,
                     help="CPUs of the local Ray (default: every core; not with --address)")
    add_env_options(p)
    return p


def _train_rllib(args: argparse.Namespace, hyperparameters: dict[str, Any]) -> TrainResult:
    """``--backend rllib``: :func:`agents.rllib.train_rllib` with the command line's options."""
    from agents.rllib import train_rllib
    from swarm_env.cli import env_overrides

    if args.algo != "ppo":
        raise ValueError(f"--backend rllib trains ppo, not --algo {args.algo}")
    ignored = [name for name, value, default in (
        ("--n-envs", args.n_envs, 4), ("--threads", args.threads, 1),
        ("--normalize-reward", args.normalize_reward, None),
        ("--clip-obs", args.clip_obs, DEFAULT_CLIP_OBS),
        ("--vec-env", args.vec_env, None))
        if value != default]
    if ignored:
        raise ValueError(f"options {ignored} apply to --backend sb3 only")
    return train_rllib(
        args.timesteps, args.seed, args.env_runners, args.out, env_overrides(args),
        wrapper=args.wrapper, wrapper_max_speed=args.wrapper_max_speed, beta=args.beta,
        hyperparameters=hyperparameters, checkpoint_every=args.checkpoint_every,
        resume=args.resume, normalize=args.normalize, tensorboard=args.tensorboard,
        address=args.address, num_cpus=args.num_cpus,
        shield_margin=_shield_margin(args), verbose=args.verbose)


def _shield_margin(args: argparse.Namespace) -> float | None:
    """The shield's margin of the command line: None without ``--shield``."""
    if not args.shield:
        return None
    return DEFAULT_MARGIN if args.shield_margin is None else args.shield_margin


def resume_command(argv: Sequence[str]) -> str:
    """The command line that resumes a run started with ``argv``: ``argv`` + ``--resume``."""
    args, skip = [], False
    for i, token in enumerate(argv):
        if skip:
            skip = False
            continue
        if token == "--resume":  # drop an earlier --resume and its PATH, if one follows
            skip = i + 1 < len(argv) and not argv[i + 1].startswith("-")
            continue
        if not token.startswith("--resume="):
            args.append(token)
    return shlex.join(["python", "-m", "agents.train", *args, "--resume"])


def main(argv: Sequence[str] | None = None) -> int:
    """The command line: exit 0 when done, 2 on a usage error, 130/143 when interrupted."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from swarm_env.cli import env_overrides

    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    from agents.rllib import HYPERPARAMETERS as RLLIB_HYPERPARAMETERS

    known = {n for p in HYPERPARAMETERS.values() for n in p} | set(RLLIB_HYPERPARAMETERS)
    given = {k: getattr(args, k) for k in known}
    if args.backend == "rllib":
        names, what = set(RLLIB_HYPERPARAMETERS), "--backend rllib"
    else:
        names, what = set(HYPERPARAMETERS[args.algo]), f"--algo {args.algo}"
    given = {k: v for k, v in given.items() if k in names or v is not None}
    wrong = sorted(k for k, v in given.items() if v is not None and k not in names)
    with interrupt_signals() as caught:
        try:
            if wrong:
                raise ValueError(f"options {wrong} do not apply to {what}")
            if args.shield_margin is not None and not args.shield:
                raise ValueError(f"--shield-margin {args.shield_margin} needs --shield")
            ray_only = [name for name, value, default in (
                ("--env-runners", args.env_runners, 1), ("--address", args.address, None),
                ("--num-cpus", args.num_cpus, None)) if value != default]
            if ray_only and args.backend != "rllib":
                raise ValueError(f"options {ray_only} apply to --backend rllib only")
            # an option the wrapper or the normalization would drop (rllib reads no --clip-obs:
            # _train_rllib names it as sb3-only)
            check_unread_options(args.wrapper, args.wrapper_max_speed, args.beta,
                                 normalize=args.normalize if args.backend == "sb3" else None,
                                 clip_obs=args.clip_obs, cli=True)
            if args.backend == "rllib":
                result = _train_rllib(args, given)
            else:
                result = train(
                args.algo, args.timesteps, args.seed, args.n_envs, args.wrapper, args.out,
                env_overrides(args), wrapper_max_speed=args.wrapper_max_speed, beta=args.beta,
                hyperparameters=given, checkpoint_every=args.checkpoint_every,
                progress_bar=not args.no_progress_bar, verbose=args.verbose,
                threads=args.threads, normalize=args.normalize,
                normalize_reward=args.normalize_reward, clip_obs=args.clip_obs,
                resume=args.resume,
                shield_margin=_shield_margin(args),
                tensorboard=args.tensorboard, vec_env=args.vec_env,
            )
        except TrainingInterrupted as stop:
            c = stop.result.config
            files = ", ".join(str(p) for p in stop.result.saved)
            if c["timesteps_done"] >= c["timesteps"]:  # nothing left for --resume to collect
                print(f"agents.train: {caught.name} after all {c['timesteps']} timesteps were "
                      f"collected ({c['timesteps_done']}), before the run ended (an "
                      f"off-policy run's last gradient steps may be cut short): saved {files} "
                      "(config.json status interrupted); --resume has nothing left to train: "
                      "run again without --resume, or resume to a larger --timesteps",
                      file=sys.stderr)
                return caught.exit_code
            print(f"agents.train: {caught.name} at {c['timesteps_done']} of {c['timesteps']} "
                  f"timesteps: saved {files} (config.json status interrupted); resume with: "
                  f"{resume_command(argv)}", file=sys.stderr)
            return caught.exit_code
        except KeyboardInterrupt:
            print(f"agents.train: {caught.name} before training started; nothing saved",
                  file=sys.stderr)
            return caught.exit_code
        except (ConfigError, ValueError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
    c = result.config
    resumed = (f", resumed from {c['resumed_from']['path']} at {c['resumed_from']['timesteps']}"
               if "resumed_from" in c else "")
    print(f"saved {result.model_path} ({c['timesteps_done']} timesteps{resumed}; "
          f"{c['wall_time_s']:.1f} s, {c['robot_steps_per_s']:.0f} robot steps/s, "
          f"{c['env_steps_per_s']:.0f} env steps/s)")
    return 0


if __name__ == "__main__":
    # Run the imported module's main, so agents.rllib and this CLI share one TrainingInterrupted
    # class (under ``python -m`` this file is also ``__main__``, a second copy of the module).
    from agents.train import main as _main

    raise SystemExit(_main())
