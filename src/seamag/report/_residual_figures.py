"""The report's residual and direction figures (heading, histogram, sphere, coverage).

Residual against heading, heading deviation (swing), residual histogram, readings on the
field sphere, and the coverage map.

Each takes a :class:`~seamag.report._figure_context.FigureContext` and returns a recorded
figure (:class:`seamag.report._plot.Figure`, or None when there is nothing to draw); see
:mod:`seamag.report._figures`.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .._coverage import BANDS, N_CELLS, SECTORS, cell_of
from ._analysis import (
    COVERAGE_AZ_EDGES_DEG,
    COVERAGE_SIN_EL_EDGES,
    coverage_counts,
    heading_deg,
    stride,
)
from ._figure_context import (
    FIG_WIDTH,
    HALF_WIDTH,
    PT,
    SCATTER_POINTS,
    SIZES,
    FigureContext,
    _robust_limit,
    _shared_methods,
    _time_axis,
    dot_entry,
    line_entry,
    patch_entry,
)
from ._palette import RAW_COLOR, REF_COLOR, method_style
from ._plot import Axes, Figure, Legend, colormap

#: Greys of the unranked methods (matplotlib's "0.6", "0.45" and "0.4").
GREY_60, GREY_45, GREY_40 = "#999999", "#737373", "#666666"
#: Diameter of a scatter plot's points, px (matplotlib's s=3 and s=2, pt²).
DOT, SMALL_DOT = math.sqrt(3.0) * PT, math.sqrt(2.0) * PT


def _binned_mean(h: np.ndarray, e: np.ndarray, width: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    ok = np.isfinite(h) & np.isfinite(e)
    k = np.clip((h[ok] // width).astype(int), 0, int(360 / width) - 1)
    cnt = np.bincount(k, minlength=int(360 / width))
    s = np.bincount(k, weights=e[ok], minlength=int(360 / width))
    centres = (np.arange(cnt.size) + 0.5) * width
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(cnt > 0, s / np.maximum(cnt, 1), np.nan)
    return centres, mean


def fig_residual_heading(ctx: FigureContext) -> tuple[Figure, str, list[str]]:
    """Residual ``|B| − F`` against heading: before (own scale) and after (one shared scale).

    After calibration the selected method is drawn with its samples, every method
    with its mean per 10° (its own colour, marker and dash).

    Returns
    -------
    fig : Figure
        The recorded figure.
    source : str
        Where the heading came from (see :func:`~seamag.report._analysis.heading_deg`).
    clipped : list of str
        Methods whose 10° means leave the shared scale.
    """
    view = ctx.view
    heading, source = heading_deg(view, ctx.selected)
    fig = Figure(FIG_WIDTH, 840.0)
    (box_b,), (box_a,) = fig.grid(2, 1, left=100.0, right=260.0, top=40.0, bottom=65.0, hspace=0.2)
    ax_b, ax_a = fig.add_axes(*box_b), fig.add_axes(*box_a)
    idx = stride(view.n, SCATTER_POINTS)
    u = ctx.nums.unit
    ax_b.scatter(heading[idx], view.error_raw[idx], RAW_COLOR, size=DOT, alpha=0.35)
    c, mean = _binned_mean(heading, view.error_raw)
    ax_b.plot(c, mean, "black", width=1.8 * PT)
    ax_b.title = "before calibration"
    ax_b.legend_right([dot_entry("samples", RAW_COLOR), line_entry("mean per 10° of heading", "black")])
    shared = _shared_methods(ctx)
    means = {mv.label: _binned_mean(heading, mv.error)[1] for mv in view.methods}
    if ctx.selected is not None:
        lim = _robust_limit([ctx.selected.error])
    else:
        lim = 1.15 * max((np.nanmax(np.abs(means[m.label])) for m in shared), default=1.0)
    entries, clipped = [], []
    if ctx.selected is not None:
        st = method_style(ctx.selected.label)
        ax_a.scatter(heading[idx], ctx.selected.error[idx], st.color, size=DOT, alpha=0.25)
        entries.append(dot_entry(f"{ctx.selected.label} samples", st.color))
    for mv in view.methods:
        st = method_style(mv.label)
        mean = means[mv.label]
        if np.nanmax(np.abs(mean), initial=0.0) > lim:
            clipped.append(mv.label)
        ax_a.plot(c, np.clip(mean, -lim, lim), st.color, dash=st.dash, marker=st.marker, markevery=3,
                  width=1.8 * PT, marker_size=5 * PT)  # fmt: skip
        label = f"{mv.label}, 10° mean" + (" (clipped)" if mv.label in clipped else "")
        entries.append(line_entry(label, st.color, dash=st.dash, marker=st.marker))
    ax_a.hline(0.0, REF_COLOR, width=0.8 * PT)
    ax_a.ylim = (-lim, lim)
    ax_a.title = "after calibration (one scale for every method)"
    ax_a.legend_right(entries)
    hlabel = "heading (deg, attitude data)" if view.attitude is not None else "magnetic heading (deg, from x, y)"
    for ax in (ax_b, ax_a):
        ax.xlim = (0.0, 360.0)
        ax.xticks = np.arange(0, 361, 45)
        ax.ylabel = f"|B| − F ({u})"
    ax_b.show_xticklabels = False
    ax_a.xlabel = hlabel
    fig.room_for_legends([ax_b, ax_a])
    return fig, source, clipped


def fig_heading_deviation(ctx: FigureContext) -> Figure | None:
    """Heading deviation (degrees) against magnetic heading, before and after, with the A–E fits."""
    sw = ctx.swing
    if sw is None:
        return None
    fig = Figure(FIG_WIDTH, 480.0)
    ax = fig.add_axes(90.0, 20.0, FIG_WIDTH - 90.0 - 300.0, 480.0 - 20.0 - 65.0)
    idx = stride(sw.heading.size, SCATTER_POINTS)
    grid = np.arange(0.0, 360.5, 1.0)
    ax.scatter(sw.heading[idx], sw.deviation_before[idx], RAW_COLOR, size=DOT, alpha=0.3)
    entries = [dot_entry("before (samples)", RAW_COLOR)]
    # The A–E curve only where the record has samples: elsewhere it is an extrapolation of five
    # sinusoids (BROAD trial 02: −69° at 225°, 90° from the nearest sample); unvisited headings shaded.
    visited = sw.fit_before.visited if sw.fit_before is not None else None
    if visited is not None and not visited.all():
        for lo, hi in _runs(~visited):
            ax.vspan(lo - 0.5, hi + 0.5, REF_COLOR, alpha=0.12)
        entries.append(patch_entry("no samples (not fitted)", REF_COLOR, alpha=0.12))
    if sw.fit_before is not None:
        ax.plot(grid, sw.fit_before.on_visited(grid), "black", width=1.8 * PT)
        entries.append(line_entry("before, A–E fit", "black"))
    if sw.has_after and ctx.selected is not None:
        st = method_style(ctx.selected.label)
        ax.scatter(sw.heading[idx], sw.deviation_after[idx], st.color, size=DOT, alpha=0.3)
        entries.append(dot_entry(f"after {ctx.selected.label} (samples)", st.color))
        if sw.fit_after is not None:
            ax.plot(grid, sw.fit_after.on_visited(grid), st.color, dash=st.dash, width=1.8 * PT)
            entries.append(line_entry(f"after {ctx.selected.label}, A–E fit", st.color, dash=st.dash))
    ax.hline(0.0, REF_COLOR, width=0.8 * PT)
    ax.xlim = (0.0, 360.0)
    ax.xticks = np.arange(0, 361, 45)
    ax.xlabel = "magnetic heading (deg)"
    ax.ylabel = "deviation, magnetic − compass (deg)"
    ax.legend_right(entries)
    fig.room_for_legends([ax])
    return fig


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs of True in a (360,) mask of whole degrees, as (first, last) degrees (not wrapped)."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > 1)
    starts = np.concatenate([idx[:1], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], idx[-1:]])
    return [(int(a), int(b)) for a, b in zip(starts, ends)]


#: The 95 % point of a standard Gaussian: a pure-noise residual's 5–95 % range is ±NOISE_90·σ.
NOISE_90 = 1.645
#: Buckets of the running band (each one's median and 5–95 % range), about one per 3 pixel columns.
BAND_BUCKETS = 300


def running_band(x: np.ndarray, y: np.ndarray, buckets: int = BAND_BUCKETS) -> tuple[np.ndarray, ...]:
    """Per consecutive bucket of samples: its centre, the median and the 5 % and 95 % points of ``y``.

    A band that says where the residual lies at each time, instead of every sample's noise drawn
    (the 36 000 samples of an hour cover the panel in one colour). NaN values are skipped; a
    bucket without a value is NaN.

    Examples
    --------
    >>> xc, med, lo, hi = running_band(np.arange(1000.0), np.tile([-1.0, 1.0], 500), buckets=10)
    >>> xc.size, float(med[0]), float(lo[0]), float(hi[0])
    (10, 0.0, -1.0, 1.0)
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    k = max(1, min(int(buckets), y.size))
    per = y.size // k
    if per < 1:
        return x, y, y, y
    cut = per * k
    xs = x[:cut].reshape(k, per)
    ys = y[:cut].reshape(k, per)
    if np.isfinite(ys).all():  # one vectorised sort (nanpercentile goes bucket by bucket: 0.1 s on an hour)
        lo, med, hi = np.percentile(ys, [5.0, 50.0, 95.0], axis=1)
        return np.mean(xs, axis=1), med, lo, hi
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN bucket is NaN, said above
        lo, med, hi = np.nanpercentile(ys, [5.0, 50.0, 95.0], axis=1)
    return np.nanmean(xs, axis=1), med, lo, hi


