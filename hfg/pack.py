"""Packing a ground task into the padded arrays that both level backends read.

The graph's per-level work is the same for every funnel, so a task is packed
once into dense arrays and each level is a handful of whole-array operations
(:mod:`gtpmip.hfg.kernels`), run either by numpy (:mod:`gtpmip.hfg.levels_numpy`) or by one
``jax.jit``-compiled call (:mod:`gtpmip.hfg.levels_jax`).  Packing lives here, in
one place, so the two backends cannot drift apart.

Layout (why it is shaped this way):

- **Local slots.**  A funnel reads a few state entries and its own controls.
  Each funnel gets ``L`` local slots, each naming a column of the *extended*
  vector ``[x (n_pad), all actions' controls (nc_pad)]``; every constraint
  and effect of the funnel is written densely over those slots, so no sparse
  scatter is needed inside a constraint.
- **Constraints as pieces.**  A constraint ``g(z) <= 0`` is its interval form
  (:class:`gtpmip.hfg.intervals.IntervalForm`), ``c + n.z + sum_k (V_k.z + m_k)^2 +
  sum_j w_j ||A_j z + c_j||``, stored as up to ``P`` affine *pieces* over the
  slots, each of kind ``LIN`` (its value counts), ``SQ`` (its square counts)
  or ``NORM`` (it is one row of norm group ``j``).  Equalities become two
  inequalities (they are affine).  Every constant is relaxed by ``TOL``
  (relative to its size) so that a state meeting a constraint within the
  validator's tolerance is never pruned.  A constraint the pieces cannot
  express soundly (a concave quadratic, a norm with a negative weight, a
  nonlinear equality; none is accepted by the front ends) is dropped, which
  only loosens the graph.
- **Rows, branches, groups, funnels.**  A funnel's input region is its
  guards and, for each action-conditioned union, at least one region of the
  union.  A *branch* is the guards plus one region; a *group* is one union
  (its branches are OR-ed: the group's box is the hull of its feasible
  branches); the funnel's box is the intersection of its groups' boxes.  A
  funnel with no union has one group with one branch (its guards).  The
  constraint rows of all branches are one flat table (each row names its
  branch), so a funnel with one guard does not pay for one with eight; rows
  that only bound a single slot become constant slot bounds of their branch.
  Groups and funnels index their members through small padded tables, so
  reductions are gathers plus min/max (exact, so both backends agree to the
  bit).
- **Atom-conditioned boxes** (``cond``): the relevant (atom, state entry)
  pairs, which pairs bound each funnel's input slots, and the tables that
  say how a level's funnels grow each pair's box (writers of the entry,
  adders of the atom that read it, adders that touch it at all).  Tables
  with very uneven sizes (a robot written by every move, a box by three
  actions) are split into size classes, each dense.
- **Atoms as bits.**  Preconditions, adds, deletes and the mutex matrix are
  packed rows of ``uint32`` words (bit ``i`` of word ``w`` is atom
  ``32 w + i``): at a thousand boxes a mutex row is 64 words, not 2048 bools.
- **Padding.**  Every dimension is rounded up to a power of two with a small
  minimum (:func:`bucket`), and every table keeps one spare entry at its end
  as a dummy (an atom that is always possible and never mutex, a state entry
  fixed at 0, an invalid branch, a neutral group, an invalid funnel, a pair
  without information), so padding never changes a result and tasks of
  similar size share one compiled kernel.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gtpmip.dsl.expr import Lowered
from gtpmip.logs import logger

from .ground import GroundAction, GroundConstraint, GroundTask, UnionOfRegions
from .intervals import IntervalForm

log = logger(__name__)

TOL = 1e-6  # constraint relaxation (relative to the constraint's constant, at least absolute)
LIN, SQ, NORM = 1, 2, 3

# minimum bucket sizes: small tasks all share the same compiled shapes
MIN = dict(F=8, L=4, Nr=32, P=2, G=1, R=4, U=2, Nb=16, Ng=8, E=4, m=32, n=8, nc=16, Kp=2, pairs=32)


def bucket(n: int, minimum: int = 1) -> int:
    """The smallest power of two >= ``max(n, minimum)``."""
    size = 1
    while size < max(n, minimum):
        size *= 2
    return size


# --------------------------------------------------------------------------- constraints as pieces


@dataclass
class Row:
    """One relaxed constraint ``const + sum(piece contributions) <= 0`` over local slots."""

    const: float
    pieces: list[tuple[int, np.ndarray, float, int]]  # (kind, columns' coefficients, constant, norm group)
    cols: np.ndarray  # the constraint's own columns (z or x indices) the coefficients refer to
    weights: list[float]  # one per norm group
    bound: tuple[int, bool, float] | None = None  # see :func:`_as_bound`, computed once per template


class RowMaker:
    """Constraints to :class:`Row` templates, cached: the funnels of one schema share their algebra."""

    def __init__(self) -> None:
        self._by_key: dict[tuple, list[Row]] = {}
        self._by_id: dict[int, tuple[GroundConstraint, list[Row]]] = {}
        self.dropped: list[str] = []

    def rows(self, gc: GroundConstraint) -> list[Row]:
        hit = self._by_id.get(id(gc))  # a guard repeats in every branch of its funnel
        if hit is not None and hit[0] is gc:
            return hit[1]
        low = gc.lowered
        key = (gc.sense, low.const, low.lin.tobytes(), low.quad.tobytes(), len(low.cols),
               tuple((w, A.tobytes(), A.shape, c.tobytes()) for w, A, c in low.norms))
        tmpl = self._by_key.get(key)
        if tmpl is None:
            tmpl = [Row(const, pieces, np.zeros(0, dtype=np.int64), weights) for const, pieces, weights
                    in self._templates(gc)]
            for row in tmpl:
                row.bound = _as_bound(row)
            self._by_key[key] = tmpl
        rows = [Row(t.const, t.pieces, low.cols, t.weights, t.bound) for t in tmpl]
        self._by_id[id(gc)] = (gc, rows)
        return rows

    def _templates(self, gc: GroundConstraint) -> list[tuple[float, list, list]]:
        low = gc.lowered
        if gc.sense == "==":
            if not low.is_affine:
                self.dropped.append(gc.text)
                log.warning("graph: ignoring the nonlinear equality '%s' (bounds stay sound, looser)", gc.text)
                return []
            neg = Lowered(low.cols, -low.const, -low.lin, -low.quad, ())
            return [self._template(IntervalForm.of(low)), self._template(IntervalForm.of(neg))]
        form = IntervalForm.of(low)
        if form.concave or any(w < 0 for w, _, _ in form.norms):
            self.dropped.append(gc.text)
            log.warning("graph: ignoring the non-convex constraint '%s' (bounds stay sound, looser)", gc.text)
            return []
        return [self._template(form)]

    @staticmethod
    def _template(f: IntervalForm) -> tuple[float, list, list]:
        pieces: list[tuple[int, np.ndarray, float, int]] = []
        if np.any(f.n):
            pieces.append((LIN, f.n.copy(), 0.0, 0))
        for row, mk in zip(f.V, f.m):
            pieces.append((SQ, row.copy(), float(mk), 0))
        weights = []
        for g, (w, A, c0) in enumerate(f.norms):
            weights.append(float(w))
            for r in range(len(A)):
                pieces.append((NORM, A[r].copy(), float(c0[r]), g))
        return f.c - TOL * max(1.0, abs(f.c)), pieces, weights


@dataclass
class FunnelSpec:
    """A funnel before padding: its slots' extended columns and its groups of branches of rows."""

    cols: list[int]
    groups: list[list[list[Row]]]
    slot: dict[int, int] = field(default_factory=dict)  # constraint column -> local slot


