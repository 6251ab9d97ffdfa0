"""Newton-Raphson compensation (the paper's eq. 4): ``dq = J^-1 dx``, iterated.

Iteration ``k``::

    dx_k = pose_error(T_desired, f_identified(q_k))
    q_{k+1} = q_k + J(q_k)^-1 dx_k

with ``J`` the Jacobian of the controller's nominal model (``jacobian=
"nominal"``, as in the paper) or of the identified one. Near a singularity
``J^-1`` amplifies the error without bound; every point is checked before
its step is taken, and reported instead of silently returning garbage:

* ``near_singular``: 1-norm condition number ``|A|_1 |A^-1|_1`` of the
  scaled Jacobian ``A = diag(1, 1, 1, L, L, L) J`` (mm/rad) above
  ``cond_limit`` (default 1e3: for the Puma's wrist, ``|q5|`` below about
  0.5° at the calibration area's centre). The 1-norm condition number is within a factor ``n`` of the
  2-norm one and comes with the inverse the step needs (LAPACK's ``dgecon``
  estimates the same quantity);
* ``correction_too_large``: a joint correction above ``max_correction_rad``
  (default 0.25 rad, ~14°; in the paper's calibration area the largest
  Newton-Raphson correction of the Table 2 errors is about 0.07 rad, on
  joint 6, for errors of a few mm and a few degrees), or, on a prismatic
  joint, above ``max_correction_mm`` (default 25 mm,
  :data:`~invcal.compensate.base.MAX_CORRECTION_MM`).

**Any serial chain** (:class:`~invcal.model.chain.SerialChain`). With ``W``
the joint metric (:func:`~invcal.compensate.base.joint_metric`: 1 per rad,
``1 / joint_mm_per_rad`` per mm of a prismatic joint) the step is ::

    dq = W^-1 (D J W^-1)^+ D dx,   D = diag(1, 1, 1, L, L, L)

For six joints ``(D J W^-1)^+`` is the inverse and ``dq = J^-1 dx``
whatever ``W``; the condition number is that of the scaled matrix
``A = D J W^-1`` (columns of prismatic joints, mm/mm, times
``joint_mm_per_rad``: a lift compared with a revolute joint 500 mm from the
end point). For **more than six joints** (a redundant chain) ``J dq = dx``
has many solutions and the step is the least-norm one, the smallest
``|W dq|`` (a prismatic mm counting as 1/500 rad); for fewer than six, the
least-squares step. ``A^+`` comes from the SVD and the 1-norm condition
number is ``|A|_1 |A^+|_1`` (the same formula: ``A^+ = A^-1`` when
square), infinite when a singular value is exactly zero.
"""

from __future__ import annotations

import numpy as np

from ..model.pose import pose_error
from .base import (
    JOINT_MM_PER_RAD,
    MAX_CORRECTION_MM,
    MAX_CORRECTION_RAD,
    CompensationResult,
    Compensator,
    check_inputs,
    correction_limits,
    joint_metric,
    too_large,
)


