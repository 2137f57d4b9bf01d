"""Simulated calibration manoeuvres with known truth (seeded).

Scenarios (``seamag simulate SCENARIO``):

``paper-spin``
    The paper's manoeuvre (PAPER.md §5): an hour of rudder-driven O-turns at
    about 1 °/s while hovering at 3000 m in the Southwest Indian Ridge
    "Duanqiao" work area (about 37.65° S, 50.40° E), 10 Hz. Roll and pitch stay
    within a few degrees (slow oscillation plus jitter), so the vertical axis is
    barely excited — the level-spin case the paper's ellipsoid fit failed on.
``tumble``
    Ten minutes of full-sphere attitudes (heading sweeping, pitch ±85°, roll
    through ±180°) at the same site: every parameter is determined.
``level-spin``
    Ten minutes of turning at 3 °/s about the vertical, exactly level (no roll
    or pitch at all): a single-axis rotation, the extreme of the paper's case,
    with the mirror offset (``docs/uncertainty.md``).
``tilted-spin``
    The same at a constant pitch of 4° and roll of −3°: still a single-axis
    rotation (about the vertical, which is now tilted in the body frame).
``survey``
    Comb-pattern survey lines at several headings, 1.5 m/s at 2900 m depth,
    with realistic pitch (±6°) and roll (±4°) oscillations: held-out data to
    check a calibration on attitudes it was not fitted to.

Every scenario uses the sensor errors of the paper's worked example, eq.
(4)–(7) (misalignment [1.2, −1.4, 0.3]°, non-orthogonality α, β, γ = 1.2°,
1.4°, 0.3°, scale [1.12, 1.01, 0.96]), a hard iron ``H_hard = [420, −260,
610] nT`` and white noise of 3 nT per axis; the Earth's field is the IGRF-14
vector at the site and date (2019-01-01), constant in time for the hovering
scenarios and following the track for ``survey``. Raw total-field errors are
thousands of nT, far above Table 1's 96–292 nT: the paper's errors are
after its system's own pre-scaling, ours are the full eq. (4)–(7) errors.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import date, datetime, timedelta

import numpy as np
from numpy.typing import NDArray
from scipy.signal import lfilter

from ._attitude import ned_to_body
from ._model import (
    correction_from_error_model,
    decompose_correction,
    forward_model,
    scalar_reduction,
    soft_iron_matrix,
)
from .errors import UsageError

__all__ = ["SCENARIOS", "Simulation", "SensorErrors", "simulate"]

SCENARIOS = ("paper-spin", "tumble", "survey", "level-spin", "tilted-spin")

#: The paper's Duanqiao work area on the Southwest Indian Ridge (approximate centre).
PAPER_SITE = (-37.65, 50.40, 3000.0)
PAPER_DATE = date(2019, 1, 1)


@dataclass(frozen=True)
class SensorErrors:
    """The simulated sensor: the paper's error terms, hard iron and noise.

    Attributes
    ----------
    misalignment_deg, nonorthogonality_deg : tuple of float
        ``[Δx, Δy, Δz]`` and ``[α, β, γ]`` in degrees (eq. 2–3).
    scale : tuple of float
        ``[s_X, s_Y, s_Z]`` (eq. 6).
    hard_iron_nt : tuple of float
        ``H_hard`` in nT (eq. 1).
    noise_nt : float
        Standard deviation of the white noise ``w`` per axis, nT.
    """

    misalignment_deg: tuple[float, float, float] = (1.2, -1.4, 0.3)
    nonorthogonality_deg: tuple[float, float, float] = (1.2, 1.4, 0.3)
    scale: tuple[float, float, float] = (1.12, 1.01, 0.96)
    hard_iron_nt: tuple[float, float, float] = (420.0, -260.0, 610.0)
    noise_nt: float = 3.0

    @property
    def a_soft(self) -> NDArray[np.float64]:
        """``A_soft = C_M·C_NO·C_SF``."""
        return soft_iron_matrix(self.misalignment_deg, self.nonorthogonality_deg, self.scale)


@dataclass
class Simulation:
    """A simulated record and its truth.

    Attributes
    ----------
    columns : dict of ndarray
        ``t`` (s), ``x, y, z`` (raw readings, nT), ``roll, pitch, heading``
        (degrees), ``lat, lon`` (degrees), ``depth`` (m below sea level).
    b_raw, b_true : ndarray, shape (n, 3)
        Raw readings and the true body-frame field (nT).
    field_ned : ndarray, shape (n, 3)
        True Earth field in NED (nT).
    reference : ndarray, shape (n,)
        True total field ``|field_ned|`` (nT).
    truth : dict
        JSON-ready: scenario, seed, ``W``, ``h``, ``R`` (scalar reduction),
        ``A_soft``, ``H_hard``, paper terms, field, noise, site, date.
    """

    columns: dict[str, NDArray[np.float64]]
    b_raw: NDArray[np.float64]
    b_true: NDArray[np.float64]
    field_ned: NDArray[np.float64]
    reference: NDArray[np.float64]
    truth: dict = field(default_factory=dict)

    @property
    def attitude(self) -> NDArray[np.float64]:
        """``(n, 3)`` roll, pitch, heading in degrees."""
        return np.column_stack([self.columns["roll"], self.columns["pitch"], self.columns["heading"]])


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
    else:  # pragma: no cover - checked by simulate()
        raise AssertionError(scenario)
    roll = (roll + 180.0) % 360.0 - 180.0
    return roll, pitch, np.mod(heading, 360.0)


def simulate(
    scenario: str,
    *,
    seed: int | None = 0,
    duration_s: float | None = None,
    rate_hz: float = 10.0,
    sensor: SensorErrors | None = None,
    site: tuple[float, float, float] = PAPER_SITE,
    start: date | datetime = PAPER_DATE,
) -> Simulation:
    """Simulate a calibration manoeuvre with eq. (1) and the IGRF field.

    Parameters
    ----------
    scenario : {"paper-spin", "tumble", "survey", "level-spin", "tilted-spin"}
    seed : int or None
        Seed of ``numpy.random.default_rng``; the same seed gives the same record.
    duration_s : float, optional
        Record length in seconds (defaults: paper-spin 3600, tumble 600,
        survey 1920 = eight 4-minute lines).
    rate_hz : float
        Sample rate, Hz.
    sensor : SensorErrors, optional
        Sensor errors (default: the paper's worked example, see module notes).
    site : (lat, lon, depth_m)
        Degrees, degrees, metres below sea level.
    start : date or datetime
        Time of the first sample (UTC).

    Returns
    -------
    Simulation

    Examples
    --------
    >>> sim = simulate("tumble", seed=1, duration_s=60)
    >>> sim.b_raw.shape
    (600, 3)
    """
    from ._igrf import igrf_field, igrf_track

    if scenario not in SCENARIOS:
        raise UsageError(f"scenario: unknown scenario {scenario!r}; choose one of {', '.join(SCENARIOS)}")
    if rate_hz <= 0 or (duration_s is not None and duration_s <= 0):
        raise UsageError("duration and rate must be positive")
    sensor = sensor or SensorErrors()
    rng = np.random.default_rng(seed)
    duration = (
        duration_s
        or {"paper-spin": 3600.0, "tumble": 600.0, "survey": 1920.0, "level-spin": 600.0, "tilted-spin": 600.0}[
            scenario
        ]
    )
    dt = 1.0 / rate_hz
    n = int(round(duration * rate_hz))
    if n < 2:
        raise UsageError("the record would hold fewer than two samples; lengthen duration_s")
    t = np.arange(n) * dt
    roll, pitch, heading = _attitude(scenario, t, rng, dt)
    lat0, lon0, depth0 = site
    if isinstance(start, datetime):
        t0 = start
    else:
        t0 = datetime(start.year, start.month, start.day)
    if scenario == "survey":
        speed = 1.5  # m/s
        north = np.cumsum(speed * np.cos(np.deg2rad(heading))) * dt
        east = np.cumsum(speed * np.sin(np.deg2rad(heading))) * dt
        lat = lat0 + north / 111_320.0
        lon = lon0 + east / (111_320.0 * np.cos(np.deg2rad(lat0)))
        depth = np.full(n, depth0 - 100.0) + _smooth_noise(rng, n, dt, 30.0, 1.0)
        times = np.datetime64(t0, "ns") + (t * 1e9).astype("timedelta64[ns]")
        field_ned = igrf_track(lat, lon, depth, times).ned
    else:
        # Hovering: position wanders a few metres; the field is that of the centre point.
        lat = lat0 + _smooth_noise(rng, n, dt, 300.0, 2.0) / 111_320.0
        lon = lon0 + _smooth_noise(rng, n, dt, 300.0, 2.0) / (111_320.0 * np.cos(np.deg2rad(lat0)))
        depth = depth0 + _smooth_noise(rng, n, dt, 60.0, 0.5)
        mid = t0 + timedelta(seconds=duration / 2)
        field_ned = np.broadcast_to(igrf_field(lat0, lon0, depth0, mid).ned, (n, 3)).copy()
    b_true = ned_to_body(field_ned, roll, pitch, heading)
    a_soft = sensor.a_soft
    noise = rng.normal(scale=sensor.noise_nt, size=(n, 3))
    b_raw = forward_model(b_true, a_soft, sensor.hard_iron_nt, noise)
    reference = np.linalg.norm(field_ned, axis=1)
    w, h = correction_from_error_model(a_soft, sensor.hard_iron_nt)
    _, r = scalar_reduction(w)
    truth = {
        "format": "seamag-simulation-truth",
        "scenario": scenario,
        "seed": seed,
        "n_samples": n,
        "rate_hz": rate_hz,
        "start": t0.isoformat(),
        "site": {"lat": lat0, "lon": lon0, "depth_m": depth0},
        "W": w.tolist(),
        "h": h.tolist(),
        "R": r.tolist(),
        "A_soft": a_soft.tolist(),
        "H_hard": list(sensor.hard_iron_nt),
        "paper_terms": {
            "misalignment_deg": list(sensor.misalignment_deg),
            "nonorthogonality_deg": list(sensor.nonorthogonality_deg),
            "scale": list(sensor.scale),
        },
        "decomposition_check": decompose_correction(w).to_dict(),
        "noise_nt": sensor.noise_nt,
        "field_ned_mean": field_ned.mean(axis=0).tolist(),
        "total_field_mean": float(reference.mean()),
        "units": "nT",
    }
    columns = {
        "t": t,
        "x": b_raw[:, 0],
        "y": b_raw[:, 1],
        "z": b_raw[:, 2],
        "roll": roll,
        "pitch": pitch,
        "heading": heading,
        "lat": lat,
        "lon": lon,
        "depth": depth,
    }
    return Simulation(columns, b_raw, b_true, field_ned, reference, truth)
