"""Vectorised numpy engine of the D-H chain (forward kinematics, Jacobians).

The functions here work on raw parameter arrays; :class:`invcal.DHRobot` is
the public face. Internally frames are kept as structure-of-arrays: each axis
or origin is a ``(3, N)`` array over the ``N`` points of the batch, so every
operation is one long numpy loop and no Python loop runs over points (the
only Python loop is over the ``n`` links).

The link transform, standard Denavit-Hartenberg, base to flange, with the
optional Hayati factor (see :mod:`invcal.model.parameters`)::

    A_i = Rz(q_i + θoffset_i) Tz(d_i) Tx(a_i) Rx(α_i) [Ry(β_i)]

Multiplying a frame ``(x, y, z, p)`` by ``A_i`` gives::

    x' = cθ x + sθ y
    y' = cα (cθ y - sθ x) + sα z
    z' = cα z - sα (cθ y - sθ x)
    p' = p + d z + a x'

and, on a Hayati link, ``x'' = cβ x' - sβ z'``, ``z'' = sβ x' + cβ z'``.

The sweep starts from the robot's base frame ``B`` (world = instrument
coordinates) and ends with its tool frame ``X``, so every axis, origin and
Jacobian is in world coordinates and refers to the end point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Most points per sweep. The sweep keeps about 50 ``(3, N)`` temporaries; a
#: batch larger than this is split into equal chunks so that they do not
#: outgrow the caches (measured on a 2-core Xeon with 4 MB L2: 100,000 points
#: in chunks of 10,000 take half the time per point of a single sweep).
CHUNK = 10_000

@dataclass(frozen=True)
class ChainSweep:
    """Frames of a batch after a sweep along the chain, structure-of-arrays.

    Every array is ``(3, N)`` (or ``(3, 1)`` where it does not depend on the
    joint values) in world coordinates, mm.

    Attributes
    ----------
    x, y, z, p : ndarray
        End frame axes and origin (the tool frame; the flange without one).
    joint_axes, joint_origins : list of ndarray
        ``z_{i-1}`` and ``o_{i-1}``: axis and a point of joint ``i``
        (frame ``i-1``), for ``i = 1..n``.
    link_x, link_y, link_origins : list of ndarray
        ``x_i`` (the axis of ``Rx(α_i)``, before any ``Ry(β_i)``), ``y_i``
        (the axis of ``Ry(β_i)``) and ``o_i`` (the point both pass through,
        the origin of frame ``i``), for ``i = 1..n``. Only filled when
        requested.
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    p: np.ndarray
    joint_axes: list
    joint_origins: list
    link_x: list
    link_y: list
    link_origins: list


