"""What the design module predicts, checked against what identification does (invcal.identify.design).

* the predicted standard deviations ``sqrt(diag(S σ² M⁻¹ S))`` against the spread of the identified
  errors over repeated simulated calibrations (same truth, same poses, fresh CMM noise);
* what is planned is what is identified: ``Σ M_i`` equals the information behind the posterior
  standard deviations, correlations and condition number that :func:`identify` reports (CMM and
  position-only tracker);
* :func:`candidate_poses`: shapes, bounds, the three levels, the uniform part's moments, refusals;
* :func:`region_jacobians` / :func:`region_matrix` against the identification Jacobian directly.
"""

import numpy as np
import pytest

from invcal.identify.design import (
    candidate_poses,
    information_matrices,
    region_jacobians,
    region_matrix,
)
from invcal.identify.identifiability import (
    generic_configurations,
    parameter_scales,
    select_free,
)
from invcal.identify.identification import PoseWeights, identify
from invcal.measure.robot_draws import drawn_config
from invcal.measure.simulation import SimulatedRobot, tracker_setup
from invcal.model.puma560 import puma560
from invcal.model.rotations import rotvec_from_matrix

#: Noise per weighted coordinate (mm): CMM position 0.01 mm per axis, orientation 1e-4 rad per axis weighed by
#: ``PoseWeights(100)`` (L = 100 mm/rad), i.e. 100 * 1e-4 = 0.01 mm on every weighted row.
SIGMA_MM = 0.010
ORIENTATION_SIGMA_RAD = 1.0e-4
WEIGHTS = PoseWeights(balance_mm_per_rad=SIGMA_MM / ORIENTATION_SIGMA_RAD)
TRACKER_W = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
POSES = 40
#: Repeats of the identification (about 0.33 s each, 60 take ~20 s). The relative sampling error of an SD
#: estimated from n Gaussian draws is 1/sqrt(2 (n - 1)) = 9.2 % for n = 60.
REPEATS = 60
#: Per-parameter band on empirical / predicted SD: s/σ ~ sqrt(χ²_59 / 59), so P(s/σ < 0.6) = 1.4e-6 and
#: P(s/σ > 1.6) = 5e-10 per parameter: with 30 parameters a false failure has odds below 5e-5 (-4.3 and +6.5
#: sampling SDs). A Monte Carlo of the linear-Gaussian model with the predicted covariance (its correlations
#: reach 0.96) gave the smallest of the 30 ratios at 0.61 and the largest at 1.42 over 4000 sets of 60 repeats.
RATIO_BAND = (0.6, 1.6)
#: The median of the 30 ratios: its sampling SD is 0.023 (same Monte Carlo; the 99.9 % range 0.914-1.074),
#: so 10 % is 4.3 of its SDs, and a predicted SD scale wrong by 25 % (median 0.8) already fails.
MEDIAN_RTOL = 0.10
#: The whitened spread ``trace(C⁻¹ Ĉ) / p`` (all of C, correlations too): for Gaussian draws its relative SD is
#: sqrt(2 / (p (n - 1))) = 3.4 % (p = 30, n = 60); 15 % is 4.4 of those.
WHITENED_RTOL = 0.15


def model():
    return puma560().with_hayati()


def errors_from(reference, robot):
    """``robot``'s errors relative to ``reference`` in the layout of ``reference.error_names(True)``.

    D-H part: :meth:`~invcal.DHRobot.error_to`; base and tool: ``P(δ) = reference⁻¹ robot``
    (translation, rotation vector), the coordinates of ``with_errors`` (``B' = B P(δ)``).
    """
    out = [reference.error_to(robot).ravel()]
    for A, B in ((reference.base, robot.base), (reference.tool, robot.tool)):
        P = np.linalg.inv(A) @ B
        out += [P[:3, 3], rotvec_from_matrix(P[:3, :3])]
    return np.concatenate(out)


