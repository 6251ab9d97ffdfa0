"""The Puma 560 of the paper: Tables 1 and 2, joint limits, closed-form IK.

Frames and signs are those of the paper's Table 1, which is the Puma 560
link-parameter table of Fu, Gonzalez & Lee [1]_ (Table 2.2 there; the paper
uses a longer flange offset, ``d6 = 111.25 mm`` instead of 56.25 mm).

Arm configurations follow Lee & Ziegler's definitions [2]_ as given in [1]_,
in these frames:

* ``RIGHT`` arm: a positive ``q2`` alone moves the wrist centre up (``+z0``);
  equivalently the wrist centre has a negative coordinate along ``x1``.
* ``ABOVE`` elbow: the wrist centre has a negative (RIGHT arm) or positive
  (LEFT arm) coordinate along ``y2``, in frame 2 (the shoulder frame).
* wrist ``DOWN``: the hand's ``s`` axis (flange ``y``) and ``y5`` have a
  positive dot product (their product is ``cos q6`` here); ``UP`` otherwise.
  Where ``s · y5 = 0`` the sign of ``n · y5`` (``sin q6``) decides.

References
----------
.. [1] K. S. Fu, R. C. Gonzalez, C. S. G. Lee, *Robotics: Control, Sensing,
   Vision, and Intelligence*, McGraw-Hill, 1987, ch. 2 (PUMA link
   coordinate parameters and joint ranges, arm solution of the PUMA).
.. [2] C. S. G. Lee, M. Ziegler, "Geometric approach in solving inverse
   kinematics of PUMA robots", IEEE Trans. Aerospace and Electronic
   Systems 20(6), 695-706, 1984.
"""

from __future__ import annotations

import numpy as np

from .robot import DHRobot

#: Table 1 of the paper (mm, rad).
TABLE1_A_MM = np.array([0.0, 431.8, -20.32, 0.0, 0.0, 0.0])
TABLE1_D_MM = np.array([0.0, 149.09, 0.0, 433.07, 0.0, 111.25])
TABLE1_ALPHA_RAD = np.array([-0.5, 0.0, 0.5, -0.5, 0.5, 0.0]) * np.pi

#: Joint ranges of the Puma 560 in these frames, Fu, Gonzalez & Lee [1]_ (deg).
JOINT_LIMITS_DEG = np.array(
    [[-160.0, 160.0], [-225.0, 45.0], [-45.0, 225.0], [-110.0, 170.0], [-100.0, 100.0], [-266.0, 266.0]]
)

#: Table 2 of the paper: identified errors, ``(n, 4)`` in the layout of
#: :mod:`invcal.model.parameters` (Δa mm, Δd mm, Δα rad, Δθ rad).
TABLE2_ERRORS = np.array(
    [
        [-0.486, -0.244, -0.0004, 0.0010],
        [-0.029, 0.899, -0.0074, -0.0025],
        [0.870, 0.911, 0.0147, 0.0000],
        [-0.213, -2.007, -0.0125, 0.0174],
        [0.193, -3.407, -0.0178, 0.0057],
        [0.063, -0.042, -0.0065, 0.0133],
    ]
)

ARMS = ("RIGHT", "LEFT")
ELBOWS = ("ABOVE", "BELOW")
WRISTS = ("UP", "DOWN")
#: The 8 branch names, in the order of :func:`puma560_ik`'s branch axis.
CONFIGS: tuple[str, ...] = tuple(f"{a}-{e}-{w}" for a in ARMS for e in ELBOWS for w in WRISTS)


def puma560() -> DHRobot:
    """The nominal Puma 560: Table 1 of the paper and its joint limits.

    Link parameters (mm, rad) from Table 1 of Zhong, Lewis & N-Nagy (1996),
    identical to Fu, Gonzalez & Lee (1987) but for ``d6``. Joint limits
    (deg: ``±160, [-225, 45], [-45, 225], [-110, 170], ±100, ±266``) are the
    Puma 560 joint ranges tabulated for these frames in Fu, Gonzalez & Lee,
    *Robotics: Control, Sensing, Vision, and Intelligence*, McGraw-Hill,
    1987, Table 2.2.
    """
    lim = np.radians(JOINT_LIMITS_DEG)
    return DHRobot(
        TABLE1_A_MM, TABLE1_D_MM, TABLE1_ALPHA_RAD, lower=lim[:, 0], upper=lim[:, 1], name="puma560"
    )


def puma560_actual() -> DHRobot:
    """The paper's "actual" Puma 560: Table 1 plus the Table 2 errors, exactly."""
    return puma560().with_errors(TABLE2_ERRORS).renamed("puma560_actual")


# ----------------------------------------------------------------- inverse
_A2, _A3 = TABLE1_A_MM[1], TABLE1_A_MM[2]
_D2, _D4, _D6 = TABLE1_D_MM[1], TABLE1_D_MM[3], TABLE1_D_MM[5]
_L3 = np.hypot(_A3, _D4)  # elbow-to-wrist-centre distance
_PSI = np.arctan2(_D4, _A3)  # q3 at which the forearm lies along x2


