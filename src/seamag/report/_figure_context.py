"""The report figures' context, sizes and the helpers the figure modules share.

:class:`FigureContext` (what a ``fig_*`` function draws from), :class:`RenderedFigure`
(one figure of the page: its SVG, the scene it came from, and a PNG on demand), the
sizes of the figures, and the small helpers (time axis, shared scales, legend entries) used by
:mod:`seamag.report._time_figures`, :mod:`seamag.report._residual_figures` and
:mod:`seamag.report._moving`, which record their figures as scenes (:mod:`seamag.report._plot`).

:func:`png_bytes` draws a matplotlib figure as PNG (``--png``, :func:`seamag.report._map.map_figure`).
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ._analysis import MethodView, RecordView
from ._format import Numbers
from ._plot import TEXT, Entry, line_dash
from ._plot import Figure as Scene
from ._png import scene_to_matplotlib

if TYPE_CHECKING:
    from matplotlib.figure import Figure
from ._swing import SwingTable

__all__ = ["RenderedFigure", "FigureContext", "png_bytes", "DPI", "FIG_WIDTH", "HALF_WIDTH", "PT"]

#: Resolution of the PNGs, dots per inch (a scene's pixel is a PNG's pixel).
DPI = 100
#: Width of a full-width figure, px (the page's content width on a laptop).
FIG_WIDTH = 1000.0
#: Width of a half-width figure, px.
HALF_WIDTH = 660.0
#: matplotlib's points to the figures' pixels (at :data:`DPI`).
PT = DPI / 72.0
#: Envelope buckets of a full-width time series (about one per pixel column of the axes).
TIME_BUCKETS = 900
#: Most points drawn per data set in a scatter plot.
SCATTER_POINTS = 4000


@dataclass(frozen=True)
class RenderedFigure:
    """One figure of the page.

    Attributes
    ----------
    key : str
        Identifier (HTML id, file name of ``--png`` without its extension).
    png : bytes
        The PNG image when it was drawn already (:func:`seamag.report._map.map_figure`); empty
        for the pages' figures (their :attr:`svg`; :meth:`png_image` draws the PNG on demand).
    width_px, height_px : int
        Image size, pixels.
    notes : dict
        Figure-specific facts for the caption (heading source, coverage ...) and ``min_font_px``,
        the smallest text drawn, px.
    svg : str or None
        The figure as an inline ``<svg>`` element (the page embeds it as it is).
    scene : seamag.report._plot.Figure or None
        The recorded figure the SVG was written from.
    """

    key: str
    png: bytes
    width_px: int
    height_px: int
    notes: dict = field(default_factory=dict)
    svg: str | None = None
    scene: Scene | None = None

    def png_image(self) -> bytes:
        """The figure as PNG: its own, or its scene drawn through matplotlib (``report --png``)."""
        if self.png or self.scene is None:
            return self.png
        return png_bytes(scene_to_matplotlib(self.scene))


@dataclass(frozen=True)
class FigureContext:
    """What the figures need besides the record.

    Attributes
    ----------
    view : RecordView
    selected : MethodView or None
        The selected calibration (Fig. 5, the histogram, the coverage map).
    levels : dict of str to str
        Method label → verdict level (``ok``, ``care``, ``bad``): ``bad`` ones do not set shared scales.
    nums : Numbers
    swing : SwingTable or None
    noise : float or None
        The stated noise of the total field, data units (the histogram's Gaussian).
    noise_source : str
    convergence_axis : {"iterations", "evaluations"}
    """

    view: RecordView
    selected: MethodView | None
    levels: dict
    nums: Numbers
    swing: SwingTable | None = None
    noise: float | None = None
    noise_source: str = ""
    convergence_axis: str = "iterations"
    #: State and temperature columns of the record (``docs/moving_field.md``), for the moving-field figure.
    terms: dict | None = None


def png_bytes(fig: Figure, dpi: int = DPI) -> bytes:
    """The figure as PNG (no timestamp metadata, so the same figure gives the same bytes)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return buf.getvalue()


def _time_axis(view: RecordView) -> tuple[np.ndarray, str]:
    if not view.has_time:
        return view.t, "sample number (no time column)"
    t = view.t - view.t[0]
    if t[-1] > 1200:
        return t / 60.0, "record time (min)"
    return t, "record time (s)"


def _robust_limit(errors: list[np.ndarray]) -> float:
    """Half-range that holds 99.8 % of every series' |error| (with a margin)."""
    lim = 0.0
    for e in errors:
        e = np.abs(e[np.isfinite(e)])
        if e.size:
            lim = max(lim, float(np.percentile(e, 99.8)))
    return 1.15 * lim if lim > 0 else 1.0


def _shared_methods(ctx: FigureContext) -> list[MethodView]:
    usable = [m for m in ctx.view.methods if ctx.levels.get(m.label) != "bad"]
    return usable or list(ctx.view.methods)


def line_entry(label: str, color: str, *, width: float = 1.8 * PT, dash=None, marker: str | None = None,
               alpha: float = 1.0) -> Entry:  # fmt: skip
    """A legend entry drawn as a line sample (``dash`` as :meth:`~seamag.report._plot.Axes.plot`'s)."""
    return Entry(label, color, "line", width, line_dash(dash), marker, 5 * PT, alpha)


def dot_entry(label: str, color: str, size: float = 3 * PT) -> Entry:
    """A legend entry drawn as one marker (a scatter plot's samples)."""
    return Entry(label, color, "marker", marker="o", marker_size=size)


def patch_entry(label: str, color: str, alpha: float = 1.0) -> Entry:
    """A legend entry drawn as a filled patch (a shaded strip)."""
    return Entry(label, color, "patch", alpha=alpha)


#: Text sizes of the figures, px (:data:`seamag.report._plot.TEXT`).
SIZES = TEXT
