"""The physics baseline: gravity torque, the identification's joint-regressor hook, the compliant compensator.

Measured on the default simulation with geometric errors and gravity
compliance only (seed 0, 120 identification poses, 100 test poses, no
transmission error, no noise), at the time of writing:

* identified compliance of joints 2 and 3 with the nominal geometry's
  torque: 4.958e-5 and 6.653e-5 rad/(N m) against the truth 1/k = 5.000e-5
  and 6.667e-5, i.e. -0.84 % and -0.20 % (the torque differs by that much
  from the true geometry's); with the true geometry's torque: 3e-13
  relative (the model then contains the truth);
* test poses reached on the simulated robot: compliant calibration
  0.54 µm mean, 1.0 µm max position error; kinematic calibration of the
  geometric-only identification 32 µm mean, 68 µm max.
"""

import numpy as np
import pytest

from invcal import pose_error, puma560
from invcal.compensate.compliance import (
    CompliantCalibration,
    compliance_names,
    compliance_regressors,
    fit_compliant_calibration,
)
from invcal.compensate.optimisation import KinematicCalibration
from invcal.evaluate.accuracy import evaluate
from invcal.identify.identification import (
    IdentificationInputError,
    PoseWeights,
    _Problem,
    identify,
)
from invcal.measure.datasets import simulate_dataset
from invcal.measure.simulation import SimulatedRobot, SimulationConfig
from invcal.model.gravity import (
    GRAVITY_DIRECTION,
    PUMA560_BODIES,
    LumpedBodies,
    gravity_torque,
)

JOINTS = (1, 2)  # 0-based: the Puma's joints 2 and 3


def compliance_only():
    """The default simulation without transmission error and noise: geometric errors, frames and compliance."""
    return SimulationConfig().replace(transmission_amplitude_rad=(0.0,) * 6, repeatability_sigma_rad=0.0,
                                      cmm_position_sigma_mm=0.0, cmm_orientation_sigma_rad=0.0)


@pytest.fixture(scope="module")
def data():
    return simulate_dataset(0, compliance_only())


@pytest.fixture(scope="module")
def ident(data):
    return data.measurements.subset(data.subsets.identification)


@pytest.fixture(scope="module")
def fitted(ident):
    return fit_compliant_calibration(puma560().with_hayati(), ident, PoseWeights(), PUMA560_BODIES, JOINTS)


def true_compliance(config):
    return 1.0 / np.array(config.joint_stiffness_Nm_per_rad)[list(JOINTS)]


# ------------------------------------------------------------------ gravity
def potential_J(robot, q, bodies, g, u):
    """``V = -Σ m g u·c(q)`` (J): the body centres ``c`` in the base frame (mm -> m)."""
    F = robot.frames(q)
    V = 0.0
    for m, link, com in zip(bodies.masses_kg, bodies.links, bodies.com_mm):
        c = F[..., link, :3, :3] @ np.array(com) + F[..., link, :3, 3]
        V = V - m * g * (c @ u) * 1e-3
    return V


@pytest.mark.parametrize("direction", [GRAVITY_DIRECTION, np.array([0.3, -0.2, -0.9]) / np.linalg.norm([0.3, -0.2, -0.9])])
def test_gravity_torque_is_minus_the_gradient_of_the_potential(direction):
    # central differences, h = 1e-6 rad: truncation h² V'''/6 ~ 1e-11 N m, rounding eps |V| / h ~ 1e-8 N m
    # (|V| ~ 20 J), so 1e-6 N m is two orders above both and six below the torques (up to ~50 N m)
    robot = puma560().with_errors(np.random.default_rng(5).normal(0.0, 0.01, 24))
    q = np.random.default_rng(6).uniform(-2.0, 2.0, (25, 6))
    tau = gravity_torque(robot, q, PUMA560_BODIES, 9.81, direction)
    h = 1e-6
    fd = np.empty_like(q)
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        fd[:, j] = -(potential_J(robot, q + dq, PUMA560_BODIES, 9.81, direction)
                     - potential_J(robot, q - dq, PUMA560_BODIES, 9.81, direction)) / (2 * h)
    np.testing.assert_allclose(tau, fd, rtol=0, atol=1e-6)
    assert np.abs(tau[:, 1]).max() > 10.0  # the test has torques to get wrong
    # batched over any leading shape, row by row the same numbers
    np.testing.assert_array_equal(gravity_torque(robot, q.reshape(5, 5, 6), PUMA560_BODIES, 9.81, direction),
                                  tau.reshape(5, 5, 6))
    np.testing.assert_array_equal(gravity_torque(robot, q[3], PUMA560_BODIES, 9.81, direction), tau[3])


