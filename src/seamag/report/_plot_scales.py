"""A report figure's scales: round ticks and their labels (linear and log), colour maps, equal aspect.

Used by :class:`seamag.report._plot.Axes` and the figures that draw cell maps.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["nice_ticks", "tick_decimals", "tick_label", "log_label", "log_ticks", "colormap", "equal_box"]


def nice_ticks(lo: float, hi: float, target: int = 6) -> np.ndarray:
    """Round tick values between ``lo`` and ``hi``: steps of 1, 2, 2.5 or 5 × 10ᵏ, the most up to ``target + 1``.

    >>> nice_ticks(0.0, 360.0, 8).tolist()
    [0.0, 50.0, 100.0, 150.0, 200.0, 250.0, 300.0, 350.0]
    >>> nice_ticks(-0.013, 0.013, 6).tolist()
    [-0.01, -0.005, 0.0, 0.005, 0.01]
    >>> nice_ticks(-3100.0, 1600.0, 4).tolist()
    [-3000.0, -2000.0, -1000.0, 0.0, 1000.0]
    """
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return np.array([lo]) if math.isfinite(lo) else np.array([])
    k = math.floor(math.log10((hi - lo) / max(1, target)))
    best = None
    for e in (k - 1, k, k + 1, k + 2):
        for m in (1.0, 2.0, 2.5, 5.0):
            step = m * 10.0**e
            first, last = math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9)
            count = last - first + 1
            if 2 <= count <= target + 1 and (best is None or count > best[0]):
                best = (count, step, first, last)
    if best is None:  # a range too short for two round ticks: its middle
        return np.array([0.5 * (lo + hi)])
    _, step, first, last = best
    ticks = np.arange(first, last + 1) * step
    ticks[np.abs(ticks) < step * 1e-9] = 0.0
    return ticks


def tick_decimals(ticks: np.ndarray) -> int:
    """Decimals that tell the ticks apart (their step's)."""
    if ticks.size < 2:
        v = abs(float(ticks[0])) if ticks.size else 1.0
        return max(0, 2 - int(math.floor(math.log10(v)))) if v > 0 else 0
    step = float(np.min(np.diff(ticks)))
    for d in range(0, 12):
        if abs(round(step, d) - step) <= 1e-9 * max(1.0, abs(step)):
            return d
    return 12


def tick_label(value: float, decimals: int) -> str:
    """A tick's text with a typographic minus (``−1.5``), never ``−0``."""
    text = f"{value:.{decimals}f}"
    if float(text) == 0.0:
        text = text.lstrip("-")
    return text.replace("-", "\u2212")


def log_label(value: float) -> str:
    k = math.log10(value)
    if abs(k - round(k)) < 1e-9 and not -4 <= round(k) <= 5:
        return f"1e{int(round(k))}".replace("-", "\u2212")
    return f"{value:.10g}"


def log_ticks(lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Major (decades; with 2 and 5 when the range is under two decades) and minor ticks of a log axis."""
    if not (lo > 0 and hi > lo):
        return np.array([]), np.array([])
    a, b = math.floor(math.log10(lo) + 1e-9), math.ceil(math.log10(hi) - 1e-9)
    decades = 10.0 ** np.arange(a, b + 1)
    mults = (1.0, 2.0, 5.0) if b - a <= 2 else (1.0,)
    major = np.array([d * m for d in decades for m in mults])
    minor = np.array([d * m for d in decades for m in range(2, 10) if m not in mults]) if b - a <= 6 else np.array([])
    keep = lambda v: v[(v >= lo * (1 - 1e-9)) & (v <= hi * (1 + 1e-9))]  # noqa: E731
    return keep(major), keep(minor)


#: Colour maps as evenly spaced anchors (matplotlib's viridis and RdBu_r at 0, 1/32, …, 1; linear between
#: them, within 5/255 of matplotlib's 256-colour tables).
_COLORMAPS = {
    "viridis": (
        "440154 470d60 48186a 482374 472d7b 453781 424086 3e4989 3b528b 375b8d 33638d 2f6b8e 2c728e "
        "297a8e 26828e 23898e 21918c 1f988b 1fa088 22a785 28ae80 32b67a 3fbc73 4ec36b 5ec962 70cf57 "
        "84d44b 98d83e addc30 c2df23 d8e219 ece51b fde725"
    ),
    "RdBu_r": (
        "053061 0e4179 175290 1f63a8 2a71b2 3480b9 3f8ec0 529dc8 6bacd1 84bcd9 9bc9e0 aed3e6 c2ddec "
        "d4e6f1 e0ecf3 ecf2f5 f7f6f6 f9eee7 fbe5d8 fddcc9 fbccb4 f8bb9e f5aa89 ee9677 e48066 db6b55 "
        "d05548 c53e3d ba2832 ab162a 930e26 7c0722 67001f"
    ),
}


def colormap(name: str, values: ArrayLike) -> list[str]:
    """Hex colours of ``values`` in [0, 1] (clipped) on the map ``name`` (``viridis``, ``RdBu_r``).

    >>> colormap("viridis", [0.0, 1.0])
    ['#440154', '#fde725']
    """
    anchors = np.array([[int(h[i : i + 2], 16) for i in (0, 2, 4)] for h in _COLORMAPS[name].split()], dtype=float)
    v = np.clip(np.asarray(values, dtype=float), 0.0, 1.0) * (len(anchors) - 1)
    i = np.minimum(np.floor(v).astype(int), len(anchors) - 2)
    f = (v - i)[:, None]
    rgb = np.rint(anchors[i] * (1 - f) + anchors[i + 1] * f).astype(int)
    return [f"#{r:02x}{g:02x}{b:02x}" for r, g, b in rgb]


def equal_box(box: tuple[float, float, float, float], dx: float, dy: float) -> tuple[float, float, float, float]:
    """The largest box inside ``box`` (px) with sides as ``dx`` to ``dy``, centred (equal units across and up).

    >>> equal_box((0.0, 0.0, 200.0, 100.0), 1.0, 1.0)
    (50.0, 0.0, 100.0, 100.0)
    """
    left, top, w, h = box
    if not (dx > 0 and dy > 0):
        return box
    scale = min(w / dx, h / dy)
    bw, bh = dx * scale, dy * scale
    return (left + (w - bw) / 2, top + (h - bh) / 2, bw, bh)