def predicted_sd(robot, q, weights_diag, free, sigma_mm):
    """``sqrt(diag(S σ² M⁻¹ S))`` (mm, rad) of the free errors, ``M = Σ M_i``."""
    s = parameter_scales(robot, True)[free]
    M = information_matrices(robot, q, weights_diag, True, free=free).sum(axis=0)
    return s * np.sqrt(np.diag(sigma_mm**2 * np.linalg.inv(M)))


def predicted_covariance(robot, q, weights_diag, free, sigma_mm):
    s = parameter_scales(robot, True)[free]
    M = information_matrices(robot, q, weights_diag, True, free=free).sum(axis=0)
    return np.outer(s, s) * (sigma_mm**2 * np.linalg.inv(M))


# --------------------------------------------------------------------------------------- 1. SDs vs repeats
@pytest.fixture(scope="module")
def repeats():
    """One geometric-only truth, 40 poses uniform in the joint limits, 60 identifications with fresh CMM noise."""
    nominal = model()
    rng = np.random.default_rng(2024)
    config = drawn_config(rng).geometric_only().replace(cmm_position_sigma_mm=SIGMA_MM,
                                                        cmm_orientation_sigma_rad=ORIENTATION_SIGMA_RAD)
    sim = SimulatedRobot(config)
    q = rng.uniform(nominal.lower, nominal.upper, (POSES, nominal.n))
    noise = np.random.default_rng(99)
    estimates, free, last = [], None, None
    for _ in range(REPEATS):
        res = identify(nominal, sim.measurements(q, noise), WEIGHTS, frames=True)
        assert res.success, res.status
        free = res.free if free is None else free
        assert np.array_equal(res.free, free)  # the convention's set does not depend on the noise
        estimates.append(errors_from(nominal, res.robot))
        last = res
    estimates = np.array(estimates)
    # the held errors are exactly nominal in every repeat (not free: zero relative to the nominal model)
    assert np.all(estimates[:, ~free] == 0.0)
    return nominal, q, free, estimates[:, free], last


def sd_agreement(empirical, predicted):
    """Whether empirical / predicted SDs are all within :data:`RATIO_BAND` and their median within 10 %."""
    ratio = empirical / predicted
    return bool(np.all((ratio >= RATIO_BAND[0]) & (ratio <= RATIO_BAND[1]))
                and abs(np.median(ratio) - 1.0) <= MEDIAN_RTOL), ratio


def test_predicted_sd_matches_spread_of_repeats(repeats):
    """Planned SDs (information at the *nominal* model, before any measurement) against 60 simulated calibrations.

    Tolerances: every ratio within [0.6, 1.6], their median within 10 %, the whitened spread within 15 %
    (module constants: sampling errors with 60 repeats). The prediction is linearised at the nominal model,
    the estimates scatter around the truth: the two predictions differ by 0.6 % at most (checked below to
    2 %), far inside the sampling error, and the noise (0.01 mm) is small enough that the least-squares
    estimate is linear in it.
    """
    nominal, q, free, est, last = repeats
    w = WEIGHTS.diagonal()
    predicted = predicted_sd(nominal, q, w, free, SIGMA_MM)
    empirical = est.std(axis=0, ddof=1)
    ok, ratio = sd_agreement(empirical, predicted)
    assert ok, f"empirical / predicted SD: {np.round(ratio, 3)}, median {np.median(ratio):.3f}"
    # the linearisation point hardly matters: at an identified robot the prediction moves by < 2 %
    at_identified = predicted_sd(last.robot, q, w, free, SIGMA_MM)
    assert np.max(np.abs(at_identified / predicted - 1.0)) < 0.02
    # the whole covariance, correlations included: trace(C⁻¹ Ĉ) / p ≈ 1
    C = predicted_covariance(nominal, q, w, free, SIGMA_MM)
    X = est - est.mean(axis=0)
    whitened = np.trace(np.linalg.solve(C, X.T @ X / (len(X) - 1))) / C.shape[0]
    assert abs(whitened - 1.0) <= WHITENED_RTOL, whitened


