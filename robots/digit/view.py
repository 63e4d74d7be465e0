"""``gtpmip view PLAN.json``: replay a Digit plan live in meshcat, or write it as a page.

Registered by :func:`register` through :mod:`gtpmip.cli.plugins`; this
module imports nothing heavy until the command runs, so the other
subcommands stay quick.
"""

from __future__ import annotations

import argparse
import time

from gtpmip.cli.args import output_path, seconds


def register(cli) -> None:
    """Add ``view`` to the ``gtpmip`` subcommands."""
    view = cli.add_subcommand("view", help="replay a Digit plan JSON in meshcat (live, or --html for a page)")
    view.add_argument("plan", help="a plan JSON written by examples/digit/run.py --json")
    view.add_argument("--html", type=output_path,
                      help="write the self-contained replay page here instead of serving it")
    view.add_argument("--seconds", type=seconds, default=None,
                      help="keep the live server this long (default: until Ctrl-C)")
    view.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from gtpmip.solve.plan.plan import read_plan_file

    from .replay import export_html, view_live

    plan = read_plan_file(args.plan)
    if args.html:
        print(f"replay written to {export_html(plan, args.html)}")
        return 0
    vis, url = view_live(plan)
    print(f"meshcat replay at {url}  (Ctrl-C to stop)", flush=True)
    try:
        time.sleep(args.seconds) if args.seconds is not None else _forever()
    except KeyboardInterrupt:
        pass
    return 0


def _forever() -> None:
    while True:
        time.sleep(3600)
