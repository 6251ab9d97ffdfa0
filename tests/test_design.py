"""Optimal experimental design (invcal.identify.design): relaxation, exchange, certificates, predictions."""

import itertools
import warnings

import numpy as np
import pytest

import invcal
from invcal.identify.design import (
    criterion_value,
    exact_design,
    information_matrices,
    kiefer_wolfowitz_gap,
    relaxed_design,
)
from invcal.identify.identifiability import (
    measured_stack,
    parameter_scales,
    weighted_stack,
)
from invcal.identify.identification import _weighted_jacobian

CMM = np.array([1.0, 1.0, 1.0, 500.0**2, 500.0**2, 500.0**2])
TRACKER = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])


def toy(N=8, p=3, seed=0):
    """Rank-one candidates ``g gᵀ`` of a p-parameter linear model."""
    g = np.random.default_rng(seed).normal(size=(N, p))
    return g, np.einsum("ni,nj->nij", g, g)


@pytest.fixture(scope="module")
def puma():
    robot = invcal.puma560().with_hayati()
    q = np.random.default_rng(3).uniform(robot.lower, robot.upper, (7, robot.n))
    return robot, q


@pytest.mark.parametrize("w", [CMM, TRACKER])
def test_information_matrices_equal_explicit(puma, w):
    """1e-12 relative: the same products in another order (einsum vs explicit matmul)."""
    robot, q = puma
    free = np.ones(len(robot.error_names(True)), bool)
    free[[1, 3]] = False
    M = information_matrices(robot, q, w, True, free=free)
    G = robot.identification_jacobian(q, frames=True)[:, :, free] * parameter_scales(robot, True)[free]
    rows = w > 0
    explicit = np.stack([Gi[rows].T @ np.diag(w[rows]) @ Gi[rows] for Gi in G])
    assert M.shape == (7, free.sum(), free.sum())
    assert np.max(np.abs(M - explicit)) <= 1e-12 * np.max(np.abs(explicit))
    if w is TRACKER:  # orientation rows carry nothing: same as the position rows alone
        pos = np.einsum("nmi,nmj->nij", G[:, :3], G[:, :3])
        assert np.max(np.abs(M - pos)) <= 1e-12 * np.max(np.abs(pos))


def test_posterior_building_block_unchanged(puma):
    """The posterior's Jacobian (_weighted_jacobian) is bit-identical to the former inline code,
    and its JᵀJ equals the (unscaled) sum of the planning information to 1e-12 relative."""
    robot, q = puma
    free = np.random.default_rng(0).random(len(robot.error_names(True))) > 0.3
    for w in (CMM, TRACKER):
        old = weighted_stack(robot, q, w, True)[np.tile(w > 0, q.shape[0])][:, free]
        new = _weighted_jacobian(robot, q, w, True, None, free)
        assert np.array_equal(old, new)
        assert np.array_equal(measured_stack(robot, q, w, True, None, free), new)
        s = parameter_scales(robot, True)[free]
        JtJ = information_matrices(robot, q, w, True, free=free).sum(axis=0) / np.outer(s, s)
        assert np.max(np.abs(JtJ - new.T @ new)) <= 1e-12 * np.max(np.abs(new.T @ new))


def test_relaxation_solvers_agree_and_bound_every_subset():
    """Clarabel and SCS (tight eps) to 1e-5 on log det; continuous >= every discrete k-subset (same total weight)."""
    _, M_i = toy()
    a = relaxed_design(M_i, "D", solver="CLARABEL")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b = relaxed_design(M_i, "D", solver="SCS", eps=1e-9, max_iters=200000)
    assert a.success and a.status == "optimal"
    assert np.isclose(a.weights.sum(), 1.0) and np.all(a.weights >= 0)
    assert abs(a.value - b.value) <= 1e-5
    for k in (3, 4, 5):
        for sub in itertools.combinations(range(8), k):
            assert criterion_value(M_i[list(sub)].mean(axis=0), "D") <= a.value + a.gap  # the certified bound


@pytest.mark.parametrize("criterion", ["D", "A", "I"])
def test_kiefer_wolfowitz_gap(criterion):
    """At the optimum the gap is <= 1e-4 (relative; Clarabel's tolerances are 1e-8); at a random design clearly > 0."""
    _, M_i = toy(12, 3, 1)
    R = np.diag([1.0, 2.0, 0.5]) if criterion == "I" else None
    d = relaxed_design(M_i, criterion, R)
    assert d.success
    assert -1e-9 <= d.relative_gap <= 1e-4
    w = np.random.default_rng(5).dirichlet(np.ones(12))
    assert kiefer_wolfowitz_gap(M_i, w, criterion, R) > 1e-3
    # the gap bounds the distance to the optimum
    Mw = np.einsum("n,nij->ij", w, M_i)
    assert d.value - criterion_value(Mw, criterion, R) <= kiefer_wolfowitz_gap(M_i, w, criterion, R) + 1e-7


