"""A calibrated robot as URDF (metres, radians): the one file other tools load.

**D-H robots.** Every D-H link becomes a URDF joint whose ``origin`` is the
constant part of the chain before it, ``Tz(d) Tx(a) Rx(α) Ry(β)`` of the
previous link and ``Rz(θoffset)`` of this joint, and whose ``axis`` is z;
the base frame is a fixed joint from ``world``, the tool frame a fixed joint
to ``tool``.

**Serial chains** (:class:`~invcal.model.chain.SerialChain`): links
``world -> base`` (fixed, the base frame ``B``), then per joint ``i`` a URDF
joint of the chain's name and type — ``revolute``, ``continuous`` (a
revolute joint without finite limits) or ``prismatic`` — from the previous
link to ``<joint>_link``, whose ``origin`` is the placement ``M_i`` with the
zero offset folded in (``M_i Rot(axis, o_i)`` for a revolute joint,
``M_i Trans(o_i axis)`` for a prismatic one: the motion about or along the
axis commutes with it, so the URDF joint value is the chain's ``q_i``) and
whose ``axis`` is the chain's unit axis; ``<limit>`` in rad or m (a
prismatic joint without finite limits gets ±1000 m, as URDF requires
limits). Then fixed joints to the flange link (``flange_name``, origin
``M_n``), to ``tool`` (the tool frame ``X``) and, per marker, to
``marker_<name>`` (a translation in tool coordinates). Importing the file
again (:func:`~invcal.model.urdf_import.chain_from_urdf` from ``world`` to
``tool``) gives the same ``fk``.

Lengths are converted to metres here, the only place besides
:mod:`invcal.model.pinocchio_model` and :mod:`invcal.model.urdf_import`.
"""

from __future__ import annotations

import numpy as np

from ..fileio import atomic_write_text
from .chain import axis_motion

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


def _xml(text) -> str:
    from xml.sax.saxutils import quoteattr

    return quoteattr(str(text))


def _unique(name, taken):
    """``name``, or ``name_2``, ``name_3`` ... the first not in ``taken`` (added to it)."""
    candidate, k = name, 2
    while candidate in taken:
        candidate, k = f"{name}_{k}", k + 1
    taken.add(candidate)
    return candidate


def _joint_xml(name, kind, parent, child, T, extra=""):
    """One ``<joint>`` line: ``name`` of type ``kind`` from link ``parent`` to ``child`` at origin ``T`` (mm)."""
    return (f"  <joint name={_xml(name)} type={_xml(kind)}><parent link={_xml(parent)}/><child link={_xml(child)}/>"
            f"{_origin(T)}{extra}</joint>")


def chain_to_urdf(chain) -> str:
    """URDF text of a :class:`~invcal.model.chain.SerialChain` (see the module)."""
    links, joints = set(), set()
    world, base = _unique("world", links), _unique("base", links)
    out = ['<?xml version="1.0"?>', f"<robot name={_xml(chain.name or 'robot')}>",
           "  <!-- written by invcal from a serial chain: lengths in m, angles in rad -->",
           f"  <link name={_xml(world)}/>", f"  <link name={_xml(base)}/>",
           _joint_xml(_unique("base_fixed", joints), "fixed", world, base, chain.base)]
    reserved = {chain.flange_name, "tool"} | {f"marker_{m}" for m in chain.marker_names}
    parent = base
    for i in range(chain.n):
        name, prismatic = chain.joint_names[i], bool(chain.prismatic[i])
        child = _unique(f"{name}_link", links | reserved)
        links.add(child)
        origin = chain.placements[i] @ axis_motion(chain.axes[i], chain.offsets[i], prismatic)
        lower, upper = float(chain.lower[i]), float(chain.upper[i])
        if prismatic:
            kind = "prismatic"
            lower = lower / MM_PER_M if np.isfinite(lower) else -1e3
            upper = upper / MM_PER_M if np.isfinite(upper) else 1e3
        else:
            kind = "revolute" if np.isfinite(lower) and np.isfinite(upper) else "continuous"
        x, y, z = (float(v) for v in chain.axes[i])
        extra = f'<axis xyz="{x!r} {y!r} {z!r}"/>'
        if kind != "continuous":
            extra += f'<limit lower="{lower!r}" upper="{upper!r}" effort="0" velocity="0"/>'
        out += [f"  <link name={_xml(child)}/>", _joint_xml(_unique(name, joints), kind, parent, child, origin, extra)]
        parent = child
    flange = _unique(chain.flange_name, links)
    tool = _unique("tool", links)
    out += [f"  <link name={_xml(flange)}/>",
            _joint_xml(_unique(f"{flange}_fixed", joints), "fixed", parent, flange, chain.placements[chain.n]),
            f"  <link name={_xml(tool)}/>",
            _joint_xml(_unique("tool_fixed", joints), "fixed", flange, tool, chain.tool)]
    for m, point in zip(chain.marker_names, chain.marker_points):
        link = _unique(f"marker_{m}", links)
        T = np.eye(4)
        T[:3, 3] = point
        out += [f"  <link name={_xml(link)}/>", _joint_xml(_unique(f"marker_{m}_fixed", joints), "fixed", tool, link, T)]
    out.append("</robot>")
    return "\n".join(out) + "\n"


def robot_to_urdf(robot) -> str:
    """URDF text of a :class:`~invcal.DHRobot` (its base, chain and tool) or a
    :class:`~invcal.model.chain.SerialChain` (:func:`chain_to_urdf`)."""
    from .chain import SerialChain

    if isinstance(robot, SerialChain):
        return chain_to_urdf(robot)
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
