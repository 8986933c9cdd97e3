"""CI gating: ``--fail-if "sqrt_Q4 > 0.3"`` expressions, parsed without ``eval``.

Grammar (keywords case-insensitive)::

    expr    := and_expr ("or" and_expr)*
    and_expr:= not_expr ("and" not_expr)*
    not_expr:= "not" not_expr | compare
    compare := term (("<" | "<=" | ">" | ">=" | "==" | "!=") term)?
    term    := NUMBER | NAME | 'string' | "string" | "-" term | "(" expr ")"

Names are metric columns of an event row (:func:`groanmeter.batch.stats.event_rows`):
``Q1, Q2, Q3, Q4, sqrt_Q4, duration_s, n_impulses, impulse_rate_hz, kind,
peak_abs, fundamental_hz, n_discernible, area_50_250`` ... and ``channel``.
An expression is evaluated on every event row (one per event and rated
channel); a row *offends* when it is true, and an event violates the gate
once per condition, listing the channels whose rows offend (one line per
event, whichever channels saw it). A comparison with a missing value (None,
e.g. ``fundamental_hz`` of a creak) is false. An unknown name is an error
that lists the known ones.
"""

from __future__ import annotations

import operator
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

from groanmeter.errors import GroanmeterError

_TOKEN = re.compile(
    r"""\s*(?:
        (?P<number>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
      | (?P<name>[A-Za-z_][A-Za-z0-9_]*)
      | (?P<string>'[^']*'|"[^"]*")
      | (?P<op><=|>=|==|!=|<|>|\(|\)|-)
    )""",
    re.VERBOSE,
)

_COMPARE: dict[str, Callable[[object, object], bool]] = {
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
    "==": operator.eq,
    "!=": operator.ne,
}
_KEYWORDS = ("and", "or", "not")

#: Names always accepted (the default analysis' event-row fields), so a gate
#: on a campaign without any event is not an error.
STANDARD_NAMES = (
    "Q1",
    "Q2",
    "Q3",
    "Q4",
    "sqrt_Q4",
    "duration_s",
    "start_s",
    "end_s",
    "n_impulses",
    "impulse_rate_hz",
    "kind",
    "peak_abs",
    "channel",
    "event_channel",
    "fundamental_hz",
    "n_discernible",
    "area_50_250",
)

# An expression tree: ("num", v) | ("str", s) | ("name", n) | ("neg", t)
# | ("cmp", op, a, b) | ("and", a, b) | ("or", a, b) | ("not", a)
Node = tuple


def _tokens(text: str) -> list[tuple[str, str]]:
    out, pos = [], 0
    text = text.rstrip()
    while pos < len(text):
        match = _TOKEN.match(text, pos)
        if match is None or match.end() == pos:
            raise GroanmeterError(
                f"--fail-if {text!r}: cannot read {text[pos:].strip()!r} (at character {pos + 1})"
            )
        kind = match.lastgroup
        value = match.group(kind)
        if kind == "name" and value.lower() in _KEYWORDS:
            kind, value = "op", value.lower()
        out.append((kind, value))
        pos = match.end()
    return out


class _Parser:
    def __init__(self, text: str):
        self.text = text
        self.tokens = _tokens(text)
        self.pos = 0

    def error(self, what: str) -> GroanmeterError:
        return GroanmeterError(f"--fail-if {self.text!r}: {what}")

    def peek(self) -> tuple[str, str] | None:
        return self.tokens[self.pos] if self.pos < len(self.tokens) else None

    def take(self, value: str | None = None) -> tuple[str, str]:
        token = self.peek()
        if token is None:
            raise self.error("unexpected end of expression")
        if value is not None and token != ("op", value):
            raise self.error(f"expected {value!r}, found {token[1]!r}")
        self.pos += 1
        return token

    def parse(self) -> Node:
        if not self.tokens:
            raise self.error("empty expression")
        node = self.expr()
        if self.peek() is not None:
            raise self.error(f"unexpected {self.peek()[1]!r}")
        return node

    def expr(self) -> Node:
        node = self.and_expr()
        while self.peek() == ("op", "or"):
            self.take()
            node = ("or", node, self.and_expr())
        return node

    def and_expr(self) -> Node:
        node = self.not_expr()
        while self.peek() == ("op", "and"):
            self.take()
            node = ("and", node, self.not_expr())
        return node

    def not_expr(self) -> Node:
        if self.peek() == ("op", "not"):
            self.take()
            return ("not", self.not_expr())
        return self.compare()

    def compare(self) -> Node:
        left = self.term()
        token = self.peek()
        if token is not None and token[0] == "op" and token[1] in _COMPARE:
            self.take()
            return ("cmp", token[1], left, self.term())
        return left

    def term(self) -> Node:
        kind, value = self.take()
        if kind == "number":
            return ("num", float(value))
        if kind == "string":
            return ("str", value[1:-1])
        if kind == "name":
            return ("name", value)
        if value == "-":
            return ("neg", self.term())
        if value == "(":
            node = self.expr()
            self.take(")")
            return node
        raise self.error(f"unexpected {value!r}")


