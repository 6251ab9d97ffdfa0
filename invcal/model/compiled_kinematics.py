"""The chain's poses and geometric Jacobians through compiled C (:mod:`invcal.model.compiled`).

The numpy engine (:meth:`invcal.DHRobot.fk_jacobian`) stays the reference;
this one evaluates the same chain, written once in
:func:`invcal.model.symbolic.geometric_jacobian`, as compiled C over chunks of
points: four points at once (:mod:`invcal.model.vectorised`) where the
processor has AVX2, else CasADi's generated C of one point at a time. With
compilation off it runs on CasADi's virtual machine (the same values to
rounding, slower).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .compiled import BatchedFunction, cos_sin
from .symbolic import geometric_jacobian


def fk_jacobian_function(robot, name="fk_jacobian", trig=False) -> ca.Function:
    """One point: ``q`` ``(n,)`` (rad) to the end frame and the geometric Jacobian, each transposed.

    CasADi is column-major, so the outputs ``T.T`` (``4 x 4``, mm) and ``J.T`` (``n x 6``; mm/rad and
    rad/rad) come out as ``T`` and ``J`` flattened row-wise: numpy's layout, no copy. With ``trig`` the
    inputs are ``cos q`` and ``sin q`` (``n`` each) instead of ``q``.
    """
    if trig:
        c, s = ca.SX.sym("cos_q", robot.n), ca.SX.sym("sin_q", robot.n)
        J, T = geometric_jacobian(None, robot, (c, s))
        inputs, names = [c, s], ["cos_q", "sin_q"]
    else:
        q = ca.SX.sym("q", robot.n)
        J, T = geometric_jacobian(q, robot)
        inputs, names = [q], ["q"]
    return ca.Function(name, inputs, [ca.densify(T.T), ca.densify(J.T)], names, ["T_rowmajor", "J_rowmajor"])


class CompiledKinematics:
    """``fk_jacobian`` of a :class:`~invcal.DHRobot` through compiled C.

    The joints' cosines and sines come from glibc's vector functions (``libmvec``, within 4 ulp of the
    scalar ones, which cost about 60 % of a point's evaluation): inside the four-point kernel
    (:mod:`invcal.model.vectorised`) where the processor has AVX2, else first, for all points at once
    (:func:`invcal.model.compiled.cos_sin`), as the inputs of CasADi's C of the chain.

    Parameters
    ----------
    robot : DHRobot
    chunk : int
        Points per compiled call (the compiled code's size grows with it only by a loop).
    vector : bool
        Four points at once where the processor can (:mod:`invcal.model.vectorised`, with the sines and
        cosines of ``libmvec`` inside the kernel: within 1e-11 mm of the other path, not bit for bit);
        ``False``: CasADi's C of one point at a time, of the cosines and sines :func:`cos_sin` takes first.

    Attributes
    ----------
    compiled : bool
        Whether the compiled library is in use (``False``: the fallback, CasADi's virtual machine).
    engine : str
        :attr:`invcal.model.compiled.BatchedFunction.engine`.
    """

    def __init__(self, robot, chunk=1000, vector=True):
        self.n = robot.n
        # q in, where there is a kernel: it takes the cosines and sines itself (libmvec's)
        self._batched = (BatchedFunction.four_point(fk_jacobian_function(robot), chunk, vector_trig=True)
                         if vector else None)
        self._takes_q = self._batched is not None
        if not self._takes_q:
            self._batched = BatchedFunction(fk_jacobian_function(robot, trig=True), chunk, vector=vector)
        self.compiled = self._batched.compiled
        self.engine = self._batched.engine

    def fk_jacobian(self, q, out=None):
        """End frames and geometric Jacobians, as :meth:`invcal.DHRobot.fk_jacobian`.

        Parameters
        ----------
        q : array_like, shape (..., n)
            Joint values (rad).
        out : tuple of ndarray, optional
            Preallocated ``(T (..., 4, 4), J (..., 6, n))`` (C-contiguous float64), written in place
            and returned (:class:`invcal.model.compiled.BatchedFunction`).

        Returns
        -------
        T : ndarray, shape (..., 4, 4)
            End frames (mm).
        J : ndarray, shape (..., 6, n)
            Geometric Jacobians in world coordinates (mm/rad over rad/rad).
        """
        q = np.asarray(q, dtype=float)
        if q.ndim == 0 or q.shape[-1] != self.n:
            raise ValueError(f"joint values must have shape (..., {self.n}), got {q.shape}")
        batch = q.shape[:-1]
        if out is not None:
            T, J = out
            if T.shape != batch + (4, 4) or J.shape != batch + (6, self.n):
                raise ValueError(f"out: need T {batch + (4, 4)} and J {batch + (6, self.n)}, got {T.shape} and "
                                 f"{J.shape}")
            self._batched(*self._inputs(q), out=(T, J))
            return T, J
        T, J = self._batched(*self._inputs(q))
        return T.reshape(batch + (4, 4)), J.reshape(batch + (6, self.n))

    def _inputs(self, q):
        q = q.reshape(-1, self.n)
        return (q,) if self._takes_q else cos_sin(q)
