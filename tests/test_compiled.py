"""Compiled CasADi functions (:mod:`invcal.model.compiled`) against their references.

* the compiled kinematics against the numpy ``fk_jacobian``, over whole and padded chunks and threads;
* the vector cosine and sine the compiled kinematics take their inputs from, against numpy's;
* the compiled Newton inverse against ``solve_pose``, with its hand-over to ``solve_pose``;
* compilation off (``INVCAL_COMPILE=0``): the very function given, the same numbers;
* the on-disk cache: compiled once, then loaded without the compiler; keyed by expression, CasADi
  version and compiler identity;
* the fallback when there is no compiler or compiling fails.

Every test runs with ``INVCAL_CACHE_DIR`` in pytest's temporary folders, never ``~/.cache``.
Tolerances: the numpy and compiled engines evaluate the same chain in different orders, so they
agree to rounding: ~1e-13 mm on positions of ~1000 mm (a few ulps of 1.1e-13 mm) and ~1e-16 on
unit rotation entries. 1e-9 mm is the library's convergence tolerance (three or more orders above
that rounding) and 1e-12 the rotation one.
"""

import os
import stat
import subprocess
import sys
import textwrap

import casadi as ca
import numpy as np
import pytest
from conftest import area_targets

from invcal import pose_error, puma560
from invcal.compensate.compiled_inverse import CompiledInverse
from invcal.compensate.optimisation import KinematicCalibration
from invcal.compensate.pisigma import PiSigma
from invcal.compensate.realtime import RealtimeCompensator
from invcal.compensate.solvers import solve_pose
from invcal.measure.area import CalibrationArea
from invcal.model import compiled, symbolic
from invcal.model.compiled import (
    BatchedFunction,
    compile_function,
    cos_sin,
    function_key,
)
from invcal.model.compiled_kinematics import CompiledKinematics, fk_jacobian_function
from invcal.model.puma560 import puma560_actual

#: 1e-9 mm on positions, 1e-12 on rotation entries and angular Jacobian rows (see the module docstring).
TOL_MM, TOL_ROT = 1e-9, 1e-12

needs_compiler = pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler ($CC or cc)")


#: Every test: the module's temporary compile cache, compilation on (conftest).
pytestmark = pytest.mark.usefixtures("compile_on_in_module_cache")


@pytest.fixture
def own_cache(monkeypatch, tmp_path):
    """A fresh, empty cache folder of the test's own (for the tests that count its files)."""
    folder = tmp_path / "cache"
    monkeypatch.setenv(compiled.CACHE, str(folder))
    return folder


def small_function(scale=2.0, name="small"):
    """A cheap function to compile (a fraction of a second): ``scale sin(x) + x0 x1``."""
    x = ca.SX.sym("x", 3)
    return ca.Function(name, [x], [scale * ca.sin(x) + x[0] * x[1]], ["x"], ["y"])


def small_reference(x, scale=2.0):
    return scale * np.sin(x) + x[0] * x[1]


X = np.array([0.3, -1.2, 2.0])


def script(path, body):
    """An executable shell script at ``path``."""
    path.write_text("#!/bin/sh\n" + textwrap.dedent(body))
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


def assert_kinematics_close(T, J, T_ref, J_ref):
    np.testing.assert_allclose(T[..., :3, 3], T_ref[..., :3, 3], rtol=0, atol=TOL_MM)
    np.testing.assert_allclose(T[..., :3, :3], T_ref[..., :3, :3], rtol=0, atol=TOL_ROT)
    np.testing.assert_array_equal(T[..., 3, :], T_ref[..., 3, :])  # (0, 0, 0, 1), exactly
    np.testing.assert_allclose(J[..., :3, :], J_ref[..., :3, :], rtol=0, atol=TOL_MM)  # mm/rad
    np.testing.assert_allclose(J[..., 3:, :], J_ref[..., 3:, :], rtol=0, atol=TOL_ROT)  # rad/rad


# --------------------------------------------------------------------------- 1. kinematics
@needs_compiler
def test_compiled_kinematics_equal_the_numpy_engine(rng):
    robot = puma560()
    engine = CompiledKinematics(robot)  # chunk 1000
    assert engine.compiled
    # 2537 = 2 whole chunks of 1000 (in place, shared by the threads) + 537 through the padded buffers
    q = rng.uniform(-np.pi, np.pi, (2537, 6))
    T, J = engine.fk_jacobian(q)
    assert T.shape == (2537, 4, 4) and J.shape == (2537, 6, 6)
    assert_kinematics_close(T, J, *robot.fk_jacobian(q))
    # a batch shape, smaller than one chunk: the padded path alone, and the shape kept
    qb = rng.uniform(-np.pi, np.pi, (3, 4, 6))
    Tb, Jb = engine.fk_jacobian(qb)
    assert Tb.shape == (3, 4, 4, 4) and Jb.shape == (3, 4, 6, 6)
    assert_kinematics_close(Tb, Jb, *robot.fk_jacobian(qb))
    with pytest.raises(ValueError, match=r"\(\.\.\., 6\)"):
        engine.fk_jacobian(q[:, :5])


