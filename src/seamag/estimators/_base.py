"""The estimator contract every calibration method follows.

scikit-learn's habits without scikit-learn: settings are keyword-only and stored
unvalidated in ``__init__``; ``fit(b, reference)`` validates, estimates and
returns ``self``; learned values end in ``_`` (``calibration_``, ``matrix_``,
``offset_``, ``result_``). A subclass implements only :meth:`_estimate`, which
works on a :class:`~seamag.estimators._objective.ScalarProblem` (normalised
units) and returns an :class:`EstimateOutcome`; everything else — input checks
(:mod:`._validation`), the reference, fixed parameters, the anchor (:mod:`._anchor`) and
the mirror roots — is done here once. The scalar fit's own finish (information,
covariance, its warnings) is :class:`~._scalar_finish.ScalarFinish`, mixed in; the finish
every estimator shares (metrics, the region and the :class:`~seamag.Calibration`) is
:mod:`._pipeline`'s.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._model import scalar_reduction
from ..errors import UsageError
from ._anchor import ANCHOR_SCALE, AXIS_FIELD_CONFLICT, _anchor, _expected_component, _in_plane_scale
from ._objective import COSTS, N_PARAMS, ScalarProblem, pack, unpack
from ._pipeline import Estimator
from ._quadric import closed_form_start, fit_sphere
from ._roots import (
    PLANE_CHUNK,
    Plane,
    choose_root,
    circle_offset,
    corrected_moments,
    mirror_roots,
    null_spread,
    off_axis_radius,
    planar_start,
    plane_of,
    plane_of_moments,
    plane_of_rows,
)
from ._scalar_finish import ScalarFinish
from ._state import build_terms
from ._validation import (
    FEW_SAMPLES,
    RATIO_USUAL,
    _magnitude_ratio,
    checked_readings,
    validate_matrix,
    validate_reference,
    validate_weights,
)

__all__ = ["EstimateOutcome", "ScalarEstimator"]

#: Reduced models of the scalar correction (``model=``).
MODELS = ("full", "diagonal", "offset")


@dataclass
class EstimateOutcome:
    """What an estimator's search returns (normalised units).

    Attributes
    ----------
    theta : ndarray, shape (9,)
    status : int
        > 0 success, 0 iteration limit, < 0 failure (scipy's convention).
    message : str
    nit, nfev : int
        Iterations and cost evaluations (a population of P counts P).
    history : dict of list
        Per iteration: ``cost`` (normalised, ``Σ w r²``). Filled in data units
        (``rmse``, ``relative_error``) by the base class.
    extra : dict
        Method-specific results that go into the calibration's ``fit`` block.
    penalty : (ndarray, ndarray), optional
        ``(μ, P)`` of a Gaussian prior used (MAP), for the posterior covariance.
    weights : ndarray, optional
        Final sample weights of a reweighted (robust) fit.
    normal : (ndarray, float, ndarray), optional
        ``(JᵀWJ, rᵀWr, r)`` of the data at ``theta`` (free parameters, normalised
        units, ``W`` the final weights) when the search has them: the finishing
        steps reuse them instead of evaluating the Jacobian again.
    scores : ScoreAccumulator, optional
        The score sums of the data at ``theta`` gathered during the search's last pass over a long
        record (``_hac.ScoreAccumulator``, its ``at`` the parameters): the finish's covariance reuses
        them instead of another pass.
    """

    theta: NDArray[np.float64]
    status: int
    message: str
    nit: int = 0
    nfev: int = 0
    history: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)
    penalty: tuple | None = None
    weights: NDArray[np.float64] | None = None
    normal: tuple | None = None
    scores: Any = None


class ScalarEstimator(ScalarFinish, Estimator):
    """Base class of the scalar (magnitude-reference) calibration methods.

    Parameters
    ----------
    fix_matrix : array_like, shape (3, 3), optional
        Keep the correction matrix fixed (a lab or deck calibration) and
        estimate the offset only.
    model : {"full", "diagonal", "offset"}
        Which parameters to estimate: all nine; scales and offset; offset only
        with ``R = I``.
    callback : callable, optional
        ``callback(iteration, info: dict)`` for progress.

    Attributes
    ----------
    calibration_ : Calibration
        The result.
    result_ : EstimateOutcome
        The search's raw outcome (normalised units).
    errors_ : ndarray, shape (n,), or None
        ``|B_cal| − F`` per sample (data units) of a plain record longer than one chunk with a
        reference (what :func:`seamag.calibrate`'s model check reuses); None otherwise.
    """

    method: str = "base"
    #: Default scalar cost of the method (``cost=None``); the paper's methods keep its eq. (22).
    default_cost: str = "magnitude"
    #: Whether ``_estimate`` refines its start locally (a second start finds the other root).
    refines_start: bool = False
    #: Whether ``_estimate`` honours ``self.anchor_`` (a Gaussian penalty anchoring weak parameters).
    supports_anchor: bool = False
    #: Whether the method stops on a budget rather than a convergence test (stochastic searches).
    budget_only: bool = False
    #: Whether the method fits state and temperature terms (``fit(state=, temperature=)``; lm).
    supports_terms: bool = False

    def __init__(
        self,
        *,
        fix_matrix: ArrayLike | None = None,
        model: str = "full",
        cost: str | None = None,
        callback: Callable | None = None,
    ) -> None:
        self.fix_matrix = fix_matrix
        self.model = model
        self.cost = cost
        self.callback = callback

    # --- to be implemented -------------------------------------------------------------
    def _estimate(
        self, problem: ScalarProblem, theta0: NDArray[np.float64], free: NDArray[np.bool_]
    ) -> EstimateOutcome:
        raise NotImplementedError

    def _user_prior(self) -> bool:
        """Whether the user gave a prior (then nothing is anchored by default)."""
        return getattr(self, "prior", None) is not None or getattr(self, "tolerances", None) is not None

    # --- the one pipeline: validate → start → solve → finish ----------------------------
    # Over 80 lines with its numpydoc docstring (about 125 of code): the one scalar pipeline, validate →
    # start → solve → finish, read top to bottom; the anchor and axis-observation decisions share its locals.
    def fit(
        self,
        b: ArrayLike,
        reference: float | ArrayLike | None = None,
        *,
        weights: ArrayLike | None = None,
        units: str = "nT",
        provenance: dict | None = None,
        field_ned: ArrayLike | None = None,
        attitude: ArrayLike | None = None,
        state: Any = None,
        temperature: ArrayLike | None = None,
        times: ArrayLike | None = None,
        variation_std: float | None = None,
    ) -> ScalarEstimator:
        """Estimate the correction from raw readings and a reference magnitude.

        Parameters
        ----------
        b : array_like, shape (n, 3)
            Raw readings (``units``).
        reference : float or array_like, shape (n,), optional
            Reference total field (``units``): a constant (IGRF at the site)
            or one per sample. ``None``: the magnitude is estimated and only the
            shape is corrected (``det W = 1``); said in the warnings.
        weights : array_like, shape (n,), optional
            Sample weights.
        units : str
            Unit of ``b`` and ``reference``, recorded in the calibration.
        provenance : dict, optional
            Extra provenance (input file, sha256, ...) stored in the result.
        field_ned : array_like, shape (3,) or (n, 3), optional
            The reference field *vector* (north, east, down; ``units``), e.g.
            the IGRF at the site. A magnitude fit does not use it, but it
            decides between the two offset roots of a single-axis rotation
            (``docs/uncertainty.md``, "Mirror offset").
        attitude : array_like, shape (n, 3), optional
            Roll, pitch, heading (degrees), used with ``field_ned`` for the same
            decision; without it the vehicle is taken to be upright.
        state : mapping of name → array (n,), optional
            State columns (currents, throttles, RPM ...): a coefficient 3-vector
            per column is fitted (``docs/moving_field.md``; methods with
            ``supports_terms`` only, i.e. lm).
        temperature : array_like, shape (n,), optional
            Sensor temperature (°C): offset and per-axis scale drift about ``T₀``.
        times : array_like, shape (n,), optional
            Sample times (s), for ``state_derivative`` and to place the reference's variation in time
            in the covariance (``estimators/_variation_prior.py``; without them the record says it was not applied).
        variation_std : float, optional
            RMS of the reference's variation in time about its mean over an hour (data units; 0: none).
            Default :data:`~._variation_prior.VARIATION_STD_NT` in the data's unit.

        Returns
        -------
        self
        """
        start_time = time.perf_counter()
        self.times_, self.variation_std_ = times, variation_std
        readings, ref, w, notes = self._validate(b, reference, weights)
        arr = readings.values  # the checks' own moments (readings.mean, .cov) give the readings' plane below
        n = arr.shape[0]
        self.units_ = units  # a search whose rule depends on the unit (GA's fitness) reads it
        ref_info: dict[str, Any]
        if ref is None:
            ref_info = {"kind": "estimated"}
        else:
            ref_info = {"kind": "constant" if np.ptp(ref) == 0 else "per-sample", "total": float(ref.mean())}
        cost_kind = self.default_cost if getattr(self, "cost", None) is None else self.cost
        if cost_kind not in COSTS:
            raise UsageError(f"cost: unknown cost {cost_kind!r}; choose one of {', '.join(COSTS)}")
        problem = ScalarProblem(arr, ref if ref is not None else _unit_reference(arr), w, cost_kind)
        free, fixed_w = self._free_parameters()
        if fixed_w is not None and ref is None:
            # With W fixed the scale is fixed too, so the field's magnitude cannot be estimated (the
            # free-matrix fit sets it by det W = 1): without a reference every residual is the
            # field's own mismatch, and the fit would be confidently wrong.
            raise UsageError(
                "fix_matrix: a fixed matrix needs the reference field's magnitude (reference, or site and date)",
                setting=("fix_matrix", "reference"),
            )
        geometry = plane_of_moments(readings.mean, readings.cov)  # as plane_of(arr), from the checks' one pass
        theta0 = self._start(problem, fixed_w, geometry)
        if getattr(self, "model", "full") == "diagonal" and fixed_w is None:
            theta0[[1, 2, 4]] = 0.0
        self.terms_ = self._terms(n, state, temperature, times, attitude)
        if self.terms_ is not None:
            problem = self.terms_.problem(problem)
            theta0 = problem.extend(theta0)
            free = np.concatenate([free, np.ones(problem.n_params - N_PARAMS, bool)])

        anchor_wanted = self.supports_anchor and fixed_w is None and not self._user_prior() and free[:6].any()
        # Single-axis data are anchored from the start (their valley has no end); otherwise the
        # residual variance the decision needs is known only after a first fit.
        single_axis = geometry.ratio < SINGLE_AXIS_RATIO
        # On a spin about the vertical the field's component along the rotation axis is the reference's
        # down component: an observation that splits the in-plane scale from that component.
        axis_field = None
        drifting = self.terms_ is not None and self.terms_.temperature is not None
        if anchor_wanted and geometry.planar and field_ned is not None and drifting:
            # The observation pins the mean axis component; with temperature terms that component drifts
            # with the scale and offset drifts, and pinning the mean biased h_T,z and s_T by 3σ (12 level
            # spins at 20 → 2 °C): left out, the drift terms' σ are honest (RMS z 0.9–1.3).
            notes.append(
                "single-axis record with temperature terms: the reference's down component is not used as an "
                "observation of the field along the rotation axis (it cannot follow the drift); the scales are "
                "the anchor's alone"
            )
        elif anchor_wanted and geometry.planar and field_ned is not None:
            expected = _expected_component(geometry.normal, field_ned, attitude, n)
            axis_field = None if expected is None else abs(expected) / problem.scale

        def anchored_run(axis_field):
            self.axis_field_, self.anchor_single_ = axis_field, single_axis
            self.anchor_ = (
                _anchor(problem, theta0, free, single_axis=True, axis_field=axis_field)
                if anchor_wanted and single_axis
                else None
            )
            outcome = self._run(problem, theta0, free, units)
            if anchor_wanted and self.anchor_ is None:
                reuse = outcome.normal if outcome.weights is None else None
                self.anchor_ = _anchor(problem, outcome.theta, free, axis_field=axis_field, normal=reuse)
            if self.anchor_ is not None and outcome.extra.get("prior") != "anchor":
                again = self._run(problem, outcome.theta, free, units)
                again.nit += outcome.nit
                again.nfev += outcome.nfev
                outcome = again
            return outcome

        outcome = anchored_run(axis_field)
        if axis_field is not None and self.anchor_ is not None:
            scale = _in_plane_scale(outcome.theta, geometry, arr)
            if ref is not None and abs(scale - 1.0) > AXIS_FIELD_CONFLICT * ANCHOR_SCALE:
                # The observation assumes a turn about the vertical; a record that turned about another
                # axis (a tilted turntable) makes it pull the in-plane scale far from any sensor's.
                notes.append(
                    f"the reference's down component, taken as the field along the rotation axis, implies an "
                    f"in-plane scale of {scale:.3g} (a sensor's is 1 ± {ANCHOR_SCALE:g}): the record did not turn "
                    "about the vertical, so it was not used — give the attitude (roll, pitch, heading columns)"
                )
                outcome = anchored_run(None)
            elif attitude is None:
                notes.append(
                    "single-axis record: the field along its rotation axis was taken from the reference's down "
                    "component (a turn in heading about the vertical); give the attitude if it turned otherwise"
                )
        if fixed_w is not None:
            outcome.theta[:6] = theta0[:6]
        ambiguity = None
        if geometry.planar or self._corrected_plane(problem, outcome.theta, readings).planar:
            # a long plain record's means along the axis from its moments, not from (n, 3) corrected copies
            long = n > PLANE_CHUNK and type(problem) is ScalarProblem
            moments = (readings.mean / problem.scale, readings.cov / problem.scale**2) if long else None
            outcome, ambiguity = self._resolve_mirror(
                problem, outcome, free, units, field_ned, attitude, n, moments=moments
            )
        self.result_ = outcome
        self.calibration_ = self._finish(
            problem,
            arr,
            ref,
            ref_info,
            outcome,
            free,
            fixed_w,
            units,
            provenance,
            notes,
            time.perf_counter() - start_time,
            ambiguity,
        )
        self.matrix_ = self.calibration_.matrix
        self.offset_ = self.calibration_.offset
        return self

    @staticmethod
    def _corrected_plane(problem, theta, readings) -> Plane:
        """The plane of the corrected readings ``R·(b − h)`` (normalised units) at ``theta``.

        A plain record's from the readings' own mean and scatter mapped through the correction (an
        affine map: ``R·(b̄ − h)`` and ``R·S·Rᵀ``, no pass over the record; the same plane to rounding,
        and only whether it is planar is used); with state or temperature terms from the corrected
        readings themselves.
        """
        if type(problem) is not ScalarProblem:
            return plane_of_rows(lambda rows: problem.corrected(theta, rows), problem.n)
        r, h = unpack(theta[:N_PARAMS])
        s = problem.scale
        return plane_of_moments(r @ (readings.mean / s - h), r @ (readings.cov / s**2) @ r.T)

    def _validate(self, b, reference, weights):
        """Readings (:class:`~._validation.CheckedReadings`), reference, weights and the checks' notes (one place)."""
        readings = checked_readings(b)
        n = readings.values.shape[0]
        ref = validate_reference(reference, n, readings)
        notes: list[str] = []
        ratio = None if ref is None else _magnitude_ratio(readings, ref)  # its medians once (cached by the readings)
        if ratio is not None and not RATIO_USUAL[0] < ratio < RATIO_USUAL[1]:
            notes.append(
                f"the readings' median magnitude is {ratio:.3g} × the reference field: a scale "
                "error or hard iron that large is rare; check the units of the data and of the reference"
            )
        if n < FEW_SAMPLES:
            notes.append(
                f"only {n} samples for up to 9 parameters: the fit is nearly saturated, its residual is "
                "optimistic and its uncertainties are rough; record more orientations if you can"
            )
        return readings, ref, validate_weights(weights, n), notes

    def _terms(self, n, state, temperature, times, attitude):
        """The state and temperature terms of the fit (``_state.build_terms``), or None."""
        if state is None and temperature is None:
            return None
        if not self.supports_terms:
            raise UsageError(
                f"method {self.method!r} does not fit state or temperature terms: use method 'lm' "
                "(--state/--temperature are fitted by lm and the vector method)"
            )
        return build_terms(
            n,
            state=state,
            state_derivative=bool(getattr(self, "state_derivative", False)),
            temperature=temperature,
            temperature_name=getattr(self, "temperature_name", None) or "temperature",
            temperature_model=getattr(self, "temperature_model", "linear"),
            temperature_reference=getattr(self, "temperature_reference", None),
            time=times,
            attitude=attitude,
        )

    def _free_parameters(self) -> tuple[NDArray[np.bool_], NDArray[np.float64] | None]:
        """Which of the 9 parameters are estimated, and the fixed matrix if any."""
        free = np.ones(N_PARAMS, bool)
        fixed_w = None
        model = getattr(self, "model", "full")
        if model not in MODELS:
            raise UsageError(f"model: unknown model {model!r}; choose one of {', '.join(MODELS)}")
        if model == "offset" and self.fix_matrix is None:
            fixed_w = np.eye(3)
            free[:6] = False
        elif model == "diagonal":
            free[[1, 2, 4]] = False
        if self.fix_matrix is not None:
            fixed_w = validate_matrix(self.fix_matrix)
            free[:6] = False
        return free, fixed_w

    def _run(self, problem, theta0, free, units) -> EstimateOutcome:
        """``_estimate`` with the progress callback converted to data units."""
        user_callback = self.callback
        if user_callback is not None:
            n_eff = problem.n if problem.weights is None else float(problem.weights.sum())

            def callback(iteration, info, _user=user_callback, _s=problem.scale, _n=n_eff):
                if "cost" in info and "rmse" not in info:
                    info = {**info, "rmse": float(np.sqrt(max(info["cost"], 0.0) / _n) * _s), "units": units}
                return _user(iteration, info)

            self.callback = callback
        try:
            return self._estimate(problem, np.array(theta0, dtype=float), free)
        finally:
            self.callback = user_callback

    def _start(
        self, problem: ScalarProblem, fixed_w: NDArray[np.float64] | None, geometry: Plane
    ) -> NDArray[np.float64]:
        """Closed-form start: ellipsoid/sphere fit; on single-axis data one of the circle's two roots."""
        if fixed_w is None and not geometry.planar:
            theta0, how = closed_form_start(problem)
            self.start_ = how
            return theta0
        if fixed_w is not None:
            _, r0 = scalar_reduction(fixed_w)
        else:
            # a long record's in-plane ellipse from evenly spaced rows (at most one chunk of them)
            step = 1 if problem.n <= PLANE_CHUNK else -(-problem.n // PLANE_CHUNK)
            w0, h0 = planar_start(problem.b[::step], problem.reference[::step])
            self.start_ = "in-plane ellipse, anchor defaults along the axis (single-axis rotation)"
            return pack(scalar_reduction(w0)[1], h0)
        corrected = problem.b @ r0.T
        if plane_of(corrected).planar:
            centre = circle_offset(corrected, problem.reference)
            self.start_ = "circle (single-axis rotation: one of two offset roots)"
        else:
            centre, _ = fit_sphere(corrected)
            self.start_ = "sphere of the corrected readings"
        return pack(r0, np.linalg.solve(r0, centre))

    # Over 80 lines (about 90 of code): both offset roots fitted and compared in one place, so the choice
    # and the ambiguity block it records cannot drift apart.
    def _resolve_mirror(self, problem, outcome, free, units, field_ned, attitude, n, moments=None):
        """Examine both offset roots of a (nearly) single-axis rotation and keep one (``_roots``).

        ``moments``: the readings' mean and scatter (normalised units) of a long plain record, from
        which the corrected readings' means along the axis follow (``_roots.corrected_moments``).
        """
        s = problem.scale

        def axis_mean(theta) -> float:  # mean component of the corrected readings along the axis
            if moments is None:
                return float(np.mean(problem.corrected(theta) @ normal))
            r_c, h_c = unpack(theta[:N_PARAMS])
            return float(normal @ corrected_moments(r_c, h_c, moments)[0])

        r, h = unpack(outcome.theta)
        h_plus, h_minus, t, normal = mirror_roots(r, h, problem.b, problem.reference, moments=moments)
        if t * s <= 1e-9 * s:
            return outcome, None
        # The estimate already sits on one root when its axis component is ±t: it is reused, and
        # only the other root is fitted (a second full fit only when it sits in between).
        c_now = axis_mean(outcome.theta)
        at_root = 0 if abs(c_now - t) < 0.1 * t else 1 if abs(c_now + t) < 0.1 * t else None
        candidates = []
        for i, h_root in enumerate((h_plus, h_minus)):
            theta = outcome.theta.copy()  # the terms beyond the 9 parameters kept
            theta[6:9] = h_root
            if i == at_root:
                candidates.append(outcome)
                continue
            if self.refines_start and free[6:].any():
                anchor = getattr(self, "anchor_", None)
                if anchor is not None and getattr(self, "axis_field_", None) is not None:
                    # The observation of the axis component is linearised at one root: the other root
                    # needs its own (its component has the other sign).
                    self.anchor_ = (
                        _anchor(problem, theta, free, single_axis=self.anchor_single_, axis_field=self.axis_field_)
                        or anchor
                    )
                # The other root only needs its cost: a refit that has not converged in
                # MIRROR_REFIT_ITERATIONS is far off the data (it spent 80 % of a paper-spin fit failing).
                limit = getattr(self, "max_iterations", None)
                if limit is not None:
                    self.max_iterations = min(int(limit), MIRROR_REFIT_ITERATIONS)
                try:
                    cand = self._run(problem, theta, free, units)
                finally:
                    self.anchor_ = anchor
                    if limit is not None:
                        self.max_iterations = limit
                if not free[:6].any():
                    cand.theta[:6] = outcome.theta[:6]
            else:
                cand = EstimateOutcome(
                    theta,
                    outcome.status,
                    outcome.message,
                    outcome.nit,
                    outcome.nfev,
                    outcome.history,
                    outcome.extra,
                    outcome.penalty,
                    outcome.weights,
                )
            candidates.append(cand)
        # Compared on the magnitude residual: it is the same at both roots of an exact single-axis
        # rotation, so any difference is information from the tilt (the geometric residual's
        # weights differ between the roots and would decide by the noise model alone).
        magnitude = problem.with_cost("magnitude")
        costs = []
        comps = []
        for cand in candidates:
            wts = cand.weights if cand.weights is not None else problem.weights
            if moments is None:
                res = magnitude.residual(cand.theta)
                costs.append(float(res @ res if wts is None else res @ (wts * res)))
            else:  # a long record's cost chunk by chunk: evaluated whole, its workspace is 64 B per sample
                costs.append(_chunked_cost(magnitude, cand.theta, wts))
            comps.append(axis_mean(cand.theta) * s)
        k = int(free.sum())
        sigma2 = min(costs) / max(n - k, 1)
        expected = _expected_component(normal, field_ned, attitude, n)
        offsets = tuple(unpack(c.theta)[1] * s for c in candidates)
        if moments is None:
            p = problem.corrected(candidates[0].theta)
            rho = float(np.sqrt(max(np.mean(np.sum(p * p, axis=1) - (p @ normal) ** 2), 0.0)))
        else:
            r_0, h_0 = unpack(candidates[0].theta[:N_PARAMS])
            rho = off_axis_radius(corrected_moments(r_0, h_0, moments), normal)
        n_eff = float(n if problem.weights is None else problem.weights.sum() ** 2 / np.sum(problem.weights**2))
        ref = problem.reference
        f_rms = float(abs(ref[0])) if ref.strides == (0,) else float(np.sqrt(np.mean(ref**2)))
        null_std = null_spread(rho, t, f_rms, n_eff)
        choice = choose_root(
            (costs[0], costs[1]), sigma2, (comps[0], comps[1]), offsets, expected, units, null_std=null_std
        )
        chosen = candidates[choice.index]
        if chosen is not outcome:
            chosen.nit = max(chosen.nit, outcome.nit)
            chosen.nfev += outcome.nfev
        other = offsets[1 - choice.index]
        ambiguity = {
            "kind": "mirror-offset",
            "resolved_by": choice.resolved_by,
            "axis": normal.tolist(),
            "chosen_offset": offsets[choice.index].tolist(),
            "other_offset": other.tolist(),
            "axis_component": comps[choice.index],
            "expected_axis_component": expected,
            "delta_chi2": float(abs(costs[1] - costs[0]) / sigma2) if sigma2 > 0 else None,
            "note": choice.note,
        }
        return chosen, ambiguity


def _chunked_cost(problem, theta: NDArray[np.float64], weights: NDArray[np.float64] | None) -> float:
    """``Σ w r²`` of ``problem``'s residual at ``theta``, 16 384 rows at a time (normalised units)."""
    total = 0.0
    for start in range(0, problem.n, 16_384):
        rows = slice(start, min(start + 16_384, problem.n))
        res = problem.residual(theta, rows)
        total += float(res @ res if weights is None else res @ (weights[rows] * res))
    return total


def _unit_reference(arr: NDArray[np.float64]) -> NDArray[np.float64]:
    """Working reference when none is given: the raw data's RMS radius about their mean.

    Any positive constant gives the same offset and the same shape (the cost is
    homogeneous in the reference); this one keeps the problem's numbers near 1.
    """
    centred = arr - arr.mean(axis=0)
    return np.full(arr.shape[0], float(np.sqrt(np.mean(np.sum(centred**2, axis=1)))))


#: Spread across the readings' plane (over their in-plane radius) below which the record is treated as
#: a single-axis rotation from the start (tilt changes of about half a degree or less).
SINGLE_AXIS_RATIO = 0.01


#: Iteration limit of the refit at a single-axis record's other offset root (``_resolve_mirror``).
MIRROR_REFIT_ITERATIONS = 10
