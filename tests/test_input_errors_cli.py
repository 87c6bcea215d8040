"""Options a run would drop are refused, naming the option and its value, before anything runs:
controller parameters no case reads (``baselines.evaluate``, ``baselines.sweep``), wrapper and
normalization options ``agents.train`` would not apply, and ``baselines.safety`` options that
``--failures`` or ``--report-only`` ignore."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import swarm_env
from agents import train as agents_train
from agents.envs import make_env
from baselines import cases, safety, sweep
from baselines import evaluate as ev
from baselines.cases import ALL_CASES, PolicyParams, make_policy
from swarm_env.config import ConfigError, SwarmConfig

DVC_READERS = "['adapted_rpso_dvc', 'adapted_rpso_dvc_safe']"
ALPHA_PSO = ("PolicyParams.alpha=0.5 is read by none of the cases ['pso']; cases that read it: "
             f"{DVC_READERS}")


def _error(capsys: pytest.CaptureFixture[str]) -> str:
    """The message of stderr's one ``error: …`` line."""
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    return err.removeprefix("error: ").rstrip("\n")


@pytest.fixture
def no_episodes(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if an evaluation gets as far as running episodes."""
    def refuse(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("an episode would run")

    monkeypatch.setattr(ev, "run_episodes", refuse)


# --- 1. controller parameters no case reads ------------------------------------------------
# a value away from the default for every PolicyParams field
CHANGED: dict[str, Any] = {"alpha": 0.5, "beta": 0.5, "gamma": 3.0, "desired_speed": 2.0,
                           "epsilon": 0.01, "squash": "tanh"}


def _state(policy: Any) -> dict[str, Any]:
    """A policy's scalar and array attributes (what its parameters set)."""
    out: dict[str, Any] = {}
    for key, value in vars(policy).items():
        if isinstance(value, bool | int | float | str):
            out[key] = value
        elif isinstance(value, np.ndarray):
            out[key] = value.tobytes()
    return out


@pytest.mark.parametrize("case", ALL_CASES)
def test_case_params_is_what_make_policy_reads(case: str):
    """The table the check uses is the policy's truth: a field it lists for a case changes that
    case's policy, a field it does not list leaves it as it was."""
    assert set(CHANGED) == set(PolicyParams.__dataclass_fields__)
    env = swarm_env.parallel_env(n_robots=3)
    base = _state(make_policy(case, env))
    for name, value in CHANGED.items():
        changed = _state(make_policy(case, env, PolicyParams(**{name: value})))
        assert (changed != base) == (name in cases.CASE_PARAMS[case]), (case, name)


def test_a_parameter_no_case_reads_is_refused(tmp_path: Path, no_episodes: None):
    cfg = ev.EvalConfig(cases=("pso",), policy=PolicyParams(alpha=0.5))
    with pytest.raises(ConfigError, match=re.escape(ALPHA_PSO)):
        cfg.check_params_read()
    with pytest.raises(ConfigError, match=re.escape(ALPHA_PSO)):  # evaluate() checks it too
        ev.evaluate(cfg, tmp_path / "o", progress=False, plots=False)
    assert not (tmp_path / "o").exists()
    squash = ev.EvalConfig(cases=("pso", "original_rpso_rho1"), policy=PolicyParams(
        squash="tanh"))
    with pytest.raises(ConfigError, match=re.escape(
            "PolicyParams.squash='tanh' is read by none of the cases ['pso', "
            f"'original_rpso_rho1']; cases that read it: {cases.param_readers('squash')}")):
        squash.check_params_read()


def _commands(case: str, params: PolicyParams, steps: int = 40) -> np.ndarray:
    """The commands ``case`` gives over ``steps`` steps of a seeded episode (its positions
    too: a command that differs moves the robots)."""
    env = swarm_env.parallel_env(n_robots=6, max_steps=steps)
    policy = make_policy(case, env, params)
    obs, _ = env.reset(seed=3)
    policy.reset(seed=3)
    out = []
    while env.agents:
        live = env.agents
        u = policy(np.stack([obs[a] for a in live]))
        out.append(np.asarray(u, dtype=np.float64).copy())
        obs = env.step({a: u[i] for i, a in enumerate(live)})[0]
    return np.concatenate(out)


@pytest.mark.parametrize("case", [c for c in ALL_CASES if "gamma" in cases.CASE_PARAMS[c]])
def test_gamma_changes_commands_exactly_where_the_check_says(case: str):
    """The claim the gamma refusal rests on: under sgn, gamma changes no adapted case's
    command; under tanh, and for the original cases, it does."""
    for squash in ("sign", "tanh"):
        if squash == "tanh" and "squash" not in cases.CASE_PARAMS[case]:
            continue
        base = PolicyParams(squash=squash)
        changed = PolicyParams(gamma=20.0, squash=squash)
        effect = not np.array_equal(_commands(case, base), _commands(case, changed))
        reads = "gamma" in cases.params_read(case, changed)
        assert effect == reads, (case, squash, effect)
    cfg = ev.EvalConfig(cases=(case,), policy=PolicyParams(gamma=20.0))
    if "squash" in cases.CASE_PARAMS[case]:
        with pytest.raises(ConfigError, match=re.escape(
                f"PolicyParams.gamma=20.0 changes no command of the cases ['{case}'] under "
                "squash='sign'")):
            cfg.check_params_read()
        ev.EvalConfig(cases=(case,), policy=PolicyParams(gamma=20.0, squash="tanh")
                      ).check_params_read()
    else:
        cfg.check_params_read()


def test_a_parameter_one_case_reads_is_taken():
    """The parameters are shared by the run's cases: DVC reads α, so PSO beside it is fine,
    and so is a one-case config derived from such a run (a backend's warm-up builds those)."""
    ev.EvalConfig(cases=("pso", "adapted_rpso_dvc"),
                  policy=PolicyParams(alpha=0.5)).check_params_read()
    ev.EvalConfig(cases=("pso",), policy=PolicyParams(alpha=0.5))  # builds; runs are checked
    ev.EvalConfig(cases=("pso",), policy=PolicyParams(alpha=0.9)).check_params_read()  # default
    args = ev.build_parser().parse_args(["--out", "o", "--cases", "pso", "adapted_rpso_dvc",
                                         "--alpha", "0.5"])
    assert ev.config_from_args(args).policy.alpha == 0.5


def test_model_cases_read_no_parameters():
    cfg = ev.EvalConfig(cases=("ppo",), models={"ppo": "runs/ppo/model.zip"},
                        policy=PolicyParams(beta=0.5))
    with pytest.raises(ConfigError, match=re.escape(
            "PolicyParams.beta=0.5 is read by none of the cases ['ppo'] (model cases ['ppo'] "
            f"read no PolicyParams); cases that read it: {list(ALL_CASES)}")):
        cfg.check_params_read()
    ev.EvalConfig(cases=("ppo", "pso"), models={"ppo": "runs/ppo/model.zip"},
                  policy=PolicyParams(beta=0.5)).check_params_read()


def test_the_evaluate_command_refuses_it(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                         no_episodes: None):
    out = tmp_path / "o"
    assert ev.main(["--out", str(out), "--cases", "pso", "--alpha", "0.5"]) == 2
    assert _error(capsys) == ALPHA_PSO
    assert not out.exists()


def test_the_sweep_refuses_a_parameter_its_case_does_not_read(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], no_episodes: None):
    out = tmp_path / "o"
    assert sweep.main(["--out", str(out), "--grid", "alpha=0.5,0.7", "--set", "case=pso"]) == 2
    assert _error(capsys) == f"cell alpha=0.5: {ALPHA_PSO}"
    assert not out.exists()
    grid = sweep.Sweep(grid={"case": ("pso", "adapted_rpso_dvc"), "alpha": (0.5, 0.7)})
    with pytest.raises(sweep.SweepError, match=re.escape(f"cell case=pso_alpha=0.5: {ALPHA_PSO}")):
        grid.cells()
    assert len(sweep.Sweep(grid={"alpha": (0.5, 0.7)}).cells()) == 2  # DVC, the default case


