"""The report page: one self-contained HTML document (inline CSS, figures and downloads as data URIs, no JS).

A Content-Security-Policy meta tag forbids every outside resource, so a page that
loads at all loads without the network. Layout: the verdict card first, then the
quality scorecard and the downloads, then the evidence (methods, figures, the
swing table, Table 1, identifiability, parameters, provenance). Phone CSS keeps
the page within 390 px (wide tables scroll inside their box); print CSS pages it
for A4 or Letter with repeated table headers, rows never split, and Table 1
summarised (the full table is a download).
"""

from __future__ import annotations

import base64
import html
import math
import re
from collections.abc import Iterable, Sequence

import numpy as np

from .._version import __version__
from ._analysis import MethodView, RecordView, table1_sample, unique_weak_directions
from ._downloads import Download, parameter_block
from ._figures import RenderedFigure
from ._format import Numbers, deg, pct, pm, sig, sig_digits
from ._palette import method_style
from ._swing import SwingTable
from ._verdict import MethodVerdict, ScoreRow, Verdict

__all__ = ["build_html", "CSP", "tidy_numbers", "PRINT_TABLE1_ROWS"]

#: Nothing but inline styles and data-URI images may load.
CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"
#: Rows of Table 1 on paper (evenly spaced; the full table is the table1.csv download).
PRINT_TABLE1_ROWS = 24

CSS = """
:root { --fg:#1b1f24; --muted:#57606a; --line:#d0d7de; --bg2:#f6f8fa; --ok:#1a7f37; --warn:#9a6700;
        --bad:#cf222e; --okbg:#dafbe1; --warnbg:#fff8c5; --badbg:#ffebe9; }
* { box-sizing: border-box; }
html { -webkit-text-size-adjust: 100%; text-size-adjust: 100%; }
body { margin:0; color:var(--fg); background:#fff; font: 15px/1.5 system-ui, -apple-system, "Segoe UI",
       Roboto, "Noto Sans", "DejaVu Sans", Arial, sans-serif; }
main { max-width: 1100px; margin: 0 auto; padding: 24px 28px 48px; }
h1 { font-size: 26px; margin: 0 0 4px; line-height: 1.25; }
h2 { font-size: 20px; margin: 32px 0 8px; padding-top: 8px; border-top: 1px solid var(--line); }
h3 { font-size: 16px; margin: 18px 0 6px; }
p, li { overflow-wrap: anywhere; }
p { margin: 6px 0; }
.meta { color: var(--muted); margin: 2px 0 10px; }
dl.fields { display: grid; grid-template-columns: max-content 1fr; gap: 2px 14px; margin: 8px 0; }
dl.fields dt { color: var(--muted); } dl.fields dd { margin: 0; overflow-wrap: anywhere; }
nav { margin: 14px 0; font-size: 14px; display:flex; flex-wrap:wrap; gap: 4px 16px; }
nav a { color: #0969da; text-decoration: none; }
.verdict { border: 2px solid var(--line); border-radius: 10px; padding: 14px 18px; margin: 16px 0; }
.verdict.v-ok { border-color: var(--ok); background: var(--okbg); }
.verdict.v-care { border-color: var(--warn); background: var(--warnbg); }
.verdict.v-bad { border-color: var(--bad); background: var(--badbg); }
.decision { display:inline-block; font-weight: 700; letter-spacing: .04em; text-transform: uppercase;
            padding: 2px 10px; border-radius: 6px; color: #fff; font-size: 14px; }
.verdict.v-ok .decision { background: var(--ok); } .verdict.v-care .decision { background: var(--warn); }
.verdict.v-bad .decision { background: var(--bad); }
.headline { font-size: 18px; font-weight: 600; margin: 8px 0; }
.verdict h3 { margin: 12px 0 4px; font-size: 15px; }
dl.numbers { display:grid; grid-template-columns: minmax(0, 1fr) max-content; gap: 2px 16px; margin: 6px 0; }
dl.numbers dt { overflow-wrap: anywhere; } dl.numbers dd { margin:0; font-weight: 600; text-align: right; }
.ok { color: var(--ok); } .warn { color: var(--warn); } .bad { color: var(--bad); }
.rating { font-weight: 600; white-space: nowrap; }
figure { margin: 12px 0 20px; }
figure img { display:block; max-width:100%; height:auto; border:1px solid var(--line); }
figcaption { font-size:14px; color:var(--muted); margin-top:6px; }
.wide { max-width: 100%; overflow-x: auto; }
table { border-collapse: collapse; font-size: 14px; margin: 8px 0 14px; }
th, td { border: 1px solid var(--line); padding: 4px 9px; text-align: right; vertical-align: top; }
th { background: var(--bg2); font-weight: 600; }
td.l, th.l { text-align: left; }
td.sel { background: #eef6ff; }
table.mono td:not(.l) { font-family: ui-monospace, "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: 13px;
  white-space: nowrap; }
code, pre { font-family: ui-monospace, "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: 13px; }
code { overflow-wrap: anywhere; word-break: break-all; }
pre { background: var(--bg2); border: 1px solid var(--line); padding: 8px 10px; white-space: pre-wrap;
      overflow-wrap: anywhere; }
.scroll { max-height: 460px; overflow: auto; border: 1px solid var(--line); }
.scroll table { margin: 0; }
.scroll th { position: sticky; top: 0; }
.swatch { display:inline-block; width: 22px; height: 0; border-top: 3px solid; vertical-align: middle;
          margin-right: 5px; }
ul, ol { margin: 4px 0 10px; padding-left: 22px; }
.note { font-size: 14px; color: var(--muted); }
.print-only { display: none; }
ul.downloads { list-style: none; padding: 0; }
ul.downloads li { margin: 4px 0; }
ul.downloads a { font-weight: 600; color: #0969da; }
footer { margin-top: 40px; font-size: 13px; color: var(--muted); }
@media (max-width: 700px) {
  body { font-size: 15px; }
  main { padding: 12px 12px 32px; }
  h1 { font-size: 21px; } h2 { font-size: 18px; }
  .headline { font-size: 16px; }
  .verdict { padding: 10px 12px; }
  dl.numbers { grid-template-columns: 1fr; } dl.numbers dd { text-align: left; margin-bottom: 4px; }
  table { font-size: 13px; } th, td { padding: 3px 5px; }
  table.mono td:not(.l) { font-size: 12px; }
  .opt { display: none; }
}
@page { margin: 14mm 12mm; }
@media print {
  body { font-size: 10pt; line-height: 1.35; }
  main { max-width: none; padding: 0; }
  nav, .screen-only, .downloads-section { display: none !important; }
  .print-only { display: block; }
  table.print-only { display: table; }
  .wide, .scroll { overflow: visible; max-height: none; border: none; }
  table { font-size: 8pt; margin: 4px 0 8px; }
  th, td { padding: 2px 5px; }
  table.mono td:not(.l) { font-size: 7.5pt; }
  thead { display: table-header-group; }
  tr, figure, .verdict, pre, dl.numbers > *, li { break-inside: avoid; page-break-inside: avoid; }
  h2, h3 { break-after: avoid; page-break-after: avoid; }
  h2 { margin-top: 16px; }
  section { break-inside: auto; }
  .keep { break-inside: avoid; page-break-inside: avoid; }
  figure img { max-height: 120mm; width: auto; max-width: 100%; }
  figcaption { font-size: 8.5pt; }
  .nonsel { display: none; }
  .verdict { background: none !important; }
  .decision { background: none !important; border: 2px solid; }
  .verdict.v-ok .decision { color: var(--ok); } .verdict.v-care .decision { color: var(--warn); }
  .verdict.v-bad .decision { color: var(--bad); }
}
"""


