"""Live calibration: the recursive estimator, the stopping rule, and ``seamag live`` over a pty.

Tolerance stated here and in docs/acquisition.md: on the same data, the live estimate
(recursive least squares on the linear ellipsoid form) and the batch Levenberg–Marquardt
estimate correct every reading to within 0.5 nT of each other (measured: ~0.01 nT with the
simulator's 3 nT noise); both are within 1 nT of the truth in the offset.
"""

import json
import os
import sys
import threading
import time

import numpy as np
import pytest

import seamag
from seamag.acquisition import (
    DirectionCoverage,
    LiveCalibration,
    SensorConfig,
    corrupt_stream,
    encode_frames,
    nt_to_codes,
    read_frames,
    run_live,
)
from seamag.cli import main

LIVE_VS_BATCH_NT = 0.5


def _sim_stream(scenario, seed, duration, rate, corrupt=0.0):
    from support.internals import simulate_module as sim_mod

    sim = sim_mod.simulate(scenario, seed=seed, duration_s=duration, rate_hz=rate)
    codes, _ = nt_to_codes(sim.b_raw, SensorConfig())
    data = encode_frames(np.arange(codes.shape[0]), np.rint(sim.columns["t"] * 1e6).astype(np.uint64), codes)
    if corrupt:
        data, _ = corrupt_stream(data, corrupt, np.random.default_rng(seed))
    return sim, data


def _feed_in_pieces(session, data, seed=0):
    rng = np.random.default_rng(seed)
    i = 0
    while i < len(data):
        k = int(rng.integers(1, 700))
        session.feed(data[i : i + k])
        i += k


def test_coverage_cells_are_equal_area():
    rng = np.random.default_rng(0)
    u = rng.normal(size=(200_000, 3))
    counts = np.bincount(DirectionCoverage().cell_of(u), minlength=72)
    assert counts.size == 72 and counts.min() > 0.93 * counts.mean() and counts.max() < 1.07 * counts.mean()


def test_recursive_fit_equals_batch_lm_on_a_tumble():
    sim, data = _sim_stream("tumble", 2, 300, 10, corrupt=0.01)
    session = LiveCalibration(reference=float(sim.reference.mean()))
    _feed_in_pieces(session, data)
    s = session.status()
    assert s.converged, s.message
    assert s.coverage > 0.9
    cal = seamag.calibrate(session.b, reference=float(sim.reference.mean()))
    diff = np.linalg.norm(cal.apply(session.b) - (session.b - s.offset) @ s.matrix.T, axis=1)
    assert diff.max() < LIVE_VS_BATCH_NT
    assert np.allclose(s.offset, sim.truth["h"], atol=1.0)


def test_level_spin_is_not_enough():
    sim, data = _sim_stream("paper-spin", 3, 600, 5)
    session = LiveCalibration(reference=float(sim.reference.mean()))
    _feed_in_pieces(session, data)
    s = session.status()
    assert not s.converged and s.coverage < 0.5 and "keep turning" in s.message


def test_without_reference_the_matrix_has_unit_determinant():
    _, data = _sim_stream("tumble", 4, 200, 10)
    session = LiveCalibration()
    session.feed(data)
    assert np.linalg.det(session.status().matrix) == pytest.approx(1.0, rel=1e-9)


def test_recording_survives_an_estimator_failure(tmp_path, monkeypatch):
    _, data = _sim_stream("tumble", 5, 30, 10)
    pieces = [data[i : i + 500] for i in range(0, len(data), 500)]
    session = LiveCalibration()

    def broken(_chunk):
        raise RuntimeError("boom")

    monkeypatch.setattr(session, "feed", broken)

    def read(_n):
        if not pieces:
            raise OSError("gone")
        return pieces.pop(0)

    with open(tmp_path / "rec.bin", "wb") as rec:
        reason = run_live(read, session, record=rec)
    assert reason.startswith("port closed") and (tmp_path / "rec.bin").read_bytes() == data


@pytest.mark.skipif(sys.platform == "win32", reason="needs a pseudo-terminal")
def test_seamag_live_over_a_pty(tmp_path, capsys):
    pytest.importorskip("serial")
    import tty

    sim, data = _sim_stream("tumble", 6, 300, 20, corrupt=0.01)  # 6000 frames, 138 kB
    ref = float(sim.reference.mean())
    master, slave = os.openpty()
    tty.setraw(slave)
    rec, cal_path = tmp_path / "rec.bin", tmp_path / "cal.json"
    done = {}

    def writer():
        # pyserial flushes the input queue when it opens the port; the record file is created
        # after the port is open, so wait for it before sending.
        t0 = time.monotonic()
        while not rec.exists() and time.monotonic() - t0 < 28:  # a hang guard: the run's own --duration
            time.sleep(0.01)
        rng = np.random.default_rng(0)
        i = 0
        while i < len(data):  # ~75× real time, in odd-sized pieces that split frames
            k = int(rng.integers(1, 400))
            os.write(master, data[i : i + k])
            i += k
            time.sleep(k / len(data) * 4.0)
        while rec.stat().st_size < len(data) and time.monotonic() - t0 < 25:
            time.sleep(0.02)
        done["written"] = i
        os.close(master)  # the port goes away: seamag live stops

    th = threading.Thread(target=writer, daemon=True)
    th.start()
    t_start = time.monotonic()
    code = main(
        [
            "live",
            "--port",
            os.ttyname(slave),
            "--record",
            str(rec),
            "--reference",
            str(ref),
            "--duration",
            "28",
            "-o",
            str(cal_path),
            "--json",
        ]
    )
    th.join(5)
    os.close(slave)
    out, err = capsys.readouterr()
    assert code == 0, err
    assert time.monotonic() - t_start < 30
    assert rec.read_bytes() == data  # byte-complete recording
    result = json.loads(out)
    assert result["stop_reason"].startswith("port closed")
    live = result["live"]
    assert live["converged"] and live["coverage"] > 0.9
    assert "coverage" in err  # plain progress lines on stderr
    # The live estimate converges to the batch lm estimate of the same (recorded) data.
    cols, stats = read_frames(rec)
    assert live["samples"] == stats.frames and live["decode"]["dropped"] == stats.dropped > 0
    b = np.column_stack([cols[k] for k in "xyz"])
    batch = seamag.calibrate(b, reference=ref)
    w, h = np.array(live["matrix"]), np.array(live["offset"])
    assert np.linalg.norm(batch.apply(b) - (b - h) @ w.T, axis=1).max() < LIVE_VS_BATCH_NT
    assert result["live_vs_batch_max_nt"] < LIVE_VS_BATCH_NT
    saved = seamag.load_calibration(cal_path)
    assert np.allclose(saved.offset, batch.offset, atol=1e-6)
