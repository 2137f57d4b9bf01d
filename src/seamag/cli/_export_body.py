"""``seamag export``'s work: a calibration file as the autopilot's or the robot's own parameters.

Its options and help are declared in :mod:`seamag.cli._export` (click alone: ``--help`` imports no numpy).
"""

from __future__ import annotations

import logging

from .._calibration_load import load_calibration
from .._piecewise import PiecewiseCalibration
from ..errors import SeamagError, UsageError
from ..export import export_calibration, write_export
from ..io import plan_outputs
from ..workflow import repeated_verdict
from ..workflow._verdict import says_wrong
from . import in_flags
from ._options import echo_json

log = logging.getLogger("seamag")


def run(
    calibration,
    to,
    compass,
    output,
    orientation,
    current_orientation,
    readings,
    motor,
    device_id,
    offsets_max,
    rotation_tolerance,
    node,
    force,
    as_json,
    overwrite,
) -> None:
    """The command's work (``seamag export --help`` says what it does)."""
    if as_json and output == "-":
        raise UsageError("--json prints the result on stdout: give -o FILE for the parameter file")
    plan_outputs(inputs=[calibration], outputs=[output], overwrite=overwrite)
    cal = load_calibration(calibration)
    if isinstance(cal, PiecewiseCalibration):
        raise UsageError(
            f"{calibration}: a {cal.mode} calibration holds several corrections and a firmware takes one; "
            "calibrate the record as one piece to export it"
        )
    try:
        result = export_calibration(
            cal, to, compass=compass, orientation=orientation, current_orientation=current_orientation,
            readings=readings, motor=motor, device_id=device_id, offsets_max=offsets_max,
            rotation_tolerance=rotation_tolerance, node=node, force=force,
        )  # fmt: skip
    except SeamagError as exc:
        raise exc.reworded(f"{calibration}: {exc}") from None
    verdict, lines = repeated_verdict(cal, calibration)  # after the refusals: an error is the one line said
    for k, line in enumerate(lines):
        log.log(logging.ERROR if k == 0 and says_wrong(verdict) else logging.WARNING, "%s", line)
    if result.finding is not None:
        log.warning("%s: orientation: %s", calibration, _spelt(result.finding.message))
    for w in result.warnings:
        if not w.startswith("exported by force"):  # the verdict's line above says it
            log.warning("%s: %s", calibration, _spelt(w))
    write_export(result, output, overwrite=overwrite)
    if output != "-":
        log.info("wrote %s (%d parameters)", output, len(result.parameters))
    if as_json:
        echo_json(result.to_dict())


def _spelt(message: str) -> str:
    """``message`` with the settings it names (:class:`seamag.export.Named`) spelt as their flags."""
    settings = getattr(message, "settings", ())
    return in_flags(UsageError(str(message), setting=settings)) if settings else str(message)