def _e(x: object) -> str:
    return html.escape(str(x), quote=True)


_NUMBER = re.compile(r"(?<![\w.])(-?\d+(?:\.\d+)?)(?:e[-+]?\d+)?(?=(\s?(?:(?:nT|uT|µT|mG|gauss|G|deg|Hz)\b|%|°))?)")


def tidy_numbers(text: str) -> str:
    """Give every decimal number, and every number with a unit, at least two significant digits.

    The calibration's own messages (written by the estimators) state settings such
    as ``scale 1 ± 0.05`` or ``shear 0 ± 2°``; on the page they read ``0.050`` and
    ``2.0°`` so that no number there has a single significant digit. Exact zeros,
    integers without a unit and numbers inside words are left alone.

    >>> tidy_numbers("scale 1 ± 0.05, shear 0 ± 2°, 3 of 4 segments, 5 % of its radius, 2e+03 nT")
    'scale 1 ± 0.050, shear 0 ± 2.0°, 3 of 4 segments, 5.0 % of its radius, 2.0e+03 nT'
    """

    def fix(m: re.Match) -> str:
        num, unit = m.group(1), m.group(2)
        whole = m.group(0)
        if "e" in whole.lower():
            mantissa, _, exp = whole.lower().partition("e")
            return f"{mantissa}.0e{exp}" if "." not in mantissa and mantissa.strip("-0") else whole
        if "." not in num and not unit:
            return whole
        if sig_digits(num) >= 2 or not num.strip("-0."):
            return whole
        return (num + "0") if "." in num else (num + ".0")

    return _NUMBER.sub(fix, text)


def _table(
    headers: Sequence[str],
    rows: Iterable[Sequence[str]],
    *,
    left: int = 1,
    cls: str = "",
    tid: str = "",
    col_cls: Sequence[str] | None = None,
) -> str:
    """A table in a ``.wide`` box (it scrolls inside itself on a phone); cells are already-escaped HTML."""

    def klass(i: int) -> str:
        names = []
        if i < left:
            names.append("l")
        if col_cls is not None and i < len(col_cls) and col_cls[i]:
            names.append(col_cls[i])
        return f' class="{" ".join(names)}"' if names else ""

    head = "".join(f"<th{klass(i)}>{h}</th>" for i, h in enumerate(headers))
    body = ["<tr>" + "".join(f"<td{klass(i)}>{c}</td>" for i, c in enumerate(r)) + "</tr>" for r in rows]
    attrs = (f' id="{tid}"' if tid else "") + (f' class="{cls}"' if cls else "")
    return f'<div class="wide"><table{attrs}><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table></div>'


def _img(fig: RenderedFigure, alt: str) -> str:
    data = base64.b64encode(fig.png).decode("ascii")
    return (
        f'<img id="img-{fig.key}" src="data:image/png;base64,{data}" width="{fig.width_px}" '
        f'height="{fig.height_px}" alt="{_e(alt)}">'
    )


def _figure(fig: RenderedFigure, number: int, caption: str, alt: str) -> str:
    return (
        f'<figure id="fig-{fig.key}">{_img(fig, alt)}<figcaption><b>Figure {number}.</b> {caption}'
        "</figcaption></figure>"
    )


def _swatch(label: str) -> str:
    st = method_style(label)
    return f'<span class="swatch" style="border-top-color:{st.color};border-top-style:{st.css_dash}"></span>'


def _level_class(level: str) -> str:
    return {"ok": "ok", "care": "warn", "bad": "bad"}.get(level, "")


def _duration(seconds: float) -> str:
    s = int(round(seconds))
    return f"{sig(seconds, 3)} s ({s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d})"


# --- the card, the scorecard, the downloads ----------------------------------------------------
def _verdict_card(card: Verdict) -> str:
    parts = [
        f'<section id="verdict" class="verdict v-{card.level}" data-decision="{_e(card.decision)}" '
        f'data-selected="{_e(card.selected or "")}" data-state="{_e(card.state or "")}">',
        f'<span class="decision">{_e(card.decision)}</span>',
        f'<p class="headline">{_e(tidy_numbers(card.headline))}</p>',
    ]
    if card.numbers:
        parts.append(
            "<h3>The numbers that matter</h3><dl class=numbers>"
            + "".join(f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in card.numbers)
            + "</dl>"
        )
    if card.reasons:
        parts.append("<h3>Why</h3><ul>" + "".join(f"<li>{_e(tidy_numbers(r))}</li>" for r in card.reasons) + "</ul>")
    if card.next_steps:
        parts.append(
            "<h3>What to do next</h3><ol>"
            + "".join(f"<li>{_e(tidy_numbers(s))}</li>" for s in card.next_steps)
            + "</ol>"
        )
    if card.selected is not None:
        parts.append(
            f'<p class="why-selected"><b>Selected calibration: {_e(card.selected)}</b> (fit state '
            f"<code>{_e(card.state)}</code>). {_e(tidy_numbers(card.why_selected))}.</p>"
        )
    else:
        parts.append(f"<p>{_e(tidy_numbers(card.why_selected))}.</p>")
    if card.trust_problems:
        parts.append(
            "<p class=note>The trust rule (<code>--strict</code>) says: "
            + "; ".join(_e(tidy_numbers(p)) for p in card.trust_problems)
            + ".</p>"
        )
    elif card.selected is not None:
        parts.append("<p class=note>The trust rule (<code>--strict</code>) finds no problem.</p>")
    parts.append("</section>")
    return "".join(parts)