@pytest.mark.parametrize("factor", [2.0, 0.5, 1.25])
def test_sd_comparison_detects_a_wrong_sigma(repeats, factor):
    """The comparison can fail: predicting with σ doubled, halved or 25 % too large must not pass.

    With σ x 2 the ratios are halved (median near 0.5, below the band's 0.6); x 0.5 doubles them (above 1.6);
    x 1.25 leaves every ratio in the band but moves the median to about 0.8, 20 % off where the tolerance is 10 %.
    """
    nominal, q, free, est, _ = repeats
    predicted = predicted_sd(nominal, q, WEIGHTS.diagonal(), free, factor * SIGMA_MM)
    ok, ratio = sd_agreement(est.std(axis=0, ddof=1), predicted)
    assert not ok, f"a prediction with σ x {factor} passed: median ratio {np.median(ratio):.3f}"


# ------------------------------------------------------------------------- 2. planned = identified
def posterior_matrix_checks(res, q, weights_diag):
    """The posterior identify reports against ``Σ M_i`` at the identified robot.

    identify exposes the posterior only through ``extra["posterior"]``: SDs ``sqrt(diag(σ̂² (JᵀJ)⁻¹))``
    with its noise estimate ``σ̂``, the correlations above 0.9, and the condition number of the column-scaled
    stack. All three are recomputed from ``S⁻¹ (Σ M_i) S⁻¹ = JᵀJ`` evaluated at ``res.robot`` and the same
    poses, weights and free set: the same matrix, up to rounding of the inverse. The unscaled JᵀJ's condition
    number is ~2e7, so its inverse has a relative error of at most ~2e7 x 2.2e-16 = 4e-9 (observed 1e-14):
    1e-8 relative on SDs and 1e-8 absolute on correlations; the condition number goes through an eigen- vs a
    singular-value decomposition of a matrix with condition ~1e3 (scaled): 1e-8 relative.
    """
    post = res.extra["posterior"]
    names = [nm for nm, f in zip(res.model.error_names(True), res.free) if f]
    assert list(post["sd"]) == names
    reported = np.array([post["sd"][nm] for nm in names])
    s = parameter_scales(res.robot, True)[res.free]
    M = information_matrices(res.robot, q, weights_diag, True, free=res.free).sum(axis=0)
    C = np.outer(s, s) * (post["noise_mm"] ** 2 * np.linalg.inv(M))
    sd = np.sqrt(np.diag(C))
    assert np.max(np.abs(sd / reported - 1.0)) <= 1e-8
    rho = C / np.outer(sd, sd)
    ours = {(names[i], names[j]): rho[i, j] for i in range(len(names)) for j in range(i + 1, len(names))
            if abs(rho[i, j]) > 0.9}
    theirs = {(a, b): r for a, b, r in post["correlated"]}
    assert ours, "no pair above 0.9: the correlation check would be empty (these seeds give 2 pairs)"
    assert set(ours) == set(theirs)
    for key, r in theirs.items():
        assert abs(ours[key] - r) <= 1e-8
    # condition number of the unit-column stack: sqrt of that of the unit-diagonal information
    d = 1.0 / np.sqrt(np.diag(M))
    ev = np.linalg.eigvalsh(d[:, None] * M * d[None, :])
    assert abs(np.sqrt(ev[-1] / ev[0]) / post["condition_number"] - 1.0) <= 1e-8
    return sd, reported


