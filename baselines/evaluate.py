"""Evaluate controllers on the swarm course over many repeats (the paper's Figures 5 and 6).

``python -m baselines.evaluate --out results/ideal --dynamics ideal`` runs every selected case
on the same seeds (repeat i uses seed ``--seed`` + i for both the env and the policy), in
parallel over processes, and writes to ``--out``:

=======================  ===========================================================================
file                     contents
=======================  ===========================================================================
``summary.json``         ``{"config": {every option}, "seeds": [...], "cases": {CASE: {...}}}``;
                         per case ``final_fitness``, ``collided``, ``collided_fraction``,
                         ``layers_passed`` as ``{median, q1, q3, mean, min, max}``, the median
                         (and quartile) fitness curve; ``wall_time_s`` of the whole run;
                         with model cases ``model_digests`` (:func:`model_digest` by case)
``episodes.csv``         one row per (case, seed): the final metrics of the episode
``fitness_curves.csv.gz`` one row per (case, seed): the fitness after every step
``fitness.png``          Figure 5: median CoM fitness over time per case, layers dotted
``collisions.png``       Figure 6: median collided vs operational robots per case
``results.md``           the table of results beside the paper's claims (SPEC section 6)
=======================  ===========================================================================

Every env config field is an option spelled like the env keyword with dashes (``--n-robots``,
``--dt``, ``--dynamics``, ``--max-steps``, ``--course-seed``, ``--layer-x`` …), and so are the
controllers' α, β, γ (``--alpha``, ``--beta``, ``--gamma``). A trained model is one more case:
``--model runs/ppo/model.zip`` adds case ``ppo`` (see ``agents``). ``--cases`` takes names
separated by spaces, commas or both (``--cases a,b c``). A controller parameter away from its
default that none of the run's cases reads (``--cases pso --alpha 0.5``: only DVC reads α; a
model case reads none; :data:`baselines.cases.CASE_PARAMS`) is an error before anything runs.

While it runs, and only when writing to a folder, the evaluation keeps a journal, and an
interrupted run can be finished later:

=======================  ===========================================================================
what                     behaviour
=======================  ===========================================================================
``episodes.jsonl``       the journal in ``--out``: one JSON object per line, appended and flushed
                         as each episode finishes. Line 1 is the header ``{"kind": "header",
                         "config": {...}}``: the summary's config without ``workers`` (the one
                         option that cannot change a result). Then ``{"kind": "session"}`` at
                         every start or resume, ``{"kind": "episode", "case", "seed",
                         "fitness", "collided", "final_fitness", "final_collided",
                         "layers_passed", "steps", "session", "elapsed_s"}`` per episode (every
                         field of ``EpisodeResult``; JSON floats round-trip exactly) and
                         ``{"kind": "stop", "signal"}`` on an interrupt. Deleted once the final
                         outputs are written: they hold all of it
Ctrl-C / SIGTERM         workers ignore SIGINT; the parent stops them (``terminate``; a signal
                         during the pool's start waits until it is whole, ``baselines.pool``),
                         keeps the journal, prints one line (``interrupted: kept 312 of 700
                         episodes in OUT/episodes.jsonl; finish with --resume``) and exits 130
                         (SIGINT) or 143 (SIGTERM), with or without ``--workers 1``. A second
                         signal while stopping exits at once. No final outputs are written
``--resume``             reads the journal, checks that its config equals this run's (else exit 2
                         naming every differing key and both values; the env as the whole
                         config its options resolve to), runs only the missing
                         (case, seed) pairs and writes the final outputs: ``episodes.csv`` and
                         ``fitness_curves.csv.gz`` byte-identical to an uninterrupted run's,
                         ``summary.json`` identical but for ``wall_time_s`` (and ``workers``
                         and ``env_overrides``, the finishing session's, if given otherwise).
                         A last line cut
                         mid-write is dropped (that episode runs again). Without a journal: a
                         ``summary.json`` of the same config means the run is complete (exit 0,
                         nothing runs); with neither, the run starts from scratch (said on
                         stderr). Without ``--resume``, a journal holding episodes is an error
                         (exit 2), never overwritten: resume it or delete it
``wall_time_s``          seconds spent running episodes: after a resume, the sum over sessions of
                         each one's time from its start to its last journal line (its last
                         episode or its interrupt), plus the finishing session's
=======================  ===========================================================================

In Python, ``evaluate(cfg, out, resume=True)`` does the same; Ctrl-C raises
:class:`Interrupted` (a ``KeyboardInterrupt``) carrying the counts (only the command line turns
SIGTERM into the same: a library does not take over a process's signals). The episodes run through a
*backend*, a function from the task list and a worker count to an iterator of finished
results, so other executors can be plugged in without touching the journal or the summaries
(:data:`BACKENDS`, :func:`get_backend`). Every backend gives the same CSVs byte for byte (an
episode depends on its seed alone); the journal, ``--resume`` and the interrupt behaviour are
the same:

* ``batched`` (the default, :data:`DEFAULT_BACKEND`): each case's seeds as the envs of one
  batched env per worker chunk (:mod:`baselines.batched_eval`, :mod:`swarm_env.vector`), every
  robot of every env acted on at once; episodes are journaled a chunk (≤ 128 episodes) at a
  time. Learned models, unbatchable policies and env configurations off the batched fast path
  run episode by episode as ``local`` runs them (said on stderr).
* ``local`` (:func:`local_backend`): episode by episode, in one process or a multiprocessing
  pool; every episode journaled as it finishes.
* ``ray``: each episode a Ray task (:mod:`baselines.ray_backend`, imported only then): a local
  Ray of ``--workers`` CPUs, or with ``--address ADDR`` a running cluster.
"""

