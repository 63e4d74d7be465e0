"""Execute a warehouse plan in pymunk and compare where things end up with where the plan said.

The robot follows the planned waypoints (its position after each step) with
a P-controller on velocity: feed-forward of the planned step velocity plus
``kp`` times the error to a reference that moves linearly along the step,
capped at a speed limit.  Pick and place drive the gripper's reach (see
:mod:`gtpmip.robots.warehouse.world`).  Nothing here re-checks the plan's logic
(``solve/`` validates that); what is checked is that the plan works
*physically*: every pick finds its box within reach, every place lands the
box at the planned pose, and after a short settling every box and the robot
are at the plan's final state.

Tolerance: 0.05 m by default.  The letters keep boxes 0.5 m apart and the
boxes are 0.3 m wide, so 0.05 m is a quarter of the gap between neighbours
and a tenth of the 0.5 m reach, small enough to mean "the letter is built as
planned"; the simulator's own errors (joint compliance, solver iterations)
measure about 1e-9 m on two_boxes, serve and the three-box test, so a
correct plan passes with a wide margin.

:func:`execute` returns an :class:`ExecutionReport` whether or not the plan
worked; ``report.ok`` says which and ``report.message`` says why, naming each
box and its distance.  ``report.raise_for_failure()`` turns a failure into an
:class:`ExecutionFailed`.  A malformed plan raises
:class:`~gtpmip.robots.warehouse.plan.PlanFormatError` straight away.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from gtpmip.dsl.errors import GtpmipError
from gtpmip.logs import logger

from .plan import Step, WarehousePlan, read_plan
from .trajectory import Trajectory
from .world import BOX_SIDE, HELD, SimConfig, World, box_side_for

log = logger(__name__)

DEFAULT_TOLERANCE = 0.05
OVERLAP = 1e-3  # m: a box set down deeper than this into another is a failed place (pymunk's slop is 1e-3)


class ExecutionFailed(GtpmipError):
    """A plan that did not work in the simulator; the message names every box that missed and by how much."""


@dataclass(frozen=True)
class BoxReport:
    """One box: its final pose against the plan's, and the worst of its place checks."""

    name: str
    planned: tuple[float, float]
    simulated: tuple[float, float]
    error: float                   # final distance, m
    place_error: float | None      # worst distance right after one of its place steps
    place_step: int | None         # the plan's t of that place
    ok: bool


@dataclass(frozen=True)
class ExecutionReport:
    """The outcome of :func:`execute`; ``ok`` is False when any box or the robot missed."""

    plan: str
    objective: float | None
    tolerance: float
    box_side: float
    boxes: tuple[BoxReport, ...]
    robot_planned: tuple[float, float]
    robot_simulated: tuple[float, float]
    robot_error: float
    robot_worst_error: float       # worst robot distance to its waypoint at any step's end
    failures: tuple[str, ...]
    warnings: tuple[str, ...]
    trajectory: Trajectory

    @property
    def ok(self) -> bool:
        return not self.failures

    @property
    def message(self) -> str:
        if self.ok:
            worst = max((b.error for b in self.boxes), default=0.0)
            return (f"ok: {len(self.boxes)} box(es) within {self.tolerance:g} m of the plan "
                    f"(worst {worst:.4f} m), robot {self.robot_error:.4f} m from its goal")
        return "FAILED: " + "; ".join(self.failures)

    def raise_for_failure(self) -> None:
        """Raise :class:`ExecutionFailed` with :attr:`message` unless the plan worked."""
        if not self.ok:
            raise ExecutionFailed(f"{self.plan}: {self.message}")

    def summary(self) -> str:
        """A printable table: every box's planned and simulated pose and errors, then the verdict."""
        lines = [f"{self.plan}: simulated in pymunk, tolerance {self.tolerance:g} m, box side {self.box_side:g} m",
                 f"  {'box':<8} {'planned':>18} {'simulated':>18} {'final err':>10} {'place err':>10}  ok"]
        for b in self.boxes:
            place = "-" if b.place_error is None else f"{b.place_error:.4f}"
            lines.append(f"  {b.name:<8} {_xy(b.planned):>18} {_xy(b.simulated):>18} {b.error:10.4f} "
                         f"{place:>10}  {'yes' if b.ok else 'NO'}")
        lines.append(f"  {'robot':<8} {_xy(self.robot_planned):>18} {_xy(self.robot_simulated):>18} "
                     f"{self.robot_error:10.4f} {'-':>10}  {'yes' if self.robot_error <= self.tolerance else 'NO'}")
        lines.append(f"  robot tracking: at most {self.robot_worst_error:.4f} m from a waypoint at a step's end")
        lines += [f"  warning: {w}" for w in self.warnings]
        lines.append(self.message)
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """The report without the trajectory, as plain JSON-ready values (for a CLI's ``--json``)."""
        return {"plan": self.plan, "ok": self.ok, "message": self.message, "tolerance": self.tolerance,
                "box_side": self.box_side,
                "boxes": [{"name": b.name, "planned": list(b.planned), "simulated": list(b.simulated),
                           "error": b.error, "place_error": b.place_error, "place_step": b.place_step, "ok": b.ok}
                          for b in self.boxes],
                "robot": {"planned": list(self.robot_planned), "simulated": list(self.robot_simulated),
                          "error": self.robot_error, "worst_error": self.robot_worst_error},
                "failures": list(self.failures), "warnings": list(self.warnings)}


