"""Reading a delimited text file into :class:`Survey` objects: whole, or chunk by chunk.

One header line, optional ``#`` comment lines before it, then one sample per line
(``docs/input_files.md``). :func:`read_table` reads the file in 8 MiB blocks; :func:`iter_chunks`
yields chunks of lines in constant memory. Both give the same values, row numbers and messages.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputDataError, UsageError
from ._ahead import ReadAhead
from ._cells import _arrow_ahead, _missing, _MissingLog, _parse_block, _Parsed
from ._columns import _GROUPS, _check_units, _describe, _Layout, _resolve_units
from ._source import _Source

_BLOCK_BYTES = 8 << 20  # read_table: bytes per block
#: Memory per sample of a whole-file read and a calibration of it (bytes; docs/robustness.md:
#: ≈ 0.6 KB per sample for seamag.calibrate), for :func:`default_max_samples`.
_BYTES_PER_SAMPLE = 600


def default_max_samples() -> int:
    """Most samples :func:`read_table` reads by default: half this machine's memory at 0.6 KB each.

    A compressed file says nothing of its size until it is read (a 2.5 MB ``.gz`` can expand to
    1 GB), so the whole-file reader stops at this many rows instead of filling memory. 8 GiB of
    memory where the system does not say (about 7 million samples).
    """
    try:
        memory = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        memory = 16 * 2**30
    return max(1, int(0.5 * memory / _BYTES_PER_SAMPLE))


_log = logging.getLogger("seamag")

# --------------------------------------------------------------------------------------------
# Public data types
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Survey:
    r"""Samples read from one delimited text file (or one chunk of it).

    Attributes
    ----------
    path : pathlib.Path
        The file read (``Path("-")`` for stdin).
    b : ndarray, shape (n, 3), float64
        Magnetometer vector (x, y, z columns) in :attr:`units`, as written in the file; no
        conversion.
    t_s : ndarray, shape (n,), float64, or None
        Time in seconds since the first kept sample of the file (so ``t_s[0] == 0`` for
        :func:`read_table`; chunks from :func:`iter_chunks` share the file's origin). Given for
        numeric-second and ISO 8601 time columns alike; None without a time column.
    time : ndarray, shape (n,), datetime64[ns], or None
        Absolute time (UTC where the file gave an offset or ``Z``, else as written) when the
        time column held ISO 8601 date-times; None for numeric times or no time column.
    attitude : ndarray, shape (n, 3), float64, or None
        Roll, pitch, heading in degrees, as written; None unless all three columns exist.
    position : ndarray, shape (n, 3), float64, or None
        Latitude (degrees north), longitude (degrees east), depth (metres, positive down);
        None unless all three columns exist.
    columns : dict of str to str
        Role (``t``, ``x``, ``y``, ``z``, ``roll``, ``pitch``, ``heading``, ``lat``, ``lon``,
        ``depth``) to column name as written in the header, for the roles found.
    header : list of str
        All column names of the header, in file order (surrounding spaces stripped).
    units : str
        Unit of :attr:`b`, canonical (``"nT"``, ``"uT"``, ``"gauss"``, ``"mG"``, ``"counts"``...;
        see ``seamag._units``): the one the caller declared, else the one written in the
        x/y/z column names (``mag_x (µT)``), else ``"nT"``.
    n_rows_read : int
        Data rows read (blank and comment lines are not rows), kept or dropped.
    dropped_rows : tuple of int
        1-based data row numbers dropped for empty or non-finite values (only with
        ``allow_missing``); data row 1 is the first line after the header.
    comments : list of str
        ``#`` comment lines found before the header, verbatim without the line end.
    row_numbers : ndarray, shape (n,), int64
        1-based data row number of each kept sample.
    sha256 : str or None
        SHA-256 (hex) of the file's bytes; None for chunks from :func:`iter_chunks` (the
        digest is only known at the end: see :class:`AppendResult`).
    line_numbers : ndarray, shape (n,), int64
        1-based line number in the file of each kept sample.
    delimiter : str
        ``","``, ``"\t"``, ``";"`` (or another single character given by the caller), or
        ``" "`` for runs of whitespace.
    column_units : dict of str to str
        Role to the unit written in its column name (``"nT"`` for ``mag_x_nT``), as written,
        for the roles whose names carry one. Nothing is converted; the x/y/z units decide
        :attr:`units` when the caller declared none.
    units_source : str
        Where :attr:`units` came from: ``"option"`` (declared by the caller), ``"columns"``
        (the x/y/z column names) or ``"default"`` (neither: nT).
    t_origin : float, numpy.datetime64 or None
        The time column's value at ``t_s == 0`` (the first kept sample), as written: a number
        for numeric time columns (so ``t_s + t_origin`` are the column's values, which
        ``--windows`` uses), a date-time for ISO 8601 ones; None without a time column.
    """

    path: Path
    b: np.ndarray
    t_s: np.ndarray | None
    time: np.ndarray | None
    attitude: np.ndarray | None
    position: np.ndarray | None
    columns: dict[str, str]
    header: list[str]
    units: str
    n_rows_read: int
    dropped_rows: tuple[int, ...]
    comments: list[str]
    row_numbers: np.ndarray
    sha256: str | None = None
    line_numbers: np.ndarray | None = None
    delimiter: str = ","
    column_units: dict[str, str] | None = None
    units_source: str = "default"
    t_origin: float | np.datetime64 | None = None

    def __len__(self) -> int:
        return int(self.b.shape[0])

    @property
    def n(self) -> int:
        """Number of kept samples."""
        return len(self)

    def __repr__(self) -> str:
        kinds = [k for k in ("t_s", "time", "attitude", "position") if getattr(self, k) is not None]
        return (
            f"Survey({str(self.path)!r}, n={len(self)}, units={self.units!r}, columns={self.columns}, "
            f"n_rows_read={self.n_rows_read}, dropped={len(self.dropped_rows)}, has={kinds})"
        )


def _survey(
    lay: _Layout,
    parts: Sequence[_Parsed],
    keeps: Sequence[np.ndarray | None],
    n_rows_read: int,
    dropped: tuple[int, ...],
    units: tuple[str, str],
    comments: list[str],
    sha256: str | None,
    t_ref: float | np.datetime64 | None,
) -> Survey:
    """Build the Survey straight from the parsed blocks (``keeps``: row masks, None = all)."""
    col = {r: j for j, r in enumerate(lay.num_roles)}

    def gather(get: Callable[[_Parsed], np.ndarray]) -> np.ndarray:
        pieces = [get(p) if k is None else get(p)[k] for p, k in zip(parts, keeps)]
        return np.ascontiguousarray(pieces[0]) if len(pieces) == 1 else np.concatenate(pieces)

    def take(roles: Sequence[str]) -> np.ndarray | None:
        if not all(r in col for r in roles):
            return None
        j = [col[r] for r in roles]
        if j == list(range(j[0], j[0] + len(j))):
            return gather(lambda p: p.values[:, j[0] : j[0] + len(j)])
        return gather(lambda p: p.values[:, j])

    t_s = time = None
    if lay.time_kind == "numeric":
        t_s = gather(lambda p: p.values[:, col["t"]]) - (t_ref if t_ref is not None else 0.0)
    elif lay.time_kind == "datetime":
        time = gather(lambda p: p.times)
        if t_ref is not None:
            t_s = (time - t_ref).astype("timedelta64[ns]").astype(np.float64) / 1e9
        else:
            t_s = np.empty(0)
    return Survey(
        path=lay.path,
        b=take(("x", "y", "z")),
        t_s=t_s,
        time=time,
        attitude=take(_GROUPS["attitude"]),
        position=take(_GROUPS["position"]),
        columns={r: lay.header[i] for r, i in lay.roles.items()},
        header=list(lay.header),
        units=units[0],
        units_source=units[1],
        n_rows_read=n_rows_read,
        dropped_rows=dropped,
        comments=list(comments),
        row_numbers=gather(lambda p: p.rows),
        sha256=sha256,
        t_origin=t_ref if t_s is not None else None,
        line_numbers=gather(lambda p: p.lines),
        delimiter=lay.delimiter,
        column_units=dict(lay.column_units),
    )


def _first_time(lay: _Layout, p: _Parsed, keep: np.ndarray | None) -> float | np.datetime64 | None:
    if lay.time_kind is None or len(p.rows) == 0 or (keep is not None and not keep.any()):
        return None
    i = 0 if keep is None else int(np.argmax(keep))
    if lay.time_kind == "datetime":
        return p.times[i]
    return float(p.values[i, lay.num_roles.index("t")])


def _header_only(lay: _Layout) -> InputDataError:
    return InputDataError(
        f"{lay.name}: line {lay.header_line}: header only, no data rows after it; give a file with data"
    )


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


def read_table(
    path: str | os.PathLike,
    *,
    columns: Mapping[str, str] | str | None = None,
    delimiter: str | None = None,
    units: str | None = None,
    allow_missing: bool = False,
    decimal: str = ".",
    max_samples: int | None = None,
    _engine: str | None = None,
) -> Survey:
    r"""Read a delimited text file with one header line into a :class:`Survey`.

    Parameters
    ----------
    path : path-like
        The file, or ``"-"`` for stdin; gzip, bzip2 and xz files (``.gz``, ``.bz2``, ``.xz``)
        are decompressed on the fly (recognised by their first bytes). UTF-8 (a byte-order
        mark is allowed); ``#`` comment lines and blank lines may precede the header and are
        skipped (comments are kept in :attr:`Survey.comments`); blank and ``#`` lines among
        the data are skipped too.
    columns : dict or str, optional
        Role to column name, overriding the header matching for those roles: a dict
        ``{"x": "Bx", ...}`` or the ``--columns`` text ``"x=Bx,y=By,z=Bz,t=time"``. ``x``,
        ``y``, ``z`` (and the attitude and position triples) are named all together or not
        at all; roles not named are still matched from the header.
    delimiter : str, optional
        One character (``","``, ``";"``, ``"\t"``, ``"|"``...) or ``"whitespace"`` (also
        ``" "``) for runs of spaces and tabs. Default: detected from the header line
        (comma, tab, semicolon, else whitespace).
    units : str, optional
        Unit of the magnetometer columns (``"nT"``, ``"uT"``/``"µT"``, ``"gauss"``, ``"mG"``,
        ``"counts"``...), stored canonical in :attr:`Survey.units`; nothing is converted.
        Default: the unit written in the x/y/z column names (``mag_x (µT)``, ``Bx_gauss``),
        else ``"nT"``.
    allow_missing : bool
        Drop rows with a missing or non-finite cell in a used column and list them in
        :attr:`Survey.dropped_rows`, instead of raising. Missing: an empty cell or ``NA``,
        ``N/A``, ``NaN`` (any case); non-finite: ``inf``, ``-inf``.
    decimal : {".", ","}
        Decimal mark of the numbers. ``","`` reads ``1,5`` as 1.5 (the delimiter must then be
        another character, e.g. ``;``). Without it, a decimal comma is refused with that hint.
    max_samples : int, optional
        Most data rows to read; more is an :class:`InputDataError` (the file is not read on).
        Default :func:`default_max_samples` (half this machine's memory at 0.6 KB per sample),
        so a compressed file that expands without bound cannot fill memory. Streaming readers
        (:func:`iter_chunks`, ``seamag apply``) have no such limit: their memory is one chunk.

    Returns
    -------
    Survey
        ``b`` in ``units``; ``t_s`` in seconds from the first kept sample; attitude in
        degrees; position in degrees and metres.

    Raises
    ------
    InputDataError
        Empty file, header only, no x/y/z columns, a line with the wrong number of fields,
        text in a used numeric column, empty or non-finite used cells (without
        ``allow_missing``), no row left, x/y/z column names that name different units. The
        message names the file, line, row and column.
    UsageError
        A bad ``columns``, ``delimiter`` or ``decimal`` value (``decimal=","`` in a
        comma-separated file), a named column missing from the file, the file missing or
        unreadable, ``units`` that contradicts a unit in a column name.

    Notes
    -----
    Column roles are matched case-insensitively, ignoring spaces, ``_``, ``-`` and ``.``, and
    a unit suffix (``_nT``, ``_gauss``, ``(nT)``, ``[uT]``, ``_deg``, ``_m``, ``_s``): time
    ``t``, ``time``, ``t_s``, ``timestamp``, ``datetime``; vector ``x,y,z``, ``bx,by,bz``,
    ``b_x,…``, ``mag_x,…``, ``mx,…``, ``hx,…``; attitude ``roll``, ``pitch``, ``heading``
    (``yaw``, ``hdg``); position ``lat``/``latitude``, ``lon``/``longitude``, ``depth``.
    A unit that contradicts the role (``t_ms``, ``roll_rad``, ``x_m``) rules the column out.
    The time column holds seconds or ISO 8601 date-times (``2024-05-01T12:00:00.25``,
    optionally with ``Z`` or ``+02:00``), decided from the first data row. Numbers are read
    like Python's :class:`float`; double-quoted fields are allowed (not spanning lines).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "log.csv"
    >>> _ = p.write_text("# dive 3\ntime,Bx (nT),By (nT),Bz (nT)\n0.0,1,2,3\n0.5,4,5,6\n")
    >>> s = read_table(p)
    >>> s.b.tolist(), s.t_s.tolist(), s.columns["x"], s.comments
    ([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], [0.0, 0.5], 'Bx (nT)', ['# dive 3'])
    """
    declared = _check_units(units)
    limit = default_max_samples() if max_samples is None else _check_chunk_rows(max_samples, "max_samples")
    with _Source(path, columns, delimiter, _engine, decimal) as src:
        lay = src.layout
        units = _resolve_units(lay, declared)
        _log.info("%s", _describe(lay, units))
        parts: list[_Parsed] = []
        line0, row0 = src.data_line0, 0
        for block in src.byte_blocks(_BLOCK_BYTES):
            p = _parse_block(block, line0, row0, lay, src.engine)
            parts.append(p)
            line0 += p.n_lines
            row0 += len(p.rows)
            if row0 > limit:  # checked per 8 MiB block: memory stays within one block of the limit
                packed = f" ({src.fh.packed}-compressed)" if src.fh.packed else ""
                why = "half this machine's memory at 0.6 KB per sample" if max_samples is None else "as given"
                raise InputDataError(
                    f"{lay.name}{packed}: more than {limit} samples (line {line0 - 1} read); the whole-file "
                    f"reader stops there (max_samples: {why}) — calibrate on a part of it (windows, or a "
                    "shorter file), or give a larger max_samples",
                    setting=("max_samples", "windows"),
                )
        sha = src.hasher.hexdigest()
    n_rows = sum(len(p.rows) for p in parts)
    if n_rows == 0:
        raise _header_only(lay)
    log = _MissingLog(lay)
    keeps: list[np.ndarray | None] = []
    for p in parts:
        mask, per_col = _missing(p, lay)
        log.add(p, mask, per_col)
        keeps.append(~mask if mask.any() else None)
    if log.count and not allow_missing:
        raise log.error()
    if log.count == n_rows:
        raise InputDataError(
            f"{lay.name}: all {n_rows} rows have empty or non-finite values in a used column; nothing left to read"
        )
    t_ref = None
    for p, k in zip(parts, keeps):
        t_ref = _first_time(lay, p, k)
        if t_ref is not None:
            break
    dropped = tuple(int(r) for rows in log.rows for r in rows)
    return _survey(lay, parts, keeps, n_rows, dropped, units, src.comments, sha, t_ref)


def _iter_parsed(
    src: _Source, chunk_rows: int, allow_missing: bool, declared: str | None, *, ahead: bool = False
) -> Iterator[tuple[Survey, list[bytes], _Parsed, np.ndarray]]:
    """The chunks of ``src`` with their lines, parsed blocks and kept rows.

    ``ahead``: a regular file's blocks are read, hashed and (where pyarrow alone reads them) parsed
    by a thread of their own one block ahead (:class:`._ahead.ReadAhead`; a pipe or stdin, which may
    wait for ever, is read here); close the generator to stop it.
    """
    lay = src.layout
    units = _resolve_units(lay, declared)
    _log.info("%s", _describe(lay, units))
    with contextlib.ExitStack() as stack:
        blocks: Iterator[tuple[bytes, list[bytes], np.ndarray | None]]
        if ahead and src.fh.regular:
            engine = src.engine
            read = ((b, ls, _arrow_ahead(b, lay, engine, ls.ends)) for b, ls in src.line_blocks(chunk_rows))
            blocks = stack.enter_context(ReadAhead(read))
        else:
            blocks = ((b, lines, None) for b, lines in src.line_blocks(chunk_rows))
        yield from _chunks(src, blocks, allow_missing, units)


def _chunks(
    src: _Source, blocks: Iterator[tuple[bytes, list[bytes], np.ndarray | None]], allow_missing: bool, units: str
) -> Iterator[tuple[Survey, list[bytes], _Parsed, np.ndarray]]:
    lay = src.layout
    line0, row0 = src.data_line0, 0
    log = _MissingLog(lay)
    t_ref = None
    for block, lines, numbers in blocks:
        p = _parse_block(block, line0, row0, lay, src.engine, numbers)
        line0 += len(lines)
        row0 += len(p.rows)
        mask, per_col = _missing(p, lay)
        log.add(p, mask, per_col)
        if log.count and not allow_missing:
            continue  # keep scanning so the message counts every bad row, then raise
        keep = ~mask
        if t_ref is None:
            t_ref = _first_time(lay, p, keep)
        dropped = tuple(p.rows[mask].tolist())
        kept = None if not mask.any() else keep
        survey = _survey(lay, [p], [kept], len(p.rows), dropped, units, src.comments, None, t_ref)
        yield survey, lines, p, keep
    if row0 == 0:
        raise _header_only(lay)
    if log.count and not allow_missing:
        raise log.error()


def _check_chunk_rows(chunk_rows: int, name: str = "chunk_rows") -> int:
    if isinstance(chunk_rows, bool) or not isinstance(chunk_rows, (int, np.integer)) or chunk_rows < 1:
        raise UsageError(f"{name} must be a positive integer, not {chunk_rows!r}")
    return int(chunk_rows)


def iter_chunks(
    path: str | os.PathLike,
    *,
    chunk_rows: int = 25_000,
    columns: Mapping[str, str] | str | None = None,
    delimiter: str | None = None,
    units: str | None = None,
    allow_missing: bool = False,
    decimal: str = ".",
    _engine: str | None = None,
) -> Iterator[Survey]:
    """Read a delimited text file as a sequence of :class:`Survey` chunks, in constant memory.

    Parameters
    ----------
    path, columns, delimiter, units, allow_missing, decimal
        As for :func:`read_table`.
    chunk_rows : int
        At most this many lines (data rows) per chunk.

    Yields
    ------
    Survey
        One chunk. ``row_numbers``, ``line_numbers`` and ``dropped_rows`` are numbered over
        the whole file; ``t_s`` counts from the first kept sample of the file; ``sha256`` is
        None. A chunk may hold no samples when every row in it was dropped.

    Raises
    ------
    InputDataError, UsageError
        As :func:`read_table`, with the same messages. Without ``allow_missing``, empty or
        non-finite cells stop the iteration: no further chunk is yielded, the rest of the
        file is scanned and the error names every such row, like :func:`read_table`.
    """
    declared = _check_units(units)
    chunk_rows = _check_chunk_rows(chunk_rows)
    with _Source(path, columns, delimiter, _engine, decimal) as src:
        for survey, *_ in _iter_parsed(src, chunk_rows, allow_missing, declared):
            yield survey
