"""Table 3: compensation results on 100 test poses of the simulated robot.

Every method's corrected joint values are sent to the simulated true robot;
the errors are those the instrument would see there (noise-free), never a
model's prediction. Writes ``table3.csv`` (``method, metric, mean, sd, max``
with ``metric`` ``position_mm`` or ``orientation_deg``), ``table3_points.csv``
(the per-pose errors, which Fig. 5 plots), ``table3_paper.csv`` (the paper's
Table 3 in the same form), ``table3_offgrid.csv`` and ``table3.json``.

The paper's test poses, like ours, are poses of the calibration grid, whose
orientation dimensions have two values each: a test pose shares every
coordinate value with training poses. ``table3_offgrid.csv`` evaluates every
method again on ``OFFGRID_POSES`` poses drawn uniformly within the span of
the grid, where a network must interpolate between its training poses.
"""

from __future__ import annotations

from ..evaluate.accuracy import evaluate
from . import pipeline
from .common import summary_rows, write_record, write_rows

#: The paper's Table 3 (mm, degrees).
PAPER_TABLE3 = {
    "before": ((4.3707, 0.8768, 5.3814), (2.5767, 0.4075, 3.2331)),
    "kinematic_calibration": ((0.7095, 0.4477, 1.8724), (1.0978, 0.5145, 2.2502)),
    "optimisation": ((0.0021, 0.0022, 0.0119), (0.1191, 0.1033, 0.4327)),
    "pisigma": ((0.6474, 0.3127, 1.7311), (0.4974, 0.2828, 1.1477)),
}

DESCRIPTIONS = {
    "before": "the controller's nominal joint values",
    "kinematic_calibration": "identified model (paper's: D-H, Q = I) as the controller's model, its IK solved numerically",
    "optimisation": "eq. 5, measurement-based (the pose measured at q0 anchors our identified model)",
    "pisigma": "pi-sigma networks, stronger training (re-encoded inputs, Levenberg-Marquardt)",
    "pisigma_lms": "pi-sigma networks, the paper's asynchronous batch LMS, 5000 epochs",
    "pisigma_ridge": "the stronger training with weight decay (ridge 0.1), for poses off the grid",
    "hopfield": "Hopfield network, one iteration, paper's settings (Q = I, Λ = 0, μ = 1e6), stable state",
    "newton_raphson": "Newton-Raphson, two iterations (eq. 4), nominal Jacobian",
    "hybrid": "our identified model (D-H + base + tool) + pi-sigma (2 units, ridge 0.3) on the residual",
    "polynomial": "Shamma & Whitney: LS polynomials of order 6 in sin(q), joints 1-3 and 4-6 apart",
    "polynomial_order3": "the same polynomials of order 3",
}


OFFGRID_POSES = 200


def offgrid_poses(area, seed, count=OFFGRID_POSES):
    """Desired poses drawn uniformly within the grid's span, and their nominal joints (reachable ones)."""
    import numpy as np

    rng = np.random.default_rng(np.random.SeedSequence([seed, 3]))
    T = area.poses_from_offsets(area.random_offsets(rng, count, within="grid"))
    q0, valid = area.commanded_joints(T)
    return T[valid], q0[valid]


def compute(out, seed, quick=False):
    cal = pipeline.run(seed, quick)
    test = cal.data.subsets.test
    rows, points = [], []
    for method in pipeline.METHODS:
        res = cal.compensate(method, test)
        pos, ori = evaluate(cal.truth, cal.data.desired[test], res.q)
        rows += summary_rows(method, pos, ori)
        for k, i in enumerate(test):
            points.append({"point_id": cal.data.measurements.point_id[i], "method": method,
                           "position_mm": float(pos[k]), "orientation_deg": float(ori[k]),
                           "status": str(res.status[k])})
    paper = []
    for method, (p, o) in PAPER_TABLE3.items():
        for metric, (mean, sd, mx) in (("position_mm", p), ("orientation_deg", o)):
            paper.append({"method": method, "metric": metric, "mean": mean, "sd": sd, "max": mx})
    T_off, q_off = offgrid_poses(cal.data.area, seed, 50 if quick else OFFGRID_POSES)
    off_rows = []
    for method in pipeline.METHODS:
        if method == "optimisation":  # needs a measurement at each pose: measure it once, as for the grid
            import numpy as np

            rng = np.random.default_rng(np.random.SeedSequence([seed, 5]))
            q = cal.compensators[method].compensate(T_off, q_off, cal.data.robot.measure(q_off, rng)).q
        elif method == "before":
            q = q_off
        else:
            q = cal.compensators[method].compensate(T_off, q_off).q
        pos, ori = evaluate(cal.truth, T_off, q)
        off_rows += summary_rows(method, pos, ori)
    written = [
        write_rows(out / "table3.csv", rows),
        write_rows(out / "table3_offgrid.csv", off_rows),
        write_rows(out / "table3_points.csv", points),
        write_rows(out / "table3_paper.csv", paper),
    ]
    written.append(write_record(out, "table3", seed, {
        "quick": quick, "simulation": cal.data.robot.config.to_dict(), "area": cal.data.area.to_dict(),
        "test_points": int(test.size), "training_points": int(cal.data.subsets.training.size),
        "identification_points": int(cal.data.subsets.identification.size),
        "lms_epochs": 200 if quick else pipeline.LMS_EPOCHS, "lm_iterations": 30 if quick else pipeline.LM_ITERATIONS,
        "hopfield": pipeline.PAPER_HOPFIELD, "methods": DESCRIPTIONS, "offgrid_poses": int(len(T_off)),
    }))
    return written
