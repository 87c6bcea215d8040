"""``baselines.safety`` on ``baselines.evaluate``'s backend seam: same episodes, resume, interrupt.

Real episodes, real process pools; the committed ``results/safety/raw`` files are the reference
(their first seeds were run by the study's earlier, own process pool).
"""

from __future__ import annotations

import json
import os
import pickle
import signal
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pytest

from baselines import evaluate, safety
from swarm_env.policy import EpisodeResult

ROOT = Path(__file__).resolve().parents[1]
RAW = ROOT / "results" / "safety" / "raw"
RAW_10K = ROOT / "results" / "safety_10k" / "raw"  # the median goal's 10,000-seed run


def _committed(setting: str, case: str, n: int) -> list[dict]:
    return json.loads((RAW / setting / f"{case}.json").read_text())["episodes"][:n]


def _stored(out: Path, setting: str, case: str) -> list[dict]:
    return json.loads((out / "raw" / setting / f"{case}.json").read_text())["episodes"]


class Serial:
    """A real backend of the seam's type: each task pickled (as a pool or Ray would) and run
    by ``evaluate._run_one`` in this process; it records the tasks it was given."""

    def __init__(self, stop_after: int | None = None) -> None:
        self.tasks: list[evaluate.Task] = []
        self.stop_after = stop_after

    def __call__(self, tasks: Sequence[evaluate.Task], workers: int) -> Iterator[evaluate.Finished]:
        for task in tasks:
            if self.stop_after is not None and len(self.tasks) == self.stop_after:
                raise KeyboardInterrupt
            self.tasks.append(task)
            yield evaluate._run_one(pickle.loads(pickle.dumps(task)))


@pytest.mark.parametrize("workers", [1, 2])
def test_the_study_on_the_local_backend_gives_the_committed_episodes(tmp_path: Path,
                                                                     workers: int):
    timings = safety.run(tmp_path, ["ideal"], ["dvc", "dvc_shield"], 2, workers,
                         evaluate.local_backend)
    assert set(timings) == {"ideal/dvc", "ideal/dvc_shield"}
    for case in ("dvc", "dvc_shield"):
        assert _stored(tmp_path, "ideal", case) == _committed("ideal", case, 2)
    assert _stored(tmp_path, "ideal", "dvc_shield")[0]["interventions"] > 0


def test_any_backend_runs_the_study_and_it_resumes(tmp_path: Path):
    backend = Serial()
    safety.run(tmp_path, ["physics"], ["dvc_safe_half"], 2, 1, backend)
    assert [(c, s) for c, s, _ in backend.tasks] == [("dvc_safe_half", 0), ("dvc_safe_half", 1)]
    runner = backend.tasks[0][2]
    assert isinstance(runner, safety.StudyRunner) and not isinstance(runner,
                                                                     evaluate.EvalConfig)
    assert runner.env == {"dynamics": "physics"}
    assert all(Path(p).is_absolute() for p in runner.models.values())
    again = Serial()
    safety.run(tmp_path, ["physics"], ["dvc_safe_half"], 3, 1, again)  # only the missing seed
    assert [s for _, s, _ in again.tasks] == [2]
    assert _stored(tmp_path, "physics", "dvc_safe_half") == _committed("physics", "dvc_safe_half",
                                                                     3)
    assert safety.run(tmp_path, ["physics"], ["dvc_safe_half"], 3, 1, Serial()) == {}


def test_an_interrupt_keeps_the_finished_episodes(tmp_path: Path):
    with pytest.raises(safety.StudyInterrupted) as err:
        safety.run(tmp_path, ["ideal"], ["random_shield"], 4, 1, Serial(stop_after=2))
    assert err.value.kept == 2 and err.value.where == "ideal/random_shield"
    assert "run the same command again" in str(err.value)
    assert _stored(tmp_path, "ideal", "random_shield") == _committed("ideal", "random_shield", 2)
    assert not list((tmp_path / "raw" / "ideal").glob("*.tmp"))


