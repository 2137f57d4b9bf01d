"""Assemble the report: verdicts, figures, downloads and the page; write it atomically."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from .._calibration import Calibration
from .._piecewise import PiecewiseCalibration
from ..errors import UsageError
from ..io import atomic_write, check_writable
from ._analysis import MethodView, RecordView, prepare
from ._card import SURVEY_TILT_DEG, Verdict, card_verdict
from ._downloads import Download, residuals_csv, table1_csv
from ._figure_context import FigureContext, RenderedFigure
from ._figures import FIGURE_KEYS, render_figures
from ._format import Numbers
from ._html import build_html
from ._scorecard import scorecard
from ._swing import SwingTable, swing_table
from ._verdict import MethodVerdict, Selection, method_verdicts, select_calibration

__all__ = ["write_report", "render_report", "RenderedReport"]

#: ``progress(step, done, total)``: called before each step of the rendering.
Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class RenderedReport:
    """A report in memory.

    Attributes
    ----------
    html : str
        The page.
    figures : dict of str to RenderedFigure
        Figure id → the figure (its SVG, the scene it came from, size and notes), in page order.
    view : RecordView
        The record and each calibration applied to it (errors, RMSE, ...).
    verdicts : list of MethodVerdict
        One per calibration, in the order given.
    selection : Selection
        The selected calibration (``selection.index`` into ``view.methods``) and why.
    verdict : Verdict
        The card: decision, reasons, numbers, next steps (``verdict.to_dict()`` is the page's
        ``verdict.json``).
    swing : SwingTable or None
        The compass swing table, when the record has a heading reference.
    downloads : list of Download
        The files inside the page.
    """

    html: str
    figures: dict[str, RenderedFigure]
    view: RecordView
    verdicts: list[MethodVerdict]
    selection: Selection
    verdict: Verdict
    swing: SwingTable | None
    downloads: list[Download]

    @property
    def selected(self) -> Calibration | None:
        """The selected calibration (None when none can be applied)."""
        i = self.selection.index
        return None if i is None else self.view.methods[i].cal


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


def _field_vector(calibrations: list[Calibration], given) -> np.ndarray | None:
    if given is not None:
        return np.asarray(given, dtype=float)
    for cal in calibrations:
        f = (cal.reference or {}).get("field_ned")
        if f is not None and np.asarray(f).shape == (3,):
            return np.asarray(f, dtype=float)
    return None


def _run_holdout(view: RecordView, index: int, blocks: int, attitude, field_ned) -> Calibration:
    """The selected calibration with held-out time-block scores (``metrics["holdout"]``)."""
    from .._calibrate import accepted_settings
    from .._holdout import holdout_check
    from ..estimators import METHODS

    mv = view.methods[index]
    cal = mv.cal
    settings = dict((cal.provenance or {}).get("settings") or {})
    cls = METHODS.get(cal.method)
    if cls is not None:
        accepted = accepted_settings(cls) - {"callback"}
        settings = {k: v for k, v in settings.items() if k in accepted and v is not None}
    else:
        settings = {}
    ref = None if (cal.reference or {}).get("kind") == "estimated" else view.reference
    res = holdout_check(
        view.b_raw,
        ref,
        method=cal.method,
        blocks=int(blocks),
        attitude=attitude,
        field_ned=field_ned,
        units=cal.units,
        **settings,
    )
    return cal.with_updates(metrics={**cal.metrics, "holdout": res.to_dict()})


# render_report and write_report pass 80 lines: each takes the report's 20-odd keyword settings
# (half of write_report is their docstring, the other half forwarding them); the work is one call
# per step (verdicts, figures, card, downloads, page).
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
    meta: dict | None = None,
    field_ned: ArrayLike | None = None,
    survey_tilt_deg: float = SURVEY_TILT_DEG,
    noise: float | None = None,
    checks: list[dict] | None = None,
    holdout: int | None = None,
    calibration_files: list | None = None,
    downloads: bool = True,
    progress: Progress | None = None,
    terms: dict | None = None,
) -> RenderedReport:
    """Build the report page in memory (see :func:`write_report` for the parameters).

    Returns
    -------
    RenderedReport
    """
    steps = ["verdicts", *FIGURE_KEYS, "page"]
    done = [0]

    def step(name: str) -> None:
        if progress is not None:
            progress(name, done[0], len(steps))
        done[0] += 1

    step("verdicts")
    cals = _calibrations(calibrations, calibration_files)
    view = prepare(b_raw, cals, reference, t_s, attitude, terms)
    nums = Numbers(view.units, float(np.mean(view.reference)))
    verdicts = method_verdicts(view.methods, nums)
    selection = select_calibration(view.methods, verdicts, nums)
    fvec = _field_vector(cals, field_ned)
    if holdout is not None and selection.index is not None:
        held = _run_holdout(view, selection.index, holdout, view.attitude, fvec)
        methods = list(view.methods)
        methods[selection.index] = replace(methods[selection.index], cal=held)
        view = replace(view, methods=methods)
    sel = view.methods[selection.index] if selection.index is not None else None
    swing = _swing_of(view, sel, fvec)
    noise, noise_source = _noise_of(noise, sel)
    ctx = FigureContext(
        view,
        sel,
        {v.label: v.level for v in verdicts},
        nums,
        swing,
        noise,
        noise_source,
        convergence_axis,
        terms=terms,
    )
    figures = render_figures(ctx, step=step)
    coverage = figures["coverage"].notes["percent"]
    card = card_verdict(
        view.methods,
        verdicts,
        selection,
        nums,
        attitude=view.attitude,
        field_ned=fvec,
        survey_tilt_deg=survey_tilt_deg,
        checks=checks,
        coverage_percent=coverage,
        swing=swing,
        rmse_before=view.rmse_raw,
    )
    score = (
        scorecard(sel, verdicts[selection.index], card, nums, coverage, float(np.mean(view.reference)))
        if sel is not None
        else []
    )
    step("page")
    files = _downloads(view, sel, nums, table_interval_s, card) if downloads else []
    info = _input_info(input_name, input_info, cals)
    if title is None:
        title = "Magnetometer calibration report" + (f" — {info['name']}" if info.get("name") else "")
    created = created or datetime.now(timezone.utc).isoformat(timespec="seconds")
    page = build_html(
        view,
        figures,
        title=title,
        input_info=info,
        created=created,
        table_interval_s=float(table_interval_s),
        nums=nums,
        verdicts=verdicts,
        selected=selection.index,
        card=card,
        score=score,
        downloads=files,
        swing=swing,
        meta=meta,
    )
    return RenderedReport(page, figures, view, verdicts, selection, card, swing, files)


def _calibrations(calibrations, calibration_files: list | None) -> list[Calibration]:
    """The calibrations to draw, each with the file it was read from (``provenance["saved_as"]``).

    A segmented fit (``seamag.calibrate`` returns its PiecewiseCalibration) is drawn as its
    stitched output on this record: the representative segment carrying every segment, as its
    file loads.
    """
    cals = [
        c.as_calibration() if isinstance(c, PiecewiseCalibration) and c.mode == "piecewise-time" else c
        for c in calibrations
    ]
    if calibration_files is not None:
        cals = [
            c if f is None else c.with_updates(provenance={**(c.provenance or {}), "saved_as": str(f)})
            for c, f in zip(cals, list(calibration_files) + [None] * len(cals))
        ]
    return cals


def _swing_of(view: RecordView, sel: MethodView | None, fvec: np.ndarray | None) -> SwingTable | None:
    """The compass swing table of the selected calibration (None without one, or where it cannot be made)."""
    if sel is None:
        return None
    try:
        return swing_table(view.b_raw, sel.corrected, attitude=view.attitude, field_ned=fvec)
    except (ValueError, np.linalg.LinAlgError, FloatingPointError):
        return None


def _noise_of(noise: float | None, sel: MethodView | None) -> tuple[float | None, str]:
    """The histogram's noise σ and its source: as given, else the noise measured apart from the fit.

    The model check's noise level (``metrics["model_check"]["predicted_std"]``,
    :func:`seamag.diagnostics.noise_level` carried to the corrected total field) is measured from
    the readings' sample-to-sample differences, not from the fit's residual, so a histogram wider
    than its Gaussian shows the misfit; a Gaussian of the residual's own σ never could.
    """
    if noise is not None or sel is None:
        return noise, "given"
    check = (sel.cal.metrics or {}).get("model_check") or {}
    level = check.get("predicted_std")
    if (
        isinstance(level, (int, float))
        and math.isfinite(level)
        and level > 0
        and (check.get("noise") or {}).get("reliable", True)
    ):
        return float(level), "the sensor's noise measured from the readings, apart from the fit"
    return None, "not measured (no independent noise level)"


def _downloads(
    view: RecordView, sel: MethodView | None, nums: Numbers, table_interval_s: float, card: Verdict
) -> list[Download]:
    """The page's downloads: residuals and Table 1 as CSV, the selected calibration, the verdict as JSON."""
    files = [residuals_csv(view, sel, nums), table1_csv(view, table_interval_s, nums)]
    if sel is not None:
        files.append(
            Download(
                f"{sel.label.replace(' ', '').replace('#', '_')}.cal.json",
                "application/json",
                sel.cal.to_json() + "\n",
                "the selected calibration file (seamag apply and report read it)",
            )
        )
    files.append(
        Download(
            "verdict.json",
            "application/json",
            json.dumps(card.to_dict(), indent=2) + "\n",
            "the verdict card and the method verdicts as JSON",
        )
    )
    return files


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
    meta: dict | None = None,
    field_ned: ArrayLike | None = None,
    survey_tilt_deg: float = SURVEY_TILT_DEG,
    noise: float | None = None,
    checks: list[dict] | None = None,
    holdout: int | None = None,
    calibration_files: list | None = None,
    progress: Progress | None = None,
    terms: dict | None = None,
) -> Path:
    """Write the calibration report as one self-contained HTML file.

    Parameters
    ----------
    path : path-like
        The HTML file to write (atomically; never replaced unless ``overwrite``).
    b_raw : array_like, shape (n, 3)
        Raw readings, in the calibrations' units (nT by default).
    calibrations : list of Calibration
        One or more results (any methods); each is applied to ``b_raw``. A segmented fit's
        :class:`~seamag.PiecewiseCalibration` is drawn as its stitched output on ``b_raw``.
    reference : float or array_like, shape (n,), or None
        Reference total field ``F`` (same units). None: the first calibration's
        recorded ``reference["total"]``.
    t_s : array_like, shape (n,), optional
        Record time, seconds. Without it the time axes are sample numbers.
    attitude : array_like, shape (n, 3), optional
        Roll, pitch, heading in degrees: the heading for the residual against
        heading and the swing table, roll and pitch for the manoeuvre's tilt.
    title : str, optional
        Page title (default names the input).
    input_name : str, optional
        Input file name for the provenance.
    overwrite : bool
        Replace existing files.
    png_dir : path-like, optional
        Also write every figure as ``<id>.png`` into this folder (created if missing): the page's
        figures drawn through matplotlib (imported only then).
    table_interval_s : float
        Spacing of the Table-1 samples, seconds of record time.
    input_info : dict, optional
        More provenance of the input: ``path``, ``sha256``, ``rows``, ``dropped_rows``,
        ``start``, ``end`` (first/last absolute time).
    convergence_axis : {"iterations", "evaluations"}
        x axis of the convergence figure (Figs. 10/11).
    meta : dict of str to str, optional
        Metadata fields shown under the title and in the provenance (``vehicle``, ``sensor``,
        ``dive``, ``operator`` or any other; :func:`seamag.report.parse_meta` reads ``KEY=VALUE``).
    field_ned : array_like, shape (3,), optional
        Reference field vector (NED, data units) for the predicted error at the survey
        attitudes and the declination of the swing table; default the calibrations'
        ``reference["field_ned"]`` (IGRF at ``--site``).
    survey_tilt_deg : float
        Survey attitudes of the card's prediction: pitch and roll within ± this (degrees).
    noise : float, optional
        Stated noise of the total field (data units) for the residual histogram; default the
        noise the model check measured from the readings apart from the fit (none: no Gaussian).
    checks : list of dict, optional
        Checks of the calibration on other data for the card: ``name``, ``rmse``, optional
        ``true_rmse`` and ``what`` (e.g. the demo's survey lines and tumble).
    holdout : int, optional
        Score the selected calibration's method on this many held-out time blocks
        (:func:`seamag.holdout_check`) for the card; default: the score the calibration
        recorded (``calibrate --holdout``), if any.
    calibration_files : list of path-like or None, optional
        The file each calibration was saved as (same order), for the provenance.
    progress : callable, optional
        ``progress(step, done, total)`` before each rendering step.
    terms : dict, optional
        ``state`` (column name → array), ``temperature``, ``times``: the columns a calibration
        with state or temperature terms needs to correct the record; adds the moving-field figure.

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
        meta=meta,
        field_ned=field_ned,
        survey_tilt_deg=survey_tilt_deg,
        noise=noise,
        checks=checks,
        holdout=holdout,
        calibration_files=calibration_files,
        progress=progress,
        terms=terms,
    )
    if png_path is not None:
        png_path.mkdir(parents=True, exist_ok=True)
        targets = {key: png_path / f"{key}.png" for key in report.figures}
        for target in targets.values():
            check_writable(target, overwrite=overwrite)
        for key, target in targets.items():
            with atomic_write(target, overwrite=overwrite, mode="wb") as fh:
                fh.write(report.figures[key].png_image())
    with atomic_write(out, overwrite=overwrite) as fh:
        fh.write(report.html)
    return out
