"""A physics baseline: the identified model plus joint compliance under gravity.

The practitioner's model-based alternative to learning the residual error
(FIGAROH's "elastic gains"): the joints the robot really reaches are::

    q_reached = q + c ⊙ tau(q)

``tau(q)`` ``(..., n)`` the gravity torque (N m) computed from the nominal
geometry and the datasheet's link masses
(:func:`invcal.model.gravity.gravity_torque`), ``c`` ``(n,)`` a compliance
per joint (rad per N m; zero for a joint taken as rigid). The compliances
of the chosen joints are identified together with the geometric errors
(:func:`fit_compliant_calibration`: :func:`~invcal.identify.identification.identify`
with joint regressors ``R_l = diag(tau(q_l))`` restricted to those joints),
and :class:`CompliantCalibration` inverts the model: the identified
model's inverse gives the joints to reach, ``q_eff``, then the command
solves ``q + c ⊙ tau(q) = q_eff`` by fixed-point iteration (the sag changes
slowly with ``q``: ``|c dtau/dq|`` is a few 1e-3 on the Puma, so each
iteration gains that factor).
"""

from __future__ import annotations

from functools import partial

import numpy as np

from ..identify.identification import IdentificationResult, PoseWeights, identify
from ..model.gravity import GRAVITY_MPS2, PUMA560_BODIES, LumpedBodies, gravity_torque
from ..model.pose import pose_error
from .base import CompensationResult, Compensator, check_inputs
from .optimisation import KinematicCalibration

#: The fixed point ``q + c ⊙ tau(q) = q_eff`` is solved when no joint moves by more than this (rad).
FIXED_POINT_TOL_RAD = 1e-12
#: At most this many fixed-point iterations (the Puma's need 3 or 4).
FIXED_POINT_MAX_ITER = 50
#: The pose weights of the identification and of the inverse step unless given.
DEFAULT_WEIGHTS = PoseWeights()


def compliance_names(joints) -> tuple:
    """Names of the compliances of 0-based ``joints``: ``("c2_rad_per_Nm", "c3_rad_per_Nm")`` for ``(1, 2)``."""
    return tuple(f"c{int(j) + 1}_rad_per_Nm" for j in joints)


def compliance_regressors(torque, joints) -> np.ndarray:
    """Joint regressors of the compliances of ``joints``: ``(M, n, k)``.

    Parameters
    ----------
    torque : array_like, shape (M, n)
        Gravity torque at each measurement row's commanded joints (N m).
    joints : sequence of int, length k
        0-based joints with a compliance (``(1, 2)``: the Puma's joints 2 and 3).

    Returns
    -------
    ndarray, shape (M, n, k)
        ``R[l, j_i, i] = torque[l, j_i]``, zero elsewhere: ``R_l c`` is the
        sag ``c_i tau_{j_i}`` (rad) of each compliant joint, ``c`` in rad per N m.
    """
    torque = np.asarray(torque, dtype=float)
    joints = np.asarray(joints, dtype=int)
    if torque.ndim != 2 or joints.ndim != 1 or np.any((joints < 0) | (joints >= torque.shape[1])):
        raise ValueError(f"need torque (M, n) and 0-based joints below n, got {torque.shape} and {joints}")
    R = np.zeros(torque.shape + (joints.size,))
    R[:, joints, np.arange(joints.size)] = torque[:, joints]
    return R


