"""fuzzylite's ``Function`` term: a small, safe formula language compiled to torch ops.

A formula is parsed once (recursive descent, never ``eval``) into a tree of torch operations
over named variables, so evaluating it is batched and differentiable::

    >>> import torch
    >>> f = parse_formula("fabs(a - b) * 2 + lt(x, 0.5)")
    >>> sorted(f.names)
    ['a', 'b', 'x']
    >>> f({"a": torch.tensor([1.0]), "b": torch.tensor([3.0]), "x": torch.tensor([0.25])})
    tensor([5.])

Grammar (fuzzylite's precedence, tightest first): ``( )``, function calls, ``^`` / ``**``
(right-associative), unary ``-`` ``+`` ``!`` ``~``, ``* / %``, ``+ -``, ``and``, ``or``.
Functions: the comparisons ``eq neq lt le gt ge`` (1.0 or 0.0), ``min max pow atan2 fmod``, and
``abs fabs acos asin atan acosh asinh atanh ceil cos cosh exp floor log log10 log1p round sin
sinh sqrt tan tanh``; the constant ``pi``. Unknown names and functions are a
:class:`FormulaError` naming the token and its position.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable

import torch
from torch import Tensor

__all__ = ["Formula", "FormulaError", "parse_formula"]


class FormulaError(ValueError):
    """A formula that does not parse; ``position`` is the 0-based character index."""

    def __init__(self, message: str, formula: str, position: int):
        self.position = position
        super().__init__(f"{message} at column {position + 1} of {formula!r}")


_UNARY = {
    "abs": torch.abs, "fabs": torch.abs, "acos": torch.acos, "asin": torch.asin,
    "atan": torch.atan, "acosh": torch.acosh, "asinh": torch.asinh, "atanh": torch.atanh,
    "ceil": torch.ceil, "cos": torch.cos, "cosh": torch.cosh, "exp": torch.exp,
    "floor": torch.floor, "log": torch.log, "log10": torch.log10, "log1p": torch.log1p,
    "round": torch.round, "sin": torch.sin, "sinh": torch.sinh, "sqrt": torch.sqrt,
    "tan": torch.tan, "tanh": torch.tanh,
}  # fmt: skip
_BINARY = {
    "eq": lambda a, b: (a == b).to(a.dtype), "neq": lambda a, b: (a != b).to(a.dtype),
    "lt": lambda a, b: (a < b).to(a.dtype), "le": lambda a, b: (a <= b).to(a.dtype),
    "gt": lambda a, b: (a > b).to(a.dtype), "ge": lambda a, b: (a >= b).to(a.dtype),
    "min": torch.minimum, "max": torch.maximum, "pow": torch.pow, "atan2": torch.atan2,
    "fmod": torch.fmod,
}  # fmt: skip
_OPS = {
    "+": torch.add, "-": torch.sub, "*": torch.mul, "/": torch.div, "%": torch.fmod,
    "^": torch.pow, "**": torch.pow,
    "and": lambda a, b: ((a != 0) & (b != 0)).to(a.dtype),
    "or": lambda a, b: ((a != 0) | (b != 0)).to(a.dtype),
}  # fmt: skip
_TOKEN = re.compile(
    r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<op>\*\*|[-+*/%^(),!~]))"
)

Node = Callable[[dict[str, Tensor]], Tensor]


class Formula:
    """A parsed formula: call it with a mapping of variable name -> tensor (broadcast)."""

    def __init__(self, text: str, node: Node, names: set[str]):
        self.text, self._node, self.names = text, node, frozenset(names)

    def __call__(self, variables: dict[str, Tensor]) -> Tensor:
        missing = self.names - variables.keys()
        if missing:
            raise KeyError(f"formula {self.text!r} needs variable(s) {sorted(missing)}")
        return self._node(variables)

    def __repr__(self) -> str:
        return f"Formula({self.text!r})"


def parse_formula(text: str) -> Formula:
    """Parse a fuzzylite Function formula (module doc) into a :class:`Formula`.

    Raises:
        FormulaError: an unknown function, a stray character, unbalanced parentheses.
    """
    toks: list[tuple[str, str, int]] = []
    pos = 0
    while pos < len(text):
        if text[pos:].strip() == "":
            break
        m = _TOKEN.match(text, pos)
        if m is None or m.end() == pos:
            raise FormulaError(f"unexpected character {text[pos:].lstrip()[:1]!r}", text, pos)
        kind = m.lastgroup
        toks.append((kind, m.group(kind), m.start(kind)))
        pos = m.end()
    names: set[str] = set()
    k = 0

    def peek() -> tuple[str, str, int] | None:
        return toks[k] if k < len(toks) else None

    def take(value: str | None = None) -> tuple[str, str, int]:
        nonlocal k
        t = peek()
        if t is None:
            raise FormulaError(f"expected {value or 'a value'}, found the end", text, len(text))
        if value is not None and t[1] != value:
            raise FormulaError(f"expected {value!r}, found {t[1]!r}", text, t[2])
        k += 1
        return t

    def binary(sub, ops):
        def parse():
            left = sub()
            while (t := peek()) is not None and t[1] in ops and t[0] in ("op", "name"):
                take()
                right = sub()
                left = (lambda f, a, b: lambda v: f(a(v), b(v)))(_OPS[t[1]], left, right)
            return left

        return parse

    def unary():
        t = peek()
        if t is not None and t[0] == "op" and t[1] in ("-", "+", "!", "~"):
            take()
            inner = unary()
            if t[1] == "-" or t[1] == "~":
                return lambda v: -inner(v)
            if t[1] == "!":
                return lambda v: (inner(v) == 0).to(inner(v).dtype)
            return inner
        return power()

    def power():
        base = atom()
        t = peek()
        if t is not None and t[1] in ("^", "**"):
            take()
            exponent = unary()
            return lambda v: torch.pow(base(v), exponent(v))
        return base

    def atom():
        t = take()
        kind, value, col = t
        if kind == "num":
            c = float(value)
            return lambda v: torch.tensor(c, dtype=_dtype(v))
        if kind == "op" and value == "(":
            inner = expr()
            take(")")
            return inner
        if kind == "name":
            nxt = peek()
            if nxt is not None and nxt[1] == "(":
                take("(")
                args = [expr()]
                while peek() is not None and peek()[1] == ",":
                    take(",")
                    args.append(expr())
                take(")")
                if value in _UNARY and len(args) == 1:
                    f, a = _UNARY[value], args[0]
                    return lambda v: f(a(v))
                if value in _BINARY and len(args) == 2:
                    f, a, b = _BINARY[value], args[0], args[1]
                    return lambda v: f(*torch.broadcast_tensors(a(v), b(v)))
                if value in _UNARY or value in _BINARY:
                    raise FormulaError(f"{value}() takes {1 if value in _UNARY else 2} argument(s), got {len(args)}", text, col)
                raise FormulaError(f"unknown function {value!r}", text, col)
            if value == "pi":
                return lambda v: torch.tensor(math.pi, dtype=_dtype(v))
            if value in _UNARY or value in _BINARY:
                raise FormulaError(f"function {value!r} needs arguments", text, col)
            names.add(value)
            return lambda v: v[value]
        raise FormulaError(f"unexpected {value!r}", text, col)

    mul = binary(unary, ("*", "/", "%"))
    add = binary(mul, ("+", "-"))
    conj = binary(add, ("and",))
    expr = binary(conj, ("or",))
    if not toks:
        raise FormulaError("empty formula", text, 0)
    node = expr()
    if k != len(toks):
        raise FormulaError(f"unexpected {toks[k][1]!r}", text, toks[k][2])
    return Formula(text, node, names)


def _dtype(variables: dict[str, Tensor]) -> torch.dtype:
    for t in variables.values():
        if isinstance(t, Tensor) and t.is_floating_point():
            return t.dtype
    return torch.get_default_dtype()
