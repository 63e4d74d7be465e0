"""The project's own Digit model: a URDF of simple shapes built from the kinematic figures.

The figures (``../shared/digit_kinematics.md``) give the left side of a
serial Digit model; the right side mirrors it through the torso's x-z plane
(negate y, roll and yaw; limits negated and swapped).  :func:`urdf_text`
builds the URDF from the tables below, adding what the figures leave to the
model writer and PlaCo's humanoid tools need:

* ``trunk``: a frame at the torso origin (PlaCo's ``get_T_world_trunk``);
* ``left_foot`` / ``right_foot``: the sole frames, x forward along the toe
  roll axis, z up, :data:`SOLE_DROP` below the toe joints, with a
  :data:`FOOT_SIZE` plate (PlaCo's humanoid frames);
* ``left_hand`` / ``right_hand``: at the forearm's end, :data:`HAND_REACH`
  along its x axis, x pointing out of the hand;
* ``head_base``, ``head_pitch``, ``camera``: fixed frames in the head (Digit's
  head does not pan or tilt) so PlaCo's humanoid finds the frames it asks for.

The URDF is stored as package data (``digit.urdf``) so a fresh install loads
it without regenerating; ``python -m gtpmip.robots.digit.model`` rewrites it and a
test checks that the stored file is what this module builds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

URDF_PATH = Path(__file__).with_name("digit.urdf")

SOLE_DROP = 0.05          # sole below the toe roll/pitch axes (m); the figures leave the foot out
FOOT_SIZE = (0.20, 0.09, 0.02)   # foot plate (length, width, thickness), Digit-like
HAND_REACH = 0.23          # hand centre along the forearm's x axis ("about 0.2-0.25 m")
HAND_RADIUS = 0.035        # the hand is a sphere (no fingers)
LINK_RADIUS = 0.03         # cylinders drawn between joint origins
# Digit's head does not move: fixed frames with the names PlaCo's camera tools look for.
HEAD_FRAMES = (("head_base", (0.03, 0.0, 0.45)), ("head_pitch", (0.03, 0.0, 0.52)), ("camera", (0.11, 0.0, 0.52)))


@dataclass(frozen=True)
class JointFig:
    """One row of the figures: the child frame in the parent frame, axis sign and left limits."""

    name: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: int              # +1: about +z, -1: about -z, 0: fixed
    lower: float = 0.0
    upper: float = 0.0


# Left side, as in the figures; link names get the side prefix except the torso.
LEFT: tuple[JointFig, ...] = (
    JointFig("hip_abduction", "torso", "hip_roll", (-0.001, 0.091, 0), (1.5708, -1.19555, -1.5708), 1, -1.0472, 1.0472),
    JointFig("hip_rotation", "hip_roll", "hip_yaw", (-0.0505, 0, 0.044), (0, -1.5708, 0), 1, -0.6981, 0.6981),
    JointFig("hip_flexion", "hip_yaw", "hip_pitch", (0, 0.004, 0.068), (-1.5708, -0.7854, 3.1416), -1, -1.0472, 1.5708),
    JointFig("knee", "hip_pitch", "knee", (0.12, 0, 0.0045), (0, 0, -1.5708), 1, -1.2392, 0.8727),
    JointFig("knee_to_shin", "knee", "shin", (0.060677, 0.047406, 0), (0, 0, 0), 0),
    JointFig("shin_to_tarsus", "shin", "tarsus", (0.434759, 0.02, 0), (0, 0, 1.79769), 1, -0.8779, 1.2497),
    JointFig("toe_pitch", "tarsus", "toe_pitch", (0.408, -0.04, 0), (0, 0, 1.1956), 1, -0.7854, 0.7854),
    JointFig("toe_roll", "toe_pitch", "toe_roll", (0, 0, 0), (0, 1.5708, 0), 1, -0.6109, 0.6109),
    JointFig("shoulder_roll", "torso", "shoulder_roll", (-0.001, 0.12, 0.4), (-1.5708, -1.39626, 1.5708), 1, -1.309, 1.309),
    JointFig("shoulder_pitch", "shoulder_roll", "shoulder_pitch", (-0.00317, -0.011055, 0.0555), (1.5708, 0.7854, -0.27925), -1, -2.5307, 2.5307),
    JointFig("shoulder_yaw", "shoulder_pitch", "shoulder_yaw", (0, -0.165, -0.1), (1.5708, 0, 0), 1, -1.7453, 1.7453),
    JointFig("elbow", "shoulder_yaw", "elbow", (0, -0.0385, 0.185), (1.5708, -0.3927, 0), 1, -1.3526, 1.3526),
)

# Masses (kg) from the figures; centres of mass where given, else midway to the child joint.
MASS = {"torso": 15.03, "hip_roll": 0.915, "hip_yaw": 0.819, "hip_pitch": 6.244, "knee": 1.227,
        "shin": 0.896, "tarsus": 1.323, "toe_pitch": 0.044, "toe_roll": 0.531, "shoulder_roll": 0.535,
        "shoulder_pitch": 1.440, "shoulder_yaw": 1.065, "elbow": 0.551}
COM = {"torso": (0.0016, 0.0002, 0.2595), "elbow": (0.108, 0.0, 0.0)}

MIRROR = np.diag([1.0, -1.0, 1.0])
# Sole frame in the toe_roll frame: x_sole = z_roll (roll axis, forward), y_sole = x_roll
# (left, minus the toe pitch axis), z_sole = y_roll (up).
R_ROLL_SOLE = np.column_stack([[0, 0, 1], [1, 0, 0], [0, 1, 0]]).astype(float)


def matrix_rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF's fixed-axis roll-pitch-yaw of R = Rz(yaw) Ry(pitch) Rx(roll), pitch in [-pi/2, pi/2]."""
    p = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    if abs(math.cos(p)) < 1e-9:
        return (math.atan2(-R[1, 2], R[1, 1]), p, 0.0)
    return (math.atan2(R[2, 1], R[2, 2]), p, math.atan2(R[1, 0], R[0, 0]))


