"""The calibration area of section 2.1: a grid of desired poses around a centre.

The paper's area is 200 x 400 x 200 mm in position and 45° x 90° x 135° in
orientation (Euler angles), sampled 3, 4, 3, 2, 2, 2 times along the six
dimensions: 288 poses. The paper does not say where it lies; this module
fixes it:

* **Centre**: the flange pose of the nominal Puma 560 at joint values
  ``(25°, -170°, -10°, 90°, -68°, 175°)`` (RIGHT-ABOVE-UP), about
  ``(-386, -129, -400) mm`` in the base frame: in reach of a table in front of
  the robot; over the whole grid joint 5 stays 54° or more from the wrist
  singularity, the wrist centre 280 mm or more from the shoulder-singular
  cylinder and the elbow 47° or more from stretched, and every joint 9° or
  more inside its limits. It was chosen by searching centres for the largest
  such margins.
* **Sampling**: ``k`` samples along a dimension of extent ``E`` sit at the
  centres of ``k`` equal cells, offsets ``((i + 1/2) / k - 1/2) E``: the
  points are "uniformly distributed in the calibration area", the area the
  box they fill. Positions: ``x ∈ {-66.7, 0, 66.7}``,
  ``y ∈ {-150, -50, 50, 150}``, ``z ∈ {-66.7, 0, 66.7}`` mm about the centre,
  along the base axes.
* **Orientations**: intrinsic y-x'-z'' Cardan angles about the centre flange
  frame, ``R = R_centre · Ry(φ1) · Rx(φ2) · Rz(φ3)``, with extents
  ``φ1: 45°``, ``φ2: 90°``, ``φ3: 135°`` (two samples each: ``±11.25°``,
  ``±22.5°``, ``±33.75°``). ``φ3`` turns about the approach axis (joint 6).
* **Commanded joint values** come from the nominal closed-form inverse
  kinematics, keeping continuity with the centre (the solution nearest the
  centre's joint values within the limits, :func:`invcal.puma560_ik_nearest`).
* **Scale**: ``scale`` multiplies every extent (orientation extents capped at
  360°), growing the area from a fraction of the paper's up to the whole
  reachable workspace; poses with no solution in the centre's arm and elbow
  configuration are dropped and counted.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass, field

import numpy as np

from ..model.puma560 import puma560, puma560_configuration, puma560_ik_nearest


def _rot(axis, angle):
    c, s = np.cos(angle), np.sin(angle)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    R = np.zeros(np.shape(angle) + (3, 3))
    k = 3 - i - j
    R[..., k, k] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def orientation_offset(phi) -> np.ndarray:
    """``Ry(φ1) Rx(φ2) Rz(φ3)`` for angles ``phi`` ``(..., 3)`` (rad): ``(..., 3, 3)``."""
    phi = np.asarray(phi, dtype=float)
    return _rot("y", phi[..., 0]) @ _rot("x", phi[..., 1]) @ _rot("z", phi[..., 2])


@dataclass(frozen=True)
class CalibrationArea:
    """A box of desired flange poses around a centre pose (see the module docstring)."""

    centre_q_deg: tuple = (25.0, -170.0, -10.0, 90.0, -68.0, 175.0)
    position_extent_mm: tuple = (200.0, 400.0, 200.0)
    orientation_extent_deg: tuple = (45.0, 90.0, 135.0)
    samples: tuple = (3, 4, 3, 2, 2, 2)
    scale: float = 1.0

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @property
    def centre_q(self) -> np.ndarray:
        """Centre joint values (rad), ``(6,)``."""
        return np.radians(self.centre_q_deg)

    def centre_pose(self) -> np.ndarray:
        """Centre flange pose of the nominal Puma 560, ``(4, 4)`` (mm)."""
        return puma560().fk(self.centre_q)

    def _extents(self):
        pos = np.array(self.position_extent_mm) * self.scale
        ori = np.minimum(np.radians(self.orientation_extent_deg) * self.scale, 2.0 * np.pi)
        return pos, ori

    def poses_from_offsets(self, offsets) -> np.ndarray:
        """Desired poses from offsets ``(..., 6)``: ``(dx, dy, dz)`` mm and ``(φ1, φ2, φ3)`` rad."""
        offsets = np.asarray(offsets, dtype=float)
        Tc = self.centre_pose()
        T = np.zeros(offsets.shape[:-1] + (4, 4))
        T[..., :3, :3] = Tc[:3, :3] @ orientation_offset(offsets[..., 3:])
        T[..., :3, 3] = Tc[:3, 3] + offsets[..., :3]
        T[..., 3, 3] = 1.0
        return T

    def grid_offsets(self) -> np.ndarray:
        """The grid's offsets ``(N, 6)``, N = product of the samples (288), cell centres."""
        pos, ori = self._extents()
        extent = np.concatenate([pos, ori])
        axes = [((np.arange(k) + 0.5) / k - 0.5) * e for e, k in zip(extent, self.samples)]
        return np.array(list(itertools.product(*axes)))

    def random_offsets(self, rng: np.random.Generator, count: int, within: str = "area") -> np.ndarray:
        """``count`` offsets drawn uniformly, ``(count, 6)``.

        ``within="area"``: in the whole box; ``"grid"``: in the box spanned by
        the grid's samples (cell centres), where what was learnt on the grid
        is interpolated rather than extrapolated.
        """
        pos, ori = self._extents()
        half = np.concatenate([pos, ori]) / 2.0
        if within == "grid":
            half = np.abs(self.grid_offsets()).max(axis=0)
        elif within != "area":
            raise ValueError(f"within must be 'area' or 'grid', got {within!r}")
        return rng.uniform(-half, half, (count, 6))

    def commanded_joints(self, T):
        """Nominal IK of desired poses ``(N, 4, 4)``, continuous with the centre.

        Returns
        -------
        q : ndarray, shape (N, 6)
            Joint values (rad); NaN where invalid.
        valid : ndarray of bool, shape (N,)
            A solution exists within the limits in the centre's arm and elbow
            configuration.
        """
        q, valid, config = puma560_ik_nearest(T, self.centre_q)
        centre = str(puma560_configuration(self.centre_q))
        arm_elbow = centre.rsplit("-", 1)[0]
        valid &= np.char.startswith(config.astype(str), arm_elbow + "-")
        q[~valid] = np.nan
        return q, valid


