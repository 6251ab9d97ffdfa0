"""Symbolic LU solves of a robot's square Jacobian with a pivot order fixed when the expression is built.

A compiled expression cannot branch, so partial pivoting (choosing each
pivot by the values at hand) would cost a selection over every remaining
row; CasADi's symbolic ``solve`` takes a Gram-Schmidt QR instead, about
twice the operations of this LU with its checks (328 CasADi instructions against 603 for a 6 x 6
solve; ``tests/test_static_lu.py`` counts them).
Here the pivots are chosen once per robot (:func:`pivot_order`): the rows
are weighed by fixed powers of two that bring each row's typical largest
entry to about 1 (the Jacobian mixes mm and rad), and greedy complete
pivoting over the weighed Jacobians at seeded random joint values takes,
step by step, the (row, column) whose pivot, relative to the largest entry
of its column among the rows left, has the largest 10 % quantile over the
samples. :func:`lu_solve` eliminates in that order and returns, beside the
solution, whether every pivot passed two checks at the values at hand:

* larger than :data:`THRESHOLD` times the largest weighed entry of its column
  among the rows left (every multiplier of the weighed rows below
  ``1 / THRESHOLD``);
* the last pivot, its column's only entry left, larger than :data:`SINGULAR`
  times the largest entry of its own row of ``A``.

These only throw out garbage (a zero or vanishing pivot, inf or NaN): with a
threshold this loose the growth of the elimination is not bounded in any
useful sense, and a near-singular ``A`` whose cancellation falls on an
earlier pivot passes them. The accuracy of what the callers use rests on
their own checks afterwards: the optimisation-type paths accept an answer
only on the pose error it reaches (and the condition of the descent),
Newton-Raphson's checks each step's residual ``J dq - dx`` and its
condition number. Where any check fails, the real-time path and the compiled
inverse hand the pose to the batched engine, which pivots as it goes, so an
order that does not suit a pose costs time, not accuracy. The threshold is
loose so that it costs no poses the later checks would accept: at 1e-6 every
pose of the calibration area passes (``tests/test_static_lu.py``).
"""

from __future__ import annotations

from typing import NamedTuple

import casadi as ca
import numpy as np

from ..identify.identifiability import PRISMATIC_SPAN_MM

#: A pivot at most this fraction of the largest weighed entry of its column (rows left) fails the solve (see the
#: module's notes for why it is loose).
THRESHOLD = 1e-6
#: A last pivot at most this fraction of the largest entry of its row of ``A`` fails the solve (near-singular).
SINGULAR = 1e-10
#: Joint samples and the seed of :func:`pivot_order` (fixed: the same robot, the same order, the same bytes).
SAMPLES, SEED = 64, 20240601


class StaticPivots(NamedTuple):
    """A robot's elimination plan: ``order`` six ``(row, column)`` pairs, ``row_weights`` (6,) powers of two."""

    order: tuple
    row_weights: tuple


def _samples(robot, count, seed):
    """``(count, n)`` joint values (rad, mm) within the robot's limits; where a limit is infinite, half a turn
    (revolute) or half of :data:`~invcal.identify.identifiability.PRISMATIC_SPAN_MM` (prismatic) from 0."""
    half = np.where(robot.prismatic, PRISMATIC_SPAN_MM / 2, np.pi)
    lower = np.where(np.isfinite(robot.lower), robot.lower, -half)
    upper = np.where(np.isfinite(robot.upper), robot.upper, half)
    return np.random.default_rng(seed).uniform(lower, upper, (count, robot.n))