def fig_residual(ctx: FigureContext) -> Figure | None:
    """The selected calibration's ``|B| − F`` before and after over the record, and its distribution.

    Before on its own scale; after on its own symmetric scale, as a running band (median and
    5–95 % per bucket of samples) with the sensor's noise's own 5–95 % (±1.645σ, dashed) — what
    is left is the noise where the band stays inside those lines; beside it the distribution of every sample
    after, against a Gaussian of the noise measured apart from the fit.
    """
    mv = ctx.selected
    if mv is None:
        return None
    e = mv.error[np.isfinite(mv.error)]
    if e.size < 10:
        return None
    view, nums = ctx.view, ctx.nums
    u = ctx.nums.unit
    x, xlabel = _time_axis(view)
    st = method_style(mv.label)
    fig = Figure(FIG_WIDTH, 560.0)
    (box_b, _), (box_a, box_h) = fig.grid(2, 2, left=100.0, right=30.0, bottom=65.0, top=75.0, hspace=0.45,
                                         wspace=0.06, width_ratios=[3.0, 1.0])  # fmt: skip
    ax_b, ax_a, ax_h = fig.add_axes(*box_b), fig.add_axes(*box_a), fig.add_axes(*box_h)
    for ax, err, colour, title in (
        (ax_b, view.error_raw, RAW_COLOR, f"before calibration: RMSE {nums.error(view.rmse_raw)} {u}"),
        (ax_a, mv.error, st.color, f"after {mv.label}: RMSE {nums.error(mv.rmse)} {u}, max |error| "
                                   f"{nums.error(mv.max_abs)} {u}"),
    ):  # fmt: skip
        xc, med, lo, hi = running_band(x, err)
        ax.band(xc, lo, hi, colour, alpha=0.35)
        ax.plot(xc, med, colour, width=1.4 * PT)
        ax.hline(0.0, REF_COLOR, width=0.8 * PT)
        ax.title = title
        ax.ylabel = f"|B| − F ({u})"
        ax.xlim = (float(x[0]), float(x[-1])) if x[-1] > x[0] else None
    lim = float(np.percentile(np.abs(e), 99.5)) * 1.15 or 1.0
    if ctx.noise:
        lim = max(lim, 3.5 * ctx.noise)
        for sign in (-1, 1):  # the noise's own 5–95 % (±1.645σ): like with like with the band
            ax_a.hline(sign * NOISE_90 * ctx.noise, "black", dash="--", width=1.0 * PT)
    ax_a.ylim = (-lim, lim)
    ax_a.xlabel = xlabel
    ax_b.show_xticklabels = False
    density, edges = np.histogram(np.clip(e, -lim, lim), bins=50, range=(-lim, lim), density=True)
    ax_h.rects(np.zeros(density.size), density, edges[:-1], edges[1:], [st.color] * density.size, alpha=0.55)
    ax_h.ylim = (-lim, lim)
    top = float(density.max(initial=0.0))
    if ctx.noise:
        g = np.linspace(-lim, lim, 300)
        gauss = np.exp(-0.5 * (g / ctx.noise) ** 2) / (ctx.noise * math.sqrt(2 * math.pi))
        ax_h.plot(gauss, g, "black", width=1.4 * PT)
        top = max(top, float(gauss.max()))
    ax_h.xlim = (0.0, 1.05 * top or 1.0)
    ax_h.show_yticklabels = False
    ax_h.xlabel = f"density (1/{u})"
    entries = [
        patch_entry("5–95 % of the samples, per bucket", st.color, alpha=0.35),
        line_entry("median", st.color, width=1.4 * PT),
    ]
    if ctx.noise:
        entries.append(line_entry(f"the noise's 5–95 % (σ = {nums.error(ctx.noise)} {u})", "black", dash="--",
                                  width=1.0 * PT))  # fmt: skip
    legend = Legend(entries, ax_b.left, 0.0, ncols=3, size=SIZES["small"])
    legend.top = ax_b.top - 0.12 * ax_b.height - legend.row_height - 8.0  # above the title
    ax_b.legend = legend
    return fig


