"""The report's figure of the field that moves (issue 13): residual against state and temperature, and lag.

One self-contained figure for calibrations with state or temperature terms
(``Calibration.state``, ``.temperature``) or an estimated lag (``fit["lag"]``):

* for each state column and the temperature, the mean residual ``|B| − F`` in bins of the column's
  value, before (the static part ``W·(B − h₀)`` of the selected calibration alone) and after
  (the full correction): a residual that still follows a column after calibration is a term the
  model does not hold;
* the residual-vs-lag curve of the vector fit, with the estimate and its ±2σ.

The terms and their σ are in the page's parameter table and in the calibration file.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["fig_moving_field", "moving_caption", "term_calibration"]

#: Bins of a state column or the temperature.
BINS = 24


def term_calibration(methods):
    """The first method view whose calibration has state, temperature or lag terms (or None)."""
    for mv in methods:
        cal = mv.cal
        if getattr(cal, "state", None) or getattr(cal, "temperature", None) or cal.fit.get("lag"):
            return mv
    return None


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
    panels = len(columns) + (1 if lag else 0)
    if panels == 0:
        return None
    ncols = min(panels, 3)
    nrows = -(-panels // ncols)
    fig = Figure(figsize=(4.2 * ncols, 3.0 * nrows), layout="constrained")
    axes = [fig.add_subplot(nrows, ncols, k + 1) for k in range(panels)]
    static = (view.b_raw - np.asarray(cal.offset)) @ np.asarray(cal.matrix).T
    before = np.linalg.norm(static, axis=1) - view.reference
    after = mv.error
    u = view.units
    for ax, (name, x) in zip(axes, columns):
        xb, eb = _binned(x, before)
        xa, ea = _binned(x, after)
        ax.plot(xb, eb, "o-", color="0.55", ms=3, lw=1, label="static part only")
        ax.plot(xa, ea, "o-", color="#0072B2", ms=3, lw=1.4, label=f"{mv.label}, with the terms")
        ax.axhline(0.0, color="0.3", lw=0.6, ls="--")
        ax.set_xlabel(name)
        ax.set_ylabel(f"mean |B| − F ({u})")
        ax.legend(fontsize=7, loc="best")
    if lag:
        ax = axes[-1]
        curve = lag.get("curve") or {}
        x = np.asarray(curve.get("lag_s") or [], dtype=float) * 1e3
        y = np.asarray(curve.get("rmse") or [], dtype=float)
        ax.plot(x, y, "-", color="#D55E00", lw=1.4)
        tau = float(lag["lag_s"]) * 1e3
        ax.axvline(tau, color="#D55E00", lw=0.8, ls="--")
        std = lag.get("lag_std_s")
        if std is not None and np.isfinite(std):
            ax.axvspan(tau - 2e3 * std, tau + 2e3 * std, color="#D55E00", alpha=0.15, lw=0)
        ax.set_xlabel("lag τ of the magnetometer behind the attitude (ms)")
        ax.set_ylabel(f"vector residual per component ({u})")
    return fig


def moving_caption(view, nums=None) -> str:
    """The figure's caption (plain text with the numbers of the terms)."""
    mv = term_calibration(view.methods)
    if mv is None:
        return ""
    cal = mv.cal
    parts = []
    if cal.state:
        parts.append(
            f"state terms of {', '.join(cal.state['names'])} ({cal.units} per column unit; their values and σ "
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
            f"lag τ = {1e3 * lag['lag_s']:.3f} ms" + (f" ± {1e3 * std:.3f} ms (1σ)" if std is not None else " (given)")
        )
    return (
        f"The field that moves ({mv.label}): "
        + "; ".join(parts)
        + ". Mean |B| − F per bin of each column before (static part of the correction alone) and after the "
        "terms: a residual that still follows a column after calibration is a term the model does not hold. "
        "Last panel (with a lag): the vector fit's residual against the lag, the estimate dashed, ±2σ shaded."
    )
