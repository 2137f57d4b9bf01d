"""The one reader of ``start,end`` window files (seamag.io._windows), for --windows and segments."""

from __future__ import annotations

import numpy as np
import pytest

from seamag.errors import InputDataError, UsageError
from seamag.estimators._ellipsoid import read_segments
from seamag.io._windows import TimeWindow, read_windows, window_mask


def test_windows_file_with_comments_and_actions(tmp_path):
    p = tmp_path / "w.csv"
    p.write_text("# manoeuvres\nstart, end, action\n0,10,include   # spin\n\n20,40,include\n25,30\n")
    ws = read_windows(p)
    assert ws == [TimeWindow(0, 10, "include"), TimeWindow(20, 40, "include"), TimeWindow(25, 30, "exclude")]
    t = np.arange(0, 50, 5.0)
    assert window_mask(t, ws).tolist() == [True, True, False, False, True, False, True, True, False, False]


@pytest.mark.parametrize(
    ("text", "error", "words"),
    [
        ("", InputDataError, "the windows file is empty"),
        ("begin,stop\n0,1\n", InputDataError, "line 1: header must name 'start' and 'end'"),
        ("start,end\n0,x\n", InputDataError, "line 2: cannot read start/end as numbers"),
        ("start,end\n5,4\n", InputDataError, "line 2: end (4.0) must be after start (5.0)"),
        ("start,end,action\n0,4,keep\n", InputDataError, "action must be 'include' or 'exclude', not 'keep'"),
        ("start,end\n", InputDataError, "no windows after the header"),
    ],
)
def test_bad_windows_files(tmp_path, text, error, words):
    p = tmp_path / "w.csv"
    p.write_text(text)
    with pytest.raises(error) as info:
        read_windows(p)
    assert str(info.value).startswith(f"{p}: ") and words in str(info.value)


def test_missing_windows_file_is_a_usage_error(tmp_path):
    with pytest.raises(UsageError, match="no such windows file"):
        read_windows(tmp_path / "nope.csv")
    with pytest.raises(UsageError, match="is a folder"):
        read_windows(tmp_path)


def test_segments_files_go_through_the_same_reader(tmp_path):
    p = tmp_path / "seg.csv"
    p.write_text("# two turns\nstart,end\n0,500\n500,900\n")
    assert read_segments(p, 900) == [(0, 500), (500, 900)]
    p.write_text("start,end\n0,500\n500,x9\n")
    with pytest.raises(InputDataError, match=r"seg\.csv: line 3: cannot read start/end as numbers"):
        read_segments(p, 900)
