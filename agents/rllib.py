"""Train RLlib PPO on the swarm course: ``python -m agents.train --backend rllib``.

One PPO policy (``"shared"``) acts for every robot: RLlib's new API stack (RLModule, Learner,
EnvRunner) over :class:`agents.rllib_env.SwarmMultiAgentEnv`, the episode-end adapter, with
every robot mapped to the shared module. ``--timesteps`` counts robot transitions
(``count_steps_by="agent_steps"``), as SB3's do, and so do the batch sizes. Training runs
whole ``algo.train()`` iterations until the total reaches ``--timesteps``.

===============================  ===============================================================
in ``--out``                     contents
===============================  ===============================================================
``checkpoint/``                  the final RLlib checkpoint (``Algorithm.save_to_path``) with
                                 ``swarm_checkpoint.json`` (its timesteps) and a copy of
                                 ``config.json``; ``baselines.evaluate --model OUT`` loads it
``checkpoints/ppo_<n>_steps/``   a checkpoint after the first iteration past every
                                 ``--checkpoint-every`` timesteps (0: none), named by the
                                 timesteps it holds
``config.json``                  ``backend: "rllib"``, timesteps, seed, env runners, wrapper,
                                 env config, hyperparameters, the observation scale, versions,
                                 the ``run_id``; ``status`` running → done / interrupted /
                                 failed
``tb/rllib_ppo_<k>/``            TensorBoard: per-episode statistics and the learner's losses
``ray/``                         the local Ray's session files and logs (its ``_temp_dir``)
``rllib/``                       RLlib's (empty) trainable log folder, instead of ~/ray_results
===============================  ===============================================================

**Ray.** A local Ray is started for the run (``num_cpus``: every core, or ``--num-cpus``) with
its temp dir in ``OUT/ray``; when that path is too long for Ray's Unix sockets (107 bytes), a
short symlink in the system temp dir points to it for the run's length and is removed after. With
``--address`` the run joins that cluster instead (its nodes must import this project: the
workers get ``PYTHONPATH`` set to it through the job's ``runtime_env``). If Ray is already
initialized in the process, it is used as is and left running. ``--env-runners 0`` samples in
the driver (to debug; ``ray.init(local_mode=True)`` no longer exists); N > 0 starts N
``MultiAgentEnvRunner`` actors.

**Observations.** RLlib's ``MeanStdFilter`` keeps one filter per agent id, which a policy
evaluated on an unnamed batch of robots cannot reproduce; the adapter instead divides every
observation by a fixed scale from the env (:func:`agents.rllib_env.observation_scale`: lengths
by the course extent, speeds by the robot's max speed, sector distances by the sensor range),
recorded in ``config.json`` and applied again by the evaluation (``--no-normalize``: raw).

**Interrupts and resume** work as for SB3 (:mod:`agents.train`): SIGINT/SIGTERM cuts the
iteration in progress (its samples are lost), saves ``checkpoint/`` with ``status``
``"interrupted"`` and exits 130/143; ``--resume [PATH]`` restores the newest of
``checkpoint/`` and ``checkpoints/*`` of the run ``config.json`` records (its ``run_id``,
which every ``swarm_checkpoint.json`` carries)
(or PATH) — weights, optimizer, connector and metrics state — and continues to ``--timesteps``,
after checking that the run is the recorded one (:data:`RESUME_KEYS`). The resumed session is
seeded with ``agents.train.resume_seed(seed, n)`` (``SeedSequence([seed, n])`` at n timesteps,
recorded as ``resumed_from["seed"]``), as SB3's is: with ``seed`` itself it would replay the
first session's env resets and random stream (earlier versions did).

**Starting and failing.** Every option is checked before anything is written (``--seed`` ≥ 0,
``--num-cpus`` ≥ 1 and at least ``--env-runners``, ``--out`` a folder), and Ray, the algorithm
and a resumed checkpoint's state come before ``config.json``: a run that does not start leaves
``--out``'s run as it was (Ray's logs aside). Once ``config.json`` says ``"running"``, an error
marks it ``"failed"``. A fresh run replaces the run in ``--out`` as SB3's does (its model
files and checkpoints removed, recorded in ``previous_run``; :mod:`agents.train`).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from agents.train import (
    RUN_ID,
    ResumeError,
    TrainingInterrupted,
    TrainResult,
    _signals_deferred,
    _signals_postponed,
    _versions,
    _write_json,
    check_hyperparameter,
    check_out,
    check_resume_config,
    new_run_id,
    remove_previous_run,
    resume_seed,
    tensorboard_run,
)
from swarm_env.config import SwarmConfig
from swarm_env.wrappers import DEFAULT_MARGIN

__all__ = ["HYPERPARAMETERS", "RESUME_KEYS", "find_checkpoint", "ray_session", "run_settings",
           "train_rllib"]

POLICY_ID = "shared"
# RLlib PPO's hyperparameters exposed as options, under SB3's names where they mean the same:
# name -> default. The rollout (6144 robot transitions per update), minibatch, epochs, lr, γ, λ
# and network are agents.train's SB3 PPO defaults; clip_range, vf_clip and kl_coeff are RLlib's.
HYPERPARAMETERS: dict[str, Any] = {
    "learning_rate": 3e-4,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "train_batch_size": 6144,
    "batch_size": 512,
    "n_epochs": 10,
    "clip_range": 0.3,
    "vf_clip": 10.0,
    "kl_coeff": 0.2,
    "ent_coef": 0.0,
    "net_arch": [64, 64],
}
RESUME_KEYS: tuple[str, ...] = ("backend", "algo", "wrapper", "env", "hyperparameters",
                                "normalize", "obs_scale", "shield")
CHECKPOINT = "checkpoint"
CHECKPOINT_META = "swarm_checkpoint.json"
_SOCKET_PATH_MAX = 107  # bytes of sun_path; Ray's longest socket is …/session_<…>/sockets/…
_RAY_SOCKET_SUFFIX = 64  # "/session_2026-12-15_07-43-29_814405_2307/sockets/plasma_store" + slack


def resolve_hyperparameters(overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """:data:`HYPERPARAMETERS` updated by the non-None ``overrides`` (unknown names: error)."""
    params = dict(HYPERPARAMETERS)
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        if key not in params:
            raise ValueError(f"hyperparameter {key!r} does not apply to the rllib backend; "
                             f"known: {sorted(params)}")
        params[key] = list(value) if key == "net_arch" else value
    for key, value in params.items():
        check_hyperparameter(key, value)
    if params["batch_size"] > params["train_batch_size"]:
        raise ValueError(f"batch_size {params['batch_size']} exceeds train_batch_size "
                         f"{params['train_batch_size']}")
    return params


def _env_setup(env: dict[str, Any], wrapper: str, wrapper_max_speed: float | None, beta: float,
               normalize: bool, shield_margin: float | None) -> tuple[SwarmConfig, Any, dict]:
    """The env config, a probe env (which validates the options) and RLlib's ``env_config``."""
    from agents.envs import make_env
    from agents.rllib_env import env_spec, observation_scale

    config = SwarmConfig().with_overrides(**env)
    probe = make_env(config, wrapper, wrapper_max_speed, beta, shield=shield_margin is not None,
                     shield_margin=shield_margin or DEFAULT_MARGIN)
    scale = observation_scale(probe) if normalize else None
    spec = env_spec(config, wrapper, wrapper_max_speed, beta, shield_margin,
                    obs_scale=None if scale is None else scale.tolist())
    return config, probe, spec


