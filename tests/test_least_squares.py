"""The batched identification objective (:mod:`invcal.identify.least_squares`) and what it is built on.

From the bottom up:

1. SO(3)'s right Jacobian and its inverse (:mod:`invcal.model.rotations`) against finite differences of
   ``Exp``, against each other, and across the series/closed-form switch.
2. The errors' chart (``error_chart``) of a D-H robot and of a serial chain (with a tool frame, with markers):
   the identification Jacobian at ``δ0`` times the chart is the derivative with respect to ``δ0`` itself.
3. :func:`residual_jacobian` against CasADi's automatic differentiation of the graph engine's residual.
4. :class:`BatchedObjective` (value, exact gradient, Gauss-Newton Hessian) against the graph engine's
   :class:`_Problem` on the same data: losses, a prior, position-only rows, markers; and against finite
   differences of its own value.
5. ``identify(engine="batched")`` against ``identify(engine="graph")``: the same identified errors.
6. More data never turns success into failure (the CLI's defaults at 120, 2000 and 6000 poses); chunking the
   rows does not change the result.
7. A solve that did not converge is not reported as a success.
8. The rows by compiled C (:func:`rows_function`) against the numpy rows: the objective and ``identify``.

Every numerical tolerance says where it comes from (finite-difference step, truncation and rounding orders).
Lengths mm, angles rad.
"""

import dataclasses

import casadi as ca
import numpy as np
import pytest

import invcal
from invcal.cli import build_parser
from invcal.cli.identify import DEFAULT_PRIOR_DEG, DEFAULT_PRIOR_MM, identify_options
from invcal.identify import least_squares
from invcal.identify.identifiability import parameter_scales, select_free
from invcal.identify.identification import (
    IdentificationInputError,
    PoseWeights,
    _BatchedProblem,
    _prior_diagonal,
    _Problem,
    _stopping,
    identify,
)
from invcal.identify.least_squares import (
    BatchedObjective,
    residual_jacobian,
    rows_function,
)
from invcal.measure.area import CalibrationArea
from invcal.measure.datasets import simulate_dataset
from invcal.measure.simulation import SimulationConfig, tracker_setup
from invcal.model import compiled, symbolic
from invcal.model.chain import SerialChain, placement_from_xyz_rpy
from invcal.model.pose import pose_error
from invcal.model.robot import perturbation
from invcal.model.rotations import (
    SERIES_ANGLE_RAD,
    matrix_from_rotvec,
    right_jacobian,
    right_jacobian_inverse,
    rotvec_from_matrix,
)

# --------------------------------------------------------------------------------------------------- models

BASE = placement_from_xyz_rpy([1500.0, -300.0, 200.0], [0.3, -0.2, 1.1])  # an instrument 1.5 m away
TOOL = placement_from_xyz_rpy([20.0, -10.0, 120.0], [0.1, 0.2, -0.3])
MARKERS = {"A": [30.0, 0.0, 80.0], "B": [-20.0, 40.0, 100.0], "C": [0.0, -50.0, 60.0]}


def puma_dh():
    """The Puma 560 with Hayati's β on its parallel link, a base and a tool frame."""
    return invcal.puma560().with_hayati().with_frames(BASE, TOOL)


def puma_chain():
    """The Puma's D-H geometry as a serial chain whose third joint is prismatic (mm)."""
    puma = invcal.puma560()
    types = ["revolute", "revolute", "prismatic", "revolute", "revolute", "revolute"]
    return SerialChain.from_dh(puma.a, puma.d, puma.alpha, puma.theta_offset, joint_types=types)


MODELS = {
    "dh": puma_dh,
    "chain": lambda: puma_chain().with_frames(BASE, TOOL),
    "chain-markers": lambda: puma_chain().with_frames(BASE, TOOL).with_markers(MARKERS),
}


def draw_q(rng, model, N):
    """``(N, n)`` joint values: revolute joints within ±1.2 rad, prismatic ones within ±100 mm."""
    q = rng.uniform(-1.2, 1.2, (N, model.n))
    prismatic = np.asarray(getattr(model, "prismatic", np.zeros(model.n, bool)))
    q[:, prismatic] = rng.uniform(-100.0, 100.0, (N, int(prismatic.sum())))
    return q


def draw_errors(rng, model, frames=True, mm=0.05, rad=0.15):
    """Random errors over ``model.error_names(frames)``: ``N(0, mm)`` on lengths, ``N(0, rad)`` on angles."""
    length = model.error_is_length(frames)
    return np.where(length, rng.normal(0.0, mm, length.size), rng.normal(0.0, rad, length.size))


def markers_of(rng, model, N):
    """Each row's marker index on a chain with markers, else None."""
    return rng.integers(0, len(model.marker_names), N) if model.marker_names else None


# --------------------------------------------------------------------------- 1. SO(3)'s right Jacobian


