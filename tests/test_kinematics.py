"""D-H chain: numpy against Pinocchio, CasADi and finite differences."""

import numpy as np
import pytest
from conftest import random_robot
from hypothesis import given
from hypothesis import strategies as st

from invcal import DHRobot, parameter_names, pose_error, puma560, puma560_actual
from invcal.model.pinocchio_model import pinocchio_fk_jacobian, pinocchio_model
from invcal.model.robot import perturbation

# Two independent double-precision evaluations of a chain of ~1 m agree to a
# few ulp of 1000 mm (~1e-13 mm); the required agreement is 1e-9 mm.
AGREE_MM = 1e-9
# Central differences with step H: truncation error H^2 |f'''| / 6 is about
# 2e-8 mm for arms of ~1 m, rounding eps |p| / H about 2e-8 mm; 1e-6 bounds both
# with margin (units mm/rad, mm/mm, rad/rad).
H = 1e-5
FD_TOL = 1e-6


def robots():
    rng = np.random.default_rng(7)
    hayati = puma560_actual().with_hayati([1, 3]).with_errors(rng.normal(scale=0.01, size=(6, 4)))
    base = perturbation(np.r_[rng.normal(scale=200.0, size=3), rng.normal(scale=0.5, size=3)])
    tool = perturbation(np.r_[rng.normal(scale=80.0, size=3), rng.normal(scale=0.5, size=3)])
    framed = hayati.with_frames(base, tool).renamed("framed")
    return [puma560(), puma560_actual(), hayati.renamed("hayati"), framed, random_robot(rng), random_robot(rng, n=3)]


@pytest.mark.parametrize("robot", robots(), ids=lambda r: f"{r.name}{r.n}")
def test_fk_and_jacobian_match_pinocchio(robot, rng):
    model, flange = pinocchio_model(robot)
    q = rng.uniform(-np.pi, np.pi, (25, robot.n))
    T, J = robot.fk_jacobian(q)
    for k in range(q.shape[0]):
        Tp, Jp = pinocchio_fk_jacobian(model, flange, q[k])
        assert np.abs(T[k] - Tp).max() < AGREE_MM
        assert np.abs(J[k] - Jp).max() < AGREE_MM
    assert np.array_equal(robot.fk(q), T)
    assert np.array_equal(robot.jacobian(q), J)


@pytest.mark.parametrize("robot", robots(), ids=lambda r: f"{r.name}{r.n}")
@pytest.mark.parametrize("frames", [False, True])
def test_casadi_matches_numpy(robot, rng, frames):
    f = robot.casadi_fk(frames)
    q = rng.uniform(-np.pi, np.pi, (20, robot.n))
    scale = [1.0, 1.0, 0.01, 0.01] * robot.n + ([1.0, 1.0, 1.0, 0.01, 0.01, 0.01] * 2 if frames else [])
    dk = rng.normal(scale=scale, size=(20, len(scale)))
    for k in range(q.shape[0]):
        Tc = np.array(f(q[k], dk[k]))
        Tn = robot.with_errors(dk[k]).fk(q[k])
        assert np.abs(Tc - Tn).max() < AGREE_MM


def central_difference(fun, x, h):
    """Columns d fun / d x_j by central differences; fun returns a pose (4, 4).

    The pose difference is measured with pose_error, so rows are (v, ω) like
    the analytic Jacobians.
    """
    cols = []
    for j in range(x.size):
        step = np.zeros_like(x)
        step[j] = h
        cols.append(pose_error(fun(x + step), fun(x - step)) / (2.0 * h))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("robot", robots(), ids=lambda r: f"{r.name}{r.n}")
def test_jacobian_against_central_differences(robot, rng):
    for q in rng.uniform(-np.pi, np.pi, (10, robot.n)):
        fd = central_difference(robot.fk, q, H)
        assert np.abs(robot.jacobian(q) - fd).max() < FD_TOL


@pytest.mark.parametrize("robot", robots(), ids=lambda r: f"{r.name}{r.n}")
@pytest.mark.parametrize("frames", [False, True])
def test_identification_jacobian_against_central_differences(robot, rng, frames):
    size = 4 * robot.n + (12 if frames else 0)
    for q in rng.uniform(-np.pi, np.pi, (5, robot.n)):
        fd = central_difference(lambda dk: robot.with_errors(dk).fk(q), np.zeros(size), H)
        G = robot.identification_jacobian(q, frames=frames)
        assert G.shape == (6, size)
        # base rotations act about the world origin, up to ~1.5 m away here:
        # the truncation bound grows with that lever, still below 1e-6
        assert np.abs(G - fd).max() < FD_TOL


def test_theta_error_column_equals_joint_column(rng):
    robot = puma560_actual()
    q = rng.uniform(-np.pi, np.pi, (8, 6))
    G = robot.identification_jacobian(q)
    assert np.array_equal(G[..., 3::4], robot.jacobian(q))


def test_batch_shapes(rng):
    robot = puma560()
    q = rng.uniform(-np.pi, np.pi, (2, 3, 6))
    T, J = robot.fk_jacobian(q)
    G = robot.identification_jacobian(q)
    assert T.shape == (2, 3, 4, 4) and J.shape == (2, 3, 6, 6) and G.shape == (2, 3, 6, 24)
    assert robot.fk(q[1, 2]).shape == (4, 4)
    np.testing.assert_array_equal(robot.fk(q[1, 2]), T[1, 2])
    np.testing.assert_array_equal(robot.jacobian(q[0, 1]), J[0, 1])
    assert robot.fk(np.zeros((0, 6))).shape == (0, 4, 4)
    with pytest.raises(ValueError, match=r"\(\.\.\., 6\)"):
        robot.fk(np.zeros(5))


