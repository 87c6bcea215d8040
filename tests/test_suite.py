"""``python -m baselines.suite``: every output, resumable by study and by cell, the registry."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import time
import warnings
from pathlib import Path

import pytest

from baselines import suite
from baselines.evaluate import ResumeError
from baselines.study_common import Cell, check_kept_cells, read_rows, run_cells

ROOT = Path(__file__).resolve().parents[1]

FILES = {
    "scale": ("scale.png", "table.md", "episodes.csv", "done.json"),
    "noise": ("noise_alpha.png", "table.md", "episodes.csv", "done.json"),
    "courses": ("gap_widths.png", "table.md", "episodes.csv", "done.json"),
    "dt": ("dt.png", "table.md", "episodes.csv", "done.json"),
    "moving_source": ("moving_source.png", "results.md", "episodes.csv", "done.json"),
    "comms": ("comms.png", "results.md", "episodes.csv", "done.json"),
    "goal": ("goal.png", "results.md", "episodes.csv", "done.json"),
}
CELLS = ("scale", "noise", "courses", "dt")  # the studies kept cell by cell (raw/)


def _without_cpu(rows: list[dict]) -> list[dict]:
    """Rows without their CPU time (the one column a rerun may change)."""
    return [{k: v for k, v in r.items() if k != "cpu_s"} for r in rows]


@pytest.fixture(scope="module")
def quick_suite(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("suite")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        assert suite.main(["--out", str(out), "--repeats", "2", "--workers", "1", "--quick",
                           "--quiet"]) == 0
    return out


def test_a_short_suite_writes_every_output(quick_suite):
    assert set(FILES) == set(suite.STUDIES)
    for study, names in FILES.items():
        for name in names:
            path = quick_suite / study / name
            assert path.is_file() and path.stat().st_size > 0, path
        rows = read_rows(quick_suite / study / "episodes.csv")
        assert rows and {r["seed"] for r in rows} == {0, 1}
        if study in CELLS:
            assert any((quick_suite / study / "raw").glob("*.csv"))
    summary = (quick_suite / "summary.md").read_text()
    for study in FILES:
        assert f"## {study}" in summary
    assert "steps/s" in summary and (quick_suite / "speed.md").is_file()


def test_finished_studies_are_skipped_and_lost_cells_rerun_identically(quick_suite, capsys):
    before = _without_cpu(read_rows(quick_suite / "noise" / "episodes.csv"))
    done = json.loads((quick_suite / "scale" / "done.json").read_text())
    records = suite.run_suite(quick_suite, 2, 1, progress=False, quick=True)
    assert all(r.get("skipped") for r in records)
    assert json.loads((quick_suite / "scale" / "done.json").read_text()) == done
    # an interrupted study: its record gone and one cell lost; the rest is kept
    (quick_suite / "noise" / "done.json").unlink()
    cells = sorted((quick_suite / "noise" / "raw").glob("*.csv"))
    kept = {c.name: c.stat().st_mtime_ns for c in cells[1:]}
    cells[0].unlink()
    records = suite.run_suite(quick_suite, 2, 1, only=["noise"], progress=False, quick=True)
    assert not records[0].get("skipped")
    assert cells[0].exists()
    assert {c.name: c.stat().st_mtime_ns for c in cells[1:]} == kept  # not rerun
    assert _without_cpu(read_rows(quick_suite / "noise" / "episodes.csv")) == before


def test_other_repeats_rerun_a_study(quick_suite, tmp_path):
    record = suite.run_study("dt", tmp_path, 1, 1, progress=False, quick=True)
    assert not record.get("skipped") and record["repeats"] == 1


def test_a_registered_study_is_one_line(tmp_path, monkeypatch):
    calls = []

    def study(out_dir: Path, repeats: int, workers: int) -> dict:  # no quick/progress
        calls.append((out_dir, repeats, workers))
        (out_dir / "result.txt").write_text("ok")
        return {"headline": ["a finding"], "files": ["result.txt"]}

    monkeypatch.setitem(suite.STUDIES, "extra", study)
    suite.run_suite(tmp_path, 3, 1, only=["extra"], progress=False, quick=True)
    assert calls == [(tmp_path / "extra", 3, 1)]
    assert "a finding" in (tmp_path / "summary.md").read_text()
    with pytest.raises(ValueError, match="unknown studies"):
        suite.run_suite(tmp_path, 1, 1, only=["nope"], progress=False)


def test_a_studys_wall_time_counts_its_interrupted_sessions(tmp_path, monkeypatch):
    """done.json's wall time covers every session: the one interrupted (0.3 s of work) and
    the one that finished it (0.1 s); before, only the last session counted."""
    sessions = []

    def study(out_dir: Path, repeats: int, workers: int) -> dict:
        sessions.append(len(sessions))
        time.sleep(0.3 if len(sessions) == 1 else 0.1)
        if len(sessions) == 1:
            raise KeyboardInterrupt
        return {"headline": [], "files": []}

    monkeypatch.setitem(suite.STUDIES, "extra", study)
    with pytest.raises(KeyboardInterrupt):
        suite.run_study("extra", tmp_path, 2, 1, progress=False)
    assert (tmp_path / "extra" / suite.PARTIAL_FILE).exists()
    record = suite.run_study("extra", tmp_path, 2, 1, progress=False)
    assert record["wall_time_s"] >= 0.4 and sessions == [0, 1]
    assert not (tmp_path / "extra" / suite.PARTIAL_FILE).exists()
    assert json.loads((tmp_path / "extra" / "done.json").read_text())["wall_time_s"] == \
        record["wall_time_s"]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_study_command_interrupted_prints_one_line_and_exits_128_plus_the_signal(
        signum, capsys):
    """A real signal mid-run, pool workers running (what the suite and the study CLIs do)."""
    from baselines.pool import worker_pool
    from baselines.study_common import interruptible

    def study() -> int:
        with worker_pool(2) as pool:
            pool.map(abs, range(4))
            os.kill(os.getpid(), signum)
            time.sleep(5)  # the handler raises before this ends
        return 0

    try:
        code = interruptible(study, "what was kept")
    except KeyboardInterrupt as escaped:
        pytest.fail(f"the interrupt escaped: {escaped!r}")
    assert code == 128 + signum
    name = "" if signum == signal.SIGINT else " (SIGTERM)"
    assert capsys.readouterr().err == f"interrupted{name}: what was kept\n"
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # the handlers are restored


def test_a_kept_cell_of_other_repeats_is_refused_naming_the_cell(quick_suite, capsys):
    """The repro: a quick suite at 2 repeats, then 1: the kept cells are not reused as 1."""
    before = (quick_suite / "scale" / "episodes.csv").read_bytes()
    done = (quick_suite / "scale" / "done.json").read_text()
    assert suite.main(["--out", str(quick_suite), "--only", "scale", "--quick", "--repeats", "1",
                       "--workers", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: cannot resume: cell n6 ") and err.count("\n") == 1, err
    assert "repeats: 2 there, 1 now" in err and "Traceback" not in err
    assert (quick_suite / "scale" / "episodes.csv").read_bytes() == before  # nothing mixed
    assert (quick_suite / "scale" / "done.json").read_text() == done


def _cell(max_steps: int, **labels: object) -> Cell:
    return Cell("n6", {"n_robots": 6, "max_steps": max_steps}, ("adapted_rpso_dvc",),
                {"n_robots": 6, **labels})


def test_a_kept_cell_of_other_env_settings_is_refused_before_anything_runs(tmp_path):
    """A 40-step (quick) cell under a key a 60-step run uses too: refused, with or without its
    settings record (the rows show the episodes ended at 40 steps with robots running)."""
    rows = run_cells(tmp_path, [_cell(40)], 2, progress=False)
    record = tmp_path / "raw" / "n6.json"
    assert json.loads(record.read_text())["env"] == {"max_steps": 40, "n_robots": 6}
    assert [(r["seed"], r["steps"]) for r in rows] == [(0, 40), (1, 40)]
    kept = (tmp_path / "raw" / "n6.csv").read_bytes()
    with pytest.raises(ResumeError, match=r"cell n6 .*env\.max_steps: 40 there, 60 now"):
        run_cells(tmp_path, [_cell(60)], 2, progress=False)
    with pytest.raises(ResumeError, match=r"labels\.tag: '<absent>' there, 'x' now"):
        run_cells(tmp_path, [_cell(40, tag="x")], 2, progress=False)
    record.unlink()  # a cell written before the record existed: judged by its rows
    with pytest.raises(ResumeError, match="env.max_steps: 'episodes ending at 40 steps with "
                                          "robots still operational' there, 60 now"):
        run_cells(tmp_path, [_cell(60)], 2, progress=False)
    with pytest.raises(ResumeError, match="repeats: 2 there, 3 now"):
        run_cells(tmp_path, [_cell(40)], 3, progress=False)
    with pytest.raises(ResumeError, match=r"labels\.tag: '<absent>' there, 'x' now"):
        run_cells(tmp_path, [_cell(40, tag="x")], 2, progress=False)
    assert (tmp_path / "raw" / "n6.csv").read_bytes() == kept  # never overwritten
    assert run_cells(tmp_path, [_cell(40)], 2, progress=False) == rows  # the same: reused


@pytest.mark.parametrize("study", CELLS)
def test_the_committed_cells_resume_and_other_settings_are_refused(study):
    """results/suite's cells predate the settings record: their rows match the full run's
    cells at their 20 repeats, and neither other repeats nor the quick cells pass."""
    from baselines import study_courses, study_dt, study_noise, study_scale

    module = {"scale": study_scale, "noise": study_noise, "courses": study_courses,
              "dt": study_dt}[study]
    folder = ROOT / "results" / "suite" / study
    repeats = json.loads((folder / "done.json").read_text())["repeats"]
    check_kept_cells(folder, module.cells(), repeats)
    with pytest.raises(ResumeError, match=f"repeats: {repeats} there, {repeats - 1} now"):
        check_kept_cells(folder, module.cells(), repeats - 1)
    with pytest.raises(ResumeError, match="env.max_steps: 'episodes of up to"):
        check_kept_cells(folder, module.cells(quick=True), repeats)


def test_bad_workers_and_an_out_file_are_one_line_errors(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("")
    for args, message in ((["--workers", "-1"], "--workers must be >= 0 (0: every core), got -1"),
                          (["--repeats", "0"], "--repeats must be >= 1, got 0"),
                          (["--out", str(afile)], f"--out {afile} is a file, not a folder")):
        out = ["--out", str(tmp_path / "out")] if args[0] != "--out" else []
        assert suite.main([*out, *args, "--only", "scale", "--quick", "--quiet"]) == 2
        assert capsys.readouterr().err == f"error: {message}\n"
    assert not (tmp_path / "out").exists()
    with pytest.raises(ValueError, match="workers must be an integer >= 0"):
        run_cells(tmp_path, [_cell(40)], 1, -1, progress=False)


def test_the_summary_states_each_studys_own_repeats(quick_suite, tmp_path):
    """Studies run at different repeats into one folder: the summary says which is which."""
    out = tmp_path / "suite"
    shutil.copytree(quick_suite, out)
    shutil.rmtree(out / "noise")
    suite.run_suite(out, 1, 1, only=["noise"], progress=False, quick=True)
    assert json.loads((out / "noise" / "done.json").read_text())["repeats"] == 1
    head = (out / "summary.md").read_text().split("\n\n")[1]
    assert "repeats per cell by study: scale 2, noise 1, courses 2" in head, head
    assert "2 repeats per cell" not in head
    text = (out / "summary.md").read_text()
    assert "## noise (1 repeats, " in text and "## scale (2 repeats, " in text
    # one count when they agree: the committed page's words
    assert (quick_suite / "summary.md").read_text().split("\n\n")[1].startswith(
        "`python -m baselines.suite` — 2 repeats per cell (seeds 0 … 1, env and policy).")


@pytest.mark.parametrize("name", ["scale", "courses", "dt", "noise"])
def test_a_study_module_run_directly_is_its_suite_study(name: str):
    """``python -m baselines.study_scale`` (and courses, dt, noise) printed nothing and exited
    0: those studies have no command of their own; run directly, each is the suite's study."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", f"baselines.study_{name}", "--help"],
                          cwd=Path(__file__).parents[1], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: python -m baselines.suite") and "--only" in done.stdout


def test_a_cell_whose_cases_read_none_of_its_parameters_is_refused():
    """A parameter no case of a cell reads would give cells that differ in their labels only."""
    from baselines.cases import PolicyParams

    with pytest.raises(ValueError, match=re.escape(
            "cell a0.5: PolicyParams.alpha=0.5 changes no command of its cases ['pso']")):
        Cell("a0.5", {}, ("pso",), policy=PolicyParams(alpha=0.5))
    with pytest.raises(ValueError, match="PolicyParams.gamma=2.0"):  # sgn drops gamma
        Cell("g2", {}, ("adapted_rpso_dvc",), policy=PolicyParams(gamma=2.0))
    Cell("a0.5", {}, ("pso", "adapted_rpso_dvc"), policy=PolicyParams(alpha=0.5))
