"""The trust rule: when a calibration may not be used (``--strict``, batch, live, report verdicts).

One place for the rule every command applies. A calibration is *refused*
(never written, whatever the options) when it is outside the physical region
(:mod:`seamag._region`); under ``--strict`` it is also *not trustworthy* when
its optimiser did not converge, when the mirror offset of a single-axis
rotation was chosen by plausibility alone, or when parameters that matter at
the survey attitudes (or, without those, any parameters) are undetermined.
"""

from __future__ import annotations

import math

__all__ = ["refusal", "trust_problems"]


def refusal(cal) -> list[str]:
    """Why ``cal`` must not be written or applied at all (empty: it may)."""
    return list(cal.fit.get("refused") or [])


def trust_problems(cal, survey_check: dict | None = None) -> list[str]:
    """Why ``cal`` is not trustworthy under ``--strict`` (empty: trustworthy).

    Parameters
    ----------
    cal : Calibration
    survey_check : dict, optional
        :func:`seamag.attitude_uncertainty` at the survey attitudes
        (``cal.uncertainty["survey_attitudes"]`` by default).

    Returns
    -------
    list of str
        Plain-language reasons.
    """
    if survey_check is None:
        survey_check = cal.uncertainty.get("survey_attitudes")
    problems = [f"outside the physical region: {r}" for r in refusal(cal)]
    # A fit that stops only because it drifts along undetermined directions is judged by the
    # survey check when there is one: those directions may not matter at the survey attitudes.
    drifting = cal.fit.get("status") in (0, -2) and bool(cal.identifiability.get("weak_directions"))
    if not problems and not cal.success and not (drifting and survey_check is not None):
        problems.append(f"{cal.method} did not converge ({cal.fit.get('message', '')})")
    ambiguity = cal.identifiability.get("ambiguity") or {}
    if ambiguity.get("resolved_by") == "plausibility":
        problems.append(
            "single-axis rotation: the offset has two roots and the choice rests on plausibility alone "
            "(give --site/--date or --field-ned so the field's down component decides)"
        )
    if survey_check is not None:
        limit = max(cal.rmse_after, 1e-12)
        worst = survey_check["total_std_max"]
        if not math.isfinite(worst) or worst > limit:
            problems.append(
                f"at the survey attitudes (pitch ±{survey_check['pitch_deg']:g}°, roll ±{survey_check['roll_deg']:g}°) "
                f"the corrected total field is uncertain by up to {worst:.3g} {cal.units} (1σ), more than the "
                f"calibration residual {limit:.3g} {cal.units}: parameters that matter there are undetermined"
            )
    elif cal.identifiability.get("weak_directions"):
        problems.append("parameters are undetermined by the manoeuvre (see identifiability)")
    return problems
