"""A simulated real robot for any serial chain, measured by motion capture (several markers on the hand).

The true robot is the nominal :class:`~invcal.model.chain.SerialChain` plus

1. **geometric errors**: every kinematic error of the chain's layout (the
   ``7 n + 6`` placement errors and joint offsets of
   :mod:`invcal.model.chain`), independent Gaussian, ``length_sd_mm`` for
   the lengths and ``angle_sd_deg`` for the angles;
2. **the instrument's frame**: the motion-capture frame in which every
   position is measured, far from the robot's base: a uniformly random
   rotation and an origin ``base_distance_mm`` away in a random direction
   (the chain's base ``B`` is the robot's base link in those coordinates);
3. **markers**: ``n_markers`` points on a square plate of side
   ``marker_plate_mm`` (corners first, then the edge midpoints), the plate
   ``marker_standoff_mm`` from the flange along its z, each point moved by
   Gaussian ``marker_jitter_mm`` per coordinate (how markers are glued on):
   the true points, which the identification is not told;
4. **backlash** on the joints named in ``backlash_joints``: each such joint
   has a half-play ``b`` (deg), drawn once per robot uniformly in
   ``backlash_deg``; at every visit of a pose (one stop of the robot) the
   joint sits at ``q + s b``, the sign ``s`` being the direction it last
   moved in. ``approach="random"``: ``s = ±1`` with equal probability and
   independently per visit and joint (each pose approached from a random
   via-point, so the two sides of the play are visited in no pattern);
   ``approach="sequence"``: ``s`` is the sign of that joint's motion from
   the previous visit in the order given (the first visit, and a joint that
   did not move, keep a random or the previous sign). The markers of one
   stop share that stop's deviation. No model of a chain holds this (its
   mean over visits is zero): it is error that no identification removes;
5. **noise**: isotropic Gaussian ``noise_mm`` per coordinate, independent
   per marker measurement.

Every draw comes from a :class:`numpy.random.Generator` the caller passes
(the robot's draws in a fixed order at construction, the visits' draws at
each :meth:`SimulatedChain.measure`). Every magnitude lives in
:class:`ChainSimulationConfig`, its unit in its name.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from ..model.chain import SerialChain
from ..model.rotations import matrix_from_quaternion
from .measurements import Measurements

APPROACHES = ("random", "sequence")


@dataclass(frozen=True)
class ChainSimulationConfig:
    """Magnitudes of a simulated chain and its motion-capture set-up (units in the names)."""

    #: SD of every length error (placement translations, prismatic offsets), mm.
    length_sd_mm: float = 0.75
    #: SD of every angle error (placement rotations, revolute offsets), deg.
    angle_sd_deg: float = 0.2
    #: Distance of the robot's base link from the motion-capture origin: uniform in this range, mm.
    base_distance_mm: tuple = (1500.0, 3000.0)
    #: Markers on the hand plate, the plate's side and its distance from the flange along the flange's z (mm).
    n_markers: int = 4
    marker_plate_mm: float = 80.0
    marker_standoff_mm: float = 45.0
    #: SD of each true marker point about its place on the plate, per coordinate, mm.
    marker_jitter_mm: float = 2.0
    #: Instrument noise, SD per coordinate, mm.
    noise_mm: float = 0.3
    #: Joints with backlash, by name, and the range their half-play is drawn from (deg).
    backlash_joints: tuple = ("arm_2_joint", "arm_4_joint")
    backlash_deg: tuple = (0.05, 0.1)
    #: How the side of the play is decided at each visit (see the module): "random" or "sequence".
    approach: str = "random"

    def __post_init__(self):
        if self.approach not in APPROACHES:
            raise ValueError(f"approach must be one of {APPROACHES}, got {self.approach!r}")
        if not 1 <= int(self.n_markers) <= 8:
            raise ValueError("n_markers must be 1 to 8 (the plate's corners, then its edge midpoints)")
        lo, hi = self.backlash_deg
        if not 0.0 <= lo <= hi:
            raise ValueError("backlash_deg must be a range (low, high) with 0 <= low <= high")

    def replace(self, **changes) -> ChainSimulationConfig:
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-ready (tuples as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def plate_points(config: ChainSimulationConfig) -> np.ndarray:
    """``(n_markers, 3)`` designed marker places on the hand plate (mm, flange coordinates).

    The plate's corners first, then its edge midpoints.
    """
    h = 0.5 * float(config.marker_plate_mm)
    z = float(config.marker_standoff_mm)
    places = [(h, h), (-h, h), (-h, -h), (h, -h), (h, 0.0), (0.0, h), (-h, 0.0), (0.0, -h)]
    return np.array([(x, y, z) for x, y in places[: int(config.n_markers)]])


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly distributed rotation (3, 3): a normalised 4-D Gaussian as a unit quaternion."""
    quat = rng.standard_normal(4)
    return matrix_from_quaternion(quat / np.linalg.norm(quat))


