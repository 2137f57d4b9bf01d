"""The marks a report figure records, and the text and line styles they use (:mod:`seamag.report._plot`).

Each mark is in data coordinates and drawn clipped to its axes by :mod:`seamag.report._svg` (the
page) or :mod:`seamag.report._png` (``report --png``): :class:`Line`, :class:`Points`,
:class:`Band`, :class:`Rects`, :class:`Rule`, :class:`Span`, :class:`ErrorBars`, :class:`Note`;
a :class:`Legend` of :class:`Entry` rows. Sizes are the figure's pixels; :data:`TEXT` the text
sizes; :func:`text_width` the estimate that spaces a legend's columns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "TEXT", "FONT_FAMILY", "DASHED", "DOTTED", "text_width", "line_dash",
    "Line", "Points", "Band", "Rects", "Rule", "Span", "ErrorBars", "Note", "Entry", "Legend",
]  # fmt: skip

#: Text sizes, px (matplotlib's 12 pt labels, 12.5 pt titles and 11 pt ticks and legends at 100 dpi).
TEXT = {"label": 16.7, "title": 17.4, "tick": 15.3, "legend": 15.3, "small": 13.9, "note": 13.9}
#: The page's font stack (page.css's body), for the SVG's text.
FONT_FAMILY = 'system-ui, -apple-system, "Segoe UI", Roboto, "Noto Sans", "DejaVu Sans", Arial, sans-serif'
#: matplotlib's ``"--"`` and ``":"`` in multiples of the line width.
DASHED = (3.7, 1.6)
DOTTED = (1.0, 1.65)
#: Average advance of a character, in ems (DejaVu Sans and the system sans fonts are near 0.55–0.6).
_EM_ADVANCE = 0.58


def text_width(text: str, size: float) -> float:
    """An estimate of the drawn width of ``text`` at ``size`` px (for spacing legend columns).

    >>> round(text_width("abcd", 10.0), 1)
    23.2
    """
    return len(text) * size * _EM_ADVANCE


def line_dash(style: object) -> tuple[float, ...] | None:
    """A line style as on/off multiples of the line width (None: solid).

    It takes a matplotlib style (``"-"``, ``"--"``, ``":"``, ``(0, (on, off, …))``, the palette's)
    or the multiples themselves.

    >>> line_dash("-"), line_dash((0, (6, 2))), line_dash((3.7, 1.6))
    (None, (6.0, 2.0), (3.7, 1.6))
    """
    if style in (None, "-", "solid", "none", ""):
        return None
    if isinstance(style, tuple) and style and all(isinstance(v, (int, float)) for v in style):
        return tuple(float(v) for v in style)
    if style in ("--", "dashed"):
        return DASHED
    if style in (":", "dotted"):
        return DOTTED
    if isinstance(style, tuple) and len(style) == 2 and isinstance(style[1], tuple):
        return tuple(float(v) for v in style[1])
    raise ValueError(f"line style {style!r} is not one the report draws")


@dataclass
class Line:
    """A polyline through ``(x, y)`` (NaN breaks it), with optional markers every ``markevery`` points."""

    x: np.ndarray
    y: np.ndarray
    color: str
    width: float = 1.8
    dash: tuple[float, ...] | None = None
    alpha: float = 1.0
    marker: str | None = None
    marker_size: float = 7.0
    markevery: int = 1
    marker_edge: str | None = None
    label: str = ""
    cap: str = "butt"


@dataclass
class Points:
    """Markers (filled discs of ``size`` px) at ``(x, y)``: a scatter plot."""

    x: np.ndarray
    y: np.ndarray
    color: str
    size: float = 3.4
    alpha: float = 1.0


@dataclass
class Band:
    """The area between ``lo`` and ``hi`` along ``x`` (NaN leaves a gap)."""

    x: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    color: str
    alpha: float = 0.35


@dataclass
class Rects:
    """Rectangles ``[x0, x1] × [y0, y1]`` with one fill colour each (a histogram, a cell map, a colour bar)."""

    x0: np.ndarray
    x1: np.ndarray
    y0: np.ndarray
    y1: np.ndarray
    colors: list[str]
    alpha: float = 1.0
    edge: str | None = None
    edge_width: float = 0.8


@dataclass
class Rule:
    """A line across the axes: horizontal at ``y = value`` (``axis="y"``) or vertical at ``x = value``."""

    value: float
    axis: str
    color: str
    width: float = 1.1
    dash: tuple[float, ...] | None = None
    label: str = ""


@dataclass
class Span:
    """A shaded strip across the axes: ``lo ≤ x ≤ hi`` (``axis="x"``) or ``lo ≤ y ≤ hi``."""

    lo: float
    hi: float
    axis: str
    color: str
    alpha: float = 0.15


@dataclass
class ErrorBars:
    """Markers at ``(x, y)`` with vertical bars ``y ± err`` and caps ``cap`` px wide each side."""

    x: np.ndarray
    y: np.ndarray
    err: np.ndarray
    color: str
    marker: str = "o"
    marker_size: float = 7.0
    width: float = 1.5
    cap: float = 4.2


@dataclass
class Note:
    """A text at ``(x, y)``: data coordinates, or fractions of the axes with ``coords="axes"``."""

    x: float
    y: float
    text: str
    size: float = TEXT["note"]
    color: str = "black"
    anchor: str = "start"
    coords: str = "data"


@dataclass
class Entry:
    """One legend entry: a line sample (``kind="line"``), a marker (``"marker"``) or a filled patch."""

    label: str
    color: str
    kind: str = "line"
    width: float = 1.8
    dash: tuple[float, ...] | None = None
    marker: str | None = None
    marker_size: float = 7.0
    alpha: float = 1.0


@dataclass
class Legend:
    """Entries laid out in ``ncols`` columns from the top-left corner ``(left, top)`` (figure px)."""

    entries: list[Entry]
    left: float
    top: float
    ncols: int = 1
    size: float = TEXT["legend"]

    @property
    def row_height(self) -> float:
        """Height of one row, px."""
        return 1.45 * self.size

    def _columns(self) -> list[list[Entry]]:
        rows = -(-len(self.entries) // max(1, self.ncols))
        # matplotlib fills a multi-column legend column by column
        return [self.entries[c * rows : (c + 1) * rows] for c in range(-(-len(self.entries) // max(1, rows)))]

    def column_widths(self) -> list[float]:
        """Width of each column: the swatch, a gap and its longest label (estimated), px."""
        return [
            2.0 * self.size + 8.0 + max(text_width(e.label, self.size) for e in col) + 1.2 * self.size
            for col in self._columns()
        ]

    @property
    def width(self) -> float:
        """The legend's width (estimated), px."""
        return float(sum(self.column_widths()))

    def places(self) -> list[tuple[Entry, float, float]]:
        """Each entry with the left edge of its swatch and the middle of its row, figure px."""
        out = []
        x = self.left
        for col, w in zip(self._columns(), self.column_widths()):
            for row, e in enumerate(col):
                out.append((e, x, self.top + (row + 0.5) * self.row_height))
            x += w
        return out
