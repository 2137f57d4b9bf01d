"""The scalar fit's own part of the finish: metrics, information, covariance, warnings, coverage.

:class:`ScalarFinish` is the half of :class:`~._base.ScalarEstimator` that runs after the search
(its ``_finish`` and helpers, mixed in): the data-unit information analysis (a posterior with the
anchor's prior), the widened covariance (:func:`~._pipeline.widened_covariance`), the warnings a
scalar fit adds (spikes, anchored parameters, the mirror offset, a stop short of convergence) and
what the uncertainty means at attitudes the manoeuvre did not visit; the finish every estimator
shares is :func:`~._pipeline.finish`.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._calibration import Calibration
from .._identifiability import InformationAnalysis, analyse_gram, describe_parameter
from .._model import UPPER
from .._uncertainty import coverage_gap_profile
from ._anchor import ANCHOR_SCALE, ANCHOR_SHEAR_DEG, _design_floor, _gram
from ._hac import ScoreAccumulator, residual_score_blocks
from ._objective import in_data_units
from ._pipeline import (
    METRICS_CHUNK,
    FitOutcome,
    convergence_warning,
    covariance_method,
    finish,
    reference_variation,
    spike_warning,
    weak_warning,
    widened_covariance,
)
from ._state import term_blocks, term_diagnostics
from ._unit_determinant import unit_determinant


class ScalarFinish:
    """The finish of :class:`~._base.ScalarEstimator` (a mixin: it reads the estimator's settings).

    Uses ``method``, ``budget_only``, ``terms_``, ``anchor_``, ``start_``, ``loss``, ``times_``,
    ``variation_std_`` and ``_settings()`` of the estimator it is mixed into.
    """

    # Over 80 lines (about 130 of code): it assembles the FitOutcome block by block (uncertainty, the
    # warnings, history, terms), each a few lines; the computations are the helpers below.
    def _finish(
        self, problem, arr, ref, ref_info, outcome, free, fixed_w, units, provenance, notes, elapsed, ambiguity
    ):
        """The scalar fit's own part of the finish (:func:`~._pipeline.finish` does the rest)."""
        s = problem.scale
        theta = outcome.theta
        r_mat, h = problem.to_data_units(theta)
        warn_list = list(notes)
        if ref is None:
            # Cost is homogeneous in the reference: the F-solution is F·R₁. Choose F so det W = 1.
            f_est = float(np.linalg.det(r_mat)) ** (-1.0 / 3.0) * s
            r_mat = r_mat * (f_est / s)
            ref_used = np.full(arr.shape[0], f_est)
            ref_info["total"] = f_est
            warn_list.append(
                f"no reference field given: the magnitude was estimated ({f_est:.6g} {units}, det W = 1); "
                "the calibration corrects shape and offset but not the absolute scale"
            )
        else:
            ref_used = ref
        matrix, mode = (r_mat, "scalar") if fixed_w is None else (fixed_w, "offset")
        terms = getattr(self, "terms_", None)
        if terms is None:
            # The correction block by block (the metrics and the spike test need magnitudes only):
            # a long record's (n, 3) corrected copy is never held whole.
            matrix_t = matrix.T

            def after_vec(rows: slice) -> NDArray[np.float64]:
                return (arr[rows] - h) @ matrix_t

        else:
            after_vec = problem.effective_data(theta) @ matrix.T
        field_total = float(np.mean(ref_used))
        error_after = magnitude_after = None
        self.errors_ = None  # a long plain fit's |B_cal| − F per sample, for the model check (calibrate)
        if getattr(self, "loss", "linear") == "linear":
            if arr.shape[0] > METRICS_CHUNK and terms is None and fixed_w is None and ref is not None:
                after = _error_after(problem, theta)  # W = R, h = s·h̃: the problem's own magnitude residual
            elif arr.shape[0] > METRICS_CHUNK:
                after = _magnitude(after_vec, arr.shape[0])
                after -= ref_used
            else:  # one block: |B_cal| kept for the metrics too (their own np.linalg.norm, the same numbers)
                magnitude_after = _magnitude(after_vec, arr.shape[0])
                after = magnitude_after - ref_used
            spikes = spike_warning(
                after,
                field_total,
                "use a robust loss (loss='huber', --loss huber with method lm) or remove them",
            )
            if arr.shape[0] > METRICS_CHUNK and terms is None:
                # A long record's errors are kept for the metrics (8 B per sample through the covariance,
                # which after lm's polish makes no pass of its own) instead of forming the correction again.
                error_after = after
                if after is not None and ref is not None:
                    self.errors_ = after
            del after  # else not held through the covariance (8 bytes per sample)
            if spikes:
                warn_list.append(spikes)
        names, info, gram, unit, sandwich = self._information(problem, outcome, free)
        hac = self._covariance(
            problem, theta, free, outcome, names, info, gram, unit, units, field_total, sandwich=sandwich
        )
        if ref is None and fixed_w is None:  # det W = 1 is itself estimated (estimators/_unit_determinant.py)
            hac = unit_determinant(hac, r_mat, names, f_est / s)
        std_full = np.zeros(problem.n_params)
        std_full[free] = np.sqrt(np.diag(hac.covariance))
        matrix_std = np.zeros((3, 3))
        if fixed_w is None:
            matrix_std[UPPER] = std_full[:6]
        white = (
            "linearised (Gauss–Newton) covariance at the solution, σ² (JᵀJ)⁻¹ with scaled columns"
            if sandwich is None
            else "model-based sandwich of the design weights W at the solution, σ̂₀²·(JᵀWJ)⁻¹(JᵀW²J)(JᵀWJ)⁻¹ "
            "with σ̂₀² from the unweighted residual (weights that say how much a sample counts, not how "
            "precise it is)"
        ) + ("; posterior with the anchor's prior" if outcome.penalty is not None else "")
        uncertainty = {
            "offset_std": std_full[6:9],
            "matrix_std": matrix_std,
            "parameters": list(names),
            "covariance": hac.covariance,
            "residual_std": info.sigma,
            "method": covariance_method(white, hac),
            **hac.record(),
        }
        weak_warning(info, warn_list)
        anchored_names = self._anchored_names(outcome, names, info)
        if anchored_names:
            warn_list.append(
                "the manoeuvre does not determine "
                + ", ".join(f"{nm} ({describe_parameter(nm)})" for nm in anchored_names)
                + f": anchored at seamag's defaults (scale 1 ± {ANCHOR_SCALE:g}, shear 0 ± "
                f"{ANCHOR_SHEAR_DEG:g}°; docs/uncertainty.md); the uncertainties include that anchor — check "
                "the predicted error at your survey attitudes (--survey-attitudes) or tilt the vehicle"
            )
        if ambiguity is not None and ambiguity["resolved_by"] != "data":
            chosen = ", ".join(f"{v:.6g}" for v in ambiguity["chosen_offset"])
            other = ", ".join(f"{v:.6g}" for v in ambiguity["other_offset"])
            msg = (
                f"single-axis rotation: two offsets fit every sample equally, h = [{chosen}] {units} (kept) and "
                f"h' = [{other}] {units}; {ambiguity['note']}"
            )
            if ambiguity["resolved_by"] == "plausibility":
                msg += (
                    " — give the reference vector (--site/--date or --field-ned) to decide by the field's "
                    "down component, or tilt the vehicle during the calibration"
                )
            warn_list.append(msg)
        if outcome.status <= 0:
            msg = f"{self.method}: {outcome.message}"
            iterative_stop = outcome.status in (0, -2)
            if iterative_stop and info.weak_directions:
                msg += (
                    " — the cost keeps falling along a direction this manoeuvre does not determine, so "
                    "the weakly determined parameters above are arbitrary: fix the matrix from a lab "
                    "calibration (fix_matrix / --fix-matrix) or calibrate on a manoeuvre with tilt"
                )
            convergence_warning(msg, warn_list, emit=iterative_stop)
        hist = dict(outcome.history)
        if "cost" in hist:
            c = np.asarray(hist["cost"], dtype=float)
            wsum = problem.n if problem.weights is None else float(problem.weights.sum())
            hist["rmse"] = (np.sqrt(c / wsum) * s).tolist()
            hist["relative_error"] = (np.sqrt(c / wsum) * s / field_total).tolist()
        identifiability = info.to_dict()
        if ambiguity is not None:
            identifiability["ambiguity"] = ambiguity
        term_fields: dict[str, Any] = {}
        if terms is not None:
            by_name = dict(zip(names, (float(v) for v in np.sqrt(np.diag(hac.covariance)))))
            term_warn, identifiability["terms"] = term_diagnostics(terms, arr, by_name, info.sigma, units)
            warn_list.extend(term_warn)
            state_block, temperature_block = term_blocks(terms, problem, theta, by_name, units)
            term_fields = {"state": state_block, "temperature": temperature_block}
        supplied = FitOutcome(
            method=self.method,
            units=units,
            matrix=matrix,
            offset=h,
            raw=arr,
            reference_total=ref_used,
            status=outcome.status,
            message=outcome.message,
            uncertainty=uncertainty,
            identifiability=identifiability,
            reference=ref_info,
            fit={
                "nit": int(outcome.nit),
                "nfev": int(outcome.nfev),
                "start": getattr(self, "start_", None),
                "cost": problem.cost_kind,
                "anchored": anchored_names or None,
                "elapsed_s": float(elapsed),
                "history": hist,
                **outcome.extra,
            },
            warnings=warn_list,
            mode=mode,
            corrected=after_vec,
            provenance={"settings": self._settings(), **(provenance or {})},
            budget_only=self.budget_only,
            fields=term_fields,
            error_after=error_after,
            magnitude_after=magnitude_after,
        )
        return finish(supplied, then=lambda cal: _with_coverage(cal, arr, info))

    def _information(self, problem, outcome, free):
        """Names, information analysis (posterior with a penalty), Gram matrix, unit factors and sandwich, data units.

        With design weights (``problem.weights``: coverage weights or a caller's array; a robust loss's
        IRLS weights are precisions and multiply them) the analysis's covariance is the model-based
        sandwich of :func:`~._anchor._design_floor`, and the last item is its ``(bread, meat)`` for the
        widening; else None.
        """
        s = problem.scale
        names = tuple(n for n, f in zip(problem.param_names, free) if f)
        weights = outcome.weights if outcome.weights is not None else problem.weights
        design = problem.weights
        if design is None:
            gram, rss = (
                outcome.normal[:2] if outcome.normal is not None else _gram(problem, outcome.theta, free, weights)
            )
        else:
            gram, rss, gram_d, rss_d, n_d = _gram(problem, outcome.theta, free, weights, design=design)
        # Data units: r [units] = s·r̃; ∂r/∂R = s·∂r̃/∂R; ∂r/∂h [units/units] = ∂r̃/∂h̃.
        unit = np.array([1.0 if in_data_units(n) else s for n in names])
        gram = gram * np.outer(unit, unit)
        info = analyse_gram(gram, rss * s**2, problem.n, names)
        if outcome.penalty is not None:
            # Posterior covariance σ²(JᵀJ + P)⁻¹; identifiability stays that of the data alone.
            pen = np.asarray(outcome.penalty[1], dtype=float)[np.ix_(free, free)]
            h_unit = np.array([s if in_data_units(n) else 1.0 for n in names])
            post = analyse_gram(gram + pen * s**2 / np.outer(h_unit, h_unit), rss * s**2, problem.n, names)
            info = InformationAnalysis(
                info.names,
                post.covariance,
                post.std,
                info.sigma,
                info.singular_values,
                info.rank,
                info.condition_number,
                info.weak_directions,
                info.weak_vectors,
            )
        if design is None:
            return names, info, gram, unit, None
        # σ̂₀² from the residual without the design weights (with a robust loss's weights ρ: rᵀρr)
        meat = gram_d * np.outer(unit, unit) * (rss_d * s**2 / max(n_d - len(names), 1))
        floor, bread = _design_floor(info.covariance, info.sigma**2, gram, meat)
        info = dataclasses.replace(info, covariance=floor, std=np.sqrt(np.diag(floor)))
        return names, info, gram, unit, (bread, meat)

    def _covariance(self, problem, theta, free, outcome, names, info, gram, unit, units, field_total, sandwich=None):
        """The scalar fit's scores (and the reference's loadings) for :func:`~._pipeline.widened_covariance`.

        The anchor's prior enters through the posterior covariance and keeps its treatment there.
        ``sandwich``: :meth:`_information`'s ``(bread, meat)`` of design weights, or None (white).
        """
        s = problem.scale
        weights = outcome.weights if outcome.weights is not None else problem.weights
        variation = reference_variation(
            getattr(self, "variation_std_", None),
            getattr(self, "times_", None),
            problem.n,
            len(names),
            units=units,
            field=field_total,
        )
        found = outcome.scores
        if (
            found is not None
            and found.at is not None
            and np.array_equal(found.at, theta)
            and found.weights is weights
            and (found.variation.model == variation.model if variation.active else True)
        ):
            # The search's last pass over a long record was at theta with these weights: its score
            # sums (and the variation's loadings) are this pass's, already made.
            blocks = found.blocks
            variation = found.variation if variation.active else variation
            found.reference_derivative = None  # its closure holds the problem's (3, n) copy: not kept in result_
        else:
            blocks = residual_score_blocks(
                lambda rows: problem.residual_jacobian(theta, rows),
                problem.n,
                free,
                weights,
                variation=variation,
                reference_derivative=_reference_derivative(problem, theta),
            )
        return widened_covariance(
            info.covariance,
            info.sigma**2,
            gram,
            blocks,
            variation,
            units=units,
            n_parameters=len(names),
            score_scale=s * unit,
            loading_scale=unit,
            bread=None if sandwich is None else sandwich[0],
            meat=None if sandwich is None else sandwich[1],
        )

    def _score_collector(self, problem, free) -> Callable[[NDArray[np.float64]], ScoreAccumulator]:
        """``collect(θ)`` for lm's passes over a long record: the score sums :meth:`_covariance` needs at θ.

        The same accumulator, weights and variation as :meth:`_covariance`'s own pass (the
        variation with the problem's mean reference as the field; :meth:`_covariance` uses the
        sums only where its own variation is the same).
        """
        variation_args = (getattr(self, "variation_std_", None), getattr(self, "times_", None), problem.n)
        units = getattr(self, "units_", "nT")
        field_total = float(np.mean(problem.reference[:: max(problem.n // 4096, 1)])) * problem.scale
        k = int(np.sum(free))

        def collect(theta: NDArray[np.float64]) -> ScoreAccumulator:
            variation = reference_variation(*variation_args, k, units=units, field=field_total)
            return ScoreAccumulator(
                problem.n,
                free,
                problem.weights,
                variation=variation,
                reference_derivative=_reference_derivative(problem, theta),
                at=theta,
            )

        return collect

    def _anchored_names(self, outcome, names, info) -> list[str]:
        """The matrix parameters the anchor holds (those loading the weak directions), or none."""
        if getattr(self, "anchor_", None) is None or outcome.penalty is None:
            return []
        weak_load = np.zeros(len(names))
        for vec in np.atleast_2d(info.weak_vectors):
            if vec.size == len(names):
                weak_load = np.maximum(weak_load, np.abs(vec) / max(np.max(np.abs(vec)), 1e-300))
        anchored = [nm for nm, ld in zip(names, weak_load) if nm.startswith("R_") and ld >= 0.25]
        if not anchored and info.weak_directions:
            anchored = [nm for nm in names if nm.startswith("R_")]
        return anchored


def _reference_derivative(problem, theta) -> Callable[[slice, NDArray[np.float64]], NDArray[np.float64]]:
    """``∂r/∂F`` on a slice of rows given their residual ``r``: ``r(F + 1) − r(F)`` (r is affine in F, any cost)."""
    shifted = copy.copy(problem)
    shifted.reference = _Shifted(problem.reference)  # F + 1 of the rows asked for, not an (n,) copy
    return lambda rows, r: shifted.residual(theta, rows) - r


class _Shifted:
    """``reference + 1`` (normalised units) of the rows indexed, computed when they are asked for."""

    def __init__(self, reference: NDArray[np.float64]) -> None:
        self._reference = reference

    def __getitem__(self, idx) -> NDArray[np.float64]:
        return self._reference[idx] + 1.0


def _magnitude(corrected, n: int) -> NDArray[np.float64]:
    """``|B_cal|`` per sample (data units) of an (n, 3) array or of ``corrected(rows)`` block by block."""
    if not callable(corrected):
        return np.linalg.norm(corrected, axis=1)
    out = np.empty(n)
    if n <= METRICS_CHUNK:  # one block: np.linalg.norm's numbers, as before
        out[:] = np.linalg.norm(corrected(slice(0, n)), axis=1)
        return out
    for start in range(0, n, METRICS_CHUNK):  # √(v·v) per row: np.linalg.norm(axis=1) takes 5x as long
        rows = slice(start, min(start + METRICS_CHUNK, n))
        v = corrected(rows)
        np.sqrt(np.einsum("ij,ij->i", v, v), out=out[rows])
    return out


def _error_after(problem, theta: NDArray[np.float64], rows_per_block: int = 16_384) -> NDArray[np.float64]:
    """``|B_cal| − F`` per sample (data units) of a plain fit with a reference: ``s·(|R(b̃ − h̃)| − F̃)``.

    The problem's magnitude residual on its own (3, n) rows, block by block (two and a half times as
    fast as forming ``(b − h)·Wᵀ``; the same numbers to rounding).
    """
    magnitude = problem.with_cost("magnitude")
    out = np.empty(problem.n)
    for start in range(0, problem.n, rows_per_block):
        rows = slice(start, min(start + rows_per_block, problem.n))
        out[rows] = magnitude.residual(theta, rows)
    out *= problem.scale
    return out


def _with_coverage(cal: Calibration, arr: NDArray[np.float64], info) -> Calibration:
    """Add what the uncertainty means at attitudes the manoeuvre did not visit."""
    if cal.fit.get("refused") or getattr(cal, "state", None) or getattr(cal, "temperature", None):
        # A refused estimate is never applied, not even to predict its error; one with state or
        # temperature terms needs those columns to apply (the profile is of the static part alone).
        return cal
    try:
        profile = coverage_gap_profile(cal, arr)
    except (ValueError, np.linalg.LinAlgError, FloatingPointError):
        return cal
    uncertainty = {**cal.uncertainty, "coverage_gap": profile}
    ident = {**cal.identifiability, "attitude_extrapolation": profile["summary"]}
    if info.weak_directions:
        ident["advice"] = (
            "to determine these parameters, tilt the vehicle during the calibration: pitch and roll of "
            "±20° or more over all headings (e.g. figure-eights with pitch changes, or a tumble on deck); "
            "otherwise fix the matrix from a lab calibration and estimate the offset only"
        )
        ident["linearisation"] = (
            "the linearised uncertainties are optimistic along weak directions (a flat, curved valley): use "
            "seamag.bootstrap_uncertainty for a resampling estimate"
        )
    return cal.with_updates(uncertainty=uncertainty, identifiability=ident)
