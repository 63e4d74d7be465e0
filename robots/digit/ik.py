"""Whole-body IK with PlaCo: can Digit, standing at a stance, pinch an object at a grasp angle?

The check behind every stance and grasp of a Digit plan.  For a stance
``(x, y, yaw)`` and a grasp (object centre, width, grasp angle ``theta``) it
solves one PlaCo kinematics problem from a fixed standing start:

* both feet flat on the floor at the stance, :data:`FEET_APART` apart (hard);
* the centre of mass over the support polygon, the hull of both soles, shrunk
  by :data:`COM_QP_MARGIN` (hard constraint);
* joint limits (PlaCo's inequalities);
* both hands at the object, pinching it along the horizontal axis
  ``p = (-sin theta, cos theta, 0)``: the left hand at ``c + (w/2 + r) p``, the
  right at ``c - (w/2 + r) p`` (soft, :data:`HAND_WEIGHT`);
* each forearm approaching along ``a = (cos theta, sin theta, 0)``: its x axis
  in the vertical plane through ``a``, pointing away from the robot, tilted
  between :data:`FOREARM_DOWN` below and :data:`FOREARM_UP` above the
  horizontal (soft, :data:`APPROACH_WEIGHT`; the target is that plane's
  nearest admissible direction, re-projected every iteration);
* the torso kept upright and a standing posture as light regularisation,
  and every step damped (:data:`DAMPING`); at most ``max_iterations`` steps.

A verdict also needs the torso within :attr:`Tolerances.trunk_tilt` of
vertical.  (This is the two-hand pinch of the issue; there is no one-hand
variant.)

The *grasp angle* is thus the yaw of the hands' approach (equivalently of the
pinch axis) in the world.  Afterwards the residuals are measured on the
configuration itself, not on the solver's task errors, and compared with
:class:`Tolerances`; :class:`IKResult.ok` is the verdict.  The start is
always the same standing posture moved to the stance, so the verdict is a
deterministic function of the inputs (the stance regions rely on that).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .model import FOOT_SIZE, HAND_RADIUS, URDF_PATH

FEET_APART = 0.20        # distance between the soles' centres ("feet about 0.2 m apart")
COM_QP_MARGIN = 0.03     # the IK keeps the CoM this far inside the support polygon
FOREARM_DOWN = 1.0       # rad: forearm may point down this much (about 57 degrees)
FOREARM_UP = 0.35        # rad: or up this much (about 20 degrees)
TRUNK_HEIGHT = 0.95      # nominal torso origin height when standing
REST_HANDS = ((0.15, 0.20, 0.95), (0.15, -0.20, 0.95))   # hands in the standing posture (stance frame)
HAND_WEIGHT = 100.0      # hands over the upright torso (0.3) and the posture (1e-3): reach first
APPROACH_WEIGHT = 10.0   # forearm direction: below the hands, above the torso and posture
DAMPING = 1e-3           # step regularisation: 1e-4 let hard reaches settle in poor local solutions


@dataclass(frozen=True)
class Tolerances:
    """When an IK solution counts as a success (see the README of robots/digit for why)."""

    hand_position: float = 0.01    # m, each hand to its pinch point
    hand_angle: float = 0.05       # rad, forearm to the nearest admissible approach direction
    foot_position: float = 1e-3    # m, sole to its place on the floor
    foot_angle: float = 1e-3       # rad, sole to flat at the stance yaw
    com_margin: float = 0.02       # m, CoM at least this far inside the support polygon
    trunk_tilt: float = 0.35       # rad, torso axis from vertical (no waist joint: the hips lean it)
    joint_limit: float = 1e-6      # rad, beyond a limit


@dataclass(frozen=True)
class Stance:
    """Where the robot stands: the midpoint between its feet and its heading."""

    x: float
    y: float
    yaw: float

    def frame(self) -> np.ndarray:
        return _se2(self.x, self.y, self.yaw)


@dataclass(frozen=True)
class Grasp:
    """An object to pinch: its centre (world, m), width along the pinch axis, and the grasp angle."""

    center: tuple[float, float, float]
    angle: float
    width: float = 0.08

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        """(approach a, pinch axis p), both horizontal unit vectors."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        return np.array([c, s, 0.0]), np.array([-s, c, 0.0])

    def hand_targets(self) -> tuple[np.ndarray, np.ndarray]:
        _, p = self.axes()
        c = np.asarray(self.center, float)
        half = self.width / 2 + HAND_RADIUS
        return c + half * p, c - half * p


