"""The compensator interface: desired poses and nominal joint values in, corrected joint values out.

Every compensator takes desired flange poses ``T_desired`` ``(..., 4, 4)``
(mm, base frame) and the controller's nominal joint values ``q0`` ``(..., n)``
(rad, from the nominal inverse kinematics; mm for a prismatic joint of a
:class:`~invcal.model.chain.SerialChain`) and returns a
:class:`CompensationResult`: ``q = q0 + dq`` with, per point, ``success``,
``status`` and ``iterations``. A point that fails keeps ``q = q0``; its
computed ``dq`` (possibly huge or NaN) is kept for inspection.

**Joint units.** A robot's ``joint_units`` say, per joint, ``"rad"``
(revolute) or ``"mm"`` (prismatic); a correction of a prismatic joint is in
mm. Every rule on a correction's size is therefore per unit: the refusal of
corrections above :data:`MAX_CORRECTION_RAD` (revolute) or
:data:`MAX_CORRECTION_MM` (prismatic) (:func:`correction_limits`), and
wherever a method compares joints with one another (a least-norm step of a
redundant robot, a damping or regularisation) it measures a prismatic
joint's mm as ``1 / JOINT_MM_PER_RAD`` rad (:func:`joint_metric`), the same
balance :class:`~invcal.identify.identification.PoseWeights` strikes between
mm and rad of a pose error. For a robot without prismatic joints (the Puma
560) both reduce to the rad rules, unchanged.

**Redundant robots** (more joints than the 6 pose coordinates, e.g. a
7-joint arm on a lift): the Jacobian is ``6 x n`` with ``n > 6``; the
model-based methods take the least-norm correction in the metric above
(Newton-Raphson: the pseudo-inverse step; the Hopfield circuit: its stable
state is the minimum-norm one; Levenberg-Marquardt: damped steps) — see each
module.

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

#: Largest correction of a revolute joint a model-based compensator accepts (rad): ~14°, about 3.5 times the
#: largest Newton-Raphson correction of the paper's Table 2 errors in its calibration area (0.07 rad, joint 6).
MAX_CORRECTION_RAD = 0.25
#: Largest correction of a prismatic joint (mm): an order of magnitude above the few millimetres of geometric
#: error (an offset, a placement) a calibration corrects — and what 0.25 rad is at a 100 mm lever.
MAX_CORRECTION_MM = 25.0
#: How many mm of a prismatic joint weigh as much as 1 rad of a revolute one where joints are compared (a
#: least-norm step, a damping): 500 mm/rad, the default pose balance (1 mrad of orientation as 0.5 mm).
JOINT_MM_PER_RAD = 500.0

#: Every status a compensated row can carry, and what it means for the row's joint values.
STATUS_MEANINGS = {
    "ok": "compensated: a fixed procedure (Newton-Raphson or Hopfield iterations, a network) ran to completion",
    "converged": "compensated: the solver met its tolerance",
    "near_singular": "not compensated (nominal joints kept): the Jacobian is near-singular there (a wrist "
                     "singularity), so the correction is undetermined",
    "correction_too_large": "not compensated (nominal joints kept): the correction exceeds the method's limit "
                            "(0.25 rad on a revolute joint, 25 mm on a prismatic one), beyond what a calibration "
                            "correction can be",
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
        Corrected joint values (rad; mm for prismatic joints); equal to ``q0`` where ``success`` is false.
    dq : ndarray, shape (..., n)
        The correction computed (rad; mm for prismatic joints), also where it was rejected.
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


def prismatic_joints(robot) -> np.ndarray:
    """``(n,)`` bool: which joints of ``robot`` are prismatic (none on a :class:`~invcal.DHRobot`)."""
    return np.asarray(getattr(robot, "prismatic", np.zeros(robot.n, dtype=bool)), dtype=bool)


def correction_limits(robot, max_rad=MAX_CORRECTION_RAD, max_mm=MAX_CORRECTION_MM) -> np.ndarray:
    """``(n,)`` largest accepted correction per joint: ``max_rad`` (revolute) or ``max_mm`` (prismatic)."""
    return np.where(prismatic_joints(robot), float(max_mm), float(max_rad))


def too_large(dq, limits) -> np.ndarray:
    """``(...)`` bool: some joint of ``dq`` ``(..., n)`` exceeds its limit ``(n,)``.

    A row with a NaN is not "too large" (:meth:`CompensationResult.build` reports it ``not_finite``), as
    ``max |dq| > limit`` is false for it.
    """
    dq = np.asarray(dq, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.any(np.abs(dq) > limits, axis=-1) & ~np.any(np.isnan(dq), axis=-1)


def joint_metric(robot, mm_per_rad=JOINT_MM_PER_RAD) -> np.ndarray:
    """``(n,)`` weights ``w`` that make joints comparable: 1 per rad, ``1 / mm_per_rad`` per mm.

    ``|w * dq|`` is a correction's size with a prismatic joint's mm counted as ``1 / mm_per_rad`` rad;
    all ones for a robot without prismatic joints.
    """
    if not mm_per_rad > 0:
        raise ValueError(f"mm_per_rad must be positive, got {mm_per_rad}")
    return np.where(prismatic_joints(robot), 1.0 / float(mm_per_rad), 1.0)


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