from __future__ import annotations

import argparse
import csv
import gzip
import hashlib
import io
import json
import multiprocessing as mp
import numbers
import os
import signal
import sys
import threading
import time
import zipfile
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager, nullcontext
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from types import FrameType
from typing import Any, Protocol

import numpy as np

from baselines.cases import (
    ALL_CASES,
    CASE_PARAMS,
    TABLE1_CASES,
    PolicyParams,
    make_policy,
    param_readers,
    unread_params,
)
from baselines.policies import _desired_speed
from baselines.pool import results_of, worker_pool
from swarm_env.cli import add_env_options, check_out, env_overrides, leaf_differences
from swarm_env.config import ConfigError, SwarmConfig
from swarm_env.course import Course
from swarm_env.policy import EpisodeResult, rollout
from swarm_env.wrappers import ACTION_WRAPPERS


@dataclass(frozen=True)
class EvalConfig:
    """One evaluation: which cases, how many repeats, on which env, with which parameters."""

    cases: tuple[str, ...] = TABLE1_CASES
    repeats: int = 100
    seed: int = 0
    workers: int = 0  # 0: every core
    env: dict[str, Any] = field(default_factory=dict)  # flat env keywords
    policy: PolicyParams = field(default_factory=PolicyParams)
    models: dict[str, str] = field(default_factory=dict)  # case key -> model path
    wrapper: str = "pso"  # action wrapper of learned models (ACTION_WRAPPERS, or "auto")

    def __post_init__(self) -> None:
        for name, least in (("repeats", 1), ("seed", 0), ("workers", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) \
                    or value < least:
                raise ConfigError(f"{name} must be an integer >= {least}, got {value!r}")
        if not self.cases:
            raise ConfigError("cases must name at least one case, got none")
        if self.wrapper not in (*ACTION_WRAPPERS, "auto"):
            raise ConfigError(f"wrapper must be one of {[*ACTION_WRAPPERS, 'auto']}, got "
                              f"{self.wrapper!r}")
        shadowed = sorted(set(self.models) & set(ALL_CASES))
        if shadowed:
            raise ConfigError(f"models {shadowed} are named as scripted cases; give the "
                              "models other keys (--model KEY=PATH)")
        known = set(ALL_CASES) | set(self.models)
        unknown = [c for c in self.cases if c not in known]
        if unknown:
            raise ConfigError(f"unknown cases {unknown}; known: {sorted(known)}")
        env = SwarmConfig().with_overrides(**self.env)  # validate the env keywords now
        try:  # the scripted controllers' speed against this env's robots, before any episode
            _desired_speed(self.policy.desired_speed, env.robot.max_speed)
        except ValueError as err:
            raise ConfigError(str(err)) from None

    def check_params_read(self) -> None:
        """ConfigError naming a :class:`PolicyParams` field that differs from its default and
        that none of the cases reads (:func:`baselines.cases.params_read`; a model case reads
        none): the run would drop it silently, e.g. ``alpha`` (DVC's) with ``cases=("pso",)``,
        or run it to no effect (``gamma`` under ``squash="sign"`` with only adapted cases).

        Not part of ``__post_init__``: a run's parameters are shared by all its cases, and
        internal one-case configs derived from a valid run (a backend's warm-up) must build.
        :func:`evaluate`, the command line and :mod:`baselines.sweep` call it before any
        episode runs.
        """
        for name in unread_params(self.policy, self.cases):
            models = [case for case in self.cases if case in self.models]
            note = f" (model cases {models} read no PolicyParams)" if models else ""
            if name == "gamma" and any(name in CASE_PARAMS.get(case, ()) for case in self.cases):
                raise ConfigError(
                    f"PolicyParams.gamma={self.policy.gamma!r} changes no command of the cases "
                    f"{list(self.cases)} under squash='sign': it scales every component of the "
                    "repulsion F_t (eq. 11) alike and sgn (eq. 14) keeps only their signs; it "
                    "matters under squash='tanh' and for the original_rpso cases")
            raise ConfigError(f"PolicyParams.{name}={getattr(self.policy, name)!r} is read by "
                              f"none of the cases {list(self.cases)}{note}; cases that read "
                              f"it: {param_readers(name)}")

    @property
    def seeds(self) -> list[int]:
        return [self.seed + i for i in range(self.repeats)]

    def swarm_config(self) -> SwarmConfig:
        return SwarmConfig().with_overrides(**self.env)

    def to_dict(self) -> dict[str, Any]:
        return {
            "cases": list(self.cases),
            "repeats": self.repeats,
            "seed": self.seed,
            "workers": self.workers,
            "env": self.swarm_config().to_dict(),
            "env_overrides": {k: list(v) if isinstance(v, tuple) else v
                              for k, v in self.env.items()},
            "policy": asdict(self.policy),
            "models": dict(self.models),
            "wrapper": self.wrapper,
        }


# --- one episode (runs in the worker processes) --------------------------------------------
_WORKER_CACHE: dict[str, tuple[Any, Any]] = {}


def make_case(case: str, cfg: EvalConfig) -> tuple[Any, Any]:
    """The env and the policy of one case (a learned model is wrapped as its training was)."""
    import swarm_env

    if case in cfg.models:
        from agents.policy import load_model_case

        return load_model_case(cfg.models[case], cfg.env, wrapper=cfg.wrapper)
    env = swarm_env.parallel_env(**cfg.env)
    return env, make_policy(case, env, cfg.policy)


class EpisodeRunner(Protocol):
    """A study that makes its own episodes but runs them on these backends.

    A task ``(case, seed, runner)`` whose third item has a ``run_episode`` method runs
    ``runner.run_episode(case, seed)`` in the worker (:mod:`baselines.safety` records shield
    interventions this way); the runner must pickle, and it caches what it builds itself.
    """

    def run_episode(self, case: str, seed: int) -> EpisodeResult:
        """One episode of ``case`` seeded ``seed`` (an :class:`EpisodeResult` or a subclass)."""
        ...


Task = tuple[str, int, "EvalConfig | EpisodeRunner"]  # (case, seed, config or runner)
Finished = tuple[str, EpisodeResult]  # (case, result)
Backend = Callable[[Sequence[Task], int], Iterator[Finished]]
"""Runs tasks on ``workers`` workers and yields each result as it finishes, in any order.

On an exception in the consumer the iterator is closed (``GeneratorExit``); on one inside it
(an interrupt while waiting) it propagates. Either way the backend must release its workers
before returning: the journal, the progress bar and the summaries are the caller's."""


_CACHE_SIZE = 16  # (case, config) pairs a worker keeps built


def _run_one(task: Task) -> Finished:
    # a study's own episodes (EpisodeRunner). Duck-typed, not isinstance: under
    # ``python -m baselines.evaluate`` the config's class is ``__main__.EvalConfig``, which Ray
    # pickles by value, so in a Ray worker it is not this module's class.
    if hasattr(task[2], "run_episode"):
        return task[0], task[2].run_episode(task[0], task[1])
    case, seed, cfg = task
    # keyed by the config too: a Ray worker outlives one evaluation (a sweep's cells)
    key = f"{case}\0{cfg!r}"
    if key not in _WORKER_CACHE:
        if len(_WORKER_CACHE) >= _CACHE_SIZE:
            _WORKER_CACHE.clear()
        _WORKER_CACHE[key] = make_case(case, cfg)
    env, policy = _WORKER_CACHE[key]
    return case, rollout(env, policy, seed)


def _init_worker() -> None:
    """One thread per worker: torch reads OMP_NUM_THREADS when imported (by a model case);
    one imported already (a forked parent's) is told directly. Importing torch here would cost
    every pool seconds."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def local_backend(tasks: Sequence[Task], workers: int) -> Iterator[Finished]:
    """The tasks in this process (``workers == 1``) or on a pool of ``workers`` processes."""
    if not tasks:
        return
    if workers == 1:
        _init_worker()
        try:
            for task in tasks:
                yield _run_one(task)
        finally:
            _WORKER_CACHE.clear()
        return
    with worker_pool(min(workers, len(tasks)), initializer=_init_worker) as pool:
        # chunksize 1: each episode comes back (and is journaled) as soon as it finishes
        yield from results_of(pool.imap_unordered(_run_one, tasks, chunksize=1))


def ray_backend(tasks: Sequence[Task], workers: int) -> Iterator[Finished]:
    """The tasks as Ray tasks on a local Ray of ``workers`` CPUs (:mod:`baselines.ray_backend`,
    imported only here: the local path never imports ray)."""
    from baselines.ray_backend import RayBackend

    yield from RayBackend()(tasks, workers)


def batched_backend(tasks: Sequence[Task], workers: int) -> Iterator[Finished]:
    """The tasks through the batched env (:mod:`baselines.batched_eval`, imported only here):
    each case's seeds as the envs of one :class:`~swarm_env.vector.BatchedSwarmEnv` per worker
    chunk, every robot of every env acted on at once; a chunk's episodes are journaled when the
    chunk ends. Learned models and unbatchable policies run episode by episode."""
    from baselines.batched_eval import batched_backend as run_batched

    yield from run_batched(tasks, workers)


BACKENDS: dict[str, Backend] = {"local": local_backend, "ray": ray_backend,
                                "batched": batched_backend}
DEFAULT_BACKEND = "batched"  # the command lines' --backend and the functions' backend=


def get_backend(name: str, address: str | None = None) -> Backend:
    """The backend called ``name`` (a key of :data:`BACKENDS`); ``address``: a Ray cluster's.

    ``ConfigError`` for an unknown name, or an address given to a backend that takes none.
    """
    if name not in BACKENDS:
        raise ConfigError(f"unknown backend {name!r}; known: {', '.join(BACKENDS)}")
    if address is None:
        return BACKENDS[name]
    if name != "ray":
        raise ConfigError(f"--address {address!r} needs --backend ray, got --backend {name}")
    from baselines.ray_backend import RayBackend

    return RayBackend(address)


class Interrupted(KeyboardInterrupt):
    """An evaluation stopped by SIGINT or SIGTERM; what was kept, and where."""

    def __init__(self, signum: int, kept: int, total: int, journal: Path | None) -> None:
        super().__init__(signum, kept, total, journal)
        self.signum, self.kept, self.total, self.journal = signum, kept, total, journal

    @property
    def exit_code(self) -> int:
        """The shell's code for death by this signal: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum

    def __str__(self) -> str:
        head = interrupt_head(self.signum)
        if self.journal is None:
            return f"{head}: {self.kept} of {self.total} episodes had finished; none kept " \
                   "(no output folder)"
        return (f"{head}: kept {self.kept} of {self.total} episodes in {self.journal}; "
                "finish with --resume")


class _Signal(KeyboardInterrupt):
    """SIGINT or SIGTERM turned into an exception by :func:`interrupt_signals`."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def signum_of(err: BaseException) -> int:
    """The signal an interrupt came from (a plain KeyboardInterrupt: SIGINT)."""
    return int(getattr(err, "signum", signal.SIGINT))


def interrupt_head(signum: int) -> str:
    """The first word of a command's interrupt line: ``interrupted``, naming any signal but
    SIGINT (``interrupted (SIGTERM)``)."""
    return "interrupted" if signum == signal.SIGINT else (
        f"interrupted ({signal.Signals(signum).name})")


def cli_signals() -> AbstractContextManager[None]:
    """A command line's signal handling: :func:`interrupt_signals` in the main thread, none
    elsewhere (Python lets only the main thread set handlers; a caller in a thread keeps its
    own)."""
    if threading.current_thread() is threading.main_thread():
        return interrupt_signals()
    return nullcontext()


@contextmanager
def interrupt_signals() -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`_Signal` in the main thread; a second one exits now."""
    fired: list[int] = []

    def handler(signum: int, frame: FrameType | None) -> None:
        if fired:  # stopping already (a worker pool being terminated): do not wait again
            for child in mp.active_children():
                child.kill()  # else they die on a broken pipe, each with a traceback
            print(f"{signal.Signals(signum).name} again: exiting now; the journal keeps "
                  "what had finished", file=sys.stderr)
            os._exit(128 + fired[0])
        fired.append(signum)
        raise _Signal(signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def run_episodes(cfg: EvalConfig, progress: bool = True, *,
                 done: dict[tuple[str, int], EpisodeResult] | None = None,
                 journal: Journal | None = None,
                 backend: Backend = BACKENDS[DEFAULT_BACKEND]) -> dict[str, list[EpisodeResult]]:
    """Run every (case, seed) pair not in ``done``, in parallel; results in seed order per case.

    Each finished episode is appended to ``journal`` (if given) before the next one is taken.
    On SIGINT/SIGTERM the workers are stopped and :class:`Interrupted` is raised.
    """
    results: dict[tuple[str, int], EpisodeResult] = dict(done or {})
    tasks = [(case, seed, cfg) for case in cfg.cases for seed in cfg.seeds
             if (case, seed) not in results]
    total = len(results) + len(tasks)
    workers = cfg.workers or os.cpu_count() or 1
    bar = None
    if progress:
        try:
            from tqdm import tqdm

            bar = tqdm(total=total, initial=total - len(tasks), desc="episodes", unit="ep",
                       file=sys.stderr)
        except ImportError:
            bar = None
    finished = backend(tasks, workers)
    try:
        for case, result in finished:
            record = episode_record(case, result)
            if journal is not None:
                journal.append(record)
            # what the journal holds, so a resumed run computes from the very same values
            results[case, result.seed] = episode_from_record(record)
            if bar is not None:
                bar.update()
    except KeyboardInterrupt as err:
        if isinstance(err, Interrupted):
            raise
        kept = len(results)
        if journal is not None:  # the signal may land between a journal line and `results`:
            kept = journal.episodes()  # count what a resume will find
        raise Interrupted(signum_of(err), kept, total,
                          journal.path if journal is not None else None) from None
    finally:
        close = getattr(finished, "close", None)
        if close is not None:
            close()  # a backend left mid-way releases its workers
        if bar is not None:
            bar.close()
    return {c: [results[c, s] for s in cfg.seeds] for c in cfg.cases}


# --- the journal ---------------------------------------------------------------------------
JOURNAL_NAME = "episodes.jsonl"
# config keys that cannot change a result: the workers, and the env keywords as given
# (``env``, the whole config they resolve to, is compared: ``--dt 1.0``, the default spelled
# out, is the same evaluation as leaving it out)
_NOT_RESULTS = ("workers", "env_overrides")


class ResumeError(ConfigError):
    """A journal or an output folder that cannot be resumed; the message says why and how."""


def result_config(cfg: EvalConfig) -> dict[str, Any]:
    """The config that decides the results (as JSON gives it back): what a resume must match."""
    config = json.loads(json.dumps(cfg.to_dict()))
    for key in _NOT_RESULTS:
        config.pop(key, None)
    return config


def config_differences(old: dict[str, Any], new: dict[str, Any]
                       ) -> list[tuple[str, Any, Any]]:
    """The (dotted key, old value, new value) of every leaf that differs, keys sorted, a key
    one side lacks ``"<absent>"`` there (:func:`swarm_env.cli.leaf_differences`)."""
    return leaf_differences(old, new, absent="<absent>", sort_keys=True)


def differences_text(diffs: Sequence[tuple[str, Any, Any]]) -> str:
    """:func:`config_differences` as a refusal names them: ``key: old there, new now; …``."""
    return "; ".join(f"{k}: {a!r} there, {b!r} now" for k, a, b in diffs)


def _check_same_config(stored: dict[str, Any], cfg: EvalConfig, where: Path) -> None:
    stored = {k: v for k, v in stored.items() if k not in _NOT_RESULTS}
    if isinstance(stored.get("env"), dict):  # saved before a config field existed: its default
        try:
            stored["env"] = json.loads(json.dumps(SwarmConfig.current_dict(stored["env"])))
        except (ConfigError, KeyError, TypeError, ValueError):
            pass  # not a whole config: compared as stored
    diffs = config_differences(stored, result_config(cfg))
    if diffs:
        raise ResumeError(f"cannot resume: {where} is of a different evaluation "
                          f"({differences_text(diffs)}); "
                          "run with the same options, or delete it to start over")


def model_digest(path: str | Path) -> str:
    """sha256 over the files a model case loads from ``path``: an ``agents.train`` model's
    zip, its ``config.json`` and its observation statistics; every file of an RLlib run
    folder. The same path with other contents (a retrained model) gives another digest."""
    from agents.policy import is_rllib_run, model_file, vecnormalize_file

    p = Path(path)
    if is_rllib_run(p):
        files = sorted(f for f in p.rglob("*") if f.is_file())
    else:
        zip_file = model_file(p)
        files = [zip_file, zip_file.parent / "config.json", vecnormalize_file(zip_file)]
    digest = hashlib.sha256()
    for f in files:
        if f is not None and f.is_file():
            digest.update(f.name.encode() + b"\0" + f.read_bytes())
    return digest.hexdigest()


def model_digests(cfg: EvalConfig) -> dict[str, str]:
    """:func:`model_digest` of each model case of ``cfg``, by case key."""
    return {key: model_digest(path) for key, path in sorted(cfg.models.items())}


def _check_same_models(stored: dict[str, str] | None, cfg: EvalConfig, where: Path) -> None:
    """A resume must run the models the episodes of ``where`` (a journal, or a complete
    ``summary.json`` a resume would return) ran: a file changed since then (same path, other
    contents) is a ResumeError naming the case (files written before the digests were kept
    pass unchecked)."""
    if stored is None:
        return
    now = model_digests(cfg)
    changed = [key for key in now if key in stored and stored[key] != now[key]]
    if changed:
        raise ResumeError(f"cannot resume: the model files of {changed} "
                          f"({', '.join(str(cfg.models[k]) for k in changed)}) changed since "
                          f"{where} was written; its episodes ran the old ones: delete it to "
                          "start over")


_EPISODE_FIELDS = tuple(f.name for f in fields(EpisodeResult))


def episode_record(case: str, result: EpisodeResult) -> dict[str, Any]:
    """One journal line's episode: the case and every field of the result, as plain JSON."""
    return {"kind": "episode", "case": case, "seed": int(result.seed),
            "fitness": [float(f) for f in result.fitness],
            "collided": [int(c) for c in result.collided],
            "final_fitness": float(result.final_fitness),
            "final_collided": int(result.final_collided),
            "layers_passed": int(result.layers_passed), "steps": int(result.steps)}


def episode_from_record(record: dict[str, Any]) -> EpisodeResult:
    """The :class:`EpisodeResult` of a journal record (KeyError naming a missing field)."""
    return EpisodeResult(**{name: record[name] for name in _EPISODE_FIELDS})


class Journal:
    """``OUT/episodes.jsonl``, open for appending; one flushed line per finished episode."""

    def __init__(self, path: Path, header: dict[str, Any] | None, session: int) -> None:
        self.path = path
        self.session = session
        self.start = time.perf_counter()
        self._fh = path.open("w" if header is not None else "a", encoding="utf-8")
        if header is not None:
            self._write(header)
        self._write({"kind": "session", "session": session})

    @classmethod
    def new(cls, path: Path, cfg: EvalConfig) -> Journal:
        """A fresh journal of ``cfg`` (replacing any file at ``path``), with the digest of
        every model's files (:func:`model_digest`: a resume refuses a model that changed)."""
        return cls(path, {"kind": "header", "format": "baselines.evaluate", "version": 1,
                          "config": result_config(cfg),
                          "model_digests": model_digests(cfg)}, 0)

    @classmethod
    def reopen(cls, path: Path, state: JournalState) -> Journal:
        """Append the next session to the journal ``state`` was read from."""
        if state.dropped_partial:
            with path.open("r+b") as fh:
                fh.truncate(state.valid_bytes)  # the next line must not extend the cut one
        return cls(path, None, state.sessions)

    def _write(self, record: dict[str, Any]) -> None:
        self._fh.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._fh.flush()  # a killed process loses at most the line being written

    def episodes(self) -> int:
        """How many episodes the journal holds now (every session's), as a resume reads it."""
        self._fh.flush()
        state = read_journal(self.path)
        return 0 if state is None else len(state.episodes)

    def append(self, record: dict[str, Any]) -> None:
        """Journal one finished episode (a dict from :func:`episode_record`)."""
        self._write({**record, "session": self.session,
                     "elapsed_s": round(time.perf_counter() - self.start, 3)})

    def stop(self, signum: int) -> None:
        """Record an interrupt (and the session's time so far)."""
        self._write({"kind": "stop", "session": self.session, "signal": int(signum),
                     "elapsed_s": round(time.perf_counter() - self.start, 3)})

    def close(self) -> None:
        self._fh.close()


@dataclass
class JournalState:
    """What a journal on disk holds."""

    config: dict[str, Any]
    episodes: dict[tuple[str, int], EpisodeResult]
    wall_time: float  # the sum of its sessions' times
    sessions: int
    valid_bytes: int  # the length without a partial last line
    dropped_partial: bool
    model_digests: dict[str, str] | None = None  # None: a journal from before they were kept


def read_journal(path: Path) -> JournalState | None:
    """Parse a journal; None if it holds no complete header line.

    A last line without its newline was cut mid-write and is dropped; any other line that is
    not a journal record is an error (:class:`ResumeError` naming the line).
    """
    data = path.read_bytes()
    cut = data.rfind(b"\n") + 1
    lines = data[:cut].decode("utf-8").splitlines()
    if not lines:
        return None
    records = []
    for number, line in enumerate(lines, 1):
        try:
            record = json.loads(line)
            if not isinstance(record, dict) or "kind" not in record:
                raise ValueError("not a journal record")
        except ValueError as err:
            raise ResumeError(f"{path} line {number} is not a journal record ({err}); "
                              "delete the file to start over") from None
        records.append(record)
    if records[0]["kind"] != "header" or "config" not in records[0]:
        raise ResumeError(f"{path} line 1 is not a journal header; delete the file to start "
                          "over")
    episodes: dict[tuple[str, int], EpisodeResult] = {}
    times: dict[int, float] = {}
    sessions = 0
    for number, record in enumerate(records[1:], 2):
        if record["kind"] == "session":
            sessions += 1
            continue
        session = record.get("session", 0)
        times[session] = max(times.get(session, 0.0), float(record.get("elapsed_s", 0.0)))
        if record["kind"] != "episode":
            continue
        try:
            key, result = (record["case"], int(record["seed"])), episode_from_record(record)
        except KeyError as err:
            raise ResumeError(f"{path} line {number}: episode without field {err}; delete "
                              "the file to start over") from None
        if key in episodes and episodes[key] != result:
            raise ResumeError(f"{path} line {number}: case {key[0]} seed {key[1]} is journaled "
                              "twice with different results")
        episodes[key] = result
    return JournalState(records[0]["config"], episodes, sum(times.values()), sessions, cut,
                        cut < len(data), records[0].get("model_digests"))


def _note(message: str) -> None:
    print(message, file=sys.stderr)


# --- summaries -----------------------------------------------------------------------------
def describe(values: Sequence[float]) -> dict[str, float]:
    """Median, quartiles, mean, min and max of a sample."""
    v = np.asarray(values, dtype=np.float64)
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3), "mean": float(v.mean()),
            "min": float(v.min()), "max": float(v.max())}


