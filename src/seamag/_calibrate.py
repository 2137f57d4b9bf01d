"""``seamag.calibrate``: one call from raw readings to a :class:`~seamag.Calibration`."""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._calibration import Calibration
from ._checks import check_against_data, saturation_mask
from ._coverage import WEIGHTINGS, Weighting, coverage_weights, with_weighting
from ._piecewise import PiecewiseCalibration
from ._residuals import rms
from .errors import UsageError
from .estimators import METHODS
from .estimators._quadric import fit_sphere
from .estimators._validation import validate_readings, validate_weights

__all__ = ["calibrate", "estimate", "available_methods", "accepted_settings", "sample_weights"]


def accepted_settings(cls: type) -> set[str]:
    """Keyword settings an estimator class takes (its ``__init__``'s parameters): the one lookup.

    ``seamag.calibrate`` refuses any other setting; the workflow (``seamag.workflow``) uses it to
    refuse an option the method does not take (``--population`` with lm) before any work.
    """
    return set(inspect.signature(cls.__init__).parameters) - {"self"}


def available_methods() -> tuple[str, ...]:
    """Names accepted by ``method``."""
    return tuple(METHODS)


def calibrate(
    b: ArrayLike,
    reference: float | ArrayLike | None = None,
    *,
    method: str = "lm",
    attitude: ArrayLike | None = None,
    weights: ArrayLike | None = None,
    units: str = "nT",
    provenance: dict | None = None,
    field_ned: ArrayLike | None = None,
    state: Any = None,
    temperature: ArrayLike | None = None,
    times: ArrayLike | None = None,
    lag: str | float | None = None,
    state_lag: dict[str, str | float] | None = None,
    noise: float | ArrayLike | None = None,
    variation_std: float | None = None,
    **settings: Any,
) -> Calibration | PiecewiseCalibration:
    """Estimate a magnetometer correction from a calibration manoeuvre, and check the model against the data.

    Parameters
    ----------
    b : array_like, shape (n, 3)
        Raw readings, in ``units``.
    reference : float or array_like, shape (n,), optional
        Reference field magnitude in ``units`` (e.g. the IGRF total field at the
        site, :func:`seamag.igrf_field`). ``None``: estimated; only the shape is
        corrected.
    method : str, default "lm"
        One of :func:`available_methods` (``"lm"``: maximum likelihood by
        Levenberg–Marquardt; ``"vector"``: attitude-aided, needs ``attitude``
        and ``field_ned=`` or ``estimate_field=True``).
    attitude : array_like, shape (n, 3), optional
        Roll, pitch, heading in degrees: the vector method's input; for the
        scalar methods used only with ``field_ned`` to decide between the two
        offset roots of a single-axis rotation.
    weights : array_like, shape (n,), or str, optional
        Sample weights; ``"coverage"``: each sample weighted ``1/count`` of its field-direction
        cell (:func:`sample_weights`; a cruise-dominated record de-biased at the cost of larger σ,
        docs/robustness.md); ``"uniform"`` or None: unweighted. Recorded in the result's
        ``provenance["settings"]["weights"]`` and ``fit["weights"]`` (with the effective sample count).
    units : str
        Unit of ``b`` and ``reference``.
    provenance : dict, optional
        Recorded in the result (input file name, hash, ...).
    field_ned : array_like, shape (3,) or (n, 3), optional
        Reference field vector (north, east, down; ``units``), e.g. the IGRF at
        the site. The vector method's reference; the scalar methods use it
        only to choose between the two offset roots of a single-axis rotation
        (the sign and size of the down component).
    state : mapping of name → array (n,), optional
        State columns (currents, throttles, RPM …): one coefficient 3-vector per column
        (``docs/moving_field.md``; method ``lm``). ``state_derivative=True`` adds their time
        derivatives (needs ``times``).
    temperature : array_like, shape (n,), optional
        Sensor temperature (°C): offset and per-axis scale drift about ``temperature_reference``
        (``temperature_model="linear"|"quadratic"``; method ``lm``).
    times : array_like, shape (n,), optional
        Sample times (s), for ``lag`` and ``state_derivative``, and to place the reference's variation in
        time in the covariance (``variation_std``; without times the record says it was not applied).
    lag : "auto" or float, optional
        The magnetometer's lag behind the attitude (s; method ``vector``): ``"auto"`` estimates
        it with its σ, a number uses it. The result's ``lag_s``, ``lag_std_s``.
    state_lag : mapping of state column → "auto" or float, optional
        Per-state-column lags (s; needs ``times``): the column's sample stamped ``t`` holds the state of
        ``t − τⱼ``. ``"auto"`` estimates ``τⱼ`` with its σ, a number uses it; stored in the result's
        ``state["lag_s"]``, ``state["lag_std_s"]``, and applied by ``apply`` (``docs/moving_field.md``).
    noise : float or array_like, shape (3,), optional
        The sensor's white noise per axis (1σ, units), e.g. from its datasheet; default: measured from
        the readings (:func:`seamag.diagnostics.noise_level`). The fitted model's residual is compared
        with what this noise predicts (``metrics["model_check"]``, weighed by :func:`seamag.assess`).
    variation_std : float, optional
        RMS of the reference's variation in time about its mean over an hour (units; the external field
        the IGRF or a constant reference omits), a random walk propagated into the covariance
        (``uncertainty["variation"]``, docs/uncertainty.md); 0 turns it off. Default 3 nT in ``units``.
    **settings
        Keyword settings of the method's estimator class (``fix_matrix``,
        ``max_iterations``, ``population``, ``iterations``, ``seed``, …).

    Returns
    -------
    Calibration or PiecewiseCalibration
        ``.matrix``, ``.offset``, ``.apply(B)``, ``.rmse_before``,
        ``.rmse_after``, ``.save(path)``. ``method="ellipsoid-segmented"``: a
        :class:`~seamag.PiecewiseCalibration` (``piecewise-time``, one piece per
        segment, ``.as_calibration()`` the representative), the artefact
        ``seamag calibrate -o`` writes.

    Examples
    --------
    >>> import numpy as np, seamag
    >>> rng = np.random.default_rng(1)
    >>> u = rng.normal(size=(2000, 3)); u /= np.linalg.norm(u, axis=1, keepdims=True)
    >>> raw = (u * 36141.0) @ np.diag([1.12, 1.01, 0.96]).T + [250.0, -120.0, 80.0]
    >>> cal = seamag.calibrate(raw, reference=36141.0)
    >>> bool(cal.rmse_after < 1e-6 * cal.rmse_before)
    True
    """
    weights, weighting = sample_weights(weights, b)
    errors: list = []  # the fit's own |B_cal| − F, where it kept them, for the model check
    cal = estimate(
        b, reference, method=method, attitude=attitude, weights=weights, units=units, provenance=provenance,
        field_ned=field_ned, state=state, temperature=temperature, times=times, lag=lag, state_lag=state_lag,
        variation_std=variation_std, errors_out=errors, **settings,
    )  # fmt: skip
    cal = with_weighting(cal, weighting)
    checked = _checked(
        cal, b, reference, attitude, field_ned, state, temperature, times, noise, errors[0] if errors else None
    )
    return METHODS[method].artefact_of(checked, times=times)  # a segmented fit: its pieces, as -o writes


