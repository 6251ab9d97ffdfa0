"""The batched inverse (``robot.fk(q) = T``) through compiled C, with the numpy solver as its fallback.

Each point takes ``steps`` Newton steps ``q <- q + J(q)⁻¹ e(q)`` from its
``q0`` (a pass), the real-time path's (:func:`invcal.compensate.realtime.newton_solve`:
``e = pose_error(T, fk(q))`` in mm and rad, ``J`` the geometric Jacobian,
``-∂e/∂q`` up to the rotation vector's Jacobian, which tends to the identity
as ``e`` tends to 0, so the iteration converges quadratically near the solution).
The compiled expression (:class:`invcal.model.compiled.BatchedFunction`)
also returns whether the final errors are within the tolerances and whether
every step lowered :func:`~invcal.compensate.solvers.solve_pose`'s cost (the
reference engine takes only such steps). A point whose steps descended but
did not reach the tolerances takes another pass from where the last one left
it, up to ``passes`` in all; any other point outside them (far from its
start, near a singularity) is solved again from its ``q0`` by
:func:`~invcal.compensate.solvers.solve_pose`, whose answer and status it
then takes. Three steps a pass: from the nominal joints of the paper's
calibration area three reach the tolerances for most points, and the few that need a
fourth pay for a second pass instead of every point paying for a fourth step
(``benchmarks/run.py``'s ``invcal_compiled_batched`` row gives the points each
pass accepted; its ``single_point`` task times four steps against three and a
retry on the real-time path, ``kinematic_calibration_4_steps_no_retry``). Where the processor has AVX2 the passes run four points at once
(:mod:`invcal.model.vectorised`, bit for bit CasADi's C of one point at a time).
"""

from __future__ import annotations

import operator

import casadi as ca
import numpy as np

from ..model.compiled import BatchedFunction
from .realtime import newton_solve
from .solvers import solve_pose

#: Newton steps compiled (one pass): from the nominal joints of the paper's calibration area, 3 steps reach
#: 1e-9 mm.
STEPS = 3
#: Passes at most: a point outside the tolerances after one (its steps descending) takes another from
#: where it stopped.
PASSES = 2
#: Points per call of the later passes' map.
RETRY_CHUNK = 16


def newton_inverse_function(robot, steps=STEPS, tol_mm=1e-9, tol_rad=1e-12, name="newton_inverse") -> ca.Function:
    """One point: ``(T (16,) row-major, q0 (n,))`` to ``(q (n,), converged, more)``: the real-time path's Newton
    steps from ``q0`` (:func:`invcal.compensate.realtime.newton_solve`, the descent checked on
    :func:`~invcal.compensate.solvers.solve_pose`'s cost): ``converged`` 1 within ``tol_mm`` and ``tol_rad``
    after descending steps, ``more`` 1 outside them after descending steps."""
    if robot.n != 6:
        raise ValueError(f"the compiled Newton inverse needs 6 joints, the robot has {robot.n}")
    Tv = ca.SX.sym("T", 16)
    q0 = ca.SX.sym("q0", robot.n)
    q, converged, more = newton_solve(robot, ca.reshape(Tv, 4, 4).T, q0, int(steps), tol_mm, tol_rad)
    return ca.Function(name, [Tv, q0], ca.cse([q, converged, more]), ["T", "q0"], ["q", "converged", "more"])


