"""The simulator's scenarios: their names, default lengths, site and date, and trajectories.

The attitude of each scenario (``seamag simulate SCENARIO``, described in
:mod:`seamag._simulate`), the thrusters' current schedules, the ``descent``
temperature profile and the smooth (Gauss–Markov) noise they are drawn with.
All draws take the caller's ``numpy`` generator, in the order
:func:`seamag._simulate.simulate` makes them.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import date, datetime

import numpy as np
from numpy.typing import NDArray
from scipy.signal import lfilter

from ._attitude import ned_to_body
from ._declared import FILE_SCENARIOS, SCENARIOS
from ._igrf import igrf_track
from ._model import correction_from_error_model
from ._sensor_model import SensorErrors, Thrusters, state_forward_model
from .survey import VariationRecord

__all__ = [
    "DURATIONS_S",
    "FILE_SCENARIOS",
    "PAPER_DATE",
    "PAPER_SITE",
    "SCENARIOS",
    "AnomalySurvey",
    "anomaly_survey_truth",
    "observatory_file_name",
    "simulate_anomaly_survey",
]


#: Default record lengths, seconds.
DURATIONS_S = {
    "paper-spin": 3600.0,
    "tumble": 600.0,
    "survey": 1920.0,
    "level-spin": 600.0,
    "tilted-spin": 600.0,
    "thrusters": 1200.0,
    "descent": 3000.0,
}

#: The paper's Duanqiao work area on the Southwest Indian Ridge (approximate centre).
PAPER_SITE = (-37.65, 50.40, 3000.0)
PAPER_DATE = date(2019, 1, 1)


def _smooth_noise(rng: np.random.Generator, n: int, dt: float, tau_s: float, std: float) -> NDArray[np.float64]:
    """First-order Gauss–Markov process (correlation time ``tau_s``), stationary std ``std``."""
    a = np.exp(-dt / tau_s)
    e = rng.normal(scale=std * np.sqrt(1 - a * a), size=n)
    x0 = rng.normal(scale=std)
    return lfilter([1.0], [1.0, -a], e, zi=[a * x0])[0]


def _attitude(scenario: str, t: NDArray[np.float64], rng: np.random.Generator, dt: float):
    n = t.size
    if scenario == "paper-spin":
        # O-turns at ~1 °/s (rate wanders ±0.15 °/s), gentle roll/pitch: a hovering vehicle.
        rate = 1.0 + _smooth_noise(rng, n, dt, 120.0, 0.15)
        heading = np.cumsum(rate) * dt + rng.uniform(0, 360)
        roll = 1.5 * np.sin(2 * np.pi * t / 37.0 + rng.uniform(0, 6.3)) + _smooth_noise(rng, n, dt, 5.0, 0.4)
        pitch = 1.0 * np.sin(2 * np.pi * t / 53.0 + rng.uniform(0, 6.3)) + _smooth_noise(rng, n, dt, 5.0, 0.3)
    elif scenario == "tumble":
        heading = 360.0 * t / 97.0 + rng.uniform(0, 360)
        pitch = 85.0 * np.sin(2 * np.pi * t / 61.0 + rng.uniform(0, 6.3))
        roll = 180.0 * np.sin(2 * np.pi * t / 43.0 + rng.uniform(0, 6.3))
    elif scenario in ("level-spin", "tilted-spin"):
        heading = 3.0 * t + rng.uniform(0, 360)
        tilt = scenario == "tilted-spin"
        roll = np.full(n, -3.0 if tilt else 0.0)
        pitch = np.full(n, 4.0 if tilt else 0.0)
    elif scenario == "survey":
        line_s = 240.0
        headings = np.array([0.0, 180.0, 90.0, 270.0, 45.0, 225.0, 135.0, 315.0])
        k = np.minimum((t // line_s).astype(int), headings.size - 1) % headings.size
        heading = headings[k] + _smooth_noise(rng, n, dt, 20.0, 2.0)
        pitch = 6.0 * np.sin(2 * np.pi * t / 11.0) * 0.5 + _smooth_noise(rng, n, dt, 8.0, 3.0)
        roll = 4.0 * np.sin(2 * np.pi * t / 7.0) * 0.5 + _smooth_noise(rng, n, dt, 6.0, 2.0)
    elif scenario == "thrusters":
        # Tilted figure-eights: a lemniscate of Gerono (north = sin s, east = sin 2s / 2) flown at a
        # 90 s period, its axis turning once every 10 min so every heading is flown, climbing on one
        # lobe and diving on the other; the tilt amplitudes breathe slowly so attitudes fill a band.
        s = 2 * np.pi * t / 90.0 + rng.uniform(0, 6.3)
        heading = np.rad2deg(np.unwrap(np.arctan2(np.cos(2 * s), np.cos(s)))) + 360.0 * t / 600.0
        heading = heading + rng.uniform(0, 360)
        pitch_amp = 20.0 + 10.0 * np.sin(2 * np.pi * t / 410.0 + rng.uniform(0, 6.3))
        roll_amp = 15.0 + 8.0 * np.sin(2 * np.pi * t / 290.0 + rng.uniform(0, 6.3))
        pitch = pitch_amp * np.sin(s + 0.7) + _smooth_noise(rng, n, dt, 4.0, 1.0)
        roll = roll_amp * np.sin(2 * s + 1.3) + _smooth_noise(rng, n, dt, 4.0, 1.0)
    elif scenario == "descent":
        # Spiral descent: turning at ~4 °/s with pitch and roll oscillations.
        rate = 4.0 + _smooth_noise(rng, n, dt, 60.0, 0.5)
        heading = np.cumsum(rate) * dt + rng.uniform(0, 360)
        pitch = 15.0 * np.sin(2 * np.pi * t / 47.0 + rng.uniform(0, 6.3)) + _smooth_noise(rng, n, dt, 5.0, 1.0)
        roll = 12.0 * np.sin(2 * np.pi * t / 31.0 + rng.uniform(0, 6.3)) + _smooth_noise(rng, n, dt, 5.0, 1.0)
    else:  # pragma: no cover - checked by simulate()
        raise AssertionError(scenario)
    roll = (roll + 180.0) % 360.0 - 180.0
    return roll, pitch, np.mod(heading, 360.0)


def _current_schedule(
    rng: np.random.Generator, t: NDArray[np.float64], thrusters: Thrusters, lags_s: tuple[float, ...] = ()
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One current per thruster (A): steps and ramps of random length and level, each on its own clock.

    A segment either holds its level and jumps at its end (a step) or runs
    linearly to the next level (a ramp); one level in six is zero (thruster
    off). The schedules are drawn independently of the attitude. Returns the
    currents at ``t`` and as logged, at ``t − τⱼ`` (``lags_s[j]``, s; 0 where not given).
    """
    k = len(thrusters.coefficients_nt_per_a)
    out = np.empty((t.size, k))
    logged = np.empty((t.size, k))
    t_end = float(t[-1]) if t.size else 0.0
    for j in range(k):
        knots_t, knots_u = [0.0], []
        level = rng.uniform(0.0, thrusters.max_current_a)
        knots_u.append(level)
        cursor = 0.0
        while cursor <= t_end:
            dur = rng.uniform(thrusters.min_segment_s, thrusters.max_segment_s)
            new = 0.0 if rng.uniform() < 1 / 6 else rng.uniform(0.0, thrusters.max_current_a)
            if rng.uniform() < 0.5:  # step: hold, then jump within a millisecond
                knots_t += [cursor + dur, cursor + dur + 1e-3]
                knots_u += [level, new]
            else:  # ramp
                knots_t.append(cursor + dur)
                knots_u.append(new)
            level, cursor = new, cursor + dur + 1e-3
        out[:, j] = np.interp(t, knots_t, knots_u)
        logged[:, j] = np.interp(t - (lags_s[j] if j < len(lags_s) else 0.0), knots_t, knots_u)
    return out, logged


