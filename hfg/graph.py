"""The Hybrid Funnel Graph: reachable atoms, mutexes and continuous bounds per level.

``build_graph(task)`` expands levels from the initial state until the goal
can first hold (the MICP's first horizon), the graph levels off, or
``max_levels``.  Each level is one call of :func:`gtpmip.hfg.kernels.step` (numpy
or one ``jax.jit`` call, see :mod:`gtpmip.hfg.levels_jax`), which does for all
funnels at once: symbolic applicability (bit-mask words), continuous
applicability with tightened input and control boxes (bound propagation
through the guards and action-conditioned unions), the output images, the
next box (hull with the idle step), and the serial-plan mutexes.  See
``docs/graph.md`` for the semantics and why the region is one box per level.

Semantics (sequential plans): a step takes at most one real action or is
idle, so every level contains the previous one, and two atoms are non-mutex
at ``t+1`` exactly when idling or a single applicable action can produce a
state with both.  Everything is a sound over-approximation: an action a plan
can take at step ``t`` is in ``level(t).actions``, its state lies in the
level's bounds and its controls in ``control_lower/upper``, and two atoms a
plan has together at ``t`` are not in ``atom_mutex``.
"""

from __future__ import annotations

import copy
import threading
import time
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from gtpmip.logs import logger

from .ground import GroundTask
from .intervals import IntervalForm
from .kernels import STATE
from .pack import TOL, Packed, pack

log = logger(__name__)

PROBE_ITERATIONS = 64  # widening steps before the unsolvability probe gives up


@dataclass
class Level:
    """What the encoder needs of level ``t`` (the state ``x_t``) and of step ``t`` (``t -> t+1``).

    ``atoms``: may hold at ``t``; ``atoms_false``: may be false at ``t``;
    ``lower/upper``: bounds on ``x_t``; ``actions``: ground actions that may
    be taken in step ``t``, with their controls' tightened bounds
    ``control_lower/upper[a]``; ``atom_mutex``: pairs ``(i < j)`` of atoms
    that never hold together at ``t``.  Mutexes are kept as packed bits and
    the per-action dicts are built on first use: at a thousand boxes a level
    has about a million mutex pairs and three thousand actions.
    """

    t: int
    atoms: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    actions: np.ndarray
    atoms_false: np.ndarray
    goal_possible: bool
    mutex_words: np.ndarray = field(repr=False)  # (n_atoms, words): bit q of row p = (p, q) mutex
    ctrl_lo: np.ndarray = field(repr=False)  # (len(actions), max controls)
    ctrl_hi: np.ndarray = field(repr=False)
    n_ctrl: np.ndarray = field(repr=False)

    def mutex_matrix(self) -> np.ndarray:
        """The symmetric bool matrix (n_atoms, n_atoms) of atom mutexes."""
        return _unpack(self.mutex_words, len(self.atoms))

    @cached_property
    def atom_mutex(self) -> np.ndarray:
        """(k, 2) int64 pairs ``i < j`` of atoms mutex at this level."""
        return np.argwhere(np.triu(self.mutex_matrix(), 1)).astype(np.int64).reshape(-1, 2)

    @cached_property
    def control_lower(self) -> dict[int, np.ndarray]:
        return {int(a): self.ctrl_lo[k, :self.n_ctrl[k]].copy() for k, a in enumerate(self.actions)}

    @cached_property
    def control_upper(self) -> dict[int, np.ndarray]:
        return {int(a): self.ctrl_hi[k, :self.n_ctrl[k]].copy() for k, a in enumerate(self.actions)}

    def same_as(self, other: "Level") -> bool:
        """Identical content (``t`` aside): what the JAX-vs-numpy tests compare."""
        return (np.array_equal(self.atoms, other.atoms) and np.array_equal(self.atoms_false, other.atoms_false)
                and np.array_equal(self.lower, other.lower) and np.array_equal(self.upper, other.upper)
                and np.array_equal(self.actions, other.actions)
                and np.array_equal(self.mutex_words, other.mutex_words)
                and np.array_equal(self.ctrl_lo, other.ctrl_lo) and np.array_equal(self.ctrl_hi, other.ctrl_hi)
                and self.goal_possible == other.goal_possible)


def _unpack(words: np.ndarray, m: int) -> np.ndarray:
    """Packed mutex rows (uint32 words, bit i of word w = column 32 w + i) to a bool matrix."""
    bits = np.unpackbits(np.ascontiguousarray(words).view(np.uint8), axis=1, bitorder="little")
    return bits[:, :m].astype(bool)


