"""Robot files of serial chains: the placement form, prismatic D-H joints, markers, URDF dispatch.

Round trips are compared with ``==`` (bit for bit on every array). The only
tolerance is the D-H product check (1e-9 mm, 1e-12 on rotation entries), see there.
"""

from pathlib import Path

import numpy as np
import pytest

from invcal import DHRobot, RobotFileError
from invcal.model.chain import SerialChain, placement_from_xyz_rpy
from invcal.model.robotfile import load_robot, robot_to_toml
from invcal.model.rotations import matrix_from_quaternion, quaternion_from_matrix

URDF = Path(__file__).parent / "data" / "lift_arm.urdf"

PLACEMENT = """
name = "slide-arm"
convention = "placement"
[[joint]]
name = "lift"
type = "prismatic"
xyz_mm = [10.0, 0.0, 300.0]
rpy_deg = [0.0, 0.0, 30.0]
offset_mm = 5.0
lower_mm = -100.0
upper_mm = 400.0
[[joint]]
xyz_mm = [0.0, 0.0, 120.0]
rpy_rad = [0.1, -0.2, 0.3]
axis = [0.0, 1.0, 0.0]
offset_deg = 10.0
lower_deg = -170.0
upper_deg = 170.0
[flange]
name = "tool0"
xyz_mm = [0.0, 0.0, 80.0]
[tool]
z_mm = 25.0
[markers.m1]
x_mm = 10.0
y_mm = 0.0
z_mm = 5.0
[markers.m-2]
x_mm = -10.0
y_mm = 20.0
z_mm = 5.0
"""

DH = """
name = "rpr"
convention = "dh"
[[joint]]
a_mm = 50.0
d_mm = 300.0
alpha_deg = -90.0
theta_offset_deg = 5.0
[[joint]]
type = "prismatic"
a_mm = 0.0
d_mm = 200.0
alpha_deg = 90.0
theta_offset_deg = 20.0
lower_mm = -150.0
upper_mm = 250.0
[[joint]]
a_mm = 120.0
d_mm = 0.0
alpha_rad = 0.0
lower_deg = -160.0
upper_deg = 160.0
"""


def write(tmp_path, text, name="robot.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def random_chain(rng, axes, kinds, markers=True):
    """A chain with random placements (rotations from roll-pitch-yaw, then perturbed), limits, frames, markers."""
    n = len(kinds)
    placements = [placement_from_xyz_rpy(rng.uniform(-400, 400, 3), rng.uniform(-np.pi, np.pi, 3))
                  for _ in range(n + 1)]
    lower = rng.uniform(-3.0, -0.5, n) * np.where(np.array(kinds) == "prismatic", 100.0, 1.0)
    lower[0] = -np.inf  # one joint without a lower limit
    base = np.r_[rng.normal(size=3) * 100, rng.normal(size=4)]
    base[3:] /= np.linalg.norm(base[3:])
    tool = np.r_[rng.normal(size=3) * 50, rng.normal(size=4)]
    tool[3:] /= np.linalg.norm(tool[3:])
    chain = SerialChain(placements, kinds, axes=axes, offsets=rng.normal(size=n), lower=lower,
                        upper=-lower[::-1] + 1.0, joint_names=[f"j{i}" for i in range(n)], name="random",
                        base=base, tool=tool, flange_name="tip",
                        markers={"a": rng.normal(size=3) * 30, "b_2": rng.normal(size=3) * 30} if markers else None)
    # errors folded in: placements that are products, not roll-pitch-yaw matrices
    return chain.with_errors(rng.normal(size=chain.n_kinematic) * 1e-3)


UNIT_AXES = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.6, 0.8], [0.48, -0.6, 0.64], [0.0, 0.0, 1.0]]


def test_placement_round_trip_is_exact(tmp_path, rng):
    kinds = ["revolute", "prismatic", "revolute", "prismatic", "revolute"]
    chains = [random_chain(rng, UNIT_AXES, kinds), random_chain(rng, UNIT_AXES[::-1], kinds[::-1], markers=False)]
    chains.append(chains[1].with_frames(tool=chains[1].tool_pose, tool_point=True).renamed("point"))
    chains.append(SerialChain.from_dh([0.0, 300.0], [400.0, 0.0], [np.pi / 2, 0.0], [0.1, 0.0],
                                      joint_types=["revolute", "prismatic"], name="from-dh"))
    for k, chain in enumerate(chains):
        path = tmp_path / f"c{k}.toml"
        chain.save(path)
        back = load_robot(path)
        assert isinstance(back, SerialChain) and back == chain  # bit for bit on every array
        assert back.marker_names == chain.marker_names and back.tool_point == chain.tool_point
        assert robot_to_toml(back) == path.read_text()  # and the text is stable
        assert "_deg" not in path.read_text()
    assert chains[0].marker_names == ("a", "b_2")


