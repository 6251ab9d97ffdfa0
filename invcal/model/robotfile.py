"""Robot files: a robot in TOML, every key carrying its unit.

A robot file has one of two forms, chosen by ``convention``.

**D-H form** (``convention = "dh"``, the default)::

    name = "puma560"
    convention = "dh"            # standard Denavit-Hartenberg
    [[joint]]                    # one table per joint, base to flange
    type = "revolute"            # or "prismatic"; optional, default revolute
    a_mm = 0.0
    d_mm = 0.0                   # a prismatic joint: its zero offset, d = q + d_mm
    alpha_deg = -90.0            # or alpha_rad
    theta_offset_deg = 0.0       # or theta_offset_rad; optional, default 0 (fixed on a prismatic joint)
    lower_deg = -160.0           # or lower_rad; optional (no limit); a prismatic joint: lower_mm
    upper_deg = 160.0            # or upper_rad; optional (no limit); a prismatic joint: upper_mm
    beta_deg = 0.0               # or beta_rad; optional: makes this a Hayati link (revolute robots only)

A D-H file whose joints are all revolute is a :class:`~invcal.model.robot.DHRobot`;
one with a prismatic joint is a :class:`~invcal.model.chain.SerialChain`
(:meth:`~invcal.model.chain.SerialChain.from_dh`), and has no Hayati links.
A D-H file has no ``[markers]`` (use the placement form).

A joint table with ``beta_deg`` / ``beta_rad`` is a Hayati link,
``A_i = Rz(q_i + theta_offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i) Ry(beta_i)``,
whose identification varies ``beta_i`` instead of ``d_i`` (see
:mod:`invcal.model.parameters`).

**Placement form** (``convention = "placement"``), a
:class:`~invcal.model.chain.SerialChain` (see :mod:`invcal.model.chain` for
``T(q) = B M_0 J_0(q_0 + o_0) ... M_n X``)::

    name = "lift-arm"
    convention = "placement"
    [[joint]]                    # one table per moving joint, base to flange
    name = "shoulder"            # optional, default joint1, joint2 ...
    type = "revolute"            # or "prismatic"; optional, default revolute
    xyz_mm = [0.0, 0.0, 400.0]   # placement M_i: translation, optional, default 0
    rpy_deg = [0.0, 90.0, 0.0]   # and rotation: URDF roll-pitch-yaw, R = Rz(y) Ry(p) Rx(r);
                                 # or rpy_rad, or rotation = [[...], [...], [...]]; optional, identity
    axis = [0.0, 1.0, 0.0]       # joint axis in the joint frame; optional, default [0, 0, 1]
    offset_deg = 0.0             # or offset_rad; a prismatic joint: offset_mm; optional, default 0
    lower_deg = -170.0           # or lower_rad; a prismatic joint: lower_mm; optional (no limit)
    upper_deg = 170.0            # or upper_rad; a prismatic joint: upper_mm; optional (no limit)
    [flange]                     # optional: M_n, the flange in the last joint's frame (identity)
    name = "flange"              # optional, default flange
    xyz_mm = [0.0, 0.0, 80.0]
    rpy_deg = [0.0, 0.0, 0.0]    # or rpy_rad, or rotation
    [markers.m1]                 # optional: named measured points, mm, in tool coordinates
    x_mm = 10.0
    y_mm = 0.0
    z_mm = 25.0

``rotation`` is the placement's 3 x 3 rotation matrix, rows first; it must
be orthonormal and right-handed to 1e-9. :func:`save_robot` writes every
placement's rotation this way: a rotation matrix does not survive a trip
through roll-pitch-yaw or a unit quaternion bit for bit (through
:func:`~invcal.model.rotations.quaternion_from_matrix` and back, only about
a quarter of random rotations come back exactly), its nine entries written
with ``repr`` do. Marker names are letters, digits, ``_`` and ``-``; each
marker gives all of ``x_mm, y_mm, z_mm``.

**Both forms.** Optional tables ``[base]`` (the robot base frame in the
instrument frame) and ``[tool]`` (the measured point or frame in the flange
frame) hold ``x_mm, y_mm, z_mm`` and a unit quaternion ``qw, qx, qy, qz``
(scalar first); absent, they are the identity. ``[tool]`` may also say
``point = true``: the tool was identified as a measured point (positions
only), so its rotation is not known. (A frame's quaternion is its stored
form, so it round-trips exactly.)

Angles may be given in degrees or radians (one of the two per quantity);
:func:`save_robot` always writes ``_rad`` keys with every float at full
precision (``repr``), so a save / load round trip is exact: a
:class:`~invcal.model.robot.DHRobot` in the D-H form, a
:class:`~invcal.model.chain.SerialChain` in the placement form. Lengths are
mm. :func:`load_robot` also reads a URDF file (``.urdf``, see
:mod:`invcal.model.urdf_import`).
"""

