"""Grounding and the Hybrid Funnel Graph (``build_graph``)."""


def build_graph(task, max_levels: int = 200, backend: str = "jax"):
    """See :func:`gtpmip.hfg.graph.build_graph` (imported lazily: JAX loads only when a graph is built)."""
    from .graph import build_graph as _build

    return _build(task, max_levels=max_levels, backend=backend)


__all__ = ["build_graph"]
