"""Closed-form rigid registration of a robot model onto measurements (Kabsch / Horn).

An instrument measures a point (a laser tracker's reflector) or a frame (a
CMM's cube) on the tool, in its own coordinates::

    m_l = B (F_l x)            point:  x the reflector in flange coordinates
    M_l = B F_l X              frame:  X the measured frame in flange coordinates

with ``F_l`` the model's flange pose at the commanded joints ``q_l`` and
``B`` the robot base frame in instrument coordinates, both unknown before
identification, ``B`` arbitrary (a tracker stands anywhere). Identification
linearises around a start, so it needs ``B`` and ``x`` (or ``X``) close to
the truth first. :func:`register` finds them without any starting guess:

1. with the current tool point ``x`` (start: the flange origin), the model's
   points ``F_l x`` and the measured ``m_l`` are two point clouds related by
   ``B``: Kabsch's SVD solution (Horn's quaternion method gives the same) is
   the least-squares ``B``;
2. with that ``B``, ``B^-1 m_l - p_l = R_l x`` is linear in ``x``: least squares;
3. repeat until the tool point stops moving (each step lowers the same sum
   of squares; a few tens of iterations reach 1e-9 mm).

For measured frames the tool's rotation is then the chordal mean of
``(R_B R_l)^T R_M_l`` (an SVD too). What is left are the robot's own errors,
which identification then removes together with small corrections of ``B``
and the tool.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError


class RegistrationError(InputError):
    """The measurements cannot place the model: too few points, or all on one line (one line, no file name)."""


def kabsch(P, Q, weights=None):
    """The rotation and translation that map points ``P`` onto ``Q`` best in least squares.

    Parameters
    ----------
    P, Q : array_like, shape (M, 3)
        Corresponding points (mm), ``M >= 3`` not on one line.
    weights : array_like, shape (M,), optional

    Returns
    -------
    R : ndarray, shape (3, 3)
        A proper rotation (det +1, never a reflection).
    t : ndarray, shape (3,)
        ``Q ≈ P @ R.T + t``.

    Raises
    ------
    RegistrationError
        Fewer than 3 points, non-finite ones, or points (nearly) on one line
        (the cross-covariance's second singular value below 1e-12 of the first).
    """
    P, Q = np.asarray(P, dtype=float), np.asarray(Q, dtype=float)
    if P.shape != Q.shape or P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"need two (M, 3) point sets, got {P.shape} and {Q.shape}")
    if P.shape[0] < 3:
        raise RegistrationError(f"registration needs at least 3 points not on one line, got {P.shape[0]}")
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(Q))):
        raise RegistrationError("registration got non-finite points")
    w = np.ones(P.shape[0]) if weights is None else np.asarray(weights, dtype=float)
    w = w / w.sum()
    cp, cq = w @ P, w @ Q
    # the cross-covariance's singular values say whether the rotation is determined (scipy only warns)
    s = np.linalg.svd(((P - cp) * w[:, None]).T @ (Q - cq), compute_uv=False)
    if s[1] <= 1e-12 * max(s[0], 1e-300):
        raise RegistrationError(f"the {P.shape[0]} points are (nearly) on one line: the rotation about it is "
                                "undetermined; measure poses spread over the workspace")
    rotation, _ = Rotation.align_vectors(Q - cq, P - cp, weights=w)  # Kabsch / Markley, never a reflection
    R = rotation.as_matrix()
    return R, cq - R @ cp


def nearest_rotation(A):
    """The rotation matrix closest to ``A`` (3, 3) in the Frobenius norm (chordal mean of a sum)."""
    U, _, Vt = np.linalg.svd(np.asarray(A, dtype=float))
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    return U @ np.diag([1.0, 1.0, d]) @ Vt


@dataclass(frozen=True)
class Registration:
    """Outcome of :func:`register`.

    Attributes
    ----------
    base : ndarray, shape (4, 4)
        Robot base frame in instrument coordinates (mm).
    tool : ndarray, shape (4, 4)
        Measured point (rotation identity) or frame in flange coordinates (mm).
    rms_mm : float
        RMS distance between the measured and the registered model's points.
    iterations : int
        Iterations of the alternating solve (tool point by least squares,
        then the base by Kabsch) that were run.
    converged : bool
        The tool point moved less than ``tol_mm`` in the last iteration
        (otherwise the ``max_iter`` cap stopped it).
    step_mm : float
        How far the tool point moved in the last iteration (mm).
    tol_mm : float
    max_iter : int
        The convergence test and the cap that were used.
    """

    base: np.ndarray
    tool: np.ndarray
    rms_mm: float
    iterations: int
    converged: bool
    step_mm: float = float("nan")
    tol_mm: float = float("nan")
    max_iter: int = 0
    #: ``(K, 3)`` marker points in tool (flange) coordinates (mm) when several markers were registered, else None
    markers: np.ndarray = None

    def describe(self) -> str:
        """One sentence: what the iterations are and whether they converged."""
        what = "the alternating solve (tool point by linear least squares, then the base by Kabsch, repeated) "
        if self.converged:
            return (what + f"converged in {self.iterations} iterations (the tool point moved less than "
                    f"{self.tol_mm:g} mm in the last)")
        return (what + f"stopped at its cap of {self.max_iter} iterations without converging (the tool point still "
                f"moved {self.step_mm:.3g} mm in the last; the identification refines it)")


def register(model, q, positions, rotations=None, tool_guess=None, tol_mm=1e-9, max_iter=200,
             marker=None) -> Registration:
    """Base frame and tool point (and tool rotation) that put ``model`` best onto measurements.

    Parameters
    ----------
    model : DHRobot
        Its own base and tool frames are ignored: the flange poses ``F_l``
        are those of the bare chain.
    q : array_like, shape (M, n)
        Commanded joint values (rad).
    positions : array_like, shape (M, 3)
        Measured points in instrument coordinates (mm).
    rotations : array_like, shape (M, 3, 3), optional
        Measured orientations: also register the tool's rotation.
    tool_guess : array_like, shape (3,) or (K, 3), optional
        Starting tool point (mm, flange coordinates), one per marker with
        ``marker``; default the flange origin.
    marker : array_like of int, shape (M,), optional
        Which of ``K`` points on the tool each row measures (several markers
        on a hand plate): each gets its own point, the base is shared.

    Returns
    -------
    Registration

    Raises
    ------
    RegistrationError
        Fewer than 3 poses, or the model's points on one line (:func:`kabsch`).
    """
    bare = model.with_frames(np.eye(4), np.eye(4))
    F = bare.fk(np.asarray(q, dtype=float))
    Rl, pl = F[:, :3, :3], F[:, :3, 3]
    m = np.asarray(positions, dtype=float)
    k = np.zeros(m.shape[0], dtype=int) if marker is None else np.asarray(marker, dtype=int)
    K = int(k.max()) + 1 if k.size else 1
    x = np.zeros((K, 3)) if tool_guess is None else np.array(np.broadcast_to(tool_guess, (K, 3)), dtype=float)
    converged = False
    step = float("nan")
    it = 0
    for it in range(1, max_iter + 1):
        RB, tB = kabsch(np.einsum("lij,lj->li", Rl, x[k]) + pl, m)
        local = (m - tB) @ RB - pl  # B^-1 m_l - p_l = R_l x_k
        x_new = x.copy()
        for j in range(K):
            rows = k == j
            if rows.any():
                x_new[j] = np.linalg.lstsq(Rl[rows].reshape(-1, 3), local[rows].reshape(-1), rcond=None)[0]
        step = float(np.linalg.norm(x_new - x, axis=1).max())
        x = x_new
        if step < tol_mm:
            converged = True
            break
    RB, tB = kabsch(np.einsum("lij,lj->li", Rl, x[k]) + pl, m)
    base = np.eye(4)
    base[:3, :3], base[:3, 3] = RB, tB
    tool = np.eye(4)
    tool[:3, 3] = x[0] if marker is None else 0.0
    if rotations is not None:
        Rm = np.asarray(rotations, dtype=float)
        tool[:3, :3] = nearest_rotation(np.einsum("lji,jk,lkm->im", Rl, RB.T, Rm))  # Σ (R_B R_l)^T R_M
    predicted = np.einsum("ij,lj->li", RB, np.einsum("lij,lj->li", Rl, x[k]) + pl) + tB
    rms = float(np.sqrt(np.mean(np.sum((predicted - m) ** 2, axis=1))))
    return Registration(base, tool, rms, it, converged, float(step), float(tol_mm), int(max_iter),
                        None if marker is None else x)
