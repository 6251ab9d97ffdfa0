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
method again on the 200 test poses drawn uniformly within the span of the
grid (:func:`invcal.measure.datasets.study_dataset`), where a network must interpolate between its training poses.
"""

from __future__ import annotations

from ..evaluate.accuracy import evaluate
from . import pipeline
from .common import summary_rows, write_record, write_rows
from .tuning import read_tuned

#: The paper's Table 3 (mm, degrees).
PAPER_TABLE3 = {
    "before": ((4.3707, 0.8768, 5.3814), (2.5767, 0.4075, 3.2331)),
    "kinematic_calibration": ((0.7095, 0.4477, 1.8724), (1.0978, 0.5145, 2.2502)),
    "optimisation": ((0.0021, 0.0022, 0.0119), (0.1191, 0.1033, 0.4327)),
    "pisigma_lms": ((0.6474, 0.3127, 1.7311), (0.4974, 0.2828, 1.1477)),  # the paper's network: LMS-trained
}

def descriptions(tuned) -> dict:
    """One line per method of Table 3, with its hyper-parameters (``tuned``: :class:`pipeline.Tuned`)."""
    hidden = "x".join(map(str, tuned.mlp_hidden))
    return {
        "before": "the controller's nominal joint values",
        "kinematic_calibration": "identified model (paper's: D-H, Q = I) as the controller's model, its IK solved "
                                 "numerically",
        "optimisation": "eq. 5, measurement-based (the pose measured at q0 anchors our identified model), solved by "
                        "IPOPT on the CasADi model",
        "pisigma": "pi-sigma networks, stronger training (re-encoded inputs, Levenberg-Marquardt), no weight decay",
        "pisigma_lms": "pi-sigma networks, the paper's asynchronous batch LMS, 5000 epochs",
        "pisigma_ridge": f"the stronger training with a ridge penalty on the units' input weights, not their biases"
                         f" (ridge {tuned.pisigma_ridge:g}, tuned)",
        "hopfield": "Hopfield network, one iteration, paper's settings (Q = I, Λ = 0, μ = 1e6), stable state",
        "newton_raphson": "Newton-Raphson, two iterations (eq. 4), nominal Jacobian",
        "hybrid": (f"`{tuned.hybrid_base}` + pi-sigma ({tuned.hybrid_hidden} units, ridge {tuned.hybrid_ridge:g} on"
                   " the input weights) on the residual (tuned)" if tuned.hybrid_hidden else
                   f"`{tuned.hybrid_base}` alone: the tuning declined the network"),
        "polynomial": "Shamma & Whitney: LS polynomials of order 6 in sin(q), joints 1-3 and 4-6 apart",
        "kinematic_calibration_frames": "baseline: D-H errors + base and tool frames identified (L = "
                                        f"{tuned.kinematic_calibration_frames_L:g} mm/rad, tuned), no network",
        "compliance": "baseline: D-H errors + base and tool frames + compliance of joints 2-3 times their gravity "
                      f"torque, identified together (L = {tuned.compliance_L:g} mm/rad, tuned)",
        "polynomial_all": f"baseline: polynomial of order {tuned.polynomial_order} over all six re-encoded joints, "
                          f"ridge {tuned.polynomial_ridge:g} (tuned)",
        "gp": f"baseline: scikit-learn Gaussian process, {tuned.gp_kernel} kernel (tuned), re-encoded inputs",
        "mlp": f"baseline: scikit-learn MLP, hidden layers {hidden}, alpha {tuned.mlp_alpha:g} (tuned), re-encoded "
               "inputs",
    }


def compute(out, seed, quick=False):
    tuned = read_tuned(out)
    cal = pipeline.run(seed, quick, tuned)
    data = cal.data
    test = data.subsets.test
    rows, points = [], []
    for method in pipeline.METHODS:
        res = cal.compensate(method, test)
        pos, ori = evaluate(cal.truth, data.desired[test], res.q)
        rows += summary_rows(method, pos, ori)
        for k, i in enumerate(test):
            points.append({"point_id": data.measurements.point_id[i], "method": method,
                           "position_mm": float(pos[k]), "orientation_deg": float(ori[k]),
                           "status": str(res.status[k])})
    paper = []
    for method, (p, o) in PAPER_TABLE3.items():
        for metric, (mean, sd, mx) in (("position_mm", p), ("orientation_deg", o)):
            paper.append({"method": method, "metric": metric, "mean": mean, "sd": sd, "max": mx})
    off = data.subsets.test_offgrid
    off_rows = []
    for method in pipeline.METHODS:  # the optimisation uses the one measurement of each pose, as on the grid
        res = cal.compensate(method, off)
        pos, ori = evaluate(cal.truth, data.desired[off], res.q)
        off_rows += summary_rows(method, pos, ori)
    written = [
        write_rows(out / "table3.csv", rows),
        write_rows(out / "table3_offgrid.csv", off_rows),
        write_rows(out / "table3_points.csv", points),
        write_rows(out / "table3_paper.csv", paper),
    ]
    written.append(write_record(out, "table3", seed, {
        "quick": quick, "simulation": data.robot.config.to_dict(), "area": data.area.to_dict(),
        "test_points": int(test.size), "training_points": int(cal.training.size),
        "identification_points": int(data.subsets.identification.size),
        "validation_points": int(data.subsets.validation.size + data.subsets.validation_offgrid.size),
        "lms_epochs": 200 if quick else pipeline.LMS_EPOCHS, "lm_iterations": 30 if quick else pipeline.LM_ITERATIONS,
        "hopfield": pipeline.PAPER_HOPFIELD, "methods": descriptions(tuned), "offgrid_poses": int(off.size),
        "tuned": tuned.to_dict(),
    }))
    return written