def sample_weights(
    weights: ArrayLike | str | None, b: ArrayLike
) -> tuple[NDArray[np.float64] | None, Weighting | None]:
    """The ``weights`` setting as one weight per sample, and its record (:func:`seamag._coverage.with_weighting`).

    Parameters
    ----------
    weights : array_like, shape (n,), str or None
        ``None`` or ``"uniform"``: unweighted. ``"coverage"``: :func:`seamag._coverage.coverage_weights`
        of the readings' directions about their sphere-fit centre (the hard-iron offset, so that each
        direction is the field's; a few degrees off for a sensor's scale errors, against cells of 30°).
        An array: the caller's weights (checked as every estimator checks them).
    b : array_like, shape (n, 3)
        The readings the weights are for (data units).

    Returns
    -------
    weights : ndarray, shape (n,), or None
    weighting : Weighting or None
        What the calibration records of them (None: unweighted).

    Raises
    ------
    UsageError
        An unknown word, or weights that are not one finite, non-negative number per sample.
    InputDataError
        ``"coverage"`` on readings that cannot be calibrated (the estimators' own check).
    """
    if weights is None or (isinstance(weights, str) and weights == "uniform"):
        return None, None
    if isinstance(weights, str):
        if weights not in WEIGHTINGS:
            raise UsageError(
                f"weights: unknown weighting {weights!r}; give {' or '.join(map(repr, WEIGHTINGS))}, or one "
                "weight per sample",
                setting="weights",
            )
        arr = validate_readings(b)
        found = coverage_weights(arr, centre=fit_sphere(arr)[0])
        return found.weights, found
    n = int(np.shape(b)[0]) if np.ndim(b) else 0
    try:
        w = validate_weights(weights, n)
    except UsageError as exc:
        raise exc.reworded(setting="weights") from None
    except (TypeError, ValueError):
        raise UsageError("weights: need one finite, non-negative number per sample", setting="weights") from None
    return w, Weighting.given(w)