@given(st.integers(0, 2**31 - 1))
def test_rotation_orthonormal_with_det_one(seed):
    rng = np.random.default_rng(seed)
    robot = random_robot(rng, n=int(rng.integers(1, 8)))
    q = rng.uniform(-10.0, 10.0, (16, robot.n))
    R = robot.fk(q)[:, :3, :3]
    assert np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max() < 1e-12
    assert np.abs(np.linalg.det(R) - 1.0).max() < 1e-12


def test_with_errors_and_layout():
    robot = puma560()
    delta = np.arange(24, dtype=float).reshape(6, 4) * 1e-3
    moved = robot.with_errors(delta)
    np.testing.assert_array_equal(moved.parameter_table, robot.parameter_table + delta)
    np.testing.assert_array_equal(robot.with_errors(delta.ravel()).parameter_table, moved.parameter_table)
    np.testing.assert_array_equal(robot.error_to(moved), moved.parameter_table - robot.parameter_table)
    np.testing.assert_array_equal(moved.lower, robot.lower)
    assert parameter_names(2) == [
        "da1_mm", "dd1_mm", "dalpha1_rad", "dtheta1_rad", "da2_mm", "dd2_mm", "dalpha2_rad", "dtheta2_rad"
    ]
    with pytest.raises(ValueError, match="shape"):
        robot.with_errors(np.zeros((6, 3)))
    with pytest.raises(ValueError, match="finite"):
        robot.with_errors(np.full((6, 4), np.nan))


def test_robot_is_immutable():
    robot = puma560()
    with pytest.raises(AttributeError):
        robot.a = np.zeros(6)
    with pytest.raises(ValueError):
        robot.a[0] = 1.0
    with pytest.raises(ValueError, match="lower limit"):
        DHRobot([0.0], [0.0], [0.0], lower=[1.0], upper=[0.0])
    with pytest.raises(ValueError, match="shape"):
        DHRobot([0.0, 1.0], [0.0], [0.0, 0.0])


def test_hayati_links(rng):
    robot = puma560()
    assert list(robot.parallel_links()) == [1]  # joints 2 and 3 are parallel
    assert list(puma560_actual().parallel_links()) == []  # α2 = -0.0074 rad > tolerance
    hayati = robot.with_hayati()
    assert list(np.flatnonzero(hayati.hayati)) == [1]
    q = rng.uniform(-np.pi, np.pi, (10, 6))
    np.testing.assert_array_equal(hayati.fk(q), robot.fk(q))  # beta = 0: same poses
    assert hayati.parameter_names[5] == "dbeta2_rad"
    delta = np.zeros((6, 4))
    delta[1, 1] = 0.01  # column 1 of a Hayati link is Δβ
    moved = hayati.with_errors(delta)
    assert moved.beta[1] == 0.01 and moved.d[1] == robot.d[1]
    np.testing.assert_array_equal(hayati.error_to(moved), delta)
    with pytest.raises(ValueError, match="Hayati"):
        robot.error_to(moved)


def test_the_factored_link_product_is_the_4x4_product_in_fewer_operations(rng, monkeypatch):
    """``symbolic.times_link`` (the chain's ``T Rz (Tz Tx Rx)``) against ``T`` times
    ``link_transform_trig``'s matrix: equal to rounding (1e-12 on entries of at most 1e3 mm, a few ulp), and
    fewer CasADi instructions for the Puma's fk (313 against 384 with CasADi 3.8.2)."""
    import casadi as ca

    from invcal.model import symbolic

    T = ca.SX.sym("T", 3, 4)
    T4 = ca.vertcat(T, ca.DM([[0.0, 0.0, 0.0, 1.0]]))
    c, s = ca.SX.sym("c"), ca.SX.sym("s")
    def product_link(T, ct, st, d, a, alpha):
        return ca.mtimes(T, symbolic.link_transform_trig(ct, st, d, a, alpha))

    for d, a, alpha in [(0.0, 431.8, 0.0), (149.09, 0.0, -np.pi / 2), (433.07, 20.3, np.pi / 2), (56.25, 0.0, 0.3)]:
        ours = ca.Function("ours", [T, c, s], [symbolic.times_link(T4, c, s, d, a, alpha)])
        product = ca.Function("product", [T, c, s], [product_link(T4, c, s, d, a, alpha)])
        for _ in range(5):
            R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
            Tv = np.hstack([R, rng.uniform(-1e3, 1e3, (3, 1))])
            th = rng.uniform(-np.pi, np.pi)
            np.testing.assert_allclose(np.asarray(ours(Tv, np.cos(th), np.sin(th))),
                                       np.asarray(product(Tv, np.cos(th), np.sin(th))), rtol=0, atol=1e-12)
        assert ours.n_instructions() < product.n_instructions()
    q = ca.SX.sym("q", 6)
    robot = puma560_actual()
    fk = ca.Function("fk", [q], [symbolic.chain_frames(q, robot)[1]]).n_instructions()

    monkeypatch.setattr(symbolic, "times_link", product_link)
    fk_product = ca.Function("fk", [q], [symbolic.chain_frames(q, robot)[1]]).n_instructions()
    assert fk < 0.9 * fk_product, (fk, fk_product)
