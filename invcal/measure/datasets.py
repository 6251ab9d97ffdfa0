"""The paper's data set, simulated: desired poses, commanded joints, measurements, subsets."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .area import CalibrationArea, Subsets, paper_subsets
from .measurements import Measurements
from .simulation import SimulatedRobot, SimulationConfig


@dataclass(frozen=True)
class Dataset:
    """Simulated calibration data.

    Attributes
    ----------
    desired : ndarray, shape (N, 4, 4)
        Desired flange poses (mm) of the valid points.
    q_nominal : ndarray, shape (N, 6)
        The controller's joint values for them (nominal IK, rad).
    measurements : Measurements
        One move and one CMM reading at each ``q_nominal``.
    subsets : Subsets
        Identification, training and test indices into the N points.
    dropped : int
        Requested points with no valid nominal solution.
    robot : SimulatedRobot
    area : CalibrationArea
    seed : int
    """

    desired: np.ndarray
    q_nominal: np.ndarray
    measurements: Measurements
    subsets: Subsets
    dropped: int
    robot: SimulatedRobot
    area: CalibrationArea
    seed: int


def parse_points(points: str):
    """``"grid"`` -> ``("grid", None)``; ``"random:N"`` -> ``("random", N)``."""
    if points == "grid":
        return "grid", None
    if points.startswith("random:"):
        try:
            count = int(points.split(":", 1)[1])
        except ValueError:
            count = 0
        if count > 0:
            return "random", count
    raise ValueError(f"--points must be 'grid' or 'random:N' with N a positive integer, got {points!r}")


def simulate_dataset(seed: int = 0, config: SimulationConfig | None = None,
                     area: CalibrationArea | None = None, points: str = "grid") -> Dataset:
    """Simulate the paper's measurement campaign.

    The seed makes a ``numpy.random.Generator``, split (``spawn``) into
    independent streams for the random points, the measurement noise and the
    subsets, so each is reproducible on its own.
    """
    area = area or CalibrationArea()
    robot = SimulatedRobot(config or SimulationConfig())
    kind, count = parse_points(points)
    rng_points, rng_noise, rng_subsets = np.random.default_rng(seed).spawn(3)
    if kind == "grid":
        T = area.poses_from_offsets(area.grid_offsets())
        q, valid = area.commanded_joints(T)
        dropped = int((~valid).sum())
        T, q = T[valid], q[valid]
        labels = [f"g{k + 1:03d}" for k in np.flatnonzero(valid)]
    else:
        Ts, qs, drawn = [], [], 0
        while sum(len(t) for t in Ts) < count and drawn < 100 * count:
            T = area.poses_from_offsets(area.random_offsets(rng_points, count))
            drawn += count
            q, valid = area.commanded_joints(T)
            Ts.append(T[valid])
            qs.append(q[valid])
        T, q = np.concatenate(Ts)[:count], np.concatenate(qs)[:count]
        if len(T) < count:
            raise ValueError(f"only {len(T)} of {count} random poses are reachable in this area")
        dropped = drawn - count
        labels = [f"r{k + 1:04d}" for k in range(count)]
    meas = robot.measurements(q, rng_noise, point_id=labels, source=f"simulation seed {seed}")
    subsets = paper_subsets(rng_subsets, len(T))
    return Dataset(T, q, meas, subsets, dropped, robot, area, seed)


def workspace_dataset(seed: int = 0, config: SimulationConfig | None = None, count: int = 288,
                      min_q5_deg: float = 10.0) -> Dataset:
    """A data set spread over the whole reachable workspace of the Puma 560.

    Joint values drawn uniformly within the joint limits, kept where the arm
    is RIGHT-ABOVE (the calibration area's configuration) and joint 5 at least
    ``min_q5_deg`` from the wrist singularity; the desired poses are their
    nominal flange poses, so the controller's joint values are exact.
    """
    from ..model.puma560 import puma560, puma560_configuration

    robot = SimulatedRobot(config or SimulationConfig())
    nominal = puma560()
    rng_points, rng_noise, rng_subsets = np.random.default_rng(seed).spawn(3)
    kept = []
    while sum(len(k) for k in kept) < count:
        q = rng_points.uniform(nominal.lower, nominal.upper, (4 * count, nominal.n))
        ok = np.char.startswith(puma560_configuration(q).astype(str), "RIGHT-ABOVE-")
        ok &= np.abs(np.degrees(q[:, 4])) >= min_q5_deg
        kept.append(q[ok])
    q = np.concatenate(kept)[:count]
    labels = [f"w{k + 1:04d}" for k in range(count)]
    meas = robot.measurements(q, rng_noise, point_id=labels, source=f"simulation seed {seed}, whole workspace")
    return Dataset(nominal.fk(q), q, meas, paper_subsets(rng_subsets, count), 0, robot, CalibrationArea(), seed)
