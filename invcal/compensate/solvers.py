"""Batched Gauss-Newton / Levenberg-Marquardt for per-point inverse kinematics.

Solves, for every point of a batch at once, ::

    min_q  1/2 e(q)^T W e(q),   e(q) = pose_error(T_target, f(q))

with ``f`` a :class:`~invcal.DHRobot`'s or :class:`~invcal.model.chain.SerialChain`'s forward kinematics and ``W`` the
diagonal pose weight (:class:`invcal.identify.identification.PoseWeights`, or
any non-negative diagonal: zero rotation weights make it position-only). Every
iteration is one vectorised forward-kinematics + Jacobian evaluation and one
batched ``n x n`` solve; no Python loop runs over points.

The step is Levenberg's damped Gauss-Newton step
``(E^T W E + λ s N²) dq = -E^T W e`` with ``E = ∂e/∂q`` the exact derivative
of the residual (:func:`pose_error_jacobian`) and ``N`` the joint metric
(:func:`~invcal.compensate.base.joint_metric`: the identity for revolute
joints, ``1 / joint_mm_per_rad`` for the mm of a prismatic one, so that the
damping, like every comparison of joints, counts a prismatic joint's mm as
1/500 rad; ``N = I`` on the Puma 560)::

    ∂e/∂q = -[ J_v ; Jr⁻¹(r) J_ω ],   r = e[3:6] = log(R_target R(q)^T)

``J_v, J_ω`` the rows of the geometric Jacobian and ``Jr⁻¹`` the inverse
right Jacobian of SO(3) (:func:`so3_right_jacobian_inverse`). ``λ`` starts at
``damping`` (``s`` the largest diagonal entry of ``E^T W E``) and adapts per
point: a step that does not lower the cost is rejected and ``λ`` multiplied
by 10; an accepted one divides it by 10, down to ``1e-15``.

**Redundant robots** (more than six joints): ``E^T W E`` has rank 6 at most,
so the undamped system is singular and only the damping fixes the step's
component in the null space of ``E``. As ``λ -> 0`` the damped step tends to
the least-norm Gauss-Newton step (smallest ``|N dq|``); there ``λ`` is not
lowered below ``damping`` (default 1e-9), so the system's condition number
stays below about ``1 / damping`` and the null-space component of the step
is computed to ``~1e-7`` of it rather than left to rounding. The joints
then move from ``q0`` by (nearly) the least-norm correction. Six joints or
fewer keep the floor of ``1e-15`` (the Puma's results unchanged).

(Stepping with ``J`` in place of ``-E`` gives the same iterates to first
order in ``r``, so it converges to the same roots of a reachable full pose.
Because ``Jr⁻¹(r)^T r = r``, with equal rotation weights its gradient is even
exact; with unequal rotation weights it is not, and that iteration stops
where ``J^T W e = 0``, away from the minimiser of an unreachable target.)

A point has converged when its error meets the tolerances on the weighted
components: the length of the position error over the axes with non-zero
weight below ``tol_mm``, that of the rotation vector over its weighted axes
below ``tol_rad`` (position-only targets are judged on position alone).
A point that cannot meet them (an unreachable target) is reported not
converged, with its residual, at the least cost the iteration found.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.pose import pose_error
from .base import JOINT_MM_PER_RAD, joint_metric

#: The default diagonal of ``W`` (1/mm², position then rotation): a milliradian weighs as half a millimetre.
WEIGHTS = (1.0, 1.0, 1.0, 2.5e5, 2.5e5, 2.5e5)

#: Below this rotation angle (rad) the coefficient of ``[r]²`` in ``Jr⁻¹(r)`` is taken from its series.
SMALL_ANGLE_RAD = 1e-2


@dataclass
class BatchSolution:
    """Per-point outcome of :func:`solve_pose`.

    Attributes
    ----------
    q : ndarray, shape (N, n)
    converged : ndarray of bool, shape (N,)
        The final error meets the tolerances (never true otherwise).
    iterations : ndarray of int, shape (N,)
    residual : ndarray, shape (N, 6)
        Final pose error (mm, rad).
    """

    q: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray


def _series_or_closed(t2):
    """``c(θ) = (1 - (θ/2) cot(θ/2)) / θ²`` of ``θ² = t2`` (see :func:`so3_right_jacobian_inverse`)."""
    series = 1.0 / 12.0 + t2 * (1.0 / 720.0 + t2 / 30240.0)
    small = t2 < SMALL_ANGLE_RAD**2
    if np.all(small):  # the common case near convergence: no trigonometry
        return series
    h = 0.5 * np.sqrt(np.where(small, 1.0, t2))
    closed = (1.0 - h * np.cos(h) / np.sin(h)) / np.where(small, 1.0, t2)
    return np.where(small, series, closed)


def so3_right_jacobian_inverse(r) -> np.ndarray:
    """Inverse right Jacobian of SO(3), ``Jr⁻¹(r)`` ``(..., 3, 3)``, of rotation vectors ``r`` ``(..., 3)`` (rad).

    ``log(exp(r) exp(δ)) = r + Jr⁻¹(r) δ + O(δ²)``, and ::

        Jr⁻¹(r) = I + 1/2 [r]× + c(θ) [r]×²  =  (1 - c θ²) I + 1/2 [r]× + c r r^T,
        c(θ) = (1 - (θ/2) cot(θ/2)) / θ² = 1/θ² - (1 + cos θ) / (2 θ sin θ),   θ = |r|

    ``c`` is finite on ``[0, π]`` (``c(π) = 1/π²``); below
    :data:`SMALL_ANGLE_RAD` it is the series ``1/12 + θ²/720 + θ⁴/30240``,
    whose truncation error there (``θ⁶/1209600``) is below 1e-18. (The
    closed form's cancellation error, ~1e-16 in ``c θ²``, stays that small
    in absolute terms, so the switch is continuous to rounding.)
    """
    r = np.asarray(r, dtype=float)
    t2 = np.einsum("...i,...i->...", r, r)
    c = _series_or_closed(t2)
    out = (c[..., None, None] * r[..., :, None]) * r[..., None, :]
    diag = 1.0 - c * t2
    h = 0.5 * r
    out[..., 0, 0] += diag
    out[..., 1, 1] += diag
    out[..., 2, 2] += diag
    out[..., 0, 1] -= h[..., 2]
    out[..., 0, 2] += h[..., 1]
    out[..., 1, 0] += h[..., 2]
    out[..., 1, 2] -= h[..., 0]
    out[..., 2, 0] -= h[..., 1]
    out[..., 2, 1] += h[..., 0]
    return out


def pose_error_jacobian(e, J) -> np.ndarray:
    """Exact ``∂e/∂q`` ``(..., 6, n)`` of ``e(q) = pose_error(T_target, f(q))``.

    Parameters
    ----------
    e : array_like, shape (..., 6)
        The pose error at ``q`` (only its rotation vector ``r = e[..., 3:]`` enters).
    J : array_like, shape (..., 6, n)
        The geometric Jacobian of ``f`` at ``q`` (rows ``v, ω``, world frame).

    Returns
    -------
    ndarray, shape (..., 6, n)
        ``-[J_v ; Jr⁻¹(r) J_ω]``. From ``R(q + dq) = exp([J_ω dq]×) R(q)``:
        ``R_target R(q + dq)^T = exp([r]×) exp(-[J_ω dq]×)``, whose log is
        ``r - Jr⁻¹(r) J_ω dq`` to first order; the position row is ``-J_v``.
    """
    return -_step_matrix(np.asarray(e, dtype=float), np.asarray(J, dtype=float))


def _step_matrix(e, J):
    """``-∂e/∂q = [J_v ; Jr⁻¹(r) J_ω]`` ``(..., 6, n)``, the matrix the Gauss-Newton step uses."""
    M = np.array(np.broadcast_to(J, np.broadcast_shapes(e.shape[:-1], J.shape[:-2]) + J.shape[-2:]))
    M[..., 3:, :] = so3_right_jacobian_inverse(e[..., 3:]) @ J[..., 3:, :]
    return M


def tolerances_met(err, weights_diag, tol_mm, tol_rad) -> np.ndarray:
    """``(N,)`` bool: pose errors ``(N, 6)`` within ``tol_mm`` / ``tol_rad`` on their weighted components.

    A component with zero weight is not part of the objective, so it is not
    judged (a position-only target has no rotation tolerance).
    """
    w = np.asarray(weights_diag, dtype=float)
    pos_axes, rot_axes = w[:3] > 0, w[3:] > 0
    err = np.asarray(err, dtype=float)
    return (np.linalg.norm(err[:, :3][:, pos_axes], axis=1) < tol_mm) & \
        (np.linalg.norm(err[:, 3:][:, rot_axes], axis=1) < tol_rad)


def solve_pose(robot, T_target, q0, weights_diag=None, tol_mm=1e-9, tol_rad=1e-12, max_iter=50,
               damping=1e-9, joint_mm_per_rad=JOINT_MM_PER_RAD) -> BatchSolution:
    """Find ``q`` with ``robot.fk(q) = T_target`` for a batch, starting at ``q0``.

    Parameters
    ----------
    robot : DHRobot or SerialChain
        Any number of joints (revolute in rad, prismatic in mm).
    T_target : array_like, shape (N, 4, 4)
    q0 : array_like, shape (N, n)
    weights_diag : array_like, shape (6,), optional
        Diagonal of ``W``, non-negative, not all zero; default
        :data:`WEIGHTS`, ``(1, 1, 1, 500², 500², 500²)`` (1/mm²). Zero rotation weights make
        the targets position-only.
    tol_mm, tol_rad : float
        Converged when the position error is below ``tol_mm`` and the
        rotation error below ``tol_rad``, each measured over its components
        with non-zero weight (none: always met).
    max_iter : int
    damping : float
        Initial ``λ``, relative to the largest diagonal entry of ``E^T W E``;
        with more than six joints also its floor (module docstring).
    joint_mm_per_rad : float
        The joint metric ``N`` of the damping (module docstring).
    """
    T_target = np.asarray(T_target, dtype=float)
    q = np.array(q0, dtype=float)
    N, n = q.shape
    w = np.array(WEIGHTS) if weights_diag is None else np.asarray(weights_diag, float)
    if w.shape != (6,) or not np.all(np.isfinite(w)) or np.any(w < 0) or not np.any(w > 0):
        raise ValueError(f"weights_diag must be 6 finite non-negative numbers, not all zero; got {w}")

    def met(err):
        return tolerances_met(err, w, tol_mm, tol_rad)

    lam = np.full(N, damping)
    iterations = np.zeros(N, dtype=int)
    converged = np.zeros(N, dtype=bool)
    T, J = robot.fk_jacobian(q)
    e = pose_error(T_target, T)
    cost = 0.5 * np.sum(w * e**2, axis=1)
    active = np.ones(N, dtype=bool)
    metric = joint_metric(robot, joint_mm_per_rad)
    eye = np.diag(metric**2)
    floor = damping if n > 6 else 1e-15
    for _ in range(max_iter):
        done = met(e)
        converged |= done & active
        active &= ~done
        if not active.any():
            break
        idx = np.flatnonzero(active)
        ea = e[idx]
        Ma = _step_matrix(ea, J[idx])
        MtW = np.swapaxes(Ma, 1, 2) * w
        H = MtW @ Ma
        g = np.einsum("nij,nj->ni", MtW, ea)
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
        lam[take] = np.maximum(lam[take] / 10.0, floor)
        lam[idx[~better]] *= 10.0
        iterations[idx] += 1
        # a rejected step with damping this large cannot move any more: stop that point
        active[idx[~better & (lam[idx] > 1e12)]] = False
    # the last step is checked too
    converged |= met(e)
    return BatchSolution(q, converged, iterations, e)
