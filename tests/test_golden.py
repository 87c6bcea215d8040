"""Whole episodes are bit-for-bit the ones recorded in tests/data/golden.json."""

from __future__ import annotations

import json

import pytest

from tests.golden import GOLDEN, RUNS, fingerprint


@pytest.mark.parametrize(("dynamics", "policy", "seed"), RUNS)
def test_episode_matches_golden_fingerprint(dynamics, policy, seed):
    expected = json.loads(GOLDEN.read_text())[f"{dynamics}/{policy}/{seed}"]
    assert fingerprint(dynamics, policy, seed) == expected
