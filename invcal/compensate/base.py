"""The compensator interface: desired poses and nominal joint values in, corrected joint values out.

Every compensator takes desired flange poses ``T_desired`` ``(..., 4, 4)``
(mm, base frame) and the controller's nominal joint values ``q0`` ``(..., n)``
(rad, from the nominal inverse kinematics) and returns a
:class:`CompensationResult`: ``q = q0 + dq`` with, per point, ``success``,
``status`` and ``iterations``. A point that fails keeps ``q = q0``; its
computed ``dq`` (possibly huge or NaN) is kept for inspection.

Status values:

``"ok"``
    a fixed procedure (one Newton-Raphson or Hopfield iteration, a network
    evaluation) ran to completion;
``"converged"``
    an iterative solver met its tolerance;
``"near_singular"``, ``"correction_too_large"``, ``"max_iterations"``,
``"not_finite"``, ``"ipopt:<status>"``
    failures; ``success`` is false.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SUCCESS_STATUSES = ("ok", "converged")

#: Every status a compensated row can carry, and what it means for the row's joint values.
STATUS_MEANINGS = {
    "ok": "compensated: a fixed procedure (Newton-Raphson or Hopfield iterations, a network) ran to completion",
    "converged": "compensated: the solver met its tolerance",
    "near_singular": "not compensated (nominal joints kept): the Jacobian is near-singular there (a wrist "
                     "singularity), so the correction is undetermined",
    "correction_too_large": "not compensated (nominal joints kept): the correction exceeds the method's limit "
                            "(0.25 rad), beyond what a calibration correction can be",
    "max_iterations": "not compensated (nominal joints kept): the solver did not meet its tolerance (an "
                      "unreachable target, or too far from the nominal joints)",
    "not_finite": "not compensated (nominal joints kept): the correction or the input is not finite",
    "ipopt:<status>": "not compensated (nominal joints kept): IPOPT did not return Solve_Succeeded",
    "not_reached": "not compensated (nominal joints kept): IPOPT stopped at a stationary point short of the "
                   "target (an unreachable pose)",
    "not_improved": "not compensated (nominal joints kept): the identified model predicts the correction to miss "
                    "the target by more than the nominal joints do (a method far outside where it holds)",
    "no_nominal_solution": "not compensated (joints left empty): the target is out of reach of the nominal "
                           "inverse kinematics in the chosen --config, within the joint limits",
}


@dataclass
class CompensationResult:
    """Corrected joint values and how they were obtained.

    Attributes
    ----------
    method : str
    q : ndarray, shape (..., n)
        Corrected joint values (rad); equal to ``q0`` where ``success`` is false.
    dq : ndarray, shape (..., n)
        The correction computed (rad), also where it was rejected.
    success : ndarray of bool, shape (...)
    status : ndarray of str, shape (...)
    iterations : ndarray of int, shape (...)
    residual : ndarray, shape (..., 6)
        The pose error the method predicts after compensation, by its own
        model (mm, rad); NaN where it has no model of the pose.
    """

    method: str
    q: np.ndarray
    dq: np.ndarray
    success: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray

    @classmethod
    def build(cls, method, q0, dq, status, iterations, residual=None):
        """Assemble a result; ``q`` is ``q0 + dq`` where the status is a success, else ``q0``."""
        q0 = np.asarray(q0, dtype=float)
        dq = np.asarray(dq, dtype=float)
        status = np.asarray(status, dtype="<U40")
        success = np.isin(status, SUCCESS_STATUSES) & np.all(np.isfinite(dq), axis=-1)
        status = np.where(np.isin(status, SUCCESS_STATUSES) & ~success, "not_finite", status)
        q = np.where(success[..., None], q0 + np.nan_to_num(dq), q0)
        if residual is None:
            residual = np.full(q0.shape[:-1] + (6,), np.nan)
        return cls(method, q, dq, success, status, np.broadcast_to(np.asarray(iterations, int), success.shape).copy(),
                   np.asarray(residual, dtype=float))

    def __len__(self):
        return self.q.shape[0] if self.q.ndim > 1 else 1

    def counts(self) -> dict:
        """Number of points per status."""
        values, counts = np.unique(self.status, return_counts=True)
        return {str(v): int(c) for v, c in zip(values, counts)}


def check_inputs(T_desired, q0, n):
    """Validate and broadcast ``T_desired (..., 4, 4)`` and ``q0 (..., n)``."""
    T = np.asarray(T_desired, dtype=float)
    q0 = np.asarray(q0, dtype=float)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"T_desired must have shape (..., 4, 4), got {T.shape}")
    if q0.shape[-1:] != (n,):
        raise ValueError(f"q0 must have shape (..., {n}), got {q0.shape}")
    batch = np.broadcast_shapes(T.shape[:-2], q0.shape[:-1])
    return np.broadcast_to(T, batch + (4, 4)), np.broadcast_to(q0, batch + (n,))


class Compensator:
    """Base class: ``compensate(T_desired, q0) -> CompensationResult``.

    Compensators that learn follow scikit-learn's contract: ``__init__``
    stores hyper-parameters, ``fit`` learns and returns ``self``, learned
    attributes end in ``_``.
    """

    name = "compensator"

    def compensate(self, T_desired, q0) -> CompensationResult:  # pragma: no cover - interface
        raise NotImplementedError
