"""The identification objective evaluated batched over the measurements, for IPOPT at any number of poses.

The objective of :mod:`invcal.identify.identification`, written once in the
graph engine's terms::

    f(x) = 1/(2 M) Σ_l ρ(s_l) + 1/2 Σ_j λ_j δ_j²,    s_l = |W e_l|²,   δ = S x

``e_l`` the pose error (:func:`invcal.model.pose.pose_error`; the position
part alone for position-only rows) of row ``l`` at the model with errors
``δ``, ``W = Q^(1/2)``, ``ρ`` the loss (:func:`loss_function`), ``λ`` the
prior's diagonal and ``S`` the free parameters' selection and scales.

Here it is evaluated without a symbolic expression per row: the residuals
and their Jacobian come from the batched numpy kinematics, chunk by chunk
(:data:`CHUNK` rows), and reduce at once to ``f``, its gradient and the
Gauss-Newton Hessian ``1/M Σ ρ' Jᵀ W² J`` (plus the robust loss's curvature
along the residual, :data:`ROBUST_CURVATURE_KEEP`, and the prior), so memory
and the size of the problem IPOPT sees do not grow with ``M``. The residual's
Jacobian is exact (:func:`residual_jacobian`): the identification Jacobian
of the current model, mapped to the variables by the errors' chart
(:meth:`invcal.DHRobot.error_chart`) and to the pose error by SO(3)'s inverse
right Jacobian; the tests hold it to finite differences and to the graph
engine's CasADi derivatives.

With ``compiled=True`` (``identify(..., compiled_rows=True)``; no markers)
the residuals and their Jacobian come instead from the same residual written
in CasADi and differentiated by it, compiled to C (:func:`rows_function`,
:mod:`invcal.model.compiled`, two threads; cached on disk, keyed by the robot
and not by its registration); with compilation off or failing, the numpy
path. Tests hold the two to each other. It is not the default: in
``benchmarks/run.py``'s ``identification_jacobian`` rows the compiled rows
take less time than numpy's (0.66 of it in the run of ``results/benchmarks.md``)
but a whole objective evaluation does not (0.99: the reduction to ``g`` and
``H`` is the same), and ``invcal identify`` on 20,000 and 100,000 poses was
not faster with them (three alternating runs each on the 2-core development
machine), while a first run compiles them for 2.2 s (the ``compile`` rows).

IPOPT reaches it through CasADi callbacks (:class:`ObjectiveCallback`):
IPOPT stays the solver, CasADi its interface, and its stopping test is on
the gradient of the mean, which does not grow with the data.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..model import compiled as compiled_c
from ..model import symbolic
from ..model.pose import pose_error
from ..model.rotations import right_jacobian_inverse

#: Rows per chunk: bounds the temporaries (the Jacobian of a chunk, ``CHUNK x 6 x p`` floats, 10 MB at p = 42)
#: while the per-chunk overhead stays below a few percent.
CHUNK = 5_000
#: Robust losses of a row's squared weighted residual ``s`` (mm²), scale ``c`` (mm): ``ρ(s)`` is ``s`` (l2),
#: ``s`` up to ``c²`` and ``2 c √s - c²`` beyond (huber), ``c² log(1 + s / c²)`` (cauchy).
LOSSES = ("l2", "huber", "cauchy")
#: The Gauss-Newton Hessian of a robust row keeps at least this fraction of ``ρ'`` as curvature along the
#: row's residual: the loss's own negative curvature (Cauchy) is added only down to ``(1 - this) ρ' JᵀJ`` there.
ROBUST_CURVATURE_KEEP = 0.5


def rho_expression(s, loss, scale_mm):
    """Symbolic robust loss ``ρ(s)`` (:data:`LOSSES`) of a squared residual ``s`` (mm², CasADi)."""
    if loss == "l2":
        return s
    c2 = float(scale_mm) ** 2
    if loss == "huber":
        return ca.if_else(s <= c2, s, 2.0 * np.sqrt(c2) * ca.sqrt(ca.fmax(s, c2)) - c2)
    if loss == "cauchy":
        return c2 * ca.log1p(s / c2)
    raise ValueError(f"unknown loss {loss!r} ({', '.join(LOSSES)})")


def loss_function(loss, scale_mm) -> ca.Function:
    """CasADi ``rho(s) -> (ρ, ρ', ρ'')`` of one squared residual ``s`` (mm²): the loss written once."""
    s = ca.SX.sym("s")
    rho = rho_expression(s, loss, scale_mm)
    d1 = ca.gradient(rho, s)
    return ca.Function("rho", [s], [rho, d1, ca.gradient(d1, s)])


def robust_along(rho_prime, rho_second, s):
    """The Gauss-Newton Hessian's weight on ``(Jᵀr)(Jᵀr)ᵀ`` of a row: ``max(2 ρ'', -(1 - keep) ρ' / s)``.

    Works on CasADi expressions and on numpy arrays alike.
    """
    floor = 1e-300
    if isinstance(s, np.ndarray):
        return np.maximum(2.0 * rho_second, -(1.0 - ROBUST_CURVATURE_KEEP) * rho_prime / np.maximum(s, floor))
    return ca.fmax(2.0 * rho_second, -(1.0 - ROBUST_CURVATURE_KEEP) * rho_prime / ca.fmax(s, floor))


def residual_jacobian(robot, q, T, frames=False, marker=None, position_only=False, jacobian=True):
    """Residuals of measured poses at ``robot`` and their derivative with respect to its errors.

    Parameters
    ----------
    robot : DHRobot or SerialChain
        The model, with its current errors folded in.
    q : ndarray, shape (N, n)
        Commanded joint values (rad, mm for prismatic joints).
    T : ndarray, shape (N, 4, 4)
        Measured end frames (mm); only the position column is read when
        ``position_only``.
    frames : bool
        Whether the base and tool (or marker) errors are among the errors.
    marker : ndarray of int, shape (N,), optional
        The marker each row measures (a chain with markers; position-only).
    position_only : bool
        Residuals of the measured positions only.
    jacobian : bool
        Whether to compute the derivative.

    Returns
    -------
    e : ndarray, shape (N, m)
        ``pose_error(T, robot.fk(q))`` (m = 6; mm, rad), or the position
        part ``p_measured - p_model`` (m = 3, mm).
    J : ndarray, shape (N, m, p) or None
        ``∂e / ∂ε`` for errors ``ε`` applied to ``robot``
        (``robot.with_errors(ε)``, layout of ``robot.error_names(frames)``):
        ``-G`` for positions, ``-J_r(r)⁻¹ G_ω`` for the rotation vector ``r``
        of ``R_measured R_modelᵀ`` (``G`` the identification Jacobian, world
        coordinates).
    """
    q = np.asarray(q, dtype=float)
    if marker is not None and not position_only:
        raise ValueError("rows that measure markers are position-only (a marker is a point)")
    if marker is None:
        T_model = robot.fk(q)
        point = T_model[:, :3, 3]
    else:
        point = robot.marker_positions(q, marker)
    if position_only:
        e = T[:, :3, 3] - point
    else:
        e = pose_error(T, T_model)
    if not jacobian:
        return e, None
    if marker is None:
        G = robot.identification_jacobian(q, frames=frames)
    else:
        G = robot.identification_jacobian(q, frames=frames, marker=marker)
    if position_only:
        return e, -G[:, :3]
    J = np.empty_like(G)
    J[:, :3] = -G[:, :3]
    J[:, 3:] = -(right_jacobian_inverse(e[:, 3:]) @ G[:, 3:])
    return e, J


#: Rows whose rotation error is within this of π (rad) are evaluated by numpy: the symbolic rotation vector
#: (:func:`invcal.model.symbolic.pose_error`) clamps its argument within 4.5e-5 rad of π and, nearer than about
#: 1e-3 rad, loses digits in ``sqrt(u (2 - u))`` (``u = 1 - cos θ``, whose ``2 - u`` carries ~2e-16 of rounding:
#: ~1e-9 rad at π - 1e-3); at π - 0.01 that rounding is below 1e-12 rad.
NEAR_PI_RAD = 0.01
#: :data:`NEAR_PI_RAD` as ``1 - cos θ``.
NEAR_PI_U = 1.0 + float(np.cos(NEAR_PI_RAD))


def rows_function(model, frames=False, position_only=False, jacobian=True) -> ca.Function:
    """One row's residual (and its derivative in the errors) as a CasADi function, for compiled evaluation.

    The same residual as :func:`residual_jacobian`, written with the model's own CasADi chain
    (:func:`invcal.model.symbolic.dh_function` or :func:`~invcal.model.symbolic.chain_function`, errors ``dk``
    added to the model's parameters) and differentiated by CasADi. The base and tool are inputs, not numbers
    of the function: a registration moves them, and the function (its compiled library, its cache key) stays
    the robot's.

    Parameters
    ----------
    model : DHRobot or SerialChain
        The start model (no markers).
    frames, position_only : bool
        As :func:`residual_jacobian`.
    jacobian : bool
        Whether the function also returns the derivative.

    Returns
    -------
    casadi.Function
        ``(q (n,), measured, dk (p,), base (16,), tool (16,)) -> e (m,), u (1,) [, J (m * p,)]``:
        ``measured`` the end frame row-major (16, mm) or the position (3, mm); ``base`` and ``tool`` the
        model's frames row-major; ``e`` as :func:`residual_jacobian`; ``u`` ``1 - cos θ`` of the rotation
        error (0 for positions; rows above :data:`NEAR_PI_U` are the numpy path's); ``J`` ``∂e/∂dk`` as an
        ``m x p`` matrix flattened row-wise.
    """
    q = ca.SX.sym("q", model.n)
    dk = ca.SX.sym("dk", len(model.error_names(frames)))
    (base, tool), _ = symbolic.frame_inputs()
    if hasattr(model, "placements"):
        T_model = symbolic.chain_function(model, frames=frames, frames_in=True)(q, dk, base, tool)[0]
    else:
        T_model = symbolic.dh_function(model, frames=frames, frames_in=True)(q, dk, base, tool)
    if position_only:
        measured = ca.SX.sym("p_measured", 3)
        e, u = measured - T_model[:3, 3], ca.SX(0)
    else:
        measured = ca.SX.sym("T_measured", 16)
        T_measured = ca.reshape(measured, 4, 4).T
        e = symbolic.pose_error(T_measured, T_model)
        R = ca.mtimes(T_measured[:3, :3], T_model[:3, :3].T)
        u = 1 - (R[0, 0] + R[1, 1] + R[2, 2] - 1) / 2
    outputs, names = [e, u], ["e", "u"]
    if jacobian:
        outputs.append(ca.densify(ca.jacobian(e, dk).T))  # p x m column-major: m x p row-major
        names.append("J_rowmajor")
    kind = ("position" if position_only else "pose") + ("_frames" if frames else "")
    return ca.Function(f"identification_{kind}_{'jacobian' if jacobian else 'residual'}",
                       [q, measured, dk, base, tool], outputs, ["q", "measured", "dk", "base", "tool"], names)


def compiled_rows(model, frames, position_only):
    """``(residual, residual and Jacobian)`` of :func:`rows_function` as :class:`~invcal.model.compiled.BatchedFunction`
    (dk, base and tool shared by the rows), made once per model and options and kept in the model's CasADi
    cache: every solve of one ``identify`` (its adaptive rounds) reuses them."""
    key = ("identification_rows", bool(frames), bool(position_only))
    if key not in model._casadi:
        model._casadi[key] = tuple(compiled_c.BatchedFunction(rows_function(model, frames, position_only, jac),
                                                              shared=(2, 3, 4)) for jac in (False, True))
    return model._casadi[key]


class BatchedObjective:
    """The identification objective, its gradient and Gauss-Newton Hessian at scaled free variables ``x``.

    Parameters
    ----------
    model : DHRobot or SerialChain
        The start model; ``δ = 0`` is the model itself.
    q : ndarray, shape (M, n)
    T : ndarray, shape (M, 4, 4)
        Measured end frames (mm); NaN rotation parts allowed when ``position_only``.
    w : ndarray, shape (6,)
        ``Q``'s diagonal (1/mm² units of :class:`~invcal.identify.identification.PoseWeights`).
    free : ndarray of bool, shape (p,)
    scale : ndarray, shape (k,)
        The free variables' scales (mm or rad per unit of ``x``).
    frames, position_only, marker
        As :func:`residual_jacobian`.
    prior_diag : ndarray, shape (p,), optional
        ``λ`` (1/mm² per error unit², already divided by ``M``): the prior's
        term ``1/2 Σ λ_j δ_j²``.
    loss : str
        :data:`LOSSES`.
    loss_scale_mm : float, optional
        The robust loss's scale.
    compiled : bool
        Evaluate the rows by compiled C (:func:`rows_function`; not with markers, nor with compilation off or
        failing: then the numpy path, which is the default).

    Attributes
    ----------
    evaluations : dict
        How many value-only and value-gradient-Hessian evaluations ran.
    compiled : bool
        Whether the rows run as compiled C.
    """

    def __init__(self, model, q, T, w, free, scale, frames=False, position_only=False, marker=None,
                 prior_diag=None, loss="l2", loss_scale_mm=None, compiled=False):
        self.model = model
        self.q = np.ascontiguousarray(q, dtype=float)
        self.T = np.asarray(T, dtype=float)
        self.M = self.q.shape[0]
        self.free = np.asarray(free, dtype=bool)
        self.scale = np.asarray(scale, dtype=float)
        self.frames = frames
        self.position_only = position_only
        self.marker = None if marker is None else np.asarray(marker, dtype=int)
        w = np.asarray(w, dtype=float)
        self.root_w = np.sqrt(w[:3] if position_only else w)
        self.prior = np.zeros(self.free.size) if prior_diag is None else np.asarray(prior_diag, dtype=float)
        self.rho = None if loss == "l2" else loss_function(loss, loss_scale_mm)
        self.evaluations = {"value": 0, "derivatives": 0}
        self.failure = None  # the first exception raised inside an evaluation (for the caller to raise again)
        self._value = (None, None)
        self._derivatives = (None, None)
        self._functions = None
        if compiled and self.marker is None and compiled_c.enabled():
            functions = compiled_rows(model, frames, position_only)
            if all(f.compiled for f in functions):  # a fallback (no compiler) would only be slower
                self._functions = functions
                self._measured = np.ascontiguousarray(
                    self.T[:, :3, 3] if position_only else self.T.reshape(self.M, 16))
                self._frames_rows = (model.base.ravel(), model.tool.ravel())
        self.compiled = self._functions is not None

    def delta(self, x) -> np.ndarray:
        """``(p,)`` the full error vector of scaled free variables ``x``."""
        dk = np.zeros(self.free.size)
        dk[self.free] = self.scale * np.asarray(x, dtype=float).ravel()
        return dk

    def _loss(self, s):
        """``(ρ, ρ', ρ'')`` of the rows' squared residuals ``s`` ``(N,)``."""
        if self.rho is None:
            return s, np.ones_like(s), np.zeros_like(s)
        return tuple(np.asarray(o, dtype=float).ravel() for o in self.rho.map(s.size)(s[None, :]))

    def _mean(self, total, dk) -> float:
        """``f`` from the rows' summed loss ``total`` and the errors ``dk``: the mean, plus the prior's term."""
        return 0.5 * total / self.M + 0.5 * float(np.dot(self.prior, dk**2))

    def _chunks(self):
        return [slice(start, min(start + CHUNK, self.M)) for start in range(0, self.M, CHUNK)]

    def _point(self, dk, jacobian):
        """What every chunk's rows at errors ``dk`` need: ``[dk, model, chart]``, the numpy path's model with
        the errors folded in and, for the Jacobian, the chart ``∂ε/∂x`` ``(p, k)``; when compiled, made only
        if a row needs the numpy path (:meth:`_numpy_rows`)."""
        if self._functions is not None:
            return [dk, None, None]
        return [dk, self.model.with_errors(dk), self._chart(dk) if jacobian else None]

    def _chart(self, dk):
        return self.model.error_chart(dk, self.frames)[:, self.free] * self.scale  # (p, k): ∂ε/∂x

    def _rows(self, point, part, jacobian):
        """Weighted residuals ``(rows, m)`` of rows ``part`` at ``point`` (:meth:`_point`), and with
        ``jacobian`` their Jacobian in the variables ``(rows, m, k)``, unweighted."""
        if self._functions is None:
            e, J = self._numpy_rows(point, part, jacobian)
            return e * self.root_w, J
        dk = point[0]
        rows = self.q[part].shape[0]
        outputs = self._functions[int(jacobian)](self.q[part], self._measured[part], dk, *self._frames_rows)
        e, u = outputs[0], outputs[1][:, 0]
        J = None
        if jacobian:
            m = e.shape[1]
            J = outputs[2].reshape(rows, m, dk.size)[:, :, self.free] * self.scale  # ∂e/∂δ at the free δ = S x
        near_pi = np.flatnonzero(u > NEAR_PI_U)
        if near_pi.size:  # rotation errors of nearly π: the symbolic rotation vector clamps there
            start = part.start
            e_np, J_np = self._numpy_rows(point, start + near_pi, jacobian)
            e[near_pi] = e_np
            if jacobian:
                J[near_pi] = J_np
        return e * self.root_w, J

    def _numpy_rows(self, point, part, jacobian):
        """Unweighted residuals and Jacobian (in the variables) of rows ``part`` by numpy."""
        dk, robot, chart = point
        if robot is None:
            point[1] = robot = self.model.with_errors(dk)
        if jacobian and chart is None:
            point[2] = chart = self._chart(dk)
        marker = None if self.marker is None else self.marker[part]
        e, Je = residual_jacobian(robot, self.q[part], self.T[part], self.frames, marker, self.position_only,
                                  jacobian)
        if not jacobian:
            return e, None
        rows, m = e.shape
        return e, (Je.reshape(rows * m, -1) @ chart).reshape(rows, m, chart.shape[1])

    def value(self, x) -> float:
        """``f(x)`` (mm²)."""
        return self._recorded(self._value_at, x)

    def derivatives(self, x):
        """``(f, g (k,), H (k, k))`` at ``x``: the value, the exact gradient, the Gauss-Newton Hessian."""
        return self._recorded(self._derivatives_at, x)

    def fail(self, exc) -> None:
        """Record ``exc`` as :attr:`failure` (the first one is kept): every later evaluation fails at once.

        IPOPT takes a failed evaluation for a point to step back from and would go on iterating (for ever,
        if it never converges), so an exception or a Ctrl-C in or around an evaluation would not stop the
        solve; failing every later evaluation makes IPOPT give up within a few, and the caller raises
        :attr:`failure`.
        """
        if self.failure is None:
            self.failure = exc

    def _recorded(self, evaluate, x):
        """``evaluate(x)``, keeping the first exception in :attr:`failure` before it propagates."""
        if self.failure is not None:
            raise RuntimeError(f"an earlier evaluation raised {type(self.failure).__name__}")
        try:
            return evaluate(x)
        except BaseException as exc:  # a Ctrl-C too: off the main thread nothing else would see it
            self.fail(exc)
            raise

    def _value_at(self, x) -> float:
        key = np.asarray(x, dtype=float).tobytes()
        if self._derivatives[0] == key:
            return self._derivatives[1][0]
        if self._value[0] == key:
            return self._value[1]
        self.evaluations["value"] += 1
        dk = self.delta(x)
        point = self._point(dk, False)
        total = 0.0
        for part in self._chunks():
            r, _ = self._rows(point, part, False)
            total += float(np.sum(self._loss(np.einsum("ij,ij->i", r, r))[0]))
        f = self._mean(total, dk)
        self._value = (key, f)
        return f

    def _derivatives_at(self, x):
        key = np.asarray(x, dtype=float).tobytes()
        if self._derivatives[0] == key:
            return self._derivatives[1]
        self.evaluations["derivatives"] += 1
        dk = self.delta(x)
        point = self._point(dk, True)
        k = self.scale.size
        total, g, H = 0.0, np.zeros(k), np.zeros((k, k))
        for part in self._chunks():
            r, J = self._rows(point, part, True)
            rows, m = r.shape
            J = J * self.root_w[:, None]
            s = np.einsum("ij,ij->i", r, r)
            rho, d1, d2 = self._loss(s)
            total += float(np.sum(rho))
            Jr = np.einsum("imk,im->ik", J, r)  # (rows, k): Jᵀ r per row
            g += d1 @ Jr
            A = J.reshape(rows * m, k)
            if self.rho is None:
                H += A.T @ A
            else:
                A = A * np.repeat(np.sqrt(d1), m)[:, None]
                H += A.T @ A + Jr.T @ (robust_along(d1, d2, s)[:, None] * Jr)
            del r, J, A, Jr  # one chunk's temporaries at a time: freed before the next chunk's are made
        prior_x = self.prior[self.free] * self.scale**2  # the prior in the variables x
        f = self._mean(total, dk)
        g = g / self.M + prior_x * np.asarray(x, dtype=float).ravel()
        H = H / self.M + np.diag(prior_x)
        out = (f, g, H)
        self._derivatives = (key, out)
        return out


class _Callback(ca.Callback):
    """A CasADi function of a :class:`BatchedObjective` at ``x``: dense inputs and outputs of the given shapes."""

    def __init__(self, objective, name, shapes_in, shapes_out, names_in=None, names_out=None, opts=None):
        ca.Callback.__init__(self)
        self.objective = objective
        self.shapes_in, self.shapes_out = shapes_in, shapes_out
        self.names_in, self.names_out = names_in, names_out
        self.construct(name, opts or {})

    def get_n_in(self):
        return len(self.shapes_in)

    def get_n_out(self):
        return len(self.shapes_out)

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(*self.shapes_in[i])

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(*self.shapes_out[i])

    def get_name_in(self, i):
        return self.names_in[i] if self.names_in else f"i{i}"

    def get_name_out(self, i):
        return self.names_out[i] if self.names_out else f"o{i}"

    def _x(self, arg):
        return np.asarray(arg[0], dtype=float).ravel()

    def eval(self, arg):
        """:meth:`_eval`, an exception anywhere in it (a Ctrl-C in the conversions too) recorded by the
        objective (:meth:`BatchedObjective.fail`)."""
        try:
            return self._eval(arg)
        except BaseException as exc:
            self.objective.fail(exc)
            raise


class _Gradient(_Callback):
    """``(x, f) -> ∇fᵀ`` (1 x k): the Jacobian CasADi asks :class:`ObjectiveCallback` for."""

    def __init__(self, objective, name, opts):
        k = objective.scale.size
        super().__init__(objective, name, [(k, 1), (1, 1)], [(1, k)], opts=opts)

    def _eval(self, arg):
        return [ca.DM(self.objective.derivatives(self._x(arg))[1].reshape(1, -1))]


class ObjectiveCallback(_Callback):
    """``f(x)`` of a :class:`BatchedObjective` as a CasADi function, with its exact gradient.

    Keep a reference for as long as a solver built on it lives (CasADi does not own Python callbacks).
    """

    def __init__(self, objective, name="identification_objective"):
        self._gradient = None
        super().__init__(objective, name, [(objective.scale.size, 1)], [(1, 1)])

    def _eval(self, arg):
        return [ca.DM(self.objective.value(self._x(arg)))]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._gradient = _Gradient(self.objective, name, opts)
        return self._gradient


class HessianCallback(_Callback):
    """IPOPT's ``hess_lag``: ``(x, p, lam_f, lam_g) -> triu(lam_f H)`` with the Gauss-Newton ``H``."""

    def __init__(self, objective, name="identification_hessian"):
        k = objective.scale.size
        super().__init__(objective, name, [(k, 1), (0, 1), (1, 1), (0, 1)], [(k, k)],
                         ("x", "p", "lam_f", "lam_g"), ("triu_hess_gamma_x_x",))

    def get_sparsity_out(self, i):
        return ca.Sparsity.upper(self.objective.scale.size)

    def _eval(self, arg):
        return [ca.triu(ca.DM(float(arg[2]) * self.objective.derivatives(self._x(arg))[2]))]
