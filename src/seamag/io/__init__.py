"""Readers and writers (one module per format)."""

from ._atomic import atomic_write, check_writable
from ._columns import parse_columns
from ._outputs import plan_outputs
from ._reading import Survey, iter_chunks, read_table
from ._writing import AppendResult, append_columns, write_table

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
