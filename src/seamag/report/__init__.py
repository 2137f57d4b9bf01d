"""The calibration report: one self-contained HTML page (and optional PNGs).

:func:`write_report` is what ``seamag report``, ``seamag calibrate --report`` and
the demo call. The page holds the paper's figures and table (total field before
and after per method, RMSE and relative error per iteration, Table 1 samples, the
method comparison) and what a surveyor needs besides: residual against heading,
readings against the reference sphere, attitude coverage, identifiability in
plain words, parameters with uncertainties and in the paper's terms, and
provenance. Figures are PNGs embedded as data URIs; nothing is loaded from the
network. See ``docs/report.md``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from numpy.typing import ArrayLike

from .._calibration import Calibration
from ..io import atomic_write, check_writable
from ._analysis import RecordView, prepare
from ._figures import RenderedFigure, render_figures
from ._html import build_html

__all__ = ["write_report", "render_report", "RenderedReport"]


@dataclass(frozen=True)
class RenderedReport:
    """A report in memory.

    Attributes
    ----------
    html : str
        The page.
    figures : dict of str to RenderedFigure
        Figure id → PNG (``.png`` bytes) and size, in page order.
    view : RecordView
        The record and each calibration applied to it (errors, RMSE, ...).
    """

    html: str
    figures: dict[str, RenderedFigure]
    view: RecordView


def _input_info(input_name: str | None, input_info: dict | None, calibrations: list[Calibration]) -> dict:
    info = dict(input_info or {})
    if input_name is not None:
        info["name"] = input_name
    if "name" not in info:
        for cal in calibrations:
            fitted = (cal.provenance or {}).get("input")
            if isinstance(fitted, dict) and fitted.get("name"):
                info = {**{k: fitted.get(k) for k in ("name", "path", "sha256", "rows")}, **info}
                break
    return info


def render_report(
    *,
    b_raw: ArrayLike,
    calibrations: list[Calibration],
    reference: float | ArrayLike | None,
    t_s: ArrayLike | None = None,
    attitude: ArrayLike | None = None,
    title: str | None = None,
    input_name: str | None = None,
    input_info: dict | None = None,
    table_interval_s: float = 10.0,
    created: str | None = None,
    convergence_axis: str = "iterations",
) -> RenderedReport:
    """Build the report page in memory (see :func:`write_report` for the parameters).

    Returns
    -------
    RenderedReport
    """
    cals = list(calibrations)
    view = prepare(b_raw, cals, reference, t_s, attitude)
    figures = render_figures(view, convergence_axis=convergence_axis)
    info = _input_info(input_name, input_info, cals)
    if title is None:
        title = "Magnetometer calibration report" + (f" — {info['name']}" if info.get("name") else "")
    created = created or datetime.now(timezone.utc).isoformat(timespec="seconds")
    page = build_html(
        view, figures, title=title, input_info=info, created=created, table_interval_s=float(table_interval_s)
    )
    return RenderedReport(page, figures, view)


def write_report(
    path: str | os.PathLike,
    *,
    b_raw: ArrayLike,
    calibrations: list[Calibration],
    reference: float | ArrayLike | None,
    t_s: ArrayLike | None = None,
    attitude: ArrayLike | None = None,
    title: str | None = None,
    input_name: str | None = None,
    overwrite: bool = False,
    png_dir: str | os.PathLike | None = None,
    table_interval_s: float = 10.0,
    input_info: dict | None = None,
    convergence_axis: str = "iterations",
) -> Path:
    """Write the calibration report as one self-contained HTML file.

    Parameters
    ----------
    path : path-like
        The HTML file to write (atomically; never replaced unless ``overwrite``).
    b_raw : array_like, shape (n, 3)
        Raw readings, in the calibrations' units (nT by default).
    calibrations : list of Calibration
        One or more results (any methods); each is applied to ``b_raw``.
    reference : float or array_like, shape (n,), or None
        Reference total field ``F`` (same units). None: the first calibration's
        recorded ``reference["total"]``.
    t_s : array_like, shape (n,), optional
        Record time, seconds. Without it the time axes are sample numbers.
    attitude : array_like, shape (n, 3), optional
        Roll, pitch, heading in degrees; the heading is used for the residual
        against heading (else the magnetic heading from the corrected x, y).
    title : str, optional
        Page title (default names the input).
    input_name : str, optional
        Input file name for the provenance.
    overwrite : bool
        Replace existing files.
    png_dir : path-like, optional
        Also write every figure as ``<id>.png`` into this folder (created if missing).
    table_interval_s : float
        Spacing of the Table-1 samples, seconds of record time.
    input_info : dict, optional
        More provenance of the input: ``path``, ``sha256``, ``rows``, ``dropped_rows``,
        ``start``, ``end`` (first/last absolute time).
    convergence_axis : {"iterations", "evaluations"}
        x axis of the Fig. 10/11 convergence figures: iteration number, or
        cumulative candidate evaluations (fair between methods whose iterations
        cost different numbers of evaluations).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OutputExistsError
        ``path`` (or a PNG) exists and ``overwrite`` is false; raised before any work.
    UsageError
        Unwritable folder, inconsistent array shapes, no calibration.
    """
    out = check_writable(path, overwrite=overwrite)
    png_path = None
    if png_dir is not None:
        png_path = Path(png_dir)
        if png_path.exists() and not png_path.is_dir():
            from ..errors import UsageError

            raise UsageError(f"{png_path}: --png needs a folder, and this is a file")
    report = render_report(
        b_raw=b_raw,
        calibrations=calibrations,
        reference=reference,
        t_s=t_s,
        attitude=attitude,
        title=title,
        input_name=input_name,
        input_info=input_info,
        table_interval_s=table_interval_s,
        convergence_axis=convergence_axis,
    )
    if png_path is not None:
        png_path.mkdir(parents=True, exist_ok=True)
        targets = {key: png_path / f"{key}.png" for key in report.figures}
        for target in targets.values():
            check_writable(target, overwrite=overwrite)
        for key, target in targets.items():
            with atomic_write(target, overwrite=overwrite, mode="wb") as fh:
                fh.write(report.figures[key].png)
    with atomic_write(out, overwrite=overwrite) as fh:
        fh.write(report.html)
    return out
