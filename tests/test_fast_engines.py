"""The fast engines against their references (no timing here: benchmarks/run.py measures speed).

* chunked kinematics against one sweep (bit for bit);
* the batched Cholesky solve against least squares, with per-point failure;
* the Hopfield stable state (Cholesky route) against the modal route;
* pi-sigma's folded-matrix inference against the unit-by-unit definition;
* the 1-norm condition number against numpy's;
* the real-time single-pose path against every batched compensator,
  statuses included, on the test poses and along the wrist-singular path.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import area_targets

from invcal import puma560
from invcal.compensate.hopfield import _modes, hopfield_stable_state
from invcal.compensate.linalg import spd_solve
from invcal.compensate.newton import NewtonRaphson, condition_number_1
from invcal.compensate.pisigma import PiSigma, wrap_angle
from invcal.compensate.realtime import OnePose, RealtimeCompensator
from invcal.measure.paths import singular_path
from invcal.model import compiled, kinematics
from invcal.study import pipeline

EPS = np.finfo(float).eps
ROOT = Path(__file__).resolve().parents[1]


def test_chunked_kinematics_equal_one_sweep(monkeypatch, rng):
    robot = puma560().with_hayati().with_errors(np.r_[rng.normal(0, 1e-3, 24), rng.normal(0, 1e-2, 12)])
    q = rng.uniform(-3, 3, (5, 11, 6))
    whole = (robot.fk(q), robot.jacobian(q), robot.identification_jacobian(q, frames=True), *robot.fk_jacobian(q))
    monkeypatch.setattr(kinematics, "CHUNK", 7)  # 55 points in 8 chunks of 7 (the last 6)
    assert [s.stop - s.start for s in kinematics.chunks(55)] == [7] * 7 + [6]
    parts = (robot.fk(q), robot.jacobian(q), robot.identification_jacobian(q, frames=True), *robot.fk_jacobian(q))
    for a, b in zip(whole, parts):
        np.testing.assert_array_equal(a, b)  # the same arithmetic per point, whatever the chunks


def test_spd_solve_matches_least_squares_and_flags_singular_points(rng):
    n, N = 6, 200
    J = rng.normal(size=(N, 8, n))
    J[7, :, 5] = J[7, :, 4]  # exactly singular normal matrix
    H = np.swapaxes(J, 1, 2) @ J
    b = rng.normal(size=(N, n))
    x, ok = spd_solve(H, b)
    assert ok.sum() == N - 1 and not ok[7] and np.isnan(x[7]).all()
    ref = np.linalg.solve(H[ok], b[ok][..., None])[..., 0]
    # cond(H) of these Gaussian 8 x 6 factors stays below ~1e4: LU and Cholesky agree to ~eps cond
    np.testing.assert_allclose(x[ok], ref, rtol=0, atol=1e-10 * np.abs(ref).max())
    # batch shape kept
    x2, ok2 = spd_solve(H[:12].reshape(3, 4, n, n), b[:12].reshape(3, 4, n))
    assert x2.shape == (3, 4, n) and ok2.shape == (3, 4)


def test_hopfield_stable_state_routes_per_point(rng):
    robot = puma560()
    q = rng.uniform(robot.lower, robot.upper, (300, 6))
    q[::50, 4] = 0.0  # the exactly singular wrist (joints 4 and 6 aligned)
    J, dx = robot.jacobian(q), rng.normal(size=(300, 6))
    Q, mu = np.ones(6), np.array([1e6, 2e6, 1e6, 5e5, 1e6, 1e6])
    fast = hopfield_stable_state(J, dx, Q, 0.0, mu)
    s, V, c, r, null = _modes(J, dx, Q, 0.0, mu)
    modal = r * np.einsum("...ij,...j->...i", V, np.where(null, 0.0, 1.0 / np.where(null, 1.0, s)) * c)
    singular = null.any(axis=1)
    assert singular[::50].all()
    # the singular points take the modal route itself: identical
    np.testing.assert_array_equal(fast[singular], modal[singular])
    # the others: both solve H dq = I; they agree to eps cond(H) (cond(H) up to ~1e10 over random
    # configurations with Q = I in mm and rad), so the check is relative to cond(H)
    H = np.swapaxes(J, 1, 2) @ J
    cond = np.linalg.cond(H[~singular])
    rel = np.abs(fast[~singular] - modal[~singular]).max(axis=1) / np.abs(modal[~singular]).max(axis=1)
    assert np.all(rel <= 1e-14 * cond)


def test_wrap_angle_is_half_open_at_minus_pi():
    v = np.array([np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 0.0, 7.0, -7.0])
    np.testing.assert_allclose(wrap_angle(v), [np.pi, np.pi, np.pi, np.pi, 0.0, 7.0 - 2 * np.pi, 2 * np.pi - 7.0],
                               atol=4 * EPS * 10)
    w = wrap_angle(np.random.default_rng(1).uniform(-50, 50, 10_000))
    assert np.all((w > -np.pi) & (w <= np.pi))


@pytest.mark.parametrize("training", ["lm", "lms"])
def test_pisigma_matrix_inference_equals_the_definition(training, rng):
    q = rng.uniform(-2, 2, (144, 6))
    dq = 0.01 * np.sin(q @ rng.normal(size=(6, 6)))
    net = PiSigma(training=training, epochs=20, ridge=0.1 if training == "lm" else 0.0).fit(q, dq)
    q_test = rng.uniform(-4, 4, (3, 500, 6))
    fast, ref = net.predict(q_test), net.predict_reference(q_test)
    assert fast.shape == (3, 500, 6)
    # the same sums in another order: rounding only
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-13 * np.abs(ref).max())


def test_condition_number_1_is_numpys(rng):
    A = rng.normal(size=(50, 6, 6))
    np.testing.assert_allclose(condition_number_1(A, np.linalg.inv(A)), np.linalg.cond(A, 1), rtol=1e-10)
    assert condition_number_1(A[:1], np.full((1, 6, 6), np.nan))[0] == np.inf


@pytest.fixture(scope="module")
def calibration():
    return pipeline.run(1996, quick=True)


#: Table 3's methods with a real-time form (the scikit-learn, compliance and re-encoded polynomial
#: baselines have none: ``RealtimeCompensator`` refuses them with a TypeError, tested below).
REALTIME = ("kinematic_calibration", "optimisation", "pisigma", "pisigma_lms", "pisigma_ridge", "hopfield",
            "newton_raphson", "hybrid", "polynomial", "kinematic_calibration_frames")


@pytest.mark.parametrize("method", REALTIME)
def test_realtime_path_returns_what_the_batched_compensator_returns(calibration, method):
    cal = calibration
    idx = cal.data.subsets.test
    # Table 3's optimisation is IPOPT's; the real-time path is that of the fast engine (batched LM)
    comp = cal.fast_optimisation if method == "optimisation" else cal.compensators[method]
    T, q0, M = cal.data.desired[idx], cal.data.q_nominal[idx], cal.data.measurements.T[idx]
    ref = comp.compensate(T, q0, M) if method == "optimisation" else comp.compensate(T, q0)
    fast = RealtimeCompensator(comp)
    out = [fast(T[k], q0[k], M[k]) for k in range(idx.size)]
    assert all(isinstance(o, OnePose) and len(o) == len(OnePose._fields) for o in out)  # made without __new__
    assert all(o.fast for o in out)  # every test pose is one the compiled expression accepts
    assert [o.status for o in out] == list(ref.status)
    # networks: the same formula, rounding only; Newton-type methods: both iterate to 1e-9 mm,
    # which pins the joints to ~1e-12 rad (1e-9 mm over ~500 mm lever arms, or the wrist's 1e-12 rad)
    tol = 1e-13 if method.startswith(("pisigma", "polynomial")) else 1e-10
    np.testing.assert_allclose(np.array([o.q for o in out]), ref.q, rtol=0, atol=tol)


@pytest.mark.parametrize("method", sorted(set(pipeline.METHODS[1:]) - set(REALTIME)))
def test_realtime_path_refuses_a_compensator_it_has_no_form_for(calibration, method):
    with pytest.raises(TypeError, match="no real-time form"):
        RealtimeCompensator(calibration.compensators[method])


@pytest.mark.parametrize("method", ["newton_raphson", "hopfield"])
def test_realtime_path_hands_singular_poses_to_the_batched_compensator(calibration, method):
    comp = calibration.compensators[method]
    q0 = singular_path(41)
    T = puma560().fk(q0)
    ref = comp.compensate(T, q0)
    fast = RealtimeCompensator(comp)
    out = [fast(T[k], q0[k]) for k in range(len(q0))]
    assert [o.status for o in out] == list(ref.status)
    assert (~ref.success).sum() >= 3  # the path does reach the refused poses
    assert not any(o.fast for o, ok in zip(out, ref.success) if not ok)
    good = ref.success
    np.testing.assert_allclose(np.array([o.q for o in out])[good], ref.q[good], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(np.array([o.q for o in out])[~good], q0[~good])


def test_realtime_rejects_bad_calls(calibration):
    opt = RealtimeCompensator(calibration.fast_optimisation)
    T, q0 = calibration.data.desired[0], calibration.data.q_nominal[0]
    with pytest.raises(ValueError, match="T_measured"):
        opt(T, q0)
    with pytest.raises(ValueError, match=r"q0 \(6,\)"):
        opt(T, q0[:5], T)
    with pytest.raises(ValueError, match="measured=True applies"):
        RealtimeCompensator(calibration.compensators["pisigma"], measured=True)
    nr = RealtimeCompensator(NewtonRaphson(puma560(), calibration.ident_paper.robot))
    nan = nr(T, np.full(6, np.nan))  # not finite: the batched compensator's own check decides
    assert not nan.fast
    hop = RealtimeCompensator(calibration.compensators["hopfield"])
    nan = hop(T, np.full(6, np.nan))  # a NaN row fails alone, with its reason, and raises nothing
    assert not nan.fast and not nan.success and nan.status == "not_finite"


def test_benchmark_script_writes_its_table(tmp_path):
    out = tmp_path / "bench.csv"
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "run.py"), "--quick", "--tasks",
                           "fk_jacobian,hopfield", "--out", str(out)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    frame = pd.read_csv(out)
    assert list(frame.columns[:5]) == ["task", "method", "points", "us_per_point", "max_residual_mm"]
    assert set(frame.method) == {"invcal_batched", "invcal_compiled", "invcal_compiled_out", "invcal_compiled_casadi",
                                 "pinocchio_loop", "invcal_stable_state", "invcal_modal",
                                 "cvxpy_clarabel_loop"}
    # the engines agree with their references (values, not times)
    assert frame.set_index("method").max_residual_mm["invcal_batched"] < 1e-9
    assert frame.set_index("method").max_residual_mm["invcal_compiled"] < 1e-9  # against the numpy engine
    assert frame.set_index("method").max_residual_mm["invcal_compiled_casadi"] < 1e-9
    assert (out.with_suffix(".json")).exists() and (out.with_suffix(".md")).exists()


def test_realtime_optimisation_with_position_only_weights_is_the_batched_solution(calibration):
    """Balance 0 weighs position only: the square Newton iteration does not solve that problem, so every pose
    goes to the batched solver and the answers are identical."""
    from invcal.compensate.optimisation import BatchedOptimisation
    from invcal.identify.identification import PoseWeights

    comp = BatchedOptimisation(calibration.ident_paper.robot, PoseWeights(0.0))
    fast = RealtimeCompensator(comp, measured=False)
    T, q0 = calibration.data.desired[:5], calibration.data.q_nominal[:5]
    batched = comp.compensate(T, q0)
    for k in range(5):
        one = fast(T[k], q0[k])
        assert not one.fast and one.status == batched.status[k]
        np.testing.assert_array_equal(one.q, batched.q[k])


def _poses(cal, method, scale=0.0, seed=0):
    """``(comp, calls, ref)``: a Newton-type compensator, its test poses as per-call arguments (starts
    ``scale`` rad off the nominal joints) and the batched compensator's answers."""
    idx = cal.data.subsets.test
    T, M = cal.data.desired[idx], cal.data.measurements.T[idx]
    q0 = cal.data.q_nominal[idx] + scale * np.random.default_rng(seed).standard_normal((idx.size, 6))
    if method == "optimisation":  # measurement-based: each call takes the measured pose
        comp = cal.fast_optimisation
        return comp, [(T[k], q0[k], M[k]) for k in range(idx.size)], comp.compensate(T, q0, M)
    comp = cal.compensators[method]
    return comp, [(T[k], q0[k]) for k in range(idx.size)], comp.compensate(T, q0)


