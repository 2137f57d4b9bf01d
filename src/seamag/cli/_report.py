"""``seamag report``: the HTML report of one or more calibrations applied to a record."""

from __future__ import annotations

import logging

import click

from ._app import body
from ._options import (
    columns_option,
    input_format_options,
    overwrite_option,
    report_meta_options,
    streams_option,
    units_option,
    verbosity_options,
)

log = logging.getLogger("seamag")


@click.command()
@click.argument("calibrations", nargs=-1, required=True, type=click.Path(dir_okay=False), metavar="CAL.json...")
@click.argument("input", type=click.Path())
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True, help="HTML file to write.")
@click.option(
    "--png",
    "png_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="Also write every figure as a PNG into this folder.",
)
@columns_option
@click.option(
    "--reference",
    type=float,
    default=None,
    help="Reference total field (data units). Default: the one the calibration recorded.",
)
@report_meta_options
@click.option(
    "--survey-tilt",
    type=click.FloatRange(min=0, max=90),
    default=10.0,
    show_default=True,
    metavar="DEG",
    help="The verdict's prediction: the error at pitch and roll within ±DEG over all headings "
    "(needs the reference field vector the calibration recorded, e.g. from --site).",
)
@click.option(
    "--noise",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    metavar="SIGMA",
    help="Stated noise of the total field (data units) for the residual histogram (default: the fit's residual).",
)
@click.option(
    "--holdout",
    type=click.IntRange(min=2),
    default=None,
    metavar="K",
    help="Score the selected calibration's method on K held-out time blocks for the verdict (refits K times).",
)
@click.option(
    "--table-interval",
    type=click.FloatRange(min=0, min_open=True),
    default=10.0,
    show_default=True,
    help="Spacing of the Table-1 samples, seconds of record time.",
)
@click.option(
    "--convergence-axis",
    type=click.Choice(["iterations", "evaluations"]),
    default="iterations",
    show_default=True,
    help="x axis of Fig. 10/11 (evaluations: fair between methods whose iterations cost differently).",
)
@click.option("--drop-missing", is_flag=True, help="Drop rows with empty/NaN values instead of stopping.")
@streams_option
@units_option
@input_format_options
@overwrite_option
@verbosity_options
@click.pass_context
def report(ctx, **params):
    """Write a self-contained HTML report of CAL.json (one or more) applied to INPUT.

    The page opens with a verdict (accept, use with care or reject: the selected calibration,
    the reasons, the predicted error at ±--survey-tilt degrees, what to do next) and a quality
    scorecard; then downloads (residuals and Table 1 as CSV, the calibration, a parameter
    block), the paper's figures and table, the heading deviation and compass swing table,
    the residual histogram and map, coverage, identifiability, parameters and provenance.
    It loads nothing from the network. INPUT's unit (--units, else its column names, else
    nT) must be the calibrations' unit: another unit is refused (exit 3). INPUT may be a log
    (ArduPilot .bin, PX4 .ulg, ROS bag or its folder, HDF5, NetCDF, Parquet; docs/logs.md), read as
    calibrate reads it.

    Example: seamag report dive3.cal.json dive3.csv -o dive3-report.html --meta vehicle=AUV-3 --meta dive=3
    """
    body(__name__).run(ctx, **params)
