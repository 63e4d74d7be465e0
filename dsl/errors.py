"""Errors a user can cause, each saying what was wrong and where.

Every exception here carries a :class:`Location` (an HPD/PDDL file with line
and column, or the Python file and line of the DSL call that made the
mistake) and, where it applies, the action it happened in.  The CLI prints
``str(error)`` and nothing else, so the message must stand on its own.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass


@dataclass(frozen=True)
class Location:
    """A place in user input: a file with a line and (for text input) a column."""

    file: str
    line: int
    column: int | None = None

    def __str__(self) -> str:
        if self.column is None:
            return f"{self.file}:{self.line}"
        return f"{self.file}:{self.line}:{self.column}"


class GtpmipError(Exception):
    """Base class of every error the library raises on purpose."""


class DslError(GtpmipError):
    """A mistake in a domain or problem, located in the user's input."""

    def __init__(self, message: str, location: Location | None = None, action: str | None = None):
        self.message = message
        self.location = location
        self.action = action
        super().__init__(self._render())

    def _render(self) -> str:
        where = f"{self.location}: " if self.location else ""
        what = f"in action '{self.action}': " if self.action else ""
        return f"{where}{what}{self.message}"

    def at(self, location: Location | None = None, action: str | None = None) -> "DslError":
        """Fill in a location or action that the raiser did not know."""
        if self.location is None and location is not None:
            self.location = location
        if self.action is None and action is not None:
            self.action = action
        self.args = (self._render(),)
        return self


class OptionError(GtpmipError, ValueError):
    """A solve option out of its range (``time_limit=0``, ``order="random"``), named with its value."""


class ParseError(DslError):
    """HPD/PDDL text that does not follow the grammar."""


class UnsupportedError(DslError):
    """A requirement or construct the reader recognises but does not implement."""


class UnknownNameError(DslError):
    """An unknown predicate, type, object, variable, control or action."""


class ArityError(DslError):
    """A predicate or variable applied to the wrong number of arguments."""


class TypeMismatchError(DslError):
    """An argument whose type is not the parameter's type (or a subtype)."""


class ShapeError(DslError):
    """Vectors of different shapes combined, or a value of the wrong shape."""


class ScopeError(DslError):
    """A control used outside the action that declared it, or a similar misuse."""


class NonConvexError(DslError):
    """A constraint or objective that is not convex; the message names the term."""


class DegreeError(DslError):
    """A term of degree above two, or a division by a non-constant."""


def read_json_file(path: str | os.PathLike, what: str, error: type[GtpmipError], *, object_only: bool = False):
    """The parsed JSON file at ``path``, for every reader of a user's JSON (plans, letters): ``error`` naming
    the file, and the line and column where the text is not JSON, so that no reader shows a traceback of its
    own; with ``object_only`` anything but a JSON object is refused too."""
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except OSError as err:
        raise error(f"{path}: cannot read the {what}: {err.strerror or err}") from None
    except json.JSONDecodeError as err:
        raise error(f"{Location(str(path), err.lineno, err.colno)}: the {what} is not JSON: {err.msg}") from None
    except UnicodeDecodeError as err:
        raise error(f"{path}: the {what} is not JSON: not UTF-8 text ({err.reason})") from None
    if object_only and not isinstance(data, dict):
        raise error(f"{path}: the {what} JSON is a {type(data).__name__}, not an object")
    return data


_LIBRARY_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_LIBRARY_PACKAGES = tuple(os.path.join(_LIBRARY_DIR, p) + os.sep for p in ("dsl", "hfg", "solve", "robots"))
_EXPR_FILE = os.path.join(_LIBRARY_DIR, "dsl", "expr.py")


def operand_location() -> Location | None:
    """Where user code applied an operator to an expression (``1 / x``, ``x * y * z``): the first frame
    outside ``dsl/expr.py`` where it is the user's; None where the library built the expression (the
    HPD reader, which adds the file's own line and column)."""
    frame = sys._getframe(1)
    while frame is not None and os.path.abspath(frame.f_code.co_filename) == _EXPR_FILE:
        frame = frame.f_back
    if frame is None or os.path.abspath(frame.f_code.co_filename).startswith(_LIBRARY_PACKAGES):
        return None
    return Location(frame.f_code.co_filename, frame.f_lineno)


def caller_location() -> Location | None:
    """The innermost stack frame outside this library: where the user wrote the call."""
    frame = sys._getframe(1)
    while frame is not None:
        filename = os.path.abspath(frame.f_code.co_filename)
        if not filename.startswith(_LIBRARY_PACKAGES):
            return Location(frame.f_code.co_filename, frame.f_lineno)
        frame = frame.f_back
    return None