class SimulatedChain:
    """The true robot of a nominal chain (see the module), drawn from ``rng``.

    Attributes
    ----------
    nominal : SerialChain
        As given (its base, tool and markers are ignored: the truth has its own).
    errors : ndarray, shape (7 n + 6,)
        The true kinematic errors (layout of :mod:`invcal.model.chain`; mm, rad).
    true : SerialChain
        The nominal chain with those errors, the motion-capture base and the true markers.
    backlash_rad : ndarray, shape (n,)
        Half-play per joint (rad; 0 for the joints without backlash).
    marker_names : tuple of str
        ``m1 ... mK``.
    """

    def __init__(self, nominal: SerialChain, rng: np.random.Generator, config: ChainSimulationConfig | None = None):
        config = ChainSimulationConfig() if config is None else config
        self.config = config
        self.nominal = nominal
        is_length = np.array([name.endswith("_mm") for name in nominal.parameter_names])
        sd = np.where(is_length, config.length_sd_mm, np.radians(config.angle_sd_deg))
        self.errors = sd * rng.standard_normal(nominal.n_kinematic)
        base = np.eye(4)
        base[:3, :3] = random_rotation(rng)
        direction = rng.standard_normal(3)
        base[:3, 3] = rng.uniform(*config.base_distance_mm) * direction / np.linalg.norm(direction)
        self.base = base
        points = plate_points(config) + config.marker_jitter_mm * rng.standard_normal((config.n_markers, 3))
        self.marker_names = tuple(f"m{k + 1}" for k in range(config.n_markers))
        unknown = [j for j in config.backlash_joints if j not in nominal.joint_names]
        if unknown:
            raise ValueError(f"backlash joint {unknown[0]!r} is not a joint of {nominal!r} "
                             f"({', '.join(nominal.joint_names)})")
        self.backlash_rad = np.zeros(nominal.n)
        for name in config.backlash_joints:
            j = nominal.joint_names.index(name)
            if nominal.prismatic[j]:
                raise ValueError(f"backlash joint {name!r} is prismatic; backlash is modelled on revolute joints")
            self.backlash_rad[j] = np.radians(rng.uniform(*config.backlash_deg))
        self.true = (nominal.with_markers({}).with_frames(None, None).with_errors(self.errors)
                     .with_frames(base, None, tool_point=True).with_markers(dict(zip(self.marker_names, points))))

    def joint_deviation(self, q, rng: np.random.Generator) -> np.ndarray:
        """``(N, n)`` the backlash deviation (rad) of each joint at ``N`` visits in the order given (see the module)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        N, n = q.shape
        has = self.backlash_rad > 0
        sign = rng.choice((-1.0, 1.0), size=(N, n))  # drawn in both modes: the same stream whatever the mode
        if self.config.approach == "sequence":
            for k in range(1, N):
                step = np.sign(q[k] - q[k - 1])
                sign[k] = np.where(step != 0, step, sign[k - 1])
        return np.where(has, sign * self.backlash_rad, 0.0)

    def marker_positions(self, q, marker=None) -> np.ndarray:
        """Noise-free, backlash-free true marker positions (mm, motion-capture frame) at commanded ``q``.

        ``marker`` an index per row (``(N,)``), or ``None`` for every marker: ``(N, K, 3)``.
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if marker is not None:
            return self.true.marker_positions(q, marker)
        K = len(self.marker_names)
        Q = np.repeat(q, K, axis=0)
        return self.true.marker_positions(Q, np.tile(np.arange(K), q.shape[0])).reshape(q.shape[0], K, 3)

    def measure(self, q, rng: np.random.Generator, prefix="p", markers=None, source="simulation") -> Measurements:
        """Visit the joint vectors ``q`` ``(N, n)`` in order and measure the markers at each stop.

        Long form: one row per (pose, marker), poses in the order given,
        markers in ``markers`` order (default all); ``pose_id`` and
        ``point_id`` ``f"{prefix}{k + 1}"``; positions only (NaN rotation
        blocks). Each call draws new backlash sides and new noise from ``rng``.
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        names = self.marker_names if markers is None else tuple(markers)
        index = np.array([self.marker_names.index(m) for m in names], dtype=int)
        N, K = q.shape[0], index.size
        actual = q + self.joint_deviation(q, rng)
        rows_q = np.repeat(q, K, axis=0)
        rows_marker = np.tile(index, N)
        p = self.true.marker_positions(np.repeat(actual, K, axis=0), rows_marker)
        p = p + self.config.noise_mm * rng.standard_normal(p.shape)
        T = np.zeros((N * K, 4, 4))
        T[:, :3, :3] = np.nan
        T[:, :3, 3] = p
        T[:, 3, 3] = 1.0
        ids = tuple(f"{prefix}{k + 1}" for k in range(N) for _ in range(K))
        return Measurements(rows_q, T, ids, source, orientation=False, marker=tuple(names) * N, pose_id=ids,
                            joint_units=tuple(self.nominal.joint_units))
