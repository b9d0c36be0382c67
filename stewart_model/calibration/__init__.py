"""Kinematic calibration: data, the measurement model, pose design, identification, reports.

``stewart calibrate`` (:mod:`stewart.cli.calibrate`) drives it.
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "CalibrationData": "data",
    "CalibrationResult": "identify",
    "CalibrationSettings": "identify",
    "calibrate": "identify",
    "identifiability": "identify",
    "load_calibration_data": "data",
    "propose_poses": "design",
    "write_calibration_csv": "data",
})
