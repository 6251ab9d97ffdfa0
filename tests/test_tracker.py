"""Real measuring set-ups: base and tool frames, position-only (laser tracker) measurements.

References: closed forms (a rigid transform applied to known points), the
simulated truth (noise-free data must be reproduced to rounding), the noise
level the simulation draws (the residual must match it).
"""

import json

import numpy as np
import pandas as pd
import pytest
from conftest import write_targets

from invcal import puma560
from invcal.cli import main
from invcal.identify.identification import identify
from invcal.measure.datasets import simulate_dataset
from invcal.measure.measurements import (
    MeasurementFileError,
    Measurements,
    read_measurements,
    write_measurements,
)
from invcal.measure.registration import kabsch, register
from invcal.measure.simulation import (
    SimulatedRobot,
    SimulationConfig,
    random_rotvec,
    tracker_setup,
)
from invcal.model.robot import DHRobot
from invcal.model.rotations import matrix_from_rotvec


def rigid(rng, distance=3000.0):
    B = np.eye(4)
    B[:3, :3] = matrix_from_rotvec(random_rotvec(rng))
    B[:3, 3] = rng.normal(size=3) * distance / np.sqrt(3)
    return B


def test_kabsch_recovers_a_rigid_transform_and_never_a_reflection(rng):
    P = rng.normal(size=(20, 3)) * 300
    B = rigid(rng)
    R, t = kabsch(P, P @ B[:3, :3].T + B[:3, 3])
    np.testing.assert_allclose(R, B[:3, :3], atol=1e-12)  # exact data: rounding only
    np.testing.assert_allclose(t, B[:3, 3], atol=1e-9)
    # mirrored points: the best proper rotation, not the reflection that would fit exactly
    R, _ = kabsch(P, P * np.array([1.0, 1.0, -1.0]))
    assert np.linalg.det(R) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="one line"):
        kabsch(np.outer(np.arange(5.0), [1, 2, 3]), np.outer(np.arange(5.0), [3, 2, 1]))


def test_registration_finds_base_and_tool_point_without_a_guess(rng):
    robot = puma560()
    q = rng.uniform(robot.lower, robot.upper, (60, 6))
    B, X = rigid(rng), np.eye(4)
    X[:3, 3] = [40.0, -70.0, 110.0]
    m = (B @ robot.fk(q) @ X)[:, :3, 3]
    reg = register(robot, q, m)
    assert reg.converged
    # noise-free data of the model itself: the alternation converges to the exact set-up (to 1e-9 mm steps)
    np.testing.assert_allclose(reg.base, B, atol=1e-7)
    np.testing.assert_allclose(reg.tool[:3, 3], X[:3, 3], atol=1e-7)
    assert reg.rms_mm < 1e-7


def tracker_data(seed, geometric_only=True, noise=False):
    config = tracker_setup(np.random.default_rng(seed))
    if geometric_only:
        config = config.geometric_only()
        if noise:
            config = config.replace(tracker_sigma_mm=0.010, tracker_sigma_mm_per_m=0.006)
    return simulate_dataset(seed, config)


def test_noise_free_tracker_data_identify_held_out_positions_to_1e_5_mm():
    """Position only, unknown base (anywhere, any orientation) and reflector, geometric-only truth."""
    data = tracker_data(11)
    meas = data.measurements
    assert not meas.orientation and np.isnan(meas.T[:, :3, :3]).all()
    ident = data.subsets.identification
    held = np.setdiff1d(np.arange(len(meas)), ident)
    res = identify(puma560().with_hayati(), meas.subset(ident), frames=True)
    assert res.success and res.extra["tool"] == "point" and res.extra["position_only"]
    assert np.isnan(res.residuals[:, 3:]).all()
    assert np.linalg.norm(res.residuals[:, :3], axis=1).max() < 1e-6
    truth = data.robot.measured_frame(meas.q[held])[:, :3, 3]
    predicted = res.robot.fk(meas.q[held])[:, :3, 3]
    # exact data and an exact model: what is left is the solver's tolerance (1e-10 on the scaled problem)
    assert np.linalg.norm(predicted - truth, axis=1).max() < 1e-5


