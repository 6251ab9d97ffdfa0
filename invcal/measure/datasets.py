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


def workspace_dataset(seed: int = 0, config: SimulationConfig | None = None, count: int = 408,
                      min_q5_deg: float = 10.0) -> Dataset:
    """A data set spread over the whole reachable workspace of the Puma 560.

    Joint values drawn uniformly within the joint limits, kept where the arm
    is RIGHT-ABOVE (the calibration area's configuration) and joint 5 at least
    ``min_q5_deg`` from the wrist singularity; the desired poses are their
    nominal flange poses, so the controller's joint values are exact.
    The poses are split into disjoint sets: 120 identification, 144
    training, 100 test and the rest (44 of the default 408) validation.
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
    order = rng_subsets.permutation(count)
    sizes = np.cumsum([0, 120, 144, 100])
    if count <= sizes[-1]:
        raise ValueError(f"count {count}: need more than {sizes[-1]} poses for disjoint sets with validation")
    ident, train, test = (np.sort(order[a:b]) for a, b in zip(sizes[:-1], sizes[1:]))
    subsets = Subsets(ident, train, test, validation=np.sort(order[sizes[-1]:]))
    return Dataset(nominal.fk(q), q, meas, subsets, 0, robot, CalibrationArea(), seed)


#: Sizes of the studies' disjoint pose sets (:func:`study_dataset`).
STUDY_SIZES = {"identification": 120, "training": 144, "test": 100, "validation_offgrid": 100, "test_offgrid": 200}


def _poses_within_grid(area, rng, count):
    """``count`` reachable desired poses drawn uniformly within the grid's span, and their nominal joints."""
    Ts, qs, drawn = [], [], 0
    while sum(len(t) for t in Ts) < count:
        if drawn > 100 * count:
            raise ValueError(f"fewer than {count} poses within the grid's span are reachable in this area")
        T = area.poses_from_offsets(area.random_offsets(rng, count, within="grid"))
        drawn += count
        q, valid = area.commanded_joints(T)
        Ts.append(T[valid])
        qs.append(q[valid])
    return np.concatenate(Ts)[:count], np.concatenate(qs)[:count]


def study_dataset(seed: int = 0, config: SimulationConfig | None = None, area: CalibrationArea | None = None,
                  sizes: dict | None = None) -> Dataset:
    """The studies' data set: disjoint identification, training, validation and test poses.

    The paper drew its 120 identification poses and 144 training poses from
    the same 288-pose grid, independently, and its 100 test poses from all
    288, so that a test pose could be an identification or a training pose.
    Here every set is disjoint from the others:

    * **training**: 144 grid poses (the networks learn from grid poses, as in the paper);
    * **test**: 100 of the other 144 grid poses (the paper's Table 3 poses);
    * **validation**: the remaining grid poses (44 of 288) and 100 poses drawn
      uniformly within the grid's span (``validation_offgrid``);
    * **identification**: 120 poses drawn uniformly within the grid's span:
      not grid poses, so that no grid pose is both identified on and tested on;
    * **test off the grid**: 200 more poses drawn within the grid's span (``test_offgrid``).

    When some grid poses are out of reach (a larger area), training and test
    keep their fractions of the grid (144/288, 100/288).

    Every pose is moved to and measured once. The seed makes a
    ``numpy.random.Generator`` spawned into independent streams for the
    drawn poses of each set, the noise and the grid's split.

    Parameters
    ----------
    seed : int
    config : SimulationConfig, optional
        The simulated robot (default :class:`SimulationConfig`).
    area : CalibrationArea, optional
    sizes : dict, optional
        Overrides of :data:`STUDY_SIZES` (tests use smaller ones).

    Returns
    -------
    Dataset
        Points in the order grid (``g001`` ...), identification (``i001`` ...),
        validation off the grid (``v001`` ...), test off the grid (``o001`` ...).
    """
    area = area or CalibrationArea()
    robot = SimulatedRobot(config or SimulationConfig())
    n = dict(STUDY_SIZES, **(sizes or {}))
    rng_ident, rng_valid, rng_test, rng_noise, rng_split = np.random.default_rng(seed).spawn(5)
    Tg = area.poses_from_offsets(area.grid_offsets())
    qg, valid = area.commanded_joints(Tg)
    dropped = int((~valid).sum())
    Tg, qg = Tg[valid], qg[valid]
    labels = [f"g{k + 1:03d}" for k in np.flatnonzero(valid)]
    groups = [(Tg, qg)]
    for name, rng, prefix in (("identification", rng_ident, "i"), ("validation_offgrid", rng_valid, "v"),
                              ("test_offgrid", rng_test, "o")):
        T, q = _poses_within_grid(area, rng, n[name])
        groups.append((T, q))
        labels += [f"{prefix}{k + 1:03d}" for k in range(n[name])]
    T = np.concatenate([g[0] for g in groups])
    q = np.concatenate([g[1] for g in groups])
    total = len(Tg)
    if total < 288:  # a larger area, some of whose grid poses are out of reach: the same fractions
        n["training"], n["test"] = round(total * n["training"] / 288), round(total * n["test"] / 288)
    if n["training"] + n["test"] >= total or n["training"] < 10:
        raise ValueError(f"{total} grid poses cannot hold {n['training']} training and {n['test']} test poses "
                         "and leave any for validation")
    order = rng_split.permutation(total)
    start = np.cumsum([0] + [len(g[0]) for g in groups])
    subsets = Subsets(
        identification=np.arange(start[1], start[2]),
        training=np.sort(order[:n["training"]]),
        test=np.sort(order[n["training"]:n["training"] + n["test"]]),
        validation=np.sort(order[n["training"] + n["test"]:]),
        validation_offgrid=np.arange(start[2], start[3]),
        test_offgrid=np.arange(start[3], start[4]),
    )
    meas = robot.measurements(q, rng_noise, point_id=labels, source=f"simulation seed {seed}, study sets")
    return Dataset(T, q, meas, subsets, dropped, robot, area, seed)


def pose_set_rows(data: Dataset, seed=None) -> list:
    """Rows ``seed, set, point_id, q1_rad ... qn_rad`` of every pose of the four sets (``results/pose_sets.csv``)."""
    seed = data.seed if seed is None else seed
    rows = []
    for name, index in data.subsets.sets().items():
        for i in index:
            row = {"seed": seed, "set": name, "point_id": data.measurements.point_id[i]}
            row.update({f"q{j + 1}_rad": float(v) for j, v in enumerate(data.q_nominal[i])})
            rows.append(row)
    return rows