def _scorecard(rows: list[ScoreRow]) -> str:
    marks = {"good": ("ok", "✓ good"), "fair": ("warn", "! fair"), "poor": ("bad", "✗ poor"), "n/a": ("", "n/a")}
    body = []
    for r in rows:
        cls, word = marks.get(r.rating, ("", r.rating))
        body.append(
            [
                _e(r.item),
                _e(r.value),
                f'<span class="rating {cls}">{_e(word)}</span>',
                f'<span class="note">{_e(r.threshold)}</span>',
            ]
        )
    table = _table(
        ["check", "value", "rating", "thresholds"], body, left=4, tid="scorecard", col_cls=["", "", "", "opt"]
    )
    return f'<div class="keep">{table}</div>'


def _downloads(downloads: list[Download], block: str | None) -> str:
    items = []
    for d in downloads:
        items.append(
            f'<li><a download="{_e(d.filename)}" href="{_e(d.uri())}">{_e(d.filename)}</a> — {_e(d.description)} '
            f"({sig(d.size_bytes / 1000, 2)} kB)</li>"
        )
    out = '<ul class="downloads">' + "".join(items) + "</ul>"
    if block:
        out += (
            "<h3>Parameters to copy</h3><p class=note>W and h of the selected calibration in full precision "
            "(Python, NumPy and MATLAB read these lines).</p>"
            f'<pre id="parameter-block">{_e(block)}</pre>'
        )
    return out


# --- sections ----------------------------------------------------------------------------------
def _comparison(view: RecordView, verdicts: list[MethodVerdict], selected: int | None, nums: Numbers) -> str:
    u = _e(view.units)
    rows = []
    differs = False
    for k, (mv, v) in enumerate(zip(view.methods, verdicts)):
        fit = mv.cal.fit
        stored = mv.cal.metrics.get("rmse_after")
        if stored is not None and math.isfinite(mv.rmse) and abs(float(stored) - mv.rmse) > 0.01 * max(mv.rmse, 1e-300):
            differs = True
        name = _swatch(mv.label) + _e(mv.label)
        if k == selected:
            name += " <b>(selected)</b>"
        if mv.stitched:
            name += " <span class=note>(stitched)</span>"
        rows.append(
            [
                name,
                _e(mv.cal.mode),
                nums.error(mv.rmse),
                pct(view.reduction_pct(mv)),
                nums.error(mv.max_abs),
                nums.error(stored) if stored is not None else "—",
                _e(fit.get("nit", "—")),
                sig(fit.get("elapsed_s"), 2),
                f'<span class="{_level_class(v.level)}">{_e(v.words)}</span>',
            ]
        )
    headers = [
        "method",
        "mode",
        f"RMSE after ({u})",
        "reduction (%)",
        f"max |error| after ({u})",
        f"RMSE at fit ({u})",
        "iterations",
        "time (s)",
        "verdict",
    ]
    note = (
        f"<p class=note>Before calibration: RMSE {nums.error(view.rmse_raw)} {u}, max |error| "
        f"{nums.error(view.max_abs_raw)} {u}. Errors are |B| − F on this record, every sample. “RMSE at fit” is "
        "the value the calibration stored when it was fitted"
    )
    note += (
        ": it differs from this record's, so this record is not (only) the data the calibration was fitted on."
        if differs
        else "; it agrees with this record's."
    )
    note += (
        " The verdict uses the fit's state (converged, budget spent, iteration limit reached, stopped, failed, "
        "refused); a search that spent its budget above the optimum a converged method reached says so, and its ± "
        "is not shown as valid.</p>"
    )
    reasons = [
        f"<li><b>{_e(mv.label)}</b>: {_e(tidy_numbers('; '.join(v.reasons)))}</li>"
        for mv, v in zip(view.methods, verdicts)
        if v.reasons and v.level != "ok"
    ]
    more = "<ul>" + "".join(reasons) + "</ul>" if reasons else ""
    return (
        _table(headers, rows, left=2, tid="comparison", col_cls=["", "opt", "", "", "opt", "opt", "opt", "opt", "l"])
        + note
        + more
    )


def _convergence(view: RecordView, figures: dict[str, RenderedFigure], number: int) -> tuple[str, int]:
    omitted = []
    for mv in view.methods:
        n = len(mv.history.get("rmse") or ())
        if n < 2:
            why = "closed-form fit, one step" if n == 1 else "no per-iteration history recorded"
            omitted.append(f"{_e(mv.label)} ({why})")
    if "convergence" in figures:
        if figures["convergence"].notes.get("axis") == "evaluations":
            cap = (
                "RMSE of |B| − F to the reference against the cumulative number of candidate evaluations (left "
                "axis, the paper's Fig. 10 with evaluations in place of iterations: fair between methods whose "
                "iterations cost differently) and the same curve relative to the mean reference field (right axis, "
                "as the paper's Fig. 11: it is Fig. 10 divided by a constant, so one figure shows both). The first "
                "point is the starting population; a method run over several seeds is its median with the "
                "interquartile range as a band, over the median evaluation count; a method that records no "
                "evaluation counts (lm) is a dotted level at its final RMSE."
            )
            alt = "RMSE and relative error per candidate evaluation"
        else:
            cap = (
                "RMSE of |B| − F to the reference after each iteration (left axis, as the paper's Fig. 10) and the "
                "same curve relative to the mean reference field (right axis, as the paper's Fig. 11: it is Fig. 10 "
                "divided by a constant, so one figure shows both). Iteration 0 is the starting point; a method run "
                "over several seeds is its median with the interquartile range as a band."
            )
            alt = "RMSE and relative error per iteration"
        body = _figure(figures["convergence"], number, cap, alt)
        number += 1
    else:
        body = "<p>No method recorded a per-iteration history, so the paper's Figs. 10–11 have nothing to show.</p>"
    if omitted:
        body += "<p class=note>Not drawn: " + "; ".join(omitted) + ".</p>"
    return body, number


