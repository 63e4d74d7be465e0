"""SoPlex's tolerance complaints dropped from stderr while SCIP solves (only when the caller asks:
``filter_stderr``, which the command line sets)."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import tempfile
import threading

# SoPlex's complaints when SCIP tightens an LP tolerance past what it can do without GMP (the optimality
# one reached stderr six times in one `benchmarks/scaling.py --runs 3 --limit 300`)
SOPLEX_NOISE = (b"Cannot set feasibility tolerance", b"Cannot set optimality tolerance")


_filter_lock = threading.Lock()
_filter_users: list = [0, None]  # calls inside the filter now, and the function that ends it


@contextlib.contextmanager
def soplex_filtered(active: bool = True):
    """Drop SoPlex's tolerance complaints from stderr while SCIP solves; everything else passes.

    SoPlex, built without GMP, prints "Cannot set feasibility tolerance to small value 1e-11 ..."
    each time SCIP tightens the LP tolerance to resolve numerical trouble: 169 lines in the
    README's main command.  File descriptor 2 is pointed at an unlinked temporary file for the
    call, and a thread copies every other line (our own log of incumbents included) to the real
    stderr, in order, and the rest once SCIP returns.  Not a pipe: a solve that held the GIL kept
    the copier from draining it, and once 64 KiB of complaints filled it (thirty boxes, paper mode)
    SoPlex's next write blocked the solve for good.  The descriptor is the process's, so calls
    that overlap (nested, or models solved in two threads) share one filter: the first sets it up,
    the last one out takes it down.  ``verbose=True`` keeps everything.
    """
    if not active:
        yield
        return
    with _filter_lock:
        _filter_users[0] += 1
        if _filter_users[0] == 1:
            _filter_users[1] = _start_filter()
    try:
        yield
    finally:
        with _filter_lock:
            _filter_users[0] -= 1
            if _filter_users[0] == 0:
                _filter_users[1]()


def _start_filter():
    """Point fd 2 at the filter's file and start its copier; returns the function that undoes both."""
    sys.stderr.flush()
    saved = os.dup(2)
    fd, path = tempfile.mkstemp(prefix="gtpmip_stderr_")
    reader = open(path, "rb")
    os.unlink(path)
    os.dup2(fd, 2)
    os.close(fd)
    done = threading.Event()

    def forward() -> None:
        partial = b""
        while True:
            finished = done.is_set()  # read after the flag: nothing written before it is missed
            partial += reader.read()
            *lines, partial = partial.split(b"\n")
            for line in lines:
                if not line.startswith(SOPLEX_NOISE):
                    os.write(saved, line + b"\n")
            if finished:
                if partial and not partial.startswith(SOPLEX_NOISE):
                    os.write(saved, partial)
                return
            done.wait(0.05)

    copier = threading.Thread(target=forward, daemon=True)
    copier.start()

    def stop() -> None:
        sys.stderr.flush()
        ctypes.CDLL(None).fflush(None)
        os.dup2(saved, 2)
        done.set()
        copier.join()
        reader.close()
        os.close(saved)
    return stop