@needs_compiler
@pytest.mark.parametrize("vector", [False, True], ids=["casadi-map", "four-point-kernel"])
@pytest.mark.parametrize("trig", [False, True], ids=["q", "cos-sin"])
def test_batched_function_threads_and_chunks_give_identical_results(rng, trig, vector):
    """Both forms of the chain: of ``q``, and of its cosines and sines (:class:`CompiledKinematics`'s); both
    engines (CasADi's map pads the last chunk; the kernel takes any number of points)."""
    robot = puma560()
    q = rng.uniform(-np.pi, np.pi, (2537, 6))  # 25 whole chunks of 100 and a partial one of 37
    one = BatchedFunction(fk_jacobian_function(robot, trig=trig), chunk=100, threads=1, vector=vector)
    two = BatchedFunction(fk_jacobian_function(robot, trig=trig), chunk=100, threads=2, vector=vector)
    assert one.compiled and two.compiled
    if vector and compiled.cpu_has_avx2():
        assert one.engine == two.engine == "vector"
    elif not vector:
        assert one.engine == two.engine == "casadi_c"
    args = (lambda x: cos_sin(x)) if trig else (lambda x: (x,))
    T1, J1 = one(*args(q))
    T2, J2 = two(*args(q))
    assert two._pool is not None  # the second thread did take chunks
    # the same compiled code on the same chunks, whichever thread runs them: bit for bit
    np.testing.assert_array_equal(T1, T2)
    np.testing.assert_array_equal(J1, J2)
    T_ref, J_ref = robot.fk_jacobian(q)
    assert_kinematics_close(T1.reshape(-1, 4, 4), J1.reshape(-1, 6, 6), T_ref, J_ref)
    # one whole chunk and a partial one: the two threads take one each (the same inputs: cos_sin of fewer
    # values may round its last ones otherwise, by its scalar tail)
    T_some, J_some = two(*(a[:137] for a in args(q)))
    np.testing.assert_array_equal(T_some, T1[:137])
    np.testing.assert_array_equal(J_some, J1[:137])
    # a partial chunk (CasADi's map: padded) leaks nothing: the last point alone gives the same row
    T_last, J_last = one(*args(q[-1:]))
    np.testing.assert_array_equal(T_last, T1[-1:])
    np.testing.assert_array_equal(J_last, J1[-1:])
    with pytest.raises(ValueError, match="different numbers of points"):
        BatchedFunction(two_inputs(), chunk=4)(np.zeros((3, 2)), np.zeros((2, 2)))


@needs_compiler
def test_batched_function_with_shared_inputs_is_the_per_point_function(rng):
    """Inputs shared by all points (parameters, given once) against the one-point function called point by
    point: whole chunks on two threads and a padded one; a shared input of the wrong size is refused."""
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 3)
    f = ca.Function("shared_test", [x, p], [ca.vertcat(x[0] * p[0] + ca.sin(x[1]) * p[2], p[1] - x[0])])
    batched = BatchedFunction(f, chunk=8, threads=2, shared=(1,))
    assert batched.compiled
    X = rng.normal(size=(43, 2))  # 5 whole chunks of 8 and a padded one of 3
    P = np.array([0.5, -2.0, 3.0])
    (Y,) = batched(X, P)
    reference = np.array([np.asarray(f(xi, P)).ravel() for xi in X])
    np.testing.assert_allclose(Y, reference, rtol=0, atol=1e-15)  # the same operations, compiled: to rounding
    (Y2,) = batched(X, 2 * P)  # another parameter: not a stale one from the buffers
    np.testing.assert_allclose(Y2, np.array([np.asarray(f(xi, 2 * P)).ravel() for xi in X]), rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="shared by the points"):
        batched(X, np.tile(P, (43, 1)))
    for bad in ((0, 1), (2,), (-1,)):  # all inputs, or one it does not have
        with pytest.raises(ValueError, match="must be some, not all"):
            BatchedFunction(f, chunk=8, shared=bad)


def two_inputs():
    x, y = ca.SX.sym("x", 2), ca.SX.sym("y", 2)
    return ca.Function("two_inputs", [x, y], [x + 10 * y])