def sweep(Q, a, d, alpha, theta_offset, beta=None, keep_joints=False, keep_links=False, base=None,
          tool=None) -> ChainSweep:
    """Propagate the base frame along the chain for ``N`` joint vectors.

    Parameters
    ----------
    Q : ndarray, shape (n, N)
        Joint values (rad), one column per point.
    a, d : ndarray, shape (n,)
        Link lengths and offsets (mm).
    alpha, theta_offset : ndarray, shape (n,)
        Link twists and joint zero offsets (rad).
    beta : ndarray, shape (n,), optional
        Hayati tilts (rad), zero on plain D-H links.
    base, tool : ndarray, shape (4, 4), optional
        Base frame in world coordinates and tool frame in flange coordinates.
    keep_joints, keep_links : bool
        Store the per-joint axes/origins and per-link x axes/origins needed
        by the Jacobians.
    """
    n, N = Q.shape
    ca, sa = np.cos(alpha), np.sin(alpha)
    # cos(±π/2) and sin(0, π) come out of the floating-point π as ~6e-17, not 0; treating them as 0
    # changes poses by ~1e-13 mm and saves two passes over the batch per such link
    ca = np.where(np.abs(ca) < 1e-15, 0.0, ca)
    sa = np.where(np.abs(sa) < 1e-15, 0.0, sa)
    B = np.eye(4) if base is None else base
    x, y, z, p = (B[:3, k : k + 1].copy() for k in range(4))
    angles = Q + theta_offset[:, None]  # all joints at once
    C, S = np.cos(angles), np.sin(angles)
    tmp = np.empty((3, N))
    joint_axes, joint_origins, link_x, link_y, link_origins = [], [], [], [], []
    for i in range(n):
        ct, st = C[i], S[i]
        if keep_joints:
            joint_axes.append(z)
            joint_origins.append(p)
        # every array below is new or never written again: the stored axes and origins stay valid
        xn = x * ct
        xn += np.multiply(y, st, out=tmp if y.shape == tmp.shape else None)
        yr = y * ct
        yr -= np.multiply(x, st, out=tmp if x.shape == tmp.shape else None)
        if d[i] != 0.0:
            pn = z * d[i]
            pn = np.add(pn, p, out=pn if pn.shape == np.broadcast_shapes(pn.shape, p.shape) else None)
            if a[i] != 0.0:
                pn = pn + xn * a[i] if pn.shape != xn.shape else np.add(pn, np.multiply(xn, a[i], out=tmp), out=pn)
        elif a[i] != 0.0:
            pn = xn * a[i]
            pn += p
        else:
            pn = p
        p = pn
        if sa[i] == 0.0:
            yn = yr if ca[i] == 1.0 else ca[i] * yr
            zn = z if ca[i] == 1.0 else ca[i] * z
        elif ca[i] == 0.0:
            yn = z if sa[i] == 1.0 else sa[i] * z
            zn = np.multiply(yr, -sa[i], out=yr) if sa[i] != -1.0 else yr
        else:
            yn = ca[i] * yr + sa[i] * z
            zn = ca[i] * z - sa[i] * yr
        x, y, z = xn, yn, zn
        if keep_links:
            link_x.append(x)
            link_y.append(y)
            link_origins.append(p)
        if beta is not None and beta[i] != 0.0:
            cb, sb = np.cos(beta[i]), np.sin(beta[i])
            x, z = cb * x - sb * z, sb * x + cb * z
    if tool is not None:
        R, t = tool[:3, :3], tool[:3, 3]
        p = p + t[0] * x + t[1] * y + t[2] * z
        x, y, z = [R[0, k] * x + R[1, k] * y + R[2, k] * z for k in range(3)]
    return ChainSweep(x, y, z, p, joint_axes, joint_origins, link_x, link_y, link_origins)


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


def geometric_jacobian(s: ChainSweep, out: np.ndarray) -> np.ndarray:
    """Write the geometric Jacobian of a sweep into ``out`` ``(N, 6, n)`` (base frame) and return it.

    Column ``i`` is ``(z_{i-1} × (p - o_{i-1}), z_{i-1})``, rows ``(v, ω)``
    with ``v`` in mm/rad.
    """
    N = out.shape[0]
    J = np.empty((6, len(s.joint_axes), N))
    r = np.empty((3, N))
    for i, (zi, oi) in enumerate(zip(s.joint_axes, s.joint_origins)):
        np.subtract(s.p, oi, out=r)
        _cross_into(J[:3, i], np.broadcast_to(zi, (3, N)), r)
        J[3:, i] = zi
    out[...] = J.transpose(2, 0, 1)
    return out


def parameter_jacobian(s: ChainSweep, out: np.ndarray, hayati) -> np.ndarray:
    """Write the identification Jacobian of a sweep into ``out`` ``(N, 6, 4 n)`` and return it.

    Columns per link ``i``, in the layout of :mod:`invcal.model.parameters`:

    * ``Δa_i``: translation along ``x_i`` -> ``(x_i, 0)``;
    * ``Δd_i``: translation along ``z_{i-1}`` -> ``(z_{i-1}, 0)``; on a
      Hayati link instead ``Δβ_i``: rotation about ``y_i`` through ``o_i``
      -> ``(y_i × (p - o_i), y_i)``;
    * ``Δα_i``: rotation about ``x_i`` through ``o_i`` -> ``(x_i × (p - o_i), x_i)``;
    * ``Δθ_i``: rotation about ``z_{i-1}`` through ``o_{i-1}`` -> the joint column.
    """
    N, n = out.shape[0], len(s.joint_axes)
    G = np.zeros((6, 4 * n, N))
    for i in range(n):
        zi, oi = np.broadcast_to(s.joint_axes[i], (3, N)), s.joint_origins[i]
        xi, ri = s.link_x[i], s.link_origins[i]
        c = 4 * i
        G[:3, c] = xi
        if hayati[i]:
            yi = s.link_y[i]
            _cross_into(G[:3, c + 1], yi, s.p - ri)
            G[3:, c + 1] = yi
        else:
            G[:3, c + 1] = zi
        _cross_into(G[:3, c + 2], xi, s.p - ri)
        G[3:, c + 2] = xi
        _cross_into(G[:3, c + 3], zi, s.p - oi)
        G[3:, c + 3] = zi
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
