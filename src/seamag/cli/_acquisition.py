"""Acquisition commands: ``convert`` (frame file → nT CSV) and ``live`` (serial port → calibration)."""

from __future__ import annotations

import json
import logging
import sys

import click

from ._app import cli
from ._options import json_option, overwrite_option, quiet_from, reference_options

log = logging.getLogger("seamag")

_CONFIG_HELP = "Sensor file (JSON, see seamag/data/sensor_example.json). Default: the nominal sensor."


_LOG_FORMATS = ("dataflash", "ulog", "rosbag", "hdf5", "netcdf", "parquet")  # seamag.io.logs.LOG_FORMATS


@cli.command()
@click.argument("frames", metavar="FRAMES|LOG", type=click.Path())
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True, help="CSV to write.")
@click.option(
    "--format",
    "fmt",
    type=click.Choice(("frames",) + _LOG_FORMATS),
    default=None,
    help="What the input is. Default: from its first bytes (ArduPilot .bin, PX4 .ulg, ROS bag, HDF5, NetCDF, "
    "Parquet), else an MCU frame stream.",
)
@click.option(
    "--streams",
    default=None,
    metavar="ROLE=NAME,...",
    help="Logs: which message/topic/array is which, e.g. mag=MAG[1],battery=1 (DataFlash), "
    "mag=sensor_mag:1 (ULog), mag=/imu/mag,frames=ned (ROS), quaternion=wxyz-enu (HDF5/NetCDF/Parquet).",
)
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None, help=_CONFIG_HELP)
@overwrite_option
@click.pass_context
def convert(ctx, frames, output, fmt, streams, config_path, overwrite):
    """Turn an MCU frame stream or SD-card log, or an autopilot/robot/array log, into the CSV seamag reads.

    Frames (ADS1256 codes): t (s), x, y, z (nT), seq; damaged frames are skipped (never turned into rows) and
    the counts of decoded, missing, damaged and out-of-sequence frames go to stderr.

    Logs (ArduPilot DataFlash, PX4 ULog, ROS bags, HDF5, NetCDF, Parquet; docs/logs.md; needs seamag[logs]):
    t or time, mag_x_nT, mag_y_nT, mag_z_nT (raw: an ArduPilot log's onboard calibration is undone), roll,
    pitch, heading (deg) and state columns (bat_current_A, rcou_N, actuator_output_N, temperature), all on
    the magnetometer's timestamps (attitude by SLERP, states linearly).

    Example: seamag convert dive3.bin -o dive3.csv --config sensor.json
    """
    from ..io import plan_outputs, write_table

    log_format = fmt
    if fmt is None:
        from ..io.logs import detect_log_format

        log_format = detect_log_format(frames)
    if log_format not in (None, "frames"):
        from ..errors import UsageError
        from ..io.logs import convert_log, parse_streams

        if config_path is not None:
            raise UsageError("--config is for frame files; a log says its own units")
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
        from ..errors import UsageError

        raise UsageError("--streams is for logs; this input reads as an MCU frame stream (say --format)")
    from ..acquisition import load_sensor_config, read_frames

    plan_outputs(inputs=[frames, config_path], outputs=[output], overwrite=overwrite)
    cfg = load_sensor_config(config_path)
    cols, stats = read_frames(frames, cfg)
    write_table(output, cols, overwrite=overwrite)
    if not quiet_from(ctx):
        click.echo(f"seamag: {frames}: {stats.summary()}", err=True)
        if stats.extra.get("clipped"):
            click.echo(
                f"seamag: warning: {frames}: {stats.extra['clipped']} samples have a channel at an "
                "ADC rail (clipped: the value is a bound, not a measurement)",
                err=True,
            )
    log.info("wrote %s (%d rows)", output, cols["t"].size)


def _rich_view(s):
    from rich.table import Table

    table = Table(show_header=False, box=None, title="seamag live")
    bar = "█" * int(round(20 * s.coverage)) + "·" * (20 - int(round(20 * s.coverage)))
    table.add_row("samples", f"{s.samples}  ({s.span_s:.0f} s of data)")
    table.add_row("coverage", f"{bar} {100 * s.coverage:.0f} %  ({s.cells_hit}/72 cells)")
    if s.offset is not None:
        table.add_row("offset h", "  ".join(f"{v:9.1f}" for v in s.offset) + "  nT")
        table.add_row("diag W", "  ".join(f"{v:9.5f}" for v in s.matrix.diagonal()))
        change = f"{s.change_nt:.2f} nT" if s.change_nt != float("inf") else "(after a full window)"
        table.add_row("change", f"{change} over the last 10 s of data")
    table.add_row(
        "frames",
        f"dropped {s.stats.dropped}, corrupt {s.stats.corrupt}, out of sequence {s.stats.out_of_sequence}",
    )
    table.add_row("status", s.message)
    return table