def summarize(cfg: EvalConfig, results: dict[str, list[EpisodeResult]],
              wall_time: float) -> dict[str, Any]:
    """The ``summary.json`` document."""
    n = cfg.swarm_config().n_robots
    cases: dict[str, Any] = {}
    for case, episodes in results.items():
        curves = np.array([e.fitness for e in episodes])
        collided = [e.final_collided for e in episodes]
        q1, med, q3 = np.percentile(curves, [25, 50, 75], axis=0)
        cases[case] = {
            "final_fitness": describe([e.final_fitness for e in episodes]),
            "collided": describe(collided),
            "collided_fraction": describe([c / n for c in collided]),
            "operational": describe([n - c for c in collided]),
            "layers_passed": describe([e.layers_passed for e in episodes]),
            "fitness_curve_median": med.round(6).tolist(),
            "fitness_curve_q1": q1.round(6).tolist(),
            "fitness_curve_q3": q3.round(6).tolist(),
            "all_survived_fraction": float(np.mean([c == 0 for c in collided])),
        }
    summary = {
        "config": cfg.to_dict(),
        "seeds": cfg.seeds,
        "n_robots": n,
        "layer_x": list(Course.generate(cfg.swarm_config().course).layer_x),
        "wall_time_s": round(wall_time, 3),
        "cases": cases,
    }
    if cfg.models:  # what the model cases ran (a later --resume refuses other files)
        summary["model_digests"] = model_digests(cfg)
    return summary


