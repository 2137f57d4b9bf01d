"""A recorded figure (:mod:`seamag.report._plot`) written as SVG text: the page's figures.

Text stays text (``<text>`` in the page's font stack, sized in px of the figure), lines are
``<path>`` with coordinates rounded to 0.1 px, scatter points one path of zero-length round-capped
strokes, and each axes' data is clipped to its box (a ``clipPath`` named after the figure, so that
ids are unique on the page). The same scene gives the same bytes: no time, no random ids.

Ticks point outward (3.5 pt, as matplotlib's), labels sit 3.5 pt beyond them; the y label's distance
from the axis follows the longest tick label (estimated, :func:`seamag.report._plot.text_width`).
"""

from __future__ import annotations

import math
from html import escape

import numpy as np

from ._plot import (
    FONT_FAMILY,
    TEXT,
    Axes,
    Band,
    Entry,
    ErrorBars,
    Figure,
    Legend,
    Line,
    Note,
    Points,
    Rects,
    Rule,
    Span,
    text_width,
)

__all__ = ["svg_document", "marker_path"]

#: Tick length and the gap to its label, px (3.5 pt at 100 dpi).
TICK = 4.9
#: The axes' frame and the ticks, px.
FRAME_WIDTH = 1.1
#: matplotlib's grid: colour, width and opacity.
GRID = ("#b0b0b0", 1.1, 0.35)


def _n(v: float) -> str:
    """A coordinate rounded to 0.1 px (``12.0`` as ``12``)."""
    s = f"{v:.1f}"
    if s.endswith(".0"):
        s = s[:-2]
    return "0" if s == "-0" else s


def _attr_text(text: str) -> str:
    return escape(text, quote=True)


