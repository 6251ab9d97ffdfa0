"""A calibrated robot as URDF (metres, radians): the one file other tools load.

Every D-H link becomes a URDF joint whose ``origin`` is the constant part of
the chain before it, ``Tz(d) Tx(a) Rx(α) Ry(β)`` of the previous link and
``Rz(θoffset)`` of this joint, and whose ``axis`` is z; the base frame is a
fixed joint from ``world``, the tool frame a fixed joint to ``tool``.
Lengths are converted to metres here, the only place besides
:mod:`invcal.model.pinocchio_model`.
"""

from __future__ import annotations

import numpy as np

from ..fileio import atomic_write_text

MM_PER_M = 1000.0


def _rz(theta):
    c, s = np.cos(theta), np.sin(theta)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def _link_constant(a, d, alpha, beta):
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    Rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    Ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    T = np.eye(4)
    T[:3, :3] = Rx @ Ry
    T[:3, 3] = [a, 0.0, d]
    return T


def rpy_from_matrix(R) -> tuple:
    """URDF roll-pitch-yaw (fixed x, y, z; ``R = Rz(y) Ry(p) Rx(r)``) of a rotation matrix."""
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    if np.hypot(R[0, 0], R[1, 0]) < 1e-12:  # gimbal lock: put everything in roll
        return float(np.arctan2(-R[1, 2], R[1, 1])), float(pitch), 0.0
    return float(np.arctan2(R[2, 1], R[2, 2])), float(pitch), float(np.arctan2(R[1, 0], R[0, 0]))


def _origin(T):
    x, y, z = (float(v) / MM_PER_M for v in T[:3, 3])
    r, p, yaw = rpy_from_matrix(T[:3, :3])
    return f'<origin xyz="{x!r} {y!r} {z!r}" rpy="{r!r} {p!r} {yaw!r}"/>'


def robot_to_urdf(robot) -> str:
    """URDF text of a :class:`~invcal.DHRobot` (its base, chain and tool)."""
    name = robot.name or "robot"
    out = ['<?xml version="1.0"?>', f'<robot name="{name}">',
           "  <!-- written by invcal from a D-H robot file: lengths in m, angles in rad -->",
           '  <link name="world"/>', '  <link name="base"/>',
           '  <joint name="base_fixed" type="fixed"><parent link="world"/><child link="base"/>'
           f"{_origin(robot.base)}</joint>"]
    parent = "base"
    placement = np.eye(4)
    for i in range(robot.n):
        child = f"link{i + 1}"
        origin = placement @ _rz(robot.theta_offset[i])
        lower = float(robot.lower[i]) if np.isfinite(robot.lower[i]) else -1e3 * np.pi
        upper = float(robot.upper[i]) if np.isfinite(robot.upper[i]) else 1e3 * np.pi
        out += [f'  <link name="{child}"/>',
                f'  <joint name="joint{i + 1}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
                f'{_origin(origin)}<axis xyz="0 0 1"/>'
                f'<limit lower="{lower!r}" upper="{upper!r}" effort="0" velocity="0"/></joint>']
        placement = _link_constant(robot.a[i], robot.d[i], robot.alpha[i], robot.beta[i])
        parent = child
    out += ['  <link name="flange"/>',
            f'  <joint name="flange_fixed" type="fixed"><parent link="{parent}"/><child link="flange"/>'
            f"{_origin(placement)}</joint>",
            '  <link name="tool"/>',
            f'  <joint name="tool_fixed" type="fixed"><parent link="flange"/><child link="tool"/>'
            f"{_origin(robot.tool)}</joint>",
            "</robot>"]
    return "\n".join(out) + "\n"


def export_urdf(robot, path) -> None:
    """Write the URDF atomically."""
    atomic_write_text(path, robot_to_urdf(robot))
