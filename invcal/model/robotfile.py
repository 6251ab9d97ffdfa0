"""Robot files: a D-H robot in TOML, every key carrying its unit.

Format::

    name = "puma560"
    convention = "dh"            # standard Denavit-Hartenberg
    [[joint]]                    # one table per joint, base to flange
    a_mm = 0.0
    d_mm = 0.0
    alpha_deg = -90.0            # or alpha_rad
    theta_offset_deg = 0.0       # or theta_offset_rad; optional, default 0
    lower_deg = -160.0           # or lower_rad; optional (no limit)
    upper_deg = 160.0            # or upper_rad; optional (no limit)
    beta_deg = 0.0               # or beta_rad; optional: makes this a Hayati link

Optional tables ``[base]`` (the robot base frame in the instrument frame)
and ``[tool]`` (the measured point or frame in the flange frame) hold
``x_mm, y_mm, z_mm`` and a unit quaternion ``qw, qx, qy, qz`` (scalar
first); absent, they are the identity. ``[tool]`` may also say
``point = true``: the tool was identified as a measured point (positions
only), so its rotation is not known.

A joint table with ``beta_deg`` / ``beta_rad`` is a Hayati link,
``A_i = Rz(q_i + theta_offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i) Ry(beta_i)``,
whose identification varies ``beta_i`` instead of ``d_i`` (see
:mod:`invcal.model.parameters`).

Angles may be given in degrees or radians (one of the two per quantity);
:func:`save_robot` always writes ``_rad`` keys with every float at full
precision (``repr``), so a save / load round trip is exact. Lengths are mm.
"""

from __future__ import annotations

import difflib
import json
import math
import tomllib
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..fileio import atomic_write_text, read_user_text
from .robot import DHRobot


class RobotFileError(InputError):
    """A robot file that cannot be read; the message names the file and the key."""


_ANGLE_KEYS = ("alpha", "theta_offset", "lower", "upper", "beta")
_JOINT_KEYS = {"a_mm", "d_mm"} | {f"{k}_{u}" for k in _ANGLE_KEYS for u in ("deg", "rad")}
_TOP_KEYS = {"name", "convention", "joint", "base", "tool"}
_FRAME_KEYS = ("x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz")


def _unknown_key(where, key, allowed, hint=""):
    """The one-line refusal of an unknown key, with the nearest allowed key when one is close."""
    close = difflib.get_close_matches(key, sorted(allowed), n=1, cutoff=0.6)
    suggestion = f"; did you mean '{close[0]}'?" if close else f" (allowed: {', '.join(sorted(allowed))})"
    return RobotFileError(f"{where}: unknown key '{key}'{suggestion}{hint}")


#: No length (mm) or angle (deg, rad) of a robot file is this large; a larger finite value is a typing error.
PLAUSIBLE = 1e6


def _number(value, where):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RobotFileError(f"{where}: expected a number, got {value!r}")
    value = float(value)
    if math.isfinite(value) and abs(value) > PLAUSIBLE:
        raise RobotFileError(f"{where}: {value:g} is not a plausible length (mm) or angle; |value| must be at most "
                             f"{PLAUSIBLE:g} (a joint without a limit: leave the limit out or write inf)")
    return value


def _angle(table, key, where, required, default, allow_inf=False):
    has_deg, has_rad = f"{key}_deg" in table, f"{key}_rad" in table
    if has_deg and has_rad:
        raise RobotFileError(f"{where}: give either '{key}_deg' or '{key}_rad', not both")
    if not (has_deg or has_rad):
        if required:
            raise RobotFileError(f"{where}: missing key '{key}_deg' (or '{key}_rad')")
        return default
    full = f"{key}_deg" if has_deg else f"{key}_rad"
    value = _number(table[full], f"{where}: key '{full}'")
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise RobotFileError(f"{where}: key '{full}': value must be finite, got {value!r}")
    return math.radians(value) if has_deg else value


def _frame_table(data, key, source):
    table = data.get(key)
    if table is None:
        return None
    where = f"{source}: [{key}]"
    if not isinstance(table, dict):
        raise RobotFileError(f"{where}: expected a table with keys {', '.join(_FRAME_KEYS)}")
    allowed = _FRAME_KEYS + (("point",) if key == "tool" else ())
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise _unknown_key(where, unknown[0], allowed)
    if not isinstance(table.get("point", False), bool):
        raise RobotFileError(f"{where}: key 'point': expected true or false, got {table['point']!r}")
    values = []
    for k in _FRAME_KEYS:
        default = 1.0 if k == "qw" else 0.0
        value = _number(table.get(k, default), f"{where}: key '{k}'")
        if not math.isfinite(value):
            raise RobotFileError(f"{where}: key '{k}': value must be finite, got {value!r}")
        values.append(value)
    norm = math.sqrt(sum(v * v for v in values[3:]))
    if abs(norm - 1.0) > 1e-6:
        raise RobotFileError(f"{where}: key 'qw': the quaternion (qw, qx, qy, qz) has norm {norm:.9g}, not 1")
    return values