def _segments(x: np.ndarray, y: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The runs of finite points (a NaN breaks a line)."""
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.all():
        return [(x, y)]
    return [(x[i], y[i]) for i in _runs(ok)]


def _path_d(px: np.ndarray, py: np.ndarray, close: bool = False) -> str:
    """``M x y L x y …`` through the points, 0.1 px (one C-level format of the whole path)."""
    flat = np.round(np.column_stack([px, py]), 1).ravel().tolist()
    n = len(flat) // 2
    return ("M%.1f %.1f" + ("L" if n > 1 else "") + " ".join(["%.1f %.1f"] * (n - 1))) % tuple(flat) + (
        "Z" if close else ""
    )


def _dash_attr(dash, width: float) -> str:
    if not dash:
        return ""
    return f' stroke-dasharray="{",".join(_n(max(0.1, d * width)) for d in dash)}"'


def _polygon(n: int, r: float, rot: float = 0.0, inner: float | None = None) -> np.ndarray:
    k = n * (2 if inner else 1)
    a = rot + np.arange(k) * 2 * math.pi / k
    rad = np.full(k, r) if inner is None else np.where(np.arange(k) % 2 == 0, r, inner * r)
    return np.column_stack([rad * np.sin(a), -rad * np.cos(a)])


def _cross(r: float, t: float, rot: float) -> np.ndarray:
    pts = np.array([[-t, -r], [t, -r], [t, -t], [r, -t], [r, t], [t, t], [t, r], [-t, r], [-t, t], [-r, t],
                    [-r, -t], [-t, -t]])  # fmt: skip
    c, s = math.cos(rot), math.sin(rot)
    return pts @ np.array([[c, s], [-s, c]])


def marker_path(marker: str, x: float, y: float, size: float) -> str:
    """The SVG path of one marker (matplotlib's letters: ``o s D ^ v < P X * h p``) centred at ``(x, y)``."""
    r = size / 2.0
    if marker == "o":
        return f"M{_n(x - r)} {_n(y)}a{_n(r)} {_n(r)} 0 1 0 {_n(2 * r)} 0a{_n(r)} {_n(r)} 0 1 0 {_n(-2 * r)} 0Z"
    shapes = {
        "s": lambda: _polygon(4, r * 1.25, math.pi / 4),
        "D": lambda: _polygon(4, r * 1.1) * [0.8, 1.0],
        "^": lambda: _polygon(3, r * 1.15),
        "v": lambda: _polygon(3, r * 1.15, math.pi),
        "<": lambda: _polygon(3, r * 1.15, -math.pi / 2),
        ">": lambda: _polygon(3, r * 1.15, math.pi / 2),
        "P": lambda: _cross(r * 1.1, r * 0.38, 0.0),
        "X": lambda: _cross(r * 1.2, r * 0.32, math.pi / 4),
        "*": lambda: _polygon(5, r * 1.3, 0.0, 0.45),
        "h": lambda: _polygon(6, r * 1.1),
        "p": lambda: _polygon(5, r * 1.1),
    }
    pts = shapes.get(marker, shapes["s"])() + [x, y]
    return _path_d(pts[:, 0], pts[:, 1], close=True)


def _text(x: float, y: float, text: str, size: float, *, anchor: str = "start", color: str = "black",
          rotate: float = 0.0) -> str:  # fmt: skip
    """One ``<text>``; ``rotate`` degrees counter-clockwise about its anchor (90: a y label)."""
    fill = "" if color in ("black", "#000000") else f' fill="{color}"'
    anc = "" if anchor == "start" else f' text-anchor="{anchor}"'
    rot = f' transform="rotate({_n(-rotate)} {_n(x)} {_n(y)})"' if rotate else ""
    return f'<text x="{_n(x)}" y="{_n(y)}" font-size="{size:g}"{anc}{fill}{rot}>{escape(text, quote=False)}</text>'


def _line_svg(ax: Axes, it: Line) -> list[str]:
    out = []
    px, py = ax.to_px("x", it.x), ax.to_px("y", it.y)
    op = f' stroke-opacity="{it.alpha:g}"' if it.alpha < 1 else ""
    for sx, sy in _segments(px, py):
        if sx.size >= 2:
            out.append(
                f'<path d="{_path_d(sx, sy)}" fill="none" stroke="{it.color}" stroke-width="{it.width:g}"'
                f'{_dash_attr(it.dash, it.width)}{op} stroke-linejoin="round" stroke-linecap="{it.cap}"/>'
            )
    if it.marker:
        every = max(1, int(it.markevery))
        ok = np.isfinite(px) & np.isfinite(py)
        edge = it.marker_edge or it.color
        sel = [i for i in range(0, px.size, every) if ok[i]]
        marks = "".join(marker_path(it.marker, px[i], py[i], it.marker_size) for i in sel)
        if marks:
            out.append(f'<path d="{marks}" fill="{it.color}" stroke="{edge}" stroke-width="1"{op}/>')
    return out


def _points_svg(ax: Axes, it: Points) -> list[str]:
    px, py = ax.to_px("x", it.x), ax.to_px("y", it.y)
    ok = np.isfinite(px) & np.isfinite(py)
    coords = np.round(np.column_stack([px[ok], py[ok]]), 1)
    if not coords.size:
        return []
    d = ("M%.1f %.1fh0" * len(coords)) % tuple(coords.ravel().tolist())
    op = f' stroke-opacity="{it.alpha:g}"' if it.alpha < 1 else ""
    return [f'<path d="{d}" stroke="{it.color}" stroke-width="{it.size:g}" stroke-linecap="round"{op}/>']


def _runs(ok: np.ndarray) -> list[np.ndarray]:
    """Index runs where ``ok`` holds."""
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > 1)
    starts = np.concatenate([idx[:1], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], idx[-1:]]) + 1
    return [np.arange(a, b) for a, b in zip(starts, ends)]


def _errorbars_svg(ax: Axes, it: ErrorBars) -> list[str]:
    px, py = ax.to_px("x", it.x), ax.to_px("y", it.y)
    lo, hi = ax.to_px("y", it.y - it.err), ax.to_px("y", it.y + it.err)
    bars, marks = [], []
    for x, y, a, b in zip(px, py, lo, hi):
        if not (math.isfinite(x) and math.isfinite(y)):
            continue
        if math.isfinite(a) and math.isfinite(b) and abs(b - a) > 0:
            w = _n(2 * it.cap)
            bars.append(f"M{_n(x)} {_n(a)}V{_n(b)}M{_n(x - it.cap)} {_n(a)}h{w}M{_n(x - it.cap)} {_n(b)}h{w}")
        marks.append(marker_path(it.marker, x, y, it.marker_size))
    out = []
    if bars:
        out.append(f'<path d="{"".join(bars)}" fill="none" stroke="{it.color}" stroke-width="{it.width:g}"/>')
    if marks:
        out.append(f'<path d="{"".join(marks)}" fill="{it.color}"/>')
    return out


