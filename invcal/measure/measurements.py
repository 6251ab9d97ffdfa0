"""Measurement files: commanded joint values and measured flange poses, CSV.

Columns are found by header name, in any order:

* ``q1_rad`` ... ``qn_rad`` (or ``q1_deg`` ... ``qn_deg``): the commanded
  joint values, one unit for all revolute joints; a prismatic joint ``K``
  (``robot.joint_units[K - 1] == "mm"``) is ``qK_mm``, with no other unit
  (a ``qK_rad`` / ``qK_deg`` column for it, or a ``qK_mm`` column for a
  revolute joint, is refused);
* ``x_mm, y_mm, z_mm``: the measured position of the robot's end frame
  (the flange, or the measured point or frame on the tool: the robot file's
  ``[tool]``; in the long form, the row's marker) in the instrument frame
  (the robot base frame when the robot file has no ``[base]``);
* ``qw, qx, qy, qz``: its measured orientation, a unit quaternion, scalar
  first. A file without these four columns is **position-only** (a laser
  tracker measures a reflector's position, nothing else): identification
  then fits positions only, and the commands that need orientation say so;
* ``point_id`` (optional): a label of the desired pose; repeated
  measurements of one pose share it.

**Long form** (several markers measured at each stop of the robot, motion
capture): the optional columns

* ``pose_id``: one stop of the robot. Rows sharing a ``pose_id`` must have
  the same joint values (to :data:`POSE_JOINT_TOL_RAD` / ``_MM``: each row
  keeps its own), and a (``pose_id``, ``marker``) pair appears once; a
  marker row whose ``x_mm, y_mm, z_mm`` are all empty or NaN is a marker not
  seen (occluded) and is skipped (:attr:`PoseTable.occluded` counts them);
  without a ``point_id`` column, ``point_id`` is the ``pose_id``
  (:attr:`Measurements.pose_id` is the file's ``pose_id``, or ``point_id``
  when the file has no ``pose_id`` column);
* ``marker``: the name of the marker the row measured (letters, digits,
  ``_`` and ``-``; the robot file's ``[markers.NAME]``). Markers are points:
  a file with a ``marker`` column has no quaternion columns.

Other columns are ignored. Reading rejects bad input with one message that
names the file, the row (1-based data row, with its line number) and the
column: a missing column, a value that is not a number, NaN or infinity, a
quaternion whose norm is off 1 by more than 1e-6, some but not all of the
quaternion columns, a row identical to an earlier one, a joint value
outside the robot's limits (deg for revolute, mm for prismatic joints; a
measured value may pass one by :data:`MEASURED_LIMIT_SLACK_RAD` / ``_MM``),
values that look like the wrong unit (positions in metres, joint angles in
degrees under a ``_rad`` header), a joint column in the wrong unit for its
joint type, and the long-form faults above (a pose whose rows differ in a
joint value, a repeated pose and marker, a bad marker name, an empty
``pose_id``, quaternions with markers). The unit checks look at the spread
of the positions, not their distance from an origin, so they hold in any
instrument frame.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..fileio import atomic_write_text, read_user_text
from ..model.robotfile import MARKER_NAME
from ..model.rotations import matrix_from_quaternion, quaternion_from_matrix

QUATERNION_NORM_TOL = 1e-6
#: How far a *measured* joint value may pass its limit before the file is refused (rad, mm): a robot at a
#: soft limit reads a little beyond it (tracking error, encoder resolution); anything further is a wrong
#: column, unit or robot file.
MEASURED_LIMIT_SLACK_RAD = np.radians(1.0)
MEASURED_LIMIT_SLACK_MM = 2.0
#: Rows of one pose may differ in a joint by this much (rad, mm): joint states logged once per marker sample
#: jitter by the encoders' last digits; each row keeps its own values. More is a wrong pose_id.
POSE_JOINT_TOL_RAD = 1e-3
POSE_JOINT_TOL_MM = 0.1
#: No measured position is this far from the instrument (mm): a larger value is a typing error or a wrong unit.
PLAUSIBLE_MM = 1e7
POSITION_COLUMNS = ("x_mm", "y_mm", "z_mm")
QUATERNION_COLUMNS = ("qw", "qx", "qy", "qz")
JOINT_UNITS = ("rad", "mm")


class MeasurementFileError(InputError):
    """A measurement file that cannot be used; the message names file, row and column."""


@dataclass(frozen=True)
class Measurements:
    """Commanded joint values and measured flange poses (or marker points).

    Attributes
    ----------
    q : ndarray, shape (M, n)
        Commanded joint values (rad, mm for prismatic joints).
    T : ndarray, shape (M, 4, 4)
        Measured end-frame poses in the instrument frame (mm). Position-only
        measurements have NaN rotation blocks. In the long form the position
        is that of the row's marker.
    point_id : tuple of str
        Label of each row ('' where the file has none).
    source : str
        Where the data came from (a path, or a description).
    orientation : bool
        False for position-only measurements.
    marker : tuple of str
        The marker each row measured, or ``()`` when the data has no markers
        (then each row measured the end frame). Measurements with markers
        are position-only.
    pose_id : tuple of str
        The robot stop of each row (rows of one stop share their joint
        values). Given as ``()`` it is ``point_id``; it differs from
        ``point_id`` only when a file has both columns.
    joint_units : tuple of str
        ``"rad"`` or ``"mm"`` per joint (the robot's ``joint_units``), the
        unit of ``q``'s columns and of the written ``qK_rad`` / ``qK_mm``
        headers. Given as ``()`` every joint is ``"rad"``.
    occluded : tuple of int
        The file's data rows (1-based) skipped as markers not seen.
    """

    q: np.ndarray
    T: np.ndarray
    point_id: tuple
    source: str = ""
    orientation: bool = True
    marker: tuple = ()
    pose_id: tuple = ()
    joint_units: tuple = ()
    occluded: tuple = ()

    def __post_init__(self):
        q, T = np.asarray(self.q, float), np.asarray(self.T, float)
        if q.ndim != 2 or T.shape != (q.shape[0], 4, 4):
            raise ValueError(f"need q (M, n) and T (M, 4, 4), got {q.shape} and {T.shape}")
        M, n = q.shape
        if len(self.point_id) != M:
            raise ValueError("one point_id per row is needed")
        marker, pose_id = tuple(self.marker), tuple(self.pose_id) or tuple(self.point_id)
        if len(marker) not in (0, M):
            raise ValueError("one marker per row is needed (or none)")
        if marker and self.orientation:
            raise ValueError("measurements of markers are points: orientation must be False")
        if len(pose_id) != M:
            raise ValueError("one pose_id per row is needed (or none)")
        units = tuple(self.joint_units) or ("rad",) * n
        if len(units) != n or any(u not in JOINT_UNITS for u in units):
            raise ValueError(f"joint_units must be {n} of {JOINT_UNITS}, got {units}")
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "T", T)
        object.__setattr__(self, "point_id", tuple(self.point_id))
        object.__setattr__(self, "marker", marker)
        object.__setattr__(self, "pose_id", pose_id)
        object.__setattr__(self, "joint_units", units)

    def __len__(self):
        return self.q.shape[0]

    def subset(self, index) -> Measurements:
        """Rows ``index`` (an integer array or a boolean mask)."""
        index = np.asarray(index)
        if index.dtype == bool:
            index = np.flatnonzero(index)
        return Measurements(self.q[index], self.T[index], tuple(self.point_id[i] for i in index), self.source,
                            self.orientation, tuple(self.marker[i] for i in index) if self.marker else (),
                            tuple(self.pose_id[i] for i in index), self.joint_units)

    @property
    def positions(self) -> np.ndarray:
        """``(M, 3)`` measured positions (mm)."""
        return self.T[:, :3, 3]

    @property
    def marker_names(self) -> tuple:
        """The distinct marker names, in order of first appearance (``()`` without markers)."""
        return tuple(dict.fromkeys(self.marker))

    def marker_index(self, names) -> np.ndarray:
        """``(M,)`` int: each row's marker as an index into ``names`` (e.g. a robot's ``marker_names``).

        Raises
        ------
        ValueError
            If the measurements have no markers, or a row's marker is not in ``names``.
        """
        names = list(names)
        if not self.marker:
            raise ValueError(f"{self.source or 'measurements'}: no marker column (the rows measure the end frame)")
        lookup = {name: k for k, name in enumerate(names)}
        missing = next((m for m in self.marker if m not in lookup), None)
        if missing is not None:
            raise ValueError(f"{self.source or 'measurements'}: marker {missing!r} (row "
                             f"{self.marker.index(missing) + 1}) is not one of {', '.join(names) or 'no markers'}")
        return np.array([lookup[m] for m in self.marker], dtype=int)

    def require_orientation(self, what: str) -> None:
        """Raise :class:`MeasurementFileError` saying that ``what`` needs measured orientations."""
        if not self.orientation:
            raise MeasurementFileError(
                f"{self.source or 'measurements'}: position-only (no qw, qx, qy, qz columns); {what} needs the "
                "measured orientation as well")


def _fail(path, row, column, message):
    where = f"{path}"
    if row is not None:
        where += f", row {row} (line {row + 1})"
    if column is not None:
        where += f", column {column}"
    raise MeasurementFileError(f"{where}: {message}")


def _parse_float(text, path, row, column):
    try:
        value = float(text)
    except ValueError:
        _fail(path, row, column, f"not a number: {text!r}")
    if not math.isfinite(value):
        _fail(path, row, column, f"value must be finite, got {text!r}")
    return value


@dataclass(frozen=True)
class PoseTable:
    """A checked CSV of poses: what :func:`read_pose_table` returns.

    Attributes
    ----------
    q : ndarray, shape (M, n), or None
        Joint values (rad, mm for prismatic joints), if the file has joint columns.
    T : ndarray, shape (M, 4, 4)
        Poses (mm); NaN rotation blocks where the file has no quaternion columns.
    point_id : tuple of str
        The ``point_id`` column, else the ``pose_id`` column, else ''.
    rows : tuple of int
        1-based data-row number of each entry (for messages).
    path : str
    orientation : bool
        The file has the quaternion columns.
    marker : tuple of str
        The ``marker`` column, or ``()`` when the file has none.
    pose_id : tuple of str
        The ``pose_id`` column, or ``()`` when the file has none.
    """

    q: np.ndarray
    T: np.ndarray
    point_id: tuple
    rows: tuple
    path: str
    orientation: bool = True
    marker: tuple = ()
    pose_id: tuple = ()
    occluded: tuple = ()


#: Field separators a measurement file may use (the header decides which); the decimal point is always ".".
DELIMITERS = (",", ";", "\t")


def csv_delimiter(text: str, path) -> str:
    """The field separator of a CSV's header line: ``,`` or, when the header has none, ``;`` or a tab.

    A header with none of them but several words (spaces) is refused: the
    columns cannot be told apart.
    """
    header = text.split("\n", 1)[0]
    for d in DELIMITERS:
        if d in header:
            return d
    if len(header.split()) > 1:
        raise MeasurementFileError(f"{path}, line 1: the header has no field separator (',', ';' or tab): "
                                   f"{header[:60]!r}")
    return ","


def _joint_columns(path, header, robot, required):
    """The joint column of each joint (in joint order) and the unit of the revolute ones (``None``: no columns).

    A revolute joint ``K`` is ``qK_rad`` or ``qK_deg`` (one unit for all), a prismatic one ``qK_mm``.
    """
    n, units = robot.n, robot.joint_units
    has = any(f"q{j}_{u}" in header for j in range(1, n + 1) for u in ("rad", "deg", "mm"))
    cols, unit = [], None
    if not (required or has):
        return cols, unit
    for j in range(1, n + 1):
        rad, deg, mm = f"q{j}_rad", f"q{j}_deg", f"q{j}_mm"
        if units[j - 1] == "mm":
            wrong = next((c for c in (rad, deg) if c in header), None)
            if wrong is not None:
                _fail(path, None, wrong, f"joint {j} is prismatic, its values are lengths in mm: name the column "
                      f"{mm}")
            if mm not in header:
                _fail(path, None, mm, f"missing column (the robot has {n} joints; joint {j} is prismatic, in mm)")
            cols.append(mm)
            continue
        if mm in header:
            _fail(path, None, mm, f"joint {j} is revolute, its values are angles: name the column {rad} (or {deg})")
        if rad in header and deg in header:
            _fail(path, None, rad, f"give either {rad} or {deg}, not both")
        if rad in header or deg in header:
            this = "rad" if rad in header else "deg"
            column = rad if this == "rad" else deg
            if unit is not None and this != unit:
                _fail(path, None, column, "all revolute joint columns must use one unit (_rad or _deg)")
            unit = this
            cols.append(column)
        else:
            _fail(path, None, rad, f"missing column (the robot has {n} joints; {deg} is also accepted)")
    return cols, unit


def _joint_number(h):
    """``K`` of a joint column name ``qK_rad`` / ``qK_deg`` / ``qK_mm``, else ``None``."""
    stem, _, unit = h.partition("_")
    if h.startswith("q") and stem[1:].isdigit() and unit in ("rad", "deg", "mm"):
        return int(stem[1:])
    return None


def read_pose_table(path, robot, joints="required", kind="measurement", orientation="required") -> PoseTable:
    """Read and check a CSV of poses (and joint values) for ``robot``.

    Parameters
    ----------
    path : path-like
        CSV file, header in the first line.
    robot : DHRobot or SerialChain
        Gives the number of joints, their units and their limits.
    joints : {"required", "optional"}
        Whether the joint columns (``q1_rad ...``, ``qK_mm`` for a prismatic joint) must be there.
    kind : str
        What the file is, for messages ("measurement", "targets").
    orientation : {"required", "optional"}
        Whether the quaternion columns must be there (all four or none).

    Raises
    ------
    MeasurementFileError
        On the first problem found, naming the file, row and column.
    """
    path = Path(path)
    text = read_user_text(path, f"{kind} file", MeasurementFileError, encoding="utf-8-sig")
    reader = csv.reader(io.StringIO(text), delimiter=csv_delimiter(text, path))
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        _fail(path, None, None, "the file is empty (a header line is needed)")
    if len(set(header)) != len(header):
        dup = next(h for h in header if header.count(h) > 1)
        _fail(path, None, dup, "the column appears twice")
    n = robot.n
    prismatic = np.asarray(robot.prismatic, dtype=bool)
    joint_cols, unit = _joint_columns(path, header, robot, joints == "required")
    extra = [h for h in header if (_joint_number(h) or 0) > n]
    if extra:
        _fail(path, None, extra[0], f"the robot has only {n} joints")
    for col in POSITION_COLUMNS:
        if col not in header:
            _fail(path, None, col, "missing column")
    present = [c for c in QUATERNION_COLUMNS if c in header]
    has_quat = len(present) == len(QUATERNION_COLUMNS)
    if present and not has_quat:
        missing = next(c for c in QUATERNION_COLUMNS if c not in header)
        _fail(path, None, missing, f"missing column (the file has {', '.join(present)}: give all of qw, qx, qy, qz, "
              "or none for position-only data)")
    index = {h: k for k, h in enumerate(header)}
    has_id, has_pose, has_marker = "point_id" in index, "pose_id" in index, "marker" in index
    if has_marker and present:
        _fail(path, None, present[0], "a file with a marker column is position-only (markers are points): remove "
              "the qw, qx, qy, qz columns")
    if not has_quat and orientation == "required":
        _fail(path, None, "qw", f"missing column: {kind} files need the orientation (qw, qx, qy, qz)")
    numeric = joint_cols + list(POSITION_COLUMNS) + (list(QUATERNION_COLUMNS) if has_quat else [])
    k = len(joint_cols)

    values, ids, rownums, seen, occluded = [], [], [], {}, []
    markers, poses, first_of_pose, pairs = [], [], {}, {}
    for r, fields in enumerate(reader, start=1):
        if not fields or all(not f.strip() for f in fields):
            continue
        if len(fields) != len(header):
            _fail(path, r, None, f"has {len(fields)} fields, the header has {len(header)}")
        if has_marker and all(fields[index[c]].strip().lower() in ("", "nan") for c in POSITION_COLUMNS):
            occluded.append(r)  # a marker the cameras did not see at this pose: nothing measured, not an error
            continue
        row = [_parse_float(fields[index[c]].strip(), path, r, c) for c in numeric]
        values.append(row)
        key = tuple(f.strip() for f in fields)
        if key in seen:
            _fail(path, r, None, f"duplicate of row {seen[key]} (every field identical)")
        seen[key] = r
        marker = fields[index["marker"]].strip() if has_marker else ""
        if has_marker:
            if not MARKER_NAME.fullmatch(marker):
                _fail(path, r, "marker", f"marker name {marker!r}: a marker name is one or more letters, digits, "
                      "'_' and '-'")
            markers.append(marker)
        if has_pose:
            pose = fields[index["pose_id"]].strip()
            if not pose:
                _fail(path, r, "pose_id", "empty; in a file with a pose_id column every row names its pose")
            if pose in first_of_pose:
                r0, row0 = first_of_pose[pose]
                tol = [POSE_JOINT_TOL_MM if c.endswith("_mm") else POSE_JOINT_TOL_RAD * (180 / math.pi
                       if c.endswith("_deg") else 1.0) for c in joint_cols]
                differ = next((j for j in range(k) if abs(row[j] - row0[j]) > tol[j]), None)
                if differ is not None:
                    _fail(path, r, joint_cols[differ], f"pose_id {pose!r}: joint value {row[differ]!r} differs from "
                          f"{row0[differ]!r} in row {r0} of the same pose by more than a reading's jitter (the rows "
                          "of one pose share their joint values; is the pose_id right?)")
            else:
                first_of_pose[pose] = (r, row)
            if (pose, marker) in pairs:
                what = f"pose_id {pose!r} and marker {marker!r}" if has_marker else f"pose_id {pose!r}"
                _fail(path, r, "marker" if has_marker else "pose_id",
                      f"{what} already in row {pairs[pose, marker]} (one row per pose"
                      f"{' and marker' if has_marker else '; without a marker column a pose has one row'})")
            pairs[pose, marker] = r
            poses.append(pose)
        ids.append(fields[index["point_id"]].strip() if has_id else (poses[-1] if has_pose else ""))
        rownums.append(r)
    if not values:
        _fail(path, None, None, "no data rows")
    data = np.array(values)
    q = data[:, :k] if k else None
    pos = data[:, k : k + 3]
    quat = data[:, k + 3 : k + 7] if has_quat else None

    huge = np.argwhere(np.abs(pos) > PLAUSIBLE_MM)
    if huge.size:
        i, j = huge[0]
        _fail(path, rownums[i], POSITION_COLUMNS[j], f"{pos[i, j]:g} mm is not a plausible position (more than "
              f"{PLAUSIBLE_MM / 1e6:g} km from the instrument)")
    if has_quat:
        norm = np.linalg.norm(quat, axis=1)
        bad = np.flatnonzero(np.abs(norm - 1.0) > QUATERNION_NORM_TOL)
        if bad.size:
            i = bad[0]
            _fail(path, rownums[i], "qw", f"quaternion (qw, qx, qy, qz) has norm {norm[i]:.9g}; a unit quaternion "
                  f"is needed (tolerance {QUATERNION_NORM_TOL:g})")

    revolute = np.flatnonzero(~prismatic)
    if q is not None:
        if unit == "deg":
            q = q.copy()
            q[:, revolute] = np.radians(q[:, revolute])
        else:
            big = np.argwhere(np.abs(q[:, revolute]) > 2.0 * np.pi)
            if big.size:
                i, j = big[0][0], revolute[big[0][1]]
                _fail(path, rownums[i], joint_cols[j], f"{q[i, j]:g} rad is more than one turn; the values look "
                      f"like degrees (name the column q{j + 1}_deg)")

    # unit checks that hold in any instrument frame: distances between measured points are those between
    # the robot's end points (a rigid transform keeps them), so the measured cloud must be about as large as
    # the one the nominal model predicts at the commanded joints, and never wider than twice the reach
    reach = float(robot.reach_mm)
    spread = np.linalg.norm(pos - pos.mean(axis=0), axis=1)
    if q is not None and len(pos) > 1:
        p_model = robot.fk(q)[:, :3, 3]
        model_spread = float(np.linalg.norm(p_model - p_model.mean(axis=0), axis=1).max())
        if unit == "deg" and spread.max() > 10.0 and model_spread < 0.1 * spread.max():
            i = int(np.argmax(spread))
            _fail(path, rownums[i], joint_cols[revolute[0]], f"the positions spread over {spread.max():.4g} mm, "
                  f"but read as degrees these joint values move the robot's end point only {model_spread:.3g} mm; "
                  f"the joint values look like radians (name the columns q{revolute[0] + 1}_rad ...)")
        if model_spread > 10.0 and spread.max() < 0.01 * model_spread:
            i = int(np.argmax(spread))
            _fail(path, rownums[i], "x_mm", f"the positions spread over {spread.max():.4g} mm, but the robot's end "
                  f"point moves {model_spread:.0f} mm between these joint values; the positions look like metres "
                  "(x_mm, y_mm, z_mm are mm)")
    elif reach > 100.0 and len(pos) > 2 and 0 < spread.max() < 0.005 * reach:
        i = int(np.argmax(spread))
        _fail(path, rownums[i], "x_mm", f"every position is within {spread.max():.4g} of their mean, but the robot "
              f"reaches {reach:.0f} mm; the positions look like metres (x_mm, y_mm, z_mm are mm)")
    far = np.flatnonzero(spread > 2.0 * reach + 1.0)
    if far.size:
        i = far[0]
        _fail(path, rownums[i], "x_mm", f"position {spread[i]:.6g} mm from the mean of all positions, more than the "
              f"robot's reach across (2 x {reach:.0f} mm); wrong unit?")

    if q is not None:
        # a measured joint reading may pass a soft limit by the controller's tracking error; a commanded
        # value (targets) may not
        slack = np.where(robot.prismatic, MEASURED_LIMIT_SLACK_MM, MEASURED_LIMIT_SLACK_RAD) \
            if kind == "measurement" else 0.0
        outside = np.argwhere((q < robot.lower - slack) | (q > robot.upper + slack))
        if outside.size:
            i, j = outside[0]
            _fail(path, rownums[i], joint_cols[j], _outside(q[i, j], robot, j))

    T = np.zeros((len(values), 4, 4))
    T[:, :3, :3] = matrix_from_quaternion(quat) if has_quat else np.nan
    T[:, :3, 3] = pos
    T[:, 3, 3] = 1.0
    return PoseTable(q, T, tuple(ids), tuple(rownums), str(path), has_quat, tuple(markers), tuple(poses),
                     tuple(occluded))


def _outside(value, robot, j) -> str:
    """The message of joint ``j``'s value (rad or mm) outside its limits, in deg or mm."""
    if robot.prismatic[j]:
        return (f"joint value {value:.6g} mm is outside the limits [{robot.lower[j]:.6g}, {robot.upper[j]:.6g}] mm "
                f"(joint {j + 1} is prismatic)")
    lim = f"[{np.degrees(robot.lower[j]):.6g}, {np.degrees(robot.upper[j]):.6g}] deg"
    return f"joint value {np.degrees(value):.6g} deg is outside the limits {lim}"


