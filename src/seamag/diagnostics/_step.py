"""A change of the hard iron within the record (a magnet attached or removed), found and located.

A step Δh of the readings at time τ moves the total-field residual by u_tᵀ·W·Δh after τ (u the
unit corrected vector), so the residual is regressed on u_t·1[t ≥ τ] (3 regressors), after the
intercept and u_t itself (what the fit's own offset already spans). Suffix sums make every
candidate τ an O(1) 3×3 solve: O(n) for the whole scan, not one regression per candidate.
"""

from __future__ import annotations

import math

import numpy as np

from .._distributions import f_sf
from ._findings import Finding, format_number

__all__ = ["hard_iron_step"]

#: Candidate change points on the first pass, between 5 % and 95 % of the record.
N_CANDIDATES = 100
TRIM = 0.05


def _suffix(a: np.ndarray) -> np.ndarray:
    """Sums from each row to the end: s[i] = Σ_{j ≥ i} a[j] (one extra zero row at the end)."""
    out = np.zeros((len(a) + 1, a.shape[1]))
    np.cumsum(a[::-1], axis=0, out=out[-2::-1])
    return out


_IU = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]


def hard_iron_step(
    r: np.ndarray,
    u: np.ndarray,
    matrix: np.ndarray,
    t: np.ndarray | None,
    n_parameters: int,
    units: str,
    *,
    samples: np.ndarray | None = None,
) -> Finding | None:
    """Scan for one change of the hard iron and F-test the best.

    Parameters
    ----------
    r : numpy.ndarray, shape (n,)
        The residual in time order, data units.
    u : numpy.ndarray, shape (n, 3)
        Unit corrected vectors.
    matrix : numpy.ndarray, shape (3, 3)
        The correction W (the step is reported in the readings' frame, W⁻¹ of the fitted step).
    t : numpy.ndarray or None
        Time, seconds, non-decreasing (None: sample index).
    n_parameters : int
        The fit's parameter count.
    units : str
        The data's units.
    samples : numpy.ndarray of int, shape (n,), optional
        Each row's sample number in the fitted record (default 0 … n − 1): the step is named by it
        where the rows are a long record's evenly spaced subset or leave out non-finite samples.

    Returns
    -------
    Finding or None
        ``hard-iron-step`` with numbers ``sample`` (the first sample after the step), ``t_s`` (NaN
        without time), ``step_x/y/z`` (readings' frame, data units) and ``step_norm``; the p-value
        is Bonferroni-corrected over the 100 candidates (conservative: neighbouring candidates are
        strongly correlated).
        None under 60 samples.
    """
    n = len(r)
    if n < 60:
        return None
    z = np.column_stack([np.ones(n), u])
    zz = z.T @ z
    zz_inv = np.linalg.pinv(zz)
    rt = r - z @ (zz_inv @ (z.T @ r))  # residual after intercept and u
    rss0 = float(rt @ rt)
    sums = np.empty((n, 12))
    sums[:, 0:3] = u
    for k, (i, j) in enumerate(_IU):
        np.multiply(u[:, i], u[:, j], out=sums[:, 3 + k])
    np.multiply(u, rt[:, None], out=sums[:, 9:12])
    suffix = _suffix(sums)

    def parts(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = suffix[idx]
        s_uu = np.empty((len(idx), 3, 3))
        for k, (i, j) in enumerate(_IU):
            s_uu[:, i, j] = s_uu[:, j, i] = s[:, 3 + k]
        return s[:, 0:3], s_uu, s[:, 9:12]

    x = np.arange(n, dtype=float) if t is None else t
    lo, hi = x[0] + TRIM * (x[-1] - x[0]), x[-1] - TRIM * (x[-1] - x[0])
    grid = np.unique(np.searchsorted(x, np.linspace(lo, hi, N_CANDIDATES)))
    grid = grid[(grid > 0) & (grid < n)]
    if not len(grid):
        return None

    def ss_at(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s_u, s_uu, s_ur = parts(idx)
        xz = np.concatenate([s_u[:, :, None], s_uu], axis=2)  # (m, 3, 4): Xᵀ Z
        g = s_uu - xz @ zz_inv @ np.swapaxes(xz, 1, 2)
        g = g + 1e-12 * np.trace(g, axis1=1, axis2=2)[:, None, None] * np.eye(3)
        beta = np.linalg.solve(g, s_ur[:, :, None])[:, :, 0]
        return np.einsum("mi,mi->m", beta, s_ur), beta

    ss, _ = ss_at(grid)
    k = int(np.argmax(ss))
    near = np.arange(grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)] + 1)
    ss_near, beta_near = ss_at(near)
    j = int(np.argmax(ss_near))
    best, ss_best, beta = int(near[j]), float(ss_near[j]), beta_near[j]
    dfd = n - 4 - 3 - int(n_parameters)
    rss1 = rss0 - ss_best
    if dfd <= 0:
        return None
    f = (ss_best / 3) / (rss1 / dfd) if rss1 > 0 else math.inf
    p = min(1.0, float(f_sf(f, 3, dfd)) * len(grid)) if math.isfinite(f) else 0.0
    step = np.linalg.solve(np.asarray(matrix, dtype=float), beta)
    rms = math.sqrt(max(ss_best, 0.0) / n)
    sample = int(best if samples is None else samples[best])
    where = f"t = {format_number(x[best])} s (sample {sample})" if t is not None else f"sample {sample}"
    vec = ", ".join(format_number(v) for v in step)
    return Finding(
        code="hard-iron-step",
        message=(
            f"the hard iron changes at {where} by ({vec}) {units} (|Δh| {format_number(np.linalg.norm(step))} "
            f"{units}): {format_number(rms)} {units} RMS in the residual"
        ),
        cause="a magnet attached or removed, a payload switched on",
        remedy=(
            f"split the record at {f't = {format_number(x[best])} s' if t is not None else f'sample {sample}'}"
            " (--windows) and calibrate each part"
        ),
        rms=rms,
        p_value=p,
        numbers={
            "sample": sample,
            "t_s": float(x[best]) if t is not None else math.nan,
            "step_x": step[0],
            "step_y": step[1],
            "step_z": step[2],
            "step_norm": float(np.linalg.norm(step)),
            "f": f,
        },
    )
