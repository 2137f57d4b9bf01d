"""The names and defaults that the command line declares, importable without numpy (issue 22).

``seamag COMMAND --help`` and an option error are answered from click and this module alone:
a command's choices and defaults that belong to the library are defined here once, and the
library modules that use them import them from here (:mod:`seamag._coverage` its cells and
weightings, :mod:`seamag._scenarios` the scenario names, :mod:`seamag.export` its targets, ...),
so the help and the library cannot disagree.
"""

from __future__ import annotations

__all__ = [
    "BANDS", "SECTORS", "N_CELLS", "WEIGHTINGS", "MAX_WEIGHT", "SCENARIOS", "FILE_SCENARIOS", "TARGETS",
    "DEFAULT_ROTATION_TOLERANCE_DEG", "DEFAULT_BAND_HZ", "DEFAULT_ORDER", "DEFAULT_TRIM", "DEFAULT_TERMS",
    "ANGLE_THRESHOLD_DEG", "LOG_FILES", "LOG_FORMATS",
]  # fmt: skip

# --- direction coverage (seamag._coverage) ---------------------------------------------------
#: Bands of equal height in ``z/|B|`` (equal area on the sphere).
BANDS = 6
#: Azimuth sectors of 30°.
SECTORS = 12
#: Number of cells (72).
N_CELLS = BANDS * SECTORS
#: The ``weights`` setting's words: ``"uniform"`` (every sample 1, the default) or ``"coverage"``.
WEIGHTINGS = ("uniform", "coverage")
#: Largest weight one sample may carry, in units of the mean weight (1): a cell visited by a single
#: sample gets no more than 10/n of the fit (without it, a 3 600-sample record with 40 cells visited
#: would give that sample 90× the mean: one noisy sample steering the fit).
MAX_WEIGHT = 10.0

# --- simulate (seamag._scenarios) -------------------------------------------------------------
SCENARIOS = ("paper-spin", "tumble", "survey", "level-spin", "tilted-spin", "thrusters", "descent")

#: ``seamag simulate`` scenarios that are not one calibration record (:func:`seamag.simulate`) but the files
#: other commands take: ``anomaly-survey`` (:func:`simulate_anomaly_survey`: the survey CSV, its observatory in
#: IAGA-2002 and the calibration manoeuvre, for ``seamag calibrate --variation`` and ``seamag anomaly``) and
#: ``compensation-box`` (:func:`seamag.compensation.simulate_box`: the box CSV ``seamag compensate`` fits).
FILE_SCENARIOS = ("anomaly-survey", "compensation-box")

# --- export (seamag.export) -------------------------------------------------------------------
#: The targets and the file each writes.
TARGETS = {"ardupilot": ".param", "px4": ".params", "ros": ".yaml"}

#: A rotation part of ``W`` (or a residual after the orientation parameter) up to this angle (degrees) is
#: left to the symmetric matrix without comment; above it the export says the direction stays that far off.
DEFAULT_ROTATION_TOLERANCE_DEG = 2.0

# --- compensate (seamag.compensation) ---------------------------------------------------------
#: The pass band, Hz (MagNav.jl's ``pass1``, ``pass2``).
DEFAULT_BAND_HZ = (0.1, 0.9)

#: Butterworth order (poles; MagNav.jl's ``pole``).
DEFAULT_ORDER = 4

#: Samples dropped at each end after filtering (MagNav.jl's ``trim``): the filter's edge transient.
DEFAULT_TRIM = 20

#: Leliak's 16 terms: 3 permanent, 5 induced, 8 eddy current.
DEFAULT_TERMS = ("permanent", "induced5", "eddy8")

# --- compasses (seamag.workflow._compasses) ---------------------------------------------------
#: Default threshold between two compasses' field directions, degrees (PX4's COM_ARM_MAG_ANG is 45 by default).
ANGLE_THRESHOLD_DEG = 30.0

# --- convert (seamag.io.logs) -----------------------------------------------------------------
#: The log formats seamag reads, each with the files people know it by: the one registry
#: (``seamag convert --format`` offers these names and says these words).
LOG_FILES = {
    "dataflash": "ArduPilot .bin",
    "ulog": "PX4 .ulg",
    "rosbag": "ROS bag",
    "hdf5": "HDF5",
    "netcdf": "NetCDF",
    "parquet": "Parquet",
}

#: The format names, in the order of :data:`LOG_FILES`.
LOG_FORMATS = tuple(LOG_FILES)
