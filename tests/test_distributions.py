"""The model checks' tail probabilities against scipy.special (issue 22: calibrate without scipy.special).

``seamag._distributions`` computes the normal, χ² and F tails from the standard library so
that a calibration does not import scipy.special (0.2–0.3 s). These tests compare it with
scipy.special's ``ndtr``, ``chdtrc`` and ``fdtrc`` over the degrees of freedom the checks use
(1 to 10⁷: an F test's denominator is the number of samples) and over the body and the tails of
each distribution.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import special

from support.internals import chi2_sf, f_sf, normal_cdf

#: (largest degrees of freedom, relative error allowed): the prefactor's lgamma terms lose digits
#: as the degrees of freedom grow (5·10⁶ · 1e-16 ≈ 1e-9 in the exponent at 10⁷).
TOLERANCE = ((1e3, 1e-11), (1e5, 1e-9), (1e7, 1e-7))


def _allowed(dof: float) -> float:
    return next(tol for limit, tol in TOLERANCE if dof <= limit)


@pytest.mark.parametrize("dof", [1, 2, 3, 5, 7.5, 10, 30, 100, 1e3, 1e4, 1e5, 1e6, 1e7])
def test_chi2_tail_matches_scipy(dof):
    x = np.concatenate([dof * np.geomspace(1e-3, 20, 40), dof + np.linspace(-8, 8, 17) * math.sqrt(2 * dof)])
    for value in x[x > 0]:
        ref = float(special.chdtrc(dof, value))
        got = chi2_sf(float(value), float(dof))
        if ref > 1e-250:
            assert abs(got - ref) <= _allowed(dof) * ref, (dof, value, got, ref)
        else:
            assert got <= 1e-240


@pytest.mark.parametrize("dfd", [1, 2, 5, 10, 30, 100, 1e3, 1e4, 1e5, 1e7])
def test_f_tail_matches_scipy(dfd):
    for dfn in (1, 2, 3, 4, 6, 9, 12, 30, 100, 1e3, 1e5):
        for value in np.geomspace(1e-4, 1e3, 30):
            ref = float(special.fdtrc(dfn, dfd, value))
            got = f_sf(float(value), float(dfn), float(dfd))
            if ref > 1e-250:
                assert abs(got - ref) <= _allowed(max(dfn, dfd)) * ref, (dfn, dfd, value, got, ref)


def test_normal_cdf_matches_scipy():
    x = np.linspace(-30, 10, 401)
    got = np.array([normal_cdf(float(v)) for v in x])
    np.testing.assert_allclose(got, special.ndtr(x), rtol=1e-12, atol=0)


def test_edges():
    assert chi2_sf(0.0, 3) == 1.0 and chi2_sf(-1.0, 3) == 1.0 and chi2_sf(math.inf, 3) == 0.0
    assert f_sf(0.0, 2, 5) == 1.0 and f_sf(math.inf, 2, 5) == 0.0
    assert math.isnan(chi2_sf(math.nan, 3)) and math.isnan(f_sf(1.0, 0, 5)) and math.isnan(chi2_sf(1.0, -1))
    # Known values: the 5 % points of χ²₁ (3.841459) and F(3, 20) (3.098391).
    assert chi2_sf(3.841458820694124, 1) == pytest.approx(0.05, rel=1e-12)
    assert f_sf(3.0983912121407775, 3, 20) == pytest.approx(0.05, rel=1e-9)
