"""``seamag export``: a calibration file as the autopilot's or the robot's own parameters."""

from __future__ import annotations

import click

from .._declared import DEFAULT_ROTATION_TOLERANCE_DEG, TARGETS
from ._app import body
from ._options import FINITE, POSITIVE, json_option, overwrite_option, verbosity_options


@click.command()
@click.argument("calibration", type=click.Path(dir_okay=False))
@click.option(
    "--to", "to", type=click.Choice(list(TARGETS)), required=True,
    help="ardupilot: .param (NAME,VALUE; Mission Planner, MAVProxy); px4: QGroundControl .params; ros: YAML.",
)  # fmt: skip
@click.option(
    "--compass", type=int, default=1, show_default=True,
    help="Which compass, from 1: ArduPilot COMPASS_OFS (1), OFS2 (2), OFS3 (3); PX4 CAL_MAG0 (1) to CAL_MAG3 (4).",
)  # fmt: skip
@click.option(
    "-o", "--output", type=click.Path(dir_okay=False), default="-", show_default=True,
    help="The parameter file to write ('-': stdout).",
)  # fmt: skip
@click.option(
    "--orientation", is_flag=True,
    help="Also write the orientation a vector fit finds (COMPASS_ORIENTn / CAL_MAGn_ROT).",
)  # fmt: skip
@click.option(
    "--current-orientation", type=int, default=None, metavar="N",
    help="The orientation parameter on the vehicle now (a rotation number; default: the calibration's log's): "
    "checked against the fit.",
)  # fmt: skip
@click.option(
    "--readings", type=click.Choice(["rotated", "sensor"]), default=None,
    help="The calibration's readings were in the vehicle's frame (rotated) or the sensor's own axes (sensor). "
    "Default: from the calibration file, which records the rotation of a PX4 or ArduPilot log read in the "
    "vehicle's frame (mapped back, and --current-orientation taken from it); else rotated by "
    "--current-orientation for ardupilot, sensor for px4.",
)  # fmt: skip
@click.option(
    "--motor", type=click.Choice(["current", "throttle"]), default=None,
    help="What the calibration's state column is (default: from its name).",
)  # fmt: skip
@click.option("--device-id", type=int, default=None, help="PX4: CAL_MAGn_ID to write (the sensor's device id).")
@click.option(
    "--offsets-max", type=POSITIVE, default=1800.0, show_default=True,
    help="ArduPilot: COMPASS_OFFS_MAX on the vehicle, milligauss.",
)  # fmt: skip
@click.option(
    "--rotation-tolerance", type=FINITE, default=DEFAULT_ROTATION_TOLERANCE_DEG, show_default=True,
    help="Degrees of rotation left to no parameter before the export says so.",
)  # fmt: skip
@click.option("--node", default=None, help="ROS: the node the parameters are for (default /**: every node).")
@click.option(
    "--force", is_flag=True,
    help="Export a calibration whose verdict is reject: its correction is known to be wrong or unsupported, and on "
    "a vehicle it can leave the compass further off than no calibration (docs/export.md). Never a refused one.",
)  # fmt: skip
@json_option
@overwrite_option
@verbosity_options
def export(**params):
    """Write CALIBRATION (JSON) as the firmware's own parameters: ArduPilot, PX4 or ROS.

    Each convention is the firmware's own (docs/export.md): ArduPilot adds COMPASS_OFS (mG)
    before its symmetric matrix; PX4 subtracts CAL_MAGn_OFF (gauss); ROS takes the bias in
    tesla. The rotation part of the matrix, which the firmwares' symmetric matrices cannot
    hold, is reported on stderr with the nearest orientation number; a term the firmware has
    no equivalent for (temperature drift, several state columns) is refused by name (exit 2),
    a value beyond the firmware's limits too (exit 4), and so is a calibration whose verdict is
    reject unless --force is given. With --json the result goes to stdout and the file to -o.
    """
    body(__name__).run(**params)