@needs_compiler
def test_batched_function_refuses_a_wrong_number_of_inputs():
    """A missing input would be read through the buffer's pointer left by the previous call (stale or freed
    memory), an extra one ignored: both are refused."""
    batched = BatchedFunction(two_inputs(), chunk=4, threads=1)
    x, y = np.ones((8, 2)), np.full((8, 2), 5.0)
    np.testing.assert_array_equal(batched(x, y)[0], np.full((8, 2), 51.0))
    y[:] = 7.0  # the buffer still points into y: leaving y out now computes with its new values
    with pytest.raises(ValueError):
        batched(x)
    with pytest.raises(ValueError):
        batched(x, y, y)


#: The vector cosine and sine's error bound, 4 ulp (glibc's for libmvec), in absolute terms for values of
#: magnitude at most 1: 4 x 2.2e-16.
VECTOR_TRIG_ATOL = 4 * np.finfo(float).eps


@needs_compiler
@pytest.mark.parametrize("size", [0, 1, 3, 4, 5, 4001])
def test_vector_cosine_and_sine_are_numpys_to_four_ulp(rng, size):
    """Whole blocks of 4 by the vector functions, the rest (``size % 4``) by the scalar ones: every size."""
    if not compiled.cos_sin_compiled():
        pytest.skip("no AVX2 or no libmvec: cos_sin is numpy's")
    x = rng.uniform(-10.0, 10.0, size)
    c, s = cos_sin(x)
    assert c.shape == s.shape == x.shape
    np.testing.assert_allclose(c, np.cos(x), rtol=0, atol=VECTOR_TRIG_ATOL)
    np.testing.assert_allclose(s, np.sin(x), rtol=0, atol=VECTOR_TRIG_ATOL)
    # into given arrays, any shape of the same size
    x2 = x.reshape(-1, 1)
    out = (np.empty(size), np.empty(size))
    c2, s2 = cos_sin(x2, *out)
    assert c2.shape == x2.shape
    np.testing.assert_array_equal(out[0], c)
    np.testing.assert_array_equal(out[1], s)


@needs_compiler
def test_vector_cosine_and_sine_of_nan_and_inf_are_nan():
    if not compiled.cos_sin_compiled():
        pytest.skip("no AVX2 or no libmvec: cos_sin is numpy's")
    x = np.array([np.nan, np.inf, -np.inf, 0.0, np.nan, 1.0, np.inf, np.nan, 2.0])  # both in blocks and the tail
    c, s = cos_sin(x)
    bad = ~np.isfinite(x)
    assert np.isnan(c[bad]).all() and np.isnan(s[bad]).all()
    np.testing.assert_allclose(c[~bad], np.cos(x[~bad]), rtol=0, atol=VECTOR_TRIG_ATOL)


def test_cosine_and_sine_refuse_overlapping_outputs(rng):
    x = rng.uniform(-1.0, 1.0, 8)
    with pytest.raises(ValueError, match="overlap"):
        cos_sin(x, x, np.empty(8))
    out = np.empty(16)
    with pytest.raises(ValueError, match="overlap"):
        cos_sin(x, out[:8], out[4:12])


@needs_compiler
def test_a_corrupt_cosine_sine_library_is_built_again(own_cache):
    """The kernel's library replaced by garbage (a truncated copy, another program) is removed and rebuilt by
    the next process that needs it (in a fresh process: this one may hold the library loaded already)."""
    if compiled._cos_sin_kernel() is None:
        pytest.skip("no AVX2 or no libmvec: cos_sin is numpy's")
    code = ("import numpy as np; from invcal.model import compiled; "
            "c, s = compiled.cos_sin(np.linspace(-3, 3, 11)); assert compiled.cos_sin_compiled(); "
            "assert np.abs(c - np.cos(np.linspace(-3, 3, 11))).max() < 1e-15; "
            "print([e[2] for e in compiled.EVENTS if e[0] == 'cos_sin'])")
    env = {**os.environ, compiled.CACHE: str(own_cache)}
    env.pop(compiled.SWITCH, None)
    first = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert first.returncode == 0, first.stderr
    assert first.stdout.strip() == "['compiled']"
    (library,) = own_cache.glob("cos_sin_*.so")
    library.write_bytes(b"not a shared library")
    again = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert again.returncode == 0, again.stderr
    assert again.stdout.strip() == "['compiled']"  # not loaded: built again
    assert library.read_bytes()[:4] == b"\x7fELF"
    third = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert third.stdout.strip() == "['loaded']", third.stderr


def test_cosine_and_sine_with_compilation_off_are_numpys_exactly(monkeypatch, rng):
    monkeypatch.setenv(compiled.SWITCH, "0")
    x = rng.uniform(-4.0, 4.0, (7, 6))
    c, s = cos_sin(x)
    np.testing.assert_array_equal(c, np.cos(x))
    np.testing.assert_array_equal(s, np.sin(x))
    with pytest.raises(ValueError, match="C-contiguous float64"):
        cos_sin(x, np.empty(41), np.empty(42))


