"""The pieces every section of the report page is built from.

HTML escaping, tables that scroll inside their box, numbered figures, the method
swatch, number tidying for the estimators' own messages, and :class:`Page`, what
a section reads (the record, the verdicts, the figures and their numbering).
Cells and captions handed to :func:`table` and :func:`figure` are already-escaped
HTML; :func:`esc` escapes text.
"""

from __future__ import annotations

import base64
import html
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from ._analysis import MethodView, RecordView
from ._card import Verdict
from ._downloads import Download
from ._figure_context import RenderedFigure
from ._format import Numbers, deg, sig, sig_digits, unit_words
from ._palette import method_style
from ._scorecard import ScoreRow
from ._swing import SwingTable
from ._verdict import MethodVerdict

__all__ = [
    "esc",
    "tidy_numbers",
    "table",
    "img",
    "figure",
    "swatch",
    "level_class",
    "duration",
    "pm_deg",
    "Section",
    "Page",
]


def esc(x: object) -> str:
    """``x`` as text, HTML-escaped (quotes included, so it may stand in an attribute)."""
    return html.escape(str(x), quote=True)


_NUMBER = re.compile(r"(?<![\w.])(-?\d+(?:\.\d+)?)(?:e[-+]?\d+)?(?=(\s?(?:(?:nT|uT|µT|mG|gauss|G|deg|Hz)\b|%|°))?)")


