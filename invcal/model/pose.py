"""The one pose-error definition of invcal, and its summary lengths.

A pose error is a 6-vector ``(e_x, e_y, e_z, r_x, r_y, r_z)``:

* ``e = p_desired - p_actual`` in mm, in the frame both poses are given in;
* ``r`` the rotation vector (rad) of ``R_desired @ R_actual.T``, i.e. the
  rotation that carries the actual orientation onto the desired one,
  expressed in that same frame.

To first order, ``pose_error(T(x + dx), T(x)) = J dx`` with the geometric
Jacobian rows ``(v, ω)`` of :meth:`invcal.DHRobot.jacobian`.
"""

from __future__ import annotations

import numpy as np

from .rotations import rotation_angle, rotvec_from_matrix


def _check_poses(T, name):
    T = np.asarray(T, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"{name} must have shape (..., 4, 4), got {T.shape}")
    return T


def pose_error(T_desired, T_actual) -> np.ndarray:
    """Pose error of ``T_actual`` with respect to ``T_desired``.

    Parameters
    ----------
    T_desired, T_actual : array_like, shape (..., 4, 4)
        Homogeneous transforms (mm), broadcast against each other.

    Returns
    -------
    ndarray, shape (..., 6)
        ``(p_desired - p_actual [mm], rotvec(R_desired R_actual^T) [rad])``.
    """
    Td = _check_poses(T_desired, "T_desired")
    Ta = _check_poses(T_actual, "T_actual")
    dp = Td[..., :3, 3] - Ta[..., :3, 3]
    rot = rotvec_from_matrix(Td[..., :3, :3] @ np.swapaxes(Ta[..., :3, :3], -1, -2))
    dp, rot = np.broadcast_arrays(dp, rot)
    return np.concatenate([dp, rot], axis=-1)


def position_error_mm(T_desired, T_actual) -> np.ndarray:
    """Length of the position error, ``|p_desired - p_actual|`` in mm, shape ``(...)``."""
    Td = _check_poses(T_desired, "T_desired")
    Ta = _check_poses(T_actual, "T_actual")
    return np.linalg.norm(Td[..., :3, 3] - Ta[..., :3, 3], axis=-1)


def orientation_error_deg(T_desired, T_actual) -> np.ndarray:
    """Angle of ``R_desired R_actual^T`` in degrees, in ``[0, 180]``, shape ``(...)``."""
    Td = _check_poses(T_desired, "T_desired")
    Ta = _check_poses(T_actual, "T_actual")
    return np.degrees(rotation_angle(Td[..., :3, :3] @ np.swapaxes(Ta[..., :3, :3], -1, -2)))