def write_outputs(out: Path, cfg: EvalConfig, results: dict[str, list[EpisodeResult]],
                  summary: dict[str, Any], plots: bool = True) -> list[Path]:
    """Write every output file; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "summary.json", out / "episodes.csv", out / "fitness_curves.csv.gz"]
    written[0].write_text(json.dumps(summary, indent=1))
    n = summary["n_robots"]
    with written[1].open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "seed", "final_fitness", "collided", "collided_fraction",
                    "layers_passed", "steps"])
        for case, episodes in results.items():
            for e in episodes:
                w.writerow([case, e.seed, f"{e.final_fitness:.6f}", e.final_collided,
                            f"{e.final_collided / n:.6f}", e.layers_passed, e.steps])
    # mtime=0: the same results give the same bytes
    with gzip.GzipFile(written[2], "wb", mtime=0) as raw, io.TextIOWrapper(raw, newline="") as fh:
        w = csv.writer(fh)
        steps = len(next(iter(results.values()))[0].fitness)
        w.writerow(["case", "seed"] + [f"k{k}" for k in range(steps)])
        for case, episodes in results.items():
            for e in episodes:
                w.writerow([case, e.seed] + [f"{f:.5f}" for f in e.fitness])
    from baselines.claims import claims_markdown

    (out / "results.md").write_text(claims_markdown(summary))
    written.append(out / "results.md")
    if plots:
        from baselines.plots import plot_collisions, plot_fitness

        written.append(plot_fitness(summary, out / "fitness.png"))
        written.append(plot_collisions(summary, out / "collisions.png"))
    return written


def evaluate(cfg: EvalConfig, out: Path | None = None, *, progress: bool = True,
             plots: bool = True, resume: bool = False,
             backend: Backend = BACKENDS[DEFAULT_BACKEND], quiet: bool = False
             ) -> dict[str, Any]:
    """Run the evaluation; write the outputs under ``out`` if given; return the summary.

    With ``out``, finished episodes go to ``out/episodes.jsonl`` as they come, and ``resume``
    finishes the run that journal records (see the module docstring). Raises ConfigError for
    a controller parameter none of the cases reads (:meth:`EvalConfig.check_params_read`),
    :class:`ResumeError` for a journal that does not fit, :class:`Interrupted` on SIGINT or
    SIGTERM (the journal kept). ``quiet`` leaves out the notes on stderr of what a resume
    found (a sweep resumes every cell).
    """
    cfg.check_params_read()  # before the journal is made or anything runs
    start = time.perf_counter()
    note = (lambda message: None) if quiet else _note
    done: dict[tuple[str, int], EpisodeResult] = {}
    earlier = 0.0
    journal: Journal | None = None
    path: Path | None = None
    total = len(cfg.cases) * cfg.repeats
    try:
        if out is not None:
            out = Path(out)
            path = out / JOURNAL_NAME
            state = read_journal(path) if path.exists() else None
            if state is not None and not resume and state.episodes:
                raise ResumeError(
                    f"{path} holds {len(state.episodes)} episodes of an unfinished evaluation: "
                    "add --resume (resume=True) to finish it, or delete it to start over")
            if state is None and resume:
                stored = _complete_summary(out, cfg, note)
                if stored is not None:
                    return stored
                note(f"resume: no journal in {out} ({JOURNAL_NAME}); running from scratch")
            out.mkdir(parents=True, exist_ok=True)
            if state is None or not resume:  # (not resume: a journal without episodes)
                journal = Journal.new(path, cfg)
            else:
                _check_same_config(state.config, cfg, path)
                _check_same_models(state.model_digests, cfg, path)
                if state.dropped_partial:
                    note(f"resume: dropped a partial last line of {path} (cut mid-write; "
                          "that episode runs again)")
                done, earlier = state.episodes, state.wall_time
                stray = sorted(set(done) - {(c, s) for c in cfg.cases for s in cfg.seeds})
                if stray:
                    raise ResumeError(f"{path} holds episodes outside this evaluation "
                                      f"(case, seed): {stray[:5]}; delete it to start over")
                note(f"resume: {len(done)} of {total} episodes done in {path}; running "
                      f"{total - len(done)}")
                journal = Journal.reopen(path, state)
        try:
            results = run_episodes(cfg, progress=progress, done=done, journal=journal,
                                   backend=backend)
        except Interrupted as err:
            if journal is not None:
                journal.stop(err.signum)
            raise
        finally:
            if journal is not None:
                journal.close()
        summary = summarize(cfg, results, earlier + time.perf_counter() - start)
        if out is not None and path is not None:
            write_outputs(out, cfg, results, summary, plots=plots)
            path.unlink()  # the final outputs hold every episode
        return summary
    except KeyboardInterrupt as err:
        if isinstance(err, Interrupted):
            raise
        # before the episodes (reading the journal) or after them (writing the outputs)
        state = read_journal(path) if path is not None and path.exists() else None
        raise Interrupted(signum_of(err), len(state.episodes) if state else 0, total,
                          path if state else None) from None


def _complete_summary(out: Path, cfg: EvalConfig,
                      note: Callable[[str], None] = _note) -> dict[str, Any] | None:
    """The ``summary.json`` in ``out`` if it is of this config (ResumeError if of another)."""
    file = out / "summary.json"
    if not file.exists():
        return None
    stored = json.loads(file.read_text())
    _check_same_config(stored.get("config", {}), cfg, file)
    _check_same_models(stored.get("model_digests"), cfg, file)
    note(f"resume: {out} is already complete ({file} of this config, no journal); "
          "nothing to run")
    return stored


# --- command line --------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m baselines.evaluate", description=__doc__.split(
        "\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--cases", nargs="+", default=list(TABLE1_CASES), metavar="CASE[,CASE]",
                   help=f"cases to run, separated by spaces or commas, of "
                        f"{', '.join(ALL_CASES)} (and model cases)")
    p.add_argument("--repeats", type=int, default=100, help="episodes per case")
    p.add_argument("--seed", type=int, default=0, help="base seed: repeat i uses seed + i")
    p.add_argument("--workers", type=int, default=0,
                   help="processes, or a local Ray's CPUs (0: every core)")
    add_backend_options(p)
    p.add_argument("--model", action="append", default=[], metavar="[CASE=]PATH",
                   help="a trained model (an agents.train SB3 zip or folder, or an RLlib run "
                        "folder) as one more case (default key: its algorithm)")
    p.add_argument("--model-wrapper", choices=ACTION_WRAPPERS, default=None,
                   help="action wrapper of the model (default: as saved beside it, else pso)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--resume", action="store_true",
                   help=f"finish the interrupted run journaled in OUT/{JOURNAL_NAME}")
    pol = p.add_argument_group("controllers")
    d = PolicyParams()
    pol.add_argument("--alpha", type=float, default=d.alpha, help="DVC α (eq. 40)")
    pol.add_argument("--beta", type=float, default=d.beta, help="β (eqs. 33–34)")
    pol.add_argument("--gamma", type=float, default=d.gamma, help="repulsion γ (eq. 11)")
    pol.add_argument("--desired-speed", type=float, default=None,
                     help="desired max speed U (default 0.9 × the robot's max speed)")
    pol.add_argument("--epsilon", type=float, default=d.epsilon, help="floor of s in γ/s")
    pol.add_argument("--squash", choices=["sign", "tanh"], default=d.squash,
                     help="adapted terms' bounding function (eq. 14 or its smooth form)")
    add_env_options(p)
    return p


@contextmanager
def backend_session(name: str, workers: int = 0, address: str | None = None) -> Iterator[None]:
    """Keep one backend session over several evaluations (a Ray started once, not per call).

    For ``"ray"`` a Ray session (``workers`` CPUs, 0: every core, or ``address``) is open for
    the block and every Ray backend inside it uses it; other backends need none.
    """
    if name != "ray":
        yield
        return
    from baselines.ray_backend import ray_session

    with ray_session(workers or os.cpu_count() or 1, address):
        yield


def add_backend_options(parser: argparse.ArgumentParser) -> None:
    """``--backend batched|local|ray`` and ``--address ADDR`` (for ``evaluate``,
    ``reproduce``, ``sweep``)."""
    parser.add_argument("--backend", choices=list(BACKENDS), default=DEFAULT_BACKEND,
                        help="where the episodes run: the batched env (a case's episodes in "
                             "one BatchedSwarmEnv per worker chunk; what it cannot batch runs "
                             "episode by episode), a local process pool, or Ray tasks")
    parser.add_argument("--address", default=None, metavar="ADDR",
                        help="with --backend ray: the Ray cluster to join (e.g. "
                             "ray://head:10001, head:6379 or auto; --workers is then unused); "
                             "default: start a local Ray of --workers CPUs")


def _parse_models(specs: Sequence[str]) -> dict[str, str]:
    """``--model [KEY=]PATH`` options by case key; a key given twice (two models of one
    algorithm: name them) or a scripted case's name is a ConfigError."""
    models: dict[str, str] = {}
    given: dict[str, str] = {}
    for spec in specs:
        if "=" in spec:
            key, path = spec.split("=", 1)
        else:
            path = spec
            key = _model_key(path)
        if not Path(path).exists():
            raise ConfigError(f"--model {spec}: no such file {path}")
        if key in models:
            raise ConfigError(f"--model {spec}: the case key {key!r} is --model "
                              f"{given[key]}'s already; name them, --model KEY=PATH")
        models[key] = path
        given[key] = spec
    return models


