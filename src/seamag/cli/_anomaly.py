"""``seamag anomaly``: the magnetic anomaly along a survey track, its 1σ, and the survey-line checks."""

from __future__ import annotations

import click

from ._app import body
from ._options import (
    columns_option,
    input_format_options,
    json_option,
    overwrite_option,
    streams_option,
    units_option,
    verbosity_options,
)


@click.command()
@click.argument("calibration", type=click.Path(dir_okay=False))
@click.argument("survey", type=click.Path())
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False),
    default=None,
    help="Anomaly file: .csv, .parquet or .nc (NetCDF) ('-': CSV on stdout).",
)
@click.option(
    "--variation",
    default=None,
    metavar="FILE",
    help="Observatory (IAGA-2002) or base-station CSV whose variation is subtracted.",
)
@click.option(
    "--variation-quiet",
    default=None,
    metavar="START,END",
    help="The quiet interval (UTC) whose median is the variation's level (default: the record's median).",
)
@click.option(
    "--variation-std",
    type=click.FloatRange(min=0.0),
    default=None,
    metavar="NT",
    help="1σ of the variation at the vehicle, nT (default 1 nT + 2 nT per 100 km from the station).",
)
@click.option("--date", default=None, metavar="YYYY-MM-DD", help="Date of a time column in seconds (UTC).")
@click.option("--piece", default=None, metavar="NAME", help="Per-dive calibration: the dive to apply.")
@click.option("--line-column", default="line", show_default=True, help="The survey's line-number column, if any.")
@click.option("--no-level", "no_level", is_flag=True, help="Do not level the lines on their crossovers.")
@click.option(
    "--allow-large-anomaly",
    is_flag=True,
    help="Write the anomaly even when its median is beyond 5 % of the field + 3× the calibration's expected error "
    "(a calibration that does not fit the survey; docs/anomaly.md).",
)
@click.option(
    "--report",
    "report_path",
    type=click.Path(dir_okay=False),
    default=None,
    metavar="PATH",
    help="Also write the survey's HTML page (the calibration used, the anomaly along the track, the map, the line "
    "checks), with -o's file or neither.",
)
@click.option(
    "--format", "fmt", type=click.Choice(["csv", "parquet", "netcdf"]), default=None, help="Default: from -o's name."
)
@columns_option
@streams_option
@units_option
@input_format_options
@json_option
@overwrite_option
@verbosity_options
def anomaly(**params):
    """The magnetic anomaly along SURVEY corrected by CALIBRATION, with its 1σ and the line checks.

    ΔT = |B_cal| − F_IGRF(position, time) − variation (and the vector anomaly in NED with attitude and a
    vector calibration); each sample's 1σ from the calibration's covariance, the variation's
    uncertainty and the noise. Prints the crossover differences before and after levelling, the
    heading error and a per-heading table. The calibration must fit the survey: an anomaly whose
    median is beyond 5 % of the field plus 3× the calibration's expected error is refused (exit 3)
    unless --allow-large-anomaly; a corrected |B| away from the reference and a variation station
    over 1 000 km away are warned about, even with -q. --report PATH also writes the survey's page
    (self-contained HTML): it and -o's file land together or neither does. docs/anomaly.md.

    Example: seamag anomaly dive3.cal.json survey.csv --variation bou20141101vmin.min -o anomaly.nc
    """
    body(__name__).run(**params)
