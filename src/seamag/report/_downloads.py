"""Files inside the page: residual time series, Table 1, the calibration, the verdict, the parameter block.

Each is a ``data:`` URI on an ``<a download>`` link, so the page stays one
self-contained file (the Content-Security-Policy governs fetches, not
downloads). CSV is percent-encoded text (digits, commas and dots need no
escaping: about 10 % larger than the file), JSON is base64.
"""

from __future__ import annotations

import base64
import math
import re
from dataclasses import dataclass
from urllib.parse import quote

import numpy as np

from ._analysis import MethodView, RecordView, table1_sample
from ._format import Numbers

__all__ = ["Download", "residuals_csv", "table1_csv", "parameter_block", "data_uri"]


@dataclass(frozen=True)
class Download:
    """One file offered by the page.

    Attributes
    ----------
    filename : str
    mime : str
    text : str
        The file's content.
    description : str
        What it holds, in words.
    """

    filename: str
    mime: str
    text: str
    description: str

    @property
    def size_bytes(self) -> int:
        """Size of the file once downloaded."""
        return len(self.text.encode("utf-8"))

    def uri(self) -> str:
        """The ``data:`` URI of the file."""
        return data_uri(self.text, self.mime)


#: Text that needs no percent-encoding in a data: URI but its line breaks (a CSV of numbers and names).
_PLAIN = re.compile(r"[A-Za-z0-9,._\-\n]*")


def data_uri(text: str, mime: str) -> str:
    """``data:`` URI of ``text``: percent-encoded for CSV and plain text, base64 otherwise.

    A CSV of numbers needs only its line breaks encoded: that is done with one ``replace``
    (``urllib.parse.quote`` spent 0.4 s on the 36 000-row residuals of a one-hour record).
    """
    if mime in ("text/csv", "text/plain"):
        if _PLAIN.fullmatch(text):
            return f"data:{mime};charset=utf-8," + text.replace("\n", "%0A")
        return f"data:{mime};charset=utf-8," + quote(text, safe=",.-_")
    return f"data:{mime};charset=utf-8;base64," + base64.b64encode(text.encode("utf-8")).decode("ascii")


def _column(values: np.ndarray, decimals: int) -> tuple[np.ndarray, str]:
    """A numeric column and its ``%`` format (``%.3f``): formatted with the others, row by row, in :func:`_rows`."""
    return np.asarray(values, dtype=float), f"%.{int(decimals)}f"


def _rows(cols: list[tuple[str, tuple[np.ndarray, str] | list[str]]]) -> str:
    """The CSV's rows (each line ends with a newline): one ``%`` format of the whole table when every value is finite.

    A value that is not finite is an empty cell; a column of text (sample numbers) is used as it is.
    (``str.format`` per value took 0.2 s for the 36 000 rows of a one-hour record; one format of
    the table a fifth of that.)
    """
    numeric = [c for _, c in cols if isinstance(c, tuple)]
    if numeric and len(numeric) == len(cols) and all(np.isfinite(v).all() for v, _ in numeric):
        n = numeric[0][0].size
        if n == 0:
            return ""
        row = ",".join(f for _, f in numeric) + "\n"
        table = np.column_stack([v for v, _ in numeric]).ravel().tolist()
        return (row * n) % tuple(table)
    texts = []
    for _, c in cols:
        if isinstance(c, tuple):
            v, f = c
            texts.append([f % x if math.isfinite(x) else "" for x in v.tolist()])
        else:
            texts.append(c)
    return "".join(",".join(r) + "\n" for r in zip(*texts))


def residuals_csv(view: RecordView, selected: MethodView | None, nums: Numbers) -> Download:
    """Residual time series: time (or sample) and |B| − F before and after the selected calibration.

    The reference F is a column only when it varies (else it is in the description); ``|B|``
    is ``F`` plus the residual, so it is left out to keep the page small.
    """
    d = nums.decimals + 1
    cols: list[tuple[str, tuple[np.ndarray, str]]] = []
    if view.has_time:
        dt = float(np.median(np.diff(view.t))) if view.n > 1 else 1.0
        td = max(0, 1 - math.floor(math.log10(dt))) if dt > 0 else 3
        cols.append(("t_s", _column(view.t - view.t[0], min(td, 6))))
    else:
        cols.append(("sample", _column(np.arange(view.n), 0)))
    u = view.units
    if not view.reference_is_constant:
        cols.append((f"reference_{u}", _column(view.reference, d)))
    cols.append((f"error_raw_{u}", _column(view.error_raw, d)))
    if selected is not None:
        name = selected.label.replace(" ", "").replace("#", "_")
        cols.append((f"error_{name}_{u}", _column(selected.error, d)))
    body = _rows(cols)
    what = f"before and after {selected.label}" if selected is not None else "before calibration"
    ref = "" if not view.reference_is_constant else f"; F = {nums.value(view.reference[0])} {nums.unit}"
    return Download(
        "residuals.csv",
        "text/csv",
        ",".join(c for c, _ in cols) + "\n" + body,
        f"|B| − F per sample, {what} ({view.n} rows, in {view.unit_label}{ref})",
    )


