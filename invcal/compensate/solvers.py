"""Batched Gauss-Newton / Levenberg-Marquardt for per-point inverse kinematics.

Solves, for every point of a batch at once, ::

    min_q  1/2 e(q)^T W e(q),   e(q) = pose_error(T_target, f(q))

with ``f`` a :class:`~invcal.DHRobot`'s forward kinematics and ``W`` the
diagonal pose weight (:class:`invcal.identify.identification.PoseWeights`). Every
iteration is one vectorised forward-kinematics + Jacobian evaluation and one
batched ``n x n`` solve; no Python loop runs over points.

The step is Levenberg's damped Gauss-Newton step
``(J^T W J + λ I) dq = J^T W e``, with ``J`` the geometric Jacobian (the
derivative of ``pose_error`` is ``-J`` up to a factor that tends to the
identity as the error vanishes, so the iteration converges quadratically to
the same solutions). ``λ`` starts at ``damping`` and adapts per point: a step
that does not lower the cost is rejected and ``λ`` multiplied by 10; an
accepted one divides it by 10.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.pose import pose_error


@dataclass
class BatchSolution:
    """Per-point outcome of :func:`solve_pose`.

    Attributes
    ----------
    q : ndarray, shape (N, n)
    converged : ndarray of bool, shape (N,)
    iterations : ndarray of int, shape (N,)
    residual : ndarray, shape (N, 6)
        Final pose error (mm, rad).
    """

    q: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray


def solve_pose(robot, T_target, q0, weights_diag=None, tol_mm=1e-9, tol_rad=1e-12, max_iter=50,
               damping=1e-9) -> BatchSolution:
    """Find ``q`` with ``robot.fk(q) = T_target`` for a batch, starting at ``q0``.

    Parameters
    ----------
    robot : DHRobot
    T_target : array_like, shape (N, 4, 4)
    q0 : array_like, shape (N, n)
    weights_diag : array_like, shape (6,), optional
        Diagonal of ``W``; default ``(1, 1, 1, 500², 500², 500²)`` (1/mm²).
    tol_mm, tol_rad : float
        Converged when the position error is below ``tol_mm`` and the
        rotation error below ``tol_rad``.
    max_iter : int
    damping : float
        Initial ``λ``, relative to the largest diagonal entry of ``J^T W J``.
    """
    T_target = np.asarray(T_target, dtype=float)
    q = np.array(q0, dtype=float)
    N, n = q.shape
    w = np.array([1.0, 1.0, 1.0, 2.5e5, 2.5e5, 2.5e5]) if weights_diag is None else np.asarray(weights_diag, float)
    lam = np.full(N, damping)
    iterations = np.zeros(N, dtype=int)
    converged = np.zeros(N, dtype=bool)
    T, J = robot.fk_jacobian(q)
    e = pose_error(T_target, T)
    cost = 0.5 * np.sum(w * e**2, axis=1)
    active = np.ones(N, dtype=bool)
    eye = np.eye(n)
    for _ in range(max_iter):
        done = (np.linalg.norm(e[:, :3], axis=1) < tol_mm) & (np.linalg.norm(e[:, 3:], axis=1) < tol_rad)
        converged |= done & active
        active &= ~done
        if not active.any():
            break
        idx = np.flatnonzero(active)
        Ja, ea = J[idx], e[idx]
        JtW = np.swapaxes(Ja, 1, 2) * w
        H = JtW @ Ja
        g = np.einsum("nij,nj->ni", JtW, ea)
        scale = np.max(np.abs(np.diagonal(H, axis1=1, axis2=2)), axis=1)
        A = H + (lam[idx] * scale)[:, None, None] * eye
        step = np.linalg.solve(A, g[..., None])[..., 0]
        q_try = q[idx] + step
        T_try, J_try = robot.fk_jacobian(q_try)
        e_try = pose_error(T_target[idx], T_try)
        cost_try = 0.5 * np.sum(w * e_try**2, axis=1)
        better = np.isfinite(cost_try) & (cost_try <= cost[idx])
        take = idx[better]
        q[take], T[take], J[take], e[take], cost[take] = q_try[better], T_try[better], J_try[better], \
            e_try[better], cost_try[better]
        lam[take] = np.maximum(lam[take] / 10.0, 1e-15)
        lam[idx[~better]] *= 10.0
        iterations[idx] += 1
        # a rejected step with damping this large cannot move any more: stop that point
        active[idx[~better & (lam[idx] > 1e12)]] = False
    # the last step is checked too
    done = (np.linalg.norm(e[:, :3], axis=1) < tol_mm) & (np.linalg.norm(e[:, 3:], axis=1) < tol_rad)
    converged |= done
    return BatchSolution(q, converged, iterations, e)
