"""Check every stance and grasp of a Digit plan with the whole-body IK.

A Digit plan (from :mod:`gtpmip.examples.digit`, or any plan with the same
conventions) has steps named ``pick_*`` and ``place_*`` whose first argument
is the item; after the step, the state holds the stance (``robot`` = x-y,
``heading`` = yaw), and the item's centre is ``pose(<item>)`` (x-y-z) before
a pick and after a place; ``params["theta"]`` is the grasp angle.  This
module reads only that, so it checks a plan JSON file as well as a fresh
plan.  A step that fails the IK is an error (:class:`IKCheckError`), never a
warning: the planner promised a stance the robot cannot realise.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from gtpmip.dsl.errors import GtpmipError

from .ik import Grasp, IKResult, Stance, WholeBodyIK, default_ik
from .regions import ITEM_WIDTH


class IKCheckError(GtpmipError):
    """A plan step whose stance and grasp the whole-body IK cannot realise, or a malformed step."""


@dataclass
class StepCheck:
    t: int
    action: str
    item: str
    stance: Stance
    grasp: Grasp
    result: IKResult

    def line(self) -> str:
        r = self.result
        verdict = "ok" if r.ok else "FAILED: " + "; ".join(r.failures)
        return (f"t={self.t:<3} {self.action}({self.item}) stance ({self.stance.x:.3f}, {self.stance.y:.3f}, "
                f"{math.degrees(self.stance.yaw):.0f} deg) theta {math.degrees(self.grasp.angle):.1f} deg: "
                f"hand {r.hand_position_error * 1000:.1f} mm, forearm {math.degrees(r.hand_angle_error):.2f} deg, "
                f"CoM margin {r.com_margin * 100:.1f} cm, {r.time_s * 1000:.1f} ms  {verdict}")


@dataclass
class PlanCheck:
    steps: list[StepCheck] = field(default_factory=list)
    time_s: float = 0.0

    @property
    def ok(self) -> bool:
        return all(s.result.ok for s in self.steps)

    @property
    def failures(self) -> list[StepCheck]:
        return [s for s in self.steps if not s.result.ok]

    def summary(self) -> dict:
        return {"ik_checks": len(self.steps), "ok": self.ok, "time_s": round(self.time_s, 4),
                "steps": [{"t": s.t, "action": s.action, "item": s.item, **s.result.summary()}
                          for s in self.steps]}


def _step_field(step, key: str, where: str):
    if key not in step:
        raise IKCheckError(f"plan step {where}: has no '{key}'")
    return step[key]


def grasp_steps(plan: dict, width: float = ITEM_WIDTH) -> list[tuple[int, str, str, Stance, Grasp]]:
    """(t, action, item, stance, grasp) of every pick and place step of a plan dictionary."""
    out = []
    for n, step in enumerate(plan.get("steps", [])):
        action = step.get("action", "")
        if not (action.startswith("pick") or action.startswith("place")):
            continue
        where = f"{n} ({action})"
        args = _step_field(step, "args", where)
        if not args:
            raise IKCheckError(f"plan step {where}: a pick or place names its item as the first argument")
        item = args[0]
        after, before = _step_field(step, "after", where), _step_field(step, "before", where)
        try:
            x, y = after["robot"]
            yaw = float(after["heading"])
            centre = (before if action.startswith("pick") else after)[f"pose({item})"]
            theta = float(step["params"]["theta"])
        except (KeyError, TypeError, ValueError) as err:
            raise IKCheckError(f"plan step {where}: needs robot, heading, pose({item}) in its state and "
                               f"theta in its params ({err!r})") from err
        if len(centre) != 3:
            raise IKCheckError(f"plan step {where}: pose({item}) must be x, y, z, not {centre}")
        out.append((int(step.get("t", n)), action, item, Stance(float(x), float(y), yaw),
                    Grasp(tuple(float(c) for c in centre), theta, width)))
    return out


def check_plan(plan, ik: WholeBodyIK | None = None, width: float = ITEM_WIDTH) -> PlanCheck:
    """Run the IK check on every pick and place of ``plan`` (a Plan, or its JSON dictionary)."""
    d = plan.to_dict() if hasattr(plan, "to_dict") else plan
    ik = ik or default_ik()
    out = PlanCheck()
    t0 = time.perf_counter()
    for t, action, item, stance, grasp in grasp_steps(d, width):
        out.steps.append(StepCheck(t, action, item, stance, grasp, ik.check(stance, grasp)))
    out.time_s = time.perf_counter() - t0
    return out


def require_realisable(plan, ik: WholeBodyIK | None = None, width: float = ITEM_WIDTH) -> PlanCheck:
    """:func:`check_plan`, raising :class:`IKCheckError` naming every step that fails."""
    result = check_plan(plan, ik, width)
    if not result.steps:
        raise IKCheckError("the plan has no pick or place step to check")
    if not result.ok:
        raise IKCheckError(f"{len(result.failures)} of {len(result.steps)} plan steps fail the whole-body IK:\n"
                           + "\n".join("  " + s.line() for s in result.failures))
    return result
