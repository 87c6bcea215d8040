"""The compiler seam (``swarm_env._jit``): kernels without reference counts and the compiled
entry that skips numba's per-call dispatch compute what the plain functions compute."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import swarm_env
from swarm_env import _jit
from swarm_env.wrappers import SafetyShield

needs_numba = pytest.mark.skipif(not _jit.AVAILABLE, reason="numba not installed")


def _weighted_sum(a, w):  # noqa: ANN001, ANN202
    total = 0.0
    for i in range(a.shape[0]):
        total += a[i] * w[i]
    return total


def _weighted_total(a, w):  # noqa: ANN001, ANN202 - _weighted_sum, compiled the other way
    total = 0.0
    for i in range(a.shape[0]):
        total += a[i] * w[i]
    return total


def _allocates(n):  # noqa: ANN001, ANN202
    return np.zeros(n).sum()


@needs_numba
def test_a_kernel_without_refcounts_computes_what_the_plain_function_does() -> None:
    kernel = _jit.compile_with(_weighted_sum, refcounts=False)
    a, w = np.linspace(0.0, 1.0, 7), np.linspace(2.0, -1.0, 7)
    assert kernel(a, w) == _weighted_sum(a, w)


def _offset(x):  # noqa: ANN001, ANN202
    return x


def _shifted(x):  # noqa: ANN001, ANN202
    return _offset(x) + 1.0


@needs_numba
def test_a_function_is_compiled_with_one_set_of_callees_only() -> None:
    """numba's cache is keyed by a function's file and name, not by the callees compile_with
    puts in its globals: a second copy with another callee would run the first one's code
    (measured: both copies returned the first's value), so it is refused."""
    one = _jit.numba.njit(lambda x: 1.0)
    first = _jit.compile_with(_shifted, _offset=one)
    assert first(0.0) == 2.0
    assert _jit.compile_with(_shifted, _offset=one)(0.0) == 2.0  # the same callees: allowed
    with pytest.raises(ValueError, match="_shifted is already compiled with other callees"):
        _jit.compile_with(_shifted, _offset=_jit.numba.njit(lambda x: 2.0))
    with pytest.raises(ValueError, match="_shifted is already compiled with other callees"):
        _jit.compile_with(_shifted, refcounts=False, _offset=one)


@needs_numba
def test_a_kernel_that_allocates_is_refused_without_refcounts() -> None:
    kernel = _jit.compile_with(_allocates, refcounts=False)
    with pytest.raises(_jit.numba.core.errors.TypingError):
        kernel(3)


@needs_numba
def test_the_entry_takes_its_types_and_refuses_others() -> None:
    kernel = _jit.compile_with(_weighted_total)
    a, w = np.arange(5.0), np.ones(5)
    entry = _jit.entry(kernel, a, w)
    assert entry is not kernel and entry(a, w) == kernel(a, w) == 10.0
    with pytest.raises(TypeError):
        entry(a.astype(np.float32), w)
    assert _jit.entry(_weighted_sum, a, w) is _weighted_sum  # a plain function: itself


def test_the_shield_recovers_when_the_envs_arrays_change_type() -> None:
    """The shield calls its kernel through the entry the first step resolved; an array of
    another type (its output rows made Fortran-ordered here) makes it resolve again, not
    fail, and the reports stay those of a shield that never changed."""
    shield = SafetyShield(swarm_env.parallel_env(dynamics="physics"))
    other = SafetyShield(swarm_env.parallel_env(dynamics="physics"))
    rng = np.random.default_rng(3)
    for env in (shield, other):
        env.reset(seed=4)
    for t in range(20):
        actions = {a: rng.uniform(-3.0, 3.0, 2) for a in shield.agents}
        if t == 10:  # another layout; the live set is unchanged, so the buffer is kept
            shield._out = np.asfortranarray(shield._out)
        one, two = shield.step(actions), other.step(actions)
        assert {a: i["safety_shield"] for a, i in one[4].items()} == \
            {a: i["safety_shield"] for a, i in two[4].items()}
        if not shield.agents:
            break
    assert not shield._out.flags.c_contiguous  # the step ran on the other layout


DEPENDENCY = "def offset(x):\n    return x + {}\n"
USER = """
import dependency
from swarm_env import _jit

offset_kernel = _jit.jit(dependency.offset)


def doubled(x):
    return offset(x) * 2.0


doubled_kernel = _jit.compile_with(doubled, offset=offset_kernel)
print(doubled_kernel(1.0))
"""


@needs_numba
def test_a_cached_kernel_is_compiled_anew_when_a_callees_module_changes(tmp_path: Path) -> None:
    """numba's cache checks only a kernel's own file: without the digest of its callees'
    files in its cached name, the second run below printed the first run's 4.0 (the old
    callee, from the cache; measured on the shield's rule and the braking law)."""
    (tmp_path / "user.py").write_text(USER)
    root = Path(__file__).resolve().parents[1]

    def run() -> str:
        done = subprocess.run([sys.executable, "-c", "import user"], cwd=tmp_path,
                              env={"PYTHONPATH": f"{tmp_path}:{root}", "PATH": "/usr/bin:/bin"},
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr[-2000:]
        return done.stdout.strip()

    (tmp_path / "dependency.py").write_text(DEPENDENCY.format(1.0))
    assert run() == "4.0"
    assert run() == "4.0"  # from the cache
    (tmp_path / "dependency.py").write_text(DEPENDENCY.format(2.0))
    assert run() == "6.0"
