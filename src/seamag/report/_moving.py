"""The report's figure of the field that moves (issue 13): residual against state and temperature, and lag.

One self-contained figure for calibrations with state or temperature terms
(``Calibration.state``, ``.temperature``) or an estimated lag (``fit["lag"]``):

* for each state column and the temperature, the mean residual ``|B| − F`` in bins of the column's
  value, before (the static part ``W·(B − h₀)`` of the selected calibration alone) and after
  (the full correction): a residual that still follows a column after calibration is a term the
  model does not hold;
* the residual-vs-lag curve of the vector fit (``fit["lag"]``: the magnetometer behind the
  attitude), and one per state column whose lag was estimated (``fit["state_lag"]``,
  ``calibrate --state-lag COL=auto``: the RMS of ``|B| − F`` at each scanned lag with the
  calibration held at the estimates, or the refitted fit's where the search fell back to refits), each
  with the estimate dashed and its ±2σ shaded; a lag the record cannot resolve says so. A
  calibration file written before the state-lag curves were kept has no curve: its panel is left
  out (the caption still gives τ ± σ).

The terms and their σ (and each column's lag) are in the page's parameter table and in the
calibration file.
"""

from __future__ import annotations

import numpy as np

from ._figure_context import PT, SIZES, line_entry
from ._format import pm
from ._plot import Axes, Figure, Legend

__all__ = ["fig_moving_field", "moving_caption", "term_calibration", "state_lags", "lag_text"]

#: Bins of a state column or the temperature.
BINS = 24
#: The residual of the static part alone, and with the terms (Okabe–Ito blue).
STATIC_COLOR, TERMS_COLOR = "#8c8c8c", "#0072B2"


def term_calibration(methods):
    """The first method view whose calibration has state, temperature or lag terms (or None)."""
    for mv in methods:
        cal = mv.cal
        if getattr(cal, "state", None) or getattr(cal, "temperature", None) or cal.fit.get("lag"):
            return mv
    return None


def state_lags(cal) -> list[dict]:
    """Each state column's lag, in the order of ``cal.state["names"]`` (sources of d/dt terms once).

    Returns
    -------
    list of dict
        ``name``; ``lag_s`` and ``lag_std_s`` (s; σ None for a given lag); ``how``: ``"estimated"``
        (``--state-lag COL=auto``), ``"given"`` (``--state-lag COL=SECONDS``) or ``"none"``;
        ``resolvable`` (estimated only: False when the record cannot resolve it); ``curve``
        (estimated, where the file keeps it: ``{"lag_s": [...], "rmse": [...]}``, s and data units).
        Empty for a calibration without state terms or without lags.
    """
    block = getattr(cal, "state", None) or {}
    names = block.get("names") or []
    lag = block.get("lag_s")
    if not names or lag is None:
        return []
    std = block.get("lag_std_s") or [None] * len(names)
    sources = block.get("derivative_of") or [None] * len(names)
    info = (cal.fit or {}).get("state_lag") or {}
    searched = info.get("columns") or {}
    given = info.get("given") or {}
    out, seen = [], set()
    for name, src, tau, sd in zip(names, sources, lag, std):
        col = src or name
        if col in seen:
            continue
        seen.add(col)
        search = searched.get(col)
        row = {"name": col, "lag_s": float(tau), "lag_std_s": None if sd is None else float(sd)}
        if search is not None:
            row["how"] = "estimated"
            row["resolvable"] = bool(search.get("resolvable", True))
            curve = search.get("curve") or {}
            if curve.get("lag_s") and curve.get("rmse"):
                row["curve"] = curve
        else:
            row["how"] = "given" if col in given or tau else "none"
        out.append(row)
    return out


def _lag_unit(span_s: float) -> tuple[float, str]:
    """Scale and unit of a lag axis or number: ms below one second, else s."""
    return (1e3, "ms") if span_s < 1.0 else (1.0, "s")


def lag_text(lag_s: float, std_s: float | None, *, span_s: float | None = None) -> str:
    """``τ ± σ`` in ms or s (by ``span_s``, default ``|τ|`` and 2σ), plain text with the unit.

    >>> lag_text(0.0151114, 6.37e-05), lag_text(0.296873, 0.0022823, span_s=1.0), lag_text(0.3, None)
    ('15.111 ± 0.064 ms', '0.2969 ± 0.0023 s', '300 ms')
    """
    span = span_s if span_s is not None else max(abs(lag_s), 2 * (std_s or 0.0))
    k, unit = _lag_unit(span)
    return f"{pm(k * lag_s, None if std_s is None else k * std_s)} {unit}"


