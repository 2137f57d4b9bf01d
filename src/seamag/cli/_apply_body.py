"""``seamag apply``'s work: a calibration file applied to a record, streamed in chunks.

Its options and help are declared in :mod:`seamag.cli._apply` (click alone: ``--help`` imports no numpy).
"""

from __future__ import annotations

import logging
import math

from ..io import plan_outputs
from ..workflow import apply_file, calibration_for, departure_warning, repeated_verdict
from ..workflow._verdict import says_wrong

log = logging.getLogger("seamag")


def run(
    calibration, input, output, columns, drop_missing, piece, streams, units, delimiter, decimal, overwrite
) -> None:
    """The command's work (``seamag apply --help`` says what it does)."""
    plan_outputs(inputs=[calibration, input], outputs=[output], overwrite=overwrite)
    cal = calibration_for(calibration, input, piece=piece)
    verdict = speak_up(cal, calibration)
    applied = apply_file(
        cal, input, output, columns=columns, units=units, delimiter=delimiter, decimal=decimal,
        allow_missing=drop_missing, overwrite=overwrite, streams=streams, calibration=calibration,
    )  # fmt: skip
    log.info("wrote %s", output)
    expected = verdict.expected.total if verdict.expected is not None else math.nan
    warning = departure_warning(cal, applied, expected=expected, name=input)
    if warning is not None:  # a statement that the output is wrong, not progress: said even under -q
        log.error("%s", warning)


def speak_up(cal, calibration: str):
    """Repeat on stderr what the trust rule holds against ``cal`` (:func:`seamag.workflow.repeated_verdict`).

    A reject's first line is logged as an error, so ``-q`` (which hides progress) does not hide it.
    """
    verdict, lines = repeated_verdict(cal, calibration)
    for k, line in enumerate(lines):
        log.log(logging.ERROR if k == 0 and says_wrong(verdict) else logging.WARNING, "%s", line)
    return verdict
