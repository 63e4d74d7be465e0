"""Replay a Digit plan in meshcat: walking, reaching, pinching and carrying, with the room drawn.

The motion is kinematic, solved frame by frame with the same PlaCo
whole-body IK as the stance check (:class:`gtpmip.robots.digit.ik.WholeBodyIK`),
warm-started from the previous frame:

* **walking** is a quasi-static gait: footsteps at most :data:`STEP_LENGTH`
  apart (and :data:`STEP_TURN` of turn) along the straight route between
  stances; before each step the CoM shifts over the stance foot, and while
  the other foot swings (lifted :data:`LIFT` on a sine arc) the CoM is held
  inside that one sole.  It is slower than Digit's dynamic walk, but every
  frame is statically balanced, which PlaCo's LIPM walk pattern generator
  would only give after tuning its dynamics to this hand-made model; the
  issue asks for the plan's route and stances, which this shows exactly;
* **reaching** moves the hands on straight lines to a pre-grasp 10 cm back
  along the planned approach, then straight in to the pinch points with the
  grasp's approach constraint on (as in the stance check), and back out;
* **carrying**: between pick and place the item sits between the hands, and
  the hands hold it in front of the torso while walking.

Two outputs: :func:`view_live` sends it to a meshcat server and returns the
URL; :func:`export_html` writes a self-contained page with the animation (the
scene recorded without a server and packed with meshcat's viewer script).
"""

from __future__ import annotations

import base64
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .check import grasp_steps
from .ik import REST_HANDS, Grasp, Stance, WholeBodyIK, _se2, feet_frames, support_polygon
from .model import HAND_RADIUS
from .plan_format import ReplayError, check_replay_plan
from .regions import ITEM_WIDTH

STEP_LENGTH = 0.25      # m between successive footsteps
STEP_TURN = 0.35        # rad of heading per footstep
LIFT = 0.06             # swing foot height
FPS = 20
SHIFT_FRAMES, SWING_FRAMES, REACH_FRAMES, APPROACH_FRAMES, HOLD_FRAMES = 5, 8, 10, 6, 4
PRE_GRASP = 0.10        # m back along the approach direction before pinching
IK_ITERATIONS = 30      # per frame, warm-started (12 left the feet up to 2 mm off the floor at full reach)
ITEM_SIZE = (ITEM_WIDTH, ITEM_WIDTH, 0.16)
CARRY = (0.30, 1.00)    # carried item: ahead of the stance, height
ITEM_COLORS = (0xD9534F, 0x5BC0DE, 0x5CB85C, 0xF0AD4E, 0x9B59B6, 0x34495E)


CAMERA_OFFSET = (2.6, -2.6, 2.0)   # from the robot's start (world x-y-z), looking at it


def camera_pose(scene: dict) -> tuple[np.ndarray, np.ndarray]:
    """(view centre, camera offset from it): the camera looks at the robot's start, 0.8 m up."""
    x, y = scene["start"]
    return np.array([x, y, 0.8]), np.array(CAMERA_OFFSET)


@dataclass
class Frame:
    q: np.ndarray
    items: dict[str, np.ndarray]       # item name -> 4x4 world pose


@dataclass
class Timeline:
    """The animation: one configuration and the items' poses per frame, at :data:`FPS`."""

    frames: list[Frame] = field(default_factory=list)
    marks: list[tuple[int, str]] = field(default_factory=list)   # (frame, what starts there)


def _lerp(a, b, s):
    return (1 - s) * np.asarray(a, float) + s * np.asarray(b, float)


def _interp_stance(a: Stance, b: Stance, s: float) -> Stance:
    dyaw = math.remainder(b.yaw - a.yaw, 2 * math.pi)
    return Stance(a.x + s * (b.x - a.x), a.y + s * (b.y - a.y), a.yaw + s * dyaw)


