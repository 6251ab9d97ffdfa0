"""Any serial chain of joint placements: the general kinematic model.

A chain of ``n`` joints is written down once, here::

    T(q) = B · M_0 J_0(q_0 + o_0) · M_1 J_1(q_1 + o_1) ··· M_{n-1} J_{n-1}(q_{n-1} + o_{n-1}) · M_n · X

* ``M_i`` (``placements[i]``, ``i < n``): the fixed rigid transform (mm) from
  the frame of the previous joint after its motion (for ``i = 0``, the
  chain's base link) to joint ``i``'s frame; ``M_n`` from the last joint's
  frame to the flange (the tip link);
* ``J_i(s)``: the joint's motion, a rotation of ``s`` rad about the unit
  ``axes[i]`` (revolute) or a translation of ``s`` mm along it (prismatic),
  in joint ``i``'s frame; ``o_i`` its zero offset (rad or mm);
* ``B`` the base frame (the base link in the instrument's coordinates) and
  ``X`` the tool frame (the measured point or frame in flange coordinates),
  as on :class:`~invcal.model.robot.DHRobot`;
* ``markers``: named points (mm) in tool coordinates, for instruments that
  measure several points on the hand (motion capture).

Standard D-H, modified D-H (Craig) and URDF are ways to build a chain
(:meth:`SerialChain.from_dh`, :meth:`SerialChain.from_modified_dh`,
:func:`invcal.model.urdf_import.chain_from_urdf`).

**Error parameters** (written down once, here). Per joint ``i``, seven:
the placement error ``δ_i = (dx, dy, dz [mm], rx, ry, rz [rad])`` applied on
the right in joint ``i``'s *axis frame* ``M_i A_i`` (``A_i`` the fixed
rotation of :func:`axis_frame`, whose z is the joint axis),
``M_i' = M_i A_i P(δ_i) A_i^T``, so that ``dz`` is a shift along the axis and
``drz`` a turn about it (the two a joint's motion makes redundant), then the joint
offset error (``dtheta_rad`` for a revolute joint, ``doffset_mm`` for a
prismatic one); then the flange placement's six, ``M_n' = M_n P(δ_n)``:
``7 n + 6`` entries, named ``<joint>.dx_mm ... <joint>.drz_rad,
<joint>.dtheta_rad`` and ``<flange>.dx_mm ...``. With ``frames``: the base's
six (``B' = B P(δ)``, :data:`~invcal.model.parameters.FRAME_NAMES`), then the
tool's six (``X' = X P(δ)``) or, on a chain with markers, three per marker
(``m' = m + δ`` in tool coordinates, ``dmarker_<name>_x_mm`` ...). Many of
these are redundant (a revolute offset with the rotation of its placement
about the axis; the flange placement with the tool): which ones are
identified is decided by :func:`invcal.identify.identifiability.select_free`.

The engine is batched: ``N`` joint vectors go through one ``(N, 4, 4)``
product per joint (chunks of :data:`CHUNK`), no Python loop over points.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import kinematics
from .parameters import FRAME_NAMES
from .robot import (
    blocks_chart,
    canonical_frame,
    check_limits,
    perturbation,
    readonly_vector,
)

REVOLUTE = "revolute"
PRISMATIC = "prismatic"
JOINT_TYPES = (REVOLUTE, PRISMATIC)
#: Placement error components, in order, with units.
PLACEMENT_ERRORS = ("dx_mm", "dy_mm", "dz_mm", "drx_rad", "dry_rad", "drz_rad")
#: Errors per joint: the six placement errors and the offset.
PER_JOINT = 7
#: Points per batch in the engine (bounds the temporaries: about 20 (N, 4, 4) arrays).
CHUNK = 10_000
BASE_NAMES = FRAME_NAMES[:6]
TOOL_NAMES = FRAME_NAMES[6:]


def _rigid(T, what):
    T = np.array(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{what} must be a finite (4, 4) transform")
    R = T[:3, :3]
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-9 or np.linalg.det(R) < 0 or np.abs(T[3] - [0, 0, 0, 1]).max() > 0:
        raise ValueError(f"{what} must be a rigid transform (orthonormal right-handed rotation, last row 0 0 0 1)")
    return T


def axis_motion(axis, value, prismatic) -> np.ndarray:
    """``(4, 4)``: a rotation of ``value`` rad about the unit ``axis`` (Rodrigues) or a translation of ``value`` mm
    along it; a joint's motion ``J(value)`` in its frame."""
    T = np.eye(4)
    a = np.asarray(axis, dtype=float)
    if prismatic:
        T[:3, 3] = value * a
        return T
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    T[:3, :3] = np.eye(3) + np.sin(value) * K + (1.0 - np.cos(value)) * (K @ K)
    return T