def read_measurements(path, robot) -> Measurements:
    """Read and check a measurement file for ``robot`` (see the module docstring).

    Raises
    ------
    MeasurementFileError
        On the first problem found, naming the file, row and column.
    """
    table = read_pose_table(path, robot, joints="required", kind="measurement", orientation="optional")
    return Measurements(table.q, table.T, table.point_id, table.path, table.orientation, table.marker,
                        table.pose_id, tuple(robot.joint_units), table.occluded)


def _fmt(x) -> str:
    return repr(float(x))


def joint_column_names(joint_units) -> list:
    """``q1_rad`` ... with ``qK_mm`` for each ``"mm"`` (prismatic) joint of ``joint_units``."""
    return [f"q{j}_{u}" for j, u in enumerate(joint_units, start=1)]


def measurements_to_csv(meas: Measurements, joint_units=None) -> str:
    """CSV text of measurements, full precision.

    Joint columns ``qK_rad`` or, for a prismatic joint, ``qK_mm``
    (``joint_units``, default ``meas.joint_units``); no quaternion columns
    when position-only; a ``marker`` column when the measurements have
    markers, a ``pose_id`` column when it differs from ``point_id``.
    """
    units = tuple(joint_units) if joint_units is not None else meas.joint_units
    if len(units) != meas.q.shape[1] or any(u not in JOINT_UNITS for u in units):
        raise ValueError(f"joint_units must be {meas.q.shape[1]} of {JOINT_UNITS}, got {units}")
    pose = meas.pose_id != meas.point_id
    marker = bool(meas.marker)
    quat_cols = list(QUATERNION_COLUMNS) if meas.orientation else []
    header = (["point_id"] + (["pose_id"] if pose else []) + (["marker"] if marker else [])
              + joint_column_names(units) + list(POSITION_COLUMNS) + quat_cols)
    quat = quaternion_from_matrix(meas.T[:, :3, :3]) if meas.orientation else np.zeros((len(meas), 0))
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)
    for k in range(len(meas)):
        writer.writerow(
            [meas.point_id[k]]
            + ([meas.pose_id[k]] if pose else [])
            + ([meas.marker[k]] if marker else [])
            + [_fmt(v) for v in meas.q[k]]
            + [_fmt(v) for v in meas.T[k, :3, 3]]
            + [_fmt(v) for v in quat[k]]
        )
    return out.getvalue()