def fig_methods(ctx: FigureContext) -> Figure | None:
    """The methods as dots and intervals: RMSE on the record and the 5–95 % of |B| − F, on one log axis.

    Ranked (top down) by RMSE among the methods that give one correction to apply; failed,
    stitched and refused ones below a line, in grey, unranked (the same order as the table).
    None with one method.
    """
    view = ctx.view
    if len(view.methods) < 2:
        return None
    u = ctx.nums.unit
    good = [m for m in view.methods if ctx.levels.get(m.label) != "bad" and math.isfinite(m.rmse)]
    good.sort(key=lambda m: m.rmse)
    rest = [m for m in view.methods if m not in good]
    rows = good + rest
    height = 90.0 + 42.0 * len(rows)
    fig = Figure(FIG_WIDTH, height)
    ax = fig.add_axes(300.0, 25.0, FIG_WIDTH - 300.0 - 30.0, height - 25.0 - 65.0)
    for k, mv in enumerate(rows):
        y = len(rows) - 1 - k
        err = np.abs(mv.error[np.isfinite(mv.error)])
        lo, hi = np.percentile(err, [5.0, 95.0]) if err.size else (math.nan, math.nan)
        ranked = mv in good
        colour = method_style(mv.label).color if ranked else GREY_60
        ax.plot([max(lo, 1e-300), hi], [y, y], colour, width=3.0 * PT, alpha=0.6 if ranked else 0.5)
        ax.plot([mv.rmse], [y], colour, width=0.0, marker="o", marker_size=8 * PT,
                marker_edge="black" if mv is ctx.selected else colour)  # fmt: skip
    ax.yticks = list(range(len(rows)))
    ax.yticklabels = [f"{i + 1}. {m.label}" if m in good else f"{m.label} (unranked)" for i, m in enumerate(rows)][::-1]
    ax.ytick_colors = ["black" if m in good else GREY_45 for m in rows][::-1]
    if rest:
        ax.hline(len(rest) - 0.5, GREY_40, width=0.8 * PT, dash=":")
    ax.xscale = "log"
    ax.xlabel = f"|B| − F after calibration ({u}): dot RMSE, bar 5–95 % of |B| − F"
    ax.ylim = (-0.6, len(rows) - 0.4)
    ax.grid_x, ax.grid_minor, ax.grid_y = True, True, False
    return fig