def _table1(view: RecordView, interval: float, nums: Numbers, downloads: bool) -> str:
    u = _e(view.units)
    sample, how = table1_sample(view, interval)
    varying = not view.reference_is_constant
    timed = bool(sample) and sample[0]["t_s"] is not None
    headers = ["position", "time (s)" if timed else "sample"]
    headers += [f"reference F ({u})"] if varying else []
    headers += [f"total before ({u})", f"|error| before ({u})"]
    headers += [f"{_swatch(mv.label)}|error| {_e(mv.label)} ({u})" for mv in view.methods]
    whole = interval == int(interval)

    def tcell(s) -> str:
        if s["t_s"] is None:
            return str(s["row"] - 1)
        t = s["t_s"]
        return str(int(round(t))) if whole and abs(t - round(t)) < 1e-6 else sig(t, 3)

    rows = []
    for s in sample:
        r = [str(s["position"]), tcell(s)]
        if varying:
            r.append(nums.value(s["reference"]))
        r += [nums.value(s["total_before"]), nums.error(s["abs_error_before"])]
        r += [nums.error(s[f"abs_error_{mv.label}"]) for mv in view.methods]
        rows.append(r)
    ref = "" if varying else f" Reference F = {nums.value(view.reference[0])} {u}."
    full = _table(headers, rows, left=0, tid="table1")
    printed = ""
    if len(rows) > PRINT_TABLE1_ROWS:
        pick = np.unique(np.linspace(0, len(rows) - 1, PRINT_TABLE1_ROWS).round().astype(int))
        printed = (
            f'<div class="print-only"><p>Printed: {len(pick)} of the {len(rows)} rows, evenly spaced'
            + (" (the full table is the table1.csv download in the HTML file)" if downloads else "")
            + f".</p>{_table(headers, [rows[i] for i in pick], left=0, tid='table1-print')}</div>"
        )
    else:
        printed = ""
    screen_cls = "screen-only" if printed else ""
    return (
        f"<p>Instantaneous samples {_e(tidy_numbers(how))}, as the paper's Table 1 ({len(sample)} rows).{ref} "
        f"The table scrolls on screen"
        + ("; on paper it is summarised." if printed else ".")
        + f'</p><div class="scroll {screen_cls}">{full}</div>{printed}'
    )


def _swing(sw: SwingTable, label: str, figures: dict[str, RenderedFigure], number: int) -> tuple[str, int]:
    rows = []
    for r in sw.rows():
        rows.append(
            [
                f"{int(round(r['heading'])):03d}",
                str(r["n"]),
                deg(r["before"]),
                deg(r["after"]) if r["after"] is not None else "—",
            ]
        )
    after_head = f"deviation after {_e(label)} (deg)" if sw.has_after else "after (deg)"
    table = _table(["heading (deg)", "samples", "deviation before (deg)", after_head], rows, left=0, tid="swing")
    coef_rows = []
    names = {
        "A": "constant",
        "B": "sin ψ (hard iron, fore–aft)",
        "C": "cos ψ (hard iron, athwartships)",
        "D": "sin 2ψ (soft iron)",
        "E": "cos 2ψ (soft iron)",
    }
    for i, k in enumerate("ABCDE"):
        b = sw.fit_before.coefficients[i] if sw.fit_before else math.nan
        bs = sw.fit_before.std[i] if sw.fit_before else math.nan
        a = sw.fit_after.coefficients[i] if sw.fit_after else math.nan
        as_ = sw.fit_after.std[i] if sw.fit_after else math.nan
        coef_rows.append([f"{k}", _e(names[k]), _pm_deg(b, bs), _pm_deg(a, as_) if sw.fit_after else "—"])
    coef_rows.append(
        [
            "max",
            "largest |deviation| of the fit over all headings",
            deg(sw.fit_before.max_abs) if sw.fit_before else "—",
            deg(sw.fit_after.max_abs) if sw.fit_after else "—",
        ]
    )
    coefs = _table(
        ["", "term", "before (deg)", f"after {_e(label)} (deg)"], coef_rows, left=2, tid="swing-coefficients"
    )
    body = ""
    if "heading-deviation" in figures:
        cap = (
            "Heading deviation (magnetic heading − the heading the magnetometer shows, positive east) against "
            f"magnetic heading, before and after {_e(label)}, with the five-term fit A + B sin ψ + C cos ψ + "
            f"D sin 2ψ + E cos 2ψ. Reference: {_e(sw.reference)}."
        )
        body += _figure(figures["heading-deviation"], number, cap, "Heading deviation against heading")
        number += 1
    body += (
        f"<h3>Compass swing table</h3><p>Mean deviation per {deg(15)}° of magnetic heading (samples within ±7.5°); "
        f"reference: {_e(sw.reference)}.</p>"
        + f'<div class="keep">{table}</div>'
        + "<h3>Deviation coefficients</h3><p>δ(ψ) = A + B sin ψ + C cos ψ + D sin 2ψ + E cos 2ψ, least squares over "
        "every sample, ± one standard deviation.</p>" + f'<div class="keep">{coefs}</div>'
    )
    return body, number


def _pm_deg(value: float, std: float) -> str:
    if not math.isfinite(value):
        return "—"
    if not math.isfinite(std) or std <= 0:
        return deg(value)
    return Numbers("deg", 1.0).pm(value, std)


