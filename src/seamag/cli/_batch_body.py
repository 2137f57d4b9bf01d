"""``seamag batch``'s work: ``seamag calibrate`` over many files, in parallel, resumable.

Its options and help are declared in :mod:`seamag.cli._batch` (click alone: ``--help`` imports no numpy).
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import click

from .._tables import width
from ..errors import InputDataError, NotTrustworthyError
from ..io import check_writable
from ..report._overview import write_overview
from ..workflow import CalibrateOptions
from ..workflow._batch import batch as run_batch
from ._batch import OWN_OPTIONS
from ._options import (
    quiet_from,
    settings_of,
)


def run(ctx, inputs, out_dir, manifest, workers, scheduler, overwrite, report_path, **_settings) -> None:
    """The command's work (``seamag batch --help`` says what it does)."""
    quiet = quiet_from(ctx)
    if report_path is not None and Path(report_path).parent.resolve() != Path(out_dir).resolve():
        check_writable(report_path, overwrite=overwrite)  # before any file is read (--out is made by the batch)
    done = []

    def progress(row: dict) -> None:
        done.append(row)
        if not quiet:
            state = row["status"] + (f": {row['reason']}" if row.get("reason") else "")
            click.echo(f"seamag: [{len(done)}/{total[0] or '?'}] {row['name']}: {state}", err=True)

    total = [None]
    result = run_batch(
        list(inputs),
        out_dir=out_dir,
        manifest=manifest,
        options=CalibrateOptions.from_mapping(settings_of(ctx, OWN_OPTIONS)),
        workers=workers,
        scheduler=scheduler,
        overwrite=overwrite,
        progress=progress,
        planned=lambda n: total.__setitem__(0, n),
    )
    click.echo(result.table(width()))
    if report_path is not None:  # the run's overview page (seamag.report._overview), from the files written
        click.echo(f"report: {write_overview(report_path, result.rows, out_dir, overwrite=overwrite)}")
    if result.exit_code:
        failed = result.failed
        error = NotTrustworthyError if result.exit_code == 4 else InputDataError
        raise error(
            f"{len(failed)} of {len(result.rows)} files failed (first: {failed[0]['name']}: "
            f"{textwrap.shorten(failed[0]['reason'], 160, placeholder=' …')}); see {result.summary_path} and "
            f"{failed[0]['name']}.log"
        )
