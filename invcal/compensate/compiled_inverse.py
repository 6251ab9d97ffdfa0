"""The batched inverse (``robot.fk(q) = T``) through compiled C, with the numpy solver as its fallback.

Each point takes ``steps`` Newton steps ``q <- q + J(q)⁻¹ e(q)`` from its
``q0``, the real-time path's (:func:`invcal.compensate.realtime.newton_solve`:
``e = pose_error(T, fk(q))`` in mm and rad, ``J`` the geometric Jacobian,
``-∂e/∂q`` up to the rotation vector's Jacobian, which tends to the identity
as ``e`` tends to 0, so the iteration converges quadratically near the solution).
The compiled expression (:class:`invcal.model.compiled.BatchedFunction`)
also returns the final errors; a point whose error is above the tolerances
(far from its start, near a singularity) is solved again by
:func:`invcal.compensate.solvers.solve_pose`, the reference engine, whose
answer and status it then takes.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..model.compiled import BatchedFunction
from .realtime import newton_solve
from .solvers import solve_pose

#: Newton steps compiled: from a nominal start 1 mm / 1 mrad off, 4 steps reach rounding.
STEPS = 4


def newton_inverse_function(robot, steps=STEPS, tol_mm=1e-9, tol_rad=1e-12, name="newton_inverse") -> ca.Function:
    """One point: ``(T (16,) row-major, q0 (n,))`` to ``(q (n,), converged)``: the real-time path's Newton steps
    (:func:`invcal.compensate.realtime.newton_solve`), ``converged`` 1 within ``tol_mm`` and ``tol_rad``."""
    if robot.n != 6:
        raise ValueError(f"the compiled Newton inverse needs 6 joints, the robot has {robot.n}")
    Tv = ca.SX.sym("T", 16)
    q0 = ca.SX.sym("q0", robot.n)
    q, converged = newton_solve(robot, ca.reshape(Tv, 4, 4).T, q0, int(steps), tol_mm, tol_rad)
    return ca.Function(name, [Tv, q0], [q, converged], ["T", "q0"], ["q", "converged"])


class CompiledInverse:
    """``q`` with ``robot.fk(q) = T`` for a batch: compiled Newton steps, the numpy solver where they fall short.

    Parameters
    ----------
    robot : DHRobot or SerialChain
        Six joints.
    steps : int
    tol_mm, tol_rad : float
        A point is accepted when its final position and rotation errors are below these (the reference
        solver's defaults).
    chunk : int
        Points per call of the compiled map: 250, so that a batch of 500 points or more shares two cores (a
        point takes about a microsecond and a half; whole chunks are the threads' shares, the partial last
        one runs after them).

    Attributes
    ----------
    compiled : bool
        Whether compiled C is in use (``False``: CasADi's virtual machine, same values).
    """

    def __init__(self, robot, steps=STEPS, tol_mm=1e-9, tol_rad=1e-12, chunk=250):
        self.robot = robot
        self.tol_mm, self.tol_rad = float(tol_mm), float(tol_rad)
        self._batched = BatchedFunction(newton_inverse_function(robot, steps, self.tol_mm, self.tol_rad), chunk)
        self.compiled = self._batched.compiled

    def solve(self, T, q0):
        """Solve a batch.

        Parameters
        ----------
        T : array_like, shape (N, 4, 4)
            Target end frames (mm).
        q0 : array_like, shape (N, 6)
            Starts (rad).

        Returns
        -------
        q : ndarray, shape (N, 6)
        converged : ndarray of bool, shape (N,)
            Within the tolerances (the compiled steps', or else the reference solver's verdict).
        fast : ndarray of bool, shape (N,)
            Accepted from the compiled steps (``False``: solved by :func:`solve_pose`).
        """
        T = np.ascontiguousarray(T, dtype=float)
        q0 = np.ascontiguousarray(q0, dtype=float)
        N = T.shape[0]
        q, ok = self._batched(T.reshape(N, 16), q0)
        fast = (ok[:, 0] == 1.0) & np.all(np.isfinite(q), axis=1)
        converged = fast.copy()
        if not np.all(fast):
            slow = np.flatnonzero(~fast)
            sol = solve_pose(self.robot, T[slow], q0[slow], tol_mm=self.tol_mm, tol_rad=self.tol_rad)
            q[slow] = sol.q
            converged[slow] = sol.converged
        return q, converged, fast
