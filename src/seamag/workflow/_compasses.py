"""Every compass of a log in one run: one calibration each, their consistency, and a pick of the best.

An autopilot carries two or three compasses (``MAG[0..2]``, ``sensor_mag:0..3``). Each is read as
``--streams mag=…`` reads it (raw, body frame, onboard calibration undone) and calibrated on its
own. Their **consistency** is then measured the way PX4's pre-arm check measures it
(``COM_ARM_MAG_ANG``: the angle between the field vectors two compasses give at the same time) and
by the difference of their magnitudes, before and after the calibrations, on the first compass's
timestamps (the others interpolated linearly, inside their own spans).

A compass whose field points away from every other's after calibration (by more than the
threshold, while some others agree) is **flagged**: a magnitude calibration cannot turn a vector,
so a mounting rotated from what its orientation parameter says (``COMPASS_ORIENTn``,
``CAL_MAGn_ROT``) shows as exactly such an angle. A vector calibration does turn it; there the
rotation part of its ``W`` (the polar factor) beyond the threshold flags it instead. The **best**
compass is the unflagged one the trust rule does not refuse with the smallest residual after
calibration; the reason says so.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._calibrate import calibrate
from .._checks import saturation_mask
from .._declared import ANGLE_THRESHOLD_DEG
from .._rotations import frame_from_notes
from .._trust import assess
from ..errors import InputDataError
from ..io.logs import log_compasses, log_table

__all__ = ["CompassFit", "CompassesResult", "calibrate_compasses", "streams_text", "vector_angles"]

log = logging.getLogger("seamag")


def vector_angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between the rows of ``a`` and ``b``, degrees (PX4's ``AxisAnglef(Quatf(a, b)).angle()``)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    cross = np.linalg.norm(np.cross(a, b), axis=1)
    return np.degrees(np.arctan2(cross, np.einsum("ij,ij->i", a, b)))


def streams_text(chosen: dict[str, str]) -> str:
    """``{"battery": "1", "mag": "MAG[1]"}`` → ``"battery=1,mag=MAG[1]"``: the ``--streams`` text that reads them.

    :func:`seamag.io.logs.parse_streams` reads it back to the same choices.
    """
    return ",".join(f"{role}={name}" for role, name in chosen.items())


def _rotation_deg(w: np.ndarray) -> float:
    """Angle of the rotation part of ``W`` (its polar factor ``U`` of ``W = U·P``), degrees."""
    u, _, vt = np.linalg.svd(np.asarray(w, dtype=float))
    r = u @ vt
    if np.linalg.det(r) < 0:
        return float("nan")  # a reflection: no rotation explains it
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


@dataclass(frozen=True)
class CompassFit:
    """One compass's calibration.

    Attributes
    ----------
    stream : str
        Its ``streams mag=`` choice (``MAG[1]``, ``sensor_mag:0``).
    calibration : seamag.Calibration or None
        None when the compass could not be calibrated (:attr:`flag` says why).
    decision : str
        The trust rule's word (``accept``, ``use with care``, ``refused``), or ``not calibrated``.
    rotation_deg : float or None
        Rotation part of ``W`` (vector calibrations), degrees; None for a magnitude calibration.
    flag : str or None
        Why this compass is not to be trusted for heading (its orientation), or None.
    """

    stream: str
    calibration: Any
    decision: str
    rotation_deg: float | None
    flag: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (nT, degrees)."""
        cal = self.calibration
        if cal is None:
            return {"stream": self.stream, "decision": self.decision, "flag": self.flag}
        return {
            "stream": self.stream,
            "n_samples": int(cal.metrics["n_samples"]),
            "method": cal.method,
            "rmse_before": float(cal.rmse_before),
            "rmse_after": float(cal.rmse_after),
            "offset": np.asarray(cal.offset, dtype=float).tolist(),
            "matrix": np.asarray(cal.matrix, dtype=float).tolist(),
            "decision": self.decision,
            "rotation_deg": self.rotation_deg,
            "flag": self.flag,
        }