def _as_bound(row: Row) -> tuple[int, bool, float] | None:
    """A row that only bounds one column, ``c + a x_k <= 0``: (its position in row.cols, upper?, bound)."""
    if len(row.pieces) != 1 or row.weights:
        return None
    kind, vec, const, _ = row.pieces[0]
    nz = np.flatnonzero(vec)
    if kind != LIN or len(nz) != 1:
        return None
    k = int(nz[0])
    return k, bool(vec[k] > 0), -(row.const + const) / float(vec[k])


def _branch_set(specs: list[FunnelSpec], F: int, dummy_col: int) -> dict[str, np.ndarray]:
    """Pad funnel specs into the arrays :func:`gtpmip.hfg.kernels.tighten` reads.

    Rows that only bound one slot (a letter segment's ``3 <= xg <= 3``, a
    workspace box) become the branch's constant slot bounds ``blo, bhi``,
    applied once, instead of rows that every sweep would re-propagate: most
    regions are such boxes, and the padded row count sets the kernel's cost.
    """
    split = {}
    for s in specs:
        for g in s.groups:
            for b in g:
                bounds, rows = [], []
                for row in b:
                    bd = row.bound
                    if bd is None:
                        rows.append(row)
                    else:
                        bounds.append((s.slot[int(row.cols[bd[0]])],) + bd[1:])
                split[id(b)] = (bounds, rows)
    n_br = sum(len(g) for s in specs for g in s.groups)
    n_gr = sum(len(s.groups) for s in specs)
    n_rows = sum(len(r) for _, r in split.values())
    pieces_per_row = [len(row.pieces) for _, r in split.values() for row in r]
    groups_per_row = [len(row.weights) for _, r in split.values() for row in r]
    L = bucket(max([len(s.cols) for s in specs] + [1]), MIN["L"])
    P = bucket(max(pieces_per_row + [1]), MIN["P"])
    G = bucket(max(groups_per_row + [1]), MIN["G"])
    R = bucket(max([len(g) for s in specs for g in s.groups] + [1]), MIN["R"])
    U = bucket(max([len(s.groups) for s in specs] + [1]), MIN["U"])
    Nb = bucket(n_br + 1, MIN["Nb"])
    Ng = bucket(n_gr + 1, MIN["Ng"])
    Nr = bucket(n_rows + 1, MIN["Nr"])

    fcol = np.full((F, L), dummy_col, dtype=np.int32)
    bfun = np.full(Nb, F - 1, dtype=np.int32)
    blo = np.full((Nb, L), -np.inf)
    bhi = np.full((Nb, L), np.inf)
    bvalid = np.zeros(Nb, dtype=bool)
    gbr = np.full((Ng, R), Nb - 1, dtype=np.int32)
    fgrp = np.full((F, U), Ng - 1, dtype=np.int32)
    rbr = np.full(Nr, Nb - 1, dtype=np.int32)  # the rows, flat: each names its branch
    coef = np.zeros((Nr, P, L))
    pconst = np.zeros((Nr, P))
    pkind = np.zeros((Nr, P), dtype=np.int8)
    pgrp = np.zeros((Nr, G, P), dtype=bool)
    gw = np.zeros((Nr, G))
    cconst = np.full(Nr, -1.0)

    b = g_id = c = 0
    r_of, c_of, w_idx, w_val, k_idx, k_val, e_idx, e_val, g_idx = [], [], [], [], [], [], [], [], []
    for f, spec in enumerate(specs):
        fcol[f, :len(spec.cols)] = spec.cols
        for u, group in enumerate(spec.groups):
            fgrp[f, u] = g_id
            for r, branch in enumerate(group):
                gbr[g_id, r] = b
                bfun[b] = f
                bvalid[b] = True
                bounds, rows = split[id(branch)]
                for slot, upper, value in bounds:
                    if upper:
                        bhi[b, slot] = min(bhi[b, slot], value)
                    else:
                        blo[b, slot] = max(blo[b, slot], value)
                for row in rows:
                    r_of.append(b)
                    c_of.append(row.const)
                    slots = [spec.slot[k] for k in row.cols.tolist()]
                    for g, w in enumerate(row.weights):
                        w_idx.append((c, g))
                        w_val.append(w)
                    for p, (kind, vec, const, grp) in enumerate(row.pieces):
                        k_idx.append((c, p))
                        k_val.append((kind, const))
                        for s_, v in zip(slots, vec.tolist()):
                            if v:
                                e_idx.append((c, p, s_))
                                e_val.append(v)
                        if kind == NORM:
                            g_idx.append((c, grp, p))
                    c += 1
                b += 1
            g_id += 1
    # one vectorised assignment per array (per-element numpy writes dominate packing otherwise)
    rbr[:len(r_of)] = r_of
    cconst[:len(c_of)] = c_of
    for idx, vals, arr in ((w_idx, w_val, gw), (e_idx, e_val, coef)):
        if idx:
            arr[tuple(np.asarray(idx).T)] = vals
    if k_idx:
        ki = tuple(np.asarray(k_idx).T)
        kv = np.asarray(k_val)
        pkind[ki], pconst[ki] = kv[:, 0], kv[:, 1]
    if g_idx:
        pgrp[tuple(np.asarray(g_idx).T)] = True
    ridx = (rbr[:, None] * L + np.arange(L)[None, :]).reshape(-1).astype(np.int32)
    return dict(fcol=fcol, bfun=bfun, blo=blo, bhi=bhi, bvalid=bvalid, gbr=gbr, fgrp=fgrp, rbr=rbr, ridx=ridx,
                coef=coef, pconst=pconst, pkind=pkind, pgrp=pgrp, gw=gw, cconst=cconst)


