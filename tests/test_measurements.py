"""Measurement files: round trip, and every rejection naming file, row and column."""

import numpy as np
import pytest
from conftest import mutate

from invcal import puma560
from invcal.measure.measurements import (
    MeasurementFileError,
    Measurements,
    read_measurements,
    write_measurements,
)

HEADER = "point_id,q1_rad,q2_rad,q3_rad,q4_rad,q5_rad,q6_rad,x_mm,y_mm,z_mm,qw,qx,qy,qz"


def good_rows(n=3):
    robot = puma560()
    q = np.array([[0.1 * k, -2.5, 0.3, 0.4, 0.8, 1.0] for k in range(n)])
    T = robot.fk(q)
    return Measurements(q, T, tuple(f"p{k}" for k in range(n)), "test")


def write(tmp_path, text, name="m.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def csv_text(meas):
    from invcal.measure.measurements import measurements_to_csv

    return measurements_to_csv(meas)


def test_round_trip(tmp_path):
    meas = good_rows()
    path = tmp_path / "m.csv"
    write_measurements(path, meas)
    back = read_measurements(path, puma560())
    np.testing.assert_array_equal(back.q, meas.q)
    # poses go through a unit quaternion: equal to rounding of numbers of order 1000 mm
    assert np.abs(back.T - meas.T).max() < 1e-12 * 1000
    assert back.point_id == meas.point_id
    assert path.read_text().splitlines()[0] == HEADER


def test_columns_found_by_name_and_degrees_accepted(tmp_path):
    meas = good_rows()
    lines = csv_text(meas).splitlines()
    header = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    order = list(reversed(range(len(header))))  # any column order
    deg_header = [h.replace("_rad", "_deg") for h in header]
    deg_rows = [[str(np.degrees(float(v))) if h.endswith("_rad") else v for h, v in zip(header, r)] for r in rows]
    text = "\n".join([",".join(deg_header[k] for k in order)] + [",".join(r[k] for k in order) for r in deg_rows])
    back = read_measurements(write(tmp_path, text + "\n"), puma560())
    np.testing.assert_allclose(back.q, meas.q, rtol=0, atol=1e-14)
    # no point_id column: labels are empty
    text = "\n".join(",".join(r[1:]) for r in [header] + rows)
    assert read_measurements(write(tmp_path, text + "\n", "n.csv"), puma560()).point_id == ("", "", "")


@pytest.mark.parametrize(
    "edit, row, column, message",
    [
        (lambda t: t.replace("q3_rad", "q3_x"), None, "q3_rad", "missing column"),
        (lambda t: t.replace(",qz", ",q_z"), None, "qz", "missing column"),
        (lambda t: mutate(t, 2, "y_mm", "nan"), 2, "y_mm", "value must be finite"),
        (lambda t: mutate(t, 3, "q2_rad", "inf"), 3, "q2_rad", "value must be finite"),
        (lambda t: mutate(t, 1, "x_mm", "12,5".replace(",", ";")), 1, "x_mm", "not a number"),
        (lambda t: mutate(t, 2, "qw", "0.9"), 2, "qw", "norm"),
        (lambda t: t + t.splitlines()[2] + "\n", 4, None, "duplicate of row 2"),
        (lambda t: mutate(t, 3, "q5_rad", "1.9"), 3, "q5_rad", "outside the limits"),
        (lambda t: mutate(t, 1, "q4_rad", "40.0"), 1, "q4_rad", "look like degrees"),
    ],
)
def test_rejections_name_file_row_and_column(tmp_path, edit, row, column, message):
    path = write(tmp_path, edit(csv_text(good_rows())))
    with pytest.raises(MeasurementFileError) as info:
        read_measurements(path, puma560())
    text = str(info.value)
    assert text.startswith(str(path)) and message in text
    if row is not None:
        assert f"row {row} (line {row + 1})" in text
    if column is not None:
        assert f"column {column}" in text


def test_positions_in_metres_are_rejected(tmp_path):
    meas = good_rows()
    T = meas.T.copy()
    T[:, :3, 3] /= 1000.0  # metres written under _mm headers
    path = tmp_path / "m.csv"
    write_measurements(path, Measurements(meas.q, T, meas.point_id))
    with pytest.raises(MeasurementFileError, match="look like metres"):
        read_measurements(path, puma560())


def test_empty_and_unreadable_files(tmp_path):
    with pytest.raises(MeasurementFileError, match="cannot read"):
        read_measurements(tmp_path / "absent.csv", puma560())
    with pytest.raises(MeasurementFileError, match="empty"):
        read_measurements(write(tmp_path, ""), puma560())
    with pytest.raises(MeasurementFileError, match="no data rows"):
        read_measurements(write(tmp_path, HEADER + "\n"), puma560())
    with pytest.raises(MeasurementFileError, match="fields"):
        read_measurements(write(tmp_path, HEADER + "\n1,2,3\n"), puma560())