def fig_sphere(ctx: FigureContext) -> Figure:
    """Raw and selected corrected readings projected on the xy, xz and yz planes, with the sphere's outline."""
    view = ctx.view
    sets = [("raw", view.b_raw, RAW_COLOR)]
    if ctx.selected is not None:
        sets.append((f"after {ctx.selected.label}", ctx.selected.corrected, method_style(ctx.selected.label).color))
    radius = float(np.mean(view.reference))
    finite = [np.abs(b[np.all(np.isfinite(b), axis=1)]).max(initial=0.0) for _, b, _ in sets]
    lim = 1.08 * max(radius, *finite)
    k = 1000.0 if lim >= 5000 else 1.0
    unit = f"10³ {ctx.nums.unit}" if k > 1 else ctx.nums.unit
    fig = Figure(FIG_WIDTH, 420.0)
    (row,) = fig.grid(1, 3, left=80.0, right=15.0, top=75.0, bottom=65.0, wspace=0.35)
    idx = stride(view.n, SCATTER_POINTS)
    names = "xyz"
    ring = np.linspace(0.0, 2 * math.pi, 181)
    for (left, top, w, h), (i, j) in zip(row, ((0, 1), (0, 2), (1, 2))):
        side = min(w, h)  # equal aspect: a square box in the middle of its cell
        ax = fig.add_axes(left + (w - side) / 2, top + (h - side) / 2, side, side)
        ax.plot(radius / k * np.cos(ring), radius / k * np.sin(ring), REF_COLOR, dash="--", width=1.1 * PT)
        for _, b, col in sets:
            ax.scatter(b[idx, i] / k, b[idx, j] / k, col, size=SMALL_DOT, alpha=0.4)
        ax.xlim = ax.ylim = (-lim / k, lim / k)
        ax.xlabel = f"{names[i]} ({unit})"
        ax.ylabel = f"{names[j]} ({unit})"
        ax.title = f"{names[i]}{names[j]} plane"
    entries = [dot_entry(name, col, size=4 * PT) for name, _, col in sets]
    entries.append(line_entry(f"sphere of radius F = {ctx.nums.value(radius)} {ctx.nums.unit}", REF_COLOR, dash="--"))
    legend = Legend(entries, 0.0, 8.0, ncols=3)
    legend.left = (FIG_WIDTH - legend.width) / 2
    fig.legends.append(legend)
    return fig