def check_models(cfg: EvalConfig) -> None:
    """ConfigError naming the ``--model`` whose case cannot be built on ``cfg``'s env (not a
    model, an unreadable file, observations of another shape): each is loaded once here,
    before any episode runs or the journal is made, instead of failing in a worker after the
    scripted cases were journaled."""
    for key, path in cfg.models.items():
        try:
            make_case(key, cfg)
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as err:
            raise ConfigError(f"--model {key}={path}: {type(err).__name__}: {err}") from None


def _model_key(path: str) -> str:
    """A model's case key: its algorithm from the ``config.json`` beside the zip (or in the
    run folder), lowercased; else the file's stem."""
    p = Path(path)
    cfg = (p if p.is_dir() else p.parent) / "config.json"
    if cfg.exists():
        return str(json.loads(cfg.read_text()).get("algo", "model")).lower()
    return p.stem


def split_cases(values: Sequence[str]) -> list[str]:
    """``["a,b", "c"]`` → ``["a", "b", "c"]`` (first occurrence kept); an empty name is an error."""
    cases: list[str] = []
    for value in values:
        for name in value.split(","):
            name = name.strip()
            if not name:
                raise ConfigError(f"--cases {value!r}: empty case name")
            if name not in cases:
                cases.append(name)
    return cases


