"""Writing delimited text: new tables, and input files with columns added.

:func:`write_table` writes named arrays; :func:`append_columns` copies an input line by line
with new cells appended, streamed chunk by chunk. Outputs are atomic (:mod:`._atomic`).
"""

from __future__ import annotations

import contextlib
import itertools
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._startup import fault_point
from ..errors import InputDataError, UsageError
from ._ahead import WriteBehind, WriteNow
from ._arrow import arrow_floats, arrow_ints, arrow_mask, arrow_scalar, arrow_strings
from ._atomic import atomic_write
from ._cells import _Parsed
from ._columns import _check_units, _normalise_delimiter, _quote
from ._outputs import plan_outputs
from ._reading import Survey, _check_chunk_rows, _iter_parsed
from ._source import _Source
from ._targets import target_kind


@dataclass(frozen=True)
class AppendResult:
    """What :func:`append_columns` wrote.

    Attributes
    ----------
    path : pathlib.Path
        The output file.
    n_rows_read : int
        Data rows read from the input (all of them are written).
    dropped_rows : tuple of int
        1-based data rows whose new cells were left empty because a used input cell was
        empty or non-finite (only with ``allow_missing``).
    new_columns : tuple of str
        Names of the appended columns, in order.
    columns : dict of str to str
        Role to input column name, as in :attr:`Survey.columns`.
    sha256 : str
        SHA-256 (hex) of the input file's bytes.
    """

    path: Path
    n_rows_read: int
    dropped_rows: tuple[int, ...]
    new_columns: tuple[str, ...]
    columns: dict[str, str]
    sha256: str


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def _check_float_format(float_format: str | None) -> str | None:
    if float_format is None:
        return None
    try:
        out = float_format % 1.5
    except (TypeError, ValueError):
        raise UsageError(f"float_format {float_format!r} is not a printf format for one number, e.g. '%.6f'") from None
    if not isinstance(out, str) or "\n" in out:
        raise UsageError(f"float_format {float_format!r} is not a printf format for one number, e.g. '%.6f'")
    return float_format


def _format_column(name: str, values: object, n: int | None, float_format: str | None, delim: str) -> list[str]:
    a = np.asarray(values)
    if a.ndim != 1:
        raise UsageError(f"column {name!r}: expected a 1-D array, got shape {a.shape}")
    if n is not None and a.shape[0] != n:
        raise UsageError(f"column {name!r}: {a.shape[0]} values, expected {n}")
    kind = a.dtype.kind
    if kind == "f":
        vals = a.astype(np.float64).tolist()
        return list(map(repr if float_format is None else float_format.__mod__, vals))
    if kind in "iu":
        return list(map(str, a.tolist()))
    if kind == "b":
        return ["true" if v else "false" for v in a.tolist()]
    if kind == "M":
        out = np.datetime_as_string(a).tolist()
        return ["" if s == "NaT" else s for s in out]
    if kind in "USO":
        cells = [v.decode() if isinstance(v, bytes) else str(v) for v in a.tolist()]
        for c in cells:
            if "\n" in c or "\r" in c:
                raise UsageError(f"column {name!r}: text {_quote(c)} holds a line break; remove it")
        if delim == " ":
            if any(not c or any(ch.isspace() for ch in c) for c in cells):
                raise UsageError(
                    f"column {name!r}: empty text or text with spaces cannot be written whitespace-separated"
                )
            return cells
        return [_csv_cell(c, delim) for c in cells]
    raise UsageError(f"column {name!r}: cannot write values of type {a.dtype}")