class Replayer:
    """Builds the :class:`Timeline` of a plan dictionary that :func:`check_replay_plan` accepted (see
    :mod:`gtpmip.robots.digit.check` for its conventions)."""

    def __init__(self, plan: dict, ik: WholeBodyIK | None = None, width: float = ITEM_WIDTH):
        self.ik = ik or WholeBodyIK()
        self.plan, self.width = plan, width
        state = plan["initial_state"]  # its fields checked by check_replay_plan
        x, y = state["robot"]
        self.stance = Stance(float(x), float(y), float(state.get("heading", 0.0)))
        self.items = {name[5:-1]: _se2(v[0], v[1], 0.0, v[2]) for name, v in state.items() if name.startswith("pose(")}
        self.carrying: str | None = None
        self.timeline = Timeline()
        self.ik.place_standing(self.stance)
        self.left, self.right = feet_frames(self.stance)

    # ---- frames
    def _frame(self, **solve) -> None:
        self.ik.solve(self.left, self.right, iterations=IK_ITERATIONS, **solve)
        items = dict(self.items)
        if self.carrying is not None:
            lh = self.ik.robot.get_T_world_frame("left_hand")[:3, 3]
            rh = self.ik.robot.get_T_world_frame("right_hand")[:3, 3]
            mid, axis = (lh + rh) / 2, lh - rh
            items[self.carrying] = _se2(mid[0], mid[1], math.atan2(axis[1], axis[0]) - math.pi / 2, mid[2])
        self.timeline.frames.append(Frame(self.ik.robot.state.q.copy(), items))

    def _carry_hands(self, frame: np.ndarray):
        if self.carrying is None:
            return None
        half = self.width / 2 + HAND_RADIUS
        return tuple((frame @ np.array([CARRY[0], s * half, CARRY[1], 1.0]))[:3] for s in (1, -1))

    def _mid_frame(self) -> np.ndarray:
        mid = (self.left[:3, 3] + self.right[:3, 3]) / 2
        yaw = math.atan2(self.left[1, 0] + self.right[1, 0], self.left[0, 0] + self.right[0, 0])
        return _se2(mid[0], mid[1], yaw)

    def _shift(self, target_xy) -> None:
        """Double support: move the CoM to ``target_xy`` (over the next stance foot, or between the feet)."""
        start = self.ik.robot.com_world()[:2]
        for k in range(1, SHIFT_FRAMES + 1):
            self._frame(com=_lerp(start, target_xy, k / SHIFT_FRAMES), hands=self._carry_hands(self._mid_frame()))

    def _step(self, side: str, target: np.ndarray) -> None:
        """One footstep of foot ``side`` to the sole frame ``target``: shift, then swing on a sine arc."""
        stance_foot = self.right if side == "left" else self.left
        self._shift(stance_foot[:2, 3])
        sole = support_polygon(stance_foot, stance_foot)
        start = (self.left if side == "left" else self.right).copy()
        y0 = math.atan2(start[1, 0], start[0, 0])
        y1 = math.atan2(target[1, 0], target[0, 0])
        for k in range(1, SWING_FRAMES + 1):
            s = k / SWING_FRAMES
            T = _se2(*_lerp(start[:2, 3], target[:2, 3], s), y0 + s * math.remainder(y1 - y0, 2 * math.pi),
                     LIFT * math.sin(math.pi * s))
            if side == "left":
                self.left = T
            else:
                self.right = T
            self._frame(polygon=sole, com=stance_foot[:2, 3], hands=self._carry_hands(self._mid_frame()))

    def walk(self, goal: Stance) -> None:
        """Footsteps from the current stance to ``goal`` (both feet end side by side at the goal)."""
        a = self.stance
        dist = math.hypot(goal.x - a.x, goal.y - a.y)
        turn = abs(math.remainder(goal.yaw - a.yaw, 2 * math.pi))
        n = max(math.ceil(dist / STEP_LENGTH), math.ceil(turn / STEP_TURN))
        if n == 0:
            return
        self.timeline.marks.append((len(self.timeline.frames), f"walk {dist:.2f} m"))
        side = "left"
        for k in range(1, n + 1):
            left, right = feet_frames(_interp_stance(a, goal, k / n))
            self._step(side, left if side == "left" else right)
            side = "right" if side == "left" else "left"
        left, right = feet_frames(goal)
        self._step(side, left if side == "left" else right)
        self._shift(((left + right) / 2)[:2, 3])
        self.stance = goal

    def reach(self, grasp: Grasp, item: str, pick: bool) -> None:
        """Hands to a pre-grasp :data:`PRE_GRASP` back along the approach, straight in to the pinch
        (the approach constraint on), pinch or release, straight back out, then to carrying or rest."""
        self.timeline.marks.append((len(self.timeline.frames), f"{'pick' if pick else 'place'} {item}"))
        a, _ = grasp.axes()
        centre = np.asarray(grasp.center, float)
        pre = Grasp(tuple(centre - PRE_GRASP * a), grasp.angle, grasp.width)
        self._hands_to(pre.hand_targets())
        self._approach(pre, grasp)
        for _ in range(HOLD_FRAMES):
            self._frame(grasp=grasp)
        if pick:
            self.carrying = item
        else:
            self.carrying = None
            self.items[item] = _se2(grasp.center[0], grasp.center[1], grasp.angle, grasp.center[2])
        self._approach(grasp, pre)
        rest = self._carry_hands(self.stance.frame()) or tuple(
            (self.stance.frame() @ np.array([*REST_HANDS[k], 1.0]))[:3] for k in (0, 1))
        self._hands_to(rest)

    def _hands_to(self, goal) -> None:
        """Hands on straight lines from where they are to ``goal`` (left, right)."""
        rob = self.ik.robot
        start = [rob.get_T_world_frame(f"{s}_hand")[:3, 3].copy() for s in ("left", "right")]
        for k in range(1, REACH_FRAMES + 1):
            self._frame(hands=tuple(_lerp(p, q, k / REACH_FRAMES) for p, q in zip(start, goal)))

    def _approach(self, a: Grasp, b: Grasp) -> None:
        """The pinch moved straight from grasp ``a`` to grasp ``b``, forearms held on the approach."""
        for k in range(1, APPROACH_FRAMES + 1):
            c = _lerp(a.center, b.center, k / APPROACH_FRAMES)
            self._frame(grasp=Grasp(tuple(c), b.angle, b.width))

    def run(self) -> Timeline:
        self._frame()
        for t, action, item, stance, grasp in grasp_steps(self.plan, self.width):
            self.walk(stance)
            self.reach(grasp, item, action.startswith("pick"))
        for _ in range(HOLD_FRAMES):
            self._frame()
        return self.timeline


