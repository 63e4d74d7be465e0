"""The numpy path: :mod:`gtpmip.hfg.kernels` run eagerly on numpy arrays.

Kept as the reference the JAX path is tested against (identical levels, to
the bit) and for comparison timings.  The only numpy-specific code is the
handful of scatter/reduce operations and the loop of :class:`NumpyOps`.
"""

from __future__ import annotations

import numpy as np

from . import kernels
from .pack import Packed


class NumpyOps:
    """Scatters with ``ufunc.at`` and fancy assignment, OR-reduction of words, a Python loop."""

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
    def scatter_set(target, idx, vals):
        out = target.copy()
        out[idx] = vals
        return out

    @staticmethod
    def scatter_add(target, idx, vals):
        out = target.copy()
        np.add.at(out, idx, vals)
        return out

    @staticmethod
    def or_reduce(x, axis):
        return np.bitwise_or.reduce(x, axis=axis)

    @staticmethod
    def loop(n, body, carry):
        """``n`` rounds of ``body``, stopped early at a fixed point: ``body`` (a propagation sweep) is
        a function of the carry alone, so once a round changes nothing the rest would not either and the
        result is the one JAX's ``fori_loop`` computes in all ``n`` (30 boxes: 0.6 s of 1.9 s of levels)."""
        for i in range(n):
            new = body(i, carry)
            if all(np.array_equal(a, b) for a, b in zip(new, carry)):
                return new
            carry = new
        return carry


class NumpyEngine:
    """Runs a packed task's levels with numpy; states are plain tuples of arrays."""

    name = "numpy"

    def __init__(self, packed: Packed):
        self.pk = packed.arrays
        self.ops = NumpyOps()

    def state(self, *arrays):
        return arrays

    def prepare(self, lo, hi) -> dict:
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            return kernels.prepare(np, self.ops, self.pk, lo, hi)

    def step(self, state) -> tuple[dict, tuple]:
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            out = kernels.step(np, self.ops, self.pk, kernels.LevelState(*state))
        return out, tuple(out[k] for k in kernels.STATE)
