"""The workflow layer between the library and every command (calibrate, batch, demo, report, live).

One place for what each command used to write for itself, one module per responsibility:

- :mod:`._options`: :class:`CalibrateOptions` (the settings, named as the library names them:
  ``population``, ``fix_matrix``, ``survey_attitudes``…) and the parsers of their text values;
  the reference from ``reference`` / ``site`` + ``date``;
- :mod:`._plan`: :func:`prepare`, every setting checked before any work (a bad ``method`` is a
  usage error, exit 2, before a file is read), the settings each method accepts (``population``
  on lm is refused by name, not ignored), a default seed drawn and recorded for stochastic
  methods, so that every result can be reproduced;
- :mod:`._read`: reading one input of any kind, table, stdin, log or bag folder
  (:func:`read_record`), its description for reports and provenance (:func:`input_info`), the
  rows a fit keeps (windows, saturation), the reference in the data's unit, the term columns;
- :mod:`._fit`: fitting one file with every method asked for (:func:`fit_file`: the record
  prepared by :func:`record_fit`, then the one method loop :func:`fit_record`, which the demo
  runs on readings in memory), and :func:`fit_joint`; :mod:`._run` runs one estimator and
  :mod:`._diagnose` adds what is measured after it (fixed-matrix test, survey attitudes,
  held-out scores);
- :mod:`._verdict`: the trust rule (:func:`judge`, built on :mod:`seamag._trust`): what
  ``strict`` refuses and what may be written;
- :mod:`._apply`: the products: corrected ``x_cal, y_cal, z_cal, f_cal`` columns
  (:func:`corrected_columns`), a calibration applied to a file chunk by chunk
  (:func:`apply_file`: apply, batch, demo) and the calibration a file holds for a record
  (:func:`calibration_for`);
- :mod:`._anomaly`: a survey file and a calibration → the magnetic anomaly along the track and the
  survey-line checks (:func:`anomaly_file`, ``seamag anomaly``); :mod:`._variation` adds an
  observatory's variation to a fit's reference (the ``variation`` setting).

Commands parse their options into :class:`CalibrateOptions`, call these functions and print.
Nothing here imports click; errors name the setting (:attr:`seamag.errors.SeamagError.setting`),
and the CLI says which flag that is.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_attributes

#: Public name → the module that defines it, imported on first use (PEP 562, as ``seamag`` does): a
#: command imports the steps it runs (``seamag apply`` no fitting, ``seamag --help`` nothing).
_EXPORTS = {
    "accepted_settings": ".._calibrate",
    "AnomalyFile": "._anomaly",
    "anomaly_file": "._anomaly",
    "AppliedFile": "._apply",
    "apply_file": "._apply",
    "as_file": "._apply",
    "calibration_for": "._apply",
    "corrected_columns": "._apply",
    "departure_warning": "._apply",
    "ProgressFactory": "._fit",
    "fit_file": "._fit",
    "fit_joint": "._fit",
    "fit_record": "._fit",
    "record_fit": "._fit",
    "CalibrateOptions": "._options",
    "method_path": "._options",
    "option_inputs": "._options",
    "parse_matrix": "._options",
    "plan_files": "._options",
    "reference_from_options": "._options",
    "Plan": "._plan",
    "prepare": "._plan",
    "FileFit": "._read",
    "Record": "._read",
    "input_info": "._read",
    "provenance_of": "._read",
    "read_input": "._read",
    "read_record": "._read",
    "select_windows": "._read",
    "calibrate_readings": "._run",
    "Verdict": "._verdict",
    "judge": "._verdict",
    "repeated_verdict": "._verdict",
}


__getattr__, __dir__ = lazy_attributes(__name__, _EXPORTS, globals())


if TYPE_CHECKING:  # for type checkers and IDEs: the same names, imported eagerly
    from .._calibrate import accepted_settings
    from ._anomaly import AnomalyFile, anomaly_file
    from ._apply import AppliedFile, apply_file, as_file, calibration_for, corrected_columns, departure_warning
    from ._fit import ProgressFactory, fit_file, fit_joint, fit_record, record_fit
    from ._options import (
        CalibrateOptions,
        method_path,
        option_inputs,
        parse_matrix,
        plan_files,
        reference_from_options,
    )
    from ._plan import Plan, prepare
    from ._read import FileFit, Record, input_info, provenance_of, read_input, read_record, select_windows
    from ._run import calibrate_readings
    from ._verdict import Verdict, judge, repeated_verdict

__all__ = [
    "repeated_verdict",
    "CalibrateOptions",
    "Plan",
    "FileFit",
    "Verdict",
    "Record",
    "AppliedFile",
    "AnomalyFile",
    "anomaly_file",
    "ProgressFactory",
    "prepare",
    "fit_file",
    "record_fit",
    "fit_record",
    "fit_joint",
    "judge",
    "corrected_columns",
    "read_record",
    "read_input",
    "input_info",
    "select_windows",
    "apply_file",
    "as_file",
    "calibration_for",
    "calibrate_readings",
    "departure_warning",
    "provenance_of",
    "reference_from_options",
    "parse_matrix",
    "option_inputs",
    "plan_files",
    "accepted_settings",
    "method_path",
]