def _wrap_into_limits(q, lower, upper):
    """Pick among ``q``, ``q - 2π``, ``q + 2π`` (principal value first) one within limits.

    ``q`` in ``(-π, π]``; returns the chosen values and a validity mask.
    """
    out = np.full(q.shape, np.nan)
    ok = np.zeros(q.shape, dtype=bool)
    for shift in (0.0, -2.0 * np.pi, 2.0 * np.pi):
        cand = q + shift
        fits = ~ok & (cand >= lower) & (cand <= upper)
        out = np.where(fits, cand, out)
        ok |= fits
    return out, ok


def _principal(angle):
    """Wrap angles into ``(-π, π]``."""
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)


def puma560_configuration(q) -> np.ndarray:
    """Branch names of Puma 560 joint values.

    Parameters
    ----------
    q : array_like, shape (..., 6)
        Joint values (rad) of the nominal Puma 560.

    Returns
    -------
    ndarray of str, shape (...)
        One of :data:`CONFIGS`, e.g. ``"RIGHT-ABOVE-UP"``.
    """
    q = np.asarray(q, dtype=float)
    q2, q3, q6 = q[..., 1], q[..., 2], q[..., 5]
    x1 = _A2 * np.cos(q2) + _A3 * np.cos(q2 + q3) + _D4 * np.sin(q2 + q3)
    right = x1 < 0.0
    arm_sign = np.where(right, 1.0, -1.0)
    above = arm_sign * np.sin(q3 - _PSI) < 0.0
    down = (np.cos(q6) > 0.0) | ((np.cos(q6) == 0.0) & (np.sin(q6) > 0.0))
    names = np.array(CONFIGS)
    index = 4 * (~right) + 2 * (~above) + down
    return names[index]


def _check_transforms(T):
    T = np.asarray(T, dtype=float)
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise ValueError(f"poses must have shape (..., 4, 4), got {T.shape}")
    R = T[..., :3, :3]
    err = np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max(axis=(-1, -2), initial=0.0)
    if np.any(~np.isfinite(T)) or np.any(err > 1e-6) or np.any(np.linalg.det(R) < 0):
        raise ValueError("poses must be finite homogeneous transforms with orthonormal, right-handed rotations")
    if np.any(np.abs(T[..., 3, :] - [0.0, 0.0, 0.0, 1.0]) > 1e-12):
        raise ValueError("the last row of a homogeneous transform must be (0, 0, 0, 1)")
    return T


def puma560_ik_branches(T):
    """All 8 closed-form branches of flange poses, joint limits ignored (:func:`puma560_ik` applies them).

    Parameters
    ----------
    T : ndarray, shape (N, 4, 4)

    Returns
    -------
    q : ndarray, shape (N, 8, 6)
        Principal values in ``(-π, π]``; NaN where out of reach.
    reach : ndarray of bool, shape (N, 8)
    """
    R = T[:, :3, :3]
    w = T[:, :3, 3] - _D6 * R[:, :, 2]  # wrist centre
    wx, wy, wz = w.T
    radial2 = wx**2 + wy**2 - _D2**2
    robot = puma560()
    q = np.full((T.shape[0], 8, 6), np.nan)
    reach_all = np.zeros((T.shape[0], 8), dtype=bool)
    for ia, arm in enumerate((1.0, -1.0)):  # RIGHT, LEFT
        x1 = -arm * np.sqrt(np.maximum(radial2, 0.0))
        q1 = np.arctan2(wy * x1 - wx * _D2, wx * x1 + wy * _D2)
        X, Y = x1, -wz  # wrist centre in the arm plane (frame 1 x, y)
        cos_g = (X**2 + Y**2 - _A2**2 - _L3**2) / (2.0 * _A2 * _L3)
        reach = (radial2 >= 0.0) & (np.abs(cos_g) <= 1.0)
        cos_g = np.clip(cos_g, -1.0, 1.0)
        for ie, elbow in enumerate((1.0, -1.0)):  # ABOVE, BELOW
            sin_g = -arm * elbow * np.sqrt(1.0 - cos_g**2)
            gamma = np.arctan2(sin_g, cos_g)
            q3 = gamma + _PSI
            q2 = np.arctan2(Y, X) - np.arctan2(_L3 * sin_g, _A2 + _L3 * cos_g)
            zeros = np.zeros_like(q1)
            R03 = _first_three_rotation(robot, np.stack([q1, q2, q3, zeros, zeros, zeros], -1))
            M = np.swapaxes(R03, -1, -2) @ R  # = Rz(q4) Ry(q5) Rz(q6)
            s5 = np.hypot(M[:, 0, 2], M[:, 1, 2])
            singular = s5 < 1e-12
            q5 = np.arctan2(s5, M[:, 2, 2])
            q4 = np.where(singular, 0.0, np.arctan2(M[:, 1, 2], M[:, 0, 2]))
            q6 = np.where(
                singular, np.arctan2(M[:, 1, 0], M[:, 0, 0]), np.arctan2(M[:, 2, 1], -M[:, 2, 0])
            )
            for wq4, wq5, wq6 in ((q4, q5, q6), (q4 + np.pi, -q5, q6 + np.pi)):  # and the flipped wrist
                down = (np.cos(wq6) > 0.0) | ((np.cos(wq6) == 0.0) & (np.sin(wq6) > 0.0))
                sol = _principal(np.stack([q1, q2, q3, wq4, wq5, wq6], axis=-1))
                sol[~reach] = np.nan
                for iw in (0, 1):  # UP, DOWN
                    slot = 4 * ia + 2 * ie + iw
                    take = down if iw == 1 else ~down
                    q[take, slot] = sol[take]
                    reach_all[take, slot] = reach[take]
    return q, reach_all


