"""Pictures of an execution: a GIF of the robot building the letter, and a PNG of the final scene.

Drawn with matplotlib's Agg backend (no display needed): the floor with a 1 m
grid, the letter's segments (filled, or a line where a segment is thin), the
planned set-down points, the boxes coloured by state (waiting, held,
placed), the robot disc and the path it has driven.  The static layers are
drawn once and kept as a background; each frame restores it and draws only
the moving artists over it (blitting), so a 150-frame GIF of task 3 takes
3.7 s where a full redraw per frame took 29 s.  The layout is fixed by that
first draw, so the axes do not shift from frame to frame.  GIF frames share
one palette taken from the first frame, whose legend already shows every
colour in use, and Pillow's ``optimize`` stores them with every frame
decoding as drawn: task 3's 150 frames take 272 kB (1.3 MB without it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle, Patch, Polygon  # noqa: E402
from PIL import Image  # noqa: E402

from .executor import ExecutionReport  # noqa: E402
from .letter import Row, is_thin, parse_letter, segment_polygon, thin_ends  # noqa: E402
from .trajectory import Trajectory  # noqa: E402
from .world import HELD, STATUS_NAMES  # noqa: E402

ROBOT_COLOR = "#1f4fd0"
PATH_COLOR = "#8aa4ea"   # the robot's colour lightened, drawn opaque so GIF frames need few colours
BOX_COLORS = ("#b8895a", "#d62728", "#2ca02c")  # waiting, held, placed: the order of world.STATUS_NAMES
LETTER_COLOR = "#f5c04a"
FLOOR_COLOR = "#f4f2ee"
DEFAULT_FPS = 15
MAX_FRAMES = 150


def _extent(tr: Trajectory, letter: Sequence[Sequence[Row]] | None) -> tuple[float, float, float, float]:
    """A plot window around everything that moves or is planned and the letter's bounded segments, at most 2:1."""
    pts = [tr.robot, tr.boxes[:, :, :2].reshape(-1, 2), tr.waypoints] + [g[None] for _, g in tr.targets]
    pts = np.concatenate([p for p in pts if len(p)])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    far = (lo[0] - 10, hi[0] + 10, lo[1] - 10, hi[1] + 10)  # a segment reaching this far counts as unbounded
    for rows in letter or ():
        poly = segment_polygon(rows, far)
        if len(poly) and (poly.min(axis=0) > (far[0], far[2])).all() and (poly.max(axis=0) < (far[1], far[3])).all():
            lo, hi = np.minimum(lo, poly.min(axis=0)), np.maximum(hi, poly.max(axis=0))
    pad = 0.5 + tr.box_side
    lo, hi = lo - pad, hi + pad
    size = hi - lo
    for i in (0, 1):
        short = size[1 - i] * 0.5 - size[i]
        if short > 0:
            lo[i], hi[i] = lo[i] - short / 2, hi[i] + short / 2
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def _square(x: float, y: float, angle: float, side: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * (side / 2)
    return corners @ np.array([[c, s], [-s, c]]) + (x, y)


class _Scene:
    """One figure with the static layers drawn, and the artists that :meth:`show` moves."""

    def __init__(self, tr: Trajectory, letter: Sequence[Sequence[Row]] | None, title: str):
        self.tr = tr
        x0, x1, y0, y1 = ext = _extent(tr, letter)
        aspect = (y1 - y0) / (x1 - x0)
        self.fig, ax = plt.subplots(figsize=(6.4, 5.2 * aspect + 2.0), dpi=90, layout="constrained")
        self.ax = ax
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_facecolor(FLOOR_COLOR)
        ax.set_xticks(np.arange(np.ceil(x0), np.floor(x1) + 1))
        ax.set_yticks(np.arange(np.ceil(y0), np.floor(y1) + 1))
        ax.grid(True, color="white", linewidth=1.2)
        ax.set_axisbelow(True)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(title, fontsize=10)
        self._draw_letter(letter, ext)
        if tr.targets:
            g = np.array([g for _, g in tr.targets])
            ax.plot(g[:, 0], g[:, 1], "x", color="#1b5e20", markersize=6, mew=1.5, zorder=2)
        for x, y, a in tr.boxes[0]:  # where the boxes started: dashed outlines
            ax.add_patch(Polygon(_square(x, y, a, tr.box_side), closed=True, fill=False, ec=BOX_COLORS[0],
                                 ls="--", lw=1, zorder=2))
        ax.plot(tr.waypoints[:, 0], tr.waypoints[:, 1], "o", mfc="none", mec="#777777", ms=4, zorder=2)
        self.path, = ax.plot([], [], "-", color=PATH_COLOR, linewidth=1.6, zorder=3)
        self.arm, = ax.plot([], [], "-", color="#0b1f55", linewidth=2.5, solid_capstyle="round", zorder=4.5)
        self.boxes = [ax.add_patch(Polygon(np.zeros((4, 2)), closed=True, ec="#3a2a1a", lw=0.8, zorder=5))
                      for _ in tr.box_names]
        self.labels = [ax.text(0, 0, name, fontsize=7, ha="center", va="center", zorder=6, color="white")
                       for name in tr.box_names]
        self.robot = ax.add_patch(Circle((0, 0), tr.robot_radius, fc=ROBOT_COLOR, ec="#0b1f55", lw=1, zorder=4))
        self.caption = ax.text(0.01, 0.99, "", transform=ax.transAxes, ha="left", va="top", fontsize=9,
                               family="monospace", zorder=7,
                               bbox=dict(boxstyle="round", fc="white", ec="#cccccc", alpha=0.85))
        self._legend(letter is not None)
        # drawn by :meth:`image` over the static background, in their z-order (all above the static layers)
        self.moving = sorted([self.path, self.arm, *self.boxes, *self.labels, self.robot, self.caption],
                             key=lambda a: a.get_zorder())
        for a in self.moving:
            a.set_animated(True)
        self.background = None

    def _draw_letter(self, letter, ext) -> None:
        for rows in letter or ():
            poly = segment_polygon(rows, ext)
            if not len(poly):
                continue
            if is_thin(poly):
                ends = thin_ends(poly)
                self.ax.plot(ends[:, 0], ends[:, 1], "-", color=LETTER_COLOR, linewidth=7, alpha=0.8,
                             solid_capstyle="butt", zorder=1)
            else:
                self.ax.add_patch(Polygon(poly, closed=True, fc=LETTER_COLOR, ec="#c9901a", alpha=0.55, zorder=1))

    def _legend(self, with_letter: bool) -> None:
        handles = [Line2D([], [], marker="o", ls="none", mfc=ROBOT_COLOR, mec="#0b1f55", ms=9, label="robot"),
                   Line2D([], [], color=PATH_COLOR, lw=1.6, label="robot path"),
                   Line2D([], [], marker="o", ls="none", mfc="none", mec="#777777", ms=5, label="planned waypoint")]
        handles += [Patch(fc=c, ec="#3a2a1a", label=f"box {s}")
                    for c, s in zip(BOX_COLORS, STATUS_NAMES)]
        handles.append(Patch(fill=False, ec=BOX_COLORS[0], ls="--", label="box start"))
        if self.tr.targets:
            handles.append(Line2D([], [], marker="x", ls="none", color="#1b5e20", mew=1.5, label="planned goal"))
        if with_letter:
            handles.append(Patch(fc=LETTER_COLOR, alpha=0.55, label="letter"))
        self.fig.legend(handles=handles, loc="outside lower center", ncol=5, fontsize=8, frameon=False)

    def show(self, k: int, path_upto: int | None = None) -> None:
        """Put the moving artists at sample ``k``, the path drawn up to sample ``path_upto`` (default k)."""
        tr = self.tr
        upto = k if path_upto is None else path_upto
        self.path.set_data(tr.robot[: upto + 1, 0], tr.robot[: upto + 1, 1])
        self.robot.center = tuple(tr.robot[k])
        for patch, label, (x, y, a), st in zip(self.boxes, self.labels, tr.boxes[k], tr.status[k]):
            patch.set_xy(_square(x, y, a, tr.box_side))
            patch.set_facecolor(BOX_COLORS[int(st)])
            label.set_position((x, y))
        held = np.flatnonzero(tr.status[k] == HELD)
        arm = [tr.robot[k], tr.boxes[k, held[0], :2]] if len(held) else []
        self.arm.set_data([p[0] for p in arm], [p[1] for p in arm])
        self.caption.set_text(tr.caption(k))

    def image(self) -> Image.Image:
        canvas = self.fig.canvas
        if self.background is None:  # the first frame lays out and draws everything that does not move
            canvas.draw()
            self.background = canvas.copy_from_bbox(self.fig.bbox)
        canvas.restore_region(self.background)
        for a in self.moving:
            self.ax.draw_artist(a)
        return Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy())

    def close(self) -> None:
        plt.close(self.fig)


