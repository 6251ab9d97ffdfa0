"""Hopfield network: exact dynamics against an integrator, the closed form and cvxpy."""

import cvxpy as cp
import numpy as np
import pytest

from invcal import puma560, puma560_actual
from invcal.compensate.hopfield import (
    Hopfield,
    hopfield_energy,
    hopfield_integrate,
    hopfield_settle,
    settling_time,
)

# Weights in the units of a pose error: mm for position rows, and the
# orientation rows weighted by L^2 = 500^2 (1 mrad ~ 0.5 mm).
Q = np.array([1.0, 1.0, 1.0, 2.5e5, 2.5e5, 2.5e5])
MU = np.full(6, 1e6)


def instance(rng, conditioning):
    J = rng.normal(size=(6, 6))
    if conditioning == "ill":  # singular values spread over five decades
        U, _, Vt = np.linalg.svd(J)
        J = U @ np.diag(np.logspace(0, -5, 6)) @ Vt
    J = J * np.array([[300.0], [300.0], [300.0], [1.0], [1.0], [1.0]])  # mm/rad and rad/rad rows
    return J, rng.normal(size=6)


def cvxpy_solution(J, dx, Lam):
    x = cp.Variable(J.shape[1])
    energy = 0.5 * cp.sum_squares(cp.multiply(np.sqrt(Q), dx - J @ x)) + \
        0.5 * cp.sum_squares(cp.multiply(np.sqrt(Lam), x))
    problem = cp.Problem(cp.Minimize(energy))
    problem.solve(solver=cp.CLARABEL)
    assert problem.status == cp.OPTIMAL
    return x.value


@pytest.mark.parametrize("conditioning, lam, rel_tol", [
    # well-conditioned: all three agree to rounding; 1e-9 leaves room for the
    # interior-point solver's own tolerance (1e-8 relative by default)
    ("well", 0.0, 1e-8),
    ("well", 1.0, 1e-8),
    # condition number ~2e7: rounding is amplified about that much (2e7 x 1e-16)
    ("ill", 1e-2, 1e-6),
])
def test_stable_state_closed_form_and_cvxpy(conditioning, lam, rel_tol):
    rng = np.random.default_rng(42)
    for _ in range(5):
        J, dx = instance(rng, conditioning)
        Lam = np.full(6, lam)
        closed = np.linalg.solve(J.T @ (Q[:, None] * J) + np.diag(Lam), J.T @ (Q * dx))
        stable = hopfield_settle(J, dx, Q, Lam, MU, np.inf)
        scale = np.abs(closed).max()
        assert np.abs(stable - closed).max() <= rel_tol * scale
        assert np.abs(cvxpy_solution(J, dx, Lam) - closed).max() <= rel_tol * scale


def test_exact_transient_matches_integrator_and_energy_never_increases():
    rng = np.random.default_rng(1)
    J, dx = instance(rng, "well")
    Lam = np.full(6, 0.5)
    mu = np.array([1e6, 2e6, 5e5, 1e6, 3e6, 1e6])  # unequal rates
    t_s = settling_time(J, dx, Q, Lam, mu)
    times = np.linspace(0.0, 3.0 * t_s, 61)
    exact = np.stack([hopfield_settle(J, dx, Q, Lam, mu, t) for t in times])
    numeric = hopfield_integrate(J, dx, Q, Lam, mu, times)
    # Radau at rtol 1e-10: agreement to 1e-8 of the state's size
    assert np.abs(exact - numeric).max() <= 1e-8 * np.abs(exact).max()
    for states in (exact, numeric):
        E = hopfield_energy(J, dx, Q, Lam, states)
        assert np.all(np.diff(E) <= 1e-12 * E[0])  # non-increasing, to rounding
    # the settling criterion: within 1 % of the stable state from t_s on. The stable state comes from
    # the Cholesky route, the transient from the modes: they agree to about eps cond(H) = 1e-16 x 2e4,
    # so the 1 % boundary is checked to 1e-10
    stable = hopfield_settle(J, dx, Q, Lam, mu, np.inf)
    gap = np.linalg.norm(exact - stable, axis=1) / np.linalg.norm(stable)
    assert gap[0] == pytest.approx(1.0) and np.all(gap[times >= t_s] <= 0.01 + 1e-10)
    assert gap[times < 0.9 * t_s].min() > 0.01


