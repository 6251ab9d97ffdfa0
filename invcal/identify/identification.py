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

With ``joint_regressors`` ``R`` ``(M, n, k)`` (:func:`identify`) row ``l``
is predicted at joints ``q_l + R_l p`` and the ``k`` parameters ``p`` are
identified with the errors in the same problem: a compliance per joint with
``R_l`` the gravity torques (:mod:`invcal.compensate.compliance`), or any
other joint error linear in known functions of the configuration.

Three solvers:

* :func:`identify` with ``method="ipopt"``: IPOPT through CasADi with exact
  first derivatives and exact or Gauss-Newton second derivatives; variables
  scaled (1 mm, 1 mrad). Only IPOPT's ``Solve_Succeeded`` counts as success,
  and the result records the test that stopped it (``extra["stopping"]``).
  Two engines give IPOPT the same objective (:data:`ENGINES`): the batched
  one (:mod:`invcal.identify.least_squares`, the default with the
  Gauss-Newton Hessian) evaluates the residuals and their Jacobian over the
  rows in chunks, so its time per row is about that of the identification
  Jacobian and its memory does not grow with a symbolic expression per row;
  the graph one maps one CasADi expression over the rows (exact Hessian,
  joint regressors).
* ``method="bfgs"``: the paper's quasi-Newton search, SciPy's BFGS on the same
  objective and exact gradient.
* :func:`identify_linear`: the linear least-squares method on the
  identification Jacobian (iterated normal equations), which the paper
  reports failing; it stops and says why when the normal matrix is singular.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.optimize

