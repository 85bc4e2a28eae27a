"""Packed parameter vectors: one table gives the offset and size of every field.

The compiled kernels take a parameter set as one flat float array; a
:class:`Layout` is the single place that says where each field sits, so the
packing (``packed()`` of a parameter set) and the kernels that read it
(``p[DL]``, ``c[LAM]``) cannot disagree.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray


class Layout:
    """Fields in order, each with its size; ``layout["DL"]`` is its offset."""

    def __init__(self, fields: Sequence[tuple[str, int]]) -> None:
        self.sizes = dict(fields)
        self.offsets: dict[str, int] = {}
        n = 0
        for name, size in fields:
            self.offsets[name] = n
            n += size
        self.size = n

    def __getitem__(self, name: str) -> int:
        return self.offsets[name]

    def slice(self, name: str) -> slice:
        return slice(self.offsets[name], self.offsets[name] + self.sizes[name])

    def pack(self, **values: Any) -> NDArray[np.float64]:
        """The flat array of ``values`` (every field, each of its size)."""
        missing = [n for n in self.sizes if n not in values]
        extra = [n for n in values if n not in self.sizes]
        if missing or extra:
            raise ValueError(f"packing: missing fields {missing}, unknown fields {extra}")
        parts = []
        for name, size in self.sizes.items():
            v = np.asarray(values[name], dtype=float).ravel()
            if v.size != size:
                raise ValueError(f"packing {name}: {v.size} values, the layout has {size}")
            parts.append(v)
        return np.concatenate(parts)

    def __repr__(self) -> str:
        return "Layout(" + ", ".join(f"{n}@{o}" for n, o in self.offsets.items()) + ")"
