"""The report's figures, recorded as scenes (:mod:`seamag.report._plot`) and written as SVG.

:func:`render_figures` draws every figure of the page in page order; the figures
live in :mod:`seamag.report._time_figures`, :mod:`seamag.report._residual_figures` and
:mod:`seamag.report._moving`, their context, sizes and shared helpers in
:mod:`seamag.report._figure_context`.

Each ``fig_*`` function takes a :class:`~seamag.report._figure_context.FigureContext` (the record, the
selected calibration, the method verdicts, the number format) and returns a
:class:`seamag.report._plot.Figure` (or None when there is nothing to draw). The page embeds it as
inline SVG (:mod:`seamag.report._svg`: no matplotlib, text left to the browser); ``report --png``
draws the same scene through matplotlib (:mod:`seamag.report._png`).

* Every method has one look by name (:func:`~seamag.report._palette.method_style`):
  colour (Okabe–Ito), marker and dash, the same in every figure and report.
* Where comparison is the point the methods share one scale (total field
  after, residual against heading), set by the methods that can be used; a
  failed or stitched method that leaves it is drawn clipped and its largest
  error is written beside it, so it cannot stretch the scale.
* Legends sit outside the data (above the axes or beside them).
* Long time series are drawn from their min/max envelope
  (:func:`~seamag.report._analysis.envelope`), scatter plots from an evenly
  strided subset; the statistics quoted use every sample.
* Numbers in titles and legends use :mod:`seamag.report._format`.
"""

from __future__ import annotations

import re

from ._figure_context import FigureContext, RenderedFigure
from ._format import Numbers, unit_label, unit_words
from ._moving import fig_moving_field
from ._plot import Figure
from ._residual_figures import (
    fig_coverage,
    fig_heading_deviation,
    fig_methods,
    fig_residual,
    fig_residual_heading,
    fig_sphere,
)
from ._svg import svg_document
from ._time_figures import fig_convergence, fig_total_field

__all__ = ["FIGURE_KEYS", "render_figures", "in_display_unit", "rendered"]


def rendered(key: str, fig: Figure, notes: dict | None = None, nums: Numbers | None = None) -> RenderedFigure:
    """A scene as the page's figure: its SVG, size and notes (``min_font_px``: its smallest text, px).

    With ``nums`` the field axes and texts are first written in the page's unit (:func:`in_display_unit`).
    """
    if nums is not None:
        in_display_unit(fig, nums)
    svg = svg_document(fig, key)
    notes = {**(notes or {}), "min_font_px": fig.min_text_px}
    return RenderedFigure(key, b"", int(round(fig.width)), int(round(fig.height)), notes, svg=svg, scene=fig)


def _unit_patterns(nums: Numbers) -> tuple[re.Pattern, re.Pattern, str]:
    shown, data = re.escape(nums.unit), re.escape(unit_label(nums.units))
    per = re.compile(rf"\(1/(?:{shown}|{data})\)")
    plain = re.compile(rf"\((?:10³ )?(?:{shown}|{data})(?=[) ])")
    return per, plain, data


def in_display_unit(fig: Figure, nums: Numbers) -> None:
    """Write ``fig``'s field axes and texts in the page's unit (:attr:`Numbers.unit`: mG for gauss data).

    The figures plot the data in their own unit. An axis whose label names the page's unit
    (``|B| − F (mG)``), the data's (``(gauss)``) or its inverse (``density (1/mG)``) gets tick labels
    scaled by :attr:`Numbers.scale` (round in the scaled values) and the page's unit; every other
    text (titles, legends) has its numbers in gauss rewritten in mG
    (:func:`~seamag.report._format.unit_words`). Nothing changes when the factor is 1 (nT, µT data).
    """
    factor = nums.scale
    if factor == 1.0:
        return
    per, plain, data = _unit_patterns(nums)
    for ax in fig.axes:
        for axis in ("x", "y"):
            label = ax.xlabel if axis == "x" else ax.ylabel
            if per.search(label):
                ax.tick_scale[axis] = 1.0 / factor
            elif plain.search(label):
                ax.tick_scale[axis] = factor
            else:
                continue
            new = re.sub(rf"\b{data}\b", nums.unit, label)
            if axis == "x":
                ax.xlabel = new
            else:
                ax.ylabel = new
    fig.rewrite_texts(lambda t: unit_words(t) if "gauss" in t else t)


#: Figure ids in page order (those that have something to draw are rendered).
FIGURE_KEYS = (
    "methods",
    "total-field",
    "convergence",
    "residual-heading",
    "heading-deviation",
    "residual",
    "sphere",
    "coverage",
)


def render_figures(ctx: FigureContext, step=None) -> dict[str, RenderedFigure]:
    """Every figure of the page, keyed by its id (:data:`FIGURE_KEYS`), in page order.

    ``convergence`` is absent when no method recorded iterations, ``heading-deviation``
    without a swing table, ``residual`` without a selected calibration.
    ``step(name)`` is called before each figure (progress).
    """
    out: dict[str, RenderedFigure] = {}
    step = step or (lambda name: None)
    nums = ctx.nums
    step("methods")
    fig = fig_methods(ctx)
    if fig is not None:
        out["methods"] = rendered("methods", fig, nums=nums)
    step("total-field")
    out["total-field"] = rendered("total-field", fig_total_field(ctx), nums=nums)
    step("convergence")
    fig = fig_convergence(ctx)
    if fig is not None:
        out["convergence"] = rendered("convergence", fig, {"axis": ctx.convergence_axis}, nums)
    step("residual-heading")
    fig, source, clipped = fig_residual_heading(ctx)
    out["residual-heading"] = rendered("residual-heading", fig, {"source": source, "clipped": clipped}, nums)
    step("heading-deviation")
    fig = fig_heading_deviation(ctx)
    if fig is not None:
        out["heading-deviation"] = rendered("heading-deviation", fig, nums=nums)
    step("residual")
    fig = fig_residual(ctx)
    if fig is not None:
        out["residual"] = rendered("residual", fig, {"noise": ctx.noise, "noise_source": ctx.noise_source}, nums)
    step("sphere")
    out["sphere"] = rendered("sphere", fig_sphere(ctx), nums=nums)
    step("coverage")
    fig, notes = fig_coverage(ctx)
    out["coverage"] = rendered("coverage", fig, notes, nums)
    fig = fig_moving_field(ctx.view, ctx.terms)
    if fig is not None:
        out["moving-field"] = rendered("moving-field", fig, nums=nums)
    return out
