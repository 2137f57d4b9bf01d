"""The MCU's binary frame: one sample of three ADS1256 channels.

The same bytes go over RS232 and onto the SD card (docs/acquisition.md).

Layout, 23 bytes, every multi-byte field big-endian::

    offset  size  field
     0      2     sync word A5h 5Ah
     2      2     sequence counter, uint16, +1 per frame, wraps 65535 → 0
     4      8     timestamp, uint64, microseconds (MCU clock)
    12      3     channel 0, 24-bit two's complement (ADS1256 output order)
    15      3     channel 1
    18      3     channel 2
    21      2     CRC-16/CCITT-FALSE of bytes 2..20 (poly 1021h, init FFFFh,
                  no reflection, no final xor; check value 29B1h)

The decoder (:class:`FrameDecoder`) is incremental and vectorised: it finds
every sync candidate with numpy, checks all their CRCs at once, keeps only
CRC-valid, non-overlapping frames and carries an incomplete tail to the next
call. It never raises on its input and never makes a row from bytes that failed
the CRC.
"""

from __future__ import annotations

import binascii
import os
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputDataError, UsageError
from ._ads1256 import CODE_MAX, CODE_MIN, SensorConfig, codes_to_nt, nt_to_codes

__all__ = [
    "SYNC",
    "FRAME_SIZE",
    "crc16_ccitt_false",
    "encode_frames",
    "corrupt_stream",
    "Frames",
    "DecodeStats",
    "FrameDecoder",
    "decode_frames",
    "frames_to_columns",
    "read_frames",
    "write_frames_for_simulation",
]

SYNC = b"\xa5\x5a"
FRAME_SIZE = 23
_BODY = slice(2, 21)  # the CRC covers the frame after the sync, up to the CRC itself
_SEQ_MOD = 1 << 16


def _crc_table() -> NDArray[np.uint16]:
    table = np.empty(256, dtype=np.uint16)
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table[byte] = crc & 0xFFFF
    return table


