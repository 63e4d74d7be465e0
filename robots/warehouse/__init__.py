"""The 2-D warehouse simulator: execute a plan in pymunk, check it against the plan, render it.

``execute(plan)`` drives a robot disc through the planned waypoints, picks and
places boxes with a reaching gripper, and returns an :class:`ExecutionReport`
(every box's final distance to the plan, pass/fail against a tolerance, the
recorded trajectory); ``render_gif`` and ``render_png`` draw that trajectory
over the letter the boxes should form.  ``python -m gtpmip.robots.warehouse PLAN.json``
does all three from the command line.  Only the plan JSON is read: this
package does not know how the plan was found.
"""

from .execute import DEFAULT_TOLERANCE, BoxReport, ExecutionFailed, ExecutionReport, execute
from .plan import PlanFormatError, WarehousePlan, read_plan
from .trajectory import Trajectory
from .world import SimConfig

__all__ = ["DEFAULT_TOLERANCE", "BoxReport", "ExecutionFailed", "ExecutionReport", "execute",
           "PlanFormatError", "WarehousePlan", "read_plan", "Trajectory", "SimConfig"]