# --------------------------------------------------------------------------- meshcat


def _geometry(go):
    """The meshcat object for one URDF visual, and the transform from its frame to meshcat's."""
    import meshcat.geometry as mg

    kind = type(go.geometry).__name__
    color = int(np.dot(np.round(np.asarray(go.meshColor[:3]) * 255).astype(int), [65536, 256, 1]))
    material = mg.MeshLambertMaterial(color=color)
    fix = np.eye(4)
    if kind == "Box":
        geom = mg.Box(list(2 * np.asarray(go.geometry.halfSide)))
    elif kind == "Cylinder":
        geom = mg.Cylinder(2 * go.geometry.halfLength, go.geometry.radius)
        fix[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # meshcat's cylinders lie along y, URDF's along z
    elif kind == "Sphere":
        geom = mg.Sphere(go.geometry.radius)
    else:
        raise ReplayError(f"visual '{go.name}': shape {kind} is not drawn (the model uses boxes, cylinders, spheres)")
    return geom, material, fix


class _Drawing:
    """Puts the room, the items and Digit into a meshcat visualizer and animates them."""

    def __init__(self, vis, plan: dict, timeline: Timeline, ik: WholeBodyIK):
        import pinocchio as pin

        self.vis, self.plan, self.timeline, self.ik = vis, plan, timeline, ik
        self.model, self.vmodel = ik.robot.model, ik.robot.visual_model
        self.data, self.vdata = pin.Data(self.model), pin.GeometryData(self.vmodel)
        self.pin = pin
        self.geoms = [(f"world/digit/{go.name}", *_geometry(go)) for go in self.vmodel.geometryObjects]

    def robot_poses(self, q: np.ndarray) -> list[np.ndarray]:
        self.pin.forwardKinematics(self.model, self.data, q)
        self.pin.updateGeometryPlacements(self.model, self.data, self.vmodel, self.vdata)
        return [self.vdata.oMg[i].homogeneous @ fix for i, (_, _, _, fix) in enumerate(self.geoms)]

    def draw(self, play: bool = True) -> None:
        import meshcat.animation as ma
        import meshcat.geometry as mg

        vis = self.vis
        vis.delete()
        scene = self.plan["checks"]["scene"]
        for i, block in enumerate(scene["blocks"]):
            T = np.eye(4)
            T[:3, 3] = block["center"]
            vis[f"world/room/block{i}"].set_object(mg.Box(block["size"]),
                                                   mg.MeshLambertMaterial(color=block["color"]))
            vis[f"world/room/block{i}"].set_transform(T)
        first = self.timeline.frames[0]
        names = sorted(first.items)
        for k, name in enumerate(names):
            vis[f"world/items/{name}"].set_object(mg.Box(list(ITEM_SIZE)),
                                            mg.MeshLambertMaterial(color=ITEM_COLORS[k % len(ITEM_COLORS)]))
        for (path, geom, mat, _) in self.geoms:
            vis[path].set_object(geom, mat)
        self._pose(vis, first)
        self.camera(scene)
        anim = ma.Animation(default_framerate=FPS)
        for i, frame in enumerate(self.timeline.frames):
            with anim.at_frame(vis, i) as f:
                self._pose(f, frame)
        vis.set_animation(anim, play=play, repetitions=1)

    def _pose(self, target, frame: Frame) -> None:
        for (path, *_), T in zip(self.geoms, self.robot_poses(frame.q)):
            target[path].set_transform(T)
        for name, T in frame.items.items():
            target[f"world/items/{name}"].set_transform(T)

    def camera(self, scene: dict) -> None:
        """Show the view centre of :func:`camera_pose` at the screen centre, seen from its offset.

        meshcat's orbit controls always look at the origin, so the drawing (under ``world``) is
        shifted to put the view centre there; the camera sits at the offset (its frame is y-up)."""
        centre, offset = camera_pose(scene)
        T = np.eye(4)
        T[:3, 3] = -centre
        self.vis["world"].set_transform(T)
        grid = np.eye(4)
        grid[2, 3] = -centre[2]
        self.vis["/Grid"].set_transform(grid)             # meshcat's grid back on the floor
        self.vis["/Axes"].set_property("visible", False)  # its axes would stand inside the robot
        self.vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(offset[0]), float(offset[2]), float(-offset[1])])


