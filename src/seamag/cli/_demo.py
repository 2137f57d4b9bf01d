"""``seamag demo``: the paper's dive end to end, on simulated data."""

from __future__ import annotations

import click

from ._app import body
from ._options import overwrite_option, report_meta_options, seed_option, verbosity_options


@click.command()
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    default="seamag-demo",
    show_default=True,
    help="Folder for the demo's files.",
)
@seed_option
@report_meta_options
@overwrite_option
@verbosity_options
@click.pass_context
def demo(ctx, **params):
    """Simulate the paper's dive, calibrate it, check it on a survey, and write the files to --out."""
    body(__name__).run(ctx, **params)
