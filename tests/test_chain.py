"""The placement chain (invcal.model.chain): kinematics, error Jacobians and the CasADi chain against references.

References: the D-H robot's own engine for a chain built from D-H (same
numbers by two formulas: 1e-9 mm, rounding over a metre-sized chain is
1e-12), a hand-written modified D-H product, central finite differences
(step 1e-6 in mm / rad: truncation ~h² x (second derivative ~1e3 mm) = 1e-9,
rounding ~1e-13 / 1e-6 = 1e-7; tolerance 1e-5 mm per unit) and the numpy
engine for the CasADi chain (1e-9 mm).
"""

import numpy as np
import pytest

import invcal
from invcal.model.chain import SerialChain, axis_frame, placement_from_xyz_rpy
from invcal.model.pose import pose_error

H = 1e-6
FD_TOL = 1e-5


def random_chain(rng, types="RPRRP", markers=False):
    n = len(types)
    placements = np.stack([placement_from_xyz_rpy(rng.normal(0, 200, 3), rng.normal(0, 1, 3)) for _ in range(n + 1)])
    chain = SerialChain(placements, ["prismatic" if t == "P" else "revolute" for t in types],
                        axes=rng.normal(size=(n, 3)), offsets=rng.normal(0, 0.1, n),
                        base=placement_from_xyz_rpy([1000, 200, 3], [0.1, 0.2, 0.3]),
                        tool=placement_from_xyz_rpy([1, 2, 250], [0.3, 0, 0]))
    if markers:
        chain = chain.with_markers({"A": [10, 20, 30], "B": [-5, 0, 40], "C": [0, 0, 0]})
    return chain


def test_chain_from_dh_is_the_dh_robot():
    robot = invcal.puma560()
    chain = SerialChain.from_dh(robot.a, robot.d, robot.alpha, robot.theta_offset)
    q = np.random.default_rng(0).uniform(-2, 2, (50, 6))
    assert np.abs(chain.fk(q) - robot.fk(q)).max() < 1e-9
    assert np.abs(chain.jacobian(q) - robot.jacobian(q)).max() < 1e-9


def test_prismatic_standard_dh_matches_the_formula():
    a, d, alpha, theta = [100.0, 0.0, 50.0], [300.0, 20.0, 0.0], [np.pi / 2, 0.3, 0.0], [0.1, 0.2, 0.3]
    chain = SerialChain.from_dh(a, d, alpha, theta, joint_types=["revolute", "prismatic", "revolute"])

    def link(th, dd, aa, al):
        c, s, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
        return np.array([[c, -s * ca, s * sa, aa * c], [s, c * ca, -c * sa, aa * s], [0, sa, ca, dd], [0, 0, 0, 1]])

    q = np.array([0.4, 120.0, -0.7])
    T = link(q[0] + theta[0], d[0], a[0], alpha[0]) @ link(theta[1], q[1] + d[1], a[1], alpha[1]) \
        @ link(q[2] + theta[2], d[2], a[2], alpha[2])
    assert np.abs(chain.fk(q) - T).max() < 1e-9


def test_modified_dh_matches_craig():
    a, alpha, d, theta = [0.0, 50.0, 400.0], [0.0, -np.pi / 2, 0.2], [100.0, 10.0, 0.0], [0.0, 0.5, -0.2]
    chain = SerialChain.from_modified_dh(a, alpha, d, theta)

    def craig(al, aa, th, dd):
        c, s, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
        return np.array([[c, -s, 0, aa], [s * ca, c * ca, -sa, -sa * dd], [s * sa, c * sa, ca, ca * dd], [0, 0, 0, 1]])

    q = np.array([0.3, -1.1, 0.8])
    T = np.eye(4)
    for i in range(3):
        T = T @ craig(alpha[i], a[i], q[i] + theta[i], d[i])
    assert np.abs(chain.fk(q) - T).max() < 1e-9


def test_axis_frame_maps_z_onto_the_axis():
    rng = np.random.default_rng(3)
    for axis in [*rng.normal(size=(20, 3)), [0, 0, 1.0], [0, 0, -1.0], [1e-12, 0, 1.0]]:
        a = np.asarray(axis) / np.linalg.norm(axis)
        A = axis_frame(a)
        assert np.abs(A @ [0, 0, 1] - a).max() < 1e-12
        assert np.abs(A.T @ A - np.eye(3)).max() < 1e-12 and np.linalg.det(A) > 0


