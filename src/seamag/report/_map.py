"""The gridded anomaly map (the survey page's figure, and ``map_figure`` for a notebook or a report).

:func:`fig_anomaly_map` records the anomaly grid of :func:`seamag.survey.grid_anomaly` (and its 1σ
beside it, when the grid has one) with the track over both, as a scene
(:mod:`seamag.report._plot`): each cell a rectangle on a diverging scale centred on zero, one unit
as long east as north. The survey page embeds it as SVG; :func:`map_figure` also draws it as PNG
through matplotlib (imported then only), for the users who paste it into a cruise report.
"""

from __future__ import annotations

import numpy as np

from ._figure_context import FIG_WIDTH, PT, RenderedFigure, line_entry, png_bytes
from ._figures import rendered
from ._plot import Figure, Legend, colormap, equal_box
from ._png import scene_to_matplotlib

__all__ = ["fig_anomaly_map", "map_figure"]

#: Most track points drawn (every k-th sample beyond that).
TRACK_POINTS = 20_000
#: The track over the map.
TRACK_COLOR = "#262626"


def _edges(centres: np.ndarray) -> np.ndarray:
    """Cell edges around cell centres (half-way between them, half a cell beyond the ends)."""
    c = np.asarray(centres, dtype=float)
    if c.size == 1:
        return np.array([c[0] - 0.5, c[0] + 0.5])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])


def fig_anomaly_map(grid, *, title: str | None = None) -> Figure:
    """The anomaly grid (and its σ) with the track, as a recorded figure.

    Parameters
    ----------
    grid : AnomalyGrid
        From :func:`seamag.survey._grid.grid_anomaly`.
    title : str, optional
        Above the anomaly panel (default: the method and the spacing).
    """
    ds = grid.dataset
    has_sigma = "sigma" in ds
    height = 460.0 if has_sigma else 600.0
    fig = Figure(FIG_WIDTH, height)
    (cells,) = fig.grid(1, 2 if has_sigma else 1, left=85.0, right=70.0, top=50.0, bottom=60.0, wspace=0.35)
    east = np.asarray(ds["easting"], dtype=float) / 1000.0
    north = np.asarray(ds["northing"], dtype=float) / 1000.0
    xe, ye = _edges(east), _edges(north)
    x0, x1 = np.meshgrid(xe[:-1], ye[:-1])[0].ravel(), np.meshgrid(xe[1:], ye[:-1])[0].ravel()
    y0, y1 = np.meshgrid(xe[:-1], ye[:-1])[1].ravel(), np.meshgrid(xe[:-1], ye[1:])[1].ravel()
    step = max(1, grid.track.easting.size // TRACK_POINTS)
    te = grid.track.easting[::step] / 1000.0
    tn = grid.track.northing[::step] / 1000.0
    values = np.asarray(ds["anomaly"], dtype=float)
    finite = values[np.isfinite(values)]
    span = float(np.max(np.abs(finite))) if finite.size else 1.0
    span = span or 1.0
    head = title or f"anomaly, {ds.attrs.get('method', '')} grid at {ds.attrs.get('spacing_m', 0):g} m"
    panels = [(values, -span, span, "RdBu_r", "anomaly (nT)", head)]
    if has_sigma:
        sigma = np.asarray(ds["sigma"], dtype=float)
        ok = sigma[np.isfinite(sigma)]
        lo, hi = (float(ok.min()), float(ok.max())) if ok.size else (0.0, 1.0)
        panels.append((sigma, lo, hi if hi > lo else lo + 1.0, "viridis", "1σ (nT)", "its 1σ"))
    for k, ((left, top, w, h), (v, lo, hi, cmap, label, head)) in enumerate(zip(cells, panels)):
        box = equal_box((left, top, w * 0.82, h), float(xe[-1] - xe[0]), float(ye[-1] - ye[0]))
        ax = fig.add_axes(*box, grid_x=False, grid_y=False)
        keep = np.isfinite(v).ravel()
        colours = colormap(cmap, (v.ravel()[keep] - lo) / (hi - lo))
        ax.rects(x0[keep], x1[keep], y0[keep], y1[keep], colours)
        ax.plot(te, tn, TRACK_COLOR, width=0.6 * PT, alpha=0.7, label="track")
        ax.xlim, ax.ylim = (float(xe[0]), float(xe[-1])), (float(ye[0]), float(ye[-1]))
        ax.xlabel = "easting (km)"
        ax.ylabel = "northing (km)" if k == 0 else ""
        ax.title = head
        fig.colorbar((box[0] + box[2] + 0.03 * w, box[1], 0.04 * w, box[3]), lo, hi, cmap, label)
    legend = Legend([line_entry("track", TRACK_COLOR, width=0.6 * PT, alpha=0.7)], 0.0, 8.0)
    legend.left = FIG_WIDTH - 20.0 - legend.width
    fig.legends.append(legend)
    return fig


def map_figure(grid, *, title: str | None = None, key: str = "anomaly-map") -> RenderedFigure:
    """The anomaly map as the page's figure (SVG) and as PNG (drawn through matplotlib: :func:`fig_anomaly_map`)."""
    scene = fig_anomaly_map(grid, title=title)
    fig = rendered(key, scene, {"method": grid.dataset.attrs.get("method"),
                                "spacing_m": grid.dataset.attrs.get("spacing_m")})  # fmt: skip
    return RenderedFigure(fig.key, png_bytes(scene_to_matplotlib(scene)), fig.width_px, fig.height_px, fig.notes,
                          svg=fig.svg, scene=scene)  # fmt: skip
