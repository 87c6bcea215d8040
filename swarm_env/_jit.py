"""The optional numba compiler every kernel of the project goes through.

A kernel is written once as plain Python next to the code it accelerates (its *owner*: the
sector sensor, the holonomic robot model, the contact pass, the swarm memory, the observation
layout, a baseline policy, the safety rule, a learned policy's actor) and compiled here when
numba is installed (the ``fast`` extra). Each compiled kernel computes exactly what its
owner's plain path computes — the same operations in the same order — so episodes are bit for
bit the same with and without numba (``tests/test_golden.py`` runs whole episodes both ways;
each kernel has its own equality test). They exist because a step works on arrays of a few
dozen elements, where NumPy is bound by per-call overhead. Set ``SWARM_ENV_NO_NUMBA=1`` to run
the plain paths only.
"""

from __future__ import annotations

import os
import types
from collections.abc import Callable
from typing import Any

try:
    if os.environ.get("SWARM_ENV_NO_NUMBA"):
        raise ImportError("disabled by SWARM_ENV_NO_NUMBA")
    import numba
except ImportError:  # pragma: no cover - exercised when numba is absent
    numba = None

AVAILABLE = numba is not None

__all__ = ["AVAILABLE", "compile_with", "entry", "jit", "numba"]


# fn.__code__ -> the callees and options compile_with compiled it with: numba's on-disk cache is
# keyed by a function's file and qualified name, not by the callees put in its globals, so a
# second copy with other callees or options would silently run the first one's machine code
_COMPILED: dict[types.CodeType, tuple[Any, ...]] = {}


def jit(fn: Callable[..., Any], *, inline: bool = False) -> Callable[..., Any] | None:
    """``fn`` compiled (cached, without the GIL), or None without numba; one way only, as
    :func:`compile_with` (this is its form without callees or options)."""
    if not AVAILABLE:
        return None
    _compiled_once(fn, (inline, True, False, ()))
    if inline:
        return numba.njit(cache=True, inline="always")(fn)
    return numba.njit(cache=True, nogil=True)(fn)


def compile_with(fn: Callable[..., Any], *, inline: bool = False, refcounts: bool = True,
                 numpy_errors: bool = False,
                 **callees: Callable[..., Any]) -> Callable[..., Any] | None:
    """``fn`` compiled with ``callees`` (compiled functions) in place of the plain globals of
    those names, so the plain functions stay plain (and testable against the compiled one);
    ``inline``: inlined into its callers (numba's own inlining, which a call to a separately
    compiled function otherwise pays for); ``refcounts=False``: compiled without numba's
    reference-counting runtime, for a function that allocates no array (numba rejects one
    that does, at compilation): numba otherwise wraps every array an inlined callee takes in
    an atomic increment and decrement, ~20 % of the safety rule's time (an inlined function
    is compiled with its caller's setting, so the option applies to the others only);
    ``numpy_errors``: NumPy's error model, a float division by zero gives inf or nan instead
    of raising ZeroDivisionError (numba's check and raise inside a loop keep it from being
    vectorized; for a function whose divisors cannot be zero, where the two models compute the
    same); None without numba.

    A function is compiled one way only: a second call for it with other callees or options
    is a ValueError (numba's cache would give the second copy the first one's code)."""
    if not AVAILABLE:
        return None
    _compiled_once(fn, (inline, refcounts, numpy_errors,
                        tuple(sorted(callees.items(), key=lambda kv: kv[0]))))
    namespace = {**fn.__globals__, **callees}
    copy = types.FunctionType(fn.__code__, namespace, fn.__name__, fn.__defaults__)
    copy.__qualname__ = fn.__qualname__
    if inline:
        return numba.njit(cache=True, inline="always")(copy)
    options: dict[str, Any] = {"cache": True, "nogil": True}
    if not refcounts:
        options["_nrt"] = False
    if numpy_errors:
        options["error_model"] = "numpy"
    return numba.njit(**options)(copy)


def _compiled_once(fn: Callable[..., Any], how: tuple[Any, ...]) -> None:
    """Record how ``fn`` is compiled; ValueError if it already was, another way."""
    if _COMPILED.setdefault(fn.__code__, how) != how:
        raise ValueError(f"{fn.__qualname__} is already compiled with other callees or "
                         "options: numba's cache, keyed by the function's file and name, would "
                         "give this copy the other one's machine code")


def entry(kernel: Callable[..., Any], *args: Any) -> Callable[..., Any]:
    """The compiled ``kernel``'s machine-code entry for the types of ``args`` (compiled or
    loaded from the cache now): calling it skips numba's per-call dispatch on the argument
    types (~1 µs inside an env step for seven arrays). The entry checks only each array's
    dtype and number of dimensions (others raise TypeError, so a caller keeps the dispatcher
    to fall back on), not its memory layout, so it is compiled for arrays of any layout
    (strided access): a non-contiguous array is read right, where an entry for C-contiguous
    ones would read its memory as if it were. Without numba, or for a plain function,
    ``kernel`` itself."""
    if not AVAILABLE or not isinstance(kernel, numba.core.registry.CPUDispatcher):
        return kernel
    types_ = tuple(_any_layout(numba.typeof(a)) for a in args)
    return kernel.compile(types_)


def _any_layout(t: Any) -> Any:
    """An array type with layout "A" (any strides); other types unchanged."""
    return t.copy(layout="A") if isinstance(t, numba.types.Array) else t
