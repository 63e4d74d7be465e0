"""Action landmarks: ground actions that every plan must take, found by backchaining from the goal.

A goal atom false in the initial state must be made true by some step, and
the first such step's action adds the atom without requiring it.  When only
one action can do that (its unique *first achiever*), every plan takes it,
and the same holds for that action's preconditions that are false
initially.  The encoder turns each landmark into the valid inequality "this
action occurs at some step", and the run count of compressed models starts
from the number of landmarks.
"""

from __future__ import annotations

import numpy as np

from .ground import GroundTask


def action_landmarks(task: GroundTask) -> list[int]:
    """Indices of actions every plan takes (a sound, incomplete set)."""
    add = task.add_mask
    pre = task.pre_pos_mask
    init = task.init_atoms
    found: list[int] = []
    seen_atoms: set[int] = set()
    todo = [int(f) for f in task.goal_pos if not init[f]]
    while todo:
        f = todo.pop()
        if f in seen_atoms:
            continue
        seen_atoms.add(f)
        achievers = np.flatnonzero(add[:, f] & ~pre[:, f])
        if len(achievers) != 1:
            continue
        a = int(achievers[0])
        if a not in found:
            found.append(a)
            todo.extend(int(g) for g in np.flatnonzero(pre[a]) if not init[g])
    return sorted(found)


def untouched_before(task: GroundTask, a: int) -> set[int]:
    """State entries that hold their initial value until ``a`` is first taken.

    Every other action that sets one needs an atom, false at first, that only ``a`` makes true
    (others add it only where they require it): a box's pose before its first pick, since carrying
    and placing it need ``holding``, which only the pick adds anew.  And ``a`` has not been taken yet.
    """
    add, pre = task.add_mask, task.pre_pos_mask
    gated = {int(f) for f in task.actions[a].add if not task.init_atoms[f]
             and not any(add[b, f] and not pre[b, f] for b in range(len(task.actions)) if b != a)}
    return {col for col in range(task.n_state)
            if all(b.index == a or gated & set(int(f) for f in b.pre_pos)
                   for b in task.actions if any(c == col for c, _ in b.effects))}
