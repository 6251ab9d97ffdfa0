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

from ..measure import robot_draws as draws
from . import pipeline
from .stats import comparison_sentence
from .tuning import chosen_scores

GROUP_LABEL = {"grid": "grid test poses", "offgrid": "test poses off the grid"}
METRICS = ("grid_position_mean_mm", "offgrid_position_mean_mm", "grid_orientation_mean_deg",
           "offgrid_orientation_mean_deg")


def _cell(row, digits=4):
    return f"{row['mean']:.{digits}f} [{row['low']:.{digits}f}, {row['high']:.{digits}f}]"


def protocol_lines(out) -> list:
    """The pose sets, from ``pose_sets.csv``: sizes per set, the disjointness check, poses shared across seeds."""
    out = Path(out)
    sets = pd.read_csv(out / "pose_sets.csv")
    counts = sets.groupby(["seed", "set"]).size().unstack()
    joint = [c for c in sets.columns if c.startswith("q")]
    sets["key"] = [tuple(r) for r in np.round(sets[joint].to_numpy(), 9)]
    overlaps = int(sets.groupby("seed").key.apply(lambda k: k.duplicated(keep=False).sum()).sum())
    tuning_seeds = set(pd.read_csv(out / "tuning.csv").seed)
    reported = sets[~sets.seed.isin(tuning_seeds)]
    tuned_on = sets[sets.seed.isin(tuning_seeds) & sets.set.isin(["validation", "training"])]
    reported_test = set(reported[reported.set == "test"].key)
    shared = int(tuned_on.key.isin(reported_test).sum())
    first = counts.iloc[0]
    sizes = ", ".join(f"{int(first[s])} {s}" for s in ("identification", "training", "validation", "test"))
    return [
        f"Pose sets (`pose_sets.csv`: the paper table's seed, the report seeds and the tuning seeds, {counts.shape[0]}"
        f" in all): {sizes} poses per seed, every set disjoint from the others within a seed ({overlaps} poses"
        " shared, compared to 1e-9 rad; `tests/test_pose_sets.py` checks it). Training: 144 grid poses; test: 100"
        " of the other grid poses and 200 poses drawn within the grid's span; validation: the remaining grid poses"
        " and 100 more drawn poses; identification: 120 drawn poses, so that no grid pose is both identified on"
        " and tested on (the paper drew identification, training and test poses from the same 288, overlapping)."
        " Every seed uses the same 288-pose grid, so grid poses recur across seeds: of the tuning seeds'"
        f" training and validation poses, {shared} are test poses of a reported seed, on a different robot with"
        " different noise (the drawn poses never recur). The model-based methods are identified on the 120"
        " identification poses only; the networks and the learned baselines learn from the 144 training poses'"
        " optimisation targets, which were computed with the model identified on the 120: more measured poses"
        " behind them.",
    ]


def _hybrid_trade(df) -> str:
    """What the chosen hybrid gives and takes against its 0-unit candidate (its model alone), on validation."""
    part = df[df.parameter == "hybrid"]
    means = part.groupby("candidate", sort=False)[["validation_mm", "validation_position_mm",
                                                    "validation_orientation_deg"]].mean()
    chosen = part[part.chosen.astype(str).str.lower() == "true"].candidate.iloc[0]
    alone = "hybrid_hidden=0 hybrid_ridge=0.0"
    if chosen == alone or alone not in means.index:
        return "The tuning chose no network: the hybrid is its model alone."
    c, a = means.loc[chosen], means.loc[alone]

    def change(x, y, unit, digits):
        word = "lower" if x < y else "higher"
        return f"{word} ({x:.{digits}f} against {y:.{digits}f} {unit})"
    pose = change(c.validation_mm, a.validation_mm, "mm", 4)
    pos = change(c.validation_position_mm, a.validation_position_mm, "mm", 4)
    ori = change(c.validation_orientation_deg, a.validation_orientation_deg, "°", 4)
    return (f"On the validation poses the chosen network ({chosen}) has a {pose} pose error than the model alone:"
            f" a {pos} position error and a {ori} orientation error.")


