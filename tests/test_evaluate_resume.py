"""The evaluation's journal: interrupted by real signals, then finished with ``--resume``.

A resumed run must give the outputs of an uninterrupted one: ``episodes.csv`` and
``fitness_curves.csv.gz`` byte for byte, ``summary.json`` but for the wall time.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from baselines.evaluate import (
    JOURNAL_NAME,
    EvalConfig,
    Interrupted,
    Journal,
    ResumeError,
    build_parser,
    config_from_args,
    evaluate,
    main,
    model_digest,
    run_episodes,
)
from swarm_env.config import ConfigError

ROOT = Path(__file__).parents[1]
OPTIONS = ["--cases", "adapted_rpso_dvc,adapted_rpso_rho2", "--repeats", "30",
           "--max-steps", "300", "--no-plots", "--quiet"]
TOTAL = 60
MESSAGE = re.compile(r"^interrupted( \(SIGTERM\))?: kept (\d+) of 60 episodes in (\S+); "
                     r"finish with --resume$")


def _command(out: Path, *extra: str, workers: int = 2) -> list[str]:
    return [sys.executable, "-m", "baselines.evaluate", "--out", str(out), *OPTIONS,
            "--workers", str(workers), *extra]


def _episodes(journal: Path) -> int:
    if not journal.exists():
        return 0
    return journal.read_bytes().count(b'"kind":"episode"')


def _same_outputs(a: Path, b: Path) -> None:
    for name in ("episodes.csv", "fitness_curves.csv.gz"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    for s in (sa, sb):
        s.pop("wall_time_s")
        s["config"].pop("workers")
    assert sa == sb


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted run of the same evaluation (in this process: one start-up less)."""
    out = tmp_path_factory.mktemp("reference")
    assert main(_command(out)[3:]) == 0
    assert not (out / JOURNAL_NAME).exists()  # deleted once the final outputs are written
    return out


@pytest.mark.parametrize(("signum", "workers", "backend"),
                         [(signal.SIGINT, 2, "batched"), (signal.SIGTERM, 2, "batched"),
                          (signal.SIGINT, 1, "batched"), (signal.SIGTERM, 2, "local")],
                         ids=["sigint", "sigterm", "sigint-1-worker", "sigterm-local"])
