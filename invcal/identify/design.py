"""Optimal experimental design: which calibration poses to measure.

The information a measured pose ``i`` brings about the free identification
errors is ``M_i = S G_iᵀ W G_i S`` (``p x p``), ``G_i`` the
identification Jacobian (:meth:`invcal.DHRobot.identification_jacobian`),
``W`` the pose weight's diagonal (1/mm², only the measured rows,
``W > 0``), ``S = diag(parameter_scales)`` (1 mm for lengths, 1 mrad for
angles) so that every criterion is unit-free: a parameter of 1 in ``M``'s
coordinates is 1 mm or 1 mrad (the error is ``δ = S x``, so ``G`` becomes ``G S``). It is built from
:func:`invcal.identify.identifiability.measured_stack`, the same block as
the identification's posterior ``Jᵀ J``, so what is planned is what is
identified. With noise ``σ`` (mm per measured, weighted coordinate) the
scaled parameters' covariance is ``σ² M⁻¹``; ``S σ² M⁻¹ S`` is in mm and rad.

A design puts weights ``w`` on the candidates; its information is
``M(w) = Σ w_i M_i + P`` (``P`` a prior precision in the same scaled
coordinates, default 0). Criteria, each returned with "larger is better"
(:func:`criterion_value`):

* ``"D"``: ``log det M``;
* ``"A"``: ``-trace M⁻¹``;
* ``"I"``: ``-trace(R M⁻¹)``, ``R`` the mean of ``Hᵀ H`` over a region, ``H``
  the prediction Jacobian (mm per scaled parameter): the mean predicted
  position variance per ``σ²``.

:func:`relaxed_design` solves the convex relaxation (weights on the
simplex) with cvxpy; :func:`exact_design` rounds it to ``k`` distinct poses
and improves them by a Fedorov exchange that never lowers the criterion.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .identifiability import measured_stack, parameter_scales

CRITERIA = ("D", "A", "I")
#: Clarabel's tolerances by default (its own are 1e-8): tighter, so the Kiefer-Wolfowitz gap of the
#: returned weights comes out near 1e-6 rather than 1e-4 (the weights off the support shrink further).
CLARABEL_OPTIONS = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}
#: A swap is taken only when it raises the criterion by more than this, relative to ``max(1, |value|)``:
#: rounding in the rank-update formulas is about 1e-13 of the value, so no swap cycles on rounding.
SWAP_RTOL = 1e-10
#: Relative rank tolerance of one pose's information (its eigenvalues below this times the largest are 0).
FACTOR_RTOL = 1e-12


#: The share of :func:`candidate_poses` drawn on the box's three levels (its faces, edges, corners and centre).
LEVEL_FRACTION = 0.5


def candidate_poses(lower, upper, count, rng, level_fraction=LEVEL_FRACTION):
    """Candidate joint sets in a box: uniform draws, and draws on the box's three levels per joint.

    Optimal designs put their poses where the pose errors' sensitivities are
    largest, mostly on the faces and corners of the region, which uniform
    draws rarely reach (in 6 joints, one uniform draw in a million has every
    joint in the outer 5 % of its range). So a share ``level_fraction`` of
    the candidates has each joint at its lower bound, its middle or its upper
    bound: distinct rows of the ``3ⁿ`` such combinations, drawn without
    replacement (all of them when fewer than asked; the uniform draws make up
    the count). The others are uniform in the box and also serve as the
    region's sample (the I criterion's average, ``region = q[:n_uniform]``).

    Parameters
    ----------
    lower, upper : array_like, shape (n,)
        The box (rad; mm for prismatic joints), finite, ``lower <= upper``.
    count : int
        Number of candidates.
    rng : numpy.random.Generator
    level_fraction : float in [0, 1)

    Returns
    -------
    q : ndarray, shape (count, n)
        The uniform draws first, then the three-level draws.
    n_uniform : int
        How many of ``q``'s rows are uniform draws.
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower <= upper)):
        raise ValueError("the candidates' box needs finite bounds with lower <= upper")
    if not 0.0 <= level_fraction < 1.0:
        raise ValueError(f"level_fraction {level_fraction}: not in [0, 1)")
    count, n = int(count), lower.size
    n_levels = int(round(level_fraction * count))
    if 3.0**n <= 1e6:  # distinct level rows: drawn without replacement (all 3ⁿ of them if fewer than asked)
        codes = rng.choice(3**n, size=min(n_levels, 3**n), replace=False)
        digits = (codes[:, None] // 3 ** np.arange(n)) % 3
    else:  # 3ⁿ rows too many to enumerate; duplicates among n_levels draws are rare and removed below
        digits = rng.integers(0, 3, (n_levels, n))
    levels = np.stack([lower, 0.5 * (lower + upper), upper])[digits, np.arange(n)]
    _, first = np.unique(levels, axis=0, return_index=True)  # a joint with lower == upper repeats its levels
    levels = levels[np.sort(first)]
    n_uniform = count - len(levels)
    uniform = rng.uniform(lower, upper, (n_uniform, n))
    return np.concatenate([uniform, levels]), n_uniform


def region_matrix(robot, q, frames=False, free=None, marker=None) -> np.ndarray:
    """``R = mean_n H_nᵀ H_n`` over the region's poses: the I criterion's weight (unit-free, ``(p, p)``).

    ``H_n`` (``3 x p``) is the position rows of the identification Jacobian
    at ``q[n]``, scaled as :func:`information_matrices` (per 1 mm or 1 mrad
    of error), so ``trace(R C)`` is the mean predicted position variance
    (mm²) over the region for a scaled-parameter covariance ``C``.

    Parameters
    ----------
    robot : DHRobot or chain
    q : array_like, shape (N, n)
        The region's poses (rad; mm for prismatic joints).
    frames : bool
    free : array_like of bool, shape (L,), optional
    marker : array_like of int, shape (N,), optional

    Returns
    -------
    ndarray, shape (p, p)
    """
    return region_weight(region_jacobians(robot, q, frames, free, marker))


def region_weight(H) -> np.ndarray:
    """``(p, p)`` ``mean_n H_nᵀ H_n`` of :func:`region_jacobians` ``H`` ``(N, 3, p)``: :func:`region_matrix`."""
    return np.einsum("nij,nik->jk", H, H) / len(H)


def region_jacobians(robot, q, frames=False, free=None, marker=None) -> np.ndarray:
    """``(N, 3, p)`` position Jacobians of the free errors at ``q``, scaled as :func:`information_matrices`."""
    q = np.atleast_2d(np.asarray(q, float))
    L = len(robot.error_names(frames))
    free = np.ones(L, bool) if free is None else np.asarray(free, bool)
    kwargs = {} if marker is None else {"marker": marker}
    G = robot.identification_jacobian(q, frames=frames, **kwargs)
    return G[:, :3][:, :, free] * parameter_scales(robot, frames)[free]


def information_matrices(robot, q, weights_diag, frames=False, marker=None, free=None) -> np.ndarray:
    """Per-pose information ``S G_iᵀ W G_i S`` of the free errors, scaled to be unit-free.

    Parameters
    ----------
    robot : DHRobot or chain
        The nominal model (its base and tool frames are used).
    q : array_like, shape (N, n)
        Candidate configurations (rad; mm for prismatic joints).
    weights_diag : array_like, shape (6,)
        ``W``'s diagonal (1/mm², 1/rad² scaled as :class:`PoseWeights`); rows
        with weight 0 are not measured (a tracker: ``(1, 1, 1, 0, 0, 0)``).
    frames : bool
        Include the base and tool frame errors (``robot.error_names(frames)``).
    marker : array_like of int, shape (N,), optional
        The marker each candidate measures (a chain with markers).
    free : array_like of bool, shape (L,), optional
        Over ``robot.error_names(frames)``: the errors identified; default all.

    Returns
    -------
    ndarray, shape (N, p, p)
        ``p = free.sum()``; in scaled coordinates (per 1 mm or 1 mrad of
        error, :func:`invcal.identify.identifiability.parameter_scales`), per
        mm² of weighted measurement.
    """
    q = np.atleast_2d(np.asarray(q, float))
    L = len(robot.error_names(frames))
    free = np.ones(L, bool) if free is None else np.asarray(free, bool)
    A = measured_stack(robot, q, weights_diag, frames, marker, free)
    A = A * parameter_scales(robot, frames)[free]  # per scaled variable: δ = scale · x
    G = A.reshape(q.shape[0], -1, A.shape[1])
    return np.einsum("nmi,nmj->nij", G, G)


def _check_criterion(criterion, R, p):
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {CRITERIA}, not {criterion!r}")
    if criterion == "I":
        if R is None:
            raise ValueError("the I-criterion needs R (p x p), the region's mean prediction H^T H")
        R = np.asarray(R, float)
        if R.shape != (p, p):
            raise ValueError(f"R has shape {R.shape}, expected ({p}, {p})")
        return R
    return np.eye(p) if criterion == "A" else None


def criterion_value(M, criterion, R=None) -> float:
    """The criterion of an information matrix, larger is better.

    Parameters
    ----------
    M : array_like, shape (p, p)
        Information matrix (scaled coordinates), symmetric positive semidefinite.
    criterion : {"D", "A", "I"}
        ``log det M``, ``-trace M⁻¹``, ``-trace(R M⁻¹)``.
    R : array_like, shape (p, p), optional
        The I-criterion's weight (required for ``"I"``).

    Returns
    -------
    float
        ``-inf`` for a singular ``M`` (no Cholesky factor).
    """
    M = np.asarray(M, float)
    R = _check_criterion(criterion, R, M.shape[0])
    try:
        C = np.linalg.cholesky(0.5 * (M + M.T))
    except np.linalg.LinAlgError:
        return -np.inf
    if criterion == "D":
        return float(2.0 * np.sum(np.log(np.diag(C))))
    Cinv = np.linalg.inv(C)
    Minv = Cinv.T @ Cinv
    return float(-np.trace(R @ Minv))


def _gradient(M_i, M, criterion, R):
    """``(N,)`` derivative of the criterion along each candidate's weight, at ``M``."""
    Minv = np.linalg.inv(M)
    K = Minv if criterion == "D" else Minv @ R @ Minv
    return np.einsum("ij,nji->n", K, M_i)


def kiefer_wolfowitz_gap(M_i, weights, criterion, R=None, prior=None) -> float:
    """Frank-Wolfe (Kiefer-Wolfowitz) gap of a design: an upper bound on its distance to the optimum.

    ``max_i ∂f/∂w_i - Σ_j w_j ∂f/∂w_j`` with ``f`` the criterion: for D and
    no prior ``max_i trace(M⁻¹ M_i) - p``; for A and I ``max_i trace(M⁻¹ R
    M⁻¹ M_i) - trace(R M⁻¹ (M - P) M⁻¹)``. ``f`` being concave, ``f(w*) -
    f(w)`` is at most this; it is 0 exactly at the optimum.

    Parameters
    ----------
    M_i : ndarray, shape (N, p, p)
    weights : ndarray, shape (N,)
        On the simplex.
    criterion : {"D", "A", "I"}
    R, prior : ndarray, shape (p, p), optional

    Returns
    -------
    float
        In the criterion's units (log for D); ``inf`` for a singular design.
    """
    M_i = np.asarray(M_i, float)
    p = M_i.shape[1]
    R = _check_criterion(criterion, R, p)
    w = np.asarray(weights, float)
    M = np.einsum("n,nij->ij", w, M_i) + (0.0 if prior is None else np.asarray(prior, float))
    if not np.isfinite(criterion_value(M, "D")):
        return float("inf")
    g = _gradient(M_i, M, criterion, R)
    return float(g.max() - w @ g)


@dataclass
class RelaxedDesign:
    """The continuous (approximate) optimal design.

    Attributes
    ----------
    weights : ndarray, shape (N,)
        On the simplex (non-negative, sum 1; the solver's tiny negatives clipped).
    value : float
        :func:`criterion_value` of ``Σ w_i M_i + P`` (unscaled ``M_i``).
    status : str
        cvxpy's status; success only for ``"optimal"``.
    solver : str
    gap : float
        :func:`kiefer_wolfowitz_gap` at ``weights``: a certificate, the
        criterion is at most this far below the relaxation's optimum.
    relative_gap : float
        ``gap`` for D (already relative: a log), ``gap / |value|`` for A and I.
    seconds : float
        Wall-clock time of the solve.
    success : bool
        ``status == "optimal"``.
    solved_on : ndarray of int, optional
        The candidates the last cvxpy solve saw (:func:`pruned_relaxed_design`;
        ``None``: all). ``weights`` are over all candidates, ``gap`` too.
    """

    weights: np.ndarray
    value: float
    status: str
    solver: str
    gap: float
    relative_gap: float
    seconds: float
    success: bool
    solved_on: np.ndarray = None

    @property
    def duality_gap(self) -> float:
        """Alias of ``gap``."""
        return self.gap


def _whitening(M_i, prior):
    """``(p, p)`` symmetric ``T`` with ``T M̄ T = I``, ``M̄`` the uniform design's information (plus the prior).

    The solver then sees an information of order one in every direction
    (the scaled errors' eigenvalues still span orders of magnitude); the
    congruence leaves the optimal weights of D, A and I unchanged (log det
    shifts by a constant, ``R`` becomes ``T R T``). Falls back to ``I /
    sqrt(mean trace)`` when ``M̄`` is singular.
    """
    Mbar = M_i.mean(axis=0) + (0.0 if prior is None else np.asarray(prior, float))
    Mbar = 0.5 * (Mbar + Mbar.T)
    evals, vecs = np.linalg.eigh(Mbar)
    if not evals[-1] > 0:
        raise ValueError("the candidates carry no information (every M_i is zero)")
    if evals[0] <= 1e-12 * evals[-1]:
        return np.eye(Mbar.shape[0]) / np.sqrt(np.trace(Mbar) / Mbar.shape[0])
    return (vecs / np.sqrt(evals)) @ vecs.T


def relaxed_design(M_i, criterion="D", R=None, prior=None, solver="CLARABEL", **solver_options) -> RelaxedDesign:
    """The convex relaxation of optimal design: weights on the simplex that optimise the criterion.

    ``max_w f(Σ w_i M_i + P)`` s.t. ``w >= 0, Σ w = 1``, with cvxpy:
    ``log_det`` for D, ``matrix_frac(L, M) = trace(Lᵀ M⁻¹ L)`` for A
    (``L = I``) and I (``R = L Lᵀ``). The ``M_i`` (and ``P``) are whitened
    first (:func:`_whitening`: the uniform design becomes the identity) so
    that the solver is well conditioned; the reported ``value`` and ``gap``
    are on the unscaled problem.

    Parameters
    ----------
    M_i : array_like, shape (N, p, p)
        :func:`information_matrices`.
    criterion : {"D", "A", "I"}
    R : array_like, shape (p, p), optional
        Required for ``"I"``.
    prior : array_like, shape (p, p), optional
        Prior precision in the same scaled coordinates (per design of total weight 1).
    solver : str
        A cvxpy solver name (``cvxpy.installed_solvers()``), e.g. ``"CLARABEL"`` or ``"SCS"``.
    **solver_options
        Passed to ``Problem.solve``.

    Returns
    -------
    RelaxedDesign
    """
    import cvxpy as cp

    M_i = np.asarray(M_i, float)
    N, p, _ = M_i.shape
    R = _check_criterion(criterion, R, p)
    T = _whitening(M_i, prior)
    flat = np.einsum("ij,njk,kl->nil", T, M_i, T).reshape(N, p * p).T  # (p², N), row-major entries
    w = cp.Variable(N, nonneg=True)
    M = cp.reshape(flat @ w, (p, p), order="C")
    if prior is not None:
        M = M + T @ np.asarray(prior, float) @ T
    M = 0.5 * (M + M.T)
    if criterion == "D":
        objective = cp.Maximize(cp.log_det(M))
    else:
        Rt = T @ R @ T  # trace(R M⁻¹) = trace(T R T (T M T)⁻¹)
        evals, vecs = np.linalg.eigh(0.5 * (Rt + Rt.T))
        Lr = vecs * np.sqrt(np.clip(evals, 0.0, None))
        objective = cp.Minimize(cp.matrix_frac(Lr, M))
    problem = cp.Problem(objective, [cp.sum(w) == 1])
    if solver.upper() == "CLARABEL" and not solver_options:
        solver_options = dict(CLARABEL_OPTIONS)
    t0 = time.perf_counter()
    try:
        problem.solve(solver=solver, **solver_options)
        status = str(problem.status)
    except cp.error.SolverError as exc:
        status = f"solver error: {exc}"
    seconds = time.perf_counter() - t0
    if w.value is None:
        weights = np.full(N, 1.0 / N)
        value, gap, rel = -np.inf, float("inf"), float("inf")
    else:
        weights = np.clip(np.asarray(w.value, float), 0.0, None)
        weights = weights / weights.sum()
        Mw = np.einsum("n,nij->ij", weights, M_i) + (0.0 if prior is None else np.asarray(prior, float))
        value = criterion_value(Mw, criterion, R)
        gap = kiefer_wolfowitz_gap(M_i, weights, criterion, R, prior)
        rel = gap if criterion == "D" else gap / max(abs(value), np.finfo(float).tiny)
    return RelaxedDesign(weights, value, status, solver, gap, rel, seconds, status == "optimal")


def pruned_relaxed_design(M_i, criterion="D", R=None, prior=None, solver="CLARABEL", keep=400, subset=1000,
                          seed=0) -> RelaxedDesign:
    """The relaxation over many candidates, solved on a pruned set and certified on all of them.

    1. :func:`relaxed_design` on ``subset`` candidates drawn at random (``seed``);
    2. at that design, the directional derivative of the criterion toward
       every candidate (the variance function ``trace(M⁻¹ M_i)`` for D); keep
       the subset's support (weights above 1e-6 of the largest) and the
       candidates of largest derivative, ``keep`` in all;
    3. :func:`relaxed_design` on those; its weights (zero elsewhere) are
       certified on all candidates by :func:`kiefer_wolfowitz_gap` (a
       candidate left out that would improve the design shows up there).

    With at most ``keep`` candidates it is :func:`relaxed_design` itself.
    ``seconds`` sums both solves.
    """
    M_i = np.asarray(M_i, float)
    N, p, _ = M_i.shape
    R = _check_criterion(criterion, R, p)
    if N <= keep:
        return relaxed_design(M_i, criterion, R, prior, solver)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    first = np.sort(rng.choice(N, min(subset, N), replace=False))
    r0 = relaxed_design(M_i[first], criterion, R, prior, solver)
    P = 0.0 if prior is None else np.asarray(prior, float)
    M = np.einsum("n,nij->ij", r0.weights, M_i[first]) + P
    g = _gradient(M_i, M, criterion, R)
    support = first[r0.weights > 1e-6 * r0.weights.max()]
    rest = np.setdiff1d(np.argsort(-g, kind="stable"), support, assume_unique=True)
    ranked = np.argsort(-g[rest], kind="stable")
    chosen = np.sort(np.concatenate([support, rest[ranked[: max(keep - support.size, 0)]]]))
    r1 = relaxed_design(M_i[chosen], criterion, R, prior, solver)
    weights = np.zeros(N)
    weights[chosen] = r1.weights
    gap = kiefer_wolfowitz_gap(M_i, weights, criterion, R, prior) if np.isfinite(r1.value) else float("inf")
    rel = gap if criterion == "D" else gap / max(abs(r1.value), np.finfo(float).tiny)
    return RelaxedDesign(weights, r1.value, r1.status, solver, gap, rel, time.perf_counter() - t0,
                         r0.success and r1.success, chosen)


@dataclass
class PlanResult:
    """An exact design: ``k`` distinct poses.

    Attributes
    ----------
    selected : ndarray of int, shape (k,)
        Sorted candidate indices.
    value_rounded : float
        :func:`criterion_value` of ``Σ_{selected} M_i + P`` after rounding the relaxation.
    value : float
        ... after the exchange (never below ``value_rounded``).
    swaps : int
    sweeps : int
    status : str
        ``"converged"`` when a whole sweep swaps nothing, ``"max_sweeps"`` when the sweeps ran out,
        ``"singular"`` when the design's information is still singular (criterion ``-inf``) at the end.
    relaxed : RelaxedDesign
    seconds : float
        The whole of :func:`exact_design`, the relaxation included if it ran there.
    history : list of float
        The criterion after rounding and after each swap (non-decreasing).
    """

    selected: np.ndarray
    value_rounded: float
    value: float
    swaps: int
    sweeps: int
    status: str
    relaxed: RelaxedDesign
    seconds: float
    history: list


def _factors(M_i):
    """``(N, r, p)`` factors ``F_i`` with ``F_iᵀ F_i = M_i``, ``r`` the largest numerical rank."""
    evals, vecs = np.linalg.eigh(0.5 * (M_i + np.swapaxes(M_i, 1, 2)))
    evals = np.clip(evals, 0.0, None)
    top = evals.max(axis=1, keepdims=True)
    rank = int(np.max(np.sum(evals > FACTOR_RTOL * np.where(top > 0, top, 1.0), axis=1)))
    rank = max(rank, 1)
    evals, vecs = evals[:, -rank:], vecs[:, :, -rank:]
    return np.swapaxes(vecs * np.sqrt(evals)[:, None, :], 1, 2), rank


def _swap_state(F, M, criterion, R):
    """What the swap scores of one information ``M`` (positive definite) share, for :func:`_swap_values`.

    Rank updates on ``M``: with ``U = [F_iᵀ F_jᵀ]``, ``S = diag(I, -I)``, ``D = S + Uᵀ M⁻¹ U``:
    ``det M' = det M · det(S D)`` and ``M'⁻¹ = M⁻¹ - Z D⁻¹ Zᵀ``, ``Z = M⁻¹ U``. Returns
    ``(Z, A, RZ, E_ii)``: ``M⁻¹ F_iᵀ``, ``F_i M⁻¹ F_iᵀ`` and (A and I criteria) ``R M⁻¹ F_iᵀ``,
    ``F_i M⁻¹ R M⁻¹ F_iᵀ``, every candidate ``i``.
    """
    FM = F @ np.linalg.inv(M)  # (N, r, p) = F_i M⁻¹ (matmul, not einsum: BLAS)
    Z = np.swapaxes(FM, 1, 2)  # (N, p, r) = M⁻¹ F_iᵀ
    A = FM @ np.swapaxes(F, 1, 2)  # F_i M⁻¹ F_iᵀ
    if criterion == "D":
        return Z, A, None, None
    RZ = R @ Z
    return Z, A, RZ, FM @ RZ


def _swap_values(F, sel_mask, state, criterion, base_value, j):
    """``(N,)`` criterion after swapping the selected pose ``j`` for candidate ``i`` (row).

    ``state``: :func:`_swap_state` of the current information. Selected
    candidates (rows) and singular results come out ``-inf``.
    """
    N, r, p = F.shape
    Z, A, RZ, E_ii = state
    eye = np.eye(r)
    out = np.full(N, -np.inf)
    cand = np.flatnonzero(~sel_mask)
    C = F[cand] @ Z[j]  # F_i M⁻¹ F_jᵀ
    top = np.concatenate([eye + A[cand], C], axis=2)
    bottom = np.concatenate([-np.swapaxes(C, 1, 2), np.broadcast_to(eye - A[j], C.shape)], axis=2)
    SD = np.concatenate([top, bottom], axis=1)  # S D: det M' / det M
    sign, logdet = np.linalg.slogdet(SD)
    ok = (sign > 0) & np.isfinite(logdet)
    if criterion == "D":
        out[cand] = np.where(ok, base_value + logdet, -np.inf)
        return out
    D = SD.copy()
    D[:, r:, :] *= -1.0
    D[~ok] = np.eye(2 * r)
    E_ij = np.swapaxes(RZ[cand], 1, 2) @ Z[j]
    E = np.concatenate([np.concatenate([E_ii[cand], E_ij], axis=2),
                        np.concatenate([np.swapaxes(E_ij, 1, 2),
                                        np.broadcast_to(E_ii[j], E_ij.shape)], axis=2)], axis=1)
    delta = np.trace(np.linalg.solve(D, E), axis1=1, axis2=2)
    out[cand] = np.where(ok, base_value + delta, -np.inf)  # -tr(R M'⁻¹) = -tr(R M⁻¹) + tr(D⁻¹ E)
    return out


def exact_design(M_i, k, criterion="D", R=None, prior=None, relaxed=None, max_sweeps=50,
                 solver="CLARABEL", prune=400) -> PlanResult:
    """``k`` distinct poses: the relaxation rounded to its ``k`` largest weights, then a Fedorov exchange.

    A sweep visits each selected pose in turn (the modified Fedorov exchange
    of Cook & Nachtsheim, 1980), scores its swap for every unselected
    candidate (rank updates, :func:`_swap_values`) and takes the best at once
    if it raises the criterion by more than :data:`SWAP_RTOL`; the criterion
    is then recomputed from scratch and checked not to have dropped. Stops
    when a whole sweep swaps nothing (``"converged"``) or after ``max_sweeps``.

    Parameters
    ----------
    M_i : array_like, shape (N, p, p)
        :func:`information_matrices`.
    k : int
        Number of poses.
    criterion : {"D", "A", "I"}
    R : array_like, shape (p, p), optional
    prior : array_like, shape (p, p), optional
        Prior precision per unit of design weight, as :func:`relaxed_design` takes it: the ``k`` poses'
        information is ``Σ_{selected} M_i + k P`` (``k`` times the relaxation's ``Σ w_i M_i + P`` at
        ``w_i = 1/k``), so relaxation, rounding and exchange optimise one objective. With a prior
        precision ``P₀`` (per mm² of parameters) and noise ``σ``, pass ``P = σ² P₀ / k``.
    relaxed : RelaxedDesign, optional
        A relaxation already solved on these ``M_i``; default solved here
        with ``solver``: :func:`relaxed_design`, or with more than ``prune``
        candidates :func:`pruned_relaxed_design` (``keep=prune``; ``None``: never prune).
        The exchange always runs over all candidates.
    max_sweeps : int
    solver : str
    prune : int or None

    Returns
    -------
    PlanResult

    Raises
    ------
    ValueError
        Fewer candidates than ``k``; or, without a prior, ``k`` poses cannot
        reach full rank (the ``k`` largest per-pose ranks sum to less than ``p``).
    """
    t0 = time.perf_counter()
    M_i = np.asarray(M_i, float)
    N, p, _ = M_i.shape
    R = _check_criterion(criterion, R, p)
    k = int(k)
    if k < 1 or N < k:
        raise ValueError(f"cannot choose k = {k} distinct poses from {N} candidates")
    F, _ = _factors(M_i)
    if prior is None:
        ranks = np.sort(np.linalg.matrix_rank(M_i, hermitian=True))[::-1]
        if ranks[:k].sum() < p:
            raise ValueError(f"k = {k} poses of at most rank {ranks[0]} each cannot determine the {p} free "
                             f"parameters without a prior: choose k >= {int(np.ceil(p / max(ranks[0], 1)))}")
    P = np.zeros((p, p)) if prior is None else k * np.asarray(prior, float)  # k poses of weight 1/k each
    if relaxed is None:
        if prune is not None and N > prune:
            relaxed = pruned_relaxed_design(M_i, criterion, R, prior, solver, keep=prune)
        else:
            relaxed = relaxed_design(M_i, criterion, R, prior, solver)
    order = np.argsort(-relaxed.weights, kind="stable")
    selected = np.sort(order[:k])

    def info(sel):
        return M_i[sel].sum(axis=0) + P

    value = criterion_value(info(selected), criterion, R)
    value_rounded = value
    history = [value]
    swaps = sweeps = 0
    status = "max_sweeps"
    ridge = 0.0
    while sweeps < max_sweeps:
        sweeps += 1
        swapped = False
        state = None  # the current information's shared rank-update terms, made again after each swap
        for col in range(k):  # modified Fedorov: each selected pose in turn, swapped at once if that helps
            if state is None:
                M = info(selected)
                if not np.isfinite(value):  # a singular start: score the swaps on a slightly regularised M
                    ridge = 1e-9 * max(np.trace(M) / p, 1e-300)
                base = criterion_value(M + ridge * np.eye(p), criterion, R)
                mask = np.zeros(N, bool)
                mask[selected] = True
                state = _swap_state(F, M + ridge * np.eye(p), criterion, R)
            scores = _swap_values(F, mask, state, criterion, base, selected[col])
            i = int(np.argmax(scores))
            if not scores[i] > base + SWAP_RTOL * max(1.0, abs(base)):
                continue
            trial = selected.copy()
            trial[col] = i
            new = criterion_value(info(trial), criterion, R)
            if not (new > value or (not np.isfinite(value) and ridge > 0)):
                continue  # the update's predicted gain did not survive exact recomputation
            selected, value = trial, new
            state = None
            swaps += 1
            swapped = True
            history.append(value)
            ridge = 0.0
        if not swapped:
            status = "converged"
            break
    if not np.isfinite(value):
        status = "singular"  # no swap found a design of full rank: the criterion is -inf
    selected = np.sort(selected)
    return PlanResult(selected, value_rounded, value, swaps, sweeps, status, relaxed,
                      time.perf_counter() - t0, history)
