"""Streams at different rates onto one time base: attitude by SLERP, states linearly.

The one place where seamag resamples a record in time. Log readers use it to put
attitude, currents and temperature onto the magnetometer's timestamps, the
simulator uses it to shift the attitude by a lag, and lag estimation uses it to
evaluate the attitude at ``t − τ``.

Attitude angles follow the conventions of :mod:`seamag._attitude` (roll φ,
pitch θ, heading ψ in degrees, ``C_nb = Rz(ψ)·Ry(θ)·Rx(φ)``). Rotations are
interpolated on the rotation group, never angle by angle: an angle-wise
interpolation of heading between 359° and 1° passes through 180°, and
interpolating roll and pitch separately is wrong when both change at once.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "rotations_from_attitude",
    "attitude_from_rotations",
    "interpolate_attitude",
    "interpolate_heading",
    "interpolate_linear",
    "increasing_times",
]


def rotations_from_attitude(roll: ArrayLike, pitch: ArrayLike, heading: ArrayLike):
    """``C_nb`` as a :class:`scipy.spatial.transform.Rotation` (body to NED).

    Parameters
    ----------
    roll, pitch, heading : array_like, shape (n,)
        Degrees, Z-Y-X order.

    Returns
    -------
    scipy.spatial.transform.Rotation
        ``n`` rotations; ``r.as_matrix()`` equals :func:`seamag._attitude.body_to_ned`.
    """
    from scipy.spatial.transform import Rotation

    angles = np.column_stack([np.atleast_1d(np.asarray(a, dtype=float)) for a in (heading, pitch, roll)])
    return Rotation.from_euler("ZYX", angles, degrees=True)


def attitude_from_rotations(rotations) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Roll, pitch, heading in degrees from body-to-NED rotations.

    Heading is returned in ``[0, 360)``, roll in ``[−180, 180)``, pitch in ``[−90, 90]``.
    """
    import warnings

    with warnings.catch_warnings():
        # Gimbal lock at pitch ±90°: scipy warns and sets roll to zero; the rotation is still right.
        warnings.simplefilter("ignore", UserWarning)
        zyx = rotations.as_euler("ZYX", degrees=True)
    heading, pitch, roll = zyx[:, 0], zyx[:, 1], zyx[:, 2]
    return (roll + 180.0) % 360.0 - 180.0, pitch, np.mod(heading, 360.0)


def increasing_times(t: ArrayLike, *, name: str = "time") -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """Sort a stream's times and drop repeated stamps (the last sample of a repeat is kept).

    Parameters
    ----------
    t : array_like, shape (n,)
        Timestamps, seconds.
    name : str
        The stream's name, for the error message.

    Returns
    -------
    t_sorted : ndarray
        Strictly increasing times.
    index : ndarray of int
        Indices into the input, so ``t_sorted == t[index]``.

    Raises
    ------
    seamag.errors.InputDataError
        Non-finite times, or fewer than two distinct ones.
    """
    from .errors import InputDataError

    t = np.asarray(t, dtype=float).ravel()
    if not np.all(np.isfinite(t)):
        bad = int(np.flatnonzero(~np.isfinite(t))[0])
        raise InputDataError(f"{name}: timestamp {bad} is not a number; drop that sample or fix the log")
    order = np.argsort(t, kind="stable")
    ts = t[order]
    keep = np.ones(ts.size, dtype=bool)
    keep[:-1] = ts[1:] > ts[:-1]  # of a run of equal stamps keep the last
    index = order[keep]
    if index.size < 2:
        raise InputDataError(f"{name}: fewer than two distinct timestamps; the stream cannot be interpolated")
    return t[index], index


def _check_inside(t: NDArray[np.float64], t_new: NDArray[np.float64], name: str) -> None:
    from .errors import InputDataError

    if t_new.size and (t_new.min() < t[0] or t_new.max() > t[-1]):
        raise InputDataError(
            f"{name}: asked for times {t_new.min():.6g}..{t_new.max():.6g} s outside the stream's "
            f"{t[0]:.6g}..{t[-1]:.6g} s; trim the record to the span every stream covers"
        )


def interpolate_attitude(
    t: ArrayLike,
    roll: ArrayLike,
    pitch: ArrayLike,
    heading: ArrayLike,
    t_new: ArrayLike,
    *,
    method: str = "slerp",
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Attitude at new times, interpolated on the rotation group.

    Parameters
    ----------
    t : array_like, shape (n,)
        Strictly increasing times of the attitude samples, seconds.
    roll, pitch, heading : array_like, shape (n,)
        Degrees.
    t_new : array_like, shape (m,)
        Times to evaluate at, seconds, inside ``[t[0], t[-1]]``.
    method : {"slerp", "spline"}
        ``"slerp"``: spherical linear interpolation between neighbouring samples
        (:class:`scipy.spatial.transform.Slerp`); ``"spline"``: the C²-continuous
        cubic :class:`scipy.spatial.transform.RotationSpline`.

    Returns
    -------
    roll, pitch, heading : ndarray, shape (m,)
        Degrees; heading in ``[0, 360)``.

    Raises
    ------
    seamag.errors.InputDataError
        A time in ``t_new`` outside the attitude record.

    Examples
    --------
    Half-way between heading 350° and 10° is north, not south:

    >>> r, p, h = interpolate_attitude([0, 1], [0, 0], [0, 0], [350, 10], [0.5])
    >>> float(np.round(h[0], 9) % 360)
    0.0
    """
    from scipy.spatial.transform import RotationSpline, Slerp

    t = np.asarray(t, dtype=float)
    t_new = np.atleast_1d(np.asarray(t_new, dtype=float))
    _check_inside(t, t_new, "attitude")
    rot = rotations_from_attitude(roll, pitch, heading)
    if method == "slerp":
        interp = Slerp(t, rot)
    elif method == "spline":
        interp = RotationSpline(t, rot)
    else:
        raise ValueError(f"method must be 'slerp' or 'spline', not {method!r}")
    return attitude_from_rotations(interp(t_new))


def interpolate_heading(t: ArrayLike, heading: ArrayLike, t_new: ArrayLike) -> NDArray[np.float64]:
    """Heading alone at new times: unwrapped, interpolated linearly, wrapped to ``[0, 360)`` degrees."""
    t = np.asarray(t, dtype=float)
    t_new = np.atleast_1d(np.asarray(t_new, dtype=float))
    _check_inside(t, t_new, "heading")
    unwrapped = np.rad2deg(np.unwrap(np.deg2rad(np.asarray(heading, dtype=float))))
    return np.mod(np.interp(t_new, t, unwrapped), 360.0)


def interpolate_linear(
    t: ArrayLike, values: ArrayLike, t_new: ArrayLike, *, name: str = "state"
) -> NDArray[np.float64]:
    """Linear interpolation of one or several columns (currents, throttles, temperature).

    Parameters
    ----------
    t : array_like, shape (n,)
        Strictly increasing times, seconds.
    values : array_like, shape (n,) or (n, k)
        Samples in their own unit; the result has the same unit.
    t_new : array_like, shape (m,)
        Times inside ``[t[0], t[-1]]``, seconds.
    name : str
        The stream's name, for the error message.

    Returns
    -------
    ndarray, shape (m,) or (m, k)
    """
    t = np.asarray(t, dtype=float)
    t_new = np.atleast_1d(np.asarray(t_new, dtype=float))
    _check_inside(t, t_new, name)
    v = np.asarray(values, dtype=float)
    if v.ndim == 1:
        return np.interp(t_new, t, v)
    return np.column_stack([np.interp(t_new, t, v[:, j]) for j in range(v.shape[1])])
