"""Model-check diagnostics: whether the fitted model fits the data.

Pure functions on arrays, below the estimators (they depend on numpy, scipy and
:mod:`seamag.errors` only): the readings' own noise (:func:`noise_level`), what it predicts for a
fit's residual (:func:`predicted_residual_std`), the residual's structure (:func:`check_model`:
misfit, time drift, direction and heading, unused columns, field magnitude, a hard-iron step,
autocorrelation), saturated readings (:func:`find_saturation`), the reference against the
readings (:func:`reference_check`) and the correction's gain (:func:`gain_change`). They return
measurements — sizes, significance, location — as :class:`Finding` objects; the trust rule
turns them into a verdict.
"""

from ._check import ALPHA, ModelCheck, check_model
from ._findings import CODES, Finding
from ._noise import NoiseLevel, noise_level, noise_shares, predicted_residual_dof, predicted_residual_std, unit_vectors
from ._reference import gain_change, gain_finding, reference_check
from ._saturation import Saturation, find_saturation
from ._structure import fft_length, is_clock_like

__all__ = [
    "ALPHA",
    "fft_length",
    "CODES",
    "Finding",
    "ModelCheck",
    "NoiseLevel",
    "Saturation",
    "check_model",
    "find_saturation",
    "gain_change",
    "gain_finding",
    "is_clock_like",
    "noise_level",
    "noise_shares",
    "predicted_residual_dof",
    "predicted_residual_std",
    "reference_check",
    "unit_vectors",
]
# _hac.py (heteroscedasticity- and autocorrelation-consistent covariance) is added by another engineer;
# its public names join this list.