def puma560_ik(T, config=None):
    """Closed-form nominal inverse kinematics of the Puma 560 (the "controller").

    Parameters
    ----------
    T : array_like, shape (..., 4, 4)
        Desired flange poses in the base frame (mm).
    config : str, optional
        One branch, e.g. ``"RIGHT-ABOVE-UP"`` (see :data:`CONFIGS` and the
        module docstring). ``None`` returns all 8.

    Returns
    -------
    q : ndarray, shape (..., 8, 6) or (..., 6)
        Joint values (rad) of the nominal robot :func:`puma560`, each joint
        taken as its principal value in ``(-π, π]`` or shifted by ``2π`` into
        the joint range. Invalid entries are NaN.
    valid : ndarray of bool, shape (..., 8) or (...)
        False where the pose is out of reach of that branch or the solution
        violates a joint limit.

    Notes
    -----
    At the wrist singularity (``q5 = 0``) only ``q4 + q6`` is determined;
    ``q4 = 0`` is returned (and ``π`` for the flipped wrist).
    """
    if config is not None and config not in CONFIGS:
        raise ValueError(f"unknown configuration {config!r}; expected one of {', '.join(CONFIGS)}")
    T = _check_transforms(T)
    batch = T.shape[:-2]
    q, reach = puma560_ik_branches(T.reshape(-1, 4, 4))
    robot = puma560()
    q, fits = _wrap_into_limits(q, robot.lower, robot.upper)
    valid = reach & np.all(fits, axis=-1)
    q[~valid] = np.nan
    q = q.reshape(batch + (8, 6))
    valid = valid.reshape(batch + (8,))
    if config is None:
        return q, valid
    k = CONFIGS.index(config)
    return q[..., k, :], valid[..., k]


def puma560_ik_nearest(T, q_ref, limits=True):
    """Closed-form IK keeping continuity: the solution nearest to reference joint values.

    What a controller does along a path or in a local area: among the 8
    branches, each joint shifted by a multiple of ``2π`` to lie nearest its
    reference value (within the joint limits, when they apply), it takes the
    solution with the smallest largest joint difference
    ``max_j |q_j - q_ref_j|``.

    Parameters
    ----------
    T : array_like, shape (..., 4, 4)
        Desired flange poses (mm).
    q_ref : array_like, shape (..., 6) or (6,)
        Reference joint values (rad), broadcast against the poses.
    limits : bool
        If true (default) only solutions within the joint limits compete; if
        false the nearest solution is returned whatever the limits (use
        :meth:`invcal.DHRobot.within_limits` to test it).

    Returns
    -------
    q : ndarray, shape (..., 6)
        NaN where no solution qualifies.
    valid : ndarray of bool, shape (...)
    config : ndarray of str, shape (...)
        The branch name of each solution ('' where invalid).
    """
    T = _check_transforms(T)
    batch = T.shape[:-2]
    q_ref = np.broadcast_to(np.asarray(q_ref, dtype=float), batch + (6,)).reshape(-1, 1, 6)
    q, reach = puma560_ik_branches(T.reshape(-1, 4, 4))
    q = q + 2.0 * np.pi * np.round((q_ref - q) / (2.0 * np.pi))
    ok = reach.copy()
    if limits:
        robot = puma560()
        # per joint, the representative within the limits nearest the reference
        best = np.where((q >= robot.lower) & (q <= robot.upper), q, np.nan)
        for shift in (-2.0 * np.pi, 2.0 * np.pi):
            cand = q + shift
            fits = (cand >= robot.lower) & (cand <= robot.upper)
            better = fits & (np.isnan(best) | (np.abs(cand - q_ref) < np.abs(best - q_ref)))
            best = np.where(better, cand, best)
        q = best
        ok &= ~np.isnan(q).any(axis=-1)
    dist = np.where(ok, np.abs(q - q_ref).max(axis=-1), np.inf)
    best = np.argmin(dist, axis=1)
    rows = np.arange(q.shape[0])
    valid = np.isfinite(dist[rows, best])
    out = np.where(valid[:, None], q[rows, best], np.nan)
    config = np.where(valid, np.array(CONFIGS)[best], "")
    return out.reshape(batch + (6,)), valid.reshape(batch), config.reshape(batch)


def _first_three_rotation(robot, q):
    """Rotation ``(N, 3, 3)`` of frame 3 for joint values ``q`` (first three used)."""
    sub = DHRobot(robot.a[:3], robot.d[:3], robot.alpha[:3], robot.theta_offset[:3])
    return sub.fk(q[:, :3])[:, :3, :3]
