"""What every command shares: the one-line usage error and the robot checks."""

from __future__ import annotations

import numpy as np


class UsageError(Exception):
    """Bad input from the user: reported in one line, exit status 2."""


def load_identified(path, robot):
    from ..model.robot import DHRobot

    identified = DHRobot.load(path)
    if identified.n != robot.n:
        raise UsageError(f"{path}: the identified robot has {identified.n} joints, {robot.name or 'the robot'} "
                         f"{robot.n}")
    return identified


def is_builtin_puma(robot) -> bool:
    from ..model.puma560 import puma560

    ref = puma560()
    return (robot.n == 6 and np.array_equal(robot.parameter_table, ref.parameter_table)
            and not robot.hayati.any() and not robot.has_frames)