def test_planned_information_is_identified_information_cmm():
    """CMM poses (6 rows, L = 100 mm/rad): Σ M_i at the identified robot reproduces identify's posterior.

    Also at the nominal model (what planning uses, before any measurement): the identified robot differs by
    the drawn errors (lengths up to 4.3 mm, Δd5, against lever arms of 100-860 mm, so up to ~4 %; angles up
    to 0.02 rad; a tool rotation of 0.01 rad, a base within 0.2 mm and 1e-3 rad of identity), so the
    Jacobian's columns change by a few % at most; the SDs, first order in that, are held to 5 % (observed
    0.4 %). And the noise identify estimates
    (residual RMS over 240 - 30 degrees of freedom) is the simulated 0.01 mm within 25 %: its relative sampling
    SD is 1/sqrt(2 x 210) = 4.9 %, 25 % is 5 of those.
    """
    nominal = model()
    rng = np.random.default_rng(7)
    q = rng.uniform(nominal.lower, nominal.upper, (POSES, nominal.n))
    config = drawn_config(rng).geometric_only().replace(cmm_position_sigma_mm=SIGMA_MM,
                                                        cmm_orientation_sigma_rad=ORIENTATION_SIGMA_RAD)
    res = identify(nominal, SimulatedRobot(config).measurements(q, rng), WEIGHTS, frames=True)
    assert res.success and not res.extra["position_only"]
    w = WEIGHTS.diagonal()
    _, reported = posterior_matrix_checks(res, q, w)
    noise = res.extra["posterior"]["noise_mm"]
    assert abs(noise / SIGMA_MM - 1.0) <= 0.25
    planned = predicted_sd(nominal, q, w, res.free, noise)
    assert np.max(np.abs(planned / reported - 1.0)) <= 0.05


def test_planned_information_is_identified_information_tracker():
    """Position-only (a laser tracker, weights (1, 1, 1, 0, 0, 0), tool as a point: 27 free errors).

    The tracker set-up (:func:`tracker_setup`: 2-4 m away, a reflector 50-150 mm off the flange) with
    0.01 mm noise per axis and no range term. Only at the identified robot: the nominal model has no
    reflector offset, so its information is not the identified one (it is even singular for this free set).
    Tolerances as for the CMM (rounding only); the estimated noise (120 - 27 = 93 degrees of freedom, sampling
    SD 1/sqrt(2 x 93) = 7.3 %) within 30 %, 4 of those.
    """
    nominal = model()
    rng = np.random.default_rng(8)
    q = rng.uniform(nominal.lower, nominal.upper, (POSES, nominal.n))
    config = tracker_setup(rng, drawn_config(rng)).geometric_only().replace(tracker_sigma_mm=SIGMA_MM,
                                                                            tracker_sigma_mm_per_m=0.0)
    res = identify(nominal, SimulatedRobot(config).measurements(q, rng), WEIGHTS, frames=True)
    assert res.success and res.extra["position_only"] and res.extra["tool"] == "point"
    assert res.robot.tool_point
    names = [nm for nm, f in zip(nominal.error_names(True), res.free) if f]
    assert not any(nm.startswith("dtool_r") for nm in names)  # a point's rotation is not identified
    posterior_matrix_checks(res, q, TRACKER_W)
    assert abs(res.extra["posterior"]["noise_mm"] / SIGMA_MM - 1.0) <= 0.30


