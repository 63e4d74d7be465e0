"""What the Digit replay reads of a plan JSON, checked before it reads it.

The replay walks the plan's states and draws its scene; a hand-edited or foreign plan (a key
removed, a number made a string, a block without its colour) used to end in a TypeError or
KeyError deep inside the walk or the drawing.  :func:`check_replay_plan` names the first field
that is missing or malformed, as ``steps[1].after.pose(bread)``, in a :class:`ReplayError`.
"""

from __future__ import annotations

import math
from numbers import Integral, Real
from typing import Any

import numpy as np

from gtpmip.dsl.errors import GtpmipError

# metres from the origin beyond which a pose is refused: the replay walks there footstep by footstep
# (a robot at 1e308 m asked for more footsteps than an integer holds)
FARTHEST = 1000.0


class ReplayError(GtpmipError):
    """A plan the replay cannot read (no scene, no steps, a field malformed: the message names it)."""


def check_replay_plan(plan: dict) -> None:
    """Raise :class:`ReplayError` at the first field the replay needs that is missing or malformed."""
    checks = plan.get("checks")
    if not isinstance(checks, dict) or "scene" not in checks:
        raise ReplayError("the plan has no checks.scene (write it with examples/digit/run.py --json)")
    scene = _object(checks["scene"], "checks.scene")
    _vector(_field(scene, "start", "checks.scene"), 2, "checks.scene.start")
    blocks = _field(scene, "blocks", "checks.scene")
    if not isinstance(_listed(blocks), list):
        raise ReplayError(f"checks.scene.blocks: {_kind(blocks)}, not a list")
    for i, block in enumerate(blocks):
        where = f"checks.scene.blocks[{i}]"
        block = _object(block, where)
        _vector(_field(block, "center", where), 3, f"{where}.center")
        if min(_vector(_field(block, "size", where), 3, f"{where}.size")) <= 0:
            raise ReplayError(f"{where}.size: every side must be above 0")
        color = _field(block, "color", where)
        if not (_integer(color) and 0 <= color <= 0xFFFFFF):
            raise ReplayError(f"{where}.color: {color!r}, not an RGB integer (0 to 0xFFFFFF)")
    _state(plan.get("initial_state"), "initial_state")
    steps = plan.get("steps")
    if not isinstance(_listed(steps), list) or not steps:
        raise ReplayError("steps: the plan has no steps to replay")
    for n, step in enumerate(steps):
        where = f"steps[{n}]"
        step = _object(step, where)
        t = _field(step, "t", where)
        if not (_integer(t) and t >= 0):
            raise ReplayError(f"{where}.t: {t!r}, not a step number")
        if not isinstance(_field(step, "action", where), str):
            raise ReplayError(f"{where}.action: {_kind(step['action'])}, not a name")
        args = _field(step, "args", where)
        if not (isinstance(_listed(args), list) and all(isinstance(a, str) for a in args)):
            raise ReplayError(f"{where}.args: not a list of names")
        for name, value in _object(_field(step, "params", where), f"{where}.params").items():
            _numbers(value, f"{where}.params.{name}")
        for key in ("before", "after"):
            _state(_field(step, key, where), f"{where}.{key}")


def _state(state: Any, where: str) -> None:
    """A state: ``robot`` (x, y), an optional ``heading``, every ``pose(item)`` (x, y, z), all finite."""
    state = _object(state, where)
    _vector(_field(state, "robot", where), 2, f"{where}.robot")
    for name, value in state.items():
        if name == "heading":
            _numbers(value, f"{where}.heading")
        elif name.startswith("pose("):
            _vector(value, 3, f"{where}.{name}")


def _field(d: dict, key: str, where: str) -> Any:
    if key not in d:
        raise ReplayError(f"{where}: has no '{key}'")
    return d[key]


def _object(value: Any, where: str) -> dict:
    if not isinstance(value, dict):
        raise ReplayError(f"{where}: {_kind(value)}, not an object")
    return value


def _vector(value: Any, n: int, where: str) -> list[float]:
    value = _listed(value)
    if not isinstance(value, list) or len(value) != n:
        raise ReplayError(f"{where}: {value!r}, not {n} numbers")
    return _numbers(value, where)


def _numbers(value: Any, where: str) -> list[float]:
    """A finite number or a list of them, within :data:`FARTHEST` of zero."""
    value = _listed(value)
    items = value if isinstance(value, list) else [value]
    for v in items:
        if not (isinstance(v, Real) and not isinstance(v, bool) and math.isfinite(v)):
            raise ReplayError(f"{where}: {v!r}, not a finite number")
        if abs(v) > FARTHEST:
            raise ReplayError(f"{where}: {v!r}, more than {FARTHEST:g} from zero (too far to replay)")
    return [float(v) for v in items]


def _listed(value: Any) -> Any:
    """A tuple or an array as a list: a plan from ``Plan.to_dict()`` holds them, one read back from JSON lists."""
    return value.tolist() if isinstance(value, np.ndarray) else list(value) if isinstance(value, tuple) else value


def _integer(value: Any) -> bool:
    return isinstance(value, Integral) and not isinstance(value, bool)


def _kind(value: Any) -> str:
    name = type(value).__name__
    return "missing" if value is None else f"{'an' if name[0] in 'aeiou' else 'a'} {name}"
