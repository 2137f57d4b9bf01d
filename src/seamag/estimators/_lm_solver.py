"""The damped Gauss–Newton loop that :class:`~seamag.estimators.LMCalibrator` runs (Levenberg–Marquardt).

:func:`levenberg_marquardt` minimises ``Σ w_i r_i(θ)² [+ (θ − μ)ᵀP(θ − μ)]`` for any problem of
:mod:`seamag.estimators._objective` (the scalar and joint problems): Gauss–Newton steps where every
direction is determined, Marquardt-damped steps elsewhere, trial steps out of the physical region
rejected, and records longer than :data:`CHUNK` samples evaluated chunk by chunk (the final residual
too) so that memory stays bounded. Its outcome is an :class:`LMResult`, with status codes as in
``scipy.optimize.least_squares`` (:data:`STATUS_MESSAGES`). The calibrator (``_lm``), the joint dives
(``seamag._dives``) and the swarms' polish (``_swarm``) call it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ._objective import N_PARAMS, JointProblem, ScalarProblem

#: A Gauss–Newton step longer than this many times (|θ| + 1) (normalised units) runs along an
#: undetermined direction: the Marquardt-damped step is taken instead.
GN_REACH = 0.5
#: Consecutive trial steps out of the physical region after which lm stops (status −2).
MAX_OUTSIDE = 10
#: Records longer than this are evaluated in chunks of this many samples (bounded memory).
CHUNK = 262_144
#: Rows per evaluation of such a record: its 20 rows of workspace (2.6 MB) stay in the processor's
#: cache, a third faster than evaluating CHUNK rows at a time (bench_calibrate_memory.py).
CHUNK_ROWS = 16_384

__all__ = ["CHUNK", "LMResult", "STATUS_MESSAGES", "levenberg_marquardt"]

#: Status codes follow scipy.optimize.least_squares; ``success = status > 0``.
STATUS_MESSAGES = {
    -2: "the parameters kept running out of the physical region along a direction the data do not "
    "determine: the cost has no minimum at physical values; the last physical iterate is returned — "
    "see identifiability, fix the matrix or add tilt",
    -1: "the damped step could not reduce the cost (numerically singular problem)",
    0: "the maximum number of iterations was reached before convergence",
    1: "converged: gradient norm below gtol",
    2: "converged: a full Gauss–Newton step would lower the cost by less than ftol (relative)",
    3: "converged: relative step size below xtol at a Gauss–Newton step",
    4: "converged: a full Gauss–Newton step would move the parameters by a negligible fraction of their "
    "standard deviations (below 0.01σ, on a record longer than one chunk)",
}


@dataclass
class LMResult:
    """Outcome of :func:`levenberg_marquardt` (normalised units, see ``ScalarProblem``).

    Attributes
    ----------
    x : ndarray, shape (9,)
        Final θ.
    cost : float
        ``Σ w r²`` at ``x`` (normalised units, not halved).
    status, message, nit, nfev :
        As in scipy.optimize: iterations, residual evaluations.
    jac : ndarray, shape (n, 9), or None
        Jacobian at ``x`` (all 9 columns, fixed ones included), unweighted;
        ``None`` for records evaluated in chunks (longer than ``CHUNK``).
    residual : ndarray, shape (n,)
        Residual at ``x``, unweighted.
    history : dict
        ``cost`` per iteration (the start first).
    normal : (ndarray, float) or None
        ``(JᵀWJ, rᵀWr)`` of the data alone (free parameters, no penalty) at
        the last evaluated point: ``x`` itself, or after a quadratic-convergence
        stop (status 3) the point one Gauss–Newton step (relative ≤ √xtol) before
        it. The estimator's covariance and identifiability reuse it instead of
        evaluating the Jacobian again.
    collected : object or None
        What ``collect(x)`` gathered from the chunks of the pass at ``x`` (a long record polished
        with ``stop_sigma``), or None.
    """

    x: NDArray[np.float64]
    cost: float
    status: int
    nit: int
    nfev: int
    jac: NDArray[np.float64]
    residual: NDArray[np.float64]
    history: dict = field(default_factory=dict)
    normal: tuple | None = None
    collected: object | None = None

    @property
    def success(self) -> bool:
        return self.status > 0

    @property
    def message(self) -> str:
        return STATUS_MESSAGES[self.status]


def levenberg_marquardt(
    problem: ScalarProblem | JointProblem,
    theta0: NDArray[np.float64],
    *,
    free: NDArray[np.bool_] | None = None,
    max_iterations: int = 100,
    ftol: float = 1e-12,
    xtol: float = 1e-10,
    gtol: float = 1e-12,
    penalty: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    callback: Callable[[int, NDArray[np.float64], float], None] | None = None,
    need_jacobian: bool = True,
    mu0: float = 1e-3,
    stop_sigma: float | None = None,
    collect: Callable[[NDArray[np.float64]], object] | None = None,
) -> LMResult:
    """Minimise ``Σ w_i r_i(θ)² [+ (θ − μ)ᵀP(θ − μ)]`` by Levenberg–Marquardt with Marquardt scaling.

    Parameters
    ----------
    problem : ScalarProblem or JointProblem
        Anything with ``n``, ``n_params``, ``residual_jacobian(theta, out=)``
        and ``is_physical(theta)``.
    theta0 : ndarray, shape (n_params,)
        Start (normalised units).
    free : ndarray of bool, shape (9,), optional
        Parameters to estimate; the others stay at ``theta0``. Default: all.
    max_iterations : int
        Iteration limit (status 0 when reached).
    ftol, xtol, gtol : float
        Stopping criteria, checked in this order each iteration:
        ``|Jᵀr|∞ ≤ gtol·max(cost, tiny)`` (status 1); the decrease a full
        (undamped) Gauss–Newton step predicts, ``gᵀ(JᵀJ)⁻¹g``, below
        ``ftol·cost`` (status 2); ``|δ| ≤ xtol·(|θ| + xtol)`` while that
        predicted decrease is below ``√ftol·cost`` (status 3), or an accepted
        step with gain ratio above 0.75, ``|δ| ≤ √xtol·(|θ| + √xtol)`` and a
        predicted decrease below ``√ftol·cost`` before it: Gauss–Newton then
        converges quadratically and the next step would be below ``xtol``
        (status 3, without computing the Jacobian again). A small damped step
        or a small cost reduction alone never counts as convergence: in a flat
        valley both are small one step in, far from the minimum.
    penalty : (ndarray (9,), ndarray (9, 9)), optional
        ``(μ, P)``: a Gaussian prior as a quadratic penalty in normalised θ
        (MAP estimation; ``P = σ²·Σ⁻¹`` for a prior covariance ``Σ`` and
        residual standard deviation ``σ``). Rows/columns of fixed parameters
        are ignored.
    callback : callable, optional
        ``callback(iteration, theta, cost)`` after every accepted step.
    need_jacobian : bool
        Return the Jacobian at the solution (``LMResult.jac``); callers that
        recompute what they need (the estimator classes) pass False.
    mu0 : float
        Initial damping (relative to ``diag(JᵀWJ)``). A start already at the
        minimum of a subset takes a smaller one: with weakly determined terms a
        damping of 1e-3 crawls along them, a factor 3 per step.
    stop_sigma : float, optional
        A record longer than :data:`CHUNK` samples (e.g. polished from a subset's minimum):
        converged (status 4) once the full Gauss–Newton step's predicted decrease is below
        ``stop_sigma²·σ̂²`` (``σ̂² = cost/(Σw − k)``), i.e. the step is shorter than ``stop_sigma``
        standard deviations of the white covariance in every direction (its Mahalanobis length).
        Each trial is then evaluated with its Jacobian in one pass (an accepted step's normal
        equations are ready, no separate cost pass; a trial out of the physical region is rejected
        without one), and the residual at the solution is written during that pass.
    collect : callable, optional
        With ``stop_sigma`` on a long record: ``collect(θ)`` returns an object whose
        ``add(rows, r, jac)`` receives every chunk of the pass at ``θ`` (the finish's score sums);
        the one of the solution is :attr:`LMResult.collected`.

    Notes
    -----
    Each iteration solves ``(JᵀWJ + μ·diag(JᵀWJ))·δ = −JᵀWr`` (Marquardt's
    scaling makes the step invariant to the parameters' units); μ follows
    Nielsen's rule (shrink by ``max(1/3, 1 − (2ρ − 1)³)`` on success, double the
    growth factor on failure, ρ the gain ratio). Diagonal entries are floored at
    ``1e-12·max(diag)`` so a parameter the data do not touch cannot make the
    system singular; such parameters are reported by the identifiability
    analysis, not silently trusted.

    On a level spin the magnitude cost has no minimum at finite parameters:
    moving the z offset to infinity while shrinking the z scale keeps
    ``R_zz·(B_z − h_z)`` fixed and suppresses the z-axis noise, so the cost keeps
    falling. A trial step out of the physical region (``seamag._region``) is
    rejected like a failed one; after ``MAX_OUTSIDE`` such steps in a row the
    iteration stops with status −2. (:class:`LMCalibrator` anchors such
    directions before it gets there.)
    """
    k_params = getattr(problem, "n_params", N_PARAMS)
    free = np.ones(k_params, bool) if free is None else np.asarray(free, bool)
    sw = None if problem.weights is None else np.sqrt(problem.weights)
    theta = np.asarray(theta0, dtype=float).copy()

    all_free = bool(free.all())
    k_free = int(free.sum())
    pen = pen_mu = None
    if penalty is not None:
        pen_mu = np.asarray(penalty[0], dtype=float)[free]
        pen = np.asarray(penalty[1], dtype=float)[np.ix_(free, free)]
    # Records longer than CHUNK are evaluated chunk by chunk, accumulating JᵀJ, Jᵀr and the
    # cost, so memory stays bounded. Trial points need only the cost; the Jacobian is
    # computed, into one reused buffer pair, once a step is accepted.
    chunked = isinstance(problem, ScalarProblem) and problem.n > CHUNK
    m = CHUNK_ROWS if chunked else problem.n
    buffers = [(np.empty(m), np.empty((k_params, m)))]
    current = 0
    # The long record's polish: trials evaluated with their Jacobian, the residual kept per pass
    # (the current point's and the trial's: two (n,) vectors, swapped when a trial is accepted).
    fused = chunked and stop_sigma is not None
    full_r: list = [np.empty(problem.n), None] if fused else []
    wsum = float(problem.n if problem.weights is None else np.sum(problem.weights))

    def normal_equations(r, jac, rows):
        jt = jac.T if all_free else jac.T[free]  # (k, m), C-ordered rows
        if sw is None:
            rw = r
        else:
            rw, jt = r * sw[rows], jt * sw[rows]
        return float(rw @ rw), jt @ jt.T, jt @ rw

    def evaluate(th: NDArray[np.float64], slot: int, into: NDArray[np.float64] | None = None, gather: bool = True):
        if not chunked:
            r, jac = problem.residual_jacobian(th, out=buffers[slot])
            cost, a, g = normal_equations(r, jac, slice(None))
        else:
            r = jac = None
            cost, a, g = 0.0, 0.0, 0.0
            sink = collect(th) if fused and gather and collect is not None else None
            for start in range(0, problem.n, CHUNK_ROWS):
                rows = slice(start, min(start + CHUNK_ROWS, problem.n))
                size = rows.stop - rows.start
                out = buffers[slot] if size == CHUNK_ROWS else None
                rc, jc = problem.residual_jacobian(th, rows, out=out)
                if into is not None:
                    into[rows] = rc
                if sink is not None:
                    sink.add(rows, rc, jc)
                c, ac, gc = normal_equations(rc, jc, rows)
                cost, a, g = cost + c, a + ac, g + gc
            collected[0] = sink
        data[0] = (a, cost)  # the data's own normal matrix and cost at th, before any penalty
        if pen is not None:
            dev = th[free] - pen_mu
            pd = pen @ dev
            cost, a, g = cost + float(dev @ pd), a + pen, g + pd
        return r, jac, cost, a, g

    def cost_only(th: NDArray[np.float64]) -> float:
        """The cost alone (trial points: the Jacobian is needed only if the step is accepted)."""
        total = 0.0
        step_rows = CHUNK_ROWS if chunked else problem.n
        for start in range(0, problem.n, step_rows):
            rows = slice(start, min(start + step_rows, problem.n))
            r_c = problem.residual(th, rows) if chunked else problem.residual(th)
            if sw is not None:
                r_c = r_c * sw[rows]
            total += float(r_c @ r_c)
        if pen is not None:
            dev = th[free] - pen_mu
            total += float(dev @ (pen @ dev))
        return total

    data: list = [None]
    collected: list = [None]  # what collect() gathered at the last evaluated point
    # The start's pass gathers nothing: a polish ends one or more steps after it (where it does not, the
    # finish makes its own pass).
    r, jac, cost, a, g = evaluate(theta, current, full_r[0] if fused else None, gather=False)
    fresh = True  # r and jac belong to theta
    nfev = 1
    history = {"cost": [cost]}
    diag_floor = 1e-12 * max(float(np.max(np.diag(a))), 1e-300)
    mu = float(mu0)
    nu = 2.0
    status = 0
    nit = 0
    quad_tol = np.sqrt(xtol)
    dec_tol = np.sqrt(ftol)
    decrement = np.inf  # predicted decrease of a full Gauss–Newton step at the current θ
    gn, along = None, False  # that step, and whether it is the direction taken
    outside = 0  # consecutive trial steps that left the physical region
    while nit < max_iterations:
        if np.max(np.abs(g)) <= gtol * max(cost, 1e-300) ** 0.5:
            status = 1
            break
        dg = np.maximum(np.diag(a), diag_floor)
        if not np.isfinite(decrement):
            gn = _gauss_newton_step(a, g, dg)
            decrement = np.inf if gn is None else -float(g @ gn)
            if not (np.isfinite(decrement) and decrement >= 0):
                decrement = np.inf
            if decrement <= ftol * max(cost, 1e-300):
                status = 2
                break
            if stop_sigma is not None and chunked and decrement <= stop_sigma**2 * cost / max(wsum - k_free, 1.0):
                status = 4
                break
            # The Gauss–Newton direction is used where it is bounded (every direction determined):
            # in a long curved valley it points along the floor, where the diagonal (Marquardt)
            # damping crawls (100–220 iterations on a ±2° spin, 9–19 this way). μ then only shortens
            # it; where it is unbounded (an undetermined direction) the damped step is taken.
            reach = GN_REACH * (float(np.linalg.norm(theta[free])) + 1.0)
            along = gn is not None and float(np.linalg.norm(gn)) <= reach
        try:
            step = gn / (1.0 + mu) if along else np.linalg.solve(a + mu * np.diag(dg), -g)
        except np.linalg.LinAlgError:
            mu *= nu
            nu *= 2
            continue
        step_norm = float(np.linalg.norm(step))
        theta_norm = float(np.linalg.norm(theta[free]))
        if step_norm <= xtol * (theta_norm + xtol) and decrement <= dec_tol * max(cost, 1e-300):
            status = 3
            break
        trial = theta.copy()
        trial[free] += step
        if fused and not problem.is_physical(trial):
            # Out of the region: rejected as below, without a pass over the record.
            outside += 1
            if outside >= MAX_OUTSIDE:
                status = -2
                break
            mu *= nu
            nu *= 2.0
            continue
        if fused:
            kept = data[0], collected[0]
            if full_r[1] is None:
                full_r[1] = np.empty(problem.n)
            # The trial gathers for the finish only where it may be the answer: a Gauss–Newton step that
            # leaves, by the linear model, a decrease below the stop's (a step shortened by 1/(1 + μ)
            # leaves (μ/(1 + μ))² of it). Elsewhere gathering costs an eighth of a pass for nothing; a
            # trial that ends the search without its sums leaves the finish to make its own pass.
            stop = stop_sigma**2 * cost / max(wsum - k_free, 1.0)
            gather = along and decrement * (mu / (1.0 + mu)) ** 2 <= stop
            evaluated = evaluate(trial, current, full_r[1], gather=gather)
            cost_t = evaluated[2]
        else:
            cost_t = cost_only(trial)
        nfev += 1
        predicted = -(2.0 * step @ g + step @ a @ step)
        actual = cost - cost_t
        rho = actual / predicted if predicted > 0 else -1.0
        if fused and not (rho > 0 and np.isfinite(cost_t)):
            data[0], collected[0] = kept  # the rejected trial's pass is not the current point's
        if rho > 0 and np.isfinite(cost_t) and not problem.is_physical(trial):
            # A step out of the physical region is rejected like a failed one (more damping, a
            # shorter step); only a valley that keeps pushing out, step after step, ends the search.
            outside += 1
            if outside >= MAX_OUTSIDE:
                status = -2
                break
            mu *= nu
            nu *= 2.0
            continue
        if rho > 0 and np.isfinite(cost_t):
            outside = 0
            nit += 1
            theta = trial
            fresh = False
            old, cost = cost, cost_t
            history["cost"].append(cost)
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            if callback is not None:
                callback(nit, theta.copy(), cost)
            if fused:  # the trial's pass is the new point's: its normal equations and residual
                r, jac, _, a, g = evaluated
                full_r.reverse()
                fresh = True
                decrement = np.inf
                continue
            if (
                rho > 0.75
                and step_norm <= quad_tol * (theta_norm + quad_tol)
                and decrement <= dec_tol * max(old, 1e-300)
            ):
                # Gauss–Newton converges quadratically here: the next step would be below xtol.
                status = 3
                break
            r, jac, cost, a, g = evaluate(theta, current)
            fresh = True
            decrement = np.inf
        else:
            mu *= nu
            nu *= 2.0
            if mu > 1e16:
                status = -1
                break
    if fused and fresh:  # written during the pass at the final θ
        r, jac = full_r[0], None
    elif not fresh or chunked:  # the residual (and, if asked, the Jacobian) at the final θ
        if need_jacobian and not chunked:
            r, jac = problem.residual_jacobian(theta)
        elif chunked:  # into one (n,) array, chunk by chunk: the whole record's temporaries never exist at once
            r, jac = np.empty(problem.n), None
            for start in range(0, problem.n, CHUNK_ROWS):
                rows = slice(start, min(start + CHUNK_ROWS, problem.n))
                r[rows] = problem.residual(theta, rows)
        else:
            r, jac = problem.residual(theta), None
    # After the quadratic-convergence stop the last evaluation is one Gauss–Newton step (relative size
    # ≤ √xtol) before x: its normal matrix serves the covariance to that accuracy.
    normal = data[0] if fresh or status == 3 else None
    return LMResult(theta, cost, status, nit, nfev, jac, r, history, normal, collected[0] if fused and fresh else None)


def _gauss_newton_step(
    a: NDArray[np.float64], g: NDArray[np.float64], dg: NDArray[np.float64]
) -> NDArray[np.float64] | None:
    """The undamped Gauss–Newton step ``−A⁻¹g`` (diagonal floored), or None where it cannot be solved.

    ``−gᵀ·step`` is the decrease it predicts (the stopping rule's decrement).
    """
    try:
        step = -np.linalg.solve(a + np.diag(dg - np.diag(a)) * (dg > np.diag(a)), g)
    except np.linalg.LinAlgError:
        return None
    return step if np.all(np.isfinite(step)) else None