def _region_rows(rm: RowMaker, region) -> list[Row]:
    return [row for c in region for row in rm.rows(c)]


def _union_groups(rm: RowMaker, unions: list[UnionOfRegions], base: list[Row]) -> list[list[list[Row]]]:
    return [[base + _region_rows(rm, reg) for reg in union] for union in unions]


def _cols_of(constraints, extra=()) -> set[int]:
    out = set(extra)
    for gc in constraints:
        out.update(gc.lowered.cols.tolist())
    return out


# --------------------------------------------------------------------------- the whole task


@dataclass
class Packed:
    """A task's padded arrays: ``arrays`` go to the kernels, the rest stays on the host."""

    arrays: dict
    n: int
    m: int
    F: int  # real funnels (ground actions)
    n_pad: int
    m_pad: int
    F_pad: int
    ctrl_slot: np.ndarray  # (F_pad, Kc) local slot of each control of each funnel (-1 pad)
    n_controls: np.ndarray  # (F_pad,)
    dropped: list[str]

    def shapes(self) -> dict[str, tuple]:
        """Array shapes (what decides a JAX recompilation)."""
        def walk(d, pre=""):
            out = {}
            for k, v in d.items():
                if isinstance(v, dict):
                    out.update(walk(v, pre + k + "."))
                elif isinstance(v, list):
                    for i, d in enumerate(v):
                        out.update(walk(d, f"{pre}{k}{i}."))
                elif v is None:
                    out[pre + k] = None
                else:
                    out[pre + k] = v.shape
            return out
        return walk(self.arrays)


