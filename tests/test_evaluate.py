"""The evaluation CLI end to end on a short run, and the claims logic."""

from __future__ import annotations

import csv
import gzip
import json
import re
import subprocess
import sys

import pytest

from baselines.cases import PolicyParams
from baselines.claims import check_claims
from baselines.evaluate import EvalConfig, evaluate, main
from swarm_env.config import ConfigError

CASES = ["adapted_rpso_dvc", "adapted_rpso_rho2", "original_rpso_rho1", "pso"]


def test_cli_short_run_writes_valid_files(tmp_path):
    out = tmp_path / "ev"
    cmd = [sys.executable, "-m", "baselines.evaluate", "--out", str(out), "--repeats", "3",
           "--max-steps", "25", "--dynamics", "ideal", "--workers", "2", "--seed", "5",
           "--n-robots", "4", "--alpha", "0.8", "--cases", *CASES]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == [5, 6, 7]
    assert summary["config"]["env"]["n_robots"] == 4
    assert summary["config"]["env"]["episode"]["max_steps"] == 25
    assert summary["config"]["policy"]["alpha"] == 0.8
    assert set(summary["cases"]) == set(CASES)
    for case in CASES:
        c = summary["cases"][case]
        for key in ("final_fitness", "collided", "collided_fraction", "layers_passed"):
            assert set(c[key]) == {"median", "q1", "q3", "mean", "min", "max"}
            assert c[key]["min"] <= c[key]["q1"] <= c[key]["median"] <= c[key]["q3"] <= c[key][
                "max"]
        assert len(c["fitness_curve_median"]) == 26
        assert 0 <= c["collided"]["max"] <= 4
    with (out / "episodes.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 * len(CASES)
    with gzip.open(out / "fitness_curves.csv.gz", "rt") as fh:
        curves = list(csv.reader(fh))
    assert len(curves) == 1 + 3 * len(CASES) and len(curves[0]) == 2 + 26
    # the raw rows recompute the summary
    dvc = sorted(float(r["final_fitness"]) for r in rows if r["case"] == "adapted_rpso_dvc")
    assert dvc[1] == pytest.approx(summary["cases"]["adapted_rpso_dvc"]["final_fitness"][
        "median"], abs=1e-5)
    for name in ("fitness.png", "collisions.png", "results.md"):
        assert (out / name).stat().st_size > 1000 or name == "results.md"
    assert "Adapted RPSO + DVC" in (out / "results.md").read_text()


def test_same_seeds_same_results_with_1_and_2_workers(tmp_path):
    cfg1 = EvalConfig(cases=("adapted_rpso_dvc", "original_rpso_rho2"), repeats=3, workers=1,
                      env={"max_steps": 30, "dynamics": "physics"})
    cfg2 = EvalConfig(cases=cfg1.cases, repeats=3, workers=2, env=cfg1.env)
    a = evaluate(cfg1, progress=False)
    b = evaluate(cfg2, progress=False)
    for case in cfg1.cases:
        assert a["cases"][case]["fitness_curve_median"] == b["cases"][case][
            "fitness_curve_median"]
        assert a["cases"][case]["collided"] == b["cases"][case]["collided"]


def test_bad_options_fail_with_a_clear_error(capsys):
    assert main(["--out", "/tmp/x", "--cases", "nope"]) == 2
    assert "nope" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="repeats"):
        EvalConfig(repeats=0)
    with pytest.raises(ConfigError, match="dt"):
        EvalConfig(env={"dt": -1.0})


