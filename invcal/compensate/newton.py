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
  joint 6, for errors of a few mm and a few degrees).
"""

from __future__ import annotations

import numpy as np

from ..model.pose import pose_error
from .base import CompensationResult, Compensator, check_inputs


class NewtonRaphson(Compensator):
    """Newton-Raphson inverse compensation.

    Parameters
    ----------
    nominal, identified : DHRobot
        The controller's model and the identified ("actual control") model.
    iterations : int
        Number of Newton-Raphson iterations (the paper: one; at least two to converge).
    jacobian : {"nominal", "identified"}
    cond_limit : float
    max_correction_rad : float
    balance_mm_per_rad : float
        ``L`` of the condition-number scaling.
    """

    name = "newton_raphson"

    def __init__(self, nominal, identified, iterations=1, jacobian="nominal", cond_limit=1e3,
                 max_correction_rad=0.25, balance_mm_per_rad=500.0):
        self.nominal = nominal
        self.identified = identified
        self.iterations = iterations
        self.jacobian = jacobian
        self.cond_limit = cond_limit
        self.max_correction_rad = max_correction_rad
        self.balance_mm_per_rad = balance_mm_per_rad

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
        for _ in range(self.iterations):
            live = status == "ok"
            if not live.any():
                break
            J = jac_model.jacobian(q[live])
            dx = pose_error(Td[live], self.identified.fk(q[live]))
            Js = J * scale[:, None]
            Js_inv = _inverse_each(Js)
            cond = condition_number_1(Js, Js_inv)
            ok = cond <= self.cond_limit
            # J^-1 dx = (D J)^-1 D dx; also where flagged: the step N-R would take, kept for inspection
            step = np.einsum("nij,nj->ni", Js_inv, dx * scale)
            idx = np.flatnonzero(live)
            q[idx] = q[idx] + step
            done[idx] += 1
            status[idx[~ok]] = "near_singular"
        dq = q - q0.reshape(-1, n)
        too_big = (status == "ok") & (np.abs(dq).max(axis=1) > self.max_correction_rad)
        status[too_big] = "correction_too_large"
        residual = pose_error(Td, self.identified.fk(q))
        return CompensationResult.build(self.name, q0, dq.reshape(batch + (n,)), status.reshape(batch),
                                        done.reshape(batch), residual.reshape(batch + (6,)))


def condition_number_1(A, A_inv):
    """1-norm condition numbers ``|A|_1 |A^-1|_1`` of a batch ``(N, n, n)``; inf where ``A_inv`` is NaN."""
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
