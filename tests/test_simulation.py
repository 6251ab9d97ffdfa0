"""The simulated true robot, its instrument and the calibration area."""

import subprocess
import sys

import numpy as np
import pytest

from invcal import DHRobot, pose_error, puma560, puma560_configuration
from invcal.measure.area import CalibrationArea, orientation_offset, paper_subsets
from invcal.measure.datasets import simulate_dataset
from invcal.measure.simulation import SimulatedRobot, SimulationConfig


def test_gravity_torque_closed_form():
    # A planar 2R arm in the vertical x-z plane: joint 1 about the vertical
    # (no gravity torque), joint 2 about a horizontal axis; a point mass m at
    # distance r along the link at angle q2 gives tau2 = -m g r cos(q2).
    robot = DHRobot([0.0, 500.0], [0.0, 0.0], [np.pi / 2, 0.0], name="arm")
    config = SimulationConfig(
        geometric_errors=((0, 0, 0, 0), (0, 0, 0, 0)), body_masses_kg=(3.0,), body_links=(2,),
        body_com_mm=((-200.0, 0.0, 0.0),), joint_stiffness_Nm_per_rad=(np.inf, 1e4),
        transmission_amplitude_rad=(0.0, 0.0), transmission_cycles_per_rev=(1.0, 1.0),
        transmission_phase_rad=(0.0, 0.0), tool_rotvec_rad=(0.0, 0.0, 0.0),
    )
    sim = SimulatedRobot(config, robot)
    q2 = np.linspace(-1.5, 1.5, 7)
    q = np.stack([np.zeros_like(q2), q2], axis=1)
    tau = sim.gravity_torque(q)
    # the mass sits 300 mm from joint 2 (500 - 200) along the link
    np.testing.assert_allclose(tau[:, 1], -3.0 * 9.81 * 0.3 * np.cos(q2), rtol=0, atol=1e-12)
    np.testing.assert_allclose(tau[:, 0], 0.0, atol=1e-12)
    # the joint gives way in the direction of the torque: the arm sags
    np.testing.assert_allclose(sim.joint_deviation(q)[:, 1], tau[:, 1] / 1e4, rtol=1e-14)


def test_transmission_error_formula():
    c = SimulationConfig()
    sim = SimulatedRobot(c.replace(joint_stiffness_Nm_per_rad=(np.inf,) * 6))
    q = np.random.default_rng(0).uniform(-1, 1, (5, 6))
    expected = np.array(c.transmission_amplitude_rad) * np.sin(
        np.array(c.transmission_cycles_per_rev) * q + np.array(c.transmission_phase_rad))
    np.testing.assert_allclose(sim.joint_deviation(q), expected, rtol=0, atol=1e-18)


def test_geometric_only_truth_is_the_table2_robot():
    sim = SimulatedRobot(SimulationConfig().geometric_only())
    q = np.random.default_rng(1).uniform(-1, 1, (4, 6))
    T = sim.measure(q, np.random.default_rng(2))
    np.testing.assert_array_equal(T, sim.geometric.fk(q))
    assert sim.geometric == puma560().with_errors(np.array(SimulationConfig().geometric_errors)).renamed(
        sim.geometric.name)


def test_noise_magnitudes():
    # 20000 draws: the sample SD is within 3 % of sigma with overwhelming probability
    c = SimulationConfig().replace(repeatability_sigma_rad=0.0)
    sim = SimulatedRobot(c)
    q = np.tile(np.radians(CalibrationArea().centre_q_deg), (20000, 1))
    e = pose_error(sim.measure(q, np.random.default_rng(3)), sim.measured_frame(q))
    np.testing.assert_allclose(e[:, :3].std(axis=0), c.cmm_position_sigma_mm, rtol=0.03)
    np.testing.assert_allclose(e[:, 3:].std(axis=0), c.cmm_orientation_sigma_rad, rtol=0.03)


def test_calibration_area_grid():
    area = CalibrationArea()
    assert str(puma560_configuration(area.centre_q)) == "RIGHT-ABOVE-UP"
    offsets = area.grid_offsets()
    assert offsets.shape == (288, 6)
    np.testing.assert_allclose(offsets.max(axis=0), [200 / 3, 150, 200 / 3, *np.radians([11.25, 22.5, 33.75])])
    T = area.poses_from_offsets(offsets)
    q, valid = area.commanded_joints(T)
    assert valid.all()
    robot = puma560()
    assert robot.within_limits(q).all()
    assert np.abs(robot.fk(q) - T).max() < 1e-9
    # offsets are recovered: positions along base axes, orientation as Ry Rx Rz about the centre frame
    Tc = area.centre_pose()
    np.testing.assert_allclose(T[:, :3, 3] - Tc[:3, 3], offsets[:, :3], atol=1e-9)
    np.testing.assert_allclose(Tc[:3, :3].T @ T[:, :3, :3], orientation_offset(offsets[:, 3:]), atol=1e-12)
    # away from the wrist singularity everywhere
    assert np.degrees(np.abs(q[:, 4]).min()) > 50.0


def test_area_scale_drops_unreachable_poses():
    small = CalibrationArea(scale=0.25)
    T = small.poses_from_offsets(small.grid_offsets())
    assert small.commanded_joints(T)[1].all()
    big = CalibrationArea(scale=3.0)
    T = big.poses_from_offsets(big.grid_offsets())
    q, valid = big.commanded_joints(T)
    assert 0 < valid.sum() < 288 and np.isnan(q[~valid]).all()


def test_subsets():
    s = paper_subsets(np.random.default_rng(4), 288)
    assert (s.identification.size, s.training.size, s.test.size) == (120, 144, 100)
    assert not np.intersect1d(s.training, s.test).size  # test poses are not training poses
    assert np.unique(s.identification).size == 120


def test_dataset_is_deterministic_and_seeded():
    a, b, c = simulate_dataset(5), simulate_dataset(5), simulate_dataset(6)
    np.testing.assert_array_equal(a.measurements.T, b.measurements.T)
    np.testing.assert_array_equal(a.subsets.test, b.subsets.test)
    assert not np.array_equal(a.measurements.T, c.measurements.T)
    r = simulate_dataset(5, points="random:40")
    assert len(r.measurements) == 40
    with pytest.raises(ValueError, match="random:N"):
        simulate_dataset(5, points="random:x")


def run_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "invcal", *args], cwd=cwd, capture_output=True, text=True)


def test_simulate_command_same_seed_same_bytes(tmp_path):
    for name, seed in (("a", "7"), ("b", "7"), ("c", "8")):
        r = run_cli("simulate", "--out", f"{name}.csv", "--seed", seed, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    a, b, c = ((tmp_path / f"{x}.csv").read_bytes() for x in "abc")
    assert a == b and a != c
    record = (tmp_path / "a.json").read_text()
    assert '"seed": 7' in record and "cmm_position_sigma_mm" in record
    r = run_cli("simulate", "--out", "x.csv", "--points", "many", cwd=tmp_path)
    assert r.returncode == 2 and "random:N" in r.stderr and not (tmp_path / "x.csv").exists()