def test_tracker_noise_leaves_a_residual_at_the_noise_level():
    data = tracker_data(12, noise=True)
    meas = data.measurements
    res = identify(puma560().with_hayati(), meas, frames=True)
    assert res.success
    c = data.robot.config
    ranges_m = np.linalg.norm(data.robot.measured_frame(meas.q)[:, :3, 3], axis=1) / 1000.0
    sigma = c.tracker_sigma_mm + c.tracker_sigma_mm_per_m * ranges_m
    M, p = len(meas), int(res.free.sum())
    # least squares with p parameters leaves E|r|^2 = 3 sigma^2 (1 - p / 3M) per point on average
    expected = np.sqrt(np.mean(3 * sigma**2) * (1 - p / (3 * M)))
    rms = np.sqrt(np.mean(np.sum(res.residuals[:, :3] ** 2, axis=1)))
    # 288 points x 3 coordinates: the sample RMS scatters by about 1/sqrt(2 x 864) = 2.4 %; allow 10 %
    assert abs(rms / expected - 1) < 0.10, (rms, expected)


def test_base_tool_and_dh_redundancies_are_reported_not_identified():
    data = tracker_data(13)
    meas = data.measurements.subset(data.subsets.identification)
    model = puma560().with_hayati()
    res = identify(model, meas, frames=True)
    absorbed = res.identifiability.absorbed
    dropped = set(res.extra["dropped"])
    assert len(dropped) == 6 and len(absorbed) == 6
    # each left-out parameter is stated as what it duplicates, in the base's and tool's own axes
    pairs = [("dd1_mm", "dbase_z_mm"), ("dtheta1_rad", "dbase_rz_rad")]
    for a, b in pairs:
        assert len(dropped & {a, b}) == 1
        assert any(s.startswith(f"{a} = +1 {b}") or s.startswith(f"{b} = +1 {a}") for s in absorbed), absorbed
    assert res.extra["no_effect"] == []  # the tool's rotation is not even offered for a point
    names = model.error_names(True)
    assert not res.free[[names.index(f"dtool_r{a}_rad") for a in "xyz"]].any()
    # asked to identify everything: refused, with the combinations named
    everything = np.ones(len(names), dtype=bool)
    everything[[names.index(f"dtool_r{a}_rad") for a in "xyz"]] = False
    forced = identify(model, meas, frames=True, free=everything)
    assert not forced.success and forced.status == "not identifiable"
    assert "dd1_mm" in forced.message and "dbase_z_mm" in forced.message
    tool_rot = identify(model, meas, frames=True, free=np.ones(len(names), dtype=bool))
    assert tool_rot.status == "not identifiable" and "dtool_rx_rad" in tool_rot.message