def test_an_interrupted_and_resumed_run_reports_every_sessions_episodes_and_time(
        tmp_path: Path):
    """The wall-time records add the sessions up: 2 episodes before the interrupt and 2
    after it are 4 episodes in 2 sessions (the report showed only the last session's, and
    nothing of a case that an interrupted session had finished)."""
    with pytest.raises(safety.StudyInterrupted):
        safety.run(tmp_path, ["ideal"], ["dvc", "random_shield"], 4, 1, Serial(stop_after=6))
    journal = json.loads((tmp_path / safety.TIMINGS_FILE).read_text())
    assert {k: (v["episodes"], v["sessions"]) for k, v in journal.items()} == {
        "ideal/dvc": (4, 1), "ideal/random_shield": (2, 1)}
    timings = safety.run(tmp_path, ["ideal"], ["dvc", "random_shield"], 4, 1, Serial())
    assert set(timings) == {"ideal/random_shield"}
    limits = {("ideal", c): 4 for c in ("dvc", "random_shield")}
    safety.write_report(tmp_path, safety.summarize(tmp_path, limits), timings)
    recorded = json.loads((tmp_path / "summary.json").read_text())["timings"]
    assert {k: (v["episodes"], v["sessions"]) for k, v in recorded.items()} == {
        "ideal/dvc": (4, 1), "ideal/random_shield": (4, 2)}
    assert recorded["ideal/random_shield"]["wall_s"] >= journal["ideal/random_shield"]["wall_s"]
    assert "| ideal/random_shield | 4 |" in (tmp_path / "results.md").read_text()


def test_a_signal_while_a_case_is_being_built_is_an_interrupt_too(tmp_path: Path,
                                                                   monkeypatch, capsys):
    """A real SIGINT and SIGTERM, sent while the case's refusal check builds it (the PPO
    cases take seconds there): one line, 130/143, nothing lost."""
    real = safety.refusal
    for signum in (signal.SIGINT, signal.SIGTERM):
        def signalled(*args, signum=signum):  # noqa: ANN002, ANN202
            os.kill(os.getpid(), signum)
            return real(*args)

        monkeypatch.setattr(safety, "refusal", signalled)
        try:
            code = safety.main(["--settings", "ideal", "--cases", "dvc", "--repeats", "2",
                                "--out", str(tmp_path)])
        except KeyboardInterrupt as escaped:  # not pytest's to stop on
            pytest.fail(f"the interrupt escaped the study: {escaped!r}")
        assert code == 128 + signum
        err = capsys.readouterr().err
        assert "interrupted in ideal/dvc: kept 0 episodes" in err and "Traceback" not in err
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_episode_records_are_safety_episodes():
    episode = safety.runner("ideal").run_episode("dvc_shield", 0)
    assert isinstance(episode, safety.SafetyEpisode)
    assert isinstance(episode, EpisodeResult)
    assert episode.record() == _committed("ideal", "dvc_shield", 1)[0]
    assert episode.fitness[-1] == episode.final_fitness and episode.steps == 750


def test_ppo_wrapper_beta_is_the_guideline_bound_where_the_recorded_one_fails():
    path = ROOT / "results" / "ppo"
    assert safety.ppo_wrapper_beta(path, {"dynamics": "physics"}) is None
    assert safety.ppo_wrapper_beta(path, {"dynamics": "ideal", "dt": 0.5}) is None
    beta = safety.ppo_wrapper_beta(path, {"dynamics": "physics", "dt": 0.5})
    assert beta == pytest.approx(5.0 * 0.5 / (2 * 2.7))  # max_accel Δt / (2U)
    env, _ = safety.make_case("ppo", safety.SETTINGS["physics_dt0.5"])
    assert 2 * env.tuning.accel_max <= 5.0 * (1 + 1e-9)  # the robot can follow it


def test_failure_table_names_the_broken_assumption(tmp_path: Path):
    for setting in ("physics", "range_noise_0.2", "mecanum"):
        safety.run(tmp_path, [setting], ["dvc_shield"], 1, 1, Serial())
    table = safety.failure_table(safety.summarize(tmp_path))
    assert "| range_noise_0.2 | the sensor reports the true closest body" in table
    assert "| mecanum | robots move exactly by the holonomic" in table
    assert "refused*" in table and "refused: robot model 'mecanum'" in table
    stored = json.loads((tmp_path / "raw" / "mecanum" / "dvc_shield.json").read_text())
    assert "MotionBound" in stored["refused"] and stored["episodes"] == []
    assert "| physics (no noise) | — |" in table
    assert safety.SETTINGS["sector_dropout_0.1"] == {"dynamics": "physics",
                                                      "sector_dropout": 0.1}


