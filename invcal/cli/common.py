"""What every command shares: the one-line usage error and the robot checks."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from ..errors import InputError


class UsageError(InputError):
    """Bad input from the user: reported in one line, exit status 2."""


def whole_number(minimum=0):
    """An argparse ``type``: a whole number >= ``minimum`` (argparse names the option in its one-line error)."""
    def parse(text):
        import argparse

        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        return value
    parse.__name__ = "whole number"
    return parse


def add_link_options(parser) -> None:
    """``--base-link`` and ``--tip-link``: where a URDF robot's chain starts and ends."""
    parser.add_argument("--base-link", metavar="LINK", default=None,
                        help="URDF robots: the link the chain starts from (default: the root link)")
    parser.add_argument("--tip-link", metavar="LINK", default=None,
                        help="URDF robots: the link the chain ends at, whose frame the markers or tool are in "
                        "(default: the only leaf link; required when the tree has several)")


def robot_from_args(name_or_path, args):
    """The robot a command names: a built-in name, a TOML robot file, or a URDF with ``--base-link/--tip-link``."""
    from ..model.builtin import resolve_robot

    return resolve_robot(name_or_path, getattr(args, "base_link", None), getattr(args, "tip_link", None))


def load_identified(path, robot, robot_arg=None):
    """The identified robot file, checked against the nominal robot (``robot_arg``: what ``--robot`` said)."""
    from ..model.robotfile import load_robot

    identified = load_robot(path)
    if identified.n == robot.n and tuple(robot.joint_units) != tuple(identified.joint_units):
        j = next(k for k in range(robot.n) if robot.joint_units[k] != identified.joint_units[k])
        kind = {"rad": "revolute", "mm": "prismatic"}
        raise UsageError(f"{path}: joint {j + 1} of the identified robot is {kind[identified.joint_units[j]]}, but "
                         f"of the nominal robot (--robot {robot_arg or robot.name}) {kind[robot.joint_units[j]]}; "
                         "give the robot it was identified with")
    if identified.n != robot.n:
        raise UsageError(f"{path}: the identified robot has {identified.n} joints, but the nominal robot "
                         f"(--robot {robot_arg or robot.name}) has {robot.n}; identify with that robot, "
                         "or give the robot it was identified with")
    return identified


def real_number(minimum=None, positive=False, maximum=None):
    """An argparse ``type``: a finite number, >= ``minimum`` (or > 0) and <= ``maximum`` where given."""
    def parse(text):
        import argparse

        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not np.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
        if positive and value <= 0:
            raise argparse.ArgumentTypeError(f"must be positive, got {text}")
        if minimum is not None and value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum:g}, got {text}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"must be at most {maximum:g}, got {text}")
        return value
    parse.__name__ = "number"
    return parse


def is_builtin_puma(robot) -> bool:
    from ..model.puma560 import puma560
    from ..model.robot import DHRobot

    if not isinstance(robot, DHRobot):
        return False
    ref = puma560()
    return (robot.n == 6 and np.array_equal(robot.parameter_table, ref.parameter_table)
            and not robot.hayati.any() and not robot.has_frames)


def check_output_file(path, option="--out") -> Path:
    """Refuse, before any work, an output file that exists or whose folder cannot be written.

    The folder may not exist yet (it is made when the file is written), but
    its nearest existing ancestor must be a writable directory.
    """
    text = str(path)
    if not text.strip():
        raise UsageError(f"{option}: empty path; give a file name")
    if text.endswith((os.sep, "/")) or Path(text).name in ("", ".", ".."):
        raise UsageError(f"{option} {text}: names a directory; give a file name")
    path = Path(text)
    try:
        taken = path.exists() or path.is_symlink()
    except OSError as exc:  # e.g. a name too long for the file system
        raise UsageError(f"{option} {text[:80]}: {exc.strerror}") from None
    if taken:
        what = "a directory" if path.is_dir() else "a file"
        raise UsageError(f"{option} {path}: {what} of that name exists; give a new name or remove it")
    _check_writable_parent(path, option)
    return path


def check_output_dir(path, option="--out", may_exist=True) -> Path:
    """Refuse, before any work, an output directory that is a file or cannot be written.

    ``may_exist``: an existing directory is accepted (its files of the same
    names are replaced whole, atomically).
    """

    if not str(path).strip():
        raise UsageError(f"{option}: empty path; give a directory")
    path = Path(path)
    try:
        exists, is_dir = path.exists(), path.is_dir()
    except OSError as exc:
        raise UsageError(f"{option} {str(path)[:80]}: {exc.strerror}") from None
    if exists and not is_dir:
        raise UsageError(f"{option} {path}: is a file, not a directory")
    if is_dir:
        if not may_exist:
            raise UsageError(f"{option} {path}: exists; give a new directory or remove it")
        _probe(path, path, option)
        return path
    _check_writable_parent(path, option)
    return path


def _check_writable_parent(path, option):
    parent = path.parent
    while not parent.exists():
        if parent == parent.parent:
            break
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"{option} {path}: {parent} is a file, not a directory")
    _probe(parent, path, option)
    if len(path.name.encode()) > 255 - 16:  # the atomic write's temporary name adds a prefix and suffix
        raise UsageError(f"{option} {str(path)[:80]}...: file name too long")


def _probe(directory, path, option):
    """Create and remove a temporary file in ``directory``: the one test of writability that holds for root too."""
    try:
        fd, name = tempfile.mkstemp(prefix=".invcal-probe-", dir=directory)
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        raise UsageError(f"{option} {path}: cannot write in {directory}: {exc.strerror}") from None


#: What ``--frame`` means, for the help of compensate and evaluate.
FRAME_HELP = ("frame of the targets: 'instrument' = the frame the measurements were taken in (a CMM's or "
              "tracker's coordinates; with a CMM set up in robot coordinates, that frame); 'base' = the robot "
              "base frame of the identified model, the frame in which the nominal first joint is exact (the "
              "identified [base] maps it into the instrument's). Required when the identified model has a "
              "[base]; without one the two frames are the same")


def require_frame(frame, identified, identified_path):
    """The targets' frame: refused when it is ambiguous (an identified [base] and no ``--frame``).

    Without an identified base frame the robot base frame and the instrument
    frame coincide, so ``instrument`` is the only meaning and the default.
    """
    if frame is not None:
        return frame
    if identified is not None and identified.has_frames:
        raise UsageError(f"{identified_path} has an identified [base], so say which frame the targets are in: "
                         "--frame instrument (the measurements' frame) or --frame base (the robot base frame, "
                         "where the nominal first joint is exact; [base] maps it into the instrument's)")
    return "instrument"