def _settings_record(probe: Any, config: SwarmConfig, spec: dict[str, Any],
                     params: dict[str, Any], wrapper: str, wrapper_max_speed: float | None,
                     beta: float, normalize: bool, shield_margin: float | None) -> dict[str, Any]:
    """The :data:`RESUME_KEYS` entries of a run's ``config.json``."""
    from agents.envs import wrapper_record

    return {"backend": "rllib", "algo": "ppo",
            "wrapper": wrapper_record(probe, wrapper, wrapper_max_speed, beta),
            "shield": {"margin": shield_margin} if shield_margin is not None else None,
            "env": config.to_dict(), "hyperparameters": params,
            "normalize": "scale" if normalize else None, "obs_scale": spec["obs_scale"]}


def run_settings(env: dict[str, Any] | None = None, *, wrapper: str = "pso",
                 wrapper_max_speed: float | None = None, beta: float = 0.9,
                 hyperparameters: dict[str, Any] | None = None, normalize: bool = True,
                 shield_margin: float | None = None) -> dict[str, Any]:
    """What :func:`train_rllib` with these arguments records under :data:`RESUME_KEYS`: the
    settings a resumed run must match, and what :mod:`agents.compare` checks a kept run
    against. Nothing is built but a probe env (no Ray)."""
    params = resolve_hyperparameters(hyperparameters)
    config, probe, spec = _env_setup(dict(env or {}), wrapper, wrapper_max_speed, beta,
                                     normalize, shield_margin)
    return _settings_record(probe, config, spec, params, wrapper, wrapper_max_speed, beta,
                            normalize, shield_margin)


