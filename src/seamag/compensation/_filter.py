"""The band-pass that Tolles–Lawson practice applies before the fit and the figure of merit.

A compensation is fitted on the band where the manoeuvres move the vehicle's field and the
Earth's does not: MagNav.jl's ``create_TL_coef`` band-passes the ``A`` matrix and the scalar
reading between 0.1 and 0.9 Hz with a 4-pole Butterworth filter run forwards and backwards
(zero phase) and trims 20 samples at each end; so does this module (:func:`band_pass`). Below
0.1 Hz the geology, the day's variation and the main field's change along the track dominate;
above 0.9 Hz the sensor noise and vibration do. A band that reaches the Nyquist frequency is a
high-pass.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import butter, sosfiltfilt

from .._declared import DEFAULT_BAND_HZ, DEFAULT_ORDER, DEFAULT_TRIM
from ..errors import InputDataError, UsageError

__all__ = ["DEFAULT_BAND_HZ", "DEFAULT_ORDER", "DEFAULT_TRIM", "band_pass", "sample_rate"]

#: Largest spread of the sample interval, as a fraction of its median, that counts as one rate.
RATE_TOLERANCE = 0.05


def sample_rate(t_s: ArrayLike) -> float:
    """The record's sample rate, Hz, from a time column in seconds (evenly sampled).

    Raises
    ------
    InputDataError
        Fewer than two samples, or intervals that differ from their median by more than
        :data:`RATE_TOLERANCE` (a filter needs one rate: resample first), naming the row.
    """
    t = np.asarray(t_s, dtype=float)
    if t.size < 2:
        raise InputDataError("Tolles-Lawson: fewer than 2 samples; give a longer record")
    dt = np.diff(t)
    step = float(np.median(dt))
    if not step > 0:
        raise InputDataError("Tolles-Lawson: the time column does not increase; sort the record by time")
    bad = np.abs(dt - step) > RATE_TOLERANCE * step
    if bad.any():
        row = int(np.flatnonzero(bad)[0]) + 2
        raise InputDataError(
            f"Tolles-Lawson: data row {row}: the sample interval is {dt[row - 2]:.6g} s where the record's is "
            f"{step:.6g} s; the band-pass needs evenly spaced samples: fill the gap or resample"
        )
    return 1.0 / step


def band_pass(
    x: ArrayLike,
    rate_hz: float,
    band_hz: tuple[float, float] = DEFAULT_BAND_HZ,
    order: int = DEFAULT_ORDER,
) -> NDArray[np.float64]:
    """Zero-phase Butterworth band-pass (forwards and backwards) along the first axis.

    Parameters
    ----------
    x : array_like, shape (n,) or (n, k)
        Signal(s) sampled at ``rate_hz`` (any unit; the result has it).
    rate_hz : float
        Sample rate, Hz.
    band_hz : (low, high)
        Pass band, Hz; ``high`` at or above the Nyquist frequency makes a high-pass.
    order : int
        Butterworth order of the filter designed (its square in effect, run twice).

    Returns
    -------
    ndarray, the shape of ``x``

    Raises
    ------
    UsageError
        A band that is not ``0 < low < high`` or whose low edge is above the Nyquist frequency.
    InputDataError
        A record too short for the filter's padding.
    """
    lo, hi = (float(v) for v in band_hz)
    nyquist = 0.5 * float(rate_hz)
    if not (0 < lo < hi) or lo >= nyquist:
        raise UsageError(
            f"band: {lo:g}-{hi:g} Hz is not a pass band below the Nyquist frequency ({nyquist:g} Hz); "
            "give 0 < low < high, e.g. 0.1,0.9",
            setting="band",
        )
    if hi >= nyquist:
        sos = butter(order, lo, btype="highpass", fs=rate_hz, output="sos")
    else:
        sos = butter(order, [lo, hi], btype="bandpass", fs=rate_hz, output="sos")
    data = np.asarray(x, dtype=float)
    pad = 3 * (2 * sos.shape[0] + 1)
    if data.shape[0] <= pad:
        raise InputDataError(
            f"Tolles-Lawson: {data.shape[0]} samples are too few for the band-pass (more than {pad} needed)"
        )
    return sosfiltfilt(sos, data, axis=0)
