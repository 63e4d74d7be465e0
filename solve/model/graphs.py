"""The graphs a solve builds beside the unit one: the backend by size, and the compressed graphs, one per run length."""

from __future__ import annotations

from gtpmip.hfg.graph import build_graph
from gtpmip.hfg.ground import GroundTask
from gtpmip.logs import logger
from gtpmip.solve.options import Options

from .compress import Compression, compressed_task

log = logger(__name__)


JAX_ABOVE = 200_000  # funnels x state entries beyond which JAX's 1-3 s compile pays for itself


def backend_for(task: GroundTask, backend: str) -> str:
    """``auto``: numpy for small tasks, JAX for large ones (measured by benchmarks/graph.py: warm JAX is
    about 2x numpy on the paper's tasks, 5x on levels at 1000 boxes, but each shape bucket compiles once)."""
    if backend != "auto":
        return backend
    return "jax" if len(task.actions) * max(1, task.n_state) > JAX_ABOVE else "numpy"


def compressed_graph(task, comp: Compression, K: int, opts: Options, timing: dict):
    """The graph of runs of up to K unit steps, built once per K in a solve (the policy asks for the
    goal-by-goal plan's length, then for the horizon, often the same)."""
    built = task.__dict__.setdefault("_compressed_graphs", {})
    if K not in built:
        built[K] = build_graph(compressed_task(task, comp, K), max_levels=opts.max_levels,
                               backend=backend_for(task, opts.backend))
        timing["graph"] = timing.get("graph", 0.0) + built[K].seconds
        log.info("compressed graph (runs of up to %d steps): first goal level %s", K, built[K].first_goal_level)
    return built[K]