def _temperature_profile(t: NDArray[np.float64], start_c: float, end_c: float) -> NDArray[np.float64]:
    """Sensor temperature (°C) cooling from ``start_c`` to ``end_c`` over the record.

    An exponential approach with a time constant of a third of the record,
    scaled to start and end exactly at the given temperatures (constant when
    they are equal).
    """
    span = float(t[-1] - t[0]) if t.size > 1 else 1.0
    tau = span / 3.0
    shape = (np.exp(-(t - t[0]) / tau) - np.exp(-span / tau)) / (1.0 - np.exp(-span / tau))
    return end_c + (start_c - end_c) * shape


# --------------------------------------------------------------------------- anomaly survey (issue 25)

#: μ0/4π in nT·m³ per A·m² (1e-7 T·m/A): the dipole field is this × [3(m·r̂)r̂ − m]/r³.
_MU0_4PI_NT = 100.0


@dataclass(frozen=True, eq=False)
class AnomalySurvey:
    """A survey over a buried dipole on a day with a diurnal variation, its observatory, and the truth.

    Attributes
    ----------
    calibration : dict of ndarray
        The calibration manoeuvre (a tumble at a site 2 km south of the survey, with the day's
        variation in it): ``time`` (datetime64, UTC), ``t`` (s), ``x, y, z`` (raw, nT),
        ``roll, pitch, heading`` (deg), ``lat, lon`` (deg), ``depth`` (m).
    survey : dict of ndarray
        The survey lines, the same columns plus ``line`` (the line flown; −1 on the transits).
    observatory : VariationRecord
        One-minute record of the whole UTC day at a station ``station_km`` away (its own IGRF field
        plus the same external variation and 0.1 nT noise), as an observatory would give it.
    truth : dict
        ``anomaly`` (n,): the dipole's total-field anomaly ``|B + b| − |B|`` at each survey sample;
        ``anomaly_ned`` (n, 3): its vector ``b``; ``variation`` (n,): the external field's change of F at
        the vehicle; ``calibration_variation``: the same along the manoeuvre; ``quiet``: a night-time
        interval (start, end) where the variation is zero; ``W``, ``h``; ``site``; ``dipole``.
    """

    calibration: dict
    survey: dict
    observatory: VariationRecord
    truth: dict