def _checked(cal, b, reference, attitude, field_ned, state, temperature, times, noise, errors=None) -> Calibration:
    """``cal`` with its model checked against the readings (:func:`seamag._checks.check_against_data`).

    ``errors``: the fit's own ``|B_cal| − F`` per sample (a long plain record's), reused by the check.
    """
    import numpy as np

    arr = np.asarray(b, dtype=float)
    _, found = saturation_mask(arr, cal.units)
    if found is not None:
        found = {**found, "left_out": False}
    context = {}
    if state is not None:
        context["state"] = dict(state)
    if temperature is not None:
        context["temperature"] = temperature
    if times is not None and (cal.state or {}).get("derivative_of"):
        context["times"] = times
    vec = None if field_ned is None or np.ndim(field_ned) != 1 else np.asarray(field_ned, dtype=float)
    return check_against_data(
        cal, arr, reference=reference, t_s=times, attitude=attitude, field_ned=vec, apply_context=context,
        noise=noise, saturation=found, residual=errors,
    )  # fmt: skip


def estimate(
    b: ArrayLike,
    reference: float | ArrayLike | None = None,
    *,
    method: str = "lm",
    attitude: ArrayLike | None = None,
    weights: ArrayLike | None = None,
    units: str = "nT",
    provenance: dict | None = None,
    field_ned: ArrayLike | None = None,
    state: Any = None,
    temperature: ArrayLike | None = None,
    times: ArrayLike | None = None,
    lag: str | float | None = None,
    state_lag: dict[str, str | float] | None = None,
    variation_std: float | None = None,
    errors_out: list | None = None,
    **settings: Any,
) -> Calibration:
    """:func:`calibrate` without the model check (the estimators' dispatch).

    ``errors_out``: a list that receives the fit's own ``|B_cal| − F`` per sample (data units) where the
    fit kept them (a plain record longer than one chunk), for the model check to reuse
    (:func:`seamag._checks.check_against_data`'s ``residual``); nothing is appended otherwise.
    """
    if state_lag is not None:
        from collections.abc import Mapping

        from ._state_lag import calibrate_with_state_lags

        if not isinstance(state, Mapping):
            raise UsageError("state_lag: needs state= as a mapping of column name → values (--state COL[,COL…])")
        common = dict(method=method, attitude=attitude, weights=weights, units=units, provenance=provenance)
        common.update(field_ned=field_ned, temperature=temperature, times=times, lag=lag, **settings)
        common["variation_std"] = variation_std
        return calibrate_with_state_lags(
            lambda s: estimate(b, reference, state=s, **common),
            state,
            times,
            state_lag,
            held_rmse=lambda cal, s: _held_rmse(cal, b, s, reference, field_ned, temperature, times),
        )
    try:
        cls = METHODS[method]
    except KeyError:
        raise UsageError(f"method: unknown method {method!r}; choose one of {', '.join(METHODS)}") from None
    accepted = accepted_settings(cls)
    if times is not None and "times" in accepted and "times" not in settings:
        settings = {**settings, "times": times}  # a method's own use of the times (segment windows in time)
    if method == "vector":
        from .estimators._state import TERM_SETTINGS

        accepted |= set(TERM_SETTINGS)  # the vector method fits the terms through estimators._state
    unknown = set(settings) - accepted
    if unknown:
        raise UsageError(
            f"method {method!r} takes no setting(s) {', '.join(sorted(unknown))}; "
            f"it takes {', '.join(sorted(accepted)) or 'none'}"
        )
    if method == "vector":
        return _vector(
            cls, b, reference, attitude, weights, units, provenance, field_ned, state, temperature, times, lag,
            settings, variation_std,
        )  # fmt: skip
    if lag is not None:
        raise UsageError(
            f"lag: the magnetometer-to-attitude lag needs the attitude, i.e. method 'vector' (--method vector); "
            f"method {method!r} uses magnitudes only"
        )
    extra = {"state": state, "temperature": temperature} if state is not None or temperature is not None else {}
    estimator = cls(**settings)
    estimator.fit(
        b,
        reference,
        weights=weights,
        units=units,
        provenance=provenance,
        field_ned=field_ned,
        attitude=attitude,
        times=times,
        variation_std=variation_std,
        **extra,
    )
    if errors_out is not None and getattr(estimator, "errors_", None) is not None:
        errors_out.append(estimator.errors_)
    return estimator.calibration_


