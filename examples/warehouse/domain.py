"""The paper's warehouse domain (HPD ``westbrick``) written in the Python DSL.

A mobile robot (a point ``robot`` in the plane) moves with a bounded velocity
per step, picks a box when within 0.5 of it, carries it (the box travels with
the robot), and places it at a point ``g`` within 0.5 of the robot; ``g`` is a
continuous parameter of ``place`` that the optimiser chooses.
"""

from __future__ import annotations

from dataclasses import dataclass

from gtpmip.dsl import Domain, sum_squares
from gtpmip.dsl.model import ActionHandle, LiftedVariable, PredicateHandle, TypeHandle

REACH = 0.5  # the pick/place guard's radius, as in the authors' files


@dataclass
class Warehouse:
    domain: Domain
    Box: TypeHandle
    handempty: PredicateHandle
    holding: PredicateHandle
    laid: PredicateHandle
    robot: object
    pose: LiftedVariable
    pick: ActionHandle
    place: ActionHandle
    move: ActionHandle
    move_holding: ActionHandle


def warehouse(name: str = "westbrick", laid: str = "laid", vmin: float = -1.5, vmax: float = 1.5) -> Warehouse:
    """Build the domain; ``laid`` names the 'placed' predicate (the ``serve`` task calls it ``stocked``)."""
    wh = Domain(name)
    Box = wh.type("box")
    handempty = wh.predicate("handempty")
    holding = wh.predicate("holding", Box)
    placed = wh.predicate(laid, Box)
    robot = wh.variable("robot", shape=2)
    pose = wh.variable("pose", Box, shape=2)

    @wh.action
    def pick(a, b: Box):
        a.requires(handempty, sum_squares(robot - pose[b]) <= REACH ** 2)
        a.causes(holding(b), ~handempty, ~placed(b))
        a.sets(pose[b], robot)

    @wh.action
    def place(a, b: Box):
        g = a.control("g", shape=2)
        a.requires(holding(b), ~placed(b), sum_squares(robot - g) <= REACH ** 2)
        a.causes(handempty, placed(b), ~holding(b))
        a.sets(pose[b], g)

    @wh.action
    def move(a):
        v = a.control("v", shape=2, lower=vmin, upper=vmax)
        a.requires(handempty)
        a.causes(handempty)
        a.sets(robot, robot + v)

    @wh.action
    def move_holding(a, b: Box):
        v = a.control("v", shape=2, lower=vmin, upper=vmax)
        a.requires(holding(b))
        a.causes(holding(b))
        a.sets(robot, robot + v)
        a.sets(pose[b], robot + v)

    return Warehouse(wh, Box, handempty, holding, placed, robot, pose, pick, place, move, move_holding)
