"""The pymunk world of the warehouse: a robot disc, square boxes, a gripper joint, floor friction.

Seen from above, so there is no gravity; the floor's grip on a box resting on
it is modelled as Coulomb friction in the box's velocity update (a box pushed
at 1 m/s stops within about 0.1 m), which is what keeps released boxes where
they were put.  A carried box is lifted: it gets no floor friction.

Geometry, and why:

- Boxes are squares of side 0.3 m.  The letters demand centres at least
  ``bdelta = 0.5`` apart in the infinity norm, so neighbouring boxes keep a
  0.2 m gap and never touch even when each lands up to the 0.05 m tolerance
  off; and a robot standing at the 0.5 m pick/place reach from a box
  (robot radius 0.2 + half side 0.15 = 0.35 < 0.5) does not touch it.  A task
  that starts boxes closer together than that (the ``serve`` task's items are
  0.2 m apart) gets smaller boxes: see :func:`box_side_for`.
- The robot is a dynamic disc (radius 0.2 m, 20 kg, no rotation) that the
  controller drives by setting its velocity every substep.
- What collides: boxes resting on the floor collide with each other, so a box
  set down onto another pushes it away (the place reports the overlap).  The
  robot and the box it carries pass over resting boxes by default, as an
  overhead gripper would: the planner treats the robot as a point and routes
  it straight across waiting boxes (``two_boxes`` carries b2 across b1), so a
  solid robot would fail plans for a reason the model never claimed to cover.
  ``SimConfig(solid_robot=True)`` makes the robot disc and its load collide
  with resting boxes, to see where a plan would bump boxes on a ground robot.
- The gripper is a :class:`pymunk.PivotJoint` from a point on the robot (the
  *hand*) to the box's centre, with a :class:`pymunk.GearJoint` so the box
  does not spin on it.  The plan puts a carried box at the robot's centre, but
  picks it from up to 0.5 m away and sets it down at a point ``g`` up to 0.5 m
  away; the hand therefore *reaches*: on ``pick`` it starts where the box is
  and is drawn in to the robot's centre, on ``place`` it goes out from the
  centre to ``g`` and lets go there.  A held box never collides with the
  robot carrying it, and a released one (with ``solid_robot``) only once it
  no longer overlaps the robot disc.
- Boxes that start on top of one another (the authors' ``task1`` puts three
  on one spot) form a stack: they touch no box until picked from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk

WAITING, HELD, PLACED = 0, 1, 2
STATUS_NAMES = ("waiting", "held", "placed")
_ROBOT_GROUP = 1                 # shapes in one group never collide: the robot and what it holds
_FLOOR, _CARRIED = 0b01, 0b10    # collision categories: resting boxes; the robot and its load
_STACKED = 0b100                 # a box that starts overlapping another (see World.stacked)


@dataclass(frozen=True)
class SimConfig:
    """Physical and control constants of the simulation (SI units; one plan step lasts ``step_time``)."""

    box_side: float | None = None    # None: BOX_SIDE, or less where the task starts boxes closer (box_side_for)
    robot_radius: float = 0.2
    robot_mass: float = 20.0
    box_mass: float = 1.0
    floor_friction: float = 0.5      # Coulomb coefficient between a resting box and the floor
    box_friction: float = 0.6        # between shapes (box-box, box-robot)
    step_time: float = 1.0           # seconds per plan step: the plan's |v_i| <= 1.5 is then m/s
    substeps: int = 60               # physics steps per plan step
    reach_fraction: float = 0.6      # part of a pick/place step the hand spends reaching
    kp: float = 8.0                  # 1/s, the P gain on the robot's position error
    max_speed: float | None = None   # m/s; None: 1.25 x the fastest planned step, so corrections have headroom
    reach: float = 0.5               # the gripper's reach, the domain's pick/place radius
    settle_time: float = 1.0         # seconds simulated after the last step before measuring
    iterations: int = 30             # pymunk solver iterations
    solid_robot: bool = False        # the robot and its load collide with resting boxes


BOX_SIDE = 0.3     # m, see the module docstring
COINCIDENT = 1e-6  # m: boxes closer than this are a stack (the authors' task1 starts three boxes on one spot)


def box_side_for(boxes_xy: np.ndarray, wanted: float = BOX_SIDE) -> float:
    """The box side: ``wanted``, or 0.75 of the closest infinity-norm spacing of the boxes' start if less.

    Only the initial state counts: the boxes' size is a fact of the task, not
    something the plan may choose, so a plan that sets boxes down closer than
    they started is caught (they touch, and are pushed).  Coincident boxes
    (a stack) do not count: see :meth:`World.stacked`.
    """
    if len(boxes_xy) < 2:
        return wanted
    d = np.abs(boxes_xy[:, None, :] - boxes_xy[None, :, :]).max(axis=2)
    d[d < COINCIDENT] = math.inf
    return min(wanted, 0.75 * float(d.min()))


def _floor_friction(decel: float, spin_decel: float):
    """A velocity update that brakes a body by a constant deceleration until it stops (Coulomb friction)."""

    def update(body: pymunk.Body, gravity, damping, dt):
        pymunk.Body.update_velocity(body, gravity, 1.0, dt)
        v = body.velocity
        speed = v.length
        body.velocity = v * max(0.0, 1.0 - decel * dt / speed) if speed > 0 else v
        w = body.angular_velocity
        body.angular_velocity = math.copysign(max(0.0, abs(w) - spin_decel * dt), w)

    return update


def _no_damping(body: pymunk.Body, gravity, damping, dt):
    pymunk.Body.update_velocity(body, gravity, 1.0, dt)


class Gripper:
    """The joints that hold one box to the robot, with the hand's point on the robot that moves."""

    def __init__(self, space: pymunk.Space, robot: pymunk.Body, box: pymunk.Body, hand: np.ndarray):
        self.space = space
        self.pivot = pymunk.PivotJoint(robot, box, tuple(hand), (0.0, 0.0))
        # Correct most of a hand displacement within a substep or two, so the box follows the reach.
        self.pivot.error_bias = 0.5 ** 60
        self.gear = pymunk.GearJoint(robot, box, box.angle - robot.angle, 1.0)
        space.add(self.pivot, self.gear)

    def move_hand(self, hand: np.ndarray) -> None:
        self.pivot.anchor_a = tuple(hand)

    def release(self) -> None:
        self.space.remove(self.pivot, self.gear)


