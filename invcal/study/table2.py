"""Table 2 and section 2.1: identification of the D-H errors, and why it is not enough.

The paper's protocol on the simulated robot: 120 poses, measured once each,
identify the D-H errors (the paper drew them from its 288 grid poses; here
they are drawn within the grid's span, disjoint from the grid's test poses:
:func:`invcal.measure.datasets.study_dataset`); the paper reports the mean
position error on those poses falling from 4.3710 to 0.5033 mm, a linear
least-squares method failing on a singular identification Jacobian, and
about 1000 quasi-Newton iterations.

Writes ``table2.csv`` (identified against true errors), ``table2_residuals.csv``,
``table2_solvers.csv``, ``table2_timing.csv`` (wall times, which differ run to
run), ``table2_identifiability.csv`` and ``table2.json``.
"""

from __future__ import annotations

import numpy as np

from ..identify.identifiability import identifiability
from ..identify.identification import (
    PAPER_WEIGHTS,
    PoseWeights,
    identify,
    identify_linear,
)
from ..measure.datasets import study_dataset
from ..model.parameters import N_COLUMNS, link_columns
from ..model.pose import pose_error
from ..model.puma560 import TABLE2_ERRORS, puma560
from .common import write_record, write_rows

#: The paper's numbers for the identification points (mm).
PAPER_IDENTIFICATION = {("before", "position_mm"): 4.3710, ("after", "position_mm"): 0.5033}


def _stats(e):
    pos = np.linalg.norm(e[:, :3], axis=1)
    ori = np.degrees(np.linalg.norm(e[:, 3:], axis=1))
    return {"position_mm": pos, "orientation_deg": ori}


def run_identifications(data):
    """The identification runs of this study, by name: ``{name: (result, weights)}``."""
    ident = data.measurements.subset(data.subsets.identification)
    nominal = puma560()
    hayati = nominal.with_hayati()
    ours, paper = PoseWeights(), PAPER_WEIGHTS
    runs = {
        "ipopt_hayati": (identify(hayati, ident, ours), ours),
        "ipopt_hayati_paper_q": (identify(hayati, ident, paper), paper),
        "ipopt_dh_reduced": (identify(nominal, ident, ours), ours),
        "ipopt_hayati_frames": (identify(hayati, ident, ours, frames=True), ours),
        "bfgs_hayati": (identify(hayati, ident, ours, method="bfgs", tol=1e-8), ours),
        "bfgs_hayati_paper_q": (identify(hayati, ident, paper, method="bfgs", tol=1e-8), paper),
        "linear_dh_full": (identify_linear(nominal, ident, ours), ours),
        "linear_hayati": (identify_linear(hayati, ident, ours), ours),
    }
    return runs


def compute(out, seed, quick=False):
    data = study_dataset(seed)  # the pose sets of Table 3: identification disjoint from test
    runs = run_identifications(data)
    test = data.measurements.subset(data.subsets.test)
    written = []

    # identified against true errors (plain D-H, reduced set: the convention holds Δd3, the later of Δd2, Δd3, at
    # nominal and Δd2 carries their sum; the CSV's `identifiable` column says which)
    dh = runs["ipopt_dh_reduced"][0]
    rows = []
    for i in range(6):
        for c, col in enumerate(link_columns(False)):
            quantity, unit = col.split("_")
            true = TABLE2_ERRORS[i, c]
            got = dh.delta[i, c]
            rows.append({"link": str(i + 1), "parameter": quantity, "unit": unit, "true_error": float(true),
                         "identified_error": float(got), "difference": float(got - true),
                         "identifiable": bool(dh.free[N_COLUMNS * i + c])})
    # joints 2 and 3 are parallel: only the sum of their offsets is identifiable
    true_sum, got_sum = TABLE2_ERRORS[1, 1] + TABLE2_ERRORS[2, 1], dh.delta[1, 1] + dh.delta[2, 1]
    rows.append({"link": "2+3", "parameter": "d", "unit": "mm", "true_error": float(true_sum),
                 "identified_error": float(got_sum), "difference": float(got_sum - true_sum), "identifiable": True})
    written.append(write_rows(out / "table2.csv", rows))

    rows = []
    for name, (res, w) in runs.items():
        for points, e_before, e_after in (
            ("identification", res.residuals_before, res.residuals),
            ("test", pose_error(test.T, res.model.fk(test.q)), pose_error(test.T, res.robot.fk(test.q))),
        ):
            for phase, e in (("before", e_before), ("after", e_after)):
                for metric, v in _stats(e).items():
                    paper = PAPER_IDENTIFICATION.get((phase, metric)) if points == "identification" else None
                    rows.append({"run": name, "points": points, "phase": phase, "metric": metric,
                                 "mean": float(v.mean()), "sd": float(v.std(ddof=1)), "max": float(v.max()),
                                 "paper_mean": "" if paper is None else paper})
    written.append(write_rows(out / "table2_residuals.csv", rows))

    rows, timing = [], []
    for name, (res, w) in runs.items():
        model = ("hayati" if res.model.hayati.any() else "dh") + ("+base+tool" if res.frame_errors is not None else "")
        rows.append({"run": name, "solver": res.method, "model": model,
                     "balance_mm_per_rad": w.balance_mm_per_rad, "free_parameters": int(res.free.sum()),
                     "success": res.success, "status": res.status, "iterations": res.iterations,
                     "objective_mm2": res.objective, "message": res.message})
        timing.append({"run": name, "time_s": res.time_s, "iterations": res.iterations})
    written.append(write_rows(out / "table2_solvers.csv", rows))
    written.append(write_rows(out / "table2_timing.csv", timing))

    ident_q = data.measurements.q[data.subsets.identification]
    nominal = puma560()
    w = PoseWeights().diagonal()
    full = identifiability(nominal, ident_q, w)
    rows = []
    hayati_frames = identifiability(nominal.with_hayati(), ident_q, w, frames=True)
    for label, model, free, frames in (
        ("dh_full", nominal, None, False),
        ("dh_reduced", nominal, full.reduced, False),
        ("hayati_beta2", nominal.with_hayati(), None, False),
        ("hayati_beta2+base+tool", nominal.with_hayati(), None, True),
        ("hayati_beta2+base+tool_reduced", nominal.with_hayati(), hayati_frames.reduced, True),
    ):
        info = identifiability(model, ident_q, w, free, frames)
        rows.append({"parameterisation": label, "parameters": len(info.names), "rank": info.rank,
                     "condition_number": info.condition_number, "O1": info.O1, "O2": info.O2, "O3": info.O3,
                     "O4": info.O4, "unidentifiable": "; ".join(info.null_space),
                     "held_at_nominal": " ".join(info.as_dict()["held_at_nominal"]),
                     "singular_values": " ".join(f"{v:.6g}" for v in info.singular_values)})
    written.append(write_rows(out / "table2_identifiability.csv", rows))

    written.append(write_record(out, "table2", seed, {
        "simulation": data.robot.config.to_dict(), "area": data.area.to_dict(),
        "identification_points": int(data.subsets.identification.size), "test_points": int(data.subsets.test.size),
        "weights_ours_mm_per_rad": PoseWeights().balance_mm_per_rad,
        "weights_paper_mm_per_rad": PAPER_WEIGHTS.balance_mm_per_rad,
    }, deterministic_files=["table2.csv", "table2_residuals.csv", "table2_solvers.csv",
                            "table2_identifiability.csv"]))
    return written
