"""Bad input to ``agents.train`` (both backends) and ``agents.compare``: one line ``error: …``,
exit 2, and nothing touched — neither a new folder made nor a finished run's files changed.

Real commands in-process (``main``); the only training is one tiny SB3 run to reject commands
against. The RLlib options are refused before Ray starts.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from agents import compare  # noqa: E402
from agents import train as train_cli  # noqa: E402
from agents.train import ResumeError, check_resume_config, train  # noqa: E402

TINY = ["--n-robots", "2", "--max-steps", "30", "--n-envs", "1", "--n-steps", "16",
        "--batch-size", "32", "--n-epochs", "1", "--net-arch", "16", "16",
        "--no-progress-bar", "--verbose", "0"]


def _one_error_line(captured: pytest.CaptureResult[str]) -> str:
    err = captured.err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err.removeprefix("error: ").rstrip("\n")


def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*"))}


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished tiny PPO run (model.zip, vecnormalize.pkl, config.json, tb/)."""
    out = tmp_path_factory.mktemp("finished") / "run"
    assert train_cli.main(["--out", str(out), "--timesteps", "64", *TINY]) == 0
    return out


@pytest.mark.parametrize(("options", "message"), [
    (["--n-envs", "0"], "n_envs must be an integer >= 1, got 0"),
    # SB3's PPO asserts a rollout and a mini-batch of 2 or more (a traceback, before)
    (["--n-robots", "1", "--n-steps", "1"],
     "hyperparameter n_steps (--n-steps) 1 gives a PPO rollout of 1 transition (n_steps × "
     "--n-envs 1 × --n-robots 1); PPO normalizes the advantages over the rollout and needs "
     "at least 2"),
    (["--batch-size", "1"], "hyperparameter batch_size (--batch-size) must be >= 2 for ppo (it "
                            "normalizes the advantages per mini-batch), got 1"),
])
def test_a_rejected_command_leaves_the_run_in_its_folder_as_it_was(
        finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        options: list[str], message: str):
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    before = _snapshot(out)
    assert train_cli.main(["--out", str(out), "--timesteps", "128", *TINY, *options]) == 2
    assert _one_error_line(capsys.readouterr()) == message
    assert _snapshot(out) == before  # vecnormalize.pkl and the rest still there, unchanged


COMMANDS = {
    "train": (train_cli.main, ["--timesteps", "10", *TINY]),
    "train --backend rllib": (train_cli.main, ["--backend", "rllib", "--timesteps", "10",
                                               "--n-robots", "2", "--max-steps", "5"]),
    "compare": (compare.main, ["--algos", "sb3_ppo", "--seeds", "1", "--timesteps", "10",
                               "--repeats", "1", "--n-robots", "2", "--max-steps", "5",
                               "--cases", "adapted_rpso_dvc", "--workers", "1"]),
}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_an_out_that_is_a_file_is_refused_before_anything_runs(
        command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    if "rllib" in command:
        pytest.importorskip("ray.rllib")
    main, options = COMMANDS[command]
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    assert main(["--out", str(afile), *options]) == 2
    assert _one_error_line(capsys.readouterr()) == f"--out {afile} is a file, not a folder"
    assert main(["--out", str(afile / "run"), *options]) == 2
    assert _one_error_line(capsys.readouterr()) == \
        f"--out {afile / 'run'}: {afile} is a file, not a folder"
    assert afile.read_text() == "not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


@pytest.mark.parametrize(("options", "message"), [
    (["--num-cpus", "0"], "num_cpus must be an integer >= 1 (or None: every core), got 0"),
    (["--num-cpus", "-3"], "num_cpus must be an integer >= 1 (or None: every core), got -3"),
    (["--num-cpus", "1", "--env-runners", "2"],
     "env_runners 2 need 2 CPUs of the local Ray (one each), num_cpus is 1: RLlib would wait "
     "for them forever"),
    (["--seed", "-1"], "seed must be an integer >= 0, got -1"),  # as agents.train's SB3 backend
    # the cluster's own CPUs count there: the local Ray's option was ignored
    (["--num-cpus", "2", "--address", "127.0.0.1:1"],
     "num_cpus 2 sets the CPUs of a local Ray, but address '127.0.0.1:1' joins a cluster, "
     "which has its own: give one or the other"),
])
def test_rllib_options_are_refused_before_ray_starts(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], options: list[str], message: str):
    """``--num-cpus 0`` waited forever for a CPU, ``-3`` failed inside ``ray.init`` leaving
    config.json ``running``, ``--seed -1`` trained: now each is refused before anything runs."""
    pytest.importorskip("ray.rllib")
    import ray

    out = tmp_path / "run"
    assert train_cli.main(["--backend", "rllib", "--out", str(out), "--timesteps", "10",
                           "--n-robots", "2", "--max-steps", "5", *options]) == 2
    assert _one_error_line(capsys.readouterr()) == message
    assert not out.exists() and not ray.is_initialized()


def test_more_env_runners_than_the_ray_session_has_cpus_are_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    """Without ``--num-cpus`` the local Ray has every core, and RLlib waited forever (printing
    nothing) for the CPUs of env runners beyond them: now the run is refused once Ray is up,
    before anything is built or written, and Ray is shut down."""
    pytest.importorskip("ray.rllib")
    import ray

    out = tmp_path / "run"
    assert train_cli.main(["--backend", "rllib", "--out", str(out), "--timesteps", "10",
                           "--n-robots", "2", "--max-steps", "5", "--env-runners", "256"]) == 2
    # the last line (Ray logs its start-up before it; a traceback would end in its exception)
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert re.fullmatch(r"error: env_runners 256 need 256 CPUs \(one each\), the Ray session "
                        r"has \d+: RLlib would wait for them forever \(give fewer env runners, "
                        r"or a Ray with more CPUs\)", line), line
    assert not ray.is_initialized()
    assert not (out / "config.json").exists() and not (out / "checkpoint").exists()


def test_the_shield_resume_error_names_both_values():
    """A shield on one side only: the error names ``shield`` with its value on either side (it
    named the flattened ``shield`` as 'unset' here when the shield was set here)."""
    off, on = {"shield": None}, {"shield": {"margin": 0.05}}
    with pytest.raises(ResumeError, match=re.escape(
            "--resume: shield is {'margin': 0.05} here but None in the run being resumed (x); "
            "give the same options as that run")):
        check_resume_config(off, on, "x")
    with pytest.raises(ResumeError, match=re.escape(
            "--resume: shield is None here but {'margin': 0.05} in the run being resumed (x)")):
        check_resume_config(on, off, "x")
    with pytest.raises(ResumeError, match=re.escape(
            "--resume: shield.margin is 0.1 here but 0.05 in the run being resumed (x)")):
        check_resume_config(on, {"shield": {"margin": 0.1}}, "x")


def test_train_rejects_bad_arguments_in_python_too(tmp_path: Path):
    with pytest.raises(ValueError, match=r"n_envs must be an integer >= 1, got 0"):
        train("ppo", 10, 0, 0, out=tmp_path / "run")
    with pytest.raises(ValueError, match=re.escape("hyperparameter n_steps (--n-steps) 1")):
        train("ppo", 10, 0, 1, out=tmp_path / "run", env={"n_robots": 1},
              hyperparameters={"n_steps": 1})
    assert not (tmp_path / "run").exists()
