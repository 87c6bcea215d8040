"""agents.compare: real tiny trainings and evaluations, the statistics wired to the episodes,
resuming (kept runs and evaluations are skipped), and a run of other settings refused."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.compare import CompareConfig, compare, main  # noqa: E402
from agents.stats import iqm  # noqa: E402
from swarm_env.config import ConfigError  # noqa: E402

SMALL_ENV = {"n_robots": 2, "max_steps": 20}


def _cfg(**kw: object) -> CompareConfig:
    base = dict(algos=("sb3_ppo",), seeds=2, timesteps=128, cases=("adapted_rpso_dvc",),
                repeats=3, workers=1, env=dict(SMALL_ENV))
    base.update(kw)
    return CompareConfig(**base)  # type: ignore[arg-type]


def _final_fitness(folder: Path, case: str) -> list[float]:
    with open(folder / "episodes.csv", newline="") as fh:
        return [float(r["final_fitness"]) for r in csv.DictReader(fh) if r["case"] == case]


def test_compare_trains_evaluates_and_resumes(tmp_path: Path):
    out = tmp_path / "cmp"
    first = compare(_cfg(), out)
    case = first["cases"]["sb3_ppo"]
    f = case["final_fitness"]
    assert (f["n_runs"], f["n_tasks"], f["n_episodes"], f["resampled"]) == (2, 1, 3, "runs")
    scores = np.array([_final_fitness(out / "eval" / "sb3_ppo" / f"seed_{s}", f"sb3_ppo_s{s}")
                       for s in (0, 1)])
    assert f["iqm"] == pytest.approx(iqm(scores))
    assert f["ci_low"] <= f["iqm"] <= f["ci_high"]
    dvc = first["cases"]["adapted_rpso_dvc"]["final_fitness"]
    assert (dvc["n_runs"], dvc["n_episodes"], dvc["resampled"]) == (1, 3, "episodes")
    assert dvc["iqm"] == pytest.approx(iqm(np.array(
        _final_fitness(out / "eval" / "baselines", "adapted_rpso_dvc"))))
    assert [s["seed"] for s in case["per_seed"]] == [0, 1]
    md = (out / "compare.md").read_text()
    # what was asked, and what the whole rollouts trained (it read as the asked budget only)
    done = case["per_seed"][0]["timesteps_done"]
    assert done >= 128 and f"128 robot transitions per seed asked (trained, in whole " \
        f"rollouts: PPO (SB3) {done:,})" in md, md.splitlines()[0]
    assert "`sb3_ppo`" in md and "`adapted_rpso_dvc`" in md
    assert json.loads((out / "compare.json").read_text())["cases"] == first["cases"]
    # the same command again: training and evaluations are kept, the numbers identical
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*")
              if p.name in ("model.zip", "summary.json")}
    assert len(stamps) == 2 + 3  # two models; two model evaluations and the baselines'
    again = compare(_cfg(), out)
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    assert again["cases"] == first["cases"]
    # one more seed trains and evaluates only that one
    third = compare(_cfg(seeds=3), out)
    assert third["cases"]["sb3_ppo"]["final_fitness"]["n_runs"] == 3
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    # a kept run of other settings is refused, naming the field
    with pytest.raises(ConfigError, match="timesteps"):
        compare(_cfg(timesteps=256), out)


def test_compare_cli_and_bad_options(tmp_path: Path, capsys: pytest.CaptureFixture):
    assert main(["--out", str(tmp_path / "x"), "--algos", "sb3_ppo,nope"]) == 2
    assert "nope" in capsys.readouterr().err
    assert main(["--out", str(tmp_path / "x"), "--algo-seeds", "rllib_ppo=2",
                 "--algos", "sb3_ppo"]) == 2
    assert "algo_seeds" in capsys.readouterr().err
    assert main(["--out", str(tmp_path / "x"), "--algo-seeds", "sb3_ppo"]) == 2
    assert "ALGO=N" in capsys.readouterr().err
    assert main(["--out", str(tmp_path / "x"), "--eval-seed", "-1"]) == 2  # before training
    assert "eval_seed must be an integer >= 0, got -1" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_compare_both_backends(tmp_path: Path):
    """SB3 and RLlib PPO side by side (a real local Ray), RLlib with fewer seeds."""
    pytest.importorskip("ray.rllib")
    out = tmp_path / "both"
    result = compare(_cfg(algos=("sb3_ppo", "rllib_ppo"), timesteps=256,
                          algo_seeds={"rllib_ppo": 1}), out)
    assert result["cases"]["rllib_ppo"]["final_fitness"]["n_runs"] == 1
    assert result["cases"]["sb3_ppo"]["final_fitness"]["n_runs"] == 2
    assert (out / "runs" / "rllib_ppo" / "seed_0" / "checkpoint").is_dir()
    assert "PPO (RLlib) 0–0" in (out / "compare.md").read_text()


def test_a_run_saved_before_a_config_field_existed_is_the_same_run(tmp_path: Path) -> None:
    """A ``config.json`` written before a config field was added (its env lacks the key) is the
    run the comparison asks for, the field at its default; another value is still refused."""
    from agents.compare import _expected_record, _run_state

    cfg = _cfg()
    expected = _expected_record(cfg, "sb3_ppo", 0)
    old = json.loads(json.dumps(expected))
    del old["env"]["sensor"]["robot_ranges"]  # the field safety-speed added in this milestone
    (tmp_path / "config.json").write_text(json.dumps({**old, "status": "done"}))
    assert _run_state(tmp_path, expected) == "done"
    old["env"]["sensor"]["range"] = 2.0
    (tmp_path / "config.json").write_text(json.dumps({**old, "status": "done"}))
    with pytest.raises(ConfigError, match=r"env\.sensor\.range=2\.0, this comparison asks 3\.0"):
        _run_state(tmp_path, expected)


def test_a_kept_run_trained_with_other_settings_is_refused(tmp_path: Path) -> None:
    """A finished run in the comparison's folder trained with other settings than the
    comparison passes (here: the clip wrapper, 1 env copy, γ 0.5, no normalization) is refused,
    naming the first field, not kept; so is any one setting the trainer's resume compares."""
    from agents.compare import _expected_record, _run_state
    from agents.train import train

    out = tmp_path / "cmp"
    folder = out / "runs" / "sb3_ppo" / "seed_0"
    train("ppo", 10, 0, 1, "clip", folder, {"n_robots": 2, "max_steps": 5},
          hyperparameters={"gamma": 0.5, "n_steps": 8, "batch_size": 16}, normalize=False,
          progress_bar=False, verbose=0)
    cfg = _cfg(seeds=1, timesteps=10, repeats=1, env={"n_robots": 2, "max_steps": 5})
    with pytest.raises(ConfigError, match=r"seed_0 holds a run with n_envs=1, this comparison "
                                          r"asks 4"):
        compare(cfg, out)
    assert not (out / "eval").exists()
    # each setting alone, on the record the comparison expects
    expected = _expected_record(cfg, "sb3_ppo", 0)
    assert set(expected) == {"backend", "algo", "timesteps", "seed", "n_envs", "wrapper", "env",
                             "hyperparameters", "normalize", "normalize_reward", "clip_obs",
                             "shield"}
    for key, value, named in (("wrapper", {**expected["wrapper"], "mode": "clip"}, "wrapper.mode"),
                              ("hyperparameters", {**expected["hyperparameters"], "gamma": 0.5},
                               "hyperparameters.gamma"),
                              ("normalize", False, "normalize"),
                              ("normalize_reward", False, "normalize_reward"),
                              ("clip_obs", 5.0, "clip_obs"),
                              ("shield", {"margin": 0.01}, "shield")):
        (tmp_path / "config.json").write_text(json.dumps({**expected, key: value,
                                                          "status": "done"}))
        with pytest.raises(ConfigError, match=rf"holds a run with {re.escape(named)}="):
            _run_state(tmp_path, expected)
    # the vector env is the run's own (a resumed run keeps it): either is the comparison's run
    for vec_env in ("batched", "supersuit"):
        (tmp_path / "config.json").write_text(json.dumps({**expected, "vec_env": vec_env,
                                                          "status": "done"}))
        assert _run_state(tmp_path, expected) == "done"


def test_the_committed_comparison_keeps_its_runs() -> None:
    """``results/compare``'s training runs are the runs its command asks for (README: the same
    command skips everything already trained), under the full settings check."""
    from agents.compare import _expected_record, _run_state, run_dir

    root = Path(__file__).resolve().parents[1] / "results" / "compare"
    c = json.loads((root / "compare.json").read_text())["config"]  # committed: must exist
    assert "rllib_ppo" in c["algos"] and "sb3_ppo" in c["algos"]
    cfg = CompareConfig(algos=tuple(c["algos"]), seeds=c["seeds"], timesteps=c["timesteps"],
                        env=c["env_overrides"], env_runners=c["env_runners"])
    for algo in cfg.algos:
        for seed in range(c["algo_seeds"][algo]):
            assert _run_state(run_dir(root, algo, seed), _expected_record(cfg, algo, seed)) \
                == "done", (algo, seed)
