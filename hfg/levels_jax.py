"""The JAX path: one ``jax.jit``-compiled call per level.

Float64 is switched on (``jax_enable_x64``) when this module is imported so
that JAX performs exactly the numpy path's IEEE operations; the two give
identical levels.  The compiled function is module-level, so every task
whose padded shapes (:mod:`gtpmip.hfg.pack` buckets) match reuses one compilation;
``COMPILES`` counts traces, which is what the tests use to check that a
growing graph does not recompile per level.  A level's state stays on the
device between steps; only what a :class:`gtpmip.hfg.graph.Level` keeps comes back.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from . import kernels
from .levels_numpy import NumpyEngine
from .pack import Packed

jax.config.update("jax_enable_x64", True)

COMPILES = {"step": 0}


class JaxOps:
    """Scatters with ``.at[]``, OR-reduction with ``lax.reduce``, ``fori_loop`` (compiled once, not unrolled)."""

    @staticmethod
    def scatter_min(target, idx, vals):
        return target.at[idx].min(vals)

    @staticmethod
    def scatter_max(target, idx, vals):
        return target.at[idx].max(vals)

    @staticmethod
    def scatter_set(target, idx, vals):
        return target.at[idx].set(vals)

    @staticmethod
    def scatter_add(target, idx, vals):
        return target.at[idx].add(vals)

    @staticmethod
    def or_reduce(x, axis):
        return jax.lax.reduce(x, np.uint32(0), jax.lax.bitwise_or, (axis,))

    @staticmethod
    def loop(n, body, carry):
        return jax.lax.fori_loop(0, n, body, carry)


def _step(pk, *state):
    COMPILES["step"] += 1  # runs at trace time only
    return kernels.step(jnp, JaxOps, pk, kernels.LevelState(*state))


_step_jit = jax.jit(_step)

_HOST_KEYS = ("app", "flo", "fhi", "goal_ok", "goal_mutex", "glo", "ghi") + kernels.STATE


class JaxEngine:
    """Runs a packed task's levels with the compiled kernel; states are tuples of device arrays."""

    name = "jax"

    def __init__(self, packed: Packed):
        self.pk = jax.device_put(packed.arrays)
        self._numpy = NumpyEngine(packed)

    def state(self, *arrays):
        return tuple(jnp.asarray(x) for x in arrays)

    def prepare(self, lo, hi) -> dict:
        """Level 0 and the widening probe: rare, so the numpy path runs it (same kernel, same result)
        and the compile time of a second jitted function is saved."""
        return self._numpy.prepare(np.asarray(lo), np.asarray(hi))

    def step(self, state) -> tuple[dict, tuple]:
        out = _step_jit(self.pk, *state)
        host = {k: np.asarray(out[k]) for k in _HOST_KEYS}
        return host, tuple(out[k] for k in kernels.STATE)
