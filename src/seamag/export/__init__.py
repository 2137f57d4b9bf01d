"""A calibration as the autopilot's or the robot's own parameters (``seamag export``, ``docs/export.md``).

:func:`export_calibration` turns a :class:`~seamag.Calibration` into ArduPilot's ``.param``, PX4's
(QGroundControl's) ``.params`` or ROS parameter YAML, each written from the firmware's own correction
formula, range-checked against its limits, and refusing by name what it has no equivalent for.
:func:`orientation_finding` says what a vector fit's rotation means for the sensor's orientation
parameter (``COMPASS_ORIENTn``, ``CAL_MAGn_ROT``): the nearest rotation number and its residual angle.
:func:`write_export` writes the file atomically.
"""

from __future__ import annotations

import os
from dataclasses import replace

from .._calibration import Calibration
from .._declared import TARGETS
from .._per_motor import PROVENANCE_KEY as PMOT_KEY
from .._results import Decision
from .._rotations import (
    ARDUPILOT_ROTATIONS,
    PX4_ROTATIONS,
    RotationMatch,
    euler_matrix,
    match_rotation,
    polar,
    rotation_angle_deg,
    rotation_matrix,
    rotation_name,
)
from .._trust import assess
from ..errors import NotTrustworthyError, UsageError
from ..io import atomic_write
from ._ardupilot import OFFSETS_MAX_DEFAULT, export_ardupilot, per_motor_terms
from ._common import (
    DEFAULT_ROTATION_TOLERANCE_DEG,
    FirmwareExport,
    Named,
    Parameter,
    RotationFinding,
    orientation_finding,
    prepare,
)
from ._px4 import export_px4
from ._ros import export_ros

__all__ = [
    "ARDUPILOT_ROTATIONS",
    "DEFAULT_ROTATION_TOLERANCE_DEG",
    "FirmwareExport",
    "Named",
    "PX4_ROTATIONS",
    "Parameter",
    "RotationFinding",
    "RotationMatch",
    "TARGETS",
    "euler_matrix",
    "export_calibration",
    "match_rotation",
    "orientation_finding",
    "polar",
    "rotation_angle_deg",
    "rotation_matrix",
    "rotation_name",
    "write_export",
]