def _diurnal(t_utc_h: NDArray[np.float64], lon_deg: float, amplitude_nt: float, bay_nt: float, bay_utc_h: float):
    """The day's external variation's scale (nT): a daytime Sq bump (zero at night) plus a 30-min bay."""
    local = (t_utc_h + lon_deg / 15.0) % 24.0
    sq = amplitude_nt * np.clip(np.sin(np.pi * (local - 6.0) / 12.0), 0.0, None) ** 1.5
    return sq + bay_nt * np.exp(-0.5 * ((t_utc_h - bay_utc_h) / 0.25) ** 2)


def _lawnmower(n_lines: int, length_m: float, spacing_m: float, ties: tuple[float, ...]):
    """Waypoints (east, north, metres) and the line number of each leg (−1: a transit)."""
    points, legs = [(0.0, 0.0)], []
    for k in range(n_lines):
        east = k * spacing_m
        north = length_m if k % 2 == 0 else 0.0
        if k:
            points.append((east, points[-1][1]))
            legs.append(-1)
        points.append((east, north))
        legs.append(k)
    east_end = (n_lines - 1) * spacing_m
    for j, north in enumerate(ties):
        start, end = (east_end, -0.0) if points[-1][0] > east_end / 2 else (0.0, east_end)
        points.append((start, north))
        legs.append(-1)
        points.append((end, north))
        legs.append(n_lines + j)
    return np.array(points), legs