def test_signal_keeps_the_journal_and_resume_equals_an_uninterrupted_run(
        tmp_path, reference, signum, workers, backend):
    """The default (batched) backend and the local one: interrupted, resumed (on the other
    backend: the journal does not depend on it), equal to an uninterrupted run."""
    out = tmp_path / "ev"
    journal = out / JOURNAL_NAME
    proc = subprocess.Popen(_command(out, "--backend", backend, workers=workers), cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while _episodes(journal) < 3 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert proc.poll() is None, "the run ended before the signal"
        proc.send_signal(signum)
        sent = time.monotonic()
        _, err = proc.communicate(timeout=15)
        stopped = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + signum, err
    assert stopped < 5, f"took {stopped:.1f} s to stop"
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    match = MESSAGE.match(lines[0])
    assert match, lines[0]
    assert (match.group(1) is not None) == (signum == signal.SIGTERM)
    kept = int(match.group(2))
    assert Path(match.group(3)) == journal
    assert 3 <= kept < TOTAL and _episodes(journal) == kept
    assert not (out / "summary.json").exists()

    other = "local" if backend == "batched" else "batched"
    done = subprocess.run(_command(out, "--resume", "--backend", other, workers=workers), cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f"resume: {kept} of {TOTAL} episodes done" in done.stderr
    assert not journal.exists()
    _same_outputs(out, reference)


CFG = EvalConfig(cases=("adapted_rpso_dvc", "pso"), repeats=3, workers=1,
                 env={"max_steps": 30, "dynamics": "ideal"})


def _journal(out: Path, keep: int) -> Path:
    """A journal of CFG holding its first ``keep`` episodes and half of the next line."""
    out.mkdir()
    path = out / JOURNAL_NAME
    journal = Journal.new(path, CFG)
    run_episodes(CFG, progress=False, journal=journal)
    journal.close()
    lines = path.read_bytes().splitlines(keepends=True)  # header, session, episodes
    path.write_bytes(b"".join(lines[:2 + keep]) + lines[2 + keep][:200])
    return path


def test_a_line_cut_mid_write_is_dropped_and_its_episode_runs_again(tmp_path, capsys):
    full = tmp_path / "full"
    evaluate(CFG, full, progress=False, plots=False)
    path = _journal(tmp_path / "cut", keep=4)
    evaluate(CFG, tmp_path / "cut", progress=False, plots=False, resume=True)
    err = capsys.readouterr().err
    assert "dropped a partial last line" in err
    assert "4 of 6 episodes done" in err
    assert not path.exists()
    _same_outputs(tmp_path / "cut", full)


def test_resume_with_another_config_names_the_differing_keys(tmp_path, capsys):
    path = _journal(tmp_path / "ev", keep=2)
    kept = path.read_bytes()
    other = EvalConfig(cases=CFG.cases, repeats=4, workers=1, env=CFG.env)
    with pytest.raises(ResumeError, match=r"repeats: 3 there, 4 now"):
        evaluate(other, tmp_path / "ev", progress=False, plots=False, resume=True)
    argv = ["--out", str(tmp_path / "ev"), "--cases", "adapted_rpso_dvc,pso", "--repeats", "3",
            "--max-steps", "30", "--dynamics", "ideal", "--alpha", "0.7", "--workers", "1",
            "--quiet", "--no-plots", "--resume"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "policy.alpha: 0.9 there, 0.7 now" in err, err  # (and wrapper: the CLI says auto)
    assert path.read_bytes() == kept  # nothing was touched, not even the cut line


def test_resume_takes_the_same_config_spelled_another_way(tmp_path):
    """The resolved env config decides a result, not how its keywords were given: a default
    spelled out (dt=1.0) resumes and finishes as the uninterrupted run; a real change does not."""
    full = tmp_path / "full"
    evaluate(CFG, full, progress=False, plots=False)
    _journal(tmp_path / "ev", keep=2)
    spelled = EvalConfig(cases=CFG.cases, repeats=CFG.repeats, workers=1,
                         env={**CFG.env, "dt": 1.0})
    assert spelled.swarm_config() == CFG.swarm_config() and spelled.env != CFG.env
    evaluate(spelled, tmp_path / "ev", progress=False, plots=False, resume=True)
    # the same episodes and summary; the summary's env_overrides record the keywords as this
    # session gave them
    summaries = [tmp_path / d / "summary.json" for d in ("ev", "full")]
    given = [json.loads(p.read_text())["config"]["env_overrides"] for p in summaries]
    assert given == [spelled.env, CFG.env]
    for p in summaries:
        s = json.loads(p.read_text())
        s["config"]["env_overrides"] = {}
        p.write_text(json.dumps(s))
    _same_outputs(tmp_path / "ev", full)
    _journal(tmp_path / "other", keep=2)
    changed = EvalConfig(cases=CFG.cases, repeats=CFG.repeats, workers=1,
                         env={**CFG.env, "dt": 0.5})
    with pytest.raises(ResumeError, match=r"env.episode.dt: 1.0 there, 0.5 now"):
        evaluate(changed, tmp_path / "other", progress=False, plots=False, resume=True)


def test_a_journal_is_not_overwritten_without_resume(tmp_path):
    _journal(tmp_path / "ev", keep=2)
    with pytest.raises(ResumeError, match="--resume"):
        evaluate(CFG, tmp_path / "ev", progress=False, plots=False)


def test_resume_without_a_journal(tmp_path, capsys):
    out = tmp_path / "ev"
    first = evaluate(CFG, out, progress=False, plots=False, resume=True)
    assert "running from scratch" in capsys.readouterr().err
    again = evaluate(CFG, out, progress=False, plots=False, resume=True)
    assert "already complete" in capsys.readouterr().err
    assert again == json.loads(json.dumps(first))
    other = EvalConfig(cases=CFG.cases, repeats=CFG.repeats, seed=1, workers=1, env=CFG.env)
    with pytest.raises(ResumeError, match="seed: 0 there, 1 now"):
        evaluate(other, out, progress=False, plots=False, resume=True)


def test_interrupted_message_names_the_counts():
    err = Interrupted(signal.SIGTERM, 312, 700, Path("OUT") / JOURNAL_NAME)
    assert str(err) == ("interrupted (SIGTERM): kept 312 of 700 episodes in OUT/episodes.jsonl;"
                        " finish with --resume")
    assert err.exit_code == 143 and isinstance(err, KeyboardInterrupt)


@pytest.mark.parametrize("signum, line", [(signal.SIGINT, "interrupted"),
                                           (signal.SIGTERM, "interrupted (SIGTERM)")])
def test_a_signal_outside_the_episodes_names_itself(tmp_path, monkeypatch, capsys, signum,
                                                    line):
    """A signal that reaches the command line outside ``evaluate``'s episodes (its handler's
    exception, not an :class:`Interrupted`) gives the one line that names it, and 128 + its
    number."""
    def stopped(*args, **kwargs):
        signal.raise_signal(signum)  # through the command's own handler (cli_signals)
        raise AssertionError("the handler did not raise")

    monkeypatch.setattr("baselines.evaluate.evaluate", stopped)
    assert main(["--out", str(tmp_path / "x"), "--repeats", "1", "--quiet"]) == 128 + signum
    assert capsys.readouterr().err == line + "\n"


def test_cases_by_commas_spaces_or_both():
    def cases(*values: str) -> tuple[str, ...]:
        args = build_parser().parse_args(["--out", "x", "--cases", *values])
        return config_from_args(args).cases

    assert cases("pso,adapted_pso") == ("pso", "adapted_pso")
    assert cases("pso", "adapted_pso") == ("pso", "adapted_pso")
    assert cases("pso,adapted_pso", "adapted_rpso_dvc") == ("pso", "adapted_pso",
                                                             "adapted_rpso_dvc")
    with pytest.raises(ConfigError, match="nope"):
        cases("pso,nope")
    with pytest.raises(ConfigError, match="empty case name"):
        cases("pso,")


def test_a_summary_saved_before_a_config_field_existed_resumes(tmp_path):
    """A finished evaluation whose stored env lacks a field added later (here
    ``sensor.robot_ranges``) is the same evaluation, the field at its default; a real
    difference is still refused."""
    from baselines.evaluate import _check_same_config, result_config

    stored = result_config(CFG)
    assert "robot_ranges" in stored["env"]["sensor"]
    del stored["env"]["sensor"]["robot_ranges"]
    _check_same_config(stored, CFG, tmp_path)
    stored["env"]["sensor"]["range"] = 2.0
    with pytest.raises(ResumeError, match="env.sensor.range"):
        _check_same_config(stored, CFG, tmp_path)


def test_an_interrupt_right_after_a_journal_line_counts_that_episode(tmp_path):
    """The signal can land between writing an episode's journal line and counting it: the
    reported count is what the journal holds (what a resume finds), on either backend."""
    from baselines.evaluate import batched_backend, local_backend, read_journal

    class LateSignal(Journal):
        def append(self, record):  # noqa: ANN001, ANN202
            super().append(record)
            if read_journal(self.path) and len(read_journal(self.path).episodes) == 4:
                raise KeyboardInterrupt  # as if SIGINT arrived after the write

    for name, backend in (("local", local_backend), ("batched", batched_backend)):
        path = tmp_path / name / JOURNAL_NAME
        path.parent.mkdir()
        journal = LateSignal.new(path, CFG)
        with pytest.raises(Interrupted) as caught:
            run_episodes(CFG, progress=False, journal=journal, backend=backend)
        journal.close()
        assert caught.value.kept == 4 == len(read_journal(path).episodes), name


def test_a_resume_refuses_a_model_whose_files_changed(tmp_path):
    """The journal's header keeps a digest of each model's files: a retrained model at the
    same path would mix two models' episodes in one row, so the resume is refused."""
    import shutil

    model = tmp_path / "model"
    shutil.copytree(ROOT / "results" / "ppo", model, ignore=shutil.ignore_patterns("eval", "*.gif"))
    cfg = EvalConfig(cases=("ppo",), repeats=2, workers=1, models={"ppo": str(model)},
                     env={"max_steps": 5})
    out = tmp_path / "out"
    out.mkdir()
    Journal.new(out / JOURNAL_NAME, cfg).close()  # begun, nothing finished yet
    (model / "config.json").write_text((model / "config.json").read_text() + " ")
    with pytest.raises(ResumeError, match=r"the model files of \['ppo'\] .* changed since"):
        evaluate(cfg, out, progress=False, plots=False, resume=True)
    # the same files: the resume runs
    Journal.new(out / JOURNAL_NAME, cfg).close()
    summary = evaluate(cfg, out, progress=False, plots=False, resume=True)
    rows = (out / "episodes.csv").read_text().splitlines()[1:]
    assert sorted(r.split(",")[1] for r in rows) == ["0", "1"]
    # a complete summary is returned by a resume only for the files it ran (agents.compare
    # reuses evaluations this way)
    assert summary["model_digests"] == {"ppo": model_digest(model)}
    assert evaluate(cfg, out, progress=False, plots=False, resume=True)["cases"] == \
        summary["cases"]
    (model / "config.json").write_text((model / "config.json").read_text() + " ")
    with pytest.raises(ResumeError, match=r"changed since .*summary.json was written"):
        evaluate(cfg, out, progress=False, plots=False, resume=True)


def test_model_keys_that_collide_are_refused(tmp_path, capsys):
    """Two models of one algorithm would share the key ``ppo`` (the first dropped), and a
    model named as a scripted case would replace it under the scripted case's label."""
    ppo, shielded = ROOT / "results" / "ppo" / "model.zip", ROOT / "results" / "ppo_shield"
    assert main(["--out", str(tmp_path / "x"), "--model", str(ppo), "--model",
                 str(shielded)]) == 2
    err = capsys.readouterr().err
    assert f"--model {shielded}: the case key 'ppo' is --model {ppo}'s already" in err
    assert main(["--out", str(tmp_path / "x"), "--model", f"pso={ppo}"]) == 2
    assert "models ['pso'] are named as scripted cases" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
