"""The physical region: which corrections ``B_cal = W·(B_raw − h)`` can be real.

No calibration outside this region is ever written (``calibrate``, ``batch``,
``live``) or applied (``apply``, ``report``, :meth:`Calibration.apply`); an
estimate that ends outside it is *refused*, with the reason. The region is
deliberately wide — it only excludes what no working sensor on a vehicle
produces — so that a refusal always means the data or the manoeuvre could not
support the answer, never that an unusual but real sensor was rejected:

* ``W`` finite, with positive determinant (a negative one mirrors an axis:
  a sign or wiring error in the data, not a calibration);
* every singular value of ``W`` in ``[0.1, 10]`` (with the reference in the
  data's unit ``W`` is dimensionless and near 1; the same range as the
  readings-to-reference magnitude check on input);
* ``W`` no more anisotropic than 3 : 1 (largest over smallest singular value:
  a fluxgate's axes and a vehicle's soft iron differ by percent, not by
  factors — even with a magnet 1 cm from the sensor, BROAD trial 32's vector
  fit against the optical attitude is 1.03 : 1 — while a "scale" of 0.02 on
  one axis is a run-away along a direction the manoeuvre does not determine);
* ``|h|`` at most 5 × the reference field (hard iron larger than that
  saturates any vehicle magnetometer's range long before).

``docs/conventions.md`` documents the same numbers.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["SINGULAR_RANGE", "MAX_ANISOTROPY", "MAX_OFFSET_FIELDS", "inside", "region_problems"]

#: Accepted range of the singular values of W (dimensionless).
SINGULAR_RANGE = (0.1, 10.0)
#: Largest accepted ratio of W's largest to smallest singular value.
MAX_ANISOTROPY = 3.0
#: Largest accepted |h| in units of the reference total field.
MAX_OFFSET_FIELDS = 5.0


def inside(matrix: NDArray[np.float64], offset: NDArray[np.float64], field_total: float) -> bool:
    """Whether ``(W, h)`` is inside the region (the test of :func:`region_problems`, without words).

    Cheap enough for every trial step of an optimiser (one 3×3 SVD).
    """
    if not (np.all(np.isfinite(matrix)) and np.all(np.isfinite(offset))):
        return False
    sv = np.linalg.svd(matrix, compute_uv=False)
    lo, hi = SINGULAR_RANGE
    return bool(
        np.linalg.det(matrix) > 0
        and lo <= sv[-1]
        and sv[0] <= hi
        and sv[0] <= MAX_ANISOTROPY * sv[-1]
        and np.linalg.norm(offset) <= MAX_OFFSET_FIELDS * field_total
    )


def region_problems(matrix: ArrayLike, offset: ArrayLike, field_total: float | None, units: str = "nT") -> list[str]:
    """Why ``(W, h)`` is outside the physical region (empty list: inside).

    Parameters
    ----------
    matrix : array_like, shape (3, 3)
        ``W`` (dimensionless when the reference is in the data's unit).
    offset : array_like, shape (3,)
        ``h`` (``units``).
    field_total : float or None
        Reference total field (``units``); ``None`` skips the offset bound.
    units : str
        For the messages.

    Returns
    -------
    list of str
        Plain-language reasons, one per violated condition.
    """
    w = np.asarray(matrix, dtype=float)
    h = np.asarray(offset, dtype=float)
    if w.shape != (3, 3) or h.shape != (3,):
        return ["the matrix must be 3×3 and the offset of length 3"]
    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(h))):
        return ["the matrix or the offset holds NaN or inf"]
    problems = []
    sv = np.linalg.svd(w, compute_uv=False)
    det = float(np.linalg.det(w))
    if det <= 0 or sv[-1] <= 0:
        problems.append(
            "the matrix is singular or mirrors an axis (det W ≤ 0): no sensor does that — check the sign and "
            "order of the x, y, z columns"
        )
    lo, hi = SINGULAR_RANGE
    if sv[0] > hi or sv[-1] < lo:
        problems.append(
            f"the matrix scales some direction by {sv[-1]:.3g}–{sv[0]:.3g}, outside the physical {lo:g}–{hi:g} "
            "(data and reference in different units, or a run-away along an undetermined direction)"
        )
    elif sv[-1] > 0 and sv[0] / sv[-1] > MAX_ANISOTROPY:
        problems.append(
            f"the matrix is {sv[0] / sv[-1]:.3g} : 1 anisotropic (physical: at most {MAX_ANISOTROPY:g} : 1): one "
            "direction was scaled away — the manoeuvre does not determine it"
        )
    if field_total is not None and math.isfinite(field_total) and field_total > 0:
        size = float(np.linalg.norm(h))
        if size > MAX_OFFSET_FIELDS * field_total:
            problems.append(
                f"the offset |h| = {size:.4g} {units} is {size / field_total:.3g} × the field (physical: at most "
                f"{MAX_OFFSET_FIELDS:g} ×): a run-away, not hard iron"
            )
    return problems
