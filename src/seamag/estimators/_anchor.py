"""The anchor of the parameters a manoeuvre does not determine, and the single-axis observation.

A record that turns about one axis (or tilts too little) leaves some matrix directions to the
noise. :func:`_anchor` finds them (:func:`_weak_basis`, the data's information against the
defaults' :data:`ANCHOR_SCALE` / :data:`ANCHOR_SHEAR_DEG`) and pins them with a Gaussian penalty;
on a spin about the vertical the reference's down component is one more observation
(:func:`_axis_observation`, :func:`_expected_component`). :func:`_gram` is the chunked ``JᵀWJ``
these and the finish share. Used by :class:`~._base.ScalarEstimator` (``docs/uncertainty.md``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .._attitude import ned_to_body
from ._objective import N_PARAMS, ScalarProblem, pack, unpack
from ._roots import Plane, plane_of, plane_of_rows
from ._validation import median_in_place


def _gram(problem: ScalarProblem, theta, free, weights, chunk: int = 262_144, *, design=None):
    """``JᵀWJ`` of the free parameters and ``rᵀWr`` (normalised units), chunk by chunk.

    With ``design`` (the design weights ``d``, shape (n,), of ``W = ρ·d``: ``ρ`` a robust loss's IRLS
    weights, 1 without one) also ``JᵀW·d·J`` (``JᵀW²J`` without a robust loss), ``rᵀρr`` and the number
    of samples with ``d > 0``, in one pass: the sums of :func:`_design_floor`. Returns ``(gram, rss)``,
    or ``(gram, rss, gram_design, rss_design, n_design)`` with ``design``.
    """
    if problem.n > chunk:  # a long record 16 384 rows at a time: the evaluation's workspace stays in cache
        chunk = 16_384
    k = int(np.sum(free))
    gram = np.zeros((k, k))
    gram_d = np.zeros((k, k))
    rss = rss_d = 0.0
    n_d = 0
    for start in range(0, problem.n, chunk):
        rows = slice(start, min(start + chunk, problem.n))
        r, jac = problem.residual_jacobian(theta, rows)
        jt = jac.T[free]
        if weights is not None:
            w = weights[rows]
            gram += (jt * w) @ jt.T
            rss += float(r @ (w * r))
        else:
            gram += jt @ jt.T
            rss += float(r @ r)
        if design is not None:
            d = design[rows]
            w = d if weights is None else weights[rows]
            inside = d > 0
            rho = np.where(inside, w / np.where(inside, d, 1.0), 0.0)
            gram_d += (jt * (w * d)) @ jt.T
            rss_d += float(r @ (rho * r))
            n_d += int(np.count_nonzero(inside))
    if design is None:
        return gram, rss
    return gram, rss, gram_d, rss_d, n_d


def _design_floor(
    covariance: NDArray[np.float64], sigma2: float, gram: NDArray[np.float64], meat: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The model-based sandwich of a fit with design weights, and its bread.

    ``C = σ²(G + P)⁻¹`` is the white covariance (posterior with a prior ``P``), ``G = JᵀWJ``. Design
    weights (coverage weights, a caller's array) say how much a sample counts, not how precise it
    is, so ``Var(Σ w_t·J_t·r_t) = σ̂₀²·JᵀW²J`` (``meat``, ``σ̂₀²`` from the unweighted residual) and
    ``cov = B·(σ̂₀²·JᵀW²J + σ²P)·B = C + B·(meat − σ²G)·B`` with ``B = C/σ²``. Rows of ``inf`` kept.
    Without weights ``meat = σ²G`` and this is ``C``.

    Returns
    -------
    floor : ndarray, shape (p, p)
    bread : ndarray, shape (p, p)
        ``B`` (finite rows; :func:`~._hac.widen_covariance`'s ``bread``).
    """
    c = np.array(covariance, dtype=float)
    finite = np.isfinite(np.diag(c))
    if not finite.any() or not sigma2 > 0:
        return c, np.zeros_like(c)
    bread = np.where(np.isfinite(c), c, 0.0) / sigma2
    idx = np.ix_(finite, finite)
    b = bread[idx]
    floor = c[idx] + b @ (np.asarray(meat, dtype=float)[idx] - sigma2 * np.asarray(gram, dtype=float)[idx]) @ b
    out = c.copy()
    out[idx] = (floor + floor.T) / 2
    return out, bread


