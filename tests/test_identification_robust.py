"""Robust identification: gross outliers do not move the identified model (``loss="huber"|"cauchy"``).

A simulated tracker (Puma 560 with random D-H errors, base 2.5 m away,
reflector 150 mm from the flange, 10 µm noise, 160 poses) with 5 % of the
positions moved 5 mm in random directions. Least squares lets them pull the
model by tenths of a millimetre; a robust loss at its default scale (set from
the fit's own residuals) must give, on 200 held-out poses, the true robot's
positions as well as a fit of the same data without outliers (within a factor
1.5: both are at the noise's ~4 µm, and the robust loss's residual weights
cost a little efficiency), and list exactly the moved rows as outlying.
"""

import numpy as np
import pytest

import invcal
from invcal.identify.identification import identify
from invcal.measure.measurements import Measurements
from invcal.model.chain import placement_from_xyz_rpy

NOISE_MM = 0.01
OUTLIER_MM = 5.0


@pytest.fixture(scope="module")
def setup():
    rng = np.random.default_rng(11)
    nominal = invcal.puma560().with_hayati()
    length = np.array([name.endswith("_mm") for name in nominal.error_names()])  # Hayati's β is an angle
    delta = np.where(length, rng.normal(0, 0.5, 24), rng.normal(0, 1e-3, 24))
    true = nominal.with_errors(delta).with_frames(placement_from_xyz_rpy([2500, 300, -400], [0.2, -0.1, 1.0]),
                                                  placement_from_xyz_rpy([0, 0, 150], [0, 0, 0]), tool_point=True)

    def data(N, fraction):
        q = rng.uniform(0.6 * nominal.lower, 0.6 * nominal.upper, (N, 6))
        P = true.fk(q)[:, :3, 3] + rng.normal(0, NOISE_MM, (N, 3))
        bad = np.flatnonzero(rng.random(N) < fraction)
        d = rng.normal(size=(bad.size, 3))
        P[bad] += OUTLIER_MM * d / np.linalg.norm(d, axis=1, keepdims=True)
        T = np.full((N, 4, 4), np.nan)
        T[:, :3, 3], T[:, 3] = P, [0, 0, 0, 1]
        return Measurements(q, T, tuple(str(i) for i in range(N)), "simulated tracker", False), bad

    meas, bad = data(160, 0.05)
    clean, _ = data(160, 0.0)
    q_test = rng.uniform(0.6 * nominal.lower, 0.6 * nominal.upper, (200, 6))

    def truth_rms(result):
        d = result.robot.fk(q_test)[:, :3, 3] - true.fk(q_test)[:, :3, 3]
        return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))

    reference = truth_rms(identify(nominal, clean, frames=True, hessian="gauss-newton"))
    return nominal, meas, bad, truth_rms, reference


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_robust_loss_recovers_the_truth_to_the_noise_level(setup, loss):
    nominal, meas, bad, truth_rms, reference = setup
    assert bad.size >= 4
    least_squares = identify(nominal, meas, frames=True, hessian="gauss-newton")
    robust = identify(nominal, meas, frames=True, hessian="gauss-newton", loss=loss)
    assert robust.success, robust.status
    assert truth_rms(least_squares) > 10 * reference  # the outliers matter
    assert truth_rms(robust) < 1.5 * reference
    assert sorted(robust.extra["outliers"]) == sorted(bad.tolist())
    assert 0 < robust.extra["loss_scale_mm"] < 10 * NOISE_MM  # settled near the noise, not the outliers


def test_a_robust_loss_with_the_default_prior_reports_the_noise_not_the_outliers(setup):
    """The CLI's default (a prior whose scale and the noise are estimated) with a robust loss: the outlying
    rows are left out of the noise estimate, so it comes out near the simulated 10 µm (within 30 %: 160 poses
    give it to ~5 %), not the ~0.5 mm that 5 mm blunders would make it, and the prior does not cost accuracy."""
    nominal, meas, bad, truth_rms, reference = setup
    names = nominal.error_names(True)
    shape = np.array([np.inf if n.startswith(("dbase_", "dtool_")) else 1.0 if n.endswith("_mm")
                      else np.radians(0.2) for n in names])
    robust = identify(nominal, meas, frames=True, hessian="gauss-newton", loss="huber", prior_sd=shape,
                      estimate_prior=True)
    assert robust.success, robust.status
    assert robust.extra["noise_mm"] == pytest.approx(NOISE_MM, rel=0.3)
    assert robust.extra["posterior"]["noise_mm"] == pytest.approx(NOISE_MM, rel=0.3)
    assert truth_rms(robust) < 1.5 * reference


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_a_robust_loss_on_clean_full_poses_agrees_with_least_squares(loss):
    """On full poses (a CMM's frames) the loss sees the weighted 6-D residual; its scale must come from that
    residual too, so that clean data keep (nearly) every row inside it and the fit ends near least squares:
    within 5 µm on 100 held-out poses, below the fit's own uncertainty (10 µm noise x sqrt(30 parameters / 80
    poses) ~ 6 µm), which is what two weightings of the same clean data may differ by."""
    rng = np.random.default_rng(3)
    nominal = invcal.puma560().with_hayati()
    length = np.array([name.endswith("_mm") for name in nominal.error_names()])
    true = nominal.with_errors(np.where(length, rng.normal(0, 0.5, 24), rng.normal(0, 1e-3, 24))).with_frames(
        placement_from_xyz_rpy([1200, 300, -200], [0.1, 0.2, 0.3]), placement_from_xyz_rpy([10, 20, 100], [0, 0.1, 0]))

    def poses(N):
        q = rng.uniform(0.6 * nominal.lower, 0.6 * nominal.upper, (N, 6))
        T = true.fk(q)
        T[:, :3, 3] += rng.normal(0, NOISE_MM, (N, 3))
        return q, T

    q, T = poses(80)
    meas = Measurements(q, T, tuple(map(str, range(80))), "simulated CMM", True)
    q_test, _ = poses(100)
    l2 = identify(nominal, meas, frames=True, hessian="gauss-newton")
    robust = identify(nominal, meas, frames=True, hessian="gauss-newton", loss=loss)
    assert robust.success, robust.status
    assert len(robust.extra["outliers"]) <= 2
    gap = np.linalg.norm(robust.robot.fk(q_test)[:, :3, 3] - l2.robot.fk(q_test)[:, :3, 3], axis=1).max()
    assert gap < 0.005
