"""The per-sample scores of a fit summed into consecutive blocks, chunk by chunk (:class:`ScoreBlocks`).

A record's score series ``g_t = w_t·J_tᵀ·r_t`` (one row per sample, in record order) is reduced to at
most :data:`MAX_BLOCKS` block sums as the chunks arrive, so memory is ``O(MAX_BLOCKS·p)`` whatever the
record's length. The sandwich covariance (:mod:`._hac`) estimates the scores' long-run covariance on
these sums; the reference's variation prior (:mod:`._variation_prior`) sums its loadings and the
residual's projections the same way.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "MAX_BLOCKS",
    "ScoreBlocks",
]

#: Most block sums the score series is reduced to (memory and time of the bandwidth search).
MAX_BLOCKS = 4096


class ScoreBlocks:
    """Sums of consecutive per-sample scores ``g_t`` (rows in record order), added chunk by chunk.

    Parameters
    ----------
    n : int
        Number of samples the chunks will hold in all.
    p : int
        Number of parameters (columns of a chunk).
    max_blocks : int
        Most block sums kept: blocks of ``ceil(n / max_blocks)`` samples.
    """

    def __init__(self, n: int, p: int, max_blocks: int = MAX_BLOCKS) -> None:
        self.n = int(n)
        self.size = max(1, -(-self.n // max_blocks))
        self.sums = np.zeros((-(-self.n // self.size), p))
        self._row = 0

    def add(self, scores: ArrayLike) -> None:
        """Add the next rows' scores, shape (m, p), in record order."""
        g = np.asarray(scores, dtype=float)
        start = self._row
        stop = start + g.shape[0]
        if stop > self.n:
            raise ValueError(f"score blocks: {stop} rows added to blocks sized for {self.n}")
        if g.shape[0]:
            # rows are consecutive, so each block is one contiguous run: reduceat sums the runs
            block = np.arange(start, stop) // self.size
            starts = np.concatenate([[0], np.flatnonzero(np.diff(block)) + 1])
            self.sums[block[starts]] += np.add.reduceat(g, starts, axis=0)
        self._row = stop

    def add_transposed(self, scores_t: ArrayLike) -> None:
        """:meth:`add` of the next rows' scores given as columns, shape (p, m) (a C-ordered Jacobian's layout).

        Each block's run is summed along contiguous rows (numpy's pairwise sum: the same sums to
        rounding, at a third of the cost of the strided (m, p) reduction).
        """
        g = np.asarray(scores_t, dtype=float)
        start = self._row
        stop = start + g.shape[1]
        if stop > self.n:
            raise ValueError(f"score blocks: {stop} rows added to blocks sized for {self.n}")
        if g.shape[1]:
            first = start // self.size
            cuts = np.arange((first + 1) * self.size, stop, self.size) - start  # block edges inside the run
            starts = np.concatenate([[0], cuts]).astype(np.intp)
            self.sums[first : first + starts.size] += np.add.reduceat(g, starts, axis=1).T
        self._row = stop

    @property
    def complete(self) -> bool:
        """Whether every one of the ``n`` rows has been added."""
        return self._row == self.n