def _band_svg(ax: Axes, it: Band) -> list[str]:
    px, lo, hi = ax.to_px("x", it.x), ax.to_px("y", it.lo), ax.to_px("y", it.hi)
    parts = []
    for idx in _runs(np.isfinite(px) & np.isfinite(lo) & np.isfinite(hi)):
        xs = np.concatenate([px[idx], px[idx][::-1]])
        ys = np.concatenate([hi[idx], lo[idx][::-1]])
        parts.append(_path_d(xs, ys, close=True))
    if not parts:
        return []
    return [f'<path d="{"".join(parts)}" fill="{it.color}" fill-opacity="{it.alpha:g}" stroke="none"/>']


def _rects_svg(ax: Axes, it: Rects) -> list[str]:
    x0, x1 = ax.to_px("x", it.x0), ax.to_px("x", it.x1)
    y0, y1 = ax.to_px("y", it.y0), ax.to_px("y", it.y1)
    edge = f' stroke="{it.edge}" stroke-width="{it.edge_width:g}"' if it.edge else ""
    op = f' fill-opacity="{it.alpha:g}"' if it.alpha < 1 else ""
    out = [f"<g{edge}{op}>"]
    for a, b, c, d, colour in zip(x0, x1, y0, y1, it.colors):
        if not all(map(math.isfinite, (a, b, c, d))):
            continue
        left, top = min(a, b), min(c, d)
        out.append(
            f'<rect x="{_n(left)}" y="{_n(top)}" width="{_n(abs(b - a))}" height="{_n(abs(d - c))}" fill="{colour}"/>'
        )
    out.append("</g>")
    return out


def _rule_svg(ax: Axes, it: Rule) -> str:
    if it.axis == "y":
        y = float(ax.to_px("y", it.value))
        x0, x1, y0, y1 = ax.left, ax.left + ax.width, y, y
    else:
        x = float(ax.to_px("x", it.value))
        x0, x1, y0, y1 = x, x, ax.top, ax.top + ax.height
    if not all(map(math.isfinite, (x0, x1, y0, y1))):
        return ""
    return (
        f'<path d="M{_n(x0)} {_n(y0)}L{_n(x1)} {_n(y1)}" stroke="{it.color}" stroke-width="{it.width:g}"'
        f"{_dash_attr(it.dash, it.width)}/>"
    )


def _span_svg(ax: Axes, it: Span) -> str:
    if it.axis == "x":
        a, b = sorted(float(v) for v in ax.to_px("x", [it.lo, it.hi]))
        x, y, w, h = a, ax.top, b - a, ax.height
    else:
        a, b = sorted(float(v) for v in ax.to_px("y", [it.lo, it.hi]))
        x, y, w, h = ax.left, a, ax.width, b - a
    return (
        f'<rect x="{_n(x)}" y="{_n(y)}" width="{_n(w)}" height="{_n(h)}" fill="{it.color}" '
        f'fill-opacity="{it.alpha:g}"/>'
    )


def _note_svg(ax: Axes | None, it: Note, fig: Figure) -> str:
    if it.coords == "data" and ax is not None:
        x, y = float(ax.to_px("x", it.x)), float(ax.to_px("y", it.y))
    elif it.coords == "axes" and ax is not None:
        x, y = ax.left + it.x * ax.width, ax.top + (1 - it.y) * ax.height
    else:
        x, y = it.x, it.y
    return _text(x, y, it.text, it.size, anchor=it.anchor, color=it.color)


def _legend_svg(lg: Legend) -> list[str]:
    out = []
    swatch = 2.0 * lg.size
    for e, x, y in lg.places():
        out.extend(_swatch(e, x, y, swatch))
        out.append(_text(x + swatch + 8.0, y + 0.35 * lg.size, e.label, lg.size))
    return out


def _swatch(e: Entry, x: float, y: float, length: float) -> list[str]:
    op = f' stroke-opacity="{e.alpha:g}"' if e.alpha < 1 else ""
    if e.kind == "patch":
        h = 0.7 * length / 2
        return [
            f'<rect x="{_n(x)}" y="{_n(y - h / 2)}" width="{_n(length)}" height="{_n(h)}" fill="{e.color}" '
            f'fill-opacity="{e.alpha:g}"/>'
        ]
    out = []
    if e.kind == "line":
        out.append(
            f'<path d="M{_n(x)} {_n(y)}H{_n(x + length)}" stroke="{e.color}" stroke-width="{e.width:g}"'
            f"{_dash_attr(e.dash, e.width)}{op}/>"
        )
    if e.marker:
        fop = f' fill-opacity="{e.alpha:g}"' if e.alpha < 1 else ""
        out.append(f'<path d="{marker_path(e.marker, x + length / 2, y, e.marker_size)}" fill="{e.color}"{fop}/>')
    return out


