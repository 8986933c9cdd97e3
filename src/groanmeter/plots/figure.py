"""One place that sets up matplotlib for every groanmeter figure.

- :func:`new_figure` makes a :class:`matplotlib.figure.Figure` on the Agg
  canvas: no pyplot, no display, no global backend switch, nothing to close.
  Its layout is ``tight_layout``, run once when the figure is written
  (constrained layout cost most of a report's drawing time), or none for a
  figure arranged by hand (``new_figure(..., tight=False)`` and
  ``fig.subplots_adjust``).
- :func:`save_figure` writes a figure atomically
  (:func:`groanmeter.io.atomic.atomic_path`) in the format its suffix names;
  :func:`check_figure_path` refuses a path without a known figure suffix
  with a one-line error, and can run before any computation.
- :func:`figure_png` returns PNG bytes for embedding in an HTML report.
- :func:`decimate_minmax` and :func:`plot_line` draw only what a person can
  see: a line of more samples than its axes have pixel columns becomes the
  minimum and maximum of each column (in their original order), so every
  peak survives and a 2^18-point spectrum costs a few thousand points.

Use in a report figure::

    fig = new_figure((7.5, 3.2))
    ax = fig.add_subplot()
    plot_line(ax, freqs_hz, amplitude, lw=0.7)
    png = figure_png(fig)  # or save_figure(fig, "spectrum.svg")
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from groanmeter.errors import GroanmeterError
from groanmeter.io.atomic import atomic_path

#: Figure formats by suffix (matplotlib's Agg, PDF, SVG and PS writers).
FIGURE_SUFFIXES = (".png", ".pdf", ".svg", ".svgz", ".eps", ".ps", ".jpg", ".jpeg", ".tif",
                   ".tiff", ".webp")  # fmt: skip

#: Resolution of a figure unless given, dots per inch.
DEFAULT_DPI = 100


def new_figure(figsize_in: tuple[float, float], *, dpi: float = DEFAULT_DPI, tight: bool = True):
    """A new figure of ``figsize_in`` (width, height) inches on the Agg canvas.

    ``tight``: ``tight_layout`` runs once, when the figure is written; False
    keeps the layout as set (``fig.subplots_adjust``).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize_in, dpi=dpi, layout="tight" if tight else None)
    FigureCanvasAgg(fig)
    return fig


def check_figure_path(path: str | Path) -> Path:
    """``path`` as a Path if its suffix names a figure format; else a one-line GroanmeterError."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in FIGURE_SUFFIXES:
        return path
    known = ", ".join(FIGURE_SUFFIXES)
    if not suffix:
        raise GroanmeterError(f"{path}: no figure format suffix; name it with one of {known}")
    raise GroanmeterError(f"{path}: unknown figure format {path.suffix!r}; use one of {known}")


def save_figure(fig, path: str | Path, *, dpi: float | None = None) -> Path:
    """Write ``fig`` to ``path`` atomically, in the format of its suffix; return the path.

    Raises GroanmeterError naming the path for a missing or unknown suffix
    (:data:`FIGURE_SUFFIXES`); nothing is written then.
    """
    path = check_figure_path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lower().lstrip("."), dpi=dpi or fig.dpi)
    return path


def figure_png(fig, *, dpi: float | None = None) -> bytes:
    """``fig`` as PNG bytes (for an HTML report's ``data:`` URI)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi or fig.dpi)
    return buffer.getvalue()


def pixel_columns(ax) -> int:
    """Width of ``ax`` in pixel columns at the figure's resolution (before layout)."""
    fig = ax.get_figure()
    return max(1, int(round(ax.get_position().width * fig.get_figwidth() * fig.dpi)))


def decimate_minmax(x: np.ndarray, y: np.ndarray, n_columns: int) -> tuple[np.ndarray, np.ndarray]:
    """At most ``2 n_columns`` points of the line (x, y) that look the same at that width.

    Splits the samples into ``n_columns`` runs of equal count (x is taken as
    sorted and about evenly spaced, as time and frequency axes are) and keeps
    each run's minimum and maximum sample, in their original order, so
    every peak and dip is drawn. NaN samples are ignored. A line of at most
    ``2 n_columns`` samples is returned unchanged.
    """
    x, y = np.asarray(x), np.asarray(y)
    if x.shape != y.shape or x.ndim != 1:
        raise GroanmeterError(f"a line needs equal 1-D x and y (got {x.shape} and {y.shape})")
    n_columns = max(1, int(n_columns))
    if y.size <= 2 * n_columns:
        return x, y
    per = math.ceil(y.size / n_columns)
    n_bins = math.ceil(y.size / per)
    padded = np.full(n_bins * per, np.nan)
    padded[: y.size] = y
    runs = padded.reshape(n_bins, per)
    empty = np.all(np.isnan(runs), axis=1)
    filled = np.where(np.isnan(runs), 0.0, runs)
    low = np.where(np.isnan(runs), np.inf, filled).argmin(axis=1)
    high = np.where(np.isnan(runs), -np.inf, filled).argmax(axis=1)
    first, second = np.minimum(low, high), np.maximum(low, high)
    start = np.arange(n_bins) * per
    index = np.column_stack([start + first, start + second])[~empty].ravel()
    return x[index], y[index]


def plot_line(ax, x: np.ndarray, y: np.ndarray, *, n_columns: int | None = None, **style):
    """``ax.plot(x, y, **style)`` of the line decimated to the axes' pixel width.

    ``n_columns`` overrides the width (e.g. for axes resized later).
    """
    xs, ys = decimate_minmax(x, y, n_columns or pixel_columns(ax))
    return ax.plot(xs, ys, **style)
