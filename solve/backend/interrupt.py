"""The user's Ctrl-C during a solve: the solve's stop flag is set, and every SCIP model solving is
interrupted, the moment it comes.

A solve then starts no other model, and the best plan found by then comes back
(:func:`gtpmip.solve.solve`).  SCIP's own handler (``misc/catchctrlc``) tells of a Ctrl-C only once its
model has returned with 'userinterrupt', and in that window a model in the other thread (the
proof's cutoff models run beside the main thread's) could see no stop and start; a Ctrl-C between
two models (the order search builds hundreds in Python) was a KeyboardInterrupt that lost the
plans found.  A Python signal handler alone would not do either: Python runs it at the main
thread's next bytecode, and a model in SCIP's bound tightening (OBBT: thousands of probing LPs,
15 s at the root of task 3's 20-action cutoff model) calls back no Python for that long.  So for
the whole solve the signal also wakes a watcher thread (``signal.set_wakeup_fd``), which sets the
flag and interrupts the models at once (``SCIPinterruptSolve``, which SCIP's concurrent solver also
calls from another thread); SCIP then stops at its next check, between two LPs (0.5-4 s after the
press there: one of OBBT's LPs took 4 s).  A second Ctrl-C outside SCIP raises KeyboardInterrupt,
for a user who will not wait.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading

from gtpmip.logs import logger

from .scip import SCIP_EVENTTYPE, SCIP_STAGE, Eventhdlr, Model

log = logger(__name__)

_lock = threading.Lock()
_solving: dict[int, tuple[Model, threading.Event]] = {}  # id -> the models in optimize() now, with their stop
_in_scip = threading.Event()  # the main thread's model is solving: a KeyboardInterrupt cannot be raised there
# the stages in which SCIP takes an interrupt, less those after the solve (it refuses one while it
# sets a solve up, SCIP_STAGE_INITSOLVE: there the model's _Stop takes it at its first event)
_INTERRUPTIBLE = {getattr(SCIP_STAGE, name) for name in (
    "PROBLEM", "TRANSFORMING", "TRANSFORMED", "INITPRESOLVE", "PRESOLVING", "EXITPRESOLVE", "PRESOLVED", "SOLVING")}


class _Stop(Eventhdlr):
    """Interrupts its model at the first presolve round, LP or node after ``stop`` is set: a stop set
    by anyone else, or one that came while the model was not yet interruptible."""

    EVENTS = SCIP_EVENTTYPE.PRESOLVEROUND | SCIP_EVENTTYPE.NODEFOCUSED | SCIP_EVENTTYPE.LPSOLVED

    def __init__(self, stop: threading.Event):
        self.stop = stop

    def eventinit(self):
        self.model.catchEvent(self.EVENTS, self)

    def eventexit(self):
        self.model.dropEvent(self.EVENTS, self)

    def eventexec(self, event):
        if self.stop.is_set():
            self.model.interruptSolve()


def optimize(m: Model, stop: threading.Event) -> bool:
    """``m.optimizeNogil()`` (another thread's model solves meanwhile), ended as at a time limit
    once ``stop`` is set (by a Ctrl-C under :func:`stop_on_ctrl_c`, or by anyone else).

    False, with the model not solved, where ``stop`` was set before it could start: a Ctrl-C after
    its caller last looked (while a start's twin solved, say) would otherwise start it, for SCIP to
    stop at its first event.  :func:`_interrupt` sets ``stop`` before it takes the lock, so a model
    registered after it sees the stop here, and one registered before is interrupted by it."""
    m.setParam("misc/catchctrlc", False)
    m.includeEventhdlr(_Stop(stop), "gtpmip_stop", "ends the solve once the user has pressed Ctrl-C")
    main = threading.current_thread() is threading.main_thread()
    with _lock:
        if stop.is_set():
            return False
        _solving[id(m)] = (m, stop)
    if main:
        _in_scip.set()
    try:
        m.optimizeNogil()
    finally:
        if main:
            _in_scip.clear()
        with _lock:
            del _solving[id(m)]
    return True


def _interrupt(stop: threading.Event) -> None:
    """Sets ``stop`` and interrupts each model solving under it."""
    stop.set()
    with _lock:
        for m, its in _solving.values():
            if its is stop and m.getStage() in _INTERRUPTIBLE:  # read as the model's thread moves on
                m.interruptSolve()


@contextlib.contextmanager
def stop_on_ctrl_c(stop: threading.Event, active: bool = True):
    """For the duration of the block, a Ctrl-C sets ``stop`` and interrupts the models solving under
    it; a second one outside SCIP raises KeyboardInterrupt.  Only the main thread may set a signal
    handler: in another, or where not ``active`` (a library call that did not ask for
    ``handle_sigint``), the block runs as is."""
    if not active or threading.current_thread() is not threading.main_thread():
        yield
        return
    presses = 0

    def first() -> None:  # whichever of the two below sees the press first
        if not stop.is_set():
            log.warning("Ctrl-C: the solve stops now with the best plan so far (again to abort)")
        _interrupt(stop)

    def pressed(signum, frame) -> None:  # Python's handler, at the main thread's next bytecode
        nonlocal presses
        presses += 1
        first()
        if presses > 1 and not _in_scip.is_set():
            raise KeyboardInterrupt

    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)

    def watch() -> None:  # woken by the signal itself, whatever the main thread is doing
        while data := os.read(wake_r, 64):
            if signal.SIGINT in data:
                first()

    watcher = threading.Thread(target=watch, name="gtpmip-ctrl-c", daemon=True)
    watcher.start()
    previous_fd = signal.set_wakeup_fd(wake_w, warn_on_full_buffer=False)
    previous = signal.signal(signal.SIGINT, pressed)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        signal.set_wakeup_fd(previous_fd)
        os.close(wake_w)  # the watcher reads the end of the pipe and returns
        watcher.join()
        os.close(wake_r)
