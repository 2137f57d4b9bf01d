"""``seamag apply``: a calibration file applied to a record, streamed in chunks."""

from __future__ import annotations

import logging

import click

from ._app import cli
from ._options import (
    columns_option,
    input_format_options,
    overwrite_option,
    streams_option,
    units_option,
    verbosity_options,
)

log = logging.getLogger("seamag")


@cli.command()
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
def apply(calibration, input, output, columns, drop_missing, piece, streams, units, delimiter, decimal, overwrite):
    """Apply CALIBRATION (JSON) to INPUT; write every input column plus x_cal, y_cal, z_cal, f_cal.

    Streams the file in chunks, so its size is not limited by memory. INPUT's unit (--units,
    else its column names, else nT) must be the calibration's: another unit is refused (exit 3).
    A per-dive file (several dives calibrated together) applies INPUT's dive; a piecewise-time
    file (ellipsoid-segmented) corrects each row with the segment its time falls in (rows outside
    every segment get empty cells).

    INPUT may be a log (ArduPilot .bin, PX4 .ulg, ROS bag or its folder, HDF5, NetCDF, Parquet;
    docs/logs.md): it is read as seamag convert writes it (and as calibrate reads it), and the
    output holds that table's columns plus the corrected ones.
    """
    from .._workflow import calibration_for
    from ..io import plan_outputs
    from ..io.logs import record_table

    plan_outputs(inputs=[calibration, input], outputs=[output], overwrite=overwrite)
    cal = calibration_for(calibration, input, piece=piece)
    fitted = ((cal.provenance or {}).get("input") or {}).get("streams")
    with record_table(input, streams=streams, delimiter=delimiter, decimal=decimal, fitted_streams=fitted) as (
        table,
        delim,
        dec,
    ):
        _apply_table(cal, calibration, table, input, output, columns, drop_missing, units, delim, dec, overwrite)
    log.info("wrote %s", output)


def _apply_table(cal, calibration, path, name, output, columns, drop_missing, units, delimiter, decimal, overwrite):
    """Correct the delimited table ``path`` chunk by chunk into ``output`` (``name``: INPUT, for messages)."""
    from .._calibration import PiecewiseCalibration
    from .._units import check_data_units
    from .._workflow import corrected_columns
    from ..io import append_columns
    from ..io._named import term_reader

    by_time = isinstance(cal, PiecewiseCalibration)
    checked = []
    terms = term_reader(cal, path, columns=columns, units=units, delimiter=delimiter, decimal=decimal)

    def compute(chunk):
        if not checked:  # the first chunk: before anything is written
            check_data_units(
                cal.units, chunk, reference_total=cal.reference.get("total"), calibration=calibration, data=name
            )
            checked.append(True)
        if by_time:
            return corrected_columns(cal, chunk.b, t_s=chunk.t_s, rows=chunk.row_numbers)
        if terms is not None:
            return corrected_columns(cal, chunk.b, **terms(chunk))
        return corrected_columns(cal, chunk.b)

    append_columns(
        path,
        output,
        compute,
        columns=columns,
        units=units,
        delimiter=delimiter,
        decimal=decimal,
        overwrite=overwrite,
        allow_missing=drop_missing,
    )
