"""The profile cost of the attitude lag, ``S(τ) = min_{W,c} Σ |W·B_i + c − y_i(τ)|²``, and its search.

:class:`_Profile` evaluates ``S`` and its exact derivatives in ``τ`` on one QR factor of ``[B, 1]``
(the attitude at ``t − τ`` from a C² quaternion spline); :func:`_xcorr_start` is the
cross-correlation start, :func:`_newton` the Newton search, :func:`_widened_std` and
:func:`_profile_interval` the lag's σ (widened for correlated residuals) and its
profile-likelihood interval. :func:`seamag._lag.estimate_lag` runs them (the method is in its
docstring).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .diagnostics import fft_length
from .estimators._hac import widen_covariance
from .estimators._score_blocks import ScoreBlocks

#: Up to this many samples of lag either side, the start's cross-correlation is summed directly (FFT beyond).
DIRECT_LAGS = 64


def _stride(keep: NDArray[np.bool_], rows: int) -> NDArray[np.bool_]:
    """``keep`` thinned to at most ``rows`` evenly strided rows."""
    idx = np.flatnonzero(keep)
    out = np.zeros_like(keep)
    out[idx[:: max(1, -(-idx.size // rows))]] = True
    return out


def _orthonormal_basis(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """An orthonormal basis ``Q`` (n, p) of the columns of ``x``: Cholesky QR twice, else Householder.

    Two passes of ``Q = X·L⁻ᵀ`` with ``LLᵀ = XᵀX`` are orthonormal to rounding for any ``x`` with a
    condition number below ~10⁶ (the profile's columns, scaled to O(1), are far inside) and take a
    third of ``numpy.linalg.qr``'s time; an ill-conditioned ``x`` falls back to Householder QR.
    """
    try:
        q = x
        for _ in range(2):
            q = q @ np.linalg.inv(np.linalg.cholesky(q.T @ q)).T
        if np.all(np.isfinite(q)) and np.max(np.abs(q.T @ q - np.eye(q.shape[1]))) < 1e-10:
            return q
    except np.linalg.LinAlgError:
        pass
    return np.linalg.qr(x)[0]


class _Profile:
    """``S(τ)``: the linear vector fit's residual sum of squares with the attitude at ``t − τ``.

    Everything is component-major, (3, m): the reference ``y``, its τ-derivatives, the residual.
    """

    def __init__(self, b, t, spline, field_ned, keep, weights, regressors=None):
        self.t = t[keep]
        self.spline = spline
        m = np.asarray(field_ned, dtype=float)
        self.m = m if m.ndim == 1 else m[keep]
        bk = b[keep]
        scale = float(np.mean(np.sqrt(np.einsum("ni,ni->n", bk, bk))))
        extra = None if regressors is None else np.asarray(regressors, dtype=float).reshape(b.shape[0], -1)[keep]
        x = np.empty((bk.shape[0], 4 + (0 if extra is None else extra.shape[1])))
        np.multiply(bk, 1.0 / scale, out=x[:, :3])
        x[:, 3] = 1.0
        if extra is not None:
            x[:, 4:] = extra / np.maximum(np.abs(extra).max(axis=0), 1e-300)
        self.sw = None if weights is None else np.sqrt(np.asarray(weights, dtype=float)[keep])
        self.q = _orthonormal_basis(x if self.sw is None else x * self.sw[:, None])
        self.x = x
        self.n = int(keep.sum())

    def reference(self, lag: float, order: int = 0) -> list[NDArray[np.float64]]:
        """``y(τ) = C_nb(t − τ)ᵀ·m`` on the kept rows and its first ``order`` τ-derivatives, (3, m) each.

        ``dy/dτ = −ẏ(t − τ)``, ``d²y/dτ² = ÿ(t − τ)``, from :meth:`AttitudeSpline.body_field_components`.
        Weighted rows are scaled by ``√w``.
        """
        out = self.spline.body_field_components(self.t - lag, self.m, order)
        if order >= 1:
            out[1] = -out[1]
        if self.sw is not None:
            out = [v * self.sw for v in out]
        return out

    def _residual(self, y):
        return y - (y @ self.q) @ self.q.T

    def cost(self, lag: float) -> float:
        """``S(τ)`` (data units squared)."""
        (y,) = self.reference(lag)
        proj = y @ self.q
        return float(np.sum(y * y) - np.sum(proj * proj))

    def costs(self, lags: NDArray[np.float64]) -> NDArray[np.float64]:
        """``S(τ)`` at several lags at once (one spline evaluation for all)."""
        lags = np.asarray(lags, dtype=float)
        times = (self.t[None, :] - lags[:, None]).ravel()
        m = self.m if self.m.ndim == 1 else np.tile(self.m, (lags.size, 1))
        y = self.spline.body_field_components(times, m)[0].reshape(3, lags.size, self.n)
        if self.sw is not None:
            y = y * self.sw
        proj = y @ self.q
        return np.sum(y * y, axis=(0, 2)) - np.sum(proj * proj, axis=(0, 2))

    def newton(self, lag: float, exact: bool = True) -> tuple[float, float, float]:
        """``S(τ)``, ``S'(τ)`` and ``S''(τ)`` in closed form (see the module's docstring).

        ``exact=False``: the Gauss–Newton curvature ``2·y_τ·P⊥y_τ`` (no ``(P⊥y)·y_ττ`` term, which
        vanishes at the minimum but for noise; half the cost).
        """
        ref = self.reference(lag, 2 if exact else 1)
        y, d1 = ref[0], ref[1]
        r = self._residual(y)
        pd1 = d1 @ self.q
        s = float(np.sum(r * r))
        g = 2.0 * float(np.sum(r * d1))
        h = 2.0 * (float(np.sum(d1 * d1) - np.sum(pd1 * pd1)) + (float(np.sum(r * ref[2])) if exact else 0.0))
        return s, g, h

    def corrected(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The reference at ``τ = 0`` and the corrected readings of the lag-free linear fit, (3, m) each."""
        y = self.spline.body_field_components(self.t, self.m)[0]
        if self.sw is None:
            return y, (y @ self.q) @ self.q.T
        return y, (self.x @ np.linalg.lstsq(self.x, y.T, rcond=None)[0]).T


