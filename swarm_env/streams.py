"""Independent random streams of an episode, all derived from its one seed.

The env, every policy and every noise source draw from their own generator, so that turning a
noise source on, or changing a policy, never shifts the draws of another (a policy seeded with
the env's seed used to replay the env's start-sampling stream). Every stream is a PCG64 on a
:class:`numpy.random.SeedSequence` of the episode seed; ``SeedSequence(seed).spawn`` gives the
children (a child's ``spawn_key`` is its index path):

=========================  ===============================================  ====================
stream                     seed sequence                                    draws
=========================  ===============================================  ====================
env                        ``SeedSequence(seed)`` (gymnasium's               start positions
                           ``seeding.np_random(seed)``)
policy k                   child ``(0, k)``: ``SeedSequence(seed)``          a policy's r1, r2,
                           ``.spawn(1)[0].spawn(k + 1)[k]``                  r3 (eq. 3) …
named source ``name``      child ``(1, crc32(name))``                        a sensor's noise, a
                                                                            scenario's events
kind ``k`` of a source     child ``(1, crc32(name), crc32(k))``             one kind of noise of
                           (:func:`kind_generator` of the source's          a sensor (range
                           generator)                                       noise, dropout …)
=========================  ===============================================  ====================

A source's key comes from its name, not from its place in a list, so adding a sensor never
moves another's stream. ``seed=None`` draws fresh entropy once; every stream then derives from
that root as above.
"""

from __future__ import annotations

import zlib

import numpy as np

__all__ = ["POLICY", "SOURCE", "generator", "kind_generator", "policy_generator", "root",
           "source_generator"]

POLICY = 0  # first-level child of the policies
SOURCE = 1  # first-level child of the named sources (noise, scenario events)


def root(seed: int | None) -> np.random.SeedSequence:
    """The episode's root seed sequence (fresh entropy for ``None``)."""
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer)
                             or seed < 0):
        raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
    return np.random.SeedSequence(None if seed is None else int(seed))


def generator(sequence: np.random.SeedSequence) -> np.random.Generator:
    """A PCG64 generator on ``sequence`` (what gymnasium's ``np_random`` builds)."""
    return np.random.Generator(np.random.PCG64(sequence))


def _child(parent: np.random.SeedSequence, *key: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(parent.entropy, spawn_key=tuple(parent.spawn_key) + key)


def policy_generator(seed: int | np.random.SeedSequence | None,
                     index: int = 0) -> np.random.Generator:
    """The generator of policy ``index`` for the episode ``seed`` (child (0, index))."""
    parent = seed if isinstance(seed, np.random.SeedSequence) else root(seed)
    return generator(_child(parent, POLICY, int(index)))


def source_generator(seed: int | np.random.SeedSequence | None,
                     name: str) -> np.random.Generator:
    """The generator of the named source (a sensor's noise, …) for the episode ``seed``."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a random source needs a non-empty name, got {name!r}")
    parent = seed if isinstance(seed, np.random.SeedSequence) else root(seed)
    return generator(_child(parent, SOURCE, zlib.crc32(name.encode())))


def kind_generator(source: np.random.Generator, kind: str) -> np.random.Generator:
    """The generator of one kind of draw (``"range_noise"``, ``"dropout"`` …) of a source.

    A sensor with several noise kinds gets one generator from the env (its source stream,
    :func:`source_generator`); this derives a child of that stream's seed sequence keyed by
    ``kind``'s name, so turning one kind on never shifts another kind's draws. ``source`` must
    be a generator built on a :class:`numpy.random.SeedSequence` (every stream here is).
    """
    if not isinstance(kind, str) or not kind:
        raise ValueError(f"a draw kind needs a non-empty name, got {kind!r}")
    sequence = getattr(source.bit_generator, "seed_seq", None)
    if not isinstance(sequence, np.random.SeedSequence):
        raise ValueError("kind_generator needs a generator built on a SeedSequence "
                         "(swarm_env.streams.generator)")
    return generator(_child(sequence, zlib.crc32(kind.encode())))
