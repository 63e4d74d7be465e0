"""The warehouse's part of the ``gtpmip`` command line: ``gtpmip solve ... --execute [--gif F] [--png F]``
runs the plan in the pymunk warehouse and draws it over the placement regions the problem gives (the
letter).  Registered by :mod:`gtpmip.cli.plugins`; pymunk and matplotlib load only when it runs."""

from __future__ import annotations

import argparse

from gtpmip.cli.args import output_path


def register(cli) -> None:
    """Add ``--execute``, ``--gif`` and ``--png`` to ``gtpmip solve``, and run them after the solve."""
    sol = cli.solve_parser
    sol.add_argument("--execute", action="store_true", help="run the plan in the pymunk warehouse simulator")
    sol.add_argument("--gif", type=output_path, help="with --execute: write an animation of the run here")
    sol.add_argument("--png", type=output_path, help="with --execute: write the final scene with the robot's path here")
    cli.after_solve.append(_after_solve)


def _after_solve(args: argparse.Namespace, plan: dict, problem) -> int | None:
    if not (args.execute or args.gif or args.png):
        return None
    from gtpmip.hfg.ground import ground

    return execute_and_draw(plan, placement_regions(ground(problem)), args.gif, args.png)


def execute_and_draw(plan: dict, letter, gif: str | None, png: str | None) -> int:
    """Run a plan in the pymunk warehouse, print the report, write the pictures; 0 when within tolerance."""
    from gtpmip.robots.warehouse import execute
    from gtpmip.robots.warehouse.render import render_gif, render_png

    report = execute(plan)
    print(report.summary())
    if gif:
        frames = render_gif(report, gif, letter=letter)
        print(f"animation written to {gif} ({frames} frames)")
    if png:
        render_png(report, png, letter=letter)
        print(f"final scene written to {png}")
    return 0 if report.ok else 1


def placement_regions(task) -> list:
    """The union of regions a two-component control of some action must lie in (a letter), as rows.

    Each region becomes a list of rows ``(lo, (ax, ay), hi)`` (see ``gtpmip.robots.warehouse.letter``); only
    affine constraints on the action's own two controls are drawn.
    """
    n = task.n_state
    for act in task.actions:
        if act.n_controls != 2:
            continue
        for union in act.conditioned:
            segments = []
            for region in union:
                rows = []
                for gc in region:
                    low = gc.lowered
                    if not low.is_affine or not all(c >= n for c in low.cols):
                        break
                    a = [0.0, 0.0]
                    for c, w in zip(low.cols, low.lin):
                        a[int(c) - n] += float(w)
                    lo = -low.const if gc.sense == "==" else float("-inf")
                    rows.append((lo, (a[0], a[1]), -low.const))
                else:
                    segments.append(rows)
            if segments:
                return segments
    return []


