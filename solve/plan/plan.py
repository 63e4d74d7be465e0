"""The plan: what a solve returns, and the JSON contract every consumer reads (DESIGN.md).

State and control names are the front end's own: HPD scalars (``xr``,
``xb3``) or DSL lifted names (``robot``, ``pose(b3)``) whose values are lists
when the variable has shape > 1.  :func:`state_dict` and
:func:`state_vector` convert between those dictionaries and the grounded
state vector, so the validator can re-execute a plan from its JSON alone.
"""

from __future__ import annotations

import copy
import json
import os
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any

import numpy as np

from gtpmip.dsl.errors import DslError, read_json_file
from gtpmip.hfg.ground import GroundAction, GroundTask
from gtpmip.solve.status import Status


class PlanFormatError(DslError):
    """A plan that cannot be read: missing fields, wrong types, an unknown action."""


def read_plan_file(path: str | os.PathLike) -> dict:
    """A plan JSON file as its dictionary, for ``gtpmip validate``, ``view`` and ``start=``: a clear error (the file,
    line and column) where it cannot be read, is not JSON, or is not a JSON object."""
    return read_json_file(path, "plan", PlanFormatError, object_only=True)


@dataclass
class Step:
    t: int
    action: str
    args: list[str]
    params: dict[str, Any]
    before: dict[str, Any]
    after: dict[str, Any]


# how the message of a plan cut short by the user's Ctrl-C begins
STOPPED = "stopped by the user (Ctrl-C)"


@dataclass
class Plan:
    """A solve's answer, the record of DESIGN.md's plan JSON: its status and objective with the bound
    proven, the horizon and why, the whole state before and after each real step, the validator's
    verdict and the cross-checks.  ``to_json``/``from_json`` write and read the JSON."""

    domain: str
    problem: str
    status: Status  # a Status; a plan read from JSON keeps a string that is none (the validator names it)
    objective: float | None
    bound: float | None
    gap: float | None
    horizon: int
    timing_s: dict[str, float] = field(default_factory=dict)
    model: dict[str, int] = field(default_factory=dict)
    initial_state: dict[str, Any] = field(default_factory=dict)
    steps: list[Step] = field(default_factory=list)
    final_state: dict[str, Any] = field(default_factory=dict)
    validation: dict[str, Any] = field(default_factory=lambda: {"valid": False, "errors": []})
    horizon_reason: str = ""
    message: str = ""
    checks: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if isinstance(self.status, str) and self.status in Status._value2member_map_:
            self.status = Status(self.status)

    def to_dict(self) -> dict:
        """What ``dataclasses.asdict`` gives, every container copied, built without its deep copy of
        each number: paper mode at thirty boxes converts its plan three times, 0.13 s each with asdict."""
        return _copied(self)

    def to_json(self, path: str | None = None) -> str:
        text = json.dumps(self.to_dict(), indent=2, default=_plain)
        if path:
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(text + "\n")
        return text

    @staticmethod
    def from_dict(d: dict) -> "Plan":
        d = dict(d)
        d["steps"] = [Step(**s) for s in d.get("steps", [])]
        known = Plan.__dataclass_fields__
        return Plan(**{k: v for k, v in d.items() if k in known})

    @staticmethod
    def from_json(path: str) -> "Plan":
        return Plan.from_dict(read_plan_file(path))

    @property
    def valid(self) -> bool:
        return bool(self.validation.get("valid"))

    @property
    def stopped(self) -> bool:
        """The user's Ctrl-C ended the solve that made this plan."""
        return bool(self.checks.get("stopped"))

    def table(self) -> str:
        """The plan for people: one row per real step with its parameters."""
        head = (f"{self.problem}: {self.status}, objective {_num(self.objective)}, bound {_num(self.bound)}, "
                f"gap {_num(self.gap)}, horizon {self.horizon}, {len(self.steps)} actions")
        rows = [head, f"{'t':>4}  {'action':<28} params"]
        for s in self.steps:
            name = f"{s.action}({', '.join(s.args)})" if s.args else s.action
            params = ", ".join(f"{k}={_num(v)}" for k, v in s.params.items())
            rows.append(f"{s.t:>4}  {name:<28} {params}")
        return "\n".join(rows)