def Kp_of(task: GroundTask) -> int:
    """Padded number of positive preconditions per action."""
    return bucket(max([len(a.pre_pos) for a in task.actions] + [1]), MIN["Kp"])


def _words(mask: np.ndarray) -> np.ndarray:
    """Bool (rows, m_pad) to uint32 words: bit i of word w is column 32 w + i."""
    return np.packbits(mask, axis=-1, bitorder="little").view("<u4").astype(np.uint32)


@dataclass
class _Layout:
    """What every part of :func:`pack` shares: the task, its row cache and the padded sizes.

    One object instead of the same eight numbers passed to every helper; the
    helpers copy the fields they use into locals before their loops.
    """

    task: GroundTask
    rm: RowMaker
    n: int  # state entries
    m: int  # atoms
    A: int  # real funnels (ground actions)
    n_pad: int
    m_pad: int
    F: int  # padded funnels
    nc_pad: int  # padded control block: every action's controls, one after the other
    ctrl_off: np.ndarray  # (A + 1,) where each action's controls start in the control block

    @classmethod
    def of(cls, task: GroundTask) -> _Layout:
        """The sizes of ``task``, each with one spare entry for the dummy (see the module docstring)."""
        n, m, A = task.n_state, len(task.atoms), len(task.actions)
        nc_list = [a.n_controls for a in task.actions]
        return cls(task, RowMaker(), n, m, A, bucket(n + 1, MIN["n"]), bucket(m + 1, MIN["m"]),
                   bucket(A + 1, MIN["F"]), bucket(sum(nc_list) + 1, MIN["nc"]),
                   np.concatenate([[0], np.cumsum(nc_list)]).astype(np.int64))

    @property
    def dummy_state(self) -> int:
        """The spare state entry (fixed at 0) that padded slots and effects point at."""
        return self.n_pad - 1


def pack(task: GroundTask) -> Packed:
    """Pack ``task`` (see the module docstring)."""
    lay = _Layout.of(task)
    specs, ctrl_slot, n_controls = _funnel_specs(lay)
    funnels = _branch_set(specs, lay.F, lay.dummy_state)
    L = funnels["fcol"].shape[1]
    adders = _adders(task)  # shared by the conditioned boxes and the mutex update
    effects = _effects(lay, specs, L)
    cond = _cond(lay, specs, L, adders)
    symbolic = _symbolic(lay, adders)
    bounds = _bounds(lay)
    # after the funnels: the order of rm's calls decides the order of rm.dropped (and of its warnings)
    always, goal = _task_funnels(lay)
    arrays = {"funnels": funnels, "always": always, "goal": goal, "cond": cond, **effects, **symbolic, **bounds}
    rm = lay.rm
    if rm.dropped:
        log.info("graph: %d constraint(s) not used for pruning: %s", len(rm.dropped), "; ".join(rm.dropped[:3]))
    return Packed(arrays, lay.n, lay.m, lay.A, lay.n_pad, lay.m_pad, lay.F, ctrl_slot, n_controls, rm.dropped)


# --------------------------------------------------------------------------- pack: funnels and effects


def _funnel_specs(lay: _Layout) -> tuple[list[FunnelSpec], np.ndarray, np.ndarray]:
    """Every ground action's :class:`FunnelSpec`, and where each funnel keeps its controls.

    Returns ``(specs, ctrl_slot, n_controls)``: ``ctrl_slot[f, k]`` is the
    local slot of control ``k`` of funnel ``f`` (-1 pad), which the host uses
    to read a level's tightened control bounds back out of the funnel boxes.
    """
    task, n, F = lay.task, lay.n, lay.F
    specs = []
    Kc = max([a.n_controls for a in task.actions] + [1])
    ctrl_slot = np.full((F, Kc), -1, dtype=np.int64)
    n_controls = np.zeros(F, dtype=np.int64)
    for a in task.actions:
        spec = _funnel_spec(lay, a)
        specs.append(spec)
        n_controls[a.index] = a.n_controls
        for k in range(a.n_controls):
            ctrl_slot[a.index, k] = spec.slot[n + k]
    return specs, ctrl_slot, n_controls