def _axis_svg(ax: Axes) -> tuple[list[str], list[str]]:
    """The axes' grid (drawn under the data), and its frame, ticks, labels, title and right axis (over it)."""
    out: list[str] = []
    under: list[str] = []
    right, bottom = ax.left + ax.width, ax.top + ax.height
    xt, xl, xminor = ax.ticks("x")
    yt, yl, yminor = ax.ticks("y")
    xlo, xhi = sorted(ax.limits("x"))
    ylo, yhi = sorted(ax.limits("y"))
    inside_x = [(float(ax.to_px("x", v)), lab) for v, lab in zip(xt, xl) if xlo - 1e-9 * abs(xhi - xlo) <= v <= xhi
                + 1e-9 * abs(xhi - xlo)]  # fmt: skip
    inside_y = [(float(ax.to_px("y", v)), lab) for v, lab in zip(yt, yl) if ylo - 1e-9 * abs(yhi - ylo) <= v <= yhi
                + 1e-9 * abs(yhi - ylo)]  # fmt: skip
    colour, gw, gop = GRID
    grid = []
    if ax.grid_x:
        grid += [f"M{_n(x)} {_n(ax.top)}V{_n(bottom)}" for x, _ in inside_x]
    if ax.grid_y:
        grid += [f"M{_n(ax.left)} {_n(y)}H{_n(right)}" for y, _ in inside_y]
    if grid:
        under.append(f'<path d="{"".join(grid)}" stroke="{colour}" stroke-width="{gw:g}" stroke-opacity="{gop:g}"/>')
    if ax.grid_minor and ax.grid_x and xminor.size:
        minor = "".join(f"M{_n(float(ax.to_px('x', v)))} {_n(ax.top)}V{_n(bottom)}" for v in xminor)
        under.append(f'<path d="{minor}" stroke="{colour}" stroke-width="0.8" stroke-opacity="{gop:g}"/>')
    ticks = [f"M{_n(x)} {_n(bottom)}v{_n(TICK)}" for x, _ in inside_x]
    ticks += [f"M{_n(float(ax.to_px('x', v)))} {_n(bottom)}v{_n(TICK * 0.57)}" for v in xminor]
    side = right if ax.ticks_right else ax.left
    sign = 1 if ax.ticks_right else -1
    ticks += [f"M{_n(side)} {_n(y)}h{_n(sign * TICK)}" for y, _ in inside_y]
    ticks += [f"M{_n(side)} {_n(float(ax.to_px('y', v)))}h{_n(sign * TICK * 0.57)}" for v in yminor]
    if ax.twin is not None:
        ty, _ = ax.twin_ticks()
        ticks += [f"M{_n(right)} {_n(float(ax.to_px('y', v)))}h{_n(TICK)}" for v in ty]
    out.append(f'<path d="{"".join(ticks)}" stroke="black" stroke-width="{FRAME_WIDTH:g}"/>')
    out.append(
        f'<rect x="{_n(ax.left)}" y="{_n(ax.top)}" width="{_n(ax.width)}" height="{_n(ax.height)}" fill="none" '
        f'stroke="black" stroke-width="{FRAME_WIDTH:g}"/>'
    )
    ts = TEXT["tick"]
    xs = ax.xtick_size or ts
    if ax.show_xticklabels and ax.xtick_rotation:  # turned labels end under their tick
        base = bottom + 2 * TICK + 0.5 * xs
        out += [_text(x, base, lab, xs, anchor="end", rotate=ax.xtick_rotation) for x, lab in inside_x]
    elif ax.show_xticklabels:
        base = bottom + 2 * TICK + 0.78 * xs
        out += [_text(x, base, lab, xs, anchor="middle") for x, lab in inside_x]
    widest = 0.0
    if ax.show_yticklabels:
        colours = list(ax.ytick_colors or [])
        x = side + sign * 2 * TICK
        for k, (y, lab) in enumerate(inside_y):
            c = colours[k] if k < len(colours) else "black"
            out.append(_text(x, y + 0.35 * ts, lab, ts, anchor="start" if ax.ticks_right else "end", color=c))
            widest = max(widest, text_width(lab, ts))
    if ax.xlabel:
        gap = (2 * TICK + ts + 4.0) if ax.show_xticklabels else (TICK + 4.0)
        out.append(_text(ax.left + ax.width / 2, bottom + gap + 0.8 * TEXT["label"], ax.xlabel, TEXT["label"],
                         anchor="middle"))  # fmt: skip
    if ax.ylabel:
        gap = 2 * TICK + widest + 6.0
        x = (right + gap + 0.8 * TEXT["label"]) if ax.ticks_right else (ax.left - gap - 0.25 * TEXT["label"])
        lines = ax.ylabel.split("\n")  # a label of two lines: the first farther from the axis
        step = (1.2 if ax.ticks_right else -1.2) * TEXT["label"]
        for k, line in enumerate(lines[::-1] if not ax.ticks_right else lines):
            out.append(_text(x + k * step, ax.top + ax.height / 2, line, TEXT["label"], anchor="middle", rotate=90.0))
    if ax.twin is not None:
        ty, tl = ax.twin_ticks()
        tw = 0.0
        for v, lab in zip(ty, tl):
            out.append(_text(right + 2 * TICK, float(ax.to_px("y", v)) + 0.35 * ts, lab, ts))
            tw = max(tw, text_width(lab, ts))
        xr = right + 2 * TICK + tw + 6.0 + 0.8 * TEXT["label"]
        out.append(_text(xr, ax.top + ax.height / 2, ax.twin[1], TEXT["label"], anchor="middle", rotate=90.0))
    if ax.title:
        out.append(_text(ax.left, ax.top - ax.title_pad - 0.25 * ax.title_size, ax.title, ax.title_size,
                         color=ax.title_color))  # fmt: skip
    return under, out


