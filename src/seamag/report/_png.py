"""A recorded figure (:mod:`seamag.report._plot`) handed to matplotlib: ``report --png``.

The page draws its figures as SVG (:mod:`seamag.report._svg`) without matplotlib; people paste
PNGs into cruise reports, so ``--png DIR`` draws the same scene through matplotlib here, and only
here (imported on first use). Every primitive maps to one matplotlib call in the same order
(a :class:`~seamag.report._plot.Line` to ``Axes.plot``, a band to ``fill_between``, a rule to
``axhline`` …), at the scene's boxes, limits and ticks, so a figure is defined once.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ._mpl import mpl
from ._plot import Axes, Band, Entry, ErrorBars, Figure, Legend, Line, Note, Points, Rects, Rule, Span

if TYPE_CHECKING:
    import matplotlib.figure

__all__ = ["scene_to_matplotlib", "PNG_DPI"]

#: Pixels per inch: a scene's pixel is one pixel of the PNG.
PNG_DPI = 100
#: Points per pixel at :data:`PNG_DPI`.
_PT = 72.0 / PNG_DPI
_ANCHOR = {"start": "left", "middle": "center", "end": "right"}


def _style(dash) -> object:
    return "-" if not dash else (0, tuple(dash))


def _handle(e: Entry):
    m = mpl()
    if e.kind == "patch":
        return m.Patch(color=e.color, alpha=e.alpha, label=e.label)
    return m.Line2D(
        [],
        [],
        color=e.color,
        lw=e.width * _PT if e.kind == "line" else 0.0,
        linestyle=_style(e.dash) if e.kind == "line" else "none",
        marker=e.marker or "",
        ms=e.marker_size * _PT,
        alpha=e.alpha,
        label=e.label,
    )


def _legend(target, lg: Legend, fig: Figure, fig_mpl) -> None:
    target.legend(
        handles=[_handle(e) for e in lg.entries],
        loc="upper left",
        bbox_to_anchor=(lg.left / fig.width, 1.0 - lg.top / fig.height),
        bbox_transform=fig_mpl.transFigure,
        ncols=lg.ncols,
        frameon=False,
        fontsize=lg.size * _PT,
        borderaxespad=0.0,
        borderpad=0.0,
        handlelength=2.0,
    )


def _items(a, ax: Axes) -> None:
    m = mpl()
    for it in ax.items:
        if isinstance(it, Line):
            a.plot(
                it.x,
                it.y,
                color=it.color,
                lw=it.width * _PT,
                linestyle=_style(it.dash),
                marker=it.marker or "",
                markevery=max(1, it.markevery),
                ms=it.marker_size * _PT,
                mec=it.marker_edge or it.color,
                alpha=it.alpha,
                label=it.label or None,
                solid_capstyle=it.cap,
            )
        elif isinstance(it, Points):
            a.scatter(it.x, it.y, s=(it.size * _PT) ** 2, color=it.color, alpha=it.alpha, lw=0)
        elif isinstance(it, Band):
            a.fill_between(it.x, it.lo, it.hi, color=it.color, alpha=it.alpha, lw=0)
        elif isinstance(it, ErrorBars):
            a.errorbar(it.x, it.y, yerr=it.err, fmt=it.marker, color=it.color, ms=it.marker_size * _PT,
                       elinewidth=it.width * _PT, capsize=it.cap * _PT)  # fmt: skip
        elif isinstance(it, Rects):
            verts = [[(x0, y0), (x1, y0), (x1, y1), (x0, y1)] for x0, x1, y0, y1 in zip(it.x0, it.x1, it.y0, it.y1)]
            coll = m.matplotlib.collections.PolyCollection(
                verts,
                facecolors=it.colors,
                edgecolors=it.edge or "none",
                linewidths=it.edge_width * _PT if it.edge else 0.0,
                alpha=it.alpha,
            )
            a.add_collection(coll)
        elif isinstance(it, Rule):
            draw = a.axhline if it.axis == "y" else a.axvline
            draw(it.value, color=it.color, lw=it.width * _PT, linestyle=_style(it.dash), label=it.label or None)
        elif isinstance(it, Span):
            draw = a.axvspan if it.axis == "x" else a.axhspan
            draw(it.lo, it.hi, color=it.color, alpha=it.alpha, lw=0)
        elif isinstance(it, Note):
            transform = a.transAxes if it.coords == "axes" else a.transData
            a.text(it.x, it.y, it.text, fontsize=it.size * _PT, color=it.color, ha=_ANCHOR[it.anchor],
                   transform=transform)  # fmt: skip


def _axes(fig_mpl, ax: Axes, fig: Figure):
    m = mpl()
    a = fig_mpl.add_axes(
        [ax.left / fig.width, 1.0 - (ax.top + ax.height) / fig.height, ax.width / fig.width, ax.height / fig.height]
    )
    if ax.facecolor:
        a.set_facecolor(ax.facecolor)
    a.set_xscale(ax.xscale)
    a.set_yscale(ax.yscale)
    _items(a, ax)
    a.set_xlim(*ax.limits("x"))
    a.set_ylim(*ax.limits("y"))
    tick_pt = 15.3 * _PT
    for axis, which in (("x", a.xaxis), ("y", a.yaxis)):
        pos, labels, minor = ax.ticks(axis)
        which.set_ticks(pos, labels)
        which.set_ticks(minor, minor=True)
        which.set_minor_formatter(m.matplotlib.ticker.NullFormatter())  # the scene labels its major ticks only
        which.set_tick_params(labelsize=tick_pt)
    for label, colour in zip(a.get_yticklabels(), list(ax.ytick_colors or [])):
        label.set_color(colour)
    if ax.xtick_rotation or ax.xtick_size:
        for label in a.get_xticklabels():
            label.set_rotation(ax.xtick_rotation)
            label.set_fontsize((ax.xtick_size or 15.3) * _PT)
            if ax.xtick_rotation:
                label.set_horizontalalignment("right")
    a.tick_params(labelbottom=ax.show_xticklabels, labelleft=ax.show_yticklabels and not ax.ticks_right)
    if ax.ticks_right:
        a.yaxis.tick_right()
        a.yaxis.set_label_position("right")
        a.tick_params(labelright=ax.show_yticklabels)
    a.grid(False)
    if ax.grid_x:
        a.grid(True, axis="x", which="both" if ax.grid_minor else "major", alpha=0.35)
    if ax.grid_y:
        a.grid(True, axis="y", alpha=0.35)
    a.set_axisbelow(True)
    if ax.xlabel:
        a.set_xlabel(ax.xlabel, fontsize=16.7 * _PT)
    if ax.ylabel:
        a.set_ylabel(ax.ylabel, fontsize=16.7 * _PT)
    if ax.title:
        a.set_title(ax.title, loc="left", color=ax.title_color, fontsize=ax.title_size * _PT, pad=ax.title_pad * _PT)
    if ax.twin is not None:
        factor, label = ax.twin
        pos, labels = ax.twin_ticks()
        right = a.secondary_yaxis("right", functions=(lambda v, f=factor: v * f, lambda v, f=factor: v / f))
        right.set_yticks(np.asarray(pos) * factor, labels)
        right.tick_params(labelsize=tick_pt)
        right.set_ylabel(label, fontsize=16.7 * _PT)
    if ax.legend is not None:
        _legend(a, ax.legend, fig, fig_mpl)
    return a


def scene_to_matplotlib(fig: Figure) -> matplotlib.figure.Figure:
    """The scene as a :class:`matplotlib.figure.Figure` (no pyplot), the same size at :data:`PNG_DPI`."""
    m = mpl()
    fig_mpl = m.Figure(figsize=(fig.width / PNG_DPI, fig.height / PNG_DPI), dpi=PNG_DPI)
    fig_mpl.patch.set_facecolor("white")
    for ax in fig.axes:
        _axes(fig_mpl, ax, fig)
    for n in fig.notes:
        fig_mpl.text(n.x / fig.width, 1.0 - n.y / fig.height, n.text, fontsize=n.size * _PT, color=n.color,
                     ha=_ANCHOR[n.anchor])  # fmt: skip
    for lg in fig.legends:
        _legend(fig_mpl, lg, fig, fig_mpl)
    return fig_mpl
