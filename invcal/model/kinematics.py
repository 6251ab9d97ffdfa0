"""Vectorised numpy engine of every serial chain (forward kinematics, Jacobians): the one kinematic core.

Every model is run as a chain in *z-axis form* (:func:`z_axis_form`)::

    T(q) = B · P_0 Z_0(q_0 + o_0) · P_1 Z_1(q_1 + o_1) ··· P_{n-1} Z_{n-1}(q_{n-1} + o_{n-1}) · P_n · X

with ``P_i`` fixed rigid transforms (a rotation ``(3, 3)`` and a translation
``(3,)``, mm) and ``Z_i(s)`` a rotation ``Rz(s)`` (revolute) or a translation
``Tz(s)`` (prismatic): a joint about any axis ``a`` is ``A Rz(s) A^T`` with
``A e_z = a``, and ``A``, ``A^T`` fold into the placements around it. A
standard D-H robot is such a chain with ``P_0 = I`` and
``P_{i+1} = Tz(d_i) Tx(a_i) Rx(α_i) [Ry(β_i)]``
(:meth:`invcal.model.robot.DHRobot.z_axis_placements`); a placement chain
(:class:`invcal.model.chain.SerialChain`) folds its axis frames in.

Frames are kept as structure-of-arrays: each axis or origin is a ``(3, N)``
array over the ``N`` points of the batch (``(3, 1)`` while it does not yet
depend on the joints), so every operation is one long numpy loop and no Python
loop runs over points (the only Python loop is over the ``n`` joints). A
fixed placement multiplies a frame ``(x, y, z, p)`` by ``(R, t)``::

    p' = p + t_0 x + t_1 y + t_2 z,    (x', y', z')_j = Σ_k R_kj (x, y, z)_k

skipping the zero entries of ``R`` and ``t`` (a D-H placement has five
nonzero rotation entries of nine, and entries below 1e-15, the rounding of
``cos(π/2)``, count as zero: that moves poses by ~1e-13 mm). A revolute
joint turns the frame about its z, ``x' = c x + s y, y' = c y - s x``; a
prismatic one moves it, ``p' = p + s z``.

The sweep starts from the base frame ``B`` (world = instrument coordinates)
and ends with the tool frame ``X``, so every axis, origin and Jacobian is in
world coordinates and refers to the end point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Most points per sweep. The sweep keeps about 50 ``(3, N)`` temporaries; a
#: batch larger than this is split into equal chunks so that they do not
#: outgrow the caches (measured on a 2-core Xeon with 4 MB L2: 100,000 points
#: in chunks of 10,000 take half the time per point of a single sweep).
CHUNK = 10_000
#: Placement entries below this count as zero (the rounding of cos(±π/2) and sin(π)).
ZERO = 1e-15


@dataclass(frozen=True)
class ChainSweep:
    """Frames of a batch after a sweep along the chain, structure-of-arrays.

    Every array is ``(3, N)`` (or ``(3, 1)`` where it does not depend on the
    joint values) in world coordinates, mm.

    Attributes
    ----------
    x, y, z, p : ndarray
        End frame axes and origin (the tool frame; the flange without one).
    joints : list of tuple
        ``(x, y, z, p)`` of each joint's frame before its motion,
        ``B P_0 Z_0 ... P_i``: ``z`` is the joint's axis, ``p`` a point of
        it. Only filled when requested.
    flange : tuple
        ``(x, y, z, p)`` of the flange, ``... P_n``, before the tool. Only
        filled when requested.
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    p: np.ndarray
    joints: list
    flange: tuple = None

    @property
    def joint_axes(self) -> list:
        """The joints' axes ``(3, N)`` in world coordinates."""
        return [f[2] for f in self.joints]

    @property
    def joint_origins(self) -> list:
        """A point ``(3, N)`` of each joint's axis (its frame's origin)."""
        return [f[3] for f in self.joints]


