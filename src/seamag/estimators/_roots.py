"""Single-axis rotations and the mirror offset they leave.

When the vehicle turns about one axis only — an exactly level spin, or a spin
at constant pitch and roll — the body-frame component of the field along that
axis is constant. The corrected readings ``p_i = W·(B_i − h)`` then lie on a
circle, and two offsets fit every sample equally well: ``h`` and the mirror
``h' = h + 2·c·W⁻¹·n``, with ``n`` the circle's axis and ``c = n·p`` the
constant component (``B_down`` for a level spin). The circle's centre sits
half-way between them, which is where a sphere fit — and any optimiser started
there — lands.

This module finds the plane of such data, builds both roots, and chooses
between them:

1. by the data, when the two costs differ significantly (any tilt that is not
   constant distinguishes them);
2. otherwise by the reference *vector*: the sign and size of the field's
   component along the axis, from the IGRF (``--site``) or ``--field-ned``
   (with attitude where the file has it; without, the vehicle is taken to be
   upright, so the axis points down in the body frame);
3. otherwise by physical plausibility (the smaller hard-iron offset), and the
   result says so, naming both roots: ``--strict`` then exits 4.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "PLANAR_RATIO",
    "corrected_moments",
    "off_axis_radius",
    "Plane",
    "plane_of",
    "plane_of_moments",
    "circle_offset",
    "mirror_roots",
    "choose_root",
    "null_spread",
]

#: Readings whose spread across their best plane is below this fraction of their in-plane
#: radius are treated as (nearly) a single-axis rotation: both offset roots are examined.
PLANAR_RATIO = 0.1
#: Smallest likelihood-ratio statistic (Δcost/σ²) with which the data themselves decide between the roots.
DECISIVE_CHI2 = 25.0
#: ... and at least this many standard deviations of that statistic under "no tilt information".
DECISIVE_NULL_SIGMAS = 5.0


def null_spread(rho: float, t: float, field: float, n_eff: float) -> float:
    """Standard deviation of Δcost/σ² between the two roots when the record holds no tilt information.

    At the two roots the magnitude residuals are ``(ρ·δρ_i ± t·δ_i)/F`` for
    the in-plane and normal noise ``δρ_i``, ``δ_i``: their sums of squares
    differ by the cross term ``4ρt/F²·Σ δρ_i·δ_i``, of standard deviation
    ``4ρt/F²·√n`` in units of σ². A difference the size of a few of these is
    noise, however large it looks against χ² thresholds.
    """
    return 4.0 * rho * t / field**2 * float(np.sqrt(max(n_eff, 1.0)))


@dataclass(frozen=True)
class Plane:
    """The best plane through a set of 3-vectors.

    Attributes
    ----------
    normal : ndarray, shape (3,)
        Unit normal (smallest principal axis), oriented with a non-negative z component.
    centre : ndarray, shape (3,)
        Mean of the points.
    ratio : float
        Standard deviation across the plane over the in-plane RMS radius about the mean.
    """

    normal: NDArray[np.float64]
    centre: NDArray[np.float64]
    ratio: float

    @property
    def planar(self) -> bool:
        """Whether the points are close enough to one plane for a mirror root to exist."""
        return self.ratio < PLANAR_RATIO

    def in_plane(self, points: NDArray[np.float64]):
        """An orthonormal in-plane basis ``e1, e2`` and the points' coordinates ``x, y`` in it (about the centre)."""
        n = self.normal
        e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        d = points - self.centre
        return e1, e2, d @ e1, d @ e2


#: Rows per block of :func:`plane_of_rows` (as lm's ``CHUNK``).
PLANE_CHUNK = 262_144


def plane_of(points: NDArray[np.float64]) -> Plane:
    """Principal-axis plane of ``points`` (n, 3)."""
    centre = points.mean(axis=0)
    d = points - centre
    return _plane(centre, d.T @ d / points.shape[0])


def plane_of_rows(rows: Callable[[slice], NDArray[np.float64]], n: int) -> Plane:
    """:func:`plane_of` of ``n`` points given block by block by ``rows(slice)`` (never all at once).

    One block (``n ≤`` :data:`PLANE_CHUNK`) is :func:`plane_of` itself; a longer record sums its
    blocks' mean and scatter about that mean (two passes, the same numbers to rounding).
    """
    if n <= PLANE_CHUNK:
        return plane_of(rows(slice(None)))
    blocks = [slice(i, min(i + PLANE_CHUNK, n)) for i in range(0, n, PLANE_CHUNK)]
    centre = sum(rows(b).sum(axis=0) for b in blocks) / n
    scatter = np.zeros((3, 3))
    for b in blocks:
        d = rows(b) - centre
        scatter += d.T @ d
    return _plane(centre, scatter / n)