def _funnel_spec(lay: _Layout, a: GroundAction) -> FunnelSpec:
    """One action's funnel: its local slots and its groups of branches of :class:`Row`.

    The slots are every column its guards, conditioned unions and effects
    read, plus all its own controls (a control no constraint mentions still
    has bounds to report), state entries first.  A state slot names its entry
    of ``x``; a control slot names the action's own column of the control
    block, which starts at ``n_pad`` in the extended vector.
    """
    n, n_pad, rm = lay.n, lay.n_pad, lay.rm
    cons = list(a.guards) + [c for u in a.conditioned for reg in u for c in reg]
    zcols = _cols_of(cons, [c for _, e in a.effects for c in e.cols.tolist()])
    zcols |= {n + k for k in range(a.n_controls)}
    state_cols = sorted(c for c in zcols if c < n)
    ctrl_cols = sorted(c for c in zcols if c >= n)
    order = state_cols + ctrl_cols
    ext = state_cols + [n_pad + int(lay.ctrl_off[a.index]) + (c - n) for c in ctrl_cols]
    spec = FunnelSpec(ext, [], {c: i for i, c in enumerate(order)})
    base = [row for g in a.guards for row in rm.rows(g)]
    # the guards are part of every branch; without a union they are the one branch of the one group
    spec.groups = _union_groups(rm, a.conditioned, base) if a.conditioned else [[base]]
    return spec


def _effects(lay: _Layout, specs: list[FunnelSpec], L: int) -> dict[str, np.ndarray]:
    """Each funnel's continuous effects as affine rows over its local slots: ``x[etgt] = econst + ecoef . z``.

    ``evalid`` marks the real effects (padding writes nothing); ``efree``
    marks an effect that is not affine, whose target is then unbounded.
    """
    task, F = lay.task, lay.F
    E = bucket(max([len(a.effects) for a in task.actions] + [1]), MIN["E"])
    etgt = np.full((F, E), lay.dummy_state, dtype=np.int32)
    ecoef = np.zeros((F, E, L))
    econst = np.zeros((F, E))
    evalid = np.zeros((F, E), dtype=bool)
    efree = np.zeros((F, E), dtype=bool)
    e_idx, e_val = [], []
    for a, spec in zip(task.actions, specs):
        for e, (col, low) in enumerate(a.effects):
            etgt[a.index, e] = col
            evalid[a.index, e] = True
            if low.norms or np.any(low.quad):  # the front ends refuse this; stay sound if it ever happens
                efree[a.index, e] = True
                continue
            for c, v in zip(low.cols.tolist(), low.lin.tolist()):
                e_idx.append((a.index, e, spec.slot[c]))
                e_val.append(v)
            econst[a.index, e] = low.const
    if e_idx:  # one vectorised assignment (per-element numpy writes dominate packing otherwise)
        ecoef[tuple(np.asarray(e_idx).T)] = e_val
    return {"etgt": etgt, "ecoef": ecoef, "econst": econst, "evalid": evalid, "efree": efree}


# --------------------------------------------------------------------------- pack: atom-conditioned boxes


def _cond(lay: _Layout, specs: list[FunnelSpec], L: int, adders: dict[int, set[int]]) -> dict:
    """The atom-conditioned boxes: ``B[(q, j)]`` bounds ``x_j`` over the states of the level where q holds.

    ``rq, rj`` name each pair's atom and entry, ``fin`` the pairs that bound
    each funnel's input slots, ``w``/``wd`` the writers of each entry (sparse
    and dense size classes), ``f_*`` the adders of q that read but do not
    write ``x_j`` (their input slot grows the box), ``c_*`` the adders of q
    that touch ``x_j`` at all (the others widen it to the level box), and
    ``goal`` the pairs of goal atoms.
    """
    pair_id, fin_pair = _cond_pairs(lay, specs, L)
    R = bucket(len(pair_id) + 1, MIN["pairs"])
    rq = np.full(R, lay.m_pad - 1, dtype=np.int32)
    rj = np.full(R, lay.dummy_state, dtype=np.int32)
    for (q, j), r in pair_id.items():
        rq[r], rj[r] = q, j
    writes, readers = _writers_readers(lay, specs)
    f_trip, c_pair, pairs_of_col = _growth(pair_id, writes, readers, adders)
    wcls, wdense = _writer_classes(lay, writes, pairs_of_col, R)
    F = lay.F
    f_r, f_a, f_l = _pair_table(f_trip, 3, (R - 1, F - 1, 0))
    c_r, c_a = _pair_table(c_pair, 2, (R - 1, F - 1))
    goal_set = {int(g) for g in lay.task.goal_pos}
    goal_pairs = np.asarray([r for (q, j), r in pair_id.items() if q in goal_set] + [R - 1], dtype=np.int32)
    return dict(rq=rq, rj=rj, fin=fin_pair, w=wcls, wd=wdense, f_r=f_r, f_a=f_a, f_l=f_l,
                c_r=c_r, c_a=c_a, goal=np.resize(goal_pairs, bucket(len(goal_pairs), MIN["pairs"])))


