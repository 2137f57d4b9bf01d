"""The input checks every estimator runs before it fits: readings, reference, weights, a fixed matrix.

One place for the input rules (each a one-line :class:`~seamag.errors.InputDataError` or
:class:`~seamag.errors.UsageError` naming the setting), shared by the scalar, vector and joint fits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputDataError, UsageError

#: Largest reading magnitude accepted (any unit: 1e12 nT is 10⁷ T; raw 32-bit counts are 2·10⁹): beyond it
#: squares and products overflow double precision long before anything physical.
MAX_READING = 1e15


#: Smallest number of samples accepted (the 9 unknowns plus a few degrees of freedom).
MIN_SAMPLES = 12


#: Below this many samples the fit is nearly saturated: accepted, with a warning.
FEW_SAMPLES = 30


#: Accepted range of median |B| / median reference: beyond it no physical scale (lm's 10× limit) fits.
RATIO_LIMITS = (0.1, 10.0)


#: Range of that ratio beyond which the calibration warns (a scale error or hard iron that large is rare).
RATIO_USUAL = (0.5, 2.0)


@dataclass(frozen=True)
class CheckedReadings:
    """Readings that passed :func:`validate_readings`, with what the checks measured of them (data units).

    The fit reuses these instead of passing over the record again: the readings' plane
    (:func:`~._roots.plane_of_moments`) and, once asked for, their median magnitude.

    Attributes
    ----------
    values : ndarray, shape (n, 3)
        The readings, as a float array (the caller's own array when it was one).
    mean : ndarray, shape (3,)
        Their mean.
    cov : ndarray, shape (3, 3)
        Their scatter about the mean over ``n`` (the population covariance).
    """

    values: NDArray[np.float64]
    mean: NDArray[np.float64]
    cov: NDArray[np.float64]
    _median: list = field(default_factory=list, repr=False, compare=False)
    _ratio: list = field(default_factory=list, repr=False, compare=False)

    @property
    def magnitude_median(self) -> float:
        """Median of ``|B|`` over the readings (data units), computed once on first use."""
        if not self._median:
            self._median.append(_median_magnitude(self.values))
        return self._median[0]

    def ratio_to(self, reference: NDArray[np.float64]) -> float:
        """Median ``|B|`` over the median of ``reference``; the last reference's ratio is kept (medians once)."""
        if not (self._ratio and self._ratio[0] is reference):
            self._ratio[:] = [reference, self.magnitude_median / median_of(reference)]
        return self._ratio[1]


def validate_readings(b: ArrayLike, *, name: str = "readings") -> NDArray[np.float64]:
    """Check ``b`` is a finite (n, 3) array with enough, non-degenerate samples."""
    return checked_readings(b, name=name).values


def checked_readings(b: ArrayLike, *, name: str = "readings") -> CheckedReadings:
    """:func:`validate_readings`, keeping what the checks measured (:class:`CheckedReadings`).

    The checks read the record a few times at memory speed and hold no copy of it: finiteness, the
    per-column extremes (the scale and the spread), and the mean and scatter in one pass over blocks.
    """
    try:
        arr = np.asarray(b, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputDataError(f"{name}: cannot be read as numbers ({exc})") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputDataError(f"{name}: expected an (n, 3) array of x, y, z readings, got shape {arr.shape}")
    if not np.isfinite(arr).all():  # the rows only when there are any (the common case costs 0.1 ms)
        bad = ~np.all(np.isfinite(arr), axis=1)
        rows = np.flatnonzero(bad)[:5] + 1
        raise InputDataError(
            f"{name}: {int(bad.sum())} rows hold NaN or inf (first rows {', '.join(map(str, rows))}); "
            "remove them before calibrating"
        )
    n = arr.shape[0]
    # Per column (a strided 1-D reduction each): an axis-0 reduction of an (n, 3) array, or |arr|
    # whole, costs 10x as much on a long record.
    lo = np.array([arr[:, k].min() for k in range(3)]) if n else np.zeros(3)
    hi = np.array([arr[:, k].max() for k in range(3)]) if n else np.zeros(3)
    scale = float(max(np.max(-lo), np.max(hi), 0.0))
    if scale > MAX_READING:
        big = np.flatnonzero(np.any(np.abs(arr) > MAX_READING, axis=1))
        raise InputDataError(
            f"{name}: {big.size} rows hold values beyond ±{MAX_READING:.0e} (first: row {big[0] + 1}, "
            f"{np.max(np.abs(arr[big[0]])):.3g}), larger than any field in any unit — their squares overflow; "
            "check the column's scale and units"
        )
    if n < MIN_SAMPLES:
        raise InputDataError(
            f"{name}: {n} samples are too few to estimate 9 parameters; "
            f"record at least {FEW_SAMPLES} (a full turn or more)"
        )
    spread = hi - lo
    if np.all(spread <= 1e-9 * max(scale, 1e-300)):
        raise InputDataError(f"{name}: the readings are constant: the vehicle did not turn; nothing to calibrate")
    mean, cov = _moments(arr)
    spread = np.sqrt(np.clip(np.linalg.eigvalsh(cov), 0.0, None))
    if spread[1] <= 1e-6 * spread[2]:
        raise InputDataError(
            f"{name}: all readings lie on one line in field space (only one direction varies), which a sensor "
            "turning in a constant field cannot give; check the x, y, z columns (one axis dead or two copies)"
        )
    return CheckedReadings(arr, mean, cov)


#: Rows per block of the long record's checks (:func:`_moments`, :func:`_median_magnitude`).
BLOCK = 1 << 16

#: Records up to this many rows have their mean and scatter computed on the whole array, as
#: :func:`~._roots.plane_of` does (the same numbers); longer ones in one pass over blocks.
WHOLE_ROWS = 262_144


def _moments(arr: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean (3,) and scatter about it over ``n`` (3, 3) of the readings (data units).

    Up to :data:`WHOLE_ROWS` rows as :func:`~._roots.plane_of` computes them (its numbers exactly);
    a longer record in one pass over blocks, about the first block's mean (a shift within the
    readings' own spread, so the sums do not cancel), without a copy of the record.
    """
    n = arr.shape[0]
    if n <= WHOLE_ROWS:
        mean = arr.mean(axis=0)
        d = arr - mean
        return mean, d.T @ d / n
    shift = arr[:BLOCK].mean(axis=0)
    ones = np.ones(BLOCK)
    total = np.zeros(3)
    scatter = np.zeros((3, 3))
    for i in range(0, n, BLOCK):
        d = arr[i : i + BLOCK] - shift
        total += ones[: d.shape[0]] @ d
        scatter += d.T @ d
    offset = total / n
    return shift + offset, scatter / n - np.outer(offset, offset)


def _median_magnitude(arr: NDArray[np.float64]) -> float:
    """Median of ``|B|`` per row: one (n,) vector, filled block by block and partitioned in place."""
    n = arr.shape[0]
    mags = np.empty(n)
    for i in range(0, n, BLOCK):
        block = arr[i : i + BLOCK]
        np.einsum("ij,ij->i", block, block, out=mags[i : i + BLOCK])
    np.sqrt(mags, out=mags)
    return median_in_place(mags)


def median_in_place(x: NDArray[np.float64]) -> float:
    """``np.median(x)`` of a 1-D float array, reordering ``x`` (its own vector) instead of copying it.

    The same number as ``np.median`` (the middle value, or the mean of the two middle values); a
    stride-0 view (one value for every sample) is that value.
    """
    if x.ndim == 1 and x.size and x.strides == (0,):
        return float(x[0])
    m = x.size
    if m == 0:
        return float("nan")
    k = m // 2
    x.partition(k)  # one order statistic: partitioning on two at once costs 5x as much
    if m % 2:
        return float(x[k])
    return float(np.mean(np.array([x[:k].max(), x[k]])))  # the lower middle is the lower half's largest


def median_of(x: ArrayLike) -> float:
    """``np.median`` of a 1-D array without reordering it (one copy; none for a stride-0 view)."""
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 1 and arr.size and arr.strides == (0,):
        return float(arr[0])
    return median_in_place(np.array(arr, dtype=float, copy=True).reshape(-1))


def _magnitude_ratio(b: NDArray[np.float64] | CheckedReadings, ref: NDArray[np.float64]) -> float:
    """Median |B| over median reference: 1 when data and reference share a unit and the sensor is sane."""
    if isinstance(b, CheckedReadings):
        return b.ratio_to(ref)
    return _median_magnitude(np.asarray(b, dtype=float)) / median_of(ref)


def validate_reference(
    reference: float | ArrayLike | None, n: int, b: NDArray[np.float64] | CheckedReadings
) -> NDArray[np.float64] | None:
    """Reference magnitudes, shape (n,), or None (to be estimated).

    ``b``: the readings, or their :class:`CheckedReadings` (whose median magnitude is then computed once).
    """
    if reference is None:
        return None
    try:
        ref = np.asarray(reference, dtype=float)
    except (TypeError, ValueError):
        raise UsageError(f"reference: {reference!r} is not a number or an array of numbers") from None
    if ref.ndim == 0:  # one value for every sample: a read-only view, not an (n,) copy (8 B per sample)
        ref = np.broadcast_to(float(ref), (n,))
    if ref.shape != (n,):
        raise InputDataError(f"reference: {ref.shape[0]} values for {n} samples; give one value or one per sample")
    head = ref[:1] if ref.strides == (0,) else ref  # a stride-0 view: its one value
    if not np.all(np.isfinite(head)) or np.any(head <= 0):
        raise InputDataError("reference: field magnitudes must be finite and positive")
    # Unit slips (µT data with an nT reference, gauss with nT...) show as a ratio of powers of ten.
    ratio = _magnitude_ratio(b, ref)
    if not RATIO_LIMITS[0] < ratio < RATIO_LIMITS[1]:
        hint = ""
        for unit_ratio, words in (
            (1e-3, "µT given against an nT reference"),
            (1e-5, "gauss against nT"),
            (1e3, "nT against a µT reference"),
            (1e5, "nT against gauss"),
        ):
            if abs(math.log10(ratio / unit_ratio)) < 0.7:
                hint = f" (looks like {words})"
        raise InputDataError(
            f"reference: the readings' magnitude (median {ratio:.3g} × the reference) is far from the "
            f"reference field{hint}; check the units of the data and of the reference"
        )
    return ref


def validate_weights(weights: ArrayLike | None, n: int) -> NDArray[np.float64] | None:
    """One finite, non-negative weight per sample, not all zero (or None); a :class:`UsageError` naming ``weights``."""
    if weights is None:
        return None
    try:
        w = np.asarray(weights, dtype=float)
    except (TypeError, ValueError):  # words, objects, ragged lists: not numbers
        w = None
    if w is None or w.shape != (n,) or np.any(w < 0) or not np.all(np.isfinite(w)) or w.sum() == 0:
        raise UsageError(
            f"weights: need one finite, non-negative weight per sample ({n}), not all zero", setting="weights"
        )
    return w


def validate_matrix(matrix: ArrayLike | None) -> NDArray[np.float64] | None:
    """An invertible, finite 3×3 matrix for ``fix_matrix`` (or None)."""
    if matrix is None:
        return None
    m = np.asarray(matrix, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)) or abs(np.linalg.det(m)) < 1e-12:
        raise UsageError("fix_matrix: need an invertible, finite 3×3 matrix")
    return m
