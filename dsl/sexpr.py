"""S-expressions with source positions, the outer syntax of HPD and PDDL files.

Each node remembers where it starts (and a list where it ends), so that the
reader can report ``file:line:column`` for any mistake and hand the raw text
of a ``(math ...)`` item to the infix parser with its offset.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

from .errors import Location, ParseError


@dataclass
class Source:
    """A file's text with a fast offset-to-(line, column) map."""

    path: str
    text: str

    def __post_init__(self) -> None:
        self._starts = [0] + [i + 1 for i, ch in enumerate(self.text) if ch == "\n"]

    def location(self, offset: int) -> Location:
        line = bisect.bisect_right(self._starts, offset) - 1
        return Location(self.path, line + 1, offset - self._starts[line] + 1)


@dataclass
class Token:
    """A symbol or number; ``text`` is lower-cased (HPD and PDDL are case-insensitive)."""

    text: str
    start: int
    source: Source

    @property
    def location(self) -> Location:
        return self.source.location(self.start)

    def __repr__(self) -> str:
        return self.text


@dataclass
class SList:
    """A parenthesised list; ``start`` is the offset of '(' and ``end`` one past ')'."""

    items: list
    start: int
    end: int
    source: Source

    @property
    def location(self) -> Location:
        return self.source.location(self.start)

    def inner_text(self) -> str:
        return self.source.text[self.start + 1:self.end - 1]

    def head(self) -> str | None:
        return self.items[0].text if self.items and isinstance(self.items[0], Token) else None

    def __repr__(self) -> str:
        return "(" + " ".join(map(repr, self.items)) + ")"


def parse(source: Source) -> SList:
    """Parse one top-level list; anything else but comments and blanks is an error."""
    text = source.text
    stack: list[SList] = []
    top: SList | None = None
    i, n = 0, len(text)
    while i < n:
        ch = text[i]
        if ch == ";":
            while i < n and text[i] != "\n":
                i += 1
            continue
        if ch.isspace():
            i += 1
            continue
        if ch == "(":
            node = SList([], i, -1, source)
            if stack:
                stack[-1].items.append(node)
            elif top is not None:
                raise ParseError("expected the end of the file after the first top-level list",
                                 source.location(i))
            stack.append(node)
            i += 1
            continue
        if ch == ")":
            if not stack:
                raise ParseError("unbalanced ')': no list is open here", source.location(i))
            node = stack.pop()
            node.end = i + 1
            if not stack:
                top = node
            i += 1
            continue
        j = i
        while j < n and not text[j].isspace() and text[j] not in "();":
            j += 1
        if not stack:
            raise ParseError(f"expected '(' but found '{text[i:j]}'", source.location(i))
        stack[-1].items.append(Token(text[i:j].lower(), i, source))
        i = j
    if stack:
        raise ParseError("unexpected end of file: the '(' opened here is never closed",
                         stack[-1].location)
    if top is None:
        raise ParseError("expected '(' but the file is empty", source.location(0))
    return top
