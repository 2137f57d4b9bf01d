"""The one method loop (calibrate, batch, demo) and the joint fit of several dives.

:func:`fit_file` = :func:`~seamag.workflow.read_input` → :func:`record_fit` → :func:`fit_record`.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from .._calibrate import accepted_settings, sample_weights
from .._calibrate import estimate as run_calibration
from .._checks import check_against_data
from .._coverage import with_weighting
from .._dives import calibrate_dives
from .._per_motor_fit import per_motor_terms, with_exponent_uncertainty
from .._uncertainty import with_reference_uncertainty
from ..estimators import METHODS
from ..report._format import decimals
from ._diagnose import _with_holdout, with_matrix_test, with_survey_check
from ._plan import Plan
from ._read import (
    FileFit,
    _check_magnitudes,
    check_prior_units,
    data_units,
    drop_saturated,
    provenance_of,
    read_input,
    reference_in_units,
    select_windows,
    term_inputs,
    track_reference,
    unused_columns,
)
from ._run import _fit_vector, _guarded, _over_seeds, _silenced
from ._variation import fit_variation_std, variation_source, with_variation

__all__ = ["ProgressFactory", "fit_file", "record_fit", "fit_record", "fit_joint"]


#: ``progress(method, units, total)``: a context manager yielding a ``callback`` or None.
ProgressFactory = Callable[[str, str, "int | None"], Any]


def _no_progress(method: str, units: str, total: int | None):
    return contextlib.nullcontext(None)


def fit_file(
    plan: Plan,
    path: str,
    *,
    progress: ProgressFactory | None = None,
    command: str | None = None,
    quiet_warnings: bool = True,
    step: Callable[[str], Any] | None = None,
) -> FileFit:
    """Read ``path`` and fit every method of ``plan`` to it (:func:`record_fit`, then :func:`fit_record`).

    Parameters
    ----------
    plan : Plan
        From :func:`prepare`.
    path : str
        The calibration record.
    progress : callable, optional
        ``progress(method, units, total)`` → context manager yielding a callback (or None).
    command : str, optional
        Recorded as ``provenance["command"]`` (default: this process's command line).
    quiet_warnings : bool
        Silence Python warnings during the fit (their text is in each result's ``warnings``).
    step : callable, optional
        ``step(message)`` → context manager around the steps without iterations (reading the
        file, the held-out refits): a spinner on the terminal.

    Returns
    -------
    FileFit
    """
    step = step or (lambda message: contextlib.nullcontext())
    with step(f"reading {path}"):
        survey = read_input(path, plan.options)
    fit = record_fit(plan, path, survey, command=command)
    return fit_record(plan, fit, progress=progress, quiet_warnings=quiet_warnings, step=step)


def record_fit(plan: Plan, path: str, survey, *, command: str | None = None) -> FileFit:
    """What :func:`fit_record` needs of the record ``path`` (read as ``survey``), its results still empty.

    The rows kept (``--windows``, saturated readings left out), the reference in the data's unit (per
    sample with ``--igrf-track``) and its field vector, the state/temperature columns, the unused
    columns for the model check, and the provenance record (``command``: default this process's).
    """
    opts = plan.options
    units = survey.units
    ref_value, ref_info = reference_in_units(plan.reference, dict(plan.reference_info), units, where=path)
    field_vec = plan.field_ned
    if field_vec is None and ref_info.get("field_ned") is not None:
        field_vec = np.array(ref_info["field_ned"], dtype=float)
    keep = select_windows(path, survey, opts.windows)
    keep, saturation = drop_saturated(path, survey, keep)
    _check_magnitudes(path, survey.b[keep])
    if opts.igrf_track:
        ref_value = track_reference(path, survey, opts.date)[keep]
        ref_info.update(total=float(np.mean(ref_value)), units=units, converted_from="nT")
    if plan.variation is not None:  # the observatory's variation at each sample's UTC time (issue 25)
        vector = field_vec if "vector" in plan.methods else None  # the vector fit's reference per sample
        ref_value, ref_info, varied = with_variation(
            path, survey, keep, ref_value, ref_info, plan.variation, opts, field_ned=vector
        )
        field_vec = field_vec if varied is None else varied
    if opts.prior is not None:
        check_prior_units(opts.prior, survey, path)
    prov = provenance_of(path, survey, keep, windows=opts.windows, command=command, streams=opts.streams)
    if plan.drawn_seed is not None:
        prov["seed_drawn"] = plan.drawn_seed  # no seed was given: this one reproduces the run
    terms, prov = per_motor_terms(term_inputs(path, survey, keep, opts), prov, survey.b[keep], ref_value)
    return FileFit(
        str(path), survey, keep, ref_value, [], terms=terms, reference_info=ref_info,
        field_ned=field_vec, provenance=prov, saturation=saturation,
        model_columns=unused_columns(path, survey, keep, opts) or None,
    )  # fmt: skip


def fit_record(
    plan: Plan,
    fit: FileFit,
    *,
    progress: ProgressFactory | None = None,
    quiet_warnings: bool = True,
    step: Callable[[str], Any] | None = None,
) -> FileFit:
    """Fit every method of ``plan`` to the record ``fit`` (its kept rows): the one method loop.

    What ``calibrate``, ``batch`` (through :func:`fit_file`) and the demo (on readings in memory) run:
    each method's fit, the reference record and its uncertainty, the fixed-matrix test, the model
    check against the data, the survey-attitude check and the held-out scores, appended to
    ``fit.results`` in ``plan.methods``' order.

    Parameters
    ----------
    plan : Plan
        The methods and their settings (:func:`prepare`).
    fit : FileFit
        The record (:func:`record_fit`, or built from readings in memory); its ``results`` grow.
    progress, quiet_warnings, step
        As :func:`fit_file`.

    Returns
    -------
    FileFit
        ``fit``, its ``results`` (and ``holdout_text``) filled.
    """
    opts = plan.options
    step = step or (lambda message: contextlib.nullcontext())
    survey, keep, terms, units = fit.survey, fit.keep, fit.terms, fit.survey.units
    b, attitude, field_vec, ref_value, ref_info, prov = (
        fit.b, fit.attitude, fit.field_ned, fit.reference, fit.reference_info, fit.provenance,
    )  # fmt: skip
    # the sample times place the reference's variation in time in the σ (variation_std)
    timed = terms if survey.t_s is None or "times" in terms else {**terms, "times": survey.t_s[keep]}
    # the checks take one field vector: the mean of a reference that varies with the variation record
    field_one = field_vec if field_vec is None or np.ndim(field_vec) == 1 else np.mean(field_vec, axis=0)
    progress = progress or _no_progress
    weights, weighting = sample_weights(opts.weights, b)  # "coverage": 1/count per direction cell; else None
    for name in plan.methods:
        cal, kwargs, errors = _fit_method(plan, fit, name, timed, progress, quiet_warnings, weights)
        cal = with_exponent_uncertainty(cal)  # --state per-motor=auto: the exponent's σ in the coefficients'
        cal = with_weighting(cal, weighting)  # recorded in the settings, with its effective sample count
        if ref_info["kind"] != "estimated":
            cal = variation_source(cal.with_updates(reference={**cal.reference, **ref_info}), ref_info, opts)
            if opts.reference_std is not None:
                cal = with_reference_uncertainty(cal, opts.reference_std)
        if "fix_matrix" in kwargs:  # the fixed matrix tested against the full fit on the same rows
            cal = with_matrix_test(cal, fit, name, field_vec, prov, kwargs, opts.lag, run_calibration)
        cal = check_against_data(
            cal,
            b,
            reference=ref_value,
            t_s=None if survey.t_s is None else survey.t_s[keep],
            attitude=attitude,
            field_ned=field_one,
            columns=fit.model_columns,
            apply_context={k: terms[k] for k in ("state", "temperature", "times") if k in terms},
            noise=plan.noise,
            saturation=fit.saturation,
            position=None if getattr(survey, "position", None) is None else survey.position[keep],
            residual=errors,  # a long plain fit's own |B_cal| - F: no pass of its own over the record
        )
        cal = with_survey_check(cal, field_one, plan.attitudes)
        if opts.holdout is not None:
            with step(f"{name}: refitting on {opts.holdout} held-out time blocks"):
                cal, text = _with_holdout(
                    cal, name, fit, ref_value, kwargs, field_vec, units, opts.holdout, lag=opts.lag
                )
            fit.holdout_text.append(text if len(plan.methods) == 1 else f"{name}: {text}")
        fit.results.append(cal)
    return fit


def _fit_method(
    plan: Plan, fit: FileFit, name: str, timed: dict, progress: ProgressFactory, quiet_warnings: bool, weights=None
):
    """One method's fit of the record ``fit`` (the vector path, or ``seamag.calibrate`` with progress and seeds).

    Returns the calibration, the keyword settings it was run with (``callback`` and ``weights`` included)
    and the fit's own ``|B_cal| − F`` per sample where the estimator kept it (a long plain record: the
    model check reuses it), else None.
    """
    opts, units = plan.options, fit.survey.units
    variation_std = fit_variation_std(opts, fit.reference_info, units)  # a variation record's σ (issue 25)
    kwargs = dict(plan.settings[name])
    if weights is not None:
        kwargs["weights"] = weights
    accepted = accepted_settings(METHODS[name])
    if name == "vector":
        cal = _fit_vector(
            fit.path, fit.survey, fit.keep, fit.field_ned, fit.reference, units, fit.provenance, kwargs, opts.lag,
            timed, variation_std,
        )  # fmt: skip
        return cal, kwargs, None
    total = kwargs.get("iterations", 200) if "iterations" in accepted else None
    with _silenced(quiet_warnings), progress(name, units, total) as callback:
        if callback is not None and "callback" in accepted:
            kwargs["callback"] = callback
        run = _guarded(fit.path, run_calibration)
        common = dict(reference=fit.reference, method=name, units=units, provenance=fit.provenance)
        common.update(field_ned=fit.field_ned, variation_std=variation_std)
        kept: list = []  # the fit's own |B_cal| - F, where the estimator kept it
        cal = run(fit.b, attitude=fit.attitude, **common, **kwargs, **timed, errors_out=kept)
        if opts.n_seeds > 1 and "seed" in accepted:
            again = functools.partial(run, fit.b, attitude=fit.attitude, **common)
            cal = _over_seeds(cal, opts.n_seeds, kwargs, again)
            kept = []  # the best seed's, not the first's
        if callback is not None:  # the line ends on the RMSE the summary prints, not on the last step's cost
            callback(int(cal.fit.get("nit") or 0), final_progress(cal))
    return cal, kwargs, (kept[0] if kept else None)


def final_progress(cal) -> dict:
    """The progress ``info`` of a finished fit: its RMSE on the record at the summary's decimals.

    An estimator's last callback reports the cost of its last accepted step (lm's on a subset, or
    under a robust loss; a search's best before polishing), which is not the calibration's RMSE:
    the progress line would end on 314 nT after lm reached 3.02 nT. ``final`` marks the value the
    line should keep.
    """
    return {"rmse": float(cal.rmse_after), "units": cal.units, "decimals": decimals(cal), "final": True}


def fit_joint(plan: Plan, paths: Sequence[str]):
    """Several inputs, one sensor: :func:`seamag.calibrate_dives` on every file's windows.

    Returns
    -------
    JointCalibration
        With each dive's provenance (file, hash, rows used) and the reference record.
    """
    opts = plan.options
    surveys = [read_input(p, opts) for p in paths]
    units = data_units(list(paths), surveys)
    ref_value, ref_info = reference_in_units(plan.reference, dict(plan.reference_info), units, where=paths[0])
    selections, saturated = [], []
    for p, sv in zip(paths, surveys):
        keep, found = drop_saturated(p, sv, select_windows(p, sv, opts.windows))
        _check_magnitudes(p, sv.b[keep])
        selections.append(keep)
        saturated.append(found)
    names = [Path(p).name for p in paths]
    run = _guarded(paths[0], calibrate_dives)
    joint = run([(sv.b[k], ref_value) for sv, k in zip(surveys, selections)], names=names, units=units)
    consistency = {k: v for k, v in dict(joint.consistency).items() if k in ("p_value", "verdict")}
    dives = []
    for p, sv, k, cal, found in zip(paths, surveys, selections, joint.calibrations, saturated):
        prov = {**cal.provenance, **provenance_of(p, sv, k, windows=opts.windows, streams=opts.streams)}
        cal = cal.with_updates(
            reference={**cal.reference, **ref_info},
            provenance=prov,
            metrics={**cal.metrics, "joint_consistency": consistency},
        )
        cal = check_against_data(
            cal,
            sv.b[k],
            reference=ref_value,
            t_s=None if sv.t_s is None else sv.t_s[k],
            attitude=None if sv.attitude is None else sv.attitude[k],
            field_ned=plan.field_ned,
            noise=plan.noise,
            saturation=found,
        )
        dives.append(with_survey_check(cal, plan.field_ned, plan.attitudes))
    return replace(joint, calibrations=tuple(dives))