@dataclass(frozen=True)
class CompassesResult:
    """Every compass of a log calibrated, compared and ranked.

    Attributes
    ----------
    source : str
    fits : list of CompassFit
    pairs : list of dict
        Per pair ``a``, ``b``, ``n`` (common samples), ``angle_before_deg``/``angle_after_deg``
        (median angle between the field vectors), ``angle_after_p95_deg``,
        ``magnitude_before``/``magnitude_after`` (median of |B_a| − |B_b|, nT).
    best : str or None
        The stream picked, None when every compass is flagged or refused.
    reason : str
    threshold_deg : float
    """

    source: str
    fits: list[CompassFit]
    pairs: list[dict[str, Any]] = field(default_factory=list)
    best: str | None = None
    reason: str = ""
    threshold_deg: float = ANGLE_THRESHOLD_DEG

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``source``, ``compasses``, ``consistency``, ``best``, ``reason``, ``threshold_deg``."""
        return {
            "source": self.source,
            "compasses": [f.to_dict() for f in self.fits],
            "consistency": self.pairs,
            "best": self.best,
            "reason": self.reason,
            "threshold_deg": self.threshold_deg,
        }


def _seconds(cols: dict[str, np.ndarray]) -> np.ndarray:
    if "t" in cols:
        return np.asarray(cols["t"], dtype=float)
    if "time" in cols:
        t = np.asarray(cols["time"]).astype("datetime64[ns]").astype(np.int64)
        return t * 1e-9  # seconds since 1970: the same clock for every compass
    raise InputDataError("the log has no times: compasses cannot be compared sample by sample")


def _on(t_from: np.ndarray, b: np.ndarray, t_to: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t_to, t_from, b[:, k]) for k in range(3)])


def calibrate_compasses(
    path: str | Path,
    *,
    reference: float | np.ndarray | None = None,
    field_ned: np.ndarray | None = None,
    method: str = "lm",
    streams: dict[str, str] | None = None,
    format: str | None = None,
    threshold_deg: float = ANGLE_THRESHOLD_DEG,
    **settings: Any,
) -> CompassesResult:
    """Calibrate every compass of a log, compare them, and pick the best.

    Parameters
    ----------
    path : str or Path
        A DataFlash or ULog file.
    reference : float or ndarray, optional
        The total field (nT), as :func:`seamag.calibrate` takes it.
    field_ned : ndarray, optional
        The field vector (nT, NED) for ``method="vector"`` (with the log's attitude).
    method : str
        The estimator, for every compass.
    streams : dict, optional
        The other streams' choices (attitude, battery…); ``mag`` is set per compass.
    format : str, optional
    threshold_deg : float
        Angle between two compasses' fields beyond which they disagree, degrees.
    **settings
        Passed to :func:`seamag.calibrate`.

    Returns
    -------
    CompassesResult
    """
    choices = log_compasses(path, format=format)
    tables = []
    fits: list[CompassFit] = []
    failed: dict[str, str] = {}
    for choice in choices:
        chosen = {**(streams or {}), "mag": choice}
        cols, notes = log_table(path, format=format, streams=chosen)
        b = np.column_stack([cols[f"mag_{a}_nT"] for a in "xyz"])
        att = np.column_stack([cols[k] for k in ("roll", "pitch", "heading")]) if "roll" in cols else None
        kw: dict[str, Any] = dict(settings)
        # The streams as calibrate's --streams records them, so that apply and report of the log read this
        # compass; and the rotation the readings were turned by, which the export maps back.
        info: dict[str, Any] = {"path": str(path), "name": Path(path).name, "streams": streams_text(chosen)}
        frame = frame_from_notes(notes)
        if frame:
            info["frame"] = frame
        kw["provenance"] = {"input": info}
        if method == "vector":
            if att is None:
                raise InputDataError(f"{path}: {choice} has no attitude for a vector calibration", setting="method")
            kw.update(attitude=att, field_ned=field_ned)
        # Saturated readings are left out of the fit as calibrate leaves them out (workflow.drop_saturated),
        # so that this compass's file is the calibration `calibrate --streams mag=…` writes.
        held, found = saturation_mask(b, "nT")
        if found is not None:
            if held.sum() > 0.5 * held.size:
                failed[choice] = f"{found['message']} — more than half of the samples are saturated"
                continue
            log.warning("%s: %s: %s; %d saturated samples left out of the fit", path, choice, found["message"],
                        found["count"])  # fmt: skip
            if kw.get("attitude") is not None:
                kw["attitude"] = kw["attitude"][~held]
        try:
            cal = calibrate(b[~held], reference, method=method, **kw)
        except InputDataError as exc:  # this compass's data (too few samples...): the others still count
            failed[choice] = str(exc)
            continue
        rot = _rotation_deg(cal.matrix) if method == "vector" else None
        fits.append(CompassFit(choice, cal, assess(cal).decision.value, rot))
        tables.append((_seconds(cols), b, cal.apply(b)))
    if not fits:
        raise InputDataError(
            f"{path}: no compass could be calibrated: " + "; ".join(f"{c}: {why}" for c, why in failed.items())
        )
    choices = [f.stream for f in fits]
    pairs = []
    t0 = tables[0][0]
    agree = {c: 0 for c in choices}
    after_angle: dict[tuple[int, int], float] = {}
    for i in range(len(choices)):
        for j in range(i + 1, len(choices)):
            ti, bi, ci = tables[i]
            tj, bj, cj = tables[j]
            lo, hi = max(ti[0], tj[0], t0[0]), min(ti[-1], tj[-1], t0[-1])
            grid = t0[(t0 >= lo) & (t0 <= hi)]
            if grid.size < 2:
                continue
            raw_i, raw_j = _on(ti, bi, grid), _on(tj, bj, grid)
            cal_i, cal_j = _on(ti, ci, grid), _on(tj, cj, grid)
            before, after = vector_angles(raw_i, raw_j), vector_angles(cal_i, cal_j)
            mag_b = np.linalg.norm(raw_i, axis=1) - np.linalg.norm(raw_j, axis=1)
            mag_a = np.linalg.norm(cal_i, axis=1) - np.linalg.norm(cal_j, axis=1)
            pairs.append(
                {
                    "a": choices[i],
                    "b": choices[j],
                    "n": int(grid.size),
                    "angle_before_deg": float(np.median(before)),
                    "angle_after_deg": float(np.median(after)),
                    "angle_after_p95_deg": float(np.percentile(after, 95)),
                    "magnitude_before": float(np.median(mag_b)),
                    "magnitude_after": float(np.median(mag_a)),
                }
            )
            after_angle[(i, j)] = after_angle[(j, i)] = float(np.median(after))
            if np.median(after) <= threshold_deg:
                agree[choices[i]] += 1
                agree[choices[j]] += 1
    any_agree = any(agree.values())
    flagged = []
    for k, f in enumerate(fits):
        flag = None
        others = [after_angle[(k, j)] for j in range(len(fits)) if (k, j) in after_angle]
        if f.rotation_deg is not None and not np.isnan(f.rotation_deg) and f.rotation_deg > threshold_deg:
            flag = (
                f"its calibration had to turn it by {f.rotation_deg:.0f}°: the compass is mounted rotated from "
                "what its orientation parameter says (COMPASS_ORIENTn / CAL_MAGn_ROT)"
            )
        elif others and agree[f.stream] == 0 and any_agree:
            flag = (
                f"its field points {np.median(others):.0f}° away from every other compass's after calibration, "
                "which agree with each other: its orientation parameter (COMPASS_ORIENTn / CAL_MAGn_ROT) is wrong"
            )
        elif others and not any_agree:
            flag = f"no two compasses agree within {threshold_deg:g}° after calibration: which one is wrong is unknown"
        flagged.append(CompassFit(f.stream, f.calibration, f.decision, f.rotation_deg, flag))
    flagged += [CompassFit(c, None, "not calibrated", None, f"not calibrated: {why}") for c, why in failed.items()]
    order = {c: k for k, c in enumerate(log_compasses(path, format=format))}
    flagged.sort(key=lambda f: order.get(f.stream, len(order)))
    candidates = [f for f in flagged if f.flag is None and f.decision != "refused"]
    if candidates:
        best = min(candidates, key=lambda f: float(f.calibration.rmse_after))
        n_agree = agree[best.stream]
        reason = (
            f"{best.stream}: the smallest residual after calibration ({best.calibration.rmse_after:.1f} "
            f"{best.calibration.units}) of the compasses not flagged, agreeing with {n_agree} other(s) within "
            f"{threshold_deg:g}°; the trust rule says {best.decision}"
        )
        best_name: str | None = best.stream
    else:
        best_name, reason = None, "every compass is flagged or refused: none to pick"
    return CompassesResult(str(path), flagged, pairs, best_name, reason, threshold_deg)
