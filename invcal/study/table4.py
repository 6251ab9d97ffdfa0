"""Table 4: the experimental evaluation, simulated: 12 poses measured again, later.

The paper measured its compensations on the real robot at a later time and
saw smaller gains (4.20 -> 1.52 / 1.25 / 1.58 mm against 0.71 / 0.002 /
0.65 mm in simulation), which it attributes to the measuring set-up moving
between calibration and evaluation and to the robot's repeatability. This
study does the same on the simulated robot: the compensations are computed
from the calibration data; then 12 poses spread across the area are
measured once more, each method's joint values sent once, with

* fresh instrument noise and the Puma's specified repeatability (±0.1 mm,
  3σ; joint noise ``REPEATABILITY_SIGMA_RAD``), and
* a drift of the measuring frame since calibration (``DRIFT_POSITION_MM``,
  ``DRIFT_ROTVEC_RAD``): the instrument's frame moved 1.2 mm.

Scenario ``later`` has both; ``later_no_drift`` only the noise, to separate
the two causes. Position errors only, as in the paper's Table 4.

**The drift's size was chosen** so that the compensations land near the
paper's 1.25-1.58 mm: it is a free parameter of the scenario, not a
measurement. ``table4_drift.csv`` (``drift_mm, method, position_mean_mm,
position_sd_mm``) therefore sweeps it from 0 to 2 mm (same direction, the
rotation scaled with it, the same noise draws at every size) and
``table4_drift.png`` plots each method's mean error against it.

Writes ``table4.csv`` (``scenario, method, metric, mean, sd, max``),
``table4_points.csv``, ``table4_paper.csv``, ``table4_drift.csv``,
``table4_drift.png`` and ``table4.json``.
"""

from __future__ import annotations

import numpy as np

from ..measure.simulation import SimulatedRobot
from .common import summary_rows, write_record, write_rows
from .tuning import run_tuned

REPEATABILITY_SIGMA_RAD = 1.5e-5
DRIFT_POSITION_MM = (0.7, -0.8, 0.6)
#: The drift sizes of the sweep (mm): 0 to 2 mm and the size of ``DRIFT_POSITION_MM`` itself (1.22 mm).
DRIFT_SWEEP_MM = tuple(sorted({float(v) for v in np.round(np.arange(0.0, 2.01, 0.25), 2)} |
                              {round(float(np.linalg.norm(DRIFT_POSITION_MM)), 4)}))
DRIFT_ROTVEC_RAD = (1.0e-4, 0.0, -1.0e-4)
METHODS = ("before", "kinematic_calibration", "optimisation", "pisigma", "pisigma_lms", "hybrid")
PAPER_TABLE4 = {
    "before": (4.1994, 1.0527, 5.1482),
    "kinematic_calibration": (1.5196, 0.3894, 2.0819),
    "optimisation": (1.2504, 0.1416, 1.4631),
    "pisigma_lms": (1.5776, 0.2972, 1.9678),  # the paper's network: LMS-trained
}


def spread_poses(offsets, count):
    """``count`` indices of ``offsets`` ``(N, 6)`` spread across the area (greedy farthest point).

    Offsets are scaled by their range per dimension; the first pose is the one
    nearest the centre, each next the one farthest from those chosen.
    """
    span = np.ptp(offsets, axis=0)
    X = offsets / np.where(span > 0, span, 1.0)
    chosen = [int(np.argmin(np.linalg.norm(X, axis=1)))]
    dist = np.linalg.norm(X - X[chosen[0]], axis=1)
    while len(chosen) < count:
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(X - X[nxt], axis=1))
    return np.array(chosen)


