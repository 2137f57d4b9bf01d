"""``seamag live``: calibrate from the MCU's serial stream while the vehicle turns."""

from __future__ import annotations

import click

from ._app import body
from ._options import json_option, overwrite_option, reference_options, verbosity_options

_CONFIG_HELP = "Sensor file (JSON, see seamag/data/sensor_example.json). Default: the nominal sensor."


@click.command()
@click.option("--port", required=True, metavar="DEVICE", help="Serial port (/dev/ttyUSB0, COM3) or a pyserial URL.")
@click.option("--baud", type=click.IntRange(min=1), default=115200, show_default=True, help="Baud rate.")
@click.option(
    "--mavlink", is_flag=True, help="The port carries an autopilot's MAVLink (--port udp:HOST:PORT listens for UDP)."
)
@click.option(
    "--record",
    type=click.Path(dir_okay=False),
    default=None,
    help="Append every raw byte received to this file (convert it later with seamag convert).",
)
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None, help=_CONFIG_HELP)
@reference_options
@click.option(
    "--duration",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Stop after this many seconds (default: until the port closes or Ctrl-C).",
)
@click.option("--stop-when-converged", is_flag=True, help="Stop as soon as the stopping rule holds.")
@click.option(
    "--coverage",
    "coverage_target",
    type=click.FloatRange(0, 1),
    default=0.5,
    show_default=True,
    help="Stopping rule: fraction of the 72 direction cells to visit.",
)
@click.option(
    "--stable-nt",
    type=click.FloatRange(min=0, min_open=True),
    default=1.0,
    show_default=True,
    help="Stopping rule: largest change of the estimate over the last 10 s of data, nT.",
)
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False),
    default=None,
    help="At the end, calibrate all received data (batch lm) and write the calibration here.",
)
@json_option
@overwrite_option
@verbosity_options
@click.pass_context
def live(ctx, **params):
    """Calibrate live from the MCU's serial stream while the vehicle turns.

    Records the raw bytes (--record) before decoding them, shows the attitude
    coverage and a running (recursive least-squares ellipsoid) calibration,
    and says when the manoeuvre has covered enough to stop. Results go to
    stdout at the end; progress to stderr.

    Example: seamag live --port /dev/ttyUSB0 --record dive3.bin --reference 36141 -o dive3.cal.json
    """
    body(__name__).run(ctx, **params)
