"""The ``goal`` scenario: y_g pinned to the goal; the arrival metrics; the API tests."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import swarm_env
from swarm_env.scenario import GoalReaching


def _dvc_episode(steps: int, **kwargs: object) -> tuple[object, list[np.ndarray]]:
    from baselines.cases import make_policy
    from swarm_env.policy import act

    env = swarm_env.parallel_env(max_steps=steps, dynamics="ideal", **kwargs)
    obs, _ = env.reset(seed=1)
    policy = make_policy("adapted_rpso_dvc", env)
    policy.reset(seed=1)
    seen = [env.observation_array()]
    while env.agents:
        obs, *_ = env.step(act(policy, obs, list(env.agents)))
        seen.append(env.observation_array())
    return env, seen


def test_every_robot_receives_the_goal_as_its_global_best():
    env, seen = _dvc_episode(40, scenario="goal", source=(45.0, 4.0))
    assert isinstance(env.scenario, GoalReaching) and "goal" in swarm_env.scenarios()
    lay = env.obs_layout
    for obs in seen:
        np.testing.assert_array_equal(obs[:, lay["global_best"]],
                                      np.tile(np.float32([45.0, 4.0]), (6, 1)))
        np.testing.assert_array_equal(obs[:, lay["global_best_cost"]], 0.0)
    # the personal bests still follow eq. 4 (never worse, the cost at a visited point)
    pb = np.stack([o[:, lay["personal_best_cost"]][:, 0] for o in seen])
    assert (np.diff(pb, axis=0) <= 0).all()
    # and the pin changes the episode: the default's y_g is a robot's best
    default = swarm_env.parallel_env(source=(45.0, 4.0))
    default.reset(seed=1)
    assert not np.array_equal(default.observation_array()[:, lay["global_best"]],
                              seen[0][:, lay["global_best"]])


def test_course_start_and_cost_are_the_defaults():
    goal, default = swarm_env.parallel_env(scenario="goal"), swarm_env.parallel_env()
    a, _ = goal.reset(seed=2)
    b, _ = default.reset(seed=2)
    np.testing.assert_array_equal(goal.course.obstacles, default.course.obstacles)
    np.testing.assert_array_equal(goal.world.positions, default.world.positions)
    np.testing.assert_array_equal(goal.cost, default.cost)
    lay = goal.obs_layout
    keep = np.r_[lay["position"], lay["velocity"], lay["cost"], lay["personal_best"],
                 lay["personal_best_cost"], lay["sectors"]]
    np.testing.assert_array_equal(goal.observation_array()[:, keep],
                                  default.observation_array()[:, keep])


def test_arrival_time_and_robots_lost():
    env = swarm_env.parallel_env(scenario="goal", dynamics="ideal", max_steps=30)
    env.reset(seed=0)
    _, _, _, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    m = infos["robot_0"]["swarm"]
    assert m["arrival_time"] is None and m["n_collided"] == 0
    assert (m["source_x"], m["source_y"]) == (60.0, 0.0)
    json.dumps(m)
    angle = np.arange(6) * np.pi / 3
    far = np.c_[55.0 + 2.5 * np.cos(angle), 2.5 * np.sin(angle)]  # mean distance 5.31 m
    env.reset(seed=0, options={"positions": far})
    assert env.swarm_metrics().arrival_time is None
    # every robot moves 0.25 m/s toward the goal: the mean is below 5 m at t = 2 s
    times = []
    for _ in range(4):
        p = env.world.positions
        toward = (np.array([60.0, 0.0]) - p) / np.hypot(*(np.array([60.0, 0.0]) - p).T)[:, None]
        _, _, _, _, infos = env.step({a: 0.25 * toward[i] for i, a in enumerate(env.agents)})
        times.append(infos["robot_0"]["swarm"]["arrival_time"])
    assert times == [None, 2.0, 2.0, 2.0]
    # a robot driven into a wall is lost, and counted
    env.reset(seed=0)
    actions = {a: np.zeros(2) for a in env.agents}
    actions["robot_0"] = np.array([0.0, 3.0])
    for _ in range(6):
        _, _, _, _, infos = env.step({a: actions[a] for a in env.agents})
    assert infos[env.agents[0]]["swarm"]["n_collided"] >= 1


@pytest.mark.parametrize("kw", [{}, {"comm_range": 4.0}])
def test_parallel_api_and_seed_tests(kw):
    parallel_api_test(swarm_env.parallel_env(scenario="goal", max_steps=40, **kw),
                      num_cycles=50)
    parallel_seed_test(lambda: swarm_env.parallel_env(scenario="goal", max_steps=40, **kw))


def test_evaluate_runs_every_case_on_it(tmp_path):
    from baselines.cases import ALL_CASES
    from baselines.evaluate import main

    assert main(["--out", str(tmp_path), "--scenario", "goal", "--repeats", "1",
                 "--max-steps", "15", "--workers", "1", "--no-plots", "--quiet",
                 "--cases", ",".join(ALL_CASES)]) == 0


def test_the_goal_study_writes_its_outputs(tmp_path):
    from baselines.study_moving_source import goal_study

    rows = goal_study(tmp_path, repeats=1, cases=("adapted_rpso_dvc", "pso"),
                      env={"max_steps": 20})
    assert {(r["scenario"], r["case"]) for r in rows} == {
        (s, c) for s in ("goal", "default (searching)") for c in ("adapted_rpso_dvc", "pso")}
    for name in ("episodes.csv", "summary.csv", "goal.png", "results.md"):
        assert (tmp_path / name).stat().st_size > 0