def _palette(first: Image.Image) -> Image.Image:
    """One GIF palette for all frames: the first frame's colours, with every key colour given a large swatch.

    Without the swatches, colours that are rare in the first frame (a held box,
    the path) are merged into their neighbours by the quantiser.
    """
    keys = [ROBOT_COLOR, PATH_COLOR, *BOX_COLORS, LETTER_COLOR, FLOOR_COLOR, "#0b1f55", "#1b5e20", "#ffffff"]
    strip = 40
    source = Image.new("RGB", (first.width, first.height + strip), "white")
    source.paste(first, (0, 0))
    w = first.width // len(keys)
    for i, c in enumerate(keys):
        source.paste(Image.new("RGB", (w, strip), c), (i * w, first.height))
    return source.quantize(colors=64, dither=Image.Dither.NONE)


def _unpack(source: ExecutionReport | Trajectory) -> tuple[Trajectory, str]:
    if isinstance(source, ExecutionReport):
        verdict = ("pymunk: every box within " f"{source.tolerance:g} m of the plan" if source.ok
                   else "pymunk: FAILED, " + ", ".join(f"{b.name} {b.error:.2f} m off" for b in source.boxes
                                                      if not b.ok) or "pymunk: FAILED")
        return source.trajectory, f"{source.trajectory.title}\n{verdict}"
    if isinstance(source, Trajectory):
        return source, source.title
    raise TypeError(f"render expects an ExecutionReport or a Trajectory, got {type(source).__name__}")