def _held_rmse(cal, b, state, reference, field_ned, temperature, times) -> float:
    """RMS of ``|B_cal| − F`` (data units) of ``cal`` applied as it is with the state columns ``state``.

    ``F``: the scalar reference, else the magnitude of the given (or the fit's) NED field. The state-lag
    search's start and curve (:func:`seamag._state_lag.calibrate_with_state_lags`); nothing is refitted.
    """
    import numpy as np

    out = cal.apply(b, state=state, temperature=temperature, times=times)
    if reference is not None:
        total = np.asarray(reference, dtype=float)
    else:
        m = field_ned if field_ned is not None else (cal.fit or {}).get("field_ned")
        if m is None:
            raise ValueError("no reference field to measure the held calibration against")
        total = np.linalg.norm(np.asarray(m, dtype=float), axis=-1)
    err = np.sqrt(np.einsum("ni,ni->n", out, out)) - total
    return rms(err)


def _vector(
    cls, b, reference, attitude, weights, units, provenance, field_ned, state, temperature, times, lag, settings,
    variation_std=None,
):  # fmt: skip
    """The vector method, with its lag and its state and temperature terms (``docs/moving_field.md``)."""
    import numpy as np

    from .estimators._state import TERM_SETTINGS, build_terms, vector_with_terms
    from .estimators._vector import validate_attitude

    if attitude is None:
        raise UsageError("method 'vector' needs attitude= (roll, pitch, heading per sample, degrees)")
    term_settings = {k: settings[k] for k in TERM_SETTINGS if k in settings}
    settings = {k: v for k, v in settings.items() if k not in TERM_SETTINGS}
    n = int(np.asarray(b).shape[0])
    terms = build_terms(
        n,
        state=state,
        state_derivative=bool(term_settings.get("state_derivative", False)),
        temperature=temperature,
        temperature_name=term_settings.get("temperature_name") or "temperature",
        temperature_model=term_settings.get("temperature_model", "linear"),
        temperature_reference=term_settings.get("temperature_reference"),
        time=times,
        attitude=attitude if np.ndim(attitude) == 2 else None,
    )
    if terms is None and term_settings:
        raise UsageError(f"{', '.join(sorted(term_settings))}: need state= or temperature= (--state, --temperature)")

    def plain(b_k, att_k, w_k, m_k, rows=slice(None)):
        kw = dict(settings)
        if m_k is not None:
            kw["field_ned"] = m_k
            kw.pop("estimate_field", None)
        est = cls(**kw)
        # a per-sample reference follows the rows a lag fit keeps
        ref_k = reference[rows] if reference is not None and np.ndim(reference) == 1 else reference
        t_k = None if times is None else np.asarray(times, dtype=float)[rows]
        est.fit(
            b_k, ref_k, attitude=att_k, weights=w_k, units=units, provenance=provenance, times=t_k,
            variation_std=variation_std,
        )  # fmt: skip
        return est.calibration_

    def fit_vector(b_k, att_k, w_k, m_k, rows=slice(None)):
        if terms is None or m_k is None:
            return plain(b_k, att_k, w_k, None if settings.get("estimate_field") else m_k, rows)
        c_nb = validate_attitude(att_k, np.asarray(b_k).shape[0])
        sub = terms.take(rows)
        return vector_with_terms(
            lambda b_eff: plain(b_eff, att_k, w_k, m_k, rows), b_k, c_nb, m_k, sub, weights=w_k, units=units
        )

    if field_ned is None and not settings.get("estimate_field"):
        # the vector method's own message: it needs the field or estimate_field=True
        return plain(b, attitude, weights, None)
    if lag is not None:
        from ._lag import calibrate_with_lag

        extra = None if terms is None else terms.linear_columns()
        return calibrate_with_lag(
            fit_vector, b, attitude, times, field_ned, lag, weights=weights, units=units, regressors=extra
        )
    if terms is not None and field_ned is None:
        # the field first (a fit without the terms), then held while the terms are fitted
        field_ned = np.asarray(plain(b, attitude, weights, None).fit["field_ned"], dtype=float)
    return fit_vector(b, attitude, weights, field_ned)
