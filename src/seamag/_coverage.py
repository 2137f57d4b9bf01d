"""Which directions of the field, in the sensor frame, a record visits: the one coverage cell.

The sphere of directions is cut into 72 equal-area cells: 6 bands of equal height in
``u_z = z/|B|`` (the sine of the elevation toward the sensor's +z, down; edges ``−1..1`` in
steps of 1/3) times 12 sectors of 30° in azimuth ``atan2(u_y, u_x)``, numbered from −180°.
Cell ``k`` is band ``k // 12`` (from ``u_z = −1``) and sector ``k % 12``, so
``counts.reshape(6, 12)`` is already the map the report draws (rows from elevation −90° up,
columns from azimuth −180°). The live acquisition's stop rule, the report's coverage map and
its per-cell residual, the holdout's ``coverage_train`` / ``test_covered`` and the coverage
weights of a fit (:func:`coverage_weights`, ``weights="coverage"``) all call :func:`cell_of`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._declared import BANDS, MAX_WEIGHT, N_CELLS, SECTORS, WEIGHTINGS
from .errors import UsageError

__all__ = [
    "balanced_rows",
    "BANDS",
    "SECTORS",
    "N_CELLS",
    "AZ_EDGES_DEG",
    "SIN_EL_EDGES",
    "MAX_WEIGHT",
    "WEIGHTINGS",
    "cell_of",
    "DirectionCoverage",
    "Weighting",
    "coverage_weights",
    "effective_samples",
    "with_weighting",
]

#: Azimuth edges of the sectors, degrees, in the sensor x–y plane (the first sector starts at −180°).
AZ_EDGES_DEG = np.linspace(-180.0, 180.0, SECTORS + 1)
#: ``sin(elevation)`` edges of the bands: every cell covers 1/72 of the sphere.
SIN_EL_EDGES = np.linspace(-1.0, 1.0, BANDS + 1)


def cell_of(v: ArrayLike) -> NDArray[np.intp]:
    """Coverage cell of each vector's direction.

    Parameters
    ----------
    v : array_like, shape (n, 3) or (3,)
        Vectors in the sensor frame (any unit; only the direction counts).

    Returns
    -------
    ndarray of intp, shape (n,)
        ``band * 12 + sector`` in ``0..71``: band ``floor((u_z + 1)·3)`` and sector
        ``floor((atan2(u_y, u_x) + 180°) / 30°)``, each clipped to its range (an azimuth of
        exactly +180° joins the last sector). A zero vector goes to the equator's band
        (``u_z = 0``) at azimuth 0°; non-finite rows get a cell too, so drop them first.

    Examples
    --------
    >>> cell_of([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1], [-1, 0, 0]]).tolist()
    [42, 45, 66, 6, 47]
    """
    a = np.asarray(v, dtype=float).reshape(-1, 3)
    norm = np.linalg.norm(a, axis=1)
    uz = np.divide(a[:, 2], norm, out=np.zeros_like(norm), where=norm > 0)
    band = np.clip(np.floor((uz + 1.0) * (BANDS / 2.0)).astype(np.intp), 0, BANDS - 1)
    az = np.arctan2(a[:, 1], a[:, 0]) + np.pi
    sector = np.clip(np.floor(az * (SECTORS / (2.0 * np.pi))).astype(np.intp), 0, SECTORS - 1)
    return band * SECTORS + sector


def balanced_rows(v: ArrayLike, size: int) -> NDArray[np.intp]:
    """Rows of ``v`` that cover its field directions evenly: at most an equal share per :func:`cell_of` cell.

    The largest share ``q`` with ``Σ_cells min(count, q) ≤ size`` is taken from every cell, evenly
    spaced within the cell's rows (all of a cell that holds fewer), so a record that spent most of
    its time in a few directions gives the subset each direction it visited at least once; the
    rows are returned in record order.

    Parameters
    ----------
    v : array_like, shape (n, 3)
        Field vectors in the sensor frame (only their directions count).
    size : int
        Most rows wanted (all ``n`` when ``n ≤ size``).

    Returns
    -------
    ndarray of intp, shape (m,)
        Ascending row indices, ``m ≤ size``.

    Examples
    --------
    >>> v = [[1, 0, 0]] * 8 + [[0, 0, 1], [0, 0, -1]]
    >>> balanced_rows(v, 4).tolist()
    [0, 7, 8, 9]
    """
    cells = cell_of(v)
    n = cells.size
    if n <= size:
        return np.arange(n, dtype=np.intp)
    counts = np.bincount(cells, minlength=N_CELLS)
    # the largest equal share that fits: Σ min(count, q) is non-decreasing in q
    lo, hi = 0, int(counts.max())
    while lo < hi:
        q = (lo + hi + 1) // 2
        if int(np.minimum(counts, q).sum()) <= size:
            lo = q
        else:
            hi = q - 1
    share = max(lo, 1)
    order = np.argsort(cells, kind="stable")  # rows grouped by cell, in record order within each
    ends = np.cumsum(counts)
    picked = []
    for cell in np.flatnonzero(counts):
        rows = order[ends[cell] - counts[cell] : ends[cell]]
        take = min(int(counts[cell]), share)
        picked.append(rows[np.linspace(0, rows.size - 1, take).round().astype(np.intp)])
    return np.sort(np.concatenate(picked))


class DirectionCoverage:
    """Counts of the field directions a manoeuvre has visited, per cell of :func:`cell_of`.

    A level spin fills two or three bands; a full tumble fills all cells.

    Examples
    --------
    >>> cov = DirectionCoverage()
    >>> cov.add([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1], [2, 0, 0]])
    >>> cov.cells_hit, round(cov.fraction, 4)
    (4, 0.0556)
    """

    BANDS = BANDS
    SECTORS = SECTORS

    def __init__(self) -> None:
        self.counts = np.zeros(N_CELLS, dtype=np.int64)

    @property
    def n_cells(self) -> int:
        """Number of cells (72)."""
        return self.counts.size

    @staticmethod
    def cell_of(v: ArrayLike) -> NDArray[np.intp]:
        """Cell index of each vector (:func:`cell_of`)."""
        return cell_of(v)

    def add(self, v: ArrayLike) -> None:
        """Count vectors ``v`` (n, 3) (directions; their length does not matter; non-finite rows skipped)."""
        a = np.asarray(v, dtype=float).reshape(-1, 3)
        a = a[np.all(np.isfinite(a), axis=1)]
        self.counts += np.bincount(cell_of(a), minlength=self.counts.size)

    @property
    def cells_hit(self) -> int:
        """Cells with at least one sample."""
        return int(np.count_nonzero(self.counts))

    @property
    def fraction(self) -> float:
        """Fraction of the sphere's cells visited, 0..1."""
        return self.cells_hit / self.counts.size


