"""Benchmark suite: every fast engine of invcal against what a user would otherwise pick, in one run.

    python benchmarks/run.py [--quick] [--out FILE.csv] [--tasks fk_jacobian,inverse,...] [--readme README.md]

Every timing is the median of repeated runs in this one process, on the same
data for all methods of a task, so the ratios hold on any machine while the
absolute numbers are this machine's. Tasks (rows ``task, method``):

``fk_jacobian``
    Flange pose + geometric Jacobian of the Puma 560 at 10,000 random joint
    vectors: ``DHRobot.fk_jacobian`` and the compiled ``CompiledKinematics``
    (joint cosines and sines by glibc's vector functions, then CasADi C)
    against a Pinocchio per-point loop.
    ``max_residual_mm``: largest difference from Pinocchio (mm, mm/rad).
``rotations``
    ``pose_error`` of 10,000 pose pairs a few mrad apart (``small``: the
    calibration's case) and at any angle, with invcal's hand-written
    rotation-vector extraction against ``scipy.spatial.transform.Rotation``;
    the hand-written code stays only while it gains ``KEEP`` (1.3x).
``inverse``
    ``fk(q) = T`` for the Table 2 robot (a model all three tools can hold:
    plain D-H, no base or tool), from the nominal inverse kinematics, for
    poses drawn in the calibration area, to 1e-9 mm: the batched
    Levenberg-Marquardt engine (``invcal.compensate.solvers.solve_pose``), the
    compiled Newton passes over the batch (``CompiledInverse``: wall time on
    its threads, the target row; its note gives the time on one thread and
    with a partial last chunk, 1,100 points), the real-time
    single-pose path in a loop, the CasADi + IPOPT per-point loop
    (``IpoptOptimisation``, ``tol`` 1e-10), and roboticstoolbox's C++
    ``ik_LM`` where it is installed (``tol`` 5e-25 on ``1/2 |e|²`` in m and
    rad, the same 1e-12 m). ``max_residual_mm``: largest position error left.
``hopfield``
    The stable state ``(J^T Q J + Λ)^-1 J^T Q dx`` of the paper's network
    (``Q = I``, ``Λ = 0``, ``J`` and ``dx`` from the calibration at area
    poses): ``hopfield_stable_state`` (batched Cholesky), the modal
    (eigen-decomposition) route, and cvxpy solving the same QP per point
    (Clarabel, parametrised problem compiled once). ``max_residual_mm``:
    largest position part of ``dx - J dq``.
``pisigma``
    Inference of the trained pi-sigma networks on 10,000 area poses against
    one and two batched Newton-Raphson iterations. ``max_residual_mm``:
    largest position error reached on the simulated true robot.
``identification``
    The paper's identification (120 poses, 24 D-H errors, ``Q = I``): IPOPT
    against BFGS, with iterations. ``us_per_point`` is the solve time per
    measured pose; ``max_residual_mm``: largest position residual.
``single_point``
    Latency of one compensation, per method of Table 3, through
    :class:`invcal.compensate.realtime.RealtimeCompensator`, the batched compensators
    called with one pose, and IPOPT; against the 25 ms cycle. The latency is
    the median, over at least 101 loops, of a loop's time per pose (the first
    ``single_points`` test poses), the methods' loops taken in turn (the
    order drawn anew each round). A loop calls on the same poses again, so
    caches and branch predictors are warm: a controller's one call per cycle
    may take longer. The note adds one call at a time (median, 99th
    percentile, largest), where a retried pose or one handed to the batched
    engine shows. ``kinematic_calibration_4_steps_no_retry``: the step
    counts' alternative, timed in the same rounds.
    The note gives the share of poses the compiled expressions accepted
    (``fast path``) and, for the Newton-type compensators, the share that
    needed the retry.
    ``max_residual_mm``: largest position error on the true robot over the
    test poses.
``reproduce``
    Wall time of ``invcal reproduce`` (``--quick`` with this script's
    ``--quick``) in a fresh process.
``identification_jacobian``
    The identification residual and its Jacobian (Puma 560, Hayati links,
    base and tool: 36 errors) at 10,000 poses: the batched engine's numpy
    path against the same residual differentiated by CasADi and compiled to
    C (``identify(..., compiled_rows=True)``); then the whole objective
    evaluation (value, gradient, Gauss-Newton Hessian) both ways.
    ``max_residual_mm``: the largest difference between the two.
``identification_scale``
    ``invcal identify puma560`` with its default options on ``invcal simulate
    --points random:N`` data (N = 120, 1,000, 5,000, 20,000, 100,000; ``--quick``
    to 5,000), each in a fresh process: wall time and peak resident memory of
    the command (its own ``VmHWM``), its status and IPOPT iterations, for the
    batched engine and for IPOPT as it was (the graph engine, IPOPT's default
    watchdog; up to 20,000 poses), with the largest difference of their
    identified errors. ``us_per_point``: the command's wall time per pose;
    ``max_residual_mm``: its largest position residual.
``tracker_convergence``
    Small-workspace laser-tracker identification (every joint within
    ±17.5° of a centre pose, 150 positions, 7 µm noise, the reflector 0.36 mm
    off the flange axis 250 mm out, the tracker 2-3 m away), where the last
    link's errors are nearly redundant, on four arms (Puma 560, KUKA-like 6R,
    iiwa-like 7R, YuMi-like 7R with link offsets; one fixed seed each): the
    library's old default (exact Hessian, no prior) against ``invcal
    identify``'s defaults (Gauss-Newton Hessian, the default prior, noise
    from the fit). ``us_per_point``: IPOPT solve time per measured position
    (one run of the old path, the median of repeats of the new);
    ``max_residual_mm``: RMS error at 100 held-out poses against the
    noise-free truth; ``iterations``: IPOPT iterations over all solves.

Writes the CSV (``task, method, points, us_per_point, max_residual_mm``,
then ``baseline, speedup, target, target_met, iterations, note, machine``), a JSON
record beside it (machine, versions, sizes, seed) and, with ``--readme``,
the table between the ``<!-- benchmarks -->`` markers of that file. A missed
target prints its task's profile (``cProfile``, top functions by own time)
and writes it beside the CSV.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import platform
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SIZES = {
    "full": {"fk_points": 10_000, "inverse_batched": 1000, "inverse_loop": 200, "hopfield": 10_000,
             "hopfield_cvxpy": 100, "pisigma": 10_000, "single_points": 100, "repeats": 15},
    "quick": {"fk_points": 10_000, "inverse_batched": 300, "inverse_loop": 30, "hopfield": 10_000,
              "hopfield_cvxpy": 20, "pisigma": 10_000, "single_points": 20, "repeats": 5},
}
SEED = 1996
CYCLE_US = 25_000.0
COLUMNS = ["task", "method", "points", "us_per_point", "max_residual_mm", "baseline", "speedup", "target",
           "target_met", "iterations", "note", "machine"]


def median_us(fun, repeats, points):
    """Median wall time of ``fun()`` over ``repeats`` calls, in µs per point."""
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fun()
        times.append(time.perf_counter() - t0)
    return 1e6 * float(np.median(times)) / points


def interleaved_us(funs, rounds, points):
    """Median wall time (µs per point) of each of ``funs``, called in turn ``rounds`` times.

    Taking the alternatives in turn, round after round, exposes them to the same load and clock changes,
    so their ratio is steadier than that of two separate timing loops. Each round takes them in a new
    random order (seeded), so that none keeps following the same other one (whose leftovers in the caches
    it would meet).
    """
    times = [[] for _ in funs]
    rng = np.random.default_rng(SEED)
    for _ in range(max(1, rounds)):
        for k in rng.permutation(len(funs)):
            t0 = time.perf_counter()
            funs[k]()
            times[k].append(time.perf_counter() - t0)
    return [1e6 * float(np.median(t)) / points for t in times]


def row(task, method, points, us, residual, **extra):
    out = {"task": task, "method": method, "points": int(points), "us_per_point": float(us),
           "max_residual_mm": float(residual), "baseline": "", "speedup": np.nan, "target": "", "target_met": "",
           "iterations": "", "note": ""}
    out.update(extra)
    return out


def relate(rows, baseline):
    """Fill ``baseline`` and ``speedup`` (baseline time / this time) of a task's rows."""
    base = next(r for r in rows if r["method"] == baseline)
    for r in rows:
        r["baseline"] = baseline
        r["speedup"] = base["us_per_point"] / r["us_per_point"]
    return rows


