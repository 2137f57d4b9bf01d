"""seamag: on-site calibration of three-axis vector magnetometers.

The public API is flat: ``seamag.calibrate``, ``seamag.Calibration``,
``seamag.load_calibration``, ``seamag.igrf_field``, ``seamag.simulate`` ...; the firmware export
(``seamag.export_calibration``), the survey's anomaly (``seamag.anomaly_along_track``,
``seamag.read_variation``, ``seamag.survey_line_checks``, ``seamag.grid_anomaly``) and Tolles–Lawson
compensation (``seamag.TollesLawson``, ``seamag.simulate_box``); the subpackages ``seamag.export``,
``seamag.survey`` and ``seamag.compensation`` hold the rest of each.
Conventions (units, frames, the correction model) are in ``docs/conventions.md``.
"""

from typing import TYPE_CHECKING

from ._lazy import lazy_attributes
from ._version import __version__

#: Public name → the private module that defines it. Imported on first use (PEP 562), so
#: ``import seamag`` and ``seamag --help`` stay fast; the API is still flat.
_EXPORTS = {
    "BatchResult": "workflow._batch",
    "batch": "workflow._batch",
    "available_methods": "_calibrate",
    "calibrate": "_calibrate",
    "Calibration": "_calibration",
    "PiecewiseCalibration": "_piecewise",
    "load_calibration": "_calibration_load",
    "JointCalibration": "_dives",
    "calibrate_dives": "_dives",
    "body_to_ned": "_attitude",
    "enu_to_ned": "_attitude",
    "ned_to_body": "_attitude",
    "FieldValues": "_igrf",
    "igrf_field": "_igrf",
    "igrf_track": "_igrf",
    "HoldoutBlock": "_holdout_result",
    "HoldoutResult": "_holdout_result",
    "holdout_check": "_holdout",
    "ErrorTerms": "_model",
    "correction_from_error_model": "_model",
    "decompose_correction": "_model",
    "forward_model": "_model",
    "misalignment_matrix": "_model",
    "nonorthogonality_matrix": "_model",
    "scalar_reduction": "_model",
    "scale_factor_matrix": "_model",
    "soft_iron_matrix": "_model",
    "SCENARIOS": "_scenarios",
    "SensorErrors": "_sensor_model",
    "Simulation": "_simulate",
    "simulate": "_simulate",
    "state_forward_model": "_sensor_model",
    "Thrusters": "_sensor_model",
    "TemperatureDrift": "_sensor_model",
    "read_log": "io.logs",
    "convert_log": "io.logs",
    "attitude_uncertainty": "_uncertainty",
    "assess": "_trust",
    "TrustVerdict": "_results",
    "Decision": "_results",
    "FitState": "_results",
    "bootstrap_uncertainty": "_bootstrap",
    "coverage_gap_profile": "_uncertainty",
    "METHODS": "estimators",
    "LMCalibrator": "estimators",
    "VectorCalibrator": "estimators._vector",
    "calibrate_vector": "estimators._vector",
    # firmware export: ArduPilot, PX4, ROS (docs/export.md)
    "FirmwareExport": "export",
    "export_calibration": "export",
    "orientation_finding": "export",
    # ArduPilot's per-motor interference model (COMPASS_PMOT; docs/moving_field.md)
    "calibrate_per_motor": "_per_motor_fit",
    "per_motor_model": "_per_motor_fit",
    # from a calibrated vehicle to the anomaly (issue 25; docs/anomaly.md)
    "anomaly_along_track": "survey",
    "grid_anomaly": "survey",
    "read_variation": "survey",
    "survey_line_checks": "survey",
    # Tolles-Lawson compensation of a scalar magnetometer (docs/compensation.md)
    "TollesLawson": "compensation",
    "simulate_box": "compensation",
}


__getattr__, __dir__ = lazy_attributes(__name__, _EXPORTS, globals())


if TYPE_CHECKING:  # for type checkers and IDEs: the same names, imported eagerly
    from ._attitude import body_to_ned, enu_to_ned, ned_to_body
    from ._bootstrap import bootstrap_uncertainty
    from ._calibrate import available_methods, calibrate
    from ._calibration import Calibration
    from ._calibration_load import load_calibration
    from ._dives import JointCalibration, calibrate_dives
    from ._holdout import holdout_check
    from ._holdout_result import HoldoutBlock, HoldoutResult
    from ._igrf import FieldValues, igrf_field, igrf_track
    from ._model import (
        ErrorTerms,
        correction_from_error_model,
        decompose_correction,
        forward_model,
        misalignment_matrix,
        nonorthogonality_matrix,
        scalar_reduction,
        scale_factor_matrix,
        soft_iron_matrix,
    )
    from ._per_motor_fit import calibrate_per_motor, per_motor_model
    from ._piecewise import PiecewiseCalibration
    from ._results import Decision, FitState, TrustVerdict
    from ._scenarios import SCENARIOS
    from ._sensor_model import SensorErrors, TemperatureDrift, Thrusters, state_forward_model
    from ._simulate import Simulation, simulate
    from ._trust import assess
    from ._uncertainty import attitude_uncertainty, coverage_gap_profile
    from .compensation import TollesLawson, simulate_box
    from .estimators import METHODS, LMCalibrator
    from .estimators._vector import VectorCalibrator, calibrate_vector
    from .export import FirmwareExport, export_calibration, orientation_finding
    from .io.logs import convert_log, read_log
    from .survey import anomaly_along_track, grid_anomaly, read_variation, survey_line_checks
    from .workflow._batch import BatchResult, batch

__all__ = [
    "__version__",
    "calibrate",
    "calibrate_dives",
    "batch",
    "BatchResult",
    "attitude_uncertainty",
    "assess",
    "TrustVerdict",
    "Decision",
    "FitState",
    "bootstrap_uncertainty",
    "coverage_gap_profile",
    "holdout_check",
    "HoldoutResult",
    "HoldoutBlock",
    "JointCalibration",
    "available_methods",
    "Calibration",
    "PiecewiseCalibration",
    "load_calibration",
    "METHODS",
    "simulate",
    "Simulation",
    "SensorErrors",
    "SCENARIOS",
    "Thrusters",
    "TemperatureDrift",
    "state_forward_model",
    "read_log",
    "convert_log",
    "igrf_field",
    "igrf_track",
    "FieldValues",
    "LMCalibrator",
    "VectorCalibrator",
    "calibrate_vector",
    "body_to_ned",
    "ned_to_body",
    "enu_to_ned",
    "ErrorTerms",
    "correction_from_error_model",
    "decompose_correction",
    "forward_model",
    "misalignment_matrix",
    "nonorthogonality_matrix",
    "scalar_reduction",
    "scale_factor_matrix",
    "soft_iron_matrix",
    "FirmwareExport",
    "export_calibration",
    "orientation_finding",
    "calibrate_per_motor",
    "per_motor_model",
    "anomaly_along_track",
    "grid_anomaly",
    "read_variation",
    "survey_line_checks",
    "TollesLawson",
    "simulate_box",
]