@cli.command()
@click.option("--port", required=True, metavar="DEVICE", help="Serial port (/dev/ttyUSB0, COM3) or a pyserial URL.")
@click.option("--baud", type=int, default=115200, show_default=True, help="Baud rate.")
@click.option(
    "--record",
    type=click.Path(dir_okay=False),
    default=None,
    help="Append every raw byte received to this file (convert it later with seamag convert).",
)
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None, help=_CONFIG_HELP)
@reference_options
@click.option(
    "--duration",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Stop after this many seconds (default: until the port closes or Ctrl-C).",
)
@click.option("--stop-when-converged", is_flag=True, help="Stop as soon as the stopping rule holds.")
@click.option(
    "--coverage",
    "coverage_target",
    type=click.FloatRange(0, 1),
    default=0.5,
    show_default=True,
    help="Stopping rule: fraction of the 72 direction cells to visit.",
)
@click.option(
    "--stable-nt",
    type=click.FloatRange(min=0, min_open=True),
    default=1.0,
    show_default=True,
    help="Stopping rule: largest change of the estimate over the last 10 s of data, nT.",
)
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False),
    default=None,
    help="At the end, calibrate all received data (batch lm) and write the calibration here.",
)
@json_option
@overwrite_option
@click.pass_context
def live(
    ctx,
    port,
    baud,
    record,
    config_path,
    reference,
    site,
    date,
    duration,
    stop_when_converged,
    coverage_target,
    stable_nt,
    output,
    as_json,
    overwrite,
):
    """Calibrate live from the MCU's serial stream while the vehicle turns.

    Records the raw bytes (--record) before decoding them, shows the attitude
    coverage and a running (recursive least-squares ellipsoid) calibration,
    and says when the manoeuvre has covered enough to stop. Results go to
    stdout at the end; progress to stderr.

    Example: seamag live --port /dev/ttyUSB0 --record dive3.bin --reference 36141 -o dive3.cal.json
    """
    from .._workflow import reference_from_options
    from ..acquisition import load_sensor_config
    from ..acquisition._live import LiveCalibration, StopRule, format_status, run_live
    from ..errors import InputDataError, UsageError
    from ..io import plan_outputs

    try:
        import serial
    except ImportError:
        raise UsageError("seamag live needs pyserial: pip install 'seamag[serial]'") from None
    plan_outputs(inputs=[config_path, port], outputs=[record, output], overwrite=overwrite)
    ref_value, ref_info = reference_from_options(reference, site, date)
    cfg = load_sensor_config(config_path)
    rule = StopRule(coverage=coverage_target, stable_nt=stable_nt)
    session = LiveCalibration(cfg, reference=ref_value, rule=rule)
    try:
        conn = serial.serial_for_url(port, baudrate=baud, timeout=0.05)
    except (serial.SerialException, ValueError) as exc:
        raise UsageError(f"--port {port}: cannot open the port ({exc})") from None
    # The recording is created once the port is open (no empty file for a port that failed).
    if record is None:
        log.warning("no --record: the raw stream is not kept")
    quiet = quiet_from(ctx)
    rec = open(record, "wb" if overwrite else "xb") if record is not None else None
    display = None
    if quiet:
        progress, interval = None, 1.0
    elif sys.stderr.isatty():
        from rich.console import Console
        from rich.live import Live

        display = Live(console=Console(stderr=True), refresh_per_second=4)
        display.start()

        def progress(s):
            display.update(_rich_view(s))

        interval = 0.25
    else:

        def progress(s):
            click.echo("seamag: " + format_status(s), err=True)

        interval = 1.0
    try:
        reason = run_live(
            conn.read,
            session,
            record=rec,
            duration_s=duration,
            stop_when_converged=stop_when_converged,
            on_progress=progress,
            progress_interval_s=interval,
        )
    finally:
        if display is not None:
            display.stop()
        if rec is not None:
            rec.close()
        conn.close()
    status = session.status()
    if not quiet:
        click.echo(f"seamag: stopped ({reason}); {status.stats.summary()}", err=True)
    if status.samples == 0:
        raise InputDataError(
            f"--port {port}: no valid frame in {status.stats.bytes_in} bytes received; "
            "check --baud and that the MCU sends seamag frames (docs/acquisition.md)"
        )
    result = {"stop_reason": reason, "record": record, "live": status.to_dict()}
    text = [f"seamag live: {status.samples} samples, coverage {100 * status.coverage:.0f} %: {status.message}"]
    if status.offset is not None:
        text.append("live offset h     " + "  ".join(f"{v:10.2f}" for v in status.offset) + "  nT")
    if output is not None:
        import numpy as np

        from .._calibrate import calibrate

        b = session.b
        source = {
            "kind": "serial",
            "port": port,
            "record": record,
            "samples_used": int(b.shape[0]),
            "decode": status.stats.to_dict(),
        }
        cal = calibrate(
            b,
            reference=ref_value,
            method="lm",
            provenance={"input": source, "command": "seamag " + " ".join(sys.argv[1:])},
        )
        if ref_info["kind"] != "estimated":
            cal = cal.with_updates(reference=ref_info)
        cal.save(output, overwrite=overwrite)
        result["batch"] = cal.summary()
        if status.matrix is not None:
            diff = np.linalg.norm(cal.apply(b) - (b - status.offset) @ status.matrix.T, axis=1)
            result["live_vs_batch_max_nt"] = float(diff.max())
            text.append(f"live vs batch lm: largest difference of corrected vectors {diff.max():.2f} nT")
        text.append(f"batch lm: rmse |B|-F {cal.rmse_before:.2f} -> {cal.rmse_after:.2f} nT; wrote {output}")
    click.echo(json.dumps(result, indent=2, allow_nan=False) if as_json else "\n".join(text))
