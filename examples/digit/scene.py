"""The rooms of the Digit examples: furniture, the surfaces items stand on, and the aisle.

A :class:`Surface` is one board or table top that the robot works at from
one side: it knows the rectangle where items may stand, its height, and the
heading the robot takes there (facing the furniture).  The robot walks only
inside the :class:`Scene`'s aisle, a convex rectangle beside the furniture,
so a straight walk between two stances never crosses a shelf or a table.

The scene also goes into the plan JSON (``plan.checks["scene"]``) so that the
replay can draw the furniture from the plan file alone.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

ITEM_HEIGHT = 0.16   # grocery items: boxes 0.08 wide (the pinch width), 0.16 tall
ITEM_WIDTH = 0.08


@dataclass(frozen=True)
class Surface:
    """Where items stand: an axis-aligned rectangle at height ``top``, worked at with heading ``yaw``."""

    name: str
    x: tuple[float, float]
    y: tuple[float, float]
    top: float
    yaw: float

    @property
    def item_z(self) -> float:
        """Height of the centre of an item standing here."""
        return round(self.top + ITEM_HEIGHT / 2, 6)

    def holds(self, xy) -> bool:
        return self.x[0] <= xy[0] <= self.x[1] and self.y[0] <= xy[1] <= self.y[1]


@dataclass(frozen=True)
class Block:
    """A box to draw (shelf sides and boards, table top and legs): centre, size, colour."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]
    color: int


@dataclass(frozen=True)
class Scene:
    name: str
    surfaces: tuple[Surface, ...]
    blocks: tuple[Block, ...]
    aisle: tuple[tuple[float, float], tuple[float, float]]   # (x range, y range) the robot stays in
    start: tuple[float, float]

    def surface(self, name: str) -> Surface:
        for s in self.surfaces:
            if s.name == name:
                return s
        raise KeyError(f"scene '{self.name}' has no surface '{name}' (it has "
                       f"{', '.join(s.name for s in self.surfaces)})")

    def to_dict(self) -> dict:
        return asdict(self)


WOOD, TABLE, LEG = 0x8B5A2B, 0xC8A165, 0x5C4033


def shelf(x_front: float, y: tuple[float, float], boards: tuple[float, ...], depth: float = 0.35):
    """A shelf against the west wall, open towards +x: boards at the given heights, and its surfaces."""
    cx = x_front - depth / 2
    blocks = [Block((cx, y[0] - 0.01, 0.65), (depth, 0.02, 1.3), WOOD),
              Block((cx, y[1] + 0.01, 0.65), (depth, 0.02, 1.3), WOOD),
              Block((x_front - depth + 0.01, (y[0] + y[1]) / 2, 0.65), (0.02, y[1] - y[0], 1.3), WOOD)]
    names = ("shelf_low", "shelf_high") if len(boards) == 2 else tuple(f"shelf_{i}" for i in range(len(boards)))
    surfaces = []
    for name, h in zip(names, boards):
        blocks.append(Block((cx, (y[0] + y[1]) / 2, h - 0.01), (depth, y[1] - y[0], 0.02), WOOD))
        surfaces.append(Surface(name, (x_front - depth + 0.05, x_front - 0.05), (y[0] + 0.05, y[1] - 0.05),
                                h, math.pi))
    return blocks, surfaces


def table(name: str, x: tuple[float, float], y: tuple[float, float], top: float, yaw: float,
          reach: float = 0.25):
    """A table worked at from the side the heading ``yaw`` faces; items stand within ``reach`` of that edge."""
    blocks = [Block(((x[0] + x[1]) / 2, (y[0] + y[1]) / 2, top - 0.02), (x[1] - x[0], y[1] - y[0], 0.04), TABLE)]
    for lx in (x[0] + 0.04, x[1] - 0.04):
        for ly in (y[0] + 0.04, y[1] - 0.04):
            blocks.append(Block((lx, ly, (top - 0.04) / 2), (0.04, 0.04, top - 0.04), LEG))
    c, s = round(math.cos(yaw)), round(math.sin(yaw))
    sx = (x[0] + 0.05, x[0] + reach) if c > 0 else (x[1] - reach, x[1] - 0.05) if c < 0 else (x[0] + 0.05, x[1] - 0.05)
    sy = (y[0] + 0.05, y[0] + reach) if s > 0 else (y[1] - reach, y[1] - 0.05) if s < 0 else (y[0] + 0.05, y[1] - 0.05)
    return blocks, [Surface(name, sx, sy, top, yaw)]


def stocking_room() -> Scene:
    """Shelf (boards at 0.75 and 1.05 m) on the west wall, a side table (0.72 m) to the east."""
    b1, s1 = shelf(0.0, (-0.9, 0.9), (0.75, 1.05))
    b2, s2 = table("side_table", (1.7, 2.3), (-0.6, 0.6), 0.72, 0.0)
    return Scene("stocking_room", tuple(s1 + s2), tuple(b1 + b2), ((0.2, 1.5), (-1.0, 1.0)), (0.8, 0.0))


def dining_room() -> Scene:
    """The same shelf, and a dinner table (0.72 m) to the north worked at from its south side."""
    b1, s1 = shelf(0.0, (-0.9, 0.9), (0.75, 1.05))
    b2, s2 = table("dinner_table", (0.4, 1.8), (1.3, 2.1), 0.72, math.pi / 2)
    return Scene("dining_room", tuple(s1 + s2), tuple(b1 + b2), ((0.2, 1.9), (-0.9, 1.1)), (0.8, 0.0))
