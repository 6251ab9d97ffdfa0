"""Audit of the batched Levenberg-Marquardt inverse and of the pi-sigma weight fold (issue 13, section C).

References, each independent of the code under test:

* the exact derivative of ``pose_error`` against central finite differences
  of ``pose_error`` itself, and the inverse right Jacobian of SO(3) against
  the closed form of the right Jacobian;
* the solver against IPOPT (CasADi ``nlpsol`` on the same weighted objective,
  built from the robot's ``casadi_fk()``, only ``Solve_Succeeded`` accepted)
  and, for targets beyond reach, against the closed-form minimum: a target
  ``50 u`` mm beyond the support point ``p*`` (the reachable point furthest
  along the unit vector ``u``) is at least 50 mm from every reachable point,
  since ``u . p(q) <= u . p*``; with the orientation of ``q*`` the least
  cost is exactly ``1/2 50² = 1250 mm²``, for full-pose and position-only
  weights alike;
* pi-sigma ``predict`` against ``predict_reference`` (the definition, unit by
  unit) after the weights are edited in place.
"""

import casadi as ca
import numpy as np
import pytest
from conftest import random_robot

import invcal
from invcal.compensate.pisigma import PiSigma
from invcal.compensate.solvers import (
    pose_error_jacobian,
    so3_right_jacobian_inverse,
    solve_pose,
)
from invcal.model import symbolic
from invcal.model.robot import perturbation
from invcal.model.rotations import matrix_from_rotvec

FULL = np.array([1.0, 1.0, 1.0, 2.5e5, 2.5e5, 2.5e5])  # the default PoseWeights(500 mm/rad)
POSITION_ONLY = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])  # PoseWeights(0)
TOL_MM, TOL_RAD = 1e-9, 1e-12  # solve_pose's default tolerances
BEYOND_MM = 50.0
LEAST_COST = 0.5 * BEYOND_MM**2  # mm², see the module docstring


# ------------------------------------------------------------------ helpers
def ipopt_solver(robot, w, tol=1e-10):
    """IPOPT on ``1/2 e^T diag(w) e``, ``e = pose_error(z, fk(q))``, as IpoptOptimisation builds it (same tol)."""
    q = ca.SX.sym("q", robot.n)
    z = ca.SX.sym("z", 4, 4)
    e = symbolic.pose_error(z, robot.casadi_fk()(q, ca.DM.zeros(4 * robot.n)))
    f = 0.5 * ca.sum1(ca.DM(w) * e**2)
    return ca.nlpsol("audit", "ipopt", {"x": q, "p": ca.vec(z), "f": f},
                     {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": tol,
                      "ipopt.max_iter": 500})


def ipopt_solve(solver, T, q0):
    """Per-point IPOPT solutions; fails the test unless every solve returns ``Solve_Succeeded``."""
    q = np.empty_like(q0)
    for k in range(len(q0)):
        sol = solver(x0=q0[k], p=T[k].T.ravel())  # ca.vec is column-major
        status = solver.stats()["return_status"]
        assert status == "Solve_Succeeded", f"point {k}: IPOPT {status}"
        q[k] = np.asarray(sol["x"]).ravel()
    return q


def weighted_cost(robot, T, q, w):
    e = invcal.pose_error(T, robot.fk(q))
    return 0.5 * np.sum(w * e**2, axis=1)


def meets_tolerance(residual, w, tol_mm=TOL_MM, tol_rad=TOL_RAD):
    """The convergence criterion stated in solve_pose's docstring, written out independently."""
    weighted = residual * (w > 0)
    return (np.linalg.norm(weighted[:, :3], axis=1) < tol_mm) & (np.linalg.norm(weighted[:, 3:], axis=1) < tol_rad)


def support_points(robot, U, rng, starts=10):
    """``q*`` maximising ``u . p(q)`` for each row of ``U`` (IPOPT, best of ``starts`` random starts)."""
    q = ca.SX.sym("q", robot.n)
    u = ca.SX.sym("u", 3)
    p = robot.casadi_fk()(q, ca.DM.zeros(4 * robot.n))[:3, 3]
    solver = ca.nlpsol("support", "ipopt", {"x": q, "p": u, "f": -ca.dot(u, p)},
                       {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-12})
    out = []
    for u_k in U:
        best = None
        for _ in range(starts):
            sol = solver(x0=rng.uniform(-np.pi, np.pi, robot.n), p=u_k)
            if solver.stats()["return_status"] == "Solve_Succeeded" and (best is None or float(sol["f"]) < best[0]):
                best = (float(sol["f"]), np.asarray(sol["x"]).ravel())
        assert best is not None
        out.append(best[1])
    return np.array(out)


