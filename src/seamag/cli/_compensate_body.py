"""``seamag compensate``'s work: Tolles–Lawson compensation of a scalar magnetometer (docs/compensation.md).

Its options and help are declared in :mod:`seamag.cli._compensate` (click alone: ``--help`` imports no numpy).
"""

from __future__ import annotations

import json
import logging
import math

import click

from .._calibration_load import load_calibration
from ..compensation import compensate_files, simulate_box
from ..errors import UsageError
from ..io import atomic_write, output_set, plan_outputs, write_table
from ..report._format import sig
from ..workflow import repeated_verdict
from ._options import echo_json

log = logging.getLogger("seamag")


def run(
    records,
    output,
    model,
    model_out,
    scalar,
    calibration,
    terms,
    band,
    ridge,
    order,
    trim,
    simulate_to,
    seed,
    truth,
    columns,
    delimiter,
    decimal,
    as_json,
    overwrite,
) -> None:
    """The command's work (``seamag compensate --help`` says what it does)."""
    if simulate_to is not None:
        if records or output or model or model_out:
            raise UsageError("--simulate writes a box; give no records, -o, --model or --model-out with it")
        plan_outputs(inputs=[], outputs=[simulate_to, truth], overwrite=overwrite)
        box = simulate_box(seed=seed)
        with output_set():
            write_table(simulate_to, box.columns, overwrite=overwrite)
            if truth is not None:
                with atomic_write(truth, overwrite=overwrite) as fh:
                    fh.write(json.dumps(box.truth, indent=2) + "\n")
        log.info("wrote %s (%d samples)", simulate_to, box.t_s.size)
        return
    if truth is not None:
        raise UsageError("--truth goes with --simulate")
    if model is not None:
        if len(records) != 1:
            raise UsageError("with --model, give one record: the SURVEY to compensate")
        box_path, survey = None, records[0]
    else:
        if len(records) not in (1, 2):
            raise UsageError("give BOX [SURVEY]: the compensation box, and optionally the record to compensate")
        box_path, survey = records[0], (records[1] if len(records) == 2 else None)
    settings = {}
    if terms is not None:
        settings["terms"] = tuple(t.strip() for t in terms.split(",") if t.strip())
    if band is not None:
        settings["band_hz"] = _band(band)
    for key, value in (("ridge", ridge), ("order", order), ("trim", trim)):
        if value is not None:
            settings[key] = value
    if calibration is not None:
        for line in repeated_verdict(load_calibration(calibration), calibration)[1]:
            log.warning("%s", line)
    run = compensate_files(
        box_path, survey, output, model=model, model_out=model_out, scalar=scalar, columns=columns,
        calibration=calibration, delimiter=delimiter, decimal=decimal, overwrite=overwrite, **settings,
    )  # fmt: skip
    for warning in run.model.warnings_:
        log.warning("%s", warning)
    if as_json:
        echo_json(_summary(run))
    else:
        _print(run)
    if output is not None:
        log.info("wrote %s", output)
    if model_out is not None:
        log.info("wrote %s", model_out)


def _band(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"--band: {text!r} is not LOW,HIGH in Hz, e.g. 0.1,0.9") from None
    return lo, hi


def _plain(obj):
    """NaN (a figure a loaded compensation file lacks) as null: the JSON contract has no NaN."""
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_plain(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None if math.isnan(obj) else "inf"
    return obj


def _summary(run) -> dict:
    out = run.model.to_dict()
    out.pop("covariance", None)
    out["output"] = run.output
    out["n_rows"] = run.n_rows
    for key, value in (("compensated_std", run.compensated_std), ("uncompensated_std", run.uncompensated_std)):
        out[key] = value if math.isfinite(value) else None
    if run.fom_survey is not None:
        before, after = run.fom_survey
        out["figure_of_merit_survey"] = {
            "before": before.to_dict(),
            "after": after.to_dict(),
            "improvement_ratio": before.total / after.total if after.total > 0 else None,
        }
    return _plain(out)


def _print(run) -> None:
    tl = run.model
    data = tl.to_dict()
    fom = data.get("figure_of_merit")
    if fom is not None:
        click.echo(
            f"figure of merit on the box ({fom['before']['n_manoeuvres']} manoeuvres): "
            f"{sig(fom['before']['total'])} nT before, {sig(fom['after']['total'])} nT after, "
            f"improvement ratio {sig(fom['improvement_ratio'])} (std ratio {sig(fom['std_ratio'])})"
        )
    if run.fom_survey is not None:
        before, after = run.fom_survey
        click.echo(
            f"figure of merit on the survey: {sig(before.total)} nT before, {sig(after.total)} nT after, "
            f"improvement ratio {sig(before.total / after.total) if after.total > 0 else 'inf'}"
        )
    col = data["collinearity"]
    click.echo(
        f"{len(tl.names_)} coefficients, condition number {sig(col['condition_number'])}, "
        f"band-passed residual {sig(tl.residual_std_)} nT"
    )
    for name, value, std in zip(tl.names_, tl.coefficients_, tl.std_):
        vif = col["vif"][name]
        unit = "nT s" if name.startswith("eddy") else "nT"
        vif_text = sig(vif) if vif == "inf" or float(vif) < 1e6 else "> 10^6"
        click.echo(f"  {name:<13} {sig(value, 4):>10} ± {sig(std, 2):<8} {unit:<5} VIF {vif_text}")
    if run.output is not None and math.isfinite(run.compensated_std):
        click.echo(
            f"{run.output}: {run.n_rows} rows; band-passed std {sig(run.uncompensated_std)} nT before, "
            f"{sig(run.compensated_std)} nT after"
        )
