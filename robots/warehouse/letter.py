"""Letters as drawable shapes: each segment's half-plane rows intersected into a polygon.

A letter is what ``examples/warehouse/tasks.py`` writes: a list of segments,
each a list of rows ``(lo, (ax, ay), hi)`` meaning ``lo <= ax*gx + ay*gy <= hi``
on the placement point.  The plan JSON does not carry it, so the renderer
takes it as an argument (``--letter FILE.json`` on the command line, the same
nesting in JSON: ``[[[lo, [ax, ay], hi], ...], ...]``).  A segment may be
unbounded (a row missing) or thin (``lo == hi``, a line): it is clipped to the
plot's extent, and a thin one comes back as the stretch of line it covers.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from gtpmip.dsl.errors import GtpmipError, read_json_file

Row = tuple[float, tuple[float, float], float]
Letter = list[list[Row]]
THIN = 1e-9  # a segment narrower than this (m) is drawn as a line


class LetterFormatError(GtpmipError, ValueError):
    """A letter that is not a list of segments of ``[lo, [ax, ay], hi]`` rows; the message says where."""


def _clip(poly: list[np.ndarray], a: np.ndarray, b: float) -> list[np.ndarray]:
    """Sutherland-Hodgman: the part of the convex polygon ``poly`` where ``a . p <= b``."""
    out: list[np.ndarray] = []
    for i, p in enumerate(poly):
        q = poly[(i + 1) % len(poly)]
        fp, fq = float(a @ p) - b, float(a @ q) - b
        if fp <= 0:
            out.append(p)
        if fp * fq < 0:
            out.append(p + (q - p) * (fp / (fp - fq)))
    return out


def segment_polygon(rows: Sequence[Row], extent: tuple[float, float, float, float]) -> np.ndarray:
    """The segment's region within ``extent`` (xmin, xmax, ymin, ymax) as an (n, 2) vertex array.

    Rows with ``lo == hi`` are widened by :data:`THIN` either side so the
    intersection keeps its vertices; empty (outside the extent or
    contradictory rows) gives a (0, 2) array.
    """
    x0, x1, y0, y1 = extent
    poly = [np.array(p, dtype=float) for p in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
    for lo, (ax, ay), hi in rows:
        a = np.array([ax, ay], dtype=float)
        pad = THIN * float(np.linalg.norm(a)) / 2
        if math.isfinite(hi):
            poly = _clip(poly, a, hi + pad)
        if math.isfinite(lo):
            poly = _clip(poly, -a, -lo + pad)
        if not poly:
            return np.zeros((0, 2))
    kept = [p for i, p in enumerate(poly) if np.abs(p - poly[i - 1]).max() > 1e-7]  # the padding's slivers
    return np.array(kept or poly[:1]).reshape(-1, 2)


def is_thin(poly: np.ndarray) -> bool:
    """True when the polygon has (nearly) no width, so it is drawn as a line."""
    if len(poly) < 3:
        return True
    centred = poly - poly.mean(axis=0)
    return float(np.linalg.svd(centred, compute_uv=False)[-1]) < 10 * THIN * math.sqrt(len(poly))


def thin_ends(poly: np.ndarray) -> np.ndarray:
    """The two ends of a thin polygon: its extreme vertices along its main direction."""
    centred = poly - poly.mean(axis=0)
    direction = np.linalg.svd(centred)[2][0]
    along = centred @ direction
    return np.array([poly[int(np.argmin(along))], poly[int(np.argmax(along))]])


def _row(raw: Any, where: str) -> Row:
    try:
        lo, (ax, ay), hi = raw
        return float(lo), (float(ax), float(ay)), float(hi)
    except (TypeError, ValueError):
        raise LetterFormatError(f"{where}: a row must be [lo, [ax, ay], hi], got {raw!r}") from None


def parse_letter(raw: Any, where: str = "letter") -> Letter:
    """Check and normalise a letter given as nested lists (from Python or JSON)."""
    if not isinstance(raw, (list, tuple)) or not raw:
        raise LetterFormatError(f"{where}: a letter is a non-empty list of segments, got {raw!r}")
    segments = []
    for i, seg in enumerate(raw):
        if not isinstance(seg, (list, tuple)) or not seg:
            raise LetterFormatError(f"{where}: segment {i} must be a non-empty list of rows, got {seg!r}")
        segments.append([_row(r, f"{where}: segment {i} row {j}") for j, r in enumerate(seg)])
    return segments


def load_letter(path: str | Path) -> Letter:
    """A letter from a JSON file of nested lists (see the module docstring)."""
    return parse_letter(read_json_file(path, "letter", LetterFormatError), str(path))