# --- coverage weights ------------------------------------------------------------------------


def effective_samples(weights: ArrayLike) -> float:
    """Kish's effective number of samples of a weighted fit, ``(Σw)²/Σw²``.

    ``n`` for equal weights; a fit whose weight sits on ``m`` of the samples is worth about ``m``.
    Its σ scale as ``1/√n_eff`` where an unweighted fit's scale as ``1/√n``.

    Examples
    --------
    >>> effective_samples([1, 1, 1, 1]), effective_samples([2, 2, 0, 0])
    (4.0, 2.0)
    """
    w = np.asarray(weights, dtype=float)
    total_sq = float(np.dot(w, w))
    return float(w.sum() ** 2 / total_sq) if total_sq > 0 else 0.0


@dataclass(frozen=True)
class Weighting:
    """The sample weights of a fit and what they cost: recorded in the calibration (:func:`with_weighting`).

    Attributes
    ----------
    kind : str
        ``"coverage"`` (:func:`coverage_weights`) or ``"given"`` (an array from the caller).
    weights : ndarray, shape (n,)
        One weight per sample; coverage weights have mean 1.
    n_effective : float
        ``(Σw)²/Σw²`` (:func:`effective_samples`): the samples the fit is worth.
    cells_visited : int or None
        Coverage cells (of :data:`N_CELLS`) holding at least one sample.
    capped : int
        Samples held at :attr:`max_weight` (those of cells visited by few samples).
    max_weight : float or None
        The cap, in units of the mean weight.
    centre : ndarray, shape (3,), or None
        The point the directions were taken about (data units), where the caller gave one.
    """

    kind: str
    weights: NDArray[np.float64]
    n_effective: float
    cells_visited: int | None = None
    capped: int = 0
    max_weight: float | None = None
    centre: NDArray[np.float64] | None = None

    @classmethod
    def given(cls, weights: ArrayLike) -> Weighting:
        """The record of weights the caller chose (checked by the estimator)."""
        w = np.asarray(weights, dtype=float)
        return cls("given", w, effective_samples(w))

    def record(self) -> dict:
        """The calibration's ``fit["weights"]`` block (plain types)."""
        out: dict = {"kind": self.kind, "n_samples": int(self.weights.size), "n_effective": self.n_effective}
        if self.kind == "coverage":
            out.update(
                cells=N_CELLS,
                cells_visited=self.cells_visited,
                max_weight=self.max_weight,
                capped_samples=self.capped,
                rule="1/count of the sample's field-direction cell (seamag._coverage.cell_of), mean 1, capped",
            )
            if self.centre is not None:
                out["centre"] = [float(v) for v in self.centre]
        return out

    def words(self) -> str:
        """One line for the calibration's warnings (the terminal and the report print it)."""
        worth = (
            f"the fit is worth n_eff = {self.n_effective:.0f} of {self.weights.size} samples ((Σw)²/Σw²), "
            "which its σ (the weighted sandwich) count"
        )
        if self.kind != "coverage":
            return f"weights: given per sample; {worth}"
        held = f"; {self.capped} samples held at {self.max_weight:g}× the mean weight" if self.capped else ""
        return (
            f"weights: coverage — each sample weighted 1/count of its field-direction cell "
            f"({self.cells_visited} of {N_CELLS} cells visited{held}): {worth}"
        )