class _RowTails:
    """Each row's new cells, led by the delimiter (what :func:`_with_tails` appends), in pyarrow.

    :meth:`splice` appends them to a block of lines ended by plain line feeds, in C; :meth:`strings`
    gives them as Python strings for every other case.
    """

    def __init__(self, columns: list, sep: str, pool: object) -> None:
        self.columns, self.sep, self.pool = columns, sep, pool  # one string array per new column

    def __len__(self) -> int:
        return len(self.columns[0])

    def strings(self) -> list[str]:
        import pyarrow.compute as pc

        lead, sep = arrow_scalar(""), arrow_scalar(self.sep)
        rows = pc.binary_join_element_wise(lead, *self.columns, sep, memory_pool=self.pool)
        return rows.to_pylist()

    def splice(self, block: bytes, feeds: np.ndarray | None = None) -> list[memoryview | bytes] | None:
        """``block`` (one data row per line, each ended by a line feed) with each row's tail; None if it is not.

        One join in C: the block is a binary array whose element ``i`` is line ``i`` without its
        line feed, led by the line feed of the line before (the elements tile the block's bytes,
        so the array is the block itself); joined with the new cells by the delimiter, its data
        is the output but for the last line feed. Returned as pieces to write (no copy).
        ``feeds``: the offsets of the block's line feeds, when the reader found them already.
        """
        import pyarrow as pa
        import pyarrow.compute as pc

        n = len(self)
        if len(block) >= 2**31 or not block.endswith(b"\n") or b"\r" in block:
            return None
        ends = np.flatnonzero(np.frombuffer(block, np.uint8) == 10) if feeds is None else feeds
        if ends.size != n:
            return None
        offsets = np.empty(n + 1, np.int32)
        offsets[0] = 0
        offsets[1:] = ends
        lines = pa.Array.from_buffers(pa.binary(), n, [None, pa.py_buffer(offsets), pa.py_buffer(block)])
        cells = [c.view(pa.binary()) for c in self.columns]  # the same buffers, typed as bytes
        sep = arrow_scalar(self.sep.encode())
        out = pc.binary_join_element_wise(lines, *cells, sep, memory_pool=self.pool)
        _, offs, data = out.buffers()
        where = np.frombuffer(offs, np.int32)[out.offset : out.offset + n + 1]
        return [memoryview(data)[int(where[0]) : int(where[-1])], b"\n"]


#: Chunks of at least this many rows format their float cells with pyarrow when it is installed.
_ARROW_ROWS = 2048

# Python's repr and pyarrow's float-to-string cast write the same shortest round-trip digits for
# every float whose magnitude is in [1e-4, 1e10) and that is not a whole number (measured on 2·10⁶
# values over 28 decades; repr switches to an exponent outside that range at other places than
# pyarrow, and writes "1.0" where pyarrow writes "1"): those others are written by repr itself.
_SAME_LOW, _SAME_HIGH = 1e-4, 1e10


def _arrow_formats(columns: Sequence[object], n: int, float_format: str | None) -> bool:
    """Whether :func:`_row_tails` formats ``columns`` (what it would refuse: see there)."""
    if float_format is not None or n < _ARROW_ROWS:
        return False
    arrays = [np.asarray(c) for c in columns]
    if any(a.ndim != 1 or a.shape[0] != n or a.dtype.kind != "f" for a in arrays):
        return False
    try:
        import pyarrow.compute  # noqa: F401 - only whether it is there
    except ImportError:
        return False
    return True


def _row_tails(columns: Sequence[object], n: int, float_format: str | None, sep: str, decimal: str) -> _RowTails | None:
    """The new cells of ``n`` rows, formatted as :func:`_format_column` does, by pyarrow in C (issue 22).

    None (the caller formats them in Python) for a small chunk, a ``float_format``, a column that
    is not 1-D float of length ``n``, or without pyarrow. Thread-safe (:func:`append_columns`
    runs it on its writer's thread): it raises nothing for the columns :func:`_arrow_formats` accepts.
    """
    if not _arrow_formats(columns, n, float_format):
        return None
    import pyarrow as pa

    arrays = [np.asarray(c) for c in columns]
    pool = pa.system_memory_pool()  # malloc's: pyarrow's default reserves a GiB of address space
    return _RowTails([_float_text(a, decimal, pool) for a in arrays], sep, pool)


