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
A plain name reads the row's own channel, so ``sqrt_Q4 > 0.3`` holds g
(accelerometers) and Pa (microphones) to one limit. ``CHANNEL.NAME``
(``caliper.sqrt_Q4``, channel matched case-insensitively) reads that
channel's row of the same event, so a limit applies in one unit, and two
channels can be combined (``caliper.sqrt_Q4 > 0.3 and driver_ear.level_db > 70``).

An expression is evaluated on every event row (one per event and rated
channel); a row *offends* when it is true, and an event violates the gate
once per condition, listing the channels whose rows offend (one line per
event, whichever channels saw it). An expression of channel-qualified names
only is evaluated once per event. A comparison with a missing value (None,
e.g. ``fundamental_hz`` of a creak, or a channel the event has no row for)
is false. An unknown name is an error that lists the known ones.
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
      | (?P<name>[A-Za-z0-9_]+\.[A-Za-z_][A-Za-z0-9_]*|[A-Za-z_][A-Za-z0-9_]*)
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
    "dominant_line_hz",
    "n_discernible",
    "area_50_250",
)


def default_analysis_names() -> tuple[str, ...]:
    """Every event-row name the default analysis (:mod:`groanmeter.batch.analysis`) writes,
    so a condition can be checked before a run: the event fields, the metric row
    (:func:`groanmeter.analysis.metrics.event_metrics`) and the spectrum row."""
    from groanmeter.analysis.events import EVENT_FIELDS
    from groanmeter.analysis.metrics import METRIC_KEYS
    from groanmeter.batch.analysis import N_ORDERS

    metric_row = ("quantity", "unit", "level_db", "level_dba", "noise_class", "dominant_hz")
    metric_row += ("rank", "detected_on", *METRIC_KEYS)
    spectrum_row = (
        "df_hz",
        "band_width_hz",
        *(f"order_{k}_amplitude" for k in range(1, N_ORDERS + 1)),
    )
    row = ("recording", "recording_index", "event_id")
    names = (*STANDARD_NAMES, *EVENT_FIELDS, *metric_row, *spectrum_row, *row)
    return tuple(dict.fromkeys(names))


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
                f"condition {text!r}: cannot read {text[pos:].strip()!r} (at character {pos + 1})"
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
        return GroanmeterError(f"condition {self.text!r}: {what}")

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


def split_name(name: str) -> tuple[str | None, str]:
    """``"caliper.sqrt_Q4"`` -> ``("caliper", "sqrt_Q4")``; ``"Q1"`` -> ``(None, "Q1")``."""
    channel, dot, metric = name.rpartition(".")
    return (channel, metric) if dot else (None, name)


def _lookup(name: str, row: dict, by_channel: dict[str, dict]) -> object:
    channel, metric = split_name(name)
    if channel is None:
        return row.get(metric)
    other = by_channel.get(channel.lower())
    return None if other is None else other.get(metric)


def _evaluate(node: Node, row: dict, by_channel: dict[str, dict]) -> object:
    kind = node[0]
    if kind in ("num", "str"):
        return node[1]
    if kind == "name":
        value = _lookup(node[1], row, by_channel)
        if value is None:
            raise _Missing
        return value
    if kind == "neg":
        return -_evaluate(node[1], row, by_channel)
    if kind == "cmp":
        try:
            left = _evaluate(node[2], row, by_channel)
            right = _evaluate(node[3], row, by_channel)
            return bool(_COMPARE[node[1]](left, right))
        except _Missing:
            return False
        except TypeError:
            return False
    if kind == "not":
        return not _evaluate(node[1], row, by_channel)
    if kind == "and":
        return bool(_evaluate(node[1], row, by_channel)) and bool(
            _evaluate(node[2], row, by_channel)
        )
    return bool(_evaluate(node[1], row, by_channel)) or bool(_evaluate(node[2], row, by_channel))


@dataclass(frozen=True)
class Condition:
    """One parsed ``--fail-if`` expression.

    Attributes
    ----------
    text : str
        The expression as written.
    names : tuple of str
        The names it reads (``sqrt_Q4``, ``caliper.sqrt_Q4``), in order of appearance.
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

    @property
    def channels(self) -> tuple[str, ...]:
        """The channels named by ``CHANNEL.NAME`` terms, in order of appearance."""
        named = (split_name(n)[0] for n in self.names)
        return tuple(dict.fromkeys(c for c in named if c is not None))

    @property
    def per_event(self) -> bool:
        """True when every name is channel-qualified: one verdict per event, not per row."""
        return all(split_name(n)[0] is not None for n in self.names)

    def check_names(self, known: Iterable[str], channels: Iterable[str] | None = None) -> None:
        """Raise GroanmeterError when the expression reads a metric not in ``known``, or
        (when ``channels`` is given) a channel not in ``channels`` (case-insensitive)."""
        known = set(known)
        unknown = [n for n in self.names if split_name(n)[1] not in known]
        if unknown:
            raise GroanmeterError(
                f"condition {self.text!r}: unknown name(s) {', '.join(unknown)}; "
                f"known: {', '.join(sorted(known))}, each optionally as CHANNEL.NAME"
            )
        if channels is None:
            return
        channels = list(dict.fromkeys(channels))
        lowered = {c.lower() for c in channels}
        missing = [c for c in self.channels if c.lower() not in lowered]
        if missing:
            raise GroanmeterError(
                f"condition {self.text!r}: no channel {missing[0]!r} in the campaign; "
                f"channels: {', '.join(channels) or 'none'}"
            )

    def __call__(self, row: dict, event_rows: Sequence[dict] = ()) -> bool:
        """The verdict on ``row``; ``CHANNEL.NAME`` reads the row of ``event_rows`` (the
        rows of the same event, one per channel) whose channel is CHANNEL."""
        by_channel = {str(r.get("channel", "")).lower(): r for r in event_rows or (row,)}
        return bool(_evaluate(self._tree, row, by_channel))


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

    def check_names(
        self, known_names: Iterable[str], channels: Iterable[str] | None = None
    ) -> None:
        """Raise GroanmeterError when a condition reads an unknown metric (or channel)."""
        known = set(known_names) | set(STANDARD_NAMES)
        for condition in self.conditions:
            condition.check_names(known, channels)

    def check(self, rows: Sequence[dict], known_names: Iterable[str]) -> list[Violation]:
        """Violations over ``rows`` (each with ``recording``, ``event_id``, ``channel``).

        A channel-qualified name must name a channel of ``rows`` (when there are any).
        """
        self.check_names(known_names, [str(r.get("channel", "")) for r in rows] if rows else None)
        events: dict[tuple, list[dict]] = {}
        for row in rows:
            events.setdefault((row.get("recording"), row.get("event_id")), []).append(row)
        violations = []
        for condition in self.conditions:
            for event_rows in events.values():
                offending: dict[str, dict] = {}
                for row in event_rows:
                    if not condition(row, event_rows):
                        continue
                    by_channel = {str(r.get("channel", "")).lower(): r for r in event_rows}
                    channel = (
                        "+".join(condition.channels)
                        if condition.per_event
                        else str(row.get("channel", ""))
                    )
                    offending[channel] = {n: _lookup(n, row, by_channel) for n in condition.names}
                    if condition.per_event:
                        break  # the same verdict on every row of the event
                if offending:
                    first = event_rows[0]
                    violations.append(
                        Violation(
                            condition=condition.text,
                            recording=str(first.get("recording", "")),
                            event_id=first.get("event_id"),
                            channels=tuple(offending),
                            values=offending,
                        )
                    )
        return violations