def plane_of_moments(centre: NDArray[np.float64], cov: NDArray[np.float64]) -> Plane:
    """:func:`plane_of` of points given by their mean (3,) and scatter about it over ``n`` (3, 3).

    The moments of :func:`~._validation.checked_readings` (the readings' plane without another
    pass), or those of an affine image of them (``R·(b − h)``: mean ``R·(b̄ − h)``, scatter ``R·S·Rᵀ``).
    """
    return _plane(np.asarray(centre, dtype=float), np.asarray(cov, dtype=float))


def _plane(centre: NDArray[np.float64], cov: NDArray[np.float64]) -> Plane:
    evals, evecs = np.linalg.eigh(cov)
    evals = np.clip(evals, 0.0, None)
    normal = evecs[:, 0]
    if normal[2] < 0 or (normal[2] == 0 and normal[np.argmax(np.abs(normal))] < 0):
        normal = -normal
    in_plane = np.sqrt(evals[1] + evals[2])
    ratio = float(np.sqrt(evals[0]) / in_plane) if in_plane > 0 else np.inf
    return Plane(normal, centre, ratio)


def circle_offset(points: NDArray[np.float64], radius: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """Centre ``k`` with ``|p_i − k| ≈ radius`` for planar ``points``: one of the two roots.

    Fits the circle in the plane (algebraic, Kåsa), then places ``k`` on the
    circle's axis at ``±√(F² − ρ²)``; the root on the ``+normal`` side is
    returned (:func:`mirror_roots` gives the other).
    """
    plane = plane_of(points)
    n = plane.normal
    e1, e2, x, y = plane.in_plane(points)
    a = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
    sol, *_ = np.linalg.lstsq(a, x * x + y * y, rcond=None)
    rho2 = sol[2] + sol[0] ** 2 + sol[1] ** 2
    f2 = float(np.mean(np.square(radius)))
    t = np.sqrt(max(f2 - rho2, 0.0))
    in_plane_centre = plane.centre + sol[0] * e1 + sol[1] * e2
    # The points' own normal component is c = n·(p − k); put k so that c = −t … the other root has c = +t.
    return in_plane_centre + t * n


def corrected_moments(
    r: NDArray[np.float64], h: NDArray[np.float64], moments: tuple[NDArray[np.float64], NDArray[np.float64]]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean (3,) and scatter over ``n`` (3, 3) of ``p = r·(b − h)`` from those of the readings ``b``: an affine map."""
    mean, cov = moments
    return r @ (np.asarray(mean, dtype=float) - h), r @ np.asarray(cov, dtype=float) @ r.T


def off_axis_radius(moments: tuple[NDArray[np.float64], NDArray[np.float64]], normal: NDArray[np.float64]) -> float:
    """RMS distance of points from the axis ``normal`` through the origin, ``√mean(|p|² − (n·p)²)``.

    From the points' mean and scatter over ``n`` (``moments``), as :func:`corrected_moments` gives them.
    """
    mean, cov = moments
    c = float(normal @ mean)
    rho2 = float(np.trace(cov) + mean @ mean - normal @ cov @ normal - c * c)
    return float(np.sqrt(max(rho2, 0.0)))


def mirror_roots(
    r: NDArray[np.float64],
    h: NDArray[np.float64],
    b: NDArray[np.float64],
    field: NDArray[np.float64],
    *,
    moments: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float, NDArray[np.float64]]:
    """Both offset roots for the matrix ``r`` on (nearly) single-axis data.

    Parameters
    ----------
    r : ndarray (3, 3)
        Correction matrix (normalised units).
    h : ndarray (3,)
        An offset (normalised units), e.g. an estimator's solution.
    b : ndarray (n, 3)
        Raw readings (normalised units).
    field : ndarray (n,)
        Reference magnitudes (normalised units).
    moments : (ndarray (3,), ndarray (3, 3)), optional
        The mean and scatter over ``n`` of ``b`` (a long record's, from its input check): every mean
        below is then a function of them, and the record is not corrected whole (an (n, 3) copy).

    Returns
    -------
    h_plus, h_minus : ndarray (3,)
        Offsets whose corrected readings have the constant component ``+t`` and
        ``−t`` along the plane normal ``n`` (``t = √(F² − ρ²)``).
    t : float
        That component's size (normalised units).
    normal : ndarray (3,)
        ``n`` in the corrected (body) frame, z component ≥ 0.
    """
    if moments is not None:
        p_moments = corrected_moments(r, h, moments)
        n = plane_of_moments(*p_moments).normal
        rho2 = off_axis_radius(p_moments, n) ** 2
        c_bar = float(n @ p_moments[0])
        f2 = float(field[0] ** 2) if field.strides == (0,) else float(np.mean(field**2))
        t = float(np.sqrt(max(f2 - rho2, 0.0)))
    else:
        p = (b - h) @ r.T
        plane = plane_of(p)
        n = plane.normal
        c = p @ n
        rho2 = np.mean(np.sum(p * p, axis=1) - c * c)
        t = float(np.sqrt(max(float(np.mean(field**2)) - rho2, 0.0)))
        c_bar = float(np.mean(c))
    shift = np.linalg.solve(r, n)
    # p' = p − δ·n has normal component c − δ: δ = c̄ − (±t).
    return h + (c_bar - t) * shift, h + (c_bar + t) * shift, t, n


@dataclass(frozen=True)
class RootChoice:
    """Which of two roots to keep and why.

    Attributes
    ----------
    index : int
        0 or 1 (the candidates' order).
    resolved_by : {"data", "reference vector", "plausibility"}
    expected_component : float or None
        The reference field's component along the axis (data units), when known.
    note : str
        One sentence for the user.
    """

    index: int
    resolved_by: str
    expected_component: float | None
    note: str


def choose_root(
    costs: tuple[float, float],
    sigma2: float,
    components: tuple[float, float],
    offsets: tuple[NDArray[np.float64], NDArray[np.float64]],
    expected: float | None,
    units: str,
    null_std: float = 0.0,
) -> RootChoice:
    """Choose between two offset roots (see the module notes for the order of the rules).

    Parameters
    ----------
    costs : (float, float)
        The cost at each root (same units as ``sigma2``).
    sigma2 : float
        Residual variance of one sample in those units.
    components : (float, float)
        The corrected field's component along the rotation axis at each root (data units).
    offsets : (ndarray, ndarray)
        The roots (data units), for the plausibility rule and the messages.
    expected : float or None
        The reference field's component along the axis (data units), or None when unknown.
    units : str
    null_std : float
        :func:`null_spread` of the statistic when the data hold no tilt information.
    """
    diff = costs[1] - costs[0]
    if sigma2 > 0 and abs(diff) / sigma2 > max(DECISIVE_CHI2, DECISIVE_NULL_SIGMAS * null_std):
        i = 0 if diff > 0 else 1
        return RootChoice(i, "data", expected, "the tilt in the record decides between the two offset roots")
    if expected is not None and abs(expected) > 0:
        same = [np.sign(c) == np.sign(expected) for c in components]
        if same[0] != same[1]:
            i = 0 if same[0] else 1
            return RootChoice(
                i,
                "reference vector",
                expected,
                f"the reference field's component along the rotation axis ({expected:.6g} {units}) chose the root "
                f"whose corrected component is {components[i]:.6g} {units}",
            )
    i = int(np.argmin([np.linalg.norm(o) for o in offsets]))
    return RootChoice(i, "plausibility", expected, "the smaller hard-iron offset was taken")


def planar_start(b: NDArray[np.float64], field: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A start ``(W, h)`` for single-axis data, at the anchor's defaults along the axis.

    The in-plane ellipse is fitted (it is determined); along the rotation axis
    the matrix is left at unit scale and no shear, and the in-plane scale is set
    so that its geometric mean is 1 (the anchor's nominal scale: the data alone
    cannot split the field between the plane and the axis). The offset is one
    of the two roots on the axis (:func:`mirror_roots` gives the other).

    Parameters
    ----------
    b : ndarray (n, 3)
        Raw readings (normalised units).
    field : ndarray (n,)
        Reference magnitudes (normalised units).

    Returns
    -------
    w : ndarray (3, 3)
        Symmetric start matrix.
    h : ndarray (3,)
    """
    plane = plane_of(b)
    n = plane.normal
    e1, e2, x, y = plane.in_plane(b)
    design = np.column_stack([x * x, x * y, y * y, x, y])
    coef, *_ = np.linalg.lstsq(design, np.ones_like(x), rcond=None)
    a, bxy, c, dx, ey = coef
    q = np.array([[a, bxy / 2], [bxy / 2, c]])
    evals, evecs = np.linalg.eigh(q)
    if evals[0] <= 0:  # not an ellipse: fall back to a circle
        centre2 = np.array([x.mean(), y.mean()])
        radius = float(np.sqrt(np.mean((x - centre2[0]) ** 2 + (y - centre2[1]) ** 2)))
        s2 = np.eye(2) / radius
    else:
        centre2 = -0.5 * np.linalg.solve(q, [dx, ey])
        k = 1.0 + centre2 @ q @ centre2
        e_mat = q / k  # (p − p0)ᵀ·E·(p − p0) = 1
        ev, vec = np.linalg.eigh(e_mat)
        s2 = vec @ np.diag(np.sqrt(ev)) @ vec.T  # maps the ellipse onto the unit circle
    rho_c = 1.0 / np.sqrt(np.linalg.det(s2))  # in-plane scale with geometric mean 1
    basis = np.column_stack([e1, e2, n])
    block = np.eye(3)
    block[:2, :2] = rho_c * s2
    w = basis @ block @ basis.T
    f = float(np.sqrt(np.mean(field**2)))
    t = float(np.sqrt(max(f * f - rho_c * rho_c, 0.0)))
    h = plane.centre + centre2[0] * e1 + centre2[1] * e2 + t * n
    return w, h
