"""``seamag calibrate``: its options and help (click alone); the work is in :mod:`seamag.cli._calibrate_body`."""

from __future__ import annotations

import click

from ._app import body
from ._options import (
    MovedOption,
    calibrate_options,
    json_option,
    overwrite_option,
    seeds_option,
    streams_option,
    verbosity_options,
)

#: calibrate's own parameters (what it writes and prints); every other one is a setting of the fit,
#: a field of :class:`seamag.workflow.CalibrateOptions` (tests/test_settings.py checks the two agree).
OWN_OPTIONS = ("inputs", "output", "report_path", "show_table1", "as_json", "overwrite")


def _moved_to_report(flag: str, **attrs):
    """A report option that calibrate no longer takes: refused by name, saying where it went."""
    return click.option(
        flag,
        cls=MovedOption,
        moved_to=f"an option of seamag report, which reports a calibration file without fitting again: "
        f"seamag report CAL.json INPUT -o REPORT.html {flag} … (calibrate --report writes the defaults)",
        **attrs,
    )


@click.command()
@click.argument("inputs", metavar="INPUT...", nargs=-1, required=True, type=click.Path())
@calibrate_options
@streams_option
@click.option(
    "--holdout",
    type=click.IntRange(min=2),
    default=None,
    metavar="K",
    help="Also score the method on K held-out time blocks.",
)
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False),
    default=None,
    help="Write the calibration file here ('-': on stdout).",
)
@click.option(
    "--report",
    "report_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Also write the HTML report (seamag report sets title, meta…).",
)
@click.option("--table1", "show_table1", is_flag=True, help="With --method all: also print the Table-1 sample.")
@json_option
@overwrite_option
@seeds_option
@_moved_to_report("--title")
@_moved_to_report("--meta", multiple=True)
@_moved_to_report("--convergence-axis")
@verbosity_options
@click.pass_context
def calibrate(ctx, **params):
    """Estimate a correction from a calibration manoeuvre in INPUT (CSV/text with a header, or a log).

    Logs (.bin, .ulg, ROS bag, HDF5, NetCDF, Parquet) are read as seamag convert writes them.
    Several INPUTs are fitted jointly: one matrix, one offset per dive. Rare settings: --set help.

    Example: seamag calibrate dive3.csv --site -37.65,50.40,3000 --date 2019-01-01 -o dive3.cal.json
    """
    body(__name__).run(ctx, **params)
