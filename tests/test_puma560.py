"""The Puma 560 tables and its closed-form nominal inverse kinematics."""

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from invcal import CONFIGS, puma560, puma560_actual, puma560_configuration, puma560_ik
from invcal.model.puma560 import TABLE2_ERRORS

# IK then FK reproduces a pose to rounding: positions of ~1 m through a few
# trigonometric evaluations lose ~1e-12 mm; 1e-8 mm leaves margin for the
# conditioning near (not at) singular configurations, which hypothesis finds.
POS_TOL_MM = 1e-8
ROT_TOL = 1e-10


def test_table1_and_table2_exactly():
    nominal, actual = puma560(), puma560_actual()
    np.testing.assert_array_equal(nominal.a, [0, 431.8, -20.32, 0, 0, 0])
    np.testing.assert_array_equal(nominal.d, [0, 149.09, 0, 433.07, 0, 111.25])
    np.testing.assert_array_equal(nominal.alpha, np.array([-1, 0, 1, -1, 1, 0]) * np.pi / 2)
    np.testing.assert_array_equal(nominal.theta_offset, np.zeros(6))
    np.testing.assert_array_equal(actual.parameter_table, nominal.parameter_table + TABLE2_ERRORS)
    # Table 2 as printed in the paper, row by row
    np.testing.assert_array_equal(TABLE2_ERRORS[:, 0], [-0.486, -0.029, 0.870, -0.213, 0.193, 0.063])
    np.testing.assert_array_equal(TABLE2_ERRORS[:, 1], [-0.244, 0.899, 0.911, -2.007, -3.407, -0.042])
    np.testing.assert_array_equal(TABLE2_ERRORS[:, 2], [-0.0004, -0.0074, 0.0147, -0.0125, -0.0178, -0.0065])
    np.testing.assert_array_equal(TABLE2_ERRORS[:, 3], [0.0010, -0.0025, 0.0, 0.0174, 0.0057, 0.0133])
    np.testing.assert_allclose(
        np.degrees(nominal.upper), [160, 45, 225, 170, 100, 266], rtol=0, atol=1e-12
    )
    np.testing.assert_array_equal(actual.lower, nominal.lower)


def joint_values(draw_seed, n=64):
    robot = puma560()
    rng = np.random.default_rng(draw_seed)
    return rng.uniform(robot.lower, robot.upper, (n, 6))


def angle_diff(a, b):
    return np.abs(np.angle(np.exp(1j * (a - b))))


@given(st.integers(0, 2**31 - 1))
def test_fk_ik_fk_on_every_branch(seed):
    robot = puma560()
    T = robot.fk(joint_values(seed))
    q, valid = puma560_ik(T)
    assert q.shape == (64, 8, 6) and valid.shape == (64, 8)
    assert valid.any(axis=1).all()  # the generating branch at least
    assert np.all(np.isnan(q[~valid]))
    qv = q[valid]
    assert robot.within_limits(qv).all()
    Tb = robot.fk(qv)
    Tv = np.broadcast_to(T[:, None], q.shape[:2] + (4, 4))[valid]
    assert np.abs(Tb[:, :3, 3] - Tv[:, :3, 3]).max() < POS_TOL_MM
    assert np.abs(Tb[:, :3, :3] - Tv[:, :3, :3]).max() < ROT_TOL
    # every valid solution sits in the slot of its own configuration
    slots = np.broadcast_to(np.array(CONFIGS), valid.shape)[valid]
    assert np.array_equal(puma560_configuration(qv), slots)


@given(st.integers(0, 2**31 - 1))
def test_generating_branch_returns_its_joint_values(seed):
    robot = puma560()
    q = joint_values(seed, n=1)[0]
    # away from the wrist (q5 = 0), shoulder (wrist centre on the z0 offset
    # circle) and elbow (arm stretched) singularities, where the branch is
    # not unique
    assume(abs(np.sin(q[4])) > 1e-3)
    x1 = 431.8 * np.cos(q[1]) - 20.32 * np.cos(q[1] + q[2]) + 433.07 * np.sin(q[1] + q[2])
    assume(abs(x1) > 1.0)
    assume(abs(np.sin(q[2] - np.arctan2(433.07, -20.32))) > 1e-3)
    config = str(puma560_configuration(q))
    qb, ok = puma560_ik(robot.fk(q), config=config)
    assert ok and qb.shape == (6,)
    # joints whose range exceeds 360° (joint 6) may come back shifted by 2π
    assert angle_diff(qb, q).max() < 1e-7


def test_unreachable_poses_are_invalid():
    robot = puma560()
    T = robot.fk(np.zeros(6))
    far = T.copy()
    far[:3, 3] = [2000.0, 0.0, 0.0]
    # wrist centre on the z0 axis: inside the cylinder of radius d2 = 149.09 mm
    inside = np.eye(4)
    inside[:3, 3] = [0.0, 0.0, 300.0 + 111.25]
    q, valid = puma560_ik(np.stack([far, inside]))
    assert not valid.any()
    assert np.isnan(q).all()


def test_solutions_outside_joint_limits_are_invalid():
    robot = puma560()
    q = np.array([0.3, -1.0, 1.2, 0.4, np.radians(110.0), 0.2])  # q5 beyond 100°
    assert not robot.within_limits(q)
    config = str(puma560_configuration(q))
    qb, ok = puma560_ik(robot.fk(q), config=config)
    assert not ok and np.isnan(qb).all()  # flipping the wrist would need q5 = -110°
    q[3] = np.radians(175.0)  # joint 4 beyond 170°, q5 back in range
    q[4] = 0.5
    config = str(puma560_configuration(q))
    qb, ok = puma560_ik(robot.fk(q), config=config)
    assert not ok


def test_paper_singular_path_is_right_above():
    # Figs. 7-9: q = (π/2, -π/2, π/4, π/4, θ5, 0)
    q = np.array([np.pi / 2, -np.pi / 2, np.pi / 4, np.pi / 4, 0.3, 0.0])
    assert str(puma560_configuration(q)).startswith("RIGHT-ABOVE")


def test_bad_arguments():
    T = puma560().fk(np.zeros(6))
    with pytest.raises(ValueError, match="unknown configuration"):
        puma560_ik(T, config="RIGHT-UP")
    with pytest.raises(ValueError, match="orthonormal"):
        puma560_ik(T * 2.0)
    with pytest.raises(ValueError, match="shape"):
        puma560_ik(np.eye(3))
    q, ok = puma560_ik(np.broadcast_to(T, (2, 3, 4, 4)), config="RIGHT-ABOVE-UP")
    assert q.shape == (2, 3, 6) and ok.shape == (2, 3)