def scene_of(source, letter) -> _Scene:
    """What a picture of ``source`` (an execution report or a trajectory) over ``letter`` (or none) draws."""
    tr, title = _unpack(source)
    return _Scene(tr, parse_letter(letter) if letter is not None else None, title)


def render_png(source: ExecutionReport | Trajectory, path: str | Path,
               letter: Sequence[Sequence[Row]] | None = None) -> Path:
    """Write the final scene with the robot's whole path to ``path`` (PNG); returns the path."""
    scene = scene_of(source, letter)
    try:
        scene.show(len(scene.tr) - 1)
        scene.image().save(path, format="PNG", optimize=True)
    finally:
        scene.close()
    return Path(path)


def render_gif(source: ExecutionReport | Trajectory, path: str | Path,
               letter: Sequence[Sequence[Row]] | None = None, fps: float = DEFAULT_FPS,
               max_frames: int = MAX_FRAMES) -> int:
    """Write an animated GIF of the execution to ``path``; returns its number of frames.

    The trajectory is subsampled evenly to ``trajectory.frame_indices(max_frames)``
    (first and last sample included); the GIF plays at ``fps`` frames per
    second and loops, holding the last frame for a second.
    """
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps!r}")
    scene = scene_of(source, letter)
    try:
        frames, palette = [], None
        for k in scene.tr.frame_indices(max_frames):
            scene.show(int(k))
            rgb = scene.image()
            palette = palette or _palette(rgb)
            frames.append(rgb.quantize(palette=palette, dither=Image.Dither.NONE))
    finally:
        scene.close()
    durations = [round(1000 / fps)] * len(frames)
    durations[-1] = max(durations[-1], 1000)
    frames[0].save(path, format="GIF", save_all=True, append_images=frames[1:], duration=durations, loop=0,
                   optimize=True, disposal=1)
    return len(frames)