# --- 2. agents.train: wrapper and normalization options -----------------------------------
@pytest.fixture
def no_training(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if a command gets as far as training."""
    def refuse(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("training would start")

    monkeypatch.setattr(agents_train, "train", refuse)
    monkeypatch.setattr(agents_train, "_train_rllib", refuse)


@pytest.mark.parametrize(("options", "message"), [
    (["--wrapper", "none", "--wrapper-max-speed", "2.0"],
     "--wrapper-max-speed 2.0 applies to --wrapper pso|clip, not none"),
    (["--wrapper", "none", "--beta", "0.5"], "--beta 0.5 applies to --wrapper pso|clip, not none"),
    (["--no-normalize", "--clip-obs", "5"],
     "--clip-obs 5.0 applies to --normalize, not --no-normalize"),
    (["--wrapper", "none", "--beta", "0.5", "--no-normalize", "--clip-obs", "5"],
     "--beta 0.5 applies to --wrapper pso|clip, not none; --clip-obs 5.0 applies to "
     "--normalize, not --no-normalize"),
    (["--backend", "rllib", "--wrapper", "none", "--beta", "0.5"],
     "--beta 0.5 applies to --wrapper pso|clip, not none"),
])
def test_train_refuses_options_the_run_would_drop(
        options: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        no_training: None):
    out = tmp_path / "o"
    assert agents_train.main(["--out", str(out), "--no-tensorboard", *options]) == 2
    assert _error(capsys) == message
    assert not out.exists()


def test_train_and_run_settings_refuse_them_too(tmp_path: Path):
    with pytest.raises(ValueError, match=re.escape(
            "beta=0.5 applies to wrapper 'pso' or 'clip', not 'none'")):
        agents_train.train("ppo", 10, 0, 1, "none", tmp_path / "o", beta=0.5, tensorboard=False)
    with pytest.raises(ValueError, match=re.escape(
            "clip_obs=5.0 applies to normalize=True, not normalize=False")):
        agents_train.train("ppo", 10, 0, 1, "pso", tmp_path / "o", normalize=False,
                           clip_obs=5.0, tensorboard=False)
    assert not (tmp_path / "o").exists()
    with pytest.raises(ValueError, match=re.escape(
            "wrapper_max_speed=2.0 applies to wrapper 'pso' or 'clip', not 'none'")):
        agents_train.run_settings(wrapper="none", wrapper_max_speed=2.0)
    # what each setting reads is taken
    agents_train.check_unread_options("clip", 2.0, 0.5, normalize=True, clip_obs=5.0)
    agents_train.check_unread_options("none", None, 0.9, normalize=False, clip_obs=10.0)


def test_make_env_checks_the_wrapper_values_of_the_bare_env():
    config = SwarmConfig()
    with pytest.raises(ValueError, match=re.escape(
            "max_speed must be None or a finite number > 0 (VelocityBounds' U, m/s), got -5.0")):
        make_env(config, "none", -5.0, 7.0)
    with pytest.raises(ValueError, match=re.escape(
            "beta must be a number in (0, 1] (VelocityBounds' β), got 7.0")):
        make_env(config, "none", None, 7.0)
    # valid values a model's record carries (a clip model evaluated bare) are taken
    assert make_env(config, "none", 2.0, 0.5).unwrapped is not None


# --- 3. baselines.safety -------------------------------------------------------------------
@pytest.fixture
def no_study(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if the study gets as far as running or reporting."""
    def refuse(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("the study would run")

    monkeypatch.setattr(safety, "_main", refuse)


def test_safety_refuses_settings_with_failures(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str],
                                               no_study: None):
    assert safety.main(["--out", str(tmp_path), "--failures", "--settings", "ideal",
                        "--repeats", "1"]) == 2
    assert _error(capsys) == ("--settings ideal and --failures are exclusive: --failures runs "
                              "every failure setting (" + " ".join(safety.FAILURES) + ")")


@pytest.mark.parametrize(("options", "given"), [
    (["--cases", "dvc"], "--cases dvc applies"),
    (["--settings", "ideal", "physics", "--workers", "2", "--backend", "ray"],
     "--settings ideal physics, --workers 2, --backend ray apply"),
    (["--failures"], "--failures applies"),
    (["--workers", "1"], "--workers 1 applies"),  # given, even at its default
])
def test_safety_refuses_run_options_with_report_only(
        options: list[str], given: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        no_study: None):
    (tmp_path / "raw").mkdir()
    assert safety.main(["--out", str(tmp_path), "--report-only", *options]) == 2
    assert _error(capsys) == ("--report-only reports every stored raw file and runs nothing; "
                              f"{given} to a run (leave out --report-only)")
    assert list(tmp_path.iterdir()) == [tmp_path / "raw"]


@pytest.mark.parametrize(("options", "message"), [
    (["--workers", "0"], "--workers must be >= 1, got 0"),
    (["--repeats", "0"], "--repeats must be >= 1, got 0"),
    (["--repeats", "-1", "--workers", "0"],
     "--repeats must be >= 1, got -1; --workers must be >= 1, got 0"),
])
def test_safety_names_only_the_bad_count(options: list[str], message: str, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str], no_study: None):
    assert safety.main(["--out", str(tmp_path / "o"), *options]) == 2
    assert _error(capsys) == message
