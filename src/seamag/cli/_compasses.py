"""``seamag compasses``: every compass of an autopilot log calibrated in one run, compared, and the best picked."""

from __future__ import annotations

import click

from .._declared import ANGLE_THRESHOLD_DEG
from ._app import body
from ._options import FINITE, json_option, overwrite_option, streams_option, verbosity_options


@click.command()
@click.argument("log", type=click.Path(exists=True, dir_okay=False))
@click.option("--reference", type=FINITE, default=None, metavar="F", help="Total field, nT (magnitude fits).")
@click.option("--field-ned", default=None, metavar="N,E,D", help="Field vector, nT (with --method vector).")
@click.option("--method", default="lm", show_default=True, help="Estimator for every compass (as calibrate's).")
@click.option(
    "--threshold",
    type=FINITE,
    default=ANGLE_THRESHOLD_DEG,
    show_default=True,
    help="Angle between two compasses' fields beyond which they disagree, degrees.",
)
@streams_option
@click.option("-o", "--out", default=None, metavar="DIR", help="Write DIR/<log>.<compass>.cal.json for each.")
@overwrite_option
@json_option
@verbosity_options
def compasses(**params):
    """Calibrate every compass of an ArduPilot or PX4 LOG, compare them, and pick the best."""
    body(__name__).run(**params)