def _pair(p: np.ndarray) -> tuple[float, float]:
    return float(p[0]), float(p[1])


def _xy(p: tuple[float, float]) -> str:
    return f"({p[0]:.3f}, {p[1]:.3f})"


class _Recorder:
    """Collects one sample per physics substep."""

    def __init__(self):
        self.time, self.step, self.robot, self.boxes, self.status = [], [], [], [], []

    def sample(self, world: World, t: float, step: int) -> None:
        self.time.append(t)
        self.step.append(step)
        self.robot.append(world.robot_xy())
        self.boxes.append(world.poses())
        self.status.append(world.status.copy())

    def trajectory(self, plan: WarehousePlan, world: World, config: SimConfig) -> Trajectory:
        title = ", ".join([plan.name] + ([plan.status] if plan.status else [])
                          + ([f"objective {plan.objective:.4g}"] if plan.objective is not None else []))
        nb, n = len(plan.boxes), len(self.time)
        return Trajectory(
            title=title, box_names=plan.boxes, box_side=world.box_side, robot_radius=config.robot_radius,
            time=np.array(self.time), step=np.array(self.step, dtype=int),
            robot=np.array(self.robot).reshape(-1, 2), boxes=np.array(self.boxes).reshape(n, nb, 3),
            status=np.array(self.status, dtype=np.int8).reshape(n, nb),
            step_labels=tuple(s.label for s in plan.steps),
            waypoints=np.array([plan.robot_initial] + [s.robot_after for s in plan.steps]),
            targets=tuple((s.box, s.g) for s in plan.steps if s.action == "place"),
        )