def axis_frame(axis) -> np.ndarray:
    """``(3, 3)`` the fixed rotation ``A`` with ``A e_z = axis`` (unit): identity for z, a half turn about x for -z,
    else the smallest rotation (about ``e_z × axis``)."""
    a = np.asarray(axis, dtype=float)
    c, s = float(a[2]), float(np.hypot(a[0], a[1]))
    if s == 0.0:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = np.array([-a[1], a[0], 0.0]) / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


class SerialChain:
    """An immutable serial chain of revolute and prismatic joints (see the module for the formula).

    Parameters
    ----------
    placements : array_like, shape (n + 1, 4, 4)
        ``M_0 ... M_n`` (mm).
    joint_types : sequence of str, length n
        ``"revolute"`` or ``"prismatic"``.
    axes : array_like, shape (n, 3), optional
        Joint axes in the joint frames (normalised here); z if omitted.
    offsets : array_like, shape (n,), optional
        Joint zero offsets (rad or mm); zeros if omitted.
    lower, upper : array_like, shape (n,), optional
        Joint limits (rad or mm); none if omitted.
    joint_names : sequence of str, optional
        Names used in parameter names; ``joint1 ...`` if omitted.
    name : str
    base, tool, tool_point
        As :class:`~invcal.model.robot.DHRobot`.
    markers : mapping of str to array_like (3,), optional
        Named measured points in tool coordinates (mm).
    flange_name : str
        Name of the tip link (the flange placement's parameter names).
    """

    __slots__ = (
        "_casadi",
        "axes",
        "base",
        "base_pose",
        "flange_name",
        "joint_names",
        "joint_types",
        "lower",
        "marker_names",
        "marker_points",
        "name",
        "offsets",
        "placements",
        "prismatic",
        "tool",
        "tool_point",
        "tool_pose",
        "upper",
    )

    def __init__(self, placements, joint_types, axes=None, offsets=None, lower=None, upper=None, joint_names=None,
                 name="", base=None, tool=None, tool_point=False, markers=None, flange_name="flange"):
        placements = np.array(placements, dtype=float)
        if placements.ndim != 3 or placements.shape[1:] != (4, 4) or placements.shape[0] < 2:
            raise ValueError(f"placements must have shape (n + 1, 4, 4) with n >= 1, got {placements.shape}")
        n = placements.shape[0] - 1
        for i in range(n + 1):
            placements[i] = _rigid(placements[i], f"placement {i}")
        types = tuple(str(t) for t in joint_types)
        if len(types) != n or any(t not in JOINT_TYPES for t in types):
            raise ValueError(f"joint_types must be {n} of {JOINT_TYPES}, got {types}")
        axes = np.tile([0.0, 0.0, 1.0], (n, 1)) if axes is None else np.array(axes, dtype=float)
        if axes.shape != (n, 3) or not np.all(np.isfinite(axes)):
            raise ValueError(f"axes must be finite with shape ({n}, 3), got {axes.shape}")
        norms = np.linalg.norm(axes, axis=1)
        if np.any(norms < 1e-9):
            raise ValueError(f"joint {int(np.argmin(norms)) + 1}: zero axis")
        names = tuple(f"joint{i + 1}" for i in range(n)) if joint_names is None else tuple(map(str, joint_names))
        if len(names) != n or len(set(names)) != n:
            raise ValueError(f"joint_names must be {n} distinct names")
        setattr_ = object.__setattr__
        placements.flags.writeable = False
        setattr_(self, "placements", placements)
        setattr_(self, "joint_types", types)
        prismatic = np.array([t == PRISMATIC for t in types])
        prismatic.flags.writeable = False
        setattr_(self, "prismatic", prismatic)
        # an axis already of unit norm (to 4 ulps) is kept as given, so files round-trip exactly
        axes = np.where(np.abs(norms - 1.0)[:, None] <= 4 * np.finfo(float).eps, axes, axes / norms[:, None])
        axes.flags.writeable = False
        setattr_(self, "axes", axes)
        setattr_(self, "offsets", readonly_vector(offsets, n, "offsets", 0.0))
        setattr_(self, "lower", readonly_vector(lower, n, "lower", -np.inf))
        setattr_(self, "upper", readonly_vector(upper, n, "upper", np.inf))
        setattr_(self, "joint_names", names)
        setattr_(self, "name", str(name))
        setattr_(self, "flange_name", str(flange_name))
        for key, value in (("base", base), ("tool", tool)):
            pose, matrix = canonical_frame(value, key)
            setattr_(self, f"{key}_pose", pose)
            setattr_(self, key, matrix)
        setattr_(self, "tool_point", bool(tool_point))
        markers = dict(markers or {})
        points = np.array([np.asarray(v, dtype=float).reshape(3) for v in markers.values()]).reshape(-1, 3)
        if not np.all(np.isfinite(points)):
            raise ValueError("marker points must be finite")
        points.flags.writeable = False
        setattr_(self, "marker_names", tuple(map(str, markers)))
        setattr_(self, "marker_points", points)
        setattr_(self, "_casadi", {})
        if not np.all(np.isfinite(self.offsets)):
            raise ValueError("offsets must be finite")
        check_limits(self.lower, self.upper)

    def __setattr__(self, key, value):
        raise AttributeError("SerialChain is immutable; use with_errors() for a modified copy")

    # ------------------------------------------------------------ builders
    @classmethod
    def from_dh(cls, a, d, alpha, theta_offset=None, joint_types=None, **kwargs) -> SerialChain:
        """A chain from standard D-H: ``A_i = Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i)``.

        A revolute joint moves ``θ_i = q_i + theta_offset_i``; a prismatic
        one ``d_i = q_i + d[i]`` (its ``theta_offset`` is fixed). Lengths mm,
        angles rad; ``kwargs`` go to the constructor.
        """
        a, d, alpha = (np.asarray(v, dtype=float) for v in (a, d, alpha))
        n = a.size
        theta = np.zeros(n) if theta_offset is None else np.asarray(theta_offset, dtype=float)
        types = (REVOLUTE,) * n if joint_types is None else tuple(joint_types)
        placements = np.empty((n + 1, 4, 4))
        offsets = np.empty(n)
        previous = np.eye(4)
        for i in range(n):
            if types[i] == PRISMATIC:
                placements[i] = previous @ _rz(theta[i])
                offsets[i] = d[i]
                previous = _tx(a[i]) @ _rx(alpha[i])
            else:
                placements[i] = previous
                offsets[i] = theta[i]
                previous = _tz(d[i]) @ _tx(a[i]) @ _rx(alpha[i])
        placements[n] = previous
        return cls(placements, types, offsets=offsets, **kwargs)

    @classmethod
    def from_modified_dh(cls, a, alpha, d, theta_offset=None, joint_types=None, flange=None,
                         **kwargs) -> SerialChain:
        """A chain from modified D-H (Craig): ``A_i = Rx(α_{i-1}) Tx(a_{i-1}) Rz(θ_i) Tz(d_i)``.

        ``a[i]``, ``alpha[i]`` are Craig's ``a_{i-1}``, ``α_{i-1}`` (the
        twist and length before joint ``i``); a revolute joint moves
        ``θ_i = q_i + theta_offset_i``, a prismatic one ``d_i = q_i + d[i]``.
        ``flange`` (4, 4): the flange in the last joint's frame (identity).
        """
        a, alpha, d = (np.asarray(v, dtype=float) for v in (a, alpha, d))
        n = a.size
        theta = np.zeros(n) if theta_offset is None else np.asarray(theta_offset, dtype=float)
        types = (REVOLUTE,) * n if joint_types is None else tuple(joint_types)
        placements = np.empty((n + 1, 4, 4))
        offsets = np.empty(n)
        for i in range(n):
            head = _rx(alpha[i]) @ _tx(a[i])
            if types[i] == PRISMATIC:
                placements[i] = head @ _rz(theta[i])
                offsets[i] = d[i]
            else:
                placements[i] = head @ _tz(d[i])  # Rz(θ) and Tz(d) commute
                offsets[i] = theta[i]
        placements[n] = np.eye(4) if flange is None else flange
        return cls(placements, types, offsets=offsets, **kwargs)

    def _replace(self, **changes) -> SerialChain:
        fields = {"placements": self.placements, "joint_types": self.joint_types, "axes": self.axes,
                  "offsets": self.offsets, "lower": self.lower, "upper": self.upper, "joint_names": self.joint_names,
                  "name": self.name, "base": self.base_pose, "tool": self.tool_pose, "tool_point": self.tool_point,
                  "markers": self.markers, "flange_name": self.flange_name}
        fields.update(changes)
        return SerialChain(**fields)

    def renamed(self, name: str) -> SerialChain:
        """The same chain under another name."""
        return self._replace(name=name)

    def with_frames(self, base=None, tool=None, tool_point=False) -> SerialChain:
        """The same chain with a base and a tool frame (``None`` = the identity)."""
        return self._replace(base=base, tool=tool, tool_point=tool_point)

    def with_markers(self, markers) -> SerialChain:
        """The same chain with the named marker points ``{name: (3,)}`` (mm, tool coordinates); ``{}``: none."""
        return self._replace(markers=markers)

    def with_marker_frame(self) -> SerialChain:
        """The same chain with its tool frame set to the frame of its markers (three or more, not on one line).

        The frame's origin is the markers' centroid, its z the normal of their
        best-fitting plane (the smallest principal axis, pointing away from
        the flange), its x towards the first marker's projection onto that
        plane; the markers are re-expressed in it, so every marker position
        is unchanged and :meth:`fk` gives the hand frame the markers define.
        """
        if len(self.marker_names) < 3:
            raise ValueError(f"a tool frame needs three or more markers, the chain has {len(self.marker_names)}")
        world = self.marker_points @ self.tool[:3, :3].T + self.tool[:3, 3]  # flange coordinates
        centre = world.mean(axis=0)
        _, s, Vt = np.linalg.svd(world - centre)
        if s[1] < 1e-6 * max(s[0], 1e-300):
            raise ValueError("the markers lie on one line: they define no frame")
        z = Vt[2] if np.dot(Vt[2], centre) >= 0 else -Vt[2]
        x = world[0] - centre
        x = x - np.dot(x, z) * z
        if np.linalg.norm(x) < 1e-9:
            x = Vt[0] - np.dot(Vt[0], z) * z
        x /= np.linalg.norm(x)
        X = np.eye(4)
        X[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        X[:3, 3] = centre
        local = (world - centre) @ X[:3, :3]
        return self._replace(tool=X, tool_point=False, markers=dict(zip(self.marker_names, local)))

    def with_limits(self, lower, upper) -> SerialChain:
        """The same chain with other joint limits (rad or mm)."""
        return self._replace(lower=lower, upper=upper)

    # -------------------------------------------------------------- basics
    @property
    def n(self) -> int:
        """Number of (moving) joints."""
        return len(self.joint_types)

    @property
    def error_frames(self) -> np.ndarray:
        """``(n + 1, 3, 3)``: the axis frames ``A_i`` the placement errors are expressed in (identity for the flange)."""
        return np.stack([axis_frame(a) for a in self.axes] + [np.eye(3)])

    @property
    def markers(self) -> dict:
        """``{name: (3,) point}`` (mm, tool coordinates), in file order."""
        return {k: self.marker_points[i].copy() for i, k in enumerate(self.marker_names)}

    @property
    def joint_units(self) -> tuple:
        """``"mm"`` for prismatic, ``"rad"`` for revolute joints."""
        return tuple("mm" if p else "rad" for p in self.prismatic)

    @property
    def reach_mm(self) -> float:
        """An upper bound of the end point's (or a marker's) distance from the base origin (mm).

        The sum of the placements' translations, the prismatic joints'
        largest travel (their finite limits, else 1 m) and the tool's and
        largest marker's distance.
        """
        travel = np.where(self.prismatic, np.maximum(np.abs(np.where(np.isfinite(self.lower), self.lower, 1000.0)),
                                                     np.abs(np.where(np.isfinite(self.upper), self.upper, 1000.0))),
                          0.0)
        markers = float(np.linalg.norm(self.marker_points, axis=1).max()) if len(self.marker_names) else 0.0
        return float(np.linalg.norm(self.placements[:, :3, 3], axis=1).sum() + travel.sum()
                     + np.linalg.norm(self.tool[:3, 3]) + markers)

    @property
    def has_frames(self) -> bool:
        """Whether the base or the tool frame differs from the identity."""
        return not (np.array_equal(self.base, np.eye(4)) and np.array_equal(self.tool, np.eye(4)))

    @property
    def n_kinematic(self) -> int:
        """Number of kinematic errors, ``7 n + 6``."""
        return PER_JOINT * self.n + 6

    @property
    def parameter_names(self) -> list:
        """Names of the ``7 n + 6`` kinematic errors (see the module)."""
        names = []
        for joint, prismatic in zip(self.joint_names, self.prismatic):
            names += [f"{joint}.{e}" for e in PLACEMENT_ERRORS]
            names.append(f"{joint}.doffset_mm" if prismatic else f"{joint}.dtheta_rad")
        names += [f"{self.flange_name}.{e}" for e in PLACEMENT_ERRORS]
        return names

    def frame_error_names(self) -> list:
        """Names of the base and tool (or marker) errors that follow the kinematic ones with ``frames``."""
        if self.marker_names:
            return list(BASE_NAMES) + [f"dmarker_{m}_{a}_mm" for m in self.marker_names for a in "xyz"]
        return list(FRAME_NAMES)

    def error_names(self, frames=False) -> list:
        """Names of the error vector, in layout order."""
        return self.parameter_names + (self.frame_error_names() if frames else [])

    def error_is_length(self, frames=False) -> np.ndarray:
        """Bool per error entry: a length (mm), not an angle (rad)."""
        return np.array([name.endswith("_mm") for name in self.error_names(frames)])

    def offset_index(self) -> np.ndarray:
        """Indices of the joint-offset errors in the error vector."""
        return PER_JOINT * np.arange(self.n) + 6

    def within_limits(self, q) -> np.ndarray:
        """``(...)`` bool: every joint value of ``q`` ``(..., n)`` within its limits."""
        q = np.asarray(q, dtype=float)
        return np.all((q >= self.lower) & (q <= self.upper), axis=-1)

    def __repr__(self):
        kinds = "".join("P" if p else "R" for p in self.prismatic)
        return f"SerialChain(name={self.name!r}, n={self.n}, joints={kinds})"

    def __eq__(self, other):
        if not isinstance(other, SerialChain):
            return NotImplemented
        return (self.name == other.name and self.joint_types == other.joint_types
                and self.joint_names == other.joint_names and self.tool_point == other.tool_point
                and self.marker_names == other.marker_names and self.flange_name == other.flange_name
                and all(np.array_equal(getattr(self, k), getattr(other, k))
                        for k in ("placements", "axes", "offsets", "lower", "upper", "base_pose", "tool_pose",
                                  "marker_points")))

    __hash__ = None

    # ---------------------------------------------------------- kinematics
    def z_axis_placements(self):
        """The chain in the z-axis form of :mod:`invcal.model.kinematics`: rotations ``(n + 1, 3, 3)``, translations ``(n + 1, 3)``.

        ``P_i = A_{i-1}^T M_i A_i`` with the axis frames ``A_i``
        (:attr:`error_frames`; ``A_{-1} = A_n = I``), so that joint ``i``
        moves about or along z; the frame after ``P_i`` is joint ``i``'s axis
        frame, in which its placement errors act.
        """
        A = self.error_frames
        R = np.empty((self.n + 1, 3, 3))
        t = np.empty((self.n + 1, 3))
        previous = np.eye(3)
        for i in range(self.n + 1):
            R[i] = previous.T @ self.placements[i, :3, :3] @ A[i]
            t[i] = previous.T @ self.placements[i, :3, 3]
            previous = A[i]
        return R, t

    def _joints(self, q):
        q = np.asarray(q, dtype=float)
        if q.ndim == 0 or q.shape[-1] != self.n:
            raise ValueError(f"joint values must have shape (..., {self.n}), got {q.shape}")
        batch = q.shape[:-1]
        return np.ascontiguousarray(q.reshape(-1, self.n).T), batch

    def _evaluate(self, q, shapes, fill, keep=False, marker=None):
        """Outputs ``(..., *shape)`` filled chunk by chunk; ``fill(sweep, points, part, *out_chunks)``.

        ``points`` ``(3, N_chunk)``: the end point, or each row's marker
        (``marker`` broadcast with ``q[..., 0]``).
        """
        Q, batch = self._joints(q)
        N = Q.shape[1]
        if marker is not None:
            marker = np.broadcast_to(np.asarray(marker, dtype=int), batch).reshape(-1)
            if marker.size and (marker.min() < 0 or marker.max() >= len(self.marker_names)):
                raise ValueError(f"marker indices must be in [0, {len(self.marker_names)})")
        R, t = self.z_axis_placements()
        outs = [np.empty((N,) + tuple(shape)) for shape in shapes]
        for part in kinematics.chunks(N):
            sw = kinematics.chain_sweep(Q[:, part], R, t, self.prismatic, self.offsets, self.base, self.tool, keep)
            if marker is None:
                points = sw.p
            else:
                m = self.marker_points[marker[part]].T  # (3, N_chunk), tool coordinates
                points = sw.p + sw.x * m[0] + sw.y * m[1] + sw.z * m[2]
            fill(sw, np.broadcast_to(points, (3, part.stop - part.start)), part, *(o[part] for o in outs))
        return [o.reshape(batch + tuple(shape)) for o, shape in zip(outs, shapes)]

    def fk(self, q) -> np.ndarray:
        """End-frame poses ``(..., 4, 4)`` (mm, world) for joint values ``(..., n)`` (rad or mm)."""
        return self._evaluate(q, [(4, 4)], lambda sw, pts, part, T: kinematics.poses(sw, T))[0]

    def marker_positions(self, q, marker) -> np.ndarray:
        """``(..., 3)`` world positions (mm) of marker ``marker`` (indices, broadcast with ``q[..., 0]``)."""
        def fill(sw, pts, part, P):
            P[...] = pts.T
        return self._evaluate(q, [(3,)], fill, marker=marker)[0]

    def jacobian(self, q, marker=None) -> np.ndarray:
        """Geometric Jacobian ``(..., 6, n)`` of the end point (or marker), world coordinates.

        Rows ``(v_x, v_y, v_z, ω_x, ω_y, ω_z)``; a revolute column in mm/rad
        and rad/rad, a prismatic one in mm/mm and 0.
        """
        def fill(sw, pts, part, J):
            kinematics.geometric_jacobian(sw, J, self.prismatic, pts)
        return self._evaluate(q, [(6, self.n)], fill, keep=True, marker=marker)[0]

    def fk_jacobian(self, q):
        """:meth:`fk` and :meth:`jacobian` from one pass along the chain."""
        def fill(sw, pts, part, T, J):
            kinematics.poses(sw, T)
            kinematics.geometric_jacobian(sw, J, self.prismatic)
        return self._evaluate(q, [(4, 4), (6, self.n)], fill, keep=True)

    def frames(self, q) -> np.ndarray:
        """``(..., n + 1, 4, 4)``: each joint's axis frame before its motion (z the axis), then the flange (no tool)."""
        def fill(sw, pts, part, out):
            for i, frame in enumerate(sw.joints + [sw.flange]):
                kinematics.poses(kinematics.ChainSweep(*frame, []), out[:, i])
        return self._evaluate(q, [(self.n + 1, 4, 4)], fill, keep=True)[0]

    def identification_jacobian(self, q, frames=False, marker=None) -> np.ndarray:
        """Derivative ``(..., 6, p)`` of the end-frame pose (or marker point) with respect to the errors.

        Columns in the layout of the module (``p = 7 n + 6``, with ``frames``
        plus the base's 6 and the tool's 6 or 3 per marker). To first order
        ``pose_error(with_errors(δ).fk(q), fk(q)) = G @ δ``; with ``marker``
        the position rows are those of the marker's point.
        """
        m = self.n_kinematic
        p = len(self.error_names(frames))
        markers = bool(self.marker_names)
        if frames and markers and marker is None:
            raise ValueError("a chain with markers needs the marker of each row for the frame errors")
        index = None if marker is None else np.broadcast_to(np.asarray(marker, dtype=int), np.shape(q)[:-1]).ravel()

        def fill(sw, pts, part, G):
            kinematics.placement_jacobian(sw, G[..., :m], self.prismatic, pts)
            if not frames:
                return
            if markers:
                base = np.empty(G.shape[:2] + (12,))
                kinematics.frame_jacobian(kinematics.ChainSweep(sw.x, sw.y, sw.z, pts, []), base, self.base)
                G[..., m : m + 6] = base[..., :6]
                G[..., m + 6 :] = 0.0
                rows = np.arange(G.shape[0])
                k = index[part]
                for j in range(3):
                    G[rows, :, m + 6 + 3 * k + j] = base[:, :, 6 + j]
            else:
                kinematics.frame_jacobian(sw, G[..., m:], self.base)

        return self._evaluate(q, [(6, p)], fill, keep=True, marker=marker)[0]

    def error_chart(self, delta, frames=False) -> np.ndarray:
        """``(p, p)`` ``C`` with ``with_errors(δ + dδ) = with_errors(δ).with_errors(C dδ)`` to first order.

        The offsets and markers add (identity blocks); every placement, the
        base and the tool compose with their perturbation (``M A P(δ) P(ε) Aᵀ``),
        their six-blocks are :func:`~invcal.model.robot.perturbation_chart`. So
        ``identification_jacobian`` of the chain with errors ``δ``, times ``C``,
        is the derivative with respect to ``δ`` itself.

        Parameters
        ----------
        delta : array_like, shape (p,)
            Errors in the layout of ``error_names(frames)`` (mm, rad).
        """
        starts = [PER_JOINT * i for i in range(self.n + 1)]
        if frames:
            starts += [self.n_kinematic] if self.marker_names else [self.n_kinematic, self.n_kinematic + 6]
        return blocks_chart(delta, len(self.error_names(frames)), starts)

    # ---------------------------------------------------------- derivations
    def split_errors(self, delta, frames=None):
        """``(kinematic (7 n + 6,), frame (12,) or (6 + 3 K,) or None)`` of an error vector."""
        delta = np.asarray(delta, dtype=float).ravel()
        m, f = self.n_kinematic, len(self.frame_error_names())
        if delta.size not in (m, m + f):
            raise ValueError(f"errors of {self!r} must have {m} or {m + f} entries, got {delta.size}")
        if not np.all(np.isfinite(delta)):
            raise ValueError("errors must be finite")
        return delta[:m], (delta[m:] if delta.size == m + f else None)

    def with_errors(self, delta) -> SerialChain:
        """A new chain with errors ``delta`` (layout of the module) folded into its placements, offsets and frames."""
        kin, frame = self.split_errors(delta)
        placements = self.placements.copy()
        for i in range(self.n + 1):
            e = kin[PER_JOINT * i : PER_JOINT * i + 6]
            if np.any(e):
                A = np.eye(4)
                A[:3, :3] = self.error_frames[i]
                placements[i] = placements[i] @ A @ perturbation(e) @ A.T
        offsets = self.offsets + kin[self.offset_index()]
        changes = {"placements": placements, "offsets": offsets}
        if frame is not None:
            if np.any(frame[:6]):
                changes["base"] = self.base @ perturbation(frame[:6])
            if self.marker_names:
                changes["markers"] = dict(zip(self.marker_names, self.marker_points + frame[6:].reshape(-1, 3)))
            elif np.any(frame[6:]):
                changes["tool"] = self.tool @ perturbation(frame[6:])
        return self._replace(**changes)

    def casadi_fk(self, frames=False):
        """CasADi ``Function`` ``fk(q, dk) -> (T, P)``: the end frame (4 x 4) and the markers (3 x K, or 3 x 1).

        ``dk`` the errors of the module's layout (``7 n + 6``, with ``frames``
        plus the frame block); ``P``'s columns are the marker points (the
        end point when the chain has no markers), mm. Built once and cached.
        """
        if frames not in self._casadi:
            from .symbolic import chain_function

            self._casadi[frames] = chain_function(self, frames=frames)
        return self._casadi[frames]

    # -------------------------------------------------------------- files
    @classmethod
    def load(cls, path, base_link=None, tip_link=None):
        """Read a robot file (TOML, either form) or a URDF; see :func:`invcal.model.robotfile.load_robot`."""
        from .robotfile import load_robot

        return load_robot(path, base_link=base_link, tip_link=tip_link)

    def save(self, path) -> None:
        """Write a robot file (TOML, placement form), atomically."""
        from .robotfile import save_robot

        save_robot(self, Path(path))


def _rz(theta):
    c, s = np.cos(theta), np.sin(theta)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def _rx(alpha):
    c, s = np.cos(alpha), np.sin(alpha)
    T = np.eye(4)
    T[1:3, 1:3] = [[c, -s], [s, c]]
    return T


def _tx(a):
    T = np.eye(4)
    T[0, 3] = a
    return T


def _tz(d):
    T = np.eye(4)
    T[2, 3] = d
    return T


def placement_from_xyz_rpy(xyz, rpy) -> np.ndarray:
    """``(4, 4)`` transform of a translation ``xyz`` (mm) and URDF roll-pitch-yaw ``rpy`` (rad, ``Rz Ry Rx``)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    T = np.eye(4)
    T[:3, :3] = np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                          [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                          [-sp, cp * sr, cp * cr]])
    T[:3, 3] = np.asarray(xyz, dtype=float)
    return T
