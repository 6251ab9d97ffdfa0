"""One pose at a time, at control-loop latency: every compensator as one compiled expression.

The batched compensators are fast per point on thousands of poses, but one
pose through them costs a few hundred numpy calls (0.1-1.5 ms). A robot
controller asks for one pose per cycle. :class:`RealtimeCompensator` turns a
fitted compensator into one CasADi SX function of ``(T_desired, q0,
T_measured)`` that contains the whole computation, and calls it through a
CasADi ``FunctionBuffer`` on preallocated arrays: one call of the SX
virtual machine, without building any Python or CasADi objects
(``benchmarks/run.py``, task ``single_point``, measures the latency).

What the expression computes, per compensator:

* kinematic calibration and optimisation (:class:`~invcal.compensate.optimisation.BatchedOptimisation`):
  a fixed number of Newton steps ``q <- q - (∂e/∂q)^-1 e`` on the pose
  error ``e = pose_error(z, f(q))`` (the batched engine's Levenberg-Marquardt
  with its tiny damping is the same iteration), ``z`` the desired pose or the
  measurement-based target of :func:`~invcal.compensate.optimisation.measurement_targets`;
* Newton-Raphson: its iterations, with the 1-norm condition number check;
* Hopfield: the stable state of each iteration by a Cholesky factorisation
  of ``J^T Q J + Λ`` with the pivot check of
  :func:`~invcal.compensate.hopfield.hopfield_stable_state`;
* pi-sigma, polynomial and hybrid: the networks' formulas.

Any serial chain (:class:`~invcal.model.chain.SerialChain`, prismatic joints
in mm): the chain's kinematics are written out here as SX (placements, axis
motions, the geometric Jacobian's revolute and prismatic columns), and every
rule is the batched compensator's: the correction bounds per joint unit;
with more than six joints the least-norm steps in the joint metric ``N``
(:func:`~invcal.compensate.base.joint_metric`) — Newton-Raphson
``N^-1 A^T (A A^T)^-1 D dx`` with ``A = D J N^-1`` (its pseudo-inverse, and the
1-norm condition number ``|A|_1 |A^+|_1``), the optimisation's Newton steps
``-N^-2 E^T (E N^-2 E^T)^-1 e`` (the limit of the batched engine's damped
steps, which it follows to about 1e-9 relative), and, where ``J^T Q J + Λ``
is singular by its structure with ``Λ = 0`` (more joints than weighted pose
components), the Hopfield circuit's stable state ``M J^T (J M J^T)^-1 dx``
(its minimum ``dq^T M^-1 dq`` state, as the batched modal solution; rows of
zero weight left out) by a Cholesky factorisation of the small ``J M J^T``. Fewer than six joints: the
optimisation goes to the batched engine (its minimiser does not solve
``e = 0``); Newton-Raphson takes the least-squares step ``(A^T A)^-1 A^T``.

The expression also computes whether its answer is one the batched
compensator would accept: the same convergence tolerances, condition and
pivot limits and correction bound, and finite numbers. Where it is not (a
pose that needs more Newton steps, one near a singularity), the point is
handed to the batched compensator itself, which gives its own answer and
status. So a :class:`RealtimeCompensator` returns, for every pose, what the
batched compensator returns (to rounding: the tests compare them), fast on
the poses a controller normally sees.
"""

from __future__ import annotations

from typing import NamedTuple

import casadi as ca
import numpy as np

from ..model import symbolic
from .base import correction_limits, joint_metric
from .hopfield import RELATIVE_PIVOT, Hopfield, structurally_singular
from .hybrid import Hybrid
from .newton import NewtonRaphson
from .optimisation import BatchedOptimisation, KinematicCalibration
from .pisigma import PiSigma
from .polynomial import PolynomialCompensator, monomial_terms

#: Newton steps of the optimisation-type compensators. From the nominal joint
#: values of the paper's calibration area (a few mm, a few degrees off) the
#: iteration reaches 1e-9 mm in 3 to 4 steps; a pose that needs more goes to
#: the batched engine.
NEWTON_STEPS = 4


