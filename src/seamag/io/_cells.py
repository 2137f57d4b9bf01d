"""What a cell means: numbers, ISO 8601 times, missing values, and the block parsers.

A block of complete lines goes first to :func:`numpy.loadtxt` (C), but only after cheap
vectorised checks show the block is *regular*: no quotes, no blank or comment lines, a
consistent field count. Any block that is not regular, or that ``loadtxt`` rejects, is split
and re-read by a small pure-Python reference parser, which is the one place that decides what
a cell means and the one place that writes error messages. So row numbers, column names and
messages are the same whichever parser ran; the fast parser only makes good files quick.

The parser is normally chosen automatically; the private keyword ``_engine`` or the
environment variable ``SEAMAG_CSV_ENGINE`` (``numpy`` or ``python``) forces one, for tests and
benchmarks. (A pyarrow engine existed until 0.2; docs/input_files.md measured no benefit.)
"""

from __future__ import annotations

import io
import itertools
import os
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputDataError, UsageError
from ._arrow import numpy_values, python_handles_signals
from ._columns import _Layout, _quote


def _strip_eol(text: str) -> str:
    if text.endswith("\n"):
        text = text[:-1]
    if text.endswith("\r"):
        text = text[:-1]
    return text


#: Cells that mean "no value" in a used column (compared ignoring case), besides an empty cell:
#: what R, pandas and spreadsheets write. They count as missing like an empty cell, ``nan`` or
#: ``inf``: an error naming the rows, or dropped with ``allow_missing`` (``--drop-missing``).
MISSING_TOKENS = frozenset({"na", "n/a", "nan"})

_DECIMAL_COMMA = re.compile(r"^[+-]?\d*,\d+(?:[eE][+-]?\d+)?$")


def _is_missing(cell: str) -> bool:
    """Whether a stripped cell is empty or one of :data:`MISSING_TOKENS`."""
    return not cell or (len(cell) <= 3 and cell.lower() in MISSING_TOKENS)


def _number(cell: str) -> float:
    """A stripped cell as a number, strictly: ASCII digits only, no ``_`` separators.

    What :func:`numpy.loadtxt` (the fast parser) accepts, so both parsers agree: Python's
    :class:`float` alone would also read ``1_000`` as 1000 and ``٣`` (Arabic-Indic three) as 3.
    Raises ``ValueError`` for anything else.
    """
    if not cell.isascii() or "_" in cell:
        raise ValueError(cell)
    return float(cell)


def _is_float(cell: str) -> bool:
    try:
        _number(cell)
    except ValueError:
        return False
    return True


_TZ = re.compile(r"^(.*\d[T ]?\d\d(?::?\d\d)*(?:[.,]\d+)?)\s*(Z|z|UTC|[+-]\d\d(?::?\d\d)?)$")


def _parse_datetime(cell: str) -> np.datetime64 | None:
    """One ISO 8601 cell as datetime64[ns] (UTC when an offset or Z is given); None if not one.

    >>> _parse_datetime("2024-05-01T12:00:00.5+02:00")
    np.datetime64('2024-05-01T10:00:00.500000000')
    """
    s = cell.strip()
    if _is_missing(s):
        return np.datetime64("NaT", "ns")
    offset = np.timedelta64(0, "m")
    m = _TZ.match(s) if ("T" in s or " " in s) else None
    if m:
        s, tz = m.group(1), m.group(2)
        if tz[0] in "+-":
            hh, mm = tz[1:3], tz[3:].lstrip(":") or "0"
            offset = np.timedelta64(int(hh) * 60 + int(mm), "m") * (1 if tz[0] == "+" else -1)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            value = np.datetime64(s, "ns")
    except (ValueError, TypeError, Warning):
        return None
    return value - offset


def _engine_choice(engine: str | None) -> str:
    """The block parser: ``numpy`` (default, measured fastest in docs/input_files.md) or ``python``."""
    name = (engine or os.environ.get("SEAMAG_CSV_ENGINE") or "auto").strip().lower()
    if name == "auto":
        return "numpy"
    if name == "pyarrow":
        raise UsageError(
            "CSV engine 'pyarrow' was removed in seamag 0.2 (no measured benefit, docs/input_files.md); "
            "use numpy, python or auto"
        )
    if name not in ("numpy", "python"):
        raise UsageError(f"CSV engine {name!r} is unknown; use numpy, python or auto")
    return name


# --------------------------------------------------------------------------------------------
# Parsing one block
# --------------------------------------------------------------------------------------------

