"""Measurement files of chains: prismatic joint columns (qK_mm) and the long form (several markers per pose).

Every comparison is exact: the files are written with ``repr`` floats and the
long form has no quaternions, so positions and joint values come back bit for bit.
"""

import numpy as np
import pytest
from conftest import mutate

from invcal import puma560
from invcal.measure.measurements import (
    MeasurementFileError,
    Measurements,
    measurements_to_csv,
    read_joint_table,
    read_measurements,
    write_measurements,
)
from invcal.model.chain import SerialChain

MARKERS = {"m1": [30.0, 0.0, 10.0], "m-2": [0.0, 40.0, 10.0], "m_3": [-30.0, -20.0, 15.0]}


def chain():
    """R P R, limits in rad and mm, with three markers."""
    return SerialChain.from_dh([100.0, 0.0, 250.0], [350.0, 200.0, 0.0], [np.pi / 2, -np.pi / 2, 0.0],
                               joint_types=["revolute", "prismatic", "revolute"], lower=[-3.0, -150.0, -2.5],
                               upper=[3.0, 300.0, 2.5], name="rpr", markers=MARKERS)


def long_form():
    """Four robot stops (pose_id s1..s4; s3 and s4 repeat target t2), two or three markers each."""
    robot = chain()
    q_pose = np.array([[0.1, 20.0, 0.3], [-1.0, 250.0, 1.2], [2.0, -100.0, -0.7], [2.0, -100.0, -0.7]])
    rows = [(0, "m1"), (0, "m-2"), (0, "m_3"), (1, "m-2"), (1, "m1"), (2, "m1"), (2, "m_3"), (3, "m1"), (3, "m_3")]
    pose = np.array([p for p, _ in rows])
    marker = tuple(m for _, m in rows)
    q = q_pose[pose]
    T = np.full((len(rows), 4, 4), np.nan)
    T[:, 3] = [0.0, 0.0, 0.0, 1.0]
    T[:, :3, 3] = robot.marker_positions(q, [robot.marker_names.index(m) for m in marker])
    point = ("t0", "t1", "t2", "t2")
    return Measurements(q, T, tuple(point[p] for p in pose), "long", False, marker,
                        tuple(f"s{p + 1}" for p in pose), robot.joint_units)


