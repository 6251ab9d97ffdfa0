"""A Pinocchio model of a :class:`~invcal.DHRobot` or a :class:`~invcal.model.chain.SerialChain`.

An independent reference for the kinematics (tests, benchmarks). Pinocchio
works in SI units, so lengths are divided by 1000 on the way in — the
placements, and the values of prismatic joints (mm in invcal, m in
Pinocchio); :func:`pinocchio_fk_jacobian` converts back to mm.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .chain import axis_motion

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


def _joint_model(axis, prismatic):
    """Pinocchio's joint about or along a unit ``axis``: the aligned one for +x, +y, +z, else the unaligned one."""
    a = np.asarray(axis, dtype=float)
    for k, (revolute, slide) in enumerate(((pin.JointModelRX, pin.JointModelPX), (pin.JointModelRY, pin.JointModelPY),
                                           (pin.JointModelRZ, pin.JointModelPZ))):
        if np.array_equal(a, np.eye(3)[k]):
            return slide() if prismatic else revolute()
    return pin.JointModelPrismaticUnaligned(a) if prismatic else pin.JointModelRevoluteUnaligned(a)


def chain_pinocchio_model(chain):
    """A Pinocchio model of a :class:`~invcal.model.chain.SerialChain`.

    Joint ``i`` is Pinocchio's revolute or prismatic joint about or along the
    chain's unit axis (``JointModelRX`` ... for the coordinate axes,
    ``JointModelRevoluteUnaligned`` / ``JointModelPrismaticUnaligned``
    otherwise), placed in its parent joint's frame at ``M_i`` with the zero
    offset folded in (``M_i Rot(axis, o_i)`` or ``M_i Trans(o_i axis)``; the
    first joint at ``B M_0 ...``, ``B`` the base frame); the operational
    frame ``"flange"`` sits at ``M_n X`` on the last joint (``X`` the tool
    frame). Written from the chain's formula, not from its code, so that it
    checks :meth:`~invcal.model.chain.SerialChain.fk` and ``jacobian``.

    Returns
    -------
    model : pinocchio.Model
        Its configuration is the chain's ``q`` with prismatic joints in **metres**
        (:func:`pinocchio_fk_jacobian` with ``prismatic`` converts).
    flange_id : int
    """
    model = pin.Model()
    model.name = chain.name or "chain"
    parent = 0
    previous = chain.base
    for i in range(chain.n):
        prismatic = bool(chain.prismatic[i])
        placement = previous @ chain.placements[i] @ axis_motion(chain.axes[i], chain.offsets[i], prismatic)
        parent = model.addJoint(parent, _joint_model(chain.axes[i], prismatic), _se3(placement),
                                chain.joint_names[i])
        previous = np.eye(4)
    flange = previous @ chain.placements[chain.n] @ chain.tool
    flange_id = model.addFrame(pin.Frame("flange", parent, _se3(flange), pin.FrameType.OP_FRAME))
    return model, flange_id


def pinocchio_model(robot):
    """Build a Pinocchio model of the same chain (a :class:`~invcal.model.chain.SerialChain`:
    :func:`chain_pinocchio_model`).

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
    from .chain import SerialChain

    if isinstance(robot, SerialChain):
        return chain_pinocchio_model(robot)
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


def pinocchio_fk_jacobian(model, flange_id, q, prismatic=None):
    """Flange pose (mm) and geometric Jacobian (rows ``v`` mm/rad, ``ω``) of one point.

    Parameters
    ----------
    q : ndarray, shape (n,)
        Joint values (rad; mm for the joints ``prismatic`` marks).
    prismatic : array_like of bool, shape (n,), optional
        The prismatic joints (a chain's ``prismatic``): their values go to
        Pinocchio in m, and their Jacobian columns come back in mm/mm.

    Returns
    -------
    T : ndarray, shape (4, 4)
    J : ndarray, shape (6, n)
        In the base frame (Pinocchio's ``LOCAL_WORLD_ALIGNED``).
    """
    q = np.asarray(q, dtype=float)
    slide = np.zeros(q.shape, dtype=bool) if prismatic is None else np.asarray(prismatic, dtype=bool)
    q = np.where(slide, q / MM_PER_M, q)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    J = pin.computeFrameJacobian(model, data, q, flange_id, pin.LOCAL_WORLD_ALIGNED)
    T = data.oMf[flange_id].homogeneous.copy()
    T[:3, 3] *= MM_PER_M
    J = J.copy()
    J[:3] *= MM_PER_M
    J[:, slide] /= MM_PER_M  # per m of a prismatic joint -> per mm
    return T, J