@needs_compiler
def test_compiled_kinematics_with_joint_offsets_frames_and_hayati_equal_the_numpy_engine(rng):
    """The compiled chain takes the joints' cosines and sines and adds the links' offsets by angle addition:
    a robot with nonzero offsets on every joint, a Hayati β, a base and a tool."""
    base = puma560()
    offsets = rng.uniform(-np.pi, np.pi, base.n)
    robot = type(base)(base.a, base.d, base.alpha, offsets).with_hayati()
    frame = np.eye(4)
    frame[:3, 3] = [100.0, -50.0, 300.0]
    frame[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    robot = robot.with_errors(rng.normal(0.0, 1e-3, len(robot.error_names())))
    tool = np.eye(4)
    tool[:3, 3] = [0.0, 20.0, 150.0]
    robot = robot.with_frames(frame, tool)
    assert np.abs(robot.theta_offset).min() > 0 and robot.hayati.any()
    engine = CompiledKinematics(robot, chunk=100)
    assert engine.compiled
    q = rng.uniform(-np.pi, np.pi, (437, 6))
    assert_kinematics_close(*engine.fk_jacobian(q), *robot.fk_jacobian(q))


# --------------------------------------------------------------------------- 2. inverse
@needs_compiler
def test_compiled_inverse_from_nominal_starts_equals_solve_pose():
    robot = puma560_actual()
    T, q0 = area_targets(robot, 1234, seed=1)  # 4 whole chunks of 250 and a padded one of 234
    engine = CompiledInverse(robot)
    assert engine.compiled
    q, converged, fast = engine.solve(T, q0)
    # from the nominal joints (a few mm, a few mrad from the actual robot's) three Newton steps suffice
    assert converged.all() and fast.all()
    reached = robot.fk(q)
    assert np.linalg.norm(reached[:, :3, 3] - T[:, :3, 3], axis=1).max() < TOL_MM
    ref = solve_pose(robot, T, q0)
    assert ref.converged.all()
    # both meet 1e-9 mm and 1e-12 rad; the area stays 54 deg or more from the wrist singularity, so
    # that pins the joints to ~1e-12 rad (1e-9 mm over lever arms of hundreds of mm): 1e-9 rad is slack
    np.testing.assert_allclose(q, ref.q, rtol=0, atol=1e-9)


@needs_compiler
def test_compiled_inverse_hands_hard_points_to_solve_pose():
    robot = puma560_actual()
    T, q0 = area_targets(robot, 60, seed=3)
    far, unreachable = np.arange(10, 13), np.arange(20, 23)
    q0 = q0.copy()
    q0[far, :3] += 0.5  # half a radian off on the arm joints: two passes of three Newton steps fall short
    T = T.copy()
    T[unreachable, :3, 3] *= 5.0  # about 2.5 m from the base: out of reach
    hard = np.zeros(len(T), dtype=bool)
    hard[far] = hard[unreachable] = True
    q, converged, fast = CompiledInverse(robot).solve(T, q0)
    np.testing.assert_array_equal(fast, ~hard)
    # the hard points are solve_pose's, on the same inputs: its answers and its verdicts, exactly
    ref = solve_pose(robot, T[hard], q0[hard])
    np.testing.assert_array_equal(q[hard], ref.q)
    np.testing.assert_array_equal(converged[hard], ref.converged)
    assert ref.converged[:3].all() and not ref.converged[3:].any()  # far: solved; unreachable: not
    assert converged[~hard].all()


@needs_compiler
def test_compiled_inverse_later_passes_go_on_from_where_the_last_stopped():
    """Four passes of one step are four steps in one pass: the same points accepted with the same joints (the
    same operations in the same order; 1e-14 rad allows the compiler another association)."""
    robot = puma560_actual()
    T, q0 = area_targets(robot, 300, seed=5)
    split = CompiledInverse(robot, steps=1, passes=4)
    q_split, converged_split, fast_split = split.solve(T, q0)
    q, converged, fast = CompiledInverse(robot, steps=4, passes=1).solve(T, q0)
    assert fast.all() and converged.all()
    assert split.accepted_by_pass[0] == 0  # one step from a few mm off leaves about 1e-3 mm
    assert sum(split.accepted_by_pass) == fast_split.sum()
    np.testing.assert_array_equal(fast_split, fast)
    np.testing.assert_allclose(q_split, q, rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match="one pass"):
        CompiledInverse(robot, passes=0)


def test_compiled_inverse_refuses_targets_and_starts_of_the_wrong_shapes():
    """Mismatched batches are refused with the shapes named, before anything runs."""
    robot = puma560_actual()
    engine = CompiledInverse(robot)
    T, q0 = area_targets(robot, 3, seed=5)
    with pytest.raises(ValueError, match=r"T must be \(N, 4, 4\).*\(3, 16\)"):
        engine.solve(T.reshape(3, 16), q0)
    with pytest.raises(ValueError, match=r"q0 must be \(3, 6\).*\(2, 6\)"):
        engine.solve(T, q0[:2])


@needs_compiler
@pytest.mark.parametrize("scale", [0.05, 0.3])
def test_compiled_inverse_from_far_starts_gives_solve_poses_answer(rng, scale):
    """Starts 0.05 and 0.3 rad off: the points the passes accept have solve_pose's joints from the same starts
    (not another solution of the same pose); the others are solve_pose's own answers."""
    robot = puma560_actual()
    T, q0 = area_targets(robot, 500, seed=6)
    q0 = q0 + scale * rng.standard_normal(q0.shape)
    engine = CompiledInverse(robot)
    q, converged, fast = engine.solve(T, q0)
    assert len(engine.accepted_by_pass) == 2 and engine.accepted_by_pass[1] > 0  # the second pass takes some
    ref = solve_pose(robot, T, q0)
    np.testing.assert_array_equal(converged, ref.converged)
    np.testing.assert_allclose(q[fast], ref.q[fast], rtol=0, atol=1e-9)  # as in the first test
    np.testing.assert_array_equal(q[~fast], ref.q[~fast])
    reached = robot.fk(q[fast])
    assert np.linalg.norm(reached[:, :3, 3] - T[fast, :3, 3], axis=1).max() < TOL_MM


@needs_compiler
def test_compiled_inverse_refuses_a_newton_path_to_another_solution():
    """Plain Newton steps (six, unchecked) from starts 0.3 rad off reach, for some points, a solution of the
    same pose other than solve_pose's from the same start (joints more than 1e-6 rad apart); the compiled
    passes, which accept descending paths only, hand those points to solve_pose."""
    robot = puma560_actual()
    T, q0 = area_targets(robot, 3000, seed=7)
    q0 = q0 + 0.3 * np.random.default_rng(3).standard_normal(q0.shape)
    qs, zs = ca.SX.sym("q", 6), ca.SX.sym("z", 4, 4)
    J, end = symbolic.joint_jacobian(qs, robot)
    step = ca.Function("step", [qs, zs], [qs + ca.solve(J, symbolic.pose_error(zs, end))])
    Tv, q = ca.SX.sym("T", 16), ca.SX.sym("q0", 6)
    q_start = q
    for _ in range(6):
        q = step(q, ca.reshape(Tv, 4, 4).T)
    plain = np.array(ca.Function("plain", [Tv, q_start], [q]).map(len(T))(T.reshape(-1, 16).T, q0.T)).T
    e = pose_error(T, robot.fk(plain))
    reached = (np.linalg.norm(e[:, :3], axis=1) < TOL_MM) & (np.linalg.norm(e[:, 3:], axis=1) < TOL_ROT)
    ref = solve_pose(robot, T, q0)
    other = reached & ref.converged & (np.abs(plain - ref.q).max(axis=1) > 1e-6)
    assert other.any()
    q_c, converged, fast = CompiledInverse(robot).solve(T, q0)
    assert not fast[other].any()
    np.testing.assert_allclose(q_c[fast], ref.q[fast], rtol=0, atol=1e-9)  # as in the first test


# --------------------------------------------------------------------------- 3. compilation off
@pytest.fixture(scope="module")
def pisigma():
    """A cheap fitted pi-sigma: the actual Puma's joint corrections on the paper's calibration grid."""
    robot = puma560_actual()
    area = CalibrationArea()
    grid = area.poses_from_offsets(area.grid_offsets())
    q0, valid = area.commanded_joints(grid)
    q0 = q0[valid]
    dq = solve_pose(robot, grid[valid], q0).q - q0
    return PiSigma(training="lm", epochs=20, ridge=0.1).fit(q0, dq)


def engines(robot, pisigma):
    return (CompiledKinematics(robot), CompiledInverse(robot), RealtimeCompensator(KinematicCalibration(robot)),
            RealtimeCompensator(pisigma))


@needs_compiler
def test_compilation_off_gives_the_function_itself_and_the_same_results(monkeypatch, rng, pisigma):
    robot = puma560_actual()
    q = rng.uniform(-np.pi, np.pi, (1100, 6))
    T, q0 = area_targets(robot, 40, seed=4)
    on = engines(robot, pisigma)
    assert all(e.compiled for e in on)

    monkeypatch.setenv(compiled.SWITCH, "0")
    assert not compiled.enabled()
    f = small_function()
    start = len(compiled.EVENTS)
    assert compile_function(f) is f
    assert compiled.EVENTS[start:] == [("small", "INVCAL_COMPILE=0", "fallback", 0.0)]
    assert not BatchedFunction(f, chunk=4).compiled
    off = engines(robot, pisigma)
    assert not any(e.compiled for e in off)
    assert off[2].function is off[2].expression and off[3].function is off[3].expression

    # the same operations on CasADi's virtual machine instead of compiled C: equal to rounding (gcc
    # -O3 without -ffast-math keeps IEEE order; only a contracted multiply-add could differ, by an ulp)
    assert_kinematics_close(*on[0].fk_jacobian(q), *off[0].fk_jacobian(q))

    q_on, conv_on, fast_on = on[1].solve(T, q0)
    q_off, conv_off, fast_off = off[1].solve(T, q0)
    assert conv_on.all() and fast_on.all() and conv_off.all() and fast_off.all()
    # 1e-9 mm at the flange over lever arms up to ~1000 mm is 1e-12 rad
    np.testing.assert_allclose(q_off, q_on, rtol=0, atol=TOL_ROT)
    np.testing.assert_allclose(robot.fk(q_off)[:, :3, 3], robot.fk(q_on)[:, :3, 3], rtol=0, atol=TOL_MM)

    for fast_on_engine, fast_off_engine in ((on[2], off[2]), (on[3], off[3])):
        a = [fast_on_engine(T[k], q0[k]) for k in range(len(T))]
        b = [fast_off_engine(T[k], q0[k]) for k in range(len(T))]
        assert all(o.fast and o.success for o in a)
        assert [(o.success, o.status, o.fast) for o in a] == [(o.success, o.status, o.fast) for o in b]
        qa, qb = np.array([o.q for o in a]), np.array([o.q for o in b])
        np.testing.assert_allclose(qb, qa, rtol=0, atol=TOL_ROT)  # 1e-12 rad: as the inverse above
        np.testing.assert_allclose(robot.fk(qb)[:, :3, 3], robot.fk(qa)[:, :3, 3], rtol=0, atol=TOL_MM)


@pytest.mark.parametrize("value, on", [("0", False), ("false", False), (" OFF ", False), ("no", False),
                                       ("1", True), ("yes", True), ("", True)])
def test_switch_values(monkeypatch, value, on):
    monkeypatch.setenv(compiled.SWITCH, value)
    assert compiled.enabled() is on


# --------------------------------------------------------------------------- 4. cache
@needs_compiler
def test_cache_compiles_once_then_loads_without_the_compiler(monkeypatch, tmp_path, own_cache):
    f = small_function()
    key = function_key(f)
    start = len(compiled.EVENTS)
    g = compile_function(f)
    assert [e[:3] for e in compiled.EVENTS[start:]] == [("small", key, "compiled")]
    assert g.class_name() == "External"
    # exactly the library, under its final name: no temporary build folder or partial file left
    assert sorted(p.name for p in own_cache.iterdir()) == [f"small_{key}.so"]
    # same formula, compiled C: the same operations, so rounding at most (values of order 1)
    np.testing.assert_allclose(np.asarray(g(X)).ravel(), small_reference(X), rtol=0, atol=1e-15)

    # an equal function built from scratch: the same key, loaded, and no process started at all
    # (the compiler's identity is cached per $CC; a new $CC would run its --version first)
    calls = []
    real_run = subprocess.run
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: calls.append(a) or real_run(*a, **k))
    h = compile_function(small_function())
    assert [e[:3] for e in compiled.EVENTS[-1:]] == [("small", key, "loaded")] and calls == []
    np.testing.assert_array_equal(np.asarray(h(X)), np.asarray(g(X)))  # the same library
    monkeypatch.setattr(subprocess, "run", real_run)

    # the key holds the compiler's identity: its command line and the first line of its --version, so the
    # same compiler behind another command (a wrapper that might add flags) gets its own library
    (real_path, *_), identity = compiled.compiler()
    log = tmp_path / "wrapper.log"
    wrapper = script(tmp_path / "cc-wrapper", f"""\
        echo "$@" >> {log}
        exec {real_path} "$@"
        """)
    monkeypatch.setenv("CC", str(wrapper))
    command, wrapped_identity = compiled.compiler()
    assert command == [str(wrapper)] and wrapped_identity.startswith(f"{wrapper}: ")
    assert wrapped_identity.split(": ", 1)[1] == identity.split(": ", 1)[1]  # the same --version line
    wrapped_key = function_key(small_function())
    assert wrapped_key != key
    compile_function(small_function())
    assert compiled.EVENTS[-1][1:3] == (wrapped_key, "compiled")
    calls = log.read_text().split("\n")[:-1]
    assert calls[0] == "--version" and len(calls) == 2 and "-O3" in calls[1]  # then the one compilation
    for extra in own_cache.iterdir():
        if wrapped_key in extra.name:
            extra.unlink()  # the rest of the test counts the libraries of the real compiler

    # no compiler at all: the cache is not consulted (the key needs the compiler's identity), so even
    # with the library on disk the function runs on the virtual machine, with a warning
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    f2 = small_function()
    with pytest.warns(RuntimeWarning, match="no C compiler found"):
        assert compile_function(f2) is f2
    assert compiled.EVENTS[-1] == ("small", "no compiler", "fallback", 0.0)
    monkeypatch.delenv("CC")

    # another expression: another key, another library beside the first
    other = small_function(3.0)
    other_key = function_key(other)
    assert other_key != key
    compile_function(other)
    assert compiled.EVENTS[-1][1:3] == (other_key, "compiled")
    assert sorted(p.name for p in own_cache.iterdir()) == sorted([f"small_{key}.so", f"small_{other_key}.so"])