def _cond_pairs(lay: _Layout, specs: list[FunnelSpec], L: int) -> tuple[dict[tuple[int, int], int], np.ndarray]:
    """The relevant (atom, state entry) pairs, numbered, and ``fin``: which pairs bound each input slot.

    A pair is relevant when some funnel has the atom as a positive
    precondition and reads the entry: only there can the conditioned box
    tighten an input.  ``fin[f, l, k]`` is the pair of funnel ``f``'s
    ``k``-th precondition and slot ``l`` (the dummy pair elsewhere).
    """
    n_pad = lay.n_pad
    pair_id: dict[tuple[int, int], int] = {}
    fin = []  # (action, slot, k-th precondition, pair)
    for a, spec in zip(lay.task.actions, specs):
        for l, col in enumerate(spec.cols):
            if col >= n_pad:
                continue  # a control slot
            for k, q in enumerate(a.pre_pos):
                fin.append((a.index, l, k, pair_id.setdefault((int(q), int(col)), len(pair_id))))
    R = bucket(len(pair_id) + 1, MIN["pairs"])
    fin_pair = np.full((lay.F, L, Kp_of(lay.task)), R - 1, dtype=np.int32)
    for a, l, k, r in fin:
        fin_pair[a, l, k] = r
    return pair_id, fin_pair


def _writers_readers(lay: _Layout, specs: list[FunnelSpec]) -> tuple[dict, dict]:
    """Per state entry: its writers ``[(action, effect index)]`` and its readers ``{action: slot}``."""
    n_pad = lay.n_pad
    writes: dict[int, list[tuple[int, int]]] = {}  # state col -> [(action, effect index)]
    readers: dict[int, dict[int, int]] = {}  # state col -> {action: slot}
    for a, spec in zip(lay.task.actions, specs):
        for e, (col, _) in enumerate(a.effects):
            writes.setdefault(int(col), []).append((a.index, e))
        for l, col in enumerate(spec.cols):
            if col < n_pad:
                readers.setdefault(int(col), {})[a.index] = l
    return writes, readers


def _adders(task: GroundTask) -> dict[int, set[int]]:
    """Per atom, the actions that add it."""
    adders: dict[int, set[int]] = {}
    for a in task.actions:
        for q in a.add:
            adders.setdefault(int(q), set()).add(a.index)
    return adders


def _growth(pair_id: dict[tuple[int, int], int], writes: dict, readers: dict,
            adders: dict[int, set[int]]) -> tuple[list, list, dict[int, list[int]]]:
    """How a level's funnels grow each pair's box, as flat lists for :func:`_pair_table`.

    Returns ``(f_trip, c_pair, pairs_of_col)``: ``(pair, action, slot)``
    for each adder of the pair's atom that reads but does not write its
    entry, ``(pair, action)`` for each adder that touches the entry at all,
    and the pairs of each entry.
    """
    f_trip, c_pair = [], []
    pairs_of_col: dict[int, list[int]] = {}
    touch: dict[int, tuple[set[int], set[int]]] = {}  # entry -> (writers, writers and readers), built once
    for (q, j), r in sorted(pair_id.items(), key=lambda kv: kv[1]):
        pairs_of_col.setdefault(j, []).append(r)
        add_q = adders.get(q, set())
        if j not in touch:
            ws = {a for a, _ in writes.get(j, [])}
            touch[j] = (ws, ws | set(readers.get(j, {})))
        writer_set, touching = touch[j]
        # sorted: the tables' order must not depend on the order of a set's iteration
        for a in sorted(add_q & touching if len(touching) < len(add_q) else (b for b in add_q if b in touching)):
            c_pair.append((r, a))
            if a not in writer_set:
                f_trip.append((r, a, readers[j][a]))
    return f_trip, c_pair, pairs_of_col


