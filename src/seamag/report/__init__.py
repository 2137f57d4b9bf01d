"""The calibration report: one self-contained HTML page (and optional PNGs).

:func:`write_report` is what ``seamag report``, ``seamag calibrate --report`` and
the demo call. The page opens with a verdict card (accept, use with care or
reject, with the reasons, the number that matters and what to do next) and a
thresholded quality scorecard; then the downloads (residuals, Table 1, the
selected calibration, a parameter block to copy), and the evidence: the paper's
figures and table, the heading deviation and compass swing table, the
residual's distribution and its map on the sphere, coverage, identifiability,
parameters and provenance. Figures are inline SVG (written directly, without
matplotlib; ``--png`` draws the same figures through matplotlib) and downloads
``data:`` URIs; nothing is loaded from the network. See ``docs/report.md``.

The names below are imported on first use, so ``seamag.report._verdict`` (the
method verdicts the terminal prints too) loads without the page's modules.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__all__ = ["write_report", "render_report", "RenderedReport", "parse_meta", "METADATA_FIELDS"]

if TYPE_CHECKING:  # pragma: no cover
    from ._render import RenderedReport, render_report, write_report

#: The metadata fields a cruise report asks for (``--meta KEY=VALUE`` takes any key; these come first).
METADATA_FIELDS = ("vehicle", "sensor", "dive", "operator")


def parse_meta(items) -> dict[str, str]:
    """``KEY=VALUE`` strings (``--meta``) as an ordered dict, the usual fields first.

    Raises
    ------
    UsageError
        An item without ``=`` or with an empty key.

    Examples
    --------
    >>> parse_meta(["dive=D42", "vehicle=Qianlong 2", "operator = A. N. Other"])
    {'vehicle': 'Qianlong 2', 'dive': 'D42', 'operator': 'A. N. Other'}
    """
    from ..errors import UsageError

    out: dict[str, str] = {}
    for item in items or ():
        if isinstance(item, tuple) and len(item) == 2:
            key, value = item
        else:
            key, sep, value = str(item).partition("=")
            if not sep:
                raise UsageError(f"--meta {item!r}: give KEY=VALUE, e.g. --meta vehicle=AUV-3")
        key, value = str(key).strip(), str(value).strip()
        if not key:
            raise UsageError(f"--meta {item!r}: the key is empty (give KEY=VALUE)")
        out[key] = value
    ordered = {k: out[k] for k in METADATA_FIELDS if k in out}
    ordered.update({k: v for k, v in out.items() if k not in ordered})
    return ordered


def __getattr__(name: str) -> Any:
    if name in ("write_report", "render_report", "RenderedReport"):
        from . import _render

        return getattr(_render, name)
    raise AttributeError(f"module 'seamag.report' has no attribute {name!r}")
