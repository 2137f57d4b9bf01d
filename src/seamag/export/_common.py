"""What every export shares: the typed result, the terms a firmware can hold, and the rotation finding.

seamag's correction is ``B = W·(m − h − c·u)`` (``docs/conventions.md``, ``docs/moving_field.md``):
``W`` general 3×3 in vector mode, ``h`` in the calibration's unit, ``c`` one 3-vector per state column
(data units per column unit). The firmwares hold less: a *symmetric* matrix (ArduPilot
``COMPASS_DIA/ODI``, PX4 ``CAL_MAGn_SCALE/ODIAG``), one offset, one motor/power vector and one sensor
rotation taken from a fixed list. :func:`prepare` refuses, by name, what has no equivalent;
:func:`orientation_finding` says what the rotation part of ``W`` is (the polar decomposition
``W = U·S``, ``seamag._rotations.polar``) and which rotation number it is nearest to.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .._calibration import Calibration
from .._declared import DEFAULT_ROTATION_TOLERANCE_DEG
from .._rotations import RotationMatch, match_rotation, polar, rotation_angle_deg, rotation_matrix, rotation_name
from .._units import convert, is_field_unit
from ..errors import InputDataError, NotTrustworthyError, UsageError

__all__ = [
    "DEFAULT_ROTATION_TOLERANCE_DEG",
    "FirmwareExport",
    "Named",
    "Parameter",
    "Prepared",
    "RotationFinding",
    "orientation_finding",
    "prepare",
    "float32_text",
]


MOTOR_KINDS = ("current", "throttle")
#: How the messages name each target.
FIRMWARE_NAMES = {"ardupilot": "ArduPilot", "px4": "PX4", "ros": "ROS"}
_CURRENT = re.compile(r"curr|amp|(^|_)i(_|$)|_a$", re.IGNORECASE)
_THROTTLE = re.compile(r"thr|throttle", re.IGNORECASE)


class Named(str):
    """A message with the settings it names (:attr:`settings`), which the CLI spells as its flags.

    To every other reader it is the plain :class:`str` (JSON, comparisons): the library names settings,
    not flags, as :class:`seamag.errors.SeamagError`'s ``setting=`` does for errors.
    """

    settings: tuple[str, ...]

    def __new__(cls, text: str, settings: str | tuple[str, ...] = ()) -> Named:
        self = super().__new__(cls, text)
        self.settings = (settings,) if isinstance(settings, str) else tuple(settings)
        return self


@dataclass(frozen=True)
class Parameter:
    """One firmware parameter.

    Attributes
    ----------
    name : str
        As the firmware spells it (``COMPASS_OFS_X``, ``CAL_MAG0_XOFF``, ``mag_bias_x``).
    value : float
        In ``unit``.
    unit : str
        ``mG``, ``gauss``, ``T``, ``mG/A``, ``G/kA``, ``""`` (dimensionless) or ``"enum"``.
    integer : bool
        Written as a whole number (an enumeration or a device id; PX4's MAV_PARAM_TYPE INT32).
    """

    name: str
    value: float
    unit: str = ""
    integer: bool = False


@dataclass(frozen=True)
class RotationFinding:
    """What the rotation part of a calibration's ``W`` says about the sensor's orientation.

    Attributes
    ----------
    firmware : {"ardupilot", "px4"}
    observable : bool
        False for a scalar (magnitude-only) fit, whose rotation is not determined by the data.
    angle_deg : float
        Angle of the rotation part ``U`` of ``W`` in the sensor's own frame (degrees).
    match : RotationMatch or None
        The nearest rotation number and its residual (None when not observable).
    current : int or None
        The orientation parameter in force, when given.
    orientation_wrong : bool
        The fit says another rotation than ``current`` (by more than the tolerance).
    message : str
        The finding in plain words (one line).
    """

    firmware: str
    observable: bool
    angle_deg: float
    match: RotationMatch | None
    current: int | None
    orientation_wrong: bool
    message: str

    def to_dict(self) -> dict:
        """JSON-ready."""
        return {
            "firmware": self.firmware,
            "observable": self.observable,
            "angle_deg": self.angle_deg,
            "match": None if self.match is None else self.match.to_dict(),
            "current": self.current,
            "orientation_wrong": self.orientation_wrong,
            "message": self.message,
        }


@dataclass(frozen=True)
class FirmwareExport:
    """A calibration as one firmware's parameters, with the file text and what could not be carried.

    Attributes
    ----------
    target : {"ardupilot", "px4", "ros"}
    compass : int
        The compass (1 = the first: ``COMPASS_OFS_*``, ``CAL_MAG0_*``).
    parameters : tuple of Parameter
        In the order written.
    text : str
        The file's contents (``.param``, ``.params`` or YAML).
    residual_rotation : ndarray, shape (3, 3)
        ``Q`` with ``seamag's corrected field = Q · firmware's corrected field``: the part of ``W``
        the firmware's symmetric matrix (and rotation number) cannot hold. Identity up to rounding
        when everything is represented; for ROS (a general matrix) always identity.
    residual_deg : float
        The angle of ``residual_rotation`` (degrees).
    finding : RotationFinding or None
        The orientation finding (None for ROS).
    warnings : tuple of str
        What the user should know (ranges outside the usual, the rotation left over, …).
    convention : str
        The firmware's correction formula, as written in the file's header.
    """

    target: str
    compass: int
    parameters: tuple[Parameter, ...]
    text: str
    residual_rotation: NDArray[np.float64]
    residual_deg: float
    finding: RotationFinding | None
    warnings: tuple[str, ...] = ()
    convention: str = ""

    def value(self, name: str) -> float:
        """The value of the parameter ``name`` (KeyError when not written)."""
        for p in self.parameters:
            if p.name == name:
                return p.value
        raise KeyError(name)

    def as_dict(self) -> dict[str, float]:
        """``{name: value}`` of every parameter."""
        return {p.name: p.value for p in self.parameters}

    def to_dict(self) -> dict:
        """JSON-ready (``seamag export --json``)."""
        return {
            "target": self.target,
            "compass": self.compass,
            "parameters": [
                {"name": p.name, "value": p.value, "unit": p.unit, "integer": p.integer} for p in self.parameters
            ],
            "residual_rotation_deg": self.residual_deg,
            "finding": None if self.finding is None else self.finding.to_dict(),
            "warnings": list(self.warnings),
            "convention": self.convention,
        }


@dataclass(frozen=True)
class Prepared:
    """A calibration reduced to what a firmware can hold, in the sensor's own frame.

    ``W_s``, ``h_s`` and ``c_s`` map the sensor's readings ``s`` to the field:
    ``B = W_s·(s − h_s − c_s·u)``. With readings turned into the vehicle's frame by ``R_r``
    (``m = R_r·s``: ArduPilot's logs turned by ``COMPASS_ORIENTn``, PX4's logs as seamag reads them,
    ``R = L·rot(CAL_MAGn_ROT)``), ``W_s = W·R_r``, ``h_s = R_rᵀ·h``, ``c_s = R_rᵀ·c``; ``R_r`` is the
    rotation the calibration's input recorded (:func:`readings_rotation`).

    Attributes
    ----------
    applied : ndarray, shape (3, 3), or None
        The rotation the firmware applies with the orientation number in force (``current``): the
        recorded one (PX4's includes the level adjustment ``L``); None when not known (then
        ``rot(number)``).
    level : ndarray, shape (3, 3)
        What the firmware applies besides ``rot(number)``: PX4's ``L`` (``SENS_BOARD_X/Y/Z_OFF``),
        identity for ArduPilot and when not known.
    internal : bool
        The log's compass is the board's (PX4 ``CAL_MAGn_ROT = -1``, ArduPilot ``COMPASS_EXTERN = 0``):
        the firmware turns it by the board's rotation (``applied``) whatever the compass's own number.
    frame_words : str
        How the readings' frame was taken, for the file's header ("" when nothing was mapped).
    slot : int or None
        The compass slot the log read (PX4's ``n`` of ``CAL_MAGn``, ArduPilot's compass − 1), when the
        log is the target's firmware: the export says so when it writes another.
    """

    w: NDArray[np.float64]
    h: NDArray[np.float64]
    c: NDArray[np.float64] | None
    motor: str | None
    motor_column: str | None
    units: str
    mode: str
    current: int | None
    warnings: tuple[str, ...]
    applied: NDArray[np.float64] | None = None
    level: NDArray[np.float64] = field(default_factory=lambda: np.eye(3))
    internal: bool = False
    frame_words: str = ""
    slot: int | None = None

    def firmware_rotation(self, number: int, firmware: str) -> NDArray[np.float64]:
        """The rotation the firmware applies to the sensor's readings with orientation ``number``."""
        if self.internal and self.applied is not None:
            return self.applied
        if self.applied is not None and number == self.current:
            return self.applied
        return self.level @ rotation_matrix(number, firmware)


def float32_text(value: float) -> str:
    """The shortest decimal that reads back as the same 32-bit float (how the firmwares store parameters).

    Examples
    --------
    >>> float32_text(-123.456001), float32_text(1.0), float32_text(2e-06)
    ('-123.456', '1', '0.000002')
    """
    text = np.format_float_positional(np.float32(value), trim="-")
    return "0" if text in ("-0", "0") else text


def _motor_kind(name: str, motor: str | None) -> str:
    if motor is not None:
        if motor not in MOTOR_KINDS:
            raise UsageError(f"motor: {motor!r} is not one of {', '.join(MOTOR_KINDS)}", setting="motor")
        return motor
    if _THROTTLE.search(name):
        return "throttle"
    if _CURRENT.search(name):
        return "current"
    raise UsageError(
        f"state column {name!r}: cannot tell whether it is a battery current (amperes) or a throttle (0 to 1); "
        "give motor as 'current' or 'throttle'",
        setting="motor",
    )


def prepare(
    cal: Calibration,
    target: str,
    *,
    motor: str | None = None,
    current_orientation: int | None = None,
    readings: str | None = None,
) -> Prepared:
    """Check that ``cal`` can be exported to ``target`` and put it in the sensor's frame.

    Parameters
    ----------
    cal : Calibration
    target : {"ardupilot", "px4", "ros"}
    motor : {"current", "throttle"}, optional
        What the one state column is (default: from its name, ``current``/``curr``/``_A`` or ``thr``).
    current_orientation : int, optional
        The orientation parameter in force on the vehicle (``COMPASS_ORIENTn``, ``CAL_MAGn_ROT``).
    readings : {"rotated", "sensor"}, optional
        Whether the calibration's readings were logged already turned by ``current_orientation``
        (``rotated``: ArduPilot's DataFlash ``MAG``, the default for ardupilot) or in the sensor's
        own axes (``sensor``: PX4's ``sensor_mag``, a fluxgate's file; the default otherwise).

    Raises
    ------
    NotTrustworthyError
        The calibration is outside the physical region (seamag would not apply it either).
    InputDataError
        Its unit is not a magnetic field unit (counts, volts): no firmware parameter can hold it.
    UsageError
        A term with no equivalent in ``target``, named: temperature drift, a derivative or lagged
        state column, several state columns.
    """
    name = cal.method
    shown = FIRMWARE_NAMES.get(target, target)
    refused = cal.region_problems()
    if refused:
        raise NotTrustworthyError(
            f"{name} calibration is outside the physical region and is not exported: " + "; ".join(refused)
        )
    if not is_field_unit(cal.units):
        raise InputDataError(
            f"the calibration is in {cal.units!r}, not a magnetic field unit: firmware parameters are in "
            "milligauss, gauss or tesla; calibrate with a reference in a field unit (nT, uT, gauss)"
        )
    if readings not in (None, "rotated", "sensor"):
        raise UsageError(f"readings: {readings!r} is not 'rotated' or 'sensor'", setting="readings")
    if cal.temperature:
        raise UsageError(
            f"to {target}: {shown} has no equivalent of the temperature terms (column "
            f"{cal.temperature.get('name') or 'temperature'!r}, offset and scale drift per °C); refit without "
            "temperature, or correct the survey with seamag apply",
            setting="to",
        )
    warn: list[str] = []
    if cal.lag_s:
        warn.append(
            f"the magnetometer's lag behind the attitude ({cal.lag_s:.3g} s) is not a correction term and no "
            f"{shown} compass parameter holds it: it is not exported"
        )
    names = list(cal.state.get("names") or []) if cal.state else []
    c = None
    kind = column = None
    if names:
        if target == "ros":
            raise UsageError(
                f"to ros: the ROS parameters have no current or throttle term for the state terms "
                f"({', '.join(map(repr, names))}); refit without state, or correct the survey with seamag apply",
                setting="to",
            )
        derived = [nm for nm, src in zip(names, cal.state.get("derivative_of") or [None] * len(names)) if src]
        if derived:
            raise UsageError(
                f"to {target}: {shown} has no equivalent of the time-derivative state term {derived[0]!r}; refit "
                "without state_derivative",
                setting="to",
            )
        lags = [float(v or 0.0) for v in (cal.state.get("lag_s") or [])]
        if any(lags):
            lagged = [nm for nm, v in zip(names, lags) if v]
            raise UsageError(
                f"to {target}: state column {lagged[0]!r} has a lag ({lags[names.index(lagged[0])]:.3g} s), and "
                f"{shown} applies the current or throttle as it comes; refit without state_lag",
                setting="to",
            )
        if len(names) > 1:
            raise UsageError(
                f"to {target}: several state columns ({', '.join(map(repr, names))}), and {shown} takes one current "
                "or throttle vector per compass; refit with the one column (e.g. the battery current)",
                setting="to",
            )
        kind = _motor_kind(names[0], motor)
        column = names[0]
        c = np.asarray(cal.state["coefficients"], dtype=float).reshape(-1, 3)[0]
    frame = readings_rotation(cal, target, current_orientation, readings)
    w, h, c = sensor_frame(cal.matrix, cal.offset, c, frame.rotation)
    return Prepared(
        w, h, c, kind, column, cal.units, cal.mode, frame.current, tuple(warn),
        applied=frame.applied, level=frame.level, internal=frame.internal, frame_words=frame.words, slot=frame.slot,
    )  # fmt: skip


@dataclass(frozen=True)
class ReadingsFrame:
    """How a calibration's readings relate to the sensor's axes (see :func:`readings_rotation`)."""

    rotation: NDArray[np.float64] | None
    current: int | None
    applied: NDArray[np.float64] | None
    level: NDArray[np.float64]
    internal: bool
    words: str
    slot: int | None


def recorded_frame(cal: Calibration) -> dict | None:
    """The frame the calibration's input recorded (``provenance["input"]["frame"]``), else None.

    A log read in the vehicle's frame records it (``seamag._rotations.readings_frame``).
    """
    info = (cal.provenance or {}).get("input") if isinstance(cal.provenance, dict) else None
    frame = info.get("frame") if isinstance(info, dict) else None
    return frame if isinstance(frame, dict) and frame.get("frame") == "vehicle" else None


def readings_rotation(
    cal: Calibration, target: str, current_orientation: int | None, readings: str | None
) -> ReadingsFrame:
    """The rotation ``R_r`` the calibration's readings were turned by, and what the firmware applies.

    Without a recorded frame (a table, a fluxgate's file): ``readings`` says it, ``rotated`` by
    ``current_orientation`` (the default for ardupilot) or ``sensor`` (the default otherwise). With one
    (a log read in the vehicle's frame, :func:`recorded_frame`): ``rotated`` by the recorded matrix is the
    default, and ``current_orientation`` defaults to the recorded number when the log is the target's
    firmware; ``readings="sensor"`` overrides it.

    Raises
    ------
    UsageError
        ``readings`` not rotated or sensor; the log's rotation changed during the record.
    """
    eye = np.eye(3)
    if readings not in (None, "rotated", "sensor"):
        raise UsageError(f"readings: {readings!r} is not 'rotated' or 'sensor'", setting="readings")
    frame = recorded_frame(cal) if target in ("ardupilot", "px4") else None
    if frame is None or readings == "sensor":
        if target == "ros" or current_orientation is None:
            return ReadingsFrame(None, current_orientation, None, eye, False, "", None)
        rc = rotation_matrix(current_orientation, target)
        rotated = (readings or ("rotated" if target == "ardupilot" and frame is None else "sensor")) == "rotated"
        if not rotated:
            return ReadingsFrame(None, current_orientation, rc, eye, False, "", None)
        words = f"readings taken as turned by the orientation in force ({rotation_name(current_orientation, target)})"
        return ReadingsFrame(rc, current_orientation, rc, eye, False, words, None)
    shown = FIRMWARE_NAMES.get(str(frame.get("firmware")), str(frame.get("firmware")))
    if frame.get("matrix") is None:
        raise UsageError(
            f"readings: the calibration's input is a {shown} log read in the vehicle's frame, but "
            f"{frame.get('reason') or 'its rotation is not recorded'}; the export cannot map it back to the "
            "sensor's frame: calibrate a stretch with one rotation, or give readings as sensor if the readings are "
            "the sensor's own",
            setting="readings",
        )
    r = np.asarray(frame["matrix"], dtype=float)
    number = frame.get("rotation")
    words = (
        f"readings in the vehicle's frame, turned by {frame.get('parameter') or 'no parameter'} = {number} as the "
        f"{shown} log records: mapped back to the sensor's frame (W·R, Rᵀ·h)"
    )
    slot = frame.get("slot")
    if frame.get("firmware") != target or number is None:
        current = current_orientation
        applied = None if current is None else rotation_matrix(current, target)
        return ReadingsFrame(r, current, applied, eye, False, words, None)
    level = r @ rotation_matrix(int(number), target).T
    internal = frame.get("external") is False
    current = int(number) if current_orientation is None else current_orientation
    applied = r if current == int(number) or internal else level @ rotation_matrix(current, target)
    return ReadingsFrame(r, current, applied, level, internal, words, None if slot is None else int(slot))


def sensor_frame(w, h, c, rotation):
    """``(W_s, h_s, c_s)``: the correction of the sensor's own readings (see :class:`Prepared`)."""
    w, h = np.asarray(w, dtype=float), np.asarray(h, dtype=float)
    if rotation is None:
        return w, h, c
    r = np.asarray(rotation, dtype=float)
    return w @ r, r.T @ h, (None if c is None else r.T @ np.asarray(c, dtype=float))


def finding_for(prep: Prepared, firmware: str, tolerance: float) -> RotationFinding:
    """The rotation finding of a prepared calibration (see :func:`orientation_finding`)."""
    u, _ = polar(prep.w)
    angle = rotation_angle_deg(u)
    current = prep.current
    param = "COMPASS_ORIENT" if firmware == "ardupilot" else "CAL_MAGn_ROT"
    if prep.mode == "scalar":
        # The fit's own rotation part: the mounting the firmware applies (recorded from the log, or in
        # force) is no part of the fit, so it is taken out before the angle is stated.
        applied = prep.firmware_rotation(current if current is not None else 0, firmware)
        own = rotation_angle_deg(polar(prep.w @ applied.T)[0])
        return RotationFinding(
            firmware, False, own, None, current, False,
            f"a scalar (magnitude-only) fit does not determine the sensor's rotation: the rotation part of its W "
            f"({own:.1f}°) is an arbitrary choice of the fit and is not carried; the symmetric matrix exported "
            f"corrects the magnitude exactly as seamag does, and the direction is left to the sensor's mounting and "
            f"{param}, which only an attitude-aided (vector) fit can check",
        )  # fmt: skip
    if np.linalg.det(prep.w) <= 0:
        return RotationFinding(
            firmware, True, angle, None, current, True,
            "W turns the readings into a mirror image (negative determinant): an axis of the sensor is wired or "
            "declared with the wrong sign; no rotation number can fix it",
        )  # fmt: skip
    m = match_rotation(prep.level.T @ u, firmware)  # PX4's level adjustment L is not the number's
    best = f"{m.name}" + (f" (same as {', '.join(map(str, m.equivalent))})" if m.equivalent else "")
    res = f"residual {m.residual_deg:.1f}°"
    if current is not None:
        same = m.number == current or current in m.equivalent
        if same and m.residual_deg <= tolerance:
            text = f"the fit agrees with the orientation parameter {rotation_name(current, firmware)} ({res})"
            return RotationFinding(firmware, True, angle, m, current, False, text)
        if same:
            text = (
                f"the orientation parameter {rotation_name(current, firmware)} is the nearest rotation, but the "
                f"fit finds the sensor {m.residual_deg:.1f}° further off: no rotation number holds that"
            )
            return RotationFinding(firmware, True, angle, m, current, False, text)
        text = Named(
            f"{param} is wrong: it is {rotation_name(current, firmware)}, the fit says {best} ({res}); export with "
            "orientation to write it",
            "orientation",
        )
        return RotationFinding(firmware, True, angle, m, current, True, text)
    if m.number == 0 and m.residual_deg <= tolerance:
        text = f"the sensor's axes are the vehicle's: rotation {angle:.1f}°, nearest {best} ({res})"
        return RotationFinding(firmware, True, angle, m, None, False, text)
    if m.number == 0:
        text = (
            f"the sensor is turned {angle:.1f}° from the vehicle's axes, which no rotation number holds: the nearest "
            f"is {best} ({res})"
        )
        return RotationFinding(firmware, True, angle, m, None, False, text)
    text = (
        f"the readings are turned {angle:.1f}° from the vehicle's frame: the nearest rotation is {best} ({res}); "
        f"if {param} is not {m.number}, it is wrong"
    )
    return RotationFinding(firmware, True, angle, m, None, m.number != 0 and m.residual_deg <= tolerance, text)


def orientation_number(prep: Prepared, finding: RotationFinding, orientation: bool, param: str) -> int:
    """The rotation number the export writes against: the fit's match when ``orientation``, else the log's.

    Parameters
    ----------
    prep : Prepared
        The calibration prepared for export (its recorded rotation and whether the compass is internal).
    finding : RotationFinding
        The fit's rotation matched to the firmware's enum (:func:`finding_for`).
    orientation : bool
        Whether the user asked to write the orientation parameter.
    param : str
        The firmware's orientation parameter (``COMPASS_ORIENT``, ``CAL_MAGn_ROT``), for the refusals.

    Raises
    ------
    UsageError
        An internal compass (the board's rotation turns it), or no rotation number near the fit's.
    """
    if orientation and prep.internal:
        raise UsageError(
            "orientation: the calibration's log is of an internal compass, which the firmware turns by the board's "
            f"rotation, not by {param}: set the board's rotation instead, or export without orientation",
            setting="orientation",
        )
    if orientation:
        if finding.match is None:
            raise orientation_refusal(finding, param)
        return finding.match.number
    return prep.current if prep.current is not None else 0


def orientation_refusal(finding: RotationFinding, param: str) -> UsageError:
    """The error for ``orientation`` asked of a fit whose finding names no rotation number.

    A scalar fit does not determine the rotation (refit with ``method="vector"``); a vector fit whose
    ``W`` is a mirror image has no rotation to write (its finding says why).
    """
    if not finding.observable:
        return UsageError(
            f"orientation: a scalar (magnitude-only) fit does not determine the sensor's rotation; fit with method "
            f"vector (attitude and the field vector) to write {param}",
            setting=("orientation", "method"),
        )
    return UsageError(f"orientation: {finding.message}; {param} is not written", setting="orientation")


def orientation_finding(
    cal: Calibration,
    *,
    firmware: str = "ardupilot",
    current_orientation: int | None = None,
    readings: str | None = None,
    tolerance: float = DEFAULT_ROTATION_TOLERANCE_DEG,
) -> RotationFinding:
    """What a calibration's rotation part says about the sensor's orientation, in one firmware's numbers.

    For an attitude-aided (vector) fit, ``W``'s orthogonal factor ``U`` (``W = U·S``) is the rotation
    from the sensor's axes to the vehicle's; it is matched to the nearest rotation number with its
    residual angle, never snapped. With ``current_orientation`` the finding says plainly when that
    parameter is wrong.

    Parameters
    ----------
    cal : Calibration
    firmware : {"ardupilot", "px4"}
    current_orientation : int, optional
        ``COMPASS_ORIENTn`` / ``CAL_MAGn_ROT`` in force.
    readings : {"rotated", "sensor"}, optional
        As :func:`prepare` (whether the readings were logged already turned by ``current_orientation``).
    tolerance : float
        Residual angle (degrees) up to which the nearest rotation is taken as the sensor's.

    Returns
    -------
    RotationFinding
    """
    if firmware not in ("ardupilot", "px4"):
        raise UsageError(f"firmware: {firmware!r} is not ardupilot or px4", setting="to")
    if readings not in (None, "rotated", "sensor"):
        raise UsageError(f"readings: {readings!r} is not 'rotated' or 'sensor'", setting="readings")
    frame = readings_rotation(cal, firmware, current_orientation, readings)
    w, h, _ = sensor_frame(cal.matrix, cal.offset, None, frame.rotation)
    prep = Prepared(w, h, None, None, None, cal.units, cal.mode, frame.current, ())
    return finding_for(prep, firmware, tolerance)


def in_units(value, src: str, dst: str):
    """``value`` converted from the calibration's unit to a firmware's (``seamag._units.convert``)."""
    return np.asarray(convert(np.asarray(value, dtype=float), src, dst), dtype=float)


def rotation_left(
    finding: RotationFinding, deg: float, tolerance: float, param: str, number: int, firmware: str
) -> tuple[list[str], list[str]]:
    """What an export says of the rotation its parameters leave: ``(warnings, header lines)``.

    Nothing when the fit does not determine the rotation (``finding.observable`` false); beyond
    ``tolerance`` (degrees) the warning of :func:`residual_words`; within it one header line giving
    the angle ``deg`` (degrees) and the orientation ``param = number`` it is left by.
    """
    if not finding.observable:
        return [], []
    words = residual_words(deg, tolerance, param, number)
    if words:
        return [words], []
    return [], [f"# rotation left to no parameter: {deg:.2f}° (with {param} = {rotation_name(number, firmware)})"]


def residual_words(deg: float, tolerance: float, param: str, number: int) -> str | None:
    """The warning for a rotation the parameters cannot hold (None within the tolerance).

    ``param`` is the orientation parameter's name (``COMPASS_ORIENT2``, ``CAL_MAG0_ROT``), ``number``
    its value the parameters are computed for.
    """
    if not math.isfinite(deg) or deg <= tolerance:
        return None
    return (
        f"the rotation part of W left after {param} = {number} is {deg:.1f}°: the firmware's matrix is symmetric "
        f"and cannot hold it, so its corrected field points {deg:.1f}° away from seamag's (the magnitude is the "
        f"same); only {param} can carry a rotation, and only in its fixed steps"
    )
