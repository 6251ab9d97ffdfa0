"""Built-in robots, by name, and resolution of a robot argument."""

from __future__ import annotations

from pathlib import Path

from .puma560 import puma560, puma560_actual
from .robot import DHRobot
from .robotfile import RobotFileError, load_robot

#: Built-in robots: name -> factory.
BUILTIN_ROBOTS = {"puma560": puma560, "puma560_actual": puma560_actual}


def resolve_robot(name_or_path: str, base_link=None, tip_link=None) -> DHRobot:
    """A built-in robot by name, or the robot file (TOML, or URDF with ``base_link`` / ``tip_link``) at that path.

    Raises
    ------
    RobotFileError
        If it is neither a built-in name nor a readable robot file, or links
        are given for anything but a URDF.
    """
    if name_or_path in BUILTIN_ROBOTS:
        if base_link is not None or tip_link is not None:
            raise RobotFileError(f"{name_or_path}: a built-in robot; --base-link and --tip-link apply to URDF files")
        return BUILTIN_ROBOTS[name_or_path]()
    path = Path(name_or_path)
    if not path.exists():
        raise RobotFileError(
            f"{name_or_path}: no such robot file, and not a built-in robot "
            f"({', '.join(sorted(BUILTIN_ROBOTS))})"
        )
    if base_link is None and tip_link is None:
        return load_robot(path)
    return load_robot(path, base_link=base_link, tip_link=tip_link)
