"""Measurement files: commanded joint values and measured flange poses, CSV.

Columns are found by header name, in any order:

* ``q1_rad`` ... ``qn_rad`` (or ``q1_deg`` ... ``qn_deg``): the commanded
  joint values;
* ``x_mm, y_mm, z_mm``: the measured position of the robot's end frame
  (the flange, or the measured point or frame on the tool: the robot file's
  ``[tool]``) in the instrument frame (the robot base frame when the robot
  file has no ``[base]``);
* ``qw, qx, qy, qz``: its measured orientation, a unit quaternion, scalar
  first. A file without these four columns is **position-only** (a laser
  tracker measures a reflector's position, nothing else): identification
  then fits positions only, and the commands that need orientation say so;
* ``point_id`` (optional): a label of the desired pose; repeated
  measurements of one pose share it.

Other columns are ignored. Reading rejects bad input with one message that
names the file, the row (1-based data row, with its line number) and the
column: a missing column, a value that is not a number, NaN or infinity, a
quaternion whose norm is off 1 by more than 1e-6, some but not all of the
quaternion columns, a row identical to an earlier one, a joint value
outside the robot's limits, and values that look like the wrong unit
(positions in metres, joint angles in degrees under a ``_rad`` header).
The unit checks look at the spread of the positions, not their distance
from an origin, so they hold in any instrument frame.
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
from ..model.rotations import matrix_from_quaternion, quaternion_from_matrix

QUATERNION_NORM_TOL = 1e-6
#: No measured position is this far from the instrument (mm): a larger value is a typing error or a wrong unit.
PLAUSIBLE_MM = 1e7
POSITION_COLUMNS = ("x_mm", "y_mm", "z_mm")
QUATERNION_COLUMNS = ("qw", "qx", "qy", "qz")


class MeasurementFileError(InputError):
    """A measurement file that cannot be used; the message names file, row and column."""


@dataclass(frozen=True)
class Measurements:
    """Commanded joint values and measured flange poses.

    Attributes
    ----------
    q : ndarray, shape (M, n)
        Commanded joint values (rad).
    T : ndarray, shape (M, 4, 4)
        Measured end-frame poses in the instrument frame (mm). Position-only
        measurements have NaN rotation blocks.
    point_id : tuple of str
        Label of each row ('' where the file has none).
    source : str
        Where the data came from (a path, or a description).
    orientation : bool
        False for position-only measurements.
    """

    q: np.ndarray
    T: np.ndarray
    point_id: tuple
    source: str = ""
    orientation: bool = True

    def __post_init__(self):
        q, T = np.asarray(self.q, float), np.asarray(self.T, float)
        if q.ndim != 2 or T.shape != (q.shape[0], 4, 4):
            raise ValueError(f"need q (M, n) and T (M, 4, 4), got {q.shape} and {T.shape}")
        if len(self.point_id) != q.shape[0]:
            raise ValueError("one point_id per row is needed")
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "T", T)

    def __len__(self):
        return self.q.shape[0]

    def subset(self, index) -> "Measurements":
        """Rows ``index`` (an integer array or a boolean mask)."""
        index = np.asarray(index)
        if index.dtype == bool:
            index = np.flatnonzero(index)
        return Measurements(self.q[index], self.T[index], tuple(self.point_id[i] for i in index), self.source,
                            self.orientation)

    @property
    def positions(self) -> np.ndarray:
        """``(M, 3)`` measured positions (mm)."""
        return self.T[:, :3, 3]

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
        Joint values (rad), if the file has joint columns.
    T : ndarray, shape (M, 4, 4)
        Poses (mm); NaN rotation blocks where the file has no quaternion columns.
    point_id : tuple of str
    rows : tuple of int
        1-based data-row number of each entry (for messages).
    path : str
    orientation : bool
        The file has the quaternion columns.
    """

    q: np.ndarray
    T: np.ndarray
    point_id: tuple
    rows: tuple
    path: str
    orientation: bool = True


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