@pytest.mark.parametrize("method", ["kinematic_calibration", "optimisation", "hybrid"])
def test_realtime_retry_goes_on_from_where_the_first_expression_stopped(calibration, method):
    """One step, then three in the retry, is four steps in one expression: the same poses accepted with the
    same joints (the same operations in the same order; 1e-14 rad allows the compiler another association),
    which are the batched compensator's."""
    comp, calls, ref = _poses(calibration, method)
    split = RealtimeCompensator(comp, newton_steps=1, retry_steps=3)
    whole = RealtimeCompensator(comp, newton_steps=4, retry_steps=0)
    out_split, out_whole = [split(*a) for a in calls], [whole(*a) for a in calls]
    # one step from a few mm off leaves about 1e-3 mm: every pose goes on to the retry
    assert split.retries == len(calls) and whole.retries == 0
    assert all(o.fast for o in out_split) and all(o.fast for o in out_whole)
    np.testing.assert_allclose(np.array([o.q for o in out_split]), np.array([o.q for o in out_whole]), rtol=0,
                               atol=1e-14)
    assert [o.status for o in out_split] == list(ref.status)
    # both iterate to 1e-9 mm, which pins the joints to ~1e-12 rad (as in the test above)
    np.testing.assert_allclose(np.array([o.q for o in out_split]), ref.q, rtol=0, atol=1e-10)


