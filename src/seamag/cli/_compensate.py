"""``seamag compensate``: Tolles–Lawson compensation of a scalar magnetometer (docs/compensation.md)."""

from __future__ import annotations

import click

from .._declared import DEFAULT_BAND_HZ, DEFAULT_ORDER, DEFAULT_TERMS, DEFAULT_TRIM
from ._app import body
from ._options import columns_option, input_format_options, json_option, overwrite_option, verbosity_options


@click.command()
@click.argument("records", nargs=-1, type=click.Path(dir_okay=False))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False),
    default=None,
    help="Compensated CSV: every input column plus scalar_comp, interference, interference_std (nT).",
)
@click.option(
    "--model", type=click.Path(dir_okay=False), default=None, help="Apply this compensation file instead of fitting."
)
@click.option(
    "--model-out", type=click.Path(dir_okay=False), default=None, help="Write the fitted compensation (JSON)."
)
@click.option(
    "--scalar",
    default=None,
    metavar="COL",
    help="The scalar magnetometer's column (default: scalar, f_scalar, mag_1_uc, tmi, opm).",
)
@click.option(
    "--calibration",
    type=click.Path(dir_okay=False),
    default=None,
    help="A seamag calibration applied to x, y, z first (raw fluxgate readings).",
)
@click.option(
    "--terms",
    default=None,
    metavar="GROUP,...",
    help=f"Term groups (default {','.join(DEFAULT_TERMS)}: Leliak's 16; permanent,induced,eddy: all 18, with --ridge).",
)
@click.option(
    "--band",
    default=None,
    metavar="LOW,HIGH",
    help=f"Band-pass, Hz (default {DEFAULT_BAND_HZ[0]},{DEFAULT_BAND_HZ[1]}).",
)
@click.option("--ridge", type=click.FloatRange(min=0), default=None, help="Ridge on the unit-norm columns (default 0).")
@click.option("--order", type=click.IntRange(min=1), default=None, help=f"Butterworth order (default {DEFAULT_ORDER}).")
@click.option(
    "--trim",
    type=click.IntRange(min=0),
    default=None,
    help=f"Samples dropped at each end after filtering (default {DEFAULT_TRIM}).",
)
@click.option(
    "--simulate",
    "simulate_to",
    type=click.Path(dir_okay=False),
    default=None,
    help="Write a simulated compensation box (CSV) with known truth instead.",
)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="With --simulate: the seed.")
@click.option(
    "--truth", type=click.Path(dir_okay=False), default=None, help="With --simulate: also write the truth (JSON)."
)
@columns_option
@input_format_options
@json_option
@overwrite_option
@verbosity_options
def compensate(**params):
    """Fit a Tolles-Lawson compensation of a scalar magnetometer on a box record, and apply it.

    RECORDS is BOX [SURVEY]: the compensation box (time, x, y, z of the calibrated vector
    magnetometer, the scalar column, and the manoeuvre labels 0-12 for the figure of merit),
    and the record to compensate (default: the box). With --model, RECORDS is the SURVEY alone.
    Prints the figure of merit before and after, the improvement ratio, each coefficient with
    its 1-sigma and variance inflation factor. --simulate writes a simulated box instead.
    """
    body(__name__).run(**params)
