"""The model checked against the data: a fit's residual against the noise and for structure.

:func:`check_model` returns measurements (:class:`ModelCheck`): the noise's prediction for the
residual, the residual's size, autocorrelation and effective sample size, and one
:class:`~seamag.diagnostics.Finding` per statistically significant departure. The verdict is
the trust rule's, not this module's.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._distributions import chi2_sf, f_sf
from ..errors import InputDataError
from ._findings import CODES, Finding, format_number, from_json_float, json_float
from ._noise import NoiseLevel, noise_shares, shares_dof
from ._regression import Design
from ._step import hard_iron_step
from ._structure import (
    autocorrelation,
    direction_basis,
    direction_degree,
    direction_structure,
    direction_width,
    drift_basis,
    drift_remedy,
    drift_span,
    field_varies,
    heading_basis,
    magnitude_basis,
    time_drift,
    track_note,
    unused_column,
)
from ._structure import field_magnitude as field_magnitude_test

__all__ = ["ModelCheck", "check_model", "ALPHA", "CORRELATED_FRACTION"]

#: Family-wise significance of the model check: each of its m tests is held to ALPHA / m (Bonferroni).
ALPHA = 1e-3
#: The residual is "correlated" when its effective sample size is below this fraction of n.
CORRELATED_FRACTION = 0.25


@dataclass(frozen=True, eq=False)
class ModelCheck:
    """What the residual of a fit says about its model.

    Attributes
    ----------
    noise : NoiseLevel
        The readings' noise the residual is compared with.
    predicted_std : float
        The total-field residual RMS that this noise alone predicts, data units.
    rmse : float
        The fit's total-field residual RMS, data units.
    ratio : float
        ``rmse / predicted_std``.
    autocorrelation : float
        Lag-1 autocorrelation of the residual.
    n_effective : float
        Effective number of independent residuals (≤ n).
    findings : tuple of Finding
        The significant departures, in :data:`CODES` order.
    elapsed_s : float
        Time the check took, seconds.
    tests : tuple of Finding
        Every test made, significant or not (the same form; ``findings`` ⊆ ``tests``).
    alpha : float
        The per-test threshold a finding met (ALPHA / number of tests).
    """

    noise: NoiseLevel
    predicted_std: float
    rmse: float
    ratio: float
    autocorrelation: float
    n_effective: float
    findings: tuple[Finding, ...]
    elapsed_s: float
    tests: tuple[Finding, ...] = ()
    alpha: float = ALPHA

    def finding(self, code: str) -> Finding | None:
        """The first finding with this code, or None."""
        return next((f for f in self.findings if f.code == code), None)

    @property
    def codes(self) -> tuple[str, ...]:
        """The codes of the findings, in order."""
        return tuple(f.code for f in self.findings)

    def to_dict(self) -> dict:
        """A JSON-ready dict (non-finite numbers written as ``None``)."""
        return {
            "noise": self.noise.to_dict(),
            "predicted_std": json_float(self.predicted_std),
            "rmse": json_float(self.rmse),
            "ratio": json_float(self.ratio),
            "autocorrelation": json_float(self.autocorrelation),
            "n_effective": json_float(self.n_effective),
            "findings": [f.to_dict() for f in self.findings],
            "elapsed_s": json_float(self.elapsed_s),
            "tests": [f.to_dict() for f in self.tests],
            "alpha": json_float(self.alpha),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ModelCheck:
        """Read back what :meth:`to_dict` wrote."""
        return cls(
            noise=NoiseLevel.from_dict(d["noise"]),
            predicted_std=from_json_float(d.get("predicted_std")),
            rmse=from_json_float(d.get("rmse")),
            ratio=from_json_float(d.get("ratio")),
            autocorrelation=from_json_float(d.get("autocorrelation")),
            n_effective=from_json_float(d.get("n_effective")),
            findings=tuple(Finding.from_dict(f) for f in d.get("findings", ())),
            elapsed_s=from_json_float(d.get("elapsed_s")),
            tests=tuple(Finding.from_dict(f) for f in d.get("tests", ())),
            alpha=from_json_float(d.get("alpha", ALPHA)),
        )


def _misfit(
    rmse: float, predicted: float, noise: NoiseLevel, nu_noise: float, n: int, n_eff: float, p: int, units: str
) -> Finding:
    """The residual's size against the noise's prediction: an F test (χ² where the noise is given).

    The mean square, corrected for the fit's p parameters (n/(n − p)), over the predicted
    variance is F-distributed with n_eff·(n − p)/n and the noise estimate's own degrees of
    freedom (ν of :func:`predicted_residual_dof`); a noise estimate that is not reliable gives
    no test, except an upper bound (a residual larger still is a misfit all the same).
    """
    excess = math.sqrt(max(rmse**2 - predicted**2, 0.0)) if math.isfinite(predicted) else math.nan
    ratio = rmse / predicted if predicted > 0 else math.nan
    p_value = math.nan
    testable = (noise.reliable or noise.upper_bound) and predicted > 0 and n > p
    if testable:
        nu1 = max(n_eff * (n - p) / n, 1.0)
        f = (rmse**2 * n / (n - p)) / predicted**2
        if math.isfinite(nu_noise):
            p_value = float(f_sf(f, nu1, nu_noise))
        else:
            p_value = float(chi2_sf(f * nu1, nu1))
    source = "the sensor's stated noise" if noise.source == "given" else "the readings' own noise"
    bound = " at most" if noise.upper_bound else ""
    return Finding(
        code="misfit",
        message=(
            f"the residual is {format_number(rmse)} {units} RMS where {source} predicts{bound} "
            f"{format_number(predicted)} {units} ({ratio:.1f} times): the model does not fit the data"
        ),
        cause="a model that does not fit: a fixed matrix from another sensor, saturated readings, an unmodelled "
        "vehicle field, or a disturbance during the record",
        remedy="see the other findings; without one, check --fix-matrix, the reference, and try --loss huber",
        rms=excess,
        p_value=p_value,
        numbers={"rmse": rmse, "predicted": predicted, "ratio": ratio, "noise_dof": nu_noise},
    )


def _correlated(rho1: float, n_eff: float, p_value: float, n: int, rmse: float, remedy: str) -> Finding:
    """The residual's autocorrelation and effective sample size; a finding below n/4.

    The effective sample size is n over the integrated autocorrelation time τ = 1 + 2 Σ ρ_l
    (:func:`~seamag.diagnostics._structure.autocorrelation`, Geyer's initial positive sequence; the
    covariance's widening measures the same kind of time, Sokal's window), so the message names τ:
    the lag-1 value alone would predict n(1 − ρ₁)/(1 + ρ₁), far more where a slow disturbance keeps
    many small correlations.
    """
    tau = n / n_eff if n_eff > 0 else math.inf
    kept = max(round(n_eff), 1)
    return Finding(
        code="correlated-residual",
        message=(
            f"the residual is correlated in time (integrated autocorrelation time {format_number(tau)} samples, "
            f"lag-1 autocorrelation {rho1:.2f}): about {kept} independent samples of {n}, so σ that "
            "assume white residuals are too small"
        ),
        cause="a slowly varying disturbance",
        remedy=remedy,
        rms=math.sqrt(max(rho1, 0.0)) * rmse,
        p_value=p_value,
        numbers={"autocorrelation": rho1, "n_effective": n_eff, "n": n, "autocorrelation_time": tau},
    )


def _as_rows(name: str, a, n: int, width: int | None) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    shape = (n,) if width is None else (n, width)
    if arr.shape != shape:
        raise InputDataError(f"model check: {name} must have shape {shape}; got {arr.shape}")
    return arr


def check_model(
    residual,
    *,
    corrected,
    raw,
    matrix,
    noise: NoiseLevel,
    t_s=None,
    attitude=None,
    columns: Mapping[str, np.ndarray] | None = None,
    field_magnitude=None,
    n_parameters: int,
    units: str = "nT",
    mode: str = "scalar",
    temperature: bool = False,
    position=None,
    samples=None,
) -> ModelCheck:
    """Check a fit's residual against the readings' noise and for structure it should not have.

    Parameters
    ----------
    residual : array_like, shape (n,)
        The total-field residual |W(b − h)| − F per sample, data units, in time order.
    corrected : array_like, shape (n, 3)
        The corrected vectors W(b − h), data units.
    raw : array_like, shape (n, 3)
        The readings b, data units.
    matrix : array_like, shape (3, 3)
        The correction W.
    noise : NoiseLevel
        The readings' noise (:func:`noise_level`).
    t_s : array_like of shape (n,), optional
        Time of each sample, seconds (non-decreasing); without it tests run on the sample index.
    attitude : array_like of shape (n, 3), optional
        Roll, pitch, heading, degrees; adds heading harmonics to the direction test.
    columns : mapping of str to array_like of shape (n,), optional
        The file's numeric columns that the fit did not use (NaN allowed).
    field_magnitude : float or array_like of shape (n,), optional
        The reference F per sample, data units.
    n_parameters : int
        Parameters the fit estimated (they lower the residual's degrees of freedom).
    units : str
        The data's units, for the messages.
    mode : str
        The fit's mode (``"scalar"``, ``"vector"``): a remedy names only what the fit has not done.
    temperature : bool
        Whether the fit has temperature terms (a drift's remedy then does not suggest them).
    position : array_like of shape (n, 3), optional
        Latitude, longitude (degrees) and depth (m) of each sample: where the reference is one
        site's field (``field_magnitude`` constant) and the record moves, a drift's remedy says so first.
    samples : array_like of int, shape (n,), optional
        Each row's sample number in the fitted record, where the rows are a subset of it (a long
        record's evenly spaced rows): the hard iron's step is located by it. Default: 0 … n − 1.

    Returns
    -------
    ModelCheck
        The measurements and the significant findings.

    Notes
    -----
    Tests: misfit (rmse against the noise's prediction), time-drift, direction-structure,
    field-magnitude, hard-iron-step, correlated-residual, and unused-column for each usable
    column. Each of the m tests made is a finding when its p-value is below 10⁻³/m (Bonferroni:
    the chance that white noise gives any finding is below 10⁻³). Rows where the residual,
    corrected vector or reading is not finite are left out (and the time series is read as if
    they were not there).
    """
    start = time.perf_counter()
    r = np.asarray(residual, dtype=float).ravel()
    n_all = len(r)
    c = _as_rows("corrected", corrected, n_all, 3)
    b = _as_rows("raw", raw, n_all, 3)
    w = _as_rows("matrix", matrix, 3, 3)
    t = None if t_s is None else _as_rows("t_s", t_s, n_all, None)
    att = None if attitude is None else _as_rows("attitude", attitude, n_all, 3)
    fm = None
    if field_magnitude is not None:
        fm = np.broadcast_to(np.asarray(field_magnitude, dtype=float), (n_all,))
    norm = np.sqrt(np.einsum("ij,ij->i", c, c))  # not linalg.norm: axis reductions on (n, 3) are slow
    ok = np.isfinite(r) & np.all(np.isfinite(c), axis=1) & np.all(np.isfinite(b), axis=1) & (norm > 0)
    for extra in (t, fm):
        if extra is not None:
            ok &= np.isfinite(extra)
    if att is not None:
        ok &= np.isfinite(att[:, 2])
    if t is not None and np.any(np.diff(t[ok]) < 0):
        t = None  # not in time order: the time tests run on the sample order instead
    index = np.arange(n_all) if samples is None else _as_rows("samples", samples, n_all, None).astype(np.int64)
    r, c, b, index = r[ok], c[ok], b[ok], index[ok]
    u = c / norm[ok, None]
    t = None if t is None else t[ok]
    fm = None if fm is None else fm[ok]
    heading = None if att is None else att[ok, 2]
    n = len(r)
    p = int(n_parameters)

    rmse = float(math.sqrt(np.mean(r * r))) if n else math.nan
    shares = noise_shares(noise.std, w, u)
    predicted = float(math.sqrt(np.sum(shares))) if n and np.all(np.isfinite(shares)) else math.nan
    nu_noise = shares_dof(shares, noise.dof) if n else math.nan
    rho1, n_eff, p_rho = autocorrelation(r)
    ratio = rmse / predicted if predicted > 0 else math.nan

    track = "" if field_varies(fm) else track_note(None if position is None else np.asarray(position, dtype=float))
    slow = drift_remedy(temperature, track)
    tests: list[Finding] = [_misfit(rmse, predicted, noise, nu_noise, n, n_eff, p, units)]
    design = None
    if n >= 30:  # one Gram matrix for the time, direction, heading and magnitude bases
        degree = direction_degree(n)
        blocks: dict = {"direction": (direction_width(degree), lambda out: direction_basis(u, degree, out))}
        if field_varies(fm):
            blocks["magnitude"] = magnitude_basis(fm)[0]
        drift = drift_span(n, t)
        if drift is not None:
            blocks["drift"] = (drift[0], lambda out: drift_basis(n, t, out))
        if heading is not None:
            blocks["heading"] = (6, lambda out: heading_basis(heading, out))
        design = Design(r, blocks)
    for test in (
        time_drift(r, t, p, units, design, slow),
        direction_structure(r, u, heading, p, units, design, mode),
        field_magnitude_test(r, fm, p, units, design),
        hard_iron_step(r, u, w, t, p, units, samples=index),
    ):
        if test is not None:
            tests.append(test)
    if n >= 4:
        tests.append(_correlated(rho1, n_eff, p_rho, n, rmse, slow))
    for name, values in (columns or {}).items():
        v = np.asarray(values, dtype=float).ravel()
        if v.shape != (n_all,):
            raise InputDataError(f"model check: column {name!r} has {v.size} values for {n_all} residuals")
        test = unused_column(str(name), v[ok], r, u, t, p, units)
        if test is not None:
            tests.append(test)

    m = sum(1 for f in tests if math.isfinite(f.p_value))
    alpha = ALPHA / max(m, 1)
    found = []
    for f in tests:
        if not (math.isfinite(f.p_value) and f.p_value < alpha):
            continue
        if f.code == "correlated-residual" and not n_eff < CORRELATED_FRACTION * n:
            continue
        found.append(f)
    found.sort(key=lambda f: CODES.index(f.code))
    return ModelCheck(
        noise=noise,
        predicted_std=predicted,
        rmse=rmse,
        ratio=ratio,
        autocorrelation=rho1,
        n_effective=n_eff,
        findings=tuple(found),
        elapsed_s=time.perf_counter() - start,
        tests=tuple(tests),
        alpha=alpha,
    )