class _Run:
    """One execution: the world, the clock, the recorder and the findings so far."""

    def __init__(self, plan: WarehousePlan, config: SimConfig, tolerance: float):
        self.plan, self.config, self.tolerance = plan, config, tolerance
        side = config.box_side or box_side_for(plan.boxes_initial)
        self.world = World(plan.robot_initial, plan.boxes_initial, config, side)
        self.dt = config.step_time / config.substeps
        fastest = max((np.linalg.norm(s.robot_after - s.robot_before) for s in plan.steps), default=0.0)
        self.max_speed = config.max_speed or max(0.1, 1.25 * fastest / config.step_time)
        self.t = 0.0
        self.rec = _Recorder()
        self.rec.sample(self.world, 0.0, 0)
        self.failures: list[str] = []
        self.failed_boxes: set[str] = set()
        self.warnings: list[str] = []
        self.place_errors: dict[str, tuple[float, int]] = {}
        self.robot_worst = 0.0
        self.warned: set[str] = set()

    def fail(self, box: str | None, message: str) -> None:
        self.failures.append(message)
        if box is not None:
            self.failed_boxes.add(box)

    def drive(self, p0: np.ndarray, p1: np.ndarray, n: int, step: int, hand=None) -> None:
        """``n`` substeps tracking the line p0 -> p1; ``hand`` (h0, h1) moves the gripper meanwhile."""
        v_ff = (p1 - p0) / (n * self.dt)
        for j in range(n):
            ref = p0 + (p1 - p0) * (j / n)
            v = v_ff + self.config.kp * (ref - self.world.robot_xy())
            speed = float(np.linalg.norm(v))
            if speed > self.max_speed:
                v *= self.max_speed / speed
            if hand is not None:
                h0, h1 = hand
                self.world.move_hand(h0 + (h1 - h0) * min(1.0, (j + 1) / (n * self.config.reach_fraction)))
            self.world.step(v, self.dt)
            self.t += self.dt
            self.rec.sample(self.world, self.t, step)

    def run_step(self, s: Step) -> None:
        w, hand = self.world, None
        where = f"step t={s.t} {s.label}"
        if s.action == "pick":
            i = self.plan.box_index(s.box)
            d = float(np.linalg.norm(w.box_xy(i) - w.robot_xy()))
            if d > self.config.reach + self.tolerance:
                self.fail(s.box, f"{where}: {s.box} is {d:.3f} m from the robot, beyond the gripper's "
                                 f"reach {self.config.reach:g} m (+ tolerance); not picked")
            else:
                w.grasp(i)
                hand = (w.box_xy(i) - w.robot_xy(), np.zeros(2))
        elif s.action == "place":
            if w.held != self.plan.box_index(s.box):
                self.fail(s.box, f"{where}: the robot is not holding {s.box}; nothing to place")
            else:
                reach = s.g - w.robot_xy()
                d = float(np.linalg.norm(reach))
                if d > self.config.reach + self.tolerance:
                    self.fail(s.box, f"{where}: g is {d:.3f} m from the robot, beyond the gripper's "
                                     f"reach {self.config.reach:g} m (+ tolerance)")
                hand = (np.zeros(2), reach)
        self.drive(s.robot_before, s.robot_after, self.config.substeps, s.index, hand)
        placed = s.action == "place" and hand is not None
        if placed:
            for j, depth in w.release():
                if depth > OVERLAP:
                    self.fail(s.box, f"{where}: {s.box} set down overlapping {self.plan.boxes[j]} by {depth:.3f} m")
        self.check_step(s, placed)

    def check_step(self, s: Step, placed: bool) -> None:
        """Compare the world with the plan's ``after`` of step ``s`` (``placed``: its box was just set down)."""
        w = self.world
        self.robot_worst = max(self.robot_worst, float(np.linalg.norm(w.robot_xy() - s.robot_after)))
        for i, name in enumerate(self.plan.boxes):
            d = float(np.linalg.norm(w.box_xy(i) - s.boxes_after[i]))
            if placed and name == s.box:
                if d > self.place_errors.get(name, (-1.0, 0))[0]:
                    self.place_errors[name] = (d, s.t)
                if d > self.tolerance:
                    self.fail(name, f"{name}: {d:.3f} m from where step t={s.t} {s.label} "
                                    f"puts it (tolerance {self.tolerance:g} m)")
            elif d > self.tolerance and name not in self.warned and w.status[i] != HELD:
                self.warned.add(name)
                self.warnings.append(f"{name} is {d:.3f} m from its planned pose after step t={s.t} "
                                     f"{s.label} (pushed?)")

    def settle(self) -> None:
        goal = self.plan.steps[-1].robot_after if self.plan.steps else self.plan.robot_initial
        n = max(0, round(self.config.settle_time / self.dt))
        if n:
            self.drive(goal, goal, n, len(self.plan.steps))

    def report(self) -> ExecutionReport:
        w, plan, tol = self.world, self.plan, self.tolerance
        boxes = []
        for i, name in enumerate(plan.boxes):
            sim, planned = w.box_xy(i), plan.boxes_final[i]
            d = float(np.linalg.norm(sim - planned))
            if d > tol:
                self.fail(name, f"{name}: {d:.3f} m from its planned final pose "
                                f"({planned[0]:.3f}, {planned[1]:.3f}) (tolerance {tol:g} m)")
            pe, pt = self.place_errors.get(name, (None, None))
            boxes.append(BoxReport(name, _pair(planned), _pair(sim), d, pe, pt, name not in self.failed_boxes))
        robot = w.robot_xy()
        rd = float(np.linalg.norm(robot - plan.robot_final))
        if rd > tol:
            self.fail(None, f"robot: {rd:.3f} m from its planned final position "
                            f"({plan.robot_final[0]:.3f}, {plan.robot_final[1]:.3f}) (tolerance {tol:g} m)")
        if self.config.box_side is None and w.box_side < BOX_SIDE:
            self.warnings.append(f"boxes simulated and drawn {w.box_side:.3g} m wide (not {BOX_SIDE:g}): "
                                 f"the task starts some boxes closer than that")
        return ExecutionReport(
            plan=plan.name, objective=plan.objective, tolerance=tol, box_side=w.box_side, boxes=tuple(boxes),
            robot_planned=_pair(plan.robot_final), robot_simulated=_pair(robot), robot_error=rd,
            robot_worst_error=self.robot_worst, failures=tuple(self.failures), warnings=tuple(self.warnings),
            trajectory=self.rec.trajectory(plan, w, self.config),
        )


def execute(plan: str | Path | Mapping[str, Any], tolerance: float = DEFAULT_TOLERANCE,
            config: SimConfig | None = None) -> ExecutionReport:
    """Run a warehouse plan (a plan dict or a plan JSON path) in pymunk and report against the plan.

    Returns the report even when the plan fails physically (``report.ok`` is
    False, ``report.message`` names each box and its distance); raises
    :class:`~gtpmip.robots.warehouse.plan.PlanFormatError` for a plan it cannot read
    and ``ValueError`` for a tolerance that is not positive.
    """
    if not tolerance > 0:
        raise ValueError(f"tolerance must be positive (metres), got {tolerance!r}")
    wp = read_plan(plan)
    run = _Run(wp, config or SimConfig(), float(tolerance))
    for s in wp.steps:
        run.run_step(s)
    run.settle()
    report = run.report()
    log.info("%s", report.message)
    return report
