"""Several dives, one sensor: joint calibration with one hard iron per dive.

The paper calibrated each of its 6 dives separately. When the sensor (its
scale, non-orthogonality) is the same on every dive and only the vehicle's
hard iron may change (payload changes, magnetised tools), fitting the dives
jointly pools their information for the shared ``R`` and says whether the
dives really agree.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ._calibrate import estimate
from ._calibration import Calibration
from ._distributions import chi2_sf
from ._frozen import jsonable
from ._identifiability import analyse_information
from ._piecewise import PiecewiseCalibration
from .errors import UsageError
from .estimators._lm_solver import levenberg_marquardt
from .estimators._objective import PARAM_NAMES, UPPER, JointProblem
from .estimators._pipeline import FitOutcome, covariance_method, finish, spike_warning, widened_covariance
from .estimators._score_blocks import ScoreBlocks
from .estimators._validation import validate_readings, validate_reference

__all__ = ["JointCalibration", "calibrate_dives"]


@dataclass(frozen=True)
class JointCalibration:
    """Result of :func:`calibrate_dives`.

    Attributes
    ----------
    names : tuple of str
        One name per dive.
    calibrations : tuple of Calibration
        One per dive: the shared matrix with that dive's offset, its metrics on
        that dive, and the joint covariance of (R, that dive's h).
    separate : tuple of Calibration
        Each dive calibrated alone (for comparison).
    consistency : dict
        ``matrix_spread`` (std of each R entry across separate fits, 3×3),
        ``offset_spread`` (std across dives of the joint offsets, units),
        ``lr_statistic``, ``dof``, ``p_value`` of the likelihood-ratio test of
        "one shared R" against "one R per dive", and a plain ``verdict``.
    fit : dict
        Status, message, iterations, elapsed time.
    """

    names: tuple[str, ...]
    calibrations: tuple[Calibration, ...]
    separate: tuple[Calibration, ...]
    consistency: dict = field(default_factory=dict)
    fit: dict = field(default_factory=dict)

    @property
    def matrix(self) -> np.ndarray:
        """The shared ``R``."""
        return self.calibrations[0].matrix

    @property
    def offsets(self) -> np.ndarray:
        """Offsets per dive, shape (D, 3), data units."""
        return np.array([c.offset for c in self.calibrations])

    def to_calibration(self):
        """The per-dive calibration file's object (:class:`seamag.PiecewiseCalibration`, ``mode="per-dive"``)."""
        return PiecewiseCalibration.from_joint(self)

    def save(self, path, *, overwrite: bool = False) -> None:
        """Write the per-dive calibration file that ``seamag apply`` and ``seamag report`` read (atomically)."""
        self.to_calibration().save(path, overwrite=overwrite)

    def summary(self) -> dict:
        """JSON-ready: ``joint`` (matrix, offsets, consistency, fit) and ``dives`` (per-dive summaries)."""
        return jsonable(
            {
                "method": "lm-joint",
                "n_dives": len(self.names),
                "matrix": self.matrix,
                "offsets": {n: c.offset for n, c in zip(self.names, self.calibrations)},
                "consistency": self.consistency,
                "fit": self.fit,
                "dives": [{"name": n, **c.summary()} for n, c in zip(self.names, self.calibrations)],
            }
        )


def calibrate_dives(
    dives: list[tuple[ArrayLike, float | ArrayLike]],
    *,
    names: list[str] | None = None,
    units: str = "nT",
    max_iterations: int = 200,
) -> JointCalibration:
    """Calibrate several dives jointly: shared sensor ``R``, one offset ``h`` per dive.

    Parameters
    ----------
    dives : list of (b, reference)
        Raw readings (n_d, 3) and reference total field (scalar or (n_d,)) of
        each dive, in ``units``.
    names : list of str, optional
        Dive names for the report (default ``dive1``, ``dive2``, …).
    units : str
    max_iterations : int

    Returns
    -------
    JointCalibration

    Notes
    -----
    Maximum likelihood of all dives together (Levenberg–Marquardt on the
    shared objective, :class:`~seamag.estimators._objective.JointProblem`),
    started from the mean of the separate fits. Consistency: with ``S_joint``
    and ``S_sep`` the residual sums of squares and ``σ̂²`` the pooled variance
    of the separate fits, ``(S_joint − S_sep)/σ̂²`` is asymptotically χ² with
    ``6(D − 1)`` degrees of freedom when the dives share one sensor.
    """
    t0 = time.perf_counter()
    if len(dives) < 2:
        raise UsageError("calibrate_dives needs at least two dives; use seamag.calibrate for one")
    names = list(names) if names is not None else [f"dive{i + 1}" for i in range(len(dives))]
    if len(names) != len(dives):
        raise UsageError("names: one name per dive")
    checked = []
    for name, (b, ref) in zip(names, dives):
        arr = validate_readings(b, name=name)
        r = validate_reference(ref, arr.shape[0], arr)
        if r is None:
            raise UsageError(f"{name}: joint calibration needs a reference field for every dive")
        checked.append((arr, r))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        separate = [estimate(b, r, units=units) for b, r in checked]
    # lm's default residual (geometric: unbiased under per-axis noise), as for one dive.
    problem = JointProblem(checked, cost_kind="geometric")
    s = problem.scale
    theta0 = np.concatenate([np.mean([c.matrix[UPPER] for c in separate], axis=0)] + [c.offset / s for c in separate])
    res = levenberg_marquardt(problem, theta0, max_iterations=max_iterations)
    theta = res.x
    r_mat = np.zeros((3, 3))
    r_mat[UPPER] = theta[:6]

    # Covariance of the joint parameters (data units: residual × s, h columns / s cancel).
    jac = res.jac * s
    names_all = list(PARAM_NAMES[:6]) + [f"{n}[{d}]" for d in range(len(dives)) for n in PARAM_NAMES[6:]]
    for k, n in enumerate(names_all):
        if n.startswith("h_"):
            jac[:, k] /= s
    info = analyse_information(jac, res.residual * s, tuple(names_all))
    # Widened for serially correlated residuals (estimators/_hac.py); the dives' rows in record order.
    scores = ScoreBlocks(jac.shape[0], jac.shape[1])
    scores.add(jac * (res.residual * s)[:, None])
    hac = widened_covariance(info.covariance, info.sigma**2, jac.T @ jac, scores, None, units=units)
    cals = []
    for d, (name, (b, r)) in enumerate(zip(names, checked)):
        h = theta[6 + 3 * d : 9 + 3 * d] * s
        idx = list(range(6)) + [6 + 3 * d + i for i in range(3)]
        cov = hac.covariance[np.ix_(idx, idx)]
        std = np.sqrt(np.diag(cov))
        matrix_std = np.zeros((3, 3))
        matrix_std[UPPER] = std[:6]
        after_vec = (b - h) @ r_mat.T
        warn_list = [f"joint fit: {w}" for w in info.weak_directions]
        spikes = spike_warning(
            np.linalg.norm(after_vec, axis=1) - r, float(np.mean(r)), "remove them", what="the joint fit"
        )
        if spikes:
            warn_list.append(f"{name}: {spikes}")
        supplied = FitOutcome(
            method="lm-joint",
            units=units,
            matrix=r_mat,
            offset=h,
            raw=b,
            reference_total=r,
            status=int(res.status),
            message=res.message,
            uncertainty={
                "offset_std": std[6:],
                "matrix_std": matrix_std,
                "parameters": list(PARAM_NAMES),
                "covariance": cov,
                "method": covariance_method("joint linearised covariance (shared R, this dive's h)", hac),
                **hac.record(),
                "covariance_white": hac.covariance_white[np.ix_(idx, idx)],
            },
            identifiability=info.to_dict(),
            reference={"kind": "constant" if np.ptp(r) == 0 else "per-sample", "total": float(np.mean(r))},
            fit={"nit": res.nit, "cost": problem.cost_kind},
            warnings=warn_list,
            corrected=after_vec,
            provenance={"dive": name, "n_dives": len(dives)},
            converged=bool(res.success),
            metrics={"rmse_after_separate_fit": separate[d].rmse_after},
        )
        cals.append(finish(supplied, reference_uncertainty=False))
    s_joint = float(np.sum((res.residual * s) ** 2))
    # The separate fits' residuals on the same (joint) cost and scale, so that the test compares like with like.
    s_sep = float(
        sum(
            np.sum((p.residual(p.from_data_units(c.matrix, c.offset)) * s) ** 2)
            for p, c in zip(problem.problems, separate)
        )
    )
    n_total = problem.n
    sigma2 = s_sep / max(n_total - 9 * len(dives), 1)
    lr = max(s_joint - s_sep, 0.0) / sigma2
    dof = 6 * (len(dives) - 1)
    p = chi2_sf(lr, dof)
    spread = np.std([c.matrix for c in separate], axis=0, ddof=1)
    verdict = (
        f"the dives agree with one shared sensor (likelihood-ratio p = {p:.2g})"
        if p >= 0.01
        else f"the dives do not share one sensor matrix (p = {p:.2g}): the sensor, its mounting or the "
        "reference field differs between dives; calibrate them separately or find the cause"
    )
    consistency = {
        "matrix_spread": spread,
        "offset_spread": np.std([c.offset for c in cals], axis=0, ddof=1),
        "separate_offsets": [c.offset for c in separate],
        "lr_statistic": lr,
        "dof": dof,
        "p_value": p,
        "verdict": verdict,
    }
    fit = {
        "status": res.status,
        "success": res.success,
        "message": res.message,
        "nit": res.nit,
        "elapsed_s": time.perf_counter() - t0,
    }
    return JointCalibration(tuple(names), tuple(cals), tuple(separate), consistency, fit)