@dataclass(frozen=True)
class Subsets:
    """Indices into a data set's poses: identification, training, test (and, in the studies, validation).

    ``validation`` and the off-grid groups are empty for the paper's subsets
    (:func:`paper_subsets`); :func:`invcal.measure.datasets.study_dataset`
    fills them, every set disjoint from the others.
    """

    identification: np.ndarray
    training: np.ndarray
    test: np.ndarray
    validation: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    #: Poses drawn within the grid's span (not grid poses): validation and test off the grid.
    validation_offgrid: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    test_offgrid: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    def sets(self) -> dict:
        """``{set name: indices}`` of the four sets, the off-grid poses joined to their set."""
        return {"identification": self.identification, "training": self.training,
                "validation": np.concatenate([self.validation, self.validation_offgrid]),
                "test": np.concatenate([self.test, self.test_offgrid])}


def paper_subsets(rng: np.random.Generator, total: int, identification=120, training=144, test=100,
                  test_disjoint=True) -> Subsets:
    """The paper's random subsets of the grid.

    120 poses identify the kinematic errors and 144 train the network, each
    drawn from all poses; the 100 test poses are drawn from the poses not
    used for training (``test_disjoint``; the paper draws them "from the whole
    data set", which lets some test poses be training poses). Below 288 poses
    the identification and training sets keep the paper's fractions (120/288,
    144/288).
    """
    if total < 288:  # a smaller area (grown beyond the reach of some poses): the same fractions
        identification = min(identification, round(total * 120 / 288))
        training = min(training, round(total * 144 / 288))
    ident = np.sort(rng.choice(total, size=min(identification, total), replace=False))
    train = np.sort(rng.choice(total, size=min(training, total), replace=False))
    pool = np.setdiff1d(np.arange(total), train) if test_disjoint else np.arange(total)
    tst = np.sort(rng.choice(pool, size=min(test, pool.size), replace=False))
    return Subsets(ident, train, tst)
