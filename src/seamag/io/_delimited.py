"""Delimited text input and output: CSV, TSV, semicolon and whitespace-separated tables.

One header line, optional ``#`` comment lines before it, then one sample per line.
Column roles (time, magnetometer vector, attitude, position) are matched from the header
case-insensitively, ignoring unit suffixes; ``columns=`` (``--columns``) overrides.

Parsing
-------
The file is read in blocks of complete lines.  Each block goes first to a fast C parser
(:func:`numpy.loadtxt`, always available, or ``pyarrow.csv`` when asked for) but only after
cheap vectorised checks show the block is *regular*: no quotes, no blank or comment lines, a
consistent field count.  Any block that is not regular, or that the fast parser rejects, is
split and re-read by a small pure-Python reference parser, which is the one place that decides
what a cell means and the one place that writes error messages.  So row numbers, column names
and messages are the same whichever parser ran; the fast parsers only make good files quick.
``docs/input_files.md`` has the measurements behind the default (numpy).

The parser is normally chosen automatically; the private keyword ``_engine`` or the environment
variable ``SEAMAG_CSV_ENGINE`` (``numpy``, ``pyarrow`` or ``python``) forces one, for tests and
benchmarks.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import io
import itertools
import os
import re
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np

from .._units import canonical_unit, same_unit, unit_aliases
from ..errors import InputDataError, UsageError
from ._atomic import atomic_write
from ._outputs import plan_outputs

__all__ = [
    "Survey",
    "AppendResult",
    "read_table",
    "iter_chunks",
    "append_columns",
    "write_table",
    "parse_columns",
]

# --------------------------------------------------------------------------------------------
# Roles, aliases and units
# --------------------------------------------------------------------------------------------

ROLES = ("t", "x", "y", "z", "roll", "pitch", "heading", "lat", "lon", "depth")
_GROUPS = {
    "vector": ("x", "y", "z"),
    "attitude": ("roll", "pitch", "heading"),
    "position": ("lat", "lon", "depth"),
}
_GROUP_OF = {r: g for g, rs in _GROUPS.items() for r in rs}

# Role names accepted on the left of ``--columns ROLE=COLUMN``.
_ROLE_KEYS = {
    "t": "t",
    "time": "t",
    "x": "x",
    "y": "y",
    "z": "z",
    "roll": "roll",
    "pitch": "pitch",
    "heading": "heading",
    "yaw": "heading",
    "hdg": "heading",
    "lat": "lat",
    "latitude": "lat",
    "lon": "lon",
    "longitude": "lon",
    "depth": "depth",
}

# Header aliases, after normalisation (lower case, unit suffix and separators removed).
_TIME_ALIASES = ("t", "time", "timestamp", "datetime")
_VECTOR_PREFIXES = ("", "b", "mag", "m", "h")
_SINGLE_ALIASES = {
    "roll": ("roll",),
    "pitch": ("pitch",),
    "heading": ("heading", "yaw", "hdg"),
    "lat": ("lat", "latitude"),
    "lon": ("lon", "longitude"),
    "depth": ("depth",),
}

_MAG_UNITS = set(unit_aliases())  # nT, µT, gauss, mG, counts... (seamag._units)
_TIME_UNITS = {"s", "sec", "secs", "second", "seconds", "utc"}
_ANGLE_UNITS = {"deg", "degs", "degree", "degrees", "°"}
_LENGTH_UNITS = {"m", "meter", "meters", "metre", "metres"}
# Units that are recognised as units but rule a column out of a role (ms is not seconds,
# radians are not degrees, feet are not metres).
_OTHER_UNITS = {"ms", "us", "µs", "ns", "min", "h", "hr", "rad", "rads", "radian", "radians",
                "ft", "feet", "km", "cm", "mm"}  # fmt: skip
_KNOWN_UNITS = _MAG_UNITS | _TIME_UNITS | _ANGLE_UNITS | _LENGTH_UNITS | _OTHER_UNITS
_ROLE_UNITS = {
    "t": _TIME_UNITS,
    "x": _MAG_UNITS,
    "y": _MAG_UNITS,
    "z": _MAG_UNITS,
    "roll": _ANGLE_UNITS,
    "pitch": _ANGLE_UNITS,
    "heading": _ANGLE_UNITS,
    "lat": _ANGLE_UNITS,
    "lon": _ANGLE_UNITS,
    "depth": _LENGTH_UNITS,
}

_BRACKET_UNIT = re.compile(r"^(.*?)\s*[\(\[\{]\s*([^\)\]\}]*?)\s*[\)\]\}]\s*$")
_SUFFIX_UNIT = re.compile(r"^(.+?)[\s_\-.]+([A-Za-zµμ°]+)$")
_SEPARATORS = re.compile(r"[\s_\-.]+")


def _split_unit(name: str) -> tuple[str, str | None]:
    """Normalised base name and unit text (as written) of a header name.

    >>> _split_unit("Mag_X (nT)")
    ('magx', 'nT')
    >>> _split_unit("t_s")
    ('t', 's')
    >>> _split_unit("b_x")
    ('bx', None)
    """
    s = name.strip().strip('"').strip()
    unit = None
    m = _BRACKET_UNIT.match(s)
    if m and m.group(1):
        s, unit = m.group(1), m.group(2)
    else:
        m = _SUFFIX_UNIT.match(s)
        if m and m.group(2).lower() in _KNOWN_UNITS:
            s, unit = m.group(1), m.group(2)
    return _SEPARATORS.sub("", s.lower()), unit


def _unit_ok(role: str, unit: str | None) -> bool:
    return unit is None or unit.lower() in _ROLE_UNITS[role]


# --------------------------------------------------------------------------------------------
# Public data types
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Survey:
    r"""Samples read from one delimited text file (or one chunk of it).

    Attributes
    ----------
    path : pathlib.Path
        The file read.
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
# Options
# --------------------------------------------------------------------------------------------

