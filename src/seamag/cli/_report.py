"""``seamag report``: the HTML report of one or more calibrations applied to a record."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from ._app import cli
from ._options import columns_option, input_format_options, overwrite_option, units_option
from ._progress import status

log = logging.getLogger("seamag")


def _reference_of(cals, override: float | None) -> float:
    """The reference total field for the report: ``--reference`` or what the calibrations recorded."""
    from ..errors import UsageError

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


@cli.command()
@click.argument("calibrations", nargs=-1, required=True, type=click.Path(dir_okay=False), metavar="CAL.json...")
@click.argument("input", type=click.Path(dir_okay=False))
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True, help="HTML file to write.")
@click.option(
    "--png",
    "png_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="Also write every figure as a PNG into this folder.",
)
@columns_option
@click.option(
    "--reference",
    type=float,
    default=None,
    help="Reference total field (data units). Default: the one the calibration recorded.",
)
@click.option("--title", default=None, help="Page title (default names INPUT).")
@click.option(
    "--table-interval",
    type=click.FloatRange(min=0, min_open=True),
    default=10.0,
    show_default=True,
    help="Spacing of the Table-1 samples, seconds of record time.",
)
@click.option("--drop-missing", is_flag=True, help="Drop rows with empty/NaN values instead of stopping.")
@units_option
@input_format_options
@overwrite_option
@click.pass_context
def report(
    ctx,
    calibrations,
    input,
    output,
    png_dir,
    columns,
    reference,
    title,
    table_interval,
    drop_missing,
    units,
    delimiter,
    decimal,
    overwrite,
):
    """Write a self-contained HTML report of CAL.json (one or more) applied to INPUT.

    The page shows the paper's figures and table (total field before/after, RMSE and
    relative error per iteration, samples every --table-interval seconds, the method
    comparison) and the residual against heading, the readings against the reference
    sphere, attitude coverage, identifiability, parameters with uncertainties and the
    provenance. It loads nothing from the network. INPUT's unit (--units, else its column
    names, else nT) must be the calibrations' unit: another unit is refused (exit 3).

    Example: seamag report dive3.cal.json dive3.csv -o dive3-report.html --png figures/
    """
    from .._units import canonical_unit, check_data_units
    from .._workflow import calibration_for
    from ..errors import UsageError
    from ..io import plan_outputs, read_table
    from ..report import write_report

    plan_outputs(inputs=[*calibrations, input], outputs=[output], overwrite=overwrite)
    cals = [calibration_for(p, input, single=True) for p in calibrations]  # per-dive: INPUT's dive
    cal_units = {canonical_unit(c.units) for c in cals}
    if len(cal_units) > 1:
        raise UsageError(f"the calibrations use different units ({', '.join(sorted(cal_units))}); report them apart")
    ref = _reference_of(cals, reference)
    with status(ctx, f"reading {input}"):
        survey = read_table(
            input, columns=columns, units=units, delimiter=delimiter, decimal=decimal, allow_missing=drop_missing
        )
    check_data_units(cals[0].units, survey, reference_total=ref, calibration=calibrations[0], data=input)
    info = {
        "name": Path(input).name,
        "path": str(input),
        "sha256": survey.sha256,
        "rows": survey.n_rows_read,
        "dropped_rows": list(survey.dropped_rows),
    }
    if getattr(survey, "time", None) is not None and len(survey.time):
        info["start"], info["end"] = str(survey.time[0]), str(survey.time[-1])
    with status(ctx, "rendering the report"):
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
            input_info=info,
        )
    log.info("wrote %s (%.1f MB)", path, path.stat().st_size / 1e6)