def _read_config(folder: Path) -> dict[str, Any]:
    """``folder/config.json`` ({} if there is none)."""
    file = folder / "config.json"
    return json.loads(file.read_text()) if file.is_file() else {}


def _project_root() -> str:
    return str(Path(__file__).resolve().parents[1])


@contextlib.contextmanager
def ray_session(out: Path, address: str | None = None, num_cpus: int | None = None,
                verbose: int = 1) -> Iterator[None]:
    """Ray for one run: a local instance with its files in ``out/ray`` (module docstring).

    With ``address``, join that cluster. Workers import this project (``PYTHONPATH``).
    RLlib's trainable log folder goes to ``out/rllib`` instead of ``~/ray_results``.
    """
    import ray
    import ray.tune.trainable.trainable as trainable

    previous_storage = trainable.DEFAULT_STORAGE_PATH
    trainable.DEFAULT_STORAGE_PATH = str((out / "rllib").resolve())
    if ray.is_initialized():
        try:
            yield
        finally:
            trainable.DEFAULT_STORAGE_PATH = previous_storage
        return
    root = _project_root()
    path = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)
    kwargs: dict[str, Any] = {
        "runtime_env": {"env_vars": {"PYTHONPATH": path, "OMP_NUM_THREADS": "1",
                                     "MKL_NUM_THREADS": "1"}},
        "include_dashboard": False,
        "log_to_driver": verbose >= 1,
        "logging_level": "WARNING",
    }
    link_dir = None
    if address is None:
        temp = (out / "ray").resolve()
        temp.mkdir(parents=True, exist_ok=True)
        if len(str(temp).encode()) + _RAY_SOCKET_SUFFIX > _SOCKET_PATH_MAX:
            link_dir = Path(tempfile.mkdtemp(prefix="swarm-ray-"))
            (link_dir / "r").symlink_to(temp, target_is_directory=True)
            temp = link_dir / "r"
        kwargs.update(_temp_dir=str(temp), num_cpus=num_cpus)
    else:
        kwargs["address"] = address
    from baselines.ray_backend import signal_handlers_kept

    try:
        with signal_handlers_kept():  # ray.init installs its own SIGTERM handler
            ray.init(**kwargs)
        yield
    finally:
        with contextlib.suppress(Exception), signal_handlers_kept():  # and shutdown resets it
            ray.shutdown()
        trainable.DEFAULT_STORAGE_PATH = previous_storage
        if link_dir is not None:
            (link_dir / "r").unlink(missing_ok=True)
            with contextlib.suppress(OSError):
                link_dir.rmdir()