@pytest.mark.parametrize("kwargs, message", [
    ({"seed": -1}, "seed must be an integer >= 0, got -1"),
    ({"seed": 1.5}, "seed must be an integer >= 0, got 1.5"),
    ({"repeats": 2.5}, "repeats must be an integer >= 1, got 2.5"),
    ({"repeats": True}, "repeats must be an integer >= 1, got True"),
    ({"workers": -1}, "workers must be an integer >= 0, got -1"),
    ({"cases": ()}, "cases must name at least one case"),
    ({"policy": PolicyParams(desired_speed=100.0)}, "desired_speed = 100.0 exceeds the robot's "
                                                    "max speed 3.0"),
    ({"policy": PolicyParams(desired_speed=2.0), "env": {"max_speed": 1.5}}, "max speed 1.5"),
    ({"wrapper": "bogus"}, "wrapper must be one of ['pso', 'clip', 'none', 'auto'], got 'bogus'"),
])
def test_a_bad_evaluation_config_is_refused_before_any_episode(kwargs, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        EvalConfig(**kwargs)


def test_the_command_line_names_a_bad_seed_or_speed(tmp_path, capsys):
    for args, message in ((["--seed", "-1"], "error: seed must be an integer >= 0, got -1"),
                          (["--model-wrapper", "clip"], "error: --model-wrapper clip needs "
                                                        "--model"),
                          (["--desired-speed", "100"], "error: desired_speed = 100.0 exceeds")):
        assert main(["--out", str(tmp_path / "x"), "--repeats", "1", *args]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err
        assert not (tmp_path / "x").exists()
    (tmp_path / "file").write_text("")
    assert main(["--out", str(tmp_path / "file"), "--repeats", "1"]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


def test_a_model_that_cannot_run_here_is_refused_before_any_episode(tmp_path, capsys):
    """A folder without model.zip, a file that is not a model, or a model of other
    observations failed in a worker with a traceback after the scripted cases were journaled
    (and the corrected command was then refused for that journal); each is refused up front,
    naming the model, and nothing is written. A shape mismatch names the env's fields."""
    from pathlib import Path

    (tmp_path / "empty").mkdir()
    (tmp_path / "junk.zip").write_text("not a zip")
    ppo = Path(__file__).parents[1] / "results" / "ppo"
    for spec, extra, message in (
            (str(tmp_path / "empty"), [], r"--model empty=.*empty: FileNotFoundError: no SB3 "
                                          r"model at"),
            (str(tmp_path / "junk.zip"), [], r"--model junk=.*junk\.zip: BadZipFile: "),
            (str(ppo), ["--robot-model", "diff_drive"],
             r"--model ppo=.*ppo: ValueError: model .* takes observations of shape \(37,\), "
             r"the env gives \(38,\) \(the env's fields: position 2, velocity 2, last_command "
             r"2, heading 1, cost 1,")):
        out = tmp_path / "out"
        assert main(["--out", str(out), "--cases", "adapted_rpso_dvc", "--repeats", "1",
                     "--max-steps", "5", "--workers", "1", "--model", spec, *extra]) == 2
        err = capsys.readouterr().err
        assert re.search(message, err) and "Traceback" not in err, err
        assert not out.exists()


def _fake(cases):
    """A summary with given (median collided, mean collided, median fitness, early fitness)."""
    out = {}
    for case, (med_c, mean_c, med_f, early) in cases.items():
        curve = [0.0] * 11
        curve[10] = early
        out[case] = {"collided": {"median": med_c, "mean": mean_c},
                     "final_fitness": {"median": med_f, "mean": med_f},
                     "fitness_curve_median": curve}
    return {"n_robots": 6, "layer_x": [7, 12.5, 18, 23.5, 29, 34.5], "cases": out}


def test_claims_logic_reports_failures():
    good = _fake({
        "original_rpso_rho0.5": (6, 5.5, 4, 3.0), "original_rpso_rho1": (5, 5.0, 5, 3.0),
        "original_rpso_rho2": (4, 4.0, 7, 3.0), "adapted_rpso_rho0.5": (6, 6.0, 9, 2.0),
        "adapted_rpso_rho1": (5, 5.0, 12, 2.0), "adapted_rpso_rho2": (0, 0.1, 2, 1.0),
        "adapted_rpso_dvc": (0, 0.3, 36, 2.0)})
    assert all(c.holds for c in check_claims(good))
    bad = json.loads(json.dumps(good))
    bad["cases"]["adapted_rpso_dvc"]["collided"]["median"] = 1
    bad["cases"]["adapted_rpso_rho1"]["collided"]["mean"] = 6.5  # not falling with ρ
    results = {c.number: c.holds for c in check_claims(bad)}
    assert results["1"] is False and results["4b"] is False and results["2"] is True
    # a case outside Table 1 (the safe DVC, faster here) is not in the paper's comparison
    extra = json.loads(json.dumps(good))
    extra["cases"]["adapted_rpso_dvc_safe"] = _fake({"x": (0, 0.0, 40, 0.5)})["cases"]["x"]
    assert all(c.holds for c in check_claims(extra))
