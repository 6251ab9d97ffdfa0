"""Newton-Raphson, optimisation and kinematic-calibration compensation on known truths."""

import numpy as np
import pytest

from invcal import puma560, puma560_actual
from invcal.compensate.base import CompensationResult
from invcal.compensate.newton import NewtonRaphson
from invcal.compensate.optimisation import (
    BatchedOptimisation,
    IpoptOptimisation,
    KinematicCalibration,
)
from invcal.evaluate.accuracy import evaluate
from invcal.identify.identification import identify
from invcal.measure.datasets import simulate_dataset
from invcal.measure.paths import singular_path
from invcal.measure.simulation import SimulationConfig


def test_newton_raphson_flags_the_wrist_singularity():
    nominal, actual = puma560(), puma560_actual()
    q0 = singular_path(41)
    res = NewtonRaphson(nominal, actual, iterations=1).compensate(nominal.fk(q0), q0)
    mid = np.flatnonzero(q0[:, 4] == 0.0)[0]
    assert res.status[mid] == "near_singular" and not res.success[mid]
    np.testing.assert_array_equal(res.q[mid], q0[mid])  # a failed point keeps its nominal joints
    # close to the singularity the step N-R would take is huge, and refused
    near = np.abs(q0[:, 4]) < 0.08
    assert np.all(~res.success[near])
    assert np.nanmax(np.abs(res.dq[near & (q0[:, 4] != 0)])) > 0.25
    # far from it, N-R works
    far = np.abs(q0[:, 4]) > 0.6
    assert res.success[far].all()


def test_newton_raphson_converges_with_iterations():
    nominal, actual = puma560(), puma560_actual()
    q0 = np.radians([[25, -170, -10, 90, -68, 175], [10, -160, 0, 80, -60, 170]])
    T = nominal.fk(q0)
    errs = []
    for k in (1, 2, 3):
        res = NewtonRaphson(nominal, actual, iterations=k).compensate(T, q0)
        assert res.success.all() and (res.iterations == k).all()
        errs.append(np.linalg.norm(res.residual[:, :3], axis=1).max())
    # linear convergence with the nominal Jacobian (the identified one differs by ~1 %)
    assert errs[1] < 0.05 * errs[0] and errs[2] < 0.05 * errs[1]


@pytest.fixture(scope="module")
def geometric():
    data = simulate_dataset(21, SimulationConfig().geometric_only())
    ident = identify(puma560().with_hayati(), data.measurements.subset(data.subsets.identification))
    assert ident.success
    return data, ident.robot


def test_optimisation_on_a_noise_free_geometric_truth(geometric):
    data, model = geometric
    test = data.subsets.test
    T, q0, measured = data.desired[test], data.q_nominal[test], data.measurements.T[test]
    truth = data.robot.measured_frame
    batched = BatchedOptimisation(model)
    for res in (batched.compensate(T, q0), batched.compensate(T, q0, measured),
                KinematicCalibration(model).compensate(T, q0)):
        assert res.success.all() and (res.status == "converged").all()
        pos, ori = evaluate(truth, T, res.q)  # on the true robot, not a model
        assert pos.max() < 1e-6 and ori.max() < 1e-9
    ipopt = IpoptOptimisation(model).compensate(T[:10], q0[:10], measured[:10])
    assert ipopt.success.all()
    # both engines solve the same problem to the same joints (IPOPT tol 1e-10)
    np.testing.assert_allclose(ipopt.q, batched.compensate(T[:10], q0[:10], measured[:10]).q, rtol=0, atol=1e-9)


def test_measurement_based_form_is_not_limited_by_the_model(geometric):
    data, _ = geometric
    test = data.subsets.test[:30]
    T, q0, measured = data.desired[test], data.q_nominal[test], data.measurements.T[test]
    # with the nominal model (no identification at all) one measurement at q0
    # brings the 3-5 mm error down by two orders of magnitude
    res = BatchedOptimisation(puma560()).compensate(T, q0, measured)
    before, _ = evaluate(data.robot.measured_frame, T, q0)
    after, _ = evaluate(data.robot.measured_frame, T, res.q)
    assert before.mean() > 2.0 and after.mean() < 0.02 * before.mean()


def test_failed_points_keep_their_nominal_joints():
    q0 = np.zeros((3, 6))
    res = CompensationResult.build("x", q0, np.ones((3, 6)), ["ok", "max_iterations", "ok"], 1)
    np.testing.assert_array_equal(res.q, [[1] * 6, [0] * 6, [1] * 6])
    np.testing.assert_array_equal(res.success, [True, False, True])
    nan = CompensationResult.build("x", q0, np.full((3, 6), np.nan), ["ok", "ok", "ok"], 1)
    assert not nan.success.any() and (nan.status == "not_finite").all()
    np.testing.assert_array_equal(nan.q, q0)


def test_hybrid_leaves_out_training_poses_its_model_fails_on():
    """A pose whose model-based correction failed has no residual to learn: left out, counted, warned;
    with the failures' residuals excluded the network equals one trained on the good poses only."""
    import warnings

    from invcal.compensate.base import CompensationResult, Compensator
    from invcal.compensate.hybrid import Hybrid
    from invcal.compensate.pisigma import PiSigma

    class Partly(Compensator):
        name = "partly"

        def compensate(self, T_desired, q0):
            q0 = np.asarray(q0, dtype=float)
            status = np.where(np.arange(len(q0)) % 7 == 3, "max_iterations", "converged")
            return CompensationResult.build("partly", q0, 0.001 * np.sin(q0), status, 1)

    rng = np.random.default_rng(4)
    q0 = rng.uniform(-1, 1, (40, 6))
    dq = 0.002 * np.cos(q0)
    T = np.broadcast_to(np.eye(4), (40, 4, 4))
    with pytest.warns(UserWarning, match="6 training poses left out"):
        hybrid = Hybrid(Partly(), PiSigma(hidden=2, training="lm", epochs=20, seed=1)).fit(T, q0, dq)
    assert hybrid.dropped_training_ == 6
    ok = np.arange(40) % 7 != 3
    alone = PiSigma(hidden=2, training="lm", epochs=20, seed=1).fit(q0[ok], (dq - 0.001 * np.sin(q0))[ok])
    np.testing.assert_array_equal(hybrid.network_.weights_, alone.weights_)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match="failed at training poses"):
            Hybrid(Partly()).fit(T[:11], q0[:11], dq[:11])  # 2 of 11 fail: 9 left, fewer than 10