#: Steps of a colour bar's gradient.
COLORBAR_STEPS = 64


def _cell_map(fig: Figure, box, values: np.ndarray, colors: list[str], scale: tuple, label: str, title: str) -> Axes:
    """One map of the 72 cells: azimuth across, sin(elevation) up (Lambert's cylindrical equal-area map).

    Every cell has the same area on the map as on the sphere, as on a Mollweide map, but the
    cells are rectangles: 72 to draw instead of a projected, finely sub-divided mesh (the Mollweide
    axes were the report's slowest figure, 1.3 s of 4.6 s on 36 000 samples). ``values`` (6 × 12,
    NaN: no colour, the grey background shows) are drawn in ``colors`` (one per cell, row-major);
    ``scale`` is the colour bar's ``(kind, lo, hi, map name)``, kind ``"log"`` or ``"linear"``.
    """
    left, top, w, h = box
    ax = fig.add_axes(left, top, w * 0.93, h, facecolor="#e9e9e9")
    az, el = COVERAGE_AZ_EDGES_DEG, COVERAGE_SIN_EL_EDGES
    ok = np.isfinite(values).ravel()
    x0 = np.tile(az[:-1], el.size - 1)[ok]
    x1 = np.tile(az[1:], el.size - 1)[ok]
    y0 = np.repeat(el[:-1], az.size - 1)[ok]
    y1 = np.repeat(el[1:], az.size - 1)[ok]
    ax.rects(x0, x1, y0, y1, [c for c, keep in zip(colors, ok) if keep], edge="#595959", edge_width=0.6 * PT)
    ax.xlim, ax.ylim = (-180.0, 180.0), (-1.0, 1.0)
    ax.xticks = np.arange(-180, 181, 90)
    ax.xticklabels = [f"{v:.0f}°".replace("-", "\u2212") for v in np.arange(-180, 181, 90)]
    ax.yticks = el
    ax.yticklabels = [f"{v:.0f}°".replace("-", "\u2212") for v in np.degrees(np.arcsin(el))]
    ax.grid_x = ax.grid_y = False
    ax.ylabel = "elevation"
    ax.title = title
    kind, lo, hi, cmap = scale
    fig.colorbar((left + w * 0.95, top, w * 0.05, h), lo, hi, cmap, label, log=kind == "log", steps=COLORBAR_STEPS)
    return ax


