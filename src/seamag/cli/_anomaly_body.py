"""``seamag anomaly``'s work: the magnetic anomaly along a survey track, its 1σ, and the survey-line checks.

Its options and help are declared in :mod:`seamag.cli._anomaly` (click alone: ``--help`` imports no numpy).
"""

from __future__ import annotations

import logging
import math

import click

from ..errors import UsageError
from ..io import output_set
from ..report._format import sig
from ..report._survey_page import write_survey_page
from ..workflow import anomaly_file
from ._options import (
    echo_json,
)

log = logging.getLogger("seamag")


def run(
    calibration,
    survey,
    output,
    variation,
    variation_quiet,
    variation_std,
    date,
    piece,
    line_column,
    no_level,
    allow_large_anomaly,
    report_path,
    fmt,
    columns,
    streams,
    units,
    delimiter,
    decimal,
    as_json,
    overwrite,
) -> None:
    """The command's work (``seamag anomaly --help`` says what it does)."""
    if output == "-" and as_json:
        raise UsageError("-o - and --json both print on stdout; give -o a file name, or leave out --json")
    with output_set():  # the anomaly file and the --report page land together, or neither
        done = anomaly_file(
            calibration, survey, output, variation=variation, variation_quiet=variation_quiet,
            variation_std=variation_std, date=date, columns=columns, units=units, delimiter=delimiter,
            decimal=decimal, piece=piece, line_column=line_column, level=not no_level, format=fmt,
            overwrite=overwrite, streams=streams, allow_large_anomaly=allow_large_anomaly, report=report_path,
        )  # fmt: skip
        if report_path is not None:
            write_survey_page(report_path, done, calibration=calibration, survey=survey, overwrite=overwrite)
    for line in done.said:
        log.warning("%s", line)
    for line in done.warnings:  # the output may be wrong: not progress, so -q keeps it
        log.error("warning: %s", line)
    result, checks = done.result, done.checks
    if done.path is not None and output != "-":
        log.info("wrote %s", done.path)
    if report_path is not None:
        log.info("wrote %s", report_path)
    if as_json:
        summary = {**result.summary(), "warnings": list(done.warnings)}
        summary["notes"] = summary["notes"] + list(done.notes)
        echo_json(_plain({"anomaly": summary, "line_checks": checks.to_dict()}))
        return
    if output == "-":
        return
    s, u = result.summary(), result.units
    click.echo(
        f"{survey}: {s['n_samples']} samples; anomaly {sig(s['anomaly_min'])} to {sig(s['anomaly_max'])} {u}, "
        f"1σ median {sig(s['sigma_median'])} {u} (calibration {sig(s['sigma_calibration_median'])}, variation "
        f"{sig(s['sigma_variation'])}, noise {sig(s['sigma_noise'])}); common level ±{sig(s['sigma_level'])} {u} "
        "(the calibration's reference)"
    )
    var = s["variation"]
    if var is not None:
        where = f", {sig(var['distance_km'])} km away" if var.get("distance_km") is not None else ""
        click.echo(
            f"variation: {var['file']} ({var['kind']} {var['station'] or ''}{where}), {var['quiet']}; "
            f"{sig(var.get('min'))} to {sig(var.get('max'))} nT over the survey"
        )
    for note in [*s["notes"], *done.notes]:
        click.echo(f"note: {note}")
    click.echo(checks.table())
    if output is None:
        click.echo("(no anomaly file written: add -o OUT.csv|.parquet|.nc to keep it)")


def _plain(obj):
    """JSON-safe: NaN and infinities as None, numpy scalars as Python numbers."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, (str, bytes)):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
