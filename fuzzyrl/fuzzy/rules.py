"""Rule bases as tensors, a small text syntax, and full-grid rule bases.

A rule base over ``I`` inputs and ``O`` outputs with ``R`` rules is three tensors:

* ``antecedents [R, I]`` long: the set index each input must be in, or :data:`ANY` (-1) for
  a don't-care input;
* ``weights [R]`` float in [0, 1]: the rule's weight (multiplies its firing strength); stored
  in float64 (the controller casts to its dtype);
* consequents, either ``consequents [*P, R, O]`` long -- indices into the output variables' sets
  (Mamdani, singleton COA, or the sets' peaks for a weighted average) -- or
  ``consequent_values [*P, R, O]`` float -- crisp singleton values (TSK-0 / height method).

Text syntax, one rule per line (``#`` starts a comment; case-insensitive keywords and names)::

    IF d1 IS LOW AND d2 IS HIGH THEN left IS VL AND right IS H
    IF bearing IS normal THEN left IS 0.3 AND right IS 0.3 WITH 0.5

An input may be left out of a rule (it is then "any"). Every output must be given. Parsing never
uses ``eval``; an error names the line and column and what was expected.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from .membership import Variable

__all__ = ["ANY", "RuleBase", "RuleSyntaxError", "full_grid", "parse_rules", "format_rules"]

ANY = -1


class RuleSyntaxError(ValueError):
    """Bad rule text; ``line`` and ``column`` are 1-based."""

    def __init__(self, message: str, line: int, column: int, text: str = ""):
        self.line, self.column, self.text = line, column, text
        pointer = f"\n    {text}\n    {' ' * (column - 1)}^" if text else ""
        super().__init__(f"line {line}, column {column}: {message}{pointer}")


@dataclass
class RuleBase:
    """A rule base as tensors (see the module docstring for shapes)."""

    antecedents: Tensor
    consequents: Tensor | None = None
    consequent_values: Tensor | None = None
    weights: Tensor | None = None

    def __post_init__(self):
        self.antecedents = torch.as_tensor(self.antecedents, dtype=torch.long)
        if self.antecedents.dim() != 2:
            raise ValueError(f"antecedents must be [R, I], got shape {tuple(self.antecedents.shape)}")
        r = self.antecedents.shape[0]
        if (self.consequents is None) == (self.consequent_values is None):
            raise ValueError("give exactly one of consequents (set indices) or consequent_values")
        if self.consequents is not None:
            self.consequents = torch.as_tensor(self.consequents, dtype=torch.long)
            cons = self.consequents
        else:
            self.consequent_values = torch.as_tensor(self.consequent_values, dtype=torch.float64)
            cons = self.consequent_values
        if cons.dim() < 2 or cons.shape[-2] != r:
            raise ValueError(f"consequents must be [*P, R={r}, O], got shape {tuple(cons.shape)}")
        if self.weights is None:
            self.weights = torch.ones(r, dtype=torch.float64)
        self.weights = torch.as_tensor(self.weights, dtype=torch.float64)
        if self.weights.shape != (r,):
            raise ValueError(f"weights must be [R={r}], got shape {tuple(self.weights.shape)}")
        if bool(((self.weights < 0) | (self.weights > 1)).any()):
            raise ValueError("weights must lie in [0, 1]")

    @property
    def num_rules(self) -> int:
        return self.antecedents.shape[0]

    @property
    def num_inputs(self) -> int:
        return self.antecedents.shape[1]

    @property
    def num_outputs(self) -> int:
        cons = self.consequents if self.consequents is not None else self.consequent_values
        return cons.shape[-1]

    def check(self, inputs: Sequence[Variable], outputs: Sequence[Variable]) -> None:
        """Check indices against the variables (clear error naming rule, variable and index)."""
        if self.num_inputs != len(inputs):
            raise ValueError(f"rule base has {self.num_inputs} inputs, controller has {len(inputs)}")
        if self.num_outputs != len(outputs):
            raise ValueError(f"rule base has {self.num_outputs} outputs, controller has {len(outputs)}")
        for i, var in enumerate(inputs):
            col = self.antecedents[:, i]
            bad = (col < ANY) | (col >= len(var.terms))
            if bool(bad.any()):
                r = int(torch.nonzero(bad)[0])
                raise ValueError(
                    f"rule {r}: input '{var.name}' set index {int(col[r])} is not in "
                    f"-1 (any) .. {len(var.terms) - 1}"
                )
        if self.consequents is not None:
            for o, var in enumerate(outputs):
                col = self.consequents[..., o]
                bad = (col < 0) | (col >= len(var.terms))
                if bool(bad.any()):
                    idx = tuple(int(v) for v in torch.nonzero(bad)[0])
                    raise ValueError(
                        f"rule {idx[-1]}: output '{var.name}' set index {int(col[idx])} is not in "
                        f"0 .. {len(var.terms) - 1}"
                    )


def full_grid(sets_per_input: Sequence[int]) -> Tensor:
    """All combinations of input sets, first input slowest: ``[prod(sets), I]`` long.

    ``full_grid([3, 3, 3])`` is P1's 27-rule obstacle-avoidance antecedent table.
    """
    if not sets_per_input or any(int(n) < 1 for n in sets_per_input):
        raise ValueError(f"sets_per_input must be positive counts, got {list(sets_per_input)}")
    combos = list(itertools.product(*(range(int(n)) for n in sets_per_input)))
    return torch.tensor(combos, dtype=torch.long)


# --------------------------------------------------------------------------------------------
# Text syntax.
# --------------------------------------------------------------------------------------------

_TOKEN = re.compile(
    r"\s*(?:(?P<num>[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_.\-]*)|(?P<bad>\S))"
)
_KEYWORDS = {"if", "is", "and", "then", "with"}


def _tokens(text: str):
    """Yield (kind, value, column) with kind in {'kw', 'name', 'num'}; 'bad' for stray chars."""
    pos = 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None or m.end() == pos:
            break
        pos = m.end()
        kind = m.lastgroup
        value = m.group(kind)
        col = m.start(kind) + 1
        if kind == "name" and value.lower() in _KEYWORDS:
            yield "kw", value.lower(), col
        else:
            yield kind, value, col


def _find(variables: Sequence[Variable], name: str) -> int | None:
    for i, v in enumerate(variables):
        if v.name.lower() == name.lower():
            return i
    return None


class _Line:
    """Cursor over one rule line's tokens; errors carry the line number and column."""

    def __init__(self, lineno: int, text: str):
        self.lineno, self.text = lineno, text
        self.toks = list(_tokens(text))
        self.k = 0
        self.end_col = len(text) + 1

    def fail(self, msg: str, col: int):
        raise RuleSyntaxError(msg, self.lineno, col, self.text)

    def at(self, kind: str, value: str) -> bool:
        """True (and consume it) if the next token is (kind, value)."""
        if self.k < len(self.toks) and self.toks[self.k][:2] == (kind, value):
            self.k += 1
            return True
        return False

    def take(self, kind: str, value: str | None = None, what: str = "") -> tuple[str, str, int]:
        if self.k >= len(self.toks):
            self.fail(f"expected {what or value or kind}, found end of line", self.end_col)
        t = self.toks[self.k]
        if t[0] == "bad":
            self.fail(f"unexpected character {t[1]!r}", t[2])
        if t[0] != kind or (value is not None and t[1] != value):
            self.fail(f"expected {what or value or kind}, found {t[1]!r}", t[2])
        self.k += 1
        return t

    def variable(self, variables: Sequence[Variable], role: str) -> int:
        _, name, col = self.take("name", what=f"an {role} name")
        i = _find(variables, name)
        if i is None:
            allowed = ", ".join(v.name for v in variables)
            self.fail(f"unknown {role} {name!r} (allowed: {allowed})", col)
        return i


