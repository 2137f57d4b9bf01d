"""The batch overview: one page for a run of many dives (``seamag batch --report PATH``).

Is the vehicle's magnetism stable? The page answers it in three parts:

* a table with one row per dive, its verdict card in brief: the trust rule's decision
  (:func:`seamag._trust.assess` on the dive's calibration file), the error before and after, the
  hard iron ``h`` ± 1σ and the scale (the diagonal of ``W``), and a link to the dive's own page
  (``<name>.report.html`` beside its calibration file, when one was written) or to its
  calibration file;
* a figure: hard iron and scale per dive in the order of the run, each with its ±1σ bar, against
  the run's median and its spread;
* the dives that depart from the others, named with the axis and by how much: a dive whose value
  is more than :data:`DEPART_SIGMA` combined standard deviations (its own σ and the run's robust
  spread, in quadrature) from the median of the other dives.

The page follows the calibration report's rules: self-contained (inline CSS, the figure as
inline SVG from a scene of :mod:`seamag.report._plot`, a Content-Security-Policy that loads
nothing), numbers from
:mod:`seamag.report._format`, written atomically.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from .._calibration_load import load_calibration
from .._trust import assess
from .._version import __version__
from ..errors import SeamagError
from ..io import atomic_write, check_writable
from ._figure_context import FIG_WIDTH, PT, RenderedFigure
from ._figures import rendered
from ._format import Numbers, sig, unit_label
from ._html import CSP, page_css
from ._markup import esc, figure, table
from ._plot import Figure

__all__ = ["DiveSummary", "dive_summaries", "departures", "overview_html", "write_overview", "DEPART_SIGMA"]

#: A dive departs from the others beyond this many combined standard deviations.
DEPART_SIGMA = 3.0
#: Fewest dives with a value for the departure test (with two, neither is "the others").
MIN_DIVES = 3
#: The robust spread of the other dives: the normalised median absolute deviation (1.4826 MAD).
MAD_SCALE = 1.4826


@dataclass(frozen=True)
class DiveSummary:
    """One dive of a batch, as the overview shows it.

    Attributes
    ----------
    name : str
        The dive (the input file's name without its extension).
    status : str
        The batch's status (``ok``, ``untrusted``, ``skipped``, ``failed``, ``interrupted``).
    decision : str
        The trust rule's decision on its calibration file, or ``—`` without one.
    units : str
    rmse_before, rmse_after : float
        RMS of |B| − F before and after (data units; NaN when unknown).
    offset, offset_std : ndarray, shape (3,)
        Hard iron h and its 1σ (data units; NaN when unknown).
    scale, scale_std : ndarray, shape (3,)
        The diagonal of W and its 1σ (dimensionless; NaN when unknown).
    link : str
        Relative link to the dive's report, else to its calibration file ("" when none).
    reason : str
        Why it failed, or the trust rule's first problem.
    field : float
        The reference total field of its calibration (data units; NaN when unknown).
    flags : tuple of str
        How it departs from the other dives, in words (:func:`departures`).
    """

    name: str
    status: str
    decision: str
    units: str
    rmse_before: float
    rmse_after: float
    offset: np.ndarray
    offset_std: np.ndarray
    scale: np.ndarray
    scale_std: np.ndarray
    link: str = ""
    reason: str = ""
    field: float = math.nan
    flags: tuple[str, ...] = ()


def _float(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def dive_summaries(
    rows: Sequence[Mapping], out_dir: str | os.PathLike, page_dir: str | os.PathLike
) -> list[DiveSummary]:
    """One :class:`DiveSummary` per row of a batch (:attr:`seamag.workflow.BatchResult.rows`).

    The numbers come from each dive's calibration file ``out_dir/<name>.cal.json`` (the batch
    wrote it; a skipped dive's is the earlier run's), so the page says what the files say.

    Parameters
    ----------
    rows : sequence of mapping
        ``name``, ``status``, ``reason``, ``trust``, ``units``, ``rmse_before``, ``rmse_after``.
    out_dir : path-like
        The batch's output folder.
    page_dir : path-like
        The folder of the overview page (links are relative to it).
    """
    out = []
    out_dir, page_dir = Path(out_dir), Path(page_dir)
    nan3 = np.full(3, np.nan)
    for r in rows:
        name = str(r.get("name"))
        path = out_dir / f"{name}.cal.json"
        cal = None
        if r.get("status") in ("ok", "untrusted", "skipped") and path.is_file():
            try:
                cal = load_calibration(path)
            except (SeamagError, OSError, ValueError):  # unreadable: shown as missing, with the batch's words
                cal = None
        report = out_dir / f"{name}.report.html"
        target = report if report.is_file() else path if cal is not None else None
        link = os.path.relpath(target, page_dir) if target is not None else ""
        reason = str(r.get("reason") or r.get("trust") or "")
        if cal is None or not hasattr(cal, "matrix"):
            out.append(
                DiveSummary(name, str(r.get("status")), "—", str(r.get("units") or ""), _float(r.get("rmse_before")),
                            _float(r.get("rmse_after")), nan3, nan3, nan3, nan3, link, reason)
            )  # fmt: skip
            continue
        verdict = assess(cal)
        unc = cal.uncertainty or {}
        mstd = np.asarray(unc.get("matrix_std") or np.full((3, 3), np.nan), dtype=float)
        out.append(
            DiveSummary(
                name,
                str(r.get("status")),
                verdict.decision.value,
                cal.units,
                float(cal.rmse_before),
                float(cal.rmse_after),
                np.asarray(cal.offset, dtype=float),
                np.asarray(cal.offset_std, dtype=float),
                np.diag(np.asarray(cal.matrix, dtype=float)).copy(),
                np.diag(mstd).copy() if mstd.shape == (3, 3) else nan3,
                link,
                verdict.problems[0] if verdict.problems else reason,
                _float((cal.reference or {}).get("total")),
            )
        )
    return out


def departures(values: np.ndarray, stds: np.ndarray, *, sigma: float = DEPART_SIGMA) -> np.ndarray:
    """Which dives depart from the others: ``|x_i − median(others)| > sigma · sqrt(σ_i² + spread²)``.

    Parameters
    ----------
    values, stds : ndarray, shape (n,)
        One quantity per dive and its 1σ (NaN: unknown; a NaN σ counts as 0).
    sigma : float
        The threshold, in combined standard deviations.

    Returns
    -------
    ndarray of bool, shape (n,)
        False where there are fewer than :data:`MIN_DIVES` values.

    Examples
    --------
    >>> departures(np.array([10.0, 10.2, 9.9, 10.1, 14.0]), np.full(5, 0.1)).tolist()
    [False, False, False, False, True]
    """
    x = np.asarray(values, dtype=float)
    s = np.nan_to_num(np.asarray(stds, dtype=float), nan=0.0)
    out = np.zeros(x.size, dtype=bool)
    ok = np.flatnonzero(np.isfinite(x))
    if ok.size < MIN_DIVES:
        return out
    for i in ok:
        others = x[ok[ok != i]]
        med = float(np.median(others))
        spread = MAD_SCALE * float(np.median(np.abs(others - med)))
        out[i] = abs(x[i] - med) > sigma * math.hypot(s[i], spread)
    return out


def _flag(dives: list[DiveSummary], nums: Numbers) -> list[DiveSummary]:
    """The dives with the words of each departure (hard iron per axis, scale per axis)."""
    flags: list[list[str]] = [[] for _ in dives]
    for what, key, std_key, fmt in (
        ("hard iron", "offset", "offset_std", lambda v: f"{nums.value(v)} {nums.unit}"),
        ("scale", "scale", "scale_std", lambda v: sig(v, 5, whole_from=None)),
    ):
        for k, axis in enumerate("xyz"):
            x = np.array([getattr(d, key)[k] for d in dives])
            s = np.array([getattr(d, std_key)[k] for d in dives])
            bad = departures(x, s)
            for i in np.flatnonzero(bad):
                others = np.delete(x, i)
                med = float(np.nanmedian(others))
                flags[i].append(f"{what} {axis} {fmt(x[i])} against {fmt(med)} for the other dives")
    return [DiveSummary(**{**d.__dict__, "flags": tuple(f)}) for d, f in zip(dives, flags)]


#: A dive's marker, and a departing dive's (Okabe–Ito blue and vermillion).
DIVE_COLOR, DEPARTS_COLOR = "#0072B2", "#D55E00"


def _figure(dives: list[DiveSummary], nums: Numbers) -> RenderedFigure | None:
    """Hard iron and scale per dive with ±1σ bars, against the run's median (dashed)."""
    if not any(np.isfinite(d.offset).all() for d in dives):
        return None
    n = len(dives)
    x = np.arange(n, dtype=float)
    fig = Figure(FIG_WIDTH, 660.0)
    boxes = fig.grid(2, 3, left=120.0, right=30.0, bottom=100.0, top=40.0, hspace=0.45, wspace=0.35)
    for row, (key, std_key, label) in enumerate(
        (("offset", "offset_std", f"hard iron h ({nums.unit})"), ("scale", "scale_std", "scale W (diagonal)"))
    ):
        for k, axis in enumerate("xyz"):
            ax = fig.add_axes(*boxes[row][k])
            v = np.array([getattr(d, key)[k] for d in dives], dtype=float)
            s = np.nan_to_num(np.array([getattr(d, std_key)[k] for d in dives], dtype=float), nan=0.0)
            flagged = np.array([any(f.startswith(f"{'hard iron' if row == 0 else 'scale'} {axis} ")
                                    for f in d.flags) for d in dives], dtype=bool)  # fmt: skip
            ax.errorbar(x[~flagged], v[~flagged], s[~flagged], DIVE_COLOR, marker_size=5 * PT)
            if flagged.any():
                ax.errorbar(x[flagged], v[flagged], s[flagged], DEPARTS_COLOR, marker="s", marker_size=6 * PT)
            if np.isfinite(v).any():
                ax.hline(float(np.nanmedian(v)), "#666666", dash="--", width=1.0 * PT)
            ax.title = axis
            ax.ylabel = label if k == 0 else ""
            ax.xlim = (-0.5, n - 0.5)
            ax.xticks = x
            ax.xticklabels = [d.name for d in dives]
            ax.show_xticklabels = row == 1
            ax.xtick_rotation = 60.0
            ax.xtick_size = (10 if n <= 12 else 8) * PT
    return rendered("dives", fig, nums=nums)


