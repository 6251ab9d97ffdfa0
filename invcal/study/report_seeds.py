"""REPORT.md's sections on the protocol, the tuning and Table 3 over the report seeds.

Every verdict is computed from ``table3_seeds_differences.csv`` by
:func:`invcal.study.stats.comparison_sentence`; every number from the CSV
files of the run. Nothing comparative is fixed text.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from . import pipeline
from .stats import comparison_sentence
from .tuning import chosen_scores

GROUP_LABEL = {"grid": "grid test poses", "offgrid": "test poses off the grid"}


def _cell(row, digits=4):
    return f"{row['mean']:.{digits}f} [{row['low']:.{digits}f}, {row['high']:.{digits}f}]"


def protocol_lines(out) -> list:
    """The pose sets, from ``pose_sets.csv`` and ``table3.json``: sizes per set and the disjointness check."""
    out = Path(out)
    sets = pd.read_csv(out / "pose_sets.csv")
    counts = sets.groupby(["seed", "set"]).size().unstack()
    joint = [c for c in sets.columns if c.startswith("q")]
    overlaps = 0
    for _, part in sets.groupby("seed"):
        q = np.round(part[joint].to_numpy(), 9)
        keys = pd.Series([tuple(r) for r in q])
        overlaps += int(keys.groupby(keys).transform("size").gt(1).sum())
    sizes = ", ".join(f"{int(counts[s].iloc[0])} {s}" for s in ("identification", "training", "validation", "test"))
    return [
        f"Pose sets (`pose_sets.csv`, {counts.shape[0]} seeds): {sizes} poses per seed, every set disjoint from the"
        f" others ({overlaps} poses shared between or within sets, compared to 1e-9 rad; `tests/test_pose_sets.py`"
        " checks it). Training: 144 grid poses; test: 100 of the other grid poses and 200 poses drawn within the"
        " grid's span; validation: the remaining grid poses and 100 more drawn poses; identification: 120 drawn"
        " poses, so that no grid pose is both identified on and tested on (the paper drew identification, training"
        " and test poses from the same 288, overlapping). Hyper-parameters are chosen on the validation poses of"
        " the tuning seeds only (next section).",
    ]


def tuning_lines(out) -> list:
    """The tuning: seeds, and the chosen candidate of every parameter with its validation error."""
    out = Path(out)
    df = pd.read_csv(out / "tuning.csv")
    seeds = sorted(df.seed.unique())
    scores = chosen_scores(out / "tuning.csv")
    counts = df.groupby("parameter").candidate.nunique()
    lines = [
        f"Every hyper-parameter below was chosen by `studies/tuning.py` (`tuning.csv`) on the validation poses of"
        f" the tuning seeds {', '.join(map(str, seeds))}, robots drawn like the report seeds'"
        f" ({', '.join(map(str, pipeline.REPORT_SEEDS[:1]))}-{pipeline.REPORT_SEEDS[-1]}) and disjoint from them"
        " and from the paper's table: the candidate of lowest mean position error on the validation poses over"
        " those seeds. The baselines were tuned the same way as our methods.",
        "",
        "| method | chosen | candidates | mean validation error (mm) |",
        "|---|---|---|---|",
    ]
    for parameter, (candidate, score) in scores.items():
        lines.append(f"| `{parameter}` | {candidate} | {int(counts[parameter])} | {score:.4f} |")
    return lines


def _sentence(diffs, a, b, metric):
    row = diffs[(diffs.a == a) & (diffs.b == b) & (diffs.metric == metric)]
    if row.empty:
        return None
    unit = "deg" if metric.endswith("_deg") else "mm"
    group = metric.split("_", 1)[0]
    what = f"mean {'orientation' if unit == 'deg' else 'position'} error on the {GROUP_LABEL[group]}"
    return comparison_sentence(a, b, row.iloc[0].to_dict(), unit="°" if unit == "deg" else "mm", what=what)


def verdict(row) -> str:
    """``"a lower"``, ``"a higher"`` or ``"no detectable difference"`` from the interval of ``a - b``."""
    lo, hi = row["difference_low"], row["difference_high"]
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0.0 <= hi:
        return "no detectable difference"
    return "a lower" if hi < 0 else "a higher"


def seeds_lines(out) -> list:
    """Table 3 over the report seeds: the summary with intervals and every comparison, generated."""
    out = Path(out)
    summary = pd.read_csv(out / "table3_seeds_summary.csv").set_index(["method", "metric"])
    diffs = pd.read_csv(out / "table3_seeds_differences.csv")
    record = json.loads((out / "table3_seeds.json").read_text())
    seeds = record["seed"]
    best = record["config"]["best_baseline"]
    tuned = pipeline.Tuned(**{k: tuple(v) if isinstance(v, list) else v for k, v in record["config"]["tuned"].items()})
    methods = list(dict.fromkeys(summary.index.get_level_values(0)))
    lines = [
        f"The paper's table above is one robot and one draw of the noise and the poses. Here each of {len(seeds)}"
        f" report seeds ({seeds[0]}-{seeds[-1]}) draws a new robot (`invcal.measure.robot_draws`: every D-H error"
        " Table 2's magnitude times 0.5-1.5 with a random sign, new transmission phases, the registration error and"
        " the cube's misalignment in new directions, joint stiffness ×0.8-1.25), new noise and new pose sets;"
        " every method is rebuilt with the tuned hyper-parameters (`table3_seeds.csv`). Mean over the seeds and"
        " its 95 % t-interval:",
        "",
        "| method | grid: position (mm) | off the grid: position (mm) | grid: orientation (deg) |"
        " off the grid: orientation (deg) | failed poses (grid + off) |",
        "|---|---|---|---|---|---|",
    ]
    for m in methods:
        cells = [_cell(summary.loc[(m, k)]) for k in ("grid_position_mean_mm", "offgrid_position_mean_mm",
                                                      "grid_orientation_mean_deg", "offgrid_orientation_mean_deg")]
        failed = int(round(summary.loc[(m, "grid_not_ok_count")]["mean"] * len(seeds)
                           + summary.loc[(m, "offgrid_not_ok_count")]["mean"] * len(seeds)))
        lines.append(f"| `{m}` | " + " | ".join(cells) + f" | {failed} |")
    paper_before = pd.read_csv(out / "table3.csv").set_index(["method", "metric"]).loc[("before", "position_mm"), "mean"]
    lines += [
        "",
        f"The drawn robots start from a mean 'before' error of {_cell(summary.loc[('before', 'grid_position_mean_mm')], 2)}"
        f" mm on the grid test poses, against {paper_before:.2f} mm for the paper's robot (Table 2's errors) above.",
        "",
        f"The best of the practitioner's baselines (`kinematic_calibration_frames`, `compliance`, `polynomial_all`,"
        f" `gp`, `mlp`), chosen by its validation error on the tuning seeds, is **`{best}`**; the hybrid is built"
        f" on `{tuned.hybrid_base}` (chosen the same way). The networks and the hybrid against it, paired over the"
        " seeds (`table3_seeds_differences.csv`; a verdict only where the 95 % interval of the difference"
        " excludes zero):",
        "",
    ]
    headline = [(m, best) for m in ("hybrid", "pisigma", "pisigma_ridge", "pisigma_lms")]
    for a, b in headline:  # the networks' and the hybrid's gains against the best baseline
        for metric in ("grid_position_mean_mm", "offgrid_position_mean_mm"):
            s = _sentence(diffs, a, b, metric)
            if s:
                lines.append(f"- {s}")
    lines += [
        "",
        "Every comparison the study makes (`a` − `b` per seed: mean and 95 % interval; `a` / `b`: geometric mean"
        " and interval; seeds where `a` is lower; the verdict follows the interval):",
        "",
        "| a | b | grid: a − b (mm) | a / b | lower | verdict | off the grid: a − b (mm) | a / b | lower | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for a, b in dict.fromkeys(zip(diffs.a, diffs.b)):  # the study's order (table3_seeds.comparisons)
        cells = []
        for metric in ("grid_position_mean_mm", "offgrid_position_mean_mm"):
            r = diffs[(diffs.a == a) & (diffs.b == b) & (diffs.metric == metric)].iloc[0]
            cells += [f"{r.difference:+.4f} [{r.difference_low:+.4f}, {r.difference_high:+.4f}]",
                      f"{r.ratio:.3g} [{r.ratio_low:.3g}, {r.ratio_high:.3g}]", f"{int(r.wins)}/{int(r.n)}",
                      verdict(r)]
        lines.append(f"| `{a}` | `{b}` | " + " | ".join(cells) + " |")
    return lines


def crosscheck_lines(out) -> list:
    """IPOPT against the batched LM on every training target: the largest differences, and the figure."""
    df = pd.read_csv(Path(out) / "table3_crosscheck.csv")
    ok = int((df.ipopt_status == "converged").sum())
    return [
        f"Which engine produced which number: Table 3's and Table 4's `optimisation` rows (and the off-grid ones)"
        " are IPOPT's (`IpoptOptimisation`, CasADi model, only `Solve_Succeeded` within 1e-6 mm / 1e-9 rad counts);"
        " the networks' training targets are the batched Levenberg-Marquardt engine's (`BatchedOptimisation`), and"
        " so is the cost study's `optimisation` row (IPOPT's is its own row). The two engines were compared on"
        f" every training target of the {df.seed.nunique()} report seeds ({len(df)} targets; IPOPT converged on"
        f" {ok}): the largest joint difference is {df.dq_max_rad.max():.2g} rad and the largest difference of the"
        f" identified model's flange positions {df.position_difference_mm.max():.2g} mm"
        f" (median {df.position_difference_mm.median():.2g} mm; `table3_crosscheck.csv`).",
        "",
        "![IPOPT against the batched LM on every training target](crosscheck.png)",
    ]
