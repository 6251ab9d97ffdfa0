"""A serial chain read from a URDF file (metres in the file, mm in the chain).

The URDF's link tree is walked from a base link to a tip link; the moving
joints on that path become the joints of a :class:`~invcal.model.chain.SerialChain`
and every fixed joint is folded into the placement of the next moving joint
(or into the last placement, the one to the tip link). Lengths are converted
to mm here (``×1000``); angles stay in radians.

URDF conventions used: a joint's ``<origin xyz rpy>`` is the transform from
the parent link's frame to the joint frame, ``R = Rz(yaw) Ry(pitch) Rx(roll)``;
its ``<axis xyz>`` (default ``1 0 0``) is expressed in the joint frame; the
child link's frame is the joint frame after the joint's motion.
"""

from __future__ import annotations

import difflib
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..fileio import read_user_text
from .chain import SerialChain, placement_from_xyz_rpy
from .robotfile import RobotFileError

MM_PER_M = 1000.0

_MOVING = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}
_REFUSED = {"floating", "planar"}


def _floats(text, count, default, where):
    """``count`` floats of a whitespace-separated attribute (``default`` when absent)."""
    if text is None:
        return np.array(default, dtype=float)
    try:
        values = np.array([float(v) for v in text.split()], dtype=float)
    except ValueError:
        values = np.array([])
    if values.shape != (count,) or not np.all(np.isfinite(values)):
        raise RobotFileError(f"{where}: expected {count} finite numbers, got {text!r}")
    return values


def _origin(joint, where):
    """The joint's ``<origin>`` as a (4, 4) transform, parent link frame to joint frame, mm."""
    element = joint.find("origin")
    xyz = _floats(None if element is None else element.get("xyz"), 3, (0.0, 0.0, 0.0), f"{where} <origin xyz>")
    rpy = _floats(None if element is None else element.get("rpy"), 3, (0.0, 0.0, 0.0), f"{where} <origin rpy>")
    return placement_from_xyz_rpy(xyz * MM_PER_M, rpy)


def _limits(joint, kind, where):
    """``(lower, upper)`` of a moving joint: rad (revolute) or mm (prismatic); ±inf for a continuous joint.

    Real URDFs often give a revolute joint only effort and velocity limits:
    a ``<limit>`` without ``lower`` and ``upper``, or no ``<limit>`` at all,
    or ``lower = upper`` (the URDF default 0 for both), is read as no position
    limit, as for a continuous joint (identification needs none; compensation
    then bounds its corrections only). ``lower > upper`` is refused.
    """
    if joint.get("type") == "continuous":
        return -math.inf, math.inf
    element = joint.find("limit")
    if element is None or (element.get("lower") is None and element.get("upper") is None):
        return -math.inf, math.inf
    scale = MM_PER_M if kind == "prismatic" else 1.0
    # URDF: an absent lower / upper attribute is 0.
    lower, upper = (float(_floats(element.get(key), 1, (0.0,), f"{where} <limit {key}>")[0]) * scale
                    for key in ("lower", "upper"))
    if lower > upper:
        raise RobotFileError(f"{where}: <limit> lower {lower:g} is above upper {upper:g}")
    if lower == upper:
        return -math.inf, math.inf
    return lower, upper


def _listing(names, most=8):
    """``a, b, c`` of at most ``most`` names, ``...`` for the rest."""
    return ", ".join(names[:most]) + (", ..." if len(names) > most else "")