class CompiledInverse:
    """``q`` with ``robot.fk(q) = T`` for a batch: compiled Newton steps, the numpy solver where they fall short.

    Parameters
    ----------
    robot : DHRobot or SerialChain
        Six joints.
    steps : int
        Newton steps per pass.
    passes : int
        Passes at most (each only on the points the ones before left outside the tolerances).
    tol_mm, tol_rad : float
        A point is accepted when its final position and rotation errors are below these (the reference
        solver's defaults).
    chunk : int
        Points per call of the compiled map: 250, so that a batch of 500 points or more shares two cores
        (the threads take whole chunks in turn, the first thread the partial last one first). The later passes, on the few points left, go through a map of
        :data:`RETRY_CHUNK` points, so that they cost about what their points do.
    threads : int, optional
        Threads of the first pass (:class:`~invcal.model.compiled.BatchedFunction`'s default: up to two).
    vector : bool
        Four points at once where the processor can (:mod:`invcal.model.vectorised`, bit for bit CasADi's C
        of the same expression); ``False``: CasADi's C of one point at a time.

    Attributes
    ----------
    compiled : bool
        Whether compiled C is in use (``False``: CasADi's virtual machine, same values).
    engine : str
        The first pass's :attr:`invcal.model.compiled.BatchedFunction.engine`.
    accepted_by_pass : list of int
        Points of the last :meth:`solve` accepted by each pass (the rest went to :func:`solve_pose`).

    Notes
    -----
    One :meth:`solve` at a time per instance (``accepted_by_pass`` is the last call's).
    """

    def __init__(self, robot, steps=STEPS, tol_mm=1e-9, tol_rad=1e-12, chunk=250, passes=PASSES, threads=None,
                 vector=True):
        steps, passes = operator.index(steps), operator.index(passes)  # integers only
        if passes < 1 or steps < 1:
            raise ValueError(f"need at least one step and one pass, got steps={steps}, passes={passes}")
        self.robot = robot
        self.steps, self.passes = steps, passes
        self.tol_mm, self.tol_rad = float(tol_mm), float(tol_rad)
        one = newton_inverse_function(robot, self.steps, self.tol_mm, self.tol_rad)
        self._batched = BatchedFunction(one, chunk, threads, vector=vector)
        self.threads, self.engine = self._batched.threads, self._batched.engine
        # a few points: one thread (a second one's hand-over would cost about what the work does)
        self._again = BatchedFunction(one, RETRY_CHUNK, threads=1, vector=vector) if self.passes > 1 else None
        self.compiled = self._batched.compiled and (self._again is None or self._again.compiled)
        self.accepted_by_pass = []

    def solve(self, T, q0):
        """Solve a batch.

        Parameters
        ----------
        T : array_like, shape (N, 4, 4)
            Target end frames (mm).
        q0 : array_like, shape (N, 6)
            Starts (rad).

        Raises
        ------
        ValueError
            ``T`` not ``(N, 4, 4)``, or ``q0`` not ``(N, n)`` with the same ``N``.

        Returns
        -------
        q : ndarray, shape (N, 6)
        converged : ndarray of bool, shape (N,)
            Within the tolerances (the compiled steps', or else the reference solver's verdict).
        fast : ndarray of bool, shape (N,)
            Accepted from the compiled steps, in any pass (``False``: solved by :func:`solve_pose`).
        """
        T = np.ascontiguousarray(T, dtype=float)
        q0 = np.ascontiguousarray(q0, dtype=float)
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise ValueError(f"T must be (N, 4, 4) target frames, got shape {T.shape}")
        if q0.shape != (T.shape[0], self.robot.n):
            raise ValueError(f"q0 must be ({T.shape[0]}, {self.robot.n}) starts, one per target of T, got shape "
                             f"{q0.shape}")
        N = T.shape[0]
        T16 = T.reshape(N, 16)
        # a non-finite iterate has a NaN error, which passes no comparison: its ok and more are 0
        q, ok, more = self._batched(T16, q0)
        fast = ok[:, 0] == 1.0
        self.accepted_by_pass = [int(fast.sum())]
        for _ in range(self.passes - 1):
            again = np.flatnonzero(more[:, 0] == 1.0)  # descending so far, not there yet
            if again.size == 0:
                break
            q[again], ok_again, more[again] = self._again(T16[again], q[again])  # on from where they stopped
            fast[again] = ok_again[:, 0] == 1.0
            self.accepted_by_pass.append(int(fast[again].sum()))
        converged = fast.copy()
        if not np.all(fast):
            slow = np.flatnonzero(~fast)
            sol = solve_pose(self.robot, T[slow], q0[slow], tol_mm=self.tol_mm, tol_rad=self.tol_rad)
            q[slow] = sol.q
            converged[slow] = sol.converged
        return q, converged, fast