class _Recorder:
    """A stand-in for meshcat's server window: keeps the scene tree so it can be written as a page."""

    def __init__(self):
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()

    def send(self, command) -> None:
        import umsgpack
        from meshcat.servers.tree import SceneTree, find_node

        data = command.lower()
        path = [p for p in data["path"].split("/") if p]
        blob = umsgpack.packb(data)
        kind = data["type"]
        if kind == "delete":
            if path:
                find_node(self.tree, path[:-1]).pop(path[-1], None)
            else:
                self.tree = SceneTree()
            return
        node = find_node(self.tree, path)
        if kind == "set_object":
            node.object, node.properties = blob, []
        elif kind == "set_transform":
            node.transform = blob
        elif kind == "set_property":
            node.properties.append(blob)
        elif kind == "set_animation":
            node.animation = blob

    def html(self) -> str:
        from meshcat.servers.tree import walk
        from meshcat.servers.zmqserver import VIEWER_ROOT

        blobs, animations = [], []
        for node in walk(self.tree):  # objects first, the animation (kept at the root) once they exist
            blobs += ([node.object] if node.object is not None else []) + list(node.properties)
            blobs += [node.transform] if node.transform is not None else []
            animations += [node.animation] if node.animation is not None else []
        blobs += animations
        commands = "\n".join(
            'await viewer.handle_command_bytearray(Uint8Array.from(atob("%s"), c => c.charCodeAt(0)));'
            % base64.b64encode(b).decode("ascii") for b in blobs)
        script = Path(VIEWER_ROOT, "main.min.js").read_text(encoding="utf-8")
        return (PAGE.replace("@@SCRIPT@@", script.replace("</script>", "<\\/script>"))
                .replace("@@COMMANDS@@", commands))


PAGE = """<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>gtpmip: Digit plan replay</title>
<style>body { margin: 0; } #meshcat-pane { width: 100vw; height: 100vh; overflow: hidden; }</style>
</head><body><div id="meshcat-pane"></div>
<script>@@SCRIPT@@</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(async function () {
@@COMMANDS@@
document.body.setAttribute("data-scene-ready", "1");
})();
</script></body></html>
"""


def build_timeline(plan: dict, ik: WholeBodyIK | None = None) -> tuple[Timeline, WholeBodyIK]:
    check_replay_plan(plan)
    ik = ik or WholeBodyIK()
    return Replayer(plan, ik).run(), ik


def export_html(plan: dict, path: str | os.PathLike, play: bool = True, ik: WholeBodyIK | None = None,
                show_robot: bool = True, timeline: Timeline | None = None) -> Path:
    """Write the self-contained replay page (no server needed to open it).

    ``play=False`` leaves it at the first frame (the browser test's fixed picture);
    ``show_robot=False`` hides Digit (the same picture's background)."""
    import meshcat

    if timeline is None or ik is None:
        timeline, ik = build_timeline(plan, ik)
    else:
        check_replay_plan(plan)
    recorder = _Recorder()
    vis = meshcat.Visualizer(window=recorder)
    _Drawing(vis, plan, timeline, ik).draw(play=play)
    if not show_robot:
        vis["world/digit"].set_property("visible", False)
    out = Path(path)
    out.write_text(recorder.html(), encoding="utf-8")
    return out


def view_live(plan: dict, ik: WholeBodyIK | None = None):
    """Send the replay to a new meshcat server; returns (visualizer, URL).  The server lives while the
    visualizer does."""
    import meshcat

    timeline, ik = build_timeline(plan, ik)
    vis = meshcat.Visualizer()
    _Drawing(vis, plan, timeline, ik).draw(play=True)
    return vis, vis.url()
