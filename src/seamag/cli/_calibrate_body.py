"""``seamag calibrate``'s work: call the workflow (:mod:`seamag.workflow`), write, print.

Its options are declared in :mod:`seamag.cli._calibrate` (click alone: ``--help`` imports no numpy).
"""

from __future__ import annotations

import logging
from pathlib import Path

import click

from .. import report
from .._piecewise import PiecewiseCalibration
from .._tables import format_comparison, format_joint, format_summary, format_table1, summary_of, table1
from .._trust import refusal
from ..errors import NotTrustworthyError, UsageError
from ..io import output_set
from ..report._format import decimals
from ..workflow import CalibrateOptions, as_file, fit_file, fit_joint, judge, method_path, plan_files, prepare
from ._calibrate import OWN_OPTIONS
from ._options import (
    echo_json,
    settings_of,
)
from ._progress import progress_factory, report_progress, status

log = logging.getLogger("seamag")


def run(ctx, inputs, output, report_path, show_table1, as_json, overwrite, **_settings) -> None:
    """The command: plan, fit, judge, write and print (see ``seamag calibrate --help``)."""
    if output == "-" and as_json:
        raise UsageError("-o - and --json both print on stdout; give -o a file name, or leave out --json")
    opts = CalibrateOptions.from_mapping(settings_of(ctx, OWN_OPTIONS))
    plan = prepare(opts, n_inputs=len(inputs))
    outputs = _plan(plan, inputs, output, report_path, overwrite)
    _refuse_unused(plan, show_table1)
    if plan.joint:
        return _calibrate_joint(plan, inputs, output, overwrite, as_json)
    fit = fit_file(plan, inputs[0], progress=progress_factory(ctx), step=lambda message: status(ctx, message))
    verdict = judge(fit.results, strict=opts.strict)
    with output_set():  # the calibration file(s) and the report land together, or none of them
        written = _write_calibrations(fit, outputs, verdict, overwrite)
        reported = bool(report_path and verdict.applicable)
        if reported and output != "-":
            _write_report(report_path, fit, verdict.applicable, overwrite, written, outputs)
        elif report_path:
            log.warning("%s not written: every estimate was refused", report_path)
    if output != "-":  # -o -: stdout carries the calibration file itself
        _print(fit, verdict, as_json, show_table1)
    if not as_json:
        if reported and output != "-":
            click.echo(f"report: {report_path}")
        if output is None:
            click.echo("(no calibration file written: add -o CAL.json to keep it)")
        elif not written:  # the error line below says why, when there is one
            click.echo("(no calibration file written)" if verdict.problems else
                       f"(no calibration file written: {verdict.message or 'every estimate was refused'})")  # fmt: skip
    if verdict.problems:
        raise NotTrustworthyError(f"{inputs[0]}: {verdict.message}")


def _plan(plan, inputs, output, report_path, overwrite) -> list[str]:
    """Every output checked against every input before any work (:func:`seamag.io.plan_outputs`)."""
    opts = plan.options
    if plan.joint and report_path is not None:
        raise UsageError(
            "--report: a report shows one record; for several inputs report each dive on its own "
            "(seamag report CAL.json DIVE.csv)"
        )
    if output == "-" and (len(plan.methods) > 1 or plan.joint):
        raise UsageError("-o -: stdout takes one calibration file; give a file name for several methods or dives")
    outputs = []
    if output is not None:
        outputs = [output] if len(plan.methods) == 1 else [method_path(output, m) for m in plan.methods]
    plan_files(opts, inputs, [*outputs, report_path], overwrite=overwrite)
    return outputs


def _refuse_unused(plan, show_table1) -> None:
    """Options that would change nothing here are refused by name, never silently ignored."""
    if show_table1 and len(plan.methods) < 2:
        raise UsageError("--table1 prints the method comparison's Table-1 sample: it goes with --method all")


def _write_calibrations(fit, outputs, verdict, overwrite) -> list[str]:
    """The calibration files that the trust rule lets through (none under a failed --strict).

    A segmented fit is written as a piecewise-time file (each segment with its time span).
    """
    results = fit.results
    if not verdict.writable:  # scripts must not pick up a calibration that failed --strict: the error says so
        return []
    written, skipped = [], []
    for cal, path in zip(results, outputs):
        if refusal(cal):
            skipped.append((path, cal.method))
            continue
        as_file(cal, fit).save(path, overwrite=overwrite)
        log.info("wrote %s", path)
        written.append(path)
    for path, method in skipped if written else ():  # with none written, the card and the error say it
        log.warning("%s not written: the %s estimate is outside the physical region", path, method)
    return written


def _write_report(path, fit, calibrations, overwrite, written, outputs) -> None:
    """``--report PATH``: the report with its defaults (``seamag report`` sets its title, metadata, axis)."""
    saved = dict(zip(map(id, fit.results), outputs))  # the file each result was written to, if it was
    report.write_report(  # the page's modules imported only now (seamag.report's names load on first use)
        path,
        b_raw=fit.b,
        calibrations=list(calibrations),
        reference=fit.table_reference,
        t_s=fit.t_s,
        attitude=fit.attitude,
        input_name=Path(fit.path).name,
        overwrite=overwrite,
        input_info=fit.info,
        calibration_files=[saved.get(id(c)) if saved.get(id(c)) in written else None for c in calibrations],
        progress=report_progress(click.get_current_context(silent=True)),
        terms={k: fit.terms[k] for k in ("state", "temperature", "times") if k in fit.terms},
    )
    log.info("wrote %s", path)


def _print(fit, verdict, as_json: bool, show_table1: bool) -> None:
    """The results on stdout: one summary, or the method comparison (and Table 1 on request)."""
    results, label, applicable = fit.results, Path(fit.path).name, verdict.applicable
    if as_json:
        if len(results) == 1:
            echo_json(summary_of(results[0]))
        else:
            rows = table1(fit.b, list(applicable), fit.table_reference, fit.t_s) if applicable else []
            echo_json({"results": [summary_of(c) for c in results], "table1": rows})
        return
    if len(results) == 1:
        click.echo(format_summary(results[0], label))
    else:
        click.echo(format_comparison(results, label))
        if show_table1 and applicable:
            rows = table1(fit.b, list(applicable), fit.table_reference, fit.t_s)
            click.echo("\n" + format_table1(rows, results[0].units, max(1, decimals(results[0]) - 1)))
        elif show_table1:
            click.echo("\n(no Table 1: every estimate was refused)")
        elif applicable:
            click.echo("(--table1 prints the Table-1 sample; --report draws the figures)")
    for text in fit.holdout_text:
        click.echo(text)


def _calibrate_joint(plan, inputs, output, overwrite, as_json) -> None:
    """Several dives, one sensor: one per-dive calibration file (one matrix, one offset per dive)."""
    joint = fit_joint(plan, inputs)
    piecewise = PiecewiseCalibration.from_joint(joint)
    verdict = judge(joint.calibrations, strict=plan.options.strict, names=joint.names)
    problems = list(verdict.problems)  # the dives' consistency is a row of the trust rule (seamag._trust)
    if output is not None and not problems:
        piecewise.save(output, overwrite=overwrite)
        log.info("wrote %s (per-dive calibration of %d dives)", output, len(inputs))
    elif output is not None:
        log.warning("%s not written: not trustworthy under --strict", output)
    if as_json:
        echo_json(piecewise.summary())
    else:
        click.echo(format_joint(joint, joint.calibrations[0].units))
    if problems:
        raise NotTrustworthyError(f"{inputs[0]}...: not trustworthy under --strict: " + "; ".join(problems))