def simulate_anomaly_survey(
    seed: int | None = 0,
    *,
    sensor: SensorErrors | None = None,
    site: tuple[float, float, float] = PAPER_SITE,
    day: date = PAPER_DATE,
    dipole_moment_am2: float = 1.0e6,
    dipole_below_m: float = 100.0,
    variation_nt: float = 40.0,
    bay_nt: float = 15.0,
    station_km: float = 40.0,
    speed_m_s: float = 1.5,
    rate_hz: float = 1.0,
    calibration_s: float = 600.0,
) -> AnomalySurvey:
    """A magnetic survey over a known anomaly on a day with diurnal variation, and its observatory.

    The vehicle calibrates first (``calibration_s`` of tumbling 2 km south of the survey, 10 Hz,
    starting 06:00 UTC), then flies six 800 m north–south lines 150 m apart and three east–west tie
    lines (at 100, 400 and 400 m north: the last two over the same ground on opposite headings) at
    ``speed_m_s``, ``dipole_below_m`` above a magnetic dipole induced along the main field (moment
    ``dipole_moment_am2``, about 200 nT at 100 m for 10⁶ A·m²) at the centre of the lines. The
    external field is a daytime Sq bump of ``variation_nt`` (zero at night, local time from the
    longitude) plus a 30-minute bay of ``bay_nt`` at 07:00 UTC, along a fixed direction; over the
    survey the total field changes by 20–50 nT. The sensor has the paper's errors (``SensorErrors``,
    noise 2 nT per axis by default); pitch and roll oscillate by a few degrees, the heading crabs
    by about 2° about the course.

    Returns
    -------
    AnomalySurvey
    """
    rng = np.random.default_rng(seed)
    sensor = sensor or SensorErrors(noise_nt=2.0)
    w, h = correction_from_error_model(sensor.a_soft, sensor.hard_iron_nt)
    lat0, lon0, depth0 = site
    m_per_deg_lon = 111_320.0 * np.cos(np.deg2rad(lat0))
    t0 = np.datetime64(datetime(day.year, day.month, day.day, 6, 0), "ns")
    direction = np.array([0.8, 0.2, -0.55]) / np.linalg.norm([0.8, 0.2, -0.55])

    def external(times: NDArray[np.datetime64]) -> NDArray[np.float64]:
        hours = (times - np.datetime64(datetime(day.year, day.month, day.day), "ns")) / np.timedelta64(3600, "s")
        return _diurnal(np.asarray(hours, dtype=float), lon0, variation_nt, bay_nt, 7.0)[:, None] * direction

    # the calibration manoeuvre, 2 km south of the survey's origin, 10 Hz
    dt_c = 0.1
    tc = np.arange(int(round(calibration_s / dt_c))) * dt_c
    roll_c, pitch_c, heading_c = _attitude("tumble", tc, rng, dt_c)
    cal_lat, cal_lon = lat0 - 2000.0 / 111_320.0, lon0
    time_c = t0 + (tc * 1e9).astype("timedelta64[ns]")
    main_c = igrf_track(np.full(tc.size, cal_lat), np.full(tc.size, cal_lon), np.full(tc.size, depth0 - 100.0), time_c)
    ext_c = external(time_c)
    b_c = ned_to_body(np.asarray(main_c.ned) + ext_c, roll_c, pitch_c, heading_c)
    raw_c = state_forward_model(b_c, w, h) + rng.normal(scale=sensor.noise_nt, size=b_c.shape)

    # the survey lines, from just after the manoeuvre
    waypoints, legs = _lawnmower(6, 800.0, 150.0, (100.0, 400.0, 400.0))
    seg = np.diff(waypoints, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    ends = np.r_[0.0, np.cumsum(seg_len)]
    s = np.arange(0.0, ends[-1], speed_m_s / rate_hz)
    k = np.clip(np.searchsorted(ends, s, side="right") - 1, 0, seg.shape[0] - 1)
    frac = (s - ends[k]) / seg_len[k]
    east = waypoints[k, 0] + frac * seg[k, 0]
    north = waypoints[k, 1] + frac * seg[k, 1]
    n = s.size
    dt = 1.0 / rate_hz
    ts = calibration_s + 60.0 + np.arange(n) * dt
    time_s = t0 + (ts * 1e9).astype("timedelta64[ns]")
    course = np.degrees(np.arctan2(seg[k, 0], seg[k, 1])) % 360.0
    heading = (course + _smooth_noise(rng, n, dt, 30.0, 2.0)) % 360.0
    pitch = 3.0 * np.sin(2 * np.pi * ts / 17.0) + _smooth_noise(rng, n, dt, 8.0, 1.0)
    roll = 2.0 * np.sin(2 * np.pi * ts / 11.0) + _smooth_noise(rng, n, dt, 6.0, 1.0)
    lat = lat0 + north / 111_320.0
    lon = lon0 + east / m_per_deg_lon
    depth = np.full(n, depth0 - dipole_below_m) + _smooth_noise(rng, n, dt, 60.0, 0.5)
    main = np.asarray(igrf_track(lat, lon, depth, time_s).ned)
    # the dipole, induced along the main field at its position, under the lines' centre
    source = np.array([400.0, 375.0, depth0])  # north, east, depth (m): the survey's middle
    u_main = main.mean(axis=0) / np.linalg.norm(main.mean(axis=0))
    moment = dipole_moment_am2 * u_main
    r = np.column_stack([north - source[0], east - source[1], depth - source[2]])
    dist = np.linalg.norm(r, axis=1)
    r_hat = r / dist[:, None]
    b_dip = _MU0_4PI_NT * (3.0 * (r_hat @ moment)[:, None] * r_hat - moment) / dist[:, None] ** 3
    ext = external(time_s)
    b_body = ned_to_body(main + b_dip + ext, roll, pitch, heading)
    raw = state_forward_model(b_body, w, h) + rng.normal(scale=sensor.noise_nt, size=b_body.shape)
    f_main = np.linalg.norm(main, axis=1)
    anomaly = np.linalg.norm(main + b_dip, axis=1) - f_main
    variation = np.linalg.norm(main + b_dip + ext, axis=1) - np.linalg.norm(main + b_dip, axis=1)

    # the observatory: the whole UTC day, one-minute samples, station_km to the north-east
    off = station_km * 1000.0 / np.sqrt(2.0)
    st_lat, st_lon = lat0 + off / 111_320.0, lon0 + off / m_per_deg_lon
    minutes = np.datetime64(datetime(day.year, day.month, day.day), "ns") + np.arange(1440) * np.timedelta64(60, "s")
    main_st = np.asarray(igrf_track(np.full(1440, st_lat), np.full(1440, st_lon), np.zeros(1440), minutes).ned)
    vec_st = main_st + external(minutes) + rng.normal(scale=0.1, size=(1440, 3))
    observatory = VariationRecord(
        "simulated", "observatory", minutes, np.linalg.norm(vec_st, axis=1), vec_st, 60.0, "SIM",
        float(st_lat), float(st_lon), 0.0, {"Data Type": "variation"}, np.zeros(1440, dtype=bool),
    )  # fmt: skip
    f_cal_true = np.linalg.norm(np.asarray(main_c.ned) + ext_c, axis=1) - np.linalg.norm(main_c.ned, axis=1)
    day0 = np.datetime64(datetime(day.year, day.month, day.day), "ns")
    # local night: the Sq bump is zero from 18 h to 6 h local time; 00:00-02:00 UTC is 03:22-05:22 at 50.4° E
    quiet = (day0 + np.timedelta64(0, "h"), day0 + np.timedelta64(2, "h"))
    calibration = {
        "time": time_c, "t": tc, "x": raw_c[:, 0], "y": raw_c[:, 1], "z": raw_c[:, 2],
        "roll": roll_c, "pitch": pitch_c, "heading": heading_c,
        "lat": np.full(tc.size, cal_lat), "lon": np.full(tc.size, cal_lon), "depth": np.full(tc.size, depth0 - 100.0),
    }  # fmt: skip
    survey = {
        "time": time_s, "t": ts, "x": raw[:, 0], "y": raw[:, 1], "z": raw[:, 2],
        "roll": roll, "pitch": pitch, "heading": heading, "lat": lat, "lon": lon, "depth": depth,
        "line": np.asarray(legs)[k],
    }  # fmt: skip
    truth = {
        "anomaly": anomaly,
        "anomaly_ned": b_dip,
        "variation": variation,
        "calibration_variation": f_cal_true,
        "quiet": quiet,
        "W": w,
        "h": h,
        "site": site,
        "dipole": {"north_m": 400.0, "east_m": 375.0, "depth_m": depth0, "moment_am2": dipole_moment_am2},
        "noise_nt": sensor.noise_nt,
        "station_km": station_km,
    }
    return AnomalySurvey(calibration, survey, observatory, truth)


# --------------------------------------------------------------------------- scenarios of several files (issue 25)


def _iso_utc(t: np.datetime64) -> str:
    """A UTC instant as ``YYYY-MM-DDTHH:MM:SS``."""
    return str(np.datetime64(t, "s"))


def anomaly_survey_truth(sim: AnomalySurvey) -> dict:
    """The truth of :func:`simulate_anomaly_survey` as JSON-ready values (``seamag simulate anomaly-survey --truth``).

    Parameters
    ----------
    sim : AnomalySurvey

    Returns
    -------
    dict
        ``anomaly`` (nT, one per survey row, in the survey file's order), ``anomaly_ned`` (nT, NED rows),
        ``variation`` (nT, the external field's change of F at each survey row), ``calibration_variation`` (nT,
        per manoeuvre row), ``W`` and ``h`` (nT) of the sensor, ``quiet`` (the night interval where the variation
        is zero, as ``START,END`` for ``--variation-quiet``), ``site``, ``dipole``, ``noise_nt``, ``station_km``,
        ``station`` (code, latitude, longitude).
    """
    t = sim.truth
    obs = sim.observatory
    return {
        "scenario": "anomaly-survey",
        "anomaly": np.asarray(t["anomaly"], dtype=float).tolist(),
        "anomaly_ned": np.asarray(t["anomaly_ned"], dtype=float).tolist(),
        "variation": np.asarray(t["variation"], dtype=float).tolist(),
        "calibration_variation": np.asarray(t["calibration_variation"], dtype=float).tolist(),
        "W": np.asarray(t["W"], dtype=float).tolist(),
        "h": np.asarray(t["h"], dtype=float).tolist(),
        "quiet": ",".join(_iso_utc(q)[:16] for q in t["quiet"]),
        "site": list(t["site"]),
        "dipole": dict(t["dipole"]),
        "noise_nt": float(t["noise_nt"]),
        "station_km": float(t["station_km"]),
        "station": {"code": obs.station, "lat": obs.lat, "lon": obs.lon},
        "units": "nT",
    }


def observatory_file_name(sim: AnomalySurvey) -> str:
    """The IAGA-2002 name of the simulated observatory's day: code, date, ``vmin.min`` (``sim20190101vmin.min``)."""
    day = str(np.datetime64(sim.observatory.time[0], "D")).replace("-", "")
    return f"{(sim.observatory.station or 'sim').lower()}{day}vmin.min"