def parse_rules(
    text: str, inputs: Sequence[Variable], outputs: Sequence[Variable]
) -> RuleBase:
    """Parse rule text (module docstring) into a :class:`RuleBase`.

    Consequents given as set names give ``consequents`` (indices); given as numbers they give
    ``consequent_values``. Mixing the two in one rule base is an error.

    Raises:
        RuleSyntaxError: with 1-based line and column, and the allowed names where relevant.
        ValueError: two inputs (or two outputs) whose names differ only in case -- names match
            case-insensitively, as set names do, so the text could not tell them apart.
    """
    for role, variables in (("input", inputs), ("output", outputs)):
        names = [v.name.lower() for v in variables]
        dup = sorted({v.name for v in variables if names.count(v.name.lower()) > 1})
        if dup:
            raise ValueError(f"duplicate {role} names {dup}: names are case-insensitive in rule text")
    ants: list[list[int]] = []
    cons: list[list[float]] = []
    weights: list[float] = []
    numeric: bool | None = None
    for lineno, raw_line in enumerate(text.splitlines(), start=1):
        line = raw_line.split("#", 1)[0].rstrip()
        if not line.strip():
            continue
        cur = _Line(lineno, line)
        cur.take("kw", "if", "'IF'")
        ant = [ANY] * len(inputs)
        while True:
            col = cur.toks[cur.k][2] if cur.k < len(cur.toks) else cur.end_col
            i = cur.variable(inputs, "input")
            if ant[i] != ANY:
                cur.fail(f"input {inputs[i].name!r} appears twice in this rule", col)
            cur.take("kw", "is", "'IS'")
            _, tname, tcol = cur.take("name", what=f"a set of {inputs[i].name!r}")
            try:
                ant[i] = inputs[i].term_index(tname)
            except KeyError as err:
                cur.fail(err.args[0], tcol)
            if cur.at("kw", "and"):
                continue
            cur.take("kw", "then", "'AND' or 'THEN'")
            break
        con: list[float | None] = [None] * len(outputs)
        while True:
            col = cur.toks[cur.k][2] if cur.k < len(cur.toks) else cur.end_col
            o = cur.variable(outputs, "output")
            if con[o] is not None:
                cur.fail(f"output {outputs[o].name!r} appears twice in this rule", col)
            cur.take("kw", "is", "'IS'")
            if cur.k >= len(cur.toks):
                cur.fail(f"expected a set of {outputs[o].name!r} or a number, found end of line", cur.end_col)
            kind, value, col = cur.toks[cur.k]
            cur.k += 1
            if kind == "num":
                is_num, val = True, float(value)
            elif kind == "name":
                is_num = False
                try:
                    val = float(outputs[o].term_index(value))
                except KeyError as err:
                    cur.fail(err.args[0], col)
            else:
                cur.fail(f"expected a set of {outputs[o].name!r} or a number, found {value!r}", col)
            if numeric is None:
                numeric = is_num
            elif numeric != is_num:
                cur.fail("mixing numeric and named consequents in one rule base", col)
            con[o] = val
            if not cur.at("kw", "and"):
                break
        weight = 1.0
        if cur.at("kw", "with"):
            _, wv, wcol = cur.take("num", what="a weight in [0, 1]")
            weight = float(wv)
            if not 0.0 <= weight <= 1.0:
                cur.fail(f"weight {weight} is not in [0, 1]", wcol)
        if cur.k < len(cur.toks):
            t = cur.toks[cur.k]
            cur.fail(f"unexpected {t[1]!r} after the rule", t[2])
        missing = [outputs[o].name for o, v in enumerate(con) if v is None]
        if missing:
            cur.fail(f"no conclusion for output(s) {', '.join(missing)}", cur.end_col)
        ants.append(ant)
        cons.append(con)  # type: ignore[arg-type]
        weights.append(weight)
    if not ants:
        raise RuleSyntaxError("no rules found", 1, 1)
    antecedents = torch.tensor(ants, dtype=torch.long)
    w = torch.tensor(weights, dtype=torch.float64)
    if numeric:
        return RuleBase(antecedents, consequent_values=torch.tensor(cons, dtype=torch.float64), weights=w)
    return RuleBase(antecedents, consequents=torch.tensor(cons).long(), weights=w)


