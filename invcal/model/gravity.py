"""Gravity torque of lumped bodies on a serial robot: the one implementation.

A body is a point mass ``m`` (kg) fixed in the frame of one link (1-based:
link ``i`` is frame ``T_i = A_1 ... A_i`` of
:meth:`invcal.DHRobot.frames`), at ``c`` (mm) in that frame. Gravity pulls
it with ``m g u`` (N), ``u`` the unit direction of gravity in the robot's
base frame (default ``-z0``: base ``z0`` up, a floor-mounted robot). Joint
``j`` (1-based, axis ``z_{j-1}`` through the origin of ``T_{j-1}``) carries
every body on links ``j .. n``; the torque gravity exerts about it is::

    tau_j = sum_{bodies on links >= j}  z_{j-1} . ((c_base - o_{j-1}) x m g u)

in N m (lengths converted from mm to m), positive about ``+z_{j-1}``. This
is the generalised gravity force ``-dV/dq_j`` of the potential energy
``V = -sum m g u . c_base``.

The Puma 560's bodies (:data:`PUMA560_BODIES`) are the simulation's
defaults and what a practitioner takes from the robot's datasheet.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Gravitational acceleration (m/s²).
GRAVITY_MPS2 = 9.81
#: Direction of gravity in the robot's base frame: base ``z0`` points up (joint 1 axis, floor mount).
GRAVITY_DIRECTION = np.array([0.0, 0.0, -1.0])
GRAVITY_DIRECTION.flags.writeable = False


@dataclass(frozen=True)
class LumpedBodies:
    """Point masses fixed in the frames of a serial robot's links.

    Attributes
    ----------
    masses_kg : tuple of float, length B
        Mass of each body (kg).
    links : tuple of int, length B
        The 1-based link whose frame carries each body (``T_link`` of
        :meth:`invcal.DHRobot.frames`).
    com_mm : tuple of (float, float, float), length B
        Each body's centre of mass in its link's frame (mm).
    """

    masses_kg: tuple
    links: tuple
    com_mm: tuple

    def __post_init__(self):
        masses = tuple(float(m) for m in self.masses_kg)
        links = tuple(int(k) for k in self.links)
        com = tuple(tuple(float(x) for x in c) for c in self.com_mm)
        if not (len(masses) == len(links) == len(com)):
            raise ValueError("masses_kg, links and com_mm need one entry per body")
        if any(len(c) != 3 for c in com):
            raise ValueError("each centre of mass needs 3 coordinates (mm)")
        if any(k < 1 for k in links):
            raise ValueError("links are 1-based: each must be at least 1")
        if any(not np.isfinite(m) or m < 0 for m in masses):
            raise ValueError("masses_kg must be finite and non-negative")
        object.__setattr__(self, "masses_kg", masses)
        object.__setattr__(self, "links", links)
        object.__setattr__(self, "com_mm", com)


#: The Puma 560's lumped bodies. Masses from Armstrong, Khatib & Burdick (1986): upper arm 17.4 kg with its
#: centre 68 mm from the shoulder axis (-363.8 mm along x2, a2 = 431.8 mm), forearm 4.8 kg 70 mm beyond the
#: elbow (along z3), wrist links 1.25 kg at the wrist centre; plus a 2 kg steel measuring cube 50 mm beyond
#: the flange.
PUMA560_BODIES = LumpedBodies(
    masses_kg=(17.4, 4.8, 1.25, 2.0),
    links=(2, 3, 4, 6),
    com_mm=((-363.8, 0.0, 0.0), (0.0, 0.0, 70.0), (0.0, 0.0, 0.0), (0.0, 0.0, 50.0)),
)


def gravity_torque(robot, q, bodies: LumpedBodies, gravity_mps2: float = GRAVITY_MPS2,
                   direction=GRAVITY_DIRECTION) -> np.ndarray:
    """Gravity torque on each joint of ``robot`` at ``q``, batched over poses.

    Parameters
    ----------
    robot : DHRobot or any object with ``frames(q) -> (..., n + 1, 4, 4)``
        The link frames ``T_0 = I, T_1, ..., T_n`` in the robot's base frame
        (mm), without base or tool frames; ``n`` revolute joints.
    q : array_like, shape (..., n)
        Joint values (rad).
    bodies : LumpedBodies
        The bodies, links 1 .. n.
    gravity_mps2 : float
        Gravitational acceleration (m/s²).
    direction : array_like, shape (3,)
        Unit direction of gravity in the base frame (default ``-z0``).

    Returns
    -------
    ndarray, shape (..., n)
        Torque gravity exerts about each joint axis ``+z_{j-1}`` (N m).
    """
    q = np.asarray(q, dtype=float)
    n = q.shape[-1]
    if any(link > n for link in bodies.links):
        raise ValueError(f"body links must be between 1 and {n}")
    F = robot.frames(q)  # (..., n+1, 4, 4)
    tau = np.zeros(q.shape)
    if not np.any(bodies.masses_kg):
        return tau
    force = float(gravity_mps2) * np.asarray(direction, dtype=float)  # per kg, N/kg
    for m, link, com in zip(bodies.masses_kg, bodies.links, np.array(bodies.com_mm).reshape(-1, 3)):
        c = F[..., link, :3, :3] @ com + F[..., link, :3, 3]  # body centre, base frame, mm, (..., 3)
        axis, origin = F[..., :link, :3, 2], F[..., :link, :3, 3]  # joints 1..link move it, (..., link, 3)
        moment = np.cross((c[..., None, :] - origin) * 1e-3, m * force)  # N m, (..., link, 3)
        tau[..., :link] += np.sum(moment * axis, axis=-1)
    return tau
