"""``seamag live``'s work: calibrate from the MCU's serial stream while the vehicle turns.

Its options and help are declared in :mod:`seamag.cli._live` (click alone: ``--help`` imports no numpy).
"""

from __future__ import annotations

import contextlib
import json
import logging
import sys
import types

import click
import numpy as np
from rich.console import Console
from rich.live import Live
from rich.table import Table

from .._tables import verdict_lines, wrap
from ..acquisition import load_sensor_config
from ..acquisition._live import LiveCalibration, StopRule, format_status, run_live
from ..acquisition._mavlink import MavlinkLiveCalibration, udp_reader
from ..errors import InputDataError, UsageError
from ..io import plan_outputs, target_kind
from ..workflow import calibrate_readings, judge, reference_from_options
from ._options import quiet_from

log = logging.getLogger("seamag")


def run(
    ctx,
    port,
    baud,
    mavlink,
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
) -> None:
    """The command's work (``seamag live --help`` says what it does)."""
    plan_outputs(inputs=[config_path, port], outputs=[record, output], overwrite=overwrite)
    ref_value, ref_info = reference_from_options(reference, site, date)
    rule = StopRule(coverage=coverage_target, stable_nt=stable_nt)
    if mavlink:  # docs/acquisition.md: RAW_IMU, SCALED_IMU or HIGHRES_IMU, the onboard calibration undone if sent
        session = MavlinkLiveCalibration(reference=ref_value, rule=rule)
    else:
        session = LiveCalibration(load_sensor_config(config_path), reference=ref_value, rule=rule)
    if port.startswith("udp:"):
        if not mavlink:
            raise UsageError(f"--port {port}: a UDP port carries MAVLink; add --mavlink")
        read, close = udp_reader(port)
        conn = types.SimpleNamespace(read=read, close=close)
    else:
        conn = _serial_port(port, baud)
    if record is None:
        log.warning("no --record: the raw stream is not kept")
    # The recording is created once the port is open (no empty file for a port that failed).
    with contextlib.closing(conn), _recording(record, overwrite) as rec, _display(ctx) as (progress, interval):
        reason = run_live(
            conn.read, session, record=rec, duration_s=duration, stop_when_converged=stop_when_converged,
            on_progress=progress, progress_interval_s=interval,
        )  # fmt: skip
    status = session.status()
    if not quiet_from(ctx):
        click.echo(f"seamag: stopped ({reason}); {status.stats.summary()}", err=True)
    if status.samples == 0:
        what, hint = (
            ("magnetometer message", "ask the autopilot to stream RAW_IMU, SCALED_IMU or HIGHRES_IMU")
            if mavlink
            else ("frame", "check --baud and that the MCU sends seamag frames (docs/acquisition.md)")
        )
        raise InputDataError(f"--port {port}: no valid {what} in {status.stats.bytes_in} bytes received; {hint}")
    result, text = _live_summary(status, reason, record)
    if mavlink:
        result["mavlink"] = {"message": session.decoder.message, "field": session.decoder.note}
        text.append(session.decoder.note)
    if output is not None:
        _final_calibration(session, status, port, record, ref_value, ref_info, output, overwrite, result, text)
    click.echo(json.dumps(result, indent=2, allow_nan=False) if as_json else "\n".join(text))


def _serial_port(port: str, baud: int):
    try:
        import serial
    except ImportError:
        raise UsageError("seamag live needs pyserial: pip install 'seamag[serial]'") from None
    try:
        return serial.serial_for_url(port, baudrate=baud, timeout=0.05)
    except (serial.SerialException, ValueError) as exc:
        raise UsageError(f"--port {port}: cannot open the port ({exc})") from None


@contextlib.contextmanager
def _recording(record, overwrite: bool):
    """The raw-byte recording (None without ``--record``), closed at the end whatever happens."""
    if record is None:
        yield None
        return
    # A FIFO or a device (--record /dev/null) is written into, never replaced, as -o is.
    with open(record, "wb" if overwrite or target_kind(record) == "stream" else "xb") as fh:
        yield fh


@contextlib.contextmanager
def _display(ctx):
    """(progress callback or None, seconds between updates): a rich panel on a terminal, lines otherwise."""
    if quiet_from(ctx):
        yield None, 1.0
    elif sys.stderr.isatty():
        with Live(console=Console(stderr=True), refresh_per_second=4) as display:
            yield (lambda s: display.update(_rich_view(s))), 0.25
    else:
        yield (lambda s: click.echo("seamag: " + format_status(s), err=True)), 1.0


def _live_summary(status, reason: str, record) -> tuple[dict, list[str]]:
    result = {"stop_reason": reason, "record": record, "live": status.to_dict()}
    text = [f"seamag live: {status.samples} samples, coverage {100 * status.coverage:.0f} %: {status.message}"]
    if status.offset is not None:
        text.append("live offset h     " + "  ".join(f"{v:10.2f}" for v in status.offset) + "  nT")
    return result, text


def _final_calibration(session, status, port, record, ref_value, ref_info, output, overwrite, result, text) -> None:
    """``-o``: all received data calibrated by lm (the workflow's one path), judged, written, compared with live."""
    b = session.b
    kind = "mavlink" if isinstance(session, MavlinkLiveCalibration) else "serial"
    source = {"kind": kind, "port": port, "record": record, "samples_used": int(b.shape[0])}
    source["decode"] = status.stats.to_dict()
    provenance = {"input": source, "command": "seamag " + " ".join(sys.argv[1:])}
    cal = calibrate_readings(b, reference=ref_value, reference_info=ref_info, provenance=provenance)
    verdict = judge([cal], strict=False)
    if verdict.problems:  # refused: outside the physical region
        text.append(f"batch lm: not written — {verdict.message}")
        result["batch"] = cal.summary()
        return
    cal.save(output, overwrite=overwrite)
    result["batch"] = cal.summary()
    if status.matrix is not None:
        diff = np.linalg.norm(cal.apply(b) - (b - status.offset) @ status.matrix.T, axis=1)
        result["live_vs_batch_max_nt"] = float(diff.max())
        text.append(f"live vs batch lm: largest difference of corrected vectors {diff.max():.2f} nT")
    text.append(f"batch lm: rmse |B|-F {cal.rmse_before:.2f} -> {cal.rmse_after:.2f} nT; wrote {output}")
    text += [wrap(w) for w in cal.warnings]
    text += verdict_lines(cal)  # the trust rule's word on the final calibration (seamag._trust.assess)
    result["verdict"] = verdict.verdicts[0].to_dict()


def _rich_view(s):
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
