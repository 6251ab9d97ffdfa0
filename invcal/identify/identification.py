"""Kinematic identification: D-H errors from measured flange poses (section 2.1).

Weighted nonlinear least squares over the free D-H errors ``Δk``::

    min_Δk  1/(2 M) Σ_l e_l^T Q e_l,    e_l = pose_error(z_l, f(k + Δk, q_l))

``z_l`` the measured flange pose at commanded joint values ``q_l``, ``f`` the
model's forward kinematics, ``Q = diag(1, 1, 1, L², L², L²)`` in 1/mm² with
``L`` (mm/rad) the position/orientation balance of :class:`PoseWeights`.
Position-only measurements (a laser tracker) use ``e_l = p_l - p(k + Δk, q_l)``.

With ``frames=True`` the errors of the robot's base frame (6) and of the
measured tool point (3) or frame (6) are identified too. The start comes
from :func:`invcal.measure.registration.register`, a closed-form rigid registration
of the nominal model onto the measurements, so the base may be anywhere
(a tracker's frame); the identifiability analysis then chooses the free
parameters and names what the base and tool absorb (``Δd1`` with the base's
``z``, ``Δθ1`` with its yaw, the last link's parameters with the tool). A
free set the measurements cannot determine is refused, never "identified".

Three solvers:

* :func:`identify` with ``method="ipopt"``: IPOPT through CasADi with exact
  first and second derivatives; variables scaled (1 mm, 1 mrad). Only
  IPOPT's ``Solve_Succeeded`` counts as success.
* ``method="bfgs"``: the paper's quasi-Newton search, SciPy's BFGS on the same
  objective and exact gradient.
* :func:`identify_linear`: the linear least-squares method on the
  identification Jacobian (iterated normal equations), which the paper
  reports failing; it stops and says why when the normal matrix is singular.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.optimize

from ..measure.registration import register
from ..model import symbolic
from ..model.parameters import N_COLUMNS, N_FRAME, is_length
from ..model.pose import pose_error
from ..model.robot import DHRobot
from .identifiability import identifiability, select_free, weighted_stack

#: Variable scales: a scaled variable of 1 is 1 mm or 1 mrad.
LENGTH_SCALE_MM = 1.0
ANGLE_SCALE_RAD = 1e-3


@dataclass(frozen=True)
class PoseWeights:
    """The weight ``Q = diag(1, 1, 1, L², L², L²)`` (1/mm²) of a pose error.

    ``L = balance_mm_per_rad`` turns a rotation error (rad) into the position
    error (mm) it weighs as much as: with the default 500 mm/rad an
    orientation error of 1 mrad counts like 0.5 mm, the displacement it
    causes half a metre from the flange, about the size of the arm.
    ``L = 1`` is the paper's ``Q = I`` with mm and rad, which makes
    orientation nearly weightless; ``L = 0`` ignores orientation.
    """

    balance_mm_per_rad: float = 500.0

    def diagonal(self) -> np.ndarray:
        """``(6,)`` diagonal of ``Q``."""
        L2 = float(self.balance_mm_per_rad) ** 2
        return np.array([1.0, 1.0, 1.0, L2, L2, L2])


PAPER_WEIGHTS = PoseWeights(1.0)


def parameter_scales(robot: DHRobot, frames=False) -> np.ndarray:
    """``(4 n [+ 12],)`` variable scales: 1 mm for lengths, 1 mrad for angles."""
    return np.where(is_length(robot.n, robot.hayati, frames), LENGTH_SCALE_MM, ANGLE_SCALE_RAD)


@dataclass
class IdentificationResult:
    """Outcome of an identification.

    Attributes
    ----------
    method : str
    model : DHRobot
        The robot whose errors were identified (as given, e.g. with Hayati links).
    robot : DHRobot
        ``model`` with the identified errors folded in.
    delta : ndarray, shape (n, 4)
        Identified D-H errors, layout of :mod:`invcal.model.parameters` (fixed ones 0).
    free : ndarray of bool, shape (4 n,) or (4 n + 12,)
    success : bool
        Converged as the solver defines it (IPOPT: ``Solve_Succeeded`` only).
    status : str
        The solver's own status or a reason for failure.
    iterations : int
    time_s : float
        Wall time of the solve (s), excluding problem construction.
    objective : float
        ``1/(2M) Σ e^T Q e`` at the result (mm²).
    residuals_before, residuals : ndarray, shape (M, 6)
        ``pose_error(measured, model)`` before and after (mm, rad).
    message : str
        Details, e.g. the rank found by the linear method.
    """

    method: str
    model: DHRobot
    robot: DHRobot
    delta: np.ndarray
    free: np.ndarray
    success: bool
    status: str
    iterations: int
    time_s: float
    objective: float
    residuals_before: np.ndarray
    residuals: np.ndarray
    message: str = ""
    extra: dict = field(default_factory=dict)
    frame_errors: np.ndarray = None  #: (12,) base and tool errors when identified, else None
    #: :class:`invcal.identify.identifiability.Identifiability` of the allowed parameters at the start (identify only)
    identifiability: object = None

    def statistics(self) -> dict:
        """Mean / SD / max of position (mm) and orientation (deg) errors, before and after."""
        out = {}
        for tag, e in (("before", self.residuals_before), ("after", self.residuals)):
            pos = np.linalg.norm(e[:, :3], axis=1)
            ori = np.degrees(np.linalg.norm(e[:, 3:], axis=1))
            for name, v in (("position_mm", pos), ("orientation_deg", ori)):
                out[f"{tag}_{name}_mean"] = float(v.mean())
                out[f"{tag}_{name}_sd"] = float(v.std(ddof=1)) if v.size > 1 else 0.0
                out[f"{tag}_{name}_max"] = float(v.max())
        return out


def _objective(residuals, w):
    used = w > 0  # position-only residuals have NaN rotation parts, weighted 0
    return 0.5 * float(np.mean(np.sum(w[used] * residuals[:, used] ** 2, axis=1)))


def residuals_of(robot, meas, position_only=None) -> np.ndarray:
    """``(M, 6)`` residuals ``pose_error(measured, robot)`` (mm, rad); NaN rotation parts when position-only.

    ``position_only`` defaults to the measurements' own (no orientation measured).
    """
    q, T = np.asarray(meas.q, float), np.asarray(meas.T, float)
    if position_only is None:
        position_only = not getattr(meas, "orientation", True)
    if not position_only:
        return pose_error(T, robot.fk(q))
    e = np.full((q.shape[0], 6), np.nan)
    e[:, :3] = T[:, :3, 3] - robot.fk(q)[:, :3, 3]
    return e


class _Problem:
    """The identification objective as CasADi functions of the scaled free variables.

    The per-pose cost ``1/2 e^T Q e`` is one small SX function of
    ``(q, z, Δk)``, built once and mapped over the M poses in an MX graph, so
    its exact derivatives are built once too (a fully expanded SX objective
    of M poses takes seconds to differentiate).
    """

    def __init__(self, model: DHRobot, q, T, w, free, frames=False, position_only=False):
        self.model = model
        self.free = free
        self.frames = frames
        self.scale = parameter_scales(model, frames)[free]
        M = q.shape[0]
        n4 = N_COLUMNS * model.n + (12 if frames else 0)
        qs = ca.SX.sym("q", model.n)
        Ts = ca.SX.sym("T", 4, 4)
        dks = ca.SX.sym("dk", n4)
        Tm = model.casadi_fk(frames)(qs, dks)
        if position_only:  # the rotation block of Ts is not measured (NaN) and never read
            e = Ts[:3, 3] - Tm[:3, 3]
            cost = ca.Function("cost", [qs, Ts, dks], [0.5 * ca.sum1(ca.DM(w[:3]) * e**2)])
        else:
            e = symbolic.pose_error(Ts, Tm)
            cost = ca.Function("cost", [qs, Ts, dks], [0.5 * ca.sum1(ca.DM(w) * e**2)])
        x = ca.MX.sym("x", int(free.sum()))
        select = np.zeros((n4, int(free.sum())))
        select[np.flatnonzero(free), np.arange(int(free.sum()))] = self.scale
        dk = ca.mtimes(ca.DM(select), x)
        T = np.where(np.isnan(T), 0.0, T) if position_only else T  # unread entries: keep NaN out of the graph
        f = ca.sum2(cost.map(M, "serial")(ca.DM(q.T), ca.DM(np.hstack(list(T))), ca.repmat(dk, 1, M))) / M
        self.x = x
        self.f = f
        self.fg = ca.Function("fg", [x], [f, ca.gradient(f, x)])

    def delta(self, x):
        """The full error vector ``(4 n [+ 12],)`` of scaled free variables ``x``."""
        dk = np.zeros(self.free.size)
        dk[self.free] = self.scale * np.asarray(x, dtype=float).ravel()
        return dk


def _check_inputs(model, meas):
    q, T = np.asarray(meas.q, float), np.asarray(meas.T, float)
    if q.ndim != 2 or q.shape[1] != model.n:
        raise ValueError(f"measurements have {q.shape[-1]} joints, the robot {model.n}")
    return q, T


def _result(method, model, meas, w, free, delta, success, status, iterations, seconds, message="", extra=None):
    q, T = _check_inputs(model, meas)
    extra = dict(extra or {})
    info = extra.pop("identifiability", None)
    delta = np.asarray(delta, dtype=float).ravel()
    robot = model.with_errors(delta)
    position_only = extra.get("position_only")
    before = residuals_of(model, meas, position_only)
    after = residuals_of(robot, meas, position_only)
    n4 = N_COLUMNS * model.n
    frame = delta[n4:].copy() if delta.size > n4 else None
    return IdentificationResult(method, model, robot, delta[:n4].reshape(model.n, N_COLUMNS), free, bool(success),
                                status, int(iterations), float(seconds), _objective(after, w), before, after,
                                message, extra, frame, info)


def _checked(result, q, w, frames):
    """Refuse a solution along which the chosen free parameters are not identifiable.

    A given free set may be rank deficient at the start (all 24 D-H errors of
    a robot with exactly parallel axes) yet regular at the solution, where
    the axes are no longer parallel; identifiability is judged there. Where
    it is deficient the solver's answer is one point of a continuum: it is
    reported as ``"not identifiable"``, with the combinations, not as success.
    """
    if not result.extra.get("check_at_solution"):
        return result
    info = identifiability(result.robot, q, w, result.free, frames)
    if info.rank < int(result.free.sum()):
        result.success = False
        result.message = (f"solver: {result.status}; rank {info.rank} of {int(result.free.sum())} at the solution: "
                          "the measurements cannot separate " + "; ".join(info.null_space))
        result.status = "not identifiable"
    return result


def identify(model: DHRobot, meas, weights: PoseWeights = PoseWeights(), free=None, method="ipopt",
             tol=1e-10, max_iter=3000, frames=False, tool=None, registration=True) -> IdentificationResult:
    """Identify the D-H errors of ``model`` (and with ``frames`` its base and tool) from measurements.

    Parameters
    ----------
    model : DHRobot
        The nominal model (use :meth:`~invcal.DHRobot.with_hayati` for
        nearly parallel axes); its base and tool frames, if any, are the
        starting guess when ``registration`` is off.
    meas : Measurements
        Commanded joint values and measured poses (or positions only) of the
        end frame, instrument coordinates.
    weights : PoseWeights
        Position/orientation balance (orientation is unweighted for
        position-only measurements).
    free : array_like of bool, shape (4 n,) or (4 n + 12,), optional
        Parameters to identify; the others stay at zero error. Default: an
        identifiable subset chosen by :func:`invcal.identify.identifiability.select_free`.
        A given set that the measurements do not determine is refused
        (``success=False``, status ``"not identifiable"``, the combinations
        named in ``message``).
    method : {"ipopt", "bfgs"}
    frames : bool
        Identify the base and tool frames with the D-H errors (the paper
        identified neither).
    tool : {"frame", "point"}, optional
        What is measured on the tool: a frame (6 parameters) or a point (3:
        its rotation means nothing, and only the measured positions are
        fitted, whatever the file holds); default ``"point"`` for
        position-only measurements, ``"frame"`` otherwise. The identified
        robot of a point has ``tool_point`` set.
    registration : bool
        With ``frames``, start from the closed-form registration of the model
        onto the measurements (:func:`invcal.measure.registration.register`).
    tol : float
        IPOPT ``tol`` (scaled NLP error) or BFGS ``gtol`` (gradient norm).
    max_iter : int

    Returns
    -------
    IdentificationResult
        ``model`` is the start (after registration); ``extra`` holds the
        registration, the tool kind and the parameters left out and why.
    """
    q, T = _check_inputs(model, meas)
    measured_orientation = getattr(meas, "orientation", True)
    tool = tool or ("frame" if measured_orientation else "point")
    if tool not in ("point", "frame"):
        raise ValueError(f"tool must be 'point' or 'frame', got {tool!r}")
    # a point has no orientation: with a tool point only the measured positions are fitted
    position_only = not measured_orientation or (frames and tool == "point")
    if frames and position_only and tool == "frame":
        raise ValueError(f"{getattr(meas, 'source', '') or 'measurements'}: position-only measurements cannot "
                         "determine a tool frame's rotation; identify the tool as a point (tool='point')")
    w = weights.diagonal().copy()
    if position_only:
        w[3:] = 0.0
    n_dh = N_COLUMNS * model.n
    extra = {"position_only": position_only, "tool": tool if frames else None}
    start = model
    if frames and registration:
        reg = register(model, q, T[:, :3, 3], None if (position_only or tool == "point") else T[:, :3, :3],
                       tool_guess=model.tool[:3, 3] if model.has_frames else None)
        tool_frame = reg.tool
        if tool == "point" and model.has_frames:
            tool_frame[:3, :3] = model.tool[:3, :3]
        start = model.with_frames(reg.base, tool_frame, tool_point=tool == "point")
        extra["registration"] = {"rms_mm": reg.rms_mm, "iterations": reg.iterations, "converged": reg.converged}
    if frames and not registration:
        start = model.with_frames(model.base, model.tool, tool_point=tool == "point")
    allowed = np.ones(n_dh + (N_FRAME if frames else 0), dtype=bool)
    if frames and tool == "point":
        allowed[n_dh + 9 : n_dh + 12] = False  # the tool's rotation moves no point
    selection = select_free(start, q, w, frames, allowed)
    extra["identifiability"] = selection.info
    extra["unidentifiable"] = list(selection.info.null_space)
    extra["no_effect"] = list(selection.no_effect)
    if free is None:
        free = selection.free
        extra["dropped"] = list(selection.dropped)
    else:
        free = np.asarray(free, dtype=bool)
        if free.shape != allowed.shape:
            raise ValueError(f"free must have {allowed.size} entries, got {free.shape}")
        names = start.error_names(frames)
        useless = [nm for nm, f, a in zip(names, free, allowed) if f and not a]
        if useless:
            return _result(method, start, meas, w, free, np.zeros(allowed.size), False, "not identifiable", 0, 0.0,
                           f"{', '.join(useless)} cannot be identified from {'positions' if position_only else 'poses'}"
                           f" of a tool {tool}", extra)
        extra["dropped"] = [nm for nm, f in zip(names, free) if not f]
        extra["check_at_solution"] = True
    problem = _Problem(start, q, T, w, free, frames, position_only)
    model = start
    x0 = np.zeros(int(free.sum()))
    if method == "ipopt":
        solver = ca.nlpsol(
            "identification", "ipopt", {"x": problem.x, "f": problem.f},
            {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
             "ipopt.tol": tol, "ipopt.max_iter": max_iter},
        )
        t0 = time.perf_counter()
        sol = solver(x0=x0)
        seconds = time.perf_counter() - t0
        stats = solver.stats()
        status = stats["return_status"]
        return _checked(_result("ipopt", model, meas, w, free, problem.delta(sol["x"]), status == "Solve_Succeeded",
                                status, stats["iter_count"], seconds, extra=extra), q, w, frames)
    if method == "bfgs":
        def fun(x):
            f, g = problem.fg(x)
            return float(f), np.asarray(g, dtype=float).ravel()

        t0 = time.perf_counter()
        res = scipy.optimize.minimize(fun, x0, jac=True, method="BFGS",
                                      options={"gtol": tol, "maxiter": max_iter})
        seconds = time.perf_counter() - t0
        return _checked(_result("bfgs", model, meas, w, free, problem.delta(res.x), res.success, str(res.message),
                                res.nit, seconds, extra={**extra, "function_evaluations": int(res.nfev)}), q, w, frames)
    raise ValueError(f"unknown method {method!r} (ipopt or bfgs)")


def identify_linear(model: DHRobot, meas, weights: PoseWeights = PoseWeights(), free=None,
                    max_iter=50, step_tol=1e-12, cond_limit=1e12) -> IdentificationResult:
    """The linear least-squares method on the identification Jacobian.

    Iterates ``Δk += (A^T A)^-1 A^T b`` with ``A`` the stacked weighted
    identification Jacobian at the current estimate and ``b`` the weighted
    pose residuals, solving the normal equations by Cholesky. Stops with
    ``success=False`` and status ``"singular normal matrix"`` when ``A^T A``
    is singular to working precision (condition number of the column-scaled
    ``A`` above ``cond_limit``), reporting the rank and the unidentifiable
    combinations, which is what happens with all ``4 n`` D-H errors of a
    robot with parallel joint axes, as in the paper.
    """
    q, T = _check_inputs(model, meas)
    w = weights.diagonal()
    n4 = N_COLUMNS * model.n
    free = np.ones(n4, dtype=bool) if free is None else np.asarray(free, dtype=bool)
    delta = np.zeros(n4)
    t0 = time.perf_counter()
    for it in range(1, max_iter + 1):
        current = model.with_errors(delta)
        info = identifiability(current, q, w, free)
        if not np.isfinite(info.condition_number) or info.condition_number > cond_limit:
            message = (f"rank {info.rank} of {free.sum()} parameters, condition number "
                       f"{info.condition_number:.3g}; unidentifiable: {'; '.join(info.null_space) or 'none'}")
            return _result("linear", model, meas, w, free, delta, False,
                           "singular normal matrix", it, time.perf_counter() - t0, message,
                           {"rank": info.rank, "condition_number": info.condition_number})
        A = weighted_stack(current, q, w)[:, free]
        b = (pose_error(T, current.fk(q)) * np.sqrt(w)).ravel()
        normal = A.T @ A
        try:
            chol = np.linalg.cholesky(normal)
        except np.linalg.LinAlgError:
            return _result("linear", model, meas, w, free, delta, False,
                           "singular normal matrix", it, time.perf_counter() - t0, "Cholesky factorisation failed")
        step = np.linalg.solve(chol.T, np.linalg.solve(chol, A.T @ b))
        delta[free] += step
        if np.max(np.abs(step / parameter_scales(model)[free])) < step_tol:
            return _result("linear", model, meas, w, free, delta, True,
                           "converged", it, time.perf_counter() - t0)
    return _result("linear", model, meas, w, free, delta, False,
                   "iteration limit", max_iter, time.perf_counter() - t0)
