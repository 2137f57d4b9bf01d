"""The report's figures (matplotlib, Agg, no pyplot state), rendered to PNG bytes.

Each ``fig_*`` function takes a :class:`~seamag.report._analysis.RecordView` and
returns a :class:`matplotlib.figure.Figure` (or None when there is nothing to
draw). Long time series are drawn from their min/max envelope
(:func:`~seamag.report._analysis.envelope`), scatter plots from an evenly strided
subset; the statistics quoted on the figures use every sample.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field

import matplotlib
import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from ._analysis import (
    COVERAGE_AZ_EDGES_DEG,
    COVERAGE_SIN_EL_EDGES,
    RecordView,
    coverage_counts,
    envelope,
    heading_deg,
    stride,
)

__all__ = ["RenderedFigure", "render_figures", "png_bytes", "svg_bytes", "DPI", "FIG_WIDTH_IN"]

#: Resolution of the PNGs, dots per inch: a 13-inch figure is 1300 px, the page's content width.
DPI = 100
#: Width of a full-width figure, inches.
FIG_WIDTH_IN = 13.0
#: Envelope buckets of a full-width time series (about one per pixel column of the axes).
TIME_BUCKETS = 1200
#: Most points drawn per data set in a scatter plot.
SCATTER_POINTS = 4000

STYLE = {
    "font.size": 11,
    "axes.titlesize": 12,
    "axes.labelsize": 11,
    "legend.fontsize": 10,
    "xtick.labelsize": 10,
    "ytick.labelsize": 10,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "lines.linewidth": 1.0,
    "figure.facecolor": "white",
    "savefig.facecolor": "white",
}
RAW_COLOR = "0.45"
REF_COLOR = "black"


def method_color(i: int) -> str:
    """Colour of the ``i``-th method, the same in every figure."""
    return matplotlib.colormaps["tab10"](i % 10)


@dataclass(frozen=True)
class RenderedFigure:
    """One figure of the page.

    Attributes
    ----------
    key : str
        Identifier (HTML id, PNG file name without ``.png``).
    png : bytes
        The PNG image.
    width_px, height_px : int
        Image size, pixels.
    notes : dict
        Figure-specific facts for the caption (heading source, coverage ...).
    """

    key: str
    png: bytes
    width_px: int
    height_px: int
    notes: dict = field(default_factory=dict)


def png_bytes(fig: Figure, dpi: int = DPI) -> bytes:
    """The figure as PNG (no timestamp metadata, so the same figure gives the same bytes)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return buf.getvalue()