def test_placement_round_trip_of_random_axes(tmp_path, rng):
    """Any axis: the chain keeps an axis of unit norm (to 4 ulp) as given, so the file's unit axis comes back.

    (Renormalising an already-unit axis would move about a third of random axes by one ulp; 24 would show it.)
    """
    axes = rng.normal(size=(24, 3))
    chain = SerialChain(np.tile(np.eye(4), (25, 1, 1)), ["revolute", "prismatic"] * 12, axes=axes)
    chain.save(tmp_path / "r.toml")
    assert load_robot(tmp_path / "r.toml") == chain


def test_rotations_are_stored_as_matrices_because_quaternions_are_not_exact(tmp_path, rng):
    """A rotation matrix does not always survive a trip through a unit quaternion bit for bit; the file's does."""
    R = np.array([placement_from_xyz_rpy([0, 0, 0], rng.uniform(-np.pi, np.pi, 3))[:3, :3] for _ in range(50)])
    exact = np.all(matrix_from_quaternion(quaternion_from_matrix(R)) == R, axis=(1, 2))
    assert not exact.all()  # so the quaternion cannot be the stored form of a placement
    placements = np.tile(np.eye(4), (51, 1, 1))
    placements[:50, :3, :3] = R
    chain = SerialChain(placements, ["revolute"] * 50)
    chain.save(tmp_path / "r.toml")
    np.testing.assert_array_equal(load_robot(tmp_path / "r.toml").placements, chain.placements)


def test_placement_file_in_degrees_and_defaults(tmp_path):
    chain = load_robot(write(tmp_path, PLACEMENT))
    assert isinstance(chain, SerialChain)
    assert chain.joint_types == ("prismatic", "revolute") and chain.joint_names == ("lift", "joint2")
    assert chain.joint_units == ("mm", "rad") and chain.flange_name == "tool0"
    np.testing.assert_array_equal(chain.placements[0], placement_from_xyz_rpy([10, 0, 300], np.radians([0, 0, 30])))
    np.testing.assert_array_equal(chain.placements[1], placement_from_xyz_rpy([0, 0, 120], [0.1, -0.2, 0.3]))
    np.testing.assert_array_equal(chain.placements[2], np.r_[np.c_[np.eye(3), [0, 0, 80]], [[0, 0, 0, 1]]])
    np.testing.assert_array_equal(chain.axes, [[0, 0, 1], [0, 1, 0]])
    np.testing.assert_array_equal(chain.offsets, [5.0, np.radians(10.0)])
    np.testing.assert_array_equal(chain.lower, [-100.0, np.radians(-170.0)])
    np.testing.assert_array_equal(chain.upper, [400.0, np.radians(170.0)])
    assert chain.marker_names == ("m1", "m-2")
    np.testing.assert_array_equal(chain.marker_points, [[10, 0, 5], [-10, 20, 5]])
    assert chain.tool[2, 3] == 25.0 and chain.base_pose.tolist() == [0, 0, 0, 1, 0, 0, 0]
    minimal = load_robot(write(tmp_path, 'convention = "placement"\n[[joint]]\n', "min.toml"))
    assert minimal == SerialChain(np.tile(np.eye(4), (2, 1, 1)), ["revolute"])