# --------------------------------------------------------------------------- 5. fallback
@needs_compiler
def test_no_compiler_falls_back_with_a_warning(monkeypatch, tmp_path, own_cache, rng):
    monkeypatch.setenv("CC", str(tmp_path / "missing-cc"))
    assert compiled.compiler() is None
    f = small_function()
    with pytest.warns(RuntimeWarning, match="no C compiler found"):
        assert compile_function(f) is f
    np.testing.assert_allclose(np.asarray(f(X)).ravel(), small_reference(X), rtol=0, atol=1e-15)
    # an engine built on it runs on the virtual machine, with the numpy engine's values
    robot = puma560()
    with pytest.warns(RuntimeWarning, match="no C compiler found"):
        engine = CompiledKinematics(robot, chunk=8)
    assert not engine.compiled
    q = rng.uniform(-np.pi, np.pi, (21, 6))  # two whole chunks of 8 and a padded 5
    assert_kinematics_close(*engine.fk_jacobian(q), *robot.fk_jacobian(q))
    assert not own_cache.exists()


@needs_compiler
def test_failing_compiler_falls_back_and_leaves_no_library(monkeypatch, tmp_path, own_cache):
    log = tmp_path / "failing.log"
    failing = script(tmp_path / "failing-cc", f"""\
        if [ "$1" = "--version" ]; then echo "failing-cc 1.0"; exit 0; fi
        echo "$@" >> {log}
        echo "failing-cc: error: cannot compile" >&2
        exit 1
        """)
    monkeypatch.setenv("CC", str(failing))
    assert compiled.compiler() == ([str(failing)], f"{failing}: failing-cc 1.0")
    f = small_function()
    start = len(compiled.EVENTS)
    with pytest.warns(RuntimeWarning, match=r"compiling small failed \(failing-cc: error: cannot compile\)"):
        assert compile_function(f) is f
    assert compiled.EVENTS[start:] == [("small", "compile failed: failing-cc: error: cannot compile", "fallback",
                                        0.0)]
    # it was asked to compile, with the library's flags
    args = log.read_text().split()
    assert args[:len(compiled.FLAGS)] == list(compiled.FLAGS) and args[-1].endswith("small.c")
    # nothing left: no library, no build folder
    assert list(own_cache.iterdir()) == []
    np.testing.assert_allclose(np.asarray(f(X)).ravel(), small_reference(X), rtol=0, atol=1e-15)


