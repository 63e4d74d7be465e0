"""Feasible first: a plan built one goal atom at a time, each stage a tiny compressed MICP.

Why: the whole MICP of a many-object task can spend minutes in presolve and
search before it holds any plan.  Achieving the goal's atoms in the order
the goal lists them, each from where the previous stage ended and touching
only that atom's objects, gives stages of a handful of runs and actions that
SCIP solves in tens of milliseconds.  Their concatenation is a valid plan of
the whole task (the validator checks it), an upper bound on the horizon, and
the MIP start of the whole model, so every solve holds a valid plan early.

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
import logging
import time

import numpy as np

from hfg.ground import GroundTask
from hfg.landmarks import action_landmarks

from .compress import Compression

log = logging.getLogger("gtpmip")

STAGE_TRIES = 3  # run counts tried per stage: S, S + 2, S + 4


def greedy_plan(task: GroundTask, comp: Compression, solve_stage, deadline: float | None):
    """Unit-step ``(states, steps)`` of a plan for ``task``, or None when a stage fails.

    ``solve_stage(sub_task, sub_comp, slots, deadline)`` solves one stage and returns its unit-step
    ``(states, steps)`` or None (the solver's own machinery, passed in to keep this module small).
    """
    goals = [int(f) for f in task.goal_pos if not task.init_atoms[f]]
    x, atoms = task.init_state.copy(), task.init_atoms.copy()
    states, steps = [x.copy()], []
    settled: set[str] = set()
    for stage in range(len(goals) + 1):
        last = stage == len(goals)
        objects = set() if last else set(task.atoms[goals[stage]].args)
        settled |= objects
        target = task.goal_pos if last else np.array(goals[:stage + 1], dtype=np.int64)
        result = None
        for only_own in (True, False):
            kept = [a.index for a in task.actions if not only_own or set(a.args) <= objects]
            sub, sub_comp = _stage_task(task, comp, x, atoms, target, settled, last, kept)
            S = 2 * len(action_landmarks(sub)) + 1
            for extra in range(0, 2 * STAGE_TRIES, 2):
                if deadline is not None and time.perf_counter() > deadline:
                    return None
                result = solve_stage(sub, sub_comp, S + extra, deadline)
                if result is not None:
                    break
            if result is not None:
                break
        if result is None:
            log.info("feasible first: stage %d (%s) has no plan", stage, "the whole goal" if last else
                     task.atoms[goals[stage]])
            return None
        sub_states, sub_steps = result
        offset = len(states) - 1
        for t, a, u in sub_steps:
            act = sub.actions[a]
            steps.append((offset + t, kept[act.index], u))
            atoms[act.delete] = False
            atoms[act.add] = True
        states.extend(sub_states[1:len(sub_steps) + 1])
        x = states[-1].copy()
    return np.array(states), steps


def _stage_task(task: GroundTask, comp: Compression, x: np.ndarray, atoms: np.ndarray, target: np.ndarray,
                settled: set, last: bool, kept: list[int]):
    """The task of one stage: from ``(x, atoms)`` to ``target``, with only the ``kept`` actions."""
    owners = [set(s.args) for s in task.state_syms]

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