def check_runner_cpus(env_runners: int) -> None:
    """ValueError unless the Ray session holds a CPU for each of ``env_runners`` (RLlib asks
    one per runner and would wait for the missing ones forever, printing nothing)."""
    import ray

    cpus = ray.cluster_resources().get("CPU", 0.0)
    if env_runners > cpus:
        raise ValueError(f"env_runners {env_runners} need {env_runners} CPUs (one each), the "
                         f"Ray session has {cpus:g}: RLlib would wait for them forever (give "
                         "fewer env runners, or a Ray with more CPUs)")


def build_config(spec: dict[str, Any], params: dict[str, Any], seed: int,
                 env_runners: int) -> Any:
    """The ``PPOConfig`` of a run: one shared module, agent-step counting, our env adapter."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    from agents.rllib_env import SwarmMultiAgentEnv

    def to_shared(agent_id: str, episode: Any, **kwargs: Any) -> str:
        return POLICY_ID

    return (
        PPOConfig()
        .environment(SwarmMultiAgentEnv, env_config=spec)
        .env_runners(num_env_runners=env_runners, num_envs_per_env_runner=1,
                     num_cpus_per_env_runner=1)
        .learners(num_learners=0)
        .multi_agent(policies={POLICY_ID}, policy_mapping_fn=to_shared,
                     count_steps_by="agent_steps")
        .training(lr=params["learning_rate"], gamma=params["gamma"],
                  lambda_=params["gae_lambda"],
                  train_batch_size_per_learner=params["train_batch_size"],
                  minibatch_size=params["batch_size"], num_epochs=params["n_epochs"],
                  clip_param=params["clip_range"], vf_clip_param=params["vf_clip"],
                  kl_coeff=params["kl_coeff"], use_kl_loss=params["kl_coeff"] > 0,
                  entropy_coeff=params["ent_coef"])
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=list(params["net_arch"]),
                                                   fcnet_activation="tanh",
                                                   vf_share_layers=False))
        .debugging(seed=seed, log_level="ERROR")
    )


def _checkpoint_steps(folder: Path) -> int:
    meta = folder / CHECKPOINT_META
    if not meta.is_file():
        raise ResumeError(f"--resume: {folder} is not a checkpoint of agents.train --backend "
                          f"rllib (no {CHECKPOINT_META})")
    return int(json.loads(meta.read_text())["timesteps"])


def find_checkpoint(path: str | Path) -> Path:
    """The RLlib checkpoint at ``path``: itself, or the newest of ``checkpoint/`` and
    ``checkpoints/ppo_<n>_steps/`` in a run folder (last written, then most timesteps) saved by
    the run its ``config.json`` records (the same ``run_id``, unless that predates the id)."""
    p = Path(path)
    if (p / CHECKPOINT_META).is_file():
        return p
    candidates = [c for c in [p / CHECKPOINT, *sorted((p / "checkpoints").glob("ppo_*_steps"))]
                  if (c / CHECKPOINT_META).is_file()]
    if not candidates:
        raise ResumeError(f"no RLlib checkpoint in {p} (no {CHECKPOINT}/ or "
                          "checkpoints/ppo_<n>_steps/ with a swarm_checkpoint.json)")
    run_id = _read_config(p).get(RUN_ID)
    if run_id is not None:  # only the run config.json records (None: recorded before the id)
        ours = [c for c in candidates
                if json.loads((c / CHECKPOINT_META).read_text()).get(RUN_ID) == run_id]
        if not ours:
            names = ", ".join(str(c.relative_to(p)) for c in candidates)
            raise ResumeError(f"no RLlib checkpoint of the run {p / 'config.json'} records in "
                              f"{p}: {names} {'was' if len(candidates) == 1 else 'were'} "
                              "saved by another run (that run saved no checkpoint yet); run "
                              "again without --resume")
        candidates = ours
    return max(candidates, key=lambda c: ((c / CHECKPOINT_META).stat().st_mtime_ns,
                                          _checkpoint_steps(c)))


def _save_checkpoint(algo: Any, folder: Path, timesteps: int, iteration: int,
                     record: dict[str, Any]) -> Path:
    """``algo.save_to_path`` into ``folder`` atomically (a temporary folder, then renames)."""
    tmp = folder.with_name(f".{folder.name}.tmp")
    old = folder.with_name(f".{folder.name}.old")
    for stale in (tmp, old):
        shutil.rmtree(stale, ignore_errors=True)
    algo.save_to_path(str(tmp.resolve()))
    _write_json(tmp / "config.json", record)
    _write_json(tmp / CHECKPOINT_META, {"timesteps": timesteps, "iteration": iteration,
                                        RUN_ID: record.get(RUN_ID)})
    if folder.exists():
        os.replace(folder, old)
    os.replace(tmp, folder)
    shutil.rmtree(old, ignore_errors=True)
    return folder


def _agent_steps(result: dict[str, Any]) -> int:
    """Robot transitions sampled in one ``algo.train()`` iteration (summed over robots)."""
    steps = result.get("env_runners", {}).get("num_agent_steps_sampled", {})
    return int(sum(steps.values())) if isinstance(steps, dict) else int(steps)


def _log_iteration(writer: Any, result: dict[str, Any], step: int) -> None:
    """TensorBoard scalars of one iteration, under SB3's names where they mean the same.

    ``rollout/ep_rew_mean`` is RLlib's ``episode_return_mean``: the team return (sum over
    robots) per episode, as :class:`agents.envs.SwarmEpisodeMonitor` logs it for SB3.
    """
    runners = result.get("env_runners", {})
    scalars = {
        "rollout/ep_rew_mean": runners.get("episode_return_mean"),
        "rollout/ep_len_mean": runners.get("episode_len_mean"),
        "rollout/episodes": runners.get("num_episodes_lifetime"),
        "rollout/episodes_this_iter": runners.get("num_episodes"),
    }
    robot = runners.get("agent_episode_returns_mean")
    if isinstance(robot, dict) and robot:
        scalars["rollout/ep_robot_rew_mean"] = math.fsum(robot.values()) / len(robot)
    learner = result.get("learners", {}).get(POLICY_ID, {})
    for key, name in (("policy_loss", "train/policy_loss"), ("vf_loss", "train/value_loss"),
                      ("entropy", "train/entropy"), ("mean_kl_loss", "train/approx_kl"),
                      ("vf_explained_var", "train/explained_variance")):
        scalars[name] = learner.get(key)
    scalars["time/iteration_s"] = result.get("time_this_iter_s")
    for name, value in scalars.items():
        if value is not None and math.isfinite(float(value)):
            writer.add_scalar(name, float(value), step)
    writer.flush()


def train_rllib(
    timesteps: int = 100_000,
    seed: int = 0,
    env_runners: int = 1,
    out: str | Path = "runs/rllib",
    env: dict[str, Any] | None = None,
    *,
    wrapper: str = "pso",
    wrapper_max_speed: float | None = None,
    beta: float = 0.9,
    hyperparameters: dict[str, Any] | None = None,
    checkpoint_every: int = 0,
    resume: str | Path | bool | None = None,
    normalize: bool = True,
    tensorboard: bool = True,
    address: str | None = None,
    num_cpus: int | None = None,
    shield_margin: float | None = None,
    verbose: int = 1,
) -> TrainResult:
    """Train RLlib PPO with one shared policy and save ``checkpoint/`` + ``config.json``.

    Args:
        timesteps: robot transitions in total (counting those before a resume point); the
            last iteration may go past it (whole ``train_batch_size`` rollouts).
        seed: RLlib's ``debugging(seed=...)`` (torch, numpy, the env runners' envs); a
            resumed session's is :func:`agents.train.resume_seed` of it and the timesteps.
        env_runners: remote env runners (0: sample in the driver).
        out: output folder (module docstring).
        env: flat env keywords; wrapper, wrapper_max_speed, beta, shield_margin: as in
            :func:`agents.train.train`.
        hyperparameters: overrides of :data:`HYPERPARAMETERS` (None values ignored).
        checkpoint_every: a checkpoint every this many timesteps (0: none).
        resume: continue from a checkpoint folder or a run folder (True: ``out``).
        normalize: divide observations by :func:`~agents.rllib_env.observation_scale`.
        tensorboard: write ``out/tb/rllib_ppo_<k>``.
        address: a Ray cluster to join (None: a local Ray); num_cpus: the local Ray's CPUs
            (>= 1 and >= ``env_runners``; None: every core; refused with ``address``). The
            Ray session must hold a CPU per env runner (checked once it runs).
        verbose: 1 prints one line per iteration.

    Raises:
        TrainingInterrupted: after saving an interrupted run (``status`` ``"interrupted"``).
        ResumeError: nothing to resume, or a run that differs from these arguments.
    """
    params = resolve_hyperparameters(hyperparameters)
    if not isinstance(timesteps, int) or timesteps < 1:
        raise ValueError(f"timesteps must be an integer >= 1, got {timesteps!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if not isinstance(env_runners, int) or env_runners < 0:
        raise ValueError(f"env_runners must be an integer >= 0, got {env_runners!r}")
    if num_cpus is not None and (isinstance(num_cpus, bool) or not isinstance(num_cpus, int)
                                 or num_cpus < 1):  # 0 would wait forever for a CPU
        raise ValueError(f"num_cpus must be an integer >= 1 (or None: every core), got "
                         f"{num_cpus!r}")
    if num_cpus is not None and address is not None:
        raise ValueError(f"num_cpus {num_cpus} sets the CPUs of a local Ray, but address "
                         f"{address!r} joins a cluster, which has its own: give one or the other")
    if num_cpus is not None and address is None and env_runners > num_cpus:
        raise ValueError(f"env_runners {env_runners} need {env_runners} CPUs of the local Ray "
                         f"(one each), num_cpus is {num_cpus}: RLlib would wait for them forever")
    if checkpoint_every < 0:
        raise ValueError(f"checkpoint_every must be >= 0, got {checkpoint_every!r}")
    env_overrides = dict(env or {})
    config, probe, spec = _env_setup(env_overrides, wrapper, wrapper_max_speed, beta, normalize,
                                     shield_margin)
    settings = _settings_record(probe, config, spec, params, wrapper, wrapper_max_speed, beta,
                                normalize, shield_margin)
    out = check_out(out)
    point, recorded, start_steps, run_seed, run_id = None, {}, 0, seed, new_run_id()
    if resume is not None and resume is not False:
        point = find_checkpoint(out if resume is True else resume)
        recorded = json.loads((point / "config.json").read_text())
        check_resume_config(recorded, settings, point, keys=RESUME_KEYS)
        start_steps = _checkpoint_steps(point)
        if start_steps >= timesteps:
            raise ResumeError(f"--resume: {point} is already at {start_steps} timesteps >= "
                              f"--timesteps {timesteps}; ask for a larger total")
        run_seed = resume_seed(seed, start_steps)  # not the first session's episodes again
        run_id = recorded.get(RUN_ID)  # None: a run recorded before the id existed
    record: dict[str, Any] = {
        "backend": "rllib",
        "algo": "ppo",
        "timesteps": timesteps,
        "seed": seed,
        "env_runners": env_runners,
        "address": address,
        "wrapper": settings["wrapper"],
        "shield": settings["shield"],
        "env": settings["env"],
        "env_overrides": {k: list(v) if isinstance(v, tuple) else v
                          for k, v in env_overrides.items()},
        "hyperparameters": params,
        "normalize": settings["normalize"],
        "obs_scale": settings["obs_scale"],
        "checkpoint_every": checkpoint_every,
        "checkpoint": CHECKPOINT,
        RUN_ID: run_id,
        "status": "running",
        "versions": {**_versions(), "ray": _ray_version()},
        "command": list(sys.argv),
    }
    if point is not None:
        record["resumed_from"] = {"path": str(point), "timesteps": start_steps,
                                  "status": recorded.get("status"), "seed": run_seed,
                                  "previous": recorded.get("resumed_from")}

    done, iteration, saved = start_steps, 0, []
    interrupted, wall, written = False, 0.0, False
    writer = None
    with ray_session(out, address, num_cpus, verbose):
        # Ray, the algorithm and its restored state come first: a run that fails to start
        # leaves ``out``'s run and config.json as they were (it adds only Ray's logs).
        check_runner_cpus(env_runners)
        algo = build_config(spec, params, run_seed, env_runners).build_algo()
        try:
            if point is not None:
                algo.restore_from_path(str(point.resolve()))
                iteration = int(json.loads((point / CHECKPOINT_META).read_text())["iteration"])
            out.mkdir(parents=True, exist_ok=True)
            if point is None:  # a fresh run replaces the run recorded in out (agents.train)
                before = _read_config(out)
                removed = remove_previous_run(out)
                if removed:
                    record["previous_run"] = {"status": before.get("status"),
                                              RUN_ID: before.get(RUN_ID), "removed": removed}
            tb_run = tensorboard_run(out / "tb", "rllib_ppo", resume=point is not None) \
                if tensorboard else None
            record["tensorboard"] = str(tb_run.relative_to(out)) if tb_run is not None else None
            _write_json(out / "config.json", record)
            written = True
            if tb_run is not None:
                from torch.utils.tensorboard import SummaryWriter

                writer = SummaryWriter(log_dir=str(tb_run))
            next_checkpoint = ((done // checkpoint_every + 1) * checkpoint_every
                               if checkpoint_every else None)
            start = time.perf_counter()
            try:
                while done < timesteps:
                    result = algo.train()
                    iteration += 1
                    done += _agent_steps(result)
                    if writer is not None:
                        _log_iteration(writer, result, done)
                    if verbose:
                        ret = result.get("env_runners", {}).get("episode_return_mean", math.nan)
                        print(f"rllib ppo: iteration {iteration}, {done}/{timesteps} timesteps, "
                              f"episode return {ret:.2f}, "
                              f"{result.get('time_this_iter_s', 0):.1f} s", flush=True)
                    if next_checkpoint is not None and done >= next_checkpoint:
                        record["timesteps_done"] = done
                        with _signals_postponed():
                            _save_checkpoint(algo, out / "checkpoints" / f"ppo_{done}_steps",
                                             done, iteration, record)
                        next_checkpoint = (done // checkpoint_every + 1) * checkpoint_every
            except KeyboardInterrupt:
                interrupted = True
            wall = time.perf_counter() - start
            session = done - start_steps
            record.update(
                status="interrupted" if interrupted else "done",
                timesteps_done=done,
                iterations=iteration,
                wall_time_s=round(wall, 3),
                robot_steps_per_s=round(session / wall, 1) if wall > 0 else None,
                env_steps_per_s=(round(session / config.n_robots / wall, 1) if wall > 0
                                 else None),
                saved=[CHECKPOINT],
            )
            if point is not None:
                record["timesteps_this_run"] = session
            with _signals_deferred():
                saved.append(_save_checkpoint(algo, out / CHECKPOINT, done, iteration, record))
                _write_json(out / "config.json", record)
        except Exception as err:
            if written:
                record.update(status="failed", error=f"{type(err).__name__}: {err}")
                _write_json(out / "config.json", record)
            raise
        finally:
            if writer is not None:
                writer.close()
            with contextlib.suppress(Exception):
                algo.stop()
    result = TrainResult(model=None, model_path=out / CHECKPOINT, config=record, saved=saved)
    if interrupted:
        raise TrainingInterrupted(result)
    return result


def _ray_version() -> str | None:
    try:
        import ray

        return str(ray.__version__)
    except ImportError:
        return None
