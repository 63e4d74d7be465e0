"""Which action may come right after which, from the atoms alone, without listing the atom sets.

The bound over orders (:mod:`gtpmip.solve.bounds.order_bound`) argues from what a plan's non-motion actions can
do in turn: which one may follow which, which atoms each may leave.  The exact answer walks every
reachable atom set (:func:`gtpmip.solve.model.skeleton.abstract_graph`), which past a few objects is too many:
the warehouse's boxes are each placed or not, so twelve boxes already have more than 4,096 sets.
This is the same question over-approximated in polynomial time by the classic pairwise (h^2)
mutexes of the actions' symbolic part (guards ignored, as in the exact walk): a pair of atoms is
*reachable* if the initial atoms hold both or some applicable action can leave both.  Every state
some sequence of the actions reaches has all its pairs reachable, so every answer below is a
superset of the exact one; a check that holds on it holds on the exact one (pick then place in the
warehouse: ``holding(b1)`` and ``holding(b2)`` are never reachable together, so only ``place(b1)``
follows ``pick(b1)``, as in the exact walk).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ground import GroundTask


@dataclass
class Follows:
    """Over the actions ``actions`` (indices): ``after[x]``, the actions that may come right after
    ``x``; ``maybe[x]``, the atoms that may hold right after ``x`` (bool over atoms); ``first``, the
    actions that may come first.  Unreachable actions have no entry."""

    after: dict[int, set[int]]
    maybe: dict[int, np.ndarray]
    first: set[int]

    def before(self) -> dict[int, set[int]]:
        """``before[h]``: the actions ``h`` may come right after."""
        out: dict[int, set[int]] = {}
        for x, hs in self.after.items():
            for h in hs:
                out.setdefault(h, set()).add(x)
        return out


def follows(task: GroundTask, actions: np.ndarray) -> Follows:
    """The relations of :class:`Follows` from :func:`reachable_pairs`."""
    pos, neg = task.pre_pos_mask, task.pre_neg_mask
    add, dele = task.add_mask, task.del_mask & ~task.add_mask
    pairs = reachable_pairs(task, actions)
    live = [int(a) for a in actions if _reachable(pairs, pos[a])]
    maybe = {x: add[x] | (~dele[x] & ~neg[x] & pairs[:, pos[x]].all(axis=1) & pairs.diagonal()) for x in live}
    sure = {x: add[x] | (pos[x] & ~dele[x]) for x in live}  # true right after x whatever x was applied to
    after: dict[int, set[int]] = {}
    for x in live:
        beside = pairs | _made(add[x], maybe[x])  # the pairs that may hold right after x
        after[x] = {h for h in live if maybe[x][pos[h]].all() and not (neg[h] & sure[x]).any()
                    and _reachable(beside, pos[h])}
    init = task.init_atoms.astype(bool)
    first = {h for h in live if init[pos[h]].all() and not init[neg[h]].any()}
    return Follows(after, maybe, first)


def reachable_pairs(task: GroundTask, actions: np.ndarray) -> np.ndarray:
    """The symmetric bool matrix of atom pairs that may hold together (the diagonal: single atoms).

    A fixed point from the initial atoms: an action whose precondition pairs are all reachable adds
    its added pairs, and each added atom with every atom it leaves alone that is reachable beside all
    of its preconditions (negative preconditions ignored, except that an atom they forbid is not left
    true: both only ever add pairs, a relaxation)."""
    pos, neg = task.pre_pos_mask, task.pre_neg_mask
    add, dele = task.add_mask, task.del_mask & ~task.add_mask
    init = task.init_atoms.astype(bool)
    pairs = np.outer(init, init)
    changed = True
    while changed:
        changed = False
        for a in (int(a) for a in actions):
            if not _reachable(pairs, pos[a]):
                continue
            kept = ~dele[a] & ~neg[a] & ~add[a] & pairs[:, pos[a]].all(axis=1) & pairs.diagonal()
            new = _made(add[a], kept | add[a]) & ~pairs
            if new.any():
                pairs |= new
                changed = True
    return pairs


def _made(added: np.ndarray, beside: np.ndarray) -> np.ndarray:
    """The pairs an action leaves: each added atom with each atom of ``beside`` (both ways)."""
    m = np.outer(added, beside)
    return m | m.T


def _reachable(pairs: np.ndarray, atoms: np.ndarray) -> bool:
    """Whether every pair of ``atoms`` (a bool mask) may hold together."""
    return bool(pairs[np.ix_(atoms, atoms)].all())
