"""Forced skeletons: when the symbols leave a task one sequence of actions, solve only its continuous part.

In paper mode (``order="fixed"``) of the warehouse, every plan picks b1,
places it, picks b2, ... in that order: the symbolic part is decided, and
what is left is where the robot goes, how long each run of motion lasts and
where each box is set down.  The full compressed model still carries every
action binary at every level, which on 19 boxes leaves SCIP in presolve for
the whole time limit; the model of the one sequence has a handful of
integers (run lengths) and solves in about a second.

The argument is made on the task's *symbolic abstraction*, generically:

- compressible actions (:mod:`gtpmip.solve.model.compress`) must not change atoms
  (they add only what they require and delete only what they forbid), so a
  plan's atoms change only at its other actions;
- a plan's sequence of other actions is then a path in the graph whose
  states are atom sets and whose edges are those actions, taken where their
  preconditions hold (guards ignored: a relaxation), from the initial atoms
  to a state that meets the goal's atoms; with ``order="fixed"`` an edge
  must also keep the goal atoms monotone and in their listed order;
- if that graph, cut down to states from which the goal can be reached,
  has exactly one such path, every valid plan takes its actions in its order;
- between two of those actions the atoms are fixed, so the compressible
  actions applicable there are known; when at most one is, one run of it
  (possibly empty) covers every plan, because two consecutive runs of one
  compressible action merge into one that costs no more (the dominance rule
  of :mod:`gtpmip.solve.model.encode`).

So the skeleton's model (one optional run in each gap, each of the forced
actions once) has the same optimum as the full problem at every horizon,
and "optimal" means what it always means.  Anything else (several paths, a
cycle, a gap where two motions are possible, more states than the budget)
returns None and the general policy runs.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from gtpmip.hfg.ground import GroundTask

from .compress import Compression, RunStep, Start

MAX_STATES = 10_000  # abstract states explored before giving up (free orders explode combinatorially)


@dataclass
class Skeleton:
    """Levels ``(action or group of actions, required)``: a required level takes its action (one of
    its group), an optional one at most one (motion runs, possibly empty)."""

    levels: list[tuple[int | tuple[int, ...], bool]]
    forced: list[int]  # the non-motion actions, in order (empty for a group skeleton)

    def place(self, states: np.ndarray, runs: list) -> Start | None:
        """A plan of this sequence (level states, runs ``(level, a, U, k)``) laid out on these levels
        (an empty optional level repeats the state), or None when it follows another sequence."""
        runs = sorted(runs, key=lambda r: r[0])
        rows, placed, i = [states[0]], [], 0
        for t, (a, required) in enumerate(self.levels):
            if i < len(runs) and runs[i][1] in group_of(a):
                placed.append(RunStep(t, *runs[i][1:]))
                i += 1
            elif required:
                return None
            rows.append(states[i])
        return Start(np.array(rows), placed) if i == len(runs) else None

    def describe(self, task: GroundTask) -> str:
        names = [task.actions[a].name for a in self.forced]
        return f"every plan takes {len(names)} actions in one order ({_shown(names)}), with a run of motion between"

    def schemas(self, task: GroundTask) -> str:
        """The schemas of the required levels, in order (a group skeleton's sequence)."""
        return _shown([task.actions[group_of(g)[0]].schema.name for g, required in self.levels if required])


def _shown(names: list[str]) -> str:
    return ", ".join(names if len(names) <= 6 else names[:4] + ["...", names[-1]])


def group_of(allowed) -> tuple[int, ...]:
    """A skeleton level's allowed actions as a tuple (a level holds one action or a group)."""
    return (int(allowed),) if isinstance(allowed, (int, np.integer)) else tuple(int(a) for a in allowed)


def forced_skeleton(task: GroundTask, comp: Compression, order: str = "free") -> Skeleton | None:
    """The skeleton every plan of ``task`` follows (see the module docstring), or None."""
    if not all(keeps_atoms(task, a) for a in np.flatnonzero(comp.compressible)):
        return None
    others = np.flatnonzero(~comp.compressible)
    graph = abstract_graph(task, others, order)
    if graph is None:
        return None
    edges, start = graph
    alive = _co_reachable(task, edges)
    if start not in alive:
        return None
    forced, seen, state = [], {start}, start
    while True:
        outs = [(a, nxt) for a, nxt in edges[state] if nxt in alive]
        if _meets_goal(task, state):
            if outs:
                return None  # a plan may stop here or go on
            break
        if len(outs) != 1:
            return None
        a, state = outs[0]
        if state in seen:
            return None
        forced.append(int(a))
        seen.add(state)
    return skeleton_along(task, comp, forced)


def skeleton_along(task: GroundTask, comp: Compression, actions: list[int]) -> Skeleton | None:
    """The levels of a given sequence of non-motion actions: each one required, and before each one
    and at the end an optional run of the one motion its atoms allow (None where two are allowed, or
    where a motion changes atoms).  A forced sequence makes this the whole problem; any other
    sequence (a start plan's) makes it a restriction, whose plans are valid but prove nothing."""
    moving = np.flatnonzero(comp.compressible)
    if not all(keeps_atoms(task, a) for a in moving):
        return None
    atoms = task.init_atoms.astype(bool).copy()
    levels: list[tuple[int, bool]] = []
    for i in range(len(actions) + 1):
        motion = [int(a) for a in moving if _applicable(task, a, atoms)]
        if len(motion) > 1:
            return None  # runs of different motions may alternate: no bound on the runs per gap
        levels.extend((a, False) for a in motion)
        if i < len(actions):
            a = actions[i]
            levels.append((a, True))
            atoms[task.del_mask[a]] = False
            atoms[task.add_mask[a]] = True
    return Skeleton(levels, list(actions))


def symbolically_valid(task: GroundTask, actions: list[int]) -> bool:
    """Each action's preconditions hold in turn from the initial atoms, and the goal's atoms at the end
    (the guards ignored: the symbolic abstraction's path test)."""
    atoms = task.init_atoms.astype(bool).copy()
    for a in actions:
        if not _applicable(task, a, atoms):
            return False
        atoms[task.del_mask[a]] = False
        atoms[task.add_mask[a]] = True
    return _meets_goal(task, atoms.tobytes())


def keeps_atoms(task: GroundTask, a: int) -> bool:
    act = task.actions[a]
    return set(act.add) <= set(act.pre_pos) and set(act.delete) - set(act.add) <= set(act.pre_neg)


def _applicable(task: GroundTask, a: int, atoms: np.ndarray) -> bool:
    return bool(atoms[task.pre_pos_mask[a]].all() and not atoms[task.pre_neg_mask[a]].any())


def _meets_goal(task: GroundTask, state: bytes) -> bool:
    atoms = np.frombuffer(state, dtype=bool)
    return bool(atoms[task.goal_pos].all() and not atoms[task.goal_neg].any())


def abstract_graph(task: GroundTask, actions: np.ndarray, order: str):
    """Reachable atom sets and their edges ``state -> [(action, next state)]``; None past the budget."""
    pos, neg = task.pre_pos_mask[actions], task.pre_neg_mask[actions]
    add, dele = task.add_mask[actions], task.del_mask[actions] & ~task.add_mask[actions]
    goals = [int(f) for f in task.goal_pos if not task.init_atoms[f]] if order == "fixed" else []
    start = task.init_atoms.astype(bool)
    edges: dict[bytes, list] = {start.tobytes(): []}
    todo = deque([start])
    while todo:
        s = todo.popleft()
        ok = ~((pos & ~s).any(axis=1) | (neg & s).any(axis=1))
        nexts = (s & ~dele[ok]) | add[ok]
        out = edges[s.tobytes()]
        for a, nxt in zip(actions[ok], nexts):
            if goals and not _keeps_order(s, nxt, goals):
                continue
            key = nxt.tobytes()
            out.append((int(a), key))
            if key not in edges:
                if len(edges) >= MAX_STATES:
                    return None
                edges[key] = []
                todo.append(nxt)
    return edges, start.tobytes()


def _keeps_order(before: np.ndarray, after: np.ndarray, goals: list[int]) -> bool:
    """Paper mode's rule (``Encoding._fixed_order``): goal atoms stay true, and become true in order."""
    g_before, g_after = before[goals], after[goals]
    return bool(np.all(g_after >= g_before) and np.all(g_after[1:] <= g_after[:-1]))


def _co_reachable(task: GroundTask, edges: dict) -> set:
    """The states from which some path reaches the goal's atoms."""
    back: dict[bytes, list] = {s: [] for s in edges}
    for s, outs in edges.items():
        for _, nxt in outs:
            back[nxt].append(s)
    alive = {s for s in edges if _meets_goal(task, s)}
    todo = deque(alive)
    while todo:
        for prev in back[todo.popleft()]:
            if prev not in alive:
                alive.add(prev)
                todo.append(prev)
    return alive


def schema_skeletons(task: GroundTask, comp: Compression, order: str, max_len: int) -> dict[int, Skeleton] | None:
    """For every number L of non-motion actions a plan can take (L <= ``max_len``), the group
    skeleton that holds every such plan; None when some L has no single one.

    On the symbolic abstraction of :func:`forced_skeleton` a free order has many paths, but often
    one *schema* sequence per length: in the warehouse, every plan with 2n non-motion actions is
    pick, place, pick, place, ... with the boxes free.  For each L the states at depth i of a
    goal-reaching path of exactly L edges are those reachable in i edges from the start and able
    to reach the goal in L - i more; when the edges between depth i and i + 1 all share one
    schema, level i is the group of those actions (required), and the gap before it the group of
    motions applicable there (optional, at most one: each state allows at most one motion, and
    two runs of one motion merge).  Every plan with L non-motion actions then lies in the
    skeleton of L, so these models together hold every plan of the horizon (each non-motion
    action takes a unit step, so L <= the horizon).  None also where a motion changes atoms, a
    state allows two motions, or the abstraction passes ``MAX_STATES``.
    """
    moving = np.flatnonzero(comp.compressible)
    if not all(keeps_atoms(task, a) for a in moving):
        return None
    graph = abstract_graph(task, np.flatnonzero(~comp.compressible), order)
    if graph is None:
        return None
    edges, start = graph
    lay = _Layers.of(task, edges, start, max_len)
    atoms = [np.frombuffer(k, dtype=bool) for k in lay.keys]
    motions = [[int(a) for a in moving if _applicable(task, a, s)] for s in atoms]
    if any(len(ms) > 1 for ms in motions):
        return None
    motion = np.array([ms[0] if ms else -1 for ms in motions], dtype=int)  # each state's one motion, or -1
    act, ahead, behind, goal = lay.act, lay.ahead, lay.behind, lay.goal
    names = sorted({task.actions[a].schema.name for a in act})
    schema = np.array([names.index(task.actions[a].schema.name) for a in act], dtype=int)  # per edge
    found: dict[int, Skeleton] = {}
    for L in range(max_len + 1):
        if not (ahead[L] & goal).any():
            continue
        levels: list = []
        for i in range(L + 1):
            here = ahead[i] & behind[L - i]
            gap = np.unique(motion[here])
            if gap[-1] >= 0:
                levels.append((tuple(int(a) for a in gap if a >= 0), False))
            if i == L:
                break
            taken = lay.taken(L, i)
            if len(np.unique(schema[taken])) != 1:
                return None
            levels.append((tuple(int(a) for a in np.unique(act[taken])), True))
        found[L] = Skeleton(levels, [])
    return found


def fewest_actions_skeleton(task: GroundTask, order: str, at_least: int, at_most: int) -> Skeleton | None:
    """For a task without compressed motion: the skeleton of the fewest actions ``L >= at_least`` that
    a path of the symbolic abstraction takes to the goal, or None (no such path of at most ``at_most``
    edges, or the abstraction passes ``MAX_STATES``).

    Level i is the group of the actions that lead from depth i to depth i + 1 of such a path, and
    required: at horizon L, which is then the fewest actions any plan takes, every plan takes
    exactly L actions (no idle step), so its i-th action is one of them.  Digit's six items: pick,
    place, pick, ... each level a group of one surface's actions; the model then counts every
    item's pick once (:meth:`gtpmip.solve.model.encode.Encoding._counted_groups`) and takes each group's hull,
    which its full model of 12 levels, with every action possible at every level, did not.
    """
    graph = abstract_graph(task, np.arange(len(task.actions)), order)
    if graph is None:
        return None
    edges, start = graph
    lay = _Layers.of(task, edges, start, at_most, goal_from=at_least)
    L = len(lay.ahead) - 1  # the depths stop at the first from at_least on that reaches the goal, or at at_most
    if L < at_least or not (lay.ahead[L] & lay.goal).any():
        return None
    return Skeleton([(tuple(int(a) for a in np.unique(lay.act[lay.taken(L, i)])), True) for i in range(L)], [])


@dataclass
class _Layers:
    """The abstraction's edges as arrays (``src -> dst`` by ``act``), the goal states, the states
    reachable in exactly i edges (``ahead[i]``) and those that reach the goal in exactly i more."""

    keys: list[bytes]
    src: np.ndarray
    dst: np.ndarray
    act: np.ndarray
    goal: np.ndarray
    ahead: list[np.ndarray]
    behind: list[np.ndarray]

    @staticmethod
    def of(task: GroundTask, edges: dict, start: bytes, max_len: int, goal_from: int | None = None) -> "_Layers":
        """Depths up to ``max_len``, or (``goal_from``) up to the first from ``goal_from`` on that reaches the goal."""
        keys = list(edges)
        index = {k: i for i, k in enumerate(keys)}
        src = np.array([index[k] for k in keys for _ in edges[k]], dtype=int)
        dst = np.array([index[nxt] for k in keys for _, nxt in edges[k]], dtype=int)
        act = np.array([a for k in keys for a, _ in edges[k]], dtype=int)
        goal = np.array([_meets_goal(task, k) for k in keys])
        ahead, behind = [np.zeros(len(keys), dtype=bool)], [goal]
        ahead[0][index[start]] = True
        while len(ahead) <= max_len and not (goal_from is not None and len(ahead) > goal_from
                                             and (ahead[-1] & goal).any()):
            f = np.zeros(len(keys), dtype=bool)
            f[dst[ahead[-1][src]]] = True
            ahead.append(f)
        while len(behind) < len(ahead):
            b = np.zeros(len(keys), dtype=bool)
            b[src[behind[-1][dst]]] = True
            behind.append(b)
        return _Layers(keys, src, dst, act, goal, ahead, behind)

    def taken(self, L: int, i: int) -> np.ndarray:
        """The edges (a bool mask) from depth i to depth i + 1 of the goal's paths of exactly L edges."""
        here = self.ahead[i] & self.behind[L - i]
        return here[self.src] & (self.ahead[i + 1] & self.behind[L - i - 1])[self.dst]
