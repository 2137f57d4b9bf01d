"""One look per method name, the same in every report: colour, marker and dash.

Colours are the Okabe–Ito palette (Okabe & Ito 2008, "Color Universal
Design"), distinguishable under the common colour-vision deficiencies; each
method also has its own marker and dash pattern, so lines differ even in
grey print or under deuteranopia (where pso, ga and psoga once were three
identical olive lines). The look depends on the method *name* only, never on
its position in the list: a method keeps its colour from report to report.
A name seamag does not know gets a look chosen from a hash of the name
(stable across runs), and a repeat of a method (``lm #2``) its method's look
with a lighter line.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

__all__ = ["MethodStyle", "method_style", "OKABE_ITO", "RAW_COLOR", "REF_COLOR"]

#: The Okabe–Ito colours, by name.
OKABE_ITO = {
    "orange": "#E69F00",
    "sky blue": "#56B4E9",
    "bluish green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "reddish purple": "#CC79A7",
    "black": "#000000",
}
#: Raw readings and the reference field (neutral, never a method's colour).
RAW_COLOR = "#7f7f7f"
REF_COLOR = "#000000"


@dataclass(frozen=True)
class MethodStyle:
    """How one method is drawn.

    Attributes
    ----------
    color : str
        Hex colour (Okabe–Ito).
    marker : str
        Matplotlib marker.
    dash : tuple or str
        Matplotlib line style (``"-"`` or an on/off dash sequence).
    css_dash : str
        The same idea for the page's legend swatches (``solid``, ``dashed``, ``dotted``).
    """

    color: str
    marker: str
    dash: object
    css_dash: str

    def line(self) -> dict:
        """Keyword arguments for ``Axes.plot``."""
        return {"color": self.color, "marker": self.marker, "linestyle": self.dash}


_FIXED = {
    "lm": MethodStyle(OKABE_ITO["blue"], "o", "-", "solid"),
    "ellipsoid": MethodStyle(OKABE_ITO["bluish green"], "s", (0, (6, 2)), "dashed"),
    "ellipsoid-segmented": MethodStyle(OKABE_ITO["reddish purple"], "D", (0, (1, 1.5)), "dotted"),
    "pso": MethodStyle(OKABE_ITO["orange"], "^", (0, (5, 2, 1, 2)), "dashed"),
    "ga": MethodStyle(OKABE_ITO["vermillion"], "v", (0, (3, 1.5)), "dashed"),
    "psoga": MethodStyle(OKABE_ITO["sky blue"], "P", (0, (8, 2, 1, 2, 1, 2)), "dashed"),
    "vector": MethodStyle(OKABE_ITO["black"], "X", (0, (2, 2)), "dotted"),
}
_SPARE = [
    MethodStyle(OKABE_ITO["yellow"], "*", (0, (4, 1, 1, 1)), "dashed"),
    MethodStyle(OKABE_ITO["blue"], "h", (0, (1, 3)), "dotted"),
    MethodStyle(OKABE_ITO["vermillion"], "p", (0, (7, 3)), "dashed"),
    MethodStyle(OKABE_ITO["bluish green"], "<", (0, (2, 1, 2, 3)), "dashed"),
]


def method_style(label: str) -> MethodStyle:
    """The look of a method by its name (or display label, e.g. ``"lm #2"``).

    >>> method_style("lm") == method_style("lm"), method_style("pso").color != method_style("ga").color
    (True, True)
    """
    base = label.split(" #", 1)[0]
    style = _FIXED.get(base)
    if style is None:
        style = _SPARE[zlib.crc32(base.encode("utf-8")) % len(_SPARE)]
    if base != label:  # a repeat: the same colour, another dash
        style = MethodStyle(style.color, style.marker, (0, (1, 1)), "dotted")
    return style