def _mirror(j: JointFig) -> JointFig:
    """The right-side joint: negate y of the origin, negate roll and yaw, negate and swap the limits."""
    x, y, z = j.xyz
    r, p, w = j.rpy
    return JointFig(j.name, j.parent, j.child, (x, -y, z), (-r, p, -w), j.axis, -j.upper, -j.lower)


def joints(side: str) -> tuple[JointFig, ...]:
    """The joints of one side, ``"left"`` or ``"right"``, as in the figures."""
    if side == "left":
        return LEFT
    if side == "right":
        return tuple(_mirror(j) for j in LEFT)
    raise ValueError(f"side must be 'left' or 'right', not {side!r}")


def actuated_joint_names() -> list[str]:
    """All non-fixed joints, left then right: 7 leg and 4 arm joints per side, 22 in all."""
    return [f"{s}_{j.name}" for s in ("left", "right") for j in LEFT if j.axis != 0]


# --------------------------------------------------------------------------- URDF text


def _f(v) -> str:
    return " ".join(f"{float(x):.6g}" for x in v)


def _origin(xyz, R: np.ndarray | None = None, rpy=None) -> str:
    rpy = rpy if rpy is not None else (matrix_rpy(R) if R is not None else (0, 0, 0))
    return f'<origin xyz="{_f(xyz)}" rpy="{_f(rpy)}"/>'


def _inertial(mass: float, com, radius: float = 0.05) -> str:
    i = 0.4 * mass * radius ** 2  # a solid sphere: the figures give no inertias
    return (f'<inertial>{_origin(com)}<mass value="{mass:.6g}"/>'
            f'<inertia ixx="{i:.6g}" ixy="0" ixz="0" iyy="{i:.6g}" iyz="0" izz="{i:.6g}"/></inertial>')