def write(tmp_path, text, name="m.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_long_form_round_trip_and_marker_index(tmp_path):
    meas, robot = long_form(), chain()
    path = tmp_path / "m.csv"
    write_measurements(path, meas)
    assert path.read_text().splitlines()[0] == "point_id,pose_id,marker,q1_rad,q2_mm,q3_rad,x_mm,y_mm,z_mm"
    back = read_measurements(path, robot)
    np.testing.assert_array_equal(back.q, meas.q)
    np.testing.assert_array_equal(back.positions, meas.positions)
    assert back.point_id == meas.point_id and back.pose_id == meas.pose_id and back.marker == meas.marker
    assert back.joint_units == ("rad", "mm", "rad") and not back.orientation
    assert back.marker_names == ("m1", "m-2", "m_3")  # order of first appearance
    np.testing.assert_array_equal(back.marker_index(robot.marker_names), [0, 1, 2, 1, 0, 0, 2, 0, 2])
    np.testing.assert_array_equal(back.marker_index(["m_3", "m-2", "m1"]), [2, 1, 0, 1, 2, 2, 0, 2, 0])
    with pytest.raises(ValueError, match=r"marker 'm-2' \(row 2\) is not one of m1, m_3"):
        back.marker_index(["m1", "m_3"])
    with pytest.raises(ValueError, match="no marker column"):
        Measurements(meas.q, meas.T, meas.point_id, orientation=False).marker_index(["m1"])
    part = back.subset(np.array([False, True, False, True, True, False, False, False, True]))
    assert part.marker == ("m-2", "m-2", "m1", "m_3") and part.pose_id == ("s1", "s2", "s2", "s4")
    assert part.joint_units == back.joint_units and part.point_id == ("t0", "t1", "t1", "t2")


def test_pose_id_without_point_id_is_the_point_id(tmp_path):
    lines = measurements_to_csv(long_form()).splitlines()
    text = "\n".join(",".join(line.split(",")[1:]) for line in lines) + "\n"  # drop the point_id column
    back = read_measurements(write(tmp_path, text), chain())
    assert back.point_id == back.pose_id == long_form().pose_id
    # written again, pose_id (equal to point_id) is not repeated in a column of its own
    assert measurements_to_csv(back).splitlines()[0].startswith("point_id,marker,q1_rad")


def test_prismatic_joint_columns(tmp_path):
    robot = chain()
    q = np.array([[0.1, 20.0, 0.3], [-1.0, 250.0, 1.2], [2.0, -100.0, -0.7]])
    meas = Measurements(q, robot.fk(q), ("a", "b", "c"), orientation=True, joint_units=robot.joint_units)
    text = measurements_to_csv(meas)
    assert text.splitlines()[0] == "point_id,q1_rad,q2_mm,q3_rad,x_mm,y_mm,z_mm,qw,qx,qy,qz"
    back = read_measurements(write(tmp_path, text), robot)
    np.testing.assert_array_equal(back.q, q)  # 250 mm is not taken for degrees: the check is for revolute joints
    # degrees for the revolute joints only; the prismatic column stays mm
    deg = text.replace("q1_rad", "q1_deg").replace("q3_rad", "q3_deg").splitlines()
    rows = [line.split(",") for line in deg[1:]]
    for r in rows:
        r[1], r[3] = repr(float(np.degrees(float(r[1])))), repr(float(np.degrees(float(r[3]))))
    back = read_measurements(write(tmp_path, "\n".join([deg[0]] + [",".join(r) for r in rows]) + "\n", "d.csv"), robot)
    np.testing.assert_allclose(back.q, q, rtol=0, atol=1e-15)  # rad -> deg -> rad: one rounding of numbers below 3
    # the joint table of compensate's output reads qK_mm too
    q_back, ids = read_joint_table(write(tmp_path, text, "j.csv"), robot)
    np.testing.assert_array_equal(q_back, q)
    assert ids == ("a", "b", "c")
    with pytest.raises(MeasurementFileError, match=r"j2\.csv, column q2_rad: joint 2 is prismatic, in mm: name the "
                       "column q2_mm"):
        read_joint_table(write(tmp_path, text.replace("q2_mm", "q2_rad"), "j2.csv"), robot)
    outside = text.replace(",20.0,", ",320.0,")
    with pytest.raises(MeasurementFileError, match=r"row 1 \(line 2\), column q2_mm: joint value 320 mm is outside "
                       r"the limits \[-150, 300\] mm"):
        read_joint_table(write(tmp_path, outside, "j3.csv"), robot)
    # a D-H robot's columns are rad, as before
    assert measurements_to_csv(Measurements(q, robot.fk(q), ("a", "b", "c"))).startswith("point_id,q1_rad,q2_rad,")
    puma = Measurements(np.zeros((1, 6)), puma560().fk(np.zeros((1, 6))), ("",), joint_units=puma560().joint_units)
    assert measurements_to_csv(puma).startswith("point_id,q1_rad,q2_rad,q3_rad,q4_rad,q5_rad,q6_rad,x_mm")


def set_pose(text, pose, column, value):
    """``text`` with ``column`` set to ``value`` in every row of pose ``pose``."""
    lines = text.splitlines()
    k = lines[0].split(",").index("pose_id")
    for r in range(1, len(lines)):
        if lines[r].split(",")[k] == pose:
            text = mutate(text, r, column, value)
    return text


def add_columns(text, names, values):
    lines = text.splitlines()
    return "\n".join([lines[0] + "," + ",".join(names)] + [line + "," + ",".join(values) for line in lines[1:]]) + "\n"


LONG = measurements_to_csv(long_form())


@pytest.mark.parametrize(
    "text, row, column, message",
    [
        (mutate(LONG, 2, "q2_mm", "21.0"), 2, "q2_mm", 
         "pose_id 's1': joint value 21.0 differs from 20.0 in row 1 of the same pose"),
        (mutate(LONG, 2, "marker", "m1"), 2, "marker", "pose_id 's1' and marker 'm1' already in row 1"),
        (mutate(LONG, 3, "marker", "m 3"), 3, "marker", "marker name 'm 3'"),
        (mutate(LONG, 3, "marker", ""), 3, "marker", "marker name ''"),
        (mutate(LONG, 4, "pose_id", ""), 4, "pose_id", "empty"),
        (add_columns(LONG, ["qw", "qx", "qy", "qz"], ["1.0", "0.0", "0.0", "0.0"]), None, "qw",
         "a file with a marker column is position-only (markers are points)"),
        (LONG.replace("q2_mm", "q2_rad"), None, "q2_rad", 
         "joint 2 is prismatic, its values are lengths in mm: name the column q2_mm"),
        (LONG.replace("q2_mm", "q2_deg"), None, "q2_deg", "joint 2 is prismatic"),
        (LONG.replace("q1_rad", "q1_mm"), None, "q1_mm", 
         "joint 1 is revolute, its values are angles: name the column q1_rad (or q1_deg)"),
        (LONG.replace("q2_mm", "q2_x"), None, "q2_mm", "missing column (the robot has 3 joints; joint 2 is prismatic"),
        (add_columns(LONG, ["q4_mm"], ["0.0"]), None, "q4_mm", "the robot has only 3 joints"),
        (LONG + LONG.splitlines()[3] + "\n", 10, None, "duplicate of row 3"),
        (set_pose(set_pose(LONG, "s3", "q2_mm", "400.0"), "s4", "q2_mm", "400.0"), 6, "q2_mm",
         "joint value 400 mm is outside the limits [-150, 300] mm (joint 2 is prismatic)"),
        (set_pose(LONG, "s1", "q3_rad", "17.0"), 1, "q3_rad", "17 rad is more than one turn"),
        (set_pose(LONG, "s1", "q2_mm", "17.0"), None, None, None),  # a prismatic joint has no such check
    ],
)
def test_long_form_refusals_name_file_row_and_column(tmp_path, text, row, column, message):
    path = write(tmp_path, text)
    if message is None:
        read_measurements(path, chain())
        return
    with pytest.raises(MeasurementFileError) as info:
        read_measurements(path, chain())
    got = str(info.value)
    assert got.startswith(str(path)) and message in got and "\n" not in got
    assert f"row {row} (line {row + 1})" in got if row is not None else ", row " not in got
    if column is not None:
        assert f"column {column}" in got


def test_markers_need_position_only_measurements():
    meas = long_form()
    with pytest.raises(ValueError, match="markers are points"):
        Measurements(meas.q, meas.T, meas.point_id, orientation=True, marker=meas.marker)
    with pytest.raises(ValueError, match="one marker per row"):
        Measurements(meas.q, meas.T, meas.point_id, orientation=False, marker=("m1",))
    with pytest.raises(ValueError, match="joint_units"):
        Measurements(meas.q, meas.T, meas.point_id, joint_units=("rad", "deg", "rad"))


def test_what_a_motion_capture_export_looks_like_is_read(tmp_path):
    """Occluded markers (empty or NaN positions) are skipped and counted; names like ``Hand:BL`` are markers;
    joint states logged per marker sample may jitter within POSE_JOINT_TOL (each row keeps its own)."""
    robot = chain()
    text = mutate(LONG, 2, "x_mm", "")
    text = mutate(mutate(mutate(text, 2, "y_mm", ""), 2, "z_mm", ""), 4, "x_mm", "NaN")
    text = mutate(mutate(mutate(text, 4, "y_mm", "nan"), 4, "z_mm", "NaN"), 5, "marker", "Hand:BL")
    text = mutate(text, 3, "q1_rad", repr(0.1 + 1e-5))  # a reading's jitter within pose s1
    meas = read_measurements(write(tmp_path, text), robot.with_markers({**MARKERS, "Hand:BL": [0, 0, 0]}))
    assert meas.occluded == (2, 4) and len(meas) == len(long_form()) - 2
    assert "Hand:BL" in meas.marker and meas.q[1, 0] == pytest.approx(0.1 + 1e-5, abs=0)