@dataclass
class IKResult:
    """The configuration found, its residuals and the verdict against the tolerances."""

    ok: bool
    q: np.ndarray
    hand_position_error: float
    hand_angle_error: float
    foot_position_error: float
    foot_angle_error: float
    com_margin: float
    trunk_tilt: float
    joint_limit_excess: float
    iterations: int
    time_s: float
    failures: list[str] = field(default_factory=list)

    def summary(self) -> dict:
        return {"ok": self.ok, "hand_position_error": self.hand_position_error,
                "hand_angle_error": self.hand_angle_error, "foot_position_error": self.foot_position_error,
                "foot_angle_error": self.foot_angle_error, "com_margin": self.com_margin,
                "trunk_tilt": self.trunk_tilt, "joint_limit_excess": self.joint_limit_excess, "iterations": self.iterations,
                "time_s": self.time_s, "failures": list(self.failures)}


def _se2(x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = [x, y, z]
    return T


def feet_frames(stance: Stance) -> tuple[np.ndarray, np.ndarray]:
    """The left and right sole frames (world) of a stance."""
    S = stance.frame()
    return S @ _se2(0, FEET_APART / 2, 0), S @ _se2(0, -FEET_APART / 2, 0)


def support_polygon(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """The convex hull (clockwise, as PlaCo wants) of both soles' rectangles, in world (x, y)."""
    hx, hy = FOOT_SIZE[0] / 2, FOOT_SIZE[1] / 2
    corners = np.array([[sx * hx, sy * hy, 0, 1] for sx in (-1, 1) for sy in (-1, 1)]).T
    pts = np.vstack([(left @ corners)[:2].T, (right @ corners)[:2].T])
    return _hull(pts)[::-1]


def _hull(pts: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain)."""
    P = sorted(map(tuple, np.round(pts, 12)))

    def turn(o, a, b) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def half(seq):
        out: list = []
        for p in seq:
            while len(out) >= 2 and turn(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(P), half(P[::-1])
    return np.array(lower[:-1] + upper[:-1])


def polygon_margin(point: np.ndarray, polygon_cw: np.ndarray) -> float:
    """Signed distance from a point to the edges of a convex clockwise polygon (>0 inside)."""
    best = math.inf
    n = len(polygon_cw)
    for i in range(n):
        a, b = polygon_cw[i], polygon_cw[(i + 1) % n]
        e = b - a
        inward = np.array([e[1], -e[0]]) / np.linalg.norm(e)  # clockwise: interior on the right
        best = min(best, float(inward @ (point[:2] - a)))
    return best


def _rot_angle(R: np.ndarray) -> float:
    return math.acos(max(-1.0, min(1.0, (np.trace(R) - 1) / 2)))


def admissible_approach(x_axis: np.ndarray, grasp: Grasp) -> np.ndarray:
    """The admissible forearm direction nearest to ``x_axis``: in the vertical plane of the approach
    direction, pointing forward, elevation clamped to [-FOREARM_DOWN, FOREARM_UP]."""
    a, _ = grasp.axes()
    horiz = float(x_axis @ a)
    elev = math.atan2(float(x_axis[2]), max(horiz, 1e-9))
    elev = min(FOREARM_UP, max(-FOREARM_DOWN, elev))
    return math.cos(elev) * a + math.sin(elev) * np.array([0.0, 0.0, 1.0])


class WholeBodyIK:
    """One Digit model and PlaCo solver, reused for many checks (loading the URDF costs more)."""

    def __init__(self, tolerances: Tolerances = Tolerances(), max_iterations: int = 150):
        import placo

        self.tol = tolerances
        self.max_iterations = max_iterations
        self.damping = DAMPING
        self.robot = placo.HumanoidRobot(str(URDF_PATH))
        self.last_error = ""  # why the last solve stopped early (PlaCo's QP error), if it did
        self.joint_names = list(self.robot.joint_names())
        self._limits = np.array([self.robot.get_joint_limits(n) for n in self.joint_names])
        self._q_stand = self._standing_posture()

    # ---- building blocks
    def _new_solver(self):
        import placo

        solver = placo.KinematicsSolver(self.robot)
        solver.mask_fbase(False)
        solver.enable_joint_limits(True)
        solver.add_regularization_task(self.damping)
        return solver

    def _standing_posture(self) -> np.ndarray:
        """Feet flat 0.2 m apart, torso upright at TRUNK_HEIGHT, hands at REST_HANDS, legs near the
        figures' zero (which is mirror-symmetric, so the posture is too)."""
        solver = self._new_solver()
        left, right = feet_frames(Stance(0, 0, 0))
        solver.add_frame_task("left_foot", left).configure("left_foot", "hard", 1.0)
        solver.add_frame_task("right_foot", right).configure("right_foot", "hard", 1.0)
        solver.add_frame_task("trunk", _se2(0, 0, 0, TRUNK_HEIGHT)).configure("trunk", "soft", 1.0)
        for side, target in zip(("left", "right"), REST_HANDS):
            solver.add_position_task(f"{side}_hand", np.array(target)).configure(f"{side}_rest", "soft", 1.0)
        posture = solver.add_joints_task()
        posture.set_joints({n: 0.0 for n in self.joint_names})
        posture.configure("posture", "soft", 1e-3)
        for _ in range(200):
            self.robot.update_kinematics()
            solver.solve(True)
        self.robot.update_kinematics()
        return self.robot.state.q.copy()

    def place_standing(self, stance: Stance) -> None:
        """Set the robot to the standing posture, moved to the stance."""
        self.robot.state.q = self._q_stand.copy()
        self.robot.update_kinematics()
        T = stance.frame() @ self.robot.get_T_world_fbase()
        self.robot.set_T_world_fbase(T)
        self.robot.update_kinematics()

    def solve(self, left_foot: np.ndarray, right_foot: np.ndarray, grasp: Grasp | None = None,
              polygon: np.ndarray | None = None, hands: tuple[np.ndarray, np.ndarray] | None = None,
              com: np.ndarray | None = None, iterations: int | None = None) -> int:
        """Run the IK from the robot's current state; returns the iterations taken.

        ``grasp`` sets both hand targets and the approach constraint; ``hands``
        (left, right world points) sets hand positions only (carrying); with
        neither the arms keep the standing posture.  ``polygon`` (clockwise,
        world x-y) bounds the CoM; by default it is the hull of both soles; ``com`` (world x-y)
        pulls the CoM there (the replay's weight shifts between steps)."""
        solver = self._new_solver()
        solver.add_frame_task("left_foot", left_foot).configure("left_foot", "hard", 1.0)
        solver.add_frame_task("right_foot", right_foot).configure("right_foot", "hard", 1.0)
        poly = support_polygon(left_foot, right_foot) if polygon is None else polygon
        solver.add_com_polygon_constraint(list(poly), COM_QP_MARGIN).configure("com", "hard", 1.0)
        yaw = math.atan2(left_foot[1, 0] + right_foot[1, 0], left_foot[0, 0] + right_foot[0, 0])
        upright = solver.add_orientation_task("trunk", _se2(0, 0, yaw)[:3, :3])
        upright.configure("upright", "soft", 0.3)
        posture = solver.add_joints_task()
        q_stand = dict(zip(self.joint_names, self._q_stand[7:]))
        posture.set_joints(q_stand)
        posture.configure("posture", "soft", 1e-3 if (grasp or hands) else 1e-1)
        if com is not None:
            task = solver.add_com_task(np.array([com[0], com[1], 0.0]))
            task.mask.set_axises("xy")
            task.configure("com_target", "soft", 10.0)
        approach = []
        targets = grasp.hand_targets() if grasp is not None else hands
        if targets is not None:
            for side, target in zip(("left", "right"), targets):
                solver.add_position_task(f"{side}_hand", np.asarray(target, float)).configure(
                    f"{side}_hand", "soft", HAND_WEIGHT)
        if grasp is not None:
            for side in ("left", "right"):
                task = solver.add_axisalign_task(f"{side}_hand", np.array([1.0, 0, 0]), grasp.axes()[0])
                task.configure(f"{side}_approach", "soft", APPROACH_WEIGHT)
                approach.append((side, task))
        n = iterations or self.max_iterations
        self.last_error = ""
        for i in range(n):
            self.robot.update_kinematics()
            for side, task in approach:
                x = self.robot.get_T_world_frame(f"{side}_hand")[:3, 0]
                task.targetAxis_world = admissible_approach(x, grasp)
            q0 = self.robot.state.q.copy()
            try:
                solver.solve(True)
            except RuntimeError as err:  # PlaCo's QPError: the hard constraints cannot all hold
                self.last_error = str(err)
                break
            if np.max(np.abs(self.robot.state.q - q0)) < 1e-6:
                break
        self.robot.update_kinematics()
        return i + 1

    # ---- the check
    def check(self, stance: Stance, grasp: Grasp) -> IKResult:
        """Solve for a standing pinch configuration and judge its residuals against the tolerances."""
        t0 = time.perf_counter()
        self.place_standing(stance)
        left, right = feet_frames(stance)
        iters = self.solve(left, right, grasp)
        r = self.measure(left, right, grasp)
        r.iterations, r.time_s = iters, time.perf_counter() - t0
        return r

    def measure(self, left: np.ndarray, right: np.ndarray, grasp: Grasp) -> IKResult:
        """Residuals of the robot's current configuration for this stance and grasp, and the verdict."""
        rob, tol = self.robot, self.tol
        hand_pos = hand_ang = foot_pos = foot_ang = 0.0
        for side, target in zip(("left", "right"), grasp.hand_targets()):
            T = rob.get_T_world_frame(f"{side}_hand")
            hand_pos = max(hand_pos, float(np.linalg.norm(T[:3, 3] - target)))
            want = admissible_approach(T[:3, 0], grasp)
            hand_ang = max(hand_ang, math.acos(max(-1.0, min(1.0, float(T[:3, 0] @ want)))))
        for side, target in (("left", left), ("right", right)):
            T = rob.get_T_world_frame(f"{side}_foot")
            foot_pos = max(foot_pos, float(np.linalg.norm(T[:3, 3] - target[:3, 3])))
            foot_ang = max(foot_ang, _rot_angle(target[:3, :3].T @ T[:3, :3]))
        com = rob.com_world()
        margin = polygon_margin(com, support_polygon(left, right))
        tilt = math.acos(max(-1.0, min(1.0, float(rob.get_T_world_frame("trunk")[2, 2]))))
        q = rob.state.q.copy()
        excess = float(np.max(np.maximum(self._limits[:, 0] - q[7:], q[7:] - self._limits[:, 1])))
        excess = max(excess, 0.0)
        failures = [f"the IK stopped: {self.last_error}"] if self.last_error else []
        if hand_pos > tol.hand_position:
            failures.append(f"hand {hand_pos * 100:.1f} cm from its pinch point (tolerance "
                            f"{tol.hand_position * 100:.1f} cm)")
        if hand_ang > tol.hand_angle:
            failures.append(f"forearm {math.degrees(hand_ang):.1f} deg off the approach "
                            f"(tolerance {math.degrees(tol.hand_angle):.1f} deg)")
        if foot_pos > tol.foot_position or foot_ang > tol.foot_angle:
            failures.append(f"feet not flat at the stance ({foot_pos * 1000:.2f} mm, {foot_ang:.4f} rad)")
        if margin < tol.com_margin:
            failures.append(f"CoM {margin * 100:.1f} cm inside the support polygon (needs "
                            f"{tol.com_margin * 100:.1f} cm)")
        if tilt > tol.trunk_tilt:
            failures.append(f"torso leans {math.degrees(tilt):.0f} deg (tolerance "
                            f"{math.degrees(tol.trunk_tilt):.0f} deg)")
        if excess > tol.joint_limit:
            failures.append(f"a joint is {excess:.2e} rad beyond its limit")
        return IKResult(not failures, q, hand_pos, hand_ang, foot_pos, foot_ang, margin, tilt, excess, 0, 0.0,
                        failures)


@lru_cache(maxsize=1)
def default_ik() -> WholeBodyIK:
    """A shared checker with the default tolerances (one URDF load per process)."""
    return WholeBodyIK()
