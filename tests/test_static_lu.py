"""The symbolic LU with a fixed pivot order (:mod:`invcal.compensate.static_lu`) against numpy's LAPACK solve.

Tolerances: a backward-stable solve of ``A x = b`` is accurate to about
``cond(A) ε |x|``; the matrices here are the robots' geometric Jacobians
(kept where the condition number of the scaled matrix is below 1e5, so
``cond ε`` < 2.2e-11) and random ones with dominant fixed pivots, so 1e-9
relative to ``|x|`` leaves a factor of 45 above ``cond ε`` and still fails an
elimination that is wrong in any term (measured: at most 5.5e-13).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from conftest import area_targets

from invcal.compensate import static_lu
from invcal.compensate.static_lu import StaticPivots, lu_solve, pivot_order
from invcal.model.puma560 import puma560, puma560_actual
from invcal.model.urdf_import import chain_from_urdf

URDF = Path(__file__).parent / "data" / "lift_arm.urdf"


def solver(n, order, m=1, weights=None):
    A, b = ca.SX.sym("A", n, n), ca.SX.sym("b", n, m)
    plan = order if isinstance(order, StaticPivots) else StaticPivots(order, weights or (1.0,) * n)
    x, ok = lu_solve(A, b, plan)
    return ca.Function("lu", [A, b], [x, ok])


def lift5():
    """Six joints of the lift arm: a prismatic lift (mm) and five revolute joints with non-z axes."""
    return chain_from_urdf(URDF, tip_link="link5")


@pytest.mark.parametrize("robot", [puma560(), puma560_actual(), lift5()], ids=["puma", "puma_actual", "lift+5"])
def test_the_plan_is_a_permutation_with_power_of_two_weights_the_same_in_a_new_process(robot):
    plan = pivot_order(robot)
    order = plan.order
    assert sorted(r for r, _ in order) == list(range(6)) and sorted(c for _, c in order) == list(range(6))
    assert all(w > 0 and np.log2(w) == np.round(np.log2(w)) for w in plan.row_weights)
    # mm rows weighed down against rad rows: each row's typical largest entry brought near 1
    assert max(plan.row_weights[:3]) < 0.1 and min(plan.row_weights[3:]) == 1.0
    name = {"puma560": "puma560()", "puma560_actual": "puma560_actual()"}.get(robot.name, "lift5()")
    code = (f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); from test_static_lu import *; "
            f"print(repr(tuple(pivot_order({name}))))")
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert other.strip() == repr(tuple(plan))  # seeded: the same plan in another process


@pytest.mark.parametrize("robot", [puma560_actual(), lift5()], ids=["puma_actual", "lift+5"])
def test_the_solve_of_the_robots_jacobians_equals_lapacks(robot, rng):
    f = solver(6, pivot_order(robot))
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
        order = [(int(r), int(c)) for r, c in zip(rng.permutation(5), rng.permutation(5))]
        A = rng.normal(size=(5, 5))
        A[tuple(zip(*order))] += 8.0  # every fixed pivot dominant: the order is good for this matrix
        x, ok = solver(5, order, m=5)(A, np.eye(5))
        assert float(ok) == 1.0
        np.testing.assert_allclose(np.asarray(x), np.linalg.inv(A), rtol=0, atol=1e-12)


def test_a_pivot_below_the_threshold_or_near_singular_fails_the_solve():
    order = [(k, k) for k in range(3)]
    f = solver(3, order)
    t = static_lu.THRESHOLD
    A = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # LAPACK solves it (it pivots)
    assert float(f(A, np.ones(3))[1]) == 0.0
    A[0, 0] = 0.9 * t  # below the threshold times its column's largest entry (1.0): fails
    assert float(f(A, np.ones(3))[1]) == 0.0
    A[0, 0] = 1.1 * t  # above: passes, and gives LAPACK's solution (multipliers below 1 / t)
    x, ok = f(A, np.ones(3))
    assert float(ok) == 1.0
    np.testing.assert_allclose(np.asarray(x).ravel(), np.linalg.solve(A, np.ones(3)), rtol=1e-9)
    # the threshold is on weighed rows: row 0 weighed by 4 passes at half the threshold
    A[0, 0] = 0.5 * t
    assert float(f(A, np.ones(3))[1]) == 0.0
    assert float(solver(3, order, weights=(4.0, 1.0, 1.0))(A, np.ones(3))[1]) == 1.0
    # near-singular: the last pivot (trivially its column's largest) against its row of A
    S = np.array([[4.0, 2.0, 3.0], [2.0, 5.0, 0.5], [3.0, 3.0, 3.0]])
    S[2, 2] = 3.0 + (S[2, :2] @ np.linalg.solve(S[:2, :2], S[:2, 2]) - 3.0) + 1e-12  # last pivot 1e-12
    assert float(f(S, np.ones(3))[1]) == 0.0
    S[2, 2] += 1e-6  # last pivot about 1e-6: passes
    assert float(f(S, np.ones(3))[1]) == 1.0


def test_an_order_that_misses_a_row_is_refused():
    with pytest.raises(ValueError, match="every row and column"):
        solver(3, [(0, 0), (1, 1), (1, 2)])
    with pytest.raises(ValueError, match="every row and column"):
        solver(3, [(0, 0), (1, 1), (2, 2)], weights=(1.0, 1.0))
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


def test_the_lu_takes_half_the_operations_of_casadis_symbolic_solve():
    """The claim of the module's notes, counted: CasADi's instructions for one 6 x 6 solve."""
    A, b = ca.SX.sym("A", 6, 6), ca.SX.sym("b", 6)
    qr = ca.Function("qr", [A, b], [ca.solve(A, b)]).n_instructions()
    x, ok = lu_solve(A, b, pivot_order(puma560_actual()))
    lu = ca.Function("lu", [A, b], [x, ok]).n_instructions()  # with its checks
    assert lu < 0.6 * qr, (lu, qr)  # measured 328 against 603