def write_measurements(path, meas: Measurements, joint_units=None) -> None:
    """Write a measurement file atomically (:func:`measurements_to_csv`)."""
    atomic_write_text(path, measurements_to_csv(meas, joint_units))


def read_joint_table(path, robot):
    """The joint values ``q1_rad ... qn_rad`` (and ``point_id``) of a CSV, e.g. ``invcal compensate``'s output.

    A prismatic joint ``K`` is ``qK_mm``. A row whose joint cells are all
    empty (a target ``compensate`` found no nominal solution for) is kept as
    NaN, for the caller to skip; a row with only some empty is refused, like
    every other fault, naming the row and column.

    Returns
    -------
    q : ndarray, shape (M, n)
        rad (mm for prismatic joints); NaN rows where the joints are empty.
    point_id : tuple of str
        The file's ``point_id`` or, where it has none, the row number.
    """
    path = Path(path)
    text = read_user_text(path, "joint file", MeasurementFileError, encoding="utf-8-sig")
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=csv_delimiter(text, path))
    header = [h.strip() for h in next(reader, [])]
    if not header:
        _fail(path, None, None, "the file is empty (a header line is needed)")
    dup = next((h for h in header if header.count(h) > 1), None)
    if dup is not None:
        _fail(path, None, dup, "appears twice in the header")
    cols = joint_column_names(robot.joint_units)
    for j, c in enumerate(cols, start=1):
        if c in header:
            continue
        wrong = next((w for w in (f"q{j}_rad", f"q{j}_deg", f"q{j}_mm") if w in header), None)
        if wrong is not None:
            kind = "prismatic, in mm" if robot.prismatic[j - 1] else "revolute, in rad"
            _fail(path, None, wrong, f"joint {j} is {kind}: name the column {c}")
        _fail(path, None, c, "missing column")
    index = {h: k for k, h in enumerate(header)}
    q, ids = [], []
    for r, fields in enumerate(reader, start=1):
        if not fields or all(not f.strip() for f in fields):
            continue
        if len(fields) != len(header):
            _fail(path, r, None, f"has {len(fields)} fields, the header has {len(header)}")
        cells = [fields[index[c]].strip() for c in cols]
        if any(cells) and not all(cells):
            c = cols[cells.index("")]
            _fail(path, r, c, "empty while other joints of the row have values (a row is skipped only when all "
                  "its joints are empty)")
        empty = not any(cells)
        q.append([np.nan] * len(cols) if empty else [_parse_float(cell, path, r, c) for cell, c in zip(cells, cols)])
        pid = fields[index["point_id"]].strip() if "point_id" in index else ""
        ids.append(pid or str(r))
    if not q:
        _fail(path, None, None, "no data rows")
    q = np.array(q)
    outside = np.argwhere(np.isfinite(q) & ((q < robot.lower) | (q > robot.upper)))
    if outside.size:
        r, j = outside[0]
        if robot.prismatic[j]:
            message = _outside(q[r, j], robot, j)
        else:
            lo, hi = np.degrees(robot.lower[j]), np.degrees(robot.upper[j])
            message = f"joint value {q[r, j]:.6g} rad is outside the limits [{lo:.6g}, {hi:.6g}] deg"
        _fail(path, r + 1, cols[j], message)
    return q, tuple(ids)