def test_singular_jacobian_settles_on_minimum_norm_state():
    rng = np.random.default_rng(2)
    J, dx = instance(rng, "well")
    J[:, 5] = J[:, 4]  # exactly singular: joints 5 and 6 do the same thing
    stable = hopfield_settle(J, dx, Q, 0.0, MU, np.inf)
    assert np.all(np.isfinite(stable))
    W = np.sqrt(Q)[:, None]
    np.testing.assert_allclose(stable, np.linalg.pinv(W * J) @ (np.sqrt(Q) * dx), rtol=0, atol=1e-9)
    assert stable[4] == pytest.approx(stable[5])  # the minimum-norm split between the twins
    # at a finite time the state is finite and on its way there
    assert np.all(np.isfinite(hopfield_settle(J, dx, Q, 0.0, MU, 1e-3)))


def test_batched_and_edge_cases():
    rng = np.random.default_rng(3)
    Js, dxs = zip(*(instance(rng, "well") for _ in range(6)))
    J, dx = np.array(Js).reshape(2, 3, 6, 6), np.array(dxs).reshape(2, 3, 6)
    out = hopfield_settle(J, dx, Q, 0.1, MU, 2e-6)
    assert out.shape == (2, 3, 6)
    np.testing.assert_allclose(out[1, 2], hopfield_settle(J[1, 2], dx[1, 2], Q, 0.1, MU, 2e-6), rtol=1e-12)
    np.testing.assert_array_equal(hopfield_settle(J, dx, Q, 0.1, MU, 0.0), 0.0)
    with pytest.raises(ValueError, match="mu"):
        hopfield_settle(J, dx, Q, 0.1, np.zeros(6), 1.0)
    with pytest.raises(ValueError, match="t must be"):
        hopfield_settle(J, dx, Q, 0.1, MU, -1.0)


def test_hopfield_compensator_iterations_reduce_the_model_error():
    from invcal.measure.area import CalibrationArea

    nominal, actual = puma560(), puma560_actual()
    area = CalibrationArea()
    T = area.poses_from_offsets(area.grid_offsets())[::7]
    q0, _ = area.commanded_joints(T)
    before = np.linalg.norm((T - actual.fk(q0))[:, :3, 3], axis=1)
    for kwargs in ({}, {"Q": Q}):  # the paper's Q = I, and a balanced Q
        one = Hopfield(nominal, actual, iterations=1, **kwargs).compensate(T, q0)
        two = Hopfield(nominal, actual, iterations=2, **kwargs).compensate(T, q0)
        r1 = np.linalg.norm(one.residual[:, :3], axis=1)
        r2 = np.linalg.norm(two.residual[:, :3], axis=1)
        # one linearised step leaves a second-order error: 5 mm errors from
        # 0.01-rad parameter errors leave ~0.05 mm; a second step squares it again
        assert one.success.all() and (r1 < 0.05 * before).all() and (r2 < 0.1 * r1 + 1e-9).all()


def test_settling_time_holds_for_unequal_rates():
    """With very unequal μ the distance to the stable state can dip and rise again; the settling
    time must still be one after which it stays within the tolerance."""
    H = np.array([[1.0, 20.0], [20.0, 1000.0]])
    J = np.linalg.cholesky(H).T
    dx = np.linalg.solve(J.T, H @ np.array([1.0, 0.005]))
    Q, Lam = np.ones(2), np.zeros(2)
    for mu2 in np.logspace(-2, -5, 40):
        mu = np.array([1.0, mu2])
        T = settling_time(J, dx, Q, Lam, mu, rel_tol=0.01)
        stable = hopfield_settle(J, dx, Q, Lam, mu, np.inf)
        times = T * np.exp(np.linspace(0.0, np.log(1e4), 200))
        gaps = [np.linalg.norm(hopfield_settle(J, dx, Q, Lam, mu, t) - stable) for t in times]
        assert max(gaps) <= 0.01 * np.linalg.norm(stable) * (1 + 1e-9)


def test_hopfield_refuses_huge_corrections_near_the_singularity():
    from invcal.measure.paths import singular_path

    nominal, actual = puma560(), puma560_actual()
    q = singular_path(41)
    res = Hopfield(nominal, actual).compensate(nominal.fk(q), q)  # the paper's settings, stable state
    near = (np.abs(q[:, 4]) < 0.05) & (q[:, 4] != 0.0)
    assert (res.status[near] == "correction_too_large").all()
    np.testing.assert_array_equal(res.q[near], q[near])  # refused: the joints stay nominal
    # exactly at the singularity J has a null space and the stable state is the small minimum-norm one
    at = q[:, 4] == 0.0
    assert res.success[at].all() and np.abs(res.dq[at]).max() < 0.05
    regularised = Hopfield(nominal, actual, Lam=0.01).compensate(nominal.fk(q), q)
    assert regularised.success.all()
