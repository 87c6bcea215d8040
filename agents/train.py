"""Train an RL comparator with stable-baselines3: one policy shared by every robot.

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
                            wall time, steps/s, versions; written at the start (``status``
                            ``"running"``) and completed at the end (``"done"``)
``checkpoints/``            ``ALGO_<timesteps>_steps.zip`` every ``--checkpoint-every`` steps
                            (and ``ALGO_vecnormalize_<timesteps>_steps.pkl`` when normalizing,
                            with a copy of ``config.json`` so a checkpoint evaluates as is)
``tb/``                     TensorBoard logs, only if ``tensorboard`` is installed
==========================  ==================================================================

**Parameter sharing.** Every robot is one slot of one SB3 vector env (SuperSuit, see
:mod:`agents.envs`): ``n_envs`` copies of the env × ``n_robots`` slots, all acting through the
same network. ``--timesteps`` counts robot transitions, as SB3 does (one env step of 6 robots
in 4 copies is 24 timesteps); PPO rounds it up to whole rollouts of ``n_steps`` × slots.

**Disabled robots.** The env is wrapped in SuperSuit's black death (fixed, see
:mod:`agents.envs`): a collided robot's slot keeps receiving an all-zero observation and a zero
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
``AttributeError``), so the run seeds itself: ``set_random_seed(seed)`` (random, numpy, torch)
before the model is built with ``seed=None``, then the model's action space (SAC/TD3's random
warm-up actions) and the vector env (copy i starts from env seed ``seed + i`` at the first
reset of ``learn``). Two runs with one seed are identical on CPU.

Every env keyword is an option spelled with dashes (``--n-robots``, ``--dt``, ``--dynamics``,
``--max-steps``, ``--course-seed``, ...), as in ``baselines.evaluate``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import subprocess
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm_env.config import ConfigError, SwarmConfig

ALGOS: tuple[str, ...] = ("ppo", "sac", "td3")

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
    """What :func:`train` produced: the model, where it is saved, and its ``config.json``."""

    model: Any
    model_path: Path
    config: dict[str, Any]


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
    return params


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


def _write_json(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=1))
    tmp.replace(path)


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
    beta: float = 0.9,
    hyperparameters: dict[str, Any] | None = None,
    checkpoint_every: int = 0,
    progress_bar: bool = True,
    verbose: int = 1,
    threads: int = 1,
    normalize: bool = True,
    normalize_reward: bool | None = None,
    clip_obs: float = 10.0,
    shield_margin: float | None = None,
) -> TrainResult:
    """Train ``algo`` with parameter sharing and save ``model.zip`` + ``config.json`` in ``out``.

    Args:
        algo: ``"ppo"``, ``"sac"`` or ``"td3"``.
        timesteps: SB3 timesteps, i.e. robot transitions summed over every slot.
        seed: seeds python/numpy/torch, the model's action space and the envs (copy i: seed + i).
        n_envs: env copies stepped in this process (each gives ``n_robots`` slots).
        wrapper: ``"pso"`` (default), ``"clip"`` or ``"none"`` (see :func:`agents.envs.make_env`).
        out: output folder.
        env: flat env keywords (``n_robots``, ``dt``, ``max_steps``, ...); default the env's own.
        wrapper_max_speed, beta: VelocityBounds' desired max speed U (default 0.9 × the robot's
            max speed) and β.
        hyperparameters: overrides of :data:`HYPERPARAMETERS` (None values are ignored).
        checkpoint_every: save a checkpoint every this many timesteps (0: never).
        progress_bar: SB3's tqdm/rich progress bar.
        verbose: SB3 verbosity (0: silent, 1: training stats).
        threads: torch CPU threads.
        normalize: wrap the vec env in ``VecNormalize`` (observations) and save its statistics
            as ``vecnormalize.pkl``.
        normalize_reward: also scale rewards by the discounted return's running std; default
            (None) on for PPO with ``normalize``, off otherwise.
        clip_obs: ``VecNormalize``'s clip of normalized observations.
        shield_margin: train behind a :class:`~swarm_env.wrappers.SafetyShield` of this margin
            (m); None: no shield. Recorded as ``config.json``'s ``shield``.
    """
    from agents.envs import make_env, make_vec_env, wrapper_record

    algo = algo.lower()
    params = resolve_hyperparameters(algo, hyperparameters)
    if not isinstance(timesteps, int) or timesteps < 1:
        raise ValueError(f"timesteps must be an integer >= 1, got {timesteps!r}")
    if checkpoint_every < 0:
        raise ValueError(f"checkpoint_every must be >= 0, got {checkpoint_every!r}")
    if normalize_reward is None:
        normalize_reward = bool(normalize) and algo == "ppo"
    normalize, normalize_reward = bool(normalize), bool(normalize_reward)
    if not clip_obs > 0:
        raise ValueError(f"clip_obs must be > 0, got {clip_obs!r}")
    env_overrides = dict(env or {})
    config = SwarmConfig().with_overrides(**env_overrides)
    shield = {"shield": shield_margin is not None, "shield_margin": shield_margin or 1e-3}
    probe = make_env(config, wrapper, wrapper_max_speed, beta, **shield)  # validates it now

    import torch
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.utils import set_random_seed

    torch.set_num_threads(threads)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    from agents.policy import VECNORMALIZE_FILE

    (out / VECNORMALIZE_FILE).unlink(missing_ok=True)  # never pair stale statistics with model.zip
    vec_env = make_vec_env(
        lambda: make_env(config, wrapper, wrapper_max_speed, beta, **shield), n_envs)
    stats_file = None
    if normalize or normalize_reward:
        from stable_baselines3.common.vec_env import VecNormalize

        stats_file = VECNORMALIZE_FILE
        with warnings.catch_warnings():  # SB3 probes render_mode again, SuperSuit lacks it
            warnings.filterwarnings("ignore", message="The `render_mode` attribute is not defined")
            vec_env = VecNormalize(vec_env, norm_obs=normalize, norm_reward=normalize_reward,
                                   clip_obs=clip_obs, gamma=params["gamma"])

    kwargs = {k: v for k, v in params.items() if k != "net_arch"}
    kwargs["policy_kwargs"] = {"net_arch": list(params["net_arch"])}
    tensorboard = importlib.util.find_spec("tensorboard") is not None
    set_random_seed(seed)
    model = _algo_class(algo)(
        "MlpPolicy",
        vec_env,
        seed=None,  # SuperSuit's vec env cannot take SB3's seed; seeded below
        device="cpu",
        verbose=verbose,
        tensorboard_log=str(out / "tb") if tensorboard else None,
        **kwargs,
    )
    model.action_space.seed(seed)
    vec_env.seed(seed)  # applied at learn()'s first reset

    record: dict[str, Any] = {
        "algo": algo,
        "timesteps": timesteps,
        "seed": seed,
        "n_envs": n_envs,
        "n_slots": vec_env.num_envs,
        "wrapper": wrapper_record(probe, wrapper, wrapper_max_speed, beta),
        "shield": {"margin": shield_margin} if shield_margin is not None else None,
        "env": config.to_dict(),
        "env_overrides": {k: list(v) if isinstance(v, tuple) else v
                          for k, v in env_overrides.items()},
        "hyperparameters": params,
        "normalize": normalize,
        "normalize_reward": normalize_reward,
        "clip_obs": clip_obs if normalize else None,
        "vecnormalize": stats_file,
        "checkpoint_every": checkpoint_every,
        "tensorboard": tensorboard,
        "model": "model.zip",
        "status": "running",
        "versions": _versions(),
        "command": list(sys.argv),
    }
    _write_json(out / "config.json", record)
    callbacks = []
    if checkpoint_every:
        save_freq = max(1, checkpoint_every // vec_env.num_envs)
        callbacks.append(CheckpointCallback(save_freq, str(out / "checkpoints"), name_prefix=algo,
                                            save_vecnormalize=stats_file is not None))
        _write_json(out / "checkpoints" / "config.json", record)

    start = time.perf_counter()
    model.learn(timesteps, callback=callbacks or None, progress_bar=progress_bar,
                tb_log_name=algo)
    wall = time.perf_counter() - start
    model_path = out / "model.zip"
    model.save(model_path)
    if stats_file is not None:
        vec_env.save(str(out / stats_file))
    vec_env.close()

    done = int(model.num_timesteps)
    record.update(
        status="done",
        timesteps_done=done,
        wall_time_s=round(wall, 3),
        robot_steps_per_s=round(done / wall, 1),
        env_steps_per_s=round(done / config.n_robots / wall, 1),
    )
    _write_json(out / "config.json", record)
    if checkpoint_every:
        _write_json(out / "checkpoints" / "config.json", record)
    return TrainResult(model=model, model_path=model_path, config=record)


# --- command line --------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    from swarm_env.cli import add_env_options

    p = argparse.ArgumentParser(prog="python -m agents.train", description=__doc__.split(
        "\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--algo", choices=ALGOS, default="ppo", help="SB3 algorithm")
    p.add_argument("--timesteps", type=int, default=100_000,
                   help="SB3 timesteps (robot transitions over every slot)")
    p.add_argument("--seed", type=int, default=0, help="seed of torch/numpy/random and the envs")
    p.add_argument("--n-envs", type=int, default=4, help="env copies (n_robots slots each)")
    p.add_argument("--wrapper", choices=["pso", "clip", "none"], default="pso",
                   help="action wrapper: VelocityBounds mode, or none")
    p.add_argument("--wrapper-max-speed", type=float, default=None,
                   help="VelocityBounds' desired max speed U (default 0.9 × --max-speed)")
    p.add_argument("--beta", type=float, default=0.9, help="VelocityBounds' β (ω = 1 − β)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--checkpoint-every", type=int, default=0, metavar="STEPS",
                   help="save a checkpoint every STEPS timesteps (0: never)")
    p.add_argument("--no-progress-bar", action="store_true", help="no tqdm/rich progress bar")
    p.add_argument("--verbose", type=int, default=1, help="SB3 verbosity")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--normalize", action=argparse.BooleanOptionalAction, default=True,
                   help="VecNormalize observations; statistics saved as vecnormalize.pkl")
    p.add_argument("--normalize-reward", action=argparse.BooleanOptionalAction, default=None,
                   help="also scale rewards by the discounted return's std "
                        "(None: on for ppo with --normalize, off for sac/td3)")
    p.add_argument("--clip-obs", type=float, default=10.0,
                   help="VecNormalize's clip of normalized observations")
    p.add_argument("--shield", action="store_true",
                   help="train behind swarm_env.wrappers.SafetyShield (recorded in config.json)")
    p.add_argument("--shield-margin", type=float, default=1e-3,
                   help="the shield's margin, m (with --shield)")
    hp = p.add_argument_group(
        "hyperparameters (default: per algorithm, see agents.train.HYPERPARAMETERS)")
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
    add_env_options(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from swarm_env.cli import env_overrides

    args = build_parser().parse_args(argv)
    names = set(HYPERPARAMETERS[args.algo])
    given = {k: getattr(args, k) for k in {n for p in HYPERPARAMETERS.values() for n in p}}
    wrong = sorted(k for k, v in given.items() if v is not None and k not in names)
    try:
        if wrong:
            raise ValueError(f"options {wrong} do not apply to --algo {args.algo}")
        result = train(
            args.algo, args.timesteps, args.seed, args.n_envs, args.wrapper, args.out,
            env_overrides(args), wrapper_max_speed=args.wrapper_max_speed, beta=args.beta,
            hyperparameters=given, checkpoint_every=args.checkpoint_every,
            progress_bar=not args.no_progress_bar, verbose=args.verbose, threads=args.threads,
            normalize=args.normalize, normalize_reward=args.normalize_reward,
            clip_obs=args.clip_obs,
            shield_margin=args.shield_margin if args.shield else None,
        )
    except (ConfigError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    c = result.config
    print(f"saved {result.model_path} ({c['timesteps_done']} timesteps in {c['wall_time_s']:.1f} s,"
          f" {c['robot_steps_per_s']:.0f} robot steps/s, {c['env_steps_per_s']:.0f} env steps/s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