def _combine(terms, tmp):
    """``Σ c_k v_k`` over the nonzero ``c_k``; None when all are zero.

    A single term ``±v`` returns ``v`` itself or ``-v`` (frames are never
    written after they are made, so sharing is safe); several terms build a
    new array, accumulated in place through ``tmp`` (a ``(3, N)`` scratch).
    """
    terms = [(c, v) for c, v in terms if c != 0.0]
    if not terms:
        return None
    if len(terms) == 1:
        c, v = terms[0]
        return v if c == 1.0 else (-v if c == -1.0 else v * c)
    shape = np.broadcast_shapes(*(v.shape for _, v in terms))
    out = np.empty(shape)
    c, v = terms[0]
    np.multiply(v, c, out=out)
    scratch = tmp if tmp is not None and tmp.shape == shape else np.empty(shape)
    for c, v in terms[1:]:
        if c == 1.0:
            out += v
        elif c == -1.0:
            out -= v
        else:
            out += np.multiply(v, c, out=scratch)
    return out


def place(frame, R, t, tmp=None):
    """A frame ``(x, y, z, p)`` of ``(3, N)`` arrays times a fixed placement ``(R (3, 3), t (3,))``.

    Returns the new frame; the arrays of ``frame`` are not written.
    """
    x, y, z, p = frame
    axes = (x, y, z)
    shift = _combine([(t[k], axes[k]) for k in range(3)], tmp)
    if shift is not None:
        if shift is x or shift is y or shift is z or shift.shape != np.broadcast_shapes(shift.shape, p.shape):
            p = p + shift
        else:
            shift += p
            p = shift
    new = []
    for j in range(3):
        column = _combine([(R[k, j], axes[k]) for k in range(3)], tmp)
        new.append(column if column is not None else np.zeros_like(x))
    return new[0], new[1], new[2], p


def chain_sweep(Q, rotations, translations, prismatic, offsets, base=None, tool=None, keep=False) -> ChainSweep:
    """Propagate the base frame along a chain in z-axis form for ``N`` joint vectors.

    Parameters
    ----------
    Q : ndarray, shape (n, N)
        Joint values (rad for revolute, mm for prismatic joints), one column per point.
    rotations : ndarray, shape (n + 1, 3, 3)
    translations : ndarray, shape (n + 1, 3)
        The fixed placements ``P_0 ... P_n`` (mm).
    prismatic : ndarray of bool, shape (n,)
    offsets : ndarray, shape (n,)
        Joint zero offsets (rad or mm), added to ``Q``.
    base, tool : ndarray, shape (4, 4), optional
        Base frame in world coordinates and tool frame in flange coordinates.
    keep : bool
        Store each joint's frame and the flange (the Jacobians need them).
    """
    n = Q.shape[0]
    rotations = np.where(np.abs(rotations) < ZERO, 0.0, rotations)
    translations = np.where(np.abs(translations) < ZERO, 0.0, translations)
    B = np.eye(4) if base is None else base
    frame = tuple(B[:3, k : k + 1].copy() for k in range(4))
    S = Q + offsets[:, None]  # all joints at once
    revolute = ~np.asarray(prismatic, dtype=bool)
    C = np.cos(S[revolute])
    Sn = np.sin(S[revolute])
    trig = dict(zip(np.flatnonzero(revolute), zip(C, Sn)))
    joints = []
    tmp = np.empty((3, Q.shape[1]))
    for i in range(n):
        frame = place(frame, rotations[i], translations[i], tmp)
        if keep:
            joints.append(frame)
        x, y, z, p = frame
        if i in trig:
            c, s = trig[i]
            xn = x * c
            xn += np.multiply(y, s, out=tmp) if y.shape == tmp.shape else y * s
            yn = y * c
            yn -= np.multiply(x, s, out=tmp) if x.shape == tmp.shape else x * s
            frame = (xn, yn, z, p)
        else:
            frame = (x, y, z, p + z * S[i])
    frame = place(frame, rotations[n], translations[n], tmp)
    flange = frame if keep else None
    if tool is not None:
        frame = place(frame, tool[:3, :3], tool[:3, 3], tmp)
    x, y, z, p = frame
    return ChainSweep(x, y, z, p, joints, flange)


