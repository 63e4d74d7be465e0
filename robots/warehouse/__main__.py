"""``python -m gtpmip.robots.warehouse PLAN.json``: execute a warehouse plan in pymunk, print the report, draw it.

Exit status 0 when every box (and the robot) ends within the tolerance of the
plan, 1 when the execution fails, 2 when the plan or letter cannot be read.
"""

from __future__ import annotations

import argparse
import sys

from gtpmip.dsl.errors import GtpmipError

from .executor import DEFAULT_TOLERANCE, execute
from .letter import load_letter
from .render import DEFAULT_FPS, MAX_FRAMES, render_gif, render_png
from .world import SimConfig


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m gtpmip.robots.warehouse", 
                                description="Execute a warehouse plan in pymunk, print the report, draw it.")
    p.add_argument("plan", help="plan JSON written by gtpmip (DSL or HPD names)")
    p.add_argument("--gif", help="write an animated GIF of the execution here")
    p.add_argument("--png", help="write the final scene with the robot's path here")
    p.add_argument("--letter", help="JSON file with the letter: [[[lo, [ax, ay], hi], ...], ...] (drawn only)")
    p.add_argument("--tolerance", type=float, default=DEFAULT_TOLERANCE,
                   help=f"largest distance (m) between a simulated and a planned pose (default {DEFAULT_TOLERANCE})")
    p.add_argument("--fps", type=float, default=DEFAULT_FPS, help=f"GIF frames per second (default {DEFAULT_FPS})")
    p.add_argument("--frames", type=int, default=MAX_FRAMES, help=f"most GIF frames (default {MAX_FRAMES})")
    p.add_argument("--solid-robot", action="store_true",
                   help="the robot and its load collide with boxes on the floor (default: they pass over them)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        letter = load_letter(args.letter) if args.letter else None
        report = execute(args.plan, tolerance=args.tolerance,
                         config=SimConfig(solid_robot=args.solid_robot))
        print(report.summary())
        if args.png:
            print(f"png written to {render_png(report, args.png, letter=letter)}")
        if args.gif:
            n = render_gif(report, args.gif, letter=letter, fps=args.fps, max_frames=args.frames)
            print(f"gif written to {args.gif} ({n} frames at {args.fps:g} fps)")
    except (GtpmipError, ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
