"""Time windows to include in or exclude from a calibration, read from a file.

Format: delimited text with a header ``start,end`` and an optional ``action``
column (``include`` or ``exclude``; default ``exclude``), times in the unit of
the data's time column (seconds since the first sample when the file has
absolute timestamps). ``#`` starts a comment line. Example::

    # start, end, action
    start,end,action
    0,120,exclude        # descent
    3400,3600,exclude    # thruster test

When any ``include`` window is given, only samples inside an include window are
kept; ``exclude`` windows are then removed from those.

This is the one reader of ``start,end`` files: ``calibrate --windows`` and the segmented
ellipsoid's ``segments=`` file both use it (the segments ignore ``action``).
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputDataError, UsageError

__all__ = ["TimeWindow", "read_windows", "window_mask"]


@dataclass(frozen=True)
class TimeWindow:
    """One window ``start ≤ t < end`` (time-column units) with its action."""

    start: float
    end: float
    action: str = "exclude"


def read_windows(path: str | os.PathLike) -> list[TimeWindow]:
    """Read a windows file (see the module notes).

    Parameters
    ----------
    path : path-like
        The windows file (UTF-8 text).

    Returns
    -------
    list of TimeWindow
        In file order.

    Raises
    ------
    UsageError
        The file does not exist or is a folder.
    InputDataError
        An unreadable file, missing columns, unreadable numbers, ``end <= start``,
        unknown action — naming the line.
    """
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            lines = [(i + 1, ln) for i, ln in enumerate(fh) if ln.strip() and not ln.lstrip().startswith("#")]
    except FileNotFoundError:
        raise UsageError(f"{path}: no such windows file; check the path") from None
    except IsADirectoryError:
        raise UsageError(f"{path}: is a folder; name a windows file (start,end[,action])") from None
    except UnicodeDecodeError:
        raise InputDataError(
            f"{path}: the windows file is not UTF-8 text; expected 'start,end[,action]' lines"
        ) from None
    except OSError as exc:
        raise InputDataError(f"{path}: cannot read the windows file ({exc.strerror})") from None
    if not lines:
        raise InputDataError(f"{path}: the windows file is empty; expected a header 'start,end[,action]'")
    rows = list(csv.reader([ln.split("#", 1)[0] for _, ln in lines], skipinitialspace=True))
    header = [h.strip().lower() for h in rows[0]]
    if "start" not in header or "end" not in header:
        raise InputDataError(f"{path}: line {lines[0][0]}: header must name 'start' and 'end' (found {rows[0]})")
    i_s, i_e = header.index("start"), header.index("end")
    i_a = header.index("action") if "action" in header else None
    out = []
    for (lineno, _), row in zip(lines[1:], rows[1:]):
        try:
            start, end = float(row[i_s]), float(row[i_e])
        except (ValueError, IndexError):
            raise InputDataError(f"{path}: line {lineno}: cannot read start/end as numbers ({row})") from None
        action = (row[i_a].strip().lower() if i_a is not None and i_a < len(row) else "") or "exclude"
        if action not in ("include", "exclude"):
            raise InputDataError(f"{path}: line {lineno}: action must be 'include' or 'exclude', not {action!r}")
        if not end > start:
            raise InputDataError(f"{path}: line {lineno}: end ({end}) must be after start ({start})")
        out.append(TimeWindow(start, end, action))
    if not out:
        raise InputDataError(f"{path}: no windows after the header")
    return out


def window_mask(t: ArrayLike, windows: list[TimeWindow]) -> NDArray[np.bool_]:
    """Samples kept by ``windows`` at times ``t`` (time-column units)."""
    t = np.asarray(t, dtype=float)
    inc = [w for w in windows if w.action == "include"]
    keep = np.zeros(t.shape, bool) if inc else np.ones(t.shape, bool)
    for w in inc:
        keep |= (t >= w.start) & (t < w.end)
    for w in windows:
        if w.action == "exclude":
            keep &= ~((t >= w.start) & (t < w.end))
    return keep
