"""The one finish of every fit: validate → start → solve → **finish**, the part all estimators share.

Each estimator supplies its problem (residual, Jacobian or information, parameter packing and
names) and what it alone knows (the anchor of a scalar fit, the gauge of an estimated field, the
dives of a joint fit); everything below is done here, once, for the scalar
(:class:`~._base.ScalarEstimator`), vector (:class:`~._vector.VectorCalibrator`) and joint
(:func:`seamag.calibrate_dives`) fits:

* the metrics every calibration reports (:func:`total_field_metrics`);
* the covariance widened for serially correlated residuals and combined with the reference's
  variation in time (:func:`reference_variation`, :func:`widened_covariance`; the formulas are
  ``_hac.py``'s), and its words (:func:`covariance_method`);
* the warnings of a weakly determined manoeuvre, of spikes and of an optimiser that stopped
  (:func:`weak_warning`, :func:`spike_warning`, :func:`convergence_warning`; the one spike rule is
  :func:`spike_rows`);
* the region check and the status vocabulary (:func:`region_state`, :class:`seamag._results.FitState`);
* the :class:`~seamag.Calibration` itself with the reference's own uncertainty (:func:`finish`, from
  the :class:`FitOutcome` each estimator builds), and the step a wrapping fit (the lag, the state
  columns' lags: ``seamag._lag``) takes to add what it measured (:func:`extend`).

:class:`Estimator` is the contract every class of :data:`seamag.estimators.METHODS` follows.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._calibration import Calibration
from .._identifiability import InformationAnalysis
from .._piecewise import PiecewiseCalibration
from .._region import region_problems
from .._residuals import rms
from .._results import STATE_MEANINGS, FitState
from .._uncertainty import with_reference_uncertainty
from .._units import nt_per_unit
from ..errors import ConvergenceWarning, IdentifiabilityWarning, UsageError
from ._hac import HAC_METHOD, HacResult
from ._hac import widen_covariance as _widen
from ._score_blocks import ScoreBlocks
from ._validation import median_in_place, median_of
from ._variation_covariance import add_variation, variation_words
from ._variation_prior import VariationSums, variation_sums

__all__ = [
    "Estimator",
    "FitOutcome",
    "STATES",
    "SPIKE_SIGMAS",
    "covariance_method",
    "convergence_warning",
    "extend",
    "finish",
    "fit_state",
    "plain",
    "reference_variation",
    "region_state",
    "spike_rows",
    "spike_warning",
    "total_field_metrics",
    "weak_warning",
    "widened_covariance",
]

#: The status vocabulary of every fit (``Calibration.fit["state"]``): :class:`seamag._results.FitState`.
STATES = {state.value: meaning for state, meaning in STATE_MEANINGS.items()}
#: Residuals beyond this many robust standard deviations (1.4826·MAD) are spikes — the one rule.
SPIKE_SIGMAS = 8.0


class Estimator:
    """The contract of every calibration method (scikit-learn's, without scikit-learn).

    Settings are keyword-only and stored unvalidated in ``__init__``;
    ``fit(b, reference=None, *, attitude=None, field_ned=None, weights=None, units="nT",
    provenance=None, times=None, variation_std=None, ...)`` validates, estimates and returns
    ``self``; learned values end in ``_``: ``calibration_`` (a :class:`~seamag.Calibration`),
    ``matrix_``, ``offset_``.

    Attributes
    ----------
    method : str
        The name in :data:`seamag.estimators.METHODS` and in the calibration's ``method``.
    """

    method: str = "base"
    calibration_: Calibration

    def fit(self, b: ArrayLike, reference: float | ArrayLike | None = None, **inputs: Any) -> Estimator:
        """Estimate the correction (each subclass documents its inputs); returns ``self``."""
        raise NotImplementedError(f"{type(self).__name__} does not implement fit")

    @classmethod
    def artefact_of(
        cls, calibration: Calibration, *, times: ArrayLike | None = None, rows: ArrayLike | None = None
    ) -> Calibration | PiecewiseCalibration:
        """What ``seamag calibrate -o`` writes for a calibration of this method: itself (a segmented fit: its pieces).

        Parameters
        ----------
        calibration : Calibration
            The fit's calibration (after the model check).
        times : array_like, shape (n,), optional
            Time of each fitted reading (s), where the artefact places its pieces in time.
        rows : array_like, shape (n,), optional
            Data row of each fitted reading in its file (1-based).
        """
        return calibration

    def _settings(self) -> dict:
        """Settings recorded in the provenance (JSON-ready: the plain values; arrays are left out)."""
        return {k: v for k, v in vars(self).items() if not k.endswith("_") and k != "callback" and plain(v)}


def plain(value: Any) -> bool:
    """Whether a setting is recorded as it is in the provenance (None, a number, a string, a list)."""
    return value is None or isinstance(value, (int, float, str, bool, list, tuple))


#: Rows per block of :func:`total_field_metrics` (as lm's ``CHUNK``): a long record's (n, 3)
#: correction is never held whole.
METRICS_CHUNK = 262_144


def total_field_metrics(
    raw: NDArray[np.float64],
    corrected: NDArray[np.float64] | Callable[[slice], NDArray[np.float64]],
    reference: NDArray[np.float64],
    *,
    error_after: NDArray[np.float64] | None = None,
    magnitude_after: NDArray[np.float64] | None = None,
) -> dict:
    """The total-field metrics every calibration reports (data units).

    A record of one block (:data:`METRICS_CHUNK` rows) is computed on whole arrays; a longer one
    in one pass over blocks (sums about the mean reference, extremes), so that nothing of the
    record's length is held beyond the inputs: the same numbers to rounding.

    Parameters
    ----------
    raw : ndarray, shape (n, 3)
        Readings before the correction.
    corrected : ndarray, shape (n, 3), or callable
        Readings after the correction, or ``corrected(rows)`` giving them for a slice of rows.
    reference : ndarray, shape (n,)
        Reference magnitude per sample.
    error_after : ndarray, shape (n,), optional
        ``|B_cal| − F`` per sample where the fit already has it (a long record's spike test): the
        corrected readings are then not formed again.
    magnitude_after : ndarray, shape (n,), optional
        ``|B_cal|`` per sample of a record of one block where the fit already has it (its spike test's,
        ``np.linalg.norm`` of the same corrected rows): not computed again.
    """
    n = int(raw.shape[0])
    reference = np.broadcast_to(reference, (n,))

    if n <= METRICS_CHUNK:  # np.linalg.norm's numbers, as the report recomputes them (seamag.report)
        f_raw = np.linalg.norm(raw, axis=1)
        if magnitude_after is not None and np.shape(magnitude_after) == (n,):
            f_cal = np.asarray(magnitude_after, dtype=float)
        else:
            f_cal = np.linalg.norm(corrected(slice(None)) if callable(corrected) else corrected, axis=1)
        before = f_raw - reference
        after = f_cal - reference
        return {
            "n_samples": n,
            "rmse_before": rms(before),
            "rmse_after": rms(after),
            "max_abs_error_before": float(np.max(np.abs(before))),
            "max_abs_error_after": float(np.max(np.abs(after))),
            "mean_error_after": float(np.mean(after)),
            "relative_error_after": rms(after) / float(np.mean(reference)),
            "relative_std_before": float(np.std(f_raw) / np.mean(f_raw)),
            "relative_std_after": float(np.std(f_cal) / np.mean(f_cal)),
        }
    # One pass: per block the errors e = |B| − F before and after, their sums, squares and extremes,
    # and the magnitudes' sums about the mean reference F̄ (a shift near their mean, so the variance
    # from the two sums does not cancel).
    shift = float(np.mean(reference[:: max(n // 65_536, 1)]))
    sq, count, top, err_sum = np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)
    dev, dev_sq = np.zeros(2), np.zeros(2)  # Σ(|B| − F̄), Σ(|B| − F̄)² before, after
    for i in range(0, n, METRICS_CHUNK):
        rows = slice(i, min(i + METRICS_CHUNK, n))
        ref = reference[rows]
        f_raw = _norms(raw[rows])
        if error_after is None:
            e_after = _norms(corrected(rows) if callable(corrected) else corrected[rows]) - ref
        else:
            e_after = error_after[rows]
        for k, e in enumerate((f_raw - ref, e_after)):
            top[k] = max(top[k], float(np.max(np.abs(e))))
            err_sum[k] += float(np.sum(e))
            f = e + ref - shift if k else f_raw - shift
            dev[k] += float(np.sum(f))
            dev_sq[k] += float(f @ f)
            e = e[np.isfinite(e)]
            sq[k] += float(e @ e)
            count[k] += e.size
    means = shift + dev / n
    var = np.maximum(dev_sq / n - (dev / n) ** 2, 0.0)
    err = np.where(count > 0, np.sqrt(sq / np.maximum(count, 1)), np.nan)
    rel_std = np.sqrt(var) / means
    return {
        "n_samples": n,
        "rmse_before": float(err[0]),
        "rmse_after": float(err[1]),
        "max_abs_error_before": float(top[0]),
        "max_abs_error_after": float(top[1]),
        "mean_error_after": float(err_sum[1]) / n,
        "relative_error_after": float(err[1]) / float(np.mean(reference)),
        "relative_std_before": float(rel_std[0]),
        "relative_std_after": float(rel_std[1]),
    }


def _norms(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``|v_i|`` of the rows of an (m, 3) array: √(v·v) by einsum (``np.linalg.norm(axis=1)`` takes 5x as long)."""
    v = np.asarray(v, dtype=float)
    return np.sqrt(np.einsum("ij,ij->i", v, v))


# --- covariance ---------------------------------------------------------------------------------
def reference_variation(
    std: float | None, times: ArrayLike | None, n: int, p: int, *, units: str, field: float
) -> VariationSums:
    """The accumulator of the reference's variation in time for a fit of ``p`` parameters on ``n`` samples.

    Parameters
    ----------
    std : float or None
        RMS of the variation about its mean over an hour (``units``; 0: none; None: the default).
    times : array_like, shape (n,), optional
        Sample times (s); without them the record says the variation was not applied.
    n, p : int
        Samples and parameters.
    units : str
        The data's unit (a raw unit, unknown to :func:`seamag._units.nt_per_unit`, scales the
        default with ``field``).
    field : float
        Mean reference field (``units``).
    """
    try:
        per_nt: float | None = nt_per_unit(units)
    except UsageError:
        per_nt = None
    return variation_sums(std, times, n, p, nt_per_unit=per_nt, field=field)


def widened_covariance(
    covariance: ArrayLike,
    sigma2: float,
    gram: ArrayLike,
    scores: ScoreBlocks,
    variation: VariationSums | None,
    *,
    units: str,
    n_parameters: int | None = None,
    score_scale: ArrayLike | None = None,
    loading_scale: ArrayLike | None = None,
    bread: ArrayLike | None = None,
    meat: ArrayLike | None = None,
) -> HacResult:
    """The white (or posterior) covariance widened for serial correlation, then for the reference's variation.

    ``_hac.widen_covariance`` then ``_hac.add_variation`` (their arguments, same units): the one
    wiring of the two, for every fit.
    """
    hac = _widen(
        covariance, sigma2, gram, scores, bread=bread, meat=meat, n_parameters=n_parameters, score_scale=score_scale
    )
    return add_variation(hac, sigma2, variation, loading_scale=loading_scale, units=units)


def covariance_method(white: str, hac: HacResult) -> str:
    """``uncertainty["method"]``: the widening, then ``white`` (how the white part was computed), then the variation."""
    return f"{HAC_METHOD}; white part: {white}{variation_words(hac.variation)}"


# --- warnings -----------------------------------------------------------------------------------
def spike_rows(
    after: NDArray[np.float64], field: float, *, scale: float | None = None, limit: bool = True
) -> NDArray[np.intp]:
    """Indices of isolated outliers of a residual (data units): the one spike rule of every method.

    Beyond :data:`SPIKE_SIGMAS` robust standard deviations (``1.4826·MAD``, or
    ``scale`` when given, e.g. a robust loss's ``f_scale``) of the median.
    Only a few (at most 5 %) of at least 50 samples count as spikes; more is
    a misfit, not spikes (``limit=False``: a robust fit's flagged rows, however
    many). ``field`` (the mean reference, in the residual's unit) sets a floor
    of 1e-6 of the field for exact, noise-free data.
    """
    if after.size < 50 and limit:
        return np.array([], dtype=np.intp)
    centre = median_of(after)  # np.median's number, without its NaN scan (the residual is finite)
    if scale is None:  # one (n,) temporary, its median taken in place
        dev = np.subtract(after, centre)
        np.abs(dev, out=dev)
        sigma = 1.4826 * median_in_place(dev)
        del dev
    else:
        sigma = float(scale)
    limit_abs = max(SPIKE_SIGMAS * sigma, 1e-6 * field)
    step = METRICS_CHUNK  # the test block by block: boolean blocks, not an (n,) |after − centre|
    hits = np.concatenate(
        [np.flatnonzero(np.abs(after[i : i + step] - centre) > limit_abs) + i for i in range(0, after.size, step)]
        or [np.array([], dtype=np.intp)]
    )
    return hits if hits.size <= 0.05 * after.size or not limit else np.array([], dtype=np.intp)


def spike_warning(after: NDArray[np.float64], field: float, remedy: str, *, what: str = "the fit") -> str | None:
    """The warning of :func:`spike_rows`' hits in the residual ``after`` (data units), or None.

    ``remedy``: what to do, after "spikes? " (a robust loss, or removing them).
    """
    spikes = spike_rows(after, field)
    if not spikes.size:
        return None
    return (
        f"{spikes.size} samples (first: sample {spikes[0] + 1}) are off {what} by more than "
        f"{SPIKE_SIGMAS:g}× the robust spread of the others: spikes? {remedy}"
    )


def weak_warning(info: InformationAnalysis, warn_list: list[str], *, prefix: str = "") -> None:
    """Add (and emit, :class:`~seamag.errors.IdentifiabilityWarning`) the weakly determined directions, if any."""
    if info.weak_directions:
        msg = prefix + "weakly determined by this manoeuvre: " + "; ".join(info.weak_directions)
        warn_list.append(msg)
        warnings.warn(msg, IdentifiabilityWarning, stacklevel=4)


def convergence_warning(msg: str, warn_list: list[str], *, emit: bool = True) -> None:
    """Add ``msg`` once and emit it as a :class:`~seamag.errors.ConvergenceWarning` (``emit``)."""
    if msg not in warn_list:
        warn_list.append(msg)
    if emit:
        warnings.warn(msg, ConvergenceWarning, stacklevel=4)


# --- the region and the status vocabulary -------------------------------------------------------
def region_state(
    method: str,
    matrix: NDArray[np.float64],
    offset: NDArray[np.float64],
    field_total: float | None,
    units: str,
    status: int,
    budget_only: bool,
    warn_list: list[str],
) -> tuple[str, list[str]]:
    """The fit's state word and the physical-region problems of ``(W, h)``: the one refusal rule.

    An estimate outside :mod:`seamag._region` is ``"refused"`` and its first
    warning says why (the reason is inserted at the front of ``warn_list``).

    Parameters
    ----------
    method : str
        Method name, for the message.
    matrix, offset : ndarray
        ``W`` (3×3) and ``h`` (3,) in ``units``.
    field_total : float or None
        Reference total field (``units``) that bounds ``|h|``.
    units : str
        Unit of ``offset`` and ``field_total``.
    status : int
        Optimiser status (scipy's convention: > 0 success).
    budget_only : bool
        Whether the method stops on a budget (stochastic searches).
    warn_list : list of str
        The result's warnings; changed in place.

    Returns
    -------
    state : str
        A word of :data:`STATES`.
    refused : list of str
        Why the estimate is outside the region (empty: inside).
    """
    refused = region_problems(matrix, offset, field_total, units)
    if refused:
        warn_list.insert(
            0,
            f"{method}: refused — the estimate is outside the physical region ("
            + "; ".join(refused)
            + "); no calibration is written or applied",
        )
    return fit_state(status, budget_only, bool(refused)), refused


def fit_state(status: int, budget_only: bool, refused: bool) -> str:
    """The word of :class:`seamag._results.FitState` for an optimiser status (scipy's convention: > 0 success)."""
    return FitState.from_status(status, budget_only=budget_only, refused=refused).value


# --- the calibration ----------------------------------------------------------------------------
@dataclass(frozen=True)
class FitOutcome:
    """What one fit supplies to :func:`finish`: its solution, its data and its own blocks (data units).

    Built once by each estimator (scalar, vector, joint); :func:`finish` turns it into the
    :class:`~seamag.Calibration` with the metrics, the region check, the status head and the
    reference's uncertainty written in one place.

    Attributes
    ----------
    method, units : str
        As :class:`~seamag.Calibration`.
    matrix, offset : ndarray
        ``W`` (3×3) and ``h`` (3,), ``units``.
    raw : ndarray, shape (n, 3)
        Readings before the correction (``units``).
    reference_total : ndarray, shape (n,)
        Reference magnitude per sample (``units``).
    status : int
        Optimiser status (scipy's convention: > 0 success).
    message : str
        The optimiser's message.
    uncertainty, identifiability, reference : dict
        The calibration's blocks (the estimator's own).
    fit : dict
        The estimator's own entries of ``fit`` (``nit``, ``history``, ...), after the status head
        (``status``, ``state``, ``success``, ``refused``, ``message``) that :func:`finish` writes.
    warnings : list of str
        The fit's warnings so far; the region's refusal is put first.
    mode : str
        ``"scalar"`` or ``"vector"``.
    corrected : ndarray, shape (n, 3), or callable, optional
        Readings after the correction (``units``), or ``corrected(rows)`` giving them for a slice
        of rows (the metrics then never hold them whole); default ``W·(b − h)`` per row, block by
        block (give it where state or temperature terms also correct).
    provenance : dict
        The calibration's provenance block.
    budget_only : bool
        The method stops on a budget (a stochastic search): its success is ``budget-spent``.
    converged : bool, optional
        Success as the estimator judges it (default ``status > 0``); a refused estimate never succeeds.
    metrics : dict
        Metrics beyond :func:`total_field_metrics` (component RMS, the separate fit's RMS, ...).
    fields : dict
        Further fields of the calibration (``state``, ``temperature`` terms).
    error_after : ndarray, shape (n,), optional
        ``|B_cal| − F`` per sample where the fit computed it (a long record's spike test), so that
        the metrics do not form the correction again.
    magnitude_after : ndarray, shape (n,), optional
        ``|B_cal|`` per sample where the fit computed it (a record of one block's spike test).
    """

    method: str
    units: str
    matrix: NDArray[np.float64]
    offset: NDArray[np.float64]
    raw: NDArray[np.float64]
    reference_total: NDArray[np.float64]
    status: int
    message: str
    uncertainty: dict
    identifiability: dict
    reference: dict
    fit: dict
    warnings: list[str] = field(default_factory=list)
    mode: str = "scalar"
    corrected: NDArray[np.float64] | Callable[[slice], NDArray[np.float64]] | None = None
    provenance: dict = field(default_factory=dict)
    budget_only: bool = False
    converged: bool | None = None
    metrics: dict = field(default_factory=dict)
    fields: dict = field(default_factory=dict)
    error_after: NDArray[np.float64] | None = None
    magnitude_after: NDArray[np.float64] | None = None


def finish(
    outcome: FitOutcome,
    *,
    then: Callable[[Calibration], Calibration] | None = None,
    reference_uncertainty: bool = True,
) -> Calibration:
    """The :class:`~seamag.Calibration` of a fit: metrics, region, status, and the reference's uncertainty.

    Parameters
    ----------
    outcome : FitOutcome
        What the fit supplies (its solution, data and blocks).
    then : callable, optional
        A last step on the calibration before the reference's uncertainty (the coverage profile).
    reference_uncertainty : bool
        Add the reference's own uncertainty (:func:`seamag._uncertainty.with_reference_uncertainty`).

    Returns
    -------
    Calibration
    """
    o = outcome
    warn_list = list(o.warnings)
    field_total = float(np.mean(o.reference_total))
    state, refused = region_state(
        o.method, o.matrix, o.offset, field_total, o.units, o.status, o.budget_only, warn_list
    )
    ok = bool(o.status > 0) if o.converged is None else bool(o.converged)
    head = {
        "status": int(o.status),
        "state": state,
        "success": ok and not refused,
        "refused": refused or None,
        "message": o.message,
    }
    matrix_t = np.asarray(o.matrix).T
    corrected = (lambda rows: (o.raw[rows] - o.offset) @ matrix_t) if o.corrected is None else o.corrected
    cal = Calibration(
        matrix=o.matrix,
        offset=o.offset,
        mode=o.mode,
        units=o.units,
        method=o.method,
        reference=o.reference,
        metrics={
            **total_field_metrics(
                o.raw, corrected, o.reference_total, error_after=o.error_after, magnitude_after=o.magnitude_after
            ),
            **o.metrics,
        },
        uncertainty=o.uncertainty,
        identifiability=o.identifiability,
        warnings=tuple(warn_list),
        provenance=o.provenance,
        fit={**head, **o.fit},
        **o.fields,
    )
    if then is not None:
        cal = then(cal)
    return with_reference_uncertainty(cal) if reference_uncertainty else cal


def extend(
    cal: Calibration,
    *,
    fit: dict | None = None,
    messages: Sequence[str] = (),
    emit: type[Warning] | None = None,
    **fields: Any,
) -> Calibration:
    """The last step of :func:`finish` for a fit that wraps another (the lag, the state columns' lags).

    The wrapped fit's calibration came out of :func:`finish` (its metrics, status head, covariance
    and the reference's uncertainty stay); the wrapper adds what it measured: entries of ``fit``
    after the wrapped fit's, its warnings after the wrapped fit's, and fields of the calibration.

    Parameters
    ----------
    cal : Calibration
        The wrapped fit's calibration (from :func:`finish`).
    fit : dict, optional
        The wrapper's entries of ``fit`` (``lag``, ``state_lag``, ``elapsed_s`` of the whole search);
        the status head is the wrapped fit's and cannot be replaced.
    messages : sequence of str
        The wrapper's warnings.
    emit : Warning subclass, optional
        Also emit each of ``messages`` as this category (e.g. :class:`~seamag.errors.IdentifiabilityWarning`).
    **fields
        Fields of the calibration the wrapper measured (``lag_s``, ``lag_std_s``, ``state``).

    Returns
    -------
    Calibration
    """
    extra = dict(fit or {})
    clash = sorted(set(extra) & {"status", "state", "success", "refused", "message"})
    if clash:
        raise UsageError(f"extend: the status head ({', '.join(clash)}) is the wrapped fit's; a wrapper cannot set it")
    if emit is not None:
        for text in messages:
            warnings.warn(text, emit, stacklevel=4)  # at the wrapper's caller
    return cal.with_updates(fit={**(cal.fit or {}), **extra}, warnings=(*cal.warnings, *messages), **fields)