# --------------------------------------------------------------------------------------- 3. candidates
def test_candidate_poses_shapes_bounds_levels():
    """Shapes, ``n_uniform``, bounds, the three levels, distinct rows, reproducibility.

    Asked for more level rows than the 3⁶ = 729 combinations, all 729 come, each once (the full
    factorial: each level on exactly a third of the rows, (2/3)⁶ of them all on bounds, exactly) and the
    uniform draws make up the count. Asked for fewer, they are that many distinct rows drawn without
    replacement.
    """
    nominal = model()
    c0 = np.radians([25, -170, -10, 90, -68, 175])
    lower, upper = c0 - np.radians(30), c0 + np.radians(30)
    values = np.stack([lower, 0.5 * (lower + upper), upper])
    q, n_uniform = candidate_poses(lower, upper, 40000, np.random.default_rng(0))
    assert q.shape == (40000, nominal.n) and n_uniform == 40000 - 3**6
    assert np.all((q >= lower) & (q <= upper))
    levels = q[n_uniform:]
    hit = levels[None, :, :] == values[:, None, :]  # (3, rows, n): exactly one of the three values
    assert np.all(hit.sum(axis=0) == 1)
    assert len(np.unique(levels, axis=0)) == 3**6  # every combination once
    assert np.all(hit.mean(axis=1) == pytest.approx(1 / 3, abs=1e-12))
    assert np.mean(np.all(hit[0] | hit[2], axis=1)) == pytest.approx((2 / 3) ** 6, abs=1e-12)
    # the uniform rows are not on the levels (a uniform draw hits one with probability 0)
    assert not np.any(q[:n_uniform, None, :] == values[None, :, :])
    # same generator state, same candidates
    again, m = candidate_poses(lower, upper, 40000, np.random.default_rng(0))
    assert m == n_uniform and np.array_equal(again, q)
    # fewer level rows than combinations: that many, distinct, on the levels
    few, nu = candidate_poses(lower, upper, 400, np.random.default_rng(2))
    assert nu == 200 and len(np.unique(few[nu:], axis=0)) == 200
    assert np.all((few[nu:][None] == values[:, None, :]).sum(axis=0) == 1)
    # the split for other counts and fractions: n_uniform + levels = count, levels = fraction x count rounded
    for count, fraction in ((41, 0.5), (10, 0.0), (7, 0.3), (100, 0.99), (1, 0.5)):
        qq, nu = candidate_poses(lower, upper, count, np.random.default_rng(1), fraction)
        assert qq.shape == (count, nominal.n)
        assert 0 <= nu <= count and abs((count - nu) - fraction * count) <= 0.5
    assert candidate_poses(lower, upper, 10, np.random.default_rng(1), 0.0)[1] == 10


def test_candidate_poses_uniform_moments():
    """The uniform rows' per-joint mean and variance against ``(l + u) / 2`` and ``(u - l)² / 12``.

    20000 uniform rows: the mean's sampling SD is ``(u - l) / sqrt(12 n)``, held to 5 of those; the sample
    variance's relative SD is ``sqrt((μ4/σ⁴ - 1) / n) = sqrt(0.8 / n) = 0.63 %`` (μ4/σ⁴ = 9/5 for a uniform), held to
    3.2 % (5 of those). A joint with ``lower == upper`` is constant.
    """
    lower = np.array([-2.0, -1.0, 0.5, -3.0, 0.0, 1.0])
    upper = np.array([2.0, 0.0, 2.5, 3.0, 0.1, 1.0])  # the last joint degenerate
    q, n = candidate_poses(lower, upper, 40000, np.random.default_rng(3))
    u = q[:n]
    width = upper - lower
    live = width > 0
    mean_sd = width[live] / np.sqrt(12 * n)
    assert np.all(np.abs(u.mean(axis=0)[live] - 0.5 * (lower + upper)[live]) <= 5 * mean_sd)
    rel = u.var(axis=0, ddof=1)[live] / (width[live] ** 2 / 12) - 1.0
    assert np.all(np.abs(rel) <= 5 * np.sqrt(0.8 / n))
    assert np.all(q[:, ~live] == lower[~live])


@pytest.mark.parametrize("lower, upper, fraction, match", [
    ([-np.inf, 0.0], [1.0, 1.0], 0.5, "finite"),
    ([0.0, 0.0], [1.0, np.inf], 0.5, "finite"),
    ([0.0, np.nan], [1.0, 1.0], 0.5, "finite"),
    ([0.0, 2.0], [1.0, 1.0], 0.5, "lower <= upper"),
    ([0.0, 0.0], [1.0, 1.0], 1.0, "level_fraction"),
    ([0.0, 0.0], [1.0, 1.0], -0.1, "level_fraction"),
    ([0.0, 0.0], [1.0, 1.0], np.nan, "level_fraction"),
])
def test_candidate_poses_refusals(lower, upper, fraction, match):
    with pytest.raises(ValueError, match=match):
        candidate_poses(lower, upper, 10, np.random.default_rng(0), fraction)