def _axes_svg(ax: Axes, clip_id: str, fig: Figure) -> list[str]:
    out = []
    if ax.facecolor:
        out.append(
            f'<rect x="{_n(ax.left)}" y="{_n(ax.top)}" width="{_n(ax.width)}" height="{_n(ax.height)}" '
            f'fill="{ax.facecolor}"/>'
        )
    out.append(
        f'<clipPath id="{clip_id}"><rect x="{_n(ax.left)}" y="{_n(ax.top)}" width="{_n(ax.width)}" '
        f'height="{_n(ax.height)}"/></clipPath>'
    )
    body: list[str] = []
    notes: list[str] = []
    for it in ax.items:
        if isinstance(it, Line):
            body += _line_svg(ax, it)
        elif isinstance(it, Points):
            body += _points_svg(ax, it)
        elif isinstance(it, Band):
            body += _band_svg(ax, it)
        elif isinstance(it, ErrorBars):
            body += _errorbars_svg(ax, it)
        elif isinstance(it, Rects):
            body += _rects_svg(ax, it)
        elif isinstance(it, Rule):
            body.append(_rule_svg(ax, it))
        elif isinstance(it, Span):
            body.append(_span_svg(ax, it))
        elif isinstance(it, Note):
            notes.append(_note_svg(ax, it, fig))
    under, over = _axis_svg(ax)
    out += under
    out.append(f'<g clip-path="url(#{clip_id})">' + "".join(body) + "</g>")
    out += over
    out += notes
    if ax.legend is not None:
        out += _legend_svg(ax.legend)
    return out


def svg_document(fig: Figure, prefix: str, *, attrs: str = "", standalone: bool = False) -> str:
    """The figure as one ``<svg>`` element (``standalone``: a file of its own, with the XML namespace).

    Parameters
    ----------
    fig : Figure
        The scene.
    prefix : str
        Prefix of the ids inside (the figure's key: unique on the page).
    attrs : str
        More attributes of the ``<svg>`` element (``id``, ``class``, ``aria-label``, ``style``).
    standalone : bool
        Add ``xmlns`` (an ``.svg`` file); inline SVG in HTML needs none.
    """
    ns = ' xmlns="http://www.w3.org/2000/svg"' if standalone else ""
    w, h = _n(fig.width), _n(fig.height)
    head = (
        f'<svg{ns} viewBox="0 0 {w} {h}" width="{w}" height="{h}"{attrs} '
        f'font-family="{_attr_text(FONT_FAMILY)}"><rect width="{w}" height="{h}" fill="white"/>'
    )
    parts = [head]
    for i, ax in enumerate(fig.axes):
        parts += [p for p in _axes_svg(ax, f"{prefix}-c{i}", fig) if p]
    parts += [_note_svg(None, n, fig) for n in fig.notes]
    for lg in fig.legends:
        parts += _legend_svg(lg)
    parts.append("</svg>")
    return "".join(parts)
