"""A serial chain out to URDF and into Pinocchio: the round trip, and Pinocchio as an independent reference.

Tolerances, and why:

* URDF round trip, fk to 1e-9 mm: the file holds every number at full precision (``repr`` of metres, radians);
  converting mm -> m -> mm, a rotation -> rpy -> rotation and folding the offsets into the origins costs a few
  ulps of ~1e3 mm positions (observed ~1e-12 mm) per placement;
* Pinocchio, fk and Jacobian to 1e-9 mm (positions, linear rows in mm/rad, prismatic columns mm/mm) and 1e-12
  (rotation entries, angular rows): both evaluate the same products of ~10 rigid transforms in double precision,
  Pinocchio in metres, so rounding of ~1e3 mm quantities (~1e-13 mm) and of unit-size rotations (~1e-15) is
  all they may differ by; the margin of 1e3 covers the lever arms.
"""

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from invcal.model.chain import SerialChain, placement_from_xyz_rpy
from invcal.model.pinocchio_model import pinocchio_fk_jacobian, pinocchio_model
from invcal.model.urdf import export_urdf, robot_to_urdf
from invcal.model.urdf_import import chain_from_urdf

URDF = Path(__file__).parent / "data" / "lift_arm.urdf"


def lift_arm():
    return chain_from_urdf(URDF, tip_link="tool0")


def decorated(rng):
    """The lift_arm chain with errors (offsets, tilted placements), a base and a tool frame and two markers."""
    chain = lift_arm()
    length = chain.error_is_length()
    delta = np.where(length, rng.normal(0.0, 0.5, length.size), rng.normal(0.0, 5e-3, length.size))
    delta[chain.offset_index()] += np.where(chain.prismatic, 12.0, 0.3)  # sizeable offsets, mm and rad
    return (chain.with_errors(delta)
            .with_frames(base=placement_from_xyz_rpy([120.0, -40.0, 15.0], [0.1, -0.2, 0.7]),
                         tool=placement_from_xyz_rpy([5.0, 8.0, 160.0], [0.4, 0.1, -1.1]))
            .with_markers({"m1": [30.0, 0.0, 10.0], "m2": [-20.0, 25.0, 40.0]}))


def joints(chain, rng, count=50):
    lo = np.where(np.isfinite(chain.lower), chain.lower, -np.pi)
    hi = np.where(np.isfinite(chain.upper), chain.upper, np.pi)
    return lo + (hi - lo) * rng.random((count, chain.n))


# ------------------------------------------------------------------------------------------------------ URDF


def test_urdf_round_trip_reproduces_fk(tmp_path, rng):
    chain = decorated(rng)
    export_urdf(chain, tmp_path / "chain.urdf")
    back = chain_from_urdf(tmp_path / "chain.urdf", base_link="world", tip_link="tool")
    q = joints(chain, rng)
    assert back.n == chain.n and back.joint_types == chain.joint_types and back.joint_names == chain.joint_names
    assert np.abs(back.fk(q) - chain.fk(q)).max() < 1e-9
    # the flange link keeps its name: the chain without the tool
    flange = chain_from_urdf(tmp_path / "chain.urdf", base_link="world", tip_link=chain.flange_name)
    assert np.abs(flange.fk(q) @ chain.tool - chain.fk(q)).max() < 1e-9
    # every marker is a fixed child link of the tool
    for k, name in enumerate(chain.marker_names):
        marker = chain_from_urdf(tmp_path / "chain.urdf", base_link="world", tip_link=f"marker_{name}")
        assert np.abs(marker.fk(q)[:, :3, 3] - chain.marker_positions(q, k)).max() < 1e-9


def test_urdf_types_limits_and_axes(rng):
    chain = decorated(rng)
    root = ET.fromstring(robot_to_urdf(chain))
    moving = {j.get("name"): j for j in root.findall("joint") if j.get("type") != "fixed"}
    assert list(moving) == list(chain.joint_names)
    assert moving["lift"].get("type") == "prismatic"
    assert moving["j4"].get("type") == "continuous" and moving["j4"].find("limit") is None  # no finite limits
    assert moving["j1"].get("type") == "revolute"
    lift = moving["lift"].find("limit")
    assert float(lift.get("lower")) == pytest.approx(-0.2) and float(lift.get("upper")) == pytest.approx(0.35)  # m
    j5 = moving["j5"]
    np.testing.assert_allclose([float(v) for v in j5.find("axis").get("xyz").split()], chain.axes[5], atol=0)
    np.testing.assert_allclose([float(j5.find("limit").get(k)) for k in ("lower", "upper")], [-2.0, 2.0])
    assert "serial chain" in robot_to_urdf(chain)


