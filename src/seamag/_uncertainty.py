"""What the calibration's uncertainty means for corrected data at other attitudes.

The parameter covariance (``Calibration.uncertainty["covariance"]``) is
propagated, to first order, to the corrected total field ``F = |W(B − h)|`` and
to the corrected components, for field directions the manoeuvre did or did not
visit. Two views:

* :func:`attitude_uncertainty` — over a range of attitudes the user names
  (survey pitch and roll, all headings) at a site's field vector;
* :func:`coverage_gap_profile` — against the angular distance of a field
  direction from the directions the calibration data covered ("the error to
  expect per degree of tilt outside the calibrated attitude range").

In scalar mode the corrected frame is ``Qᵀ`` times the body frame, with ``Q``
the unobservable rotation of eq. (11) (a few degrees at most for the paper's
error sizes); directions are taken in the corrected frame, which is exact for
the total field's uncertainty up to that rotation of the attitude grid.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._attitude import ned_to_body
from ._calibration import Calibration
from ._model import PARAM_NAMES, UPPER
from ._units import nt_per_unit
from .errors import SeamagError

__all__ = [  # bootstrap: seamag._bootstrap
    "REFERENCE_STD_NT",
    "attitude_uncertainty",
    "corrected_std",
    "coverage_gap_profile",
    "fibonacci_sphere",
    "with_reference_uncertainty",
]

#: Default 1σ of the reference total field (nT): the IGRF's own error against quiet-time ground data
#: (Beggan et al. 2022: standard deviations 144, 136 and 293 nT in X, Y, Z) together with the crustal
#: field, which at sea is typically ±100–300 nT (docs/reference_field.md, "How far to trust the
#: reference"). A constant ``reference=F`` gets the same unless its own σ is given.
REFERENCE_STD_NT = 200.0
#: Typical total field (nT) that turns the default into a fraction for data in raw units (counts, V).
TYPICAL_FIELD_NT = 50_000.0


def with_reference_uncertainty(cal: Calibration, std: float | None = None) -> Calibration:
    """The calibration with the reference's own uncertainty recorded, apart from the parameter covariance.

    A reference total field wrong by ``σ_F`` makes the overall gain wrong by ``σ_F/F`` whatever the
    manoeuvre; the parameter covariance cannot show it (it is conditional on the reference). It is
    kept apart so that the attitude-dependent survey prediction (:func:`attitude_uncertainty`) is
    not swamped by a common gain, and a caller that wants one survey error combines the two.

    Parameters
    ----------
    cal : Calibration
        A calibration whose ``reference`` record has ``total`` (a given or IGRF reference).
    std : float, optional
        1σ of the reference total field, the data's unit (0 allowed: a measured reference taken as
        exact). Default :data:`REFERENCE_STD_NT` converted to the data's unit (for a raw unit,
        :data:`REFERENCE_STD_NT` / :data:`TYPICAL_FIELD_NT` of the field).

    Returns
    -------
    Calibration
        ``reference["std"]`` (units) and ``reference["std_source"]``; ``uncertainty`` gains
        ``scale_std_reference`` (σ_F/F, dimensionless), ``absolute_std`` (the total-field error that
        gain gives at the reference, units) and ``conditional_on``. Unchanged when the reference
        was estimated (no absolute scale is calibrated) or has no total.
    """
    total = cal.reference.get("total")
    if cal.reference.get("kind") == "estimated" or total is None or not float(total) > 0:
        return cal
    total = float(total)
    if std is None:
        try:
            sigma = REFERENCE_STD_NT / nt_per_unit(cal.units)
        except SeamagError:
            sigma = REFERENCE_STD_NT / TYPICAL_FIELD_NT * total
        source = f"default: IGRF model error and crustal field, {REFERENCE_STD_NT:g} nT (docs/reference_field.md)"
    else:
        sigma = float(std)
        if not (np.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"reference std: {std!r} must be a finite number ≥ 0 (data units)")
        source = "given"
    vector = str(cal.reference.get("kind", "")).startswith("vector")
    uncertainty = {
        **cal.uncertainty,
        "scale_std_reference": sigma / total,
        "absolute_std": sigma,
        "conditional_on": (
            f"the reference {'field vector' if vector else 'total field'} (F = {total:.6g} {cal.units}) taken as "
            f"exact; its own 1σ ({sigma:.3g} {cal.units}, σ_F/F = {sigma / total:.2g}) is a common gain error, "
            "given apart as scale_std_reference"
        ),
    }
    return cal.with_updates(reference={**cal.reference, "std": sigma, "std_source": source}, uncertainty=uncertainty)


#: Angular-distance bins (degrees) of :func:`coverage_gap_profile`.
GAP_BINS = (0.0, 2.0, 5.0, 10.0, 20.0, 45.0, 90.0, 180.0)


def fibonacci_sphere(n: int) -> NDArray[np.float64]:
    """``n`` nearly uniform unit vectors (Fibonacci lattice), shape (n, 3)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5**0.5) * i
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _covariance(cal: Calibration) -> tuple[list[str], NDArray[np.float64]]:
    names = cal.uncertainty.get("parameters")
    cov = cal.uncertainty.get("covariance")
    if not names or cov is None:
        raise ValueError("the calibration carries no parameter covariance")
    c = np.array([[np.inf if v is None else v for v in row] for row in cov], dtype=float)
    return list(names), c