def _lag_panel(
    ax: Axes,
    curve: dict,
    tau_s: float,
    std_s: float | None,
    what: str,
    ylabel: str,
    colour: str,
    note: str = "",
    note_colour: str = "black",
) -> None:
    """One residual-vs-lag panel: the curve, the estimate dashed, ±2σ shaded, in ms or s; τ ± σ and ``note`` above."""
    x = np.asarray(curve.get("lag_s") or [], dtype=float)
    y = np.asarray(curve.get("rmse") or [], dtype=float)
    span = float(np.max(np.abs(x))) if x.size else abs(tau_s)
    k, unit = _lag_unit(span)
    ax.plot(k * x, y, colour, width=1.4 * PT, marker="o" if x.size <= 40 else None, marker_size=3 * PT)
    ax.vline(k * tau_s, colour, width=0.8 * PT, dash="--")
    if std_s is not None and np.isfinite(std_s):
        ax.vspan(k * (tau_s - 2 * std_s), k * (tau_s + 2 * std_s), colour, alpha=0.15)
    ax.xlabel = f"{what} ({unit})"
    ax.ylabel = ylabel
    ax.fit_ylabel()
    ax.title = f"τ = {lag_text(tau_s, std_s, span_s=span)}{note}"
    ax.title_size = SIZES["small"]
    ax.title_color = note_colour


def _binned(x: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    edges = np.unique(np.quantile(x, np.linspace(0, 1, BINS + 1)))
    if edges.size < 2:
        return np.array([x.mean()]), np.array([e.mean()])
    idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, edges.size - 2)
    count = np.bincount(idx, minlength=edges.size - 1)
    mean = np.bincount(idx, weights=e, minlength=edges.size - 1) / np.maximum(count, 1)
    centre = np.bincount(idx, weights=x, minlength=edges.size - 1) / np.maximum(count, 1)
    ok = count > 0
    return centre[ok], mean[ok]