def format_rules(
    rules: RuleBase, inputs: Sequence[Variable], outputs: Sequence[Variable], member: int = 0
) -> str:
    """Print a rule base in the text syntax (inverse of :func:`parse_rules`).

    For a population rule base (``consequents [P, R, O]``) ``member`` picks which one.
    """
    rules.check(inputs, outputs)
    lines = []
    cons = rules.consequents if rules.consequents is not None else rules.consequent_values
    if cons.dim() > 2:
        cons = cons.reshape(-1, *cons.shape[-2:])[member]
    for r in range(rules.num_rules):
        conds = [
            f"{inputs[i].name} IS {inputs[i].terms[int(j)].name}"
            for i, j in enumerate(rules.antecedents[r].tolist())
            if j != ANY
        ]
        if rules.consequents is not None:
            concl = [f"{outputs[o].name} IS {outputs[o].terms[int(j)].name}" for o, j in enumerate(cons[r].tolist())]
        else:
            concl = [f"{outputs[o].name} IS {float(v):.9g}" for o, v in enumerate(cons[r].tolist())]
        if not conds:
            raise ValueError(f"rule {r} has no condition (all inputs 'any'): not expressible as text")
        line = f"IF {' AND '.join(conds)} THEN {' AND '.join(concl)}"
        w = float(rules.weights[r])
        if w != 1.0:
            line += f" WITH {w:.9g}"
        lines.append(line)
    return "\n".join(lines) + "\n"