def test_position_only_files(tmp_path, rng):
    robot = puma560()
    q = rng.uniform(-0.7, 0.7, (10, 6))
    T = robot.fk(q)
    T[:, :3, :3] = np.nan
    meas = Measurements(q, T, tuple(f"p{k}" for k in range(10)), "x", orientation=False)
    path = tmp_path / "pos.csv"
    write_measurements(path, meas)
    assert open(path).readline().strip().endswith("x_mm,y_mm,z_mm")
    back = read_measurements(path, robot)
    assert not back.orientation
    np.testing.assert_array_equal(back.positions, meas.positions)
    # some quaternion columns but not all: named
    text = open(path).read().splitlines()
    text[0] += ",qw,qx"
    text[1:] = [line + ",1,0" for line in text[1:]]
    (tmp_path / "half.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(MeasurementFileError, match=r"half.csv, column qy: missing column"):
        read_measurements(tmp_path / "half.csv", robot)
    with pytest.raises(MeasurementFileError, match="position-only"):
        back.require_orientation("this")


def test_a_tool_point_fits_positions_only_even_from_full_poses():
    """A measured cube identified as a point: its rotation is not a parameter, so orientation is not fitted."""
    config = SimulationConfig().geometric_only().replace(tool_rotvec_rad=(0.015, 0.02, 0.0),
                                                         tool_position_mm=(10.0, -20.0, 60.0))
    data = simulate_dataset(8, config)
    res = identify(puma560().with_hayati(), data.measurements, frames=True, tool="point")
    assert res.success and res.robot.tool_point and res.extra["position_only"]
    assert np.isnan(res.residuals[:, 3:]).all()
    assert np.linalg.norm(res.residuals[:, :3], axis=1).max() < 1e-6  # exact data, exact model of the point


def test_repeated_measurements_of_one_pose_are_not_taken_for_metres(tmp_path):
    robot = puma560()
    q = np.tile(np.radians([25, -170, -10, 90, -68, 175]), (5, 1))
    T = robot.fk(q) + np.random.default_rng(0).normal(0, 0.002, (5, 4, 4)) * np.r_[0, 0, 0, 1][None, None, :]
    write_measurements(tmp_path / "rep.csv", Measurements(q, T, ("p",) * 5))
    assert len(read_measurements(tmp_path / "rep.csv", robot)) == 5


def test_positions_in_metres_are_caught_in_any_instrument_frame(tmp_path, rng):
    robot = puma560()
    q = rng.uniform(-0.7, 0.7, (20, 6))
    T = rigid(rng) @ robot.fk(q)  # a tracker 3 m away: far from the base origin is normal
    T[:, :3, :3] = np.nan
    write_measurements(tmp_path / "far.csv", Measurements(q, T, tuple(map(str, range(20))), orientation=False))
    assert len(read_measurements(tmp_path / "far.csv", robot)) == 20
    T[:, :3, 3] /= 1000.0
    write_measurements(tmp_path / "m.csv", Measurements(q, T, tuple(map(str, range(20))), orientation=False))
    with pytest.raises(MeasurementFileError, match="look like metres"):
        read_measurements(tmp_path / "m.csv", robot)


@pytest.fixture(scope="module")
def tracker_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("tracker")
    assert main(["simulate", "--out", str(d / "t.csv"), "--instrument", "tracker", "--seed", "3"]) == 0
    assert main(["identify", "puma560", str(d / "t.csv"), "--out", str(d / "id")]) == 0
    return d


def test_tracker_command_line_end_to_end(tracker_run, tmp_path, capsys):
    d = tracker_run
    setup = json.loads((d / "t.json").read_text())["config"]["simulation"]
    identified = DHRobot.load(d / "id" / "identified.toml")
    # the identified set-up is the true one (a wrong registration would be off by metres), up to a few mm:
    # over one local area the base's position trades against the robot's own geometric and non-geometric
    # errors (measured: 2.6 mm here; a wrong registration would be metres off)
    true_base = SimulatedRobot(SimulationConfig.from_dict(setup)).instrument_frame()
    assert np.linalg.norm(identified.base[:3, 3] - true_base[:3, 3]) < 5.0
    # (rotation: 0.23° here; the base's yaw and tilt also stand in for Δθ1, Δα1 and the sag)
    assert np.degrees(np.arccos(np.clip((np.trace(identified.base[:3, :3].T @ true_base[:3, :3]) - 1) / 2, -1, 1))) < 0.5
    assert np.linalg.norm(identified.tool[:3, 3] - setup["tool_position_mm"]) < 5.0
    report = (d / "id" / "report.md").read_text()
    assert "position-only" in report and "tool point" in report and "dbase_z_mm" in report
    assert identified.tool_point and "point = true" in (d / "id" / "identified.toml").read_text()
    # targets in the robot base frame; the same targets in the tracker's frame give the same joints
    q_t = puma560().fk(np.radians([[25, -170, -10, 90, -68, 175], [20, -160, -5, 85, -60, 170]]))
    T_tool = q_t @ identified.tool
    write_targets(tmp_path / "base.csv", T_tool)
    write_targets(tmp_path / "instr.csv", identified.base @ T_tool)
    ident = str(d / "id" / "identified.toml")
    for name, frame in (("base", "base"), ("instr", "instrument")):
        assert main(["compensate", "--robot", "puma560", "--identified", ident, "--method", "kinematic", "--frame",
                     frame, "--targets", str(tmp_path / f"{name}.csv"), "--out", str(tmp_path / f"{name}_q.csv")]) == 0
    assert "orientations are met only up to the last link" in capsys.readouterr().err
    qb = pd.read_csv(tmp_path / "base_q.csv")
    qi = pd.read_csv(tmp_path / "instr_q.csv")
    assert qb.predicted_orientation_deg.isna().all()  # not known for a tool point: left empty
    cols = [f"q{j}_rad" for j in range(1, 7)]
    assert (qb.status == "converged").all()
    np.testing.assert_allclose(qb[cols].to_numpy(), qi[cols].to_numpy(), atol=1e-9)
    # measured again in the same set-up, evaluated position-only
    assert main(["simulate", "--out", str(tmp_path / "after.csv"), "--instrument", "tracker", "--setup-seed", "3",
                 "--joints", str(tmp_path / "base_q.csv"), "--repeat", "3", "--seed", "9"]) == 0
    capsys.readouterr()
    assert main(["evaluate", "--robot", "puma560", "--identified", ident, "--targets", str(tmp_path / "base.csv"),
                 "--measurements", str(tmp_path / "after.csv"), "--out", str(tmp_path / "ev"), "--frame", "base"]) == 0
    text = capsys.readouterr().out
    assert "not measured (position-only file)" in text
    errors = pd.read_csv(tmp_path / "ev" / "evaluation.csv")
    assert "orientation_error_deg" not in errors and errors.position_error_mm.max() < 0.3


def test_commands_that_need_orientation_say_so(tracker_run, capsys):
    d = tracker_run
    ident = str(d / "id" / "identified.toml")
    assert main(["fit", "pisigma", "--robot", "puma560", "--identified", ident, "--measurements", str(d / "t.csv"),
                 "--out", str(d / "net.json")]) == 2
    err = capsys.readouterr().err
    assert "position-only" in err and "orientation" in err and not (d / "net.json").exists()
    assert main(["identify", "puma560", str(d / "t.csv"), "--out", str(d / "id2"), "--tool", "frame"]) == 2
    assert "--tool point" in capsys.readouterr().err and not (d / "id2").exists()
    assert main(["identify", "puma560", str(d / "t.csv"), "--out", str(d / "id3"), "--no-frames"]) == 2
    assert "drop --no-frames" in capsys.readouterr().err and not (d / "id3").exists()


def test_tracker_study_reports_noise_level_and_spread(tmp_path):
    from invcal.study import tracker

    files = tracker.compute(tmp_path, seed=5, quick=True)
    assert {f.name for f in files} == {"tracker_seeds.csv", "tracker_parameters.csv", "tracker.md", "tracker.json"}
    seeds = pd.read_csv(tmp_path / "tracker_seeds.csv")
    assert seeds.success.all() and len(seeds) == 6
    geo = seeds[seeds.condition == "geometric"]
    # geometric truth: the residual is the tracker noise (the sample RMS of 360 coordinates scatters ~4 %)
    assert np.all(np.abs(geo.residual_over_noise - 1) < 0.15)
    params = pd.read_csv(tmp_path / "tracker_parameters.csv")
    assert {"parameter", "seeds_free", "mean", "sd"} <= set(params.columns)
    assert "SD" in (tmp_path / "tracker.md").read_text()