def robot_from_dict(data: dict, source: str = "<robot>") -> DHRobot:
    """Build a :class:`~invcal.DHRobot` from parsed robot-file data.

    Raises
    ------
    RobotFileError
        Naming ``source`` and the offending key.
    """
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise _unknown_key(source, unknown[0], _TOP_KEYS)
    name = data.get("name", "")
    if not isinstance(name, str):
        raise RobotFileError(f"{source}: key 'name': expected a string, got {name!r}")
    convention = data.get("convention", "dh")
    if convention != "dh":
        raise RobotFileError(
            f"{source}: key 'convention': only 'dh' (standard Denavit-Hartenberg) is supported, got {convention!r}"
        )
    joints = data.get("joint")
    if joints is None:
        raise RobotFileError(f"{source}: missing key 'joint' (one [[joint]] table per joint)")
    if not isinstance(joints, list) or not joints or not all(isinstance(j, dict) for j in joints):
        raise RobotFileError(f"{source}: key 'joint': expected one or more [[joint]] tables")
    cols = {k: [] for k in ("a", "d", "alpha", "theta_offset", "lower", "upper", "beta")}
    for i, joint in enumerate(joints, start=1):
        where = f"{source}: joint {i}"
        unknown = sorted(set(joint) - _JOINT_KEYS)
        if unknown:
            hint = " (lengths are in mm: a_mm, d_mm)" if unknown[0][0] in "ad" and unknown[0][1:2] == "_" else ""
            raise _unknown_key(where, unknown[0], _JOINT_KEYS, hint)
        for key in ("a_mm", "d_mm"):
            if key not in joint:
                raise RobotFileError(f"{where}: missing key '{key}'")
            value = _number(joint[key], f"{where}: key '{key}'")
            if not math.isfinite(value):
                raise RobotFileError(f"{where}: key '{key}': value must be finite, got {value!r}")
            cols[key[0]].append(value)
        cols["alpha"].append(_angle(joint, "alpha", where, True, 0.0))
        cols["theta_offset"].append(_angle(joint, "theta_offset", where, False, 0.0))
        cols["beta"].append(_angle(joint, "beta", where, False, math.nan))
        lo = _angle(joint, "lower", where, False, -math.inf, allow_inf=True)
        hi = _angle(joint, "upper", where, False, math.inf, allow_inf=True)
        if not lo < hi:
            raise RobotFileError(f"{where}: key 'lower': the lower limit must be below the upper limit")
        cols["lower"].append(lo)
        cols["upper"].append(hi)
    return DHRobot(
        cols["a"], cols["d"], cols["alpha"], cols["theta_offset"], cols["lower"], cols["upper"],
        name=name, beta=cols["beta"], base=_frame_table(data, "base", source), tool=_frame_table(data, "tool", source),
        tool_point=bool((data.get("tool") or {}).get("point", False)) if isinstance(data.get("tool"), dict) else False,
    )


def load_robot(path) -> DHRobot:
    """Read a robot file.

    Raises
    ------
    RobotFileError
        If the file is missing, is not TOML, or a key is missing, unknown,
        duplicated across units, of the wrong type or out of range; the
        message names the file and the key.
    """
    path = Path(path)
    text = read_user_text(path, "robot file", RobotFileError)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RobotFileError(f"{path}: not valid TOML: {exc}") from None
    return robot_from_dict(data, str(path))


def _float(x: float) -> str:
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(float(x))


def robot_to_toml(robot: DHRobot) -> str:
    """Robot-file text of a robot (``_rad`` keys, full precision)."""
    lines = [
        "# invcal robot file. Standard Denavit-Hartenberg, base to flange:",
        "#   A_i = Rz(q_i + theta_offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i) [Ry(beta_i) where beta is given]",
        "# Lengths in mm, angles in rad.",
        f"name = {json.dumps(robot.name)}",
        'convention = "dh"',
    ]
    for i in range(robot.n):
        lines += [
            "",
            "[[joint]]",
            f"a_mm = {_float(robot.a[i])}",
            f"d_mm = {_float(robot.d[i])}",
            f"alpha_rad = {_float(robot.alpha[i])}",
            f"theta_offset_rad = {_float(robot.theta_offset[i])}",
        ]
        if robot.hayati[i]:
            lines.append(f"beta_rad = {_float(robot.beta[i])}")
        if np.isfinite(robot.lower[i]):
            lines.append(f"lower_rad = {_float(robot.lower[i])}")
        if np.isfinite(robot.upper[i]):
            lines.append(f"upper_rad = {_float(robot.upper[i])}")
    for key, comment in (("base", "robot base frame in the instrument frame"),
                         ("tool", "measured point / frame in the flange frame")):
        pose = getattr(robot, f"{key}_pose")
        point = key == "tool" and robot.tool_point
        if point or not np.array_equal(pose, [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]):
            lines += ["", f"[{key}]  # {comment}"]
            lines += [f"{k} = {_float(v)}" for k, v in zip(_FRAME_KEYS, pose)]
            if point:
                lines.append("point = true  # measured as a point (positions only): the rotation is not identified")
    return "\n".join(lines) + "\n"


def save_robot(robot: DHRobot, path) -> None:
    """Write a robot file atomically."""
    atomic_write_text(path, robot_to_toml(robot))
