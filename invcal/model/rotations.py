"""Batched rotation conversions: matrices, unit quaternions, rotation vectors.

Quaternion → matrix, rotation vector → matrix and quaternion → rotation
vector are :class:`scipy.spatial.transform.Rotation`'s, batched through a
reshape. Matrix → quaternion (and so matrix → rotation vector and the
rotation angle) is written here: it is the inner step of
:func:`invcal.model.pose.pose_error`, the residual of every identification
and solver; ``python benchmarks/run.py --tasks rotations`` times it against
scipy's on calibration-sized pose errors and at any angle, and it stays only
while it is at least 1.3 times faster (``results/benchmarks.md``).

Conventions used throughout invcal:

* rotation matrices act on column vectors, ``v_base = R @ v_local``;
* unit quaternions are scalar first, ``(w, x, y, z)``, and are returned with
  ``w >= 0`` (the representative of the rotation with angle in ``[0, π]``);
* a rotation vector is ``angle * axis`` in rad, angle in ``[0, π]``.

All functions take any leading batch shape ``(...)``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def _flat(x, width):
    """``x`` ``(..., width)`` as ``(N, width)`` floats, and ``(...)``."""
    x = np.asarray(x, dtype=float)
    if x.ndim == 0 or x.shape[-1] != width:
        raise ValueError(f"expected shape (..., {width}), got {x.shape}")
    return x.reshape(-1, width), x.shape[:-1]


def quaternion_from_matrix(R) -> np.ndarray:
    """Unit quaternion of rotation matrices (Shepperd's method).

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)
        Rotation matrices.

    Returns
    -------
    ndarray, shape (..., 4)
        ``(w, x, y, z)`` with ``w >= 0``, unit norm.

    Notes
    -----
    Of the four algebraically equivalent formulas the one with the largest
    square root argument is used for each matrix, so the result is accurate
    to machine precision for every angle, including 0 and π. (When every
    trace is positive, angles below 120°, that is the ``w`` formula for all,
    taken without the case split: the common case of small pose errors.)
    """
    R = np.asarray(R, dtype=float)
    trace = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    if np.all(trace > 0.0):  # every angle below 120°: the w-pivot formula is accurate, no case split
        w2 = np.sqrt(1.0 + trace)  # 2 w
        quat = np.stack([0.5 * w2, (R[..., 2, 1] - R[..., 1, 2]) / (2.0 * w2),
                         (R[..., 0, 2] - R[..., 2, 0]) / (2.0 * w2), (R[..., 1, 0] - R[..., 0, 1]) / (2.0 * w2)],
                        axis=-1)
        return quat / np.linalg.norm(quat, axis=-1, keepdims=True)
    r00, r01, r02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    r10, r11, r12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    r20, r21, r22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    trace = r00 + r11 + r22
    # 4 * (square of the component chosen as pivot), one candidate per case
    pivots = np.stack(
        [1.0 + trace, 1.0 + r00 - r11 - r22, 1.0 - r00 + r11 - r22, 1.0 - r00 - r11 + r22],
        axis=-1,
    )
    case = np.argmax(pivots, axis=-1)
    big = np.sqrt(np.maximum(np.take_along_axis(pivots, case[..., None], -1)[..., 0], 1e-300))
    # Each case: (w, x, y, z) * 2 * big, written from the off-diagonal terms
    cand = np.stack(
        [
            np.stack([big * big, r21 - r12, r02 - r20, r10 - r01], axis=-1),
            np.stack([r21 - r12, big * big, r01 + r10, r02 + r20], axis=-1),
            np.stack([r02 - r20, r01 + r10, big * big, r12 + r21], axis=-1),
            np.stack([r10 - r01, r02 + r20, r12 + r21, big * big], axis=-1),
        ],
        axis=-2,
    )
    quat = np.take_along_axis(cand, case[..., None, None], axis=-2)[..., 0, :] / (2.0 * big[..., None])
    quat = np.where(quat[..., :1] < 0.0, -quat, quat)
    return quat / np.linalg.norm(quat, axis=-1, keepdims=True)


def matrix_from_quaternion(quat) -> np.ndarray:
    """Rotation matrices of quaternions.

    Parameters
    ----------
    quat : array_like, shape (..., 4)
        ``(w, x, y, z)``; normalised here (callers that need a unit-norm check,
        such as the measurement-file reader, do it before calling).

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    flat, batch = _flat(quat, 4)
    return Rotation.from_quat(flat, scalar_first=True).as_matrix().reshape(batch + (3, 3))