def table1_csv(view: RecordView, interval: float, nums: Numbers) -> Download:
    """The full Table 1 (every sampled row, every method)."""
    rows, how = table1_sample(view, interval)
    d = nums.decimals + 1
    u = view.units
    head = ["position", "row", "t_s", f"reference_{u}", f"total_before_{u}", f"abs_error_before_{u}"]
    head += [f"abs_error_{mv.label.replace(' ', '').replace('#', '_')}_{u}" for mv in view.methods]
    lines = [",".join(head)]
    for r in rows:
        vals = [str(r["position"]), str(r["row"]), "" if r["t_s"] is None else f"{r['t_s']:.3f}"]
        vals += [f"{r[k]:.{d}f}" for k in ("reference", "total_before", "abs_error_before")]
        vals += [
            f"{r['abs_error_' + mv.label]:.{d}f}" if math.isfinite(r["abs_error_" + mv.label]) else ""
            for mv in view.methods
        ]
        lines.append(",".join(vals))
    return Download("table1.csv", "text/csv", "\n".join(lines) + "\n", f"Table 1, {len(rows)} rows, {how}")


def parameter_block(mv: MethodView) -> str:
    """The complete correction in full precision, as Python (NumPy) to copy into another program.

    W and h, every state term (its column, coefficients per column unit, lag, derivative), the
    temperature terms (column, T₀, offset and scale drifts) and the formula that uses them, as a
    function ``correct(m, columns, t)`` that gives what ``seamag apply`` writes as
    ``x_cal, y_cal, z_cal`` (the browser test evaluates it on a thrusters record with a state lag).
    The lines ``W = …`` and ``h = …`` alone are the static correction for a program that has no
    other terms.
    """
    cal = mv.cal

    def num(x) -> str:
        return repr(float(x))

    def vec(v) -> str:
        return "[" + ", ".join(num(x) for x in np.asarray(v, dtype=float).ravel()) + "]"

    w = np.asarray(cal.matrix, dtype=float)
    rows = ",\n              ".join(vec(row) for row in w)
    u = cal.units
    state = cal.state or {}
    temp = cal.temperature or {}
    names = list(state.get("names") or [])
    lags = list(state.get("lag_s") or [0.0] * len(names))
    sources = list(state.get("derivative_of") or [None] * len(names))
    coefs = list(state.get("coefficients") or [])
    lines = [
        f"# seamag {cal.method} calibration ({cal.mode} mode), units {u}: the complete correction",
    ]
    if names or temp:
        lines.append("# B_cal = W @ D(T)^-1 @ (m - h - h1*dT - h2*dT**2 - sum_j c_j * u_j(t + lag_j)),  dT = T - T0,")
        lines.append("#         D(T) = diag(1 + s1*dT + s2*dT**2); m the raw x, y, z; u_j the state column j")
        lines.append("#         read lag_j s later (linear interpolation in t), or its time derivative")
    else:
        lines.append("# B_cal = W @ (m - h); m the raw x, y, z")
    lines += ["import numpy as np", "", f"W = np.array([{rows}])", f"h = np.array({vec(cal.offset)})  # {u}"]
    if names:
        lines.append(f"# column: (c_j for x, y, z in {u} per column unit, lag_j in s, derivative of)")
        lines.append("STATE = {")
        for name, c, lag, src in zip(names, coefs, lags, sources):
            lines.append(f"    {name!r}: ({vec(c)}, {num(lag or 0.0)}, {src!r}),")
        lines.append("}")
    else:
        lines.append("STATE = {}  # no state terms")
    if temp:
        coef = temp.get("coefficients") or {}
        zero = [0.0, 0.0, 0.0]
        lines.append(f"# temperature column (°C), T0, offset drifts h1 ({u}/°C), h2 ({u}/°C²), scale drifts s1, s2")
        lines.append(
            f"TEMPERATURE = ({(temp.get('name') or 'temperature')!r}, {num(temp.get('reference'))}, "
            f"{vec(coef.get('offset_drift', zero))}, {vec(coef.get('offset_drift2', zero))}, "
            f"{vec(coef.get('scale_drift', zero))}, {vec(coef.get('scale_drift2', zero))})"
        )
    else:
        lines.append("TEMPERATURE = None  # no temperature terms")
    if getattr(cal, "lag_s", None):
        lines.append(
            f"# the magnetometer lags the attitude by {num(cal.lag_s)} s: not part of this correction (it moves "
            "the attitude, not the field)"
        )
    lines += [
        "",
        "",
        "def correct(m, columns=None, t=None):",
        '    """Corrected x, y, z (n, 3) from raw m (n, 3), the named columns (name: array) and times t (s)."""',
        "    e = np.asarray(m, dtype=float) - h",
        "    for name, (c, lag, of) in STATE.items():",
        "        v = np.asarray(columns[of or name], dtype=float)",
        "        if lag:",
        "            v = np.interp(t + lag, t, v)",
        "        if of:",
        "            v = np.gradient(v, t)",
        "        e = e - np.outer(v, c)",
        "    if TEMPERATURE is not None:",
        "        col, t0, *drifts = TEMPERATURE",
        "        h1, h2, s1, s2 = (np.asarray(d, dtype=float) for d in drifts)",
        "        dt = (np.asarray(columns[col], dtype=float) - t0)[:, None]",
        "        e = (e - h1 * dt - h2 * dt**2) / (1 + s1 * dt + s2 * dt**2)",
        "    return e @ W.T",
    ]
    return "\n".join(lines) + "\n"
