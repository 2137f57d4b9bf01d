"""``seamag compasses``'s work: every compass of an autopilot log calibrated in one run, compared, and the best picked.

Its options and help are declared in :mod:`seamag.cli._compasses` (click alone: ``--help`` imports no numpy).
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from ..errors import UsageError
from ..io import output_set, plan_outputs
from ..io.logs import log_compasses, parse_streams
from ..report._format import fixed, sig
from ..workflow._compasses import calibrate_compasses
from ._options import echo_json


def run(log, reference, field_ned, method, threshold, streams, out, overwrite, as_json) -> None:
    """The command's work (``seamag compasses --help`` says what it does)."""
    chosen = parse_streams(streams)
    if "mag" in chosen:
        raise UsageError("--streams mag=: compasses reads every compass of the log; leave mag out")
    if reference is None and field_ned is None:
        raise UsageError("give the field: --reference F (nT), or --field-ned N,E,D with --method vector")
    ned = _field_ned(field_ned)
    paths: dict[str, Path] = {}
    if out is not None:  # every file checked before any work, then written together or not at all
        paths = {s: _calibration_path(Path(out), log, s) for s in log_compasses(log)}
        Path(out).mkdir(parents=True, exist_ok=True)  # as batch --out: the folder is made, its files planned
        plan_outputs(inputs=[log], outputs=list(paths.values()), overwrite=overwrite)
    res = calibrate_compasses(
        log, reference=reference, field_ned=ned, method=method, streams=chosen, threshold_deg=threshold
    )
    if out is not None:
        with output_set():
            for f in res.fits:
                if f.calibration is not None:
                    f.calibration.save(paths.get(f.stream) or _calibration_path(Path(out), log, f.stream),
                                       overwrite=overwrite)  # fmt: skip
    if as_json:
        echo_json(res.to_dict())
        return
    units = next(f.calibration.units for f in res.fits if f.calibration is not None)
    count = f"{len(res.fits)} compass" + ("" if len(res.fits) == 1 else "es")
    click.echo(f"seamag compasses ({method}) — {Path(log).name}: {count}")
    click.echo(f"{'compass':<24} {'n':>6} {'rmse before':>12} {'after':>10}  verdict")
    for f in res.fits:
        cal = f.calibration
        if cal is None:
            click.echo(f"{f.stream:<24} {'':>6} {'':>12} {'':>10}  {f.decision}")
            continue
        n = cal.metrics["n_samples"]
        click.echo(f"{f.stream:<24} {n:>6} {sig(cal.rmse_before):>12} {sig(cal.rmse_after):>10}  {f.decision}")
    click.echo(f"consistency (median angle between field vectors, deg; |B| difference, {units}):")
    click.echo(f"{'pair':<34} {'angle before':>12} {'after':>8} {'|B| before':>12} {'after':>8}")
    for p in res.pairs:
        pair = f"{p['a']} / {p['b']}"
        click.echo(
            f"{pair:<34} {fixed(p['angle_before_deg'], 1):>12} {fixed(p['angle_after_deg'], 1):>8} "
            f"{sig(p['magnitude_before']):>12} {sig(p['magnitude_after']):>8}"
        )
    for f in res.fits:
        if f.flag:
            click.echo(f"flag: {f.stream}: {f.flag}")
    click.echo(f"best: {res.reason}")


def _calibration_path(folder: Path, log: str, stream: str) -> Path:
    """``DIR/<log>.<compass>.cal.json`` (``MAG[1]`` → ``MAG_1``, ``sensor_mag:0`` → ``sensor_mag_0``)."""
    name = stream.replace("[", "_").replace("]", "").replace(":", "_")
    return folder / f"{Path(log).stem}.{name}.cal.json"


def _field_ned(text: str | None) -> np.ndarray | None:
    if text is None:
        return None
    try:
        v = np.array([float(x) for x in text.split(",")])
    except ValueError:
        v = np.array([])
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise UsageError(f"--field-ned {text}: give the field as N,E,D in nT (three numbers)")
    return v
