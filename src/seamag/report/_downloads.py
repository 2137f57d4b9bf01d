"""Files inside the page: residual time series, Table 1, the calibration, the verdict, the parameter block.

Each is a ``data:`` URI on an ``<a download>`` link, so the page stays one
self-contained file (the Content-Security-Policy governs fetches, not
downloads). CSV is percent-encoded text (digits, commas and dots need no
escaping: about 10 % larger than the file), JSON is base64.
"""

from __future__ import annotations

import base64
import math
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


def data_uri(text: str, mime: str) -> str:
    """``data:`` URI of ``text``: percent-encoded for CSV and plain text, base64 otherwise."""
    if mime in ("text/csv", "text/plain"):
        return f"data:{mime};charset=utf-8," + quote(text, safe=",.-_")
    return f"data:{mime};charset=utf-8;base64," + base64.b64encode(text.encode("utf-8")).decode("ascii")


def _column(values: np.ndarray, decimals: int) -> list[str]:
    out = np.char.mod(f"%.{decimals}f", np.asarray(values, dtype=float))
    return np.where(np.isfinite(values), out, "").tolist()


def residuals_csv(view: RecordView, selected: MethodView | None, nums: Numbers) -> Download:
    """Residual time series: time (or sample) and |B| − F before and after the selected calibration.

    The reference F is a column only when it varies (else it is in the description); ``|B|``
    is ``F`` plus the residual, so it is left out to keep the page small.
    """
    d = nums.decimals + 1
    cols: list[tuple[str, list[str]]] = []
    if view.has_time:
        dt = float(np.median(np.diff(view.t))) if view.n > 1 else 1.0
        td = max(0, 1 - math.floor(math.log10(dt))) if dt > 0 else 3
        cols.append(("t_s", _column(view.t - view.t[0], min(td, 6))))
    else:
        cols.append(("sample", [str(i) for i in range(view.n)]))
    u = view.units
    if not view.reference_is_constant:
        cols.append((f"reference_{u}", _column(view.reference, d)))
    cols.append((f"error_raw_{u}", _column(view.error_raw, d)))
    if selected is not None:
        name = selected.label.replace(" ", "").replace("#", "_")
        cols.append((f"error_{name}_{u}", _column(selected.error, d)))
    lines = [",".join(c for c, _ in cols)]
    lines += [",".join(row) for row in zip(*(v for _, v in cols))]
    what = f"before and after {selected.label}" if selected is not None else "before calibration"
    ref = "" if not view.reference_is_constant else f", F = {nums.value(view.reference[0])} {u}"
    return Download(
        "residuals.csv", "text/csv", "\n".join(lines) + "\n", f"|B| − F per sample, {what} ({view.n} rows, {u}{ref})"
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
    """W and h in full precision, as text to copy into another program (Python/NumPy and MATLAB read it)."""
    w = np.asarray(mv.cal.matrix, dtype=float)
    h = np.asarray(mv.cal.offset, dtype=float)

    def num(x: float) -> str:
        return repr(float(x))

    rows = ",\n     ".join("[" + ", ".join(num(v) for v in row) + "]" for row in w)
    return (
        f"# seamag {mv.cal.method} calibration ({mv.cal.mode} mode): B_cal = W @ (B_raw - h), units {mv.cal.units}\n"
        f"W = [{rows}]\n"
        f"h = [{', '.join(num(v) for v in h)}]\n"
    )
