"""Opening an input: a file, a compressed file or stdin, read in bounded blocks of lines.

The preamble (``#`` comment and blank lines), the header and the first data rows are read
here, and the data then come out in blocks of complete lines. Every line is cut at
``_MAX_LINE_BYTES`` and reading stops at the first NUL byte, so memory stays bounded whatever
the file holds (a NUL-padded tail after a power loss, a file with no line ends).

gzip, bzip2 and xz files are decompressed on the fly, recognised by their first bytes (not by
their name); ``"-"`` reads stdin. Nothing seeks, so a pipe works as well as a file. The SHA-256
is of the bytes as stored (the compressed bytes of a ``.gz``), what ``sha256sum`` prints.
"""

from __future__ import annotations

import bz2
import contextlib
import functools
import gzip
import hashlib
import io
import itertools
import lzma
import os
import re
import stat
import sys
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO

import numpy as np

from ..errors import InputDataError, UsageError
from ._cells import _engine_choice, _is_float, _is_missing, _parse_datetime, _strip_eol
from ._columns import (
    _detect_delimiter,
    _Layout,
    _normalise_columns,
    _normalise_decimal,
    _normalise_delimiter,
    resolve_roles,
)

# --------------------------------------------------------------------------------------------
# Opening a file: preamble, header, layout
# --------------------------------------------------------------------------------------------


#: Longest line the readers accept (bytes). Longer is not a table row: a NUL-padded tail, a
#: file with no line ends. Reading stops there, so memory stays bounded whatever the file.
_MAX_LINE_BYTES = 1 << 20
_READ_BYTES = 1 << 20  # line_blocks reads the file in pieces of this size


#: First bytes of the compressed formats read transparently, and how to open each.
_MAGIC = (
    (b"\x1f\x8b", "gzip", lambda fh: gzip.GzipFile(fileobj=fh, mode="rb")),
    (b"BZh", "bzip2", lambda fh: bz2.BZ2File(fh, mode="rb")),
    (b"\xfd7zXZ\x00", "xz", lambda fh: lzma.LZMAFile(fh, mode="rb")),
)
_UNPACK = {"gzip": "zcat", "bzip2": "bzcat", "xz": "xzcat"}
_READ_ERRORS = (EOFError, zlib.error, lzma.LZMAError, OSError)


class Lines(Sequence):
    """The lines of a block (each with its line end), split only when first indexed or iterated.

    ``len`` is known without splitting; :attr:`block` is the lines joined, as read, and
    :attr:`ends` the offsets of its line feeds in it (found once, by the reader).
    """

    __slots__ = ("block", "ends", "_n", "_lines")

    def __init__(self, block: bytes, n: int, ends: np.ndarray | None = None) -> None:
        self.block, self._n, self._lines = block, n, None
        self.ends = ends

    def __len__(self) -> int:
        return self._n

    def _split(self) -> list[bytes]:
        if self._lines is None:
            parts = self.block.split(b"\n")
            last = parts.pop()
            self._lines = [p + b"\n" for p in parts] + ([last] if last else [])
        return self._lines

    def __getitem__(self, i):
        return self._split()[i]

    def __iter__(self) -> Iterator[bytes]:
        return iter(self._split())


class _Hashing(io.RawIOBase):
    """A raw binary stream that feeds every byte read to a hash (of the bytes as stored)."""

    def __init__(self, raw: IO[bytes], hasher: hashlib._Hash, owned: bool) -> None:
        self._raw, self._hasher, self._owned = raw, hasher, owned

    def readable(self) -> bool:  # noqa: D102 - io's own method
        return True

    def readinto(self, b) -> int:  # noqa: D102 - io's own method
        n = self._raw.readinto(b)
        if n:
            self._hasher.update(memoryview(b)[:n])
        return n

    def close(self) -> None:  # noqa: D102 - io's own method
        if self._owned and not self.closed:
            self._raw.close()
        super().close()


