"""The ``gtpmip`` logger hierarchy, and quiet stretches that change nothing process-wide.

Every module logs to ``logger(__name__)``: ``gtpmip.solve.policy.horizon``, ``gtpmip.hfg.graph``, ...,
so an application sets one level on ``logging.getLogger("gtpmip")``.  :func:`quiet` silences this
library's records below WARNING for the code it wraps, in its own thread (or task) only: a solve's
dozens of tiny stage models log nothing, while another thread's solve, and the application's own
loggers, log as configured.  (Setting logger levels instead changed them for every thread at once.)
"""

from __future__ import annotations

import contextlib
import contextvars
import logging

_quiet = contextvars.ContextVar("gtpmip_quiet", default=False)


class _QuietFilter(logging.Filter):
    """Drops a record below WARNING while the emitting thread is inside :func:`quiet`."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.WARNING or not _quiet.get()


_FILTER = _QuietFilter()


def logger(name: str) -> logging.Logger:
    """The logger of a module of this library (``name`` is its ``__name__``, under ``gtpmip``)."""
    log = logging.getLogger(name)
    if _FILTER not in log.filters:
        log.addFilter(_FILTER)
    return log


@contextlib.contextmanager
def quiet():
    """Records below WARNING from this library's loggers are dropped in this thread for the block."""
    token = _quiet.set(True)
    try:
        yield
    finally:
        _quiet.reset(token)