from __future__ import annotations

import difflib
import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..fileio import atomic_write_text, read_user_text
from .chain import PRISMATIC, REVOLUTE, SerialChain, placement_from_xyz_rpy
from .robot import DHRobot


class RobotFileError(InputError):
    """A robot file that cannot be read; the message names the file and the key."""


_ANGLE_KEYS = ("alpha", "theta_offset", "lower", "upper", "beta")
_JOINT_KEYS = ({"type", "a_mm", "d_mm", "lower_mm", "upper_mm"}
               | {f"{k}_{u}" for k in _ANGLE_KEYS for u in ("deg", "rad")})
_TOP_KEYS = {"name", "convention", "joint", "base", "tool"}
_FRAME_KEYS = ("x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz")
_PLACEMENT_TOP_KEYS = _TOP_KEYS | {"flange", "markers"}
_ROTATION_KEYS = ("rpy_rad", "rpy_deg", "rotation")
_FLANGE_KEYS = {"name", "xyz_mm", *_ROTATION_KEYS}
_PLACEMENT_JOINT_KEYS = _FLANGE_KEYS | {"type", "axis"} | {
    f"{k}_{u}" for k in ("offset", "lower", "upper") for u in ("rad", "deg", "mm")}
_MARKER_KEYS = ("x_mm", "y_mm", "z_mm")
CONVENTIONS = ("dh", "placement")
#: A marker name: letters, digits, ``_`` and ``-`` (a TOML bare key; also the measurement files' ``marker``).
#: A marker's name: letters, digits and ``_ - . :`` (motion-capture exports name markers ``Hand:BL``).
MARKER_NAME = re.compile(r"[A-Za-z0-9_.:-]+")
#: Largest deviation of a file's ``rotation`` from an orthonormal matrix (that of :class:`SerialChain`).
ROTATION_TOL = 1e-9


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


def _finite(table, key, where, default=None):
    """``table[key]`` as a finite number (``default`` when absent; ``None``: required)."""
    if key not in table:
        if default is None:
            raise RobotFileError(f"{where}: missing key '{key}'")
        return default
    value = _number(table[key], f"{where}: key '{key}'")
    if not math.isfinite(value):
        raise RobotFileError(f"{where}: key '{key}': value must be finite, got {value!r}")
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


def _length(table, key, where, default, allow_inf=False):
    if key not in table:
        return default
    value = _number(table[key], f"{where}: key '{key}'")
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise RobotFileError(f"{where}: key '{key}': value must be finite, got {value!r}")
    return value


def _joint_type(table, where):
    kind = table.get("type", REVOLUTE)
    if kind not in (REVOLUTE, PRISMATIC):
        raise RobotFileError(f"{where}: key 'type': expected \"revolute\" or \"prismatic\", got {kind!r}")
    return kind


def _wrong_unit(table, where, prismatic, quantities):
    """Refuse an angle key on a prismatic joint, or a length key on a revolute one."""
    for quantity in quantities:
        for key in ((f"{quantity}_deg", f"{quantity}_rad") if prismatic else (f"{quantity}_mm",)):
            if key in table:
                if prismatic:
                    raise RobotFileError(f"{where}: key '{key}': the joint is prismatic, its {quantity} is a "
                                         f"length: write '{quantity}_mm'")
                raise RobotFileError(f"{where}: key '{key}': the joint is revolute, its {quantity} is an angle: "
                                     f"write '{quantity}_rad' or '{quantity}_deg'")