def tuning_lines(out) -> list:
    """The tuning: seeds, criterion, and the chosen candidate of every parameter with its validation errors."""
    from .tuning import CRITERION_MM_PER_RAD, read_tuned

    out = Path(out)
    df = pd.read_csv(out / "tuning.csv")
    seeds = sorted(df.seed.unique())
    scores = chosen_scores(out / "tuning.csv")
    counts = df.groupby("parameter").candidate.nunique()
    chosen = df[df.chosen.astype(str).str.lower() == "true"].groupby("parameter", sort=False)
    tuned = read_tuned(out / "tuning.csv")
    lines = [
        f"Every hyper-parameter below was chosen by `studies/tuning.py` (`tuning.csv`) on the validation poses of"
        f" the tuning seeds {', '.join(map(str, seeds))}, robots drawn like the report seeds'"
        f" ({pipeline.REPORT_SEEDS[0]}-{pipeline.REPORT_SEEDS[-1]}) and disjoint from them and from the paper's"
        " table: the candidate of lowest mean pose error over those seeds, the pose error being"
        f" sqrt(|Δp|² + (L |Δr|)²) with L = {CRITERION_MM_PER_RAD:g} mm/rad (the position error of a point"
        f" {CRITERION_MM_PER_RAD:g} mm from the flange at most): one number that counts both, so a candidate can"
        " win it by giving up some of one for more of the other (its two parts are in the table). Our methods and"
        " the practitioner's baselines are tuned alike; `pisigma` and `pisigma_lms` keep the paper's settings (6"
        " units, no ridge) and the paper's methods its identification (Q = I), untuned. The hybrid is built on the"
        f" model-based baseline of lower validation error (`{tuned.hybrid_base}`), and its candidates include no"
        " network at all (0 units). " + _hybrid_trade(df),
        "",
        "| method | chosen | candidates | validation: pose error (mm) | position (mm) | orientation (deg) |",
        "|---|---|---|---|---|---|",
    ]
    for parameter, (candidate, score) in scores.items():
        part = chosen.get_group(parameter)
        pos = float(part.validation_position_mm.mean()) if "validation_position_mm" in part else float("nan")
        ori = float(part.validation_orientation_deg.mean()) if "validation_orientation_deg" in part else float("nan")
        lines.append(f"| `{parameter}` | {candidate} | {int(counts[parameter])} | {score:.4f} | {pos:.4f} |"
                     f" {ori:.4f} |")
    return lines


def _sentence(diffs, a, b, metric):
    row = diffs[(diffs.a == a) & (diffs.b == b) & (diffs.metric == metric)]
    if row.empty:
        return None
    unit = "deg" if metric.endswith("_deg") else "mm"
    group = metric.split("_", 1)[0]
    what = f"mean {'orientation' if unit == 'deg' else 'position'} error on the {GROUP_LABEL[group]}"
    return comparison_sentence(a, b, row.iloc[0].to_dict(), unit="°" if unit == "deg" else "mm", what=what)


def _side(row, value) -> str:
    """Where ``value`` lies against the interval of ``row`` (``low``, ``high``)."""
    if value < row["low"]:
        return "below the drawn robots' interval"
    if value > row["high"]:
        return "above the drawn robots' interval"
    return "inside the drawn robots' interval"