def export_calibration(
    cal: Calibration,
    to: str = "ardupilot",
    *,
    compass: int = 1,
    orientation: bool = False,
    current_orientation: int | None = None,
    readings: str | None = None,
    motor: str | None = None,
    device_id: int | None = None,
    offsets_max: float = OFFSETS_MAX_DEFAULT,
    rotation_tolerance: float = DEFAULT_ROTATION_TOLERANCE_DEG,
    node: str | None = None,
    force: bool = False,
) -> FirmwareExport:
    """A calibration as one firmware's parameters.

    Parameters
    ----------
    cal : Calibration
        A single correction (``seamag.load_calibration`` of a per-dive or segmented file returns a
        :class:`~seamag.PiecewiseCalibration`: export one of its pieces).
    to : {"ardupilot", "px4", "ros"}
        The target: ArduPilot ``.param`` (milligauss), PX4/QGroundControl ``.params`` (gauss), ROS
        parameter YAML (tesla).
    compass : int
        Which compass, counted from 1: ArduPilot ``COMPASS_OFS_*`` (1), ``OFS2`` (2), ``OFS3`` (3);
        PX4 ``CAL_MAG0_*`` (1) … ``CAL_MAG3_*`` (4).
    orientation : bool
        Also write the orientation the fit finds (``COMPASS_ORIENTn`` / ``CAL_MAGn_ROT``); needs an
        attitude-aided (vector) fit. Without it the parameters are computed for the orientation in
        force (``current_orientation``, default none).
    current_orientation : int, optional
        The orientation parameter on the vehicle now (a rotation number; default: the one the calibration's
        log recorded, else none). The finding says plainly when the fit disagrees with it.
    readings : {"rotated", "sensor"}, optional
        Whether the calibration's readings were turned into the vehicle's frame (``rotated``) or are in the
        sensor's own axes (``sensor``: a fluxgate's file). Default: from the calibration's input, which
        records the rotation of a log seamag read in the vehicle's frame (``provenance["input"]["frame"]``:
        PX4's ``R = L·rot(CAL_MAGn_ROT)``, ArduPilot's ``COMPASS_ORIENTn``): then ``rotated`` by that
        rotation, mapped back (PX4: ``S = Rᵀ·W·R``, ``o = Rᵀ·h``), and ``current_orientation`` defaults to
        the recorded number. Without a record, ``rotated`` by ``current_orientation`` for ardupilot and
        ``sensor`` otherwise.
    motor : {"current", "throttle"}, optional
        What the calibration's one state column is (default: from its name). A current in amperes
        becomes ``COMPASS_MOT`` (mG/A, ``COMPASS_MOTCT`` 2) / ``CAL_MAGn_COMP`` (G/kA,
        ``CAL_MAG_COMP_TYP`` 2); a throttle from 0 to 1 ``MOTCT`` 1 / ``COMP_TYP`` 1.
    device_id : int, optional
        PX4's ``CAL_MAGn_ID`` (written only when given).
    offsets_max : float
        ArduPilot's ``COMPASS_OFFS_MAX`` on the vehicle (milligauss, default 1800).
    rotation_tolerance : float
        Degrees: a rotation left over up to this is not warned about; the nearest rotation number is
        taken as the sensor's up to this residual.
    node : str, optional
        ROS: the node whose parameters these are (default ``/**``, any node).
    force : bool
        Export a calibration whose verdict (:func:`seamag.assess`, the one trust rule) is *reject*:
        its correction is known to be wrong or unsupported by its data, and on a vehicle it can point
        the compass further off than no calibration at all. The file's header then says so. A
        *refused* one (outside the physical region) is never exported.

    Returns
    -------
    FirmwareExport
        The parameters, the file text, the rotation left over and the orientation finding.

    Raises
    ------
    UsageError
        An unknown target or compass; a term the target cannot hold (temperature, several or lagged
        state columns, derivative terms; any state for ROS; per-motor terms for PX4 and ROS, and for
        ArduPilot's compass 2 or 3), named (exit code 2). A per-motor calibration (``--state per-motor``)
        is written to ArduPilot as ``COMPASS_PMOT_EN``, ``COMPASS_PMOT_EXP``, ``COMPASS_PMOTi_X/Y/Z``.
    NotTrustworthyError
        A calibration whose verdict is *reject* (without ``force``) or *refused*, a value beyond the
        firmware's limits, or a calibration outside the physical region (exit code 4).
    InputDataError
        The calibration is not in a magnetic field unit (exit code 3).

    Examples
    --------
    >>> import numpy as np
    >>> from seamag import Calibration
    >>> cal = Calibration(np.diag([1.02, 0.98, 1.0]), np.array([1200.0, -300.0, 4500.0]), units="nT",
    ...                   reference={"total": 48000.0})
    >>> out = export_calibration(cal, "ardupilot")
    >>> out.value("COMPASS_OFS_X"), out.value("COMPASS_DIA_Y")
    (-12.0, 0.98)
    """
    if not isinstance(cal, Calibration):
        raise UsageError(
            f"export takes a single calibration (seamag.Calibration), not {type(cal).__name__}: a per-dive or "
            "segmented file holds several corrections, and a firmware takes one"
        )
    if to not in TARGETS:
        raise UsageError(f"to: unknown target {to!r}; choose one of {', '.join(TARGETS)}", setting="to")
    if orientation and to == "ros":
        raise UsageError(
            "orientation: the ROS parameters have no orientation number; their full matrix holds the rotation",
            setting="orientation",
        )
    if to == "ros" and current_orientation is not None:
        raise UsageError(
            "current_orientation: the ROS parameters have no orientation number; their full matrix holds the rotation",
            setting="current_orientation",
        )
    if device_id is not None and to != "px4":
        raise UsageError(f"device_id: only PX4 takes a device id (CAL_MAGn_ID), not {to}", setting="device_id")
    if node is not None and to != "ros":
        raise UsageError(f"node: only the ROS parameters are for a node, not {to}'s", setting="node")
    if motor is not None and not (cal.state or {}).get("names"):
        raise UsageError("motor: the calibration has no state column for it to describe", setting="motor")
    if not rotation_tolerance >= 0:
        raise UsageError(f"rotation_tolerance: {rotation_tolerance!r} is not a number of degrees ≥ 0",
                         setting="rotation_tolerance")  # fmt: skip
    if not offsets_max > 0:
        raise UsageError(f"offsets_max: {offsets_max!r} is not a positive number of milligauss", setting="offsets_max")
    verdict = assess(cal)
    if verdict.decision is Decision.REFUSED or (verdict.decision is Decision.REJECT and not force):
        first = (verdict.problems or ("see its report card",))[0]
        how = (
            "a refused calibration is never exported"
            if verdict.decision is Decision.REFUSED
            else "a rejected correction can leave the vehicle's compass further off than none; give force to "
            "export it anyway"
        )
        raise NotTrustworthyError(
            f"its verdict is '{verdict.decision.value}': {first}; {how}",
            setting=() if verdict.decision is Decision.REFUSED else "force",
        )
    pmot_cal = cal if (cal.provenance or {}).get(PMOT_KEY) else None  # per-motor: COMPASS_PMOT*, ArduPilot's only
    if pmot_cal is not None:
        if to != "ardupilot":
            raise UsageError(
                f"to {to}: the calibration's per-motor terms ({', '.join(cal.state.get('names') or [])}) are "
                "ArduPilot's COMPASS_PMOT model, which the target has no equivalent of; export to ardupilot, or "
                "refit with one current or throttle column",
                setting="to",
            )
        if motor is not None:
            raise UsageError("motor: a per-motor calibration's columns are motor outputs, not one current or "
                             "throttle", setting="motor")  # fmt: skip
        cal = cal.with_updates(state={})  # the rest as any calibration; the per-motor terms apart
    prep = prepare(cal, to, motor=motor, current_orientation=current_orientation, readings=readings)
    if verdict.decision is Decision.REJECT:
        words = f"exported by force although its verdict is 'reject': {(verdict.problems or ('',))[0]}"
        prep = replace(prep, warnings=(words, *prep.warnings))
    per_motor = None if pmot_cal is None else per_motor_terms(pmot_cal, prep.w)
    if prep.slot is not None and isinstance(compass, int) and prep.slot != compass - 1:
        which = f"CAL_MAG{prep.slot}" if to == "px4" else f"compass {prep.slot + 1}"
        words = (
            f"the calibration's log read {which}, whose rotation the export maps back with; these parameters are "
            f"for compass {compass}: give compass {prep.slot + 1} if it is the same sensor"
        )
        prep = replace(prep, warnings=(*prep.warnings, words))
    if to == "ardupilot":
        return export_ardupilot(
            cal, prep, compass=compass, orientation=orientation, offsets_max=offsets_max, tolerance=rotation_tolerance,
            per_motor=per_motor,
        )  # fmt: skip
    if to == "px4":
        return export_px4(
            cal, prep, compass=compass, orientation=orientation, device_id=device_id, tolerance=rotation_tolerance
        )
    return export_ros(cal, prep, compass=compass, node=node)


def write_export(result: FirmwareExport, path: str | os.PathLike, *, overwrite: bool = False) -> None:
    """Write an export's file atomically (``"-"``: stdout; never a partial file).

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false.
    """
    with atomic_write(path, overwrite=overwrite) as fh:
        fh.write(result.text)