def _float_text(values: np.ndarray, decimal: str, pool: object):
    """1-D floats as a pyarrow string array of what ``repr`` writes (pyarrow's cast, ``repr`` where they differ)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    a = np.ascontiguousarray(values, dtype=np.float64)
    text = pc.cast(arrow_floats(a), pa.string(), memory_pool=pool)
    m = np.abs(a)
    with np.errstate(invalid="ignore"):
        odd = ~((m >= _SAME_LOW) & (m < _SAME_HIGH)) | (a == np.trunc(a))
    if odd.any():
        mask = arrow_mask(odd)
        other = arrow_strings(list(map(repr, a[odd].tolist())))
        text = pc.replace_with_mask(text, mask, other, memory_pool=pool)
    if decimal == ",":
        text = pc.replace_substring(text, ".", ",", memory_pool=pool)
    return text


def _arrow_lines(
    names: Sequence[str], arrays: Sequence[np.ndarray], float_format: str | None, delim: str, sep: str
) -> list[memoryview] | None:
    """Rows of :func:`write_table`, each ended by a line feed, formatted as :func:`_format_column` does, by pyarrow.

    Floats (without ``float_format``) by :func:`_float_text` and integers by pyarrow's cast, the
    other columns by :func:`_format_column` (so its checks and messages hold); the rows joined in
    C. None (the caller formats them in Python) for fewer than :data:`_ARROW_ROWS` rows (a small
    table does not import pyarrow) or without pyarrow.
    """
    n = arrays[0].shape[0]
    if n < _ARROW_ROWS:
        return None
    try:
        import pyarrow as pa
        import pyarrow.compute as pc
    except ImportError:
        return None
    pool = pa.system_memory_pool()
    texts = []
    for name, a in zip(names, arrays):
        if a.dtype.kind == "f" and float_format is None:
            texts.append(_float_text(a, ".", pool))
        elif a.dtype.kind in "iu":
            texts.append(pc.cast(arrow_ints(a), pa.string(), memory_pool=pool))
        else:
            texts.append(arrow_strings(_format_column(name, a, n, float_format, delim)))
    rows = pc.binary_join_element_wise(*texts, arrow_scalar(sep), memory_pool=pool)
    # each row and its line feed
    rows = pc.binary_join_element_wise(rows, arrow_scalar(""), arrow_scalar("\n"), memory_pool=pool)
    _, offsets, data = rows.buffers()
    where = np.frombuffer(offsets, np.int32)[rows.offset : rows.offset + n + 1]
    return [memoryview(data)[int(where[0]) : int(where[-1])]]


def _csv_cell(c: str, delim: str) -> str:
    if delim in c or '"' in c or c != c.strip():
        return '"' + c.replace('"', '""') + '"'
    return c


def _check_names(names: Sequence[str], delim: str) -> None:
    seen = set()
    for name in names:
        if not isinstance(name, str) or not name.strip():
            raise UsageError(f"column names must be non-empty strings, not {name!r}")
        if name != name.strip() or (delim in name and delim != " ") or any(ch in name for ch in '"\r\n#'):
            raise UsageError(f"column name {name!r} cannot be written: no surrounding spaces, quotes, '#', "
                             f"line breaks or delimiter")  # fmt: skip
        if delim == " " and any(ch.isspace() for ch in name):
            raise UsageError(f"column name {name!r} holds spaces; it cannot be written whitespace-separated")
        if name in seen:
            raise UsageError(f"column {name!r} given twice")
        seen.add(name)


def write_table(
    path: str | os.PathLike,
    columns: Mapping[str, np.ndarray],
    *,
    overwrite: bool = False,
    float_format: str | None = None,
    delimiter: str = ",",
    comments: Sequence[str] = (),
) -> Path:
    r"""Write named 1-D arrays as a delimited text table, atomically.

    Parameters
    ----------
    path : path-like
        Output file; replaced only when ``overwrite`` is true, and only once complete. A name
        ending ``.gz``, ``.bz2`` or ``.xz`` is written compressed; ``"-"`` writes to stdout.
    columns : mapping of str to array_like
        Column name to values, all of one length, in the order to write. Floats, integers,
        booleans, datetime64 (ISO 8601) and text.
    overwrite : bool
        Replace an existing file.
    float_format : str, optional
        printf format for floats, e.g. ``"%.6f"``. Default None: Python's shortest
        round-trip representation, so every float64 reads back bit for bit in any unit
        (nT, µT, gauss, T); NaN is written ``nan``.
    delimiter : str
        ``","`` (default), ``";"``, ``"\t"`` or ``"whitespace"``.
    comments : sequence of str
        Lines written before the header, each prefixed with ``"# "`` unless it starts with
        ``#``.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false.
    UsageError
        Unequal lengths, unwritable names or values, a bad ``float_format``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "out.csv"
    >>> _ = write_table(p, {"t": [0.0, 0.1], "x": [1.0, 2.5e4]})
    >>> print(p.read_text(), end="")
    t,x
    0.0,1.0
    0.1,25000.0
    """
    delim = _normalise_delimiter(delimiter) or ","
    float_format = _check_float_format(float_format)
    if not isinstance(columns, Mapping) or not columns:
        raise UsageError("write_table needs a non-empty mapping of column name to values")
    names = list(columns)
    _check_names(names, delim)
    arrays = [np.asarray(columns[k]) for k in names]
    n = arrays[0].shape[0] if arrays[0].ndim == 1 else None
    for name, a in zip(names, arrays):
        if a.ndim != 1 or a.shape[0] != n:
            raise UsageError(f"column {name!r}: shape {a.shape}; every column must be 1-D of length {n}")
    sep = "\t" if delim == " " else delim  # whitespace output: one tab between fields
    with atomic_write(path, overwrite=overwrite, mode="wb", compress=True) as fh:
        for c in comments:
            c = str(c)
            if "\n" in c or "\r" in c:
                raise UsageError(f"comment {_quote(c)} holds a line break; give one line per comment")
            fh.write(((c if c.startswith("#") else "# " + c) + "\n").encode())
        fh.write((sep.join(names) + "\n").encode())
        parts = [[a[i : i + _TABLE_ROWS] for a in arrays] for i in range(0, n, _TABLE_ROWS)]

        def write_pieces(pieces: list[bytes | memoryview]) -> None:
            for piece in pieces:
                fh.write(piece)

        def write_rows(part: list[np.ndarray]) -> None:
            write_pieces(_table_rows(names, part, float_format, delim, sep))

        if len(parts) < 2 or n < 2 * _ARROW_ROWS:
            for part in parts:
                write_rows(part)
        else:  # issue 22 (convert's writer): every other part formatted and written on a second thread
            with _writer_for(path) as writer:
                try:
                    for k, part in enumerate(parts):
                        if k % 2 == 0:
                            writer.submit(write_rows, part)
                        else:
                            writer.submit(write_pieces, _table_rows(names, part, float_format, delim, sep))
                    writer.finish()
                except BaseException as exc:
                    error = writer.first_error(exc)  # an earlier part's error first, as one thread raised it
                    if error is exc:
                        raise
                    raise error from None
    return Path(path)


def _writer_for(path: str | os.PathLike) -> WriteBehind | WriteNow:
    """The writer's thread for a file; none for stdout or a stream (a write into one may wait for ever)."""
    return WriteBehind() if target_kind(path) == "file" else WriteNow()


