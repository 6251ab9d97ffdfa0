"""Robot files: exact round trips, both angle units, and every rejection."""

import numpy as np
import pytest
from conftest import random_robot

from invcal import DHRobot, RobotFileError, puma560, puma560_actual
from invcal.cli import main

GOOD = """
name = "two-link"
convention = "dh"
[[joint]]
a_mm = 300.0
d_mm = 0.0
alpha_deg = -90.0
theta_offset_deg = 10.0
lower_deg = -170.0
upper_deg = 170.0
[[joint]]
a_mm = 250
d_mm = 12.5
alpha_rad = 0.0
"""


def write(tmp_path, text, name="robot.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_round_trip_is_exact(tmp_path, rng):
    hayati = puma560_actual().with_hayati().with_errors(np.eye(1, 24, 5).reshape(6, 4) * 1e-3)
    framed = hayati.with_errors(np.r_[np.zeros(24), rng.normal(size=12)]).renamed("framed")
    assert framed.has_frames
    for robot in (puma560(), puma560_actual(), random_robot(rng, n=7), hayati.renamed("hayati"), framed):
        path = tmp_path / f"{robot.name}.toml"
        robot.save(path)
        back = DHRobot.load(path)
        assert back == robot  # bit-for-bit on every array
        assert "_rad" in path.read_text() and "_deg" not in path.read_text()


def test_degrees_and_defaults(tmp_path):
    robot = DHRobot.load(write(tmp_path, GOOD))
    assert robot.name == "two-link" and robot.n == 2
    np.testing.assert_array_equal(robot.a, [300.0, 250.0])
    assert robot.alpha[0] == np.radians(-90.0)
    assert robot.theta_offset[0] == np.radians(10.0) and robot.theta_offset[1] == 0.0
    assert robot.lower[0] == np.radians(-170.0)
    assert robot.lower[1] == -np.inf and robot.upper[1] == np.inf


@pytest.mark.parametrize(
    "change, message",
    [
        (("alpha_deg = -90.0", "alpha_deg = -90.0\nalpha_rad = 1.0"), "joint 1: give either 'alpha_deg' or 'alpha_rad'"),
        (("alpha_rad = 0.0", ""), "joint 2: missing key 'alpha_deg'"),
        (("d_mm = 12.5", ""), "joint 2: missing key 'd_mm'"),
        (("a_mm = 250", "a_m = 0.25"), "joint 2: unknown key 'a_m'; did you mean 'a_mm'? (lengths are in mm"),
        (("a_mm = 250", 'a_mm = "250"'), "joint 2: key 'a_mm': expected a number"),
        (("a_mm = 250", "a_mm = true"), "joint 2: key 'a_mm': expected a number"),
        (("a_mm = 250", "a_mm = nan"), "joint 2: key 'a_mm': value must be finite"),
        (("alpha_rad = 0.0", "alpha_rad = inf"), "joint 2: key 'alpha_rad': value must be finite"),
        (("lower_deg = -170.0", "lower_deg = 171.0"), "joint 1: key 'lower': the lower limit must be below"),
        (('convention = "dh"', 'convention = "mdh"'), "key 'convention': only 'dh'"),
        (('name = "two-link"', "name = 3"), "key 'name': expected a string"),
        (('name = "two-link"', 'name = "x"\ncolour = "red"'), "unknown key 'colour'"),
        (("[[joint]]", "[joint_]"), "unknown key 'joint_'"),
        (("a_mm = 300.0", "a_mm = = 300.0"), "not valid TOML"),
    ],
)
def test_bad_files_are_rejected_naming_file_and_key(tmp_path, change, message):
    old, new = change
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(RobotFileError) as info:
        DHRobot.load(path)
    assert str(info.value).startswith(str(path))
    assert message in str(info.value)


def test_beta_key_makes_a_hayati_link(tmp_path):
    robot = DHRobot.load(write(tmp_path, GOOD.replace("alpha_rad = 0.0", "alpha_rad = 0.0\nbeta_deg = 0.5")))
    assert list(robot.hayati) == [False, True] and robot.beta[1] == np.radians(0.5)


def test_base_and_tool_tables(tmp_path):
    text = GOOD + "\n[base]\nx_mm = 10.0\nqw = 0.0\nqz = 1.0\n[tool]\nz_mm = 55.5\n"
    robot = DHRobot.load(write(tmp_path, text))
    np.testing.assert_allclose(robot.base[:3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-15)
    assert robot.base[0, 3] == 10.0 and robot.tool[2, 3] == 55.5
    np.testing.assert_array_equal(robot.tool[:3, :3], np.eye(3))
    q = np.array([0.3, -0.2])
    np.testing.assert_allclose(robot.fk(q), robot.base @ robot.with_frames().fk(q) @ robot.tool, atol=1e-12)
    for bad, message in (("[base]\nqw = 0.5\n", "norm"), ("[tool]\nx_m = 1.0\n", "unknown key 'x_m'"),
                         ("[tool]\nx_mm = 'a'\n", "expected a number")):
        with pytest.raises(RobotFileError, match=message):
            DHRobot.load(write(tmp_path, GOOD + "\n" + bad, "bad.toml"))


def test_missing_or_empty_files(tmp_path):
    with pytest.raises(RobotFileError, match="cannot read"):
        DHRobot.load(tmp_path / "absent.toml")
    with pytest.raises(RobotFileError, match="missing key 'joint'"):
        DHRobot.load(write(tmp_path, 'name = "x"\n'))
    with pytest.raises(RobotFileError, match="one or more"):
        DHRobot.load(write(tmp_path, "joint = 3\n"))


def test_cli_show_and_export(tmp_path, capsys):
    out = tmp_path / "puma.toml"
    assert main(["robot", "export", "puma560", str(out)]) == 0
    assert DHRobot.load(out) == puma560()
    assert main(["robot", "show", str(out)]) == 0
    text = capsys.readouterr().out
    assert "431.8000" in text and "-90.0000" in text and "lower_deg" in text
    assert main(["robot", "show", "puma560"]) == 0


def test_cli_errors_exit_2_and_write_nothing(tmp_path, capsys):
    bad = write(tmp_path, GOOD.replace("d_mm = 12.5", ""))
    assert main(["robot", "show", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(bad) in err and "d_mm" in err
    assert main(["robot", "show", "no-such-robot"]) == 2
    out = tmp_path / "x.toml"
    assert main(["robot", "export", "kuka", str(out)]) == 2
    assert not out.exists()
