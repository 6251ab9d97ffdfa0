"""Table 3 over several simulated robots: every method, its baselines, paired comparisons.

For each of :data:`~invcal.study.pipeline.REPORT_SEEDS` a new robot is drawn
(:func:`invcal.measure.robot_draws.drawn_config`: D-H errors, transmission
phases, registration and cube misalignment), measured with new noise on new
disjoint pose sets (:func:`invcal.measure.datasets.study_dataset`), and
every method of Table 3 is built with the hyper-parameters of
``tuning.csv`` (chosen on other seeds) and evaluated on the true robot at
the 100 grid test poses and the 200 test poses off the grid.

Per seed the batched Levenberg-Marquardt training targets are solved again
by IPOPT on the CasADi model (:class:`~invcal.compensate.optimisation.IpoptOptimisation`)
and compared: the largest joint difference and the difference of the
identified model's flange positions.

Writes

* ``table3_seeds.csv``: ``seed, method, metric, value`` with ``metric`` one of
  ``{grid,offgrid}_{position_mean_mm, position_max_mm, orientation_mean_deg, not_ok_count}``;
* ``table3_seeds_summary.csv``: per method and metric the mean over the seeds and its 95 % t-interval;
* ``table3_seeds_differences.csv``: the paired comparisons the report states
  (:func:`comparisons`; ``a - b`` and ``a / b`` with 95 % intervals, :func:`invcal.study.stats.paired`),
  the best baseline being the one of lowest validation error on the tuning seeds;
* ``table3_crosscheck.csv``: per seed (the paper table's and every report
  seed) and training pose, IPOPT against LM (``dq_max_rad``,
  ``position_difference_mm``, both statuses);
* ``pose_sets.csv``: ``seed, set, point_id, q1_rad ... q6_rad`` of every seed's
  identification, training, validation and test poses, those of the paper's
  own table (``seed``, the default robot) and those of the tuning seeds;
* ``crosscheck.png`` and ``table3_seeds.json``.

Seeds run in parallel processes (one per core).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..evaluate.accuracy import evaluate
from ..measure.datasets import pose_set_rows, study_dataset
from . import pipeline
from .common import parallel_map, write_record, write_rows
from .plotting import figure, save
from .stats import holm, paired, t_interval
from .tuning import best_baseline, read_tuned

GROUPS = ("grid", "offgrid")


def seed_results(seed, quick, tuned):
    """``(metric rows, cross-check rows, pose-set rows)`` of one report seed."""
    data = study_dataset(seed, pipeline.seed_config(seed))
    cal = pipeline.calibrate(data, seed, quick, tuned=tuned)
    rows = []
    for group, index in (("grid", data.subsets.test), ("offgrid", data.subsets.test_offgrid)):
        for method in pipeline.METHODS:
            res = cal.compensate(method, index)
            pos, ori = evaluate(cal.truth, data.desired[index], res.q)
            values = {"position_mean_mm": float(np.mean(pos)), "position_max_mm": float(np.max(pos)),
                      "orientation_mean_deg": float(np.mean(ori)),
                      "not_ok_count": int(np.sum(~res.success))}
            rows += [{"seed": seed, "method": method, "metric": f"{group}_{k}", "value": v} for k, v in values.items()]
    check = crosscheck_rows(cal, seed)
    return rows, check, pose_set_rows(data, seed)


def crosscheck_rows(cal, seed) -> list:
    """IPOPT against the batched LM on every training target of ``cal``: one row per target."""
    data, tr = cal.data, cal.training
    ipopt = cal.compensators["optimisation"]  # Table 3's optimisation: IPOPT on the CasADi model
    res = ipopt.compensate(data.desired[tr], data.q_nominal[tr], data.measurements.T[tr])
    model = cal.ident_ours.robot
    p_lm = model.fk(data.q_nominal[tr] + cal.train_targets)[:, :3, 3]
    p_ip = model.fk(res.q)[:, :3, 3]
    return [{"seed": seed, "point_id": data.measurements.point_id[i],
             "dq_max_rad": float(np.max(np.abs(res.dq[k] - cal.train_targets[k]))),
             "position_difference_mm": float(np.linalg.norm(p_ip[k] - p_lm[k])),
             "ipopt_status": str(res.status[k]), "lm_status": str(cal.train_status[k])}
            for k, i in enumerate(tr)]


def summary(df) -> list:
    """Rows ``method, metric, seeds, mean, low, high`` (95 % t-interval over the seeds)."""
    rows = []
    for (method, metric), part in df.groupby(["method", "metric"], sort=False):
        m, lo, hi = t_interval(part.value.to_numpy())
        rows.append({"method": method, "metric": metric, "seeds": int(len(part)), "mean": m, "low": lo, "high": hi})
    return rows


def comparisons(tuned, best) -> list:
    """The paired comparisons ``(a, b)`` the report states: our methods against the best baseline, and more."""
    pairs = [("hybrid", best), ("pisigma", best), ("pisigma_ridge", best), ("pisigma_lms", best),
             ("hybrid", tuned.hybrid_base), ("optimisation", best), ("hybrid", "pisigma"), ("hybrid", "pisigma_ridge"),
             ("pisigma_ridge", "pisigma"), ("pisigma", "pisigma_lms"), ("polynomial_all", "pisigma_ridge"),
             ("polynomial_all", "pisigma"), ("polynomial_all", "polynomial"), ("gp", "pisigma_ridge"),
             ("mlp", "pisigma_ridge"), ("gp", best), ("mlp", best), ("polynomial_all", best),
             ("compliance", "kinematic_calibration_frames"), ("kinematic_calibration_frames", "kinematic_calibration"),
             ("hopfield", "kinematic_calibration"), ("newton_raphson", "kinematic_calibration")]
    return list(dict.fromkeys((a, b) for a, b in pairs if a != b))


def differences(df, pairs) -> list:
    """Rows ``a, b, metric, n, difference, ..., ratio, ..., wins`` (:func:`invcal.study.stats.paired`)."""
    rows = []
    for metric in ("grid_position_mean_mm", "offgrid_position_mean_mm", "grid_orientation_mean_deg",
                   "offgrid_orientation_mean_deg"):
        table = df[df.metric == metric].pivot(index="seed", columns="method", values="value")
        for a, b in pairs:
            rows.append({"a": a, "b": b, "metric": metric, **paired(table[a].to_numpy(), table[b].to_numpy())})
    # the family of every comparison the report states: Holm's adjustment over all of them
    for row, p in zip(rows, holm([r["p_value"] for r in rows])):
        row["p_holm"] = float(p)
    return rows


def compute(out, seed=pipeline.PAPER_SEED, quick=False, tuned=None, seeds=None, workers=None):
    out = Path(out)
    tuning_path = out / "tuning.csv"
    tuned = read_tuned(tuning_path) if tuned is None else tuned
    seeds = tuple(pipeline.REPORT_SEEDS[:2] if quick else pipeline.REPORT_SEEDS) if seeds is None else tuple(seeds)
    workers = min(len(seeds), os.cpu_count() or 1) if workers is None else workers
    parts = parallel_map(seed_results, [(s, quick, tuned) for s in seeds], workers)
    rows = [r for p in parts for r in p[0]]
    paper = pipeline.run(seed, quick, tuned)  # the paper table's run (cached when Table 3 ran first)
    check = crosscheck_rows(paper, seed) + [r for p in parts for r in p[1]]
    tuning_sets = [pose_set_rows(study_dataset(s, pipeline.seed_config(s)), s)
                   for s in (pipeline.TUNING_SEEDS[:1] if quick else pipeline.TUNING_SEEDS)]
    poses = pose_set_rows(paper.data) + [r for p in parts for r in p[2]] + [r for t in tuning_sets for r in t]
    df = pd.DataFrame(rows)
    best = best_baseline(tuning_path)
    return [
        write_rows(out / "table3_seeds.csv", rows),
        write_rows(out / "table3_seeds_summary.csv", summary(df)),
        write_rows(out / "table3_seeds_differences.csv", differences(df, comparisons(tuned, best))),
        write_rows(out / "table3_crosscheck.csv", check),
        write_rows(out / "pose_sets.csv", poses),
        write_record(out, "table3_seeds", list(seeds), {
            "quick": quick, "report_seeds": list(seeds), "paper_seed": seed,
            "tuned": tuned.to_dict(), "methods": list(pipeline.METHODS),
            "best_baseline": best, "hybrid_base": tuned.hybrid_base, "best_baseline_rule": "lowest mean validation_mm of the chosen candidates in "
                                                           "tuning.csv among the practitioner's baselines",
            "robot_draw": "invcal.measure.robot_draws.drawn_config, stream [seed, 11]",
            "test_poses": {"grid": int(paper.data.subsets.test.size),
                           "offgrid": int(paper.data.subsets.test_offgrid.size)},
        }),
    ]


def plot(out):
    """``crosscheck.png``: IPOPT against LM on every training target, sorted, both differences."""
    df = pd.read_csv(Path(out) / "table3_crosscheck.csv")
    fig, axes = figure(1, 2, height_in=3.2)
    floor = {"dq_max_rad": 1e-16, "position_difference_mm": 1e-16}
    for ax, column, label in ((axes[0], "dq_max_rad", "largest |Δq| IPOPT − LM (rad)"),
                              (axes[1], "position_difference_mm", "flange position IPOPT − LM (mm)")):
        v = np.sort(df[column].to_numpy())
        ax.plot(np.arange(1, v.size + 1), np.maximum(v, floor[column]), color="#2ca02c", lw=1.5,
                label=f"{v.size} training targets, {df.seed.nunique()} seeds")
        zeros = int(np.sum(v <= floor[column]))
        if zeros:
            ax.plot([], [], ls="", label=f"{zeros} identical (drawn at {floor[column]:g})")
        ax.set_yscale("log")
        ax.set_xlabel("training target, sorted")
        ax.set_ylabel(label)
        ax.legend(fontsize=7, frameon=False, loc="upper left")
    return [save(fig, Path(out) / "crosscheck.png")]
