"""The TorchRL adapter (agents.integrations.make_torchrl_env) on real torchrl 0.11: its specs
against TorchRL's own checker, rollouts to the episode's end with finished robots masked,
faithfulness to the swarm env, seeding and errors."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from tensordict import TensorDict, TensorDictBase  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import swarm_env  # noqa: E402
from agents.integrations import make_torchrl_env  # noqa: E402
from swarm_env.config import ConfigError  # noqa: E402

SMALL = {"n_robots": 3, "max_steps": 30}


def test_check_env_specs() -> None:
    env = make_torchrl_env(**SMALL)
    check_env_specs(env, seed=0, break_when_any_done="both")
    assert env.group_map == {"agents": ["robot_0", "robot_1", "robot_2"]}
    assert env.full_done_spec["agents", "done"].shape == (3, 1)
    assert env.full_action_spec["agents", "action"].shape == (3, 2)


def _left_then_nan(td: TensorDictBase) -> TensorDictBase:
    """Robot 0 drives left into the wall, the others stand still; once a robot is masked its
    action is NaN, which the swarm env would refuse if it ever reached it."""
    action = torch.zeros(3, 2)
    action[0, 0] = -3.0
    action[~td.get(("agents", "mask"))] = float("nan")
    td.set(("agents", "action"), action)
    return td


def test_rollout_to_the_end_with_a_finished_robot_masked() -> None:
    env = make_torchrl_env(dynamics="ideal", **SMALL)
    env.set_seed(0)
    r = env.rollout(1000, policy=_left_then_nan)
    assert r.batch_size == (SMALL["max_steps"],)  # stopped by the root done, at the time limit
    nxt = r["next"]
    assert nxt["done"][-1].item() and nxt["truncated"][-1].item()
    assert not nxt["terminated"][-1].item() and not nxt["done"][:-1].any()
    done0 = nxt["agents", "terminated"][:, 0, 0]
    k = int(done0.nonzero()[0])  # robot 0's collision step
    assert done0[k:].all() and not done0[:k].any()
    assert nxt["agents", "reward"][k, 0, 0] < -5  # its collision penalty
    assert (nxt["agents", "reward"][k + 1:, 0] == 0).all()
    assert nxt["agents", "observation"][k, 0].any()  # the collision step's real observation
    assert not nxt["agents", "observation"][k + 1:, 0].any()
    assert not nxt["agents", "mask"][k:, 0].any() and nxt["agents", "mask"][:-1, 1:].all()
    assert torch.isnan(r["agents", "action"][k + 1:, 0]).all()  # sent, and dropped
    assert nxt["agents", "info", "collided"][k:, 0].all()
    assert nxt["agents", "truncated"][-1, 1:].all() and not nxt["agents", "truncated"][-1, 0]
    assert nxt["swarm", "n_collided"][-1].item() == 1
    assert nxt["swarm", "fitness"].dtype == torch.float64


def test_random_rollout_ends_when_every_robot_collided() -> None:
    env = make_torchrl_env(n_robots=3)  # 750 steps: random commands crash every robot first
    env.set_seed(1)
    torch.manual_seed(1)
    r = env.rollout(1000)
    last = r["next"][-1]
    assert r.batch_size[0] < 750
    assert last["done"].item() and last["terminated"].item() and not last["truncated"].item()
    assert last["agents", "terminated"].all() and last["swarm", "n_operational"].item() == 0


def test_matches_the_swarm_env() -> None:
    """The same seed and commands give the swarm env's own observations and rewards."""
    commands = np.random.default_rng(2).uniform(-0.5, 0.5, (SMALL["max_steps"], 3, 2))
    env = make_torchrl_env(**SMALL)
    env.set_seed(4)
    td = env.reset()
    swarm = swarm_env.parallel_env(**SMALL)
    observations, _ = swarm.reset(seed=4)
    np.testing.assert_array_equal(td["agents", "observation"].numpy(),
                                  np.stack([observations[a] for a in swarm.agents]))
    for command in commands:
        td.set(("agents", "action"), torch.as_tensor(command, dtype=torch.float32))
        td = env.step(td)
        index = swarm.agent_name_mapping
        observations, rewards, _, _, _ = swarm.step(
            {a: command[index[a]].astype(np.float32) for a in swarm.agents})
        for a in observations:
            i = index[a]
            np.testing.assert_array_equal(td["next", "agents", "observation"][i].numpy(),
                                          observations[a])
            assert td["next", "agents", "reward"][i, 0].item() == pytest.approx(rewards[a],
                                                                                rel=1e-6)
        assert td["next", "swarm", "fitness"].item() == swarm.swarm_metrics().fitness
        if td["next", "done"].item():
            break
        td = td["next"]


def test_same_seed_same_rollout() -> None:
    def run(seed: int) -> TensorDictBase:
        env = make_torchrl_env(**SMALL)
        env.set_seed(seed)
        torch.manual_seed(0)
        return env.rollout(20, break_when_any_done=False)

    a, b, c = run(3), run(3), run(4)
    assert (a == b).all()
    assert not torch.equal(a["agents", "observation"][0], c["agents", "observation"][0])


def test_errors() -> None:
    with pytest.raises(ConfigError, match="bogus"):
        make_torchrl_env(bogus=1)
    with pytest.raises(ValueError, match="render_mode"):
        make_torchrl_env(render_mode="rgb_array")
    env = make_torchrl_env(**SMALL)
    env.reset()
    partial = TensorDict({("agents", "_reset"): torch.tensor([[True], [False], [False]])},
                         batch_size=())
    with pytest.raises(RuntimeError, match="resets as a whole"):
        env.reset(partial)
    td = env.reset()
    td.set(("agents", "action"), torch.full((3, 2), float("nan")))
    with pytest.raises(ValueError, match="robot_0.*finite"):
        env.step(td)


