"""What may follow what, from pairwise mutexes (hfg/mutex.py): never less than the exact walk over
every reachable atom set finds, the same on the warehouse, and still cheap where that walk is not."""

from __future__ import annotations

import numpy as np
import pytest

from gtpmip.examples.warehouse.tasks import paper_task
from gtpmip.hfg.ground import ground
from gtpmip.hfg.mutex import follows, reachable_pairs
from gtpmip.solve.model.compress import analyse
from gtpmip.solve.model.skeleton import MAX_STATES, abstract_graph

from .generators import random_hybrid, random_symbolic


def _exact(task, actions):
    """The exact walk's relations: ``after``, the atoms each action may leave, the first actions."""
    edges, start = abstract_graph(task, actions, "free")
    after: dict[int, set] = {}
    left: dict[int, np.ndarray] = {}
    for outs in edges.values():
        for x, s2 in outs:
            atoms = np.frombuffer(s2, dtype=bool)
            left[x] = left.get(x, np.zeros_like(atoms)) | atoms
            after.setdefault(x, set()).update(h for h, _ in edges[s2])
    return after, left, {h for h, _ in edges[start]}, [np.frombuffer(s, dtype=bool) for s in edges]


def _check(task, actions) -> bool:
    """Every exact answer lies within the pairwise one; returns whether they are equal."""
    after, left, first, states = _exact(task, actions)
    got = follows(task, actions)
    pairs = reachable_pairs(task, actions)
    for s in states:  # every reachable state's pairs are reachable
        assert pairs[np.ix_(s, s)].all()
    for x, hs in after.items():
        assert hs <= got.after[x]
        assert not (left[x] & ~got.maybe[x]).any()
    assert first <= got.first
    return (all(after.get(x, set()) == got.after.get(x, set()) for x in set(after) | set(got.after))
            and first == got.first and all((left[x] == got.maybe[x]).all() for x in left))


@pytest.mark.parametrize("seed", range(40))
def test_pairwise_follows_never_miss_what_the_exact_walk_finds(seed):
    """Random STRIPS problems (negative preconditions, actions that add and delete at random): each
    relation holds at least what the exact walk over every reachable atom set finds."""
    task = ground(random_symbolic(seed).ir)
    _check(task, np.arange(len(task.actions)))


@pytest.mark.parametrize("make", [lambda: paper_task(2, boxes=4), lambda: random_hybrid(22), lambda: random_hybrid(42)],
                         ids=["four_boxes", "hybrid_22", "hybrid_42"])
def test_on_pick_and_place_the_pairwise_answer_is_the_exact_one(make):
    """Non-motion actions of pick-and-place tasks: no pair of held boxes is reachable, so only a
    box's own place follows its pick, as in the exact walk."""
    task = ground(make().ir)
    comp, _ = analyse(task)
    assert _check(task, np.flatnonzero(~comp.compressible))


def test_twelve_boxes_pass_the_exact_walk_s_budget_but_not_the_pairwise_one():
    """Twelve boxes have more atom sets than the walk explores; the pairwise relations still say
    that only place(b) follows pick(b)."""
    task = ground(paper_task(2, boxes=12).ir)
    comp, _ = analyse(task)
    actions = np.flatnonzero(~comp.compressible)
    assert MAX_STATES < 12 * 2 ** 12 and abstract_graph(task, actions, "free") is None
    got = follows(task, actions)
    names = {a.index: a.name for a in task.actions}
    picks = [a for a in actions if names[a].startswith("pick")]
    assert len(picks) == 12
    assert all({names[h] for h in got.after[a]} == {names[a].replace("pick", "place")} for a in picks)
    assert got.first == set(picks)