def _unknown_link(path, role, name, links):
    close = difflib.get_close_matches(name, links, n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else f" (links: {_listing(links)})"
    return RobotFileError(f"{path}: {role} '{name}' is not a link of the URDF{hint}")


def _read_tree(path):
    """``(robot name, link names, {child link: joint element})`` of a URDF file."""
    try:
        root = ET.fromstring(read_user_text(path, "URDF file", RobotFileError))
    except ET.ParseError as exc:
        raise RobotFileError(f"{path}: not a valid XML file: {exc}") from None
    if root.tag != "robot":
        raise RobotFileError(f"{path}: not a URDF file (the root element is <{root.tag}>, not <robot>)")
    links = [link.get("name") for link in root.findall("link")]
    if len(set(links)) != len(links) or None in links:
        raise RobotFileError(f"{path}: every <link> needs a name, each name once")
    parent_joint, names = {}, set()
    for joint in root.findall("joint"):
        name = joint.get("name")
        if name in names:
            raise RobotFileError(f"{path}: two joints are named '{name}'")
        names.add(name)
        parent, child = joint.find("parent"), joint.find("child")
        parent, child = (None if e is None else e.get("link") for e in (parent, child))
        if name is None or parent is None or child is None:
            raise RobotFileError(f"{path}: joint '{name}' needs a name, a <parent link> and a <child link>")
        for link in (parent, child):
            if link not in links:
                raise RobotFileError(f"{path}: joint '{name}' refers to the undeclared link '{link}'")
        if child in parent_joint:
            raise RobotFileError(f"{path}: link '{child}' is the child of two joints, "
                                 f"'{parent_joint[child].get('name')}' and '{name}' (a URDF is a tree)")
        parent_joint[child] = joint
    return root.get("name", ""), links, parent_joint


def _ancestors(path, link, parent_joint):
    """The links above ``link``, its parent first, the root last."""
    above = []
    while link in parent_joint:
        link = parent_joint[link].find("parent").get("link")
        if link in above:
            raise RobotFileError(f"{path}: the joints form a loop through link '{link}' (a URDF is a tree)")
        above.append(link)
    return above


def _joints_between(path, base, tip, parent_joint):
    """The joint elements from link ``base`` (``None``: the root) down to link ``tip``, base first."""
    above = _ancestors(path, tip, parent_joint)
    if base is None:
        base = above[-1] if above else tip
    elif base != tip and base not in above:
        raise RobotFileError(f"{path}: base link '{base}' is not an ancestor of tip link '{tip}' "
                             f"(not on the path from the root link '{above[-1] if above else tip}' to it)")
    joints, link = [], tip
    while link != base:
        joints.append(parent_joint[link])
        link = joints[-1].find("parent").get("link")
    return joints[::-1]


def chain_arguments(path, base_link=None, tip_link=None) -> dict:
    """The :class:`~invcal.model.chain.SerialChain` keyword arguments of a URDF chain.

    See :func:`chain_from_urdf`, which passes them on.

    Returns
    -------
    dict
        ``placements`` (n+1, 4, 4) mm, ``joint_types`` (n,) str, ``axes`` (n, 3) unit vectors in the
        joint frames, ``lower`` / ``upper`` (n,) rad or mm, ``joint_names`` (n,) str, ``name`` str,
        ``flange_name`` str.
    """
    path = Path(path)
    robot_name, links, parent_joint = _read_tree(path)
    for role, link in (("base link", base_link), ("tip link", tip_link)):
        if link is not None and link not in links:
            raise _unknown_link(path, role, link, links)
    if tip_link is None:
        parents = {j.find("parent").get("link") for j in parent_joint.values()}
        leaves = [link for link in links if link not in parents
                  and (base_link is None or base_link in _ancestors(path, link, parent_joint))]
        if not leaves:
            raise RobotFileError(f"{path}: base link '{base_link}' is a leaf link; no chain hangs below it")
        if len(leaves) > 1:
            below = f" below '{base_link}'" if base_link is not None else ""
            raise RobotFileError(f"{path}: the link tree has {len(leaves)} leaf links{below} "
                                 f"({_listing(leaves)}); --tip-link is required")
        tip_link = leaves[0]
    joints = _joints_between(path, base_link, tip_link, parent_joint)
    base = joints[0].find("parent").get("link") if joints else tip_link

    placements, types, axes, lower, upper, names = [], [], [], [], [], []
    fixed = np.eye(4)  # the fixed joints since the last moving joint
    for joint in joints:
        name, jtype = joint.get("name"), joint.get("type")
        where = f"{path}: joint '{name}'"
        if jtype in _REFUSED:
            raise RobotFileError(f"{where} is {jtype}; only revolute, continuous, prismatic and fixed joints "
                                 f"can be on the chain from '{base}' to '{tip_link}' (start the chain below it "
                                 f"with --base-link {joint.find('child').get('link')})")
        if jtype != "fixed" and jtype not in _MOVING:
            raise RobotFileError(f"{where} has the unknown type {jtype!r}")
        if joint.find("mimic") is not None:
            raise RobotFileError(f"{where} mimics joint '{joint.find('mimic').get('joint')}'; a mimic joint "
                                 f"on the chain is not supported")
        fixed = fixed @ _origin(joint, where)
        if jtype == "fixed":
            continue
        element = joint.find("axis")
        axis = _floats(None if element is None else element.get("xyz"), 3, (1.0, 0.0, 0.0), f"{where} <axis xyz>")
        norm = float(np.linalg.norm(axis))
        if norm < 1e-12:
            raise RobotFileError(f"{where}: the axis is zero")
        kind = _MOVING[jtype]
        lo, hi = _limits(joint, kind, where)
        placements.append(fixed)
        fixed = np.eye(4)
        types.append(kind)
        axes.append(axis / norm)
        lower.append(lo)
        upper.append(hi)
        names.append(name)
    if not types:
        raise RobotFileError(f"{path}: no moving joint between '{base}' and '{tip_link}'")
    placements.append(fixed)
    return {"placements": np.array(placements), "joint_types": types, "axes": np.array(axes),
            "lower": np.array(lower), "upper": np.array(upper), "joint_names": names,
            "name": robot_name, "flange_name": tip_link}


def chain_from_urdf(path, base_link=None, tip_link=None):
    """The serial chain of a URDF file from ``base_link`` to ``tip_link``.

    Parameters
    ----------
    path : str or Path
        The URDF file (lengths in metres, angles in radians).
    base_link : str, optional
        The link whose frame is the chain's base frame; default the root link of the tree.
    tip_link : str, optional
        The link whose frame is the chain's flange; default the only leaf link below ``base_link``.

    Returns
    -------
    SerialChain
        ``n`` moving joints (revolute and continuous joints revolute, continuous ones with limits
        ±inf; prismatic joints with limits in mm), ``placements`` (n+1, 4, 4) in mm with the fixed
        joints folded in, ``axes`` (n, 3) unit vectors in the joint frames, zero offsets, identity
        base and tool; ``name`` the URDF robot name, ``joint_names`` the URDF names of the moving
        joints, ``flange_name`` the tip link. ``fk(q)`` is the tip link's frame in the base link's frame.

    Raises
    ------
    RobotFileError
        One line starting with the path: an unreadable or malformed file, an unknown link name (with
        close names), a base link that is not an ancestor of the tip link, several leaves and no
        ``tip_link``, a mimic, floating or planar joint on the chain, a zero axis, no moving joint.
    """
    return SerialChain(**chain_arguments(path, base_link, tip_link))
