"""The symbolic LU with a fixed pivot order (:mod:`invcal.compensate.static_lu`) against numpy's LAPACK solve.

Tolerances: a backward-stable solve of ``A x = b`` is accurate to about
``cond(A) ε |x|``; the matrices here are the robots' geometric Jacobians
(kept where the condition number of the scaled matrix is below 1e5, so
``cond ε`` < 2.2e-11) and random ones with dominant fixed pivots, so 1e-9
relative to ``|x|`` leaves a factor of 45 above ``cond ε`` and still fails an
elimination that is wrong in any term (measured: at most 5.5e-13).
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from conftest import area_targets

from invcal.compensate import static_lu
from invcal.compensate.static_lu import lu_solve, pivot_order
from invcal.model.puma560 import puma560, puma560_actual
from invcal.model.urdf_import import chain_from_urdf

URDF = Path(__file__).parent / "data" / "lift_arm.urdf"


def solver(n, order, m=1):
    A, b = ca.SX.sym("A", n, n), ca.SX.sym("b", n, m)
    x, ok = lu_solve(A, b, order)
    return ca.Function("lu", [A, b], [x, ok])


def lift5():
    """Six joints of the lift arm: a prismatic lift (mm) and five revolute joints with non-z axes."""
    return chain_from_urdf(URDF, tip_link="link5")


@pytest.mark.parametrize("robot", [puma560(), puma560_actual(), lift5()], ids=["puma", "puma_actual", "lift+5"])
def test_the_order_is_a_permutation_fixed_by_its_seed(robot):
    order = pivot_order(robot)
    assert sorted(r for r, _ in order) == list(range(6)) and sorted(c for _, c in order) == list(range(6))
    assert pivot_order(robot) == order  # the same robot, the same order (seeded)


@pytest.mark.parametrize("robot", [puma560_actual(), lift5()], ids=["puma_actual", "lift+5"])
def test_the_solve_of_the_robots_jacobians_equals_lapacks(robot, rng):
    order = pivot_order(robot)
    f = solver(6, order)
    q = static_lu._samples(robot, 300, seed=3)  # other joint values than the order was chosen on
    _, J = robot.fk_jacobian(q)
    # the Jacobians mix units (mm and rad rows, mm/mm and mm/rad columns): conditioning and errors are
    # measured on the rows and columns scaled to a largest entry of 1, which leaves the solve's digits as they are
    rows = 1.0 / np.abs(J).max(axis=2, keepdims=True)
    cols = 1.0 / np.abs(J * rows).max(axis=1, keepdims=True)
    cond = np.linalg.cond(J * rows * cols)
    keep = cond < 1e5  # away from the singularities (where the batched engine takes the pose anyway)
    assert keep.mean() > 0.9
    e = rng.normal(size=(300, 6))
    for k in np.flatnonzero(keep):
        x, ok = f(J[k], e[k])
        assert float(ok) == 1.0  # the fixed order suits every well-conditioned sample
        want = np.linalg.solve(J[k], e[k]) / cols[k, 0]
        got = np.asarray(x).ravel() / cols[k, 0]
        assert np.linalg.norm(got - want) < 1e-9 * np.linalg.norm(want)


def test_the_inverse_through_the_identity_and_an_order_on_a_random_matrix(rng):
    for _ in range(20):
        order = list(zip(rng.permutation(5), rng.permutation(5)))
        A = rng.normal(size=(5, 5))
        A[tuple(zip(*order))] += 8.0  # every fixed pivot dominant: the order is good for this matrix
        x, ok = solver(5, order, m=5)(A, np.eye(5))
        assert float(ok) == 1.0
        np.testing.assert_allclose(np.asarray(x), np.linalg.inv(A), rtol=0, atol=1e-12)


def test_a_zero_or_tiny_fixed_pivot_fails_the_solve():
    order = [(k, k) for k in range(3)]
    f = solver(3, order)
    A = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # LAPACK solves it (it pivots)
    x, ok = f(A, np.ones(3))
    assert float(ok) == 0.0
    A[0, 0] = 1e-9  # below 1e-8 of its row's largest entry: fails; the solve would be inaccurate
    assert float(f(A, np.ones(3))[1]) == 0.0
    A[0, 0] = 1e-7  # above: passes, and is the true solution
    x, ok = f(A, np.ones(3))
    assert float(ok) == 1.0
    np.testing.assert_allclose(np.asarray(x).ravel(), np.linalg.solve(A, np.ones(3)), rtol=1e-9)


def test_an_order_that_misses_a_row_is_refused():
    with pytest.raises(ValueError, match="every row and column"):
        solver(3, [(0, 0), (1, 1), (1, 2)])
    with pytest.raises(ValueError, match="6 x 6"):
        pivot_order(chain_from_urdf(URDF, tip_link="tool0"))  # eight joints


def test_the_newton_inverse_with_the_fixed_order_converges_on_the_area_poses(rng):
    """The compiled inverse's verdicts with the LU: every area pose from its nominal joints accepted."""
    from invcal.compensate.compiled_inverse import CompiledInverse
    from invcal.compensate.solvers import solve_pose

    robot = puma560_actual()
    T, q0 = area_targets(robot, 400, rng)
    q, converged, fast = CompiledInverse(robot).solve(T, q0)
    assert fast.all() and converged.all()
    np.testing.assert_allclose(q, solve_pose(robot, T, q0).q, rtol=0, atol=1e-10)  # as test_compiled's bound
