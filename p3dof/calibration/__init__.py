"""Calibrate a built rig: read measured poses, fit the crank zero offsets (and the per-leg build
errors) on the project's own kinematics, say what cannot be identified, pick the poses to measure,
and write the corrected rig file. ``p3dof calibrate`` (``docs/calibration.md``)."""

from p3dof.calibration.fit import calibrate
from p3dof.calibration.measurements import (
    COLUMNS,
    OPTIONAL_COLUMNS,
    CalibrationError,
    Measurements,
    read_measurements,
    write_measurements,
)
from p3dof.calibration.model import DATUM, FITS, PARAMETERS, Model, free_parameters
from p3dof.calibration.poses import candidate_poses, select_poses
from p3dof.calibration.result import CalibrationResult, Direction, Parameter
from p3dof.calibration.rigfile import write_rig
from p3dof.calibration.simulate import random_build, simulate

__all__ = [
    "COLUMNS",
    "DATUM",
    "FITS",
    "OPTIONAL_COLUMNS",
    "PARAMETERS",
    "CalibrationError",
    "CalibrationResult",
    "Direction",
    "Measurements",
    "Model",
    "Parameter",
    "calibrate",
    "candidate_poses",
    "free_parameters",
    "random_build",
    "read_measurements",
    "select_poses",
    "simulate",
    "write_measurements",
    "write_rig",
]
