"""Maximum-likelihood scalar calibration by Levenberg–Marquardt (seamag's default).

Under white Gaussian noise on each sensor axis, the maximum-likelihood estimate
of ``(R, h)`` minimises, to first order, the sum of squared *geometric*
residuals ``(|R(B_i − h)| − F_i)/|Rᵀu_i|`` (the default, ``cost="geometric"``);
under noise on the total field alone it minimises the paper's eq. (22),
``Σ (|R(B_i − h)| − F_i)²`` (``cost="magnitude"``). This module minimises
either by Gauss–Newton steps damped à la Marquardt on the analytic Jacobians of
:mod:`seamag.estimators._objective`, from the closed-form ellipsoid (sphere, or
for single-axis data in-plane ellipse) start.

The damped loop itself is :func:`seamag.estimators._lm_solver.levenberg_marquardt`; the robust
losses and their IRLS are :mod:`seamag.estimators._robust`. This module holds the calibrator: the
subset-first iteration, the prior or anchor as a penalty, and the prior's moments.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._calibration import Calibration
from .._calibration_load import load_calibration
from .._coverage import balanced_rows
from ..errors import UsageError
from ._base import EstimateOutcome, ScalarEstimator
from ._lm_solver import CHUNK, levenberg_marquardt
from ._objective import N_PARAMS, ScalarProblem, pack
from ._pipeline import spike_rows
from ._quadric import SUBSET_SIZE
from ._robust import LOSSES, irls
from ._roots import plane_of

__all__ = ["LMCalibrator"]


class LMCalibrator(ScalarEstimator):
    """Maximum-likelihood scalar calibration (Levenberg–Marquardt), seamag's default.

    Minimises the geometric residual ``(|R(B_i − h)| − F_i)/|Rᵀu_i|`` — the ML
    estimate, to first order, under white Gaussian noise on each axis — or with
    ``cost="magnitude"`` the paper's eq. (22), from the closed-form start. With a
    prior (``prior`` or ``tolerances``) it is the MAP estimate; parameters the
    manoeuvre does not determine are anchored at documented defaults (see
    ``docs/uncertainty.md``); with a robust ``loss`` an M-estimate by
    iteratively reweighted least squares.

    Parameters
    ----------
    max_iterations : int, default 100
    ftol, xtol, gtol : float
        Stopping criteria of :func:`levenberg_marquardt`.
    model : {"full", "diagonal", "offset"}, default "full"
        ``full``: upper-triangular ``R`` and ``h`` (the paper's 9 parameters);
        ``diagonal``: per-axis scale and ``h`` (6); ``offset``: ``h`` only with
        ``R = I`` (a factory-calibrated sensor; 3).
    prior : Calibration or str or path, optional
        A previous scalar calibration with its covariance, used as a Gaussian
        prior (MAP estimate). Its units must match.
    tolerances : dict, optional
        Datasheet-style 1σ tolerances as a Gaussian prior centred on a perfect
        sensor (``R = I``, no offset): ``{"scale": 0.05, "nonorthogonality_deg":
        1.0, "offset": 2000.0}`` (offset in data units). Any key may be left out.
    loss : {"linear", "huber", "soft_l1"}, default "linear"
        Robust losses down-weight spikes (thruster transients, electrical events).
    f_scale : float, optional
        Residual scale of the robust loss (data units); default ``1.4826·MAD``
        of the residuals of the ordinary fit.
    fix_matrix : array_like, shape (3, 3), optional
        Estimate the offset only.
    cost : {"geometric", "magnitude"}, optional
        The residual (default geometric; ``docs/methods.md``).
    callback : callable, optional
        ``callback(iteration, {"cost": ...})`` after each accepted step.
    state_derivative : bool, default False
        With ``fit(state=...)``: also a coefficient per state column's time
        derivative (``fit(times=...)`` needed).
    temperature_model : {"linear", "quadratic"}, default "linear"
        With ``fit(temperature=...)``: order of the offset and scale drift.
    temperature_reference : float, optional
        ``T₀`` of the drift (°C); default the record's median temperature.
    temperature_name : str, optional
        The temperature column's name, recorded for ``apply`` (default ``temperature``).

    Examples
    --------
    >>> import numpy as np, seamag
    >>> rng = np.random.default_rng(0)
    >>> u = rng.normal(size=(500, 3)); u /= np.linalg.norm(u, axis=1, keepdims=True)
    >>> raw = u * 40000 @ np.diag([1.05, 0.97, 1.01]) + [300, -200, 150]
    >>> cal = LMCalibrator().fit(raw, 40000).calibration_
    >>> np.round(cal.offset, 6)
    array([ 300., -200.,  150.])
    """

    method = "lm"
    default_cost = "geometric"
    refines_start = True
    supports_anchor = True
    supports_terms = True

    def __init__(
        self,
        *,
        max_iterations: int = 100,
        ftol: float = 1e-12,
        xtol: float = 1e-10,
        gtol: float = 1e-12,
        model: str = "full",
        prior=None,
        tolerances: dict | None = None,
        loss: str = "linear",
        f_scale: float | None = None,
        fix_matrix: ArrayLike | None = None,
        cost: str | None = None,
        callback: Callable | None = None,
        state_derivative: bool = False,
        temperature_model: str = "linear",
        temperature_reference: float | None = None,
        temperature_name: str | None = None,
    ) -> None:
        super().__init__(fix_matrix=fix_matrix, model=model, cost=cost, callback=callback)
        self.state_derivative = state_derivative
        self.temperature_model = temperature_model
        self.temperature_reference = temperature_reference
        self.temperature_name = temperature_name
        self.max_iterations = max_iterations
        self.ftol = ftol
        self.xtol = xtol
        self.gtol = gtol
        self.prior = prior
        self.tolerances = tolerances
        self.loss = loss
        self.f_scale = f_scale

    @staticmethod
    def _subset_first(problem) -> bool:
        """Whether to iterate on a strided subset first: long records, except (nearly) single-axis ones.

        Along a single-axis record's long curved valley the subset's optimum lies elsewhere on the
        valley than the full record's, and the full record then walks the valley again (40–100
        iterations on a ±2° spin from the subset's optimum, 9 from the start).
        """
        if not isinstance(problem, ScalarProblem) or problem.n < 4 * SUBSET_SIZE:
            return False
        return not plane_of(problem.b[:: max(problem.n // SUBSET_SIZE, 1)]).planar

    @classmethod
    def _polished(cls, problem) -> bool:
        """Whether a long record is fitted on a coverage-balanced subset, then polished on all samples.

        Records longer than one chunk (:data:`~._lm_solver.CHUNK`) without state or temperature
        terms, that :meth:`_subset_first` iterates on a subset: the subset converges, then the full
        record takes Gauss–Newton steps until the next would move the parameters by less than
        :data:`POLISH_SIGMA` standard deviations (typically two passes over the record).
        """
        return type(problem) is ScalarProblem and problem.n > CHUNK and cls._subset_first(problem)

    def _subset_rows(self, problem, theta0) -> NDArray[np.intp]:
        """The subset lm iterates on first: evenly strided, or for a long record coverage-balanced.

        A long record's subset (:data:`POLISH_SUBSET` samples) takes at most an equal share of each
        field-direction cell (:func:`seamag._coverage.balanced_rows`, the directions about the
        start's offset) from :data:`POLISH_POOL` evenly spaced candidates, so that a record that
        cruised in a few directions still gives its subset every direction it visited.
        """
        if not self._polished(problem):
            return np.linspace(0, problem.n - 1, SUBSET_SIZE).round().astype(np.intp)
        pool = np.linspace(0, problem.n - 1, min(POLISH_POOL, problem.n)).round().astype(np.intp)
        directions = problem.b[pool] - theta0[6:9]
        return pool[balanced_rows(directions, POLISH_SUBSET)]

    def _lm(self, problem, theta0, free, penalty=None, callback=None):
        settings = dict(
            need_jacobian=False,
            free=free,
            ftol=self.ftol,
            xtol=self.xtol,
            gtol=self.gtol,
            penalty=penalty,
            max_iterations=int(self.max_iterations),
        )
        nfev = nit = 0
        if self._subset_first(problem):
            # Most iterations on a subset (same normalisation, so the same θ); the full data
            # then need only the final one or two steps.
            idx = self._subset_rows(problem, theta0)
            self.subset_samples_ = idx.size
            sub_penalty = None if penalty is None else (penalty[0], penalty[1] * idx.size / problem.n)
            sub = levenberg_marquardt(problem.subset(idx), theta0, **{**settings, "penalty": sub_penalty})
            nfev, nit = sub.nfev, sub.nit
            if sub.status >= 0:
                theta0 = sub.x
        if type(problem) is ScalarProblem and problem.n > CHUNK:  # after the subset's run, which needs neither
            # Every long plain record, polished or not (a single-axis one walks its valley on all samples):
            # each trial one pass with its Jacobian (a trial out of the region costs none), the stop at
            # 0.01σ, and the finish's score sums from the last pass (IRLS reweights: not with a robust loss).
            settings["stop_sigma"] = POLISH_SIGMA
            if self.loss == "linear":
                settings["collect"] = self._score_collector(problem, free)
        if nfev and sub.status > 0 and (problem.n_params != N_PARAMS or "stop_sigma" in settings):
            # State/temperature terms (issue 13): the subset's minimum is a Gauss–Newton start for the full
            # record; the default damping would crawl along their weak directions (8 steps instead of 2).
            # A long record's polish likewise: μ = 1e-3 leaves 1e-3 of the subset's distance to the full
            # minimum after the first step (0.05σ at 2·10⁶ samples), and each step costs a pass.
            settings["mu0"] = 1e-6
        res = levenberg_marquardt(problem, theta0, callback=callback, **settings)
        if nfev:
            # The subset iterations' costs, scaled to the full record, come first in the history.
            scale = problem.n / idx.size
            res.history = {
                "cost": [c * scale for c in sub.history["cost"]] + res.history["cost"][1:],
                "phase": ["subset"] * len(sub.history["cost"]) + ["full"] * (len(res.history["cost"]) - 1),
            }
        res.nfev += nfev
        res.nit += nit
        return res

    def _estimate(self, problem, theta0, free):
        if self.loss not in LOSSES:
            raise UsageError(f"loss: unknown loss {self.loss!r}; choose one of {', '.join(LOSSES)}")
        cb = None
        if self.callback is not None:
            user = self.callback

            def cb(it, theta, cost):
                user(it, {"cost": cost})

        extra: dict = {"subset_samples": 0}  # its value once lm has run (below)
        self.subset_samples_ = 0
        penalty = None
        if self.prior is not None or self.tolerances is not None:
            # σ̂ of the data-only fit converts the prior covariance into the cost's units.
            ml = self._lm(problem, theta0, free)
            sigma2 = ml.cost / max(problem.n - int(free.sum()), 1)
            mu, cov = self._prior_moments(problem)
            mu, p_prior = _pad_prior(mu, sigma2 * _safe_inverse(cov), problem.n_params)
            penalty = (mu, p_prior)
            extra["prior"] = "calibration" if self.prior is not None else "tolerances"
            extra["ml_offset"] = (ml.x[6:N_PARAMS] * problem.scale).tolist()
        elif getattr(self, "anchor_", None) is not None:
            # The base found directions the manoeuvre does not determine: pin their matrix part at
            # the anchor (strong penalty), then hand the covariance the prior of the documented
            # defaults along them (σ̂²·P_prior: MAP posterior, honest along the anchored directions).
            mu, p_fit, p_prior = self.anchor_
            res = self._lm(problem, theta0, free, (mu, p_fit), cb)
            r_w = res.residual if problem.weights is None else res.residual * np.sqrt(problem.weights)
            sigma2 = float(r_w @ r_w) / max(problem.n - int(free.sum()), 1)
            penalty = (mu, sigma2 * p_prior)
            extra["prior"] = "anchor"
        if extra.get("prior") != "anchor":
            res = self._lm(problem, theta0, free, penalty, cb)
        extra["subset_samples"] = int(self.subset_samples_)
        weights = None
        if self.loss != "linear":

            def refit(weighted, start):
                return self._lm(weighted, start, free, penalty, cb)

            res, weights, scale, n_irls = irls(problem, res, self.loss, self.f_scale, refit)
            flagged = spike_rows(res.residual, 1.0, scale=scale, limit=False)
            extra.update(
                {
                    "loss": self.loss,
                    "f_scale": scale * problem.scale,
                    "irls_iterations": n_irls,
                    "flagged_rows": flagged.tolist(),
                    "n_flagged": int(flagged.size),
                }
            )
        return EstimateOutcome(
            res.x,
            res.status,
            res.message,
            res.nit,
            res.nfev,
            res.history,
            extra,
            penalty=penalty,
            weights=weights,
            normal=None if res.normal is None else (*res.normal, res.residual),
            scores=res.collected,
        )

    def _prior_moments(self, problem):
        """Prior mean and covariance in normalised θ (9,), (9, 9)."""
        from ._objective import PARAM_NAMES

        if self.prior is not None:
            prior = self.prior if isinstance(self.prior, Calibration) else load_calibration(self.prior)
            names = prior.uncertainty.get("parameters")
            cov = prior.uncertainty.get("covariance")
            if prior.mode != "scalar" or not names or cov is None:
                raise UsageError("prior: need a scalar-mode seamag calibration with its covariance")
            cov = np.array([[np.inf if v is None else v for v in row] for row in cov], dtype=float)
            mu = problem.from_data_units(prior.matrix, prior.offset)
            full = np.diag(np.full(N_PARAMS, np.inf))
            # A prior fitted with state/temperature terms: the marginal covariance of its core parameters.
            core = [k for k, nm in enumerate(names) if nm in PARAM_NAMES]
            idx = [PARAM_NAMES.index(names[k]) for k in core]
            full[np.ix_(idx, idx)] = cov[np.ix_(core, core)]
            scale = np.ones(N_PARAMS)
            scale[6:] = 1.0 / problem.scale
            return mu, full * np.outer(scale, scale)
        tol = dict(self.tolerances)
        unknown = set(tol) - {"scale", "nonorthogonality_deg", "offset"}
        if unknown:
            raise UsageError(
                f"tolerances: unknown key(s) {', '.join(sorted(unknown))}; use scale, nonorthogonality_deg, offset"
            )
        s_scale = float(tol.get("scale", np.inf))
        s_shear = float(np.deg2rad(tol.get("nonorthogonality_deg", np.inf)))
        s_off = float(tol.get("offset", np.inf)) / problem.scale
        var = np.array([s_scale, s_shear, s_shear, s_scale, s_shear, s_scale, s_off, s_off, s_off]) ** 2
        return pack(np.eye(3), np.zeros(3)), np.diag(var)


#: A long record's polish stops once the next Gauss–Newton step would move the parameters by less
#: than this many standard deviations (Mahalanobis length in the white covariance): its answer is
#: the full record's minimum to that tolerance (tests/test_long_record.py checks 0.01σ and less).
POLISH_SIGMA = 0.01
#: Samples of a long record's coverage-balanced subset, and the evenly spaced candidates they are taken from.
POLISH_SUBSET = 16_384
POLISH_POOL = 131_072


def _pad_prior(
    mu: NDArray[np.float64], precision: NDArray[np.float64], n_params: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A prior on the 9 core parameters for a problem of ``n_params``: the extra terms carry none.

    The state and temperature parameters (after the 9 core ones) get a zero mean and zero rows and
    columns of the precision, so the penalty and the posterior covariance leave them to the data.
    """
    if n_params == N_PARAMS:
        return mu, precision
    mu_full = np.zeros(n_params)
    mu_full[:N_PARAMS] = mu
    p_full = np.zeros((n_params, n_params))
    p_full[:N_PARAMS, :N_PARAMS] = precision
    return mu_full, p_full


def _safe_inverse(cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverse of a prior covariance in which ``inf`` variances mean "no prior information"."""
    cov = np.asarray(cov, dtype=float)
    known = np.isfinite(np.diag(cov))
    out = np.zeros_like(cov)
    if known.any():
        sub = cov[np.ix_(known, known)]
        sub = np.where(np.isfinite(sub), sub, 0.0)
        out[np.ix_(known, known)] = np.linalg.pinv(sub)
    return out