class OnePose(NamedTuple):
    """The compensation of one pose.

    Attributes
    ----------
    q : ndarray, shape (n,)
        Corrected joint values (rad); the nominal ones where ``success`` is False.
    success : bool
    status : str
        As the batched compensator's ``CompensationResult.status``.
    fast : bool
        True when the compiled expression's answer was used, False when the
        pose was handed to the batched compensator.
    """

    q: np.ndarray
    success: bool
    status: str
    fast: bool


def _pose_matrix(v):
    """4 x 4 SX matrix from a 16-vector holding the matrix row by row (numpy's order)."""
    return ca.reshape(v, 4, 4).T


def _finite(x):
    """1 where every entry of ``x`` is finite (NaN and inf compare false)."""
    return ca.logic_all(ca.fabs(x) < 1e300)


def _below(x, tol):
    return ca.sqrt(ca.sumsqr(x)) < tol


def _end_frame(q, robot):
    """Symbolic end frame of ``robot`` at ``q`` (as its ``fk``)."""
    return symbolic.joint_frames(q, robot)[1]


def _geometric_jacobian(q, robot):
    """Symbolic ``(J (6, n), end frame)``, as the robot's ``fk_jacobian`` (:func:`invcal.model.symbolic.joint_jacobian`)."""
    return symbolic.joint_jacobian(q, robot)


def _least_norm(A, b, metric=None):
    """``N^-1 A_N^T (A_N A_N^T)^-1 b``, ``A_N = A N^-1``: the solution of ``A x = b`` with the least ``|N x|``
    (``A`` of full row rank); ``metric`` the diagonal of ``N`` (default the identity)."""
    inv = ca.DM.ones(A.shape[1], 1) if metric is None else ca.DM(1.0 / np.asarray(metric))
    AN = A @ ca.diag(inv)
    return inv * (AN.T @ ca.solve(AN @ AN.T, b))


def _newton_solve(robot, z, q0, steps, tol_mm, tol_rad, metric=None):
    """``steps`` Newton steps on ``pose_error(z, robot.fk(q)) = 0`` from ``q0``; (q, converged).

    More than six joints: the least-norm steps in the joint metric ``metric`` (the diagonal of ``N``).
    """
    n = robot.n
    qs = ca.SX.sym("q", n)
    zs = ca.SX.sym("z", 4, 4)
    e = symbolic.pose_error(zs, _end_frame(qs, robot))
    E = ca.jacobian(e, qs)
    dq = ca.solve(E, e) if n == 6 else _least_norm(E, e, metric)
    step = ca.Function("newton_step", [qs, zs], [qs - dq])
    error = ca.Function("pose_error", [qs, zs], [e])
    q = q0
    for _ in range(steps):
        q = step(q, z)
    e_final = error(q, z)
    return q, _below(e_final[:3], tol_mm) * _below(e_final[3:], tol_rad)


def _measurement_target(robot, T_desired, q0, T_measured):
    """Symbolic :func:`invcal.compensate.optimisation.measurement_targets` of one pose."""
    delta = symbolic.pose_error(T_measured, _end_frame(q0, robot))
    R = ca.mtimes(symbolic.rotation_from_rotvec(-delta[3:]), T_desired[:3, :3])
    return ca.vertcat(ca.horzcat(R, T_desired[:3, 3] - delta[:3]), ca.DM([[0, 0, 0, 1]]))


def _optimisation(comp, T, q0, M, measured, steps):
    if comp.model.n < 6 or np.any(comp.weights.diagonal() == 0.0):
        # Newton's iteration solves pose_error = 0, which is the weighted minimiser only for six joints or more
        # with every component weighted; otherwise every pose goes to the batched solver (the fast path
        # never accepts)
        return ca.SX.zeros(comp.model.n, 1), ca.SX(0)
    z = _measurement_target(comp.model, T, q0, M) if measured else T
    q, ok = _newton_solve(comp.model, z, q0, steps, comp.tol_mm, comp.tol_rad, joint_metric(comp.model))
    return q - q0, ok


def _cond1(A, Ainv):
    """1-norm condition number ``|A|_1 |A^-1|_1`` (largest column sum of absolute values)."""
    def norm1(M):
        return ca.mmax(ca.sum1(ca.fabs(M)))
    return norm1(A) * norm1(Ainv)


