"""The 2-D warehouse simulator: execute a plan in pymunk, check it against the plan, render it.

``execute(plan)`` drives a robot disc through the planned waypoints, picks and
places boxes with a reaching gripper, and returns an :class:`ExecutionReport`
(every box's final distance to the plan, pass/fail against a tolerance, the
recorded trajectory); ``render_gif`` and ``render_png`` draw that trajectory
over the letter the boxes should form.  ``python -m gtpmip.robots.warehouse PLAN.json``
does all three from the command line.  Only the plan JSON is read: this
package does not know how the plan was found.
"""

import importlib

# each public name and the module that holds it, imported when first asked for: ``gtpmip solve`` loads
# this package for its --execute option, and pays for pymunk only when the plan is executed
_HOME = {"DEFAULT_TOLERANCE": "executor", "BoxReport": "executor", "ExecutionFailed": "executor",
         "ExecutionReport": "executor", "execute": "executor", "PlanFormatError": "plan", "WarehousePlan": "plan",
         "read_plan": "plan", "Trajectory": "trajectory", "SimConfig": "world"}

__all__ = list(_HOME)


def __getattr__(name: str):
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
    globals()[name] = value  # looked up once
    return value
