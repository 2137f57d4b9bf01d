"""The logs people have: autopilot, robot and array files turned into the table seamag reads.

Formats (``docs/logs.md``), each read with its own ecosystem's library (the
``seamag[logs]`` extra installs them):

=============  ===============================================  ==========
format         files                                            library
=============  ===============================================  ==========
``dataflash``  ArduPilot / ArduSub ``.bin``                     pymavlink
``ulog``       PX4 ``.ulg``                                     pyulog
``rosbag``     ROS 2 bag folder (``.db3``/``.mcap``), ROS 1     rosbags
               ``.bag``
``hdf5``       ``.h5``, ``.hdf5``                               h5py
``netcdf``     ``.nc`` (NetCDF-4 via h5py, NetCDF-3 via scipy)  h5py/scipy
``parquet``    ``.parquet``                                     pyarrow
=============  ===============================================  ==========

:func:`read_log` returns the streams (:class:`LogRecord`); :func:`log_table`
puts them on the magnetometer's clock (attitude by SLERP, states and position
linearly); :func:`convert_log` writes the CSV that ``seamag calibrate`` reads;
:func:`read_log_survey` and :func:`converted_log` are how ``calibrate`` and
``apply`` read a log directly, through that same CSV.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

from ..._declared import LOG_FILES, LOG_FORMATS
from ...errors import InputDataError, UsageError
from ._dataflash import dataflash_compasses
from ._record import LogRecord, Stream, synchronise
from ._ulog import ulog_compasses

__all__ = [
    "LOG_FILES",
    "LOG_FORMATS",
    "LogRecord",
    "Stream",
    "convert_log",
    "converted_log",
    "detect_log_format",
    "log_compasses",
    "log_table",
    "parse_streams",
    "read_log",
    "log_sha256",
    "read_log_survey",
    "record_table",
]


_EXTENSIONS = {
    ".bin": "dataflash",
    ".ulg": "ulog",
    ".ulog": "ulog",
    ".bag": "rosbag",
    ".db3": "rosbag",
    ".mcap": "rosbag",
    ".h5": "hdf5",
    ".hdf5": "hdf5",
    ".hdf": "hdf5",
    ".he5": "hdf5",
    ".nc": "netcdf",
    ".nc4": "netcdf",
    ".cdf": "netcdf",
    ".parquet": "parquet",
    ".pq": "parquet",
}


def detect_log_format(path: str | Path) -> str | None:
    """The log format of a file by its first bytes (else its extension); None if it is none of them.

    Parameters
    ----------
    path : str or Path
        A file, or a ROS 2 bag folder.

    Returns
    -------
    str or None
        One of :data:`LOG_FORMATS`, or None (a delimited text file, an ADC frame file...).
    """
    p = Path(path)
    if p.is_dir():
        return "rosbag" if (p / "metadata.yaml").exists() else None
    if not p.is_file():  # a pipe (<(zcat d.csv.gz), a FIFO): reading its first bytes would use them up
        return None
    try:
        with open(p, "rb") as fh:
            head = fh.read(16)
    except OSError:
        return None
    if head.startswith(b"\xa3\x95\x80"):
        return "dataflash"
    if head.startswith(b"ULog\x01\x12\x35"):
        return "ulog"
    if head.startswith(b"#ROSBAG V2.0") or head.startswith(b"\x89MCAP"):
        return "rosbag"
    if head.startswith(b"SQLite format 3\x00"):
        return "rosbag" if (p.parent / "metadata.yaml").exists() or p.suffix == ".db3" else None
    if head.startswith(b"PAR1"):
        return "parquet"
    if head.startswith(b"CDF\x01") or head.startswith(b"CDF\x02") or head.startswith(b"CDF\x05"):
        return "netcdf"
    if head.startswith(b"\x89HDF\r\n\x1a\n"):
        return "netcdf" if p.suffix.lower() in (".nc", ".nc4", ".cdf") else "hdf5"
    return None


def parse_streams(text: str | None) -> dict[str, str]:
    """``--streams mag=MAG[1],attitude=ATT`` → dict; a usage error names a malformed pair."""
    out: dict[str, str] = {}
    for part in (text or "").split(","):
        part = part.strip()
        if not part:
            continue
        key, sep, value = part.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise UsageError(f"streams: {part!r} is not ROLE=NAME (e.g. mag=MAG[1],battery=1)", setting="streams")
        out[key.strip().lower()] = value.strip()
    return out


def read_log(path: str | Path, *, format: str | None = None, streams: dict[str, str] | None = None) -> LogRecord:
    """Read a log into its streams.

    Parameters
    ----------
    path : str or Path
        The log file (a ROS 2 bag: its folder).
    format : str, optional
        One of :data:`LOG_FORMATS`; default: from the first bytes, else the extension.
    streams : dict, optional
        Which message, topic or array plays which role (``{"mag": "MAG[1]"}``, ``gps``:
        the position stream or ``none``), format-specific choices (``frames``,
        ``quaternion``; see each reader) and ``position``: ``trim`` to drop the
        magnetometer samples without a position fix (default: the position is written only
        when it covers every sample, and never drops one).

    Returns
    -------
    LogRecord

    Raises
    ------
    seamag.errors.UsageError
        Unknown format, or the library that reads it is missing (names the extra).
    seamag.errors.InputDataError
        A file that is not what its format says, or lacks a magnetometer.
    """
    p = Path(path)
    if not p.exists():
        raise UsageError(f"{path}: no such file")
    fmt = format or detect_log_format(p) or _EXTENSIONS.get(p.suffix.lower())
    if fmt is None:
        raise InputDataError(
            f"{path}: not a log seamag knows ({', '.join(LOG_FORMATS)}); name it with format", setting="format"
        )
    if fmt not in LOG_FORMATS:
        raise UsageError(f"format: {fmt!r} is not one of {', '.join(LOG_FORMATS)}", setting="format")
    if fmt == "dataflash":
        from ._dataflash import read_dataflash as reader
    elif fmt == "ulog":
        from ._ulog import read_ulog as reader
    elif fmt == "rosbag":
        from ._rosbag import read_rosbag as reader
    elif fmt == "hdf5":
        from ._tables import read_hdf5 as reader
    elif fmt == "netcdf":
        from ._tables import read_netcdf as reader
    else:
        from ._tables import read_parquet as reader
    streams = dict(streams or {})
    if streams.get("mag", "").lower() == "all":
        raise UsageError(
            "streams mag=all: a table holds one compass; calibrate_compasses (seamag compasses LOG) reads "
            "every compass of a log, or name one (mag=MAG[1], mag=sensor_mag:1)",
            setting="streams",
        )
    position = streams.pop("position", None)
    if position is not None and position.lower() != "trim":
        raise UsageError(
            f"streams position={position}: the only choice is position=trim (or leave it out)", setting="streams"
        )
    record = reader(str(p), streams=streams)
    record.trim_to_position = position is not None
    return record


def log_compasses(path: str | Path, *, format: str | None = None) -> list[str]:
    """Every compass of a log, each as the ``streams mag=`` choice that reads it.

    Parameters
    ----------
    path : str or Path
        An ArduPilot DataFlash or PX4 ULog file (the formats that log several compasses).
    format : str, optional
        As for :func:`read_log`.

    Returns
    -------
    list of str
        ``MAG[0]``, ``MAG[1]`` … (DataFlash), ``sensor_mag:0``, ``vehicle_magnetometer:1`` … (ULog).

    Raises
    ------
    seamag.errors.UsageError
        Another format (one magnetometer per file: choose it with streams mag=).
    seamag.errors.InputDataError
        A log without a magnetometer.
    """
    p = Path(path)
    fmt = format or detect_log_format(p) or _EXTENSIONS.get(p.suffix.lower())
    if fmt == "dataflash":
        lister = dataflash_compasses
    elif fmt == "ulog":
        lister = ulog_compasses
    else:
        raise UsageError(
            f"{path}: every compass of a log is read from ArduPilot and PX4 logs; name this file's with streams mag=",
            setting="streams",
        )
    found = lister(str(p))
    if not found:
        raise InputDataError(f"{path}: no magnetometer messages in the log", setting="streams")
    return found


def log_table(path: str | Path, *, format: str | None = None, streams: dict[str, str] | None = None):
    """A log as one table on the magnetometer's timestamps.

    Parameters
    ----------
    path, format, streams :
        As for :func:`read_log`.

    Returns
    -------
    columns : dict of str to ndarray
        ``t`` (s) or ``time`` (ISO, UTC), ``mag_x_nT, mag_y_nT, mag_z_nT`` (or the file's
        unit), ``roll, pitch, heading`` (deg) when the log has an attitude, ``lat, lon``
        (deg) and ``depth`` (m, positive down) when it has position fixes over every sample,
        then the state columns (``bat_current_A``, ``rcou_1``, ``temperature``...).
    notes : list of str
        What was read, converted, undone and dropped.
    """
    record = read_log(path, format=format, streams=streams)
    cols, notes = synchronise(record)
    if next(iter(cols.values())).size == 0:
        raise InputDataError(f"{path}: no magnetometer sample lies inside every stream; see streams", setting="streams")
    return cols, notes


def convert_log(
    path: str | Path,
    output: str | Path,
    *,
    format: str | None = None,
    streams: dict[str, str] | None = None,
    overwrite: bool = False,
):
    """Write a log as the CSV seamag reads (``seamag convert LOG -o OUT.csv``).

    The notes go into ``#`` comment lines above the header.

    Returns
    -------
    columns : dict of str to ndarray
    notes : list of str
    """
    from ..._version import __version__
    from .._writing import write_table

    cols, notes = log_table(path, format=format, streams=streams)
    comments = [f"converted by seamag {__version__} from {Path(path).name}"] + notes
    write_table(output, cols, overwrite=overwrite, comments=comments)
    return cols, notes


@contextlib.contextmanager
def converted_log(
    path: str | Path, *, format: str | None = None, streams: dict[str, str] | None = None
) -> Iterator[tuple[Path, list[str]]]:
    """The log converted into a temporary CSV (removed on exit): what ``calibrate`` and ``apply`` read.

    Parameters
    ----------
    path, format, streams :
        As for :func:`read_log`.

    Yields
    ------
    csv : Path
        The CSV, named after the log (``dive.bin.csv``) in a temporary folder.
    notes : list of str
        What the conversion read, converted, undone and dropped (also its ``#`` comments).
    """
    import tempfile

    from .._writing import write_table

    cols, notes = log_table(path, format=format, streams=streams)
    with tempfile.TemporaryDirectory(prefix="seamag-log-") as tmp:
        csv = Path(tmp) / (Path(path).name + ".csv")
        write_table(csv, cols, comments=[f"converted from {Path(path).name}"] + notes)
        yield csv, notes


def read_log_survey(path: str | Path, *, format: str | None = None, streams: dict[str, str] | None = None, **read):
    """A log read as :func:`seamag.io.read_table` reads a CSV: what ``seamag calibrate LOG`` uses.

    The log goes through :func:`converted_log` into a temporary CSV that ``read_table``
    reads with ``read`` (``columns=``, ``units=``, ``allow_missing=``), so a log and
    its converted CSV give the same :class:`~seamag.io.Survey`; its ``path`` is the
    log and ``sha256`` the log file's bytes (a ROS 2 bag folder: its files' names and
    bytes, in name order). Read its state columns with the same ``streams``
    (:func:`seamag.io._named.read_named_columns`) to get the same rows.

    Returns
    -------
    seamag.io.Survey
    """
    import dataclasses
    import logging

    from .._reading import read_table

    streams = dict(streams or {})
    with converted_log(path, format=format, streams=streams) as (csv, notes):
        for note in notes:
            logging.getLogger("seamag").info("%s: %s", path, note)
        survey = read_table(csv, **read)
    return dataclasses.replace(survey, path=Path(path), sha256=log_sha256(path))


def log_sha256(path: str | Path) -> str | None:
    """SHA-256 of a log's bytes (a ROS 2 bag folder: its files' names and bytes, in name order); None if absent."""
    import hashlib

    p = Path(path)
    files = [p] if p.is_file() else sorted(f for f in p.rglob("*") if f.is_file()) if p.is_dir() else []
    h = hashlib.sha256()
    for f in files:
        if p.is_dir():  # a ROS 2 bag folder: each file's name (inside the folder) then its bytes
            h.update(f.relative_to(p).as_posix().encode() + b"\0")
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest() if files else None


@contextlib.contextmanager
def record_table(
    path: str | Path,
    *,
    streams: str | None = None,
    delimiter: str | None = None,
    decimal: str = ".",
    fitted_streams: str | None = None,
) -> Iterator[tuple[str, str | None, str]]:
    """The delimited table a command reads for ``path``: the file itself, or a log converted to CSV.

    What ``seamag apply`` and ``seamag report`` read (``calibrate`` reads logs by
    :func:`read_log_survey`, the same conversion). Errors raised inside name ``path``, not the
    temporary CSV.

    Parameters
    ----------
    path : str or Path
        A delimited table, a log, or a ROS 2 bag folder.
    streams : str, optional
        ``--streams ROLE=NAME,...`` (logs only: a usage error otherwise).
    delimiter, decimal : str
        ``--delimiter``, ``--decimal`` (delimited tables only: a usage error for a log).
    fitted_streams : str, optional
        The ``--streams`` the calibration was fitted with (its provenance): a log's default.

    Yields
    ------
    table : str
        The path to read.
    delimiter, decimal : str
        The layout to read it with.
    """
    if detect_log_format(path) is None:
        if streams is not None:
            raise UsageError(
                f"streams is for logs; {path} reads as a delimited table (see columns)", setting=("streams", "columns")
            )
        if Path(path).is_dir():
            raise UsageError(f"{path} is a folder, not a record file (a ROS 2 bag folder holds a metadata.yaml)")
        yield str(path), delimiter, decimal
        return
    if delimiter is not None or decimal != ".":
        raise UsageError(
            "delimiter and decimal are for delimited text; a log says its own layout", setting=("delimiter", "decimal")
        )
    import logging

    if streams is None and fitted_streams:
        logging.getLogger("seamag").info("%s: the streams the calibration was fitted with: %s", path, fitted_streams)
        streams = fitted_streams

    with converted_log(path, streams=parse_streams(streams)) as (csv, notes):
        for note in notes:
            logging.getLogger("seamag").info("%s: %s", path, note)
        try:
            yield str(csv), None, "."
        except (InputDataError, UsageError) as exc:  # name the log, not its temporary CSV
            text = str(exc).replace(str(csv), str(path))
            if "no column" in text:
                text += "; streams picks a log's columns (seamag convert LOG lists them)"
                raise exc.reworded(text, setting="streams") from None
            raise exc.reworded(text) from None
