"""The CSV reader's and writer's pyarrow paths give exactly what the Python/numpy paths give (issue 22).

Blocks of 2 048 lines or more are parsed by pyarrow's CSV reader and their new float cells
formatted by pyarrow's cast when pyarrow is installed; the output must be byte for byte what
the numpy/``repr`` paths write, and every cell pyarrow refuses must fall back to them.
"""

from __future__ import annotations

import numpy as np
import pytest

from seamag.io import append_columns, iter_chunks, read_table
from support.internals import _Layout
from support.internals import cells_module as _cells
from support.internals import writing_module as _writing

pytest.importorskip("pyarrow")

EDGE = [0.0, -0.0, 1.0, -5.0, 100.0, 1e-4, 9.999e-5, 1e-5, 5e-324, 1e10, 9999999999.5, 1e16, 1.7976931348623157e308]
EDGE += [float("nan"), float("inf"), float("-inf"), 0.1, 2.5e-4, 123456789.123, -37023.263052118135]


def _values(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    v = rng.normal(size=n) * 10.0 ** rng.integers(-8, 20, n)
    v[: len(EDGE)] = EDGE
    v[len(EDGE) : len(EDGE) + 200] = np.round(v[len(EDGE) : len(EDGE) + 200])  # whole numbers
    return v


@pytest.mark.parametrize("decimal", [".", ","])
def test_arrow_tails_are_the_python_cells(decimal):
    cols = [_values(5000, seed) for seed in range(4)]
    fast = _writing._row_tails(cols, 5000, None, ";", decimal)
    assert fast is not None
    cells = [_writing._format_column(k, c, 5000, None, ";") for k, c in zip("abcd", cols)]
    if decimal == ",":
        cells = [[c.replace(".", ",") for c in col] for col in cells]
    assert fast.strings() == [";" + ";".join(row) for row in zip(*cells)]


def test_arrow_tails_leave_what_they_cannot_format_to_python():
    v = _values(5000, 1)
    assert _writing._row_tails([v], 100, None, ",", ".") is None  # a small chunk
    assert _writing._row_tails([v], 5000, "%.3f", ",", ".") is None  # a printf format
    assert _writing._row_tails([np.arange(5000)], 5000, None, ",", ".") is None  # not floats
    assert _writing._row_tails([v[:10]], 5000, None, ",", ".") is None  # the wrong length: Python's error


def test_arrow_numbers_read_what_loadtxt_reads_and_refuse_what_it_refuses(tmp_path):
    rng = np.random.default_rng(3)
    data = np.column_stack([np.arange(3000) * 0.1, rng.normal(size=(3000, 3)) * 30000, rng.normal(size=3000)])
    cells = [[repr(float(v)) for v in row] for row in data.tolist()]
    cells[5][1], cells[6][2], cells[7][3], cells[8][1] = "nan", " 1.5", "+1", "1."
    text = "".join(",".join(row) + "\n" for row in cells)
    path = tmp_path / "d.csv"
    path.write_text("t,x,y,z,w\n" + text)
    lay = _Layout(
        name="d.csv", path=path, delim=",", k=5, header=["t", "x", "y", "z", "w"], header_line=1,
        roles={"t": 0, "x": 1, "y": 2, "z": 3}, column_units={}, time_kind="numeric",
        num_roles=("t", "x", "y", "z"), num_idx=(0, 1, 2, 3),
    )  # fmt: skip
    block = text.encode()
    fast = _cells._arrow_numbers(block, 3000, lay, [0, 1, 2, 3])
    slow = np.loadtxt(block.decode().splitlines(), delimiter=",", usecols=[0, 1, 2, 3])
    np.testing.assert_array_equal(fast, slow)
    reference = _cells._parse_python(block, 2, 0, lay)  # the reference parser, cell by cell
    np.testing.assert_array_equal(fast, reference.values)
    for bad in ("", "1_0", "0x10", "1d5", "1,5"):
        broken = block.replace(b"\n", f"\n0,{bad},1,2,3\n".encode(), 1)
        assert _cells._arrow_numbers(broken, 3001, lay, [0, 1, 2, 3]) is None, bad


@pytest.mark.parametrize("eol", ["\n", "\r\n"])
@pytest.mark.parametrize("final", [True, False])
@pytest.mark.parametrize("missing", [False, True])
def test_apply_writes_the_same_bytes_with_and_without_pyarrow(tmp_path, monkeypatch, eol, final, missing):
    rng = np.random.default_rng(5)
    n = 7000
    data = np.column_stack([np.arange(n) * 0.1, rng.normal(size=(n, 3)) * 30000])
    lines = ["t,x,y,z"] + [",".join(f"{v:.4f}" for v in row) for row in data]
    if missing:  # a row written with empty new cells, in the first and the last chunk
        lines[10], lines[-2] = "1.0,,2.0,3.0", "699.9,1.0,2.0,"
    path = tmp_path / "in.csv"
    path.write_bytes((eol.join(lines) + (eol if final else "")).encode())

    def compute(chunk):
        b = chunk.b * [1.01, 0.99, 1.0] - [5.0, -3.0, 2.0]
        return {"x_cal": b[:, 0], "y_cal": b[:, 1], "z_cal": b[:, 2], "f_cal": np.linalg.norm(b, axis=1)}

    append_columns(path, tmp_path / "fast.csv", compute, chunk_rows=3000, allow_missing=missing)
    monkeypatch.setattr(_writing, "_ARROW_ROWS", 10**9)
    monkeypatch.setattr(_cells, "_ARROW_LINES", 10**9)
    append_columns(path, tmp_path / "slow.csv", compute, chunk_rows=3000, allow_missing=missing)
    assert (tmp_path / "fast.csv").read_bytes() == (tmp_path / "slow.csv").read_bytes()
    chunks = list(iter_chunks(path, chunk_rows=2500, allow_missing=missing))
    assert [c.n_rows_read for c in chunks] == [2500, 2500, 2000]
    whole = read_table(path, allow_missing=missing)
    np.testing.assert_array_equal(np.concatenate([c.b for c in chunks]), whole.b)
    assert len(whole.b) == n - 2 * missing


# --------------------------------------------------------------------------------------------
# The reader's and the writer's threads (issue 22): same bytes, same errors, in the same order
# --------------------------------------------------------------------------------------------


def _survey_file(path, n=15_000, bad_line=None, seed=11):
    rng = np.random.default_rng(seed)
    data = np.column_stack([np.arange(n) * 0.01, rng.normal(size=(n, 3)) * 30000, rng.normal(size=n)])
    lines = ["t,x,y,z,w"] + [",".join(f"{v:.3f}" for v in row) for row in data]
    if bad_line is not None:
        lines[bad_line] = "1.0,2.0,oops,4.0,5.0"
    path.write_text("\n".join(lines) + "\n")
    return data


def _compute(chunk):
    b = chunk.b * [1.01, 0.99, 1.0] - [5.0, -3.0, 2.0]
    return {"x_cal": b[:, 0], "y_cal": b[:, 1], "z_cal": b[:, 2], "f_cal": np.linalg.norm(b, axis=1)}


def _helpers_alive():
    import threading

    return [t.name for t in threading.enumerate() if t.name.startswith("seamag-")]


def test_threads_write_what_one_thread_writes_and_end_with_the_call(tmp_path, monkeypatch):
    src = tmp_path / "in.csv"
    _survey_file(src)
    append_columns(src, tmp_path / "fast.csv", _compute, chunk_rows=2500)
    assert _helpers_alive() == []
    monkeypatch.setattr(_writing, "_ARROW_ROWS", 10**9)  # repr, on the main thread
    monkeypatch.setattr(_cells, "_ARROW_LINES", 10**9)  # loadtxt, on the main thread
    append_columns(src, tmp_path / "slow.csv", _compute, chunk_rows=2500)
    assert (tmp_path / "fast.csv").read_bytes() == (tmp_path / "slow.csv").read_bytes()


def _slow_writes(monkeypatch):
    """The writer's thread made slow, so that the main thread is always blocks ahead of it."""
    import contextlib
    import time

    real = _writing.atomic_write

    class Slow:
        def __init__(self, fh):
            self.fh = fh

        def write(self, data):
            time.sleep(0.02)
            return self.fh.write(data)

    @contextlib.contextmanager
    def slow(path, **kw):
        with real(path, **kw) as fh:
            yield Slow(fh)

    monkeypatch.setattr(_writing, "atomic_write", slow)


def test_a_compute_that_reuses_its_arrays_still_gets_each_chunk_written(tmp_path, monkeypatch):
    src = tmp_path / "in.csv"
    data = _survey_file(src, n=9000)
    out = {k: np.empty(3000) for k in ("a", "b")}
    _slow_writes(monkeypatch)

    def reuse(chunk):  # fills the same arrays for every chunk, as a careful caller might
        out["a"][:] = chunk.b[:, 0] + 0.5
        out["b"][:] = chunk.b[:, 1] * 2.0
        return out

    append_columns(src, tmp_path / "o.csv", reuse, chunk_rows=3000)
    got = np.loadtxt(tmp_path / "o.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(got[:, 5], data[:, 1].round(3) + 0.5)
    np.testing.assert_array_equal(got[:, 6], data[:, 2].round(3) * 2.0)


def test_a_bad_cell_ahead_is_the_same_error_and_leaves_nothing(tmp_path):
    from seamag.errors import InputDataError

    src = tmp_path / "in.csv"
    _survey_file(src, bad_line=11_000)
    with pytest.raises(InputDataError, match=r"line 11001 \(row 11000\), column 'y': cannot read 'oops'"):
        append_columns(src, tmp_path / "o.csv", _compute, chunk_rows=2500)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.csv"] and _helpers_alive() == []


def test_compute_failing_stops_the_reader(tmp_path):
    src = tmp_path / "in.csv"
    _survey_file(src)
    calls = []

    def failing(chunk):
        calls.append(len(chunk))
        if len(calls) == 2:
            raise ZeroDivisionError("the second chunk")
        return _compute(chunk)

    with pytest.raises(ZeroDivisionError, match="the second chunk"):
        append_columns(src, tmp_path / "o.csv", failing, chunk_rows=2500)
    assert calls == [2500, 2500]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.csv"] and _helpers_alive() == []


def test_a_write_that_fails_is_the_error_even_when_a_later_block_is_bad(tmp_path, monkeypatch):
    import contextlib
    import errno
    import time

    from seamag.errors import SystemEnvironmentError

    src = tmp_path / "in.csv"
    _survey_file(src, bad_line=6_000)  # the third block of 2 500 lines
    real = _writing.atomic_write

    class Full:
        def __init__(self, fh):
            self.fh, self.written = fh, 0

        def write(self, data):
            self.written += len(data)
            if self.written > 300_000:  # within the second block, after the reader met the third
                time.sleep(0.3)
                raise OSError(errno.ENOSPC, "No space left on device")
            return self.fh.write(data)

    @contextlib.contextmanager
    def full_disk(path, **kw):
        with real(path, **kw) as fh:
            yield Full(fh)

    monkeypatch.setattr(_writing, "atomic_write", full_disk)
    with pytest.raises(SystemEnvironmentError, match="no space left"):
        append_columns(src, tmp_path / "o.csv", _compute, chunk_rows=2500)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.csv"] and _helpers_alive() == []


@pytest.mark.parametrize("delimiter", [",", ";", "\t", "whitespace"])
def test_write_table_writes_the_python_bytes_through_pyarrow(tmp_path, monkeypatch, delimiter):
    """convert's writer (issue 22): pyarrow formats floats and integers; every byte is what Python writes."""
    from seamag.io import write_table

    n = 5000
    rng = np.random.default_rng(8)
    cols = {
        "t": np.arange(n) * 0.01,
        "x": _values(n, 2),
        "seq": rng.integers(-(2**62), 2**62, n),
        "u8": rng.integers(0, 255, n).astype(np.uint8),
        "u64": np.arange(n, dtype=np.uint64) + np.uint64(2**64 - n),  # beyond int64's range
        "ok": rng.random(n) > 0.5,
        "time": np.datetime64("2024-05-01T12:00:00", "ns") + np.arange(n) * np.timedelta64(1, "ms"),
    }
    cols["time"][3] = np.datetime64("NaT")
    if delimiter != "whitespace":
        cols["text"] = np.array([f'a{i % 7}, "q"' if i % 3 else f"b{i}" for i in range(n)])
    write_table(tmp_path / "fast.csv", cols, delimiter=delimiter, comments=["from a test"])
    monkeypatch.setattr(_writing, "_ARROW_ROWS", 10**9)
    write_table(tmp_path / "slow.csv", cols, delimiter=delimiter, comments=["from a test"])
    assert (tmp_path / "fast.csv").read_bytes() == (tmp_path / "slow.csv").read_bytes()


def test_write_table_on_two_threads_writes_the_parts_in_order_and_raises_the_first_error(tmp_path, monkeypatch):
    from seamag.errors import UsageError
    from seamag.io import write_table

    n = 3 * _writing._TABLE_ROWS + 123  # four parts: two formatted on the writer's thread
    cols = {"t": np.arange(n) * 0.01, "x": _values(n, 4), "seq": np.arange(n)}
    write_table(tmp_path / "fast.csv", cols)
    monkeypatch.setattr(_writing, "_ARROW_ROWS", 10**9)
    write_table(tmp_path / "slow.csv", cols)
    assert (tmp_path / "fast.csv").read_bytes() == (tmp_path / "slow.csv").read_bytes()
    monkeypatch.undo()
    text = np.array(["ok"] * n, dtype=object)
    text[_writing._TABLE_ROWS - 1] = "first\nbreak"  # the last row of the first part (the writer's)
    text[_writing._TABLE_ROWS + 1] = "second\nbreak"  # the second part (the main thread's)
    with pytest.raises(UsageError, match="first"):
        write_table(tmp_path / "bad.csv", {"t": cols["t"], "note": text})
    assert not (tmp_path / "bad.csv").exists() and _helpers_alive() == []


@pytest.mark.skipif(not hasattr(__import__("os"), "mkfifo"), reason="needs FIFOs")
def test_pipes_are_read_and_written_on_the_main_thread(tmp_path):
    """A read from a pipe or a write into one may wait for ever: no helper thread, so an interrupt never waits."""
    import os
    import threading

    src = tmp_path / "in.csv"
    _survey_file(src, n=6000)
    seen = []

    def compute(chunk):
        seen.append(sorted(_helpers_alive()))
        return _compute(chunk)

    append_columns(src, tmp_path / "file.csv", compute, chunk_rows=2500)
    assert seen[0] == ["seamag-read", "seamag-write"]  # a regular file, both ways
    fifo_in, fifo_out = tmp_path / "in.fifo", tmp_path / "out.fifo"
    os.mkfifo(fifo_in)
    os.mkfifo(fifo_out)
    got = bytearray()
    feed = threading.Thread(target=lambda: fifo_in.write_bytes(src.read_bytes()), daemon=True)
    drain = threading.Thread(target=lambda: got.extend(fifo_out.read_bytes()), daemon=True)
    feed.start()
    drain.start()
    seen.clear()
    append_columns(fifo_in, fifo_out, compute, chunk_rows=2500)
    drain.join(10)
    assert seen and all(s == [] for s in seen)
    assert bytes(got) == (tmp_path / "file.csv").read_bytes()