def pivot_order(robot) -> StaticPivots:
    """The elimination plan for the robot's ``(6, 6)`` geometric Jacobian (see the module's notes).

    Parameters
    ----------
    robot : DHRobot or SerialChain
        Six joints (its ``fk_jacobian`` gives the Jacobians at :data:`SAMPLES` joint values, drawn with
        :data:`SEED` within its limits).

    Returns
    -------
    StaticPivots
        Every row and column once in ``order``.
    """
    if robot.n != 6:
        raise ValueError(f"the static LU solves a square 6 x 6 Jacobian; the robot has {robot.n} joints")
    _, J = robot.fk_jacobian(_samples(robot, SAMPLES, SEED))
    J = np.array(J, dtype=float)
    typical = np.median(np.abs(J).max(axis=2), axis=0)  # (6,) each row's typical largest entry
    if np.any(typical == 0):
        raise ValueError(f"{getattr(robot, 'name', 'the robot')}: Jacobian rows {np.flatnonzero(typical == 0).tolist()} "
                         f"are zero at most of {SAMPLES} joint samples within its limits: a robot that cannot "
                         "move its end in every direction has no square inverse")
    weights = 2.0 ** -np.round(np.log2(typical))
    J = J * weights[:, None]
    rows, cols, order = list(range(6)), list(range(6)), []
    for _ in range(6):
        best = None
        for c in cols:
            column = np.abs(J[:, rows, c]).max(axis=1)
            for r in rows:
                ratio = np.divide(np.abs(J[:, r, c]), column, out=np.zeros(len(J)), where=column > 0)
                score = float(np.quantile(ratio, 0.1))
                if best is None or score > best[0]:
                    best = (score, r, c)
        _, r, c = best
        order.append((r, c))
        others = [x for x in rows if x != r]
        pivot = J[:, r, c]
        factor = np.divide(J[:, others, c], pivot[:, None], out=np.zeros((len(J), len(others))),
                           where=pivot[:, None] != 0)
        J[:, others, :] -= factor[:, :, None] * J[:, r, None, :]
        rows.remove(r)
        cols.remove(c)
    return StaticPivots(tuple(order), tuple(float(w) for w in weights))


def lu_solve(A, b, pivots: StaticPivots):
    """``(x, ok)``: the solution of ``A x = b`` by elimination in ``pivots.order`` (SX), and 1 where every pivot passed.

    Parameters
    ----------
    A : casadi SX, (n, n)
    b : casadi SX, (n, m)
        One right-hand side per column (the identity: the inverse).
    pivots : StaticPivots
        :func:`pivot_order`'s plan: the ``k``-th pivot is ``A[r, c]`` after ``k`` eliminations.

    Returns
    -------
    x : casadi SX, (n, m)
    ok : casadi SX
        1 where every pivot passed, else 0 (``x`` is then not to be used; it may hold inf or NaN).
    """
    order, weights = pivots.order, pivots.row_weights
    n = A.shape[0]
    if sorted(r for r, _ in order) != list(range(n)) or sorted(c for _, c in order) != list(range(n)) \
            or len(weights) != n:
        raise ValueError(f"order must use every row and column of the {n} x {n} matrix once, and weigh each "
                         f"row, got {order} and {weights}")
    M = [[A[i, j] for j in range(n)] for i in range(n)]
    rhs = [b[i, :] for i in range(n)]
    done, used, inverse, ok = [], [], {}, 1
    for k, (r, c) in enumerate(order):
        pivot = M[r][c]
        left = [i for i in range(n) if i not in done]
        if k < n - 1:
            column = ca.mmax(ca.vertcat(*[weights[i] * ca.fabs(M[i][c]) for i in left]))
            ok = ok * (weights[r] * ca.fabs(pivot) > THRESHOLD * column)  # a zero column fails too
        else:  # the last is its column's only entry left: checked against its row of A instead
            row = ca.mmax(ca.fabs(ca.vertcat(*[A[r, j] for j in range(n)])))
            ok = ok * (ca.fabs(pivot) > SINGULAR * row)
        inverse[r] = 1 / pivot
        free = [j for j in range(n) if j not in used and j != c]
        for i in left:
            if i == r:
                continue
            f = M[i][c] * inverse[r]
            for j in free:
                M[i][j] = M[i][j] - f * M[r][j]
            rhs[i] = rhs[i] - f * rhs[r]
        done.append(r)
        used.append(c)
    x = [None] * n
    for k in reversed(range(n)):
        r, c = order[k]
        s = rhs[r]
        for _, c2 in order[k + 1:]:
            s = s - M[r][c2] * x[c2]
        x[c] = s * inverse[r]
    return ca.vertcat(*x), ok
