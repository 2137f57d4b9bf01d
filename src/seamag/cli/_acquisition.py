"""``seamag convert``: frame files and logs → the CSV seamag reads (``live`` is in :mod:`seamag.cli._live`)."""

from __future__ import annotations

import click

from .._declared import LOG_FILES, LOG_FORMATS
from ._app import body
from ._options import overwrite_option, streams_option, verbosity_options

_CONFIG_HELP = "Sensor file (JSON, see seamag/data/sensor_example.json). Default: the nominal sensor."


@click.command()
@click.argument("frames", metavar="FRAMES|LOG", type=click.Path())
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False),
    required=True,
    help="CSV to write ('-': stdout; a name ending .gz, .bz2 or .xz: compressed).",
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(("frames",) + LOG_FORMATS),
    default=None,
    help=f"What the input is. Default: from its first bytes ({', '.join(LOG_FILES.values())}), else an MCU "
    "frame stream.",
)
@streams_option
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None, help=_CONFIG_HELP)
@overwrite_option
@verbosity_options
@click.pass_context
def convert(ctx, **params):
    """Turn an MCU frame stream or SD-card log, or an autopilot/robot/array log, into the CSV seamag reads.

    Frames (ADS1256 codes): t (s), x, y, z (nT), seq; damaged frames are skipped (never turned into rows) and
    the counts of decoded, missing, damaged and out-of-sequence frames go to stderr.

    Logs (ArduPilot DataFlash, PX4 ULog, ROS bags, HDF5, NetCDF, Parquet; docs/logs.md; needs seamag[logs]):
    t or time (UTC, from the GPS where the log has no other), mag_x_nT, mag_y_nT, mag_z_nT (raw: an ArduPilot
    log's onboard calibration is undone), roll, pitch, heading (deg), lat, lon (deg), depth (m, = -altitude)
    from the GPS fixes, and state columns (bat_current_A, rcou_N, actuator_output_N, temperature), all on
    the magnetometer's timestamps (attitude by SLERP, position and states linearly).

    FRAMES may be - (standard input: a pipe from a serial or network reader); a log must be a file.

    Example: seamag convert dive3.bin -o dive3.csv --config sensor.json
    """
    body(__name__).run(ctx, **params)
