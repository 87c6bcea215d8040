"""Bad input to the study and reproduction command lines: one line ``error: …``, exit 2, before
anything runs (``baselines.sweep``, ``suite``, ``reproduce``, ``safety``, ``batched_eval``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from baselines import batched_eval, reproduce, safety, suite, sweep

# each command with the least options that would run something (a few short episodes)
COMMANDS = {
    "sweep": (sweep.main, ["--grid", "alpha=0.5", "--set", "dynamics=ideal", "max_steps=5",
                           "--repeats", "1", "--workers", "1", "--quiet"]),
    "suite": (suite.main, ["--only", "scale", "--quick", "--repeats", "1", "--workers", "1",
                           "--quiet"]),
    "reproduce": (reproduce.main, ["--modes", "ideal", "--repeats", "1", "--max-steps", "5",
                                   "--workers", "1"]),
    "safety": (safety.main, ["--settings", "ideal", "--cases", "dvc", "--repeats", "1"]),
}


def _one_error_line(captured: pytest.CaptureResult[str]) -> str:
    """The message of stderr's one ``error: …`` line."""
    err = captured.err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err.removeprefix("error: ").rstrip("\n")


@pytest.mark.parametrize("command", list(COMMANDS))
def test_an_out_that_is_a_file_is_refused_before_anything_runs(
        command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch):
    main, options = COMMANDS[command]
    monkeypatch.chdir(tmp_path)  # a stray default folder would land here, not in results/
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    assert main(["--out", str(afile), *options]) == 2
    assert _one_error_line(capsys.readouterr()) == f"--out {afile} is a file, not a folder"
    assert afile.read_text() == "not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]  # nothing ran or was made


@pytest.mark.parametrize(("options", "message"), [
    (["--repeats", "0"], "--repeats: repeats must be an integer >= 1, got 0"),
    (["--workers", "-1"], "--workers: workers must be an integer >= 0, got -1"),
    (["--modes", "ideal", "bogus"],
     "--modes bogus: EpisodeConfig.dynamics must be one of ('physics', 'ideal'), got 'bogus'"),
    (["--compare", "/nonexistent"], "--compare /nonexistent: no /nonexistent/ideal/episodes.csv, "
                                    "/nonexistent/ideal/fitness_curves.csv.gz"),
    (["--json", "/nonexistent/timings.json"],
     "--json /nonexistent/timings.json: not a file in an existing folder"),
])
def test_batched_eval_bad_options_are_named_before_any_episode(
        options: list[str], message: str, capsys: pytest.CaptureFixture[str]):
    assert batched_eval.main(["--repeats", "1", "--workers", "1", *options]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""  # no mode ran (each prints its line when done)
    assert _one_error_line(captured) == message


def test_batched_eval_compares_against_a_complete_folder(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]):
    """A --compare folder missing one mode's curves is named before the first mode runs."""
    for name in ("episodes.csv", "fitness_curves.csv.gz"):
        (tmp_path / "ideal").mkdir(exist_ok=True)
        (tmp_path / "ideal" / name).write_text("")
    (tmp_path / "physics").mkdir()
    (tmp_path / "physics" / "episodes.csv").write_text("")
    assert batched_eval.main(["--repeats", "1", "--workers", "1", "--modes", "ideal",
                              "physics", "--compare", str(tmp_path)]) == 2
    assert _one_error_line(capsys.readouterr()) == (f"--compare {tmp_path}: no "
                                       f"{tmp_path / 'physics' / 'fitness_curves.csv.gz'}")