def _pair_table(rows: list[tuple], width: int, pad: tuple) -> np.ndarray:
    """Rows of ``width`` ints as a padded table, transposed: one array per column (``pad`` fills the rest)."""
    size = bucket(len(rows) + 1, MIN["pairs"])
    out = np.tile(np.asarray(pad, dtype=np.int32), (size, 1))
    if rows:
        out[:len(rows)] = np.asarray(rows, dtype=np.int32).reshape(-1, width)
    return out.T.copy()


def _writer_classes(lay: _Layout, writes: dict, pairs_of_col: dict[int, list[int]], R: int) -> tuple[list, list]:
    """The writers of each state entry against the pairs of that entry: ``(sparse classes, dense classes)``.

    Dense tables, one per size class, so that a robot written by every move
    is not padded onto each box's entries.
    """
    F, m_pad = lay.F, lay.m_pad
    classes: dict[tuple[int, int], list[int]] = {}
    for j, prs in pairs_of_col.items():
        if writes.get(j):
            classes.setdefault((bucket(len(writes[j]), 8), bucket(len(prs), 4)), []).append(j)
    wcls, wdense = [], []
    for (K, Q), cols in sorted(classes.items()):
        dense = 8 * Q >= m_pad and Q >= 64
        rows = bucket(len(cols), 1 if dense else 8)  # a dense table costs rows x K x m: no padding rows
        w_a = np.full((rows, K), F - 1, dtype=np.int32)
        w_e = np.zeros((rows, K), dtype=np.int32)
        w_r = np.full((rows, Q), R - 1, dtype=np.int32)
        for i, j in enumerate(cols):
            w_a[i, :len(writes[j])] = [a for a, _ in writes[j]]
            w_e[i, :len(writes[j])] = [e for _, e in writes[j]]
            w_r[i, :len(pairs_of_col[j])] = pairs_of_col[j]
        # many pairs per entry (a robot's position under every 'holding'): test all atoms' bits
        # at once (elementwise, fused) instead of gathering one bit per pair and writer
        (wdense if dense else wcls).append(dict(a=w_a, e=w_e, r=w_r))
    return wcls, wdense


# --------------------------------------------------------------------------- pack: symbolic part


def _symbolic(lay: _Layout, adders: dict[int, set[int]]) -> dict:
    """The atom arrays: bit-packed masks, precondition lists, (atom, action) pairs, the mutex tables."""
    task, F, m_pad = lay.task, lay.F, lay.m_pad
    add_w, del_w, pre_pos_w, pre_neg_w = (_pad_words(lay, x) for x in (task.add_mask, task.del_mask,
                                                                        task.pre_pos_mask, task.pre_neg_mask))
    Kp = Kp_of(task)
    pre_list = np.full((F, Kp), m_pad - 1, dtype=np.int32)
    for a in task.actions:
        pre_list[a.index, :len(a.pre_pos)] = a.pre_pos
    pair_atom, pair_act, del_atom, del_act = _add_del_pairs(lay)
    goal_atoms = np.full(bucket(len(task.goal_pos) + 1, 8), m_pad - 1, dtype=np.int32)
    goal_atoms[:len(task.goal_pos)] = task.goal_pos
    goal_mask = np.zeros(m_pad, dtype=bool)
    goal_mask[task.goal_pos] = True
    fvalid = np.zeros(F, dtype=bool)
    fvalid[:lay.A] = True
    return {"add_w": add_w, "del_w": del_w, "pre_neg_w": pre_neg_w, "pre_pos_w": pre_pos_w,
            "add_cls": _adder_classes(lay, adders), "live_bits": _live_bits(m_pad), "goal_atoms": goal_atoms,
            "goal_w": _words(goal_mask[None])[0], "pre_list": pre_list, "pair_atom": pair_atom,
            "pair_act": pair_act, "del_atom": del_atom, "del_act": del_act, "fvalid": fvalid}