def compute(out, seed, quick=False):
    cal = run_tuned(out, seed, quick)
    data = cal.data
    offsets = data.area.grid_offsets()
    test = data.subsets.test
    pick = test[spread_poses(offsets[test], 12)]
    rng = np.random.default_rng(np.random.SeedSequence([seed, 4]))
    scenarios = {
        "later": data.robot.config.replace(repeatability_sigma_rad=REPEATABILITY_SIGMA_RAD,
                                           drift_position_mm=DRIFT_POSITION_MM, drift_rotvec_rad=DRIFT_ROTVEC_RAD),
        "later_no_drift": data.robot.config.replace(repeatability_sigma_rad=REPEATABILITY_SIGMA_RAD),
    }
    rows, points = [], []
    for scenario, config in scenarios.items():
        robot = SimulatedRobot(config, data.robot.nominal)
        for method in METHODS:
            q = cal.compensate(method, pick).q
            measured = robot.measure(q, rng)
            pos = np.linalg.norm(measured[:, :3, 3] - data.desired[pick][:, :3, 3], axis=1)
            rows += summary_rows(method, pos, scenario=scenario)
            for k, i in enumerate(pick):
                points.append({"scenario": scenario, "method": method, "point_id": data.measurements.point_id[i],
                               "position_mm": float(pos[k])})
    paper = [{"method": m, "metric": "position_mm", "mean": v[0], "sd": v[1], "max": v[2]}
             for m, v in PAPER_TABLE4.items()]
    drift_rows = drift_sweep(cal, data, pick, seed)
    return [
        write_rows(out / "table4.csv", rows),
        write_rows(out / "table4_points.csv", points),
        write_rows(out / "table4_paper.csv", paper),
        write_rows(out / "table4_drift.csv", drift_rows),
        write_record(out, "table4", seed, {
            "quick": quick, "poses": [data.measurements.point_id[i] for i in pick],
            "repeatability_sigma_rad": REPEATABILITY_SIGMA_RAD, "drift_position_mm": list(DRIFT_POSITION_MM),
            "drift_rotvec_rad": list(DRIFT_ROTVEC_RAD), "methods": list(METHODS),
            "drift_sweep_mm": list(map(float, DRIFT_SWEEP_MM)),
            "drift_chosen_to_match_the_paper": True,
        }),
    ]


def drift_sweep(cal, data, pick, seed):
    """``table4_drift.csv`` rows: each method's mean / SD position error (mm) at each drift size of the sweep."""
    length = float(np.linalg.norm(DRIFT_POSITION_MM))
    direction, rot = np.asarray(DRIFT_POSITION_MM) / length, np.asarray(DRIFT_ROTVEC_RAD) / length
    q = {method: cal.compensate(method, pick).q for method in METHODS}
    rows = []
    for size in DRIFT_SWEEP_MM:
        config = data.robot.config.replace(repeatability_sigma_rad=REPEATABILITY_SIGMA_RAD,
                                           drift_position_mm=tuple(map(float, size * direction)),
                                           drift_rotvec_rad=tuple(map(float, size * rot)))
        robot = SimulatedRobot(config, data.robot.nominal)
        for method in METHODS:
            rng = np.random.default_rng(np.random.SeedSequence([seed, 5]))  # the same draws at every size
            pos = np.linalg.norm(robot.measure(q[method], rng)[:, :3, 3] - data.desired[pick][:, :3, 3], axis=1)
            rows.append({"drift_mm": float(size), "method": method, "position_mean_mm": float(pos.mean()),
                         "position_sd_mm": float(pos.std(ddof=1))})
    return rows


def plot(out):
    """``table4_drift.png`` from ``table4_drift.csv``: mean error against the drift's size, per method."""
    import pandas as pd

    from .plotting import COLOURS, figure, save

    df = pd.read_csv(out / "table4_drift.csv")
    fig, ax = figure(1, 1, height_in=3.4)
    styles = {"before": "-", "kinematic_calibration": "--", "optimisation": "-", "pisigma": "-.", "pisigma_lms": ":",
              "hybrid": "--"}
    for method in METHODS:
        part = df[df.method == method]
        ax.plot(part.drift_mm, part.position_mean_mm, ls=styles[method], marker="o", ms=3,
                color=COLOURS.get(method), label=method.replace("_", " "))
    length = float(np.linalg.norm(DRIFT_POSITION_MM))
    ax.axvline(length, color="0.4", lw=0.8, ls=":")
    ax.text(length, 3.0, f" {length:.1f} mm: the size Table 4 uses,\n chosen to match the paper", va="center",
            fontsize=7, color="0.3")
    ax.axhspan(1.25, 1.58, color="0.85", zorder=0, label="paper's Table 4 after compensation (1.25-1.58 mm)")
    ax.set_xlabel("drift of the measuring frame since calibration (mm)")
    ax.set_ylabel("mean position error, 12 poses (mm)")
    ax.legend(loc="upper left", fontsize=7, ncol=2)
    return [save(fig, out / "table4_drift.png")]
