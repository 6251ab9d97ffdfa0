"""Built-in robots, by name, and resolution of a robot argument."""

from __future__ import annotations

from pathlib import Path

from .puma560 import puma560, puma560_actual
from .robot import DHRobot
from .robotfile import RobotFileError, load_robot

#: Built-in robots: name -> factory.
BUILTIN_ROBOTS = {"puma560": puma560, "puma560_actual": puma560_actual}


def resolve_robot(name_or_path: str) -> DHRobot:
    """A built-in robot by name, or the robot file at that path.

    Raises
    ------
    RobotFileError
        If it is neither a built-in name nor a readable robot file.
    """
    if name_or_path in BUILTIN_ROBOTS:
        return BUILTIN_ROBOTS[name_or_path]()
    path = Path(name_or_path)
    if not path.exists():
        raise RobotFileError(
            f"{name_or_path}: no such robot file, and not a built-in robot "
            f"({', '.join(sorted(BUILTIN_ROBOTS))})"
        )
    return load_robot(path)