def _rod(a, b, radius: float, material: str) -> str:
    """A cylinder from point a to point b (URDF cylinders lie along their z axis)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    n = float(np.linalg.norm(d))
    if n < 1e-6:
        return ""
    z = d / n
    x = np.cross(z, [0, 0, 1.0]) if abs(z[2]) < 0.9 else np.cross(z, [1.0, 0, 0])
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    return (f'<visual>{_origin((a + b) / 2, R)}<geometry><cylinder radius="{radius}" length="{n:.6g}"/>'
            f'</geometry><material name="{material}"/></visual>')


def _box(center, size, material: str, R: np.ndarray | None = None) -> str:
    return (f'<visual>{_origin(center, R)}<geometry><box size="{_f(size)}"/></geometry>'
            f'<material name="{material}"/></visual>')


def _sphere(center, radius: float, material: str) -> str:
    return (f'<visual>{_origin(center)}<geometry><sphere radius="{radius}"/></geometry>'
            f'<material name="{material}"/></visual>')


def urdf_text() -> str:
    """The whole URDF: torso, both legs and arms from the figures, plus trunk, feet and hands."""
    links: list[str] = []
    jts: list[str] = []
    torso_vis = (_box((0.0, 0.0, 0.22), (0.2, 0.3, 0.42), "body")
                 + _sphere((0.03, 0.0, 0.52), 0.09, "head"))
    links.append(f'<link name="torso">{_inertial(MASS["torso"], COM["torso"], 0.15)}{torso_vis}</link>')
    links.append('<link name="trunk"/>')
    jts.append('<joint name="trunk_fixed" type="fixed"><parent link="torso"/><child link="trunk"/>'
               f'{_origin((0, 0, 0))}</joint>')
    for frame, xyz in HEAD_FRAMES:
        links.append(f'<link name="{frame}"/>')
        jts.append(f'<joint name="{frame}_fixed" type="fixed"><parent link="torso"/><child link="{frame}"/>'
                   f'{_origin(xyz)}</joint>')
    for side in ("left", "right"):
        figs = joints(side)
        mirror = MIRROR if side == "right" else np.eye(3)
        name = {"torso": "torso", **{j.child: f"{side}_{j.child}" for j in figs}}
        children: dict[str, list[tuple]] = {}
        for j in figs:
            children.setdefault(j.parent, []).append(j.xyz)
        for j in figs:
            child = name[j.child]
            ends = list(children.get(j.child, []))
            vis = "".join(_rod((0, 0, 0), e, LINK_RADIUS, "limb") for e in ends)
            com = COM.get(j.child) or (tuple(np.mean([np.zeros(3)] + [np.asarray(e) for e in ends], axis=0))
                                       if ends else (0, 0, 0))
            if j.child == "elbow":
                vis += _rod((0, 0, 0), (HAND_REACH, 0, 0), LINK_RADIUS * 0.8, "limb")
            if j.child == "toe_roll":
                R_sole = mirror @ R_ROLL_SOLE @ mirror
                centre = R_sole @ np.array([0.0, 0.0, -SOLE_DROP + FOOT_SIZE[2] / 2])
                vis += _box(centre, FOOT_SIZE, "foot", R_sole)
            links.append(f'<link name="{child}">{_inertial(MASS[j.child], com)}{vis}</link>')
            if j.axis == 0:
                jts.append(f'<joint name="{side}_{j.name}" type="fixed"><parent link="{name[j.parent]}"/>'
                           f'<child link="{child}"/>{_origin(j.xyz, rpy=j.rpy)}</joint>')
            else:
                jts.append(f'<joint name="{side}_{j.name}" type="revolute"><parent link="{name[j.parent]}"/>'
                           f'<child link="{child}"/>{_origin(j.xyz, rpy=j.rpy)}<axis xyz="0 0 {j.axis}"/>'
                           f'<limit lower="{j.lower}" upper="{j.upper}" effort="200" velocity="10"/></joint>')
        R_sole = mirror @ R_ROLL_SOLE @ mirror
        links.append(f'<link name="{side}_foot"/>')
        jts.append(f'<joint name="{side}_foot_fixed" type="fixed"><parent link="{side}_toe_roll"/>'
                   f'<child link="{side}_foot"/>{_origin(R_sole @ [0, 0, -SOLE_DROP], R_sole)}</joint>')
        links.append(f'<link name="{side}_hand">{_sphere((0, 0, 0), HAND_RADIUS, "hand")}</link>')
        jts.append(f'<joint name="{side}_hand_fixed" type="fixed"><parent link="{side}_elbow"/>'
                   f'<child link="{side}_hand"/>{_origin((HAND_REACH, 0, 0))}</joint>')
    materials = ('<material name="body"><color rgba="0.25 0.3 0.4 1"/></material>'
                 '<material name="head"><color rgba="0.9 0.6 0.1 1"/></material>'
                 '<material name="limb"><color rgba="0.55 0.6 0.7 1"/></material>'
                 '<material name="foot"><color rgba="0.15 0.15 0.15 1"/></material>'
                 '<material name="hand"><color rgba="0.9 0.3 0.2 1"/></material>')
    body = "\n  ".join([materials] + links + jts)
    return ('<?xml version="1.0"?>\n<!-- Generated by robots/digit/model.py from ../shared/digit_kinematics.md;'
            ' edit that module, not this file. -->\n'
            f'<robot name="digit">\n  {body}\n</robot>\n')


def write_urdf(path: Path = URDF_PATH) -> Path:
    path.write_text(urdf_text(), encoding="utf-8")
    return path


if __name__ == "__main__":
    print(f"wrote {write_urdf()}")
