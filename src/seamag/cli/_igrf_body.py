"""``seamag igrf``'s work: the IGRF-14 field at a site and date.

Its options and help are declared in :mod:`seamag.cli._igrf` (click alone: ``--help`` imports no numpy).
"""

from __future__ import annotations

import math

import click

from .._igrf import igrf_field, parse_date
from .._units import FIELD_UNITS, canonical_unit, from_nt, nt_per_unit
from ..errors import UsageError
from ._options import echo_json


def run(lat, lon, depth, date, units, as_json) -> None:
    """The command's work (``seamag igrf --help`` says what it does)."""
    unit = canonical_unit(units)
    if unit not in FIELD_UNITS:
        raise UsageError(f"--units {units}: not a magnetic-field unit; use one of {', '.join(FIELD_UNITS)}")
    d = igrf_field(lat, lon, depth, parse_date(date)).to_dict()
    for key in ("north", "east", "down", "horizontal", "total"):
        if key in d:
            d[key] = from_nt(d[key], unit, what="--units: the IGRF-14 field")
    d["units"] = unit
    if as_json:
        echo_json(d)
        return
    click.echo(f"IGRF-14 at {lat:.4f}°, {lon:.4f}°, depth {depth:.0f} m, {parse_date(date).isoformat()}")
    dec = max(0, 1 + round(math.log10(nt_per_unit(unit))))  # 0.1 nT: 1 decimal in nT, 4 in µT, 6 in gauss
    for key in _ROWS:
        if key in d:
            shown = "deg" if key in ("inclination", "declination") else unit
            click.echo(f"  {key:<12} {d[key]:12.{dec if shown == unit else 3}f} {shown}")


_ROWS = ("north", "east", "down", "horizontal", "total", "inclination", "declination")
