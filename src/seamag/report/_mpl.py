"""matplotlib for the report's figures, imported on first use.

matplotlib takes about 0.35–0.5 s to import; no calibrate, with or without ``--report``, pays it:
the calibration report and the batch overview draw their figures as SVG written directly
(:mod:`seamag.report._svg`). It is imported for ``report --png`` (:mod:`seamag.report._png`) and
the anomaly page's figures (:mod:`seamag.report._survey_page`, :mod:`seamag.report._map`), which
call :func:`mpl` for the few pieces they use.
"""

from __future__ import annotations

import functools
from types import SimpleNamespace

__all__ = ["mpl"]


@functools.cache
def mpl() -> SimpleNamespace:
    """Matplotlib's pieces the figures use, imported on first use (0.5 s: not for ``calibrate --help``).

    A :class:`matplotlib.figure.Figure` needs no pyplot and no backend selection: it is drawn
    straight to PNG (``Figure.savefig``), so the report never opens a window.
    """
    import matplotlib  # lazy: heavy (tools/check_imports.py's LAZY list)
    from matplotlib.colors import LogNorm, TwoSlopeNorm
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Patch

    return SimpleNamespace(
        matplotlib=matplotlib,
        Figure=Figure,
        Line2D=Line2D,
        Circle=Circle,
        Patch=Patch,
        LogNorm=LogNorm,
        TwoSlopeNorm=TwoSlopeNorm,
    )