_SLOW_LINES = 4096  # below this many lines a rejected block goes straight to the Python parser
_SPLIT_PARTS = 8
_BAD_FIRST = re.compile(rb"[ \t]*(?:#|\r?\n|\r?\Z)")
_BAD_LINE = re.compile(rb"\n[ \t]*(?:#|\r?\n|\r?\Z)")
_ODD_SPACE = (b"\x0b", b"\x0c", b"\x1c", b"\x1d", b"\x1e", b"\x1f")


@dataclass
class _Parsed:
    values: np.ndarray  # (m, q) float64, NaN/inf where missing
    times: np.ndarray | None  # (m,) datetime64[ns], NaT where missing
    rows: np.ndarray  # (m,) int64, 1-based data rows
    lines: np.ndarray  # (m,) int64, 1-based file lines
    n_lines: int  # lines in the block, rows or not


@dataclass
class _LineIndex:
    """Where the lines of a block start and end (``ends``: the line end, or the block end)."""

    a: np.ndarray  # the block's bytes as uint8 (no copy)
    starts: np.ndarray
    ends: np.ndarray

    @property
    def n(self) -> int:
        return int(self.ends.size)


def _line_index(block: bytes, feeds: np.ndarray | None = None) -> _LineIndex:
    """The lines of ``block``; ``feeds``: the offsets of its line feeds, when the reader found them already."""
    a = np.frombuffer(block, np.uint8)
    ends = np.flatnonzero(a == 10) if feeds is None else feeds
    if not block.endswith(b"\n"):
        ends = np.append(ends, a.size)
    starts = np.empty(ends.size, np.int64)
    starts[:1] = 0
    starts[1:] = ends[:-1] + 1
    return _LineIndex(a, starts, ends)


def _parse_block(
    block: bytes, line0: int, row0: int, lay: _Layout, engine: str, ahead: np.ndarray | None = None
) -> _Parsed:
    """Parse a block of complete lines.

    ``line0`` is the file line of the block's first line, ``row0`` the number of data rows
    before it. ``ahead``: the block's numbers as :func:`_arrow_ahead` read them (on the reader's
    thread), every line a row.
    """
    if ahead is not None:
        n = ahead.shape[0]
        return _Parsed(ahead, None, np.arange(row0 + 1, row0 + n + 1), np.arange(line0, line0 + n), n)
    if lay.decimal == "," and b"," in block:
        block = block.replace(b",", b".")  # the delimiter is not a comma (checked when opening)
    if engine != "python":
        idx = _line_index(block)
        n = idx.n
        fast = _fast_numpy(block, idx, lay)
        if fast is not None:
            values, times = fast
            rows = np.arange(row0 + 1, row0 + n + 1)
            return _Parsed(values, times, rows, np.arange(line0, line0 + n), n)
        if n > _SLOW_LINES:
            return _parse_split(block, idx, line0, row0, lay, engine)
    return _parse_python(block, line0, row0, lay)