def _num(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_num(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{0.0 if abs(v) < 1e-8 else v:.4g}"  # solver noise such as -1e-09 reads as 0
    return str(v)


_SCALARS = (str, int, float, bool, type(None))


def _copied(v):
    """``dataclasses.asdict``'s recursion, leaving immutable scalars as they are (not deep-copied)."""
    if type(v) in _SCALARS:
        return v
    if is_dataclass(v) and not isinstance(v, type):
        return {f.name: _copied(getattr(v, f.name)) for f in fields(v)}
    if isinstance(v, dict):
        return {k if type(k) in _SCALARS else _copied(k): x if type(x) in _SCALARS else _copied(x)
                for k, x in v.items()}
    if isinstance(v, tuple) and hasattr(v, "_fields"):  # a named tuple
        return type(v)(*[_copied(x) for x in v])
    if isinstance(v, (list, tuple)):
        return type(v)(x if type(x) in _SCALARS else _copied(x) for x in v)
    return copy.deepcopy(v)


def _plain(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


# --------------------------------------------------------------------------- names <-> vectors


def _groups(task: GroundTask) -> list[tuple[str, list[int], bool]]:
    """(front-end name, state columns, is_vector) for every grounded variable."""
    cached = getattr(task, "_plan_groups", None)
    if cached is not None:
        return cached
    out: dict[str, tuple[list[int], bool]] = {}
    dom = task.problem.domain
    for col, s in enumerate(task.state_syms):
        vdef = dom.variables[s.name]
        key = vdef.base_name(tuple(str(a) for a in s.args))
        cols, _ = out.setdefault(key, ([], vdef.shape > 1))
        cols.append(col)
    groups = [(k, c, v) for k, (c, v) in out.items()]
    task._plan_groups = groups  # type: ignore[attr-defined]
    return groups


def state_dict(task: GroundTask, x: np.ndarray) -> dict[str, Any]:
    return {name: ([float(x[c]) for c in cols] if vec else float(x[cols[0]]))
            for name, cols, vec in _groups(task)}


def state_vector(task: GroundTask, d: dict[str, Any], where: str = "state") -> np.ndarray:
    """The state vector from a name -> value dictionary; every entry must be present."""
    x = np.full(task.n_state, np.nan)
    for name, cols, vec in _groups(task):
        if name not in d:
            raise DslError(f"{where}: the value of '{name}' is missing")
        v = d[name]
        values = list(v) if isinstance(v, (list, tuple)) else [v]
        if len(values) != len(cols):
            raise DslError(f"{where}: '{name}' has {len(values)} value(s), expected {len(cols)}")
        x[cols] = [float(e) for e in values]
    return x


def params_dict(action: GroundAction, u: np.ndarray) -> dict[str, Any]:
    out: dict[str, Any] = {}
    i = 0
    for c in action.schema.controls:
        vals = [float(v) for v in u[i:i + c.shape]]
        out[c.name] = vals if c.shape > 1 else vals[0]
        i += c.shape
    return out


def params_vector(action: GroundAction, d: dict[str, Any], where: str = "params") -> np.ndarray:
    u = []
    for c in action.schema.controls:
        if c.name not in d:
            raise DslError(f"{where}: the parameter '{c.name}' of {action.name} is missing")
        v = d[c.name]
        vals = list(v) if isinstance(v, (list, tuple)) else [v]
        if len(vals) != c.shape:
            raise DslError(f"{where}: '{c.name}' has {len(vals)} value(s), expected {c.shape}")
        u.extend(float(e) for e in vals)
    return np.asarray(u, dtype=float)


def find_action(task: GroundTask, name: str, args: list[str]) -> GroundAction:
    """The ground action with this schema name and arguments."""
    index = getattr(task, "_action_index", None)
    if index is None:
        index = {(a.schema.name, a.args): a for a in task.actions}
        task._action_index = index  # type: ignore[attr-defined]
    a = index.get((name, tuple(args)))
    if a is None:
        raise DslError(f"the plan names the action {name}({', '.join(args)}), which the problem does not have")
    return a


def gap_of(objective: float | None, bound: float | None) -> float | None:
    """The relative gap between a plan's cost and its bound (None when either is unknown)."""
    if objective is None or bound is None:
        return None
    return abs(objective - bound) / max(abs(objective), 1e-9) if objective != bound else 0.0


def build_plan(task: GroundTask, states: np.ndarray, steps: list[tuple[int, int, np.ndarray]], *,
               status: Status, objective: float | None, bound: float | None = None, horizon: int | None = None,
               **extra: Any) -> Plan:
    """A :class:`Plan` from a trajectory: ``states`` is (T+1, n), ``steps`` (t, action index, controls)."""
    T = len(states) - 1 if horizon is None else horizon
    out = []
    for t, a, u in sorted(steps, key=lambda s: s[0]):
        act = task.actions[a]
        out.append(Step(int(t), act.schema.name, list(act.args), params_dict(act, np.asarray(u, dtype=float)),
                        state_dict(task, states[t]), state_dict(task, states[t + 1])))
    return Plan(task.problem.domain.name, task.problem.name, status, objective, bound, gap_of(objective, bound),
                int(T),
                initial_state=state_dict(task, states[0]), steps=out, final_state=state_dict(task, states[T]),
                **extra)