def test_urdf_names_never_collide():
    """Joint names that are also the exporter's own link or joint names get a suffix; the file stays a tree."""
    placements = np.tile(np.eye(4), (3, 1, 1))
    placements[:, 2, 3] = 100.0
    chain = SerialChain(placements, ["revolute", "prismatic"], joint_names=["tool_fixed", "base"],
                        lower=[-1.0, -np.inf], upper=[1.0, np.inf], flange_name="tool")
    root = ET.fromstring(robot_to_urdf(chain))
    links = [link.get("name") for link in root.findall("link")]
    names = [j.get("name") for j in root.findall("joint")]
    assert len(set(links)) == len(links) and len(set(names)) == len(names)
    slide = next(j for j in root.findall("joint") if j.get("type") == "prismatic")
    assert float(slide.find("limit").get("upper")) == 1e3  # no finite limit: URDF needs one (1000 m)


def test_dh_robots_still_export_as_before():
    from invcal import puma560

    text = robot_to_urdf(puma560())
    assert "written by invcal from a D-H robot file" in text
    assert text.count('type="revolute"') == 6


def test_a_urdf_chain_from_a_dh_robot_matches_it(tmp_path, rng):
    from invcal import puma560

    puma = puma560()
    chain = SerialChain.from_dh(puma.a, puma.d, puma.alpha, puma.theta_offset, lower=puma.lower, upper=puma.upper)
    export_urdf(chain, tmp_path / "puma_chain.urdf")
    back = chain_from_urdf(tmp_path / "puma_chain.urdf", base_link="world", tip_link="tool")
    q = joints(chain, rng)
    assert np.abs(back.fk(q) - puma.fk(q)).max() < 1e-9


# ------------------------------------------------------------------------------------------------- Pinocchio


@pytest.mark.parametrize("which", ["lift_arm", "decorated", "sub-chain"])
def test_fk_and_jacobian_match_pinocchio(which, rng):
    chain = {"lift_arm": lift_arm, "decorated": lambda: decorated(rng),
             "sub-chain": lambda: chain_from_urdf(URDF, base_link="link2", tip_link="link6")}[which]()
    model, flange = pinocchio_model(chain)
    q = joints(chain, rng, 30)
    T, J = chain.fk_jacobian(q)
    for k in range(len(q)):
        Tp, Jp = pinocchio_fk_jacobian(model, flange, q[k], chain.prismatic)
        assert np.abs(Tp[:3, 3] - T[k, :3, 3]).max() < 1e-9
        assert np.abs(Tp[:3, :3] - T[k, :3, :3]).max() < 1e-12
        assert np.abs(Jp[:3] - J[k, :3]).max() < 1e-9
        assert np.abs(Jp[3:] - J[k, 3:]).max() < 1e-12


def test_pinocchio_model_of_a_prismatic_joint_takes_mm(rng):
    """The lift's value goes to Pinocchio in m and its Jacobian column comes back in mm/mm: moving the lift by
    1 mm moves the end by 1 mm along the lift axis."""
    chain = lift_arm()
    model, flange = pinocchio_model(chain)
    q = joints(chain, rng, 1)[0]
    up = q.copy()
    up[0] += 1.0
    T0, J0 = pinocchio_fk_jacobian(model, flange, q, chain.prismatic)
    T1, _ = pinocchio_fk_jacobian(model, flange, up, chain.prismatic)
    assert np.linalg.norm(T1[:3, 3] - T0[:3, 3]) == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(J0[:3, 0], T1[:3, 3] - T0[:3, 3], atol=1e-9)
    assert np.abs(J0[3:, 0]).max() == 0.0
    assert model.joints[1].shortname() in ("JointModelPZ", "JointModelPrismaticUnaligned")
