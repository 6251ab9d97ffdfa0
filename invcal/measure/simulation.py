"""A simulated true robot and measuring set-up, honest about what D-H cannot model.

The true robot is the nominal one plus

1. **geometric errors** (D-H parameter errors; Table 2 of the paper by default),
2. **gravity compliance**: joints 2 and 3 deflect by ``τ_j / k_j``, the
   gravity torque of the links they carry over the joint stiffness,
3. **transmission error**: a periodic joint error ``A_j sin(N_j q_j + φ_j)``
   from the gear train (``N_j`` cycles per joint revolution),
4. **repeatability**: independent Gaussian joint noise at every move,

and the instrument adds its noise: a CMM measuring full poses of a cube on
the flange (the paper's set-up; Gaussian position and rotation-vector
noise), or a laser tracker measuring the position of a reflector on the
tool (:func:`tracker_setup`: an arbitrary rigid transform between tracker
and base, the reflector 50-150 mm off the flange, noise of 10 µm + 6 µm per
metre of range), optionally after a rigid drift of its frame (a set-up that
moved between calibration and evaluation). Items 2 and 3 are functions of the configuration that no D-H
parameter set reproduces; identification absorbs their smooth part over a
local area and leaves the rest, which is what makes identification alone
insufficient.

Every magnitude lives in :class:`SimulationConfig`, its unit in its name.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from ..model.gravity import (
    GRAVITY_DIRECTION,
    GRAVITY_MPS2,
    PUMA560_BODIES,
    LumpedBodies,
    gravity_torque,
)
from ..model.puma560 import TABLE2_ERRORS, puma560
from ..model.robot import DHRobot
from ..model.rotations import matrix_from_rotvec
from .measurements import Measurements


def _tuple(values):
    return tuple(map(float, values))


@dataclass(frozen=True)
class SimulationConfig:
    """Magnitudes of the simulated Puma 560 and its CMM (defaults documented per field).

    Defaults come from physics where it fixes them and from the paper where
    it does not: the paper's protocol run on this simulation must give
    "before" errors near Table 3 and an identification residual near its
    0.50 mm. See ``results/REPORT.md`` and ``studies/table2.py`` for what
    they give.
    """

    #: D-H errors of the true robot, ``(n, 4)`` in the layout of
    #: :mod:`invcal.model.parameters` (mm, rad). Default: Table 2.
    geometric_errors: tuple = tuple(map(_tuple, TABLE2_ERRORS))
    #: Gravitational acceleration (m/s²), acting along ``-z0``.
    gravity_mps2: float = GRAVITY_MPS2
    #: Lumped bodies: mass (kg), the 1-based link whose frame carries it, and
    #: its centre of mass in that frame (mm). Default: the Puma 560's
    #: (:data:`invcal.model.gravity.PUMA560_BODIES`, from Armstrong, Khatib &
    #: Burdick 1986: upper arm 17.4 kg with its centre 68 mm from the shoulder
    #: axis, forearm 4.8 kg 70 mm beyond the elbow, wrist links 1.25 kg at the
    #: wrist centre; plus a 2 kg steel measuring cube 50 mm beyond the flange).
    body_masses_kg: tuple = PUMA560_BODIES.masses_kg
    body_links: tuple = PUMA560_BODIES.links
    body_com_mm: tuple = PUMA560_BODIES.com_mm
    #: Joint stiffness (N m / rad); ``inf`` = rigid. Joints 2 and 3 carry the
    #: arm against gravity (up to about 50 N m on joint 2 in the calibration
    #: area); 20 and 15 kN m/rad are those of a gear-train joint of this size
    #: (the Puma drives joints 2 and 3 through long shafts and spur gears).
    #: The sag is then up to ~2.5 mrad, ~2 mm at the flange, mostly absorbed
    #: by identification.
    joint_stiffness_Nm_per_rad: tuple = (np.inf, 2.0e4, 1.5e4, np.inf, np.inf, np.inf)
    #: Transmission error amplitude (rad), cycles per joint revolution and
    #: phase (rad) per joint: the once-per-revolution error of an output gear
    #: mounted 3.4 arcmin out of true (eccentricity), the dominant component
    #: of a joint's transmission error. D-H parameters absorb only its value
    #: at one angle, not its slope and curvature across the area.
    transmission_amplitude_rad: tuple = (1.0e-3, 1.0e-3, 1.0e-3, 1.0e-3, 1.0e-3, 1.0e-3)
    transmission_cycles_per_rev: tuple = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    transmission_phase_rad: tuple = (0.3, 1.1, 2.0, 0.7, 2.9, 1.6)
    #: Misalignment of the measured frame (the CMM's cube) on the flange, a
    #: rotation vector in flange coordinates (rad): the instrument sees
    #: ``T @ Rot(tool_rotvec_rad)``. The paper identified neither base nor
    #: tool; a rotation about the flange y axis is one no D-H parameter of
    #: the last link can absorb.
    #: Default 1.44° (0.015, 0.020, 0 rad): with it the "before" orientation
    #: error comes near the paper's 2.58° and ~0.9° remain after a D-H-only
    #: identification (the paper: 1.10°).
    tool_rotvec_rad: tuple = (0.015, 0.020, 0.0)
    #: Position of the measured point or frame in flange coordinates (mm):
    #: the reflector of a tracker set-up; zero for the paper's cube, whose
    #: frame is taken at the flange.
    tool_position_mm: tuple = (0.0, 0.0, 0.0)
    #: Repeatability: standard deviation of the joint noise at every move
    #: (rad); 5 µrad gives about 5 µm at the flange. This is finer than the
    #: Puma's ±0.1 mm specification: the paper's simulated optimisation
    #: reaches 0.002 mm, which only a quiet simulation can resolve; the
    #: Table 4 study uses the specification instead.
    repeatability_sigma_rad: float = 5.0e-6
    #: CMM noise: standard deviation per axis of position (mm) and of the
    #: rotation vector (rad): a precision CMM probing a cube (2 µm on points
    #: 100 mm apart gives 2e-5 rad on the faces' directions).
    cmm_position_sigma_mm: float = 0.002
    cmm_orientation_sigma_rad: float = 2.0e-5
    #: The instrument: ``"cmm"`` (full poses of the measured frame) or
    #: ``"tracker"`` (position of the measured point only).
    instrument: str = "cmm"
    #: Laser tracker noise: standard deviation per axis of a position,
    #: ``tracker_sigma_mm + tracker_sigma_mm_per_m * range`` with ``range``
    #: the reflector's distance from the tracker (m). 10 µm + 6 µm/m is a
    #: current tracker's specification (e.g. Leica AT960, MPE 15 µm + 6 µm/m).
    tracker_sigma_mm: float = 0.010
    tracker_sigma_mm_per_m: float = 0.006
    #: The robot base frame in instrument coordinates, as a translation (mm)
    #: and rotation vector (rad): the instrument reports ``B @ T``. For the
    #: paper's CMM, registered to the base, it is the registration error: the
    #: paper identified no base transform; D-H link 1 absorbs the part along
    #: and about z0, the rest (here 2.5 mm sideways) is what leaves a
    #: D-H-only identification near the paper's 0.50 mm. For a tracker it is
    #: wherever the tracker stands (:func:`tracker_setup`).
    base_position_mm: tuple = (2.0, -1.5, 0.5)
    base_rotvec_rad: tuple = (8.0e-4, -6.0e-4, 3.0e-4)
    #: Drift of the measuring frame after calibration (same form, applied on
    #: top: ``D @ B @ T``). Zero at calibration time; the Table 4 study sets it.
    drift_position_mm: tuple = (0.0, 0.0, 0.0)
    drift_rotvec_rad: tuple = (0.0, 0.0, 0.0)

    def to_dict(self) -> dict:
        """JSON-ready dict, infinities as the string ``"inf"``."""
        def clean(v):
            if isinstance(v, tuple):
                return [clean(x) for x in v]
            if isinstance(v, float) and np.isinf(v):
                return "inf" if v > 0 else "-inf"
            return v

        return {k: clean(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> "SimulationConfig":
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown simulation setting {unknown[0]!r}")

        def back(v):
            if isinstance(v, list):
                return tuple(back(x) for x in v)
            if v in ("inf", "-inf"):
                return float(v)
            return v

        return cls(**{k: back(v) for k, v in data.items()})

    def replace(self, **changes) -> "SimulationConfig":
        """A copy with some settings changed."""
        data = asdict(self)
        data.update(changes)
        return SimulationConfig(**data)

    def geometric_only(self) -> "SimulationConfig":
        """The same robot with no compliance, no transmission error and no noise.

        The CMM's registration error and cube misalignment go too; a
        tracker's set-up (where it stands, where the reflector sits) stays:
        it is the geometry of the measurement, not an error.
        """
        n = len(self.geometric_errors)
        frames = {} if self.instrument == "tracker" else {
            "tool_rotvec_rad": (0.0, 0.0, 0.0), "tool_position_mm": (0.0, 0.0, 0.0),
            "base_position_mm": (0.0, 0.0, 0.0), "base_rotvec_rad": (0.0, 0.0, 0.0)}
        return self.replace(
            joint_stiffness_Nm_per_rad=(np.inf,) * n,
            transmission_amplitude_rad=(0.0,) * n,
            repeatability_sigma_rad=0.0,
            cmm_position_sigma_mm=0.0,
            cmm_orientation_sigma_rad=0.0,
            tracker_sigma_mm=0.0,
            tracker_sigma_mm_per_m=0.0,
            **frames,
        )


class SimulatedRobot:
    """The true robot and its instrument.

    Parameters
    ----------
    config : SimulationConfig
    nominal : DHRobot, optional
        The controller's model (default :func:`invcal.puma560`); the true
        geometry is ``nominal.with_errors(config.geometric_errors)``.
    """

    def __init__(self, config: SimulationConfig | None = None, nominal: DHRobot | None = None):
        self.config = config or SimulationConfig()
        self.nominal = nominal or puma560()
        n = self.nominal.n
        c = self.config
        for name in ("joint_stiffness_Nm_per_rad", "transmission_amplitude_rad",
                     "transmission_cycles_per_rev", "transmission_phase_rad"):
            if len(getattr(c, name)) != n:
                raise ValueError(f"{name} needs {n} values, one per joint")
        self.geometric = self.nominal.with_errors(np.array(c.geometric_errors)).renamed(
            f"{self.nominal.name}_true_geometric"
        )
        self._stiffness = np.array(c.joint_stiffness_Nm_per_rad, dtype=float)
        links = np.array(c.body_links, dtype=int)
        com = np.array(c.body_com_mm, dtype=float).reshape(-1, 3)
        if not (len(c.body_masses_kg) == len(links) == len(com)):
            raise ValueError("body_masses_kg, body_links and body_com_mm need one entry per body")
        if np.any((links < 1) | (links > n)):
            raise ValueError(f"body_links must be between 1 and {n}")
        #: The lumped bodies whose gravity torque bends joints of finite stiffness.
        self.bodies = LumpedBodies(c.body_masses_kg, c.body_links, com)

    # ---------------------------------------------------------- joint effects
    def gravity_torque(self, q) -> np.ndarray:
        """Gravity torque on each joint (N m), ``(..., n)``, about ``+z_{j-1}``, of the true geometry.

        :func:`invcal.model.gravity.gravity_torque` of :attr:`geometric` and
        the configured bodies, gravity ``gravity_mps2`` along ``-z0``.
        """
        return gravity_torque(self.geometric, q, self.bodies, self.config.gravity_mps2, GRAVITY_DIRECTION)

    def joint_deviation(self, q) -> np.ndarray:
        """Actual minus commanded joint values (rad), noise-free, ``(..., n)``."""
        q = np.asarray(q, dtype=float)
        c = self.config
        dq = np.array(c.transmission_amplitude_rad) * np.sin(
            np.array(c.transmission_cycles_per_rev) * q + np.array(c.transmission_phase_rad)
        )
        compliant = np.isfinite(self._stiffness)
        if compliant.any():
            tau = self.gravity_torque(q)
            dq = dq + np.where(compliant, tau / np.where(compliant, self._stiffness, 1.0), 0.0)
        return dq

    # ---------------------------------------------------------------- poses
    def actual_pose(self, q, rng: np.random.Generator | None = None) -> np.ndarray:
        """Flange pose ``(..., 4, 4)`` the true robot reaches at commanded ``q``.

        Without ``rng`` the deterministic pose (the mean over repeated moves);
        with it, one move including the repeatability noise.
        """
        q = np.asarray(q, dtype=float)
        q_act = q + self.joint_deviation(q)
        if rng is not None and self.config.repeatability_sigma_rad > 0:
            q_act = q_act + rng.normal(0.0, self.config.repeatability_sigma_rad, q.shape)
        return self.geometric.fk(q_act)

    def instrument_frame(self) -> np.ndarray:
        """``D @ B`` (4, 4): drift and registration error of the measuring frame."""
        def rigid(p, r):
            X = np.eye(4)
            X[:3, :3] = matrix_from_rotvec(np.array(r, dtype=float))
            X[:3, 3] = p
            return X

        c = self.config
        return rigid(c.drift_position_mm, c.drift_rotvec_rad) @ rigid(c.base_position_mm, c.base_rotvec_rad)

    def tool(self) -> np.ndarray:
        """The measured frame (or point) on the flange ``(4, 4)``, flange coordinates (mm)."""
        X = np.eye(4)
        X[:3, :3] = matrix_from_rotvec(np.array(self.config.tool_rotvec_rad))
        X[:3, 3] = self.config.tool_position_mm
        return X

    @property
    def orientation(self) -> bool:
        """Whether the instrument measures orientation (a CMM does, a tracker does not)."""
        return self.config.instrument != "tracker"

    def measured_frame(self, q, rng: np.random.Generator | None = None) -> np.ndarray:
        """The frame the instrument sees, noise-free: ``D @ B @ T_actual @ X`` ``(..., 4, 4)``."""
        return self.instrument_frame() @ self.actual_pose(q, rng) @ self.tool()

    def measure(self, q, rng: np.random.Generator) -> np.ndarray:
        """One move to commanded ``q`` and one reading of the instrument: ``(..., 4, 4)``.

        A tracker's reading has a NaN rotation block (not measured).
        """
        T = self.measured_frame(q, rng)
        c = self.config
        shape = T.shape[:-2]
        if c.instrument == "tracker":
            p = T[..., :3, 3]
            sigma = c.tracker_sigma_mm + c.tracker_sigma_mm_per_m * np.linalg.norm(p, axis=-1) / 1000.0
            if np.any(sigma > 0):
                T[..., :3, 3] = p + rng.normal(0.0, 1.0, shape + (3,)) * sigma[..., None]
            T[..., :3, :3] = np.nan
            return T
        if c.instrument != "cmm":
            raise ValueError(f"instrument must be 'cmm' or 'tracker', got {c.instrument!r}")
        if c.cmm_position_sigma_mm > 0:
            T[..., :3, 3] += rng.normal(0.0, c.cmm_position_sigma_mm, shape + (3,))
        if c.cmm_orientation_sigma_rad > 0:
            noise = matrix_from_rotvec(rng.normal(0.0, c.cmm_orientation_sigma_rad, shape + (3,)))
            T[..., :3, :3] = noise @ T[..., :3, :3]
        return T

    def measurements(self, q, rng: np.random.Generator, point_id=None, source="simulation") -> Measurements:
        """:class:`~invcal.measure.measurements.Measurements` of one move to each row of ``q`` ``(M, n)``."""
        q = np.asarray(q, dtype=float)
        ids = tuple(point_id) if point_id is not None else tuple(str(k) for k in range(q.shape[0]))
        return Measurements(q, self.measure(q, rng), ids, source, self.orientation)


def random_rotvec(rng: np.random.Generator) -> np.ndarray:
    """A rotation vector (rad) of a rotation drawn uniformly over SO(3) (a normalised Gaussian quaternion)."""
    from ..model.rotations import rotvec_from_quaternion

    quat = rng.normal(size=4)
    return rotvec_from_quaternion(quat / np.linalg.norm(quat))


def tracker_setup(rng: np.random.Generator, config: SimulationConfig | None = None,
                  distance_mm=(2000.0, 4000.0), reflector_mm=(50.0, 150.0)) -> SimulationConfig:
    """A laser-tracker measuring set-up drawn at random, on top of ``config``'s robot.

    The tracker stands anywhere: the robot base frame in tracker
    coordinates has a rotation drawn uniformly over SO(3) and its origin at
    a random direction, ``distance_mm`` (uniform) from the tracker. The
    reflector sits ``reflector_mm`` (uniform) from the flange origin in a
    random direction of the half-space in front of the flange (``z > 0``).
    The CMM's registration error and cube misalignment are replaced by this
    set-up; the robot's own errors are ``config``'s.
    """
    config = config or SimulationConfig()
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    base_position = direction * rng.uniform(*distance_mm)
    reflector = rng.normal(size=3)
    reflector[2] = abs(reflector[2])
    reflector *= rng.uniform(*reflector_mm) / np.linalg.norm(reflector)
    return config.replace(instrument="tracker", base_position_mm=tuple(map(float, base_position)),
                          base_rotvec_rad=tuple(map(float, random_rotvec(rng))),
                          tool_position_mm=tuple(map(float, reflector)), tool_rotvec_rad=(0.0, 0.0, 0.0))