def _limits(table, where, prismatic):
    if prismatic:
        lo = _length(table, "lower_mm", where, -math.inf, allow_inf=True)
        hi = _length(table, "upper_mm", where, math.inf, allow_inf=True)
    else:
        lo = _angle(table, "lower", where, False, -math.inf, allow_inf=True)
        hi = _angle(table, "upper", where, False, math.inf, allow_inf=True)
    if not lo < hi:
        raise RobotFileError(f"{where}: key 'lower': the lower limit must be below the upper limit")
    return lo, hi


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


def _frames(data, source) -> dict:
    """``base``, ``tool`` and ``tool_point`` keyword arguments of the ``[base]`` and ``[tool]`` tables."""
    tool = data.get("tool")
    return {"base": _frame_table(data, "base", source), "tool": _frame_table(data, "tool", source),
            "tool_point": bool(tool.get("point", False)) if isinstance(tool, dict) else False}


def _joint_tables(data, source):
    joints = data.get("joint")
    if joints is None:
        raise RobotFileError(f"{source}: missing key 'joint' (one [[joint]] table per joint)")
    if not isinstance(joints, list) or not joints or not all(isinstance(j, dict) for j in joints):
        raise RobotFileError(f"{source}: key 'joint': expected one or more [[joint]] tables")
    return joints


def _build(cls_call, source):
    """Call a model constructor, turning its ``ValueError`` into a one-line :class:`RobotFileError`."""
    try:
        return cls_call()
    except ValueError as exc:
        raise RobotFileError(f"{source}: {exc}") from None


def robot_from_dict(data: dict, source: str = "<robot>"):
    """Build a robot from parsed robot-file data (see the module for both forms).

    Returns
    -------
    DHRobot or SerialChain
        A :class:`~invcal.DHRobot` for a D-H file of revolute joints, a
        :class:`~invcal.model.chain.SerialChain` for a D-H file with a
        prismatic joint or a placement-form file.

    Raises
    ------
    RobotFileError
        Naming ``source`` and the offending key.
    """
    convention = data.get("convention", "dh")
    if convention not in CONVENTIONS:
        raise RobotFileError(
            f"{source}: key 'convention': only 'dh' (standard Denavit-Hartenberg) or 'placement' (joint "
            f"placements) is supported, got {convention!r}"
        )
    allowed = _TOP_KEYS if convention == "dh" else _PLACEMENT_TOP_KEYS
    unknown = sorted(set(data) - allowed)
    if unknown:
        if unknown[0] in ("markers", "flange"):
            raise RobotFileError(f"{source}: key '{unknown[0]}': a D-H file has no [{unknown[0]}] table; write "
                                 "the robot in the placement form (convention = \"placement\") to give it")
        raise _unknown_key(source, unknown[0], allowed)
    name = data.get("name", "")
    if not isinstance(name, str):
        raise RobotFileError(f"{source}: key 'name': expected a string, got {name!r}")
    if convention == "placement":
        return _placement_robot(data, name, source)
    return _dh_robot(data, name, source)


