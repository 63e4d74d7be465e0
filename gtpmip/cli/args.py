"""Argument types every gtpmip command line shares (the CLI, the examples, the benchmarks, the robots'
subcommands): a bad value is refused by name before any work, not as a traceback after it."""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable, Iterable


def output_path(path: str) -> str:
    """An argparse type for a file to write: refused at once where it cannot be, not after a solve
    of minutes (a missing folder ended ``--json`` in a traceback there)."""
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise argparse.ArgumentTypeError(f"{path} is a folder, not a file")
    if not os.path.isdir(folder):
        raise argparse.ArgumentTypeError(f"no folder {folder} to write {os.path.basename(path)} in")
    return path


def seconds(text: str) -> float:
    """An argparse type for a time limit: a positive, finite number of seconds."""
    return _number(text, float, "a number of seconds", lambda v: v > 0 and math.isfinite(v),
                   "a time limit is a positive number of seconds")


def count(text: str) -> int:
    """An argparse type for a number of runs or repeats: an integer of at least 1."""
    return _number(text, int, "an integer", lambda v: v >= 1, "at least 1")


def _number(text: str, kind: type, what: str, ok: Callable, why: str):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
    if not ok(value):
        raise argparse.ArgumentTypeError(f"{text}: {why}")
    return value


def choices_of(allowed: Iterable[int]) -> Callable[[str], list[int]]:
    """An argparse type for a comma-separated list of integers from ``allowed`` (``--tasks 1,3``,
    ``--sizes 2,4``): a bad item is named at once, not a traceback after the earlier items' runs."""
    allowed = list(allowed)

    def parse(text: str) -> list[int]:
        items = []
        for item in text.split(","):
            try:
                value = int(item)
            except ValueError:
                raise argparse.ArgumentTypeError(f"{item!r} is not an integer") from None
            if value not in allowed:
                shown = (f"{allowed[0]} to {allowed[-1]}" if allowed == list(range(allowed[0], allowed[-1] + 1))
                         else ", ".join(map(str, allowed)))
                raise argparse.ArgumentTypeError(f"{value} is not one of {shown}")
            items.append(value)
        return items
    return parse
