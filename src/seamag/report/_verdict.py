"""Verdicts: one per method, the selected calibration, the card at the top, the scorecard.

Built on the core's words, never beside them: the fit's state
(``Calibration.fit["state"]``, the vocabulary of
:data:`seamag.estimators._base.STATES`), the physical region
(:mod:`seamag._region`, via ``fit["refused"]``), the trust rule
(:func:`seamag._trust.trust_problems`) and the uncertainty propagated to
other attitudes (:mod:`seamag._uncertainty`). What this module adds is the
judgement a surveyor asks for:

**Method verdicts.** A stochastic search that spent its budget
(``budget-spent``) is compared with the best converged local optimum on the
same record: above it by more than :data:`OPTIMUM_TOLERANCE` it is "budget
spent above the optimum" and its ± (a linearisation at a point that is not
a minimum) is not shown as valid; within it, "budget spent, at the optimum".
``ellipsoid-segmented``'s stitched per-segment output is several corrections,
not one that ``apply`` can use, so it is never selected.

**The selected calibration** is the best *trustworthy, applicable* result:
never refused, failed, stopped or stitched; among the rest the lowest error
(held-out when every candidate has a held-out score, else on this record);
``lm`` is preferred when it is within :data:`OPTIMUM_TOLERANCE` of that
(a closed-form ellipsoid that is 0.1 % lower in-sample is not a better
calibration). Candidates without trust problems come first.

**The card**: accept, use with care or reject, the reasons, the number that
matters (the predicted error at the survey attitudes, held-out errors when
there are some) and what to do next. See ``docs/report.md`` for the rules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .._trust import refusal, trust_problems
from ._format import Numbers, deg, pct

__all__ = [
    "MethodVerdict",
    "method_verdicts",
    "calibration_verdicts",
    "fit_state",
    "Selection",
    "select_calibration",
    "Verdict",
    "card_verdict",
    "ScoreRow",
    "scorecard",
    "OPTIMUM_TOLERANCE",
    "SURVEY_TILT_DEG",
    "STATE_WORDS",
]

#: Relative RMSE difference treated as "the same optimum" (within the noise of the comparison).
OPTIMUM_TOLERANCE = 0.01
#: Default survey attitudes of the card's prediction: pitch and roll within ± this, every heading (degrees).
SURVEY_TILT_DEG = 10.0
#: Predicted (or held-out) error over in-sample error above which the card says "not valid beyond".
EXTRAPOLATION_RATIO = 2.0

#: The core's states in words for tables (the terminal prints the same words).
STATE_WORDS = {
    "converged": "converged",
    "budget-spent": "budget spent",
    "iteration-limit": "iteration limit reached",
    "stopped": "stopped at the physical region's edge",
    "failed": "failed",
    "refused": "refused (outside the physical region)",
}


def fit_state(cal) -> str:
    """The fit's state in the core's vocabulary (derived from ``status`` for files that predate it)."""
    state = (cal.fit or {}).get("state")
    if state:
        return str(state)
    if refusal(cal):
        return "refused"
    status = int((cal.fit or {}).get("status", 1))
    return "converged" if status > 0 else {0: "iteration-limit", -2: "stopped"}.get(status, "failed")


@dataclass(frozen=True)
class MethodVerdict:
    """How far one method's result can be used.

    Attributes
    ----------
    label : str
        Display name (``lm``, ``lm #2`` …).
    state : str
        The core's state (:data:`STATE_WORDS`).
    level : {"ok", "care", "bad"}
        Green, amber, red.
    words : str
        Short verdict for tables and the terminal.
    reasons : tuple of str
        The longer why, in plain words.
    std_valid : bool
        Whether its ± (linearised covariance) may be shown as valid.
    selectable : bool
        Whether it may be the selected calibration.
    """

    label: str
    state: str
    level: str
    words: str
    reasons: tuple[str, ...] = ()
    std_valid: bool = True
    selectable: bool = True

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {
            "label": self.label,
            "state": self.state,
            "level": self.level,
            "words": self.words,
            "reasons": list(self.reasons),
            "std_valid": self.std_valid,
            "selectable": self.selectable,
        }


def _weak(cal) -> list[str]:
    from ._analysis import unique_weak_directions

    return unique_weak_directions((cal.identifiability or {}).get("weak_directions") or [])


def method_verdicts(methods, nums: Numbers) -> list[MethodVerdict]:
    """The verdict of every method applied to the record.

    Parameters
    ----------
    methods : list of MethodView
        From :func:`seamag.report._analysis.prepare` (``label``, ``cal``, ``rmse``, ``stitched``).
    nums : Numbers
        Number formatting of the record.

    Returns
    -------
    list of MethodVerdict
        In the order given.
    """

    def local(states):
        return [
            m
            for m in methods
            if fit_state(m.cal) in states and not m.stitched and math.isfinite(m.rmse) and not refusal(m.cal)
        ]

    # The optimum a search is compared with: the best converged method, else the best that ran out of
    # iterations (a local method at its iteration limit is still far nearer the minimum than a short search).
    reference = local(("converged",)) or local(("iteration-limit",))
    best_local = min(reference, key=lambda m: m.rmse) if reference else None
    optimum = best_local.rmse if best_local is not None else math.nan
    reached = "converged to" if best_local is not None and fit_state(best_local.cal) == "converged" else "reached"
    out = []
    for m in methods:
        state = fit_state(m.cal)
        weak = _weak(m.cal)
        reasons: list[str] = []
        level, std_valid, selectable = "ok", True, True
        words = STATE_WORDS.get(state, state)
        if state == "refused":
            level, std_valid, selectable = "bad", False, False
            reasons += refusal(m.cal)
        elif state == "failed":
            level, std_valid, selectable = "bad", False, False
            reasons.append(str(m.cal.fit.get("message", "the method could not produce an estimate")))
        elif state == "stopped":
            level, std_valid, selectable = "bad", False, False
            reasons.append(str(m.cal.fit.get("message", "")))
        elif state == "iteration-limit":
            level = "care"
            reasons.append(
                "the iteration limit was reached before the convergence test passed: the estimate may not be "
                "exactly the minimum (its ± is that of the last iterate)"
            )
        elif state == "budget-spent":
            if not math.isfinite(optimum) or best_local is None:
                level, std_valid = "care", False
                words = "budget spent, no converged method to compare with"
                reasons.append(
                    "a stochastic search stops when its budget is spent, not when it reaches the minimum; no "
                    "converged method on this record shows where the minimum is, so its ± is not valid"
                )
            elif m.rmse > optimum * (1 + OPTIMUM_TOLERANCE):
                level, std_valid = "care", False
                words = "budget spent above the optimum"
                reasons.append(
                    f"it spent its budget at an RMSE of {nums.error(m.rmse)} {nums.units}, above the "
                    f"{nums.error(optimum)} {nums.units} that {best_local.label} {reached}: it is not at the "
                    "minimum, so its ± (a linearisation at a minimum) is not valid"
                )
            else:
                words = "budget spent, at the optimum"
                reasons.append(
                    f"it spent its budget, within {pct(100 * OPTIMUM_TOLERANCE)} % of the optimum that "
                    f"{best_local.label} {reached}"
                )
        if m.stitched:
            level = "bad" if level == "bad" else "care"
            selectable = False
            words += "; stitched segments"
            reasons.append(
                "its output on this record is stitched from one correction per segment: it is not one "
                "correction that apply can use"
            )
        if weak and level != "bad":
            level = "care"
            words += f"; {len(weak)} weakly determined combination{'s' if len(weak) > 1 else ''}"
            reasons.append(
                "the manoeuvre does not determine some parameters (see Identifiability): valid near the "
                "manoeuvre's attitudes only"
            )
        out.append(MethodVerdict(m.label, state, level, words, tuple(reasons), std_valid, selectable))
    return out


@dataclass(frozen=True)
class _Stored:
    """A calibration seen through its stored metrics (no record at hand): what method_verdicts reads."""

    label: str
    cal: object
    rmse: float
    stitched: bool = False


def calibration_verdicts(calibrations) -> list[MethodVerdict]:
    """:func:`method_verdicts` from the calibrations alone (their stored ``rmse_after``), for the terminal.

    The words are the report's, so a terminal table and the page say the same of each method.

    >>> import numpy as np
    >>> from seamag import Calibration
    >>> lm = Calibration(np.eye(3), np.zeros(3), metrics={"rmse_after": 2.9}, fit={"state": "converged"})
    >>> ga = Calibration(np.eye(3), np.zeros(3), method="ga", metrics={"rmse_after": 4.2},
    ...                  fit={"state": "budget-spent"})
    >>> [v.words for v in calibration_verdicts([lm, ga])]
    ['converged', 'budget spent above the optimum']
    """
    from ._analysis import _labels

    cals = list(calibrations)
    units = cals[0].units if cals else "nT"
    field = float((cals[0].reference or {}).get("total") or 1.0) if cals else 1.0
    views = [
        _Stored(label, c, float(c.metrics.get("rmse_after", math.nan)), bool((c.fit or {}).get("segments")))
        for label, c in zip(_labels(cals), cals)
    ]
    return method_verdicts(views, Numbers(units, field))


@dataclass(frozen=True)
class Selection:
    """The selected calibration and why.

    Attributes
    ----------
    index : int or None
        Position in the list of methods; None when none may be selected.
    why : str
        The reason, in words.
    score : str
        Which error ranked the candidates (``"held-out"`` or ``"this record"``).
    """

    index: int | None
    why: str
    score: str = "this record"


def _holdout_rmse(cal) -> float:
    ho = (cal.metrics or {}).get("holdout") or {}
    value = ho.get("rmse")
    return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else math.nan


def select_calibration(methods, verdicts: list[MethodVerdict], nums: Numbers) -> Selection:
    """Choose the calibration a surveyor should apply (module notes: the rule).

    Parameters
    ----------
    methods : list of MethodView
    verdicts : list of MethodVerdict
        From :func:`method_verdicts`, same order.
    nums : Numbers

    Returns
    -------
    Selection
    """
    cands = [i for i, v in enumerate(verdicts) if v.selectable and math.isfinite(methods[i].rmse)]
    if not cands:
        return Selection(None, "no method gave a result that can be applied: " + _why_none(methods, verdicts))

    # Finished ones first: converged (or a search at the optimum), then the rest (iteration limit,
    # a search above the optimum).
    def finished(i: int) -> bool:
        return verdicts[i].std_valid and verdicts[i].state in ("converged", "budget-spent")

    pool = [i for i in cands if finished(i)] or cands
    held = [_holdout_rmse(methods[i].cal) for i in pool]
    use_held = all(math.isfinite(h) for h in held) and len(pool) > 1
    score = {i: (h if use_held else methods[i].rmse) for i, h in zip(pool, held)}
    best = min(pool, key=lambda i: score[i])
    where = "held-out time blocks" if use_held else "this record"
    lm = next((i for i in pool if methods[i].cal.method == "lm" and methods[i].label == "lm"), None)
    others = [f"{methods[i].label} ({verdicts[i].words})" for i in cands if i not in pool]
    if lm is not None and lm != best and score[lm] <= score[best] * (1 + OPTIMUM_TOLERANCE):
        why = (
            f"lm reached an RMSE of {nums.error(score[lm])} {nums.units} on {where}, within "
            f"{pct(100 * OPTIMUM_TOLERANCE)} % of the lowest ({methods[best].label}, {nums.error(score[best])} "
            f"{nums.units}): within the noise, lm (maximum likelihood, with a covariance) is preferred"
        )
        chosen = lm
    else:
        chosen = best
        v = verdicts[best]
        among = ", ".join(methods[i].label for i in pool)
        why = (
            f"{methods[best].label} ({v.words}) has the lowest RMSE on {where}, {nums.error(score[best])} "
            f"{nums.units}" + (f", among {among}" if len(pool) > 1 else "")
        )
    excluded = [methods[i].label for i, v in enumerate(verdicts) if not v.selectable]
    if excluded:
        why += "; not eligible: " + ", ".join(
            f"{methods[i].label} ({verdicts[i].words})" for i, v in enumerate(verdicts) if not v.selectable
        )
    if others:
        why += "; ranked after the converged ones: " + ", ".join(others)
    return Selection(chosen, why, where)


def _why_none(methods, verdicts) -> str:
    return "; ".join(f"{m.label}: {v.words}" for m, v in zip(methods, verdicts)) or "no calibration given"


@dataclass(frozen=True)
class Verdict:
    """The card at the top of the page.

    Attributes
    ----------
    decision : {"accept", "use with care", "reject"}
    headline : str
        One sentence.
    selected : str or None
        Label of the selected calibration.
    state : str or None
        Its fit state.
    why_selected : str
    reasons : list of str
        Why this decision (plain words; the trust rule's problems among them).
    numbers : list of (str, str)
        The numbers that matter: (what, value with unit).
    next_steps : list of str
    trust_problems : list of str
        :func:`seamag._trust.trust_problems` of the selected calibration, as the JSON would say.
    valid_beyond_manoeuvre : bool or None
        Whether the calibration holds beyond the manoeuvre's tilt (None: not known).
    predicted : dict or None
        ``tilt_deg``, ``total_std_max``, ``total_std_rms`` (units) at the survey attitudes.
    manoeuvre_tilt_deg : float or None
        The largest tilt (roll or pitch) of the manoeuvre, 99th percentile (degrees).
    """

    decision: str
    headline: str
    selected: str | None
    state: str | None
    why_selected: str
    reasons: list[str] = field(default_factory=list)
    numbers: list[tuple[str, str]] = field(default_factory=list)
    next_steps: list[str] = field(default_factory=list)
    trust_problems: list[str] = field(default_factory=list)
    valid_beyond_manoeuvre: bool | None = None
    predicted: dict | None = None
    manoeuvre_tilt_deg: float | None = None

    @property
    def level(self) -> str:
        """``ok``, ``care`` or ``bad`` (the card's colour)."""
        return {"accept": "ok", "use with care": "care"}.get(self.decision, "bad")

    def to_dict(self) -> dict:
        """JSON-ready dict (the page's ``verdict.json`` download)."""
        from .._calibration import _jsonable

        return _jsonable(
            {
                "decision": self.decision,
                "headline": self.headline,
                "selected": self.selected,
                "state": self.state,
                "why_selected": self.why_selected,
                "reasons": self.reasons,
                "numbers": [{"what": k, "value": v} for k, v in self.numbers],
                "next_steps": self.next_steps,
                "trust_problems": self.trust_problems,
                "valid_beyond_manoeuvre": self.valid_beyond_manoeuvre,
                "predicted": self.predicted,
                "manoeuvre_tilt_deg": self.manoeuvre_tilt_deg,
            }
        )


def manoeuvre_tilt(attitude, corrected) -> tuple[float | None, str]:
    """Largest tilt of the manoeuvre (99th percentile of |roll| and |pitch|, degrees) and its source.

    Without attitude, the spread of the corrected field's elevation in the sensor frame
    stands in for it (the tilt changes the field's elevation by as much).
    """
    if attitude is not None and np.isfinite(attitude[:, :2]).any():
        tilt = np.abs(attitude[:, :2])
        tilt = tilt[np.isfinite(tilt)]
        return float(np.percentile(tilt, 99)), "roll and pitch of the attitude data"
    v = np.asarray(corrected, dtype=float)
    v = v[np.all(np.isfinite(v), axis=1)]
    if v.shape[0] < 2:
        return None, ""
    el = np.degrees(np.arcsin(np.clip(v[:, 2] / np.linalg.norm(v, axis=1), -1.0, 1.0)))
    spread = float(np.percentile(el, 99.5) - np.percentile(el, 0.5)) / 2
    return spread, "half the range of the field's elevation in the sensor frame (no attitude data)"


def predicted_error(cal, field_ned, tilt_deg: float) -> dict | None:
    """First-order predicted 1σ error of the corrected total field at pitch and roll within ±tilt, all headings.

    ``cal.uncertainty["survey_attitudes"]`` (``calibrate --survey-attitudes``) when recorded, else
    :func:`seamag.attitude_uncertainty` at ``field_ned``; None without a field vector or covariance.
    """
    recorded = (cal.uncertainty or {}).get("survey_attitudes")
    if isinstance(recorded, dict) and "total_std_max" in recorded:
        return {
            "pitch_deg": float(recorded.get("pitch_deg", tilt_deg)),
            "roll_deg": float(recorded.get("roll_deg", tilt_deg)),
            "total_std_max": float(recorded["total_std_max"]),
            "total_std_rms": float(recorded.get("total_std_rms", math.nan)),
            "source": "recorded by calibrate --survey-attitudes",
        }
    if field_ned is None:
        return None
    from .._uncertainty import attitude_uncertainty

    try:
        res = attitude_uncertainty(cal, field_ned, pitch_deg=tilt_deg, roll_deg=tilt_deg)
    except (ValueError, np.linalg.LinAlgError, FloatingPointError):
        return None
    return {
        "pitch_deg": float(tilt_deg),
        "roll_deg": float(tilt_deg),
        "total_std_max": float(res["total_std_max"]),
        "total_std_rms": float(res["total_std_rms"]),
        "source": "the calibration's covariance propagated to those attitudes (first order)",
    }


def card_verdict(
    methods,
    verdicts: list[MethodVerdict],
    selection: Selection,
    nums: Numbers,
    *,
    attitude=None,
    field_ned=None,
    survey_tilt_deg: float = SURVEY_TILT_DEG,
    checks: list[dict] | None = None,
    coverage_percent: float | None = None,
) -> Verdict:
    """Accept, use with care or reject (module notes; ``docs/report.md``, "The verdict card").

    Parameters
    ----------
    methods, verdicts, selection
        As from :func:`method_verdicts` and :func:`select_calibration`.
    nums : Numbers
    attitude : ndarray, shape (n, 3), optional
        Roll, pitch, heading of the record (degrees).
    field_ned : array_like, shape (3,), optional
        Reference field vector (NED, data units) for the prediction at the survey attitudes.
    survey_tilt_deg : float
        The survey attitudes: pitch and roll within ± this, every heading.
    checks : list of dict, optional
        Checks on other data: ``name``, ``rmse`` (this calibration), optionally ``true_rmse``
        (the true correction's, on simulated data) and ``what`` (the attitudes, in words).
    coverage_percent : float, optional
        Percent of the 72 direction cells the record covers.
    """
    u = nums.units
    if selection.index is None:
        return Verdict(
            "reject",
            "Reject: no calibration from this record can be applied.",
            None,
            None,
            selection.why,
            reasons=[
                f"{m.label}: {v.words}" + (f" — {v.reasons[0]}" if v.reasons else "") for m, v in zip(methods, verdicts)
            ],
            next_steps=[
                "repeat the calibration manoeuvre: turn through every heading with pitch and roll changes of "
                "±20° or more (or tumble the sensor on deck), then calibrate again",
                "check the input: units, the sign and order of the x, y, z columns, and the reference field",
            ],
        )
    mv, v = methods[selection.index], verdicts[selection.index]
    cal = mv.cal
    problems = trust_problems(cal)
    weak = _weak(cal)
    reasons: list[str] = []
    numbers: list[tuple[str, str]] = []
    steps: list[str] = []
    decision = "accept"
    numbers.append(("error on this record (RMS of |B| − F)", f"{nums.error(mv.rmse)} {u}"))
    tilt, tilt_source = manoeuvre_tilt(attitude, mv.corrected)
    pred = predicted_error(cal, field_ned, survey_tilt_deg)
    valid_beyond: bool | None = None
    limit = max(mv.rmse, 1e-300)
    if pred is not None:
        where = (
            f"pitch ±{deg(pred['pitch_deg'])}°, roll ±{deg(pred['roll_deg'])}°"
            if pred["pitch_deg"] != pred["roll_deg"]
            else f"±{deg(pred['pitch_deg'])}° of tilt"
        )
        numbers.append(
            (f"predicted error at {where}, every heading (1σ, largest)", f"{nums.error(pred['total_std_max'])} {u}")
        )
        valid_beyond = math.isfinite(pred["total_std_max"]) and pred["total_std_max"] <= EXTRAPOLATION_RATIO * limit
    else:
        gap = (cal.uncertainty or {}).get("coverage_gap") or {}
        if gap.get("covered_std") is not None:
            numbers.append(
                ("predicted error at the manoeuvre's attitudes (1σ)", f"{nums.error(gap['covered_std'])} {u}")
            )
        bins = gap.get("total_std") or []
        if len(bins) >= 4 and bins[3] is not None:
            numbers.append(("predicted error 10–20° outside them (1σ)", f"{nums.error(bins[3])} {u}"))
            valid_beyond = math.isfinite(bins[3]) and bins[3] <= EXTRAPOLATION_RATIO * limit
        elif gap.get("per_degree") is None and gap:
            valid_beyond = True  # the data cover every direction
    held = (cal.metrics or {}).get("holdout") or {}
    if isinstance(held.get("rmse"), (int, float)) and math.isfinite(held["rmse"]):
        numbers.append(
            (f"held-out time blocks ({len(held.get('blocks') or [])} blocks)", f"{nums.error(held['rmse'])} {u}")
        )
        if held["rmse"] > 5 * limit:
            decision = "reject"
            reasons.append(
                f"on time blocks it was not fitted to its error is {nums.error(held['rmse'])} {u}, "
                f"{sig_ratio(held['rmse'], limit)}× its error on this record: it does not predict other data"
            )
        elif held["rmse"] > EXTRAPOLATION_RATIO * limit:
            decision = "use with care"
            reasons.append(
                f"on held-out time blocks the error is {nums.error(held['rmse'])} {u}, "
                f"{sig_ratio(held['rmse'], limit)}× the in-sample {nums.error(mv.rmse)} {u}"
            )
    worst_check = None
    for c in checks or []:
        if c.get("rmse") is None or not math.isfinite(float(c["rmse"])):
            continue
        text = f"{nums.error(c['rmse'])} {u}"
        if c.get("true_rmse") is not None:
            text += f" (true correction {nums.error(c['true_rmse'])} {u})"
        numbers.append((f"check on {c['name']}" + (f" ({c['what']})" if c.get("what") else ""), text))
        ref = float(c.get("true_rmse") or limit)
        ratio = float(c["rmse"]) / max(ref, 1e-300)
        if worst_check is None or ratio > worst_check[0]:
            worst_check = (ratio, c)
    if worst_check is not None and worst_check[0] > EXTRAPOLATION_RATIO:
        ratio, c = worst_check
        valid_beyond = False if valid_beyond is None or c.get("outside_manoeuvre", True) else valid_beyond
        reasons.append(
            f"on {c['name']} its error is {nums.error(c['rmse'])} {u}, {sig_ratio(ratio, 1)}× "
            + ("the true correction's" if c.get("true_rmse") is not None else "its error on this record")
        )
    if weak:
        valid_beyond = False
        reasons.append(
            "the manoeuvre does not determine "
            + ("; ".join(weak) if len(weak) <= 2 else f"{len(weak)} combinations of parameters (see Identifiability)")
        )
    if v.level == "care" and not weak:
        reasons += list(v.reasons)
    ambiguity = (cal.identifiability or {}).get("ambiguity") or {}
    if ambiguity.get("resolved_by") == "plausibility":
        decision = "use with care" if decision == "accept" else decision
        reasons.append(
            "single-axis rotation: the offset has two roots and the choice rests on plausibility alone "
            "(give --site/--date or --field-ned)"
        )
    tilt_text = f"±{deg(tilt)}°" if tilt is not None else "its attitudes"
    if valid_beyond is False:
        decision = "use with care" if decision == "accept" else decision
        headline = (
            f"Use {mv.label} with care: the calibration is not valid beyond the manoeuvre's tilt ({tilt_text}"
            + (f", {tilt_source}" if tilt is not None and "attitude" not in tilt_source else "")
            + ")."
        )
        if pred is not None:
            headline += (
                f" At ±{deg(pred['pitch_deg'])}° of tilt the predicted error is up to "
                f"{nums.error(pred['total_std_max'])} {u} (1σ), against {nums.error(mv.rmse)} {u} on the manoeuvre."
            )
        steps.append(
            f"use it only on data within the manoeuvre's tilt ({tilt_text}), or where the predicted error above "
            "is acceptable"
        )
        steps.append(
            str(
                (cal.identifiability or {}).get("advice")
                or "to calibrate for larger tilts, tilt the vehicle during the calibration: pitch and roll of ±20° "
                "or more over all headings, or tumble the sensor on deck"
            )
        )
        steps.append("or fix the matrix from a lab calibration (--fix-matrix) and estimate the offset only")
    elif v.level == "care" or decision == "use with care":
        decision = "use with care" if decision != "reject" else decision
        headline = f"Use {mv.label} with care: {v.words}." if decision != "reject" else ""
        steps.append("check it on other data before survey use (seamag report CAL.json OTHER.csv -o check.html)")
    else:
        headline = ""
    if decision == "reject":
        headline = f"Reject {mv.label}: it does not predict data it was not fitted to."
        steps = [
            "repeat the calibration with more varied attitudes (tilt and all headings), or fix the matrix from a lab "
            "calibration (--fix-matrix)"
        ]
    if decision == "accept":
        headline = f"Accept {mv.label}: {nums.error(mv.rmse)} {u} RMS on this record" + (
            f"; at ±{deg(pred['pitch_deg'])}° of tilt its own uncertainty adds at most "
            f"{nums.error(pred['total_std_max'])} {u} (1σ)."
            if pred is not None
            else "."
        )
        steps.append("apply it to the survey: seamag apply CAL.json SURVEY.csv -o SURVEY.corrected.csv")
        steps.append("calibrate again after changes to the vehicle's payload, batteries or sensor mounting")
    ref = (cal.reference or {}).get("kind")
    if ref == "estimated":
        reasons.append(
            "no reference field was given: the calibration corrects shape and offset, not the absolute scale "
            "(give --site/--date or --reference for survey totals)"
        )
    if coverage_percent is not None:
        numbers.append(("direction coverage", f"{pct(coverage_percent)} % of 72 cells"))
    return Verdict(
        decision,
        headline,
        mv.label,
        fit_state(cal),
        selection.why,
        reasons=reasons,
        numbers=numbers,
        next_steps=steps,
        trust_problems=problems,
        valid_beyond_manoeuvre=valid_beyond,
        predicted=pred,
        manoeuvre_tilt_deg=tilt,
    )


def sig_ratio(a: float, b: float) -> str:
    """``a / b`` with two significant digits."""
    from ._format import sig

    return sig(a / b if b else math.inf, 2, whole_from=100.0)


@dataclass(frozen=True)
class ScoreRow:
    """One row of the quality scorecard.

    Attributes
    ----------
    item : str
    value : str
        The measured value, formatted.
    threshold : str
        What counts as good and fair, in words.
    rating : {"good", "fair", "poor", "n/a"}
    """

    item: str
    value: str
    threshold: str
    rating: str


#: Scorecard thresholds (``docs/report.md``): (good if at most/least, fair if at most/least).
COVERAGE_GOOD_PCT, COVERAGE_FAIR_PCT = 70.0, 30.0
FIT_GOOD_PCT, FIT_FAIR_PCT = 0.5, 2.0
PREDICT_GOOD_RATIO, PREDICT_FAIR_RATIO = 2.0, 5.0


def scorecard(
    mv, verdict: MethodVerdict, card: Verdict, nums: Numbers, coverage_percent: float, field: float
) -> list[ScoreRow]:
    """The thresholded quality scorecard of the selected calibration (MotionCal-style)."""
    rows = []
    gaps = 100.0 - coverage_percent
    rate = (
        "good" if coverage_percent >= COVERAGE_GOOD_PCT else "fair" if coverage_percent >= COVERAGE_FAIR_PCT else "poor"
    )
    rows.append(
        ScoreRow(
            "coverage gaps",
            f"{pct(gaps)} % of 72 direction cells empty",
            f"good ≤ {pct(100 - COVERAGE_GOOD_PCT)} %, fair ≤ {pct(100 - COVERAGE_FAIR_PCT)} %",
            rate,
        )
    )
    rel = 100.0 * mv.rmse / field if field else math.nan
    rate = (
        "n/a"
        if not math.isfinite(rel)
        else "good"
        if rel <= FIT_GOOD_PCT
        else "fair"
        if rel <= FIT_FAIR_PCT
        else "poor"
    )
    rows.append(
        ScoreRow(
            "fit error",
            f"{nums.error(mv.rmse)} {nums.units} ({pct(rel)} % of the field)",
            f"good ≤ {pct(FIT_GOOD_PCT)} %, fair ≤ {pct(FIT_FAIR_PCT)} %",
            rate,
        )
    )
    weak = _weak(mv.cal)
    rows.append(
        ScoreRow(
            "weak directions",
            "none" if not weak else f"{len(weak)} weakly determined combination{'s' if len(weak) > 1 else ''}",
            "good: none",
            "good" if not weak else "poor",
        )
    )
    rows.append(
        ScoreRow(
            "convergence",
            verdict.words.split(";")[0],
            "good: converged (or a search at the optimum)",
            "good"
            if verdict.std_valid and verdict.state in ("converged", "budget-spent")
            else "fair"
            if verdict.state in ("iteration-limit", "budget-spent")
            else "poor",
        )
    )
    ratios = []
    label = None
    if card.predicted is not None and math.isfinite(card.predicted["total_std_max"]):
        ratios.append(card.predicted["total_std_max"] / max(mv.rmse, 1e-300))
        label = (
            f"predicted at ±{deg(card.predicted['pitch_deg'])}° tilt "
            f"{nums.error(card.predicted['total_std_max'])} {nums.units}"
        )
    elif card.predicted is not None:
        ratios.append(math.inf)
        label = "predicted error at the survey attitudes undetermined"
    gap = (mv.cal.uncertainty or {}).get("coverage_gap") or {}
    bins = gap.get("total_std") or []
    if card.predicted is None and len(bins) >= 4 and bins[3] is not None and math.isfinite(bins[3]):
        ratios.append(bins[3] / max(mv.rmse, 1e-300))
        label = f"predicted 10–20° outside the manoeuvre's directions {nums.error(bins[3])} {nums.units}"
    held = (mv.cal.metrics or {}).get("holdout") or {}
    if isinstance(held.get("rmse"), (int, float)) and math.isfinite(held["rmse"]):
        ratios.append(held["rmse"] / max(mv.rmse, 1e-300))
        label = (label + "; " if label else "") + f"held-out {nums.error(held['rmse'])} {nums.units}"
    if ratios:
        worst = max(ratios)
        rate = "good" if worst <= PREDICT_GOOD_RATIO else "fair" if worst <= PREDICT_FAIR_RATIO else "poor"
        rows.append(
            ScoreRow(
                "predicted / held-out error",
                f"{label} ({sig_ratio(worst, 1)}× the fit error)" if math.isfinite(worst) else label,
                f"good ≤ {sig_ratio(PREDICT_GOOD_RATIO, 1)}× the fit error, fair ≤ {sig_ratio(PREDICT_FAIR_RATIO, 1)}×",
                rate,
            )
        )
    else:
        rows.append(
            ScoreRow("predicted / held-out error", "not available (no field vector, no held-out check)", "—", "n/a")
        )
    return rows
