"""``python -m baselines.sweep``: cells, table, heat maps, input errors, interrupt, resume."""

from __future__ import annotations

import csv
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from baselines.evaluate import JOURNAL_NAME
from baselines.sweep import Sweep, SweepError, main, parse_ranges, parse_value, run_sweep

ROOT = Path(__file__).parents[1]
GRID = ["--grid", "alpha=0.6,0.9", "beta=0.8,1.0", "--set", "dynamics=ideal", "max_steps=200",
        "--repeats", "4", "--workers", "2", "--quiet"]


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted run of the GRID sweep, in this process."""
    out = tmp_path_factory.mktemp("sweep")
    assert main(["--out", str(out), *GRID, "--mark", "alpha=0.9", "beta=0.8"]) == 0
    return out


def test_the_table_has_one_row_per_cell_from_its_episodes(reference):
    rows = _rows(reference / "sweep.csv")
    assert [(r["alpha"], r["beta"]) for r in rows] == [
        ("0.6", "0.8"), ("0.6", "1.0"), ("0.9", "0.8"), ("0.9", "1.0")]
    for row in rows:
        episodes = _rows(reference / "cells" / row["cell"] / "episodes.csv")
        assert len(episodes) == 4 == int(row["repeats"])
        assert {e["case"] for e in episodes} == {row["case"]} == {"adapted_rpso_dvc"}
        fitness = [float(e["final_fitness"]) for e in episodes]  # 6 decimals there
        assert float(row["median_fitness"]) == pytest.approx(np.median(fitness), abs=1e-6)
        assert float(row["q1_fitness"]) == pytest.approx(np.percentile(fitness, 25), abs=1e-6)
        lost = [int(e["collided"]) for e in episodes]
        assert int(row["robots_lost_total"]) == sum(lost)
        assert int(row["episodes_with_loss"]) == sum(c > 0 for c in lost)
        assert row["dt"] == "1.0" and row["dynamics"] == "ideal" and row["n_robots"] == "6"
    assert (reference / "sweep.json").exists()


def test_the_heat_map_is_written(reference):
    png = reference / "heatmap_alpha_beta.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 20_000  # three annotated panels, not an empty canvas


def test_a_third_swept_parameter_gives_one_heat_map_per_value(tmp_path):
    sweep = Sweep(grid={"alpha": (0.6, 0.9), "beta": (0.9,), "course_seed": (0, 1)},
                  fixed={"dynamics": "ideal", "max_steps": 20}, repeats=1, workers=1)
    rows = run_sweep(sweep, tmp_path, progress=False)
    assert len(rows) == 4
    assert sorted(p.name for p in tmp_path.glob("heatmap_*.png")) == [
        "heatmap_alpha_beta__course_seed=0.png", "heatmap_alpha_beta__course_seed=1.png"]


def test_a_random_sample_is_reproducible_and_inside_its_ranges(tmp_path):
    ranges = parse_ranges(["alpha=0.3:0.95", "n_robots=4:8", "dynamics=ideal,physics"])
    a = Sweep(ranges=ranges, sample=12, sample_seed=7).points()
    assert a == Sweep(ranges=ranges, sample=12, sample_seed=7).points()
    assert a != Sweep(ranges=ranges, sample=12, sample_seed=8).points()
    for point in a:
        assert 0.3 <= point["alpha"] <= 0.95 and round(point["alpha"], 4) == point["alpha"]
        assert isinstance(point["n_robots"], int) and 4 <= point["n_robots"] <= 8
        assert point["dynamics"] in ("ideal", "physics")
    out = tmp_path / "sample"
    assert main(["--out", str(out), "--sample", "3", "--seed", "1", "--range",
                 "alpha=0.5:0.9", "epsilon=0.001:0.1", "--set", "dynamics=ideal", "max_steps=20",
                 "--repeats", "1", "--workers", "1", "--quiet"]) == 0
    assert len(_rows(out / "sweep.csv")) == 3
    assert (out / "heatmap_alpha_epsilon.png").exists()  # a scatter for a sample


def test_values_are_typed_like_their_defaults():
    assert parse_value("alpha", "0.5") == 0.5
    assert parse_value("n-robots", "12") == 12 and isinstance(parse_value("n_robots", "12"), int)
    assert parse_value("dynamics", "ideal") == "ideal"
    assert parse_value("gap_widths", "1.5/2") == (1.5, 2.0)
    assert parse_value("comm_range", "none") is None
    assert parse_value("case", "adapted_rpso_rho1") == "adapted_rpso_rho1"


@pytest.mark.parametrize(("options", "message"), [
    (["--grid", "alhpa=0.5"], "unknown sweep parameter 'alhpa'"),
    (["--grid", "alpha=1.5"], "cell alpha=1.5: PolicyParams.alpha must be in (0, 1)"),
    (["--grid", "beta=0"], "cell beta=0.0: PolicyParams.beta must be in (0, 1]"),
    (["--grid", "n_robots=6.5"], "sweep parameter n_robots: '6.5' is not an integer"),
    (["--grid", "dt=0,1"], "cell dt=0.0: EpisodeConfig.dt must be > 0, got 0.0"),
    (["--grid", "dynamics=fast"], "sweep parameter dynamics: 'fast' is not one of"),
    (["--grid", "case=dvc"], "sweep parameter case: 'dvc' is not one of"),
    (["--grid", "alpha"], "--grid 'alpha': expected NAME=VALUES"),
    (["--grid", "alpha=0.5,0.5"], "sweep parameter alpha: repeated values"),
    (["--grid", "alpha=0.5", "alpha=0.6"], "--grid: parameter alpha given twice"),
    (["--grid", "alpha=0.5", "--set", "alpha=0.6"], "both swept and fixed (--set): alpha"),
    (["--grid", "alpha=0.5", "--sample", "2", "--range", "beta=0.5:1"], "are exclusive"),
    (["--sample", "2"], "--sample needs --range"),
    (["--sample", "2", "--range", "alpha=0.9:0.5"], "low end 0.9 is not below its high end"),
    (["--sample", "2", "--range", "dynamics=ideal:physics"], "dynamics is not a number"),
    (["--grid", "alpha=0.5,0.9", "--heatmap", "alpha,beta"], "--heatmap alpha,beta: needs"),
    (["--grid", "alpha=0.5", "--repeats", "0"], "--repeats must be >= 1, got 0"),
    (["--grid", "alpha=0.5", "--backend", "local", "--address", "h:1"], "needs --backend ray"),
    (["--grid", "alpha=0.5,0.9", "--mark", "gamma=7"], "--mark gamma=7.0: gamma is not swept"),
    (["--grid", "alpha=0.5,0.9", "--mark", "alpha=0.7"], "not one of the grid's values [0.5, "),
    (["--grid", "robot_ranges=0,maybe"], "robot_ranges: expected 1 or 0 (true/false), got "),
    (["--sample", "2", "--range", "alpha=0.5:0.9", "--seed", "-1"],
     "--seed (the sample's seed) must be >= 0, got -1"),
    (["--grid", "alpha=0.5", "--base-seed", "-1"],
     "--base-seed (the episodes' base seed) must be >= 0, got -1"),
], ids=lambda v: v if isinstance(v, str) else None)
def test_bad_names_and_values_are_errors_naming_them(tmp_path, capsys, options, message):
    assert main(["--out", str(tmp_path / "x"), *options]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err, err
    assert not (tmp_path / "x").exists()  # nothing ran


def test_a_cell_folder_of_another_config_is_an_error_naming_it(tmp_path, capsys):
    options = ["--out", str(tmp_path), "--grid", "alpha=0.7", "--set", "dynamics=ideal",
               "max_steps=10", "--workers", "1", "--quiet"]
    assert main([*options, "--repeats", "1"]) == 0
    assert main([*options, "--repeats", "2"]) == 2
    assert "repeats: 1 there, 2 now" in capsys.readouterr().err


def test_a_sweep_without_a_grid_or_sample_is_an_error():
    with pytest.raises(SweepError, match="either a grid"):
        Sweep()


MESSAGE = re.compile(r"^interrupted( \(SIGTERM\))?: (\d) of 4 cells finished; cell (\S+) kept "
                     r"(\d+) of 4 episodes in (\S+); run the same command again to finish$")


def _interrupt_mid_cell(command: list[str], out: Path) -> str:
    """Run ``command`` and SIGINT it once a cell has finished and another one's journal holds
    episodes; its one line of stderr (after checking the exit code and that no table was
    written)."""
    # faulthandler: a sweep that hangs after the signal dumps every thread's stack on SIGABRT
    proc = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONFAULTHANDLER": "1"})

    def cut_mid_cell() -> bool:  # one cell finished, another one's journal holding episodes
        journals = {j.parent for j in out.glob(f"cells/*/{JOURNAL_NAME}")}
        finished = {s.parent for s in out.glob("cells/*/summary.json")} - journals
        try:
            return bool(finished) and any(
                (j / JOURNAL_NAME).read_bytes().count(b'"kind":"episode"') for j in journals)
        except FileNotFoundError:  # a journal deleted as its cell finished
            return False

    try:
        deadline = time.monotonic() + 120
        while not cut_mid_cell() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        assert proc.poll() is None, "the sweep ended before the signal"
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:  # a rare hang (two full runs so far): keep the evidence
            proc.send_signal(signal.SIGABRT)
            _, err = proc.communicate(timeout=30)
            pytest.fail("the sweep did not exit within 30 s of SIGINT; its stderr, with the "
                        f"threads' stacks at SIGABRT:\n{err[-8000:]}")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert not (out / "sweep.csv").exists()
    return lines[0]


def test_an_interrupted_sweep_finished_by_running_it_again_equals_an_uninterrupted_one(
        tmp_path, reference):
    # the signal can land after the watched cell finished (its last episodes run in the
    # few ms between the check and the signal; under load it did, once): then the cut is at a
    # cell boundary, which tests nothing the journal adds, and the attempt is made again
    for attempt in range(3):
        out = tmp_path / f"sweep{attempt}"
        command = [sys.executable, "-m", "baselines.sweep", "--out", str(out), *GRID, "--mark",
                   "alpha=0.9", "beta=0.8"]
        line = _interrupt_mid_cell(command, out)
        match = MESSAGE.match(line)
        if match and int(match.group(4)) >= 1:
            break
        assert match or line.startswith("interrupted: the finished cells are kept"), line
    else:
        pytest.fail(f"three SIGINTs all landed between cells, none mid-cell; the last: {line}")
    assert int(match.group(2)) >= 1

    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert (out / "sweep.csv").read_bytes() == (reference / "sweep.csv").read_bytes()
    for cell in (reference / "cells").iterdir():
        for name in ("episodes.csv", "fitness_curves.csv.gz"):
            assert (out / "cells" / cell.name / name).read_bytes() == (cell / name).read_bytes()


def test_the_overhead_measurement_runs():
    """The per-cell overhead benchmark (the figures are in the README, not asserted here)."""
    from baselines.sweep import measure_overhead

    result = measure_overhead(cells=2)
    assert result["cells"] == 2 and result["sweep_s"] > 0 and result["episodes_alone_s"] > 0


def test_a_switch_is_swept_as_on_the_command_line():
    from baselines.sweep import parse_value

    assert [parse_value("robot_ranges", t) for t in ("1", "0", "true", "off")] == [
        True, False, True, False]


def test_the_docstring_names_the_default_backend():
    import baselines.sweep as sweep
    from baselines.evaluate import DEFAULT_BACKEND

    text = " ".join(sweep.__doc__.split())
    assert f"(``--backend {DEFAULT_BACKEND}``, the default, ``local`` or ``ray``" in text
    assert sweep.build_parser().get_default("backend") == DEFAULT_BACKEND
