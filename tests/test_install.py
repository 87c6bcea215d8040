"""`make test` runs every test: the optional packages the lock installs all import.

Tests that need an optional package skip without it (``pytest.importorskip``, ``needs_numba``),
so a broken install would otherwise pass with skips. ``make test`` sets
``SWARM_ENV_REQUIRE_EXTRAS=1`` (it installs every extra of the Makefile's ``EXTRAS``), and then
each of them must import; a bare ``pytest`` on a smaller install skips this check alone.
"""

from __future__ import annotations

import importlib
import os
import re
from pathlib import Path

import pytest

# every module a test skips without, as it is imported (the extra that installs it)
OPTIONAL = {
    "benchmarl": "integrations",
    "matplotlib": "eval",
    "mpe2": "bench",
    "numba": "fast",
    "pygame": "render",
    "ray": "scale",
    "ray.rllib": "scale",
    "scipy.stats": "rl",
    "stable_baselines3": "rl",
    "supersuit": "rl",
    "tensorboard": "rl",
    "torch": "rl",
    "torchrl": "integrations",
    "vmas": "bench",
}
TESTS = Path(__file__).parent


def test_the_list_covers_every_optional_import_of_the_tests() -> None:
    """A new ``importorskip`` must be added to :data:`OPTIONAL`, or this check would miss it."""
    skipped = set()
    for path in TESTS.glob("*.py"):
        skipped |= set(re.findall(r"importorskip\(\s*\"([\w.]+)\"", path.read_text()))
    assert skipped, "no importorskip found: the pattern no longer matches the tests"
    assert skipped <= set(OPTIONAL), f"not in OPTIONAL: {sorted(skipped - set(OPTIONAL))}"


@pytest.mark.skipif(os.environ.get("SWARM_ENV_REQUIRE_EXTRAS") != "1",
                    reason="only under `make test`, which installs every extra")
@pytest.mark.parametrize("module", sorted(OPTIONAL))
def test_every_optional_package_imports(module: str) -> None:
    try:
        importlib.import_module(module)
    except ImportError as err:
        pytest.fail(f"{module} (extra {OPTIONAL[module]!r}) does not import under make test, "
                    f"so the tests that need it would only skip: {err}")
    if module == "numba":
        from swarm_env import _jit

        assert _jit.AVAILABLE or os.environ.get("SWARM_ENV_NO_NUMBA"), \
            "numba imports but swarm_env._jit did not take it"
