"""A Pinocchio model of a :class:`~invcal.DHRobot` (the only place metres appear).

Pinocchio works in SI units, so lengths are divided by 1000 on the way in;
callers convert positions and linear Jacobian rows back to mm.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

MM_PER_M = 1000.0


def _rz(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _link_constant(a_mm, d_mm, alpha, beta=0.0):
    """``Tz(d) Tx(a) Rx(α) Ry(β)`` as a Pinocchio ``SE3`` (metres)."""
    c, s = np.cos(alpha), np.sin(alpha)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    cb, sb = np.cos(beta), np.sin(beta)
    Ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    return pin.SE3(Rx @ Ry, np.array([a_mm, 0.0, d_mm]) / MM_PER_M)


def _se3(T):
    """A homogeneous transform in mm as a Pinocchio ``SE3`` in metres."""
    T = np.asarray(T, dtype=float)
    return pin.SE3(T[:3, :3].copy(), T[:3, 3] / MM_PER_M)


def pinocchio_model(robot):
    """Build a Pinocchio model of the same chain.

    Joint ``i`` is a revolute joint about its local z axis, placed in the
    frame of joint ``i-1`` at ``Tz(d_{i-1}) Tx(a_{i-1}) Rx(α_{i-1}) Ry(β_{i-1}) Rz(θoffset_i)``
    (joint 1 in the world at ``B Rz(θoffset_1)``, ``B`` the robot's base
    frame); an operational frame ``"flange"`` sits at
    ``Tz(d_n) Tx(a_n) Rx(α_n) Ry(β_n) X`` on the last joint, ``X`` the tool
    frame (``β = 0`` on plain D-H links).

    Returns
    -------
    model : pinocchio.Model
    flange_id : int
        Index of the flange frame.
    """
    model = pin.Model()
    model.name = robot.name or "robot"
    parent = 0
    placement = _se3(robot.base)
    for i in range(robot.n):
        offset = pin.SE3(_rz(robot.theta_offset[i]), np.zeros(3))
        parent = model.addJoint(parent, pin.JointModelRZ(), placement * offset, f"joint{i + 1}")
        placement = _link_constant(robot.a[i], robot.d[i], robot.alpha[i], robot.beta[i])
    flange_id = model.addFrame(pin.Frame("flange", parent, placement * _se3(robot.tool), pin.FrameType.OP_FRAME))
    return model, flange_id


def pinocchio_fk_jacobian(model, flange_id, q):
    """Flange pose (mm) and geometric Jacobian (rows ``v`` mm/rad, ``ω``) of one point.

    Parameters
    ----------
    q : ndarray, shape (n,)
        Joint values (rad).

    Returns
    -------
    T : ndarray, shape (4, 4)
    J : ndarray, shape (6, n)
        In the base frame (Pinocchio's ``LOCAL_WORLD_ALIGNED``).
    """
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    J = pin.computeFrameJacobian(model, data, q, flange_id, pin.LOCAL_WORLD_ALIGNED)
    T = data.oMf[flange_id].homogeneous.copy()
    T[:3, 3] *= MM_PER_M
    J = J.copy()
    J[:3] *= MM_PER_M
    return T, J
