"""The one least-squares test every structure check uses: how much of the residual a basis explains.

Normal equations on centred, unit-scaled columns with an eigenvalue cut (rank-revealing), so a
basis that is degenerate on the data (harmonics of a direction that only traces a circle) tests
only what the data can tell apart. Several bases share one Gram matrix (:class:`Design`): one
O(n·q²) product for all of a model check's regressions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._distributions import f_sf

__all__ = ["Design", "Explained", "explain", "f_test", "partial"]

#: Eigenvalues of the scaled normal matrix below this fraction of the largest are dropped.
RANK_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class Explained:
    """What a basis explains of a residual: its sum of squares, rank and the total."""

    ss: float  # sum of squares explained (data units²)
    rank: int  # independent columns after centring
    total: float  # sum of squares of the centred residual (data units²)
    n: int  # samples used
    coef: np.ndarray  # coefficients of the columns; zeros where dropped

    @property
    def r2(self) -> float:
        """The fraction of the residual's variance explained."""
        return self.ss / self.total if self.total > 0 else 0.0

    @property
    def rms(self) -> float:
        """RMS of the fitted part, data units."""
        return math.sqrt(max(self.ss, 0.0) / self.n) if self.n else math.nan


def _solve(gxx: np.ndarray, gxr: np.ndarray, total: float, n: int) -> Explained:
    """Explained sum of squares from the centred normal equations."""
    d = np.sqrt(np.clip(np.diag(gxx), 0.0, None))
    use = d > 1e-12 * max(float(d.max(initial=0.0)), 1e-300)
    coef = np.zeros(len(gxr))
    if not np.any(use):
        return Explained(0.0, 0, total, n, coef)
    du = d[use]
    gs = gxx[np.ix_(use, use)] / np.outer(du, du)
    bs = gxr[use] / du
    evals, evecs = np.linalg.eigh(gs)
    keep = evals > RANK_TOL * evals[-1]
    proj = evecs[:, keep].T @ bs
    ss = float(np.sum(proj**2 / evals[keep]))
    coef[use] = (evecs[:, keep] @ (proj / evals[keep])) / du
    return Explained(min(max(ss, 0.0), total), int(keep.sum()), total, n, coef)


class Design:
    """Several bases for one residual, solved from one Gram matrix of [1, bases…, r].

    Parameters
    ----------
    r : numpy.ndarray, shape (n,)
        The residual (centred internally).
    blocks : dict of str to numpy.ndarray or (int, callable)
        Named bases, each (n, q_k) with values of order one (the Gram is formed uncentred), or
        (q_k, build) where ``build(out)`` writes the block into an (n, q_k) view.
    """

    def __init__(self, r: np.ndarray, blocks: dict[str, np.ndarray | tuple[int, Callable]]) -> None:
        n = len(r)
        widths = [b[0] if isinstance(b, tuple) else b.shape[1] for b in blocks.values()]
        a = np.empty((n, 2 + sum(widths)), order="F")  # columns contiguous: the builders write columns
        a[:, 0] = 1.0
        a[:, -1] = r - r.mean()
        self._cols: dict[str, np.ndarray] = {}
        at = 1
        for (name, b), q in zip(blocks.items(), widths):
            if isinstance(b, tuple):
                b[1](a[:, at : at + q])  # a builder that writes the block in place
            else:
                a[:, at : at + q] = b
            self._cols[name] = np.arange(at, at + q)
            at += q
        self._g = a.T @ a
        self.n = n

    def explain(self, *names: str) -> Explained:
        """What the named blocks, together, explain of the residual."""
        cols = np.concatenate([self._cols[k] for k in names])
        g, n = self._g, self.n
        mean = g[0, cols] / n
        gxx = g[np.ix_(cols, cols)] - n * np.outer(mean, mean)
        gxr = g[cols, -1]  # the residual column is centred
        return _solve(gxx, gxr, float(g[-1, -1]), n)


def explain(x: np.ndarray, r: np.ndarray) -> Explained:
    """Regress ``r`` (n,) on the columns of ``x`` (n, q) and an intercept.

    Parameters
    ----------
    x : numpy.ndarray, shape (n, q)
        The basis, finite.
    r : numpy.ndarray, shape (n,)
        The residual, finite, data units.

    Returns
    -------
    Explained
        Explained sum of squares, rank, total sum of squares and coefficients.
    """
    xc = x - x.mean(axis=0)
    rc = r - r.mean()
    return _solve(xc.T @ xc, xc.T @ rc, float(rc @ rc), len(r))


def partial(full: Explained, base: Explained) -> Explained:
    """What ``full``'s basis explains beyond ``base``'s (a sub-basis of it), of what ``base`` left."""
    return Explained(
        max(full.ss - base.ss, 0.0), full.rank - base.rank, full.total - base.ss, full.n - base.rank, full.coef
    )


def f_test(e: Explained, n_parameters: int = 0) -> tuple[float, float]:
    """F statistic and p-value of ``e`` against a constant, the fit's own parameters allowed for.

    Parameters
    ----------
    e : Explained
        What the basis explained.
    n_parameters : int
        Parameters the fit already took from the residual (they lower its degrees of freedom).

    Returns
    -------
    (float, float)
        F = (SS/q) / ((total − SS)/(n − 1 − q − p)) and its upper-tail p-value; (NaN, NaN) when
        the basis has rank 0 or too few samples remain.
    """
    q = e.rank
    dfd = e.n - 1 - q - int(n_parameters)
    if q == 0 or dfd <= 0:
        return math.nan, math.nan
    rss = e.total - e.ss
    if rss <= 0:
        return math.inf, 0.0
    f = (e.ss / q) / (rss / dfd)
    return float(f), float(f_sf(f, q, dfd))