def rotvec_from_quaternion(quat) -> np.ndarray:
    """Rotation vectors (rad) of unit quaternions, angle in ``[0, π]``.

    Parameters
    ----------
    quat : array_like, shape (..., 4)
        ``(w, x, y, z)``, unit norm.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    flat, batch = _flat(quat, 4)
    return Rotation.from_quat(flat, scalar_first=True).as_rotvec().reshape(batch + (3,))


def rotvec_from_matrix(R) -> np.ndarray:
    """Rotation vectors (rad) of rotation matrices, angle in ``[0, π]``.

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (..., 3)
    """
    quat = quaternion_from_matrix(R)  # w >= 0, so the angle 2 atan2(|v|, w) is in [0, π]
    v = quat[..., 1:]
    vnorm = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(vnorm, quat[..., 0])
    # angle / vnorm -> 2 / w as vnorm -> 0 (error O(vnorm^2), below 1e-16 here)
    small = vnorm < 1e-8
    scale = np.where(small, 2.0 / np.where(small, quat[..., 0], 1.0), angle / np.where(small, 1.0, vnorm))
    return v * scale[..., None]


def matrix_from_rotvec(rotvec) -> np.ndarray:
    """Rotation matrices of rotation vectors (Rodrigues' formula).

    Parameters
    ----------
    rotvec : array_like, shape (..., 3)
        ``angle * axis`` in rad.

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    flat, batch = _flat(rotvec, 3)
    return Rotation.from_rotvec(flat).as_matrix().reshape(batch + (3, 3))


def rotation_angle(R) -> np.ndarray:
    """Rotation angle (rad, in ``[0, π]``) of rotation matrices ``(..., 3, 3)``."""
    quat = quaternion_from_matrix(R)
    return 2.0 * np.arctan2(np.linalg.norm(quat[..., 1:], axis=-1), quat[..., 0])


def _so3_terms(rotvec):
    """``(K, K @ K, θ², θ)`` of rotation vectors ``(..., 3)``: ``K = [r]×`` ``(..., 3, 3)``."""
    r = np.asarray(rotvec, dtype=float)
    if r.ndim == 0 or r.shape[-1] != 3:
        raise ValueError(f"expected shape (..., 3), got {r.shape}")
    K = np.zeros(r.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -r[..., 2], r[..., 1], -r[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = r[..., 2], -r[..., 1], r[..., 0]
    t2 = np.sum(r * r, axis=-1)
    return K, K @ K, t2, np.sqrt(t2)


#: Below this angle (rad) the SO(3) Jacobians use their Taylor series to θ⁴: truncation below 1e-17 there.
SERIES_ANGLE_RAD = 1e-3


def right_jacobian(rotvec) -> np.ndarray:
    """The right Jacobian ``J_r(r)`` of SO(3), ``(..., 3, 3)``, of rotation vectors ``r`` ``(..., 3)`` (rad).

    ``Exp(r + dr) = Exp(r) Exp(J_r(r) dr)`` to first order (``Exp`` the rotation
    of a rotation vector, :func:`matrix_from_rotvec`)::

        J_r(r) = I - (1 - cos θ) / θ² [r]× + (θ - sin θ) / θ³ [r]×²,   θ = |r|
    """
    K, K2, t2, t = _so3_terms(rotvec)
    small = t < SERIES_ANGLE_RAD
    ts = np.where(small, 1.0, t)
    a = np.where(small, 0.5 - t2 / 24 + t2**2 / 720, (1 - np.cos(ts)) / ts**2)
    b = np.where(small, 1 / 6 - t2 / 120 + t2**2 / 5040, (ts - np.sin(ts)) / ts**3)
    return np.eye(3) - a[..., None, None] * K + b[..., None, None] * K2


def right_jacobian_inverse(rotvec) -> np.ndarray:
    """``J_r(r)⁻¹`` ``(..., 3, 3)`` of rotation vectors ``r`` ``(..., 3)`` (rad), angle below π.

    ``Exp(r) Exp(u) = Exp(r + J_r(r)⁻¹ u)`` to first order::

        J_r(r)⁻¹ = I + [r]× / 2 + (1 / θ² - (1 + cos θ) / (2 θ sin θ)) [r]×²
    """
    K, K2, t2, t = _so3_terms(rotvec)
    small = t < SERIES_ANGLE_RAD
    ts = np.where(small, 1.0, t)
    c = np.where(small, 1 / 12 + t2 / 720 + t2**2 / 30240, 1 / ts**2 - (1 + np.cos(ts)) / (2 * ts * np.sin(ts)))
    return np.eye(3) + 0.5 * K + c[..., None, None] * K2