def fig_coverage(ctx: FigureContext) -> tuple[Figure, dict]:
    """Field direction in the sensor frame on equal-area maps of 72 cells: samples, and mean |B| − F after.

    Returns
    -------
    fig : Figure
    notes : dict
        ``covered`` (cells with at least one sample), ``cells`` (72), ``percent``,
        ``source`` (which readings), ``worst_cell`` (largest |mean residual|, data units).
    """
    view = ctx.view
    best = ctx.selected
    b = best.corrected if best is not None else view.b_raw
    counts, _, _ = coverage_counts(b)
    covered = int(np.count_nonzero(counts))
    width = HALF_WIDTH + 60.0
    fig = Figure(width, 660.0)
    (box_n,), (box_m,) = fig.grid(2, 1, left=90.0, right=80.0, bottom=95.0, top=40.0, hspace=0.35)
    vmax = max(float(counts.max()), 2.0)
    shown = np.where(counts >= 1, counts.astype(float), np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        level = np.log(shown) / math.log(vmax)
    _cell_map(fig, box_n, shown, colormap("viridis", np.nan_to_num(level.ravel())), ("log", 1.0, vmax, "viridis"),
              "samples per cell", "samples per cell")  # fmt: skip
    notes = {"covered": covered, "cells": int(counts.size), "percent": 100.0 * covered / counts.size}
    notes["source"] = f"{best.label} corrected readings" if best is not None else "raw readings"
    if best is not None:
        mean = _cell_mean(b, best.error)
        finite = np.isfinite(mean)
        span = float(np.max(np.abs(mean[finite]))) if finite.any() else 1.0
        span = span or 1.0
        colours = colormap("RdBu_r", np.nan_to_num((mean.ravel() + span) / (2 * span), nan=0.5))
        _cell_map(fig, box_m, mean, colours, ("linear", -span, span, "RdBu_r"), f"mean |B| − F ({ctx.nums.unit})",
                  f"mean |B| − F after {best.label} per cell")  # fmt: skip
        notes["worst_cell"] = span
    fig.text(width / 2, 660.0 - 10.0, "azimuth atan2(y, x) in the sensor x–y plane; elevation asin(z/|B|), +z down",
             size=SIZES["tick"])  # fmt: skip
    return fig, notes


def _cell_mean(b: np.ndarray, err: np.ndarray) -> np.ndarray:
    """Mean of ``err`` per coverage cell of ``b``'s direction (6 × 12, NaN where empty), as :func:`coverage_counts`."""
    keep = np.all(np.isfinite(b), axis=1) & (np.linalg.norm(b, axis=1) > 0) & np.isfinite(err)
    cell = cell_of(b[keep])
    n = np.bincount(cell, minlength=N_CELLS)
    s = np.bincount(cell, weights=err[keep], minlength=N_CELLS)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, s / np.maximum(n, 1), np.nan).reshape(BANDS, SECTORS)
