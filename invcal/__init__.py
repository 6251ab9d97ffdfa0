"""invcal: inverse robot calibration.

The packages follow the data flow, each importing only those before it::

    model -> measure -> identify -> compensate -> evaluate -> study -> sweep -> cli

(``errors``, ``fileio``, ``interrupts``, ``provenance`` and ``timing`` are helpers any of them may use).
This module is the public API.

Lengths are in mm and angles in rad throughout the library; see
:mod:`invcal.model.parameters` for the D-H convention and the parameter layout and
:mod:`invcal.model.pose` for the pose-error definition.
"""

from .compensate.hopfield import hopfield_settle
from .model.parameters import ERROR_COLUMNS, parameter_names
from .model.pose import orientation_error_deg, pose_error, position_error_mm
from .model.puma560 import (
    CONFIGS,
    puma560,
    puma560_actual,
    puma560_configuration,
    puma560_ik,
    puma560_ik_nearest,
)
from .model.robot import DHRobot
from .model.robotfile import RobotFileError

__all__ = [
    "CONFIGS",
    "DHRobot",
    "ERROR_COLUMNS",
    "RobotFileError",
    "hopfield_settle",
    "orientation_error_deg",
    "parameter_names",
    "pose_error",
    "position_error_mm",
    "puma560",
    "puma560_actual",
    "puma560_configuration",
    "puma560_ik",
    "puma560_ik_nearest",
]

__version__ = "0.1.0"
