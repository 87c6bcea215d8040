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

import hashlib
import os
import types
from collections.abc import Callable
from pathlib import Path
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
        kernel = numba.njit(cache=True, inline="always")(fn)
    else:
        kernel = numba.njit(cache=True, nogil=True)(fn)
    kernel._swarm_sources = frozenset({fn.__code__.co_filename})
    return kernel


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
    is a ValueError (numba's cache would give the second copy the first one's code).

    numba's cache checks only ``fn``'s own source file, while the machine code holds its
    callees' too: a cached kernel kept running the old code of a callee from another module
    after that module changed (measured: the shield's rule kept the old braking law of
    ``swarm_env.robots.holonomic``). So a kernel whose callees come, directly or through
    their own callees, from other files is cached under its name plus a digest of those
    files: any change to one of them compiles it anew."""
    if not AVAILABLE:
        return None
    _compiled_once(fn, (inline, refcounts, numpy_errors,
                        tuple(sorted(callees.items(), key=lambda kv: kv[0]))))
    namespace = {**fn.__globals__, **callees}
    copy = types.FunctionType(fn.__code__, namespace, fn.__name__, fn.__defaults__)
    own = fn.__code__.co_filename
    sources = frozenset({own}).union(*(_sources_of(c) for c in callees.values()))
    copy.__qualname__ = fn.__qualname__ + _digest(sorted(sources - {own}))
    if inline:
        kernel = numba.njit(cache=True, inline="always")(copy)
    else:
        options: dict[str, Any] = {"cache": True, "nogil": True}
        if not refcounts:
            options["_nrt"] = False
        if numpy_errors:
            options["error_model"] = "numpy"
        kernel = numba.njit(**options)(copy)
    kernel._swarm_sources = sources
    return kernel


def _sources_of(kernel: Any) -> frozenset[str]:
    """The source files a compiled callee's machine code comes from (its own, and its
    callees' when it was made by :func:`jit` or :func:`compile_with`)."""
    found = getattr(kernel, "_swarm_sources", None)
    if found is not None:
        return found
    py_func = getattr(kernel, "py_func", None)
    return frozenset({py_func.__code__.co_filename}) if py_func is not None else frozenset()


def _digest(files: list[str]) -> str:
    """``""`` for no files, else ``"_"`` and 16 hex digits of a digest of their names and
    contents (a suffix of the cached kernel's name)."""
    if not files:
        return ""
    digest = hashlib.sha1()
    for name in files:
        digest.update(name.encode() + b"\0" + Path(name).read_bytes() + b"\0")
    return "_" + digest.hexdigest()[:16]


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