@pytest.mark.parametrize("scale", [0.05, 0.3])
def test_realtime_retry_from_far_starts_gives_the_batched_answer(calibration, scale):
    """Starts 0.05 and 0.3 rad off the nominal joints: the poses the two expressions accept have the batched
    compensator's joints (not another solution of the same pose), the others are its own answers."""
    comp, calls, ref = _poses(calibration, "kinematic_calibration", scale, seed=1)
    fast = RealtimeCompensator(comp)
    out = [fast(*a) for a in calls]
    accepted = np.array([o.fast for o in out])
    first = RealtimeCompensator(comp, retry_steps=0)
    by_first = np.array([first(*a).fast for a in calls])
    assert (accepted & ~by_first).any()  # the retry's own answers are among those checked below
    assert not (by_first & ~accepted).any()
    assert [o.status for o in out] == list(ref.status)
    q = np.array([o.q for o in out])
    np.testing.assert_allclose(q[accepted], ref.q[accepted], rtol=0, atol=1e-10)
    np.testing.assert_array_equal(q[~accepted], ref.q[~accepted])


def _newton_paths(robot, T, q0, steps):
    """``(flags, costs, within)``: ``newton_solve``'s ``converged`` and ``more`` for ``steps`` steps in one
    expression, and, from one-step calls chained in numpy, the cost ``Σ w e²`` and the tolerance test at
    each iterate ``0 .. steps`` (lists of ``(N,)`` arrays)."""
    import casadi as ca

    from invcal import pose_error
    from invcal.compensate.realtime import newton_solve
    from invcal.compensate.solvers import WEIGHTS

    N = len(T)
    Tv, q0s = ca.SX.sym("T", 16), ca.SX.sym("q0", 6)

    def mapped(k):
        out = newton_solve(robot, ca.reshape(Tv, 4, 4).T, q0s, k, 1e-9, 1e-12)
        return ca.Function("newton", [Tv, q0s], list(out)).map(N)

    T16 = T.reshape(N, 16).T
    q_last, converged, more = (np.array(x) for x in mapped(steps)(T16, q0.T))
    one, qs = mapped(1), [q0]
    for _ in range(steps):
        qs.append(np.array(one(T16, qs[-1].T)[0]).T)
    # the chained steps are the expression's path (the same operations; 1e-12 rad allows another association)
    np.testing.assert_allclose(qs[-1][np.isfinite(qs[-1])], q_last.T[np.isfinite(qs[-1])], rtol=0, atol=1e-12)
    converged, more = converged[0], more[0]
    errors = [pose_error(T, robot.fk(q)) for q in qs]
    costs = [np.sum(np.array(WEIGHTS) * e**2, axis=1) for e in errors]
    within = [(np.linalg.norm(e[:, :3], axis=1) < 1e-9) & (np.linalg.norm(e[:, 3:], axis=1) < 1e-12) for e in errors]
    return (converged, more), costs, within