def test_failure_settings_alone_write_their_report_in_a_fresh_folder(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]):
    """``--failures`` into a fresh folder crashed drawing a figure of no main setting (after
    writing the tables); the committed PPO models are found from the checkout, not the
    working directory (the study failed from elsewhere: "no SB3 model at .../results/ppo")."""
    monkeypatch.chdir(tmp_path)
    assert safety.PPO_MODEL.is_absolute() and (safety.PPO_MODEL / "model.zip").is_file()
    assert (safety.PPO_SHIELD_MODEL / "model.zip").is_file()
    out = tmp_path / "fresh"
    assert safety.main(["--out", str(out), "--settings", "mecanum", "--cases", "dvc",
                        "--repeats", "1"]) == 0
    assert (out / "failure_modes.md").is_file() and (out / "results.md").is_file()
    assert not (out / "fitness_vs_lost.png").exists()
    # a PPO case whose model is missing is refused before any episode runs, naming it
    with pytest.raises(safety.ConfigError, match=r"case 'ppo' needs the trained model at "
                       r".*nowhere \(no model\.zip there\)"):
        safety.run(tmp_path / "other", ["ideal"], ["dvc", "ppo"], 1, 1, Serial(),
                   models={"ppo": str(tmp_path / "nowhere")})
    assert not (tmp_path / "other" / "raw").exists()
    capsys.readouterr()


def test_bad_options_are_refused(capsys: pytest.CaptureFixture[str]):
    assert safety.main(["--repeats", "0", "--report-only"]) == 2
    assert "--repeats" in capsys.readouterr().err


def test_a_missing_run_or_a_broken_raw_file_is_named(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]):
    assert safety.main(["--report-only", "--out", str(tmp_path / "none")]) == 2
    assert "--report-only needs the raw files of a run" in capsys.readouterr().err
    broken = tmp_path / "run" / "raw" / "ideal" / "dvc.json"
    broken.parent.mkdir(parents=True)
    for text in ("{not json", '{"episodes": [{"fitness": 1.0}]}'):
        broken.write_text(text)
        for args in (["--report-only"], ["--settings", "ideal", "--cases", "dvc",
                                         "--repeats", "1"]):
            assert safety.main([*args, "--out", str(tmp_path / "run")]) == 2
            err = capsys.readouterr().err
            assert f"error: {broken} is not a raw file of baselines.safety" in err, err
        assert broken.read_text() == text  # nothing overwritten


@pytest.mark.parametrize(("setting", "case"), [("physics", "dvc_safe"),
                                               ("ideal", "ppo_shield_eval"),
                                               ("physics_dt0.5", "ppo")])
def test_the_code_reproduces_the_committed_rows(setting: str, case: str):
    """The committed rows are this code's episodes (robot-field DVC-safe, the PPO actor, the
    retuned wrapper at Δt = 0.5), bit for bit, on any CPU: the actor's forward pass has one
    fixed order of operations (``agents.policy.DeterministicActor``)."""
    record = safety.runner(setting).run_episode(case, 1).record()
    assert record == _committed(setting, case, 2)[1]


def test_paired_difference_uses_only_shared_seeds_and_brackets_the_truth():
    base = [{"seed": s, "fitness": float(s)} for s in range(200)]
    case = [{"seed": s, "fitness": float(s) + 0.5 + (0.1 if s % 2 else -0.1)}
            for s in range(50, 250)]  # seeds 200..249 have no DVC partner
    p = safety.paired_difference(case, base, resamples=2000)
    assert p["seeds"] == 150
    assert p["mean"] == pytest.approx(0.5)
    assert p["mean_ci"][0] <= 0.5 <= p["mean_ci"][1] and p["mean_ci"][1] - p["mean_ci"][0] < 0.1
    assert p["median_ci"][0] <= p["median"] <= p["median_ci"][1]
    assert p["at_least_base"] == 1.0
    # the medians' gap over the shared seeds (50…199): 125.0 − 124.5; resampled in pairs, its
    # interval is as narrow as the per-seed differences' (apart, the medians would wander ±15)
    assert p["median_gap"] == pytest.approx(0.5)
    low, high = p["median_gap_ci"]
    assert low <= 0.5 <= high and high - low < 0.5
    assert safety.paired_difference(case[-10:], base) is None  # no shared seed


def test_the_report_pairs_the_safe_cases_with_dvc(tmp_path: Path):
    safety.run(tmp_path, ["ideal"], ["dvc", "dvc_safe"], 2, 1, Serial())
    summary = safety.summarize(tmp_path)
    pair = summary["ideal"]["dvc_safe"]["paired_vs_dvc"]
    assert pair["seeds"] == 2
    lines = "\n".join(safety.paired_lines(summary))
    assert "| ideal | DVC-safe | 2 |" in lines


