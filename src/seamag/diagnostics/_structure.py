"""Structure in a fit's residual that its model should have left as noise.

Against time, the field's direction and heading, unused columns, the field's magnitude, and
the residual's own autocorrelation.

Each test returns a :class:`Finding` whatever its significance (the size ``rms`` and the
``p_value``); :func:`seamag.diagnostics.check_model` keeps the significant ones.
"""

from __future__ import annotations

import math
import re

import numpy as np

from .._distributions import normal_cdf
from ._findings import Finding, format_number
from ._regression import Design, f_test, partial

__all__ = [
    "fft_length",
    "drift_basis",
    "direction_basis",
    "direction_width",
    "drift_span",
    "direction_degree",
    "heading_basis",
    "magnitude_basis",
    "field_varies",
    "time_drift",
    "direction_structure",
    "unused_column",
    "field_magnitude",
    "autocorrelation",
    "is_clock_like",
    "drift_terms",
    "drift_remedy",
    "track_note",
    "direction_remedy",
    "few_values",
]

DRIFT_CAUSE = (
    "a slow external variation (diurnal, a storm), temperature drift, or soft iron that changed during the record"
)
DRIFT_REMEDY = "give a base-station or observatory record, shorten the record, or add --temperature COL"
#: A record whose depth spans more than this (m), or whose position more than :data:`TRACK_SPAN_M`
#: horizontally, sees the main field change (≈ 0.02 nT/m vertically, a few nT/km horizontally): one
#: site's field is not its reference.
DEPTH_SPAN_M = 100.0
TRACK_SPAN_M = 5_000.0
#: A column with at most this many distinct values is a label or a switch, not a regressor.
FEW_VALUES = 5


def track_note(position: np.ndarray | None) -> str:
    """What a record's position says where its reference is one site's field ("" when it hardly moves).

    Parameters
    ----------
    position : numpy.ndarray of shape (n, 3), or None
        Latitude, longitude (degrees) and depth (m, positive down) of each sample.

    Returns
    -------
    str
        ``"the record's depth runs 0–3000 m: use --igrf-track (the reference is one site's field)"``, or ``""``.
    """
    if position is None:
        return ""
    pos = np.asarray(position, dtype=float)
    if pos.ndim != 2 or pos.shape[1] < 3:
        return ""
    depth = pos[:, 2][np.isfinite(pos[:, 2])]
    words = []
    if depth.size and np.ptp(depth) > DEPTH_SPAN_M:
        words.append(f"depth runs {format_number(depth.min())}–{format_number(depth.max())} m")
    ll = pos[np.isfinite(pos[:, 0]) & np.isfinite(pos[:, 1]), :2]
    if ll.size:
        north = np.ptp(ll[:, 0]) * 111_195.0
        east = np.ptp(ll[:, 1]) * 111_195.0 * math.cos(math.radians(float(np.median(ll[:, 0]))))
        span = math.hypot(north, east)
        if span > TRACK_SPAN_M:
            words.append(f"position spans {format_number(span / 1000)} km")
    if not words:
        return ""
    return f"the record's {' and '.join(words)}: use --igrf-track (the reference is one site's field)"


def drift_remedy(temperature: bool = False, track: str = "") -> str:
    """The remedy of a slow drift: what the fit does not have yet.

    Parameters
    ----------
    temperature : bool
        Whether the fit has temperature terms already (then ``--temperature`` is not suggested).
    track : str
        :func:`track_note` of the record (said first: a reference that ignores the track is the likeliest cause).
    """
    steps = ["give a base-station or observatory record", "shorten the record"]
    if temperature:
        text = f"{steps[0]} or {steps[1]} (the temperature is in the fit already)"
    else:
        text = f"{steps[0]}, {steps[1]}, or add --temperature COL"
    return f"{track}; or {text}" if track else text


def direction_remedy(mode: str = "scalar", attitude: bool = False) -> str:
    """The remedy of a residual that follows the field's direction, for the fit that was made.

    A vector fit with attitude models the sensor's rotation already: what is left is a current, or an
    attitude that is not the sensor's (its timing or frame). A scalar fit on a record with attitude can
    be refitted as a vector fit; without attitude it needs one.
    """
    if mode == "vector":
        return "add the currents with --state, or check the attitude's timing (--lag) and frame"
    if attitude:
        return "add the currents with --state, or refit with --method vector (the record has attitude)"
    return "add the currents with --state, or record attitude and refit with --method vector"


