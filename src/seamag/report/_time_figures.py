"""The report's figures over time: total field before and after, and the fits' convergence.

Each takes a :class:`~seamag.report._figure_context.FigureContext` and returns a recorded
figure (:class:`seamag.report._plot.Figure`, or None when there is nothing to draw); see
:mod:`seamag.report._figures`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ._analysis import RecordView, envelope
from ._figure_context import (
    FIG_WIDTH,
    PT,
    SIZES,
    TIME_BUCKETS,
    FigureContext,
    _robust_limit,
    _shared_methods,
    _time_axis,
    line_entry,
)
from ._format import Numbers
from ._palette import RAW_COLOR, REF_COLOR, method_style
from ._plot import Axes, Figure, text_width
from ._png import scene_to_matplotlib

if TYPE_CHECKING:
    import matplotlib.figure

#: Colour of a title that says its data left the shared scale.
CLIPPED_COLOR = "#b3261e"


def fig_total_field(ctx: FigureContext) -> Figure:
    """Total field before and after calibration over time (the paper's Figs. 5–9).

    The first panel is the raw ``|B|`` on its own scale; then one panel per method,
    all on one shared scale about the reference, set by the selected calibration (by
    the methods that can be used when none is selected); a method off that scale is
    clipped and its title says so.
    """
    view, nums = ctx.view, ctx.nums
    u = nums.unit
    m = len(view.methods)
    fig = Figure(FIG_WIDTH, 100.0 * (1.3 + 1.75 * (m + 1)))
    boxes = fig.grid(m + 1, 1, left=100.0, right=25.0, top=80.0, bottom=65.0, hspace=0.45 if m else 0.3)
    axes = [fig.add_axes(*row[0]) for row in boxes]
    x, xlabel = _time_axis(view)
    xs, ys = envelope(x, view.total_raw, TIME_BUCKETS)
    axes[0].plot(xs, ys, RAW_COLOR, width=1.0 * PT)
    _reference(axes[0], view, x)
    axes[
        0
    ].title = (
        f"before calibration: RMSE {nums.error(view.rmse_raw)} {u}, max |error| {nums.error(view.max_abs_raw)} {u}"
    )
    lim = _robust_limit([ctx.selected.error] if ctx.selected is not None else [m.error for m in _shared_methods(ctx)])
    f0 = float(np.mean(view.reference))
    for i, mv in enumerate(view.methods):
        ax = axes[i + 1]
        st = method_style(mv.label)
        xs, ys = envelope(x, mv.total, TIME_BUCKETS)
        ax.plot(xs, np.clip(ys, f0 - lim, f0 + lim), st.color, width=1.0 * PT)
        _reference(ax, view, x)
        ax.ylim = (f0 - lim, f0 + lim)
        extra = " — stitched per-segment output" if mv.stitched else ""
        # The selected calibration sets the scale (99.8 % of its samples): its own tail is not "clipped".
        clipped = mv.max_abs > lim and mv is not ctx.selected
        ax.title = (
            f"after {mv.label}{extra}: RMSE {nums.error(mv.rmse)} {u}, max |error| {nums.error(mv.max_abs)} {u}"
            + (" (clipped: off the shared scale)" if clipped else "")
        )
        ax.title_color = CLIPPED_COLOR if clipped else "black"
    for ax in axes:
        ax.ylabel = f"|B| ({u})"
        ax.xlim = (float(x[0]), float(x[-1])) if x[-1] > x[0] else None
        ax.show_xticklabels = ax is axes[-1]
    axes[-1].xlabel = xlabel
    axes[0].legend_above(
        [line_entry("raw |B|", RAW_COLOR), line_entry(_reference_label(view, nums), REF_COLOR, dash="--")],
        ncols=2,
        gap=2.0,
    )
    axes[0].title_pad = 2.0 + axes[0].legend.row_height + 6.0
    for ax in axes:  # a long title (a stitched, clipped method) in smaller text rather than off the figure
        fits = ax.title_size * (FIG_WIDTH - 10.0 - ax.left) / text_width(ax.title, ax.title_size)
        ax.title_size = max(SIZES["small"], min(ax.title_size, fits))
    return fig


def _reference_label(view: RecordView, nums: Numbers) -> str:
    if view.reference_is_constant:
        return f"reference F = {nums.value(view.reference[0])} {nums.unit}"
    return f"reference F (per sample, mean {nums.value(view.reference.mean())} {nums.unit})"


def _reference(ax: Axes, view: RecordView, x: np.ndarray) -> None:
    if view.reference_is_constant:
        ax.hline(view.reference[0], REF_COLOR, dash="--", width=1.1 * PT)
    else:
        xr, fr = envelope(x, view.reference, TIME_BUCKETS)
        ax.plot(xr, fr, REF_COLOR, dash="--", width=1.1 * PT)


#: x axes of the convergence figure (``render_figures(convergence_axis=...)``, ``--convergence-axis``).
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


def fig_convergence(ctx: FigureContext) -> Figure | None:
    """RMSE to the reference per iteration or per candidate evaluation (Fig. 10), relative error (Fig. 11) right.

    The paper's Fig. 11 is Fig. 10 divided by the mean reference field, so the two
    share one figure: RMSE in data units on the left axis, the same curve in percent
    of the field on the right. A method run over several seeds
    (``fit["history"]["over_seeds"]``, ``calibrate --seeds N``) is drawn as its
    median with the interquartile range as a band. On the evaluations axis a
    method that records no evaluation counts (lm) is a dotted level at its final value.

    Returns
    -------
    Figure or None
        None when no method recorded two or more iterations.
    """
    view, x_axis = ctx.view, ctx.convergence_axis
    if x_axis not in CONVERGENCE_AXES:
        raise ValueError(f"x_axis: {x_axis!r} is not one of {', '.join(CONVERGENCE_AXES)}")
    shown = [mv for mv in view.methods if mv.has_history("rmse")]
    if not shown:
        return None
    fig = Figure(FIG_WIDTH, 500.0)
    ax = fig.add_axes(100.0, 20.0, FIG_WIDTH - 100.0 - 320.0, 500.0 - 20.0 - 65.0)
    lo, hi = math.inf, 0.0
    entries = []
    for mv in shown:
        st = method_style(mv.label)
        x, y, band, runs = _history_curves(mv.history, "rmse", x_axis)
        if x is None:
            label = f"{mv.label} (final)"
            ax.hline(y[-1], st.color, dash=":", width=1.8 * PT, label=label)
            entries.append(line_entry(label, st.color, dash=":"))
            if y[-1] > 0:
                lo, hi = min(lo, y[-1]), max(hi, y[-1])
            continue
        if runs > 1:
            what = f"median of {runs} seeds, IQR band"
        elif x_axis == "evaluations":
            what = f"{int(round(x[-1]))} evaluations"
        else:
            what = f"{y.size - 1} iterations"
        every = max(1, y.size // 12)
        label = f"{mv.label} ({what})"
        ax.plot(x, y, st.color, dash=st.dash, width=1.8 * PT, marker=st.marker, markevery=every, marker_size=5 * PT,
                label=label)  # fmt: skip
        entries.append(line_entry(label, st.color, dash=st.dash, marker=st.marker))
        values = y
        if band is not None:
            ax.band(x, band[0], band[1], st.color, alpha=0.2)
            values = np.concatenate([y, band.ravel()])
        pos = values[np.isfinite(values) & (values > 0)]
        if pos.size:
            lo, hi = min(lo, pos.min()), max(hi, pos.max())
    if hi > 0 and hi / lo > 20:
        ax.yscale = "log"
    on_evals = x_axis == "evaluations"
    ax.xlabel = "candidate evaluations" if on_evals else "iteration (0 = starting point)"
    ax.ylabel = f"RMSE of |B| − F ({ctx.nums.unit})"
    mean_f = float(np.mean(view.reference))
    ax.twin = (100.0 / mean_f, "relative error, % of mean F (Fig. 11)")
    # beyond the right axis: its ticks, their labels and its label (the same room as _svg draws them in)
    right = 2 * 4.9 + max((text_width(t, SIZES["tick"]) for t in ax.twin_ticks()[1]), default=0.0)
    ax.legend_right(entries, gap=right + 6.0 + 1.2 * SIZES["label"] + 14.0)
    fig.room_for_legends([ax])
    return fig


def fig_history(view: RecordView, key: str = "rmse", x_axis: str = "iterations") -> matplotlib.figure.Figure | None:
    """The convergence figure of :func:`fig_convergence` for a bare record view (no selection), in matplotlib.

    ``key`` is ``"rmse"`` or ``"relative_error"``: both are the one figure (the relative error
    is its right axis). The scene is drawn through :func:`~seamag.report._png.scene_to_matplotlib`
    (what ``report --png`` writes), for a notebook or a test to inspect.
    """
    if key not in ("rmse", "relative_error"):
        raise ValueError(f"key: {key!r} is not 'rmse' or 'relative_error'")
    ctx = FigureContext(view, None, {}, Numbers(view.units, float(np.mean(view.reference))), convergence_axis=x_axis)
    scene = fig_convergence(ctx)
    return None if scene is None else scene_to_matplotlib(scene)
