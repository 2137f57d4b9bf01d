"""``seamag report``'s work: the HTML report of one or more calibrations applied to a record.

Its options and help are declared in :mod:`seamag.cli._report` (click alone: ``--help`` imports no numpy).
"""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path

from .._units import canonical_unit, check_data_units
from ..errors import UsageError
from ..io import output_set, plan_outputs
from ..report import parse_meta, write_report
from ..workflow import calibration_for, read_record
from ._progress import report_progress, status

log = logging.getLogger("seamag")


def run(
    ctx,
    calibrations,
    input,
    output,
    png_dir,
    columns,
    reference,
    title,
    meta,
    survey_tilt,
    noise,
    holdout,
    table_interval,
    convergence_axis,
    drop_missing,
    streams,
    units,
    delimiter,
    decimal,
    overwrite,
) -> None:
    """The command's work (``seamag report --help`` says what it does)."""
    fields = parse_meta(meta)
    plan_outputs(inputs=[*calibrations, input], outputs=[output], overwrite=overwrite)
    cals = [calibration_for(p, input, single=True) for p in calibrations]  # per-dive: INPUT's dive
    cal_units = {canonical_unit(c.units) for c in cals}
    if len(cal_units) > 1:
        raise UsageError(f"the calibrations use different units ({', '.join(sorted(cal_units))}); report them apart")
    ref = _reference_of(cals, reference)
    fitted = ((cals[0].provenance or {}).get("input") or {}).get("streams")
    with status(ctx, f"reading {input}"):
        record = read_record(
            input, columns=columns, units=units, delimiter=delimiter, decimal=decimal, allow_missing=drop_missing,
            streams=streams, fitted_streams=fitted, calibrations=cals,
        )  # fmt: skip
    survey, terms = record.survey, record.terms  # terms: the --state/--temperature columns the calibrations need
    check_data_units(cals[0].units, survey, reference_total=ref, calibration=calibrations[0], data=input)
    progress = report_progress(ctx)
    with (
        status(ctx, "rendering the report") if progress is None else contextlib.nullcontext(),
        output_set(),  # the HTML and the --png figures land together, or none of them
    ):
        path = write_report(
            output,
            b_raw=survey.b,
            calibrations=cals,
            reference=ref,
            t_s=survey.t_s,
            attitude=survey.attitude,
            title=title,
            input_name=Path(input).name,
            overwrite=overwrite,
            png_dir=png_dir,
            table_interval_s=table_interval,
            convergence_axis=convergence_axis,
            input_info=record.info,
            meta=fields,
            survey_tilt_deg=survey_tilt,
            noise=noise,
            holdout=holdout,
            calibration_files=list(calibrations),
            progress=progress,
            terms=terms,
        )
    if path.is_file():  # not '-', a FIFO or a device
        log.info("wrote %s (%.1f MB)", path, path.stat().st_size / 1e6)
    else:
        log.info("wrote %s", path)


def _reference_of(cals, override: float | None) -> float:
    """The reference total field for the report: ``--reference`` or what the calibrations recorded."""
    if override is not None:
        if override <= 0:
            raise UsageError("--reference: the field magnitude must be positive")
        return float(override)
    first = cals[0].reference or {}
    total = first.get("total")
    if total is None:
        raise UsageError(f"{cals[0].method}: the calibration records no reference field; pass --reference F")
    if first.get("kind") == "per-sample":
        log.warning(
            "the calibration used a per-sample reference, which its file does not keep; the report uses "
            "its mean %.6g (pass --reference to choose)",
            total,
        )
    for cal in cals[1:]:
        other = (cal.reference or {}).get("total")
        if other is not None and abs(other - total) > 1e-6 * abs(total):
            log.warning(
                "calibrations record different reference fields (%.6g, %.6g); the report uses %.6g "
                "(pass --reference to choose)",
                total,
                other,
                total,
            )
            break
    return float(total)
