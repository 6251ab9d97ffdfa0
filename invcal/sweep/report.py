"""Plots and markdown summaries of the sweeps, read from their CSV tables."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..fileio import atomic_write_text
from ..study.plotting import COLOURS, figure, legend_below, save

#: The recommendation rule of the weights sweep: among Hopfield settings whose
#: largest joint correction on the singular path stays below this (rad)...
MAX_CORRECTION_RAD = 0.2
#: ... and whose test-pose position and orientation errors are within this factor of the best...
TEST_TOLERANCE = 1.1
#: ... the one with the smallest worst position error on the singular path.


def pareto_mask(values) -> np.ndarray:
    """Rows of ``values`` ``(N, k)`` (all to be minimised) not dominated by another row."""
    v = np.asarray(values, dtype=float)
    keep = np.ones(len(v), dtype=bool)
    for i in range(len(v)):
        others = np.delete(v, i, axis=0)
        dominated = np.any(np.all(others <= v[i], axis=1) & np.any(others < v[i], axis=1))
        keep[i] = not dominated
    return keep


def summarise_weights(csv: Path, out: Path):
    df = pd.read_csv(csv)
    hop = df[df.kind == "hopfield"]
    path = hop[hop.poses == "singular_path"].reset_index(drop=True)
    test = hop[hop.poses == "test_poses"].reset_index(drop=True)
    keys = ["balance_mm_per_rad", "lambda_mm2_per_rad2"]
    both = path.merge(test, on=keys, suffixes=("_path", "_test"))
    front = pareto_mask(both[["position_max_mm_path", "orientation_max_deg_path", "max_correction_rad_path"]])
    both["pareto"] = front
    eligible = both[(both.max_correction_rad_path <= MAX_CORRECTION_RAD)
                    & (both.position_mean_mm_test <= TEST_TOLERANCE * both.position_mean_mm_test.min())
                    & (both.orientation_mean_deg_test <= TEST_TOLERANCE * both.orientation_mean_deg_test.min())]
    rec = eligible.sort_values("position_max_mm_path").iloc[0] if len(eligible) else None
    paper = both[(both.balance_mm_per_rad == 1.0) & (both.lambda_mm2_per_rad2 == 0.0)]

    fig, axes = figure(1, 2, height_in=3.3)
    ax = axes[0]
    sc = ax.scatter(both.position_max_mm_path, both.orientation_max_deg_path,
                    c=np.log10(both.max_correction_rad_path), cmap="viridis", s=18, label="setting")
    ax.scatter(both.position_max_mm_path[front], both.orientation_max_deg_path[front], s=60, facecolors="none",
               edgecolors="r", label="Pareto front")
    if len(paper):
        ax.scatter(paper.position_max_mm_path, paper.orientation_max_deg_path, marker="s", s=40, color="k",
                   label="paper: Q = I, Λ = 0")
    if rec is not None:
        ax.scatter([rec.position_max_mm_path], [rec.orientation_max_deg_path], marker="*", s=140, color="orange",
                   label="recommended")
    ax.set_xscale("log")
    ax.set_xlabel("worst position error on the singular path (mm)")
    ax.set_ylabel("worst orientation error (deg)")
    ax.legend(loc="best", fontsize=7)  # every marker kind: the settings, the front, the paper's, the recommended
    fig.colorbar(sc, ax=ax, label="log10 largest joint correction (rad)")
    ax = axes[1]
    for L, part in both.groupby("balance_mm_per_rad"):
        part = part.sort_values("lambda_mm2_per_rad2")
        x = part.lambda_mm2_per_rad2.replace(0.0, part.lambda_mm2_per_rad2[part.lambda_mm2_per_rad2 > 0].min() / 10)
        ax.plot(x, part.position_max_mm_path, marker="o", label=f"L = {L:g} mm/rad")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("Λ (mm²/rad²; Λ = 0 at the left end)")
    ax.set_ylabel("worst position error on the singular path (mm)")
    ax.legend(loc="best")
    png = save(fig, out / "sweep_weights.png")

    ident = df[df.kind == "identification"]
    lines = [
        "# Sweep `weights`: Q and Λ",
        "",
        "Hopfield network (one iteration, stable state) on the wrist-singular path of Figs. 7-9 (errors of the"
        " paper's identified model) and on the 100 test poses (the paper's identified model, errors on the"
        " simulated robot), for the position/orientation balance L of Q = diag(1, 1, 1, L², L², L²) and the"
        " regularisation Λ = λ I.",
        "",
        "An exploration on the paper table's seed and its test poses: no reported table or figure takes a"
        " setting from it (their hyper-parameters are chosen on validation poses of tuning seeds,"
        " `results/tuning.csv`); the recommendation below is for a user's own robot.",
        "",
    ]
    if len(paper):
        p = paper.iloc[0]
        lines.append(f"- The paper's Q = I, Λ = 0: worst position error on the singular path {p.position_max_mm_path:.2f} mm,"
                     f" largest joint correction {p.max_correction_rad_path:.2f} rad; test poses"
                     f" {p.position_mean_mm_test:.3f} mm.")
    if rec is not None:
        lines.append(f"- Recommended (smallest worst position error on the path among settings with corrections"
                     f" below {MAX_CORRECTION_RAD} rad and test-pose position and orientation errors within"
                     f" {TEST_TOLERANCE - 1:.0%} of the best):"
                     f" **L = {rec.balance_mm_per_rad:g} mm/rad, Λ = {rec.lambda_mm2_per_rad2:g}**: worst position"
                     f" error {rec.position_max_mm_path:.3f} mm, worst orientation error"
                     f" {rec.orientation_max_deg_path:.2f}°, largest correction {rec.max_correction_rad_path:.3f} rad"
                     f" on the path; test poses {rec.position_mean_mm_test:.3f} mm, {rec.orientation_mean_deg_test:.3f}°.")
    lines.append(f"- What Λ buys near the singularity: the Pareto front ({int(front.sum())} of {len(both)} settings,"
                 " `pareto` in the table below) trades the worst position error against the worst orientation"
                 " error and the joint motion; Λ > 0 bounds the corrections that Λ = 0 lets grow without limit.")
    lines += ["", "| L (mm/rad) | Λ | path: worst position (mm) | worst orientation (deg) | largest correction (rad) |"
              " test: position mean (mm) | Pareto |", "|---|---|---|---|---|---|---|"]
    for _, r in both.sort_values(keys).iterrows():
        lines.append(f"| {r.balance_mm_per_rad:g} | {r.lambda_mm2_per_rad2:g} | {r.position_max_mm_path:.3f} |"
                     f" {r.orientation_max_deg_path:.3f} | {r.max_correction_rad_path:.3f} |"
                     f" {r.position_mean_mm_test:.4f} | {'yes' if r.pareto else ''} |")
    if len(ident):
        lines += ["", "Identification and optimisation with the balance L (test poses, mean errors):", "",
                  "| L (mm/rad) | method | position (mm) | orientation (deg) |", "|---|---|---|---|"]
        for _, r in ident.sort_values(["balance_mm_per_rad", "method"]).iterrows():
            lines.append(f"| {r.balance_mm_per_rad:g} | {r.method} | {r.position_mean_mm:.4f} |"
                         f" {r.orientation_mean_deg:.4f} |")
    lines += ["", "![weights](sweep_weights.png)", ""]
    md = out / "sweep_weights.md"
    atomic_write_text(md, "\n".join(lines))
    return [png, md]


METHOD_LABELS = {"before": "before", "kinematic_calibration": "kinematic calibration", "optimisation": "optimisation",
                 "hopfield": "Hopfield", "pisigma": "pi-sigma", "hybrid": "hybrid"}


def summarise_workspace(csv: Path, out: Path):
    df = pd.read_csv(csv)
    default = (df.hidden == 6) & (df.hybrid_hidden == 2)
    area = df[default & ((df.training >= 144) | (df.scale > 1) | (df.area == "workspace"))]
    area = area.drop_duplicates(["area", "scale", "method"])
    grid = area[area.area == "grid"].sort_values("scale")
    whole = area[area.area == "workspace"]
    fig, axes = figure(1, 2, height_in=3.3)
    ax = axes[0]
    ticks = sorted(grid.scale.unique())
    whole_x = max(ticks) * 1.8
    for method, label in METHOD_LABELS.items():
        part = grid[grid.method == method]
        ax.plot(part.scale, part.position_mean_mm, marker="o", label=label, color=COLOURS.get(method))
        w = whole[whole.method == method]
        if len(w):
            ax.plot([whole_x], w.position_mean_mm, marker="D", color=COLOURS.get(method))
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.minorticks_off()
    ax.set_xticks(ticks + ([whole_x] if len(whole) else []))
    ax.set_xticklabels([f"{t:g}" for t in ticks] + (["whole"] if len(whole) else []))
    ax.set_xlabel("area scale (1 = the paper's area)")
    ax.set_ylabel("mean position error, test poses (mm)")
    ax = axes[1]
    one = df[(df.area == "grid") & (df.scale == 1.0)]
    full = one[one.training == 144]
    units = {"pisigma": ("hidden", full[full.method == "pisigma"].drop_duplicates("hidden")),
             "hybrid": ("hybrid_hidden", full[full.method == "hybrid"].drop_duplicates("hybrid_hidden"))}
    for method, (col, part) in units.items():
        part = part.sort_values(col)
        ax.plot(part[col], part.position_mean_mm, marker="o", color=COLOURS[method],
                label=f"{METHOD_LABELS[method]}, scale 1")
        three = df[(df.scale == 3.0) & (df.method == method)].drop_duplicates(col).sort_values(col)
        if three[col].nunique() > 1:
            ax.plot(three[col], three.position_mean_mm, marker="s", ls="--", color=COLOURS[method],
                    label=f"{METHOD_LABELS[method]}, scale 3")
    ax.set_yscale("log")
    ax.set_xlabel("summing units per network")
    ax.set_ylabel("mean position error, test poses (mm)")
    ax.legend(loc="best")
    rect = legend_below(fig, axes[0], ncol=6, rows=1)
    png = save(fig, out / "sweep_workspace.png", rect)

    def at(scale, method):
        v = grid[(grid.scale == scale) & (grid.method == method)].position_mean_mm
        return float(v.iloc[0]) if len(v) else np.nan

    scales = sorted(grid.scale.unique())
    useless = [s for s in scales if at(s, "pisigma") >= at(s, "kinematic_calibration")]
    harmful = [s for s in scales if at(s, "pisigma") >= at(s, "before")]
    lines = ["# Sweep `workspace`: how local must the network's area be?", "",
             "An exploration on the paper table's seed and its test poses, with the library's default"
             " hyper-parameters: no reported table or figure takes a setting from it (theirs are chosen on"
             " tuning seeds, `results/tuning.csv`).", "",
             "The calibration area scaled from a quarter of the paper's to the whole reachable workspace (poses the"
             " arm cannot reach in the centre's configuration are dropped; the subsets keep the paper's fractions);"
             " errors on the simulated robot at the test poses.", ""]
    lines.append("| scale | poses | " + " | ".join(METHOD_LABELS.values()) + " |")
    lines.append("|---|---|" + "---|" * len(METHOD_LABELS))
    for s in scales:
        poses = int(grid[grid.scale == s].poses.iloc[0])
        lines.append(f"| {s:g} | {poses} | " + " | ".join(f"{at(s, m):.3f}" for m in METHOD_LABELS) + " |")
    if len(whole):
        lines.append(f"| whole workspace | {int(whole.poses.iloc[0])} | " + " | ".join(
            f"{float(whole[whole.method == m].position_mean_mm.iloc[0]):.3f}" for m in METHOD_LABELS) + " |")
    lines.append("")
    if useless:
        lines.append(f"- The paper's claim holds: the pi-sigma network stops being useful as the area grows. From"
                     f" scale {useless[0]:g} on it is no better than kinematic calibration"
                     f" ({at(useless[0], 'pisigma'):.2f} against {at(useless[0], 'kinematic_calibration'):.2f} mm)"
                     + (f", and from scale {harmful[0]:g} worse than no compensation at all"
                        f" ({at(harmful[0], 'pisigma'):.2f} against {at(harmful[0], 'before'):.2f} mm)" if harmful else "")
                     + ".")
    else:
        lines.append("- Over these scales the pi-sigma network stays better than kinematic calibration.")
    hybrid_fails = [s for s in scales if at(s, "hybrid") >= at(s, "kinematic_calibration")]
    if not np.isnan(at(1.0, "pisigma")):
        text = (f"- At the paper's area (scale 1) the network gives {at(1.0, 'pisigma'):.3f} mm and a model-based"
                f" correction plus a network for the rest (hybrid) {at(1.0, 'hybrid'):.3f} mm.")
        good = [s for s in scales if s not in hybrid_fails]
        if good:
            text += (f" The hybrid stays better than kinematic calibration up to scale {max(good):g}"
                     f" ({at(max(good), 'hybrid'):.3f} against {at(max(good), 'kinematic_calibration'):.3f} mm)")
            text += (f" and breaks down at scale {hybrid_fails[0]:g} ({at(hybrid_fails[0], 'hybrid'):.2f} mm,"
                     f" {int(grid[grid.scale == hybrid_fails[0]].training.iloc[0])} training poses): its network"
                     " carries only the non-geometric remainder, so its area may be larger, but it is local too."
                     if hybrid_fails else ".")
        lines.append(text)
    training = one[(one.hidden == 6) & (one.hybrid_hidden == 2)].drop_duplicates(["training", "method"])
    if training.training.nunique() > 1:
        lines += ["", "Training poses at scale 1 (mean position error, mm):", "",
                  "| training poses | pi-sigma | hybrid |", "|---|---|---|"]
        for n, part in training.groupby("training"):
            lines.append(f"| {n} | {float(part[part.method == 'pisigma'].position_mean_mm.iloc[0]):.3f} |"
                         f" {float(part[part.method == 'hybrid'].position_mean_mm.iloc[0]):.3f} |")
    pis, hyb = units["pisigma"][1].set_index("hidden"), units["hybrid"][1].set_index("hybrid_hidden")
    if len(pis) > 1 or len(hyb) > 1:
        lines += ["", "Summing units per network at scale 1, mean position error (mm) on the grid's test poses and"
                  " off the grid (the defaults: 6 units for the pi-sigma network, 2 for the hybrid's):", "",
                  "| units | pi-sigma, grid | off the grid | hybrid, grid | off the grid |", "|---|---|---|---|---|"]

        def cell(table, k, col):
            return f"{float(table.loc[k, col]):.3f}" if k in table.index else "–"

        for k in sorted(set(pis.index) | set(hyb.index)):
            lines.append(f"| {k} | {cell(pis, k, 'position_mean_mm')} | {cell(pis, k, 'offgrid_position_mean_mm')} |"
                         f" {cell(hyb, k, 'position_mean_mm')} | {cell(hyb, k, 'offgrid_position_mean_mm')} |")
        lines.append("")
        lines.append("Grid test poses share every coordinate value with training poses; off the grid the networks"
                     " must interpolate, and more units fit the grid better while generalising worse.")
    lines += ["", "![workspace](sweep_workspace.png)", ""]
    md = out / "sweep_workspace.md"
    atomic_write_text(md, "\n".join(lines))
    return [png, md]


def summarise_noise(csv: Path, out: Path):
    df = pd.read_csv(csv)
    fig, axes = figure(1, 2, height_in=3.3)
    noise = df[df.nongeometric_factor == 1.0].sort_values("cmm_position_sigma_mm")
    factor = df[df.cmm_position_sigma_mm == 0.002].sort_values("nongeometric_factor")
    for ax, part, col, label in ((axes[0], noise, "cmm_position_sigma_mm", "CMM position noise σ (mm)"),
                                 (axes[1], factor, "nongeometric_factor", "non-geometric errors (× default)")):
        for method, name in METHOD_LABELS.items():
            p = part[part.method == method]
            x = p[col].replace(0.0, p[col][p[col] > 0].min() / 4 if (p[col] > 0).any() else 1.0)
            ax.plot(x, p.position_mean_mm, marker="o", label=name, color=COLOURS.get(method))
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(label + " (0 drawn left)")
        ax.set_ylabel("mean position error, test poses (mm)")
    rect = legend_below(fig, axes[0], ncol=6, rows=1)
    png = save(fig, out / "sweep_noise.png", rect)

    def table(part, col, head):
        rows = [f"| {head} | " + " | ".join(METHOD_LABELS.values()) + " | identification residual (mm) |",
                "|---|" + "---|" * (len(METHOD_LABELS) + 1)]
        for value, p in part.groupby(col):
            rows.append(f"| {value:g} | " + " | ".join(
                f"{float(p[p.method == m].position_mean_mm.iloc[0]):.4f}" for m in METHOD_LABELS)
                + f" | {float(p.identification_residual_mm.iloc[0]):.3f} |")
        return rows

    def at(part, col, value, method):
        return float(part[(part[col] == value) & (part.method == method)].position_mean_mm.iloc[0])

    lines = ["# Sweep `noise`: measurement noise and non-geometric errors", "",
             "An exploration with the library's default hyper-parameters, not a reported table.", "",
             "CMM noise (position σ; orientation σ / 100 mm) and the magnitude of the gravity sag and transmission"
             " error (× the default); errors on the simulated robot at the test poses.", ""]
    lines += table(noise, "cmm_position_sigma_mm", "CMM σ (mm)") + [""]
    lines += table(factor, "nongeometric_factor", "non-geometric ×") + [""]
    s = sorted(noise.cmm_position_sigma_mm.unique())
    f = sorted(factor.nongeometric_factor.unique())
    lines.append(f"- Measurement noise limits the measurement-based optimisation directly: from"
                 f" {at(noise, 'cmm_position_sigma_mm', s[0], 'optimisation'):.4f} mm at σ = {s[0]:g} mm to"
                 f" {at(noise, 'cmm_position_sigma_mm', s[-1], 'optimisation'):.4f} mm at σ = {s[-1]:g} mm, and,"
                 " through its targets, the networks.")
    lines.append(f"- Kinematic calibration (the paper's D-H-only model) is limited first by what this factor does"
                 f" not scale, the misregistered measuring frame and the misaligned cube that D-H cannot absorb:"
                 f" {at(factor, 'nongeometric_factor', f[0], 'kinematic_calibration'):.3f} mm without sag or"
                 f" transmission error, {at(factor, 'nongeometric_factor', f[-1], 'kinematic_calibration'):.3f} mm at"
                 f" {f[-1]:g}× the default. The hybrid, whose model absorbs base and tool, follows the non-geometric"
                 f" errors: {at(factor, 'nongeometric_factor', f[0], 'hybrid'):.4f} mm without them,"
                 f" {at(factor, 'nongeometric_factor', f[-1], 'hybrid'):.4f} mm at {f[-1]:g}×.")
    lines += ["", "![noise](sweep_noise.png)", ""]
    md = out / "sweep_noise.md"
    atomic_write_text(md, "\n".join(lines))
    return [png, md]


SUMMARIES = {"weights": summarise_weights, "workspace": summarise_workspace, "noise": summarise_noise}