def _pad_words(lay: _Layout, mask: np.ndarray) -> np.ndarray:
    """(A, m) bool to (F, m_pad / 32) words, without building the padded bool matrix."""
    out = np.zeros((lay.F, lay.m_pad // 8), dtype=np.uint8)
    if lay.A and lay.m:
        packed = np.packbits(mask, axis=-1, bitorder="little")
        out[:lay.A, :packed.shape[1]] = packed
    return out.view("<u4").astype(np.uint32)


def _add_del_pairs(lay: _Layout) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(pair_atom, pair_act, del_atom, del_act)``: the (atom, adder) and (atom, deleter) pairs, sorted.

    A deleter that also adds the atom is left out: its atom may still hold after it.
    """
    F, m_pad, actions = lay.F, lay.m_pad, lay.task.actions
    pairs = sorted((int(f), a.index) for a in actions for f in a.add)
    n_pairs = bucket(len(pairs) + 1, MIN["pairs"])
    pair_atom = np.full(n_pairs, m_pad - 1, dtype=np.int32)
    pair_act = np.full(n_pairs, F - 1, dtype=np.int32)
    if pairs:
        pair_atom[:len(pairs)], pair_act[:len(pairs)] = np.asarray(pairs, dtype=np.int32).T
    dels = sorted((int(f), a.index) for a in actions for f in a.delete if f not in set(a.add.tolist()))
    n_dels = bucket(len(dels) + 1, MIN["pairs"])
    del_atom = np.full(n_dels, m_pad - 1, dtype=np.int32)
    del_act = np.full(n_dels, F - 1, dtype=np.int32)
    if dels:
        del_atom[:len(dels)], del_act[:len(dels)] = np.asarray(dels, dtype=np.int32).T
    return pair_atom, pair_act, del_atom, del_act


def _adder_classes(lay: _Layout, adders: dict[int, set[int]]) -> list[dict[str, np.ndarray]]:
    """The adders of each atom, dense per size class (for OR-ing the rows of the mutex update)."""
    F, m_pad = lay.F, lay.m_pad
    by_count: dict[int, list[int]] = {}
    for q, acts in adders.items():
        by_count.setdefault(bucket(len(acts), 8), []).append(q)
    add_cls = []
    for K, qs in sorted(by_count.items()):
        rows = bucket(len(qs), 8)
        c_p = np.full(rows, m_pad - 1, dtype=np.int32)
        c_a = np.full((rows, K), F - 1, dtype=np.int32)
        for i, q in enumerate(sorted(qs)):
            c_p[i] = q
            c_a[i, :len(adders[q])] = sorted(adders[q])
        add_cls.append(dict(p=c_p, a=c_a))
    return add_cls


def _live_bits(m_pad: int) -> np.ndarray:
    """The bits a mutex row may have: not itself, not the dummy atom; the dummy row has none."""
    W = m_pad // 32
    live_bits = np.full((m_pad, W), 0xFFFFFFFF, dtype=np.uint32)
    rows_ = np.arange(m_pad)
    live_bits[rows_, rows_ // 32] &= ~(np.uint32(1) << (rows_ % 32).astype(np.uint32))
    live_bits[:, W - 1] &= np.uint32(0x7FFFFFFF)
    live_bits[m_pad - 1] = 0
    return live_bits


# --------------------------------------------------------------------------- pack: bounds and task constraints


def _bounds(lay: _Layout) -> dict[str, np.ndarray]:
    """The controls' bounds (the control block) and the state's bounds (padding entries unbounded)."""
    task, n = lay.task, lay.n
    ctrl_lo, ctrl_hi = np.zeros(lay.nc_pad), np.zeros(lay.nc_pad)
    for a in task.actions:
        o = int(lay.ctrl_off[a.index])
        ctrl_lo[o:o + a.n_controls] = a.control_lower
        ctrl_hi[o:o + a.n_controls] = a.control_upper
    var_lo, var_hi = np.full(lay.n_pad, -np.inf), np.full(lay.n_pad, np.inf)
    var_lo[:n], var_hi[:n] = task.state_lower, task.state_upper
    return {"ctrl_lo": ctrl_lo, "ctrl_hi": ctrl_hi, "var_lo": var_lo, "var_hi": var_hi}


def _task_funnels(lay: _Layout) -> tuple[dict | None, dict | None]:
    """Task-level pseudo-funnels over x: 'always' (tightens every level) and the goal test.

    Each is None when there is nothing to test: the kernels skip it at trace
    time (a smaller compilation).
    """
    task, rm = lay.task, lay.rm
    always_cons = [c for u in task.always for reg in u for c in reg]
    acols = sorted(_cols_of(always_cons))
    aspec = FunnelSpec(acols, _union_groups(rm, task.always, []), {c: i for i, c in enumerate(acols)})
    goal_cons = list(task.goal_constraints) + [c for u in task.final for reg in u for c in reg]
    gcols = sorted(_cols_of(goal_cons))
    gspec = FunnelSpec(gcols, [], {c: i for i, c in enumerate(gcols)})
    goal_rows = [row for c in task.goal_constraints for row in rm.rows(c)]
    gspec.groups = ([[goal_rows]] if goal_rows else []) + _union_groups(rm, task.final, [])
    always = _branch_set([aspec], 2, lay.dummy_state) if aspec.groups else None
    goal = _branch_set([gspec], 2, lay.dummy_state) if gspec.groups else None
    return always, goal
