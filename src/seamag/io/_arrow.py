"""numpy ↔ pyarrow arrays over their buffers, without pyarrow's pandas shim (issue 22).

``pyarrow.array(ndarray)``, ``pyarrow.array(list)`` and ``Array.to_numpy()`` first ask pyarrow's
lazy pandas shim whether the object is a pandas one, and the shim imports pandas if it is
installed: 0.8 s on the shared 2-core machine, paid by every ``seamag calibrate`` or ``apply`` of a
CSV long enough for the pyarrow paths (and by each batch worker), more than the rest of a
36 000-sample calibration. These functions build and read the arrays from their buffers instead
(``Array.from_buffers``, ``numpy.frombuffer``): the same arrays, zero-copy where the layout allows,
and pandas is never imported. ``tests/test_startup.py`` reads and applies a long CSV and checks.

pyarrow is imported where they run (an optional dependency: the ``logs`` and ``test`` extras).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

__all__ = [
    "arrow_floats", "arrow_ints", "arrow_mask", "arrow_scalar", "arrow_strings", "arrow_times", "numpy_values",
    "python_handles_signals",
]  # fmt: skip


@functools.cache
def python_handles_signals() -> None:
    """Leave Ctrl-C to Python's handler: pyarrow's own interruption of long operations off, once per process.

    For the length of a ``read_csv`` on the main thread, pyarrow replaces the SIGINT handler with
    its own and turns a Ctrl-C into a cancelled read; the CSV reader took that for a block pyarrow
    cannot read and parsed it again by the reference parser, so the interrupt was lost (one
    ``apply`` from a FIFO in 5 to 40 ran on: ``tests/test_outputs.py``). seamag's reads are of at
    most one block (25 000 lines, milliseconds), so Python's handler stops the command as soon.
    """
    import pyarrow as pa  # lazy: optional

    pa.enable_signal_handlers(False)


def arrow_floats(values: np.ndarray):
    """A pyarrow ``float64`` array over ``values`` (1-D, copied only if not contiguous float64; no nulls)."""
    import pyarrow as pa  # lazy: optional

    a = np.ascontiguousarray(values, dtype=np.float64)
    return pa.Array.from_buffers(pa.float64(), a.shape[0], [None, pa.py_buffer(a)])


def arrow_ints(values: np.ndarray):
    """A pyarrow ``int64`` (``uint64`` for unsigned values) array over ``values`` (1-D integers; no nulls)."""
    import pyarrow as pa  # lazy: optional

    unsigned = np.asarray(values).dtype.kind == "u"
    a = np.ascontiguousarray(values, dtype=np.uint64 if unsigned else np.int64)
    return pa.Array.from_buffers(pa.uint64() if unsigned else pa.int64(), a.shape[0], [None, pa.py_buffer(a)])


def arrow_times(values: np.ndarray):
    """A pyarrow ``timestamp[ns]`` array of ``datetime64`` values (no NaT)."""
    import pyarrow as pa  # lazy: optional

    a = np.ascontiguousarray(values, dtype="datetime64[ns]").view(np.int64)
    return pa.Array.from_buffers(pa.timestamp("ns"), a.shape[0], [None, pa.py_buffer(a)])


def arrow_mask(mask: np.ndarray):
    """A pyarrow ``bool`` array of a 1-D boolean mask (arrow's bits are least significant first)."""
    import pyarrow as pa  # lazy: optional

    m = np.asarray(mask, dtype=bool)
    bits = np.packbits(m, bitorder="little")
    return pa.Array.from_buffers(pa.bool_(), m.shape[0], [None, pa.py_buffer(bits)])


def arrow_strings(texts: Sequence[str]):
    """A pyarrow ``string`` array of ``texts`` (UTF-8; no nulls)."""
    import pyarrow as pa  # lazy: optional

    return _variable(pa.string(), [t.encode("utf-8") for t in texts])


def arrow_scalar(value: str | bytes):
    """A pyarrow ``string`` (or, for bytes, ``binary``) scalar: what a compute function takes for a literal.

    A Python literal given to a compute function, or ``pyarrow.scalar``, goes through the pandas shim too.
    """
    import pyarrow as pa  # lazy: optional

    if isinstance(value, bytes):
        return _variable(pa.binary(), [value])[0]
    return _variable(pa.string(), [value.encode("utf-8")])[0]


def _variable(kind, encoded: list[bytes]):
    import pyarrow as pa  # lazy: optional

    offsets = np.zeros(len(encoded) + 1, dtype=np.int32)
    np.cumsum([len(e) for e in encoded], out=offsets[1:])
    data = b"".join(encoded)
    return pa.Array.from_buffers(kind, len(encoded), [None, pa.py_buffer(offsets), pa.py_buffer(data)])


def numpy_values(column) -> np.ndarray:
    """The values of a pyarrow numeric or timestamp array (or chunked array) as numpy, nulls refused.

    One chunk is returned as a read-only view of its buffer; several are concatenated. A
    ``timestamp`` column comes back as ``datetime64`` of its unit. Raises ``ValueError`` for a column
    with nulls or of another type (the caller decides what that means for its file).
    """
    import pyarrow as pa  # lazy: optional

    chunks = column.chunks if isinstance(column, pa.ChunkedArray) else [column]
    kind = column.type
    if pa.types.is_timestamp(kind):
        dtype = np.dtype(f"datetime64[{kind.unit}]")
    elif pa.types.is_floating(kind):
        dtype = np.dtype(f"<f{kind.bit_width // 8}")
    elif pa.types.is_integer(kind):
        dtype = np.dtype(f"<{'i' if pa.types.is_signed_integer(kind) else 'u'}{kind.bit_width // 8}")
    else:
        raise ValueError(f"not a numeric column ({kind})")
    parts = []
    for chunk in chunks:
        if chunk.null_count:
            raise ValueError(f"{chunk.null_count} missing values")
        buffer = chunk.buffers()[1]
        if buffer is None:
            parts.append(np.empty(0, dtype=dtype))
            continue
        parts.append(np.frombuffer(buffer, dtype=dtype, count=len(chunk), offset=chunk.offset * dtype.itemsize))
    if not parts:
        return np.empty(0, dtype=dtype)
    return parts[0] if len(parts) == 1 else np.concatenate(parts)