@pytest.mark.parametrize("criterion", ["D", "A", "I"])
def test_exact_design_against_exhaustive(criterion):
    """12 candidates, k = 4: C(12, 4) = 495 subsets; the exchange reaches the exhaustive best (to 1e-9)
    on these seeds, and its value never drops along the way."""
    R = np.diag([1.0, 3.0, 0.2]) if criterion == "I" else None
    for seed in range(4):
        _, M_i = toy(12, 3, 10 + seed)
        plan = exact_design(M_i, 4, criterion, R)
        best = max(criterion_value(M_i[list(s)].sum(axis=0), criterion, R)
                   for s in itertools.combinations(range(12), 4))
        assert plan.status == "converged"
        assert np.all(np.diff(plan.history) >= 0)
        assert plan.value >= plan.value_rounded
        assert len(set(plan.selected)) == 4 and np.all(np.diff(plan.selected) > 0)
        assert np.isclose(plan.value, criterion_value(M_i[plan.selected].sum(axis=0), criterion, R))
        assert plan.value >= best - 1e-9 * max(1.0, abs(best))


def test_exchange_improves_a_bad_start():
    """A deliberately poor rounding (the smallest relaxed weights) is improved monotonically."""
    _, M_i = toy(30, 4, 7)
    r = relaxed_design(M_i, "D")
    r.weights = 1.0 - r.weights  # the exchange starts from the least useful candidates
    plan = exact_design(M_i, 6, "D", relaxed=r)
    assert plan.swaps > 0 and np.all(np.diff(plan.history) > 0)
    assert plan.value > plan.value_rounded


def test_refusals():
    _, M_i = toy(8, 3)
    with pytest.raises(ValueError, match="candidates"):
        exact_design(M_i, 9)
    with pytest.raises(ValueError, match="prior"):
        exact_design(M_i, 2)  # rank-one poses: 2 < 3 parameters
    plan = exact_design(M_i, 2, prior=1e-3 * np.eye(3))  # a prior makes it full rank
    assert np.isfinite(plan.value)
    with pytest.raises(ValueError, match="criterion"):
        criterion_value(np.eye(3), "E")
    with pytest.raises(ValueError, match="R"):
        criterion_value(np.eye(3), "I")


def test_predicted_sd_matches_repeats():
    """Toy linear model, 400 noisy repeats of least squares on the planned poses.

    The sample SD of 400 Gaussian draws has a relative SD of 1/sqrt(2·399) = 3.5 %; 10 % is 2.8 of
    those per parameter (a fixed seed makes it deterministic). Scales (mm, mrad) are undone.
    """
    rng = np.random.default_rng(42)
    G = rng.normal(size=(40, 2, 3))  # 40 candidate poses, 2 measured rows each, 3 parameters (mm, rad, rad)
    scale = np.array([1.0, 1e-3, 1e-3])
    Gs = G * scale  # per scaled parameter (1 mm, 1 mrad)
    M_i = np.einsum("nmi,nmj->nij", Gs, Gs)
    plan = exact_design(M_i, 6, "D")
    sigma = 0.01  # mm
    predicted = scale * np.sqrt(np.diag(sigma**2 * np.linalg.inv(M_i[plan.selected].sum(axis=0))))
    J = G[plan.selected].reshape(-1, 3)  # per unit (mm per mm, mm per rad)
    truth = np.array([0.3, 1e-3, -2e-3])
    draws = []
    for _ in range(400):
        y = J @ truth + sigma * rng.normal(size=J.shape[0])
        draws.append(np.linalg.lstsq(J, y, rcond=None)[0])
    sample = np.std(np.array(draws), axis=0, ddof=1)
    assert np.all(np.abs(sample / predicted - 1) < 0.10)


def test_puma_plan_small():
    """A real information set: 300 Puma candidates (Hayati, frames, the convention's free set), k = 30."""
    from invcal.identify.identifiability import generic_configurations, select_free
    robot = invcal.puma560().with_hayati()
    free = select_free(robot, generic_configurations(robot, 200), CMM, True).free
    q = np.random.default_rng(1).uniform(robot.lower, robot.upper, (300, robot.n))
    M_i = information_matrices(robot, q, CMM, True, free=free)
    plan = exact_design(M_i, 30, "D")
    assert plan.relaxed.success and plan.relaxed.gap < 1e-3
    assert plan.status == "converged" and np.all(np.diff(plan.history) >= 0)
    rand = np.random.default_rng(2).choice(300, 30, replace=False)
    assert plan.value > criterion_value(M_i[rand].sum(axis=0), "D")
    # continuous bound (k times the relaxed design) >= the exact design
    assert plan.value <= plan.relaxed.value + M_i.shape[1] * np.log(30) + 1e-6


@pytest.mark.parametrize("criterion", ["D", "I"])
def test_exchange_and_relaxation_share_the_prior(criterion):
    """The prior is per unit of design weight, as the relaxation takes it: the k poses' value is that of
    ``Σ M_i + k P`` (exactly, to rounding 1e-12), and on 7 candidates the exchange's k = 3 design is the
    exhaustive optimum of that objective, not of ``Σ M_i + P``."""
    _, M_i = toy(7, 3, seed=5)
    R = np.diag([1.0, 2.0, 0.5]) if criterion == "I" else None
    P = 0.3 * np.eye(3)
    plan = exact_design(M_i, 3, criterion, R, prior=P)
    assert plan.value == pytest.approx(criterion_value(M_i[plan.selected].sum(0) + 3 * P, criterion, R), abs=1e-12)
    best = max(criterion_value(M_i[list(c)].sum(0) + 3 * P, criterion, R)
               for c in itertools.combinations(range(7), 3))
    assert plan.value == pytest.approx(best, abs=1e-10)
