"""The Hopfield network of section 3.2: joint corrections as the state of a neural circuit.

Linearising the pose error at the controller's joint values ``q0``,
``e(dq) = dx - J dq`` with ``J`` the Jacobian of the *nominal* model at ``q0``
and ``dx`` the error predicted by the identified model
(``dx = pose_error(T_desired, f_identified(q0))``), the network minimises the
energy ::

    E(dq) = 1/2 e^T Q e + 1/2 dq^T Λ dq
          = -1/2 dq^T T dq - I^T dq + 1/2 dx^T Q dx,
    T = -(J^T Q J + Λ),   I = J^T Q dx

with the neuron dynamics ``d(dq)/dt = μ (T dq + I) = -μ ∂E/∂dq`` from
``dq(0) = 0``; ``Q``, ``Λ``, ``μ`` are positive (semi-)definite diagonals.

**Exact solution.** With ``M = diag(μ)``, ``H = J^T Q J + Λ`` and
``y = M^-1/2 dq``, the flow is ``dy/dt = -S y + c`` with ``S = M^1/2 H M^1/2``
symmetric and ``c = M^1/2 I``. Writing ``S = V diag(s) V^T``, ::

    dq(t) = M^1/2 V diag(φ(s, t)) V^T c,   φ(s, t) = (1 - exp(-s t)) / s

(``φ(0, t) = t``). As ``t -> ∞``, ``φ -> 1/s`` on ``s > 0``; on ``s = 0`` the
component of ``c`` vanishes (``c ⟂`` null space of ``S``), so even with
``Λ = 0`` and an exactly singular ``J`` the state settles, on
``M^1/2 S^+ M^1/2 I``: with equal ``μ_i`` the minimum-norm least-squares
correction. Where ``S`` is invertible the stable state is
``(J^T Q J + Λ)^-1 J^T Q dx``, the regularised least-squares solution.
At a finite time the weak modes (small ``s``) have only reached
``φ(s, t) <= t``: the circuit damps them by itself.

**Energy.** ``dE/dt = -(∂E/∂dq)^T M (∂E/∂dq) <= 0``: the energy never increases.

**Any serial chain.** With more joints than the six pose coordinates (a
redundant chain) and ``Λ = 0``, ``H`` is singular (rank 6): the stable state
is the modal solution above, ``M^1/2 S^+ M^1/2 I``, the correction that
removes ``dx`` with the smallest ``dq^T M^-1 dq`` — no change to the circuit
is needed, only to the rates. On a prismatic joint the correction is in mm
and the energy's gradient in 1/mm, so a scalar ``μ`` or ``Λ`` given to
:class:`Hopfield` is made unit-consistent per joint with the joint metric
``w`` (:func:`~invcal.compensate.base.joint_metric`: 1 per rad,
``1 / joint_mm_per_rad`` per mm): ``μ_i = μ / w_i²``, ``Λ_i = Λ w_i²``.
Then the stable state's ``dq^T M^-1 dq`` and the regularisation
``dq^T Λ dq`` count a prismatic joint's mm as 1/500 rad, as every
comparison of joints in :mod:`invcal.compensate` does (on the Puma 560,
``w = 1``: the paper's circuit, unchanged). Diagonals given per joint are
used as given.
"""

from __future__ import annotations

import numpy as np

from ..model.pose import pose_error
from .base import (
    JOINT_MM_PER_RAD,
    MAX_CORRECTION_MM,
    MAX_CORRECTION_RAD,
    CompensationResult,
    Compensator,
    check_inputs,
    correction_limits,
    joint_metric,
    too_large,
)
from .linalg import normal_matrix, spd_solve

#: Eigenvalues of ``S`` below this fraction of the largest count as zero.
NULL_TOL = 1e-13
#: :func:`hopfield_stable_state` solves by Cholesky where every pivot of ``H``
#: exceeds this fraction of its largest diagonal entry (condition number below
#: about 1e12), by the modes elsewhere.
RELATIVE_PIVOT = 1e-12


def _diag(v, size, name):
    v = np.asarray(v, dtype=float)
    v = np.full(size, float(v)) if v.ndim == 0 else v
    if v.shape != (size,) or np.any(v < 0) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be {size} non-negative finite diagonal entries, got {v}")
    return v