def _gradients(cal: Calibration, v_cal: NDArray[np.float64], names: list[str]):
    """∂F/∂θ (m, k) and ∂v/∂θ (m, 3, k) at corrected vectors ``v_cal`` (data units)."""
    w = cal.matrix
    d = np.linalg.solve(w, v_cal.T).T  # B − h
    f = np.linalg.norm(v_cal, axis=1)
    u = v_cal / f[:, None]
    m = v_cal.shape[0]
    dv = np.zeros((m, 3, len(names)))
    for k, name in enumerate(names):
        if name.startswith("h_"):
            j = "xyz".index(name[-1])
            dv[:, :, k] = -w[:, j]
        elif name.startswith("W_"):  # vector mode: any entry of W
            row, col = "xyz".index(name[2]), "xyz".index(name[3])
            dv[:, row, k] = d[:, col]
        elif name not in PARAM_NAMES:  # e.g. the estimated field vector: not a correction parameter
            continue
        else:
            idx = PARAM_NAMES.index(name)
            row, col = UPPER[0][idx], UPPER[1][idx]
            dv[:, row, k] = d[:, col]
    df = np.einsum("mi,mik->mk", u, dv)
    return df, dv


def _std(g: NDArray[np.float64], cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """sqrt(gᵀΣg) per row; inf where an undetermined parameter enters."""
    finite = np.isfinite(np.diag(cov))
    c = np.where(np.isfinite(cov), cov, 0.0)
    var = np.sum((g @ c) * g, axis=-1)
    bad = np.any(np.abs(g[..., ~finite]) > 1e-12, axis=-1) if (~finite).any() else np.zeros(var.shape, bool)
    out = np.sqrt(np.clip(var, 0.0, None))
    return np.where(bad, np.inf, out)


def corrected_std(
    cal: Calibration, v_cal: ArrayLike, rotation: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """1σ of the corrected total field and components at corrected vectors ``v_cal`` (one per sample).

    The same first-order propagation of the parameter covariance as :func:`attitude_uncertainty`, at
    the samples themselves (``seamag anomaly``). ``rotation`` (n, 3, 3), e.g. ``C_nb``, expresses the
    components in another frame (NED); default the corrected frame. Returns ``(total (n,), components
    (n, 3))``, data units; inf where an undetermined parameter enters.
    """
    names, cov = _covariance(cal)
    df, dv = _gradients(cal, np.atleast_2d(np.asarray(v_cal, dtype=float)), names)
    if rotation is not None:
        dv = np.einsum("mij,mjk->mik", np.asarray(rotation, dtype=float), dv)
    return _std(df, cov), np.stack([_std(dv[:, j, :], cov) for j in range(3)], axis=1)


def attitude_uncertainty(
    cal: Calibration,
    field_ned: ArrayLike,
    *,
    pitch_deg: float = 10.0,
    roll_deg: float = 10.0,
    n_headings: int = 36,
    n_tilts: int = 5,
) -> dict:
    """1σ uncertainty of corrected data over survey attitudes.

    Parameters
    ----------
    cal : Calibration
        With ``uncertainty["covariance"]`` (any seamag calibration).
    field_ned : array_like, shape (3,)
        Earth field at the survey site, NED, in the calibration's units.
    pitch_deg, roll_deg : float
        Survey attitudes span pitch in ``[−pitch, pitch]`` and roll in
        ``[−roll, roll]`` (degrees), every heading.
    n_headings, n_tilts : int
        Grid density.

    Returns
    -------
    dict
        ``total_std_max`` and ``total_std_rms`` (units), ``component_std_max``
        (3,), the grid ranges, and ``note``.
    """
    names, cov = _covariance(cal)
    hd = np.linspace(0.0, 360.0, n_headings, endpoint=False)
    pt = np.linspace(-pitch_deg, pitch_deg, n_tilts)
    rl = np.linspace(-roll_deg, roll_deg, n_tilts)
    hh, pp, rr = (a.ravel() for a in np.meshgrid(hd, pt, rl, indexing="ij"))
    v = ned_to_body(np.asarray(field_ned, dtype=float), rr, pp, hh)
    df, dv = _gradients(cal, v, names)
    s_f = _std(df, cov)
    s_c = np.stack([_std(dv[:, j, :], cov) for j in range(3)], axis=1)
    return {
        "pitch_deg": float(pitch_deg),
        "roll_deg": float(roll_deg),
        "total_std_max": float(np.max(s_f)),
        "total_std_rms": float(np.sqrt(np.mean(s_f**2))),
        "component_std_max": np.max(s_c, axis=0).tolist(),
        "note": "first-order propagation of the parameter covariance; directions in the corrected frame",
    }


def coverage_gap_profile(cal: Calibration, b_raw: ArrayLike, *, n_directions: int = 1000) -> dict:
    """Total-field uncertainty against distance from the directions the data covered.

    Parameters
    ----------
    cal : Calibration
    b_raw : array_like, shape (n, 3)
        The calibration data (raw readings).
    n_directions : int
        Test directions on the sphere.

    Returns
    -------
    dict
        ``bins_deg`` (edges), ``total_std`` (median 1σ per bin, units; None
        for empty bins), ``covered_std`` (within 2°), ``per_degree`` (growth of
        the 1σ error per degree of gap over the first 20° outside the covered
        directions, units/°), ``max_gap_deg`` and a plain-language ``summary``.
    """
    names, cov = _covariance(cal)
    b = np.asarray(b_raw, dtype=float)
    step = max(1, b.shape[0] // 1500)  # 1500 evenly spaced samples resolve the coverage to ~1°
    seen = cal.apply(b[::step])
    norms = np.linalg.norm(seen, axis=1, keepdims=True)
    magnitude = float(np.mean(norms))
    seen /= norms
    dirs = fibonacci_sphere(n_directions)
    # Angle to the nearest covered direction: the largest cosine against ≤ 1500 unit vectors, by
    # a (1000, ≤ 1500) product (2 ms; a k-d tree's scipy.spatial import costs 0.3 s), read as a
    # chord (√(2 − 2 cos)) so that small angles keep their digits.
    cosine = np.max(dirs @ seen.T, axis=1)
    chord = np.sqrt(np.clip(2.0 - 2.0 * cosine, 0.0, 4.0))
    gap = np.degrees(2.0 * np.arcsin(np.clip(chord / 2.0, 0.0, 1.0)))
    df, _ = _gradients(cal, dirs * magnitude, names)
    s_f = _std(df, cov)
    per_bin = []
    for lo, hi in zip(GAP_BINS[:-1], GAP_BINS[1:]):
        sel = (gap >= lo) & (gap < hi)
        per_bin.append(float(np.median(s_f[sel])) if sel.any() else None)
    covered = per_bin[0]
    near = (gap > 2.0) & (gap <= 20.0) & np.isfinite(s_f)
    per_degree = None
    if near.sum() >= 5 and covered is not None and np.isfinite(covered):
        per_degree = float(np.polyfit(gap[near], s_f[near], 1)[0])
    u = cal.units
    if per_degree is None:
        summary = "the calibration data cover every direction: no extrapolation to other attitudes"
    elif not np.all(np.isfinite(s_f)):
        summary = (
            f"within the manoeuvre's attitudes the corrected total field is good to ±{covered:.2g} {u} "
            "(1σ); outside them it is undetermined"
        )
    else:
        at = {d: per_bin[i] for i, d in enumerate(GAP_BINS[1:])}
        summary = (
            f"within the manoeuvre's attitudes the corrected total field is good to ±{covered:.2g} {u} "
            f"(1σ); 10–20° outside them ±{at[20.0]:.2g} {u}, 20–45° outside ±{at[45.0]:.2g} {u} "
            f"(about {per_degree:.2g} {u} more per degree of tilt beyond the calibrated range)"
            if at[20.0] is not None and at[45.0] is not None
            else f"±{covered:.2g} {u} within the covered attitudes, about {per_degree:.2g} {u} more "
            "per degree beyond them"
        )
    return {
        "bins_deg": list(GAP_BINS),
        "total_std": per_bin,
        "covered_std": covered,
        "per_degree": per_degree,
        "max_gap_deg": float(np.max(gap)),
        "summary": summary,
    }
