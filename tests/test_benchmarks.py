"""The step-rate harness runs end to end, and its floor does the env's sensing work.

No timed asserts: the numbers only have to exist and be positive (machines are noisy).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks.floor import FloorSensor, FloorWorld
from benchmarks.step_rate import grid_start, summarize
from swarm_env.course import Course
from swarm_env.sensors import SectorScanner as Sensor

ROOT = Path(__file__).parent.parent


def _positive(summary: dict, what: str) -> None:
    assert summary.get("n", 0) >= 1, f"{what}: no rounds"
    for key in ("median", "q25", "q75", "min", "max"):
        assert math.isfinite(summary[key]) and summary[key] > 0, f"{what}.{key} = {summary[key]}"


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("bench")
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks.step_rate", "--quick", "--out", str(out)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=180,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "| variant |" in proc.stdout  # the Markdown is printed
    return json.loads((out / "step_rate.json").read_text()), out


def test_quick_run_writes_every_section(quick_report: tuple[dict, Path]) -> None:
    report, out = quick_report
    for section in ("command", "machine", "settings", "step_rate", "dvc", "floor", "ratios",
                    "peers", "scaling", "memory", "reset"):
        assert section in report, section
    m = report["machine"]
    assert m["cpu_count"] >= 1 and m["python"] and m["numpy"] and m["pymunk"] and m["date"]
    expected = {"step_rate": 4, "dvc": 2, "floor": 2}
    for section, count in expected.items():
        assert len(report[section]) == count, section
        for name, r in report[section].items():
            assert "error" not in r, (name, r.get("error"))
            _positive(r["us_per_step"], f"{name}.us_per_step")
            _positive(r["steps_per_s"], f"{name}.steps_per_s")
    for name, r in report["dvc"].items():
        _positive(r["policy_us_per_step"], f"{name}.policy")
        _positive(r["loop_us_per_step"], f"{name}.loop")
        assert r["loop_us_per_step"]["median"] > r["us_per_step"]["median"]
    assert report["step_rate"]["swarm_physics_random"]["episodes_completed"] >= 1
    ratios = report["ratios"]
    for base in ("env_over_floor", "env_over_floor_sensing"):
        assert len(ratios[base]) == 6
        for name, s in ratios[base].items():
            _positive(s, f"{base}.{name}")
    _positive(ratios["floor_sensing_over_floor"], "floor_sensing_over_floor")
    for name, r in report["peers"].items():
        if "us_per_step" in r:
            _positive(r["steps_per_s"], name)
            for s in r["swarm_over_peer_steps_per_s"].values():
                _positive(s, f"{name} ratio")
        else:
            assert "skipped" in r["error"], r["error"]
    rows = report["scaling"]["rows"]
    assert [int(n) for n in rows] == report["settings"]["scaling_n"] == [6, 30, 100]
    for n, row in rows.items():
        _positive(row["env"]["us_per_step"], f"scaling env N={n}")
        _positive(row["floor_sensing"]["us_per_step"], f"scaling floor N={n}")
        assert row["env_us_per_robot"] > 0 and row["floor_sensing_us_per_robot"] > 0
        _positive(row["env_over_floor_sensing"], f"scaling ratio N={n}")
    growth = report["scaling"]["per_robot_growth"]
    assert growth["from_n"] == 30 and growth["env"] > 0 and growth["floor_sensing"] > 0
    mem = report["memory"]
    assert "error" not in mem, mem.get("error")
    assert mem["resets"] == 1000 and mem["episode_steps"] > 0
    for key in ("rss_after_episode_mib", "peak_rss_after_episode_mib",
                "rss_before_resets_mib", "rss_after_resets_mib", "us_per_reset"):
        assert mem[key] > 0, key
    assert math.isfinite(mem["growth_bytes_per_reset"])
    assert math.isfinite(mem["slope_bytes_per_reset"])
    _positive(report["reset"]["sampled_us"], "reset sampled")
    _positive(report["reset"]["given_positions_us"], "reset given")
    rows = report["scenarios"]["rows"]
    assert len(rows) == 2 * 8  # every scenario of SCENARIOS, random actions and small command
    for row in rows.values():
        assert row["error"] is None, row
        _positive(row["us_per_step"], f"scenario {row['name']}")
        _positive(row["ratio"], f"scenario {row['name']} ratio")
    for row in report["models"]["rows"].values():
        assert row["error"] is None, row
        _positive(row["ratio"], f"model {row['name']} ratio")
    markdown = (out / "step_rate.md").read_text()
    for heading in ("## Step rate", "## DVC policy", "## Peers", "## Scaling", "## Memory",
                    "## Scenarios"):
        assert heading in markdown
    assert "--quick" in markdown  # the command line


@pytest.mark.parametrize("n", [1, 6, 40])
def test_floor_sensing_matches_swarm_env_sensor(n: int) -> None:
    course = Course.generate()
    rng = np.random.default_rng(n)
    positions = np.column_stack([
        rng.uniform(course.x_min, course.x_max, n),
        rng.uniform(-course.half_height, course.half_height, n),
    ])
    # a tight cluster too, so that robots see each other
    positions[: n // 2] = rng.uniform(-3.0, 3.0, (n // 2, 2))
    args = (course.obstacles, course.walls, 0.5, 3.0, 6)
    expected = Sensor(*args).sense(positions)
    distance, direction, present = FloorSensor(*args).sense(positions)
    np.testing.assert_array_equal(present, expected.present)
    np.testing.assert_allclose(distance, expected.distance, rtol=0, atol=1e-9)
    np.testing.assert_allclose(direction, expected.direction, rtol=0, atol=1e-9)
    assert present.any()


def test_floor_world_moves_the_robots_and_senses() -> None:
    course = Course.generate()
    start = grid_start(6)
    world = FloorWorld(course, start, sensing=True)
    for _ in range(3):
        world.step(np.tile([0.5, 0.0], (6, 1)))
    np.testing.assert_allclose(world.positions, start + [1.5, 0.0], atol=1e-9)
    assert world.readings is not None and world.readings[0].shape == (6, 6)


def test_summarize() -> None:
    s = summarize([3.0, 1.0, 2.0, math.nan])
    assert (s["median"], s["min"], s["max"], s["n"]) == (2.0, 1.0, 3.0, 3)
    assert summarize([]) == {"n": 0}


def test_one_block_alone_at_a_time(capsys: pytest.CaptureFixture[str]) -> None:
    from benchmarks.step_rate import main

    with pytest.raises(SystemExit) as stop:
        main(["--models-only", "--safety-only"])
    assert stop.value.code == 2
    assert "--safety-only: not allowed with argument --models-only" in capsys.readouterr().err