#: The defaults that anchor parameters a manoeuvre does not determine (1σ of a Gaussian penalty
#: centred on a sensor at its nominal scale): scale 1 ± 5 %, shears 0 ± 2°.
ANCHOR_SCALE = 0.05


ANCHOR_SHEAR_DEG = 2.0


#: At a single-axis start: curvature, in whitened units of n·τ², below which a direction's
#: "information" is the noise's own.
NOISE_CURVATURE = 3.0


def _anchor(
    problem: ScalarProblem,
    theta: NDArray[np.float64],
    free: NDArray[np.bool_],
    single_axis: bool = False,
    axis_field: float | None = None,
    normal: tuple | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
    """Anchor for the parameters the data leave undetermined at ``theta``, or None if there are none.

    Returns ``(μ, P_fit, P_prior)`` in normalised θ: the centre (``R = I``), a
    strong penalty on the matrix part of the weak subspace that pins the fit
    there (the data's cost along such a valley changes only through the noise,
    which would otherwise pull the estimate to an arbitrary end of it), and
    the prior precision per unit residual variance that the covariance uses
    (1σ :data:`ANCHOR_SCALE` on scales and :data:`ANCHOR_SHEAR_DEG` on shears,
    restricted to the same subspace). Directions the data determine carry no
    penalty, so nothing they determine is biased.

    ``axis_field`` (normalised units): the reference field's component along
    the rotation axis of a single-axis record (a spin about the vertical: the
    IGRF's down component), known to :data:`AXIS_FIELD_SIGMA` of the field. It
    is information, not a default: one more observation of ``c = n̂ᵀR(b̄ − h)``
    in the comparison and in both penalties, which splits the in-plane scale
    from the field's vertical part, a split the spin alone leaves open.
    """
    obs = None if axis_field is None else _axis_observation(problem, theta, free, axis_field)
    basis, gram = _weak_basis(problem, theta, free, single_axis, obs, normal)
    if basis is None:
        return None
    tau = _anchor_tau()
    k = basis.shape[1]
    n_par = int(np.asarray(theta).size)  # 9, or more with state and temperature terms (never anchored)
    u_full = np.zeros((n_par, k))
    u_full[:6] = basis
    p_fit = u_full @ u_full.T * (1e-3 * float(np.trace(gram)) / max(int(free.sum()), 1))
    sigma_u = basis.T @ np.diag(tau**2) @ basis  # prior covariance along the anchored directions
    p_prior = u_full @ np.linalg.inv(sigma_u) @ u_full.T
    mask = np.outer(free, free)
    mu = np.zeros(n_par)
    mu[:N_PARAMS] = pack(np.eye(3), np.zeros(3))
    if obs is not None:
        grad, target, _ = obs
        p_c = np.outer(grad, grad) / AXIS_FIELD_SIGMA**2  # per unit residual variance, as p_prior
        mu_c = theta + grad * target / float(grad @ grad)  # a θ on the observed value (first order)
        # The fit is pinned on the observed value like the anchor (the data's curvature along that
        # direction is the noise's own); the covariance takes the observation at its 1σ.
        strength = 1e-3 * float(np.trace(gram)) / max(int(free.sum()), 1) / float(grad @ grad)
        p_pin = strength * np.outer(grad, grad)
        p_both = p_fit + p_pin
        inv = np.linalg.pinv(p_both)
        mu = inv @ (p_fit @ mu + p_pin @ mu_c) + (np.eye(n_par) - inv @ p_both) @ theta
        return mu, p_both * mask, (p_prior + p_c) * mask
    return mu, p_fit * mask, p_prior * mask


#: 1σ of the reference's component along a spin's axis, as a fraction of the field (IGRF, anomalies).
AXIS_FIELD_SIGMA = 0.005


#: An in-plane scale more than this many anchor σ from 1 means the axis observation does not hold.
AXIS_FIELD_CONFLICT = 3.0


def _in_plane_scale(theta: NDArray[np.float64], geometry: Plane, arr: NDArray[np.float64]) -> float:
    """Geometric mean of the correction's scale along the readings' plane (dimensionless)."""
    r, _ = unpack(theta[:N_PARAMS])
    e1, e2, _, _ = geometry.in_plane(arr[:2])
    return float(np.sqrt(np.linalg.norm(r @ e1) * np.linalg.norm(r @ e2)))


def _axis_observation(problem, theta, free, axis_field):
    """Gradient, residual and robust σ̂² of the observation ``|c(θ)| = axis_field`` (normalised units).

    ``c = n̂ᵀR(b̄ − h)``, ``n̂`` the corrected readings' plane normal at ``θ`` (held
    fixed): the corrected field's mean component along the rotation axis. With state terms
    (:class:`~._objective.StateProblem`) ``b̄ − h`` is the mean effective reading ``d̄`` and the
    gradient has their blocks too, ``−(Rᵀn̂)·ū_j`` for ``c_j`` (temperature terms do not take the
    observation: see the comment in :meth:`ScalarEstimator.fit`).
    """
    r, h = unpack(theta[:N_PARAMS])
    eff = problem.effective(theta) if hasattr(problem, "effective") else None  # (3, n), normalised
    if eff is None:  # block by block on a long record (one block: plane_of itself)
        normal = plane_of_rows(lambda rows: (problem.b[rows] - h) @ r.T, problem.n).normal
        d = problem.b.mean(axis=0) - h
    else:
        normal = plane_of(eff.T @ r.T).normal
        d = eff.mean(axis=1)
    c = float(normal @ r @ d)
    sign = 1.0 if c >= 0 else -1.0
    grad = np.zeros(np.asarray(theta).size)
    grad[:6] = sign * np.outer(normal, d)[np.triu_indices(3)]
    along = r.T @ normal
    grad[6:9] = -sign * along
    if eff is not None:
        row = N_PARAMS
        for j in range(problem.k):
            grad[row : row + 3] = -sign * along * float(problem.u[j].mean())
            row += 3
    grad[~np.asarray(free, bool)] = 0.0
    res = _robust_rows_residual(problem, theta)
    sigma2 = max((1.4826 * float(np.median(np.abs(res - np.median(res))))) ** 2, 1e-30)
    return grad, axis_field - abs(c), sigma2


def _robust_rows_residual(problem, theta) -> NDArray[np.float64]:
    """The residual at ``theta`` of every sample, or of a long record's :data:`ROBUST_ROWS` evenly spaced ones.

    What a robust σ̂ is taken from: a long record's is never evaluated whole (its workspace would be
    64 bytes per sample).
    """
    if problem.n <= ROBUST_ROWS:
        return problem.residual(theta)
    return problem.residual(theta, slice(None, None, -(-problem.n // ROBUST_ROWS)))


#: Residuals a long record's robust σ̂ of :func:`_weak_basis` is taken from (evenly spaced).
ROBUST_ROWS = 262_144


def _anchor_tau() -> NDArray[np.float64]:
    """1σ of the anchor's defaults for the six matrix parameters (normalised θ)."""
    shear = np.deg2rad(ANCHOR_SHEAR_DEG)
    return np.array([ANCHOR_SCALE, shear, shear, ANCHOR_SCALE, shear, ANCHOR_SCALE])


def _weak_basis(problem, theta, free, single_axis=False, obs=None, normal=None):
    """Orthonormal basis (6, m) of the matrix directions the data know less well than the defaults.

    The data's information on the matrix, the offset marginalised out (Schur
    complement of the Gram matrix, over the residual variance at ``theta``),
    is compared with the anchor prior's: directions where the whitened
    information is below 1 — the data determine them worse than "scale 1 ± 5 %,
    shear 0 ± 2°" — are returned. Also returns the Gram matrix.
    """
    if not np.all(np.isfinite(theta)):
        return None, None
    # A long record's robust σ̂ from ROBUST_ROWS evenly spaced residuals (its 1σ error 0.2 %, against a
    # decision by whole factors of the prior's information); a shorter one's from all (a copy: the
    # search's residual is worked on in place below).
    if normal is not None:  # the search's own (JᵀJ, rᵀr, r) at theta
        gram, _, res = normal
        res = np.array(res[:: -(-res.size // ROBUST_ROWS)] if res.size > ROBUST_ROWS else res, dtype=float)
    else:
        gram, _ = _gram(problem, theta, free, problem.weights)
        res = _robust_rows_residual(problem, theta)
    # A robust residual variance: spikes must not make the data look uninformative. The medians
    # reorder ``res`` in place and |res − median| overwrites it: one (n,) vector, not four.
    res -= median_in_place(res)  # np.median's numbers, partitioned on one order statistic (5x cheaper)
    np.abs(res, out=res)
    sigma2 = max((1.4826 * median_in_place(res)) ** 2, 1e-30)
    del res
    free_idx = np.flatnonzero(free)
    r_sel = np.flatnonzero(free_idx < 6)
    h_sel = np.flatnonzero(free_idx >= 6)
    if r_sel.size == 0:
        return None, gram

    def schur(g):
        g_rr = g[np.ix_(r_sel, r_sel)]
        if h_sel.size:
            g_rh = g[np.ix_(r_sel, h_sel)]
            g_rr = g_rr - g_rh @ np.linalg.pinv(g[np.ix_(h_sel, h_sel)]) @ g_rh.T
        return g_rr

    tau = _anchor_tau()[free_idx[r_sel]]
    whitened = (tau[:, None] * schur(gram) * tau[None, :]) / sigma2
    evals, evecs = np.linalg.eigh((whitened + whitened.T) / 2)
    # At a single-axis start, noise alone gives the plane/axis split of the field a curvature of
    # about n·τ² in these units (the Jacobian at noisy samples; 0.9 n·τ² measured on exactly level
    # spins): below NOISE_CURVATURE times that it is not information either. At a fitted point
    # only the prior comparison counts (a ±3° spin's weakest direction is at 7–9 n·τ², real).
    floor = NOISE_CURVATURE * problem.n * float(np.mean(tau**2)) if single_axis else 1.0
    if obs is not None:
        # The observation's information on the matrix (the offset marginalised with it), added to the
        # data's beyond the noise floor; directions below the prior's after that are anchored.
        g_obs = np.outer(obs[0][free_idx], obs[0][free_idx]) * sigma2 / AXIS_FIELD_SIGMA**2
        w_obs = (tau[:, None] * (schur(gram + g_obs) - schur(gram)) * tau[None, :]) / sigma2
        kept = np.where(evals < max(1.0, floor), 0.0, evals)
        clean = (evecs * kept) @ evecs.T + (w_obs + w_obs.T) / 2
        evals, evecs = np.linalg.eigh(clean)
        floor = 1.0
        gram = gram + g_obs
    weak = evals < max(1.0, floor)
    if not weak.any():
        return None, gram
    dirs = np.zeros((6, int(weak.sum())))
    dirs[free_idx[r_sel]] = tau[:, None] * evecs[:, weak]
    q, _ = np.linalg.qr(dirs)
    return q, gram


def _expected_component(normal, field_ned, attitude, n) -> float | None:
    """The reference field's mean component along the rotation axis (data units), or None."""
    if field_ned is None:
        return None
    m = np.broadcast_to(np.asarray(field_ned, dtype=float), (n, 3))
    if attitude is not None:
        att = np.asarray(attitude, dtype=float)
        body = ned_to_body(m, att[:, 0], att[:, 1], att[:, 2])
        return float(np.mean(body @ normal))
    if normal[2] < 0.5:
        return None  # the axis is far from the body's vertical: upright or not cannot be assumed
    return float(np.mean(m[:, 2]))
