"""The two Digit tasks of the paper as DSL problems: shelf stocking and table serving.

* ``shelf_stocking``: four grocery items stand on a side table; each goes to a
  given place on the shelf, two on the low board (0.75 m) and two on the high
  one (1.05 m).
* ``table_serving``: three items stand on the shelf (both boards); each goes
  to its place in a given arrangement on the dinner table.
* ``shelf_stocking_6``: six items, three per board (a larger instance for timing).

Both minimise the distance walked (the sum of the walks' Euclidean lengths),
and the robot stays in the aisle.  The order of the items is free.
"""

from __future__ import annotations

from dataclasses import dataclass

from gtpmip.dsl import between, delta, norm
from gtpmip.dsl.model import Problem

from .domain import DigitDomain, digit_domain
from .scene import Scene, dining_room, stocking_room

Move = tuple[str, str, tuple[float, float], str, tuple[float, float]]  # item, from, xy, to, xy


@dataclass
class DigitTask:
    """A problem with the domain (and scene) it was built on, for the IK check and the replay."""

    problem: Problem
    digit: DigitDomain


def transfer_task(name: str, scene: Scene, moves: list[Move], dd: DigitDomain | None = None) -> DigitTask:
    """Items ``(name, from surface, from xy, to surface, to xy)`` moved by Digit, least distance walked."""
    dd = dd or digit_domain(scene)
    p = dd.domain.problem(name)
    p.objects(dd.Item, *[m[0] for m in moves])
    init = [dd.handempty, dd.robot == list(scene.start), dd.heading == 0.0]
    goal = [dd.handempty]
    for item, src, xy, dst, target in moves:
        s, d = scene.surface(src), scene.surface(dst)
        for what, surf, point in (("start", s, xy), ("target", d, target)):
            if not surf.holds(point):
                raise ValueError(f"task '{name}': the {what} {point} of item '{item}' is not on surface "
                                 f"'{surf.name}' (x in {surf.x}, y in {surf.y})")
        init += [dd.on(item, src), dd.pose[item] == [xy[0], xy[1], s.item_z]]
        goal += [dd.on(item, dst), dd.pose[item] == [target[0], target[1], d.item_z]]
    p.init(*init)
    p.goal(*goal)
    (ax, ay) = scene.aisle
    p.always(between(ax[0], dd.robot[0], ax[1]), between(ay[0], dd.robot[1], ay[1]))
    p.minimize(norm(delta(dd.robot)))
    return DigitTask(p, dd)


def shelf_stocking() -> DigitTask:
    """Four items from the side table to the shelf, two per board."""
    return transfer_task("shelf_stocking", stocking_room(), [
        ("cereal", "side_table", (1.80, -0.45), "shelf_high", (-0.12, -0.30)),
        ("rice", "side_table", (1.80, -0.15), "shelf_high", (-0.12, 0.30)),
        ("pasta", "side_table", (1.80, 0.15), "shelf_low", (-0.12, -0.30)),
        ("flour", "side_table", (1.80, 0.45), "shelf_low", (-0.12, 0.30)),
    ])


def table_serving() -> DigitTask:
    """Three items from the shelf to a place setting on the dinner table."""
    return transfer_task("table_serving", dining_room(), [
        ("juice", "shelf_high", (-0.12, 0.40), "dinner_table", (1.30, 1.45)),
        ("bread", "shelf_low", (-0.12, 0.10), "dinner_table", (0.80, 1.45)),
        ("jam", "shelf_low", (-0.12, 0.60), "dinner_table", (1.05, 1.45)),
    ])


def shelf_stocking_6() -> DigitTask:
    """Six items, three per board: the same room at a size where the order matters (720 orders): 17 s to
    optimal on the skeleton of its 12 actions, 67 s with the full model (``benchmarks/digit.py``)."""
    ys = (-0.50, -0.30, -0.10, 0.10, 0.30, 0.50)
    targets = [("shelf_high", y) for y in (-0.40, 0.0, 0.40)] + [("shelf_low", y) for y in (-0.40, 0.0, 0.40)]
    return transfer_task("shelf_stocking_6", stocking_room(), [
        (f"item{k + 1}", "side_table", (1.80, y), board, (-0.12, ty))
        for k, (y, (board, ty)) in enumerate(zip(ys, targets))])


TASKS = {"shelf_stocking": shelf_stocking, "table_serving": table_serving, "shelf_stocking_6": shelf_stocking_6}
