"""ArduPilot's per-motor interference model fitted as linear state terms (``--state per-motor``).

Each motor's regressor is the firmware's ``uᵢ = (oᵢ·V)^e`` (:mod:`seamag._per_motor`: the scaled
output times the low-passed battery voltage, to the exponent ``COMPASS_PMOT_EXP``); the fit is the one
pipeline's fit with the state columns ``pmot_1 … pmot_k`` (one 3-vector ``cᵢ`` per motor, their σ and
the identifiability checks of every state term: a motor that tracks the orientation, two motors that
move together). The exponent is given (default the firmware's 0.65) or fitted: the profile cost
``S(e)`` (``n·RMS²`` of ``|B| − F`` for lm, of the vector residual for the vector method; every other
parameter refitted) over a grid of 0.1–2.0 in steps of 0.1, refined by Brent's method around the grid's minimum, with
``σ_e² = 2σ̂²/S''(ê)`` (``S''`` from ``S`` at ``ê ± 0.02``, ``σ̂² = S/(m − p)``), as the state-column lag
is profiled (``docs/moving_field.md``). The coefficients' σ at ``ê`` are widened by the exponent's
(``σ² + (∂c/∂e·σ_e)²``, the slope from the fits at ``ê ± 0.02``; ``state["std_given_exponent"]`` keeps the
conditional ones).

The calibration records the model in ``provenance["per_motor"]`` (:data:`PROVENANCE_KEY`): the
exponent (and its σ), the output and voltage columns, the voltage filter and the state names; the
ArduPilot export writes ``COMPASS_PMOT_EN``, ``COMPASS_PMOT_EXP`` and ``COMPASS_PMOTi_X/Y/Z`` from it.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._calibrate import calibrate
from ._per_motor import (
    DEFAULT_EXPONENT,
    MAX_MOTORS,
    PROVENANCE_KEY,
    STATE_NAMES,
    VOLTAGE_COLUMN,
    filtered_voltage,
    thrust_columns,
)
from ._state_lag import _profile_cost
from .errors import InputDataError, UsageError

__all__ = ["PROVENANCE_KEY", "calibrate_per_motor", "per_motor_model", "per_motor_terms", "with_exponent_uncertainty"]

#: The exponent's profile grid and the half-step of its curvature.
EXPONENT_GRID = tuple(np.round(np.arange(0.1, 2.0001, 0.1), 2))
CURVATURE_STEP = 0.02


def _outputs(outputs: Mapping[str, ArrayLike] | ArrayLike, n: int) -> tuple[list[str], NDArray[np.float64]]:
    if isinstance(outputs, Mapping):
        names = [str(k) for k in outputs]
        arr = np.column_stack([np.asarray(v, dtype=float).reshape(-1) for v in outputs.values()]) if names else None
    else:
        arr = np.asarray(outputs, dtype=float)
        arr = arr[:, None] if arr.ndim == 1 else arr
        names = [f"motor_{i + 1}" for i in range(arr.shape[1])] if arr.ndim == 2 else []
    if arr is None or arr.ndim != 2 or arr.shape[0] != n or not 1 <= arr.shape[1] <= MAX_MOTORS:
        shape = None if arr is None else arr.shape
        raise InputDataError(
            f"per-motor: expected 1 to {MAX_MOTORS} motor output columns of {n} samples (ArduPilot compensates "
            f"motors 1-4), got {shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InputDataError("per-motor: a motor output column has missing values; drop those rows")
    return names, arr


def per_motor_model(
    outputs: Mapping[str, ArrayLike] | ArrayLike,
    voltage: ArrayLike,
    times: ArrayLike | None = None,
    *,
    exponent: float = DEFAULT_EXPONENT,
    filter_voltage: bool = True,
) -> dict[str, NDArray[np.float64]]:
    """The state columns ``pmot_i = (oᵢ·V)^exponent`` of a per-motor fit (V low-passed as the firmware does).

    Parameters
    ----------
    outputs : mapping of name → array (n,), or array_like (n, k), k ≤ 4
        The motors' scaled outputs ``oᵢ`` (0–1; the DataFlash reader's ``motor_1..4``), motors 1…k.
    voltage : array_like (n,)
        Battery voltage, V (``BAT.Volt``).
    times : array_like (n,), optional
        Sample times (s), for the firmware's voltage low-pass (``filter_voltage``).
    exponent : float
        ``COMPASS_PMOT_EXP``.
    filter_voltage : bool
        Low-pass the voltage as the firmware does (needs ``times``; else the voltage is used as given).

    Returns
    -------
    dict
        ``{"pmot_1": u₁, …}`` (unit ``V^exponent``).
    """
    v = np.asarray(voltage, dtype=float).reshape(-1)
    _, o = _outputs(outputs, v.size)
    vf = filtered_voltage(times, v) if filter_voltage else v
    u = thrust_columns(o, vf, float(exponent))
    return {STATE_NAMES[i]: u[:, i] for i in range(o.shape[1])}


def _exponent(value: Any) -> float | str:
    if isinstance(value, str) and value.strip().lower() == "auto":
        return "auto"
    try:
        e = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"per-motor exponent {value!r} is neither 'auto' nor a number", setting="state") from None
    if not (np.isfinite(e) and e > 0):
        raise UsageError(f"per-motor exponent {value!r} is not a positive number", setting="state")
    return e


def _profile(fit: Callable[[float], Any], n: int, n_params: int) -> tuple[Any, float, float | None, dict]:
    """``(calibration at ê, ê, σ_e, curve)`` of the exponent's profile (see the module's notes)."""
    memo: dict[float, tuple[float, Any]] = {}

    def cost(e: float) -> float:
        key = round(float(e), 10)
        if key not in memo:
            with warnings.catch_warnings():  # each fit's warnings are in its calibration; the final one's are kept
                warnings.simplefilter("ignore")
                cal = fit(key)
            memo[key] = (_profile_cost(cal, n)[0], cal)
        return memo[key][0]

    grid = np.asarray(EXPONENT_GRID)
    scan = np.array([cost(g) for g in grid])
    if not np.isfinite(scan).any():
        raise InputDataError("per-motor: no exponent of 0.1-2.0 gives a fit; check the motor and voltage columns")
    i = int(np.nanargmin(scan))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    from scipy.optimize import minimize_scalar  # lazy: 0.4 s, only when an exponent is fitted

    best = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-4})
    e = float(best.x)
    s0 = cost(e)
    m = _profile_cost(memo[round(e, 10)][1], n)[1]
    h = CURVATURE_STEP
    e_lo = max(e - h, 1e-3)  # below 0.02 the lower point is nearer: the second difference on uneven steps
    up, down = (cost(e + h) - s0) / h, (s0 - cost(e_lo)) / (e - e_lo)
    curv = 2.0 * (up - down) / (h + e - e_lo)
    sigma2 = s0 / max(m - n_params, 1)
    std = float(np.sqrt(2.0 * sigma2 / curv)) if curv > 0 else None
    curve = {"exponent": grid.tolist(), "rmse": np.sqrt(scan / n).tolist(), "edge": i in (0, grid.size - 1)}
    cal = memo[round(e, 10)][1]
    if std is not None:  # how the coefficients move with the exponent (for their σ, with_exponent_uncertainty)
        up, down = memo[round(e + h, 10)][1], memo[round(e_lo, 10)][1]
        slope = (np.asarray(up.state["coefficients"]) - np.asarray(down.state["coefficients"])) / (e + h - e_lo)
        curve["coefficient_slope"] = slope.tolist()
    return cal, e, std, curve


def _spec(names, exponent, std, curve, filtered: bool, voltage_name: str, k: int) -> dict:
    spec = {
        "firmware": "ArduPilot COMPASS_PMOT (Compass_PerMotor.cpp): u_i = (o_i * V)^COMPASS_PMOT_EXP",
        "exponent": float(exponent),
        "exponent_std": std,
        "exponent_fitted": curve is not None,
        "outputs": list(names),
        "voltage": voltage_name,
        "voltage_filter": "firmware low-pass 0.9/0.1 at 10 Hz" if filtered else "none",
        "state_names": list(STATE_NAMES[:k]),
        "units": "state coefficients per V^exponent",
    }
    if curve is not None:
        spec["curve"] = {k: v for k, v in curve.items() if k != "coefficient_slope"}
        if "coefficient_slope" in curve:
            spec["coefficient_slope"] = curve["coefficient_slope"]
    return spec


def with_exponent_uncertainty(cal):
    """``cal`` with what a fitted exponent's uncertainty means for it.

    The per-motor coefficients' σ widened by the exponent's, ``σ² + (∂c/∂e·σ_e)²`` (the conditional σ
    at ``ê`` kept as ``state["std_given_exponent"]``), and a warning when the profile's minimum is at
    the grid's edge (the exponent is then that edge, not a minimum). A calibration without a fitted
    exponent, or already done, is returned as it is.
    """
    spec = (cal.provenance or {}).get(PROVENANCE_KEY) if isinstance(cal.provenance, Mapping) else None
    if not spec or not spec.get("exponent_fitted") or not cal.state or "std_given_exponent" in cal.state:
        return cal
    changes: dict[str, Any] = {}
    if (spec.get("curve") or {}).get("edge"):
        changes["warnings"] = (*cal.warnings, (
            f"per-motor: the exponent's profile is lowest at the edge of its grid ({spec['exponent']:.2f}; the grid "
            f"spans {EXPONENT_GRID[0]}-{EXPONENT_GRID[-1]}): the model does not find a thrust exponent in the "
            "firmware's range; check the motor and voltage columns, or give the exponent"
        ))  # fmt: skip
    cond = np.asarray(cal.state["std"], dtype=float)
    slope = np.asarray(spec.get("coefficient_slope") or [], dtype=float)
    std = spec.get("exponent_std")
    if std is not None and slope.shape == cond.shape:
        marginal = np.sqrt(cond**2 + (slope * float(std)) ** 2)
        changes["state"] = {**dict(cal.state), "std": marginal.tolist(), "std_given_exponent": cond.tolist()}
    return cal.with_updates(**changes) if changes else cal


def calibrate_per_motor(
    b: ArrayLike,
    reference: float | ArrayLike | None = None,
    *,
    outputs: Mapping[str, ArrayLike] | ArrayLike,
    voltage: ArrayLike,
    times: ArrayLike | None = None,
    exponent: float | str = DEFAULT_EXPONENT,
    filter_voltage: bool = True,
    method: str = "lm",
    provenance: dict | None = None,
    **kwargs: Any,
):
    """Fit ArduPilot's per-motor model: one field vector per motor, on ``uᵢ = (oᵢ·V)^exponent``.

    Parameters
    ----------
    b : array_like, shape (n, 3)
        Raw readings.
    reference : float or array_like (n,), optional
        As :func:`seamag.calibrate`.
    outputs, voltage, times, filter_voltage
        As :func:`per_motor_model`.
    exponent : float or "auto"
        ``COMPASS_PMOT_EXP`` (default 0.65, the firmware's), or ``"auto"``: profiled (module notes).
    method : {"lm", "vector"}
        The methods that fit state terms.
    provenance : dict, optional
        Recorded; ``provenance["per_motor"]`` is added.
    **kwargs
        Passed to :func:`seamag.calibrate` (``attitude``, ``field_ned``, ``units``, ``lag`` …).

    Returns
    -------
    Calibration
        State terms ``pmot_1 … pmot_k`` (data units per ``V^exponent``, sensor axes), and
        ``provenance["per_motor"]``: the exponent (``exponent_std`` when fitted), columns and filter.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> n = 3000
    >>> o = rng.uniform(0.1, 0.9, (n, 4)); v = np.full(n, 16.0)
    >>> u = np.column_stack(list(per_motor_model(o, v, exponent=0.65).values()))
    >>> c = rng.normal(0, 40, (4, 3))
    >>> d = rng.normal(size=(n, 3)); d /= np.linalg.norm(d, axis=1, keepdims=True)
    >>> cal = calibrate_per_motor(48000 * d + u @ c + [200.0, -100.0, 50.0], 48000.0, outputs=o, voltage=v)
    >>> bool(np.allclose(cal.state["coefficients"], c, atol=1.0))
    True
    """
    if "state" in kwargs:
        raise UsageError("per-motor: the motors are the state columns; give other columns in a separate fit",
                         setting="state")  # fmt: skip
    b = np.asarray(b, dtype=float)
    n = b.shape[0]
    names, o = _outputs(outputs, n)
    e0 = _exponent(exponent)
    filtered = bool(filter_voltage and times is not None)
    k = o.shape[1]

    def fit(e: float):
        state = per_motor_model(o, voltage, times, exponent=e, filter_voltage=filtered)
        return calibrate(b, reference, method=method, state=state, times=times, provenance=provenance, **kwargs)

    if e0 == "auto":
        cal, e, std, curve = _profile(fit, n, (12 if method == "vector" else 9) + 3 * k + 1)
    else:
        cal, e, std, curve = fit(float(e0)), float(e0), None, None
    spec = _spec(names, e, std, curve, filtered, VOLTAGE_COLUMN, k)
    return with_exponent_uncertainty(cal.with_updates(provenance={**dict(cal.provenance or {}), PROVENANCE_KEY: spec}))


def per_motor_terms(terms: dict, provenance: dict, b: ArrayLike, reference) -> tuple[dict, dict]:
    """Resolve a ``--state per-motor`` request of the workflow's terms into the state columns.

    Each method's calibration then goes through :func:`with_exponent_uncertainty` (the exponent's σ in the
    coefficients', the profile's edge).

    ``terms["per_motor"]`` (from the reading of the record: ``exponent``, ``outputs``, ``voltage``,
    ``voltage_name``) becomes ``terms["state"]`` (``pmot_1..k``) and ``provenance["per_motor"]``; an
    exponent ``auto`` is profiled with lm on the record first (the methods then fit at ``ê``).
    Terms without the request are returned as they are.
    """
    if "per_motor" not in terms:
        return terms, provenance
    terms = dict(terms)
    req = terms.pop("per_motor")
    times = terms.get("times")
    names, o = _outputs(req["outputs"], np.asarray(b).shape[0])
    e0 = _exponent(req.get("exponent", DEFAULT_EXPONENT))
    filtered = times is not None
    std = curve = None
    if e0 == "auto":
        cal = calibrate_per_motor(b, reference, outputs=dict(zip(names, o.T)), voltage=req["voltage"], times=times,
                                  exponent="auto")  # fmt: skip
        found = cal.provenance[PROVENANCE_KEY]
        e, std = found["exponent"], found["exponent_std"]
        curve = {**found["curve"], **({"coefficient_slope": found["coefficient_slope"]} if "coefficient_slope"
                                     in found else {})}  # fmt: skip
    else:
        e = float(e0)
    terms["state"] = per_motor_model(o, req["voltage"], times, exponent=e, filter_voltage=filtered)
    spec = _spec(names, e, std, curve, filtered, str(req.get("voltage_name", VOLTAGE_COLUMN)), o.shape[1])
    return terms, {**provenance, PROVENANCE_KEY: spec}