def _identifiability(view: RecordView, verdicts: list[MethodVerdict]) -> str:
    weak = [unique_weak_directions(m.cal.identifiability.get("weak_directions") or []) for m in view.methods]
    common = [w for w in weak[0] if all(w in other for other in weak[1:])] if len(weak) > 1 else []
    out = []
    if common:
        out.append(
            "<p>Every method finds that the manoeuvre fixes only a combination of these parameters, not "
            "each one, so their individual values (and uncertainties) are not to be trusted:</p><ul>"
            + "".join(f"<li>{_e(tidy_numbers(w))}</li>" for w in common)
            + "</ul>"
        )
    for mv, wk, v in zip(view.methods, weak, verdicts):
        ident = mv.cal.identifiability or {}
        rank, npar = ident.get("rank"), ident.get("n_parameters")
        out.append(f'<h3>{_e(mv.label)} — <span class="{_level_class(v.level)}">{_e(v.words)}</span></h3><ul>')
        if rank is not None and npar is not None:
            if rank < npar:
                out.append(
                    f"<li>The manoeuvre determines only {rank} of the {npar} parameters; the other "
                    f"{npar - rank} can take any value without changing the fit.</li>"
                )
            else:
                cond = ident.get("condition_number")
                finite = isinstance(cond, (int, float)) and math.isfinite(cond)
                cond_text = (sig(cond, 3) if cond < 1000 else f"{float(cond):.1e}") if finite else "—"
                out.append(
                    f"<li>All {npar} parameters are constrained in principle (rank {rank} of {npar}); "
                    f"condition number {_e(cond_text)}.</li>"
                )
        own = [w for w in wk if w not in common]
        if own:
            out.append(
                "<li>Weakly determined (only a combination is fixed, not each one):<ul>"
                + "".join(f"<li>{_e(tidy_numbers(w))}</li>" for w in own)
                + "</ul></li>"
            )
        elif common:
            out.append("<li>Weakly determined: the combinations listed above.</li>")
        elif ident:
            out.append("<li>No weakly determined direction was found.</li>")
        else:
            out.append("<li>The calibration carries no identifiability analysis.</li>")
        if ident.get("attitude_extrapolation"):
            out.append(f"<li>{_e(tidy_numbers(str(ident['attitude_extrapolation'])))}.</li>")
        for w in mv.cal.warnings:
            if not w.startswith("weakly determined by this manoeuvre"):
                out.append(f'<li class="warn">{_e(tidy_numbers(w))}</li>')
        out.append("</ul>")
    return "".join(out)


def _weak_names(cal) -> set[str]:
    """Parameter symbols (``h_x``, ``R_yz``…) named in the weak directions."""
    names: set[str] = set()
    for text in cal.identifiability.get("weak_directions") or ():
        names.update(re.findall(r"\(([hRW]_[xyz]{1,2})\)", text))
    return names


def _term_rows(methods: list[MethodView], std_valid: list[bool], nums: Numbers) -> list[list[str]]:
    """Rows of the moving-field terms (``docs/moving_field.md``): state, temperature, lags, each ± 1σ.

    One row per component of each state coefficient ``cⱼ`` and temperature coefficient, then each
    state column's lag (estimated ± σ, given, or none; ``--state-lag``) and the magnetometer's lag
    (``--lag``). A method without a term prints ``—``; no rows when no method has such terms.
    """
    from ._moving import state_lags

    u = _e(nums.units)
    axes = "xyz"
    rows: list[list[str]] = []

    def cells(get) -> list[str]:
        out = []
        for k, m in enumerate(methods):
            got = get(m.cal)
            if got is None:
                out.append("—")
            else:
                value, std, text = got
                out.append(
                    _e(text if text is not None else nums.pm(value, std if std_valid[k] else None, dimensionless=True))
                )
        return out

    names: list[str] = []
    for m in methods:
        for name in (getattr(m.cal, "state", None) or {}).get("names") or []:
            if name not in names:
                names.append(name)

    def coefficient(name: str, i: int):
        def get(cal):
            block = getattr(cal, "state", None) or {}
            if name not in (block.get("names") or []):
                return None
            j = block["names"].index(name)
            std = (block.get("std") or [[None] * 3] * (j + 1))[j][i]
            return block["coefficients"][j][i], std, None

        return get

    for name in names:
        for i in range(3):
            rows.append(
                [f"state c<sub>{axes[i]}</sub> of {_e(name)}", f"{u} per column unit"] + cells(coefficient(name, i))
            )
    keys: list[str] = []
    for m in methods:
        for key in (getattr(m.cal, "temperature", None) or {}).get("coefficients") or {}:
            if key not in keys:
                keys.append(key)

    def drift(key: str, i: int):
        def get(cal):
            t = getattr(cal, "temperature", None) or {}
            if key not in (t.get("coefficients") or {}):
                return None
            return t["coefficients"][key][i], (t.get("std") or {}).get(key, [None] * 3)[i], None

        return get

    for key in keys:
        unit = next(
            (m.cal.temperature.get("units", {}).get(key) for m in methods if getattr(m.cal, "temperature", None)), ""
        )
        unit = (unit or "").replace("degC", "°C").replace("^2", "²")
        for i in range(3):
            rows.append(
                [f"temperature {_e(key.replace('_', ' '))} <sub>{axes[i]}</sub>", _e(unit)] + cells(drift(key, i))
            )
    if keys:
        rows.append(
            ["temperature reference T<sub>0</sub>", "°C"]
            + cells(
                lambda cal: (
                    (None, None, sig(cal.temperature["reference"], 3)) if getattr(cal, "temperature", None) else None
                )
            )
        )
    lag_names: list[str] = []
    for m in methods:
        for row in state_lags(m.cal):
            if row["name"] not in lag_names:
                lag_names.append(row["name"])

    def state_lag(name: str):
        def get(cal):
            row = next((r for r in state_lags(cal) if r["name"] == name), None)
            if row is None:
                return None
            if row["how"] == "none":
                return None, None, "0 (none)"
            if row["how"] == "given":
                return None, None, f"{sig(row['lag_s'], 3, whole_from=None)} (given)"
            text = pm(row["lag_s"], row["lag_std_s"])
            return None, None, text + ("" if row["resolvable"] else " (not resolvable)")

        return get

    for name in lag_names:
        rows.append([f"lag τ of {_e(name)} behind the magnetometer", "s"] + cells(state_lag(name)))

    def mag_lag(cal):
        lag = (cal.fit or {}).get("lag")
        if not lag:
            return None
        if lag.get("lag_std_s") is None:
            return None, None, f"{sig(lag['lag_s'], 3, whole_from=None)} (given)"
        return None, None, pm(lag["lag_s"], lag["lag_std_s"])

    if any((m.cal.fit or {}).get("lag") for m in methods):
        rows.append(["lag τ of the magnetometer behind the attitude", "s"] + cells(mag_lag))
    return rows