def test_readme_torchrl_example_runs() -> None:
    from tests.test_gym_views import readme_blocks

    namespace: dict = {}
    exec(compile(readme_blocks()[1], "README.md", "exec"), namespace)  # noqa: S102
    assert namespace["rollout"]["next", "done"][-1].item()


# --- the vectorized adapter on the batched env ----------------------------------------------
def test_batched_check_env_specs_and_shapes() -> None:
    env = make_torchrl_env(num_envs=3, **SMALL)
    check_env_specs(env, seed=0)
    assert env.batch_size == torch.Size([3])
    assert env.full_action_spec["agents", "action"].shape == (3, 3, 2)
    assert env.full_done_spec["agents", "done"].shape == (3, 3, 1)
    assert env.full_observation_spec["swarm", "fitness"].shape == (3, 1)


def _random_actions(td: TensorDictBase, rng: np.random.Generator) -> TensorDictBase:
    shape = td.get(("agents", "mask")).shape
    td.set(("agents", "action"), torch.as_tensor(rng.uniform(-3.0, 3.0, (*shape, 2)),
                                                 dtype=torch.float32))
    return td


def test_batched_env_b_is_the_single_adapters_first_episode() -> None:
    """set_seed(s): env b of the vectorized adapter gives the single adapter's tensordicts for
    seed s + b, key for key, through its first episode (collisions and the time limit)."""
    b_envs = 3
    batched = make_torchrl_env(num_envs=b_envs, dynamics="ideal", **SMALL)
    singles = [make_torchrl_env(dynamics="ideal", **SMALL) for _ in range(b_envs)]
    batched.set_seed(4)
    td = batched.reset()
    tds = []
    for b, env in enumerate(singles):
        env.set_seed(4 + b)
        tds.append(env.reset())
        assert (td[b] == tds[b]).all()
    rng = np.random.default_rng(1)
    running = np.ones(b_envs, dtype=bool)
    while running.any():
        td = batched.step(_random_actions(td, rng))
        for b in np.flatnonzero(running).tolist():
            tds[b].set(("agents", "action"), td["agents", "action"][b])
            tds[b] = singles[b].step(tds[b])
            assert (td["next"][b] == tds[b]["next"]).all(), b
            if tds[b]["next", "done"].item():
                running[b] = False
            tds[b] = tds[b]["next"]
        td = td["next"]
    assert td["agents", "terminated"].any() and td["agents", "truncated"].any()


def test_batched_resets_are_seeded_and_reproducible() -> None:
    """TorchRL resets finished envs only; env b's k-th reset runs seed s + b + k·B, so two
    runs with one seed are equal and a reset env starts the swarm env's episode of that seed."""
    def run() -> TensorDictBase:
        env = make_torchrl_env(num_envs=2, **SMALL)
        env.set_seed(7)
        torch.manual_seed(0)
        return env.rollout(70, break_when_any_done=False)

    a = run()
    assert (a == run()).all()
    done = a["next", "done"][..., 0]
    assert done[0].sum() >= 2  # env 0 ran into its third episode
    first_end = int(torch.nonzero(done[0])[0])
    restart = a["agents", "observation"][0, first_end + 1].numpy()  # env 0's second episode
    swarm = swarm_env.parallel_env(**SMALL)
    observations, _ = swarm.reset(seed=7 + 0 + 1 * 2)
    np.testing.assert_array_equal(restart, np.stack([observations[x] for x in swarm.agents]))


def test_batched_refuses_partial_swarm_resets_and_bad_actions() -> None:
    env = make_torchrl_env(num_envs=2, **SMALL)
    env.set_seed(0)
    env.reset()
    partial = TensorDict({("agents", "_reset"): torch.tensor(
        [[True, False, True], [False, False, False]]).unsqueeze(-1)}, batch_size=(2,))
    with pytest.raises(RuntimeError, match="as a whole"):
        env.reset(partial)
    td = env.reset()
    td.set(("agents", "action"), torch.zeros(2, 3, 2))
    td["agents", "action"][1, 2, 0] = float("nan")
    with pytest.raises(ValueError, match=r"env 1, robot_2"):
        env.step(td)


def test_batched_new_seed_applies_at_the_next_full_reset() -> None:
    env = make_torchrl_env(num_envs=2, **SMALL)
    env.set_seed(3)
    first = env.reset()["agents", "observation"].clone()
    env.set_seed(9)  # pending: a partial reset continues seed 3's sequence for env 1
    partial = TensorDict({"_reset": torch.tensor([[False], [True]])}, batch_size=(2,))
    again = env.reset(partial)["agents", "observation"]
    swarm = swarm_env.parallel_env(**SMALL)
    observations, _ = swarm.reset(seed=3 + 1 + 1 * 2)  # env 1's second episode of seed 3
    np.testing.assert_array_equal(again[1].numpy(),
                                  np.stack([observations[a] for a in swarm.agents]))
    np.testing.assert_array_equal(env.venv.observations[0], first[0].numpy())  # env 0 kept
    full = env.reset()["agents", "observation"]  # now seed 9: envs 0 and 1 run 9 and 10
    observations, _ = swarm.reset(seed=10)
    np.testing.assert_array_equal(full[1].numpy(),
                                  np.stack([observations[a] for a in swarm.agents]))
