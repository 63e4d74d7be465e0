"""The graphs a solve builds beside the unit one: the backend by size, and the graph of runs of up to K steps."""

from __future__ import annotations

from gtpmip.hfg.graph import build_graph
from gtpmip.hfg.ground import GroundTask
from gtpmip.solve.options import Options

from .compress import Compression, compressed_task

JAX_ABOVE = 200_000  # funnels x state entries beyond which JAX's 1-3 s compile pays for itself


def backend_for(task: GroundTask, backend: str) -> str:
    """``auto``: numpy for small tasks, JAX for large ones (measured by benchmarks/graph.py: warm JAX is
    about 2x numpy on the paper's tasks, 5x on levels at 1000 boxes, but each shape bucket compiles once)."""
    if backend != "auto":
        return backend
    return "jax" if len(task.actions) * max(1, task.n_state) > JAX_ABOVE else "numpy"


def compressed_graph(task: GroundTask, comp: Compression, K: int, opts: Options):
    """The graph of the compressed task whose runs take up to K unit steps (a solve keeps one per K:
    :meth:`gtpmip.solve.policy.context.SolveContext.compressed_graph`)."""
    return build_graph(compressed_task(task, comp, K), max_levels=opts.max_levels,
                       backend=backend_for(task, opts.backend))
