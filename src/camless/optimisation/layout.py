"""Named blocks of a flat vector: the NLP's variables and parameters addressed by name.

A Layout lists blocks (name, rows, columns) in order; each block takes rows * columns
consecutive entries of the vector, column-major (CasADi's reshape order). The same layout
gives the symbolic views that the transcription builds its expressions from and packs or reads
the numeric vectors (bounds, parameters, starting points), so that both always agree.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np


class Layout:
    """Blocks ``(name, shape)`` of a flat vector, in order; ``shape`` an int (a column) or
    (rows, columns)."""

    def __init__(self, blocks: Sequence[tuple[str, int | tuple[int, int]]]):
        self._shape: dict[str, tuple[int, int]] = {}
        self._slice: dict[str, slice] = {}
        k = 0
        for name, shape in blocks:
            if name in self._shape:
                raise ValueError(f"block {name!r} twice in one layout")
            rows, cols = (shape, 1) if isinstance(shape, int) else shape
            self._shape[name] = (rows, cols)
            self._slice[name] = slice(k, k + rows * cols)
            k += rows * cols
        self.size = k

    def __contains__(self, name: str) -> bool:
        return name in self._shape

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._shape)

    def slice(self, name: str) -> slice:
        """Where block ``name`` lies in the flat vector."""
        return self._slice[name]

    def shape(self, name: str) -> tuple[int, int]:
        return self._shape[name]

    def sym(self, name: str, kind=ca.MX):
        """A symbolic vector of this layout (``kind``: ca.MX or ca.SX)."""
        return kind.sym(name, self.size)

    def views(self, vec) -> dict:
        """Every block of the symbolic vector ``vec`` in its shape (scalars as 1 x 1)."""
        out = {}
        for name, (rows, cols) in self._shape.items():
            piece = vec[self._slice[name]]
            out[name] = piece if cols == 1 else ca.reshape(piece, rows, cols)
        return out

    def get(self, vec: np.ndarray, name: str) -> np.ndarray:
        """Block ``name`` of the numeric vector ``vec`` in its shape (a copy)."""
        rows, cols = self._shape[name]
        piece = np.asarray(vec, dtype=float)[self._slice[name]]
        return piece.copy() if cols == 1 else piece.reshape((rows, cols), order="F")

    def pack(self, **blocks) -> np.ndarray:
        """The numeric vector from every block by name (each broadcast to its shape)."""
        missing = set(self._shape) - set(blocks)
        extra = set(blocks) - set(self._shape)
        if missing or extra:
            raise ValueError(f"blocks missing {sorted(missing)}, unknown {sorted(extra)}")
        out = np.empty(self.size)
        for name, value in blocks.items():
            rows, cols = self._shape[name]
            arr = np.asarray(value, dtype=float)
            arr = (
                np.broadcast_to(arr.ravel(), (rows,))
                if cols == 1
                else np.broadcast_to(arr, (rows, cols))
            )
            out[self._slice[name]] = arr.ravel(order="F")
        return out