def test_newton_steps_are_accepted_only_along_a_descending_path(rng):
    """Three steps from starts 0.3 to 1.5 rad off: ``converged`` and ``more`` against the rule computed in
    numpy from the chained iterates: every step lowers the cost or ends within the tolerances (``more``:
    and the last iterate is outside them). Paths where one step alone rises are among them, for each step."""
    robot = puma560()
    q_true = rng.uniform(-1.0, 1.0, (400, 6))
    T = robot.fk(q_true)
    q0 = q_true + rng.uniform(0.3, 1.5, (400, 1)) * rng.standard_normal((400, 6))
    (converged, more), costs, within = _newton_paths(robot, T, q0, 3)
    fell = [costs[k + 1] <= costs[k] for k in range(3)]
    ok = [f | w for f, w in zip(fell, within[1:])]  # the rule, step by step
    descended = np.all(ok, axis=0)
    # leave out points where a step's two costs agree to within their rounding (either verdict is right
    # there): an error component e carries about 2e-13 mm (positions of ~1e3 mm) or 1e-16 rad, so the cost
    # Σ w e² about 1e-12 (c + √c) at most
    clear = np.all([np.abs(costs[k + 1] - costs[k]) > 1e-12 * (costs[k] + np.sqrt(costs[k])) for k in range(3)],
                   axis=0)
    assert clear.mean() > 0.95
    # each step alone breaking the rule, the others keeping it (so a check of some steps only, or of the
    # whole path's descent, fails here)
    for k in range(3):
        alone = ~ok[k] & np.all([ok[j] for j in range(3) if j != k], axis=0) & clear
        assert alone.sum() >= 5, k
    assert (descended & clear).sum() >= 20 and (~descended & clear).sum() >= 20
    np.testing.assert_array_equal(converged[clear], (descended & within[3])[clear])
    np.testing.assert_array_equal(more[clear], (descended & ~within[3])[clear])