from ..errors import InputError
from ..interrupts import InterruptWatch
from ..measure.registration import RegistrationError, register
from ..model import symbolic
from ..model.parameters import N_COLUMNS
from ..model.pose import pose_error
from ..model.robot import DHRobot
from .identifiability import (
    ANGLE_SCALE_RAD,
    LENGTH_SCALE_MM,
    RANK_TOL,
    analyse,
    identifiability,
    measurable_errors,
    measured_factor,
    measured_stack,
    parameter_scales,
    select_free,
    structural_free,
    weighted_stack,
)
from .least_squares import (
    LOSSES,
    BatchedObjective,
    HessianCallback,
    ObjectiveCallback,
    loss_function,
    robust_along,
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
    #: With joint regressors (:func:`identify`'s ``joint_regressors``): their parameters' names, ``(k,)``
    #: identified values (units of the names, e.g. rad per N m) and posterior standard deviations (NaN where
    #: the posterior is singular); ``()`` and None otherwise
    regressor_names: tuple = ()
    regressor_values: np.ndarray = None
    regressor_sd: np.ndarray = None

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


def marker_rows(robot, meas):
    """``(M,)`` index of each row's marker into ``robot.marker_names``, or None when the rows measure one point.

    Raises
    ------
    IdentificationInputError
        Markers in the measurements that ``robot`` cannot carry (a D-H
        robot), or a marker the robot does not have.
    """
    names = tuple(getattr(meas, "marker", ()) or ())
    if not names:
        return None
    if not robot.marker_names:
        raise IdentificationInputError(
            f"{_source(meas)}: the rows measure several markers ({', '.join(dict.fromkeys(names))}); {robot.name or 'the robot'} "
            "has none (a D-H robot measures one point: give a placement-form robot file or a URDF)")
    try:
        return meas.marker_index(robot.marker_names)
    except ValueError as exc:
        raise IdentificationInputError(f"{_source(meas)}: {exc}") from None


def with_measured_markers(model, meas):
    """``model`` with the measurements' markers, in their order of first appearance: the robot file's points
    where it has them, the flange origin (a start for the registration) where it does not. Unchanged without
    markers (or for a D-H robot, which cannot carry them)."""
    names = tuple(dict.fromkeys(getattr(meas, "marker", ()) or ()))
    if not names or not hasattr(model, "with_markers"):
        return model
    known = model.markers
    return model.with_markers({nm: known.get(nm, np.zeros(3)) for nm in names})


def residuals_of(robot, meas, position_only=None) -> np.ndarray:
    """``(M, 6)`` residuals ``pose_error(measured, robot)`` (mm, rad); NaN rotation parts when position-only.

    ``position_only`` defaults to the measurements' own (no orientation
    measured); rows that measure markers compare with the robot's marker.
    """
    q, T = np.asarray(meas.q, float), np.asarray(meas.T, float)
    if position_only is None:
        position_only = not getattr(meas, "orientation", True)
    marker = marker_rows(robot, meas)
    if not position_only and marker is None:
        return pose_error(T, robot.fk(q))
    e = np.full((q.shape[0], 6), np.nan)
    predicted = robot.fk(q)[:, :3, 3] if marker is None else robot.marker_positions(q, marker)
    e[:, :3] = T[:, :3, 3] - predicted
    return e


#: Second derivatives: ``"gauss-newton"`` (``Σ ρ'(s) Jᵀ J``, positive semidefinite) or ``"exact"`` (CasADi's).
HESSIANS = ("gauss-newton", "exact")
#: How the objective reaches IPOPT: ``"batched"`` (:mod:`invcal.identify.least_squares`: the residuals and
#: their Jacobian from the batched kinematics behind a CasADi callback; Gauss-Newton Hessian, no joint
#: regressors), ``"graph"`` (one CasADi expression mapped over the rows; exact or Gauss-Newton Hessian, joint
#: regressors), or ``"auto"``: batched wherever it applies.
ENGINES = ("auto", "batched", "graph")


def _prior_diagonal(free, prior_sd, noise_mm, M):
    """``(p,)`` the prior's weights ``σ² / (M σ_j²)`` on the free errors with a finite prior SD, else 0."""
    diag = np.zeros(free.size)
    if prior_sd is not None:
        sd = np.asarray(prior_sd, dtype=float)
        prior = free & np.isfinite(sd) & (sd > 0)
        diag[prior] = float(noise_mm) ** 2 / M / sd[prior] ** 2
    return diag


class _Problem:
    """The identification objective as CasADi functions of the scaled free variables.

    The per-row cost ``1/2 ρ(e^T Q e)`` is one small SX function of ``(q, z,
    Δk, marker)``, built once and mapped over the M rows in an MX graph, so
    its derivatives are built once too. With a prior (``prior_sd``, one
    standard deviation per error, ``inf`` for none) the maximum a posteriori
    objective adds ``σ² / (2 M) Σ (Δk_j / σ_j)²`` (``σ`` = ``noise_mm``, the
    measurement noise per coordinate), the Gaussian prior's rows in the same
    problem. ``hessian="gauss-newton"`` gives IPOPT ``Σ ρ'(s) Jᵀ Q J / M``
    plus the prior's diagonal instead of the exact second derivatives.

    With ``regressors`` ``R`` ``(M, n, k)`` the row's model is evaluated at
    ``q + R_row p`` (rad) instead of ``q``: ``p`` (k, in the regressors'
    units) are free too, the last ``k`` variables of ``x``, scaled by
    ``regressor_scale`` ``(k,)``; l2 loss and the exact Hessian only.
    """

    engine = "graph"

    def __init__(self, model, q, T, w, free, frames=False, position_only=False, marker=None, prior_sd=None,
                 noise_mm=None, loss="l2", loss_scale_mm=None, hessian="exact", regressors=None,
                 regressor_scale=None):
        self.model = model
        self.free = free
        self.frames = frames
        self.scale = parameter_scales(model, frames)[free]
        M = q.shape[0]
        n_err = len(model.error_names(frames))
        k = 0 if regressors is None else int(regressors.shape[2])
        if k and (loss != "l2" or hessian != "exact"):
            raise ValueError("joint regressors need the l2 loss and the exact Hessian")
        self.regressor_scale = np.asarray(regressor_scale, dtype=float).ravel() if k else np.zeros(0)
        qs = ca.SX.sym("q", model.n)
        Ts = ca.SX.sym("T", 4, 4)
        dks = ca.SX.sym("dk", n_err)
        if k:  # the joints used: q + R p
            Rs, ps = ca.SX.sym("R", model.n, k), ca.SX.sym("p", k)
            out = model.casadi_fk(frames)(qs + ca.mtimes(Rs, ps), dks)
        else:
            out = model.casadi_fk(frames)(qs, dks)
        Tm, Pm = out if isinstance(out, tuple) else (out, None)
        K = len(model.marker_names) if marker is not None else 0
        sel = ca.SX.sym("sel", K)
        point = ca.mtimes(Pm, sel) if K else Tm[:3, 3]
        if position_only:  # the rotation block of Ts is not measured (NaN) and never read
            r = ca.DM(np.sqrt(w[:3])) * (Ts[:3, 3] - point)
        else:
            r = ca.DM(np.sqrt(w)) * symbolic.pose_error(Ts, Tm)
        rho = loss_function(loss, loss_scale_mm)
        sq = ca.dot(r, r)
        rho_s, rho_prime, rho_second = rho(sq)
        inputs = [qs, Ts, dks, sel] + ([Rs, ps] if k else [])
        cost = ca.Function("cost", inputs, [0.5 * rho_s])
        x = ca.MX.sym("x", int(free.sum()) + k)
        select = np.zeros((n_err, int(free.sum())))
        select[np.flatnonzero(free), np.arange(int(free.sum()))] = self.scale
        dk = ca.mtimes(ca.DM(select), x[: int(free.sum())] if k else x)
        T = np.where(np.isnan(T), 0.0, T) if position_only else T  # unread entries: keep NaN out of the graph
        onehot = np.zeros((K, M))
        if K:
            onehot[np.asarray(marker, dtype=int), np.arange(M)] = 1.0
        data = [ca.DM(q.T), ca.DM(np.hstack(list(T))), dk, ca.DM(onehot)]
        if k:  # R per row (n x k blocks side by side); p shared by every row, like dk
            data += [ca.DM(np.hstack(list(np.asarray(regressors, dtype=float)))),
                     ca.DM(self.regressor_scale) * x[int(free.sum()):]]
        f = cost.map("costs", "serial", M, [2, 5] if k else [2], [0])(*data) / M
        prior_diag = _prior_diagonal(free, prior_sd, noise_mm, M)
        if prior_diag.any():
            f = f + 0.5 * ca.dot(ca.DM(prior_diag), dk**2)
        self.x = x
        self.f = f
        self.fg = ca.Function("fg", [x], [f, ca.gradient(f, x)])
        self.hess_lag = None
        if hessian == "gauss-newton":
            Jr = ca.jacobian(r, dks)
            # the robust loss's own curvature along the residual, 2 ρ'' (Jᵀr)(Jᵀr)ᵀ, is added but never below
            # -(1 - ROBUST_CURVATURE_KEEP) ρ'/s, so the row keeps that share of its curvature along r (|rᵀ J v|²
            # <= s |J v|²) and its Hessian stays positive definite there: without the term a Cauchy loss crawls
            # to "acceptable level"; with all of it an outlier's row loses its curvature and the steps run away
            g = ca.mtimes(Jr.T, r)
            along = robust_along(rho_prime, rho_second, sq)
            gn = ca.Function("gn_row", inputs, [rho_prime * ca.mtimes(Jr.T, Jr) + along * ca.mtimes(g, g.T)])
            H = gn.map("gn_rows", "serial", M, [2], [0])(*data) / M + ca.diag(ca.DM(prior_diag))
            Hx = ca.mtimes(ca.mtimes(ca.DM(select).T, H), ca.DM(select))
            p, lam_f, lam_g = ca.MX.sym("p", 0), ca.MX.sym("lam_f"), ca.MX.sym("lam_g", 0)
            self.hess_lag = ca.Function("gn_hessian", [x, p, lam_f, lam_g], [ca.triu(lam_f * Hx)],
                                        ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        elif hessian != "exact":
            raise ValueError(f"unknown hessian {hessian!r} ({', '.join(HESSIANS)})")

    def delta(self, x):
        """The full error vector of scaled free variables ``x``."""
        dk = np.zeros(self.free.size)
        dk[self.free] = self.scale * np.asarray(x, dtype=float).ravel()[: self.scale.size]
        return dk

    def regressor_values(self, x):
        """``(k,)`` the regressors' parameters ``p`` of scaled variables ``x`` (empty without regressors)."""
        return self.regressor_scale * np.asarray(x, dtype=float).ravel()[self.scale.size:]

    def value_gradient(self, x):
        """``(f, ∇f)`` at ``x`` as a float and a ``(k,)`` array."""
        f, g = self.fg(x)
        return float(f), np.asarray(g, dtype=float).ravel()


class _BatchedProblem:
    """The objective of :class:`_Problem` (l2 or robust loss, prior, Gauss-Newton Hessian), evaluated batched.

    :class:`invcal.identify.least_squares.BatchedObjective` behind CasADi
    callbacks: IPOPT sees ``k`` variables whatever the number of rows.
    """

    engine = "batched"

    def __init__(self, model, q, T, w, free, frames=False, position_only=False, marker=None, prior_sd=None,
                 noise_mm=None, loss="l2", loss_scale_mm=None, compiled=False):
        self.free = free
        self.scale = parameter_scales(model, frames)[free]
        prior_diag = _prior_diagonal(free, prior_sd, noise_mm, q.shape[0])
        self.objective = BatchedObjective(model, q, T, w, free, self.scale, frames, position_only, marker,
                                          prior_diag, loss, loss_scale_mm, compiled)
        self.x = ca.MX.sym("x", self.scale.size)
        self._f = ObjectiveCallback(self.objective)  # kept alive with the problem: CasADi does not own them
        self.f = self._f(self.x)
        self.hess_lag = HessianCallback(self.objective)

    def delta(self, x):
        """The full error vector of scaled free variables ``x``."""
        return self.objective.delta(x)

    def regressor_values(self, x):
        """No joint regressors: ``(0,)``."""
        return np.zeros(0)

    def value_gradient(self, x):
        """``(f, ∇f)`` at ``x`` as a float and a ``(k,)`` array."""
        f, g, _ = self.objective.derivatives(x)
        return f, g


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
    n4 = model.n_kinematic
    frame = delta[n4:].copy() if delta.size > n4 else None
    kinematic = delta[:n4].reshape(model.n, N_COLUMNS) if isinstance(model, DHRobot) else delta[:n4].copy()
    return IdentificationResult(method, model, robot, kinematic, free, bool(success),
                                status, int(iterations), float(seconds), _objective(after, w), before, after,
                                message, extra, frame, info)


def _checked(result, q, w, frames, marker=None, columns=None, factor=None):
    """Refuse a solution along which the chosen free parameters are not identifiable.

    A given free set may be rank deficient at the start (all 24 D-H errors of
    a robot with exactly parallel axes) yet regular at the solution, where
    the axes are no longer parallel; identifiability is judged there. Where
    it is deficient the solver's answer is one point of a continuum: it is
    reported as ``"not identifiable"``, with the combinations, not as success.
    The free set's condition number there goes to ``extra["condition_number"]``.
    ``columns`` (measured rows, k): the joint regressors' weighted columns
    (:func:`regressor_columns`), judged together with the free errors.
    ``factor``: :func:`~invcal.identify.identifiability.measured_factor` of the
    free errors at ``result.robot``, if already computed.
    """
    try:
        if columns is None and factor is not None:
            names = [nm for nm, f in zip(result.model.error_names(frames), result.free) if f]
            info = analyse(factor, names, q.shape[0])  # what identifiability() computes, from the same factor
        elif columns is None:
            info = identifiability(result.robot, q, w, result.free, frames, marker)
        else:
            names = [nm for nm, f in zip(result.model.error_names(frames), result.free) if f]
            A = np.hstack([_weighted_jacobian(result.robot, q, w, frames, marker, result.free), columns])
            names += list(result.regressor_names)
            info = analyse(A, names, q.shape[0], keep=np.ones(len(names), dtype=bool))
    except ValueError as exc:  # a free parameter with no effect at all at the solution
        info = None
        reason = str(exc)
    if info is not None:
        result.extra["condition_number"] = info.condition_number
        if info.rank == len(info.names):
            return result
        reason = (f"rank {info.rank} of {len(info.names)} at the solution: the measurements cannot "
                  "separate " + "; ".join(info.null_space))
    result.message = f"solver: {result.status}; {reason}"
    result.success = False
    result.status = "not identifiable"
    return result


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


def _joint_regressors(model, meas, R, names, loss, hessian, prior_sd, frames):
    """Check :func:`identify`'s ``joint_regressors``: ``(R (M, n, k), names (k,), scales (k,))``.

    A regressor's scale is the value of its parameter that moves the joints
    by :data:`~invcal.identify.identifiability.ANGLE_SCALE_RAD` (1 mrad) RMS over the rows.
    """
    M, n = np.asarray(meas.q).shape
    R = np.asarray(R, dtype=float)
    if R.ndim != 3 or R.shape[:2] != (M, n) or R.shape[2] == 0:
        raise IdentificationInputError(f"joint_regressors must have shape ({M}, {n}, k) with k >= 1, one (n, k) "
                                       f"block per measurement row, got {R.shape}")
    if not np.all(np.isfinite(R)):
        raise IdentificationInputError("joint_regressors must be finite")
    k = R.shape[2]
    names = tuple(f"p{i + 1}" for i in range(k)) if names is None else tuple(str(nm) for nm in names)
    if len(names) != k or len(set(names)) != k:
        raise IdentificationInputError(f"regressor_names needs {k} distinct names, got {names}")
    clash = sorted(set(names) & set(model.error_names(frames)))
    if clash:
        raise IdentificationInputError(f"regressor names {', '.join(clash)} are error names of the model")
    refused = [what for what, bad in (("a SerialChain (only a DHRobot)", not isinstance(model, DHRobot)),
                                      (f"the {loss} loss (only l2)", loss != "l2"),
                                      (f"the {hessian} Hessian (only exact)", hessian != "exact"),
                                      ("a prior (prior_sd)", prior_sd is not None)) if bad]
    if refused:
        raise IdentificationInputError(f"joint regressors are not supported with {'; '.join(refused)}")
    size = np.sqrt(np.mean(np.sum(R**2, axis=1), axis=0))  # (k,) rad per unit p, RMS over the rows
    if np.any(size == 0):
        zero = [nm for nm, sz in zip(names, size) if sz == 0]
        raise NotIdentifiableError(f"{_source(meas)}: the joint regressors of {', '.join(zero)} are zero in every "
                                   "row: they move no joint")
    return R, names, ANGLE_SCALE_RAD / size


def regressor_columns(robot, q, R, w, frames=False) -> np.ndarray:
    """``(rows, k)`` weighted derivative of the predicted end frame with respect to the regressors' ``p``.

    Row ``l`` is predicted at joints ``q_l + R_l p``, so the derivative is
    ``Q^(1/2) G_θ(q_l) R_l``, ``G_θ`` ``(6, n)`` the identification
    Jacobian's ``Δθ`` columns (each adds to its joint value, so it is the
    derivative with respect to that joint, base and tool frames included);
    measured rows only (``w > 0``), stacked as
    :func:`invcal.identify.identifiability.weighted_stack`.

    Parameters
    ----------
    robot : DHRobot
        The model (the identified one), evaluated at ``q``.
    q : ndarray, shape (M, n)
        The joints used, ``q + R p`` (rad).
    R : ndarray, shape (M, n, k)
    w : ndarray, shape (6,)
        Diagonal of ``Q`` (1/mm² units as :class:`PoseWeights`).
    frames : bool
        Whether ``robot``'s base and tool frames are part of the model.
    """
    names = robot.error_names(frames)
    theta = [names.index(f"dtheta{j + 1}_rad") for j in range(robot.n)]
    G = robot.identification_jacobian(q, frames=frames)[:, :, theta] @ np.asarray(R, dtype=float)  # (M, 6, k)
    G = G * np.sqrt(np.asarray(w, dtype=float))[:, None]
    return G[:, w > 0, :].reshape(-1, G.shape[-1])


def identify(model: DHRobot, meas, weights: PoseWeights = PoseWeights(), free=None, method="ipopt",
             tol=1e-10, max_iter=3000, frames=False, tool=None, registration=True,
             progress=None, choose=None, prior_sd=None, noise_mm=None, loss="l2", loss_scale_mm=None,
             hessian="exact", estimate_prior=False, joint_regressors=None,
             regressor_names=None, engine="auto", compiled_rows=False) -> IdentificationResult:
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
    choose : array_like of bool, optional
        Over ``model.error_names(frames)``: the parameters the user allows
        (``--free offsets``, names, patterns); the convention then picks the
        identifiable ones among them. Default all.
    prior_sd : array_like, optional
        One prior standard deviation per error (mm or rad; ``inf``: none):
        the maximum a posteriori estimate with a Gaussian prior on each
        error, as extra residual rows in the same IPOPT problem.
    noise_mm : float, optional
        The measurement noise per coordinate that weighs the data against the
        prior; default estimated from the fit itself (empirical Bayes: the
        residual sum of squares over the data's degrees of freedom left,
        iterated to a fixed point, :data:`NOISE_ITERATIONS` solves at most).
    loss : {"l2", "huber", "cauchy"}
        Robust loss on each measured point's weighted residual (:data:`LOSSES`).
    loss_scale_mm : float, optional
        The robust loss's scale; default from an l2 fit:
        :data:`LOSS_SCALE_FACTOR` times the robust (median) residual.
    hessian : {"exact", "gauss-newton"}
        IPOPT's second derivatives (:data:`HESSIANS`).
    estimate_prior : bool
        Take ``prior_sd`` as the prior's *shape* only and estimate a common
        factor on it from the data (the evidence fixed point of
        :func:`_evidence`, with the noise), so that a prior of the wrong size
        neither overrides nor under-steadies the data; ``False``: the SDs as
        given.
    joint_regressors : array_like, shape (M, n, k), optional
        Extra parameters ``p`` (k) identified with the errors, in the same
        problem: row ``l`` of the measurements is predicted at the joints
        ``q_l + R_l p`` (rad) instead of ``q_l``, ``R_l`` its ``(n, k)``
        block (numbers, e.g. gravity torques for joint compliances in rad
        per N m). Each ``p_i``'s variable scale moves the joints by 1 mrad
        RMS over the rows. Needs a :class:`~invcal.DHRobot`, the l2 loss,
        the exact Hessian and no prior (refused otherwise).
    regressor_names : sequence of str, optional
        One name per regressor, its unit in it (``"c2_rad_per_Nm"``);
        default ``p1``, ``p2``, ...
    engine : {"auto", "batched", "graph"}
        How the objective reaches the solver (:data:`ENGINES`): ``"auto"``
        takes the batched engine (:mod:`invcal.identify.least_squares`; its
        time and memory per row do not depend on the number of rows) with
        the Gauss-Newton Hessian and no joint regressors, the graph engine
        otherwise. For thousands of poses use ``hessian="gauss-newton"``
        (``invcal identify``'s default).
    compiled_rows : bool
        The batched engine evaluates its rows by compiled C
        (:func:`invcal.identify.least_squares.rows_function`) instead of
        numpy: the same objective to rounding; off by default, as it was not
        measured to make ``identify`` faster (see
        :mod:`invcal.identify.least_squares`). ``extra["rows"]`` says which.

    Returns
    -------
    IdentificationResult
        ``model`` is the start (after registration); ``extra`` holds the
        registration, the tool kind, the parameters left out and why, the
        free set's condition number and the warnings. With joint regressors,
        ``regressor_names``, ``regressor_values`` and ``regressor_sd`` hold
        ``p``, ``residuals`` and ``objective`` are those at ``q + R p``
        (``residuals_before`` at ``q``, ``p = 0``) and the condition number
        and posterior cover the errors and ``p`` together.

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
    if loss not in LOSSES:
        raise IdentificationInputError(f"unknown loss {loss!r} ({', '.join(LOSSES)})")
    if hessian not in HESSIANS:
        raise IdentificationInputError(f"unknown hessian {hessian!r} ({', '.join(HESSIANS)})")
    if engine not in ENGINES:
        raise IdentificationInputError(f"unknown engine {engine!r} ({', '.join(ENGINES)})")
    batched = engine == "batched" or (engine == "auto" and hessian == "gauss-newton" and joint_regressors is None)
    if batched and (hessian != "gauss-newton" or joint_regressors is not None):
        raise IdentificationInputError("the batched engine needs the Gauss-Newton Hessian and no joint regressors "
                                       "(engine='graph' has both)")
    if compiled_rows and not batched:
        raise IdentificationInputError("compiled_rows is the batched engine's (Gauss-Newton Hessian, no joint "
                                       "regressors)")
    regressors = None
    if joint_regressors is not None:
        regressors, regressor_names, regressor_scale = _joint_regressors(
            model, meas, joint_regressors, regressor_names, loss=loss, hessian=hessian, prior_sd=prior_sd,
            frames=frames)
    names_meas = tuple(dict.fromkeys(getattr(meas, "marker", ()) or ()))
    if names_meas:
        if not hasattr(model, "with_markers"):
            marker_rows(model, meas)  # raises: a D-H robot has no markers
        if not frames:
            raise IdentificationInputError(f"{_source(meas)}: several markers are identified with the base and "
                                           "their points (frames=True)")
        model = with_measured_markers(model, meas)
        tool = "point"
    marker = marker_rows(model, meas)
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
    M = q.shape[0]
    per, kind = (3, "positions") if position_only else (6, "poses")
    extra = {"position_only": position_only, "tool": tool if frames else None, "loss": loss, "hessian": hessian,
             "engine": "batched" if batched else "graph"}
    allowed = measurable_errors(model, frames, tool_point=tool == "point", markers=marker is not None)
    if choose is not None:
        choose = np.asarray(choose, dtype=bool)
        if choose.shape != allowed.shape:
            raise IdentificationInputError(f"choose must have {allowed.size} entries, got {choose.shape}")
        allowed &= choose
    if free is None:  # the count the convention gives the nominal model, before a registration that needs 3 poses
        _enough(meas, M, per, int(structural_free(model, w, frames, allowed)[1].sum()), kind)
    start = model
    given_tool = model.tool[:3, 3].copy() if not np.array_equal(model.tool, np.eye(4)) else None
    if frames and registration:
        guess = None
        if marker is not None:
            guess = model.marker_points if np.any(model.marker_points) else None
        elif model.has_frames:
            guess = model.tool[:3, 3]
        try:
            reg = register(model, q, T[:, :3, 3], None if (position_only or tool == "point") else T[:, :3, :3],
                           tool_guess=guess, tol_mm=REGISTRATION_TOL_MM, max_iter=REGISTRATION_MAX_ITER,
                           marker=marker)
        except RegistrationError as exc:
            raise IdentificationInputError(f"{_source(meas)}: registration of the nominal model onto the "
                                           f"measurements failed: {exc}") from None
        if marker is not None:
            start = model.with_frames(reg.base, None, tool_point=True).with_markers(
                dict(zip(model.marker_names, reg.markers)))
        else:
            tool_frame = reg.tool
            if tool == "point" and model.has_frames:
                tool_frame[:3, :3] = model.tool[:3, :3]
            start = model.with_frames(reg.base, tool_frame, tool_point=tool == "point")
        extra["registration"] = {"rms_mm": reg.rms_mm, "iterations": reg.iterations, "converged": reg.converged,
                                 "step_mm": reg.step_mm, "description": reg.describe()}
        extra["as_given"] = _as_given(model, meas, position_only)
    if frames and not registration:
        start = model.with_frames(model.base, model.tool, tool_point=tool == "point")
    selection = select_free(start, q, w, frames, allowed, marker)
    extra["identifiability"] = selection.info
    extra["unidentifiable"] = list(selection.info.null_space)
    extra["no_effect"] = list(selection.no_effect)
    extra["redundant"] = list(selection.redundant)
    extra["unexcited"] = [str(u) for u in selection.unexcited]
    extra["unexcited_held"] = list(selection.unexcited_held)
    names = start.error_names(frames)
    if choose is not None:
        extra["not_chosen"] = [nm for nm, c in zip(names, choose) if not c]
    if free is None:
        free = selection.free
        extra["dropped"] = list(selection.dropped)
        _enough(meas, M, per, int(free.sum()), kind)
        if selection.undetermined:
            raise NotIdentifiableError(f"{_source(meas)}: the {M} {kind} do not determine the {int(free.sum())} free "
                                       f"parameters ({_undetermined(selection, names)}); measure more, and more "
                                       "varied, poses")
        if selection.free_info is not None:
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
    if prior_sd is not None:
        prior_sd = np.asarray(prior_sd, dtype=float)
        if prior_sd.shape != allowed.shape or np.any(np.isnan(prior_sd)) or np.any(prior_sd <= 0):
            raise IdentificationInputError(f"prior_sd must have {allowed.size} positive entries (inf: no prior)")
        if not np.any(np.isfinite(prior_sd[free])):
            prior_sd = None
    if progress is not None:
        what = ("kinematic errors, base and markers" if marker is not None else
                "kinematic errors, base and tool" if frames else "kinematic errors")
        extras = "".join([(", with a prior" + (" (its scale estimated)" if estimate_prior else ""))
                          if prior_sd is not None else "", f", {loss} loss" if loss != "l2" else "",
                          f", {len(regressor_names)} joint regressors" if regressors is not None else ""])
        progress(f"identifying {what} ({int(free.sum())} parameters, {len(extra['dropped'])} held at nominal{extras})"
                 f" from {M} {'poses' if measured_orientation else 'positions (position-only)'} ({method}) ...")
    model = start
    settings = {"method": method, "tol": tol, "max_iter": max_iter, "hessian": hessian}
    x0 = np.zeros(int(free.sum()) + (0 if regressors is None else len(regressor_names)))
    seconds = 0.0
    iterations = 0
    reg = {} if regressors is None else {"regressors": regressors, "regressor_scale": regressor_scale}

    def solve(noise, scale, x_start, sd):
        if batched:
            problem = _BatchedProblem(start, q, T, w, free, frames, position_only, marker, sd, noise,
                                      loss if scale else "l2", scale, compiled_rows)
        else:
            problem = _Problem(start, q, T, w, free, frames, position_only, marker, sd, noise,
                               loss if scale else "l2", scale, hessian, **reg)
        out = _solve(problem, x_start, **settings)
        return problem, out

    scale = loss_scale_mm
    rounds = []
    robust = loss != "l2"
    if robust and scale is None:  # the first scale from a least-squares fit (no prior: nothing to weigh yet)
        problem, out = solve(None, None, x0, None)
        seconds += out["seconds"]
        iterations += out["iterations"]
        e = residuals_of(start.with_errors(problem.delta(out["x"])), meas, position_only)
        scale = max(LOSS_SCALE_FACTOR * float(np.median(_row_norms(e, w))), 1e-6)
        rounds.append({"what": "least squares for the loss scale", "status": out["status"],
                       "iterations": out["iterations"], "next_scale_mm": scale})
        if out["success"]:
            x0 = np.asarray(out["x"], dtype=float).ravel()
    adapt_noise = prior_sd is not None and noise_mm is None
    adapt_prior = prior_sd is not None and estimate_prior
    adapt_scale = robust and loss_scale_mm is None
    noise, tau = noise_mm, 1.0
    if adapt_noise:
        # from below: a prior this weak only steadies what the data leave undetermined, so the first fit is
        # (nearly) the unregularised one and its residuals estimate the noise well; the fixed point follows in
        # one or two more solves (from above, a strong prior would leave large residuals that keep it strong)
        noise = NOISE_START_FRACTION * _coordinate_rms(residuals_of(start, meas, position_only), w)
    settled = True
    for k in range(ADAPT_ROUNDS):
        sd = None if prior_sd is None else prior_sd * tau
        problem, out = solve(noise if noise is not None else 1.0, scale, x0, sd)
        seconds += out["seconds"]
        iterations += out["iterations"]
        x0 = np.asarray(out["x"], dtype=float).ravel()
        if not (adapt_noise or adapt_prior or adapt_scale) or not out["success"]:
            break
        robot = start.with_errors(problem.delta(x0))
        e = residuals_of(robot, meas, position_only)
        weights = _row_weights(e, w, loss, scale)
        new_scale, new_noise, new_tau = scale, noise, tau
        if adapt_scale:
            narrower = max(LOSS_SCALE_FACTOR * float(np.median(_row_norms(e, w))), 1e-6)
            new_scale = narrower if narrower < 0.5 * scale else scale
        if adapt_noise or adapt_prior:
            est_noise, est_tau = _evidence(robot, problem.delta(x0), e, weights, q, w, frames, marker, free,
                                           prior_sd, noise, tau)
            new_noise = est_noise if adapt_noise else noise
            # the first solve weighs the prior with a tiny noise: its residuals tell the noise, but its errors are
            # the unsteadied ones (far along nearly redundant directions), which would make the prior look wide;
            # the prior's scale is estimated from the second solve on, with the noise it has by then
            new_tau = est_tau if adapt_prior and not (adapt_noise and k == 0) else tau
        changed = (new_scale != scale or (adapt_noise and abs(new_noise - noise) > ADAPT_RTOL * noise)
                   or (adapt_prior and abs(new_tau - tau) > ADAPT_RTOL * tau))
        rounds.append({"what": "fit", "status": out["status"], "iterations": out["iterations"],
                       "loss_scale_mm": scale, "noise_mm": noise, "prior_factor": tau,
                       "next": {"loss_scale_mm": new_scale, "noise_mm": new_noise, "prior_factor": new_tau}})
        if not changed:
            break
        if k == ADAPT_ROUNDS - 1:
            settled = False  # the values the last solve used are reported; the next ones differ still
            break
        scale, noise, tau = new_scale, new_noise, new_tau
    extra["rounds"] = rounds
    extra["adaptation_settled"] = settled
    if robust:
        extra["loss_scale_mm"] = scale
    used_sd = None if prior_sd is None else prior_sd * tau
    if prior_sd is not None:
        extra["prior_sd"] = used_sd
        extra["prior_factor"] = tau
        extra["noise_mm"] = noise
    extra.update(out["extra"])
    result = _result(method, model, meas, w, free, problem.delta(out["x"]), out["success"], out["status"],
                     iterations, seconds, extra=extra)
    columns, q_used = None, q
    if regressors is not None:  # the fit is at the joints q + R p
        p = problem.regressor_values(out["x"])
        q_used = q + regressors @ p
        result.regressor_names, result.regressor_values = tuple(regressor_names), p
        result.residuals = residuals_of(result.robot, dataclasses.replace(meas, q=q_used), position_only)
        result.objective = _objective(result.residuals, w)
        columns = regressor_columns(result.robot, q_used, regressors, w, frames)
    # the data must determine the free set at the solution, prior or not: a prior steadies what they determine
    # poorly, it never stands in for measurements that cannot tell parameters apart
    # one factor of the free errors at the solution, for the check and (all rows weighing 1) the posterior
    factor = None if columns is not None else measured_factor(result.robot, q_used, w, frames, marker, result.free)
    result = _checked(result, q_used, w, frames, marker, columns, factor)
    row_weights = _row_weights(result.residuals, w, loss, scale)
    result.extra["posterior"] = posterior(result, q_used, w, frames, marker, used_sd, noise, row_weights, columns,
                                          factor if np.all(row_weights == 1) else None)
    if regressors is not None:
        sd = result.extra["posterior"]["sd"]
        result.regressor_sd = np.array([sd.get(nm, np.nan) for nm in result.regressor_names])
    if robust:
        result.extra["outliers"] = [int(i) for i in np.flatnonzero(_row_norms(result.residuals, w)
                                                                   > OUTLIER_FACTOR * scale)]
    result.extra["warnings"] = _warnings(result, start.tool[:3, 3].copy(), given_tool) if result.success else []
    if not settled and result.success:
        result.extra["warnings"].append(f"the noise, prior or loss scale estimates still moved after "
                                        f"{ADAPT_ROUNDS} solves; the last solve's values are reported")
    return result


def _row_norms(e, w):
    """``(M,)`` ``sqrt(e^T Q e)`` per row (mm): the weighted residual the loss sees (unmeasured parts 0)."""
    used = w > 0
    return np.sqrt(np.sum(w[used] * np.nan_to_num(e[:, used]) ** 2, axis=1))


def _row_weights(e, w, loss, scale):
    """``(M,)`` 1 for each row the noise estimate and the posterior count, 0 for an outlier (robust loss only).

    An outlier (weighted residual above :data:`OUTLIER_FACTOR` loss scales)
    tells nothing about the noise: left in, even at the loss's reduced
    weight, 5 % of 5 mm blunders would make 10 µm of noise look like 60.
    """
    if loss == "l2" or scale is None:
        return np.ones(e.shape[0])
    return (_row_norms(e, w) <= OUTLIER_FACTOR * float(scale)).astype(float)


def _evidence(robot, delta, e, weights, q, w, frames, marker, free, prior_sd, noise, tau):
    """The noise and the prior's scale factor that the data support (MacKay's evidence fixed point).

    With ``J`` the weighted identification Jacobian of the free errors (the
    outlying rows of a robust fit left out, :func:`_row_weights`), ``Λ0 = diag(1 / s_j²)`` the prior's shape
    (``s_j`` = ``prior_sd``; 0 where none) and the current ``σ``, ``τ``::

        H = Jᵀ J + σ² Λ0 / τ²,   p_eff = tr(H⁻¹ Jᵀ J),   γ = k - tr(σ² Λ0 / τ² H⁻¹)
        σ² ← RSS / (N - p_eff),   τ² ← Σ_j (δ_j / s_j)² / γ

    ``N`` the (weighted) count of measured coordinates, ``k`` of free
    errors with a prior, ``γ`` how many of them the data determine; ``τ``
    stays within :data:`PRIOR_FACTOR_RANGE`.
    """
    used = w > 0
    root = np.sqrt(weights)
    r = (np.nan_to_num(e[:, used]) * np.sqrt(w[used])) * root[:, None]
    A = measured_factor(robot, q, w, frames, marker, free, weights)  # Rᵀ R = Jᵀ J of the weighted rows
    JtJ = A.T @ A
    lam0 = np.zeros(int(free.sum()))
    if prior_sd is not None:
        sd = np.asarray(prior_sd, dtype=float)[free]
        lam0 = np.where(np.isfinite(sd), 1.0 / sd**2, 0.0)
    H = JtJ + np.diag(noise**2 * lam0 / tau**2)
    Hinv = np.linalg.pinv(H)
    p_eff = float(np.trace(Hinv @ JtJ))
    N = float(np.sum(weights)) * int(used.sum())
    new_noise = float(np.sqrt(np.sum(r**2) / max(N - p_eff, 1.0)))
    new_tau = tau
    prior = lam0 > 0
    if prior.any():
        gamma = float(prior.sum() - noise**2 / tau**2 * np.sum(lam0[prior] * np.diag(Hinv)[prior]))
        if gamma > 0.5:
            values = np.asarray(delta, dtype=float)[free]
            new_tau = float(np.sqrt(np.sum(values[prior] ** 2 * lam0[prior]) / gamma))
            new_tau = float(np.clip(new_tau, *PRIOR_FACTOR_RANGE))
    return new_noise, new_tau


#: The robust loss's default scale: this many times the median residual (mm) of an l2 fit; for Gaussian
#: noise the median 3-D residual is 1.54 σ, so the scale sits near 3 σ and inliers keep a weight near 1.
LOSS_SCALE_FACTOR = 2.0
#: A row is listed as outlying when its residual after a robust fit exceeds this many loss scales.
OUTLIER_FACTOR = 2.0
#: The estimates a fit adapts (the noise, the prior's scale, the robust loss's scale): at most this many
#: solves, stopping when none moves by more than this fraction (the scale: when it no longer halves).
ADAPT_ROUNDS = 6
ADAPT_RTOL = 0.05
#: The prior's estimated scale factor stays within this range of the given shape (0.1x to 100x its SDs).
PRIOR_FACTOR_RANGE = (0.1, 100.0)
#: The first MAP solve weighs the prior with this fraction of the start's residual RMS as the noise.
NOISE_START_FRACTION = 1e-3


def _coordinate_rms(e, w):
    """RMS of the weighted residual per measured coordinate (mm)."""
    used = w > 0
    r = np.nan_to_num(e[:, used]) * np.sqrt(w[used])
    return float(np.sqrt(np.mean(r**2)))


def _weighted_jacobian(robot, q, w, frames, marker, free):
    """``(rows, p)`` weighted identification Jacobian of the free errors, measured rows only.

    :func:`invcal.identify.identifiability.measured_stack`, the building block that planning
    (:func:`invcal.identify.design.information_matrices`) shares, so what is planned is what is identified.
    """
    return measured_stack(robot, q, w, frames, marker, free)


def posterior(result, q, w, frames, marker, prior_sd, noise_mm, row_weights=None, columns=None, factor=None) -> dict:
    """Standard deviations and strong correlations of the free errors (posterior covariance, Gauss-Newton).

    ``C = σ² (Jᵀ J + σ² Λ)⁻¹`` at the identified model, ``J`` the weighted
    identification Jacobian of the free errors (the outlying rows of a
    robust fit left out: ``row_weights`` 0), ``Λ`` the prior precision (``1/σ_j²``; zero without a prior), ``σ``
    the noise (the given or estimated one; without a prior the weighted
    residual RMS per coordinate over the degrees of freedom left). With
    ``columns`` (measured rows, k; :func:`regressor_columns`) the joint
    regressors' parameters ``result.regressor_names`` join the free errors
    (no prior on them); ``q`` is then the joints used, ``q + R p``. ``factor``:
    :func:`~invcal.identify.identifiability.measured_factor` of the free errors
    at ``result.robot`` with these row weights, if already computed.
    """
    free = result.free
    names = [nm for nm, f in zip(result.model.error_names(frames), free) if f]
    used = w > 0
    root = np.sqrt(np.ones(len(result.residuals)) if row_weights is None else np.asarray(row_weights, float))
    if columns is None:  # Rᵀ R = Jᵀ J of the weighted rows: the same numbers from p rows
        A = measured_factor(result.robot, q, w, frames, marker, free, row_weights) if factor is None else factor
    else:
        A = np.hstack([_weighted_jacobian(result.robot, q, w, frames, marker, free), columns])
        names = names + list(result.regressor_names)
        A = A * np.repeat(root, int(used.sum()))[:, None]
    JtJ = A.T @ A
    r = np.nan_to_num(result.residuals[:, used]) * np.sqrt(w[used]) * root[:, None]
    if noise_mm is None:
        count = float(np.sum(root**2)) * int(used.sum())
        noise_mm = float(np.sqrt(np.sum(r**2) / max(count - len(names), 1.0)))
    lam = np.zeros(len(names))
    if prior_sd is not None:
        sd = np.asarray(prior_sd, dtype=float)[free]
        lam[: sd.size] = np.where(np.isfinite(sd), 1.0 / sd**2, 0.0)
    H = JtJ / noise_mm**2 + np.diag(lam)
    try:
        C = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return {"noise_mm": noise_mm, "sd": {}, "correlated": [], "note": "singular posterior precision"}
    sd_post = np.sqrt(np.clip(np.diag(C), 0.0, None))
    if not np.all(np.isfinite(C)) or np.any(sd_post == 0):
        return {"noise_mm": noise_mm, "sd": {}, "correlated": [], "note": "singular posterior precision"}
    rho = C / np.outer(sd_post, sd_post)
    strong = [(names[i], names[j], float(rho[i, j])) for i in range(len(names)) for j in range(i + 1, len(names))
              if abs(rho[i, j]) > CORRELATION_FLAG]
    scaled = A / np.linalg.norm(A, axis=0)
    sv = np.linalg.svd(scaled, compute_uv=False)
    return {"noise_mm": float(noise_mm), "sd": dict(zip(names, map(float, sd_post))),
            "correlated": strong, "condition_number": float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")}


#: Correlations of identified errors above this (absolute) are flagged in the report.
CORRELATION_FLAG = 0.9


#: After this many consecutive iterations whose line search shortened the step, IPOPT's watchdog tries full
#: steps (and returns to where it was if a few of them do not make progress; IPOPT's default waits for 10).
#: Near the optimum the decrease a Gauss-Newton step brings (about 1e-16 mm²) is below the objective's
#: rounding (about 1e-14 mm² at 20,000 poses: each residual is a difference of lengths near a metre), so the
#: line search cannot see it and backtracks up to 29 times per iteration: on 20,000 simulated poses IPOPT's
#: default took 14 iterations and 286 objective evaluations for the first solve, this 5 and 11. The
#: convergence test is unchanged: success is still only ``Solve_Succeeded``.
WATCHDOG_TRIGGER = 1
#: IPOPT's options besides ``tol`` and ``max_iter`` (its "acceptable level" exit stays, and counts as failure).
IPOPT_OPTIONS = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                 "ipopt.watchdog_shortened_iter_trigger": WATCHDOG_TRIGGER}


def _stopping(stats, tol):
    """What stopped IPOPT, from its statistics: the test, its tolerance and the final errors."""
    its = stats.get("iterations") or {}
    last = {key: float(its[key][-1]) for key in ("inf_du", "inf_pr", "obj") if its.get(key)}
    status = stats["return_status"]
    test = ("IPOPT's convergence test: the scaled optimality error (the gradient of the mean-square objective, "
            f"per variable scale of 1 mm or 1 mrad, which does not grow with the number of poses) at most {tol:g}"
            if status == "Solve_Succeeded" else f"IPOPT stopped without converging: {status}")
    return {"test": test, "tol": float(tol), "status": status, "iterations": int(stats["iter_count"]),
            "dual_infeasibility": last.get("inf_du"), "objective_mm2": last.get("obj")}


def _raise_callback_failure(problem):
    """Raise what went wrong inside the batched engine's callbacks during a solve (never a silent bad point).

    IPOPT takes an exception in an evaluation for a point where the functions cannot be evaluated and
    shortens its step, which could end in ``Solve_Succeeded`` with the error unseen; the objective records
    the first one and it is raised here, after the solve.
    """
    failure = getattr(getattr(problem, "objective", None), "failure", None)
    if failure is not None:
        raise failure


def _rows_by(problem) -> str:
    """What evaluated the batched engine's rows: ``"compiled C"`` or ``"numpy"``."""
    return "compiled C" if problem.objective.compiled else "numpy"


def _solve(problem, x0, method, tol, max_iter, hessian):
    """Run IPOPT or BFGS on a :class:`_Problem` from ``x0``; a dict with x, success, status, iterations, seconds."""
    if method == "ipopt":
        options = dict(IPOPT_OPTIONS, **{"ipopt.tol": tol, "ipopt.max_iter": max_iter})
        if problem.hess_lag is not None:
            options["hess_lag"] = problem.hess_lag
        solver = ca.nlpsol("identification", "ipopt", {"x": problem.x, "f": problem.f}, options)
        t0 = time.perf_counter()
        objective = getattr(problem, "objective", None)  # the batched engine's
        with InterruptWatch(None if objective is None else lambda: objective.fail(KeyboardInterrupt()),
                            None if objective is None else lambda: objective.failure):
            sol = solver(x0=x0)
        seconds = time.perf_counter() - t0
        _raise_callback_failure(problem)
        stats = solver.stats()
        status = stats["return_status"]
        extra = {"stopping": _stopping(stats, tol)}
        if problem.engine == "batched":
            extra["evaluations"] = dict(problem.objective.evaluations)
            extra["rows"] = _rows_by(problem)
        return {"x": np.asarray(sol["x"], dtype=float).ravel(), "success": status == "Solve_Succeeded",
                "status": status, "iterations": int(stats["iter_count"]), "seconds": seconds, "extra": extra}
    if method == "bfgs":
        t0 = time.perf_counter()
        res = scipy.optimize.minimize(problem.value_gradient, x0, jac=True, method="BFGS",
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
        test = (f"BFGS: gradient inf-norm of the mean-square objective at most {tol:g}" if res.success else
                f"BFGS: {message}" if success else f"BFGS stopped without converging: {message}")
        return {"x": res.x, "success": success, "status": message, "iterations": int(res.nit), "seconds": seconds,
                "extra": {"function_evaluations": int(res.nfev), "gradient_inf_norm": gradient, "step_left": step,
                          "stopping": {"test": test, "tol": float(tol), "status": message,
                                       "iterations": int(res.nit), "dual_infeasibility": gradient,
                                       "objective_mm2": float(res.fun)},
                          **({"rows": _rows_by(problem)} if problem.engine == "batched" else {})}}
    raise IdentificationInputError(f"unknown method {method!r} (ipopt or bfgs)")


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