def _inputs(J, dx, Q, Lam, mu):
    J = np.asarray(J, dtype=float)
    dx = np.asarray(dx, dtype=float)
    m, n = J.shape[-2:]
    Q, Lam, mu = _diag(Q, m, "Q"), _diag(Lam, n, "Lam"), _diag(mu, n, "mu")
    if np.any(mu <= 0):
        raise ValueError("mu must be positive")
    if dx.shape[-1:] != (m,):
        raise ValueError(f"dx must have shape (..., {m}), got {dx.shape}")
    H, JtQ = normal_matrix(J, Q, Lam)
    I = np.einsum("...ij,...j->...i", JtQ, dx)
    return H, I, mu


def _modes(J, dx, Q, Lam, mu):
    H, I, mu = _inputs(J, dx, Q, Lam, mu)
    return _modes_of(H, I, mu)


def _modes_of(H, I, mu):
    r = np.sqrt(mu)
    S = r[:, None] * H * r[None, :]
    finite = np.isfinite(S).all(axis=(-1, -2)) & np.isfinite(I).all(axis=-1)
    if not finite.all():  # a point with NaN or inf input: its state is NaN, the others are unaffected
        S = np.where(finite[..., None, None], S, np.eye(S.shape[-1]))
    s, V = np.linalg.eigh(S)
    s = np.where(finite[..., None], np.maximum(s, 0.0), np.nan)
    c = np.einsum("...ji,...j->...i", V, r * I)  # V^T c
    null = s <= NULL_TOL * np.max(s, axis=-1, keepdims=True)
    return s, V, c, r, null


def hopfield_settle(J, dx, Q, Lam, mu, t):
    """Neuron state at time ``t`` from ``dq(0) = 0`` (exact solution of the linear ODE).

    Parameters
    ----------
    J : array_like, shape (..., 6, n)
        Jacobian (rows ``v`` mm/rad, ``ω`` rad/rad).
    dx : array_like, shape (..., 6)
        Pose error to remove (mm, rad).
    Q : array_like, shape (6,)
        Diagonal of ``Q`` (1/mm², 1/rad²).
    Lam : array_like, shape (n,)
        Diagonal of ``Λ``.
    mu : array_like, shape (n,)
        Diagonal of ``μ`` (1/s per unit energy gradient), positive.
    t : float
        Time (s); ``numpy.inf`` gives the stable state.

    Returns
    -------
    ndarray, shape (..., n)
        ``dq(t)`` (rad).
    """
    t = float(t)
    if not t >= 0:
        raise ValueError(f"t must be non-negative, got {t}")
    if np.isinf(t):
        return hopfield_stable_state(J, dx, Q, Lam, mu)
    s, V, c, r, null = _modes(J, dx, Q, Lam, mu)
    st = s * t
    phi = np.where(st > 1e-12, -np.expm1(-st) / np.where(s > 0, s, 1.0), t * (1.0 - 0.5 * st))
    # on exactly null modes c is zero up to rounding: keep them at zero rather than t * rounding
    phi = np.where(null, 0.0, phi)
    y = np.einsum("...ij,...j->...i", V, phi * c)
    return r * y


def structurally_singular(Q, Lam, m, n) -> bool:
    """Whether ``H = J^T Q J + Λ`` (``J`` ``(m, n)``) is singular whatever ``J``: ``#(Q > 0) + #(Λ > 0) < n``."""
    return int(np.count_nonzero(_diag(Q, m, "Q"))) + int(np.count_nonzero(_diag(Lam, n, "Lam"))) < n


