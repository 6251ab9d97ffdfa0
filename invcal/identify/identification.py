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
(a tracker's frame). The free parameters follow one written convention
(:func:`invcal.identify.identifiability.select_free`): of parameters that
do the same thing, the base's and tool's are identified and the D-H errors
that duplicate them are held at nominal (``Δd1`` and ``Δθ1``, duplicated by
the base's ``z`` and yaw; the last link's four, by the tool), so the
identified base is the frame in which the nominal first link is exact, for
any row order, noise and platform. What the measurements cannot determine
is refused before solving (:class:`NotIdentifiableError`, an
:class:`~invcal.errors.InputError`), never "identified"; so are too few
measurements (:class:`TooFewMeasurementsError`). A joint that does not move
in the data has the parameters only its motion would separate held at
nominal too, and says so (``extra["unexcited"]``).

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

import io
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.optimize

from ..errors import InputError
from ..measure.registration import RegistrationError, register
from ..model import symbolic
from ..model.parameters import N_COLUMNS, N_FRAME
from ..model.pose import pose_error
from ..model.robot import DHRobot
from .identifiability import (
    LENGTH_SCALE_MM,
    RANK_TOL,
    identifiability,
    parameter_scales,
    select_free,
    structural_free,
    weighted_stack,
)

#: Warn when the free set's condition number (column-scaled Jacobian at the identified model) exceeds this.
WARN_CONDITION = 1e3
#: Warn when a parameter moves more than this many variable scales (1 mm, 1 mrad) from the start.
WARN_MOVE_SCALES = 5.0
#: Warn when the tool point moves more than this (mm) from its start (and from the robot file's [tool]).
WARN_TOOL_MOVE_MM = 20.0
#: The registration's convergence test (tool-point step, mm) and its cap on the alternating iterations.
REGISTRATION_TOL_MM = 1e-9
REGISTRATION_MAX_ITER = 200


class IdentificationInputError(InputError):
    """Measurements or options that cannot give an identification; one line naming the file."""


class TooFewMeasurementsError(IdentificationInputError):
    """Fewer measured coordinates than the free parameters need."""


class NotIdentifiableError(IdentificationInputError):
    """The measurements cannot determine the free parameters (named with the combinations)."""


#: BFGS that stops on "precision loss" (its line search meets rounding) counts as converged only when the
#: quasi-Newton step still to go, ``H^-1 g`` with BFGS's inverse-Hessian estimate, is at most this in every
#: scaled variable (1 mm, 1 mrad): 1 nm or 1 nrad, far below what any measurement determines.
BFGS_PRECISION_STEP = 1e-6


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
    extra : dict
        :func:`identify`: ``registration`` (the start), ``as_given`` (errors
        of the nominal model as given, before registration), ``dropped`` /
        ``redundant`` / ``no_effect`` / ``unexcited`` / ``unexcited_held``
        (what was held at nominal and why), ``condition_number`` (of the
        free set at the identified model), ``warnings`` (one line each).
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
        raise IdentificationInputError(f"{_source(meas)}: measurements have {q.shape[-1]} joints, the robot {model.n}")
    return q, T


def _source(meas):
    return getattr(meas, "source", "") or "measurements"


def _result(method, model, meas, w, free, delta, success, status, iterations, seconds, message="", extra=None):
    _check_inputs(model, meas)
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
    The free set's condition number there goes to ``extra["condition_number"]``.
    """
    try:
        info = identifiability(result.robot, q, w, result.free, frames)
    except ValueError as exc:  # a free parameter with no effect at all at the solution
        info = None
        reason = str(exc)
    if info is not None:
        result.extra["condition_number"] = info.condition_number
        if info.rank == int(result.free.sum()):
            return result
        reason = (f"rank {info.rank} of {int(result.free.sum())} at the solution: the measurements cannot "
                  "separate " + "; ".join(info.null_space))
    result.message = f"solver: {result.status}; {reason}"
    result.success = False
    result.status = "not identifiable"
    return result


class _InterruptWatch:
    """Make a Ctrl-C (SIGINT) during a CasADi solve a ``KeyboardInterrupt`` again.

    CasADi checks for Ctrl-C between IPOPT iterations (``PyErr_CheckSignals``),
    turns the pending ``KeyboardInterrupt`` into its own C++ exception, prints
    a warning and returns normally with status ``NonIpopt_Exception_Thrown``,
    which would read as a solver failure. In the main thread (the only one
    that receives signals) this records the SIGINT with its own handler
    (which still raises, so CasADi still stops the solver), keeps CasADi's
    warning off stderr, and raises ``KeyboardInterrupt`` after the solve
    (where another SIGINT handler is installed, it recognises the interrupt
    by CasADi's warning instead). Elsewhere it does nothing.
    """

    def __enter__(self):
        self.interrupted = False
        self.active = threading.current_thread() is threading.main_thread()
        self.handler = None
        if self.active:
            if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
                self.handler = signal.signal(signal.SIGINT, self._on_sigint)
            self.stderr, self.buffer = sys.stderr, io.StringIO()
            sys.stderr = self.buffer
        return self

    def _on_sigint(self, signum, frame):
        self.interrupted = True
        raise KeyboardInterrupt

    def __exit__(self, exc_type, exc, tb):
        if not self.active:
            return False
        if self.handler is not None:
            signal.signal(signal.SIGINT, self.handler)
        sys.stderr = self.stderr
        text = self.buffer.getvalue()
        if "KeyboardInterruptException" in text:
            self.interrupted = True
            text = "".join(line for line in text.splitlines(True) if "KeyboardInterruptException" not in line)
        if text:
            sys.stderr.write(text)
        if self.interrupted and exc_type is None:
            raise KeyboardInterrupt
        return False


def _enough(meas, count, per, p, kind):
    """Refuse fewer measured coordinates than ``p`` free parameters need (more than ``p``)."""
    if count * per <= p:
        need = p // per + 1
        raise TooFewMeasurementsError(
            f"{_source(meas)}: {count} {kind} give {count * per} measured coordinates ({per} each); the {p} free "
            f"parameters need more than {p}, at least {need} {kind} (a calibration uses several times more)")


def _undetermined(selection, names):
    """What the measurements cannot determine, in a few words: the combinations if few, else who is in them."""
    p = int(selection.free.sum())
    if selection.free_info is None:  # free parameters that move nothing in these measurements
        return "; ".join(selection.undetermined)
    head = f"rank {selection.free_info.rank} of {p}, relative tolerance {RANK_TOL:.0e} on the column-scaled Jacobian".replace("e-0", "e-")
    combos = selection.undetermined
    if len(combos) <= 2:
        return f"{head}; they cannot separate {'; '.join(combos)}"
    involved = [n for n in names if any(f" {n}" in f" {c}" for c in combos)]
    return f"{head}; {len(combos)} combinations of {', '.join(involved)} are undetermined"


def _as_given(model, meas, position_only):
    """Mean errors of the nominal model as given (its own base and tool), before any registration."""
    e = residuals_of(model, meas, position_only)
    out = {"position_mm_mean": float(np.linalg.norm(e[:, :3], axis=1).mean())}
    if not position_only:
        out["orientation_deg_mean"] = float(np.degrees(np.linalg.norm(e[:, 3:], axis=1)).mean())
    # the measurements are in the robot's base frame unless the file says where the base is ([base]); a
    # position-only file (a tracker's) is in the instrument's frame, where the bare nominal model means nothing
    out["meaningful"] = bool(not np.array_equal(model.base, np.eye(4)) or getattr(meas, "orientation", True))
    return out


def _warnings(result, start_tool, given_tool):
    """One line per thing in a successful identification that deserves a look (condition, large moves)."""
    out = []
    cond = result.extra.get("condition_number")
    p = int(result.free.sum())
    if cond is not None and cond > WARN_CONDITION:
        out.append(f"the {p} free parameters are poorly determined: condition number {cond:.3g} of the column-scaled "
                   f"identification Jacobian (above {WARN_CONDITION:g}); measure poses that move every joint further")
    model = result.model
    frames = result.frame_errors is not None
    names = model.error_names(frames)
    scales = parameter_scales(model, frames)
    full = np.concatenate([result.delta.ravel(), result.frame_errors if frames else []])
    moved = [(nm, v, sc) for nm, v, sc, f in zip(names, full, scales, result.free) if f and abs(v) > WARN_MOVE_SCALES * sc]
    if moved:
        terms = ", ".join(f"{nm} {v / sc:+.3g} {'mm' if sc == LENGTH_SCALE_MM else 'mrad'}" for nm, v, sc in moved)
        out.append(f"{len(moved)} parameters moved more than {WARN_MOVE_SCALES:g} variable scales (1 mm for lengths, "
                   f"1 mrad for angles) from the start: {terms}; check that such errors are plausible for this robot "
                   "(large moves the residuals do not need are parameters trading against each other)")
    if frames and result.extra.get("tool") == "point":
        tool = result.robot.tool[:3, 3]
        for ref, what in ((start_tool, "its start (the registration)"), (given_tool, "the robot file's [tool]")):
            if ref is not None and np.linalg.norm(tool - ref) > WARN_TOOL_MOVE_MM:
                out.append(f"the tool point moved {np.linalg.norm(tool - ref):.1f} mm from {what} (more than "
                           f"{WARN_TOOL_MOVE_MM:g} mm): a reflector is where it is mounted; a fit that moves it this "
                           "far trades it against the robot's own errors, whatever the residuals say")
    return out


def identify(model: DHRobot, meas, weights: PoseWeights = PoseWeights(), free=None, method="ipopt",
             tol=1e-10, max_iter=3000, frames=False, tool=None, registration=True,
             progress=None) -> IdentificationResult:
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
        Parameters to identify; the others stay at zero error. Default: the
        convention's set (:func:`invcal.identify.identifiability.select_free`:
        the base and tool first, the D-H errors that duplicate them held at
        nominal), which the measurements must determine.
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
    progress : callable, optional
        Called with one line (what is solved for, how many parameters) when
        every check has passed, just before the solve: a refusal comes
        before it.

    Returns
    -------
    IdentificationResult
        ``model`` is the start (after registration); ``extra`` holds the
        registration, the tool kind, the parameters left out and why, the
        free set's condition number and the warnings.

    Raises
    ------
    TooFewMeasurementsError
        Fewer measured coordinates (6 per pose, 3 per position) than the
        free parameters need.
    NotIdentifiableError
        The measurements do not determine the convention's free set (named).
    IdentificationInputError
        Anything else the data or options cannot give, e.g. a registration
        that fails (points on one line).
    KeyboardInterrupt
        Ctrl-C during the solve (never reported as a solver failure).
    """
    q, T = _check_inputs(model, meas)
    measured_orientation = getattr(meas, "orientation", True)
    tool = tool or ("frame" if measured_orientation else "point")
    if tool not in ("point", "frame"):
        raise IdentificationInputError(f"tool must be 'point' or 'frame', got {tool!r}")
    # a point has no orientation: with a tool point only the measured positions are fitted
    position_only = not measured_orientation or (frames and tool == "point")
    if frames and position_only and tool == "frame":
        raise IdentificationInputError(f"{_source(meas)}: position-only measurements cannot determine a tool frame's "
                                       "rotation; identify the tool as a point (tool='point')")
    w = weights.diagonal().copy()
    if position_only:
        w[3:] = 0.0
    n_dh = N_COLUMNS * model.n
    M = q.shape[0]
    per, kind = (3, "positions") if position_only else (6, "poses")
    extra = {"position_only": position_only, "tool": tool if frames else None}
    allowed = np.ones(n_dh + (N_FRAME if frames else 0), dtype=bool)
    if frames and tool == "point":
        allowed[n_dh + 9 : n_dh + 12] = False  # the tool's rotation moves no point
    if free is None:  # the count the convention gives the nominal model, before a registration that needs 3 poses
        _enough(meas, M, per, int(structural_free(model, w, frames, allowed)[1].sum()), kind)
    start = model
    given_tool = model.tool[:3, 3].copy() if not np.array_equal(model.tool, np.eye(4)) else None
    if frames and registration:
        try:
            reg = register(model, q, T[:, :3, 3], None if (position_only or tool == "point") else T[:, :3, :3],
                           tool_guess=model.tool[:3, 3] if model.has_frames else None,
                           tol_mm=REGISTRATION_TOL_MM, max_iter=REGISTRATION_MAX_ITER)
        except RegistrationError as exc:
            raise IdentificationInputError(f"{_source(meas)}: registration of the nominal model onto the "
                                           f"measurements failed: {exc}") from None
        tool_frame = reg.tool
        if tool == "point" and model.has_frames:
            tool_frame[:3, :3] = model.tool[:3, :3]
        start = model.with_frames(reg.base, tool_frame, tool_point=tool == "point")
        extra["registration"] = {"rms_mm": reg.rms_mm, "iterations": reg.iterations, "converged": reg.converged,
                                 "step_mm": reg.step_mm, "description": reg.describe()}
        extra["as_given"] = _as_given(model, meas, position_only)
    if frames and not registration:
        start = model.with_frames(model.base, model.tool, tool_point=tool == "point")
    selection = select_free(start, q, w, frames, allowed)
    extra["identifiability"] = selection.info
    extra["unidentifiable"] = list(selection.info.null_space)
    extra["no_effect"] = list(selection.no_effect)
    extra["redundant"] = list(selection.redundant)
    extra["unexcited"] = [str(u) for u in selection.unexcited]
    extra["unexcited_held"] = list(selection.unexcited_held)
    names = start.error_names(frames)
    if free is None:
        free = selection.free
        extra["dropped"] = list(selection.dropped)
        _enough(meas, M, per, int(free.sum()), kind)
        if selection.undetermined:
            raise NotIdentifiableError(f"{_source(meas)}: the {M} {kind} do not determine the {int(free.sum())} free "
                                       f"parameters ({_undetermined(selection, names)}); measure more, and more "
                                       "varied, poses")
        extra["condition_number_start"] = selection.free_info.condition_number
    else:
        free = np.asarray(free, dtype=bool)
        if free.shape != allowed.shape:
            raise IdentificationInputError(f"free must have {allowed.size} entries, got {free.shape}")
        useless = [nm for nm, f, a in zip(names, free, allowed) if f and not a]
        if useless:
            return _result(method, start, meas, w, free, np.zeros(allowed.size), False, "not identifiable", 0, 0.0,
                           f"{', '.join(useless)} cannot be identified from {'positions' if position_only else 'poses'}"
                           f" of a tool {tool}", extra)
        still = [nm for nm, f in zip(names, free) if f and nm in set(selection.unexcited_held)]
        if still:
            raise NotIdentifiableError(f"{_source(meas)}: {', '.join(extra['unexcited'])} does not move, so "
                                       f"{', '.join(still)} cannot be identified; leave them out of the free set")
        extra["dropped"] = [nm for nm, f in zip(names, free) if not f]
    if progress is not None:
        what = "D-H errors, base and tool" if frames else "D-H errors"
        progress(f"identifying {what} ({int(free.sum())} parameters, {len(extra['dropped'])} held at nominal) from "
                 f"{M} {'poses' if measured_orientation else 'positions (position-only)'} ({method}) ...")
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
        with _InterruptWatch():
            sol = solver(x0=x0)
        seconds = time.perf_counter() - t0
        stats = solver.stats()
        status = stats["return_status"]
        result = _result("ipopt", model, meas, w, free, problem.delta(sol["x"]), status == "Solve_Succeeded",
                         status, stats["iter_count"], seconds, extra=extra)
    elif method == "bfgs":
        def fun(x):
            f, g = problem.fg(x)
            return float(f), np.asarray(g, dtype=float).ravel()

        t0 = time.perf_counter()
        res = scipy.optimize.minimize(fun, x0, jac=True, method="BFGS",
                                      options={"gtol": tol, "maxiter": max_iter})
        seconds = time.perf_counter() - t0
        success, message = bool(res.success), str(res.message)
        gradient = float(np.max(np.abs(res.jac))) if np.size(res.jac) else 0.0
        # the quasi-Newton step still to go, in scaled variables (1 mm, 1 mrad): how far the minimum is
        step = float(np.max(np.abs(res.hess_inv @ res.jac))) if np.size(res.jac) else 0.0
        if not success and res.status == 2 and step <= BFGS_PRECISION_STEP:
            # the line search ran into rounding at the minimum, and the step left (which accounts for the
            # conditioning, unlike the gradient) is below a nanometre; anything else stays a failure
            success = True
            message = (f"converged to rounding: {message.rstrip('.')}; step left {step:.2g} scaled units "
                       f"(<= {BFGS_PRECISION_STEP:g}), gradient {gradient:.2g}")
        result = _result("bfgs", model, meas, w, free, problem.delta(res.x), success, message,
                         res.nit, seconds, extra={**extra, "function_evaluations": int(res.nfev),
                                                  "gradient_inf_norm": gradient,
                                                  "step_left": step})
    else:
        raise IdentificationInputError(f"unknown method {method!r} (ipopt or bfgs)")
    result = _checked(result, q, w, frames)
    result.extra["warnings"] = _warnings(result, start.tool[:3, 3].copy(), given_tool) if result.success else []
    return result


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

    Position-only measurements (no orientation measured) fit the positions
    alone: the rotation rows get weight zero (their residuals are not
    measured), so nothing is NaN; parameters that then move nothing make
    the normal matrix singular and are named.
    """
    q, _ = _check_inputs(model, meas)
    position_only = not getattr(meas, "orientation", True)
    w = weights.diagonal().copy()
    if position_only:
        w[3:] = 0.0
    n4 = N_COLUMNS * model.n
    free = np.ones(n4, dtype=bool) if free is None else np.asarray(free, dtype=bool)
    delta = np.zeros(n4)
    extra = {"position_only": position_only}
    t0 = time.perf_counter()
    for it in range(1, max_iter + 1):
        current = model.with_errors(delta)
        try:
            info = identifiability(current, q, w, free)
        except ValueError as exc:  # a free parameter moves nothing that is measured
            return _result("linear", model, meas, w, free, delta, False, "singular normal matrix", it,
                           time.perf_counter() - t0, str(exc), extra)
        if not np.isfinite(info.condition_number) or info.condition_number > cond_limit:
            message = (f"rank {info.rank} of {free.sum()} parameters, condition number "
                       f"{info.condition_number:.3g}; unidentifiable: {'; '.join(info.null_space) or 'none'}")
            return _result("linear", model, meas, w, free, delta, False,
                           "singular normal matrix", it, time.perf_counter() - t0, message,
                           {**extra, "rank": info.rank, "condition_number": info.condition_number})
        A = weighted_stack(current, q, w)[:, free]
        e = residuals_of(current, meas, position_only)
        b = (np.nan_to_num(e) * np.sqrt(w)).ravel()  # unmeasured rotations: NaN residual, weight 0
        normal = A.T @ A
        try:
            chol = np.linalg.cholesky(normal)
        except np.linalg.LinAlgError:
            return _result("linear", model, meas, w, free, delta, False,
                           "singular normal matrix", it, time.perf_counter() - t0, "Cholesky factorisation failed",
                           extra)
        step = np.linalg.solve(chol.T, np.linalg.solve(chol, A.T @ b))
        delta[free] += step
        if np.max(np.abs(step / parameter_scales(model)[free])) < step_tol:
            return _result("linear", model, meas, w, free, delta, True,
                           "converged", it, time.perf_counter() - t0, extra=extra)
    return _result("linear", model, meas, w, free, delta, False,
                   "iteration limit", max_iter, time.perf_counter() - t0, extra=extra)
