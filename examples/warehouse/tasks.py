"""The paper's warehouse tasks as DSL problems, from the same figures as its HPD files.

A letter is a union of segments; each segment is a conjunction of rows
``lo <= a . g <= hi`` on the placement point ``g`` of ``place``.  Boxes must
end at least ``bdelta`` apart (infinity norm, see :class:`dsl.ir.Separation`).
"""

from __future__ import annotations

from dsl import any_of, between, delta, sum_squares

from .domain import Warehouse, warehouse

Row = tuple[float, tuple[float, float], float]

# Initial box positions of the authors' task files, b1 first (task 3 uses the first 9).
BOXES_TASK3 = [(-1.0, -7.0), (-5.5, -2.0), (-8.0, -4.0), (-1.0, -6.0), (-1.5, -5.0), (-2.0, -7.0),
               (-1.0, -4.0), (-0.5, -1.0), (-1.0, -5.0)]
LETTER_I: list[list[Row]] = [[(3.0, (1.0, 0.0), 3.0), (0.0, (0.0, 1.0), 5.0)]]


def segment(g, rows: list[Row]) -> list:
    """The constraints of one segment on the 2-vector ``g``."""
    out = []
    for lo, (ax, ay), hi in rows:
        out.extend(between(lo, ax * g[0] + ay * g[1], hi))
    return out


def letter_task(name: str, boxes: list[tuple[float, float]], letter: list[list[Row]],
                start=(0.1, 0.1), goal=(1.0, 6.0), bdelta: float = 0.5, wh: Warehouse | None = None):
    """A letter-building problem: every box laid on the letter, robot at ``goal``, least squared steps."""
    wh = wh or warehouse()
    p = wh.domain.problem(name)
    names = p.objects(wh.Box, *[f"b{i + 1}" for i in range(len(boxes))])
    p.init(wh.handempty, wh.robot == list(start), *[wh.pose[b] == list(xy) for b, xy in zip(names, boxes)])
    p.goal(wh.handempty, *[wh.laid(b) for b in names], wh.robot == list(goal))
    p.when(wh.place, any_of(*[segment(wh.place.g, rows) for rows in letter]))
    p.separate(wh.pose, names, bdelta)
    p.minimize(sum_squares(delta(wh.robot)))
    return p


def task3():
    """The letter I with 9 boxes (the paper's task 3, ``build_i``)."""
    return letter_task("build_i", BOXES_TASK3, LETTER_I)


def serve():
    """The paper's ``serve`` task: two items to fixed places on a table, robot back at the origin."""
    wh = warehouse("real", laid="stocked")
    p = wh.domain.problem("serve")
    b1, b2 = p.objects(wh.Box, "b1", "b2")
    p.init(wh.handempty, wh.robot == [0.1, 0.1], wh.pose[b1] == [1.3, 0.6], wh.pose[b2] == [1.1, 0.6])
    p.goal(wh.handempty, wh.laid(b1), wh.laid(b2), wh.robot == [0.0, 0.0],
           wh.pose[b1] == [2.0, -0.2], wh.pose[b2] == [2.0, -0.4])
    p.separate(wh.pose, [b1, b2], 0.05)
    p.minimize(sum_squares(delta(wh.robot)))
    return p


def two_boxes():
    """A small two-box problem: both boxes onto one segment, the robot back home."""
    segment_x2: list[list[Row]] = [[(2.0, (1.0, 0.0), 2.0), (0.0, (0.0, 1.0), 2.0)]]
    return letter_task("two_boxes", [(1.0, 1.0), (-0.5, 1.5)], segment_x2, start=(0.0, 0.0), goal=(0.0, 0.0))