def _make_engine(packed: Packed, backend: str):
    if backend == "jax":
        from .levels_jax import JaxEngine

        return JaxEngine(packed)
    if backend == "numpy":
        from .levels_numpy import NumpyEngine

        return NumpyEngine(packed)
    raise ValueError(f"unknown graph backend '{backend}' (use 'jax' or 'numpy')")


def _same(a: dict, b: dict) -> bool:
    return all(np.array_equal(a[k], b[k]) for k in STATE)


def _same_discrete(a: dict, b: dict) -> bool:
    return all(np.array_equal(a[k], b[k]) for k in ("P", "N", "M"))


class HybridFunnelGraph:
    """Levels of a task's graph, built by :func:`build_graph`; :meth:`level` extends it on demand."""

    def __init__(self, task: GroundTask, backend: str = "jax"):
        self.task = task
        self.backend = backend
        self.levels: list[Level] = []
        self.first_goal_level: int | None = None
        self.unsolvable_reason: str | None = None
        self.at_level_limit = False  # stopped at max_levels: the reason says why, but nothing is proven
        self.leveled_off_at: int | None = None
        self.seconds = 0.0
        t0 = time.perf_counter()
        self.packed = pack(task)
        self.pack_seconds = time.perf_counter() - t0  # part of ``seconds``: arrays made once per task
        self._engine = _make_engine(self.packed, backend)
        self._pending: tuple[dict, object] | None = None  # host and engine state of the next level
        self._prev_app: np.ndarray | None = None
        self._plateau = 0
        self._probed = False
        self._growing = threading.Lock()  # models of one solve may be built in two threads at once
        self._past: dict[int, Level] = {}  # levels past the fixed point, each made once (:meth:`level`)

    # ------------------------------------------------------------------ building
    def _initial(self) -> tuple[dict, np.ndarray, np.ndarray]:
        task, pk = self.task, self.packed
        n, m = task.n_state, len(task.atoms)
        lo, hi = np.zeros(pk.n_pad), np.zeros(pk.n_pad)
        known = ~np.isnan(task.init_state)
        lo[:n] = np.where(known, task.init_state, -np.inf)
        hi[:n] = np.where(known, task.init_state, np.inf)
        P = np.zeros(pk.m_pad, dtype=bool)
        P[:m] = task.init_atoms
        P[-1] = True
        N = ~P
        N[-1] = True
        M = np.zeros((pk.m_pad, pk.m_pad // 32), dtype=np.uint32)
        return dict(P=P, N=N, M=M, goal_mutex=np.bool_(False)), lo, hi

    def _build(self, max_levels: int) -> None:
        host, lo, hi = self._initial()
        prep = self._engine.prepare(lo, hi)
        if not bool(prep["ok"]):
            self.unsolvable_reason = self._initial_reason(prep, lo, hi)
            host.update(lo=lo, hi=hi, goal_ok=np.bool_(False))
            self.levels.append(self._level(0, host, None))
            self.leveled_off_at = 0
            log.info("graph: %s", self.unsolvable_reason)
            return
        host.update(lo=prep["lo"], hi=prep["hi"], goal_ok=prep["goal_ok"])
        host["Blo"], host["Bhi"] = self._initial_conditioned(host)
        self._advance(host, self._engine.state(*[host[k] for k in STATE]), max_levels, search=True)

    def _initial_conditioned(self, host: dict) -> tuple[np.ndarray, np.ndarray]:
        """Level 0's atom-conditioned boxes: the level box where the atom holds initially, else empty."""
        cd = self.packed.arrays["cond"]
        rq, rj = cd["rq"], cd["rj"]
        holds = host["P"][rq]
        Blo = np.where(holds, host["lo"][rj], np.inf)
        Bhi = np.where(holds, host["hi"][rj], -np.inf)
        Blo[-1], Bhi[-1] = -np.inf, np.inf
        return Blo, Bhi

    def _advance(self, host: dict, state, until: int, search: bool) -> None:
        """Store levels ``len(levels)`` .. ``until`` (fewer when the goal, a fixed point or a proof stops it)."""
        while True:
            t = len(self.levels)
            out, nxt_state = self._engine.step(state)
            self.levels.append(self._level(t, host, out))
            nxt = {k: out[k] for k in STATE + ("goal_ok", "goal_mutex", "glo", "ghi")}
            self._pending = (nxt, nxt_state)
            if search and self._goal_met(host):
                self.first_goal_level = t
                log.info("graph: goal level %d (%d funnels)", t, len(self.levels[-1].actions))
                return
            if _same(host, nxt):
                self.leveled_off_at = t
                self._pending = None
                if search:
                    why = self._diagnose(host)
                    self.unsolvable_reason = f"the graph levelled off at level {t} and {why}"
                    log.info("graph: unsolvable: %s", self.unsolvable_reason)
                return
            if search:
                app = out["app"]
                if _same_discrete(host, nxt) and self._prev_app is not None and np.array_equal(app, self._prev_app):
                    self._plateau += 1
                else:
                    self._plateau, self._probed = 0, False
                self._prev_app = app
                if self._plateau >= 2 and not self._probed:
                    self._probed = True
                    why = self._probe(nxt)
                    if why is not None:
                        self.unsolvable_reason = (f"nothing new symbolically since level {t - 1} and, even with "
                                                  f"every growing bound widened to infinity, {why}")
                        log.info("graph: unsolvable: %s", self.unsolvable_reason)
                        return
            if t >= until:
                if search:
                    why = self._diagnose(nxt) or "the goal is not met"
                    self.at_level_limit = True
                    self.unsolvable_reason = (f"no goal level within max_levels={until} (not proven "
                                              f"unsolvable): at level {t + 1} {why}; a larger max_levels "
                                              f"(--max-levels) searches further")
                    log.info("graph: %s", self.unsolvable_reason)
                return
            host, state = nxt, nxt_state
            log.debug("graph: level %d: %d atoms, %d funnels", t, int(host["P"].sum()) - 1,
                      len(self.levels[-1].actions))

    def _level(self, t: int, host: dict, out: dict | None) -> Level:
        pk, n, m = self.packed, self.packed.n, self.packed.m
        if out is None:
            acts = np.zeros(0, dtype=np.int64)
            clo = chi = np.zeros((0, pk.ctrl_slot.shape[1]))
        else:
            acts = np.flatnonzero(out["app"][:pk.F]).astype(np.int64)
            slots = pk.ctrl_slot[acts]
            idx = np.maximum(slots, 0)
            clo = np.take_along_axis(out["flo"][acts], idx, axis=1)
            chi = np.take_along_axis(out["fhi"][acts], idx, axis=1)
            clo, chi = np.where(slots >= 0, clo, 0.0), np.where(slots >= 0, chi, 0.0)
        return Level(t, host["P"][:m].copy(), host["lo"][:n].copy(), host["hi"][:n].copy(), acts,
                     host["N"][:m].copy(), bool(self._goal_met(host)), host["M"][:m].copy(),
                     clo, chi, pk.n_controls[acts])

    # ------------------------------------------------------------------ goal test and reasons
    def _goal_met(self, host: dict) -> bool:
        task = self.task
        gp, gn = task.goal_pos, task.goal_neg
        if not (host["P"][gp].all() and host["N"][gn].all()):
            return False
        return bool(host["goal_ok"]) and not bool(host["goal_mutex"])

    def _diagnose(self, host: dict) -> str | None:
        """Why the goal cannot hold at this level (None when it can)."""
        task = self.task
        name = task.atom_name
        P, N = host["P"], host["N"]
        missing = [name(int(i)) for i in task.goal_pos if not P[i]]
        if missing:
            return f"the goal atom{'s' if len(missing) > 1 else ''} {', '.join(missing)} never hold{'' if len(missing) > 1 else 's'}"
        never_false = [name(int(i)) for i in task.goal_neg if not N[i]]
        if never_false:
            return f"the goal (not {never_false[0]}) never holds: the atom is never deleted"
        gp = [int(i) for i in task.goal_pos]
        M = _unpack(host["M"], len(P)) if len(gp) > 1 else None
        for a in range(len(gp)):
            for b in range(a + 1, len(gp)):
                if M[gp[a], gp[b]]:
                    return f"the goal atoms {name(gp[a])} and {name(gp[b])} are mutex (never true together)"
        if bool(host["goal_ok"]):
            return None
        n = task.n_state
        lo, hi = host.get("glo", host["lo"])[:n], host.get("ghi", host["hi"])[:n]
        for gc in task.goal_constraints:
            vmin, vmax = IntervalForm.of(gc.lowered).range(lo, hi)
            slack = TOL * max(1.0, abs(gc.lowered.const))
            if vmin > slack or (gc.sense == "==" and vmax < -slack):
                where = ", ".join(f"{task.state_names[c]} in [{lo[c]:.4g}, {hi[c]:.4g}]" for c in gc.lowered.cols)
                return f"the goal value '{gc.text}' is never reached ({where})"
        return "the goal constraints cannot be met together in the reachable region"

    def _initial_reason(self, prep: dict, lo: np.ndarray, hi: np.ndarray) -> str:
        task, n = self.task, self.task.n_state
        for i in range(n):
            v = task.init_state[i]
            if not np.isnan(v) and not (task.state_lower[i] - TOL <= v <= task.state_upper[i] + TOL):
                return (f"the initial value {task.state_names[i]} = {v:g} is outside its bounds "
                        f"[{task.state_lower[i]:g}, {task.state_upper[i]:g}]")
        for u, ok in zip(task.always, prep["group_ok"]):
            if not ok:
                text = " or ".join(" and ".join(c.text for c in reg) for reg in u)
                return f"the initial state violates the task constraint '{text}', which must hold at every level"
        return "the initial state violates the task's constraints"

    def _probe(self, host: dict) -> str | None:
        """Widen every growing bound to infinity until a fixed point over-approximating all later levels.

        The symbolic part is finite, so it settles; each bound widens at most
        once.  If the goal fails at that fixed point it fails at every level.
        Returns the reason, or None (the goal may become reachable, or the
        probe did not settle).
        """
        cur = dict(host)
        for _ in range(PROBE_ITERATIONS):
            out, _ = self._engine.step(self._engine.state(*[cur[k] for k in STATE]))
            new = dict(P=out["P"], N=out["N"], M=out["M"], goal_mutex=out["goal_mutex"])
            for key in ("lo", "Blo"):
                new[key] = np.where(out[key] < cur[key], -np.inf, out[key])
            for key in ("hi", "Bhi"):
                new[key] = np.where(out[key] > cur[key], np.inf, out[key])
            prep = self._engine.prepare(new["lo"], new["hi"])
            new.update(lo=prep["lo"], hi=prep["hi"], goal_ok=out["goal_ok"] | prep["goal_ok"])
            if _same(new, cur):
                return None if self._goal_met(new) else self._diagnose(new)
            cur = new
        log.debug("graph: the unsolvability probe did not settle in %d steps", PROBE_ITERATIONS)
        return None

    # ------------------------------------------------------------------ access
    def level(self, t: int) -> Level:
        """Level ``t``, built on demand; past a fixed point, the fixed point (with ``t`` set)."""
        if t < 0:
            raise IndexError(f"level {t}: levels start at 0")
        if t < len(self.levels):
            return self.levels[t]
        with self._growing:  # one thread extends the levels; another asking meanwhile waits for them
            while t >= len(self.levels) and self.leveled_off_at is None:
                assert self._pending is not None
                host, state = self._pending
                t0 = time.perf_counter()
                self._advance(host, state, t, search=False)
                self.seconds += time.perf_counter() - t0
        if t < len(self.levels):
            return self.levels[t]
        past = self._past.get(t)
        if past is None:
            # a shallow copy: the fixed point's arrays and whatever it has cached (its controls' bounds
            # by action, its mutex pairs).  A fresh Level each call made every model compute those
            # again for every level past the fixed point: 30 boxes of task 2, 47,000 times in 150 s
            past = copy.copy(self.levels[self.leveled_off_at])
            past.t = t
            self._past[t] = past
        return past

    def summary(self) -> str:
        """A table of the levels: atoms, funnels (actions of the step), mutex pairs, bounded entries."""
        task = self.task
        out = [f"Hybrid Funnel Graph of '{task.problem.name}' ({self.backend}): {len(self.levels)} level(s), "
               f"{len(task.atoms)} atoms, {len(task.actions)} funnels, {task.n_state} state entries, "
               f"built in {self.seconds:.3f} s"]
        if self.first_goal_level is not None:
            out.append(f"first goal level: {self.first_goal_level}")
        if self.leveled_off_at is not None:
            out.append(f"levelled off at: {self.leveled_off_at}")
        if self.unsolvable_reason:
            out.append(f"{'stopped' if self.at_level_limit else 'unsolvable'}: {self.unsolvable_reason}")
        out.append("")
        out.append("|   t | atoms | funnels | mutex pairs | finite entries | widest entry |")
        out.append("|----:|------:|--------:|------------:|---------------:|-------------:|")
        for lv in self.levels:
            finite = np.isfinite(lv.lower) & np.isfinite(lv.upper)
            width = (lv.upper - lv.lower)[finite]
            pairs = int(np.unpackbits(lv.mutex_words.view(np.uint8)).sum()) // 2
            out.append(f"| {lv.t:3d} | {int(lv.atoms.sum()):5d} | {len(lv.actions):7d} | {pairs:11d} | "
                       f"{int(finite.sum()):6d} / {len(finite):<5d} | "
                       f"{(width.max() if len(width) else 0.0):12.4g} |")
        return "\n".join(out)

    def points(self) -> list[tuple[str, int, int]]:
        """The task's 2-D points (name, x column, y column): shape-2 variables, or HPD ``x*``/``y*`` pairs."""
        task = self.task
        pts: list[tuple[str, int, int]] = []
        by_key: dict[tuple, dict[int, int]] = {}
        for i, s in enumerate(task.state_syms):
            if s.size == 2:
                by_key.setdefault((s.name, s.args), {})[s.index] = i
        for (name, args), d in by_key.items():
            if len(d) == 2:
                pts.append((name + (f"({','.join(map(str, args))})" if args else ""), d[0], d[1]))
        index = {(s.name, s.args): i for i, s in enumerate(task.state_syms) if s.size == 1}
        for (name, args), i in index.items():
            if name.startswith("x") and ("y" + name[1:], args) in index:
                label = ",".join(map(str, args)) if args and name == "x" else \
                    (name[1:] or "x") + (f"({','.join(map(str, args))})" if args else "")
                pts.append((label, i, index[("y" + name[1:], args)]))
        if not pts and task.n_state == 2:
            pts.append((f"{task.state_names[0]}, {task.state_names[1]}", 0, 1))
        return pts

    def plot(self, path: str) -> None:
        """The reachable box of every 2-D point per level (colour = level), saved as PNG."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.patches import Rectangle

        pts = self.points()
        if not pts:
            raise ValueError(f"'{self.task.problem.name}' has no 2-D positions to plot")
        init = self.task.init_state
        finite = np.concatenate([v[np.isfinite(v)] for lv in self.levels for v in (lv.lower, lv.upper)] +
                                [init[np.isfinite(init)], np.zeros(1)])
        span_lo, span_hi = float(finite.min()) - 1.0, float(finite.max()) + 1.0
        main, others = pts[0], pts[1:]
        fig, axes = plt.subplots(1, 2 if others else 1, figsize=(12 if others else 6, 6), squeeze=False)
        cmap = plt.get_cmap("viridis")
        T = max(len(self.levels) - 1, 1)
        panels = [(axes[0, 0], [main], f"{main[0]}: reachable box per level")]
        if others:
            panels.append((axes[0, 1], others, "objects: reachable boxes per level"))
        for ax, group, title in panels:
            for lv in reversed(self.levels):
                for _, cx, cy in group:
                    x0, x1 = np.clip([lv.lower[cx], lv.upper[cx]], span_lo, span_hi)
                    y0, y1 = np.clip([lv.lower[cy], lv.upper[cy]], span_lo, span_hi)
                    ax.add_patch(Rectangle((x0, y0), max(x1 - x0, 1e-3), max(y1 - y0, 1e-3), fill=False,
                                           edgecolor=cmap(lv.t / T), linewidth=1.2))
            for label, cx, cy in group:
                if np.isfinite(init[cx]) and np.isfinite(init[cy]):
                    ax.plot(init[cx], init[cy], "k.", markersize=6)
                    if len(group) <= 40:
                        ax.annotate(label, (init[cx], init[cy]), fontsize=7)
            ax.set_xlim(span_lo, span_hi)
            ax.set_ylim(span_lo, span_hi)
            ax.set_aspect("equal")
            ax.set_title(title)
        sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, T))
        fig.colorbar(sm, ax=axes.ravel().tolist(), label="level")
        fig.suptitle(f"{self.task.problem.name}: Hybrid Funnel Graph, {len(self.levels)} levels")
        fig.savefig(path, dpi=110)
        plt.close(fig)


def build_graph(task: GroundTask, max_levels: int = 200, backend: str = "jax") -> HybridFunnelGraph:
    """Expand the graph of ``task`` up to its first goal level (see the module docstring).

    Stops at the first level where every goal atom may hold, they are
    pairwise non-mutex and the continuous goal meets the level's box; or at
    a fixed point, or when the symbolic part has stopped changing and a
    widened probe proves the goal unreachable (``unsolvable_reason`` says
    which goal atom or value is never reached); or at ``max_levels``.
    """
    t0 = time.perf_counter()
    graph = HybridFunnelGraph(task, backend)
    graph._build(max_levels)
    graph.seconds = time.perf_counter() - t0
    return graph
