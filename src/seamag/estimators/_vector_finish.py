"""The vector fit's own part of the finish: metrics, information, covariance, warnings.

:class:`VectorFinish` is the half of :class:`~._vector.VectorCalibrator` that runs after the solve
(its ``_finish`` and ``_covariance``, mixed in): the vector residuals and metrics, the information
analysis of ``W``, ``h`` and the field (``m`` on its tangent plane, :func:`_tangent`), the anchor's
prior along a single-axis record's axis (:func:`_anchor_precision`) and the widened covariance
from the per-sample scores (:func:`_score_blocks`). The finish every estimator shares is
:func:`~._pipeline.finish`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._calibration import Calibration
from .._identifiability import analyse_gram
from .._model import decompose_correction
from ._anchor import ANCHOR_SCALE, ANCHOR_SHEAR_DEG, _design_floor
from ._objective import VectorProblem
from ._pipeline import (
    FitOutcome,
    covariance_method,
    finish,
    reference_variation,
    spike_warning,
    weak_warning,
    widened_covariance,
)
from ._score_blocks import ScoreBlocks
from ._unit_determinant import determinant_jacobian
from ._variation_prior import VariationSums
from ._vector_solvers import _Solution


def _anchor_precision(w: NDArray[np.float64], axis: NDArray[np.float64]) -> NDArray[np.float64]:
    """Prior precision (9×9, ``W`` row by row) of the anchor on ``g = W·n``.

    1σ :data:`ANCHOR_SCALE`·|g| along ``g`` (scale) and
    :data:`ANCHOR_SHEAR_DEG`·|g| across it (direction), as for the scalar fits.
    """
    g = w @ axis
    size = float(np.linalg.norm(g))
    u = g / size
    sig_scale = ANCHOR_SCALE * size
    sig_dir = math.radians(ANCHOR_SHEAR_DEG) * size
    d = np.outer(u, u) / sig_scale**2 + (np.eye(3) - np.outer(u, u)) / sig_dir**2
    lmat = np.zeros((3, 9))
    for i in range(3):
        lmat[i, 3 * i : 3 * i + 3] = axis  # g_i = Σ_j W_ij n_j
    return lmat.T @ d @ lmat


def _score_blocks(
    problem: VectorProblem,
    w,
    h,
    m,
    blocks,
    component_weights,
    weights,
    chunk: int = 65_536,
    variation: VariationSums | None = None,
):
    """Block sums (:class:`~._score_blocks.ScoreBlocks`) of the per-sample scores ``Σ_j s_i·a_j·r_ij·∂r_ij/∂θ``.

    The three components of a sample are summed into one score (their correlation within a sample is
    the sample's own); ``a`` the component weights, ``s`` the sample weights. ``("matrix", "offset")``
    in closed form chunk by chunk (``∂r_ij/∂W_jk = d_ik``, ``∂r_i/∂h = −W``); other blocks through
    :meth:`VectorProblem.residual_jacobian`. ``variation`` (:class:`~._variation_prior.VariationSums`) is filled in
    the same pass with the loadings ``Σ_j s_i·a_j·u_ij·∂r_ij/∂θ`` of a variation along the field's
    direction ``u_i`` in the body frame (``∂r_i/∂v_i = −u_i``; the sign does not enter a covariance).
    """
    a = np.asarray(component_weights, dtype=float)
    n = problem.n
    ref = problem.reference_body(m)
    active = variation is not None and variation.active
    if tuple(blocks) != ("matrix", "offset"):
        res, jac = problem.residual_jacobian(w, h, m, blocks)
        sw = a if weights is None else a * weights[:, None]
        out = ScoreBlocks(n, jac.shape[1])
        jac3 = jac.reshape(n, 3, -1)
        out.add(np.einsum("nj,njk->nk", res.reshape(n, 3) * sw, jac3))
        if active:
            u = ref / np.linalg.norm(ref, axis=1, keepdims=True)
            variation.add(np.einsum("nj,njk->nk", u * sw, jac3), slice(0, n))
            variation.add_residual(
                np.einsum("nj,nj->n", res.reshape(n, 3) * sw, u), np.einsum("nj,nj->n", u * sw, u), slice(0, n)
            )
        return out
    out = ScoreBlocks(n, 12)
    for start in range(0, n, chunk):
        rows = slice(start, min(start + chunk, n))
        d = problem.b[rows] - h
        sw = a if weights is None else a * weights[rows, None]
        wr = (d @ w.T - ref[rows]) * sw
        g = np.empty((d.shape[0], 12))
        g[:, :9] = (wr[:, :, None] * d[:, None, :]).reshape(-1, 9)
        g[:, 9:] = -wr @ w
        out.add(g)
        if active:
            ru = ref[rows]
            u = ru / np.linalg.norm(ru, axis=1, keepdims=True)
            wu = u * sw
            g[:, :9] = (wu[:, :, None] * d[:, None, :]).reshape(-1, 9)
            g[:, 9:] = -wu @ w
            variation.add(g, rows)
            variation.add_residual(np.einsum("nj,nj->n", wr, u), np.einsum("nj,nj->n", wu, u), rows)
    return out


def _tangent(m: NDArray[np.float64]) -> NDArray[np.float64]:
    """Orthonormal basis (3, 2) of the plane perpendicular to ``m`` (the gauge ``|m|`` fixed)."""
    u = m / np.linalg.norm(m)
    _, _, vt = np.linalg.svd(u[None, :])
    return vt[1:].T


class VectorFinish:
    """The finish of :class:`~._vector.VectorCalibrator` (a mixin: it reads the estimator's settings and run)."""

    # Over 80 lines (about 115 of code): it assembles the vector FitOutcome block by block (metrics,
    # information, covariance, warnings); the scores and the covariance are the helpers around it.
    def _finish(self, problem: VectorProblem, sol: _Solution, run: dict) -> Calibration:
        """The vector fit's own part of the finish (:func:`~._pipeline.finish` does the rest)."""
        w, h, m, q = sol.w, sol.h, sol.m, sol.q
        mode_kind, estimate, units = run["mode"], run["estimate"], run["units"]
        arr = problem.b
        ref_body = problem.reference_body(m)
        total_ref = np.broadcast_to(np.linalg.norm(m, axis=-1), (problem.n,))
        cal_vec = problem.corrected(w, h)
        comp_before = arr - ref_body
        comp_after = cal_vec - ref_body
        # mean squares per component (a BLAS product: numpy's axis-0 reductions of (n, 3) are 10× slower)
        ms_before = np.ones(problem.n) @ (comp_before * comp_before) / problem.n
        sq_after = comp_after * comp_after
        ms_after = np.ones(problem.n) @ sq_after / problem.n
        rotate = bool(self.attitude_offset)
        names, info, cov, hac, gauge, comp_var = self._covariance(problem, sol, run, sq_after, ms_after, total_ref)
        std = np.sqrt(np.diag(cov))
        by_name = dict(zip(names, std))
        matrix_std = np.zeros((3, 3))
        if mode_kind == "free":
            matrix_std = std[:9].reshape(3, 3)
        elif rotate:
            # W_eff = exp([δ]×)·Q·W: ∂W_eff/∂δ_k = [e_k]×·W_eff.
            k0 = names.index("q_x")
            cq = cov[k0 : k0 + 3, k0 : k0 + 3]
            gens = np.array([np.cross(np.eye(3)[k], w.T).T for k in range(3)])  # [e_k]×·W
            matrix_std = np.sqrt(np.clip(np.einsum("kij,kl,lij->ij", gens, cq, gens), 0.0, None))
        white = (
            (
                "linearised covariance of the least-squares solution, σ_j² (JᵀJ)⁻¹ with the residual variance σ_j² "
                "of each body component"
                if problem.weights is None
                else "model-based sandwich of the design weights W, (JᵀWΛJ)⁻¹(JᵀW²ΛJ)(JᵀWΛJ)⁻¹ with Λ the inverse "
                "residual variance σ_j² of each body component, unweighted (weights that say how much a sample "
                "counts, not how precise it is)"
            )
            + ("; in the scale gauge det W = 1, its scale estimated too" if run.get("gauge") == "det" else "")
            + ("; conditional on the scale gauge |m| fixed" if gauge is not None and run.get("gauge") != "det" else "")
            + ("; R and h held at the scalar calibration" if mode_kind == "scalar" else "")
        )
        uncertainty: dict[str, Any] = {
            "offset_std": np.array([by_name.get(f"h_{a}", 0.0) for a in "xyz"]),
            "matrix_std": matrix_std,
            "parameters": list(names),
            "covariance": cov,
            "residual_std": np.sqrt(comp_var).tolist(),
            "method": covariance_method(white, hac),
        }
        uncertainty.update(hac.record())
        if gauge is not None:
            white_cov = np.where(np.isfinite(hac.covariance_white), hac.covariance_white, 0.0)
            uncertainty["covariance_white"] = gauge @ white_cov @ gauge.T
        if estimate:
            uncertainty["field_std"] = np.array([by_name[k] for k in ("m_n", "m_e", "m_d")])
        if rotate:
            uncertainty["attitude_offset_std_deg"] = np.rad2deg([by_name[k] for k in ("q_x", "q_y", "q_z")])
        warn_list = list(run["notes"])
        if "anchored_axis" not in run["extra"]:
            weak_warning(info, warn_list)
        if self.loss == "linear":
            spikes = spike_warning(
                np.sqrt(sq_after.sum(axis=1)),
                float(np.mean(total_ref)),
                "use a robust loss (--loss huber) or remove them",
            )
            if spikes:
                warn_list.append(spikes)
        try:
            terms = decompose_correction(w).to_dict()
        except (np.linalg.LinAlgError, ValueError, FloatingPointError):
            terms = None
        m_out = np.asarray(m, dtype=float)
        anchored = None
        if "anchored_axis" in run["extra"]:
            ax = np.asarray(run["extra"]["anchored_axis"])
            anchored = [f"W_{r}{c}" for r in "xyz" for c, nc in zip("xyz", ax) if abs(nc) >= 0.25]
        fit: dict[str, Any] = {
            "anchored": anchored,
            "nit": int(sol.nit),
            "nfev": int(sol.nit) + 1,
            "elapsed_s": float(run["elapsed"]),
            "history": run["history"],
            "paper_terms": terms,
            "field_ned": m_out.tolist() if m_out.ndim == 1 else m_out.mean(axis=0).tolist(),
            "field_estimated": bool(estimate),
            **run["extra"],
        }
        if rotate:
            from scipy.spatial.transform import Rotation  # lazy: 0.3 s, only for a vector fit

            fit["attitude_offset_deg"] = np.rad2deg(Rotation.from_matrix(q).as_rotvec()).tolist()
            fit["attitude_offset_matrix"] = q.tolist()
        if m_out.ndim == 1:
            ref_info = {"kind": "vector-estimated" if estimate else "vector", "field_ned": m_out.tolist()}
        else:
            ref_info = {"kind": "vector-per-sample", "field_ned_mean": m_out.mean(axis=0).tolist()}
        ref_info["total"] = float(np.mean(total_ref))
        supplied = FitOutcome(
            method=self.method,
            units=units,
            matrix=w,
            offset=h,
            raw=arr,
            reference_total=total_ref,
            status=1 if sol.converged else 0,
            message="closed-form linear least squares"
            + (" (Gauss–Newton for rotation and field, to tolerance)" if rotate and estimate else "")
            + ("" if sol.converged else ": iteration limit reached"),
            uncertainty=uncertainty,
            identifiability=info.to_dict(),
            reference=ref_info,
            fit=fit,
            warnings=warn_list,
            mode="vector",
            corrected=cal_vec,
            provenance={"settings": self._settings(), **(run["provenance"] or {})},
            metrics={
                "component_rmse_before": np.sqrt(ms_before).tolist(),
                "component_rmse_after": np.sqrt(ms_after).tolist(),
                "vector_rmse_before": float(np.sqrt(ms_before.sum())),
                "vector_rmse_after": float(np.sqrt(ms_after.sum())),
            },
        )
        return finish(supplied)

    def _covariance(self, problem, sol, run, sq_after, ms_after, total_ref):
        """Names, information, covariance and its widening of a vector solution (the gauge and the anchor its own).

        Returns ``(names, info, cov, hac, gauge, comp_var)``: ``gauge`` (p × p−1) when the field's
        magnitude is fixed (``W`` free, field estimated), else None; ``comp_var`` the residual
        variance per body component.
        """
        w, h, m = sol.w, sol.h, sol.m
        mode_kind, estimate, fit_weights, units = run["mode"], run["estimate"], run["weights"], run["units"]
        rotate = bool(self.attitude_offset)
        blocks: tuple[str, ...]
        if mode_kind == "free":
            blocks = ("matrix", "offset") + (("field",) if estimate else ())
        elif mode_kind == "fixed":
            blocks = (("rotation",) if rotate else ()) + ("offset",) + (("field",) if estimate else ())
        else:
            blocks = ("rotation",) + (("field",) if estimate else ())
        names = VectorProblem.parameter_names(blocks)
        # Design weights (coverage, a caller's array) say how much a sample counts, not how precise it is:
        # the residual variance is the precisions' alone (a robust loss's IRLS weights ρ = fit/design).
        design = problem.weights
        precision, n_used = fit_weights, problem.n
        if design is not None:
            inside = design > 0
            precision = np.where(inside, fit_weights / np.where(inside, design, 1.0), 0.0)
            n_used = int(np.count_nonzero(inside))
        # Per-component residual variance (rows 3i+j): σ_j² (JᵀJ)⁻¹ per component, as weights.
        mean_sq = ms_after if precision is None else precision @ sq_after / float(np.sum(precision))
        comp_var = np.maximum(mean_sq * n_used / max(n_used - len(names) / 3, 1), 1e-300)
        full_gram, rss = problem.information(w, h, m, blocks, component_weights=1.0 / comp_var, weights=fit_weights)
        meat_full = None  # the scores' covariance under design weights, σ̂₀²·JᵀW²ΛJ (_anchor._design_floor)
        if design is not None:
            gram_d, _ = problem.information(
                w, h, m, blocks, component_weights=1.0 / comp_var, weights=fit_weights * design
            )
            rss_d = float(precision @ (sq_after @ (1.0 / comp_var)))
            meat_full = gram_d * (rss_d / max(3 * n_used - len(names), 1))
        n_rows = 3 * problem.n
        variation = reference_variation(
            getattr(self, "variation_std_", None),
            getattr(self, "times_", None),
            problem.n,
            len(names),
            units=units,
            field=float(np.mean(total_ref)),
        )
        scores = _score_blocks(problem, w, h, m, blocks, 1.0 / comp_var, fit_weights, variation=variation)
        gauge = None
        axis = run["extra"].get("anchored_axis")
        if mode_kind == "free" and estimate:
            gauge = np.zeros((len(names), len(names) - 1))
            gauge[:12, :12] = np.eye(12)
            gauge[12:, 12:] = _tangent(m)
            names_fit = names[:12] + ("m_perp_1", "m_perp_2")
            gram = gauge.T @ full_gram @ gauge
            info = analyse_gram(gram, rss, n_rows, names_fit)
            scores.sums = scores.sums @ gauge
            variation.sums = gauge.T @ variation.sums
            floor, bread, meat = info.covariance, None, None
            if meat_full is not None:
                meat = gauge.T @ meat_full @ gauge
                floor, bread = _design_floor(info.covariance, info.sigma**2, gram, meat)
            hac = widened_covariance(floor, info.sigma**2, gram, scores, variation, units=units, bread=bread, meat=meat)
            if run.get("gauge") == "det":  # W and m reported at det W = 1: that scale is estimated too
                gauge = determinant_jacobian(w, names, 1.0, m) @ gauge
            finite = np.isfinite(np.diag(info.covariance))
            cov = gauge @ np.where(np.isfinite(hac.covariance), hac.covariance, 0.0) @ gauge.T
            bad = np.any(np.abs(gauge[:, ~finite]) > 1e-12, axis=1)
            cov[bad, :] = np.inf
            cov[:, bad] = np.inf
            return names, info, cov, hac, gauge, comp_var
        info = analyse_gram(full_gram, rss, n_rows, names)
        if axis is None:
            floor, bread = info.covariance, None
            if meat_full is not None:
                floor, bread = _design_floor(info.covariance, info.sigma**2, full_gram, meat_full)
            hac = widened_covariance(
                floor, info.sigma**2, full_gram, scores, variation, units=units, bread=bread, meat=meat_full
            )
            return names, info, hac.covariance, hac, gauge, comp_var
        # Posterior covariance with the anchor's prior on W·n; identifiability stays the data's.
        # The noise's own spread of B·n shows as information along the anchored directions: remove
        # it (Schur complement on those directions), then the anchor's prior is all that is known there.
        ax = np.asarray(axis)
        gram = full_gram / info.sigma**2
        t_bar = float(np.average(problem.b @ ax, weights=fit_weights))
        w_inv = np.linalg.inv(w)
        vdir = np.zeros((len(names), 3))
        for k in range(3):
            vdir[3 * k : 3 * k + 3, k] = ax  # δW = e_k·nᵀ
            vdir[9:12, k] = w_inv[:, k] * (t_bar - float(ax @ h))  # the offset that keeps W·(B − h)
        gv = gram @ vdir
        gram = gram - gv @ np.linalg.pinv(vdir.T @ gv) @ gv.T
        prior = np.zeros_like(gram)
        prior[:9, :9] = _anchor_precision(w, ax)
        post = analyse_gram(gram + prior, float(n_rows - len(names)), n_rows, names)
        # The scores in the same units, their part along the anchored directions removed as the
        # information's was (the noise's own spread of B·n is not information, nor its correlation).
        keep = np.eye(len(names)) - vdir @ np.linalg.pinv(vdir.T @ gv) @ gv.T
        scores.sums = scores.sums @ keep / info.sigma**2
        variation.sums = keep.T @ variation.sums / info.sigma**2
        floor, bread, meat = post.covariance, None, None
        if meat_full is not None:  # the scores' covariance in the same units, projected as they are
            meat = keep.T @ meat_full @ keep / info.sigma**4
            floor, bread = _design_floor(post.covariance, post.sigma**2, gram, meat)
        hac = widened_covariance(floor, post.sigma**2, gram, scores, variation, units=units, bread=bread, meat=meat)
        return names, info, hac.covariance, hac, gauge, comp_var
