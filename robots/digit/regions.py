"""Stance regions fitted from the whole-body IK: where may Digit stand to pinch an object?

For an object at height ``z`` the region is a polytope ``A r <= b`` in the
robot-relative coordinates ``r = (u, v, phi)``: ``(u, v)`` is the object's
offset from the stance in the stance frame (u forward, v to the left) and
``phi`` the grasp angle relative to the stance yaw.  It is the same for every
stance yaw, so one fit serves every approach direction: for yaw ``psi`` the
world constraint is affine in the robot position, the object position and
the grasp angle (:meth:`Region.world_rows`), which is what the planner's
pick and place guards need.

Fitting (:func:`fit_region`): IK on random samples in a box of ``r``; a
polytope with fixed facet normals (the 26 directions of a cube's faces,
edges and corners, in box-scaled coordinates) starts as the tightest one
around the successes, and each failed sample inside it (or closer than a
margin) pulls in the facet that loses the fewest successes.  Then fresh
samples drawn uniformly inside the polytope are checked; any failure joins
the failures and the fit repeats, until a whole validation batch passes.
Each validation batch also holds every vertex of the polytope: a planner
minimising distance picks stances on the region's boundary, often at
vertices, so those must pass too.  Fitting and validation judge the IK with
:data:`FIT_TOLERANCES`, half the check's tolerances on the reach and the
forearm angle, so a stance on the boundary passes the real check with room
to spare.  The result lies inside the set where IK succeeded, as far as
sampling shows, and a test re-checks that on samples the fit never saw.

``python -m gtpmip.robots.digit.regions`` refits and rewrites ``stance_regions.json``.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gtpmip.logs import logger

from .ik import Grasp, Stance, Tolerances, WholeBodyIK

log = logger(__name__)

REGIONS_PATH = Path(__file__).with_name("stance_regions.json")
# The sampled box of (u, v, phi): phi is also bounded by the grasp-angle rule of the domains.
BOX_LO = np.array([0.15, -0.40, -0.35])
BOX_HI = np.array([0.70, 0.40, 0.35])
FIT_TOLERANCES = Tolerances(hand_position=0.005, hand_angle=0.025, com_margin=0.025)
MARGIN = 0.04          # keep facets this far (box-scaled units) from every failed sample
INSET = 0.02           # and pull them in by this much more for every validation round that failed
HEIGHTS = (0.80, 0.83, 1.13)   # object centres: dinner/side table, low and high shelf boards
ITEM_WIDTH = 0.08


class RegionError(ValueError):
    """Asking for a region that was not fitted, or a malformed regions file."""


def _normals() -> np.ndarray:
    dirs = {d for d in itertools.product((-1, 0, 1), repeat=3) if any(d)}
    n = np.array(sorted(dirs), float)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


@dataclass
class Region:
    """``A @ (u, v, phi) <= b`` for objects centred at height ``z`` and of width ``width``."""

    z: float
    width: float
    A: np.ndarray
    b: np.ndarray
    stats: dict = field(default_factory=dict)

    def contains(self, r: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        r = np.atleast_2d(r)
        return np.all(r @ self.A.T <= self.b + tol, axis=1)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """An axis-aligned box around the region (by linear programming)."""
        from scipy.optimize import linprog

        lo, hi = np.zeros(3), np.zeros(3)
        for i in range(3):
            c = np.zeros(3)
            c[i] = 1.0
            lo[i] = linprog(c, A_ub=self.A, b_ub=self.b, bounds=[(None, None)] * 3).fun
            hi[i] = -linprog(-c, A_ub=self.A, b_ub=self.b, bounds=[(None, None)] * 3).fun
        return lo, hi

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` points uniform in the region (rejection from its bounding box)."""
        lo, hi = self.bounds()
        out: list[np.ndarray] = []
        for _ in range(200):
            cand = rng.uniform(lo, hi, size=(4 * n, 3))
            out.append(cand[self.contains(cand)])
            if sum(len(o) for o in out) >= n:
                return np.vstack(out)[:n]
        raise RegionError(f"region at z={self.z}: too thin to sample ({sum(len(o) for o in out)} points "
                          f"in {800 * n} tries)")

    def vertices(self) -> np.ndarray:
        """The polytope's vertices (scipy's half-space intersection from the Chebyshev centre)."""
        from scipy.optimize import linprog
        from scipy.spatial import HalfspaceIntersection

        norms = np.linalg.norm(self.A, axis=1)
        lp = linprog(np.r_[0, 0, 0, -1.0], A_ub=np.c_[self.A, norms], b_ub=self.b,
                     bounds=[(None, None)] * 3 + [(0, None)])
        if lp.status != 0 or lp.x[3] <= 1e-6:
            raise RegionError(f"region at z={self.z}: empty or flat polytope")
        hs = HalfspaceIntersection(np.c_[self.A, -self.b], lp.x[:3])
        return np.unique(hs.intersections.round(9), axis=0)

    def world_rows(self, yaw: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For stance yaw ``yaw``: ``(M, k, c)`` with the region as ``M @ (obj_xy - stance_xy) + k * theta <= c``.

        ``(u, v) = R(-yaw) (obj - stance)`` and ``phi = theta - yaw``, so every row is affine in the
        stance position, the object position and the world grasp angle ``theta``."""
        c, s = math.cos(yaw), math.sin(yaw)
        Rt = np.array([[c, s], [-s, c]])
        M = self.A[:, :2] @ Rt
        k = self.A[:, 2]
        return M, k, self.b + k * yaw

    def to_dict(self) -> dict:
        return {"z": self.z, "width": self.width, "A": self.A.round(9).tolist(),
                "b": self.b.round(9).tolist(), "stats": self.stats}


def relative(stance: Stance, obj_xy, theta: float) -> np.ndarray:
    """``(u, v, phi)`` of an object and grasp angle seen from a stance."""
    c, s = math.cos(stance.yaw), math.sin(stance.yaw)
    d = np.asarray(obj_xy, float)[:2] - [stance.x, stance.y]
    phi = math.remainder(theta - stance.yaw, 2 * math.pi)
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], phi])


def ik_at(ik: WholeBodyIK, r: np.ndarray, z: float, width: float, stance: Stance = Stance(0, 0, 0)):
    """Run the IK check for robot-relative coordinates ``r`` from ``stance``."""
    c, s = math.cos(stance.yaw), math.sin(stance.yaw)
    obj = (stance.x + c * r[0] - s * r[1], stance.y + s * r[0] + c * r[1], z)
    return ik.check(stance, Grasp(obj, stance.yaw + r[2], width))


def _fit_facets(S: np.ndarray, F: np.ndarray, N: np.ndarray, margin: float) -> np.ndarray:
    """Offsets b (box-scaled coordinates) of the fixed-normal polytope: around S, away from F."""
    b = (S @ N.T).max(axis=0)
    ps, pf = S @ N.T, F @ N.T
    while True:
        inside = np.all(pf < b + margin, axis=1)
        if not inside.any():
            return b
        depth = np.min(b + margin - pf[inside], axis=1)
        f = np.flatnonzero(inside)[np.argmax(depth)]
        cut = pf[f] - margin
        alive = np.all(ps <= b + 1e-12, axis=1)
        lost = [np.count_nonzero(alive & (ps[:, k] > cut[k])) for k in range(len(N))]
        k = int(np.argmin(np.array(lost) + 1e-6 * (b - cut)))
        b[k] = cut[k]


def fit_region(ik: WholeBodyIK, z: float, width: float = ITEM_WIDTH, samples: int = 3000,
               validate: int = 300, seed: int = 0, max_rounds: int = 12) -> Region:
    """Fit the stance region for objects at height ``z`` (see the module docstring).

    ``ik`` should judge with :data:`FIT_TOLERANCES` (``main`` builds it so)."""
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    centre, half = (BOX_LO + BOX_HI) / 2, (BOX_HI - BOX_LO) / 2
    R = rng.uniform(BOX_LO, BOX_HI, size=(samples, 3))
    ok = np.array([ik_at(ik, r, z, width).ok for r in R])
    if ok.sum() < 20:
        raise RegionError(f"height {z}: only {ok.sum()} of {samples} sampled stances pass the IK; "
                          f"no region to fit")
    N = _normals()
    checks, rounds = samples, 0
    S, F = (R[ok] - centre) / half, (R[~ok] - centre) / half
    while True:
        rounds += 1
        b = _fit_facets(S, F, N, MARGIN) - INSET * (rounds - 1)
        region = Region(z, width, N / half, b + (N / half) @ centre)
        fresh = np.vstack([region.sample(validate, rng), region.vertices()])
        good = np.array([ik_at(ik, r, z, width).ok for r in fresh])
        checks += len(fresh)
        log.info("height %.2f round %d: %d/%d fresh samples and vertices pass", z, rounds, good.sum(), len(fresh))
        if good.all():
            break
        if rounds >= max_rounds:
            raise RegionError(f"height {z}: the region still has IK failures after {rounds} rounds")
        F = np.vstack([F, (fresh[~good] - centre) / half])
        S = np.vstack([S, (fresh[good] - centre) / half])
    region.stats = {"samples": int(samples), "successes": int(ok.sum()), "ik_checks": int(checks),
                    "rounds": rounds, "validated_fresh": int(validate), "vertices": int(len(region.vertices())),
                    "seed": seed, "fit_tolerances": dict(vars(FIT_TOLERANCES)),
                    "fit_s": round(time.perf_counter() - t0, 2), "volume_fraction": round(
                        float(region.contains(rng.uniform(BOX_LO, BOX_HI, (20000, 3))).mean()), 4)}
    return region


@dataclass
class StanceRegions:
    """The stored regions, one per fitted object height."""

    regions: list[Region]
    box: tuple[list[float], list[float]]

    def at(self, z: float, width: float = ITEM_WIDTH) -> Region:
        for r in self.regions:
            if abs(r.z - z) < 1e-6 and abs(r.width - width) < 1e-6:
                return r
        have = ", ".join(f"z={r.z:g} (width {r.width:g})" for r in self.regions)
        raise RegionError(f"no stance region for an object at z={z:g} of width {width:g}; fitted: {have}. "
                          f"Add the height to HEIGHTS in robots/digit/regions.py and run "
                          f"'python -m gtpmip.robots.digit.regions'")

    def save(self, path: Path = REGIONS_PATH) -> None:
        data = {"coordinates": "u (forward), v (left) of the object from the stance, phi = grasp angle - yaw",
                "box": self.box, "regions": [r.to_dict() for r in self.regions]}
        path.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")


def load_regions(path: Path = REGIONS_PATH) -> StanceRegions:
    """The regions stored with the package (``stance_regions.json``)."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        regions = [Region(float(r["z"]), float(r["width"]), np.array(r["A"], float), np.array(r["b"], float),
                          r.get("stats", {})) for r in data["regions"]]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise RegionError(f"{path}: cannot read the stance regions: {err}") from err
    for r in regions:
        if r.A.ndim != 2 or r.A.shape[1] != 3 or r.A.shape[0] != r.b.shape[0]:
            raise RegionError(f"{path}: region at z={r.z}: A is {r.A.shape}, b is {r.b.shape}")
    return StanceRegions(regions, tuple(data.get("box", [BOX_LO.tolist(), BOX_HI.tolist()])))


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    ik = WholeBodyIK(FIT_TOLERANCES)
    regions = []
    for i, z in enumerate(HEIGHTS):
        r = fit_region(ik, z, seed=100 + i)
        log.info("height %.2f: %s", z, r.stats)
        regions.append(r)
    StanceRegions(regions, (BOX_LO.tolist(), BOX_HI.tolist())).save()
    log.info("wrote %s", REGIONS_PATH)


if __name__ == "__main__":
    main()
