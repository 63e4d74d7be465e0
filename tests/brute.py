"""Brute-force references for the tests: exhaustive search over action sequences (test tooling).

``brute_force`` is the ground truth the MICP is compared with on small
problems: every symbolically valid sequence is enumerated and its
continuous part solved exactly by :func:`gtpmip.solve.plan.polish.polish`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from gtpmip.hfg.ground import GroundTask
from gtpmip.solve.plan.polish import polish


def idle_is_free(task: GroundTask) -> bool:
    """True when an idle step costs nothing: the stage cost reads only ``delta`` and vanishes at 0."""
    s = task.stage_cost
    if s is None:
        return True
    return bool(np.all(s.cols >= task.n_state)) and abs(s.value(np.zeros(2 * task.n_state))) <= 1e-12


def _applicable(task: GroundTask, atoms: np.ndarray) -> np.ndarray:
    ok = ~(task.pre_pos_mask & ~atoms).any(axis=1) & ~(task.pre_neg_mask & atoms).any(axis=1)
    return np.flatnonzero(ok)


def _apply(task: GroundTask, atoms: np.ndarray, a: int) -> np.ndarray:
    return (atoms & ~task.del_mask[a]) | task.add_mask[a]


def _goal(task: GroundTask, atoms: np.ndarray) -> bool:
    return bool(atoms[task.goal_pos].all() and not atoms[task.goal_neg].any())


def symbolic_sequences(task: GroundTask, max_len: int):
    """Every action sequence of length <= ``max_len`` whose symbolic preconditions hold in order and
    that ends in the symbolic goal, shortest first (pruned by preconditions as it is built)."""
    frontier = [((), task.init_atoms)]
    for _ in range(max_len + 1):
        grown = []
        for seq, atoms in frontier:
            if _goal(task, atoms):
                yield list(seq)
            grown.extend((seq + (int(a),), _apply(task, atoms, a)) for a in _applicable(task, atoms))
        frontier = grown


class Optimum(NamedTuple):
    """What :func:`brute_force` found: the optimum, a plan that attains it, and the fewest actions of
    any feasible plan (the smallest feasible horizon: idle steps go last), or None for each."""

    objective: float | None
    seq: list[tuple[int, int]]
    shortest: int | None


def brute_force(task: GroundTask, horizon: int) -> Optimum:
    """The optimum over all plans with horizon ``horizon``, with ``seq`` as ``[(t, action index)]``.

    Idle steps are placed only at the end.  That loses nothing: an idle step keeps the state
    (so every constraint that held before it holds after it, and the symbolic state is unchanged)
    and, when the stage cost reads only ``delta`` and is 0 at ``delta = 0``, costs 0; so moving
    all idle steps of a plan to its end gives a plan that is valid exactly when the original is,
    with the same objective.  For a stage cost that also reads the state that argument fails,
    and this function refuses such a task.  Each complete sequence of ``k`` actions is polished
    with horizon ``k`` (the trailing idle steps change nothing) and all disjunction choices,
    cut off at the best objective so far.  Sequences come shortest first and nothing is cut off
    before the first feasible one, so its length is the smallest feasible horizon.
    """
    if not idle_is_free(task):
        raise ValueError("brute_force assumes idle steps cost nothing (a stage cost of delta only)")
    best: float | None = None
    best_seq: list[tuple[int, int]] = []
    shortest: int | None = None
    for actions in symbolic_sequences(task, horizon):
        seq = list(enumerate(actions))
        res = polish(task, len(seq), seq, cutoff=best)
        if res.status == "optimal":
            best, best_seq = res.objective, seq
            shortest = len(seq) if shortest is None else shortest
    return Optimum(best, best_seq, shortest)


def shortest_symbolic(task: GroundTask, max_len: int) -> int | None:
    """The length of a shortest plan of a purely symbolic task (breadth-first search), or None
    when there is none of length <= ``max_len``."""
    seen = {task.init_atoms.tobytes()}
    frontier = [task.init_atoms]
    for depth in range(max_len + 1):
        if any(_goal(task, atoms) for atoms in frontier):
            return depth
        grown = []
        for atoms in frontier:
            for a in _applicable(task, atoms):
                nxt = _apply(task, atoms, a)
                if nxt.tobytes() not in seen:
                    seen.add(nxt.tobytes())
                    grown.append(nxt)
        frontier = grown
    return None