def config_from_args(args: argparse.Namespace) -> EvalConfig:
    """The :class:`EvalConfig` of parsed options, checked (ConfigError naming the option, or
    a controller parameter that none of ``--cases`` reads)."""
    models = _parse_models(args.model)
    cases = split_cases(args.cases)
    for key in models:
        if key not in cases:
            cases.append(key)
    if args.model_wrapper and not models:
        raise ConfigError(f"--model-wrapper {args.model_wrapper} needs --model (it wraps "
                          "learned models only)")
    wrapper = args.model_wrapper or "auto"
    cfg = EvalConfig(
        cases=tuple(cases),
        repeats=args.repeats,
        seed=args.seed,
        workers=args.workers,
        env=env_overrides(args),
        policy=PolicyParams(alpha=args.alpha, beta=args.beta, gamma=args.gamma,
                            desired_speed=args.desired_speed, epsilon=args.epsilon,
                            squash=args.squash),
        models=models,
        wrapper=wrapper,
    )
    cfg.check_params_read()
    return cfg


def main(argv: Sequence[str] | None = None) -> int:
    """The command line: 0 done, 2 bad options or an unfit journal, 130/143 interrupted."""
    args = build_parser().parse_args(argv)
    try:
        cfg = config_from_args(args)
        backend = get_backend(args.backend, args.address)
        check_out(args.out)
        check_models(cfg)
    except (ConfigError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    try:
        with cli_signals():
            summary = evaluate(cfg, args.out, progress=not args.quiet,
                               plots=not args.no_plots, resume=args.resume,
                               backend=backend)
    except Interrupted as err:
        print(err, file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt as err:  # a signal outside evaluate (nothing of it was lost)
        print(interrupt_head(signum_of(err)), file=sys.stderr)
        return 128 + signum_of(err)
    except ConfigError as err:  # an unfit journal (ResumeError), a cluster Ray could not join
        print(f"error: {err}", file=sys.stderr)
        return 2
    results = Path(args.out) / "results.md"
    if results.exists():
        print(results.read_text())
    print(f"wall time {summary['wall_time_s']:.1f} s; outputs in {args.out}")
    return 0



if __name__ == "__main__":
    raise SystemExit(main())
