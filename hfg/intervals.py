"""Interval arithmetic on lowered expressions: ranges over a box, and box tightening.

A convex quadratic is split once into squares of affine forms (completing the
square with the linear part that lies in the range of its PSD part)::

    g(x) = sum_k (V[k] @ x + m[k])**2 + n @ x + c + sum_j w_j * ||A_j x + c_j||

(the squares from a Cholesky factorisation with diagonal pivoting, which keeps
decoupled squares apart, see :func:`_square_rows`) so that its range over a
box is computed term by term without the dependency problem of naive
interval products: for the warehouse's disc
guard ``(xr - xo)^2 + (yr - yo)^2 <= r^2`` the squares are exactly
``(xr - xo)^2`` and ``(yr - yo)^2`` and the bounds are tight.  The same
split turns ``g <= 0`` into linear two-sided cuts ``|V[k] @ x + m[k]| <= sqrt(R_k)``
that interval propagation uses to tighten a box (the graph's control and
state bounds, the MICP's big-M constants).

Every function here works on *global* vectors ``lo, hi`` indexed by the
form's ``cols``; this is the numpy reference that ``hfg`` vectorises.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gtpmip.dsl.expr import Lowered


@dataclass
class IntervalForm:
    cols: np.ndarray
    V: np.ndarray  # (r, k) square terms
    m: np.ndarray  # (r,)
    n: np.ndarray  # (k,) linear part outside the quadratic's range
    c: float
    norms: tuple[tuple[float, np.ndarray, np.ndarray], ...]
    concave: bool  # the quadratic part is not PSD: ranges fall back to naive products
    quad: np.ndarray  # (k, k), used only when concave

    @staticmethod
    def of(low: Lowered) -> "IntervalForm":
        k = len(low.cols)
        Q = low.quad
        if k and np.any(Q):
            scale = max(1.0, float(np.abs(Q).max()))
            if np.linalg.eigvalsh(Q).min() < -1e-9 * scale:
                return IntervalForm(low.cols, np.zeros((0, k)), np.zeros(0), low.lin.copy(), low.const,
                                    low.norms, True, Q)
            V = _square_rows(Q, scale)
            # complete the square: lin = 2 V' m + n with n outside the range of Q
            m = np.linalg.lstsq(2.0 * V.T, low.lin, rcond=None)[0] if len(V) else np.zeros(0)
            n = low.lin - 2.0 * V.T @ m
            c = low.const - float(m @ m)
        else:
            V, m, n, c = np.zeros((0, k)), np.zeros(0), low.lin.copy(), low.const
        n[np.abs(n) < 1e-12] = 0.0
        return IntervalForm(low.cols, V, m, n, c, low.norms, False, np.zeros((k, k)))

    # ---- ranges
    def range(self, lo: np.ndarray, hi: np.ndarray) -> tuple[float, float]:
        """A sound enclosure ``[min, max]`` of the expression over the box ``[lo, hi]``."""
        l, h = lo[self.cols], hi[self.cols]
        vmin, vmax = self.c, self.c
        a, b = affine_range(self.n, 0.0, l, h)
        vmin, vmax = vmin + a, vmax + b
        for row, mk in zip(self.V, self.m):
            s_lo, s_hi = affine_range(row, mk, l, h)
            q_lo, q_hi = _square_range(s_lo, s_hi)
            vmin, vmax = vmin + q_lo, vmax + q_hi
        if self.concave:
            q_lo, q_hi = _quad_range(self.quad, l, h)
            vmin, vmax = vmin + q_lo, vmax + q_hi
        for w, A, c0 in self.norms:
            n_lo, n_hi = _norm_range(A, c0, l, h)
            vmin, vmax = (vmin + w * n_lo, vmax + w * n_hi) if w >= 0 else (vmin + w * n_hi, vmax + w * n_lo)
        return vmin, vmax

    def linear_cuts(self, lo: np.ndarray, hi: np.ndarray) -> list[tuple[np.ndarray, float, float]] | None:
        """Linear consequences ``lb <= a @ x[cols] <= ub`` of ``expr <= 0`` on the box; None if infeasible."""
        if self.concave:
            return []
        l, h = lo[self.cols], hi[self.cols]
        sq = [(affine_range(row, mk, l, h)) for row, mk in zip(self.V, self.m)]
        sq_min = [_square_range(a, b)[0] for a, b in sq]
        n_lo, _ = affine_range(self.n, 0.0, l, h)
        norm_min = 0.0
        for w, A, c0 in self.norms:
            norm_min += w * _norm_range(A, c0, l, h)[0] if w >= 0 else w * _norm_range(A, c0, l, h)[1]
        base = self.c + n_lo + sum(sq_min) + norm_min
        if base > 1e-9 * max(1.0, abs(self.c)):
            return None
        cuts = []
        for k, (row, mk) in enumerate(zip(self.V, self.m)):
            room = -(base - sq_min[k])
            r = np.sqrt(max(room, 0.0))
            cuts.append((row, -mk - r, -mk + r))
        if np.any(self.n):
            cuts.append((self.n, -np.inf, -(base - n_lo)))
        for w, A, c0 in self.norms:
            if w > 0:
                room = -(base - w * _norm_range(A, c0, l, h)[0]) / w
                r = max(room, 0.0)
                for row, ck in zip(A, c0):
                    cuts.append((row, -ck - r, -ck + r))
        return cuts


def _square_rows(Q: np.ndarray, scale: float) -> np.ndarray:
    """Rows ``V`` with ``V.T @ V == Q`` for a PSD ``Q``: Cholesky with diagonal pivoting.

    Why not the eigen-decomposition: a repeated eigenvalue (the disc guard
    ``(xr - xg)^2 + (yr - yg)^2`` has one) lets ``eigh`` return any rotation of
    its eigenvectors, mixing the two squares into ``(a (xr - xg) + b (yr - yg))^2``
    terms whose interval ranges, and the linear cuts derived from them, are much
    looser.  Pivoted Cholesky keeps the sparsity of a sum of decoupled squares
    exactly (each pivot row is one of the original squares) and is deterministic.
    """
    S = np.array(Q, dtype=float)
    rows = []
    for _ in range(len(S)):
        d = np.diag(S)
        i = int(np.argmax(d))
        if d[i] <= 1e-12 * scale:
            break
        row = S[:, i] / np.sqrt(d[i])
        rows.append(row)
        S = S - np.outer(row, row)
    return np.asarray(rows, dtype=float).reshape(-1, len(S))


def affine_range(a: np.ndarray, c: float, l: np.ndarray, h: np.ndarray) -> tuple[float, float]:
    with np.errstate(invalid="ignore"):
        lo_terms = np.where(a > 0, a * l, np.where(a < 0, a * h, 0.0))
        hi_terms = np.where(a > 0, a * h, np.where(a < 0, a * l, 0.0))
    return c + float(lo_terms.sum()), c + float(hi_terms.sum())


def _square_range(a: float, b: float) -> tuple[float, float]:
    if a <= 0.0 <= b:
        return 0.0, max(a * a, b * b)
    return min(a * a, b * b), max(a * a, b * b)


def _norm_range(A: np.ndarray, c0: np.ndarray, l: np.ndarray, h: np.ndarray) -> tuple[float, float]:
    lo2, hi2 = 0.0, 0.0
    for row, ck in zip(A, c0):
        a, b = affine_range(row, ck, l, h)
        s_lo, s_hi = _square_range(a, b)
        lo2, hi2 = lo2 + s_lo, hi2 + s_hi
    return float(np.sqrt(lo2)), float(np.sqrt(hi2))


def _quad_range(Q: np.ndarray, l: np.ndarray, h: np.ndarray) -> tuple[float, float]:
    lo_sum, hi_sum = 0.0, 0.0
    for i in range(len(l)):
        for j in range(len(l)):
            if Q[i, j]:
                if i == j:
                    a, b = _square_range(l[i], h[i])
                else:
                    p = [l[i] * l[j], l[i] * h[j], h[i] * l[j], h[i] * h[j]]
                    a, b = min(p), max(p)
                v = sorted((Q[i, j] * a, Q[i, j] * b))
                lo_sum, hi_sum = lo_sum + v[0], hi_sum + v[1]
    return lo_sum, hi_sum


def propagate(cuts: list[tuple[np.ndarray, np.ndarray, float, float]], lo: np.ndarray, hi: np.ndarray,
              sweeps: int = 3) -> tuple[np.ndarray, np.ndarray] | None:
    """Tighten ``[lo, hi]`` with linear cuts ``(cols, a, lb, ub)``: ``lb <= a @ x[cols] <= ub``.

    Classic bound propagation; returns None when the box becomes empty.
    """
    lo, hi = lo.astype(float).copy(), hi.astype(float).copy()
    for _ in range(sweeps):
        changed = False
        for cols, a, lb, ub in cuts:
            l, h = lo[cols], hi[cols]
            with np.errstate(invalid="ignore"):
                tmin = np.where(a > 0, a * l, np.where(a < 0, a * h, 0.0))
                tmax = np.where(a > 0, a * h, np.where(a < 0, a * l, 0.0))
            smin, smax = tmin.sum(), tmax.sum()
            for i in np.flatnonzero(a):
                rest_min = smin - tmin[i] if np.isfinite(tmin[i]) else _sum_without(tmin, i)
                rest_max = smax - tmax[i] if np.isfinite(tmax[i]) else _sum_without(tmax, i)
                low_i, high_i = lb - rest_max, ub - rest_min  # a_i x_i in [low_i, high_i]
                if a[i] > 0:
                    nl, nh = low_i / a[i], high_i / a[i]
                else:
                    nl, nh = high_i / a[i], low_i / a[i]
                c = cols[i]
                if np.isfinite(nl) and nl > lo[c] + 1e-12:
                    lo[c], changed = nl, True
                if np.isfinite(nh) and nh < hi[c] - 1e-12:
                    hi[c], changed = nh, True
                if lo[c] > hi[c] + 1e-9:
                    return None
                if lo[c] > hi[c]:
                    lo[c] = hi[c] = (lo[c] + hi[c]) / 2
        if not changed:
            break
    return lo, hi


def _sum_without(t: np.ndarray, i: int) -> float:
    return float(np.delete(t, i).sum())