_COLUMNS_HELP = "write ROLE=COLUMN pairs separated by commas, e.g. x=Bx,y=By,z=Bz,t=time"


def parse_columns(text: str) -> dict[str, str]:
    """Parse a ``--columns`` string into a role-to-column mapping.

    Parameters
    ----------
    text : str
        ``"ROLE=COLUMN,ROLE=COLUMN,..."``. Roles: ``t`` (or ``time``), ``x``, ``y``, ``z``,
        ``roll``, ``pitch``, ``heading`` (or ``yaw``, ``hdg``), ``lat`` (``latitude``),
        ``lon`` (``longitude``), ``depth``. Role names are case-insensitive; column names are
        kept as written (they are matched to the header later).

    Returns
    -------
    dict of str to str
        Canonical role name to column name.

    Raises
    ------
    UsageError
        Empty text, a pair without ``=``, an unknown or repeated role, an empty column name.

    Examples
    --------
    >>> parse_columns("x=Bx, y=By, z=Bz, time=t_utc")
    {'x': 'Bx', 'y': 'By', 'z': 'Bz', 't': 't_utc'}
    """
    if not isinstance(text, str) or not text.strip():
        raise UsageError(f"--columns: empty; {_COLUMNS_HELP}")
    out: dict[str, str] = {}
    for part in text.split(","):
        part = part.strip()
        if not part:
            raise UsageError(f"--columns {text!r}: empty entry; {_COLUMNS_HELP}")
        key, sep, col = part.partition("=")
        if not sep:
            raise UsageError(f"--columns {text!r}: {part!r} is not ROLE=COLUMN; {_COLUMNS_HELP}")
        _add_role(out, key, col, text)
    return out


def _add_role(out: dict[str, str], key: str, col: str, text: object) -> None:
    role = _ROLE_KEYS.get(str(key).strip().lower())
    if role is None:
        raise UsageError(f"--columns {text!r}: unknown role {str(key).strip()!r}; roles are " + ", ".join(ROLES))
    if role in out:
        raise UsageError(f"--columns {text!r}: role {role!r} given twice; name each role once")
    if not isinstance(col, str) or not col.strip():
        raise UsageError(f"--columns {text!r}: no column name for {role!r}; {_COLUMNS_HELP}")
    out[role] = col.strip()