def _parameters(view: RecordView, verdicts: list[MethodVerdict], selected: int | None, nums: Numbers) -> str:
    methods = view.methods
    u = _e(view.units)
    headers = ["parameter", "unit"] + [f"{_swatch(m.label)}{_e(m.label)} ({_e(m.cal.mode)})" for m in methods]
    col_cls = ["", ""] + ["sel" if k == selected else "nonsel" for k in range(len(methods))]
    rows = []
    weak = [_weak_names(m.cal) for m in methods]

    def mark(text: str, k: int, *symbols: str) -> str:
        return f'<span class="warn">{text} *</span>' if any(s in weak[k] for s in symbols) else text

    def std_of(k: int, s):
        return s if verdicts[k].std_valid else None

    axes = "xyz"
    for i in range(3):
        cells = [
            mark(_e(nums.pm(m.cal.offset[i], std_of(k, m.cal.offset_std[i]))), k, f"h_{axes[i]}")
            for k, m in enumerate(methods)
        ]
        rows.append([f"offset h<sub>{axes[i]}</sub>", u] + cells)
    for i in range(3):
        for j in range(3):
            cells = []
            for k, m in enumerate(methods):
                w, ws = m.cal.matrix[i, j], m.cal.matrix_std[i, j]
                fixed = m.cal.mode != "vector" and i > j
                cells.append(
                    "0 (fixed)"
                    if fixed and w == 0
                    else mark(
                        _e(nums.pm(w, std_of(k, ws), dimensionless=True)),
                        k,
                        f"R_{axes[i]}{axes[j]}",
                        f"W_{axes[i]}{axes[j]}",
                    )
                )
            rows.append([f"W<sub>{axes[i]}{axes[j]}</sub>", "—"] + cells)
    terms = []
    for m in methods:
        try:
            terms.append(m.cal.terms())
        except (np.linalg.LinAlgError, ValueError, FloatingPointError):
            terms.append(None)
    greek = ("α", "β", "γ")
    for i in range(3):
        rows.append(
            [f"misalignment Δ{axes[i]} (eq. 2)", "deg"]
            + [
                "—" if t is None else (deg(t.misalignment_deg[i]) if m.cal.mode == "vector" else "not observable")
                for m, t in zip(methods, terms)
            ]
        )
    for i in range(3):
        rows.append(
            [f"non-orthogonality {greek[i]} (eq. 3)", "deg"]
            + ["—" if t is None else deg(t.nonorthogonality_deg[i]) for t in terms]
        )
    for i in range(3):
        rows.append(
            [f"scale factor s<sub>{axes[i].upper()}</sub> (eq. 6)", "—"]
            + ["—" if t is None else sig(t.scale[i], 6, whole_from=None) for t in terms]
        )
    rows.append(
        ["decomposition residual", "—"]
        + ["—" if t is None else ("0" if t.residual == 0 else f"{t.residual:.1e}") for t in terms]
    )
    moving = _term_rows(methods, [v.std_valid for v in verdicts], nums)
    rows += moving
    hidden = [m.label for m, v in zip(methods, verdicts) if not v.std_valid]
    notes = [
        "<p>Correction B<sub>cal</sub> = W·(B<sub>raw</sub> − h); ± is one standard deviation "
        "(linearised covariance at the solution), rounded to two significant digits; no ± where the estimator "
        "gives none"
        + (
            f" or where it is not valid ({_e(', '.join(hidden))}: not at a minimum, so a linearisation there means "
            "nothing)"
            if hidden
            else ""
        )
        + ". <span class=warn>*</span> marks parameters named in a weakly determined combination: their "
        "individual values and uncertainties are not to be trusted. The paper's terms come from "
        "A<sub>soft</sub> = W<sup>−1</sup> = C<sub>M</sub>·C<sub>NO</sub>·C<sub>SF</sub>. On paper only the "
        "selected calibration's column is printed.</p>"
    ]
    if moving:
        notes.append(
            "<p class=note>The field that moves (<code>docs/moving_field.md</code>): each state term c<sub>j</sub> "
            "is in sensor axes, data units per unit of its column u<sub>j</sub>, read at t + τ<sub>j</sub>; the "
            "temperature terms drift the offset and the scale about T<sub>0</sub>. Each lag is estimated ± 1σ (from "
            "the curvature of the fit's residual against it), given, or none, and “not resolvable” when the record "
            "cannot tell it (the moving-field figure draws the residual against each estimated lag).</p>"
        )
    if any(m.cal.mode != "vector" for m in methods):
        notes.append(
            "<p class=note>In scalar mode W is upper triangular and the misalignment is not "
            "observable: a rotation of the sensor axes (the Q of eq. 11) leaves magnitudes unchanged. "
            "Calibrate in vector mode (attitude and a reference vector) to estimate it.</p>"
        )
    return notes[0] + _table(headers, rows, left=2, cls="mono", tid="parameters", col_cls=col_cls) + "".join(notes[1:])


def _reference_words(view: RecordView, mv: MethodView | None, nums: Numbers) -> str:
    u = view.units
    ref = (mv.cal.reference if mv is not None else {}) or {}
    kind = ref.get("kind")
    if not view.reference_is_constant:
        text = (
            f"per-sample reference, mean {nums.value(view.reference.mean())} {u} "
            f"(range {nums.error(np.ptp(view.reference))} {u})"
        )
    else:
        text = f"{nums.value(view.reference[0])} {u}"
    if kind == "igrf":
        site = ref.get("site") or {}
        text += (
            f" — {ref.get('model', 'IGRF')} at {site.get('lat', '?')}°, {site.get('lon', '?')}°, "
            f"depth {sig(site.get('depth_m'), 3)} m on {ref.get('date', '?')}"
        )
    elif kind == "estimated":
        text += " — estimated by the calibration (no reference given: only the shape is corrected)"
    elif kind:
        text += f" — {kind}" + (f" ({ref['source']})" if ref.get("source") else "")
    return text


