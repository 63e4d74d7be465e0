"""The infix formulas inside HPD's ``(math ...)`` items.

Grammar (lowest precedence first)::

    formula := comparison ('&&' comparison)*
    comparison := sum (('==' | '<=' | '>=' | '<' | '>') sum)*     # chained: 0<=xg<=4
    sum     := product (('+' | '-') product)*
    product := unary (('*' | '/') unary | <implicit after a number>)*   # 2xr, 1.6*xg
    unary   := ('-' | '+') unary | power
    power   := primary ('**' unary)?
    primary := number | name | '(' sum ')' | '|' sum '|'

The parser returns small tuples with source offsets; :func:`evaluate` turns
them into :class:`~gtpmip.dsl.expr.Expr` through a caller-supplied name resolver, so
the HPD reader decides what each name means.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Callable

from .errors import DslError, ParseError
from .expr import Constraint, Expr
from .sexpr import Source

_TOKEN = re.compile(r"""
    (?P<ws>\s+|;[^\n]*)
  | (?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
  | (?P<name>[a-z_][a-z0-9_]*)
  | (?P<op>\*\*|<=|>=|==|&&|[-+*/()|<>=])
""", re.VERBOSE)


@dataclass
class Tok:
    kind: str  # num, name, op, end
    text: str
    offset: int


def tokenize(text: str, base: int, source: Source) -> list[Tok]:
    toks: list[Tok] = []
    i = 0
    text = text.lower()
    while i < len(text):
        m = _TOKEN.match(text, i)
        if not m:
            raise ParseError(f"unexpected character '{text[i]}' in a formula", source.location(base + i))
        if m.lastgroup != "ws":
            toks.append(Tok(m.lastgroup, m.group(), base + i))
        i = m.end()
    toks.append(Tok("end", "", base + len(text)))
    return toks


class _Parser:
    def __init__(self, toks: list[Tok], source: Source):
        self.toks, self.i, self.source = toks, 0, source

    def peek(self) -> Tok:
        return self.toks[self.i]

    def take(self) -> Tok:
        t = self.toks[self.i]
        self.i += 1
        return t

    def error(self, expected: str, tok: Tok | None = None) -> ParseError:
        tok = tok or self.peek()
        found = "the end of the formula" if tok.kind == "end" else f"'{tok.text}'"
        return ParseError(f"expected {expected} but found {found}", self.source.location(tok.offset))

    def expect(self, text: str) -> Tok:
        if self.peek().text != text or self.peek().kind != "op":
            raise self.error(f"'{text}'")
        return self.take()

    def formula(self):
        parts = [self.comparison()]
        while self.peek().text == "&&":
            self.take()
            parts.append(self.comparison())
        if self.peek().kind != "end":
            raise self.error("an operator or the end of the formula")
        return ("and", parts)

    def comparison(self):
        first = self.peek()
        terms, ops = [self.sum()], []
        while self.peek().kind == "op" and self.peek().text in ("==", "<=", ">=", "<", ">", "="):
            op = self.take()
            if op.text == "=":
                raise ParseError("'=' is not a comparison; write '=='", self.source.location(op.offset))
            ops.append(op.text)
            terms.append(self.sum())
        if not ops:
            raise ParseError("expected a comparison (==, <=, >=) in this formula",
                             self.source.location(first.offset))
        return ("cmp", terms, ops, first.offset)

    def sum(self):
        node = self.product()
        while self.peek().kind == "op" and self.peek().text in "+-" and self.peek().text:
            op = self.take()
            node = ("bin", op.text, node, self.product(), op.offset)
        return node

    def product(self):
        node = self.unary()
        while True:
            t = self.peek()
            if t.kind == "op" and t.text in ("*", "/"):
                self.take()
                node = ("bin", t.text, node, self.unary(), t.offset)
            elif node[0] == "num" and (t.kind == "name" or (t.kind == "op" and t.text == "(")):
                node = ("bin", "*", node, self.power(), t.offset)  # implicit: 2xr
            else:
                return node

    def unary(self):
        t = self.peek()
        if t.kind == "op" and t.text in ("-", "+"):
            self.take()
            inner = self.unary()
            return ("neg", inner, t.offset) if t.text == "-" else inner
        return self.power()

    def power(self):
        base = self.primary()
        if self.peek().text == "**":
            op = self.take()
            return ("pow", base, self.unary(), op.offset)
        return base

    def primary(self):
        t = self.peek()
        if t.kind == "num":
            self.take()
            if float(t.text) == float("inf"):
                raise ParseError(f"the number {t.text} is too large for a float", self.source.location(t.offset))
            return ("num", float(t.text), t.offset)
        if t.kind == "name":
            self.take()
            return ("name", t.text, t.offset)
        if t.kind == "op" and t.text == "(":
            self.take()
            inner = self.sum()
            self.expect(")")
            return inner
        if t.kind == "op" and t.text == "|":
            self.take()
            inner = self.sum()
            self.expect("|")
            return ("abs", inner, t.offset)
        raise self.error("a number, a name, '(' or '|'")


def parse_formula(text: str, base: int, source: Source):
    """Parse one formula (the inner text of a ``(math ...)`` item starting at offset ``base``)."""
    return _Parser(tokenize(text, base, source), source).formula()


def names_in(node) -> list[tuple[str, int]]:
    """Every name used in a parsed formula, with its offset."""
    kind = node[0]
    if kind == "name":
        return [(node[1], node[2])]
    if kind == "num":
        return []
    if kind == "and":
        return [n for p in node[1] for n in names_in(p)]
    if kind == "cmp":
        return [n for p in node[1] for n in names_in(p)]
    if kind == "bin":
        return names_in(node[2]) + names_in(node[3])
    if kind in ("neg", "abs"):
        return names_in(node[1])
    if kind == "pow":
        return names_in(node[1]) + names_in(node[2])
    raise AssertionError(kind)


Resolver = Callable[[str, int], "Expr | float"]


def evaluate(node, resolve: Resolver, source: Source) -> Expr:
    """An arithmetic node as an :class:`Expr`, names looked up through ``resolve(name, offset)``."""
    kind = node[0]
    if kind == "num":
        return Expr(node[1])
    if kind == "name":
        return Expr.of(resolve(node[1], node[2]))
    try:
        if kind == "neg":
            return -evaluate(node[1], resolve, source)
        if kind == "abs":
            return abs(evaluate(node[1], resolve, source))
        if kind == "pow":
            exponent = evaluate(node[2], resolve, source)
            if not exponent.is_constant:
                raise DslError(f"the exponent {exponent} is not a number")
            return evaluate(node[1], resolve, source) ** exponent.const
        if kind == "bin":
            a, b = evaluate(node[2], resolve, source), evaluate(node[3], resolve, source)
            return {"+": a.__add__, "-": a.__sub__, "*": a.__mul__, "/": a.__truediv__}[node[1]](b)
    except DslError as err:
        raise err.at(source.location(node[-1]))
    raise AssertionError(kind)


def constraints(node, resolve: Resolver, source: Source) -> list[Constraint]:
    """A formula's comparisons as constraints (a chain and '&&' give several)."""
    out: list[Constraint] = []
    for cmp in node[1]:
        _, terms, ops, offset = cmp
        values = [evaluate(t, resolve, source) for t in terms]
        loc = source.location(offset)
        for (a, b), op in zip(zip(values, values[1:]), ops):
            text = f"{a} {op} {b}"
            try:
                if op == "==":
                    out.append(Constraint(a - b, "==", loc, text))
                elif op in ("<=", "<"):
                    out.append(Constraint(a - b, "<=", loc, text))
                else:
                    out.append(Constraint(b - a, "<=", loc, text))
            except DslError as err:
                raise err.at(loc)
    return out