def tidy_numbers(text: str) -> str:
    """Give every decimal number, and every number with a unit, at least two significant digits.

    The units are written as a reader expects them (:func:`~seamag.report._format.unit_words`).

    The calibration's own messages (written by the estimators) state settings such
    as ``scale 1 ± 0.05`` or ``shear 0 ± 2°``; on the page they read ``0.050`` and
    ``2.0°`` so that no number there has a single significant digit. Exact zeros,
    integers without a unit and numbers inside words are left alone. A field value in exponent
    notation is written in plain decimals, and gauss below 1 G in mG (:func:`unit_words`).

    >>> tidy_numbers("scale 1 ± 0.05, shear 0 ± 2°, 3 of 4 segments, 5 % of its radius, 2e+03 nT")
    'scale 1 ± 0.050, shear 0 ± 2.0°, 3 of 4 segments, 5.0 % of its radius, 2000 nT'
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

    return unit_words(_NUMBER.sub(fix, text))


def table(
    headers: Sequence[str],
    rows: Iterable[Sequence[str]],
    *,
    left: int = 1,
    cls: str = "",
    tid: str = "",
    col_cls: Sequence[str] | None = None,
    row_cls: Sequence[str] | None = None,
) -> str:
    """A table in a ``.wide`` box (it scrolls inside itself on a phone); cells are already-escaped HTML.

    ``col_cls``: a class per column (``opt``: hidden on a phone); ``row_cls``: a class per row.
    """

    def klass(i: int) -> str:
        names = []
        if i < left:
            names.append("l")
        if col_cls is not None and i < len(col_cls) and col_cls[i]:
            names.append(col_cls[i])
        return f' class="{" ".join(names)}"' if names else ""

    head = "".join(f"<th{klass(i)}>{h}</th>" for i, h in enumerate(headers))
    rows = list(rows)
    row_cls = list(row_cls or []) + [""] * (len(rows) - len(row_cls or []))
    body = [
        (f'<tr class="{rc}">' if rc else "<tr>") + "".join(f"<td{klass(i)}>{c}</td>" for i, c in enumerate(r)) + "</tr>"
        for r, rc in zip(rows, row_cls)
    ]
    attrs = (f' id="{tid}"' if tid else "") + (f' class="{cls}"' if cls else "")
    return f'<div class="wide"><table{attrs}><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table></div>'


#: The smallest figure text on a phone, CSS px (issue 23: the desktop PNG shrunk to 370 px had 4–5 px text).
PHONE_TEXT_PX = 9.0


def img(fig: RenderedFigure, alt: str) -> str:
    """The figure as inline ``<svg>`` (a scene), or its PNG as an ``<img>`` with a ``data:`` URI.

    Either carries ``id="img-<key>"``, its pixel size (the SVG's ``viewBox``) and ``alt`` text (the
    SVG's ``aria-label``). ``--phone-min`` (CSS px) is the narrowest the figure may be drawn on a
    phone so that its smallest text (``notes["min_font_px"]``) stays at :data:`PHONE_TEXT_PX`; the
    page's phone style gives the figure that minimum width inside a box that scrolls sideways on
    its own.
    """
    smallest = float(fig.notes.get("min_font_px") or 0.0)
    phone = math.ceil(fig.width_px * PHONE_TEXT_PX / smallest) if smallest > 0 else 0
    style = f' style="--phone-min: {min(phone, fig.width_px)}px"' if phone else ""
    if fig.svg is not None:
        attrs = f' id="img-{fig.key}" class="fig" role="img" aria-label="{esc(alt)}"{style}'
        return "<svg" + attrs + fig.svg[len("<svg") :]
    data = base64.b64encode(fig.png).decode("ascii")
    return (
        f'<img id="img-{fig.key}" src="data:image/png;base64,{data}" width="{fig.width_px}" '
        f'height="{fig.height_px}" alt="{esc(alt)}"{style}>'
    )


def figure(fig: RenderedFigure, number: int, caption: str, alt: str) -> str:
    """A numbered ``<figure>`` with its caption (``caption`` is already-escaped HTML)."""
    return (
        f'<figure id="fig-{fig.key}"><div class="fig-box">{img(fig, alt)}</div>'
        f"<figcaption><b>Figure {number}.</b> {caption}</figcaption></figure>"
    )


def swatch(label: str) -> str:
    """A short line in the method's colour and dash (:func:`~seamag.report._palette.method_style`)."""
    st = method_style(label)
    return f'<span class="swatch" style="border-top-color:{st.color};border-top-style:{st.css_dash}"></span>'


def level_class(level: str) -> str:
    """The CSS class of a verdict level: ``ok``, ``care`` → ``warn``, ``bad``."""
    return {"ok": "ok", "care": "warn", "bad": "bad"}.get(level, "")


def duration(seconds: float) -> str:
    """A duration in s, three significant digits, and as h:mm:ss."""
    s = int(round(seconds))
    return f"{sig(seconds, 3)} s ({s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d})"


def pm_deg(value: float, std: float) -> str:
    """An angle in degrees ± its standard deviation; ``—`` when not finite, no ± without a valid one."""
    if not math.isfinite(value):
        return "—"
    if not math.isfinite(std) or std <= 0:
        return deg(value)
    return Numbers("deg", 1.0).pm(value, std)


@dataclass(frozen=True)
class Section:
    """One ``<section>`` of the page, listed in the navigation.

    Attributes
    ----------
    sid : str
        Its id after ``sec-`` (the navigation's anchor).
    heading : str
        The ``<h2>`` text (escaped when placed).
    body : str
        The content, HTML.
    cls : str
        CSS class of the section (``downloads-section`` is hidden on paper).
    """

    sid: str
    heading: str
    body: str
    cls: str = ""

    def html(self) -> str:
        """The section element."""
        klass = f' class="{self.cls}"' if self.cls else ""
        return f'<section id="sec-{self.sid}"{klass}><h2>{esc(self.heading)}</h2>{self.body}</section>'


@dataclass
class Page:
    """What the sections read: the inputs of :func:`~seamag.report._html.build_html`.

    The sections are built in page order; :meth:`figure` numbers the figures as they are
    placed (Figure 1, 2, ... in the order they appear).
    """

    view: RecordView
    figures: dict[str, RenderedFigure]
    title: str
    input_info: dict
    created: str
    table_interval_s: float
    nums: Numbers
    verdicts: list[MethodVerdict]
    selected: int | None
    card: Verdict
    score: list[ScoreRow]
    downloads: list[Download]
    swing: SwingTable | None = None
    meta: dict = field(default_factory=dict)
    next_figure: int = 1

    @property
    def sel(self) -> MethodView | None:
        """The selected calibration on this record (None when none is)."""
        return self.view.methods[self.selected] if self.selected is not None else None

    @property
    def units(self) -> str:
        """The unit the page prints the record's numbers in (:attr:`Numbers.unit`: mG for gauss data), escaped."""
        return esc(self.nums.unit)

    def figure(self, fig: RenderedFigure, caption: str, alt: str) -> str:
        """:func:`figure` with the next figure number."""
        out = figure(fig, self.next_figure, caption, alt)
        self.next_figure += 1
        return out
