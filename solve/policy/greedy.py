"""Feasible first: a plan built one goal atom at a time, each stage a tiny compressed MICP.

Why: the whole MICP of a many-object task can spend minutes in presolve and
search before it holds any plan.  Achieving the goal's atoms in the order
the goal lists them, each from where the previous stage ended and touching
only that atom's objects, gives stages of a handful of runs and actions that
SCIP solves in tenths of a second (30 boxes of task 2: 31 stages in about
6 s).  Their concatenation is a valid plan of the whole task (the validator
checks it), an upper bound on the horizon, and the MIP start of the whole
model, so every solve holds a valid plan early.

Stage i keeps the goal atoms already achieved, adds goal atom i, and
imposes the goal constraints and separations on *settled* objects only (those
of goal atoms achieved so far, i included); the robot's own goal values and
``final`` constraints come in the last stage, which achieves the whole goal.
A stage first tries the actions whose arguments are all the stage's objects
(in the warehouse: ``move``, and ``pick``/``move_holding``/``place`` of that
box), then, if that is infeasible, every action.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gtpmip.hfg.ground import GroundTask
from gtpmip.hfg.landmarks import action_landmarks
from gtpmip.logs import logger
from gtpmip.solve.model.compress import Compression

log = logger(__name__)

STAGE_TRIES = 3  # run counts tried per stage: S, S + 2, S + 4
# goal atoms priced per round of the cheapest-next plan after its first: those whose stages cost least
# when last priced (30 boxes of task 2: 166 stages, not 466; 738.99 in 34 s, not 743.88 in 100 s)
CHEAPEST_TRIED = 5
# the stages whose mean time projects those left: they grow with the objects settled (30 boxes of
# task 2: 0.13 s at first, 0.25 s for the last ten), so the mean of them all fell short
RECENT = 10
# past its deadline, of the time it had, that a plan still held by a caller with a start may go on:
# the projection at one a round can fall short, and the share is lost if the plan is given up
GRACE = 0.2


def greedy_plan(task: GroundTask, comp: Compression, solve_stage, deadline: float | None, cheapest: bool = False,
                finish: bool = True):
    """Unit-step ``(states, steps)`` of a plan for ``task``, or None when a stage fails.

    ``solve_stage(sub_task, sub_comp, slots, deadline)`` solves one stage and returns its unit-step
    ``(states, steps, cost)`` or None (the solver's own machinery, passed in to keep this module
    small).  Goal atoms are taken in the listed order, or with ``cheapest`` the one whose stage costs
    least next (a free order: the first round prices every goal atom; each later one prices the
    ``CHEAPEST_TRIED`` whose stages cost least when last priced, and more only while none of those has
    a plan, so the stages grow linearly in the goal's size, not quadratically).

    With a ``deadline`` each later round prices fewer, down to one (the cheapest at its last price),
    where the stages left, at the mean time of the last ``RECENT``, would otherwise end past it: 30
    boxes of task 2 need 166 stages in 34-43 s with five a round, 60 in 15 s with one (745.40 against
    738.99), and a 60 s solve gave its share of 24-30 s to a plan it then dropped.  Where even one a
    round would end past ``deadline``, or once it has passed, the plan goes on one a round (each
    stage's SCIP limit is then its minimum, one second).  With ``finish`` False it is given up (None)
    instead once that would end more than ``GRACE`` of its time past ``deadline``: a caller that holds
    a plan already should not wait long for these stages (30 boxes: the cheapest-next plan once ran
    95 s past its 37 s share, and the free solve ended 83 s past its time limit).
    """
    goals = [int(f) for f in task.goal_pos if not task.init_atoms[f]]
    stages = _Stages(task, comp, solve_stage)
    x, atoms = task.init_state.copy(), task.init_atoms.copy()
    states, steps = [x.copy()], []
    settled: set[str] = set()
    achieved: list[int] = []
    priced = {g: 0.0 for g in goals}  # each goal atom's stage cost when last priced
    t_begin, durations = time.perf_counter(), []
    late = None if deadline is None else deadline + GRACE * (deadline - t_begin)
    per_round = CHEAPEST_TRIED
    while True:
        to_go = len(goals) - len(achieved)
        last = not to_go
        candidates = [None] if last else [g for g in goals if g not in achieved][:None if cheapest else 1]
        if cheapest and (per_round > 1 or not finish):
            mean = float(np.mean(durations[-RECENT:])) if durations else 0.0
            fits = tried_within(mean, to_go, deadline)
            if not fits and not finish and not tried_within(mean, to_go, late):
                log.info("feasible first: the cheapest-next plan given up after %d goal atoms: its %d stages "
                         "left would end past its deadline", len(achieved), stages_left(to_go, 1))
                return None
            if max(fits, 1) < per_round:
                per_round = max(fits, 1)
                log.info("feasible first: %d goal atoms priced a round from %d to go, to end by its deadline",
                         per_round, to_go)
        if not last:
            candidates.sort(key=priced.__getitem__)  # stable: the listed order among equals
        best = None
        for tried, g in enumerate(candidates):
            if achieved and tried >= per_round and best is not None:
                break
            now = time.perf_counter()
            if cheapest and deadline is not None and now > deadline:
                if not finish and now > late:
                    log.info("feasible first: the cheapest-next plan given up past its deadline and grace, after %d "
                             "goal atoms", len(achieved))
                    return None
                per_round = 1  # out of time for comparing: the cheapest at its last price, one a round
                if best is not None:
                    break
            found = _stage(stages, StageFrom(x, atoms, achieved, settled), g, deadline)
            durations.append(time.perf_counter() - now)
            if g is not None:
                priced[g] = np.inf if found is None else found[0][2]
            if found is not None and (best is None or found[0][2] < best[0][2]):
                best = found
        if best is None:
            log.info("feasible first: no plan for the stage after %d goal atoms", len(achieved))
            return None
        (sub_states, sub_steps, _), sub, kept, g = best
        offset = len(states) - 1
        for t, a, u in sub_steps:
            act = sub.actions[a]
            steps.append((offset + t, kept[act.index], u))
            atoms[act.delete] = False
            atoms[act.add] = True
        states.extend(sub_states[1:len(sub_steps) + 1])
        x = states[-1].copy()
        if last:
            return np.array(states), steps
        achieved.append(g)
        settled |= set(task.atoms[g].args)


def stages_left(m: int, per_round: int = CHEAPEST_TRIED) -> int:
    """Stages the cheapest-next plan has left with ``m`` goal atoms to go, past its first round, pricing
    ``per_round`` a round: at most that many, then ..., one, and the last stage."""
    return sum(min(j, per_round) for j in range(1, m + 1)) + 1


def tried_within(mean: float, m: int, deadline: float | None) -> int:
    """The most goal atoms a round, at most ``CHEAPEST_TRIED``, whose stages left with ``m`` to go,
    ``mean`` seconds each (0: nothing to project from), end by ``deadline`` (0: not even one)."""
    if deadline is None or not mean:
        return CHEAPEST_TRIED
    now = time.perf_counter()
    return next((c for c in range(CHEAPEST_TRIED, 0, -1) if now + stages_left(m, c) * mean <= deadline), 0)


@dataclass
class _Stages:
    """What every stage of one goal-by-goal plan shares: the task, its compression, the solver of a
    stage, and the objects each state entry belongs to (:func:`_owners`)."""

    task: GroundTask
    comp: Compression
    solve_stage: Callable
    owners: list[set] = field(init=False)

    def __post_init__(self) -> None:
        self.owners = _owners(self.task)


@dataclass(frozen=True)
class StageFrom:
    """Where a stage starts: the state and atoms, the goal atoms achieved so far, the objects settled."""

    x: np.ndarray
    atoms: np.ndarray
    achieved: list[int]
    settled: set


def _stage(stages: _Stages, at: StageFrom, g: int | None, deadline: float | None):
    """One stage towards goal atom ``g`` (None: the whole goal): (result, stage task, kept actions, g)."""
    task = stages.task
    last = g is None
    objects = set() if last else set(task.atoms[g].args)
    target = task.goal_pos if last else np.array(at.achieved + [g], dtype=np.int64)
    for only_own in (True, False):
        kept = [a.index for a in task.actions if not only_own or set(a.args) <= objects]
        sub, sub_comp = _stage_task(stages, at, target, at.settled | objects, kept, last)
        S = 2 * len(action_landmarks(sub)) + 1
        for extra in range(0, 2 * STAGE_TRIES, 2):
            result = stages.solve_stage(sub, sub_comp, S + extra, deadline)
            if result is not None:
                return result, sub, kept, g
    return None


def _stage_task(stages: _Stages, at: StageFrom, target: np.ndarray, settled: set, kept: list[int], last: bool):
    """The task of one stage: from ``at`` to ``target`` (``last``: the whole goal), with only the ``kept``
    actions, and the goal constraints and separations of the ``settled`` objects."""
    task, comp, owners = stages.task, stages.comp, stages.owners
    x, atoms = at.x, at.atoms

    def settled_cols(cols) -> bool:
        return all(owners[c] and owners[c] <= settled for c in cols)

    goal_constraints = [c for c in task.goal_constraints if last or settled_cols(c.lowered.cols)]
    separations = []
    for cols, d in task.separations:
        rows = [r for r in cols if last or settled_cols(r)]
        if len(rows) > 1:
            separations.append((np.array(rows), d))
    actions = [dataclasses.replace(task.actions[a], index=i) for i, a in enumerate(kept)]
    sub = dataclasses.replace(
        task, init_state=x.copy(), init_atoms=atoms.copy(), goal_pos=np.asarray(target, dtype=np.int64),
        goal_neg=task.goal_neg if last else np.zeros(0, dtype=np.int64), goal_constraints=goal_constraints,
        final=task.final if last else [], separations=separations, actions=actions,
        pre_pos_mask=task.pre_pos_mask[kept], pre_neg_mask=task.pre_neg_mask[kept],
        add_mask=task.add_mask[kept], del_mask=task.del_mask[kept])
    return sub, dataclasses.replace(comp, compressible=comp.compressible[kept])


def _owners(task: GroundTask) -> list[set]:
    """The objects each state entry belongs to: those in the arguments of every action that changes it.

    A box's pose is changed only by ``pick(b)``, ``move_holding(b)`` and ``place(b)``: it belongs to b,
    whether the front end names it ``pose(b)`` or ``xb``; the robot, moved by every carry, belongs to
    none.  Entries no action changes belong to none.
    """
    owners: list[set | None] = [None] * task.n_state
    for a in task.actions:
        for col, _ in a.effects:
            owners[col] = set(a.args) if owners[col] is None else owners[col] & set(a.args)
    return [o or set() for o in owners]