def beyond_reach(robot, rng, count):
    """Targets 50 mm beyond reach (module docstring) and starts 0.05 rad (s.d.) off their ``q*``."""
    U = rng.normal(size=(count, 3))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    q_star = support_points(robot, U, rng)
    T = robot.fk(q_star)
    T[:, :3, 3] += BEYOND_MM * U
    return T, q_star + rng.normal(0.0, 0.05, q_star.shape)


def framed_robot(rng, n):
    """A random robot with a base and a tool frame, so the Jacobian's world frame is exercised."""
    return random_robot(rng, n).with_frames(base=perturbation(np.r_[rng.uniform(-300, 300, 3), rng.normal(0, 1, 3)]),
                                            tool=perturbation(np.r_[rng.uniform(-100, 100, 3), rng.normal(0, 1, 3)]))


# ------------------------------------------------------------ the derivative
@pytest.mark.parametrize("n", [5, 6, 7])
def test_pose_error_jacobian_is_the_central_difference_of_pose_error(n, rng):
    robot = framed_robot(rng, n)
    q = rng.uniform(-np.pi, np.pi, (60, n))
    # rotation errors of every size: zero, around the series/closed-form switch (1e-2 rad), up to 3 rad
    angles = np.r_[0.0, 1e-9, 1e-5, 9.99e-3, 1.001e-2, 0.1, rng.uniform(0.0, 3.0, 54)]
    axes = rng.normal(size=(60, 3))
    r = angles[:, None] * axes / np.linalg.norm(axes, axis=1, keepdims=True)
    T, J = robot.fk_jacobian(q)
    T_target = T.copy()
    T_target[:, :3, :3] = matrix_from_rotvec(r) @ T[:, :3, :3]
    T_target[:, :3, 3] += rng.normal(0.0, 50.0, (60, 3))
    e = invcal.pose_error(T_target, T)
    np.testing.assert_allclose(e[:, 3:], r, rtol=0, atol=1e-12)  # the construction gives the intended error
    E = pose_error_jacobian(e, J)
    h = 1e-5  # rad, the project's step for Jacobian checks
    fd = np.empty_like(E)
    for j in range(n):
        dq = np.zeros(n)
        dq[j] = h
        plus, minus = invcal.pose_error(T_target, robot.fk(q + dq)), invcal.pose_error(T_target, robot.fk(q - dq))
        fd[..., j] = (plus - minus) / (2 * h)
    # Tolerance 1e-6 (mm/rad and rad/rad), the project's for Jacobians: the difference's truncation error
    # h²/6 |e'''| (~1e-10 · lengths ~1e3 mm) plus rounding eps |p| / h (~1e-8 mm/rad at ~1e3 mm) stay far
    # below it (measured: 6e-8 mm/rad, 8e-11 rad/rad).
    np.testing.assert_allclose(E, fd, rtol=0, atol=1e-6)
    # ... and the check can tell: the geometric Jacobian is off by O(θ) in the rotation rows (measured 1.5)
    assert np.abs(-J[:, 3:] - fd[:, 3:])[angles > 0.5].max() > 0.1