def _within(dq, limits):
    """1 where every ``|dq_i|`` is within its bound ``limits[i]`` (the batched :func:`~invcal.compensate.base.too_large`)."""
    limits = np.asarray(limits, dtype=float)
    if np.all(limits == limits[0]):
        return ca.mmax(ca.fabs(dq)) <= float(limits[0])
    return ca.logic_all(ca.fabs(dq) <= ca.DM(limits))


def _newton_raphson(comp: NewtonRaphson, T, q0):
    jac_model = comp.nominal if comp.jacobian == "nominal" else comp.identified
    scale = ca.DM([1.0, 1.0, 1.0] + [comp.balance_mm_per_rad] * 3)
    n = jac_model.n
    w = joint_metric(jac_model, comp.joint_mm_per_rad)
    q, ok = q0, 1
    for _ in range(comp.iterations):
        J, _ = _geometric_jacobian(q, jac_model)
        dx = symbolic.pose_error(T, _end_frame(q, comp.identified))
        if n == 6:
            Js = ca.diag(scale) @ J @ ca.diag(ca.DM(1.0 / w)) if np.any(w != 1.0) else ca.diag(scale) @ J
            ok = ok * (_cond1(Js, ca.inv(Js)) <= comp.cond_limit)
            q = q + ca.solve(J, dx)
            continue
        # the batched step W^-1 A^+ D dx, A = D J W^-1: least-norm (n > 6) or least-squares (n < 6)
        A = ca.diag(scale) @ J @ ca.diag(ca.DM(1.0 / w))
        A_plus = A.T @ ca.inv(A @ A.T) if n > 6 else ca.inv(A.T @ A) @ A.T
        ok = ok * (_cond1(A, A_plus) <= comp.cond_limit)
        q = q + ca.DM(1.0 / w) * (A_plus @ (scale * dx))
    dq = q - q0
    return dq, ok * _within(dq, correction_limits(comp.identified, comp.max_correction_rad, comp.max_correction_mm))


def _cholesky_solve(H, b, rel_pivot):
    """Symbolic Cholesky solve of ``H x = b`` with the pivot check of :func:`invcal.compensate.linalg.spd_solve`."""
    n = H.shape[0]
    scale = ca.mmax(ca.diag(H))
    L = [[0] * n for _ in range(n)]
    ok = scale > 0
    for j in range(n):
        pivot = H[j, j] - sum((L[j][k] ** 2 for k in range(j)), ca.SX(0))
        ok = ok * (pivot > rel_pivot * scale)
        L[j][j] = ca.sqrt(ca.fmax(pivot, 1e-300))
        for i in range(j + 1, n):
            L[i][j] = (H[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), ca.SX(0))) / L[j][j]
    y = [None] * n
    for i in range(n):
        y[i] = (b[i] - sum((L[i][k] * y[k] for k in range(i)), ca.SX(0))) / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum((L[k][i] * x[k] for k in range(i + 1, n)), ca.SX(0))) / L[i][i]
    return ca.vertcat(*x), ok


def _hopfield(comp: Hopfield, T, q0):
    if not np.isinf(comp.settle_s):
        raise ValueError("the real-time path computes the Hopfield circuit's stable state only (settle_s=inf); "
                         f"this one settles for {comp.settle_s} s: use its batched compensate()")
    n = comp.nominal.n
    Lam, mu = comp.circuit()
    Q = np.broadcast_to(np.asarray(comp.Q, dtype=float), (6,))
    Lam = np.broadcast_to(np.asarray(Lam, dtype=float), (n,))
    mu = np.broadcast_to(np.asarray(mu, dtype=float), (n,))
    keep = [int(k) for k in np.flatnonzero(Q > 0)]
    singular = structurally_singular(Q, Lam, 6, n)
    if singular and np.any(Lam):  # singular with some regularised joints: the batched modal solution, per pose
        return ca.SX.zeros(n, 1), ca.SX(0)
    minimum_norm = singular
    q, ok = q0, 1
    for _ in range(comp.iterations):
        J, _ = _geometric_jacobian(q, comp.nominal)
        dx = symbolic.pose_error(T, _end_frame(q, comp.identified))
        if minimum_norm:
            # H = J^T Q J is singular: the stable state is the minimum dq^T M^-1 dq one, M J^T (J M J^T)^-1 dx
            # over the weighted rows (scaled by Q^1/2, which cancels)
            A = ca.diag(ca.DM(np.sqrt(Q[keep]))) @ J[keep, :]
            MAt = ca.diag(ca.DM(mu)) @ A.T
            y, good = _cholesky_solve(A @ MAt, ca.DM(np.sqrt(Q[keep])) * dx[keep], RELATIVE_PIVOT)
            dq = MAt @ y
        else:
            JtQ = J.T @ ca.diag(ca.DM(Q))
            dq, good = _cholesky_solve(JtQ @ J + ca.diag(ca.DM(Lam)), JtQ @ dx, RELATIVE_PIVOT)
        ok = ok * good
        q = q + dq
    dq = q - q0
    return dq, ok * _within(dq, correction_limits(comp.nominal, comp.max_correction_rad, comp.max_correction_mm))


