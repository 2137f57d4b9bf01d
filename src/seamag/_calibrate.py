"""``seamag.calibrate``: one call from raw readings to a :class:`~seamag.Calibration`."""

from __future__ import annotations

import inspect
from typing import Any

from numpy.typing import ArrayLike

from ._calibration import Calibration
from .errors import UsageError
from .estimators import METHODS

__all__ = ["calibrate", "available_methods"]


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
    **settings: Any,
) -> Calibration:
    """Estimate a magnetometer correction from a calibration manoeuvre.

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
    weights : array_like, shape (n,), optional
        Sample weights.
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
        Sample times (s), for ``lag`` and ``state_derivative``.
    lag : "auto" or float, optional
        The magnetometer's lag behind the attitude (s; method ``vector``): ``"auto"`` estimates
        it with its σ, a number uses it. The result's ``lag_s``, ``lag_std_s``.
    **settings
        Keyword settings of the method's estimator class (``fix_matrix``,
        ``max_iterations``, ``population``, ``iterations``, ``seed``, …).

    Returns
    -------
    Calibration
        ``.matrix``, ``.offset``, ``.apply(B)``, ``.rmse_before``,
        ``.rmse_after``, ``.save(path)``.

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
    try:
        cls = METHODS[method]
    except KeyError:
        raise UsageError(f"method: unknown method {method!r}; choose one of {', '.join(METHODS)}") from None
    accepted = set(inspect.signature(cls.__init__).parameters) - {"self"}
    unknown = set(settings) - accepted
    if unknown:
        raise UsageError(
            f"method {method!r} takes no setting(s) {', '.join(sorted(unknown))}; "
            f"it takes {', '.join(sorted(accepted)) or 'none'}"
        )
    if method == "vector":
        if state is not None or temperature is not None:
            raise UsageError(
                "state/temperature: fitted by method 'lm' in this version; the vector method takes lag= (--lag) only"
            )
        if attitude is None:
            raise UsageError("method 'vector' needs attitude= (roll, pitch, heading per sample, degrees)")
        if lag is not None:
            from ._lag import calibrate_with_lag

            def fit_vector(b_k, att_k, w_k, m_k):
                kw = dict(settings)
                if m_k is not None and not kw.get("estimate_field"):
                    kw["field_ned"] = m_k
                est = cls(**kw)
                est.fit(b_k, att_k, reference=reference, weights=w_k, units=units, provenance=provenance)
                return est.calibration_

            return calibrate_with_lag(fit_vector, b, attitude, times, field_ned, lag, weights=weights, units=units)
        if field_ned is not None:
            settings = {**settings, "field_ned": field_ned}
        estimator = cls(**settings)
        estimator.fit(b, attitude, reference=reference, weights=weights, units=units, provenance=provenance)
    else:
        if lag is not None:
            raise UsageError(
                f"lag: the magnetometer-to-attitude lag needs the attitude, i.e. method 'vector' (--method vector); "
                f"method {method!r} uses magnitudes only"
            )
        if state is not None or temperature is not None:
            extra = {"state": state, "temperature": temperature, "times": times}
        else:
            extra = {}
        estimator = cls(**settings)
        estimator.fit(
            b,
            reference,
            weights=weights,
            units=units,
            provenance=provenance,
            field_ned=field_ned,
            attitude=attitude,
            **extra,
        )
    return estimator.calibration_