_TABLE = _crc_table()


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 1021h, init FFFFh, unreflected, xorout 0).

    Examples
    --------
    >>> hex(crc16_ccitt_false(b"123456789"))
    '0x29b1'
    """
    return binascii.crc_hqx(data, 0xFFFF)


def _crc_rows(rows: NDArray[np.uint8]) -> NDArray[np.uint16]:
    """Table-driven CRC-16/CCITT-FALSE of every row of ``rows`` at once, shape (n,)."""
    crc = np.full(rows.shape[0], 0xFFFF, dtype=np.uint16)
    for j in range(rows.shape[1]):
        crc = np.left_shift(crc, 8, dtype=np.uint16) ^ _TABLE[(crc >> 8) ^ rows[:, j]]
    return crc


def _int24_be(cols: NDArray[np.uint8]) -> NDArray[np.int32]:
    """Signed 24-bit big-endian integers from (n, 3) bytes."""
    c = cols.astype(np.int32)
    v = (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
    return (v ^ 0x800000) - 0x800000


def encode_frames(seq: ArrayLike, t_us: ArrayLike, codes: ArrayLike) -> bytes:
    """Frames for samples: sequence numbers, µs timestamps and (n, 3) ADS1256 codes.

    Parameters
    ----------
    seq : array_like of int, shape (n,)
        Reduced modulo 65536.
    t_us : array_like of int, shape (n,)
        Microseconds, 0 ≤ t < 2⁶⁴.
    codes : array_like of int, shape (n, 3)
        24-bit two's complement values in ``[−2²³, 2²³ − 1]``, channel order.

    Returns
    -------
    bytes
        ``23·n`` bytes.

    Examples
    --------
    >>> encode_frames([1], [1000], [[1, -1, 0]]).hex()
    'a55a000100000000000003e8000001ffffff0000002310'
    """
    c = np.atleast_2d(np.asarray(codes, dtype=np.int64))
    n = c.shape[0]
    if c.shape != (n, 3):
        raise UsageError(f"codes: need shape (n, 3), got {c.shape}")
    if n and (c.min() < CODE_MIN or c.max() > CODE_MAX):
        raise UsageError("codes: values outside the 24-bit two's complement range")
    s = np.asarray(seq, dtype=np.int64).reshape(n) % _SEQ_MOD
    t = np.asarray(t_us, dtype=np.uint64).reshape(n)
    out = np.empty((n, FRAME_SIZE), dtype=np.uint8)
    out[:, 0], out[:, 1] = SYNC[0], SYNC[1]
    out[:, 2:4] = s.astype(">u2").view(np.uint8).reshape(n, 2)
    out[:, 4:12] = t.astype(">u8").view(np.uint8).reshape(n, 8)
    u = np.ascontiguousarray(c & 0xFFFFFF, dtype=">u4").view(np.uint8).reshape(n, 3, 4)[:, :, 1:]
    out[:, 12:21] = u.reshape(n, 9)
    crc = _crc_rows(out[:, _BODY])
    out[:, 21:23] = crc.astype(">u2").view(np.uint8).reshape(n, 2)
    return out.tobytes()


def corrupt_stream(
    stream: bytes, rate: float, rng: np.random.Generator, *, frame_size: int = FRAME_SIZE
) -> tuple[bytes, dict]:
    """Damage a frame stream: each frame, with probability ``rate``, gets one fault.

    The fault, chosen uniformly, is a flipped byte (xor with 1..255), a dropped
    byte, or 1–16 garbage bytes inserted inside the frame. Each damages exactly
    that frame, so the decoder should report about ``corrupted`` lost frames.

    Returns
    -------
    bytes, dict
        The damaged stream and ``{"frames", "corrupted", "flipped", "dropped",
        "inserted", "corrupted_frames"}`` (indices of damaged frames).
    """
    if not 0.0 <= rate <= 1.0:
        raise UsageError(f"--corrupt: rate {rate!r} must be between 0 and 1 (a fraction of frames)")
    n = len(stream) // frame_size
    hit = np.flatnonzero(rng.random(n) < rate)
    kinds = rng.integers(0, 3, size=hit.size)
    pieces, start = [], 0
    for i, kind in zip(hit.tolist(), kinds.tolist()):
        a = i * frame_size
        frame = bytearray(stream[a : a + frame_size])
        if kind == 0:
            frame[int(rng.integers(frame_size))] ^= int(rng.integers(1, 256))
        elif kind == 1:
            del frame[int(rng.integers(frame_size))]
        else:
            at = int(rng.integers(1, frame_size))
            frame[at:at] = rng.integers(0, 256, size=int(rng.integers(1, 17)), dtype=np.uint8).tobytes()
        pieces += [stream[start:a], bytes(frame)]
        start = a + frame_size
    pieces.append(stream[start:])
    info = {
        "frames": n,
        "corrupted": int(hit.size),
        "flipped": int(np.sum(kinds == 0)),
        "dropped": int(np.sum(kinds == 1)),
        "inserted": int(np.sum(kinds == 2)),
        "corrupted_frames": hit.tolist(),
    }
    return b"".join(pieces), info


@dataclass
class Frames:
    """Decoded, CRC-valid frames.

    Attributes
    ----------
    seq : ndarray of uint16, shape (n,)
    t_us : ndarray of uint64, shape (n,)
        MCU timestamps, µs.
    codes : ndarray of int32, shape (n, 3)
        ADS1256 codes, channel order.
    """

    seq: NDArray[np.uint16]
    t_us: NDArray[np.uint64]
    codes: NDArray[np.int32]

    def __len__(self) -> int:
        return int(self.seq.shape[0])

    @classmethod
    def empty(cls) -> Frames:
        """No frames."""
        return cls(np.empty(0, np.uint16), np.empty(0, np.uint64), np.empty((0, 3), np.int32))

    @classmethod
    def concatenate(cls, parts: list[Frames]) -> Frames:
        """One :class:`Frames` from several, in order."""
        if not parts:
            return cls.empty()
        return cls(
            np.concatenate([p.seq for p in parts]),
            np.concatenate([p.t_us for p in parts]),
            np.concatenate([p.codes for p in parts]),
        )


@dataclass
class DecodeStats:
    """What the decoder saw (counts since it was created).

    Attributes
    ----------
    bytes_in : int
        Bytes fed.
    frames : int
        CRC-valid frames decoded (rows produced).
    dropped : int
        Frames missing by sequence gaps (lost for any reason: damaged, lost
        sync, never sent); wrap-around at 65536 is handled, and gaps longer
        than 65535 frames are counted from the timestamps.
    corrupt : int
        Sync words whose frame failed the CRC (damaged frames; a subset of
        the causes of ``dropped``).
    out_of_sequence : int
        Valid frames whose counter did not advance (repeats, jumps back,
        e.g. an MCU restart). They are kept.
    skipped_bytes : int
        Bytes outside any valid frame (garbage, damaged frames).
    pending_bytes : int
        Bytes held for the next call (an incomplete frame at the end).
    """

    bytes_in: int = 0
    frames: int = 0
    dropped: int = 0
    corrupt: int = 0
    out_of_sequence: int = 0
    skipped_bytes: int = 0
    pending_bytes: int = 0
    extra: dict = field(default_factory=dict)

    def summary(self) -> str:
        """One line for stderr."""
        line = (
            f"{self.frames} frames decoded, {self.dropped} missing (sequence gaps; "
            f"{self.corrupt} damaged frames failed the CRC), {self.out_of_sequence} out of sequence, "
            f"{self.skipped_bytes} bytes skipped"
        )
        if self.pending_bytes:
            line += f", {self.pending_bytes} trailing bytes (an incomplete frame)"
        return line

    def to_dict(self) -> dict:
        """JSON-ready counts."""
        return {
            k: getattr(self, k)
            for k in (
                "bytes_in",
                "frames",
                "dropped",
                "corrupt",
                "out_of_sequence",
                "skipped_bytes",
                "pending_bytes",
            )
        }


class FrameDecoder:
    """Incremental, resynchronising decoder of the frame stream.

    Feed it bytes in pieces of any size (a serial read, a file chunk); it
    returns the frames completed by each piece and keeps partial ones.

    Examples
    --------
    >>> data = encode_frames(range(3), [0, 1000, 2000], [[1, 2, 3]] * 3)
    >>> dec = FrameDecoder()
    >>> len(dec.feed(b"junk" + data[:30])), len(dec.feed(data[30:]))
    (1, 2)
    >>> dec.stats.frames, dec.stats.skipped_bytes
    (3, 4)
    """

    def __init__(self) -> None:
        self.stats = DecodeStats()
        self._tail = b""
        self._last_seq: int | None = None
        self._last_t: int | None = None
        self._period_us: float | None = None

    def feed(self, data: bytes) -> Frames:
        """Decode what ``data`` completes; returns the new CRC-valid frames."""
        self.stats.bytes_in += len(data)
        buf = np.frombuffer(self._tail + bytes(data), dtype=np.uint8)
        n = buf.size
        final = max(n - (FRAME_SIZE - 1), 0)  # positions < final can start a complete frame
        cand = np.flatnonzero((buf[:-1] == SYNC[0]) & (buf[1:] == SYNC[1])) if n > 1 else np.empty(0, np.intp)
        cand = cand[cand < final]
        if cand.size:
            idx = cand[:, None] + np.arange(FRAME_SIZE)
            rows = buf[idx]
            stored = (rows[:, 21].astype(np.uint16) << 8) | rows[:, 22]
            ok = _crc_rows(rows[:, _BODY]) == stored
            good, bad = cand[ok], cand[~ok]
            if good.size > 1 and np.any(np.diff(good) < FRAME_SIZE):
                good = self._non_overlapping(good)
            rows = buf[good[:, None] + np.arange(FRAME_SIZE)]
            if bad.size and good.size:
                k = np.searchsorted(good, bad, side="right") - 1
                inside = (k >= 0) & (bad < good[np.maximum(k, 0)] + FRAME_SIZE)
                self.stats.corrupt += int(np.sum(~inside))
            else:
                self.stats.corrupt += int(bad.size)
        else:
            good = cand
            rows = np.empty((0, FRAME_SIZE), np.uint8)
        keep_from = final if good.size == 0 else max(final, int(good[-1]) + FRAME_SIZE)
        keep_from = min(keep_from, n)
        self.stats.skipped_bytes += keep_from - FRAME_SIZE * good.size
        self._tail = buf[keep_from:].tobytes()
        self.stats.pending_bytes = len(self._tail)
        frames = Frames(
            ((rows[:, 2].astype(np.uint16) << 8) | rows[:, 3]).astype(np.uint16),
            rows[:, 4:12].copy().view(">u8").reshape(-1).astype(np.uint64),
            np.column_stack([_int24_be(rows[:, 12 + 3 * i : 15 + 3 * i]) for i in range(3)]).astype(np.int32)
            if rows.shape[0]
            else np.empty((0, 3), np.int32),
        )
        self._sequence(frames)
        self.stats.frames += len(frames)
        return frames

    @staticmethod
    def _non_overlapping(good: NDArray[np.intp]) -> NDArray[np.intp]:
        """Greedy choice of CRC-valid frames that do not overlap (rare: only by chance)."""
        chosen, end = [], -1
        for p in good.tolist():
            if p >= end:
                chosen.append(p)
                end = p + FRAME_SIZE
        return np.asarray(chosen, dtype=np.intp)

    def _sequence(self, frames: Frames) -> None:
        """Count sequence gaps and repeats across calls."""
        if not len(frames):
            return
        seq = frames.seq.astype(np.int64)
        t = frames.t_us.astype(np.float64)
        if self._last_seq is not None:
            seq = np.concatenate([[self._last_seq], seq])
            t = np.concatenate([[self._last_t], t])
        delta = np.diff(seq) % _SEQ_MOD
        dt = np.diff(t)
        if self._period_us is None and np.sum(delta == 1) >= 8:
            self._period_us = float(np.median(dt[delta == 1]))
        forward = (delta >= 1) & (delta < _SEQ_MOD // 2)
        missing = np.where(forward, delta - 1, 0)
        if self._period_us and self._period_us > 0:
            # A gap of more than 65535 frames wraps the counter: count it from the clock.
            expected = np.rint(dt / self._period_us)
            wraps = np.rint((expected - delta) / _SEQ_MOD)
            missing = missing + np.where(forward & (wraps > 0), wraps * _SEQ_MOD, 0).astype(np.int64)
        self.stats.dropped += int(missing.sum())
        self.stats.out_of_sequence += int(np.sum(~forward))
        self._last_seq = int(frames.seq[-1])
        self._last_t = int(frames.t_us[-1])


def decode_frames(data: bytes) -> tuple[Frames, DecodeStats]:
    """Decode a whole byte string; returns the valid frames and the counts."""
    dec = FrameDecoder()
    frames = dec.feed(data)
    return frames, dec.stats


def frames_to_columns(frames: Frames, config: SensorConfig | None = None) -> tuple[dict, int]:
    """Columns ``t`` (s), ``x, y, z`` (nT), ``seq`` from frames; and the number of clipped samples.

    A sample is clipped when any of its codes sits on an ADC rail; it is kept
    (its value is a bound) and counted.
    """
    b, clipped = codes_to_nt(frames.codes, config or SensorConfig())
    cols = {
        "t": frames.t_us.astype(np.float64) / 1e6,
        "x": b[:, 0],
        "y": b[:, 1],
        "z": b[:, 2],
        "seq": frames.seq.astype(np.int64),
    }
    return cols, int(np.sum(np.any(clipped, axis=1)))


def read_frames(
    path: str | os.PathLike, config: SensorConfig | None = None, *, chunk_bytes: int = 1 << 24
) -> tuple[dict, DecodeStats]:
    """Decode a frame file (a stream recording or an SD-card log) into nT columns.

    Parameters
    ----------
    path : path-like
        The file, or ``"-"`` for standard input (a pipe from a serial or network reader).
    config : SensorConfig, optional
        Default: the nominal sensor (:class:`SensorConfig`).
    chunk_bytes : int
        Read size; the file is decoded piece by piece.

    Returns
    -------
    columns : dict
        ``t`` (s, MCU clock), ``x, y, z`` (nT, body axes), ``seq``.
    stats : DecodeStats
        ``stats.extra["clipped"]``: samples with a code on an ADC rail.

    Raises
    ------
    InputDataError
        No valid frame at all.
    """
    import contextlib
    import sys

    dec = FrameDecoder()
    parts = []
    stdin = str(path) == "-"  # a pipe: `nc host port | seamag convert - -o dive.csv`
    try:
        with contextlib.nullcontext(sys.stdin.buffer) if stdin else open(path, "rb") as fh:
            while chunk := fh.read(chunk_bytes):
                parts.append(dec.feed(chunk))
    except FileNotFoundError:
        raise UsageError(f"{path}: frame file not found") from None
    except IsADirectoryError:
        raise UsageError(f"{path}: is a folder; name a frame file") from None
    frames = Frames.concatenate(parts)
    if not len(frames):
        raise InputDataError(
            f"{'stdin' if stdin else path}: no valid frame in {dec.stats.bytes_in} bytes (no sync word "
            f"{SYNC.hex().upper()} followed by a frame with a good CRC); is this a seamag "
            "frame stream?"
        )
    cols, n_clipped = frames_to_columns(frames, config)
    dec.stats.extra["clipped"] = n_clipped
    return cols, dec.stats


def write_frames_for_simulation(
    path: str | os.PathLike,
    columns: dict,
    config: SensorConfig | None = None,
    *,
    corrupt: float = 0.0,
    seed: int | None = None,
    overwrite: bool = False,
) -> dict:
    """Write a simulated record (``t`` in s, ``x, y, z`` in nT) as a frame stream.

    The values go through the inverse chain (nT → volts → ADS1256 codes,
    rounded and clipped at the rails), timestamps are ``round(t·10⁶)`` µs and
    the counter starts at 0. With ``corrupt > 0`` about that fraction of frames
    is damaged (:func:`corrupt_stream`, seeded with ``seed``).

    Returns
    -------
    dict
        ``path``, ``frames``, ``bytes``, ``clipped`` (samples with a railed
        code), ``lsb_nt`` (per channel) and the corruption counts.
    """
    from ..io import atomic_write

    cfg = config or SensorConfig()
    b = np.column_stack([np.asarray(columns[k], dtype=float) for k in ("x", "y", "z")])
    t = np.asarray(columns["t"], dtype=float)
    if np.any(t < 0) or not np.all(np.isfinite(t)):
        raise UsageError("t: timestamps must be finite and non-negative for the frame stream")
    codes, clipped = nt_to_codes(b, cfg)
    stream = encode_frames(np.arange(t.size), np.rint(t * 1e6).astype(np.uint64), codes)
    info = {"frames": int(t.size), "corrupted": 0}
    if corrupt:
        stream, info = corrupt_stream(stream, corrupt, np.random.default_rng(seed))
    with atomic_write(path, overwrite=overwrite, mode="wb") as fh:
        fh.write(stream)
    return {
        "path": str(path),
        **{k: v for k, v in info.items() if k != "corrupted_frames"},
        "bytes": len(stream),
        "clipped": int(np.sum(np.any(clipped, axis=1))),
        "lsb_nt": cfg.lsb_nt.tolist(),
    }
