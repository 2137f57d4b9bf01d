r"""Heading deviation and the compass swing table.

A compass "swing" turns the vehicle through every heading and records, per
heading, the *deviation*: the magnetic heading minus the heading the compass
(here: the magnetometer) shows, positive when the compass reads low (east
deviation, the navigator's convention: compass + deviation = magnetic). The
classic fit (Bowditch, *American Practical Navigator*, ch. 6; Admiralty Manual
of Navigation) is

.. math:: δ(ψ) = A + B \sin ψ + C \cos ψ + D \sin 2ψ + E \cos 2ψ

with ψ the magnetic heading: ``A`` a constant (misalignment of the sensor's
forward axis, and the declination when it is not known), ``B`` and ``C`` the
hard iron fore–aft and athwartships (semicircular deviation, once per turn),
``D`` and ``E`` the soft iron (quadrantal deviation, twice per turn).

The compass heading of a reading is its *magnetic heading*: the field's
direction in the horizontal plane, ``atan2(−y, x)`` after levelling the body
vector with the recorded roll and pitch (x forward, y starboard, z down;
without attitude the vehicle is taken as level). The reference heading is the
attitude's heading less the declination (from the reference field vector when
known; otherwise ``A`` carries it), or, on a level spin without attitude, the
selected calibration's own corrected heading: the table then shows what the
calibration changes, not its remaining error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._attitude import body_to_ned

__all__ = [
    "compass_heading",
    "wrap180",
    "DeviationFit",
    "fit_deviation",
    "SwingTable",
    "swing_table",
    "SWING_STEP_DEG",
    "LEVEL_SPIN_ELEVATION_STD_DEG",
    "visited_headings",
]

#: Spacing of the swing table's rows, degrees of heading.
SWING_STEP_DEG = 15.0
#: Without attitude, a record is a level spin when its corrected field's elevation varies less than this (1σ).
LEVEL_SPIN_ELEVATION_STD_DEG = 2.0


def visited_headings(heading_deg: ArrayLike, half_width_deg: float = SWING_STEP_DEG / 2) -> NDArray[np.bool_]:
    """Which whole-degree headings 0 … 359 have a sample within ±``half_width_deg`` (the swing row's reach).

    A fitted deviation curve says something only there: between the visited headings it is
    an extrapolation of five sinusoids (on BROAD trial 02, visited 0–130° and 345–360°, the fit
    reached −69° at 225°, where there is no sample).

    Parameters
    ----------
    heading_deg : array_like, shape (n,)
        Headings of the samples, degrees (any range; NaN ignored).
    half_width_deg : float
        How far from a sample a heading counts as visited, degrees.

    Returns
    -------
    ndarray of bool, shape (360,)

    Examples
    --------
    >>> v = visited_headings([10.0, 20.0])
    >>> int(v.sum()), bool(v[3]), bool(v[27]), bool(v[28])
    (25, True, True, False)
    """
    psi = np.asarray(heading_deg, dtype=float)
    psi = np.mod(psi[np.isfinite(psi)], 360.0)
    hit = np.zeros(360, dtype=bool)
    hit[np.mod(np.round(psi).astype(int), 360)] = True
    reach = int(math.floor(half_width_deg))
    out = hit.copy()
    for k in range(1, reach + 1):
        out |= np.roll(hit, k) | np.roll(hit, -k)
    return out


def wrap180(angle_deg: ArrayLike) -> NDArray[np.float64]:
    """Angles wrapped to ``[−180, 180)`` degrees."""
    return (np.asarray(angle_deg, dtype=float) + 180.0) % 360.0 - 180.0


def compass_heading(b: ArrayLike, attitude: ArrayLike | None = None) -> NDArray[np.float64]:
    """Magnetic heading shown by body-frame field vectors, degrees in ``[0, 360)``.

    Parameters
    ----------
    b : array_like, shape (n, 3)
        Field in the body frame (any unit): raw or corrected readings.
    attitude : array_like, shape (n, 3), optional
        Roll, pitch, heading in degrees; roll and pitch level the vector (the
        heading column is not used). None: the vehicle is taken as level.

    Returns
    -------
    ndarray, shape (n,)

    Examples
    --------
    >>> float(compass_heading([[1.0, -1.0, 0.5]])[0])   # field toward port-forward: nose 45° east of it
    45.0
    """
    v = np.atleast_2d(np.asarray(b, dtype=float))
    if attitude is not None:
        att = np.asarray(attitude, dtype=float)
        c = body_to_ned(att[:, 0], att[:, 1], np.zeros(len(att)))
        v = np.einsum("nij,nj->ni", c, v)
    return np.mod(np.degrees(np.arctan2(-v[:, 1], v[:, 0])), 360.0)


@dataclass(frozen=True)
class DeviationFit:
    """The five-coefficient deviation fit ``A + B sinψ + C cosψ + D sin2ψ + E cos2ψ``.

    Attributes
    ----------
    coefficients : ndarray, shape (5,)
        ``A, B, C, D, E`` in degrees.
    std : ndarray, shape (5,)
        Their one-sigma uncertainty from the fit's residual (degrees).
    residual_std : float
        RMS of the deviation left after the fit (degrees).
    n : int
        Samples fitted.
    visited : ndarray of bool, shape (360,), optional
        Whole-degree headings with a sample within ±7.5° (:func:`visited_headings`); None: every heading.
    """

    coefficients: NDArray[np.float64]
    std: NDArray[np.float64]
    residual_std: float
    n: int
    visited: NDArray[np.bool_] | None = None

    NAMES = ("A", "B", "C", "D", "E")

    def __call__(self, heading_deg: ArrayLike) -> NDArray[np.float64]:
        """The fitted deviation at magnetic headings ``heading_deg`` (degrees)."""
        return _design(np.asarray(heading_deg, dtype=float)) @ self.coefficients

    def as_dict(self) -> dict:
        """``{"A": …, …, "E": …}`` in degrees."""
        return {k: float(v) for k, v in zip(self.NAMES, self.coefficients)}

    def on_visited(self, heading_deg: ArrayLike) -> NDArray[np.float64]:
        """The fitted deviation at ``heading_deg``, NaN at headings the record did not visit (for drawing)."""
        psi = np.asarray(heading_deg, dtype=float)
        out = self(psi)
        if self.visited is not None:
            k = np.mod(np.round(psi).astype(int), 360)
            out = np.where(self.visited[k], out, np.nan)
        return out

    @property
    def max_abs(self) -> float:
        """Largest ``|δ(ψ)|`` of the fitted curve over the headings visited (degrees; every heading when all were)."""
        grid = np.arange(0.0, 360.0, 1.0)
        values = np.abs(self(grid))
        if self.visited is not None and self.visited.any():
            values = values[self.visited]
        return float(np.max(values))

    @property
    def visited_deg(self) -> float:
        """How many degrees of heading the fit's samples reach (360: every heading)."""
        return 360.0 if self.visited is None else float(self.visited.sum())


def _design(psi_deg: NDArray[np.float64]) -> NDArray[np.float64]:
    p = np.radians(psi_deg)
    return np.column_stack([np.ones_like(p), np.sin(p), np.cos(p), np.sin(2 * p), np.cos(2 * p)])


def fit_deviation(heading_deg: ArrayLike, deviation_deg: ArrayLike) -> DeviationFit | None:
    """Least-squares fit of the five deviation coefficients.

    Parameters
    ----------
    heading_deg : array_like, shape (n,)
        Magnetic (reference) heading, degrees.
    deviation_deg : array_like, shape (n,)
        Deviation at each heading, degrees.

    Returns
    -------
    DeviationFit or None
        None when the headings do not span enough of the circle (the five
        terms need headings in at least five of the 24 sectors of 15°).

    Examples
    --------
    >>> psi = np.arange(0.0, 360.0, 5.0)
    >>> fit = fit_deviation(psi, 0.5 + 2 * np.sin(np.radians(psi)) - np.cos(np.radians(2 * psi)))
    >>> (np.round(fit.coefficients, 6) + 0.0).tolist()
    [0.5, 2.0, 0.0, 0.0, -1.0]
    """
    psi = np.asarray(heading_deg, dtype=float)
    dev = np.asarray(deviation_deg, dtype=float)
    ok = np.isfinite(psi) & np.isfinite(dev)
    psi, dev = psi[ok], dev[ok]
    sectors = np.bincount((np.mod(psi, 360.0) // SWING_STEP_DEG).astype(int), minlength=int(360 // SWING_STEP_DEG))
    if np.count_nonzero(sectors) < 5:
        return None
    x = _design(psi)
    coef, *_ = np.linalg.lstsq(x, dev, rcond=None)
    res = dev - x @ coef
    dof = max(psi.size - 5, 1)
    s2 = float(res @ res) / dof
    try:
        cov = s2 * np.linalg.inv(x.T @ x)
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        std = np.full(5, np.nan)
    return DeviationFit(coef, std, math.sqrt(s2), int(psi.size), visited_headings(psi))


@dataclass(frozen=True)
class SwingTable:
    """Deviation per heading, before and after calibration.

    Attributes
    ----------
    headings : ndarray, shape (m,)
        Magnetic headings of the rows (0, 15, … 345 degrees); only those with samples.
    counts : ndarray of int, shape (m,)
        Samples within ±7.5° of each row's heading.
    before, after : ndarray, shape (m,)
        Mean deviation per row, degrees (``after`` NaN when the reference is the calibration itself).
    fit_before, fit_after : DeviationFit or None
        The coefficient fits.
    reference : str
        Where the magnetic heading came from, in words.
    declination_deg : float or None
        The declination subtracted from the attitude's (true) heading, when known.
    heading_before, deviation_before, deviation_after : ndarray, shape (n,)
        Per sample, for the figure (``deviation_after`` NaN without an independent reference).
    """

    headings: NDArray[np.float64]
    counts: NDArray[np.int64]
    before: NDArray[np.float64]
    after: NDArray[np.float64]
    fit_before: DeviationFit | None
    fit_after: DeviationFit | None
    reference: str
    declination_deg: float | None
    heading: NDArray[np.float64]
    deviation_before: NDArray[np.float64]
    deviation_after: NDArray[np.float64]

    @property
    def has_after(self) -> bool:
        """Whether the deviation after calibration was measured against an independent reference."""
        return bool(np.isfinite(self.after).any())

    def rows(self) -> list[dict]:
        """One dict per row: ``heading``, ``n``, ``before``, ``after`` (degrees; None when not measured)."""
        out = []
        for h, n, b, a in zip(self.headings, self.counts, self.before, self.after):
            out.append(
                {
                    "heading": float(h),
                    "n": int(n),
                    "before": float(b),
                    "after": float(a) if math.isfinite(a) else None,
                }
            )
        return out


def _binned(psi: NDArray[np.float64], dev: NDArray[np.float64], step: float):
    centres = np.arange(0.0, 360.0, step)
    k = np.mod(np.round(np.mod(psi, 360.0) / step).astype(int), centres.size)
    ok = np.isfinite(dev)
    counts = np.bincount(k[ok], minlength=centres.size)
    # Mean of angles near zero: the deviations are small, a plain mean is exact enough.
    sums = np.bincount(k[ok], weights=dev[ok], minlength=centres.size)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    return centres, counts, mean


def swing_table(
    b_raw: ArrayLike,
    b_cal: ArrayLike,
    *,
    attitude: ArrayLike | None = None,
    field_ned: ArrayLike | None = None,
    step_deg: float = SWING_STEP_DEG,
) -> SwingTable | None:
    """The compass swing table of a record before and after a calibration.

    Parameters
    ----------
    b_raw, b_cal : array_like, shape (n, 3)
        Raw and corrected readings (same unit).
    attitude : array_like, shape (n, 3), optional
        Roll, pitch, heading (degrees; heading true). With it the deviation is
        measured against the attitude's heading; without it only on a level
        spin, against the calibration's own heading (``after`` not measured).
    field_ned : array_like, shape (3,), optional
        Reference field (NED): its declination ``atan2(E, N)`` turns the true
        heading into the magnetic heading. Without it ``A`` includes the declination.
    step_deg : float
        Row spacing, degrees.

    Returns
    -------
    SwingTable or None
        None when neither reference exists (no heading in the attitude and not a
        level spin) or the headings cover too little of the circle.
    """
    raw = np.asarray(b_raw, dtype=float)
    cal = np.asarray(b_cal, dtype=float)
    att = None if attitude is None else np.asarray(attitude, dtype=float)
    declination = None
    if field_ned is not None:
        f = np.asarray(field_ned, dtype=float)
        if f.shape == (3,) and np.all(np.isfinite(f)) and math.hypot(f[0], f[1]) > 0:
            declination = math.degrees(math.atan2(f[1], f[0]))
    if att is not None and np.isfinite(att[:, 2]).any():
        tilt = np.where(np.isfinite(att[:, :2]), att[:, :2], 0.0)
        level = np.column_stack([tilt, np.zeros(len(att))])
        psi_ref = np.mod(att[:, 2] - (declination or 0.0), 360.0)
        before = wrap180(psi_ref - compass_heading(raw, level))
        after = wrap180(psi_ref - compass_heading(cal, level))
        reference = "heading column of the attitude data" + (
            f" less the declination {declination:.2f}° of the reference field"
            if declination is not None
            else " (true heading: no reference field vector, so the declination is part of A)"
        )
    else:
        u = cal / np.linalg.norm(cal, axis=1, keepdims=True)
        elevation = np.degrees(np.arcsin(np.clip(u[:, 2], -1.0, 1.0)))
        if not np.nanstd(elevation) < LEVEL_SPIN_ELEVATION_STD_DEG:
            return None
        psi_ref = compass_heading(cal)
        before = wrap180(psi_ref - compass_heading(raw))
        after = np.full(before.shape, np.nan)
        declination = None
        reference = (
            "the selected calibration's own heading (a level spin without attitude data): the table shows what "
            "the calibration changes, not the error left after it"
        )
    fit_b = fit_deviation(psi_ref, before)
    if fit_b is None:
        return None
    fit_a = fit_deviation(psi_ref, after) if np.isfinite(after).any() else None
    centres, counts, mean_b = _binned(psi_ref, before, step_deg)
    _, _, mean_a = _binned(psi_ref, after, step_deg)
    keep = counts > 0
    return SwingTable(
        centres[keep],
        counts[keep],
        mean_b[keep],
        mean_a[keep],
        fit_b,
        fit_a,
        reference,
        declination,
        psi_ref,
        before,
        after,
    )
