"""The Tolles–Lawson design matrix: named term groups (permanent, induced, eddy current).

The vehicle's own field on a scalar (total-field) magnetometer is, to first order, its
projection on the Earth field's direction ``û = B/|B|`` (Tolles & Lawson 1950; Leliak 1961):

``ΔF = Σ_i p_i·û_i + Σ_{i≤j} a_ij·|B|·û_i·û_j / B₀ + Σ_{i,j} b_ij·û_i·Ḃ_j / B₀``

with ``B`` the vector magnetometer's (calibrated) reading in the vehicle's frame, ``Ḃ`` its
time derivative and ``B₀`` a fixed field scale. The groups are those of MagNav.jl's
``create_TL_A`` (its current form, whose induced column is ``û_i·B_j/B₀`` and eddy column
``û_i·Ḃ_j/B₀``; both scaled by ``B₀ = 50 000 nT``), with one difference: ``Ḃ`` is a derivative
per **second** here (:func:`numpy.gradient` on the time column), where MagNav's ``fdm`` is a
difference per sample. An eddy coefficient of seamag is therefore MagNav's divided by the sample
interval (nT·s instead of nT per sample).

Two columns are redundant by construction: ``Σ_i û_i² = 1`` makes ``Σ_i |B|·û_i²/B₀ = |B|/B₀``
(nearly constant over a manoeuvre, and removed by the band-pass), and ``Σ_i û_i·Ḃ_i = d|B|/dt``
(nearly zero). The 16-term model of Leliak (1961) therefore drops ``induced_zz`` and ``eddy_zz``
(groups ``induced5`` and ``eddy8``, the default); the full 18 terms (``induced``/``induced6`` and
``eddy``/``eddy9``) are only determined with ridge regularisation, and the fit names the
collinear terms (:class:`~seamag.compensation.TollesLawson`).

References
----------
Tolles, W. E. & Lawson, J. D. (1950). Magnetic compensation of MAD equipped aircraft.
Airborne Instruments Laboratory report 201-1.
Leliak, P. (1961). Identification and evaluation of magnetic-field sources of magnetic airborne
detector equipped aircraft. *IRE Transactions on Aerospace and Navigational Electronics* ANE-8(3),
95–105.
Gnadt, A. R. et al. (2022). MagNav.jl, airborne magnetic anomaly navigation (``create_TL_A``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._declared import DEFAULT_TERMS
from ..errors import InputDataError, UsageError

__all__ = ["DEFAULT_TERMS", "FIELD_SCALE_NT", "TERM_GROUPS", "design_matrix", "equivalent_coefficients", "term_names"]

#: The field scale ``B₀`` of the induced and eddy columns, nT (MagNav.jl's ``Bt_scale``).
FIELD_SCALE_NT = 50_000.0

_AXES = "xyz"
_PAIRS6 = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
_PAIRS9 = tuple((i, j) for i in range(3) for j in range(3))

#: Term group → the (kind, index pairs) it adds, in MagNav.jl's order.
TERM_GROUPS: dict[str, tuple[str, tuple[tuple[int, int], ...]]] = {
    "permanent": ("permanent", ((0, 0), (1, 1), (2, 2))),
    "induced": ("induced", _PAIRS6),
    "induced6": ("induced", _PAIRS6),
    "induced5": ("induced", _PAIRS6[:5]),
    "induced3": ("induced", ((0, 0), (1, 1), (2, 2))),
    "eddy": ("eddy", _PAIRS9),
    "eddy9": ("eddy", _PAIRS9),
    "eddy8": ("eddy", _PAIRS9[:8]),
    "eddy3": ("eddy", ((0, 0), (1, 1), (2, 2))),
}


def _groups(terms: Sequence[str]) -> list[tuple[str, tuple[tuple[int, int], ...]]]:
    if isinstance(terms, str):
        terms = [t.strip() for t in terms.split(",") if t.strip()]
    unknown = [t for t in terms if t not in TERM_GROUPS]
    if unknown or not terms:
        raise UsageError(
            f"terms: unknown term group {', '.join(map(repr, unknown)) or '(none given)'}; choose from "
            f"{', '.join(TERM_GROUPS)} (e.g. permanent,induced5,eddy8)",
            setting="terms",
        )
    kinds = [TERM_GROUPS[t][0] for t in terms]
    if len(set(kinds)) != len(kinds):
        raise UsageError(f"terms: {', '.join(terms)} names one kind of term twice; give each once", setting="terms")
    return [TERM_GROUPS[t] for t in terms]


def term_names(terms: Sequence[str] = DEFAULT_TERMS) -> tuple[str, ...]:
    """The coefficient names of ``terms``, in column order.

    ``permanent_x`` (nT), ``induced_xy`` (nT: the column is ``|B|·û_x·û_y/B₀``), ``eddy_xy``
    (nT·s: the column is ``û_x·Ḃ_y/B₀``, per second).

    Examples
    --------
    >>> len(term_names()), term_names(["permanent"])
    (16, ('permanent_x', 'permanent_y', 'permanent_z'))
    """
    names = []
    for kind, pairs in _groups(terms):
        for i, j in pairs:
            names.append(f"{kind}_{_AXES[i]}" if kind == "permanent" else f"{kind}_{_AXES[i]}{_AXES[j]}")
    return tuple(names)


def design_matrix(
    vector: ArrayLike,
    t_s: ArrayLike,
    *,
    terms: Sequence[str] = DEFAULT_TERMS,
    field_scale_nt: float = FIELD_SCALE_NT,
) -> NDArray[np.float64]:
    """The Tolles–Lawson ``A`` matrix of a record (one column per term, :func:`term_names`).

    Parameters
    ----------
    vector : array_like, shape (n, 3)
        The calibrated vector magnetometer in the vehicle's frame, nT (or any unit the scalar
        sensor shares: ``field_scale_nt`` must then be in it too).
    t_s : array_like, shape (n,)
        Time, seconds, increasing.
    terms : sequence of str
        Term groups (:data:`TERM_GROUPS`); default Leliak's 16 (:data:`DEFAULT_TERMS`).
    field_scale_nt : float
        ``B₀`` of the induced and eddy columns (nT).

    Returns
    -------
    ndarray, shape (n, k)
        Permanent columns ``û_i`` (dimensionless), induced ``|B|·û_i·û_j/B₀`` (dimensionless),
        eddy ``û_i·Ḃ_j/B₀`` (1/s).

    Raises
    ------
    InputDataError
        Fewer than three samples, a time column that does not increase, or a zero vector.
    """
    b = np.asarray(vector, dtype=float)
    t = np.asarray(t_s, dtype=float)
    if b.ndim != 2 or b.shape[1] != 3 or t.shape != (b.shape[0],):
        raise UsageError("vector must be (n, 3) and t_s (n,)")
    if b.shape[0] < 3:
        raise InputDataError("Tolles-Lawson: fewer than 3 samples; give a longer record")
    dt = np.diff(t)
    if not np.all(dt > 0):
        row = int(np.flatnonzero(~(dt > 0))[0]) + 2
        raise InputDataError(f"Tolles-Lawson: data row {row}: time does not increase; sort the record by time")
    total = np.linalg.norm(b, axis=1)
    if not np.all(total > 0):
        row = int(np.flatnonzero(~(total > 0))[0]) + 1
        raise InputDataError(f"Tolles-Lawson: data row {row}: the vector reading is zero; it has no direction")
    u = b / total[:, None]
    bdot = np.gradient(b, t, axis=0)
    scale = float(field_scale_nt)
    cols = []
    for kind, pairs in _groups(terms):
        for i, j in pairs:
            if kind == "permanent":
                cols.append(u[:, i])
            elif kind == "induced":
                cols.append(u[:, i] * b[:, j] / scale)
            else:
                cols.append(u[:, i] * bdot[:, j] / scale)
    return np.column_stack(cols)


def equivalent_coefficients(full: dict[str, float], terms: Sequence[str] = DEFAULT_TERMS) -> NDArray[np.float64]:
    """The coefficients of ``terms`` that act as the full 18 ``full`` do in the pass band.

    ``induced_zz·|B|·û_z²`` is ``induced_zz·(|B| − |B|·û_x² − |B|·û_y²)``: dropping ``induced_zz``
    moves it onto ``induced_xx`` and ``induced_yy`` (minus it) and a term in ``|B|`` that the
    band-pass removes; ``eddy_zz`` likewise onto ``eddy_xx`` and ``eddy_yy`` (the rest is
    ``d|B|/dt``). So the 16-term truth of an 18-term vehicle is
    ``induced_xx − induced_zz, induced_yy − induced_zz, eddy_xx − eddy_zz, eddy_yy − eddy_zz``.

    Parameters
    ----------
    full : dict of name → float
        All 18 coefficients (:func:`term_names` of ``("permanent", "induced", "eddy")``).
    terms : sequence of str
        Groups among ``permanent``, ``induced``/``induced6``, ``induced5``, ``eddy``/``eddy9``,
        ``eddy8``.

    Returns
    -------
    ndarray, in :func:`term_names` order of ``terms``
    """
    c = dict(full)
    out = []
    names = term_names(terms)
    groups = [terms] if isinstance(terms, str) else list(terms)
    if any(g in ("induced3", "eddy3") for g in groups):
        raise UsageError("terms: induced3 and eddy3 have no exact equivalent of the full terms", setting="terms")
    drop_i = "induced5" in groups
    drop_e = "eddy8" in groups
    for nm in names:
        v = float(c[nm])
        if drop_i and nm in ("induced_xx", "induced_yy"):
            v -= float(c["induced_zz"])
        if drop_e and nm in ("eddy_xx", "eddy_yy"):
            v -= float(c["eddy_zz"])
        out.append(v)
    return np.asarray(out)
