"""``baselines.reproduce`` (what ``make reproduce`` runs) stops cleanly and resumes."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
OPTIONS = ["--modes", "ideal", "physics", "--repeats", "6", "--max-steps", "150",
           "--workers", "2"]


def _run(out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "baselines.reproduce", "--out", str(out),
                           *OPTIONS, *extra], capture_output=True, text=True, cwd=ROOT,
                          timeout=600)


def test_an_interrupted_reproduction_keeps_its_episodes_and_resumes(tmp_path):
    out = tmp_path / "results"
    proc = subprocess.Popen([sys.executable, "-m", "baselines.reproduce", "--out", str(out),
                             *OPTIONS], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    journal = out / "ideal" / "episodes.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.exists() and journal.read_bytes().count(b'"kind":"episode"') >= 3:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "finish with --resume" in err
    assert journal.exists()

    done = _run(out, "--resume")
    assert done.returncode == 0, done.stderr
    for mode in ("ideal", "physics"):
        summary = json.loads((out / mode / "summary.json").read_text())
        assert summary["seeds"] == list(range(6)) and not (out / mode / "episodes.jsonl").exists()
    assert (out / "summary.md").exists() and (out / "dvc_episode.gif").exists()
    head = (out / "summary.md").read_text().split("\n\n")[1]  # what was run, not make's run
    assert head.startswith("Made by `python -m baselines.reproduce --modes ideal physics "
                           "--repeats 6 --max-steps 150`: modes ideal, physics, 6 repeats "
                           "(seeds 0 … 5), 150-step episodes. Cases are named by"), head
    # a second --resume keeps both complete modes as they are
    before = (out / "ideal" / "episodes.csv").read_bytes()
    again = _run(out, "--resume")
    assert again.returncode == 0 and "already complete" in again.stderr
    assert (out / "ideal" / "episodes.csv").read_bytes() == before


def test_a_paired_cell_does_not_depend_on_the_other_modes():
    """Each cell of the paired table resamples from its own stream: the physics column is the
    same whether the table holds every mode or only ideal and physics (the committed
    episodes), and the intervals hold their means."""
    from baselines.reproduce import MODES, paired_table

    def physics_cells(modes: list[str]) -> list[str]:
        rows = [r for r in paired_table(ROOT / "results", modes).splitlines()
                if r.startswith("| ") and "RPSO" in r]
        return [r.strip("| ").split(" | ")[1] for r in rows]

    alone, beside = physics_cells(["ideal", "physics"]), physics_cells(list(MODES))
    assert alone == beside and len(alone) == 7
    for cell in alone:  # "+0.83 [+0.36, +1.30]; +0.01 [-0.12, +0.15]"
        for part in cell.split("; "):
            mean, lo, hi = (float(x) for x in part.replace("[", "").replace("]", "")
                            .replace(",", "").split())
            assert lo <= mean <= hi


def test_the_page_header_says_what_its_modes_ran():
    """make reproduce's words for its own run (the committed page), the run itself otherwise:
    a subset, other repeats or episode lengths, and modes that differ from each other."""
    from baselines.reproduce import MODES, page_header

    summaries = {m: json.loads((ROOT / "results" / m / "summary.json").read_text())
                 for m in MODES}
    make = page_header(summaries, 20)
    assert make == ("Made by `make reproduce` (`python -m baselines.reproduce --bounds 20`: "
                    "every mode, 100 repeats).")
    assert (ROOT / "results" / "summary.md").read_text().split("\n\n")[1].startswith(make)
    assert page_header(summaries, 0) == ("Made by `python -m baselines.reproduce`: every mode, "
                                         "100 repeats (seeds 0 … 99).")
    short = json.loads(json.dumps(summaries["ideal"]))
    short["seeds"] = [0, 1, 2]
    short["config"]["env"]["episode"]["max_steps"] = 40
    assert page_header({"ideal": short, "physics": summaries["physics"]}, 0) == (
        "Made by `python -m baselines.reproduce`: modes ideal, physics, repeats ideal 3 (seeds "
        "0 … 2), physics 100 (seeds 0 … 99), episode lengths ideal 40, physics 750.")


@pytest.mark.parametrize("args, message", [
    (["--repeats", "0"], "repeats must be an integer >= 1, got 0"),
    (["--max-steps", "0"], "EpisodeConfig.max_steps must be an integer >= 1, got 0"),
    (["--workers", "-1"], "workers must be an integer >= 0, got -1"),
    (["--bounds", "-1"], "--bounds must be >= 0 episodes, got -1"),
    (["--report-only", "--modes", "ideal"], "--report-only needs a finished run"),
])
def test_bad_options_are_named_before_anything_runs(tmp_path, capsys, args, message):
    from baselines.reproduce import main

    assert main(["--out", str(tmp_path / "out"), *args]) == 2
    err = capsys.readouterr().err
    assert f"error: {message}" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_a_sigterm_between_modes_exits_143_and_names_it(tmp_path, capsys, monkeypatch):
    """A real SIGTERM where no evaluation runs (between modes, or the pages)."""
    import os

    from baselines import reproduce

    def between(*_: object) -> int:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler raises before this ends
        return 0

    monkeypatch.setattr(reproduce, "_reproduce", between)
    try:
        code = reproduce.main(["--out", str(tmp_path / "out"), "--modes", "ideal"])
    except KeyboardInterrupt as escaped:
        pytest.fail(f"the interrupt escaped: {escaped!r}")
    assert code == 143
    assert "interrupted (SIGTERM); finish with --resume" in capsys.readouterr().err
