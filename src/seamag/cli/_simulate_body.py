"""``seamag simulate``'s work: a calibration manoeuvre with known truth, or the files of a survey or a compensation box.

Its options and help are declared in :mod:`seamag.cli._simulate` (click alone: ``--help`` imports no numpy).
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

from .._scenarios import (
    FILE_SCENARIOS,
    anomaly_survey_truth,
    observatory_file_name,
    simulate_anomaly_survey,
)
from .._simulate import simulate as run_simulation
from ..acquisition import write_frames_for_simulation
from ..compensation import simulate_box
from ..errors import UsageError
from ..io import atomic_write, output_set, plan_outputs, write_table
from ..survey import write_iaga2002

log = logging.getLogger("seamag")


def run(
    scenario,
    output,
    seed,
    duration,
    rate,
    manoeuvre_path,
    observatory_path,
    truth,
    lag_s,
    temperature_c,
    frames_path,
    corrupt,
    state_lag,
    overwrite,
) -> None:
    """The command's work (``seamag simulate --help`` says what it does)."""
    if scenario in FILE_SCENARIOS:
        _refuse_for_files(scenario, duration, lag_s, temperature_c, frames_path, corrupt, state_lag)
        if scenario == "anomaly-survey":
            _anomaly_survey(output, seed, duration, rate, manoeuvre_path, observatory_path, truth, overwrite)
        else:
            _compensation_box(output, seed, rate, manoeuvre_path, observatory_path, truth, overwrite)
        return
    for flag, value in (("--manoeuvre", manoeuvre_path), ("--observatory", observatory_path)):
        if value is not None:
            raise UsageError(f"{flag} goes with the anomaly-survey scenario")
    rate = 10.0 if rate is None else rate
    plan_outputs(inputs=[], outputs=[output, truth, frames_path], overwrite=overwrite)
    if frames_path is None and corrupt:
        raise UsageError("--corrupt goes with --frames FILE")
    extra = {}
    if temperature_c is not None:
        if scenario != "descent":
            raise UsageError("--temperature goes with the descent scenario")
        try:
            start_c, end_c = (float(v) for v in temperature_c.split(","))
        except ValueError:
            raise UsageError(f"--temperature: {temperature_c!r} is not START,END in degC, e.g. 20,2") from None
        extra["temperature_c"] = (start_c, end_c)
    if state_lag is not None:
        lags = {}
        for item in state_lag.split(","):
            col, sep, value = item.partition("=")
            try:
                lags[col.strip()] = float(value) if sep and col.strip() else float("nan")
            except ValueError:
                lags[col.strip()] = float("nan")
            if not math.isfinite(lags[col.strip()]):
                raise UsageError(f"--state-lag: {item.strip()!r} is not COL=SECONDS (e.g. current_2=0.3)")
        extra["state_lag"] = lags
    sim = run_simulation(
        scenario, seed=0 if seed is None else seed, duration_s=duration, rate_hz=rate, lag_s=lag_s, **extra
    )
    with output_set():  # the record, --truth and --frames land together or not at all
        write_table(output, sim.columns, overwrite=overwrite)
        if truth is not None:
            with atomic_write(truth, overwrite=overwrite) as fh:
                fh.write(json.dumps(sim.truth, indent=2) + "\n")
        if frames_path is not None:
            info = write_frames_for_simulation(
                frames_path, sim.columns, corrupt=corrupt, seed=seed, overwrite=overwrite
            )
    if frames_path is not None:
        log.info("wrote %s (%d frames, %d damaged)", frames_path, info["frames"], info["corrupted"])
    log.info("wrote %s (%d samples)", output, sim.b_raw.shape[0])


def _refuse_for_files(scenario, duration, lag_s, temperature_c, frames_path, corrupt, state_lag) -> None:
    """The options of a calibration record that a survey's or a box's files do not take, refused by name."""
    given = {
        "--duration": duration is not None and scenario == "compensation-box",
        "--lag": bool(lag_s),
        "--temperature": temperature_c is not None,
        "--frames": frames_path is not None,
        "--corrupt": bool(corrupt),
        "--state-lag": state_lag is not None,
    }
    for flag, on in given.items():
        if on:
            what = "its legs set its length" if flag == "--duration" else "it writes no calibration record of that kind"
            raise UsageError(f"{flag} does not go with the {scenario} scenario ({what})")


def _anomaly_survey(output, seed, duration, rate, manoeuvre_path, observatory_path, truth, overwrite) -> None:
    """The survey CSV, the calibration manoeuvre's CSV, the observatory's IAGA-2002 day and the truth."""
    out = Path(output)
    manoeuvre_path = manoeuvre_path or str(out.with_name(f"{out.stem}-manoeuvre.csv"))
    settings = {"calibration_s": 600.0 if duration is None else duration, "rate_hz": 1.0 if rate is None else rate}
    sim = simulate_anomaly_survey(0 if seed is None else seed, **settings)
    observatory_path = observatory_path or str(out.with_name(observatory_file_name(sim)))
    plan_outputs(inputs=[], outputs=[output, manoeuvre_path, observatory_path, truth], overwrite=overwrite)
    with output_set():  # the survey, the manoeuvre, the observatory and --truth land together or not at all
        write_table(output, {k: v for k, v in sim.survey.items() if k != "t"}, overwrite=overwrite)
        write_table(manoeuvre_path, {k: v for k, v in sim.calibration.items() if k != "t"}, overwrite=overwrite)
        write_iaga2002(observatory_path, sim.observatory, overwrite=overwrite)
        if truth is not None:
            with atomic_write(truth, overwrite=overwrite) as fh:
                fh.write(json.dumps(anomaly_survey_truth(sim), indent=2) + "\n")
    quiet = anomaly_survey_truth(sim)["quiet"]
    log.info("wrote %s (%d survey samples)", output, sim.survey["x"].size)
    log.info("wrote %s (%d samples of the calibration manoeuvre)", manoeuvre_path, sim.calibration["x"].size)
    log.info("wrote %s (the observatory's day; its quiet night: --variation-quiet %s)", observatory_path, quiet)


def _compensation_box(output, seed, rate, manoeuvre_path, observatory_path, truth, overwrite) -> None:
    """The compensation box's CSV (``seamag compensate``) and its truth, as ``seamag compensate --simulate``."""
    for flag, value in (("--manoeuvre", manoeuvre_path), ("--observatory", observatory_path)):
        if value is not None:
            raise UsageError(f"{flag} goes with the anomaly-survey scenario")
    plan_outputs(inputs=[], outputs=[output, truth], overwrite=overwrite)
    box = simulate_box(seed=0 if seed is None else seed, rate_hz=10.0 if rate is None else rate)
    with output_set():
        write_table(output, box.columns, overwrite=overwrite)
        if truth is not None:
            with atomic_write(truth, overwrite=overwrite) as fh:
                fh.write(json.dumps(box.truth, indent=2) + "\n")
    log.info("wrote %s (%d samples of a compensation box)", output, box.t_s.size)
