"""A fixed matrix (``fix_matrix``, ``--fix-matrix``) tested against the data: an F test against the full fit.

A matrix kept from a lab or deck calibration is a hypothesis about this record: the fit with
``W`` fixed (the offset, and any state, temperature or field terms, estimated) is nested in the
full fit (``W`` estimated too, ``Δp`` more parameters: 6 in scalar mode, 9 in vector mode). The
extra-sum-of-squares F statistic compares them on the same rows,

``F = ((RSS_fixed − RSS_full)/Δp) / (RSS_full/(n − p_full))``,

``n`` the number of residuals (samples in scalar mode, 3 per sample in vector mode). It is
F(Δp, n − p_full) distributed for white residuals. Real residuals are serially correlated (a
slow variation, the attitude's noise on a spline), and then the extra parameters absorb more of
the noise than white noise would give: ``RSS_fixed − RSS_full`` grows by the residual's
*integrated autocorrelation time* ``τ`` and the white test rejects good matrices. So the test
uses the effective number of residuals ``n_eff = n/τ`` throughout: the statistic is
``F·n_eff/n`` with ``(Δp, n_eff − p_full)`` degrees of freedom (:func:`effective_residuals`;
``τ = 1 + 2 Σ ρ_k`` of the full fit's residual, summed over Sokal's automatic window, the
largest over the residual's components).

Significance alone is not enough to refuse: a 0.1 % lab scale error is significant on a long
record with a low noise and still a better correction than a poorly determined full fit. The
matrix is **rejected** when ``p < 1e-3`` *and* the fixed fit's residual is materially larger,
``rmse_fixed > 1.5·rmse_full``. A full fit whose RSS exceeds the fixed one's (an anchored or
prior-constrained full fit on a manoeuvre that does not determine it) gives ``F = 0``, ``p = 1``.

The verdict itself is the trust rule's (``seamag._trust``): it reads the recorded
``cal.fit["matrix_test"]`` and words its refusal with :func:`matrix_test_message`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._distributions import f_sf

__all__ = [
    "MATERIAL_RATIO",
    "REJECT_P",
    "effective_residuals",
    "integrated_time",
    "matrix_test",
    "matrix_test_message",
]

#: p-value below which the fixed matrix is significantly worse than the full fit.
REJECT_P = 1e-3
#: ``rmse_fixed / rmse_full`` above which that difference is material (with ``p < REJECT_P``: rejected).
MATERIAL_RATIO = 1.5
#: Sokal's window factor: the sum runs to the smallest lag ``M ≥ WINDOW·τ(M)``.
WINDOW = 5.0


def integrated_time(residual: ArrayLike) -> float:
    """Integrated autocorrelation time of a residual series (samples), the largest over its columns.

    Parameters
    ----------
    residual : array_like, shape (n,) or (n, k)
        Residuals in record order (any unit); columns are components (vector mode: x, y, z).

    Returns
    -------
    float
        ``τ = 1 + 2·Σ_{k=1}^{M} ρ_k`` (ρ the sample autocorrelation, ``M`` the smallest lag with
        ``M ≥ 5·τ(M)``, at most ``n/2``), at least 1 (white: 1); 1 for fewer than 8 samples or a
        constant series.
    """
    r = np.asarray(residual, dtype=float)
    r = r.reshape(r.shape[0], -1)
    n = r.shape[0]
    if n < 8:
        return 1.0
    worst = 1.0
    size = 1 << int(math.ceil(math.log2(2 * n)))
    for col in r.T:
        x = col - col.mean()
        var = float(x @ x)
        if not var > 0 or not math.isfinite(var):
            continue
        spec = np.fft.rfft(x, size)
        rho = np.fft.irfft(spec * np.conj(spec), size)[: n // 2 + 1] / var
        tau = 1.0 + 2.0 * np.cumsum(rho[1:])
        lags = np.arange(1, tau.size + 1)
        stop = np.flatnonzero(lags >= WINDOW * tau)
        t = float(tau[stop[0]] if stop.size else tau[-1])
        worst = max(worst, t)
    return worst


def effective_residuals(residual: ArrayLike) -> float:
    """Effective number of independent residuals, ``n_residuals / τ`` (:func:`integrated_time`).

    Parameters
    ----------
    residual : array_like, shape (n,) or (n, k)
        The full fit's residual in record order (``n·k`` residuals).

    Returns
    -------
    float
    """
    r = np.asarray(residual, dtype=float)
    return float(r.size / integrated_time(r))


def matrix_test(
    *,
    rss_fixed: float,
    rss_full: float,
    n_samples: int,
    per_sample: int,
    p_fixed: int,
    p_full: int,
    residual_full: ArrayLike,
    full_method: str,
) -> dict[str, Any]:
    """The F test of a fixed-matrix fit against the full fit on the same rows (module notes).

    Parameters
    ----------
    rss_fixed, rss_full : float
        Residual sums of squares of the two fits, data units².
    n_samples : int
        Samples both fits used.
    per_sample : int
        Residuals per sample: 1 (scalar, ``|B_cal| − F``) or 3 (vector, ``W(B − h) − C_nbᵀm``).
    p_fixed, p_full : int
        Parameters of the two fits (the full one has ``Δp = p_full − p_fixed`` more).
    residual_full : array_like, shape (n_samples,) or (n_samples, per_sample)
        The full fit's residual in record order, for the effective sample size.
    full_method : str
        The full fit's method (``"lm"``, ``"vector"``), recorded.

    Returns
    -------
    dict
        ``test`` ("F"), ``statistic`` (``F·n_eff/n``), ``p_value``, ``dof`` (``[Δp, n_eff − p_full]``),
        ``rmse_fixed``, ``rmse_full`` (RMS per sample: of ``|B_cal| − F``, or of the residual vector's
        length; data units), ``rss_ratio``, ``rejected`` (``p < 1e-3`` and ``rmse_fixed > 1.5·rmse_full``),
        and ``statistic_white`` (the F of white residuals), ``n``, ``n_eff``, ``residual``
        ("magnitude" or "vector"), ``full_method``.
    """
    n = int(n_samples) * int(per_sample)
    dp = int(p_full) - int(p_fixed)
    if dp < 1:
        raise ValueError(f"the full fit has {p_full} parameters, not more than the fixed fit's {p_fixed}")
    rss_fixed, rss_full = float(rss_fixed), float(rss_full)
    n_eff = min(float(n), effective_residuals(residual_full) * n / np.asarray(residual_full).size)
    dof2 = max(n_eff - p_full, 1.0)
    gain = max(rss_fixed - rss_full, 0.0)  # a constrained full fit may not reach the fixed one's RSS
    if rss_full > 0:
        f_white = (gain / dp) / (rss_full / max(n - p_full, 1))
    else:
        f_white = math.inf if gain > 0 else 0.0
    statistic = f_white * n_eff / n
    p_value = float(f_sf(statistic, dp, dof2)) if math.isfinite(statistic) else 0.0
    rmse_fixed = math.sqrt(rss_fixed / n_samples)
    rmse_full = math.sqrt(rss_full / n_samples)
    ratio = rss_fixed / rss_full if rss_full > 0 else (math.inf if rss_fixed > 0 else 1.0)
    return {
        "test": "F",
        "statistic": float(statistic),
        "p_value": p_value,
        "dof": [dp, float(dof2)],
        "rmse_fixed": rmse_fixed,
        "rmse_full": rmse_full,
        "rss_ratio": float(ratio),
        "rejected": bool(p_value < REJECT_P and rmse_fixed > MATERIAL_RATIO * rmse_full),
        "statistic_white": float(f_white),
        "n": n,
        "n_eff": float(n_eff),
        "residual": "vector" if per_sample == 3 else "magnitude",
        "full_method": full_method,
    }


def matrix_test_message(test: dict, units: str) -> str:
    """One line on a matrix test (:func:`matrix_test`'s dict): the test, both residuals, what to do.

    Parameters
    ----------
    test : dict
        ``cal.fit["matrix_test"]``.
    units : str
        The data unit of the residuals (``cal.units``).

    Returns
    -------
    str
        For a rejected matrix the refusal's words, else a statement that the data do not reject it.
    """
    dp, dof2 = test["dof"]
    what = "vector residual" if test.get("residual") == "vector" else "|B| residual"
    numbers = (
        f"F test of the fixed matrix against the full fit ({test.get('full_method', 'full fit')}): "
        f"F = {test['statistic']:.4g} on ({int(dp)}, {dof2:.0f}) degrees of freedom (serial correlation "
        f"allowed for), p = {test['p_value']:.2g}; {what} {test['rmse_fixed']:.4g} {units} with the matrix "
        f"fixed against {test['rmse_full']:.4g} {units} with it fitted"
    )
    if test["rejected"]:
        return (
            f"the fixed matrix (fix_matrix, --fix-matrix) does not fit this record: {numbers}; it is from "
            "another sensor or mounting, or the sensor changed: calibrate without it (a manoeuvre with tilt) "
            "or give this sensor's matrix"
        )
    if test["p_value"] < REJECT_P:
        return (
            f"the fixed matrix (fix_matrix) fits this record less well than a full fit, by less than "
            f"{MATERIAL_RATIO:g}× in residual: {numbers}; kept"
        )
    return f"the data do not reject the fixed matrix (fix_matrix): {numbers}"
