"""The tail probabilities the model checks quote: normal, χ² and F, from the standard library.

``scipy.special`` (``chdtrc``, ``fdtrc``, ``ndtr``) takes 0.2–0.3 s to import, more than a
600-sample calibration costs (issue 22), and every calibration runs the checks that quote these
p-values. The three functions here compute the same numbers from :func:`math.lgamma` and
:func:`math.erfc`: the regularised incomplete gamma function by its series below ``a + 1`` and
its continued fraction above, the regularised incomplete beta function by its continued fraction
on the side of the symmetry point where it converges (both evaluated with the modified Lentz
method; Press et al., *Numerical Recipes*, 3rd ed., §6.2 and §6.4). ``tests/test_distributions.py``
compares them with scipy.special on a grid from 1 to 10⁷ degrees of freedom, wherever the
probability is above 1e-250: relative error below 1e-12 up to 10³ degrees of freedom, 1e-10 up
to 10⁵ and 5e-8 at 10⁷ (the prefactor's ``lgamma`` terms lose digits as they grow), far below
the checks' thresholds (1 % and 0.1 %).

Scalars only: each check asks for one p-value at a time.
"""

from __future__ import annotations

import math

__all__ = ["chi2_sf", "f_sf", "normal_cdf"]

_EPS = 1e-15
_TINY = 1e-300


def normal_cdf(x: float) -> float:
    """Φ(x), the standard normal distribution function (``scipy.special.ndtr``)."""
    return 0.5 * math.erfc(-x / math.sqrt(2.0))


def chi2_sf(x: float, dof: float) -> float:
    """P(χ²_dof > x), the χ² survival function (``scipy.special.chdtrc(dof, x)``).

    Parameters
    ----------
    x : float
        The statistic (≥ 0; below 0 the probability is 1; NaN gives NaN).
    dof : float
        Degrees of freedom (> 0).
    """
    if math.isnan(x) or math.isnan(dof) or dof <= 0:
        return math.nan
    if x <= 0:
        return 1.0
    if math.isinf(x):
        return 0.0
    return _gamma_q(0.5 * dof, 0.5 * x)


def f_sf(x: float, dfn: float, dfd: float) -> float:
    """P(F_{dfn, dfd} > x), the F survival function (``scipy.special.fdtrc(dfn, dfd, x)``).

    Parameters
    ----------
    x : float
        The statistic (≥ 0; below 0 the probability is 1; NaN gives NaN).
    dfn, dfd : float
        Numerator and denominator degrees of freedom (> 0).
    """
    if math.isnan(x) or math.isnan(dfn) or math.isnan(dfd) or dfn <= 0 or dfd <= 0:
        return math.nan
    if x <= 0:
        return 1.0
    if math.isinf(x):
        return 0.0
    # P(F > x) = I_w(dfd/2, dfn/2) with w = dfd / (dfd + dfn·x); 1 − w = dfn·x / (dfd + dfn·x)
    # computed apart so that neither side loses digits to a subtraction from 1.
    denominator = dfd + dfn * x
    return _beta_i(0.5 * dfd, 0.5 * dfn, dfd / denominator, dfn * x / denominator)


def _max_iterations(a: float) -> int:
    # Both continued fractions converge in O(√a) terms for large a (Numerical Recipes §6.2, §6.4).
    return int(100 + 20 * math.sqrt(a))


def _gamma_q(a: float, x: float) -> float:
    """Q(a, x) = Γ(a, x) / Γ(a), the regularised upper incomplete gamma function."""
    log_prefactor = -x + a * math.log(x) - math.lgamma(a)
    if x < a + 1.0:
        return max(0.0, 1.0 - _gamma_series(a, x, log_prefactor))
    return _gamma_fraction(a, x, log_prefactor)


def _gamma_series(a: float, x: float, log_prefactor: float) -> float:
    """P(a, x) by its power series (x < a + 1)."""
    term = total = 1.0 / a
    ap = a
    for _ in range(_max_iterations(a)):
        ap += 1.0
        term *= x / ap
        total += term
        if abs(term) < abs(total) * _EPS:
            break
    return total * math.exp(log_prefactor)


def _gamma_fraction(a: float, x: float, log_prefactor: float) -> float:
    """Q(a, x) by its continued fraction (x ≥ a + 1), modified Lentz."""
    b = x + 1.0 - a
    c = 1.0 / _TINY
    d = 1.0 / b
    h = d
    for i in range(1, _max_iterations(a) + 1):
        b += 2.0
        d, c = _lentz(d, c, -i * (i - a), b)
        step = d * c
        h *= step
        if abs(step - 1.0) < _EPS:
            break
    return math.exp(log_prefactor) * h


def _lentz(d: float, c: float, a: float, b: float) -> tuple[float, float]:
    """One term ``a / (b + …)`` of a continued fraction by the modified Lentz method: the new ``(1/D, C)``."""
    d = b + a * d
    c = b + a / c
    return 1.0 / (_TINY if abs(d) < _TINY else d), (_TINY if abs(c) < _TINY else c)


def _beta_i(a: float, b: float, x: float, y: float) -> float:
    """I_x(a, b), the regularised incomplete beta function, with y = 1 − x given exactly."""
    if x <= 0.0:
        return 0.0
    if y <= 0.0:
        return 1.0
    log_prefactor = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log(y)
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(log_prefactor) * _beta_fraction(a, b, x) / a
    return max(0.0, 1.0 - math.exp(log_prefactor) * _beta_fraction(b, a, y) / b)


def _beta_fraction(a: float, b: float, x: float) -> float:
    """The continued fraction of I_x(a, b) (converges for x < (a + 1)/(a + b + 2)), modified Lentz."""
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c = 1.0
    d = 1.0 - qab * x / qap
    d = _TINY if abs(d) < _TINY else d
    d = 1.0 / d
    h = d
    for m in range(1, _max_iterations(max(a, b)) + 1):
        m2 = 2 * m
        d, c = _lentz(d, c, m * (b - m) * x / ((qam + m2) * (a + m2)), 1.0)
        h *= d * c
        d, c = _lentz(d, c, -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2)), 1.0)
        step = d * c
        h *= step
        if abs(step - 1.0) < _EPS:
            break
    return h