def _settings_text(settings: dict) -> str:
    """Settings as ``name=value`` code items (private keys and unset ones left out), as given to the method."""
    parts = []
    for k, v in (settings or {}).items():
        if str(k).startswith("_") or v is None:
            continue
        if isinstance(v, float):
            v = f"{v:g}"
        elif isinstance(v, (list, tuple)) and len(v) > 6:
            v = f"[{len(v)} values]"
        parts.append(f"<code>{_e(k)}={_e(v)}</code>")
    return ", ".join(parts) or "defaults"


def _provenance(
    view: RecordView, input_info: dict, created: str, title: str, meta: dict, selected: MethodView | None, nums: Numbers
) -> str:
    rows = [["report title", _e(title)]]
    for k, v in meta.items():
        rows.append([_e(k), _e(v)])
    name = input_info.get("name")
    rows.append(["input file", _e(name) if name else "— (arrays given directly)"])
    if input_info.get("path") and input_info.get("path") != name:
        rows.append(["input path", f"<code>{_e(input_info['path'])}</code>"])
    sha = input_info.get("sha256")
    rows.append(["input sha256", f"<code>{_e(sha)}</code>" if sha else "— (not read from a file)"])
    if input_info.get("rows") is not None:
        rows.append(["data rows read", _e(input_info["rows"])])
    rows.append(["samples used", str(view.n)])
    if input_info.get("dropped_rows"):
        rows.append(["rows dropped", _e(len(input_info["dropped_rows"]))])
    if view.has_time:
        span = float(view.t[-1] - view.t[0])
        rows.append(["time span", _duration(span)])
        if span > 0:
            rows.append(["mean sample rate", f"{sig((view.n - 1) / span, 3)} Hz"])
    if input_info.get("start"):
        rows.append(
            ["first / last sample", f"<code>{_e(input_info['start'])} / {_e(input_info.get('end', '?'))}</code>"]
        )
    rows.append(["reference field", _e(_reference_words(view, selected, nums))])
    for mv in view.methods:
        prov = mv.cal.provenance or {}
        fitted = (prov.get("input") or {}) if isinstance(prov.get("input"), dict) else {}
        bits = []
        if fitted.get("name"):
            bits.append(f"fitted on {_e(fitted['name'])}")
        fsha = fitted.get("sha256")
        if fsha and sha and fsha != sha:
            bits.append("<b>a different file than this report's input</b> (sha256 differs)")
        elif fsha and fsha == sha:
            bits.append("the same file as this report's input")
        cmd = prov.get("command")
        saved = prov.get("saved_as") or mv.cal.fit.get("saved_as")
        made = f"created <code>{_e(prov['created'])}</code>" if prov.get("created") else "created in this run"
        made += f" with seamag <code>{_e(prov['seamag_version'])}</code>" if prov.get("seamag_version") else ""
        if saved:
            made += f"; saved as <code>{_e(saved)}</code>"
        text = "; ".join(bits)
        rows.append(
            [
                f"calibration {_e(mv.label)}",
                (text + "<br>" if text else "")
                + f"settings: {_settings_text(prov.get('settings') or {})}"
                + (f"<br>command <code>{_e(cmd)}</code>" if cmd else "")
                + f"<br>{made}",
            ]
        )
    rows.append(["report created (UTC)", f"<code>{_e(created)}</code>"])
    rows.append(["report made by", f"seamag <code>{_e(__version__)}</code>"])
    return _table(["item", "value"], rows, left=2, tid="provenance")


