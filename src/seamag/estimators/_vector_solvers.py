"""The closed-form solvers of the vector calibration: linear least squares, no start values.

Given the attitude, ``W·(B_i − h) = C_nb,iᵀ·m`` is linear in ``W`` and ``c = −W·h``:
:func:`solve_matrix` (``W`` free, ``m`` given; anchored along a single-axis record's rotation axis,
:func:`single_axis_normal`), :func:`solve_matrix_and_field` (``m`` estimated under the gauge
``|m| = F``: an eigenvector), :func:`solve_fixed` (``W`` fixed: the offset and the field, with a
constant attitude offset by Kabsch and Gauss–Newton). Each returns a :class:`_Solution`. The
estimator that calls them is :class:`~._vector.VectorCalibrator`; the residual and Jacobian are
:class:`~._objective.VectorProblem`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._attitude import fit_rotation
from ._anchor import ANCHOR_SCALE, NOISE_CURVATURE
from ._objective import VectorProblem
from ._roots import plane_of

#: Iteration limit of the Gauss–Newton (rotation + field) and IRLS loops.
MAX_ITERATIONS = 500


#: Relative step (radians; offsets and field over |m|) at which Gauss–Newton stops.
TOLERANCE = 1e-10


# --- the solvers ----------------------------------------------------------------------------
def _design(problem: VectorProblem, weights: NDArray[np.float64] | None, scale: float):
    """Weighted design ``[B/s, 1]`` (n, 4) and the row weights' square roots."""
    x = np.empty((problem.n, 4))
    np.multiply(problem.b, 1.0 / scale, out=x[:, :3])
    x[:, 3] = 1.0
    sw = None if weights is None else np.sqrt(weights)
    return (x if sw is None else x * sw[:, None]), sw


