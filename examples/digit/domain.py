"""The Digit pick-and-place domain in the Python DSL, with stance regions from the IK as guards.

State: ``robot`` (the stance position, x-y), ``heading`` (its yaw) and
``pose[i]`` (an item's centre, x-y-z).  Each action walks *and* acts: the
robot walks from where it stands by ``v`` to a new stance (so one action per
pick or place keeps the horizon short; the objective is the walked distance)
and then picks or places with the grasp angle ``theta``:

* ``pick_<surface>(i)``: the item stands on that surface; the new stance and
  ``theta`` lie in the stance region fitted by the IK for the item's height
  (:mod:`gtpmip.robots.digit.regions`), turned to the surface's heading;
* ``place_<surface>(i)``: the same for the placement point ``g`` (on the
  surface), which becomes the item's pose.

Two continuous constraints make the grasp realisable, as in the paper:

* stance-pose: ``(u, v, phi)`` of the item seen from the stance inside the
  region (affine, because the heading of each action is fixed: one heading
  per furniture face, the robot facing it);
* grasp-angle: ``|theta - heading| <= GRASP_CONE``: the pinch axis within
  20 degrees of the items' side faces (the items stand square to the
  furniture), so the hands squeeze faces, not edges.

The robot stays in the scene's aisle at every step (``always``); the aisle is
convex, so straight walks between stances stay in it too.

(No ``from __future__ import annotations`` here: the actions' parameter
annotations, ``i: dd.Item``, must be evaluated where the actions are made.)
"""

from dataclasses import dataclass, field

from gtpmip.dsl import Domain, Vec, between
from gtpmip.dsl.model import ActionHandle, LiftedVariable, PredicateHandle, TypeHandle
from gtpmip.robots.digit.regions import Region, StanceRegions, load_regions

from .scene import ITEM_WIDTH, Scene, Surface

GRASP_CONE = 0.35   # rad: the grasp-angle constraint
WALK_MAX = 4.0      # m per action along each axis (the aisle is smaller: any stance in one walk)


@dataclass
class DigitDomain:
    domain: Domain
    scene: Scene
    Item: TypeHandle
    handempty: PredicateHandle
    holding: PredicateHandle
    on: PredicateHandle
    robot: object
    heading: object
    pose: LiftedVariable
    picks: dict[str, ActionHandle] = field(default_factory=dict)
    places: dict[str, ActionHandle] = field(default_factory=dict)


def region_rows(region: Region, yaw: float, obj_xy, stance_xy, theta) -> list:
    """The stance-pose constraint: the fitted polytope turned to ``yaw``, affine in its arguments."""
    M, k, c = region.world_rows(yaw)
    d0, d1 = obj_xy[0] - stance_xy[0], obj_xy[1] - stance_xy[1]
    return [float(M[i, 0]) * d0 + float(M[i, 1]) * d1 + float(k[i]) * theta <= float(c[i])
            for i in range(len(c))]


def digit_domain(scene: Scene, regions: StanceRegions | None = None) -> DigitDomain:
    """Build the domain for a scene: one pick and one place action per surface."""
    regions = regions or load_regions()
    dom = Domain(f"digit_{scene.name}")
    Item = dom.type("item")
    Surf = dom.type("surface")
    handempty = dom.predicate("handempty")
    holding = dom.predicate("holding", Item)
    on = dom.predicate("on", Item, Surf)
    robot = dom.variable("robot", shape=2)
    heading = dom.variable("heading")
    pose = dom.variable("pose", Item, shape=3)
    dd = DigitDomain(dom, scene, Item, handempty, holding, on, robot, heading, pose)
    for surf in scene.surfaces:
        const = dom.constant(surf.name, Surf)
        region = regions.at(surf.item_z, ITEM_WIDTH)
        dd.picks[surf.name] = dom.action(_pick(dd, surf, const, region))
        dd.places[surf.name] = dom.action(_place(dd, surf, const, region))
    return dd


def _walk_and_grasp(a, dd: DigitDomain, surf: Surface):
    """Controls shared by pick and place: the walk ``v`` and the grasp angle ``theta`` (with its cone)."""
    v = a.control("v", shape=2, lower=-WALK_MAX, upper=WALK_MAX)
    theta = a.control("theta", lower=surf.yaw - GRASP_CONE, upper=surf.yaw + GRASP_CONE)
    a.requires(between(surf.yaw - GRASP_CONE, theta, surf.yaw + GRASP_CONE))
    stance = dd.robot + v
    a.sets(dd.robot, stance)
    a.sets(dd.heading, surf.yaw)
    return stance, theta


def _pick(dd: DigitDomain, surf: Surface, const: str, region: Region):
    def pick(a, i: dd.Item):
        stance, theta = _walk_and_grasp(a, dd, surf)
        a.requires(dd.handempty, dd.on(i, const), *region_rows(region, surf.yaw, dd.pose[i], stance, theta))
        a.causes(dd.holding(i), ~dd.handempty, ~dd.on(i, const))

    pick.__name__ = f"pick_{surf.name}"
    return pick


def _place(dd: DigitDomain, surf: Surface, const: str, region: Region):
    def place(a, i: dd.Item):
        stance, theta = _walk_and_grasp(a, dd, surf)
        g = a.control("g", shape=2, lower=[surf.x[0], surf.y[0]], upper=[surf.x[1], surf.y[1]])
        a.requires(dd.holding(i), between(surf.x[0], g[0], surf.x[1]), between(surf.y[0], g[1], surf.y[1]),
                   *region_rows(region, surf.yaw, g, stance, theta))
        a.causes(dd.handempty, dd.on(i, const), ~dd.holding(i))
        a.sets(dd.pose[i], Vec([g[0], g[1], surf.item_z]))

    place.__name__ = f"place_{surf.name}"
    return place
