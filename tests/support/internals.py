"""The one seam between the tests and seamag's private modules (issue 21).

Tests use the public API (``seamag``, ``seamag.estimators``, ``seamag.io``, ``seamag.acquisition``,
``seamag.workflow``, ...) wherever a name is public there. What they need from inside the
library, and only that, comes from here::

    from support.internals import ScalarProblem, pack
    from support.internals import atomic_module as _atomic  # a module, to monkeypatch

so that a refactor that moves a private name updates :data:`SEAM` in this file and no test.
``tools/check_imports.py`` (``make check``) fails when a test outside ``tests/support`` imports
a private seamag module itself.

The names are resolved lazily (:pep:`562`): ``from support.internals import X`` imports only the
module that holds ``X``, so a test file costs the imports it needs and no more, and a module
being edited elsewhere breaks only the tests that use it. :func:`resolve_all` resolves every
name at once (``tests/test_architecture.py`` calls it), so a moved name fails one test, here.

A ``*_module`` name is the module object itself, for attribute-style use and for
``monkeypatch.setattr(module, "name", ...)``: patch the module, never a copied name.
"""

from __future__ import annotations

import importlib
from typing import Any

#: ``{private module: its names the tests use}``, grouped by package. A name is ``"name"``,
#: or ``"alias=name"`` where two modules have the same name; ``"alias=*"`` is the module itself.
SEAM: dict[str, tuple[str, ...]] = {
    # seamag, the foundations: units, axis conventions, stream resampling, results, the one RMS
    "seamag._distributions": ("chi2_sf", "f_sf", "normal_cdf"),
    "seamag._declared": ("declared=*",),
    "seamag._units": (
        "FIELD_UNITS",
        "canonical_unit",
        "check_same_units",
        "convert",
        "from_nt",
        "is_field_unit",
        "known_unit",
        "nt_per_unit",
        "reference_in_units",
        "same_unit",
        "to_nt",
        "unit_slip",
    ),
    "seamag._attitude": ("fit_rotation", "kabsch"),
    "seamag._sync": (
        "AttitudeSpline",
        "RotationMatrices",
        "increasing_times",
        "interpolate_attitude",
        "interpolate_heading",
        "interpolate_linear",
        "rotations_from_attitude",
    ),
    "seamag._moving_terms": ("apply_terms",),
    "seamag._results": ("STATE_WORDS", "Reason", "Severity"),
    "seamag._residuals": ("max_abs", "rms"),
    "seamag._region": ("region_module=*",),
    # seamag._igrf, the reference field (the public field functions are seamag's)
    "seamag._igrf": ("igrf_reference", "parse_date", "parse_site"),
    "seamag._igrf._coefficients": ("igrf_coefficients_module=*",),
    # the artefact
    "seamag._calibration": ("FRAME",),
    # seamag.estimators: the objective, the pipeline and the estimators' parts
    "seamag.estimators._objective": ("PARAM_NAMES", "ScalarProblem", "StateProblem", "VectorProblem", "pack", "unpack"),
    "seamag.estimators._pipeline": (
        "METRICS_CHUNK",
        "SPIKE_SIGMAS",
        "STATES",
        "extend",
        "fit_state",
        "spike_rows",
        "total_field_metrics",
    ),
    "seamag.estimators._roots": (
        "PLANE_CHUNK",
        "corrected_moments",
        "mirror_roots",
        "off_axis_radius",
        "plane_of",
        "plane_of_moments",
        "plane_of_rows",
    ),
    "seamag.estimators._validation": ("checked_readings", "median_of", "validate_reference"),
    "seamag.estimators._lm_solver": ("lm_module=*",),
    "seamag.estimators._hac": ("HacResult", "residual_score_blocks", "widen_covariance"),
    "seamag.estimators._score_blocks": ("ScoreBlocks",),
    "seamag.estimators._variation_prior": ("variation_sums",),
    "seamag.estimators._variation_covariance": ("add_variation", "estimate_variation_rate"),
    "seamag.estimators._matrix_test": ("integrated_time", "matrix_test", "matrix_test_message"),
    "seamag.estimators._quadric": ("ellipsoid_constraint", "fit_ellipsoid_constrained", "fit_quadric", "fit_sphere"),
    "seamag.estimators._segments": ("read_segments", "turn_segments"),
    "seamag.estimators._state": ("state_column_at",),
    "seamag.estimators._swarm": ("seed_histories",),
    "seamag.estimators._swarm_operators": (
        "SearchSpace",
        "_Evaluator",
        "adaptive_probability",
        "arithmetic_crossover",
        "fitness",
        "inertia_weight",
        "mutate",
        "pso_velocity",
        "sus_pointers",
        "sus_select",
    ),
    "seamag.estimators._swarm_settings": (
        "DEFAULT_VARIANT",
        "MAX_SAMPLE_EVALUATIONS",
        "PRESETS",
        "VARIANTS",
        "search_budget",
    ),
    "seamag.estimators._vector": ("validate_attitude",),
    # seamag, the fit's measurements (DirectionCoverage is seamag.acquisition's)
    "seamag._coverage": ("MAX_WEIGHT", "N_CELLS", "balanced_rows", "cell_of", "coverage_weights", "effective_samples"),
    "seamag._uncertainty": ("with_reference_uncertainty",),
    "seamag._checks": ("check_against_data",),
    # seamag's calibrate layer: the fit's wrappers (lag, state lags, held-out blocks)
    "seamag._calibrate": ("estimate", "sample_weights"),
    "seamag._lag": ("estimate_lag", "shift_attitude", "lag_module=*"),
    "seamag._lag_profile": ("_orthonormal_basis",),
    "seamag._state_lag": ("calibrate_with_state_lags",),
    "seamag._holdout_vector": ("best_rotation",),
    # the trust rule
    "seamag._trust": ("THRESHOLDS", "finding_severity", "live_stop"),
    # simulation and scenarios
    "seamag._scenarios": ("PAPER_DATE", "PAPER_SITE", "SCENARIOS", "simulate_anomaly_survey"),
    "seamag._sensor_model": ("rereference_temperature",),
    "seamag._simulate": ("simulate_module=*",),
    # seamag.workflow: the steps' modules (the package's public names are its own)
    "seamag.workflow._apply": ("apply_module=*",),
    "seamag.workflow._batch": ("batch_module=*",),
    "seamag.workflow._batch_pool": ("FAULT_ENV", "batch_pool_module=*"),
    "seamag.workflow._batch_lock": ("LOCK_NAME", "_OutLock"),
    "seamag.workflow._compasses": ("calibrate_compasses",),
    "seamag.workflow._diagnose": ("diagnose_module=*",),
    # seamag.io: atomic writes, cells and reading, sources, windows
    "seamag.io._atomic": ("atomic_module=*",),
    "seamag.io._parts": ("_LIVE_TEMPS", "remove_live_temps"),
    "seamag.io._targets": ("kind_of_mode",),
    "seamag.io._cells": ("cells_module=*",),
    "seamag.io._columns": ("_Layout",),
    "seamag.io._reading": ("default_max_samples", "reading_module=*"),
    "seamag.io._source": ("_Source",),
    "seamag.io._writing": ("writing_module=*",),
    "seamag.io._windows": ("TimeWindow", "read_windows", "window_mask", "windows_from"),
    # seamag.io.logs: the log formats' parts
    "seamag.io.logs": ("_EXTENSIONS",),
    "seamag.io.logs._dataflash": ("LEAP_TABLE_VALID_UNTIL", "gps_to_utc", "motor_after_matrix"),
    "seamag.io.logs._px4": ("px4_rotation",),
    "seamag.io.logs._record": ("synchronise",),
    # seamag.acquisition: frames and the MAVLink live source
    "seamag.acquisition._frames": ("_crc_rows",),
    "seamag.acquisition._mavlink": ("MavlinkLiveCalibration",),
    # seamag.survey: the gridded anomaly map
    "seamag.survey._grid": ("Track", "grid_anomaly", "local_to_lonlat", "read_track", "require_map_extra"),
    # seamag.report: the page's analysis, numbers, figures and verdicts; the terminal tables
    "seamag.report._analysis": ("coverage_counts", "envelope", "prepare", "table_indices"),
    "seamag.report._figure_context": ("FigureContext",),
    "seamag.report._figures": ("in_display_unit",),
    "seamag.report._format": ("Numbers", "decimals", "insignificant_numbers", "pm", "sig", "unit_words"),
    "seamag.report._html": ("tidy_numbers",),
    "seamag.report._map": ("map_figure",),
    "seamag.report._moving": ("fig_moving_field", "lag_text", "moving_caption"),
    "seamag.report._overview": ("departures",),
    "seamag.report._survey_page": ("map_spacing", "survey_page"),
    "seamag.report._palette": ("method_style",),
    "seamag.report._residual_figures": ("_cell_mean", "fig_heading_deviation"),
    "seamag.report._swing": ("compass_heading", "fit_deviation", "swing_table", "visited_headings", "wrap180"),
    "seamag.report._time_figures": ("fig_history",),
    "seamag.report._verdict": ("calibration_verdicts", "REPORT_STATE_WORDS=STATE_WORDS"),
    "seamag.report._render": ("render_module=*",),
    "seamag._tables": ("format_comparison", "format_summary", "status_word", "tables_module=*"),
    # seamag.cli: the commands' modules and helpers
    "seamag.cli._app": ("app_module=*",),
    "seamag.cli._acquisition": ("convert_command=convert",),
    "seamag.cli._live_body": ("_recording",),
    "seamag.cli._progress": ("progress", "progress_enabled", "status", "progress_module=*"),
}