def read_pose_table(path, robot, joints="required", kind="measurement", orientation="required") -> PoseTable:
    """Read and check a CSV of poses (and joint values) for ``robot``.

    Parameters
    ----------
    path : path-like
        CSV file, header in the first line.
    robot : DHRobot
        Gives the number of joints and their limits.
    joints : {"required", "optional"}
        Whether the ``q1_rad ... qn_rad`` columns must be there.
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
    joint_cols, unit = [], None
    has_joints = any(f"q{j}_{u}" in header for j in range(1, n + 1) for u in ("rad", "deg"))
    if joints == "required" or has_joints:
        for j in range(1, n + 1):
            rad, deg = f"q{j}_rad", f"q{j}_deg"
            if rad in header and deg in header:
                _fail(path, None, rad, f"give either {rad} or {deg}, not both")
            if rad in header or deg in header:
                this = "rad" if rad in header else "deg"
                column = rad if this == "rad" else deg
                if unit is not None and this != unit:
                    _fail(path, None, column, "all joint columns must use one unit (_rad or _deg)")
                unit = this
                joint_cols.append(column)
            else:
                _fail(path, None, f"q{j}_rad",
                      f"missing column (the robot has {n} joints; q{j}_deg is also accepted)")
    extra = [h for h in header if h.startswith("q") and h[1:].split("_")[0].isdigit()
             and h.endswith(("_rad", "_deg")) and int(h[1:].split("_")[0]) > n]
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
    if not has_quat and orientation == "required":
        _fail(path, None, "qw", f"missing column: {kind} files need the orientation (qw, qx, qy, qz)")
    index = {h: k for k, h in enumerate(header)}
    has_id = "point_id" in index
    numeric = joint_cols + list(POSITION_COLUMNS) + (list(QUATERNION_COLUMNS) if has_quat else [])

    values, ids, rownums, seen = [], [], [], {}
    for r, fields in enumerate(reader, start=1):
        if not fields or all(not f.strip() for f in fields):
            continue
        if len(fields) != len(header):
            _fail(path, r, None, f"has {len(fields)} fields, the header has {len(header)}")
        values.append([_parse_float(fields[index[c]].strip(), path, r, c) for c in numeric])
        key = tuple(f.strip() for f in fields)
        if key in seen:
            _fail(path, r, None, f"duplicate of row {seen[key]} (every field identical)")
        seen[key] = r
        ids.append(fields[index["point_id"]].strip() if has_id else "")
        rownums.append(r)
    if not values:
        _fail(path, None, None, "no data rows")
    data = np.array(values)
    k = len(joint_cols)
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

    if q is not None:
        if unit == "deg":
            q = np.radians(q)
        else:
            big = np.argwhere(np.abs(q) > 2.0 * np.pi)
            if big.size:
                i, j = big[0]
                _fail(path, rownums[i], joint_cols[j], f"{q[i, j]:g} rad is more than one turn; the values look "
                      f"like degrees (name the column q{j + 1}_deg)")

    # unit checks that hold in any instrument frame: distances between measured points are those between
    # the robot's end points (a rigid transform keeps them), so the measured cloud must be about as large as
    # the one the nominal model predicts at the commanded joints, and never wider than twice the reach
    reach = float(np.sum(np.abs(robot.a)) + np.sum(np.abs(robot.d)) + np.linalg.norm(robot.tool[:3, 3]))
    spread = np.linalg.norm(pos - pos.mean(axis=0), axis=1)
    if q is not None and len(pos) > 1:
        p_model = robot.fk(q)[:, :3, 3]
        model_spread = float(np.linalg.norm(p_model - p_model.mean(axis=0), axis=1).max())
        if unit == "deg" and spread.max() > 10.0 and model_spread < 0.1 * spread.max():
            i = int(np.argmax(spread))
            _fail(path, rownums[i], joint_cols[0], f"the positions spread over {spread.max():.4g} mm, but read as "
                  f"degrees these joint values move the robot's end point only {model_spread:.3g} mm; the joint "
                  f"values look like radians (name the columns q1_rad ...)")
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
        outside = np.argwhere((q < robot.lower) | (q > robot.upper))
        if outside.size:
            i, j = outside[0]
            lim = f"[{np.degrees(robot.lower[j]):.6g}, {np.degrees(robot.upper[j]):.6g}] deg"
            _fail(path, rownums[i], joint_cols[j],
                  f"joint value {np.degrees(q[i, j]):.6g} deg is outside the limits {lim}")

    T = np.zeros((len(values), 4, 4))
    T[:, :3, :3] = matrix_from_quaternion(quat) if has_quat else np.nan
    T[:, :3, 3] = pos
    T[:, 3, 3] = 1.0
    return PoseTable(q, T, tuple(ids), tuple(rownums), str(path), has_quat)


def read_measurements(path, robot) -> Measurements:
    """Read and check a measurement file for ``robot`` (see the module docstring).

    Raises
    ------
    MeasurementFileError
        On the first problem found, naming the file, row and column.
    """
    table = read_pose_table(path, robot, joints="required", kind="measurement", orientation="optional")
    return Measurements(table.q, table.T, table.point_id, table.path, table.orientation)


def _fmt(x) -> str:
    return repr(float(x))


def measurements_to_csv(meas: Measurements) -> str:
    """CSV text of measurements (``_rad`` joint columns, full precision; no quaternion columns when position-only)."""
    n = meas.q.shape[1]
    quat_cols = list(QUATERNION_COLUMNS) if meas.orientation else []
    header = ["point_id"] + [f"q{j}_rad" for j in range(1, n + 1)] + list(POSITION_COLUMNS) + quat_cols
    quat = quaternion_from_matrix(meas.T[:, :3, :3]) if meas.orientation else np.zeros((len(meas), 0))
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)
    for k in range(len(meas)):
        writer.writerow(
            [meas.point_id[k]]
            + [_fmt(v) for v in meas.q[k]]
            + [_fmt(v) for v in meas.T[k, :3, 3]]
            + [_fmt(v) for v in quat[k]]
        )
    return out.getvalue()


def write_measurements(path, meas: Measurements) -> None:
    """Write a measurement file atomically."""
    atomic_write_text(path, measurements_to_csv(meas))


def read_joint_table(path, robot):
    """The joint values ``q1_rad ... qn_rad`` (and ``point_id``) of a CSV, e.g. ``invcal compensate``'s output.

    A row whose joint cells are all empty (a target ``compensate`` found no
    nominal solution for) is kept as NaN, for the caller to skip; a row with
    only some empty is refused, like every other fault, naming the row and
    column.

    Returns
    -------
    q : ndarray, shape (M, n)
        rad; NaN rows where the joints are empty.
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
    cols = [f"q{j}_rad" for j in range(1, robot.n + 1)]
    missing = [c for c in cols if c not in header]
    if missing:
        _fail(path, None, missing[0], "missing column")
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
        lo, hi = np.degrees(robot.lower[j]), np.degrees(robot.upper[j])
        _fail(path, r + 1, cols[j], f"joint value {q[r, j]:.6g} rad is outside the limits [{lo:.6g}, {hi:.6g}] deg")
    return q, tuple(ids)