def _right_jacobian(r):
    """Closed-form right Jacobian of SO(3), ``I - (1 - cos θ)/θ² [r] + (θ - sin θ)/θ³ [r]²`` (θ > 0)."""
    t = np.linalg.norm(r, axis=-1)[..., None, None]
    K = np.zeros(r.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -r[..., 2], r[..., 1], -r[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    return np.eye(3) - (1 - np.cos(t)) / t**2 * K + (t - np.sin(t)) / t**3 * (K @ K)


def test_right_jacobian_inverse_inverts_the_right_jacobian(rng):
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.r_[np.geomspace(1e-3, 1e-2 * 0.999, 50), np.geomspace(1e-2 * 1.001, 1.0, 50),
                   rng.uniform(1.0, np.pi - 1e-6, 99), np.pi]
    r = angles[:, None] * axes
    Jinv = so3_right_jacobian_inverse(r)
    # 1e-12: a product of two O(1) matrices in double precision; the closed form of Jr is itself accurate
    # to ~1e-13 from θ = 1e-3 (its (θ - sin θ)/θ³ loses ~6 eps/θ² ≈ 1e-9 relative, times θ²/6 in [r]²).
    # Measured: 3.5e-14.
    np.testing.assert_allclose(Jinv @ _right_jacobian(r), np.broadcast_to(np.eye(3), Jinv.shape), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", Jinv, r), r, rtol=0, atol=1e-14)  # Jr⁻¹(r) r = r
    np.testing.assert_allclose(so3_right_jacobian_inverse(np.zeros(3)), np.eye(3), rtol=0, atol=0)
    # at θ = π the coefficient of [r]² is 1/π²: Jr⁻¹ = (1 - 1) I + [r]/2 + r r^T / π² (finite, no 0/0)
    u = axes[0]
    skew = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    expected = 0.5 * np.pi * skew + np.outer(u, u)
    np.testing.assert_allclose(so3_right_jacobian_inverse(np.pi * u), expected, rtol=0, atol=1e-14)


# ---------------------------------------------------------------- the solver
def test_seven_joint_robot_reaches_reachable_poses_like_ipopt(rng):
    robot = random_robot(rng, 7)
    q_true = rng.uniform(-np.pi, np.pi, (30, 7))
    T = robot.fk(q_true)
    q0 = q_true + rng.normal(0.0, 0.1, q_true.shape)
    sol = solve_pose(robot, T, q0)
    assert sol.converged.all() and sol.iterations.max() < 20
    np.testing.assert_array_equal(sol.converged, meets_tolerance(sol.residual, FULL))
    # IPOPT finds the least cost 0 too, so the targets are reachable; the redundant arm has a
    # 1-dimensional family of solutions, so the joint values need not agree, only the poses
    q_ip = ipopt_solve(ipopt_solver(robot, FULL), T, q0)
    assert weighted_cost(robot, T, q_ip, FULL).max() < 1e-12
    assert weighted_cost(robot, T, sol.q, FULL).max() < 0.5 * (TOL_MM**2 + 2.5e5 * TOL_RAD**2)


@pytest.mark.parametrize("robot_name", ["puma560", "seven"])
def test_position_only_targets_converge_on_position(robot_name, rng):
    robot = invcal.puma560() if robot_name == "puma560" else random_robot(rng, 7)
    q_true = rng.uniform(-np.pi, np.pi, (30, robot.n))
    T = robot.fk(q_true)
    T[:, :3, :3] = matrix_from_rotvec(rng.normal(0.0, 1.0, (30, 3))) @ T[:, :3, :3]  # orientation: anything
    q0 = q_true + rng.normal(0.0, 0.1, q_true.shape)
    sol = solve_pose(robot, T, q0, POSITION_ONLY)
    # converged is judged on the weighted components only: before, the rotation tolerance (never met by a
    # position-only solution) kept every point at "not converged" for all max_iter iterations
    assert sol.converged.all() and sol.iterations.max() < 20
    np.testing.assert_array_equal(sol.converged, meets_tolerance(sol.residual, POSITION_ONLY))
    assert np.linalg.norm(sol.residual[:, :3], axis=1).max() < TOL_MM
    q_ip = ipopt_solve(ipopt_solver(robot, POSITION_ONLY), T, q0)
    assert weighted_cost(robot, T, q_ip, POSITION_ONLY).max() < 1e-12  # IPOPT agrees: least cost 0


# Iterations and tolerances of the unreachable cases. At the minimiser the arm is stretched out (a
# singularity) with a non-zero residual, where Gauss-Newton-type steps converge only linearly, at a rate
# that depends on the direction: the iteration counts are twice what these targets need, and the cost
# tolerances are 10-100x the |LM - IPOPT| left (measured, mm²: Puma full pose 1.5e-11 after 100
# iterations, position-only 1.1e-10 after 500; the 7-joint arm 4.7e-11 after 1000, position-only 7.4e-10
# after 1000; other directions of the 7-joint arm left up to 1e-6 after 2000). The floor is rounding: the
# cost of a 50 mm error ~1 m from the base is known to ~50 · 1e-16 · 1e3 ≈ 1e-11 mm² (IPOPT's costs
# scatter by up to 3e-11 around 1250).
UNREACHABLE = [
    ("puma560", "full", FULL, 200, 1e-9),
    ("puma560", "position_only", POSITION_ONLY, 1000, 1e-8),
    ("seven", "full", FULL, 2000, 1e-8),
    ("seven", "position_only", POSITION_ONLY, 2000, 1e-7),
]


@pytest.mark.parametrize("robot_name, label, w, max_iter, tol_cost", UNREACHABLE,
                         ids=[f"{r}-{lab}" for r, lab, *_ in UNREACHABLE])
def test_target_beyond_reach_reaches_the_least_cost(robot_name, label, w, max_iter, tol_cost):
    rng = np.random.default_rng(20261213)
    robot = invcal.puma560() if robot_name == "puma560" else random_robot(np.random.default_rng(11), 7)
    T, q0 = beyond_reach(robot, rng, 10)
    q_ip = ipopt_solve(ipopt_solver(robot, w), T, q0)
    c_ip = weighted_cost(robot, T, q_ip, w)
    np.testing.assert_allclose(c_ip, LEAST_COST, rtol=0, atol=1e-9)  # IPOPT checks the closed form
    sol = solve_pose(robot, T, q0, w, max_iter=max_iter)
    c_lm = weighted_cost(robot, T, sol.q, w)
    np.testing.assert_allclose(c_lm, c_ip, rtol=0, atol=tol_cost)
    assert np.all(c_lm > LEAST_COST - 1e-9)  # nothing below the minimum (rounding aside)
    # not converged, with the residual it ends at: 50 mm out of reach
    assert not sol.converged.any()
    np.testing.assert_array_equal(sol.residual, invcal.pose_error(T, robot.fk(sol.q)))
    assert np.all(np.linalg.norm(sol.residual[:, :3], axis=1) > BEYOND_MM - 1e-9)


def test_unequal_rotation_weights_stop_at_the_minimiser(rng):
    """A 5-joint arm cannot reach a general pose; with unequal rotation weights only the exact derivative
    gives the gradient, so only it stops where IPOPT's minimiser is."""
    robot = random_robot(rng, 5)
    w = np.array([1.0, 1.0, 1.0, 1e3, 1e5, 1e6])
    q_true = rng.uniform(-np.pi, np.pi, (20, 5))
    T = robot.fk(q_true)
    T[:, :3, :3] = matrix_from_rotvec(rng.normal(0.0, 0.2, (20, 3))) @ T[:, :3, :3]
    q_ip = ipopt_solve(ipopt_solver(robot, w), T, q_true)
    c_ip = weighted_cost(robot, T, q_ip, w)
    assert c_ip.min() > 0.1  # unreachable indeed (mm²; a reachable pose would give ~1e-20)
    # LM started near IPOPT's minimiser, in its basin (0.01 rad off), so both look for the same one
    sol = solve_pose(robot, T, q_ip + rng.normal(0.0, 0.01, q_ip.shape), w, max_iter=1000)
    c_lm = weighted_cost(robot, T, sol.q, w)
    # relative 1e-9: after 1000 iterations LM is within 1e-16 relative of IPOPT's costs or below them by up
    # to 5e-14 (IPOPT's tol); 500 iterations leave 1.7e-9 on the slowest point (Gauss-Newton converges
    # linearly with a non-zero residual). 1e-9 is far below the excess at which the geometric-Jacobian
    # iteration stops on such problems (median 2.5e-3 relative, measured with the previous solver)
    np.testing.assert_allclose(c_lm, c_ip, rtol=1e-9, atol=0)
    assert not sol.converged.any()
    # first-order optimality, with the derivative checked above: E^T W e ~ 0, while the geometric
    # Jacobian's "gradient" J^T W e is not zero there (measured: 2.5e-3 to 0.2 of the size of the terms it
    # sums), so that iteration would move on. Bound 1e-6: the cost is flat to rounding there (1e-16
    # relative), so accepting steps by the cost cannot resolve the last digits of q; the gradient stalls
    # at up to 7.5e-8 of the terms' size (IPOPT, with the exact Hessian, reaches 1e-11).
    T_lm, J_lm = robot.fk_jacobian(sol.q)
    e = invcal.pose_error(T, T_lm)
    grad = np.einsum("nij,nj->ni", np.swapaxes(pose_error_jacobian(e, J_lm), 1, 2), w * e)
    geometric = np.einsum("nij,nj->ni", np.swapaxes(J_lm, 1, 2), w * e)
    size = np.linalg.norm(np.einsum("nij,ni->nj", np.abs(J_lm), np.abs(w * e)), axis=1)  # scale of the terms summed
    assert np.all(np.linalg.norm(grad, axis=1) < 1e-6 * size)
    assert np.all(np.linalg.norm(geometric, axis=1) > 1e-4 * size)


def test_converged_means_the_tolerance_was_met(rng):
    """One batch mixing reachable and unreachable targets, under loose and default tolerances."""
    robot = invcal.puma560()
    q_true = rng.uniform(-np.pi, np.pi, (20, 6))
    T_ok = robot.fk(q_true)
    T_far, q_far = beyond_reach(robot, rng, 5)
    T = np.concatenate([T_ok, T_far])
    q0 = np.concatenate([q_true + rng.normal(0.0, 0.05, q_true.shape), q_far])
    reachable = np.r_[np.ones(20, bool), np.zeros(5, bool)]
    partly = np.array([1.0, 1.0, 0.0, 0.0, 2.5e5, 2.5e5])  # z and the rotation about x left free
    for w in (FULL, POSITION_ONLY, partly):
        for tol_mm, tol_rad in ((TOL_MM, TOL_RAD), (1.0, 1e-3)):
            for max_iter in (1, 3, 50):
                sol = solve_pose(robot, T, q0, w, tol_mm=tol_mm, tol_rad=tol_rad, max_iter=max_iter)
                np.testing.assert_array_equal(sol.residual, invcal.pose_error(T, robot.fk(sol.q)))
                np.testing.assert_array_equal(sol.converged, meets_tolerance(sol.residual, w, tol_mm, tol_rad))
                if w is not partly:  # (with z free the far targets may be reachable)
                    assert not sol.converged[~reachable].any()
            assert sol.converged[reachable].all()


def test_weights_must_be_non_negative_and_not_all_zero():
    robot = invcal.puma560()
    T, q0 = robot.fk(np.zeros((1, 6))), np.zeros((1, 6))
    for w in (np.zeros(6), -FULL, np.array([1.0, 1, 1, np.nan, 1, 1]), np.ones(5)):
        with pytest.raises(ValueError, match="weights_diag"):
            solve_pose(robot, T, q0, w)


# --------------------------------------------------------------- pi-sigma
@pytest.mark.parametrize("training", ["lms", "lm"])
def test_pisigma_predict_sees_weights_edited_in_place(training, rng):
    q = rng.uniform(-2, 2, (144, 6))
    dq = 0.01 * np.sin(q @ rng.normal(size=(6, 6)))
    net = PiSigma(training=training, epochs=5).fit(q, dq)
    q_test = rng.uniform(-3, 3, (500, 6))

    def check():
        ref = net.predict_reference(q_test)
        # as test_fast_engines: the same sums in another order, rounding only
        np.testing.assert_allclose(net.predict(q_test), ref, rtol=0, atol=1e-13 * np.abs(ref).max())
        return ref

    before = check()  # fills the cache
    net.weights_[2, 3, 1] += 0.5
    net.weights_[0, :, -1] *= 1.1
    after = check()
    assert np.abs(after - before).max() > 1e-3 * np.abs(before).max()  # the edit changes the answer
    net.input_mean_ += 0.2
    net.input_scale_[4] *= 1.5
    check()
    net.weights_ = net.weights_.copy()  # a new array (possibly at a reused id) with the same contents
    check()
    A, c = net.folded_weights()
    assert not A.flags.writeable and not c.flags.writeable  # the cache cannot be edited through its result


def test_ipopt_compensator_does_not_call_an_unreached_target_converged():
    """IPOPT's Solve_Succeeded at the closest pose to an unreachable target is a stationary point, not a
    compensation: the row is "not_reached" and keeps its nominal joints."""
    from invcal import puma560
    from invcal.compensate.optimisation import IpoptOptimisation

    robot = puma560()
    q0 = np.radians([[25, -170, -10, 90, -68, 175], [20, -160, -5, 85, -60, 170]])
    T = robot.fk(q0)
    T[1, :3, 3] *= 3.0  # three times as far from the base: out of reach
    res = IpoptOptimisation(robot).compensate(T, q0 + 0.01)
    assert list(res.status) == ["converged", "not_reached"]
    assert res.success.tolist() == [True, False]
    np.testing.assert_array_equal(res.q[1], q0[1] + 0.01)