def _table() -> dict[str, tuple[str, str]]:
    """``{exported name: (module, attribute or "*")}``; a name given twice is an error."""
    out: dict[str, tuple[str, str]] = {}
    for module, names in SEAM.items():
        for entry in names:
            alias, _, attribute = entry.partition("=")
            if alias in out:
                raise RuntimeError(f"support.internals: {alias!r} is given by {out[alias][0]} and {module}")
            out[alias] = (module, attribute or alias)
    return out


_WHERE = _table()

__all__ = sorted(_WHERE)  # the names of SEAM, resolved by __getattr__


def __getattr__(name: str) -> Any:
    """The private object ``name`` (imported on first use, then kept in this module)."""
    try:
        module, attribute = _WHERE[name]
    except KeyError:
        raise AttributeError(
            f"support.internals has no {name!r}: add it to SEAM (tests/support/internals.py)"
        ) from None
    found = importlib.import_module(module)
    if attribute != "*":
        try:
            found = getattr(found, attribute)
        except AttributeError:
            raise AttributeError(
                f"support.internals: {module} has no {attribute!r} any more; point SEAM at its new home"
            ) from None
    globals()[name] = found
    return found


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))


def resolve_all() -> dict[str, Any]:
    """Every name of :data:`SEAM`, resolved (raises AttributeError naming the first that moved)."""
    return {name: __getattr__(name) for name in _WHERE}