def loop_gravity_torque(sim, q):
    """The simulation's implementation before it delegated (one body, one joint at a time)."""
    c_ = sim.config
    F = sim.geometric.frames(q)
    tau = np.zeros(q.shape)
    force = c_.gravity_mps2 * np.array([0.0, 0.0, -1.0])
    for m, link, com in zip(np.array(c_.body_masses_kg), np.array(c_.body_links),
                            np.array(c_.body_com_mm).reshape(-1, 3)):
        c = F[..., link, :3, :3] @ com + F[..., link, :3, 3]
        for j in range(link):
            axis, origin = F[..., j, :3, 2], F[..., j, :3, 3]
            tau[..., j] += np.sum(np.cross((c - origin) * 1e-3, m * force) * axis, axis=-1)
    return tau


def test_simulation_delegates_bit_identically_and_keeps_its_defaults():
    c = SimulationConfig()
    assert (c.body_masses_kg, c.body_links, c.body_com_mm, c.gravity_mps2) == (
        (17.4, 4.8, 1.25, 2.0), (2, 3, 4, 6), ((-363.8, 0.0, 0.0), (0.0, 0.0, 70.0), (0.0, 0.0, 0.0), (0.0, 0.0, 50.0)),
        9.81)
    sim = SimulatedRobot(c)
    q = np.random.default_rng(7).uniform(-2.0, 2.0, (200, 6))
    np.testing.assert_array_equal(sim.gravity_torque(q), loop_gravity_torque(sim, q))
    np.testing.assert_array_equal(sim.gravity_torque(q), gravity_torque(sim.geometric, q, PUMA560_BODIES))
    with pytest.raises(ValueError, match="one entry per body"):
        LumpedBodies((1.0, 2.0), (2,), ((0.0, 0.0, 0.0),))


# ------------------------------------------------------------- the hook
def test_regressor_gradient_matches_central_differences(fitted, ident):
    # the objective of the IPOPT problem, against an independent NumPy one at q + R p, and its gradient with
    # respect to p against central differences of the NumPy objective: h = 1e-3 scaled units (1 µrad of joint
    # motion RMS), truncation ~h² = 1e-6 of the gradient, rounding eps f / h ~ 1e-13; checked to 1e-5 relative
    res, _ = fitted
    model, free, w = res.model, res.free, PoseWeights().diagonal()
    R = compliance_regressors(gravity_torque(puma560().with_hayati(), ident.q, PUMA560_BODIES), JOINTS)
    scale = 1e-3 / np.sqrt(np.mean(np.sum(R**2, axis=1), axis=0))
    problem = _Problem(model, ident.q, ident.T, w, free, True, regressors=R, regressor_scale=scale)
    x = np.random.default_rng(8).normal(0.0, 1.0, int(free.sum()) + 2)

    def f_numpy(x):
        robot = model.with_errors(problem.delta(x))
        e = pose_error(ident.T, robot.fk(ident.q + R @ problem.regressor_values(x)))
        return 0.5 * np.mean(np.sum(w * e**2, axis=1))

    f, g = problem.fg(x)
    np.testing.assert_allclose(float(f), f_numpy(x), rtol=1e-12)
    g = np.asarray(g).ravel()
    h = 1e-3
    for i in range(int(free.sum()), x.size):
        dx = np.zeros(x.size)
        dx[i] = h
        fd = (f_numpy(x + dx) - f_numpy(x - dx)) / (2 * h)
        np.testing.assert_allclose(g[i], fd, rtol=1e-5)
        assert abs(g[i]) > 1e-3  # a gradient to get wrong (mm² per scaled unit)


def test_true_torque_recovers_the_compliance_exactly(data, ident):
    # with the true geometry's torque the truth lies in the model: the compliance comes back to rounding
    # (measured 3e-13 relative), the residuals to ~1e-12 mm
    R = compliance_regressors(data.robot.gravity_torque(ident.q), JOINTS)
    res = identify(puma560().with_hayati(), ident, PoseWeights(), frames=True, joint_regressors=R,
                   regressor_names=compliance_names(JOINTS))
    assert res.success and res.regressor_names == ("c2_rad_per_Nm", "c3_rad_per_Nm")
    np.testing.assert_allclose(res.regressor_values, true_compliance(data.robot.config), rtol=1e-8)
    assert np.linalg.norm(res.residuals[:, :3], axis=1).max() < 1e-8
    assert set(res.regressor_names) <= set(res.extra["posterior"]["sd"])