def _normalise_columns(columns: Mapping[str, str] | str | None) -> dict[str, str]:
    if columns is None:
        return {}
    if isinstance(columns, str):
        spec = parse_columns(columns)
    elif isinstance(columns, Mapping):
        spec = {}
        for key, col in columns.items():
            _add_role(spec, key, col, dict(columns))
    else:
        raise UsageError(f"columns must be a dict or a 'x=COL,y=COL,...' string, not {type(columns).__name__}")
    for group, roles in _GROUPS.items():
        given = [r for r in roles if r in spec]
        if given and len(given) != len(roles):
            missing = ", ".join(r for r in roles if r not in spec)
            raise UsageError(
                f"--columns: {group} needs all of {', '.join(roles)} (missing {missing}); name all {len(roles)} or none"
            )
    return spec


_DELIM_NAMES = {
    "comma": ",",
    "tab": "\t",
    "\\t": "\t",
    "semicolon": ";",
    "space": " ",
    "whitespace": " ",
    "ws": " ",
}


def _normalise_delimiter(delimiter: str | None) -> str | None:
    if delimiter is None:
        return None
    if not isinstance(delimiter, str):
        raise UsageError(f"delimiter must be a string, not {type(delimiter).__name__}")
    d = _DELIM_NAMES.get(delimiter.lower(), delimiter)
    if d.isspace() and d not in ("\t", "\n", "\r"):
        return " "
    if len(d) != 1 or not d.isascii() or d in '"#\r\n' or d.isalnum() or d in ".+-":
        raise UsageError(
            f"delimiter {delimiter!r} is not usable; give one character such as ',', ';', '\\t', '|', or 'whitespace'"
        )
    return d


def _engine_choice(engine: str | None) -> str:
    name = engine or os.environ.get("SEAMAG_CSV_ENGINE") or "auto"
    name = name.strip().lower()
    if name == "auto":
        # Measured (docs/input_files.md): pyarrow is not faster than numpy.loadtxt on the
        # reference machine, so numpy is the default; pyarrow stays opt-in.
        return "numpy"
    if name not in ("numpy", "pyarrow", "python"):
        raise UsageError(f"CSV engine {name!r} is unknown; use numpy, pyarrow, python or auto")
    if name == "pyarrow":
        try:
            import pyarrow.csv  # noqa: F401
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise UsageError("CSV engine 'pyarrow' asked for but pyarrow is not installed") from exc
    return name


# --------------------------------------------------------------------------------------------
# Layout: what the header says
# --------------------------------------------------------------------------------------------


def _quote(s: str, limit: int = 40) -> str:
    if len(s) > limit:
        s = s[: limit - 1] + "…"
    return repr(s)


def _header_list(names: Sequence[str], limit: int = 16) -> str:
    shown = ", ".join(repr(n) for n in names[:limit])
    return shown + (f", … ({len(names)} columns)" if len(names) > limit else "")


@dataclass
class _Layout:
    name: str
    path: Path
    delim: str | None  # None: runs of whitespace
    k: int
    header: list[str]
    header_line: int
    roles: dict[str, int]
    column_units: dict[str, str]
    time_kind: str | None = None  # "numeric", "datetime" or None
    num_roles: tuple[str, ...] = ()
    num_idx: tuple[int, ...] = ()
    last_numeric: bool = False
    all_numeric: bool = False

    @property
    def delimiter(self) -> str:
        return " " if self.delim is None else self.delim

    @property
    def delim_bytes(self) -> bytes:
        return b"" if self.delim is None else self.delim.encode()

    def split(self, line: str) -> list[str]:
        if self.delim is None:
            return line.split()
        if '"' in line:
            return next(csv.reader([line], delimiter=self.delim, strict=False))
        return line.split(self.delim)

    def col(self, role: str) -> str:
        return self.header[self.roles[role]]

    def describe_delim(self) -> str:
        return {None: "whitespace", ",": "comma", "\t": "tab", ";": "semicolon"}.get(self.delim, repr(self.delim))


def _detect_delimiter(header: str) -> str | None:
    counts = {d: header.count(d) for d in (",", "\t", ";")}
    best = max(counts, key=lambda d: counts[d])  # ties: comma, then tab, then semicolon
    return best if counts[best] > 0 else None


