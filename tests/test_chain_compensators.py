"""Every compensator on a serial chain: the lift_arm fixture (a prismatic lift and seven revolute joints with
non-z axes), sub-chains of it, prismatic units, redundancy, the real-time path and the fit/save/load workflow.

The set-up of every test: the nominal chain from ``tests/data/lift_arm.urdf``; the "identified" (true) model
``nominal.with_errors(δ)`` with δ ~ N(0, 0.2 mm) per length and N(0, 1 mrad) per angle error (all ``7 n + 6``
of them: a few mm and a few mrad at the end, as a real calibration's); targets ``T = nominal.fk(q0)`` at joint
values ``q0`` in a local work area (±0.15 rad per revolute joint, ±40 mm of lift, around a centre away from the
limits and the singularities: the 1-norm condition number of the scaled Jacobian stays below ~30). So ``q0`` is
the controller's nominal inverse kinematics of ``T`` and a compensator must drive the identified model onto ``T``.

Tolerances, and why:

* a solver that iterates to its own tolerance (Levenberg-Marquardt, IPOPT, kinematic calibration) is held to
  it: 1e-9 mm / 1e-12 rad (LM, its defaults) or 1e-6 mm / 1e-9 rad (IPOPT's ``tol_mm`` / ``tol_rad``);
* Newton-Raphson with the identified Jacobian converges quadratically: after 4 iterations 1e-9 mm; with the
  nominal Jacobian (the paper's) linearly, by about the relative Jacobian error (~1e-2) per iteration from
  ~3 mm: after 4 iterations below 1e-6 mm (observed 5e-9);
* a network is an approximation: judged by how much of the error it removes on held-out poses of the area
  (pi-sigma LM to below 10 % of the error before, observed ~3 %; the paper's LMS, short training, below 50 %;
  the polynomial below 30 %, observed ~15 %);
* the real-time path computes the same formulas as the batched compensators: 1e-10 where both evaluate the same
  closed form (rounding of ~1e3-mm products), 1e-6 (rad or mm) for the optimisation, whose batched engine keeps
  a damping of 1e-9 on redundant chains that the compiled Newton steps do not have.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from invcal.compensate.base import (
    JOINT_MM_PER_RAD,
    MAX_CORRECTION_MM,
    correction_limits,
    joint_metric,
    too_large,
)
from invcal.compensate.hopfield import Hopfield, hopfield_stable_state
from invcal.compensate.hybrid import Hybrid
from invcal.compensate.newton import NewtonRaphson
from invcal.compensate.optimisation import (
    BatchedOptimisation,
    IpoptOptimisation,
    KinematicCalibration,
)
from invcal.compensate.pisigma import PiSigma
from invcal.compensate.polynomial import PolynomialCompensator
from invcal.compensate.realtime import RealtimeCompensator
from invcal.compensate.workflow import (
    WorkflowError,
    compensate_targets,
    compensated_rows,
    compensator,
    fit_compensator,
    load_compensator,
    save_compensator,
)
from invcal.identify.identification import PoseWeights
from invcal.measure.measurements import Measurements
from invcal.model.pose import pose_error
from invcal.model.urdf_import import chain_from_urdf

URDF = Path(__file__).parent / "data" / "lift_arm.urdf"
WEIGHTS = PoseWeights().diagonal()
#: Centre of the work area of each chain, as fractions of its joint ranges (±π for a continuous joint): away
#: from the limits, and (lift+5, a non-redundant arm) from its singularities.
CHAINS = {
    "lift+7": ({"tip_link": "tool0"}, [0.45] * 8),
    "arm7": ({"base_link": "torso", "tip_link": "tool0"}, [0.45] * 7),
    "lift+5": ({"tip_link": "link5"}, [0.322, 0.325, 0.618, 0.531, 0.254, 0.415]),
}


def load_chain(name):
    return chain_from_urdf(URDF, **CHAINS[name][0])


def errors(chain, seed=5, mm=0.2, rad=1e-3):
    rng = np.random.default_rng(seed)
    length = chain.error_is_length()
    return np.where(length, rng.normal(0.0, mm, length.size), rng.normal(0.0, rad, length.size))


def work_area(name, chain, count, seed=7):
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(chain.lower), chain.lower, -np.pi)
    hi = np.where(np.isfinite(chain.upper), chain.upper, np.pi)
    centre = lo + np.array(CHAINS[name][1]) * (hi - lo)
    half = np.where(chain.prismatic, 40.0, 0.15)
    return centre + rng.uniform(-1.0, 1.0, (count, chain.n)) * half


class Setup:
    def __init__(self, name, count=120):
        self.name = name
        self.nominal = load_chain(name)
        self.identified = self.nominal.with_errors(errors(self.nominal))
        self.q0 = work_area(name, self.nominal, count)
        self.T = self.nominal.fk(self.q0)

    def position_error(self, q, T=None, model=None):
        T = self.T if T is None else T
        return np.linalg.norm(pose_error(T, (model or self.identified).fk(q))[..., :3], axis=-1)

    def orientation_error(self, q):
        return np.linalg.norm(pose_error(self.T, self.identified.fk(q))[..., 3:], axis=-1)


@pytest.fixture(scope="module", params=list(CHAINS))
def setup(request):
    return Setup(request.param)


@pytest.fixture(scope="module")
def arm8():
    return Setup("lift+7", count=400)


# ------------------------------------------------------------------------------------------------ the set-up


def test_the_chains_are_what_the_tests_claim():
    assert load_chain("lift+7").joint_units == ("mm",) + ("rad",) * 7
    assert load_chain("arm7").joint_units == ("rad",) * 7
    assert load_chain("lift+5").joint_units == ("mm",) + ("rad",) * 5
    assert not np.allclose(np.abs(load_chain("lift+7").axes[4]), [0, 0, 1])  # a non-z axis


def test_the_simulated_error_is_modest_but_real(setup):
    before = setup.position_error(setup.q0)
    assert 0.3 < before.max() < 5.0  # mm: what a calibration corrects


# -------------------------------------------------------------------------------------------- Newton-Raphson


def test_newton_raphson_drives_the_identified_model_onto_the_targets(setup):
    identified = NewtonRaphson(setup.nominal, setup.identified, iterations=4, jacobian="identified")
    res = identified.compensate(setup.T, setup.q0)
    assert res.success.all(), res.counts()
    assert setup.position_error(res.q).max() < 1e-9
    assert setup.orientation_error(res.q).max() < 1e-12
    paper = NewtonRaphson(setup.nominal, setup.identified, iterations=4).compensate(setup.T, setup.q0)
    assert paper.success.all()
    assert setup.position_error(paper.q).max() < 1e-6
    np.testing.assert_allclose(paper.residual, pose_error(setup.T, setup.identified.fk(paper.q)), atol=1e-12)


def test_a_redundant_newton_step_is_the_least_norm_one(arm8):
    """One step: ``J dq = dx`` exactly (to first order the whole error goes), and ``W dq`` has no component in
    the null space of ``J W^-1`` (the least ``|W dq|``, a prismatic mm counting as 1/500 rad)."""
    s = arm8
    res = NewtonRaphson(s.nominal, s.identified, iterations=1).compensate(s.T, s.q0)
    J = s.nominal.jacobian(s.q0)
    dx = pose_error(s.T, s.identified.fk(s.q0))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", J, res.dq), dx, atol=1e-10)
    w = joint_metric(s.nominal)
    A = J / w
    u = res.dq * w
    _, _, Vt = np.linalg.svd(A)
    null = Vt[:, 6:, :]  # (N, 2, 8): the two null directions of a 6 x 8 Jacobian
    assert np.abs(np.einsum("nkj,nj->nk", null, u)).max() < 1e-12 * np.abs(u).max() * 1e3


def test_newton_raphson_flags_a_singular_redundant_jacobian():
    chain = load_chain("lift+7")
    q = work_area("lift+7", chain, 1)
    A = chain.jacobian(q)[0]
    # a 6 x 8 matrix with a zero singular value: the pseudo-inverse is NaN, the point near_singular
    from invcal.compensate.newton import condition_number_1, pseudo_inverse_each

    A[:, :] = 0.0
    A[0, 0] = 1.0
    plus = pseudo_inverse_each(A[None])
    assert np.isinf(condition_number_1(A[None], plus)).all()


# ---------------------------------------------------------------------------------------------- prismatic units


def test_a_prismatic_correction_is_in_mm_and_bounded_in_mm():
    """On lift+5 (six joints: the solution is unique) a 10 mm lift offset error is corrected by exactly -10 mm of
    lift: 40 times the 0.25 rad bound of a revolute joint, within the 25 mm one of a prismatic joint."""
    chain = load_chain("lift+5")
    delta = np.zeros(chain.n_kinematic)
    delta[chain.offset_index()[0]] = 10.0  # lift.doffset_mm
    identified = chain.with_errors(delta)
    q0 = work_area("lift+5", chain, 20)
    T = chain.fk(q0)
    for comp in (NewtonRaphson(chain, identified, iterations=3, jacobian="identified"),
                 Hopfield(chain, identified, Q=WEIGHTS, iterations=3), KinematicCalibration(identified)):
        res = comp.compensate(T, q0)
        assert res.success.all(), (type(comp).__name__, res.counts())
        np.testing.assert_allclose(res.dq[:, 0], -10.0, atol=1e-6)  # mm
        np.testing.assert_allclose(res.dq[:, 1:], 0.0, atol=1e-8)  # rad
    # a bound of 5 mm refuses it; the revolute bound does not apply to the lift
    for comp in (NewtonRaphson(chain, identified, iterations=3, max_correction_mm=5.0),
                 Hopfield(chain, identified, Q=WEIGHTS, iterations=3, max_correction_mm=5.0)):
        res = comp.compensate(T, q0)
        assert set(res.status) == {"correction_too_large"}
        np.testing.assert_array_equal(res.q, q0)


def test_correction_limits_are_per_joint_unit():
    chain = load_chain("lift+7")
    limits = correction_limits(chain)
    assert limits[0] == MAX_CORRECTION_MM and np.all(limits[1:] == 0.25)
    dq = np.zeros((3, chain.n))
    dq[0, 0] = 20.0  # 20 mm of lift: fine
    dq[1, 1] = 0.3  # 0.3 rad: too large
    dq[2, 0] = np.nan
    assert too_large(dq, limits).tolist() == [False, True, False]
    w = joint_metric(chain)
    assert w[0] == 1.0 / JOINT_MM_PER_RAD and np.all(w[1:] == 1.0)


# --------------------------------------------------------------------------------------------------- Hopfield


def test_hopfield_stable_state_is_the_newton_step_on_a_chain(setup):
    """The stable state with Λ = 0 and equal rates per unit is the (least-norm) Newton-Raphson step, on every
    chain: on the redundant ones H = J^T Q J is singular and the modal solution gives it."""
    hop = Hopfield(setup.nominal, setup.identified, Q=WEIGHTS, iterations=1).compensate(setup.T, setup.q0)
    nr = NewtonRaphson(setup.nominal, setup.identified, iterations=1).compensate(setup.T, setup.q0)
    assert hop.success.all() and nr.success.all()
    np.testing.assert_allclose(hop.dq, nr.dq, atol=1e-10)
    many = Hopfield(setup.nominal, setup.identified, Q=WEIGHTS, iterations=4).compensate(setup.T, setup.q0)
    assert setup.position_error(many.q).max() < 1e-6


def test_a_redundant_hopfield_never_takes_a_rounding_cholesky(arm8):
    """A rank-deficient H can pass the Cholesky pivot test by rounding; a structurally singular one (more
    joints than weighted pose components, Λ = 0) always takes the modal solution: finite, least-norm."""
    s = arm8
    J = s.nominal.jacobian(s.q0)
    dx = pose_error(s.T, s.identified.fk(s.q0))
    dq = hopfield_stable_state(J, dx, WEIGHTS, 0.0, 1e6)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", J, dq), dx, atol=1e-9)
    least = np.einsum("nij,nj->ni", np.linalg.pinv(J), dx)  # equal rates: the plain least-norm state
    np.testing.assert_allclose(dq, least, atol=1e-9)


def test_hopfield_scales_scalar_rates_and_regularisation_per_joint_unit():
    chain = load_chain("lift+7")
    hop = Hopfield(chain, chain, Lam=0.5, mu=1e6)
    Lam, mu = hop.circuit()
    w = joint_metric(chain)
    np.testing.assert_allclose(Lam, 0.5 * w**2)
    np.testing.assert_allclose(mu, 1e6 / w**2)
    given = Hopfield(chain, chain, Lam=np.arange(8.0), mu=np.ones(8))
    np.testing.assert_array_equal(given.circuit()[0], np.arange(8.0))
    arm = load_chain("arm7")
    assert Hopfield(arm, arm, Lam=0.5).circuit() == (0.5, 1e6)  # no prismatic joint: as given


def test_hopfield_with_regularisation_on_a_redundant_chain(arm8):
    s = arm8
    res = Hopfield(s.nominal, s.identified, Q=WEIGHTS, Lam=1.0, iterations=6).compensate(s.T, s.q0)
    assert res.success.all()
    assert s.position_error(res.q).max() < 1e-3  # the regularisation slows it; six iterations still get there


# ------------------------------------------------------------------------------------------------ optimisation


def test_batched_optimisation_and_kinematic_calibration_reach_the_targets(setup):
    for comp in (BatchedOptimisation(setup.identified), KinematicCalibration(setup.identified)):
        res = comp.compensate(setup.T, setup.q0)
        assert res.success.all(), res.counts()
        assert setup.position_error(res.q).max() < 1e-9
        assert setup.orientation_error(res.q).max() < 1e-12


def test_ipopt_reaches_the_targets_and_picks_the_least_norm_correction(setup):
    q0, T = setup.q0[:25], setup.T[:25]
    ipopt = IpoptOptimisation(setup.identified).compensate(T, q0)
    assert ipopt.success.all(), ipopt.counts()
    assert setup.position_error(ipopt.q, T).max() < 1e-6
    lm = BatchedOptimisation(setup.identified).compensate(T, q0)
    w = joint_metric(setup.nominal)
    ratio = np.linalg.norm(lm.dq * w, axis=1) / np.linalg.norm(ipopt.dq * w, axis=1)
    if setup.nominal.n > 6:
        # IPOPT: the nearest solution exactly; LM's damped steps: the least-norm one to first order (0.03 %)
        assert np.all(ratio > 1.0 - 1e-6) and np.all(ratio < 1.01)
    else:
        np.testing.assert_allclose(lm.dq, ipopt.dq, atol=1e-6)  # one solution


def test_measurement_based_optimisation_on_a_chain(arm8):
    """The nominal model anchored by the pose measured at q0 (the identified model as the real robot): what is
    left is how much the model error changes over the correction, ~1e-2 of it."""
    s = arm8
    res = BatchedOptimisation(s.nominal).compensate(s.T, s.q0, s.identified.fk(s.q0))
    assert res.success.all()
    before, after = s.position_error(s.q0), s.position_error(res.q)
    assert after.max() < 0.02 * before.max()


# ------------------------------------------------------------------------------------------------- the networks


@pytest.fixture(scope="module")
def learnt(arm8):
    """Kinematic-calibration corrections of 400 poses: 300 to learn from, 100 held out."""
    kin = KinematicCalibration(arm8.identified).compensate(arm8.T, arm8.q0)
    assert kin.success.all()
    return kin.dq, slice(0, 300), slice(300, 400)


def test_pisigma_learns_corrections_of_a_chain_with_a_prismatic_joint(arm8, learnt):
    dq, train, test = learnt
    s = arm8
    before = s.position_error(s.q0[test], s.T[test]).mean()
    for net, share in ((PiSigma(training="lm", epochs=200, ridge=0.1), 0.1), (PiSigma(epochs=300), 0.5)):
        net.fit(s.q0[train], dq[train], joint_units=s.nominal.joint_units)
        assert net.input_units_ == s.nominal.joint_units
        res = net.compensate(s.T[test], s.q0[test])
        assert res.success.all()
        assert s.position_error(res.q, s.T[test]).mean() < share * before, net.training
    # the lift is encoded linearly: its training range onto [-1, 1]
    x = net._encode(s.q0[train])[:, 0]
    assert x.min() == pytest.approx(-1.0) and x.max() == pytest.approx(1.0)
    # the lift's correction is learnt in mm (its output scale the RMS of the mm targets)
    assert net.output_scale_[0] == pytest.approx(np.sqrt(np.mean(dq[train, 0] ** 2)))


def test_pisigma_saves_and_loads_its_joint_units(arm8, learnt, tmp_path):
    dq, train, test = learnt
    net = PiSigma(training="lm", epochs=30).fit(arm8.q0[train], dq[train], joint_units=arm8.nominal.joint_units)
    net.save(tmp_path / "net.json")
    data = json.loads((tmp_path / "net.json").read_text())
    assert data["input_units"] == ["mm"] + ["rad"] * 7
    back = PiSigma.load(tmp_path / "net.json")
    np.testing.assert_array_equal(back.predict(arm8.q0[test]), net.predict(arm8.q0[test]))
    np.testing.assert_allclose(back.predict(arm8.q0[test]), back.predict_reference(arm8.q0[test]), atol=1e-12)
    data["input_range_mm"][0] = 0.0
    with pytest.raises(ValueError, match="input_range_mm"):
        PiSigma.from_dict(data)


def test_polynomial_fits_every_joint_of_a_chain(arm8, learnt):
    dq, train, test = learnt
    s = arm8
    poly = PolynomialCompensator(order=2).fit(s.q0[train], dq[train], joint_units=s.nominal.joint_units)
    assert poly.groups_ == ((0, 1, 2), (3, 4, 5), (6, 7))  # every joint's correction is fitted
    res = poly.compensate(s.T[test], s.q0[test])
    before = s.position_error(s.q0[test], s.T[test]).mean()
    assert s.position_error(res.q, s.T[test]).mean() < 0.3 * before
    assert PolynomialCompensator().fit(np.zeros((90, 6)) + np.arange(90)[:, None] * 1e-2,
                                       np.zeros((90, 6))).groups_ == ((0, 1, 2), (3, 4, 5))  # the Puma's split
    with pytest.raises(ValueError, match="disjoint"):
        PolynomialCompensator(groups=((0, 1), (1, 2))).fit(s.q0[train], dq[train])


def test_hybrid_learns_what_the_identified_chain_leaves(arm8):
    """The real robot = the identified model plus further small errors; the hybrid's network learns the
    corrections the identified model misses, and beats kinematic calibration alone on held-out poses."""
    s = arm8
    truth = s.identified.with_errors(errors(s.nominal, seed=9, mm=0.05, rad=2e-4))
    targets = KinematicCalibration(truth).compensate(s.T, s.q0).dq
    train, test = slice(0, 300), slice(300, 400)
    hybrid = Hybrid(KinematicCalibration(s.identified),
                    PiSigma(hidden=2, training="lm", epochs=100, ridge=0.3)).fit(s.T[train], s.q0[train],
                                                                                 targets[train])
    assert hybrid.network_.input_units_ == s.nominal.joint_units
    res = hybrid.compensate(s.T[test], s.q0[test])
    alone = KinematicCalibration(s.identified).compensate(s.T[test], s.q0[test])
    err = s.position_error(res.q, s.T[test], truth).mean()
    assert err < 0.5 * s.position_error(alone.q, s.T[test], truth).mean()


# ----------------------------------------------------------------------------------------------- real time


@pytest.fixture(scope="module")
def fitted(arm8, learnt):
    dq, train, _ = learnt
    s = arm8
    units = s.nominal.joint_units
    hybrid = Hybrid(KinematicCalibration(s.identified), PiSigma(hidden=2, training="lm", epochs=30))
    return {
        "kinematic": KinematicCalibration(s.identified),
        "optimisation": BatchedOptimisation(s.identified),
        "newton": NewtonRaphson(s.nominal, s.identified, iterations=2),
        "hopfield": Hopfield(s.nominal, s.identified, Q=WEIGHTS, iterations=2),
        "pisigma_lm": PiSigma(training="lm", epochs=30).fit(s.q0[train], dq[train], joint_units=units),
        "pisigma_lms": PiSigma(epochs=20).fit(s.q0[train], dq[train], joint_units=units),
        "polynomial": PolynomialCompensator(order=2).fit(s.q0[train], dq[train], joint_units=units),
        "hybrid": hybrid.fit(s.T[train], s.q0[train], dq[train]),
    }


@pytest.mark.parametrize("method", ["kinematic", "optimisation", "newton", "hopfield", "pisigma_lm", "pisigma_lms",
                                    "polynomial", "hybrid"])
def test_realtime_path_on_a_redundant_chain_is_the_batched_answer_and_fast(arm8, fitted, method):
    s = arm8
    comp = fitted[method]
    measured = method == "optimisation"
    fast = RealtimeCompensator(comp, measured=measured)
    poses = range(300, 330)
    M = s.identified.fk(s.q0)
    extra = (M[300:330],) if measured else ()
    batched = comp.compensate(s.T[300:330], s.q0[300:330], *extra)
    tol = 1e-6 if method in ("kinematic", "optimisation", "hybrid") else 1e-10
    for k, i in enumerate(poses):
        one = fast(s.T[i], s.q0[i], M[i] if measured else None)
        assert one.fast, (method, one.status)
        assert one.success and one.status == batched.status[k]
        np.testing.assert_allclose(one.q, batched.q[k], atol=tol)


def test_realtime_path_on_a_square_mixed_unit_chain():
    s = Setup("lift+5", count=10)
    comps = [NewtonRaphson(s.nominal, s.identified, iterations=2), Hopfield(s.nominal, s.identified, Q=WEIGHTS),
             KinematicCalibration(s.identified)]
    for comp in comps:
        fast = RealtimeCompensator(comp)
        batched = comp.compensate(s.T, s.q0)
        for i in range(10):
            one = fast(s.T[i], s.q0[i])
            assert one.fast and one.success
            np.testing.assert_allclose(one.q, batched.q[i], atol=1e-8)


def test_realtime_falls_back_to_the_batched_answer_beyond_its_bounds(arm8):
    """A Newton-Raphson correction of the lift above a (tiny) mm bound: the compiled path does not accept it, the
    batched compensator refuses it."""
    s = arm8
    comp = NewtonRaphson(s.nominal, s.identified, iterations=2, max_correction_mm=1e-6)
    fast = RealtimeCompensator(comp)
    one = fast(s.T[0], s.q0[0])
    assert not one.fast and one.status == "correction_too_large"
    np.testing.assert_array_equal(one.q, s.q0[0])


# -------------------------------------------------------------------------------------------------- workflow


@pytest.fixture(scope="module")
def saved(arm8, tmp_path_factory):
    d = tmp_path_factory.mktemp("chain_workflow")
    s = arm8
    s.identified.renamed("lift_arm_identified").save(d / "identified.toml")
    from invcal.model.robotfile import load_robot

    identified = load_robot(d / "identified.toml")
    np.testing.assert_allclose(identified.fk(s.q0[:5]), s.identified.fk(s.q0[:5]), atol=1e-9)
    meas = Measurements(s.q0[:300], identified.fk(s.q0[:300]), tuple(str(k) for k in range(300)), "simulated",
                        True, joint_units=s.nominal.joint_units)
    return d, identified, meas


@pytest.mark.parametrize("method", ["pisigma", "hybrid"])
def test_fit_save_and_load_a_compensator_for_a_chain(arm8, saved, method):
    d, identified, meas = saved
    s = arm8
    doc = fit_compensator(method, s.nominal, identified, d / "identified.toml", meas, epochs=40)
    assert doc["joint_units"] == ["mm"] + ["rad"] * 7 and doc["rows_used"] == 300
    save_compensator(doc, d / f"{method}.json")
    net = load_compensator(d / f"{method}.json", method, d / "identified.toml", 8, s.nominal.joint_units)
    comp = compensator(method, s.nominal, identified, net)
    res = compensate_targets(comp, identified, s.T[300:], s.q0[300:], tuple(f"t{k}" for k in range(100)))
    assert np.isin(res.status, ("ok", "converged")).mean() > 0.9
    before = s.position_error(s.q0[300:], s.T[300:], identified).mean()
    ok = np.isin(res.status, ("ok", "converged"))
    assert s.position_error(res.q[ok], s.T[300:][ok], identified).mean() < 0.5 * before
    with pytest.raises(WorkflowError, match="joint_units.*prismatic|joint 1 of the robot is in rad"):
        load_compensator(d / f"{method}.json", method, d / "identified.toml", 8, ("rad",) * 8)


@pytest.mark.parametrize("method", ["kinematic", "optimisation", "newton", "hopfield"])
def test_compensated_rows_carry_the_joint_units(arm8, saved, method):
    _, identified, _ = saved
    s = arm8
    comp = compensator(method, s.nominal, identified, iterations=4)
    res = compensate_targets(comp, identified, s.T[:20], s.q0[:20], tuple(f"t{k}" for k in range(20)))
    assert set(res.status) <= {"ok", "converged"}, res.status
    assert np.nanmax(res.predicted[:, :3]) < 1e-6
    rows = compensated_rows(res)
    assert {"q1_mm", "q1_nominal_mm", "dq1_mm", "q2_rad", "dq8_rad"} <= set(rows[0])
    assert not {"q1_rad", "dq1_rad"} & set(rows[0])
    np.testing.assert_allclose([r["q1_mm"] for r in rows], res.q[:, 0])