def hopfield_stable_state(J, dx, Q, Lam, mu=1.0):
    """The circuit's stable state ``dq(∞)``, fast: ``hopfield_settle(..., t=inf)``.

    Where ``H = J^T Q J + Λ`` is positive definite (pivots above
    :data:`RELATIVE_PIVOT` of its largest diagonal entry) the state is
    ``H^-1 J^T Q dx``, independent of ``μ``, and is solved by a batched
    Cholesky factorisation (about 0.3 µs per 6-joint point instead of 3 µs
    for the eigen-decomposition). The other points (singular or nearly so)
    take the modal solution of :func:`hopfield_settle`, whose limit there is
    ``M^1/2 S^+ M^1/2 I`` (the minimum-norm state for equal rates).

    When ``H`` is singular by its structure — fewer weighted pose components
    (``Q_i > 0``) plus regularised joints (``Λ_i > 0``) than joints, as for a
    redundant chain (seven or more joints) with ``Λ = 0`` — every point takes
    the modal solution: a rank-deficient ``H`` can pass the pivot test by
    rounding (about 1 % of the points of a 7-joint arm do), and its Cholesky
    solution is then garbage.

    Parameters and result as :func:`hopfield_settle` without ``t``.
    """
    H, I, mu = _inputs(J, dx, Q, Lam, mu)
    if structurally_singular(Q, Lam, *np.shape(J)[-2:]):
        dq, ok = np.full(I.shape, np.nan), np.zeros(I.shape[:-1], dtype=bool)
    else:
        dq, ok = spd_solve(H, I, RELATIVE_PIVOT)
    if not ok.all():
        bad = ~ok
        s, V, c, r, null = _modes_of(H[bad], I[bad], mu)
        phi = np.where(null, 0.0, 1.0 / np.where(null, 1.0, s))
        dq[bad] = r * np.einsum("...ij,...j->...i", V, phi * c)
    return dq


def hopfield_energy(J, dx, Q, Lam, dq):
    """Energy ``E = 1/2 e^T Q e + 1/2 dq^T Λ dq`` with ``e = dx - J dq``; shape ``(...)``."""
    J, dx, dq = (np.asarray(a, dtype=float) for a in (J, dx, dq))
    e = dx - np.einsum("...ij,...j->...i", J, dq)
    return 0.5 * np.sum(np.asarray(Q) * e**2, axis=-1) + 0.5 * np.sum(np.asarray(Lam) * dq**2, axis=-1)


def settling_time(J, dx, Q, Lam, mu, rel_tol=0.01):
    """Time (s) after which ``|dq(t) - dq(∞)| <= rel_tol |dq(∞)|`` for good, per point ``(...)``.

    The distance to the stable state is ``|M^1/2 V diag(exp(-s t)) a|`` with
    ``a = V^T c / s``. With equal rates ``μ_i`` it decreases monotonically
    (``M^1/2`` is a multiple of the identity and ``V`` orthogonal), and
    bisection on it gives the settling time exactly. With unequal rates it
    can rise again after a dip; bisection then runs on the monotone upper
    bound ``Σ_i |M^1/2 v_i| |a_i| exp(-s_i t)``, which gives a time after
    which the distance is guaranteed below the tolerance (at most a little
    later than the exact one).
    """
    s, V, c, r, null = _modes(J, dx, Q, Lam, mu)
    live = ~null
    amp = np.where(live, c / np.where(live, s, 1.0), 0.0)
    uniform = bool(np.all(r == r[0]))
    column_norms = np.linalg.norm(r[:, None] * V, axis=-2)  # |M^1/2 v_i|

    def gap(t):
        decay = np.exp(-s * t[..., None]) * amp
        if uniform:
            return np.linalg.norm(r * np.einsum("...ij,...j->...i", V, decay), axis=-1)
        return np.sum(column_norms * np.abs(decay), axis=-1)

    target = rel_tol * np.linalg.norm(r * np.einsum("...ij,...j->...i", V, amp), axis=-1)
    lo = np.zeros(target.shape)
    smin = np.min(np.where(live, s, np.inf), axis=-1)
    hi = np.where(np.isfinite(smin), 50.0 / np.where(np.isfinite(smin), smin, 1.0), 0.0)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        above = gap(mid) > target
        lo = np.where(above, mid, lo)
        hi = np.where(above, hi, mid)
    return hi