def test_geometric_jacobian_against_finite_differences():
    rng = np.random.default_rng(1)
    chain = random_chain(rng)
    q = rng.normal(size=(20, chain.n))
    J = chain.jacobian(q)
    E = np.eye(chain.n)
    J_fd = np.stack([pose_error(chain.fk(q + H * E[k]), chain.fk(q - H * E[k])) / (2 * H) for k in range(chain.n)], -1)
    assert np.abs(J - J_fd).max() < FD_TOL


@pytest.mark.parametrize("frames", [False, True])
def test_identification_jacobian_against_finite_differences(frames):
    rng = np.random.default_rng(2)
    chain = random_chain(rng)
    q = rng.normal(size=(20, chain.n))
    G = chain.identification_jacobian(q, frames=frames)
    p = G.shape[-1]
    assert p == len(chain.error_names(frames))
    E = np.eye(p)
    G_fd = np.stack([pose_error(chain.with_errors(H * E[k]).fk(q), chain.with_errors(-H * E[k]).fk(q)) / (2 * H)
                     for k in range(p)], -1)
    assert np.abs(G - G_fd).max() < FD_TOL


def test_marker_jacobian_against_finite_differences():
    rng = np.random.default_rng(4)
    chain = random_chain(rng, markers=True)
    q = rng.normal(size=(20, chain.n))
    marker = rng.integers(0, 3, 20)
    G = chain.identification_jacobian(q, frames=True, marker=marker)
    p = G.shape[-1]
    E = np.eye(p)
    G_fd = np.stack([(chain.with_errors(H * E[k]).marker_positions(q, marker)
                      - chain.with_errors(-H * E[k]).marker_positions(q, marker)) / (2 * H) for k in range(p)], -1)
    assert np.abs(G[:, :3] - G_fd).max() < FD_TOL


def test_casadi_chain_matches_numpy():
    rng = np.random.default_rng(5)
    chain = random_chain(rng, markers=True)
    f = chain.casadi_fk(True)
    dk = rng.normal(0, 1e-2, len(chain.error_names(True)))
    q = rng.normal(size=(10, chain.n))
    moved = chain.with_errors(dk)
    for row in q:
        T, P = (np.array(v) for v in f(row, dk))
        assert np.abs(T - moved.fk(row)).max() < 1e-9
        for k in range(3):
            assert np.abs(P[:, k] - moved.marker_positions(row, k)).max() < 1e-9


def test_a_shift_along_a_revolute_axis_and_a_turn_about_it_are_single_columns():
    """The axis frame makes the two redundancies of a revolute joint's placement exactly dz and drz."""
    rng = np.random.default_rng(6)
    chain = random_chain(rng, types="RRR")
    q = rng.normal(size=(30, 3))
    G = chain.identification_jacobian(q)
    names = chain.error_names()
    for joint in chain.joint_names:
        drz, dtheta = names.index(f"{joint}.drz_rad"), names.index(f"{joint}.dtheta_rad")
        assert np.abs(G[..., drz] - G[..., dtheta]).max() < 1e-9


def test_chain_is_immutable_and_checks_its_input():
    rng = np.random.default_rng(7)
    chain = random_chain(rng)
    with pytest.raises(AttributeError):
        chain.name = "x"
    with pytest.raises(ValueError, match="joint_types"):
        SerialChain(chain.placements, ["revolute"] * 2)
    with pytest.raises(ValueError, match="zero axis"):
        SerialChain(chain.placements, chain.joint_types, axes=np.zeros((chain.n, 3)))


def test_marker_frame_keeps_every_marker_where_it_is():
    rng = np.random.default_rng(8)
    chain = random_chain(rng).with_markers({"A": [40, 40, 30], "B": [40, -40, 30], "C": [-40, 40, 30],
                                            "D": [-40, -40, 60]})
    framed = chain.with_marker_frame()
    q = rng.normal(size=(10, chain.n))
    for k in range(4):
        assert np.abs(framed.marker_positions(q, k) - chain.marker_positions(q, k)).max() < 1e-9
    assert np.abs(framed.marker_points.mean(axis=0)).max() < 1e-9  # the origin is the centroid
    with pytest.raises(ValueError, match="three or more"):
        random_chain(rng).with_markers({"A": [0, 0, 0], "B": [1, 0, 0]}).with_marker_frame()
