"""Self-contained HTML reports: the one builder ``compare``, ``diagnose`` and ``report`` use.

A report is built in memory (:class:`HtmlReport`: headings, paragraphs,
lists, tables of formatted numbers, PNG figures embedded as base64, so the
page has no external assets and can be mailed as it is) and written
atomically with its JSON twin (:func:`write_json`: strict JSON, NaN and inf
as null), so a failure while computing leaves no report at all.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path

from groanmeter.io.atomic import atomic_path

STYLE = """
body { font-family: sans-serif; max-width: 1100px; margin: 1em auto; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.2em; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 3px 8px; text-align: right; vertical-align: top; }
th { background: #eef; } td.l, th.l { text-align: left; }
tr.hit { background: #e6f4e6; } tr.off { color: #777; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.3em 0; }
.bad { color: #a00; font-weight: bold; } .big { font-size: 1.3em; font-weight: bold; }
code { background: #f4f4f4; padding: 0 0.2em; }
"""


def fmt(value: object, spec: str = ".4g") -> str:
    """A table cell: numbers with ``spec``, None and NaN as "-", text escaped."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int | float):
        if isinstance(value, float) and not math.isfinite(value):
            return "-"
        return format(value, spec)
    return html.escape(str(value))


def clean(value: object) -> object:
    """NaN/inf -> None and numpy values -> Python, recursively (strict JSON)."""
    import numpy as np

    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return clean(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class HtmlReport:
    """An HTML page built part by part; :meth:`text` is the page, :meth:`write` saves it."""

    def __init__(self, title: str):
        self.title = title
        self._parts: list[str] = [f"<h1>{html.escape(title)}</h1>"]

    def heading(self, text: str, level: int = 2) -> None:
        self._parts.append(f"<h{level}>{html.escape(text)}</h{level}>")

    def paragraph(self, text: str, *, css: str = "") -> None:
        cls = f" class='{css}'" if css else ""
        self._parts.append(f"<p{cls}>{html.escape(text)}</p>")

    def code(self, text: str) -> None:
        """A line to copy, e.g. the next command."""
        self._parts.append(f"<p><code>{html.escape(text)}</code></p>")

    def bullets(self, lines: Iterable[str]) -> None:
        items = "".join(f"<li>{html.escape(line)}</li>" for line in lines)
        self._parts.append(f"<ul>{items}</ul>")

    def table(
        self,
        header: Sequence[str],
        rows: Iterable[Sequence[object]],
        *,
        left: Sequence[int] = (0,),
        row_classes: Sequence[str] | None = None,
    ) -> None:
        """A table; cells through :func:`fmt`; columns ``left`` aligned left."""

        def cell(tag: str, i: int, value: object) -> str:
            cls = " class=l" if i in left else ""
            return f"<{tag}{cls}>{fmt(value)}</{tag}>"

        out = ["<table><tr>" + "".join(cell("th", i, h) for i, h in enumerate(header)) + "</tr>"]
        for k, row in enumerate(rows):
            cls = row_classes[k] if row_classes is not None and row_classes[k] else ""
            attr = f" class='{cls}'" if cls else ""
            out.append(f"<tr{attr}>" + "".join(cell("td", i, v) for i, v in enumerate(row)))
        self._parts.append("".join(out) + "</table>")

    def figure(self, png: bytes, caption: str) -> None:
        data = base64.b64encode(png).decode("ascii")
        self._parts.append(f"<h3>{html.escape(caption)}</h3>")
        self._parts.append(f"<img alt='{html.escape(caption)}' src='data:image/png;base64,{data}'>")

    def text(self) -> str:
        head = (
            "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            f"<title>{html.escape(self.title)}</title><style>{STYLE}</style></head><body>"
        )
        return head + "\n".join(self._parts) + "</body></html>\n"

    def write(self, path: str | Path) -> Path:
        path = Path(path)
        text = self.text()
        with atomic_path(path) as tmp:
            tmp.write_text(text, encoding="utf-8")
        return path


def write_json(path: str | Path, payload: object) -> Path:
    """``payload`` as strict JSON (:func:`clean`), written atomically."""
    path = Path(path)
    text = json.dumps(clean(payload), indent=1, allow_nan=False)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path