def test_nominal_torque_recovers_the_compliance_and_compensates(data, fitted, ident):
    res, comp = fitted
    assert res.success, res.message
    # the practitioner's torque (nominal geometry) differs from the true one by the geometric errors: measured
    # -0.84 % and -0.20 %; 2 % leaves room, and the posterior SDs (noise from these residuals) are far smaller
    c_true = true_compliance(data.robot.config)
    np.testing.assert_allclose(res.regressor_values, c_true, rtol=0.02)
    assert np.all(res.regressor_sd > 0) and np.all(res.regressor_sd < 0.01 * c_true)
    np.testing.assert_array_equal(comp.compliance[list(JOINTS)], res.regressor_values)
    # before: residuals at p = 0 carry the sag; after, at q + R p, only the torque's geometric mismatch (~1 µm)
    assert np.linalg.norm(res.residuals[:, :3], axis=1).max() < 0.005
    assert np.linalg.norm(res.residuals_before[:, :3], axis=1).mean() > 1.0

    geometric = identify(puma560().with_hayati(), ident, PoseWeights(), frames=True)
    assert geometric.success
    test = data.subsets.test
    T, q0 = data.desired[test], data.q_nominal[test]
    out = comp.compensate(T, q0)
    kin = KinematicCalibration(geometric.robot).compensate(T, q0)
    assert out.success.all() and kin.success.all()
    # the command is the fixed point: the joints it reaches are the identified model's inverse, to 1e-11 rad
    q_eff = KinematicCalibration(res.robot).compensate(T, q0).q
    assert np.abs(comp.reached(out.q) - q_eff).max() < 1e-11
    pos, ori = evaluate(data.robot.measured_frame, T, out.q)
    pos_k, ori_k = evaluate(data.robot.measured_frame, T, kin.q)
    # measured: 0.54 µm mean / 1.0 µm max against 32 µm / 68 µm
    assert pos.max() < 0.005 and pos_k.mean() > 0.015
    assert pos.mean() < 0.1 * pos_k.mean() and ori.mean() < 0.1 * ori_k.mean()


def test_compensator_reports_a_fixed_point_that_does_not_converge(fitted, data):
    res, comp = fitted
    test = data.subsets.test[:5]
    one = CompliantCalibration(res.robot, comp.compliance, comp.torque, max_iter=1)
    out = one.compensate(data.desired[test], data.q_nominal[test])
    assert list(out.status) == ["max_iterations"] * 5 and not out.success.any()
    np.testing.assert_array_equal(out.q, data.q_nominal[test])  # a failure keeps the nominal joints


def test_unsupported_combinations_are_refused(ident):
    model = puma560().with_hayati()
    R = compliance_regressors(gravity_torque(model, ident.q, PUMA560_BODIES), JOINTS)
    for options in ({"loss": "huber"}, {"hessian": "gauss-newton"}, {"prior_sd": np.full(36, 0.01)}):
        with pytest.raises(IdentificationInputError, match="not supported"):
            identify(model, ident, frames=True, joint_regressors=R, **options)
    with pytest.raises(IdentificationInputError, match="shape"):
        identify(model, ident, frames=True, joint_regressors=R[:-1])
    with pytest.raises(IdentificationInputError, match="move no joint"):
        identify(model, ident, frames=True, joint_regressors=np.zeros_like(R))
    assert issubclass(IdentificationInputError, ValueError)


def test_without_regressors_the_results_are_unchanged():
    # the numbers the code gave before the hook (same call, same data); IPOPT's tol 1e-10 and BLAS differences
    # move them far less than the 1e-7 relative checked
    rng = np.random.default_rng(2024)
    q = np.array([0.0, -0.5, 0.5, 0.0, 0.8, 0.0]) + rng.uniform(-0.4, 0.4, (40, 6))
    meas = SimulatedRobot(SimulationConfig()).measurements(q, rng)
    res = identify(puma560().with_hayati(), meas, frames=True)
    assert res.success and res.regressor_names == () and res.regressor_values is None
    np.testing.assert_allclose(res.objective, 0.10620502591681129, rtol=1e-7)
    np.testing.assert_allclose(res.delta.ravel(), [
        -1.1451362966555658, 0.0, 0.0011395914819376384, 0.0, 1.4401089448082518, -0.0002780677030856988,
        -0.007694707764017337, -0.002862867330988722, 1.2773223127228082, 2.809598799605864, 0.014453475359314965,
        0.00313944502022193, -0.2580711665383831, -1.2776496551950598, -0.012317882716846406, 0.01797201295651161,
        0.14829682642796377, -3.493769118317651, -0.01794954327024127, 0.005297088230989292, 0.0, 0.0, 0.0, 0.0],
        rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(res.frame_errors, [
        1.2949702574722433, -1.293668988846938, -1.0761508233530692, -0.0023013742094809978, -0.002007171462829494,
        0.002562436569508488, -0.7580198856802255, 0.08345132699651377, -0.08916794540975863, 0.032393821182943976,
        -0.004607957474379718, -0.007925834225544565], rtol=1e-7, atol=1e-12)