def _cross_into(out, u, v):
    """Write ``u × v`` for ``(3, N)`` arrays into ``out`` rows 0..2."""
    np.multiply(u[1], v[2], out=out[0])
    out[0] -= u[2] * v[1]
    np.multiply(u[2], v[0], out=out[1])
    out[1] -= u[0] * v[2]
    np.multiply(u[0], v[1], out=out[2])
    out[2] -= u[1] * v[0]


def chunks(N: int):
    """Slices of equal length (at most :data:`CHUNK` points) covering ``range(N)``."""
    size = -(-N // -(-max(N, 1) // CHUNK)) if N else 1
    return [slice(k, min(N, k + size)) for k in range(0, max(N, 1), size)]


def poses(s: ChainSweep, out: np.ndarray) -> np.ndarray:
    """Write the end-frame poses of a sweep into ``out`` ``(N, 4, 4)`` and return it."""
    T = out.transpose(1, 2, 0)  # (4, 4, N) view: rows of it are the sweep's (3, N) arrays
    T[:3, 0] = s.x
    T[:3, 1] = s.y
    T[:3, 2] = s.z
    T[:3, 3] = s.p
    T[3, :3] = 0.0
    T[3, 3] = 1.0
    return out


def geometric_jacobian(s: ChainSweep, out: np.ndarray, prismatic=None, point=None) -> np.ndarray:
    """Write the geometric Jacobian of a sweep into ``out`` ``(N, 6, n)`` (base frame) and return it.

    Column ``i`` of a revolute joint is ``(z_i × (p - o_i), z_i)`` (mm/rad,
    rad/rad), of a prismatic one ``(z_i, 0)`` (mm/mm); rows ``(v, ω)``, ``p``
    the end point (or ``point`` ``(3, N)``, a marker's).
    """
    N = out.shape[0]
    n = len(s.joints)
    prismatic = np.zeros(n, dtype=bool) if prismatic is None else prismatic
    end = s.p if point is None else point
    J = np.empty((6, n, N))
    r = np.empty((3, N))
    for i, (zi, oi) in enumerate(zip(s.joint_axes, s.joint_origins)):
        if prismatic[i]:
            J[:3, i] = zi
            J[3:, i] = 0.0
            continue
        np.subtract(end, oi, out=r)
        _cross_into(J[:3, i], np.broadcast_to(zi, (3, N)), r)
        J[3:, i] = zi
    out[...] = J.transpose(2, 0, 1)
    return out


def parameter_jacobian(s: ChainSweep, out: np.ndarray, hayati, beta) -> np.ndarray:
    """Write the D-H identification Jacobian of a sweep into ``out`` ``(N, 6, 4 n)`` and return it.

    For a D-H robot in z-axis form (``P_{i+1} = Tz(d_i) Tx(a_i) Rx(α_i) [Ry(β_i)]``)
    joint ``i``'s frame carries ``z_{i-1}``, ``o_{i-1}`` and the frame after
    ``P_{i+1}`` (joint ``i + 1``'s, or the flange) gives ``x_i``, ``y_i``, ``o_i``
    (``x_i = cβ x'' + sβ z''`` before the Hayati tilt). Columns per link
    ``i``, in the layout of :mod:`invcal.model.parameters`:

    * ``Δa_i``: translation along ``x_i`` -> ``(x_i, 0)``;
    * ``Δd_i``: translation along ``z_{i-1}`` -> ``(z_{i-1}, 0)``; on a
      Hayati link instead ``Δβ_i``: rotation about ``y_i`` through ``o_i``
      -> ``(y_i × (p - o_i), y_i)``;
    * ``Δα_i``: rotation about ``x_i`` through ``o_i`` -> ``(x_i × (p - o_i), x_i)``;
    * ``Δθ_i``: rotation about ``z_{i-1}`` through ``o_{i-1}`` -> the joint column.
    """
    N, n = out.shape[0], len(s.joints)
    G = np.zeros((6, 4 * n, N))
    after = s.joints[1:] + [s.flange]
    for i in range(n):
        zi, oi = np.broadcast_to(s.joints[i][2], (3, N)), s.joints[i][3]
        xa, ya, za, ri = after[i]
        xi = xa if beta[i] == 0.0 else np.cos(beta[i]) * xa + np.sin(beta[i]) * za
        c = 4 * i
        G[:3, c] = xi
        if hayati[i]:
            _cross_into(G[:3, c + 1], np.broadcast_to(ya, (3, N)), s.p - ri)
            G[3:, c + 1] = ya
        else:
            G[:3, c + 1] = zi
        _cross_into(G[:3, c + 2], np.broadcast_to(xi, (3, N)), s.p - ri)
        G[3:, c + 2] = xi
        _cross_into(G[:3, c + 3], zi, s.p - oi)
        G[3:, c + 3] = zi
    out[...] = G.transpose(2, 0, 1)
    return out


def placement_jacobian(s: ChainSweep, out: np.ndarray, prismatic, point=None) -> np.ndarray:
    """Write the placement-error columns of a sweep into ``out`` ``(N, 6, 7 n + 6)`` and return it.

    Layout of :mod:`invcal.model.chain`: per joint ``i`` the six errors of
    its placement in its axis frame (the joint's frame here: translation
    along its axis ``j`` -> ``(f_j, 0)``, rotation about it through its
    origin ``o`` -> ``(f_j × (p - o), f_j)``), then its offset (the joint's
    column); then the flange's six. ``point`` ``(3, N)``: a marker's position
    instead of the end point.
    """
    N, n = out.shape[0], len(s.joints)
    end = np.broadcast_to(s.p if point is None else point, (3, N))
    G = np.zeros((6, 7 * n + 6, N))
    for i, frame in enumerate(s.joints + [s.flange]):
        o = frame[3]
        r = end - o
        c = 7 * i
        for j in range(3):
            f = np.broadcast_to(frame[j], (3, N))
            G[:3, c + j] = f
            _cross_into(G[:3, c + 3 + j], f, r)
            G[3:, c + 3 + j] = f
        if i < n:
            z = np.broadcast_to(frame[2], (3, N))
            if prismatic[i]:
                G[:3, c + 6] = z
            else:
                _cross_into(G[:3, c + 6], z, r)
                G[3:, c + 6] = z
    out[...] = G.transpose(2, 0, 1)
    return out


def frame_jacobian(s: ChainSweep, out: np.ndarray, base=None) -> np.ndarray:
    """Write the columns of the base and tool errors into ``out`` ``(N, 6, 12)`` and return it.

    Layout of :mod:`invcal.model.parameters`. Base ``B' = B P(δ)``: translation
    along base axis ``j`` -> ``(b_j, 0)``, rotation about it through the base
    origin ``o_B`` -> ``(b_j × (p - o_B), b_j)``, with ``b_j`` column ``j`` of
    ``B``'s rotation (``base`` ``(4, 4)``, identity if None). Tool ``X' = X P(δ)``:
    translation along end axis ``j`` -> ``(R[:, j], 0)``, rotation about it
    through the end point -> ``(0, R[:, j])``.
    """
    N = out.shape[0]
    B = np.eye(4) if base is None else base
    F = np.zeros((6, 12, N))
    p = np.broadcast_to(s.p, (3, N))
    r = p - B[:3, 3:4]
    for j in range(3):
        b = np.broadcast_to(B[:3, j : j + 1], (3, N))
        F[:3, j] = b
        _cross_into(F[:3, 3 + j], b, r)
        F[3:, 3 + j] = b
        axis = np.broadcast_to((s.x, s.y, s.z)[j], (3, N))
        F[:3, 6 + j] = axis
        F[3:, 9 + j] = axis
    out[...] = F.transpose(2, 0, 1)
    return out