#: Rows :func:`write_table` formats at a time.
_TABLE_ROWS = 65536


def _table_rows(
    names: Sequence[str], part: list[np.ndarray], float_format: str | None, delim: str, sep: str
) -> list[bytes | memoryview]:
    """Rows of :func:`write_table`, each ended by a line feed, in pieces to write: by pyarrow, else in Python."""
    fast = _arrow_lines(names, part, float_format, delim, sep)
    if fast is not None:
        return fast
    cells = [_format_column(k, a, None, float_format, delim) for k, a in zip(names, part)]
    return ["".join(sep.join(row) + "\n" for row in zip(*cells)).encode()]


def append_columns(
    src: str | os.PathLike,
    dst: str | os.PathLike,
    compute: Callable[[Survey], Mapping[str, np.ndarray]],
    *,
    columns: Mapping[str, str] | str | None = None,
    delimiter: str | None = None,
    units: str | None = None,
    overwrite: bool = False,
    chunk_rows: int = 25_000,
    allow_missing: bool = False,
    float_format: str | None = None,
    decimal: str = ".",
    _engine: str | None = None,
) -> AppendResult:
    """Copy ``src`` to ``dst`` with new columns computed chunk by chunk, in constant memory.

    Every input line is written unchanged (same bytes, delimiter and line ends); the new
    cells are appended to each data row and the new names to the header line. Comment and
    blank lines are copied as they are. ``dst`` appears only when everything succeeded.

    Parameters
    ----------
    src : path-like
        Input table (read as :func:`read_table` reads it; ``"-"`` for stdin, ``.gz``,
        ``.bz2``, ``.xz`` decompressed).
    dst : path-like
        Output file; must differ from ``src``. ``"-"`` writes to stdout (as it comes: a
        failure part-way leaves what was written); a name ending ``.gz``, ``.bz2`` or ``.xz``
        is written compressed.
    compute : callable
        ``compute(chunk: Survey) -> dict[str, ndarray]``: for each chunk of kept samples,
        the new columns, each 1-D of length ``len(chunk)``, with the same names in the same
        order for every chunk (e.g. ``x_cal, y_cal, z_cal, f_cal`` in the chunk's units).
        Not called for a chunk with no kept samples. Called on the calling thread, in order;
        a regular file is read one chunk ahead and written one behind on two helper threads
        (:mod:`seamag.io._ahead`), so the arrays it returns are copied before they are
        formatted (it may reuse them).
    columns, delimiter, units, allow_missing, decimal
        As for :func:`read_table`. With ``allow_missing``, rows with missing or non-finite
        used cells are still written, with empty new cells (``nan`` in whitespace-separated
        files, where an empty cell cannot be written). With ``decimal=","`` the new cells are
        written with decimal commas too.
    overwrite : bool
        Replace an existing ``dst``.
    chunk_rows : int
        Lines per chunk (memory use grows with this, not with the file).
    float_format : str, optional
        As for :func:`write_table` (default: shortest round-trip representation).

    Returns
    -------
    AppendResult
        Rows read, rows dropped (written with empty new cells), new column names, input
        SHA-256.

    Raises
    ------
    InputDataError
        As :func:`read_table`; also a new column name that is already in the header. Raised
        before ``dst`` is touched: a failed run leaves no output and no temporary file.
    OutputExistsError
        ``dst`` exists and ``overwrite`` is false (checked before reading).
    UsageError
        ``dst`` is ``src``; ``compute`` returned something other than equal-length 1-D columns
        with consistent names.
    """
    declared = _check_units(units)
    chunk_rows = _check_chunk_rows(chunk_rows)
    float_format = _check_float_format(float_format)
    plan_outputs(inputs=[src], outputs=[dst], overwrite=overwrite)  # also refuses dst that is (a link to) src
    with (
        _Source(src, columns, delimiter, _engine, decimal) as source,
        atomic_write(dst, overwrite=overwrite, mode="wb", compress=True) as out,
        contextlib.closing(_iter_parsed(source, chunk_rows, allow_missing, declared, ahead=True)) as parsed,
        _writer_for(dst) as writer,
    ):
        # Three stages per block (issue 22): read and parse on the reader's thread, one block ahead;
        # compute and check here; format and write on the writer's thread, in order, behind.
        lay = source.layout
        sep = ("\t" if b"\t" in source.header_raw else " ") if lay.delim is None else lay.delim
        out.write(b"".join(source.preamble))
        names: tuple[str, ...] | None = None
        pending: list[tuple[list[bytes], _Parsed, np.ndarray, int]] = []
        n_rows = 0
        dropped: list[int] = []
        empty_cell = "nan" if lay.delim is None else ""

        def write_lines(
            lines: list[bytes], p: _Parsed, keep: np.ndarray, base: int, cells: list[list[str]] | _RowTails | None
        ) -> None:
            blank = sep + sep.join([empty_cell] * len(names))
            local = None if len(p.rows) == len(lines) else (p.lines - base).tolist()
            for piece in _with_tails(lines, local, keep, cells, sep, blank):
                out.write(piece)

        def format_and_write(lines: list[bytes], p: _Parsed, keep: np.ndarray, base: int, values: list) -> None:
            write_lines(lines, p, keep, base, _row_tails(values, len(values[0]), None, sep, lay.decimal))

        try:
            line_base = source.data_line0
            for chunk, lines, p, keep in parsed:
                n_rows += chunk.n_rows_read
                dropped.extend(chunk.dropped_rows)
                cells = values = None
                if len(chunk):
                    result = compute(chunk)
                    if not isinstance(result, Mapping) or not result:
                        raise UsageError("compute must return a non-empty dict of column name to 1-D array")
                    got = tuple(result)
                    if names is None:
                        _check_names(got, sep if lay.delim is not None else " ")
                        clash = [c for c in got if c in lay.header]
                        if clash:
                            raise InputDataError(
                                f"{lay.name}: already has a column {clash[0]!r}; rename or remove it before "
                                f"adding one of that name"
                            )
                        names = got
                        body, eol = _split_eol(source.header_raw)
                        writer.submit(out.write, body + (sep + sep.join(names)).encode() + eol)
                        for args in pending:
                            writer.submit(write_lines, *args, None)
                        pending.clear()
                    elif got != names:
                        raise UsageError(f"compute returned columns {list(got)}, expected {list(names)} as before")
                    if _arrow_formats([result[k] for k in names], len(chunk), float_format):
                        values = [np.array(result[k], dtype=np.float64) for k in names]  # a copy: compute may reuse
                    else:
                        cells = [_format_column(k, result[k], len(chunk), float_format, sep) for k in names]
                        if lay.decimal == ",":
                            cells = [[c.replace(".", ",") for c in col] for col in cells]
                if names is None:
                    pending.append((lines, p, keep, line_base))
                elif values is not None:
                    writer.submit(format_and_write, lines, p, keep, line_base, values)
                else:
                    writer.submit(write_lines, lines, p, keep, line_base, cells)
                line_base += len(lines)
                fault_point(f"writing {Path(dst).name}")  # the tests' moment in the middle of this output
            if names is None:
                raise InputDataError(
                    f"{lay.name}: all {n_rows} rows have empty or non-finite values in a used column; "
                    "nothing to compute"
                )
            writer.finish()
        except BaseException as exc:
            error = writer.first_error(exc)
            if error is exc:
                raise
            raise error from None
        sha = source.hasher.hexdigest()
    return AppendResult(
        path=Path(dst),
        n_rows_read=n_rows,
        dropped_rows=tuple(dropped),
        new_columns=names,
        columns={r: lay.header[i] for r, i in lay.roles.items()},
        sha256=sha,
    )


