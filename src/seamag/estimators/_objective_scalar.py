"""The scalar problem: the magnitude and geometric residuals of the 9 parameters, with their Jacobians.

:class:`ScalarProblem` holds the readings and the reference in normalised units (divided by the
mean reference) and evaluates the residual, its analytic Jacobian (chunked, in a reused
workspace), the cost and the population cost of the stochastic searches; :func:`pack` /
:func:`unpack` map ``(R, h)`` to θ. The formulas are in :mod:`._objective`'s docstring.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._model import N_PARAMS, PARAM_NAMES, UPPER
from .._region import inside

#: Scalar costs: ``geometric`` (default; per-axis sensor noise) and ``magnitude`` (the paper's eq. 22).
COSTS = ("geometric", "magnitude")


def pack(r: ArrayLike, h: ArrayLike) -> NDArray[np.float64]:
    """Pack an upper-triangular ``R`` (3×3) and offset ``h`` (3,) into θ (9,)."""
    r = np.asarray(r, dtype=float)
    return np.concatenate([r[UPPER], np.asarray(h, dtype=float)])


def unpack(theta: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Unpack θ of shape ``(..., 9)`` into ``R`` ``(..., 3, 3)`` and ``h`` ``(..., 3)``."""
    theta = np.asarray(theta, dtype=float)
    r = np.zeros(theta.shape[:-1] + (3, 3))
    r[..., UPPER[0], UPPER[1]] = theta[..., :6]
    return r, theta[..., 6:9].copy()


