"""``seamag convert``'s work: frame files and logs → the CSV seamag reads (``live`` is in :mod:`seamag.cli._live`).

Its options and help are declared in :mod:`seamag.cli._acquisition` (click alone: ``--help`` imports no numpy).
"""

from __future__ import annotations

import logging

import click

from ..acquisition import load_sensor_config, read_frames
from ..errors import UsageError
from ..io import plan_outputs, write_table
from ..io.logs import convert_log, detect_log_format, parse_streams
from ._options import quiet_from

log = logging.getLogger("seamag")


def run(ctx, frames, output, fmt, streams, config_path, overwrite) -> None:
    """The command's work (``seamag acquisition --help`` says what it does)."""
    log_format = fmt
    if fmt is None:
        log_format = detect_log_format(frames)
    if log_format not in (None, "frames"):
        if config_path is not None:
            raise UsageError("--config is for frame files; a log says its own units")
        if frames == "-":
            raise UsageError(
                f"a {log_format} log is read from a file (its reader seeks in it): save it, then convert it"
            )
        plan_outputs(inputs=[frames], outputs=[output], overwrite=overwrite)
        cols, notes = convert_log(
            frames, output, format=log_format, streams=parse_streams(streams), overwrite=overwrite
        )
        if not quiet_from(ctx):
            for note in notes:
                click.echo(f"seamag: {frames}: {note}", err=True)
        log.info("wrote %s (%d rows)", output, next(iter(cols.values())).size)
        return
    if streams is not None:
        raise UsageError("--streams is for logs; this input reads as an MCU frame stream (say --format)")
    plan_outputs(inputs=[frames, config_path], outputs=[output], overwrite=overwrite)
    cfg = load_sensor_config(config_path)
    cols, stats = read_frames(frames, cfg)
    write_table(output, cols, overwrite=overwrite)
    name = "stdin" if frames == "-" else frames
    if not quiet_from(ctx):
        click.echo(f"seamag: {name}: {stats.summary()}", err=True)
        if stats.extra.get("clipped"):
            click.echo(
                f"seamag: warning: {name}: {stats.extra['clipped']} samples have a channel at an "
                "ADC rail (clipped: the value is a bound, not a measurement)",
                err=True,
            )
    log.info("wrote %s (%d rows)", output, cols["t"].size)
