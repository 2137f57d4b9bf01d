"""The survey's page: ``seamag anomaly CAL SURVEY --report PATH`` (issue 25, items 3 and 4).

One self-contained HTML page for an anomaly survey, by the calibration report's rules (inline CSS
from ``page.css``, figures as inline SVG from scenes of :mod:`seamag.report._plot`, without
matplotlib, the same Content-Security-Policy, numbers from
:mod:`seamag.report._format`), in four parts:

* **the calibration used**: the trust rule's decision on it and what it holds against it (the
  lines ``seamag anomaly`` repeats, :attr:`seamag.workflow.AnomalyFile.said`; "accepted" when there are
  none), whether it fits this survey (the workflow's warnings and notes), the variation record used
  with the station's distance, and the parts of the anomaly's 1σ;
* **the anomaly along the track**: ΔT and its ±1σ band against UTC time (:func:`fig_along_track`);
* **the map**: with the ``map`` extra (verde, xarray) the anomaly gridded by
  :func:`seamag.survey.grid_anomaly` (block means, :func:`map_spacing`) with the track over it
  (:func:`seamag.report._map.fig_anomaly_map`); without it, the track coloured by ΔT
  (:func:`fig_track_map`) and one line saying that the gridded map needs the extra;
* **the survey-line checks** (:class:`seamag.survey.LineChecks`): the crossover differences before and
  after levelling (count, RMS, the largest in a table), the heading error where the same ground is
  flown on opposite headings (with the 1σ of its mean), and the per-heading table, a compensation
  report's figure of merit. The tables hold the numbers of ``seamag anomaly --json``'s
  ``line_checks``, at fixed decimals (the terminal's resolution, :func:`seamag.report._format.decimals`).

:func:`survey_page` renders it (the HTML and its figures), :func:`write_survey_page` writes it
atomically (inside the command's :func:`seamag.io.output_set`, with the anomaly file).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from .._trust import assess
from .._version import __version__
from ..errors import UsageError
from ..io import atomic_write, check_writable
from ..survey import Track, grid_anomaly, require_map_extra
from ._figure_context import FIG_WIDTH, PT, RenderedFigure, line_entry, patch_entry
from ._figures import rendered
from ._format import decimals, deg, fixed, sig, unit_label
from ._html import CSP, page_css
from ._map import fig_anomaly_map
from ._markup import esc, figure, table, tidy_numbers
from ._plot import Figure, Legend, colormap

__all__ = [
    "LARGEST_CROSSOVERS",
    "MAP_CELLS",
    "SurveyPage",
    "fig_along_track",
    "fig_track_map",
    "map_spacing",
    "survey_page",
    "write_survey_page",
]

#: Rows of the crossover table: the largest differences (before levelling) first.
LARGEST_CROSSOVERS = 10
#: About this many grid cells across the survey's longer side (:func:`map_spacing`).
MAP_CELLS = 40
#: Most samples drawn along the track (every k-th beyond that; the numbers quoted use every sample).
TRACK_POINTS = 20_000
#: What the fallback map says when the map extra is missing.
NEEDS_EXTRA = (
    "The gridded map needs the map extra (pip install 'seamag[map]': verde and xarray); "
    "shown instead: the track coloured by the anomaly."
)


@dataclass(frozen=True)
class SurveyPage:
    """The rendered page.

    Attributes
    ----------
    html : str
        The whole document.
    figures : dict of str to RenderedFigure
        ``along-track`` and ``anomaly-map`` (the gridded map) or ``track-map`` (without the map extra).
    gridded : bool
        Whether the map is the gridded anomaly.
    spacing_m : float or None
        The grid's spacing, m (None without a grid).
    """

    html: str
    figures: dict
    gridded: bool
    spacing_m: float | None = None


#: The anomaly, its band, and the zero line.
ANOMALY_COLOR, BAND_COLOR, ZERO_COLOR = "#0072B2", "#56B4E9", "#666666"
#: Colour levels of the track coloured by ΔT (one path of points per level).
TRACK_LEVELS = 64


def _minutes(t: np.ndarray) -> tuple[np.ndarray, str]:
    """Time as minutes after the first sample, and the axis label naming that UTC time."""
    t = np.asarray(t, dtype="datetime64[ns]")
    ok = ~np.isnat(t)
    if not ok.any():
        return np.arange(t.size, dtype=float), "sample number (no time)"
    t0 = t[ok][0]
    x = (t - t0) / np.timedelta64(1, "s") / 60.0
    return np.where(ok, x, np.nan), f"minutes after {str(t0)[:16].replace('T', ' ')} UTC"


def fig_along_track(result) -> Figure:
    """ΔT along the track against time, with its ±1σ band (the calibration's, the variation's and the noise's).

    Parameters
    ----------
    result : AnomalyResult
        From :func:`seamag.survey.anomaly_along_track`.
    """
    u = unit_label(result.units)
    x, label = _minutes(result.t)
    step = max(1, result.n // TRACK_POINTS)
    xs, a, s = x[::step], result.anomaly[::step], result.sigma[::step]
    fig = Figure(FIG_WIDTH, 420.0)
    ax = fig.add_axes(110.0, 75.0, FIG_WIDTH - 110.0 - 30.0, 420.0 - 75.0 - 75.0)
    ax.band(xs, a - s, a + s, BAND_COLOR, alpha=0.45)
    ax.plot(xs, a, ANOMALY_COLOR, width=0.9 * PT, label="ΔT")
    ax.hline(0.0, ZERO_COLOR, width=0.8 * PT, dash="--")
    ax.xlabel = label
    ax.ylabel = f"anomaly ΔT ({u})"
    ax.title = f"ΔT = |B_cal| − F_IGRF − variation, {result.n} samples; median 1σ {sig(np.median(result.sigma))} {u}"
    legend = Legend([patch_entry("±1σ", BAND_COLOR, alpha=0.45), line_entry("ΔT", ANOMALY_COLOR, width=0.9 * PT)],
                    ax.left, 0.0, ncols=2)  # fmt: skip
    legend.top = ax.top - 0.08 * ax.height - legend.row_height - 8.0  # above the title
    ax.legend = legend
    return fig


def fig_track_map(track: Track, units: str = "nT") -> Figure:
    """The track coloured by ΔT on a diverging scale centred on zero (the map without the map extra)."""
    step = max(1, track.easting.size // TRACK_POINTS)
    e, n, a = track.easting[::step] / 1000.0, track.northing[::step] / 1000.0, track.anomaly[::step]
    finite = a[np.isfinite(a)]
    span = float(np.max(np.abs(finite))) if finite.size else 1.0
    span = span or 1.0
    width = 0.8 * FIG_WIDTH
    fig = Figure(width, 600.0)
    ax = fig.add_axes(110.0, 45.0, width - 110.0 - 140.0, 600.0 - 45.0 - 75.0)
    level = np.rint(np.clip((a + span) / (2 * span), 0.0, 1.0) * TRACK_LEVELS)
    colours = colormap("RdBu_r", np.arange(TRACK_LEVELS + 1) / TRACK_LEVELS)
    for k in np.unique(level[np.isfinite(level)]).astype(int):
        pick = level == k
        ax.scatter(e[pick], n[pick], colours[k], size=math.sqrt(6.0) * PT)
    # equal units east and north: the limits grow along the shorter side to the box's proportions
    ok = np.isfinite(e) & np.isfinite(n)
    if ok.any():
        (x0, x1), (y0, y1) = (float(e[ok].min()), float(e[ok].max())), (float(n[ok].min()), float(n[ok].max()))
        pad = 0.05 * max(x1 - x0, y1 - y0) or 0.5
        x0, x1, y0, y1 = x0 - pad, x1 + pad, y0 - pad, y1 + pad
        per_px = max((x1 - x0) / ax.width, (y1 - y0) / ax.height)
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        ax.xlim = (cx - per_px * ax.width / 2, cx + per_px * ax.width / 2)
        ax.ylim = (cy - per_px * ax.height / 2, cy + per_px * ax.height / 2)
    ax.xlabel = "easting (km)"
    ax.ylabel = "northing (km)"
    ax.title = "the track coloured by ΔT"
    fig.colorbar((ax.left + ax.width + 12.0, ax.top, 0.05 * ax.width, ax.height), -span, span, "RdBu_r",
                 f"anomaly ({unit_label(units)})")  # fmt: skip
    return fig


def map_spacing(track: Track, cells: int = MAP_CELLS) -> float:
    """A grid spacing, m: the longer side of the track's box over ``cells``, rounded up to 1, 2 or 5 × 10^k.

    Never finer than the median distance between consecutive samples.

    >>> t = Track(np.linspace(0.0, 800.0, 81), np.linspace(0.0, 750.0, 81), np.zeros(81))
    >>> map_spacing(t)  # 800 m / 40 cells (the samples are 14 m apart)
    20.0
    >>> map_spacing(Track(np.array([0.0, 800.0, 800.0]), np.array([0.0, 0.0, 750.0]), np.zeros(3)))
    1000.0
    """
    e, n = track.easting[np.isfinite(track.easting)], track.northing[np.isfinite(track.northing)]
    side = max(float(np.ptp(e)) if e.size else 0.0, float(np.ptp(n)) if n.size else 0.0)
    step = np.hypot(np.diff(track.easting), np.diff(track.northing))
    step = step[np.isfinite(step) & (step > 0)]
    raw = max(side / cells, float(np.median(step)) if step.size else 0.0, 1.0)
    k = math.floor(math.log10(raw))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10**k >= raw * (1 - 1e-9):
            return float(m * 10**k)
    return float(10 ** (k + 1))  # pragma: no cover - the loop ends at 10


def _verdict(done, calibration: str) -> str:
    """The calibration used: the trust rule's decision, its lines, and whether it fits this survey."""
    decision = assess(done.calibration).decision.value
    said = [tidy_numbers(s) for s in done.said]
    warnings = [tidy_numbers(w) for w in getattr(done, "warnings", ())]
    notes = [tidy_numbers(n) for n in getattr(done, "notes", ())]
    level = "ok" if not said and not warnings else "bad" if decision in ("reject", "refused") else "care"
    word = "accepted" if not said else decision
    body = (
        f'<span class="decision">{esc(word)}</span>'
        f"<p class=headline>Calibration <code>{esc(Path(calibration).name)}</code>: "
        + (
            "accepted by the trust rule (the decision <code>seamag calibrate</code> printed for it)."
            if not said
            else f"the trust rule's decision is &ldquo;{esc(decision)}&rdquo;: the anomaly is only as good as the "
            "correction."
        )
        + "</p>"
    )
    if said:
        body += '<ul id="said">' + "".join(f"<li>{esc(s)}</li>" for s in said) + "</ul>"
    if warnings:
        body += '<h3>Does it fit this survey?</h3><ul id="fit-warnings">' + "".join(
            f"<li>{esc(w)}</li>" for w in warnings
        ) + "</ul>"  # fmt: skip
    if notes:
        body += '<ul class="note" id="notes">' + "".join(f"<li>{esc(n)}</li>" for n in notes) + "</ul>"
    return f'<section id="verdict" class="verdict v-{level}" data-decision="{esc(word)}">{body}</section>'


def _known(x) -> bool:
    """Whether ``x`` is a finite number."""
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def _numbers(result) -> str:
    """The variation record used, the station's distance and the parts of the 1σ."""
    u = esc(unit_label(result.units))
    s = result.summary()
    rows: list[tuple[str, str]] = []
    var = s["variation"]
    if var is None:
        rows.append(("variation", "none given: the day's external variation is in the anomaly"))
    else:
        station = " ".join(x for x in (str(var.get("kind") or ""), str(var.get("station") or "")) if x)
        rows.append(("variation record", f"<code>{esc(var['file'])}</code> ({esc(station)})"))
        dist = var.get("distance_km")
        rows.append(
            ("station distance", f"{esc(sig(dist))} km (largest, to the survey)" if dist is not None else "not known")
        )  # fmt: skip
        rows.append(
            ("quiet level", f"{esc(sig(var.get('quiet_level'), 6))} nT: {esc(tidy_numbers(var.get('quiet') or ''))}")
        )
        if var.get("min") is not None:
            rows.append(
                ("variation over the survey", f"{esc(sig(var['min']))} to {esc(sig(var['max']))} nT")
            )  # fmt: skip
        rows.append(
            (
                "its 1σ at the vehicle",
                f"{esc(sig(var.get('std')))} nT ({esc(tidy_numbers(var.get('std_source') or ''))})",
            )
        )
    rows += [
        ("samples", str(s["n_samples"])),
        ("anomaly", f"{esc(sig(s['anomaly_min']))} to {esc(sig(s['anomaly_max']))} {u}, RMS "
                    f"{esc(sig(s['anomaly_rms']))} {u}"),
        ("median 1σ", f"{esc(sig(s['sigma_median']))} {u} (calibration {esc(sig(s['sigma_calibration_median']))}, "
                      f"variation {esc(sig(s['sigma_variation']))}, noise {esc(sig(s['sigma_noise']))} {u})"),
        ("common level", f"±{esc(sig(s['sigma_level']))} {u}: the calibration reference's 1σ, the same for every "
                         "sample (not in the 1σ)" if _known(s["sigma_level"]) else
                         "not known: the calibration records no 1σ of its reference (the same for every sample)"),
    ]  # fmt: skip
    return (
        '<dl class="numbers" id="numbers">'
        + "".join(f"<dt>{esc(k)}</dt><dd>{v}</dd>" for k, v in rows)
        + "</dl>"
        + "".join(f"<p class=note>{esc(tidy_numbers(n))}</p>" for n in s["notes"])
    )


def _checks(checks, places: int) -> str:
    """The survey-line checks: crossovers (summary and the largest), heading pairs, the per-heading table."""
    u = esc(unit_label(checks.units))
    d = checks.to_dict()
    x = d["crossovers"]
    head = (
        f"<p id=crossover-summary>{len(checks.line_heading)} lines; <b>{x['n']}</b> crossovers"
        + (f", RMS <b>{esc(sig(x['rms_before']))} {u}</b>" if x["rms_before"] is not None else "")
        + (
            f", after levelling <b>{esc(sig(x['rms_after_levelling']))} {u}</b>"
            if x["rms_after_levelling"] is not None
            else ""
        )
        + ".</p>"
    )
    out = [head]
    items = sorted(x["items"], key=lambda c: -abs(c["difference"]))[:LARGEST_CROSSOVERS]
    if items:
        rows = [
            [
                str(c["line_a"]),
                str(c["line_b"]),
                fixed(c["lat"], 6),
                fixed(c["lon"], 6),
                fixed(c["value_a"], places),
                fixed(c["value_b"], places),
                fixed(c["difference"], places),
                fixed(c["difference_levelled"], places),
            ]
            for c in items
        ]
        out.append(
            f"<h3>The largest crossover differences ({len(items)} of {x['n']})</h3>"
            + table(
                [
                    "line a",
                    "line b",
                    "lat (°)",
                    "lon (°)",
                    f"a ({u})",
                    f"b ({u})",
                    f"a − b ({u})",
                    f"after levelling ({u})",
                ],
                rows,
                left=2,
                cls="fixed",
                tid="crossovers",
                col_cls=["", "", "opt", "opt", "opt", "opt", "", ""],
            )  # fmt: skip
        )
    else:
        out.append("<p>No two lines cross at 30–150° to each other: no crossover differences.</p>")
    pairs = d["heading_pairs"]
    if pairs:
        rows = [
            [
                f"{p['line_a']} ({deg(p['heading_a'])}°) − {p['line_b']} ({deg(p['heading_b'])}°)",
                str(p["n"]),
                fixed(p["difference"], places),
                fixed(p["difference_std"] / math.sqrt(max(p["n"], 1)), places),
                fixed(p["difference_std"], places),
            ]
            for p in pairs
        ]
        out.append(
            "<h3>Heading error: the same ground on opposite headings</h3>"
            + table(
                ["lines (heading)", "samples", f"mean a − b ({u})", f"its 1σ ({u})", f"spread, 1σ ({u})"],
                rows,
                cls="fixed",
                tid="heading-error",
            )  # fmt: skip
        )
    else:
        out.append("<p>No two lines fly the same ground on opposite headings: no heading error measured.</p>")
    per = d["per_heading"]
    if per:
        rows = [
            [
                f"{deg(r['heading'])}°",
                str(r["lines"]),
                str(r["samples"]),
                fixed(r["level_offset"], places),
                fixed(r["crossover_rms"], places),
                fixed(r["noise_rms"], places),
            ]
            for r in per
        ]
        out.append(
            "<h3>Per heading</h3>"
            + table(
                [
                    "heading",
                    "lines",
                    "samples",
                    f"offset ({u})",
                    f"x-over RMS ({u})",
                    f"noise RMS ({u})",
                ],
                rows,
                cls="fixed",
                tid="per-heading",
            )  # fmt: skip
            + "<p class=note>Line courses to the nearest 45°; offset: the mean levelling offset of the heading's "
            "lines; x-over RMS: over the crossings that involve them; noise RMS: the along-line noise, the anomaly "
            "less its 15-sample running mean (a compensation report's figure of merit).</p>"
        )
    return "".join(out)


def _map(result, spacing: float | None) -> tuple[RenderedFigure, str, bool, float | None]:
    """The map figure, its caption, whether it is gridded, and the spacing."""
    track = Track.from_anomaly(result)
    u = unit_label(result.units)
    try:
        require_map_extra()
    except UsageError:
        fig = rendered("track-map", fig_track_map(track, result.units))
        return (
            fig,
            f"The track, each sample coloured by its anomaly ΔT ({esc(u)}), on a scale centred on zero.",
            False,
            None,
        )
    step = float(spacing) if spacing is not None else map_spacing(track)
    grid = grid_anomaly(track, step)
    fig = rendered("anomaly-map", fig_anomaly_map(grid, title=f"ΔT, block means on a {sig(step)} m grid"),
                  {"spacing_m": step})  # fmt: skip
    caption = (
        f"The anomaly gridded on {esc(sig(step))} m cells (each the inverse-variance weighted mean of its samples; "
        f"cells without a sample are empty), with the track over it; beside it, each cell's 1σ ({esc(u)}). "
        + (
            f"The common level ±{esc(sig(result.sigma_level))} {esc(u)} is not in it. "
            if _known(result.sigma_level)
            else ""
        )
        + "<code>seamag.survey.grid_anomaly</code> grids at another spacing or by spline."
    )
    return fig, caption, True, step


def survey_page(
    done,
    *,
    calibration: str,
    survey: str,
    title: str | None = None,
    created: str | None = None,
    spacing: float | None = None,
) -> SurveyPage:
    """The survey's page for what :func:`seamag.workflow.anomaly_file` computed.

    Parameters
    ----------
    done : AnomalyFile
        Its ``result``, ``checks``, ``calibration``, ``said``, ``warnings`` and ``notes``.
    calibration, survey : str
        The calibration file and the survey file, as named on the page.
    title : str, optional
        Default: "Magnetic anomaly — SURVEY".
    created : str, optional
        ISO 8601 UTC time stamp (default now).
    spacing : float, optional
        The map's grid spacing, m (default :func:`map_spacing`).

    Returns
    -------
    SurveyPage
    """
    result, checks = done.result, done.checks
    title = title or f"Magnetic anomaly — {Path(survey).name}"
    created = created or datetime.now(timezone.utc).isoformat(timespec="seconds")
    places = decimals(done.calibration)
    u = esc(unit_label(result.units))
    along = rendered("along-track", fig_along_track(result))
    map_fig, map_caption, gridded, step = _map(result, spacing)
    t = result.t[~np.isnat(result.t)]
    span = f"{str(t[0])[:19]} to {str(t[-1])[:19]} UTC" if t.size else "no time"
    meta = (
        f"survey <code>{esc(Path(survey).name)}</code> · calibration <code>{esc(Path(calibration).name)}</code> · "
        f"{result.n} samples · {esc(span)} · created <code class=stamp>{esc(created)}</code> UTC"
    )
    nav = (
        '<nav><a href="#verdict">Calibration</a><a href="#sec-along-track">Along the track</a>'
        '<a href="#sec-map">Map</a><a href="#sec-line-checks">Line checks</a></nav>'
    )
    fig1 = figure(
        along, 1,
        f"The total-field anomaly ΔT ({u}) along the track against time, with its ±1σ band (the calibration's "
        "covariance, the variation's 1σ at the vehicle and the noise, in quadrature); turns and transits included.",
        "The anomaly along the track with its 1 sigma band",
    )  # fmt: skip
    fig2 = figure(map_fig, 2, map_caption, "Map of the anomaly with the track")
    extra = "" if gridded else f"<p id=map-extra class=note>{esc(NEEDS_EXTRA)}</p>"
    html = (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f'<meta http-equiv="Content-Security-Policy" content="{CSP}">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f'<meta name="generator" content="seamag {esc(__version__)}">'
        f"<title>{esc(title)}</title><style>\n{page_css()}</style></head><body><main>"
        f"<header><h1>{esc(title)}</h1><p class=meta>{meta}</p></header>"
        f"{_verdict(done, calibration)}{nav}"
        f'<section id="sec-reference"><h2>The reference and the 1σ</h2>{_numbers(result)}</section>'
        f'<section id="sec-along-track"><h2>The anomaly along the track</h2>{fig1}</section>'
        f'<section id="sec-map"><h2>The map</h2>{extra}{fig2}</section>'
        f'<section id="sec-line-checks"><h2>Survey-line checks</h2>{_checks(checks, places)}</section>'
        f"<footer>Made by seamag <code>{esc(__version__)}</code> (<code>seamag anomaly --report</code>). This page is "
        "self-contained: figures are embedded, nothing is loaded from the network.</footer></main></body></html>\n"
    )
    figures = {along.key: along, map_fig.key: map_fig}
    return SurveyPage(html, figures, gridded, step)


def write_survey_page(
    path: str | os.PathLike,
    done,
    *,
    calibration: str,
    survey: str,
    title: str | None = None,
    spacing: float | None = None,
    overwrite: bool = False,
) -> Path:
    """Write the survey's page (:func:`survey_page`) atomically; never over a file unless ``overwrite``.

    Inside :func:`seamag.io.output_set` it lands with the command's other outputs, or none do.

    Returns
    -------
    pathlib.Path
    """
    target = check_writable(path, overwrite=overwrite)
    page = survey_page(done, calibration=calibration, survey=survey, title=title, spacing=spacing)
    with atomic_write(target, overwrite=overwrite) as fh:
        fh.write(page.html)
    return target