def _pisigma(net: PiSigma, q0):
    A, c = net.folded_weights()
    if net.training == "lm":
        v = q0 - ca.DM(net.input_centre_)
        u = v - 2 * np.pi * ca.ceil((v - np.pi) * (0.5 / np.pi))
        s = ca.sin(0.5 * u)
    else:
        s = ca.sin(q0)
    lin = net._linear()
    if lin.size:  # prismatic inputs: linear, (q - c) / h
        s = ca.vertcat(*[(q0[j] - float(net.input_centre_[j])) / float(net.input_range_[j]) if j in lin else s[j]
                         for j in range(q0.shape[0])])
    H = ca.DM(A) @ s + ca.DM(c)
    m, K = net.weights_.shape[:2]
    y = H[:m]
    for k in range(1, K):
        y = y * H[k * m : (k + 1) * m]
    return y * ca.DM(net.output_scale_), 1


def _polynomial(comp: PolynomialCompensator, q0):
    dq = [ca.SX(0)] * comp.n_
    prismatic = getattr(comp, "prismatic_", np.zeros(comp.n_, dtype=bool))
    for g, coef in zip(comp.groups_, comp.coefficients_):
        g = list(g)
        raw = ca.vertcat(*[q0[j] if prismatic[j] else ca.sin(q0[j]) for j in g]) if prismatic[g].any() \
            else ca.sin(q0[g])
        x = (raw - ca.DM(comp.input_mean_[g])) / ca.DM(comp.input_scale_[g])
        features = ca.vertcat(*[_monomial(x, term) for term in monomial_terms(len(g), comp.order)])
        values = ca.DM(coef).T @ features
        for j, joint in enumerate(g):
            dq[joint] = values[j]
    return ca.vertcat(*dq), 1


def _monomial(x, term):
    out = ca.SX(1)
    for k in term:
        out = out * x[k]
    return out


def _expression(comp, T, q0, M, measured, steps):
    """``(dq, ok)`` of a compensator as SX expressions."""
    if isinstance(comp, Hybrid):
        dq, ok = _expression(comp.model_compensator, T, q0, M, False, steps)
        net, _ = _pisigma(comp.network_, q0)
        return dq + net, ok
    if isinstance(comp, KinematicCalibration):
        return _optimisation(comp, T, q0, M, False, steps)
    if isinstance(comp, BatchedOptimisation):
        return _optimisation(comp, T, q0, M, measured, steps)
    if isinstance(comp, NewtonRaphson):
        return _newton_raphson(comp, T, q0)
    if isinstance(comp, Hopfield):
        return _hopfield(comp, T, q0)
    if isinstance(comp, PiSigma):
        return _pisigma(comp, q0)
    if isinstance(comp, PolynomialCompensator) and getattr(comp, "inputs", "sin") == "sin":
        return _polynomial(comp, q0)
    raise TypeError(f"no real-time form for {type(comp).__name__}")


def _joints(comp) -> int:
    for attribute in ("model", "nominal"):
        if hasattr(comp, attribute):
            return getattr(comp, attribute).n
    if isinstance(comp, Hybrid):
        return _joints(comp.model_compensator)
    if isinstance(comp, PiSigma):
        return comp.input_mean_.size
    if isinstance(comp, PolynomialCompensator):
        return comp.n_
    raise TypeError(f"no real-time form for {type(comp).__name__}")