def verdict(row) -> str:
    """``"a lower"``, ``"a higher"`` or no detectable difference (the interval of ``a - b`` includes zero, or
    Holm's adjusted p exceeds 0.05), as :func:`invcal.study.stats.comparison_sentence` decides."""
    lo, hi = row["difference_low"], row["difference_high"]
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0.0 <= hi:
        return "no detectable difference"
    if row.get("p_holm", 0.0) > 0.05:
        return "no detectable difference after Holm"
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
        f" Table 2's magnitude times {draws.ERROR_FACTOR[0]:g}-{draws.ERROR_FACTOR[1]:g} with a random sign, new"
        " transmission phases, the registration error and the cube's misalignment in new directions, joint"
        f" stiffness ×{draws.STIFFNESS_FACTOR[0]:g}-{draws.STIFFNESS_FACTOR[1]:g}, body masses"
        f" ×{draws.MASS_FACTOR[0]:g}-{draws.MASS_FACTOR[1]:g} and centres of mass moved by up to"
        f" ±{draws.COM_SHIFT_MM:g} mm), new noise and new pose sets;"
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
        f" mm on the grid test poses, against {paper_before:.2f} mm for the paper's robot (Table 2's errors) above,"
        f" {_side(summary.loc[('before', 'grid_position_mean_mm')], paper_before)}; the hyper-parameters of the"
        " paper's table were chosen on drawn robots like these (the tuning seeds).",
        "",
        f"The best of the practitioner's baselines (`kinematic_calibration_frames`, `compliance`, `polynomial_all`,"
        f" `gp`, `mlp`), the one of lowest validation error on the tuning seeds, is **`{best}`**; the hybrid is"
        f" built on `{tuned.hybrid_base}`, the model-based baseline of lower validation error, with"
        f" {tuned.hybrid_hidden} summing units per network"
        + (" (the tuning declined the network: the hybrid is its model alone)" if tuned.hybrid_hidden == 0 else "")
        + ". The `compliance` baseline's gravity torque comes from the nominal geometry and the published masses"
        " (Armstrong et al.), the same lumped-body form the simulation sags by; the drawn robots' masses and centres"
        " of mass differ from the published ones (above), the paper table's robot's do not. The networks and the hybrid against the best baseline, paired over the seeds"
        " (`table3_seeds_differences.csv`; a verdict only where the 95 % interval of the difference"
        " excludes zero):",
        "",
    ]
    headline = [(m, best) for m in ("hybrid", "pisigma", "pisigma_ridge", "pisigma_lms")]
    if tuned.hybrid_base != best:
        headline.append(("hybrid", tuned.hybrid_base))
    for a, b in headline:  # the networks' and the hybrid's gains against the best baseline
        for metric in METRICS:
            s = _sentence(diffs, a, b, metric)
            if s:
                lines.append(f"- {s}")
    lines += [
        "",
        "`optimisation` measures every pose it compensates (the paper's eq. 5 anchored on a measurement at q0),"
        " so it is a bound on what a compensator can reach here, not a competitor of those that need no"
        " measurement. Every comparison the study makes (`a` − `b` per seed: mean and 95 % interval; `a` / `b`:"
        " geometric mean and interval; the seeds where `a` is lower; Holm's adjustment of the paired t-test's p"
        f" over all {len(diffs)} comparisons; the verdict follows the interval):",
        "",
    ]
    for label, metrics in (("position (mm)", METRICS[:2]), ("orientation (deg)", METRICS[2:])):
        lines += [f"| a | b | grid: a − b, {label} | a / b | lower | Holm p | verdict |"
                  f" off the grid: a − b | a / b | lower | Holm p | verdict |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for a, b in dict.fromkeys(zip(diffs.a, diffs.b)):  # the study's order (table3_seeds.comparisons)
            cells = []
            for metric in metrics:
                r = diffs[(diffs.a == a) & (diffs.b == b) & (diffs.metric == metric)].iloc[0]
                cells += [f"{r.difference:+.4f} [{r.difference_low:+.4f}, {r.difference_high:+.4f}]",
                          f"{r.ratio:.3g} [{r.ratio_low:.3g}, {r.ratio_high:.3g}]", f"{int(r.wins)}/{int(r.n)}",
                          f"{r.p_holm:.2g}", verdict(r)]
            lines.append(f"| `{a}` | `{b}` | " + " | ".join(cells) + " |")
        lines.append("")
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
        f" every training target of the paper table's seed and the {df.seed.nunique() - 1} report seeds ({len(df)}"
        " targets; IPOPT converged on"
        f" {ok}, the batched LM on {int((df.lm_status == 'converged').sum())}): the largest joint difference is {df.dq_max_rad.max():.2g} rad and the largest difference of the"
        f" identified model's flange positions {df.position_difference_mm.max():.2g} mm"
        f" (median {df.position_difference_mm.median():.2g} mm; `table3_crosscheck.csv`). Both engines solve the"
        " same problem (the same targets from the same start q0), so this checks the two solvers against each"
        " other, not the problem they share.",
        "",
        "![IPOPT against the batched LM on every training target](crosscheck.png)",
    ]