def _resolve_roles(
    name: str, header: list[str], header_line: int, spec: dict[str, str]
) -> tuple[dict[str, int], dict[str, str]]:
    roles: dict[str, int] = {}
    # 1. roles named by the caller
    for role, col in spec.items():
        idx = [i for i, h in enumerate(header) if h == col]
        if not idx:
            idx = [i for i, h in enumerate(header) if h.strip().lower() == col.strip().lower()]
        if not idx:
            raise UsageError(
                f"--columns: no column {col!r} (for {role}) in {name}; the header (line {header_line}) "
                f"has {_header_list(header)}"
            )
        if len(idx) > 1:
            raise UsageError(f"--columns: {name} has {len(idx)} columns named {col!r} (for {role}); rename them")
        if idx[0] in roles.values():
            other = next(r for r, i in roles.items() if i == idx[0])
            raise UsageError(f"--columns: column {col!r} given for both {other} and {role}; name each once")
        roles[role] = idx[0]

    # 2. the rest from the header aliases
    split = [_split_unit(h) for h in header]
    claimed = set(roles.values())

    def find(role: str, aliases: Sequence[str]) -> list[int]:
        return [
            i for i, (base, unit) in enumerate(split) if i not in claimed and base in aliases and _unit_ok(role, unit)
        ]

    def ambiguous(what: str, idx: Sequence[int], hint: str) -> InputDataError:
        names = " and ".join(repr(header[i]) for i in idx)
        return InputDataError(f"{name}: columns {names} all look like the {what}; choose with --columns {hint}")

    if "x" not in roles:
        groups = []
        for p in _VECTOR_PREFIXES:
            hits = [find(c, (p + c,)) for c in "xyz"]
            if all(len(h) == 1 for h in hits):
                groups.append([h[0] for h in hits])
            elif any(len(h) > 1 for h in hits):
                what = "magnetometer " + "/".join(p + c for c in "xyz")
                raise ambiguous(what, [i for h in hits for i in h], "x=COL,y=COL,z=COL")
        if len(groups) > 1:
            raise ambiguous("magnetometer x, y, z", [g[0] for g in groups], "x=COL,y=COL,z=COL")
        if not groups:
            partial = [header[i] for p in _VECTOR_PREFIXES for c in "xyz" for i in find(c, (p + c,))]
            found = f"found only {_header_list(partial)}; " if partial else ""
            raise InputDataError(
                f"{name}: no magnetometer x, y, z columns in the header (line {header_line}: "
                f"{_header_list(header)}); {found}name them with --columns x=COL,y=COL,z=COL"
            )
        roles.update(zip("xyz", groups[0]))
        claimed.update(groups[0])

    if "t" not in roles:
        hits = find("t", _TIME_ALIASES)
        if len(hits) > 1:
            raise ambiguous("time", hits, "t=COL")
        if hits:
            roles["t"] = hits[0]
            claimed.add(hits[0])

    for group in ("attitude", "position"):
        members = _GROUPS[group]
        if members[0] in roles:
            continue
        hits = {r: find(r, _SINGLE_ALIASES[r]) for r in members}
        for r, h in hits.items():
            if len(h) > 1:
                raise ambiguous(r, h, f"{r}=COL")
        if all(len(h) == 1 for h in hits.values()):
            for r, h in hits.items():
                roles[r] = h[0]
                claimed.add(h[0])

    units = {r: split[i][1] for r, i in roles.items() if split[i][1] is not None}
    return dict(sorted(roles.items(), key=lambda kv: ROLES.index(kv[0]))), units


# --------------------------------------------------------------------------------------------
# Opening a file: preamble, header, layout
# --------------------------------------------------------------------------------------------


#: Longest line the readers accept (bytes). Longer is not a table row: a NUL-padded tail, a
#: file with no line ends. Reading stops there, so memory stays bounded whatever the file.
_MAX_LINE_BYTES = 1 << 20