def test_dh_file_with_a_prismatic_joint_is_a_chain(tmp_path):
    chain = load_robot(write(tmp_path, DH))
    a, d, alpha = [50.0, 0.0, 120.0], [300.0, 200.0, 0.0], np.radians([-90.0, 90.0, 0.0])
    theta = np.radians([5.0, 20.0, 0.0])
    expected = SerialChain.from_dh(a, d, alpha, theta, joint_types=["revolute", "prismatic", "revolute"],
                                   lower=[-np.inf, -150.0, np.radians(-160.0)],
                                   upper=[np.inf, 250.0, np.radians(160.0)], name="rpr")
    assert isinstance(chain, SerialChain) and chain == expected

    def rz(t):
        return np.array([[np.cos(t), -np.sin(t), 0, 0], [np.sin(t), np.cos(t), 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])

    def rx(t):
        return np.array([[1, 0, 0, 0], [0, np.cos(t), -np.sin(t), 0], [0, np.sin(t), np.cos(t), 0], [0, 0, 0, 1]])

    def trans(x=0.0, z=0.0):
        T = np.eye(4)
        T[0, 3], T[2, 3] = x, z
        return T

    for q in ([0.3, -120.0, 1.1], [-2.0, 240.0, -0.4], [0.0, 0.0, 0.0]):
        T = np.eye(4)
        for i, kind in enumerate(chain.joint_types):
            if kind == "prismatic":  # A_i = Rz(θ_i) Tz(d_i + q_i) Tx(a_i) Rx(α_i)
                T = T @ rz(theta[i]) @ trans(z=d[i] + q[i]) @ trans(x=a[i]) @ rx(alpha[i])
            else:  # A_i = Rz(θ_i + q_i) Tz(d_i) Tx(a_i) Rx(α_i)
                T = T @ rz(theta[i] + q[i]) @ trans(z=d[i]) @ trans(x=a[i]) @ rx(alpha[i])
        F = chain.fk(np.array(q))
        # the same products in another association order: rounding of ~1e-16 relative on lengths of ~1e3 mm,
        # a few 1e-13 mm over three joints; 1e-9 mm and 1e-12 (rotation entries) leave a wide margin
        np.testing.assert_allclose(F[:3, 3], T[:3, 3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(F[:3, :3], T[:3, :3], rtol=0, atol=1e-12)
    # saved, the chain is in the placement form and comes back equal
    chain.save(tmp_path / "saved.toml")
    assert 'convention = "placement"' in (tmp_path / "saved.toml").read_text()
    assert load_robot(tmp_path / "saved.toml") == chain


def test_dh_file_of_revolute_joints_stays_a_dh_robot(tmp_path):
    text = DH.replace('type = "prismatic"', 'type = "revolute"').replace("_mm = -150.0", "_deg = -150.0")
    robot = load_robot(write(tmp_path, text.replace("_mm = 250.0", "_deg = 150.0")))
    assert type(robot) is DHRobot and robot.n == 3 and robot.lower[1] == np.radians(-150.0)


@pytest.mark.parametrize(
    "text, old, new, message",
    [
        (PLACEMENT, "lower_mm = -100.0", "lower_deg = -100.0",
         "joint 1 'lift': key 'lower_deg': the joint is prismatic, its lower is a length: write 'lower_mm'"),
        (PLACEMENT, "offset_mm = 5.0", "offset_rad = 0.1", "joint 1 'lift': key 'offset_rad': the joint is prismatic"),
        (PLACEMENT, "offset_deg = 10.0", "offset_mm = 10.0",
         "joint 2: key 'offset_mm': the joint is revolute, its offset is an angle: write 'offset_rad' or 'offset_deg'"),
        (PLACEMENT, "upper_deg = 170.0", "upper_mm = 170.0", "joint 2: key 'upper_mm': the joint is revolute"),
        (PLACEMENT, "rpy_rad = [0.1, -0.2, 0.3]", ("rpy_rad = [0.1, -0.2, 0.3]\nrotation = [[1, 0, 0], [0, 1, 0], "
                                                   "[0, 0, 1]]"), "joint 2: give one of 'rpy_rad' and 'rotation', not both"),
        (PLACEMENT, "rpy_rad = [0.1, -0.2, 0.3]", "rotation = [[1, 0, 0], [0, 1, 0], [0, 0.001, 1]]",
         "joint 2: key 'rotation': not a rotation matrix"),
        (PLACEMENT, "rpy_rad = [0.1, -0.2, 0.3]", "rotation = [[1, 0], [0, 1]]", "joint 2: key 'rotation': expected"),
        (PLACEMENT, "xyz_mm = [0.0, 0.0, 120.0]", "xyz_mm = [0.0, 120.0]", "joint 2: key 'xyz_mm': expected three"),
        (PLACEMENT, "xyz_mm = [0.0, 0.0, 120.0]", "xyz_m = [0.0, 0.0, 0.12]",
         "joint 2: unknown key 'xyz_m'; did you mean 'xyz_mm'?"),
        (PLACEMENT, "axis = [0.0, 1.0, 0.0]", "axis = [0.0, 0.0, 0.0]", "joint 2: key 'axis': the axis is zero"),
        (PLACEMENT, "axis = [0.0, 1.0, 0.0]", "axes = [0.0, 1.0, 0.0]", "unknown key 'axes'; did you mean 'axis'?"),
        (PLACEMENT, 'type = "prismatic"', 'type = "screw"', "joint 1 'lift': key 'type': expected \"revolute\""),
        (PLACEMENT, "xyz_mm = [0.0, 0.0, 120.0]", 'name = "lift"\nxyz_mm = [0.0, 0.0, 120.0]',
         "joint 2 'lift': key 'name': 'lift' is also the name of joint 1"),
        (PLACEMENT, 'name = "tool0"', 'name = "tool0"\nrpy_deg = [1, 2]', "[flange]: key 'rpy_deg': expected three"),
        (PLACEMENT, 'name = "tool0"', 'nam = "tool0"', "[flange]: unknown key 'nam'; did you mean 'name'?"),
        (PLACEMENT, "[markers.m1]", '[markers."m 1"]', "[markers.m 1]: marker name 'm 1': use letters, digits"),
        (PLACEMENT, "y_mm = 20.0", "", "[markers.m-2]: missing key 'y_mm'"),
        (PLACEMENT, "y_mm = 20.0", "y_m = 0.02", "[markers.m-2]: unknown key 'y_m'; did you mean 'y_mm'?"),
        (PLACEMENT, 'convention = "placement"', 'convention = "urdf"', "key 'convention': only 'dh'"),
        (PLACEMENT, 'convention = "placement"', 'convention = "dh"', "key 'flange': a D-H file has no [flange]"),
        (DH + "[markers.m1]\nx_mm = 1.0\ny_mm = 0.0\nz_mm = 0.0\n", "", "",
         "key 'markers': a D-H file has no [markers] table; write the robot in the placement form"),
        (DH, "lower_mm = -150.0", "lower_rad = -1.0", "joint 2: key 'lower_rad': the joint is prismatic"),
        (DH, "lower_deg = -160.0", "lower_mm = -160.0", "joint 3: key 'lower_mm': the joint is revolute"),
        (DH, "theta_offset_deg = 20.0", "theta_offset_deg = 20.0\nbeta_deg = 1.0",
         "joint 2: key 'beta_deg': Hayati links are for D-H robots of revolute joints only"),
        (DH, 'type = "prismatic"', 'type = "linear"', "joint 2: key 'type': expected"),
        (DH, "a_mm = 120.0", "a_mm = 120.0\noffset_mm = 1.0", "joint 3: unknown key 'offset_mm'"),
    ],
)
def test_bad_chain_files_are_refused_in_one_line_naming_file_and_key(tmp_path, text, old, new, message):
    path = write(tmp_path, text.replace(old, new, 1) if old else text)
    with pytest.raises(RobotFileError) as info:
        load_robot(path)
    text = str(info.value)
    assert text.startswith(f"{path}: ") and message in text and "\n" not in text


def test_urdf_files_and_link_options(tmp_path):
    with pytest.raises(RobotFileError, match=r"robot\.toml: base_link applies to URDF files \(\.urdf\) only"):
        load_robot(write(tmp_path, PLACEMENT), base_link="world")
    with pytest.raises(RobotFileError, match="tip_link applies to URDF files"):
        load_robot(write(tmp_path, DH), tip_link="tool0")
    if not URDF.exists():
        pytest.skip("tests/data/lift_arm.urdf (the URDF importer's fixture) is not there")
    from invcal.model.urdf_import import chain_from_urdf

    upper = tmp_path / "ARM.URDF"  # the suffix is matched case-insensitively
    upper.write_text(URDF.read_text())
    chain = load_robot(upper, tip_link="tool0")
    assert chain == chain_from_urdf(URDF, None, "tool0")
    chain.save(tmp_path / "arm.toml")  # and the placement form keeps it exactly
    assert load_robot(tmp_path / "arm.toml") == chain
