"""Serial robots of revolute joints in standard Denavit-Hartenberg form."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import kinematics
from .parameters import FRAME_NAMES, parameter_names, split_errors
from .rotations import (
    matrix_from_quaternion,
    matrix_from_rotvec,
    quaternion_from_matrix,
    right_jacobian,
)


def perturbation(delta) -> np.ndarray:
    """``P(δ)``: the rigid transform ``(4, 4)`` with translation ``δ[:3]`` (mm) and rotation vector ``δ[3:]`` (rad)."""
    P = np.eye(4)
    P[:3, :3] = matrix_from_rotvec(np.asarray(delta[3:], dtype=float))
    P[:3, 3] = delta[:3]
    return P


def perturbation_chart(delta) -> np.ndarray:
    """``(6, 6)`` ``C`` with ``P(δ + dδ) = P(δ) P(C dδ)`` to first order (:func:`perturbation`).

    ``C = diag(R(δ)ᵀ, J_r(δ[3:]))``: a translation step ``dδ[:3]`` in the outer
    frame is ``R(δ)ᵀ dδ[:3]`` in the perturbed one, and a rotation-vector step
    maps through SO(3)'s right Jacobian (:func:`~invcal.model.rotations.right_jacobian`).
    """
    delta = np.asarray(delta, dtype=float)
    C = np.zeros((6, 6))
    C[:3, :3] = matrix_from_rotvec(delta[3:6]).T
    C[3:, 3:] = right_jacobian(delta[3:6])
    return C


def blocks_chart(delta, p, starts) -> np.ndarray:
    """``(p, p)`` identity with :func:`perturbation_chart` of ``delta[s:s + 6]`` on the diagonal at each of
    ``starts``: the error chart of a model whose errors there compose as perturbations and elsewhere add.

    Raises
    ------
    ValueError
        If ``delta`` does not have ``p`` entries.
    """
    delta = np.asarray(delta, dtype=float).ravel()
    if delta.size != p:
        raise ValueError(f"errors must have {p} entries, got {delta.size}")
    C = np.eye(p)
    for start in starts:
        C[start:start + 6, start:start + 6] = perturbation_chart(delta[start:start + 6])
    return C


def canonical_frame(value, name):
    """Canonical ``(pose7, matrix)`` of a frame: ``(x, y, z mm, qw, qx, qy, qz)`` and its ``(4, 4)``.

    ``value`` is ``None`` (identity), a ``(4, 4)`` rigid transform or a
    7-vector with a unit quaternion (scalar first). The quaternion is the
    stored form (files round-trip it exactly); the matrix is derived from it.
    """
    if value is None:
        pose = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    else:
        arr = np.array(value, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite")
        if arr.shape == (4, 4):
            R = arr[:3, :3]
            if np.abs(R @ R.T - np.eye(3)).max() > 1e-9 or np.linalg.det(R) < 0 or \
                    np.abs(arr[3] - [0, 0, 0, 1]).max() > 0:
                raise ValueError(f"{name} must be a rigid transform (orthonormal right-handed rotation, "
                                 "last row 0 0 0 1)")
            pose = np.concatenate([arr[:3, 3], quaternion_from_matrix(R)])
        elif arr.shape == (7,):
            if abs(np.linalg.norm(arr[3:]) - 1.0) > 1e-6:
                raise ValueError(f"{name} quaternion must have unit norm, got {np.linalg.norm(arr[3:]):.9g}")
            pose = arr.copy()
        else:
            raise ValueError(f"{name} must be a (4, 4) transform or (x, y, z, qw, qx, qy, qz), got shape {arr.shape}")
    F = np.eye(4)
    if not np.array_equal(pose[3:], [1.0, 0.0, 0.0, 0.0]):
        F[:3, :3] = matrix_from_quaternion(pose[3:])
    F[:3, 3] = pose[:3]
    pose.flags.writeable = False
    F.flags.writeable = False
    return pose, F


def readonly_vector(values, n, name, default):
    """A read-only float ``(n,)`` copy of ``values`` (``default`` everywhere when None); ValueError on another shape."""
    if values is None:
        arr = np.full(n, default, dtype=float)
    else:
        arr = np.array(values, dtype=float)
        if arr.shape != (n,):
            raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    arr.flags.writeable = False
    return arr


def check_limits(lower, upper) -> None:
    """ValueError naming the first joint whose limits are NaN or not ``lower < upper``."""
    if np.any(np.isnan(lower)) or np.any(np.isnan(upper)):
        raise ValueError("joint limits must not be NaN")
    bad = np.flatnonzero(np.asarray(lower) >= np.asarray(upper))
    if bad.size:
        raise ValueError(f"joint {bad[0] + 1}: lower limit must be below upper limit")


class DHRobot:
    """An immutable serial robot of ``n`` revolute joints, standard D-H.

    Link ``i`` (base to flange) is ::

        A_i = Rz(q_i + theta_offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i) [Ry(beta_i)]

    and the flange pose is ``A_1 ... A_n`` in the base frame. The factor
    ``Ry(beta_i)`` is present on Hayati links only (see
    :mod:`invcal.model.parameters`). With a base frame ``B`` and a tool frame ``X``
    the end frame is ``B A_1 ... A_n X``: :meth:`fk` and the Jacobians refer
    to it, in world (instrument) coordinates; both are the identity by
    default, so the end frame is the flange in the base frame.

    Parameters
    ----------
    a, d : array_like, shape (n,)
        Link lengths and link offsets (mm).
    alpha : array_like, shape (n,)
        Link twists (rad).
    theta_offset : array_like, shape (n,), optional
        Joint zero offsets (rad); zeros if omitted.
    lower, upper : array_like, shape (n,), optional
        Joint limits (rad); ``-inf`` / ``inf`` (no limit) if omitted.
    name : str
        A label for reports.
    beta : array_like, shape (n,), optional
        Hayati tilts (rad); a finite entry makes that link a Hayati link,
        ``nan`` leaves it a plain D-H link. ``None``: no Hayati links.
    base : array_like, shape (4, 4) or (7,), optional
        The robot base frame in world (instrument) coordinates: a rigid
        transform (mm) or ``(x, y, z [mm], qw, qx, qy, qz)``.
    tool : array_like, shape (4, 4) or (7,), optional
        The measured point or frame in flange coordinates, same forms.
    tool_point : bool
        The tool is a measured point (a tracker's reflector), identified from
        positions only: its rotation, and with it the end frame's
        orientation about the last link, is not known.

    Notes
    -----
    All arrays are stored read-only; methods that change the robot
    (:meth:`with_errors`) return a new one. Joint arrays passed to methods
    have shape ``(..., n)`` with any batch shape.
    """

    __slots__ = ("a", "d", "alpha", "theta_offset", "beta", "hayati", "lower", "upper", "name", "base", "tool",
                 "base_pose", "tool_pose", "tool_point", "_casadi")

    def __init__(self, a, d, alpha, theta_offset=None, lower=None, upper=None, name="", beta=None, base=None,
                 tool=None, tool_point=False):
        a = np.array(a, dtype=float)
        if a.ndim != 1 or a.size == 0:
            raise ValueError(f"a must be a non-empty 1-D array, got shape {a.shape}")
        n = a.size
        setattr_ = object.__setattr__
        setattr_(self, "a", readonly_vector(a, n, "a", 0.0))
        setattr_(self, "d", readonly_vector(d, n, "d", 0.0))
        setattr_(self, "alpha", readonly_vector(alpha, n, "alpha", 0.0))
        setattr_(self, "theta_offset", readonly_vector(theta_offset, n, "theta_offset", 0.0))
        setattr_(self, "lower", readonly_vector(lower, n, "lower", -np.inf))
        setattr_(self, "upper", readonly_vector(upper, n, "upper", np.inf))
        setattr_(self, "name", str(name))
        for key, value in (("base", base), ("tool", tool)):
            pose, matrix = canonical_frame(value, key)
            setattr_(self, f"{key}_pose", pose)
            setattr_(self, key, matrix)
        setattr_(self, "tool_point", bool(tool_point))
        setattr_(self, "_casadi", {})
        beta = readonly_vector(beta, n, "beta", np.nan)
        hayati = ~np.isnan(beta)
        hayati.flags.writeable = False
        setattr_(self, "hayati", hayati)
        setattr_(self, "beta", readonly_vector(np.where(hayati, beta, 0.0), n, "beta", 0.0))
        for key in ("a", "d", "alpha", "theta_offset", "beta"):
            if not np.all(np.isfinite(getattr(self, key))):
                raise ValueError(f"{key} must be finite")
        check_limits(self.lower, self.upper)

    def __setattr__(self, key, value):
        raise AttributeError("DHRobot is immutable; use with_errors() for a modified copy")

    # ------------------------------------------------------------------ basics
    @property
    def n(self) -> int:
        """Number of joints."""
        return self.a.size

    @property
    def joint_units(self) -> tuple:
        """``"rad"`` for every joint (a D-H robot's joints are revolute)."""
        return ("rad",) * self.n

    @property
    def prismatic(self) -> np.ndarray:
        """``(n,)`` bool: no joint is prismatic."""
        return np.zeros(self.n, dtype=bool)

    @property
    def joint_names(self) -> tuple:
        """``("joint1", ...)``."""
        return tuple(f"joint{i + 1}" for i in range(self.n))

    #: A D-H robot measures one end point: it has no named markers.
    marker_names = ()

    @property
    def n_kinematic(self) -> int:
        """Number of D-H errors, ``4 n``."""
        return 4 * self.n

    @property
    def reach_mm(self) -> float:
        """An upper bound of the end point's distance from the base origin (mm): ``Σ|a| + Σ|d| + |tool|``."""
        return float(np.sum(np.abs(self.a)) + np.sum(np.abs(self.d)) + np.linalg.norm(self.tool[:3, 3]))

    def error_is_length(self, frames=False) -> np.ndarray:
        """Bool per error entry: a length (mm), not an angle (rad)."""
        from .parameters import is_length

        return is_length(self.n, self.hayati, frames)

    @property
    def parameter_table(self) -> np.ndarray:
        """``(n, 4)`` table of ``(a mm, d mm or beta rad, alpha rad, theta_offset rad)``.

        The columns follow the parameter layout of :mod:`invcal.model.parameters`
        (column 1 is ``beta`` on Hayati links), so
        ``robot.with_errors(delta).parameter_table == robot.parameter_table + delta``.
        """
        second = np.where(self.hayati, self.beta, self.d)
        return np.stack([self.a, second, self.alpha, self.theta_offset], axis=1)

    @property
    def parameter_names(self) -> list[str]:
        """Names of the ``4 n`` D-H error entries (see :func:`invcal.parameter_names`)."""
        return parameter_names(self.n, self.hayati)

    def error_names(self, frames=False) -> list[str]:
        """Names of the error vector: ``4 n`` D-H errors, then with ``frames`` the 12 base and tool errors."""
        return self.parameter_names + (list(FRAME_NAMES) if frames else [])

    @property
    def has_frames(self) -> bool:
        """Whether the base or the tool frame differs from the identity."""
        return not (np.array_equal(self.base, np.eye(4)) and np.array_equal(self.tool, np.eye(4)))

    def parallel_links(self, tol=1e-3) -> np.ndarray:
        """0-based links ``i < n - 1`` whose joint axes ``i`` and ``i + 1`` are parallel.

        ``|sin α_i| < tol`` (rad). The D-H offset ``d_i`` of such a link is
        redundant with ``d_{i+1}``; :meth:`with_hayati` replaces it by ``β_i``.
        """
        return np.flatnonzero(np.abs(np.sin(self.alpha[:-1])) < tol)

    def with_hayati(self, links=None) -> "DHRobot":
        """The same geometry with ``links`` (0-based; default :meth:`parallel_links`) as Hayati links.

        Links that already are Hayati links keep their ``beta``; new ones get
        ``beta = 0``, so the flange poses are unchanged.
        """
        links = self.parallel_links() if links is None else np.asarray(links, dtype=int)
        beta = np.where(self.hayati, self.beta, np.nan)
        beta[links] = np.where(self.hayati[links], self.beta[links], 0.0)
        return self._replace(beta=beta)

    def _replace(self, **changes) -> "DHRobot":
        fields = dict(
            a=self.a, d=self.d, alpha=self.alpha, theta_offset=self.theta_offset,
            lower=self.lower, upper=self.upper, name=self.name,
            beta=np.where(self.hayati, self.beta, np.nan), base=self.base_pose, tool=self.tool_pose,
            tool_point=self.tool_point,
        )
        fields.update(changes)
        return DHRobot(**fields)

    def renamed(self, name: str) -> "DHRobot":
        """The same robot under another name."""
        return self._replace(name=name)

    def with_frames(self, base=None, tool=None, tool_point=False) -> "DHRobot":
        """The same chain with a base and a tool frame (``None`` = the identity); ``tool_point``: see the class."""
        return self._replace(base=base, tool=tool, tool_point=tool_point)

    def __repr__(self):
        return f"DHRobot(name={self.name!r}, n={self.n})"

    def __eq__(self, other):
        if not isinstance(other, DHRobot):
            return NotImplemented
        return self.name == other.name and self.tool_point == other.tool_point and all(
            np.array_equal(getattr(self, k), getattr(other, k))
            for k in ("a", "d", "alpha", "theta_offset", "beta", "hayati", "lower", "upper", "base_pose", "tool_pose")
        )

    __hash__ = None

    def _joints(self, q):
        q = np.asarray(q, dtype=float)
        if q.ndim == 0 or q.shape[-1] != self.n:
            raise ValueError(f"joint values must have shape (..., {self.n}), got {q.shape}")
        batch = q.shape[:-1]
        Q = np.ascontiguousarray(q.reshape(-1, self.n).T)
        return Q, batch

    def z_axis_placements(self):
        """The chain in the z-axis form of :mod:`invcal.model.kinematics`: rotations ``(n + 1, 3, 3)``, translations ``(n + 1, 3)``.

        ``P_0 = I`` and ``P_{i+1} = Tz(d_i) Tx(a_i) Rx(α_i) [Ry(β_i)]``; joint
        ``i`` turns ``Rz(q_i + theta_offset_i)`` between them (mm, rad).
        """
        n = self.n
        R = np.zeros((n + 1, 3, 3))
        t = np.zeros((n + 1, 3))
        R[0] = np.eye(3)
        ca, sa, cb, sb = np.cos(self.alpha), np.sin(self.alpha), np.cos(self.beta), np.sin(self.beta)
        # Rx(α) Ry(β) = [[cβ, 0, sβ], [sα sβ, cα, -sα cβ], [-cα sβ, sα, cα cβ]]
        R[1:, 0, 0], R[1:, 0, 2] = cb, sb
        R[1:, 1, 0], R[1:, 1, 1], R[1:, 1, 2] = sa * sb, ca, -sa * cb
        R[1:, 2, 0], R[1:, 2, 1], R[1:, 2, 2] = -ca * sb, sa, ca * cb
        t[1:, 0], t[1:, 2] = self.a, self.d
        return R, t

    def _sweep(self, Q, keep_joints=False, keep_links=False, frames=True):
        base = self.base if self.has_frames and frames else None
        tool = self.tool if self.has_frames and frames else None
        R, t = self.z_axis_placements()
        return kinematics.chain_sweep(Q, R, t, np.zeros(self.n, dtype=bool), self.theta_offset, base=base,
                                      tool=tool, keep=keep_joints or keep_links)

    def within_limits(self, q) -> np.ndarray:
        """``(...)`` bool: every joint value of ``q`` ``(..., n)`` within its limits."""
        q = np.asarray(q, dtype=float)
        return np.all((q >= self.lower) & (q <= self.upper), axis=-1)

    # -------------------------------------------------------------- kinematics
    def _evaluate(self, q, shapes, fill, **keep):
        """Outputs of shapes ``(..., *shape)`` filled chunk by chunk (:data:`invcal.model.kinematics.CHUNK` points).

        ``fill(sweep, *out_chunks)`` writes one chunk's sweep into the
        ``(N_chunk, *shape)`` slices of the outputs.
        """
        Q, batch = self._joints(q)
        N = Q.shape[1]
        outs = [np.empty((N,) + tuple(shape)) for shape in shapes]
        for part in kinematics.chunks(N):
            fill(self._sweep(Q[:, part], **keep), *(out[part] for out in outs))
        return [out.reshape(batch + tuple(shape)) for out, shape in zip(outs, shapes)]

    def fk(self, q) -> np.ndarray:
        """End-frame poses: the flange in the base frame, or ``B A_1 ... A_n X`` with frames.

        Parameters
        ----------
        q : array_like, shape (..., n)
            Joint values (rad).

        Returns
        -------
        ndarray, shape (..., 4, 4)
            Position in mm.
        """
        (T,) = self._evaluate(q, [(4, 4)], lambda s, T: kinematics.poses(s, T))
        return T

    def jacobian(self, q) -> np.ndarray:
        """Geometric Jacobian of the end frame (the flange) in world (base) coordinates.

        Parameters
        ----------
        q : array_like, shape (..., n)
            Joint values (rad).

        Returns
        -------
        ndarray, shape (..., 6, n)
            Rows ``(v_x, v_y, v_z, ω_x, ω_y, ω_z)``: the velocity of the end
            point (mm/rad) and the angular velocity (rad/rad), both in world
            coordinates, per unit joint rate.
        """
        (J,) = self._evaluate(q, [(6, self.n)], lambda s, J: kinematics.geometric_jacobian(s, J), keep_joints=True)
        return J

    def fk_jacobian(self, q):
        """Flange poses and geometric Jacobians from one sweep of the chain.

        Returns
        -------
        T : ndarray, shape (..., 4, 4)
        J : ndarray, shape (..., 6, n)
            As :meth:`fk` and :meth:`jacobian`.
        """
        def fill(s, T, J):
            kinematics.poses(s, T)
            kinematics.geometric_jacobian(s, J)

        T, J = self._evaluate(q, [(4, 4), (6, self.n)], fill, keep_joints=True)
        return T, J

    def frames(self, q) -> np.ndarray:
        """All link frames ``T_0 = I, T_1 = A_1, ..., T_n = A_1 ... A_n``.

        Parameters
        ----------
        q : array_like, shape (..., n)
            Joint values (rad).

        Returns
        -------
        ndarray, shape (..., n + 1, 4, 4)
            Frame ``i`` in the base frame (mm), without base or tool frames;
            ``[..., n, :, :]`` is the flange.
        """
        Q, batch = self._joints(q)
        N = Q.shape[1]
        out = np.empty((N, self.n + 1, 4, 4))
        for part in kinematics.chunks(N):
            s = self._sweep(Q[:, part], keep_joints=True, frames=False)
            for i, frame in enumerate(s.joints + [s.flange]):  # frame i (D-H) is joint i+1's, then the flange
                kinematics.poses(kinematics.ChainSweep(*frame, []), out[part, i])
        return out.reshape(batch + (self.n + 1, 4, 4))

    def identification_jacobian(self, q, frames=False) -> np.ndarray:
        """Derivative of the end-frame pose with respect to the errors.

        Parameters
        ----------
        q : array_like, shape (..., n)
            Joint values (rad).
        frames : bool
            Also the 12 base and tool errors.

        Returns
        -------
        ndarray, shape (..., 6, 4 n) or (..., 6, 4 n + 12)
            Rows as :meth:`jacobian`; columns in the layout of
            :mod:`invcal.model.parameters` (``Δa_i`` mm, ``Δd_i`` mm or ``Δβ_i`` rad,
            ``Δα_i`` rad, ``Δθ_i`` rad, link-major; then the base and tool
            errors). To first order
            ``pose_error(with_errors(δ).fk(q), fk(q)) = G @ δ.ravel()``.
        """
        m = 4 * self.n

        def fill(s, G):
            kinematics.parameter_jacobian(s, G[..., :m], self.hayati, self.beta)
            if frames:
                kinematics.frame_jacobian(s, G[..., m:], self.base if self.has_frames else None)

        (G,) = self._evaluate(q, [(6, m + 12 * bool(frames))], fill, keep_joints=True, keep_links=True)
        return G

    def error_chart(self, delta, frames=False) -> np.ndarray:
        """``(p, p)`` ``C`` with ``with_errors(δ + dδ) = with_errors(δ).with_errors(C dδ)`` to first order.

        D-H errors add, so their block is the identity; the base and tool
        errors compose (``B P(δ) P(ε)``), their blocks are
        :func:`perturbation_chart`. So ``identification_jacobian`` of the
        robot with errors ``δ``, times ``C``, is the derivative with respect
        to ``δ`` itself (what an optimiser over ``δ`` needs).

        Parameters
        ----------
        delta : array_like, shape (p,)
            Errors in the layout of ``error_names(frames)`` (mm, rad).
        """
        m = 4 * self.n
        return blocks_chart(delta, len(self.error_names(frames)), (m, m + 6) if frames else ())

    # ------------------------------------------------------------ derivations
    def with_errors(self, delta) -> "DHRobot":
        """A new robot with D-H errors added to the parameters.

        Parameters
        ----------
        delta : array_like, shape (n, 4), (4 n,) or (4 n + 12,)
            ``(Δa mm, Δd mm, Δα rad, Δθ rad)`` per link, the layout of
            :mod:`invcal.model.parameters` (``Δβ`` in column 1 of Hayati links);
            ``Δθ`` adds to ``theta_offset``. With 12 more entries, the base
            and tool errors: ``B' = B P(δ_base)``, ``X' = X P(δ_tool)``.
        """
        dh, frame = split_errors(delta, self.n)
        table = self.parameter_table + dh
        base, tool = self.base_pose, self.tool_pose
        if np.any(frame[:6]):
            base = self.base @ perturbation(frame[:6])
        if np.any(frame[6:]):
            tool = self.tool @ perturbation(frame[6:])
        return self._replace(
            a=table[:, 0],
            d=np.where(self.hayati, self.d, table[:, 1]),
            beta=np.where(self.hayati, table[:, 1], np.nan),
            alpha=table[:, 2],
            theta_offset=table[:, 3],
            base=base,
            tool=tool,
        )

    def error_to(self, other: "DHRobot") -> np.ndarray:
        """``(n, 4)`` errors ``δ`` such that ``self.with_errors(δ)`` has ``other``'s D-H parameters.

        Base and tool frames are not compared.

        Raises
        ------
        ValueError
            If the robots differ in joint count, in which links are Hayati
            links, or in the (fixed) ``d`` of a Hayati link.
        """
        if other.n != self.n:
            raise ValueError(f"robots have {self.n} and {other.n} joints")
        if not np.array_equal(self.hayati, other.hayati):
            raise ValueError("robots differ in which links are Hayati links")
        if not np.array_equal(self.d[self.hayati], other.d[other.hayati]):
            raise ValueError("robots differ in the fixed d of a Hayati link")
        return other.parameter_table - self.parameter_table

    def casadi_fk(self, frames=False):
        """The chain as a CasADi ``Function`` ``fk(q, dk) -> T``.

        ``q`` is ``(n, 1)`` joint values (rad), ``dk`` the errors in the
        layout of :mod:`invcal.model.parameters` added to this robot's parameters:
        ``(4 n, 1)`` D-H errors, or with ``frames`` ``(4 n + 12, 1)`` D-H,
        base and tool errors. ``T`` is the ``4 x 4`` end frame, as
        :meth:`fk` (mm). Built once per robot and cached; see
        :func:`invcal.model.symbolic.dh_function`.
        """
        if frames not in self._casadi:
            from .symbolic import dh_function

            self._casadi[frames] = dh_function(self, frames=frames)
        return self._casadi[frames]

    # -------------------------------------------------------------------- files
    @classmethod
    def load(cls, path):
        """Read a robot file (TOML; a D-H file with a prismatic joint, or a placement-form one, gives a
        :class:`~invcal.model.chain.SerialChain`); see :mod:`invcal.model.robotfile`."""
        from .robotfile import load_robot

        return load_robot(path)

    def save(self, path) -> None:
        """Write a robot file (TOML, ``_rad`` keys, full precision), atomically."""
        from .robotfile import save_robot

        save_robot(self, Path(path))