def overview_html(dives: list[DiveSummary], *, title: str, created: str, out_dir: str = "") -> str:
    """The overview page as one string (see the module notes)."""
    units = unit_label(next((d.units for d in dives if d.units), "nT"))
    fields = [d.field for d in dives if math.isfinite(d.field) and d.field > 0]
    nums = Numbers(units, float(np.median(fields)) if fields else 1.0)
    dives = _flag(dives, nums)
    level = {"accept": "ok", "use with care": "warn", "reject": "bad", "refused": "bad"}
    rows = []
    for d in dives:
        name = f'<a href="{esc(d.link)}">{esc(d.name)}</a>' if d.link else esc(d.name)
        hard = " ".join(nums.pm(v, s) for v, s in zip(d.offset, d.offset_std)) if np.isfinite(d.offset).all() else "—"
        scale = " ".join(sig(v, 5, whole_from=None) for v in d.scale) if np.isfinite(d.scale).all() else "—"
        rows.append(
            [
                name,
                esc(d.status),
                f'<span class="rating {level.get(d.decision, "")}">{esc(d.decision)}</span>',
                esc(nums.error(d.rmse_before)),
                esc(nums.error(d.rmse_after)),
                esc(hard),
                esc(scale),
                esc("; ".join(d.flags)) if d.flags else "",
            ]
        )
    tbl = table(
        ["dive", "batch", "verdict", f"rmse before ({esc(nums.unit)})", f"rmse after ({esc(nums.unit)})",
         f"hard iron h x, y, z ± 1σ ({esc(nums.unit)})", "scale W<sub>xx</sub>, W<sub>yy</sub>, W<sub>zz</sub>",
         "departs from the other dives"],
        rows, left=3, tid="dives",
    )  # fmt: skip
    counts = {k: sum(d.decision == k for d in dives) for k in ("accept", "use with care", "reject")}
    flagged = [d for d in dives if d.flags]
    head = (
        f"{len(dives)} dives: {counts['accept']} accepted, {counts['use with care']} to use with care, "
        f"{counts['reject']} rejected"
        + (
            f", {sum(d.decision == '—' for d in dives)} without a calibration"
            if any(d.decision == "—" for d in dives)
            else ""
        )
        + "."
    )
    if flagged:
        stable = (
            f"<p class=headline>{len(flagged)} of {len(dives)} dives depart from the others: "
            + "; ".join(f"{esc(d.name)} ({esc(', '.join(d.flags))})" for d in flagged)
            + ".</p>"
        )
    elif sum(np.isfinite(d.offset).all() for d in dives) >= MIN_DIVES:
        stable = (
            "<p class=headline>The vehicle's magnetism is stable over the run: no dive's hard iron or scale departs "
            f"from the others by more than {DEPART_SIGMA:g}σ.</p>"
        )
    else:
        stable = f"<p class=headline>Fewer than {MIN_DIVES} calibrated dives: no comparison between dives.</p>"
    fig = _figure(dives, nums)
    fig_html = (
        figure(
            fig,
            1,
            "Hard iron h (top) and the scale, the diagonal of W (bottom), per dive in the order of the run, each with "
            f"its ±1σ bar; dashed: the median over the dives. Squares (vermillion): a dive more than {DEPART_SIGMA:g} "
            "combined standard deviations (its own σ and the other dives' robust spread, 1.4826 MAD) from the median "
            "of the other dives.",
            "Hard iron and scale per dive",
        )
        if fig is not None
        else "<p>No dive has a calibration to plot.</p>"
    )
    reasons = [d for d in dives if d.reason and d.decision != "accept"]
    why = (
        "<h2>What the verdicts say</h2><ul>"
        + "".join(f"<li><b>{esc(d.name)}</b>: {esc(d.reason)}</li>" for d in reasons)
        + "</ul>"
        if reasons
        else ""
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f'<meta http-equiv="Content-Security-Policy" content="{CSP}">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f'<meta name="generator" content="seamag {esc(__version__)}">'
        f"<title>{esc(title)}</title><style>\n{page_css()}</style></head><body><main>"
        f"<header><h1>{esc(title)}</h1><p class=meta>{esc(head)} Output folder <code>{esc(out_dir)}</code>; "
        f"created <code class=stamp>{esc(created)}</code> UTC.</p></header>"
        f'<section id="verdict" class="verdict v-{"care" if flagged else "ok"}">{stable}</section>'
        f'<section id="sec-dives"><h2>The dives</h2><div class="keep">{tbl}</div>'
        "<p class=note>Each dive's verdict is the trust rule's on its calibration file, as <code>seamag calibrate"
        "</code> prints it; the name links to the dive's report where one was written, else to its calibration "
        "file.</p></section>"
        f'<section id="sec-stability"><h2>Is the vehicle\'s magnetism stable?</h2>{fig_html}</section>'
        f"{why}<footer>Made by seamag <code>{esc(__version__)}</code>. This page is self-contained.</footer>"
        "</main></body></html>\n"
    )


