"""``seamag batch``: calibrate and correct many dives, in parallel, resumable."""

from __future__ import annotations

import logging

import click

from ._app import cli
from ._options import columns_option, overwrite_option, quiet_from, units_option

log = logging.getLogger("seamag")


@cli.command()
@click.argument("inputs", metavar="[INPUT|PATTERN]...", nargs=-1)
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True, help="Folder for every output.")
@click.option(
    "--manifest",
    type=click.Path(dir_okay=False),
    default=None,
    help="CSV naming the inputs (column 'input') and, per file, 'reference' (data units) or 'site'/'date', 'method'.",
)
@click.option("--reference", type=float, default=None, help="Reference total field for every file (data units).")
@click.option("--site", metavar="LAT,LON,DEPTH_M", default=None, help="Site for the IGRF-14 reference.")
@click.option("--date", metavar="YYYY-MM-DD", default=None, help="Date for the IGRF-14 reference.")
@click.option("--method", default="lm", show_default=True, help="Estimator (see seamag calibrate --help).")
@columns_option
@units_option
@click.option("--workers", type=click.IntRange(min=1), default=None, help="Worker processes (default: one per CPU).")
@click.option(
    "--scheduler",
    default=None,
    metavar="local|ADDRESS",
    help="Run on Dask: 'local' (a LocalCluster) or a scheduler address; needs seamag[dask].",
)
@overwrite_option
@click.pass_context
def batch(ctx, inputs, out_dir, manifest, reference, site, date, method, columns, units, workers, scheduler, overwrite):
    """Calibrate and correct each INPUT on its own; write DIR/<name>.cal.json, .corrected.csv, .log.

    INPUTs are files or quoted glob patterns ('dives/*.csv'), or come from --manifest.
    One bad file does not stop the others; finished files are skipped on a rerun
    (their outputs exist and the done-marker's SHA-256 matches the input). The summary
    (DIR/summary.csv) is printed on stdout. Exit code: 0 every file ok or skipped,
    3 some file failed (its reason is in the summary), 2 usage error, 130 Ctrl-C
    (143 SIGTERM): the running files stop at once, the summary lists what finished,
    and the same command resumes.

    Example: seamag batch 'dives/*.csv' --site -37.65,50.40,3000 --date 2019-01-01 --out calibrated/
    """
    from .._batch import batch as run_batch
    from ..errors import InputDataError

    quiet = quiet_from(ctx)

    def progress(row: dict) -> None:
        if not quiet:
            state = row["status"] + (f": {row['reason']}" if row.get("reason") else "")
            log.info("%s: %s", row["name"], state)

    result = run_batch(
        list(inputs),
        out_dir=out_dir,
        manifest=manifest,
        reference=reference,
        site=site,
        date=date,
        method=method,
        columns=columns,
        units=units,
        workers=workers,
        scheduler=scheduler,
        overwrite=overwrite,
        progress=progress,
    )
    click.echo(result.table())
    if result.exit_code:
        failed = result.failed
        raise InputDataError(
            f"{len(failed)} of {len(result.rows)} files failed (first: {failed[0]['name']}: "
            f"{failed[0]['reason'][:160]}); see {result.summary_path} and {failed[0]['name']}.log"
        )
