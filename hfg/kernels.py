"""One level of the Hybrid Funnel Graph as whole-array operations, written once for numpy and JAX.

Every function takes the array module ``xp`` (``numpy`` or ``jax.numpy``)
and a small ``ops`` object with the operations whose spelling differs
between the two (``scatter_min/max/add/set``, ``or_reduce``, and ``loop``:
a Python loop for numpy, ``lax.fori_loop`` for JAX so that the propagation
sweeps are compiled once, not unrolled).  :mod:`gtpmip.hfg.levels_numpy` calls
them directly; :mod:`gtpmip.hfg.levels_jax` traces them under ``jax.jit``.
Writing the arithmetic once is what makes the two paths agree *exactly*:
both perform the same IEEE operations in the same order (integer
scatter-adds, min, max, boolean and bit operations are exact in any order).  Floating-point sums over a padded axis
are spelled out term by term (:func:`usum`) instead of ``xp.sum``, whose
reduction order differs between numpy (pairwise) and XLA.

The arrays are those of :mod:`gtpmip.hfg.pack`.  A level's *state* is ``P`` (atoms
that may hold), ``N`` (atoms that may be false), ``M`` (atom mutex matrix),
the box ``lo, hi`` over the state entries, and the atom-conditioned boxes
``Blo, Bhi``: for each relevant pair (atom q, entry j), bounds on ``x_j``
over the states of the level in which q holds.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from .pack import LIN, NORM, SQ


class LevelState(NamedTuple):
    """A level's state (see the module docstring), the argument of :func:`step`.

    A named tuple so that one argument carries the seven arrays: JAX traces a
    named tuple as a pytree of its fields, so it passes through ``jax.jit``
    like the arrays themselves.  Fields are numpy or JAX arrays.
    """

    P: Any  # (m_pad,) bool: atoms that may hold
    N: Any  # (m_pad,) bool: atoms that may be false
    M: Any  # (m_pad, m_pad / 32) uint32: the mutex matrix as packed rows
    lo: Any  # (n_pad,) the level box over the state entries
    hi: Any
    Blo: Any  # (pairs,) the atom-conditioned boxes
    Bhi: Any


STATE = LevelState._fields  # a level's state, in :class:`LevelState`'s field order
SWEEPS = 4  # bound-propagation sweeps per branch: enough for guard <-> region <-> state chains
INF = np.inf


def usum(x):
    """Sum over the last axis in a fixed left-to-right order (identical in numpy and XLA)."""
    acc = x[..., 0]
    for i in range(1, x.shape[-1]):
        acc = acc + x[..., i]
    return acc


def _terms(xp, a, lo, hi):
    """Per-coefficient minima and maxima of ``a_l * x_l`` over ``x_l in [lo_l, hi_l]`` (0 where a_l = 0)."""
    pos, neg = a > 0, a < 0
    tmin = xp.where(pos, a * lo, xp.where(neg, a * hi, 0.0))
    tmax = xp.where(pos, a * hi, xp.where(neg, a * lo, 0.0))
    return tmin, tmax


def _split_inf(xp, t):
    """(finite part, sum of finite parts, number of infinite terms) over the last axis."""
    inf = xp.isinf(t)
    fin = xp.where(inf, 0.0, t)
    return inf, fin, usum(fin), xp.sum(inf, axis=-1)


def _empty(xp, lo, hi):
    return (lo - hi) > 1e-9 * (1.0 + xp.maximum(xp.abs(lo), xp.abs(hi)))


def _sweep(xp, bs, lo, hi):
    """One propagation sweep over every constraint row of a branch set.

    ``lo, hi`` are the branches' boxes (Nb, L); each row reads its branch's
    box.  Returns, per row, the bounds it implies on its branch's slots
    ``(Nr, L)`` and whether its lower bound is already positive on the
    current box (the branch is infeasible).
    """
    a, pconst, kind = bs["coef"], bs["pconst"], bs["pkind"]  # (Nr, P, L), (Nr, P), (Nr, P)
    rb = bs["rbr"]
    tmin, tmax = _terms(xp, a, lo[rb][:, None, :], hi[rb][:, None, :])
    imin, fmin, smin, kmin = _split_inf(xp, tmin)
    imax, fmax, smax, kmax = _split_inf(xp, tmax)
    s_lo = xp.where(kmin > 0, -INF, smin + pconst)  # range of each piece's affine value
    s_hi = xp.where(kmax > 0, INF, smax + pconst)
    is_lin, is_sq, is_norm = kind == LIN, kind == SQ, kind == NORM
    sq_min = xp.where(s_lo > 0, s_lo * s_lo, xp.where(s_hi < 0, s_hi * s_hi, 0.0))
    contrib = xp.where(is_lin, s_lo, xp.where(is_sq, sq_min, 0.0))  # (Nr, P); only LIN can be -inf
    gsq = usum(xp.where(bs["pgrp"], sq_min[:, None, :], 0.0))  # (Nr, G)
    gcontrib = bs["gw"] * xp.sqrt(gsq)
    cinf, cfin, csum, kc = _split_inf(xp, contrib)
    base = bs["cconst"] + csum + usum(gcontrib)  # lower bound of each row, finite part
    bad = (kc == 0) & (base > 0)
    # room left for each piece / norm group once every other term is at its minimum
    room_p = xp.where((kc[:, None] - cinf) > 0, INF, -(base[:, None] - cfin))
    room_g = xp.where(kc[:, None] > 0, INF, -(base[:, None] - gcontrib))
    r_sq = xp.sqrt(xp.maximum(room_p, 0.0))
    gw_pos = bs["gw"] > 0
    r_g = xp.maximum(xp.where(gw_pos, room_g / xp.where(gw_pos, bs["gw"], 1.0), INF), 0.0)
    r_norm = xp.max(xp.where(bs["pgrp"], r_g[..., None], -INF), axis=1)  # (Nr, P)
    p_lo = xp.where(is_lin, -INF, xp.where(is_sq, -r_sq, xp.where(is_norm, -r_norm, -INF)))
    p_hi = xp.where(is_lin, room_p, xp.where(is_sq, r_sq, xp.where(is_norm, r_norm, INF)))
    # each piece's allowed interval, back onto its variables: a_l x_l in [p_lo - m - rest_max, p_hi - m - rest_min]
    rest_max = xp.where((kmax[..., None] - imax) > 0, INF, smax[..., None] - fmax)
    rest_min = xp.where((kmin[..., None] - imin) > 0, -INF, smin[..., None] - fmin)
    low = (p_lo - pconst)[..., None] - rest_max
    high = (p_hi - pconst)[..., None] - rest_min
    safe = xp.where(a == 0, 1.0, a)
    xlo = xp.where(a > 0, low / safe, xp.where(a < 0, high / safe, -INF))
    xhi = xp.where(a > 0, high / safe, xp.where(a < 0, low / safe, INF))
    return xp.max(xlo, axis=1), xp.min(xhi, axis=1), bad


def tighten(xp, ops, bs, flo0, fhi0):
    """Feasibility and tightened boxes of every funnel of a branch set, from its slots' boxes ``flo0, fhi0``.

    Returns ``(flo, fhi, fok, gok)``: per funnel its tightened local box and
    whether it can be met at all (every group has a feasible branch), and
    per group whether it can be met.  Sound: a point of the box meeting a
    funnel's constraints (within ``TOL``) lies in the funnel's returned box.
    An empty input slot (an atom-conditioned box of an atom that cannot
    hold) makes the funnel infeasible; it is replaced by 0 before any
    arithmetic so that no NaN arises.
    """
    void = xp.any(_empty(xp, flo0, fhi0), axis=-1)
    flo0 = xp.where(void[:, None], 0.0, flo0)
    fhi0 = xp.where(void[:, None], 0.0, fhi0)

    def sweep(_, carry):
        lo, hi, ok = carry
        rlo, rhi, rbad = _sweep(xp, bs, lo, hi)
        shape = lo.shape
        nlo = ops.scatter_max(xp.full(shape[0] * shape[1], -INF), bs["ridx"], rlo.reshape(-1)).reshape(shape)
        nhi = ops.scatter_min(xp.full(shape[0] * shape[1], INF), bs["ridx"], rhi.reshape(-1)).reshape(shape)
        bad = ops.scatter_max(xp.zeros(shape[0], dtype=np.int8), bs["rbr"], rbad.astype(np.int8)) > 0
        lo, hi = xp.maximum(lo, nlo), xp.minimum(hi, nhi)
        return lo, hi, ok & ~bad & ~xp.any(_empty(xp, lo, hi), axis=-1)

    # the last sweep's infeasibility test sees the box after SWEEPS - 1 tightenings, and the
    # emptiness test the final box
    bfun = bs["bfun"]
    lo, hi = xp.maximum(flo0[bfun], bs["blo"]), xp.minimum(fhi0[bfun], bs["bhi"])  # single-slot rows
    ok0 = bs["bvalid"] & ~void[bfun] & ~xp.any(_empty(xp, lo, hi), axis=-1)
    lo, hi = xp.where(ok0[:, None], lo, 0.0), xp.where(ok0[:, None], hi, 0.0)
    lo, hi, ok = ops.loop(SWEEPS, sweep, (lo, hi, ok0))
    lo, hi = xp.minimum(lo, hi), xp.maximum(lo, hi)  # an empty-within-rounding slot: keep both ends
    gbr = bs["gbr"]
    okg = ok[gbr]  # (Ng, R)
    glo = xp.min(xp.where(okg[..., None], lo[gbr], INF), axis=1)
    ghi = xp.max(xp.where(okg[..., None], hi[gbr], -INF), axis=1)
    gok = xp.any(okg, axis=1)
    neutral = (xp.arange(gbr.shape[0]) == gbr.shape[0] - 1)
    glo = xp.where(neutral[:, None], -INF, glo)
    ghi = xp.where(neutral[:, None], INF, ghi)
    gok = gok | neutral
    fgrp = bs["fgrp"]
    flo = xp.maximum(xp.max(glo[fgrp], axis=1), flo0)
    fhi = xp.minimum(xp.min(ghi[fgrp], axis=1), fhi0)
    fok = xp.all(gok[fgrp], axis=1) & ~void
    return flo, fhi, fok, gok


def restrict(xp, ops, bs, lo, hi):
    """The box ``lo, hi`` over x tightened by a one-funnel branch set over x (the task's 'always')."""
    cols = bs["fcol"][0]
    flo, fhi, fok, gok = tighten(xp, ops, bs, lo[bs["fcol"]], hi[bs["fcol"]])
    nlo = ops.scatter_max(lo, cols, flo[0])
    nhi = ops.scatter_min(hi, cols, fhi[0])
    ok = fok[0]
    return xp.where(ok, nlo, lo), xp.where(ok, nhi, hi), ok, gok


def restrict_level(xp, ops, pk, lo, hi):
    """A level's box made consistent with the variable bounds and the 'always' constraints.

    Returns ``(lo, hi, ok, group_ok)``: ``ok`` is False when no state of the
    box can meet them (only possible at level 0: later boxes contain it).
    """
    lo, hi = xp.maximum(lo, pk["var_lo"]), xp.minimum(hi, pk["var_hi"])
    empty = xp.any(_empty(xp, lo, hi))
    if pk["always"] is None:
        return lo, hi, ~empty, xp.ones(1, dtype=bool)
    lo, hi, ok, gok = restrict(xp, ops, pk["always"], lo, hi)
    return lo, hi, ok & ~empty, gok


def goal_test(xp, ops, pk, lo, hi):
    """Whether the goal constraints and every 'final' union can be met in the box."""
    if pk["goal"] is None:
        return xp.asarray(True)
    bs = pk["goal"]
    return tighten(xp, ops, bs, lo[bs["fcol"]], hi[bs["fcol"]])[2][0]


def prepare(xp, ops, pk, lo, hi):
    """Level 0 (or a widened probe level): :func:`restrict_level` and :func:`goal_test` in one call."""
    lo, hi, ok, gok = restrict_level(xp, ops, pk, lo, hi)
    return dict(lo=lo, hi=hi, ok=ok, group_ok=gok, goal_ok=goal_test(xp, ops, pk, lo, hi))


def _halving(xp, op, x):
    """Reduce axis 1 (a power of two) by halving: plain elementwise ops, which XLA streams far
    faster on CPU than a reduction over a middle axis (the result is exact: min/max)."""
    while x.shape[1] > 1:
        h = x.shape[1] // 2
        x = op(x[:, :h], x[:, h:])
    return x[:, 0]


def pack_words(xp, mask):
    """Bool (..., m_pad) to uint32 words, bit i of word w = atom 32 w + i (as :func:`gtpmip.hfg.pack._words`)."""
    bits = mask.reshape(mask.shape[:-1] + (-1, 32)).astype(np.uint32) << xp.arange(32, dtype=np.uint32)
    return xp.sum(bits, axis=-1, dtype=np.uint32)  # distinct bits: the sum is the OR, exactly


def bit(xp, words, row, col):
    """Bit ``col`` of row ``row`` of a packed bit matrix (index arrays broadcast)."""
    return ((words[row, col >> 5] >> (col & 31).astype(np.uint32)) & np.uint32(1)) == 1


_DELTA = [(16, 0x0000FFFF), (8, 0x00FF00FF), (4, 0x0F0F0F0F), (2, 0x33333333), (1, 0x55555555)]


def transpose_bits(xp, A):
    """The transpose of a square packed bit matrix (m, m/32): 32x32 blocks by delta swaps.

    Why not unpack, transpose and pack: transposing an (m, m) bool array is
    a cache-hostile strided copy (30 ms at m = 2048 in numpy and XLA alike);
    this touches m^2/32 words a few times, in order.
    """
    m, W = A.shape
    B = A.reshape(W, 32, W).transpose(0, 2, 1)  # (block row, block col, row in block): word = 32 bits
    for j, mask in _DELTA:
        mask = np.uint32(mask)
        C = B.reshape(W, W, 32 // (2 * j), 2, j)
        x, y = C[:, :, :, 0, :], C[:, :, :, 1, :]
        t = ((x >> np.uint32(j)) ^ y) & mask
        B = xp.stack([x ^ (t << np.uint32(j)), y ^ t], axis=3).reshape(W, W, 32)
    return B.transpose(1, 2, 0).reshape(m, W)


def applicable_symbolic(xp, pk, P, N, M):
    """(a) Symbolic applicability of every funnel: preconditions possible (bit-mask words) and pairwise non-mutex."""
    Pw, Nw = pack_words(xp, P), pack_words(xp, N)
    pos_ok = xp.all((pk["pre_pos_w"] & ~Pw[None, :]) == 0, axis=1)
    neg_ok = xp.all((pk["pre_neg_w"] & ~Nw[None, :]) == 0, axis=1)
    pl = pk["pre_list"]
    mutex = xp.zeros(pl.shape[0], dtype=bool)
    for i in range(pl.shape[1]):
        for j in range(i + 1, pl.shape[1]):
            mutex = mutex | bit(xp, M, pl[:, i], pl[:, j])
    return pk["fvalid"] & pos_ok & neg_ok & ~mutex


def step(xp, ops, pk, state: LevelState):
    """Level t -> level t+1 for all funnels at once, from level t's ``state``.

    (a) symbolic applicability, (b) continuous applicability and tightened
    input boxes (the level box intersected with the atom-conditioned boxes
    of the funnel's preconditions, then bound propagation through its guards
    and action-conditioned unions, controls included), (c) each funnel's
    output image, their hull with the idle step's level box, then 'always'
    and the variable bounds; the serial-plan atom mutexes of level t+1, its
    atom-conditioned boxes and its goal test.  ``M`` is the mutex matrix as
    packed rows (m, m/32) of uint32.  Returns a dict (see the end).
    """
    P, N, M, lo, hi, Blo, Bhi = state
    cd = pk["cond"]
    sym = applicable_symbolic(xp, pk, P, N, M)
    bs = pk["funnels"]
    ext_lo = xp.concatenate([lo, pk["ctrl_lo"]])
    ext_hi = xp.concatenate([hi, pk["ctrl_hi"]])
    fin = cd["fin"]  # (F, L, Kp): the conditioned boxes that bound each state slot
    flo0 = xp.maximum(ext_lo[bs["fcol"]], xp.max(Blo[fin], axis=-1))
    fhi0 = xp.minimum(ext_hi[bs["fcol"]], xp.min(Bhi[fin], axis=-1))
    flo, fhi, fok, _ = tighten(xp, ops, bs, flo0, fhi0)
    app = sym & fok

    # (c) output images of the effects over the tightened input box (affine in z)
    flo_s, fhi_s = xp.where(app[:, None], flo, 0.0), xp.where(app[:, None], fhi, 0.0)
    tmin, tmax = _terms(xp, pk["ecoef"], flo_s[:, None, :], fhi_s[:, None, :])
    out_lo = xp.where(pk["efree"], -INF, pk["econst"] + usum(tmin))
    out_hi = xp.where(pk["efree"], INF, pk["econst"] + usum(tmax))
    live = app[:, None] & pk["evalid"]
    tgt = pk["etgt"].reshape(-1)
    hlo = ops.scatter_min(lo, tgt, xp.where(live, out_lo, INF).reshape(-1))
    hhi = ops.scatter_max(hi, tgt, xp.where(live, out_hi, -INF).reshape(-1))
    tlo, thi, _, _ = restrict_level(xp, ops, pk, hlo, hhi)
    lo2, hi2 = xp.minimum(lo, tlo), xp.maximum(hi, thi)  # idle keeps level t: levels only grow

    # atoms and serial-plan mutexes of level t+1, on packed rows
    m = P.shape[0]
    Pw = pack_words(xp, P)
    pl = pk["pre_list"]
    MP = M[pl[:, 0]]  # (F, W): atoms mutex with some precondition
    for i in range(1, pl.shape[1]):
        MP = MP | M[pl[:, i]]
    keep = Pw[None, :] & ~pk["del_w"] & ~pk["pre_neg_w"] & ~MP
    E = xp.where(app[:, None], pk["add_w"] | keep, np.uint32(0))  # atoms that may hold after each funnel
    added = xp.zeros_like(M)  # added[p, q]: some taken funnel adds p, and q may hold after it
    for c in pk["add_cls"]:
        added = ops.scatter_set(added, c["p"], ops.or_reduce(E[c["a"]], 1))
    idle = xp.where(P[:, None], Pw[None, :] & ~M, np.uint32(0))
    nonmutex = idle | added | transpose_bits(xp, added)  # idle, or one action produces both
    adding = app[pk["pair_act"]]  # per (atom, adder) pair: the adder is taken
    dummy = xp.arange(m) == m - 1
    P2 = ops.scatter_max(P, pk["pair_atom"], adding) | dummy
    N2 = ops.scatter_max(N, pk["del_atom"], app[pk["del_act"]]) | dummy
    P2w = pack_words(xp, P2)
    M2 = xp.where(P2[:, None], P2w[None, :] & ~nonmutex, np.uint32(0)) & pk["live_bits"]
    goal_mutex = xp.any((M2[pk["goal_atoms"]] & pk["goal_w"][None, :]) != 0)

    # atom-conditioned boxes of level t+1: B[(q, j)] grows by
    #  - the image of x_j under each taken funnel that writes x_j and after which q may hold,
    #  - the tightened input slot of x_j of each taken funnel that adds q and reads x_j,
    #  - the whole level box of x_j when a taken funnel adds q without reading or writing x_j;
    # a funnel that keeps q and leaves x_j alone leaves x_j in B[(q, j)] (the idle term).
    rq, rj = cd["rq"], cd["rj"]
    Blo2, Bhi2 = _written_boxes(xp, ops, pk, E, out_lo, out_hi, Blo, Bhi)
    f_r, f_a, f_l = cd["f_r"], cd["f_a"], cd["f_l"]
    live_f = app[f_a]
    Blo2 = ops.scatter_min(Blo2, f_r, xp.where(live_f, flo[f_a, f_l], INF))
    Bhi2 = ops.scatter_max(Bhi2, f_r, xp.where(live_f, fhi[f_a, f_l], -INF))
    n_adders = ops.scatter_add(xp.zeros(m, dtype=np.int32), pk["pair_atom"], adding.astype(np.int32))
    n_cover = ops.scatter_add(xp.zeros(Blo.shape[0], dtype=np.int32), cd["c_r"], app[cd["c_a"]].astype(np.int32))
    blind = n_adders[rq] > n_cover
    Blo2 = xp.where(blind, xp.minimum(Blo2, lo[rj]), Blo2)
    Bhi2 = xp.where(blind, xp.maximum(Bhi2, hi[rj]), Bhi2)
    Blo2, Bhi2 = xp.maximum(Blo2, lo2[rj]), xp.minimum(Bhi2, hi2[rj])
    last = xp.arange(Blo.shape[0]) == Blo.shape[0] - 1  # the dummy pair: no information
    Blo2, Bhi2 = xp.where(last, -INF, Blo2), xp.where(last, INF, Bhi2)

    glo, ghi = goal_box(xp, ops, pk, lo2, hi2, Blo2, Bhi2)
    goal_ok = goal_test(xp, ops, pk, glo, ghi)
    return dict(app=app, flo=flo, fhi=fhi, P=P2, N=N2, M=M2, lo=lo2, hi=hi2, Blo=Blo2, Bhi=Bhi2,
                goal_ok=goal_ok, goal_mutex=goal_mutex, glo=glo, ghi=ghi)


def _written_boxes(xp, ops, pk, E, out_lo, out_hi, Blo, Bhi):
    """The conditioned boxes ``Blo, Bhi`` grown by the writers' images (the first term in :func:`step`).

    ``B[(q, j)]`` takes in the image ``out_lo, out_hi`` of ``x_j`` under each
    taken funnel that writes ``x_j`` and after which q may hold (bit q of its
    row of ``E``).  The writer tables come in two layouts (see
    :func:`gtpmip.hfg.pack._writer_classes`): sparse ones test one bit per pair
    and writer, dense ones every atom's bit at once.
    """
    cd = pk["cond"]
    rq = cd["rq"]
    m = 32 * E.shape[1]  # E's rows are packed words over all m_pad atoms
    Blo2, Bhi2 = Blo, Bhi
    for w in cd["w"]:  # per state entry: its writers (n, K) against its pairs (n, Q)
        wa, q = w["a"], rq[w["r"]]
        ok = pk["evalid"][wa, w["e"]][:, None, :] & bit(xp, E, wa[:, None, :], q[:, :, None])  # (n, Q, K)
        img_lo, img_hi = out_lo[wa, w["e"]][:, None, :], out_hi[wa, w["e"]][:, None, :]
        Blo2 = ops.scatter_min(Blo2, w["r"].reshape(-1), xp.min(xp.where(ok, img_lo, INF), axis=2).reshape(-1))
        Bhi2 = ops.scatter_max(Bhi2, w["r"].reshape(-1), xp.max(xp.where(ok, img_hi, -INF), axis=2).reshape(-1))
    shifts = xp.arange(32, dtype=np.uint32)
    for w in cd["wd"]:  # the same, over every atom's bit, then the pairs' atoms picked out
        wa, q = w["a"], rq[w["r"]]
        n = wa.shape[0]
        bits = ((E[wa][..., None] >> shifts) & np.uint32(1)) == 1  # (n, K, W, 32)
        ok = bits & pk["evalid"][wa, w["e"]][..., None, None]
        img_lo, img_hi = out_lo[wa, w["e"]][..., None, None], out_hi[wa, w["e"]][..., None, None]
        best_lo = _halving(xp, xp.minimum, xp.where(ok, img_lo, INF)).reshape(n, m)
        best_hi = _halving(xp, xp.maximum, xp.where(ok, img_hi, -INF)).reshape(n, m)
        best_lo = xp.take_along_axis(best_lo, q, axis=1)
        best_hi = xp.take_along_axis(best_hi, q, axis=1)
        Blo2 = ops.scatter_min(Blo2, w["r"].reshape(-1), best_lo.reshape(-1))
        Bhi2 = ops.scatter_max(Bhi2, w["r"].reshape(-1), best_hi.reshape(-1))
    return Blo2, Bhi2


def goal_box(xp, ops, pk, lo, hi, Blo, Bhi):
    """The level box narrowed to the states where every goal atom holds (their conditioned boxes)."""
    g = pk["cond"]["goal"]
    rj = pk["cond"]["rj"][g]
    return ops.scatter_max(lo, rj, Blo[g]), ops.scatter_min(hi, rj, Bhi[g])
