"""The model checked against the data: one call after every fit (issue 19).

:func:`check_against_data` measures a fitted calibration on the readings it was fitted to,
with instruments that do not come from the fit (:mod:`seamag.diagnostics`): the sensor's noise
from the readings themselves, the residual against what that noise predicts, structure in the
residual (time, direction, unused columns, |B|, a step of the hard iron), the reference against
the readings' field and the correction's gain, and the heading deviation that the correction
leaves. It records the measurements (``metrics["model_check"]``, ``identifiability["heading"]``)
and decides nothing: :func:`seamag._trust.assess` weighs them.

:func:`saturation_mask` finds readings held at an axis's extreme before the fit, so that the
workflow leaves them out (with a warning) before any robust loss is needed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._attitude import body_to_ned
from .diagnostics import (
    Finding,
    NoiseLevel,
    check_model,
    find_saturation,
    gain_finding,
    noise_level,
    noise_shares,
    unit_vectors,
)

__all__ = ["check_against_data", "saturation_mask", "heading_deviation", "motion_record", "STRUCTURE_ROWS"]

#: The residual-structure tests run on at most this many evenly spaced samples of a record (the noise
#: level is measured on consecutive samples, :data:`seamag.diagnostics.MAX_ROWS` of them). A finding
#: must be material (its RMS at least half the noise's) to weigh, and at that size 4 000 samples
#: detect it with p far below the Bonferroni threshold; 6 000 cost a third more on every long record.
STRUCTURE_ROWS = 4_000


#: A record that turned through less heading than this (degrees) while its roll and pitch changed by
#: less than :data:`HARDLY_TILTED_DEG` hardly turned: a calibration manoeuvre turns through all
#: headings and tilts by tens of degrees.
HARDLY_TURNED_DEG = 10.0
HARDLY_TILTED_DEG = 2.0
#: :func:`motion_record` looks at most this many evenly spaced rows.
MOTION_ROWS = 50_000


def _heading_span(heading_deg: NDArray[np.float64]) -> tuple[float, float, float]:
    """The headings visited: (span, first, last) in degrees, the span the circle less its largest gap."""
    h = np.sort(np.mod(heading_deg[np.isfinite(heading_deg)], 360.0))
    if h.size < 2:
        return 0.0, float(h[0]) if h.size else math.nan, float(h[0]) if h.size else math.nan
    gaps = np.diff(np.concatenate([h, h[:1] + 360.0]))
    i = int(np.argmax(gaps))
    return float(360.0 - gaps[i]), float(h[(i + 1) % h.size]), float(h[i])


def motion_record(b: ArrayLike, attitude: ArrayLike | None = None, field: float | None = None) -> dict | None:
    """Whether the vehicle hardly turned during the record, in the words a user acts on; None if it turned.

    With attitude: the headings visited span under :data:`HARDLY_TURNED_DEG` and roll and pitch each
    change by under :data:`HARDLY_TILTED_DEG`. Without: the readings bound the rotation, a turn by θ
    moving the field vector by 2·sin(θ/2)·F, so at least that over √3 on some axis (the 5–95 %
    range of each axis, so that the noise does not count as turning); under the same heading bound.

    Parameters
    ----------
    b : array_like, shape (n, 3)
        Raw readings (data units).
    attitude : array_like, shape (n, 3), optional
        Roll, pitch, heading (degrees).
    field : float, optional
        The field's magnitude (data units); default the readings' median magnitude.

    Returns
    -------
    dict or None
        ``message`` (``"the vehicle hardly turned: heading 213.9–214.0°, tilt changing under 0.2°"``),
        ``turn_deg`` (the heading span or the rotation bound) and, with attitude, ``heading_deg``
        ([first, last]) and ``tilt_deg``.
    """
    arr = np.asarray(b, dtype=float)
    step = max(1, math.ceil(arr.shape[0] / MOTION_ROWS))  # evenly spaced rows: a long record costs no more
    arr = arr[::step]
    if attitude is not None:
        att = np.asarray(attitude, dtype=float)[::step]
        ok = np.all(np.isfinite(att), axis=1)
        if ok.sum() >= 2:
            span, first, last = _heading_span(att[ok, 2])
            tilt = float(max(np.ptp(att[ok, 0]), np.ptp(att[ok, 1])))
            if span >= HARDLY_TURNED_DEG or tilt >= HARDLY_TILTED_DEG:
                return None
            under = math.ceil(max(tilt, 0.05) * 10) / 10
            return {
                "message": f"the vehicle hardly turned: heading {first:.1f}–{last:.1f}°, tilt changing under "
                f"{under:.1f}°",
                "turn_deg": span,
                "heading_deg": [first, last],
                "tilt_deg": tilt,
            }
    ok = np.all(np.isfinite(arr), axis=1)
    if ok.sum() < 10:
        return None
    rows = arr[ok]
    f = (
        float(field)
        if field is not None and math.isfinite(field) and field > 0
        else float(np.median(np.linalg.norm(rows, axis=1)))
    )
    if not f > 0:
        return None
    # per column, both percentiles at once (the same numbers as along axis 0, at two thirds of the time)
    spread = max(float(np.subtract(*np.percentile(rows[:, k], [95, 5]))) for k in range(3))
    bound = math.degrees(2 * math.asin(min(1.0, math.sqrt(3.0) * spread / (2 * f))))
    if bound >= HARDLY_TURNED_DEG:
        return None
    return {
        "message": f"the vehicle hardly turned: the readings bound its rotation to under {math.ceil(bound):.0f}° "
        "(no attitude in the record)",
        "turn_deg": bound,
    }


def saturation_mask(b: ArrayLike, units: str = "nT") -> tuple[NDArray[np.bool_], dict | None]:
    """Rows of ``b`` held at an axis's extreme (saturated), and the record of what was found.

    Parameters
    ----------
    b : array_like, shape (n, 3)
        Raw readings.
    units : str
        Their unit, for the message.

    Returns
    -------
    mask : ndarray of bool, shape (n,)
        True where a reading is saturated on some axis.
    found : dict or None
        ``{"axes": [...], "count": rows, "message": ...}`` (None when nothing is saturated).
    """
    sat = find_saturation(np.asarray(b, dtype=float))
    mask = np.asarray(sat.mask, dtype=bool)
    if not mask.any():
        return mask, None
    return mask, {"axes": [dict(a) for a in sat.axes], "count": int(mask.sum()), "message": str(sat.message)}


def heading_deviation(corrected: ArrayLike, attitude: ArrayLike, field_ned: ArrayLike) -> dict:
    """The compass deviation a correction leaves: heading of the corrected field minus the reference's.

    Parameters
    ----------
    corrected : array_like, shape (n, 3)
        Corrected readings (body frame, data units).
    attitude : array_like, shape (n, 3)
        Roll, pitch, heading (degrees).
    field_ned : array_like, shape (3,) or (n, 3)
        The reference field in NED (data units).

    Returns
    -------
    dict
        ``rms_deg``, ``max_deg`` (largest absolute deviation), ``mean_deg`` and ``std_mean_deg``
        (the mean deviation's 1σ from the spread over independent samples), ``headings_deg``
        (the span of headings visited).
    """
    att = np.asarray(attitude, dtype=float)
    c_nb = body_to_ned(att[:, 0], att[:, 1], att[:, 2])
    v = np.einsum("nij,nj->ni", c_nb, np.asarray(corrected, dtype=float))
    m = np.broadcast_to(np.asarray(field_ned, dtype=float), v.shape)
    dev = np.degrees(np.arctan2(v[:, 1], v[:, 0]) - np.arctan2(m[:, 1], m[:, 0]))
    dev = (dev + 180.0) % 360.0 - 180.0
    ok = np.isfinite(dev)
    dev = dev[ok]
    if dev.size == 0:
        return {}
    headings = np.sort(np.mod(att[ok, 2], 360.0))
    gaps = np.diff(np.concatenate([headings, headings[:1] + 360.0]))
    span = float(360.0 - gaps.max()) if headings.size > 1 else 0.0
    return {
        "rms_deg": float(np.sqrt(np.mean(dev**2))),
        "max_deg": float(np.max(np.abs(dev))),
        "mean_deg": float(np.mean(dev)),
        "std_mean_deg": _std_of_mean(dev),
        "headings_deg": span,
    }


def _noise(raw, residual, matrix, corrected, given, sampled=None) -> NoiseLevel:
    """The sensor's noise: given, else the smaller of two measurements that the fit does not enter.

    Both come from successive differences (:func:`seamag.diagnostics.noise_level`): of the raw
    readings (projected on the corrected field's direction), and of the total-field residual
    itself, where the manoeuvre's rotation is already removed and only a misfit's smooth change
    is left, so that a record sampled too sparsely for its rotation (the raw readings' fourth
    differences still carry the signal) is still measured. Either is at most the noise plus
    what changes from sample to sample, so the smaller one is kept; the misfit, a smooth function
    of time and attitude, enters neither.
    """
    level = noise_level(raw, given=given)
    if given is not None:
        return level
    series = noise_level(residual[:, None])
    if sampled is None:  # the evenly spaced rows of the structure tests (the caller's, when it has them)
        sampled = corrected[:: max(1, math.ceil(corrected.shape[0] / STRUCTURE_ROWS))]
    u = unit_vectors(sampled)  # once, for both predictions

    def predicted(std) -> float:  # predicted_residual_std on the unit vectors already at hand
        a = noise_shares(std, matrix, u)
        return float(math.sqrt(np.sum(a))) if np.all(np.isfinite(a)) else math.nan

    unit = predicted(np.ones(3))  # the gain σ=1 per axis leaves on |B|
    from_raw = float(np.sqrt(np.mean(level.std**2))) * unit if np.all(np.isfinite(level.std)) else np.inf
    if np.all(np.isfinite(level.std)) and np.ptp(level.std) > 0:
        from_raw = predicted(level.std)
    from_res = float(series.std[0])
    if math.isfinite(from_res) and from_res < from_raw and series.reliable or (not level.reliable and series.reliable):
        # one number (the total field's), spread evenly over the axes so that it predicts itself
        std = np.full(3, from_res / max(unit, 1e-300))
        return replace(
            level,
            std=std,
            order=series.order,
            source="readings (differences of the total-field residual)",
            reliable=True,
            reason="",
            upper_bound=False,
            dof=series.dof,
        )
    return level


#: Implied inclination off the reference's by more than this (degrees): a finding. A vector fit
#: determines the sensor's rotation; a scalar fit leaves its misalignment (a few degrees) in the dip.
INCLINATION_TOLERANCE_DEG = {"vector": 2.0, "scalar": 5.0}


#: Rows per block of the model check's total-field residual (as lm's ``CHUNK``).
CHECK_BLOCK = 262_144


class _Corrected:
    """A calibration's static correction of ``arr``, rows corrected when they are indexed (never all kept).

    ``corrected[rows]`` is ``cal.apply(arr[rows])``, the same rows of ``cal.apply(arr)``; ``len`` is
    the record's.
    """

    def __init__(self, cal, arr: NDArray[np.float64]) -> None:
        self._cal, self._arr = cal, arr

    def __len__(self) -> int:
        return self._arr.shape[0]

    def __getitem__(self, rows: slice) -> NDArray[np.float64]:
        return self._cal.apply(self._arr[rows])


def _inclination_finding(corrected, attitude, field_ned, mode: str) -> Finding | None:
    """The inclination the corrected readings imply (with attitude) against the reference vector's.

    The dip of the corrected field in NED is what the sensor saw; a reference whose inclination
    differs by more than :data:`INCLINATION_TOLERANCE_DEG` is another place's field (a wrong site or
    date, a local anomaly, indoors) or the attitude's frame is not the sensor's.
    """
    if attitude is None or field_ned is None or np.ndim(field_ned) != 1:
        return None
    att = np.asarray(attitude, dtype=float)
    pick = slice(None, None, max(1, math.ceil(att.shape[0] / STRUCTURE_ROWS)))
    v = np.einsum("nij,nj->ni", body_to_ned(att[pick, 0], att[pick, 1], att[pick, 2]), corrected[pick])
    v = v[np.isfinite(v).all(axis=1)]
    if v.shape[0] < 10:
        return None
    dip = np.degrees(np.arctan2(v[:, 2], np.hypot(v[:, 0], v[:, 1])))
    m = np.asarray(field_ned, dtype=float)
    ref = math.degrees(math.atan2(m[2], math.hypot(m[0], m[1])))
    implied = float(np.median(dip))
    if abs(implied - ref) <= INCLINATION_TOLERANCE_DEG["vector" if mode == "vector" else "scalar"]:
        return None
    return Finding(
        "inclination-mismatch",
        f"the corrected readings dip at {implied:.1f}° (median over the record, with its attitude) where the "
        f"reference field dips at {ref:.1f}°: the reference is not this place's field, or the attitude is not "
        "the sensor's",
        "a wrong site or date, a local anomaly (indoors, near steel), or an attitude in another frame",
        "check --site/--date (or --field-ned) and the attitude columns' frame and signs",
        math.nan,
        math.nan,
        numbers={"implied_deg": implied, "reference_deg": ref},
    )


def _std_of_mean(x: NDArray[np.float64]) -> float:
    """1σ of the mean of a serially correlated series: spread / sqrt(n·(1 − ρ)/(1 + ρ)), ρ its lag-1 correlation."""
    if x.size < 3:
        return math.nan
    c = x - x.mean()
    den = float(c @ c)
    rho = float(c[:-1] @ c[1:] / den) if den > 0 else 0.0
    rho = min(max(rho, 0.0), 0.999)
    n_eff = max(x.size * (1 - rho) / (1 + rho), 1.0)
    return float(np.std(x) / math.sqrt(n_eff))


def _heading_record(cal, corrected, attitude, field_ned) -> dict:
    """``identifiability["heading"]``: whether the rotation (hence heading) is determined, and what is left."""
    vector = cal.mode == "vector"
    out: dict[str, Any] = {"determined": bool(vector)}
    dev = {}
    if attitude is not None and field_ned is not None:
        try:
            pick = slice(None, None, max(1, math.ceil(len(corrected) / STRUCTURE_ROWS)))  # evenly spaced
            dev = heading_deviation(corrected[pick], np.asarray(attitude)[pick], field_ned)
        except (ValueError, FloatingPointError):
            dev = {}
    out.update(dev)
    if vector:
        if dev:
            out["message"] = (
                f"heading: the vector fit determines the sensor's rotation; the residual compass deviation is "
                f"{dev['rms_deg']:.2g}° RMS (largest {dev['max_deg']:.2g}°; mean {dev['mean_deg']:.2g}° ± "
                f"{dev['std_mean_deg']:.1g}°, 1σ) over {dev['headings_deg']:.0f}° of headings visited"
            )
    elif dev:
        out["message"] = (
            "heading: a total-field fit does not determine the sensor's rotation, so the corrected compass keeps the "
            f"sensor's misalignment: {dev['rms_deg']:.2g}° RMS (largest {dev['max_deg']:.2g}°) of heading deviation "
            f"at this record's attitudes, over {dev['headings_deg']:.0f}° of headings visited"
        )
        out["remedy"] = "for heading, calibrate with attitude (--method vector) or swing against known headings"
    else:
        out["message"] = (
            "heading: a total-field fit does not determine the sensor's rotation, so the compass keeps the heading "
            "error of the sensor's misalignment, which these data cannot measure (no attitude or field vector)"
        )
        out["remedy"] = "for heading, calibrate with attitude (--method vector) or swing against known headings"
    return out


def _ordinal(k: int) -> str:
    """``2`` → ``'2nd'``, ``11`` → ``'11th'``, ``23`` → ``'23rd'`` (English ordinal of a row step)."""
    suffix = "th" if 10 <= k % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(k % 10, "th")
    return f"{k}{suffix}"


def check_against_data(
    cal,
    b: ArrayLike,
    *,
    reference: float | ArrayLike | None = None,
    t_s: ArrayLike | None = None,
    attitude: ArrayLike | None = None,
    field_ned: ArrayLike | None = None,
    columns: Mapping[str, ArrayLike] | None = None,
    apply_context: Mapping[str, Any] | None = None,
    noise: float | ArrayLike | None = None,
    saturation: Mapping[str, Any] | None = None,
    position: ArrayLike | None = None,
    residual: NDArray[np.float64] | None = None,
):
    """``cal`` with the model checked against the readings it was fitted to.

    Parameters
    ----------
    cal : Calibration
        A fitted calibration (a refused one is returned unchanged: it is never applied).
    b : array_like, shape (n, 3)
        The readings it was fitted to (data units).
    reference : float or array_like (n,), optional
        The total-field reference used (data units); default the calibration's field vector or total.
    t_s : array_like (n,), optional
        Sample times (s).
    attitude : array_like (n, 3), optional
        Roll, pitch, heading (degrees).
    field_ned : array_like (3,), optional
        Reference field vector (NED, data units), for the heading deviation.
    columns : mapping, optional
        Numeric columns of the record that the fit did not use (name → (n,)).
    apply_context : mapping, optional
        What ``cal.apply`` needs besides the readings (``state``, ``temperature``, ``times``).
    noise : float or array_like (3,), optional
        The sensor's noise per axis (data units) when the user gives it; else measured.
    saturation : mapping, optional
        What :func:`saturation_mask` found before the fit (the rows were left out).
    position : array_like (n, 3), optional
        Latitude, longitude (degrees), depth (m) of each sample: a drift's remedy names a record that
        moves (in depth) under one site's reference.
    residual : ndarray (n,), optional
        ``|B_cal| − F`` per sample (data units) where the caller already has it, for a static correction
        against the given ``reference`` (a long record's fit, :func:`seamag.calibrate`): not computed again.

    Returns
    -------
    Calibration
        With ``metrics["model_check"]`` (:class:`seamag.diagnostics.ModelCheck` as a dict, its
        findings extended by the reference, gain and saturation findings) and
        ``identifiability["heading"]``.
    """
    arr = np.asarray(b, dtype=float)
    total_f = reference
    if reference is not None and np.ndim(reference) > 0:
        ref = np.asarray(reference, dtype=float)
        total_f = np.median(ref[:: max(1, math.ceil(ref.size / MOTION_ROWS))])
    motion = motion_record(arr, attitude, None if total_f is None else float(total_f))
    if motion is not None:  # said first: it is why the rest is weakly determined
        cal = cal.with_updates(
            warnings=(motion["message"], *cal.warnings),
            identifiability={**cal.identifiability, "motion": motion},
        )
    if cal.region_problems():
        return cal
    vec = field_ned
    if vec is None and (cal.fit or {}).get("field_ned") is not None:
        vec = np.asarray(cal.fit["field_ned"], dtype=float)
    if reference is not None:
        total = np.broadcast_to(np.asarray(reference, dtype=float), (arr.shape[0],))
    elif vec is not None:
        total = np.broadcast_to(np.linalg.norm(np.atleast_2d(vec), axis=-1), (arr.shape[0],))
    else:
        total = np.broadcast_to(float((cal.reference or {}).get("total") or np.nan), (arr.shape[0],))
    if getattr(cal, "state", None) or getattr(cal, "temperature", None):  # apply needs their columns, whole
        corrected = cal.apply(arr, **dict(apply_context))
        residual = np.sqrt(np.einsum("ij,ij->i", corrected, corrected)) - total  # not linalg.norm: slow on (n, 3)
    elif residual is not None and reference is not None and np.shape(residual) == (arr.shape[0],):
        corrected = _Corrected(cal, arr)  # the fit's own errors: the structure rows are corrected on their own
        residual = np.asarray(residual, dtype=float)
    else:  # the static correction, block by block: never an (n, 3) corrected copy of a long record
        corrected = _Corrected(cal, arr)
        residual = np.empty(arr.shape[0])
        for i in range(0, arr.shape[0], CHECK_BLOCK):
            c = corrected[i : i + CHECK_BLOCK]
            residual[i : i + CHECK_BLOCK] = np.sqrt(np.einsum("ij,ij->i", c, c)) - total[i : i + CHECK_BLOCK]
    # The structure tests look at smooth functions of time and attitude: on a long record every
    # k-th sample (at most STRUCTURE_ROWS of them) shows them as well, at a third of the cost; the rows
    # are copied once, contiguous (strided views cost every later pass over them).
    k = max(1, math.ceil(arr.shape[0] / STRUCTURE_ROWS))
    pick = slice(None, None, k)
    corrected_k = np.ascontiguousarray(corrected[pick])
    level = _noise(arr, residual, np.asarray(cal.matrix), None, noise, corrected_k)
    n_params = len((cal.uncertainty or {}).get("parameters") or []) or 9
    check = check_model(
        np.ascontiguousarray(residual[pick]),
        corrected=corrected_k,
        raw=np.ascontiguousarray(arr[pick]),
        matrix=np.asarray(cal.matrix),
        noise=level,
        t_s=None if t_s is None else np.ascontiguousarray(np.asarray(t_s, dtype=float)[pick]),
        attitude=None if attitude is None else np.ascontiguousarray(np.asarray(attitude, dtype=float)[pick]),
        columns=None if columns is None else {name: np.asarray(v)[pick] for name, v in columns.items()},
        field_magnitude=total[pick],
        n_parameters=n_params,
        units=cal.units,
        mode=cal.mode,
        temperature=bool(cal.temperature),
        position=None if position is None else np.ascontiguousarray(np.asarray(position, dtype=float)[pick]),
        samples=np.arange(arr.shape[0])[pick] if k > 1 else None,  # a step is named by the record's sample
    )
    doc = check.to_dict()
    if k > 1:  # say which samples the structure tests saw
        doc["structure_rows"] = {"every": k, "of": int(arr.shape[0])}
        for f in doc.get("findings") or []:
            if f.get("code") == "correlated-residual":
                m = int(math.ceil(arr.shape[0] / k))
                f["message"] = str(f["message"]).replace(f"of {m}", f"of {m} (every {_ordinal(k)} of {arr.shape[0]})")
    extra: list[Finding] = []
    if (cal.reference or {}).get("kind") not in (None, "estimated") and cal.mode != "offset":
        # The correction's overall gain, det W^(1/3), is the readings' field against the reference's
        # with the sensor's anisotropic scale and hard iron taken out: the raw median |B| mixes them in
        # (a clean tumble of the paper's sensor reads 6.6 % above its field for a 2.7 % gain). With a
        # fixed matrix the gain is the lab's, and a wrong reference shows as misfit instead.
        found = gain_finding(np.asarray(cal.matrix), cal.units)
        if found is not None:
            extra.append(found)
    incl = _inclination_finding(corrected, attitude, vec, cal.mode)
    if incl is not None:
        extra.append(incl)
    if saturation:
        extra.append(
            Finding(
                "saturation",
                str(saturation["message"]),
                "the sensor's range was exceeded on some axis",
                "re-record within the sensor's range (a larger range setting, or away from the source); "
                + (
                    "the saturated rows were left out of this fit"
                    if saturation.get("left_out", True)
                    else "leave the saturated rows out (seamag calibrate does) before fitting"
                ),
                math.nan,
                math.nan,
                numbers={"rows": float(saturation["count"])},
            )
        )
    if extra:
        doc["findings"] = list(doc.get("findings") or []) + [f.to_dict() for f in extra]
    heading = _heading_record(cal, corrected, attitude, None if vec is None or np.ndim(vec) != 1 else vec)
    return cal.with_updates(
        metrics={**cal.metrics, "model_check": doc},
        identifiability={**cal.identifiability, "heading": heading},
    )