def fd_right_jacobian(r, h):
    """Central differences of ``dr -> Log(Exp(r)ᵀ Exp(r + dr))``, whose derivative at 0 is ``J_r(r)``."""
    R = matrix_from_rotvec(r)
    out = np.empty((3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        out[:, j] = (rotvec_from_matrix(R.T @ matrix_from_rotvec(r + e))
                     - rotvec_from_matrix(R.T @ matrix_from_rotvec(r - e))) / (2 * h)
    return out


@pytest.mark.parametrize("angle", [0.0, 1e-4, 1e-2, 1.0, 3.0])
def test_right_jacobian_is_the_derivative_of_exp(angle):
    """``Exp(r + dr) = Exp(r) Exp(J_r(r) dr)`` to first order, at angles from 0 through the series branch
    (1e-4 < SERIES_ANGLE_RAD) to near π.

    Tolerance 1e-9: step h = 1e-5; truncation h²/6 |∂³| ~ 1e-11 (the derivatives of J_r are O(1)); rounding:
    the rotation vectors of near-identity products are a few ulp (~1e-15) off, over 2h ~ 1e-10. Observed
    ~1e-11 at worst (θ = 3)."""
    rng = np.random.default_rng(int(angle * 1000) + 1)
    axis = rng.normal(size=3)
    r = angle * axis / np.linalg.norm(axis)
    J = right_jacobian(r)
    np.testing.assert_allclose(J, fd_right_jacobian(r, 1e-5), rtol=0, atol=1e-9)
    if angle > 0.5:  # not the identity: the test would see a transposed or mis-signed formula
        assert np.abs(J - np.eye(3)).max() > 0.1
        assert np.abs(J - J.T).max() > 0.1
    # J_r(r)⁻¹ J_r(r) = I: the two closed forms (or series) are inverses; products of O(1) 3x3 matrices
    # (at θ = 3 |J_r⁻¹| ~ 2), so rounding ~ few eps; 1e-13
    np.testing.assert_allclose(right_jacobian_inverse(r) @ J, np.eye(3), rtol=0, atol=1e-13)
    np.testing.assert_allclose(J @ right_jacobian_inverse(r), np.eye(3), rtol=0, atol=1e-13)


def test_right_jacobians_are_batched():
    """``(..., 3) -> (..., 3, 3)``, each entry that of its own rotation vector (bitwise: the same arithmetic)."""
    rng = np.random.default_rng(5)
    r = rng.normal(size=(4, 2, 3)) * np.array([0.0, 1e-4, 0.5, 2.0])[:, None, None]
    for fn in (right_jacobian, right_jacobian_inverse):
        batched = fn(r)
        assert batched.shape == (4, 2, 3, 3)
        for i in range(4):
            for j in range(2):
                np.testing.assert_array_equal(batched[i, j], fn(r[i, j]))
    with pytest.raises(ValueError):
        right_jacobian(np.zeros(4))


def test_right_jacobians_are_continuous_across_the_series_switch():
    """Just below SERIES_ANGLE_RAD (series) and just above (closed form), 2e-15 rad apart.

    The true change is |dJ/dθ| 2e-15 ~ 1e-15. The series' truncation (θ⁶ terms) is ~1e-23. The closed form's
    rounding at 1e-3 rad dominates: 1 - cos θ ≈ 5e-7 carries cos θ's half-ulp 1.1e-16, 2e-10 relative in
    (1 - cos θ)/θ², times |[r]×| = 1e-3: ~2e-13 in J_r; (θ - sin θ)/θ³ and J_r⁻¹'s coefficient (1e6 - 1e6)
    err by ~2e-10 times |[r]×²| = 1e-6: ~1e-16. Tolerance 1e-12; observed ~7e-15."""
    rng = np.random.default_rng(7)
    for _ in range(5):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        below, above = SERIES_ANGLE_RAD * (1 - 1e-12) * axis, SERIES_ANGLE_RAD * (1 + 1e-12) * axis
        for fn in (right_jacobian, right_jacobian_inverse):
            np.testing.assert_allclose(fn(below), fn(above), rtol=0, atol=1e-12)


# ------------------------------------------------------------------------------------- 2. the errors' chart


@pytest.mark.parametrize("kind", list(MODELS))
def test_error_chart_makes_the_identification_jacobian_the_derivative_at_any_errors(kind):
    """``with_errors(δ0).identification_jacobian(q) @ error_chart(δ0)`` is ``∂ pose / ∂δ`` at ``δ0`` (random
    δ0: 0.05 mm, 0.15 rad), frames included, against central differences of
    ``pose_error(with_errors(δ0 + h e_j).fk(q), with_errors(δ0 - h e_j).fk(q)) / 2h`` (markers: the position rows
    of ``marker_positions``).

    Step h = 1e-6. Position rows: the poses are up to ~2 m from the origin (base 1.5 m away), each position a
    few ulp(2000 mm) ~ 1e-12 mm off, over 2h: ~5e-7 mm per unit; truncation h²/6 |∂³p| (|∂³p| ≲ reach, ~2e3
    mm/rad³) ~ 3e-10. Tolerance 1e-5 mm per mm or rad (observed < 1e-6). Rotation rows: O(1) entries a few
    ulp off, over 2h: ~5e-10; tolerance 1e-8 (observed ~3e-10). Without the chart the same comparison is off
    by ~100 mm/rad, so the tolerances resolve the chart by seven orders of magnitude."""
    rng = np.random.default_rng(sorted(MODELS).index(kind) + 20)
    model = MODELS[kind]()
    N, h = 12, 1e-6
    q = draw_q(rng, model, N)
    marker = markers_of(rng, model, N)
    d0 = draw_errors(rng, model)
    current = model.with_errors(d0)
    G = (current.identification_jacobian(q, frames=True) if marker is None
         else current.identification_jacobian(q, frames=True, marker=marker))
    C = model.error_chart(d0, frames=True)
    p = d0.size
    assert C.shape == (p, p) and G.shape == (N, 6, p)
    fd = np.empty((N, 6, p))
    for j in range(p):
        step = np.zeros(p)
        step[j] = h
        plus, minus = model.with_errors(d0 + step), model.with_errors(d0 - step)
        fd[:, :, j] = pose_error(plus.fk(q), minus.fk(q)) / (2 * h)
        if marker is not None:
            fd[:, :3, j] = (plus.marker_positions(q, marker) - minus.marker_positions(q, marker)) / (2 * h)
    GC = G @ C
    np.testing.assert_allclose(GC[:, :3], fd[:, :3], rtol=0, atol=1e-5)
    np.testing.assert_allclose(GC[:, 3:], fd[:, 3:], rtol=0, atol=1e-8)
    assert np.abs(G - fd).max() > 1.0  # the chart matters at these errors
    # the kinematic offsets, D-H errors and markers add: their block of the chart is the identity
    if kind == "dh":
        np.testing.assert_array_equal(C[: model.n_kinematic, : model.n_kinematic], np.eye(model.n_kinematic))
    else:
        offsets = model.offset_index()
        np.testing.assert_array_equal(C[offsets], np.eye(p)[offsets])
        if marker is not None:
            np.testing.assert_array_equal(C[model.n_kinematic + 6:], np.eye(p)[model.n_kinematic + 6:])
    # without frames the chart covers the kinematic errors alone
    assert model.error_chart(d0[: model.n_kinematic]).shape == (model.n_kinematic,) * 2
    with pytest.raises(ValueError):
        model.error_chart(d0[:-1], frames=True)


# ------------------------------------------------------------------ 3. residual_jacobian against CasADi's AD

#: Rotation angles (rad) of the measured poses' offsets from the model at δ0: zero (identical poses), the
#: inverse right Jacobian's series branch (< SERIES_ANGLE_RAD), the symbolic pose error's series (u < 1e-2)
#: and closed form, up to 2 rad where J_r⁻¹ is far from the identity.
RESIDUAL_ANGLES = (0.0, 1e-4, 1e-2, 0.3, 1.0, 2.0)


def casadi_residuals(model, q, T, d0, position_only, marker):
    """``(e (N, m), ∂e/∂dk (N, m, p))`` of the graph engine's residual by CasADi's AD, at ``dk = d0``."""
    frames = True
    K = len(model.marker_names)
    qs, Ts, dks = ca.SX.sym("q", model.n), ca.SX.sym("T", 4, 4), ca.SX.sym("dk", d0.size)
    sel = ca.SX.sym("sel", K)
    out = model.casadi_fk(frames)(qs, dks)
    Tm, Pm = out if isinstance(out, tuple) else (out, None)
    if position_only:
        e = Ts[:3, 3] - (ca.mtimes(Pm, sel) if K else Tm[:3, 3])
    else:
        e = symbolic.pose_error(Ts, Tm)
    F = ca.Function("residual", [qs, Ts, dks, sel], [e, ca.jacobian(e, dks)])
    E, J = [], []
    for row in range(q.shape[0]):
        onehot = np.zeros(K)
        if K:
            onehot[marker[row]] = 1.0
        a, b = F(q[row], np.nan_to_num(T[row]), d0, onehot)
        E.append(np.asarray(a).ravel())
        J.append(np.asarray(b))
    return np.array(E), np.array(J)


@pytest.mark.parametrize("kind, position_only", [("dh", False), ("dh", True), ("chain", False),
                                                  ("chain", True), ("chain-markers", True)])
def test_residual_jacobian_is_casadis_derivative(kind, position_only):
    """``residual_jacobian(model.with_errors(δ0), ...)[1] @ model.error_chart(δ0)`` equals CasADi's
    ``jacobian(pose_error(T_measured, casadi_fk(q, dk)), dk)`` at ``dk = δ0`` (and the position part alone for
    position-only rows); ``e`` equals numpy's ``pose_error`` exactly and CasADi's residual to rounding.

    Both derivatives are exact, so only rounding separates them: position rows are sums of products of
    ~1000 mm terms, a few ulp(1000) ~ 1e-12 mm per unit off; tolerance 1e-9. Rotation rows are O(1);
    the symbolic θ/sin θ series (u < 1e-2) truncates at 1e-12 relative; tolerance 1e-10 (observed ~1e-14)."""
    rng = np.random.default_rng(30 + sorted(MODELS).index(kind) + 10 * position_only)
    model = MODELS[kind]()
    N = 4 * len(RESIDUAL_ANGLES)
    q = draw_q(rng, model, N)
    marker = markers_of(rng, model, N)
    d0 = draw_errors(rng, model)
    current = model.with_errors(d0)
    T = current.fk(q)
    for row in range(N):  # measured = model at δ0, offset by a rigid motion of a chosen angle
        axis = rng.normal(size=3)
        angle = RESIDUAL_ANGLES[row % len(RESIDUAL_ANGLES)]
        offset = rng.normal(0.0, 2.0, 3) if angle > 0 else np.zeros(3)
        T[row] = T[row] @ perturbation(np.r_[offset, angle * axis / np.linalg.norm(axis)])
    if marker is not None:
        T[:, :3, 3] = current.marker_positions(q, marker) + rng.normal(0.0, 2.0, (N, 3))
    if position_only:
        T[:, :3, :3] = np.nan
    e, J = residual_jacobian(current, q, T, frames=True, marker=marker, position_only=position_only)
    m = 3 if position_only else 6
    assert e.shape == (N, m) and J.shape == (N, m, d0.size)
    e_ad, J_ad = casadi_residuals(model, q, T, d0, position_only, marker)
    J_delta = J @ model.error_chart(d0, frames=True)
    np.testing.assert_allclose(J_delta[:, :3], J_ad[:, :3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(e[:, :3], e_ad[:, :3], rtol=0, atol=1e-9)
    if marker is None:
        np.testing.assert_array_equal(e[:, :3], T[:, :3, 3] - current.fk(q)[:, :3, 3])
    else:
        np.testing.assert_array_equal(e, T[:, :3, 3] - current.marker_positions(q, marker))
    if not position_only:
        angles = np.linalg.norm(e[:, 3:], axis=1)
        assert angles.max() < 3.0 and angles.min() == 0.0  # below π (J_r⁻¹'s domain), and exact rows
        np.testing.assert_array_equal(e, pose_error(T, current.fk(q)))
        np.testing.assert_allclose(J_delta[:, 3:], J_ad[:, 3:], rtol=0, atol=1e-10)
        np.testing.assert_allclose(e[:, 3:], e_ad[:, 3:], rtol=0, atol=1e-10)
        # the inverse right Jacobian matters: -G alone is off by O(1) on the rows far from the model
        G = current.identification_jacobian(q, frames=True)
        assert np.abs(-G[:, 3:] @ model.error_chart(d0, True) - J_ad[:, 3:]).max() > 0.1
    e_only, none = residual_jacobian(current, q, T, True, marker, position_only, jacobian=False)
    assert none is None
    np.testing.assert_array_equal(e_only, e)


# ----------------------------------------------------------------- 4. BatchedObjective against the graph engine

NOISE_MM = 2.0  #: the prior's noise in test 4: large, so the prior's share of f and g is visible (> 1e-4)


def prior_shape(model, frames=True):
    """The CLI's default prior shape: 1 mm / 0.2° on the kinematic errors, none (inf) on the frames."""
    names = model.error_names(frames)
    return np.array([np.inf if n.startswith(("dbase_", "dtool_", "dmarker_")) else
                     DEFAULT_PRIOR_MM if n.endswith("_mm") else np.radians(DEFAULT_PRIOR_DEG) for n in names])


def objective_case(kind, seed, N=60):
    """``(model, q, T, w, free, position_only, marker, loss_scale_mm)``: simulated rows of a truth 0.2 mm /
    0.5 mrad away (weighted residuals ~0.3-1.5 mm at the model); the loss scale is their median there, so
    robust rows lie on both sides of it.

    ``"dh-cmm"`` full poses, ``"dh-tracker"`` a tool point's positions, ``"chain-markers"`` three markers' positions;
    ``"chain-cmm"``, ``"chain-tracker"``: the chain without markers, full poses or the tool's positions.
    """
    rng = np.random.default_rng(seed)
    model = {"dh-cmm": puma_dh, "dh-tracker": lambda: puma_dh().with_frames(BASE, TOOL, tool_point=True),
             "chain-cmm": MODELS["chain"], "chain-tracker": MODELS["chain"],
             "chain-markers": MODELS["chain-markers"]}[kind]()
    position_only = kind not in ("dh-cmm", "chain-cmm")
    q = draw_q(rng, model, N)
    marker = markers_of(rng, model, N)
    true = model.with_errors(draw_errors(rng, model, mm=0.2, rad=5e-4))
    T = true.fk(q)
    if marker is not None:
        T[:, :3, 3] = true.marker_positions(q, marker)
    T[:, :3, 3] += rng.normal(0.0, 0.01, (N, 3))
    w = PoseWeights().diagonal()
    allowed = np.ones(len(model.error_names(True)), dtype=bool)
    if position_only:
        T[:, :3, :3] = np.nan
        w[3:] = 0.0
        if marker is None:
            allowed[model.n_kinematic + 9:] = False  # a point's rotation moves nothing (as identify holds it)
    free = select_free(model, q, w, True, allowed, marker).free
    e, _ = residual_jacobian(model, q, T, True, marker, position_only, jacobian=False)
    loss_scale = float(np.median(np.sqrt(np.sum(e**2 * (w[:3] if position_only else w), axis=1))))
    return model, q, T, w, free, position_only, marker, loss_scale


OBJECTIVE_CASES = [(kind, loss) for kind in ("dh-cmm", "dh-tracker", "chain-markers")
                   for loss in ("l2", "huber", "cauchy")]
#: The scaled variables' spread at the test points (1 mm, 1 mrad units): the errors move by up to ~0.1 mm
#: or mrad, so the residuals stay spread about the loss scale while the prior's share of f stays visible.
X_SD = 0.05


@pytest.mark.parametrize("kind, loss", OBJECTIVE_CASES)
def test_batched_objective_equals_the_graph_engine(kind, loss):
    """Value, gradient and Gauss-Newton Hessian of :class:`BatchedObjective` (and of :class:`_BatchedProblem`
    through its CasADi callbacks, as IPOPT calls them) equal :class:`_Problem`'s (CasADi's AD of the graph; its
    ``hess_lag``, upper triangle, ``lam_f`` = 1 and 0.5) at random scaled ``x``, with the CLI's prior shape.

    Both evaluate the same sums exactly, in different orders: ~1e-14 relative apart; tolerance 1e-9 relative
    (f to |f|, g and H to their largest entry)."""
    seed = 40 + OBJECTIVE_CASES.index((kind, loss))
    model, q, T, w, free, position_only, marker, loss_scale = objective_case(kind, seed)
    rng = np.random.default_rng(seed + 100)
    M = q.shape[0]
    scale = parameter_scales(model, True)[free]
    sd = prior_shape(model)
    loss_scale = None if loss == "l2" else loss_scale
    args = (model, q, T, w, free, True, position_only, marker)
    graph = _Problem(*args, sd, NOISE_MM, loss, loss_scale, "gauss-newton")
    graph_no_prior = _Problem(*args, None, None, loss, loss_scale, "exact")
    assert graph_no_prior.hess_lag is None
    batched = _BatchedProblem(*args, sd, NOISE_MM, loss, loss_scale)
    prior = _prior_diagonal(free, sd, NOISE_MM, M)
    assert prior.any() and not prior[model.n_kinematic:].any()  # on the kinematic errors, none on the frames
    np.testing.assert_array_equal(batched.scale, scale)
    # the CasADi function IPOPT differentiates: the callback's value and its Jacobian callback
    fg = ca.Function("fg", [batched.x], [batched.f, ca.gradient(batched.f, batched.x)])
    for _ in range(3):
        x = rng.normal(0.0, X_SD, scale.size)
        objective = BatchedObjective(model, q, T, w, free, scale, True, position_only, marker, prior, loss,
                                     loss_scale)
        np.testing.assert_array_equal(objective.delta(x), graph.delta(x))
        f_value = objective.value(x)  # the value alone, before any derivative is cached
        f, g, H = objective.derivatives(x)
        assert objective.evaluations == {"value": 1, "derivatives": 1}
        assert objective.value(x) == f and objective.evaluations["value"] == 1  # from the cache
        f_graph, g_graph = graph.value_gradient(x)
        H_graph = np.asarray(graph.hess_lag(x, [], 1.0, []).full())
        assert f_value == pytest.approx(f_graph, rel=1e-9) and f == pytest.approx(f_graph, rel=1e-9)
        np.testing.assert_allclose(g, g_graph, rtol=0, atol=1e-9 * np.abs(g_graph).max())
        np.testing.assert_array_equal(np.tril(H_graph, -1), 0.0)
        np.testing.assert_allclose(np.triu(H), H_graph, rtol=0, atol=1e-9 * np.abs(H_graph).max())
        np.testing.assert_allclose(H, H.T, rtol=0, atol=1e-12 * np.abs(H).max())
        # the prior is part of what is compared: it moves f and g by far more than the tolerance
        f_bare, g_bare = graph_no_prior.value_gradient(x)
        assert abs(f_graph - f_bare) > 1e-5 * abs(f_graph)
        assert np.abs(g_graph - g_bare).max() > 1e-5 * np.abs(g_graph).max()
        # the batched problem as IPOPT sees it
        f_b, g_b = batched.value_gradient(x)
        assert f_b == pytest.approx(f_graph, rel=1e-9)
        np.testing.assert_allclose(g_b, g_graph, rtol=0, atol=1e-9 * np.abs(g_graph).max())
        f_ca, g_ca = fg(x)
        assert float(f_ca) == pytest.approx(f_graph, rel=1e-9)
        np.testing.assert_allclose(np.asarray(g_ca).ravel(), g_graph, rtol=0, atol=1e-9 * np.abs(g_graph).max())
        for lam in (1.0, 0.5):
            H_cb = np.asarray(ca.DM(batched.hess_lag(x, [], lam, [])).full())
            H_ref = np.asarray(graph.hess_lag(x, [], lam, []).full())
            np.testing.assert_allclose(H_cb, H_ref, rtol=0, atol=1e-9 * np.abs(H_ref).max())
        if loss != "l2":  # the robust rows sit on both sides of the loss scale: both branches are compared
            e, _ = residual_jacobian(model.with_errors(objective.delta(x)), q, T, True, marker, position_only,
                                     jacobian=False)
            s = np.sum(e**2 * (w[:3] if position_only else w), axis=1)
            beyond = np.mean(s > loss_scale**2)
            assert 0.1 < beyond < 0.9, beyond


@pytest.mark.parametrize("kind, loss", [("dh-cmm", "l2"), ("dh-tracker", "cauchy"), ("chain-markers", "l2"),
                                        ("chain-markers", "cauchy")])
def test_batched_gradient_is_the_derivative_of_the_value(kind, loss):
    """The gradient of :meth:`BatchedObjective.derivatives` against central differences of
    :meth:`BatchedObjective.value` (smooth losses: Huber's ρ'' jumps at s = c², where a central difference is
    only O(h) accurate).

    Step h = 1e-4 in the scaled variables (1 mm, 1 mrad): truncation h²/6 |f'''| ~ 1e-9 relative; rounding:
    f is a mean of squares of residuals a few ulp(1000 mm) ~ 1e-13 mm off, ~1e-13 |f|-ish over 2h ~ 1e-9.
    Tolerance 1e-6 of the largest gradient entry (observed ~1e-9)."""
    seed = 70 + ["dh-cmm", "dh-tracker", "chain-markers"].index(kind)
    model, q, T, w, free, position_only, marker, loss_scale = objective_case(kind, seed)
    rng = np.random.default_rng(seed + 100)
    scale = parameter_scales(model, True)[free]
    prior = _prior_diagonal(free, prior_shape(model), NOISE_MM, q.shape[0])
    objective = BatchedObjective(model, q, T, w, free, scale, True, position_only, marker, prior, loss,
                                 None if loss == "l2" else loss_scale)
    h = 1e-4
    for _ in range(2):
        x = rng.normal(0.0, X_SD, scale.size)
        _, g, _ = objective.derivatives(x)
        fd = np.array([(objective.value(x + h * e) - objective.value(x - h * e)) / (2 * h)
                       for e in np.eye(x.size)])
        np.testing.assert_allclose(g, fd, rtol=0, atol=1e-6 * np.abs(g).max())


# ------------------------------------------------------------------- 5. identify: batched engine against graph


def simulated_cmm(N, seed):
    """``invcal simulate --points random:N``: the Puma 560 study robot measured by a CMM (full poses)."""
    return simulate_dataset(seed, SimulationConfig(), CalibrationArea(), f"random:{N}").measurements


def simulated_tracker(N, seed, setup_seed=5):
    """``invcal simulate --instrument tracker --points random:N``: the tracker's set-up from its own stream."""
    config = tracker_setup(np.random.default_rng(np.random.SeedSequence([setup_seed, 7])), SimulationConfig())
    return simulate_dataset(seed, config, CalibrationArea(), f"random:{N}").measurements


def with_outliers(meas, seed, fraction=0.05, size_mm=5.0):
    """The measurements with ``fraction`` of their positions moved ``size_mm`` in random directions."""
    rng = np.random.default_rng(seed)
    T = meas.T.copy()
    bad = np.flatnonzero(rng.random(len(T)) < fraction)
    d = rng.normal(size=(bad.size, 3))
    T[bad, :3, 3] += size_mm * d / np.linalg.norm(d, axis=1, keepdims=True)
    return dataclasses.replace(meas, T=T), bad


@pytest.fixture(scope="module")
def hayati():
    return invcal.puma560().with_hayati()


ENGINE_CASES = {  # (measurements, identify's options, the rows moved as outliers)
    "cmm-prior": lambda model: (simulated_cmm(400, 1), {"prior_sd": prior_shape(model), "estimate_prior": True},
                                None),
    "tracker": lambda model: (simulated_tracker(300, 2), {}, None),
    "huber-outliers": lambda model: huber_case(),
}


def huber_case():
    """A tracker's 300 positions, 5 % of them moved 5 mm, and a Huber loss at its default scale."""
    meas, moved = with_outliers(simulated_tracker(300, 3), 4)
    return meas, {"loss": "huber"}, moved


@pytest.mark.parametrize("case", list(ENGINE_CASES))
def test_batched_and_graph_engines_identify_the_same_errors(hayati, case):
    """``identify(engine="batched")`` and ``identify(engine="graph")`` (Gauss-Newton Hessian, frames) give the
    same identified errors: 1e-6 mm on lengths, 1e-9 rad on angles. Their objectives agree to ~1e-14 relative
    (test 4) and both stop at IPOPT's tol 1e-10 on the scaled gradient, so the minimisers differ by far less
    (observed ≤ 2e-10 mm, 2e-12 rad, the robust case's adaptive rounds included)."""
    meas, options, moved = ENGINE_CASES[case](hayati)
    assert 300 <= len(meas) <= 600
    results = {engine: identify(hayati, meas, frames=True, hessian="gauss-newton", engine=engine, **options)
               for engine in ("batched", "graph")}
    batched, graph = results["batched"], results["graph"]
    for engine, result in results.items():
        assert result.success and result.status == "Solve_Succeeded", (engine, result.status, result.message)
        assert result.extra["engine"] == engine
        assert result.extra["stopping"]["status"] == "Solve_Succeeded"
    assert "evaluations" in batched.extra and "evaluations" not in graph.extra
    np.testing.assert_array_equal(batched.free, graph.free)
    length = hayati.error_is_length(True)
    a = np.r_[batched.delta.ravel(), batched.frame_errors]
    b = np.r_[graph.delta.ravel(), graph.frame_errors]
    assert a.size == length.size
    np.testing.assert_allclose(a[length], b[length], rtol=0, atol=1e-6)
    np.testing.assert_allclose(a[~length], b[~length], rtol=0, atol=1e-9)
    assert batched.objective == pytest.approx(graph.objective, rel=1e-9)
    assert len(batched.extra["rounds"]) == len(graph.extra["rounds"])
    if "prior_sd" in options:
        assert batched.extra["prior_factor"] == pytest.approx(graph.extra["prior_factor"], rel=1e-6)
        assert batched.extra["noise_mm"] == pytest.approx(graph.extra["noise_mm"], rel=1e-6)
    if case == "huber-outliers":
        assert batched.extra["outliers"] == graph.extra["outliers"]
        assert len(moved) >= 5 and set(moved.tolist()) <= set(batched.extra["outliers"])  # every moved row found
        assert batched.extra["loss_scale_mm"] == pytest.approx(graph.extra["loss_scale_mm"], rel=1e-6)


# --------------------------------------------------- 6. more data never turns success into failure; chunks


@pytest.fixture(scope="module")
def cli_options():
    """``invcal identify puma560 M.csv --out O``'s arguments: the CLI's own defaults, one place."""
    args = build_parser().parse_args(["identify", "puma560", "measurements.csv", "--out", "out"])

    def options(model, meas):
        out = identify_options(args, model, meas, not args.no_frames)
        assert out["hessian"] == "gauss-newton" and out["estimate_prior"] and out["prior_sd"] is not None
        return PoseWeights(args.balance), out

    return options


def assert_converged(result):
    """Success is IPOPT's Solve_Succeeded, reached by its convergence test with the dual infeasibility within tol."""
    stopping = result.extra["stopping"]
    assert result.success, (result.status, result.message, stopping)
    assert result.status == "Solve_Succeeded" and stopping["status"] == "Solve_Succeeded"
    assert stopping["test"].startswith("IPOPT's convergence test")
    assert stopping["dual_infeasibility"] is not None and stopping["dual_infeasibility"] <= stopping["tol"]
    assert stopping["tol"] == 1e-10


@pytest.mark.parametrize("N", [120, 2000, 6000])
def test_more_data_never_turns_success_into_failure(hayati, cli_options, N):
    """The CLI's defaults (batched engine through ``engine="auto"``, Gauss-Newton Hessian, the prior's shape with
    its scale estimated) on the simulator's noisy CMM poses: success at every size, stopped by the convergence
    test, not by an iteration limit or IPOPT's "acceptable level"."""
    meas = simulated_cmm(N, 0)
    weights, options = cli_options(hayati, meas)
    result = identify(hayati, meas, weights, **options)
    assert result.extra["engine"] == "batched"
    assert_converged(result)
    assert result.extra["evaluations"]["derivatives"] >= 1
    # the estimated noise per coordinate: ~0.13 mm, the simulator's unmodelled compliance and transmission errors
    assert 0.05 < result.extra["noise_mm"] < 0.5


def test_chunked_rows_give_the_unchunked_result(hayati, cli_options, monkeypatch):
    """With CHUNK = 7 the 120 rows are reduced in 18 chunks, not one: the sums differ only in rounding
    (~1e-16 relative), IPOPT may take another path through its iterations, but it stops at the same minimiser
    within its tol 1e-10 on the scaled gradient: 1e-9 mm / rad (observed ~4e-14)."""
    meas = simulated_cmm(120, 0)
    weights, options = cli_options(hayati, meas)
    whole = identify(hayati, meas, weights, **options)
    monkeypatch.setattr(least_squares, "CHUNK", 7)
    chunked = identify(hayati, meas, weights, **options)
    assert_converged(whole)
    assert_converged(chunked)
    np.testing.assert_allclose(chunked.delta, whole.delta, rtol=0, atol=1e-9)
    np.testing.assert_allclose(chunked.frame_errors, whole.frame_errors, rtol=0, atol=1e-9)


def test_chunks_cover_every_row_once(monkeypatch):
    """The value of an objective is the same whatever the chunk size (one row, a prime, more than the rows):
    the chunks cover each row exactly once. Rounding of a 60-term sum in another order: 1e-12 relative."""
    model, q, T, w, free, position_only, marker, _ = objective_case("chain-markers", 90)
    scale = parameter_scales(model, True)[free]
    x = np.random.default_rng(91).normal(0.0, 0.2, scale.size)
    reference = BatchedObjective(model, q, T, w, free, scale, True, position_only, marker).derivatives(x)
    for chunk in (1, 7, 59, 60, 1000):
        monkeypatch.setattr(least_squares, "CHUNK", chunk)
        objective = BatchedObjective(model, q, T, w, free, scale, True, position_only, marker)
        assert len(objective._chunks()) == -(-q.shape[0] // chunk)
        f, g, H = objective.derivatives(x)
        assert f == pytest.approx(reference[0], rel=1e-12)
        np.testing.assert_allclose(g, reference[1], rtol=0, atol=1e-12 * np.abs(reference[1]).max())
        np.testing.assert_allclose(H, reference[2], rtol=0, atol=1e-12 * np.abs(reference[2]).max())


def test_evaluation_memory_does_not_grow_with_the_rows(hayati, monkeypatch):
    """The temporaries of an evaluation are one chunk's, whatever the number of rows: the peak memory
    ``tracemalloc`` sees during ``derivatives`` (numpy reports its buffers to it) at 4 x 1000 rows is within
    1.3 times that at 1 x 1000 rows (the same chunk of 1000; the margin covers the (M,) loss arrays, a few
    KB per thousand rows, and allocator slack). Temporaries over all rows at once would be 4 times larger."""
    import tracemalloc

    monkeypatch.setattr(least_squares, "CHUNK", 1000)
    meas = simulated_cmm(4000, 31)
    start = hayati.with_frames(np.eye(4), np.eye(4))
    w = PoseWeights(500.0).diagonal()
    free = select_free(start, meas.q[:500], w, True).free
    scale = parameter_scales(start, True)[free]
    x = np.random.default_rng(32).normal(0.0, 0.1, scale.size)
    peaks = []
    for M in (1000, 4000):
        objective = BatchedObjective(start, meas.q[:M], meas.T[:M], w, free, scale, True)
        tracemalloc.start()
        try:
            objective.derivatives(x)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        peaks.append(peak)
    assert peaks[1] <= 1.3 * peaks[0], peaks


def test_the_factor_gives_the_full_stacks_analysis(hayati):
    """``analyse`` on the QR factor (``measured_factor``) against ``analyse`` on the whole weighted stack, for
    full poses and tracker positions, with more rows than parameters and with fewer (10 positions, 30 rows
    for 33 parameters): the same rank, held set and number of null-space combinations, and singular values
    within 1e-10 of the largest (QR and SVD are backward stable: rounding 1e-16 relative to the largest
    singular value, amplified by the stack's few thousand rows)."""
    from invcal.identify import identifiability as ident

    tracker = simulated_tracker(300, 41)
    for meas, count in ((simulated_cmm(300, 40), 300), (tracker, 300), (tracker, 10)):
        start = hayati.with_frames(np.eye(4), np.eye(4), tool_point=not meas.orientation)
        w = PoseWeights(500.0).diagonal()
        if not meas.orientation:
            w[3:] = 0.0
        q = meas.q[:count]
        names = start.error_names(True)
        full = ident.weighted_stack(start, q, w, True)
        moves = np.linalg.norm(full, axis=0) > 0
        keep = ident.structural_free(start, w, True, moves)[1][moves]
        R = ident.measured_factor(start, q, w, True)
        assert R.shape == (len(names), len(names))
        picked = [n for n, m in zip(names, moves) if m]
        a = ident.analyse(full[:, moves], picked, count, keep=keep)
        b = ident.analyse(R[:, moves], picked, count, keep=keep)
        assert (a.rank, len(a.null_space)) == (b.rank, len(b.null_space))
        np.testing.assert_array_equal(a.reduced, b.reduced)
        np.testing.assert_allclose(b.singular_values, a.singular_values, rtol=0, atol=1e-10 * a.singular_values[0])


def test_an_error_inside_an_evaluation_is_raised_not_a_bad_point(hayati, cli_options, monkeypatch):
    """IPOPT takes an exception in an evaluation for a point where the objective cannot be evaluated and
    shortens its step, which can still end in ``Solve_Succeeded``; the batched engine records the exception
    and ``identify`` raises it after the solve (here: a failure at the 4th value evaluation, a trial point)."""
    meas = simulated_cmm(300, 51)
    calls = {"n": 0}
    plain = BatchedObjective._value_at

    def failing(self, x):
        calls["n"] += 1
        if calls["n"] == 4:
            raise RuntimeError("evaluation failed on purpose")
        return plain(self, x)

    monkeypatch.setattr(BatchedObjective, "_value_at", failing)
    weights, options = cli_options(hayati, meas)
    with pytest.raises(RuntimeError, match="on purpose"):
        identify(hayati, meas, weights, **options)
    assert calls["n"] >= 4


def fail_at_the_third_value(monkeypatch, exception):
    """``BatchedObjective``'s third value evaluation raises ``exception``; returns the count of evaluations."""
    plain = BatchedObjective._value_at
    calls = {"n": 0}

    def failing(self, x):
        calls["n"] += 1
        if calls["n"] == 3:
            raise exception("on purpose")
        return plain(self, x)

    monkeypatch.setattr(BatchedObjective, "_value_at", failing)
    return calls


def identify_in_a_thread(hayati, meas, weights, options, timeout=None):
    """``identify`` run off the main thread: ``{"result" or "raised", "alive"}`` (``alive``: still running after
    ``timeout`` s; a daemon thread, so a hang fails the test instead of the run)."""
    import threading

    seen = {}

    def run():
        try:
            seen["result"] = identify(hayati, meas, weights, **options)
        except BaseException as exc:
            seen["raised"] = exc

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(timeout)
    seen["alive"] = worker.is_alive()
    return seen


def test_a_ctrl_c_inside_an_evaluation_off_the_main_thread_is_raised(hayati, cli_options, monkeypatch):
    """Off the main thread no signal watch runs, and CasADi turns an exception in a callback into a failed
    solve; the batched engine raises the recorded KeyboardInterrupt instead (a worker's interrupt is not a
    solver failure)."""
    meas = simulated_cmm(200, 52)
    fail_at_the_third_value(monkeypatch, KeyboardInterrupt)
    weights, options = cli_options(hayati, meas)
    seen = identify_in_a_thread(hayati, meas, weights, options)
    assert isinstance(seen.get("raised"), KeyboardInterrupt), seen


def test_after_a_failure_every_evaluation_fails_and_the_first_is_kept():
    model, q, T, w, free, position_only = compiled_case("dh-tracker", 4, N=30)
    objective = BatchedObjective(model, q, T, w, free, parameter_scales(model, True)[free], True, position_only)
    x = np.zeros(int(free.sum()))
    objective.value(x)
    first = KeyboardInterrupt()
    objective.fail(first)
    objective.fail(RuntimeError("a second one"))
    assert objective.failure is first
    for evaluate in (objective.value, objective.derivatives):
        with pytest.raises(RuntimeError, match="an earlier evaluation raised KeyboardInterrupt"):
            evaluate(x + 1.0)  # a new point: not the cached value


@pytest.mark.parametrize("raised", [KeyboardInterrupt, RuntimeError])
def test_a_failed_evaluation_stops_a_solve_that_would_never_end(hayati, cli_options, monkeypatch, raised):
    """IPOPT with tolerances it can never meet (as the CLI's Ctrl-C test): an exception raised inside a value
    evaluation at a trial point is raised by ``identify`` soon after, not after IPOPT's ten million iterations
    (IPOPT stops at it here; and every later evaluation would fail too, :meth:`BatchedObjective.fail`)."""
    meas = simulated_cmm(200, 53)
    calls = fail_at_the_third_value(monkeypatch, raised)
    real = ca.nlpsol

    def never_converging(name, plugin, nlp, opts):
        opts = dict(opts, **{"ipopt.tol": 1e-300, "ipopt.acceptable_iter": 0, "ipopt.max_iter": 10**7,
                             "ipopt.tiny_step_tol": 0.0, "ipopt.tiny_step_y_tol": 0.0})
        return real(name, plugin, nlp, opts)

    monkeypatch.setattr(ca, "nlpsol", never_converging)
    weights, options = cli_options(hayati, meas)
    seen = identify_in_a_thread(hayati, meas, weights, options, timeout=60)
    assert not seen["alive"], "the solve went on after the failed evaluation"
    assert isinstance(seen.get("raised"), raised), seen
    assert calls["n"] == 3  # the failing evaluation was the last the objective computed


@pytest.mark.parametrize("method", ["ipopt", "bfgs"])
def test_identify_command_records_what_stopped_the_solve(tmp_path, method):
    """``invcal identify`` (batched engine by default) writes the stopping test in summary.json and report.md,
    for IPOPT and for BFGS (whose record once lacked the key the summary reads)."""
    import json

    from invcal.cli import main

    data = tmp_path / "m.csv"
    assert main(["simulate", "--points", "random:150", "--seed", "3", "--out", str(data)]) == 0
    out = tmp_path / "out"
    assert main(["identify", "puma560", str(data), "--out", str(out), "--method", method]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] and summary["engine"] == "batched"
    assert summary["stopping"]["dual_infeasibility"] <= summary["stopping"]["tol"] or method == "bfgs"
    assert summary["stopping"]["test"].startswith("IPOPT's convergence test" if method == "ipopt" else "BFGS")
    assert "- stopped by: " in (out / "report.md").read_text()


# ------------------------------------------------------------------------------- 7. failure is not success


@pytest.mark.parametrize("engine", ["batched", "graph"])
def test_a_solve_that_does_not_converge_is_not_success(hayati, cli_options, engine):
    """One IPOPT iteration cannot reach tol 1e-10 from the registration: success False, and the stopping
    record says IPOPT stopped without converging (its status, the iterations, a dual infeasibility above tol)."""
    meas = simulated_cmm(120, 0)
    weights, options = cli_options(hayati, meas)
    result = identify(hayati, meas, weights, **dict(options, max_iter=1), engine=engine)
    stopping = result.extra["stopping"]
    assert result.success is False
    assert result.status == "Maximum_Iterations_Exceeded" == stopping["status"]
    assert stopping["test"] == "IPOPT stopped without converging: Maximum_Iterations_Exceeded"
    assert stopping["iterations"] == 1
    assert stopping["dual_infeasibility"] > stopping["tol"]
    assert result.extra["warnings"] == []


def test_acceptable_level_is_not_convergence():
    """IPOPT's "Solved_To_Acceptable_Level" is reported as a stop without converging, like any status but
    Solve_Succeeded."""
    stats = {"return_status": "Solved_To_Acceptable_Level", "iter_count": 17,
             "iterations": {"inf_du": [1.0, 3e-7], "inf_pr": [0.0, 0.0], "obj": [2.0, 1.0]}}
    stopping = _stopping(stats, 1e-10)
    assert stopping["test"] == "IPOPT stopped without converging: Solved_To_Acceptable_Level"
    assert stopping["status"] == "Solved_To_Acceptable_Level" and stopping["iterations"] == 17
    assert stopping["dual_infeasibility"] == 3e-7 and stopping["tol"] == 1e-10
    converged = _stopping(dict(stats, return_status="Solve_Succeeded"), 1e-10)
    assert converged["test"].startswith("IPOPT's convergence test")


# ------------------------------------------------------------------- 8. the rows by compiled C against numpy

needs_compiler = pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler ($CC or cc)")


@pytest.fixture
def compilation_on(monkeypatch):
    """Compilation on in the test, whatever the caller's ``INVCAL_COMPILE`` (CI reruns with it off)."""
    monkeypatch.delenv(compiled.SWITCH, raising=False)


COMPILED_CASES = ["dh-cmm", "dh-tracker", "chain-cmm", "chain-tracker"]


def compiled_case(kind, seed, N=300):
    """``(model, q, T, w, free, position_only)`` of :func:`objective_case` (no markers: the compiled rows'
    domain)."""
    model, q, T, w, free, position_only, marker, _ = objective_case(kind, seed, N)
    assert marker is None
    return model, q, T, w, free, position_only


@needs_compiler
@pytest.mark.parametrize("kind", ["dh-cmm", "dh-tracker"])
def test_compiled_rows_without_frame_errors_give_the_numpy_rows_objective(kind, compilation_on):
    """As the test above with ``frames=False``: the D-H errors alone, the base and tool fixed (a tool point for
    the tracker); the compiled rows still take them as inputs. Tolerance 1e-9 relative, as above."""
    model, q, T, w, _, position_only = compiled_case(kind, 90, N=200)
    allowed = np.ones(len(model.error_names(False)), dtype=bool)
    free = select_free(model, q, w, False, allowed).free
    scale = parameter_scales(model, False)[free]
    numpy_rows, compiled_rows = (BatchedObjective(model, q, T, w, free, scale, False, position_only, compiled=c)
                                 for c in (False, True))
    assert compiled_rows.compiled and not numpy_rows.compiled
    x = np.random.default_rng(3).normal(0.0, X_SD, scale.size)
    f, g, H = numpy_rows.derivatives(x)
    fc, gc, Hc = compiled_rows.derivatives(x)
    assert fc == pytest.approx(f, rel=1e-9)
    np.testing.assert_allclose(gc, g, rtol=0, atol=1e-9 * np.abs(g).max())
    np.testing.assert_allclose(Hc, H, rtol=0, atol=1e-9 * np.abs(H).max())


@needs_compiler
@pytest.mark.parametrize("kind", COMPILED_CASES)
@pytest.mark.parametrize("loss", ["l2", "cauchy"])
def test_compiled_rows_give_the_numpy_rows_objective(kind, loss, compilation_on):
    """:class:`BatchedObjective` with ``compiled=True`` (CasADi's derivative of the residual, compiled) and
    ``compiled=False`` (numpy: identification Jacobian and chart): value, gradient and Gauss-Newton Hessian at
    random ``x``. The same sums of the same exact quantities in different orders: ~1e-14 relative apart
    (observed ≤ 1.3e-13); tolerance 1e-9 relative, as test 4."""
    model, q, T, w, free, position_only = compiled_case(kind, 70 + COMPILED_CASES.index(kind))
    scale = parameter_scales(model, True)[free]
    prior = _prior_diagonal(free, prior_shape(model), NOISE_MM, q.shape[0])
    loss_scale = None if loss == "l2" else 1.0
    numpy_rows, compiled_rows = (BatchedObjective(model, q, T, w, free, scale, True, position_only, None, prior,
                                                  loss, loss_scale, compiled=c) for c in (False, True))
    assert not numpy_rows.compiled and compiled_rows.compiled
    rng = np.random.default_rng(7)
    for _ in range(2):
        x = rng.normal(0.0, X_SD, scale.size)
        f, g, H = numpy_rows.derivatives(x)
        fc, gc, Hc = compiled_rows.derivatives(x)
        assert fc == pytest.approx(f, rel=1e-9)
        np.testing.assert_allclose(gc, g, rtol=0, atol=1e-9 * np.abs(g).max())
        np.testing.assert_allclose(Hc, H, rtol=0, atol=1e-9 * np.abs(H).max())
        x2 = x + 0.01
        assert compiled_rows.value(x2) == pytest.approx(numpy_rows.value(x2), rel=1e-9)


def test_compiled_rows_only_when_asked_and_never_with_markers_or_compilation_off(monkeypatch, compilation_on):
    """numpy by default; compiled C with ``compiled=True`` (where a compiler is), but numpy with markers (the
    compiled rows have none) and with ``INVCAL_COMPILE=0``."""
    model, q, T, w, free, position_only = compiled_case("dh-tracker", 3, N=40)
    scale = parameter_scales(model, True)[free]
    args = (model, q, T, w, free, scale, True, position_only)
    assert not BatchedObjective(*args).compiled
    assert BatchedObjective(*args, compiled=True).compiled == (compiled.compiler() is not None)
    monkeypatch.setenv(compiled.SWITCH, "0")
    assert not BatchedObjective(*args, compiled=True).compiled
    monkeypatch.delenv(compiled.SWITCH)
    chain, qm, Tm, wm, freem, po, marker, _ = objective_case("chain-markers", 5, 40)
    scalem = parameter_scales(chain, True)[freem]
    assert not BatchedObjective(chain, qm, Tm, wm, freem, scalem, True, po, marker, compiled=True).compiled
    hayati = invcal.puma560().with_hayati()
    with pytest.raises(IdentificationInputError, match="compiled_rows"):
        identify(hayati, simulated_cmm(40, 1), frames=True, engine="graph", compiled_rows=True)


@needs_compiler
@pytest.mark.parametrize("case", ["cmm-prior", "huber-outliers"])
def test_identify_with_compiled_rows_gives_the_numpy_rows_errors(hayati, case, compilation_on):
    """``identify`` with the rows by compiled C (``compiled_rows=True``) and by numpy: the same identified errors
    to 1e-6 mm / 1e-9 rad, as the engines of test 5 (observed ≤ 9e-11 mm, 2e-13 rad), and the result says which
    rows it used."""
    meas, options, _ = ENGINE_CASES[case](hayati)
    numpy_result = identify(hayati, meas, frames=True, hessian="gauss-newton", **options)
    compiled_result = identify(hayati, meas, frames=True, hessian="gauss-newton", compiled_rows=True, **options)
    assert numpy_result.extra["rows"] == "numpy" and compiled_result.extra["rows"] == "compiled C"
    bfgs = identify(hayati, meas, frames=True, hessian="gauss-newton", method="bfgs", compiled_rows=True, **options)
    assert bfgs.extra["rows"] == "compiled C"  # the BFGS path records it too
    for result in (numpy_result, compiled_result):
        assert result.success and result.status == "Solve_Succeeded"
    np.testing.assert_array_equal(compiled_result.free, numpy_result.free)
    length = hayati.error_is_length(True)
    a = np.r_[compiled_result.delta.ravel(), compiled_result.frame_errors]
    b = np.r_[numpy_result.delta.ravel(), numpy_result.frame_errors]
    np.testing.assert_allclose(a[length], b[length], rtol=0, atol=1e-6)
    np.testing.assert_allclose(a[~length], b[~length], rtol=0, atol=1e-9)


@needs_compiler
@pytest.mark.parametrize("gap", [1e-6, 1e-4, 3e-3])
def test_compiled_rows_near_a_half_turn_are_the_numpy_rows(compilation_on, gap):
    """A row whose measured orientation is a turn of π - ``gap`` from the model's: the symbolic rotation vector
    clamps ``1 - cos θ`` below 2 - 1e-9 (π - 4.5e-5) and loses digits nearer than ~1e-3 rad, so rows within
    :data:`least_squares.NEAR_PI_RAD` of π are handed to numpy; the objective with the row equals the numpy
    path's (1e-9 relative, as above) and has its size."""
    model, q, T, w, free, position_only = compiled_case("dh-cmm", 81, N=50)
    T = T.copy()
    axis = np.array([0.48, -0.6, 0.64])
    T[7, :3, :3] = matrix_from_rotvec((np.pi - gap) * axis) @ model.fk(q[7])[:3, :3]
    scale = parameter_scales(model, True)[free]
    numpy_rows, compiled_rows = (BatchedObjective(model, q, T, w, free, scale, True, compiled=c)
                                 for c in (False, True))
    assert compiled_rows.compiled
    # the branch is taken: the compiled function flags the row and its own rotation error there is wrong
    f = rows_function(model, True, False, jacobian=False)
    e, u = (np.asarray(v).ravel() for v in f(q[7], T[7].ravel(), np.zeros(len(free)), model.base.ravel(),
                                             model.tool.ravel()))
    assert u[0] > least_squares.NEAR_PI_U
    if gap < 4.5e-5:  # inside the clamp: the compiled rotation error itself is wrong
        assert abs(np.linalg.norm(e[3:]) - (np.pi - gap)) > 1e-3
    for x in (np.zeros(scale.size), np.full(scale.size, 1e-6)):
        f_np, g_np, H_np = numpy_rows.derivatives(x)
        f_c, g_c, H_c = compiled_rows.derivatives(x)
        assert f_np > 0.5 * w[3] * (np.pi - 2 * gap) ** 2 / q.shape[0]  # the half turn's row dominates f
        assert f_c == pytest.approx(f_np, rel=1e-9)
        np.testing.assert_allclose(g_c, g_np, rtol=0, atol=1e-9 * np.abs(g_np).max())
        np.testing.assert_allclose(H_c, H_np, rtol=0, atol=1e-9 * np.abs(H_np).max())
        assert compiled_rows.value(x + 1e-7) == pytest.approx(numpy_rows.value(x + 1e-7), rel=1e-9)


def test_the_compiled_rows_are_the_robots_whatever_its_registration():
    """The base and tool are inputs of :func:`rows_function`, not numbers in it: the function (and so its cache
    key) of a robot registered onto one data set is the one of any other registration."""
    model = invcal.puma560().with_hayati()
    keys = set()
    for base, tool in ((np.eye(4), np.eye(4)), (BASE, TOOL), (TOOL, BASE)):
        for kind in ("pose", "position"):
            f = rows_function(model.with_frames(base, tool), True, kind == "position")
            keys.add((kind, compiled.function_key(f)))
    assert len(keys) == 2  # one per kind of row, whatever the frames
    chain_keys = {compiled.function_key(rows_function(MODELS["chain"]().with_frames(b, t), True))
                  for b, t in ((BASE, TOOL), (TOOL, BASE))}
    assert len(chain_keys) == 1