def _is_overview(path: Path) -> bool:
    """Whether ``path`` is an overview page this module wrote (so a rerun of the batch may replace it)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    return b'name="generator" content="seamag' in head and b"<title>Batch calibration overview" in head


def write_overview(
    path: str | os.PathLike,
    rows: Sequence[Mapping],
    out_dir: str | os.PathLike,
    *,
    title: str | None = None,
    overwrite: bool = False,
) -> Path:
    """Write the batch overview page (atomically; never replaced unless ``overwrite``).

    Parameters
    ----------
    path : path-like
        The HTML file.
    rows : sequence of mapping
        The batch's rows (:attr:`seamag.workflow.BatchResult.rows`).
    out_dir : path-like
        The batch's output folder (its ``<name>.cal.json`` files).
    title : str, optional
        Page title (default: "Batch calibration overview — N dives").
    overwrite : bool
        Replace an existing file (an overview page written before is replaced anyway: the batch resumes).

    Returns
    -------
    pathlib.Path
    """
    # A rerun of the batch (it resumes) rewrites the page it wrote before, as it does summary.csv.
    overwrite = overwrite or _is_overview(Path(path))
    target = check_writable(path, overwrite=overwrite)
    dives = dive_summaries(rows, out_dir, target.parent)
    created = datetime.now(timezone.utc).isoformat(timespec="seconds")
    page = overview_html(
        dives, title=title or f"Batch calibration overview — {len(dives)} dives", created=created, out_dir=str(out_dir)
    )
    with atomic_write(target, overwrite=overwrite) as fh:
        fh.write(page)
    return target
