"""The paper's findings (SPEC section 6) on the full reproduction run (marked slow).

The seven Table 1 cases, 100 repeats of 750 steps in both dynamics modes — what
`make reproduce` runs, about 2.5 minutes on two cores. The runs are seeded, so the verdicts
are fixed for a given code base, and the summaries must equal the committed ones under
``results/``: a change that alters any episode shows here, and then the reproduction (and the
README's tables) must be regenerated with ``make reproduce``.

A moderate run (20 repeats) is not enough for finding 6a: original RPSO ρ = 2's median final
fitness moves by more than the 25 % we call "close" between the modes at 20 repeats
(7.5 → 9.8 m), not at 100 (8.3 → 9.5 m).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from baselines.cases import TABLE1_CASES
from baselines.claims import check_claims, physics_claims
from baselines.evaluate import EvalConfig, evaluate

pytestmark = pytest.mark.slow
RESULTS = Path(__file__).parents[1] / "results"


@pytest.fixture(scope="module")
def summaries():
    return {
        mode: evaluate(EvalConfig(cases=TABLE1_CASES, repeats=100, workers=2,
                                  env={"dynamics": mode}), progress=False)
        for mode in ("ideal", "physics")
    }


@pytest.mark.parametrize("mode", ["ideal", "physics"])
@pytest.mark.parametrize("number", ["1", "2", "3", "4a", "4b", "5"])
def test_finding_holds(summaries, mode, number):
    claims = {c.number: c for c in check_claims(summaries[mode])}
    assert claims[number].holds, claims[number].measured


def test_physics_mode_close_to_ideal_and_dvc_best(summaries):
    claim = physics_claims(summaries["ideal"], summaries["physics"])[0]
    assert claim.number == "6a" and claim.holds, claim.measured
    # 6b (the paper's Gazebo DVC mean of ~47 m) is reported, not asserted: our reconstructed
    # course is not the paper's (it gives no dimensions), so absolute fitness differs.


@pytest.mark.parametrize("mode", ["ideal", "physics"])
def test_results_equal_the_committed_reproduction(summaries, mode):
    stored = json.loads((RESULTS / mode / "summary.json").read_text())
    fresh = json.loads(json.dumps(summaries[mode]))
    assert fresh["seeds"] == stored["seeds"]
    assert fresh["cases"] == stored["cases"]