def _names(node: Node) -> list[str]:
    if node[0] == "name":
        return [node[1]]
    return [n for child in node[1:] if isinstance(child, tuple) for n in _names(child)]


def _is_boolean(node: Node) -> bool:
    return node[0] in ("cmp", "and", "or", "not")


def _well_formed(node: Node) -> bool:
    """Operands of and/or/not are conditions; operands of a comparison are values."""
    if node[0] in ("and", "or", "not"):
        return all(_is_boolean(c) and _well_formed(c) for c in node[1:])
    if node[0] == "cmp":
        return not _is_boolean(node[2]) and not _is_boolean(node[3])
    return True


class _Missing(Exception):
    """A compared value is None: the comparison is false."""


def _evaluate(node: Node, row: dict) -> object:
    kind = node[0]
    if kind in ("num", "str"):
        return node[1]
    if kind == "name":
        value = row.get(node[1])
        if value is None:
            raise _Missing
        return value
    if kind == "neg":
        return -_evaluate(node[1], row)
    if kind == "cmp":
        try:
            left, right = _evaluate(node[2], row), _evaluate(node[3], row)
            return bool(_COMPARE[node[1]](left, right))
        except _Missing:
            return False
        except TypeError:
            return False
    if kind == "not":
        return not _evaluate(node[1], row)
    if kind == "and":
        return bool(_evaluate(node[1], row)) and bool(_evaluate(node[2], row))
    return bool(_evaluate(node[1], row)) or bool(_evaluate(node[2], row))


@dataclass(frozen=True)
class Condition:
    """One parsed ``--fail-if`` expression.

    Attributes
    ----------
    text : str
        The expression as written.
    names : tuple of str
        The metric names it reads, in order of appearance.
    """

    text: str
    names: tuple[str, ...]
    _tree: Node

    @classmethod
    def parse(cls, text: str) -> Condition:
        """Parse ``text``; raise GroanmeterError (one line) on a syntax error."""
        parser = _Parser(text)
        tree = parser.parse()
        if not (_is_boolean(tree) and _well_formed(tree)):
            raise parser.error(
                "is not a condition: combine comparisons such as 'sqrt_Q4 > 0.3' with and/or/not"
            )
        return cls(text=text, names=tuple(dict.fromkeys(_names(tree))), _tree=tree)

    def check_names(self, known: Iterable[str]) -> None:
        """Raise GroanmeterError when the expression reads a name not in ``known``."""
        known = set(known)
        unknown = [n for n in self.names if n not in known]
        if unknown:
            raise GroanmeterError(
                f"--fail-if {self.text!r}: unknown name(s) {', '.join(unknown)}; "
                f"known: {', '.join(sorted(known))}"
            )

    def __call__(self, row: dict) -> bool:
        return bool(_evaluate(self._tree, row))


@dataclass(frozen=True)
class Violation:
    """An event that trips a condition on one or more of its rated channels.

    Attributes
    ----------
    condition : str
    recording : str
    event_id : int
        The event's id (the one id of ``groanmeter detect``).
    channels : tuple of str
        The rated channels whose rows trip the condition, in row order.
    values : dict
        Per offending channel, the values of the names the condition reads.
    """

    condition: str
    recording: str
    event_id: int
    channels: tuple[str, ...]
    values: dict[str, dict]

    def to_dict(self) -> dict:
        return {
            "condition": self.condition,
            "recording": self.recording,
            "event_id": self.event_id,
            "channels": list(self.channels),
            "values": {c: dict(v) for c, v in self.values.items()},
        }

    def line(self) -> str:
        shown = "; ".join(
            f"{channel} " + ", ".join(f"{k}={_fmt(v)}" for k, v in values.items())
            for channel, values in self.values.items()
        )
        return f"{self.recording}: event {self.event_id}: {shown} (fail-if {self.condition})"


def _fmt(value: object) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


class Gate:
    """Several ``--fail-if`` conditions; any one true on any event row fails the gate."""

    def __init__(self, expressions: Sequence[str]):
        self.conditions = [Condition.parse(e) for e in expressions]

    def __bool__(self) -> bool:
        return bool(self.conditions)

    def check(self, rows: Sequence[dict], known_names: Iterable[str]) -> list[Violation]:
        """Violations over ``rows`` (each with ``recording``, ``event_id``, ``channel``).

        One violation per condition and event, in row order.
        """
        known = set(known_names) | set(STANDARD_NAMES)
        for condition in self.conditions:
            condition.check_names(known)
        violations = []
        for condition in self.conditions:
            offending: dict[tuple[str, object], dict[str, dict]] = {}
            for row in rows:
                if condition(row):
                    key = (str(row.get("recording", "")), row.get("event_id"))
                    offending.setdefault(key, {})[str(row.get("channel", ""))] = {
                        n: row.get(n) for n in condition.names
                    }
            violations += [
                Violation(
                    condition=condition.text,
                    recording=recording,
                    event_id=event_id,
                    channels=tuple(values),
                    values=values,
                )
                for (recording, event_id), values in offending.items()
            ]
        return violations