@needs_compiler
def test_compiler_that_claims_success_but_writes_nothing_falls_back(monkeypatch, tmp_path, own_cache):
    silent = script(tmp_path / "silent-cc", """\
        if [ "$1" = "--version" ]; then echo "silent-cc 1.0"; fi
        exit 0
        """)
    monkeypatch.setenv("CC", str(silent))
    f = small_function()
    with pytest.warns(RuntimeWarning, match="compiling small failed"):
        assert compile_function(f) is f
    assert compiled.EVENTS[-1][2] == "fallback"
    assert list(own_cache.iterdir()) == []


# --------------------------------------------------------------------------- 6. key
def test_function_key_is_stable_and_holds_the_casadi_version_and_flags(monkeypatch):
    robot = puma560()
    key = function_key(fk_jacobian_function(robot))
    assert function_key(fk_jacobian_function(puma560())) == key  # rebuilt from scratch
    assert len(key) == 32 and int(key, 16) >= 0
    assert function_key(fk_jacobian_function(puma560_actual())) != key  # other parameters, other expression
    assert function_key(fk_jacobian_function(robot, name="other")) != key
    monkeypatch.setattr(ca, "__version__", ca.__version__ + ".test")
    assert function_key(fk_jacobian_function(robot)) != key
    monkeypatch.undo()
    assert function_key(fk_jacobian_function(robot)) == key
    monkeypatch.setattr(compiled, "FLAGS", compiled.FLAGS + ("-g",))
    assert function_key(fk_jacobian_function(robot)) != key


