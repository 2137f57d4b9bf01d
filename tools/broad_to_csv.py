#!/usr/bin/env python3
"""Convert a BROAD trial (HDF5) into a seamag CSV with attitude.

BROAD (Laidig et al., Data 6(7), 2021) records an IMU's magnetometer
(``imu_mag``, µT) with the optical ground-truth orientation ``opt_quat``: a unit
quaternion ``[w, x, y, z]`` (scalar first) that maps vectors from the IMU frame
into an ENU-like optical frame, ``v_ENU = R(q)·v_IMU`` (z up; the optical
"north" is the room's axis, not true north — the field is estimated anyway).

Frames (``docs/conventions.md``):

* the **body frame is the IMU frame**: the magnetometer columns are written
  unchanged. The calibration does not care which body frame is used, only that
  readings and attitude refer to the same one; the IMU's z axis points up when
  it lies flat, so a flat IMU reads roll ≈ ±180°.
* the Earth frame is NED: ``C_nb = T·R(q)`` with ``T`` the ENU→NED swap
  (``seamag.enu_to_ned``), a proper rotation, so roll, pitch, heading are the
  Z-Y-X Euler angles of ``C_nb = Rz(ψ)·Ry(θ)·Rx(φ)`` and
  ``seamag.body_to_ned(roll, pitch, heading)`` rebuilds it.

Rows without an optical orientation (NaN quaternion: marker occlusion) are
dropped. Output columns: ``t`` (s from the first sample), ``mag_x, mag_y,
mag_z`` (µT: calibrate with ``--units uT``), ``roll, pitch, heading`` (deg).

Usage::

    python tools/broad_to_csv.py tests/data/broad_trial02/02_undisturbed_slow_rotation_B.hdf5 -o trial02.csv
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from seamag import enu_to_ned

__all__ = ["read_broad", "attitude_from_dcm", "convert", "main"]

COLUMNS = ("t", "mag_x", "mag_y", "mag_z", "roll", "pitch", "heading")


def attitude_from_dcm(c_nb: NDArray[np.float64]) -> NDArray[np.float64]:
    """Roll, pitch, heading (degrees, Z-Y-X) of body-to-NED matrices ``C_nb`` (n, 3, 3).

    Inverse of :func:`seamag.body_to_ned`: ``C[2,0] = −sin θ``,
    ``C[2,1] = sin φ cos θ``, ``C[2,2] = cos φ cos θ``, ``C[1,0] = cos θ sin ψ``,
    ``C[0,0] = cos θ cos ψ``. Heading in [0, 360).
    """
    c = np.asarray(c_nb, dtype=float)
    roll = np.arctan2(c[:, 2, 1], c[:, 2, 2])
    pitch = np.arctan2(-c[:, 2, 0], np.hypot(c[:, 2, 1], c[:, 2, 2]))
    heading = np.mod(np.arctan2(c[:, 1, 0], c[:, 0, 0]), 2 * np.pi)
    return np.rad2deg(np.column_stack([roll, pitch, heading]))


def read_broad(
    path: str | Path, *, movement_only: bool = False, rows: tuple[int, int] | None = None
) -> dict[str, NDArray[np.float64]]:
    """Read a BROAD HDF5 trial.

    Parameters
    ----------
    path : str or Path
        ``NN_*.hdf5`` from the BROAD repository.
    movement_only : bool
        Keep only the samples flagged ``movement``.
    rows : (int, int), optional
        ``[start, stop)`` of the file's rows to read (before rows without orientation are
        dropped), e.g. the magnet phase of trial 32.

    Returns
    -------
    dict
        ``t`` (n,) s; ``mag`` (n, 3) µT, IMU frame; ``c_nb`` (n, 3, 3) body(=IMU)-to-NED;
        ``attitude`` (n, 3) roll, pitch, heading in degrees; ``dropped`` (int) rows
        without orientation.
    """
    import h5py

    with h5py.File(path, "r") as f:
        mag = np.asarray(f["imu_mag"], dtype=float)
        quat = np.asarray(f["opt_quat"], dtype=float)
        movement = np.asarray(f["movement"], dtype=bool)
        rate = float(np.asarray(f.attrs["sampling_rate"]).ravel()[0])
    keep = np.all(np.isfinite(quat), axis=1) & np.all(np.isfinite(mag), axis=1)
    if rows is not None:
        inside = np.zeros(keep.size, bool)
        inside[rows[0] : rows[1]] = True
        keep &= inside
    if movement_only:
        keep &= movement
    t = np.arange(mag.shape[0]) / rate
    r_enu = Rotation.from_quat(quat[keep][:, [1, 2, 3, 0]]).as_matrix()  # IMU -> ENU (scalar-last input)
    # Each column of R is an IMU axis in ENU; express it in NED (the one ENU->NED place).
    c_nb = np.swapaxes(enu_to_ned(r_enu[:, 0, :], r_enu[:, 1, :], r_enu[:, 2, :]), 1, 2)
    return {
        "t": t[keep] - t[keep][0],
        "mag": mag[keep],
        "c_nb": c_nb,
        "attitude": attitude_from_dcm(c_nb),
        "dropped": int((~keep).sum()),
    }


def convert(path: str | Path, output: str | Path, *, movement_only: bool = False) -> dict:
    """Write the seamag CSV (columns :data:`COLUMNS`) and return what :func:`read_broad` read."""
    data = read_broad(path, movement_only=movement_only)
    table = np.column_stack([data["t"], data["mag"], data["attitude"]])
    np.savetxt(output, table, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.10g")
    return data


def main(argv: list[str] | None = None) -> int:
    """Command line: ``broad_to_csv.py TRIAL.hdf5 -o OUT.csv [--movement-only]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("input", help="BROAD trial, HDF5")
    parser.add_argument("-o", "--output", required=True, help="CSV to write")
    parser.add_argument("--movement-only", action="store_true", help="keep only samples flagged 'movement'")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    args = parser.parse_args(argv)
    if Path(args.output).exists() and not args.overwrite:
        print(f"{args.output}: exists; add --overwrite to replace it", file=sys.stderr)
        return 2
    data = convert(args.input, args.output, movement_only=args.movement_only)
    print(
        f"{args.output}: {data['mag'].shape[0]} samples written, {data['dropped']} rows without orientation "
        "dropped (magnetometer in µT: calibrate with --units uT)",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