def few_values(values: np.ndarray) -> int:
    """The number of distinct finite values of a column, or 0 where it has more than :data:`FEW_VALUES`."""
    v = np.unique(values[np.isfinite(values)])
    return int(v.size) if v.size <= FEW_VALUES else 0


#: The shortest period a time-drift basis resolves, seconds: slower than any calibration manoeuvre's turns.
DRIFT_PERIOD_S = 600.0
#: Without a time column, one drift term per this many samples (beyond the first two).
DRIFT_SAMPLES_PER_TERM = 2000
MAX_DRIFT_TERMS = 20


def drift_terms(n: int, duration_s: float | None) -> int:
    """Number of Legendre terms of the time-drift basis.

    With a duration, 2T/600 s (the basis resolves periods down to about ten minutes, longer than a
    manoeuvre's turns), else one per 2 000 samples beyond two; always 2 to 20 and below n/10.
    """
    if duration_s is not None and math.isfinite(duration_s) and duration_s > 0:
        m = int(2 * duration_s // DRIFT_PERIOD_S)
    else:
        m = 2 + n // DRIFT_SAMPLES_PER_TERM
    return int(max(2, min(m, MAX_DRIFT_TERMS, n // 10)))


def drift_span(n: int, t: np.ndarray | None) -> tuple[int, float] | None:
    """The time-drift basis's number of terms m and the record's span (seconds, or samples).

    None under 30 samples or without a time span.
    """
    if n < 30:
        return None
    span = float(t[-1] - t[0]) if t is not None else float(n - 1)
    if not span > 0:
        return None
    return drift_terms(n, None if t is None else span), span


def drift_basis(n: int, t: np.ndarray | None, out: np.ndarray | None = None) -> np.ndarray | None:
    """The time-drift basis: Legendre polynomials P_1..P_m of time scaled to [−1, 1], (n, m).

    Written into ``out`` when given; None under 30 samples or without a time span.
    """
    ms = drift_span(n, t)
    if ms is None:
        return None
    m, span = ms
    x = np.arange(n, dtype=float) if t is None else t
    tau = 2 * (x - x[0]) / span - 1
    out = np.empty((n, m)) if out is None else out
    out[:, 0] = tau
    if m > 1:
        out[:, 1] = 1.5 * tau * tau - 0.5
    for k in range(2, m):  # (k + 1) P_{k+1} = (2k + 1) τ P_k − k P_{k−1}
        np.multiply(tau, out[:, k - 1], out=out[:, k])
        out[:, k] *= (2 * k + 1) / (k + 1)
        out[:, k] -= (k / (k + 1)) * out[:, k - 2]
    return out


def time_drift(
    r: np.ndarray,
    t: np.ndarray | None,
    n_parameters: int,
    units: str,
    design: Design | None = None,
    remedy: str = DRIFT_REMEDY,
) -> Finding | None:
    """The residual fitted by a smooth function of time (Legendre polynomials), F-tested.

    Parameters
    ----------
    r : numpy.ndarray, shape (n,)
        The residual, data units.
    t : numpy.ndarray or None
        Time of each sample, seconds (None: the sample index).
    n_parameters : int
        The fit's parameter count.
    units : str
        The data's units, for the message.
    design : Design, optional
        A shared design holding :func:`drift_basis` as block ``"drift"``.
    remedy : str
        What to do (:func:`drift_remedy` of what the fit has).

    Returns
    -------
    Finding or None
        ``time-drift`` with ``rms`` the fitted smooth part's RMS; None with under 30 samples.
    """
    ms = drift_span(len(r), t)
    if ms is None:
        return None
    m, span = ms
    e = (design or Design(r, {"drift": drift_basis(len(r), t)})).explain("drift")
    f, p = f_test(e, n_parameters)
    length = f"{format_number(span)} s" if t is not None else f"{len(r)} samples"
    return Finding(
        code="time-drift",
        message=(
            f"the residual drifts slowly over the record ({length}): a smooth part of "
            f"{format_number(e.rms)} {units} RMS (R² {e.r2:.2f}, {m} terms)"
        ),
        cause=DRIFT_CAUSE,
        remedy=remedy,
        rms=e.rms,
        p_value=p,
        numbers={"r2": e.r2, "f": f, "terms": m, "duration_s": span if t is not None else math.nan},
    )


def _exponents(degree: int) -> list[tuple[int, int, int]]:
    return [(a, b, degree - a - b) for a in range(degree + 1) for b in range(degree + 1 - a)]


def direction_width(degree: int) -> int:
    """Number of functions of :func:`direction_basis`: (degree + 1)²."""
    return (degree + 1) ** 2


def direction_basis(u: np.ndarray, degree: int, out: np.ndarray | None = None) -> np.ndarray:
    """Functions spanning the real spherical harmonics up to ``degree`` on the unit vectors ``u``.

    On the sphere, the monomials of degree L and L − 1 span exactly the harmonics of degree ≤ L
    ((L + 1)² functions, x² + y² + z² = 1 lowering the degree by two). Written into ``out``
    when given.
    """
    powers = [[np.ones(len(u)), u[:, j]] for j in range(3)]
    for j in range(3):
        for _ in range(2, degree + 1):
            powers[j].append(powers[j][-1] * u[:, j])
    exps = _exponents(degree) + _exponents(degree - 1)
    out = np.empty((len(u), len(exps))) if out is None else out
    for i, (a, b, c) in enumerate(exps):
        np.multiply(powers[0][a], powers[1][b], out=out[:, i])
        out[:, i] *= powers[2][c]
    return out


def direction_degree(n: int) -> int:
    """Degree of the direction harmonics: 4 from 2 500 samples, 3 from 500, else 2."""
    return 4 if n >= 2500 else 3 if n >= 500 else 2


def heading_basis(heading_deg: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """The heading harmonics cos kψ, sin kψ, k = 1, 2, 3 (ψ degrees), (n, 6); written into ``out`` if given."""
    out = np.empty((len(heading_deg), 6)) if out is None else out
    psi = np.deg2rad(heading_deg)
    c1, s1 = np.cos(psi, out=out[:, 0]), np.sin(psi, out=out[:, 1])
    np.multiply(c1, c1, out=out[:, 2])
    out[:, 2] -= s1 * s1
    np.multiply(s1, c1, out=out[:, 3])
    out[:, 3] *= 2
    c2, s2 = out[:, 2], out[:, 3]
    out[:, 4] = c2 * c1 - s2 * s1
    out[:, 5] = s2 * c1 + c2 * s1
    return out


def direction_structure(
    r: np.ndarray,
    u: np.ndarray,
    heading_deg: np.ndarray | None,
    n_parameters: int,
    units: str,
    design: Design | None = None,
    mode: str = "scalar",
) -> Finding | None:
    """The residual regressed on harmonics of the corrected field's direction and of heading.

    Parameters
    ----------
    r : numpy.ndarray, shape (n,)
        The residual, data units.
    u : numpy.ndarray, shape (n, 3)
        Unit corrected vectors (sensor frame).
    heading_deg : numpy.ndarray or None
        Heading ψ, degrees; adds cos kψ, sin kψ for k = 1..3.
    n_parameters : int
        The fit's parameter count.
    units : str
        The data's units.
    design : Design, optional
        A shared design holding block ``"direction"`` (:func:`direction_basis` of degree
        :func:`direction_degree`) and, with a heading, ``"heading"`` (:func:`heading_basis`).
    mode : str
        The fit's mode (``"scalar"``, ``"vector"``), for the remedy (:func:`direction_remedy`).

    Returns
    -------
    Finding or None
        ``direction-structure``: spherical harmonics of degree ≤ 4 (≤ 3 under 2 500 samples, ≤ 2
        under 500), plus the heading harmonics; None under 30 samples.
    """
    n = len(r)
    if n < 30:
        return None
    degree = direction_degree(n)
    if design is None:
        blocks = {"direction": direction_basis(u, degree)}
        if heading_deg is not None:
            blocks["heading"] = heading_basis(heading_deg)
        design = Design(r, blocks)
    e = design.explain("direction", "heading") if heading_deg is not None else design.explain("direction")
    f, p = f_test(e, n_parameters)
    with_heading = " and heading" if heading_deg is not None else ""
    return Finding(
        code="direction-structure",
        message=(
            f"the residual follows the field's direction in the sensor{with_heading}: "
            f"{format_number(e.rms)} {units} RMS (R² {e.r2:.2f}, {e.rank} harmonics up to degree {degree})"
        ),
        cause="an unmodelled current or a vehicle field that follows the attitude, or a model that does not fit",
        remedy=direction_remedy(mode, heading_deg is not None),
        rms=e.rms,
        p_value=p,
        numbers={"r2": e.r2, "f": f, "degree": degree, "harmonics": e.rank},
    )


#: Column names that are clocks, counters or positions (compared in lower case, ``-``/space as ``_``).
CLOCK_NAMES = frozenset(
    "t time times timestamp time_s t_s time_ms t_ms seconds sec secs ms millis micros us epoch utc gps_time "
    "gpstime unix_time date datetime index idx row rows sample samples sample_index count counter seq sequence "
    "frame frame_id line fix lat lon lng long latitude longitude easting northing utm_e utm_n utm_x utm_y "
    "x_utm y_utm".split()
)
_CLOCK_PATTERN = re.compile(r"^(time|timestamp|date)|(_time|_timestamp|_t|_s|_ms|_us|_lat|_lon|_index|_idx)$")
_TEMPERATURE_PATTERN = re.compile(r"temp|degc|thermistor")


def is_clock_like(name: str, values: np.ndarray) -> bool:
    """Whether a column is a clock, counter, index or position rather than a possible cause.

    The rule: its name is a time, counter or position name (:data:`CLOCK_NAMES`, or begins with
    ``time``/``date``, or ends in ``_time``, ``_t``, ``_s``, ``_ms``, ``_lat``, ``_index``…), or its
    finite values are monotonic with at least 90 % of the steps non-zero (a clock or a counter; a
    smooth monotonic temperature is left to the time-drift test, which sees the same thing).
    """
    key = re.sub(r"[\s\-]+", "_", name.strip().lower())
    if key in CLOCK_NAMES or _CLOCK_PATTERN.search(key):
        return True
    v = values[np.isfinite(values)]
    if len(v) < 3:
        return False
    d = np.diff(v)
    monotonic = bool(np.all(d >= 0) or np.all(d <= 0))
    return monotonic and np.count_nonzero(d) >= 0.9 * len(d)


def unused_column(
    name: str,
    values: np.ndarray,
    r: np.ndarray,
    u: np.ndarray,
    t: np.ndarray | None,
    n_parameters: int,
    units: str,
) -> Finding | None:
    """How much of the residual a column the fit did not use explains.

    A vehicle field proportional to a column c adds uᵀk·c to the total-field residual (k its
    field per unit of c in the corrected frame), so the regressors are c·u (3), c itself, and
    c's time derivative times u (what ``--state-derivative`` fits). The test and R² are partial:
    beyond u itself (the fit's own offset, which takes the column's mean effect), of what u leaves.

    Parameters
    ----------
    name : str
        The column's name.
    values : numpy.ndarray, shape (n,)
        Its values (NaN allowed: those rows are left out).
    r : numpy.ndarray, shape (n,)
        The residual, data units.
    u : numpy.ndarray, shape (n, 3)
        Unit corrected vectors.
    t : numpy.ndarray or None
        Time, seconds (None: the derivative is per sample).
    n_parameters : int
        The fit's parameter count.
    units : str
        The data's units.

    Returns
    -------
    Finding or None
        ``unused-column`` with ``subject`` the name; None for a constant, clock-like or
        mostly-missing column.
    """
    c = np.asarray(values, dtype=float)
    if c.shape != r.shape or len(c) < 30 or is_clock_like(name, c):
        return None
    dc = np.gradient(c) if t is None else np.gradient(c, t)
    ok = np.isfinite(c) & np.isfinite(dc)
    if ok.sum() < 30:
        return None
    c, dc, rr, uu = c[ok], dc[ok], r[ok], u[ok]
    if not np.ptp(c) > 1e-12 * max(float(np.max(np.abs(c))), 1e-300):
        return None
    c = (c - c.mean()) / max(float(c.std()), 1e-300)
    dc = (dc - dc.mean()) / max(float(dc.std()), 1e-300)
    design = Design(rr, {"base": uu, "linear": np.column_stack([uu * c[:, None], c]), "derivative": uu * dc[:, None]})
    base = design.explain("base")
    e_lin = partial(design.explain("base", "linear"), base)
    e = partial(design.explain("base", "linear", "derivative"), base)
    f, p = f_test(e, n_parameters)
    derivative = e.ss - e_lin.ss > 0.5 * e.ss
    distinct = few_values(np.asarray(values, dtype=float))
    if distinct:
        remedy = (
            f"{name} takes only {distinct} values: a label or a switch, not a field source to regress on; if it "
            "switches a device, record that device's current and add it with --state"
        )
    elif _TEMPERATURE_PATTERN.search(name.lower()):
        remedy = f"add --temperature {name}"
    else:
        remedy = f"add --state {name}" + (" --state-derivative" if derivative else "")
    return Finding(
        code="unused-column",
        message=f"the residual follows {name} (R² {e.r2:.2f}, {format_number(e.rms)} {units} RMS)",
        cause=f"a vehicle field that changes with {name} (a current, a throttle, a temperature) is not in the model",
        remedy=remedy,
        rms=e.rms,
        p_value=p,
        subject=name,
        numbers={"r2": e.r2, "r2_linear": e_lin.r2, "f": f, "rows": int(ok.sum())},
    )


def field_varies(field: np.ndarray | None) -> bool:
    """Whether a reference F per sample varies enough (10⁻⁶ of itself) to regress on."""
    return field is not None and bool(np.ptp(field) > 1e-6 * float(np.max(np.abs(field))))


def magnitude_basis(field: np.ndarray) -> tuple[np.ndarray, float]:
    """The reference F standardised, (n, 1), and its standard deviation (data units)."""
    scale = max(float(field.std()), 1e-300)
    return ((field - field.mean()) / scale)[:, None], scale


def field_magnitude(
    r: np.ndarray, field: np.ndarray | None, n_parameters: int, units: str, design: Design | None = None
) -> Finding | None:
    """The residual against the reference field's magnitude F, where F varies along the record.

    A residual proportional to F is a scale or units error (or a non-linearity). Without a
    varying F there is no test: |corrected| is F + residual, so the residual always "follows" it,
    and |B_raw| is nearly |corrected| for a correction close to a scaling (so is it, on real data).

    Parameters
    ----------
    r : numpy.ndarray, shape (n,)
        The residual, data units.
    field : numpy.ndarray or None
        The reference F per sample, data units.
    n_parameters : int
        The fit's parameter count.
    units : str
        The data's units.
    design : Design, optional
        A shared design holding :func:`magnitude_basis` as block ``"magnitude"``.

    Returns
    -------
    Finding or None
        ``field-magnitude`` (``numbers["slope"]``, residual units per unit of F); None under 30
        samples or for a constant F.
    """
    if len(r) < 30 or not field_varies(field):
        return None
    x, scale = magnitude_basis(field)
    e = (design or Design(r, {"magnitude": x})).explain("magnitude")
    f, p = f_test(e, n_parameters)
    slope = float(e.coef[0]) / scale
    return Finding(
        code="field-magnitude",
        message=(
            f"the residual follows the reference field F: {format_number(e.rms)} {units} RMS (R² {e.r2:.2f}, "
            f"{slope * 100:+.2g} % of F)"
        ),
        cause="a scale or units error, or a sensor non-linearity",
        remedy="check the data's units and the reference (--reference, --site, --date)",
        rms=e.rms,
        p_value=p,
        numbers={"r2": e.r2, "f": f, "slope": slope},
    )


def fft_length(n: int) -> int:
    """The smallest 2·3·5-smooth length ≥ ``n`` (scipy's ``next_fast_len``): numpy's FFT is fastest there."""
    best = 1 << max(n - 1, 0).bit_length()
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            p235 = p35 * (1 << max(math.ceil(math.log2(n / p35)), 0)) if p35 < n else p35
            best = min(best, p235)
            p35 *= 3
        p5 *= 5
    return best


def autocorrelation(r: np.ndarray) -> tuple[float, float, float]:
    """Lag-1 autocorrelation, effective sample size and the lag-1 test's p-value.

    n_eff = n / (1 + 2 Σ_{l=1}^{L} ρ_l), the sum over Geyer's initial positive sequence (pairs
    ρ_{2m} + ρ_{2m+1} while positive, ρ_0 = 1 included in the first pair), at most n/2 lags, so
    white noise gives n_eff ≈ n and a smooth disturbance a small n_eff. The p-value is one-sided
    for ρ_1 > 0 under white noise (ρ_1·√n standard normal).

    Parameters
    ----------
    r : numpy.ndarray, shape (n,)
        The residual in time order.

    Returns
    -------
    (float, float, float)
        ρ_1, n_eff (1 ≤ n_eff ≤ n), p-value.
    """
    n = len(r)
    if n < 4:
        return math.nan, float(n), math.nan
    c = r - r.mean()
    size = fft_length(2 * n - 1)
    spec = np.fft.rfft(c, size)
    acov = np.fft.irfft(spec.real**2 + spec.imag**2, size)[: n // 2 + 1]
    if not acov[0] > 0:
        return 0.0, float(n), 1.0
    rho = acov / acov[0]
    pairs = rho[0 : len(rho) - 1 : 2] + rho[1 : len(rho) : 2]
    stop = np.flatnonzero(pairs <= 0)
    m = int(stop[0]) if stop.size else len(pairs)
    tau = 2 * float(np.sum(pairs[:m])) - 1  # 1 + 2 Σ_{l≥1} ρ_l
    n_eff = float(min(max(n / max(tau, 1e-12), 1.0), n))
    rho1 = float(rho[1])
    return rho1, n_eff, float(normal_cdf(-rho1 * math.sqrt(n)))