def test_function_key_is_the_same_in_another_process():
    """The cache is for later runs: the key must not depend on anything of this process."""
    code = ("from invcal import puma560; from invcal.model.compiled import function_key; "
            "from invcal.model.compiled_kinematics import fk_jacobian_function; "
            "print(function_key(fk_jacobian_function(puma560())))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=os.environ.copy())
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == function_key(fk_jacobian_function(puma560()))


@needs_compiler
def test_fk_jacobian_into_preallocated_arrays_is_the_same(tmp_path, monkeypatch):
    """``out=`` writes the same values in place (bitwise: the same compiled code on the same chunks) and returns
    the given arrays; wrong shapes or a non-contiguous array are refused."""
    monkeypatch.setenv("INVCAL_CACHE_DIR", str(tmp_path))
    robot = puma560()
    q = np.random.default_rng(4).uniform(robot.lower, robot.upper, (1537, robot.n))
    engine = CompiledKinematics(robot)
    T, J = engine.fk_jacobian(q)
    out = (np.full((1537, 4, 4), np.nan), np.full((1537, 6, robot.n), np.nan))
    got = engine.fk_jacobian(q, out=out)
    assert got[0] is out[0] and got[1] is out[1]
    np.testing.assert_array_equal(out[0], T)
    np.testing.assert_array_equal(out[1], J)
    with pytest.raises(ValueError, match="out"):
        engine.fk_jacobian(q, out=(np.empty((1537, 4, 4)), np.empty((1537, 6, 5))))
    with pytest.raises(ValueError, match="out"):
        engine.fk_jacobian(q[:10], out=(np.empty((20, 4, 4))[::2], np.empty((10, 6, robot.n))))


@needs_compiler
def test_corrupt_cached_library_is_rebuilt(own_cache):
    """A truncated library at the key's path (a crash, a copied cache) is removed and compiled again, not
    loaded into every later run's failure."""
    f = small_function()
    key = function_key(f)
    own_cache.mkdir(parents=True, exist_ok=True)
    (own_cache / f"small_{key}.so").write_bytes(b"")  # zero bytes: dlopen refuses it
    g = compile_function(f)
    assert compiled.EVENTS[-1][1:3] == (key, "compiled") and g.class_name() == "External"
    assert (own_cache / f"small_{key}.so").stat().st_size > 0


@needs_compiler
def test_one_engine_called_from_two_threads(tmp_path, monkeypatch):
    """Calls on one instance run one at a time (a lock): two threads get the numpy engine's values (1e-9 mm)."""
    import threading

    monkeypatch.setenv("INVCAL_CACHE_DIR", str(tmp_path))
    robot = puma560()
    engine = CompiledKinematics(robot, chunk=100)
    qs = [np.random.default_rng(k).uniform(robot.lower, robot.upper, (1000 + 37 * k, robot.n)) for k in range(2)]
    results, errors = {}, []

    def work(k):
        try:
            for _ in range(20):
                results[k] = engine.fk_jacobian(qs[k])
        except Exception as exc:  # reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    for k in range(2):
        T, J = robot.fk_jacobian(qs[k])
        assert np.abs(results[k][0][..., :3, 3] - T[..., :3, 3]).max() < 1e-9
        assert np.abs(results[k][1] - J).max() < 1e-9


@needs_compiler
def test_forked_child_makes_its_own_thread_pool(tmp_path, monkeypatch):
    """After the parent used its thread pool, a forked child's call completes (its pool is made afresh) and
    gives the parent's values; the child is killed after 60 s if it hangs."""
    monkeypatch.setenv("INVCAL_CACHE_DIR", str(tmp_path))
    robot = puma560()
    engine = CompiledKinematics(robot, chunk=100)
    q = np.random.default_rng(9).uniform(robot.lower, robot.upper, (1000, robot.n))
    T, _ = engine.fk_jacobian(q)  # 10 chunks, two threads: the pool exists now
    assert engine._batched._pool is not None
    pid = os.fork()
    if pid == 0:  # the child
        import signal

        signal.alarm(60)
        ok = np.array_equal(engine.fk_jacobian(q)[0], T)
        os._exit(0 if ok else 1)
    _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