class World:
    """The bodies and the gripper; :mod:`gtpmip.robots.warehouse.executor` drives it through a plan."""

    def __init__(self, robot_xy: np.ndarray, boxes_xy: np.ndarray, config: SimConfig, box_side: float):
        self.config = config
        self.box_side = box_side
        self.space = pymunk.Space()
        self.space.iterations = config.iterations
        self.space.gravity = (0.0, 0.0)
        self.space.collision_slop = 1e-3  # pymunk's default 0.1 assumes pixels; here it would be 10 cm of overlap
        self.robot = pymunk.Body(config.robot_mass, math.inf)
        self.robot.position = tuple(robot_xy)
        self.robot.velocity_func = _no_damping
        self.robot_shape = pymunk.Circle(self.robot, config.robot_radius)
        self.robot_shape.friction = config.box_friction
        self.robot_shape.filter = self._filter(_CARRIED, _ROBOT_GROUP)
        self.space.add(self.robot, self.robot_shape)
        g = 9.81
        self._rest = _floor_friction(config.floor_friction * g, 6.0 * config.floor_friction * g / box_side)
        self.boxes: list[pymunk.Body] = []
        self.box_shapes: list[pymunk.Poly] = []
        for xy in boxes_xy:
            body = pymunk.Body(config.box_mass, pymunk.moment_for_box(config.box_mass, (box_side, box_side)))
            body.position = tuple(xy)
            body.velocity_func = self._rest
            shape = pymunk.Poly.create_box(body, (box_side, box_side))
            shape.friction = config.box_friction
            shape.filter = self._filter(_FLOOR, 0)
            self.space.add(body, shape)
            self.boxes.append(body)
            self.box_shapes.append(shape)
        self.status = np.full(len(self.boxes), WAITING, dtype=np.int8)
        for i in self.stacked(boxes_xy, box_side):
            self.box_shapes[i].filter = self._filter(_STACKED, 0)
        self.gripper: Gripper | None = None
        self.held: int | None = None
        self._unfiltered_pending: set[int] = set()

    def _filter(self, category: int, group: int) -> pymunk.ShapeFilter:
        """Resting boxes meet resting boxes; the robot and its load meet them only with ``solid_robot``."""
        solid = _CARRIED if self.config.solid_robot else 0
        if category == _FLOOR:
            mask = _FLOOR | solid
        elif category == _STACKED:
            mask = solid
        else:
            mask = _FLOOR if self.config.solid_robot else 0
        return pymunk.ShapeFilter(group=group, categories=category, mask=mask)

    @staticmethod
    def stacked(boxes_xy: np.ndarray, side: float) -> list[int]:
        """Boxes that start overlapping another: a stack, which touches no box until picked from it."""
        d = np.abs(boxes_xy[:, None, :] - boxes_xy[None, :, :]).max(axis=2) if len(boxes_xy) else np.zeros((0, 0))
        np.fill_diagonal(d, math.inf)
        return [i for i in range(len(boxes_xy)) if (d[i] < side).any()]

    # -- state -------------------------------------------------------------------------------
    def robot_xy(self) -> np.ndarray:
        return np.array(self.robot.position)

    def box_xy(self, i: int) -> np.ndarray:
        return np.array(self.boxes[i].position)

    def poses(self) -> np.ndarray:
        """(B, 3): x, y, angle of every box."""
        return np.array([(b.position.x, b.position.y, b.angle) for b in self.boxes]).reshape(-1, 3)

    # -- gripper -----------------------------------------------------------------------------
    def grasp(self, i: int) -> None:
        """Close the hand on box ``i`` where it is now; the hand then starts at the box's centre."""
        self.held = i
        self.status[i] = HELD
        self.box_shapes[i].filter = self._filter(_CARRIED, _ROBOT_GROUP)
        self._unfiltered_pending.discard(i)
        self.boxes[i].velocity_func = _no_damping
        self.gripper = Gripper(self.space, self.robot, self.boxes[i], self.box_xy(i) - self.robot_xy())

    def move_hand(self, hand: np.ndarray) -> None:
        if self.gripper is not None:
            self.gripper.move_hand(hand)

    def release(self) -> list[tuple[int, float]]:
        """Open the hand: the box rests on the floor again, and collides with the robot once clear of it.

        Returns the resting boxes it was set down overlapping, with the depth of each overlap (m).
        """
        if self.gripper is None or self.held is None:
            return []
        i = self.held
        self.gripper.release()
        self.gripper, self.held = None, None
        self.status[i] = PLACED
        self.boxes[i].velocity_func = self._rest
        self.box_shapes[i].filter = self._filter(_FLOOR, _ROBOT_GROUP)
        self._unfiltered_pending.add(i)
        overlaps = []
        for hit in self.space.shape_query(self.box_shapes[i]):
            if hit.shape in self.box_shapes and hit.contact_point_set.points:
                depth = -min(p.distance for p in hit.contact_point_set.points)
                overlaps.append((self.box_shapes.index(hit.shape), depth))
        return overlaps

    # -- stepping ----------------------------------------------------------------------------
    def step(self, robot_velocity: np.ndarray, dt: float) -> None:
        self.robot.velocity = tuple(robot_velocity)
        self.space.step(dt)
        for i in list(self._unfiltered_pending):
            # Clear of the robot disc: the box's outline is at least a radius from the robot's centre.
            # (Shape.shapes_collide asserts inside pymunk 7.4 when two shapes do not touch.)
            if self.box_shapes[i].point_query(self.robot.position).distance >= self.config.robot_radius:
                self.box_shapes[i].filter = self._filter(_FLOOR, 0)
                self._unfiltered_pending.discard(i)
