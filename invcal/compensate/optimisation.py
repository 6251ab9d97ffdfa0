"""Optimisation compensation (the paper's eq. 5): per point ``min_q [f(q) - z]^T Q [f(q) - z]``.

Two forms, differing in the target ``z`` and the model ``f``:

* **model-based**: ``f`` the identified model, ``z`` the desired pose. Its
  accuracy is that of the identified model.
* **measurement-based** (the paper's): the pose measured when the robot was
  commanded to ``q0`` anchors the model. With ``M0`` that measurement and
  ``f`` any model (the identified one by default; the nominal one works
  too), the model's error at ``q0``, ``Δ = pose_error(M0, f(q0))`` (position
  ``Δp`` mm and rotation vector ``Δr`` rad, base frame), is taken as constant
  near ``q0``: the real robot at ``q`` is ``(p_f(q) + Δp, exp(Δr) R_f(q))``.
  The optimisation then drives the model onto the shifted target
  ``z = (p_desired - Δp, exp(-Δr) R_desired)``. What is left is how much
  ``Δ`` changes between ``q0`` and ``q0 + dq`` (dq is a few mrad on the arm
  joints, a few tens of mrad on the wrist) and the noise of that one
  measurement, which is why identification accuracy does not limit it. (A rigid correction ``M0 f(q0)^-1`` instead would also
  rotate the displacement ``p_f(q) - p_f(q0)`` by the orientation error,
  wrong by ~0.1 mm for a 1° tool misalignment.)

Two engines solve the same problems:

* :class:`IpoptOptimisation`: IPOPT through CasADi, one NLP built once
  (``x = q``, parameter ``p = z``) and solved per point, started at ``q0``;
  only ``Solve_Succeeded`` counts.
* :class:`BatchedOptimisation`: the batched Levenberg-Marquardt engine of
  :mod:`invcal.compensate.solvers`, all points at once.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..identify.identification import PoseWeights
from ..interrupts import InterruptWatch
from ..model import symbolic
from ..model.pose import pose_error
from ..model.rotations import matrix_from_rotvec
from .base import (
    JOINT_MM_PER_RAD,
    CompensationResult,
    Compensator,
    check_inputs,
    joint_metric,
)
from .solvers import solve_pose, tolerances_met


def symbolic_end_frame(model, q):
    """The end frame (4 x 4 SX, mm) of ``model`` at symbolic joints ``q``, without errors.

    A :class:`~invcal.DHRobot`'s ``casadi_fk`` returns the frame alone, a
    :class:`~invcal.model.chain.SerialChain`'s the frame and its marker points.
    """
    out = model.casadi_fk()(q, ca.DM.zeros(model.n_kinematic))
    return out[0] if isinstance(out, (tuple, list)) else out


def measurement_targets(model, T_desired, q0, T_measured):
    """Targets of the measurement-based form (see the module docstring).

    Parameters
    ----------
    model : DHRobot or SerialChain
    T_desired, T_measured : (N, 4, 4)
        Desired poses and the poses measured at ``q0`` (mm).
    q0 : (N, n)

    Returns
    -------
    ndarray, shape (N, 4, 4)
        ``z = (p_desired - Δp, exp(-Δr) R_desired)``, ``Δ = pose_error(T_measured, f(q0))``.
    """
    delta = pose_error(T_measured, model.fk(q0))
    z = np.array(T_desired, dtype=float)
    z[:, :3, 3] -= delta[:, :3]
    z[:, :3, :3] = matrix_from_rotvec(-delta[:, 3:]) @ z[:, :3, :3]
    return z


class _Targets:
    """Shared handling of the two forms."""

    def _problem(self, T_desired, q0, T_measured):
        """Flattened ``(batch, q0, q0 (N, n), targets z (N, 4, 4))`` of a call."""
        T_desired, q0 = check_inputs(T_desired, q0, self.model.n)
        batch = q0.shape[:-1]
        Td, q0f = T_desired.reshape(-1, 4, 4), q0.reshape(-1, self.model.n)
        if T_measured is None:
            return batch, q0, q0f, Td
        Tm = np.broadcast_to(np.asarray(T_measured, dtype=float), T_desired.shape).reshape(-1, 4, 4)
        return batch, q0, q0f, measurement_targets(self.model, Td, q0f, Tm)


class BatchedOptimisation(Compensator, _Targets):
    """Optimisation compensation by batched Levenberg-Marquardt.

    Parameters
    ----------
    model : DHRobot or SerialChain
        ``f`` of eq. 5 (the identified model).
    weights : PoseWeights
        ``Q``.
    tol_mm, tol_rad, max_iter : see :func:`invcal.compensate.solvers.solve_pose`.

    With more than six joints the minimiser is not unique: the damped steps
    of :func:`~invcal.compensate.solvers.solve_pose` reach (nearly) the
    least-norm correction from ``q0`` (a prismatic mm counting as 1/500 rad).
    """

    name = "optimisation"

    def __init__(self, model, weights=PoseWeights(), tol_mm=1e-9, tol_rad=1e-12, max_iter=50):
        self.model = model
        self.weights = weights
        self.tol_mm = tol_mm
        self.tol_rad = tol_rad
        self.max_iter = max_iter

    def compensate(self, T_desired, q0, T_measured=None) -> CompensationResult:
        """Corrected joints; with ``T_measured`` (the poses measured at ``q0``) the measurement-based form."""
        batch, q0, q0f, z = self._problem(T_desired, q0, T_measured)
        n = self.model.n
        sol = solve_pose(self.model, z, q0f, self.weights.diagonal(), self.tol_mm, self.tol_rad, self.max_iter)
        status = np.where(sol.converged, "converged", "max_iterations")
        return CompensationResult.build(self.name, q0, (sol.q - q0f).reshape(batch + (n,)), status.reshape(batch),
                                        sol.iterations.reshape(batch), sol.residual.reshape(batch + (6,)))


class IpoptOptimisation(Compensator, _Targets):
    """Optimisation compensation by IPOPT, one solve per point (the reference engine).

    The NLP ``min_q 1/2 e^T Q e``, ``e = pose_error(z, f(q))``, is built once
    with ``z`` a parameter, and reused for every point. A point is
    ``"converged"`` only when IPOPT returns ``Solve_Succeeded`` *and* its
    pose error is within ``tol_mm`` / ``tol_rad`` (weighted components);
    a stationary point short of the target is ``"not_reached"``.

    With more than six joints the minimisers form a manifold, and IPOPT would
    stop at whichever it meets. There the NLP is the least-norm correction
    instead: ``min_q 1/2 |N (q - q0)|²`` subject to the weighted components of
    ``e`` being zero (``N`` the joint metric of
    :func:`~invcal.compensate.base.joint_metric`, ``q0`` a parameter); an
    unreachable target is then an infeasible problem, reported as IPOPT's
    status. (A small ``|N (q - q0)|²`` term added to the cost instead leaves a
    Hessian of condition ~1e11 on which IPOPT stalls.) Six joints or fewer:
    the NLP above, unchanged.
    """

    name = "optimisation_ipopt"

    def __init__(self, model, weights=PoseWeights(), tol=1e-10, max_iter=100, tol_mm=1e-6, tol_rad=1e-9,
                 joint_mm_per_rad=JOINT_MM_PER_RAD):
        self.model = model
        self.weights = weights
        self.tol = tol
        self.max_iter = max_iter
        self.tol_mm = tol_mm
        self.tol_rad = tol_rad
        self.joint_mm_per_rad = joint_mm_per_rad
        q = ca.SX.sym("q", model.n)
        z = ca.SX.sym("z", 4, 4)
        e = symbolic.pose_error(z, symbolic_end_frame(model, q))
        f = 0.5 * ca.sum1(ca.DM(weights.diagonal()) * e**2)
        p = ca.vec(z)
        nlp = {"x": q, "p": p, "f": f}
        self._redundant = model.n > 6
        if self._redundant:
            # the nearest minimiser: min |N (q - q0)|² on the targets (the weighted pose error components zero)
            q_start = ca.SX.sym("q0", model.n)
            d = ca.DM(joint_metric(model, joint_mm_per_rad)) * (q - q_start)
            w = np.sqrt(weights.diagonal())
            keep = np.flatnonzero(w > 0)
            nlp = {"x": q, "p": ca.vertcat(p, q_start), "f": 0.5 * ca.sumsqr(d),
                   "g": ca.DM(w[keep]) * e[[int(k) for k in keep]]}
        self._solver = ca.nlpsol(
            "optimisation", "ipopt", nlp,
            {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": tol,
             "ipopt.max_iter": max_iter},
        )

    def compensate(self, T_desired, q0, T_measured=None) -> CompensationResult:
        batch, q0, q0f, z = self._problem(T_desired, q0, T_measured)
        n = self.model.n
        q = np.empty_like(q0f)
        status = np.empty(q0f.shape[0], dtype="<U40")
        iterations = np.zeros(q0f.shape[0], dtype=int)
        with InterruptWatch() as watch:  # a Ctrl-C stops the loop as a KeyboardInterrupt, not a point's status
            for k in range(q0f.shape[0]):
                p = z[k].T.ravel()  # ca.vec is column-major
                if self._redundant:
                    p = np.concatenate([p, q0f[k]])
                sol = self._solver(x0=q0f[k], p=p, **({"lbg": 0.0, "ubg": 0.0} if self._redundant else {}))
                if watch.stopped():
                    break
                stats = self._solver.stats()
                q[k] = np.asarray(sol["x"]).ravel()
                status[k] = ("converged" if stats["return_status"] == "Solve_Succeeded"
                             else f"ipopt:{stats['return_status']}")
                iterations[k] = stats["iter_count"]
        residual = pose_error(z, self.model.fk(q))
        # Solve_Succeeded means a stationary point of the cost; the target is reached only where the pose
        # error is within the tolerances (an unreachable target's closest pose is not a compensation)
        missed = (status == "converged") & ~tolerances_met(residual, self.weights.diagonal(), self.tol_mm,
                                                           self.tol_rad)
        status[missed] = "not_reached"
        return CompensationResult.build(self.name, q0, (q - q0f).reshape(batch + (n,)), status.reshape(batch),
                                        iterations.reshape(batch), residual.reshape(batch + (6,)))


class KinematicCalibration(BatchedOptimisation):
    """Kinematic-calibration compensation (Table 3's second column).

    The identified model is the controller's model: its inverse kinematics,
    solved numerically from ``q0``, gives the joint values. (The same
    numbers as the model-based optimisation form; named for the paper's table.)
    """

    name = "kinematic_calibration"

    def compensate(self, T_desired, q0, T_measured=None) -> CompensationResult:
        if T_measured is not None:
            raise ValueError("kinematic calibration uses the identified model only, no measurements")
        return super().compensate(T_desired, q0)