def test_newton_steps_within_the_tolerances_may_raise_the_cost_by_rounding():
    """From the nominal joints, six steps: past convergence the cost goes up and down at rounding level
    (seen in numpy below); those steps end within the tolerances, so every point is still accepted."""
    from invcal.model.puma560 import puma560_actual

    robot = puma560_actual()
    T, q0 = area_targets(robot, 300, seed=2)
    (converged, more), costs, within = _newton_paths(robot, T, q0, 6)
    rose_within = np.any([(costs[k + 1] > costs[k]) & within[k + 1] for k in range(6)], axis=0)
    assert rose_within.sum() >= 10
    assert converged.all() and not more.any()


def test_realtime_retry_is_for_newton_steps_only(calibration):
    assert RealtimeCompensator(calibration.compensators["pisigma"]).retry_function is None
    hybrid = calibration.compensators["hybrid"]
    from invcal.compensate.optimisation import BatchedOptimisation

    assert isinstance(hybrid.model_compensator, BatchedOptimisation)  # the tuned base: a kinematic calibration
    assert RealtimeCompensator(hybrid).retry_function is not None
    with pytest.raises(ValueError, match="newton_steps >= 1"):
        RealtimeCompensator(calibration.compensators["kinematic_calibration"], newton_steps=0)
    with pytest.raises(TypeError):
        RealtimeCompensator(calibration.compensators["kinematic_calibration"], retry_steps=2.5)


def test_newton_raphsons_step_residual_check_refuses_a_wrong_solve(calibration, monkeypatch):
    """The real-time Newton-Raphson verifies its LU's step (``J dq - dx`` against ``cond x dx``): a solve
    wrong by one part in a million (1e7 / cond times what the check allows, cond the Jacobian's 1-norm
    condition number) is refused and the pose
    goes to the batched compensator; the right one is accepted."""
    from invcal.compensate import realtime

    nr = NewtonRaphson(puma560(), calibration.ident_paper.robot)
    T, q0 = calibration.data.desired[:8], calibration.data.q_nominal[:8]
    right = RealtimeCompensator(nr)
    assert all(right(T[k], q0[k]).fast for k in range(8))
    exact = realtime.lu_solve

    def off_by_a_millionth(A, b, pivots):
        x, ok = exact(A, b, pivots)
        return x * (1 + 1e-6), ok

    monkeypatch.setattr(realtime, "lu_solve", off_by_a_millionth)
    monkeypatch.setenv(compiled.SWITCH, "0")  # the virtual machine: no library compiled for a test's expression
    wrong = RealtimeCompensator(nr)
    batched = nr.compensate(T, q0)
    for k in range(8):
        one = wrong(T[k], q0[k])
        assert not one.fast and one.status == batched.status[k]
        np.testing.assert_array_equal(one.q, batched.q[k])
