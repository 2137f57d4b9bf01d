"""``seamag apply``: a calibration file applied to a record, streamed in chunks."""

from __future__ import annotations

import click

from ._app import body
from ._options import (
    columns_option,
    input_format_options,
    overwrite_option,
    streams_option,
    units_option,
    verbosity_options,
)


@click.command()
@click.argument("calibration", type=click.Path(dir_okay=False))
@click.argument("input", type=click.Path())
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False),
    required=True,
    help="Corrected CSV to write ('-': stdout; .gz, .bz2, .xz: compressed).",
)
@columns_option
@click.option(
    "--drop-missing", is_flag=True, help="Keep rows with missing values, leaving their corrected cells empty."
)
@click.option(
    "--piece",
    default=None,
    metavar="NAME|representative|by-time",
    help="Per-dive calibration: the dive whose offset to apply (default: the one named like INPUT). "
    "Piecewise-time (segmented): 'representative' applies its best whole-record segment to other data; "
    "default: each row of the segmented record by its time ('by-time' for a copy under another name).",
)
@streams_option
@units_option
@input_format_options
@overwrite_option
@verbosity_options
def apply(**params):
    """Apply CALIBRATION (JSON) to INPUT; write every input column plus x_cal, y_cal, z_cal, f_cal.

    Streams the file in chunks, so its size is not limited by memory. INPUT's unit (--units,
    else its column names, else nT) must be the calibration's: another unit is refused (exit 3).
    A per-dive file (several dives calibrated together) applies INPUT's dive; a piecewise-time
    file (ellipsoid-segmented) corrects each row with the segment its time falls in (rows outside
    every segment get empty cells).

    INPUT may be a log (ArduPilot .bin, PX4 .ulg, ROS bag or its folder, HDF5, NetCDF, Parquet;
    docs/logs.md): it is read as seamag convert writes it (and as calibrate reads it), and the
    output holds that table's columns plus the corrected ones.

    The exit code is 0 whatever the calibration's verdict; a reject verdict, and a corrected field
    that departs from the calibration's reference (another sensor), are said on stderr even with -q.
    """
    body(__name__).run(**params)
