"""``seamag apply``: a calibration file applied to a record, streamed in chunks."""

from __future__ import annotations

import logging

import click

from ._app import cli
from ._options import columns_option, input_format_options, overwrite_option, units_option, verbosity_options

log = logging.getLogger("seamag")


@cli.command()
@click.argument("calibration", type=click.Path(dir_okay=False))
@click.argument("input", type=click.Path(dir_okay=False))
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
@units_option
@input_format_options
@overwrite_option
@verbosity_options
def apply(calibration, input, output, columns, drop_missing, piece, units, delimiter, decimal, overwrite):
    """Apply CALIBRATION (JSON) to INPUT; write every input column plus x_cal, y_cal, z_cal, f_cal.

    Streams the file in chunks, so its size is not limited by memory. INPUT's unit (--units,
    else its column names, else nT) must be the calibration's: another unit is refused (exit 3).
    A per-dive file (several dives calibrated together) applies INPUT's dive; a piecewise-time
    file (ellipsoid-segmented) corrects each row with the segment its time falls in (rows outside
    every segment get empty cells).
    """
    from .._calibration import PiecewiseCalibration
    from .._units import check_data_units
    from .._workflow import calibration_for, corrected_columns
    from ..io import append_columns, plan_outputs
    from ..io._named import term_reader

    plan_outputs(inputs=[calibration, input], outputs=[output], overwrite=overwrite)
    cal = calibration_for(calibration, input, piece=piece)
    by_time = isinstance(cal, PiecewiseCalibration)
    checked = []
    terms = term_reader(cal, input, columns=columns, units=units, delimiter=delimiter, decimal=decimal)

    def compute(chunk):
        if not checked:  # the first chunk: before anything is written
            check_data_units(
                cal.units, chunk, reference_total=cal.reference.get("total"), calibration=calibration, data=input
            )
            checked.append(True)
        if by_time:
            return corrected_columns(cal, chunk.b, t_s=chunk.t_s, rows=chunk.row_numbers)
        if terms is not None:
            return corrected_columns(cal, chunk.b, **terms(chunk))
        return corrected_columns(cal, chunk.b)

    append_columns(
        input,
        output,
        compute,
        columns=columns,
        units=units,
        delimiter=delimiter,
        decimal=decimal,
        overwrite=overwrite,
        allow_missing=drop_missing,
    )
    log.info("wrote %s", output)
