"""``seamag igrf``: the IGRF-14 field at a site and date."""

from __future__ import annotations

import click

from ._app import body
from ._options import FINITE, json_option, verbosity_options


@click.command()
@click.option("--lat", type=FINITE, required=True, help="Geodetic latitude, degrees north.")
@click.option("--lon", type=FINITE, required=True, help="Longitude, degrees east.")
@click.option(
    "--depth",
    type=FINITE,
    default=0.0,
    show_default=True,
    help="Depth below sea level, m (negative: altitude).",
)
@click.option("--date", required=True, metavar="YYYY-MM-DD", help="Date (UTC).")
@click.option(
    "--units",
    default="nT",
    show_default=True,
    metavar="UNIT",
    help="Unit of the field values: nT, uT (µT), mT, T, gauss (G), mG.",
)
@json_option
@verbosity_options
def igrf(**params):
    """IGRF-14 field at a site: north, east, down, total (nT or --units), inclination, declination (deg)."""
    body(__name__).run(**params)