class NewtonRaphson(Compensator):
    """Newton-Raphson inverse compensation.

    Parameters
    ----------
    nominal, identified : DHRobot or SerialChain
        The controller's model and the identified ("actual control") model.
    iterations : int
        Number of Newton-Raphson iterations (the paper: one; at least two to converge).
    jacobian : {"nominal", "identified"}
    cond_limit : float
    max_correction_rad : float
    balance_mm_per_rad : float
        ``L`` of the condition-number scaling.
    max_correction_mm : float
        The bound of a prismatic joint's correction (mm).
    joint_mm_per_rad : float
        The joint metric ``W`` (see the module): mm of a prismatic joint per rad.
    """

    name = "newton_raphson"

    def __init__(self, nominal, identified, iterations=1, jacobian="nominal", cond_limit=1e3,
                 max_correction_rad=MAX_CORRECTION_RAD, balance_mm_per_rad=500.0, max_correction_mm=MAX_CORRECTION_MM,
                 joint_mm_per_rad=JOINT_MM_PER_RAD):
        self.nominal = nominal
        self.identified = identified
        self.iterations = iterations
        self.jacobian = jacobian
        self.cond_limit = cond_limit
        self.max_correction_rad = max_correction_rad
        self.balance_mm_per_rad = balance_mm_per_rad
        self.max_correction_mm = max_correction_mm
        self.joint_mm_per_rad = joint_mm_per_rad

    def compensate(self, T_desired, q0) -> CompensationResult:
        T_desired, q0 = check_inputs(T_desired, q0, self.nominal.n)
        batch = q0.shape[:-1]
        n = self.nominal.n
        Td = T_desired.reshape(-1, 4, 4)
        q = q0.reshape(-1, n).copy()
        status = np.full(q.shape[0], "ok", dtype="<U40")
        done = np.zeros(q.shape[0], dtype=int)
        jac_model = self.nominal if self.jacobian == "nominal" else self.identified
        scale = np.array([1.0, 1.0, 1.0] + [self.balance_mm_per_rad] * 3)
        w = joint_metric(jac_model, self.joint_mm_per_rad)
        for _ in range(self.iterations):
            live = status == "ok"
            if not live.any():
                break
            J = jac_model.jacobian(q[live])
            dx = pose_error(Td[live], self.identified.fk(q[live]))
            Js = J * scale[:, None] / w
            Js_inv = _inverse_each(Js) if n == 6 else pseudo_inverse_each(Js)
            cond = condition_number_1(Js, Js_inv)
            ok = cond <= self.cond_limit
            # J^-1 dx = W^-1 (D J W^-1)^-1 D dx (the least-norm / least-squares step for n != 6); also where
            # flagged: the step N-R would take, kept for inspection
            step = np.einsum("nij,nj->ni", Js_inv, dx * scale) / w
            idx = np.flatnonzero(live)
            q[idx] = q[idx] + step
            done[idx] += 1
            status[idx[~ok]] = "near_singular"
        dq = q - q0.reshape(-1, n)
        too_big = (status == "ok") & too_large(dq, correction_limits(self.identified, self.max_correction_rad,
                                                                     self.max_correction_mm))
        status[too_big] = "correction_too_large"
        residual = pose_error(Td, self.identified.fk(q))
        return CompensationResult.build(self.name, q0, dq.reshape(batch + (n,)), status.reshape(batch),
                                        done.reshape(batch), residual.reshape(batch + (6,)))


def condition_number_1(A, A_inv):
    """1-norm condition numbers ``|A|_1 |A^-1|_1`` of a batch ``(N, m, n)`` (``A_inv`` ``(N, n, m)``, the inverse or
    the pseudo-inverse); inf where ``A_inv`` is NaN."""
    cond = np.abs(A).sum(axis=-2).max(axis=-1) * np.abs(A_inv).sum(axis=-2).max(axis=-1)
    return np.where(np.isnan(cond), np.inf, cond)


def _inverse_each(A):
    """``A^-1`` for a batch ``(N, n, n)``; NaN matrices where ``A`` is exactly singular."""
    try:
        return np.linalg.inv(A)
    except np.linalg.LinAlgError:
        out = np.full(A.shape, np.nan)
        for k in range(A.shape[0]):
            try:
                out[k] = np.linalg.inv(A[k])
            except np.linalg.LinAlgError:
                pass
        return out


def pseudo_inverse_each(A):
    """Moore-Penrose ``A^+`` ``(N, n, m)`` of a batch ``(N, m, n)`` by the SVD, without cutting small singular
    values (the condition number is to show them); NaN matrices where a singular value is exactly zero or
    ``A`` is not finite."""
    A = np.asarray(A, dtype=float)
    out = np.full(A.shape[:-2] + (A.shape[-1], A.shape[-2]), np.nan)
    finite = np.all(np.isfinite(A), axis=(-2, -1))
    if finite.any():
        U, s, Vt = np.linalg.svd(A[finite], full_matrices=False)
        with np.errstate(divide="ignore"):
            inv = np.where(s > 0, 1.0 / s, np.nan)
        out[finite] = np.swapaxes(Vt, -1, -2) @ (inv[..., :, None] * np.swapaxes(U, -1, -2))
    return out
