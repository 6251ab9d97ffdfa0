"""The D-H chain as CasADi expressions, for the optimisers.

Same convention and parameter layout as the numpy engine
(:mod:`invcal.model.kinematics`, :mod:`invcal.model.parameters`)::

    A_i = Rz(q_i + θoffset_i) Tz(d_i) Tx(a_i) Rx(α_i) [Ry(β_i)]
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .parameters import N_COLUMNS


def link_transform(theta, d, a, alpha):
    """Symbolic ``Rz(θ) Tz(d) Tx(a) Rx(α)`` (4 x 4, mm)."""
    return link_transform_trig(ca.cos(theta), ca.sin(theta), d, a, alpha)


def link_transform_trig(ct, st, d, a, alpha):
    """Symbolic ``Rz(θ) Tz(d) Tx(a) Rx(α)`` (4 x 4, mm) from ``ct = cos θ`` and ``st = sin θ``."""
    cal, sal = ca.cos(alpha), ca.sin(alpha)
    return ca.vertcat(
        ca.horzcat(ct, -st * cal, st * sal, a * ct),
        ca.horzcat(st, ct * cal, -ct * sal, a * st),
        ca.horzcat(0, sal, cal, d),
        ca.horzcat(0, 0, 0, 1),
    )


def times_link(T, ct, st, d, a, alpha):
    """``T Rz(θ) Tz(d) Tx(a) Rx(α)`` (4 x 4, mm) from ``ct = cos θ``, ``st = sin θ``: the product with
    :func:`link_transform_trig`'s matrix, factored as ``(T Rz(θ)) (Tz(d) Tx(a) Rx(α))``.

    ``T``'s last row must be ``(0, 0, 0, 1)`` (a rigid transform). The rotation by θ mixes two of ``T``'s
    columns and the constant part two more and the translation: fewer operations than the 4 x 4 product
    (CasADi leaves out products with an exact 0 or 1; ``cos(π/2)`` is 6.1e-17, kept, as in the numpy
    engine). The Puma's fk (``puma560_actual``'s end frame): 313 CasADi instructions against 384 with the
    4 x 4 product (``tests/test_kinematics.py`` counts them).
    """
    cal, sal = float(np.cos(alpha)), float(np.sin(alpha))
    x, y, z, p = T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3]
    x, y = ct * x + st * y, ct * y - st * x  # T Rz(θ)
    y, z, p = cal * y + sal * z, cal * z - sal * y, p + a * x + d * z  # (T Rz(θ)) Tz(d) Tx(a) Rx(α)
    return ca.vertcat(ca.horzcat(x, y, z, p), ca.DM([[0.0, 0.0, 0.0, 1.0]]))


def rot_y(beta):
    """Symbolic ``Ry(β)`` (4 x 4)."""
    cb, sb = ca.cos(beta), ca.sin(beta)
    return ca.vertcat(
        ca.horzcat(cb, 0, sb, 0),
        ca.horzcat(0, 1, 0, 0),
        ca.horzcat(-sb, 0, cb, 0),
        ca.horzcat(0, 0, 0, 1),
    )


def dh_chain(q, table):
    """Flange pose of a chain.

    Parameters
    ----------
    q : casadi SX/MX, (n, 1)
        Joint values (rad).
    table : sequence of (a, d, alpha, theta_offset, beta) per link
        Numbers or CasADi expressions (mm, rad); ``beta`` is ``None`` on
        plain D-H links.

    Returns
    -------
    casadi SX/MX, 4 x 4
    """
    T = None
    for i, (a, d, alpha, off, beta) in enumerate(table):
        A = link_transform(q[i] + off, d, a, alpha)
        if beta is not None:
            A = ca.mtimes(A, rot_y(beta))
        T = A if T is None else ca.mtimes(T, A)
    return T


def _sinc_terms(t2):
    """``(sin θ / θ, (1 - cos θ) / θ²)`` as smooth functions of ``θ²`` (series below 1e-4)."""
    small = t2 < 1e-4
    tc = ca.sqrt(ca.fmax(t2, 1e-4))
    a = ca.if_else(small, 1 - t2 / 6 + t2**2 / 120, ca.sin(tc) / tc)
    b = ca.if_else(small, 0.5 - t2 / 24 + t2**2 / 720, (1 - ca.cos(tc)) / tc**2)
    return a, b


def rotation_from_rotvec(r):
    """Symbolic rotation matrix of a rotation vector ``r`` (3 x 1), smooth at ``r = 0`` (Rodrigues)."""
    K = ca.vertcat(ca.horzcat(0, -r[2], r[1]), ca.horzcat(r[2], 0, -r[0]), ca.horzcat(-r[1], r[0], 0))
    a, b = _sinc_terms(ca.dot(r, r))
    return ca.DM.eye(3) + a * K + b * ca.mtimes(K, K)


def perturbation(delta):
    """Symbolic ``P(δ)`` (4 x 4): translation ``δ[0:3]`` (mm), rotation vector ``δ[3:6]`` (rad)."""
    return ca.vertcat(ca.horzcat(rotation_from_rotvec(delta[3:6]), delta[0:3]), ca.horzcat(0, 0, 0, 1))


def frame_inputs():
    """``(base, tool)`` symbols (16 each: a 4 x 4 frame row-major, mm) and the two 4 x 4 frames they make."""
    b, t = ca.SX.sym("base_rowmajor", 16), ca.SX.sym("tool_rowmajor", 16)
    return (b, t), (ca.reshape(b, 4, 4).T, ca.reshape(t, 4, 4).T)


def dh_function(robot, name="fk", frames=False, frames_in=False):
    """CasADi ``Function`` ``name(q, dk) -> T`` of a :class:`~invcal.DHRobot`.

    ``dk`` are errors (layout of :mod:`invcal.model.parameters`) added to the
    robot's parameters: ``4 n`` D-H errors, or with ``frames`` ``4 n + 12``
    D-H, base and tool errors. ``T`` is the 4 x 4 end frame
    ``B A_1 ... A_n X`` in world coordinates (mm), as :meth:`~invcal.DHRobot.fk`.
    With ``frames_in`` the base and tool are inputs too (``name(q, dk, base, tool)``, each row-major 16),
    not the robot's numbers: one function serves the robot under any registration.
    """
    n = robot.n
    n_dh = N_COLUMNS * n
    q = ca.SX.sym("q", n)
    dk = ca.SX.sym("dk", n_dh + (12 if frames else 0))
    table = []
    for i in range(n):
        c = N_COLUMNS * i
        hayati = bool(robot.hayati[i])
        table.append(
            (
                robot.a[i] + dk[c],
                robot.d[i] if hayati else robot.d[i] + dk[c + 1],
                robot.alpha[i] + dk[c + 2],
                robot.theta_offset[i] + dk[c + 3],
                robot.beta[i] + dk[c + 1] if hayati else None,
            )
        )
    T = dh_chain(q, table)
    if frames_in:
        inputs, (base, tool) = frame_inputs()
    else:
        inputs, (base, tool) = (), (ca.DM(robot.base), ca.DM(robot.tool))
    if frames:
        base = ca.mtimes(base, perturbation(dk[n_dh : n_dh + 6]))
        tool = ca.mtimes(tool, perturbation(dk[n_dh + 6 : n_dh + 12]))
    if frames or robot.has_frames or frames_in:
        T = ca.mtimes(ca.mtimes(base, T), tool)
    names = ["q", "dk"] + (["base", "tool"] if frames_in else [])
    return ca.Function(name, [q, dk, *inputs], [T], names, ["T"])


def _theta_over_sin(u):
    """``θ / sin θ`` as a smooth function of ``u = 1 - cos θ`` (θ in [0, π)).

    Below ``u = 1e-2`` (θ < 8.1°) the Taylor series to ``u^4`` is used, whose
    truncation error there is below 1e-12 relative; above it the closed form,
    evaluated at a clamped argument so that neither branch ever produces a NaN
    (CasADi evaluates both branches of ``if_else`` and their derivatives).
    """
    series = 1 + u / 3 + 2 * u**2 / 15 + 2 * u**3 / 35 + 8 * u**4 / 315
    uc = ca.fmin(ca.fmax(u, 1e-2), 2.0 - 1e-9)
    closed = ca.acos(1 - uc) / ca.sqrt(uc * (2 - uc))
    return ca.if_else(u < 1e-2, series, closed)


def pose_error(T_desired, T_actual):
    """Symbolic pose error, the definition of :func:`invcal.pose_error`.

    ``(p_desired - p_actual, rotvec(R_desired R_actual^T))`` as a 6 x 1
    expression (mm, rad); smooth in both arguments for rotation angles
    below π, including at zero error.
    """
    Rd, Ra = T_desired[:3, :3], T_actual[:3, :3]
    Re = ca.mtimes(Rd, Ra.T)
    s = 0.5 * ca.vertcat(Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1])  # sin θ · axis
    u = 1 - (Re[0, 0] + Re[1, 1] + Re[2, 2] - 1) / 2  # 1 - cos θ
    return ca.vertcat(T_desired[:3, 3] - T_actual[:3, 3], _theta_over_sin(u) * s)


def chain_frames(q, robot, trig=None):
    """Symbolic frames of a :class:`~invcal.DHRobot` at joint values ``q`` (no error parameters).

    ``trig``: optional ``(c, s)``, expressions for ``cos q`` and ``sin q`` (``n`` each) to use instead of
    taking them of ``q`` (``q`` is then unused): the links' ``cos(q_i + θoffset_i)`` and sine come from
    them by angle addition, so a caller can supply sines and cosines computed elsewhere.

    Returns
    -------
    frames : list of casadi SX, 4 x 4
        ``B, B A_1, ..., B A_1 ... A_n`` in world coordinates (mm): frame
        ``i - 1`` carries the axis ``z_{i-1}`` and a point ``o_{i-1}`` of joint ``i``.
    end : casadi SX, 4 x 4
        The end frame ``B A_1 ... A_n X``, as :meth:`~invcal.DHRobot.fk`.
    """
    T = ca.DM(robot.base) if robot.has_frames else ca.DM.eye(4)
    frames = [T]
    for i in range(robot.n):
        if trig is None:
            theta = q[i] + robot.theta_offset[i]
            ct, st = ca.cos(theta), ca.sin(theta)
        else:
            co, so = float(np.cos(robot.theta_offset[i])), float(np.sin(robot.theta_offset[i]))
            c, s = trig[0][i], trig[1][i]
            ct, st = c * co - s * so, s * co + c * so
        T = times_link(T, ct, st, robot.d[i], robot.a[i], robot.alpha[i])
        if robot.hayati[i]:
            T = ca.mtimes(T, rot_y(robot.beta[i]))
        frames.append(T)
    end = ca.mtimes(T, ca.DM(robot.tool)) if robot.has_frames else T
    return frames, end


def geometric_jacobian(q, robot, trig=None):
    """Symbolic geometric Jacobian ``(6, n)`` of the end point and the end frame, as :meth:`~invcal.DHRobot.fk_jacobian`.

    Column ``i`` is ``(z_{i-1} × (p - o_{i-1}), z_{i-1})`` in world
    coordinates (mm/rad, rad/rad). ``trig``: as :func:`chain_frames`.
    """
    frames, end = chain_frames(q, robot, trig)
    p = end[:3, 3]
    columns = [ca.vertcat(ca.cross(F[:3, 2], p - F[:3, 3]), F[:3, 2]) for F in frames[:-1]]
    return ca.horzcat(*columns), end


def axis_motion(axis, s, prismatic):
    """Symbolic joint motion (4 x 4): rotation of ``s`` rad about the unit ``axis`` or translation of ``s`` mm along it."""
    a = [float(v) for v in axis]
    if prismatic:
        return ca.vertcat(ca.horzcat(ca.DM.eye(3), ca.DM(a) * s), ca.horzcat(0, 0, 0, 1))
    K = ca.DM([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    R = ca.DM.eye(3) + ca.sin(s) * K + (1 - ca.cos(s)) * ca.mtimes(K, K)
    return ca.vertcat(ca.horzcat(R, ca.DM.zeros(3, 1)), ca.horzcat(0, 0, 0, 1))


def placement_chain(q, chain, dk=None, frames=False, base=None, tool=None):
    """Symbolic frames of a :class:`~invcal.model.chain.SerialChain`, with errors ``dk`` (or none).

    Returns ``(joints, end, points)``: each joint's frame before its motion
    (``B M_0 J_0 ... M_i``, 4 x 4, world, mm; its axis ``axes[i]`` in it, as
    :meth:`~invcal.model.chain.SerialChain.frames` up to the axis frame), the
    end frame (as :meth:`~invcal.model.chain.SerialChain.fk`) and the markers'
    world positions (3 x K; the end point, 3 x 1, without markers). ``dk``:
    errors in the chain's layout (:mod:`invcal.model.chain`), with ``frames``
    the base and tool or marker errors too. ``base``, ``tool``: 4 x 4 expressions in place of the chain's.
    """
    n, m = chain.n, chain.n_kinematic
    T = ca.DM(chain.base) if base is None else base
    if dk is not None and frames:
        T = ca.mtimes(T, perturbation(dk[m : m + 6]))
    joints = []
    for i in range(n + 1):
        T = ca.mtimes(T, ca.DM(chain.placements[i]))
        if dk is not None:
            A = np.eye(4)
            A[:3, :3] = chain.error_frames[i]
            T = ca.mtimes(T, ca.mtimes(ca.mtimes(ca.DM(A), perturbation(dk[7 * i : 7 * i + 6])), ca.DM(A.T)))
        if i < n:
            joints.append(T)
            s = q[i] + float(chain.offsets[i]) + (dk[7 * i + 6] if dk is not None else 0)
            T = ca.mtimes(T, axis_motion(chain.axes[i], s, bool(chain.prismatic[i])))
    T = ca.mtimes(T, ca.DM(chain.tool) if tool is None else tool)
    if chain.marker_names:
        points = ca.DM(chain.marker_points.T)
        if dk is not None and frames:
            points = points + ca.reshape(dk[m + 6 :], 3, len(chain.marker_names))
        P = ca.mtimes(T[:3, :3], points) + ca.repmat(T[:3, 3], 1, len(chain.marker_names))
    else:
        if dk is not None and frames:
            T = ca.mtimes(T, perturbation(dk[m + 6 : m + 12]))
        P = T[:3, 3]
    return joints, T, P


def chain_function(chain, name="fk", frames=False, frames_in=False):
    """CasADi ``Function`` ``name(q, dk) -> (T, P)`` of a :class:`~invcal.model.chain.SerialChain`.

    ``dk``: errors in the chain's layout (:mod:`invcal.model.chain`), ``7 n + 6``
    or with ``frames`` plus the base's six and the tool's six (three per
    marker on a chain with markers). ``T`` the 4 x 4 end frame as
    :meth:`~invcal.model.chain.SerialChain.fk`; ``P`` (3 x K) the world
    positions of the K markers, or (3 x 1) the end point without markers (mm). ``frames_in``: as
    :func:`dh_function` (``name(q, dk, base, tool)``).
    """
    q = ca.SX.sym("q", chain.n)
    dk = ca.SX.sym("dk", chain.n_kinematic + (len(chain.frame_error_names()) if frames else 0))
    inputs, frames_given = frame_inputs() if frames_in else ((), (None, None))
    _, T, P = placement_chain(q, chain, dk, frames, *frames_given)
    names = ["q", "dk"] + (["base", "tool"] if frames_in else [])
    return ca.Function(name, [q, dk, *inputs], [T, P], names, ["T", "P"])


def joint_frames(q, robot):
    """Symbolic ``(frames, end)`` of either robot kind: per joint the world frame its axis and a point are read
    in (the D-H frame ``i - 1``, whose z is joint ``i``'s axis; a chain's joint frame, axis ``axes[i]`` in it),
    and the end frame, at joint values ``q`` without errors."""
    if hasattr(robot, "placements"):
        joints, end, _ = placement_chain(q, robot)
        return joints, end
    frames, end = chain_frames(q, robot)
    return frames[:-1], end


def joint_jacobian(q, robot):
    """Symbolic ``(J (6, n), end frame)`` of either robot kind, as its ``fk_jacobian``: revolute columns
    ``(w × (p - o), w)``, prismatic ones ``(w, 0)``, ``w`` the joint's world axis."""
    if not hasattr(robot, "placements"):
        return geometric_jacobian(q, robot)
    frames, end = joint_frames(q, robot)
    p = end[:3, 3]
    columns = []
    for i, F in enumerate(frames):
        w = ca.mtimes(F[:3, :3], ca.DM(robot.axes[i]))
        columns.append(ca.vertcat(w, ca.DM.zeros(3, 1)) if robot.prismatic[i]
                       else ca.vertcat(ca.cross(w, p - F[:3, 3]), w))
    return ca.horzcat(*columns), end