def hopfield_integrate(J, dx, Q, Lam, mu, t_eval, rtol=1e-10, atol=1e-14):
    """The same dynamics by a numerical integrator (SciPy's Radau), one point.

    Parameters
    ----------
    J : (6, n), dx : (6,)
    t_eval : array_like
        Increasing times (s), the first 0.

    Returns
    -------
    ndarray, shape (len(t_eval), n)
    """
    from scipy.integrate import solve_ivp

    J, dx = np.asarray(J, float), np.asarray(dx, float)
    Q, Lam, mu = np.asarray(Q, float), np.asarray(Lam, float), np.asarray(mu, float)
    A = -mu[:, None] * (J.T @ (Q[:, None] * J) + np.diag(Lam))
    b = mu * (J.T @ (Q * dx))
    sol = solve_ivp(lambda _, y: A @ y + b, (0.0, float(t_eval[-1])), np.zeros(J.shape[1]), method="Radau",
                    t_eval=t_eval, jac=lambda *_: A, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"integration failed: {sol.message}")
    return sol.y.T


class Hopfield(Compensator):
    """Hopfield-network compensation, one or several (re-linearised) iterations.

    Iteration ``k`` builds ``T`` and ``I`` from ``J`` of the nominal model at
    ``q_k`` and ``dx_k = pose_error(T_desired, f_identified(q_k))``, lets the
    circuit run for ``settle_s`` seconds (``inf``: the stable state) and adds
    the neuron state to the joints.

    Parameters
    ----------
    nominal, identified : DHRobot or SerialChain
    Q : (6,), Lam : (n,), mu : (n,) diagonals
        The paper: ``Q = I`` (mm and rad), ``Λ = 0``, ``μ_i = 1e6``. A
        scalar ``Λ`` or ``μ`` is scaled per joint unit (module docstring).
    settle_s : float
        How long the circuit runs per iteration (s).
    iterations : int
    max_correction_rad : float
        A total correction above this (as for :class:`invcal.compensate.newton.NewtonRaphson`)
        is refused: status ``correction_too_large``, the joints stay nominal.
        With ``Λ = 0`` near a singularity the stable state is the Newton step
        and can be arbitrarily large.
    max_correction_mm : float
        The same bound for a prismatic joint (mm).
    joint_mm_per_rad : float
        The joint metric of the scalar ``Λ`` and ``μ`` (module docstring).
    """

    name = "hopfield"

    def __init__(self, nominal, identified, Q=(1.0,) * 6, Lam=0.0, mu=1e6, settle_s=np.inf, iterations=1,
                 max_correction_rad=MAX_CORRECTION_RAD, max_correction_mm=MAX_CORRECTION_MM,
                 joint_mm_per_rad=JOINT_MM_PER_RAD):
        self.nominal = nominal
        self.identified = identified
        self.Q = Q
        self.Lam = Lam
        self.mu = mu
        self.settle_s = settle_s
        self.iterations = iterations
        self.max_correction_rad = max_correction_rad
        self.max_correction_mm = max_correction_mm
        self.joint_mm_per_rad = joint_mm_per_rad

    def circuit(self):
        """``(Lam, mu)`` the circuit runs with: a scalar scaled per joint unit (module docstring), else as given."""
        w = joint_metric(self.nominal, self.joint_mm_per_rad)
        Lam, mu = np.asarray(self.Lam, dtype=float), np.asarray(self.mu, dtype=float)
        if np.all(w == 1.0):  # no prismatic joint: as given
            return self.Lam, self.mu
        return (Lam * w**2 if Lam.ndim == 0 else Lam), (mu / w**2 if mu.ndim == 0 else mu)

    def compensate(self, T_desired, q0) -> CompensationResult:
        T_desired, q0 = check_inputs(T_desired, q0, self.nominal.n)
        batch, n = q0.shape[:-1], self.nominal.n
        Td = T_desired.reshape(-1, 4, 4)
        q = q0.reshape(-1, n).copy()
        Lam, mu = self.circuit()
        for _ in range(self.iterations):
            J = self.nominal.jacobian(q)
            dx = pose_error(Td, self.identified.fk(q))
            q = q + hopfield_settle(J, dx, self.Q, Lam, mu, self.settle_s)
        residual = pose_error(Td, self.identified.fk(q))
        dq = q - q0.reshape(-1, n)
        limits = correction_limits(self.nominal, self.max_correction_rad, self.max_correction_mm)
        status = np.where(too_large(dq, limits), "correction_too_large", "ok")
        return CompensationResult.build(self.name, q0, dq.reshape(batch + (n,)), status.reshape(batch),
                                        np.full(batch, self.iterations), residual.reshape(batch + (6,)))
