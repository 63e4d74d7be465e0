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
