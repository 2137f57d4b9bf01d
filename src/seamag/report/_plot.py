"""A small plotting kit for the report's figures: a figure is a recorded scene, drawn as SVG or PNG.

A :class:`Figure` (its size in pixels) holds :class:`Axes` (a box in pixels with linear or log
axes, ticks from :func:`nice_ticks`, grid, labels, title, a legend outside the data) and figure-level
texts and legends. Each axes records primitives in data coordinates — :class:`Line`, :class:`Points`,
:class:`Band`, :class:`Rects`, :class:`Rule`, :class:`Span`, :class:`Note` — clipped to the axes when
drawn. Nothing is drawn here: :mod:`seamag.report._svg` writes the scene as SVG text (the page),
:mod:`seamag.report._png` hands it to matplotlib (``report --png``), so each figure is defined once.

Sizes are pixels of the figure (a full-width figure is 1000 px wide, the page's content width on a
laptop); text sizes too, so :attr:`Figure.min_text_px` is the smallest text drawn, the number the
page's phone rule needs (:func:`seamag.report._markup.img`). Widths of lines are in pixels, dash
patterns in multiples of the line's width (as matplotlib's, so the palette's dashes serve both).

No layout engine: each figure places its axes with fixed margins (:meth:`Figure.grid`), the room its
labels and outside legends need at the sizes of :data:`TEXT`; the width of a text is estimated
(:func:`text_width`) only to space a legend's columns.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "TEXT",
    "FONT_FAMILY",
    "Figure",
    "Axes",
    "Line",
    "Points",
    "Band",
    "Rects",
    "Rule",
    "Span",
    "Note",
    "ErrorBars",
    "Legend",
    "Entry",
    "nice_ticks",
    "log_ticks",
    "equal_box",
    "tick_label",
    "colormap",
    "text_width",
    "DASHED",
    "DOTTED",
    "line_dash",
]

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


def nice_ticks(lo: float, hi: float, target: int = 6) -> np.ndarray:
    """Round tick values between ``lo`` and ``hi``: steps of 1, 2, 2.5 or 5 × 10ᵏ, the most up to ``target + 1``.

    >>> nice_ticks(0.0, 360.0, 8).tolist()
    [0.0, 50.0, 100.0, 150.0, 200.0, 250.0, 300.0, 350.0]
    >>> nice_ticks(-0.013, 0.013, 6).tolist()
    [-0.01, -0.005, 0.0, 0.005, 0.01]
    >>> nice_ticks(-3100.0, 1600.0, 4).tolist()
    [-3000.0, -2000.0, -1000.0, 0.0, 1000.0]
    """
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return np.array([lo]) if math.isfinite(lo) else np.array([])
    k = math.floor(math.log10((hi - lo) / max(1, target)))
    best = None
    for e in (k - 1, k, k + 1, k + 2):
        for m in (1.0, 2.0, 2.5, 5.0):
            step = m * 10.0**e
            first, last = math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9)
            count = last - first + 1
            if 2 <= count <= target + 1 and (best is None or count > best[0]):
                best = (count, step, first, last)
    if best is None:  # a range too short for two round ticks: its middle
        return np.array([0.5 * (lo + hi)])
    _, step, first, last = best
    ticks = np.arange(first, last + 1) * step
    ticks[np.abs(ticks) < step * 1e-9] = 0.0
    return ticks


def _step_decimals(ticks: np.ndarray) -> int:
    """Decimals that tell the ticks apart (their step's)."""
    if ticks.size < 2:
        v = abs(float(ticks[0])) if ticks.size else 1.0
        return max(0, 2 - int(math.floor(math.log10(v)))) if v > 0 else 0
    step = float(np.min(np.diff(ticks)))
    for d in range(0, 12):
        if abs(round(step, d) - step) <= 1e-9 * max(1.0, abs(step)):
            return d
    return 12


def tick_label(value: float, decimals: int) -> str:
    """A tick's text with a typographic minus (``−1.5``), never ``−0``."""
    text = f"{value:.{decimals}f}"
    if float(text) == 0.0:
        text = text.lstrip("-")
    return text.replace("-", "\u2212")


def _log_label(value: float) -> str:
    k = math.log10(value)
    if abs(k - round(k)) < 1e-9 and not -4 <= round(k) <= 5:
        return f"1e{int(round(k))}".replace("-", "\u2212")
    return f"{value:.10g}"


def log_ticks(lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Major (decades; with 2 and 5 when the range is under two decades) and minor ticks of a log axis."""
    if not (lo > 0 and hi > lo):
        return np.array([]), np.array([])
    a, b = math.floor(math.log10(lo) + 1e-9), math.ceil(math.log10(hi) - 1e-9)
    decades = 10.0 ** np.arange(a, b + 1)
    mults = (1.0, 2.0, 5.0) if b - a <= 2 else (1.0,)
    major = np.array([d * m for d in decades for m in mults])
    minor = np.array([d * m for d in decades for m in range(2, 10) if m not in mults]) if b - a <= 6 else np.array([])
    keep = lambda v: v[(v >= lo * (1 - 1e-9)) & (v <= hi * (1 + 1e-9))]  # noqa: E731
    return keep(major), keep(minor)


#: Colour maps as evenly spaced anchors (matplotlib's viridis and RdBu_r at 0, 1/32, …, 1; linear between
#: them, within 5/255 of matplotlib's 256-colour tables).
_COLORMAPS = {
    "viridis": (
        "440154 470d60 48186a 482374 472d7b 453781 424086 3e4989 3b528b 375b8d 33638d 2f6b8e 2c728e "
        "297a8e 26828e 23898e 21918c 1f988b 1fa088 22a785 28ae80 32b67a 3fbc73 4ec36b 5ec962 70cf57 "
        "84d44b 98d83e addc30 c2df23 d8e219 ece51b fde725"
    ),
    "RdBu_r": (
        "053061 0e4179 175290 1f63a8 2a71b2 3480b9 3f8ec0 529dc8 6bacd1 84bcd9 9bc9e0 aed3e6 c2ddec "
        "d4e6f1 e0ecf3 ecf2f5 f7f6f6 f9eee7 fbe5d8 fddcc9 fbccb4 f8bb9e f5aa89 ee9677 e48066 db6b55 "
        "d05548 c53e3d ba2832 ab162a 930e26 7c0722 67001f"
    ),
}


def colormap(name: str, values: ArrayLike) -> list[str]:
    """Hex colours of ``values`` in [0, 1] (clipped) on the map ``name`` (``viridis``, ``RdBu_r``).

    >>> colormap("viridis", [0.0, 1.0])
    ['#440154', '#fde725']
    """
    anchors = np.array([[int(h[i : i + 2], 16) for i in (0, 2, 4)] for h in _COLORMAPS[name].split()], dtype=float)
    v = np.clip(np.asarray(values, dtype=float), 0.0, 1.0) * (len(anchors) - 1)
    i = np.minimum(np.floor(v).astype(int), len(anchors) - 2)
    f = (v - i)[:, None]
    rgb = np.rint(anchors[i] * (1 - f) + anchors[i + 1] * f).astype(int)
    return [f"#{r:02x}{g:02x}{b:02x}" for r, g, b in rgb]


def equal_box(box: tuple[float, float, float, float], dx: float, dy: float) -> tuple[float, float, float, float]:
    """The largest box inside ``box`` (px) with sides as ``dx`` to ``dy``, centred (equal units across and up).

    >>> equal_box((0.0, 0.0, 200.0, 100.0), 1.0, 1.0)
    (50.0, 0.0, 100.0, 100.0)
    """
    left, top, w, h = box
    if not (dx > 0 and dy > 0):
        return box
    scale = min(w / dx, h / dy)
    bw, bh = dx * scale, dy * scale
    return (left + (w - bw) / 2, top + (h - bh) / 2, bw, bh)


@dataclass
class Axes:
    """A box of the figure (``left``, ``top``, ``width``, ``height`` in figure px) with its data and axes.

    Limits default to the data's range with a 5 % margin; ticks to :func:`nice_ticks` (linear) or
    :func:`log_ticks` (log) unless given. ``tick_scale`` multiplies the tick labels of an axis (the
    page's display unit: mG ticks on gauss data), its ticks chosen round in the scaled values.
    ``twin`` (``(factor, label)``) adds a right axis showing the left one times ``factor``.
    """

    left: float
    top: float
    width: float
    height: float
    items: list = field(default_factory=list)
    xlim: tuple[float, float] | None = None
    ylim: tuple[float, float] | None = None
    xscale: str = "linear"
    yscale: str = "linear"
    xticks: Sequence[float] | None = None
    yticks: Sequence[float] | None = None
    xticklabels: Sequence[str] | None = None
    yticklabels: Sequence[str] | None = None
    ytick_colors: Sequence[str] | None = None
    xtick_rotation: float = 0.0
    xtick_size: float | None = None
    show_xticklabels: bool = True
    show_yticklabels: bool = True
    xlabel: str = ""
    #: The y label; a newline breaks it in two lines (a label longer than the axes is tall).
    ylabel: str = ""
    title: str = ""
    title_color: str = "black"
    title_size: float = TEXT["title"]
    title_pad: float = 6.0
    grid_x: bool = True
    grid_y: bool = True
    grid_minor: bool = False
    facecolor: str | None = None
    tick_scale: dict = field(default_factory=lambda: {"x": 1.0, "y": 1.0})
    twin: tuple[float, str] | None = None
    ticks_right: bool = False
    legend: Legend | None = None

    # --- primitives -------------------------------------------------------------------------------
    def plot(self, x: ArrayLike, y: ArrayLike, color: str, *, dash: object = None, **kw) -> Line:
        """A line (``dash``: a matplotlib line style or on/off multiples of the width)."""
        line = Line(np.asarray(x, dtype=float), np.asarray(y, dtype=float), color, dash=line_dash(dash), **kw)
        self.items.append(line)
        return line

    def scatter(self, x: ArrayLike, y: ArrayLike, color: str, **kw) -> Points:
        """Markers at each point."""
        pts = Points(np.asarray(x, dtype=float), np.asarray(y, dtype=float), color, **kw)
        self.items.append(pts)
        return pts

    def errorbar(self, x: ArrayLike, y: ArrayLike, err: ArrayLike, color: str, **kw) -> ErrorBars:
        """Markers with ± bars (a value and its standard deviation)."""
        e = ErrorBars(*(np.asarray(v, dtype=float) for v in (x, y, err)), color, **kw)
        self.items.append(e)
        return e

    def band(self, x: ArrayLike, lo: ArrayLike, hi: ArrayLike, color: str, alpha: float = 0.35) -> Band:
        """The area between two curves."""
        b = Band(np.asarray(x, float), np.asarray(lo, float), np.asarray(hi, float), color, alpha)
        self.items.append(b)
        return b

    def rects(self, x0, x1, y0, y1, colors: list[str], **kw) -> Rects:
        """Filled rectangles."""
        r = Rects(*(np.asarray(v, dtype=float).ravel() for v in (x0, x1, y0, y1)), list(colors), **kw)
        self.items.append(r)
        return r

    def hline(self, y: float, color: str, *, width: float = 1.1, dash: object = None, label: str = "") -> Rule:
        """A horizontal line across the axes."""
        r = Rule(float(y), "y", color, width, line_dash(dash), label)
        self.items.append(r)
        return r

    def vline(self, x: float, color: str, *, width: float = 1.1, dash: object = None, label: str = "") -> Rule:
        """A vertical line across the axes."""
        r = Rule(float(x), "x", color, width, line_dash(dash), label)
        self.items.append(r)
        return r

    def vspan(self, lo: float, hi: float, color: str, alpha: float = 0.15) -> Span:
        """A shaded vertical strip."""
        s = Span(float(lo), float(hi), "x", color, alpha)
        self.items.append(s)
        return s

    def text(self, x: float, y: float, text: str, **kw) -> Note:
        """A text annotation."""
        n = Note(float(x), float(y), text, **kw)
        self.items.append(n)
        return n

    # --- limits, ticks and the mapping to pixels ---------------------------------------------------
    def _data_range(self, axis: str) -> tuple[float, float]:
        vals = []
        for it in self.items:
            if isinstance(it, (Line, Points)):
                vals.append(it.x if axis == "x" else it.y)
            elif isinstance(it, ErrorBars):
                vals.extend([it.x] if axis == "x" else [it.y - it.err, it.y + it.err])
            elif isinstance(it, Band):
                vals.extend([it.x] if axis == "x" else [it.lo, it.hi])
            elif isinstance(it, Rects):
                vals.extend([it.x0, it.x1] if axis == "x" else [it.y0, it.y1])
            elif isinstance(it, Rule) and it.axis == axis:
                vals.append(np.array([it.value]))
            elif isinstance(it, Span) and it.axis == axis:
                vals.append(np.array([it.lo, it.hi]))
        v = np.concatenate([np.ravel(a) for a in vals]) if vals else np.array([])
        v = v[np.isfinite(v)]
        if (self.xscale if axis == "x" else self.yscale) == "log":
            v = v[v > 0]
        if v.size == 0:
            return (1.0, 10.0) if (self.xscale if axis == "x" else self.yscale) == "log" else (0.0, 1.0)
        return float(v.min()), float(v.max())

    def limits(self, axis: str) -> tuple[float, float]:
        """The axis's limits (given, or the data's with a 5 % margin, in log space on a log axis)."""
        given = self.xlim if axis == "x" else self.ylim
        if given is not None:
            return float(given[0]), float(given[1])
        lo, hi = self._data_range(axis)
        if (self.xscale if axis == "x" else self.yscale) == "log":
            a, b = math.log10(lo), math.log10(hi)
            if b == a:
                a, b = a - 0.5, b + 0.5
            m = 0.05 * (b - a)
            return 10.0 ** (a - m), 10.0 ** (b + m)
        if hi == lo:
            pad = abs(lo) * 0.05 or 0.5
            return lo - pad, hi + pad
        m = 0.05 * (hi - lo)
        return lo - m, hi + m

    def to_px(self, axis: str, values: ArrayLike) -> np.ndarray:
        """Data values to figure pixels along ``axis`` (y grows downward)."""
        lo, hi = self.limits(axis)
        v = np.asarray(values, dtype=float)
        if (self.xscale if axis == "x" else self.yscale) == "log":
            with np.errstate(divide="ignore", invalid="ignore"):
                v = np.log10(np.where(v > 0, v, np.nan))
            lo, hi = math.log10(lo), math.log10(hi)
        f = (v - lo) / (hi - lo)
        return self.left + f * self.width if axis == "x" else self.top + (1.0 - f) * self.height

    def ticks(self, axis: str) -> tuple[np.ndarray, list[str], np.ndarray]:
        """``(positions, labels, minor positions)`` of an axis, positions in data units."""
        given = self.xticks if axis == "x" else self.yticks
        names = self.xticklabels if axis == "x" else self.yticklabels
        lo, hi = self.limits(axis)
        k = self.tick_scale.get(axis, 1.0)
        if (self.xscale if axis == "x" else self.yscale) == "log":
            major, minor = log_ticks(lo, hi) if given is None else (np.asarray(given, float), np.array([]))
            labels = list(names) if names is not None else [_log_label(v * k) for v in major]
            return major, labels, minor
        if given is None:
            length = self.width if axis == "x" else self.height
            # about one tick per 95 px across and 40 px up (matplotlib's auto locator at these text sizes)
            target = max(2, min(9, int(length // 95))) if axis == "x" else max(4, min(9, int(length // 40)))
            a, b = sorted((lo * k, hi * k))
            shown = nice_ticks(a, b, target)
            pos = shown / k
        else:
            pos = np.asarray(given, dtype=float)
            shown = pos * k
        if names is not None:
            labels = list(names)
        else:
            d = _step_decimals(shown)
            labels = [tick_label(v, d) for v in shown]
        return pos, labels, np.array([])

    def twin_ticks(self) -> tuple[np.ndarray, list[str]]:
        """The right axis's ticks (positions in the left axis's units) and labels."""
        factor = self.twin[0]
        lo, hi = self.limits("y")
        if self.yscale == "log":
            major, _ = log_ticks(lo * factor, hi * factor)
            return major / factor, [_log_label(v) for v in major]
        shown = nice_ticks(lo * factor, hi * factor, max(2, min(9, int(self.height // 55))))
        d = _step_decimals(shown)
        return shown / factor, [tick_label(v, d) for v in shown]

    def fit_ylabel(self) -> None:
        """Break the y label in two lines at its last ``", "`` when it is longer than the axes are tall."""
        if text_width(self.ylabel, TEXT["label"]) > self.height and ", " in self.ylabel:
            head, _, tail = self.ylabel.rpartition(", ")
            self.ylabel = f"{head},\n{tail}"

    def texts(self) -> list[tuple[str, float]]:
        """Every text this axes draws with its size (labels, title, ticks, legend, notes)."""
        out = [(t, s) for t, s in ((self.xlabel, TEXT["label"]), (self.ylabel, TEXT["label"]),
                                   (self.title, self.title_size)) if t]  # fmt: skip
        if self.show_xticklabels:
            out += [(t, self.xtick_size or TEXT["tick"]) for t in self.ticks("x")[1]]
        if self.show_yticklabels:
            out += [(t, TEXT["tick"]) for t in self.ticks("y")[1]]
        if self.twin is not None:
            out += [(self.twin[1], TEXT["label"])] + [(t, TEXT["tick"]) for t in self.twin_ticks()[1]]
        if self.legend is not None:
            out += [(e.label, self.legend.size) for e in self.legend.entries]
        out += [(n.text, n.size) for n in self.items if isinstance(n, Note)]
        return out

    def legend_above(self, entries: list[Entry], ncols: int = 3, *, gap: float = 1.0, size: float = TEXT["legend"]):
        """A legend just above the axes, outside the data."""
        rows = -(-len(entries) // ncols)
        lg = Legend(entries, self.left, 0.0, ncols, size)
        lg.top = self.top - gap - rows * lg.row_height
        self.legend = lg

    def legend_right(self, entries: list[Entry], *, gap: float = 10.0, size: float = TEXT["legend"]):
        """A legend beside the axes (right of it, from its top), outside the data."""
        self.legend = Legend(entries, self.left + self.width + gap, self.top, 1, size)


@dataclass
class Figure:
    """A figure ``width`` × ``height`` px: its axes, figure-level texts and legends, in drawing order."""

    width: float
    height: float
    axes: list[Axes] = field(default_factory=list)
    notes: list[Note] = field(default_factory=list)
    legends: list[Legend] = field(default_factory=list)

    def add_axes(self, left: float, top: float, width: float, height: float, **kw) -> Axes:
        """A new axes at a box of the figure (px from its top-left corner)."""
        ax = Axes(left, top, width, height, **kw)
        self.axes.append(ax)
        return ax

    def grid(
        self,
        nrows: int,
        ncols: int,
        *,
        left: float = 100.0,
        right: float = 25.0,
        top: float = 35.0,
        bottom: float = 65.0,
        hspace: float = 0.3,
        wspace: float = 0.3,
        width_ratios: Sequence[float] | None = None,
    ) -> list[list[tuple[float, float, float, float]]]:
        """Boxes of a grid of axes (rows of ``(left, top, width, height)``) within fixed margins (px).

        ``hspace`` and ``wspace`` are the gaps between rows and columns as a fraction of the mean
        axes height and width (matplotlib's ``subplots_adjust``).
        """
        w_all, h_all = self.width - left - right, self.height - top - bottom
        ratios = np.asarray(width_ratios if width_ratios is not None else [1.0] * ncols, dtype=float)
        mean_w = w_all / (ncols + wspace * (ncols - 1))
        cell_h = h_all / (nrows + hspace * (nrows - 1))
        widths = ratios / ratios.mean() * mean_w
        lefts = left + np.concatenate([[0.0], np.cumsum(widths[:-1] + wspace * mean_w)])
        return [
            [(float(lefts[c]), top + r * cell_h * (1 + hspace), float(widths[c]), cell_h) for c in range(ncols)]
            for r in range(nrows)
        ]

    def colorbar(
        self,
        box: tuple[float, float, float, float],
        lo: float,
        hi: float,
        cmap: str,
        label: str,
        *,
        log: bool = False,
        steps: int = 64,
    ) -> Axes:
        """A colour bar at ``box`` (px): :func:`colormap` ``cmap`` from ``lo`` to ``hi`` (log-spaced with ``log``).

        Its ticks and label are on its right; a label naming a field unit is scaled with the others
        (:func:`seamag.report._figures.in_display_unit`).
        """
        bar = self.add_axes(*box, ticks_right=True, grid_x=False, grid_y=False)
        f = np.linspace(0.0, 1.0, steps + 1)
        if log:
            edges = lo * (hi / lo) ** f
            bar.yscale = "log"
        else:
            edges = lo + (hi - lo) * f
        bar.rects(np.zeros(steps), np.ones(steps), edges[:-1], edges[1:], colormap(cmap, (f[:-1] + f[1:]) / 2))
        bar.xlim, bar.ylim = (0.0, 1.0), (lo, hi)
        bar.xticks = []
        if log:
            bar.yticks = log_ticks(lo, hi)[0]
        bar.ylabel = label
        return bar

    def room_for_legends(self, axes: Sequence[Axes], *, margin: float = 12.0, least: float = 0.5) -> None:
        """Narrow ``axes`` (legends beside them) until their legends end ``margin`` px inside the figure.

        A legend of long labels (seven methods, "(clipped)") would otherwise run off the figure's
        right edge; the axes keep at least ``least`` of their width. Each legend is placed again beside
        its axes.
        """
        gap = [lg.left - (ax.left + ax.width) for ax in axes if (lg := ax.legend) is not None]
        if not gap:
            return
        widest = max(ax.legend.width for ax in axes if ax.legend is not None)
        for ax in axes:
            room = self.width - margin - widest - gap[0] - ax.left
            width = max(min(ax.width, room), least * ax.width)
            if ax.legend is not None:
                ax.legend.left += width - ax.width
            ax.width = width

    def text(self, x: float, y: float, text: str, *, size: float = TEXT["note"], anchor: str = "middle") -> Note:
        """A text at figure px ``(x, y)`` (baseline)."""
        n = Note(x, y, text, size=size, anchor=anchor, coords="figure")
        self.notes.append(n)
        return n

    def texts(self) -> list[tuple[str, float]]:
        """Every text drawn with its size, px."""
        out = [t for ax in self.axes for t in ax.texts()]
        out += [(n.text, n.size) for n in self.notes]
        out += [(e.label, lg.size) for lg in self.legends for e in lg.entries]
        return [(t, s) for t, s in out if t.strip()]

    @property
    def min_text_px(self) -> float:
        """The smallest text drawn, px (the phone rule: :func:`seamag.report._markup.img`)."""
        sizes = [s for _, s in self.texts()]
        return float(min(sizes)) if sizes else TEXT["label"]

    def rewrite_texts(self, rewrite: Callable[[str], str]) -> None:
        """Apply ``rewrite`` to every text of the figure (titles, labels, legends, notes)."""
        for ax in self.axes:
            ax.xlabel, ax.ylabel, ax.title = rewrite(ax.xlabel), rewrite(ax.ylabel), rewrite(ax.title)
            if ax.twin is not None:
                ax.twin = (ax.twin[0], rewrite(ax.twin[1]))
            for lg in [ax.legend] if ax.legend is not None else []:
                for e in lg.entries:
                    e.label = rewrite(e.label)
            for n in ax.items:
                if isinstance(n, Note):
                    n.text = rewrite(n.text)
                elif isinstance(n, Line):
                    n.label = rewrite(n.label)
        for n in self.notes:
            n.text = rewrite(n.text)
        for lg in self.legends:
            for e in lg.entries:
                e.label = rewrite(e.label)