#: Status a successful pose carries, per batched compensator (as its ``compensate`` sets it).
def _success_status(comp) -> str:
    return "converged" if isinstance(comp, BatchedOptimisation) else "ok"


class RealtimeCompensator:
    """A fitted compensator, one pose per call, at control-loop latency.

    Parameters
    ----------
    compensator : Compensator
        Fitted: kinematic calibration, optimisation, Newton-Raphson,
        Hopfield (stable state), pi-sigma, polynomial or hybrid. It also
        handles the poses the compiled expression does not accept.
    measured : bool, optional
        Optimisation only: the measurement-based form (default True: the
        paper's; each call then needs ``T_measured``) or the model-based one.
    newton_steps : int
        Newton steps compiled for the optimisation-type compensators.

    Examples
    --------
    >>> fast = RealtimeCompensator(calibration.compensators["pisigma"])   # doctest: +SKIP
    >>> fast(T_desired, q0).q                                              # doctest: +SKIP
    """

    def __init__(self, compensator, measured=None, newton_steps=NEWTON_STEPS):
        self.compensator = compensator
        optimisation = isinstance(compensator, BatchedOptimisation) and not isinstance(compensator,
                                                                                        KinematicCalibration)
        if measured and not optimisation:
            raise ValueError(f"measured=True applies to the optimisation compensator only, not "
                             f"{type(compensator).__name__}")
        self.measured = bool(optimisation if measured is None else measured)
        self.n = _joints(compensator)
        self.status_ok = _success_status(compensator)
        Tv, q0, Mv = ca.SX.sym("T_desired", 16), ca.SX.sym("q0", self.n), ca.SX.sym("T_measured", 16)
        dq, ok = _expression(compensator, _pose_matrix(Tv), q0, _pose_matrix(Mv), self.measured, newton_steps)
        ok = ok * _finite(dq)
        self.function = ca.Function("realtime_" + getattr(compensator, "name", "compensator"), [Tv, q0, Mv],
                                    [q0 + dq, ok], ["T_desired", "q0", "T_measured"], ["q", "ok"])
        self._T, self._q0, self._M = np.zeros(16), np.zeros(self.n), np.eye(4).ravel()
        self._q, self._ok = np.zeros(self.n), np.zeros(1)
        self._buffer, self._eval = self.function.buffer()
        for k, array in enumerate((self._T, self._q0, self._M)):
            self._buffer.set_arg(k, memoryview(array))
        self._buffer.set_res(0, memoryview(self._q))
        self._buffer.set_res(1, memoryview(self._ok))

    def __call__(self, T_desired, q0, T_measured=None) -> OnePose:
        """Compensate one pose.

        Parameters
        ----------
        T_desired : array_like, shape (4, 4)
            Desired end-frame pose (mm), in the frame the compensator's model uses.
        q0 : array_like, shape (n,)
            The controller's nominal joint values (rad).
        T_measured : array_like, shape (4, 4), optional
            The pose measured at ``q0``: needed by the measurement-based optimisation.
        """
        T_desired = np.asarray(T_desired, dtype=float)
        q0 = np.asarray(q0, dtype=float)
        if T_desired.shape != (4, 4) or q0.shape != (self.n,):
            raise ValueError(f"need T_desired (4, 4) and q0 ({self.n},), got {T_desired.shape} and {q0.shape}")
        if self.measured:
            if T_measured is None:
                raise ValueError("the measurement-based optimisation needs T_measured, the pose measured at q0")
            T_measured = np.asarray(T_measured, dtype=float)
            if T_measured.shape != (4, 4):
                raise ValueError(f"need T_measured (4, 4), got {T_measured.shape}")
            self._M[:] = T_measured.reshape(16)
        self._T[:] = T_desired.reshape(16)
        self._q0[:] = q0
        self._eval()
        if self._ok[0] == 1.0:
            return OnePose(self._q.copy(), True, self.status_ok, True)
        extra = (T_measured[None],) if self.measured else ()
        res = self.compensator.compensate(T_desired[None], q0[None], *extra)
        return OnePose(res.q[0], bool(res.success[0]), str(res.status[0]), False)
