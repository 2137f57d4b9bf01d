"""``seamag batch``: ``seamag calibrate`` over many files, in parallel, resumable."""

from __future__ import annotations

import logging

import click

from ._app import body
from ._options import (
    calibrate_options,
    overwrite_option,
    streams_option,
    verbosity_options,
)

log = logging.getLogger("seamag")

#: batch's own parameters (where and how it runs); every other one is a setting of each file's fit,
#: a field of :class:`seamag.workflow.CalibrateOptions` (tests/test_settings.py checks the two agree).
OWN_OPTIONS = ("inputs", "out_dir", "manifest", "workers", "scheduler", "overwrite", "report_path")


@click.command()
@click.argument("inputs", metavar="[INPUT|PATTERN]...", nargs=-1)
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True, help="Folder for every output.")
@click.option(
    "--manifest",
    type=click.Path(dir_okay=False),
    default=None,
    help="CSV naming the inputs (column 'input') and, per file, 'reference' (data units) or 'site'/'date', 'method'.",
)
@calibrate_options
@streams_option
@click.option("--workers", type=click.IntRange(min=1), default=None, help="Worker processes (default: one per CPU).")
@click.option(
    "--scheduler",
    default=None,
    metavar="local|ADDRESS",
    help="Run on Dask: 'local' (a LocalCluster) or a scheduler address; needs seamag[dask].",
)
@click.option(
    "--report",
    "report_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Also write one HTML page for the run: each dive's verdict, hard iron and scale, the dives that depart.",
)
@overwrite_option
@verbosity_options
@click.pass_context
def batch(ctx, **params):
    """Calibrate and correct each INPUT on its own; write DIR/<name>.cal.json, .corrected.csv, .log.

    Takes calibrate's options (--seed, --strict, --fix-matrix, --windows, --drop-missing,
    --set population=N ...), checked once before any file is read: a bad option is a usage
    error (exit 2), not a failure of every file. INPUTs are files or quoted glob patterns
    ('dives/*.csv'), or come from --manifest. One bad file does not stop the others; finished
    files are skipped on a rerun (their outputs exist and the done-marker's SHA-256 matches the
    input). A file whose fit the trust rule questions is listed 'untrusted' with the reason; under
    --strict it fails (exit 4) and nothing is written for it. The summary (DIR/summary.csv) is
    printed on stdout. Exit code: 0 every file ok, untrusted or skipped; 3 some file failed (4 when
    every failure is --strict's); 2 usage error; 130 Ctrl-C (143 SIGTERM): the running files stop
    at once, the summary lists what finished, and the same command resumes.

    Example: seamag batch 'dives/*.csv' --site -37.65,50.40,3000 --date 2019-01-01 --out calibrated/
    """
    body(__name__).run(ctx, **params)