def _dh_robot(data, name, source):
    joints = _joint_tables(data, source)
    cols = {k: [] for k in ("a", "d", "alpha", "theta_offset", "lower", "upper", "beta")}
    types = []
    for i, joint in enumerate(joints, start=1):
        where = f"{source}: joint {i}"
        unknown = sorted(set(joint) - _JOINT_KEYS)
        if unknown:
            hint = " (lengths are in mm: a_mm, d_mm)" if unknown[0][0] in "ad" and unknown[0][1:2] == "_" else ""
            raise _unknown_key(where, unknown[0], _JOINT_KEYS, hint)
        kind = _joint_type(joint, where)
        prismatic = kind == PRISMATIC
        _wrong_unit(joint, where, prismatic, ("lower", "upper"))
        types.append(kind)
        for key in ("a_mm", "d_mm"):
            cols[key[0]].append(_finite(joint, key, where))
        cols["alpha"].append(_angle(joint, "alpha", where, True, 0.0))
        cols["theta_offset"].append(_angle(joint, "theta_offset", where, False, 0.0))
        cols["beta"].append(_angle(joint, "beta", where, False, math.nan))
        lo, hi = _limits(joint, where, prismatic)
        cols["lower"].append(lo)
        cols["upper"].append(hi)
    frames = _frames(data, source)
    if PRISMATIC in types:
        hayati = next((i for i, b in enumerate(cols["beta"]) if not math.isnan(b)), None)
        if hayati is not None:
            key = "beta_deg" if "beta_deg" in joints[hayati] else "beta_rad"
            raise RobotFileError(f"{source}: joint {hayati + 1}: key '{key}': Hayati links are for D-H robots of "
                                 "revolute joints only; this robot has a prismatic joint")
        return _build(lambda: SerialChain.from_dh(
            cols["a"], cols["d"], cols["alpha"], cols["theta_offset"], joint_types=types, lower=cols["lower"],
            upper=cols["upper"], name=name, **frames), source)
    return _build(lambda: DHRobot(
        cols["a"], cols["d"], cols["alpha"], cols["theta_offset"], cols["lower"], cols["upper"],
        name=name, beta=cols["beta"], **frames), source)


def _vector3(table, key, where, default):
    if key not in table:
        return np.array(default, dtype=float)
    value = table[key]
    if not isinstance(value, list) or len(value) != 3:
        raise RobotFileError(f"{where}: key '{key}': expected three numbers [x, y, z], got {value!r}")
    out = np.array([_number(v, f"{where}: key '{key}'") for v in value])
    if not np.all(np.isfinite(out)):
        raise RobotFileError(f"{where}: key '{key}': values must be finite, got {value!r}")
    return out


def _placement(table, where):
    """The ``(4, 4)`` placement of a joint or flange table: ``xyz_mm`` and ``rpy_rad`` / ``rpy_deg`` / ``rotation``."""
    given = [k for k in _ROTATION_KEYS if k in table]
    if len(given) > 1:
        raise RobotFileError(f"{where}: give one of '{given[0]}' and '{given[1]}', not both")
    xyz = _vector3(table, "xyz_mm", where, (0.0, 0.0, 0.0))
    if not given:
        T = np.eye(4)
        T[:3, 3] = xyz
        return T
    key = given[0]
    if key != "rotation":
        rpy = _vector3(table, key, where, (0.0, 0.0, 0.0))
        return placement_from_xyz_rpy(xyz, np.radians(rpy) if key == "rpy_deg" else rpy)
    rows = table["rotation"]
    if not (isinstance(rows, list) and len(rows) == 3 and all(isinstance(r, list) and len(r) == 3 for r in rows)):
        raise RobotFileError(f"{where}: key 'rotation': expected a 3 x 3 matrix [[...], [...], [...]], got {rows!r}")
    R = np.array([[_number(v, f"{where}: key 'rotation'") for v in r] for r in rows])
    if not np.all(np.isfinite(R)):
        raise RobotFileError(f"{where}: key 'rotation': values must be finite")
    off = float(np.abs(R @ R.T - np.eye(3)).max())
    if off > ROTATION_TOL or np.linalg.det(R) < 0:
        raise RobotFileError(f"{where}: key 'rotation': not a rotation matrix (R R^T differs from I by {off:.3g}, "
                             f"det {np.linalg.det(R):.6g}; tolerance {ROTATION_TOL:g}); for a hand-written "
                             "rotation use rpy_deg")
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = xyz
    return T


def _name(table, where, default):
    value = table.get("name", default)
    if not isinstance(value, str) or not value.strip():
        raise RobotFileError(f"{where}: key 'name': expected a non-empty string, got {value!r}")
    return value


