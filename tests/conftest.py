"""Shared fixtures: the ``../shared`` data folder beside the checkout, skipped when absent."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("GTPMIP_SHARED", ROOT.parent / "shared"))


def shared_path(*parts: str) -> Path:
    """A path under ../shared, or a skip saying it is missing (a user's fresh clone has none)."""
    p = SHARED.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"needs {p} (the project's shared data folder beside the checkout); not present")
    return p


def line_of(path: str | Path, marker: str) -> int:
    """The 1-based line of ``path`` that ends with ``marker`` (to assert error locations)."""
    for i, line in enumerate(Path(path).read_text().splitlines(), 1):
        if line.rstrip().endswith(marker):
            return i
    raise AssertionError(f"marker {marker!r} not found in {path}")


def locate(text: str, needle: str, nth: int = 0) -> tuple[int, int]:
    """(line, column) of the ``nth`` occurrence of ``needle`` in ``text``, 1-based."""
    starts = [m.start() for m in re.finditer(re.escape(needle), text)]
    off = starts[nth]
    line = text.count("\n", 0, off) + 1
    col = off - (text.rfind("\n", 0, off) + 1) + 1
    return line, col
