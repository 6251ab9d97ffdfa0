"""URDF import: the chain read by :func:`chain_from_urdf` against Pinocchio's own URDF parser.

The fixture ``data/lift_arm.urdf``: world -(fixed)- base_link -(prismatic lift)- slider -(fixed)- torso,
then a head (revolute, a side branch) and the arm j1 ... j7 (z, x, -y, continuous about a tilted axis,
a tilted axis, -z, y) with a fixed joint between j2 and j3, a camera fixed on link1 (another branch)
and two fixed joints after j7 to tool0. Leaves: head, camera, tool0.

Tolerances: positions 1e-9 mm (double rounding, about 1e-16 relative, over a metre-sized chain of some
twenty transform products is about 1e-12 mm; 1e-9 leaves room and still catches any unit or frame slip),
rotations and angular Jacobian rows 1e-12.
"""

import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from invcal.errors import InputError
from invcal.model.robotfile import RobotFileError
from invcal.model.urdf_import import chain_arguments, chain_from_urdf

FIXTURE = Path(__file__).parent / "data" / "lift_arm.urdf"
ARM = ["lift", "j1", "j2", "j3", "j4", "j5", "j6", "j7"]
POS_TOL = 1e-9  # mm
ROT_TOL = 1e-12
N_SAMPLES = 50


@pytest.fixture(scope="module")
def pinocchio_model():
    model = pin.buildModelFromUrdf(str(FIXTURE))
    return model, model.createData()


def random_q(rng, lower, upper, size=N_SAMPLES):
    """Joint values within the limits; ±2π for a joint without limits."""
    lo = np.where(np.isfinite(lower), lower, -2 * np.pi)
    hi = np.where(np.isfinite(upper), upper, 2 * np.pi)
    return rng.uniform(lo, hi, (size, len(lower)))


def pin_config(model, names, types, q, scramble=False):
    """Pinocchio's configuration for chain joint values ``q`` (rad, mm): metres, (cos, sin) for nq = 2.

    With ``scramble``, the joints off the chain (the head) get random values: they must not matter.
    """
    qp = pin.randomConfiguration(model) if scramble else pin.neutral(model)
    for name, kind, value in zip(names, types, q):
        joint = model.joints[model.getJointId(name)]
        if joint.nq == 2:  # continuous: (cos, sin) of the angle
            qp[joint.idx_q:joint.idx_q + 2] = np.cos(value), np.sin(value)
        else:
            qp[joint.idx_q] = value / 1000.0 if kind == "prismatic" else value
    return qp


def pin_frame_mm(model, data, link):
    """The world (root link) placement of a link's frame after forward kinematics, mm."""
    M = data.oMf[model.getFrameId(link, pin.FrameType.BODY)]
    T = M.homogeneous.copy()
    T[:3, 3] *= 1000.0
    return T


def reference_fk(args, q):
    """``Π_i (placements[i] · J_i(q_i)) · placements[n]``, written out again (no SerialChain)."""
    T = np.eye(4)
    for M, kind, axis, value in zip(args["placements"], args["joint_types"], args["axes"], q):
        J = np.eye(4)
        if kind == "prismatic":
            J[:3, 3] = value * axis
        else:
            J[:3, :3] = Rotation.from_rotvec(value * axis).as_matrix()
        T = T @ M @ J
    return T @ args["placements"][-1]


def assert_pose_close(A, B):
    np.testing.assert_allclose(A[..., :3, 3], B[..., :3, 3], rtol=0, atol=POS_TOL)
    np.testing.assert_allclose(A[..., :3, :3], B[..., :3, :3], rtol=0, atol=ROT_TOL)