def _with_tails(
    lines: list[bytes],
    local: list[int] | None,
    keep: np.ndarray,
    cells: list[list[str]] | None,
    sep: str,
    blank: str,
) -> list[bytes | memoryview]:
    """The lines with ``sep + cells`` added to each data row (``blank`` for dropped rows), in pieces to write.

    ``local`` holds the index in ``lines`` of each data row, or None when every line is one.
    """
    n = len(keep)
    if isinstance(cells, _RowTails) and local is None and len(cells) == n:
        spliced = cells.splice(getattr(lines, "block", None) or b"".join(lines), getattr(lines, "ends", None))
        if spliced is not None:
            return spliced
    if cells is None:
        tails = [blank] * n
    else:
        made = (
            cells.strings() if isinstance(cells, _RowTails) else list(map(sep.join, zip(itertools.repeat(""), *cells)))
        )
        if len(made) == n:
            tails = made
        else:
            tails = [blank] * n
            for j, tail in zip(np.flatnonzero(keep).tolist(), made):
                tails[j] = tail
    if local is None:
        block = getattr(lines, "block", None) or b"".join(lines)  # a Lines block: as read, not re-joined
        if b"\r" not in block:  # plain "\n" line ends: splice in bulk
            bodies = block.split(b"\n")
            last = bodies.pop()  # b"" when the block ends with a line end
            if last:
                bodies.append(last)
            encoded = "\n".join(tails).encode().split(b"\n")
            return [b"\n".join(map(bytes.__add__, bodies, encoded)) + (b"" if last else b"\n")]
        local = range(len(lines))
    by_line = dict(zip(local, tails))
    buf = []
    for i, raw in enumerate(lines):
        tail = by_line.get(i)
        if tail is None:
            buf.append(raw)
        else:
            body, eol = _split_eol(raw)
            buf.append(body + tail.encode() + eol)
    return [b"".join(buf)]


def _split_eol(raw: bytes) -> tuple[bytes, bytes]:
    if raw.endswith(b"\r\n"):
        return raw[:-2], b"\r\n"
    if raw.endswith(b"\n"):
        return raw[:-1], b"\n"
    return raw, b""