def fig_moving_field(view, terms: dict | None) -> Figure | None:
    """Residual against each state column and the temperature, before/after; the residual-vs-lag curve.

    Parameters
    ----------
    view : RecordView
        The record and its methods (``seamag.report._analysis``).
    terms : dict, optional
        ``{"state": {name: array (n,)}, "temperature": array (n,)}``: the columns the terms
        were fitted with, on the record's samples.

    Returns
    -------
    Figure or None
        None when no calibration has such terms.
    """
    mv = term_calibration(view.methods)
    if mv is None:
        return None
    cal = mv.cal
    terms = terms or {}
    columns: list[tuple[str, np.ndarray]] = []
    for name in cal.state.get("names") or []:
        src = dict(zip(cal.state["names"], cal.state.get("derivative_of") or []))[name]
        values = (terms.get("state") or {}).get(name if src is None else src)
        if values is not None and src is None:
            columns.append((name, np.asarray(values, dtype=float)))
    if cal.temperature and terms.get("temperature") is not None:
        columns.append(
            (f"{cal.temperature.get('name') or 'temperature'} (°C)", np.asarray(terms["temperature"], float))
        )
    lag = cal.fit.get("lag")
    curves = [row for row in state_lags(cal) if "curve" in row]
    panels = len(columns) + (1 if lag else 0) + len(curves)
    if panels == 0:
        return None
    ncols = min(panels, 3)
    nrows = -(-panels // ncols)
    fig = Figure(420.0 * ncols, 300.0 * nrows + 30.0)
    boxes = fig.grid(nrows, ncols, left=90.0, right=20.0, bottom=70.0, top=45.0, wspace=0.45, hspace=0.7)
    axes = [fig.add_axes(*boxes[k // ncols][k % ncols]) for k in range(panels)]
    static = (view.b_raw - np.asarray(cal.offset)) @ np.asarray(cal.matrix).T
    before = np.linalg.norm(static, axis=1) - view.reference
    after = mv.error
    u = view.unit_label
    legend_size = 9 * PT
    for ax, (name, x) in zip(axes, columns):
        xb, eb = _binned(x, before)
        xa, ea = _binned(x, after)
        ax.plot(xb, eb, STATIC_COLOR, width=1.0 * PT, marker="o", marker_size=3 * PT, label="static part only")
        label = f"{mv.label}, with the terms"
        ax.plot(xa, ea, TERMS_COLOR, width=1.4 * PT, marker="o", marker_size=3 * PT, label=label)
        ax.hline(0.0, "#4d4d4d", width=0.6 * PT, dash="--")
        ax.xlabel = name
        ax.ylabel = f"mean |B| − F ({u})"
        entries = [
            line_entry("static part only", STATIC_COLOR, width=1.0 * PT, marker="o"),
            line_entry(label, TERMS_COLOR, width=1.4 * PT, marker="o"),
        ]
        legend = Legend(entries, ax.left, 0.0, ncols=1, size=legend_size)
        legend.top = ax.top - 4.0 - 2 * legend.row_height  # above the data, in the room of a title
        ax.legend = legend
    rest = axes[len(columns) :]
    if lag:
        _lag_panel(
            rest.pop(0),
            lag.get("curve") or {},
            float(lag["lag_s"]),
            lag.get("lag_std_s"),
            "lag τ of the magnetometer behind the attitude",
            f"vector residual per component ({u})",
            "#D55E00",
            " (given)" if lag.get("lag_std_s") is None else " (1σ)",
        )
    # the state-lag curve: the calibration held at the estimates, |B| − F (seamag._lag.calibrate_with_state_lags),
    # or (older files, or a search that fell back to refits) the refitted profile's residual
    refitted = "vector residual per component" if cal.metrics.get("vector_rmse_after") is not None else "RMS |B| − F"
    for ax, row in zip(rest, curves):
        held = str(row["curve"].get("kind", "")).startswith("total field")
        _lag_panel(
            ax,
            row["curve"],
            row["lag_s"],
            row["lag_std_s"],
            f"lag τ of {row['name']} behind the magnetometer",
            f"RMS |B| − F, calibration held ({u})" if held else f"{refitted}, refitted ({u})",
            "#CC79A7",
            ("" if row["lag_std_s"] is None else " (1σ)")
            + ("" if row["resolvable"] else " — not resolvable by this record"),
            "black" if row["resolvable"] else "#b3261e",
        )
    return fig


def moving_caption(view, nums=None) -> str:
    """The figure's caption (plain text with the numbers of the terms)."""
    mv = term_calibration(view.methods)
    if mv is None:
        return ""
    cal = mv.cal
    parts = []
    u = nums.unit if nums is not None else view.unit_label
    if cal.state:
        parts.append(
            f"state terms of {', '.join(cal.state['names'])} ({u} per column unit; their values and σ "
            "are in the parameter table and the calibration file)"
        )
    if cal.temperature:
        t = cal.temperature
        parts.append(
            f"temperature drift about T₀ = {t['reference']:g} °C over {t['range'][0]:.3g}–{t['range'][1]:.3g} °C"
        )
    lag = cal.fit.get("lag")
    if lag:
        std = lag.get("lag_std_s")
        parts.append(
            f"lag τ of the magnetometer = {lag_text(lag['lag_s'], std)}" + (" (1σ)" if std is not None else " (given)")
        )
    lags = [row for row in state_lags(cal) if row["how"] != "none"]
    for row in lags:
        span = max(np.abs(row["curve"]["lag_s"])) if "curve" in row else None
        text = f"lag of {row['name']} τ = {lag_text(row['lag_s'], row['lag_std_s'], span_s=span)}"
        if row["how"] == "given":
            text += " (given)"
        else:
            text += " (1σ)" if row["lag_std_s"] is not None else " (σ undetermined)"
            if not row["resolvable"]:
                text += ", not resolvable by this record (the column never changes fast enough: record thrust steps)"
        parts.append(text)
    panels = []
    if lag:
        panels.append("the vector fit's residual against the magnetometer's lag")
    if any("curve" in row for row in lags):
        panels.append(
            "for each state column whose lag was estimated, the RMS of |B| − F against that lag with the calibration "
            "held at the estimates (the refitted fit's residual where the search fell back to refits)"
        )
    return (
        f"The field that moves ({mv.label}): "
        + "; ".join(parts)
        + ". Mean |B| − F per bin of each column before (static part of the correction alone) and after the "
        "terms: a residual that still follows a column after calibration is a term the model does not hold."
        + (f" Lag panels: {'; '.join(panels)}; the estimate dashed, ±2σ shaded." if panels else "")
    )