def test_structure_names_limits_and_axes(pinocchio_model):
    model, _ = pinocchio_model
    chain = chain_from_urdf(FIXTURE, tip_link="tool0")
    assert chain.name == "lift_arm" and chain.flange_name == "tool0"
    assert chain.joint_names == tuple(ARM)
    assert chain.joint_types == ("prismatic",) + ("revolute",) * 7
    assert chain.placements.shape == (9, 4, 4)
    np.testing.assert_allclose(np.linalg.norm(chain.axes, axis=1), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(chain.axes[[2, 3, 4]], [[1, 0, 0], [0, -1, 0], [0, 0.6, 0.8]], atol=1e-15)
    assert np.all(chain.offsets == 0) and np.array_equal(chain.base, np.eye(4)) and np.array_equal(
        chain.tool, np.eye(4))
    # limits: j4 is continuous (none); the rest as Pinocchio reads them (prismatic m -> mm)
    assert chain.lower[4] == -np.inf and chain.upper[4] == np.inf
    for i, name in enumerate(ARM):
        if name == "j4":
            continue
        joint = model.joints[model.getJointId(name)]
        scale = 1000.0 if i == 0 else 1.0
        assert chain.lower[i] == pytest.approx(model.lowerPositionLimit[joint.idx_q] * scale, abs=1e-12)
        assert chain.upper[i] == pytest.approx(model.upperPositionLimit[joint.idx_q] * scale, abs=1e-12)
    assert (chain.lower[0], chain.upper[0]) == (-200.0, 350.0)


def test_placements_are_pinocchios_joint_placements_with_fixed_joints_folded_in(pinocchio_model):
    """Pinocchio folds fixed joints the same way: its joint placements (parent joint to joint) are ours."""
    model, _ = pinocchio_model
    args = chain_arguments(FIXTURE, tip_link="tool0")
    expected = [model.jointPlacements[model.getJointId(name)].homogeneous for name in ARM]
    expected.append(model.frames[model.getFrameId("tool0", pin.FrameType.BODY)].placement.homogeneous)
    expected = np.array(expected)
    expected[:, :3, 3] *= 1000.0
    assert_pose_close(args["placements"], expected)


def test_fk_matches_pinocchio(pinocchio_model, rng):
    model, data = pinocchio_model
    chain = chain_from_urdf(FIXTURE, tip_link="tool0")
    args = chain_arguments(FIXTURE, tip_link="tool0")
    Q = random_q(rng, chain.lower, chain.upper)
    T = chain.fk(Q)
    assert T.shape == (N_SAMPLES, 4, 4)
    for q, Tq in zip(Q, T):
        pin.framesForwardKinematics(model, data, pin_config(model, chain.joint_names, chain.joint_types, q, scramble=True))
        expected = pin_frame_mm(model, data, "tool0")
        assert_pose_close(Tq, expected)
        assert_pose_close(reference_fk(args, q), expected)


def test_jacobian_matches_pinocchio_local_world_aligned(pinocchio_model, rng):
    model, data = pinocchio_model
    chain = chain_from_urdf(FIXTURE, tip_link="tool0")
    Q = random_q(rng, chain.lower, chain.upper)
    J = chain.jacobian(Q)
    assert J.shape == (N_SAMPLES, 6, 8)
    fid = model.getFrameId("tool0", pin.FrameType.BODY)
    columns = [model.joints[model.getJointId(name)].idx_v for name in chain.joint_names]
    for q, Jq in zip(Q, J):
        qp = pin_config(model, chain.joint_names, chain.joint_types, q, scramble=True)
        # per unit of Pinocchio's velocity: m/s and rad/s per rad/s (revolute), per m/s (prismatic)
        Jp = pin.computeFrameJacobian(model, data, qp, fid, pin.LOCAL_WORLD_ALIGNED)[:, columns]
        expected = Jp.copy()
        expected[:3, 1:] *= 1000.0  # revolute columns: m/rad -> mm/rad
        expected[3:, 0] /= 1000.0  # prismatic column: rad/m -> rad/mm (zero)
        # prismatic linear column: m/m = mm/mm, unchanged
        np.testing.assert_allclose(Jq[:3], expected[:3], rtol=0, atol=POS_TOL)
        np.testing.assert_allclose(Jq[3:], expected[3:], rtol=0, atol=ROT_TOL)
    np.testing.assert_array_equal(J[:, 3:, 0], 0.0)


def test_a_sub_chain_is_the_full_chain_seen_from_its_base_link(pinocchio_model, rng):
    model, data = pinocchio_model
    full = chain_from_urdf(FIXTURE, tip_link="tool0")
    upper = chain_from_urdf(FIXTURE, tip_link="link2b")  # lift, j1, j2 and the fixed link2_extension
    sub = chain_from_urdf(FIXTURE, base_link="link2b", tip_link="tool0")
    assert upper.joint_names == tuple(ARM[:3]) and sub.joint_names == tuple(ARM[3:])
    assert upper.flange_name == "link2b" and sub.flange_name == "tool0"
    Q = random_q(rng, full.lower, full.upper)
    assert_pose_close(sub.fk(Q[:, 3:]), np.linalg.inv(upper.fk(Q[:, :3])) @ full.fk(Q))
    for q, Tq in zip(Q[:5], sub.fk(Q[:5, 3:])):
        pin.framesForwardKinematics(model, data, pin_config(model, full.joint_names, full.joint_types, q))
        expected = np.linalg.inv(pin_frame_mm(model, data, "link2b")) @ pin_frame_mm(model, data, "tool0")
        assert_pose_close(Tq, expected)


def test_the_default_tip_is_the_only_leaf_below_the_base_link():
    chain = chain_from_urdf(FIXTURE, base_link="link2")  # the camera hangs off link1, the head off the torso
    assert chain.flange_name == "tool0" and chain.joint_names == tuple(ARM[3:])
    head = chain_from_urdf(FIXTURE, tip_link="head")
    assert head.joint_names == ("lift", "head_pan") and head.flange_name == "head"


def _write(tmp_path, body, name="bad.urdf"):
    """A URDF of the joints ``body``, declaring the links they name."""
    links = "".join(f'<link name="{n}"/>' for n in dict.fromkeys(re.findall(r'link="(\w+)"', body)))
    path = tmp_path / name
    path.write_text(f'<?xml version="1.0" encoding="UTF-8"?>\n<robot name="bad">\n{links}{body}\n</robot>\n')
    return path


def _joint(name, parent, child, jtype="revolute", extra='<limit lower="-1" upper="1" effort="1" velocity="1"/>'):
    return (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>{extra}</joint>')


def test_non_unit_axes_are_normalised_as_pinocchio_does(tmp_path, rng):
    body = (_joint("a", "base", "l1").replace('"0 0 1"', '"0 0 2"')
                  + _joint("b", "l1", "l2").replace('"0 0 1"', '"1 1 0"')
                  + _joint("c", "l2", "l3", "prismatic").replace('"0 0 1"', '"0 -3 4"'))
    path = _write(tmp_path, body, "axes.urdf")
    chain = chain_from_urdf(path)
    np.testing.assert_allclose(chain.axes, [[0, 0, 1], [2 ** -0.5, 2 ** -0.5, 0], [0, -0.6, 0.8]], atol=1e-15)
    np.testing.assert_allclose(chain.upper, [1.0, 1.0, 1000.0])
    model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    for q in random_q(rng, chain.lower, chain.upper, 10):
        pin.framesForwardKinematics(model, data, pin_config(model, chain.joint_names, chain.joint_types, q))
        assert_pose_close(chain.fk(q), pin_frame_mm(model, data, "l3"))


def test_a_mimic_joint_off_the_chain_is_ignored(tmp_path):
    body = (_joint("a", "base", "l1") + _joint("b", "l1", "l2")
                  + _joint("finger", "l1", "l3", extra='<limit lower="-1" upper="1" effort="1" velocity="1"/>'
                           '<mimic joint="a" multiplier="2"/>'))
    chain = chain_from_urdf(_write(tmp_path, body), tip_link="l2")
    assert chain.joint_names == ("a", "b")


BAD = {
    "mimic": (_joint("a", "base", "l1") + _joint(
        "b", "l1", "l2", extra='<limit lower="-1" upper="1" effort="1" velocity="1"/><mimic joint="a"/>'),
        {}, ["joint 'b'", "mimic"]),
    "floating": (_joint("a", "base", "l1", "floating", "") + _joint("b", "l1", "l2"),
                 {}, ["joint 'a'", "floating"]),
    "planar": (_joint("a", "base", "l1") + _joint("b", "l1", "l2", "planar", ""),
               {}, ["joint 'b'", "planar"]),
    "zero axis": (_joint("a", "base", "l1").replace('"0 0 1"', '"0 0 0"'), {}, ["joint 'a'", "axis"]),
    "limits reversed": (_joint("a", "base", "l1", extra='<limit lower="1" upper="-1" effort="1" velocity="1"/>'),
                        {}, ["joint 'a'", "above upper"]),
    "bad number": (_joint("a", "base", "l1").replace('"0 0 0.1"', '"0 0 x"'), {}, ["joint 'a'", "xyz"]),
    "unknown type": (_joint("a", "base", "l1", "hinge"), {}, ["joint 'a'", "hinge"]),
    "two parents": (_joint("a", "base", "l1") + _joint("b", "l2", "l1"), {"tip_link": "l1"},
                    ["'l1'", "two joints"]),
    "no moving joint": (_joint("a", "base", "l1", "fixed", ""), {}, ["no moving joint"]),
    "not xml": ("<link", {}, ["XML"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_urdfs_are_refused_in_one_line_naming_the_file(tmp_path, case):
    body, kwargs, words = BAD[case]
    path = _write(tmp_path, body)
    with pytest.raises(RobotFileError) as info:
        chain_from_urdf(path, **kwargs)
    message = str(info.value)
    assert "\n" not in message and message.startswith(str(path)), message
    for word in words:
        assert word in message, message


@pytest.mark.parametrize("kwargs, words", [
    ({}, ["3 leaf links", "head", "camera", "tool0", "--tip-link"]),
    ({"base_link": "torso"}, ["3 leaf links below 'torso'", "--tip-link"]),
    ({"tip_link": "tool1"}, ["tip link 'tool1'", "'tool0'"]),
    ({"base_link": "lnk3", "tip_link": "tool0"}, ["base link 'lnk3'", "'link3'"]),
    ({"base_link": "head", "tip_link": "tool0"}, ["'head' is not an ancestor of tip link 'tool0'"]),
    ({"base_link": "tool0", "tip_link": "link3"}, ["'tool0' is not an ancestor of tip link 'link3'"]),
    ({"base_link": "camera"}, ["'camera' is a leaf"]),
])
def test_bad_link_choices_are_refused_in_one_line_naming_the_file(kwargs, words):
    with pytest.raises(RobotFileError) as info:
        chain_from_urdf(FIXTURE, **kwargs)
    message = str(info.value)
    assert "\n" not in message and message.startswith(str(FIXTURE)), message
    for word in words:
        assert word in message, message
    assert isinstance(info.value, InputError)


def test_a_missing_file_is_refused_naming_it(tmp_path):
    with pytest.raises(RobotFileError, match="missing.urdf: cannot read URDF file"):
        chain_from_urdf(tmp_path / "missing.urdf")


@pytest.mark.parametrize("extra", ["", '<limit effort="1" velocity="1"/>',
                                   '<limit lower="0" upper="0" effort="1" velocity="1"/>'])
def test_a_joint_without_position_limits_is_unlimited(tmp_path, extra):
    """Real URDFs often give only effort and velocity: no position limit, as a continuous joint."""
    chain = chain_from_urdf(_write(tmp_path, _joint("a", "base", "l1", extra=extra)))
    assert chain.lower[0] == -np.inf and chain.upper[0] == np.inf