class _Stream:
    """The decompressed input with a push-back buffer (so the header probe needs no seek)."""

    def __init__(self, fh: IO[bytes], name: str, packed: str | None, base: IO[bytes] | None = None) -> None:
        self.fh, self.name, self.packed = fh, name, packed
        self.base = fh if base is None else base  # the file under a decompressor (which leaves it open)
        self.pending = b""
        self.fd: int | None = None  # a regular file's descriptor, watched for changes (see ``unchanged``)
        self.stat0: os.stat_result | None = None

    def watch(self, fd: int) -> None:
        """Remember a regular file's size and modification time, to compare at the end."""
        with contextlib.suppress(OSError):
            st = os.fstat(fd)
            if stat.S_ISREG(st.st_mode):
                self.fd, self.stat0 = fd, st

    @property
    def regular(self) -> bool:
        """Whether the input is a regular file (read to its end without waiting on a writer)."""
        return self.stat0 is not None

    def unchanged(self) -> None:
        """Refuse a file whose size or modification time changed while it was read (exit 3).

        Called at the end of the data: a file truncated, rewritten or appended to during the
        read (a logger still writing, a copy in progress) would otherwise give part of its rows
        as if they were all. Checked with ``fstat`` on the open file, so a file replaced by a
        rename (a new inode, the old one read whole) is not a change of what was read.
        """
        if self.fd is None or self.stat0 is None:
            return
        try:
            st = os.fstat(self.fd)
        except OSError:
            return
        a, b = self.stat0, st
        if (a.st_size, a.st_mtime_ns) != (b.st_size, b.st_mtime_ns):
            raise InputDataError(
                f"{self.name}: the file changed while it was read (size {a.st_size} → {b.st_size} bytes, "
                f"modified again); read it once it is complete (is a logger or a copy still writing it?)"
            )

    def _error(self, exc: Exception) -> InputDataError:
        if self.packed is None:
            return InputDataError(f"{self.name}: cannot be read ({exc}); check the file")
        return InputDataError(
            f"{self.name}: the {self.packed} data are damaged or cut short ({exc}); "
            f"keep what {_UNPACK[self.packed]} recovers ({_UNPACK[self.packed]} {self.name} > fixed.csv)"
        )

    def _call(self, fn: Callable[[int], bytes], n: int) -> bytes:
        try:
            return fn(n)
        except _READ_ERRORS as exc:
            raise self._error(exc) from None

    def lines(self, limit: int) -> Iterator[bytes]:
        """Lines of at most ``limit`` bytes: the pushed-back ones, then straight from the stream."""
        while self.pending:
            yield self.readline(limit)
        try:
            yield from iter(functools.partial(self.fh.readline, limit), b"")  # no Python call per line
        except _READ_ERRORS as exc:
            raise self._error(exc) from None

    def readline(self, limit: int) -> bytes:
        if not self.pending:
            return self._call(self.fh.readline, limit)
        end = self.pending.find(b"\n", 0, limit)
        if end >= 0 or len(self.pending) >= limit:
            cut = end + 1 if end >= 0 else limit
            out, self.pending = self.pending[:cut], self.pending[cut:]
            return out
        out, self.pending = self.pending, b""
        return out + self._call(self.fh.readline, limit - len(out))

    def read(self, size: int) -> bytes:
        if not self.pending:
            return self._call(self.fh.read, size)
        out, self.pending = self.pending[:size], self.pending[size:]
        return out

    def unread(self, data: bytes) -> None:
        self.pending = data + self.pending

    def close(self) -> None:
        try:
            self.fh.close()
        finally:
            self.base.close()


def _open(path: str | os.PathLike, name: str, hasher: hashlib._Hash) -> _Stream:
    """Open ``path`` (``"-"``: stdin), decompressing gzip, bzip2 or xz by their first bytes."""
    if os.fspath(path) == "-":
        raw, owned = sys.stdin.buffer, False
    else:
        try:
            raw, owned = open(path, "rb", buffering=0), True  # noqa: SIM115 - closed by _Stream.close
        except FileNotFoundError:
            raise UsageError(f"{name}: no such file; check the input path") from None
        except IsADirectoryError:
            raise UsageError(f"{name}: is a folder; name a data file") from None
        except PermissionError:
            raise UsageError(f"{name}: not readable (permission denied)") from None
    buffered = io.BufferedReader(_Hashing(raw, hasher, owned), buffer_size=1 << 16)
    try:
        head = buffered.peek(8)[:8]
    except OSError as exc:
        buffered.close()
        raise UsageError(f"{name}: cannot be read ({exc.strerror or exc})") from None
    stream = next(
        (
            _Stream(opener(buffered), name, packed, base=buffered)
            for magic, packed, opener in _MAGIC
            if head.startswith(magic)
        ),
        None,
    ) or _Stream(buffered, name, None)
    if owned:
        stream.watch(raw.fileno())
    return stream