def _xcorr_start(profile: _Profile, max_lag: float, dt: float) -> float:
    """Lag (s) at the peak of the cross-correlation of d/dt(corrected) and d/dt(reference).

    ``dt`` is the record's median sample interval (s).
    """
    t = profile.t
    steps = np.diff(t)
    r, v = profile.corrected()
    if np.max(np.abs(steps - dt)) > 1e-6 * dt:  # jittered or with gaps: onto a uniform grid first
        grid = t[0] + dt * np.arange(int(math.floor((t[-1] - t[0]) / dt)) + 1)
        v = np.stack([np.interp(grid, t, v[k]) for k in range(3)])
        r = np.stack([np.interp(grid, t, r[k]) for k in range(3)])
    a = np.diff(v, axis=1)
    c = np.diff(r, axis=1)
    a -= a.mean(axis=1, keepdims=True)
    c -= c.mean(axis=1, keepdims=True)
    size = a.shape[1]
    half = min(int(math.floor(max_lag / dt)), size - 1)
    # Σ_k correlate(a_k, c_k) at lag L: Σ_i a_k[i + L]·c_k[i] for |L| ≤ half.
    if half <= DIRECT_LAGS:  # a few lags: direct sums, over the rows that every lag has
        inner = c[:, half : size - half]
        total = sum(np.correlate(a[k], inner[k], mode="valid") for k in range(3))
    else:  # one inverse transform for the three, padded so the circular correlation does not wrap
        nfft = fft_length(size + half)
        xc = np.fft.irfft(np.sum(np.fft.rfft(a, nfft, axis=1) * np.conj(np.fft.rfft(c, nfft, axis=1)), axis=0), nfft)
        total = np.concatenate([xc[nfft - half :], xc[: half + 1]])
    lags = np.arange(-half, half + 1) * dt
    idx = int(np.argmax(total))
    start = float(lags[idx])
    if 0 < idx < total.size - 1:
        y0, y1, y2 = total[idx - 1], total[idx], total[idx + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            start += float(0.5 * (y0 - y2) / den) * dt
    return start


def _widened_std(profile: _Profile, tau: float, sigma2: float, curvature: float, std: float) -> tuple[float, float]:
    """The lag's σ widened for serially correlated residuals (:mod:`seamag.estimators._hac`) and the factor.

    The profile's per-sample scores are ``g_i = r_i·(P⊥y_τ)_i`` (the three components summed), with
    ``r = P⊥y`` and the lag's direction with W and c profiled out, ``P⊥y_τ``; the white variance is
    ``σ²/(y_τ·P⊥y_τ) = 2σ²/S''``. The attitude's noise interpolated by the spline, a slow variation or
    an unmodelled term make ``g`` correlated and the curvature's σ too small (25–42 ms off at 2 °/s
    with a stated 0.7 ms).
    """
    y, d1 = profile.reference(tau, 1)
    r = profile._residual(y)
    pd = profile._residual(d1)
    scores = ScoreBlocks(profile.n, 1)
    scores.add(np.einsum("jm,jm->m", r, pd)[:, None])
    white = np.array([[std * std]])
    res = widen_covariance(white, sigma2, np.array([[0.5 * curvature]]), scores, n_parameters=13)
    return float(math.sqrt(res.covariance[0, 0])), res.correlation_factor


def _profile_interval(profile: _Profile, tau: float, std: float, factor: float, bound: float) -> tuple[float, float]:
    """The lag's 1σ profile-likelihood interval: where ``S(τ) = S(τ̂) + factor·σ̂²`` on either side.

    ``σ̂² = S(τ̂)/dof`` (per component), ``factor`` the correlation widening of the variance
    (:func:`_widened_std`), so that a quadratic profile gives back ``τ̂ ± σ``. Each edge is bracketed
    by doubling steps from ``std`` and then bisected; an edge beyond ``±bound`` (the search window)
    is infinite. About 30 profile evaluations, on the search's strided rows.
    """
    if not math.isfinite(std) or std <= 0:
        return -math.inf, math.inf
    s0 = profile.cost(tau)
    dof = max(3 * profile.n - 13, 1)
    target = s0 + max(factor, 1.0) * s0 / dof

    def edge(sign: float) -> float:
        inner, outer = tau, tau + sign * std
        while profile.cost(outer) < target:
            if abs(outer) >= bound:
                return sign * math.inf
            inner, outer = outer, float(np.clip(tau + 2 * (outer - tau), -bound, bound))
        for _ in range(10):
            mid = 0.5 * (inner + outer)
            inner, outer = (inner, mid) if profile.cost(mid) >= target else (mid, outer)
        return outer

    return edge(-1.0), edge(1.0)


def _newton(profile: _Profile, start: float, dt: float, bound: float, tol: float, max_steps: int = 12):
    """Newton steps on ``S(τ)`` from ``start``, limited to one sample each, until one is below ``tol`` (s).

    Returns ``(τ, S(τ), S''(τ))`` with ``S`` and ``S''`` at the last point evaluated, moved by the
    last (sub-``tol``) step along the quadratic model; ``S'' ≤ 0`` there stops the search.
    """
    tau = float(np.clip(start, -bound, bound))
    prev = None
    s, g, h = profile.newton(tau)
    for _ in range(max_steps):
        if prev is not None and s > prev[1] and abs(tau - prev[0]) > tol:
            tau = 0.5 * (tau + prev[0])  # overshot: back half way
            s, g, h = profile.newton(tau)
            continue
        if not h > 0:
            return tau, s, h
        step = float(np.clip(-g / h, -dt, dt))
        new = float(np.clip(tau + step, -bound, bound))
        if abs(step) < tol:
            return new, s - 0.5 * g * g / h if new == tau + step else s, h
        prev = (tau, s)
        tau = new
        s, g, h = profile.newton(tau)
    return tau, s, h
