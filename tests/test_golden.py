"""Whole episodes are bit-for-bit the ones recorded in tests/data/golden.json."""

from __future__ import annotations

import json

import pytest

from tests.golden import GOLDEN, RUNS, fingerprint


@pytest.mark.parametrize(("dynamics", "policy", "seed"), RUNS)
def test_episode_matches_golden_fingerprint(dynamics, policy, seed):
    expected = json.loads(GOLDEN.read_text())[f"{dynamics}/{policy}/{seed}"]
    assert fingerprint(dynamics, policy, seed) == expected


def test_numpy_only_paths_give_the_same_episodes():
    """With numba disabled (SWARM_ENV_NO_NUMBA=1) the NumPy sensing and DVC give the same
    fingerprints as the compiled kernels."""
    import os
    import subprocess
    import sys

    code = ("import json; from tests.golden import fingerprint; print(json.dumps("
            "[fingerprint('ideal', 'dvc', 0), fingerprint('physics', 'random', 1)]))")
    env = {**os.environ, "SWARM_ENV_NO_NUMBA": "1"}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=300, cwd=GOLDEN.parents[2])
    assert done.returncode == 0, done.stderr
    expected = json.loads(GOLDEN.read_text())
    assert json.loads(done.stdout.strip().splitlines()[-1]) == [
        expected["ideal/dvc/0"], expected["physics/random/1"]]


def test_pymunk_public_api_fallback_gives_the_same_episodes(monkeypatch):
    """Without Chipmunk's handles (another pymunk layout) the world steps through Space.step
    and writes through pymunk.batch.set_space_bodies: the same episodes."""
    import swarm_env.world as world

    monkeypatch.setattr(world, "_CP_STEP", None)
    expected = json.loads(GOLDEN.read_text())
    assert fingerprint("physics", "random", 1) == expected["physics/random/1"]
    assert fingerprint("physics", "dvc", 0) == expected["physics/dvc/0"]