#: Data lines before the last one that :meth:`_Source._check_last_line` compares it with.
_LAST_LINE_PEERS = 50
#: Fewer data lines before the last than this give no evidence of a fixed format: two free-format
#: numbers (``repr``) share their decimals by chance often enough (``1.21875``, ``0.03125``).
_LAST_LINE_MIN_PEERS = 5
_FIXED = re.compile(r"^[+-]?\d*\.(\d*)$")


def _last_cell(lay: _Layout, raw: bytes) -> str | None:
    """The stripped last field of a raw line, or None when the line has not the header's field count."""
    text = _strip_eol(raw.decode("utf-8", "replace"))
    if not text.strip():
        return None
    fields = lay.split(text)
    return fields[-1].strip() if len(fields) == lay.k else None


def _decimals(cell: str) -> int | None:
    """Digits after the decimal point of a plain fixed-point number (``-345.7197``: 4); None otherwise."""
    m = _FIXED.match(cell)
    if m:
        return len(m.group(1))
    return 0 if cell.lstrip("+-").isdigit() and cell.isascii() else None


class _Source:
    """An open input (file, compressed file or stdin) positioned at its first data line."""

    def __init__(
        self,
        path: str | os.PathLike,
        columns: Mapping[str, str] | str | None,
        delimiter: str | None,
        engine: str | None,
        decimal: str | None = ".",
    ) -> None:
        self.spec = _normalise_columns(columns)
        delim = _normalise_delimiter(delimiter)
        self.decimal = _normalise_decimal(decimal)
        self.engine = _engine_choice(engine)
        self.path = Path(path)
        self.name = "stdin" if os.fspath(path) == "-" else str(path)
        self.hasher = hashlib.sha256()
        self.fh = _open(path, self.name, self.hasher)
        try:
            self._read_preamble(delim)
        except BaseException:
            self.fh.close()
            raise

    def __enter__(self) -> _Source:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.fh.close()

    def _read_preamble(self, delim: str | None) -> None:
        self.preamble: list[bytes] = []
        self.comments: list[str] = []
        line_no = 0
        while True:
            raw = self.fh.readline(_MAX_LINE_BYTES + 1)
            if len(raw) > _MAX_LINE_BYTES:
                raise self._too_long(line_no + 1, raw)
            if not raw:
                if not self.comments:
                    raise InputDataError(
                        f"{self.name}: line 1: the file is empty; expected a header line, then data rows"
                    )
                raise InputDataError(
                    f"{self.name}: line {line_no}: no header line, only comments; add a header line "
                    f"naming the columns (e.g. t,x,y,z)"
                )
            line_no += 1
            text = raw.decode("utf-8", "replace")
            if line_no == 1:
                text = text.removeprefix("\ufeff")
            body = _strip_eol(text)
            stripped = body.lstrip(" \t")
            if not stripped:
                self.preamble.append(raw)
                continue
            if stripped.startswith("#"):
                self.comments.append(body)
                self.preamble.append(raw)
                continue
            break
        if "\x00" in body:
            raise InputDataError(
                f"{self.name}: line {line_no}: not a text file (NUL bytes); give a delimited text file"
            )
        self.header_raw = raw
        self.header_line = line_no
        self.data_line0 = line_no + 1
        delim = _detect_delimiter(body) if delim is None else (None if delim == " " else delim)
        if self.decimal == "," and delim == ",":
            raise UsageError(
                f"{self.name}: decimal commas need delimiter ';' (or another than the comma), but the header (line "
                f"{line_no}) is comma-separated",
                setting="delimiter",
            )
        probe = _Layout(self.name, self.path, delim, 0, [], line_no, {}, {})
        header = [h.strip() for h in probe.split(body)]
        roles, units = resolve_roles(self.name, header, line_no, self.spec)
        lay = _Layout(self.name, self.path, delim, len(header), header, line_no, roles, units, decimal=self.decimal)
        self._probe_first_rows(lay)
        num_roles = tuple(r for r in roles if not (r == "t" and lay.time_kind == "datetime"))
        lay.num_roles = num_roles
        lay.num_idx = tuple(roles[r] for r in num_roles)
        self.layout = lay

    def _probe_first_rows(self, lay: _Layout) -> None:
        """Peek at the first data rows: numeric or ISO time, and which columns look numeric.

        The numeric look only picks the fastest safe parse; it never changes a result.
        """
        rows: list[list[str]] = []
        seen: list[bytes] = []
        size = 0
        for raw in itertools.islice(self._bounded_lines(), 200):
            seen.append(raw)
            size += len(raw)
            if len(raw) > _MAX_LINE_BYTES or size > _MAX_LINE_BYTES:
                break  # the block readers report a bad line, with its line number
            body = _strip_eol(raw.decode("utf-8", "replace"))
            st = body.lstrip(" \t")
            if st and not st.startswith("#"):
                rows.append(lay.split(body))
        self.fh.unread(b"".join(seen))
        if "t" in lay.roles:
            lay.time_kind = "numeric"
            ti = lay.roles["t"]
            for fields in rows:
                cell = fields[ti].strip() if len(fields) > ti else ""
                if _is_missing(cell):
                    continue
                if not _is_float(cell) and _parse_datetime(cell) is not None:
                    lay.time_kind = "datetime"
                break
        if rows and len(rows[0]) == lay.k:
            numeric = [_is_float(c.strip()) for c in rows[0]]
            lay.last_numeric = numeric[-1]
            lay.all_numeric = all(numeric)

    # --- blocks ------------------------------------------------------------------------------

    def _bounded_lines(self) -> Iterator[bytes]:
        """The file's lines, each cut at ``_MAX_LINE_BYTES + 1`` bytes; none after the first cut one."""
        for raw in self.fh.lines(_MAX_LINE_BYTES + 1):
            yield raw
            if len(raw) > _MAX_LINE_BYTES:
                return  # the caller reports it; reading on would fill memory with its pieces

    def _nul_error(self, line: int) -> InputDataError:
        if self.fh.packed is not None:
            keep = f"{_UNPACK[self.fh.packed]} {self.name} | head -n {line - 1} > fixed.csv"
        else:
            keep = f"head -n {line - 1}" + ("" if self.name == "stdin" else f" {self.name}") + " > fixed.csv"
        return InputDataError(
            f"{self.name}: line {line}: NUL bytes (\\0) where text should be: padding a logger writes after a "
            f"power loss? keep the lines before it ({keep})"
        )

    def _too_long(self, line: int, piece: bytes) -> InputDataError:
        if b"\x00" in piece:
            return self._nul_error(line)
        hint = "; are its lines ended by \\r alone? convert them to \\n" if b"\r" in piece else ""
        return InputDataError(
            f"{self.name}: line {line} is longer than {_MAX_LINE_BYTES >> 20} MiB without a line end; "
            f"a delimited text file has one row per line{hint}"
        )

    def byte_blocks(self, size: int) -> Iterator[bytes]:
        """Blocks of about ``size`` bytes, each ending at a line end (or the end of file).

        Stops at the first NUL byte and at a line longer than ``_MAX_LINE_BYTES``
        (:class:`InputDataError`), so memory stays within about two blocks.
        """
        carry = b""
        before = b""  # the block yielded last (for the last-line check)
        line = self.data_line0  # line number of the first line in ``carry + data``
        while True:
            data = self.fh.read(size)
            if not data:
                self.fh.unchanged()
                if carry:
                    self._check_last_line(carry, before, line)
                    yield carry
                return
            nul = data.find(b"\x00")
            if nul >= 0:  # ``carry`` holds no line end: count in ``data`` only
                raise self._nul_error(line + data.count(b"\n", 0, nul))
            if carry:
                data = carry + data
            cut = data.rfind(b"\n") + 1
            line += data.count(b"\n", 0, cut)
            if len(data) - cut > _MAX_LINE_BYTES:
                raise self._too_long(line, data[cut : cut + 4096])
            if cut == 0:
                carry = data
                continue
            if cut < len(data):
                carry = data[cut:]
                before = data[:cut]
                yield before
            else:
                carry = b""
                before = data
                yield data

    def line_blocks(self, n_lines: int) -> Iterator[tuple[bytes, Lines]]:
        """Blocks of at most ``n_lines`` lines, with the lines (:class:`Lines`, split on demand).

        Stops at the first NUL byte and at a line longer than ``_MAX_LINE_BYTES``
        (:class:`InputDataError`): memory is bounded by the chunk, not by the file. The file is
        read in pieces of a MiB and cut at line ends found by numpy (issue 22: no Python step
        per line; the lines themselves are made only where a block needs them one by one).
        """
        carry, carry_ends = b"", np.empty(0, np.intp)
        line = self.data_line0  # the file line of the next block's first line
        before = b""  # the block yielded last (its lines precede the file's last line)
        eof = False
        while True:
            pieces, found, size = [carry], [carry_ends], len(carry)
            count = carry_ends.size
            tail = len(carry) - (int(carry_ends[-1]) + 1 if count else 0)
            while not eof and count < n_lines and tail <= _MAX_LINE_BYTES:
                data = self.fh.read(_READ_BYTES)
                if not data:
                    eof = True
                    break
                at = np.flatnonzero(np.frombuffer(data, np.uint8) == 10)  # each piece's line feeds, once
                pieces.append(data)
                found.append(at + size)
                size += len(data)
                count += at.size
                tail = len(data) - int(at[-1]) - 1 if at.size else tail + len(data)
            buf = b"".join(pieces)
            ends = np.concatenate(found) if len(found) > 1 else carry_ends
            if ends.size >= n_lines:
                cut = int(ends[n_lines - 1]) + 1
                ends, carry_ends = ends[:n_lines], ends[n_lines:] - cut
            else:
                cut = len(buf) if eof else (int(ends[-1]) + 1 if ends.size else 0)
                carry_ends = np.empty(0, np.intp)
            block, carry = buf[:cut], buf[cut:]
            if not block:
                if carry:  # a line longer than the limit, not ended yet
                    raise self._too_long(line, carry[:4096])
                self.fh.unchanged()
                return
            n = ends.size + (0 if block.endswith(b"\n") else 1)
            self._check_block(block, ends, line, n)
            if not block.endswith(b"\n"):  # the file's last line, without its line end
                self.fh.unchanged()
                last = int(ends[-1]) + 1 if ends.size else 0
                self._check_last_line(block[last:], before + block[:last], line + n - 1)
            before = block
            line += n
            yield block, Lines(block, n, ends)

    def _check_block(self, block: bytes, ends: np.ndarray, line: int, n: int) -> None:
        """Refuse the block's first line that holds a NUL byte or is longer than ``_MAX_LINE_BYTES``."""
        bad = n
        nul = block.find(b"\x00")
        if nul >= 0:
            bad = int(np.searchsorted(ends, nul))
        lengths = np.diff(np.concatenate([[-1], ends, [len(block) - 1]]))[:n]  # each line with its end
        long = np.flatnonzero(lengths > _MAX_LINE_BYTES)
        if long.size:
            bad = min(bad, int(long[0]))
        if bad < n:
            start = int(ends[bad - 1]) + 1 if bad else 0
            raise self._too_long(line + bad, block[start : start + 4096])

    def _check_last_line(self, last: bytes, before: bytes, line: int) -> None:
        """Refuse a last line without its line end whose last number looks cut short (exit 3).

        The rule (docs/input_files.md): when the file does not end with a line end, the last
        cell of its last line is compared with the same column in the (up to) 50 data lines
        before it (at least 5). If every one of those writes that column with the same number of decimals
        (a fixed format, as loggers and ``%.4f`` write) and the last line's cell has fewer, the
        file was cut inside that number (``-345.7197`` read as ``-345.7``) and is refused. A
        last line with fewer fields than the header is refused by the field count, one cut
        after a delimiter by its empty cell. Numbers written in a free format (``repr``, ``%g``)
        give no such evidence: a last line that simply lacks its line end is read.
        """
        lay = self.layout
        cell = _last_cell(lay, last)
        if cell is None or (d := _decimals(cell)) is None:
            return
        peers = [
            _last_cell(lay, ln)
            for ln in before.splitlines()[-_LAST_LINE_PEERS:]
            if ln.strip() and not ln.lstrip().startswith(b"#")
        ]
        widths = {_decimals(c) if c is not None else None for c in peers}
        if len(peers) < _LAST_LINE_MIN_PEERS or len(widths) != 1 or None in widths:
            return
        usual = widths.pop()
        if d < usual:
            col = lay.header[-1] if lay.header else "last"
            raise InputDataError(
                f"{self.name}: line {line}: the file ends inside a number: {cell!r} in column {col!r} has {d} "
                f"decimals where the {len(peers)} lines before have {usual}, and the line has no line end; the "
                "file looks cut short (a copy or a logger still writing?) — take a complete copy, or delete that line"
            )
