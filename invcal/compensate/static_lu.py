"""Symbolic LU solves of a robot's square Jacobian with a pivot order fixed when the expression is built.

A compiled expression cannot branch, so partial pivoting (choosing each
pivot by the values at hand) would cost a selection over every remaining
row; CasADi's symbolic ``solve`` takes a Gram-Schmidt QR instead, about
twice the operations of an LU. Here the pivots are chosen once per robot
(:func:`pivot_order`): greedy complete pivoting over the robot's geometric
Jacobians at seeded random joint values, each step taking the (row,
column) whose pivot, relative to the largest entry of its row, has the
largest 10 % quantile over the samples. :func:`lu_solve` eliminates in that
order and returns, beside the solution, whether every pivot was at least
:data:`RELATIVE_PIVOT` times the largest entry of its row at the values at
hand: where one was not, the caller treats the step as failed (the
real-time path and the compiled inverse then hand the pose to the batched
engine, which pivots as it goes), so a pivot order that does not suit a
pose costs time, never accuracy: their answers are accepted on the pose
error they reach, not on the solve's.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

#: A pivot below this fraction of the largest entry of its row (at the values at hand) fails the solve.
RELATIVE_PIVOT = 1e-8
#: Joint samples and the seed of :func:`pivot_order` (fixed: the same robot, the same order, the same bytes).
SAMPLES, SEED = 64, 20240601
#: Where a joint has no finite limit: revolute joints sampled over a turn (rad), prismatic ones over this (mm).
PRISMATIC_SPAN_MM = 500.0


def _samples(robot, count, seed):
    """``(count, n)`` joint values (rad, mm) within the robot's limits (or the spans above where infinite)."""
    n = robot.n
    prismatic = np.asarray(getattr(robot, "prismatic", np.zeros(n, bool)), dtype=bool)
    span = np.where(prismatic, PRISMATIC_SPAN_MM, np.pi)
    lower = np.asarray(getattr(robot, "lower", np.full(n, -np.inf)), dtype=float)
    upper = np.asarray(getattr(robot, "upper", np.full(n, np.inf)), dtype=float)
    lower = np.where(np.isfinite(lower), lower, -span)
    upper = np.where(np.isfinite(upper), upper, span)
    return np.random.default_rng(seed).uniform(lower, upper, (count, n))


def pivot_order(robot, samples=SAMPLES, seed=SEED):
    """The elimination order for the robot's ``(6, 6)`` geometric Jacobian: six ``(row, column)`` pairs.

    Parameters
    ----------
    robot : DHRobot or SerialChain
        Six joints (its ``fk_jacobian`` gives the Jacobians).
    samples : int
        Joint values drawn (seeded) within the robot's limits.

    Returns
    -------
    list of (int, int)
        Greedy complete pivoting on the samples (see the module's notes); every row and column once.
    """
    if robot.n != 6:
        raise ValueError(f"the static LU solves a square 6 x 6 Jacobian; the robot has {robot.n} joints")
    _, J = robot.fk_jacobian(_samples(robot, samples, seed))
    J = np.array(J, dtype=float)
    rows, cols, order = list(range(6)), list(range(6)), []
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(6):
            best = None
            for r in rows:
                scale = np.abs(J[:, r, :]).max(axis=1)
                for c in cols:
                    score = np.nan_to_num(np.quantile(np.abs(J[:, r, c]) / scale, 0.1))
                    if best is None or score > best[0]:
                        best = (score, r, c)
            _, r, c = best
            order.append((r, c))
            others = [x for x in rows if x != r]
            factor = np.nan_to_num(J[:, others, c] / J[:, r, c][:, None])
            J[:, others, :] -= factor[:, :, None] * J[:, r, None, :]
            rows.remove(r)
            cols.remove(c)
    return order


def lu_solve(A, b, order, rel_pivot=RELATIVE_PIVOT):
    """``(x, ok)``: the solution of ``A x = b`` by elimination in ``order`` (SX), and 1 where every pivot passed.

    Parameters
    ----------
    A : casadi SX, (n, n)
    b : casadi SX, (n, m)
        One right-hand side per column (the identity: the inverse).
    order : list of (int, int)
        :func:`pivot_order`'s pairs: the ``k``-th pivot is ``A[r, c]`` after ``k`` eliminations.
    rel_pivot : float
        A pivot must be larger in magnitude than ``rel_pivot`` times the largest entry of its row (after the
        eliminations before it).

    Returns
    -------
    x : casadi SX, (n, m)
    ok : casadi SX
        1 where every pivot passed, else 0 (``x`` is then not to be used; it may hold inf or NaN).
    """
    n = A.shape[0]
    if sorted(r for r, _ in order) != list(range(n)) or sorted(c for _, c in order) != list(range(n)):
        raise ValueError(f"order must use every row and column of the {n} x {n} matrix once, got {order}")
    M = [[A[i, j] for j in range(n)] for i in range(n)]
    rhs = [b[i, :] for i in range(n)]
    done, inverse, ok = [], {}, 1
    for r, c in order:
        free = [j for j, _ in enumerate(M[r]) if j not in [cc for _, cc in order[:len(done)]]]
        scale = ca.mmax(ca.fabs(ca.vertcat(*[M[r][j] for j in free])))
        ok = ok * (ca.fabs(M[r][c]) > rel_pivot * scale)
        inverse[r] = 1 / M[r][c]
        for i in range(n):
            if i == r or i in done:
                continue
            f = M[i][c] * inverse[r]
            for j in free:
                if j != c:
                    M[i][j] = M[i][j] - f * M[r][j]
            rhs[i] = rhs[i] - f * rhs[r]
        done.append(r)
    x = [None] * n
    for k in reversed(range(n)):
        r, c = order[k]
        s = rhs[r]
        for _, c2 in order[k + 1:]:
            s = s - M[r][c2] * x[c2]
        x[c] = s * inverse[r]
    return ca.vertcat(*x), ok
