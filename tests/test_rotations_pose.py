"""Rotation conversions and the pose-error definition against closed forms."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from invcal import orientation_error_deg, pose_error, position_error_mm
from invcal.model.rotations import (
    matrix_from_quaternion,
    matrix_from_rotvec,
    quaternion_from_matrix,
    rotation_angle,
    rotvec_from_matrix,
)

# Conversions are exact formulas; 1e-12 leaves room for a few roundings of
# numbers of order 1 (machine epsilon 2.2e-16).
TOL = 1e-12


def rot_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pose(R, p):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


rotvecs = st.tuples(*[st.floats(-1.0, 1.0)] * 3, st.floats(0.0, np.pi - 1e-6)).filter(
    lambda v: np.linalg.norm(v[:3]) > 1e-3
)


@given(rotvecs)
def test_rotvec_round_trip(v):
    axis = np.array(v[:3]) / np.linalg.norm(v[:3])
    rotvec = axis * v[3]
    R = matrix_from_rotvec(rotvec)
    assert np.allclose(R @ R.T, np.eye(3), atol=TOL)
    assert np.isclose(np.linalg.det(R), 1.0, atol=TOL)
    # Near π the axis is ill-conditioned: 1e-9 rad covers sqrt(eps)-level loss.
    assert np.allclose(rotvec_from_matrix(R), rotvec, atol=1e-9)
    assert np.isclose(rotation_angle(R), v[3], atol=1e-9)


def test_rotvec_closed_forms():
    # Rotation about z by 0.3 rad: rotvec (0, 0, 0.3); by π: angle π.
    assert np.allclose(rotvec_from_matrix(rot_z(0.3)), [0.0, 0.0, 0.3], atol=TOL)
    assert np.isclose(np.linalg.norm(rotvec_from_matrix(rot_z(np.pi))), np.pi, atol=TOL)
    assert np.allclose(rotvec_from_matrix(np.eye(3)), 0.0, atol=TOL)
    # Tiny angles keep full relative precision (no arccos of the trace).
    assert np.allclose(rotvec_from_matrix(rot_z(1e-10)), [0.0, 0.0, 1e-10], rtol=1e-9, atol=0)


def test_quaternion_round_trip_batched(rng):
    quat = rng.normal(size=(5, 7, 4))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    R = matrix_from_quaternion(quat)
    assert R.shape == (5, 7, 3, 3)
    back = quaternion_from_matrix(R)
    assert np.all(back[..., 0] >= 0)
    same = np.minimum(np.abs(back - quat).max(-1), np.abs(back + quat).max(-1))
    assert same.max() < TOL


def test_pose_error_definition():
    Ta = pose(rot_z(0.1), [100.0, 200.0, 300.0])
    Td = pose(rot_z(0.4), [101.0, 198.0, 303.0])
    e = pose_error(Td, Ta)
    assert np.allclose(e[:3], [1.0, -2.0, 3.0], atol=TOL)  # p_desired - p_actual
    assert np.allclose(e[3:], [0.0, 0.0, 0.3], atol=TOL)  # R_d R_a^T = Rz(0.3)
    assert np.isclose(position_error_mm(Td, Ta), np.sqrt(14.0), atol=TOL)
    assert np.isclose(orientation_error_deg(Td, Ta), np.degrees(0.3), atol=1e-10)


def test_pose_error_rotation_is_in_the_common_frame():
    # R_a = Rx(π/2); R_d = Rz(0.2) R_a: the error is 0.2 rad about the base z
    # axis, whatever the actual orientation.
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    e = pose_error(pose(rot_z(0.2) @ Rx, np.zeros(3)), pose(Rx, np.zeros(3)))
    assert np.allclose(e, [0, 0, 0, 0, 0, 0.2], atol=TOL)


def test_pose_error_broadcasts(rng):
    Ta = np.broadcast_to(np.eye(4), (3, 4, 4))
    Td = pose(rot_z(0.5), [1.0, 2.0, 3.0])
    assert pose_error(Td, Ta).shape == (3, 6)
    with pytest.raises(ValueError):
        pose_error(np.eye(3), np.eye(4))
