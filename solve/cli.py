"""The ``gtpmip`` command line.

``gtpmip check DOMAIN PROBLEM`` parses and grounds a domain/problem pair and
prints what it holds.  Errors a user can cause print as one line with the
file, line and column, and exit with status 2; no traceback.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

from dsl.errors import GtpmipError


def _check(args: argparse.Namespace) -> int:
    import dsl
    from hfg.ground import ground

    t0 = time.perf_counter()
    problem = dsl.load(args.domain, args.problem)
    t1 = time.perf_counter()
    task = ground(problem)
    t2 = time.perf_counter()
    print(task.describe())
    print(f"  time                 parse {t1 - t0:.3f} s, ground {t2 - t1:.3f} s")
    for note in problem.notes[1:]:
        print(f"  note: {note}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gtpmip", description=__doc__.splitlines()[0])
    parser.add_argument("--log", default="WARNING", help="logging level (DEBUG, INFO, WARNING)")
    sub = parser.add_subparsers(dest="command", required=True)
    check = sub.add_parser("check", help="parse and ground a domain/problem pair and print a summary")
    check.add_argument("domain")
    check.add_argument("problem")
    check.set_defaults(run=_check)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log.upper(), format="%(message)s")
    try:
        return args.run(args)
    except GtpmipError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