def _from_linear(p: NDArray[np.float64], scale: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(W, h)`` from the linear solution ``P = [Wᵀ·s; cᵀ]`` of ``[B/s, 1]·P = Y``."""
    w = p[:3].T / scale
    return w, -np.linalg.solve(w, p[3])


def solve_matrix(
    problem: VectorProblem,
    m: ArrayLike,
    weights: NDArray[np.float64] | None = None,
    anchor_normal: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares ``(W, h)`` for a given NED field ``m`` (closed form).

    Solves ``[B_iᵀ, 1]·[Wᵀ; cᵀ] = (C_nb,iᵀ·m)ᵀ`` with ``c = −W·h``.

    ``anchor_normal`` (unit 3-vector ``n``): the readings hardly leave the plane
    normal to ``n`` (a single-axis rotation), so ``W·n`` and ``c`` are not
    separable; ``W·n`` is anchored at the orthogonal completion of the in-plane
    columns (``g ∝ W·u₁ × W·u₂`` with the nominal scale 1: the axis a sensor
    with no shear would have) and the rest is solved with it, iterated to a
    fixed point (:func:`_completion`).
    """
    s = float(np.mean(np.sqrt(np.einsum("ni,ni->n", problem.b, problem.b))))
    y = problem.reference_body(m)
    if anchor_normal is not None:
        return _solve_anchored(problem, y, weights, anchor_normal, s)
    x, sw = _design(problem, weights, s)
    p = np.linalg.lstsq(x, y if sw is None else y * sw[:, None], rcond=None)[0]
    return _from_linear(p, s)


def _completion(wu1: NDArray[np.float64], wu2: NDArray[np.float64]) -> NDArray[np.float64]:
    """``W·n`` of a sensor without shear whose in-plane columns are ``W·u₁``, ``W·u₂`` (``n = u₁ × u₂``).

    Its length is the nominal scale 1 (the scalar fits' anchor) when the
    in-plane columns' mean scale is a plausible sensor scale (0.5–2), else that
    mean (readings in another unit than the field).
    """
    axis = np.cross(wu1, wu2)
    mean_scale = math.sqrt(float(np.linalg.norm(wu1) * np.linalg.norm(wu2)))
    return axis / np.linalg.norm(axis) * (1.0 if 0.5 <= mean_scale <= 2.0 else mean_scale)


def _solve_anchored(problem, y, weights, normal, s, iterations: int = 5):
    """``(W, h)`` with ``W·n`` anchored at the completion of the in-plane columns (see :func:`solve_matrix`)."""
    e1 = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    t = problem.b @ normal / s
    x = np.column_stack([problem.b @ e1 / s, problem.b @ e2 / s, np.ones(problem.n)])
    sw = None if weights is None else np.sqrt(weights)[:, None]
    xw = x if sw is None else x * sw
    g = np.zeros(3)
    for _ in range(iterations):
        rhs = y - np.outer(t, g)
        p = np.linalg.lstsq(xw, rhs if sw is None else rhs * sw, rcond=None)[0]
        g_new = _completion(p[0] / s, p[1] / s) * s  # p and g carry the design's scale s
        done = np.max(np.abs(g_new - g)) < 1e-12 * np.max(np.abs(g_new))
        g = g_new
        if done:
            break
    rhs = y - np.outer(t, g)
    p = np.linalg.lstsq(xw, rhs if sw is None else rhs * sw, rcond=None)[0]
    w = (np.outer(p[0], e1) + np.outer(p[1], e2) + np.outer(g, normal)) / s
    return w, -np.linalg.solve(w, p[2])


def single_axis_normal(
    problem: VectorProblem, m: NDArray[np.float64] | None, weights: NDArray[np.float64] | None = None
) -> NDArray[np.float64] | None:
    """The rotation axis ``n`` (sensor frame) when the data know ``W·n`` less well than the anchor, else None.

    The information about ``W·n`` is the spread of ``B·n`` (beyond what the
    noise alone gives) over the residual variance of the ordinary fit; the anchor's is ``1/(ANCHOR_SCALE·a)²`` (the
    scale default of the scalar fits, ``a`` the in-plane column length).
    A record with no spread across its plane at all is always anchored; with
    the field unknown (``m`` None) a planar record is.
    """
    geometry = plane_of(problem.b)
    if not geometry.planar:
        return None
    normal = geometry.normal
    wt = np.ones(problem.n) if weights is None else weights
    t = problem.b @ normal
    spread2 = float(np.sum(wt * (t - np.average(t, weights=wt)) ** 2))
    s = float(np.mean(np.linalg.norm(problem.b, axis=1)))
    x, sw = _design(problem, weights, s)
    if m is None:
        return normal
    y = problem.reference_body(m)
    yw = y if sw is None else y * sw[:, None]
    p, *_ = np.linalg.lstsq(x, yw, rcond=None)
    resid = yw - x @ p
    sigma2 = float(np.sum(resid**2)) / max(3 * (float(np.sum(wt)) - 4), 1.0)
    e1, e2, *_ = geometry.in_plane(problem.b)
    a = math.sqrt(float(np.linalg.norm(p[:3].T @ e1) * np.linalg.norm(p[:3].T @ e2))) / s
    if a == 0 or not np.isfinite(a):
        return normal
    # The noise alone spreads B·n by about σ/a per sample (errors in the regressor carry no information):
    # only the spread beyond NOISE_CURVATURE times that counts, as at the scalar fits' single-axis start.
    signal = spread2 - NOISE_CURVATURE * float(np.sum(wt)) * sigma2 / a**2
    data_info = max(signal, 0.0) / max(sigma2, 1e-300)
    prior_info = 1.0 / (ANCHOR_SCALE * a) ** 2
    return normal if data_info < prior_info else None


def solve_matrix_and_field(
    problem: VectorProblem, magnitude: float | None, weights: NDArray[np.float64] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares ``(W, h, m)`` with a constant NED field of magnitude ``|m| = magnitude``.

    ``magnitude=None`` fixes the scale gauge by ``det W = 1`` instead (the
    scalar fits' convention without a reference): ``W`` and ``m`` scale together.

    For each NED basis vector ``e_k`` the body-frame reference is ``Y_k =
    C_nbᵀ·e_k`` and the fit leaves ``E_k = Y_k − X·P_k``; the cost of ``m``
    with ``(W, c)`` eliminated is ``mᵀ·M·m``, ``M_kl = Σ w_i E_k,i·E_l,i``. Its
    minimum on ``|m| = magnitude`` is the eigenvector of the smallest
    eigenvalue; the sign is the one with ``det W > 0``.
    """
    s = float(np.mean(np.linalg.norm(problem.b, axis=1)))
    x, sw = _design(problem, weights, s)
    ys = [problem.c_nb[:, k, :] for k in range(3)]  # C_nbᵀ·e_k, (n, 3)
    if sw is not None:
        ys = [y * sw[:, None] for y in ys]
    rhs = np.hstack(ys)  # (n, 9)
    p_all = np.linalg.lstsq(x, rhs, rcond=None)[0]  # (4, 9)
    e = rhs - x @ p_all
    e_k = [e[:, 3 * k : 3 * k + 3] for k in range(3)]
    mm = np.array([[np.sum(e_k[k] * e_k[j]) for j in range(3)] for k in range(3)])
    _, vecs = np.linalg.eigh(mm)
    m = vecs[:, 0] * (1.0 if magnitude is None else magnitude)
    p = sum(m[k] * p_all[:, 3 * k : 3 * k + 3] for k in range(3))
    if np.linalg.det(p[:3]) < 0:
        m, p = -m, -p
    w, h = _from_linear(p, s)
    if magnitude is None:
        det = float(np.linalg.det(w))
        alpha = det ** (-1.0 / 3.0) if det > 0 else 1.0
        w, m = w * alpha, m * alpha
    return w, h, m


def _mean_field(
    problem: VectorProblem, v: NDArray[np.float64], weights: NDArray[np.float64] | None
) -> NDArray[np.float64]:
    """Least-squares constant NED field for body-frame vectors ``v``: the mean of ``C_nb·v``."""
    ned = np.einsum("nij,nj->ni", problem.c_nb, v)
    return np.average(ned, axis=0, weights=weights)


def solve_fixed(
    problem: VectorProblem,
    w: NDArray[np.float64],
    h: NDArray[np.float64],
    m: NDArray[np.float64] | None,
    *,
    rotate: bool,
    free_offset: bool,
    weights: NDArray[np.float64] | None = None,
    max_iterations: int = MAX_ITERATIONS,
    tol: float = TOLERANCE,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], int, bool]:
    """Offset, rotation and/or field for a fixed matrix ``W``.

    Minimises ``Σ w_i |Q·W·(B_i − h) − C_nb,iᵀ·m|²`` over ``Q`` (if ``rotate``),
    ``h`` (if ``free_offset``) and ``m`` (if ``m is None``).

    Returns
    -------
    q : ndarray (3, 3)
    h : ndarray (3,)
    m : ndarray (3,) or (n, 3)
    nit : int
        Alternating iterations (0 for the closed forms).
    converged : bool
    """
    estimate = m is None
    v = problem.b @ w.T if free_offset else (problem.b - h) @ w.T
    wt = np.ones(problem.n) if weights is None else weights
    q = np.eye(3)
    c = np.zeros(3)
    if estimate:
        if free_offset:
            # Σ w (v + c − Cᵀm) = 0 and Σ w C (v + c − Cᵀm) = 0: six linear equations in (c, m).
            s_w = wt.sum()
            g = np.einsum("n,nji->ij", wt, problem.c_nb)  # Σ w Cᵀ
            a = np.block([[s_w * np.eye(3), -g], [g.T, -s_w * np.eye(3)]])
            rhs = np.concatenate([-wt @ v, -np.einsum("n,nij,nj->i", wt, problem.c_nb, v)])
            sol = np.linalg.solve(a, rhs)
            c, m = sol[:3], sol[3:]
        else:
            m = _mean_field(problem, v, weights)
    elif free_offset:
        c = np.average(problem.reference_body(m) - v, axis=0, weights=wt)
    nit, converged = 0, True
    if rotate:
        q, c = fit_rotation(v, problem.reference_body(m), weights, centred=free_offset)
    if free_offset:
        h = -np.linalg.solve(q @ w, c)
    if rotate and estimate:
        # Rotation and field together: Gauss–Newton on (δ, h, m) from the Kabsch start,
        # with the rotation updated on the left, Q ← exp([δ]×)·Q (quadratic convergence).
        q, h, m, nit, converged = _gauss_newton_rotation(problem, w, q, h, m, free_offset, weights, max_iterations, tol)
    return q, np.asarray(h, dtype=float), np.asarray(m, dtype=float), nit, converged


def _gauss_newton_rotation(problem, w, q, h, m, free_offset, weights, max_iterations, tol):
    """Gauss–Newton for ``min Σ w_i |Q·W·(B_i − h) − C_nb,iᵀ·m|²`` over ``Q`` (``h``) and ``m``."""
    from scipy.spatial.transform import Rotation  # lazy: 0.3 s, only for a vector fit

    blocks = ("rotation",) + (("offset",) if free_offset else ()) + ("field",)
    wp = problem.with_weights(weights)
    sw = None if weights is None else np.repeat(np.sqrt(weights), 3)
    cost = wp.cost(q @ w, h, m)
    for nit in range(1, max_iterations + 1):
        res, jac = problem.residual_jacobian(q @ w, h, m, blocks)
        if sw is not None:
            res, jac = res * sw, jac * sw[:, None]
        step = np.linalg.lstsq(jac, -res, rcond=None)[0]
        size = float(np.linalg.norm(m))
        lam = 1.0
        while True:
            q_new = Rotation.from_rotvec(lam * step[:3]).as_matrix() @ q
            h_new = h + lam * step[3:6] if free_offset else h
            m_new = m + lam * step[-3:]
            cost_new = wp.cost(q_new @ w, h_new, m_new)
            if cost_new <= cost or lam < 1e-3:
                break
            lam *= 0.5
        small = max(float(np.max(np.abs(step[:3]))), float(np.max(np.abs(step[3:]))) / size) < tol
        if cost_new > cost:  # no descent left: at the minimum to rounding
            return q, h, m, nit, small or cost_new <= cost * (1 + 1e-12)
        q, h, m, cost = q_new, h_new, m_new, cost_new
        if small:
            return q, h, m, nit, True
    return q, h, m, max_iterations, False


@dataclass
class _Solution:
    """One solve: effective matrix ``W`` (``Q·W_fixed`` under an attitude offset), ``h``, ``m``, ``Q``."""

    w: NDArray[np.float64]
    h: NDArray[np.float64]
    m: NDArray[np.float64]
    q: NDArray[np.float64]
    nit: int = 0
    converged: bool = True
