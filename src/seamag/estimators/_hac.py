"""Covariance that holds for serially correlated residuals: the one sandwich (HAC) formula.

A least-squares covariance ``σ²(JᵀJ)⁻¹`` assumes independent residuals. On real records they
are not: a slow external variation, a drift, an unmodelled term or the attitude's noise on a
spline make the residual of one sample predict the next, and the white covariance is then too
small by the residual's *integrated autocorrelation time* (9.4σ between the two halves of BROAD
trial 02). Every finish (scalar, vector, the joint fit of several dives, the lag) widens its
covariance here, by one formula:

``cov = B·(S + σ²P)·B`` with ``B = C/σ²``,

``C`` the finish's own (white, possibly posterior) covariance, ``σ²`` its residual variance,
``P`` the prior's precision (anchored parameters; ``C = σ²(G + P)⁻¹``, ``G = JᵀWJ``) and ``S``
the long-run covariance of the per-sample scores ``g_t = w_t·J_tᵀ·r_t`` (Newey–West's Bartlett
kernel, computed as overlapping batch means). With white residuals ``S ≈ σ²G`` and ``cov = C``.
Design weights (``weights="coverage"``, a caller's array) are not precisions: the finish's ``C`` is
then the model-based sandwich ``B·(σ̂₀²·JᵀW²J + σ²P)·B``, ``B = (G + P)⁻¹`` given explicitly
(``bread``, ``meat``), and ``cov = C + B·(S − σ̂₀²·JᵀW²J)·B``.

The score series is summed into at most :data:`~._score_blocks.MAX_BLOCKS` consecutive blocks chunk
by chunk (:class:`ScoreBlocks`), so memory is ``O(MAX_BLOCKS·p)`` whatever the record's length, and the
bandwidth is chosen on those block sums from the influence series ``ψ_t = B·g_t`` of every
parameter by Sokal's automatic window (the smallest ``M`` with ``M ≥ c·τ_int(M)``,
:data:`WINDOW_FACTOR`): a correlation that lasts the whole record keeps ``τ_int`` growing, so the
window reaches its cap of half the record (:data:`MAX_BANDWIDTH_FRACTION`) and the σ widen (a fixed
rule such as Newey–West 1994's ``4(n/100)^(2/9)`` lags would stop at 14 samples of 36 000).

**Never narrower than white.** The widened covariance is ``C^{1/2}·V·max(Λ, 1)·Vᵀ·C^{1/2}`` with
``VΛVᵀ`` the eigen-decomposition of ``C^{-1/2}·cov·C^{-1/2}``: every direction's variance is the
larger of the white and the sandwich one, so no linear combination of the parameters (a survey
prediction included) gets a smaller σ than the white covariance gives. The largest eigenvalue is
the ``correlation_factor`` (ratio of variances) and ``n / correlation_factor`` the effective
number of independent samples.

References
----------
Newey, W. K. & West, K. D. (1987). A simple, positive semi-definite, heteroskedasticity and
autocorrelation consistent covariance matrix. *Econometrica* 55, 703–708.
Sokal, A. (1997). Monte Carlo methods in statistical mechanics: foundations and new algorithms
(the automatic windowing of the integrated autocorrelation time).

The rest of the covariance's story lives beside this module: the score sums themselves
(:mod:`._score_blocks`), the reference's variation in time as a prior (:mod:`._variation_prior`), its
sizing from the data and its combination with the sandwich (:mod:`._variation_covariance`:
:func:`~._variation_covariance.add_variation`), and the covariance of a matrix normalised to
``det W = 1`` (:mod:`._unit_determinant`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._score_blocks import ScoreBlocks
from ._variation_prior import VariationSums

__all__ = [
    "HAC_METHOD",
    "HacResult",
    "ScoreAccumulator",
    "residual_score_blocks",
    "widen_covariance",
]

#: Sokal's window factor: the window is the smallest ``M ≥ WINDOW_FACTOR·τ_int(M)``.
WINDOW_FACTOR = 6.0
#: Largest bandwidth, as a fraction of the record (overlapping batches of half the record).
MAX_BANDWIDTH_FRACTION = 0.5
#: Fewer blocks than this: no widening is attempted (the long-run variance cannot be estimated).
MIN_BLOCKS = 16
#: The words recorded in ``uncertainty["method"]``.
HAC_METHOD = (
    "sandwich covariance (JᵀJ)⁻¹S(JᵀJ)⁻¹ for serially correlated residuals: S the long-run covariance "
    "of the per-sample scores Jᵀr (Bartlett/Newey–West kernel as overlapping batch means, bandwidth "
    "from the residual's integrated autocorrelation time), never narrower than the white covariance"
)


@dataclass(frozen=True)
class HacResult:
    """A covariance widened for serially correlated residuals.

    Attributes
    ----------
    covariance : ndarray, shape (p, p)
        The widened covariance (the finish's units); ``inf`` rows and columns kept.
    covariance_white : ndarray, shape (p, p)
        The finish's own covariance, unchanged.
    correlation_factor : float
        Largest ratio of widened to white variance over all directions (≥ 1).
    bandwidth : int
        Bartlett bandwidth, in samples (block length × blocks).
    n_effective : float
        ``n / correlation_factor``: the number of independent samples the data are worth.
    bread : ndarray, shape (p, p), optional
        The influence matrix ``B`` (``θ̂ − θ ≈ B·Σ_t g_t``) the widening used, for
        :func:`~._variation_covariance.add_variation` (finite rows only meaningful).
    """

    covariance: NDArray[np.float64]
    covariance_white: NDArray[np.float64]
    correlation_factor: float
    bandwidth: int
    n_effective: float
    variation: dict | None = None
    score_scale: NDArray[np.float64] | None = None
    bread: NDArray[np.float64] | None = None

    def record(self) -> dict:
        """The keys this adds to a calibration's ``uncertainty`` block."""
        out = {
            "covariance_white": self.covariance_white,
            "correlation_factor": self.correlation_factor,
            "bandwidth": self.bandwidth,
            "n_effective": self.n_effective,
        }
        if self.variation is not None:
            out["variation"] = self.variation
        return out


def _autocorrelation(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Normalised autocorrelation of each column of ``x`` (m, q) at lags 0 … m−1 (FFT)."""
    m = x.shape[0]
    d = x - x.mean(axis=0)
    nfft = 1 << int(math.ceil(math.log2(2 * m)))
    f = np.fft.rfft(d, nfft, axis=0)
    acov = np.fft.irfft(f * np.conj(f), nfft, axis=0)[:m]
    zero = acov[0]
    return acov / np.where(zero > 0, zero, 1.0)


def _window(rho: NDArray[np.float64], cap: int) -> int:
    """Sokal's automatic window of each column of ``rho``, the largest over columns (in blocks)."""
    tau = 1.0 + 2.0 * np.cumsum(rho[1:], axis=0)  # τ_int(M), M = 1, 2, ...
    lags = np.arange(1, rho.shape[0])[:, None]
    ok = lags >= WINDOW_FACTOR * tau
    found = ok.any(axis=0)
    first = np.where(found, np.argmax(ok, axis=0) + 1, cap)
    return int(min(max(int(np.max(first, initial=1)), 1), cap))


def _batch_means(x: NDArray[np.float64], width: int) -> NDArray[np.float64]:
    """Long-run covariance of the sum of the rows of ``x`` (m, q): overlapping batch means of ``width``.

    ``S = m/(width·(m − width + 1))·Σ_t (X_{t+width} − X_t − width·x̄)(…)ᵀ`` with ``X`` the cumulative
    sum, the Bartlett kernel's estimate (Newey–West) of ``Var(Σ x_t)`` with bandwidth ``width``.
    """
    m = x.shape[0]
    mean = x.mean(axis=0)
    c = np.vstack([np.zeros(x.shape[1]), np.cumsum(x - mean, axis=0)])
    d = c[width:] - c[:-width]
    return (d.T @ d) * (m / (width * (m - width + 1)))


def _sqrt_psd(c: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Symmetric square root of a PSD matrix and its pseudo-inverse."""
    evals, evecs = np.linalg.eigh((c + c.T) / 2)
    top = float(np.max(evals, initial=0.0))
    good = evals > 1e-14 * top
    root = np.sqrt(np.where(good, evals, 0.0))
    inv = np.where(good, 1.0 / np.where(good, root, 1.0), 0.0)
    return (evecs * root) @ evecs.T, (evecs * inv) @ evecs.T


def widen_covariance(
    covariance: ArrayLike,
    sigma2: float,
    gram: ArrayLike,
    blocks: ScoreBlocks,
    *,
    bread: ArrayLike | None = None,
    meat: ArrayLike | None = None,
    n_parameters: int | None = None,
    score_scale: ArrayLike | None = None,
) -> HacResult:
    """The finish's covariance widened for serially correlated residuals (the module's formula).

    The sandwich is ``B·S·B`` plus the prior's part of ``C``: ``cov = C + B·(S − meat)·B``, never
    narrower than ``C`` in any direction.

    Parameters
    ----------
    covariance : array_like, shape (p, p)
        The finish's covariance ``C = B·(meat + σ²P)·B`` (the white ``σ²(G + P)⁻¹`` by default;
        posterior with a prior ``P``); rows of ``inf`` (undetermined parameters) are kept as they are.
    sigma2 : float
        The residual variance ``σ²`` that ``C`` was computed with (the scores' units squared over
        the Gram's).
    gram : array_like, shape (p, p)
        The data's information ``G = JᵀWJ`` in the same units as ``C⁻¹·σ²`` (without the prior).
    blocks : ScoreBlocks
        Block sums of the scores ``g_t = w_t·J_tᵀ·r_t`` (all ``n`` rows added).
    bread : array_like, shape (p, p), optional
        The influence matrix ``B = (G + P)⁻¹`` (``θ̂ − θ ≈ B·Σ_t g_t``), in the units of ``C``
        over ``σ²``. Default ``C/σ²``, which holds only for the white ``C``; a finish whose ``C``
        is a sandwich (design weights: ``σ̂₀²·B·JᵀW²J·B``) gives it.
    meat : array_like, shape (p, p), optional
        The covariance of ``Σ_t g_t`` that ``C`` assumes (``gram``'s units times ``σ²``). Default
        ``σ²·G`` (the white ``C``); with design weights ``σ̂₀²·JᵀW²J``.
    n_parameters : int, optional
        Parameters fitted (for the ``n/(n − k)`` degrees-of-freedom factor of ``S``; default p).
    score_scale : array_like, shape (p,), optional
        Factor per column that brings the block sums to the units of ``gram`` (``g·scale``).

    Returns
    -------
    HacResult
    """
    c = np.array(covariance, dtype=float)
    p = c.shape[0]
    n = blocks.n
    finite = np.isfinite(np.diag(c))
    m = blocks.sums.shape[0]
    if bread is not None:
        b_full = np.array(bread, dtype=float)
    else:
        b_full = c / sigma2 if sigma2 > 0 else None
    if not blocks.complete or m < MIN_BLOCKS or not finite.any() or not sigma2 > 0:
        return HacResult(c, c.copy(), 1.0, 1, float(n), bread=b_full)
    x = blocks.sums if score_scale is None else blocks.sums * np.asarray(score_scale, dtype=float)
    idx = np.flatnonzero(finite)
    cf = c[np.ix_(idx, idx)]
    xf = x[:, idx]
    bf = b_full[np.ix_(idx, idx)]
    own = sigma2 * np.asarray(gram, dtype=float) if meat is None else np.asarray(meat, dtype=float)
    # Bandwidth from every parameter's influence series ψ = B·g (in blocks).
    cap = max(1, int(MAX_BANDWIDTH_FRACTION * m))
    width = _window(_autocorrelation(xf @ bf), cap)
    k = p if n_parameters is None else int(n_parameters)
    s_long = _batch_means(xf, width) * (n / max(n - k, 1))
    cov_hac = cf + bf @ (s_long - own[np.ix_(idx, idx)]) @ bf
    root, inv_root = _sqrt_psd(cf)
    ratio = inv_root @ cov_hac @ inv_root
    evals, evecs = np.linalg.eigh((ratio + ratio.T) / 2)
    factor = float(max(np.max(evals, initial=1.0), 1.0))
    widened = root @ ((evecs * np.maximum(evals, 1.0)) @ evecs.T) @ root
    out = c.copy()
    out[np.ix_(idx, idx)] = (widened + widened.T) / 2
    scale = None if score_scale is None else np.asarray(score_scale, dtype=float)
    return HacResult(out, c, factor, int(width * blocks.size), float(n / factor), score_scale=scale, bread=b_full)


#: Records longer than this (one chunk of lm) add their scores in the Jacobian's layout (:meth:`ScoreAccumulator.add`).
LONG_ROWS = 262_144


class ScoreAccumulator:
    """The scores ``g_t = w_t·r_t·J_t`` (and the variation's loadings) of evaluations added chunk by chunk.

    :func:`residual_score_blocks`'s pass, open to an evaluation made for another purpose: lm's last
    pass over a long record adds its chunks here, so the finish need not evaluate the Jacobian again.

    Parameters
    ----------
    n : int
        Number of samples.
    free : ndarray of bool, shape (q,)
        The estimated parameters (columns of ``J`` kept).
    weights : ndarray, shape (n,), optional
        Sample weights ``w_t``.
    variation : VariationSums, optional
        Filled in the same pass with the loadings ``w_t·J_tᵀ·∂r_t/∂v_t`` (needs ``reference_derivative``).
    reference_derivative : callable, optional
        ``reference_derivative(rows, r) -> ∂r/∂F (m,)`` on the same rows (``r`` their residual).
    at : ndarray, optional
        The parameters the evaluations are at (recorded, so that a user can tell whose scores these are).
    """

    def __init__(
        self,
        n: int,
        free: NDArray[np.bool_],
        weights: NDArray[np.float64] | None = None,
        *,
        variation: VariationSums | None = None,
        reference_derivative: Callable[[slice, NDArray[np.float64]], NDArray[np.float64]] | None = None,
        at: NDArray[np.float64] | None = None,
    ) -> None:
        self.at = None if at is None else np.array(at, dtype=float)
        self.free = np.asarray(free, dtype=bool)
        self.weights = weights
        self.blocks = ScoreBlocks(n, int(self.free.sum()))
        self.variation = variation
        self.reference_derivative = reference_derivative
        self.active = variation is not None and variation.active and reference_derivative is not None

    def add(self, rows: slice, r: NDArray[np.float64], jac: NDArray[np.float64]) -> None:
        """Add the residual ``r`` (m,) and Jacobian ``J`` (m, q) of the next rows (record order)."""
        wr = r if self.weights is None else r * self.weights[rows]
        jf = jac if self.free.all() else jac[:, self.free]
        if self.blocks.n > LONG_ROWS and jac.T.flags.c_contiguous:
            # A long record's chunk in the Jacobian's own (q, m) layout: the products and the block
            # sums along contiguous rows (the (m, q) way strides through memory, at 3x the cost).
            jt = jac.T if self.free.all() else jac.T[self.free]
            self.blocks.add_transposed(jt * wr)
        else:
            self.blocks.add(jf * wr[:, None])
        if self.active:
            dr = self.reference_derivative(rows, r)
            wdr = dr if self.weights is None else dr * self.weights[rows]
            self.variation.add(jf * wdr[:, None], rows)
            self.variation.add_residual(wdr * r, wdr * dr, rows)


def residual_score_blocks(
    residual_jacobian: Callable[[slice], tuple[NDArray[np.float64], NDArray[np.float64]]],
    n: int,
    free: NDArray[np.bool_],
    weights: NDArray[np.float64] | None = None,
    chunk: int = 65_536,
    *,
    variation: VariationSums | None = None,
    reference_derivative: Callable[[slice, NDArray[np.float64]], NDArray[np.float64]] | None = None,
) -> ScoreBlocks:
    """Block sums of the scores ``g_t = w_t·r_t·J_t`` of a one-residual-per-sample problem, chunk by chunk.

    Parameters
    ----------
    residual_jacobian : callable
        ``residual_jacobian(rows) -> (r (m,), J (m, q))`` on a slice of rows (the problem's own
        :meth:`~seamag.estimators._objective.ScalarProblem.residual_jacobian`).
    n : int
        Number of samples.
    free : ndarray of bool, shape (q,)
        The estimated parameters (columns of ``J`` kept).
    weights : ndarray, shape (n,), optional
        Sample weights ``w_t``.
    chunk : int
        Rows per evaluation (memory ``O(chunk·q)``).
    variation : VariationSums, optional
        Filled in the same pass with the loadings ``w_t·J_tᵀ·∂r_t/∂v_t`` (needs ``reference_derivative``).
    reference_derivative : callable, optional
        ``reference_derivative(rows, r) -> ∂r/∂F (m,)`` on the same rows (``r`` their residual).
    """
    acc = ScoreAccumulator(n, free, weights, variation=variation, reference_derivative=reference_derivative)
    for start in range(0, n, chunk):
        rows = slice(start, min(start + chunk, n))
        acc.add(rows, *residual_jacobian(rows))
    return acc.blocks