def _parse_split(block: bytes, idx: _LineIndex, line0: int, row0: int, lay: _Layout, engine: str) -> _Parsed:
    n = idx.n
    step = -(-n // _SPLIT_PARTS)
    cuts = [0, *(idx.ends[step - 1 : n - 1 : step] + 1).tolist(), len(block)]
    parts = []
    for a, b in itertools.pairwise(cuts):
        if a == b:
            continue
        sub = block[a:b]
        p = _parse_block(sub, line0, row0, lay, engine)
        parts.append(p)
        line0 += p.n_lines
        row0 += len(p.rows)
    return _concat(parts, lay)


def _concat(parts: Sequence[_Parsed], lay: _Layout) -> _Parsed:
    if not parts:
        return _empty(lay)
    if len(parts) == 1:
        return parts[0]
    times = None if parts[0].times is None else np.concatenate([p.times for p in parts])
    return _Parsed(
        np.concatenate([p.values for p in parts]),
        times,
        np.concatenate([p.rows for p in parts]),
        np.concatenate([p.lines for p in parts]),
        sum(p.n_lines for p in parts),
    )


def _empty(lay: _Layout) -> _Parsed:
    times = np.empty(0, "datetime64[ns]") if lay.time_kind == "datetime" else None
    e = np.empty(0, np.int64)
    return _Parsed(np.empty((0, len(lay.num_idx))), times, e, e, 0)


def _regular_lines(block: bytes, idx: _LineIndex) -> bool:
    """No blank lines, no comment lines, no bare carriage returns."""
    if b"\r" in block and block.count(b"\r") != block.count(b"\r\n"):
        return False
    first = idx.a[idx.starts]  # an empty line "starts" on its own line end
    if np.any((first == 35) | (first == 10) | (first == 13)):  # '#', empty, "\r\n"
        return False
    if not np.any((first == 32) | (first == 9)):
        return True
    # some lines start with spaces or tabs: are any of those blank or comments?
    end = len(block) - 1 if block.endswith(b"\n") else len(block)
    return _BAD_FIRST.match(block) is None and _BAD_LINE.search(block, 0, end) is None


def _tokens_per_line_ok(tokens: np.ndarray, per_line: int, n: int, starts: np.ndarray, ends: np.ndarray) -> bool:
    """Sorted token positions ``tokens`` hold exactly ``per_line`` tokens inside each line."""
    if tokens.size != n * per_line:
        return False
    if per_line == 0:
        return True
    g = tokens.reshape(n, per_line)
    return bool(np.all(g[:, 0] >= starts) and np.all(g[:, -1] < ends))


def _field_counts_ok(idx: _LineIndex, lay: _Layout) -> bool:
    """Every line has exactly ``lay.k`` fields (block known to hold no quotes)."""
    a, n, starts, ends = idx.a, idx.n, idx.starts, idx.ends
    if lay.delim is None:
        ws = (a == 32) | (a == 9) | (a == 13) | (a == 10)
        begin = np.flatnonzero(~ws[1:] & ws[:-1]) + 1
        if a.size and not ws[0]:
            begin = np.concatenate([[0], begin])
        return _tokens_per_line_ok(begin, lay.k, n, starts, ends)
    tokens = np.flatnonzero(a == ord(lay.delim))
    return _tokens_per_line_ok(tokens, lay.k - 1, n, starts, ends)


def _allow_numpy_tz() -> None:
    # numpy reads "Z" and "+02:00" as UTC offsets, exactly as the reference parser does, but
    # warns that datetime64 has no time zones; that warning alone does not reject a block.
    warnings.filterwarnings("ignore", message="no explicit representation of timezones", category=UserWarning)


def _text(block: bytes) -> io.TextIOWrapper:
    # Measured: loadtxt reads a TextIOWrapper faster than BytesIO with encoding= or StringIO.
    # Undecodable bytes become U+FFFD, as in the reference parser: harmless in unused columns,
    # a rejected cell (and so the reference parser's message) in used ones.
    return io.TextIOWrapper(io.BytesIO(block), encoding="utf-8", errors="replace")


#: Blocks of at least this many lines are parsed by pyarrow's CSV reader when it is installed.
_ARROW_LINES = 2048


def _arrow_numbers(block: bytes, n: int, lay: _Layout, usecols: list[int]) -> np.ndarray | None:
    """Columns ``usecols`` of a regular delimited block as floats, parsed by pyarrow (issue 22); None if it cannot.

    Only for blocks :func:`_fast_numpy` has checked (no quotes, comments, blank lines or bare
    carriage returns). pyarrow reads the same numbers as ``numpy.loadtxt`` (both correctly
    rounded; ``nan``, ``inf``, ``1.``, ``.5``, ``+1``, spaces around a number alike), refuses
    what it refuses (an empty cell, ``1_0``, ``0x10``, ``1d5``, a line with another field count:
    then loadtxt and the reference parser decide, with their messages), and is about three
    times as fast. Without pyarrow: None.
    """
    try:
        import pyarrow as pa
        import pyarrow.csv as pacsv
    except ImportError:
        return None
    python_handles_signals()  # Ctrl-C during the read is Python's, not a cancelled read
    names = [f"c{i}" for i in range(lay.k)]
    used = [names[i] for i in usecols]
    try:
        table = pacsv.read_csv(
            pa.py_buffer(block),
            read_options=pacsv.ReadOptions(column_names=names, use_threads=False, block_size=len(block) + 1),
            parse_options=pacsv.ParseOptions(
                delimiter=lay.delim, quote_char=False, double_quote=False, escape_char=False, ignore_empty_lines=False
            ),
            convert_options=pacsv.ConvertOptions(
                include_columns=used,
                column_types=dict.fromkeys(used, pa.float64()),
                null_values=[],
                strings_can_be_null=False,
                quoted_strings_can_be_null=False,
                check_utf8=False,
            ),
            memory_pool=pa.system_memory_pool(),
        )
    except (pa.ArrowException, ValueError):
        return None
    if table.num_rows != n:
        return None
    return np.column_stack([numpy_values(table.column(c)) for c in used]) if used else np.empty((n, 0))


def _columns_to_read(block: bytes, idx: _LineIndex, lay: _Layout) -> tuple[list[int], bool] | None:
    """The columns a regular block is read by (and whether all of them), or None when it needs the reference parser.

    The cheap vectorised checks (module docstring): no blank, comment or quoted lines, no bare
    carriage returns, the header's field count on every line.
    """
    if not _regular_lines(block, idx):
        return None
    usecols: list[int] = list(lay.num_idx)
    read_all = False  # read every column: loadtxt then checks each line's field count itself
    if lay.delim is None:
        if not block.isascii() or any(c in block for c in _ODD_SPACE):
            return None
        if lay.all_numeric:
            read_all, usecols = True, list(range(lay.k))
        elif not _field_counts_ok(idx, lay):
            return None
    else:
        if b'"' in block:
            return None
        if lay.last_numeric and block.count(lay.delim_bytes) == idx.n * (lay.k - 1):
            # Reading the last column proves each line has >= k fields; with the total count
            # that means exactly k on every line.
            if lay.k - 1 not in usecols:
                usecols.append(lay.k - 1)
        elif not _field_counts_ok(idx, lay):
            return None
    return usecols, read_all


def _used(data: np.ndarray, usecols: list[int], lay: _Layout) -> np.ndarray:
    values = data[:, [usecols.index(i) for i in lay.num_idx]] if usecols != list(lay.num_idx) else data
    return np.ascontiguousarray(values)


def _arrow_ahead(block: bytes, lay: _Layout, engine: str, feeds: np.ndarray | None = None) -> np.ndarray | None:
    """The used numbers of a block that pyarrow alone reads, (n, q); None where any other parser would be needed.

    What :func:`_fast_numpy` reads with pyarrow (``feeds``: as for :func:`_line_index`), run by
    the reader's thread one block ahead of
    the main thread (issue 22): it touches no warnings filter (``warnings.catch_warnings`` is
    process-wide, not per thread), calls no ``loadtxt`` and writes no message. A block it leaves
    (None) is parsed by :func:`_parse_block` on the main thread as before, so every result and
    every error are the same.
    """
    if engine == "python" or lay.delim is None or lay.time_kind == "datetime":
        return None
    if lay.decimal == "," and b"," in block:
        block = block.replace(b",", b".")  # byte for byte: the line feeds stay where they were
    idx = _line_index(block, feeds)
    if idx.n < _ARROW_LINES:
        return None
    cols = _columns_to_read(block, idx, lay)
    if cols is None:
        return None
    data = _arrow_numbers(block, idx.n, lay, cols[0])
    if data is None or data.shape != (idx.n, len(cols[0])):
        return None
    return _used(data, cols[0], lay)


def _fast_numpy(block: bytes, idx: _LineIndex, lay: _Layout) -> tuple[np.ndarray, np.ndarray | None] | None:
    """numpy.loadtxt on a regular block, or None when the block needs the reference parser."""
    n = idx.n
    cols = _columns_to_read(block, idx, lay)
    if cols is None:
        return None
    usecols, read_all = cols
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            _allow_numpy_tz()
            data = _arrow_numbers(block, n, lay, usecols) if lay.delim is not None and n >= _ARROW_LINES else None
            if data is None:
                data = np.loadtxt(
                    _text(block),
                    dtype=np.float64,
                    delimiter=lay.delim,
                    comments=None,
                    usecols=None if read_all else usecols,
                    ndmin=2,
                )
            times = None
            if lay.time_kind == "datetime":
                times = np.loadtxt(
                    _text(block),
                    dtype="datetime64[ns]",
                    delimiter=lay.delim,
                    comments=None,
                    usecols=[lay.roles["t"]],
                    ndmin=1,
                )
    except (ValueError, UnicodeDecodeError, Warning):
        return None
    if data.shape != (n, len(usecols)) or (times is not None and times.shape[0] != n):
        return None
    return _used(data, usecols, lay), times


def _bad_number(lay: _Layout, line_no: int, row: int, idx: int, role: str, cell: str) -> InputDataError:
    what = "a number (seconds)" if role == "t" else "a number"
    hint = "fix or delete the row"
    if _DECIMAL_COMMA.match(cell) and lay.delim != ",":
        hint = "pass decimal , (it looks like a decimal comma)"
    return InputDataError(
        f"{lay.name}: line {line_no} (row {row}), column {lay.header[idx]!r}: cannot read "
        f"{_quote(cell)} as {what}; {hint}",
        setting="decimal" if hint.startswith("pass decimal") else None,
    )


def _parse_python(block: bytes, line0: int, row0: int, lay: _Layout) -> _Parsed:
    """Parse with the reference parser, which defines every cell and writes every parse error."""
    text = block.decode("utf-8", "replace")
    lines = text.split("\n")
    if text.endswith("\n"):
        lines.pop()
    q = len(lay.num_idx)
    values: list[list[float]] = []
    times: list[np.datetime64] = []
    rows: list[int] = []
    line_nos: list[int] = []
    ti = lay.roles.get("t") if lay.time_kind == "datetime" else None
    row = row0
    for i, line in enumerate(lines):
        line_no = line0 + i
        if line.endswith("\r"):
            line = line[:-1]
        st = line.lstrip(" \t")
        if not st or st[0] == "#":
            continue
        row += 1
        fields = lay.split(line)
        if len(fields) != lay.k:
            hint = "fix or delete the line"
            # every number split in two at its decimal comma: twice the fields, all digits
            if lay.delim == "," and len(fields) == 2 * lay.k and all(f.strip().lstrip("+-").isdigit() for f in fields):
                hint = (
                    "pass decimal , and write the file with ';' between the fields "
                    "(decimal commas in a comma-separated file?)"
                )
            raise InputDataError(
                f"{lay.name}: line {line_no} (row {row}): {len(fields)} field{'s' * (len(fields) != 1)}, "
                f"but the header (line {lay.header_line}) has {lay.k} ({lay.describe_delim()}-separated); {hint}",
                setting="decimal" if hint.startswith("pass decimal") else None,
            )
        vals = [0.0] * q
        for j, idx in enumerate(lay.num_idx):
            cell = fields[idx].strip()
            if _is_missing(cell):
                vals[j] = np.nan
                continue
            try:
                vals[j] = _number(cell)
            except ValueError:
                raise _bad_number(lay, line_no, row, idx, lay.num_roles[j], cell) from None
        if ti is not None:
            value = _parse_datetime(fields[ti])
            if value is None:
                raise InputDataError(
                    f"{lay.name}: line {line_no} (row {row}), column {lay.header[ti]!r}: cannot read "
                    f"{_quote(fields[ti].strip())} as an ISO 8601 date-time (e.g. 2024-05-01T12:00:00.25); "
                    f"fix or delete the row"
                )
            times.append(value)
        values.append(vals)
        rows.append(row)
        line_nos.append(line_no)
    arr = np.array(values, dtype=np.float64).reshape(len(values), q)
    tarr = np.array(times, dtype="datetime64[ns]") if ti is not None else None
    return _Parsed(arr, tarr, np.array(rows, np.int64), np.array(line_nos, np.int64), len(lines))


# --------------------------------------------------------------------------------------------
# Missing values and Survey assembly
# --------------------------------------------------------------------------------------------


def _missing(p: _Parsed, lay: _Layout) -> tuple[np.ndarray, np.ndarray]:
    """Per-row missing mask and per-used-column (in ``lay.roles`` order) any-missing flags."""
    bad_num = ~np.isfinite(p.values)
    cols = {r: bad_num[:, j] for j, r in enumerate(lay.num_roles)}
    if p.times is not None:
        cols["t"] = np.isnat(p.times)
    per_col = np.array([cols[r].any() for r in lay.roles])
    mask = np.zeros(len(p.rows), bool)
    for m in cols.values():
        mask |= m
    return mask, per_col


class _MissingLog:
    """Collects rows with empty or non-finite used cells across blocks, for one message."""

    def __init__(self, lay: _Layout) -> None:
        self.lay = lay
        self.rows: list[np.ndarray] = []
        self.lines: list[np.ndarray] = []
        self.cols = np.zeros(len(lay.roles), bool)

    def add(self, p: _Parsed, mask: np.ndarray, per_col: np.ndarray) -> None:
        if mask.any():
            self.rows.append(p.rows[mask])
            self.lines.append(p.lines[mask])
            self.cols |= per_col

    @property
    def count(self) -> int:
        return int(sum(r.size for r in self.rows))

    def error(self) -> InputDataError:
        rows = np.concatenate(self.rows)
        lines = np.concatenate(self.lines)
        shown = 5
        more = ", …" if rows.size > shown else ""
        r = ", ".join(map(str, rows[:shown].tolist())) + more
        ln = ", ".join(map(str, lines[:shown].tolist())) + more
        names = ", ".join(repr(self.lay.col(role)) for role, bad in zip(self.lay.roles, self.cols) if bad)
        if rows.size == 1:
            head = f"row {r} (line {ln}) has an empty or non-finite value in {names}; remove it"
        else:
            head = f"rows {r} (lines {ln}; {rows.size} rows) have empty or non-finite values in {names}; remove them"
        return InputDataError(
            f"{self.lay.name}: {head} or skip such rows (drop_missing; allow_missing=True in read_table)",
            setting="drop_missing",
        )