@dataclass
class ScalarProblem:
    """Magnitude-calibration problem in normalised units.

    Parameters
    ----------
    b : array_like, shape (n, 3)
        Raw readings (any unit).
    reference : float or array_like, shape (n,)
        Reference field magnitude per sample, in the unit of ``b``.
    weights : array_like, shape (n,), optional
        Non-negative sample weights (robust fitting, excluded windows).
    cost : {"magnitude", "geometric"}
        The residual: ``|R(B − h)| − F`` (the paper's eq. 22), or that divided
        by ``|Rᵀu|`` (geometric, unbiased under per-axis noise; module notes).

    Attributes
    ----------
    scale : float
        ``s``, the mean reference magnitude (data unit). ``b`` and ``reference``
        are stored divided by it.
    """

    b: NDArray[np.float64]
    reference: NDArray[np.float64]
    weights: NDArray[np.float64] | None = None
    cost_kind: str = "magnitude"
    scale: float = field(init=False)
    _design: NDArray[np.float64] | None = field(init=False, default=None, repr=False)
    _bt: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        b = np.ascontiguousarray(self.b, dtype=float)
        f = np.broadcast_to(np.asarray(self.reference, dtype=float), (b.shape[0],))
        self.scale = float(np.mean(f))
        # One scaled copy of the readings, in the (3, n) layout the evaluation reads; ``b`` is its
        # (n, 3) view (the same values as ``b / scale``; a second copy was 24 bytes per sample).
        self._bt = np.divide(b.T, self.scale, out=np.empty((3, b.shape[0])))
        self.b = self._bt.T
        # One value for every sample (a stride-0 view) stays one: not an (n,) array of it.
        self.reference = np.broadcast_to(f[:1] / self.scale, f.shape) if f.strides == (0,) else f / self.scale
        if self.weights is not None:
            self.weights = np.ascontiguousarray(self.weights, dtype=float)
        if self.cost_kind not in COSTS:
            raise ValueError(f"cost: unknown cost {self.cost_kind!r}; choose one of {', '.join(COSTS)}")

    def subset(self, idx: NDArray[np.intp]) -> ScalarProblem:
        """The same problem on the samples ``idx``, with the same normalisation scale.

        θ has the same meaning in both, so a subset solution starts the full problem.
        """
        sub = object.__new__(ScalarProblem)
        sub.b = np.ascontiguousarray(self.b[idx])
        sub._bt = np.ascontiguousarray(self._bt[:, idx])
        sub.reference = np.ascontiguousarray(self.reference[idx])
        sub.weights = None if self.weights is None else np.ascontiguousarray(self.weights[idx])
        sub.scale = self.scale
        sub.cost_kind = self.cost_kind
        sub._design = None
        return sub

    def with_weights(self, weights: NDArray[np.float64] | None) -> ScalarProblem:
        """The same problem (shared arrays) with other sample weights."""
        new = object.__new__(type(self))
        new.__dict__.update({k: v for k, v in self.__dict__.items() if not k.startswith("_ws")})
        new.weights = None if weights is None else np.ascontiguousarray(weights, dtype=float)
        return new

    def with_cost(self, cost_kind: str) -> ScalarProblem:
        """The same problem (shared arrays) with another residual (:data:`COSTS`)."""
        if cost_kind not in COSTS:
            raise ValueError(f"cost: unknown cost {cost_kind!r}; choose one of {', '.join(COSTS)}")
        new = self.with_weights(self.weights)
        new.cost_kind = cost_kind
        return new

    @property
    def n(self) -> int:
        """Number of samples."""
        return self.b.shape[0]

    #: Number of parameters (θ's length).
    n_params = N_PARAMS
    #: Names of θ's entries (:class:`StateProblem` appends its terms').
    param_names = PARAM_NAMES

    @staticmethod
    def is_physical(theta: NDArray[np.float64]) -> bool:
        """Whether θ is inside the physical region (``seamag._region``; normalised units, F = 1)."""
        r, h = unpack(theta)
        return inside(r, h, 1.0)

    # --- conversions between normalised θ and data units -------------------------
    def to_data_units(self, theta: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(R, h)`` with ``h`` in the data unit."""
        r, h = unpack(theta)
        return r, h * self.scale

    def from_data_units(self, r: ArrayLike, h: ArrayLike) -> NDArray[np.float64]:
        """θ (normalised) from ``R`` and ``h`` in the data unit."""
        return pack(r, np.asarray(h, dtype=float) / self.scale)

    # --- the one formula -----------------------------------------------------------
    def corrected(self, theta: ArrayLike, idx: NDArray[np.intp] | slice = slice(None)) -> NDArray[np.float64]:
        """``v_i = R·(B_i − h)`` (normalised units), shape (n, 3)."""
        r, h = unpack(theta)
        return (self.b[idx] - h) @ r.T

    def residual(self, theta: ArrayLike, idx: NDArray[np.intp] | slice = slice(None)) -> NDArray[np.float64]:
        """``r_i`` of the problem's cost (normalised units), shape (n,).

        ``|R·(B_i − h)| − F_i`` (magnitude) or that over ``|Rᵀu_i|`` (geometric).
        """
        return self._evaluate(np.asarray(theta, dtype=float), idx, with_jacobian=False)[0]

    def residual_jacobian(
        self,
        theta: ArrayLike,
        idx: NDArray[np.intp] | slice = slice(None),
        *,
        out: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Residual and its analytic Jacobian ``∂r_i/∂θ_k``, shapes (n,) and (n, 9).

        Parameters
        ----------
        theta : array_like, shape (9,)
        idx : index array or slice, optional
            Samples to use (default all).
        out : (ndarray (m,), ndarray (9, m)), optional
            Buffers for the residual and the *transposed* Jacobian, reused by
            iterative solvers: large temporaries allocated afresh on every call
            cost more in page faults than the arithmetic itself.

        Notes
        -----
        With ``d = B − h``, ``v = R·d`` and ``u = v/|v|``:
        ``∂r/∂R_jk = u_j·d_k`` (upper-triangular ``j ≤ k``) and ``∂r/∂h = −Rᵀ·u``.
        The Jacobian is returned as the transpose of a C-ordered (9, n) array,
        the layout in which ``JᵀJ`` is one BLAS call.

        Geometric cost, ``r = e/g`` with ``e = |v| − F``, ``q = Rᵀu``, ``g = |q|``,
        ``p = R·q``, ``s = Rᵀ·p`` and ``a = e/g³``:
        ``∂r/∂R_jk = u_j·d_k/g − a·q_k·u_j − a·(p_j − g²·u_j)·d_k/|v|`` and
        ``∂r/∂h_k = −q_k/g + a·(s_k − g²·q_k)/|v|``.
        """
        return self._evaluate(np.asarray(theta, dtype=float), idx, with_jacobian=True, out=out)

    def _workspace(self, m: int, rows: int = 8) -> NDArray[np.float64]:
        key = "_ws" if rows == 8 else f"_ws{rows}"
        ws = self.__dict__.get(key)
        if ws is None or ws.shape[1] < m:
            ws = np.empty((rows, m))
            self.__dict__[key] = ws
        return ws if ws.shape[1] == m else ws[:, :m]  # a record's last, shorter chunk: the rows' first m

    def _evaluate(self, th: NDArray[np.float64], idx, with_jacobian: bool, out=None):
        bt = self._bt if isinstance(idx, slice) and idx == slice(None) else self._bt[:, idx]
        return self._evaluate_rows(th, bt, self.reference[idx], with_jacobian, out)

    def _evaluate_rows(self, th: NDArray[np.float64], bt, reference, with_jacobian: bool, out=None):
        # Component-wise on the (3, n) layout: R is upper triangular, so v = R·d is
        # five multiply-adds on contiguous rows instead of an (n,3)·(3,3) product.
        # Intermediates live in a per-problem workspace (never returned). ``bt`` are the
        # readings' rows (3, m), ``reference`` their reference (m,).
        m = bt.shape[1]
        ws = self._workspace(m)
        d0, d1, d2, v0, v1, v2, norm, tmp = ws
        np.subtract(bt[0], th[6], out=d0)
        np.subtract(bt[1], th[7], out=d1)
        np.subtract(bt[2], th[8], out=d2)
        np.multiply(d0, th[0], out=v0)
        v0 += np.multiply(d1, th[1], out=tmp)
        v0 += np.multiply(d2, th[2], out=tmp)
        np.multiply(d1, th[3], out=v1)
        v1 += np.multiply(d2, th[4], out=tmp)
        np.multiply(d2, th[5], out=v2)
        np.multiply(v0, v0, out=norm)
        norm += np.multiply(v1, v1, out=tmp)
        norm += np.multiply(v2, v2, out=tmp)
        np.sqrt(norm, out=norm)
        res = np.empty(m) if out is None else out[0]
        np.subtract(norm, reference, out=res)
        if self.cost_kind == "geometric":
            return _geometric(th, (d0, d1, d2), (v0, v1, v2), norm, res, with_jacobian, out, self._workspace(m, 12))
        if not with_jacobian:
            return res, None
        jt = np.empty((N_PARAMS, m)) if out is None else out[1]
        np.maximum(norm, 1e-300, out=tmp)
        np.divide(1.0, tmp, out=tmp)
        # u = v/|v|, in place (v is not needed afterwards)
        v0 *= tmp
        v1 *= tmp
        v2 *= tmp
        u0, u1, u2 = v0, v1, v2
        np.multiply(u0, d0, out=jt[0])
        np.multiply(u0, d1, out=jt[1])
        np.multiply(u0, d2, out=jt[2])
        np.multiply(u1, d1, out=jt[3])
        np.multiply(u1, d2, out=jt[4])
        np.multiply(u2, d2, out=jt[5])
        np.multiply(u0, -th[0], out=jt[6])
        np.multiply(u0, -th[1], out=jt[7])
        jt[7] -= np.multiply(u1, th[3], out=tmp)
        np.multiply(u0, -th[2], out=jt[8])
        jt[8] -= np.multiply(u1, th[4], out=tmp)
        jt[8] -= np.multiply(u2, th[5], out=tmp)
        return res, jt.T

    def cost(self, theta: ArrayLike) -> float:
        """``f(θ) = Σ w_i·r_i²`` (normalised units; multiply by ``scale²`` for data units)."""
        res = self.residual(theta)
        if self.weights is not None:
            return float(np.dot(self.weights, res * res))
        return float(np.dot(res, res))

    # --- many candidates at once (swarms, populations) ------------------------------
    def design(self) -> NDArray[np.float64]:
        """Quadric design matrix ``[x², y², z², xy, xz, yz, x, y, z, 1]`` (n, 10), cached."""
        if self._design is None:
            x, y, z = self.b.T
            self._design = np.column_stack([x * x, y * y, z * z, x * y, x * z, y * z, x, y, z, np.ones_like(x)])
        return self._design

    @staticmethod
    def quadric_coefficients(thetas: ArrayLike) -> NDArray[np.float64]:
        """Coefficients ``c`` (P, 10) with ``|R·(B − h)|² = design(B)·c`` for each θ.

        With ``M = RᵀR``: ``|R(B−h)|² = BᵀMB − 2hᵀMB + hᵀMh``.
        """
        r, h = unpack(np.atleast_2d(thetas))
        m = np.einsum("pji,pjk->pik", r, r)
        mh = np.einsum("pij,pj->pi", m, h)
        c = np.empty((m.shape[0], 10))
        c[:, 0], c[:, 1], c[:, 2] = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
        c[:, 3], c[:, 4], c[:, 5] = 2 * m[:, 0, 1], 2 * m[:, 0, 2], 2 * m[:, 1, 2]
        c[:, 6:9] = -2 * mh
        c[:, 9] = np.einsum("pi,pi->p", h, mh)
        return c

    def population_cost(self, thetas: ArrayLike, idx: NDArray[np.intp] | slice = slice(None)) -> NDArray[np.float64]:
        """The *magnitude* cost ``f(θ_p)`` for a population of candidates, shape (P,), in one matrix product.

        Evaluates ``|R(B−h)|²`` through the quadric form (one ``(n,10)·(10,P)``
        product) instead of a loop over candidates; ``idx`` restricts the sum to
        a subset of samples (search phases that need not touch every sample).
        """
        sq = self.design()[idx] @ self.quadric_coefficients(thetas).T
        res = np.sqrt(np.maximum(sq, 0.0)) - self.reference[idx, None]
        if self.weights is not None:
            return self.weights[idx] @ (res * res)
        return np.einsum("ip,ip->p", res, res)


def _geometric(th, d, v, norm, e, with_jacobian, out, ws):
    """Geometric residual ``e/|Rᵀu|`` and its Jacobian (transposed, (9, m)), from the magnitude terms.

    ``d``, ``v`` are the rows of ``B − h`` and ``R·(B − h)`` (``v`` is overwritten with
    ``u = v/|v|``), ``norm = |v|`` and ``e`` the magnitude residual (overwritten with the
    geometric one); ``ws`` is a (12, m) workspace. In place, like the magnitude path: the
    temporaries would cost more in page faults than the arithmetic.
    """
    inv, q0, q1, q2, g2, ginv, a, p0, p1, p2, c1, tmp = ws
    np.maximum(norm, 1e-300, out=inv)
    np.divide(1.0, inv, out=inv)
    u0, u1, u2 = v
    u0 *= inv
    u1 *= inv
    u2 *= inv
    np.multiply(u0, th[0], out=q0)
    np.multiply(u0, th[1], out=q1)
    q1 += np.multiply(u1, th[3], out=tmp)
    np.multiply(u0, th[2], out=q2)
    q2 += np.multiply(u1, th[4], out=tmp)
    q2 += np.multiply(u2, th[5], out=tmp)
    np.multiply(q0, q0, out=g2)
    g2 += np.multiply(q1, q1, out=tmp)
    g2 += np.multiply(q2, q2, out=tmp)
    np.sqrt(g2, out=ginv)
    np.maximum(ginv, 1e-300, out=ginv)
    np.divide(1.0, ginv, out=ginv)
    if not with_jacobian:
        e *= ginv
        return e, None
    np.multiply(e, ginv, out=a)  # a = e/g³
    a *= ginv
    a *= ginv
    e *= ginv
    an = inv
    an *= a  # a/|v|
    np.multiply(q0, th[0], out=p0)
    p0 += np.multiply(q1, th[1], out=tmp)
    p0 += np.multiply(q2, th[2], out=tmp)
    np.multiply(q1, th[3], out=p1)
    p1 += np.multiply(q2, th[4], out=tmp)
    np.multiply(q2, th[5], out=p2)
    np.multiply(an, g2, out=c1)
    c1 += ginv  # 1/g + a·g²/|v|
    jt = np.empty((N_PARAMS, norm.shape[0])) if out is None else out[1]
    u, q, p = (u0, u1, u2), (q0, q1, q2), (p0, p1, p2)
    for col, (j, k) in enumerate(zip(*UPPER)):
        # ∂r/∂R_jk = u_j·(d_k·c1 − a·q_k) − (a/|v|)·p_j·d_k
        row = jt[col]
        np.multiply(d[k], c1, out=row)
        row -= np.multiply(a, q[k], out=tmp)
        row *= u[j]
        np.multiply(an, p[j], out=tmp)
        tmp *= d[k]
        row -= tmp
    # s = Rᵀ·p, into the offset rows: ∂r/∂h_k = −q_k/g + (a/|v|)·(s_k − g²·q_k)
    s_rows = jt[6:9]
    np.multiply(p0, th[0], out=s_rows[0])
    np.multiply(p0, th[1], out=s_rows[1])
    s_rows[1] += np.multiply(p1, th[3], out=tmp)
    np.multiply(p0, th[2], out=s_rows[2])
    s_rows[2] += np.multiply(p1, th[4], out=tmp)
    s_rows[2] += np.multiply(p2, th[5], out=tmp)
    for k in range(3):
        row = s_rows[k]
        row -= np.multiply(g2, q[k], out=tmp)
        row *= an
        row -= np.multiply(q[k], ginv, out=tmp)
    return e, jt.T


def in_data_units(name: str) -> bool:
    """Whether a parameter of :attr:`ScalarProblem.param_names` is in the data's unit (offsets, state terms).

    The others (``R``, the temperature scale ``s_T``) are dimensionless; in normalised θ the
    data-unit ones are divided by the problem's ``scale``.
    """
    return name.startswith(("h_", "c_"))