# --- the page ----------------------------------------------------------------------------------
def build_html(
    view: RecordView,
    figures: dict[str, RenderedFigure],
    *,
    title: str,
    input_info: dict,
    created: str,
    table_interval_s: float,
    nums: Numbers,
    verdicts: list[MethodVerdict],
    selected: int | None,
    card: Verdict,
    score: list[ScoreRow],
    downloads: list[Download],
    swing: SwingTable | None = None,
    meta: dict | None = None,
) -> str:
    """The whole page as one string.

    Parameters
    ----------
    view : RecordView
        The record and the calibrations applied to it.
    figures : dict of RenderedFigure
        From :func:`~seamag.report._figures.render_figures`.
    title : str
        Page title.
    input_info : dict
        ``name``, ``path``, ``sha256``, ``rows``, ``dropped_rows``, ``start``, ``end`` (any may be missing).
    created : str
        Creation time, ISO 8601 UTC.
    table_interval_s : float
        Spacing of the Table-1 samples, s of record time.
    nums : Numbers
        Number formatting of the record.
    verdicts, selected, card, score
        From :mod:`seamag.report._verdict`.
    downloads : list of Download
        Files offered on the page.
    swing : SwingTable, optional
        The compass swing table.
    meta : dict, optional
        Metadata fields (vehicle, sensor, dive, operator …), shown under the title.

    Returns
    -------
    str
        The HTML document.
    """
    meta = dict(meta or {})
    u = _e(view.units)
    n = 1
    sections = []
    sel = view.methods[selected] if selected is not None else None

    def add(sid: str, heading: str, body: str, cls: str = "") -> None:
        klass = f' class="{cls}"' if cls else ""
        sections.append((sid, heading, f'<section id="sec-{sid}"{klass}><h2>{_e(heading)}</h2>{body}</section>'))

    add("scorecard", "Quality scorecard", _scorecard(score))
    if downloads:
        add("downloads", "Downloads", _downloads(downloads, parameter_block(sel) if sel else None), "downloads-section")
    add("comparison", "Methods compared", _comparison(view, verdicts, selected, nums))
    fig = figures["total-field"]
    cap = (
        "Total field |B| over the record (as the paper's Figs. 5–9): the raw readings on their own scale, then each "
        "method on one shared scale about the reference field (dashed), set by the selected calibration; a method "
        "off that scale is clipped and its title says so. Drawn from the min/max per "
        f"{max(1, view.n // 900)}-sample bucket, so spikes show; the numbers in the titles use every sample ({u})."
    )
    add("total-field", "Total field before and after", _figure(fig, n, cap, "Total field before and after calibration"))
    n += 1
    body, n = _convergence(view, figures, n)
    per = (
        "candidate evaluation"
        if figures.get("convergence") and figures["convergence"].notes.get("axis") == "evaluations"
        else "iteration"
    )
    add("convergence", f"Convergence per {per}", body)
    fig = figures["residual-heading"]
    clipped = fig.notes.get("clipped") or []
    cap = (
        "Residual |B| − F against heading, before (top) and after (bottom) calibration. After calibration every "
        "method's mean per 10° of heading shares one scale, set by the selected calibration's samples"
        + (f" ({_e(', '.join(clipped))} clipped: off that scale)" if clipped else "")
        + (f"; the dots are the {_e(sel.label)} samples" if sel else "")
        + " (up to 4000, evenly spaced). A residual that still follows heading after calibration points at "
        f"heading-dependent (vehicle) fields the model does not hold. Heading: {_e(fig.notes['source'])}."
    )
    add("heading", "Residual against heading", _figure(fig, n, cap, "Residual against heading"))
    n += 1
    if swing is not None and sel is not None:
        body, n = _swing(swing, sel.label, figures, n)
        add("swing", "Heading deviation and compass swing", body)
    if "residual-histogram" in figures:
        fig = figures["residual-histogram"]
        noise = fig.notes.get("noise")
        cap = (
            f"Distribution of |B| − F after {_e(sel.label)} over every sample"
            + (
                f", against a Gaussian of the stated noise σ = {nums.error(noise)} {u} "
                f"({_e(fig.notes.get('noise_source'))})"
                if noise
                else ""
            )
            + ". A wider histogram than the Gaussian, or tails, point at a misfit or at spikes."
        )
        add("histogram", "Residual distribution", _figure(fig, n, cap, "Residual histogram"))
        n += 1
    cap = (
        "Raw readings (grey)"
        + (f" and the {_e(sel.label)} corrected readings" if sel else "")
        + " projected onto the sensor's xy, xz and yz planes, with the reference sphere's outline (dashed). A "
        "projection fills the disc: a corrected reading lies on the circle only when the field lies in that plane, "
        "and inside it otherwise; the raw readings' offset and stretch show as a shifted, squashed cloud. How much "
        "of each disc the points reach shows how much of the sphere the manoeuvre visited."
    )
    add(
        "sphere",
        "Readings against the reference sphere",
        _figure(figures["sphere"], n, cap, "Readings against the sphere"),
    )
    n += 1
    fig = figures["coverage"]
    nt = fig.notes
    cap = (
        f"Direction of the field in the sensor frame ({_e(nt['source'])}) on equal-area Mollweide maps of 72 "
        "cells of equal area: 12 azimuth sectors of 30° (atan2(y, x)) by 6 elevation bands of equal width in "
        "sin(elevation) (elevation asin(z/|B|), +z down), the cells of the live acquisition view. Top: samples per "
        f"cell; {nt['covered']} of {nt['cells']} cells hold at least one ({pct(nt['percent'])} %). Bottom: the mean "
        "|B| − F after calibration per cell (grey: no sample), the residual on the sphere"
        + (f"; the largest cell mean is {nums.error(nt['worst_cell'])} {u}" if nt.get("worst_cell") is not None else "")
        + "."
    )
    verdict = (
        "<p>The manoeuvre reached only a narrow band of directions: the parameters along the "
        "unexplored directions are weakly determined (see Identifiability). Tilting or tumbling the "
        "sensor would fix them.</p>"
        if nt["percent"] < 50
        else "<p>The manoeuvre reached a wide range of directions.</p>"
    )
    add("coverage", "Attitude coverage", _figure(fig, n, cap, "Attitude coverage map") + verdict)
    n += 1
    if "moving-field" in figures:
        from ._moving import moving_caption

        cap = _e(moving_caption(view))
        add(
            "moving", "The field that moves", _figure(figures["moving-field"], n, cap, "Residual against state and lag")
        )
        n += 1
    add("table1", "Sampled errors (Table 1)", _table1(view, table_interval_s, nums, bool(downloads)))
    add("identifiability", "Identifiability and warnings", _identifiability(view, verdicts))
    add("parameters", "Parameters and uncertainties", _parameters(view, verdicts, selected, nums))
    add("provenance", "Provenance", _provenance(view, input_info, created, title, meta, sel, nums))
    nav = (
        '<nav><a href="#verdict">Verdict</a>'
        + "".join(f'<a href="#sec-{sid}">{_e(h)}</a>' for sid, h, _ in sections)
        + "</nav>"
    )
    line = [f"{view.n} samples"]
    if input_info.get("name"):
        line.insert(0, f"input {_e(input_info['name'])}")
    if view.has_time:
        line.append(f"{sig(float(view.t[-1] - view.t[0]), 3)} s of record")
    line.append(f"methods: {', '.join(_e(m.label) for m in view.methods)}")
    line.append(f"created <code>{_e(created)}</code> UTC")
    fields = ""
    if meta:
        fields = (
            '<dl class="fields" id="meta">'
            + "".join(f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in meta.items())
            + "</dl>"
        )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f'<meta http-equiv="Content-Security-Policy" content="{CSP}">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f'<meta name="generator" content="seamag {_e(__version__)}">'
        f"<title>{_e(title)}</title><style>{CSS}</style></head><body><main>"
        f"<header><h1>{_e(title)}</h1>{fields}<p class=meta>{' · '.join(line)}</p></header>"
        f"{_verdict_card(card)}{nav}"
        + "".join(s for _, _, s in sections)
        + f"<footer>Made by seamag <code>{_e(__version__)}</code>. This page is self-contained: figures and downloads "
        "are embedded, nothing is loaded from the network.</footer></main></body></html>\n"
    )
