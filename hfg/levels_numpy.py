"""The numpy path: :mod:`hfg.kernels` run eagerly on numpy arrays.

Kept as the reference the JAX path is tested against (identical levels, to
the bit) and for comparison timings.  The only numpy-specific code is the
scatter/segment operations and the loop of :class:`NumpyOps`.
"""

from __future__ import annotations

import numpy as np

from . import kernels
from .pack import Packed


class NumpyOps:
    """Scatter-min/max with ``ufunc.at``; rows OR-ed per atom with ``reduceat`` on the sorted pairs; a Python loop."""

    def __init__(self, packed: Packed):
        self.uniq, self.start = packed.pair_uniq, packed.pair_start

    @staticmethod
    def scatter_min(target, idx, vals):
        out = target.copy()
        np.minimum.at(out, idx, vals)
        return out

    @staticmethod
    def scatter_max(target, idx, vals):
        out = target.copy()
        np.maximum.at(out, idx, vals)
        return out

    @staticmethod
    def scatter_add(target, idx, vals):
        out = target.copy()
        np.add.at(out, idx, vals)
        return out

    @staticmethod
    def loop(n, body, carry):
        for i in range(n):
            carry = body(i, carry)
        return carry

    def rows_or(self, rows, idx, m):
        out = np.zeros((m, rows.shape[1]), dtype=bool)
        out[self.uniq] = np.logical_or.reduceat(rows, self.start, axis=0)
        return out


class NumpyEngine:
    """Runs a packed task's levels with numpy; states are plain tuples of arrays."""

    name = "numpy"

    def __init__(self, packed: Packed):
        self.pk = packed.arrays
        self.ops = NumpyOps(packed)

    def state(self, *arrays):
        return arrays

    def prepare(self, lo, hi) -> dict:
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            return kernels.prepare(np, self.ops, self.pk, lo, hi)

    def step(self, state) -> tuple[dict, tuple]:
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            out = kernels.step(np, self.ops, self.pk, *state)
        return out, tuple(out[k] for k in kernels.STATE)