def coverage_weights(v: ArrayLike, *, centre: ArrayLike | None = None, max_weight: float = MAX_WEIGHT) -> Weighting:
    """Weights that give every visited direction cell the same share of a fit (at most ``max_weight`` each).

    A cruise-dominated record (most samples on one heading) makes an unweighted fit match that
    heading best and the others worse, wherever the model is not exact; weighting each sample by
    ``1/count`` of its :func:`cell_of` cell gives every visited direction the same say. The price
    is a fit worth fewer samples (:func:`effective_samples`), so larger σ (docs/robustness.md).

    Parameters
    ----------
    v : array_like, shape (n, 3)
        Vectors whose direction is binned, in the sensor frame (readings, any unit).
    centre : array_like, shape (3,), optional
        Point the directions are taken about (data units): the readings' centre (the hard-iron
        offset, e.g. a sphere fit's centre), so that ``v − centre`` points along the field.
        Default: the origin.
    max_weight : float
        Cap on one sample's weight, in units of the mean weight (≥ 1; 1 gives equal weights, ``inf``
        none: MAGFit's weights).

    Returns
    -------
    Weighting
        ``weights`` of mean 1: ``min(s/count, max_weight)``, with ``s`` the one scale that keeps
        the mean at 1 (without the cap ``s = n/K`` over ``K`` visited cells, ArduPilot MAGFit's
        ``mean_bin_size / count``); equivalently, a cell counts as at least ``s/max_weight`` samples.

    Raises
    ------
    UsageError
        ``max_weight`` below 1 (or nan); ``v`` not (n, 3).

    Examples
    --------
    Six samples along x, one along y, one along z: three cells, each a third of the fit.

    >>> w = coverage_weights([[1, 0, 0]] * 6 + [[0, 1, 0], [0, 0, 1]])
    >>> w.weights.round(3).tolist(), w.cells_visited, round(w.n_effective, 2)
    ([0.444, 0.444, 0.444, 0.444, 0.444, 0.444, 2.667, 2.667], 3, 4.15)
    >>> coverage_weights([[1, 0, 0]] * 6 + [[0, 1, 0], [0, 0, 1]], max_weight=2).weights.round(3).tolist()
    [0.667, 0.667, 0.667, 0.667, 0.667, 0.667, 2.0, 2.0]
    """
    if not max_weight >= 1.0:  # nan too
        raise UsageError(f"max_weight: need a number ≥ 1 (the mean weight; inf: no cap), got {max_weight!r}")
    a = np.asarray(v, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] == 0:
        raise UsageError(f"weights: coverage weights need (n, 3) readings, got shape {a.shape}", setting="weights")
    c = None if centre is None else np.asarray(centre, dtype=float).reshape(3)
    cells = cell_of(a if c is None else a - c)
    counts = np.bincount(cells, minlength=N_CELLS)
    raw = 1.0 / counts[cells]
    n = raw.size
    # Water-filling: the k largest held at the cap, the rest scaled by s_k = (n − k·cap) / (their sum);
    # k is the first count whose largest uncapped weight stays under the cap (a cell is never split).
    desc = np.sort(raw)[::-1]
    rest = desc.sum() - np.concatenate([[0.0], np.cumsum(desc)[:-1]])
    k_all = np.arange(n)
    scale = (n - k_all * max_weight) / rest if np.isfinite(max_weight) else np.full(n, n / rest[0])
    ok = (scale * desc <= max_weight * (1.0 + 1e-12)) & (scale > 0)
    k = int(np.argmax(ok)) if ok.any() else 0
    w = np.minimum(scale[k] * raw, max_weight)
    return Weighting(
        "coverage",
        w,
        effective_samples(w),
        cells_visited=int(np.count_nonzero(counts)),
        capped=int(np.count_nonzero(w >= max_weight * (1.0 - 1e-12))) if k else 0,
        max_weight=float(max_weight),
        centre=c,
    )


def with_weighting(cal, weighting: Weighting | None):
    """``cal`` recording the weights its fit used: ``provenance["settings"]["weights"]`` and ``fit["weights"]``.

    Coverage weights also add their one line (:meth:`Weighting.words`) to ``cal.warnings``, which the
    terminal summary and the report print; the caller's own weights are recorded without it.

    Parameters
    ----------
    cal : Calibration
    weighting : Weighting or None
        None: ``cal`` unchanged (an unweighted fit).

    Returns
    -------
    Calibration
    """
    if weighting is None:
        return cal
    prov = dict(cal.provenance or {})
    prov["settings"] = {**(prov.get("settings") or {}), "weights": weighting.kind}
    return cal.with_updates(
        provenance=prov,
        fit={**(cal.fit or {}), "weights": weighting.record()},
        warnings=(*cal.warnings, weighting.words()) if weighting.kind == "coverage" else cal.warnings,
    )