class _Source:
    """An open input file positioned at its first data line."""

    def __init__(
        self,
        path: str | os.PathLike,
        columns: Mapping[str, str] | str | None,
        delimiter: str | None,
        engine: str | None,
    ) -> None:
        self.spec = _normalise_columns(columns)
        delim = _normalise_delimiter(delimiter)
        self.engine = _engine_choice(engine)
        self.path = Path(path)
        self.name = str(path)
        try:
            self.fh: IO[bytes] = open(self.path, "rb")  # noqa: SIM115 - closed by close()
        except FileNotFoundError:
            raise UsageError(f"{self.name}: no such file; check the input path") from None
        except IsADirectoryError:
            raise UsageError(f"{self.name}: is a folder; name a data file") from None
        except PermissionError:
            raise UsageError(f"{self.name}: not readable (permission denied)") from None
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
        self.hasher = hashlib.sha256()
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
            self.hasher.update(raw)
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
        probe = _Layout(self.name, self.path, delim, 0, [], line_no, {}, {})
        header = [h.strip() for h in probe.split(body)]
        roles, units = _resolve_roles(self.name, header, line_no, self.spec)
        lay = _Layout(self.name, self.path, delim, len(header), header, line_no, roles, units)
        self._probe_first_rows(lay)
        num_roles = tuple(r for r in roles if not (r == "t" and lay.time_kind == "datetime"))
        lay.num_roles = num_roles
        lay.num_idx = tuple(roles[r] for r in num_roles)
        self.layout = lay

    def _probe_first_rows(self, lay: _Layout) -> None:
        """Peek at the first data rows: numeric or ISO time, and which columns look numeric.

        The numeric look only picks the fastest safe parse; it never changes a result.
        """
        pos = self.fh.tell()
        rows: list[list[str]] = []
        for raw in itertools.islice(self._bounded_lines(), 200):
            if len(raw) > _MAX_LINE_BYTES:
                break  # the block readers report it, with its line number
            body = _strip_eol(raw.decode("utf-8", "replace"))
            st = body.lstrip(" \t")
            if st and not st.startswith("#"):
                rows.append(lay.split(body))
        self.fh.seek(pos)
        if "t" in lay.roles:
            lay.time_kind = "numeric"
            ti = lay.roles["t"]
            for fields in rows:
                cell = fields[ti].strip() if len(fields) > ti else ""
                if not cell:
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
        for raw in iter(functools.partial(self.fh.readline, _MAX_LINE_BYTES + 1), b""):
            yield raw
            if len(raw) > _MAX_LINE_BYTES:
                return  # the caller reports it; reading on would fill memory with its pieces

    def _nul_error(self, line: int) -> InputDataError:
        return InputDataError(
            f"{self.name}: line {line}: NUL bytes (\\0) where text should be: padding a logger writes after a "
            f"power loss? keep the lines before it (head -n {line - 1} {self.name} > fixed.csv)"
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
        line = self.data_line0  # line number of the first line in ``carry + data``
        while True:
            data = self.fh.read(size)
            if not data:
                if carry:
                    yield carry
                return
            self.hasher.update(data)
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
                yield data[:cut]
            else:
                carry = b""
                yield data

    def line_blocks(self, n_lines: int) -> Iterator[tuple[bytes, list[bytes]]]:
        """Blocks of at most ``n_lines`` lines, with the lines.

        Stops at the first NUL byte and at a line longer than ``_MAX_LINE_BYTES``
        (:class:`InputDataError`): memory is bounded by the chunk, not by the file.
        """
        lines_in = self._bounded_lines()
        line = self.data_line0
        while True:
            lines = list(itertools.islice(lines_in, n_lines))
            if not lines:
                return
            block = b"".join(lines)
            if b"\x00" in block or max(map(len, lines)) > _MAX_LINE_BYTES:
                bad = next(i for i, ln in enumerate(lines) if b"\x00" in ln or len(ln) > _MAX_LINE_BYTES)
                raise self._too_long(line + bad, lines[bad][:4096])
            self.hasher.update(block)
            line += len(lines)
            yield block, lines


def _strip_eol(text: str) -> str:
    if text.endswith("\n"):
        text = text[:-1]
    if text.endswith("\r"):
        text = text[:-1]
    return text


def _is_float(cell: str) -> bool:
    try:
        float(cell)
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
    if not s:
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


# --------------------------------------------------------------------------------------------
# Parsing one block
# --------------------------------------------------------------------------------------------

_BLOCK_BYTES = 8 << 20  # read_table: bytes per block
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


def _line_index(block: bytes) -> _LineIndex:
    a = np.frombuffer(block, np.uint8)
    ends = np.flatnonzero(a == 10)
    if not block.endswith(b"\n"):
        ends = np.append(ends, a.size)
    starts = np.empty(ends.size, np.int64)
    starts[:1] = 0
    starts[1:] = ends[:-1] + 1
    return _LineIndex(a, starts, ends)


def _parse_block(block: bytes, line0: int, row0: int, lay: _Layout, engine: str) -> _Parsed:
    """Parse a block of complete lines.

    ``line0`` is the file line of the block's first line, ``row0`` the number of data rows
    before it.
    """
    if engine != "python":
        idx = _line_index(block)
        n = idx.n
        fast = _fast_numpy(block, idx, lay) if engine == "numpy" or lay.delim is None else _fast_arrow(block, idx, lay)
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


def _fast_numpy(block: bytes, idx: _LineIndex, lay: _Layout) -> tuple[np.ndarray, np.ndarray | None] | None:
    """numpy.loadtxt on a regular block, or None when the block needs the reference parser."""
    n = idx.n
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
        if lay.last_numeric and block.count(lay.delim_bytes) == n * (lay.k - 1):
            # Reading the last column proves each line has >= k fields; with the total count
            # that means exactly k on every line.
            if lay.k - 1 not in usecols:
                usecols.append(lay.k - 1)
        elif not _field_counts_ok(idx, lay):
            return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            _allow_numpy_tz()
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
    values = data[:, [usecols.index(i) for i in lay.num_idx]] if usecols != list(lay.num_idx) else data
    return np.ascontiguousarray(values), times


def _fast_arrow(block: bytes, idx: _LineIndex, lay: _Layout) -> tuple[np.ndarray, np.ndarray | None] | None:
    """pyarrow.csv on a regular block (pyarrow checks the field count of every line)."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    n = idx.n
    if b'"' in block or not _regular_lines(block, idx):
        return None
    names = [f"c{i}" for i in range(lay.k)]
    types = {names[i]: pa.float64() for i in lay.num_idx}
    if lay.time_kind == "datetime":
        types[names[lay.roles["t"]]] = pa.string()
    try:
        table = pacsv.read_csv(
            pa.BufferReader(block),
            read_options=pacsv.ReadOptions(column_names=names, use_threads=True),
            parse_options=pacsv.ParseOptions(
                delimiter=lay.delim, quote_char=False, newlines_in_values=False, ignore_empty_lines=False
            ),
            convert_options=pacsv.ConvertOptions(
                include_columns=list(types),
                column_types=types,
                null_values=[""],
                strings_can_be_null=False,
                quoted_strings_can_be_null=False,
            ),
        )
    except (pa.ArrowException, ValueError):
        return None
    if table.num_rows != n:
        return None
    values = np.empty((n, len(lay.num_idx)), np.float64)
    for j, i in enumerate(lay.num_idx):
        values[:, j] = table.column(names[i]).to_numpy()
    times = None
    if lay.time_kind == "datetime":
        text = np.asarray(table.column(names[lay.roles["t"]]).to_numpy(zero_copy_only=False), dtype=str)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                _allow_numpy_tz()
                times = text.astype("datetime64[ns]")
        except (ValueError, TypeError, Warning):
            return None
    return values, times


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
            raise InputDataError(
                f"{lay.name}: line {line_no} (row {row}): {len(fields)} field{'s' * (len(fields) != 1)}, "
                f"but the header (line {lay.header_line}) has {lay.k} ({lay.describe_delim()}-separated); "
                f"fix or delete the line"
            )
        vals = [0.0] * q
        for j, idx in enumerate(lay.num_idx):
            cell = fields[idx].strip()
            if not cell:
                vals[j] = np.nan
                continue
            try:
                vals[j] = float(cell)
            except ValueError:
                what = "a number (seconds)" if lay.num_roles[j] == "t" else "a number"
                raise InputDataError(
                    f"{lay.name}: line {line_no} (row {row}), column {lay.header[idx]!r}: cannot read "
                    f"{_quote(cell)} as {what}; fix or delete the row"
                ) from None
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
        return InputDataError(f"{self.lay.name}: {head} or pass allow_missing=True / --drop-missing")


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


def _check_units(units: str | None) -> str | None:
    """The declared unit, canonical (``"µT"`` → ``"uT"``), or None when none was declared."""
    return None if units is None else canonical_unit(units)


def _resolve_units(lay: _Layout, declared: str | None) -> tuple[str, str]:
    """(unit of the readings, where it came from): the declared one, the column names', or nT.

    The x/y/z column names must agree with each other, and with ``declared`` when both say.
    """
    named = {r: lay.column_units[r] for r in ("x", "y", "z") if r in lay.column_units}
    canon = {r: canonical_unit(u) for r, u in named.items()}
    for r, u in canon.items():
        if declared is not None and not same_unit(u, declared):
            raise UsageError(
                f"--units {declared} but column {lay.col(r)!r} of {lay.name} says {u}; give --units {u}, "
                f"or leave --units out to use the column names' unit"
            )
    if declared is not None:
        return declared, "option"
    if named and (len(named) < 3 or len({u.lower() for u in canon.values()}) > 1):
        cols = ", ".join(repr(lay.col(r)) for r in ("x", "y", "z"))
        raise InputDataError(
            f"{lay.name}: the magnetometer columns {cols} do not name one unit; write the same unit in all "
            f"three names, or give --units"
        )
    if named:
        return canon["x"], "columns"
    return "nT", "default"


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
    _engine: str | None = None,
) -> Survey:
    r"""Read a delimited text file with one header line into a :class:`Survey`.

    Parameters
    ----------
    path : path-like
        The file. UTF-8 (a byte-order mark is allowed); ``#`` comment lines and blank lines
        may precede the header and are skipped (comments are kept in
        :attr:`Survey.comments`); blank and ``#`` lines among the data are skipped too.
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
        Drop rows with an empty or non-finite (NaN, inf) cell in a used column and list them
        in :attr:`Survey.dropped_rows`, instead of raising.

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
        A bad ``columns`` or ``delimiter`` value, a named column missing from the file, the
        file missing or unreadable, ``units`` that contradicts a unit in a column name.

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
    with _Source(path, columns, delimiter, _engine) as src:
        lay = src.layout
        units = _resolve_units(lay, declared)
        parts: list[_Parsed] = []
        line0, row0 = src.data_line0, 0
        for block in src.byte_blocks(_BLOCK_BYTES):
            p = _parse_block(block, line0, row0, lay, src.engine)
            parts.append(p)
            line0 += p.n_lines
            row0 += len(p.rows)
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
    src: _Source, chunk_rows: int, allow_missing: bool, declared: str | None
) -> Iterator[tuple[Survey, list[bytes], _Parsed, np.ndarray]]:
    lay = src.layout
    units = _resolve_units(lay, declared)
    line0, row0 = src.data_line0, 0
    log = _MissingLog(lay)
    t_ref = None
    for block, lines in src.line_blocks(chunk_rows):
        p = _parse_block(block, line0, row0, lay, src.engine)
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