def test_the_report_counts_the_episodes_the_command_asked_for(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]):
    """--repeats 3, then --repeats 2 on the same folder: the second report is of seeds 0, 1
    (said on stderr), the kept third seed stays; --report-only reports every stored seed."""
    def summary() -> dict:
        return json.loads((tmp_path / "summary.json").read_text())["cases"]["ideal"]

    args = ["--out", str(tmp_path), "--settings", "ideal", "--cases", "dvc", "dvc_shield"]
    assert safety.main([*args, "--repeats", "3"]) == 0
    assert {c: r["episodes"] for c, r in summary().items()} == {"dvc": 3, "dvc_shield": 3}
    capsys.readouterr()
    assert safety.main([*args, "--repeats", "2"]) == 0
    assert {c: r["episodes"] for c, r in summary().items()} == {"dvc": 2, "dvc_shield": 2}
    assert summary()["dvc_shield"]["paired_vs_dvc"]["seeds"] == 2
    eps = _committed("ideal", "dvc", 2)
    assert summary()["dvc"]["fitness_median"] == float(np.median([e["fitness"] for e in eps]))
    err = capsys.readouterr().err
    assert "ideal/dvc: reporting seeds 0…1 (--repeats 2); 1 more episodes kept in" in err
    assert "| DVC | 2 |" in (tmp_path / "results.md").read_text()
    assert len(_stored(tmp_path, "ideal", "dvc")) == 3  # kept, not dropped
    assert safety.main(["--out", str(tmp_path), "--report-only"]) == 0
    assert {c: r["episodes"] for c, r in summary().items()} == {"dvc": 3, "dvc_shield": 3}
    assert safety.main(["--out", str(tmp_path), "--report-only", "--repeats", "2"]) == 2
    assert capsys.readouterr().err.startswith("error: --report-only reports every stored "
                                              "episode; --repeats 2 applies to a run")


def test_a_raw_file_of_another_env_is_refused_by_a_run_and_the_report(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    """A raw file whose env is not its setting's (SETTINGS changed, or a file moved): neither
    resumed nor reported under the setting, one line naming it and the difference."""
    assert safety.main(["--out", str(tmp_path), "--settings", "ideal", "--cases", "dvc",
                        "--repeats", "1"]) == 0
    path = tmp_path / "raw" / "ideal" / "dvc.json"
    data = json.loads(path.read_text())
    data["env"] = {"dynamics": "physics"}
    path.write_text(json.dumps(data))
    text = path.read_text()
    capsys.readouterr()
    for args in (["--settings", "ideal", "--cases", "dvc", "--repeats", "2"], ["--report-only"]):
        assert safety.main(["--out", str(tmp_path), *args]) == 2
        err = capsys.readouterr().err
        assert err == (f"error: {path} was run with other settings than ideal/dvc has now "
                       "(env.dynamics: 'physics' there, 'ideal' now); move it away to run its "
                       "episodes again\n")
    assert path.read_text() == text  # nothing ran, nothing overwritten
    with pytest.raises(safety.RawFileError, match="wrapper_beta: 0.4 there, None now"):
        data["env"], data["wrapper_beta"] = {"dynamics": "ideal"}, 0.4
        path.write_text(json.dumps(data))
        safety.run(tmp_path, ["ideal"], ["dvc"], 2, 1, Serial())


def test_the_10k_run_extends_the_main_study_and_is_this_codes():
    """``results/safety_10k`` (the median goal's verdict) holds seeds 0…9999 of DVC, both
    DVC-safe rules and DVC + shield in both modes: its first 1,000 seeds are the main study's
    committed episodes, and a late seed is this code's episode, bit for bit."""
    cells = {(f.parent.name, f.stem) for f in RAW_10K.glob("*/*.json")}
    assert cells == {(s, c) for s in ("ideal", "physics")
                     for c in ("dvc", "dvc_safe", "dvc_safe_half", "dvc_shield")}
    stored = {cell: _stored(RAW_10K.parent, *cell) for cell in cells}
    for cell, episodes in stored.items():
        assert [e["seed"] for e in episodes] == list(range(10_000)), cell
        assert episodes[:1000] == _committed(*cell, 1000), cell
    for setting, case in (("physics", "dvc_safe"), ("ideal", "dvc_safe_half")):
        late = stored[setting, case][9_999]
        assert safety.runner(setting).run_episode(case, 9_999).record() == late
