"""Readers and writers (one module per format)."""

from ._atomic import atomic_write, check_writable
from ._delimited import (
    AppendResult,
    Survey,
    append_columns,
    iter_chunks,
    parse_columns,
    read_table,
    write_table,
)
from ._outputs import plan_outputs

__all__ = [
    "atomic_write",
    "check_writable",
    "plan_outputs",
    "AppendResult",
    "Survey",
    "append_columns",
    "iter_chunks",
    "parse_columns",
    "read_table",
    "write_table",
]