# ----------------------------------------------------------------------------------------- 4. region
@pytest.fixture(scope="module")
def region():
    nominal = model()
    free = select_free(nominal, generic_configurations(nominal, 200), WEIGHTS.diagonal(), True).free
    c0 = np.radians([25, -170, -10, 90, -68, 175])
    q, n = candidate_poses(c0 - np.radians(30), c0 + np.radians(30), 400, np.random.default_rng(5))
    return nominal, free, q[:n]


def test_region_jacobians_are_scaled_position_rows(region):
    """``region_jacobians`` = position rows of the identification Jacobian, free columns, times the scales.

    Same products in the same order: 1e-14 relative to the largest entry (rounding only). Default ``free`` is
    every error, and ``frames=False`` the 4 n D-H errors only.
    """
    robot, free, q = region
    s = parameter_scales(robot, True)
    H = region_jacobians(robot, q, True, free)
    G = robot.identification_jacobian(q, frames=True)
    direct = G[:, :3][:, :, free] * s[free]
    assert H.shape == (len(q), 3, free.sum())
    assert np.max(np.abs(H - direct)) <= 1e-14 * np.max(np.abs(direct))
    full = region_jacobians(robot, q, True)
    assert np.max(np.abs(full - G[:, :3] * s)) <= 1e-14 * np.max(np.abs(G[:, :3] * s))
    dh = region_jacobians(robot, q, False)
    assert dh.shape == (len(q), 3, 4 * robot.n)
    assert np.max(np.abs(dh - full[:, :, : 4 * robot.n])) <= 1e-14 * np.max(np.abs(dh))


def test_region_matrix_is_mean_prediction_variance(region):
    """``trace(R C) = mean_n trace(H_n C H_nᵀ)`` for a random SPD ``C`` (H from the Jacobian directly).

    Sums of the same products in another order: 1e-12 relative. R is symmetric and positive semidefinite (its
    smallest eigenvalue above -1e-12 of the largest). One central difference of the robot's positions along a
    random scaled error direction (1e-3: 1 µm, 1 µrad) against ``H δ``: truncation O(h²) ~ 1e-6 mm, rounding of
    ~1e3 mm positions 2e-13 / 1e-3, against ``|H δ|`` ~ 1e-3 mm: 1e-5 relative.
    """
    robot, free, q = region
    p = int(free.sum())
    R = region_matrix(robot, q, True, free)
    H = robot.identification_jacobian(q, frames=True)[:, :3][:, :, free] * parameter_scales(robot, True)[free]
    rng = np.random.default_rng(11)
    A = rng.normal(size=(p, p))
    C = A @ A.T + 1e-3 * np.eye(p)
    direct = np.mean([np.trace(h @ C @ h.T) for h in H])
    assert abs(np.trace(R @ C) / direct - 1.0) <= 1e-12
    explicit = sum(h.T @ h for h in H) / len(H)
    assert np.max(np.abs(R - explicit)) <= 1e-12 * np.max(np.abs(explicit))
    assert np.max(np.abs(R - R.T)) <= 1e-14 * np.max(np.abs(R))
    ev = np.linalg.eigvalsh(R)
    assert ev[0] >= -1e-12 * ev[-1]
    # H is the derivative of the robot's position per scaled error (with_errors' convention, frames included)
    x = rng.normal(size=p)
    delta = np.zeros(len(robot.error_names(True)))
    h = 1e-3
    delta[free] = h * x * parameter_scales(robot, True)[free]
    diff = (robot.with_errors(delta).fk(q)[:, :3, 3] - robot.with_errors(-delta).fk(q)[:, :3, 3]) / 2
    linear = h * H @ x
    assert np.max(np.abs(diff - linear)) <= 1e-5 * np.max(np.abs(linear))