def _markers(data, source):
    markers = data.get("markers")
    if markers is None:
        return {}
    if not isinstance(markers, dict) or not all(isinstance(m, dict) for m in markers.values()):
        raise RobotFileError(f"{source}: key 'markers': expected [markers.NAME] tables with x_mm, y_mm, z_mm")
    out = {}
    for name, table in markers.items():
        where = f"{source}: [markers.{name}]"
        if not MARKER_NAME.fullmatch(name):
            raise RobotFileError(f"{where}: marker name {name!r}: use letters, digits, '_' and '-' only")
        unknown = sorted(set(table) - set(_MARKER_KEYS))
        if unknown:
            raise _unknown_key(where, unknown[0], _MARKER_KEYS, " (marker points are in mm, tool coordinates)")
        out[name] = [_finite(table, k, where) for k in _MARKER_KEYS]
    return out


def _placement_robot(data, name, source):
    joints = _joint_tables(data, source)
    placements, types, axes, offsets, lower, upper, names = [], [], [], [], [], [], []
    for i, joint in enumerate(joints, start=1):
        where = f"{source}: joint {i}"
        joint_name = _name(joint, where, f"joint{i}")
        if "name" in joint:
            where = f"{source}: joint {i} '{joint_name}'"
        unknown = sorted(set(joint) - _PLACEMENT_JOINT_KEYS)
        if unknown:
            raise _unknown_key(where, unknown[0], _PLACEMENT_JOINT_KEYS)
        if joint_name in names:
            raise RobotFileError(f"{where}: key 'name': '{joint_name}' is also the name of joint "
                                 f"{names.index(joint_name) + 1}")
        kind = _joint_type(joint, where)
        prismatic = kind == PRISMATIC
        _wrong_unit(joint, where, prismatic, ("offset", "lower", "upper"))
        axis = _vector3(joint, "axis", where, (0.0, 0.0, 1.0))
        if np.linalg.norm(axis) < 1e-9:
            raise RobotFileError(f"{where}: key 'axis': the axis is zero")
        placements.append(_placement(joint, where))
        offsets.append(_length(joint, "offset_mm", where, 0.0) if prismatic
                       else _angle(joint, "offset", where, False, 0.0))
        lo, hi = _limits(joint, where, prismatic)
        types.append(kind)
        axes.append(axis)
        lower.append(lo)
        upper.append(hi)
        names.append(joint_name)
    flange = data.get("flange", {})
    where = f"{source}: [flange]"
    if not isinstance(flange, dict):
        raise RobotFileError(f"{where}: expected a table with keys {', '.join(sorted(_FLANGE_KEYS))}")
    unknown = sorted(set(flange) - _FLANGE_KEYS)
    if unknown:
        raise _unknown_key(where, unknown[0], _FLANGE_KEYS)
    placements.append(_placement(flange, where))
    flange_name = _name(flange, where, "flange")
    return _build(lambda: SerialChain(
        placements, types, axes=axes, offsets=offsets, lower=lower, upper=upper, joint_names=names, name=name,
        markers=_markers(data, source), flange_name=flange_name, **_frames(data, source)), source)


def load_robot(path, base_link=None, tip_link=None):
    """Read a robot file: TOML (either form of the module) or URDF (a path ending in ``.urdf``).

    Parameters
    ----------
    path : path-like
    base_link, tip_link : str, optional
        URDF files only: the links the chain runs between (see
        :func:`invcal.model.urdf_import.chain_from_urdf`).

    Returns
    -------
    DHRobot or SerialChain

    Raises
    ------
    RobotFileError
        If the file is missing, is not TOML, or a key is missing, unknown,
        duplicated across units, of the wrong type or out of range; the
        message names the file and the key.
    """
    path = Path(path)
    if path.suffix.lower() == ".urdf":
        from .urdf_import import chain_from_urdf

        return chain_from_urdf(path, base_link, tip_link)
    if base_link is not None or tip_link is not None:
        given = "base_link" if base_link is not None else "tip_link"
        raise RobotFileError(f"{path}: {given} applies to URDF files (.urdf) only, not to a TOML robot file")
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


def _string(text: str) -> str:
    """A TOML basic string (JSON escapes, but no surrogate pairs: non-ASCII is written as is)."""
    return json.dumps(str(text), ensure_ascii=False).replace("\x7f", "\\u007f")


def _floats(values) -> str:
    return "[" + ", ".join(_float(v) for v in values) + "]"


