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
(:func:`text_width`) only to space a legend's columns. The marks and styles are in
:mod:`seamag.report._plot_marks`, the ticks and colour maps in :mod:`seamag.report._plot_scales`;
the names are re-exported here, the kit's one entry.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ._plot_marks import (
    DASHED,
    DOTTED,
    FONT_FAMILY,
    TEXT,
    Band,
    Entry,
    ErrorBars,
    Legend,
    Line,
    Note,
    Points,
    Rects,
    Rule,
    Span,
    line_dash,
    text_width,
)  # fmt: skip
from ._plot_scales import colormap, equal_box, log_label, log_ticks, nice_ticks, tick_decimals, tick_label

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
            labels = list(names) if names is not None else [log_label(v * k) for v in major]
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
            d = tick_decimals(shown)
            labels = [tick_label(v, d) for v in shown]
        return pos, labels, np.array([])

    def twin_ticks(self) -> tuple[np.ndarray, list[str]]:
        """The right axis's ticks (positions in the left axis's units) and labels."""
        factor = self.twin[0]
        lo, hi = self.limits("y")
        if self.yscale == "log":
            major, _ = log_ticks(lo * factor, hi * factor)
            return major / factor, [log_label(v) for v in major]
        shown = nice_ticks(lo * factor, hi * factor, max(2, min(9, int(self.height // 55))))
        d = tick_decimals(shown)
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