class Context:
    """Data shared by the tasks, built on first use."""

    def __init__(self, quick):
        self.quick = quick
        self.size = SIZES["quick" if quick else "full"]
        self._cal = None

    @property
    def cal(self):
        if self._cal is None:
            from invcal.study import pipeline

            self._cal = pipeline.run(SEED, self.quick)
        return self._cal

    def area_poses(self, count, seed):
        """``count`` desired poses drawn in the calibration area with valid nominal joint values.

        Drawn within the span of the grid's samples (``within="grid"``), where the networks
        interpolate what they learnt rather than extrapolate it.
        """
        from invcal.measure.area import CalibrationArea

        area = CalibrationArea()
        rng = np.random.default_rng(seed)
        T = area.poses_from_offsets(area.random_offsets(rng, 2 * count, within="grid"))
        q0, valid = area.commanded_joints(T)
        return T[valid][:count], q0[valid][:count]


def position_residual(T, T_reached):
    from invcal import pose_error

    return float(np.linalg.norm(pose_error(T, T_reached)[..., :3], axis=-1).max())


# --------------------------------------------------------------------------- tasks
#: A hand-written engine stays only where it beats the library alternative by this much, end to end.
KEEP = 1.3
def task_fk_jacobian(ctx):
    import pinocchio as pin

    from invcal import puma560
    from invcal.model.pinocchio_model import MM_PER_M, pinocchio_model

    N, repeats = ctx.size["fk_points"], ctx.size["repeats"]
    robot = puma560()
    q = np.random.default_rng(0).uniform(robot.lower, robot.upper, (N, robot.n))
    model, flange = pinocchio_model(robot)
    data = model.createData()
    T_pin, J_pin = np.empty((N, 4, 4)), np.empty((N, 6, robot.n))

    def pinocchio_loop():
        for k in range(N):
            pin.framesForwardKinematics(model, data, q[k])
            J_pin[k] = pin.computeFrameJacobian(model, data, q[k], flange, pin.LOCAL_WORLD_ALIGNED)
            T_pin[k] = data.oMf[flange].homogeneous

    robot.fk_jacobian(q[:10])
    ours = median_us(lambda: robot.fk_jacobian(q), repeats, N)
    theirs = median_us(pinocchio_loop, max(3, repeats // 3), N)
    T, J = robot.fk_jacobian(q)
    T_pin[:, :3, 3] *= MM_PER_M
    J_pin[:, :3] *= MM_PER_M
    residual = max(np.abs(T - T_pin).max(), np.abs(J - J_pin).max())
    from invcal.model.compiled_kinematics import CompiledKinematics

    compiled = CompiledKinematics(robot)  # compiled (or loaded) here: the compile task reports its time
    scalar = CompiledKinematics(robot, vector=False)  # CasADi's C of one point at a time
    Tc, Jc = compiled.fk_jacobian(q)
    Ts, Js = scalar.fk_jacobian(q)
    out = (np.empty_like(Tc), np.empty_like(Jc))
    compiled.fk_jacobian(q, out=out)
    alloc_c, ours_c, scalar_c = interleaved_us([lambda: compiled.fk_jacobian(q),
                                                lambda: compiled.fk_jacobian(q, out=out),
                                                lambda: scalar.fk_jacobian(q)], repeats, N)
    residual_c = max(np.abs(Tc - T).max(), np.abs(Jc - J).max(), np.abs(out[0] - T).max(),
                     np.abs(out[1] - J).max())  # against the numpy engine
    residual_s = max(np.abs(Ts - T).max(), np.abs(Js - J).max())
    from invcal.model.compiled import cos_sin_compiled

    engines = {"vector": "compiled C, 4 points at once (AVX2)", "casadi_c": "CasADi C, one point at a time",
               "casadi_vm": "NOT compiled (fallback)"}
    trig = "cos/sin by libmvec (AVX2)" if cos_sin_compiled() else "cos/sin by numpy"
    how = (f"{engines[compiled.engine]}, {compiled._batched.threads} threads, "
           + ("cos/sin by libmvec inside the kernel" if compiled._takes_q else trig))
    rows = [row("fk_jacobian", "invcal_batched", N, ours, residual, target="<= 0.5 us/point",
                target_met=ours <= 0.5),
            row("fk_jacobian", "invcal_compiled", N, alloc_c, residual_c, target="<= 0.1 us/point",
                target_met=alloc_c <= 0.1 and compiled.compiled,
                note=how + ", new arrays each call (as invcal_batched); residual against the numpy engine; wall "
                "time on the machine's cores, the other rows on one"),
            row("fk_jacobian", "invcal_compiled_out", N, ours_c, residual_c,
                note=how + ", into preallocated arrays (out=); timed in turn with invcal_compiled"),
            row("fk_jacobian", "invcal_compiled_casadi", N, scalar_c, residual_s,
                note=f"{engines[scalar.engine]} (vector=False), {scalar._batched.threads} threads, {trig}, new "
                     f"arrays each call; timed in turn with invcal_compiled; largest difference from it "
                     f"{max(np.abs(Ts - Tc).max(), np.abs(Js - Jc).max()):.1e}"),
            row("fk_jacobian", "pinocchio_loop", N, theirs, 0.0, note=f"pinocchio {pin.__version__}")]
    return relate(rows, "pinocchio_loop")


def task_rotations(ctx):
    """``pose_error`` (the identification residual and every solver's step) with invcal's rotation
    conversions against :class:`scipy.spatial.transform.Rotation`, on 10,000 pose pairs a few mrad apart
    (the pose errors of a calibration) and on 10,000 pairs at any angle."""
    from scipy.spatial.transform import Rotation

    from invcal import pose_error
    from invcal.model import pose, rotations

    N, repeats = ctx.size["fk_points"], ctx.size["repeats"]
    rng = np.random.default_rng(5)
    rows = []

    def scipy_rotvec(R):
        return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(R.shape[:-1])

    for case, scale in (("small", 3e-3), ("any", None)):
        Ta = np.tile(np.eye(4), (N, 1, 1))
        Ta[:, :3, :3] = Rotation.random(N, rng=rng).as_matrix()
        Ta[:, :3, 3] = rng.uniform(-800, 800, (N, 3))
        Td = Ta.copy()
        if scale is None:
            Td[:, :3, :3] = Rotation.random(N, rng=rng).as_matrix()
        else:
            Td[:, :3, :3] = rotations.matrix_from_rotvec(rng.normal(0, scale, (N, 3))) @ Ta[:, :3, :3]
        hand = pose.rotvec_from_matrix

        def with_scipy():
            pose.rotvec_from_matrix = scipy_rotvec
            try:
                return pose_error(Td, Ta)
            finally:
                pose.rotvec_from_matrix = hand

        e_ours, e_scipy = pose_error(Td, Ta), with_scipy()
        ours, theirs = interleaved_us([lambda: pose_error(Td, Ta), with_scipy], 4 * repeats, N)
        diff = float(np.abs(e_ours[:, 3:] - e_scipy[:, 3:]).max())
        rows += relate([row("rotations", f"invcal_pose_error_{case}", N, ours, 0.0,
                            note=f"largest |rotvec - scipy's| {diff:.1e} rad; kept if >= {KEEP}x scipy"),
                        row("rotations", f"scipy_pose_error_{case}", N, theirs, 0.0,
                            note=f"scipy {__import__('scipy').__version__} Rotation.from_matrix().as_rotvec()")],
                       f"scipy_pose_error_{case}")
    return rows


def _rtb_robot(robot):
    """roboticstoolbox ETS of a plain D-H robot (m), and its joint offsets (the C++ solver takes none)."""
    import roboticstoolbox as rtb

    links = [rtb.RevoluteDH(d=robot.d[i] / 1000.0, a=robot.a[i] / 1000.0, alpha=robot.alpha[i])
             for i in range(robot.n)]
    return rtb.DHRobot(links, name=robot.name or "robot").ets(), np.array(robot.theta_offset)


def task_inverse(ctx):
    from invcal import pose_error
    from invcal.compensate.optimisation import IpoptOptimisation, KinematicCalibration
    from invcal.compensate.realtime import RealtimeCompensator
    from invcal.compensate.solvers import solve_pose
    from invcal.model.puma560 import puma560_actual

    robot = puma560_actual()
    Nb, Nl, repeats = ctx.size["inverse_batched"], ctx.size["inverse_loop"], ctx.size["repeats"]
    T, q0 = ctx.area_poses(Nb, seed=1)
    Tl, q0l = T[:Nl], q0[:Nl]

    sol = solve_pose(robot, T, q0)
    batched = median_us(lambda: solve_pose(robot, T, q0), repeats, Nb)
    rows = [row("inverse", "invcal_batched_lm", Nb, batched, position_residual(T, robot.fk(sol.q)),
                iterations=float(sol.iterations.mean()), note=f"converged {sol.converged.mean():.3f}")]

    from invcal.compensate.compiled_inverse import CompiledInverse

    inverse = CompiledInverse(robot)
    one_thread = CompiledInverse(robot, threads=1)  # the same library, on the calling thread alone
    scalar = CompiledInverse(robot, vector=False)  # CasADi's C of one point at a time, the same values
    q_c, conv_c, fast_c = inverse.solve(T, q0)
    by_pass = list(inverse.accepted_by_pass)  # of these points (later calls overwrite it)
    one_thread.solve(T, q0)
    q_s, conv_s, fast_s = scalar.solve(T, q0)
    compiled_us, one_us, scalar_us = interleaved_us(
        [lambda: inverse.solve(T, q0), lambda: one_thread.solve(T, q0), lambda: scalar.solve(T, q0)],
        max(repeats, 31), Nb)
    T_more, q0_more = ctx.area_poses(Nb + Nb // 10, seed=2)  # a partial last chunk
    more_us = median_us(lambda: inverse.solve(T_more, q0_more), max(repeats, 31), len(T_more))
    how = {"vector": "compiled C, 4 points at once (AVX2)", "casadi_c": "CasADi C, one point at a time",
           "casadi_vm": "NOT compiled (fallback)"}
    rows.append(row("inverse", "invcal_compiled_batched", Nb, compiled_us, position_residual(T, robot.fk(q_c)),
                    target="<= 2 us/point to 1e-9 mm", target_met=bool(compiled_us <= 2.0 and conv_c.all()
                                                                       and inverse.compiled),
                    note=f"{how[inverse.engine]}, {inverse.steps} Newton "
                         f"steps a pass, {inverse.passes} passes at most; wall time on "
                         f"{inverse.threads} threads (one thread {one_us:.2f} us/point; "
                         f"{len(T_more)} points, a partial last chunk: {more_us:.2f}); points accepted by each pass "
                         f"{by_pass}; fast path {fast_c.mean():.3f}, converged {conv_c.mean():.3f}; "
                         f"largest |q - batched LM| {np.abs(q_c - sol.q).max():.1e} rad"))
    rows.append(row("inverse", "invcal_compiled_batched_casadi", Nb, scalar_us, position_residual(T, robot.fk(q_s)),
                    note=f"{how[scalar.engine]} (vector=False), {scalar.threads} threads, timed in turn with "
                         f"invcal_compiled_batched; largest |q - invcal_compiled_batched| "
                         f"{np.abs(q_s - q_c).max():.1e} rad, fast path {fast_s.mean():.3f}"))

    realtime = RealtimeCompensator(KinematicCalibration(robot))
    out = [realtime(Tl[k], q0l[k]) for k in range(Nl)]
    retried = realtime.retries
    loop_us = median_us(lambda: [realtime(Tl[k], q0l[k]) for k in range(Nl)], max(repeats, 101), Nl)
    rows.append(row("inverse", "invcal_realtime_loop", Nl, loop_us,
                    position_residual(Tl, robot.fk(np.array([o.q for o in out]))),
                    note=f"fast path {np.mean([o.fast for o in out]):.3f}, retried {retried / Nl:.3f}"))

    ipopt = IpoptOptimisation(robot)
    res = ipopt.compensate(Tl, q0l)
    ipopt_us = median_us(lambda: ipopt.compensate(Tl, q0l), max(1, repeats // 5), Nl)
    rows.append(row("inverse", "casadi_ipopt_loop", Nl, ipopt_us, position_residual(Tl, robot.fk(res.q)),
                    iterations=float(res.iterations.mean()), note=f"converged {res.success.mean():.3f}"))
    try:
        import roboticstoolbox as rtb
    except ImportError:
        rows.append(row("inverse", "rtb_ik_LM", 0, np.nan, np.nan, note="roboticstoolbox not installed"))
    else:
        ets, offset = _rtb_robot(robot)
        Tm = Tl.copy()
        Tm[:, :3, 3] /= 1000.0

        def rtb_loop():
            return [ets.ik_LM(Tm[k], q0=q0l[k] + offset, tol=5e-25, joint_limits=False, ilimit=50, slimit=1)
                    for k in range(Nl)]

        sols = rtb_loop()
        q_rtb = np.array([np.asarray(s.q) for s in sols]) - offset
        rtb_us = median_us(rtb_loop, repeats, Nl)
        rows.append(row("inverse", "rtb_ik_LM", Nl, rtb_us, position_residual(Tl, robot.fk(q_rtb)),
                        iterations=float(np.mean([s.iterations for s in sols])),
                        note=f"roboticstoolbox {rtb.__version__}, success {np.mean([s.success for s in sols]):.3f}"))
    rows = relate(rows, "casadi_ipopt_loop")
    rows[0]["target"] = ">= 100x casadi_ipopt_loop and faster than rtb_ik_LM"
    rtb_row = rows[-1]
    rows[0]["target_met"] = bool(rows[0]["speedup"] >= 100
                                 and (np.isnan(rtb_row["us_per_point"]) or batched < rtb_row["us_per_point"]))
    e = pose_error(T, robot.fk(sol.q))
    rows[0]["note"] += f", largest rotation residual {np.linalg.norm(e[:, 3:], axis=1).max():.1e} rad"
    return rows


def task_hopfield(ctx):
    import cvxpy as cp

    from invcal import pose_error, puma560
    from invcal.compensate.hopfield import _modes, hopfield_stable_state

    N, Nc, repeats = ctx.size["hopfield"], ctx.size["hopfield_cvxpy"], ctx.size["repeats"]
    T, q0 = ctx.area_poses(N, seed=2)
    J = puma560().jacobian(q0)
    dx = pose_error(T, ctx.cal.ident_paper.robot.fk(q0))
    Q, Lam = np.ones(6), np.zeros(6)

    def modal():
        s, V, c, r, null = _modes(J, dx, Q, Lam, 1e6)
        phi = np.where(null, 0.0, 1.0 / np.where(null, 1.0, s))
        return r * np.einsum("...ij,...j->...i", V, phi * c)

    def residual(Jk, dxk, dq):
        return float(np.linalg.norm((dxk - np.einsum("...ij,...j->...i", Jk, dq))[..., :3], axis=-1).max())

    dq = hopfield_stable_state(J, dx, Q, Lam)
    fast = median_us(lambda: hopfield_stable_state(J, dx, Q, Lam), repeats, N)
    modal_us = median_us(modal, max(3, repeats // 3), N)
    agree_modal = float(np.abs(modal() - dq).max())

    Jp, dxp = cp.Parameter((6, 6)), cp.Parameter(6)
    v = cp.Variable(6)
    problem = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(dxp - Jp @ v) + 0.5 * cp.sum(cp.multiply(Lam, v**2))))

    def cvxpy_loop():
        out = np.empty((Nc, 6))
        for k in range(Nc):
            Jp.value, dxp.value = J[k], dx[k]
            problem.solve(solver=cp.CLARABEL)
            out[k] = v.value
        return out

    dq_cvx = cvxpy_loop()
    cvx_us = median_us(cvxpy_loop, max(1, repeats // 5), Nc)
    rows = [row("hopfield", "invcal_stable_state", N, fast, residual(J, dx, dq), target="<= 1 us/point",
                target_met=fast <= 1.0, note=f"largest |dq - cvxpy| {np.abs(dq[:Nc] - dq_cvx).max():.1e} rad"),
            row("hopfield", "invcal_modal", N, modal_us, residual(J, dx, modal()),
                note=f"largest |dq - stable_state| {agree_modal:.1e} rad"),
            row("hopfield", "cvxpy_clarabel_loop", Nc, cvx_us, residual(J[:Nc], dx[:Nc], dq_cvx),
                note=f"cvxpy {cp.__version__}")]
    return relate(rows, "cvxpy_clarabel_loop")


def task_pisigma(ctx):
    from invcal import puma560
    from invcal.compensate.newton import NewtonRaphson
    from invcal.evaluate.accuracy import evaluate

    N, repeats = ctx.size["pisigma"], ctx.size["repeats"]
    cal = ctx.cal
    T, q0 = ctx.area_poses(N, seed=3)
    net = cal.compensators["pisigma"]
    rows = []
    dq = net.predict(q0)
    us = median_us(lambda: net.predict(q0), repeats, N)
    rows.append(row("pisigma", "pisigma_inference", N, us, evaluate(cal.truth, T, q0 + dq)[0].max(),
                    target="<= 0.2 us/point", target_met=us <= 0.2,
                    note=f"{net.n_weights} weights; the paper counts ~600 operations"))
    for k in (1, 2):
        nr = NewtonRaphson(puma560(), cal.ident_paper.robot, iterations=k)
        res = nr.compensate(T, q0)
        us = median_us(lambda: nr.compensate(T, q0), max(3, repeats // 2), N)
        rows.append(row("pisigma", f"newton_raphson_{k}", N, us, evaluate(cal.truth, T, res.q)[0].max(),
                        iterations=k, note=f"the paper counts ~{720 * k} operations"))
    return relate(rows, "newton_raphson_2")


def task_identification(ctx):
    from invcal import puma560
    from invcal.identify.identification import PAPER_WEIGHTS, identify

    cal = ctx.cal
    meas = cal.data.measurements.subset(cal.data.subsets.identification)
    model = puma560().with_hayati()
    rows = []
    # the tolerances of studies/table2.py: IPOPT's scaled NLP error 1e-10; BFGS's gradient norm 1e-8
    # (below that BFGS stops on "precision loss" at the same objective)
    for method, tol in (("ipopt", 1e-10), ("bfgs", 1e-8)):
        res = identify(model, meas, PAPER_WEIGHTS, method=method, tol=tol)
        times = [res.time_s] + [identify(model, meas, PAPER_WEIGHTS, method=method, tol=tol).time_s
                                for _ in range(max(0, ctx.size["repeats"] // 5 - 1))]
        rows.append(row("identification", method, len(meas.q), 1e6 * float(np.median(times)) / len(meas.q),
                        np.linalg.norm(res.residuals[:, :3], axis=1).max(), iterations=res.iterations,
                        note=f"{'success' if res.success else 'FAILED'}: {res.status}; solve "
                             f"{np.median(times):.3f} s; objective {res.objective:.6g} mm^2"))
    return relate(rows, "bfgs")


def task_single_point(ctx):
    from invcal.compensate.optimisation import IpoptOptimisation
    from invcal.compensate.realtime import (
        NEWTON_STEPS,
        RETRY_STEPS,
        RealtimeCompensator,
    )
    from invcal.evaluate.accuracy import evaluate
    from invcal.study import pipeline

    cal = ctx.cal
    K, repeats = ctx.size["single_points"], ctx.size["repeats"]
    idx = cal.data.subsets.test[:K]
    T, q0, M = cal.data.desired[idx], cal.data.q_nominal[idx], cal.data.measurements.T[idx]
    rows, made = [], []
    for name in pipeline.METHODS[1:]:
        # Table 3's optimisation is IPOPT's (its row below); its real-time form is the batched LM engine's
        comp = cal.fast_optimisation if name == "optimisation" else cal.compensators[name]
        try:
            rt = RealtimeCompensator(comp)
        except TypeError as exc:  # the practitioner's baselines without a real-time form (GP, MLP, ...)
            if "no real-time form" not in str(exc):
                raise
            continue
        out = [rt(T[k], q0[k], M[k]) for k in range(K)]
        made.append((name, rt, out, rt.retries))
        if name == "kinematic_calibration":
            # the step counts' decision, measured: four steps and no retry, in the same rounds (no target)
            four = RealtimeCompensator(comp, newton_steps=4, retry_steps=0)
            made.append((name + "_4_steps_no_retry", four, [four(T[k], q0[k], M[k]) for k in range(K)], 0))

    def loop(rt):
        return lambda: [rt(T[k], q0[k], M[k]) for k in range(K)]

    # a loop over K poses takes well under a millisecond: 101 loops of each method, taken in turn, so that a
    # slow spell of the machine (other work on its cores) falls on a few loops of every method rather than on
    # all the loops of one
    latency = interleaved_us([loop(rt) for _, rt, _, _ in made], max(repeats, 101), K)

    def per_call(rt, rounds=11):
        """Median, 99th percentile and largest time of one call (µs, the timer's own ~0.1 µs included)."""
        times = []
        for _ in range(rounds):
            for k in range(K):
                t0 = time.perf_counter()
                rt(T[k], q0[k], M[k])
                times.append(time.perf_counter() - t0)
        return 1e6 * np.percentile(times, 50), 1e6 * np.percentile(times, 99), 1e6 * max(times)

    for (name, rt, out, retried), us in zip(made, latency):
        q = np.array([o.q for o in out])
        calls = "one call at a time: median {:.2f}, p99 {:.2f}, largest {:.1f} us".format(*per_call(rt))
        if name.endswith("_4_steps_no_retry"):
            rows.append(row("single_point", name, K, us, evaluate(cal.truth, T, q)[0].max(), speedup=CYCLE_US / us,
                            baseline="25 ms cycle", note=f"{'CasADi C' if rt.compiled else 'NOT compiled (fallback)'}; "
                            f"the kinematic calibration with 4 Newton steps and no retry (the default is "
                            f"{NEWTON_STEPS} and {RETRY_STEPS}); fast path {np.mean([o.fast for o in out]):.2f}; "
                            f"{calls}"))
            continue
        batched = median_us(lambda: [cal.compensate(name, idx[k : k + 1]) for k in range(min(K, 20))],
                            max(3, repeats // 3), min(K, 20))
        rows.append(row("single_point", name, K, us, evaluate(cal.truth, T, q)[0].max(),
                        target="<= 5 us", target_met=bool(us <= 5.0 and rt.compiled), speedup=CYCLE_US / us,
                        baseline="25 ms cycle",
                        note=f"{'CasADi C' if rt.compiled else 'NOT compiled (fallback)'}; fast path "
                             f"{np.mean([o.fast for o in out]):.2f}"
                             + (f", retried {retried / K:.2f}" if rt.retry_function is not None else "")
                             + f"; {calls}; batched API on one pose {batched:.0f} us"))
    ipopt = IpoptOptimisation(cal.ident_ours.robot)
    res = ipopt.compensate(T, q0, M)
    us = median_us(lambda: ipopt.compensate(T, q0, M), max(1, repeats // 5), K)
    rows.append(row("single_point", "optimisation_ipopt", K, us, evaluate(cal.truth, T, res.q)[0].max(),
                    speedup=CYCLE_US / us, baseline="25 ms cycle", iterations=float(res.iterations.mean())))
    return rows


def task_reproduce(ctx):
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "invcal", "reproduce", "--out", out,
               "--tuning", str(Path(__file__).resolve().parents[1] / "results" / "tuning.csv")] + \
            (["--quick"] if ctx.quick else [])
        t0 = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True)
        seconds = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"invcal reproduce failed:\n{done.stderr[-2000:]}")
    return [row("reproduce", "invcal_reproduce" + ("_quick" if ctx.quick else ""), 1, 1e6 * seconds, np.nan,
                target="<= 120 s", target_met=seconds <= 120.0, note=f"{seconds:.1f} s wall, fresh process")]


def task_tracker_convergence(ctx):
    """Small-workspace tracker identification: the old default (exact Hessian, no prior) against ``invcal
    identify``'s defaults (Gauss-Newton, the default prior, empirical-Bayes noise), per arm of ``TRACKER_ARMS``."""
    from invcal.cli import build_parser
    from invcal.cli.identify import identify_options
    from invcal.identify.identification import PoseWeights, identify
    from invcal.measure.tracker_cases import TRACKER_ARMS, small_workspace_tracker

    # the CLI's own defaults, parsed from a command line without options (nothing is read or run)
    cli = build_parser().parse_args(["identify", "robot.toml", "tracker.csv", "--out", "identified"])
    # --quick: the old path stops at 300 iterations (it may run to the library's 3000 otherwise)
    old_max_iter = 300 if ctx.quick else 3000
    rows = []
    for arm, (kind, centre, seed) in TRACKER_ARMS.items():
        case = small_workspace_tracker(kind, centre, seed)
        model, meas = case["model"], case["meas"]
        M = len(meas.q)

        old = {"frames": True, "max_iter": old_max_iter}  # identify()'s own defaults otherwise
        new = {"weights": PoseWeights(cli.balance),
               **identify_options(cli, model, meas, not cli.no_frames)}  # as _cmd_identify calls it
        pair = []
        for method, options, repeats in ((f"{arm}_exact_no_prior", old, 1),
                                         (f"{arm}_cli_default", new, max(1, ctx.size["repeats"] // 5))):
            runs = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                res = identify(model, meas, **options)
                runs.append((res.time_s, time.perf_counter() - t0))
            solve_s, wall_s = (float(np.median(v)) for v in zip(*runs))
            pred = res.robot.fk(case["q_hold"])[:, :3, 3]
            rms_true = float(np.sqrt(np.mean(np.sum((pred - case["p_hold_true"]) ** 2, axis=1))))
            rms_meas = float(np.sqrt(np.mean(np.sum((pred - case["p_hold_meas"]) ** 2, axis=1))))
            drift = float(np.linalg.norm(res.robot.tool[:3, 3] - case["tool_true"]))
            rounds = len(res.extra.get("rounds", [])) or 1
            note = (f"{res.status}; solve {solve_s:.2f} s of a {wall_s:.2f} s identify() call (the rest: registration, "
                    f"free set, problem set-up, posterior); held-out RMS {1e3 * rms_true:.2f} um vs truth, "
                    f"{1e3 * rms_meas:.2f} um vs measured; tool point {drift:.2f} mm from the truth; "
                    f"{int(res.free.sum())} parameters, {rounds} solve{'s' if rounds > 1 else ''}, seed {seed}")
            extra = {"iterations": res.iterations, "note": note}
            if options is new:
                extra.update(target="<= 50 iterations, <= 5 s a call", target_met=bool(
                    res.success and res.iterations <= 50 and wall_s <= 5.0))
            else:
                extra["note"] += f"; max_iter {old_max_iter}"
            pair.append(row("tracker_convergence", method, M, 1e6 * solve_s / M, rms_true, **extra))
        rows += relate(pair, pair[0]["method"])
    return rows


def task_identification_jacobian(ctx):
    """The identification residual and its Jacobian at 10,000 poses, the batched engine's two paths: numpy
    (:func:`invcal.identify.least_squares.residual_jacobian`, the identification Jacobian and the error chart)
    and the same residual differentiated by CasADi and compiled to C
    (:func:`invcal.identify.least_squares.rows_function`, a serial map over chunks, 2 threads); then the
    objective's value, gradient and Gauss-Newton Hessian (:class:`~invcal.identify.least_squares.BatchedObjective`)
    both ways."""
    from invcal import puma560
    from invcal.identify.identifiability import parameter_scales
    from invcal.identify.least_squares import (
        BatchedObjective,
        residual_jacobian,
        rows_function,
    )
    from invcal.model.compiled import BatchedFunction

    N, repeats = ctx.size["fk_points"], ctx.size["repeats"]
    rng = np.random.default_rng(SEED)
    model = puma560().with_hayati().with_frames(np.eye(4), np.eye(4))
    p = len(model.error_names(True))
    d0 = np.where(model.error_is_length(True), rng.normal(0, 0.5, p), rng.normal(0, 1e-3, p))
    robot = model.with_errors(d0)
    q = rng.uniform(0.6 * model.lower, 0.6 * model.upper, (N, model.n))
    T = robot.fk(q)
    T[:, :3, 3] += rng.normal(0, 0.01, (N, 3))

    def numpy_path():
        e, J = residual_jacobian(robot, q, T, frames=True)
        return e, (J.reshape(-1, p) @ model.error_chart(d0, True)).reshape(N, 6, p)

    # compiled (or loaded) here: see the compile task
    batched = BatchedFunction(rows_function(model, frames=True), shared=(2, 3, 4))
    T_rows = np.ascontiguousarray(T.reshape(N, 16))

    def compiled_path():
        e, _, J = batched(q, T_rows, d0, model.base.ravel(), model.tool.ravel())
        return e, J.reshape(N, 6, p)

    e_np, J_np = numpy_path()
    e_c, J_c = compiled_path()
    residual = max(np.abs(e_np - e_c).max(), np.abs(J_np - J_c).max())
    ours, theirs = interleaved_us([numpy_path, compiled_path], repeats, N)
    how = ("CasADi C, " if batched.compiled else "NOT compiled (fallback), ") + f"{batched.threads} threads"
    rows = [row("identification_jacobian", "invcal_numpy", N, ours, np.abs(e_np).max(),
                note=f"residual and Jacobian (6 x {p}) per pose; the batched engine's rows (its default)"),
            row("identification_jacobian", "invcal_compiled", N, theirs, residual,
                note=f"{how}; max difference from the numpy path {residual:.2g}; the batched engine's rows with "
                     "compiled=True")]
    free = np.ones(p, dtype=bool)
    scale = parameter_scales(model, True)
    objectives = [BatchedObjective(model, q, T, np.ones(6), free, scale, True, compiled=c) for c in (False, True)]
    x = d0 / scale
    f_np, g_np, H_np = objectives[0].derivatives(x)
    f_c, g_c, H_c = objectives[1].derivatives(x)
    diff = max(abs(f_np - f_c) / abs(f_np), np.abs(g_np - g_c).max() / np.abs(g_np).max(),
               np.abs(H_np - H_c).max() / np.abs(H_np).max())

    def evaluate(objective):
        objective._derivatives = (None, None)  # a fresh evaluation each call, not the cached one
        return objective.derivatives(x)

    t_np, t_c = interleaved_us([lambda: evaluate(objectives[0]), lambda: evaluate(objectives[1])], repeats, N)
    rows += [row("identification_jacobian", "objective_numpy", N, t_np, 0.0,
                 note="BatchedObjective.derivatives (value, gradient, Gauss-Newton Hessian), rows by numpy"),
             row("identification_jacobian", "objective_compiled", N, t_c, 0.0,
                 note=f"the same, rows by compiled C ({'in use' if objectives[1].compiled else 'NOT compiled'}); "
                      f"largest relative difference of f, g, H from the numpy path {diff:.2g}")]
    return relate(rows, "invcal_numpy")


#: Poses of the ``identification_scale`` task, and the largest the graph engine (IPOPT as it was) runs at.
SCALE_POSES = {"full": (120, 1000, 5000, 20000, 100000), "quick": (120, 1000, 5000)}
SCALE_GRAPH_MAX = 20000
#: Runs ``invcal`` with its arguments and writes the process's own peak resident memory (``VmHWM``, kB: the
#: high-water mark of this program's memory, which ``exec`` starts afresh) to ``$INVCAL_BENCH_HWM`` at exit;
#: ``ru_maxrss`` of a child would count the pages of the benchmark process it was forked from.
_MEASURED = """
import atexit, os, sys

def _peak():
    with open("/proc/self/status") as status:
        kb = next(line.split()[1] for line in status if line.startswith("VmHWM:"))
    with open(os.environ["INVCAL_BENCH_HWM"], "w") as out:
        out.write(kb)

atexit.register(_peak)
if sys.argv[1] == "--graph-today":  # invcal identify as it was: the graph engine, IPOPT's default watchdog
    del sys.argv[1]
    import invcal.identify.identification as ident
    ident.IPOPT_OPTIONS.pop("ipopt.watchdog_shortened_iter_trigger")
    plain = ident.identify
    ident.identify = lambda *args, **kwargs: plain(*args, **{**kwargs, "engine": "graph"})
from invcal.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _run_measured(cmd):
    """Run ``python -c _MEASURED cmd...``; ``(returncode, wall s, peak resident memory MB, stderr)``."""
    with tempfile.TemporaryDirectory() as folder:
        peak = Path(folder) / "hwm_kb"
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-c", _MEASURED, *cmd], capture_output=True, text=True,
                              env={**os.environ, "INVCAL_BENCH_HWM": str(peak)})
        seconds = time.perf_counter() - t0
        peak_mb = float(peak.read_text()) / 1024.0 if peak.exists() else float("nan")
    return done.returncode, seconds, peak_mb, done.stderr


def _identified_errors(folder):
    """``{(link, parameter, unit): error}`` of the identified errors in ``folder/parameters.csv``."""
    import pandas as pd

    frame = pd.read_csv(Path(folder) / "parameters.csv")
    return {(str(k), str(p), str(u)): float(v) for k, p, u, v in zip(frame["link"], frame["parameter"],
                                                                     frame["unit"], frame["error"])}


def task_identification_scale(ctx):
    """``invcal identify puma560`` (default options) on ``invcal simulate --points random:N`` data: wall time and
    peak memory of the command, the batched engine against the graph engine with IPOPT as it was."""
    rows = []
    sizes = SCALE_POSES["quick" if ctx.quick else "full"]
    with tempfile.TemporaryDirectory() as work:
        for N in sizes:
            data = Path(work) / f"random{N}.csv"
            done = subprocess.run([sys.executable, "-m", "invcal", "simulate", "--points", f"random:{N}", "--seed",
                                   "3", "--out", str(data)], capture_output=True, text=True)
            if done.returncode != 0:
                raise RuntimeError(f"invcal simulate failed:\n{done.stderr[-2000:]}")
            results = {}
            for engine in ("batched", "graph_today"):
                if engine == "graph_today" and N > SCALE_GRAPH_MAX:
                    rows.append(row("identification_scale", f"graph_today_{N}", N, np.nan, np.nan,
                                    note=f"not run: above {SCALE_GRAPH_MAX} poses (its time and memory grow "
                                         "per pose, see the rows below this size)"))
                    continue
                out = Path(work) / f"{engine}{N}"
                args = ["identify", "puma560", str(data), "--out", str(out)]
                code, seconds, peak_mb, err = _run_measured((["--graph-today"] if engine != "batched" else []) + args)
                summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
                ok = code == 0 and summary.get("success") is True
                results[engine] = _identified_errors(out) if ok else None
                note = (f"{seconds:.2f} s wall, peak {peak_mb:.0f} MB; {summary.get('status', err.strip()[-200:])}, "
                        f"{summary.get('iterations', '?')} IPOPT iterations, solve {summary.get('seconds', np.nan):.2f} s; "
                        f"exit {code}")
                extra = {"iterations": summary.get("iterations", ""), "note": note}
                if engine == "batched":
                    limit = {20000: 5.0, 100000: 20.0}.get(N)
                    extra["target"] = "success" + (f", <= {limit:g} s" if limit else "") + ", <= 2 GB"
                    extra["target_met"] = bool(ok and peak_mb <= 2048 and (limit is None or seconds <= limit))
                rows.append(row("identification_scale", f"{engine}_{N}", N, 1e6 * seconds / N,
                                summary.get("position_max_mm", np.nan), **extra))
            if results.get("batched") and results.get("graph_today"):
                a, b = results["batched"], results["graph_today"]
                mm = max(abs(a[k] - b[k]) for k in a if k[2] == "mm")
                rad = max(abs(a[k] - b[k]) for k in a if k[2] == "rad")
                rows[-1]["note"] += f"; identified errors differ from the batched engine's by {mm:.2g} mm, {rad:.2g} rad"
                rows[-2]["note"] += f"; vs graph: {mm:.2g} mm, {rad:.2g} rad"
                rows[-2]["target_met"] = bool(rows[-2]["target_met"] and mm <= 1e-6 and rad <= 1e-9)
                rows[-2]["target"] += ", same errors as graph to 1e-6 mm / 1e-9 rad"
            # the batched row and the graph row (run or not): speedup = IPOPT as it was over the batched engine
            rows[-2:] = relate(rows[-2:], f"graph_today_{N}" if N <= SCALE_GRAPH_MAX else f"batched_{N}")
    return rows


def task_compile(ctx):
    """What the run compiled or loaded (:data:`invcal.model.compiled.EVENTS`): compile time, never per point.

    Run last: it reports the compilations of every task before it. The benchmark runs with its own empty
    cache folder (``main``), so every library is compiled here once: the first run's cost.
    """
    from invcal.model import compiled, vectorised

    rows = []
    for name, key, action, seconds in compiled.EVENTS:
        rows.append(row("compile", name, 1, seconds * 1e6, np.nan,
                        note=f"{action} in {seconds:.3f} s; {key if action == 'fallback' else 'key ' + key}"))
    total = sum(e[3] for e in compiled.EVENTS if e[2] == "compiled")
    rows.append(row("compile", "total", 1, total * 1e6, np.nan,
                    note=f"compile time of the whole run, {total:.2f} s (µs in the per-point column); "
                         f"{sum(e[2] == 'compiled' for e in compiled.EVENTS)} compiled, "
                         f"{sum(e[2] == 'loaded' for e in compiled.EVENTS)} loaded, "
                         f"{sum(e[2] == 'fallback' for e in compiled.EVENTS)} fallback; compiler "
                         f"{(compiled.compiler() or ('', 'none'))[1]}, flags {' '.join(compiled.FLAGS)} (four-point kernels "
                         f"{' '.join(vectorised.FLAGS)})"))
    return rows


TASKS = {"fk_jacobian": task_fk_jacobian, "rotations": task_rotations, "inverse": task_inverse, "hopfield": task_hopfield,
         "pisigma": task_pisigma, "identification": task_identification, "single_point": task_single_point,
         "reproduce": task_reproduce, "tracker_convergence": task_tracker_convergence,
         "identification_jacobian": task_identification_jacobian, "identification_scale": task_identification_scale,
         "compile": task_compile}


# --------------------------------------------------------------------------- output
def machine() -> dict:
    import casadi
    import cvxpy
    import pinocchio

    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "machine": platform.machine(), "system": platform.system(),
            "python": platform.python_version(), "numpy": np.__version__, "casadi": casadi.__version__,
            "pinocchio": pinocchio.__version__, "cvxpy": cvxpy.__version__}


def markdown(frame, info) -> str:
    def fmt(v, digits=3):
        if isinstance(v, str):
            return v
        if v is None or (isinstance(v, float) and np.isnan(v)):
            return ""
        return f"{v:.{digits}g}"

    lines = [f"Measured by `python benchmarks/run.py` on {info['cpu']} ({info['cores']} cores), Python "
             f"{info['python']}, numpy {info['numpy']}, CasADi {info['casadi']}; medians of repeated runs. "
             "`speedup` is the baseline's time over the method's (for `single_point`: the 25 ms cycle over the "
             "latency).", "",
             "| task | method | points | µs per point | max residual (mm) | speedup | vs | target | met | note |",
             "|---|---|---:|---:|---:|---:|---|---|---|---|"]
    for r in frame.to_dict("records"):
        met = {True: "yes", False: "**no**"}.get(r["target_met"], "")
        iterations = r["iterations"]
        if iterations not in ("", None) and not (isinstance(iterations, float) and np.isnan(iterations)):
            r["note"] = f"{float(iterations):.3g} iterations (mean); {r['note']}"
        lines.append(f"| {r['task']} | {r['method']} | {r['points']} | {fmt(r['us_per_point'])} | "
                     f"{fmt(r['max_residual_mm'], 2)} | {fmt(r['speedup'])} | {r['baseline']} | {r['target']} | {met} | "
                     f"{r['note']} |")
    return "\n".join(lines) + "\n"


def update_readme(path, table):
    text = Path(path).read_text()
    start, end = "<!-- benchmarks -->", "<!-- /benchmarks -->"
    if start not in text or end not in text:
        raise SystemExit(f"{path}: no '{start}' ... '{end}' markers to put the table between")
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    from invcal.fileio import atomic_write_text

    atomic_write_text(path, head + start + "\n" + table + end + tail)


def profile_text(fun, ctx, top=25) -> str:
    prof = cProfile.Profile()
    prof.enable()
    fun(ctx)
    prof.disable()
    stream = io.StringIO()
    pstats.Stats(prof, stream=stream).sort_stats("tottime").print_stats(top)
    return stream.getvalue()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="reduced sizes, under a minute")
    parser.add_argument("--out", default="results/benchmarks.csv", help="CSV to write (default %(default)s)")
    parser.add_argument("--tasks", default=",".join(TASKS), help="comma-separated subset of: " + ", ".join(TASKS))
    parser.add_argument("--readme", help="also put the table between the <!-- benchmarks --> markers of this file")
    args = parser.parse_args(argv)
    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    unknown = sorted(set(tasks) - set(TASKS))
    if unknown:
        parser.error(f"unknown tasks {unknown}; choose from {list(TASKS)}")

    import pandas as pd

    from invcal.fileio import atomic_write_text

    # an empty cache of compiled libraries: the compile task reports what a first run compiles
    if "INVCAL_CACHE_DIR" not in os.environ:
        import atexit
        import shutil

        cache = tempfile.mkdtemp(prefix="invcal-benchmark-cache-")
        atexit.register(shutil.rmtree, cache, True)
        os.environ["INVCAL_CACHE_DIR"] = cache
    ctx = Context(args.quick)
    info = machine()
    print(f"machine: {info['cpu']}, {info['cores']} cores, Python {info['python']}, numpy {info['numpy']}",
          flush=True)
    rows, missed = [], []
    t_all = time.perf_counter()
    for k, name in enumerate(tasks, 1):
        t0 = time.perf_counter()
        print(f"[{k}/{len(tasks)}] {name} ...", end=" ", flush=True)
        task_rows = TASKS[name](ctx)
        rows.extend(task_rows)
        print(f"{time.perf_counter() - t0:.1f} s", flush=True)
        for r in task_rows:
            flag = {True: "met", False: "MISSED"}.get(r["target_met"], "")
            print(f"    {r['method']:<24} {r['points']:>6} pts {r['us_per_point']:>12.3f} us/pt  "
                  f"residual {r['max_residual_mm']:.2e} mm  speedup {r['speedup']:.3g}  {r['target']} {flag}")
            if r["target_met"] is False:
                missed.append((name, r["method"]))
    for r in rows:
        r["machine"] = f"{info['cpu']}, {info['cores']} cores, {info['system']} {info['machine']}, Python {info['python']}"
    frame = pd.DataFrame(rows, columns=COLUMNS)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, frame.to_csv(index=False))
    record = {"script": "benchmarks/run.py", "quick": args.quick, "seed": SEED, "tasks": tasks,
              "sizes": ctx.size, "machine": info, "wall_s": time.perf_counter() - t_all,
              "missed_targets": [f"{t}/{m}" for t, m in missed]}
    atomic_write_text(out.with_suffix(".json"), json.dumps(record, indent=1) + "\n")
    table = markdown(frame, info)
    atomic_write_text(out.with_suffix(".md"), table)
    if args.readme:
        update_readme(args.readme, table)
    for task in sorted({t for t, _ in missed} - {"reproduce"}):  # reproduce runs in a subprocess: nothing to profile
        text = profile_text(TASKS[task], ctx)
        path = out.with_name(f"{out.stem}_profile_{task}.txt")
        atomic_write_text(path, text)
        print(f"target missed in {task}: profile (top functions by own time) in {path}\n{text}")
    print(f"wrote {out}, {out.with_suffix('.json')}, {out.with_suffix('.md')} in {time.perf_counter() - t_all:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