def _check_chunk_rows(chunk_rows: int) -> int:
    if isinstance(chunk_rows, bool) or not isinstance(chunk_rows, (int, np.integer)) or chunk_rows < 1:
        raise UsageError(f"chunk_rows must be a positive integer, not {chunk_rows!r}")
    return int(chunk_rows)


def iter_chunks(
    path: str | os.PathLike,
    *,
    chunk_rows: int = 25_000,
    columns: Mapping[str, str] | str | None = None,
    delimiter: str | None = None,
    units: str | None = None,
    allow_missing: bool = False,
    _engine: str | None = None,
) -> Iterator[Survey]:
    """Read a delimited text file as a sequence of :class:`Survey` chunks, in constant memory.

    Parameters
    ----------
    path, columns, delimiter, units, allow_missing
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
    with _Source(path, columns, delimiter, _engine) as src:
        for survey, *_ in _iter_parsed(src, chunk_rows, allow_missing, declared):
            yield survey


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
        Output file; replaced only when ``overwrite`` is true, and only once complete.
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
    with atomic_write(path, overwrite=overwrite, newline="\n") as fh:
        for c in comments:
            c = str(c)
            if "\n" in c or "\r" in c:
                raise UsageError(f"comment {_quote(c)} holds a line break; give one line per comment")
            fh.write((c if c.startswith("#") else "# " + c) + "\n")
        fh.write(sep.join(names) + "\n")
        step = 65536
        for i in range(0, n, step):
            cells = [_format_column(k, a[i : i + step], None, float_format, delim) for k, a in zip(names, arrays)]
            fh.write("".join(sep.join(row) + "\n" for row in zip(*cells)))
    return Path(path)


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
    _engine: str | None = None,
) -> AppendResult:
    """Copy ``src`` to ``dst`` with new columns computed chunk by chunk, in constant memory.

    Every input line is written unchanged (same bytes, delimiter and line ends); the new
    cells are appended to each data row and the new names to the header line. Comment and
    blank lines are copied as they are. ``dst`` appears only when everything succeeded.

    Parameters
    ----------
    src : path-like
        Input table (read as :func:`read_table` reads it).
    dst : path-like
        Output file; must differ from ``src``.
    compute : callable
        ``compute(chunk: Survey) -> dict[str, ndarray]``: for each chunk of kept samples,
        the new columns, each 1-D of length ``len(chunk)``, with the same names in the same
        order for every chunk (e.g. ``x_cal, y_cal, z_cal, f_cal`` in the chunk's units).
        Not called for a chunk with no kept samples.
    columns, delimiter, units, allow_missing
        As for :func:`read_table`. With ``allow_missing``, rows with empty or non-finite used
        cells are still written, with empty new cells (``nan`` in whitespace-separated files,
        where an empty cell cannot be written).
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
        _Source(src, columns, delimiter, _engine) as source,
        atomic_write(dst, overwrite=overwrite, mode="wb") as out,
    ):
        lay = source.layout
        sep = ("\t" if b"\t" in source.header_raw else " ") if lay.delim is None else lay.delim
        out.write(b"".join(source.preamble))
        names: tuple[str, ...] | None = None
        pending: list[tuple[list[bytes], _Parsed, np.ndarray, int]] = []
        n_rows = 0
        dropped: list[int] = []
        empty_cell = "nan" if lay.delim is None else ""

        def write_lines(
            lines: list[bytes], p: _Parsed, keep: np.ndarray, base: int, cells: list[list[str]] | None
        ) -> None:
            blank = sep + sep.join([empty_cell] * len(names))
            local = None if len(p.rows) == len(lines) else (p.lines - base).tolist()
            out.write(_with_tails(lines, local, keep, cells, sep, blank))

        line_base = source.data_line0
        for chunk, lines, p, keep in _iter_parsed(source, chunk_rows, allow_missing, declared):
            n_rows += chunk.n_rows_read
            dropped.extend(chunk.dropped_rows)
            cells = None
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
                    out.write(body + (sep + sep.join(names)).encode() + eol)
                    for args in pending:
                        write_lines(*args, None)
                    pending.clear()
                elif got != names:
                    raise UsageError(f"compute returned columns {list(got)}, expected {list(names)} as before")
                cells = [_format_column(k, result[k], len(chunk), float_format, sep) for k in names]
            if names is None:
                pending.append((lines, p, keep, line_base))
            else:
                write_lines(lines, p, keep, line_base, cells)
            line_base += len(lines)
        if names is None:
            raise InputDataError(
                f"{lay.name}: all {n_rows} rows have empty or non-finite values in a used column; nothing to compute"
            )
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
) -> bytes:
    """The lines with ``sep + cells`` added to each data row (``blank`` for dropped rows).

    ``local`` holds the index in ``lines`` of each data row, or None when every line is one.
    """
    n = len(keep)
    if cells is None:
        tails = [blank] * n
    else:
        made = list(map(sep.join, zip(itertools.repeat(""), *cells)))  # each starts with sep
        if len(made) == n:
            tails = made
        else:
            tails = [blank] * n
            for j, tail in zip(np.flatnonzero(keep).tolist(), made):
                tails[j] = tail
    if local is None:
        block = b"".join(lines)
        if b"\r" not in block:  # plain "\n" line ends: splice in bulk
            bodies = block.split(b"\n")
            last = bodies.pop()  # b"" when the block ends with a line end
            if last:
                bodies.append(last)
            encoded = "\n".join(tails).encode().split(b"\n")
            return b"\n".join(map(bytes.__add__, bodies, encoded)) + (b"" if last else b"\n")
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
    return b"".join(buf)


def _split_eol(raw: bytes) -> tuple[bytes, bytes]:
    if raw.endswith(b"\r\n"):
        return raw[:-2], b"\r\n"
    if raw.endswith(b"\n"):
        return raw[:-1], b"\n"
    return raw, b""
