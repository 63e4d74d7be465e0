"""Reading a warehouse plan JSON (the contract of DESIGN.md, "Plan JSON") into plain arrays.

The simulator must not know how a plan was found, so this module reads the
plan dictionary alone.  Two naming styles reach it: the Python DSL's lifted
names (``"robot"`` and ``"pose(b1)"`` with 2-list values, place parameter
``"g"``) and the HPD files' scalar names (``"xr"``/``"yr"``, ``"xb1"``/``"yb1"``,
place parameters ``"xg"``/``"yg"``).  Everything downstream sees only
:class:`WarehousePlan`, so the style is decided here, once.

A plan that lacks a key, or carries a value of the wrong shape, raises
:class:`PlanFormatError` naming the key and the step, never a bare KeyError.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from gtpmip.dsl.errors import GtpmipError, read_json_file

ACTIONS = ("move", "move_holding", "pick", "place")
STEP_KEYS = ("t", "action", "args", "params", "before", "after")
_POSE = re.compile(r"^pose\((.+)\)$")
_HPD_X = re.compile(r"^x(.+)$")


class PlanFormatError(GtpmipError, ValueError):
    """A plan JSON the warehouse simulator cannot read; the message names the key and the step."""


@dataclass(frozen=True)
class Step:
    """One real action of the plan, with the planned robot position and box poses after it."""

    index: int                     # position in ``steps`` (0-based)
    t: int                         # the plan's step index
    action: str
    box: str | None                # the box argument of pick/place/move_holding
    robot_before: np.ndarray       # (2,)
    robot_after: np.ndarray        # (2,)
    boxes_after: np.ndarray        # (B, 2), in WarehousePlan.boxes order
    g: np.ndarray | None           # place's set-down point

    @property
    def label(self) -> str:
        return f"{self.action}({self.box})" if self.box else self.action


@dataclass(frozen=True)
class WarehousePlan:
    """A plan reduced to what the simulator needs: names, initial and final poses, the steps."""

    domain: str
    problem: str
    status: str
    objective: float | None
    naming: str                    # "dsl" or "hpd"
    boxes: tuple[str, ...]
    robot_initial: np.ndarray      # (2,)
    boxes_initial: np.ndarray      # (B, 2)
    robot_final: np.ndarray        # (2,)
    boxes_final: np.ndarray        # (B, 2)
    steps: tuple[Step, ...] = field(default_factory=tuple)

    @property
    def name(self) -> str:
        return f"{self.problem} ({self.domain})" if self.domain else self.problem

    def box_index(self, name: str) -> int:
        return self.boxes.index(name)


class _Names:
    """How one naming style spells the robot's and a box's coordinates and the place point."""

    def __init__(self, style: str):
        self.style = style

    def robot(self, state: Mapping[str, Any], where: str) -> np.ndarray:
        if self.style == "dsl":
            return _vector(state, "robot", where)
        return _pair(state, "xr", "yr", where)

    def box(self, state: Mapping[str, Any], box: str, where: str) -> np.ndarray:
        if self.style == "dsl":
            return _vector(state, f"pose({box})", where)
        return _pair(state, f"x{box}", f"y{box}", where)

    def g(self, params: Mapping[str, Any], where: str) -> np.ndarray:
        if "g" in params:
            return _vector(params, "g", where)
        if "xg" in params or "yg" in params:
            return _pair(params, "xg", "yg", where)
        raise PlanFormatError(f"{where}: params has no 'g' (nor 'xg'/'yg'): the place point is needed")

    def boxes(self, state: Mapping[str, Any]) -> list[str]:
        if self.style == "dsl":
            return [m.group(1) for k in state if (m := _POSE.match(k))]
        return [m.group(1) for k in state
                if (m := _HPD_X.match(k)) and m.group(1) != "r" and f"y{m.group(1)}" in state]


def _number(value: Any, key: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise PlanFormatError(f"{where}: '{key}' is {value!r}, not a finite number")
    return float(value)


def _vector(mapping: Mapping[str, Any], key: str, where: str) -> np.ndarray:
    if key not in mapping:
        raise PlanFormatError(f"{where}: missing key '{key}'")
    value = mapping[key]
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise PlanFormatError(f"{where}: '{key}' is {value!r}, not a list of 2 numbers")
    return np.array([_number(v, key, where) for v in value])


def _pair(mapping: Mapping[str, Any], kx: str, ky: str, where: str) -> np.ndarray:
    for key in (kx, ky):
        if key not in mapping:
            raise PlanFormatError(f"{where}: missing key '{key}'")
    return np.array([_number(mapping[kx], kx, where), _number(mapping[ky], ky, where)])


def _mapping(container: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any]:
    if key not in container:
        raise PlanFormatError(f"{where}: missing key '{key}'")
    value = container[key]
    if not isinstance(value, Mapping):
        raise PlanFormatError(f"{where}: '{key}' is {type(value).__name__}, not an object")
    return value


def _style(initial: Mapping[str, Any]) -> str:
    if "robot" in initial:
        return "dsl"
    if "xr" in initial and "yr" in initial:
        return "hpd"
    raise PlanFormatError("initial_state has neither 'robot' (DSL names) nor 'xr' and 'yr' (HPD names)")


def load_plan_dict(source: str | Path | Mapping[str, Any]) -> Mapping[str, Any]:
    """The plan dictionary from a dict, or from a JSON file path (a clear error when unreadable)."""
    if isinstance(source, Mapping):
        return source
    return read_json_file(source, "plan", PlanFormatError, object_only=True)


def _step(raw: Any, index: int, names: _Names, boxes: tuple[str, ...]) -> Step:
    where = f"step {index}"
    if not isinstance(raw, Mapping):
        raise PlanFormatError(f"{where}: is {type(raw).__name__}, not an object")
    for key in STEP_KEYS:
        if key not in raw:
            raise PlanFormatError(f"{where}: missing key '{key}'")
    action, args = raw["action"], raw["args"]
    where = f"step {index} (t={raw['t']}, {action})"
    if action not in ACTIONS:
        raise PlanFormatError(f"{where}: unknown action '{action}'; the warehouse simulator knows "
                              + ", ".join(ACTIONS))
    if not isinstance(args, list):
        raise PlanFormatError(f"{where}: 'args' is {args!r}, not a list")
    box = None
    if action != "move":
        if len(args) != 1 or args[0] not in boxes:
            raise PlanFormatError(f"{where}: args {args!r} must name one box of the plan "
                                  f"({', '.join(boxes) or 'none'})")
        box = args[0]
    params = _mapping(raw, "params", where)
    before, after = _mapping(raw, "before", where), _mapping(raw, "after", where)
    return Step(
        index=index, t=int(_number(raw["t"], "t", where)), action=action, box=box,
        robot_before=names.robot(before, f"{where} 'before'"),
        robot_after=names.robot(after, f"{where} 'after'"),
        boxes_after=np.array([names.box(after, b, f"{where} 'after'") for b in boxes]).reshape(-1, 2),
        g=names.g(params, where) if action == "place" else None,
    )


def read_plan(source: str | Path | Mapping[str, Any]) -> WarehousePlan:
    """Read a plan (dict or JSON path) of the warehouse domain, in either naming style."""
    data = load_plan_dict(source)
    initial = _mapping(data, "initial_state", "plan")
    if not initial and not data.get("steps"):
        raise PlanFormatError(f"plan has status '{data.get('status', '?')}' and no plan to execute"
                              + (f" ({data['message']})" if data.get("message") else ""))
    names = _Names(_style(initial))
    boxes = tuple(names.boxes(initial))
    raw_steps = data.get("steps")
    if not isinstance(raw_steps, list):
        raise PlanFormatError("plan: missing key 'steps'" if raw_steps is None
                              else f"plan: 'steps' is {type(raw_steps).__name__}, not a list")
    steps = tuple(_step(s, i, names, boxes) for i, s in enumerate(raw_steps))
    robot0 = names.robot(initial, "initial_state")
    boxes0 = np.array([names.box(initial, b, "initial_state") for b in boxes]).reshape(-1, 2)
    if "final_state" in data:
        final = _mapping(data, "final_state", "plan")
        robot_f = names.robot(final, "final_state")
        boxes_f = np.array([names.box(final, b, "final_state") for b in boxes]).reshape(-1, 2)
    elif steps:
        robot_f, boxes_f = steps[-1].robot_after, steps[-1].boxes_after
    else:
        robot_f, boxes_f = robot0, boxes0
    objective = data.get("objective")
    return WarehousePlan(
        domain=str(data.get("domain", "")), problem=str(data.get("problem", "plan")),
        status=str(data.get("status", "")),
        objective=float(objective) if isinstance(objective, (int, float)) else None,
        naming=names.style, boxes=boxes, robot_initial=robot0, boxes_initial=boxes0,
        robot_final=robot_f, boxes_final=boxes_f, steps=steps,
    )
