"""The observation layout: named blocks of one flat per-robot vector, built once.

Each part of the env that contributes to a robot's observation — its sensors, its robot model
and the swarm memory — declares its blocks as :class:`Field` (a name and a size). The env
builds one :class:`ObservationLayout` from them, in order, when it is made; the observation
fill (NumPy or compiled), every policy and every adapter read offsets from it and nowhere else.
A layout is a read-only mapping ``name → slice``, so ``obs[:, layout["position"]]`` reads a
block; a *group* names a run of consecutive fields (``"sectors"`` spans the three sector
blocks).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from swarm_env import _jit

__all__ = ["Field", "ObservationLayout"]


@dataclass(frozen=True)
class Field:
    """One named block of the observation vector.

    Attributes:
        name: the layout key (unique within a layout).
        size: the number of floats.
        doc: what the block holds, for tables and error messages.
    """

    name: str
    size: int
    doc: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"Field.name must be a non-empty string, got {self.name!r}")
        if isinstance(self.size, bool) or not isinstance(self.size, int) or self.size < 1:
            raise ValueError(f"Field {self.name!r}: size must be an integer >= 1, "
                             f"got {self.size!r}")


class ObservationLayout(Mapping[str, slice]):
    """Name → slice of the flat observation vector, for the given fields in order.

    Args:
        fields: the blocks, in the order they appear in the vector.
        groups: extra names for runs of consecutive fields, ``{"sectors": ("sector_distance",
            "sector_direction", "sector_present")}``; the run must be contiguous, in order.
    """

    def __init__(self, fields: Sequence[Field],
                 groups: Mapping[str, Sequence[str]] | None = None) -> None:
        self.fields: tuple[Field, ...] = tuple(fields)
        slices: dict[str, slice] = {}
        start = 0
        for f in self.fields:
            if not isinstance(f, Field):
                raise ValueError(f"layout fields must be Field objects, got {f!r}")
            if f.name in slices:
                raise ValueError(f"observation field {f.name!r} is declared twice")
            slices[f.name] = slice(start, start + f.size)
            start += f.size
        self.dim = start
        self.starts = np.array([slices[f.name].start for f in self.fields], dtype=np.int64)
        self.groups: dict[str, tuple[str, ...]] = {}
        for name, members in (groups or {}).items():
            members = tuple(members)
            if name in slices:
                raise ValueError(f"layout group {name!r} has the name of a field")
            unknown = [m for m in members if m not in slices]
            if unknown or not members:
                raise ValueError(f"layout group {name!r} names unknown fields {unknown}")
            spans = [slices[m] for m in members]
            if any(a.stop != b.start for a, b in zip(spans, spans[1:], strict=False)):
                raise ValueError(f"layout group {name!r}: fields {members} are not consecutive")
            self.groups[name] = members
        for name, members in self.groups.items():
            slices[name] = slice(slices[members[0]].start, slices[members[-1]].stop)
        self._slices = slices

    # --- Mapping ---------------------------------------------------------------------------
    def __getitem__(self, name: str) -> slice:
        try:
            return self._slices[name]
        except KeyError:
            raise KeyError(f"the observation has no field {name!r}; fields: "
                           f"{', '.join(self._slices)}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._slices)

    def __len__(self) -> int:
        return len(self._slices)

    def __repr__(self) -> str:
        inner = ", ".join(f"{f.name}={f.size}" for f in self.fields)
        return f"ObservationLayout({inner}; dim={self.dim})"

    def size(self, name: str) -> int:
        """The number of floats of a field or group."""
        s = self[name]
        return s.stop - s.start

    # --- the fill ----------------------------------------------------------------------------
    def fill(self, out: np.ndarray, blocks: Sequence[np.ndarray]) -> np.ndarray:
        """Write the (N, size) float64 ``blocks`` (one per field, in field order) into the
        (N, dim) float32 ``out``; compiled when numba is installed (the same values)."""
        if _fill_kernel is not None:
            _fill_kernel(out, tuple(blocks), self.starts)
            return out
        return self._fill_numpy(out, blocks)

    def _fill_numpy(self, out: np.ndarray, blocks: Sequence[np.ndarray]) -> np.ndarray:
        for start, field, block in zip(self.starts.tolist(), self.fields, blocks, strict=True):
            out[:, start:start + field.size] = block
        return out


def _fill(out, blocks, starts):  # noqa: ANN001, ANN202
    """:meth:`ObservationLayout.fill`: block b's columns to ``out[:, starts[b]:]``, each
    float64 value rounded to float32 as NumPy's assignment rounds it."""
    for b in range(len(blocks)):
        block = blocks[b]
        c = starts[b]
        for i in range(out.shape[0]):
            for j in range(block.shape[1]):
                out[i, c + j] = block[i, j]


_fill_kernel = _jit.jit(_fill)
