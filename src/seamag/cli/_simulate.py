"""``seamag simulate``: a calibration manoeuvre with known truth, or the files of a survey or a compensation box."""

from __future__ import annotations

import click

from .._declared import (
    FILE_SCENARIOS,
    SCENARIOS,
)
from ._app import body
from ._options import POSITIVE, overwrite_option, seed_option, verbosity_options


@click.command()
@click.argument("scenario", type=click.Choice([*SCENARIOS, *FILE_SCENARIOS]))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False),
    required=True,
    help="CSV to write (anomaly-survey: the survey; compensation-box: the box).",
)
@seed_option
@click.option(
    "--duration",
    type=POSITIVE,
    default=None,
    help="Record length, s (default per scenario; anomaly-survey: the calibration manoeuvre's, 600).",
)
@click.option(
    "--rate", type=POSITIVE, default=None, help="Sample rate, Hz (default 10; anomaly-survey: the survey's, 1)."
)
@click.option(
    "--manoeuvre",
    "manoeuvre_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="anomaly-survey: the calibration manoeuvre's CSV (default OUTPUT's name + -manoeuvre.csv).",
)
@click.option(
    "--observatory",
    "observatory_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="anomaly-survey: the observatory's IAGA-2002 day (default sim20190101vmin.min beside OUTPUT).",
)
@click.option(
    "--truth",
    type=click.Path(dir_okay=False),
    default=None,
    help="Also write the truth (W, h, R, field; the anomaly per row; the box's coefficients) as JSON.",
)
@click.option(
    "--lag",
    "lag_s",
    type=float,
    default=0.0,
    show_default=True,
    metavar="SECONDS",
    help="Magnetometer late by this much relative to the attitude columns: the row stamped t measures the field "
    "at the attitude of t - SECONDS (negative: early). Rows whose t - SECONDS is outside the record are dropped.",
)
@click.option(
    "--temperature",
    "temperature_c",
    default=None,
    metavar="START,END",
    help="descent: sensor temperature at the start and end of the record, degC (default 20,2; 2,2 gives a "
    "record at 2 degC for a held-out check).",
)
@click.option(
    "--frames",
    "frames_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Also write the record as an MCU frame stream (ADS1256 codes; docs/acquisition.md).",
)
@click.option(
    "--corrupt",
    type=click.FloatRange(0, 1),
    default=0.0,
    show_default=True,
    help="With --frames: fraction of frames to damage (flipped, dropped or inserted bytes).",
)
@click.option(
    "--state-lag",
    "state_lag",
    default=None,
    metavar="COL=SECONDS[,COL=…]",
    help="thrusters: log a current column late by SECONDS (its sample at t holds the current of t - SECONDS).",
)
@overwrite_option
@verbosity_options
def simulate(**params):
    """Simulate a calibration manoeuvre with known truth.

    Or the files of a survey with its observatory (anomaly-survey) or of a compensation box (compensation-box).

    Scenarios: paper-spin, tumble, survey, level-spin, tilted-spin; thrusters (current_1..current_4 columns, A)
    and descent (temperature column, degC) for the state and temperature terms; --lag for any of them.
    --truth writes W, h, the state coefficients (nT/A), the temperature law and the lag.

    anomaly-survey writes a survey over a buried dipole on a day of diurnal variation (-o), the calibration
    manoeuvre before it (--manoeuvre) and the observatory's day (--observatory): seamag calibrate
    MANOEUVRE --igrf-track --variation OBSERVATORY, then seamag anomaly CAL SURVEY --variation OBSERVATORY.
    compensation-box writes a Tolles-Lawson compensation box for seamag compensate.

    The files and --truth are written together: all of them, or (on an error or a signal) none.
    """
    body(__name__).run(**params)