def _frame_lines(robot) -> list:
    lines = []
    for key, comment in (("base", "robot base frame in the instrument frame"),
                         ("tool", "measured point / frame in the flange frame")):
        pose = getattr(robot, f"{key}_pose")
        point = key == "tool" and robot.tool_point
        if point or not np.array_equal(pose, [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]):
            lines += ["", f"[{key}]  # {comment}"]
            lines += [f"{k} = {_float(v)}" for k, v in zip(_FRAME_KEYS, pose)]
            if point:
                lines.append("point = true  # measured as a point (positions only): the rotation is not identified")
    return lines


def _placement_lines(T) -> list:
    return [f"xyz_mm = {_floats(T[:3, 3])}",
            "rotation = [" + ", ".join(_floats(row) for row in T[:3, :3]) + "]"]


def chain_to_toml(chain: SerialChain) -> str:
    """Robot-file text of a :class:`~invcal.model.chain.SerialChain`: the placement form, full precision.

    Rotations are written as matrices (``rotation``), angles in rad, lengths
    in mm, so loading the text gives back an equal chain.
    """
    bad = next((m for m in chain.marker_names if not MARKER_NAME.fullmatch(m)), None)
    if bad is not None:
        raise ValueError(f"marker name {bad!r}: a robot file's marker names are letters, digits, '_' and '-'")
    lines = [
        "# invcal robot file. Joint placements, base to flange:",
        "#   T(q) = B M_0 J_0(q_0 + o_0) ... M_{n-1} J_{n-1}(q_{n-1} + o_{n-1}) M_n X",
        "# M_i: xyz_mm and rotation (rows); J_i: rotation about / translation along axis.",
        "# Lengths in mm, angles in rad.",
        f"name = {_string(chain.name)}",
        'convention = "placement"',
    ]
    for i in range(chain.n):
        prismatic = bool(chain.prismatic[i])
        unit = "mm" if prismatic else "rad"
        lines += ["", "[[joint]]", f"name = {_string(chain.joint_names[i])}",
                  f"type = {_string(chain.joint_types[i])}"]
        lines += _placement_lines(chain.placements[i])
        lines += [f"axis = {_floats(chain.axes[i])}", f"offset_{unit} = {_float(chain.offsets[i])}"]
        if np.isfinite(chain.lower[i]):
            lines.append(f"lower_{unit} = {_float(chain.lower[i])}")
        if np.isfinite(chain.upper[i]):
            lines.append(f"upper_{unit} = {_float(chain.upper[i])}")
    lines += ["", "[flange]  # the flange in the last joint's frame", f"name = {_string(chain.flange_name)}"]
    lines += _placement_lines(chain.placements[chain.n])
    lines += _frame_lines(chain)
    for m, point in zip(chain.marker_names, chain.marker_points):
        key = m if re.fullmatch(r"[A-Za-z0-9_-]+", m) else json.dumps(m)  # TOML bare key, or quoted
        lines += ["", f"[markers.{key}]  # mm, tool coordinates"]
        lines += [f"{k} = {_float(v)}" for k, v in zip(_MARKER_KEYS, point)]
    return "\n".join(lines) + "\n"


def robot_to_toml(robot) -> str:
    """Robot-file text of a robot (``_rad`` keys, full precision).

    A :class:`~invcal.DHRobot` is written in the D-H form, a
    :class:`~invcal.model.chain.SerialChain` in the placement form
    (:func:`chain_to_toml`).
    """
    if isinstance(robot, SerialChain):
        return chain_to_toml(robot)
    lines = [
        "# invcal robot file. Standard Denavit-Hartenberg, base to flange:",
        "#   A_i = Rz(q_i + theta_offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i) [Ry(beta_i) where beta is given]",
        "# Lengths in mm, angles in rad.",
        f"name = {_string(robot.name)}",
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
    lines += _frame_lines(robot)
    return "\n".join(lines) + "\n"


def save_robot(robot, path) -> None:
    """Write a robot file atomically (:func:`robot_to_toml`)."""
    atomic_write_text(path, robot_to_toml(robot))