class CompliantCalibration(Compensator):
    """The identified model with joint compliance: command ``q`` with ``f(q + c ⊙ tau(q)) = T_desired``.

    Parameters
    ----------
    robot : DHRobot
        The identified model ``f`` (base and tool frames included when identified).
    compliance_rad_per_Nm : array_like, shape (n,)
        ``c`` per joint (rad per N m), 0 for a rigid joint.
    torque : callable
        ``torque(q (..., n)) -> (..., n)`` gravity torque (N m) at commanded
        joints, e.g. :func:`invcal.model.gravity.gravity_torque` of the
        nominal geometry and the datasheet's bodies.
    weights : PoseWeights
        The inverse step's ``Q`` (:class:`~invcal.compensate.optimisation.KinematicCalibration`).
    tol_rad, max_iter : float, int
        The fixed point's tolerance (rad, largest joint change) and iteration cap.

    Notes
    -----
    Per point: ``q_eff`` from ``KinematicCalibration(robot).compensate(T, q0)``;
    then ``q_{k+1} = q_eff - c ⊙ tau(q_k)`` from ``q_0 = q_eff`` until no joint
    moves by more than ``tol_rad``. The status is the inverse step's
    (``"converged"`` ...), ``"max_iterations"`` where the fixed point did not
    converge; ``iterations`` counts the inverse step's iterations plus the
    fixed point's; ``residual`` is the pose error the model predicts,
    ``pose_error(T_desired, f(q + c ⊙ tau(q)))`` (mm, rad).
    """

    name = "compliant_calibration"

    def __init__(self, robot, compliance_rad_per_Nm, torque, weights=DEFAULT_WEIGHTS, tol_rad=FIXED_POINT_TOL_RAD,
                 max_iter=FIXED_POINT_MAX_ITER):
        c = np.asarray(compliance_rad_per_Nm, dtype=float)
        if c.shape != (robot.n,) or not np.all(np.isfinite(c)):
            raise ValueError(f"compliance_rad_per_Nm needs {robot.n} finite values, one per joint")
        self.robot = robot
        self.compliance = c
        self.torque = torque
        self.weights = weights
        self.tol_rad = float(tol_rad)
        self.max_iter = int(max_iter)
        self.inverse = KinematicCalibration(robot, weights)

    def reached(self, q) -> np.ndarray:
        """The joints reached at commanded ``q`` ``(..., n)``: ``q + c ⊙ tau(q)`` (rad)."""
        q = np.asarray(q, dtype=float)
        return q + self.compliance * self.torque(q)

    def command(self, q_eff):
        """Solve ``q + c ⊙ tau(q) = q_eff`` for each row of ``q_eff`` ``(N, n)`` by fixed-point iteration.

        Returns
        -------
        q : ndarray, shape (N, n)
            Commanded joints (rad).
        converged : ndarray of bool, shape (N,)
        iterations : ndarray of int, shape (N,)
        """
        q_eff = np.asarray(q_eff, dtype=float)
        q = q_eff.copy()
        iterations = np.zeros(q.shape[0], dtype=int)
        converged = np.zeros(q.shape[0], dtype=bool)
        active = np.all(np.isfinite(q_eff), axis=-1)
        for _ in range(self.max_iter):
            if not active.any():
                break
            rows = np.flatnonzero(active)
            new = q_eff[rows] - self.compliance * self.torque(q[rows])
            step = np.max(np.abs(new - q[rows]), axis=-1)
            q[rows] = new
            iterations[rows] += 1
            done = step <= self.tol_rad  # False for NaN
            converged[rows[done]] = True
            active[rows[done | ~np.isfinite(step)]] = False
        return q, converged, iterations

    def compensate(self, T_desired, q0) -> CompensationResult:
        """Commanded joints for desired poses ``T_desired`` ``(..., 4, 4)`` from nominal joints ``q0`` ``(..., n)``."""
        T_desired, q0 = check_inputs(T_desired, q0, self.robot.n)
        batch, n = q0.shape[:-1], self.robot.n
        Td, q0f = T_desired.reshape(-1, 4, 4), q0.reshape(-1, n)
        inv = self.inverse.compensate(Td, q0f)
        q, converged, steps = self.command(q0f + inv.dq)
        status = np.where(inv.success & ~converged, "max_iterations", inv.status)
        residual = pose_error(Td, self.robot.fk(self.reached(q)))
        return CompensationResult.build(self.name, q0, (q - q0f).reshape(batch + (n,)), status.reshape(batch),
                                        (inv.iterations + steps).reshape(batch), residual.reshape(batch + (6,)))


def fit_compliant_calibration(model, meas, weights: PoseWeights = DEFAULT_WEIGHTS,
                              bodies: LumpedBodies = PUMA560_BODIES, joints=(1, 2), frames=True,
                              gravity_mps2: float = GRAVITY_MPS2, **options):
    """Identify the geometric errors and the compliance of ``joints``, and build the compensator.

    Parameters
    ----------
    model : DHRobot
        The nominal model (e.g. ``puma560().with_hayati()``); its link frames
        (no base or tool) and ``bodies`` give the gravity torque.
    meas : Measurements
        Commanded joints and measured poses.
    weights : PoseWeights
    bodies : LumpedBodies
        The link masses and centres (the datasheet's); default the Puma 560's.
    joints : sequence of int
        0-based joints given a compliance (default joints 2 and 3).
    frames : bool
        Identify the base and tool frames too.
    gravity_mps2 : float
        Gravitational acceleration (m/s²), along ``-z0`` of the base.
    **options
        Passed to :func:`~invcal.identify.identification.identify` (``tol``,
        ``max_iter``, ``free``, ...).

    Returns
    -------
    result : IdentificationResult
        ``regressor_values`` the compliances (rad per N m) named
        :func:`compliance_names`; check ``result.success`` before use.
    compensator : CompliantCalibration
        Of ``result.robot`` and the identified compliances (zero on the other joints).
    """
    joints = tuple(int(j) for j in joints)
    torque = partial(gravity_torque, model, bodies=bodies, gravity_mps2=gravity_mps2)
    R = compliance_regressors(torque(np.asarray(meas.q, dtype=float)), joints)
    result: IdentificationResult = identify(model, meas, weights, frames=frames, joint_regressors=R,
                                            regressor_names=compliance_names(joints), **options)
    c = np.zeros(model.n)
    c[list(joints)] = result.regressor_values
    return result, CompliantCalibration(result.robot, c, torque, weights)
