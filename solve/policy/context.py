"""One solve's shared state: the :class:`SolveContext` every stage of the policy reads, and its :class:`Budget`.

The policy's functions take a context instead of the long argument list they once repeated (the
task, its IR, the options, the deadline, the timing, the ledger of runs, the compression and the
objective), and every share of the time left that the policy hands out is named in :class:`Budget`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from gtpmip.dsl.ir import ProblemIR
from gtpmip.hfg.ground import GroundTask
from gtpmip.logs import logger
from gtpmip.solve.model.compress import Compression
from gtpmip.solve.model.graphs import compressed_graph
from gtpmip.solve.options import Options

log = logger(__name__)


@dataclass(frozen=True)
class Budget:
    """The solve's deadline (a ``time.perf_counter()`` reading, None: no limit) and the shares of it.

    Each share is a fraction of the time left when a stage starts; the stage's own deadline is
    :meth:`share`.  Why each is what it is, measured on the warehouse tasks:
    """

    deadline: float | None

    # the fewest unit steps (the count model) before the objective is optimised
    COUNT = 0.3
    # the goal-by-goal plan: the cheapest-next plan of 30 boxes of task 2 takes 34-43 s; from it (738.99) a
    # 300 s solve reaches 600.34, from paper mode's plan alone 803.35
    GREEDY = 0.5
    # the plan with the goal's order fixed, the count model's start where the goal-by-goal plan has none
    FIXED_ORDER = 0.5
    # at most, for the order bound (six boxes: about 2 s)
    ORDER_BOUND = 0.1
    # each longer skeleton's model with the incumbent as cutoff (the proof by lengths)
    LENGTH = 0.5
    # the shortest schema skeleton's model
    SCHEMA = 0.5
    # re-optimising the start's own sequence
    SEQUENCE = 0.25
    # the search over orders from each start (it ends sooner at a local optimum)
    ORDER = 0.3
    # and where its moves are windowed (WINDOW_FROM objects or more): the models after it gave 19 and 30
    # boxes of task 2 no plan and no bound (the full model, 123k rows at 19 boxes, ran its 190 s with neither)
    WINDOWED_ORDER = 0.8
    # each twin solve: a start's completion, or its re-timing
    TWIN = 0.2

    def share(self, fraction: float, last: bool = False) -> float | None:
        """A stage's deadline: ``fraction`` of the time left before the solve's deadline, or all of it
        for the ``last`` stage (the last model a proof needs)."""
        return self.deadline if last else self.part(self.deadline, fraction)

    @staticmethod
    def part(deadline: float | None, fraction: float) -> float | None:
        """``fraction`` of the time left before ``deadline`` (None: no limit, and none for the part)."""
        if deadline is None:
            return None
        now = time.perf_counter()
        return now + fraction * (deadline - now)

    def left(self) -> float:
        """Seconds left (infinite without a limit)."""
        return math.inf if self.deadline is None else self.deadline - time.perf_counter()

    def passed(self) -> bool:
        """Whether the deadline has come."""
        return self.deadline is not None and time.perf_counter() >= self.deadline


@dataclass
class SolveContext:
    """What every stage of one solve reads: the problem, the options, the clock, and what was spent.

    ``ledger`` holds every model run whose encoding and SCIP seconds the plan's ``timing_s`` counts
    (``encode``, ``solve``); a goal-by-goal stage's are counted in its own entry instead.  The
    compressed graphs are built once per run length and kept here, by the solve that owns them.
    """

    ir: ProblemIR
    task: GroundTask
    opts: Options
    t_start: float
    budget: Budget
    timing: dict[str, float] = field(default_factory=dict)
    ledger: list = field(default_factory=list)  # of gtpmip.solve.policy.models.Run
    comp: Compression | None = None
    objective: str = "problem"  # "problem" (the task's objective) or "count" (the number of actions)
    _graphs: dict[int, object] = field(default_factory=dict, repr=False)

    @property
    def deadline(self) -> float | None:
        """The solve's deadline (``time.perf_counter()``), None without a time limit."""
        return self.budget.deadline

    @property
    def stop(self):
        """The solve's stop event: set by the user's Ctrl-C, or a caller's own."""
        return self.opts.stop

    @property
    def names(self) -> dict[str, str]:
        """The domain and problem names every plan of this solve carries."""
        return dict(domain=self.ir.domain.name, problem=self.ir.name)

    def spend(self, run):
        """Record a model run in the ledger (its seconds count in the plan's timing) and return it."""
        self.ledger.append(run)
        return run

    def timing_s(self) -> dict[str, float]:
        """The plan's ``timing_s``: each stage's seconds, the ledger's encoding and SCIP seconds, the total."""
        out = dict(self.timing)
        if self.ledger:
            out["encode"] = out.get("encode", 0.0) + sum(r.encode_seconds for r in self.ledger)
            out["solve"] = out.get("solve", 0.0) + sum(r.seconds for r in self.ledger)
        out = {k: round(v, 4) for k, v in out.items()}
        out["total"] = round(time.perf_counter() - self.t_start, 4)
        return out

    def compressed_graph(self, K: int):
        """The graph of runs of up to K unit steps, built once per K in a solve (the policy asks for the
        goal-by-goal plan's length, then for the horizon, often the same)."""
        if K not in self._graphs:
            graph = compressed_graph(self.task, self.comp, K, self.opts)
            self._graphs[K] = graph
            self.timing["graph"] = self.timing.get("graph", 0.0) + graph.seconds
            log.info("compressed graph (runs of up to %d steps): first goal level %s", K, graph.first_goal_level)
        return self._graphs[K]


def solve_context(ir: ProblemIR, task: GroundTask, opts: Options, *, comp: Compression | None = None,
                  objective: str = "problem", t_start: float | None = None) -> SolveContext:
    """A context for one solve of ``task`` (grounded from ``ir``), its deadline counted from ``t_start``
    (default now) by ``opts.time_limit``."""
    t0 = time.perf_counter() if t_start is None else t_start
    return SolveContext(ir, task, opts, t0, Budget(t0 + opts.time_limit if opts.time_limit else None),
                        comp=comp, objective=objective)