def svg_bytes(fig: Figure) -> bytes:
    """The figure as SVG (used only to compare sizes; the page embeds PNG)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="svg", metadata={"Date": None})
    return buf.getvalue()


def _time_axis(view: RecordView) -> tuple[np.ndarray, str]:
    if not view.has_time:
        return view.t, "sample number (no time column)"
    t = view.t - view.t[0]
    if t[-1] > 1200:
        return t / 60.0, "record time (min)"
    return t, "record time (s)"


def _reference_line(ax, view: RecordView, x: np.ndarray) -> None:
    u = view.units
    if view.reference_is_constant:
        ax.axhline(
            view.reference[0], color=REF_COLOR, ls="--", lw=1.2, label=f"reference F = {view.reference[0]:.1f} {u}"
        )
    else:
        xr, fr = envelope(x, view.reference, TIME_BUCKETS)
        ax.plot(
            xr,
            fr,
            color=REF_COLOR,
            ls="--",
            lw=1.2,
            label=f"reference F (per sample, mean {view.reference.mean():.1f} {u})",
        )


def _stats_box(ax, text: str) -> None:
    ax.text(
        0.005,
        0.96,
        text,
        transform=ax.transAxes,
        va="top",
        ha="left",
        fontsize=10,
        bbox={"boxstyle": "round,pad=0.3", "fc": "white", "ec": "0.7", "alpha": 0.9},
    )


def fig_total_field(view: RecordView) -> Figure:
    """Total field before and after calibration over time (the paper's Figs. 5–9).

    The first panel is the raw ``|B|``, then one panel per method with its own
    vertical scale, each with the reference field.
    """
    m = len(view.methods)
    fig = Figure(figsize=(FIG_WIDTH_IN, 0.9 + 2.35 * (m + 1)), layout="constrained")
    axes = np.atleast_1d(fig.subplots(m + 1, 1, sharex=True))
    x, xlabel = _time_axis(view)
    u = view.units
    xs, ys = envelope(x, view.total_raw, TIME_BUCKETS)
    axes[0].plot(xs, ys, color=RAW_COLOR, label="|B| before calibration")
    _reference_line(axes[0], view, x)
    axes[0].set_title("before calibration (raw readings)", loc="left")
    _stats_box(axes[0], f"RMSE {view.rmse_raw:.1f} {u}   max |error| {view.max_abs_raw:.1f} {u}")
    for i, mv in enumerate(view.methods):
        ax = axes[i + 1]
        xs, ys = envelope(x, mv.total, TIME_BUCKETS)
        ax.plot(xs, ys, color=method_color(i), label=f"|B| after {mv.label}")
        _reference_line(ax, view, x)
        extra = " — stitched per-segment output" if mv.stitched else ""
        ax.set_title(f"after {mv.label} ({mv.cal.mode} mode){extra}", loc="left")
        _stats_box(
            ax, f"RMSE {mv.rmse:.2f} {u}   max |error| {mv.max_abs:.1f} {u}   reduction {view.reduction_pct(mv):.1f} %"
        )
    for ax in axes:
        ax.set_ylabel(f"total field ({u})")
        ax.legend(loc="upper right", ncols=2)
        ax.ticklabel_format(axis="y", useOffset=False, style="plain")
    axes[-1].set_xlabel(xlabel)
    axes[-1].set_xlim(x[0], x[-1])
    return fig


#: x axes of the convergence figures (``render_figures(convergence_axis=...)``, ``--convergence-axis``).
CONVERGENCE_AXES = ("iterations", "evaluations")


def _history_curves(hist: dict, key: str, x_axis: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, int]:
    """``(x, median, (q25, q75) or None, runs)`` of one method's history ``key``.

    With ``hist["over_seeds"]`` (``--seeds N``) the median and interquartile range
    over the runs, per iteration; else the one run. ``x``: iteration numbers, or the
    (median) cumulative candidate evaluations when ``x_axis`` is ``"evaluations"``
    (None when the history records none).
    """
    runs = (hist.get("over_seeds") or {}).get(key) or []
    if len(runs) >= 2 and len({len(r) for r in runs}) == 1:
        y = np.asarray(runs, dtype=float)
        evals = (hist.get("over_seeds") or {}).get("evaluations") or []
        ev = np.asarray(evals, dtype=float) if evals and len({len(e) for e in evals}) == 1 else None
        med, band = np.median(y, axis=0), np.percentile(y, [25, 75], axis=0)
        n_runs = y.shape[0]
    else:
        med, band, n_runs = np.asarray(hist[key], dtype=float), None, 1
        ev = np.asarray([hist["evaluations"]], dtype=float) if hist.get("evaluations") else None
    if x_axis == "evaluations":
        x = np.median(ev, axis=0) if ev is not None and ev.shape[1] == med.size else None
    else:
        x = np.arange(med.size, dtype=float)
    return x, med, band, n_runs


def fig_history(view: RecordView, key: str, x_axis: str = "iterations") -> Figure | None:
    """RMSE to the reference (Fig. 10) or relative error (Fig. 11) per iteration or per evaluation.

    A method run over several seeds (``fit["history"]["over_seeds"]``, from
    ``calibrate --seeds N``) is drawn as its median curve with the interquartile
    range as a band; a single run as its curve.

    Parameters
    ----------
    key : {"rmse", "relative_error"}
        History entry; ``relative_error`` is drawn in percent.
    x_axis : {"iterations", "evaluations"}
        Iteration number, or cumulative candidate evaluations (a hybrid
        iteration scores 1.5× the candidates of a PSO or GA iteration, so
        "lower at the same iteration" need not mean "lower for the same work").
        On the evaluations axis a method that records no evaluation counts
        (lm) is drawn as a dotted line at its final value.

    Returns
    -------
    Figure or None
        None when no method recorded two or more iterations.
    """
    if x_axis not in CONVERGENCE_AXES:
        raise ValueError(f"x_axis: {x_axis!r} is not one of {', '.join(CONVERGENCE_AXES)}")
    shown = [(i, mv) for i, mv in enumerate(view.methods) if mv.has_history(key)]
    if not shown:
        return None
    fig = Figure(figsize=(FIG_WIDTH_IN / 2, 4.4), layout="constrained")
    ax = fig.subplots()
    lo, hi = math.inf, 0.0
    pct = 100.0 if key == "relative_error" else 1.0
    for i, mv in shown:
        x, y, band, runs = _history_curves(mv.history, key, x_axis)
        y = y * pct
        if x is None:  # no evaluation counts: its final value as a level to compare with
            ax.axhline(y[-1], color=method_color(i), ls=":", lw=1.6, label=f"{mv.label} (final, {y[-1]:.3g})")
            if y[-1] > 0:
                lo, hi = min(lo, y[-1]), max(hi, y[-1])
            continue
        what = f"median of {runs} seeds, band: IQR" if runs > 1 else f"{y.size - 1} iterations"
        ax.plot(
            x,
            y,
            color=method_color(i),
            lw=1.6,
            marker="o" if y.size <= 60 and runs == 1 else None,
            ms=3,
            label=f"{mv.label} ({what})",
        )
        values = y
        if band is not None:
            ax.fill_between(x, band[0] * pct, band[1] * pct, color=method_color(i), alpha=0.2, lw=0)
            values = np.concatenate([y, band.ravel() * pct])
        pos = values[np.isfinite(values) & (values > 0)]
        if pos.size:
            lo, hi = min(lo, pos.min()), max(hi, pos.max())
    if hi > 0 and hi / lo > 20:
        ax.set_yscale("log")
    on_evals = x_axis == "evaluations"
    ax.set_xlabel("candidate evaluations" if on_evals else "iteration (0 = starting point)")
    per = "evaluation" if on_evals else "iteration"
    if key == "relative_error":
        ax.set_ylabel("relative error, RMSE / mean F (%)")
        ax.set_title(f"relative error per {per} (paper Fig. 11)", loc="left")
    else:
        ax.set_ylabel(f"RMSE to the reference ({view.units})")
        ax.set_title(f"RMSE to the reference per {per} (paper Fig. 10)", loc="left")
    ax.legend(loc="upper right")
    return fig


def _binned_mean(h: np.ndarray, e: np.ndarray, width: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    ok = np.isfinite(h) & np.isfinite(e)
    k = np.clip((h[ok] // width).astype(int), 0, int(360 / width) - 1)
    cnt = np.bincount(k, minlength=int(360 / width))
    s = np.bincount(k, weights=e[ok], minlength=int(360 / width))
    centres = (np.arange(cnt.size) + 0.5) * width
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(cnt > 0, s / np.maximum(cnt, 1), np.nan)
    return centres, mean


def fig_residual_heading(view: RecordView) -> tuple[Figure, str]:
    """Residual ``|B| − F`` against heading, before and after (one colour per method).

    Returns
    -------
    fig : Figure
    source : str
        Where the heading came from (see :func:`~seamag.report._analysis.heading_deg`).
    """
    heading, source = heading_deg(view)
    fig = Figure(figsize=(FIG_WIDTH_IN, 4.6), layout="constrained")
    ax_b, ax_a = fig.subplots(1, 2)
    idx = stride(view.n, SCATTER_POINTS)
    u = view.units
    ax_b.scatter(heading[idx], view.error_raw[idx], s=3, color=RAW_COLOR, alpha=0.35, lw=0, rasterized=True)
    c, mean = _binned_mean(heading, view.error_raw)
    ax_b.plot(c, mean, color="black", lw=1.8, label="mean per 10° of heading")
    ax_b.set_title("before calibration", loc="left")
    ax_b.legend(loc="upper right")
    handles = []
    for i, mv in enumerate(view.methods):
        col = method_color(i)
        ax_a.scatter(heading[idx], mv.error[idx], s=3, color=col, alpha=0.25, lw=0, rasterized=True)
        c, mean = _binned_mean(heading, mv.error)
        ax_a.plot(c, mean, color=col, lw=1.8)
        handles.append(Line2D([], [], color=col, lw=1.8, label=f"{mv.label} (dots: samples, line: 10° mean)"))
    ax_a.axhline(0.0, color=REF_COLOR, lw=0.8)
    ax_a.set_title("after calibration", loc="left")
    ax_a.legend(handles=handles, loc="upper right")
    hlabel = "heading (deg, attitude data)" if view.attitude is not None else "magnetic heading (deg, from x, y)"
    for ax in (ax_b, ax_a):
        ax.set_xlim(0, 360)
        ax.set_xticks(np.arange(0, 361, 45))
        ax.set_xlabel(hlabel)
        ax.set_ylabel(f"|B| − F ({u})")
    return fig, source


def fig_sphere(view: RecordView) -> Figure:
    """Raw and corrected readings against the reference sphere: xy, xz and yz projections."""
    sets = [("raw readings", view.b_raw, RAW_COLOR)]
    sets += [(f"after {mv.label}", mv.corrected, method_color(i)) for i, mv in enumerate(view.methods)]
    radius = float(np.mean(view.reference))
    finite = [np.abs(b[np.all(np.isfinite(b), axis=1)]).max(initial=0.0) for _, b, _ in sets]
    lim = 1.08 * max(radius, *finite)
    # Thousands of the unit on the axes when the numbers are large (tick labels stay short).
    k = 1000.0 if lim >= 5000 else 1.0
    u = f"10³ {view.units}" if k > 1 else view.units
    sets = [(name, b / k, col) for name, b, col in sets]
    radius_k, lim = radius / k, lim / k
    fig = Figure(figsize=(10.8, 0.5 + 3.2 * len(sets)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(sets), 3))
    idx = stride(view.n, SCATTER_POINTS)
    pairs = ((0, 1), (0, 2), (1, 2))
    names = "xyz"
    for r, (name, b, col) in enumerate(sets):
        for c, (i, j) in enumerate(pairs):
            ax = axes[r, c]
            ax.add_patch(Circle((0, 0), radius_k, fill=False, ls="--", lw=1.1, color=REF_COLOR))
            ax.scatter(b[idx, i], b[idx, j], s=2, color=col, alpha=0.4, lw=0, rasterized=True)
            ax.set_xlim(-lim, lim)
            ax.set_ylim(-lim, lim)
            ax.set_aspect("equal")
            ax.set_xlabel(f"{names[i]} ({u})")
            ax.set_ylabel(f"{names[j]} ({u})")
            ax.set_title(f"{name}: {names[i]}{names[j]}", loc="left", fontsize=11)
    fig.legend(
        handles=[Line2D([], [], color=REF_COLOR, ls="--", label=f"reference sphere, radius {radius:.0f} {view.units}")],
        loc="outside upper right",
    )
    return fig


def fig_coverage(view: RecordView) -> tuple[Figure, dict]:
    """Field direction in the sensor frame on an equal-area (Mollweide) map of 72 cells.

    Returns
    -------
    fig : Figure
    notes : dict
        ``covered`` (cells with at least one sample), ``cells`` (72), ``percent``,
        ``source`` (which readings).
    """
    best = view.best()
    b = best.corrected if best is not None else view.b_raw
    counts, az, el = coverage_counts(b)
    covered = int(np.count_nonzero(counts))
    fig = Figure(figsize=(9.5, 5.0), layout="constrained")
    ax = fig.add_subplot(projection="mollweide")
    lon = np.radians(COVERAGE_AZ_EDGES_DEG)
    lat = np.arcsin(COVERAGE_SIN_EL_EDGES)
    # Each cell is drawn as a fine sub-grid so its edges follow the map's curved meridians.
    k = 8
    fine_lon = np.radians(np.linspace(-180.0, 180.0, 12 * k + 1))
    fine_lat = np.arcsin(np.linspace(-1.0, 1.0, 6 * k + 1))
    data = np.ma.masked_less(np.repeat(np.repeat(counts.astype(float), k, axis=0), k, axis=1), 1)
    vmax = max(float(counts.max()), 2.0)
    mesh = ax.pcolormesh(
        fine_lon, fine_lat, data, cmap="viridis", norm=LogNorm(vmin=1, vmax=vmax), shading="flat", rasterized=True
    )
    sub = stride(az.size, SCATTER_POINTS)
    ax.scatter(np.radians(az[sub]), np.radians(el[sub]), s=1.5, color="white", alpha=0.5, lw=0, rasterized=True)
    ax.set_xticks(lon[1:-1])
    ax.set_yticks(lat[1:-1])
    ax.set_yticklabels([f"{v:.1f}°" for v in np.degrees(lat[1:-1])])
    ax.grid(True, color="0.3", lw=0.8, alpha=0.8)
    ax.set_xlabel("azimuth in the sensor x–y plane, atan2(y, x) (deg)")
    ax.set_ylabel("elevation toward +z (down), asin(z/|B|) (deg)")
    pct = 100.0 * covered / counts.size
    ax.set_title(
        f"field direction in the sensor frame: {covered} of {counts.size} cells covered ({pct:.0f} %)", fontsize=12
    )
    cb = fig.colorbar(mesh, ax=ax, shrink=0.75, pad=0.02)
    cb.set_label("samples per cell")
    source = f"{best.label} corrected readings" if best is not None else "raw readings"
    return fig, {"covered": covered, "cells": int(counts.size), "percent": pct, "source": source}


def _render(key: str, fig: Figure, notes: dict | None = None) -> RenderedFigure:
    png = png_bytes(fig)
    w, h = fig.get_size_inches() * DPI
    return RenderedFigure(key, png, int(round(w)), int(round(h)), notes or {})


def render_figures(view: RecordView, *, convergence_axis: str = "iterations") -> dict[str, RenderedFigure]:
    """Every figure of the page, keyed by its id, in page order.

    Keys: ``total-field``, ``rmse-iterations`` and ``relative-error-iterations``
    (absent when no method recorded iterations; x axis ``convergence_axis``, see
    :func:`fig_history`), ``residual-heading``, ``sphere``, ``coverage``.
    """
    out: dict[str, RenderedFigure] = {}
    with matplotlib.rc_context(STYLE):
        out["total-field"] = _render("total-field", fig_total_field(view))
        for key, hist in (("rmse-iterations", "rmse"), ("relative-error-iterations", "relative_error")):
            fig = fig_history(view, hist, convergence_axis)
            if fig is not None:
                out[key] = _render(key, fig)
        fig, source = fig_residual_heading(view)
        out["residual-heading"] = _render("residual-heading", fig, {"source": source})
        out["sphere"] = _render("sphere", fig_sphere(view))
        fig, notes = fig_coverage(view)
        out["coverage"] = _render("coverage", fig, notes)
    return out
