"""``python -m baselines.suite``: every output, resumable by study and by cell, the registry."""

from __future__ import annotations

import json
import os
import signal
import time
import warnings
from pathlib import Path

import pytest

from baselines import suite
from baselines.study_common import read_rows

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
